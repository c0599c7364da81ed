"""Controller synthesis on the symbolic model ``S_q(Sigma)`` for LTL specifications.

The paper's case studies (Section `Case Studies`) synthesise controllers for
``<>[]W1 & <>(W1 & <>W2)`` (pendulum) and ``<>[]W & []Z`` (DC motor) with Pessoa's fixpoint
algorithms ("standard algorithms from game theory"), and the method serves any LTL formula.
This module does that for any LTL formula in Spot's syntax:

1. Spot translates the formula into a deterministic, complete, state-based parity automaton
   (min-even parity: the run is accepting iff the smallest priority seen infinitely often is
   even).  The automaton becomes arrays: ``aut_delta[q, letter]`` (``-1`` = rejecting sink)
   and a priority per state.
2. The product with ``S_q`` is never built as objects.  Numba kernels
   (:mod:`stochabs_nb._synthesis_kernels`) walk (automaton state, abstract state) pairs and
   compute attractors in time linear in the product transitions (reverse CSR, counters).
3. Zielonka's algorithm (recursive over the priorities; each level a loop of attractors)
   solves the parity game.  Safety (``[]Z``: only the sink matters), reachability and Büchi
   (two priorities), co-Büchi (``<>[]W``) are its special cases and cost one to a few
   attractors per iteration.  Two semantics: ``"deterministic"`` (the model's
   ``successors="nearest"``: the controller picks the input and the successor is the nearest
   grid point, no adversary) and ``"game"`` (``successors="all"``: the controller must win for
   every related successor).  The out-of-domain sink ``-1`` loses.
4. :class:`Controller` holds the winning region and a memoryful strategy (a positional
   strategy on the product: abstract state and automaton state → input index), whose
   reachability parts decrease the attractor rank.
5. Refinement (the paper's Proposition: ``S'_cont = S_cont || S_q`` used as a controller for
   ``S_tau(Sigma)``): :func:`refine_abstract_run` (mode a, the paper's "unique input signal":
   the controller runs ``S_q`` from the nearest grid point of ``x0``) and
   :func:`refine_feedback_tables` (mode b, quantise the concrete state to the nearest grid
   point at every sampling time; arrays for :func:`stochabs_nb._synthesis_kernels.feedback_step`).

Conventions (docs/INTERFACES.md): after observing the abstract state ``x`` the automaton moves
``q <- aut_delta[q, letter(x)]``; a run starts with ``q0 = aut_delta[aut_init, letter(x0)]``;
``strategy[q, x]`` and ``winning[q, x]`` refer to the pair after that update.  Pairs
``(q, x)`` that cannot occur after an update (``q`` not in ``aut_delta[:, letter(x)]``) are
not solved: ``winning`` is False and ``strategy`` is -1 there, ``losing_cause`` is -1.
"""
from __future__ import annotations

import json
import os
import re
import tempfile
import time
import zlib
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, NamedTuple, Optional, Sequence

import numpy as np

from stochabs_nb._kernels import games as K
from stochabs_nb.core.memory import available_memory
from stochabs_nb.sets.boxes import Box, BoxUnion, FiniteSet, as_set

__all__ = [
    "synthesize", "Controller", "SpecError",
    "safety", "reach", "reach_avoid", "reach_and_stay", "reach_stay_while", "sequence",
    "refine_abstract_run", "refine_feedback_tables", "AbstractRunRefinement", "FeedbackTables",
    "feedback_step", "translate", "Automaton", "case_report", "format_case_report", "warm_up",
    "estimate_memory",
]

feedback_step = K.feedback_step

_FORMAT_VERSION = 1
_MAX_APS = 16
_OPERATOR_NAMES = {"F", "G", "X", "U", "W", "R", "M", "V", "true", "false", "xor", "1", "0"}


class SpecError(ValueError):
    """A specification, its labels, or the model/system they are paired with is not usable."""


# ------------------------------------------------------------------------------------------
# shortcut constructors
# ------------------------------------------------------------------------------------------
def _q(name: str) -> str:
    """Quote a proposition name for Spot (names such as ``W`` collide with operators)."""
    if '"' in name:
        raise SpecError(f"Proposition name {name!r} must not contain a double quote.")
    return f'"{name}"'


def safety(Z, name: str = "Z") -> tuple[str, dict]:
    """Safety ``[]Z``: stay in ``Z`` forever.

    Parameters
    ----------
    Z : Box or BoxUnion
        Safe region.
    name : str
        Proposition name.

    Returns
    -------
    (spec, labels) : (str, dict)
        Arguments for :func:`synthesize`: ``synthesize(model, *safety(Z))``.
    """
    return f"G {_q(name)}", {name: Z}


def reach(W, name: str = "W") -> tuple[str, dict]:
    """Reachability ``<>W``.

    Parameters
    ----------
    W : Box or BoxUnion
        Target region.
    name : str
        Proposition name.

    Returns
    -------
    (spec, labels) : (str, dict)
    """
    return f"F {_q(name)}", {name: W}


def reach_avoid(W, A, names: tuple[str, str] = ("W", "A"), *, margin: float = 0.0) -> tuple[str, dict]:
    """Reach-avoid ``(!A) U W``: reach ``W`` without touching ``A`` before.

    ``A`` occurs negated.  The guarantees that a refined controller carries to the stochastic system
    are for the inflated formula ``phi^r`` (:func:`stochabs_nb.guarantees.inflate_formula`), in which
    the target is *inflated* to ``W^r`` but the avoided set is *eroded* to ``A^{-r}`` (the concrete
    path only avoids the points deeper than ``r`` inside ``A``; docs/sound_guarantees.md).  To have the
    concrete closed loop avoid ``A`` itself and reach ``W`` itself, synthesise with a ``margin >= r``:
    the labels are then ``A^margin`` (inflated) and ``W^{-margin}`` (eroded), and
    ``(A^margin)^{-r} ⊇ A``, ``(W^{-margin})^r ⊆ W``.

    Parameters
    ----------
    W, A : Box or BoxUnion
        Target and region to avoid (until the target is reached).
    names : (str, str)
        Proposition names of ``W`` and ``A``.
    margin : float
        Robustness margin (``>= 0``, inf-norm): ``A`` is inflated and ``W`` eroded by it in the labels.

    Returns
    -------
    (spec, labels) : (str, dict)

    Raises
    ------
    SpecError
        Equal names, a negative margin, or a target that the margin erodes away.
    """
    w, a = names
    if w == a:
        raise SpecError("reach_avoid needs two different proposition names.")
    margin = float(margin)
    if not np.isfinite(margin) or margin < 0:
        raise SpecError(f"margin must be a finite non-negative number, got {margin}.")
    if margin > 0:
        from stochabs_nb.guarantees import ErodedSet

        Wm = ErodedSet(as_set(W, w), margin).boxes
        if not Wm:
            raise SpecError(f"The target {w} is empty after eroding it by the margin {margin:g} (it is at most "
                            f"{2 * margin:g} wide); use a smaller margin or a larger target.")
        W = Wm[0] if len(Wm) == 1 else BoxUnion(Wm)
        A = as_set(A, a).inflate(margin)
    return f"(!{_q(a)}) U {_q(w)}", {w: W, a: A}


