"""Rigorous enclosures: interval arithmetic, Taylor mode, the drift's expression, Jacobian enclosures.

Every containment claim is checked against an independent computation: mpmath at 30-40 digits,
dense seeded sampling, central finite differences, or mpmath.taylor.
"""
import math

import mpmath as mp
import numpy as np
import pytest

from stochabs_nb import intervals as iv
from stochabs_nb.expression import (UnsupportedDrift, apriori_enclosure, drift_expression, enclose_drift,
                                    enclose_jacobian, taylor_coefficients, taylor_step)
from stochabs_nb.intervals import Interval, Taylor

mp.mp.dps = 40


def _contains_mp(I, vals):
    """Every mpmath value lies in the interval (compared exactly, in mpmath)."""
    lo, hi = np.ravel(I.lo), np.ravel(I.hi)
    for a, b, v in zip(lo, hi, vals):
        assert mp.mpf(float(a)) <= v <= mp.mpf(float(b)), (a, v, b)


# ------------------------------------------------------------------------------------------------
# intervals: outward rounding against 40-digit values
# ------------------------------------------------------------------------------------------------
FUNCS = [("sqrt", mp.sqrt, (0.0, 50.0)), ("exp", mp.exp, (-30.0, 30.0)), ("log", mp.log, (1e-3, 1e3)),
         ("sin", mp.sin, (-40.0, 40.0)), ("cos", mp.cos, (-40.0, 40.0)), ("tan", mp.tan, (-1.5, 1.5)),
         ("tanh", mp.tanh, (-5.0, 5.0)), ("arctan", mp.atan, (-20.0, 20.0))]


@pytest.mark.parametrize("name,ref,rng_", FUNCS)
def test_point_intervals_contain_high_precision_value(name, ref, rng_):
    rng = np.random.default_rng(1)
    x = rng.uniform(*rng_, 400)
    I = iv.apply(name, Interval(x))
    _contains_mp(I, [ref(mp.mpf(float(v))) for v in x])
    assert np.all(I.width() <= 64 * np.spacing(np.maximum(np.abs(I.hi), 1e-300)) + 1e-300)  # tight: a few ulps


@pytest.mark.parametrize("name,ref,rng_", FUNCS)
def test_wide_intervals_contain_range(name, ref, rng_):
    rng = np.random.default_rng(2)
    a = rng.uniform(*rng_, 200)
    w = rng.uniform(0, (rng_[1] - rng_[0]) / 4, 200)
    b = np.minimum(a + w, rng_[1])
    if name == "tan":  # stay inside one branch sometimes, cross a pole sometimes
        pass
    I = iv.apply(name, Interval(a, b))
    for k in range(200):
        pts = np.linspace(a[k], b[k], 101)
        vals = [ref(mp.mpf(float(p))) for p in pts]
        assert all(mp.mpf(float(I.lo[k])) <= v <= mp.mpf(float(I.hi[k])) for v in vals)


def test_trig_ranges_are_tight_over_wide_intervals():
    I = iv.sin(Interval([0.0, 1.0, -0.5, 2.0], [math.pi, 2.0, 0.5, 2.5]))
    assert I.hi[0] == 1.0 and abs(I.lo[0]) < 1e-15  # max at pi/2, min at the ends
    assert I.hi[1] == 1.0 and I.lo[1] == pytest.approx(math.sin(1.0), abs=1e-14)
    assert I.lo[2] == pytest.approx(-math.sin(0.5), abs=1e-14) and I.hi[2] == pytest.approx(math.sin(0.5), abs=1e-14)
    assert I.lo[3] == pytest.approx(math.sin(2.5), abs=1e-14) and I.hi[3] == pytest.approx(math.sin(2.0), abs=1e-14)
    C = iv.cos(Interval([-1.0, 3.0], [1.0, 3.3]))
    assert C.hi[0] == 1.0 and C.lo[0] == pytest.approx(math.cos(1.0), abs=1e-14)
    assert C.lo[1] == -1.0
    U = iv.cos(Interval(-np.inf, np.inf))
    assert U.lo == -1.0 and U.hi == 1.0
    T = iv.tan(Interval([1.0, 1.5], [1.2, 1.7]))
    assert np.isfinite(T.lo[0]) and T.lo[1] == -np.inf and T.hi[1] == np.inf  # pole pi/2 inside the second


