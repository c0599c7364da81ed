"""The rigorous integration-error bound of the nonlinear abstraction (docs/integration_error.md).

Independent check: a 30-digit mpmath Taylor-series integration, with the drifts written by hand in
mpmath (the pendulum of stochabs_nb.cases and a damped Duffing-type oscillator with a cubic and a
tanh term), on random trajectories: the bound reported for every trajectory is never below the
true error ``|computed - mpmath|_inf``.  The reference's own truncation error (below 1e-20 for the
steps used) is checked by halving its step.  The 10^4-trajectory run is
``python benchmarks/bench_abstraction.py --mpmath-check 10000``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from mpmath import mp, mpf

from stochabs_nb.abstraction import linear
from stochabs_nb import _flow_enclosure as fe
from stochabs_nb import bisimulation
from stochabs_nb import cases
from stochabs_nb.abstraction import SymbolicModel, abstract, validated_flow
from stochabs_nb.sets import Box
from stochabs_nb.systems import LinearSystem, NonlinearSystem

mp.dps = 30

# ------------------------------------------------------------------------------------------------
# the independent reference (mpmath, 30 digits)
# ------------------------------------------------------------------------------------------------

A21 = mpf("19.6")
A22 = mpf(10) / 3
BU = mpf(20) / 3


def _sincos_series(a, s, c, k):
    """Coefficient k >= 1 of sin(a), cos(a) from those below (s, c lists of length k)."""
    ss = mpf(0)
    cc = mpf(0)
    for j in range(1, k + 1):
        ss += j * a[j] * c[k - j]
        cc += j * a[j] * s[k - j]
    return ss / k, -cc / k


def pendulum_coeffs(x1, x2, u, order):
    """Taylor coefficients of x1, x2 for x1' = x2, x2' = -19.6 sin x1 - (10/3) x2 + (20/3) u."""
    a, b = [x1], [x2]
    s, c = [mp.sin(x1)], [mp.cos(x1)]
    for k in range(order):
        # coefficient k of the right-hand side, then the solution's coefficient k + 1
        if k > 0:
            sk, ck = _sincos_series(a, s, c, k)
            s.append(sk)
            c.append(ck)
        f1 = b[k]
        f2 = -A21 * s[k] - A22 * b[k] + (BU * u if k == 0 else 0)
        a.append(f1 / (k + 1))
        b.append(f2 / (k + 1))
    return a, b


DUFF_K3 = mpf("0.5")
DUFF_C = mpf("0.7")
DUFF_T = mpf("0.5")


def duffing_f(x, u):
    """The Duffing-type drift as a NumPy function (the system under test)."""
    return np.array([x[1], -x[0] - 0.5 * x[0] ** 3 - 0.7 * x[1] + 0.5 * np.tanh(x[0]) + u[0]])


def duffing_coeffs(x1, x2, u, order):
    """Taylor coefficients for x1' = x2, x2' = -x1 - 0.5 x1^3 - 0.7 x2 + 0.5 tanh(x1) + u."""
    a, b = [x1], [x2]
    t = [mp.tanh(x1)]
    w = [1 - t[0] ** 2]  # 1 - tanh^2
    sq = [x1 * x1]  # x1^2
    cu = [x1 * x1 * x1]  # x1^3
    for k in range(order):
        if k > 0:
            # tanh(a)' = (1 - tanh^2) a'
            tk = sum(j * a[j] * w[k - j] for j in range(1, k + 1)) / k
            t.append(tk)
            w.append(-sum(t[j] * t[k - j] for j in range(k + 1)))
            sq.append(sum(a[j] * a[k - j] for j in range(k + 1)))
            cu.append(sum(sq[j] * a[k - j] for j in range(k + 1)))
        f1 = b[k]
        f2 = -a[k] - DUFF_K3 * cu[k] - DUFF_C * b[k] + DUFF_T * t[k] + (u if k == 0 else 0)
        a.append(f1 / (k + 1))
        b.append(f2 / (k + 1))
    return a, b


def flow(coeffs, x, u, tau, steps, order):
    """``xi(tau)`` from ``x`` under the constant input ``u`` (floats), ``steps`` Taylor steps of ``order``."""
    x1, x2 = mpf(float(x[0])), mpf(float(x[1]))
    uu = mpf(float(u))
    h = mpf(float(tau)) / steps
    for _ in range(steps):
        a, b = coeffs(x1, x2, uu, order)
        # Horner in h
        y1 = a[-1]
        y2 = b[-1]
        for j in range(len(a) - 2, -1, -1):
            y1 = y1 * h + a[j]
            y2 = y2 * h + b[j]
        x1, x2 = y1, y2
    return x1, x2


def errors(coeffs, X, U, Y, tau, steps=60, order=24):
    """``|Y[p] - xi(tau)|_inf`` for every point (mpmath arithmetic, returned as floats)."""
    out = np.empty(X.shape[0])
    for p in range(X.shape[0]):
        r1, r2 = flow(coeffs, X[p], U[p], tau, steps, order)
        out[p] = float(max(abs(mpf(float(Y[p, 0])) - r1), abs(mpf(float(Y[p, 1])) - r2)))
    return out


#: reference settings (steps, order) per system: truncation error <= 1e-20 (test_reference_accuracy)
PEND_REF = (20, 24)
DUFF_REF = (15, 22)


def duffing_system():
    return NonlinearSystem(
        duffing_f, n=2, m=1, U=Box([-1.0], [1.0]), D=Box([-1.0, -1.0], [1.0, 1.0]), name="duffing-tanh"
    )


def _random_pairs(system, inputs, count, seed):
    rng = np.random.default_rng(seed)
    X = system.D.sample(count, rng)
    j = rng.integers(0, inputs.shape[0], size=count)
    return X, j


# ------------------------------------------------------------------------------------------------
# tests
# ------------------------------------------------------------------------------------------------
def test_reference_accuracy():
    """The mpmath reference converges: halving its step changes the result by < 1e-20."""
    for coeffs, (st, od), x, u, tau in [
        (pendulum_coeffs, PEND_REF, (0.9, -1.0), 1.5, 3.0),
        (duffing_coeffs, DUFF_REF, (1.0, 1.0), 1.0, 2.0),
    ]:
        a = flow(coeffs, x, u, tau, st, od)
        b = flow(coeffs, x, u, tau, 2 * st, od + 4)
        assert float(abs(a[0] - b[0])) < 1e-20 and float(abs(a[1] - b[1])) < 1e-20


@pytest.mark.parametrize("which", ["pendulum", "duffing"])
def test_bound_never_below_true_error(which):
    """Random (x in D, u in U_q): the reported per-trajectory bound >= |computed - mpmath|_inf."""
    if which == "pendulum":
        sys_, tau, eta, coeffs, (st, od) = cases.pendulum().system, 3.0, 0.003288, pendulum_coeffs, PEND_REF
        inputs = sys_.input_grid(0.5)
    else:
        sys_, tau, eta, coeffs, (st, od) = duffing_system(), 2.0, 0.004, duffing_coeffs, DUFF_REF
        inputs = sys_.input_grid(0.5)
    X, j = _random_pairs(sys_, inputs, 8, seed=7 if which == "pendulum" else 8)
    res = validated_flow(sys_, tau, eta, X, j, inputs)
    assert res["rigorous"], res
    ok = res["status"] == 0
    assert ok.all()
    err = errors(coeffs, X, inputs[j, 0], res["Y"], tau, st, od)
    assert np.all(err <= res["bound"]), (err, res["bound"])
    # the bound meets the design's allowance and is not vacuous
    allow = bisimulation.integration_error_allowance(sys_, eta)
    assert np.all(res["bound"] <= allow)
    assert np.all(err > 0)


def test_build_per_pair_bound_against_mpmath():
    """The bound of every pair of a build (keep_flow) is never below the true error of its computed flow."""
    sys_ = duffing_system()
    m = abstract(sys_, 2.0, 0.05, 0.5, progress=False, keep_flow=True)
    assert m.integration_error_rigorous
    assert m.flow.shape == (m.n_states * m.n_inputs, 2)
    rng = np.random.default_rng(3)
    pairs = rng.choice(m.flow.shape[0], 8, replace=False)
    X = m.grid.points(pairs // m.n_inputs)
    U = m.inputs[pairs % m.n_inputs, 0]
    err = errors(duffing_coeffs, X, U, m.flow[pairs], 2.0, *DUFF_REF)
    assert np.all(err <= m.flow_error[pairs])
    inside = np.isfinite(m.flow).all(axis=1)
    assert m.max_integration_error <= bisimulation.integration_error_allowance(sys_, 0.05)
    assert m.max_integration_error >= np.max(m.flow_error[inside & (m.successors.reshape(-1) >= 0)])


def test_refused_when_bound_exceeds_allowance(monkeypatch):
    """A nearest build whose bound breaks the design's allowance is refused with a clear message."""
    sys_ = duffing_system()
    monkeypatch.setattr(bisimulation, "integration_error_allowance", lambda system, eta: 1e-12 * eta)
    with pytest.raises(ValueError, match=r"rigorous bound .* exceeds .*integration_error_allowance"):
        abstract(sys_, 2.0, 0.1, 0.5, progress=False)


