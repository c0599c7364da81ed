"""Numba kernels of :mod:`stochabs_nb.synthesis` (private).

The product of the symbolic model ``S_q(Sigma)`` with the deterministic parity automaton
of the specification is never built: every kernel walks (automaton state, abstract state)
pairs through the arrays

- ``succ`` (``n_states * n_inputs``,): nearest successor of the flat pair ``p = x * M + u``
  (``-1`` = out-of-domain sink), for the deterministic semantics;
- ``post_indptr``/``post_indices``: CSR over the flat pairs, the related successors of a
  pair (cleaned: no duplicates, no sink entries; ``pair_sink[p]`` says whether the original
  row held the sink), for the game semantics;
- ``pred_indptr``/``pred_pairs``: the reverse CSR (for each abstract state the pairs that
  can reach it), which makes every attractor linear in the number of product transitions;
- ``letter`` (``n_states``,), ``delta`` (``n_aut``, ``n_letters``) and the inverse automaton
  table ``inv_indptr``/``inv_q`` (for letter ``l`` and state ``q'``, the states ``q`` with
  ``delta[q, l] == q'``).  ``synthesize`` hands the game the letters that occur on the grid
  only: ``letter[x]`` is an index into them and ``delta``'s columns are those letters (the
  kernels only ever read ``delta[q, letter[x]]``, so any letter encoding gives the same game).

Product vertices of the controller ("V0") are ``v = q * N + x``; in the game semantics the
environment vertices ("V1", the controller has chosen ``u``) are ``w = q * N * M + x * M + u``.
Subgames are ``uint8`` masks over V0 (and V1 in the game semantics).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from stochabs_nb._kernels.games_reference import numpy_fixpoint_reach_stay  # re-exported (moved)
from stochabs_nb._kernels.lattice import nearest_state as _lattice_nearest

__all__ = [
    "pred_count",
    "pred_fill",
    "pred_count_det",
    "pred_fill_det",
    "clean_post",
    "check_indptr",
    "index_range",
    "attr0_all_rest",
    "attr1_all_rest",
    "mask_minus",
    "live_pairs",
    "consistent_mask",
    "initial_alive1",
    "attr0_det",
    "attr1_det",
    "choose_stay_det",
    "choose_stay_all",
    "abstract_run_kernel",
    "nearest_state",
    "feedback_step",
    "numpy_fixpoint_reach_stay",
    "FeedbackTables",
]


# ------------------------------------------------------------------------------------------
# preprocessing
# ------------------------------------------------------------------------------------------
@njit(cache=True)
def clean_post(post_indptr, post_indices, n_pairs):
    """Deduplicate the rows of a successor CSR and split off the sink.

    Returns ``(indptr, indices, pair_sink)`` with ``pair_sink[p] = 1`` when row ``p``
    held ``-1`` (the out-of-domain sink).
    """
    cnt = np.zeros(n_pairs + 1, np.int64)
    sink = np.zeros(n_pairs, np.uint8)
    for p in range(n_pairs):
        a = post_indptr[p]
        b = post_indptr[p + 1]
        c = 0
        for k in range(a, b):
            s = post_indices[k]
            if s < 0:
                sink[p] = 1
                continue
            dup = False
            for k2 in range(a, k):
                if post_indices[k2] == s:
                    dup = True
                    break
            if not dup:
                c += 1
        cnt[p + 1] = cnt[p] + c
    out = np.empty(cnt[n_pairs], post_indices.dtype)
    for p in range(n_pairs):
        a = post_indptr[p]
        b = post_indptr[p + 1]
        j = cnt[p]
        for k in range(a, b):
            s = post_indices[k]
            if s < 0:
                continue
            dup = False
            for k2 in range(a, k):
                if post_indices[k2] == s:
                    dup = True
                    break
            if not dup:
                out[j] = s
                j += 1
    return cnt, out, sink


@njit(cache=True)
def pred_count(post_indptr, post_indices, n_states, skip):
    """Row lengths (as an indptr) of the predecessor CSR of a successor CSR.

    Pairs with ``skip[p] != 0`` are left out (they can never be used by the controller).
    """
    n_pairs = post_indptr.size - 1
    cnt = np.zeros(n_states + 1, np.int64)
    for p in range(n_pairs):
        if skip[p]:
            continue
        for k in range(post_indptr[p], post_indptr[p + 1]):
            cnt[post_indices[k] + 1] += 1
    for i in range(n_states):
        cnt[i + 1] += cnt[i]
    return cnt


@njit(cache=True)
def pred_fill(post_indptr, post_indices, skip, pred_indptr, pred_pairs):
    """Fill ``pred_pairs`` (pre-allocated, length ``pred_indptr[-1]``)."""
    n_pairs = post_indptr.size - 1
    fill = pred_indptr[:-1].copy()
    for p in range(n_pairs):
        if skip[p]:
            continue
        for k in range(post_indptr[p], post_indptr[p + 1]):
            s = post_indices[k]
            pred_pairs[fill[s]] = p
            fill[s] += 1


@njit(cache=True)
def consistent_mask(letter, delta, n_states):
    """Mask of the pairs ``(q, x)`` that can occur after an automaton update.

    ``(q, x)`` is consistent iff ``q = delta[q_prev, letter[x]]`` for some ``q_prev``; the set
    of consistent pairs is closed under product transitions, so solving on it is exact.
    """
    A, L = delta.shape
    img = np.zeros((L, A), np.uint8)
    for q in range(A):
        for l in range(L):
            d = delta[q, l]
            if d >= 0:
                img[l, d] = 1
    out = np.zeros(A * n_states, np.uint8)
    for x in range(n_states):
        l = letter[x]
        for q in range(A):
            if img[l, q]:
                out[q * n_states + x] = 1
    return out


@njit(cache=True)
def initial_alive1(alive0, post_indptr, post_indices, pair_sink, letter, delta, n_states, n_inputs):
    """Environment vertices ``(q, x, u)`` that cannot reach the sink in one step."""
    A = delta.shape[0]
    P = n_states * n_inputs
    out = np.zeros(A * P, np.uint8)
    for q in range(A):
        for x in range(n_states):
            if not alive0[q * n_states + x]:
                continue
            for u in range(n_inputs):
                p = x * n_inputs + u
                if pair_sink[p]:
                    continue
                ok = True
                for k in range(post_indptr[p], post_indptr[p + 1]):
                    if delta[q, letter[post_indices[k]]] < 0:
                        ok = False
                        break
                if ok:
                    out[q * P + p] = 1
    return out


# ------------------------------------------------------------------------------------------
# attractors, deterministic semantics (one successor per pair: a one-player game)
# ------------------------------------------------------------------------------------------
@njit(cache=True)
def attr0_det(
    alive0, target, strat, succ, letter, delta, pred_indptr, pred_pairs, inv_indptr, inv_q, n_states, n_inputs
):
    """Controller attractor of ``target`` inside the subgame ``alive0`` (reachability).

    Newly attracted vertices get ``strat[v]`` = the input that moves one BFS layer closer to
    ``target`` (attractor rank decreasing).  Linear in the product transitions.

    A queued vertex whose predecessors lie only in layers (automaton states) with nothing left to attract is not
    expanded: the same attractor, order and strategy (reference: ``tests/reference_games_det.py``); a target
    covering a layer (the accepting sink "true" of a reach specification) is not walked.
    """
    A = delta.shape[0]
    N = n_states
    M = n_inputs
    attr = np.zeros(A * N, np.uint8)
    queue = np.empty(A * N, np.int64)
    pend = np.zeros(A, np.int64)  # per automaton state, the vertices of the subgame not attracted yet
    head = 0
    tail = 0
    left = 0
    for v in range(A * N):
        if alive0[v]:
            if target[v]:
                attr[v] = 1
                queue[tail] = v
                tail += 1
            else:
                pend[v // N] += 1
                left += 1
    while head < tail and left > 0:
        t = queue[head]
        head += 1
        qt = t // N
        xt = t - qt * N
        base = letter[xt] * A + qt
        j0 = inv_indptr[base]
        j1 = inv_indptr[base + 1]
        some = False
        for j in range(j0, j1):
            if pend[inv_q[j]] > 0:
                some = True
                break
        if not some:
            continue
        for k in range(pred_indptr[xt], pred_indptr[xt + 1]):
            p = pred_pairs[k]
            x = p // M
            for j in range(j0, j1):
                q = inv_q[j]
                v = q * N + x
                if alive0[v] and not attr[v]:
                    attr[v] = 1
                    strat[v] = p - x * M
                    pend[q] -= 1
                    left -= 1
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
    pend = np.zeros(A, np.int64)  # per automaton state, the vertices of the subgame not attracted yet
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
        else:
            pend[q] += 1
    while head < tail:
        t = queue[head]
        head += 1
        qt = t // N
        xt = t - qt * N
        base = letter[xt] * A + qt
        j0 = inv_indptr[base]
        j1 = inv_indptr[base + 1]
        some = False
        for j in range(j0, j1):
            if pend[inv_q[j]] > 0:
                some = True
                break
        if not some:
            continue
        for k in range(pred_indptr[xt], pred_indptr[xt + 1]):
            p = pred_pairs[k]
            x = p // M
            for j in range(j0, j1):
                q = inv_q[j]
                v = q * N + x
                if alive0[v] and not attr[v]:
                    cnt[v] -= 1
                    if cnt[v] == 0:
                        attr[v] = 1
                        pend[q] -= 1
                        queue[tail] = v
                        tail += 1
    return attr


@njit(cache=True)
def choose_stay_det(U, alive0, strat, succ, letter, delta, n_states, n_inputs):
    """For every vertex of ``U`` pick an input whose successor stays in the subgame."""
    A = delta.shape[0]
    N = n_states
    M = n_inputs
    for v in range(A * N):
        if not (U[v] and alive0[v]):
            continue
        q = v // N
        x = v - q * N
        for u in range(M):
            xs = succ[x * M + u]
            if xs < 0:
                continue
            qs = delta[q, letter[xs]]
            if qs >= 0 and alive0[qs * N + xs]:
                strat[v] = u
                break


# ------------------------------------------------------------------------------------------
# attractors, game semantics (every related successor)
# ------------------------------------------------------------------------------------------
@njit(cache=True)
def choose_stay_all(U, alive0, alive1, strat, post_indptr, post_indices, letter, delta, n_states, n_inputs):
    """For every vertex of ``U`` pick a live input, preferring one whose successors all stay."""
    A = delta.shape[0]
    N = n_states
    M = n_inputs
    P = N * M
    for v in range(A * N):
        if not (U[v] and alive0[v]):
            continue
        q = v // N
        x = v - q * N
        first = -1
        for u in range(M):
            p = x * M + u
            if not alive1[q * P + p]:
                continue
            if first < 0:
                first = u
            ok = True
            for k in range(post_indptr[p], post_indptr[p + 1]):
                xs = post_indices[k]
                qs = delta[q, letter[xs]]
                if qs < 0 or not alive0[qs * N + xs]:
                    ok = False
                    break
            if ok:
                first = u
                break
        if first >= 0:
            strat[v] = first


# ------------------------------------------------------------------------------------------
# closed loop: abstract run (refinement mode a) and state feedback (mode b)
# ------------------------------------------------------------------------------------------
@njit(cache=True)
def abstract_run_kernel(s0, q0, steps, succ, letter, delta, strat, n_states, n_inputs):
    """Run ``S_cont || S_q`` from ``(q0, s0)`` for ``steps`` steps along nearest successors.

    Returns ``(states, inputs, aut_states, n_done)``; ``n_done < steps`` when the run left the
    winning region (strategy ``-1``) or the domain.
    """
    states = np.full(steps + 1, -1, np.int64)
    inputs = np.full(steps, -1, np.int64)
    auts = np.full(steps + 1, -1, np.int64)
    s = s0
    q = q0
    states[0] = s
    auts[0] = q
    for k in range(steps):
        u = strat[q * n_states + s]
        if u < 0:
            return states, inputs, auts, k
        inputs[k] = u
        s2 = succ[s * n_inputs + u]
        if s2 < 0:
            return states, inputs, auts, k
        q2 = delta[q, letter[s2]]
        if q2 < 0:
            return states, inputs, auts, k
        s = s2
        q = q2
        states[k + 1] = s
        auts[k + 1] = q
    return states, inputs, auts, steps


class FeedbackTables(NamedTuple):
    """Refinement mode (b): the one table type of the state-feedback refinement.

    Built by :func:`stochabs_nb.synthesis.refine_feedback_tables`, read by :func:`feedback_step`
    (``u, q, s = feedback_step(x, q_prev, eta, k_lo, shape, strides, lattice_to_state, is_box,
    letter_of_state, aut_delta, strategy_flat, n_states)`` at every sampling time, ``q_prev =
    aut_init`` at time 0; apply ``inputs[u]``, ``u = -1``: outside the winning region) and, as one
    bundled argument, by the simulation kernels (:func:`stochabs_nb._kernels.sde.feedback_kernel`).
    Every array is a fresh C-contiguous copy with the kernels' dtypes (int64, float64).

    Attributes
    ----------
    strategy_flat : (n_aut * n_states,) int64
        ``strategy[q, s]`` at ``q * n_states + s`` (-1 outside the winning region).
    aut_delta : (n_aut, 2**len(aps)) int64
        Automaton transitions (-1 = rejecting sink).
    letter_of_state : (n_states,) int64
        Letter of every abstract state.
    aut_init : int
        Automaton state before the first observation.
    inputs : (n_inputs, m) float64
        ``[U]_mu``.
    eta : float
        Grid step.
    k_lo, shape, strides : (n,) int64
        Lattice of the grid's bounding box.
    lattice_to_state : int64 array
        Lattice index -> state (-1 off the grid); unused (one entry) on a box grid.
    is_box : bool
        The grid is a full box (state = lattice index).
    n_states : int
        States of the grid.
    tau : float
        Sampling time of the model (``nan`` if it has none).

    References
    ----------
    Section 5 (``existence``): the tables of the refinement of an abstract controller to the concrete system (the
    feedback composition of the proposition after Corollary 5.4 (``theorem10``), from Tabuada's book). Not from the
    paper: the table layout and the product with the specification's automaton.
    """

    strategy_flat: np.ndarray
    aut_delta: np.ndarray
    letter_of_state: np.ndarray
    aut_init: int
    inputs: np.ndarray
    eta: float
    k_lo: np.ndarray
    shape: np.ndarray
    strides: np.ndarray
    lattice_to_state: np.ndarray
    is_box: bool
    n_states: int
    tau: float


@njit(cache=True)
def nearest_state(x, eta, k_lo, shape, strides, lattice_to_state, is_box):
    """Nearest grid state of the concrete point ``x`` (round half away from zero), or ``-1``.

    The argument order of the feedback tables over the one lattice rounding,
    :func:`stochabs_nb._kernels.lattice.nearest_state` (same convention as
    :meth:`stochabs_nb.sets.grid.Grid.nearest`; a non-finite coordinate gives ``-1``).

    Parameters
    ----------
    x : (n,) float64 array
        The concrete point.
    eta : float
        Lattice spacing.
    k_lo, shape, strides : int64 arrays
        Lowest integer multiple, extent and C-order strides of the bounding lattice.
    lattice_to_state : int64 array
        Lattice cell -> state (-1 in holes; unused for a box).
    is_box : bool
        The grid is a box (state = lattice index).

    Returns
    -------
    int
        The state, or -1.
    """
    return _lattice_nearest(x, eta, k_lo, shape, strides, is_box, lattice_to_state)


@njit(cache=True)
def feedback_step(x, q_prev, eta, k_lo, shape, strides, lattice_to_state, is_box, letter, delta, strat, n_states):
    """One sampling instant of the state-feedback refinement (mode b).

    Quantise ``x`` to its nearest grid state ``s``, update the automaton
    ``q = delta[q_prev, letter[s]]`` (pass ``q_prev = aut_init`` at time 0) and return
    ``(u, q, s)`` with ``u = strat[q, s]`` the input index.  ``u = -1`` when ``x`` is outside
    ``[D]_eta``, the automaton rejected, or ``(q, s)`` is not winning; ``q = -1`` / ``s = -1``
    mark the first two cases.

    Parameters
    ----------
    x : (n,) float64 array
        Concrete state at the sampling time.
    q_prev : int
        Automaton state before the observation (``aut_init`` at time 0).
    eta, k_lo, shape, strides, lattice_to_state, is_box
        The grid (fields of :class:`FeedbackTables`).
    letter, delta, strat : int arrays
        ``letter_of_state``, ``aut_delta`` and ``strategy_flat`` of :class:`FeedbackTables`.
    n_states : int
        States of the grid.

    Returns
    -------
    (u, q, s) : (int, int, int)
        Input index, automaton state after the update, quantised state.

    References
    ----------
    Section 5 (``existence``): one sampling instant of the refinement of an abstract controller to the concrete
    system (the feedback composition of the proposition after Corollary 5.4 (``theorem10``)). Not from the paper:
    the quantisation to the nearest grid state and the automaton update of the product.
    """
    s = nearest_state(x, eta, k_lo, shape, strides, lattice_to_state, is_box)
    if s < 0 or q_prev < 0:
        return -1, q_prev, s
    q = delta[q_prev, letter[s]]
    if q < 0:
        return -1, -1, s
    return strat[q * n_states + s], q, s


# ------------------------------------------------------------------------------------------
# baseline for the benchmark: a straightforward NumPy fixpoint iteration
# ------------------------------------------------------------------------------------------
@njit(cache=True)
def pred_count_det(succ, n_states, used_x):
    """Indptr of the predecessor CSR of a deterministic successor array (``-1`` skipped), over the pairs of the
    states ``x`` with ``used_x[x] != 0`` (a consistent automaton state; no subgame holds another pair)."""
    cnt = np.zeros(n_states + 1, np.int64)
    M = succ.size // n_states if n_states > 0 else 0
    for x in range(n_states):
        if not used_x[x]:
            continue
        for p in range(x * M, x * M + M):
            s = succ[p]
            if s >= 0:
                cnt[s + 1] += 1
    for i in range(n_states):
        cnt[i + 1] += cnt[i]
    return cnt


@njit(cache=True)
def pred_fill_det(succ, used_x, pred_indptr, pred_pairs):
    """Fill the predecessor pairs (increasing per successor) of the used states, as :func:`pred_count_det`."""
    fill = pred_indptr[:-1].copy()
    n_states = pred_indptr.size - 1
    M = succ.size // n_states if n_states > 0 else 0
    for x in range(n_states):
        if not used_x[x]:
            continue
        for p in range(x * M, x * M + M):
            s = succ[p]
            if s >= 0:
                pred_pairs[fill[s]] = p
                fill[s] += 1


@njit(cache=True)
def check_indptr(indptr):
    """``(first, last, decreases)`` of a CSR indptr in one pass (no temporary array).

    ``decreases`` is True when some row has a negative length.
    """
    dec = False
    for p in range(indptr.size - 1):
        if indptr[p + 1] < indptr[p]:
            dec = True
            break
    return indptr[0], indptr[indptr.size - 1], dec


@njit(cache=True)
def index_range(indices, n):
    """``(lo, hi)``: least and greatest of ``indices[:n]`` (``(0, -1)`` when ``n == 0``), one pass."""
    if n <= 0:
        return 0, -1
    lo = indices[0]
    hi = indices[0]
    for k in range(1, n):
        s = indices[k]
        lo = min(lo, s)
        hi = max(hi, s)
    return lo, hi


@njit(cache=True)
def live_pairs(alive0, post_indptr, post_indices, letter, delta, n_states, n_inputs):
    """The initial environment vertices and the predecessor counts over the pairs that can ever be used.

    Only the rows of pairs ``(x, u)`` with some controller vertex ``(q, x)`` in ``alive0`` are read
    (the consistent pairs: on a safety-like formula a small part of the grid).  For them:
    ``alive1[q, x, u] = 1`` when ``(q, x)`` is in ``alive0``, the row holds no sink and no successor
    makes the automaton reject (what :func:`initial_alive1` gives); a pair is *live* when some ``q``
    has it in ``alive1``.  Every later subgame is inside ``alive1``, and every kernel that walks the
    predecessor lists skips the environment vertices outside it, so the lists may leave out the
    pairs that are not live: the searches, attractors and strategies are those of the full lists.

    Returns
    -------
    (alive1, dead, dups, bad, pred_indptr)
        ``alive1`` (``n_aut * n_states * n_inputs``,) uint8; ``dead[p] = 1`` for the pairs that are
        not live (the ``skip`` of :func:`pred_fill`); ``dups``: some read row repeats a state (the
        counts then count the repeats: clean the rows and call again); ``bad``: some read entry is
        outside ``[-1, n_states)`` (nothing is indexed with it); ``pred_indptr`` (``n_states + 1``,):
        the indptr of the predecessor CSR over the live pairs.
    """
    A = delta.shape[0]
    N = n_states
    M = n_inputs
    P = N * M
    out = np.zeros(A * P, np.uint8)
    dead = np.ones(P, np.uint8)
    cnt = np.zeros(N + 1, np.int64)
    dups = False
    bad = False
    for x in range(N):
        anyq = False
        for q in range(A):
            if alive0[q * N + x]:
                anyq = True
                break
        if not anyq:
            continue
        for u in range(M):
            p = x * M + u
            a = post_indptr[p]
            b = post_indptr[p + 1]
            has_sink = False
            prev = -1
            ordered = True
            for k in range(a, b):
                s = post_indices[k]
                if s < 0:
                    has_sink = True
                    if s < -1:
                        bad = True
                elif s >= N:
                    bad = True
                    has_sink = True
                elif s <= prev:
                    ordered = False
                else:
                    prev = s
            if has_sink:
                continue
            if not ordered and not dups:
                for k in range(a, b):
                    s = post_indices[k]
                    for k2 in range(a, k):
                        if post_indices[k2] == s:
                            dups = True
                            break
                    if dups:
                        break
            live = False
            for q in range(A):
                if not alive0[q * N + x]:
                    continue
                ok = True
                for k in range(a, b):
                    if delta[q, letter[post_indices[k]]] < 0:
                        ok = False
                        break
                if ok:
                    out[q * P + p] = 1
                    live = True
            if live:
                dead[p] = 0
                for k in range(a, b):
                    cnt[post_indices[k] + 1] += 1
    for i in range(N):
        cnt[i + 1] += cnt[i]
    return out, dead, dups, bad, cnt


@njit(cache=True)
def attr0_all_rest(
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
    cnt1,
    rest1,
):
    """Controller attractor in the game semantics, with caller-given buffers; the environment part returned as what
        is left.

        An environment vertex ``(q, x, u)`` is attracted once *all* its successors in the subgame are (a counter per
        vertex); a controller vertex once one of its inputs is.

        ``cnt1`` (``n_aut * n_states * n_inputs``, int32) must be zero (a fresh ``np.zeros``: its pages
        are mapped only where a counter is written) and ``rest1`` a copy of ``alive1``; on return
        ``rest1 = alive1 & ~attr1`` (the environment vertices of the complement subgame, the only use
        of ``attr1``).  Returns ``attr0`` and writes the attractor strategy.  (The previous kernel, which returned
    ``attr1``, is the reference of ``tests/reference_games.py``.)
    """
    A = delta.shape[0]
    N = n_states
    M = n_inputs
    P = N * M
    attr0 = np.zeros(A * N, np.uint8)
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
        j0 = inv_indptr[base]
        j1 = inv_indptr[base + 1]
        for k in range(pred_indptr[xt], pred_indptr[xt + 1]):
            p = pred_pairs[k]
            for j in range(j0, j1):
                q = inv_q[j]
                w = q * P + p
                c = cnt1[w]
                if c > 0:  # counted, hence in alive1 (and its controller vertex in alive0)
                    c -= 1
                    cnt1[w] = c
                    if c == 0:
                        rest1[w] = 0
                        x = p // M
                        v = q * N + x
                        if alive0[v] and not attr0[v]:
                            attr0[v] = 1
                            strat[v] = p - x * M
                            queue[tail] = v
                            tail += 1
    return attr0


@njit(cache=True)
def attr1_all_rest(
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
    rest1,
):
    """Environment attractor in the game semantics, writing the environment part as what is left: ``rest1`` (a copy of
    ``alive1`` on entry) becomes ``alive1 & ~attr1``.  Returns ``attr0``.  (Reference: ``tests/reference_games.py``.)"""
    A = delta.shape[0]
    N = n_states
    M = n_inputs
    P = N * M
    attr0 = np.zeros(A * N, np.uint8)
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
        j0 = inv_indptr[base]
        j1 = inv_indptr[base + 1]
        for k in range(pred_indptr[xt], pred_indptr[xt + 1]):
            p = pred_pairs[k]
            for j in range(j0, j1):
                q = inv_q[j]
                w = q * P + p
                if rest1[w]:  # alive1 and not yet attracted
                    rest1[w] = 0
                    x = p // M
                    v = q * N + x
                    if alive0[v] and not attr0[v]:
                        cnt0[v] -= 1
                        if cnt0[v] == 0:
                            attr0[v] = 1
                            queue[tail] = v
                            tail += 1
    return attr0


@njit(cache=True)
def mask_minus(alive, attr):
    """``alive & ~attr`` for uint8 masks in one pass (one output array, no temporary)."""
    out = np.empty(alive.size, np.uint8)
    for i in range(alive.size):
        out[i] = alive[i] & (attr[i] ^ 1)
    return out