def test_arithmetic_outward_rounding_against_mpmath():
    rng = np.random.default_rng(3)
    a, b = rng.normal(0, 10, 300), rng.normal(0, 10, 300)
    A, B = Interval(a), Interval(b)
    for op, ref in [(lambda p, q: p + q, lambda p, q: p + q), (lambda p, q: p - q, lambda p, q: p - q),
                    (lambda p, q: p * q, lambda p, q: p * q), (lambda p, q: p / q, lambda p, q: p / q)]:
        I = op(A, B)
        _contains_mp(I, [ref(mp.mpf(float(p)), mp.mpf(float(q))) for p, q in zip(a, b)])
    I = A ** 5
    _contains_mp(I, [mp.mpf(float(p)) ** 5 for p in a])
    I = A ** -3
    _contains_mp(I, [mp.mpf(float(p)) ** -3 for p in a])


def test_interval_algebra_rules():
    x = Interval(-1.0, 2.0)
    sq = x ** 2
    assert sq.lo == 0.0 and sq.hi >= 4.0 and sq.hi - 4.0 < 1e-14  # even powers tight
    assert (x * x).lo < 0  # the dependency effect of plain multiplication
    d = Interval(1.0) / Interval(-1.0, 1.0)
    assert d.lo == -np.inf and d.hi == np.inf
    z = Interval(0.0) * Interval(-np.inf, np.inf)
    assert z.lo <= 0 <= z.hi and np.isfinite(z.lo) and np.isfinite(z.hi)
    assert iv.iabs(Interval(-3.0, 1.0)).lo == 0.0 and iv.iabs(Interval(-3.0, 1.0)).hi == 3.0
    h = iv.hull(Interval(0.0, 1.0), Interval(3.0, 4.0))
    assert h.lo == 0.0 and h.hi == 4.0
    assert iv.intersection(Interval(0.0, 2.0), Interval(1.0, 3.0)).lo == 1.0
    with pytest.raises(iv.IntervalDomainError):
        iv.intersection(Interval(0.0, 1.0), Interval(2.0, 3.0))
    with pytest.raises(iv.IntervalDomainError):
        iv.sqrt(Interval(-2.0, -1.0))
    with pytest.raises(ValueError):
        Interval(1.0, 0.0)
    assert iv.width(Interval(1.0, 3.0)) >= 2.0 and iv.midpoint(Interval(1.0, 3.0)) == 2.0


# ------------------------------------------------------------------------------------------------
# Taylor mode against mpmath.taylor
# ------------------------------------------------------------------------------------------------
TAYLOR_CASES = [
    ("sin(exp(t))", lambda t: t.exp().sin(), lambda t: mp.sin(mp.exp(t))),
    ("exp(sin t) * cos t", lambda t: t.sin().exp() * t.cos(), lambda t: mp.exp(mp.sin(t)) * mp.cos(t)),
    ("log(2 + t^2) / (1 + t)", lambda t: (t ** 2 + 2.0).log() / (t + 1.0), lambda t: mp.log(2 + t ** 2) / (1 + t)),
    ("sqrt(3 + sin t)", lambda t: (t.sin() + 3.0).sqrt(), lambda t: mp.sqrt(3 + mp.sin(t))),
    ("tan(t/2) + tanh(3t)", lambda t: (t * 0.5).tan() + (t * 3.0).tanh(), lambda t: mp.tan(t / 2) + mp.tanh(3 * t)),
    ("atan(t)^3", lambda t: t.arctan() ** 3, lambda t: mp.atan(t) ** 3),
    ("t^-2 * exp(-t)", lambda t: t ** -2 * (-t).exp(), lambda t: t ** -2 * mp.exp(-t)),
    ("(1+t^2)^0.7", lambda t: (t * t + 1.0) ** 0.7, lambda t: (1 + t * t) ** mp.mpf(0.7)),
]


