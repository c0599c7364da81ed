"""Numba kernels behind :func:`stochabs_nb.abstraction.abstract` (the symbolic model ``S_q(Sigma)``, eq `T2`).

Private module.  Every kernel works on one *chunk* of states ``start .. stop`` of a
:class:`~stochabs_nb.grid.Grid` and runs ``prange`` over the states (or state-input
pairs) of that chunk; there is no Python loop over states.  All kernels are compiled
with ``parallel=True, cache=True``.

Lattice conventions are those of :mod:`stochabs_nb.sets.grid`, implemented once in
:mod:`stochabs_nb._kernels.lattice` (coordinates ``float(k) * eta``, the nearest lattice point by rounding half away
from zero), so that the NumPy reference (``tests/reference_abstraction.py``) agrees bit for bit for linear systems.

This module holds the linear-system kernels, the rounding of computed flows to states and the vectorisable ``vsin`` /
``vcos`` of the lane-wise drift; the ``"all"`` relation (its balls and successor boxes) lives in
:mod:`stochabs_nb._kernels.relation` (its side table: :mod:`stochabs_nb._kernels.side_boxes`) and is re-exported
here.  The Dormand--Prince kernels live in
:mod:`stochabs_nb._kernels.flow` and are re-exported here (``ST_*``, ``DRIFT_TYPE``, ``get_*_kernel``, ...).
"""

from __future__ import annotations

import math
import struct

import numpy as np
from numba import njit, prange

from stochabs_nb._kernels.flow import (
    DRIFT_TYPE,
    LANES,
    LANES_TYPE,
    RIG_FIELDS,
    ST_BOUND,
    ST_ESCAPED,  # noqa: F401
    ST_NAN,
    ST_OK,
    ST_REGION,
    ST_STEPS,
    _dp45,
    drift_signature,
    get_dp45_grid_kernel,
    get_dp45_points_kernel,
    get_fixed_grid_kernel,
    get_fixed_points_kernel,
    lanes_signature,
)
from stochabs_nb._kernels.lattice import coords as _coords
from stochabs_nb._kernels.lattice import nearest_state as _nearest
from stochabs_nb._kernels.lattice import BLOCK_STATES as _NB
from stochabs_nb._kernels.lattice import EXACT_LIMIT as _EXACT
from stochabs_nb._kernels.lattice import in_threads as _in_threads
from stochabs_nb._kernels.lattice import round_half_away
from stochabs_nb._kernels.relation import (  # the "all" relation, re-exported under its old home
    BOX_BAD,
    BOX_BLOCK,
    BOX_CODED,
    BOX_NONE,
    BOX_OUTSIDE,
    MARK_WORDS,
    ball_count,
    ball_fill,
    box_codes,
    box_row_counts,
    box_row_fill,
    linear_box_codes,
    sink_rows,
)
from stochabs_nb._kernels.side_boxes import (  # the side boxes, re-exported with the rest of the "all" relation
    linear_side_blocks,
    linear_side_boxes,
    side_boxes,
    side_decode,
)

__all__ = [
    "DRIFT_TYPE",
    "drift_signature",
    "linear_nearest_chunk",
    "linear_flow_chunk",
    "round_chunk",
    "ball_count",
    "ball_fill",
    "box_codes",
    "linear_box_codes",
    "linear_side_boxes",
    "linear_side_blocks",
    "side_decode",
    "BOX_BLOCK",
    "MARK_WORDS",
    "sink_rows",
    "side_boxes",
    "box_row_counts",
    "box_row_fill",
    "BOX_NONE",
    "BOX_CODED",
    "BOX_OUTSIDE",
    "BOX_BAD",
    "get_dp45_grid_kernel",
    "get_dp45_points_kernel",
    "ST_OK",
    "ST_STEPS",
    "ST_NAN",
    "ST_ESCAPED",
    "ST_REGION",
    "ST_BOUND",
    "RIG_FIELDS",
    "LANES_TYPE",
    "lanes_signature",
    "vsin",
    "vcos",
    "get_fixed_grid_kernel",
    "get_fixed_points_kernel",
]


