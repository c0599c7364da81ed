"""The pipeline object: a control problem (system + parameters + specification) and its cached stages.

:class:`Problem` holds the inputs of the one-way pipeline

    certificate -> design -> symbolic model -> controller -> closed-loop simulation,  guarantees

and computes each stage on first use.  Every stage is cached under a fingerprint of exactly the inputs it depends
on, so a :meth:`Problem.with_` copy that changes only the specification reuses the symbolic model, and one that
changes only the inflation radius reuses everything but the guarantees.  Copies share one cache.

The pipeline knows no case study by name; :func:`stochabs_nb.studies.cases.problem` turns a case into a
:class:`Problem`.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field, fields, replace
from types import MappingProxyType
from typing import Any, Mapping, Optional

import numpy as np

from stochabs_nb.core.coerce import InputError
from stochabs_nb.core.paper import cite_if_label

__all__ = [
    "Problem",
    "StageCache",
    "fingerprint",
    "inflated_guarantees",
    "format_number",
    "register_case_resolver",
    "resolve_case",
    "case_names",
]


# The stage functions are imported where they are used, each on its own: ``import stochabs_nb`` loads
# stochabs_nb.studies.cases, which registers its case resolver here, and must stay cheap (Numba, cvxpy and Spot
# load with the stages); a read-out of the guarantees must not load the simulation kernels.
def _guarantees():
    import stochabs_nb.guarantees as G

    return G


# ------------------------------------------------------------------------------------------------ case registry
_CASE_RESOLVERS: list = []


_CASE_NAMES: list = []


def _iterable(x):
    try:
        return list(x)
    except TypeError:
        return [None]


def register_case_resolver(resolve, names=()) -> None:
    """Register a function ``name -> case object`` for :func:`resolve_case` (the studies layer registers its own).

    Parameters
    ----------
    resolve : callable
        ``resolve(name)`` returns a case object or raises ``ValueError`` for a name it does not know.
    names : sequence of str
        The names it knows (listed by :func:`case_names`).

    Returns
    -------
    None

    Raises
    ------
    InputError
        If ``resolve`` is not callable or ``names`` is not a sequence of strings.

    References
    ----------
    Not from the paper: a registry of the toolkit, so that the pipeline layer resolves case names without knowing any
    case (the layering of docs/architecture.md).
    """
    from stochabs_nb.core.coerce import InputError

    if not callable(resolve):
        raise InputError(f"resolve must be a function name -> case, got {type(resolve).__name__}.")
    if isinstance(names, (str, bytes)) or not all(isinstance(n, str) for n in _iterable(names)):
        raise InputError(f"names must be a sequence of case names (strings), got {names!r:.60}.")
    if resolve not in _CASE_RESOLVERS:
        _CASE_RESOLVERS.append(resolve)
    _CASE_NAMES.extend(n for n in names if n not in _CASE_NAMES)


def case_names() -> tuple:
    """The names of the registered case studies.

    Returns
    -------
    tuple of str
        In registration order.

    References
    ----------
    Not from the paper: the registry of :func:`register_case_resolver`.
    """
    return tuple(_CASE_NAMES)


def resolve_case(case):
    """A case object from a case or its name, through the registered resolvers (the pipeline knows no name).

    Parameters
    ----------
    case : object or str or None
        A case object (returned as it is), ``None`` (returned), or a name.

    Returns
    -------
    object or None
        The case object.

    Raises
    ------
    ValueError
        When no registered resolver knows the name (the last resolver's message; for the registered studies an
        :class:`~stochabs_nb.core.coerce.InputError`).

    References
    ----------
    Not from the paper: the registry of :func:`register_case_resolver`.
    """
    if case is None or not isinstance(case, str):
        return case
    err = ValueError(f"Unknown case {case!r}: no case resolver is registered.")
    for resolve in reversed(_CASE_RESOLVERS):
        try:
            return resolve(case)
        except ValueError as exc:
            err = exc
    raise err


# ------------------------------------------------------------------------------------------------ fingerprints
#: how deeply nested a stage input may be (a deeper one, or one that holds itself, is refused before Python's stack)
MAX_NESTING = 64


def _canon(x, _active=None, _depth=0) -> bytes:
    """A canonical byte serialisation of a stage input (arrays by dtype, shape and bytes; sets by their boxes)."""
    if x is None or isinstance(x, (bool, int, float, str)):
        return repr((type(x).__name__, x)).encode()
    if isinstance(x, np.ndarray):
        a = np.ascontiguousarray(x)
        return b"nd" + repr((a.dtype.str, a.shape)).encode() + a.tobytes()
    if isinstance(x, np.generic):
        return _canon(x.item())
    fp = getattr(x, "fingerprint", None)
    if callable(fp):  # systems and grids
        return b"fp:" + str(fp()).encode()
    if isinstance(x, (Mapping, list, tuple)):
        active = set() if _active is None else _active
        if id(x) in active:
            raise InputError(
                "a stage input holds itself (a list, tuple or mapping that contains itself); pass plain data."
            )
        if _depth >= MAX_NESTING:
            raise InputError(f"a stage input is nested more than {MAX_NESTING} levels deep; pass flatter data.")
        active.add(id(x))
        try:
            if isinstance(x, Mapping):
                return (
                    b"{"
                    + b",".join(
                        _canon(k, active, _depth + 1) + b":" + _canon(x[k], active, _depth + 1)
                        for k in sorted(x, key=str)
                    )
                    + b"}"
                )
            return b"(" + b",".join(_canon(v, active, _depth + 1) for v in x) + b")"
        finally:
            active.discard(id(x))
    boxes = getattr(x, "boxes", None)
    if boxes is not None:  # Box, BoxUnion
        return (
            b"set"
            + type(x).__name__.encode()
            + b"".join(_canon(np.asarray(b.lo)) + _canon(np.asarray(b.hi)) for b in boxes)
        )
    points = getattr(x, "points", None)
    if isinstance(points, np.ndarray):  # FiniteSet
        return b"pts" + _canon(points)
    # an object without a value fingerprint (e.g. a given Certificate): its identity; the cache keeps it alive
    return b"id" + repr((type(x).__qualname__, id(x))).encode()


def fingerprint(*parts) -> str:
    """SHA-256 (hex, 24 digits) of a canonical serialisation of ``parts``.

    Parameters
    ----------
    *parts
        Numbers, strings, ``None``, NumPy arrays, mappings, sequences, sets (boxes, unions, finite sets) and
        objects with a ``fingerprint()`` method (systems, grids); any other object counts by its identity.

    Returns
    -------
    str
        The fingerprint.

    Raises
    ------
    InputError
        A list, tuple or mapping that holds itself, or nesting deeper than :data:`MAX_NESTING` levels (any other
        object is accepted).

    References
    ----------
    Not from the paper: SHA-256 (:mod:`hashlib`) of a canonical serialisation, the cache keys of the toolkit's pipeline.
    """
    h = hashlib.sha256()
    for p in parts:
        c = _canon(p)
        h.update(len(c).to_bytes(8, "little"))
        h.update(c)
    return h.hexdigest()[:24]


class StageCache(dict):
    """The cache a :class:`Problem` and its :meth:`~Problem.with_` copies share.

    A ``dict`` from ``(stage, fingerprint)`` to the stage's result, which also counts how often each stage was
    computed.

    Attributes
    ----------
    computed : dict
        ``{stage: number of times it was computed}`` (``"certificate"``, ``"design"``, ``"model"``,
        ``"controller"``, ``"simulation"``, ``"guarantees"``).

    References
    ----------
    Not from the paper: a memo table of the toolkit's pipeline.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.computed: dict = {}


