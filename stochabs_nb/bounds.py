"""Moment bounds ``h(sigma, tau)`` on the mismatch between noisy and noise-free trajectories.

Every method returns a bound on the **second moment** ``E ||xi_{x u}(tau) - xibar_{x u}(tau)||^2``
(inf-norm), uniformly over initial states ``x`` in ``D`` and constant inputs ``u`` in ``U``
(NOTES E2: for ``q = 1`` the theorems then need ``sqrt(h)``, Jensen).

Methods
-------
``"corollary1"``
    Corollary `corollary1`, eq `up_bound3` (linear systems). Paper convention as printed
    (``e^{-kappa_hat t} int_0^t g(s)^2 ds``); sound convention with the comparison lemma
    (``int_0^t e^{-kappa_hat (t-s)} g(s)^2 ds``, NOTES E1).  The ``||e^{As}||`` integrals are
    computed by quadrature on a fine grid.
``"lem_moment_est"``
    Lemma `lem:moment est`, eq `up_bound2` (systems with ``f(0,0)=0``, ``sigma(0)=0``).  Sound: the
    same chain with the comparison lemma in both Gronwall steps.
``"lemma3"``
    Lemma `lemma3`, eq `up_bound1` (``q >= 2``, convex V).  Sound: comparison lemma, sound beta, gamma.
``"exact_linear"``
    Linear systems: the exact worst case over ``D x U`` of ``E ||xi(tau) - xibar(tau)||_2^2 >=
    E ||.||_inf^2`` from the moment ODEs (NOTES section 3); a PSD quadratic form in ``(x, u)``, so the
    maximum over the box is at a vertex.  Valid in both conventions.
``"contraction"``
    Nonlinear systems with linear diffusion: the certificate itself bounds the mismatch (NOTES
    section 3): ``E W(tau) <= (1 + 1/delta) int_0^tau e^{-(kappa_hat - delta l)(tau - s)} sup xibar^T S xibar ds``
    with ``l = lambda_max(P^{-1} S)``, ``S = sum_i sigma_i^T P sigma_i``, optimised over ``delta``; ``xibar``
    bounded by contraction towards the origin.  Assumes the segments between ``xi``, ``xibar`` and 0
    stay where the Jacobian enclosure holds (the paper's "dynamics on D" caveat).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from scipy.integrate import simpson, cumulative_trapezoid
from scipy.optimize import minimize_scalar

from .certificates import Certificate, check_convention, _psqrt, _vertex_max_quadratic
from .sets import FiniteSet
from .systems import System, inf_norm

__all__ = ["moment_bound", "MomentBound", "METHODS", "default_method", "exact_linear_mismatch"]

METHODS = ("corollary1", "lem_moment_est", "lemma3", "exact_linear", "contraction")
_N_QUAD = 2000  # quadrature intervals (even, for Simpson)


@dataclass(frozen=True)
class MomentBound:
    """A bound ``h`` on ``E ||xi(tau) - xibar(tau)||^2`` (second moment, inf-norm).

    Attributes
    ----------
    value : float
    method : str
    convention : str
    tau : float
    equation : str
        The paper label implemented.
    notes : tuple of str
    """

    value: float
    method: str
    convention: str
    tau: float
    equation: str
    notes: tuple = ()

    def __float__(self) -> float:
        return float(self.value)


def default_method(system: System, convention: str) -> str:
    """``exact_linear`` / ``contraction`` (sound) and ``corollary1`` / ``lem_moment_est`` (paper)."""
    if convention == "paper":
        return "corollary1" if system.is_linear else "lem_moment_est"
    return "exact_linear" if system.is_linear else "contraction"


def _sup_norm(S, norm: str) -> float:
    if isinstance(S, FiniteSet):
        pts = S.points
        return float(np.max(np.abs(pts))) if norm == "inf" else float(np.max(np.linalg.norm(pts, axis=1)))
    return S.sup_norm() if norm == "inf" else S.sup_norm2()


def _mat_norm(M: np.ndarray, norm: str) -> np.ndarray:
    """Induced norm of a stack of matrices (..., n, k)."""
    if norm == "inf":
        return np.max(np.sum(np.abs(M), axis=-1), axis=-1)
    return np.linalg.norm(M, ord=2, axis=(-2, -1))


def _kappa_hat(cert: Certificate, convention: str) -> float:
    if convention == "paper":
        if "kappa_hat" in cert.claimed:
            return float(cert.claimed["kappa_hat"])
        if "kappa" in cert.claimed:
            return 2.0 * float(cert.claimed["kappa"])  # kappa = kappa_hat / 2 (Lemma lem:lyapunov)
    return cert.kappa_hat


def _S_P(system: System, P: np.ndarray) -> np.ndarray:
    if not system.p:
        return np.zeros_like(P)
    return np.einsum("pki,kl,plj->ij", system.sigmas, P, system.sigmas)


def _time_grid(tau: float, N: int = _N_QUAD) -> np.ndarray:
    return np.linspace(0.0, tau, N + 1)


def _integrate_kernel(values: np.ndarray, s: np.ndarray, tau: float, rate: float, convention: str) -> float:
    """``e^{-rate tau} int g`` (paper) or ``int e^{-rate (tau - s)} g(s) ds`` (sound, comparison lemma)."""
    if convention == "paper":
        return math.exp(-rate * tau) * float(simpson(values, x=s))
    return float(simpson(np.exp(-rate * (tau - s)) * values, x=s))


def _linear_AB(system: System, linearize: bool):
    if system.is_linear:
        return system.A, system.B
    if not linearize:
        raise ValueError(
            f"This method needs a linear system ({system.name!r} is nonlinear). In the sound convention use "
            "method='contraction' or 'lem_moment_est'; convention='paper' applies it to the linearisation at the "
            "origin, as the paper's pendulum study evidently did (not a bound for the nonlinear system).")
    z = np.zeros(system.n)
    u0 = np.zeros(system.m)
    A = system.jacobian(z, u0)
    h = 1e-6
    B = np.column_stack([(system.f(z, u0 + h * e) - system.f(z, u0 - h * e)) / (2 * h) for e in np.eye(system.m)])
    return A, B


def _corollary1(system, cert, tau, convention, norm, linearize):
    A, B = _linear_AB(system, linearize)
    P = cert.P
    n = system.n
    S = _S_P(system, P)
    lmax_S = float(np.linalg.eigvalsh(S)[-1]) if system.p else 0.0
    lmin = cert.lambda_min
    kh = _kappa_hat(cert, convention)
    s = _time_grid(tau)
    E = sla.expm(A[None, :, :] * s[:, None, None])
    nE = _mat_norm(E, norm)
    nEB = _mat_norm(E @ B, norm)
    G = cumulative_trapezoid(nEB, s, initial=0.0)
    # the published pendulum h used 2-norms for the matrices but inf-norm sup terms (NOTES E8)
    g = nE * _sup_norm(system.D, "inf") + G * _sup_norm(system.U, "inf")
    coef = n * lmax_S / lmin
    val = coef * _integrate_kernel(g * g, s, tau, kh, convention)
    notes = [f"norm={norm}", f"kappa_hat={kh:g}"]
    if not system.is_linear:
        notes.append("applied to the linearisation at the origin (paper convention; not a bound for the nonlinear system)")
    return val, tuple(notes)


def exact_linear_mismatch(system: System, tau: float, x, u) -> np.ndarray:
    """``E[(xi(tau) - xibar(tau))(xi(tau) - xibar(tau))^T]`` of a linear SDE from ``x`` under constant ``u``.

    With ``zeta = (xi, u)``: ``d zeta = Abar zeta dt + sum_i sigmabar_i zeta dW_i`` and the second
    moment ``X = E zeta zeta^T`` obeys ``X' = Abar X + X Abar^T + sum_i sigmabar_i X sigmabar_i^T``; the
    covariance of ``xi`` is the mismatch covariance since ``E xi = xibar`` (linear drift).
    """
    n, m = system.n, system.m
    Ab, sig = _augmented(system)
    L = _lyap_generator(Ab, sig)
    z = np.concatenate([np.asarray(x, float), np.atleast_1d(np.asarray(u, float))])
    X = (sla.expm(L * tau) @ np.outer(z, z).ravel()).reshape(n + m, n + m)
    mvec = sla.expm(Ab * tau) @ z
    return X[:n, :n] - np.outer(mvec[:n], mvec[:n])


def _augmented(system):
    n, m = system.n, system.m
    Ab = np.zeros((n + m, n + m))
    Ab[:n, :n] = system.A
    Ab[:n, n:] = system.B
    sig = []
    for s in system.sigmas:
        sb = np.zeros((n + m, n + m))
        sb[:n, :n] = s
        sig.append(sb)
    return Ab, sig


def _lyap_generator(Ab, sig):
    k = Ab.shape[0]
    I = np.eye(k)
    L = np.kron(Ab, I) + np.kron(I, Ab)
    for sb in sig:
        L = L + np.kron(sb, sb)
    return L


def _exact_linear(system, tau):
    if not system.is_linear:
        raise ValueError("method='exact_linear' needs a LinearSystem; for nonlinear systems use 'contraction'.")
    n, m = system.n, system.m
    Ab, sig = _augmented(system)
    L = _lyap_generator(Ab, sig)
    k = n + m
    Pi = np.zeros((k, k))
    Pi[:n, :n] = np.eye(n)
    # Tr(X[:n,:n]) = vec(Pi) . expm(L tau) vec(z z^T) = z^T Q1 z
    Q1 = (sla.expm(L.T * tau) @ Pi.ravel()).reshape(k, k)
    Phi = sla.expm(Ab * tau)
    Q2 = Phi.T @ Pi @ Phi
    Q = 0.5 * (Q1 + Q1.T) - Q2
    Q = 0.5 * (Q + Q.T)
    Dv = system.D.vertices()
    Uv = system.U.points if isinstance(system.U, FiniteSet) else system.U.vertices()
    Z = np.array([np.concatenate([x, u]) for x in Dv for u in Uv])
    vals = np.einsum("ni,ij,nj->n", Z, Q, Z)
    i = int(np.argmax(vals))
    w = np.linalg.eigvalsh(Q)
    notes = (f"worst vertex x={Z[i, :n].tolist()}, u={Z[i, n:].tolist()}",
             f"quadratic form PSD up to {w[0]:.2e}")
    return float(max(vals[i], 0.0)), notes


def _xi_moment_bound(system, cert, s, kh):
    """Sound bound on ``E ||xi(s)||_inf^2`` from ``x in D`` under inputs in ``U`` (Lemma lem:moment est, step 2).

    ``W0 = xi^T P xi`` satisfies ``L W0 <= -(kappa_hat/2) W0 + (2/kappa_hat) n ||sqrt P||^2 L_u^2 ||u||^2`` (LMI plus a
    Young split of the input term), so ``E W0(s) <= W0(0) e^{-kappa_hat s/2} + 4 n ||sqrt P||^2 L_u^2 ||u||^2 / kappa_hat^2``
    uniformly in time.  The paper's first term (``n lambda_max``, rate ``kappa_tilde/2 <= kappa_hat/2``) is kept,
    so that the sound bound is never below the printed one for the same certificate.
    """
    n = system.n
    lmin, lmax = cert.lambda_min, cert.lambda_max
    X = _sup_norm(system.D, "inf")
    Umax = _sup_norm(system.U, "inf")
    sP = inf_norm(_psqrt(cert.P))
    kt = cert.q * kh / 2.0
    inp = 4.0 * n * sP ** 2 * system.L_u ** 2 * Umax ** 2 / kh ** 2
    return (n * lmax * X ** 2 * np.exp(-kt * s / 2) + inp) / lmin


def _lem_moment_est(system, cert, tau, convention):
    n, p = system.n, system.p
    q = cert.q
    P = cert.P
    lmin, lmax = cert.lambda_min, cert.lambda_max
    sP = inf_norm(_psqrt(P))
    Z = system.Z
    X = _sup_norm(system.D, "inf")
    Umax = _sup_norm(system.U, "inf")
    kh = _kappa_hat(cert, convention)
    if convention == "paper":
        kt = q * kh / 2.0  # kappa_tilde
        val = (2 * sP ** 2 * n ** 2 * min(n, p) * Z ** 2 * math.exp(-2 * kt * tau / q) / (lmin ** 2 * kt)
               * (lmax * (1 - math.exp(-kt * tau / 2)) * X ** 2 + sP ** 2 * system.L_u ** 2 * Umax ** 2 * tau / (math.e * kt)))
        return float(val), (f"kappa_tilde={kt:g}", "eq up_bound2 as printed")
    s = _time_grid(tau)
    Csig = sP ** 2 * n * min(n, p) * Z ** 2
    xi2 = _xi_moment_bound(system, cert, s, kh)
    val = Csig * float(simpson(np.exp(-kh * (tau - s)) * xi2, x=s)) / lmin
    return float(val), (f"kappa_hat={kh:g}", "comparison lemma in both Gronwall steps (NOTES E1)")


def _lemma3(system, cert, tau, convention):
    if cert.q < 2:
        raise ValueError("Lemma lemma3 (eq up_bound1) needs q >= 2; use method='lem_moment_est' or 'corollary1' for q = 1.")
    n, p = system.n, system.p
    q = cert.q
    H = (2.0 if cert.V_scale == "unscaled" else 1.0) * cert.P  # Hessian d_xx V of the quadratic V
    sH2 = inf_norm(_psqrt(H)) ** 2
    Z = system.Z
    X = _sup_norm(system.D, "inf")
    Umax = _sup_norm(system.U, "inf")
    k_gen = cert.constants(convention, finite_inputs=False)
    s = _time_grid(tau)
    if convention == "paper":
        inner = (k_gen.beta(X ** q, s) + k_gen.gamma(Umax)) ** (2.0 / q)
        val = 0.5 * sH2 * n * min(n, p) * Z ** 2 * _integrate_kernel(inner, s, tau, k_gen.kappa, "paper")
        return float(val / k_gen.alpha_lo), ("eq up_bound1 as printed",)
    # sound: the printed chain with the comparison lemma (kernel e^{-kappa (t-s)}) and gamma = rho/(kappa alpha_lo)
    # (NOTES E1); beta keeps the printed alpha_hi = c (n lambda_max)^{q/2}, kappa = kappa_hat/2 (general inputs)
    beta_coef = cert.scale * (n * cert.lambda_max) ** (q / 2.0) / k_gen.alpha_lo
    inner = (beta_coef * X ** q * np.exp(-k_gen.kappa * s) + float(k_gen.gamma(Umax))) ** (2.0 / q)
    val = 0.5 * sH2 * n * min(n, p) * Z ** 2 * _integrate_kernel(inner, s, tau, k_gen.kappa, "sound")
    return float(val / k_gen.alpha_lo), ("comparison lemma; gamma = rho/(kappa alpha_lo) (NOTES E1)",)


def _equilibrium(system, u, x_guess):
    from scipy.optimize import root

    sol = root(lambda x: system.f(x, u), x_guess, jac=lambda x: system.jacobian(x, u), tol=1e-13)
    if not sol.success or np.max(np.abs(system.f(sol.x, u))) > 1e-9:
        return None
    return sol.x


def _contraction(system, cert, tau, convention, inputs=None):
    if not system.has_linear_diffusion:
        raise ValueError("method='contraction' needs a linear diffusion (sigmas=[...]).")
    P = cert.P
    S = _S_P(system, P)
    lmin = cert.lambda_min
    kh = _kappa_hat(cert, convention)
    lS = float(sla.eigh(S, P, eigvals_only=True)[-1]) if system.p else 0.0
    if lS <= 0:
        return 0.0, ("no noise",)
    s = _time_grid(tau)
    decay = np.exp(-kh * s / 2)
    Dv = system.D.vertices()
    profiles = []  # upper bounds r(s) on sqrt(xibar(s)^T P xibar(s)), one per input
    how = "Young bound towards the origin"
    if inputs is not None:
        how = "contraction towards each input's equilibrium"
        for u in inputs:
            xs = _equilibrium(system, u, np.zeros(system.n))
            if xs is None or not bool(system.D.contains(xs, 1e-12)):
                profiles = []
                how = "Young bound towards the origin (an equilibrium left D)"
                break
            a = max(math.sqrt(float((v - xs) @ P @ (v - xs))) for v in Dv)
            profiles.append(math.sqrt(float(xs @ P @ xs)) + a * decay)
    if not profiles:
        a = math.sqrt(_vertex_max_quadratic(P)) * _sup_norm(system.D, "inf")
        z = np.zeros(system.n)
        Uv = system.U.points if isinstance(system.U, FiniteSet) else system.U.vertices()
        G = max(float(g @ P @ g) for g in (system.f(z, u) - system.f(z, np.zeros(system.m)) for u in Uv))
        if not (system.is_linear or _affine_in_u(system)):
            G = max(G, float(_vertex_max_quadratic(P)) * (system.L_u * _sup_norm(system.U, "inf")) ** 2)
        b = 2.0 * math.sqrt(G) / kh
        profiles.append(a * decay + b * (1 - decay))

    def val(logd):
        d = math.exp(logd)
        c = kh - d * lS
        ker = np.exp(-c * (tau - s))
        return (1 + 1 / d) * max(float(simpson(ker * lS * r * r, x=s)) for r in profiles) / lmin

    res = minimize_scalar(val, bounds=(math.log(1e-4), math.log(1e4)), method="bounded", options={"xatol": 1e-4})
    return float(res.fun), (f"delta={math.exp(res.x):.4g}", how,
                            "assumes the segments between xi, xibar and the equilibrium stay where the Jacobian "
                            "enclosure holds (dynamics on D)")


def _affine_in_u(system) -> bool:
    z = np.zeros(system.n)
    m = system.m
    if m == 0:
        return True
    rng = np.random.default_rng(1)
    bb = system.U.bounding_box()
    for _ in range(4):
        u1, u2 = rng.uniform(bb.lo, bb.hi), rng.uniform(bb.lo, bb.hi)
        mid = system.f(z, 0.5 * (u1 + u2))
        if not np.allclose(mid, 0.5 * (system.f(z, u1) + system.f(z, u2)), rtol=1e-9, atol=1e-12):
            return False
    return True


def moment_bound(system: System, cert: Certificate, tau: float, method: str = "auto", convention: str = "sound",
                 *, norm: str = "inf", inputs=None) -> MomentBound:
    """Bound ``h(sigma, tau)`` on ``E ||xi_{x u}(tau) - xibar_{x u}(tau)||^2`` over ``x in D``, ``u in U``.

    Parameters
    ----------
    system : System
    cert : Certificate
        The delta-ISS-M_q certificate (its P and kappa_hat enter every method but ``exact_linear``).
    tau : float
        Sampling time (> 0).
    method : {"auto", "corollary1", "lem_moment_est", "lemma3", "exact_linear", "contraction"}
        See the module docstring; ``"auto"`` = :func:`default_method`.
    convention : {"sound", "paper"}
    norm : {"inf", "2"}
        Induced norm of ``||e^{As}||`` and ``||e^{Ar} B||`` in Corollary `corollary1` (paper: inf-norm; the
        pendulum's published h used matrix 2-norms with inf-norm sup terms, NOTES E8).
    inputs : (k, m) array, optional
        The finite input set ``U_q`` the abstraction uses (Remark `remark5`); the ``contraction`` method
        then bounds ``xibar`` by contraction towards the equilibrium of each input.

    Returns
    -------
    MomentBound
    """
    convention = check_convention(convention)
    tau = float(tau)
    if not np.isfinite(tau) or tau <= 0:
        raise ValueError(f"tau must be a positive sampling time, got {tau}.")
    if norm not in ("inf", "2"):
        raise ValueError(f"norm must be 'inf' or '2', got {norm!r}.")
    if method == "auto":
        method = default_method(system, convention)
    if method not in METHODS:
        raise ValueError(f"Unknown moment-bound method {method!r}; choose one of {', '.join(METHODS)} or 'auto'.")
    if method != "exact_linear":
        cert.require_valid(convention)
        if method != "contraction":
            system.check_origin()
    inputs = None if inputs is None else np.atleast_2d(np.asarray(inputs, dtype=float))
    key = ("h", system.fingerprint(), tau, method, convention, norm,
           None if inputs is None or method != "contraction" else inputs.tobytes())
    cached = cert._cache.get(key)
    if cached is not None:
        return cached
    if method == "corollary1":
        v, notes = _corollary1(system, cert, tau, convention, norm, linearize=(convention == "paper"))
        eq = "up_bound3"
    elif method == "lem_moment_est":
        v, notes = _lem_moment_est(system, cert, tau, convention)
        eq = "up_bound2"
    elif method == "lemma3":
        v, notes = _lemma3(system, cert, tau, convention)
        eq = "up_bound1"
    elif method == "exact_linear":
        v, notes = _exact_linear(system, tau)
        eq = "NOTES section 3 (moment ODEs)"
    else:
        v, notes = _contraction(system, cert, tau, convention, inputs)
        eq = "NOTES section 3 (contraction)"
    out = MomentBound(value=float(v), method=method, convention=convention, tau=tau, equation=eq, notes=tuple(notes))
    cert._cache[key] = out
    return out