# ---------------------------------------------------------------------------------------------
# linear systems: exact discretisation xi(tau) = A_d x + B_d u
# ---------------------------------------------------------------------------------------------
# states per prange block of :func:`_linear_nearest_rows` (the scratch ``n x _NB`` flows stay in L1/L2) and the
# float64-exact lattice limit of the float-domain bounds check: :mod:`stochabs_nb._kernels.lattice`


def linear_nearest_chunk(start, stop, is_box, s2l, l2s, k_lo, shape, strides, eta, Ad, C, out):
    """Nearest-grid successors of states ``start..stop`` for every input; ``out`` is the ``(stop-start, k)`` block.

    ``y = A_d x + c_j`` with ``c_j = B_d u_j`` (rows of ``C``), accumulated as
    ``((0 + A_d[i,0] x_0) + A_d[i,1] x_1 + ...) + c_j[i]`` and rounded by
    :func:`~stochabs_nb._kernels.lattice.nearest_state`'s rule: bit for bit the result of the former per-pair
    kernel (:func:`_linear_nearest_chunk_ref`), computed by :func:`_linear_nearest_rows` with the same floating-point
    operations in the same order, only without recomputing what they share (the prefix over the slow axes per
    lattice row, the fastest-axis products per lattice column, the state's sum over the inputs).  A lattice whose
    integer multiples are not exact in float64 (``|k| >= 2^52``) or a non-contiguous ``out`` takes the reference
    kernel.

    Parameters
    ----------
    start, stop : int
        The chunk of states.
    is_box : bool
        Box grid (state = lattice index) or union (``s2l``, ``l2s``).
    s2l, l2s : int64 arrays
        ``state_to_lattice`` and ``lattice_to_state`` (unused for a box).
    k_lo, shape, strides : int64 arrays
        Lowest integer multiple, extent and C-order strides of the bounding lattice.
    eta : float
        Lattice spacing.
    Ad : (n, n) float64 array
        ``A_d``.
    C : (k, n) float64 array
        ``B_d u_j``.
    out : (stop - start, k) integer array
        Output: the successor states, -1 outside ``[D]_eta``.

    Returns
    -------
    None
    """
    lo = np.asarray(k_lo, dtype=np.int64)
    hi = lo + np.asarray(shape, dtype=np.int64)
    total = int(np.prod(np.asarray(shape, dtype=np.float64)))
    exact = max(int(np.max(np.abs(lo))), int(np.max(np.abs(hi)))) < _EXACT and total < _EXACT
    if not (exact and out.flags.c_contiguous and C.flags.c_contiguous):
        _linear_nearest_chunk_ref(start, stop, is_box, s2l, l2s, k_lo, shape, strides, eta, Ad, C, out)
    else:
        _rows_in_threads(start, stop, (is_box, s2l, l2s, k_lo, shape, strides, eta, Ad, C), out)


def _rows_in_threads(start, stop, args, out):
    """:func:`_linear_nearest_rows` over ranges of whole ``_NB``-state blocks in Numba's number of threads.

    The kernel is serial and ``nogil`` (:func:`~stochabs_nb._kernels.lattice.in_threads`); every state's row of
    ``out`` depends only on the state, so the ranges give the same values bit for bit.
    """
    _in_threads(start, stop, _NB, lambda a, b: _linear_nearest_rows(a, b, *args, out[a - start : b - start]))


