"""Formulas: the inflated formula ``phi^r`` and LTL on finite traces.

* :func:`inflate_formula` -- ``phi^r`` on the negation normal form (:func:`negation_normal_form`): atoms under an
  even number of negations inflated by ``r``, those under an odd number eroded by ``r``
  (:class:`~stochabs_nb.sets.eroded.ErodedSet`; docs/sound_guarantees.md);
* :func:`formula_tree` (Spot, via :func:`stochabs_nb.synthesis.spec.parse`) and :func:`parse_ltl` (no Spot) parse
  a formula into a tree; :func:`eval_ltlf` evaluates a tree on finite traces and :func:`formula_satisfied` on
  sampled closed-loop traces.
"""

from __future__ import annotations

import re
from typing import Mapping

import numpy as np

from stochabs_nb.core import coerce
from stochabs_nb.sets.boxes import as_set
from stochabs_nb.sets.eroded import ErodedSet

__all__ = [
    "InflatedFormula",
    "negation_normal_form",
    "formula_tree",
    "atom_polarity",
    "inflate_formula",
    "parse_ltl",
    "eval_ltlf",
    "formula_satisfied",
]


class InflatedFormula(tuple):
    """``(spec, labels)`` of the inflated formula ``phi^r`` (unpacks as a pair), with the details as attributes.

    Attributes
    ----------
    spec : str
        The inflated formula's text (Spot syntax).  It equals the input when every atom occurs only
        positively; otherwise it is the negation normal form with the renamed atoms.
    labels : dict
        Region of every proposition of ``spec``: ``W^r`` (a box / union of boxes) for positive atoms,
        an :class:`ErodedSet` ``A^{-r}`` for negated ones.
    tree : tuple
        The negation normal form as a tree for :func:`eval_ltlf` (``("!", ("ap", name))`` literals,
        ``"WX"`` for a next under a negation).
    inflated, eroded : tuple of str
        Names (of the original labels) that are inflated / eroded.
    renamed : dict
        ``{new name: (original name, "+" or "-")}`` for atoms that occur with both polarities.
    r : float

    References
    ----------
    Theorem 5.10 (``lemma6``) and Theorem 5.8 (``lemma5``): the paper's case studies state their guarantees for the
    inflated formula ``phi^r`` (the ``r``-inflation of its reference [liu]), e.g. ``phi^{0.31}`` for the pendulum; its
    examples have no negated atom. Eroding negated atoms is the toolkit's sound reading for formulas that have them
    (docs/sound_guarantees.md, section 1), not an erratum.
    """

    def __new__(cls, spec, labels, tree, inflated, eroded, renamed, r):
        obj = super().__new__(cls, (spec, labels))
        obj.spec, obj.labels, obj.tree = spec, labels, tree
        obj.inflated, obj.eroded, obj.renamed, obj.r = tuple(inflated), tuple(eroded), dict(renamed), float(r)
        return obj

    def describe(self) -> str:
        """One short line, e.g. ``"W inflated by 0.3, A eroded by 0.3"``.

        Returns
        -------
        str
            ``"no atoms"`` when nothing is inflated or eroded.
        """
        parts = []
        if self.inflated:
            parts.append(f"{', '.join(self.inflated)} inflated by {self.r:g}")
        if self.eroded:
            parts.append(f"{', '.join(self.eroded)} eroded by {self.r:g} (negated)")
        return "; ".join(parts) if parts else "no atoms"


def _spot_tree(f):
    """A Spot formula as a tree of this module (no rewriting)."""
    import spot  # lazy, as in synthesis.spec: Spot is imported only when a formula is parsed

    k = f.kind()
    if k == spot.op_ap:
        return ("ap", f.ap_name())
    if k == spot.op_tt:
        return ("const", True)
    if k == spot.op_ff:
        return ("const", False)
    una = {spot.op_Not: "!", spot.op_X: "X", spot.op_F: "F", spot.op_G: "G"}
    if k in una:
        return (una[k], _spot_tree(f[0]))
    bina = {
        spot.op_U: "U",
        spot.op_R: "R",
        spot.op_W: "W",
        spot.op_M: "M",
        spot.op_Implies: "->",
        spot.op_Equiv: "<->",
        spot.op_Xor: "xor",
    }
    if k in bina:
        return (bina[k], _spot_tree(f[0]), _spot_tree(f[1]))
    if k in (spot.op_And, spot.op_Or):
        sym = "&" if k == spot.op_And else "|"
        kids = [_spot_tree(g) for g in f]
        out = kids[0]
        for g in kids[1:]:
            out = (sym, out, g)
        return out
    raise ValueError(
        f"The operator {f.kindstr()} in {f} is not supported on finite traces; use F, G, X, U, R, W, M, "
        "!, &, |, ->, <->, xor."
    )


