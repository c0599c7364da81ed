"""Numba kernels of the ``successors="all"`` relation (private): the explicit CSR balls and the successor boxes.

Every related successor of a pair is a lattice point within the radius ``R[p]`` (inf-norm) of its computed flow
``Y[p]``: the ball kernels (``ball_count`` / ``ball_fill``) write those rows as CSR, the box kernels write the nearest
successor and a canonical code of the box's offsets around it (:class:`stochabs_nb.abstraction.boxes.SuccessorBoxes`),
and ``box_row_counts`` / ``box_row_fill`` (in :mod:`stochabs_nb._kernels.box_rows`, re-exported) expand boxes back
into rows (equal to ``SuccessorBoxes.to_csr``).  The side
boxes of the pairs whose nearest point lies outside ``[D]_eta``: :mod:`stochabs_nb._kernels.side_boxes`.  Lattice
conventions: :mod:`stochabs_nb._kernels.lattice`.  Re-exported by :mod:`stochabs_nb._kernels.abstraction`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from stochabs_nb._kernels.lattice import BLOCK_STATES as _NB
from stochabs_nb._kernels.lattice import EXACT_LIMIT as _EXACT
from stochabs_nb._kernels.lattice import coords as _coords
from stochabs_nb._kernels.lattice import in_threads as _in_threads
from stochabs_nb._kernels.lattice import round_half_away

# the rows of successor boxes (CSR expansion), in their own module; re-exported under their old home
from stochabs_nb._kernels.box_rows import box_row_counts, box_row_fill, sink_rows  # noqa: F401

__all__ = [
    "ball_count",
    "ball_fill",
    "box_codes",
    "linear_box_codes",
    "BOX_BLOCK",
    "MARK_WORDS",
    "sink_rows",
    "box_row_counts",
    "box_row_fill",
    "BOX_NONE",
    "BOX_CODED",
    "BOX_OUTSIDE",
    "BOX_BAD",
]


# ---------------------------------------------------------------------------------------------
# successors="all": every lattice point within radius R[p] (inf-norm) of Y[p], CSR
# ---------------------------------------------------------------------------------------------
@njit(cache=True)
def _axis_range(yi, r, eta):
    """Integer interval ``lo..hi`` of the k with ``|yi - float(k)*eta| <= r`` (empty: hi < lo)."""
    c = round_half_away(yi / eta)
    m = int(r / eta) + 2
    lo = np.int64(c) - m
    hi = np.int64(c) + m
    while lo <= hi and abs(yi - float(lo) * eta) > r:
        lo += 1
    while hi >= lo and abs(yi - float(hi) * eta) > r:
        hi -= 1
    return lo, hi


@njit(cache=True)
def _ball(y, r, eta, k_lo, shape, strides, is_box, l2s, row, write):
    """Count (and, if ``write``, write into ``row``) the states within ``r`` of ``y``.

    Returns ``(count_inside, any_outside)``.  Written order: ``-1`` first when some lattice
    point of the ball lies outside ``[D]_eta`` (beyond the bounding lattice or in a hole of a
    union), then the states in ascending order.  A non-finite ``y`` gives the row ``[-1]``.
    """
    n = y.shape[0]
    lo = np.empty(n, np.int64)
    hi = np.empty(n, np.int64)
    for i in range(n):
        if not math.isfinite(y[i]):
            if write:
                row[0] = -1
            return 0, True
        a, b = _axis_range(y[i], r, eta)
        lo[i] = a
        hi[i] = b
        if b < a:
            return 0, False
    cnt = 0
    off = 0
    outside = False
    k = lo.copy()
    for sweep in range(2 if write else 1):
        if sweep == 1:
            if outside:
                row[0] = -1
            off = 1 if outside else 0
            cnt = 0
            for i in range(n):
                k[i] = lo[i]
        while True:
            inside = True
            lat = 0
            for i in range(n):
                kk = k[i] - k_lo[i]
                if kk < 0 or kk >= shape[i]:
                    inside = False
                    break
                lat += kk * strides[i]
            if inside:
                s = lat if is_box else l2s[lat]
                if s < 0:
                    outside = True
                else:
                    if sweep == 1:
                        row[off + cnt] = s
                    cnt += 1
            else:
                outside = True
            # odometer over lo..hi, last axis fastest (C order = ascending states)
            i = n - 1
            while i >= 0:
                k[i] += 1
                if k[i] <= hi[i]:
                    break
                k[i] = lo[i]
                i -= 1
            if i < 0:
                break
    return cnt, outside


@njit(parallel=True, cache=True)
def ball_count(Y, R, eta, k_lo, shape, strides, is_box, l2s, counts):
    """Row lengths of the ``"all"`` relation: states within ``R[p]`` of ``Y[p]`` (+1 for the sink)."""
    dummy = np.empty(1, np.int64)
    for p in prange(Y.shape[0]):
        c, o = _ball(Y[p], R[p], eta, k_lo, shape, strides, is_box, l2s, dummy, False)
        counts[p] = c + (1 if o else 0)


@njit(parallel=True, cache=True)
def ball_fill(Y, R, eta, k_lo, shape, strides, is_box, l2s, indptr, indices):
    """Fill the CSR rows ``indices[indptr[p]:indptr[p+1]]`` (see :func:`_ball` for the order)."""
    for p in prange(Y.shape[0]):
        a = indptr[p]
        b = indptr[p + 1]
        _ball(Y[p], R[p], eta, k_lo, shape, strides, is_box, l2s, indices[a:b], True)


# ---------------------------------------------------------------------------------------------
# successors="all" as boxes (stochabs_nb.abstraction.boxes.SuccessorBoxes): per pair the nearest successor and a
# canonical code of the box's offsets relative to it; no CSR
# ---------------------------------------------------------------------------------------------
#: ``box_codes`` flags: no box (non-finite flow, row ``[-1]``), a box around a state, a box around a point outside
#: ``[D]_eta`` (the side table), a box the code cannot hold (offset beyond the bound, or its centre not related)
BOX_NONE = 0
BOX_CODED = 1
BOX_OUTSIDE = 2
BOX_BAD = 3


@njit(cache=True, inline="always")
def _reach(yi, c, r, eta, m, sign):
    """How many of the lattice offsets ``c + sign * 1 .. c + sign * m`` are within ``r`` of ``yi`` (contiguous).

    The set ``{k : |yi - float(k) * eta| <= r}`` is an interval (``float(k) * eta`` is monotone in ``k`` and so is
    the rounded difference), so when ``c`` belongs to it this count gives the same end as :func:`_axis_range`'s
    search over ``c - m .. c + m``, with the same floating-point test.
    """
    o = 1
    while o <= m and abs(yi - float(c + sign * o) * eta) <= r:
        o += 1
    return o - 1


@njit(parallel=True, cache=True)
def box_codes(Y, R, eta, k_lo, shape, strides, is_box, l2s, bound, succ, codes, flags):
    """Nearest successor, box code and flag of every row of ``Y`` (pairs of one chunk).

    Per axis the centre ``c = round_half_away(y / eta)`` (the nearest lattice point, as
    :func:`~stochabs_nb._kernels.lattice.nearest_state`) and the box ``c - a .. c + b`` of the lattice points within
    ``R[p]`` (the same ends as :func:`_axis_range`); the code is the mixed-radix number of the digits
    ``a * (bound + 1) + b`` (C order, first axis most significant), so it depends on the pair alone.

    Parameters
    ----------
    Y : (P, n) float64 array
        The computed flows.
    R : (P,) float64 array
        The radii (finite).
    eta : float
        Lattice spacing.
    k_lo, shape, strides : int64 arrays
        The bounding lattice.
    is_box : bool
        Box grid or union (``l2s``).
    l2s : int64 array
        ``lattice_to_state`` (unused for a box).
    bound : int
        Largest offset a code holds per side and axis.
    succ : (P,) integer array
        Output: the nearest successor (-1 outside ``[D]_eta`` or for a non-finite flow).
    codes : (P,) uint8/uint16/uint32 array
        Output: the code (0 where ``succ`` is -1).
    flags : (P,) int8 array
        Output: ``BOX_NONE``, ``BOX_CODED``, ``BOX_OUTSIDE`` or ``BOX_BAD``.

    Returns
    -------
    None
    """
    n = Y.shape[1]
    base = bound + 1
    for p in prange(Y.shape[0]):
        r = R[p]
        m = int(r / eta) + 2
        lat = np.int64(0)
        inside = True
        finite = True
        code = np.int64(0)
        bad = False
        for i in range(n):
            yi = Y[p, i]
            q = yi / eta
            if not math.isfinite(q):
                finite = False
                break
            c = np.int64(round_half_away(q))
            if not abs(yi - float(c) * eta) <= r:
                bad = True
            a = _reach(yi, c, r, eta, m, -1)
            b = _reach(yi, c, r, eta, m, 1)
            if a > bound or b > bound:
                bad = True
            code = code * (base * base) + (a * base + b)
            kk = c - k_lo[i]
            if kk < 0 or kk >= shape[i]:
                inside = False
            else:
                lat += kk * strides[i]
        if not finite:
            succ[p] = -1
            codes[p] = 0
            flags[p] = BOX_NONE
            continue
        s = np.int64(-1)
        if inside:
            s = lat if is_box else l2s[lat]
        succ[p] = s
        if s < 0:
            codes[p] = 0
            flags[p] = BOX_OUTSIDE
        elif bad:
            codes[p] = 0
            flags[p] = BOX_BAD
        else:
            codes[p] = code
            flags[p] = BOX_CODED


@njit(cache=True, inline="always")
def _count_within(yi, c, r, eta, m, sign):
    """``sum_{o=1..m} [|yi - float(c + sign o) eta| <= r]``: branch-free, equal to :func:`_reach` when ``c`` is within
    ``r`` (the related offsets form an interval around ``c``)."""
    t = 0
    for o in range(1, m + 1):
        t += 1 if abs(yi - float(c + sign * o) * eta) <= r else 0
    return t


@njit(cache=True, inline="always")
def _side_code2(y0, y1, eta, lo0, hi0, lo1, hi1, sw):
    """The encoded side box (``linear_box_codes``'s ``enc``) of a two-axis pair with flow ``(y0, y1)``: the nearest
    point's offsets (the rounding of the fast pass, the same operations) clipped to ``-2 .. shape + 1``; -1 for a
    non-finite flow."""
    q0 = y0 / eta
    b0 = np.floor(abs(q0) + 0.5)
    k0 = b0 if q0 >= 0 else -b0
    q1 = y1 / eta
    b1 = np.floor(abs(q1) + 0.5)
    k1 = b1 if q1 >= 0 else -b1
    if not (math.isfinite(q0) & math.isfinite(q1)):
        return np.int64(-1)
    e0 = min(max(k0 - lo0, -2.0), hi0 - lo0 + 2.0) + 2.0
    e1 = min(max(k1 - lo1, -2.0), hi1 - lo1 + 2.0) + 2.0
    return -np.int64(2.0 + e0 * sw + e1)


def linear_box_codes(
    start, stop, is_box, s2l, l2s, k_lo, shape, strides, eta, Ad, C, r, bound, succ, codes, sinks, marks=None, enc=None
):
    """Fused ``linear_flow_chunk`` + :func:`box_codes` for a linear system (one radius ``r``), without the flows.

    The flow of pair ``(s, j)`` is computed with the operations of :func:`linear_flow_chunk` (``A_d x`` summed once
    per state, then ``+ c_j``), the nearest successor and the canonical code as :func:`box_codes` (the box ends
    counted branch-free over the ``m = int(r / eta) + 2`` offsets of :func:`_axis_range`'s search), vectorised over
    blocks of states (:func:`_linear_box_rows`).  ``succ`` and ``codes`` are the ``(stop - start, k)`` blocks.  A
    pair whose nearest point lies outside ``[D]_eta`` gets ``succ = -1`` and code 0 (its box:
    :func:`linear_side_boxes`).  A lattice whose integer multiples are not exact in float64 (``|k| >= 2^52``) takes
    the per-pair kernel (:func:`_linear_box_pairs`).  ``sinks[b]`` counts the pairs with successor -1 among the
    states ``start + b * BOX_BLOCK ..`` (``sinks`` has ``ceil((stop - start) / BOX_BLOCK)`` entries).  ``marks``
    (optional, ``MARK_WORDS`` uint64 words per block): bit ``t % 64`` of word ``t // 64`` of block ``b`` is set when
    state ``start + b * BOX_BLOCK + t`` has a pair with successor -1 (:func:`linear_side_blocks` visits only those).

    ``enc`` (optional, a one-entry int64 array; on return 1 if the chunk was encoded, else 0): ask for the side boxes
    of the two-axis fast path to be left *encoded* in the outputs (:func:`side_decode` then writes them and restores
    ``succ = -1`` and code 0; nothing else may read the outputs in between).  A pair with a finite flow whose nearest
    point lies outside ``[D]_eta`` gets ``succ = -(2 + (e_0 + 2) (shape_1 + 4) + (e_1 + 2))`` with ``e_i`` its
    nearest point's offset ``k_i - k_lo_i`` clipped to ``-2 .. shape_i + 1`` and its code the usual digits of the
    offsets +-1; its clipped side box is ``clip(e_i - a_i, -1, shape_i) .. clip(e_i + b_i, -1, shape_i)``: the
    fast ends of :func:`linear_side_blocks`, from the same floating-point tests on the same flow, without computing
    the flow again.  Used only where :func:`linear_side_blocks` would take its fast ends and the encoding fits
    ``succ``'s dtype.

    Returns
    -------
    int
        The number of pairs with a state successor whose box the code cannot hold (0 for every accepted build).
    """
    lo = np.asarray(k_lo, dtype=np.int64)
    hi = lo + np.asarray(shape, dtype=np.int64)
    total = int(np.prod(np.asarray(shape, dtype=np.float64)))
    m = int(r / eta) + 2
    exact = max(int(np.max(np.abs(lo))), int(np.max(np.abs(hi)))) + m < _EXACT and total < _EXACT
    if marks is None:
        marks = np.empty(sinks.shape[0] * MARK_WORDS, np.uint64)
    e = np.zeros(1, np.int64)
    if enc is not None and lo.size == 2:
        # the largest code of the encoding must fit succ's dtype
        span = float(shape[0] + 4) * float(shape[1] + 4) + 2.0
        e[0] = 1 if span < float(np.iinfo(succ.dtype).max) else 0
    args = (start, stop, is_box, s2l, l2s, k_lo, shape, strides, eta, Ad, C, r, bound, succ, codes, sinks, marks, e)
    if exact and succ.flags.c_contiguous and codes.flags.c_contiguous and C.flags.c_contiguous:
        nbad = _box_rows_in_threads(*args)
    else:
        e[0] = 0
        nbad = int(_linear_box_pairs_k(*args[:-1]))
    if enc is not None:
        enc[0] = e[0]
    return nbad


#: states per block of the linear box kernels (the unit of their ``sinks`` counts)
BOX_BLOCK = _NB
#: uint64 words of sink marks per block (one bit per state)
MARK_WORDS = _NB // 64
assert MARK_WORDS * 64 == _NB


@njit(cache=True, inline="always")
def _store_marks(sk, L, marks, w0):
    """Bit ``t`` of the block's marks (words from ``w0``) set where ``sk[t] != 0``, ``t < L``."""
    for w in range(MARK_WORDS):
        word = np.uint64(0)
        for b in range(64):
            t = w * 64 + b
            if t < L and sk[t] != 0:
                word |= np.uint64(1) << np.uint64(b)
        marks[w0 + w] = word


def _linear_box_rows(start, stop, is_box, s2l, l2s, k_lo, shape, strides, eta, Ad, C, r, bound, succ, codes, sinks):
    """:func:`_linear_box_rows_k` without the sink marks (the form the tests compare with :func:`_linear_box_pairs`)."""
    marks = np.empty(sinks.shape[0] * MARK_WORDS, np.uint64)
    return _linear_box_rows_k(
        start,
        stop,
        is_box,
        s2l,
        l2s,
        k_lo,
        shape,
        strides,
        eta,
        Ad,
        C,
        r,
        bound,
        succ,
        codes,
        sinks,
        marks,
        np.zeros(1, np.int64),
    )


def _linear_box_pairs(start, stop, is_box, s2l, l2s, k_lo, shape, strides, eta, Ad, C, r, bound, succ, codes, sinks):
    """:func:`_linear_box_pairs_k` without the sink marks."""
    marks = np.empty(sinks.shape[0] * MARK_WORDS, np.uint64)
    return _linear_box_pairs_k(
        start, stop, is_box, s2l, l2s, k_lo, shape, strides, eta, Ad, C, r, bound, succ, codes, sinks, marks
    )


def _box_rows_in_threads(start, stop, *args):
    """:func:`_linear_box_rows_k` over pieces of whole blocks in threads (:func:`~.lattice.in_threads`)."""
    lead, (succ, codes, sinks, marks, enc) = args[:-5], args[-5:]

    def work(a, b):
        i0, i1 = (a - start) // _NB, -(-(b - start) // _NB)
        e = enc.copy()
        o = (
            succ[a - start : b - start],
            codes[a - start : b - start],
            sinks[i0:i1],
            marks[i0 * MARK_WORDS : i1 * MARK_WORDS],
        )
        return int(_linear_box_rows_k(a, b, *lead, *o, e)), int(e[0])

    res = _in_threads(start, stop, _NB, work)
    enc[0] = res[0][1]  # the same decision in every piece (it depends on the lattice and the radius alone)
    return sum(r[0] for r in res)


@njit(nogil=True, cache=True)
def _linear_box_rows_k(
    start, stop, is_box, s2l, l2s, k_lo, shape, strides, eta, Ad, C, r, bound, succ, codes, sinks, marks, enc
):
    """The kernel of :func:`linear_box_codes`: per block of states, per input, per axis one pass over the lanes.

    The operations of :func:`_linear_box_pairs` on floats: the rounded ``kf`` is an exact integer (the lattice is
    below 2^52), so ``(kf - o) * eta`` is ``float(c - o) * eta``; a miss of the lattice adds ``-1e300`` to the
    lattice index (negative: the sink, NaN included), a box the code cannot hold adds to ``bad``.
    """
    n = Ad.shape[0]
    k = C.shape[0]
    M = stop - start
    # counting to bound + 1 gives the end when it is within the bound and a count above it otherwise
    m = min(int(r / eta) + 2, bound + 1)
    base = float(bound + 1)
    base2 = base * base
    fb = float(bound)
    lof = np.empty(n)
    hif = np.empty(n)
    stf = np.empty(n)
    for i in range(n):
        lof[i] = float(k_lo[i])
        hif[i] = float(k_lo[i] + shape[i] - 1)
        stf[i] = float(strides[i])
    W = shape[n - 1]
    kl = k_lo[n - 1]
    T = np.empty((n, W))
    for i in range(n):
        av = Ad[i, n - 1]
        for t in range(W):
            T[i, t] = av * (float(t + kl) * eta)
    # bound 1 with 0.5 eta < r < 1.5 eta (every accepted build: r <= 1.25 eta): for a pair whose nearest point is
    # on the lattice (|k| <= K) the computed |y - k eta| is within eta (0.5 + (2K + 3) 2^-53) of the exact one's
    # bound, so the centre is always within r and the offsets +-2 never are (the float tests give the same
    # booleans): only the offsets +-1 are tested and nothing is bad; the other pairs' codes are not stored
    kmax = 0.0
    for i in range(n):
        kmax = max(kmax, abs(lof[i]), abs(hif[i]))
    slack = (2.0 * kmax + 8.0) * 2.0**-52 + 2.0**-30
    fast = m == 2 and bound == 1 and r > eta * (0.5 + slack) and r < eta * (1.5 - slack)
    # two axes in the fast window (the DC motor): both axes fused in one pass per input, the code and the lattice
    # index as integers (the same values: the float sums of the per-axis passes are exact integers here)
    fast2 = fast and n == 2
    # the encoded side boxes (linear_box_codes's enc): only where linear_side_blocks takes its fast ends (its
    # window, with its own kmax over the nearest points within m2 + 1 steps of the lattice)
    m2 = int(r / eta) + 2
    kmax2 = 0.0
    for i in range(n):
        kmax2 = max(kmax2, abs(lof[i]) + m2 + 1, abs(hif[i]) + m2 + 1)
    slack2 = (2.0 * kmax2 + 8.0) * 2.0**-52 + 2.0**-30
    side_fast = kmax2 < 2.0**50 and r > eta * (0.5 + slack2) and r < eta * (1.5 - slack2)
    encode = fast2 and side_fast and enc[0] == 1
    enc[0] = 1 if encode else 0
    sw = float(shape[n - 1] + 4)
    nblocks = (M + _NB - 1) // _NB
    nbad = 0
    # the block scratch allocated once per call (every entry a block reads is written first in that block; the sink
    # flags sk are cleared per block): no allocator calls and fresh pages per block
    x = np.empty(n)
    acc = np.empty((n, _NB))
    latf = np.empty(_NB)
    codef = np.empty(_NB)
    badf = np.empty(_NB)
    cnt = np.empty(_NB)
    kfs = np.empty(_NB)
    ys = np.empty(_NB)
    sbuf = np.empty((k, _NB), succ.dtype)
    cbuf = np.empty((k, _NB), codes.dtype)
    sk = np.empty(_NB, np.int64)
    lt = np.empty(_NB, np.int64)
    cd = np.empty(_NB, np.int64)
    pre = np.empty(n)
    for blk in range(nblocks):
        r0 = blk * _NB
        L = min(M, r0 + _NB) - r0
        for t in range(_NB):
            sk[t] = 0
        # A_d x as linear_flow_chunk sums it, ((0 + A[i,0] x_0) + ...) + A[i,n-1] x_{n-1}: the bracket once per
        # lattice row, the last product from the column table T (the nearest kernel's scheme, the same sums)
        prev = np.int64(-2)
        col = np.int64(0)
        for t in range(L):
            s_ = start + r0 + t
            lat = np.int64(s_) if is_box else np.int64(s2l[s_])
            if lat == prev + 1 and col + 1 < W:
                col += 1
            else:
                _coords(s_, is_box, s2l, k_lo, shape, eta, x)
                col = lat % W
                for i in range(n):
                    v = 0.0
                    for l in range(n - 1):
                        v += Ad[i, l] * x[l]
                    pre[i] = v
            prev = lat
            for i in range(n):
                acc[i, t] = pre[i] + T[i, col]
        bad_blk = 0
        sink_blk = 0
        for j in range(k):
            if fast2:
                sb = sbuf[j]
                cb = cbuf[j]
                a0r = acc[0]
                a1r = acc[1]
                c0 = C[j, 0]
                c1 = C[j, 1]
                lo0, hi0, s0, lo1, hi1, s1 = lof[0], hif[0], stf[0], lof[1], hif[1], stf[1]
                ns_ = 0
                if is_box:
                    # one pass: the lattice index is the successor, a miss the sink (its code kept for the encoding)
                    for t in range(L):
                        y0 = a0r[t] + c0
                        q0 = y0 / eta
                        b0 = np.floor(abs(q0) + 0.5)
                        k0 = b0 if q0 >= 0 else -b0
                        y1 = a1r[t] + c1
                        q1 = y1 / eta
                        b1 = np.floor(abs(q1) + 0.5)
                        k1 = b1 if q1 >= 0 else -b1
                        ok = (k0 >= lo0) & (k0 <= hi0) & (k1 >= lo1) & (k1 <= hi1)
                        v = np.int64((k0 - lo0) * s0 + (k1 - lo1) * s1) if ok else np.int64(-1)
                        d0 = (2 if abs(y0 - (k0 - 1.0) * eta) <= r else 0) + (
                            1 if abs(y0 - (k0 + 1.0) * eta) <= r else 0
                        )
                        d1 = (2 if abs(y1 - (k1 - 1.0) * eta) <= r else 0) + (
                            1 if abs(y1 - (k1 + 1.0) * eta) <= r else 0
                        )
                        e = 1 if v < 0 else 0
                        sb[t] = v
                        cb[t] = d0 * 4 + d1
                        ns_ += e
                        sk[t] |= e
                    # the sink pairs: the encoded side box (encode; the flow computed again with the same operations,
                    # the same values) or -1 with code 0
                    if ns_:
                        for t in range(L):
                            if sb[t] < 0:
                                sv = np.int64(-1)
                                if encode:
                                    sv = _side_code2(a0r[t] + c0, a1r[t] + c1, eta, lo0, hi0, lo1, hi1, sw)
                                sb[t] = sv
                                if sv == -1:
                                    cb[t] = 0
                else:
                    for t in range(L):
                        y0 = a0r[t] + c0
                        q0 = y0 / eta
                        b0 = np.floor(abs(q0) + 0.5)
                        k0 = b0 if q0 >= 0 else -b0
                        y1 = a1r[t] + c1
                        q1 = y1 / eta
                        b1 = np.floor(abs(q1) + 0.5)
                        k1 = b1 if q1 >= 0 else -b1
                        ok = (k0 >= lo0) & (k0 <= hi0) & (k1 >= lo1) & (k1 <= hi1)
                        lt[t] = np.int64((k0 - lo0) * s0 + (k1 - lo1) * s1) if ok else -1
                        d0 = (2 if abs(y0 - (k0 - 1.0) * eta) <= r else 0) + (
                            1 if abs(y0 - (k0 + 1.0) * eta) <= r else 0
                        )
                        d1 = (2 if abs(y1 - (k1 - 1.0) * eta) <= r else 0) + (
                            1 if abs(y1 - (k1 + 1.0) * eta) <= r else 0
                        )
                        cd[t] = d0 * 4 + d1
                    for t in range(L):
                        v = lt[t]
                        sv = l2s[v] if v >= 0 else np.int64(-1)
                        e = 1 if sv < 0 else 0
                        if encode and sv < 0:
                            sv = _side_code2(a0r[t] + c0, a1r[t] + c1, eta, lo0, hi0, lo1, hi1, sw)
                        sb[t] = sv
                        cb[t] = cd[t] if sv != -1 else 0
                        ns_ += e
                        sk[t] |= e
                sink_blk += ns_
                continue
            for t in range(L):
                latf[t] = 0.0
                codef[t] = 0.0
                badf[t] = 0.0
            for i in range(n):
                c = C[j, i]
                lo = lof[i]
                hi = hif[i]
                sf = stf[i]
                ai = acc[i]
                if fast:
                    for t in range(L):
                        y = ai[t] + c
                        q = y / eta
                        a0 = np.floor(abs(q) + 0.5)
                        kf = a0 if q >= 0 else -a0
                        inside = (kf >= lo) & (kf <= hi)
                        latf[t] += (kf - lo) * sf if inside else -1e300
                        m1 = abs(y - (kf - 1.0) * eta) <= r
                        p1 = abs(y - (kf + 1.0) * eta) <= r
                        codef[t] = codef[t] * 4.0 + ((2.0 if m1 else 0.0) + (1.0 if p1 else 0.0))
                    continue
                if m == 2:
                    # bound 1 (every accepted build): the offsets -2 .. 2 in one pass, in registers
                    for t in range(L):
                        y = ai[t] + c
                        q = y / eta
                        a0 = np.floor(abs(q) + 0.5)
                        kf = a0 if q >= 0 else -a0
                        inside = (kf >= lo) & (kf <= hi)
                        latf[t] += (kf - lo) * sf if inside else -1e300
                        pc = abs(y - kf * eta) <= r
                        m1 = abs(y - (kf - 1.0) * eta) <= r
                        m2 = abs(y - (kf - 2.0) * eta) <= r
                        p1 = abs(y - (kf + 1.0) * eta) <= r
                        p2 = abs(y - (kf + 2.0) * eta) <= r
                        am = (1.0 if m1 else 0.0) + (1.0 if m2 else 0.0)
                        bp = (1.0 if p1 else 0.0) + (1.0 if p2 else 0.0)
                        badf[t] += 0.0 if (pc & (am <= fb) & (bp <= fb)) else 1.0
                        codef[t] = codef[t] * base2 + (am * base + bp)
                    continue
                for t in range(L):
                    y = ai[t] + c
                    q = y / eta
                    a0 = np.floor(abs(q) + 0.5)
                    kf = a0 if q >= 0 else -a0
                    inside = (kf >= lo) & (kf <= hi)
                    latf[t] += (kf - lo) * sf if inside else -1e300
                    badf[t] += 0.0 if abs(y - kf * eta) <= r else 1.0
                    ys[t] = y
                    kfs[t] = kf
                for sgn in (-1.0, 1.0):
                    for t in range(L):
                        cnt[t] = 0.0
                    for o in range(1, m + 1):
                        of = sgn * o
                        for t in range(L):
                            cnt[t] += 1.0 if abs(ys[t] - (kfs[t] + of) * eta) <= r else 0.0
                    if sgn < 0:
                        for t in range(L):
                            badf[t] += 1.0 if cnt[t] > fb else 0.0
                            codef[t] = codef[t] * base2 + cnt[t] * base
                    else:
                        for t in range(L):
                            badf[t] += 1.0 if cnt[t] > fb else 0.0
                            codef[t] += cnt[t]
            sb = sbuf[j]
            cb = cbuf[j]
            if fast and is_box:
                # branch-free (vectorised): nothing is bad, a miss (negative or NaN) is the sink
                ns_ = 0
                for t in range(L):
                    v = latf[t]
                    ins = v >= 0.0
                    sb[t] = np.int64(v if ins else -1.0)
                    cb[t] = np.int64(codef[t] if ins else 0.0)
                    e = 0 if ins else 1
                    ns_ += e
                    sk[t] |= e
                sink_blk += ns_
                continue
            for t in range(L):
                v = latf[t]
                sv = np.int64(-1)
                if v >= 0.0:
                    sv = np.int64(v) if is_box else l2s[np.int64(v)]
                ok = badf[t] == 0.0
                if sv >= 0 and not ok:
                    bad_blk += 1
                if sv < 0:
                    sink_blk += 1
                    sk[t] = 1
                sb[t] = sv
                cb[t] = np.int64(codef[t]) if (sv >= 0 and ok) else 0
        nbad += bad_blk
        sinks[blk] = sink_blk
        _store_marks(sk, L, marks, blk * MARK_WORDS)
        sf_ = sbuf.reshape(-1)
        cf_ = cbuf.reshape(-1)
        so = succ[r0 : r0 + L].reshape(-1)
        co = codes[r0 : r0 + L].reshape(-1)
        for t in range(L):
            for j in range(k):
                so[np.uint64(t * k + j)] = sf_[np.uint64(j * _NB + t)]
                co[np.uint64(t * k + j)] = cf_[np.uint64(j * _NB + t)]
    return nbad


@njit(parallel=True, cache=True)
def _linear_box_pairs_k(
    start, stop, is_box, s2l, l2s, k_lo, shape, strides, eta, Ad, C, r, bound, succ, codes, sinks, marks
):
    """Per-pair form of :func:`linear_box_codes` (integer lattice arithmetic; any lattice, any layout)."""
    n = Ad.shape[0]
    k = C.shape[0]
    m = min(int(r / eta) + 2, bound + 1)
    base = bound + 1
    nb = (stop - start + _NB - 1) // _NB
    nbad = 0
    for blk in prange(nb):
        x = np.empty(n)
        acc = np.empty(n)
        sk = np.zeros(_NB, np.int64)
        bad_blk = 0
        sink_blk = 0
        for rr in range(blk * _NB, min(stop - start, blk * _NB + _NB)):
            _coords(start + rr, is_box, s2l, k_lo, shape, eta, x)
            for i in range(n):
                v = 0.0
                for l in range(n):
                    v += Ad[i, l] * x[l]
                acc[i] = v
            for j in range(k):
                lat = np.int64(0)
                inside = True
                code = np.int64(0)
                ok = True
                for i in range(n):
                    yi = acc[i] + C[j, i]
                    q = yi / eta
                    if not math.isfinite(q):
                        inside = False
                        break
                    c = np.int64(round_half_away(q))
                    kk = c - k_lo[i]
                    inside = inside & (kk >= 0) & (kk < shape[i])
                    lat += kk * strides[i]
                    a = _count_within(yi, c, r, eta, m, -1)
                    b = _count_within(yi, c, r, eta, m, 1)
                    ok = ok & (abs(yi - float(c) * eta) <= r) & (a <= bound) & (b <= bound)
                    code = code * (base * base) + (a * base + b)
                s = np.int64(-1)
                if inside:
                    s = lat if is_box else l2s[lat]
                if s >= 0 and not ok:
                    bad_blk += 1
                if s < 0:
                    sink_blk += 1
                    sk[rr - blk * _NB] = 1
                succ[rr, j] = s
                codes[rr, j] = code if (s >= 0 and ok) else 0
        nbad += bad_blk
        sinks[blk] = sink_blk
        _store_marks(sk, min(stop - start, blk * _NB + _NB) - blk * _NB, marks, blk * MARK_WORDS)
    return nbad
