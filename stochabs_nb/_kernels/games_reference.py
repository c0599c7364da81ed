"""The plain NumPy fixpoint of ``<>[]W & []Z`` (private): the baseline of ``benchmarks/bench_synthesis.py`` and an
independent check of the game kernels in the tests; re-exported by :mod:`stochabs_nb._kernels.games`."""

from __future__ import annotations

import numpy as np

__all__ = ["numpy_fixpoint_reach_stay"]


def numpy_fixpoint_reach_stay(succ, w_mask, z_mask):
    """``<>[]W & []Z`` on a deterministic model by plain NumPy fixpoint iteration.

    The textbook nested fixpoint: ``S = nu X. (W & Z & Pre(X))`` (stay in W∩Z forever), then
    ``R = mu Y. S | (Z & Pre(Y))`` with ``Pre(X) = {x : exists u, succ[x, u] in X}``; every
    iteration is one vectorised sweep over all transitions.  Used only as the baseline of
    ``benchmarks/bench_synthesis.py`` and as an independent check in the tests.
    """
    succ = np.asarray(succ)
    valid = succ >= 0
    safe = np.where(valid, succ, 0)

    def pre(X):
        return np.any(X[safe] & valid, axis=1)

    S = w_mask & z_mask
    while True:
        S2 = S & pre(S)
        if np.array_equal(S2, S):
            break
        S = S2
    R = S.copy()
    while True:
        R2 = R | (z_mask & pre(R))
        if np.array_equal(R2, R):
            break
        R = R2
    return R