# ------------------------------------------------------------------------------------------------ formatting
def format_number(x, digits: int = 4) -> str:
    """A number for a read-out: ``—`` for ``None``, ``∞``, ``nan``, ``%g`` in ``[1e-3, 1e5)``, else ``%e``.

    Parameters
    ----------
    x : float or None
        The number.
    digits : int
        Significant digits.

    Returns
    -------
    str
        The text.

    Raises
    ------
    InputError
        If ``x`` is neither None nor a real number, or ``digits`` is not an integer in ``[1, 30]``.

    References
    ----------
    Not from the paper: the toolkit's read-out format.
    """
    from stochabs_nb.core import coerce as co

    digits = co.integer("digits", digits, low=1, high=30, hint="digits is the number of significant digits, e.g. 4.")
    if x is None:
        return "—"
    if isinstance(x, (str, bytes, complex, np.complexfloating)) or not isinstance(x, (int, float, np.number)):
        raise co.InputError(f"format_number: x must be a real number or None, got {type(x).__name__}.")
    x = float(x)
    if math.isinf(x):
        return "∞"
    if math.isnan(x):
        return "nan"
    if x == 0:
        return "0"
    if 1e-3 <= abs(x) < 1e5:
        return f"{x:.{digits}g}"
    return f"{x:.{digits - 1}e}"


