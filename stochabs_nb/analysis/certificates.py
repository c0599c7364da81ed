"""Certificates of incremental stability in the q-th moment (delta-ISS-M_q).

A certificate is a quadratic incremental Lyapunov function (eq `V`)

    V(x, x') = c * ((x - x')^T P (x - x'))^{q/2},   q in {1, 2},

with ``c = (1/q)^{q/2}`` (``V_scale="lemma"``, Lemma `lem:lyapunov`) or ``c = 1``
(``V_scale="unscaled"``, the pendulum study's ``V = (x-x')^T P (x-x')``, NOTES E6), and a
rate ``kappa_hat`` for which

* linear systems: ``P A + A^T P + sum_i sigma_i^T P sigma_i <= -kappa_hat P`` (LMI `LMI`,
  Corollary `corollary`);
* nonlinear systems with linear diffusion: the contraction inequality `contraction` (Remark
  after Corollary `corollary`) imposed at every vertex of an interval enclosure of the
  Jacobian over ``D x U`` (the LMI is affine in the Jacobian, so the vertices imply the whole
  interval matrix).  The certificate then holds for trajectories whose segments stay in the set
  where the enclosure is valid ("as long as we are interested in its dynamics on D").

:func:`certify` verifies a given ``P`` (best ``kappa_hat`` by a generalized eigenvalue
problem) or searches for one (bisection over an SDP in cvxpy with Clarabel/SCS).
:meth:`Certificate.constants` derives the functions of Definition `delta_PISS_Lya` and Theorem
`the_Lya` in the *sound* convention (default; NOTES E1, E3) or the *paper* convention.
"""
from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from stochabs_nb.core.conventions import CONVENTIONS, check_convention
import scipy.linalg as sla

from stochabs_nb.sets.boxes import FiniteSet
from stochabs_nb.systems.system import System, inf_norm

__all__ = ["certify", "Certificate", "LyapunovConstants", "CertificateError", "CONVENTIONS",
           "check_convention", "generator_V"]


class CertificateError(ValueError):
    """The system could not be certified delta-ISS-M_q (or a certificate is used where it fails)."""



def _check_q(q) -> int:
    if q not in (1, 2):
        raise ValueError(
            f"q={q!r}: the quadratic Lyapunov function of eq `V` (Lemma lem:lyapunov) covers q in {{1, 2}} only. "
            "Use q=1 or q=2.")
    return int(q)


def _sym(P) -> np.ndarray:
    P = np.asarray(P, dtype=float)
    return 0.5 * (P + P.T)


def _vertex_max_quadratic(P: np.ndarray) -> float:
    """``max_{s in {-1,1}^n} s^T P s`` = max of ``d^T P d`` over the unit inf-ball (convex, so at a vertex)."""
    n = P.shape[0]
    best = -np.inf
    for signs in itertools.product((-1.0, 1.0), repeat=n - 1):
        s = np.array((1.0,) + signs)
        best = max(best, float(s @ P @ s))
    return best


def _psqrt(P: np.ndarray) -> np.ndarray:
    w, U = np.linalg.eigh(P)
    return (U * np.sqrt(np.maximum(w, 0))) @ U.T