def negation_normal_form(tree, negated: bool = False):
    """Push the negations of a formula tree to the atoms (the finite-trace duals).

    ``!F a = G !a``, ``!G a = F !a``, ``!(a U b) = !a R !b``, ``!(a R b) = !a U !b``, ``!(a W b) = !a M !b``,
    ``!(a M b) = !a W !b``, ``!X a = WX !a`` (weak next: true at the last position of a finite trace; on
    infinite traces ``WX = X``, as in Spot's negative normal form), ``a -> b = !a | b``,
    ``a <-> b = (a & b) | (!a & !b)``, ``a xor b = (a & !b) | (!a & b)``.  The result has ``!`` only
    directly above atoms and the same truth value as ``tree`` at every position of every finite trace
    (:func:`eval_ltlf`).

    Parameters
    ----------
    tree : tuple
        A tree from :func:`parse_ltl` or :func:`formula_tree`.
    negated : bool
        Return the normal form of the negation of ``tree``.

    Returns
    -------
    tuple
        The tree in negation normal form.

    Raises
    ------
    InputError
        If ``tree`` (or a subtree) is not a non-empty tuple, or a node has the wrong number of operands for its
        operator.
    ValueError
        For an operator it does not know.

    References
    ----------
    Not from the paper: the standard negation normal form of LTL with the duals on finite traces (weak next, as in
    Spot's negative normal form); docs/sound_guarantees.md, section 1, has the proof.
    """
    if not isinstance(tree, tuple) or not tree:
        raise coerce.InputError(f"tree must be a formula tree (a tuple from parse_ltl), got {type(tree).__name__}.")
    _check_node(tree)
    op = tree[0]
    nnf = negation_normal_form
    if op == "ap":
        return ("!", tree) if negated else tree
    if op == "const":
        return ("const", bool(tree[1]) != negated)
    if op == "!":
        return nnf(tree[1], not negated)
    if op in ("&", "|"):
        sym = {"&": "|", "|": "&"}[op] if negated else op
        return (sym, nnf(tree[1], negated), nnf(tree[2], negated))
    if op == "->":
        a, b = tree[1], tree[2]
        return ("&", nnf(a), nnf(b, True)) if negated else ("|", nnf(a, True), nnf(b))
    if op in ("<->", "xor"):
        a, b = tree[1], tree[2]
        if (op == "<->") != negated:  # a <-> b, or not (a xor b)
            return ("|", ("&", nnf(a), nnf(b)), ("&", nnf(a, True), nnf(b, True)))
        return ("|", ("&", nnf(a), nnf(b, True)), ("&", nnf(a, True), nnf(b)))
    if op in ("F", "G"):
        sym = {"F": "G", "G": "F"}[op] if negated else op
        return (sym, nnf(tree[1], negated))
    if op in ("X", "WX"):
        sym = {"X": "WX", "WX": "X"}[op] if negated else op
        return (sym, nnf(tree[1], negated))
    if op in ("U", "R", "W", "M"):
        sym = {"U": "R", "R": "U", "W": "M", "M": "W"}[op] if negated else op
        return (sym, nnf(tree[1], negated), nnf(tree[2], negated))
    raise ValueError(f"unknown operator {op!r}")


