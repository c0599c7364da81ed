"""Sound moment bounds (issue 9, items 1 and 7, and the P-weighted bound): exact moments and seeded Monte Carlo.

Every claim is checked against an independent computation: the covariance ODE of a linear SDE (solve_ivp, written
here without the package's helpers) and a NumPy Euler-Maruyama reference with standard errors (5 SE).
The derivations are in docs/sound_moment_bounds.md.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import stochabs_nb as sb
from stochabs_nb.bounds import moment_bound, MomentBound


# ----------------------------------------------------------------------------- independent references
def covariance_ode(A, c, sigmas, x0, tau):
    """Mean and covariance of ``d xi = (A xi + c) dt + sum_i sigma_i xi dW_i`` at ``tau`` (solve_ivp, DOP853)."""
    n = A.shape[0]

    def rhs(t, y):
        m = y[:n]
        C = y[n:].reshape(n, n)
        dm = A @ m + c
        dC = A @ C + C @ A.T + sum(s @ (C + np.outer(m, m)) @ s.T for s in sigmas)
        return np.concatenate([dm, dC.ravel()])

    sol = solve_ivp(rhs, (0.0, tau), np.concatenate([x0, np.zeros(n * n)]), rtol=1e-11, atol=1e-13, method="DOP853")
    return sol.y[:n, -1], sol.y[n:, -1].reshape(n, n)


def em_errors(drift, sigmas, X0, U, tau, dt, rng):
    """Euler-Maruyama samples of ``e = xi(tau) - xibar(tau)`` (xibar with the same scheme, no noise).

    ``X0``, ``U``: one row per path (start and constant input); ``drift(X, U)`` acts on rows.
    """
    X = np.array(X0, dtype=float)
    Xb = X.copy()
    steps = int(round(tau / dt))
    h = tau / steps
    for _ in range(steps):
        dW = rng.standard_normal((X.shape[0], len(sigmas))) * math.sqrt(h)
        noise = sum(dW[:, [i]] * (X @ s.T) for i, s in enumerate(sigmas))
        X = X + drift(X, U) * h + noise
        Xb = Xb + drift(Xb, U) * h
    return X - Xb


def mean_se(v):
    v = np.asarray(v, dtype=float)
    return float(v.mean()), float(v.std(ddof=1) / math.sqrt(v.size))


# ----------------------------------------------------------------------------- item 1: f(0, 0) is kept
SIG1 = [0.3 * np.diag([1.0, 0.0]), 0.3 * np.diag([0.0, 1.0])]


def _offset_drift(x, u):
    return np.array([-x[0] + 1.5 + u[0], -x[1] + 1.5])


def _offset_drift_rows(X, U):
    return np.column_stack([-X[:, 0] + 1.5 + U[:, 0], -X[:, 1] + 1.5])


@pytest.fixture(scope="module")
def offset_case():
    I2 = np.eye(2)
    system = sb.NonlinearSystem(
        _offset_drift,
        2,
        1,
        sb.Box([-0.2], [0.2]),
        sb.Box([-2, -2], [2, 2]),
        sigmas=SIG1,
        jacobian_bounds=(-I2, -I2),
        L_u=1.0,
        name="offset (issue 9 item 1)",
    )
    return system, sb.certify(system, 2, check_pairs=0)


def _exact_worst_trace(tau):
    best = (-1.0, None, None)
    for u in (-0.2, 0.2):
        for x in sb.Box([-2, -2], [2, 2]).vertices():
            _, C = covariance_ode(-np.eye(2), np.array([1.5 + u, 1.5]), SIG1, x, tau)
            if np.trace(C) > best[0]:
                best = (float(np.trace(C)), x, u)
    return best


def test_item1_contraction_keeps_constant_drift(offset_case):
    system, cert = offset_case
    tr, x_w, u_w = _exact_worst_trace(3.0)
    assert tr == pytest.approx(0.2533, abs=2e-4)  # the exact worst E||e||_2^2 quoted in the issue
    assert np.allclose(x_w, [2, 2]) and u_w == 0.2
    h = moment_bound(system, cert, 3.0, "contraction")
    hq = moment_bound(system, cert, 3.0, "contraction", inputs=[[-0.2], [0.0], [0.2]])
    hP = moment_bound(system, cert, 3.0, "contraction", weight="P")
    # P-weighted: E e^T P e = Tr(P C) exactly; the inf-norm bound covers E||e||_inf^2 <= E||e||_2^2 at least at
    # the worst vertex via the Monte Carlo below
    worst_P = max(
        float(np.trace(cert.P @ covariance_ode(-np.eye(2), np.array([1.5 + u, 1.5]), SIG1, x, 3.0)[1]))
        for u in (-0.2, 0.2)
        for x in sb.Box([-2, -2], [2, 2]).vertices()
    )
    assert hP.value >= worst_P
    # max_i E e_i^2 <= E||e||_inf^2: an exact lower bound on what h must cover, at every vertex and input
    low = max(
        float(np.max(np.diag(covariance_ode(-np.eye(2), np.array([1.5 + u, 1.5]), SIG1, x, 3.0)[1])))
        for u in (-0.2, 0.2)
        for x in sb.Box([-2, -2], [2, 2]).vertices()
    )
    assert h.value >= low and low > 0.0249  # 0.1405 at x = (2, 2), u = 0.2: the old h is refuted exactly
    assert h.value > 0.0249 * 5  # the old bound dropped f(0, 0)
    assert hq.value <= h.value * (1 + 1e-12)  # fewer inputs, smaller bound
    # Monte Carlo at the worst vertex / input (and one more vertex): inf-norm second moment
    rng = np.random.default_rng(20261216)
    n_paths = 6000
    X0 = np.repeat(np.array([[2.0, 2.0], [-2.0, 2.0]]), n_paths, axis=0)
    U = np.full((X0.shape[0], 1), 0.2)
    e = em_errors(_offset_drift_rows, SIG1, X0, U, 3.0, 2e-3, rng)
    for k in range(2):
        ek = e[k * n_paths : (k + 1) * n_paths]
        m_inf, se_inf = mean_se(np.max(np.abs(ek), axis=1) ** 2)
        assert h.value >= m_inf - 5 * se_inf, (k, m_inf, se_inf, h.value)
        assert hq.value >= m_inf - 5 * se_inf
    # the reference itself against the exact moments at the worst vertex
    m2, se2 = mean_se(np.sum(e[:n_paths] ** 2, axis=1))
    assert abs(m2 - tr) <= 5 * se2 + 0.01 * tr, (m2, se2, tr)
    assert m_inf > 0.0249  # the old h is refuted by this very sample


def _closed_loop_check(system, d, u, x0, steps, tau, n_paths, dt, seed):
    """Concrete SDE vs the abstract run (nearest lattice point of the exact xibar each step), constant input."""
    eta = d.eta
    c = np.array([1.5 + u, 1.5])

    def nearest(y):
        return np.sign(y / eta) * np.floor(np.abs(y / eta) + 0.5) * eta

    xhat = [nearest(np.asarray(x0, float))]
    for _ in range(steps):
        xbar = c + (xhat[-1] - c) * math.exp(-tau)  # exact noise-free flow of the linear-in-x drift
        xhat.append(nearest(xbar))
    rng = np.random.default_rng(seed)
    X = np.tile(xhat[0], (n_paths, 1))
    U = np.full((n_paths, 1), u)
    n_sub = int(round(tau / dt))
    h = tau / n_sub
    out = []
    for k in range(1, steps + 1):
        for _ in range(n_sub):
            dW = rng.standard_normal((n_paths, 2)) * math.sqrt(h)
            X = X + _offset_drift_rows(X, U) * h + sum(dW[:, [i]] * (X @ s.T) for i, s in enumerate(SIG1))
        err = np.max(np.abs(X - xhat[k]), axis=1) ** d.q
        m, se = mean_se(err)
        r = m ** (1.0 / d.q)
        se_r = se / (d.q * m ** (1.0 - 1.0 / d.q)) if m > 0 else se
        out.append((k, r, se_r))
    return out


def test_item1_design_no_longer_admits_0_4(offset_case):
    system, cert = offset_case
    d = sb.design(system, cert, 3.0, 0.4, mu=0.1, theorem="beta", finite_inputs=True)
    assert not d.feasible
    assert d.eps_lower_bound > 0.45  # the Monte Carlo ratio at eps = 0.4 was ~0.45
    # a precision the design now certifies survives the closed-loop Monte Carlo check
    eps = 1.1 * d.eps_lower_bound
    d2 = sb.design(system, cert, 3.0, eps, mu=0.1, theorem="beta", finite_inputs=True)
    assert d2.feasible
    for k, r, se in _closed_loop_check(system, d2, 0.2, [2.0, 2.0], 6, 3.0, 3000, 5e-3, seed=11):
        assert r <= eps + 5 * se, (k, r, se, eps)


def test_item1_equilibrium_accepted_by_residual():
    """D away from the origin (0 not in D: the old code still contracted towards 0, outside the enclosure's domain).
    The equilibrium of the input is a reference point, accepted by its residual; the bound stays above the exact
    lower bound ``max_i E e_i^2 <= E||e||_inf^2`` at every vertex and is tighter than the box-centre bound alone."""
    I2 = np.eye(2)
    system = sb.NonlinearSystem(
        _offset_drift,
        2,
        1,
        sb.Box([-0.2], [0.2]),
        sb.Box([1, 1], [2, 2]),
        sigmas=SIG1,
        jacobian_bounds=(-I2, -I2),
        L_u=1.0,
    )
    cert = sb.certify(system, 2, check_pairs=0)
    hq = moment_bound(system, cert, 3.0, "contraction", inputs=[[0.2]])
    assert any("equilibrium" in note for note in hq.notes)
    low = max(
        float(np.max(np.diag(covariance_ode(-I2, np.array([1.7, 1.5]), SIG1, x, 3.0)[1])))
        for x in sb.Box([1, 1], [2, 2]).vertices()
    )
    assert hq.value >= low
    # scipy's root may report failure where the residual is ~1e-15 (pendulum, u = +-1.5): the candidate is kept
    from stochabs_nb.bounds import _approx_equilibrium

    pend = sb.cases.pendulum().system
    c = _approx_equilibrium(pend, np.array([1.5]))
    assert c is not None and np.max(np.abs(pend.f(c, [1.5]))) < 1e-12 and abs(c[0]) > 0.5


# ----------------------------------------------------------------------------- item 7: corollary1, norm="2", m > n
def test_item7_corollary1_norm2_sound_not_below_exact():
    A = np.array([[-1.0]])
    B = np.array([[0.5, 0.5, 0.5, 0.5]])  # m = 4 > n = 1
    system = sb.LinearSystem(A, B, [np.array([[0.4]])], sb.Box([-1] * 4, [1] * 4), sb.Box([-0.01], [0.01]))
    cert = sb.certify(system, 2, check_pairs=0)
    tau = 1.0
    exact = moment_bound(system, cert, tau, "exact_linear").value
    _, C = covariance_ode(A, B @ np.ones(4), [np.array([[0.4]])], np.array([0.01]), tau)
    assert exact == pytest.approx(float(C[0, 0]), rel=1e-6)
    h2 = moment_bound(system, cert, tau, "corollary1", "sound", norm="2").value
    hi = moment_bound(system, cert, tau, "corollary1", "sound", norm="inf").value
    assert h2 >= exact * (1 - 1e-3) and hi >= exact * (1 - 1e-3)
    # for n = 1 the chain is exact up to ||xibar|| <= g: the 2-norm input term is ||B||_2 sqrt(m) = 2 = ||B||_inf
    assert h2 == pytest.approx(hi, rel=1e-6)
    # the paper convention keeps its formula (no sqrt(m) on the input term)
    hp = moment_bound(system, cert, tau, "corollary1", "paper", norm="2").value
    assert hp < h2


# ----------------------------------------------------------------------------- weight="P"
LIN_A = np.array([[-1.0, 0.5], [0.0, -1.5]])
LIN_B = np.array([[1.0], [0.5]])
SIG2 = [np.diag([0.3, 0.1]), np.array([[0.0, 0.2], [0.1, 0.0]])]


def test_weight_P_exact_linear_and_contraction_linear():
    system = sb.LinearSystem(LIN_A, LIN_B, SIG2, sb.Box([-1], [1]), sb.Box([-1, -1], [1, 1]))
    cert = sb.certify(system, 2, check_pairs=0)
    P = cert.P
    tau = 1.0
    hP = moment_bound(system, cert, tau, "exact_linear", weight="P")
    hc = moment_bound(system, cert, tau, "contraction", weight="P")
    assert isinstance(hP, MomentBound) and hP.weight == "P" and hc.weight == "P"
    assert moment_bound(system, cert, tau, "exact_linear").weight == "inf-norm"
    vals = {}
    for x in sb.Box([-1, -1], [1, 1]).vertices():
        for u in (-1.0, 1.0):
            _, C = covariance_ode(LIN_A, LIN_B[:, 0] * u, SIG2, x, tau)
            vals[(tuple(x), u)] = float(np.trace(P @ C))
    worst = max(vals.values())
    assert hP.value == pytest.approx(worst, rel=1e-6)
    assert hc.value >= worst
    # Monte Carlo at the worst vertex
    (xw, uw) = max(vals, key=vals.get)
    rng = np.random.default_rng(5)
    n_paths = 8000
    e = em_errors(
        lambda X, U: X @ LIN_A.T + U @ LIN_B.T,
        SIG2,
        np.tile(xw, (n_paths, 1)),
        np.full((n_paths, 1), uw),
        tau,
        2e-3,
        rng,
    )
    m, se = mean_se(np.einsum("ni,ij,nj->n", e, P, e))
    assert abs(m - worst) <= 5 * se + 0.01 * worst
    assert m - 5 * se <= hP.value
    # finite inputs: the worst case over D's vertices and the given inputs only
    h0 = moment_bound(system, cert, tau, "exact_linear", weight="P", inputs=[[0.0]])
    want0 = max(
        float(np.trace(P @ covariance_ode(LIN_A, np.zeros(2), SIG2, x, tau)[1]))
        for x in sb.Box([-1, -1], [1, 1]).vertices()
    )
    assert h0.value == pytest.approx(want0, rel=1e-6)
    assert h0.value < hP.value


def _nl_drift(x, u):
    return np.array([-2.0 * x[0] + 0.5 * np.tanh(x[1]) + 0.3 + u[0], -1.5 * x[1] + 0.5 * np.sin(x[0]) - 0.2])


def _nl_rows(X, U):
    return np.column_stack(
        [-2.0 * X[:, 0] + 0.5 * np.tanh(X[:, 1]) + 0.3 + U[:, 0], -1.5 * X[:, 1] + 0.5 * np.sin(X[:, 0]) - 0.2]
    )


def test_weight_P_contraction_nonlinear_monte_carlo():
    # d tanh(x2)/dx2 in (0, 1], d sin(x1)/dx1 in [-1, 1]: enclosures valid on all of R^2
    Jlo = np.array([[-2.0, 0.0], [-0.5, -1.5]])
    Jhi = np.array([[-2.0, 0.5], [0.5, -1.5]])
    sig = [np.diag([0.35, 0.25])]
    system = sb.NonlinearSystem(
        _nl_drift, 2, 1, sb.Box([-1], [1]), sb.Box([-1, -1], [1, 1]), sigmas=sig, jacobian_bounds=(Jlo, Jhi), L_u=1.0
    )
    cert = sb.certify(system, 2, check_pairs=0)
    tau = 1.5
    inputs = np.array([[-1.0], [0.0], [1.0]])
    hP = moment_bound(system, cert, tau, "contraction", weight="P", inputs=inputs)
    hI = moment_bound(system, cert, tau, "contraction", inputs=inputs)
    hbox = moment_bound(system, cert, tau, "contraction", weight="P")
    assert hbox.value >= hP.value * (1 - 1e-12)
    rng = np.random.default_rng(17)
    n_paths = 4000
    starts = sb.Box([-1, -1], [1, 1]).vertices()
    X0 = np.repeat(starts, 2 * n_paths, axis=0)
    U = np.tile(np.repeat([[-1.0], [1.0]], n_paths, axis=0), (len(starts), 1))
    e = em_errors(_nl_rows, sig, X0, U, tau, 2e-3, rng)
    P = cert.P
    for k in range(2 * len(starts)):
        ek = e[k * n_paths : (k + 1) * n_paths]
        m, se = mean_se(np.einsum("ni,ij,nj->n", ek, P, ek))
        assert m - 5 * se <= hP.value, (k, m, se, hP.value)
        mi, sei = mean_se(np.max(np.abs(ek), axis=1) ** 2)
        assert mi - 5 * sei <= hI.value
    # the inf-norm bound is the P-weighted one times max_i (P^-1)_ii
    assert hI.value == pytest.approx(hP.value * float(np.max(np.diag(np.linalg.inv(P)))), rel=1e-9)


def test_weight_bad_input_and_cache():
    system = sb.LinearSystem(LIN_A, LIN_B, SIG2, sb.Box([-1], [1]), sb.Box([-1, -1], [1, 1]))
    cert = sb.certify(system, 2, check_pairs=0)
    for method in ("corollary1", "lem_moment_est", "lemma3"):
        with pytest.raises(ValueError, match="exact_linear.*contraction"):
            moment_bound(system, cert, 1.0, method, weight="P")
    with pytest.raises(ValueError, match="exact_linear.*contraction"):
        moment_bound(system, cert, 1.0, "auto", "paper", weight="P")  # paper default is corollary1
    with pytest.raises(ValueError, match="weight must be"):
        moment_bound(system, cert, 1.0, "exact_linear", weight="I")
    a = moment_bound(system, cert, 1.0, "exact_linear", weight="P")
    b = moment_bound(system, cert, 1.0, "exact_linear")
    assert a.weight == "P" and b.weight == "inf-norm" and a is not b
    assert moment_bound(system, cert, 1.0, "exact_linear", weight="P") is a  # cached under its own key
