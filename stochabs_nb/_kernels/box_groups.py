"""Numba kernels of the box game's groups of pairs and box geometry (private; issue 12).

Split from :mod:`stochabs_nb._kernels.games_boxes` (the attractors): the ``successors="all"`` relation of a pair
``p`` is the set of lattice points of one axis-aligned box (:class:`stochabs_nb.abstraction.boxes.SuccessorBoxes`):
``lattice(succ[p]) + shapes[codes[p]]`` when the nearest successor ``succ[p] >= 0``, a side-table box otherwise.

- :func:`box_groups` groups the pairs by their box (the pairs of one nearest successor ``m`` and one shape code
  share their row; one group per side-table pair): a bit mask of the codes in use per nearest successor gives every
  group its index, and one counting pass writes every pair into its group (a sort beyond 64 codes); a group's
  entries are ``x << sh | u`` (one array; shifts, no division, to read them back);
- :func:`box_live` gives the initial environment part, one flag per (automaton state, group);
- the groups whose box holds a state ``t`` (:func:`_cover`) are those of the nearest successors ``t - d`` (``d`` in
  the bounding box of the shapes in use) whose shape covers ``d``, plus the side groups listed by state.

Lattice coordinates are relative to ``grid.k_lo`` (``0 .. shape - 1``); ``l2s``/``s2l`` are the union grid's
lattice-to-state / state-to-lattice tables (one dummy entry on a box grid, ``is_box``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["box_groups", "box_live"]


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
    # few used states: listed once, and the three passes walk them only; many: the passes test used_x (no list)
    n_used = 0
    for x in range(N):
        if used_x[x]:
            n_used += 1
    listed = 8 * n_used < N
    ux = np.empty(n_used if listed else 0, np.int64)
    n_walk = n_used if listed else N
    if listed:
        j = 0
        for x in range(N):
            if used_x[x]:
                ux[j] = x
                j += 1
    mask = np.zeros(N + 1, np.uint64)
    for j in range(n_walk):
        x = ux[j] if listed else j
        if not listed and not used_x[x]:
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
        if w == 0:
            continue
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
    for j in range(n_walk):
        x = ux[j] if listed else j
        if not listed and not used_x[x]:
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
    for j in range(n_walk):
        x = ux[j] if listed else j
        if not listed and not used_x[x]:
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
    # (side_pairs increases: one division per state with side pairs, not per pair; only the rows kept are copied)
    side_buf = np.empty(side_pairs.size, np.int64)
    n_side = 0
    x = np.int64(-1)
    xM = np.int64(0)
    for i in range(side_pairs.size):
        sp = np.int64(side_pairs[i])
        if x < 0 or sp < xM or sp >= xM + M:
            x = sp // M
            xM = x * M
        if used_x[x]:
            side_buf[n_side] = i
            n_side += 1
    side_idx = side_buf[:n_side]
    side_lo = np.empty((n_side, side_lo_all.shape[1]), side_lo_all.dtype)
    side_hi = np.empty((n_side, side_hi_all.shape[1]), side_hi_all.dtype)
    for i in range(n_side):
        for a in range(side_lo_all.shape[1]):
            side_lo[i, a] = side_lo_all[side_idx[i], a]
        for a in range(side_hi_all.shape[1]):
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
    n_listed = 0
    for r in range(2):
        if r == 1:
            if n_listed == 0:
                break  # no side group of kind 2: side_ptr stays all zeros
            for i in range(N):
                side_ptr[i + 1] += side_ptr[i]
            side_pred = np.empty(side_ptr[N], np.int64)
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
                        n_listed += 1
                    else:  # side_ptr[xs] as the fill cursor of xs (shifted back below)
                        side_pred[side_ptr[xs]] = g
                        side_ptr[xs] += 1
                i = last - 1
                while i >= 0:
                    idx[i] += 1
                    if idx[i] <= hi[i]:
                        break
                    idx[i] = lo[i]
                    i -= 1
                if i < 0:
                    break
    if n_listed > 0:  # the cursors moved every state's start to its end: shift them back
        for i in range(N - 1, 0, -1):
            side_ptr[i] = side_ptr[i - 1]
        side_ptr[0] = 0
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