def formula_tree(spec: str, label_names):
    """Parse ``spec`` with Spot (as :func:`stochabs_nb.synthesis.synthesize` does) into a tree for :func:`eval_ltlf`.

    Label names that Spot reads as operators (``W``, ``R``, ``M``, ``U``, ...) are quoted first, so
    ``"F G W & G Z"`` with a label ``W`` means the atom ``W``.

    Parameters
    ----------
    spec : str
        LTL formula in Spot's syntax.
    label_names : iterable of str
        The propositions that have label regions.

    Returns
    -------
    tuple

    Raises
    ------
    InputError
        If ``spec`` is not a string or ``label_names`` is not an iterable of strings.
    ValueError
        If Spot cannot parse the formula (a :class:`~stochabs_nb.synthesis.spec.SpecError`) or it uses an operator
        without a finite-trace meaning here.

    References
    ----------
    Not from the paper: Spot's LTL parser (spot.lre.epita.fr), through :func:`stochabs_nb.synthesis.spec.parse`.
    """
    _check_spec(spec)
    try:
        names = None if isinstance(label_names, (str, bytes)) else list(label_names)
    except TypeError:
        names = None
    if names is None or not all(isinstance(k, str) for k in names):
        raise coerce.InputError("label_names must be an iterable of proposition names (strings).")
    from stochabs_nb.synthesis.spec import parse  # lazy: importing synthesis loads (and may compile) its kernels

    return _spot_tree(parse(spec, names))


def atom_polarity(tree) -> dict:
    """``{name: {"+", "-"}}``: whether each atom occurs under an even (``+``) / odd (``-``) number of negations.

    Counted on the negation normal form (:func:`negation_normal_form`), so negations hidden in ``->``,
    ``<->``, ``xor`` count; an atom under ``<->`` or ``xor`` has both polarities.

    Parameters
    ----------
    tree : tuple
        A formula tree (:func:`parse_ltl`, :func:`formula_tree`).

    Returns
    -------
    dict
        ``{name: set of "+"/"-"}``.

    Raises
    ------
    InputError
        If ``tree`` is not a formula tree (as :func:`negation_normal_form`).
    ValueError
        For an operator :func:`negation_normal_form` does not know.

    References
    ----------
    Not from the paper: the polarity of atoms in the negation normal form, which decides inflation or erosion in
    ``phi^r`` (docs/sound_guarantees.md, section 1).
    """
    out: dict = {}

    def walk(t):
        if t[0] == "!" and t[1][0] == "ap":
            out.setdefault(t[1][1], set()).add("-")
        elif t[0] == "ap":
            out.setdefault(t[1], set()).add("+")
        else:
            for c in t[1:]:
                if isinstance(c, tuple):
                    walk(c)

    walk(negation_normal_form(tree))
    return out


def _tree_to_spot(tree) -> str:
    """Spot text of a tree (``WX`` printed as ``X``: on infinite traces they coincide)."""
    op = tree[0]
    if op == "ap":
        return '"' + tree[1] + '"'
    if op == "const":
        return "true" if tree[1] else "false"
    if op == "!":
        return "!" + _tree_to_spot(tree[1])
    if op in ("F", "G", "X", "WX"):
        return ("X" if op == "WX" else op) + " " + _tree_to_spot(tree[1])
    return f"({_tree_to_spot(tree[1])} {op} {_tree_to_spot(tree[2])})"


def _rename(tree, mapping):
    if tree[0] == "!" and tree[1][0] == "ap":
        return ("!", ("ap", mapping[(tree[1][1], "-")]))
    if tree[0] == "ap":
        return ("ap", mapping[(tree[1], "+")])
    return (tree[0],) + tuple(_rename(c, mapping) if isinstance(c, tuple) else c for c in tree[1:])