def test_linear_rounding_bound_is_rigorous_and_small():
    case = cases.dc_motor()
    m = abstract(case.system, 0.01, 0.05, 0.1, progress=False)
    assert m.integration_error_rigorous
    assert 0 < m.max_integration_error <= bisimulation.LINEAR_INTEGRATION_FRACTION * m.eta
    # the enclosure of e^{M tau} contains a 40-digit mpmath expm
    lo, hi = linear._expm_enclosure(case.system.A, case.system.B, 0.01)
    mp.dps = 40
    M = mp.matrix(3, 3)
    for i in range(2):
        for k in range(2):
            M[i, k] = mpf(float(case.system.A[i, k])) * mpf("0.01")
        M[i, 2] = mpf(float(case.system.B[i, 0])) * mpf("0.01")
    E = mp.expm(M)
    mp.dps = 30
    for i in range(3):
        for k in range(3):
            assert lo[i, k] <= E[i, k] <= hi[i, k]
    assert np.max(hi - lo) < 1e-12


def test_linear_refused_above_allowance(monkeypatch):
    sys_ = LinearSystem(
        [[-1.0, 0.5], [0.0, -2.0]], [[0.0], [1.0]], [0.1 * np.eye(2)], U=Box([-1], [1]), D=Box([-1, -1], [1, 1])
    )
    monkeypatch.setattr(bisimulation, "integration_error_allowance", lambda system, eta: 1e-30)
    with pytest.raises(ValueError, match="rounding bound"):
        abstract(sys_, 0.5, 0.1, 0.5, progress=False)


