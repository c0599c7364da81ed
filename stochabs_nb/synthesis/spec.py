"""Specifications: LTL shortcut constructors, Spot parsing and translation (state labels: ``labels``).

Spot translates an LTL formula into a deterministic, complete, state-based parity automaton
(min-even parity: the run is accepting iff the smallest priority seen infinitely often is even);
:func:`translate` turns it into arrays (:class:`Automaton`: ``delta[q, letter]``, ``-1`` =
rejecting sink, and a priority per state).  :func:`parse` reads a formula with Spot the way
:func:`~stochabs_nb.synthesis.synthesize` does (label names that Spot reads as operators, such as
``W``, are quoted).  The state labels (``label_letters``, ``occurring_letters``) are in
:mod:`stochabs_nb.synthesis.labels`, re-exported here.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from stochabs_nb.core import memory as _mem
from stochabs_nb.core.coerce import InputError, int_array, real
from stochabs_nb.sets.boxes import Box, BoxUnion, FiniteSet, as_set
from stochabs_nb.sets.eroded import ErodedSet

__all__ = [
    "SpecError",
    "Automaton",
    "parse",
    "translate",
    "label_letters",  # noqa: F822 - re-exported from labels (module __getattr__ below)
    "occurring_letters",  # noqa: F822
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
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def _q(name: str) -> str:
    """Quote a proposition name for Spot (names such as ``W`` collide with operators)."""
    if '"' in name:
        raise SpecError(f"Proposition name {name!r} must not contain a double quote.")
    return f'"{name}"'


def _ap_name(param: str, name) -> str:
    """A proposition name: an identifier (what :func:`synthesize` accepts as a label name)."""
    if not isinstance(name, str) or not _IDENT.match(name):
        raise SpecError(
            f"{param} must be a proposition name (an identifier: letters, digits and underscores, not starting with "
            f"a digit), got {_short(name)}."
        )
    return name


def _short(value) -> str:
    try:
        r = repr(value)
    except Exception:  # noqa: BLE001 - a hostile __repr__
        r = f"<{type(value).__name__}>"
    return r if len(r) <= 80 else r[:77] + "..."


def _region(param: str, value):
    """A label region (Box or BoxUnion) from ``value``; a SpecError naming ``param`` otherwise."""
    if isinstance(value, (Box, BoxUnion)):
        return value
    if isinstance(value, FiniteSet):
        raise SpecError(f"{param} is a finite set; give a Box or BoxUnion region of the state space.")
    try:
        reg = as_set(value, param)
    except (ValueError, TypeError, OverflowError) as exc:
        msg = str(exc)
        raise SpecError(msg if param in msg else f"{param}: {msg}") from None
    if isinstance(reg, FiniteSet):
        raise SpecError(f"{param} is a finite set; give a Box or BoxUnion region of the state space.")
    return reg


def _names(param: str, names, n: int) -> list:
    if isinstance(names, (str, bytes)) or not isinstance(names, (Sequence, np.ndarray)):
        raise SpecError(f"{param} must be a sequence of {n} proposition names, got {_short(names)}.")
    names = list(names)
    if len(names) != n:
        raise SpecError(f"{param} must hold {n} proposition names, got {len(names)}.")
    for i, nm in enumerate(names):
        _ap_name(f"{param}[{i}]", nm)
    if len(set(names)) != n:
        raise SpecError(f"{param} must hold distinct proposition names, got {names}.")
    return names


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

    Raises
    ------
    SpecError
        ``Z`` is not a region or ``name`` is not an identifier.

    References
    ----------
    Not from the paper: an LTL shortcut of the toolkit (``G Z``); ``[]Z`` is the safety part of the paper's DC-motor
    specification. A refined controller's guarantee on ``Sigma`` is for the inflated formula (Theorem 5.10 (``lemma6``),
    Theorem 5.12 (``lemma2``); :mod:`stochabs_nb.guarantees`).
    """
    name = _ap_name("name", name)
    return f"G {_q(name)}", {name: _region("Z", Z)}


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
        Arguments for :func:`synthesize`: ``synthesize(model, *reach(W))``.

    Raises
    ------
    SpecError
        ``W`` is not a region or ``name`` is not an identifier.

    References
    ----------
    Not from the paper: an LTL shortcut of the toolkit (``F W``). For ``<>W`` the paper states Theorem 5.12
    (``lemma2``): the refinement of a controller enforcing ``<>W`` on ``S_q(Sigma)`` satisfies ``<>W^e`` on
    ``S_tau(Sigma)`` with a probability bounded by Markov's inequality
    (:func:`stochabs_nb.guarantees.lemma2_probability`).
    """
    name = _ap_name("name", name)
    return f"F {_q(name)}", {name: _region("W", W)}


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
        Arguments for :func:`synthesize`: ``synthesize(model, *reach_avoid(W, A))``.

    Raises
    ------
    SpecError
        Equal names, a negative margin, or a target that the margin erodes away.

    References
    ----------
    Not from the paper: an LTL shortcut of the toolkit (``(!A) U W``) and its robustness margin, a design choice
    that makes the inflated formula of Theorem 5.10 (``lemma6``) imply ``A`` avoided and ``W`` reached (avoided sets
    are eroded, not inflated, in ``phi^r``: docs/sound_guarantees.md).
    """
    if isinstance(names, (str, bytes)) or not isinstance(names, (Sequence, np.ndarray)) or len(names) != 2:
        raise SpecError(f"names must be a pair of proposition names (target, avoided), got {_short(names)}.")
    w, a = _ap_name("names[0]", names[0]), _ap_name("names[1]", names[1])
    if w == a:
        raise SpecError("reach_avoid needs two different proposition names (names).")
    try:
        margin = real("margin", margin, nonnegative=True, hint="The margin is a distance (inf-norm) >= 0, e.g. 0.05.")
    except InputError as exc:  # a specification argument: SpecError, as every refusal of the spec builders
        raise SpecError(str(exc)) from None
    W, A = _region("W", W), _region("A", A)
    if margin > 0:
        try:
            Wm = ErodedSet(W, margin).boxes
        except (ValueError, ArithmeticError) as exc:
            raise SpecError(f"The target {w} cannot be eroded by margin = {margin:g}: {exc}") from None
        if not Wm:
            raise SpecError(
                f"The target {w} is empty after eroding it by the margin {margin:g} (it is at most "
                f"{2 * margin:g} wide); use a smaller margin or a larger target."
            )
        W = Wm[0] if len(Wm) == 1 else BoxUnion(Wm)
        try:
            A = A.inflate(margin)
        except (ValueError, ArithmeticError) as exc:
            raise SpecError(f"The avoided set {a} cannot be inflated by margin = {margin:g}: {exc}") from None
    return f"(!{_q(a)}) U {_q(w)}", {w: W, a: A}


