"""Validated bounds on the integration error of the nonlinear abstraction (private).

:func:`stochabs_nb.abstraction.abstract` proves, for every pair, a bound on ``||xibar(tau) - computed||``: over the
cells of a checked region it encloses the exact flow over one step (a-priori enclosure), the Jacobian (hence contraction
rates in a common P-norm), the local error of one Dormand--Prince step (affine Taylor-mode arithmetic, which keeps the
cancellation between the stages that plain intervals lose) and the rounding of a step; the kernels accumulate them
from each pair's own steps.  Method and proofs: docs/integration_error.md.

This module holds the arithmetic and the per-cell plan; the orchestration is in
:mod:`stochabs_nb.abstraction.nonlinear`.
"""

from __future__ import annotations

import itertools
import math
from fractions import Fraction
from fractions import Fraction as F

import numpy as np
import scipy.linalg as sla
from scipy.optimize import minimize

# ----------------------------------------------------------------------------------------------
# rigorous integration error: a small vectorised interval Taylor-mode arithmetic
# ----------------------------------------------------------------------------------------------
# A value is a truncated Taylor series in one variable s whose coefficients are intervals, held
# as two float arrays ``lo``, ``hi`` of shape ``(order + 1, B)`` (B boxes evaluated at once).
# Every operation rounds outward: + - x / of IEEE doubles are correctly rounded, so one
# ``nextafter`` step away from the computed value encloses the exact one; the elementary
# functions of NumPy (libm) are assumed accurate to 4 ulp and widened by ``_LIBM`` (absolute,
# for sin / cos / tanh, whose values are at most 1) or ``_LIBM`` relative (exp, log).  The
# user's drift is evaluated on these objects by operator overloading (``__array_ufunc__`` for
# ``np.sin`` & co.); anything else (``math.sin``, comparisons, ``float()``) raises
# :class:`_NotEnclosable`, and the build then reports an *estimate* instead of a bound.
_LIBM = 1e-15


class _NotEnclosable(TypeError):
    """The drift uses an operation the interval Taylor arithmetic does not enclose."""


def _dn(a):
    return np.nextafter(a, -np.inf)


def _up(a):
    return np.nextafter(a, np.inf)


def _i_add(a, b):
    return _dn(a[0] + b[0]), _up(a[1] + b[1])


def _i_sub(a, b):
    return _dn(a[0] - b[1]), _up(a[1] - b[0])


def _i_neg(a):
    return -a[1], -a[0]


def _i_mul(a, b):
    p1, p2, p3, p4 = a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]
    return (
        _dn(np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))),
        _up(np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))),
    )


def _i_sqr(a):
    lo, hi = a
    m = np.maximum(np.abs(lo), np.abs(hi))
    mn = np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))
    return np.maximum(_dn(mn * mn), 0.0), _up(m * m)


def _i_scale(a, c):
    """``c * a`` for a float constant ``c`` (exact as a double)."""
    p, q = a[0] * c, a[1] * c
    return _dn(np.minimum(p, q)), _up(np.maximum(p, q))


def _i_div(a, b):
    blo, bhi = b
    if np.any((blo <= 0) & (bhi >= 0)):
        raise _NotEnclosable("division by an interval that contains 0")
    r = (_dn(1.0 / bhi), _up(1.0 / blo))
    # 1/b rounded outward, then a * (1/b) rounded outward: encloses a/b
    return _i_mul(a, r)


def _i_divk(a, k):
    """``a / k`` for a positive integer ``k``."""
    return _dn(a[0] / k), _up(a[1] / k)


def _i_abs(a):
    lo, hi = a
    mn = np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))
    return mn, np.maximum(np.abs(lo), np.abs(hi))


def _i_trig(a, phase):
    """``sin(a + phase)`` for phase 0 (sin) or pi/2 (cos, evaluated with np.cos)."""
    lo, hi = np.broadcast_arrays(*a)
    f = np.sin if phase == 0 else np.cos
    v1, v2 = f(lo), f(hi)
    mn = np.minimum(v1, v2) - _LIBM
    mx = np.maximum(v1, v2) + _LIBM
    # maxima of sin(x + phase) at x = pi/2 - phase + 2 k pi, minima at -pi/2 - phase + 2 k pi; the
    # endpoints are widened by 1e-9 (1 + |x|) for the test so that rounding can only add extrema
    d = 1e-9 * (1.0 + np.maximum(np.abs(lo), np.abs(hi)))
    lw, hw = lo - d, hi + d
    two_pi = 2.0 * math.pi
    cmax = 0.5 * math.pi - (0.0 if phase == 0 else 0.5 * math.pi)
    cmin = cmax - math.pi
    has_max = np.floor((hw - cmax) / two_pi) * two_pi + cmax >= lw
    has_min = np.floor((hw - cmin) / two_pi) * two_pi + cmin >= lw
    wide = ((hi - lo) >= 6.0) | ~np.isfinite(hi - lo)
    mx = np.where(has_max | wide, 1.0, np.minimum(mx, 1.0))
    mn = np.where(has_min | wide, -1.0, np.maximum(mn, -1.0))
    return mn, mx


def _i_exp(a):
    lo, hi = a
    return np.maximum(_dn(np.exp(lo) * (1.0 - _LIBM)), 0.0), _up(np.exp(hi) * (1.0 + _LIBM))


def _i_log(a):
    lo, hi = a
    if np.any(lo <= 0):
        raise _NotEnclosable("log of an interval that reaches 0")
    l1, l2 = np.log(lo), np.log(hi)
    return _dn(l1 - _LIBM * (1.0 + np.abs(l1))), _up(l2 + _LIBM * (1.0 + np.abs(l2)))


def _i_sqrt(a):
    lo, hi = a
    if np.any(lo < 0):
        raise _NotEnclosable("sqrt of an interval that reaches below 0")
    return np.maximum(_dn(np.sqrt(lo)), 0.0), _up(np.sqrt(hi))


def _i_tanh(a):
    lo, hi = a
    return np.maximum(np.tanh(lo) - _LIBM, -1.0), np.minimum(np.tanh(hi) + _LIBM, 1.0)


def _zero_like(a):
    z = np.zeros_like(np.asarray(a[0], dtype=float))
    return z, z.copy()


