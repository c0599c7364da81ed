"""The previous game kernels of :mod:`stochabs_nb._kernels.games`, kept as references of the tests (not in the package:
one implementation per primitive there).

``attr0_all`` / ``attr1_all`` returned both attractor masks and zeroed their counters with Numba's ``np.zeros``;
``scan_post`` prepared a successor CSR in one pass.  ``tests/test_games_speed_equivalence.py`` checks the package's
``attr0_all_rest`` / ``attr1_all_rest`` and ``live_pairs`` preparation against them, bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["attr0_all", "attr1_all", "scan_post"]


@njit(cache=True)
def attr0_all(
    alive0,
    alive1,
    target,
    strat,
    post_indptr,
    post_indices,
    letter,
    delta,
    pred_indptr,
    pred_pairs,
    inv_indptr,
    inv_q,
    n_states,
    n_inputs,
):
    """Controller attractor in the game semantics.

    An environment vertex ``(q, x, u)`` is attracted once *all* its successors in the subgame
    are (a counter per vertex); a controller vertex once one of its inputs is.  Returns the
    attracted controller and environment vertices; writes the attractor strategy.
    """
    A = delta.shape[0]
    N = n_states
    M = n_inputs
    P = N * M
    attr0 = np.zeros(A * N, np.uint8)
    attr1 = np.zeros(A * P, np.uint8)
    cnt1 = np.zeros(A * P, np.int32)
    queue = np.empty(A * N, np.int64)
    head = 0
    tail = 0
    for v in range(A * N):
        if not alive0[v]:
            continue
        q = v // N
        x = v - q * N
        for u in range(M):
            p = x * M + u
            w = q * P + p
            if not alive1[w]:
                continue
            c = 0
            for k in range(post_indptr[p], post_indptr[p + 1]):
                xs = post_indices[k]
                qs = delta[q, letter[xs]]
                if qs >= 0 and alive0[qs * N + xs]:
                    c += 1
            cnt1[w] = c
        if target[v]:
            attr0[v] = 1
            queue[tail] = v
            tail += 1
    while head < tail:
        t = queue[head]
        head += 1
        qt = t // N
        xt = t - qt * N
        base = letter[xt] * A + qt
        for k in range(pred_indptr[xt], pred_indptr[xt + 1]):
            p = pred_pairs[k]
            for j in range(inv_indptr[base], inv_indptr[base + 1]):
                q = inv_q[j]
                w = q * P + p
                if cnt1[w] > 0 and alive1[w]:
                    cnt1[w] -= 1
                    if cnt1[w] == 0:
                        attr1[w] = 1
                        x = p // M
                        v = q * N + x
                        if alive0[v] and not attr0[v]:
                            attr0[v] = 1
                            strat[v] = p - x * M
                            queue[tail] = v
                            tail += 1
    return attr0, attr1


@njit(cache=True)
def attr1_all(
    alive0,
    alive1,
    target,
    post_indptr,
    post_indices,
    letter,
    delta,
    pred_indptr,
    pred_pairs,
    inv_indptr,
    inv_q,
    n_states,
    n_inputs,
):
    """Environment attractor in the game semantics.

    An environment vertex is attracted when *one* successor is; a controller vertex when all
    its live inputs are (counter).  Controller vertices without live inputs are attracted
    from the start.
    """
    A = delta.shape[0]
    N = n_states
    M = n_inputs
    P = N * M
    attr0 = np.zeros(A * N, np.uint8)
    attr1 = np.zeros(A * P, np.uint8)
    cnt0 = np.zeros(A * N, np.int32)
    queue = np.empty(A * N, np.int64)
    head = 0
    tail = 0
    for v in range(A * N):
        if not alive0[v]:
            continue
        if target[v]:
            attr0[v] = 1
            queue[tail] = v
            tail += 1
            continue
        q = v // N
        x = v - q * N
        c = 0
        for u in range(M):
            if alive1[q * P + x * M + u]:
                c += 1
        cnt0[v] = c
        if c == 0:
            attr0[v] = 1
            queue[tail] = v
            tail += 1
    while head < tail:
        t = queue[head]
        head += 1
        qt = t // N
        xt = t - qt * N
        base = letter[xt] * A + qt
        for k in range(pred_indptr[xt], pred_indptr[xt + 1]):
            p = pred_pairs[k]
            for j in range(inv_indptr[base], inv_indptr[base + 1]):
                q = inv_q[j]
                w = q * P + p
                if alive1[w] and not attr1[w]:
                    attr1[w] = 1
                    x = p // M
                    v = q * N + x
                    if alive0[v] and not attr0[v]:
                        cnt0[v] -= 1
                        if cnt0[v] == 0:
                            attr0[v] = 1
                            queue[tail] = v
                            tail += 1
    return attr0, attr1


@njit(cache=True)
def scan_post(post_indptr, post_indices, n_pairs):
    """One pass over a successor CSR: ``(pair_sink, has_duplicates)``.

    ``pair_sink[p] = 1`` when row ``p`` holds ``-1``.  Rows of sink pairs are never read by the
    solvers, so a CSR without duplicate entries can be used as it is.
    """
    sink = np.zeros(n_pairs, np.uint8)
    dups = False
    for p in range(n_pairs):
        a = post_indptr[p]
        b = post_indptr[p + 1]
        for k in range(a, b):
            s = post_indices[k]
            if s < 0:
                sink[p] = 1
                continue
            if not dups:
                for k2 in range(a, k):
                    if post_indices[k2] == s:
                        dups = True
                        break
    return sink, dups
