"""Benchmark: the symbolic model S_q(Sigma) (eq `T2`) on the paper's two grids.

Run as ``python benchmarks/bench_abstraction.py [--runs N] [--quick]``.

* DC motor, 1001^2 = 1002001 states x 11 inputs, tau = 0.01 (exact discretisation);
  target <= 0.5 s.
* Pendulum, 609^2 = 370881 states x 7 inputs, tau = 3 (Dormand--Prince 5(4) with error
  control, local tolerance 1e-3 eta: lock-step over blocks of states with a shared step
  sequence and a vectorised drift, pairs over the tolerance recomputed adaptively);
  target <= 10 s on 2 cores.
* The straightforward vectorised NumPy implementation of ``tests/reference_abstraction.py``
  timed in the same run: for the DC motor the whole grid; for the pendulum (a) a vectorised
  fixed-step RK4 whose step count is the smallest power of two with an error at most the
  Numba kernel's actual error (both against solve_ivp DOP853, rtol 1e-12, on 64 sample
  points), and (b) the same Dormand--Prince 5(4) with the same per-step
  tolerance vectorised over the trajectories; both timed on a subset of the pairs and scaled
  linearly to the full grid (said in the output).
* Pessoa's published times (17278 s and 148.092 s, the paper's 2 GHz Core i7 laptop: a
  different machine) for reference.
* ``--compare-with DIR``: interleaved fresh-process rounds of this checkout against the package in ``DIR`` (e.g. a
  ``git worktree`` of an earlier commit): the DC motor (median of 3 builds) and the pendulum (first and second
  build) on the paper's grids, medians and ratios.
* ``--mpmath-check N``: the rigorous integration-error bound (docs/integration_error.md) against a
  30-digit mpmath Taylor integration on N random trajectories of the pendulum and of a Duffing-type
  system (the reference of ``tests/test_integration_error.py``), on 2 processes.

Every time is a median over ``--runs`` runs (default 3) after a warm-up build that
compiles or loads the cached kernels.  The load average is printed: other processes on
the machine slow the timings down.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))

import numba  # noqa: E402

import reference_abstraction as ref  # noqa: E402
from stochabs_nb import cases  # noqa: E402
from stochabs_nb.abstraction import abstract, drift_into, flow_points  # noqa: E402
from stochabs_nb.studies.paper_grids import PAPER_GRIDS  # noqa: E402


_CPU = {}


def _median_time(fn, runs):
    """Median wall time over ``runs`` calls; the median process CPU time goes to ``_CPU["last"]``."""
    ts, cs, out = [], [], None
    for _ in range(runs):
        c = time.process_time()
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
        cs.append(time.process_time() - c)
    _CPU["last"] = statistics.median(cs)
    return statistics.median(ts), ts, out


def _load():
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def bench_dc_motor(runs):
    case = cases.dc_motor()
    sysm = case.system
    g = PAPER_GRIDS["dc-motor"]
    abstract(sysm, g["tau"], 0.1, g["mu"], progress=False)  # warm-up: load the cached kernels
    med, ts, m = _median_time(lambda: abstract(sysm, g["tau"], g["eta"], g["mu"], progress=False), runs)
    cpu = _CPU["last"]
    med_np, ts_np, r = _median_time(
        lambda: ref.linear_successors(sysm, m.grid, g["tau"], m.inputs, chunk=1 << 17), runs
    )
    assert np.array_equal(m.successors, r), "Numba and NumPy successor tables differ"
    pessoa = case.published["abstraction_time_s"]
    print(f"DC motor  {m.n_states:,} states x {m.n_inputs} inputs (tau={g['tau']}, eta={g['eta']})")
    print(
        f"  numba  median {med:.3f} s   runs {np.round(ts, 3).tolist()}   target <= 0.5 s: "
        f"{'met' if med <= 0.5 else 'NOT met'}"
    )
    print(
        f"         CPU time {cpu:.3f} s (all threads; on {numba.get_num_threads()} otherwise idle cores the wall "
        f"time would be about {cpu / numba.get_num_threads():.3f} s)"
    )
    print(
        f"  numpy  median {med_np:.3f} s   runs {np.round(ts_np, 3).tolist()}   (vectorised reference, identical table)"
    )
    print(f"  speed-up vs NumPy: {med_np / med:.1f}x   (>= 10x required: {'met' if med_np / med >= 10 else 'NOT met'})")
    print(f"  speed-up vs Pessoa's published {pessoa:g} s: {pessoa / med:,.0f}x (different hardware)")
    return med, med_np


def bench_pendulum(runs, quick=False):
    case = cases.pendulum()
    sysm = case.system
    g = PAPER_GRIDS["pendulum"]
    eta = g["eta"] if not quick else 0.01
    abstract(sysm, g["tau"], 0.1, g["mu"], progress=False)  # warm-up: compile f_into, load the kernels
    med, ts, m = _median_time(lambda: abstract(sysm, g["tau"], eta, g["mu"], progress=False), runs)
    cpu = _CPU["last"]
    kind = drift_into(sysm)[1]
    fast = dict(m.build_stats)
    # NumPy baseline: fixed-step RK4 with the same accuracy as the Numba build
    rng = np.random.default_rng(0)
    Xs = sysm.D.sample(64, rng)
    Us = rng.choice(m.inputs[:, 0], size=(64, 1))
    Yt = ref.ivp_flow(sysm, Xs, Us, g["tau"], rtol=1e-12, atol=1e-14)
    Yk = flow_points(sysm, g["tau"], Xs, Us, rtol=1e-3, eta=eta)[0]
    target = float(np.max(np.abs(Yk - Yt)))  # the kernel's actual error on the same points
    steps = 16
    while True:
        e = float(np.max(np.abs(ref.rk4_flow(sysm, Xs, Us, g["tau"], steps) - Yt)))
        if e <= target or steps >= 1 << 14:
            break
        steps *= 2
    X, U = ref.nonlinear_pairs(m.grid, m.inputs)
    n_sub = min(X.shape[0], 100_000)
    sub = rng.choice(X.shape[0], n_sub, replace=False)

    def numpy_run():
        Y = ref.rk4_flow(sysm, X[sub], U[sub], g["tau"], steps)
        return m.grid.nearest(Y)

    med_sub, ts_sub, _ = _median_time(numpy_run, runs)
    scale = X.shape[0] / n_sub
    med_np = med_sub * scale
    # the same algorithm in NumPy: Dormand-Prince 5(4), same per-step tolerance, vectorised over trajectories
    n_dp = min(X.shape[0], 20_000)
    sub2 = sub[:n_dp]
    med_dp, _, _ = _median_time(
        lambda: m.grid.nearest(ref.dp45_numpy(sysm, X[sub2], U[sub2], g["tau"], 1e-3 * eta, 0.1)[0]), runs
    )
    scale2 = X.shape[0] / n_dp
    med_dp_full = med_dp * scale2
    pessoa = case.published["abstraction_time_s"]
    print(
        f"Pendulum  {m.n_states:,} states x {m.n_inputs} inputs (tau={g['tau']}, eta={eta}), Dormand-Prince 5(4), "
        f"local tol 1e-3 eta, drift {kind}"
    )
    print(
        f"  numba  median {med:.3f} s   runs {np.round(ts, 3).tolist()}   target <= 10 s on 2 cores: "
        f"{'met' if med <= 10 else 'NOT met'}"
    )
    print(
        f"         CPU time {cpu:.2f} s (all threads; on {numba.get_num_threads()} otherwise idle cores the wall "
        f"time would be about {cpu / numba.get_num_threads():.2f} s)"
    )
    print(
        f"         max integration error {m.max_integration_error:.3g} = {m.max_integration_error / eta:.4f} eta "
        "(soundness needs <= 0.5 eta)"
    )
    if fast.get("fixed_steps"):
        print(
            f"         lock-step fixed-step path: {fast['fixed_steps']} shared steps, {fast['fallback']:,} of "
            f"{fast['pairs']:,} pairs recomputed by the adaptive kernel"
        )
    else:
        print("         adaptive kernel only (no lane-wise drift)")
    print(
        f"  numpy  RK4 with {steps} fixed steps (error {e:.2g} <= the Numba kernel's {target:.2g} on 64 solve_ivp "
        f"checks), timed on {n_sub:,} of {X.shape[0]:,} pairs: median {med_sub:.3f} s, scaled x{scale:.1f} to "
        f"{med_np:.2f} s"
    )
    print(
        f"  speed-up vs NumPy RK4: {med_np / med:.1f}x   (>= 10x required: "
        f"{'met' if med_np / med >= 10 else 'NOT met'})"
    )
    print(
        f"  numpy  Dormand-Prince 5(4), same tolerance, vectorised over trajectories, timed on {n_dp:,} pairs: "
        f"median {med_dp:.3f} s, scaled x{scale2:.1f} to {med_dp_full:.2f} s"
    )
    print(
        f"  speed-up vs NumPy Dormand-Prince: {med_dp_full / med:.1f}x   (>= 10x required: "
        f"{'met' if med_dp_full / med >= 10 else 'NOT met'})"
    )
    print(f"  speed-up vs Pessoa's published {pessoa:g} s: {pessoa / med:,.0f}x (different hardware)")
    return med, med_np


_CHILD = r"""
import json, statistics, sys, time
from stochabs_nb import cases
from stochabs_nb.abstraction import abstract
d = cases.dc_motor().system
abstract(d, 0.01, 0.1, 0.1, progress=False)
dc = []
for _ in range(3):
    t = time.perf_counter()
    abstract(d, 0.01, 0.01, 0.1, progress=False)
    dc.append(time.perf_counter() - t)