def inflate_formula(spec: str, labels: Mapping[str, object], r: float) -> InflatedFormula:
    """The ``r``-inflation ``phi^r`` of a formula: positive atoms inflated, negated atoms eroded by ``r``.

    ``phi^r`` is built on the negation normal form of ``phi`` (negations pushed to the atoms, also
    those hidden in ``->``, ``<->``, ``xor`` and in ``R``/``W``/``M``): an atom ``W`` under an even
    number of negations becomes ``W^r = {x : ||x||_W <= r}`` (inf-norm: a box again), an atom ``A``
    under an odd number becomes the erosion ``A^{-r} = {x : x + [-r, r]^n in A}`` (:class:`ErodedSet`),
    so the literal ``!A`` of ``phi^r`` holds at ``x`` iff ``x`` is within ``r`` of the complement of ``A``.
    This is what makes "the abstract run satisfies ``phi`` and the concrete run stays within ``r``
    of it" imply "the concrete run satisfies ``phi^r``" (docs/sound_guarantees.md).  An atom with
    both polarities gets two propositions, ``A_plus`` (``A^r``) and ``A_minus`` (``A^{-r}``).

    Parameters
    ----------
    spec : str
        LTL formula (Spot syntax) over the names of ``labels``.
    labels : mapping
        Proposition name -> Box or BoxUnion.
    r : float
        Inflation radius (``>= 0``; ``0`` returns the regions unchanged).

    Returns
    -------
    InflatedFormula
        Unpacks as ``(spec_r, labels_r)``; ``spec_r == spec`` when no atom is negated.

    Raises
    ------
    InputError
        If ``r`` is negative or not finite, ``spec`` is not a string, ``labels`` is not a mapping with string keys, a
        label is not a region, or a region cannot take the radius ``r``.
    ValueError
        If the formula cannot be parsed (a :class:`~stochabs_nb.synthesis.spec.SpecError`), uses an operator without a
        finite-trace meaning, or a proposition without a region.

    References
    ----------
    Theorem 5.10 (``lemma6``) and Theorem 5.8 (``lemma5``): the paper's case studies state their guarantees for the
    inflated formula ``phi^r`` (the ``r``-inflation of its reference [liu]), e.g. ``phi^{0.31}`` for the pendulum; its
    examples have no negated atom. Eroding negated atoms is the toolkit's sound reading for formulas that have them
    (docs/sound_guarantees.md, section 1), not an erratum.
    """
    r = coerce.real("r", r, nonnegative=True, hint="r is the inflation radius (a finite number >= 0).")
    _check_spec(spec)
    _check_labels(labels)
    sets = {k: as_set(v, k) for k, v in labels.items()}
    tree = negation_normal_form(formula_tree(spec, sets))
    pol = atom_polarity(tree)
    missing = sorted(set(pol) - set(sets))
    if missing:
        raise ValueError(f"the formula uses the propositions {missing}, which have no label region.")
    mapping, out, renamed = {}, {}, {}
    taken = set(sets)

    def fresh(base):
        name, i = base, 2
        while name in taken:
            name, i = f"{base}{i}", i + 1
        taken.add(name)
        return name

    inflated = sorted(k for k, p in pol.items() if "+" in p)
    eroded = sorted(k for k, p in pol.items() if "-" in p)
    for k, p in pol.items():
        plus, minus = _inflated(sets[k], k, r, p)
        if p == {"+"}:
            mapping[(k, "+")] = k
            out[k] = plus
        elif p == {"-"}:
            mapping[(k, "-")] = k
            out[k] = minus
        else:
            kp, km = fresh(f"{k}_plus"), fresh(f"{k}_minus")
            mapping[(k, "+")], mapping[(k, "-")] = kp, km
            out[kp], out[km] = plus, minus
            renamed[kp], renamed[km] = (k, "+"), (k, "-")
    for k in sets:  # labels the formula does not use: inflated, as before
        if k not in pol:
            out[k] = _inflated(sets[k], k, r, {"+"})[0]
    new_tree = _rename(tree, mapping)
    new_spec = spec if not eroded else _tree_to_spot(new_tree)
    return InflatedFormula(new_spec, out, new_tree, inflated, eroded, renamed, r)


_ARITY = {"ap": 1, "const": 1, "!": 1, "F": 1, "G": 1, "X": 1, "WX": 1}
_ARITY.update({op: 2 for op in ("&", "|", "->", "<->", "xor", "U", "W", "R", "M")})


