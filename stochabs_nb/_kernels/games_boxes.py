"""Numba kernels of the game semantics on implicit successor boxes (private; issue 12).

The ``successors="all"`` relation of a pair ``p`` is the set of lattice points of one axis-aligned box
(:class:`stochabs_nb.abstraction.boxes.SuccessorBoxes`): ``lattice(succ[p]) + shapes[codes[p]]`` when the
nearest successor ``succ[p] >= 0``, a side-table box otherwise.  These kernels solve the same game as the
CSR kernels of :mod:`stochabs_nb._kernels.games` without ever storing the relation:

- the pairs are grouped by their box (:func:`box_groups`, in :mod:`stochabs_nb._kernels.box_groups` with the box
  geometry, re-exported here: the pairs of one nearest successor ``m`` and one shape
  code share their row; one group per side-table pair): the CSR kernels' counter of a pair is the same at every
  step for every pair of a group, so one counter per (automaton state, group) replaces them (``n_aut x
  n_groups`` counters, not one per transition), and a row is walked as a box (an odometer over the lattice, the
  last axis innermost) once per group;
- the groups whose box holds a state ``t`` are those of the nearest successors ``t - d`` (``d`` in the
  bounding box of the shapes in use) whose shape covers ``d``, plus the side groups listed by state;
- the CSR kernels walk the predecessors of ``t`` in increasing pair order; here the pairs a step of the search
  attracts come group by group (runs, each already in that order), so the controller's attractor stages them and
  merges the runs into the CSR order (by pair, then automaton state: the order decides the strategy); the
  environment's attractor, a set
  without a strategy, queues them as they come.  Winning sets and strategies are bit-identical to the CSR game on
  ``SuccessorBoxes.to_csr()``.

Lattice coordinates are relative to ``grid.k_lo`` (``0 .. shape - 1``); ``l2s``/``s2l`` are the union grid's
lattice-to-state / state-to-lattice tables (one dummy entry on a box grid, ``is_box``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from stochabs_nb._kernels.box_groups import (  # the groups and the box geometry; box_groups, box_live re-exported
    _box_count,
    _coords,
    _cover,
    _entry_pair,
    _group_box,
    _nbhd,
    _pair_box,
    _pair_group,
    _row_kind,
    _ushift,
    box_groups,
    box_live,
)

__all__ = [
    "box_groups",
    "box_live",
    "box_attr0_rest",
    "box_attr1_rest",
    "box_choose_stay",
    "box_check_strategy",
]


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
    zero attracts its pairs at once.  Layers (automaton states) with no vertex left to attract get no counter and
    are not searched (pure pruning: the same attractor and strategy); on return their part of ``rest`` is cleared
    (no controller vertex of theirs is in the complement subgame, which every kernel reads ``rest`` with).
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
    # one state per vertex (one read per walked pair): 0 outside the subgame, 1 in it, 2 a candidate of this step,
    # 3 attracted; the attractor's mask at the end
    st = np.empty(A * N, np.uint8)
    pend = np.zeros(A, np.int64)  # per automaton state, the vertices still to attract (state 1)
    queue = np.empty(A * N, np.int64)
    head = 0
    tail = 0
    for v in range(A * N):
        if alive0[v] and target[v]:
            st[v] = 3
            queue[tail] = v
            tail += 1
        elif alive0[v]:
            st[v] = 1
            pend[v // N] += 1
        else:
            st[v] = 0
    gcnt = np.zeros(A * G, np.int32)
    for g in range(G):
        if kind[g] != 2:  # an empty row counts 0 (never attracted); a sink row is in no subgame
            continue
        have = False
        for q in range(A):
            if not h[q * G + g] or pend[q] == 0:  # a layer with nothing to attract needs no counter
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
        some = False  # some automaton state moving to qt still has a vertex to attract (else: nothing to do)
        for j in range(j0, j1):
            if pend[inv_q[j]] > 0:
                some = True
                break
        if not some:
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
                        if pend[q] == 0 and ne == 0:  # every vertex of q attracted, no candidate in this step
                            continue
                        qN = q * N
                        for e in range(grp_start[g], grp_start[g + 1]):
                            xu = grp_xu[e]
                            v = qN + (xu >> sh)
                            a = st[v]
                            if a == 1:  # a candidate of this step: its least input so far in strat
                                st[v] = 2
                                pend[q] -= 1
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
    # a layer with every vertex attracted holds no controller vertex of the complement subgame, hence no
    # environment vertex either (its counters were skipped above)
    for q in range(A):
        if pend[q] == 0:
            for g in range(G):
                rest[q * G + g] = 0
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
    pend = np.zeros(A, np.int64)  # per automaton state, the vertices in state 1
    for v in range(A * N):
        if not alive0[v]:
            continue
        if target[v] or cnt0[v] == 0:
            st[v] = 3
            queue[tail] = v
            tail += 1
        else:
            st[v] = 1
            pend[v // N] += 1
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
                if pend[q] == 0:  # no vertex of q left to count down
                    continue
                qN = q * N
                for e in range(grp_start[g], grp_start[g + 1]):
                    v = qN + (grp_xu[e] >> sh)
                    if st[v] == 1:
                        c = cnt0[v] - 1
                        cnt0[v] = c
                        if c == 0:
                            st[v] = 3
                            pend[q] -= 1
                            queue[tail] = v
                            tail += 1
    for v in range(A * N):
        st[v] = st[v] == 3
    return st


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
    from its nearest successor and code, or among the grouped side pairs: :func:`_pair_group`).  Whether a
    group's box stays in the subgame from automaton state ``q`` is counted once per (``q``, group) and
    remembered (many pairs share a group)."""
    A = delta.shape[0]
    N = letter.size
    M = n_inputs
    G = kind.size
    G_m = grp_code.size
    n = strides.size
    lo = np.empty(n, np.int64)
    hi = np.empty(n, np.int64)
    idx = np.empty(n, np.int64)
    stays = np.zeros(A * G, np.uint8)  # 0 not known yet, 1 the box stays in the subgame, 2 it does not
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
                known = stays[q * G + g]
                if known == 0:
                    _group_box(g, G_m, grp_m, grp_code, shapes, side_lo, side_hi, s2l, is_box, strides, lo, hi)
                    c, rej = _box_count(q, lo, hi, strides, l2s, is_box, letter, delta, alive0, N, idx)
                    total = 1
                    for i in range(n):
                        total *= hi[i] - lo[i] + 1
                    known = 1 if (not rej) and c == total else 2
                    stays[q * G + g] = known
                ok = known == 1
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