s = cases.pendulum().system
abstract(s, 3.0, 0.1, 0.5, progress=False)
out = []
for _ in range(2):
    t = time.perf_counter()
    m = abstract(s, 3.0, 0.003288, 0.5, progress=False)
    out.append(time.perf_counter() - t)
print(json.dumps({"first": out[0], "second": out[1], "dc": statistics.median(dc), "err": m.max_integration_error,
                  "rigorous": bool(getattr(m, "integration_error_rigorous", False))}))
"""


def compare(other, rounds):
    """Interleaved fresh-process rounds: this checkout against the package in ``other``."""
    import json
    import subprocess

    here = os.path.join(HERE, "..")
    res = {"this": [], "other": []}
    for r in range(rounds):
        for name, path in (("other", other), ("this", here)) if r % 2 == 0 else (("this", here), ("other", other)):
            env = dict(os.environ, PYTHONPATH=os.path.abspath(path))
            out = subprocess.run(
                [sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, cwd="/tmp", check=True
            )
            d = json.loads(out.stdout.strip().splitlines()[-1])
            d["load"] = _load()
            res[name].append(d)
            print(
                f"  round {r + 1} {name:5s}: DC motor {d['dc']:.3f} s; pendulum first {d['first']:.2f} s, second "
                f"{d['second']:.2f} s, max error "
                f"{d['err']:.3g} ({'rigorous' if d['rigorous'] else 'estimate'}), load {d['load']}",
                flush=True,
            )
    for key, what in (
        ("dc", "DC motor paper grid, median of 3 builds"),
        ("first", "pendulum paper grid, first build"),
        ("second", "pendulum paper grid, second build"),
    ):
        a = statistics.median(x[key] for x in res["this"])
        b = statistics.median(x[key] for x in res["other"])
        print(f"{what} in a process: this {a:.3f} s, other {b:.3f} s, ratio {a / b:.3f}")
    return res


def _mp_chunk(args):
    which, X, U, Y, tau = args
    import test_integration_error as T

    co, (st, od) = (T.pendulum_coeffs, T.PEND_REF) if which == "pendulum" else (T.duffing_coeffs, T.DUFF_REF)
    return T.errors(co, X, U, Y, tau, st, od)


def mpmath_check(count, procs=2, seed=2026):
    """``count`` random trajectories per system: the rigorous bound against a 30-digit mpmath Taylor flow."""
    import multiprocessing as mp_

    import test_integration_error as T
    from stochabs_nb.abstraction import validated_flow

    for which in ("pendulum", "duffing"):
        if which == "pendulum":
            sysm, tau, eta = cases.pendulum().system, 3.0, PAPER_GRIDS["pendulum"]["eta"]
        else:
            sysm, tau, eta = T.duffing_system(), 2.0, 0.004
        inputs = sysm.input_grid(0.5)
        rng = np.random.default_rng(seed)
        X = sysm.D.sample(count, rng)
        j = rng.integers(0, inputs.shape[0], size=count)
        t0 = time.perf_counter()
        res = validated_flow(sysm, tau, eta, X, j, inputs)
        t1 = time.perf_counter() - t0
        ok = res["status"] == 0
        U = inputs[j, 0]
        parts = np.array_split(np.flatnonzero(ok), max(1, procs * 8))
        with mp_.Pool(procs) as pool:
            errs = pool.map(_mp_chunk, [(which, X[p], U[p], res["Y"][p], tau) for p in parts])
        err = np.concatenate(errs)
        bnd = res["bound"][np.concatenate(parts)]
        below = int(np.count_nonzero(bnd < err))
        print(
            f"{which}: {count} trajectories (tau={tau}, eta={eta}), rigorous={res['rigorous']}, "
            f"{int(np.count_nonzero(~ok))} left the region; integration {t1:.2f} s; mpmath checks "
            f"{time.perf_counter() - t0 - t1:.0f} s"
        )
        print(
            f"  true error: max {err.max():.3g}, median {np.median(err):.3g}; bound: max {bnd.max():.3g}, "
            f"median {np.median(bnd):.3g}; bound / error: min {np.min(bnd / err):.3g}, median "
            f"{np.median(bnd / err):.3g}; bound below the true error: {below} (must be 0)",
            flush=True,
        )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="timed runs per measurement (median; default 3)")
    ap.add_argument("--quick", action="store_true", help="pendulum on eta = 0.01 instead of the paper's grid")
    ap.add_argument("--compare-with", default=None, help="directory holding another version of stochabs_nb")
    ap.add_argument(
        "--mpmath-check",
        type=int,
        default=0,
        metavar="N",
        help="check the rigorous integration-error bound on N random trajectories per system",
    )
    args = ap.parse_args(argv)
    runs = max(3, args.runs)
    if args.mpmath_check:
        mpmath_check(args.mpmath_check)
        return
    if args.compare_with:
        print(f"interleaved comparison against {args.compare_with}: {os.cpu_count()} CPUs, load average {_load()}")
        compare(args.compare_with, runs)
        return
    print(
        f"stochabs_nb abstraction benchmark: numba {numba.__version__}, {numba.get_num_threads()} threads, "
        f"{os.cpu_count()} CPUs, load average {_load()}"
    )
    bench_dc_motor(runs)
    bench_pendulum(runs, quick=args.quick)
    print(
        f"threading layer {numba.threading_layer()}; load average at the end: {_load()} "
        f"(timings are medians of {runs} runs after a warm-up)"
    )


if __name__ == "__main__":
    main()