class _TS:
    """A truncated Taylor series with interval coefficients over ``B`` boxes (see the section comment)."""

    __slots__ = ("c",)
    __array_priority__ = 1000

    def __init__(self, coeffs):
        self.c = list(coeffs)

    # -- construction --------------------------------------------------------------------
    @staticmethod
    def const(value, order, like):
        v = float(value)
        z = np.zeros_like(like)
        return _TS([(z + v, z + v)] + [(z, z.copy()) for _ in range(order)])

    @property
    def order(self):
        return len(self.c) - 1

    def _coerce(self, other):
        if isinstance(other, _TS):
            return other
        if isinstance(other, (bool, np.bool_)):
            raise _NotEnclosable("boolean operand")
        if isinstance(other, (int, float, np.integer, np.floating)) and np.isfinite(other):
            return _TS.const(other, self.order, self.c[0][0])
        raise _NotEnclosable(f"operand of type {type(other).__name__}")

    # -- arithmetic ----------------------------------------------------------------------
    def __add__(self, other):
        if isinstance(other, (int, float, np.integer, np.floating)) and not isinstance(other, (bool, np.bool_)):
            v = float(other)
            return _TS([_i_add(self.c[0], (v, v))] + self.c[1:])
        o = self._coerce(other)
        K = min(len(self.c), len(o.c))
        return _TS([_i_add(self.c[i], o.c[i]) for i in range(K)])

    __radd__ = __add__

    def __neg__(self):
        return _TS([_i_neg(a) for a in self.c])

    def __pos__(self):
        return self

    def __sub__(self, other):
        return self + (-self._coerce(other))

    def __rsub__(self, other):
        return (-self) + other

    def __mul__(self, other):
        if isinstance(other, (int, float, np.integer, np.floating)) and not isinstance(other, (bool, np.bool_)):
            v = float(other)
            if not np.isfinite(v):
                raise _NotEnclosable("non-finite constant")
            return _TS([_i_scale(a, v) for a in self.c])
        o = self._coerce(other)
        a, b = self.c, o.c
        K = min(len(a), len(b))
        out = []
        for k in range(K):
            acc = _i_mul(a[0], b[k])
            for j in range(1, k + 1):
                acc = _i_add(acc, _i_mul(a[j], b[k - j]))
            out.append(acc)
        return _TS(out)

    __rmul__ = __mul__

    def _square(self):
        a = self.c
        out = []
        for k in range(len(a)):
            acc = None
            for j in range((k + 1) // 2):
                t = _i_scale(_i_mul(a[j], a[k - j]), 2.0)
                acc = t if acc is None else _i_add(acc, t)
            if k % 2 == 0:
                t = _i_sqr(a[k // 2])
                acc = t if acc is None else _i_add(acc, t)
            out.append(acc)
        return _TS(out)

    def _recip_div(self, num):
        """``num / self`` (series division)."""
        b = self.c
        a = num.c
        K = min(len(a), len(b))
        q = []
        for k in range(K):
            acc = a[k]
            for j in range(1, k + 1):
                acc = _i_sub(acc, _i_mul(b[j], q[k - j]))
            q.append(_i_div(acc, b[0]))
        return _TS(q)

    def __truediv__(self, other):
        if isinstance(other, (int, float, np.integer, np.floating)) and not isinstance(other, (bool, np.bool_)):
            v = float(other)
            if v == 0 or not np.isfinite(v):
                raise _NotEnclosable("division by zero")
            return _TS([_i_div(a, (v, v)) for a in self.c])
        return self._coerce(other)._recip_div(self)

    def __rtruediv__(self, other):
        return self._recip_div(self._coerce(other))

    def __pow__(self, e):
        if isinstance(e, (int, np.integer)) or (isinstance(e, float) and float(e).is_integer() and abs(e) <= 64):
            e = int(e)
            if e == 0:
                return _TS.const(1.0, self.order, self.c[0][0])
            if e < 0:
                return 1.0 / (self ** (-e))
            result, base = None, self
            while e:
                if e & 1:
                    result = base if result is None else result * base
                e >>= 1
                if e:
                    base = base._square()
            return result
        if isinstance(e, float) and e == 0.5:
            return self.sqrt()
        raise _NotEnclosable(f"power {e!r}")

    # -- elementary functions ------------------------------------------------------------
    def sincos(self):
        a = self.c
        s, c = [_i_trig(a[0], 0)], [_i_trig(a[0], 1)]
        for k in range(1, len(a)):
            ss = cc = None
            for j in range(1, k + 1):
                ja = _i_scale(a[j], float(j))
                ts, tc = _i_mul(ja, c[k - j]), _i_mul(ja, s[k - j])
                ss = ts if ss is None else _i_add(ss, ts)
                cc = tc if cc is None else _i_add(cc, tc)
            s.append(_i_divk(ss, k))
            c.append(_i_neg(_i_divk(cc, k)))
        return _TS(s), _TS(c)

    def exp(self):
        a = self.c
        e = [_i_exp(a[0])]
        for k in range(1, len(a)):
            acc = None
            for j in range(1, k + 1):
                t = _i_mul(_i_scale(a[j], float(j)), e[k - j])
                acc = t if acc is None else _i_add(acc, t)
            e.append(_i_divk(acc, k))
        return _TS(e)

    def log(self):
        a = self.c
        lg = [_i_log(a[0])]
        for k in range(1, len(a)):
            acc = a[k]
            for j in range(1, k):
                acc = _i_sub(acc, _i_divk(_i_mul(_i_scale(lg[j], float(j)), a[k - j]), k))
            lg.append(_i_div(acc, a[0]))
        return _TS(lg)

    def sqrt(self):
        a = self.c
        r = [_i_sqrt(a[0])]
        if len(a) > 1 and np.any(r[0][0] <= 0):
            raise _NotEnclosable("sqrt of a series at 0")
        for k in range(1, len(a)):
            acc = a[k]
            for j in range(1, k):
                acc = _i_sub(acc, _i_mul(r[j], r[k - j]))
            r.append(_i_div(acc, _i_scale(r[0], 2.0)))
        return _TS(r)

    def tanh(self):
        a = self.c
        t = [_i_tanh(a[0])]
        w = []  # w = 1 - t^2
        for k in range(1, len(a)):
            m = k - 1
            acc = None
            for j in range(m + 1):
                p = _i_sqr(t[j]) if j == m - j else _i_mul(t[j], t[m - j])
                acc = p if acc is None else _i_add(acc, p)
            w.append(_i_sub((1.0, 1.0), acc) if m == 0 else _i_neg(acc))
            s = None
            for j in range(1, k + 1):
                p = _i_mul(_i_scale(a[j], float(j)), w[k - j])
                s = p if s is None else _i_add(s, p)
            t.append(_i_divk(s, k))
        return _TS(t)

    def __abs__(self):
        lo, hi = self.c[0]
        if len(self.c) == 1:
            return _TS([_i_abs(self.c[0])])
        if np.all(lo > 0):
            return self
        if np.all(hi < 0):
            return -self
        raise _NotEnclosable("abs of a series whose value reaches 0")

    # -- numpy and Python protocols ------------------------------------------------------
    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        if method != "__call__" or kwargs:
            raise _NotEnclosable(f"numpy ufunc {ufunc.__name__}.{method}")
        name = ufunc.__name__
        unary = {
            "sin": lambda x: x.sincos()[0],
            "cos": lambda x: x.sincos()[1],
            "exp": lambda x: x.exp(),
            "log": lambda x: x.log(),
            "sqrt": lambda x: x.sqrt(),
            "tanh": lambda x: x.tanh(),
            "absolute": abs,
            "negative": lambda x: -x,
            "positive": lambda x: x,
            "square": lambda x: x._square(),
            "tan": lambda x: (lambda sc: sc[0] / sc[1])(x.sincos()),
        }
        if name in unary and len(inputs) == 1:
            return unary[name](inputs[0])
        binary = {
            "add": lambda x, y: x + y,
            "subtract": lambda x, y: x - y,
            "multiply": lambda x, y: x * y,
            "true_divide": lambda x, y: x / y,
            "divide": lambda x, y: x / y,
            "power": lambda x, y: x**y,
        }
        if name in binary and len(inputs) == 2:
            x, y = inputs
            if not isinstance(x, _TS):
                x = y._coerce(x)
            return binary[name](x, y)
        raise _NotEnclosable(f"numpy function {name}")

    def __float__(self):
        raise _NotEnclosable("float() of an interval series (math.* functions are not enclosed; use np.*)")

    def __bool__(self):
        raise _NotEnclosable("a comparison or branch on the state")

    def __lt__(self, other):
        raise _NotEnclosable("comparison")

    __le__ = __gt__ = __ge__ = __lt__

    def __index__(self):
        raise _NotEnclosable("index")


def _eval_series(f, xs, us, n):
    """``f`` on lists of :class:`_TS` (state ``xs``, input ``us``): the list of its ``n`` component series."""
    x = np.empty(len(xs), dtype=object)
    for i, v in enumerate(xs):
        x[i] = v
    u = np.empty(len(us), dtype=object)
    for i, v in enumerate(us):
        u[i] = v
    try:
        with np.errstate(all="ignore"):
            out = f(x, u)
    except _NotEnclosable:
        raise
    except Exception as exc:  # noqa: BLE001 - anything the overloading cannot follow
        raise _NotEnclosable(f"{type(exc).__name__}: {exc}") from None
    out = np.asarray(out, dtype=object).reshape(-1)
    if out.shape[0] != n:
        raise _NotEnclosable("the drift returned the wrong number of components")
    res = []
    for v in out:
        if isinstance(v, _TS):
            res.append(v)
        else:
            res.append(xs[0]._coerce(float(v)) if np.isscalar(v) else xs[0]._coerce(v))
    for v in res:
        for cf in v.c:
            if not all(np.all(np.isfinite(a)) for a in cf):
                raise _NotEnclosable("the interval evaluation of the drift overflowed")
    return res


# running floating-point error analysis of one drift evaluation: value enclosure + error bound
_UNIT = 2.0**-53
#: absolute error bound of the sine / cosine the kernels call (libm, and the lanes' vsin / vcos:
#: derivation in docs/integration_error.md, measured 4.4e-16, asserted <= 1e-14 in the tests)
_TRIG_ERR = 1e-14


def _mag(v):
    return np.maximum(np.abs(v[0]), np.abs(v[1]))


class _RE:
    """A drift node: enclosure ``v`` of its exact value and a bound ``e`` of the computed value's error."""

    __slots__ = ("v", "e")
    __array_priority__ = 1000

    def __init__(self, v, e):
        self.v = v
        self.e = e

    def _co(self, o):
        if isinstance(o, _RE):
            return o
        if isinstance(o, (int, float, np.integer, np.floating)) and not isinstance(o, (bool, np.bool_)):
            c = float(o)
            if not np.isfinite(c):
                raise _NotEnclosable("non-finite constant")
            z = np.zeros_like(self.e)
            # a constant may itself be a float expression of literals (10.0 / 3.0): 4 roundings
            return _RE((z + c, z + c), z + 4.0 * _UNIT * abs(c))
        raise _NotEnclosable(f"operand of type {type(o).__name__}")

    def _rnd(self, v, e):
        return _RE(v, _up(e + _UNIT * (_mag(v) + e)))

    def __add__(self, o):
        o = self._co(o)
        return self._rnd(_i_add(self.v, o.v), self.e + o.e)

    __radd__ = __add__

    def __sub__(self, o):
        o = self._co(o)
        return self._rnd(_i_sub(self.v, o.v), self.e + o.e)

    def __rsub__(self, o):
        return self._co(o) - self

    def __neg__(self):
        return _RE(_i_neg(self.v), self.e)

    def __pos__(self):
        return self

    def __mul__(self, o):
        o = self._co(o)
        return self._rnd(_i_mul(self.v, o.v), _mag(self.v) * o.e + _mag(o.v) * self.e + self.e * o.e)

    __rmul__ = __mul__

    def __truediv__(self, o):
        o = self._co(o)
        mig = _i_abs(o.v)[0] - o.e
        if np.any(mig <= 0):
            raise _NotEnclosable("division by a value that may be 0")
        q = _i_div(self.v, o.v)
        return self._rnd(q, (self.e + _mag(q) * o.e) / mig * (1 + 4 * _UNIT))

    def __rtruediv__(self, o):
        return self._co(o) / self

    def __pow__(self, e):
        if isinstance(e, (int, np.integer)) or (isinstance(e, float) and float(e).is_integer() and abs(e) <= 64):
            e = int(e)
            if e == 0:
                return self._co(1.0)
            if e < 0:
                return 1.0 / (self ** (-e))
            r = self
            for _ in range(e - 1):
                r = r * self
            return r
        if isinstance(e, float) and e == 0.5:
            return self._f("sqrt")
        raise _NotEnclosable(f"power {e!r}")

    def __abs__(self):
        return _RE(_i_abs(self.v), self.e)

    def _f(self, name):
        v, e = self.v, self.e
        if name in ("sin", "cos"):
            return _RE(_i_trig(v, 0 if name == "sin" else 1), e + _TRIG_ERR)
        if name == "tanh":
            return _RE(_i_tanh(v), e + _LIBM + _UNIT)
        if name == "exp":
            r = _i_exp(_i_add(v, (-e, e)))
            return _RE(_i_exp(v), _up(_mag(r) * (np.expm1(e) * (1 + 4 * _UNIT) + 2 * _LIBM)))
        if name == "sqrt":
            r = _i_sqrt(v)
            mig = r[0]
            err = np.where(mig > 0, e / np.maximum(mig, 1e-300), np.sqrt(e))
            return _RE(r, _up(np.minimum(err, np.sqrt(e)) + _UNIT * _mag(r)))
        if name == "log":
            mig = v[0] - e
            if np.any(mig <= 0):
                raise _NotEnclosable("log near 0")
            r = _i_log(v)
            return _RE(r, _up(e / mig * (1 + 4 * _UNIT) + 2 * _LIBM * (1 + _mag(r))))
        raise _NotEnclosable(name)

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        if method != "__call__" or kwargs:
            raise _NotEnclosable(f"numpy ufunc {ufunc.__name__}.{method}")
        name = ufunc.__name__
        if len(inputs) == 1 and name in ("sin", "cos", "tanh", "exp", "sqrt", "log"):
            return inputs[0]._f(name)
        if len(inputs) == 1 and name in ("absolute", "negative", "positive", "square"):
            x = inputs[0]
            return {"absolute": abs, "negative": _RE.__neg__, "positive": _RE.__pos__, "square": lambda y: y * y}[name](
                x
            )
        if len(inputs) == 2 and name in ("add", "subtract", "multiply", "true_divide", "divide", "power"):
            x, y = inputs
            if not isinstance(x, _RE):
                x = y._co(x)
            return {
                "add": _RE.__add__,
                "subtract": _RE.__sub__,
                "multiply": _RE.__mul__,
                "true_divide": _RE.__truediv__,
                "divide": _RE.__truediv__,
                "power": _RE.__pow__,
            }[name](x, y)
        raise _NotEnclosable(f"numpy function {name}")

    def __float__(self):
        raise _NotEnclosable("float()")

    def __bool__(self):
        raise _NotEnclosable("a comparison or branch on the state")

    def __lt__(self, other):
        raise _NotEnclosable("comparison")

    __le__ = __gt__ = __ge__ = __lt__


def _eval_objects(f, xs, us, n):
    x = np.empty(len(xs), dtype=object)
    for i, v in enumerate(xs):
        x[i] = v
    u = np.empty(len(us), dtype=object)
    for i, v in enumerate(us):
        u[i] = v
    try:
        with np.errstate(all="ignore"):
            out = f(x, u)
    except _NotEnclosable:
        raise
    except Exception as exc:  # noqa: BLE001 - anything the overloading cannot follow
        raise _NotEnclosable(f"{type(exc).__name__}: {exc}") from None
    out = np.asarray(out, dtype=object).reshape(-1)
    if out.shape[0] != n:
        raise _NotEnclosable("the drift returned the wrong number of components")
    return [
        v if isinstance(v, type(xs[0])) else xs[0]._co(v) if isinstance(xs[0], _RE) else xs[0]._coerce(v) for v in out
    ]


# ----------------------------------------------------------------------------------------------
# the rigorous bound: a-priori enclosures, contraction rate, local-error constant, rounding
# ----------------------------------------------------------------------------------------------
#: order of the propagated Dormand--Prince solution; the local error is O(h^(ORDER+1))
_RK_ORDER = 5


def _rational_iv(fr):
    v = float(fr)
    return (_dn(v), _up(v)) if v != fr else (v, v)


def _dp_tableau():
    """Exact rational Butcher tableau of Dormand--Prince 5(4) (propagated 5th-order weights)."""
    A = [
        [],
        [F(1, 5)],
        [F(3, 40), F(9, 40)],
        [F(44, 45), F(-56, 15), F(32, 9)],
        [F(19372, 6561), F(-25360, 2187), F(64448, 6561), F(-212, 729)],
        [F(9017, 3168), F(-355, 33), F(46732, 5247), F(49, 176), F(-5103, 18656)],
    ]
    b = [F(35, 384), F(0), F(500, 1113), F(125, 192), F(-2187, 6784), F(11, 84)]
    return A, b


def _box_ts(lo, hi, order):
    z = np.zeros_like(lo)
    return _TS([(lo, hi)] + [(z, z) for _ in range(order)])


def _flow_coeffs(f, Xlo, Xhi, Ulo, Uhi, order):
    """Interval enclosures of the Taylor coefficients ``x_k = xi^(k)(0) / k!`` (k <= order) of the exact
    solution from any ``x(0)`` in the boxes ``[Xlo, Xhi]`` (shape (n, B)) under inputs in ``[Ulo, Uhi]``."""
    n = Xlo.shape[0]
    coeffs = [[(Xlo[i], Xhi[i])] for i in range(n)]
    m = Ulo.shape[0]
    for k in range(order):
        xs = [_TS(coeffs[i]) for i in range(n)]
        us = [_box_ts(Ulo[j], Uhi[j], k) for j in range(m)]
        F = _eval_series(f, xs, us, n)
        for i in range(n):
            coeffs[i].append(_i_divk(F[i].c[k], k + 1))
    return coeffs


def _rk_coeffs(f, Ylo, Yhi, Ulo, Uhi, hmax, order):
    """Interval enclosures of the Taylor coefficients ``0..order`` in ``theta`` of one Dormand--Prince step
    ``Psi_theta(y)`` from ``y`` in the boxes, expanded at every base point ``theta_0 in [0, hmax]``
    (``hmax = 0``: at ``theta_0 = 0``), and the hulls of the stage points (shape (n, B) each)."""
    A, b = _dp_tableau()
    n, B = Ylo.shape
    m = Ulo.shape[0]
    z = np.zeros(B)
    theta = _TS([(z, z + hmax), (z + 1.0, z + 1.0)] + [(z, z) for _ in range(order - 1)])
    ys = [_box_ts(Ylo[i], Yhi[i], order) for i in range(n)]
    us = [_box_ts(Ulo[j], Uhi[j], order) for j in range(m)]
    ks = []
    zlo, zhi = Ylo.copy(), Yhi.copy()
    for s in range(6):
        if s == 0:
            zs = ys
        else:
            zs = []
            for i in range(n):
                acc = None
                for j, a in enumerate(A[s]):
                    t = _ts_iv_scale(ks[j][i], _rational_iv(a))
                    acc = t if acc is None else acc + t
                zs.append(ys[i] + theta * acc)
            for i in range(n):
                zlo[i] = np.minimum(zlo[i], zs[i].c[0][0])
                zhi[i] = np.maximum(zhi[i], zs[i].c[0][1])
        ks.append(_eval_series(f, zs, us, n))
    psi = []
    for i in range(n):
        acc = None
        for j, bj in enumerate(b):
            if bj == 0:
                continue
            t = _ts_iv_scale(ks[j][i], _rational_iv(bj))
            acc = t if acc is None else acc + t
        psi.append(ys[i] + theta * acc)
    return [p.c for p in psi], (zlo, zhi)


def _ts_iv_scale(ts, iv):
    return _TS([_i_mul(a, iv) for a in ts.c])


def _jacobian_boxes(f, Xlo, Xhi, Ulo, Uhi):
    """Interval Jacobian ``df_i/dx_j`` over each box: arrays ``(n, n, B)`` lo and hi (forward mode, order 1)."""
    n, B = Xlo.shape
    m = Ulo.shape[0]
    Jlo = np.empty((n, n, B))
    Jhi = np.empty((n, n, B))
    z = np.zeros(B)
    for j in range(n):
        xs = [_TS([(Xlo[i], Xhi[i]), (z + (1.0 if i == j else 0.0), z + (1.0 if i == j else 0.0))]) for i in range(n)]
        us = [_box_ts(Ulo[l], Uhi[l], 1) for l in range(m)]
        F = _eval_series(f, xs, us, n)
        for i in range(n):
            Jlo[i, j], Jhi[i, j] = F[i].c[1]
    return Jlo, Jhi


def _drift_boxes(f, Xlo, Xhi, Ulo, Uhi):
    n = Xlo.shape[0]
    F = _eval_series(
        f, [_box_ts(Xlo[i], Xhi[i], 0) for i in range(n)], [_box_ts(Ulo[j], Uhi[j], 0) for j in range(Ulo.shape[0])], n
    )
    return np.array([v.c[0][0] for v in F]), np.array([v.c[0][1] for v in F])


def _picard(f, Slo, Shi, Ulo, Uhi, h, iters=12):
    """A-priori enclosures ``E`` with ``S + [0, h] f(E) subset E`` (then every solution from ``S`` stays in
    ``E`` on ``[0, h]``): ``(Elo, Ehi, ok)`` per box."""
    Flo, Fhi = _drift_boxes(f, Slo, Shi, Ulo, Uhi)
    Elo = _dn(Slo + np.minimum(0.0, h * Flo))
    Ehi = _up(Shi + np.maximum(0.0, h * Fhi))
    w = Ehi - Elo
    Elo, Ehi = Elo - 0.1 * w - 1e-12, Ehi + 0.1 * w + 1e-12
    ok = np.zeros(Slo.shape[1], dtype=bool)
    for _ in range(iters):
        try:
            Flo, Fhi = _drift_boxes(f, Elo, Ehi, Ulo, Uhi)
        except _NotEnclosable:
            raise
        Nlo = _dn(Slo + np.minimum(0.0, _dn(h * Flo)))
        Nhi = _up(Shi + np.maximum(0.0, _up(h * Fhi)))
        inside = np.all((Nlo >= Elo) & (Nhi <= Ehi), axis=0)
        ok |= inside
        # validated boxes keep their (valid) contracted enclosure; the others are widened
        w = Nhi - Nlo
        Elo = np.where(inside, Nlo, np.minimum(Elo, Nlo - 0.2 * w - 1e-12))
        Ehi = np.where(inside, Nhi, np.maximum(Ehi, Nhi + 0.2 * w + 1e-12))
        if np.all(ok):
            break
    return Elo, Ehi, ok


def _sign_vectors(n):
    return np.array([(1.0,) + s for s in itertools.product((-1.0, 1.0), repeat=n - 1)])


def _pnorm_of_box(P, v, S=None):
    """``max ||w||_P`` over ``|w| <= v`` (componentwise): ``sqrt(max_s (s o v)^T P (s o v))``."""
    S = _sign_vectors(P.shape[0]) if S is None else S
    W = S * v[None, :]
    return float(np.sqrt(max(np.max(np.einsum("ki,ij,kj->k", W, P, W)), 0.0)) * (1 + 1e-12))


def _contraction_options(Jlo, Jhi):
    """Rigorous rates ``c`` with ``||d(t)|| <= e^{-c t} ||d(0)||`` for ``d' = J(t) d``, ``J(t)`` in the interval
    matrix ``[Jlo, Jhi]``: ``[("inf", c, None), ("P", c, P)]`` (the P-norm option when an LMI gives one)."""

    n = Jlo.shape[0]
    # infinity-norm logarithmic norm: mu_inf(J) = max_i (J_ii + sum_{j != i} |J_ij|)
    absJ = np.maximum(np.abs(Jlo), np.abs(Jhi))
    mu = max(float(Jhi[i, i]) + float(sum(absJ[i, j] for j in range(n) if j != i)) for i in range(n))
    opts = [("inf", -_up(mu) - 1e-12 * (1.0 + abs(mu)), np.eye(n))]
    free = [(i, j) for i in range(n) for j in range(n) if Jhi[i, j] > Jlo[i, j]]
    if len(free) > 12:
        return opts
    V = np.empty((2 ** len(free), n, n))
    for t, choice in enumerate(itertools.product((0, 1), repeat=len(free))):
        M = Jlo.copy()
        for (i, j), c in zip(free, choice):
            if c:
                M[i, j] = Jhi[i, j]
        V[t] = M
    Jc = 0.5 * (Jlo + Jhi)

    def rate(P):
        Lc = np.linalg.cholesky(P)
        Li = np.linalg.inv(Lc)
        M = -(np.einsum("ij,vjk->vik", P, V))
        M = 0.5 * (M + np.transpose(M, (0, 2, 1)))
        W = np.einsum("ij,vjk,lk->vil", Li, M, Li)
        return float(np.min(np.linalg.eigvalsh(W)[:, 0]))

    def from_params(th):
        L = np.zeros((n, n))
        L[np.tril_indices(n)] = th
        L[np.diag_indices(n)] = np.exp(L[np.diag_indices(n)])
        return L @ L.T

    starts = [np.eye(n)]
    try:
        if np.all(np.linalg.eigvals(Jc).real < 0):
            Pl = sla.solve_continuous_lyapunov(Jc.T, -np.eye(n))
            Pl = 0.5 * (Pl + Pl.T)
            if np.all(np.linalg.eigvalsh(Pl) > 0):
                starts.append(Pl / np.trace(Pl) * n)
    except (np.linalg.LinAlgError, ValueError):
        pass
    best_c, best_P = -np.inf, None
    for P0 in starts:
        L0 = np.linalg.cholesky(P0)
        th0 = L0[np.tril_indices(n)].copy()
        d = np.diag_indices(n)
        Ld = L0.copy()
        Ld[d] = np.log(np.diag(L0))
        th0 = Ld[np.tril_indices(n)]
        try:
            res = minimize(
                lambda th: -rate(from_params(th)),
                th0,
                method="Nelder-Mead",
                options={"maxiter": 60 * n * n, "xatol": 1e-4, "fatol": 1e-7},
            )
            P = from_params(res.x)
        except (np.linalg.LinAlgError, ValueError):
            continue
        P = 0.5 * (P + P.T)
        c = rate(P)
        if c > best_c:
            best_c, best_P = c, P
    if best_P is not None:
        # floating-point eigenvalues: subtract a margin far above their rounding error
        scale = float(np.max(np.abs(V)) * np.max(np.abs(best_P)) / np.min(np.linalg.eigvalsh(best_P)))
        opts.append(("P", best_c - 1e-9 * (1.0 + scale), best_P))
    return opts


def _apriori(f, Slo, Shi, Ulo, Uhi, h, k=4, iters=12):
    """High-order a-priori enclosures (Nedialkov, Jackson and Pryce 2001): boxes ``E`` with
    ``S + sum_{j<k} [0,h]^j x_j(S) + [0,h]^k x_k(E) subset E``; then every solution from ``S`` stays in
    ``E`` on ``[0, h]``.  Returns ``(Elo, Ehi, ok)`` per box (``ok`` False where the test failed)."""
    n, B = Slo.shape
    cS = _flow_coeffs(f, Slo, Shi, Ulo, Uhi, k - 1)
    blo, bhi = Slo.copy(), Shi.copy()
    for i in range(n):
        acc = cS[i][0]
        for j in range(1, k):
            acc = _i_add(acc, _i_mul(cS[i][j], (0.0, _up(h**j))))
        blo[i], bhi[i] = acc
    Tk = (0.0, _up(h**k))
    w = bhi - blo
    Elo, Ehi = blo - 0.5 * w - 1e-9, bhi + 0.5 * w + 1e-9
    ok = np.zeros(B, dtype=bool)
    fin_lo, fin_hi = Elo.copy(), Ehi.copy()
    for _ in range(iters):
        try:
            cE = _flow_coeffs(f, Elo, Ehi, Ulo, Uhi, k)
        except _NotEnclosable:
            # the enclosures grew until the drift overflowed (or left its domain): not validated
            return fin_lo, fin_hi, np.zeros(B, dtype=bool)
        Nlo, Nhi = np.empty_like(Elo), np.empty_like(Ehi)
        for i in range(n):
            Nlo[i], Nhi[i] = _i_add((blo[i], bhi[i]), _i_mul(cE[i][k], Tk))
        inside = np.all((Nlo >= Elo) & (Nhi <= Ehi), axis=0) & ~ok
        fin_lo[:, inside] = Nlo[:, inside]
        fin_hi[:, inside] = Nhi[:, inside]
        ok |= inside
        if np.all(ok):
            break
        w = Nhi - Nlo
        Elo = np.where(ok, fin_lo, np.minimum(Elo, Nlo - 0.3 * w - 1e-9))
        Ehi = np.where(ok, fin_hi, np.maximum(Ehi, Nhi + 0.3 * w + 1e-9))
    return fin_lo, fin_hi, ok


def _partition(lo, hi, counts):
    """Sub-boxes of the box ``[lo, hi]`` (``counts[i]`` pieces along axis i): ``(Slo, Shi)`` of shape (n, B)."""
    axes = [np.linspace(l, h, c + 1) for l, h, c in zip(lo, hi, counts)]
    grids_lo = np.meshgrid(*[a[:-1] for a in axes], indexing="ij")
    grids_hi = np.meshgrid(*[a[1:] for a in axes], indexing="ij")
    Slo = np.array([g.reshape(-1) for g in grids_lo])
    Shi = np.array([g.reshape(-1) for g in grids_hi])
    # neighbouring pieces share their faces exactly (same linspace values), so they cover [lo, hi]
    return Slo, Shi


def _input_boxes(U):
    """Boxes covering the inputs ``U`` (k, m): each input itself for k <= 8, else a split of their hull."""
    if U.shape[1] == 0:
        return np.zeros((0, 1)), np.zeros((0, 1))
    if U.shape[0] <= 8:
        return U.T.copy(), U.T.copy()
    lo, hi = U.min(axis=0), U.max(axis=0)
    counts = [4 if h > l else 1 for l, h in zip(lo, hi)]
    while np.prod(counts) > 16:
        counts[int(np.argmax(counts))] //= 2
    return _partition(lo, hi, counts)


# affine Taylor series: every coefficient is an affine form  c + sum_p G[p] eps_p + [-e, e]  over the noise
# symbols eps_p in [-1, 1] of a box (one per state / input direction), so that the linear dependence on the
# position inside a box cancels exactly (the interval version loses it at every RK stage)
def _a_mag(a):
    c, G, e = a
    return _up(np.abs(c) + np.sum(np.abs(G), axis=0) + e)


def _a_rad(a):
    return _up(np.sum(np.abs(a[1]), axis=0) + a[2])


def _a_rnd(c, G, e, extra):
    """Attach the rounding error of computing ``c`` and ``G`` (``extra``: sum of the magnitudes involved)."""
    return c, G, _up(e + 4.0 * _UNIT * extra + 1e-300)


def _a_add(a, b):
    c, G = a[0] + b[0], a[1] + b[1]
    return _a_rnd(c, G, a[2] + b[2], np.abs(c) + np.sum(np.abs(G), axis=0))


def _a_neg(a):
    return -a[0], -a[1], a[2]


def _a_sub(a, b):
    return _a_add(a, _a_neg(b))


def _a_scale(a, v):
    c, G = a[0] * v, a[1] * v
    return _a_rnd(c, G, abs(v) * a[2], np.abs(c) + np.sum(np.abs(G), axis=0))


def _a_scale_iv(a, iv):
    lo, hi = iv
    m = 0.5 * (lo + hi)
    r = _up(0.5 * (hi - lo) + _UNIT * abs(m))
    c, G = a[0] * m, a[1] * m
    return _a_rnd(c, G, abs(m) * a[2] + r * _a_mag(a), np.abs(c) + np.sum(np.abs(G), axis=0))


def _a_mul(a, b):
    c1, G1, e1 = a
    c2, G2, e2 = b
    c = c1 * c2
    G = c1 * G2 + c2 * G1
    R1, R2 = _a_rad(a), _a_rad(b)
    a1, a2 = np.abs(c1), np.abs(c2)
    e = a1 * e2 + a2 * e1 + R1 * R2
    # |c1 c2| + sum |c1 G2| + |c2 G1| <= |c1| (|c2| + R2) + |c2| R1
    return _a_rnd(c, G, e, a1 * (a2 + R2) + a2 * R1)


def _a_divk(a, k):
    c, G = a[0] / k, a[1] / k
    return _a_rnd(c, G, a[2] / k, np.abs(c) + np.sum(np.abs(G), axis=0))


def _a_nonlin(a, v0, d1, d2max, libm):
    """``g(a)`` by its linearisation at the centre: ``g(c) + g'(c) (a - c)`` plus ``d2max R^2 / 2``."""
    c, G, e = a
    R = _a_rad(a)
    G2 = d1 * G
    err = np.abs(d1) * e + 0.5 * d2max * R * R + libm * (1.0 + np.abs(v0) + np.sum(np.abs(G), axis=0))
    return _a_rnd(v0, G2, err, np.abs(v0) + np.sum(np.abs(G2), axis=0))


class _AS:
    """Affine Taylor series (see the comment above); same protocol as :class:`_TS`."""

    __slots__ = ("c",)
    __array_priority__ = 1000

    def __init__(self, coeffs):
        self.c = list(coeffs)

    @property
    def order(self):
        return len(self.c) - 1

    def _zero(self):
        c, G, e = self.c[0]
        return np.zeros_like(c), np.zeros_like(G), np.zeros_like(e)

    def _coerce(self, o):
        if isinstance(o, _AS):
            return o
        if isinstance(o, (int, float, np.integer, np.floating)) and not isinstance(o, (bool, np.bool_)):
            v = float(o)
            if not np.isfinite(v):
                raise _NotEnclosable("non-finite constant")
            z = self._zero()
            return _AS([(z[0] + v, z[1], z[2])] + [self._zero() for _ in range(self.order)])
        raise _NotEnclosable(f"operand of type {type(o).__name__}")

    _co = _coerce

    def __add__(self, o):
        o = self._coerce(o)
        K = min(len(self.c), len(o.c))
        return _AS([_a_add(self.c[i], o.c[i]) for i in range(K)])

    __radd__ = __add__

    def __neg__(self):
        return _AS([_a_neg(a) for a in self.c])

    def __pos__(self):
        return self

    def __sub__(self, o):
        return self + (-self._coerce(o))

    def __rsub__(self, o):
        return (-self) + o

    def __mul__(self, o):
        if isinstance(o, (int, float, np.integer, np.floating)) and not isinstance(o, (bool, np.bool_)):
            v = float(o)
            if not np.isfinite(v):
                raise _NotEnclosable("non-finite constant")
            return _AS([_a_scale(a, v) for a in self.c])
        o = self._coerce(o)
        a, b = self.c, o.c
        K = min(len(a), len(b))
        out = []
        for k in range(K):
            acc = _a_mul(a[0], b[k])
            for j in range(1, k + 1):
                acc = _a_add(acc, _a_mul(a[j], b[k - j]))
            out.append(acc)
        return _AS(out)

    __rmul__ = __mul__

    def _square(self):
        return self * self

    def _recip0(self):
        c, G, e = self.c[0]
        R = _a_rad(self.c[0])
        mig = np.abs(c) - R
        if np.any(mig <= 0):
            raise _NotEnclosable("division by a value that may be 0")
        v0 = 1.0 / c
        return _a_nonlin(self.c[0], v0, -v0 * v0, 2.0 / mig**3, 4 * _UNIT)

    def _recip_div(self, num):
        b, a = self.c, num.c
        K = min(len(a), len(b))
        r0 = self._recip0()
        q = []
        for k in range(K):
            acc = a[k]
            for j in range(1, k + 1):
                acc = _a_sub(acc, _a_mul(b[j], q[k - j]))
            q.append(_a_mul(acc, r0))
        return _AS(q)

    def __truediv__(self, o):
        if isinstance(o, (int, float, np.integer, np.floating)) and not isinstance(o, (bool, np.bool_)):
            v = float(o)
            if v == 0 or not np.isfinite(v):
                raise _NotEnclosable("division by zero")
            iv = (_dn(1.0 / v), _up(1.0 / v))
            return _AS([_a_scale_iv(a, iv) for a in self.c])
        return self._coerce(o)._recip_div(self)

    def __rtruediv__(self, o):
        return self._recip_div(self._coerce(o))

    def __pow__(self, e):
        if isinstance(e, (int, np.integer)) or (isinstance(e, float) and float(e).is_integer() and abs(e) <= 64):
            e = int(e)
            if e == 0:
                return self._coerce(1.0)
            if e < 0:
                return 1.0 / (self ** (-e))
            r = self
            for _ in range(e - 1):
                r = r * self
            return r
        if isinstance(e, float) and e == 0.5:
            return self.sqrt()
        raise _NotEnclosable(f"power {e!r}")

    def sincos(self):
        a = self.c
        c0 = a[0][0]
        sc, cc = np.sin(c0), np.cos(c0)
        s = [_a_nonlin(a[0], sc, cc, 1.0, _LIBM)]
        c = [_a_nonlin(a[0], cc, -sc, 1.0, _LIBM)]
        for k in range(1, len(a)):
            ss = cs = None
            for j in range(1, k + 1):
                ja = _a_scale(a[j], float(j))
                t1, t2 = _a_mul(ja, c[k - j]), _a_mul(ja, s[k - j])
                ss = t1 if ss is None else _a_add(ss, t1)
                cs = t2 if cs is None else _a_add(cs, t2)
            s.append(_a_divk(ss, k))
            c.append(_a_neg(_a_divk(cs, k)))
        return _AS(s), _AS(c)

    def exp(self):
        a = self.c
        c0 = a[0][0]
        R = _a_rad(a[0])
        v = np.exp(c0)
        e = [_a_nonlin(a[0], v, v, v * np.exp(R), _LIBM * (1 + v))]
        for k in range(1, len(a)):
            acc = None
            for j in range(1, k + 1):
                t = _a_mul(_a_scale(a[j], float(j)), e[k - j])
                acc = t if acc is None else _a_add(acc, t)
            e.append(_a_divk(acc, k))
        return _AS(e)

    def tanh(self):
        a = self.c
        c0 = a[0][0]
        t0 = np.tanh(c0)
        t = [_a_nonlin(a[0], t0, 1.0 - t0 * t0, 0.7699, _LIBM)]
        w = []
        for k in range(1, len(a)):
            m = k - 1
            acc = None
            for j in range(m + 1):
                p = _a_mul(t[j], t[m - j])
                acc = p if acc is None else _a_add(acc, p)
            w.append(_a_sub(self._coerce(1.0).c[0], acc) if m == 0 else _a_neg(acc))
            s = None
            for j in range(1, k + 1):
                p = _a_mul(_a_scale(a[j], float(j)), w[k - j])
                s = p if s is None else _a_add(s, p)
            t.append(_a_divk(s, k))
        return _AS(t)

    def sqrt(self):
        a = self.c
        c0 = a[0][0]
        R = _a_rad(a[0])
        mig = c0 - R
        if np.any(mig <= 0):
            raise _NotEnclosable("sqrt near 0")
        r0 = np.sqrt(c0)
        r = [_a_nonlin(a[0], r0, 0.5 / r0, 0.25 * mig**-1.5, 2 * _UNIT)]
        inv2r0 = (2.0 * _AS([r[0]]))._recip0()
        for k in range(1, len(a)):
            acc = a[k]
            for j in range(1, k):
                acc = _a_sub(acc, _a_mul(r[j], r[k - j]))
            r.append(_a_mul(acc, inv2r0))
        return _AS(r)

    def log(self):
        a = self.c
        c0 = a[0][0]
        R = _a_rad(a[0])
        mig = c0 - R
        if np.any(mig <= 0):
            raise _NotEnclosable("log near 0")
        lg = [_a_nonlin(a[0], np.log(c0), 1.0 / c0, 1.0 / mig**2, _LIBM * (1 + np.abs(np.log(c0))))]
        inv = _AS([a[0]])._recip0()
        for k in range(1, len(a)):
            acc = a[k]
            for j in range(1, k):
                acc = _a_sub(acc, _a_divk(_a_mul(_a_scale(lg[j], float(j)), a[k - j]), k))
            lg.append(_a_mul(acc, inv))
        return _AS(lg)

    def __abs__(self):
        c, G, e = self.c[0]
        R = _a_rad(self.c[0])
        if np.all(c - R > 0):
            return self
        if np.all(c + R < 0):
            return -self
        raise _NotEnclosable("abs of a value that may be 0")

    __array_ufunc__ = _TS.__array_ufunc__
    __float__ = _TS.__float__
    __bool__ = _TS.__bool__
    __lt__ = __le__ = __gt__ = __ge__ = _TS.__lt__


def _aff_box(c, r, P0, P, order):
    """Affine series of the box ``c +- r`` (arrays (B,)) on noise symbol ``P0`` of ``P`` (``r = 0``: a point)."""
    B = c.shape[0]
    G = np.zeros((P, B))
    if P0 is not None:
        G[P0] = r
    z = (np.zeros(B), np.zeros((P, B)), np.zeros(B))
    return _AS([(c.copy(), G, np.zeros(B))] + [z for _ in range(order)])


def _aff_inputs(Xlo, Xhi, Ulo, Uhi, order, extra=0):
    """Affine series for the state boxes and the input boxes (one noise symbol per direction, ``extra`` more)."""
    n, m = Xlo.shape[0], Ulo.shape[0]
    P = n + m + extra
    xs = []
    for i in range(n):
        c = 0.5 * (Xlo[i] + Xhi[i])
        r = _up(np.maximum(Xhi[i] - c, c - Xlo[i]))
        xs.append(_aff_box(c, r, i, P, order))
    us = []
    for j in range(m):
        c = 0.5 * (Ulo[j] + Uhi[j])
        r = _up(np.maximum(Uhi[j] - c, c - Ulo[j]))
        us.append(_aff_box(c, r, n + j, P, order))
    return xs, us


def _aff_flow_coeffs(f, Xlo, Xhi, Ulo, Uhi, order):
    n = Xlo.shape[0]
    xs0, us0 = _aff_inputs(Xlo, Xhi, Ulo, Uhi, order)
    coeffs = [[xs0[i].c[0]] for i in range(n)]
    for k in range(order):
        xs = [_AS(coeffs[i]) for i in range(n)]
        us = [_AS(u.c[: k + 1]) for u in us0]
        F = _eval_series(f, xs, us, n)
        for i in range(n):
            coeffs[i].append(_a_divk(F[i].c[k], k + 1))
    return coeffs


def _aff_rk_coeffs(f, Ylo, Yhi, Ulo, Uhi, order, hmax=0.0):
    """Affine Taylor coefficients ``0..order`` in theta of one Dormand--Prince step from ``y`` in the boxes,
    expanded at ``theta_0 = 0`` (``hmax = 0``) or at every ``theta_0 in [0, hmax]`` (one more noise symbol)."""
    A, b = _dp_tableau()
    n = Ylo.shape[0]
    ys, us = _aff_inputs(Ylo, Yhi, Ulo, Uhi, order, extra=1 if hmax > 0 else 0)
    theta = None
    if hmax > 0:
        P = ys[0].c[0][1].shape[0]
        B = Ylo.shape[1]
        G = np.zeros((P, B))
        G[P - 1] = 0.5 * hmax
        one = (np.ones(B), np.zeros((P, B)), np.zeros(B))
        z = (np.zeros(B), np.zeros((P, B)), np.zeros(B))
        theta = _AS([(np.full(B, 0.5 * hmax), G, np.full(B, _UNIT * hmax)), one] + [z for _ in range(order - 1)])
    ks = []
    for s in range(6):
        if s == 0:
            zs = ys
        else:
            zs = []
            for i in range(n):
                acc = None
                for j, a in enumerate(A[s]):
                    t = _AS([_a_scale_iv(cf, _rational_iv(a)) for cf in ks[j][i].c])
                    acc = t if acc is None else acc + t
                # theta * acc; with theta = s exactly (theta_0 = 0) a shift of the coefficients
                zs.append(ys[i] + (_AS([acc._zero()] + acc.c[:-1]) if theta is None else theta * acc))
        ks.append(_eval_series(f, zs, us, n))
    psi = []
    for i in range(n):
        acc = None
        for j, bj in enumerate(b):
            if bj == 0:
                continue
            t = _AS([_a_scale_iv(cf, _rational_iv(bj)) for cf in ks[j][i].c])
            acc = t if acc is None else acc + t
        psi.append(ys[i] + (_AS([acc._zero()] + acc.c[:-1]) if theta is None else theta * acc))
    return [p.c for p in psi]


#: Taylor order of the local-error table: the powers h^6 .. h^(_TAB_ORDER - 1) get the affine
#: coefficients of Psi - Phi at theta = 0, h^_TAB_ORDER the Lagrange remainder over theta in [0, hmax]
_TAB_ORDER = 8
#: table cells per axis of the region, by state dimension
_CELLS = {1: 128, 2: 16, 3: 6, 4: 4}

#: the largest (estimated) working memory of one validated plan; above it the cells per axis are reduced (a coarser
#: table is still a bound), and a plan that does not fit with one cell is not built (the error is then an estimate)
PLAN_MAX_BYTES = 1 << 30


def plan_bytes(n: int, m: int, n_input_boxes: int, cells: int) -> int:
    """Estimated peak working memory (bytes) of :func:`_rigorous_plan` for ``cells`` per axis.

    The interval / affine Taylor series of every (cell, input box) pair (``order + 2`` coefficients, ``n + m + 2``
    noise symbols, a few dozen live temporaries) and the sign vectors of the P-norm (``2^(n-1)`` per pair).

    Parameters
    ----------
    n, m : int
        State and input dimensions.
    n_input_boxes : int
        Boxes covering the inputs (:func:`_input_boxes`).
    cells : int
        Cells per axis.

    Returns
    -------
    int
        Bytes (a Python int; nothing allocated).
    """
    boxes = int(cells) ** int(n) * max(1, int(n_input_boxes))
    series = boxes * n * (n + m + 2) * (_TAB_ORDER + 2) * 8 * 48
    signs = boxes * (1 << max(n - 1, 0)) * n * 8 * 3
    return int(series + signs)


def fit_cells(n: int, m: int, n_input_boxes: int, cells: int):
    """The most cells per axis (at most ``cells``) whose plan fits :data:`PLAN_MAX_BYTES`, or None.

    Parameters
    ----------
    n, m, n_input_boxes, cells : int
        As for :func:`plan_bytes`.

    Returns
    -------
    int or None
        Cells per axis; None when even one cell does not fit.
    """
    c = int(cells)
    while c > 1 and plan_bytes(n, m, n_input_boxes, c) > PLAN_MAX_BYTES:
        c -= 1
    return c if plan_bytes(n, m, n_input_boxes, c) <= PLAN_MAX_BYTES else None


def _pnorm_rows(P, V):
    """``max ||w||_P`` over ``|w| <= V[r]`` for every row ``r`` of ``V`` (rows: componentwise bounds)."""
    S = _sign_vectors(P.shape[0])
    W = S[None, :, :] * V[:, None, :]
    q = np.einsum("rki,ij,rkj->rk", W, P, W)
    return _up(np.sqrt(np.maximum(q.max(axis=1), 0.0)) * (1 + 1e-12))


def _rigorous_plan(f, n, U, Rlo, Rhi, hmax, bcap, tau, cells=None):
    """The data of the rigorous integration-error bound (method: docs/integration_error.md).

    Parameters
    ----------
    f : callable
        The drift ``f(x, u)`` (evaluated on interval / affine Taylor objects).
    n : int
    U : (k, m) array
        The inputs ``U_q``.
    Rlo, Rhi : (n,) arrays
        The region every computed state ``y_k`` must stay in (checked by the kernels).
    hmax : float
        Largest step.
    bcap : float
        Largest error bound allowed at any step (the cells are inflated by it).
    tau : float

    Returns
    -------
    dict
        ``ok`` (False: the a-priori enclosures failed, retry with a smaller ``hmax``), the
        contraction rate ``c`` and norm (``P``, ``conv_out``), the table ``tab`` (input boxes, cells,
        powers) of P-norm local-error coefficients, ``inbox`` (input box of every input), ``nurho``
        (rounding per step), ``M`` (speed bound), ``cells``.

    Raises
    ------
    _NotEnclosable
        The drift uses an operation the arithmetic does not enclose.
    """
    A, b = _dp_tableau()
    N = _TAB_ORDER
    nc = cells or _CELLS.get(n, 3)
    Rlo = np.asarray(Rlo, dtype=float)
    Rhi = np.asarray(Rhi, dtype=float)
    # input boxes: each input itself (k <= 8) or a split of the hull; inbox[j] = box of input j
    Ulo, Uhi = _input_boxes(U)
    Bu = max(Ulo.shape[1], 1)
    if U.shape[1] == 0:
        inbox = np.zeros(U.shape[0], dtype=np.int64)
    else:
        inside = np.all((U[:, :, None] >= Ulo[None, :, :]) & (U[:, :, None] <= Uhi[None, :, :]), axis=1)
        inbox = np.argmax(inside, axis=1).astype(np.int64)
    # cells of the region, slightly overlapping (the kernels' cell index may round across a face)
    Cl, Ch = _partition(Rlo, Rhi, [nc] * n)
    w = (Rhi - Rlo)[:, None] / nc
    Cl, Ch = _dn(Cl - 1e-6 * w), _up(Ch + 1e-6 * w)
    Bx = Cl.shape[1]
    Ylo, Yhi = np.repeat(Cl, Bu, axis=1), np.repeat(Ch, Bu, axis=1)  # pair (cell, input box) = cell * Bu + ib
    ulo = np.tile(Ulo, (1, Bx)) if U.shape[1] else np.zeros((0, Bx * Bu))
    uhi = np.tile(Uhi, (1, Bx)) if U.shape[1] else np.zeros((0, Bx * Bu))
    # a-priori enclosures of every exact trajectory from within bcap of a cell, over [0, hmax]
    Slo, Shi = _dn(Ylo - bcap), _up(Yhi + bcap)
    Elo, Ehi, ok = _apriori(f, Slo, Shi, ulo, uhi, hmax)
    if not np.all(ok):
        return {"ok": False, "failed": int(np.count_nonzero(~ok)), "boxes": int(ok.size)}
    Flo, Fhi = _drift_boxes(f, Elo, Ehi, ulo, uhi)
    M = float(np.max(np.maximum(np.abs(Flo), np.abs(Fhi))))
    Jlo, Jhi = _jacobian_boxes(f, Elo, Ehi, ulo, uhi)
    JL, JH = Jlo.min(axis=2), Jhi.max(axis=2)
    # local error coefficients, componentwise: |Psi_j - Phi_j| (j = 6 .. N-1) and the order-N remainder
    cps = _aff_rk_coeffs(f, Ylo, Yhi, ulo, uhi, N - 1)
    cph = _aff_flow_coeffs(f, Ylo, Yhi, ulo, uhi, N - 1)
    D = np.array([[_a_mag(_a_sub(cps[i][j], cph[i][j])) for i in range(n)] for j in range(_RK_ORDER + 1, N)])
    cpsN = _aff_rk_coeffs(f, Ylo, Yhi, ulo, uhi, N, hmax=hmax)
    cphN = _aff_flow_coeffs(f, Elo, Ehi, ulo, uhi, N)
    RN = np.array([_up(_a_mag(cpsN[i][N]) + _a_mag(cphN[i][N])) for i in range(n)])
    comp = np.concatenate([D, RN[None]], axis=0)  # (powers, n, boxes): componentwise bounds
    # rounding of one step (inf-norm): drift evaluation over the stage hulls, then the stage recursion
    cst, (zlo, zhi) = _rk_coeffs(f, Ylo, Yhi, ulo, uhi, hmax, 0)
    zlo, zhi = _dn(np.minimum(zlo, Slo)), _up(np.maximum(zhi, Shi))
    Fz = _eval_objects(
        f,
        [_RE((zlo[i], zhi[i]), np.zeros(zlo.shape[1])) for i in range(n)],
        [_RE((ulo[j], uhi[j]), np.zeros(zlo.shape[1])) for j in range(ulo.shape[0])],
        n,
    )
    dfl = float(max(np.max(v.e) for v in Fz))
    Kmax = float(max(np.max(_mag(v.v)) for v in Fz))
    Jzl, Jzh = _jacobian_boxes(f, zlo, zhi, ulo, uhi)
    L = float(np.max(np.sum(np.maximum(np.abs(Jzl), np.abs(Jzh)), axis=1)))
    Ymax = float(np.max(np.maximum(np.abs(zlo), np.abs(zhi))))
    gam = 10 * _UNIT / (1 - 10 * _UNIT)
    h = hmax
    dk = [dfl]
    for s in range(1, 6):
        sa = sum(abs(float(a)) for a in A[s])
        dz = h * sum(abs(float(a)) * dk[j] for j, a in enumerate(A[s])) + gam * (Ymax + h * sa * (Kmax + max(dk)))
        dk.append(dfl + L * dz)
    sb = sum(abs(float(x)) for x in b)
    rho = float(
        _up(
            (h * sum(abs(float(x)) * dk[j] for j, x in enumerate(b)) + gam * (Ymax + h * sb * (Kmax + max(dk))))
            * (1 + 1e-6)
        )
    )
    # the norm: the P-norm of a contraction LMI or the infinity norm, whichever bounds the table better
    best = None
    for name, c, P in _contraction_options(JL, JH):
        if name == "P":
            conv_out = float(np.sqrt(np.max(np.diag(np.linalg.inv(P))))) * (1 + 1e-9)
            tab = np.stack([_pnorm_rows(P, comp[j].T) for j in range(comp.shape[0])], axis=1)  # (boxes, powers)
            nurho = float(_pnorm_rows(P, np.full((1, n), rho))[0])
        else:
            conv_out = 1.0
            tab = np.max(comp, axis=1).T.copy()
            nurho = rho
        hs = np.array([h**j for j in range(_RK_ORDER + 1, N + 1)])
        growth = math.exp(min(max(-c, 0.0) * tau, 700.0))  # capped: a huge tau must not overflow
        score = conv_out * float(np.median(tab @ hs)) * growth
        if best is None or score < best["score"]:
            best = dict(name=name, c=float(c), P=P, conv_out=conv_out, tab=tab, nurho=nurho, score=score)
    tab = best.pop("tab")
    crate = _cell_rates(best["name"], best["P"], Jlo, Jhi, best["c"])
    tab = np.concatenate([tab, crate[:, None]], axis=1)
    # (cell, input box) -> [input box, cell, power] (the last column: the cell's contraction rate)
    tab = np.ascontiguousarray(tab.reshape(Bx, Bu, -1).transpose(1, 0, 2))
    return dict(
        ok=True,
        hmax=float(hmax),
        bcap=float(bcap),
        Rlo=Rlo,
        Rhi=Rhi,
        cells=int(nc),
        tab=tab,
        inbox=inbox,
        M=M,
        rho=rho,
        L=L,
        drift_rounding=dfl,
        J=(JL, JH),
        boxes=int(Ylo.shape[1]),
        p0=_RK_ORDER + 1,
        n_powers=int(tab.shape[2]) - 1,
        **best,
    )


def _cell_rates(name, P, Jlo, Jhi, c_hull):
    """Contraction rate of every box in the chosen norm (``Jlo``, ``Jhi``: (n, n, B) interval Jacobians):
    ``min`` over the vertices of the box's interval matrix (P-norm) or the box's mu_inf; never below
    the hull's rate ``c_hull``."""
    n, _, B = Jlo.shape
    if name != "P":
        absJ = np.maximum(np.abs(Jlo), np.abs(Jhi))
        off = np.sum(absJ, axis=1) - np.abs(np.diagonal(absJ, axis1=0, axis2=1).T)
        mu = np.max(np.diagonal(Jhi, axis1=0, axis2=1).T + off, axis=0)
        return np.maximum(-_up(mu) - 1e-12 * (1.0 + np.abs(mu)), c_hull)
    free = [(i, j) for i in range(n) for j in range(n) if np.any(Jhi[i, j] > Jlo[i, j])]
    if len(free) > 8:
        return np.full(B, c_hull)
    Li = np.linalg.inv(np.linalg.cholesky(P))
    rate = np.full(B, np.inf)
    scale = 0.0
    for choice in itertools.product((0, 1), repeat=len(free)):
        V = np.transpose(Jlo, (2, 0, 1)).copy()
        for (i, j), ch in zip(free, choice):
            if ch:
                V[:, i, j] = Jhi[i, j]
        M = -np.einsum("ij,bjk->bik", P, V)
        M = 0.5 * (M + np.transpose(M, (0, 2, 1)))
        W = np.einsum("ij,bjk,lk->bil", Li, M, Li)
        rate = np.minimum(rate, np.linalg.eigvalsh(W)[:, 0])
        scale = max(scale, float(np.max(np.abs(V))))
    scale *= float(np.max(np.abs(P)) / np.min(np.linalg.eigvalsh(P)))
    return np.maximum(rate - 1e-9 * (1.0 + scale), c_hull)


def _rig_vector(plan, shift=0.0):
    """The kernels' ``rig`` parameter vector (layout ``_abstraction_kernels.RIG_FIELDS``)."""
    if plan is None:
        return np.array([0.0, np.inf, 0.0, 0.0, 1.0, np.inf, 0.0, 0.0, 1.0, 0.0, 6.0, 0.0])
    return np.array(
        [
            1.0,
            plan["hmax"],
            plan["c"],
            plan["nurho"],
            plan["conv_out"],
            plan["bcap"],
            float(plan["n_powers"]),
            plan["M"],
            float(plan["cells"]),
            0.0,
            float(plan["p0"]),
            float(shift),
        ]
    )


def _step_tables(plan, H):
    """Per-step tables ``TS[ib, s, cell] = sum_j tab[ib, cell, j] H[s]^(p0 + j)`` and
    ``EXC[ib, s, cell] = e^{-c_cell H[s]}`` (rounded up)."""
    tab = plan["tab"]
    npw = plan["n_powers"]
    pw = np.array([[float(h) ** (plan["p0"] + j) for j in range(npw)] for h in H])  # (steps, powers)
    TS = _up(np.einsum("bcj,sj->bsc", tab[:, :, :npw], pw) * (1 + 1e-12))
    EXC = _up(np.exp(-tab[:, :, npw][:, None, :] * np.asarray(H, dtype=float)[None, :, None]) * (1 + 4 * _UNIT))
    return np.ascontiguousarray(TS), np.ascontiguousarray(EXC)


def _time_shift(plan, H, tau):
    """``M (|sum H - tau| + 2 u tau)``: the exact time of the lock-step sequence differs from tau by rounding."""
    d = abs(float(sum(Fraction(float(h)) for h in H) - Fraction(float(tau))))
    return float(_up(plan["M"] * (2.0 * d + 2.0 * _UNIT * tau)))