# ------------------------------------------------------------------------------------------------ guarantees
def _atoms_line(spec, labels, r) -> str:
    """ "W inflated by r; A eroded by r (negated)" for the formula, or "" (never raises)."""
    if not spec or not labels:
        return ""
    G = _guarantees()
    try:
        return G.inflate_formula(spec, labels, r).describe()
    except Exception:  # noqa: BLE001 - a read-out line, never a traceback
        return ""


def inflated_guarantees(
    system, cert, design_result, radius, horizon, convention="sound", target=None, spec=None, labels=None
) -> list:
    """The guarantees of Theorem 5.12 (``lemma2``) and Theorem 5.10 (``lemma6``) for a formula inflated by ``radius``.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
        The system.
    cert : Certificate
        Its certificate.
    design_result : Design
        A feasible design (its ``epsilon``, ``tau`` and moment order ``q`` are used).
    radius : float
        The inflation radius ``epsilon'``.
    horizon : int
        Number ``N`` of sampling steps for Theorem 5.10 (``lemma6``).
    convention : {"sound", "paper"}
        Which formulas.
    target : float, optional
        Wanted probability in ``(0, 1)``: each row then holds the smallest radius that guarantees it.
    spec, labels : optional
        The formula and its regions: the rows then say which atoms are inflated and which (negated) eroded.

    Returns
    -------
    list of dict
        One row per theorem: ``theorem`` (``"lemma2"``, ``"lemma6"``), ``what``, ``radius``, ``probability``
        (``None`` when the theorem does not apply, the reason in ``note``), ``note``, ``min_radius``, ``atoms``,
        ``conditional`` (and ``q`` for lemma2).

    Raises
    ------
    InputError
        If ``radius`` is not a finite number ``> 0``, ``horizon`` not an integer ``>= 1``, ``target`` neither None nor a
        finite number, ``design_result`` has no ``epsilon`` and ``tau``, or ``convention`` is neither ``'sound'`` nor
        ``'paper'``.

    References
    ----------
    Theorem 5.12 (``lemma2``) (pointwise in time, :func:`~stochabs_nb.guarantees.pointwise.lemma2_probability`) and
    Theorem 5.10 (``lemma6``) (over the horizon, :func:`~stochabs_nb.guarantees.statements.lemma6_from_objects`) for one
    inflation radius, with the design's precision from Theorem 5.1 (``main_theorem``) or Theorem 5.3
    (``main_theorem2``); a theorem that does not apply gives a row without probability, not an exception.
    """
    from stochabs_nb.core import coerce as co

    from stochabs_nb.core.conventions import check_convention

    convention = check_convention(convention)
    r = co.real("radius", radius, positive=True, hint="The inflation radius epsilon' (> 0).")
    N = co.integer("horizon", horizon, low=1, hint="A positive number of sampling steps N.")
    target = co.real("target", target, allow_none=True, hint="A probability in (0, 1).")
    if not all(hasattr(design_result, a) for a in ("epsilon", "tau")):
        raise co.InputError(
            f"design_result must be a Design (from design(), with epsilon and tau), got {type(design_result).__name__}."
        )
    G = _guarantees()
    eps, tau = float(design_result.epsilon), float(design_result.tau)
    q = int(getattr(design_result, "q", 1) or 1)
    q2 = 1 if convention == "paper" else q
    atoms = _atoms_line(spec, labels, r)
    cond_d = G.conditional_note(system)
    rows = []
    try:
        p2 = G.lemma2_probability(eps, r, q, convention)
        note2 = "; ".join(x for x in (f"Markov on E‖·‖^{q2}, each sampling instant", atoms, cond_d) if x)
    except ValueError as exc:
        p2, note2 = None, str(exc).splitlines()[0]
    row2 = dict(
        theorem="lemma2",
        what="pointwise in time (◇, ○): φ^ε′ at each k",
        radius=r,
        probability=p2,
        note=note2,
        min_radius=None,
        q=q2,
        atoms=atoms,
        conditional=cond_d,
    )
    if target is not None and 0 < target < 1:
        row2["min_radius"] = float(G.lemma2_min_inflation(eps, target, q, convention))
    rows.append(row2)
    res = None
    cond6 = ""
    try:
        res = G.lemma6_from_objects(system, cert, design_result, r, N, convention=convention, region_name="D")
        b = res["bound"]
        p6 = float(b.probability)
        cond6 = res.get("conditional", "")
        note6 = "; ".join(
            x
            for x in (
                f"{cite_if_label(b.regime)}, α = {format_number(res['alpha'].value)}, abstraction "
                f"precision {format_number(res['precision'])}",
                atoms,
                cond6,
            )
            if x
        )
    except ValueError as exc:
        p6, note6 = None, str(exc).splitlines()[0]
    row6 = dict(
        theorem="lemma6",
        what=f"over {{0, τ, …, {N}τ}}: φ^ε′ on the whole horizon",
        radius=r,
        probability=p6,
        note=note6,
        min_radius=None,
        atoms=atoms,
        conditional=cond6,
    )
    if target is not None and 0 < target < 1:
        try:
            if res is None:  # r below the abstraction's precision: the inverse query does not depend on r
                res = G.lemma6_from_objects(
                    system, cert, design_result, 1e3 * (1.0 + r + eps), N, convention=convention
                )
            row6["min_radius"] = float(
                G.lemma6_min_inflation(
                    target, res["precision"], res["alpha"].value, res["kappa"], res["alpha_lo"], res["q"], N, tau
                )
            )
        except ValueError:
            pass
    rows.append(row6)
    return rows


