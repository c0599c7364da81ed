"""Sound design rules (issue 9, items 2, 6, 9, 10): refusals, covering radius, nearest successors, the P-weighted
L2 rule and "auto", each checked against an independent computation (exact moment ODEs, brute force, seeded Monte
Carlo with 5 standard errors).  See docs/sound_theorems.md for the proofs."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import solve_ivp

from stochabs_nb import Box, BoxUnion, FiniteSet, LinearSystem, cases
from stochabs_nb.certificates import certify
from stochabs_nb.bisimulation import (
    design,
    epsilon_lower_bound,
    covering_radius,
    largest_eta_with_cover,
    weighted_constants,
    integration_error_allowance,
)


# ----------------------------------------------------------------------------- helpers
def _discretise(s, tau):
    n, m = s.n, s.m
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = s.A, s.B
    E = sla.expm(M * tau)
    return E[:n, :n], E[:n, n:]


def _round(x, eta):
    q = x / eta
    return np.sign(q) * np.floor(np.abs(q) + 0.5) * eta


def _abstract_and_concrete(s, tau, eta, x0, xq0, inputs, n_paths, dt, rng):
    """Abstract run (nearest successors, exact linear flow) and Euler-Maruyama paths of the concrete SDE under the
    same input sequence; returns the per-step samples of ||xi_k - xhat_k||_inf, k = 1..K."""
    Ad, Bd = _discretise(s, tau)
    xq = np.array(xq0, float)
    X = np.tile(np.asarray(x0, float), (n_paths, 1))
    steps = int(round(tau / dt))
    h = tau / steps
    out = []
    for u in inputs:
        u = np.atleast_1d(np.asarray(u, float))
        xq = _round(Ad @ xq + Bd @ u, eta)
        assert bool(s.D.contains(xq, 1e-9)), "the abstract run left D: choose other inputs"
        for _ in range(steps):
            dW = rng.normal(scale=math.sqrt(h), size=(n_paths, len(s.sigmas)))
            noise = sum(dW[:, [i]] * (X @ sg.T) for i, sg in enumerate(s.sigmas))
            X = X + h * (X @ s.A.T + u @ s.B.T) + noise
        out.append(np.max(np.abs(X - xq), axis=1))
    return out


def _moment_ok(err, q, eps):
    """(E e^q)^{1/q} <= eps within 5 standard errors (delta method); returns the estimate."""
    v = err**q
    mean, se = v.mean(), v.std(ddof=1) / math.sqrt(v.size)
    est = mean ** (1.0 / q)
    se_est = se * est / (q * mean) if mean > 0 else 0.0
    assert est - 5 * se_est <= eps, (est, se_est, eps)
    return est, se_est


# ----------------------------------------------------------------------------- item 2: main_theorem, q = 2
@pytest.fixture(scope="module")
def case_a():
    """d xi = (-xi + u) dt + 0.8 xi dW, D = U = [0.9, 1.1], tau = 2 (issue 9, item 2)."""
    s = LinearSystem(
        np.array([[-1.0]]),
        np.array([[1.0]]),
        [np.array([[0.8]])],
        U=Box([0.9], [1.1]),
        D=Box([0.9], [1.1]),
        name="item2",
    )
    return s, certify(s, 2, check_pairs=0)


def test_item2_main_theorem_q2_refused_and_old_claim_false(case_a):
    s, c = case_a
    with pytest.raises(ValueError, match="refused.*theorem='beta'.*theorem='weighted'.*theorem='auto'"):
        design(s, c, 2.0, 0.6, mu=0.1, finite_inputs=True)
    with pytest.raises(ValueError, match="q = 2"):
        epsilon_lower_bound(s, c, 2.0, theorem="lyapunov", finite_inputs=True, mu=0.1)
    # the paper convention keeps the printed theorem
    d = design(s, c, 2.0, 0.6, mu=0.1, finite_inputs=True, convention="paper", h_method="exact_linear")
    assert d.theorem == "lyapunov" and np.isfinite(d.eps_lower_bound)
    # independent: the moment ODE m' = -m + u, s' = (-2 + 0.64) s + 2 u m from x = u = 1.1 gives
    # Var xi(2) = 0.532 > 0.6^2: the former sound claim (eps = 0.6 certified) was false
    u = 1.1
    sol = solve_ivp(
        lambda t, y: [-y[0] + u, (-2 + 0.64) * y[1] + 2 * u * y[0]], (0, 2.0), [1.1, 1.21], rtol=1e-11, atol=1e-12
    )
    var = sol.y[1, -1] - sol.y[0, -1] ** 2
    assert var == pytest.approx(0.532, abs=1e-3) and var > 0.6**2
    # the sound rules need eps >= sqrt(Var)/(1 - e^{-kappa_hat tau/2}) > sqrt(Var)
    lb = epsilon_lower_bound(s, c, 2.0, theorem="auto", finite_inputs=True, mu=0.1)
    assert lb > math.sqrt(var)
    assert not design(s, c, 2.0, 0.6, mu=0.1, theorem="auto", finite_inputs=True).feasible


def test_item2_auto_survives_monte_carlo(case_a):
    s, c = case_a
    d = design(s, c, 2.0, 1.1, mu=0.1, theorem="auto", finite_inputs=True)
    assert d.feasible and d.certified and d.theorem in ("beta", "weighted")
    assert d.binding.startswith(d.theorem + ":") and "auto:" in d.message
    eta = d.eta_max
    xq0 = _round(np.array([1.1]), eta)
    while xq0[0] > 1.1 + 1e-12:
        xq0 = xq0 - eta
    assert abs(1.1 - xq0[0]) <= d.cover + 1e-12
    rng = np.random.default_rng(20261216)
    errs = _abstract_and_concrete(s, 2.0, eta, [1.1], xq0, [[1.1]] * 4, 20000, 4e-3, rng)
    ests = [_moment_ok(e, 2, d.epsilon)[0] for e in errs]
    # ... and the refuted claim eps = 0.6 is violated (more than 5 standard errors) at the first step
    for e in errs[:1]:
        v = e**2
        est = math.sqrt(v.mean())
        se = v.std(ddof=1) / math.sqrt(v.size) / (2 * est)
        assert est - 5 * se > 0.6
    assert max(ests) > 0.6 * d.epsilon  # the check is not vacuous


def test_q1_gamma_hat_is_global():
    """For q = 1, V = sqrt(d^T P d) is a norm: |V(x, y) - V(x, z)| <= gamma_hat ||y - z||_inf anywhere in R^n."""
    c = cases.dc_motor()
    cert = certify(c.system, 1, P=c.params["P"], finite_inputs=True, check_pairs=0)
    g = cert.constants("sound", True).gamma_hat
    assert g == pytest.approx(math.sqrt(weighted_constants(cert)["vmax"]), rel=1e-12)
    rng = np.random.default_rng(5)
    x, y, z = (rng.normal(scale=1e3, size=(20000, 2)) for _ in range(3))  # far outside D = [-5, 5]^2
    lhs = np.abs(cert.V(x, y) - cert.V(x, z))
    assert np.all(lhs <= g * np.max(np.abs(y - z), axis=1) * (1 + 1e-12))
    assert np.max(lhs / (g * np.max(np.abs(y - z), axis=1))) > 0.9  # and the constant is nearly attained


# ----------------------------------------------------------------------------- item 6: finite_inputs default
def test_finite_inputs_default_follows_input_set():
    A, B, sg = -np.eye(2), np.array([[0.0], [1.0]]), [0.1 * np.eye(2)]
    box = LinearSystem(A, B, sg, U=Box([-1], [1]), D=Box([-1, -1], [1, 1]))
    fin = LinearSystem(A, B, sg, U=FiniteSet([[-1.0], [0.0], [1.0]]), D=Box([-1, -1], [1, 1]))
    cb, cf = certify(box, 2, check_pairs=0), certify(fin, 2, check_pairs=0)
    assert not cb.finite_inputs_default and cf.finite_inputs_default
    db = design(box, cb, 1.0, 1.0, mu=0.5, theorem="beta")
    assert db.mu_cond == 0.5 and "for every input in U" in db.message
    # explicit finite inputs (Remark remark5): the claim covers U_q only, and says so
    dq = design(box, cb, 1.0, 1.0, mu=0.5, theorem="beta", finite_inputs=True)
    assert dq.mu_cond == 0.0 and "U_q = [U]_0.5 = {-1, -0.5, 0, 0.5, 1} only" in dq.message
    df = design(fin, cf, 1.0, 1.0, theorem="weighted")
    assert df.mu_cond == 0.0 and "for every input in the finite set U" in df.message
    # the constants follow the certificate's choice: kappa = kappa_hat/2 with continuous inputs (Young split)
    assert cb.constants("sound").kappa == pytest.approx(cb.kappa_hat / 2)
    assert cf.constants("sound").kappa == pytest.approx(cf.kappa_hat)
    # the case studies keep finite inputs explicitly (the paper's Remark remark5)
    for case in (cases.dc_motor(), cases.pendulum()):
        assert case.params["finite_inputs"] is True
        assert cases.paper_certificate(case).finite_inputs_default


# ----------------------------------------------------------------------------- item 9: covering radius
def _brute_cover(boxes, eta, n_samples=4001):
    """max over a dense sample of D (per axis, then combined: inf-norm) of the distance to [D]_eta."""
    worst = 0.0
    for b in boxes:
        per_axis = []
        for lo, hi in zip(b.lo, b.hi):
            xs = np.linspace(lo, hi, n_samples)
            ks = np.arange(math.ceil(lo / eta - 1e-9), math.floor(hi / eta + 1e-9) + 1) * eta
            per_axis.append(np.max(np.min(np.abs(xs[:, None] - ks[None, :]), axis=1)))
        worst = max(worst, max(per_axis))
    return worst


@pytest.mark.parametrize(
    "lo, hi, eta",
    [(-1.0, 1.0, 0.1), (-1.0, 1.0, 0.3), (0.05, 1.0, 0.1), (0.9, 1.1, 0.07), (-5.0, 5.0, 0.0491), (0.31, 0.77, 0.2)],
)
def test_covering_radius_box_exact(lo, hi, eta):
    B = Box([lo, lo - 0.013], [hi, hi + 0.02])
    r = covering_radius(B, eta)
    brute = _brute_cover([B], eta)
    step = (hi - lo + 0.04) / 4000
    assert brute <= r + 1e-12 and r <= brute + step
    assert r <= eta + 1e-12
    if abs(lo / eta - round(lo / eta)) < 1e-12 and abs(hi / eta - round(hi / eta)) < 1e-12:
        assert covering_radius(Box([lo], [hi]), eta) == pytest.approx(eta / 2)


def test_covering_radius_union_is_an_upper_bound():
    U = BoxUnion([Box([0.0, 0.0], [1.03, 1.0]), Box([0.52, 0.41], [2.07, 1.0])])
    rng = np.random.default_rng(1)
    from stochabs_nb.grid import Grid

    for eta in (0.1, 0.17, 0.25):
        r = covering_radius(U, eta)
        pts = Grid(U, eta).points()
        X = U.sample(20000, rng)
        d = np.min(np.max(np.abs(X[:, None, :] - pts[None, :, :]), axis=2), axis=1)
        assert d.max() <= r + 1e-12


def test_largest_eta_with_cover_against_scan():
    for B, c, eta_hi in (
        (Box([-1, -1], [1, 1]), 0.03, 0.2),
        (Box([0.05, -0.3], [1.0, 0.7]), 0.041, 0.09),
        (Box([0.9], [1.1]), 0.06, 0.2),
    ):
        e = largest_eta_with_cover(B, c, eta_hi)
        assert 0 < e <= eta_hi and covering_radius(B, e) <= c * (1 + 1e-12)
        scan = np.linspace(1e-4, eta_hi, 20001)
        ok = [x for x in scan if covering_radius(B, x) <= c]
        assert max(ok) <= e * (1 + 1e-9)


# ----------------------------------------------------------------------------- item 9: design keywords
def test_successor_modes_and_integration_error():
    c = cases.dc_motor()
    s, cert = c.system, cases.sound_certificate(c)
    dn = design(s, cert, 0.01, 1.0, mu=0.1)
    da = design(s, cert, 0.01, 1.0, mu=0.1, successors="all")
    assert dn.successors == "nearest" and da.successors == "all"
    e = integration_error_allowance(s, dn.eta)
    assert dn.integration_error == pytest.approx(e) and dn.eta_eff == pytest.approx(dn.eta / 2 + e)
    assert da.eta_eff == pytest.approx(da.eta * (1 + 1e-9) + 2 * integration_error_allowance(s, da.eta))
    assert dn.eta_max / da.eta_max == pytest.approx(2.0, rel=1e-5)
    # a given integration error enters as a constant
    dg = design(s, cert, 0.01, 1.0, mu=0.1, integration_error=1e-3)
    T = dn.eta_max * (0.5 + 1e-6)  # the step condition's bound on eta_eff (it binds here)
    assert dg.integration_error == 1e-3 and dg.eta_max == pytest.approx(2 * (T - 1e-3), rel=1e-9)
    # every condition holds at eta_max and the step condition fails just above it
    assert all(cd.holds for cd in dn.conditions)
    assert not design(s, cert, 0.01, 1.0, mu=0.1, eta=dn.eta_max * 1.001).feasible
    # the paper convention keeps eta as printed
    dp = design(s, cases.paper_certificate(c), 0.01, 1.0, mu=0.1, convention="paper", h_method="corollary1", eta=0.01)
    assert dp.eta_eff == 0.01 and dp.integration_error == 0.0 and dp.cover == 0.01
    with pytest.raises(ValueError, match="successors"):
        design(s, cert, 0.01, 1.0, mu=0.1, successors="some")
    with pytest.raises(ValueError, match="integration_error"):
        design(s, cert, 0.01, 1.0, mu=0.1, integration_error=-1.0)


def _linear2():
    A = np.array([[-1.0, 0.8], [-0.3, -1.2]])
    B = np.array([[0.0], [1.0]])
    return LinearSystem(
        A, B, [0.04 * np.eye(2)], U=FiniteSet([[-0.4], [0.0], [0.4]]), D=Box([-1, -1], [1, 1]), name="lin2"
    )


@pytest.mark.parametrize("q, theorem", [(1, "lyapunov"), (2, "beta"), (2, "weighted")])
def test_nearest_successors_at_eta_max_monte_carlo(q, theorem):
    """The abstract run with nearest successors at the new eta_max keeps (E ||xi_k - xhat_k||^q)^{1/q} <= eps."""
    s = _linear2()
    cert = certify(s, q, check_pairs=0)
    tau, eps = 1.0, 0.25
    d = design(s, cert, tau, eps, theorem=theorem)
    assert d.feasible and d.certified and d.successors == "nearest"
    eta = d.eta_max
    xq0 = _round(np.array([0.3, -0.2]), eta)
    x0 = xq0 + d.cover * np.array([1.0, -1.0])  # an initial state at the covering radius
    rng = np.random.default_rng(7 + q)
    inputs = [[0.4], [0.4], [-0.4], [0.0], [-0.4], [0.4], [0.0], [-0.4]]
    errs = _abstract_and_concrete(s, tau, eta, x0, xq0, inputs, 3000, 5e-3, rng)
    ests = [_moment_ok(e, q, eps)[0] for e in errs]
    assert max(ests) > 0.05 * eps  # the check is not vacuous


@pytest.mark.parametrize("q", [1, 2])
def test_nearest_successors_nearly_tight_1d(q):
    """An adversarial abstract run: the nearest successor of the top grid point is itself, with a rounding error just
    under eta/2 at every step, so the concrete mean drifts away by (eta/2)/(1 - e^{-tau}); with weak noise the
    measured (E |xi_k - xhat_k|^2)^{1/2} reaches ~94% of eps at eta = eta_max (a transition radius below eta/2, or an
    eta_max above the new one, would be refuted here)."""
    tau, eps, sig = 1.0, 0.3, 0.01
    a = math.exp(-tau)
    u = 1.8
    for _ in range(4):  # the input that puts the noise-free successor of the top state 0.999 eta/2 below it
        s = LinearSystem(
            np.array([[-1.0]]),
            np.array([[1.0]]),
            [np.array([[sig]])],
            U=FiniteSet([[u]]),
            D=Box([1.0], [2.0]),
            name="tight1",
        )
        cert = certify(s, q, check_pairs=0)
        d = design(s, cert, tau, eps, theorem="auto")
        top = math.floor(2.0 / d.eta_max + 1e-9) * d.eta_max
        u = top - 0.999 * d.eta_max / (2 * (1 - a))
    s = LinearSystem(
        np.array([[-1.0]]),
        np.array([[1.0]]),
        [np.array([[sig]])],
        U=FiniteSet([[u]]),
        D=Box([1.0], [2.0]),
        name="tight1",
    )
    cert = certify(s, q, check_pairs=0)
    d = design(s, cert, tau, eps, theorem="auto")
    assert d.feasible and d.certified and d.successors == "nearest"
    eta = d.eta_max
    top = math.floor(2.0 / eta + 1e-9) * eta
    rng = np.random.default_rng(100 + q)
    errs = _abstract_and_concrete(s, tau, eta, [top], [top], [[u]] * 8, 4000, 1e-3, rng)
    ests = [_moment_ok(e, 2, eps)[0] for e in errs]  # second moment: bounds the first one too
    for e in errs:
        _moment_ok(e, 1, eps)
    assert max(ests) > 0.9 * eps  # nearly tight
    # with the former transition radius eta the largest eta was half as large
    assert design(s, cert, tau, eps, theorem="auto", successors="all").eta_max == pytest.approx(eta / 2, rel=1e-5)


# ----------------------------------------------------------------------------- item 10: the P-weighted L2 rule
@pytest.fixture(scope="module")
def lin3():
    A = np.array([[-1.0, 1.0, 0.0], [-1.0, -1.0, 0.5], [0.0, 0.0, -2.0]])
    B = np.array([[0.0], [0.0], [1.0]])
    s = LinearSystem(
        A, B, [0.1 * np.eye(3)], U=FiniteSet([[-0.5], [0.0], [0.5]]), D=Box([-1] * 3, [1] * 3), name="lin3"
    )
    return s, certify(s, 2, check_pairs=0), certify(s, 1, check_pairs=0)


def test_weighted_rule_constants_and_bounds(lin3):
    s, c2, c1 = lin3
    wc = weighted_constants(c2)
    # c_inf: max ||d||_inf over the unit P-ball; vmax: max d^T P d over the unit inf-ball (independent sampling)
    rng = np.random.default_rng(3)
    D = rng.normal(size=(200000, 3))
    nP = np.sqrt(np.einsum("ni,ij,nj->n", D, c2.P, D))
    assert np.max(np.max(np.abs(D), axis=1) / nP) <= wc["c_inf"] * (1 + 1e-12)
    assert np.max(np.max(np.abs(D), axis=1) / nP) > 0.97 * wc["c_inf"]
    assert wc["c_inf"] <= 1 / math.sqrt(c2.lambda_min) * (1 + 1e-12)
    S = rng.uniform(-1, 1, size=(200000, 3))
    assert np.max(np.einsum("ni,ij,nj->n", S, c2.P, S)) <= wc["vmax"] * (1 + 1e-12)
    tau = 0.2
    w = epsilon_lower_bound(s, c2, tau, theorem="weighted")
    assert math.isinf(epsilon_lower_bound(s, c2, tau, theorem="beta"))  # main_theorem2 needs tau > ln(beta)/kappa
    lyap = epsilon_lower_bound(s, c1, tau, theorem="lyapunov")
    assert np.isfinite(w) and lyap > 1.5 * w  # main_theorem (q = 1) needs a 1.76x larger epsilon here
    assert epsilon_lower_bound(s, c2, tau, theorem="auto") == pytest.approx(w)


def test_weighted_rule_monte_carlo_3d(lin3):
    s, c2, _ = lin3
    tau, eps = 0.2, 0.5
    d = design(s, c2, tau, eps, theorem="weighted")
    assert d.feasible and d.certified and d.h_P is not None and d.binding == "weighted_step"
    eta = d.eta_max
    xq0 = _round(np.array([0.2, -0.3, 0.1]), eta)
    x0 = xq0 + d.cover * np.array([1.0, 1.0, -1.0])
    rng = np.random.default_rng(11)
    inputs = [[0.5]] * 4 + [[-0.5]] * 4 + [[0.0]] * 2
    errs = _abstract_and_concrete(s, tau, eta, x0, xq0, inputs, 3000, 2e-3, rng)
    for e in errs:  # (E ||.||_inf^2)^{1/2} <= eps, hence also the first moment
        _moment_ok(e, 2, eps)
        _moment_ok(e, 1, eps)


# ----------------------------------------------------------------------------- items E and F
def test_not_certified_with_sampled_enclosure_and_scope_message():
    c = cases.pendulum()
    co = cases.sound_certificate(c)
    d = design(c.system, co, 3.0, 0.085, mu=0.5, theorem="auto")
    assert d.feasible and d.theorem == "weighted"
    assert d.eps_lower_bound < 0.0778  # below the paper's own (unsound) main_theorem2 bound
    if getattr(c.system, "enclosure_scope", "D") == "D":
        assert "paths that stay in D" in d.message
    sampled = dataclasses.replace(co, rigorous_enclosure=False, _cache={})
    ds = design(c.system, sampled, 3.0, 0.085, mu=0.5, theorem="beta")
    assert ds.feasible and not ds.certified and ds.message.startswith("Estimate (not certified): ")
    assert design(c.system, co, 3.0, 0.085, mu=0.5, theorem="beta").certified
    dp = design(
        c.system,
        cases.paper_certificate(c),
        3.0,
        0.085,
        mu=0.5,
        theorem="beta",
        convention="paper",
        h_method="corollary1",
        norm="2",
    )
    assert dp.feasible and not dp.certified  # the paper convention is not a certificate


def test_rules_that_do_not_apply_say_which_does():
    s = _linear2()
    c2 = certify(s, 2, check_pairs=0)
    box = LinearSystem(s.A, s.B, list(s.sigmas), U=Box([-0.4], [0.4]), D=s.D)
    cb = certify(box, 2, check_pairs=0)
    with pytest.raises(ValueError, match="weighted.*finite_inputs=True.*theorem='beta'"):
        design(box, cb, 1.0, 0.5, mu=0.2, theorem="weighted")
    with pytest.raises(ValueError, match="sound rule.*convention='sound'"):
        design(s, c2, 1.0, 0.5, theorem="weighted", convention="paper")
    with pytest.raises(ValueError, match="theorem must be"):
        design(s, c2, 1.0, 0.5, theorem="lemma9")
    # auto skips what does not apply and says so
    d = design(box, cb, 1.0, 0.5, mu=0.2, theorem="auto")
    assert d.theorem == "beta" and "not applicable: lyapunov, weighted" in d.message
    names = [x[0] for x in d.candidates]
    assert names == ["beta", "lyapunov", "weighted"]
    # paper convention: auto chooses among the printed theorems only
    dp = design(s, c2, 1.0, 0.5, theorem="auto", convention="paper", h_method="exact_linear")
    assert dp.theorem in ("lyapunov", "beta")


def test_noise_free_precision_weighted_and_refusals(lin3):
    """Noise-free (h = 0) weighted precision against deterministic nearest-successor runs of the noise-free flow."""
    from stochabs_nb.bisimulation import noise_free_precision

    s, c2, _ = lin3
    tau, eta = 0.2, 0.05
    prec = noise_free_precision(c2, tau, eta, theorem="weighted")
    Ad, Bd = _discretise(s, tau)
    rng = np.random.default_rng(4)
    X = rng.uniform(-0.5, 0.5, size=(5000, 3))
    Xq = _round(X, eta)
    worst = 0.0
    for _ in range(30):
        u = s.U.points[rng.integers(3, size=5000)]
        X = X @ Ad.T + u @ Bd.T
        Xq = _round(Xq @ Ad.T + u @ Bd.T, eta)
        worst = max(worst, float(np.max(np.abs(X - Xq))))
    assert worst <= prec and worst > 0.1 * prec
    with pytest.raises(ValueError, match="beta"):
        noise_free_precision(c2, tau, eta, theorem="lyapunov")
    with pytest.raises(ValueError, match="sound rule"):
        noise_free_precision(c2, tau, eta, theorem="weighted", convention="paper")
