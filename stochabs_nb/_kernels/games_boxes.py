"""Numba kernels of the game semantics on implicit successor boxes (private; issue 12).

The ``successors="all"`` relation of a pair ``p`` is the set of lattice points of one axis-aligned box
(:class:`stochabs_nb.abstraction.boxes.SuccessorBoxes`): ``lattice(succ[p]) + shapes[codes[p]]`` when the
nearest successor ``succ[p] >= 0``, a side-table box otherwise.  These kernels solve the same game as the
CSR kernels of :mod:`stochabs_nb._kernels.games` without ever storing the relation:

- the pairs are grouped by their box (:func:`box_groups`: the pairs of one nearest successor ``m`` and one shape
  code share their row; one group per side-table pair): the CSR kernels' counter of a pair is the same at every
  step for every pair of a group, so one counter per (automaton state, group) replaces them (``n_aut x
  n_groups`` counters, not one per transition), and a row is walked as a box (an odometer over the lattice, the
  last axis innermost) once per group;
- the groups whose box holds a state ``t`` are those of the nearest successors ``t - d`` (``d`` in the
  bounding box of the shapes in use) whose shape covers ``d``, plus the side groups listed by state;
- the CSR kernels walk the predecessors of ``t`` in increasing pair order; here the pairs a step of the search
  attracts come group by group, so the controller's attractor collects them and replays them in the CSR order
  (sorted by pair, then automaton state: the order decides the strategy); the environment's attractor, a set
  without a strategy, queues them as they come.  Winning sets and strategies are bit-identical to the CSR game on
  ``SuccessorBoxes.to_csr()``.

Lattice coordinates are relative to ``grid.k_lo`` (``0 .. shape - 1``); ``l2s``/``s2l`` are the union grid's
lattice-to-state / state-to-lattice tables (one dummy entry on a box grid, ``is_box``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "box_groups",
    "box_live",
    "box_attr0_rest",
    "box_attr1_rest",
    "box_choose_stay",
    "box_check_strategy",
]


@njit(cache=True)
def _pair_box(p, succ, codes, shapes, side_pairs, side_lo, side_hi, s2l, is_box, strides, lo, hi):
    """Fill ``lo``/``hi`` with the box of pair ``p``; False when the pair has none (row ``[-1]``)."""
    n = lo.size
    m = succ[p]
    if m >= 0:
        rem = np.int64(m) if is_box else np.int64(s2l[m])
        c = codes[p]
        for i in range(n):
            k = rem // strides[i]
            rem -= k * strides[i]
            lo[i] = k + shapes[c, 0, i]
            hi[i] = k + shapes[c, 1, i]
        return True
    i = np.searchsorted(side_pairs, p)
    if i < side_pairs.size and side_pairs[i] == p:
        for a in range(n):
            lo[a] = side_lo[i, a]
            hi[a] = side_hi[i, a]
        return True
    return False


@njit(cache=True)
def _row_kind(lo, hi, shape, strides, l2s, is_box, idx):
    """0: empty box (empty row, no sink); 1: the row holds the sink; 2: every point is a state."""
    n = lo.size
    for i in range(n):
        if hi[i] < lo[i]:
            return 0
    for i in range(n):
        if lo[i] < 0 or hi[i] >= shape[i]:
            return 1
    if is_box:
        return 2
    # a union: a hole inside the box is the sink
    for i in range(n):
        idx[i] = lo[i]
    last = n - 1
    while True:
        base = 0
        for i in range(last):
            base += idx[i] * strides[i]
        for k in range(lo[last], hi[last] + 1):
            if l2s[base + k] < 0:
                return 1
        i = last - 1
        while i >= 0:
            idx[i] += 1
            if idx[i] <= hi[i]:
                break
            idx[i] = lo[i]
            i -= 1
        if i < 0:
            return 2


@njit(cache=True, inline="always")
def _box_count(q, lo, hi, strides, l2s, is_box, letter, delta, alive0, n_states, idx):
    """``(count, rejects)``: states ``xs`` of the box with ``(delta[q, letter[xs]], xs)`` in ``alive0``, and
    whether some ``xs`` makes the automaton reject (every point of the box is a state)."""
    n = lo.size
    N = n_states
    for i in range(n):
        idx[i] = lo[i]
    last = n - 1
    c = 0
    rej = False
    while True:
        base = 0
        for i in range(last):
            base += idx[i] * strides[i]
        for k in range(lo[last], hi[last] + 1):
            xs = base + k if is_box else l2s[base + k]
            qs = delta[q, letter[xs]]
            if qs < 0:
                rej = True
            elif alive0[qs * N + xs]:
                c += 1
        i = last - 1
        while i >= 0:
            idx[i] += 1
            if idx[i] <= hi[i]:
                break
            idx[i] = lo[i]
            i -= 1
        if i < 0:
            return c, rej


@njit(cache=True)
def _group_by_sort(succ, codes, C, N, M, used_x, n_side, pair_proto):
    """:func:`_group_by_mask` for many shape codes (``C > 64``): a stable counting sort of the pairs by nearest
    successor, then each segment stably sorted by code (pairs increasing within a group)."""
    mcnt = np.zeros(N + 1, np.int64)
    for x in range(N):
        if not used_x[x]:
            continue
        for p in range(x * M, x * M + M):
            m = succ[p]
            if m >= 0:
                mcnt[m + 1] += 1
    for i in range(N):
        mcnt[i + 1] += mcnt[i]
    n_near = mcnt[N]
    # the pairs written as (state, input) in the sort itself (no array of pair indices, no division per pair)
    grp_x = np.empty(n_near + n_side, pair_proto.dtype)
    grp_u = np.empty(n_near + n_side, pair_proto.dtype)
    pcode = np.empty(n_near, codes.dtype)  # the codes along
    fill = mcnt[:-1].copy()
    for x in range(N):
        if not used_x[x]:
            continue
        for u in range(M):
            p = x * M + u
            m = succ[p]
            if m >= 0:
                f = fill[m]
                grp_x[f] = x
                grp_u[f] = u
                pcode[f] = codes[p]
                fill[m] = f + 1
    # each segment stably sorted by code (insertion sort of a short or nearly sorted segment, else a counting sort
    # over the codes, a merge sort when there are very many codes)
    tx = np.empty(64, pair_proto.dtype)
    tu = np.empty(64, pair_proto.dtype)
    tc = np.empty(64, codes.dtype)
    ccnt = np.zeros(max(C, 1) + 1, np.int64)
    for m in range(N):
        a = mcnt[m]
        b = mcnt[m + 1]
        n_desc = 0
        for e in range(a + 1, b):
            if pcode[e] < pcode[e - 1]:
                n_desc += 1
        if n_desc == 0:
            continue
        L = b - a
        if L <= 32:
            for e in range(a + 1, b):
                cx = grp_x[e]
                cu = grp_u[e]
                cc = pcode[e]
                f = e - 1
                while f >= a and pcode[f] > cc:
                    grp_x[f + 1] = grp_x[f]
                    grp_u[f + 1] = grp_u[f]
                    pcode[f + 1] = pcode[f]
                    f -= 1
                grp_x[f + 1] = cx
                grp_u[f + 1] = cu
                pcode[f + 1] = cc
            continue
        if L > tx.size:
            tx = np.empty(2 * L, pair_proto.dtype)
            tu = np.empty(2 * L, pair_proto.dtype)
            tc = np.empty(2 * L, codes.dtype)
        if C <= 4096:
            for e in range(a, b):
                ccnt[np.int64(pcode[e]) + 1] += 1
            for c in range(C):
                ccnt[c + 1] += ccnt[c]
            for e in range(a, b):
                c = np.int64(pcode[e])
                r = ccnt[c]
                tx[r] = grp_x[e]
                tu[r] = grp_u[e]
                tc[r] = pcode[e]
                ccnt[c] = r + 1
            ccnt[:] = 0
        else:
            key = np.empty(L, np.int64)
            for e in range(a, b):
                key[e - a] = np.int64(pcode[e])
            order = np.argsort(key, kind="mergesort")
            for e in range(L):
                tx[e] = grp_x[a + order[e]]
                tu[e] = grp_u[a + order[e]]
                tc[e] = pcode[a + order[e]]
        for e in range(L):
            grp_x[a + e] = tx[e]
            grp_u[a + e] = tu[e]
            pcode[a + e] = tc[e]
    grp_ptr = np.zeros(N + 1, np.int64)
    for m in range(N):
        g = 0
        prev = -1
        for e in range(mcnt[m], mcnt[m + 1]):
            c = np.int64(pcode[e])
            if c != prev:
                g += 1
                prev = c
        grp_ptr[m + 1] = grp_ptr[m] + g
    G_m = grp_ptr[N]
    grp_code = np.empty(G_m, np.int64)
    grp_m = np.empty(G_m, np.int64)
    grp_start = np.empty(G_m + n_side + 1, np.int64)
    g = 0
    for m in range(N):
        prev = -1
        for e in range(mcnt[m], mcnt[m + 1]):
            c = np.int64(pcode[e])
            if c != prev:
                grp_code[g] = c
                grp_m[g] = m
                grp_start[g] = e
                g += 1
                prev = c
    sh = _ushift(M)
    grp_xu = np.empty(n_near + n_side, pair_proto.dtype)
    for e in range(n_near):
        grp_xu[e] = (grp_x[e] << sh) | grp_u[e]
    return grp_ptr, grp_m, grp_code, grp_start, grp_xu, n_near


@njit(cache=True, inline="always")
def _ushift(M):
    """The bits of an input ``0 .. M - 1`` in a group entry ``x << sh | u`` (:func:`box_groups`)."""
    sh = 0
    while (1 << sh) < M:
        sh += 1
    return np.int64(sh)


@njit(cache=True, inline="always")
def _entry_pair(xu, sh, M):
    """The pair index ``x * M + u`` of a group entry ``x << sh | u``."""
    xu = np.int64(xu)
    return (xu >> sh) * M + (xu & ((np.int64(1) << sh) - 1))


@njit(cache=True, inline="always")
def _popcount(v):
    """The number of set bits of a uint64."""
    v = v - ((v >> np.uint64(1)) & np.uint64(0x5555555555555555))
    v = (v & np.uint64(0x3333333333333333)) + ((v >> np.uint64(2)) & np.uint64(0x3333333333333333))
    v = (v + (v >> np.uint64(4))) & np.uint64(0x0F0F0F0F0F0F0F0F)
    return np.int64((v * np.uint64(0x0101010101010101)) >> np.uint64(56))


@njit(cache=True)
def _group_by_mask(succ, codes, N, M, used_x, n_side, pair_proto):
    """The groups of the pairs with a nearest successor, at most 64 shape codes: ``(grp_ptr, grp_m, grp_code,
    grp_start, grp_xu, n_near)`` of :func:`box_groups` (``grp_xu`` with ``n_side`` free entries at
    the end, ``grp_start`` with ``n_side + 1``).

    Three passes over the pairs in memory order: the codes in use by nearest successor (a bit mask per state), the
    size of every group (its index from the mask: the groups of ``m`` by increasing code), the pairs written into
    their group (increasing pair order within a group): a counting sort by group, without sorting any segment.
    """
    one = np.uint64(1)
    mask = np.zeros(N + 1, np.uint64)
    for x in range(N):
        if not used_x[x]:
            continue
        for p in range(x * M, x * M + M):
            m = succ[p]
            if m >= 0:
                mask[m] |= one << np.uint64(codes[p])
    grp_ptr = np.zeros(N + 1, np.int64)
    for m in range(N):
        grp_ptr[m + 1] = grp_ptr[m] + _popcount(mask[m])
    G_m = grp_ptr[N]
    grp_code = np.empty(G_m, np.int64)
    grp_m = np.empty(G_m, np.int64)
    for m in range(N):
        w = mask[m]
        g = grp_ptr[m]
        c = 0
        while w != 0:
            if w & one:
                grp_code[g] = c
                grp_m[g] = m
                g += 1
            w >>= one
            c += 1
    fill = np.zeros(G_m + n_side + 1, np.int64)
    for x in range(N):
        if not used_x[x]:
            continue
        for p in range(x * M, x * M + M):
            m = succ[p]
            if m >= 0:
                below = (one << np.uint64(codes[p])) - one
                fill[grp_ptr[m] + _popcount(mask[m] & below) + 1] += 1
    for g in range(G_m):
        fill[g + 1] += fill[g]
    n_near = fill[G_m]
    grp_start = fill.copy()
    sh = _ushift(M)
    grp_xu = np.empty(n_near + n_side, pair_proto.dtype)
    for x in range(N):
        if not used_x[x]:
            continue
        xs = np.int64(x) << sh
        for u in range(M):
            p = x * M + u
            m = succ[p]
            if m >= 0:
                below = (one << np.uint64(codes[p])) - one
                g = grp_ptr[m] + _popcount(mask[m] & below)
                f = fill[g]
                grp_xu[f] = xs | u
                fill[g] = f + 1
    return grp_ptr, grp_m, grp_code, grp_start, grp_xu, n_near


@njit(cache=True)
def box_groups(
    succ,
    codes,
    shapes,
    side_pairs,
    side_lo_all,
    side_hi_all,
    shape,
    strides,
    l2s,
    s2l,
    is_box,
    n_states,
    pair_proto,
    used_x,
):
    """Group the pairs by their box: the pairs of one nearest successor ``m`` and one shape code share a box.

    Only the pairs ``(x, u)`` with ``used_x[x] != 0`` are grouped (the states with a consistent automaton state:
    no subgame ever holds another pair's environment vertex).

    Returns ``(grp_ptr, grp_m, grp_code, grp_start, grp_xu, kind, side_ptr, side_pred, nb_lo,
    nb_hi, side_lo, side_hi, covered)``: the groups
    of nearest successor ``m`` are ``grp_ptr[m] .. grp_ptr[m + 1]`` (``G_m = grp_ptr[-1]`` of them, nearest
    ``grp_m[g]``, code ``grp_code[g]``), then one group per grouped side-table pair (``G_m + i``, its box
    ``side_lo[i]``/``side_hi[i]``); the pairs ``(x, u)`` of group ``g`` are ``grp_xu[e] = x << sh | u`` (``sh =
    _ushift(M)`` bits for the input: one array, shifts instead of divisions) for ``e`` in
    ``grp_start[g] .. grp_start[g + 1]`` (increasing; dtype of ``pair_proto``; the group of a pair:
    :func:`_pair_group`); ``kind[g]`` is 0 (empty box: empty row), 1 (the row holds the sink) or 2 (every
    point of the box is a state); ``side_ptr``/``side_pred``: for every state the side groups of kind 2 whose
    box holds it; ``[nb_lo, nb_hi]``: per axis the least ``lo_off`` and greatest ``hi_off`` of the codes in use;
    ``covered[t]``: some group of kind 2 holds state ``t``.
    A pair with neither a nearest successor nor a side box (row ``[-1]``) is in no group.
    """
    N = n_states
    P = succ.size
    C = shapes.shape[0]
    n = shape.size
    M = P // N if N > 0 else 0
    # the side-table pairs of the used states (one group each)
    n_side = 0
    for i in range(side_pairs.size):
        if used_x[side_pairs[i] // M]:
            n_side += 1
    side_idx = np.empty(n_side, np.int64)
    j = 0
    for i in range(side_pairs.size):
        if used_x[side_pairs[i] // M]:
            side_idx[j] = i
            j += 1
    side_lo = side_lo_all.copy()[:n_side]
    side_hi = side_hi_all.copy()[:n_side]
    for i in range(n_side):
        for a in range(n):
            side_lo[i, a] = side_lo_all[side_idx[i], a]
            side_hi[i, a] = side_hi_all[side_idx[i], a]
    if C <= 64:
        grp_ptr, grp_m, grp_code, grp_start, grp_xu, n_near = _group_by_mask(
            succ, codes, N, M, used_x, n_side, pair_proto
        )
    else:
        grp_ptr, grp_m, grp_code, grp_start, grp_xu, n_near = _group_by_sort(
            succ, codes, C, N, M, used_x, n_side, pair_proto
        )
    G_m = grp_ptr[N]
    G = G_m + n_side
    sh = _ushift(M)
    for i in range(n_side):
        sp = side_pairs[side_idx[i]]
        x = sp // M
        grp_xu[n_near + i] = (x << sh) | (sp - x * M)
        grp_start[G_m + i] = n_near + i
    grp_start[G] = n_near + n_side
    # kinds, the neighbourhood of the codes in use
    kind = np.zeros(G, np.uint8)
    lo = np.empty(n, np.int64)
    hi = np.empty(n, np.int64)
    idx = np.empty(n, np.int64)
    used = np.zeros(max(C, 1), np.uint8)
    for g in range(G):
        _group_box(g, G_m, grp_m, grp_code, shapes, side_lo, side_hi, s2l, is_box, strides, lo, hi)
        kind[g] = _row_kind(lo, hi, shape, strides, l2s, is_box, idx)
        if g < G_m:
            used[grp_code[g]] = 1
    nb_lo = np.zeros(n, np.int64)
    nb_hi = np.full(n, -1, np.int64)
    first = True
    for c in range(C):
        if used[c]:
            for i in range(n):
                if first or shapes[c, 0, i] < nb_lo[i]:
                    nb_lo[i] = shapes[c, 0, i]
                if first or shapes[c, 1, i] > nb_hi[i]:
                    nb_hi[i] = shapes[c, 1, i]
            first = False
    # the states some group of kind 2 covers (a search step at another state has no predecessor to visit)
    covered = np.zeros(N, np.uint8)
    for g in range(G):
        if kind[g] != 2:
            continue
        _group_box(g, G_m, grp_m, grp_code, shapes, side_lo, side_hi, s2l, is_box, strides, lo, hi)
        for i in range(n):
            idx[i] = lo[i]
        last = n - 1
        while True:
            base = 0
            for i in range(last):
                base += idx[i] * strides[i]
            for k in range(lo[last], hi[last] + 1):
                covered[base + k if is_box else l2s[base + k]] = 1
            i = last - 1
            while i >= 0:
                idx[i] += 1
                if idx[i] <= hi[i]:
                    break
                idx[i] = lo[i]
                i -= 1
            if i < 0:
                break
    # the side groups of kind 2, listed by the states of their boxes (few)
    side_ptr = np.zeros(N + 1, np.int64)
    side_pred = np.empty(0, np.int64)
    sfill = np.zeros(N, np.int64)
    for r in range(2):
        if r == 1:
            for i in range(N):
                side_ptr[i + 1] += side_ptr[i]
            side_pred = np.empty(side_ptr[N], np.int64)
            sfill = side_ptr[:-1].copy()
        for g in range(G_m, G):
            if kind[g] != 2:
                continue
            _group_box(g, G_m, grp_m, grp_code, shapes, side_lo, side_hi, s2l, is_box, strides, lo, hi)
            for i in range(n):
                idx[i] = lo[i]
            last = n - 1
            while True:
                base = 0
                for i in range(last):
                    base += idx[i] * strides[i]
                for k in range(lo[last], hi[last] + 1):
                    xs = base + k if is_box else l2s[base + k]
                    if r == 0:
                        side_ptr[xs + 1] += 1
                    else:
                        side_pred[sfill[xs]] = g
                        sfill[xs] += 1
                i = last - 1
                while i >= 0:
                    idx[i] += 1
                    if idx[i] <= hi[i]:
                        break
                    idx[i] = lo[i]
                    i -= 1
                if i < 0:
                    break
    return (
        grp_ptr,
        grp_m,
        grp_code,
        grp_start,
        grp_xu,
        kind,
        side_ptr,
        side_pred,
        nb_lo,
        nb_hi,
        side_lo,
        side_hi,
        covered,
    )


@njit(cache=True, inline="always")
def _group_box(g, G_m, grp_m, grp_code, shapes, side_lo, side_hi, s2l, is_box, strides, lo, hi):
    """Fill ``lo``/``hi`` with the box of group ``g``."""
    n = lo.size
    if g < G_m:
        m = grp_m[g]
        rem = np.int64(m) if is_box else np.int64(s2l[m])
        c = grp_code[g]
        for i in range(n):
            k = rem // strides[i]
            rem -= k * strides[i]
            lo[i] = k + shapes[c, 0, i]
            hi[i] = k + shapes[c, 1, i]
    else:
        i = g - G_m
        for a in range(n):
            lo[a] = side_lo[i, a]
            hi[a] = side_hi[i, a]


@njit(cache=True)
def box_live(grp_m, grp_code, kind, shapes, side_lo, side_hi, strides, l2s, s2l, is_box, letter, delta):
    """The initial environment vertices, by group: ``h[q * G + g] = 1`` when the row of group ``g`` holds no sink and
    no successor makes the automaton reject from ``q``.

    The environment vertex ``(q, x, u)`` of a pair of group ``g`` is in the game iff ``(q, x)`` is in the
    controller's subgame and ``h[q, g]`` (what :func:`stochabs_nb._kernels.games.live_pairs` gives per pair):
    every CSR kernel reads a pair's environment vertex only together with its controller vertex, and every
    attractor removes the vertices of a group together, so a subgame's environment part is one flag per
    (automaton state, group) (``n_aut x n_groups`` bytes, not ``n_aut x n_pairs``).
    """
    A = delta.shape[0]
    N = letter.size
    G = kind.size
    G_m = grp_code.size
    n = strides.size
    lo = np.empty(n, np.int64)
    hi = np.empty(n, np.int64)
    idx = np.empty(n, np.int64)
    ones = np.ones(A * N, np.uint8)
    out = np.zeros(A * G, np.uint8)
    for g in range(G):
        k = kind[g]
        if k == 1:
            continue
        if k == 2:
            _group_box(g, G_m, grp_m, grp_code, shapes, side_lo, side_hi, s2l, is_box, strides, lo, hi)
        for q in range(A):
            if k == 2:
                c, rej = _box_count(q, lo, hi, strides, l2s, is_box, letter, delta, ones, N, idx)
                if rej:
                    continue
            out[q * G + g] = 1
    return out


@njit(cache=True)
def _nbhd(nb_lo, nb_hi, strides):
    """The offsets ``d`` of the neighbourhood (rows) and their lattice-index deltas."""
    n = nb_lo.size
    K = 1
    for i in range(n):
        K *= max(nb_hi[i] - nb_lo[i] + 1, 0)
    D = np.empty((K, n), np.int64)
    dl = np.empty(K, np.int64)
    if K == 0:
        return D, dl
    idx = nb_lo.copy()
    for r in range(K):
        s = 0
        for i in range(n):
            D[r, i] = idx[i]
            s += idx[i] * strides[i]
        dl[r] = s
        i = n - 1
        while i >= 0:
            idx[i] += 1
            if idx[i] <= nb_hi[i]:
                break
            idx[i] = nb_lo[i]
            i -= 1
    return D, dl


@njit(cache=True, inline="always")
def _cover(xt, kt, D, dl, shape, l2s, s2l, is_box, grp_ptr, grp_code, shapes, side_ptr, side_pred, buf):
    """Write the groups whose box holds state ``xt`` (lattice coordinates ``kt``) into ``buf`` (any order);
    returns ``(count, buf)`` (``buf`` grown when needed)."""
    n = kt.size
    lt = np.int64(xt) if is_box else np.int64(s2l[xt])
    nb = 0
    for r in range(D.shape[0]):
        inside = True
        for i in range(n):
            k = kt[i] - D[r, i]
            if k < 0 or k >= shape[i]:
                inside = False
                break
        if not inside:
            continue
        lm = lt - dl[r]
        m = lm if is_box else l2s[lm]
        if m < 0:
            continue
        for g in range(grp_ptr[m], grp_ptr[m + 1]):
            c = grp_code[g]
            cov = True
            for i in range(n):
                if D[r, i] < shapes[c, 0, i] or D[r, i] > shapes[c, 1, i]:
                    cov = False
                    break
            if cov:
                if nb == buf.size:
                    b2 = np.empty(2 * buf.size, np.int64)
                    b2[:nb] = buf[:nb]
                    buf = b2
                buf[nb] = g
                nb += 1
    for e in range(side_ptr[xt], side_ptr[xt + 1]):
        if nb == buf.size:
            b2 = np.empty(2 * buf.size, np.int64)
            b2[:nb] = buf[:nb]
            buf = b2
        buf[nb] = side_pred[e]
        nb += 1
    return nb, buf


@njit(cache=True, inline="always")
def _coords(xt, s2l, is_box, strides, kt):
    rem = np.int64(xt) if is_box else np.int64(s2l[xt])
    for i in range(kt.size):
        k = rem // strides[i]
        rem -= k * strides[i]
        kt[i] = k


@njit(cache=True)
def box_attr0_rest(
    alive0,
    h,
    target,
    strat,
    grp_ptr,
    grp_m,
    grp_code,
    grp_start,
    grp_xu,
    kind,
    covered,
    side_ptr,
    side_pred,
    nb_lo,
    nb_hi,
    shapes,
    side_lo,
    side_hi,
    shape,
    strides,
    l2s,
    s2l,
    is_box,
    letter,
    delta,
    inv_indptr,
    inv_q,
    n_inputs,
    rest,
):
    """:func:`stochabs_nb._kernels.games.attr0_all_rest` on boxes: the same attractor and strategy.

    ``h`` is the subgame's environment part by group (:func:`box_live`) and ``rest`` a copy of it; on return
    ``rest`` is that of the complement subgame.  One counter per (automaton state, group): the pairs of a group
    have the same row, so their counters in the CSR kernel are equal at every step; a group's counter reaching
    zero attracts its pairs at once.
    """
    A = delta.shape[0]
    N = letter.size
    M = n_inputs
    G = kind.size
    G_m = grp_code.size
    n = shape.size
    lo = np.empty(n, np.int64)
    hi = np.empty(n, np.int64)
    idx = np.empty(n, np.int64)
    kt = np.empty(n, np.int64)
    sh = _ushift(M)
    um = (np.int64(1) << sh) - 1
    D, dl = _nbhd(nb_lo, nb_hi, strides)
    gcnt = np.zeros(A * G, np.int32)
    for g in range(G):
        if kind[g] != 2:  # an empty row counts 0 (never attracted); a sink row is in no subgame
            continue
        have = False
        for q in range(A):
            if not h[q * G + g]:
                continue
            part = False
            for e in range(grp_start[g], grp_start[g + 1]):
                if alive0[q * N + (grp_xu[e] >> sh)]:
                    part = True
                    break
            if not part:
                continue
            if not have:
                _group_box(g, G_m, grp_m, grp_code, shapes, side_lo, side_hi, s2l, is_box, strides, lo, hi)
                have = True
            c, rej = _box_count(q, lo, hi, strides, l2s, is_box, letter, delta, alive0, N, idx)
            gcnt[q * G + g] = c
    # one state per vertex (one read per walked pair): 0 outside the subgame, 1 in it, 2 a candidate of this step,
    # 3 attracted; the attractor's mask at the end
    st = np.empty(A * N, np.uint8)
    queue = np.empty(A * N, np.int64)
    head = 0
    tail = 0
    for v in range(A * N):
        if alive0[v] and target[v]:
            st[v] = 3
            queue[tail] = v
            tail += 1
        else:
            st[v] = 1 if alive0[v] else 0
    buf = np.empty(256, np.int64)
    ev = np.empty(512, np.int64)  # the replay's keys and vertices
    rs = np.empty(64, np.int64)  # where each run of the step starts among its candidates
    while head < tail:
        t = queue[head]
        head += 1
        qt = t // N
        xt = t - qt * N
        base = letter[xt] * A + qt
        j0 = inv_indptr[base]
        j1 = inv_indptr[base + 1]
        if j0 == j1 or not covered[xt]:  # no automaton state moves to qt on this letter, or no box holds xt
            continue
        _coords(xt, s2l, is_box, strides, kt)
        nb, buf = _cover(xt, kt, D, dl, shape, l2s, s2l, is_box, grp_ptr, grp_code, shapes, side_ptr, side_pred, buf)
        ne = 0
        runs = 0
        for k in range(nb):
            g = buf[k]
            for j in range(j0, j1):
                q = inv_q[j]
                gi = q * G + g
                c = gcnt[gi]
                if c > 0:
                    c -= 1
                    gcnt[gi] = c
                    if c == 0:
                        if runs == rs.size:
                            r2 = np.empty(2 * rs.size, np.int64)
                            r2[:runs] = rs[:runs]
                            rs = r2
                        rs[runs] = ne
                        runs += 1
                        rest[gi] = 0
                        qN = q * N
                        for e in range(grp_start[g], grp_start[g + 1]):
                            xu = grp_xu[e]
                            v = qN + (xu >> sh)
                            a = st[v]
                            if a == 1:  # a candidate of this step: its least input so far in strat
                                st[v] = 2
                                strat[v] = xu & um
                                queue[tail + ne] = v  # staged after the queue's tail (each vertex once)
                                ne += 1
                            elif a == 2 and (xu & um) < strat[v]:
                                strat[v] = xu & um
        # the CSR kernel attracts v at its first zero in (pair, automaton state) order: the pair of its least
        # input; one run came in that order already
        if runs > 1:
            ev = _replay(queue, tail, ne, rs, runs, strat, N, M, A, ev)
        for e in range(tail, tail + ne):
            st[queue[e]] = 3
        tail += ne
    for v in range(A * N):
        st[v] = st[v] == 3
    return st


@njit(cache=True)
def _replay(queue, tail, ne, rs, runs, strat, N, M, A, ev):
    """Put the ``ne`` candidates ``queue[tail:tail + ne]`` of one step of :func:`box_attr0_rest` in the CSR order:
    by key ``(x * M + strat[v]) * A + q``.  Each of the ``runs`` runs (starting at ``rs[r]``: the candidates one
    group's counter brought, state increasing, one automaton state) is already in that order: merged when few,
    sorted otherwise.  Returns the buffer ``ev`` (grown when needed)."""
    if ev.size < 2 * ne:
        ev = np.empty(4 * ne, np.int64)
    for e in range(ne):
        v = queue[tail + e]
        q = v // N
        ev[e] = ((v - q * N) * M + strat[v]) * A + q
    if runs > 16:
        ev[:ne].sort()
        for e in range(ne):
            key = ev[e]
            q = key % A
            queue[tail + e] = q * N + (key // A) // M
        return ev
    for e in range(ne):
        ev[ne + e] = queue[tail + e]
    heads = rs[:runs].copy()
    ends = np.empty(runs, np.int64)
    for r in range(runs - 1):
        ends[r] = rs[r + 1]
    ends[runs - 1] = ne
    for o in range(ne):
        best = -1
        bk = np.int64(0)
        for r in range(runs):
            i = heads[r]
            if i < ends[r] and (best < 0 or ev[i] < bk):
                best = r
                bk = ev[i]
        queue[tail + o] = ev[ne + heads[best]]
        heads[best] += 1
    return ev


@njit(cache=True)
def box_attr1_rest(
    alive0,
    h,
    target,
    succ,
    codes,
    grp_ptr,
    grp_m,
    grp_code,
    grp_start,
    grp_xu,
    kind,
    covered,
    side_ptr,
    side_pred,
    nb_lo,
    nb_hi,
    shapes,
    shape,
    strides,
    l2s,
    s2l,
    is_box,
    letter,
    delta,
    inv_indptr,
    inv_q,
    n_inputs,
    rest,
):
    """:func:`stochabs_nb._kernels.games.attr1_all_rest` on boxes (the same attractor; ``rest``, a copy of ``h`` on
    entry, becomes the complement's environment part): a group's pairs leave together, when the search first
    reaches a state of their box."""
    A = delta.shape[0]
    N = letter.size
    G = kind.size
    n = shape.size
    kt = np.empty(n, np.int64)
    D, dl = _nbhd(nb_lo, nb_hi, strides)
    cnt0 = np.zeros(A * N, np.int32)
    # the environment vertices of every controller vertex not in the target (the target's are never read): the
    # live groups' pairs counted, or, when fewer pairs are in dead groups (h = 0), every grouped pair of the state
    # less those (one pass over the pairs in memory order, no group looked up)
    G_m = grp_code.size
    M = n_inputs
    sh = _ushift(M)
    n_live = 0
    n_dead = 0
    for g in range(G):
        sz = grp_start[g + 1] - grp_start[g]
        for q in range(A):
            if h[q * G + g]:
                n_live += sz
            else:
                n_dead += sz
    if n_dead < n_live:
        sg = G_m
        for x in range(N):
            some = False
            for q in range(A):
                v = q * N + x
                if alive0[v] and not target[v]:
                    some = True
                    break
            if not some:
                continue
            c = 0
            for u in range(M):
                p = x * M + u
                if succ[p] >= 0:
                    c += 1
                else:
                    while sg < G and _entry_pair(grp_xu[grp_start[sg]], sh, M) < p:
                        sg += 1
                    if sg < G and _entry_pair(grp_xu[grp_start[sg]], sh, M) == p:
                        c += 1
            for q in range(A):
                v = q * N + x
                if alive0[v] and not target[v]:
                    cnt0[v] = c
    for g in range(G):
        for q in range(A):
            live = h[q * G + g] != 0
            if live == (n_dead < n_live):
                continue
            qN = q * N
            for e in range(grp_start[g], grp_start[g + 1]):
                v = qN + (grp_xu[e] >> sh)
                if alive0[v] and not target[v]:
                    if live:
                        cnt0[v] += 1
                    else:
                        cnt0[v] -= 1
    queue = np.empty(A * N, np.int64)
    head = 0
    tail = 0
    st = np.zeros(A * N, np.uint8)  # 0 outside the subgame, 1 in it, 3 attracted (one read per walked pair)
    for v in range(A * N):
        if not alive0[v]:
            continue
        if target[v] or cnt0[v] == 0:
            st[v] = 3
            queue[tail] = v
            tail += 1
        else:
            st[v] = 1
    buf = np.empty(256, np.int64)
    while head < tail:
        t = queue[head]
        head += 1
        qt = t // N
        xt = t - qt * N
        base = letter[xt] * A + qt
        j0 = inv_indptr[base]
        j1 = inv_indptr[base + 1]
        if j0 == j1 or not covered[xt]:  # no automaton state moves to qt on this letter, or no box holds xt
            continue
        _coords(xt, s2l, is_box, strides, kt)
        nb, buf = _cover(xt, kt, D, dl, shape, l2s, s2l, is_box, grp_ptr, grp_code, shapes, side_ptr, side_pred, buf)
        # the attractor (a least fixed point) and what is left of h do not depend on the order of the search: the
        # vertices go to the queue as they are attracted (no replay in the CSR order, unlike box_attr0_rest)
        for k in range(nb):
            g = buf[k]
            for j in range(j0, j1):
                q = inv_q[j]
                gi = q * G + g
                if not rest[gi]:
                    continue
                rest[gi] = 0
                qN = q * N
                for e in range(grp_start[g], grp_start[g + 1]):
                    v = qN + (grp_xu[e] >> sh)
                    if st[v] == 1:
                        c = cnt0[v] - 1
                        cnt0[v] = c
                        if c == 0:
                            st[v] = 3
                            queue[tail] = v
                            tail += 1
    for v in range(A * N):
        st[v] = st[v] == 3
    return st


@njit(cache=True, inline="always")
def _pair_group(p, succ, codes, grp_ptr, grp_code, grp_start, grp_xu, M):
    """The group of a grouped pair ``p`` (:func:`box_groups`), ``-1`` for a pair in no group."""
    m = succ[p]
    if m >= 0:
        c = np.int64(codes[p])
        for g in range(grp_ptr[m], grp_ptr[m + 1]):
            if grp_code[g] == c:
                return g
        return -1
    sh = _ushift(M)
    # the side groups G_m .. G - 1 hold one pair each, in increasing pair order: a binary search
    G_m = grp_code.size
    lo = G_m
    hi = grp_start.size - 1
    while lo < hi:
        mid = (lo + hi) // 2
        e = grp_start[mid]
        if _entry_pair(grp_xu[e], sh, M) < p:
            lo = mid + 1
        else:
            hi = mid
    if lo < grp_start.size - 1:
        e = grp_start[lo]
        if _entry_pair(grp_xu[e], sh, M) == p:
            return lo
    return -1


@njit(cache=True)
def box_choose_stay(
    U,
    alive0,
    h,
    strat,
    succ,
    codes,
    grp_ptr,
    grp_start,
    grp_xu,
    grp_m,
    grp_code,
    kind,
    shapes,
    side_lo,
    side_hi,
    strides,
    l2s,
    s2l,
    is_box,
    letter,
    delta,
    n_inputs,
):
    """:func:`stochabs_nb._kernels.games.choose_stay_all` on boxes (same results; the group of a pair is looked up
    from its nearest successor and code, or among the grouped side pairs: :func:`_pair_group`)."""
    A = delta.shape[0]
    N = letter.size
    M = n_inputs
    G = kind.size
    G_m = grp_code.size
    n = strides.size
    lo = np.empty(n, np.int64)
    hi = np.empty(n, np.int64)
    idx = np.empty(n, np.int64)
    for v in range(A * N):
        if not (U[v] and alive0[v]):
            continue
        q = v // N
        x = v - q * N
        first = -1
        for u in range(M):
            g = _pair_group(x * M + u, succ, codes, grp_ptr, grp_code, grp_start, grp_xu, M)
            if g < 0 or not h[q * G + g]:
                continue
            if first < 0:
                first = u
            ok = True
            if kind[g] == 2:
                _group_box(g, G_m, grp_m, grp_code, shapes, side_lo, side_hi, s2l, is_box, strides, lo, hi)
                c, rej = _box_count(q, lo, hi, strides, l2s, is_box, letter, delta, alive0, N, idx)
                total = 1
                for i in range(n):
                    total *= hi[i] - lo[i] + 1
                ok = (not rej) and c == total
            if ok:
                first = u
                break
        if first >= 0:
            strat[v] = first


@njit(cache=True)
def box_check_strategy(
    win, strat, succ, codes, shapes, side_pairs, side_lo, side_hi, shape, strides, l2s, s2l, is_box, letter, delta
):
    """The game-semantics part of the controller's strategy check on boxes.

    For every winning ``v = q * N + s`` (``win`` a flat uint8 mask, ``strat[v]`` in ``0 .. M - 1``) the row of
    ``p = s * M + strat[v]`` must hold no sink and every successor ``s'`` must have
    ``q' = delta[q, letter[s']] >= 0`` with ``(q', s')`` winning.  Returns ``(code, v)``: ``0`` all fine, ``1``
    the row of ``v``'s input holds the sink, ``2`` it leads out of the winning region.
    """
    A = delta.shape[0]
    N = letter.size
    M = succ.size // N if N > 0 else 0
    n = shape.size
    lo = np.empty(n, np.int64)
    hi = np.empty(n, np.int64)
    idx = np.empty(n, np.int64)
    for v in range(A * N):
        if not win[v]:
            continue
        q = v // N
        s = v - q * N
        p = s * M + strat[v]
        if not _pair_box(p, succ, codes, shapes, side_pairs, side_lo, side_hi, s2l, is_box, strides, lo, hi):
            return 1, v
        kind = _row_kind(lo, hi, shape, strides, l2s, is_box, idx)
        if kind == 1:
            return 1, v
        if kind == 0:
            continue
        c, rej = _box_count(q, lo, hi, strides, l2s, is_box, letter, delta, win, N, idx)
        total = 1
        for i in range(n):
            total *= hi[i] - lo[i] + 1
        if rej or c != total:
            return 2, v
    return 0, -1
