"""Independent NumPy/SciPy computations of the core formulas, for the tests.

Written from the paper's equations directly (and NOTES), deliberately without the package's helpers.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import scipy.linalg as sla
from scipy.integrate import quad


def best_kappa_hat(A_list, sigmas, P):
    """max k with P J + J^T P + sum s^T P s + k P <= 0 for all J, by bisection on eigenvalues (no GEVP)."""
    S = sum(s.T @ P @ s for s in sigmas)
    lo, hi = -1e4, 1e4
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        ok = all(np.linalg.eigvalsh(P @ J + J.T @ P + S + mid * P)[-1] <= 0 for J in A_list)
        lo, hi = (mid, hi) if ok else (lo, mid)
    return lo


def corollary1_h(A, B, sigmas, P, kappa_hat, Xmax, Umax, tau, convention, norm=np.inf):
    """Eq up_bound3 by adaptive quadrature (nested quad)."""
    n = A.shape[0]
    S = sum(s.T @ P @ s for s in sigmas)
    lS = np.linalg.eigvalsh(S)[-1]
    lmin = np.linalg.eigvalsh(P)[0]
    nrm = lambda M: np.linalg.norm(M, norm)  # noqa: E731

    # inner integral tabulated once by adaptive quadrature on a grid, then interpolated (cubic)
    from scipy.interpolate import CubicSpline

    sg = np.linspace(0, tau, 201)
    G = np.concatenate(
        [
            [0.0],
            np.cumsum(
                [quad(lambda r: nrm(sla.expm(A * r) @ B), a, b, epsabs=1e-13)[0] for a, b in zip(sg[:-1], sg[1:])]
            ),
        ]
    )
    Gs = CubicSpline(sg, G)

    def g(s):
        return nrm(sla.expm(A * s)) * Xmax + float(Gs(s)) * Umax

    if convention == "paper":
        I = quad(lambda s: g(s) ** 2, 0, tau, limit=200, epsrel=1e-8)[0]
        return n * lS * math.exp(-kappa_hat * tau) / lmin * I
    I = quad(lambda s: math.exp(-kappa_hat * (tau - s)) * g(s) ** 2, 0, tau, limit=200, epsrel=1e-8)[0]
    return n * lS / lmin * I


def exact_mismatch_trace(A, B, sigmas, x, u, tau):
    """Tr E[(xi - xibar)(xi - xibar)^T] by integrating the covariance ODE with solve_ivp."""
    from scipy.integrate import solve_ivp

    n = A.shape[0]

    def rhs(t, y):
        m = y[:n]
        C = y[n:].reshape(n, n)
        dm = A @ m + B @ u
        dC = A @ C + C @ A.T + sum(s @ (C + np.outer(m, m)) @ s.T for s in sigmas)
        return np.concatenate([dm, dC.ravel()])

    y0 = np.concatenate([x, np.zeros(n * n)])
    sol = solve_ivp(rhs, (0, tau), y0, rtol=1e-11, atol=1e-14, method="DOP853")
    C = sol.y[n:, -1].reshape(n, n)
    return float(np.trace(C))


def em_mismatch(f, sigma_mats, x0, u, tau, dt, n_paths, rng):
    """Monte Carlo (Euler-Maruyama) sample of ||xi(tau) - xibar(tau)||_inf^2, xibar with the same scheme."""
    steps = int(round(tau / dt))
    X = np.tile(x0, (n_paths, 1)).astype(float)
    Xb = x0.astype(float).copy()
    p = len(sigma_mats)
    for _ in range(steps):
        dW = rng.standard_normal((n_paths, p)) * math.sqrt(dt)
        diff = sum(dW[:, [i]] * (X @ sigma_mats[i].T) for i in range(p))
        X = X + f(X, u) * dt + diff
        Xb = Xb + f(Xb[None, :], u)[0] * dt
    return np.max(np.abs(X - Xb), axis=1) ** 2


def vertex_max(P):
    n = P.shape[0]
    return max(float(np.array(s) @ P @ np.array(s)) for s in itertools.product((-1, 1), repeat=n))