def _lmi_matrices(system: System, P: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    S = np.einsum("pki,kl,plj->ij", system.sigmas, P, system.sigmas) if system.p else np.zeros_like(P)
    return np.array([P @ J + J.T @ P + S for J in vertices])


def _best_kappa_for_P(system: System, P: np.ndarray, vertices: np.ndarray) -> float:
    """Largest ``k`` with ``M_J + k P <= 0`` for all vertices: ``min_J lambda_min(-M_J, P)``."""
    Ms = _lmi_matrices(system, P, vertices)
    return float(min(sla.eigh(-0.5 * (M + M.T), P, eigvals_only=True)[0] for M in Ms))


@dataclass(frozen=True)
class LyapunovConstants:
    """Constants of a quadratic delta-ISS-M_q Lyapunov function (all K-infinity functions linear).

    Attributes
    ----------
    alpha_lo, alpha_hi : float
        ``alpha_lo(r) = alpha_lo * r <= V <= alpha_hi * r`` with ``r = ||x-x'||^q`` (Definition
        `delta_PISS_Lya` (ii)).
    kappa : float
        Decay rate of condition (iii).
    rho_coef, rho_power : float
        ``rho(r) = rho_coef * r**rho_power``.
    gamma_hat : float
        Coefficient of the linear ``gamma_hat`` of eq `supplement` (valid on D).
    beta_coef : float
        ``beta(r, s) = beta_coef * r * exp(-kappa s)`` (Theorem `the_Lya`, tight form for linear alphas).
    gamma_coef : float
        ``gamma(r) = gamma_coef * rho(r)``: ``1/(e kappa alpha_lo)`` (paper) or ``1/(kappa alpha_lo)`` (sound, E1).
    convention : str
    notes : tuple of str
    """

    alpha_lo: float
    alpha_hi: float
    kappa: float
    rho_coef: float
    rho_power: float
    gamma_hat: float
    beta_coef: float
    gamma_coef: float
    convention: str
    q: int
    notes: tuple = ()

    def rho(self, r):
        return self.rho_coef * np.asarray(r, dtype=float) ** self.rho_power

    def beta(self, r, s):
        """``beta(r, s)`` of Theorem `the_Lya` (tight linear form, NOTES E4)."""
        return self.beta_coef * np.asarray(r, dtype=float) * np.exp(-self.kappa * np.asarray(s, dtype=float))

    def gamma(self, r, t: Optional[float] = None):
        """``gamma(r)`` of Theorem `the_Lya`; sound convention with ``t`` gives the time-``t`` bound
        ``rho(r) (1 - e^{-kappa t}) / (kappa alpha_lo)`` (comparison lemma, NOTES E1)."""
        g = self.gamma_coef * self.rho(r)
        if t is not None and self.convention == "sound":
            g = g * (1.0 - math.exp(-self.kappa * t))
        return g

    def input_term(self, mu: float, tau: float) -> float:
        """The input term of eq `bisim_cond`: ``rho(mu)/(e kappa)`` (paper) or ``rho(mu)(1-e^{-kappa tau})/kappa``."""
        r = float(self.rho(mu))
        if self.convention == "paper":
            return r / (math.e * self.kappa)
        return r * (1.0 - math.exp(-self.kappa * tau)) / self.kappa


@dataclass(frozen=True, eq=False)
class Certificate:
    """A quadratic delta-ISS-M_q certificate (eq `V`) for a system.

    Attributes
    ----------
    q : int
    P : (n, n) array
    kappa_hat : float
        Verified rate of LMI `LMI` / inequality `contraction` for ``P`` (largest for this ``P``).
    V_scale : {"lemma", "unscaled"}
    valid : bool
        ``kappa_hat > 0``: the LMI holds (the sound convention refuses an invalid certificate).
    source : str
        ``"given"`` (P given) or ``"lmi"`` (found by the SDP).
    claimed : dict
        Published values taken as given in the paper convention (``kappa_hat``, ``kappa``, ``rho``).
    rigorous_enclosure : bool
        Whether the Jacobian enclosure is rigorous (always for linear systems).
    sampled_check : dict
        Sampled check of Definition `delta_PISS_Lya` (iii) on random pairs in D.
    system_fingerprint : str
    """

    q: int
    P: np.ndarray
    kappa_hat: float
    V_scale: str
    valid: bool
    source: str
    claimed: dict
    rigorous_enclosure: bool
    n: int
    L_u: float
    widths_D: np.ndarray
    system_fingerprint: str
    is_linear: bool
    finite_inputs_default: bool
    sampled_check: dict = field(default_factory=dict)
    message: str = ""
    _cache: dict = field(default_factory=dict, repr=False)

    # -- basic matrix quantities --------------------------------------------------------------
    @property
    def kappa_tilde(self) -> float:
        """``kappa_tilde = q kappa_hat / 2`` of eq `nonlinear ineq cond` (proof of Corollary `corollary`)."""
        return self.q * self.kappa_hat / 2.0

    @property
    def scale(self) -> float:
        return 1.0 if self.V_scale == "unscaled" else (1.0 / self.q) ** (self.q / 2.0)

    @property
    def lambda_min(self) -> float:
        return float(np.linalg.eigvalsh(self.P)[0])

    @property
    def lambda_max(self) -> float:
        return float(np.linalg.eigvalsh(self.P)[-1])

    @property
    def condition_number(self) -> float:
        return self.lambda_max / self.lambda_min

    @property
    def sqrtP(self) -> np.ndarray:
        return _psqrt(self.P)

    def V(self, x, xp) -> np.ndarray:
        """``V(x, x')`` of eq `V` (vectorised over leading axes)."""
        d = np.asarray(x, dtype=float) - np.asarray(xp, dtype=float)
        W = np.einsum("...i,ij,...j->...", d, self.P, d)
        return self.scale * W ** (self.q / 2.0)

    # -- constants of Definition delta_PISS_Lya and Theorem the_Lya ---------------------------
    def constants(self, convention: str = "sound", finite_inputs: Optional[bool] = None) -> LyapunovConstants:
        """Functions alpha_lo, alpha_hi, kappa, rho, gamma_hat, beta, gamma in a convention.

        Parameters
        ----------
        convention : {"sound", "paper"}
            *paper*: Lemma `lem:lyapunov` as printed (``alpha_hi = c (n lambda_max)^{q/2}``,
            ``kappa = kappa_hat/2``, ``rho(r) = c' n^{q/2} L_u^q ||sqrt P||^q r^q / kappa_tilde^{q-1}``),
            ``gamma_hat`` of Section 5 (``lambda_max/sqrt(lambda_min)`` for q = 1, ``sup ||dV/dy||_inf`` over
            D for q = 2), ``gamma = rho/(e kappa alpha_lo)``; published values in ``claimed`` are taken as
            given (NOTES E5).
            *sound*: the same with the corrections of NOTES: ``gamma_hat`` with the dual (l1) norm of
            dV/dy (E3), ``gamma = rho/(kappa alpha_lo)`` (E1), ``alpha_hi`` the exact maximum of V over the
            unit inf-ball (``max_{s in {-1,1}^n} s^T P s``), and, with a finite input set (Remark
            `remark5`) and q = 2, ``kappa = kappa_hat`` (no Young split is needed when u = u', NOTES section 3).
        finite_inputs : bool, optional
            Whether only equal inputs matter (Remark `remark5`); default: as the certificate was made
            (:func:`certify`'s ``finite_inputs``, whose own default is what the input set is: True for a
            FiniteSet U, False for a box).
        """
        convention = check_convention(convention)
        if finite_inputs is None:
            finite_inputs = self.finite_inputs_default
        key = ("const", convention, bool(finite_inputs))
        if key in self._cache:
            return self._cache[key]
        q, n, c, P = self.q, self.n, self.scale, self.P
        lmin, lmax = self.lambda_min, self.lambda_max
        notes = []
        alpha_lo = c * lmin ** (q / 2.0)
        kappa_hat = self.kappa_hat
        if convention == "paper" and "kappa_hat" in self.claimed:
            kappa_hat = float(self.claimed["kappa_hat"])
            notes.append(f"kappa_hat = {kappa_hat:g} taken as published")
        kappa_tilde = q * kappa_hat / 2.0
        sqrtP_inf = inf_norm(self.sqrtP)
        rho_coef = n ** (q / 2.0) * self.L_u ** q * sqrtP_inf ** q / kappa_tilde ** (q - 1) if kappa_tilde > 0 else math.inf
        if self.V_scale == "unscaled":
            rho_coef *= q ** (q / 2.0)  # V is q^{q/2} times the lemma's V
        # gamma_hat (eq supplement), valid for x, y, z in D
        w = np.asarray(self.widths_D, dtype=float)
        Dverts = np.array(list(itertools.product(*[(-wi, wi) for wi in w])))
        if convention == "paper":
            alpha_hi = c * (n * lmax) ** (q / 2.0)
            kappa = kappa_tilde / q
            if q == 1:
                gamma_hat = lmax / math.sqrt(lmin)
            else:
                gamma_hat = 2 * c * max(inf_norm(P @ d) for d in Dverts)
            gamma_coef_fn = lambda k, a: 1.0 / (math.e * k * a)  # noqa: E731
        else:
            alpha_hi = c * _vertex_max_quadratic(P) ** (q / 2.0)
            kappa = kappa_hat if (finite_inputs and q == 2) else kappa_hat / 2.0
            if finite_inputs and q == 2:
                notes.append("kappa = kappa_hat: finite inputs, no Young split (NOTES section 3)")
            if q == 1:
                gamma_hat = c * math.sqrt(_vertex_max_quadratic(P))
            else:
                gamma_hat = 2 * c * max(float(np.sum(np.abs(P @ d))) for d in Dverts)
            gamma_coef_fn = lambda k, a: 1.0 / (k * a)  # noqa: E731
        if convention == "paper" and "kappa" in self.claimed:
            kappa = float(self.claimed["kappa"])
            notes.append(f"kappa = {kappa:g} taken as published")
        if convention == "paper" and "rho" in self.claimed:
            rho_coef = float(self.claimed["rho"])
            notes.append(f"rho(r) = {rho_coef:g} r taken as published")
        rho_power = float(self.claimed.get("rho_power", q)) if convention == "paper" and "rho" in self.claimed else float(q)
        beta_coef = alpha_hi / alpha_lo
        gamma_coef = gamma_coef_fn(kappa, alpha_lo) if kappa > 0 else math.inf
        out = LyapunovConstants(alpha_lo=alpha_lo, alpha_hi=alpha_hi, kappa=kappa, rho_coef=rho_coef,
                                rho_power=rho_power, gamma_hat=gamma_hat, beta_coef=beta_coef, gamma_coef=gamma_coef,
                                convention=convention, q=q, notes=tuple(notes))
        self._cache[key] = out
        return out

    def require_valid(self, convention: str) -> None:
        """Raise :class:`CertificateError` if the sound convention is asked of a failing certificate."""
        if convention == "sound" and not self.valid:
            raise CertificateError(
                f"The certificate does not hold (best kappa_hat for this P is {self.kappa_hat:.4g} <= 0): "
                "the sound convention cannot use it. Call certify(system, q) without P to search for a valid one, "
                "or use convention='paper' to reproduce the published numbers with the claimed constants.")

    def summary(self, convention: str = "sound") -> str:
        k = self.constants(convention)
        lines = [
            f"Certificate (q={self.q}, V_scale={self.V_scale}, source={self.source}, valid={self.valid})",
            f"  P = {np.array2string(self.P, precision=5)}",
            f"  kappa_hat = {self.kappa_hat:.6g} (verified for this P), cond(P) = {self.condition_number:.3g}",
            f"  [{convention}] alpha_lo = {k.alpha_lo:.6g}, alpha_hi = {k.alpha_hi:.6g}, kappa = {k.kappa:.6g}, "
            f"gamma_hat = {k.gamma_hat:.6g}, beta = {k.beta_coef:.4g} r e^(-kappa s), "
            f"rho = {k.rho_coef:.4g} r^{k.rho_power:g}",
        ]
        if self.sampled_check:
            sc = self.sampled_check
            lines.append(f"  sampled check of (iii): {sc['n_pairs']} pairs, max violation {sc['max_violation']:.3g} "
                         f"({'passed' if sc['passed'] else 'FAILED'})")
        if self.message:
            lines.append("  " + self.message)
        return "\n".join(lines)


def generator_V(system: System, P: np.ndarray, q: int, scale: float, x, xp, u, up) -> np.ndarray:
    """Infinitesimal generator ``L^{u,u'} V(x, x')`` of Definition `delta_PISS_Lya` (iii) for eq `V`.

    With ``W = d^T P d`` and ``V = scale * W^{q/2}``:
    ``L V = V'(W) (2 d^T P (f(x,u) - f(x',u')) + Tr(Ds^T P Ds)) + 2 V''(W) ||Ds^T P d||^2``,
    ``Ds = sigma(x) - sigma(x')``.  Vectorised over the leading axis of ``x`` etc.
    """
    x, xp = np.atleast_2d(x), np.atleast_2d(xp)
    u, up = np.atleast_2d(u), np.atleast_2d(up)
    d = x - xp
    df = system.drift_batch(x, u) - system.drift_batch(xp, up)
    Ds = np.stack([system.sigma(a) - system.sigma(b) for a, b in zip(x, xp)])  # (N, n, p)
    W = np.einsum("ni,ij,nj->n", d, P, d)
    Wp = np.maximum(W, 1e-300)
    V1 = scale * (q / 2.0) * Wp ** (q / 2.0 - 1.0)
    V2 = scale * (q / 2.0) * (q / 2.0 - 1.0) * Wp ** (q / 2.0 - 2.0)
    tr = np.einsum("nip,ij,njp->n", Ds, P, Ds)
    g = np.einsum("nip,ij,nj->np", Ds, P, d)
    return V1 * (2 * np.einsum("ni,ij,nj->n", d, P, df) + tr) + 2 * V2 * np.sum(g * g, axis=1)


def _sampled_check(system: System, cert: Certificate, convention: str, n_pairs: int, seed: int,
                   finite_inputs: bool) -> dict:
    rng = np.random.default_rng(seed)
    D = system.D
    x = D.sample(n_pairs, rng)
    xp = D.sample(n_pairs, rng)
    if isinstance(system.U, FiniteSet):
        pts = system.U.points
        u = pts[rng.integers(len(pts), size=n_pairs)]
        up = u if finite_inputs else pts[rng.integers(len(pts), size=n_pairs)]
    elif system.m:
        u = system.U.sample(n_pairs, rng)
        up = u.copy() if finite_inputs else system.U.sample(n_pairs, rng)
    else:
        u = up = np.zeros((n_pairs, 0))
    k = cert.constants(convention, finite_inputs)
    LV = generator_V(system, cert.P, cert.q, cert.scale, x, xp, u, up)
    Vv = cert.V(x, xp)
    du = np.max(np.abs(u - up), axis=1) if system.m else np.zeros(n_pairs)
    slack = LV + k.kappa * Vv - k.rho(du)
    rel = slack / np.maximum(Vv, 1e-300)
    i = int(np.argmax(rel))
    return {"n_pairs": int(n_pairs), "max_violation": float(max(rel[i], 0.0)), "max_slack_rel": float(rel[i]),
            "worst_pair": (x[i].tolist(), xp[i].tolist()), "passed": bool(rel[i] <= 1e-7),
            "convention": convention, "kappa": k.kappa, "seed": seed}


def _sdp_kappa_search(system: System, vertices: np.ndarray, solver: Optional[str], tol: float,
                      cond_max: float) -> tuple[float, np.ndarray]:
    import cvxpy as cp

    n = system.n
    Pv = cp.Variable((n, n), symmetric=True)
    kap = cp.Parameter(nonneg=False)
    S_terms = [s.T @ Pv @ s for s in system.sigmas] if system.p else []
    cons = [Pv >> np.eye(n), Pv << cond_max * np.eye(n)]
    for J in vertices:
        M = Pv @ J + J.T @ Pv + (sum(S_terms) if S_terms else 0) + kap * Pv
        cons.append(0.5 * (M + M.T) << 0)
    prob = cp.Problem(cp.Minimize(0), cons)
    solvers = [solver] if solver else [s for s in ("CLARABEL", "SCS") if s in cp.installed_solvers()]

    def feasible(k: float):
        kap.value = k
        for s in solvers:
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    prob.solve(solver=s)
            except Exception:  # noqa: BLE001 - try the next solver
                continue
            if prob.status in ("optimal", "optimal_inaccurate") and Pv.value is not None:
                P = _sym(Pv.value)
                if np.linalg.eigvalsh(P)[0] > 0:
                    return P
            if prob.status in ("infeasible", "infeasible_inaccurate"):
                return None
        return None

    # bracket: the LMI implies P(J + k/2 I) + (J + k/2 I)^T P <= 0 for every vertex, so J + k/2 I has no
    # eigenvalue with positive real part: k <= -2 max_J max Re lambda(J)
    hi = -2.0 * max(float(np.max(np.linalg.eigvals(J).real)) for J in vertices)
    if hi <= 0:
        return -math.inf, None
    hi *= 1.0 + 1e-9
    lo = 0.0
    P_lo = feasible(0.0)
    if P_lo is None:
        return -math.inf, None
    best_P, best_k = P_lo, _best_kappa_for_P(system, P_lo, vertices)
    lo = max(lo, best_k)
    for _ in range(60):
        if hi - lo <= tol * max(1.0, hi):
            break
        mid = 0.5 * (lo + hi)
        P = feasible(mid)
        if P is None:
            hi = mid
        else:
            k = _best_kappa_for_P(system, P, vertices)
            if k > best_k:
                best_k, best_P = k, P
            lo = max(mid, k)
    return best_k, best_P


def _min_condition_P(system: System, vertices: np.ndarray, kappa: float, solver: Optional[str]):
    import cvxpy as cp

    n = system.n
    Pv = cp.Variable((n, n), symmetric=True)
    t = cp.Variable()
    S_terms = [s.T @ Pv @ s for s in system.sigmas] if system.p else []
    cons = [Pv >> np.eye(n), Pv << t * np.eye(n)]
    for J in vertices:
        M = Pv @ J + J.T @ Pv + (sum(S_terms) if S_terms else 0) + kappa * Pv
        cons.append(0.5 * (M + M.T) << 0)
    prob = cp.Problem(cp.Minimize(t), cons)
    for s in ([solver] if solver else ["CLARABEL", "SCS"]):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                prob.solve(solver=s)
        except Exception:  # noqa: BLE001
            continue
        if prob.status in ("optimal", "optimal_inaccurate") and Pv.value is not None:
            return _sym(Pv.value)
    return None


def certify(system: System, q: int, P=None, kappa_hat: Optional[float] = None, *, V_scale: str = "lemma",
            kappa: Optional[float] = None, rho: Optional[float] = None, finite_inputs: Optional[bool] = None,
            optimize: str = "kappa", tau: Optional[float] = None, mu: float = 0.0, kappa_slack: float = 0.02,
            solver: Optional[str] = None, tol: float = 1e-3, cond_max: float = 1e4, check_pairs: int = 2000,
            seed: int = 0, strict: bool = False) -> Certificate:
    """Certify delta-ISS-M_q with the quadratic V of eq `V` (Lemma `lem:lyapunov`, Corollary `corollary`).

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
        Needs a linear diffusion ``sigma(x) = [sigma_1 x ... sigma_p x]``.
    q : {1, 2}
        Moment order.
    P : (n, n) array, optional
        Verify this P: the returned ``kappa_hat`` is the largest rate for it (generalized eigenvalue
        problem ``min_J lambda_min(-(P J + J^T P + S), P)``).  A failing P gives ``valid=False``
        (or raises with ``strict=True``).
    kappa_hat : float, optional
        A published rate for P, kept in ``claimed`` (paper convention uses it, sound uses the verified one).
    V_scale : {"lemma", "unscaled"}
        ``"lemma"``: V = ((1/q) d^T P d)^{q/2}; ``"unscaled"``: V = d^T P d (q = 2; NOTES E6).
    kappa, rho : float, optional
        Published kappa and rho coefficient taken as given in the paper convention (NOTES E5).
    finite_inputs : bool, optional
        Default of :meth:`Certificate.constants` and of :func:`~stochabs_nb.bisimulation.design` (Remark
        `remark5`: the controller uses only ``U_q``, so only u = u' matters).  Default: what the input set is
        (True for a FiniteSet U, False for a box or union of boxes); the case studies pass True explicitly.
    optimize : {"kappa", "epsilon"}
        Without P: ``"kappa"`` maximises kappa_hat by bisection, then picks the best-conditioned P at
        ``(1 - kappa_slack) * kappa_hat_max``; ``"epsilon"`` scans the rate and keeps the P with the
        smallest epsilon lower bound of Theorem `main_theorem2` at ``tau`` (needs ``tau``; ``mu`` gives the
        input grid ``[U]_mu`` the bound is computed for).
    solver : str, optional
        cvxpy solver name (default Clarabel, then SCS).
    check_pairs : int
        Random pairs in D for the sampled check of condition (iii) (0 disables).

    Returns
    -------
    Certificate

    Raises
    ------
    ValueError
        q not in {1, 2}, no linear diffusion, P of the wrong shape or not positive definite.
    CertificateError
        No P exists (the system is not delta-ISS-M_q on D with a quadratic V), or ``strict`` and P fails.
    """
    q = _check_q(q)
    if finite_inputs is None:
        finite_inputs = isinstance(system.U, FiniteSet)
    finite_inputs = bool(finite_inputs)
    if V_scale not in ("lemma", "unscaled"):
        raise ValueError(f"V_scale must be 'lemma' or 'unscaled', got {V_scale!r}.")
    if V_scale == "unscaled" and q != 2:
        raise ValueError("V_scale='unscaled' (V = d^T P d) is the q = 2 form; use V_scale='lemma' for q = 1.")
    if not system.has_linear_diffusion:
        raise ValueError(
            "certify needs a linear diffusion sigma(x) = [sigma_1 x ... sigma_p x] (Corollary corollary / the "
            "contraction Remark); construct the system with sigmas=[...].")
    n = system.n
    vertices = system.jacobian_vertices()
    rigorous = True if system.is_linear else bool(system.jacobian_enclosure()[2])
    claimed = {}
    if kappa_hat is not None:
        claimed["kappa_hat"] = float(kappa_hat)
    if kappa is not None:
        claimed["kappa"] = float(kappa)
    if rho is not None:
        claimed["rho"] = float(rho)
        claimed["rho_power"] = 1.0  # the published rho is linear (pendulum: rho(r) = 8.76 r)
    msg = ""
    if P is not None:
        P = np.asarray(P, dtype=float)
        if P.shape != (n, n):
            raise ValueError(f"P must be ({n}, {n}), got {P.shape}.")
        if not np.allclose(P, P.T, atol=1e-12 * max(1.0, np.abs(P).max())):
            raise ValueError("P must be symmetric.")
        P = _sym(P)
        if np.linalg.eigvalsh(P)[0] <= 0:
            raise ValueError("P must be positive definite (all eigenvalues > 0).")
        k = _best_kappa_for_P(system, P, vertices)
        source = "given"
        valid = k > 0
        if not valid:
            msg = (f"The given P does not certify delta-ISS-M_{q}: the best rate for it is kappa_hat = {k:.4g} <= 0 "
                   f"(the {'LMI `LMI`' if system.is_linear else 'contraction inequality over the Jacobian enclosure'} "
                   "fails). Call certify without P to find one.")
            if strict:
                raise CertificateError(msg)
        elif kappa_hat is not None and kappa_hat > k * (1 + 1e-9):
            msg = (f"The published kappa_hat = {kappa_hat:g} does not hold for this P (LMI violated); "
                   f"the best rate for this P is {k:.6g}.")
    else:
        k_max, P_opt = _sdp_kappa_search(system, vertices, solver, tol, cond_max)
        if P_opt is None or k_max <= 0:
            raise CertificateError(
                f"No quadratic delta-ISS-M_{q} certificate exists for {system.name!r} on D: the "
                f"{'LMI `LMI`' if system.is_linear else 'contraction LMI over the Jacobian enclosure'} is infeasible "
                "for every kappa_hat > 0. The system is not incrementally stable in this sense on D: add feedback, "
                "shrink D (tighter Jacobian enclosure) or reduce the noise.")
        source = "lmi"
        P, k = P_opt, k_max
        if optimize == "kappa":
            Pc = _min_condition_P(system, vertices, (1 - kappa_slack) * k_max, solver)
            if Pc is not None:
                kc = _best_kappa_for_P(system, Pc, vertices)
                if kc > 0:
                    P, k = Pc, kc
        elif optimize == "epsilon":
            if tau is None:
                raise ValueError("optimize='epsilon' needs tau (the sampling time at which to minimise the bound).")
            P, k = _optimize_for_epsilon(system, q, vertices, k_max, P_opt, tau, V_scale, finite_inputs, solver, mu)
        else:
            raise ValueError(f"optimize must be 'kappa' or 'epsilon', got {optimize!r}.")
        P = P / np.linalg.eigvalsh(P)[0]  # normalise lambda_min(P) = 1 (V's scale is immaterial)
        valid = True
    if not rigorous:
        why = getattr(system.jacobian_enclosure(), "message", "") if not system.is_linear else ""
        msg = (msg + " " if msg else "") + ("Estimate: the Jacobian enclosure was sampled, not rigorous"
                                            + (f" ({why})" if why else "") + "; give jacobian_bounds, or a drift the "
                                            "interval arithmetic can read, for a rigorous certificate "
                                            "(docs/enclosures.md).")
    cert = Certificate(q=q, P=P, kappa_hat=float(k), V_scale=V_scale, valid=bool(valid), source=source,
                       claimed=claimed, rigorous_enclosure=rigorous, n=n, L_u=float(system.L_u),
                       widths_D=np.array(system.D.bounding_box().widths), system_fingerprint=system.fingerprint(),
                       is_linear=system.is_linear, finite_inputs_default=bool(finite_inputs), message=msg)
    if check_pairs:
        conv = "sound" if valid else "paper"
        object.__setattr__(cert, "sampled_check", _sampled_check(system, cert, conv, check_pairs, seed, finite_inputs))
    return cert


def _optimize_for_epsilon(system, q, vertices, k_max, P_opt, tau, V_scale, finite_inputs, solver, mu=0.0):
    from stochabs_nb.analysis.design import epsilon_lower_bound  # local import: design depends on certificates

    best = (math.inf, P_opt, _best_kappa_for_P(system, P_opt, vertices))
    for slack in (0.0, 0.02, 0.05, 0.1, 0.2, 0.35, 0.5):
        Pc = P_opt if slack == 0.0 else _min_condition_P(system, vertices, (1 - slack) * k_max, solver)
        if Pc is None:
            continue
        kc = _best_kappa_for_P(system, Pc, vertices)
        if kc <= 0:
            continue
        trial = Certificate(q=q, P=Pc, kappa_hat=kc, V_scale=V_scale, valid=True, source="lmi", claimed={},
                            rigorous_enclosure=True, n=system.n, L_u=float(system.L_u),
                            widths_D=np.array(system.D.bounding_box().widths), system_fingerprint=system.fingerprint(),
                            is_linear=system.is_linear, finite_inputs_default=finite_inputs)
        try:
            eps = epsilon_lower_bound(system, trial, tau, theorem="beta", finite_inputs=finite_inputs, mu=mu)
        except ValueError:
            continue
        if eps < best[0]:
            best = (eps, Pc, kc)
    return best[1], best[2]
