"""The elementary functions over :class:`~stochabs_nb.sets.interval_arith.Interval`, with outward rounding.

Every endpoint is computed in IEEE double precision (round to nearest) and then moved outward with
``np.nextafter``: ``sqrt`` is correctly rounded by IEEE 754 (one step); ``exp, log, sin, cos, tan, tanh, arctan``
are widened by :data:`TRANSCENDENTAL_ULPS` (8) steps.  **This assumes that NumPy's libm / SIMD implementations of
these functions are accurate to within 8 ulps** (glibc documents < 2 ulps, NumPy's AVX-512 SVML kernels <= 4
ulps); the results are then clipped to the functions' true ranges (``|sin| <= 1``, ``exp >= 0``, ...).
``abs`` (:func:`iabs`), :func:`minimum` and :func:`maximum` are exact; :func:`pow_real` is ``exp(c log x)``.

Domain rules: ``sqrt`` and ``log`` drop the part of the argument below 0 (valid when the function being enclosed
is defined at every point of the box, as a drift must be) and raise
:class:`~stochabs_nb.sets.interval_arith.IntervalDomainError` when the whole argument lies outside the domain;
``sin`` and ``cos`` of an unbounded interval are ``[-1, 1]``; ``tan`` of an interval that may contain a pole
gives the whole line.  :mod:`stochabs_nb.sets.intervals` re-exports every name.
"""

from __future__ import annotations

import math

import numpy as np

from stochabs_nb.core.coerce import real
from stochabs_nb.sets.interval_arith import _INF, Interval, IntervalDomainError, _dn, _up, as_interval

__all__ = [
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
    "pow_real",
]

#: outward widening (in ulps) applied to the transcendental functions (see the module docstring)
TRANSCENDENTAL_ULPS = 8

_TWO_PI = 2.0 * math.pi
_BIG_TRIG = 2.0**40  # beyond this |x| the trigonometric ranges are not resolved: [-1, 1]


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
