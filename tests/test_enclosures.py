"""Rigorous enclosures: interval arithmetic, Taylor mode, the drift's expression, Jacobian enclosures.

Every containment claim is checked against an independent computation: mpmath at 30-40 digits,
dense seeded sampling, central finite differences, or mpmath.taylor.
"""

import math

import mpmath as mp
import numpy as np
import pytest

from stochabs_nb import intervals as iv
from stochabs_nb.expression import (
    UnsupportedDrift,
    apriori_enclosure,
    drift_expression,
    enclose_drift,
    enclose_jacobian,
    taylor_coefficients,
    taylor_step,
)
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
FUNCS = [
    ("sqrt", mp.sqrt, (0.0, 50.0)),
    ("exp", mp.exp, (-30.0, 30.0)),
    ("log", mp.log, (1e-3, 1e3)),
    ("sin", mp.sin, (-40.0, 40.0)),
    ("cos", mp.cos, (-40.0, 40.0)),
    ("tan", mp.tan, (-1.5, 1.5)),
    ("tanh", mp.tanh, (-5.0, 5.0)),
    ("arctan", mp.atan, (-20.0, 20.0)),
]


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
    a = rng.uniform(*rng_, 80)
    w = rng.uniform(0, (rng_[1] - rng_[0]) / 4, 80)
    b = np.minimum(a + w, rng_[1])
    I = iv.apply(name, Interval(a, b))
    for k in range(80):
        pts = np.linspace(a[k], b[k], 41)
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
    for op, ref in [
        (lambda p, q: p + q, lambda p, q: p + q),
        (lambda p, q: p - q, lambda p, q: p - q),
        (lambda p, q: p * q, lambda p, q: p * q),
        (lambda p, q: p / q, lambda p, q: p / q),
    ]:
        I = op(A, B)
        _contains_mp(I, [ref(mp.mpf(float(p)), mp.mpf(float(q))) for p, q in zip(a, b)])
    I = A**5
    _contains_mp(I, [mp.mpf(float(p)) ** 5 for p in a])
    I = A**-3
    _contains_mp(I, [mp.mpf(float(p)) ** -3 for p in a])


def test_interval_algebra_rules():
    x = Interval(-1.0, 2.0)
    sq = x**2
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
    ("log(2 + t^2) / (1 + t)", lambda t: (t**2 + 2.0).log() / (t + 1.0), lambda t: mp.log(2 + t**2) / (1 + t)),
    ("sqrt(3 + sin t)", lambda t: (t.sin() + 3.0).sqrt(), lambda t: mp.sqrt(3 + mp.sin(t))),
    ("tan(t/2) + tanh(3t)", lambda t: (t * 0.5).tan() + (t * 3.0).tanh(), lambda t: mp.tan(t / 2) + mp.tanh(3 * t)),
    ("atan(t)^3", lambda t: t.arctan() ** 3, lambda t: mp.atan(t) ** 3),
    ("t^-2 * exp(-t)", lambda t: t**-2 * (-t).exp(), lambda t: t**-2 * mp.exp(-t)),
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
    s = Taylor.variable(box, K).sin() * Taylor.variable(box, K).exp()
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
    return np.array(
        [
            -x[0] + PAR * np.sin(a) + u[0] ** 2,
            math.exp(-b * b)
            - np.sqrt(1.0 + c**2)
            + np.abs(u[0])
            + max(x[0], -x[1])
            + np.minimum(x[1], 0.5 * x[0])
            + np.cos(x[0]) / (2.0 + np.cos(x[1])),
        ]
    )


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


@pytest.mark.parametrize(
    "f,what", [(_f_if, "If"), (_f_floor, "FloorDiv"), (_f_unknown_call, "arcsinh"), (_f_loop, "For")]
)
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


# ------------------------------------------------------------------------------------------------
# systems: rigorous enclosures, provenance, global scope
# ------------------------------------------------------------------------------------------------
from stochabs_nb.cases import pendulum  # noqa: E402
from stochabs_nb.certificates import CertificateError, certify  # noqa: E402
from stochabs_nb.systems import NonlinearSystem  # noqa: E402

BAND_W = 1e-4


