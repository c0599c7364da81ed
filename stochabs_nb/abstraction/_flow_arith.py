"""Interval Taylor-mode arithmetic of the validated integration error (private; split from
:mod:`stochabs_nb.abstraction._flow_enclosure`, which re-exports every name).

Outward-rounded interval arithmetic, truncated Taylor series with interval coefficients (``_TS``), the rounding-error
objects (``_RE``), the evaluation of a user's drift on them, and the exact Dormand--Prince tableau.  Method and
proofs: docs/integration_error.md.
"""

from __future__ import annotations

import math
from fractions import Fraction as F

import numpy as np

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
