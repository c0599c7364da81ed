"""Benchmark: the nearest linear kernel (issue 12 item 3) against the previous kernel and a NumPy copy.

Run as ``NUMBA_NUM_THREADS=2 python benchmarks/bench_linear_kernel.py [--rounds N] [--grids 1,4]``.

The DC motor (``stochabs_nb.studies.cases.dc_motor()``, tau = 0.01, mu = 0.1: 11 inputs) on the paper grid
(eta = 0.01: 1001^2 states) and a 4x larger one (eta = 0.005: 2001^2 states).  Per grid and round, interleaved:

* ``new``: :func:`stochabs_nb._kernels.abstraction.linear_nearest_chunk` over the whole grid in the chunks of the
  ``"nearest"`` build (``abstraction.linear.nearest_chunk_states``; the kernel calls only: the discretisation, the
  bound and the output array are set up before the clock starts), with the build's dynamic prange scheduling;
* ``old``: the previous kernel, kept as the private reference ``_linear_nearest_chunk_ref``, in the plan's chunks
  (the build before), and ``old_bigchunks``: the same kernel in the new build's chunks (the kernel change alone);
* ``copy``: ``np.copyto`` of an array of the output's size and dtype into another (the bandwidth floor: the kernel
  writes this many bytes; a copy also reads them);
* ``fresh``: the new kernel into a fresh ``np.empty`` (timed with the allocation), as in the build: the first
  touch of the output's pages (page faults, zeroing) is part of ``abstract``'s time but not of ``new``'s;
* ``abstract``: the whole ``abstract(dc, 0.01, eta, 0.1)`` (new kernel).

Printed: medians over the rounds in ns per (state, input) pair (wall, and the process CPU time), the ratios
before/after, kernel alone and after/copy, every table equal to ``abstract``'s, ``os.getloadavg()`` before and
after.  The machine may be shared: compare the ratios (measured in the same rounds) rather than the absolute times;
the process CPU time (all threads) over 2 is what 2 idle cores would take.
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

import numba  # noqa: E402

from stochabs_nb._kernels import abstraction as K  # noqa: E402
from stochabs_nb.abstraction import abstract  # noqa: E402
from stochabs_nb.abstraction import linear as L  # noqa: E402
from stochabs_nb.abstraction.plan import LatticeArgs, plan_build  # noqa: E402
from stochabs_nb.studies.cases import dc_motor  # noqa: E402

TAU, MU = 0.01, 0.1


def _setup(eta):
    """Everything the kernel takes, as ``build_linear`` prepares it (outside the clock)."""
    system = dc_motor().system
    m = abstract(system, TAU, eta, MU, progress=False)
    grid = m.grid
    plan = plan_build(system, TAU, eta, MU)
    la = LatticeArgs(grid)
    Ad, Bd = L._discretise(system, TAU)
    C = L._input_offsets(Bd, m.inputs)
    args = (la.is_box, la.s2l, la.l2s, la.k_lo, la.shape, la.strides, grid.eta, Ad, C)
    return system, grid, plan.chunk_states, L.nearest_chunk_states(plan.chunk_states, C.shape[0]), args, m.successors


def _run_kernel(fn, N, cs, args, out):
    """The chunk loop of ``build_linear`` (dynamic prange scheduling, chunks of 4 blocks, as ``_Chunks``)."""
    old = numba.get_parallel_chunksize()
    numba.set_parallel_chunksize(4)
    try:
        t, c = time.perf_counter(), time.process_time()
        for a in range(0, N, cs):
            b = min(a + cs, N)
            fn(a, b, *args, out[a:b])
        return time.perf_counter() - t, time.process_time() - c
    finally:
        numba.set_parallel_chunksize(old)


def main(argv=None):
    """Run the benchmark (see the module docstring).

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments.

    Returns
    -------
    dict
        Per grid factor: the medians in ns per pair (``new``, ``old``, ``copy``, ``abstract``).
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds (median over them), default 5")
    ap.add_argument("--grids", default="1,4", help="grid factors: 1 = eta 0.01 (1001^2), 4 = eta 0.005 (2001^2)")
    a = ap.parse_args(argv)
    print(f"numba threads: {numba.get_num_threads()}  load before: {os.getloadavg()}")
    results = {}
    for f in [int(v) for v in a.grids.split(",")]:
        eta = {1: 0.01, 4: 0.005, 16: 0.0025}[f]
        system, grid, cs, cs_new, args, succ = _setup(eta)
        N, k = succ.shape
        pairs = N * k
        # (kernel, states per call): the previous build (old kernel, plan chunks), the old kernel in the new build's
        # chunks (the kernel change alone) and the build now (new kernel, build_linear's "nearest" chunks)
        runs = {
            "old": (K._linear_nearest_chunk_ref, cs),
            "old_bigchunks": (K._linear_nearest_chunk_ref, cs_new),
            "new": (K.linear_nearest_chunk, cs_new),
        }
        outs = {name: np.empty_like(succ) for name in runs}
        src, dst = np.ones_like(succ), np.empty_like(succ)
        np.copyto(dst, src)
        for name, (fn, c) in runs.items():  # warm-up (compiled / cache loaded)
            _run_kernel(fn, min(N, c), c, args, outs[name])
        ts = {name: [] for name in [*runs, "fresh", "copy", "abstract"]}
        cpu = {name: [] for name in runs}
        same = True
        for r in range(a.rounds):
            order = list(runs) if r % 2 == 0 else list(runs)[::-1]
            for name in order:
                fn, c = runs[name]
                w, p = _run_kernel(fn, N, c, args, outs[name])
                ts[name].append(w)
                cpu[name].append(p)
                same = same and np.array_equal(outs[name], succ)
            t = time.perf_counter()
            fresh = np.empty_like(succ)  # as build_linear: the kernel first-touches the output's pages
            _run_kernel(K.linear_nearest_chunk, N, cs_new, args, fresh)
            ts["fresh"].append(time.perf_counter() - t)
            del fresh
            t = time.perf_counter()
            np.copyto(dst, src)
            ts["copy"].append(time.perf_counter() - t)
            t = time.perf_counter()
            abstract(system, TAU, eta, MU, progress=False)
            ts["abstract"].append(time.perf_counter() - t)
        med = {name: statistics.median(v) / pairs * 1e9 for name, v in ts.items()}
        cmed = {name: statistics.median(v) / pairs * 1e9 for name, v in cpu.items()}
        results[f] = med
        print(
            f"\nDC motor {grid.shape[0]}x{grid.shape[1]} x {k} inputs = {pairs / 1e6:.1f} M pairs "
            f"(eta={eta:g}, output {succ.dtype}, {succ.nbytes / 2**20:.0f} MiB; states per call: plan {cs}, "
            f"nearest build {cs_new}), medians of {a.rounds} rounds, wall ns/pair (process CPU ns/pair):"
        )
        for name, label in [
            ("old", "old kernel, plan chunks (before)"),
            ("old_bigchunks", "old kernel, new chunks"),
            ("new", "new kernel, new chunks (after)"),
        ]:
            print(f"  {label:34s} {med[name]:7.2f}  ({cmed[name]:5.2f} cpu)   {statistics.median(ts[name]):.3f} s")
        t_fr = statistics.median(ts["fresh"])
        print(f"  {'new kernel into a fresh np.empty':34s} {med['fresh']:7.2f}            {t_fr:.3f} s")
        print(f"  {'numpy copy (the floor)':34s} {med['copy']:7.2f}            {statistics.median(ts['copy']):.3f} s")
        t_abs = statistics.median(ts["abstract"])
        print(f"  {'abstract() whole (after)':34s} {med['abstract']:7.2f}            {t_abs:.3f} s")
        print(
            f"  before/after {med['old'] / med['new']:.2f}x   kernel alone {med['old_bigchunks'] / med['new']:.2f}x   "
            f"after/copy {med['new'] / med['copy']:.2f}x   target after <= 2.5 ns/pair: "
            f"{'met' if med['new'] <= 2.5 else 'not met'}   tables identical to abstract(): {same}"
        )
        print("  rounds (s): " + "  ".join(f"{n}=" + ",".join(f"{t:.3f}" for t in v) for n, v in ts.items()))
        print(f"  load: {os.getloadavg()}")
    return results


if __name__ == "__main__":
    main()
