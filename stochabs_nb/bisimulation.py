"""Quantisation design from the bisimulation theorems (module `bisimulation`; the function is `stochabs_nb.design`).

:func:`design` evaluates, for a sampling time ``tau``, a precision ``epsilon`` and an input
quantisation ``mu``,

* Theorem `main_theorem` (``theorem="lyapunov"``): eqs `bisim_cond1`, `bisim_cond` and the
  lower bound `lower_bound` on epsilon;
* Theorem `main_theorem2` (``theorem="beta"``): eq `bisim_cond2` and its lower bound
  ``epsilon - beta(epsilon^q, tau)^{1/q} > h^{1/q}``;
* with ``h = 0`` (a noise-free system) these are Corollaries `theorem1` (eqs `bisim_cond10`,
  `bisim_cond0`) and `theorem10` (eq `bisim_cond200`), see :func:`noise_free_precision`;
* Remark `remark5`: with a finite input set (``finite_inputs=True``: the concrete controller only
  uses ``U_q``, as in both case studies) the conditions use ``mu = 0``.

It returns the largest admissible ``eta``, which inequality binds, the epsilon lower bound, the state
and input counts and the memory the abstraction would take.  All K-infinity functions of the quadratic
certificate are linear, so every condition is solved in closed form (a call costs well under a
millisecond once the moment bound for ``tau`` is cached on the certificate).

Conventions: ``"paper"`` uses the formulas as printed (``h^{1/q}`` with ``h`` from the chosen
lemma, NOTES E2); ``"sound"`` uses ``sqrt(h)`` (h bounds the second moment, Jensen), the sound
constants of :meth:`Certificate.constants` and the comparison-lemma input term (NOTES E1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .bounds import moment_bound, default_method
from .certificates import Certificate, check_convention
from .grid import count_points, GRID_TOL, index_dtype
from .sets import FiniteSet
from .systems import System

__all__ = ["design", "Design", "Condition", "epsilon_lower_bound", "noise_free_precision", "THEOREMS",
           "abstraction_memory", "integration_error_allowance"]

THEOREMS = ("lyapunov", "beta")

#: the integration error ``||computed xibar(tau) - xibar(tau)||_inf`` that :func:`design` allows for with
#: ``successors="nearest"`` (the conditions then use ``eta/2 + allowance``), and that
#: :func:`stochabs_nb.abstraction.abstract` enforces (it refuses a build whose bound exceeds it), as fractions of eta
LINEAR_INTEGRATION_FRACTION = 1e-6
NONLINEAR_INTEGRATION_FRACTION = 0.05


def integration_error_allowance(system: System, eta: float) -> float:
    """Bound on the integration error of ``xibar(tau)`` that a design assumes and an abstraction must meet.

    Linear systems use the exact discretisation (only floating-point rounding, about 1e-15 of the state's size):
    ``LINEAR_INTEGRATION_FRACTION * eta``.  Nonlinear systems: ``NONLINEAR_INTEGRATION_FRACTION * eta``, met by the
    validated integration bound of :func:`stochabs_nb.abstraction.abstract`.
    """
    frac = LINEAR_INTEGRATION_FRACTION if system.is_linear else NONLINEAR_INTEGRATION_FRACTION
    return frac * float(eta)
_THEOREM_LABEL = {"lyapunov": "main_theorem", "beta": "main_theorem2"}


@dataclass(frozen=True)
class Condition:
    """One inequality ``lhs <= rhs`` of a theorem, evaluated at the chosen eta."""

    name: str
    text: str
    lhs: float
    rhs: float

    @property
    def holds(self) -> bool:
        return bool(self.lhs <= self.rhs * (1 + 1e-12) + 1e-15)

    @property
    def margin(self) -> float:
        return float(self.rhs - self.lhs)


@dataclass(frozen=True)
class Design:
    """Result of :func:`design`: which ``(epsilon, tau, eta, mu)`` are admissible and what they cost.

    Attributes
    ----------
    feasible : bool
        The chosen (or largest) eta satisfies every condition of the theorem.
    theorem : {"lyapunov", "beta"}
    theorem_label : str
        ``main_theorem`` or ``main_theorem2``.
    convention : {"sound", "paper"}
    tau, epsilon, mu : float
    mu_cond : float
        The mu used in the conditions (0 with finite inputs, Remark `remark5`).
    q : int
    h : float
        Moment bound ``h(sigma, tau)`` (second moment).
    h_method : str
    h_moment : float
        The term entering the conditions: ``h^{1/q}`` (paper) or ``sqrt(h)`` (sound).
    eps_lower_bound : float
        Infimum of the admissible epsilon at this tau (eta, mu -> 0); ``inf`` if none.
    eta_max : float
        Largest admissible eta (<= span(D)); ``0`` when none.
    eta : float
        The eta evaluated (given, else ``eta_max``).
    n_states, n_inputs : int
        ``|[D]_eta|`` and ``|U_q|`` (0 states when infeasible).
    memory_bytes : int
        Memory of the successor table ``n_states x n_inputs`` (int32/int64).
    conditions : tuple of Condition
    binding : str
        The condition that limits eta (or the one that fails).
    message : str
    constants : LyapunovConstants
    """

    feasible: bool
    theorem: str
    theorem_label: str
    convention: str
    tau: float
    epsilon: float
    mu: float
    mu_cond: float
    q: int
    h: float
    h_method: str
    h_moment: float
    eps_lower_bound: float
    eta_max: float
    eta: float
    n_states: int
    n_inputs: int
    memory_bytes: int
    conditions: tuple
    binding: str
    message: str
    constants: object = field(repr=False, default=None)
    notes: tuple = ()

    def table(self) -> list:
        """Rows ``(quantity, value)`` for display."""
        rows = [("theorem", f"{self.theorem_label} ({self.convention})"), ("tau", self.tau), ("epsilon", self.epsilon),
                ("mu (conditions)", self.mu_cond), (f"h ({self.h_method})", self.h), ("h term", self.h_moment),
                ("epsilon lower bound", self.eps_lower_bound), ("eta_max", self.eta_max), ("eta", self.eta),
                ("|X_q|", self.n_states), ("|U_q|", self.n_inputs), ("memory (bytes)", self.memory_bytes),
                ("binding", self.binding), ("feasible", self.feasible)]
        return rows


def abstraction_memory(n_states: int, n_inputs: int) -> int:
    """Bytes of the successor table of S_q (int32 while the state count fits, int64 beyond)."""
    return int(n_states) * int(n_inputs) * np.dtype(index_dtype(int(n_states))).itemsize


def _validate(system: System, tau, epsilon, mu, theorem, convention, eta):
    convention = check_convention(convention)
    if theorem not in THEOREMS:
        raise ValueError(f"theorem must be 'lyapunov' (Theorem main_theorem) or 'beta' (Theorem main_theorem2), got {theorem!r}.")
    tau = float(tau)
    if not np.isfinite(tau) or tau <= 0:
        raise ValueError(f"tau must be a positive sampling time, got {tau}.")
    epsilon = float(epsilon)
    if not np.isfinite(epsilon) or epsilon <= 0:
        raise ValueError(f"epsilon must be a positive precision, got {epsilon}.")
    mu = float(mu or 0.0)
    if mu < 0:
        raise ValueError(f"mu must be >= 0, got {mu}.")
    if not isinstance(system.U, FiniteSet) and mu > system.U.span * (1 + GRID_TOL):
        raise ValueError(f"mu={mu:g} exceeds span(U)={system.U.span:g}; the theorems need mu <= span(U).")
    if eta is not None:
        eta = float(eta)
        if not np.isfinite(eta) or eta <= 0:
            raise ValueError(f"eta must be a positive state quantisation, got {eta}.")
        if eta > system.D.span * (1 + GRID_TOL):
            raise ValueError(f"eta={eta:g} exceeds span(D)={system.D.span:g}; choose eta <= {system.D.span:g}.")
    return tau, epsilon, mu, convention, eta


def _h_term(h: float, q: int, convention: str) -> float:
    return h ** (1.0 / q) if convention == "paper" else math.sqrt(h)


def _n_inputs(system: System, mu: float) -> int:
    if isinstance(system.U, FiniteSet):
        return len(system.U)
    if mu <= 0:
        return 0
    return count_points(system.U, mu)


def _finite_inputs(system: System, mu: float):
    """``U_q`` when it is finite and known (FiniteSet U, or [U]_mu with mu > 0), else None."""
    if isinstance(system.U, FiniteSet):
        return system.U.points
    if mu and mu > 0:
        return system.input_grid(mu)
    return None


def _eps_lb(theorem, k, m, tau, q):
    if theorem == "lyapunov":
        return (k.gamma_hat * m / (k.alpha_lo * (1 - math.exp(-k.kappa * tau)))) ** (1.0 / q)
    c = (k.beta_coef * math.exp(-k.kappa * tau)) ** (1.0 / q)
    return m / (1 - c) if c < 1 else math.inf


def epsilon_lower_bound(system: System, cert: Certificate, tau: float, theorem: str = "lyapunov",
                        h_method: Optional[str] = None, convention: str = "sound",
                        finite_inputs: Optional[bool] = None, mu: float = 0.0, norm: str = "inf") -> float:
    """Infimum of the admissible precision at ``tau`` (eta, mu -> 0).

    Theorem `main_theorem`: eq `lower_bound`, ``(alpha_lo^{-1}(gamma_hat(h^{1/q}) / (1 - e^{-kappa tau})))^{1/q}``.
    Theorem `main_theorem2`: the solution of ``epsilon - beta(epsilon^q, tau)^{1/q} = h^{1/q}``, i.e.
    ``h^{1/q} / (1 - (beta_coef e^{-kappa tau})^{1/q})``; ``inf`` when ``beta_coef e^{-kappa tau} >= 1``
    (tau too small: needs ``tau > ln(beta_coef) / kappa``).  Sound convention: ``sqrt(h)`` in place of ``h^{1/q}``.
    """
    convention = check_convention(convention)
    cert.require_valid(convention)
    if finite_inputs is None:
        finite_inputs = isinstance(system.U, FiniteSet) or cert.finite_inputs_default
    k = cert.constants(convention, finite_inputs)
    inputs = _finite_inputs(system, mu) if finite_inputs else None
    hb = moment_bound(system, cert, tau, h_method or default_method(system, convention), convention, norm=norm,
                      inputs=inputs)
    return _eps_lb(theorem, k, _h_term(hb.value, cert.q, convention), float(tau), cert.q)


def design(system: System, cert: Certificate, tau: float, epsilon: float, mu: float = 0.0,
           theorem: str = "lyapunov", h_method: Optional[str] = None, convention: str = "sound",
           finite_inputs: Optional[bool] = None, eta: Optional[float] = None, *, norm: str = "inf",
           h: Optional[float] = None) -> Design:
    """Admissible quantisation for Theorem `main_theorem` or Theorem `main_theorem2`.

    Parameters
    ----------
    system : System
    cert : Certificate
        From :func:`stochabs_nb.certificates.certify` (the sound convention refuses a failing one).
    tau : float
        Sampling time (> 0).
    epsilon : float
        Wanted precision (> 0) of the epsilon-approximate bisimulation in the q-th moment metric.
    mu : float
        Input quantisation: ``U_q = [U]_mu`` (a FiniteSet U needs none).  Must satisfy ``mu <= span(U)``.
    theorem : {"lyapunov", "beta"}
        Theorem `main_theorem` (eqs `bisim_cond1`, `bisim_cond`) or Theorem `main_theorem2` (eq `bisim_cond2`).
    h_method : str, optional
        Moment-bound method (:func:`stochabs_nb.bounds.moment_bound`); default per convention.
    convention : {"sound", "paper"}
    finite_inputs : bool, optional
        Remark `remark5`: the concrete inputs are restricted to ``U_q`` and the conditions use ``mu = 0``.
        Default: True when ``U`` is a FiniteSet or the certificate was made for finite inputs.
    eta : float, optional
        Evaluate this eta (else the largest admissible one).
    norm : {"inf", "2"}
        Matrix norm of Corollary `corollary1` (paper pendulum: "2").
    h : float, optional
        Use this moment bound instead of computing one (e.g. noise-free: 0).

    Returns
    -------
    Design

    Raises
    ------
    ValueError
        epsilon <= 0, tau <= 0, mu < 0 or mu > span(U), eta <= 0 or eta > span(D), unknown theorem or
        convention; :class:`CertificateError` for a failing certificate in the sound convention.
    """
    tau, epsilon, mu, convention, eta_given = _validate(system, tau, epsilon, mu, theorem, convention, eta)
    cert.require_valid(convention)
    if finite_inputs is None:
        finite_inputs = isinstance(system.U, FiniteSet) or cert.finite_inputs_default
    q = cert.q
    k = cert.constants(convention, finite_inputs)
    mu_cond = 0.0 if finite_inputs else mu
    if not finite_inputs and mu <= 0 and not isinstance(system.U, FiniteSet):
        raise ValueError("With a continuous input set (finite_inputs=False) give mu > 0: U_q = [U]_mu.")
    n_inputs = _n_inputs(system, mu)
    inputs = _finite_inputs(system, mu) if finite_inputs else None
    if h is None:
        method = h_method or default_method(system, convention)
        hb = moment_bound(system, cert, tau, method, convention, norm=norm, inputs=inputs)
        hval, hnotes = hb.value, hb.notes
    else:
        method, hval, hnotes = "given", float(h), ()
    m = _h_term(hval, q, convention)
    a, A_, g, kap = k.alpha_lo, k.alpha_hi, k.gamma_hat, k.kappa
    ekt = math.exp(-kap * tau)
    eq = epsilon ** q
    spanD = system.D.span
    eps_lb = _eps_lb(theorem, k, m, tau, q)
    if theorem == "lyapunov":
        R = k.input_term(mu_cond, tau) if mu_cond > 0 else 0.0
        eta1 = epsilon * (a / A_) ** (1.0 / q)
        eta2 = (a * eq * (1 - ekt) - R) / g - m
        bounds = {"bisim_cond1": eta1, "bisim_cond": eta2}

        def conds(e):
            return (Condition("bisim_cond1", "alpha_hi(eta^q) <= alpha_lo(eps^q)", A_ * e ** q, a * eq),
                    Condition("bisim_cond", "e^{-kappa tau} alpha_lo(eps^q) + rho-term + gamma_hat(h^{1/q} + eta) "
                              "<= alpha_lo(eps^q)", ekt * a * eq + R + g * (m + e), a * eq))
    else:
        Gm = float(k.gamma(mu_cond, t=tau)) if mu_cond > 0 else 0.0
        lhs0 = (k.beta_coef * eq * ekt + Gm) ** (1.0 / q) + m
        bounds = {"bisim_cond2": epsilon - lhs0}

        def conds(e):
            return (Condition("bisim_cond2", "(beta(eps^q, tau) + gamma(mu))^{1/q} + h^{1/q} + eta <= eps",
                              lhs0 + e, epsilon),)
    binding = min(bounds, key=bounds.get)
    eta_max = min(bounds.values())
    notes = list(k.notes) + list(hnotes)
    if eta_max > spanD:
        notes.append(f"eta capped at span(D) = {spanD:g}")
        eta_max = spanD
        binding = "span(D)"
    eta_eval = eta_given if eta_given is not None else (eta_max if eta_max > 0 else None)
    label = _THEOREM_LABEL[theorem]
    if eta_eval is None:
        conditions = conds(0.0)
        feasible = False
        binding = next((c.name for c in conditions if not c.holds), binding)
        why = (f"epsilon = {epsilon:g} is below the lower bound {eps_lb:.4g} at tau = {tau:g}"
               if epsilon <= eps_lb else f"the input term for mu = {mu_cond:g} is too large")
        if theorem == "beta" and not math.isfinite(eps_lb):
            tmin = math.log(k.beta_coef) / kap
            why = (f"beta(eps^q, tau)^(1/q) >= eps for every eps at tau = {tau:g}: Theorem main_theorem2 needs "
                   f"tau > ln(beta_coef)/kappa = {tmin:.4g}")
        msg = (f"Theorem {label} ({convention}): no admissible eta: {why}. Increase epsilon or tau "
               f"(or use the other theorem).")
        n_states = 0
        eta_out = 0.0
    else:
        conditions = conds(eta_eval)
        feasible = all(c.holds for c in conditions)
        eta_out = eta_eval
        est = float(np.prod(system.D.bounding_box().widths / eta_eval + 1.0))
        if eta_eval > spanD * (1 + GRID_TOL):
            n_states = 0
        elif est > 1e15:
            n_states = int(est)  # far beyond any abstraction; the exact count is not worth computing
            notes.append(f"about {est:.3g} states: far too many to build")
        else:
            n_states = count_points(system.D, eta_eval)
        if feasible:
            msg = (f"Theorem {label} ({convention}): epsilon = {epsilon:g} admissible with eta <= {eta_max:.6g} "
                   f"({binding} binds); eta = {eta_eval:.6g} gives {n_states} states x {n_inputs} inputs, "
                   f"{abstraction_memory(n_states, n_inputs) / 2**20:.1f} MiB.")
        else:
            bad = [c.name for c in conditions if not c.holds]
            binding = bad[0]
            msg = (f"Theorem {label} ({convention}): eta = {eta_eval:g} violates {', '.join(bad)}; the largest "
                   f"admissible eta is {eta_max:.6g}" + (" (none: epsilon below the lower bound)" if eta_max <= 0 else "")
                   + ".")
    return Design(feasible=feasible, theorem=theorem, theorem_label=label, convention=convention, tau=tau,
                  epsilon=epsilon, mu=mu, mu_cond=mu_cond, q=q, h=hval, h_method=method, h_moment=m,
                  eps_lower_bound=eps_lb, eta_max=float(max(eta_max, 0.0)), eta=float(eta_out), n_states=int(n_states),
                  n_inputs=int(n_inputs), memory_bytes=abstraction_memory(n_states, n_inputs),
                  conditions=tuple(conditions), binding=binding, message=msg, constants=k, notes=tuple(notes))


def noise_free_precision(cert: Certificate, tau: float, eta: float, mu: float = 0.0, theorem: str = "beta",
                         convention: str = "sound", finite_inputs: Optional[bool] = None) -> float:
    """Smallest epsilon of the noise-free Corollaries for the quantisation ``(tau, eta, mu)``.

    ``theorem="beta"``: Corollary `theorem10`, eq `bisim_cond200`: ``beta(eps, tau) + gamma(mu) + eta <= eps``.
    ``theorem="lyapunov"``: Corollary `theorem1`, eqs `bisim_cond10`, `bisim_cond0`.

    These are the precisions the paper quotes for Theorems `lemma5`/`lemma6` (pendulum 0.005, DC motor
    0.08).  Paper convention: the certificate's beta and alphas used as they are, in first-moment
    form (the pendulum reuses ``beta = 3 r e^{-kappa s}`` of its q = 2 certificate).  Sound convention:
    the noise-free delta-ISS bound in the norm itself: ``||d(t)|| <= (beta_coef e^{-kappa t})^{1/q} ||d0||``
    (and ``alpha`` functions of ``||.||^q``).
    """
    convention = check_convention(convention)
    cert.require_valid(convention)
    k = cert.constants(convention, finite_inputs)
    q = 1 if convention == "paper" else cert.q
    ekt = math.exp(-k.kappa * tau)
    if theorem == "beta":
        G = float(k.gamma(mu, t=tau)) if mu > 0 else 0.0
        c = (k.beta_coef * ekt) ** (1.0 / q)
        return (eta + G ** (1.0 / q)) / (1 - c) if c < 1 else math.inf
    R = k.input_term(mu, tau) if mu > 0 else 0.0
    e1 = eta * (k.alpha_hi / k.alpha_lo) ** (1.0 / q)                        # bisim_cond10
    e2 = ((k.gamma_hat * eta + R) / (k.alpha_lo * (1 - ekt))) ** (1.0 / q)   # bisim_cond0
    return max(e1, e2)
