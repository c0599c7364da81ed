"""Drift guards of the simulation kernels (private; split from :mod:`stochabs_nb._kernels.sde`, which re-exports
every name).

A first-class drift called from a compiled kernel cannot pass an exception to it: :func:`guard_drift` and
:func:`guard_rows` wrap a jitted drift so that an exception becomes a non-finite state, which the kernels record.
For a drift cached on disk (:mod:`stochabs_nb._kernels.filecache`) the guards are generated from source and cached
too.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numba import types

from stochabs_nb._kernels import filecache as _filecache

__all__ = []

_a2 = types.float64[:, ::1]
_a1d = types.float64[::1]


def guard_drift(fn):
    """``fn`` (a jitted ``f_into(x, u, out)``) wrapped so that an exception it raises writes NaN into ``out``.

    A first-class function called from a compiled kernel cannot pass an exception to it: the exception stays set in
    the interpreter while the kernel goes on with stale values, and the kernel's return then fails with
    ``SystemError ... returned a result with an exception set``.  The wrapper catches it in compiled code and makes
    the state non-finite, which the kernels record (``bad_step`` / ``bad_x``, flag code 4) and the caller reports.

    Parameters
    ----------
    fn : numba dispatcher
        Compiled with the signature ``void(float64[::1], float64[::1], float64[::1])``.

    Returns
    -------
    numba dispatcher
        The guarded drift, same signature.
    """

    sig = types.void(_a1d, _a1d, _a1d)
    cached = _cached_guard(fn, _GUARD_DRIFT_SRC, sig)
    if cached is not None:
        return cached

    def guarded(x, u, out):
        try:
            fn(x, u, out)
        except Exception:  # noqa: BLE001 - reported by the caller through the non-finite state
            for i in range(out.shape[0]):
                out[i] = np.nan

    return nb.njit(sig, cache=False)(guarded)


# the guards as source, for a drift cached on disk (stochabs_nb._kernels.filecache): the same code as the closures
# of guard_drift / guard_rows, with the drift a global of the generated module, so that they are cached too
_GUARD_DRIFT_SRC = """
def guarded(x, u, out):
    try:
        _stochabs_inner(x, u, out)
    except Exception:
        for i in range(out.shape[0]):
            out[i] = np.nan
"""

_GUARD_ROWS_SRC = """
def guarded(X, U, OUT, k):
    failed = False
    try:
        _stochabs_inner(X, U, OUT, k)
    except Exception:
        failed = True
    if failed:
        n = OUT.shape[1]
        x1 = np.empty((1, X.shape[1]))
        u1 = np.empty((1, U.shape[1]))
        o1 = np.empty((1, n))
        for r in range(k):
            for j in range(X.shape[1]):
                x1[0, j] = X[r, j]
            for j in range(U.shape[1]):
                u1[0, j] = U[r, j]
            ok = True
            try:
                _stochabs_inner(x1, u1, o1, 1)
            except Exception:
                ok = False
            for i in range(n):
                OUT[r, i] = o1[0, i] if ok else np.nan
"""


def _cached_guard(fn, src, sig):
    """The guard of ``fn`` from the on-disk cache when ``fn`` itself came from it (else ``None``)."""
    if getattr(fn, _filecache.KEY_ATTR, None) is None:
        return None
    import ast

    return _filecache.cached_njit(ast.parse(src), "guarded", {"_stochabs_inner": fn, "np": np}, sig)


def guard_rows(fn):
    """``fn`` (a jitted ``f_rows(X, U, OUT, k)``) wrapped like :func:`guard_drift`, row by row on an exception.

    When the block call raises, every row is evaluated again on its own (scratch copies of one row), so that only
    the rows whose evaluation raises get NaN.

    Parameters
    ----------
    fn : numba dispatcher
        Compiled with the signature ``void(float64[:, ::1], float64[:, ::1], float64[:, ::1], int64)``.

    Returns
    -------
    numba dispatcher
        The guarded row-wise drift, same signature.
    """

    sig = types.void(_a2, _a2, _a2, types.int64)
    cached = _cached_guard(fn, _GUARD_ROWS_SRC, sig)
    if cached is not None:
        return cached

    def guarded(X, U, OUT, k):
        failed = False
        try:
            fn(X, U, OUT, k)
        except Exception:  # noqa: BLE001 - retried row by row below
            failed = True
        if failed:
            n = OUT.shape[1]
            x1 = np.empty((1, X.shape[1]))
            u1 = np.empty((1, U.shape[1]))
            o1 = np.empty((1, n))
            for r in range(k):
                for j in range(X.shape[1]):
                    x1[0, j] = X[r, j]
                for j in range(U.shape[1]):
                    u1[0, j] = U[r, j]
                ok = True
                try:
                    fn(x1, u1, o1, 1)
                except Exception:  # noqa: BLE001
                    ok = False
                for i in range(n):
                    OUT[r, i] = o1[0, i] if ok else np.nan

    return nb.njit(sig, cache=False)(guarded)
