"""Probabilistic guarantees of refined controllers, the inflated formulas, and their Monte Carlo check.

What a controller synthesised on ``S_q(Sigma)`` guarantees on the stochastic system:

* Theorem `lemma2` -- pointwise in time: ``P{||xi(k tau) - X(k)|| >= e} <= (eps / e)^q`` (Markov on the
  q-th moment; the paper's first-moment form ``eps / e`` in the paper convention), so a run that visits
  ``W`` gives ``<>W^e`` with probability ``>= 1 - (eps/e)^q``;
* Theorem `lemma6` -- finite horizon ``{0, tau, ..., N tau}``, eqs `simultaneous1` / `simultaneous2`
  (Kushner's finite-time supermartingale inequality);
* Theorem `lemma5` -- infinite horizon, eq `simultaneous`, from a stochastic bisimulation function
  (here quadratic, found by an SDP, ``U = {0}``);
* the inflated formula ``phi^r`` (atoms under an even number of negations inflated by ``r``, those under an
  odd number eroded by ``r``; docs/sound_guarantees.md) and inverse queries;
* the conditional wording of guarantees whose constants hold only on ``D`` or are suprema over a region, with
  Monte Carlo estimates of the exit probability next to them;
* Monte Carlo estimates with Clopper--Pearson intervals of the same events on simulated closed loops.

Every function takes plain numbers; adapters take (system, cert, design) objects.  Two conventions:
``"sound"`` (default; what the proofs support, NOTES E1--E8 and the corrections noted in each
docstring) and ``"paper"`` (the formulas and constants as printed).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Callable, Mapping, Optional, Sequence

import numpy as np

from stochabs_nb.core.conventions import CONVENTIONS, check_convention

from stochabs_nb.sets.boxes import as_set
from stochabs_nb.sets.eroded import ErodedSet

__all__ = [
    "check_convention", "lemma2_probability", "lemma2_min_inflation", "markov_bound",
    "hessian_trace_sup", "lemma6_alpha", "AlphaResult", "lemma6_bound", "Lemma6Bound",
    "lemma6_probability_for_inflation", "lemma6_min_inflation", "precision_bisim_cond200",
    "precision_bisim_cond0", "BisimulationFunction", "lemma5_bisimulation_function", "lemma5_bound",
    "lemma5_min_inflation", "inflate_formula", "guarantee_statement", "bisect_monotone",
    "MCEstimate", "clopper_pearson", "mc_estimate", "parse_ltl", "eval_ltlf", "formula_satisfied",
    "empirical_tube", "empirical_min_inflation", "empirical_formula", "empirical_check", "empirical_lemma2", "case_empirical_check",
    "CaseCheck", "case_check", "ErodedSet", "InflatedFormula", "negation_normal_form", "formula_tree",
    "atom_polarity", "enclosure_scope", "conditional_note", "exit_estimate",
    "lemma6_from_objects", "case_rows",
]




def _pos(x, name):
    x = float(x)
    if not np.isfinite(x) or x <= 0:
        raise ValueError(f"{name} must be a positive number, got {x}.")
    return x


def _prob(p, name="p"):
    p = float(p)
    if not 0.0 < p < 1.0:
        raise ValueError(f"{name} must lie strictly between 0 and 1, got {p}.")
    return p


# ================================================================================================
# Theorem lemma2 (Markov inequality)
# ================================================================================================
def markov_bound(moment_q: float, q: int, e: float, convention: str = "paper") -> float:
    """Markov's inequality for ``P{||Y|| >= e}`` from the q-th moment ``E||Y||^q``.

    * ``convention="paper"`` (default, the proof of Theorem `lemma2` as printed): Markov on the first
      moment, then Jensen, ``P <= E||Y|| / e <= (E||Y||^q)^{1/q} / e``;
    * ``convention="sound"``: Markov on ``||Y||^q`` itself, ``P = P{||Y||^q >= e^q} <= E||Y||^q / e^q``,
      which is never larger when the bound is informative (``(m^{1/q}/e)^q <= m^{1/q}/e`` iff
      ``m^{1/q} <= e``).

    Parameters
    ----------
    moment_q : float
        ``E||Y||^q`` (non-negative).
    q : int
        Moment order (``>= 1``).
    e : float
        Threshold (``> 0``).
    convention : {"paper", "sound"}

    Returns
    -------
    float
        The bound, capped at 1.

    Raises
    ------
    ValueError
        Negative moment, ``q < 1``, ``e <= 0`` or an unknown convention.
    """
    check_convention(convention)
    e = _pos(e, "e")
    q = int(q)
    if q < 1:
        raise ValueError(f"the moment order q must be >= 1, got {q}.")
    if moment_q < 0:
        raise ValueError("the q-th moment must be non-negative.")
    ratio = float(moment_q) ** (1.0 / q) / e
    return min(1.0, ratio if convention == "paper" else ratio ** q)


def _lemma2_q(q, convention):
    q = 1 if q is None else int(q)
    if q < 1:
        raise ValueError(f"the moment order q must be >= 1, got {q}.")
    return 1 if convention == "paper" else q


def lemma2_probability(eps: float, inflation: float, q: int = 1, convention: str = "sound") -> float:
    """Lower bound of Theorem `lemma2` for ``<>W^e`` (pointwise in time): ``1 - (eps/e)^q`` (sound), ``1 - eps/e`` (paper).

    Theorem `lemma2` (with Definition `NAPSR`): if ``S_tau(Sigma)`` and ``S_q(Sigma)`` are
    ``eps``-approximately bisimilar in the q-th moment (Theorems `main_theorem`/`main_theorem2`:
    ``(E||xi - X||^q)^{1/q} <= eps`` for related states), then Markov's inequality on ``||xi - X||^q``
    gives ``P{||xi - X|| >= e} <= E||xi - X||^q / e^q <= (eps/e)^q``.  A refined controller that
    makes the abstract run visit ``W`` at step ``k`` gives ``xi(k tau) in W^e`` with probability
    ``>= 1 - (eps/e)^q``.  The paper's proof applies Markov to the first moment and then Jensen,
    ``<= eps/e``; ``convention="paper"`` keeps that (``q`` is then ignored).  With ``q = 2`` the radius
    for 90 % shrinks from ``10 eps`` to ``sqrt(10) eps`` (3.2x).

    Soundness rests on ``eps``: it must be a precision that the chosen convention certifies, in the
    moment ``q`` passed here (a design's ``q``); an ``eps`` from an unsound design makes the number
    unsupported, not merely loose.  For a system whose enclosures hold only on ``D`` the bound also
    needs the paths to stay in ``D`` (:func:`conditional_note`).

    Parameters
    ----------
    eps : float
        Certified precision in the q-th moment.
    inflation : float
        Radius ``e >= eps``.
    q : int
        Moment order of the precision (default 1: the first-moment bound).
    convention : {"sound", "paper"}

    Returns
    -------
    float

    Raises
    ------
    ValueError
        If ``inflation < eps`` (``eps_hat = eps/e`` must lie in ``[0, 1]``), ``eps < 0`` or ``q < 1``.
    """
    check_convention(convention)
    eps = float(eps)
    e = _pos(inflation, "inflation e")
    if eps < 0:
        raise ValueError("eps must be non-negative.")
    if e < eps:
        raise ValueError(f"Theorem lemma2 needs the inflation e={e:g} >= the precision eps={eps:g} "
                         "(eps_hat = eps/e in [0, 1]); choose a larger inflation.")
    return 1.0 - (eps / e) ** _lemma2_q(q, convention)


def lemma2_min_inflation(eps: float, p: float, q: int = 1, convention: str = "sound") -> float:
    """Smallest ``e`` with Theorem `lemma2`'s bound ``>= p``: ``e = eps / (1 - p)^{1/q}`` (paper: ``eps / (1 - p)``).

    Parameters
    ----------
    eps : float
        Certified precision in the q-th moment.
    p : float
        Wanted probability, in ``(0, 1)``.
    q : int
        Moment order (default 1).
    convention : {"sound", "paper"}

    Returns
    -------
    float

    Raises
    ------
    ValueError
        ``p`` outside ``(0, 1)`` or ``q < 1``.
    """
    check_convention(convention)
    return float(eps) / (1.0 - _prob(p)) ** (1.0 / _lemma2_q(q, convention))


# ================================================================================================
# Theorem lemma6 (finite horizon, Kushner)
# ================================================================================================
def hessian_trace_sup(sigmas, H, region, method: str = "vertex") -> float:
    """``sup_{x in region} sum_i x^T sigma_i^T H sigma_i x`` for linear diffusion and PSD ``H``.

    ``method="vertex"``: exact -- a convex quadratic attains its maximum over a box at a vertex
    (for a union of boxes, the maximum over all members' vertices).  ``method="eigen"``:
    ``lambda_max(sum sigma_i^T H sigma_i) * sup ||x||_2^2`` (an upper bound, the reconstruction of
    the DC motor's ``alpha = 0.6907`` in NOTES section 2).
    """
    S = np.asarray(sigmas, dtype=float)
    if S.ndim == 2:
        S = S[None]
    H = 0.5 * (np.asarray(H, dtype=float) + np.asarray(H, dtype=float).T)
    if np.min(np.linalg.eigvalsh(H)) < -1e-12 * max(1.0, np.max(np.abs(H))):
        raise ValueError("H must be positive semidefinite (the vertex maximum needs a convex quadratic).")
    Q = np.einsum("pki,kl,plj->ij", S, H, S)
    reg = as_set(region, "region")
    if method == "vertex":
        V = np.concatenate([b.vertices() for b in reg.boxes])
        return float(np.max(np.einsum("ki,ij,kj->k", V, Q, V)))
    if method == "eigen":
        return float(np.max(np.linalg.eigvalsh(Q)) * reg.sup_norm2() ** 2)
    raise ValueError(f"method must be 'vertex' or 'eigen', got {method!r}.")


@dataclass(frozen=True)
class AlphaResult:
    """``alpha = sup Tr(sigma^T d_xx V sigma)`` of Theorem `lemma6` over a set.

    ``exists`` is False when no finite bound exists (q = 1, NOTES E7); ``value`` is then ``inf``.
    """

    value: float
    exists: bool
    hessian_factor: float
    region: object
    convention: str
    method: str
    note: str = ""


def lemma6_alpha(sigmas, P, region, q: int, V_scale: str = "lemma", convention: str = "sound",
                 method: str = "vertex") -> AlphaResult:
    """``alpha`` of Theorem `lemma6` for ``V`` of eq `V` and a linear diffusion, over ``region``.

    Theorem `lemma6` asks for ``Tr(sigma(x)^T d_xx V(x, y) sigma(x)) <= alpha`` for all ``x, y``.
    For the quadratic ``V = c d^T P d`` the Hessian in ``x`` is ``2cP`` and the trace is
    ``2c sum_i x^T sigma_i^T P sigma_i x``, unbounded on ``R^n`` for a linear diffusion, so --
    as in the paper ("as long as we are interested in the dynamics on D" / "on Z") -- the supremum is
    taken over a set the paths are assumed to stay in; the bound says nothing about paths that leave
    it (the Monte Carlo check reports how many do).

    * ``convention="sound"``: ``q = 2`` with ``V_scale="lemma"`` (``V = 1/2 d^T P d``): Hessian ``P``;
      ``V_scale="unscaled"`` (``V = d^T P d``, the pendulum study): Hessian ``2P``.  ``q = 1``
      (``V = sqrt(d^T P d)``): the Hessian is unbounded near ``d = 0``, no ``alpha`` exists (E7) --
      use the ``q = 2`` form of the same ``P`` instead (a valid delta-ISS-M_2 Lyapunov function under
      the same LMI `LMI`).
    * ``convention="paper"``: Hessian ``P`` in every case (the pendulum's 0.0032 and the DC motor's
      0.6917 both use it; for the unscaled pendulum ``V`` this halves ``alpha`` against
      ``alpha_lo = lambda_min(P)``).
    """
    check_convention(convention)
    q = int(q)
    if q not in (1, 2):
        raise ValueError(f"q must be 1 or 2 (eq V), got {q}.")
    if convention == "sound" and q == 1:
        return AlphaResult(float("inf"), False, float("nan"), region, convention, method,
                           "q = 1: V = sqrt(d^T P d) has an unbounded Hessian near d = 0, so no uniform alpha "
                           "exists (NOTES E7); use the q = 2 form of the same P.")
    if convention == "paper":
        factor, note = 1.0, "Hessian taken as P (as the paper's numbers do)"
    elif V_scale == "unscaled":
        factor, note = 2.0, "V = d^T P d: Hessian 2P"
    elif V_scale == "lemma":
        factor, note = 1.0, "V = 1/2 d^T P d: Hessian P"
    else:
        raise ValueError(f"V_scale must be 'lemma' or 'unscaled', got {V_scale!r}.")
    val = factor * hessian_trace_sup(sigmas, P, region, method)
    return AlphaResult(val, True, factor, region, convention, method, note)


@dataclass(frozen=True)
class Lemma6Bound:
    """Result of :func:`lemma6_bound`: ``P{sup_k ||xi(k tau) - X(k)|| > e + eps} <= violation``."""

    violation: float
    probability: float
    regime: str
    lam: float
    threshold: float
    horizon_time: float


def lemma6_bound(alpha: float, kappa: float, alpha_lo_coef: float, q: int, eps: float, N: int, tau: float,
                 V0: float = 0.0) -> Lemma6Bound:
    """Theorem `lemma6`, eqs `simultaneous1` (``lam >= alpha/(2 kappa)``) and `simultaneous2`.

    With ``lam = alpha_lo(e^q) = alpha_lo_coef * e^q`` and ``T = N tau``, Kushner's finite-time
    inequality (Chapter III, Theorem 1) for ``L V <= -kappa V + alpha/2`` (eq `bias`) gives

    * ``P{sup_{t<=T} V >= lam} <= 1 - (1 - V0/lam) exp(-alpha T / (2 lam))`` if ``lam >= alpha/(2 kappa)``,
    * ``P{sup_{t<=T} V >= lam} <= (V0 + (e^{kappa T} - 1) alpha/(2 kappa)) / (lam e^{kappa T})`` otherwise;

    with ``V0 = V(x0, x0) = 0`` these are eqs `simultaneous1`/`simultaneous2`.  The event
    ``sup_k ||xi(k tau) - X(k)|| > e + eps`` implies ``sup_k V(xi, xi-bar) > lam`` because the abstract
    run stays within ``eps`` of the noise-free run (precision from eq `bisim_cond200` or
    `bisim_cond10`/`bisim_cond0`) and ``alpha_lo(||.||^q) <= V``.

    Assumptions: a delta-ISS-M_q Lyapunov function ``V`` with rate ``kappa`` valid for the pair
    (stochastic path, noise-free path) with the same input; ``alpha`` bounds the Hessian trace along
    the path (over the set the path stays in, see :func:`lemma6_alpha`).  The two regimes agree at
    ``lam = alpha/(2 kappa)``.
    """
    alpha = float(alpha)
    if alpha < 0 or not np.isfinite(alpha):
        raise ValueError(f"alpha must be a finite non-negative number, got {alpha} (for q = 1 it does not exist, "
                         "NOTES E7).")
    kappa = _pos(kappa, "kappa")
    a = _pos(alpha_lo_coef, "alpha_lo_coef")
    e = _pos(eps, "e")
    N = int(N)
    if N < 0:
        raise ValueError("N must be non-negative.")
    tau = _pos(tau, "tau")
    T = N * tau
    lam = a * e ** int(q)
    if V0 < 0:
        raise ValueError("V0 must be non-negative.")
    if lam >= alpha / (2.0 * kappa):
        v = 1.0 - max(0.0, 1.0 - V0 / lam) * math.exp(-alpha * T / (2.0 * lam))
        regime = "simultaneous1"
    else:
        v = (V0 * math.exp(-kappa * T) + (-math.expm1(-kappa * T)) * alpha / (2.0 * kappa)) / lam
        regime = "simultaneous2"
    v = min(1.0, max(0.0, v))
    return Lemma6Bound(v, 1.0 - v, regime, lam, e, T)


def lemma6_probability_for_inflation(inflation: float, precision: float, alpha: float, kappa: float,
                                     alpha_lo_coef: float, q: int, N: int, tau: float) -> Lemma6Bound:
    """Best lower bound of Theorem `lemma6` for ``phi^r`` with ``r = inflation``: ``e = r - eps``.

    Raises
    ------
    ValueError
        If ``r <= eps`` (Theorem `lemma6` needs ``e = r - eps > 0``).
    """
    r = _pos(inflation, "inflation")
    if r <= precision:
        raise ValueError(f"The inflation r={r:g} must exceed the precision eps={precision:g} (Theorem lemma6 bounds "
                         "P{sup > e + eps} with e > 0).")
    return lemma6_bound(alpha, kappa, alpha_lo_coef, q, r - precision, N, tau)


def lemma6_min_inflation(p: float, precision: float, alpha: float, kappa: float, alpha_lo_coef: float, q: int,
                         N: int, tau: float) -> float:
    """Smallest inflation ``r = eps + e`` with Theorem `lemma6` probability ``>= p`` (closed forms).

    Regime `simultaneous1`: ``exp(-alpha T/(2 lam)) >= p`` iff ``lam >= alpha T / (2 ln(1/p))``;
    regime `simultaneous2`: ``lam >= (1 - e^{-kappa T}) alpha / (2 kappa (1 - p))``.  The bound is
    continuous and decreasing in ``lam``, so the answer is the regime-consistent solution.
    """
    p = _prob(p)
    alpha, kappa, a = float(alpha), _pos(kappa, "kappa"), _pos(alpha_lo_coef, "alpha_lo_coef")
    T = int(N) * _pos(tau, "tau")
    if alpha == 0 or T == 0:
        return float(precision)
    thr = alpha / (2 * kappa)
    lam1 = alpha * T / (2.0 * math.log(1.0 / p))
    lam2 = -math.expm1(-kappa * T) * alpha / (2.0 * kappa * (1.0 - p))
    lam = lam1 if lam1 >= thr else lam2
    return float(precision) + (lam / a) ** (1.0 / int(q))


def precision_bisim_cond200(eta: float, beta_coef: float, kappa: float, tau: float, q: int,
                            gamma_mu: float = 0.0, convention: str = "sound") -> float:
    """Precision ``eps`` of the noise-free abstraction from eq `bisim_cond200` (Corollary `theorem10`).

    Theorems `lemma5`/`lemma6` need ``S_tau(Sigma-bar)`` and ``S_q(Sigma)`` ``eps``-bisimilar.  With
    ``beta(r, s) = beta_coef r e^{-kappa s}`` and ``gamma(mu) = gamma_mu``:

    * ``"paper"``: ``beta(eps, tau) + gamma(mu) + eta <= eps`` with the q-th-moment ``beta`` used
      as a delta-ISS ``beta``: ``eps = (eta + gamma_mu) / (1 - beta_coef e^{-kappa tau})`` (the
      pendulum's 0.005, NOTES section 2);
    * ``"sound"``: for the noise-free system the q-th moment is ``||.||^q``, so the delta-ISS ``beta``
      is ``(beta_coef r^q e^{-kappa s})^{1/q}``, i.e. eq `bisim_cond2` with ``h = 0``:
      ``(beta_coef e^{-kappa tau} eps^q + gamma_mu)^{1/q} + eta <= eps`` (solved by bisection; closed
      form for ``gamma_mu = 0``).

    Raises
    ------
    ValueError
        If the contraction factor is ``>= 1`` (no precision satisfies the condition).
    """
    check_convention(convention)
    eta = _pos(eta, "eta")
    c = float(beta_coef) * math.exp(-_pos(kappa, "kappa") * _pos(tau, "tau"))
    q = int(q)
    if convention == "paper":
        if c >= 1:
            raise ValueError(f"beta_coef e^(-kappa tau) = {c:.4g} >= 1: eq bisim_cond200 has no solution; use a larger tau.")
        return (eta + float(gamma_mu)) / (1.0 - c)
    cq = c ** (1.0 / q)
    if cq >= 1:
        raise ValueError(f"(beta_coef e^(-kappa tau))^(1/q) = {cq:.4g} >= 1: no precision satisfies eq bisim_cond200; "
                         "use a larger tau.")
    if gamma_mu == 0:
        return eta / (1.0 - cq)
    g = lambda e: (c * e ** q + gamma_mu) ** (1.0 / q) + eta - e  # noqa: E731 (decreasing for large e)
    hi = (eta + gamma_mu ** (1.0 / q)) / (1.0 - cq) * 2 + 1.0
    return bisect_monotone(lambda e: g(e) <= 0, 0.0, hi)


def precision_bisim_cond0(eta: float, gamma_hat: float, alpha_lo: float, alpha_hi: float, kappa: float, tau: float,
                          rho_mu: float = 0.0, convention: str = "sound", q: int = 1) -> float:
    """Precision from eqs `bisim_cond10` and `bisim_cond0` (Corollary `theorem1`, linear alphas).

    ``alpha_hi eta <= alpha_lo eps`` and ``e^{-kappa tau} alpha_lo eps + I(mu) + gamma_hat eta <= alpha_lo eps``
    with ``I(mu) = rho(mu)/(e kappa)`` (paper) or ``rho(mu)(1 - e^{-kappa tau})/kappa`` (sound, NOTES E1).
    In the sound convention with ``q = 2`` the alphas act on ``||.||^2`` and the result is the square
    root, ``eps = max(eta (alpha_hi/alpha_lo)^{1/2}, ((gamma_hat eta + I)/(alpha_lo (1 - e^{-kappa tau})))^{1/2})``;
    the paper convention always uses the first-moment form.
    The DC motor (``gamma_hat = lambda_max/sqrt(lambda_min) = 1.44484`` as printed, ``eta = 0.01``,
    ``kappa = 20``, ``tau = 0.01``) gives 0.0797 (paper); with the dual-norm ``gamma_hat`` of NOTES E3
    (1.69992) it is 0.0938 (sound).  Which ``gamma_hat`` is passed is the caller's choice.
    """
    check_convention(convention)
    eta, k, tau = _pos(eta, "eta"), _pos(kappa, "kappa"), _pos(tau, "tau")
    a_lo, a_hi = _pos(alpha_lo, "alpha_lo"), _pos(alpha_hi, "alpha_hi")
    I = rho_mu / (math.e * k) if convention == "paper" else rho_mu * (-math.expm1(-k * tau)) / k
    e0 = (float(gamma_hat) * eta + I) / (a_lo * (-math.expm1(-k * tau)))
    qq = 1 if convention == "paper" else int(q)
    return max(e0 ** (1.0 / qq), eta * (a_hi / a_lo) ** (1.0 / qq))


# ================================================================================================
# Theorem lemma5 (infinite horizon, stochastic bisimulation function)
# ================================================================================================
@dataclass(frozen=True)
class BisimulationFunction:
    """A quadratic stochastic bisimulation function ``phi(x, xb) = z^T M z``, ``z = (x, xb)``."""

    M: np.ndarray
    sqrt_phi_max: float
    region: object
    status: str
    solver: str
    generator_residual: float
    lower_bound_residual: float
    valid: bool
    note: str = ""

    def phi(self, x, xb) -> np.ndarray:
        z = np.concatenate([np.atleast_2d(x), np.atleast_2d(xb)], axis=1)
        return np.einsum("ki,ij,kj->k", z, self.M, z)

    def sqrt_phi_diag(self, x0) -> float:
        """``sqrt(phi(x0, x0))``, the quantity in eq `simultaneous`."""
        x0 = np.asarray(x0, dtype=float)
        return float(np.sqrt(max(0.0, self.phi(x0, x0)[0])))


def lemma5_bisimulation_function(system, region=None, solver: Optional[str] = None,
                                 tol: float = 1e-6) -> BisimulationFunction:
    """Quadratic stochastic bisimulation function between ``Sigma`` and ``Sigma-bar`` (``U = {0}``) by an SDP.

    Theorem `lemma5` needs ``phi(xi, xi-bar)`` a non-negative supermartingale with
    ``phi >= ||x - xb||^2``.  For a linear system with ``U = {0}`` (verification, as in the DC-motor
    study; the paper points to the LMIs of its reference [julius1]) the pair
    ``z = (xi, xi-bar)`` obeys ``dz = A_bar z dt + sum_i Sigma_i z dW_i`` with
    ``A_bar = blkdiag(A, A)``, ``Sigma_i = blkdiag(sigma_i, 0)``; for ``phi = z^T M z``

    * ``L phi = z^T (M A_bar + A_bar^T M + sum_i Sigma_i^T M Sigma_i) z <= 0``  (LMI),
    * ``M >= [[I, -I], [-I, I]]`` (so ``phi >= ||x - xb||_2^2 >= ||x - xb||_inf^2``),
    * minimise ``max_{v in vertices(region)} v^T (M11 + M12 + M21 + M22) v`` (the worst
      ``phi(x0, x0)`` over the region, default ``D``; exact because the form is PSD).

    The solution is re-checked in floating point; ``valid`` requires the LMI residuals (largest
    eigenvalue of the generator matrix, smallest of ``M - E``) within ``tol`` relative to ``||M||``.
    Does not apply to nonlinear drifts or non-zero inputs: with a persistent input the noise does
    not die out and no supermartingale of this kind exists.
    """
    import cvxpy as cp

    if not getattr(system, "is_linear", False):
        raise ValueError("lemma5_bisimulation_function needs a LinearSystem (quadratic phi, U = {0}).")
    A = np.asarray(system.A, dtype=float)
    n = A.shape[0]
    Z = np.zeros((n, n))
    Ab = np.block([[A, Z], [Z, A]])
    Sig = [np.block([[s, Z], [Z, Z]]) for s in np.asarray(system.sigmas)]
    I = np.eye(n)
    E = np.block([[I, -I], [-I, I]])
    reg = as_set(system.D if region is None else region, "region")
    V = np.concatenate([b.vertices() for b in reg.boxes])
    M = cp.Variable((2 * n, 2 * n), symmetric=True)
    t = cp.Variable()
    Lm = M @ Ab + Ab.T @ M + sum(S.T @ M @ S for S in Sig)
    Ms = M[:n, :n] + M[:n, n:] + M[n:, :n] + M[n:, n:]
    cons = [0.5 * (Lm + Lm.T) << 0, M - E >> 0] + [t >= v @ Ms @ v for v in V]
    prob = cp.Problem(cp.Minimize(t), cons)
    tried = [solver] if solver else ["CLARABEL", "SCS"]
    last = None
    for s in tried:
        try:
            prob.solve(solver=s)
        except Exception as exc:  # noqa: BLE001 - try the next solver
            last = exc
            continue
        if M.value is None:
            continue
        Mv = 0.5 * (M.value + M.value.T)
        Lv = Mv @ Ab + Ab.T @ Mv + sum(S.T @ Mv @ S for S in Sig)
        gres = float(np.max(np.linalg.eigvalsh(0.5 * (Lv + Lv.T))))
        lres = float(np.min(np.linalg.eigvalsh(Mv - E)))
        scale = max(1.0, float(np.max(np.abs(Mv))))
        valid = gres <= tol * scale and lres >= -tol * scale
        Msv = Mv[:n, :n] + Mv[:n, n:] + Mv[n:, :n] + Mv[n:, n:]
        worst = float(np.max(np.einsum("ki,ij,kj->k", V, Msv, V)))
        if valid or s == tried[-1]:
            return BisimulationFunction(Mv, float(np.sqrt(max(worst, 0.0))), reg, str(prob.status), s, gres, lres,
                                        bool(valid), "" if valid else "LMI residuals above tolerance")
    raise ValueError(f"The SDP for the stochastic bisimulation function failed ({last!r}); try solver='SCS' or "
                     "'CLARABEL'.")


def lemma5_bound(sqrt_phi0: float, eps: float, inflation: float, convention: str = "sound") -> float:
    """Lower bound on ``P{sup_k ||xi(k tau) - X(k)|| <= e}`` over the infinite horizon (Theorem `lemma5`).

    ``phi(xi, xi-bar)`` is a non-negative supermartingale, so is ``sqrt(phi)`` (increasing concave),
    and the maximal inequality gives ``P{sup sqrt(phi) >= l} <= sqrt(phi(x0, x0)) / l``.  With the
    noise-free run within ``eps`` of the abstract run:

    * ``"sound"``: ``P{sup ||xi - X|| > e} <= sqrt(phi0) / (e - eps)`` (needs ``e > eps``) -- what the
      proof's last step actually yields;
    * ``"paper"``: eq `simultaneous` as printed, ``(sqrt(phi0) + eps) / e``; it is weaker whenever it
      is non-trivial (``(a + eps)/e >= a/(e - eps)`` iff ``e >= a + eps``), hence also valid.

    Raises
    ------
    ValueError
        If ``e <= eps`` (sound convention; the theorem needs ``e > eps``).
    """
    check_convention(convention)
    e = _pos(inflation, "inflation e")
    a = float(sqrt_phi0)
    if convention == "paper":
        return max(0.0, 1.0 - (a + float(eps)) / e)
    if e <= eps:
        raise ValueError(f"Theorem lemma5 needs the inflation e={e:g} > the precision eps={eps:g}.")
    return max(0.0, 1.0 - a / (e - float(eps)))


def lemma5_min_inflation(sqrt_phi0: float, eps: float, p: float, convention: str = "sound") -> float:
    """Smallest ``e`` with :func:`lemma5_bound` ``>= p``: ``eps + a/(1-p)`` (sound), ``(a + eps)/(1-p)`` (paper)."""
    check_convention(convention)
    p = _prob(p)
    return (float(eps) + sqrt_phi0 / (1 - p)) if convention == "sound" else (sqrt_phi0 + float(eps)) / (1 - p)


# ================================================================================================
# inflated formulas, statements, inverse-query helper
# ================================================================================================
class InflatedFormula(tuple):
    """``(spec, labels)`` of the inflated formula ``phi^r`` (unpacks as a pair), with the details as attributes.

    Attributes
    ----------
    spec : str
        The inflated formula's text (Spot syntax).  It equals the input when every atom occurs only
        positively; otherwise it is the negation normal form with the renamed atoms.
    labels : dict
        Region of every proposition of ``spec``: ``W^r`` (a box / union of boxes) for positive atoms,
        an :class:`ErodedSet` ``A^{-r}`` for negated ones.
    tree : tuple
        The negation normal form as a tree for :func:`eval_ltlf` (``("!", ("ap", name))`` literals,
        ``"WX"`` for a next under a negation).
    inflated, eroded : tuple of str
        Names (of the original labels) that are inflated / eroded.
    renamed : dict
        ``{new name: (original name, "+" or "-")}`` for atoms that occur with both polarities.
    r : float
    """

    def __new__(cls, spec, labels, tree, inflated, eroded, renamed, r):
        obj = super().__new__(cls, (spec, labels))
        obj.spec, obj.labels, obj.tree = spec, labels, tree
        obj.inflated, obj.eroded, obj.renamed, obj.r = tuple(inflated), tuple(eroded), dict(renamed), float(r)
        return obj

    def describe(self) -> str:
        """One short line, e.g. ``"W inflated by 0.3, A eroded by 0.3"``."""
        parts = []
        if self.inflated:
            parts.append(f"{', '.join(self.inflated)} inflated by {self.r:g}")
        if self.eroded:
            parts.append(f"{', '.join(self.eroded)} eroded by {self.r:g} (negated)")
        return "; ".join(parts) if parts else "no atoms"


def _spot_tree(f):
    """A Spot formula as a tree of this module (no rewriting)."""
    import spot

    k = f.kind()
    if k == spot.op_ap:
        return ("ap", f.ap_name())
    if k == spot.op_tt:
        return ("const", True)
    if k == spot.op_ff:
        return ("const", False)
    una = {spot.op_Not: "!", spot.op_X: "X", spot.op_F: "F", spot.op_G: "G"}
    if k in una:
        return (una[k], _spot_tree(f[0]))
    bina = {spot.op_U: "U", spot.op_R: "R", spot.op_W: "W", spot.op_M: "M", spot.op_Implies: "->",
            spot.op_Equiv: "<->", spot.op_Xor: "xor"}
    if k in bina:
        return (bina[k], _spot_tree(f[0]), _spot_tree(f[1]))
    if k in (spot.op_And, spot.op_Or):
        sym = "&" if k == spot.op_And else "|"
        kids = [_spot_tree(g) for g in f]
        out = kids[0]
        for g in kids[1:]:
            out = (sym, out, g)
        return out
    raise ValueError(f"The operator {f.kindstr()} in {f} is not supported on finite traces; use F, G, X, U, R, W, M, "
                     "!, &, |, ->, <->, xor.")


def negation_normal_form(tree, negated: bool = False):
    """Push the negations of a formula tree to the atoms (the finite-trace duals).

    ``!F a = G !a``, ``!G a = F !a``, ``!(a U b) = !a R !b``, ``!(a R b) = !a U !b``, ``!(a W b) = !a M !b``,
    ``!(a M b) = !a W !b``, ``!X a = WX !a`` (weak next: true at the last position of a finite trace; on
    infinite traces ``WX = X``, as in Spot's negative normal form), ``a -> b = !a | b``,
    ``a <-> b = (a & b) | (!a & !b)``, ``a xor b = (a & !b) | (!a & b)``.  The result has ``!`` only
    directly above atoms and the same truth value as ``tree`` at every position of every finite trace
    (:func:`eval_ltlf`).

    Parameters
    ----------
    tree : tuple
        A tree from :func:`parse_ltl` or :func:`formula_tree`.
    negated : bool
        Return the normal form of the negation of ``tree``.

    Returns
    -------
    tuple
        The tree in negation normal form.

    Raises
    ------
    ValueError
        For an unknown operator.
    """
    op = tree[0]
    nnf = negation_normal_form
    if op == "ap":
        return ("!", tree) if negated else tree
    if op == "const":
        return ("const", bool(tree[1]) != negated)
    if op == "!":
        return nnf(tree[1], not negated)
    if op in ("&", "|"):
        sym = {"&": "|", "|": "&"}[op] if negated else op
        return (sym, nnf(tree[1], negated), nnf(tree[2], negated))
    if op == "->":
        a, b = tree[1], tree[2]
        return ("&", nnf(a), nnf(b, True)) if negated else ("|", nnf(a, True), nnf(b))
    if op in ("<->", "xor"):
        a, b = tree[1], tree[2]
        if (op == "<->") != negated:   # a <-> b, or not (a xor b)
            return ("|", ("&", nnf(a), nnf(b)), ("&", nnf(a, True), nnf(b, True)))
        return ("|", ("&", nnf(a), nnf(b, True)), ("&", nnf(a, True), nnf(b)))
    if op in ("F", "G"):
        sym = {"F": "G", "G": "F"}[op] if negated else op
        return (sym, nnf(tree[1], negated))
    if op in ("X", "WX"):
        sym = {"X": "WX", "WX": "X"}[op] if negated else op
        return (sym, nnf(tree[1], negated))
    if op in ("U", "R", "W", "M"):
        sym = {"U": "R", "R": "U", "W": "M", "M": "W"}[op] if negated else op
        return (sym, nnf(tree[1], negated), nnf(tree[2], negated))
    raise ValueError(f"unknown operator {op!r}")


def formula_tree(spec: str, label_names):
    """Parse ``spec`` with Spot (as :func:`stochabs_nb.synthesis.synthesize` does) into a tree for :func:`eval_ltlf`.

    Label names that Spot reads as operators (``W``, ``R``, ``M``, ``U``, ...) are quoted first, so
    ``"F G W & G Z"`` with a label ``W`` means the atom ``W``.

    Parameters
    ----------
    spec : str
        LTL formula in Spot's syntax.
    label_names : iterable of str
        The propositions that have label regions.

    Returns
    -------
    tuple

    Raises
    ------
    ValueError
        If Spot cannot parse the formula or it uses an operator without a finite-trace meaning here.
    """
    from stochabs_nb.synthesis import _parse

    return _spot_tree(_parse(spec, list(label_names)))


def atom_polarity(tree) -> dict:
    """``{name: {"+", "-"}}``: whether each atom occurs under an even (``+``) / odd (``-``) number of negations.

    Counted on the negation normal form (:func:`negation_normal_form`), so negations hidden in ``->``,
    ``<->``, ``xor`` count; an atom under ``<->`` or ``xor`` has both polarities.
    """
    out: dict = {}

    def walk(t):
        if t[0] == "!" and t[1][0] == "ap":
            out.setdefault(t[1][1], set()).add("-")
        elif t[0] == "ap":
            out.setdefault(t[1], set()).add("+")
        else:
            for c in t[1:]:
                if isinstance(c, tuple):
                    walk(c)

    walk(negation_normal_form(tree))
    return out


def _tree_to_spot(tree) -> str:
    """Spot text of a tree (``WX`` printed as ``X``: on infinite traces they coincide)."""
    op = tree[0]
    if op == "ap":
        return '"' + tree[1] + '"'
    if op == "const":
        return "true" if tree[1] else "false"
    if op == "!":
        return "!" + _tree_to_spot(tree[1])
    if op in ("F", "G", "X", "WX"):
        return ("X" if op == "WX" else op) + " " + _tree_to_spot(tree[1])
    return f"({_tree_to_spot(tree[1])} {op} {_tree_to_spot(tree[2])})"


def _rename(tree, mapping):
    if tree[0] == "!" and tree[1][0] == "ap":
        return ("!", ("ap", mapping[(tree[1][1], "-")]))
    if tree[0] == "ap":
        return ("ap", mapping[(tree[1], "+")])
    return (tree[0],) + tuple(_rename(c, mapping) if isinstance(c, tuple) else c for c in tree[1:])


def inflate_formula(spec: str, labels: Mapping[str, object], r: float) -> InflatedFormula:
    """The ``r``-inflation ``phi^r`` of a formula: positive atoms inflated, negated atoms eroded by ``r``.

    ``phi^r`` is built on the negation normal form of ``phi`` (negations pushed to the atoms, also
    those hidden in ``->``, ``<->``, ``xor`` and in ``R``/``W``/``M``): an atom ``W`` under an even
    number of negations becomes ``W^r = {x : ||x||_W <= r}`` (inf-norm: a box again), an atom ``A``
    under an odd number becomes the erosion ``A^{-r} = {x : x + [-r, r]^n in A}`` (:class:`ErodedSet`),
    so the literal ``!A`` of ``phi^r`` holds at ``x`` iff ``x`` is within ``r`` of the complement of ``A``.
    This is what makes "the abstract run satisfies ``phi`` and the concrete run stays within ``r``
    of it" imply "the concrete run satisfies ``phi^r``" (docs/sound_guarantees.md).  An atom with
    both polarities gets two propositions, ``A_plus`` (``A^r``) and ``A_minus`` (``A^{-r}``).

    Parameters
    ----------
    spec : str
        LTL formula (Spot syntax) over the names of ``labels``.
    labels : mapping
        Proposition name -> Box or BoxUnion.
    r : float
        Inflation radius (``>= 0``; ``0`` returns the regions unchanged).

    Returns
    -------
    InflatedFormula
        Unpacks as ``(spec_r, labels_r)``; ``spec_r == spec`` when no atom is negated.

    Raises
    ------
    ValueError
        ``r < 0``, an unparsable formula, or a proposition without a region.
    """
    r = float(r)
    if not np.isfinite(r) or r < 0:
        raise ValueError(f"the inflation must be a finite non-negative number, got {r}.")
    sets = {k: as_set(v, k) for k, v in labels.items()}
    tree = negation_normal_form(formula_tree(spec, sets))
    pol = atom_polarity(tree)
    missing = sorted(set(pol) - set(sets))
    if missing:
        raise ValueError(f"the formula uses the propositions {missing}, which have no label region.")
    mapping, out, renamed = {}, {}, {}
    taken = set(sets)

    def fresh(base):
        name, i = base, 2
        while name in taken:
            name, i = f"{base}{i}", i + 1
        taken.add(name)
        return name

    inflated = sorted(k for k, p in pol.items() if "+" in p)
    eroded = sorted(k for k, p in pol.items() if "-" in p)
    for k, p in pol.items():
        plus = sets[k] if r == 0 else sets[k].inflate(r)
        minus = sets[k] if r == 0 else ErodedSet(sets[k], r)
        if p == {"+"}:
            mapping[(k, "+")] = k
            out[k] = plus
        elif p == {"-"}:
            mapping[(k, "-")] = k
            out[k] = minus
        else:
            kp, km = fresh(f"{k}_plus"), fresh(f"{k}_minus")
            mapping[(k, "+")], mapping[(k, "-")] = kp, km
            out[kp], out[km] = plus, minus
            renamed[kp], renamed[km] = (k, "+"), (k, "-")
    for k in sets:  # labels the formula does not use: inflated, as before
        if k not in pol:
            out[k] = sets[k] if r == 0 else sets[k].inflate(r)
    new_tree = _rename(tree, mapping)
    new_spec = spec if not eroded else _tree_to_spot(new_tree)
    return InflatedFormula(new_spec, out, new_tree, inflated, eroded, renamed, r)


def enclosure_scope(system) -> str:
    """Where the system's enclosures (Jacobian bounds, hence certificates, ``h``, ``alpha``) hold: ``"global"`` or ``"D"``.

    ``system.enclosure_scope`` when the system has it, else ``"global"`` for a linear system and ``"D"`` otherwise.
    """
    return str(getattr(system, "enclosure_scope", "global" if getattr(system, "is_linear", False) else "D"))


def conditional_note(system=None, region=None, region_name: str = "D", sup_region: bool = False,
                     exit_estimate=None) -> str:
    """The short wording of a guarantee that holds only while the paths stay in ``D`` (or in a region).

    Parameters
    ----------
    system : optional
        The system; its :func:`enclosure_scope` decides whether the constants hold only on ``D``.
    region : optional
        Unused except for the name; kept for callers that pass the region itself.
    region_name : str
        The name of the region the constants are valid on (``"D"``, ``"Z"``).
    sup_region : bool
        A constant of the guarantee is a supremum over the region (e.g. ``alpha`` of Theorem `lemma6`).
    exit_estimate : MCEstimate, optional
        Monte Carlo estimate of the probability that a path leaves the region.

    Returns
    -------
    str
        ``""`` when the guarantee is unconditional, else e.g. ``"if the paths stay in D (constants on D;
        Monte Carlo exit 3.1%, CP upper 4.0%)"``.
    """
    why = []
    if system is not None and enclosure_scope(system) != "global":
        why.append("enclosure on D")
    if sup_region:
        why.append(f"alpha is a sup over {region_name}")
    if not why:
        return ""
    txt = f"if the paths stay in {region_name} ({'; '.join(why)}"
    if exit_estimate is not None:
        txt += f"; Monte Carlo exit {100 * exit_estimate.p_hat:.1f}%, CP upper {100 * exit_estimate.hi:.1f}%"
    return txt + ")"


def guarantee_statement(spec: str, r: float, p: float, theorem: str = "lemma6", N: Optional[int] = None,
                        tau: Optional[float] = None, convention: str = "sound", *, labels=None,
                        condition: str = "", q: Optional[int] = None) -> str:
    """A readable sentence, e.g. "the refined controller satisfies phi^{0.31} with probability at least 67.9%
    over {0, 3, ..., 27}".

    Parameters
    ----------
    spec : str
        The formula (or a name for it, e.g. ``"phi"``).
    r, p : float
        Inflation radius and probability lower bound.
    theorem : {"lemma6", "lemma5", "lemma2"}
    N, tau : optional
        Horizon (Theorem `lemma6`).
    convention : str
    labels : mapping, optional
        With the formula's labels the sentence says which atoms are inflated and which (negated) eroded.
    condition : str
        A condition the guarantee needs (:func:`conditional_note`), appended as ", <condition>".
    q : int, optional
        Moment order used (Theorem `lemma2`: ``1 - (eps/e)^q``).

    Returns
    -------
    str

    Raises
    ------
    ValueError
        Unknown theorem, or Theorem `lemma6` without ``N``/``tau``.
    """
    if theorem == "lemma6":
        if N is None or tau is None:
            raise ValueError("Theorem lemma6 statements need the horizon N and tau.")
        times = f"{{0, {tau:g}, ..., {N * tau:g}}}" if N > 2 else "{" + ", ".join(f"{k * tau:g}" for k in range(N + 1)) + "}"
        where = f"over the discrete time horizon {times}"
    elif theorem == "lemma5":
        where = "over the infinite time horizon (U = {0})"
    elif theorem == "lemma2":
        where = "at the time the abstract run visits the region (pointwise in time)"
        if q is not None and int(q) > 1 and convention == "sound":
            where += f" (Markov on E||.||^{int(q)})"
    else:
        raise ValueError(f"unknown theorem {theorem!r}")
    atoms = ""
    if labels is not None:
        try:
            atoms = f" [{inflate_formula(spec, labels, r).describe()}]"
        except ValueError:
            atoms = ""
    cond = f", {condition}" if condition else ""
    return (f"[Theorem {theorem}, {convention} convention] the refined controller satisfies "
            f"({spec})^{{{r:g}}}{atoms} with probability at least {100 * p:.1f}% {where}{cond}.")


def bisect_monotone(pred: Callable[[float], bool], lo: float, hi: float, tol: float = 1e-12, it: int = 200) -> float:
    """Smallest ``x`` in ``[lo, hi]`` with ``pred(x)`` true, for a predicate monotone in ``x``."""
    if not pred(hi):
        raise ValueError("the predicate is false at the upper end; widen the bracket.")
    for _ in range(it):
        mid = 0.5 * (lo + hi)
        if pred(mid):
            hi = mid
        else:
            lo = mid
        if hi - lo <= tol * max(1.0, abs(hi)):
            break
    return hi


# ================================================================================================
# Monte Carlo
# ================================================================================================
@dataclass(frozen=True)
class MCEstimate:
    """Monte Carlo estimate ``k/n`` with a two-sided Clopper--Pearson interval ``[lo, hi]``."""

    k: int
    n: int
    p_hat: float
    lo: float
    hi: float
    confidence: float

    @property
    def margin(self) -> float:
        """Confidence margin above the estimate, ``hi - p_hat``.

        ``p_hat >= bound - margin`` is ``bound <= hi``: the data do not reject (at level
        ``(1 - confidence)/2``) that the true probability is at least ``bound``.
        """
        return self.hi - self.p_hat

    def consistent_with_lower_bound(self, bound: float) -> bool:
        """Whether a claimed lower bound on the probability is compatible with the estimate (``bound <= hi``)."""
        return bool(self.hi >= float(bound))

    def __str__(self) -> str:
        return (f"{100 * self.p_hat:.1f}% ({self.k}/{self.n}; {100 * self.confidence:g}% CP interval "
                f"[{100 * self.lo:.1f}%, {100 * self.hi:.1f}%])")


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper--Pearson) two-sided interval for a binomial proportion (``scipy.stats.beta``)."""
    from scipy.stats import beta

    k, n = int(k), int(n)
    if n <= 0 or not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n and n > 0, got k={k}, n={n}.")
    a = 1.0 - _prob(confidence, "confidence")
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def mc_estimate(successes, confidence: float = 0.95) -> MCEstimate:
    s = np.asarray(successes, dtype=bool).ravel()
    k, n = int(s.sum()), int(s.size)
    lo, hi = clopper_pearson(k, n, confidence)
    return MCEstimate(k, n, k / n, lo, hi, float(confidence))


# -- LTL on finite traces ----------------------------------------------------------------------------
_TOK = re.compile(r'\s*(<->|<>|\[\]|->|&&|\|\||[()!&|^]|"[^"]+"|[A-Za-z_][A-Za-z0-9_]*)')


def parse_ltl(spec: str):
    """Parse a Spot-style LTL string into a tree for :func:`eval_ltlf` (no Spot needed).

    Operators: ``F G X ! & | -> <-> xor ^ U R M``, ``<>``/``[]``, ``&&``/``||``, ``true``/``false``,
    parentheses; every other name is an atom -- a bare ``W`` too (the case studies' target; Spot would
    read it as weak until unless quoted, ``"W"``).  :func:`formula_tree` parses with Spot itself and
    knows which names are labels; :func:`formula_satisfied` and :func:`inflate_formula` use it.

    Parameters
    ----------
    spec : str

    Returns
    -------
    tuple

    Raises
    ------
    ValueError
        A malformed formula.
    """
    toks, pos = [], 0
    s = spec.strip()
    while pos < len(s):
        m = _TOK.match(s, pos)
        if not m or m.end() == pos:
            raise ValueError(f"cannot parse the formula {spec!r} at position {pos}: {s[pos:pos + 10]!r}")
        toks.append(m.group(1))
        pos = m.end()
    toks = [{"<>": "F", "[]": "G", "&&": "&", "||": "|", "^": "xor"}.get(t, t) for t in toks]
    i = [0]

    def peek():
        return toks[i[0]] if i[0] < len(toks) else None

    def take(t=None):
        tok = peek()
        if tok is None or (t is not None and tok != t):
            raise ValueError(f"malformed formula {spec!r}: expected {t or 'a token'}, got {tok!r}")
        i[0] += 1
        return tok

    def equiv():
        a = imp()
        if peek() in ("<->", "xor"):
            op = take()
            return (op, a, equiv())
        return a

    def imp():
        a = disj()
        if peek() == "->":
            take()
            return ("->", a, imp())
        return a

    def disj():
        a = conj()
        while peek() == "|":
            take()
            a = ("|", a, conj())
        return a

    def conj():
        a = until()
        while peek() == "&":
            take()
            a = ("&", a, until())
        return a

    def until():
        a = unary()
        if peek() in ("U", "R", "M"):
            op = take()
            return (op, a, until())
        return a

    def unary():
        t = peek()
        if t in ("!", "F", "G", "X"):
            take()
            return (t, unary())
        if t == "(":
            take()
            a = equiv()
            take(")")
            return a
        if t is not None and len(t) > 2 and t[0] == t[-1] == '"':
            take()  # a double-quoted proposition (Spot syntax), e.g. "W", which Spot would read as weak until
            return ("ap", t[1:-1])
        if t is None or not re.match(r"[A-Za-z_]", t):
            raise ValueError(f"malformed formula {spec!r}: unexpected {t!r}")
        take()
        if t in ("true", "1"):
            return ("const", True)
        if t in ("false", "0"):
            return ("const", False)
        return ("ap", t)

    tree = equiv()
    if peek() is not None:
        raise ValueError(f"malformed formula {spec!r}: trailing {peek()!r}")
    return tree


def eval_ltlf(tree, atoms: Mapping[str, np.ndarray]) -> np.ndarray:
    """Truth of an LTL formula at every position of finite traces (LTLf semantics).

    ``atoms[name]`` is a bool array ``(n_traces, T)``.  Finite-trace semantics on positions
    ``0..T-1``: ``X a`` is false at the last position (strong next), ``WX a`` (weak next, what a
    negated next becomes in :func:`negation_normal_form`) is true there; ``F a`` at ``i``: ``a`` at some
    ``j >= i``; ``G a``: ``a`` at all ``j >= i`` (so ``F G W`` holds iff ``W`` holds from some position to
    the end of the horizon, in particular at the last sample); ``a U b``: ``b`` at some ``j >= i``
    with ``a`` on ``[i, j)``; ``a W b = (a U b) | G a``; ``a R b = !(!a U !b)`` (``b`` up to and
    including the first ``a``, or to the end); ``a M b = !(!a W !b)``.  Returns a bool array ``(n_traces, T)``.

    Raises
    ------
    ValueError
        For a proposition without atoms or an unknown operator.
    """
    op = tree[0]
    if op == "ap":
        if tree[1] not in atoms:
            raise ValueError(f"the formula uses the proposition {tree[1]!r}, which has no label region.")
        return np.asarray(atoms[tree[1]], dtype=bool)
    if op == "const":
        shape = next(iter(atoms.values())).shape
        return np.full(shape, tree[1])
    if op == "!":
        return ~eval_ltlf(tree[1], atoms)
    if op in ("&", "|", "->", "<->", "xor"):
        a, b = eval_ltlf(tree[1], atoms), eval_ltlf(tree[2], atoms)
        return {"&": a & b, "|": a | b, "->": ~a | b, "<->": a == b, "xor": a != b}[op]
    if op == "F":
        a = eval_ltlf(tree[1], atoms)
        return np.logical_or.accumulate(a[:, ::-1], axis=1)[:, ::-1]
    if op == "G":
        a = eval_ltlf(tree[1], atoms)
        return np.logical_and.accumulate(a[:, ::-1], axis=1)[:, ::-1]
    if op in ("X", "WX"):
        a = eval_ltlf(tree[1], atoms)
        out = np.full_like(a, op == "WX")
        out[:, :-1] = a[:, 1:]
        return out
    if op in ("U", "W", "R", "M"):
        a, b = eval_ltlf(tree[1], atoms), eval_ltlf(tree[2], atoms)
        out = np.zeros_like(b)
        # last position, then backwards: U/W: b | (a & next);  R/M: b & (a | next)
        out[:, -1] = {"U": b[:, -1], "W": b[:, -1] | a[:, -1], "R": b[:, -1], "M": b[:, -1] & a[:, -1]}[op]
        for j in range(b.shape[1] - 2, -1, -1):
            if op in ("U", "W"):
                out[:, j] = b[:, j] | (a[:, j] & out[:, j + 1])
            else:
                out[:, j] = b[:, j] & (a[:, j] | out[:, j + 1])
        return out
    raise ValueError(f"unknown operator {op!r}")


def _atom_truth(labels: Mapping[str, object], X: np.ndarray) -> dict:
    """Membership arrays of the label regions at the trace points, rounding towards the weaker claim."""
    out = {}
    for k, v in labels.items():
        if isinstance(v, ErodedSet):
            out[k] = np.asarray(v.contains(X, -1e-12))    # smaller erosion: the literal !A is easier
        else:
            out[k] = np.asarray(as_set(v, k).contains(X, 1e-12))
    return out


def formula_satisfied(spec: str, labels: Mapping[str, object], traces: np.ndarray, inflation: float = 0.0) -> np.ndarray:
    """Whether each sampled trace (``(n_traces, T, n)`` or ``(T, n)``) satisfies ``spec^inflation`` (LTLf).

    The formula is parsed with Spot (label names such as ``W`` are atoms) and evaluated on its negation
    normal form; with ``inflation > 0`` positive atoms are inflated and negated atoms eroded
    (:func:`inflate_formula`).

    Parameters
    ----------
    spec : str
        LTL formula over the names of ``labels``.
    labels : mapping
        Proposition name -> region.
    traces : array_like
        ``(n_traces, T, n)`` or ``(T, n)`` sampled states.
    inflation : float
        Radius ``r`` of ``phi^r`` (``0``: the formula itself).

    Returns
    -------
    (n_traces,) bool array

    Raises
    ------
    ValueError
        As :func:`inflate_formula`.
    """
    X = np.asarray(traces, dtype=float)
    if X.ndim == 2:
        X = X[None]
    inf = inflate_formula(spec, labels, float(inflation))
    return eval_ltlf(inf.tree, _atom_truth(inf.labels, X))[:, 0]


def empirical_tube(sim, r: float, reference=None, confidence: float = 0.95) -> MCEstimate:
    """Monte Carlo estimate of ``P{sup_{0<=k<=N} ||xi(k tau) - X(k)||_inf <= r}``.

    ``reference`` defaults to the simulation's abstract run ``X(k)``; pass the noise-free run
    ``xi-bar(k tau)`` (an ``(N+1, n)`` array) to check the stochastic part of Theorems `lemma5`/`lemma6` alone.
    """
    X = sim.abstract_points() if reference is None else np.asarray(reference, dtype=float)
    d = np.max(np.abs(sim.samples - (X[None] if X.ndim == 2 else X)), axis=-1).max(axis=1)
    return mc_estimate(d <= float(r), confidence)


def empirical_min_inflation(sim, p: float, reference=None) -> float:
    """Smallest ``r`` with empirical ``P{sup_k ||xi(k tau) - X(k)|| <= r} >= p`` (the empirical ``p``-quantile).

    The Monte Carlo counterpart of :func:`lemma6_min_inflation` / :func:`lemma5_min_inflation`.
    """
    p = _prob(p)
    X = sim.abstract_points() if reference is None else np.asarray(reference, dtype=float)
    d = np.max(np.abs(sim.samples - (X[None] if X.ndim == 2 else X)), axis=-1).max(axis=1)
    d = np.sort(d)
    return float(d[min(d.size - 1, int(math.ceil(p * d.size)) - 1)])


def empirical_formula(sim, spec: str, labels, r: float, confidence: float = 0.95) -> MCEstimate:
    """Monte Carlo estimate of the probability that the sampled closed-loop traces satisfy ``spec^r`` (LTLf)."""
    return mc_estimate(formula_satisfied(spec, labels, sim.samples, r), confidence)


def exit_estimate(sim, region, confidence: float = 0.95, exits=None) -> tuple:
    """Monte Carlo estimate of the probability that a closed-loop path leaves ``region`` before ``N tau``.

    Parameters
    ----------
    sim : Simulation
        With fine paths (``store_fine=True``) the whole path is checked; without, only the sampling
        times (a lower estimate: paths may leave and come back between samples).
    region : Box or BoxUnion
        The set the guarantee's constants hold on (``D``, or the region of a supremum such as ``alpha``).
    confidence : float
        Of the Clopper--Pearson interval.
    exits : bool array, optional
        Precomputed per-path exit flags (e.g. :func:`stochabs_nb.simulation.domain_exits`), used instead
        of ``sim``; counted as fine-time exits.

    Returns
    -------
    (MCEstimate, str)
        The estimate and ``"fine time"`` or ``"sampling times only"``.
    """
    if exits is not None:
        return mc_estimate(np.asarray(exits, dtype=bool), confidence), "fine time"
    reg = as_set(region, "region")
    if sim.paths is not None:
        return mc_estimate(sim.left_domain_between_samples(reg), confidence), "fine time"
    out = ~np.all(np.asarray(reg.contains(sim.samples, 1e-12)), axis=1)
    return mc_estimate(out, confidence), "sampling times only"


def empirical_check(sim, spec: str, labels, r: float, bound: float, confidence: float = 0.95, domain=None, *,
                    region=None, region_name: Optional[str] = None, exits=None, conditional: bool = True,
                    theorem: str = "lemma6") -> dict:
    """Monte Carlo estimates next to a bound, with a printable report.

    Parameters
    ----------
    sim : Simulation
    spec, labels : formula and its regions
    r : float
        Inflation radius of ``phi^r`` (positive atoms inflated, negated atoms eroded).
    bound : float
        The stated lower bound.
    confidence : float
    domain : Box or BoxUnion, optional
        ``D``: with fine paths, how many paths leave it between sampling times (``left_domain_fine``).
    region : optional
        The set the bound's constants hold on (default ``domain``); its exit probability is estimated
        (:func:`exit_estimate`) and quoted next to the bound.
    region_name : str, optional
        Its name in the report (default ``"D"``).
    exits : bool array, optional
        Precomputed fine-time exit flags (:func:`stochabs_nb.simulation.domain_exits`).
    conditional : bool
        Whether the bound is conditional on staying in ``region`` (the report words it so).
    theorem : str
        ``"lemma6"``: the report also gives ``bound - P(exit)``, what Theorem `lemma6` gives without
        the assumption (Kushner's inequality up to the exit time), with the upper Clopper--Pearson end
        of the exit probability.

    Returns
    -------
    dict
        ``formula`` and ``tube`` (:class:`MCEstimate`), ``bound``, whether the abstract run's own finite
        prefix satisfies ``spec`` (the theorem transfers ``phi`` from the abstract run; on a finite
        horizon ``F G W`` needs the run to be in ``W`` at the last sample), ``flagged``, ``consistent``
        (the bound is at most the upper Clopper--Pearson end), ``exit`` (:class:`MCEstimate` or absent),
        ``unconditional_bound`` (Theorem `lemma6` only) and ``report`` (text).
    """
    formula = empirical_formula(sim, spec, labels, r, confidence)
    out = {"formula": formula, "bound": float(bound), "flagged": int(np.sum(sim.flagged))}
    lines = [f"Monte Carlo check ({sim.n_paths} paths, {sim.refinement}, seed {sim.seed}), inflation r = {r:g}:"]
    try:
        desc = inflate_formula(spec, labels, r).describe()
    except ValueError:
        desc = ""
    lines.append(f"  P[closed loop satisfies ({spec})^{r:g} on {{0..{sim.horizon}}} tau] ~ {formula}"
                 + (f"  [{desc}]" if desc else ""))
    if sim.abstract_run is not None:
        tube = empirical_tube(sim, r, None, confidence)
        prefix_ok = bool(formula_satisfied(spec, labels, sim.abstract_run["points"], 0.0)[0])
        out.update(tube=tube, abstract_prefix_satisfies=prefix_ok)
        lines.append(f"  P[sup_k ||xi(k tau) - X(k)|| <= {r:g}] ~ {tube}")
        lines.append(f"  abstract run prefix satisfies {spec}: {prefix_ok}")
        if 0 < bound < 1:
            q = empirical_min_inflation(sim, bound)
            out["empirical_min_inflation"] = q
            lines.append(f"  empirical: {100 * bound:.1f}% of the paths stay within {q:.4g} of X(k) (bound's radius {r:g})")
        est = tube
    else:
        est = formula
    out["consistent"] = est.consistent_with_lower_bound(bound)
    rname = region_name or "D"
    cond_txt = f", if the paths stay in {rname}" if conditional else ""
    lines.append(f"  bound: >= {100 * bound:.1f}%{cond_txt}  -> {'consistent' if out['consistent'] else 'VIOLATED'} "
                 f"(upper CP end {100 * est.hi:.1f}%)")
    reg = region if region is not None else domain
    if reg is not None and (exits is not None or sim.paths is not None or conditional):
        ex, how = exit_estimate(sim, reg, confidence, exits)
        out["exit"], out["exit_scope"] = ex, how
        lines.append(f"  P[a path leaves {rname} before {sim.horizon} tau] ~ {ex} ({how}"
                     + (": a lower estimate)" if how != "fine time" else ")"))
        if conditional and theorem == "lemma6":
            ub = max(0.0, float(bound) - ex.hi)
            out["unconditional_bound"] = ub
            lines.append(f"  without assuming the paths stay in {rname}: P >= bound - P(exit) >= {100 * ub:.1f}% "
                         f"(Theorem lemma6 up to the exit time; upper CP end of the exit probability"
                         + (", sampled exits only)" if how != "fine time" else ")"))
    if out["flagged"]:
        lines.append(f"  {out['flagged']} paths left D / the winning region at a sampling time.")
    if domain is not None and sim.paths is not None:
        k = int(np.sum(sim.left_domain_between_samples(domain)))
        out["left_domain_fine"] = k
        lines.append(f"  {k} of {sim.n_paths} fine-time paths leave D at some time (constants 'on D' need the whole "
                     "path in D).")
    out["report"] = "\n".join(lines)
    return out


def empirical_lemma2(sim, region, e: float, confidence: float = 0.95) -> dict:
    """Monte Carlo check of Theorem `lemma2`: ``P{xi(k* tau) in W^e}`` at the first step ``k*`` the abstract run is in ``W``.

    Needs the abstract-run refinement (one deterministic abstract run, so ``k*`` is not random).
    Returns ``{"step": k*, "estimate": MCEstimate}`` (``step`` is ``None`` when the run never visits ``W``).
    """
    if sim.abstract_run is None:
        raise ValueError("Theorem lemma2's check needs refinement='abstract-run' (a fixed visiting time k*).")
    reg = as_set(region, "region")
    inside = np.asarray(reg.contains(sim.abstract_run["points"], 1e-12))
    if not inside.any():
        return {"step": None, "estimate": None}
    k = int(np.argmax(inside))
    hit = np.asarray(reg.inflate(float(e)).contains(sim.samples[:, k], 1e-12))
    return {"step": k, "estimate": mc_estimate(hit, confidence)}


def _case_region(case):
    """(region, name) the case's Theorem `lemma6` constants hold on: ``D`` (pendulum), ``Z`` (DC motor)."""
    return (case.labels["Z"], "Z") if case.name == "dc-motor" else (case.system.D, "D")


def case_empirical_check(case, sim, convention: str = "sound", confidence: float = 0.95, exits=None) -> dict:
    """The case study's bounds (:func:`case_rows`) next to Monte Carlo estimates on a simulated closed loop.

    Theorem `lemma6` (the case's inflation over the simulated horizon; the bound is for the paper's
    horizon ``N`` and is only compared when ``sim.horizon <= N``, a shorter horizon having a larger
    probability) and, for the pendulum, Theorem `lemma2` for ``<>W1^{0.28}``.  Theorem `lemma5` is
    for ``U = {0}`` and is not compared with a controlled closed loop.  Both bounds hold if the paths
    stay in the region of their constants (``D`` for the pendulum, ``Z`` for ``alpha`` of the DC
    motor); the report puts the Monte Carlo exit probability next to them (``exits``: fine-time exit
    flags from :func:`stochabs_nb.simulation.domain_exits`; else from ``sim``).

    Parameters
    ----------
    case : Case
    sim : Simulation
    convention : {"sound", "paper"}
    confidence : float
    exits : bool array, optional

    Returns
    -------
    dict
        ``{"rows": [...], "report": str}``.
    """
    check_convention(convention)
    rows = case_rows(case, convention)
    p = case.params
    region, rname = _case_region(case)
    out, lines = [], [f"{case.name}: bounds ({convention} convention) next to Monte Carlo estimates, {sim!r}"]
    r6 = float(p.get("inflation_lemma6", p.get("inflation", 0.0)))
    b6 = next((r["computed"] for r in rows if r["quantity"].startswith(f"P[phi^{r6:g}] over") and
               r["quantity"].endswith("(Thm lemma6)")), None)
    ex = None
    if b6 is not None:
        chk = empirical_check(sim, case.spec, case.labels, r6, b6 if sim.horizon <= int(p["horizon_steps"]) else 0.0,
                              confidence, region=region, region_name=rname, exits=exits)
        out.append({"theorem": "lemma6", "inflation": r6, "bound": b6, **chk})
        lines.append(chk["report"])
        ex = chk.get("exit")
    if case.name == "pendulum" and sim.abstract_run is not None:
        e2 = float(p["inflation_lemma2"])
        b2 = next((r["computed"] for r in rows if "(Thm lemma2)" in r["quantity"]), None)
        res = empirical_lemma2(sim, case.labels["W1"], e2, confidence)
        if res["estimate"] is not None and b2 is not None:
            est = res["estimate"]
            ok = est.consistent_with_lower_bound(b2)
            cond = conditional_note(case.system, region_name="D", exit_estimate=ex)
            out.append({"theorem": "lemma2", "inflation": e2, "bound": b2, "step": res["step"], "estimate": est,
                        "consistent": ok, "conditional": cond})
            lines.append(f"  Thm lemma2: P[xi(k* tau) in W1^{e2:g}] at k* = {res['step']} ~ {est}; bound >= "
                         f"{100 * b2:.1f}%{', ' + cond if cond else ''} -> {'consistent' if ok else 'VIOLATED'}")
    return {"rows": out, "report": "\n".join(lines)}


@dataclass(frozen=True)
class CaseCheck:
    """Result of :func:`case_check`: the per-convention comparisons and the simulation they used."""

    case: str
    checks: Mapping
    simulation: object

    def format(self) -> str:
        return "\n".join(c["report"] for c in self.checks.values())

    def __str__(self) -> str:
        return self.format()


def case_check(case, controller, seed: int = 0, n_paths: int = 1000, horizon: Optional[int] = None,
               conventions: Sequence[str] = ("paper", "sound"), confidence: float = 0.95, *,
               exit_paths: Optional[int] = None) -> CaseCheck:
    """Simulate the refined controller (abstract-run, the paper's unique input signal) and compare the case's
    bounds (Theorems `lemma6`, `lemma2`) with Monte Carlo estimates, in each convention.

    ``horizon`` defaults to the paper's ``N`` (pendulum 9: ``{0, 3, ..., 27}``; DC motor 100).  The
    bounds hold if the paths stay in the region of their constants; ``exit_paths`` further paths
    (default ``n_paths``; ``0``: only the sampling times of the main simulation) are simulated with
    fine time, in memory-bounded chunks (:func:`stochabs_nb.simulation.domain_exits`, seed ``seed + 1``),
    to estimate how often they leave it.

    Parameters
    ----------
    case : Case
    controller : Controller
    seed, n_paths, horizon, conventions, confidence
        Of the Monte Carlo check.
    exit_paths : int, optional

    Returns
    -------
    CaseCheck
    """
    from stochabs_nb.simulation import domain_exits, simulate

    N = int(case.params["horizon_steps"]) if horizon is None else int(horizon)
    sim = simulate(case.system, controller, case.x0, int(n_paths), N, refinement="abstract-run", seed=seed,
                   store_fine=False)
    n_exit = int(n_paths) if exit_paths is None else int(exit_paths)
    exits = None
    if n_exit > 0:
        exits = domain_exits(case.system, controller, case.x0, n_exit, N, _case_region(case)[0], seed=int(seed) + 1)
    checks = {conv: case_empirical_check(case, sim, conv, confidence, exits=exits) for conv in conventions}
    return CaseCheck(case.name, checks, sim)


# ================================================================================================
# adapters and case tables
# ================================================================================================
_PRECISION_RULES = ("lyapunov", "beta", "weighted")


def _design_rule_name(design) -> str:
    """The rule a design rests on: ``design.theorem``, or for ``"auto"`` the rule named in ``binding``."""
    theorem = str(getattr(design, "theorem", "beta") or "beta")
    if theorem == "auto":
        head = str(getattr(design, "binding", "") or "").split(":", 1)[0].strip()
        return head if head in _PRECISION_RULES else "auto"
    return theorem


def _design_precision(cert, k, design, convention: str):
    """``(precision, rule)`` of the noise-free abstraction for :func:`lemma6_from_objects` (see there)."""
    from stochabs_nb.analysis.design import noise_free_precision

    eta, tau, qc = float(design.eta), float(design.tau), int(cert.q)
    rule = _design_rule_name(design)
    if convention == "paper":  # as before: eq bisim_cond200 for "beta", else (or without solution) bisim_cond0
        if rule == "beta":
            try:
                return precision_bisim_cond200(eta, k.beta_coef, k.kappa, tau, qc, 0.0, convention), "beta"
            except ValueError:
                pass
        return (precision_bisim_cond0(eta, k.gamma_hat, k.alpha_lo, k.alpha_hi, k.kappa, tau, 0.0, convention, qc),
                "lyapunov")

    def one(r):
        if r == "beta":  # eq bisim_cond200 with the finite-input constants this function uses
            return precision_bisim_cond200(eta, k.beta_coef, k.kappa, tau, qc, 0.0, convention)
        if r == "lyapunov":
            noise_free_precision(cert, tau, eta, theorem="lyapunov", convention=convention, finite_inputs=True)
            return precision_bisim_cond0(eta, k.gamma_hat, k.alpha_lo, k.alpha_hi, k.kappa, tau, 0.0, convention, qc)
        return noise_free_precision(cert, tau, eta, theorem="weighted", convention=convention, finite_inputs=True)

    reasons = []
    if rule in _PRECISION_RULES:
        try:
            v = float(one(rule))
            if math.isfinite(v):
                return v, rule
            reasons.append(f"{rule}: no finite precision")
        except ValueError as exc:
            reasons.append(f"{rule}: {str(exc).splitlines()[0]}")
    best = None
    for r in _PRECISION_RULES:
        if r == rule:
            continue
        try:
            v = float(one(r))
        except ValueError as exc:
            reasons.append(f"{r}: {str(exc).splitlines()[0]}")
            continue
        if math.isfinite(v) and (best is None or v < best[0]):
            best = (v, r)
    if best is None:
        raise ValueError(f"No noise-free rule gives a precision of the abstraction at tau = {tau:g}, eta = {eta:g} "
                         f"({'; '.join(reasons)}); use a larger tau or a smaller eta.")
    return best


def lemma6_from_objects(system, cert, design, inflation: float, N: int, region=None,
                        convention: str = "sound", *, spec: str = "phi", labels=None,
                        region_name: Optional[str] = None, exit_estimate=None) -> dict:
    """Theorem `lemma6` from a certificate and a design (thin adapter over :func:`lemma6_bound`).

    ``alpha`` is a supremum over ``region`` (default ``system.D``) and, for a system whose enclosures
    hold only on ``D`` (:func:`enclosure_scope`), the certificate's rate too: the statement is
    conditional on the paths staying there (``"conditional"`` in the result, worded by
    :func:`conditional_note`; ``exit_estimate``, a Monte Carlo :class:`MCEstimate` of the exit
    probability, is quoted next to it).  By the stopped-process form of Kushner's inequality the
    unconditional probability is at least ``probability - P(exit)`` (docs/sound_guarantees.md).
    ``spec``/``labels`` only enter the statement's text (which atoms are inflated, which eroded).

    Uses ``cert.constants(convention)`` (``alpha_lo``, ``alpha_hi``, ``kappa``, ``beta_coef``,
    ``gamma_hat``), ``cert.P``, ``cert.q``, ``cert.V_scale``, and ``design.eta``/``design.tau``/``design.theorem``
    for the precision of ``Sigma-bar`` vs ``S_q`` (the noise-free rule of the design's theorem,
    :func:`stochabs_nb.bisimulation.noise_free_precision` with ``mu = 0``):

    * ``"beta"``: eq `bisim_cond200` (Corollary `theorem10`);
    * ``"weighted"``: the P-weighted L2 rule with ``h = 0``, ``c_inf sqrt(vmax) eta / (1 - e^{-kappa_hat tau/2})``
      (sound convention; docs/sound_theorems.md);
    * ``"lyapunov"``: eqs `bisim_cond10`/`bisim_cond0` (Corollary `theorem1`);
    * ``"auto"``: :func:`~stochabs_nb.bisimulation.design` returns the rule it chose in ``design.theorem``
      (``binding`` is prefixed by it); a design object that still says ``"auto"`` takes the rule named in
      ``binding``, else the smallest precision of the rules that apply.

    Where the design's rule has no solution at this ``tau`` (eq `bisim_cond200` with a contraction factor
    ``>= 1``) or does not apply (Corollary `theorem1` with ``q = 2`` in the sound convention: its ``gamma_hat``
    holds on D only), the smallest precision of the other rules that apply is used and ``precision_rule`` says
    which (the paper convention keeps its former fallback, eqs `bisim_cond10`/`bisim_cond0`).  A precision of
    any sound rule bounds the same relation (the abstraction depends on ``(tau, eta)`` only), so the choice is
    sound.  In the sound convention and ``q = 1`` the ``q = 2`` form of the same ``P`` is used (``V = 1/2 d^T P d``,
    ``alpha_lo = lambda_min(P)/2``, ``kappa = kappa_hat``) for ``alpha`` and the rate.

    Returns
    -------
    dict
        ``alpha`` (:class:`AlphaBound`), ``precision``, ``precision_rule`` (the rule that gave it), ``bound``,
        ``q``, ``alpha_lo``, ``kappa``, ``valid``, ``conditional`` and ``statement``.

    Raises
    ------
    ValueError
        An unknown convention, or no rule gives a precision at this ``(tau, eta)``.
    """
    check_convention(convention)
    k = cert.constants(convention=convention, finite_inputs=True)
    region = system.D if region is None else region
    q, V_scale, alpha_lo, kappa = int(cert.q), cert.V_scale, float(k.alpha_lo), float(k.kappa)
    P = np.asarray(cert.P, dtype=float)
    if convention == "sound" and q == 1:
        q, V_scale = 2, "lemma"
        alpha_lo, kappa = float(np.min(np.linalg.eigvalsh(P))) / 2.0, float(cert.kappa_hat)
    a = lemma6_alpha(system.sigmas, P, region, q, V_scale, convention)
    prec, prec_rule = _design_precision(cert, k, design, convention)
    b = lemma6_probability_for_inflation(inflation, prec, a.value, kappa, alpha_lo, q, N, design.tau)
    rname = region_name or ("D" if region is system.D else "the region")
    cond = conditional_note(system, region_name=rname, sup_region=True, exit_estimate=exit_estimate)
    if rname != "D" and enclosure_scope(system) != "global":
        cond = cond.replace(f"stay in {rname} (", f"stay in {rname} and in D (", 1)
    return {"alpha": a, "precision": prec, "precision_rule": prec_rule, "bound": b, "q": q, "alpha_lo": alpha_lo,
            "kappa": kappa, "valid": bool(getattr(cert, "valid", True)), "conditional": cond,
            "statement": guarantee_statement(spec, inflation, b.probability, "lemma6", N, design.tau, convention,
                                             labels=labels, condition=cond)}


def _row(quantity, published, computed, convention, note=""):
    return {"quantity": quantity, "published": published, "computed": computed, "convention": convention,
            "note": note}


def _case_inputs(case, convention):
    """(certificate, constants, eta, precision) for a case, from the core modules."""
    from stochabs_nb.studies import cases as _cases
    from stochabs_nb.analysis.design import design, noise_free_precision

    p = case.params
    cert = _cases.paper_certificate(case) if convention == "paper" else _cases.sound_certificate(case)
    k = cert.constants(convention=convention, finite_inputs=True)
    if case.name == "pendulum":
        cp = _cases.paper_certificate(case)
        d = design(case.system, cp, p["tau"], p["epsilon"], mu=p["mu"], theorem="beta", h_method="corollary1",
                   convention="paper", norm="2")
        eta, theorem = float(d.eta_max), "beta"
    else:
        eta, theorem = float(p["eta"]), "lyapunov"
    prec = noise_free_precision(cert, p["tau"], eta, theorem=theorem, convention=convention)
    return cert, k, eta, prec


def _lemma6_rows(case, convention):
    p, pub, s = case.params, case.published, case.system
    cert, k, eta, prec = _case_inputs(case, convention)
    P = np.asarray(cert.P, dtype=float)
    N, tau = int(p["horizon_steps"]), float(p["tau"])
    if case.name == "pendulum":
        region, rname, r = s.D, "D", float(p["inflation_lemma6"])
        pub_prec = pub["precision_lemma6"]
    else:
        region, rname, r = case.labels["Z"], "Z", float(p["inflation"])
        pub_prec = pub["precision_cor"]
    q, V_scale, alpha_lo, kappa = int(cert.q), cert.V_scale, float(k.alpha_lo), float(k.kappa)
    note_q = ""
    if convention == "sound" and q == 1:
        q, V_scale = 2, "lemma"
        alpha_lo, kappa = float(np.min(np.linalg.eigvalsh(P))) / 2.0, float(cert.kappa_hat)
        note_q = "q = 1 has no alpha (E7): q = 2 form V = 1/2 d^T P d of the same P, alpha_lo = lambda_min(P)/2; "
    method = "eigen" if (convention == "paper" and case.name == "dc-motor") else "vertex"
    a = lemma6_alpha(s.sigmas, P, region, q, V_scale, convention, method)
    rows = [_row(f"alpha (Thm lemma6, over {rname})", pub["alpha_lemma6"], a.value, convention,
                 note_q + a.note + ("; eigen bound lambda_max(sum sigma_i^T P sigma_i) max ||x||_2^2 (exact vertex "
                                    f"max {hessian_trace_sup(s.sigmas, P, region):.4g})" if method == "eigen" else ""))]
    horizon = f"{{0, {tau:g}, ..., {N * tau:g}}}"
    b = lemma6_probability_for_inflation(r, prec, a.value, kappa, alpha_lo, q, N, tau)
    if convention == "paper":
        printed = lemma6_probability_for_inflation(r, float(pub_prec), float(pub["alpha_lemma6"]), kappa, alpha_lo,
                                                   q, N, tau)
        rows.append(_row(f"P[phi^{r:g}] over {horizon} (Thm lemma6)", pub["prob_lemma6"], printed.probability,
                         convention, f"eq {printed.regime} with the printed alpha = {pub['alpha_lemma6']:g}, "
                         f"precision {pub_prec:g} (e = {printed.threshold:.4g}); the paper rounds up; "
                         + conditional_note(s, region_name=rname, sup_region=True)))
        rows.append(_row(f"P[phi^{r:g}] over {horizon} (Thm lemma6), computed alpha and precision", pub["prob_lemma6"],
                         b.probability, convention, f"eq {b.regime}, alpha = {a.value:.4g}, precision = {prec:.4g}; "
                         + conditional_note(s, region_name=rname, sup_region=True)))
    else:
        rows.append(_row(f"P[phi^{r:g}] over {horizon} (Thm lemma6)", pub["prob_lemma6"], b.probability, convention,
                         f"eq {b.regime}, own certificate (kappa_hat = {cert.kappa_hat:.4g}), alpha = {a.value:.4g}, "
                         f"precision = {prec:.4g} (eta = {eta:.4g}); "
                         + conditional_note(s, region_name=rname, sup_region=True)))
    rows.append(_row("smallest inflation for 70% (Thm lemma6)", r,
                     lemma6_min_inflation(0.7, prec, a.value, kappa, alpha_lo, q, N, tau), convention,
                     "inverse query, closed form"))
    return rows, prec


def _lemma2_rows(case, convention, prec):
    from stochabs_nb.studies import cases as _cases
    from stochabs_nb.analysis.design import design

    p, pub = case.params, case.published
    e, eps = float(p["inflation_lemma2"]), float(p["epsilon"])
    if convention == "paper":
        return [_row(f"P[<>W1^{e:g}] (Thm lemma2)", pub["prob_lemma2"], lemma2_probability(eps, e, 1, "paper"),
                     convention, f"1 - {eps:g}/{e:g}; eps from the paper's (unsound) design; "
                     + (conditional_note(case.system) or "unconditional"))]
    co = _cases.sound_certificate(case)
    d = design(case.system, co, p["tau"], eps, mu=p["mu"], theorem="beta")
    q = int(getattr(d, "q", co.q))
    cond = conditional_note(case.system)
    cond = f"; {cond}" if cond else ""
    if d.feasible:
        return [_row(f"P[<>W1^{e:g}] (Thm lemma2)", pub["prob_lemma2"], lemma2_probability(eps, e, q), convention,
                     f"1 - (eps/e)^{q} (Markov on E||.||^{q}), eps = {eps:g} certified soundly{cond}")]
    lb = float(d.eps_lower_bound)
    val = lemma2_probability(lb, e, q) if lb < e else 0.0
    return [_row(f"P[<>W1^{e:g}] (Thm lemma2)", pub["prob_lemma2"], val, convention,
                 f"eps = {eps:g} is not certified soundly (eps > {lb:.4g} needed); value of 1 - (eps/e)^{q} for "
                 f"eps -> {lb:.4g}, an upper limit of what Theorem lemma2 can give here{cond}")]


def _lemma5_rows(case, convention, prec):
    p, pub = case.params, case.published
    r = float(p["inflation"])
    try:
        bf = lemma5_bisimulation_function(case.system)
    except Exception as exc:  # noqa: BLE001 - keep the table printable without a solver
        return [_row("Thm lemma5", pub["prob_lemma5"], None, convention, f"SDP failed: {exc}")]
    eps = float(pub["precision_cor"]) if convention == "paper" else prec
    form = "1 - (sqrt(phi) + eps)/e as printed" if convention == "paper" else "1 - sqrt(phi)/(e - eps), maximal inequality"
    return [
        _row("sqrt(phi(x0, x0)) worst over D (Thm lemma5 SDP, U = {0})", None, bf.sqrt_phi_max, convention,
             f"quadratic phi by SDP ({bf.solver}, residuals ok: {bf.valid}); at x0 = {case.x0.tolist()}: "
             f"{bf.sqrt_phi_diag(case.x0):.4g}"),
        _row(f"P[phi^{r:g}] infinite horizon (Thm lemma5, U = {{0}})", pub["prob_lemma5"],
             lemma5_bound(bf.sqrt_phi_max, eps, r, convention), convention, f"{form}, eps = {eps:.4g}"),
    ]


def case_rows(case, convention: str = "sound") -> list[dict]:
    """Rows (quantity, published, computed, convention, note) of Theorems `lemma2`, `lemma5`, `lemma6` for a case.

    ``"paper"``: the printed certificate and constants (``cases.paper_certificate``, NOTES section 2).
    ``"sound"``: the toolkit's own certificate (``cases.sound_certificate``), the corrected Hessian
    factor and the ``q = 2`` form for ``alpha`` (NOTES E7), the delta-ISS reading of eq
    `bisim_cond200` / the dual-norm ``gamma_hat`` (E3) for the precision, the maximal-inequality
    form of eq `simultaneous`.  The same quantity names appear in both conventions (so the
    reproduction table can put them side by side).
    """
    check_convention(convention)
    if case.name not in ("pendulum", "dc-motor"):
        raise ValueError(f"no published guarantees for case {case.name!r}")
    try:
        rows, prec = _lemma6_rows(case, convention)
    except Exception as exc:  # noqa: BLE001 - e.g. no valid certificate in this convention
        return [_row("Thm lemma6", case.published.get("prob_lemma6"), None, convention, f"not available: {exc}")]
    if case.name == "pendulum":
        rows += _lemma2_rows(case, convention, prec)
    else:
        rows += _lemma5_rows(case, convention, prec)
    return rows