def _math_drift(x, u):
    return np.array([x[1], -math.sin(x[0]) - x[1] + u[0]])


def test_drift_outside_the_arithmetic_is_an_estimate():
    sys_ = NonlinearSystem(_math_drift, n=2, m=1, U=Box([-1.0], [1.0]), D=Box([-1.0, -1.0], [1.0, 1.0]))
    m = abstract(sys_, 1.0, 0.1, 0.5, progress=False)
    assert not m.integration_error_rigorous
    assert "estimate" in m.build_stats["note"]


def test_save_load_keeps_the_flag(tmp_path):
    m = abstract(duffing_system(), 2.0, 0.1, 0.5, progress=False)
    assert m.integration_error_rigorous
    m2 = SymbolicModel.load(m.save(tmp_path / "d"))
    assert m2.integration_error_rigorous and m2.max_integration_error == m.max_integration_error


def test_interval_taylor_encloses_mpmath_coefficients():
    """The interval and affine Taylor coefficients of the flow contain the mpmath ones at random points."""
    rng = np.random.default_rng(1)
    f = cases.pendulum().system.f_user
    c = rng.uniform(-1, 1, (2, 8))
    lo, hi = c - 0.01, c + 0.01
    u = np.full((1, 8), 0.5)
    ti = fe._flow_coeffs(f, lo, hi, u, u, 7)
    ta = fe._aff_flow_coeffs(f, lo, hi, u, u, 7)
    for b in range(8):
        x = c[:, b] + rng.uniform(-0.01, 0.01, 2)
        a1, a2 = pendulum_coeffs(mpf(float(x[0])), mpf(float(x[1])), mpf("0.5"), 7)
        for k in range(8):
            for i, ref in enumerate((a1[k], a2[k])):
                assert ti[i][k][0][b] <= ref <= ti[i][k][1][b]
                cc, G, e = ta[i][k]
                r = float(np.sum(np.abs(G[:, b])) + e[b])
                assert cc[b] - r <= ref <= cc[b] + r