@pytest.mark.parametrize("label,fn,ref", TAYLOR_CASES, ids=[c[0] for c in TAYLOR_CASES])
def test_taylor_coefficients_contain_mpmath_taylor(label, fn, ref):
    K = 7
    for t0 in (0.3, 0.9, 1.7):
        s = fn(Taylor.variable(Interval(t0), K))
        want = mp.taylor(ref, mp.mpf(t0), K)
        _contains_mp(iv.stack(s.c, axis=0), want)
        widths = np.array([float(c.width()) for c in s.c])
        assert np.all(widths <= 1e-9 * (1 + np.abs([float(w) for w in want])))  # and tight
        # the same recurrences with mpmath coefficients reproduce mpmath.taylor
        sm = fn(Taylor.variable(mp.mpf(t0), K))
        assert all(abs(a - b) < mp.mpf(10) ** -25 * (1 + abs(b)) for a, b in zip(sm.c, want))


def test_taylor_over_an_interval_encloses_every_point():
    K = 5
    box = Interval(0.2, 0.6)
    s = (Taylor.variable(box, K).sin() * Taylor.variable(box, K).exp())
    for t0 in np.linspace(0.2, 0.6, 9):
        want = mp.taylor(lambda t: mp.sin(t) * mp.exp(t), mp.mpf(float(t0)), K)
        _contains_mp(iv.stack(s.c, axis=0), want)


# ------------------------------------------------------------------------------------------------
# the drift's expression
# ------------------------------------------------------------------------------------------------
PAR = 0.7


def _f_supported(x, u):
    a = x[0] * x[1]
    b, c = x
    a += np.tanh(c)
    return np.array([-x[0] + PAR * np.sin(a) + u[0] ** 2, math.exp(-b * b) - np.sqrt(1.0 + c ** 2) + np.abs(u[0])
                     + max(x[0], -x[1]) + np.minimum(x[1], 0.5 * x[0]) + np.cos(x[0]) / (2.0 + np.cos(x[1]))])


def test_expression_matches_f_and_evaluates_in_every_arithmetic():
    e = drift_expression(_f_supported, 2, 1)
    rng = np.random.default_rng(5)
    for _ in range(20):
        x, u = rng.uniform(-2, 2, 2), rng.uniform(-1, 1, 1)
        got = e.evaluate(list(x), list(u))
        assert np.allclose(got, _f_supported(x, u), rtol=1e-13, atol=1e-13)
        gm = e.evaluate([mp.mpf(float(v)) for v in x], [mp.mpf(float(u[0]))])
        assert np.allclose([float(v) for v in gm], got, rtol=1e-12, atol=1e-12)
        I = enclose_drift(e, Interval(x), Interval(u))
        _contains_mp(I, gm)


def _f_if(x, u):
    if x[0] > 0:
        return np.array([x[0], u[0]])
    return np.array([-x[0], u[0]])


def _f_floor(x, u):
    return np.array([x[0] // 2.0, u[0]])


def _f_unknown_call(x, u):
    return np.array([np.arcsinh(x[0]), u[0]])


def _f_loop(x, u):
    s = 0.0
    for i in range(2):
        s = s + x[i]
    return np.array([s, u[0]])


@pytest.mark.parametrize("f,what", [(_f_if, "If"), (_f_floor, "FloorDiv"), (_f_unknown_call, "arcsinh"),
                                    (_f_loop, "For")])
def test_unsupported_constructs_are_named(f, what):
    with pytest.raises(UnsupportedDrift, match=what):
        drift_expression(f, 2, 1)


# ------------------------------------------------------------------------------------------------
# Jacobian enclosures against dense sampling and finite differences
# ------------------------------------------------------------------------------------------------
def _fd(f, x, u, h=1e-6):
    n = x.size
    J = np.empty((n, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = h
        J[:, j] = (f(x + e, u) - f(x - e, u)) / (2 * h)
    return J


def test_jacobian_enclosure_contains_sampled_jacobians():
    e = drift_expression(_f_supported, 2, 1)
    X, U = Interval([-1.0, -0.5], [1.0, 1.5]), Interval([-0.5], [0.5])
    jb = enclose_jacobian(e, X, U)
    rng = np.random.default_rng(6)
    for _ in range(3000):
        x, u = rng.uniform(X.lo, X.hi), rng.uniform(U.lo, U.hi)
        J = _fd(_f_supported, x, u)
        assert np.all(J >= jb.dfdx.lo - 1e-6) and np.all(J <= jb.dfdx.hi + 1e-6)
