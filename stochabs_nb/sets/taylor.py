"""Taylor-mode arithmetic over intervals, and the one dispatch of the elementary functions over every kind.

:class:`Taylor` is a truncated series ``sum_{k=0}^{K} c_k t^k`` whose coefficients are Intervals (or
floats, or ``mpmath.mpf``: the same recurrences serve a 30-digit reference), with ``+ - * /``, integer
and real powers, ``sqrt, exp, log, sin, cos, tan, tanh, arctan, abs, minimum, maximum`` by the standard
recurrences (Griewank & Walther, *Evaluating Derivatives*, ch. 13; Moore, *Interval Analysis*).  With
interval coefficients ``c_k`` encloses ``(1/k!) d^k/dt^k g(t)`` at ``t = 0`` for every point of the
coefficient boxes.  ``abs``, ``minimum`` and ``maximum`` have no derivative at their kink: where the kink
may lie in the box, order-1 coefficients are the Clarke hull (``hull(a_1, b_1)``; this keeps the mean
value inclusion ``g(x) - g(y) in hull(J) (x - y)``) and higher coefficients are the whole line.

:func:`apply` applies an elementary function by name to a float or array, an
:class:`~stochabs_nb.sets.interval_arith.Interval`, a :class:`Taylor` series or an mpmath number: the expression
trees of the drift (:mod:`stochabs_nb.systems.expression`) are evaluated through it in each kind.
:mod:`stochabs_nb.sets.intervals` re-exports every name.
"""

from __future__ import annotations

import numbers

import numpy as np

from stochabs_nb.core.coerce import InputError, integer, real_array
from stochabs_nb.sets.interval_arith import _INF, Interval, as_interval, hull, pow_int
from stochabs_nb.sets.interval_functions import (
    arctan,
    cos,
    exp,
    iabs,
    log,
    maximum,
    minimum,
    sin,
    sqrt,
    tan,
    tanh,
)

__all__ = ["Taylor", "apply"]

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
