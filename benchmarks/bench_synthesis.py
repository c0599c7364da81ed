"""Benchmark of controller synthesis on the paper's grids (issue 4).

Run ``python benchmarks/bench_synthesis.py`` (``--quick`` skips the pendulum abstraction, ``--runs K``).

- ``<>[]W & []Z`` on the DC-motor model of the paper's grid (1001^2 = 1002001 states x 11 inputs,
  tau = eta = 0.01): target <= 0.5 s.
- ``<>[]W1 & <>(W1 & <>W2)`` on the pendulum's grid (609^2 = 370881 states x 7 inputs, tau = 3,
  eta = 0.003288): target <= 1 s.

Each synthesis time is the median of >= 3 warm runs (Numba kernels compiled and cached first; the
abstraction is built once and not timed here).  Ratios against a straightforward NumPy fixpoint
iteration run in the same process on the same model, and against Pessoa's published 3.88 s (DC
motor) and 3.02 s (pendulum), measured by the paper's authors on a 2 GHz Core i7 laptop (different
hardware, and Pessoa's times may include parts we do not count).  The NumPy baselines must agree
with :func:`stochabs_nb.synthesis.synthesize` (checked).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import numba
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from stochabs_nb import cases  # noqa: E402
from stochabs_nb.abstraction import abstract  # noqa: E402
from stochabs_nb import synthesis as S  # noqa: E402
from stochabs_nb._synthesis_kernels import numpy_fixpoint_reach_stay  # noqa: E402
from stochabs_nb.studies.paper_grids import PAPER_GRIDS  # noqa: E402

PESSOA = {"dc-motor": 3.88, "pendulum": 3.02}
TARGET = {"dc-motor": 0.5, "pendulum": 1.0}


def numpy_product_cobuchi(succ, letter, delta, priority):
    """Straightforward NumPy fixpoint for a min-even parity automaton with priorities {1, 2} or {0, 1, 2}.

    Deterministic semantics, explicit product arrays ``(n_aut, N)``: ``Pre(X)[q, x]`` = some input
    leads to ``(delta[q, letter[x']], x')`` in ``X``.  Winning region of the co-Büchi part:
    ``S = nu X. Good & Pre(X)`` (Good = priority 2, i.e. even), then ``mu Y. S | Pre(Y)``; exact
    for one-player games.  Returns bool (n_aut, N) on all pairs.
    """
    N = succ.shape[0]
    valid = succ >= 0
    xs = np.where(valid, succ, 0)
    # next automaton state per (q, x, u)
    qn = delta[:, letter[xs]]  # (A, N, M)
    ok = valid[None] & (qn >= 0)
    qn = np.where(ok, qn, 0)
    xsb = np.broadcast_to(xs[None], qn.shape)

    def pre(X):
        return np.any(X[qn, xsb] & ok, axis=2)

    if set(np.unique(priority).tolist()) - {1, 2}:
        raise ValueError("numpy_product_cobuchi handles priorities {1, 2} only.")
    good = np.repeat((priority % 2 == 0)[:, None], N, axis=1)
    Sx = good.copy()
    while True:
        S2 = Sx & pre(Sx)
        if np.array_equal(S2, Sx):
            break
        Sx = S2
    R = Sx.copy()
    while True:
        R2 = R | pre(R)
        if np.array_equal(R2, R):
            break
        R = R2
    return R


def median_time(fn, runs):
    ts = []
    out = None
    for _ in range(runs):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts), ts, out


def bench_case(name, model, runs, baseline_runs):
    case = cases.get_case(name)
    S.synthesize(model, case.spec, case.labels)  # warm-up (compilation / cache load)
    t_med, ts, ctrl = median_time(lambda: S.synthesize(model, case.spec, case.labels, system=case.system), runs)
    solve = statistics.median([ctrl.info["solve_s"]])
    if name == "dc-motor":
        W, Z = model.region(case.labels["W"]), model.region(case.labels["Z"])
        b_med, bts, base = median_time(lambda: numpy_fixpoint_reach_stay(model.successors, W, Z), baseline_runs)
        agree = bool(np.array_equal(base, ctrl.initial_winning))
        baseline = "NumPy nested fixpoint on S_q (no product: nu X. W&Z&Pre(X), then mu Y. . | Z&Pre(Y))"
    else:
        b_med, bts, base = median_time(
            lambda: numpy_product_cobuchi(
                model.successors, ctrl.letter_of_state, np.asarray(ctrl.aut_delta), np.asarray(ctrl.priority)
            ),
            baseline_runs,
        )
        cons = ctrl.losing_cause >= 0
        agree = bool(np.array_equal(base & cons, ctrl.winning))
        baseline = "NumPy co-Büchi fixpoint on the explicit product arrays (n_aut, N)"
    s = ctrl.summary(x0=case.x0)
    return {
        "case": name,
        "spec": case.spec,
        "n_states": model.n_states,
        "n_inputs": model.n_inputs,
        "n_aut": ctrl.n_aut,
        "winning_states": s["winning_states"],
        "x0_winning": s["x0_winning"],
        "synthesis_median_s": t_med,
        "synthesis_runs_s": ts,
        "solve_s_last": solve,
        "target_s": TARGET[name],
        "meets_target": t_med <= TARGET[name],
        "numpy_baseline": baseline,
        "numpy_median_s": b_med,
        "numpy_runs_s": bts,
        "speedup_vs_numpy": b_med / t_med,
        "numpy_agrees": agree,
        "pessoa_s": PESSOA[name],
        "speedup_vs_pessoa": PESSOA[name] / t_med,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=5, help="synthesis runs per case (median; >= 3)")
    ap.add_argument("--baseline-runs", type=int, default=3, help="NumPy baseline runs (median)")
    ap.add_argument("--quick", action="store_true", help="DC motor only (skip the 25 s pendulum abstraction)")
    ap.add_argument("--json", help="write the results to this JSON file")
    args = ap.parse_args(argv)
    runs = max(3, args.runs)
    results = {
        "machine": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "numba_threads": int(numba.get_num_threads()),
        "cases": [],
    }
    names = ["dc-motor"] if args.quick else ["dc-motor", "pendulum"]
    for name in names:
        case = cases.get_case(name)
        g = PAPER_GRIDS[name]
        t = time.perf_counter()
        model = abstract(case.system, g["tau"], g["eta"], g["mu"], progress=False)
        print(
            f"[{name}] abstraction {model.n_states} x {model.n_inputs} built in {time.perf_counter() - t:.1f} s "
            "(not part of the synthesis timing)",
            flush=True,
        )
        r = bench_case(name, model, runs, max(1, args.baseline_runs))
        results["cases"].append(r)
        print(
            f"[{name}] {r['spec']}: synthesis median {r['synthesis_median_s']:.3f} s over {runs} runs "
            f"(target <= {r['target_s']} s: {'met' if r['meets_target'] else 'MISSED'}); "
            f"winning {r['winning_states']}/{r['n_states']} states, x0 winning: {r['x0_winning']}, "
            f"{r['n_aut']} automaton states",
            flush=True,
        )
        print(
            f"[{name}]   NumPy baseline median {r['numpy_median_s']:.3f} s -> {r['speedup_vs_numpy']:.1f}x "
            f"(agrees: {r['numpy_agrees']}); Pessoa {r['pessoa_s']} s (2 GHz Core i7, different hardware) -> "
            f"{r['speedup_vs_pessoa']:.1f}x",
            flush=True,
        )
        del model
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    bad = [r["case"] for r in results["cases"] if not r["numpy_agrees"]]
    if bad:
        print(f"ERROR: NumPy baseline disagrees on {bad}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
