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
:class:`Taylor` is a truncated series ``sum_{k=0}^{K} c_k t^k`` with Interval (or float, or ``mpmath.mpf``)
coefficients, enclosing the Taylor coefficients of an expression by the standard recurrences; its module
:mod:`stochabs_nb.sets.taylor` states what they enclose and how ``abs``, ``minimum`` and ``maximum`` are treated
at their kink.

Public API
----------
``Interval(lo, hi=None)`` -- arrays of boxes; ``.lo .hi .shape .width() .mid() .mag() .mig() .contains(x)
.is_finite() [index]``, operators ``+ - * / **int`` with numbers, arrays and Intervals.
Functions: :func:`sqrt`, :func:`exp`, :func:`log`, :func:`sin`, :func:`cos`, :func:`tan`, :func:`tanh`,
:func:`arctan`, :func:`iabs`, :func:`minimum`, :func:`maximum`, :func:`pow_int`, :func:`hull`,
:func:`intersection`, :func:`width`, :func:`midpoint`, :func:`stack`.
``Taylor(coeffs)``; ``Taylor.variable(value, order, slope=1.0)``, ``Taylor.constant(value, order)``;
``.c`` (list of coefficients) ``.order``, operators, and the functions above via :func:`apply`.

Modules
-------
The names live in three modules by concept, and every one is importable from here as before:
:mod:`stochabs_nb.sets.interval_arith` (the :class:`Interval` type, ``+ - * /``, integer powers, hull,
intersection, stack), :mod:`stochabs_nb.sets.interval_functions` (the elementary functions,
:data:`TRANSCENDENTAL_ULPS`) and :mod:`stochabs_nb.sets.taylor` (:class:`Taylor` and :func:`apply`).
"""

from __future__ import annotations

from stochabs_nb.sets.interval_arith import (  # noqa: F401 - the private helpers too, for old imports
    _INF,
    Interval,
    IntervalDomainError,
    _coerce,
    _div,
    _dn,
    _endpoint,
    _mul,
    _pow_nonneg,
    _prod_nan0,
    _up,
    as_interval,
    hull,
    intersection,
    midpoint,
    pow_int,
    stack,
    width,
)
from stochabs_nb.sets import interval_functions as _functions
from stochabs_nb.sets.interval_functions import (  # noqa: F401
    _BIG_TRIG,
    _TWO_PI,
    _domain_nonneg,
    _has_integer,
    _mono,
    _trig,
    arctan,
    cos,
    exp,
    iabs,
    log,
    maximum,
    minimum,
    pow_real,
    sin,
    sqrt,
    tan,
    tanh,
)
from stochabs_nb.sets.taylor import (  # noqa: F401
    _IFUN,
    _MAX_ORDER,
    _MPNAME,
    _NPFUN,
    Taylor,
    _is_coefficient,
    _is_mp,
    _madd,
    _max_any,
    _min_any,
    _or0,
    _pow_int_any,
    _select,
    _zero,
    apply,
)

#: outward widening (in ulps) applied to the transcendental functions (see the module docstring; the value of
#: :data:`stochabs_nb.sets.interval_functions.TRANSCENDENTAL_ULPS`, which the functions use)
TRANSCENDENTAL_ULPS = _functions.TRANSCENDENTAL_ULPS

__all__ = [
    "Interval",
    "Taylor",
    "IntervalDomainError",
    # the elementary functions, in their module's order, with pow_int before pow_real (one list: the module's)
    *(name for name in _functions.__all__ if name != "pow_real"),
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