def _band_drift(x, u):
    # df1/dx2 = 3 sech^2((x2 - 0.3)/W): equal to 3 on a band of width ~W around x2 = 0.3, ~0 elsewhere
    return np.array([-x[0] + 3.0 * BAND_W * np.tanh((x[1] - 0.3) / BAND_W) + u[0], x[0] - x[1]])


def _band_hidden(x, u, _f=_band_drift):  # calls a Python function: outside what the reader accepts
    return _f(x, u)


def _band_system(f):
    return NonlinearSystem(f, 2, 1, U=[[-0.2, 0.2]], D=[[-1.0, 1.0], [-1.0, 1.0]], sigmas=[0.05 * np.eye(2)])


def test_narrow_band_is_enclosed_and_the_certificate_is_infeasible():
    s = _band_system(_band_drift)
    enc = s.jacobian_enclosure()
    assert enc.rigorous and enc.source == "interval" and enc.scope == "D"
    assert enc.hi[0, 1] >= 3.0  # the band's maximum (attained at x2 = 0.3)
    # dense sampling (what the sampled estimate does) misses it ...
    est = s.jacobian_enclosure(method="sampled")
    assert not est.rigorous and "estimate" in est.message and est.hi[0, 1] < 0.5
    # ... and at x2 = 0.3 the Jacobian [[-1, 3], [1, -1]] has the eigenvalue -1 + sqrt 3 > 0: no contraction
    J = np.array([[-1.0, 3.0], [1.0, -1.0]])
    assert np.max(np.linalg.eigvals(J).real) > 0.7
    with pytest.raises(CertificateError, match="infeasible"):
        certify(s, 2, check_pairs=0)
    # the drift hidden behind a wrapper falls back to the estimate: a certificate that says it is not rigorous
    h = _band_system(_band_hidden)
    he = h.jacobian_enclosure()
    assert not he.rigorous and he.source == "estimate" and "estimate" in he.message
    assert "not a supported function" in he.message
    c = certify(h, 2, check_pairs=0)
    assert c.kappa_hat > 0 and not c.rigorous_enclosure
    assert h.provenance == {"jacobian": "estimate", "L_x": "estimate", "L_u": "estimate", "Z": "exact"}
    assert h.rigorous_constants["L_u"] is False and h.rigorous_constants["Z"] is True


def test_pendulum_rigorous_enclosure_matches_the_published_bounds_and_is_tight():
    case = pendulum()
    s = case.system
    assert s.jacobian_enclosure().source == "user-supplied"
    assert s.provenance["jacobian"] == "user-supplied"
    r = NonlinearSystem(s.f_user, 2, 1, s.U, s.D, sigmas=list(s.sigmas), name="pendulum-interval")
    enc = r.jacobian_enclosure()
    assert enc.rigorous and enc.source == "interval"
    jl, jh = s.jacobian_bounds
    # contains the exact enclosure (-19.6 cos x1 over |x1| <= 1) and is within 1e-12 of it
    assert np.all(enc.lo <= jl + 1e-15) and np.all(enc.hi >= jh - 1e-15)
    assert np.allclose(enc.lo, jl, atol=1e-12) and np.allclose(enc.hi, jh, atol=1e-12)
    # contains every sampled finite-difference Jacobian, and the sampled range fills >= 99 % of each entry
    rng = np.random.default_rng(7)
    X = rng.uniform(-1, 1, (4000, 2))
    X[:4] = [[-1, -1], [1, 1], [0, 0], [1, -1]]
    Js = np.array([_fd(lambda x, u: r.f(x, u), x, np.array([0.3])) for x in X])
    assert np.all(Js >= enc.lo - 1e-6) and np.all(Js <= enc.hi + 1e-6)
    span = enc.hi - enc.lo
    samp = Js.max(0) - Js.min(0)
    assert np.all(samp >= 0.99 * span - 1e-6)
    assert r.L_x == pytest.approx(s.L_x, rel=1e-12) and r.L_u == pytest.approx(20.0 / 3.0, rel=1e-12)
    assert r.provenance == {"jacobian": "interval", "L_x": "interval", "L_u": "interval", "Z": "exact"}
    # the certificate over the rigorous enclosure is the one over the published bounds
    a = certify(s, 2, kappa_slack=0.0, check_pairs=0)
    b = certify(r, 2, kappa_slack=0.0, check_pairs=0)
    assert b.rigorous_enclosure and b.kappa_hat == pytest.approx(a.kappa_hat, abs=1e-4)