def _check_node(tree) -> None:
    """One node of a formula tree: a known operator with its number of operands (a ValueError naming ``tree``)."""
    op = tree[0]
    if not isinstance(op, str) or op not in _ARITY:
        raise ValueError(f"unknown operator {op!r} in the formula tree; use a tree from parse_ltl or formula_tree.")
    if len(tree) != 1 + _ARITY[op]:
        raise coerce.InputError(
            f"tree node {tree!r:.80} has {len(tree) - 1} operands, operator {op!r} takes {_ARITY[op]}; use a tree "
            "from parse_ltl or formula_tree."
        )
    kids = tree[1:] if op not in ("ap", "const") else ()
    if op == "ap" and not isinstance(tree[1], str):
        raise coerce.InputError(f"tree: a proposition name must be a string, got {tree[1]!r:.40}.")
    if any(not isinstance(c, tuple) or not c for c in kids):
        raise coerce.InputError(f"tree node {tree!r:.80} has an operand that is not a formula tree (a tuple).")


def _check_spec(spec) -> str:
    if not isinstance(spec, str):
        raise coerce.InputError(f"spec must be an LTL formula (a string), got {type(spec).__name__}.")
    return spec


def _check_labels(labels) -> Mapping:
    if not isinstance(labels, Mapping):
        raise coerce.InputError(f"labels must be a mapping {{proposition: region}}, got {type(labels).__name__}.")
    for k in labels:
        if not isinstance(k, str):
            raise coerce.InputError(f"labels must have string keys (proposition names), got {k!r}.")
    return labels


def _inflated(region, name: str, r: float, polarity) -> tuple:
    """``(W^r, W^{-r})`` of one label (only the polarities that occur are built); a radius the set cannot take
    (a corner leaving the floating-point range) is refused naming the inflation ``r``."""
    if r == 0:
        return region, region
    try:
        plus = region.inflate(r) if "+" in polarity else None
        minus = ErodedSet(region, r) if "-" in polarity else None
    except ValueError as exc:
        raise coerce.InputError(f"the inflation r={r:g} cannot be applied to the label {name!r}: {exc}") from exc
    return plus, minus


_TOK = re.compile(r'\s*(<->|<>|\[\]|->|&&|\|\||[()!&|^]|"[^"]+"|[A-Za-z_][A-Za-z0-9_]*)')


def parse_ltl(spec: str):
    """Parse a Spot-style LTL string into a tree for :func:`eval_ltlf` (no Spot needed).

    Operators: ``F G X ! & | -> <-> xor ^ U R M``, ``<>``/``[]``, ``&&``/``||``, ``true``/``false``,
    parentheses; every other name is an atom -- a bare ``W`` too (the case studies' target; Spot would
    read it as weak until unless quoted, ``"W"``).  :func:`formula_tree` parses with Spot itself and
    knows which names are labels; :func:`formula_satisfied` and :func:`inflate_formula` use it.

    Parameters
    ----------
    spec : str

    Returns
    -------
    tuple

    Raises
    ------
    InputError
        If ``spec`` is not a string.
    ValueError
        If the formula is malformed (an unknown character, a missing operand or parenthesis, a trailing token).

    References
    ----------
    Not from the paper: a recursive-descent parser of Spot's LTL syntax (spot.lre.epita.fr), for use without Spot.
    """
    _check_spec(spec)
    toks, pos = [], 0
    s = spec.strip()
    while pos < len(s):
        m = _TOK.match(s, pos)
        if not m or m.end() == pos:
            raise ValueError(f"cannot parse the formula {spec!r} at position {pos}: {s[pos : pos + 10]!r}")
        toks.append(m.group(1))
        pos = m.end()
    toks = [{"<>": "F", "[]": "G", "&&": "&", "||": "|", "^": "xor"}.get(t, t) for t in toks]
    i = [0]

    def peek():
        return toks[i[0]] if i[0] < len(toks) else None

    def take(t=None):
        tok = peek()
        if tok is None or (t is not None and tok != t):
            raise ValueError(f"malformed formula {spec!r}: expected {t or 'a token'}, got {tok!r}")
        i[0] += 1
        return tok

    def equiv():
        a = imp()
        if peek() in ("<->", "xor"):
            op = take()
            return (op, a, equiv())
        return a

    def imp():
        a = disj()
        if peek() == "->":
            take()
            return ("->", a, imp())
        return a

    def disj():
        a = conj()
        while peek() == "|":
            take()
            a = ("|", a, conj())
        return a

    def conj():
        a = until()
        while peek() == "&":
            take()
            a = ("&", a, until())
        return a

    def until():
        a = unary()
        if peek() in ("U", "R", "M"):
            op = take()
            return (op, a, until())
        return a

    def unary():
        t = peek()
        if t in ("!", "F", "G", "X"):
            take()
            return (t, unary())
        if t == "(":
            take()
            a = equiv()
            take(")")
            return a
        if t is not None and len(t) > 2 and t[0] == t[-1] == '"':
            take()  # a double-quoted proposition (Spot syntax), e.g. "W", which Spot would read as weak until
            return ("ap", t[1:-1])
        if t is None or not re.match(r"[A-Za-z_]", t):
            raise ValueError(f"malformed formula {spec!r}: unexpected {t!r}")
        take()
        if t in ("true", "1"):
            return ("const", True)
        if t in ("false", "0"):
            return ("const", False)
        return ("ap", t)

    tree = equiv()
    if peek() is not None:
        raise ValueError(f"malformed formula {spec!r}: trailing {peek()!r}")
    return tree


