"""Specifications: LTL shortcut constructors, Spot parsing and translation, and state labels.

Spot translates an LTL formula into a deterministic, complete, state-based parity automaton
(min-even parity: the run is accepting iff the smallest priority seen infinitely often is even);
:func:`translate` turns it into arrays (:class:`Automaton`: ``delta[q, letter]``, ``-1`` =
rejecting sink, and a priority per state).  :func:`parse` reads a formula with Spot the way
:func:`~stochabs_nb.synthesis.synthesize` does (label names that Spot reads as operators, such as
``W``, are quoted), :func:`label_letters` maps the label regions to the letter of every grid state.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from stochabs_nb.sets.boxes import BoxUnion, FiniteSet, as_set
from stochabs_nb.sets.eroded import ErodedSet
from stochabs_nb.sets.grid import GRID_TOL

__all__ = [
    "SpecError",
    "Automaton",
    "parse",
    "translate",
    "label_letters",
    "safety",
    "reach",
    "reach_avoid",
    "reach_and_stay",
    "reach_stay_while",
    "sequence",
]

_MAX_APS = 16
_OPERATOR_NAMES = {"F", "G", "X", "U", "W", "R", "M", "V", "true", "false", "xor", "1", "0"}


class SpecError(ValueError):
    """A specification, its labels, or the model/system they are paired with is not usable.

    A :class:`ValueError`; the message says what to change.

    Parameters
    ----------
    message : str
        What is wrong and how to fix it.
    """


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
        Wm = ErodedSet(as_set(W, w), margin).boxes
        if not Wm:
            raise SpecError(
                f"The target {w} is empty after eroding it by the margin {margin:g} (it is at most "
                f"{2 * margin:g} wide); use a smaller margin or a larger target."
            )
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
        """Number of automaton states."""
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


def parse(spec: str, label_names):
    """Parse ``spec`` with Spot; quote label names that Spot reads as operators (``W``, ``U``, ...).

    Parameters
    ----------
    spec : str
        LTL formula in Spot's syntax.
    label_names : iterable of str
        The proposition names the formula should have; a name that Spot reads as an operator is
        double-quoted when that makes the formula parse with exactly these names.

    Returns
    -------
    spot.formula
        The parsed formula.

    Raises
    ------
    SpecError
        An empty or non-string specification, or one Spot cannot parse (Spot's message is shown).
    """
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
            'whose name is an operator letter (e.g. W) must be double-quoted: "W".'
        )
    return f


#: the former private name of :func:`parse` (kept for compatibility)
_parse = parse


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
    f = parse(spec, aps if aps is not None else [])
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
    return Automaton(
        aps=aps,
        delta=delta2,
        init=int(new[init]),
        priority=pr2,
        acceptance=str(aut.get_acceptance()),
        n_spot_states=n,
        formula=str(f),
    )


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


def label_letters(model, aps, labels) -> np.ndarray:
    """The letter of every state of ``model``: bit ``j`` set iff the state lies in ``labels[aps[j]]``.

    Parameters
    ----------
    model : SymbolicModel
        Its ``grid`` (``[D]_eta``) gives the states.
    aps : sequence of str
        Proposition order (bit ``j`` is ``aps[j]``).
    labels : mapping
        ``{proposition: Box or BoxUnion}``.

    Returns
    -------
    (n_states,) int32 array

    Raises
    ------
    SpecError
        A label that is a finite set, of the wrong dimension, outside ``D``, thinner than one cell,
        or containing no grid point.
    """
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
            raise SpecError(f"Label {ap!r} = {reg!r} lies outside the domain D = {dom!r}; give a region that meets D.")
        if reg.span < grid.eta * (1 - 1e-9):
            raise SpecError(
                f"Label {ap!r} = {reg!r} is thinner than one grid cell (span {reg.span:g} < eta = {grid.eta:g}); "
                "widen it to at least eta in every dimension or refine the grid."
            )
        mask = _region_mask(model, reg)
        if not mask.any():
            raise SpecError(f"Label {ap!r} = {reg!r} contains no point of the grid [D]_eta (eta = {grid.eta:g}).")
        letter |= mask.astype(np.int32) << j
    return letter


_label_masks = label_letters