def test_pendulum_global_enclosure():
    s = pendulum().system
    g = NonlinearSystem(s.f_user, 2, 1, s.U, s.D, sigmas=list(s.sigmas), enclosure="global")
    assert g.enclosure_scope == "global" and s.enclosure_scope == "D"
    enc = g.jacobian_enclosure()
    assert enc.scope == "global" and enc.rigorous
    assert enc.lo[1, 0] == pytest.approx(-19.6, abs=1e-12) and enc.hi[1, 0] == pytest.approx(19.6, abs=1e-12)
    assert enc.lo[1, 0] <= -19.6 and enc.hi[1, 0] >= 19.6  # -19.6 cos x1 over all x1
    # valid far outside D: finite differences at |x| up to 1e3
    rng = np.random.default_rng(8)
    for x in rng.uniform(-1e3, 1e3, (500, 2)):
        J = _fd(lambda y, u: g.f(y, u), x, np.array([0.1]), h=1e-5)
        assert np.all(J >= enc.lo - 1e-5) and np.all(J <= enc.hi + 1e-5)
    assert g.L_x == pytest.approx(19.6 + 10.0 / 3.0, rel=1e-12)
    assert g.fingerprint() != NonlinearSystem(s.f_user, 2, 1, s.U, s.D, sigmas=list(s.sigmas)).fingerprint()
    # globally the pendulum is not contracting (the upright equilibrium is unstable): no certificate
    with pytest.raises(CertificateError):
        certify(g, 2, check_pairs=0)
    from stochabs_nb.cases import dc_motor

    assert dc_motor().system.enclosure_scope == "global"
    assert dc_motor().system.provenance["jacobian"] == "exact"


def _f_cubic(x, u):
    return np.array([-(x[0] ** 3) + u[0], -x[1]])


def test_global_is_refused_when_unbounded_or_unreadable():
    with pytest.raises(ValueError, match="unbounded on R\\^n x U.*df1/dx1"):
        NonlinearSystem(_f_cubic, 2, 1, U=[[-1, 1]], D=[[-1, 1], [-1, 1]], sigmas=[0.1 * np.eye(2)], enclosure="global")
    with pytest.raises(ValueError, match="cannot be read"):
        NonlinearSystem(
            _band_hidden, 2, 1, U=[[-0.2, 0.2]], D=[[-1, 1], [-1, 1]], sigmas=[0.05 * np.eye(2)], enclosure="global"
        )
    with pytest.raises(ValueError, match="enclosure must be"):
        NonlinearSystem(_f_cubic, 2, 1, U=[[-1, 1]], D=[[-1, 1], [-1, 1]], enclosure="everywhere")
    # user-supplied global bounds are trusted
    t = NonlinearSystem(
        _band_hidden,
        2,
        1,
        U=[[-0.2, 0.2]],
        D=[[-1, 1], [-1, 1]],
        sigmas=[0.05 * np.eye(2)],
        jacobian_bounds=([[-1, 0], [1, -1]], [[-1, 3], [1, -1]]),
        L_u=1.0,
        enclosure="global",
    )
    assert t.jacobian_enclosure().source == "user-supplied" and t.enclosure_scope == "global"
    assert "user-supplied" in t.jacobian_enclosure().message
    # on D the cubic is fine: -3 x1^2 in [-3, 0]
    c = NonlinearSystem(_f_cubic, 2, 1, U=[[-1, 1]], D=[[-1, 1], [-1, 1]], sigmas=[0.1 * np.eye(2)])
    e = c.jacobian_enclosure()
    assert -3.0 - 1e-12 < e.lo[0, 0] <= -3.0 and 0.0 <= e.hi[0, 0] < 1e-300