def eval_ltlf(tree, atoms: Mapping[str, np.ndarray]) -> np.ndarray:
    """Truth of an LTL formula at every position of finite traces (LTLf semantics).

    ``atoms[name]`` is a bool array ``(n_traces, T)``.  Finite-trace semantics on positions
    ``0..T-1``: ``X a`` is false at the last position (strong next), ``WX a`` (weak next, what a
    negated next becomes in :func:`negation_normal_form`) is true there; ``F a`` at ``i``: ``a`` at some
    ``j >= i``; ``G a``: ``a`` at all ``j >= i`` (so ``F G W`` holds iff ``W`` holds from some position to
    the end of the horizon, in particular at the last sample); ``a U b``: ``b`` at some ``j >= i``
    with ``a`` on ``[i, j)``; ``a W b = (a U b) | G a``; ``a R b = !(!a U !b)`` (``b`` up to and
    including the first ``a``, or to the end); ``a M b = !(!a W !b)``.

    Parameters
    ----------
    tree : tuple
        A tree from :func:`parse_ltl`, :func:`formula_tree` or :func:`negation_normal_form`.
    atoms : mapping
        Proposition name -> bool array ``(n_traces, T)``.

    Returns
    -------
    (n_traces, T) bool ndarray

    Raises
    ------
    InputError
        If ``tree`` is not a formula tree (a non-empty tuple whose nodes have their operator's number of operands),
        ``atoms`` is not a mapping, or ``atoms`` is empty where the formula has a constant.
    ValueError
        For an unknown operator, or a proposition that ``atoms`` does not hold.

    References
    ----------
    Not from the paper: LTL on finite traces (G. De Giacomo and M. Y. Vardi, "Linear temporal logic and linear dynamic
    logic on finite traces", IJCAI 2013), on the horizon ``{0, ..., N}`` of Theorem 5.10 (``lemma6``).
    """
    if not isinstance(tree, tuple) or not tree:
        raise coerce.InputError(f"tree must be a formula tree (a tuple from parse_ltl), got {type(tree).__name__}.")
    if not isinstance(atoms, Mapping):
        raise coerce.InputError(f"atoms must be a mapping {{name: bool array}}, got {type(atoms).__name__}.")
    _check_node(tree)
    op = tree[0]
    if op == "ap":
        if tree[1] not in atoms:
            raise ValueError(f"the formula uses the proposition {tree[1]!r}, which has no label region.")
        return np.asarray(atoms[tree[1]], dtype=bool)
    if op == "const":
        if not atoms:
            raise coerce.InputError("atoms is empty: a constant needs at least one proposition's array (its shape).")
        shape = np.shape(next(iter(atoms.values())))
        return np.full(shape, tree[1])
    if op == "!":
        return ~eval_ltlf(tree[1], atoms)
    if op in ("&", "|", "->", "<->", "xor"):
        a, b = eval_ltlf(tree[1], atoms), eval_ltlf(tree[2], atoms)
        return {"&": a & b, "|": a | b, "->": ~a | b, "<->": a == b, "xor": a != b}[op]
    if op == "F":
        a = eval_ltlf(tree[1], atoms)
        return np.logical_or.accumulate(a[:, ::-1], axis=1)[:, ::-1]
    if op == "G":
        a = eval_ltlf(tree[1], atoms)
        return np.logical_and.accumulate(a[:, ::-1], axis=1)[:, ::-1]
    if op in ("X", "WX"):
        a = eval_ltlf(tree[1], atoms)
        out = np.full_like(a, op == "WX")
        out[:, :-1] = a[:, 1:]
        return out
    if op in ("U", "W", "R", "M"):
        a, b = eval_ltlf(tree[1], atoms), eval_ltlf(tree[2], atoms)
        out = np.zeros_like(b)
        # last position, then backwards: U/W: b | (a & next);  R/M: b & (a | next)
        out[:, -1] = {"U": b[:, -1], "W": b[:, -1] | a[:, -1], "R": b[:, -1], "M": b[:, -1] & a[:, -1]}[op]
        for j in range(b.shape[1] - 2, -1, -1):
            if op in ("U", "W"):
                out[:, j] = b[:, j] | (a[:, j] & out[:, j + 1])
            else:
                out[:, j] = b[:, j] & (a[:, j] | out[:, j + 1])
        return out
    raise ValueError(f"unknown operator {op!r}")


