"""Game synthesis on ``successors="all"`` against deterministic synthesis on ``"nearest"`` (issue 12, item 2).

Run ``python benchmarks/bench_games.py`` (``--rounds K``, ``--grids paper,coarse``, ``--cache DIR`` to keep the
models between runs, ``--no-profile``, ``--specs "F G W & G Z;F G Z & G F W"``).

For each DC-motor grid (the paper's ``eta = 0.01``: 1001^2 states x 11 inputs; a coarse ``eta = 0.02``) both models
are built once (not timed), the kernels are loaded (:func:`stochabs_nb.synthesis.warm_up`), then ``synthesize``
(the case's ``F G W & G Z`` and ``F G Z & G F W``, whose product is consistent on the whole grid, the case's
labels) runs on the ``"nearest"`` and on the ``"all"`` model in interleaved rounds
(nearest, all, nearest, all, ...).  Printed: the medians, the ratio all/nearest, the transition counts, the load
average, and a profile of the ``"all"`` synthesis per kernel (median over the rounds, wall time of each call of
:mod:`stochabs_nb._kernels.games` made by the game; "glue" = everything else inside ``synthesize``).  The machine
may be shared: quote medians and ratios, not single times.  The winning sets of both semantics are compared for
consistency (the game's winning region is a subset of the deterministic one: every ``"all"`` row holds the nearest
successor).
"""

from __future__ import annotations

import argparse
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


class _Profile:
    """Wall time of every kernel of :mod:`stochabs_nb._kernels.games` called while active."""

    def __init__(self):
        self.times = {}
        self._orig = {}

    def __enter__(self):
        for name in K.__all__:
            f = getattr(K, name)
            if not hasattr(f, "py_func"):
                continue
            self._orig[name] = f

            def wrap(*a, _f=f, _n=name, **kw):
                t = time.perf_counter()
                r = _f(*a, **kw)
                self.times[_n] = self.times.get(_n, 0.0) + time.perf_counter() - t
                return r

            setattr(K, name, wrap)
        return self

    def __exit__(self, *exc):
        for name, f in self._orig.items():
            setattr(K, name, f)


def run(grid, rounds, cache, profile, spec=None):
    case = cases.dc_motor()
    spec = case.spec if spec is None else spec
    eta = GRIDS[grid]
    mn = _model(case, eta, "nearest", cache)
    ma = _model(case, eta, "all", cache)
    n_near = int(np.count_nonzero(np.asarray(mn.successors) >= 0))
    n_all = int(np.asarray(ma.post_indptr)[-1])
    times = {"nearest": [], "all": []}
    prof = []
    wins = {}
    for _ in range(rounds):
        for mode, m in (("nearest", mn), ("all", ma)):
            t = time.perf_counter()
            c = S.synthesize(m, spec, case.labels)
            times[mode].append(time.perf_counter() - t)
            wins[mode] = c.winning
    if profile:
        for _ in range(rounds):
            with _Profile() as p:
                t = time.perf_counter()
                S.synthesize(ma, spec, case.labels)
                total = time.perf_counter() - t
            p.times["glue"] = total - sum(p.times.values())
            prof.append(p.times)
    med = {k: statistics.median(v) for k, v in times.items()}
    print(
        f"dc-motor {grid} grid (eta = {eta}), {spec!r}: {mn.n_states} states x {mn.n_inputs} inputs; "
        f"transitions nearest {n_near / 1e6:.2f} M, all {n_all / 1e6:.2f} M"
    )
    print(
        f"  synthesize median of {rounds}: nearest {med['nearest']:.3f} s, all {med['all']:.3f} s, "
        f"ratio all/nearest {med['all'] / med['nearest']:.2f}x  (target <= 1.5x)"
    )
    wa, wn = wins["all"], wins["nearest"]
    print(
        f"  winning pairs: nearest {int(wn.sum())}, all {int(wa.sum())}; all within nearest: "
        f"{bool(np.all(wn[wa])) if wa.shape == wn.shape else 'n/a (automata differ)'}"
    )
    if prof:
        keys = sorted({k for d in prof for k in d}, key=lambda k: -statistics.median([d.get(k, 0.0) for d in prof]))
        parts = ", ".join(f"{k} {statistics.median([d.get(k, 0.0) for d in prof]):.3f}" for k in keys)
        print(f"  profile of 'all' (median s): {parts}")
    return med


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--grids", default="coarse,paper")
    ap.add_argument("--cache", default=None, help="directory to save/load the models (built once)")
    ap.add_argument("--no-profile", action="store_true")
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
                run(g.strip(), max(1, a.rounds), a.cache, not a.no_profile, spec.strip() or None)
            except MemoryBudgetError as exc:  # the shared machine is short of memory now
                print(f"dc-motor {g} grid, {spec!r}: skipped ({exc})")
    print(f"load average at the end {os.getloadavg()}")


if __name__ == "__main__":
    main()