def reach_and_stay(W, name: str = "W") -> tuple[str, dict]:
    """Reach and stay ``<>[]W``.

    Parameters
    ----------
    W : Box or BoxUnion
        Region to reach and then stay in forever.
    name : str
        Proposition name (an identifier).

    Returns
    -------
    (spec, labels) : (str, dict)
        Arguments for :func:`synthesize`: ``synthesize(model, *reach_and_stay(W))``.

    Raises
    ------
    SpecError
        ``W`` is not a region or ``name`` is not an identifier.

    References
    ----------
    Not from the paper: an LTL shortcut of the toolkit (``F G W``); ``<>[]W`` is the reach-and-stay part of the paper's
    DC-motor specification. A refined controller's guarantee on ``Sigma`` is for the inflated formula (Theorem 5.10
    (``lemma6``), Theorem 5.12 (``lemma2``); :mod:`stochabs_nb.guarantees`).
    """
    name = _ap_name("name", name)
    return f"F G {_q(name)}", {name: _region("W", W)}


def reach_stay_while(W, Z, names: tuple[str, str] = ("W", "Z")) -> tuple[str, dict]:
    """Reach and stay while staying ``<>[]W & []Z`` (the paper's DC-motor specification).

    Parameters
    ----------
    W, Z : Box or BoxUnion
        Region to reach and stay in, region to stay in throughout.
    names : (str, str)
        Proposition names of ``W`` and ``Z`` (two different identifiers).

    Returns
    -------
    (spec, labels) : (str, dict)
        Arguments for :func:`synthesize`: ``synthesize(model, *reach_stay_while(W, Z))``.

    Raises
    ------
    SpecError
        Equal or invalid names, or a region that is not a Box/BoxUnion.

    References
    ----------
    The paper's DC-motor specification ``<>[]W & []Z`` (the case study of Equation (6.2) (``DCmotor``):
    ``W = [4.5, 5] x [-0.25, 0.25]``, ``Z = [-5, 5] x [-0.25, 0.25]``) in Spot's syntax. A refined controller's
    guarantee on ``Sigma`` is for the inflated formula (Theorem 5.10 (``lemma6``), Theorem 5.12 (``lemma2``);
    :mod:`stochabs_nb.guarantees`).
    """
    if isinstance(names, (str, bytes)) or not isinstance(names, (Sequence, np.ndarray)) or len(names) != 2:
        raise SpecError(f"names must be a pair of proposition names (reach-and-stay, stay), got {_short(names)}.")
    w, z = _ap_name("names[0]", names[0]), _ap_name("names[1]", names[1])
    if w == z:
        raise SpecError("reach_stay_while needs two different proposition names (names).")
    return f"F G {_q(w)} & G {_q(z)}", {w: _region("W", W), z: _region("Z", Z)}