def reach_and_stay(W, name: str = "W") -> tuple[str, dict]:
    """Reach and stay ``<>[]W``.

    Parameters
    ----------
    W : Box or BoxUnion
    name : str

    Returns
    -------
    (spec, labels) : (str, dict)
    """
    return f"F G {_q(name)}", {name: W}


def reach_stay_while(W, Z, names: tuple[str, str] = ("W", "Z")) -> tuple[str, dict]:
    """Reach and stay while staying ``<>[]W & []Z`` (the paper's DC-motor specification).

    Parameters
    ----------
    W, Z : Box or BoxUnion
        Region to reach and stay in, region to stay in throughout.
    names : (str, str)

    Returns
    -------
    (spec, labels) : (str, dict)
    """
    w, z = names
    if w == z:
        raise SpecError("reach_stay_while needs two different proposition names.")
    return f"F G {_q(w)} & G {_q(z)}", {w: W, z: Z}


def sequence(targets: Sequence, names: Optional[Sequence[str]] = None) -> tuple[str, dict]:
    """Visit the targets in order: ``<>(W1 & <>(W2 & <>(... & <>Wk)))``.

    Parameters
    ----------
    targets : sequence of Box or BoxUnion
    names : sequence of str, optional
        Default ``W1, W2, ...``.

    Returns
    -------
    (spec, labels) : (str, dict)
    """
    targets = list(targets)
    if not targets:
        raise SpecError("sequence needs at least one target region.")
    names = list(names) if names is not None else [f"W{i + 1}" for i in range(len(targets))]
    if len(names) != len(targets) or len(set(names)) != len(names):
        raise SpecError("sequence needs one distinct name per target.")
    spec = f"F {_q(names[-1])}"
    for nm in reversed(names[:-1]):
        spec = f"F ({_q(nm)} & {spec})"
    return spec, dict(zip(names, targets))


# ------------------------------------------------------------------------------------------
# LTL -> deterministic parity automaton (arrays)
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Automaton:
    """A deterministic complete parity automaton as arrays (min-even, state-based).

    Attributes
    ----------
    aps : tuple of str
        Propositions; bit ``j`` of a letter is proposition ``aps[j]``.
    delta : (n_aut, 2**len(aps)) int32
        Successor per letter; ``-1`` = rejecting sink (removed from the state set).
    init : int
        Initial state (before reading the first letter).
    priority : (n_aut,) int32
        Min-even priorities, compressed to consecutive values.
    acceptance : str
        Spot's acceptance condition of the translated automaton.
    n_spot_states : int
        States of Spot's automaton before the rejecting sink was removed.
    """

    aps: tuple
    delta: np.ndarray
    init: int
    priority: np.ndarray
    acceptance: str
    n_spot_states: int
    formula: str

    @property
    def n_aut(self) -> int:
        return int(self.delta.shape[0])

    @property
    def kind(self) -> str:
        """Acceptance class: ``safety`` (all priorities even: only the sink loses), ``empty`` (all
        odd), ``buchi`` ({0, 1}; reachability is its special case), ``co-buchi`` ({1, 2}), or
        ``parity(k priorities)``."""
        pr = sorted(set(int(p) for p in self.priority))
        if all(p % 2 == 0 for p in pr):
            return "safety"
        if all(p % 2 == 1 for p in pr):
            return "empty"
        if pr == [0, 1]:
            return "buchi"
        if pr == [1, 2]:
            return "co-buchi"
        return f"parity({len(pr)} priorities)"


def _import_spot():
    try:
        import spot  # noqa: F401
        import buddy  # noqa: F401
    except ImportError as exc:  # pragma: no cover - spot is a dependency
        raise ImportError("stochabs_nb.synthesis needs Spot (pip install spottl).") from exc
    return spot, buddy


def _quote_names(spec: str, names) -> str:
    names = set(names)
    out = []
    for m in re.finditer(r'"[^"]*"|[A-Za-z_][A-Za-z0-9_]*|.', spec, flags=re.S):
        tok = m.group(0)
        if tok in names and not tok.startswith('"'):
            out.append(f'"{tok}"')
        else:
            out.append(tok)
    return "".join(out)


def _parse(spec: str, label_names):
    """Parse ``spec`` with Spot; quote label names that Spot reads as operators (``W``, ``U``, ...)."""
    spot, _ = _import_spot()
    if not isinstance(spec, str) or not spec.strip():
        raise SpecError(f"The specification must be a non-empty LTL string in Spot's syntax, got {spec!r}.")
    f, err = None, None
    try:
        f = spot.formula(spec)
    except SyntaxError as exc:
        err = str(exc)
    names = set(label_names)
    if f is None or {a.ap_name() for a in spot.atomic_prop_collect(f)} != names:
        quoted = _quote_names(spec, names)
        if quoted != spec:
            try:
                f2 = spot.formula(quoted)
                if f is None or {a.ap_name() for a in spot.atomic_prop_collect(f2)} == names:
                    f = f2
            except SyntaxError:
                pass
    if f is None:
        raise SpecError(
            f"Spot could not parse the specification {spec!r}:{err.rstrip()}\n"
            "Write the formula in Spot's LTL syntax (F, G, X, U, R, W, M, !, &, |, ->, <->); a proposition "
            "whose name is an operator letter (e.g. W) must be double-quoted: \"W\".")
    return f


