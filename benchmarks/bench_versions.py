"""Benchmark: this checkout against another version of the package, stage by stage, in the same run.

Run as ``python benchmarks/bench_versions.py --compare-with DIR [--rounds 3]``, where ``DIR`` holds another
version of ``stochabs_nb`` (e.g. ``git worktree add /tmp/before <commit>``).  Meant for refactors, which must not
change any figure: each round starts one fresh process per version (in alternating order, so that neither always
runs first), and each process times, after a warm-up that compiles or loads the Numba kernels:

* ``dc_abstraction``: the DC motor's symbolic model on the paper's grid (1001^2 states x 11 inputs, tau = 0.01,
  exact discretisation), median of 3 builds;
* ``pendulum_abstraction``: the pendulum (nonlinear, Dormand--Prince 5(4), validated integration error) on
  eta = 0.02, tau = 3, median of 3 builds;
* ``dc_synthesis``: the DC motor's specification on the paper-grid model, median of 3;
* ``dc_simulation``: 5000 closed-loop paths of the DC motor under the feedback refinement, 20 sampling intervals,
  median of 3;
* ``design``: the sound certificate and ``design`` of both cases (the analysis layer), median of 3.

Both versions must offer the public API used here (``cases``, ``abstract``, ``synthesize``, ``simulate``,
``design``).  The output gives, per stage, the median over rounds of each version's time and the median of the
per-round ratios (this checkout / other); the load average is printed before and after, since the machine is
shared: compare ratios, not seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, ".."))

# Run in a fresh process with the version under test first on sys.path; prints one JSON line of stage -> seconds.
TASK = r"""
import json, statistics, time, warnings
warnings.simplefilter("ignore")
import numpy as np
from stochabs_nb import cases
from stochabs_nb.abstraction import abstract
from stochabs_nb.synthesis import synthesize
from stochabs_nb.simulation import simulate
from stochabs_nb.bisimulation import design

def med(fn, runs=3):
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter(); out = fn(); ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out

res = {}
dc, pe = cases.dc_motor(), cases.pendulum()
abstract(dc.system, 0.01, 0.1, 0.1, progress=False)          # warm-up: kernels
res["dc_abstraction"], model = med(lambda: abstract(dc.system, 0.01, 0.01, 0.1, progress=False))
abstract(pe.system, 3.0, 0.1, 0.5, progress=False)           # warm-up: drift code, kernels
res["pendulum_abstraction"], _ = med(lambda: abstract(pe.system, 3.0, 0.02, 0.5, progress=False))
synthesize(model, dc.spec, dc.labels, system=dc.system)     # warm-up
res["dc_synthesis"], ctrl = med(lambda: synthesize(model, dc.spec, dc.labels, system=dc.system))
sim = lambda: simulate(dc.system, ctrl, np.asarray(dc.x0, float), 5000, 20, refinement="feedback", seed=1,
                       store_fine=False)
sim()                                                          # warm-up
res["dc_simulation"], _ = med(sim)
def des():
    for c in (dc, pe):
        cert = cases.sound_certificate(c)
        design(c.system, cert, c.params["tau"], c.params["epsilon"], c.params.get("mu", 0.0), theorem="auto",
               eta=c.params["eta"])
des()
res["design"], _ = med(des)
print("RESULT " + json.dumps(res))
"""


def _load():
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover - non-POSIX
        return "n/a"


def run_version(path: str) -> dict:
    """Time every stage in a fresh process that imports ``stochabs_nb`` from ``path``.

    Parameters
    ----------
    path : str
        Directory holding the ``stochabs_nb`` package to time.

    Returns
    -------
    dict
        Stage name -> seconds.
    """
    env = dict(os.environ, PYTHONPATH=path)
    out = subprocess.run([sys.executable, "-c", TASK], cwd=path, env=env, capture_output=True, text=True, check=False)
    for line in out.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[len("RESULT ") :])
    raise RuntimeError(f"benchmark process for {path} failed:\n{out.stderr[-3000:]}")


def main(argv=None) -> int:
    """Command line: interleaved rounds of this checkout against ``--compare-with``; prints a table.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status (0).
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--compare-with", required=True, help="directory holding another version of stochabs_nb")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (median; default 3)")
    ap.add_argument("--json", help="write the per-round times to this JSON file")
    a = ap.parse_args(argv)
    other = os.path.abspath(a.compare_with)
    if not os.path.isdir(os.path.join(other, "stochabs_nb")):
        raise SystemExit(f"--compare-with {other}: no stochabs_nb package there.")
    print(f"load average before: {_load()}")
    rounds = {"this": [], "other": []}
    for r in range(a.rounds):
        order = ("this", "other") if r % 2 == 0 else ("other", "this")
        for who in order:
            rounds[who].append(run_version(ROOT if who == "this" else other))
        print(f"round {r + 1}/{a.rounds} done (load {_load()})", flush=True)
    stages = list(rounds["this"][0])
    print(f"\n{'stage':22s} {'this (s)':>10s} {'other (s)':>10s} {'ratio':>7s}   per-round ratios")
    for s in stages:
        t = [x[s] for x in rounds["this"]]
        o = [x[s] for x in rounds["other"]]
        ratios = [ti / oi for ti, oi in zip(t, o)]
        print(
            f"{s:22s} {statistics.median(t):10.3f} {statistics.median(o):10.3f} {statistics.median(ratios):7.3f}   "
            + ", ".join(f"{x:.3f}" for x in ratios)
        )
    print(f"\nload average after: {_load()}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rounds, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
