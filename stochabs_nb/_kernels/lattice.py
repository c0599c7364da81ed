"""Numba primitives of the origin-aligned lattice ``[R^n]_eta`` (private): coordinates and nearest-point rounding.

The conventions are those of :class:`stochabs_nb.sets.grid.Grid`: state ``s`` of a box grid has lattice index ``s``
(``state_to_lattice[s]`` for a union), its integer multiples ``k`` are the C-order unravelling of the lattice index
over ``shape`` plus ``k_lo`` and its coordinates are ``float(k) * eta``; the nearest lattice point of ``y`` is
``k_i = sign(y_i / eta) * floor(|y_i / eta| + 0.5)`` (round half away from zero), and it is a state when every
``k_i - k_lo_i`` lies in ``0 .. shape_i - 1`` (and, for a union, the lattice cell maps to a state).
:func:`nearest_state` is the one implementation of this rounding called by the kernels; ``Grid.nearest`` computes the
same in NumPy (tested equal, ``tests/test_abstraction.py``).  The linear nearest kernel's block rounding
(``_kernels/abstraction.py: _linear_nearest_rows``) writes the same operations out, vectorised over blocks of states,
for speed: a change of the rule here must be made there too (``tests/test_linear_kernel_equivalence.py`` fails
otherwise, against a NumPy reference of this rule).

Numba's on-disk cache keys a kernel on its own file only: after a change here, delete the ``__pycache__`` entries of
the kernels that call these functions (``_kernels/abstraction.py``, ``_kernels/flow.py``) or touch those files.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["coords", "round_half_away", "nearest_state", "BLOCK_STATES", "EXACT_LIMIT", "in_threads"]

#: states per prange block of the linear kernels (the nearest rows and the successor boxes: their scratch
#: ``n x BLOCK_STATES`` flows stay in L1/L2)
BLOCK_STATES = 512
#: the lattice (``|k|``, ``k_lo``, ``k_lo + shape``) must be exact in float64 for the float-domain bounds check
EXACT_LIMIT = float(1 << 52)


def in_threads(start, stop, block, work):
    """``work(a, b)`` over pieces of ``start .. stop`` (whole ``block``-state blocks from ``start``) in threads.

    Numba's number of threads (1: one call in this thread); two pieces per thread, so a thread whose core is busy
    with another process holds up at most a quarter of the range.  The kernels called are serial and ``nogil``
    (``parallel=True`` costs seconds more of compiling on a cold start, and its barrier spins on a loaded machine);
    every state's outputs depend on the state alone, so the pieces give the same values bit for bit.

    Parameters
    ----------
    start, stop : int
        The range of states.
    block : int
        Piece boundaries are ``start`` plus multiples of ``block``.
    work : callable
        ``work(a, b)`` for a piece ``a .. b``.

    Returns
    -------
    list
        The results of ``work`` in the order of the pieces.
    """
    import numba

    m = stop - start
    t = max(1, min(int(numba.get_num_threads()), m // (4 * block)))
    if t == 1:
        return [work(start, stop)]
    per = -(-(-(-m // (2 * t))) // block) * block
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=t) as pool:
        futs = [pool.submit(work, a, min(stop, a + per)) for a in range(start, stop, per)]
        return [f.result() for f in futs]


@njit(cache=True, inline="always")
def coords(s, is_box, s2l, k_lo, shape, eta, x):
    """Coordinates ``k * eta`` of state ``s`` into ``x`` (``Grid.points``, same operations).

    Parameters
    ----------
    s : int
        State index.
    is_box : bool
        The grid is a box (state = lattice index) or a union (``s2l`` maps states to lattice cells).
    s2l : int64 array
        ``state_to_lattice`` (unused for a box).
    k_lo, shape : int64 arrays
        Lowest integer multiple and lattice extent per axis.
    eta : float
        Lattice spacing.
    x : (n,) float64 array
        Output.

    Returns
    -------
    None
    """
    n = x.shape[0]
    lat = s if is_box else s2l[s]
    # C order: last axis fastest; repeated divmod by the strides like Grid.multi_index
    rem = lat
    st = 1
    for i in range(n):
        st *= shape[i]
    for i in range(n):
        st //= shape[i]
        q = rem // st
        rem -= q * st
        x[i] = float(q + k_lo[i]) * eta


@njit(cache=True, inline="always")
def round_half_away(q):
    """``sign(q) floor(|q| + 0.5)``: the nearest integer of ``q``, halves away from zero.

    Parameters
    ----------
    q : float
        A finite value.

    Returns
    -------
    int
        The rounded value (``math.floor`` gives an int64 under Numba).
    """
    a = math.floor(abs(q) + 0.5)
    return a if q >= 0 else -a


@njit(cache=True, inline="always")
def nearest_state(y, eta, k_lo, shape, strides, is_box, l2s):
    """State of the nearest lattice point of ``y`` if it lies in ``[D]_eta``, else -1 (``Grid.nearest``).

    Parameters
    ----------
    y : (n,) float64 array
        The point; a non-finite coordinate gives -1.
    eta : float
        Lattice spacing.
    k_lo, shape, strides : int64 arrays
        Lowest integer multiple, extent and C-order strides of the bounding lattice.
    is_box : bool
        The grid is a box (state = lattice index) or a union (``l2s`` maps lattice cells to states, -1 in holes).
    l2s : int64 array
        ``lattice_to_state`` (unused for a box).

    Returns
    -------
    int
        The state, or -1.
    """
    n = y.shape[0]
    lat = 0
    for i in range(n):
        q = y[i] / eta
        if not math.isfinite(q):
            return -1
        k = round_half_away(q)
        kk = k - k_lo[i]
        if kk < 0 or kk >= shape[i]:
            return -1
        lat += np.int64(kk) * strides[i]
    if is_box:
        return lat
    return l2s[lat]