@njit(nogil=True, cache=True)
def _linear_nearest_rows(start, stop, is_box, s2l, l2s, k_lo, shape, strides, eta, Ad, C, out):
    """The kernel of :func:`linear_nearest_chunk`: the same operations as the reference, shared work hoisted.

    The flow's ``i``-th coordinate is ``((0 + A[i,0] x_0) + ... + A[i,n-2] x_{n-2}) + A[i,n-1] x_{n-1}``: the
    bracket (``pre``) is constant along a lattice row (the fastest axis) and ``A[i,n-1] x_{n-1}`` depends only on
    the column (``T``, computed once per chunk), so a state costs one addition per axis and a pair one addition per
    axis before the rounding.  The rounding is branch-free over a block of states (vectorised): ``q = y / eta``,
    ``a = floor(|q| + 0.5)``, ``k = a if q >= 0 else -a`` (the operations of ``round_half_away``), the bounds checked
    on the float ``k`` (exact integers here: ``|k_lo|, |k_lo + shape| < 2^52``; NaN and +-inf fail both
    comparisons, as the reference's ``isfinite`` test), the lattice index accumulated in float64 (exact below
    ``2^53``), a miss adding ``-1e300`` so that the sum is negative (two axes: one fused pass per input).  Each
    block's table is transposed into ``out``'s rows at the end (contiguous stores).
    """
    n = Ad.shape[0]
    k = C.shape[0]
    m = stop - start
    W = shape[n - 1]
    kl = k_lo[n - 1]
    T = np.empty((n, W))
    for i in range(n):
        a = Ad[i, n - 1]
        for t in range(W):
            T[i, t] = a * (float(t + kl) * eta)
    lof = np.empty(n)
    hif = np.empty(n)
    stf = np.empty(n)
    for i in range(n):
        lof[i] = float(k_lo[i])
        hif[i] = float(k_lo[i] + shape[i] - 1)
        stf[i] = float(strides[i])
    nblocks = (m + _NB - 1) // _NB
    for blk in range(nblocks):
        r0 = blk * _NB
        L = min(m, r0 + _NB) - r0
        x = np.empty(n)
        pre = np.empty(n)
        acc = np.empty((n, _NB))
        latf = np.empty(_NB)
        ibuf = np.empty((k, _NB), out.dtype)
        prev = np.int64(-2)
        t = np.int64(0)
        for r in range(L):
            s = start + r0 + r
            lat = np.int64(s) if is_box else np.int64(s2l[s])
            if lat == prev + 1 and t + 1 < W:
                t += 1
            else:
                _coords(s, is_box, s2l, k_lo, shape, eta, x)
                t = lat % W
                for i in range(n):
                    v = 0.0
                    for l in range(n - 1):
                        v += Ad[i, l] * x[l]
                    pre[i] = v
            prev = lat
            for i in range(n):
                acc[i, r] = pre[i] + T[i, t]
        if n == 2:
            # the two axes fused (one pass per input, no accumulator traffic); the same operations per axis
            a0 = acc[0]
            a1 = acc[1]
            lo0, hi0, s0, lo1, hi1 = lof[0], hif[0], stf[0], lof[1], hif[1]
            for j in range(k):
                c0 = C[j, 0]
                c1 = C[j, 1]
                ib = ibuf[j]
                lt = latf.view(np.int64)  # the lattice index (a union's may exceed out's dtype)
                for r in range(L):
                    q0 = (a0[r] + c0) / eta
                    b0 = np.floor(abs(q0) + 0.5)
                    k0 = b0 if q0 >= 0 else -b0
                    q1 = (a1[r] + c1) / eta
                    b1 = np.floor(abs(q1) + 0.5)
                    k1 = b1 if q1 >= 0 else -b1
                    ok = (k0 >= lo0) & (k0 <= hi0) & (k1 >= lo1) & (k1 <= hi1)
                    lt[r] = np.int64((k0 - lo0) * s0 + (k1 - lo1)) if ok else -1
                if is_box:
                    for r in range(L):
                        ib[r] = lt[r]
                else:
                    for r in range(L):
                        v = lt[r]
                        ib[r] = l2s[v] if v >= 0 else -1
        else:
            for j in range(k):
                for r in range(L):
                    latf[r] = 0.0
                for i in range(n):
                    c = C[j, i]
                    lo = lof[i]
                    hi = hif[i]
                    sf = stf[i]
                    ai = acc[i]
                    for r in range(L):
                        q = (ai[r] + c) / eta
                        a = np.floor(abs(q) + 0.5)
                        kf = a if q >= 0 else -a
                        inside = (kf >= lo) & (kf <= hi)
                        latf[r] += (kf - lo) * sf if inside else -1e300
                ib = ibuf[j]
                if is_box:
                    for r in range(L):
                        v = latf[r]
                        ib[r] = np.int64(v) if v >= 0.0 else -1
                else:
                    for r in range(L):
                        v = latf[r]
                        ib[r] = l2s[np.int64(v)] if v >= 0.0 else -1
        # transpose the block into the (state, input) rows of out: contiguous stores
        ibf = ibuf.reshape(-1)
        outf = out[r0 : r0 + L].reshape(-1)
        for r in range(L):
            for j in range(k):
                outf[np.uint64(r * k + j)] = ibf[np.uint64(j * _NB + r)]  # unsigned: no wraparound test


