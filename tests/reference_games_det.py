"""The deterministic attractors of :mod:`stochabs_nb._kernels.games` before their search was pruned (issue 12), kept
as references of ``tests/test_games_shortcuts.py`` (not in the package: one implementation per primitive there).

``attr0_det`` / ``attr1_det`` expanded every queued vertex, also those whose predecessors lie only in automaton layers
with nothing left to attract; ``pred_lists_all`` builds the predecessor lists over every pair (the package's lists
leave out the pairs of states without a consistent automaton state).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["attr0_det", "attr1_det", "pred_lists_all"]


@njit(cache=True)
def attr0_det(
    alive0, target, strat, succ, letter, delta, pred_indptr, pred_pairs, inv_indptr, inv_q, n_states, n_inputs
):
    """Controller attractor of ``target`` inside the subgame ``alive0`` (reachability).

    Newly attracted vertices get ``strat[v]`` = the input that moves one BFS layer closer to
    ``target`` (attractor rank decreasing).  Linear in the product transitions.
    """
    A = delta.shape[0]
    N = n_states
    M = n_inputs
    attr = np.zeros(A * N, np.uint8)
    queue = np.empty(A * N, np.int64)
    head = 0
    tail = 0
    for v in range(A * N):
        if alive0[v] and target[v]:
            attr[v] = 1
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
            x = p // M
            for j in range(inv_indptr[base], inv_indptr[base + 1]):
                v = inv_q[j] * N + x
                if alive0[v] and not attr[v]:
                    attr[v] = 1
                    strat[v] = p - x * M
                    queue[tail] = v
                    tail += 1
    return attr


@njit(cache=True)
def attr1_det(alive0, target, succ, letter, delta, pred_indptr, pred_pairs, inv_indptr, inv_q, n_states, n_inputs):
    """Environment attractor of ``target`` inside ``alive0`` (deterministic semantics).

    A controller vertex is attracted when every input leads into the attractor or out of the
    subgame (counters, linear time).  Vertices without any input staying in the subgame are
    attracted from the start (this removes the out-of-domain sink).
    """
    A = delta.shape[0]
    N = n_states
    M = n_inputs
    attr = np.zeros(A * N, np.uint8)
    cnt = np.zeros(A * N, np.int32)
    queue = np.empty(A * N, np.int64)
    head = 0
    tail = 0
    for v in range(A * N):
        if not alive0[v]:
            continue
        if target[v]:
            attr[v] = 1
            queue[tail] = v
            tail += 1
            continue
        q = v // N
        x = v - q * N
        c = 0
        for u in range(M):
            xs = succ[x * M + u]
            if xs < 0:
                continue
            qs = delta[q, letter[xs]]
            if qs < 0:
                continue
            if alive0[qs * N + xs]:
                c += 1
        cnt[v] = c
        if c == 0:
            attr[v] = 1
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
            x = p // M
            for j in range(inv_indptr[base], inv_indptr[base + 1]):
                v = inv_q[j] * N + x
                if alive0[v] and not attr[v]:
                    cnt[v] -= 1
                    if cnt[v] == 0:
                        attr[v] = 1
                        queue[tail] = v
                        tail += 1
    return attr


def pred_lists_all(succ, n_states):
    """``(pred_indptr, pred_pairs)`` over every pair of a deterministic successor array (``-1`` skipped),
    pairs increasing per successor (NumPy)."""
    s = np.asarray(succ).reshape(-1).astype(np.int64)
    ok = np.flatnonzero(s >= 0)
    order = np.argsort(s[ok], kind="stable")
    indptr = np.zeros(n_states + 1, np.int64)
    np.cumsum(np.bincount(s[ok], minlength=n_states), out=indptr[1:])
    return indptr, ok[order].astype(np.int64)
