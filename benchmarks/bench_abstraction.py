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
from stochabs_nb.abstraction import LAST_BUILD_STATS, PAPER_GRIDS, abstract, drift_into, flow_points  # noqa: E402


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
    med_np, ts_np, r = _median_time(lambda: ref.linear_successors(sysm, m.grid, g["tau"], m.inputs, chunk=1 << 17),
                                    runs)
    assert np.array_equal(m.successors, r), "Numba and NumPy successor tables differ"
    pessoa = case.published["abstraction_time_s"]
    print(f"DC motor  {m.n_states:,} states x {m.n_inputs} inputs (tau={g['tau']}, eta={g['eta']})")
    print(f"  numba  median {med:.3f} s   runs {np.round(ts, 3).tolist()}   target <= 0.5 s: "
          f"{'met' if med <= 0.5 else 'NOT met'}")
    print(f"         CPU time {cpu:.3f} s (all threads; on {numba.get_num_threads()} otherwise idle cores the wall time "
          f"would be about {cpu / numba.get_num_threads():.3f} s)")
    print(f"  numpy  median {med_np:.3f} s   runs {np.round(ts_np, 3).tolist()}   (vectorised reference, "
          "identical table)")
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
    fast = dict(LAST_BUILD_STATS)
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
    med_dp, _, _ = _median_time(lambda: m.grid.nearest(ref.dp45_numpy(sysm, X[sub2], U[sub2], g["tau"], 1e-3 * eta,
                                                                     0.1)[0]), runs)
    scale2 = X.shape[0] / n_dp
    med_dp_full = med_dp * scale2
    pessoa = case.published["abstraction_time_s"]
    print(f"Pendulum  {m.n_states:,} states x {m.n_inputs} inputs (tau={g['tau']}, eta={eta}), Dormand-Prince 5(4), "
          f"local tol 1e-3 eta, drift {kind}")
    print(f"  numba  median {med:.3f} s   runs {np.round(ts, 3).tolist()}   target <= 10 s on 2 cores: "
          f"{'met' if med <= 10 else 'NOT met'}")
    print(f"         CPU time {cpu:.2f} s (all threads; on {numba.get_num_threads()} otherwise idle cores the wall time "
          f"would be about {cpu / numba.get_num_threads():.2f} s)")
    print(f"         max integration error {m.max_integration_error:.3g} = {m.max_integration_error / eta:.4f} eta "
          "(soundness needs <= 0.5 eta)")
    if fast.get("fixed_steps"):
        print(f"         lock-step fixed-step path: {fast['fixed_steps']} shared steps, {fast['fallback']:,} of "
              f"{fast['pairs']:,} pairs recomputed by the adaptive kernel")
    else:
        print("         adaptive kernel only (no lane-wise drift)")
    print(f"  numpy  RK4 with {steps} fixed steps (error {e:.2g} <= the Numba kernel's {target:.2g} on 64 solve_ivp checks), timed on "
          f"{n_sub:,} of {X.shape[0]:,} pairs: median {med_sub:.3f} s, scaled x{scale:.1f} to {med_np:.2f} s")
    print(f"  speed-up vs NumPy RK4: {med_np / med:.1f}x   (>= 10x required: "
          f"{'met' if med_np / med >= 10 else 'NOT met'})")
    print(f"  numpy  Dormand-Prince 5(4), same tolerance, vectorised over trajectories, timed on {n_dp:,} pairs: "
          f"median {med_dp:.3f} s, scaled x{scale2:.1f} to {med_dp_full:.2f} s")
    print(f"  speed-up vs NumPy Dormand-Prince: {med_dp_full / med:.1f}x   (>= 10x required: "
          f"{'met' if med_dp_full / med >= 10 else 'NOT met'})")
    print(f"  speed-up vs Pessoa's published {pessoa:g} s: {pessoa / med:,.0f}x (different hardware)")
    return med, med_np


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="timed runs per measurement (median; default 3)")
    ap.add_argument("--quick", action="store_true", help="pendulum on eta = 0.01 instead of the paper's grid")
    args = ap.parse_args(argv)
    runs = max(3, args.runs)
    print(f"stochabs_nb abstraction benchmark: numba {numba.__version__}, {numba.get_num_threads()} threads, "
          f"{os.cpu_count()} CPUs, load average {_load()}")
    bench_dc_motor(runs)
    bench_pendulum(runs, quick=args.quick)
    print(f"threading layer {numba.threading_layer()}; load average at the end: {_load()} "
          f"(timings are medians of {runs} runs after a warm-up)")


if __name__ == "__main__":
    main()
