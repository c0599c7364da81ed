"""Benchmark of the closed-loop SDE simulation (issue 5).

Pendulum (eq `example`): 10,000 paths x 1,000 fine steps (10 sampling intervals of tau = 3 s,
dt = tau/100), Milstein (commuting diffusion) and Euler--Maruyama, against a vectorised NumPy
Euler--Maruyama timed in the same run.  Target: <= 2 s on 2 cores.  Medians of >= 3 runs after a
warm-up (compilation / cache load excluded), the NumPy baseline timed in the same
interleaved rounds (so that changes of machine load affect both alike).

Run: ``python benchmarks/bench_simulation.py [--paths 10000] [--repeats 5] [--threads 2] [--case dc-motor]``

Where the time goes (measured single-threaded, 10^7 path-steps, about 22 ns per path-step; the earlier
kernel, which called ``f(x, u) -> np.array`` -- one heap allocation per call -- path by path, took
about 48 ns): the kernel advances blocks of 8 paths in lock step and evaluates the drift of a block in
one call of the row-wise ``f_rows(X, U, OUT, k)`` generated from the drift's source
(``stochabs_nb.systems.codegen.drift_rows``; about 26 ns per path-step with the per-path allocation-free
``f_into(x, u, out)`` instead); the Brownian increments of a sampling interval are drawn
per path into a small buffer first (xoshiro256** + polar method, about 7 ns per normal), scalar libm
``sin`` is about 5 ns per evaluation when independent evaluations overlap (18 ns when each waits
for the previous one, as in a one-path-at-a-time loop).  The linear DC motor runs the linear kernels
(``A x + B u`` inside the kernel, no call).  The numbers depend on the load of the machine: the NumPy
baseline is timed in the same interleaved rounds.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numba
import numpy as np

from stochabs_nb import cases
from stochabs_nb.simulation import simulate_inputs


def numpy_em(system, u_seq, x0, n_paths, n_sub, dt, rng):
    """Vectorised NumPy Euler--Maruyama for ``sigma(x) = [sigma_1 x ... sigma_p x]`` (reference speed)."""
    S = np.asarray(system.sigmas)
    X = np.broadcast_to(x0, (n_paths, system.n)).astype(float).copy()
    out = np.empty((n_paths, len(u_seq) + 1, system.n))
    out[:, 0] = X
    sq = np.sqrt(dt)
    for k, u in enumerate(u_seq):
        for _ in range(n_sub):
            dW = rng.standard_normal((n_paths, S.shape[0])) * sq
            X = X + system.drift_batch(X, u) * dt + sum(dW[:, i, None] * (X @ S[i].T) for i in range(S.shape[0]))
        out[:, k + 1] = X
    return out


def _interleaved(fns: dict, repeats: int) -> dict:
    """Time every function ``repeats`` times in interleaved rounds (A B C A B C ...), so that a change of
    machine load hits all of them alike; returns ``{name: [seconds, ...]}``."""
    out = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t = time.perf_counter()
            fn()
            out[k].append(time.perf_counter() - t)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paths", type=int, default=10_000)
    ap.add_argument("--intervals", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--target", type=float, default=2.0)
    ap.add_argument(
        "--case",
        default="pendulum",
        choices=["pendulum", "dc-motor"],
        help="the target is for the pendulum; the linear DC motor (no drift call) for comparison",
    )
    a = ap.parse_args(argv)
    threads = max(1, min(a.threads, numba.config.NUMBA_NUM_THREADS))
    numba.set_num_threads(threads)
    c = cases.get_case(a.case)
    s, tau, x0 = c.system, c.params["tau"], c.x0
    rng = np.random.default_rng(0)
    u_seq = rng.choice(s.input_grid(c.params["mu"]).ravel(), size=(a.intervals, 1))
    dt = tau / 100
    n_fine = a.intervals * 100
    fns = {}
    for scheme in ("milstein", "euler"):
        for store in (False, True):
            fns[(scheme, store)] = lambda sc=scheme, st=store: simulate_inputs(
                s, u_seq, x0, a.paths, tau, seed=1, dt=dt, scheme=sc, store_fine=st
            )
    fns["numpy"] = lambda: numpy_em(s, u_seq, x0, a.paths, 100, dt, np.random.default_rng(1))
    for fn in fns.values():
        fn()  # warm-up: compile / load the Numba cache, first-touch allocation
    times = _interleaved(fns, max(3, a.repeats))
    med = {k: statistics.median(v) for k, v in times.items()}
    t_np = med["numpy"]
    try:
        load = os.getloadavg()[0]
    except OSError:  # pragma: no cover
        load = float("nan")
    print(
        f"{c.name}: {a.paths} paths x {n_fine} fine steps (dt = {dt:g}), numba threads = {threads}, "
        f"{os.cpu_count()} CPUs, load average {load:.2f}"
    )
    print(f"  NumPy vectorised Euler-Maruyama: median {t_np:.3f} s, min {min(times['numpy']):.3f} s")
    runs = {}
    for key in [k for k in fns if k != "numpy"]:
        scheme, store = key
        t = med[key]
        runs[key] = t
        ok = "OK" if t <= a.target else "SLOW"
        print(
            f"  numba {scheme:8s} store_fine={str(store):5s}: median {t:.3f} s (min {min(times[key]):.3f}), "
            f"{t_np / t:5.2f}x NumPy (min/min {min(times['numpy']) / min(times[key]):5.2f}x), "
            f"{a.paths * n_fine / t / 1e6:6.1f} M path-steps/s  [{ok} vs {a.target:g} s]"
        )
    t_main = runs[("milstein", False)]
    return 0 if t_main <= a.target else 1


if __name__ == "__main__":
    raise SystemExit(main())