def translate(spec: str, aps: Optional[Sequence[str]] = None) -> Automaton:
    """Translate an LTL formula to a deterministic parity :class:`Automaton` with Spot.

    Parameters
    ----------
    spec : str
        LTL formula in Spot's syntax.
    aps : sequence of str, optional
        Order of the propositions in the letters (default: Spot's order of the formula's
        propositions).  Must contain every proposition of the formula.

    Returns
    -------
    Automaton
    """
    spot, buddy = _import_spot()
    f = _parse(spec, aps if aps is not None else [])
    f_aps = [a.ap_name() for a in spot.atomic_prop_collect(f)]
    if aps is None:
        aps = tuple(f_aps)
    aps = tuple(aps)
    missing = set(f_aps) - set(aps)
    if missing:
        raise SpecError(f"Propositions {sorted(missing)} of {spec!r} are not in aps={list(aps)}.")
    if len(aps) > _MAX_APS:
        raise SpecError(f"{len(aps)} propositions give 2**{len(aps)} letters; at most {_MAX_APS} are supported.")
    aut = spot.translate(f, "parity min even", "deterministic", "complete", "colored", "state-based")
    if not aut.is_deterministic():  # pragma: no cover - Spot guarantees this
        raise RuntimeError(f"Spot returned a non-deterministic automaton for {spec!r}.")
    ok, is_max, is_odd = aut.acc().is_parity()
    if not ok or is_max or is_odd:  # pragma: no cover - defensive
        aut = spot.change_parity(aut, spot.parity_kind_min, spot.parity_style_even)
        ok, is_max, is_odd = aut.acc().is_parity()
        if not ok or is_max or is_odd:
            raise RuntimeError(f"Could not bring the automaton of {spec!r} to min-even parity form.")
    n_sets = aut.num_sets()
    n = aut.num_states()
    # priorities (state-based: all outgoing edges carry the state's colour)
    prio = np.empty(n, np.int64)
    for s in range(n):
        cols = set()
        for e in aut.out(s):
            cols |= set(e.acc.sets())
        prio[s] = min(cols) if cols else n_sets  # an uncoloured state is neutral
        # check the reading of the acceptance condition
        acc = aut.acc().accepting(spot.mark_t([int(prio[s])] if prio[s] < n_sets else []))
        if bool(acc) != (prio[s] % 2 == 0):  # pragma: no cover - defensive
            raise RuntimeError(f"Unexpected acceptance {aut.get_acceptance()} for colour {prio[s]}.")
    # letter cubes
    d = aut.get_dict()
    var_of = {}
    for a in aut.ap():
        var_of[a.ap_name()] = d.varnum(a)
    L = 1 << len(aps)
    cubes = []
    for l in range(L):
        c = buddy.bddtrue
        for j, ap in enumerate(aps):
            if ap in var_of:
                v = var_of[ap]
                c = c & (buddy.bdd_ithvar(v) if (l >> j) & 1 else buddy.bdd_nithvar(v))
        cubes.append(c)
    delta = np.full((n, L), -1, np.int64)
    for s in range(n):
        for e in aut.out(s):
            for l in range(L):
                if delta[s, l] < 0 and (e.cond & cubes[l]) != buddy.bddfalse:
                    delta[s, l] = e.dst
    if np.any(delta < 0):  # pragma: no cover - complete automaton
        raise RuntimeError("Spot's automaton is not complete.")
    init = int(aut.get_init_state_number())
    # remove rejecting sinks (self-loop on every letter, odd priority), unless initial
    sink = np.array([np.all(delta[s] == s) and prio[s] % 2 == 1 for s in range(n)])
    if sink[init]:
        keep = np.array([s == init for s in range(n)])
    else:
        keep = ~sink
    new = np.full(n, -1, np.int64)
    new[keep] = np.arange(int(keep.sum()))
    delta2 = np.where(delta >= 0, new[np.maximum(delta, 0)], -1)[keep].astype(np.int32)
    pr = prio[keep]
    # compress priorities (min parity: merge neighbours of equal parity)
    vals = sorted(set(int(p) for p in pr))
    remap, cur = {}, None
    for v in vals:
        if cur is None:
            cur = v % 2
        elif (v % 2) != (cur % 2):
            cur += 1
        remap[v] = cur
    pr2 = np.array([remap[int(p)] for p in pr], np.int32)
    for a in (delta2, pr2):
        a.setflags(write=False)
    return Automaton(aps=aps, delta=delta2, init=int(new[init]), priority=pr2,
                     acceptance=str(aut.get_acceptance()), n_spot_states=n, formula=str(f))


# ------------------------------------------------------------------------------------------
# labels
# ------------------------------------------------------------------------------------------
def _regions_intersect(reg, dom) -> bool:
    return any(b.intersects(d) for b in reg.boxes for d in dom.boxes)


def _region_mask(model, reg) -> np.ndarray:
    """States of the model inside ``reg`` (same test as ``Grid.mask(reg, 0)``, per axis on box grids)."""
    grid = model.grid
    if not grid.is_box:
        m = model.region(reg) if hasattr(model, "region") else grid.mask(reg)
        return np.asarray(m, dtype=bool)
    from stochabs_nb.sets.grid import GRID_TOL

    tol = GRID_TOL * grid.eta
    out = np.zeros(tuple(int(s) for s in grid.shape), dtype=bool)
    for b in reg.boxes:
        axes = []
        for i in range(grid.dim):
            xs = grid.axis_values(i)
            d = np.maximum(np.maximum(b.lo[i] - xs, xs - b.hi[i]), 0.0)
            axes.append(d <= tol)
        sub = axes[0]
        for a in axes[1:]:
            sub = np.logical_and.outer(sub, a)
        out |= sub.reshape(out.shape)
    return out.reshape(-1)


def _label_masks(model, aps, labels) -> np.ndarray:
    grid = model.grid
    dom = grid.domain
    letter = np.zeros(grid.n_states, np.int32)
    for j, ap in enumerate(aps):
        try:
            reg = as_set(labels[ap], f"label {ap!r}")
        except ValueError as exc:
            raise SpecError(str(exc)) from None
        if isinstance(reg, FiniteSet):
            raise SpecError(f"Label {ap!r} is a finite set; give a Box or BoxUnion region of the state space.")
        if reg.dim != grid.dim:
            raise SpecError(f"Label {ap!r} has dimension {reg.dim}, the model's state space has {grid.dim}.")
        if not _regions_intersect(reg, dom):
            raise SpecError(f"Label {ap!r} = {reg!r} lies outside the domain D = {dom!r}; "
                            "give a region that meets D.")
        if reg.span < grid.eta * (1 - 1e-9):
            raise SpecError(
                f"Label {ap!r} = {reg!r} is thinner than one grid cell (span {reg.span:g} < eta = {grid.eta:g}); "
                "widen it to at least eta in every dimension or refine the grid.")
        mask = _region_mask(model, reg)
        if not mask.any():
            raise SpecError(f"Label {ap!r} = {reg!r} contains no point of the grid [D]_eta (eta = {grid.eta:g}).")
        letter |= mask.astype(np.int32) << j
    return letter