# ------------------------------------------------------------------------------------------------
# validated Taylor steps against a 30-digit mpmath Taylor integration
# ------------------------------------------------------------------------------------------------
def _mp_flow(expr, x0, u, h, steps=10, K=14):
    """34-digit reference: ``steps`` Taylor steps of order K over mpf (step 0.002, |J| <= 23: truncation
    below 1e-20, far under the double-precision widths checked)."""
    with mp.workdps(34):
        x = [mp.mpf(float(v)) for v in x0]
        uu = [mp.mpf(float(v)) for v in u]
        dt = mp.mpf(h) / steps
        for _ in range(steps):
            coeffs = [[xi] + [mp.mpf(0)] * K for xi in x]
            for k in range(K):
                F = expr.evaluate([Taylor(c) for c in coeffs], uu, kind="mp")
                for i in range(len(x)):
                    coeffs[i][k + 1] = F[i].c[k] / (k + 1)
            x = [sum(c[k] * dt**k for k in range(K + 1)) for c in coeffs]
        return x


def test_taylor_step_contains_high_precision_flow():
    s = pendulum().system
    e = drift_expression(s)
    rng = np.random.default_rng(9)
    X0 = rng.uniform(-1, 1, (6, 2))
    U0 = rng.uniform(-1.5, 1.5, (6, 1))
    h = 0.02
    Y, ok = taylor_step(e, Interval(X0), Interval(U0), h, order=7)
    assert np.all(ok)
    for k in range(6):
        ref = _mp_flow(e, X0[k], U0[k], h)
        _contains_mp(Y[k], ref)
        assert np.all(Y[k].width() < 1e-9)  # measured 3e-11
    # the coefficients agree with mpmath.taylor of the reference flow (order 3 at one point)
    co = taylor_coefficients(e, Interval(X0[:1]), Interval(U0[:1]), 3)
    assert np.allclose([c.mid()[0, 0] for c in co[:2]], [X0[0, 0], X0[0, 1]])
    B, okb = apriori_enclosure(e, Interval(X0), Interval(U0), h)
    assert np.all(okb) and np.all(B.contains(X0)) and np.all(B.is_finite())


def _f_linear4(x, u):
    return np.array([-1.0e7 * x[0] + 0.1 * x[1], -2.0 * x[1] + 0.3 * x[2], -x[2] + x[3] / 3.0, -0.7 * x[3] + u[0]])


def test_rounding_width_does_not_multiply_lmi_vertices():
    s = NonlinearSystem(_f_linear4, 4, 1, U=[[-1, 1]], D=[[-1, 1]] * 4, sigmas=[0.01 * np.eye(4)])
    enc = s.jacobian_enclosure()
    assert enc.source == "interval" and enc.hi[0, 0] - enc.lo[0, 0] > 0  # outward rounding widens -1e7
    assert enc.lo[1, 0] == 0.0 and enc.hi[1, 0] == 0.0  # exact zeros stay exact
    V = s.jacobian_vertices()
    assert V.shape == (1, 4, 4)
    A = np.array([[-1e7, 0.1, 0, 0], [0, -2, 0.3, 0], [0, 0, -1, 1 / 3], [0, 0, 0, -0.7]])
    assert np.all(enc.lo <= A) and np.all(A <= enc.hi) and np.allclose(V[0], A, rtol=1e-12, atol=1e-15)


_RNG = np.random.default_rng(11)
_A3 = -2.0 * np.eye(3) + 0.3 * _RNG.normal(size=(3, 3))
_C3 = np.diag([0.5, -0.4, 0.2])
_C3[0, 2] = 0.3
_B3 = _RNG.normal(size=(3, 1))


def _f_matrix(x, u, A=_A3, C=_C3, B=_B3, c0=(0.1, -0.2, 0.3)):
    v = np.array([x[0], 2.0 * x[1], x[2]])
    return A @ x + C @ np.tanh(x) + B @ u + np.asarray(c0) + 0.01 * np.dot(v, v) + 0.01 * np.sum(x**2)


