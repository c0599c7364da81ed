"""Affine Taylor-mode arithmetic of the validated integration error (private; split from
:mod:`stochabs_nb.abstraction._flow_enclosure`, which re-exports every name).

Affine forms over the noise symbols of a box (``_AS``) and the local-error coefficients of one Dormand--Prince step
computed with them, which keep the cancellation between the stages that plain intervals lose.  Method and proofs:
docs/integration_error.md.
"""

from __future__ import annotations


import numpy as np

from stochabs_nb.abstraction._flow_arith import (
    _LIBM,
    _NotEnclosable,
    _dn,
    _up,
    _TS,
    _eval_series,
    _UNIT,
    _rational_iv,
    _dp_tableau,
)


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
