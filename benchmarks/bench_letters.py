"""Benchmark: synthesis with many atomic propositions, occurring letters only vs the earlier enumeration (issue 11).

Run as ``python benchmarks/bench_letters.py [--rounds 3] [--old-rev REV] [--old-max-k 12] [--ks 1,4,8,10,12,16]``.

``synthesize`` used to build the automaton table by evaluating every edge on all ``2**k`` letters in Python (one BDD
operation per edge and letter); now each edge's BDD is evaluated on all letters at once (one vectorised step per BDD
node) and the product game reads the table over the letters that occur on the grid only.  Two families of
specifications on the DC motor's coarse grid (eta = 0.25, 41^2 = 1681 states x 11 inputs, tau = 0.01):

* ``G(p0 | ... | p{k-1})`` with ``k`` vertical strips covering D (one letter per state: k letters occur);
* reach-avoid ``(!(a0 | ... | a{k-2})) U W`` with the DC motor's target W and ``k - 1`` small boxes to avoid.

Each time is the median of ``--rounds`` warm calls (kernels compiled or loaded first) of ``synthesize``; the earlier
version (``--old-rev``, default the commit before the change) runs in a fresh process from a ``git archive`` of that
revision, for ``k <= --old-max-k``.  Both must give the same number of winning states (checked).  The machine may be
shared: compare the ratios, not the seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, ".."))
OLD_REV = "69925fb"

TASK = r"""
import json, statistics, sys, time, warnings
warnings.simplefilter("ignore")
import numpy as np
from stochabs_nb import cases
from stochabs_nb.abstraction import abstract
from stochabs_nb import synthesis as S
from stochabs_nb.sets import Box

ks, rounds = json.loads(sys.argv[1]), int(sys.argv[2])
case = cases.get_case("dc-motor")
m = abstract(case.system, 0.01, 0.25, 0.1, progress=False)


def g_or(k):
    e = np.linspace(-5, 5, k + 1)
    lab = {f"p{i}": Box([e[i], -5], [e[i + 1], 5]) for i in range(k)}
    return "G(" + " | ".join(lab) + ")", lab


def reach_avoid(k):
    lab = {"W": case.labels["W"]}
    for i in range(k - 1):
        x = -4.5 + 8.0 * i / max(1, k - 1)
        lab[f"a{i}"] = Box([x, -4.5], [x + 0.4, -3.5])
    avoid = [a for a in lab if a != "W"]
    return ("(!(" + " | ".join(avoid) + ")) U W") if avoid else "F W", lab


S.synthesize(m, *g_or(1))  # compile or load the kernels
out = {}
for k in ks:
    for name, make in (("G_or", g_or), ("reach_avoid", reach_avoid)):
        spec, lab = make(k)
        ts, won = [], None
        for _ in range(rounds):
            t = time.perf_counter()
            c = S.synthesize(m, spec, lab)
            ts.append(time.perf_counter() - t)
            won = int(c.initial_winning.sum())
        out[f"{name} k={k}"] = [statistics.median(ts), won]
print("RESULT " + json.dumps(out))
"""


def run(path: str, ks, rounds: int) -> dict:
    env = dict(os.environ, PYTHONPATH=path)
    r = subprocess.run(
        [sys.executable, "-c", TASK, json.dumps(ks), str(rounds)], cwd=path, env=env, capture_output=True, text=True
    )
    for line in r.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise SystemExit(f"the run in {path} failed:\n{r.stdout[-2000:]}\n{r.stderr[-4000:]}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--old-rev", default=OLD_REV, help="git revision of the earlier version (default %(default)s)")
    ap.add_argument("--old-max-k", type=int, default=12, help="time the earlier version up to this k")
    ap.add_argument("--ks", default="1,4,8,10,12,16")
    args = ap.parse_args(argv)
    ks = [int(k) for k in args.ks.split(",")]
    new = run(ROOT, ks, args.rounds)
    old = {}
    old_ks = [k for k in ks if k <= args.old_max_k]
    if old_ks and args.old_rev:
        with tempfile.TemporaryDirectory(prefix="bench_letters_") as tmp:
            arch = subprocess.run(["git", "archive", args.old_rev, "stochabs_nb"], cwd=ROOT, capture_output=True)
            if arch.returncode != 0:
                raise SystemExit(f"git archive {args.old_rev} failed: {arch.stderr.decode()[-500:]}")
            subprocess.run(["tar", "-x", "-C", tmp], input=arch.stdout, check=True)
            old = run(tmp, old_ks, args.rounds)
    print(f"synthesize on the DC motor's coarse grid (1681 states x 11 inputs), median of {args.rounds} (seconds)")
    print(f"{'case':<20} {'before':>10} {'after':>10} {'before/after':>13} {'winning':>8}")
    for key, (t_new, won) in new.items():
        if key in old:
            t_old, won_old = old[key]
            if won_old != won:
                raise SystemExit(f"{key}: the versions disagree ({won_old} vs {won} winning states)")
            print(f"{key:<20} {t_old:>10.4f} {t_new:>10.4f} {t_old / t_new:>13.1f} {won:>8}")
        else:
            print(f"{key:<20} {'-':>10} {t_new:>10.4f} {'-':>13} {won:>8}")


if __name__ == "__main__":
    main()