# ------------------------------------------------------------------------------------------
# the game
# ------------------------------------------------------------------------------------------
class _Game:
    """Arrays of the implicit product game and the attractor/solve logic (Zielonka)."""

    def __init__(self, model, letter, aut: Automaton, semantics: str):
        self.N = int(model.n_states)
        self.M = int(model.n_inputs)
        self.A = aut.n_aut
        self.letter = letter
        self.delta = np.ascontiguousarray(aut.delta, dtype=np.int32)
        self.prio = aut.priority
        self.semantics = semantics
        N, M, A = self.N, self.M, self.A
        P = N * M
        idt = np.int32 if P < np.iinfo(np.int32).max else np.int64
        L = self.delta.shape[1]
        # inverse automaton table
        cnt = np.zeros(L * A + 1, np.int64)
        for q in range(A):
            for l in range(L):
                d = self.delta[q, l]
                if d >= 0:
                    cnt[l * A + d + 1] += 1
        inv_indptr = np.cumsum(cnt)
        inv_q = np.empty(inv_indptr[-1], np.int32)
        fill = inv_indptr[:-1].copy()
        for q in range(A):
            for l in range(L):
                d = self.delta[q, l]
                if d >= 0:
                    inv_q[fill[l * A + d]] = q
                    fill[l * A + d] += 1
        self.inv_indptr, self.inv_q = inv_indptr, inv_q
        self.alive_consistent = K.consistent_mask(letter, self.delta, N)
        if semantics == "deterministic":
            succ = np.ascontiguousarray(np.asarray(model.successors).reshape(-1))
            if succ.size != P:
                raise SpecError(f"model.successors has {succ.size} entries, expected n_states*n_inputs = {P}.")
            self.succ = succ
            pi = K.pred_count_det(succ, N)
            pp = np.empty(pi[-1], idt)
            K.pred_fill_det(succ, pi, pp)
            self.pred_indptr, self.pred_pairs = pi, pp
        else:
            indptr = np.ascontiguousarray(np.asarray(model.post_indptr, dtype=np.int64))
            indices = np.ascontiguousarray(np.asarray(model.post_indices))
            if indptr.size != P + 1:
                raise SpecError(f"model.post_indptr has {indptr.size} entries, expected n_states*n_inputs+1 = {P + 1}.")
            sink, dups = K.scan_post(indptr, indices, P)
            if dups:
                ci, cx, sink = K.clean_post(indptr, indices, P)
            else:  # rows of sink pairs (the only ones holding -1) are never read
                ci, cx = indptr, indices
            self.post_indptr, self.post_indices, self.pair_sink = ci, cx, sink
            pi = K.pred_count(ci, cx, N, sink)
            pp = np.empty(pi[-1], idt)
            K.pred_fill(ci, cx, sink, pi, pp)
            self.pred_indptr, self.pred_pairs = pi, pp
            self.succ = np.ascontiguousarray(np.asarray(model.successors).reshape(-1))
        self.strat = np.full(A * N, -1, np.int32)
        self.n_attractors = 0
        prio_node = np.repeat(self.prio.astype(np.int32), N)
        self.prio_node = prio_node

    # -- attractors ----------------------------------------------------------------------
    def attr(self, player: int, alive0, alive1, target):
        self.n_attractors += 1
        g = self
        if g.semantics == "deterministic":
            if player == 0:
                a0 = K.attr0_det(alive0, target, g.strat, g.succ, g.letter, g.delta, g.pred_indptr, g.pred_pairs,
                                 g.inv_indptr, g.inv_q, g.N, g.M)
            else:
                a0 = K.attr1_det(alive0, target, g.succ, g.letter, g.delta, g.pred_indptr, g.pred_pairs,
                                 g.inv_indptr, g.inv_q, g.N, g.M)
            return a0, None
        if player == 0:
            return K.attr0_all(alive0, alive1, target, g.strat, g.post_indptr, g.post_indices, g.letter, g.delta,
                               g.pred_indptr, g.pred_pairs, g.inv_indptr, g.inv_q, g.N, g.M)
        return K.attr1_all(alive0, alive1, target, g.post_indptr, g.post_indices, g.letter, g.delta,
                           g.pred_indptr, g.pred_pairs, g.inv_indptr, g.inv_q, g.N, g.M)

    @staticmethod
    def _minus(alive0, alive1, a0, a1):
        n0 = alive0 & (1 - a0)
        n1 = None if alive1 is None else alive1 & (1 - a1)
        return n0, n1

    def choose_stay(self, U, alive0, alive1):
        g = self
        if g.semantics == "deterministic":
            K.choose_stay_det(U, alive0, g.strat, g.succ, g.letter, g.delta, g.N, g.M)
        else:
            K.choose_stay_all(U, alive0, alive1, g.strat, g.post_indptr, g.post_indices, g.letter, g.delta,
                              g.N, g.M)

    # -- Zielonka -----------------------------------------------------------------------
    def zielonka(self, alive0, alive1, depth=0):
        """Winning region of the controller (uint8 mask over V0) in the subgame; writes strategies."""
        W0 = np.zeros_like(alive0)
        while True:
            if not alive0.any():
                return W0
            p = int(self.prio_node[alive0.view(bool)].min())
            U = (alive0.view(bool) & (self.prio_node == p)).view(np.uint8)
            if p % 2 == 0:
                A0, A1 = self.attr(0, alive0, alive1, U)
                s0, s1 = self._minus(alive0, alive1, A0, A1)
                w0 = self.zielonka(s0, s1, depth + 1)
                w1 = s0 & (1 - w0)
                if not w1.any():
                    self.choose_stay(U, alive0, alive1)
                    return W0 | alive0
                B0, B1 = self.attr(1, alive0, alive1, w1)
                alive0, alive1 = self._minus(alive0, alive1, B0, B1)
            else:
                A0, A1 = self.attr(1, alive0, alive1, U)
                s0, s1 = self._minus(alive0, alive1, A0, A1)
                w0 = self.zielonka(s0, s1, depth + 1)
                if not w0.any():
                    return W0
                B0, B1 = self.attr(0, alive0, alive1, w0)
                W0 = W0 | B0
                alive0, alive1 = self._minus(alive0, alive1, B0, B1)

    def solve(self):
        """Remove the sink attractor (out of domain / rejected), then run Zielonka.

        Returns ``(winning, doomed)`` masks over V0 (``doomed``: the environment or the dynamics
        force the sink).
        """
        alive0 = self.alive_consistent
        if self.semantics == "deterministic":
            alive1 = None
        else:
            alive1 = K.initial_alive1(alive0, self.post_indptr, self.post_indices, self.pair_sink, self.letter,
                                      self.delta, self.N, self.M)
        empty = np.zeros_like(alive0)
        D0, D1 = self.attr(1, alive0, alive1, empty)
        g0, g1 = self._minus(alive0, alive1, D0, D1)
        win = self.zielonka(g0, g1)
        self.strat[win == 0] = -1
        return win, D0


# ------------------------------------------------------------------------------------------
# Controller
# ------------------------------------------------------------------------------------------
def _norm_semantics(semantics, model) -> str:
    mode = getattr(model, "successors_mode", "nearest")
    if semantics is None:
        semantics = mode
    s = str(semantics).lower()
    if s in ("deterministic", "nearest", "det"):
        return "deterministic"
    if s in ("game", "all", "nondeterministic", "non-deterministic", "adversarial"):
        if getattr(model, "post_indptr", None) is None or getattr(model, "post_indices", None) is None:
            raise SpecError(
                "semantics='game' needs a model built with successors='all' (post_indptr/post_indices); "
                f"this model has successors_mode={mode!r}. Rebuild it with abstract(..., successors='all') "
                "or use semantics='deterministic'.")
        return "game"
    raise SpecError(f"Unknown semantics {semantics!r}; use 'deterministic' (successors='nearest') or "
                    "'game' (successors='all').")


