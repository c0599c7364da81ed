"""Vectorised interval arithmetic with outward rounding, and Taylor-mode arithmetic over it.

Why this and not an interval library
------------------------------------
The enclosures of this package (Jacobian over ``D x U``, Lipschitz constants, validated Taylor steps of
the drift's ODE) evaluate one small expression over *thousands* of sub-boxes at once.  An
:class:`Interval` here is a pair of NumPy arrays ``(lo, hi)`` of any shape, so one Python-level operation
encloses the result for every box; ``mpmath.iv`` or python-flint's ``arb`` handle one scalar interval per
Python call, which is 100-1000x slower at that size (and python-flint is not a dependency).  ``mpmath``
stays the *reference* in the tests (30-digit values must lie inside our intervals).

Rounding
--------
Every endpoint is computed in IEEE double precision (round to nearest) and then moved outward:

* ``+ - * /`` and ``sqrt`` are correctly rounded by IEEE 754, so one step of ``np.nextafter`` towards
  ``-inf`` (lower endpoints) / ``+inf`` (upper endpoints) makes the result contain the exact value;
* ``exp, log, sin, cos, tan, tanh, arctan`` are widened by :data:`TRANSCENDENTAL_ULPS` (8) steps of
  ``np.nextafter``.  **This assumes that NumPy's libm / SIMD implementations of these functions are
  accurate to within 8 ulps** (glibc documents < 2 ulps, NumPy's AVX-512 SVML kernels <= 4 ulps); the
  results are then clipped to the functions' true ranges (``|sin| <= 1``, ``exp >= 0``, ...).

Unbounded intervals are allowed (``[-inf, inf]`` is "any real number"): ``0 * [-inf, inf] = 0`` (the
zero is an exact point), ``sin`` and ``cos`` of an unbounded interval are ``[-1, 1]``; a lower endpoint is
never ``+inf`` and an upper endpoint never ``-inf`` (overflow is rounded outward to the largest double).

Domain rules: division by an interval that contains 0 gives the whole line ``[-inf, inf]``;
``sqrt`` and ``log`` drop the part of the argument below 0 (valid when the function being enclosed is
defined at every point of the box, as a drift must be) and raise :class:`IntervalDomainError` when the
whole argument is negative; ``tan`` of an interval that may contain a pole gives the whole line.

Taylor mode
-----------
:class:`Taylor` is a truncated series ``sum_{k=0}^{K} c_k t^k`` whose coefficients are Intervals (or
floats, or ``mpmath.mpf``: the same recurrences serve a 30-digit reference), with ``+ - * /``, integer
and real powers, ``sqrt, exp, log, sin, cos, tan, tanh, arctan, abs, minimum, maximum`` by the standard
recurrences (Griewank & Walther, *Evaluating Derivatives*, ch. 13; Moore, *Interval Analysis*).  With
interval coefficients ``c_k`` encloses ``(1/k!) d^k/dt^k g(t)`` at ``t = 0`` for every point of the
coefficient boxes.  ``abs``, ``minimum`` and ``maximum`` have no derivative at their kink: where the kink
may lie in the box, order-1 coefficients are the Clarke hull (``hull(a_1, b_1)``; this keeps the mean
value inclusion ``g(x) - g(y) in hull(J) (x - y)``) and higher coefficients are the whole line.

Public API
----------
``Interval(lo, hi=None)`` -- arrays of boxes; ``.lo .hi .shape .width() .mid() .mag() .mig() .contains(x)
.is_finite() [index]``, operators ``+ - * / **int`` with numbers, arrays and Intervals.
Functions: :func:`sqrt`, :func:`exp`, :func:`log`, :func:`sin`, :func:`cos`, :func:`tan`, :func:`tanh`,
:func:`arctan`, :func:`iabs`, :func:`minimum`, :func:`maximum`, :func:`pow_int`, :func:`hull`,
:func:`intersection`, :func:`width`, :func:`midpoint`, :func:`stack`.
``Taylor(coeffs)``; ``Taylor.variable(value, order, slope=1.0)``, ``Taylor.constant(value, order)``;
``.c`` (list of coefficients) ``.order``, operators, and the functions above via :func:`apply`.
"""

from __future__ import annotations

import math
import numbers
from typing import Sequence

import numpy as np

from stochabs_nb.core.coerce import InputError, integer, real, real_array

__all__ = [
    "Interval",
    "Taylor",
    "IntervalDomainError",
    "TRANSCENDENTAL_ULPS",
    "sqrt",
    "exp",
    "log",
    "sin",
    "cos",
    "tan",
    "tanh",
    "arctan",
    "iabs",
    "minimum",
    "maximum",
    "pow_int",
    "pow_real",
    "hull",
    "intersection",
    "width",
    "midpoint",
    "stack",
    "apply",
    "as_interval",
]

#: outward widening (in ulps) applied to the transcendental functions (see the module docstring)
TRANSCENDENTAL_ULPS = 8

_INF = np.inf
_TWO_PI = 2.0 * math.pi
_BIG_TRIG = 2.0**40  # beyond this |x| the trigonometric ranges are not resolved: [-1, 1]


class IntervalDomainError(ValueError):
    """An interval operation left its domain (e.g. ``sqrt`` of an interval below 0).

    Parameters
    ----------
    message : str
        Which operation left its domain, and where.
    """


def _dn(x, k: int = 1):
    for _ in range(k):
        x = np.nextafter(x, -_INF)
    return x


def _up(x, k: int = 1):
    for _ in range(k):
        x = np.nextafter(x, _INF)
    return x


