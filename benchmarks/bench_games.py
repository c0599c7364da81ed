"""Game synthesis on ``successors="all"`` against deterministic synthesis on ``"nearest"`` (issue 12, item 2).

Run ``python benchmarks/bench_games.py`` (``--rounds K``, ``--grids paper,coarse``, ``--cache DIR`` to keep the
models between runs, ``--no-profile``, ``--no-csr``, ``--specs "F G W & G Z;F G Z & G F W"``).

For each DC-motor grid (the paper's ``eta = 0.01``: 1001^2 states x 11 inputs; a coarse ``eta = 0.02``) the models
are built once (not timed): ``"nearest"``, ``"all"`` as implicit successor boxes (the default) and the same
``"all"`` relation as an explicit CSR (``with_csr()``, only the CSR kept).  The kernels are loaded
(:func:`stochabs_nb.synthesis.warm_up`), then ``synthesize`` (the case's ``F G W & G Z`` and ``F G Z & G F W``,
whose product is consistent on the whole grid, the case's labels) runs on the three models in interleaved rounds
(nearest, boxes, csr, nearest, boxes, csr, ...).  Printed: the medians, the ratios boxes/nearest (target <= 1.5x)
and csr/nearest, the same for the process CPU time (the kernels are single-threaded: steadier under load), the
transition counts, the load average, and a profile of the boxes synthesis per kernel (median
over the rounds, wall time of each call of :mod:`stochabs_nb._kernels.games` / ``games_boxes`` made by the game;
"glue" = everything else inside ``synthesize``).  The machine may be shared: quote medians and ratios, not single
times.  The game's winning sets and strategies on the boxes and on the CSR are compared (identical), and the game's
winning region is a subset of the deterministic one (every ``"all"`` row holds the nearest successor).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time

import numba
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import stochabs_nb  # noqa: E402
from stochabs_nb import synthesis as S  # noqa: E402
from stochabs_nb._kernels import games as K  # noqa: E402
from stochabs_nb._kernels import games_boxes as KB  # noqa: E402
from stochabs_nb.abstraction import SymbolicModel  # noqa: E402
from stochabs_nb.core.memory import MemoryBudgetError  # noqa: E402
from stochabs_nb.studies import cases  # noqa: E402

GRIDS = {"paper": 0.01, "coarse": 0.02}


def _model(case, eta, mode, cache):
    path = None if cache is None else os.path.join(cache, f"dc_{eta}_{mode}.npz")
    if path is not None and os.path.exists(path):
        return SymbolicModel.load(path)
    m = stochabs_nb.abstract(case.system, tau=0.01, eta=eta, mu=0.1, successors=mode)
    if path is not None:
        os.makedirs(cache, exist_ok=True)
        m.save(path[:-4])
    return m


def _csr_only(m):
    """The same ``"all"`` model with the explicit relation only (the CSR game)."""
    return dataclasses.replace(m.with_csr(), boxes=None)


class _Profile:
    """Wall time of every kernel of :mod:`stochabs_nb._kernels.games` called while active."""

    def __init__(self):
        self.times = {}
        self._orig = {}

    def __enter__(self):
        for mod in (K, KB):
            for name in mod.__all__:
                f = getattr(mod, name)
                if not hasattr(f, "py_func"):
                    continue
                self._orig[(mod, name)] = f

                def wrap(*a, _f=f, _n=name, **kw):
                    t = time.perf_counter()
                    r = _f(*a, **kw)
                    self.times[_n] = self.times.get(_n, 0.0) + time.perf_counter() - t
                    return r

                setattr(mod, name, wrap)
        return self

    def __exit__(self, *exc):
        for (mod, name), f in self._orig.items():
            setattr(mod, name, f)


def run(grid, rounds, cache, profile, spec=None, csr=True):
    case = cases.dc_motor()
    spec = case.spec if spec is None else spec
    eta = GRIDS[grid]
    mn = _model(case, eta, "nearest", cache)
    mb = _model(case, eta, "all", cache)
    models = [("nearest", mn), ("boxes", mb)]
    if csr:
        models.append(("csr", _csr_only(mb)))
    n_near = int(np.count_nonzero(np.asarray(mn.successors) >= 0))
    n_all = int(mb.n_transitions)
    times = {k: [] for k, _ in models}
    cpu = {k: [] for k, _ in models}
    prof = []
    ctrl = {}
    for _ in range(rounds):
        for mode, m in models:
            t, tc = time.perf_counter(), time.process_time()
            c = S.synthesize(m, spec, case.labels)
            times[mode].append(time.perf_counter() - t)
            cpu[mode].append(time.process_time() - tc)
            ctrl[mode] = c
    if profile:
        for _ in range(rounds):
            with _Profile() as p:
                t = time.perf_counter()
                S.synthesize(mb, spec, case.labels)
                total = time.perf_counter() - t
            p.times["glue"] = total - sum(p.times.values())
            prof.append(p.times)
    med = {k: statistics.median(v) for k, v in times.items()}
    mcpu = {k: statistics.median(v) for k, v in cpu.items()}
    print(
        f"dc-motor {grid} grid (eta = {eta}), {spec!r}: {mn.n_states} states x {mn.n_inputs} inputs; "
        f"transitions nearest {n_near / 1e6:.2f} M, all {n_all / 1e6:.2f} M; boxes {mb.boxes.memory_bytes / 2**20:.1f}"
        f" MiB next to the successors' {np.asarray(mb.successors).nbytes / 2**20:.1f} MiB"
    )
    line = (
        f"  synthesize median of {rounds}: nearest {med['nearest']:.3f} s, boxes {med['boxes']:.3f} s"
        f" -> boxes/nearest {med['boxes'] / med['nearest']:.2f}x (target <= 1.5x)"
    )
    if csr:
        line += f"; csr {med['csr']:.3f} s -> csr/nearest {med['csr'] / med['nearest']:.2f}x"
        line += f", csr/boxes {med['csr'] / med['boxes']:.2f}x"
    print(line)
    print(
        f"  CPU time (process, less sensitive to a shared machine) median: nearest {mcpu['nearest']:.3f} s, boxes "
        f"{mcpu['boxes']:.3f} s -> boxes/nearest {mcpu['boxes'] / mcpu['nearest']:.2f}x"
    )
    wa, wn = ctrl["boxes"].winning, ctrl["nearest"].winning
    print(
        f"  winning pairs: nearest {int(wn.sum())}, boxes {int(wa.sum())}; boxes within nearest: "
        f"{bool(np.all(wn[wa])) if wa.shape == wn.shape else 'n/a (automata differ)'}"
    )
    if csr:
        same = np.array_equal(ctrl["csr"].winning, wa) and np.array_equal(ctrl["csr"].strategy, ctrl["boxes"].strategy)
        print(f"  boxes game == csr game (winning sets and strategies): {same}")
    if prof:
        keys = sorted({k for d in prof for k in d}, key=lambda k: -statistics.median([d.get(k, 0.0) for d in prof]))
        parts = ", ".join(f"{k} {statistics.median([d.get(k, 0.0) for d in prof]):.3f}" for k in keys)
        print(f"  profile of 'boxes' (median s): {parts}")
    return med


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--grids", default="coarse,paper")
    ap.add_argument("--cache", default=None, help="directory to save/load the models (built once)")
    ap.add_argument("--no-profile", action="store_true")
    ap.add_argument("--no-csr", action="store_true", help="skip the CSR game (its relation needs ~4x the memory)")
    ap.add_argument(
        "--specs",
        default=";F G Z & G F W",
        help="';'-separated formulas over W, Z (empty = the case's F G W & G Z); the default adds one whose "
        "product is consistent on the whole grid (no pair is pruned: the full predecessor lists)",
    )
    a = ap.parse_args(argv)
    print(f"numba {numba.__version__}, threads {numba.get_num_threads()}, load average {os.getloadavg()}")
    t = S.warm_up()
    print(f"kernels loaded in {t:.1f} s")
    for g in a.grids.split(","):
        for spec in a.specs.split(";"):
            try:
                run(g.strip(), max(1, a.rounds), a.cache, not a.no_profile, spec.strip() or None, not a.no_csr)
            except MemoryBudgetError as exc:  # the shared machine is short of memory now
                print(f"dc-motor {g} grid, {spec!r}: skipped ({exc})")
    print(f"load average at the end {os.getloadavg()}")


if __name__ == "__main__":
    main()
