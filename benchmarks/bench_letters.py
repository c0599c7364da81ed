"""Benchmark: synthesis with many atomic propositions, occurring letters only vs the earlier enumeration (issue 11).

Run as ``python benchmarks/bench_letters.py [--rounds 3] [--old-rev REV] [--old-max-k 12] [--ks 1,4,8,10,12,16]``.

``synthesize`` used to build the automaton table by evaluating every edge on all ``2**k`` letters in Python (one BDD
operation per edge and letter); now each edge's BDD is evaluated on all letters at once (one vectorised step per BDD
node) and the product game reads the table over the letters that occur on the grid only.  Two families of
specifications on the DC motor's coarse grid (eta = 0.25, 41^2 = 1681 states x 11 inputs, tau = 0.01):

* ``G(p0 | ... | p{k-1})`` with ``k`` vertical strips covering D (one letter per state: k letters occur);
* reach-avoid ``(!(a0 | ... | a{k-2})) U W`` with the DC motor's target W and ``k - 1`` small boxes to avoid;
* ``sequence``: visit ``k`` boxes in order (``k + 1`` automaton states).

Each process times ``--rounds`` warm calls (kernels compiled or loaded first) of ``synthesize`` per case and keeps
their median; ``--procs`` fresh processes per version run in alternating order (the earlier version, ``--old-rev``,
default the commit before the change, from a ``git archive`` of that revision, for ``k <= --old-max-k``), and the
table shows the median over the processes.  Both versions must give the same number of winning states (checked).
The machine may be shared: compare the ratios, not the seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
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


def sequence(k):
    return S.sequence([Box([-4.5 + 9.0 * i / k, -1.0], [-4.5 + 9.0 * (i + 1) / k, 1.0]) for i in range(k)])


S.synthesize(m, *g_or(1))  # compile or load the kernels
out = {}
for k in ks:
    for name, make in (("G_or", g_or), ("reach_avoid", reach_avoid), ("sequence", sequence)):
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
    ap.add_argument("--rounds", type=int, default=3, help="calls per case and process (median)")
    ap.add_argument("--procs", type=int, default=3, help="fresh processes per version, alternating (median)")
    ap.add_argument("--old-rev", default=OLD_REV, help="git revision of the earlier version (default %(default)s)")
    ap.add_argument("--old-max-k", type=int, default=12, help="time the earlier version up to this k")
    ap.add_argument("--ks", default="1,4,8,10,12,16")
    args = ap.parse_args(argv)
    ks = [int(k) for k in args.ks.split(",")]
    old_ks = [k for k in ks if k <= args.old_max_k] if args.old_rev else []
    news, olds = [], []
    with tempfile.TemporaryDirectory(prefix="bench_letters_") as tmp:
        if old_ks:
            arch = subprocess.run(["git", "archive", args.old_rev, "stochabs_nb"], cwd=ROOT, capture_output=True)
            if arch.returncode != 0:
                raise SystemExit(f"git archive {args.old_rev} failed: {arch.stderr.decode()[-500:]}")
            subprocess.run(["tar", "-x", "-C", tmp], input=arch.stdout, check=True)
        for r in range(args.procs):
            order = ("new", "old") if r % 2 == 0 else ("old", "new")
            for which in order:
                if which == "new":
                    news.append(run(ROOT, ks, args.rounds))
                elif old_ks:
                    olds.append(run(tmp, old_ks, args.rounds))

    def med(results, key):
        return statistics.median(r[key][0] for r in results), results[0][key][1]

    print(
        f"synthesize on the DC motor's coarse grid (1681 states x 11 inputs): seconds, median over {args.procs} "
        f"processes of the median of {args.rounds} calls; load average {os.getloadavg()[0]:.1f}"
    )
    print(f"{'case':<20} {'before':>10} {'after':>10} {'before/after':>13} {'winning':>8}")
    for key in news[0]:
        t_new, won = med(news, key)
        if olds and key in olds[0]:
            t_old, won_old = med(olds, key)
            if won_old != won:
                raise SystemExit(f"{key}: the versions disagree ({won_old} vs {won} winning states)")
            print(f"{key:<20} {t_old:>10.4f} {t_new:>10.4f} {t_old / t_new:>13.1f} {won:>8}")
        else:
            print(f"{key:<20} {'-':>10} {t_new:>10.4f} {'-':>13} {won:>8}")


if __name__ == "__main__":
    main()
