"""The drift ``f(x, u)`` as an expression tree, evaluated over floats, intervals, Taylor series and mpmath.

A :class:`NonlinearSystem`'s drift is a plain Python function.  :func:`drift_expression` reads its source
(``ast``) into an expression over ``x[i]``, ``u[j]``, numeric constants and closed-over / global numeric
parameters, checks it against ``f`` at sample points, and the functions below enclose what the
certificates, Lipschitz constants and validated integration need.  Method and proofs: docs/enclosures.md.
The reader of the source and the evaluation of a tree are in :mod:`stochabs_nb.systems.expression_tree`
(:class:`UnsupportedDrift` among them; every name is re-exported here).

Supported drifts
----------------
``def f(x, u): ...`` (or a one-line ``lambda x, u: ...``; further arguments only with default values, read
as parameters) whose body is simple assignments (``a = ...``, ``a, b = x``, ``a, b = e1, e2``, ``a += e``)
and one final ``return`` of a vector of n components (``np.array([...])``, a list, a tuple, or a vector
expression such as ``A @ x + B @ u``; ``dtype=float`` allowed), built from: ``+ - * /``, ``**`` with a
constant exponent (integer powers exactly; a non-integer ``c`` as ``exp(c log b)``), unary ``-``,
``np.``/``math.`` ``sin cos tan tanh exp log sqrt arctan/atan abs/fabs square power``, ``abs``,
``min``/``max`` (builtin), ``np.minimum``, ``np.maximum``, ``x[i]``/``u[j]`` with constant indices, numeric
constants, ``np.pi``/``math.pi``/``np.e``, numeric parameters (closure variables, globals, defaults; also
1-D/2-D numeric arrays), and on vectors: elementwise operations and functions, constant indexing,
``M @ v``, ``v @ w``, ``np.dot``, ``np.sum``.
Anything else raises :class:`UnsupportedDrift` naming the construct.  A float literal (or parameter)
whose decimal form is not exactly a double is enclosed by the two neighbouring doubles, so the enclosures
hold both for the double the code computes with and for the decimal number written.

Public API
----------
* ``drift_expression(system_or_f, n=None, m=None, check=True) -> DriftExpression`` (raises UnsupportedDrift);
  ``diffusion_expression(sigma, n, p)`` likewise for a diffusion ``sigma(x) -> (n, p)`` (n*p components);
* ``DriftExpression(x, u, kind=None)`` / ``.evaluate(x, u, kind=None)`` -> list of n components; ``x``, ``u``
  are sequences of floats, :class:`~stochabs_nb.intervals.Interval`, :class:`~stochabs_nb.intervals.Taylor`
  or ``mpmath.mpf`` (``kind`` = "float" | "interval" | "mp" | "mp-decimal", auto-detected);
* ``enclose_drift(expr, xbox, ubox) -> Interval (..., n)`` -- boxes as Interval ``(..., n)``, ``(lo, hi)``
  or a :class:`~stochabs_nb.sets.Box`; vectorised over leading axes;
* ``enclose_jacobian(expr, xbox, ubox, subdivisions=None, max_boxes=4096, hull=True) -> JacobianBounds``
  (``.dfdx`` (n, n) and ``.dfdu`` (n, m) Intervals) by forward-mode AD (order-1 Taylor) over sub-boxes;
* ``taylor_coefficients(expr, xbox, ubox, order) -> list of Interval (..., n)``: the Taylor coefficients
  ``xi_k = xi^{(k)}(0)/k!`` of the solution of ``x' = f(x, u)`` (u constant) for every ``xi(0)`` in xbox;
* ``apriori_enclosure(expr, xbox, ubox, h) -> (Interval (..., n), ok mask)``: a box containing
  ``xi(t)`` for ``t in [0, h]`` (Picard test);
* ``taylor_step(expr, xbox, ubox, h, order=7) -> (Interval (..., n), ok mask)``: a rigorous enclosure of
  ``xi(h)`` (Taylor polynomial of degree ``order`` plus Lagrange remainder over the a-priori box);
* ``evaluate_taylor(expr, x_series, u)`` -- ``f`` on Taylor series (e.g. the stages of a Runge-Kutta map
  as series in the step size ``h``).
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from stochabs_nb.core import memory as _memory
from stochabs_nb.core.coerce import InputError, boolean, int_array, integer, real
from stochabs_nb.sets import intervals as iv
from stochabs_nb.sets.intervals import Interval, Taylor
from stochabs_nb.systems.expression_tree import (  # noqa: F401 - the private helpers too, for old imports
    _FUNCS,
    _MAX_PARAM_SIZE,
    _NONSMOOTH,
    _UNARY,
    UnsupportedDrift,
    _const_node,
    _evaluate_node,
    _is_zero_const,
    _kind_of,
    _known_functions,
    _Mat,
    _node_str,
    _Reader,
    _source_tree,
    _Vec,
)

__all__ = [
    "UnsupportedDrift",
    "DriftExpression",
    "JacobianBounds",
    "drift_expression",
    "diffusion_expression",
    "enclose_drift",
    "enclose_jacobian",
    "taylor_coefficients",
    "apriori_enclosure",
    "taylor_step",
    "evaluate_taylor",
    "as_boxes",
]


@dataclass(frozen=True, eq=False)
class DriftExpression:
    """The drift ``f(x, u)`` as an expression tree (from :func:`drift_expression`).

    Attributes
    ----------
    components : tuple
        One tree per component of ``f`` (nested tuples; ``str(expr)`` prints them).
    n, m : int
        State and input dimensions.
    name : str
        The drift's ``__qualname__``.
    nonsmooth : bool
        Whether ``abs``/``min``/``max`` occur (order-1 enclosures use Clarke hulls at kinks).

    References
    ----------
    Not from the paper: the toolkit's SymPy-free expression reader (the drift's Python source parsed with ``ast``
    into a tree of ``+ - * /``, powers and elementary functions, checked against ``f`` at seeded points;
    docs/enclosures.md).  The tree is the drift ``f`` of Definition 2.1 (``Def_control_sys``), evaluated
    over floats, outward-rounded intervals, Taylor series and mpmath numbers from one source.
    """

    components: tuple
    n: int
    m: int
    name: str = "f"
    nonsmooth: bool = False

    def evaluate(self, x, u, kind: str | None = None) -> list:
        """Evaluate the components at ``x`` (length n) and ``u`` (length m).

        Parameters
        ----------
        x, u : sequences
            Entries are floats/arrays, Intervals, Taylor series or mpmath numbers.
        kind : {"float", "interval", "mp", "mp-decimal"}, optional
            How constants enter (intervals enclose inexact decimal literals; "mp" uses the double's exact
            value, "mp-decimal" the decimal written).  Detected from the entries when omitted.

        Returns
        -------
        list
            The n components (same kind as the inputs).

        Raises
        ------
        InputError
            ``x`` or ``u`` is not a sequence of ``n`` / ``m`` entries, or ``kind`` is not one of the four.
        IntervalDomainError
            With interval entries, where the expression is undefined on the box (e.g. ``log`` of a box below 0).
        """
        for nm, v, k in (("x", x, self.n), ("u", u, self.m)):
            if isinstance(v, (str, bytes)) or not hasattr(v, "__len__") or not hasattr(v, "__getitem__"):
                raise InputError(f"{nm} must be a sequence of {k} entries, got {type(v).__name__}.")
        if len(x) != self.n or len(u) != self.m:
            raise InputError(f"evaluate needs len(x) = {self.n} and len(u) = {self.m}, got {len(x)} and {len(u)}.")
        kind = kind or _kind_of(list(x) + list(u))
        if not isinstance(kind, str) or kind not in ("float", "interval", "mp", "mp-decimal"):
            raise InputError(f"kind must be 'float', 'interval', 'mp' or 'mp-decimal', got {kind!r}.")
        memo: dict = {}
        return [_evaluate_node(c, x, u, kind, memo) for c in self.components]

    __call__ = evaluate

    def __str__(self) -> str:
        return "[" + ", ".join(_node_str(c) for c in self.components) + "]"


def drift_expression(
    system_or_f, n: int | None = None, m: int | None = None, check: bool = True, samples: int = 24, seed: int = 0
) -> DriftExpression:
    """Read the drift's source into a :class:`DriftExpression`.

    Parameters
    ----------
    system_or_f : NonlinearSystem or callable
        The system (its ``f_user``, ``n``, ``m``, ``D``, ``U`` are used) or a drift ``f(x, u)``.
    n, m : int, optional
        Dimensions (required for a bare callable).
    check : bool
        Compare the expression with ``f`` at seeded sample points (of D x U for a system, of
        ``[-1, 1]^(n+m)`` otherwise); a mismatch beyond 1e-9 (relative) raises.
    samples, seed : int
        Number of check points and their seed.

    Returns
    -------
    DriftExpression

    Raises
    ------
    UnsupportedDrift
        ``f`` is not a plain Python function, its source is unavailable, uses an unsupported construct (named in
        the message), is not finite at a check point, or disagrees with ``f`` (e.g. it reads mutable state).
    InputError
        ``n``/``m`` missing for a bare callable, ``f`` not callable, or ``n``, ``m``, ``check``, ``samples``,
        ``seed`` not valid (``n >= 1``, ``m >= 0``, ``1 <= samples <= 100000``, ``seed >= 0``).

    References
    ----------
    Not from the paper: the toolkit's SymPy-free expression reader (the drift's Python source parsed with ``ast``
    into a tree of ``+ - * /``, powers and elementary functions, checked against ``f`` at seeded points;
    docs/enclosures.md).  It reads the drift ``f`` of Definition 2.1 (``Def_control_sys``) for the interval
    enclosures of its Jacobian behind Equation (3.9) (``contraction``).
    """
    system = None
    if hasattr(system_or_f, "f_user"):
        system = system_or_f
        f, n, m = system.f_user, system.n, system.m
    else:
        f = system_or_f
        if n is None or m is None:
            raise InputError("drift_expression(f, n, m): give the state and input dimensions n, m for a bare function.")
    if not callable(f):
        raise InputError("The drift f must be a callable f(x, u).")
    n, m = integer("n", n, low=1), integer("m", m, low=0)
    check = boolean("check", check)
    samples = integer("samples", samples, low=1, high=100_000)
    seed = integer("seed", seed, low=0)
    f = inspect.unwrap(f)
    if not (inspect.isfunction(f)):
        raise UnsupportedDrift(f"The drift {f!r} is not a plain Python function (a compiled or builtin callable).")
    args, body, is_lambda = _source_tree(f)
    reader = _Reader(f, n, m)
    comps = reader.function(args, body, is_lambda)
    expr = DriftExpression(tuple(comps), n, m, getattr(f, "__qualname__", "f"), reader.nonsmooth)
    if check:
        _self_check(expr, f, system, samples, seed)
    return expr


def diffusion_expression(
    sigma, n: int, p: int, check: bool = True, samples: int = 24, seed: int = 0, D=None
) -> DriftExpression:
    """Read a diffusion ``sigma(x) -> (n, p)`` into an expression with ``n * p`` components (row by row).

    Parameters
    ----------
    sigma : callable
        ``sigma(x)`` returning ``np.array([[...], ...])`` of shape ``(n, p)`` (or a length-n vector for p = 1).
    n, p : int
    check : bool
        Compare with ``sigma`` at seeded points of ``D`` (a Box; ``[-1, 1]^n`` when None).
    samples, seed : int
    D : Box, optional

    Returns
    -------
    DriftExpression
        With ``m = 0``; component ``i * p + j`` is ``sigma_ij``.

    Raises
    ------
    UnsupportedDrift
        As :func:`drift_expression` (for ``sigma``).
    InputError
        ``sigma`` not callable, ``D`` not a Box (or None), or ``n``, ``p``, ``check``, ``samples``, ``seed`` not
        valid (``n >= 1``, ``p >= 0``, ``1 <= samples <= 100000``, ``seed >= 0``).

    References
    ----------
    Not from the paper: the toolkit's SymPy-free expression reader (the drift's Python source parsed with ``ast``
    into a tree of ``+ - * /``, powers and elementary functions, checked against ``f`` at seeded points;
    docs/enclosures.md).  It reads the diffusion ``sigma`` of Definition 2.1 (``Def_control_sys``), whose
    interval Jacobian gives the Lipschitz constant ``Z`` there (docs/enclosures.md).
    """
    if not callable(sigma):
        raise InputError(f"sigma must be a callable sigma(x), got {type(sigma).__name__}.")
    f = inspect.unwrap(sigma)
    if not inspect.isfunction(f):
        raise UnsupportedDrift(f"The diffusion {sigma!r} is not a plain Python function.")
    n, p = integer("n", n, low=1), integer("p", p, low=0)
    check = boolean("check", check)
    samples = integer("samples", samples, low=1, high=100_000)
    seed = integer("seed", seed, low=0)
    if D is not None and not hasattr(D, "sample"):
        raise InputError(f"D must be a Box (or None), got {type(D).__name__}.")
    args, body, is_lambda = _source_tree(f)
    reader = _Reader(f, n, 0)
    comps = reader.function(args, body, is_lambda, nargs=1, shape=(n, p))
    expr = DriftExpression(tuple(comps), n, 0, getattr(f, "__qualname__", "sigma"), reader.nonsmooth)
    if check:
        rng = np.random.default_rng(seed)
        X = D.sample(samples, rng) if D is not None else rng.uniform(-1, 1, (samples, n))
        for x in X:
            want = np.asarray(f(np.array(x)), dtype=float).reshape(-1)
            with np.errstate(all="ignore"):
                got = np.array([float(v) for v in expr.evaluate(list(x), [], kind="float")])
            if want.shape != got.shape or not np.allclose(got, want, rtol=1e-9, atol=1e-9 * (1 + np.abs(want).max())):
                raise UnsupportedDrift(
                    f"The expression read from the diffusion's source gives {got.tolist()} but sigma gives "
                    f"{want.tolist()} at x={x.tolist()}."
                )
    return expr


def _self_check(expr, f, system, samples, seed):
    rng = np.random.default_rng(seed)
    n, m = expr.n, expr.m
    if system is not None:
        X = np.concatenate([system.D.center[None], system.D.sample(samples, rng)])
        Uset = system.U
        if hasattr(Uset, "points"):
            P = np.asarray(Uset.points, dtype=float)
            Us = P[rng.integers(0, len(P), len(X))]
        elif m:
            Us = Uset.sample(len(X), rng)
        else:
            Us = np.zeros((len(X), 0))
    else:
        X = rng.uniform(-1, 1, (samples + 1, n))
        Us = rng.uniform(-1, 1, (samples + 1, m))
    for x, uu in zip(X, Us):
        try:
            want = np.asarray(f(np.array(x), np.array(uu)), dtype=float).reshape(-1)
            with np.errstate(all="ignore"):
                got = np.array([float(v) for v in expr.evaluate(list(x), list(uu), kind="float")])
        except Exception as exc:  # noqa: BLE001
            raise UnsupportedDrift(f"Evaluating the drift's expression at x={x.tolist()} failed: {exc!r}") from exc
        if not np.all(np.isfinite(want)):
            raise UnsupportedDrift(
                f"f is not finite at x={x.tolist()}, u={uu.tolist()} (f = {want.tolist()}): "
                "the drift "
                "must be defined on all of D x U for an enclosure over it."
            )
        if want.shape != got.shape or not np.allclose(got, want, rtol=1e-9, atol=1e-9 * (1 + np.abs(want).max())):
            raise UnsupportedDrift(
                f"The expression read from the drift's source gives {got.tolist()} but f gives {want.tolist()} at "
                f"x={x.tolist()}, u={uu.tolist()}: the drift depends on something the source does not show "
                "(mutable globals?). Its enclosures cannot be computed from the source."
            )


# ------------------------------------------------------------------------------------------------
# enclosures
# ------------------------------------------------------------------------------------------------
def as_boxes(box, dim: int, name: str = "box") -> Interval:
    """Boxes as an :class:`Interval` of shape ``(..., dim)``.

    Parameters
    ----------
    box : Interval, (lo, hi), Box, FiniteSet point array or None (only for dim = 0)
    dim : int
    name : str
        For messages.

    Returns
    -------
    Interval

    Raises
    ------
    InputError
        If ``dim`` is not a non-negative integer, ``box`` is None for ``dim > 0``, cannot be read as intervals,
        or its last axis is not ``dim`` long.

    References
    ----------
    Not from the paper: the one coercion of box arguments of this module (an :class:`Interval` of shape
    ``(..., dim)`` from the toolkit's set and interval types).
    """
    if not isinstance(name, str):
        name = str(name)
    dim = integer("dim", dim, low=0)
    if box is None and dim == 0:
        return Interval(np.zeros(0), np.zeros(0), check=False)
    if box is None:
        raise InputError(f"{name} must be a box of dimension {dim} (an Interval, a (lo, hi) pair or a Box), got None.")
    if hasattr(box, "lo") and hasattr(box, "hi") and not isinstance(box, Interval):
        box = Interval(box.lo, box.hi)
    elif isinstance(box, tuple) and len(box) == 2:
        box = Interval(box[0], box[1])
    else:
        box = iv.as_interval(box)
    if box.ndim == 0 or box.shape[-1] != dim:
        raise InputError(f"{name} must have last axis of length {dim}, got shape {box.shape}.")
    return box


def _expr(expr) -> None:
    if not isinstance(expr, DriftExpression):
        raise InputError(f"expr must be a DriftExpression (from drift_expression(system)), got {type(expr).__name__}.")


def _lead_shape(X: Interval, U: Interval) -> tuple:
    """The broadcast leading shape of state boxes ``(..., n)`` and input boxes ``(..., m)``."""
    try:
        return np.broadcast_shapes(X.shape[:-1], U.shape[:-1])
    except ValueError:
        raise InputError(f"xbox {X.shape} and ubox {U.shape} have leading axes that do not broadcast.") from None


def _split(box: Interval, dim: int):
    return [box[..., i] for i in range(dim)]


def enclose_drift(expr: DriftExpression, xbox, ubox=None) -> Interval:
    """Rigorous enclosure of ``f(X, U)`` for boxes ``X`` (``(..., n)``) and ``U`` (``(..., m)``).

    Parameters
    ----------
    expr : DriftExpression
    xbox, ubox : Interval, (lo, hi) or Box
        Leading axes broadcast (many boxes at once).

    Returns
    -------
    Interval
        Shape ``(..., n)``.

    Raises
    ------
    InputError
        ``expr`` is not a :class:`DriftExpression`, or the boxes have wrong shapes (last axis not ``n`` / ``m``,
        leading axes that do not broadcast).
    IntervalDomainError
        Where ``f`` is undefined on a box (e.g. ``log`` or ``sqrt`` of a box below 0).

    References
    ----------
    Not from the paper: the natural interval extension of the drift's expression (R. E. Moore, *Interval
    Analysis*), with outward rounding; it encloses ``f(X, U)``, the right-hand side of the noise-free ODE whose
    solution the transition relation of Equation (5.1) (``T2``) integrates.
    """
    _expr(expr)
    X, U = as_boxes(xbox, expr.n, "xbox"), as_boxes(ubox, expr.m, "ubox")
    shape = _lead_shape(X, U)
    out = expr.evaluate(_split(X, expr.n), _split(U, expr.m), kind="interval")
    return iv.stack([iv.as_interval(c).broadcast_to(shape) for c in out], axis=-1)


class JacobianBounds(NamedTuple):
    """Entrywise enclosures of ``df/dx`` (n, n) and ``df/du`` (n, m), and the number of sub-boxes used.

    Attributes
    ----------
    dfdx : Interval
        ``(n, n)`` enclosure of ``df/dx``.
    dfdu : Interval
        ``(n, m)`` enclosure of ``df/du``.
    n_boxes : int
        Sub-boxes of ``D x U`` the enclosure was computed on.

    References
    ----------
    Equation (3.9) (``contraction``): the contraction inequality of the Remark after Corollary 3.5 (``corollary``)
    is asked for every ``df/dx(z, u)``, hence at the vertices of ``dfdx``; ``dfdx`` and ``dfdu`` also bound the
    Lipschitz constants ``L_x``, ``L_u`` of Definition 2.1 (``Def_control_sys``) by the mean value theorem.
    """

    dfdx: Interval
    dfdu: Interval
    n_boxes: int


def _edges(lo, hi, s):
    e = lo + (hi - lo) * (np.arange(s + 1) / s)
    e[0], e[-1] = lo, hi
    return e


def enclose_jacobian(
    expr: DriftExpression, xbox, ubox=None, subdivisions=None, *, max_boxes: int = 4096, hull: bool = True
) -> JacobianBounds:
    """Rigorous entrywise enclosure of the Jacobians over a box ``X x U``, by interval forward-mode AD.

    ``X x U`` is cut into a grid of sub-boxes (adjacent sub-boxes share their float edges, so they cover
    it); on each, every variable is seeded as the order-1 series ``X_i + t e_i`` and the order-1 coefficient
    of each component encloses its partial derivative over the sub-box (Clarke hull at a possible kink of
    abs/min/max).  The hull over the sub-boxes is returned.

    Parameters
    ----------
    expr : DriftExpression
    xbox : Interval (n,), (lo, hi) or Box
        May be unbounded (``[-inf, inf]`` entries: those axes are not subdivided).
    ubox : Interval (m,), (lo, hi) or Box, optional (m = 0)
    subdivisions : int or sequence of n + m ints, optional
        Cuts per axis; by default as many as ``max_boxes`` allows, equally over the bounded axes of
        positive width.
    max_boxes : int
        Budget for the default subdivision (and the refusal limit for explicit ones: 10 x max_boxes).
    hull : bool
        Return the hull (True) or the per-sub-box enclosures (shape ``(N, n, n)``, ``(N, n, m)``).

    Returns
    -------
    JacobianBounds

    Raises
    ------
    InputError
        ``expr`` is not a :class:`DriftExpression`; bad boxes (wrong length, not one box each) or
        ``subdivisions``; ``max_boxes`` not a positive integer, ``hull`` not a bool; or more than
        ``10 * max_boxes`` sub-boxes (refused before allocating them).
    MemoryBudgetError
        The sub-boxes and their series do not fit the memory budget.
    IntervalDomainError
        Where ``f`` is undefined on a sub-box (e.g. ``log`` or ``sqrt`` of a box below 0).

    References
    ----------
    Equation (3.9) (``contraction``): ``certify`` imposes the contraction inequality (Remark after Corollary 3.5
    (``corollary``)) at the vertices of this enclosure of ``df/dx`` over ``D x U``; the Lipschitz constants
    ``L_x``, ``L_u`` of Definition 2.1 (``Def_control_sys``) follow from it.  The method (interval forward-mode
    automatic differentiation over sub-boxes, Clarke hulls at kinks) is not from the paper (docs/enclosures.md).
    """
    _expr(expr)
    n, m = expr.n, expr.m
    max_boxes = integer("max_boxes", max_boxes, low=1, hint="It is the number of sub-boxes of D x U.")
    hull = boolean("hull", hull)
    X, U = as_boxes(xbox, n, "xbox"), as_boxes(ubox, m, "ubox")
    if X.ndim != 1 or U.ndim != 1:
        raise InputError("enclose_jacobian takes one box xbox (n,) and one box ubox (m,); subdivision is done here.")
    lo = np.concatenate([X.lo, U.lo])
    hi = np.concatenate([X.hi, U.hi])
    d = n + m
    splittable = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
    if subdivisions is None:
        k = int(splittable.sum())
        per = max(1, int(math.floor(max_boxes ** (1.0 / k) + 1e-9))) if k else 1
        s = np.where(splittable, per, 1)
    else:
        sub = int_array("subdivisions", subdivisions, low=1, high=1 << 40, hint="Cuts per axis: positive integers.")
        if sub.ndim > 1 or sub.ndim == 1 and sub.size not in (1, d):
            raise InputError(
                f"subdivisions must be one integer or {d} of them (one per axis of x and u), got {sub.shape}."
            )
        s = np.broadcast_to(sub, (d,)).copy()
        s = np.where(splittable, s, 1)
    total = math.prod(int(v) for v in s)
    if total > 10 * max_boxes:
        raise InputError(
            f"{total} sub-boxes exceed 10 x max_boxes = {10 * max_boxes}; use fewer subdivisions "
            "(or a larger max_boxes)."
        )
    _memory.check(
        float(total) * 8 * (2 * d + 2 * n * d + 16 * (d + 1)),  # sub-box corners, the Jacobian, live series
        f"the interval Jacobian over {total} sub-boxes (max_boxes={max_boxes})",
        suggestion="Use a smaller max_boxes (or fewer subdivisions).",
    )
    grids = np.meshgrid(*[np.arange(int(si)) for si in s], indexing="ij")
    idx = [g.reshape(-1) for g in grids]
    blo = np.empty((total, d))
    bhi = np.empty((total, d))
    for a in range(d):
        e = _edges(lo[a], hi[a], int(s[a])) if splittable[a] else np.array([lo[a], hi[a]])
        blo[:, a] = e[idx[a]]
        bhi[:, a] = e[idx[a] + 1]
    eye = np.eye(d)
    series = []
    for a in range(d):
        val = Interval(blo[None, :, a], bhi[None, :, a], check=False)  # (1, N)
        seed = Interval(eye[:, a][:, None], eye[:, a][:, None], check=False)  # (d, 1)
        series.append(Taylor([val, seed]))
    out = expr.evaluate(series[:n], series[n:], kind="interval")
    J = iv.stack(
        [iv.as_interval(c.c[1] if isinstance(c, Taylor) else 0.0).broadcast_to((d, total)) for c in out], axis=0
    )  # (n, d, N)
    if hull:
        Jl, Jh = J.lo.min(axis=-1), J.hi.max(axis=-1)
        Jx = Interval(Jl[:, :n], Jh[:, :n], check=False)
        Ju = Interval(Jl[:, n:], Jh[:, n:], check=False)
    else:
        Jl, Jh = np.moveaxis(J.lo, -1, 0), np.moveaxis(J.hi, -1, 0)
        Jx = Interval(Jl[:, :, :n], Jh[:, :, :n], check=False)
        Ju = Interval(Jl[:, :, n:], Jh[:, :, n:], check=False)
    return JacobianBounds(Jx, Ju, total)


def evaluate_taylor(expr: DriftExpression, x_series: Sequence, u) -> list:
    """``f`` on Taylor series: ``x_series`` n :class:`~stochabs_nb.intervals.Taylor` (or constants), ``u``
    constants or series; returns the n component series (e.g. a Runge-Kutta stage as a series in h).

    Parameters
    ----------
    expr : DriftExpression
    x_series : sequence of n Taylor (or constants)
    u : sequence of m constants (Interval/float) or Taylor

    Returns
    -------
    list of Taylor

    Raises
    ------
    InputError
        ``expr`` is not a :class:`DriftExpression`, ``x_series`` / ``u`` are not sequences of ``n`` / ``m``
        entries, or an entry is neither a Taylor series nor a valid coefficient (an Interval, a real number, an
        mpmath real).
    ValueError
        Series of different orders are combined (a Taylor entry of lower order than another).
    IntervalDomainError
        With interval coefficients, where ``f`` is undefined on the coefficient boxes.

    References
    ----------
    Not from the paper: Taylor-mode automatic differentiation (A. Griewank and A. Walther, *Evaluating
    Derivatives*, ch. 13) of the drift's expression tree, e.g. for the stages of a Runge-Kutta map as series in
    the step.

    Examples
    --------
    The second Runge-Kutta stage ``k2 = f(x0 + h k1, u)`` as a series in the step ``h`` (pendulum):

    >>> from stochabs_nb.cases import pendulum
    >>> from stochabs_nb.intervals import Interval, Taylor
    >>> expr = drift_expression(pendulum().system)
    >>> h = Taylor.variable(Interval(0.0), 2)                     # the step, around h = 0
    >>> xs = [Taylor.constant(Interval(v), 2) for v in (0.3, 0.2)]
    >>> k1 = evaluate_taylor(expr, xs, [Interval(0.5)])           # f(x0, u): constant in h
    >>> k2 = evaluate_taylor(expr, [x + h * k for x, k in zip(xs, k1)], [Interval(0.5)])
    >>> float(k2[1].c[1].mid())  # d/dh f_2(x0 + h k1, u) at h = 0
    6.673512...

    ``k2[i].c[j]`` encloses ``(1/j!) d^j/dh^j k2_i`` at ``h = 0`` (for every point of the input boxes). For a
    bound over ``h in [0, H]`` seed ``h`` around an interval centre or use the coefficient on a box of
    states (Taylor's theorem needs the next coefficient over the whole step, as in :func:`taylor_step`).
    """
    _expr(expr)
    for nm, v, k in (("x_series", x_series, expr.n), ("u", u, expr.m)):
        if isinstance(v, (str, bytes)) or not hasattr(v, "__len__") or not hasattr(v, "__getitem__"):
            raise InputError(f"{nm} must be a sequence of {k} entries, got {type(v).__name__}.")
    order = max((s.order for s in list(x_series) + list(u) if isinstance(s, Taylor)), default=0)
    xs = [s if isinstance(s, Taylor) else Taylor.constant(s, order) for s in x_series]
    out = expr.evaluate(xs, list(u))
    return [c if isinstance(c, Taylor) else Taylor.constant(c, order) for c in out]


def taylor_coefficients(expr: DriftExpression, xbox, ubox=None, order: int = 5) -> list:
    """Enclosures of the Taylor coefficients ``xi_k = xi^{(k)}(0)/k!`` of the solution of ``x' = f(x, u)``.

    Picard/Taylor recurrence in interval Taylor arithmetic: ``xi_0 = X`` and
    ``xi_{k+1} = (f(xi))_k / (k+1)`` (the k-th coefficient of ``f`` along the series depends only on
    ``xi_0 .. xi_k``), with ``u`` held constant.  Each coefficient encloses its value for every initial
    state in ``xbox`` and input in ``ubox``.

    Parameters
    ----------
    expr : DriftExpression
    xbox : Interval (..., n), (lo, hi) or Box
        Initial states (a degenerate box for a point).
    ubox : Interval (..., m), (lo, hi) or Box, optional
    order : int
        Highest coefficient (0..12).

    Returns
    -------
    list of Interval
        ``order + 1`` arrays of shape ``(..., n)``.

    Raises
    ------
    InputError
        ``order`` not an integer in ``0..12``, ``expr`` not a :class:`DriftExpression`, or bad boxes (last axis not
        ``n`` / ``m``, leading axes that do not broadcast).
    IntervalDomainError
        Where ``f`` is undefined along the series (e.g. ``log`` of a box below 0).

    References
    ----------
    Equation (5.1) (``T2``): the transition relation of the symbolic model integrates the noise-free ODE
    ``x' = f(x, u)`` (``u`` constant) for ``tau``; this function encloses the Taylor coefficients of its
    solution.  The method (the Taylor recurrence of validated ODE integration, R. E. Moore, *Interval Analysis*)
    is not from the paper.
    """
    order = integer("order", order, low=0, high=12)
    _expr(expr)
    n, m = expr.n, expr.m
    X, U = as_boxes(xbox, n, "xbox"), as_boxes(ubox, m, "ubox")
    shape = _lead_shape(X, U)
    coeffs = [[X[..., i].broadcast_to(shape)] + [0.0] * order for i in range(n)]
    us = _split(U, m)
    for k in range(order):
        xs = [Taylor(c) for c in coeffs]
        F = expr.evaluate(xs, us, kind="interval")
        for i in range(n):
            fk = F[i].c[k] if isinstance(F[i], Taylor) else (F[i] if k == 0 else 0.0)
            coeffs[i][k + 1] = iv.as_interval(fk).broadcast_to(shape) / float(k + 1)
    return [iv.stack([coeffs[i][k] for i in range(n)], axis=-1) for k in range(order + 1)]


def apriori_enclosure(expr: DriftExpression, xbox, ubox, h: float, *, max_iter: int = 30):
    """A box ``B`` with ``xi(t) in B`` for all ``t in [0, h]`` and all ``xi(0)`` in xbox (Picard test).

    If ``X + [0, h] f(B, U)`` lies in ``B``, the Picard operator maps paths in ``B`` to paths in ``B``,
    so the solution exists on ``[0, h]`` and stays in ``B`` (docs/enclosures.md).  ``B`` starts as
    ``X + [0, h] f(X, U)`` and is inflated (10 % of its width plus a relative 1e-12) until the test holds.

    Parameters
    ----------
    expr : DriftExpression
    xbox, ubox : boxes (..., n) and (..., m)
    h : float
        Step (> 0).
    max_iter : int

    Returns
    -------
    B : Interval (..., n)
        ``[-inf, inf]`` where the test failed.
    ok : ndarray of bool (...)
        Where the test succeeded.

    Raises
    ------
    InputError
        ``h`` not a positive finite number, ``max_iter`` not an integer in ``1..10000``, ``expr`` not a
        :class:`DriftExpression`, or bad boxes (last axis not ``n`` / ``m``, leading axes that do not broadcast).

    References
    ----------
    Equation (5.1) (``T2``): the transition relation of the symbolic model integrates the noise-free ODE
    ``x' = f(x, u)`` (``u`` constant) for ``tau``; this function encloses its solution over the whole step.
    The method (the Picard a-priori test of validated ODE integration, docs/enclosures.md) is not from the
    paper.
    """
    h = real("h", h, positive=True, hint="h is the step length, a finite number > 0.")
    max_iter = integer("max_iter", max_iter, low=1, high=10_000)
    _expr(expr)
    n, m = expr.n, expr.m
    X, U = as_boxes(xbox, n, "xbox"), as_boxes(ubox, m, "ubox")
    shape = _lead_shape(X, U)
    X = X.broadcast_to(shape + (n,))
    T = Interval(0.0, h, check=False)

    def picard(B):
        try:
            with np.errstate(all="ignore"):
                return X + T * enclose_drift(expr, B, U)
        except iv.IntervalDomainError:
            return Interval(np.full(B.shape, -np.inf), np.full(B.shape, np.inf), check=False)

    B = picard(X)
    ok = np.zeros(shape, dtype=bool)
    Bok = Interval(np.full(X.shape, -np.inf), np.full(X.shape, np.inf), check=False)
    for _ in range(max_iter):
        w = B.width()
        pad = 0.1 * w + 1e-12 * np.maximum(1.0, B.mag()) + 1e-300
        Bt = Interval(B.lo - pad, B.hi + pad, check=False)
        P = picard(Bt)
        inside = np.all((P.lo >= Bt.lo) & (P.hi <= Bt.hi) & P.is_finite(), axis=-1)
        new = inside & ~ok
        if np.any(new):
            Bok = Interval(np.where(new[..., None], P.lo, Bok.lo), np.where(new[..., None], P.hi, Bok.hi), check=False)
            ok = ok | new
        if np.all(ok):
            break
        B = Interval(
            np.where(ok[..., None], B.lo, iv.hull(P, Bt).lo),
            np.where(ok[..., None], B.hi, iv.hull(P, Bt).hi),
            check=False,
        )
    return Bok, ok


def taylor_step(expr: DriftExpression, xbox, ubox, h: float, order: int = 7):
    """Rigorous enclosure of ``xi(h)`` for all ``xi(0)`` in xbox (Taylor polynomial + Lagrange remainder).

    ``xi(h) in sum_{k<=K} xi_k(X) h^k + xi_{K+1}(B) h^{K+1}`` with ``B`` from :func:`apriori_enclosure`
    (the (K+1)-th derivative along the path is (K+1)! times the (K+1)-th coefficient at the point
    ``xi(s)``, which lies in ``B``).  For a point initial state the width is about
    ``2 |xi_{K+1}(B)| h^{K+1}``; boxes of initial states suffer the usual wrapping effect.

    Parameters
    ----------
    expr : DriftExpression
    xbox, ubox : boxes (..., n), (..., m)
    h : float
    order : int
        Degree ``K`` of the Taylor polynomial (0..11).

    Returns
    -------
    Y : Interval (..., n)
        ``[-inf, inf]`` where the a-priori test failed.
    ok : ndarray of bool (...)

    Raises
    ------
    InputError
        ``h`` not a positive finite number, ``order`` not an integer in ``0..11``, ``expr`` not a
        :class:`DriftExpression`, or bad boxes.
    IntervalDomainError
        Where ``f`` is undefined along the Taylor series of the initial boxes (e.g. ``log`` of a box below 0).

    References
    ----------
    Equation (5.1) (``T2``): the transition relation of the symbolic model integrates the noise-free ODE
    ``x' = f(x, u)`` (``u`` constant) for ``tau``; this function encloses its solution at ``h`` for every
    initial state in ``xbox``.  The method (Taylor polynomial plus Lagrange remainder over an a-priori box,
    R. E. Moore, *Interval Analysis*) is not from the paper.
    """
    order = integer("order", order, low=0, high=11)
    B, ok = apriori_enclosure(expr, xbox, ubox, h)
    cX = taylor_coefficients(expr, xbox, ubox, order)
    Bf = Interval(np.where(np.isfinite(B.lo), B.lo, 0.0), np.where(np.isfinite(B.hi), B.hi, 0.0), check=False)
    with np.errstate(all="ignore"):
        cB = taylor_coefficients(expr, Bf, ubox, order + 1)[order + 1]
    H = Interval(h, h, check=False)
    acc = cB
    for k in range(order, -1, -1):  # Horner in the point h
        acc = acc * H + cX[k]
    acc = Interval(np.where(ok[..., None], acc.lo, -np.inf), np.where(ok[..., None], acc.hi, np.inf), check=False)
    return acc, ok