def test_vector_forms_and_default_parameters_are_read():
    e = drift_expression(_f_matrix, 3, 1)
    X, U = Interval([-1.0] * 3, [1.0] * 3), Interval([-1.0], [1.0])
    jb = enclose_jacobian(e, X, U)
    rng = np.random.default_rng(12)
    pts = np.concatenate([rng.uniform(-1, 1, (1500, 3)), np.array(np.meshgrid(*[[-1, 0, 1]] * 3)).reshape(3, -1).T])
    Js = np.array([_fd(_f_matrix, x, rng.uniform(-1, 1, 1)) for x in pts])
    assert np.all(Js >= jb.dfdx.lo - 1e-6) and np.all(Js <= jb.dfdx.hi + 1e-6)
    assert np.all(jb.dfdu.lo <= _B3) and np.all(_B3 <= jb.dfdu.hi) and np.all(jb.dfdu.width() < 1e-12)
    # tight: within 0.02 of the sampled range in every entry
    assert np.all(jb.dfdx.width() <= Js.max(0) - Js.min(0) + 0.02)


def _f_plain(x, u):
    return np.array([-x[0] + u[0], -x[1]])


def _sigma_nl(x):
    return np.array([[0.1 * np.sin(x[0]), 0.0], [0.05 * x[1], 0.2 * np.tanh(x[0] + x[1])]])


def _sigma_quad(x):
    return np.array([[0.1 * x[0] ** 2], [0.0]])


def test_diffusion_lipschitz_constant_is_rigorous():
    s = NonlinearSystem(_f_plain, 2, 1, [[-1, 1]], [[-1, 1], [-1, 1]], diffusion=_sigma_nl)
    assert s.provenance["Z"] == "interval" and s.rigorous_constants["Z"]
    # sup over D of max_i sum_{j,k} |d sigma_ij / d x_k| = 0.05 + 0.2 + 0.2 (at x1 = -x0)
    assert 0.45 <= s.Z < 0.45 + 1e-12
    rng = np.random.default_rng(13)
    X, Y = rng.uniform(-1, 1, (3000, 2)), rng.uniform(-1, 1, (3000, 2))
    ratio = [np.max(np.sum(np.abs(_sigma_nl(x) - _sigma_nl(y)), axis=1)) / np.max(np.abs(x - y)) for x, y in zip(X, Y)]
    assert max(ratio) <= s.Z and max(ratio) > 0.3
    q = NonlinearSystem(_f_plain, 2, 1, [[-1, 1]], [[-1, 1], [-1, 1]], diffusion=_sigma_quad)
    assert q.Z == pytest.approx(0.2, abs=1e-12) and q.Z >= 0.2
    with pytest.raises(ValueError, match="Z \\(the derivative of sigma is unbounded"):
        NonlinearSystem(_f_plain, 2, 1, [[-1, 1]], [[-1, 1], [-1, 1]], diffusion=_sigma_quad, enclosure="global")
    g = NonlinearSystem(_f_plain, 2, 1, [[-1, 1]], [[-1, 1], [-1, 1]], diffusion=_sigma_nl, enclosure="global")
    assert 0.45 <= g.Z < 0.45 + 1e-12 and g.provenance["Z"] == "interval"
    h = NonlinearSystem(_f_plain, 2, 1, [[-1, 1]], [[-1, 1], [-1, 1]], diffusion=lambda x, k=_sigma_nl: k(x))
    assert h.provenance["Z"] == "unavailable"
    with pytest.raises(ValueError, match="Give Z="):
        h.Z  # noqa: B018


def test_lambda_drift_inside_a_call_is_read():
    s = NonlinearSystem(
        lambda x, u: np.array([x[1], -np.sin(x[0]) + u[0]]),
        2,
        1,
        [[-1, 1]],
        [[-1, 1], [-1, 1]],
        sigmas=[0.01 * np.eye(2)],
    )
    enc = s.jacobian_enclosure()
    assert enc.source == "interval"
    assert enc.lo[1, 0] == pytest.approx(-1.0, abs=1e-12) and enc.hi[1, 0] == pytest.approx(-math.cos(1.0), abs=1e-12)
    assert enc.lo[1, 1] == 0.0 and enc.hi[1, 1] == 0.0 and enc.lo[0, 1] == 1.0 and enc.hi[0, 1] == 1.0