@njit(parallel=True, cache=True)
def _linear_nearest_chunk_ref(start, stop, is_box, s2l, l2s, k_lo, shape, strides, eta, Ad, C, out):
    """Previous nearest kernel (private reference of :func:`linear_nearest_chunk`; tests and the benchmark).

    A full matrix-vector product and :func:`~stochabs_nb._kernels.lattice.nearest_state` per pair.

    ``y = A_d x + c_j`` with ``c_j = B_d u_j`` (rows of ``C``), accumulated as
    ``((0 + A_d[i,0] x_0) + A_d[i,1] x_1 + ...) + c_j[i]``; ``out`` is the ``(stop-start, k)``
    block of the successor table.
    """
    n = Ad.shape[0]
    k = C.shape[0]
    m = stop - start
    nblocks = (m + 255) // 256
    for blk in prange(nblocks):
        x = np.empty(n)
        y = np.empty(n)
        for r in range(blk * 256, min(m, blk * 256 + 256)):
            _coords(start + r, is_box, s2l, k_lo, shape, eta, x)
            for j in range(k):
                for i in range(n):
                    acc = 0.0
                    for l in range(n):
                        acc += Ad[i, l] * x[l]
                    y[i] = acc + C[j, i]
                out[r, j] = _nearest(y, eta, k_lo, shape, strides, is_box, l2s)


@njit(parallel=True, cache=True)
def linear_flow_chunk(start, stop, is_box, s2l, k_lo, shape, eta, Ad, C, Y):
    """``Y[r*k + j] = A_d x_{start+r} + c_j`` (same operations as :func:`linear_nearest_chunk`)."""
    n = Ad.shape[0]
    k = C.shape[0]
    for r in prange(stop - start):
        x = np.empty(n)
        acc = np.empty(n)
        _coords(start + r, is_box, s2l, k_lo, shape, eta, x)
        # A_d x once per state (the same sums for every input)
        for i in range(n):
            v = 0.0
            for l in range(n):
                v += Ad[i, l] * x[l]
            acc[i] = v
        for j in range(k):
            p = r * k + j
            for i in range(n):
                Y[p, i] = acc[i] + C[j, i]


@njit(parallel=True, cache=True)
def round_chunk(Y, eta, k_lo, shape, strides, is_box, l2s, out):
    """``out[p] = nearest state of Y[p]`` (-1 outside ``[D]_eta`` or for a non-finite row)."""
    for p in prange(Y.shape[0]):
        out[p] = _nearest(Y[p], eta, k_lo, shape, strides, is_box, l2s)


