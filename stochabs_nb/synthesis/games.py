"""The product game of a symbolic model and a parity automaton, solved by Zielonka's algorithm.

The product with ``S_q`` is never built as objects: the Numba kernels of
:mod:`stochabs_nb._kernels.games` walk (automaton state, abstract state) pairs and compute attractors
in time linear in the product transitions (reverse CSR, counters).  Zielonka's algorithm (recursive
over the priorities; each level a loop of attractors) solves the parity game; safety, reachability,
Büchi and co-Büchi are its special cases and cost one to a few attractors per iteration.
A subgame of one priority is decided without an attractor (``_Game.shortcuts``), and the attractors do not
search the automaton layers with nothing left to attract (a reach target's accepting sink layer), so safety costs
the sink attractor alone and reachability one attractor more, with the winning sets and strategies of the full
recursion (``tests/test_games_shortcuts.py``).  Two semantics: ``"deterministic"`` (the model's
``successors="nearest"``: no adversary) and ``"game"`` (``successors="all"``: the controller must win for every
related successor).  The out-of-domain
sink ``-1`` loses.  :func:`estimate_memory` bounds the peak memory before anything is allocated.

On a model whose ``"all"`` relation is implicit successor boxes (``model.boxes``), :class:`_BoxGame` runs the
same Zielonka driver on the kernels of :mod:`stochabs_nb._kernels.games_boxes`: the pairs grouped by their box
(same nearest successor, same shape), one counter and one flag per (automaton state, group), the predecessors
found from the inverse of the nearest map; no row is stored, and the winning sets and strategies are those of
the CSR game on ``model.boxes.to_csr()``, bit for bit (``tests/test_games_boxes.py``).
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from stochabs_nb._kernels import games as K
from stochabs_nb._kernels import games_boxes as KB
from stochabs_nb.core.coerce import boolean, choice, integer
from stochabs_nb.core.memory import available_memory, budget, require
from stochabs_nb.synthesis.spec import Automaton, SpecError, _short
from stochabs_nb.synthesis._box_args import box_args

__all__ = ["estimate_memory", "check_memory", "normalize_semantics"]


def _readonly(a: np.ndarray) -> np.ndarray:
    """A read-only view of ``a``: a kernel's input is always typed read-only, so one specialisation is compiled
    whether the caller's array was writable (a fresh copy) or not (a frozen model's)."""
    v = a.view()
    v.flags.writeable = False
    return v


def _int_kernel_array(a) -> np.ndarray:
    """A C-contiguous int32/int64 array (the dtypes the kernels are compiled for), read-only (:func:`_readonly`)."""
    a = np.asarray(a)
    dt = a.dtype if a.dtype in (np.dtype(np.int32), np.dtype(np.int64)) else np.dtype(np.int64)
    return _readonly(np.ascontiguousarray(a, dtype=dt))


def _inverse_table(delta: np.ndarray):
    """CSR of the inverse automaton table: for letter ``l`` and state ``q'`` the states ``q`` (increasing)
    with ``delta[q, l] == q'``, at ``inv_q[inv_indptr[l * A + q'] : inv_indptr[l * A + q' + 1]]``."""
    A, L = delta.shape
    q_of, l_of = np.divmod(np.arange(A * L, dtype=np.int64), L)  # q-major, as the kernels expect per bucket
    d = delta.reshape(-1).astype(np.int64)
    ok = d >= 0
    key = l_of[ok] * A + d[ok]
    order = np.argsort(key, kind="stable")  # stable: within a bucket q stays increasing
    inv_q = q_of[ok][order].astype(np.int32)
    inv_indptr = np.zeros(L * A + 1, np.int64)
    np.cumsum(np.bincount(key, minlength=L * A), out=inv_indptr[1:])
    return inv_indptr, inv_q


class _Game:
    """Arrays of the implicit product game and the attractor/solve logic (Zielonka)."""

    def __init__(self, model, letter, aut: Automaton, semantics: str, *, succ=None, post=None):
        self.N = int(model.n_states)
        self.M = int(model.n_inputs)
        self.A = aut.n_aut
        self.letter = _readonly(
            np.ascontiguousarray(letter, dtype=np.int32 if letter.dtype.itemsize <= 4 else np.int64)
        )
        letter = self.letter
        self.delta = _readonly(np.ascontiguousarray(aut.delta, dtype=np.int32))
        self.prio = aut.priority
        self.semantics = semantics
        N, M, A = self.N, self.M, self.A
        P = N * M
        idt = np.int32 if P < np.iinfo(np.int32).max else np.int64
        self.inv_indptr, self.inv_q = _inverse_table(self.delta)
        self.alive_consistent = K.consistent_mask(letter, self.delta, N)
        if semantics == "deterministic":
            succ = _int_kernel_array(model.successors if succ is None else succ).reshape(-1)
            if succ.size != P:
                raise SpecError(f"model.successors has {succ.size} entries, expected n_states*n_inputs = {P}.")
            self.succ = succ
            # the predecessor lists of the pairs of states with a consistent automaton state only (no subgame holds
            # another one's vertex)
            used = np.ascontiguousarray(self.alive_consistent.reshape(A, N).any(axis=0)).view(np.uint8)
            pi = K.pred_count_det(succ, N, used)
            pp = np.empty(pi[-1], idt)
            K.pred_fill_det(succ, used, pi, pp)
            self.pred_indptr, self.pred_pairs = pi, pp
        else:
            indptr, indices = (model.post_indptr, model.post_indices) if post is None else post
            indptr = np.ascontiguousarray(np.asarray(indptr), dtype=np.int64)
            indices = _int_kernel_array(indices)
            if indptr.size != P + 1:
                raise SpecError(f"model.post_indptr has {indptr.size} entries, expected n_states*n_inputs+1 = {P + 1}.")
            # the rows of the consistent pairs only: initial environment vertices, predecessor counts
            # over the pairs that can ever be used (the others are skipped by every kernel anyway)
            alive1, dead, dups, bad, pi = K.live_pairs(self.alive_consistent, indptr, indices, letter, self.delta, N, M)
            if bad:
                raise SpecError(
                    f"model.post_indices holds values outside [-1, {N - 1}]; the model is damaged: rebuild it."
                )
            ci, cx = indptr, indices
            if dups:  # a row repeats a state: count each successor once (the cleaned rows hold no sink entry)
                ci, cx, sink = K.clean_post(indptr, indices, P)
                alive1 = K.initial_alive1(self.alive_consistent, ci, cx, sink, letter, self.delta, N, M)
                dead = np.ascontiguousarray(~alive1.reshape(A, P).any(axis=0)).view(np.uint8)
                pi = K.pred_count(ci, cx, N, dead)
                del sink
            self.post_indptr, self.post_indices, self.alive1 = ci, cx, alive1
            pp = np.empty(pi[-1], idt)
            K.pred_fill(ci, cx, dead, pi, pp)
            del dead
            self.pred_indptr, self.pred_pairs = pi, pp
            self.succ = _int_kernel_array(model.successors if succ is None else succ).reshape(-1)
        self.strat = np.full(A * N, -1, np.int32)
        self.n_attractors = 0
        prio_node = np.repeat(self.prio.astype(np.int32), N)
        self.prio_node = prio_node

    # -- attractors ----------------------------------------------------------------------
    def attr(self, player: int, alive0, alive1, target):
        """Attractor of ``target`` for ``player`` in the subgame: ``(attr0, rest1)``, ``rest1`` = the environment
        vertices of ``alive1`` outside the attractor (``None`` in the deterministic semantics)."""
        self.n_attractors += 1
        g = self
        if g.semantics == "deterministic":
            if player == 0:
                a0 = K.attr0_det(
                    alive0,
                    target,
                    g.strat,
                    g.succ,
                    g.letter,
                    g.delta,
                    g.pred_indptr,
                    g.pred_pairs,
                    g.inv_indptr,
                    g.inv_q,
                    g.N,
                    g.M,
                )
            else:
                a0 = K.attr1_det(
                    alive0,
                    target,
                    g.succ,
                    g.letter,
                    g.delta,
                    g.pred_indptr,
                    g.pred_pairs,
                    g.inv_indptr,
                    g.inv_q,
                    g.N,
                    g.M,
                )
            return a0, None
        # game semantics: the environment part comes back as what is left of alive1 (its only use);
        # the counters' zero buffer from NumPy (calloc: pages are mapped only where a counter is written)
        rest1 = alive1.copy()
        if player == 0:
            a0 = K.attr0_all_rest(
                alive0,
                alive1,
                target,
                g.strat,
                g.post_indptr,
                g.post_indices,
                g.letter,
                g.delta,
                g.pred_indptr,
                g.pred_pairs,
                g.inv_indptr,
                g.inv_q,
                g.N,
                g.M,
                np.zeros(alive1.size, np.int32),
                rest1,
            )
        else:
            a0 = K.attr1_all_rest(
                alive0,
                alive1,
                target,
                g.post_indptr,
                g.post_indices,
                g.letter,
                g.delta,
                g.pred_indptr,
                g.pred_pairs,
                g.inv_indptr,
                g.inv_q,
                g.N,
                g.M,
                rest1,
            )
        return a0, rest1

    @staticmethod
    def _minus(alive0, a0, rest1):
        """The complement subgame of an attractor ``(a0, rest1)`` of :meth:`attr` inside ``alive0``."""
        return K.mask_minus(alive0, a0), rest1

    def choose_stay(self, U, alive0, alive1):
        g = self
        if g.semantics == "deterministic":
            K.choose_stay_det(U, alive0, g.strat, g.succ, g.letter, g.delta, g.N, g.M)
        else:
            K.choose_stay_all(U, alive0, alive1, g.strat, g.post_indptr, g.post_indices, g.letter, g.delta, g.N, g.M)

    # -- Zielonka -----------------------------------------------------------------------
    #: skip the attractors whose result is known without running them (a subgame of one priority); ``False`` runs
    #: every attractor of the textbook recursion (the same winning sets and strategies: tests/test_games_shortcuts.py)
    shortcuts = True

    def zielonka(self, alive0, alive1, depth=0):
        """Winning region of the controller (uint8 mask over V0) in the subgame; writes strategies."""
        W0 = np.zeros_like(alive0)
        N, A = self.N, self.A
        pq = self.prio_node[0 : A * N : N] if N else np.zeros(A, np.int32)  # the priority of each automaton state
        while True:
            # the least priority in the subgame and its vertices, automaton state by automaton state (slices: no
            # boolean index over the whole product)
            occupied = [q for q in range(A) if alive0[q * N : (q + 1) * N].any()]
            if not occupied:
                return W0
            p = min(int(pq[q]) for q in occupied)
            if getattr(self, "shortcuts", True) and all(int(pq[q]) == p for q in occupied):
                # one priority left: the attractor of the whole subgame is the subgame (no strategy written, the
                # complement empty), so the loop below would return at once; the same result without the attractor
                if p % 2 == 0:
                    self.choose_stay(alive0, alive0, alive1)
                    return W0 | alive0
                return W0
            U = np.zeros_like(alive0)
            for q in occupied:
                if pq[q] == p:
                    U[q * N : (q + 1) * N] = alive0[q * N : (q + 1) * N]
            if p % 2 == 0:
                A0, A1 = self.attr(0, alive0, alive1, U)
                s0, s1 = self._minus(alive0, A0, A1)
                w0 = self.zielonka(s0, s1, depth + 1)
                w1 = s0 & (1 - w0)
                if not w1.any():
                    self.choose_stay(U, alive0, alive1)
                    return W0 | alive0
                B0, B1 = self.attr(1, alive0, alive1, w1)
                alive0, alive1 = self._minus(alive0, B0, B1)
            else:
                A0, A1 = self.attr(1, alive0, alive1, U)
                s0, s1 = self._minus(alive0, A0, A1)
                w0 = self.zielonka(s0, s1, depth + 1)
                if not w0.any():
                    return W0
                B0, B1 = self.attr(0, alive0, alive1, w0)
                W0 = W0 | B0
                alive0, alive1 = self._minus(alive0, B0, B1)

    def solve(self):
        """Remove the sink attractor (out of domain / rejected), then run Zielonka.

        Returns ``(winning, doomed)`` masks over V0 (``doomed``: the environment or the dynamics
        force the sink).
        """
        alive0 = self.alive_consistent
        if self.semantics == "deterministic":
            alive1 = None
        else:
            alive1 = self.alive1  # K.initial_alive1's mask, computed with the predecessor lists (K.live_pairs)
        empty = np.zeros_like(alive0)
        D0, D1 = self.attr(1, alive0, alive1, empty)
        g0, g1 = self._minus(alive0, D0, D1)
        win = self.zielonka(g0, g1)
        self.strat[win == 0] = -1
        return win, D0


class _BoxGame(_Game):
    """The game semantics on implicit successor boxes (``model.boxes``, :mod:`stochabs_nb._kernels.games_boxes`).

    The same Zielonka driver as :class:`_Game`; the attractors and ``choose_stay`` walk the boxes instead of a CSR:
    the winning sets and strategies are those of the CSR game on ``model.boxes.to_csr()`` (bit-identical).
    """

    def __init__(self, model, letter, aut: Automaton, boxes, *, succ=None):
        self.N = int(model.n_states)
        self.M = int(model.n_inputs)
        self.A = aut.n_aut
        self.letter = _readonly(
            np.ascontiguousarray(letter, dtype=np.int32 if letter.dtype.itemsize <= 4 else np.int64)
        )
        self.delta = _readonly(np.ascontiguousarray(aut.delta, dtype=np.int32))
        self.prio = aut.priority
        self.semantics = "game"
        N, M = self.N, self.M
        self.inv_indptr, self.inv_q = _inverse_table(self.delta)
        self.alive_consistent = K.consistent_mask(self.letter, self.delta, N)
        self.succ = _int_kernel_array(model.successors if succ is None else succ).reshape(-1)
        if self.succ.size != N * M:
            raise SpecError(f"model.successors has {self.succ.size} entries, expected n_states*n_inputs = {N * M}.")
        self.bx = _box_arrays(boxes, N, M)
        b = self.bx
        # a group entry is ``x << sh | u`` (sh = the bits of an input; KB.box_groups)
        self.ush = int(max(M - 1, 0)).bit_length()
        pdt = np.int32 if (N << self.ush) < np.iinfo(np.int32).max else np.int64
        (
            self.grp_ptr,
            self.grp_m,
            self.grp_code,
            self.grp_start,
            self.grp_xu,
            self.grp_kind,
            self.side_ptr,
            self.side_pred,
            self.nb_lo,
            self.nb_hi,
            side_lo,
            side_hi,
            self.covered,
        ) = KB.box_groups(
            self.succ,
            *box_args(b),
            N,
            np.empty(0, pdt),
            np.ascontiguousarray(self.alive_consistent.reshape(self.A, N).any(axis=0)).view(np.uint8),
        )
        b = self.bx = dict(b, side_lo=side_lo, side_hi=side_hi)  # the grouped side pairs' boxes
        self.grp = (
            self.grp_ptr,
            self.grp_m,
            self.grp_code,
            self.grp_start,
            self.grp_xu,
            self.grp_kind,
            self.covered,
            self.side_ptr,
            self.side_pred,
            self.nb_lo,
            self.nb_hi,
        )
        # the environment part of a subgame: one flag per (automaton state, group) (see KB.box_live)
        self.alive1 = KB.box_live(
            self.grp_m,
            self.grp_code,
            self.grp_kind,
            b["shapes"],
            b["side_lo"],
            b["side_hi"],
            b["strides"],
            b["l2s"],
            b["s2l"],
            b["is_box"],
            self.letter,
            self.delta,
        )
        self.strat = np.full(self.A * N, -1, np.int32)
        self.n_attractors = 0
        self.prio_node = np.repeat(self.prio.astype(np.int32), N)

    def attr(self, player: int, alive0, alive1, target):
        self.n_attractors += 1
        g, b = self, self.bx
        rest1 = alive1.copy()
        if player == 0:
            a0 = KB.box_attr0_rest(
                alive0,
                alive1,
                target,
                g.strat,
                *g.grp,
                b["shapes"],
                b["side_lo"],
                b["side_hi"],
                b["shape"],
                b["strides"],
                b["l2s"],
                b["s2l"],
                b["is_box"],
                g.letter,
                g.delta,
                g.inv_indptr,
                g.inv_q,
                g.M,
                rest1,
            )
        else:
            a0 = KB.box_attr1_rest(
                alive0,
                alive1,
                target,
                g.succ,
                b["codes"],
                *g.grp,
                b["shapes"],
                b["shape"],
                b["strides"],
                b["l2s"],
                b["s2l"],
                b["is_box"],
                g.letter,
                g.delta,
                g.inv_indptr,
                g.inv_q,
                g.M,
                rest1,
            )
        return a0, rest1

    def choose_stay(self, U, alive0, alive1):
        g, b = self, self.bx
        KB.box_choose_stay(
            U,
            alive0,
            alive1,
            g.strat,
            g.succ,
            b["codes"],
            g.grp_ptr,
            g.grp_start,
            g.grp_xu,
            g.grp_m,
            g.grp_code,
            g.grp_kind,
            b["shapes"],
            b["side_lo"],
            b["side_hi"],
            b["strides"],
            b["l2s"],
            b["s2l"],
            b["is_box"],
            g.letter,
            g.delta,
            g.M,
        )

    def pair_alive1(self, alive0, h) -> np.ndarray:
        """The per-pair environment vertices ``(q, x, u)`` of a subgame ``(alive0, h)`` (the CSR game's ``alive1``;
        for the tests)."""
        A, N, M = self.A, self.N, self.M
        g = np.full(N * M, -1, np.int64)  # the group of every pair (-1: none)
        xu = self.grp_xu.astype(np.int64)
        g[(xu >> self.ush) * M + (xu & ((1 << self.ush) - 1))] = np.repeat(
            np.arange(self.grp_start.size - 1), np.diff(self.grp_start)
        )
        g = g.reshape(N, M)
        hq = h.reshape(A, -1)
        out = (g >= 0)[None] & np.take(hq, np.maximum(g, 0), axis=1) & (alive0.reshape(A, N, 1) != 0)
        return out.reshape(-1).astype(np.uint8)


def _box_arrays(boxes, n_states: int, n_inputs: int) -> dict:
    """The kernels' arrays of a :class:`~stochabs_nb.abstraction.boxes.SuccessorBoxes` (checked: nothing a kernel
    indexes can be out of range)."""
    grid = boxes.grid
    n = int(grid.dim)
    P = n_states * n_inputs
    succ = np.asarray(boxes.successors)
    codes = np.ascontiguousarray(np.asarray(boxes.codes).reshape(-1))
    shapes = np.asarray(boxes.shapes, np.int64)
    if int(grid.n_states) != n_states or succ.size != P or codes.size != P:
        raise SpecError(
            f"model.boxes has {int(grid.n_states)} states and {succ.size} pairs, the model {n_states} x {n_inputs}; "
            "the model is inconsistent: rebuild it."
        )
    C = shapes.shape[0]
    has = None
    if P and int(codes.max()) >= C:  # the common case is a single reduction; which pairs only when needed
        has = succ.reshape(-1) >= 0
    if has is not None and has.any() and (C == 0 or int(codes[has].max()) >= C):
        raise SpecError(f"model.boxes.codes index beyond its {C} shapes; the model is damaged: rebuild it.")
    if C == 0:
        shapes = np.zeros((1, 2, n), np.int64)
    side = np.ascontiguousarray(np.asarray(boxes.outside_pairs, np.int64))
    if side.size and (
        int(side.min()) < 0
        or int(side.max()) >= P
        or bool((np.diff(side) <= 0).any())
        or bool((succ.reshape(-1)[side] >= 0).any())
    ):
        raise SpecError(
            "model.boxes.outside_pairs must be increasing pair indices whose nearest successor is -1; "
            "the model is damaged: rebuild it."
        )
    shape = np.asarray(grid.shape, np.int64)
    lat = int(np.prod(shape))
    if grid.is_box:
        l2s = np.zeros(1, np.int64)
        s2l = np.zeros(1, np.int64)
    else:
        l2s = np.ascontiguousarray(np.asarray(grid.lattice_to_state), np.int64)
        s2l = np.ascontiguousarray(np.asarray(grid.state_to_lattice), np.int64)
        if l2s.size != lat or s2l.size != n_states:
            raise SpecError("model.boxes.grid's lattice tables do not fit its shape; rebuild the model.")
    return {
        "codes": codes,
        "shapes": np.ascontiguousarray(shapes),
        "side_pairs": side,
        "side_lo": np.ascontiguousarray(np.asarray(boxes.outside_lo, np.int64).reshape(-1, n)),
        "side_hi": np.ascontiguousarray(np.asarray(boxes.outside_hi, np.int64).reshape(-1, n)),
        "shape": shape,
        "strides": np.ascontiguousarray(np.asarray(grid.strides, np.int64)),
        "l2s": l2s,
        "s2l": s2l,
        "is_box": bool(grid.is_box),
    }


def normalize_semantics(semantics, model) -> str:
    """The semantics name for ``model``: ``"deterministic"`` or ``"game"``.

    Parameters
    ----------
    semantics : str or None
        ``None`` follows ``model.successors_mode`` (``"nearest"`` -> deterministic, ``"all"`` ->
        game); aliases ``"nearest"``, ``"det"``, ``"all"``, ``"adversarial"``, ... are accepted.
    model : SymbolicModel

    Returns
    -------
    str

    Raises
    ------
    SpecError
        An unknown name, or the game semantics on a model with neither ``boxes`` nor ``post_indptr``/``post_indices``.

    References
    ----------
    Equation (5.1) (``T2``): the transition relation of ``S_q(Sigma)``, read either through the nearest successor
    (``"deterministic"``) or with every related successor chosen by an adversary (``"game"``). Not from the paper:
    the two semantics and their names are the toolkit's.
    """
    mode = getattr(model, "successors_mode", "nearest")
    if semantics is None:
        semantics = mode
    if not isinstance(semantics, str):
        raise SpecError(
            f"Unknown semantics {_short(semantics)} (type {type(semantics).__name__}); use 'deterministic' "
            "(successors='nearest') or 'game' (successors='all'), or None to follow the model."
        )
    s = semantics.lower()
    if s in ("deterministic", "nearest", "det"):
        return "deterministic"
    if s in ("game", "all", "nondeterministic", "non-deterministic", "adversarial"):
        if getattr(model, "boxes", None) is None and (
            getattr(model, "post_indptr", None) is None or getattr(model, "post_indices", None) is None
        ):
            raise SpecError(
                "semantics='game' needs a model built with successors='all' (boxes or post_indptr/post_indices); "
                f"this model has successors_mode={mode!r}. Rebuild it with abstract(..., successors='all') "
                "or use semantics='deterministic'."
            )
        return "game"
    raise SpecError(
        f"Unknown semantics {_short(semantics)}; use 'deterministic' (successors='nearest') or 'game' "
        "(successors='all')."
    )


_norm_semantics = normalize_semantics


def _available_memory() -> int:
    return available_memory()


def estimate_memory(
    n_states: int,
    n_inputs: int,
    n_aut: int,
    semantics: str,
    n_post: Optional[int] = None,
    *,
    n_letters: int = 1,
    boxes: bool = False,
) -> int:
    """Rough peak bytes of :func:`~stochabs_nb.synthesis.synthesize` (masks, counters, queues, predecessor lists).

    Parameters
    ----------
    n_states, n_inputs : int
        Size of the symbolic model.
    n_aut : int
        States of the automaton.
    semantics : {"deterministic", "game"}
    n_post : int, optional
        Related successors in all (game semantics; default ``4 n_states n_inputs``).
    n_letters : int
        Columns of the automaton tables (the controller's ``2**len(aps)`` plus the occurring letters
        the game reads); default 1.
    boxes : bool
        The game semantics on implicit successor boxes (``model.boxes``): no predecessor lists of the
        relation (``n_post`` is ignored); the pairs grouped by their box, a counter and a flag per
        (automaton state, group) (bounded with one group per pair).

    Returns
    -------
    int
        Bytes.

    Raises
    ------
    ValueError
        A size that is not a non-negative integer, or an unknown semantics.

    References
    ----------
    Not from the paper: a bound on the arrays of the toolkit's game solver (Zielonka's algorithm on the product
    with a parity automaton, attractors with counters).
    """
    n_states = integer("n_states", n_states, low=0)
    n_inputs = integer("n_inputs", n_inputs, low=0)
    n_aut = integer("n_aut", n_aut, low=0)
    n_letters = integer("n_letters", n_letters, low=0)
    semantics = choice("semantics", semantics, ("deterministic", "game"))
    V0 = n_aut * n_states
    P = n_states * n_inputs
    b = 40 * V0 + 8 * P + 8 * n_states + 4 * n_aut * n_letters
    if semantics == "game" and boolean("boxes", boxes):
        b += 16 * P + 8 * n_states + 9 * n_aut * P  # groups <= pairs: their counters and flags bounded by pairs
    elif semantics == "game":
        n_post = 4 * P if n_post is None else integer("n_post", n_post, low=0)
        b += 12 * n_aut * P + 5 * n_post
    return int(b)


def check_memory(model, n_aut, sem, *, n_letters: int = 1, memory_budget=None):
    """Refuse a synthesis whose :func:`estimate_memory` exceeds the budget, before anything is allocated.

    The budget is ``memory_budget`` capped at the available memory (:func:`stochabs_nb.core.memory.budget`),
    and at most 90 % of the available memory.

    Parameters
    ----------
    model : SymbolicModel
    n_aut : int
        States of the automaton.
    sem : {"deterministic", "game"}
    n_letters : int
        Columns of the automaton tables (see :func:`estimate_memory`).
    memory_budget : int, optional
        Bytes the synthesis may use (default: 90 % of the available memory).

    Returns
    -------
    None

    Raises
    ------
    MemoryBudgetError
        Not enough memory (with what to change; a :class:`ValueError`).
    ValueError
        A ``memory_budget`` that is not a positive size, or sizes that are not non-negative integers
        (:func:`estimate_memory`).

    References
    ----------
    Not from the paper: a guard of the toolkit's game solver (Zielonka's algorithm, attractors) against running out
    of memory.
    """
    n_post = None
    on_boxes = sem == "game" and getattr(model, "boxes", None) is not None
    if sem == "game" and not on_boxes:
        n_post = int(np.asarray(model.post_indptr)[-1])
    N, M = int(model.n_states), int(model.n_inputs)
    need = estimate_memory(N, M, n_aut, sem, n_post, n_letters=n_letters, boxes=on_boxes)
    limit = int(0.9 * _available_memory())
    if memory_budget is not None:
        limit = min(limit, budget(memory_budget))
    require(
        need,
        f"Synthesis ({need / 2**30:.3g} GiB: {n_aut} automaton states x {N} states x {M} inputs, {sem} semantics)",
        limit,
        suggestion="Use a coarser grid, fewer inputs, a simpler formula, or the deterministic semantics.",
    )


_check_memory = check_memory