class Interval:
    """Arrays of closed intervals ``[lo, hi]`` (elementwise), with outward-rounded arithmetic.

    Parameters
    ----------
    lo, hi : array_like
        Endpoints (broadcast together); ``hi`` defaults to ``lo`` (point intervals).  Floats are taken
        as the exact reals they represent.
    check : bool
        Validate ``lo <= hi``, no NaN, ``lo < inf`` and ``hi > -inf`` (internal results skip it).

    Raises
    ------
    InputError
        If ``lo`` and ``hi`` do not broadcast, or (with ``check``, the default) an endpoint is not real (a string,
        complex, None) or is NaN, ``lo > hi`` somewhere, ``lo = +inf`` or ``hi = -inf``.

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966; IEEE 754
    round-to-nearest endpoints moved outward with ``np.nextafter``, see the module docstring).  The toolkit uses it for
    the enclosures of the drift and its Jacobian over ``D x U`` behind the contraction condition Equation (3.9)
    (``contraction``) and the Lipschitz constants of Definition 2.1 (``Def_control_sys``).
    """

    __slots__ = ("lo", "hi")
    __array_ufunc__ = None  # make NumPy scalars/arrays defer to our operators
    __array_priority__ = 1000

    def __init__(self, lo, hi=None, check: bool = True):
        if check:
            lo = _endpoint("lo", lo)
            hi = lo if hi is None else _endpoint("hi", hi)
        else:
            lo = np.asarray(lo, dtype=float)
            hi = lo if hi is None else np.asarray(hi, dtype=float)
        if lo.shape != hi.shape:
            try:
                lo, hi = np.broadcast_arrays(lo, hi)
            except ValueError:
                raise InputError(f"Interval: lo and hi have shapes {lo.shape} and {hi.shape} that do not broadcast.")
        if check:
            if np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
                raise InputError("Interval endpoints lo, hi must not be NaN.")
            if np.any(lo > hi):
                raise InputError("Interval needs lo <= hi everywhere (an empty interval is not an Interval).")
            if np.any(lo == _INF) or np.any(hi == -_INF):
                raise InputError("Interval: a lower endpoint lo cannot be +inf nor an upper endpoint hi -inf.")
        self.lo = lo
        self.hi = hi

    # -- structure ----------------------------------------------------------------------------
    @property
    def shape(self):
        """Shape of the interval array."""
        return self.lo.shape

    @property
    def ndim(self):
        """Number of dimensions of the interval array."""
        return self.lo.ndim

    def __getitem__(self, idx) -> "Interval":
        return Interval(self.lo[idx], self.hi[idx], check=False)

    def __len__(self):
        return len(self.lo)

    def reshape(self, *shape) -> "Interval":
        """The interval array reshaped (as ``np.reshape``).

        Parameters
        ----------
        *shape : int or tuple of int

        Returns
        -------
        Interval
        """
        return Interval(self.lo.reshape(*shape), self.hi.reshape(*shape), check=False)

    def broadcast_to(self, shape) -> "Interval":
        """The interval array broadcast to ``shape`` (as ``np.broadcast_to``).

        Parameters
        ----------
        shape : tuple of int

        Returns
        -------
        Interval
        """
        return Interval(np.broadcast_to(self.lo, shape), np.broadcast_to(self.hi, shape), check=False)

    def width(self) -> np.ndarray:
        """``hi - lo`` (rounded up).

        Returns
        -------
        ndarray
        """
        return _up(self.hi - self.lo)

    def mid(self) -> np.ndarray:
        """Midpoint (a float inside the interval; 0 for ``[-inf, inf]``).

        Returns
        -------
        ndarray
        """
        m = 0.5 * self.lo + 0.5 * self.hi
        m = np.where(
            np.isfinite(m), m, np.where(np.isfinite(self.lo), self.lo, np.where(np.isfinite(self.hi), self.hi, 0.0))
        )
        return np.clip(m, self.lo, self.hi)

    def mag(self) -> np.ndarray:
        """``max |x|`` over the interval.

        Returns
        -------
        ndarray
        """
        return np.maximum(np.abs(self.lo), np.abs(self.hi))

    def mig(self) -> np.ndarray:
        """``min |x|`` over the interval.

        Returns
        -------
        ndarray
        """
        return np.where((self.lo <= 0) & (self.hi >= 0), 0.0, np.minimum(np.abs(self.lo), np.abs(self.hi)))

    def contains(self, x) -> np.ndarray:
        """Elementwise ``lo <= x <= hi``.

        Parameters
        ----------
        x : array_like

        Returns
        -------
        bool ndarray
        """
        x = _endpoint("x", x)
        return (self.lo <= x) & (x <= self.hi)

    def contains_zero(self) -> np.ndarray:
        """Elementwise ``lo <= 0 <= hi``.

        Returns
        -------
        bool ndarray
        """
        return (self.lo <= 0.0) & (self.hi >= 0.0)

    def is_finite(self) -> np.ndarray:
        """Elementwise: both ends finite.

        Returns
        -------
        bool ndarray
        """
        return np.isfinite(self.lo) & np.isfinite(self.hi)

    def __repr__(self) -> str:
        if self.lo.ndim == 0:
            return f"Interval([{self.lo!r}, {self.hi!r}])"
        return f"Interval(shape={self.shape}, lo={self.lo!r}, hi={self.hi!r})"

    # -- arithmetic ---------------------------------------------------------------------------
    def __pos__(self):
        return self

    def __neg__(self):
        return Interval(-self.hi, -self.lo, check=False)

    def __add__(self, other):
        o = _coerce(other)
        if o is None:
            return NotImplemented
        with np.errstate(over="ignore", invalid="ignore"):
            lo, hi = _dn(self.lo + o.lo), _up(self.hi + o.hi)
        for z, other in ((o, self), (self, o)):  # adding an exact zero is exact
            zero = (z.lo == 0.0) & (z.hi == 0.0)
            if np.any(zero):
                lo = np.where(zero, other.lo, lo)
                hi = np.where(zero, other.hi, hi)
        return Interval(lo, hi, check=False)

    __radd__ = __add__

    def __sub__(self, other):
        o = _coerce(other)
        if o is None:
            return NotImplemented
        with np.errstate(over="ignore", invalid="ignore"):
            return Interval(_dn(self.lo - o.hi), _up(self.hi - o.lo), check=False)

    def __rsub__(self, other):
        o = _coerce(other)
        if o is None:
            return NotImplemented
        return o - self

    def __mul__(self, other):
        o = _coerce(other)
        if o is None:
            return NotImplemented
        return _mul(self, o)

    __rmul__ = __mul__

    def __truediv__(self, other):
        o = _coerce(other)
        if o is None:
            return NotImplemented
        return _div(self, o)

    def __rtruediv__(self, other):
        o = _coerce(other)
        if o is None:
            return NotImplemented
        return _div(o, self)

    def __pow__(self, k):
        if isinstance(k, (int, np.integer)) or (isinstance(k, float) and float(k).is_integer()):
            return pow_int(self, int(k))
        if isinstance(k, (float, np.floating)):
            return pow_real(self, float(k))
        return NotImplemented


def _endpoint(name: str, v) -> np.ndarray:
    """An endpoint array: float arrays as they are, anything else through the coercion layer (no complex,
    strings or None; +-inf allowed)."""
    if isinstance(v, np.ndarray) and v.dtype.kind == "f":
        return np.asarray(v, dtype=float)
    if isinstance(v, float):
        return np.asarray(v)
    return real_array(name, v, finite=False, allow_empty=True)


def _coerce(v):
    if isinstance(v, Interval):
        return v
    if isinstance(v, Taylor):
        return None
    if isinstance(v, (int, float, np.integer, np.floating, np.ndarray, list, tuple)) and not isinstance(v, bool):
        if isinstance(v, (float, np.floating)):
            a = np.asarray(v, dtype=float)
        elif isinstance(v, (int, np.integer)):
            try:
                a = np.asarray(float(v))
            except OverflowError:
                raise InputError(f"Cannot make an interval of {v}: the integer is beyond the float range.") from None
        else:
            a = _endpoint("value", v)
        if np.any(np.isnan(a)):
            raise InputError("Cannot make an interval of NaN.")
        return Interval(a, a, check=False)
    return None


def as_interval(v) -> Interval:
    """An :class:`Interval` from an Interval, a number/array (point intervals) or a pair ``(lo, hi)``.

    Parameters
    ----------
    v : Interval, float, array_like or tuple (lo, hi)

    Returns
    -------
    Interval

    Raises
    ------
    InputError
        If ``v`` cannot be read as intervals (a string, None, NaN, an integer beyond the float range, or a pair
        ``(lo, hi)`` that is not a valid :class:`Interval`).

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966; IEEE 754
    round-to-nearest endpoints moved outward with ``np.nextafter``, see the module docstring).  The toolkit uses it for
    the enclosures of the drift and its Jacobian over ``D x U`` behind the contraction condition Equation (3.9)
    (``contraction``) and the Lipschitz constants of Definition 2.1 (``Def_control_sys``).
    """
    if isinstance(v, Interval):
        return v
    if isinstance(v, tuple) and len(v) == 2:
        return Interval(v[0], v[1])
    o = _coerce(v)
    if o is None:
        raise InputError(f"Cannot read {type(v).__name__} as an interval: give an Interval, numbers or (lo, hi).")
    return o