# ---------------------------------------------------------------------------------------------
# nonlinear systems, fast path: lock-step fixed-step Dormand--Prince 5(4) over blocks of lanes
# ---------------------------------------------------------------------------------------------
# Branch-free double-precision sin / cos that LLVM can vectorise (no SVML here, and libm's
# scalar sin was the bottleneck of the adaptive kernel).  Reduction x = k pi + r with
# k = round(x / pi) and a three-part Cody--Waite pi (PI1, PI2 hold 26 significant bits, so
# k * PI1 and k * PI2 are exact for |k| < 2^27, i.e. |x| < 4e8; PI3 carries the bits of pi
# beyond math.pi); then the Taylor series of sin (through r^19) and cos (through r^20) on
# |r| <= pi/2 (truncation < 3e-16) and the sign (-1)^k.  NaN for |x| > 1e8 (and non-finite
# x), so that the fixed-step kernel falls back to the adaptive one there.  Measured maximum
# absolute error against np.sin / np.cos on 1e7 points of [-100, 100]: 4.4e-16 / 3.3e-16, on
# 1e6 points of [-1e8, 1e8]: 3.3e-16 / 3.1e-16
# (asserted <= 1e-14 in tests/test_abstraction.py).  Numba's math.floor returns an integer,
# so np.floor (float) is used.
def _split26(v):
    b = struct.unpack("<Q", struct.pack("<d", v))[0] & ~((1 << 27) - 1)
    return struct.unpack("<d", struct.pack("<Q", b))[0]


_PI1 = _split26(math.pi)
_PI2 = _split26(math.pi - _PI1)
# math.pi is pi rounded to a double; pi - math.pi = 1.2246467991473532e-16 goes into PI3
_PI3 = ((math.pi - _PI1) - _PI2) + 1.2246467991473532e-16
_INV_PI = 1.0 / math.pi
_SC = tuple((-1.0) ** i / math.factorial(2 * i + 1) for i in range(10))  # r, r^3, ..., r^19
_CC = tuple((-1.0) ** i / math.factorial(2 * i) for i in range(11))  # 1, r^2, ..., r^20
(_S0, _S1, _S2, _S3, _S4, _S5, _S6, _S7, _S8, _S9) = _SC
(_C0, _C1, _C2, _C3, _C4, _C5, _C6, _C7, _C8, _C9, _C10) = _CC


@njit(cache=True, inline="always")
def vsin(x):
    """Branch-free ``sin(x)`` (absolute error <= 1e-14 for |x| <= 1e8; NaN for larger or non-finite x)."""
    k = np.floor(x * _INV_PI + 0.5)
    r = ((x - k * _PI1) - k * _PI2) - k * _PI3
    r2 = r * r
    p = _S9
    p = p * r2 + _S8
    p = p * r2 + _S7
    p = p * r2 + _S6
    p = p * r2 + _S5
    p = p * r2 + _S4
    p = p * r2 + _S3
    p = p * r2 + _S2
    p = p * r2 + _S1
    s = r + r * (r2 * p)
    sg = 1.0 - 2.0 * (k - 2.0 * np.floor(k * 0.5))
    # NaN beyond the accurate range: the fixed-step kernel then falls back to the adaptive one
    return sg * s if abs(x) <= 1e8 else np.nan


@njit(cache=True, inline="always")
def vcos(x):
    """Branch-free ``cos(x)`` (absolute error <= 1e-14 for |x| <= 1e8; NaN for larger or non-finite x)."""
    k = np.floor(x * _INV_PI + 0.5)
    r = ((x - k * _PI1) - k * _PI2) - k * _PI3
    r2 = r * r
    p = _C10
    p = p * r2 + _C9
    p = p * r2 + _C8
    p = p * r2 + _C7
    p = p * r2 + _C6
    p = p * r2 + _C5
    p = p * r2 + _C4
    p = p * r2 + _C3
    p = p * r2 + _C2
    p = p * r2 + _C1
    c = 1.0 + r2 * p
    sg = 1.0 - 2.0 * (k - 2.0 * np.floor(k * 0.5))
    return sg * c if abs(x) <= 1e8 else np.nan


@njit(parallel=False, cache=True)
def vsin_array(x, out):
    """``out[i] = vsin(x[i])`` (tests)."""
    for i in range(x.shape[0]):
        out[i] = vsin(x[i])


@njit(parallel=False, cache=True)
def vcos_array(x, out):
    """``out[i] = vcos(x[i])`` (tests)."""
    for i in range(x.shape[0]):
        out[i] = vcos(x[i])