def _labels_json(labels) -> str:
    out = {}
    for k, v in labels.items():
        r = as_set(v)
        out[k] = {"boxes": [b.to_list() for b in r.boxes], "union": isinstance(r, BoxUnion)}
    return json.dumps(out)


def _labels_from_json(s: str) -> dict:
    out = {}
    for k, v in json.loads(s).items():
        boxes = [Box([a for a, _ in b], [c for _, c in b]) for b in v["boxes"]]
        out[k] = BoxUnion(boxes) if v["union"] else boxes[0]
    return out


def _model_checksum(model) -> str:
    succ = np.ascontiguousarray(np.asarray(model.successors))
    c = zlib.crc32(succ.view(np.uint8).reshape(-1))
    if getattr(model, "successors_mode", "nearest") == "all" and getattr(model, "post_indices", None) is not None:
        c = zlib.crc32(np.ascontiguousarray(model.post_indices).view(np.uint8).reshape(-1), c)
    return f"{c:08x}"


@dataclass(frozen=True, eq=False)
class Controller:
    """A controller for ``S_q(Sigma)`` enforcing an LTL specification (result of :func:`synthesize`).

    Attributes
    ----------
    model : SymbolicModel
        The symbolic model it was synthesised on.
    spec : str
        The specification (as parsed by Spot).
    aps : tuple of str
        Propositions; bit ``j`` of a letter is ``aps[j]``.
    labels : dict
        ``{ap: region}``.
    semantics : str
        ``"deterministic"`` or ``"game"``.
    letter_of_state : (n_states,) int32
        Bit ``j`` set iff the abstract state lies in the region of ``aps[j]``.
    aut_delta : (n_aut, 2**len(aps)) int32
        Automaton transitions, ``-1`` = rejecting sink.
    aut_init : int
        Automaton state before the first observation.
    priority : (n_aut,) int32
        Min-even parity priorities of the automaton states.
    strategy : (n_aut, n_states) int32
        Input index for (automaton state after the update, abstract state); -1 outside the
        winning region.
    winning : (n_aut, n_states) bool
        Winning pairs (after the update).
    losing_cause : (n_aut, n_states) int8
        0 winning, 1 the sink is forced (leaving D or violating the safety part), 2 the
        acceptance condition cannot be enforced, -1 pair that cannot occur after an update.
    info : dict
        Timings (``time_s``, ``translate_s``, ``prepare_s``, ``solve_s``), ``acceptance``,
        ``automaton_kind``, ``n_spot_states``, ``n_attractors``.
    """

    model: Any
    spec: str
    aps: tuple
    labels: Mapping
    semantics: str
    letter_of_state: np.ndarray
    aut_delta: np.ndarray
    aut_init: int
    priority: np.ndarray
    strategy: np.ndarray
    winning: np.ndarray
    losing_cause: np.ndarray
    info: Mapping = field(default_factory=dict)

    # -- basic queries -------------------------------------------------------------------
    @property
    def n_aut(self) -> int:
        return int(self.aut_delta.shape[0])

    @property
    def n_states(self) -> int:
        return int(self.letter_of_state.size)

    def initial_aut_states(self) -> np.ndarray:
        """``aut_delta[aut_init, letter_of_state]``: the automaton state of a run starting at each state."""
        return self.aut_delta[self.aut_init, self.letter_of_state]

    @property
    def initial_winning(self) -> np.ndarray:
        """Bool (n_states,): abstract states from which a run starting there is won."""
        q0 = self.initial_aut_states()
        ok = q0 >= 0
        out = np.zeros(self.n_states, bool)
        idx = np.nonzero(ok)[0]
        out[idx] = self.winning[q0[idx], idx]
        return out

    def next_aut(self, aut_state: int, state: int) -> int:
        """Automaton state after observing abstract ``state`` in ``aut_state`` (-1 = rejected)."""
        if aut_state < 0:
            return -1
        return int(self.aut_delta[int(aut_state), int(self.letter_of_state[int(state)])])

    def input_for(self, state: int, aut_state: int) -> int:
        """Input index of the strategy at (abstract ``state``, ``aut_state`` after the update); -1 if losing."""
        if aut_state < 0 or state < 0:
            return -1
        return int(self.strategy[int(aut_state), int(state)])

    def _start(self, x0):
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.size != self.model.grid.dim:
            raise ValueError(f"x0 has {x0.size} coordinates, the state space has {self.model.grid.dim}.")
        s0 = int(self.model.grid.nearest(x0)[0])
        if s0 < 0:
            return s0, -1
        return s0, int(self.aut_delta[self.aut_init, self.letter_of_state[s0]])

    def is_winning(self, x0) -> bool:
        """Whether the run from the nearest grid point of the concrete ``x0`` is winning."""
        s0, q0 = self._start(x0)
        return bool(s0 >= 0 and q0 >= 0 and self.winning[q0, s0])

    def abstract_run(self, x0, steps: int):
        """Closed-loop run of ``S_cont || S_q`` from the nearest grid point of ``x0`` (mode a).

        The controller picks ``u_k = strategy[q_k, x_k]`` and ``S_q`` moves to the nearest
        successor ``successors[x_k, u_k]`` (also in the game semantics, where that successor
        is one of the related ones); this is the paper's "unique input signal" (Figure 1).

        Returns
        -------
        states : (steps+1,) int64
        input_indices : (steps,) int64
        aut_states : (steps+1,) int64

        Raises
        ------
        ValueError
            If ``x0`` is outside ``[D]_eta`` or not in the winning region.
        """
        steps = int(steps)
        if steps < 0:
            raise ValueError("steps must be >= 0.")
        s0, q0 = self._start(x0)
        if s0 < 0:
            raise ValueError(f"x0 = {np.asarray(x0).tolist()} is outside the grid [D]_eta of the model.")
        if q0 < 0 or not self.winning[q0, s0]:
            raise ValueError(f"x0 = {np.asarray(x0).tolist()} (grid state {s0}) is not in the winning region of "
                             f"{self.spec!r}. " + self.explain(max_examples=3))
        succ = np.ascontiguousarray(np.asarray(self.model.successors).reshape(-1))
        st, us, qs, n = K.abstract_run_kernel(s0, q0, steps, succ, self.letter_of_state, self.aut_delta,
                                              self.strategy.reshape(-1), self.n_states, int(self.model.n_inputs))
        if n < steps:  # pragma: no cover - cannot happen inside the winning region
            raise RuntimeError(f"The abstract run left the winning region after {n} steps.")
        return st, us, qs

    # -- explanation / summary -----------------------------------------------------------
    def explain(self, max_examples: int = 5) -> str:
        """A readable account of where the controller loses (which states, at which automaton state)."""
        iw = self.initial_winning
        n_win = int(iw.sum())
        lines = []
        if n_win == 0:
            lines.append(f"The winning region of {self.spec!r} is empty ({self.semantics} semantics): "
                         "no abstract state has a winning strategy.")
        else:
            lines.append(f"{n_win} of {self.n_states} abstract states are winning for {self.spec!r}.")
        pts = self.model.grid
        q0 = self.initial_aut_states()
        rej = np.nonzero(q0 < 0)[0]
        if rej.size:
            ex = ", ".join("(" + ", ".join(f"{c:g}" for c in row) + ")" for row in pts.points(rej[:max_examples]))
            lines.append(f"  {rej.size} states violate the specification at once (the automaton rejects their "
                         f"label in its initial state {self.aut_init}); e.g. at {ex}.")
        for q in range(self.n_aut):
            lc = self.losing_cause[q]
            n1, n2 = int((lc == 1).sum()), int((lc == 2).sum())
            nw = int((lc == 0).sum())
            if n1 + n2 == 0:
                continue
            msg = (f"  automaton state {q} (priority {int(self.priority[q])}): {nw} winning, "
                   f"{n1} lose because the sink is forced (leaving D or violating the safety part), "
                   f"{n2} lose because acceptance cannot be enforced")
            bad = np.nonzero(lc > 0)[0][:max_examples]
            if bad.size:
                ex = ", ".join("(" + ", ".join(f"{c:g}" for c in row) + ")" for row in pts.points(bad))
                msg += f"; e.g. at {ex}"
            lines.append(msg + ".")
        lines.append(f"Automaton: {self.n_aut} states, {self.info.get('automaton_kind', '?')}, "
                     f"acceptance {self.info.get('acceptance', '?')}; a run starts in "
                     f"aut_delta[{self.aut_init}, letter(x0)].")
        return "\n".join(lines)

    def summary(self, x0=None) -> dict:
        """Dict for printing: winning-region size, x0 winning?, timings, automaton size/acceptance."""
        iw = self.initial_winning
        d = {
            "spec": self.spec, "aps": list(self.aps), "semantics": self.semantics,
            "n_states": self.n_states, "n_inputs": int(self.model.n_inputs),
            "winning_states": int(iw.sum()), "winning_fraction": float(iw.mean()) if iw.size else 0.0,
            "winning_pairs": int(self.winning.sum()),
            "n_aut": self.n_aut, "n_spot_states": int(self.info.get("n_spot_states", self.n_aut)),
            "acceptance": self.info.get("acceptance"), "automaton_kind": self.info.get("automaton_kind"),
            "time_s": self.info.get("time_s"), "translate_s": self.info.get("translate_s"),
            "prepare_s": self.info.get("prepare_s"), "solve_s": self.info.get("solve_s"),
            "n_attractors": self.info.get("n_attractors"),
        }
        if x0 is not None:
            d["x0"] = np.asarray(x0, float).tolist()
            d["x0_winning"] = self.is_winning(x0)
        if d["winning_states"] == 0:
            d["explanation"] = self.explain()
        return d

    # -- persistence ---------------------------------------------------------------------
    def save(self, path) -> str:
        """Save to ``.npz`` (atomic: written to a temporary file, then renamed).

        The model is not stored; :meth:`load` needs it and checks its fingerprints.
        """
        path = os.fspath(path)
        meta = {
            "format_version": _FORMAT_VERSION, "spec": self.spec, "aps": list(self.aps),
            "semantics": self.semantics, "aut_init": int(self.aut_init),
            "system_fingerprint": str(getattr(self.model, "system_fingerprint", "")),
            "grid_fingerprint": self.model.grid.fingerprint(), "n_states": self.n_states,
            "n_inputs": int(self.model.n_inputs), "successors_mode": str(getattr(self.model, "successors_mode", "")),
            "model_checksum": _model_checksum(self.model),
            "info": {k: (v if isinstance(v, (int, float, str, bool, type(None))) else str(v))
                     for k, v in self.info.items()},
        }
        d = os.path.dirname(os.path.abspath(path)) or "."
        fd, tmp = tempfile.mkstemp(prefix=".ctrl-", suffix=".npz.tmp", dir=d)
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez_compressed(
                    fh, meta=np.array(json.dumps(meta)), labels=np.array(_labels_json(self.labels)),
                    letter_of_state=self.letter_of_state, aut_delta=self.aut_delta, priority=self.priority,
                    strategy=self.strategy, winning=self.winning, losing_cause=self.losing_cause)
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        return path

    @classmethod
    def load(cls, path, model) -> "Controller":
        """Load a controller saved by :meth:`save` for ``model`` (fingerprints checked)."""
        if model is None:
            raise ValueError("Controller.load needs the SymbolicModel it was synthesised on "
                             "(e.g. SymbolicModel.load(...)).")
        with np.load(os.fspath(path), allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("format_version") != _FORMAT_VERSION:
                raise ValueError(f"{path}: unsupported controller format {meta.get('format_version')}.")
            checks = [
                ("system fingerprint", meta["system_fingerprint"], str(getattr(model, "system_fingerprint", ""))),
                ("grid fingerprint", meta["grid_fingerprint"], model.grid.fingerprint()),
                ("number of inputs", meta["n_inputs"], int(model.n_inputs)),
                ("transition checksum", meta["model_checksum"], _model_checksum(model)),
            ]
            for what, a, b in checks:
                if a != b:
                    raise ValueError(f"{path} was synthesised on another model ({what}: saved {a}, given {b}); "
                                     "load it with the model it was built for.")
            arrays = {k: z[k] for k in ("letter_of_state", "aut_delta", "priority", "strategy", "winning",
                                        "losing_cause")}
            labels = _labels_from_json(str(z["labels"]))
        for a in arrays.values():
            a.setflags(write=False)
        return cls(model=model, spec=meta["spec"], aps=tuple(meta["aps"]), labels=labels,
                   semantics=meta["semantics"], aut_init=int(meta["aut_init"]), info=meta["info"], **arrays)

    def __repr__(self) -> str:
        s = self.summary()
        return (f"Controller({self.spec!r}, {self.semantics}: {s['winning_states']}/{s['n_states']} states winning, "
                f"{self.n_aut} automaton states)")


# ------------------------------------------------------------------------------------------
# synthesize
# ------------------------------------------------------------------------------------------
def _progress_fn(progress) -> Callable[[str], None]:
    if progress is None or progress is False:
        return lambda stage: None
    if callable(progress):
        return progress
    if progress is True:
        import sys

        t0 = time.perf_counter()
        return lambda stage: print(f"[synthesize {time.perf_counter() - t0:7.3f}s] {stage}", file=sys.stderr)
    raise ValueError("progress must be None, True or a callable taking a stage name.")


def _available_memory() -> int:
    return available_memory()


def estimate_memory(n_states: int, n_inputs: int, n_aut: int, semantics: str, n_post: Optional[int] = None) -> int:
    """Rough peak bytes of :func:`synthesize` (product masks, counters, queues, predecessor lists)."""
    V0 = n_aut * n_states
    P = n_states * n_inputs
    b = 40 * V0 + 8 * P + 8 * n_states
    if semantics == "game":
        n_post = 4 * P if n_post is None else int(n_post)
        b += 12 * n_aut * P + 5 * n_post
    return int(b)


def _check_memory(model, n_aut, sem):
    n_post = None
    if sem == "game":
        n_post = int(np.asarray(model.post_indptr)[-1])
    need = estimate_memory(int(model.n_states), int(model.n_inputs), n_aut, sem, n_post)
    avail = _available_memory()
    if need > 0.9 * avail:
        raise SpecError(
            f"Synthesis needs about {need / 2**30:.1f} GiB ({n_aut} automaton states x {model.n_states} states x "
            f"{model.n_inputs} inputs, {sem} semantics) but only {avail / 2**30:.1f} GiB are available; use a "
            "coarser grid, fewer inputs, a simpler formula, or the deterministic semantics.")


def synthesize(model, spec: str, labels: Mapping[str, Any], *, semantics: Optional[str] = None,
               system=None, progress=None) -> Controller:
    """Synthesise a controller for ``S_q(Sigma)`` enforcing an LTL specification.

    Parameters
    ----------
    model : SymbolicModel
        The symbolic model (``.grid``, ``.inputs``, ``.successors`` with ``-1`` = out-of-domain
        sink; for the game semantics ``.post_indptr``/``.post_indices``).
    spec : str
        LTL formula in Spot's syntax over the label names (e.g. ``"F G W & G Z"``; names that
        Spot reads as operators, such as ``W``, are quoted automatically when that makes the
        formula parse with exactly the label names).
    labels : mapping
        ``{proposition: Box or BoxUnion}``; each region is mapped to the grid states inside it.
    semantics : {"deterministic", "game"}, optional
        Default: ``"deterministic"`` for ``successors_mode == "nearest"``, ``"game"`` for
        ``"all"`` (every related successor is adversarial).
    system : LinearSystem or NonlinearSystem, optional
        When given, the model's ``system_fingerprint`` must match ``system.fingerprint()``.
    progress : None, True or callable
        ``True`` prints stages to stderr; a callable receives stage names.

    Returns
    -------
    Controller
        An empty winning region is a valid result; :meth:`Controller.explain` says why.

    Raises
    ------
    SpecError (a ValueError)
        Unparsable formula (Spot's message is shown), a proposition without a label or a label
        without a proposition, a label outside D or thinner than one cell, a model built for
        another system, a semantics the model cannot support.
    """
    t0 = time.perf_counter()
    say = _progress_fn(progress)
    if system is not None:
        fp = system.fingerprint()
        mfp = getattr(model, "system_fingerprint", None)
        if mfp != fp:
            raise SpecError(f"The model was built for another system (model fingerprint {mfp}, "
                            f"{getattr(system, 'name', 'system')} has {fp}); rebuild it with abstract(system, ...).")
    if labels is None:
        labels = {}
    if not isinstance(labels, Mapping):
        raise SpecError("labels must be a mapping {proposition: region}.")
    for k in labels:
        if not isinstance(k, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", k):
            raise SpecError(f"Label name {k!r} must be an identifier (letters, digits, underscore).")
    sem = _norm_semantics(semantics, model)
    say("parse")
    spot, _ = _import_spot()
    f = _parse(spec, labels.keys())
    f_aps = {a.ap_name() for a in spot.atomic_prop_collect(f)}
    missing = sorted(f_aps - set(labels))
    extra = sorted(set(labels) - f_aps)
    if missing:
        raise SpecError(f"Proposition(s) {missing} of {spec!r} have no label; give a region for each in labels.")
    if extra:
        raise SpecError(f"Label(s) {extra} do not appear in {spec!r} (as Spot parsed it: {str(f)!r}); "
                        "remove them or use them in the formula.")
    aps = tuple(k for k in labels if k in f_aps)
    say("labels")
    letter = _label_masks(model, aps, labels)
    say("translate")
    t1 = time.perf_counter()
    aut = translate(str(f), aps)
    t2 = time.perf_counter()
    _check_memory(model, aut.n_aut, sem)
    say("prepare")
    game = _Game(model, letter, aut, sem)
    t3 = time.perf_counter()
    say("solve")
    win, doomed = game.solve()
    t4 = time.perf_counter()
    A, N = aut.n_aut, game.N
    winning = (win.reshape(A, N) != 0)
    cause = np.full((A, N), -1, np.int8)
    cons = game.alive_consistent.reshape(A, N) != 0
    cause[cons] = 2
    cause[cons & (doomed.reshape(A, N) != 0)] = 1
    cause[winning] = 0
    strategy = game.strat.reshape(A, N)
    for a in (letter, strategy, winning, cause):
        a.setflags(write=False)
    info = {
        "acceptance": aut.acceptance, "automaton_kind": aut.kind, "n_spot_states": aut.n_spot_states,
        "translate_s": t2 - t1, "prepare_s": t3 - t2, "solve_s": t4 - t3, "time_s": time.perf_counter() - t0,
        "n_attractors": game.n_attractors, "formula": aut.formula,
    }
    say("done")
    return Controller(model=model, spec=spec, aps=aps, labels=dict(labels), semantics=sem, letter_of_state=letter,
                      aut_delta=aut.delta, aut_init=aut.init, priority=aut.priority, strategy=strategy,
                      winning=winning, losing_cause=cause, info=info)


# ------------------------------------------------------------------------------------------
# refinement (Proposition: S'_cont = S_cont || S_q)
# ------------------------------------------------------------------------------------------
class AbstractRunRefinement(NamedTuple):
    """Mode (a): the input signal of the abstract closed-loop run, to apply to ``S_tau(Sigma)``.

    ``inputs[k]`` is held on ``[k tau, (k+1) tau)``.
    """

    x0: np.ndarray
    states: np.ndarray
    points: np.ndarray
    input_indices: np.ndarray
    inputs: np.ndarray
    aut_states: np.ndarray
    tau: float


class FeedbackTables(NamedTuple):
    """Mode (b): plain arrays for the state-feedback kernel :func:`feedback_step`.

    Call ``u, q, s = feedback_step(x, q_prev, eta, k_lo, shape, strides, lattice_to_state,
    is_box, letter_of_state, aut_delta, strategy_flat, n_states)`` at every sampling time
    (``q_prev = aut_init`` at time 0) and apply ``inputs[u]`` (``u = -1``: outside the winning
    region).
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


def refine_abstract_run(controller: Controller, x0, steps: int) -> AbstractRunRefinement:
    """Refinement mode (a): the controller runs ``S_q`` from the nearest grid point of ``x0``.

    The paper's Proposition (``S'_cont = S_cont || S_q``): the abstract closed loop produces a
    unique input signal, applied open-loop to the concrete system (the paper's Figure 1).

    Returns
    -------
    AbstractRunRefinement
    """
    st, us, qs = controller.abstract_run(x0, steps)
    model = controller.model
    inputs = np.asarray(model.inputs, float)
    if inputs.ndim == 1:
        inputs = inputs[:, None]
    return AbstractRunRefinement(
        x0=np.asarray(x0, float).reshape(-1), states=st, points=model.grid.points(st), input_indices=us,
        inputs=inputs[us], aut_states=qs, tau=float(getattr(model, "tau", np.nan)))


def refine_feedback_tables(controller: Controller) -> FeedbackTables:
    """Refinement mode (b): arrays for state feedback by quantisation at every sampling time.

    Returns
    -------
    FeedbackTables
        Contiguous arrays for :func:`feedback_step` (a Numba function usable in simulation
        kernels).
    """
    g = controller.model.grid
    inputs = np.asarray(controller.model.inputs, float)
    if inputs.ndim == 1:
        inputs = inputs[:, None]
    l2s = np.zeros(1, np.int64) if g.is_box else np.ascontiguousarray(g.lattice_to_state, dtype=np.int64)
    return FeedbackTables(
        strategy_flat=np.ascontiguousarray(controller.strategy.reshape(-1), dtype=np.int32),
        aut_delta=np.ascontiguousarray(controller.aut_delta, dtype=np.int32),
        letter_of_state=np.ascontiguousarray(controller.letter_of_state, dtype=np.int32),
        aut_init=int(controller.aut_init), inputs=np.ascontiguousarray(inputs), eta=float(g.eta),
        k_lo=np.ascontiguousarray(g.k_lo, dtype=np.int64), shape=np.ascontiguousarray(g.shape, dtype=np.int64),
        strides=np.ascontiguousarray(g.strides, dtype=np.int64), lattice_to_state=l2s, is_box=bool(g.is_box),
        n_states=int(g.n_states), tau=float(getattr(controller.model, "tau", np.nan)))


# ------------------------------------------------------------------------------------------
# case report (CLI)
# ------------------------------------------------------------------------------------------
_WARM = {}


class _ToyModel:
    """Three-state stand-in used to load the compiled kernels once per process."""

    def __init__(self, mode):
        from stochabs_nb.sets.grid import Grid

        self.grid = Grid(Box([0.0], [2.0]), 1.0)
        self.successors = np.array([[1, 0], [2, 0], [2, -1]], np.int32)
        self.inputs = np.array([[0.0], [1.0]])
        self.n_states, self.n_inputs, self.system_fingerprint = 3, 2, ""
        self.successors_mode = mode
        self.post_indptr = np.array([0, 1, 2, 4, 5, 6, 8], np.int64) if mode == "all" else None
        self.post_indices = np.array([1, 0, 2, 1, 0, 2, -1, 2], np.int32) if mode == "all" else None

    def region(self, r, inflate=0.0):
        return self.grid.mask(r, inflate)


def warm_up(semantics=("deterministic", "game")) -> float:
    """Load (or compile, on first use) the synthesis kernels; returns the seconds it took.

    :func:`case_report` calls it so that the reported synthesis time is that of the synthesis,
    not of loading Numba's cache.
    """
    t = time.perf_counter()
    for sem in semantics:
        if sem not in _WARM:
            m = _ToyModel("nearest" if sem == "deterministic" else "all")
            synthesize(m, 'F "a" & G F "b"', {"a": Box([1.5], [2.5]), "b": Box([-0.5], [0.5])}, semantics=sem)
            _WARM[sem] = True
    return time.perf_counter() - t


def case_report(case, model, *, semantics=None) -> dict:
    """Synthesise the paper's specification of ``case`` on ``model`` and report.

    Returns
    -------
    dict
        ``case``, ``spec``, ``n_states``, ``n_inputs``, ``semantics``, ``winning_states``,
        ``winning_fraction``, ``x0``, ``x0_winning``, ``time_s`` (synthesis), ``n_aut``,
        ``acceptance``, ``published_synthesis_time_s`` (Pessoa, 2 GHz Core i7),
        ``kernel_load_s`` (first use of the Numba kernels in this process, not counted), and
        ``explanation`` when nothing is winning, and ``controller`` (the :class:`Controller`,
        for the simulation).
    """
    sem = _norm_semantics(semantics, model)
    t_load = warm_up((sem,))
    ctrl = synthesize(model, case.spec, case.labels, semantics=sem, system=getattr(case, "system", None))
    d = {"case": case.name, "kernel_load_s": t_load}
    d.update(ctrl.summary(x0=case.x0))
    d["published_synthesis_time_s"] = (getattr(case, "published", {}) or {}).get("synthesis_time_s")
    d["eta"] = float(model.grid.eta)
    d["controller"] = ctrl
    return d


def format_case_report(d: Mapping) -> str:
    """Human-readable text of :func:`case_report`'s dict."""
    lines = [
        f"case {d.get('case')}: {d.get('spec')}  ({d.get('semantics')} semantics)",
        f"  symbolic model: {d.get('n_states')} states x {d.get('n_inputs')} inputs "
        f"(eta = {d.get('eta', float('nan')):g})",
        f"  automaton: {d.get('n_aut')} states ({d.get('automaton_kind')}, Spot acceptance {d.get('acceptance')})",
        f"  winning region: {d.get('winning_states')} states ({100 * d.get('winning_fraction', 0.0):.2f}%)",
    ]
    if "x0" in d:
        lines.append(f"  paper's x0 = {tuple(d['x0'])}: {'winning' if d.get('x0_winning') else 'NOT winning'}")
    t = d.get("time_s")
    pub = d.get("published_synthesis_time_s")
    if t is not None:
        s = f"  synthesis time: {t:.3f} s"
        if pub:
            s += f" (Pessoa: {pub} s on a 2 GHz Core i7; different hardware)"
        if d.get("kernel_load_s"):
            s += f"; loading the compiled kernels took {d['kernel_load_s']:.2f} s more"
        lines.append(s)
    if d.get("explanation"):
        lines.append("  " + d["explanation"].replace("\n", "\n  "))
    return "\n".join(lines)
