"""Property test (issue 9, "Tests and report"): every design the sound convention calls admissible survives a
seeded Monte Carlo check of the concrete SDE against the abstract run.

Random stable linear systems and nonlinear systems ``f(x, u) = A x + C tanh(x) + B u + c0`` (``f(0, 0) = c0 != 0``)
with linear multiplicative noise (n = 2, 3). The Jacobian of the nonlinear drift is ``A + C diag(sech^2 x)`` with
``sech^2 in (0, 1]``, so the entrywise enclosure ``A + [min(0, C), max(0, C)]`` is rigorous on all of R^n (paths may
leave D without leaving the enclosure's domain). For each system: certify (q = 2, and q = 1 with the same P), then
:func:`stochabs_nb.design` in the sound convention with finite inputs ``U_q = [U]_0.5`` for a few (tau, epsilon):
Theorem ``main_theorem2`` (``"beta"``) for q = 2, Theorem ``main_theorem`` (``"lyapunov"``) for q = 1, and the
P-weighted L2 rule (``"weighted"``) for q = 1 and 2. For every
feasible design the abstract run is built from a grid point (nearest lattice point of the noise-free successor each
step, under a random input sequence from U_q) and the concrete SDE is simulated from the same point with an
independent NumPy Euler-Maruyama reference; the test asserts ``(E ||xi(k tau) - xhat_k||_inf^q)^{1/q} <= epsilon + 5
SE`` for k = 1..10 (SE by the delta method). The epsilon of each design is 1.05 times its lower bound.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import solve_ivp

import stochabs_nb as sb

MU = 0.5
N_PATHS = 4000
STEPS = 10
DT = 0.025  # Euler-Maruyama step (at least 25 per sampling interval)
#: (q, theorem, tau) of the designs checked for each system
DESIGNS = (
    (2, "beta", 0.5),
    (2, "beta", 1.5),
    (2, "beta", 3.0),
    (1, "lyapunov", 0.5),
    (2, "weighted", 0.5),
    (1, "weighted", 1.5),
)


def _stable(rng, n, margin):
    M = rng.normal(size=(n, n))
    return M - (np.max(np.linalg.eigvals(M).real) + margin) * np.eye(n)


def _noise(rng, n):
    out = [np.diag(rng.uniform(0.05, 0.3, n))]
    G = rng.normal(size=(n, n))
    out.append(0.12 * G / np.linalg.norm(G, 2))
    return out


def _linear_case(rng, n):
    A = _stable(rng, n, rng.uniform(1.0, 2.0))
    B = rng.normal(size=(n, 1)) * 0.5
    sig = _noise(rng, n)
    system = sb.LinearSystem(A, B, sig, sb.Box([-1.0], [1.0]), sb.Box([-1.0] * n, [1.0] * n), name=f"lin{n}")
    return dict(system=system, A=A, B=B, C=None, sig=sig, c0=np.zeros(n))


def _nonlinear_case(rng, n):
    A = _stable(rng, n, rng.uniform(2.0, 3.0))
    C = np.diag(rng.uniform(-0.8, 0.8, n))
    C[0, n - 1] = rng.uniform(-0.6, 0.6)
    B = rng.normal(size=(n, 1)) * 0.5
    c0 = rng.uniform(-0.6, 0.6, n)  # f(0, 0) != 0: the equilibrium is away from the origin
    sig = _noise(rng, n)
    Jlo, Jhi = A + np.minimum(C, 0.0), A + np.maximum(C, 0.0)

    def f(x, u, A=A, C=C, B=B, c0=c0):
        return A @ x + C @ np.tanh(x) + B @ u + c0

    system = sb.NonlinearSystem(
        f,
        n,
        1,
        sb.Box([-1.0], [1.0]),
        sb.Box([-1.0] * n, [1.0] * n),
        sigmas=sig,
        jacobian_bounds=(Jlo, Jhi),
        L_u=float(np.max(np.sum(np.abs(B), axis=1))),
        name=f"nl{n}",
    )
    return dict(system=system, A=A, B=B, C=C, sig=sig, c0=c0)


def _cases():
    rng = np.random.default_rng(20261216)
    out = [_linear_case(rng, n) for n in (2, 3, 2, 3)]
    out += [_nonlinear_case(rng, n) for n in (2, 3, 2)]
    return out


CASES = _cases()


def _drift_rows(case, X, u):
    out = X @ case["A"].T + (u @ case["B"].T + case["c0"])[None, :]
    if case["C"] is not None:
        out = out + np.tanh(X) @ case["C"].T
    return out


def _xbar(case, x, u, tau):
    """Noise-free successor, independently of the package (expm for linear, DOP853 at 1e-12 for nonlinear)."""
    n = x.size
    if case["C"] is None:
        M = np.zeros((n + 1, n + 1))
        M[:n, :n] = case["A"]
        M[:n, n] = case["B"] @ u
        return (sla.expm(M * tau) @ np.concatenate([x, [1.0]]))[:n]
    sol = solve_ivp(
        lambda t, y: _drift_rows(case, y[None, :], u)[0], (0.0, tau), x, method="DOP853", rtol=1e-12, atol=1e-13
    )
    return sol.y[:, -1]


def _nearest(y, eta):
    return np.sign(y / eta) * np.floor(np.abs(y / eta) + 0.5) * eta


def _check_design(case, d, x0, rng):
    system = case["system"]
    n = system.n
    eta, tau, q = d.eta, d.tau, d.q
    inputs = system.input_grid(MU)
    xhat = [_nearest(np.asarray(x0, float), eta)]
    us = []
    for _ in range(STEPS):
        u = inputs[rng.integers(len(inputs))]
        nxt = _nearest(_xbar(case, xhat[-1], u, tau), eta)
        if not bool(system.D.contains(nxt, 1e-12)):
            break  # the abstract run would enter the sink: stop the comparison here
        us.append(u)
        xhat.append(nxt)
    X = np.tile(xhat[0], (N_PATHS, 1))
    substeps = max(25, int(math.ceil(tau / DT)))
    h = tau / substeps
    sq = math.sqrt(h)
    p = len(case["sig"])
    S_all = np.concatenate(case["sig"], axis=0)  # (p n, n): row block i is sigma_i
    worst = []
    for k, u in enumerate(us, start=1):
        for _ in range(substeps):
            dW = rng.standard_normal((N_PATHS, p)) * sq
            noise = np.einsum("np,npj->nj", dW, (X @ S_all.T).reshape(N_PATHS, p, n))
            X = X + _drift_rows(case, X, u) * h + noise
        err = np.max(np.abs(X - xhat[k]), axis=1) ** q
        m = float(err.mean())
        se = float(err.std(ddof=1) / math.sqrt(N_PATHS))
        r = m ** (1.0 / q)
        se_r = se / (q * m ** (1.0 - 1.0 / q)) if m > 0 else se
        worst.append(r / d.epsilon)
        assert r <= d.epsilon + 5 * se_r, (
            f"{system.name}: theorem {d.theorem}, q={q}, tau={tau}, eps={d.epsilon:.4g}, eta={eta:.4g}, "
            f"x0={xhat[0].tolist()}, k={k}: (E||xi - xhat||^q)^(1/q) = {r:.4g} +- {se_r:.2g} > eps"
        )
    return max(worst) if worst else 0.0


@pytest.mark.parametrize("idx", range(len(CASES)), ids=[c["system"].name + f"_{i}" for i, c in enumerate(CASES)])
def test_sound_designs_survive_monte_carlo(idx):
    case = CASES[idx]
    system = case["system"]
    c2 = sb.certify(system, 2, check_pairs=0)
    c1 = sb.certify(system, 1, P=c2.P, check_pairs=0)
    rng = np.random.default_rng(1000 + idx)
    checked = 0
    for q, th, tau in DESIGNS:
        cert = c2 if q == 2 else c1
        lb = sb.design(system, cert, tau, 1.0, mu=MU, theorem=th, finite_inputs=True).eps_lower_bound
        if not math.isfinite(lb) or lb > 5.0:
            continue  # e.g. main_theorem2 needs tau > ln(beta_coef)/kappa
        d = sb.design(system, cert, tau, 1.05 * lb, mu=MU, theorem=th, finite_inputs=True)  # just above the bound
        if not d.feasible:
            continue
        x0 = 0.9 * np.where(rng.random(system.n) < 0.5, -1.0, 1.0)  # near a corner of D
        _check_design(case, d, x0, rng)
        checked += 1
    assert checked >= 2, f"{system.name}: fewer than two feasible designs were checked"