# ------------------------------------------------------------------------------------------------ the problem
def _x0(x0, system):
    """An initial state: ``system.n`` finite real numbers (a new float array)."""
    from stochabs_nb.core import coerce as co

    n = int(system.n)
    return co.real_array("x0", x0, shape=(n,), hint=f"x0 is the initial state of the simulation ({n} numbers).")


@dataclass(frozen=True, eq=False)
class Problem:
    """A control problem: system, quantisation parameters and specification, with cached pipeline stages.

    Two ways to fix the grid: with ``epsilon`` the design (:func:`stochabs_nb.analysis.design.design`) chooses
    ``eta`` (the largest admissible one unless ``eta`` is given) and the model is built on the design's grid;
    without ``epsilon`` the model is built on the given ``(tau, eta, mu)`` directly (no design, no guarantees).

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
        The system.
    tau : float
        Sampling time.
    epsilon : float, optional
        Precision of the approximate bisimulation (needed by :meth:`design` and :meth:`guarantees`).
    eta : float, optional
        State quantisation (``None`` with ``epsilon``: the largest admissible one).
    mu : float, optional
        Input quantisation (``U_q = [U]_mu``; default 0 for the design, the model's default for the abstraction).
    q : int, optional
        Moment order of the certificate (default: the given certificate's, else 2).
    theorem, convention, h_method, norm, finite_inputs
        As :func:`stochabs_nb.analysis.design.design` (defaults ``"auto"``, ``"sound"``, ``None``, ``"inf"``,
        ``None``).
    cert : Certificate, optional
        A certificate to use instead of certifying (``certify_kwargs`` are then ignored).
    certify_kwargs : mapping, optional
        Keywords of :func:`stochabs_nb.analysis.certificates.certify`.
    successors : {"nearest", "all"}
        Successor mode of the abstraction.
    abstract_kwargs : mapping, optional
        Further keywords of :func:`stochabs_nb.abstraction.abstract` (``rtol``, ``memory_budget``,
        ``chunk_size``, ...); ``progress`` is not part of the fingerprint.
    spec : str, optional
        LTL formula (Spot syntax) over the names of ``labels``.
    labels : mapping, optional
        Proposition name -> region.
    semantics : str, optional
        Synthesis semantics (default: the model's successor mode).
    x0 : array_like, optional
        Initial state of the closed-loop simulation.
    inflation : float, optional
        Inflation radius of the guarantees (default ``2 * epsilon``).
    horizon : int
        Sampling steps ``N`` of Theorem 5.10 (``lemma6``) and default simulation horizon.
    target : float, optional
        Wanted probability of the guarantees' inverse query.
    cache : StageCache, optional
        The cache (shared by :meth:`with_` copies; a new one by default).

    Raises
    ------
    InputError
        If ``system`` is None or not a system (with ``n``, ``m`` and ``D``), ``tau`` is missing or not a finite number
        ``> 0``, a number (``epsilon``, ``eta``, ``mu``, ``q``, ``inflation``, ``horizon``, ``target``) is out of its
        range, ``target`` is not strictly between 0 and 1, a text field is not a string, ``successors`` is neither
        ``'nearest'`` nor ``'all'``, ``finite_inputs`` is not a boolean, a mapping field is not a mapping with string
        keys, ``x0`` is not ``system.n`` finite numbers, or ``cache`` is not a :class:`StageCache`.

    References
    ----------
    The stages implement the paper's chain: the certificate of Definition 3.2 (``delta_PISS_Lya``), the design of
    Theorem 5.1 (``main_theorem``) or Theorem 5.3 (``main_theorem2``), the symbolic model ``S_q(Sigma)`` of Equation
    (5.1) (``T2``), the controller of a game on it, refined to the concrete system as in the proposition after Corollary
    5.4 (``theorem10``) (the paper's reference [paulo], Proposition 11.10), and the guarantees of Theorem 5.12
    (``lemma2``) and Theorem 5.10 (``lemma6``). Staging and caching are the toolkit's design, not from the paper.
    """

    system: Any
    tau: Optional[float] = None
    epsilon: Optional[float] = None
    eta: Optional[float] = None
    mu: Optional[float] = None
    q: Optional[int] = None
    theorem: str = "auto"
    convention: str = "sound"
    h_method: Optional[str] = None
    norm: str = "inf"
    finite_inputs: Optional[bool] = None
    cert: Any = None
    certify_kwargs: Optional[Mapping] = None
    successors: str = "nearest"
    abstract_kwargs: Optional[Mapping] = None
    spec: Optional[str] = None
    labels: Optional[Mapping] = None
    semantics: Optional[str] = None
    x0: Any = None
    inflation: Optional[float] = None
    horizon: int = 10
    target: Optional[float] = None
    cache: StageCache = field(default_factory=StageCache, compare=False, repr=False)

    def __post_init__(self):
        from stochabs_nb.core import coerce as co

        sys_ = self.system
        if sys_ is None:
            raise co.InputError("system: Problem needs a system (a LinearSystem or NonlinearSystem), got None.")
        if isinstance(sys_, (str, bytes, int, float, complex, np.ndarray)) or not all(
            hasattr(sys_, a) for a in ("n", "m", "D")
        ):
            raise co.InputError(
                f"system must be a LinearSystem or NonlinearSystem (with n, m and D), got {type(sys_).__name__}."
            )
        if self.tau is None:
            raise co.InputError("tau: Problem needs a sampling time tau (> 0), e.g. tau=0.1.")
        num = {
            "tau": co.real("tau", self.tau, positive=True, hint="tau is the sampling time (> 0)."),
            "epsilon": co.real(
                "epsilon", self.epsilon, positive=True, allow_none=True, hint="epsilon is the wanted precision."
            ),
            "eta": co.real("eta", self.eta, positive=True, allow_none=True, hint="eta is the state quantisation."),
            "mu": co.real("mu", self.mu, nonnegative=True, allow_none=True, hint="mu is the input quantisation."),
            "q": co.integer("q", self.q, low=1, allow_none=True, hint="q is the moment order (e.g. 2)."),
            "inflation": co.real(
                "inflation", self.inflation, positive=True, allow_none=True, hint="The inflation radius (> 0)."
            ),
            "horizon": co.integer("horizon", self.horizon, low=1, hint="A positive number of sampling steps N."),
            "target": co.real(
                "target", self.target, low=0.0, high=1.0, allow_none=True, hint="A probability in (0, 1)."
            ),
        }
        if num["target"] is not None and not 0.0 < num["target"] < 1.0:
            raise co.InputError(f"target must be a probability in (0, 1), got {num['target']:g}.")
        for name, value in num.items():
            object.__setattr__(self, name, value)
        for name, optional in (
            ("theorem", False),
            ("convention", False),
            ("norm", False),
            ("h_method", True),
            ("spec", True),
            ("semantics", True),
        ):
            v = getattr(self, name)
            if not (isinstance(v, str) or (optional and v is None)):
                raise co.InputError(
                    f"{name} must be a string{' or None' if optional else ''}, got {type(v).__name__} ({v!r:.60})."
                )
        co.choice("successors", self.successors, ("nearest", "all"))
        if self.finite_inputs is not None:
            object.__setattr__(self, "finite_inputs", co.boolean("finite_inputs", self.finite_inputs))
        for name in ("certify_kwargs", "abstract_kwargs", "labels"):
            v = getattr(self, name)
            if v is not None and not isinstance(v, Mapping):
                raise co.InputError(f"{name} must be a mapping (a dict) or None, got {type(v).__name__}.")
            if v is not None and not all(isinstance(k, str) for k in v):
                raise co.InputError(f"{name} must have string keys (names), got {sorted(map(repr, v))[:5]}.")
        for name in ("certify_kwargs", "abstract_kwargs"):
            object.__setattr__(self, name, MappingProxyType(dict(getattr(self, name) or {})))
        if self.labels is not None:
            object.__setattr__(self, "labels", MappingProxyType(dict(self.labels)))
        if self.x0 is not None:
            x0 = _x0(self.x0, sys_)
            x0.setflags(write=False)
            object.__setattr__(self, "x0", x0)
        if not isinstance(self.cache, StageCache):
            raise co.InputError(
                f"cache must be a StageCache (shared by with_ copies), got {type(self.cache).__name__}."
            )

    # -- copies
    def with_(self, **changes) -> "Problem":
        """A copy with some inputs replaced, sharing this problem's cache.

        Parameters
        ----------
        **changes
            Field names of :class:`Problem` and their new values.

        Returns
        -------
        Problem
            The new problem (stages whose inputs did not change come from the shared cache).
        """
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ValueError(f"Problem has no field(s) {', '.join(sorted(unknown))}.")
        changes.setdefault("cache", self.cache)
        return replace(self, **changes)

    # -- the cache
    def _cached(self, stage: str, key: str, compute):
        k = (stage, key)
        if k not in self.cache:
            self.cache[k] = compute()
            self.cache.computed[stage] = self.cache.computed.get(stage, 0) + 1
        return self.cache[k]

    @property
    def q_order(self) -> int:
        """The moment order used: ``q``, else the given certificate's, else 2."""
        if self.q is not None:
            return int(self.q)
        return int(self.cert.q) if self.cert is not None else 2

    # -- fingerprints of each stage's inputs
    def _key_certificate(self) -> str:
        if self.cert is not None:
            return fingerprint("given", self.cert, self.q_order)
        return fingerprint("certify", self.system, self.q_order, dict(self.certify_kwargs))

    def _key_design(self) -> str:
        return fingerprint(
            self._key_certificate(),
            self.system,
            self.tau,
            self.epsilon,
            self._design_mu(),
            self.theorem,
            self.h_method,
            self.convention,
            self.finite_inputs,
            self.eta,
            self.norm,
            self.successors,
        )

    def _grid(self) -> tuple:
        """``(tau, eta, mu)`` of the symbolic model."""
        if self.epsilon is None:
            if self.eta is None:
                raise ValueError("Problem: give epsilon (a design chooses eta) or eta (the grid) to build a model.")
            return float(self.tau), float(self.eta), self.mu
        d = self.design()
        if not d.feasible:
            raise ValueError(f"The design is infeasible; nothing to build. {d.message}")
        return float(d.tau), float(d.eta), (d.mu if self.mu is None else self.mu)

    def _key_model(self) -> str:
        tau, eta, mu = self._grid()
        kw = {k: v for k, v in self.abstract_kwargs.items() if k != "progress"}
        return fingerprint(self.system, tau, eta, mu, self.successors, kw)

    def _key_controller(self) -> str:
        return fingerprint(self._key_model(), self.spec, dict(self.labels or {}), self.semantics)

    def _design_mu(self) -> float:
        return 0.0 if self.mu is None else float(self.mu)

    # -- the stages
    def certificate(self):
        """The certificate of delta-ISS-M_q (the given one, or :func:`~stochabs_nb.analysis.certificates.certify`).

        Returns
        -------
        Certificate
            Cached by system, ``q`` and ``certify_kwargs``.
        """
        if self.cert is not None:
            return self._cached("certificate", self._key_certificate(), lambda: self.cert)
        from stochabs_nb.analysis.certificates import certify

        return self._cached(
            "certificate", self._key_certificate(), lambda: certify(self.system, self.q_order, **self.certify_kwargs)
        )

    def design(self):
        """The admissible quantisation (:func:`stochabs_nb.analysis.design.design`).

        Returns
        -------
        Design
            Cached by certificate, system, ``tau, epsilon, mu, theorem, h_method, convention, finite_inputs, eta,
            norm, successors``.

        Raises
        ------
        ValueError
            Without ``epsilon``, or as :func:`~stochabs_nb.analysis.design.design` for a setting it rejects.
        """
        if self.epsilon is None:
            raise ValueError("Problem: the design needs a precision epsilon.")
        from stochabs_nb.analysis.design import design

        return self._cached(
            "design",
            self._key_design(),
            lambda: design(
                self.system,
                self.certificate(),
                self.tau,
                self.epsilon,
                mu=self._design_mu(),
                theorem=self.theorem,
                h_method=self.h_method,
                convention=self.convention,
                finite_inputs=self.finite_inputs,
                eta=self.eta,
                norm=self.norm,
                successors=self.successors,
            ),
        )

    def model(self):
        """The symbolic model ``S_q(Sigma)`` (:func:`stochabs_nb.abstraction.abstract`).

        Returns
        -------
        SymbolicModel
            Cached by system, ``(tau, eta, mu)`` of the grid, ``successors`` and ``abstract_kwargs``: a change of
            the specification, the labels, the inflation or the horizon does not rebuild it.
        """
        from stochabs_nb.abstraction import abstract

        tau, eta, mu = self._grid()
        return self._cached(
            "model",
            self._key_model(),
            lambda: abstract(self.system, tau, eta, mu, successors=self.successors, **self.abstract_kwargs),
        )

    def controller(self, progress=None):
        """The controller enforcing ``spec`` (:func:`stochabs_nb.synthesis.synthesize`).

        Parameters
        ----------
        progress : None, True or callable, optional
            As :func:`~stochabs_nb.synthesis.synthesize` (a callable gets each stage's name); not part of the
            cache key, and unused when the controller comes from the cache.

        Returns
        -------
        Controller
            Cached by the model's fingerprint, ``spec``, ``labels`` and ``semantics``.

        Raises
        ------
        ValueError
            Without a specification, or as :func:`~stochabs_nb.synthesis.synthesize`.
        """
        if not self.spec:
            raise ValueError("Problem: no specification given (spec= and labels=).")
        from stochabs_nb.synthesis import synthesize

        kw = {} if self.semantics is None else {"semantics": self.semantics}
        if progress is not None:
            kw["progress"] = progress
        return self._cached(
            "controller",
            self._key_controller(),
            lambda: synthesize(self.model(), self.spec, dict(self.labels or {}), system=self.system, **kw),
        )

    def simulate(
        self,
        n_paths: int = 20,
        horizon: Optional[int] = None,
        *,
        x0=None,
        seed: Optional[int] = 0,
        refinement: str = "abstract-run",
        **kwargs,
    ):
        """Closed-loop realisations under the controller (:func:`stochabs_nb.simulation.simulate`).

        Parameters
        ----------
        n_paths : int
            Number of realisations.
        horizon : int, optional
            Sampling steps (default: the problem's ``horizon``).
        x0 : array_like, optional
            Initial state (default: the problem's ``x0``).
        seed : int, optional
            Seed of the noise.
        refinement : str
            How the symbolic controller is refined.
        **kwargs
            Further keywords of :func:`~stochabs_nb.simulation.simulate`.

        Returns
        -------
        Simulation
            Cached by the controller's fingerprint and these arguments.
        """
        from stochabs_nb.core import coerce as co
        from stochabs_nb.simulation import simulate

        x0 = self.x0 if x0 is None else _x0(x0, self.system)
        if x0 is None:
            raise co.InputError("x0: Problem: the simulation needs an initial state x0.")
        n_paths = co.integer("n_paths", n_paths, low=1, hint="The number of realisations (a positive integer).")
        horizon = co.integer(
            "horizon", self.horizon if horizon is None else horizon, low=1, hint="A positive number of sampling steps."
        )
        seed = co.integer("seed", seed, low=0, high=2**64 - 1, allow_none=True, hint="An integer in [0, 2**64).")
        if not isinstance(refinement, str):
            raise co.InputError(f"refinement must be a string ('abstract-run' or 'feedback'), got {refinement!r:.60}.")
        import inspect

        known = set(inspect.signature(simulate).parameters) - {"system", "controller", "x0", "n_paths", "horizon"}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise co.InputError(
                f"Problem.simulate: unknown keyword(s) {', '.join(unknown)}; simulate() accepts "
                f"{', '.join(sorted(known - {'refinement', 'seed'}))}."
            )
        key = fingerprint(self._key_controller(), np.asarray(x0, float), n_paths, horizon, seed, refinement, kwargs)
        return self._cached(
            "simulation",
            key,
            lambda: simulate(
                self.system,
                self.controller(),
                np.asarray(x0, float),
                n_paths,
                horizon,
                refinement=refinement,
                seed=seed,
                **kwargs,
            ),
        )

    def guarantees(self, inflation: Optional[float] = None) -> list:
        """Probabilistic guarantees of the formula inflated by ``inflation`` (:func:`inflated_guarantees`).

        Parameters
        ----------
        inflation : float, optional
            Radius ``epsilon'`` (default: the problem's ``inflation``, else ``2 * epsilon``).

        Returns
        -------
        list of dict
            The rows of :func:`inflated_guarantees` for the design; cached by the design's fingerprint, the
            radius, ``horizon``, ``convention``, ``target``, ``spec`` and ``labels``.
        """
        from stochabs_nb.core import coerce as co

        inflation = co.real("inflation", inflation, positive=True, allow_none=True, hint="The inflation radius (> 0).")
        d = self.design()
        r = inflation if inflation is not None else self.inflation
        r = float(r) if r is not None else 2.0 * float(d.epsilon)
        key = fingerprint(
            self._key_design(), r, int(self.horizon), self.convention, self.target, self.spec, dict(self.labels or {})
        )
        return self._cached(
            "guarantees",
            key,
            lambda: inflated_guarantees(
                self.system,
                self.certificate(),
                d,
                r,
                self.horizon,
                convention=self.convention,
                target=self.target,
                spec=self.spec,
                labels=self.labels,
            ),
        )