def _prod_nan0(a, b):
    with np.errstate(invalid="ignore", over="ignore", under="ignore"):
        p = a * b
    return np.where(np.isnan(p), 0.0, p)  # 0 * inf: the 0 is an exact point


def _mul(a: Interval, b: Interval) -> Interval:
    p1 = _prod_nan0(a.lo, b.lo)
    p2 = _prod_nan0(a.lo, b.hi)
    p3 = _prod_nan0(a.hi, b.lo)
    p4 = _prod_nan0(a.hi, b.hi)
    lo = np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))
    hi = np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))
    lo, hi = _dn(lo), _up(hi)
    zero = ((a.lo == 0.0) & (a.hi == 0.0)) | ((b.lo == 0.0) & (b.hi == 0.0))
    if np.any(zero):  # an exact zero factor gives an exact zero (no rounding happened)
        lo, hi = np.where(zero, 0.0, lo), np.where(zero, 0.0, hi)
    return Interval(lo, hi, check=False)


def _div(a: Interval, b: Interval) -> Interval:
    zero = (b.lo <= 0.0) & (b.hi >= 0.0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        q1, q2, q3, q4 = a.lo / b.lo, a.lo / b.hi, a.hi / b.lo, a.hi / b.hi
        lo = np.minimum(np.minimum(q1, q2), np.minimum(q3, q4))
        hi = np.maximum(np.maximum(q1, q2), np.maximum(q3, q4))
        lo, hi = _dn(lo), _up(hi)
        bad = np.isnan(lo) | np.isnan(hi)
        if np.any(bad & ~zero):  # inf / inf: use a * (1 / b)
            rb = Interval(_dn(1.0 / b.hi), _up(1.0 / b.lo), check=False)
            alt = _mul(a, rb)
            lo = np.where(bad, alt.lo, lo)
            hi = np.where(bad, alt.hi, hi)
    lo = np.where(zero, -_INF, lo)
    hi = np.where(zero, _INF, hi)
    exact0 = (a.lo == 0.0) & (a.hi == 0.0) & ~zero  # 0 / b is exactly 0
    if np.any(exact0):
        lo, hi = np.where(exact0, 0.0, lo), np.where(exact0, 0.0, hi)
    return Interval(lo, hi, check=False)


def _pow_nonneg(a, k: int, up: bool):
    """``a**k`` for arrays ``a >= 0`` by binary powering with directed rounding."""
    step = _up if up else _dn
    r = np.ones_like(a)
    base = a
    first = True
    while k:
        if k & 1:
            r = base if first else step(_prod_nan0(r, base))
            first = False
        k >>= 1
        if k:
            base = step(_prod_nan0(base, base))
        if not up:
            base = np.maximum(base, 0.0)
            r = np.maximum(r, 0.0)
    return r


def pow_int(x: Interval, k: int) -> Interval:
    """``x**k`` for an integer ``k`` (even powers tight: ``[-1, 2]**2 = [0, 4]``).

    Parameters
    ----------
    x : Interval
    k : int

    Returns
    -------
    Interval

    Raises
    ------
    InputError
        If ``x`` cannot be read as intervals, or ``k`` is not an integer in ``[-2**20, 2**20]``.

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966; IEEE 754
    round-to-nearest endpoints moved outward with ``np.nextafter``, see the module docstring).  The toolkit uses it for
    the enclosures of the drift and its Jacobian over ``D x U`` behind the contraction condition Equation (3.9)
    (``contraction``) and the Lipschitz constants of Definition 2.1 (``Def_control_sys``).
    """
    x = as_interval(x)
    k = integer("k", k, low=-(1 << 20), high=1 << 20, hint="It is the integer exponent of x**k.")
    if k == 0:
        return Interval(np.ones_like(x.lo), np.ones_like(x.lo), check=False)
    if k < 0:
        return 1.0 / pow_int(x, -k)
    if k == 1:
        return x
    if k % 2 == 0:
        lo = _pow_nonneg(x.mig(), k, up=False)
        hi = _pow_nonneg(x.mag(), k, up=True)
        return Interval(np.maximum(lo, 0.0), hi, check=False)
    # odd: monotone increasing
    alo, ahi = np.abs(x.lo), np.abs(x.hi)
    lo = np.where(x.lo >= 0, _pow_nonneg(alo, k, up=False), -_pow_nonneg(alo, k, up=True))
    hi = np.where(x.hi >= 0, _pow_nonneg(ahi, k, up=True), -_pow_nonneg(ahi, k, up=False))
    return Interval(lo, hi, check=False)


def _mono(fn, x: Interval, lo_clip=None, hi_clip=None, k: int = TRANSCENDENTAL_ULPS) -> Interval:
    with np.errstate(over="ignore", under="ignore", divide="ignore", invalid="ignore"):
        lo = _dn(fn(x.lo), k)
        hi = _up(fn(x.hi), k)
    if lo_clip is not None:
        lo = np.maximum(lo, lo_clip)
        hi = np.maximum(hi, lo_clip)
    if hi_clip is not None:
        hi = np.minimum(hi, hi_clip)
        lo = np.minimum(lo, hi_clip)
    return Interval(lo, hi, check=False)


def _domain_nonneg(x: Interval, name: str, strict: bool) -> Interval:
    bad = (x.hi < 0.0) if not strict else (x.hi <= 0.0)
    if np.any(bad):
        raise IntervalDomainError(
            f"{name} of an interval entirely {'<= 0' if strict else '< 0'} (e.g. [{x.lo[bad].flat[0]}, "
            f"{x.hi[bad].flat[0]}]): the expression is undefined on this box."
        )
    return Interval(np.maximum(x.lo, 0.0), x.hi, check=False)


def sqrt(x) -> Interval:
    """Square root; the part of ``x`` below 0 is dropped (see the module docstring).

    Parameters
    ----------
    x : Interval or array_like
        The argument (numbers are point intervals).

    Returns
    -------
    Interval

    Raises
    ------
    InputError
        If ``x`` cannot be read as intervals (a string, None, NaN, or a pair ``(lo, hi)`` with ``lo > hi``).
    IntervalDomainError
        Where ``x`` lies entirely below 0.

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966; IEEE 754
    round-to-nearest endpoints moved outward with ``np.nextafter``, see the module docstring).  The toolkit uses it for
    the enclosures of the drift and its Jacobian over ``D x U`` behind the contraction condition Equation (3.9)
    (``contraction``) and the Lipschitz constants of Definition 2.1 (``Def_control_sys``).
    """
    x = _domain_nonneg(as_interval(x), "sqrt", strict=False)
    return Interval(np.maximum(_dn(np.sqrt(x.lo)), 0.0), _up(np.sqrt(x.hi)), check=False)


def exp(x) -> Interval:
    """Exponential (widened by :data:`TRANSCENDENTAL_ULPS`).

    Parameters
    ----------
    x : Interval or array_like
        The argument (numbers are point intervals).

    Returns
    -------
    Interval

    Raises
    ------
    InputError
        If ``x`` cannot be read as intervals (a string, None, NaN, or a pair ``(lo, hi)`` with ``lo > hi``).

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966); the
    endpoints come from NumPy's libm and are widened by :data:`TRANSCENDENTAL_ULPS` ulps (an assumption on its
    accuracy, stated in the module docstring).  The toolkit uses it for the enclosures of the drift and its Jacobian
    over ``D x U`` behind the contraction condition Equation (3.9) (``contraction``).
    """
    return _mono(np.exp, as_interval(x), lo_clip=0.0)


def log(x) -> Interval:
    """Natural logarithm; ``log [0, b] = [-inf, log b]``.

    Parameters
    ----------
    x : Interval or array_like
        The argument (numbers are point intervals).

    Returns
    -------
    Interval

    Raises
    ------
    InputError
        If ``x`` cannot be read as intervals (a string, None, NaN, or a pair ``(lo, hi)`` with ``lo > hi``).
    IntervalDomainError
        Where ``x`` lies entirely at or below 0.

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966); the
    endpoints come from NumPy's libm and are widened by :data:`TRANSCENDENTAL_ULPS` ulps (an assumption on its
    accuracy, stated in the module docstring).  The toolkit uses it for the enclosures of the drift and its Jacobian
    over ``D x U`` behind the contraction condition Equation (3.9) (``contraction``).
    """
    x = _domain_nonneg(as_interval(x), "log", strict=True)
    return _mono(np.log, x)


def tanh(x) -> Interval:
    """Hyperbolic tangent (monotone; clipped to [-1, 1]).

    Parameters
    ----------
    x : Interval or array_like
        The argument (numbers are point intervals).

    Returns
    -------
    Interval

    Raises
    ------
    InputError
        If ``x`` cannot be read as intervals (a string, None, NaN, or a pair ``(lo, hi)`` with ``lo > hi``).

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966); the
    endpoints come from NumPy's libm and are widened by :data:`TRANSCENDENTAL_ULPS` ulps (an assumption on its
    accuracy, stated in the module docstring).  The toolkit uses it for the enclosures of the drift and its Jacobian
    over ``D x U`` behind the contraction condition Equation (3.9) (``contraction``).
    """
    return _mono(np.tanh, as_interval(x), lo_clip=-1.0, hi_clip=1.0)


def arctan(x) -> Interval:
    """Arctangent (monotone).

    Parameters
    ----------
    x : Interval or array_like
        The argument (numbers are point intervals).

    Returns
    -------
    Interval

    Raises
    ------
    InputError
        If ``x`` cannot be read as intervals (a string, None, NaN, or a pair ``(lo, hi)`` with ``lo > hi``).

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966); the
    endpoints come from NumPy's libm and are widened by :data:`TRANSCENDENTAL_ULPS` ulps (an assumption on its
    accuracy, stated in the module docstring).  The toolkit uses it for the enclosures of the drift and its Jacobian
    over ``D x U`` behind the contraction condition Equation (3.9) (``contraction``).
    """
    b = _up(math.pi / 2)
    return _mono(np.arctan, as_interval(x), lo_clip=-b, hi_clip=b)


def _has_integer(a, b):
    """Conservatively: may ``[a, b]`` (computed with a few ulps of error) contain an integer?"""
    s = 8.0 * np.finfo(float).eps * np.maximum(1.0, np.maximum(np.abs(a), np.abs(b))) + 1e-300
    return np.floor(b + s) >= np.ceil(a - s)


def _trig(x: Interval, fn, max_shift: float, min_shift: float) -> Interval:
    """Range of ``sin``/``cos``: maxima at ``t = x/(2 pi) - max_shift`` integer, minima likewise."""
    lo, hi = x.lo, x.hi
    wide = (
        ~(np.isfinite(lo) & np.isfinite(hi)) | (hi - lo >= _TWO_PI) | (np.maximum(np.abs(lo), np.abs(hi)) > _BIG_TRIG)
    )
    slo = np.where(wide, 0.0, lo)
    shi = np.where(wide, 0.0, hi)
    with np.errstate(invalid="ignore"):
        flo, fhi = fn(slo), fn(shi)
    rlo = _dn(np.minimum(flo, fhi), TRANSCENDENTAL_ULPS)
    rhi = _up(np.maximum(flo, fhi), TRANSCENDENTAL_ULPS)
    a, b = slo / _TWO_PI, shi / _TWO_PI
    has_max = _has_integer(a - max_shift, b - max_shift)
    has_min = _has_integer(a - min_shift, b - min_shift)
    rhi = np.where(has_max | wide, 1.0, np.minimum(rhi, 1.0))
    rlo = np.where(has_min | wide, -1.0, np.maximum(rlo, -1.0))
    return Interval(rlo, rhi, check=False)


def sin(x) -> Interval:
    """Sine, with the true range over wide intervals (extrema at ``pi/2 + k pi``).

    Parameters
    ----------
    x : Interval or array_like
        The argument (numbers are point intervals).

    Returns
    -------
    Interval

    Raises
    ------
    InputError
        If ``x`` cannot be read as intervals (a string, None, NaN, or a pair ``(lo, hi)`` with ``lo > hi``).

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966); the
    endpoints come from NumPy's libm and are widened by :data:`TRANSCENDENTAL_ULPS` ulps (an assumption on its
    accuracy, stated in the module docstring).  The toolkit uses it for the enclosures of the drift and its Jacobian
    over ``D x U`` behind the contraction condition Equation (3.9) (``contraction``).
    """
    return _trig(as_interval(x), np.sin, 0.25, -0.25)


def cos(x) -> Interval:
    """Cosine, with the true range over wide intervals (extrema at ``k pi``).

    Parameters
    ----------
    x : Interval or array_like
        The argument (numbers are point intervals).

    Returns
    -------
    Interval

    Raises
    ------
    InputError
        If ``x`` cannot be read as intervals (a string, None, NaN, or a pair ``(lo, hi)`` with ``lo > hi``).

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966); the
    endpoints come from NumPy's libm and are widened by :data:`TRANSCENDENTAL_ULPS` ulps (an assumption on its
    accuracy, stated in the module docstring).  The toolkit uses it for the enclosures of the drift and its Jacobian
    over ``D x U`` behind the contraction condition Equation (3.9) (``contraction``).
    """
    return _trig(as_interval(x), np.cos, 0.0, 0.5)


def tan(x) -> Interval:
    """Tangent; the whole line where the interval may contain a pole ``pi/2 + k pi``.

    Parameters
    ----------
    x : Interval or array_like
        The argument (numbers are point intervals).

    Returns
    -------
    Interval

    Raises
    ------
    InputError
        If ``x`` cannot be read as intervals (a string, None, NaN, or a pair ``(lo, hi)`` with ``lo > hi``).

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966); the
    endpoints come from NumPy's libm and are widened by :data:`TRANSCENDENTAL_ULPS` ulps (an assumption on its
    accuracy, stated in the module docstring).  The toolkit uses it for the enclosures of the drift and its Jacobian
    over ``D x U`` behind the contraction condition Equation (3.9) (``contraction``).
    """
    x = as_interval(x)
    lo, hi = x.lo, x.hi
    wide = (
        ~(np.isfinite(lo) & np.isfinite(hi)) | (hi - lo >= math.pi) | (np.maximum(np.abs(lo), np.abs(hi)) > _BIG_TRIG)
    )
    slo = np.where(wide, 0.0, lo)
    shi = np.where(wide, 0.0, hi)
    pole = wide | _has_integer(slo / math.pi - 0.5, shi / math.pi - 0.5)
    r = _mono(np.tan, Interval(slo, shi, check=False))
    return Interval(np.where(pole, -_INF, r.lo), np.where(pole, _INF, r.hi), check=False)


def iabs(x) -> Interval:
    """``|x|`` (exact: ``[mig, mag]``).

    Parameters
    ----------
    x : Interval or array_like
        The argument (numbers are point intervals).

    Returns
    -------
    Interval

    Raises
    ------
    InputError
        If ``x`` cannot be read as intervals (a string, None, NaN, or a pair ``(lo, hi)`` with ``lo > hi``).

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966; IEEE 754
    round-to-nearest endpoints moved outward with ``np.nextafter``, see the module docstring).  The toolkit uses it for
    the enclosures of the drift and its Jacobian over ``D x U`` behind the contraction condition Equation (3.9)
    (``contraction``) and the Lipschitz constants of Definition 2.1 (``Def_control_sys``).
    """
    x = as_interval(x)
    return Interval(x.mig(), x.mag(), check=False)


def minimum(a, b) -> Interval:
    """Elementwise ``min`` (exact).

    Parameters
    ----------
    a, b : Interval or array_like

    Returns
    -------
    Interval

    Raises
    ------
    InputError
        If ``a`` or ``b`` cannot be read as intervals (a string, None, NaN, or a pair ``(lo, hi)`` with ``lo > hi``).

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966; IEEE 754
    round-to-nearest endpoints moved outward with ``np.nextafter``, see the module docstring).  The toolkit uses it for
    the enclosures of the drift and its Jacobian over ``D x U`` behind the contraction condition Equation (3.9)
    (``contraction``) and the Lipschitz constants of Definition 2.1 (``Def_control_sys``).
    """
    a, b = as_interval(a), as_interval(b)
    return Interval(np.minimum(a.lo, b.lo), np.minimum(a.hi, b.hi), check=False)


def maximum(a, b) -> Interval:
    """Elementwise ``max`` (exact).

    Parameters
    ----------
    a, b : Interval or array_like

    Returns
    -------
    Interval

    Raises
    ------
    InputError
        If ``a`` or ``b`` cannot be read as intervals (a string, None, NaN, or a pair ``(lo, hi)`` with ``lo > hi``).

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966; IEEE 754
    round-to-nearest endpoints moved outward with ``np.nextafter``, see the module docstring).  The toolkit uses it for
    the enclosures of the drift and its Jacobian over ``D x U`` behind the contraction condition Equation (3.9)
    (``contraction``) and the Lipschitz constants of Definition 2.1 (``Def_control_sys``).
    """
    a, b = as_interval(a), as_interval(b)
    return Interval(np.maximum(a.lo, b.lo), np.maximum(a.hi, b.hi), check=False)


def pow_real(x, c: float) -> Interval:
    """``x**c`` for a non-integer real ``c`` (``x >= 0``), as ``exp(c log x)`` (``0**c = 0`` for ``c > 0``).

    Parameters
    ----------
    x : Interval or array_like
        The base (``>= 0``).
    c : float
        The exponent.

    Returns
    -------
    Interval

    Raises
    ------
    InputError
        If ``x`` cannot be read as intervals (a string, None, NaN, or a pair ``(lo, hi)`` with ``lo > hi``).
    IntervalDomainError
        Where ``x`` lies entirely below 0.

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966); the
    endpoints come from NumPy's libm and are widened by :data:`TRANSCENDENTAL_ULPS` ulps (an assumption on its
    accuracy, stated in the module docstring).  The toolkit uses it for the enclosures of the drift and its Jacobian
    over ``D x U`` behind the contraction condition Equation (3.9) (``contraction``).
    """
    c = real("c", c, hint="It is the real exponent of x**c.")
    x = _domain_nonneg(as_interval(x), "x**c (non-integer c)", strict=False)
    with np.errstate(divide="ignore"):
        r = exp(c * log(Interval(np.maximum(x.lo, 0.0), np.maximum(x.hi, 5e-324), check=False)))
    if c > 0:
        r = Interval(np.where(x.lo <= 0, 0.0, r.lo), r.hi, check=False)
    return r


def hull(*xs) -> Interval:
    """Elementwise interval hull (smallest interval containing all arguments).

    Parameters
    ----------
    *xs : Interval or array_like

    Returns
    -------
    Interval

    Raises
    ------
    InputError
        If no argument is given, or one cannot be read as intervals.

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966; IEEE 754
    round-to-nearest endpoints moved outward with ``np.nextafter``, see the module docstring).  The toolkit uses it for
    the enclosures of the drift and its Jacobian over ``D x U`` behind the contraction condition Equation (3.9)
    (``contraction``) and the Lipschitz constants of Definition 2.1 (``Def_control_sys``).
    """
    if not xs:
        raise InputError("hull needs at least one interval (xs is empty).")
    xs = [as_interval(x) for x in xs]
    lo, hi = xs[0].lo, xs[0].hi
    for x in xs[1:]:
        lo, hi = np.minimum(lo, x.lo), np.maximum(hi, x.hi)
    return Interval(lo, hi, check=False)


def intersection(a, b) -> Interval:
    """Elementwise intersection.

    Parameters
    ----------
    a, b : Interval or array_like

    Returns
    -------
    Interval

    Raises
    ------
    InputError
        If ``a`` or ``b`` cannot be read as intervals.
    IntervalDomainError
        If the intersection is empty somewhere.

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966; IEEE 754
    round-to-nearest endpoints moved outward with ``np.nextafter``, see the module docstring).  The toolkit uses it for
    the enclosures of the drift and its Jacobian over ``D x U`` behind the contraction condition Equation (3.9)
    (``contraction``) and the Lipschitz constants of Definition 2.1 (``Def_control_sys``).
    """
    a, b = as_interval(a), as_interval(b)
    lo, hi = np.maximum(a.lo, b.lo), np.minimum(a.hi, b.hi)
    if np.any(lo > hi):
        raise IntervalDomainError("The intervals do not intersect (empty intersection).")
    return Interval(lo, hi, check=False)


def width(x) -> np.ndarray:
    """``hi - lo`` (rounded up).

    Parameters
    ----------
    x : Interval or array_like

    Returns
    -------
    ndarray

    Raises
    ------
    InputError
        If ``x`` cannot be read as intervals (a string, None, NaN, or a pair ``(lo, hi)`` with ``lo > hi``).

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966; IEEE 754
    round-to-nearest endpoints moved outward with ``np.nextafter``, see the module docstring).  The toolkit uses it for
    the enclosures of the drift and its Jacobian over ``D x U`` behind the contraction condition Equation (3.9)
    (``contraction``) and the Lipschitz constants of Definition 2.1 (``Def_control_sys``).
    """
    return as_interval(x).width()


def midpoint(x) -> np.ndarray:
    """A midpoint inside each interval.

    Parameters
    ----------
    x : Interval or array_like

    Returns
    -------
    ndarray

    Raises
    ------
    InputError
        If ``x`` cannot be read as intervals (a string, None, NaN, or a pair ``(lo, hi)`` with ``lo > hi``).

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966; IEEE 754
    round-to-nearest endpoints moved outward with ``np.nextafter``, see the module docstring).  The toolkit uses it for
    the enclosures of the drift and its Jacobian over ``D x U`` behind the contraction condition Equation (3.9)
    (``contraction``) and the Lipschitz constants of Definition 2.1 (``Def_control_sys``).
    """
    return as_interval(x).mid()


def stack(xs: Sequence, axis: int = -1) -> Interval:
    """Stack Intervals (or numbers) along a new axis (like ``np.stack``).

    Parameters
    ----------
    xs : sequence of Interval or array_like
    axis : int
        The new axis.

    Returns
    -------
    Interval

    Raises
    ------
    InputError
        If ``xs`` is not a sequence or is empty, an entry cannot be read as intervals, the shapes do not broadcast,
        or ``axis`` is not an integer within the stacked array's dimensions.

    References
    ----------
    Not from the paper: interval arithmetic with outward rounding (R. E. Moore, *Interval Analysis*, 1966; IEEE 754
    round-to-nearest endpoints moved outward with ``np.nextafter``, see the module docstring).  The toolkit uses it for
    the enclosures of the drift and its Jacobian over ``D x U`` behind the contraction condition Equation (3.9)
    (``contraction``) and the Lipschitz constants of Definition 2.1 (``Def_control_sys``).
    """
    if isinstance(xs, (str, bytes)) or not hasattr(xs, "__iter__"):
        raise InputError(f"xs must be a sequence of Intervals or numbers, got {type(xs).__name__}.")
    xs = [as_interval(x) for x in xs]
    if not xs:
        raise InputError("xs must hold at least one Interval to stack.")
    axis = integer("axis", axis)
    try:
        shape = np.broadcast_shapes(*[x.shape for x in xs])
    except ValueError:
        raise InputError(f"xs: the shapes {[x.shape for x in xs]} do not broadcast together.") from None
    if not -len(shape) - 1 <= axis <= len(shape):
        raise InputError(f"axis={axis} is out of range for stacking arrays of {len(shape)} dimensions.")
    return Interval(
        np.stack([np.broadcast_to(x.lo, shape) for x in xs], axis=axis),
        np.stack([np.broadcast_to(x.hi, shape) for x in xs], axis=axis),
        check=False,
    )


# ------------------------------------------------------------------------------------------------
# dispatch of the elementary functions over floats, Intervals, Taylor series and mpmath numbers
# ------------------------------------------------------------------------------------------------
_IFUN = {
    "sqrt": sqrt,
    "exp": exp,
    "log": log,
    "sin": sin,
    "cos": cos,
    "tan": tan,
    "tanh": tanh,
    "arctan": arctan,
    "abs": iabs,
}
_NPFUN = {
    "sqrt": np.sqrt,
    "exp": np.exp,
    "log": np.log,
    "sin": np.sin,
    "cos": np.cos,
    "tan": np.tan,
    "tanh": np.tanh,
    "arctan": np.arctan,
    "abs": np.abs,
}
_MPNAME = {
    "sqrt": "sqrt",
    "exp": "exp",
    "log": "log",
    "sin": "sin",
    "cos": "cos",
    "tan": "tan",
    "tanh": "tanh",
    "arctan": "atan",
    "abs": "fabs",
}


def _is_mp(v) -> bool:
    return type(v).__module__.startswith("mpmath")


#: highest order of :meth:`Taylor.variable` / :meth:`Taylor.constant` (a list of coefficients is built)
_MAX_ORDER = 1000


def _is_coefficient(a) -> bool:
    if isinstance(a, (bool, np.bool_, complex, np.complexfloating)):
        return False
    if isinstance(a, (numbers.Real, np.floating, np.integer)):
        return True
    if isinstance(a, np.ndarray):
        return a.dtype.kind in "fiu"
    return _is_mp(a) and not type(a).__name__.startswith("mpc")


def apply(name: str, v):
    """Apply the elementary function ``name`` to a float/array, :class:`Interval`, :class:`Taylor` or mpf.

    Parameters
    ----------
    name : {"sqrt", "exp", "log", "sin", "cos", "tan", "tanh", "arctan", "abs"}
    v : float, ndarray, Interval, Taylor or mpmath number

    Returns
    -------
    Same kind as ``v``.

    Raises
    ------
    InputError
        If ``name`` is not one of the nine names, or ``v`` is none of the kinds above (e.g. a string).
    IntervalDomainError
        ``"sqrt"`` or ``"log"`` of an Interval (or of a Taylor series with Interval coefficients) lying entirely
        outside the function's domain.

    References
    ----------
    Not from the paper: one dispatch of the elementary functions over floats, outward-rounded intervals (Moore,
    *Interval Analysis*), Taylor series (Griewank & Walther, *Evaluating Derivatives*, ch. 13) and mpmath numbers
    (the 30-digit reference of the tests), so that one expression tree of the drift is evaluated in each.
    """
    if not isinstance(name, str) or name not in _IFUN:
        raise InputError(f"Unknown elementary function name {name!r}; known: {', '.join(sorted(_IFUN))}.")
    if isinstance(v, Taylor):
        return getattr(v, "abs_" if name == "abs" else name)()
    if isinstance(v, Interval):
        return _IFUN[name](v)
    if _is_mp(v):
        import mpmath  # lazy: an optional (test) dependency, needed only for mp evaluation

        return getattr(mpmath, _MPNAME[name])(v)
    if not (isinstance(v, (float, np.floating)) or isinstance(v, np.ndarray) and v.dtype.kind == "f"):
        v = real_array("v", v, finite=False, allow_empty=True)
    return _NPFUN[name](v)


def _pow_int_any(v, k: int):
    if isinstance(v, Taylor):
        return v.pow_int(k)
    if isinstance(v, Interval):
        return pow_int(v, k)
    return v**k


def _min_any(a, b):
    if isinstance(a, Taylor) or isinstance(b, Taylor):
        return Taylor.minimum(a, b)
    if isinstance(a, Interval) or isinstance(b, Interval):
        return minimum(a, b)
    if _is_mp(a) or _is_mp(b):
        return a if a <= b else b
    return np.minimum(a, b)


def _max_any(a, b):
    if isinstance(a, Taylor) or isinstance(b, Taylor):
        return Taylor.maximum(a, b)
    if isinstance(a, Interval) or isinstance(b, Interval):
        return maximum(a, b)
    if _is_mp(a) or _is_mp(b):
        return a if a >= b else b
    return np.maximum(a, b)


# ------------------------------------------------------------------------------------------------
# Taylor mode
# ------------------------------------------------------------------------------------------------
def _zero(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and v == 0


def _madd(acc, a, b, w=None):
    """``acc + w * a * b`` skipping exact zeros (``acc`` may be None)."""
    if _zero(a) or _zero(b):
        return acc
    t = a * b
    if w is not None and w != 1:
        t = t * float(w) if isinstance(t, (Interval, float)) else t * w
    return t if acc is None else acc + t


def _or0(v):
    return 0.0 if v is None else v


def _select(mask, a, b):
    """Elementwise ``a if mask else b`` for Interval/float coefficients."""
    if isinstance(a, Interval) or isinstance(b, Interval):
        a, b = as_interval(a), as_interval(b)
        return Interval(np.where(mask, a.lo, b.lo), np.where(mask, a.hi, b.hi), check=False)
    return np.where(mask, a, b)


class Taylor:
    """Truncated Taylor series ``sum_{k=0}^{order} c[k] t^k`` with Interval (or float / mpf) coefficients.

    Parameters
    ----------
    coeffs : sequence
        ``c[0], ..., c[order]``; each an :class:`Interval` (arrays of boxes: every coefficient of one
        series has the same batch shape or broadcasts), a float or an mpmath number; exact zeros may be
        given as ``0.0``.

    Raises
    ------
    InputError
        If ``coeffs`` is not a non-empty sequence, or a coefficient is not an Interval, a real number, a real
        array or an mpmath real (e.g. a complex number, a string or None).

    Notes
    -----
    Operations between series need the same order; numbers and Intervals act as constants.  With
    interval coefficients every result coefficient ``c[k]`` encloses the k-th Taylor coefficient of
    the composed function for every point of the input coefficient boxes.

    References
    ----------
    Not from the paper: Taylor-mode arithmetic by the standard recurrences (A. Griewank and A. Walther, *Evaluating
    Derivatives*, 2nd ed., ch. 13; R. E. Moore, *Interval Analysis*) over outward-rounded intervals.  Order 1 is the
    forward-mode derivative behind the Jacobian enclosure of the contraction condition Equation (3.9) (``contraction``);
    higher orders give the validated Taylor steps of the noise-free flow that the transition relation of Equation (5.1)
    (``T2``) integrates (docs/enclosures.md).
    """

    __slots__ = ("c",)
    __array_ufunc__ = None
    __array_priority__ = 1001

    def __init__(self, coeffs):
        if isinstance(coeffs, (str, bytes)) or not hasattr(coeffs, "__iter__"):
            raise InputError(f"coeffs must be a sequence of coefficients, got {type(coeffs).__name__}.")
        self.c = list(coeffs)
        if not self.c:
            raise InputError("A Taylor series needs at least one coefficient (coeffs is empty).")
        for k, a in enumerate(self.c):
            if not (isinstance(a, (Interval, float)) or _is_coefficient(a)):
                raise InputError(
                    f"coeffs[{k}] must be an Interval, a real number or an mpmath number, got {type(a).__name__}."
                )

    @property
    def order(self) -> int:
        """The series' order ``K`` (``K + 1`` coefficients)."""
        return len(self.c) - 1

    @classmethod
    def variable(cls, value, order: int, slope=1.0) -> "Taylor":
        """``value + slope * t`` as a series of the given order.

        Parameters
        ----------
        value : float or Interval
            The constant coefficient.
        order : int
        slope : float or Interval
            The first-order coefficient.

        Returns
        -------
        Taylor
        """
        order = integer("order", order, low=0, high=_MAX_ORDER)
        return cls([value, slope] + [0.0] * (order - 1)) if order >= 1 else cls([value])

    @classmethod
    def constant(cls, value, order: int) -> "Taylor":
        """``value`` as a series of the given order.

        Parameters
        ----------
        value : float or Interval
        order : int

        Returns
        -------
        Taylor
        """
        order = integer("order", order, low=0, high=_MAX_ORDER)
        return cls([value] + [0.0] * order)

    def __repr__(self) -> str:
        return f"Taylor(order={self.order}, c={self.c!r})"

    def _other(self, o) -> "Taylor | None":
        if isinstance(o, Taylor):
            if o.order != self.order:
                raise ValueError(f"Taylor series of different orders ({self.order} and {o.order}).")
            return o
        return None

    # -- linear operations ------------------------------------------------------------------------
    def __pos__(self):
        return self

    def __neg__(self):
        return Taylor([0.0 if _zero(a) else -a for a in self.c])

    def __add__(self, o):
        t = self._other(o)
        if t is None:
            return Taylor([self.c[0] + o] + self.c[1:])
        return Taylor([b if _zero(a) else (a if _zero(b) else a + b) for a, b in zip(self.c, t.c)])

    __radd__ = __add__

    def __sub__(self, o):
        t = self._other(o)
        if t is None:
            return Taylor([self.c[0] - o] + self.c[1:])
        return Taylor(
            [(-b if not _zero(b) else 0.0) if _zero(a) else (a if _zero(b) else a - b) for a, b in zip(self.c, t.c)]
        )

    def __rsub__(self, o):
        return (-self) + o

    def _scale(self, s):
        return Taylor([0.0 if _zero(a) else a * s for a in self.c])

    # -- products -----------------------------------------------------------------------------
    def __mul__(self, o):
        t = self._other(o)
        if t is None:
            return self._scale(o)
        a, b, K = self.c, t.c, self.order
        out = []
        for k in range(K + 1):
            acc = None
            for j in range(k + 1):
                acc = _madd(acc, a[j], b[k - j])
            out.append(_or0(acc))
        return Taylor(out)

    __rmul__ = __mul__

    def __truediv__(self, o):
        t = self._other(o)
        if t is None:
            return Taylor([0.0 if _zero(a) else a / o for a in self.c])
        return self * t.reciprocal()

    def __rtruediv__(self, o):
        return self.reciprocal() * o

    def reciprocal(self) -> "Taylor":
        """``1 / self``: ``q_0 = 1/b_0``, ``q_k = -(sum_{j=1}^k b_j q_{k-j}) / b_0``.

        Returns
        -------
        Taylor
        """
        b, K = self.c, self.order
        q = [1.0 / b[0]]
        for k in range(1, K + 1):
            acc = None
            for j in range(1, k + 1):
                acc = _madd(acc, b[j], q[k - j])
            q.append(0.0 if acc is None else -(acc / b[0]))
        return Taylor(q)

    def pow_int(self, r: int) -> "Taylor":
        """``self**r`` (integer r) by repeated multiplication; ``c_0`` is the tight power of ``c_0``.

        Parameters
        ----------
        r : int

        Returns
        -------
        Taylor
        """
        r = int(r)
        if r < 0:
            return self.pow_int(-r).reciprocal()
        if r == 0:
            return Taylor.constant(1.0, self.order)
        res, base, e = None, self, r
        while e:
            if e & 1:
                res = base if res is None else res * base
            e >>= 1
            if e:
                base = base * base
        c0 = _pow_int_any(self.c[0], r)
        if isinstance(c0, Interval) and isinstance(res.c[0], Interval):
            c0 = Interval(np.maximum(c0.lo, res.c[0].lo), np.minimum(c0.hi, res.c[0].hi), check=False)
        return Taylor([c0] + res.c[1:])

    def __pow__(self, k):
        if isinstance(k, (int, np.integer)) or (isinstance(k, float) and float(k).is_integer()):
            return self.pow_int(int(k))
        return self.pow_real(float(k))

    def pow_real(self, c: float) -> "Taylor":
        """``self**c`` for non-integer ``c`` as ``exp(c log self)`` (needs ``c_0 > 0``).

        Parameters
        ----------
        c : float

        Returns
        -------
        Taylor
        """
        return (self.log() * float(c)).exp()

    # -- elementary functions -----------------------------------------------------------------
    def sqrt(self) -> "Taylor":
        """``s_0 = sqrt a_0``, ``s_k = (a_k - sum_{j=1}^{k-1} s_j s_{k-j}) / (2 s_0)``.

        Returns
        -------
        Taylor
        """
        a, K = self.c, self.order
        s = [apply("sqrt", a[0])]
        two_s0 = s[0] * 2.0
        for k in range(1, K + 1):
            acc = None
            for j in range(1, k):
                acc = _madd(acc, s[j], s[k - j])
            num = a[k] if acc is None else a[k] - acc
            s.append(0.0 if _zero(num) else num / two_s0)
        return Taylor(s)

    def exp(self) -> "Taylor":
        """``e_0 = exp a_0``, ``e_k = (1/k) sum_{j=1}^k j a_j e_{k-j}``.

        Returns
        -------
        Taylor
        """
        a, K = self.c, self.order
        e = [apply("exp", a[0])]
        for k in range(1, K + 1):
            acc = None
            for j in range(1, k + 1):
                acc = _madd(acc, a[j], e[k - j], j)
            e.append(0.0 if acc is None else acc / float(k))
        return Taylor(e)

    def log(self) -> "Taylor":
        """``l_0 = log a_0``, ``l_k = (a_k - (1/k) sum_{j=1}^{k-1} j l_j a_{k-j}) / a_0``.

        Returns
        -------
        Taylor
        """
        a, K = self.c, self.order
        lg = [apply("log", a[0])]
        for k in range(1, K + 1):
            acc = None
            for j in range(1, k):
                acc = _madd(acc, lg[j], a[k - j], j)
            num = a[k] if acc is None else a[k] - acc / float(k)
            lg.append(0.0 if _zero(num) else num / a[0])
        return Taylor(lg)

    def _sincos(self):
        a, K = self.c, self.order
        s, c = [apply("sin", a[0])], [apply("cos", a[0])]
        for k in range(1, K + 1):
            acs, acc = None, None
            for j in range(1, k + 1):
                acs = _madd(acs, a[j], c[k - j], j)
                acc = _madd(acc, a[j], s[k - j], j)
            s.append(0.0 if acs is None else acs / float(k))
            c.append(0.0 if acc is None else -(acc / float(k)))
        return Taylor(s), Taylor(c)

    def sin(self) -> "Taylor":
        """Paired recurrence ``s_k = (1/k) sum j a_j c_{k-j}``, ``c_k = -(1/k) sum j a_j s_{k-j}``.

        Returns
        -------
        Taylor
        """
        return self._sincos()[0]

    def cos(self) -> "Taylor":
        """See :meth:`sin`.

        Returns
        -------
        Taylor
        """
        return self._sincos()[1]

    def _tan_like(self, name: str, sign: float) -> "Taylor":
        # t' = (1 + sign t^2) a';  w = 1 + sign t^2
        a, K = self.c, self.order
        t = [apply(name, a[0])]
        t0sq = _pow_int_any(t[0], 2)
        w = [1.0 + t0sq if sign > 0 else 1.0 - t0sq]
        if name == "tanh" and isinstance(w[0], Interval):
            w[0] = Interval(np.maximum(w[0].lo, 0.0), np.minimum(w[0].hi, 1.0), check=False)
        for k in range(1, K + 1):
            acc = None
            for j in range(1, k + 1):
                acc = _madd(acc, a[j], w[k - j], j)
            t.append(0.0 if acc is None else acc / float(k))
            accw = None
            for i in range(k + 1):
                accw = _madd(accw, t[i], t[k - i])
            w.append(0.0 if accw is None else (accw if sign > 0 else -accw))
        return Taylor(t)

    def tan(self) -> "Taylor":
        """``t' = (1 + t^2) a'``: ``t_k = (1/k) sum_{j=1}^k j a_j w_{k-j}``, ``w = 1 + t^2``.

        Returns
        -------
        Taylor
        """
        return self._tan_like("tan", 1.0)

    def tanh(self) -> "Taylor":
        """``t' = (1 - t^2) a'`` (as :meth:`tan` with ``w = 1 - t^2``).

        Returns
        -------
        Taylor
        """
        return self._tan_like("tanh", -1.0)

    def arctan(self) -> "Taylor":
        """``t' d = a'`` with ``d = 1 + a^2``: ``t_k = (a_k - (1/k) sum_{j=1}^{k-1} j t_j d_{k-j}) / d_0``.

        Returns
        -------
        Taylor
        """
        a, K = self.c, self.order
        d = (self * self + 1.0).c
        if isinstance(d[0], Interval):
            d[0] = Interval(np.maximum(d[0].lo, 1.0), d[0].hi, check=False)
        t = [apply("arctan", a[0])]
        for k in range(1, K + 1):
            acc = None
            for j in range(1, k):
                acc = _madd(acc, t[j], d[k - j], j)
            num = a[k] if acc is None else a[k] - acc / float(k)
            t.append(0.0 if _zero(num) else num / d[0])
        return Taylor(t)

    # -- non-smooth ---------------------------------------------------------------------------
    def abs_(self) -> "Taylor":
        """``|a|``: ``sign(a_0) a`` where ``a_0`` has one sign; at a possible kink order 1 is the Clarke
        hull ``[-|a_1|, |a_1|]`` and higher orders are the whole line (no Taylor expansion exists).

        Returns
        -------
        Taylor
        """
        return Taylor.maximum(self, -self)

    @staticmethod
    def _minmax(a, b, is_min: bool) -> "Taylor":
        if not isinstance(a, Taylor):
            a = Taylor.constant(a, b.order)
        if not isinstance(b, Taylor):
            b = Taylor.constant(b, a.order)
        if a.order != b.order:
            raise ValueError(f"Taylor series of different orders ({a.order} and {b.order}).")
        a0, b0 = a.c[0], b.c[0]
        if isinstance(a0, Interval) or isinstance(b0, Interval):
            A0, B0 = as_interval(a0), as_interval(b0)
            a_sure = (A0.hi < B0.lo) if is_min else (A0.lo > B0.hi)  # a is the active branch everywhere
            b_sure = (B0.hi < A0.lo) if is_min else (B0.lo > A0.hi)
            out = [minimum(A0, B0) if is_min else maximum(A0, B0)]
            for k in range(1, a.order + 1):
                ak, bk = as_interval(a.c[k]), as_interval(b.c[k])
                if k == 1:
                    kink = hull(ak, bk)
                else:
                    kink = Interval(
                        np.full(np.broadcast_shapes(ak.shape, bk.shape), -_INF),
                        np.full(np.broadcast_shapes(ak.shape, bk.shape), _INF),
                        check=False,
                    )
                out.append(_select(a_sure, ak, _select(b_sure, bk, kink)))
            return Taylor(out)
        # floats / mpf: pick the branch (at an exact tie take the first; no derivative there)
        if _is_mp(a0) or _is_mp(b0):
            pick_a = (a0 <= b0) if is_min else (a0 >= b0)
            return a if pick_a else b
        pick_a = np.asarray((a0 <= b0) if is_min else (a0 >= b0))
        return Taylor([np.where(pick_a, x, y) for x, y in zip(a.c, b.c)])

    @staticmethod
    def minimum(a, b) -> "Taylor":
        """Elementwise ``min`` of two series (or a series and a constant); see :meth:`abs_` at a kink.

        Parameters
        ----------
        a, b : Taylor or float or Interval

        Returns
        -------
        Taylor
        """
        return Taylor._minmax(a, b, True)

    @staticmethod
    def maximum(a, b) -> "Taylor":
        """Elementwise ``max``; see :meth:`minimum`.

        Parameters
        ----------
        a, b : Taylor or float or Interval

        Returns
        -------
        Taylor
        """
        return Taylor._minmax(a, b, False)

    # -- evaluation ---------------------------------------------------------------------------
    def evaluate(self, t):
        """``sum_k c_k t^k`` by Horner's rule (``t`` a number or an Interval, e.g. ``[0, h]``).

        Parameters
        ----------
        t : float or Interval

        Returns
        -------
        float or Interval
        """
        acc = self.c[-1]
        for ck in reversed(self.c[:-1]):
            acc = acc * t + ck
        return acc
