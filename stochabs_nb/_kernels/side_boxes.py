"""Numba kernels of the successor boxes' side table (private): the pairs whose nearest point lies outside ``[D]_eta``.

A pair of the ``successors="all"`` relation whose nearest lattice point is not a state keeps its box in the side table
of :class:`stochabs_nb.abstraction.boxes.SuccessorBoxes` (lattice coordinates relative to ``k_lo``, clipped to ``-1 ..
shape``).  The linear build finds them after :func:`~stochabs_nb._kernels.relation.linear_box_codes` (its sink counts
per block and sink marks per state): :func:`side_decode` where that kernel left them encoded, otherwise
:func:`linear_side_blocks`; :func:`linear_side_boxes` is the per-pair form (tests), :func:`side_boxes` the form on
computed flows (nonlinear systems).  Split from :mod:`stochabs_nb._kernels.relation` (its interval searches
``_axis_range`` and ``_reach`` are used here); re-exported by :mod:`stochabs_nb._kernels.abstraction`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from stochabs_nb._kernels.lattice import BLOCK_STATES as _NB
from stochabs_nb._kernels.lattice import coords as _coords
from stochabs_nb._kernels.lattice import in_threads as _in_threads
from stochabs_nb._kernels.lattice import round_half_away
from stochabs_nb._kernels.relation import MARK_WORDS, _axis_range, _reach

__all__ = ["linear_side_blocks", "side_decode", "linear_side_boxes", "side_boxes"]


@njit(cache=True, inline="always")
def _axis_ends(yi, r, eta):
    """:func:`_axis_range`'s ends, searched outwards from the nearest lattice point when it is within ``r``.

    The related ``k`` form an interval (see :func:`_reach`), so when the centre ``c`` belongs to it the counts of
    :func:`_reach` (capped at ``m``, where :func:`_axis_range` starts) give the same ends with the same floating-point
    tests; otherwise :func:`_axis_range` itself.
    """
    c = np.int64(round_half_away(yi / eta))
    if not abs(yi - float(c) * eta) <= r:
        return _axis_range(yi, r, eta)
    m = int(r / eta) + 2
    return c - _reach(yi, c, r, eta, m, -1), c + _reach(yi, c, r, eta, m, 1)


def linear_side_blocks(offsets, succ, start, is_box, s2l, k_lo, shape, eta, Ad, C, r, rows, lo, hi, finite, marks=None):
    """:func:`linear_side_boxes` of the pairs with successor -1, found block by block (``BOX_BLOCK`` states).

    ``offsets`` is the exclusive prefix sum of the ``sinks`` counts of :func:`linear_box_codes` (one more entry);
    ``succ`` the flat successors of the chunk; ``rows[t]`` receives the flat pair (relative to ``start``) of entry
    ``t``, ``lo`` / ``hi`` / ``finite`` as for :func:`linear_side_boxes`, the boxes already clipped to ``-1 ..
    shape`` per axis (the canonical side boxes of :func:`stochabs_nb.abstraction.ranges.canonical_side_boxes`).
    Only the blocks with sinks are visited, and in them the states whose bit is set in ``marks``
    (:func:`linear_box_codes`; default every state); their ``A_d x`` are summed as :func:`_linear_box_rows` sums
    them (the same operations as ``linear_flow_chunk``: the bracket once per lattice row, the last product from the
    column table), so a sink pair costs one addition per axis before its box ends.  Radii within ``0.5 .. 1.5``
    lattice steps (every accepted build) take the fast ends (two tests per axis, a flow far beyond the lattice
    straight to its clipped slab); others :func:`_axis_ends`.  A finite flow beyond ``2^63`` lattice steps gets
    its slab beyond the lattice (the int64 nearest point of :func:`_axis_range` would overflow).
    """
    if marks is None:  # every state of a block with sinks visited
        marks = np.full((offsets.shape[0] - 1) * MARK_WORDS, np.uint64(0xFFFFFFFFFFFFFFFF), np.uint64)
    _linear_side_k(offsets, marks, succ, start, is_box, s2l, k_lo, shape, eta, Ad, C, r, rows, lo, hi, finite)


@njit(parallel=True, cache=True)
def _linear_side_k(offsets, marks, succ, start, is_box, s2l, k_lo, shape, eta, Ad, C, r, rows, lo, hi, finite):
    """The kernel of :func:`linear_side_blocks`: the marked states of the blocks with sinks."""
    n = Ad.shape[0]
    k = C.shape[0]
    P = succ.shape[0]
    W = shape[n - 1]
    kl = k_lo[n - 1]
    T = np.empty((n, W))
    for i in range(n):
        av = Ad[i, n - 1]
        for c in range(W):
            T[i, c] = av * (float(c + kl) * eta)
    # the fast ends (as _linear_box_rows's fast path): with 0.5 eta < r < 1.5 eta, a flow whose nearest point is
    # within m + 1 steps of the lattice (|k| <= K) has its centre related and the offsets +-2 .. +-m not, so its
    # ends are k - [k - 1 related], k + [k + 1 related]; one farther away has both ends beyond -1 (or shape) after
    # the clip, whatever they are (they lie within k +- m)
    m = int(r / eta) + 2
    lof = np.empty(n)
    hif = np.empty(n)
    kmax = 0.0
    for i in range(n):
        lof[i] = float(k_lo[i])
        hif[i] = float(k_lo[i] + shape[i] - 1)
        kmax = max(kmax, abs(lof[i]) + m + 1, abs(hif[i]) + m + 1)
    slack = (2.0 * kmax + 8.0) * 2.0**-52 + 2.0**-30
    fast = kmax < 2.0**50 and r > eta * (0.5 + slack) and r < eta * (1.5 - slack)
    perm = _sink_blocks(offsets)
    for u in prange(perm.shape[0]):
        blk = perm[u]
        t = offsets[blk]
        x = np.empty(n)
        pre = np.empty(n)
        prev = np.int64(-2)
        col = np.int64(0)
        s0 = blk * _NB
        s1 = min(P // k, s0 + _NB)
        for sw in range(s1 - s0):
            if (marks[blk * MARK_WORDS + sw // 64] >> np.uint64(sw % 64)) & np.uint64(1) == np.uint64(0):
                continue  # no sink pair at this state
            s = s0 + sw
            lat = np.int64(start + s) if is_box else np.int64(s2l[start + s])
            if lat == prev + 1 and col + 1 < W:
                col += 1
            else:
                _coords(start + s, is_box, s2l, k_lo, shape, eta, x)
                col = lat % W
                for i in range(n):
                    v = 0.0
                    for l in range(n - 1):
                        v += Ad[i, l] * x[l]
                    pre[i] = v
            prev = lat
            for j in range(k):
                p = s * k + j
                if succ[p] != -1:
                    continue
                rows[t] = p
                fin = True
                for i in range(n):
                    yi = (pre[i] + T[i, col]) + C[j, i]
                    if not math.isfinite(yi / eta):
                        fin = False
                        break
                    if fast:
                        q = yi / eta
                        a0 = np.floor(abs(q) + 0.5)
                        kf = a0 if q >= 0 else -a0
                        if kf < lof[i] - (m + 1):
                            lo[t, i] = -1
                            hi[t, i] = -1
                            continue
                        if kf > hif[i] + (m + 1):
                            lo[t, i] = shape[i]
                            hi[t, i] = shape[i]
                            continue
                        if abs(kf) <= kmax:
                            d = np.int64(kf - lof[i])
                            a1 = d - (1 if abs(yi - (kf - 1.0) * eta) <= r else 0)
                            b1 = d + (1 if abs(yi - (kf + 1.0) * eta) <= r else 0)
                            lo[t, i] = min(max(a1, -1), shape[i])
                            hi[t, i] = min(max(b1, -1), shape[i])
                            continue
                    a, b = _axis_ends(yi, r, eta)
                    # clipped to -1 .. shape (ranges.canonical_side_boxes: the same rows), written once
                    lo[t, i] = min(max(a - k_lo[i], -1), shape[i])
                    hi[t, i] = min(max(b - k_lo[i], -1), shape[i])
                finite[t] = fin
                t += 1


@njit(cache=True)
def _sink_blocks(offsets):
    """The blocks with sinks (``offsets`` increasing there) dealt round-robin into 16 groups laid end to end.

    ``prange`` gives each thread a contiguous range of iterations and the sinks often lie at the ends of the state
    range: every group samples the whole range (no ``get_num_threads`` here: a kernel using it cannot be cached).
    """
    nb = offsets.shape[0] - 1
    cnt = 0
    for b_ in range(nb):
        cnt += 1 if offsets[b_ + 1] > offsets[b_] else 0
    nz = np.empty(cnt, np.int64)
    cnt = 0
    for b_ in range(nb):
        if offsets[b_ + 1] > offsets[b_]:
            nz[cnt] = b_
            cnt += 1
    nth = max(1, min(16, cnt))
    perm = np.empty(cnt, np.int64)
    u = 0
    for r_ in range(nth):
        for v in range(r_, cnt, nth):
            perm[u] = nz[v]
            u += 1
    return perm


def side_decode(offsets, marks, k, succ, codes, shape, rows, lo, hi, finite):
    """The side boxes a chunk's :func:`linear_box_codes` left encoded (``enc``): ``rows``, ``lo``, ``hi``, ``finite``.

    The entries of :func:`linear_side_blocks` (``rows[t]`` the flat pair relative to the chunk, the two-axis boxes
    clipped to ``-1 .. shape``, ``finite[t]`` False for a non-finite flow), decoded from the flat ``succ`` and
    ``codes`` (``k`` inputs per state) of the marked states of the blocks with sinks; there ``succ`` is set back to
    -1 and ``codes`` to 0.  The blocks with sinks in pieces over threads (:func:`~.lattice.in_threads`; a serial
    ``nogil`` kernel: the barrier of a ``prange`` spins while a core serves another process); every block writes
    its own entries, so the pieces give the same values bit for bit.
    """
    blocks = _nonempty_blocks(offsets)

    def work(a, b):
        _side_decode_k(offsets, marks, k, succ, codes, shape, rows, lo, hi, finite, blocks[a:b])

    if blocks.shape[0]:
        _in_threads(0, blocks.shape[0], 1, work)


@njit(cache=True)
def _nonempty_blocks(offsets):
    """The blocks ``b`` with ``offsets[b + 1] > offsets[b]`` (in order)."""
    nb = offsets.shape[0] - 1
    cnt = 0
    for b_ in range(nb):
        cnt += 1 if offsets[b_ + 1] > offsets[b_] else 0
    nz = np.empty(cnt, np.int64)
    cnt = 0
    for b_ in range(nb):
        if offsets[b_ + 1] > offsets[b_]:
            nz[cnt] = b_
            cnt += 1
    return nz


@njit(nogil=True, cache=True)
def _side_decode_k(offsets, marks, k, succ, codes, shape, rows, lo, hi, finite, blocks):
    """:func:`side_decode` over the sink blocks ``blocks`` (serial)."""
    P = succ.shape[0]
    M = P // k
    S0 = shape[0]
    S1 = shape[1]
    sw = S1 + 4
    for u in range(blocks.shape[0]):
        blk = blocks[u]
        t = offsets[blk]
        s0 = blk * _NB
        s1 = min(M, s0 + _NB)
        for q in range(s1 - s0):
            if (marks[blk * MARK_WORDS + q // 64] >> np.uint64(q % 64)) & np.uint64(1) == np.uint64(0):
                continue
            for j in range(k):
                p = (s0 + q) * k + j
                v = np.int64(succ[p])
                if v >= 0:
                    continue
                rows[t] = p
                if v == -1:
                    finite[t] = False
                else:
                    e = -(v + 2)
                    e0 = e // sw - 2
                    e1 = e % sw - 2
                    c = np.int64(codes[p])
                    lo[t, 0] = min(max(e0 - ((c >> 3) & 1), -1), S0)
                    hi[t, 0] = min(max(e0 + ((c >> 2) & 1), -1), S0)
                    lo[t, 1] = min(max(e1 - ((c >> 1) & 1), -1), S1)
                    hi[t, 1] = min(max(e1 + (c & 1), -1), S1)
                    finite[t] = True
                    succ[p] = -1
                    codes[p] = 0
                t += 1


@njit(parallel=True, cache=True)
def linear_side_boxes(rows, start, is_box, s2l, k_lo, shape, eta, Ad, C, r, lo, hi, finite):
    """Boxes (relative to ``k_lo``) of the pairs ``rows`` (flat, relative to state ``start``) of a linear system.

    The flows with the operations of :func:`linear_flow_chunk`, the ends of :func:`_axis_range`; ``finite[t]``
    False for a non-finite flow (no box, the row ``[-1]``).
    """
    n = Ad.shape[0]
    k = C.shape[0]
    for t in prange(rows.shape[0]):
        x = np.empty(n)
        acc = np.empty(n)
        s, j = divmod(rows[t], k)
        _coords(start + s, is_box, s2l, k_lo, shape, eta, x)
        for i in range(n):
            v = 0.0
            for l in range(n):
                v += Ad[i, l] * x[l]
            acc[i] = v
        fin = True
        for i in range(n):
            yi = acc[i] + C[j, i]
            if not math.isfinite(yi / eta):
                fin = False
                break
            a, b = _axis_range(yi, r, eta)
            lo[t, i] = a - k_lo[i]
            hi[t, i] = b - k_lo[i]
        finite[t] = fin


@njit(parallel=True, cache=True)
def side_boxes(Y, R, rows, eta, k_lo, lo, hi):
    """Boxes ``lo[t] .. hi[t]`` (lattice coordinates relative to ``k_lo``) of the rows ``rows[t]`` of ``Y``.

    The ends of :func:`_axis_range` (the side table of pairs whose nearest point lies outside ``[D]_eta``).
    """
    n = Y.shape[1]
    for t in prange(rows.shape[0]):
        p = rows[t]
        for i in range(n):
            a, b = _axis_range(Y[p, i], R[p], eta)
            lo[t, i] = a - k_lo[i]
            hi[t, i] = b - k_lo[i]
