"""Numba kernels expanding successor boxes into rows (private): ``box_row_counts`` / ``box_row_fill`` write the
related successors of a range of pairs as CSR (equal to :meth:`stochabs_nb.abstraction.boxes.SuccessorBoxes.to_csr`),
``sink_rows`` lists the pairs whose successor is the sink.  Moved from :mod:`stochabs_nb._kernels.relation`, which
re-exports them (as does :mod:`stochabs_nb._kernels.abstraction`).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["sink_rows", "box_row_counts", "box_row_fill"]


@njit(parallel=True, cache=True)
def sink_rows(succ):
    """``np.flatnonzero(succ == -1)`` of a 1-D array, in parallel (two passes over blocks of 2^16 entries)."""
    P = succ.shape[0]
    B = 1 << 16
    nb = (P + B - 1) // B
    cnt = np.zeros(nb + 1, np.int64)
    for b in prange(nb):
        c = 0
        for p in range(b * B, min(P, b * B + B)):
            c += 1 if succ[p] == -1 else 0
        cnt[b + 1] = c
    for b in range(nb):
        cnt[b + 1] += cnt[b]
    out = np.empty(cnt[nb], np.int64)
    for b in prange(nb):
        t = cnt[b]
        for p in range(b * B, min(P, b * B + B)):
            if succ[p] == -1:
                out[t] = p
                t += 1
    return out


@njit(cache=True)
def _pair_box(p, k, succ, codes, shapes, opairs, olo, ohi, is_box, s2l, shape, lo, hi):
    """Box of flat pair ``p`` into ``lo``, ``hi`` (relative to ``k_lo``); False for a row ``[-1]`` (no box)."""
    n = lo.shape[0]
    s = succ[p // k, p % k]
    if s >= 0:
        lat = np.int64(s) if is_box else s2l[s]
        c = codes[p // k, p % k]
        st = np.int64(1)
        for i in range(n):
            st *= shape[i]
        for i in range(n):
            st //= shape[i]
            q = lat // st
            lat -= q * st
            lo[i] = q + shapes[c, 0, i]
            hi[i] = q + shapes[c, 1, i]
        return True
    t = np.searchsorted(opairs, p)
    if t < opairs.shape[0] and opairs[t] == p:
        for i in range(n):
            lo[i] = olo[t, i]
            hi[i] = ohi[t, i]
        return True
    return False


@njit(cache=True)
def _box_row(lo, hi, shape, strides, is_box, l2s, row, write):
    """Count (and, if ``write``, write into ``row``) the states of the box ``lo .. hi`` (relative to ``k_lo``).

    Returns ``(count_inside, any_outside)``; the order of ``relation._ball`` (``-1`` first, then ascending states).
    """
    n = lo.shape[0]
    for i in range(n):
        if hi[i] < lo[i]:
            return 0, False
    outside = False
    clo = lo.copy()
    chi = hi.copy()
    for i in range(n):
        if clo[i] < 0:
            clo[i] = 0
            outside = True
        if chi[i] > shape[i] - 1:
            chi[i] = shape[i] - 1
            outside = True
        if chi[i] < clo[i]:  # the whole box lies beyond the lattice: only the sink
            if write:
                row[0] = -1
            return 0, True
    if is_box and not write:
        cnt = np.int64(1)
        for i in range(n):
            cnt *= chi[i] - clo[i] + 1
        return cnt, outside
    if not is_box:
        # the holes of a union are outside too: one counting sweep first
        kk = clo.copy()
        while True:
            lat = np.int64(0)
            for i in range(n):
                lat += kk[i] * strides[i]
            if l2s[lat] < 0:
                outside = True
                break
            i = n - 1
            while i >= 0:
                kk[i] += 1
                if kk[i] <= chi[i]:
                    break
                kk[i] = clo[i]
                i -= 1
            if i < 0:
                break
    off = 0
    if write and outside:
        row[0] = -1
        off = 1
    cnt = np.int64(0)
    kk = clo.copy()
    while True:
        lat = np.int64(0)
        for i in range(n):
            lat += kk[i] * strides[i]
        s = lat if is_box else l2s[lat]
        if s >= 0:
            if write:
                row[off + cnt] = s
            cnt += 1
        i = n - 1
        while i >= 0:
            kk[i] += 1
            if kk[i] <= chi[i]:
                break
            kk[i] = clo[i]
            i -= 1
        if i < 0:
            break
    return cnt, outside


@njit(parallel=True, cache=True)
def box_row_counts(p0, p1, succ, codes, shapes, opairs, olo, ohi, shape, strides, is_box, s2l, l2s, counts):
    """``counts[p - p0]``: the length of the explicit row of pair ``p`` (``SuccessorBoxes.to_csr``), ``p0 <= p < p1``.

    Returns the sum of the counts.
    """
    n = shape.shape[0]
    k = succ.shape[1]
    total = np.int64(0)
    for t in prange(p1 - p0):
        lo = np.empty(n, np.int64)
        hi = np.empty(n, np.int64)
        dummy = np.empty(1, np.int64)
        c = np.int64(1)
        if _pair_box(p0 + t, k, succ, codes, shapes, opairs, olo, ohi, is_box, s2l, shape, lo, hi):
            cnt, o = _box_row(lo, hi, shape, strides, is_box, l2s, dummy, False)
            c = cnt + (1 if o else 0)
        if counts.shape[0]:
            counts[t] = c
        total += c
    return total


@njit(parallel=True, cache=True)
def box_row_fill(p0, p1, succ, codes, shapes, opairs, olo, ohi, shape, strides, is_box, s2l, l2s, indptr, indices):
    """The explicit rows ``indices[indptr[t] - indptr[0] : ...]`` of the pairs ``p0 + t`` (as ``to_csr``)."""
    n = shape.shape[0]
    k = succ.shape[1]
    base = indptr[0]
    for t in prange(p1 - p0):
        lo = np.empty(n, np.int64)
        hi = np.empty(n, np.int64)
        a = indptr[t] - base
        b = indptr[t + 1] - base
        if _pair_box(p0 + t, k, succ, codes, shapes, opairs, olo, ohi, is_box, s2l, shape, lo, hi):
            _box_row(lo, hi, shape, strides, is_box, l2s, indices[a:b], True)
        else:
            indices[a] = -1