def sequence(targets: Sequence, names: Optional[Sequence[str]] = None) -> tuple[str, dict]:
    """Visit the targets in order: ``<>(W1 & <>(W2 & <>(... & <>Wk)))``.

    Parameters
    ----------
    targets : sequence of Box or BoxUnion
        The regions, in the order they are to be visited (at least one).
    names : sequence of str, optional
        One distinct proposition name per target; default ``W1, W2, ...``.

    Returns
    -------
    (spec, labels) : (str, dict)
        Arguments for :func:`synthesize`: ``synthesize(model, *sequence([W1, W2]))``.

    Raises
    ------
    SpecError
        No targets, targets that are not regions, or names that are not one distinct identifier per target.

    References
    ----------
    Not from the paper: an LTL shortcut of the toolkit; ``<>(W1 & <>W2)`` is the second part of the paper's pendulum
    specification ``<>[]W1 & <>(W1 & <>W2)`` (the case study of Equation (6.1) (``example``)). A refined controller's
    guarantee on ``Sigma`` is for the inflated formula (Theorem 5.10 (``lemma6``), Theorem 5.12 (``lemma2``);
    :mod:`stochabs_nb.guarantees`).
    """
    bad = isinstance(targets, (Box, BoxUnion, FiniteSet, str, bytes, Mapping, np.ndarray))
    if not bad:
        try:
            targets = list(targets)
        except TypeError:
            bad = True
    if bad:
        raise SpecError(f"targets must be a list of Box or BoxUnion regions, got {_short(targets)}.")
    targets = [_region(f"targets[{i}]", t) for i, t in enumerate(targets)]
    if not targets:
        raise SpecError("sequence needs at least one target region (targets is empty).")
    if names is None:
        names = [f"W{i + 1}" for i in range(len(targets))]
    else:
        try:
            names = _names("names", names, len(targets))
        except SpecError as exc:
            raise SpecError(f"sequence needs one distinct name per target: {exc}") from None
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
        Successor per letter; ``-1`` = rejecting sink (removed from the state set).  Over the given
        letters only, ``(n_aut, len(letters))``, when :attr:`letters` is set.
    init : int
        Initial state (before reading the first letter).
    priority : (n_aut,) int32
        Min-even priorities, compressed to consecutive values.
    acceptance : str
        Spot's acceptance condition of the translated automaton.
    n_spot_states : int
        States of Spot's automaton before the rejecting sink was removed.
    formula : str
        The formula as Spot parsed it.
    letters : (n_letters,) int64 array or None
        ``None``: the columns of ``delta`` are all ``2**len(aps)`` letters, column ``l`` = letter ``l``.
        Otherwise column ``i`` of ``delta`` is the letter ``letters[i]`` (``translate(..., letters=...)``:
        the table over the letters that occur on a grid only).

    References
    ----------
    Not from the paper: the translation of the formula by Spot (https://spot.lre.epita.fr), min-even parity acceptance
    with one priority per state; the paper synthesises with Pessoa's fixpoint algorithms ("standard algorithms from game
    theory") and defines no automaton.
    """

    aps: tuple
    delta: np.ndarray
    init: int
    priority: np.ndarray
    acceptance: str
    n_spot_states: int
    formula: str
    letters: Optional[np.ndarray] = None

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
        An empty or non-string specification, one with a NUL character, one Spot cannot parse (Spot's message
        is shown), or ``label_names`` that is a string or not an iterable of strings.
    ImportError
        Spot is not installed.

    References
    ----------
    Not from the paper: Spot's parser (``spot.formula``, https://spot.lre.epita.fr); the quoting of label names that
    Spot reads as operators is the toolkit's.
    """
    spot, _ = _import_spot()
    if not isinstance(spec, str) or not spec.strip():
        raise SpecError(
            f"The specification must be a non-empty LTL string in Spot's syntax, got {_short(spec)}"
            f"{'' if isinstance(spec, str) else f' (type {type(spec).__name__})'}."
        )
    if "\x00" in spec:
        raise SpecError(f"The specification {_short(spec)} contains a NUL character; remove it.")
    names = _label_name_set(label_names)
    f, err = None, None
    try:
        f = spot.formula(spec)
    except SyntaxError as exc:
        err = str(exc)
    except (RuntimeError, ValueError, TypeError, MemoryError) as exc:  # pragma: no cover - Spot raises SyntaxError
        err = f" {type(exc).__name__}: {exc}"
    if f is None or {a.ap_name() for a in spot.atomic_prop_collect(f)} != names:
        quoted = _quote_names(spec, names)
        if quoted != spec:
            try:
                f2 = spot.formula(quoted)
                if f is None or {a.ap_name() for a in spot.atomic_prop_collect(f2)} == names:
                    f = f2
            except (SyntaxError, RuntimeError, ValueError, TypeError):
                pass
    if f is None:
        raise SpecError(
            f"Spot could not parse the specification {_short(spec)}:{(err or ' (no reason given)').rstrip()}\n"
            "Write the formula in Spot's LTL syntax (F, G, X, U, R, W, M, !, &, |, ->, <->); a proposition "
            'whose name is an operator letter (e.g. W) must be double-quoted: "W".'
        )
    return f


def _label_name_set(label_names) -> set:
    """The set of proposition names of ``label_names`` (a mapping's keys or an iterable of str)."""
    if label_names is None:
        return set()
    if isinstance(label_names, (str, bytes)):
        raise SpecError(
            f"label_names must be an iterable of proposition names (e.g. labels.keys()), got the string "
            f"{_short(label_names)}."
        )
    try:
        names = list(label_names)
    except TypeError:
        raise SpecError(f"label_names must be an iterable of proposition names, got {_short(label_names)}.") from None
    for nm in names:
        if not isinstance(nm, str):
            raise SpecError(f"label_names must hold strings (proposition names), got {_short(nm)}.")
    return set(names)


#: the former private name of :func:`parse` (kept for compatibility)
_parse = parse


def _bdd_eval(cond, bit_of_var: dict, bits: list, memo: dict, buddy) -> np.ndarray:
    """Truth value of the BDD ``cond`` on every letter: bool array over the letters of ``bits``.

    ``bits[j]`` is the bool array "bit ``j`` of the letter is set"; ``bit_of_var`` maps a BDD variable
    to its bit.  One ``np.where`` per BDD node (memoised by node id), so a table over ``L`` letters
    costs ``O(nodes * L)`` vectorised work instead of ``O(edges * L)`` BDD operations in Python.
    """
    key = cond.id()
    r = memo.get(key)
    if r is not None:
        return r
    if cond == buddy.bddtrue:
        r = np.ones(memo["_L"], bool)
    elif cond == buddy.bddfalse:
        r = np.zeros(memo["_L"], bool)
    else:
        v = buddy.bdd_var(cond)
        j = bit_of_var.get(v)
        if j is None:  # pragma: no cover - every proposition of the formula is in aps (checked)
            raise SpecError(f"Spot's automaton reads BDD variable {v}, which is no proposition of aps.")
        hi = _bdd_eval(buddy.bdd_high(cond), bit_of_var, bits, memo, buddy)
        lo = _bdd_eval(buddy.bdd_low(cond), bit_of_var, bits, memo, buddy)
        r = np.where(bits[j], hi, lo)
    memo[key] = r
    return r


def _translate_letters(aps, letters, n_aps):
    """The letters a table is built over: all ``2**k`` (None) or the given ones, checked."""
    if letters is None:
        if n_aps > _MAX_APS:
            raise SpecError(
                f"{n_aps} propositions give 2**{n_aps} letters; a table over all of them is built for at most "
                f"{_MAX_APS} propositions; pass letters= (the letters that occur, e.g. np.unique(label_letters(...)))."
            )
        return None, np.arange(1 << n_aps, dtype=np.int64)
    if n_aps > 62:
        raise SpecError(f"{n_aps} propositions do not fit a 64-bit letter; use at most 62 with letters=.")
    lt = int_array(
        "letters",
        letters,
        ndim=1,
        low=0,
        high=(1 << n_aps) - 1,
        dtype=np.int64,
        hint=f"Letters are bit masks over the {n_aps} propositions of aps (bit j = aps[j]).",
    )
    if lt.size == 0:
        raise SpecError("letters must hold at least one letter (the letters that occur on the grid).")
    if lt.size > 1 and np.any(np.diff(lt) <= 0):
        raise SpecError("letters must be strictly increasing (distinct letters, e.g. from np.unique).")
    return lt, lt


def translate(spec: str, aps: Optional[Sequence[str]] = None, *, letters=None, memory_budget=None) -> Automaton:
    """Translate an LTL formula to a deterministic parity :class:`Automaton` with Spot.

    Each edge's Boolean condition (a Spot BDD) is evaluated on all letters at once (one vectorised
    step per BDD node), over all ``2**len(aps)`` letters or, with ``letters``, over the given letters
    only (those that occur on a grid: :func:`label_letters`), which is what makes many propositions
    cost what one does.  The rejecting sink is found on the BDDs (every edge a self-loop), so the
    automaton's states do not depend on ``letters``.

    Parameters
    ----------
    spec : str
        LTL formula in Spot's syntax.
    aps : sequence of str, optional
        Order of the propositions in the letters (default: Spot's order of the formula's
        propositions).  Must contain every proposition of the formula.
    letters : (n_letters,) int array, optional
        Strictly increasing letters (bit masks over ``aps``); the table is built over these only
        (column ``i`` = ``letters[i]``; :attr:`Automaton.letters`).  Default: all ``2**len(aps)``
        letters (at most 16 propositions).
    memory_budget : int, optional
        Bytes the table may take (default: half the available memory, capped at the available memory).

    Returns
    -------
    Automaton
        The automaton's arrays (``delta`` over all letters, or over ``letters`` when given).

    Raises
    ------
    SpecError
        Unparsable formula (as :func:`parse`), ``aps`` that are not distinct strings, a proposition of the
        formula missing from ``aps``, more than 16 propositions without ``letters`` (62 with them), an empty or
        not strictly increasing ``letters``.
    InputError
        ``letters`` that are not a 1-D integer array of letters below ``2**len(aps)``, or a ``memory_budget``
        that is not a positive number of bytes.
    MemoryBudgetError
        The transition table does not fit the memory budget (refused before it is allocated).
    ImportError
        Spot is not installed.

    References
    ----------
    Not from the paper: Spot's translation (https://spot.lre.epita.fr) into a deterministic, complete, state-based
    parity automaton (``spot.translate(f, 'parity min even', 'deterministic', 'complete', 'colored', 'state-based')``);
    the arrays, the removal of the rejecting sink and the compression of the priorities are the toolkit's. The paper
    gives no translation (it synthesises with Pessoa).
    """
    spot, buddy = _import_spot()
    if aps is not None:
        if isinstance(aps, (str, bytes)):
            raise SpecError(f"aps must be a sequence of proposition names, got the string {_short(aps)}.")
        try:
            aps = tuple(aps)
        except TypeError:
            raise SpecError(f"aps must be a sequence of proposition names, got {_short(aps)}.") from None
        for a in aps:
            if not isinstance(a, str):
                raise SpecError(f"aps must hold proposition names (strings), got {_short(a)}.")
        if len(set(aps)) != len(aps):
            raise SpecError(f"aps must hold distinct proposition names, got {list(aps)}.")
    f = parse(spec, aps if aps is not None else [])
    f_aps = [a.ap_name() for a in spot.atomic_prop_collect(f)]
    if aps is None:
        aps = tuple(f_aps)
    missing = set(f_aps) - set(aps)
    if missing:
        raise SpecError(f"Propositions {sorted(missing)} of {spec!r} are not in aps={list(aps)}.")
    given, lt = _translate_letters(aps, letters, len(aps))
    if memory_budget is not None:
        memory_budget = _mem.budget(memory_budget)  # checked before Spot runs
    aut = spot.translate(f, "parity min even", "deterministic", "complete", "colored", "state-based")
    if not aut.is_deterministic():  # pragma: no cover - Spot guarantees this
        raise SpecError(f"Spot returned a non-deterministic automaton for {spec!r}.")
    ok, is_max, is_odd = aut.acc().is_parity()
    if not ok or is_max or is_odd:  # pragma: no cover - defensive
        aut = spot.change_parity(aut, spot.parity_kind_min, spot.parity_style_even)
        ok, is_max, is_odd = aut.acc().is_parity()
        if not ok or is_max or is_odd:
            raise SpecError(f"Could not bring the automaton of {spec!r} to min-even parity form.")
    n_sets = aut.num_sets()
    n = aut.num_states()
    L = int(lt.size)
    # the table (int32) and the memoised node values (bool per node and letter)
    memo_cap = max(64, (64 << 20) // max(L, 1))  # memoised node values (bool per letter): at most about 64 MiB
    memo_nodes = min(memo_cap, aut.num_edges() * (len(aps) + 1) + 2)
    need = float(n) * L * 4 + float(L) * (len(aps) + 2 * memo_nodes)
    if memory_budget is not None or need > (16 << 20):  # probe the available memory only when it may matter
        _mem.require(
            need,
            f"the automaton's transition table ({n} states x {L} letters)",
            _mem.budget(memory_budget),
            suggestion="Use fewer propositions or a simpler formula, or pass letters= (the letters that occur).",
        )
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
            raise SpecError(f"Unexpected acceptance {aut.get_acceptance()} for colour {prio[s]}.")
    d = aut.get_dict()
    bit_of_var = {}
    for a in aut.ap():
        if a.ap_name() in aps:
            bit_of_var[d.varnum(a)] = aps.index(a.ap_name())
    bits = [((lt >> j) & 1).astype(bool) for j in range(len(aps))]
    memo = {"_L": L}
    init = int(aut.get_init_state_number())
    # remove rejecting sinks (self-loop on every letter, odd priority), unless initial; found on the BDDs
    # (every edge of a complete automaton loops), so the states kept do not depend on the letters
    sink = np.array([prio[s] % 2 == 1 and all(e.dst == s for e in aut.out(s)) for s in range(n)], bool)
    keep = (np.arange(n) == init) if sink[init] else ~sink
    new = np.full(n, -1, np.int64)
    new[keep] = np.arange(int(keep.sum()))
    delta = np.full((int(keep.sum()), L), -1, np.int32)
    for s in np.flatnonzero(keep):
        if len(memo) > memo_cap:
            memo.clear()
            memo["_L"] = L
        row = delta[new[s]]
        done = np.zeros(L, bool)
        for e in aut.out(int(s)):
            m = _bdd_eval(e.cond, bit_of_var, bits, memo, buddy) & ~done  # first matching edge, as Spot's order
            row[m] = new[e.dst]  # -1: an edge into a removed sink rejects
            done |= m
        if not done.all():  # pragma: no cover - complete automaton
            raise SpecError(f"Spot's automaton of {spec!r} is not complete.")
    memo.clear()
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
    for a in (delta, pr2):
        a.setflags(write=False)
    if given is not None:
        given.setflags(write=False)
    return Automaton(
        aps=aps,
        delta=delta,
        init=int(new[init]),
        priority=pr2,
        acceptance=str(aut.get_acceptance()),
        n_spot_states=n,
        formula=str(f),
        letters=given,
    )


_FROM_LABELS = ("label_letters", "occurring_letters", "_label_masks", "_region_mask", "_regions_intersect")


def __getattr__(name):
    """The state labels, moved to :mod:`stochabs_nb.synthesis.labels` (imported on first use: no import cycle)."""
    if name in _FROM_LABELS:
        from stochabs_nb.synthesis import labels

        return getattr(labels, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
