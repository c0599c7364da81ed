"""The interval type of :mod:`stochabs_nb.sets.intervals`: arrays of closed intervals, outward-rounded arithmetic.

:class:`Interval` is a pair of NumPy arrays ``(lo, hi)`` of any shape (one Python-level operation encloses the
result for every box); :func:`as_interval` reads numbers, arrays and ``(lo, hi)`` pairs as intervals.  The
operators ``+ - * /`` and the integer powers (:func:`pow_int`) are correctly rounded by IEEE 754 (round to
nearest), so one step of ``np.nextafter`` towards ``-inf`` (lower endpoints) / ``+inf`` (upper endpoints) makes
each result contain the exact value.  Unbounded intervals are allowed: ``0 * [-inf, inf] = 0`` (the zero is an
exact point), a lower endpoint is never ``+inf`` and an upper endpoint never ``-inf``; division by an interval
that contains 0 gives the whole line ``[-inf, inf]``.  :func:`hull`, :func:`intersection`, :func:`width`,
:func:`midpoint` and :func:`stack` are the set operations.

The elementary functions are in :mod:`stochabs_nb.sets.interval_functions`, Taylor mode in
:mod:`stochabs_nb.sets.taylor`; :mod:`stochabs_nb.sets.intervals` re-exports every name of the three.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from stochabs_nb.core.coerce import InputError, integer, real_array

__all__ = [
    "Interval",
    "IntervalDomainError",
    "as_interval",
    "pow_int",
    "hull",
    "intersection",
    "width",
    "midpoint",
    "stack",
]

_INF = np.inf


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
            from stochabs_nb.sets.interval_functions import pow_real  # exp(c log x): the elementary functions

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
    # anything else (a Taylor series among them) is None: the other operand's reflected operator decides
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