def _atom_truth(labels: Mapping[str, object], X: np.ndarray) -> dict:
    """Membership arrays of the label regions at the trace points, rounding towards the weaker claim."""
    out = {}
    for k, v in labels.items():
        if isinstance(v, ErodedSet):
            out[k] = np.asarray(v.contains(X, -1e-12))  # smaller erosion: the literal !A is easier
        else:
            out[k] = np.asarray(as_set(v, k).contains(X, 1e-12))
    return out


def formula_satisfied(
    spec: str, labels: Mapping[str, object], traces: np.ndarray, inflation: float = 0.0
) -> np.ndarray:
    """Whether each sampled trace (``(n_traces, T, n)`` or ``(T, n)``) satisfies ``spec^inflation`` (LTLf).

    The formula is parsed with Spot (label names such as ``W`` are atoms) and evaluated on its negation
    normal form; with ``inflation > 0`` positive atoms are inflated and negated atoms eroded
    (:func:`inflate_formula`).

    Parameters
    ----------
    spec : str
        LTL formula over the names of ``labels``.
    labels : mapping
        Proposition name -> region.
    traces : array_like
        ``(n_traces, T, n)`` or ``(T, n)`` sampled states.
    inflation : float
        Radius ``r`` of ``phi^r`` (``0``: the formula itself).

    Returns
    -------
    (n_traces,) bool array

    Raises
    ------
    InputError
        If ``inflation`` is negative or not finite, ``traces`` is not an ``(n_traces, T, n)`` or ``(T, n)`` array of
        reals with ``T >= 1`` or does not fit the regions, or the formula and labels are refused as by
        :func:`inflate_formula`.
    ValueError
        As :func:`inflate_formula` (an unparsable formula, a proposition without a region).

    References
    ----------
    Not from the paper: the truth of ``phi^r`` (:func:`inflate_formula`) on sampled traces under LTL on finite traces
    (:func:`eval_ltlf`), used by the Monte Carlo checks of Theorem 5.10 (``lemma6``).
    """
    inflation = coerce.real(
        "inflation", inflation, nonnegative=True, hint="inflation is the radius r of phi^r (a finite number >= 0)."
    )
    X = coerce.real_array("traces", traces, finite=False, hint="traces are (n_traces, T, n) or (T, n) states.")
    if X.ndim == 2:
        X = X[None]
    if X.ndim != 3 or X.shape[1] == 0:
        raise coerce.InputError(f"traces must be (n_traces, T, n) or (T, n) with T >= 1, got shape {X.shape}.")
    inf = inflate_formula(spec, labels, inflation)
    try:
        truth = _atom_truth(inf.labels, X)
    except coerce.InputError as exc:  # points of the wrong dimension for the label regions
        raise coerce.InputError(f"traces of shape {X.shape} do not fit the label regions: {exc}") from exc
    return eval_ltlf(inf.tree, truth)[:, 0]
