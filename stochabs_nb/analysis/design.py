"""Quantisation design from the bisimulation theorems (module `bisimulation`; the function is `stochabs_nb.design`).

:func:`design` evaluates, for a sampling time ``tau``, a precision ``epsilon`` and an input
quantisation ``mu``,

* Theorem 5.1 (`main_theorem`) (``theorem="lyapunov"``): Equation (5.3) (`bisim_cond1`), Equation (5.4) (`bisim_cond`)
  and the
  lower bound Equation (5.5) (`lower_bound`) on epsilon (in the sound convention for q = 1 only: for q = 2 its
  gamma_hat is a constant valid on D applied to a random point that is not confined to D, so the
  sound convention refuses it, see docs/sound_theorems.md);
* Theorem 5.3 (`main_theorem2`) (``theorem="beta"``): Equation (5.14) (`bisim_cond2`) and its lower bound
  ``epsilon - beta(epsilon^q, tau)^{1/q} > h^{1/q}``;
* the P-weighted L2 rule (``theorem="weighted"``, sound convention, finite inputs): the relation
  ``sqrt(E (xi - x_q)^T P (xi - x_q)) <= r`` kept invariant by the certificate's contraction
  (docs/sound_theorems.md);
* ``theorem="auto"``: every rule that applies, and the one with the largest eta (or, when none is
  feasible, the smallest epsilon lower bound);
* with ``h = 0`` (a noise-free system) Theorem 5.1 (`main_theorem`)/Theorem 5.3 (`main_theorem2`) are Corollary 5.2
  (`theorem1`) (Equation (5.12) (`bisim_cond10`), Equation (5.13) (`bisim_cond0`)) and Corollary 5.4 (`theorem10`)
  (Equation (5.19) (`bisim_cond200`)), see
  :func:`noise_free_precision`;
* Remark 5.6 (`remark5`): with a finite input set (``finite_inputs=True``: the concrete controller only
  uses ``U_q``, as in both case studies) the conditions use ``mu = 0``.  The default follows the
  input set (FiniteSet: finite; box: not), or the certificate's explicit choice.

It returns the largest admissible ``eta``, which inequality binds, the epsilon lower bound, the state
and input counts and the memory the abstraction would take.  All K-infinity functions of the quadratic
certificate are linear, so every condition is solved in closed form (a call costs a few milliseconds
once the moment bound for ``tau`` is cached on the certificate).

Conventions: ``"paper"`` uses the formulas as printed (``h^{1/q}`` with ``h`` from the chosen
lemma, eta in every condition); ``"sound"`` uses ``sqrt(h)`` (h bounds the second moment, Jensen), the
sound constants of :meth:`Certificate.constants`, the comparison-lemma input term, the exact covering
radius of ``[D]_eta`` for the initial states, and the transition radius ``eta_eff`` of the successor
mode: ``eta/2 + e_int`` for nearest successors, ``eta + 2 e_int`` for all successors within eta of
the computed flow (``e_int`` the integration error).  The proofs are in docs/sound_theorems.md.

The result classes :class:`Design` and :class:`Condition` are in :mod:`.design_result`, the covering radius
(:func:`covering_radius`, :func:`largest_eta_with_cover`) in :mod:`.covering`; both are re-exported here, so
``from stochabs_nb.analysis.design import Design`` (and the alias ``stochabs_nb.bisimulation``) keep working.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Optional

import numpy as np

from stochabs_nb.analysis.bounds import METHODS as _METHODS
from stochabs_nb.analysis.bounds import _check_cert_system
from stochabs_nb.analysis.covering import covering_radius, largest_eta_with_cover
from stochabs_nb.analysis.design_result import Condition, Design
from stochabs_nb.analysis.lyapunov import Certificate, _choice, _convention
from stochabs_nb.analysis.theorems import (
    RULES,
    THEOREMS,
    RuleContext,
    _sci,
    _check_input_grid,
    _lattice_count,
    check_rule,
    default_finite_inputs,
    epsilon_lower_bound,
    h_term,
    noise_free_precision,
    rule_lower_bound,
    weighted_constants,
)
from stochabs_nb.core import coerce
from stochabs_nb.core import memory as _memory
from stochabs_nb.core.paper import cite_if_label
from stochabs_nb.sets.grid import GRID_TOL, count_points, index_dtype
from stochabs_nb.sets.boxes import FiniteSet
from stochabs_nb.systems.system import System

__all__ = [
    "design",
    "Design",
    "Condition",
    "epsilon_lower_bound",
    "noise_free_precision",
    "THEOREMS",
    "SUCCESSORS",
    "abstraction_memory",
    "integration_error_allowance",
    "covering_radius",
    "largest_eta_with_cover",
    "weighted_constants",
]

#: successor modes of the abstraction (:func:`stochabs_nb.abstraction.abstract`)
SUCCESSORS = ("nearest", "all")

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

    Parameters
    ----------
    system : System
        The system (only its linearity is read).
    eta : float
        State quantisation (>= 0).

    Returns
    -------
    float
        The allowed bound on ``||computed xibar(tau) - xibar(tau)||_inf``.

    Raises
    ------
    InputError
        ``system`` is not a System, or ``eta`` is not a number >= 0.

    References
    ----------
    Not from the paper: the transition relation of Equation (5.1) (``T2``) uses the exact flow ``xibar(tau)``; the
    toolkit computes it (exactly up to rounding for linear systems, by validated integration otherwise) and allows
    for the difference in the transition radius (docs/integration_error.md, docs/sound_theorems.md).
    """
    if not isinstance(system, System):
        raise coerce.InputError(f"system must be a LinearSystem or NonlinearSystem, got {type(system).__name__}.")
    frac = LINEAR_INTEGRATION_FRACTION if system.is_linear else NONLINEAR_INTEGRATION_FRACTION
    return frac * coerce.real("eta", eta, nonnegative=True, hint="eta is the state quantisation (> 0).")


_THEOREM_LABEL = {"lyapunov": "main_theorem", "beta": "main_theorem2", "weighted": "weighted_L2"}
_RULE_NAME = {
    "lyapunov": "Theorem 5.1 (main_theorem)",
    "beta": "Theorem 5.3 (main_theorem2)",
    "weighted": "the P-weighted L2 rule",
}


def abstraction_memory(n_states: int, n_inputs: int) -> int:
    """Bytes of the successor table of S_q (int32 while the state count fits, int64 beyond).

    Parameters
    ----------
    n_states, n_inputs : int
        ``|X_q|`` and ``|U_q|``.

    Returns
    -------
    int
        Bytes.

    Raises
    ------
    InputError
        ``n_states`` or ``n_inputs`` is not an integer >= 0.

    References
    ----------
    Not from the paper: the memory of the toolkit's successor table of ``S_q`` (Equation (5.1) (``T2``)), one index
    per (state, input) pair.
    """
    n_states = coerce.integer("n_states", n_states, low=0, hint="n_states is |X_q|, a count.")
    n_inputs = coerce.integer("n_inputs", n_inputs, low=0, hint="n_inputs is |U_q|, a count.")
    return n_states * n_inputs * np.dtype(index_dtype(n_states)).itemsize


# ------------------------------------------------------------------------------------------------ helpers
def _validate(system: System, tau, epsilon, mu, theorem, convention, eta):
    convention = _convention(convention)
    if not isinstance(theorem, str) or theorem not in THEOREMS:
        raise coerce.InputError(
            f"theorem must be 'lyapunov' (Theorem 5.1 (main_theorem)), 'beta' (Theorem 5.3 (main_theorem2)), "
            f"'weighted' (the P-weighted L2 rule, sound convention) or 'auto', got {theorem!r}."
        )
    tau = coerce.real("tau", tau, positive=True, hint="tau is the sampling time (> 0), e.g. 0.1.")
    epsilon = coerce.real("epsilon", epsilon, positive=True, hint="epsilon is the wanted precision (> 0).")
    mu = coerce.real("mu", 0.0 if mu is None else mu, nonnegative=True, hint="mu is the input quantisation (>= 0).")
    if not isinstance(system.U, FiniteSet) and mu > system.U.span * (1 + GRID_TOL):
        raise ValueError(f"mu={mu:g} exceeds span(U)={system.U.span:g}; the theorems need mu <= span(U).")
    if eta is not None:
        eta = coerce.real("eta", eta, positive=True, hint="eta is the state quantisation (> 0).")
        if eta > system.D.span * (1 + GRID_TOL):
            raise ValueError(f"eta={eta:g} exceeds span(D)={system.D.span:g}; choose eta <= {system.D.span:g}.")
    return tau, epsilon, mu, convention, eta


def _n_inputs(system: System, mu: float) -> int:
    if isinstance(system.U, FiniteSet):
        return len(system.U)
    if mu <= 0:
        return 0
    if _lattice_count(system.U, mu, pad=1) > 10**15:  # far beyond any abstraction: the exact count is not needed
        return _lattice_count(system.U, mu)
    return count_points(system.U, mu)


def _n_states(system: System, eta: float) -> tuple[int, bool]:
    """``(|[D]_eta|, exact)``: exact while the count is moderate, else the (huge) count of the bounding box."""
    est = _lattice_count(system.D.bounding_box(), eta, pad=1)
    if est > 10**15:
        return _lattice_count(system.D.bounding_box(), eta), False
    return count_points(system.D, eta), True


def _count_text(k: int) -> str:
    return str(k) if k < 10**15 else f"about {_sci(k)}"


def _mib(nbytes: int) -> str:
    return f"{nbytes / 2**20:.1f} MiB" if nbytes < 10**300 else f"about {_sci(nbytes)} B"


def _enclosure_scope(system: System) -> str:
    return str(getattr(system, "enclosure_scope", "global" if system.is_linear else "D"))


def _fmt_inputs(pts) -> str:
    pts = np.asarray(pts, dtype=float)
    if pts.shape[1] == 1:
        vals = [f"{v:g}" for v in pts[:, 0]]
    else:
        vals = ["(" + ", ".join(f"{v:g}" for v in p) + ")" for p in pts]
    if len(vals) > 7:
        vals = vals[:3] + ["..."] + vals[-2:]
    return "{" + ", ".join(vals) + "}"


def _inputs_covered(system: System, finite_inputs: bool, mu: float) -> str:
    if isinstance(system.U, FiniteSet):
        return f"for every input in the finite set U = {_fmt_inputs(system.U.points)}"
    if finite_inputs:
        if mu > 0:
            return (
                f"for inputs in U_q = [U]_{mu:g} = {_fmt_inputs(system.input_grid(mu))} only "
                "(Remark 5.6 (remark5): the controller uses only U_q)"
            )
        return "for inputs in U_q only (Remark 5.6 (remark5): the controller uses only U_q)"
    return f"for every input in U (input quantisation mu = {mu:g} in the conditions)"


def _scope_text(system: System) -> str:
    if _enclosure_scope(system) == "D":
        return " The claim holds for paths that stay in D (the Jacobian enclosure is valid on D only)."
    return ""


# ------------------------------------------------------------------------------------------------ public API
def design(
    system: System,
    cert: Certificate,
    tau: float,
    epsilon: float,
    mu: float = 0.0,
    theorem: str = "lyapunov",
    h_method: Optional[str] = None,
    convention: str = "sound",
    finite_inputs: Optional[bool] = None,
    eta: Optional[float] = None,
    *,
    norm: str = "inf",
    h: Optional[float] = None,
    successors: str = "nearest",
    integration_error: Optional[float] = None,
    memory_budget=None,
) -> Design:
    """Admissible quantisation for Theorem 5.1 (`main_theorem`), Theorem 5.3 (`main_theorem2`) or the P-weighted L2
    rule.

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
    theorem : {"lyapunov", "beta", "weighted", "auto"}
        Theorem 5.1 (`main_theorem`) (Equation (5.3) (`bisim_cond1`), Equation (5.4) (`bisim_cond`); sound convention: q
        = 1 only), Theorem 5.3 (`main_theorem2`) (Equation (5.14) (`bisim_cond2`)), the P-weighted L2 rule (sound,
        finite inputs; docs/sound_theorems.md),
        or ``"auto"``: every rule that applies, returning the one with the largest eta (when none is feasible:
        the smallest epsilon lower bound); ``binding`` and ``message`` name it.
    h_method : str, optional
        Moment-bound method (:func:`stochabs_nb.bounds.moment_bound`); default per convention.
    convention : {"sound", "paper"}
    finite_inputs : bool, optional
        Remark 5.6 (`remark5`): the concrete inputs are restricted to ``U_q`` and the conditions use ``mu = 0``.
        Default: what the input set is (True for a FiniteSet U, False for a box), unless the certificate was
        made with an explicit ``finite_inputs=True`` (the case studies).  The message says which inputs the
        claim covers.
    eta : float, optional
        Evaluate this eta (else the largest admissible one).
    norm : {"inf", "2"}
        Matrix norm of Corollary 3.10 (`corollary1`) (paper pendulum: "2").
    h : float, optional
        Use this moment bound instead of computing one (e.g. noise-free: 0).
    successors : {"nearest", "all"}
        The abstraction's successor mode (sound convention): the nearest grid point of the computed
        ``xibar(tau)`` (transition radius ``eta/2 + e_int``), or every grid point within eta of it
        (``eta + 2 e_int``).  The paper convention uses eta as printed.
    integration_error : float, optional
        Bound ``e_int`` on ``||computed xibar(tau) - xibar(tau)||_inf``; default
        :func:`integration_error_allowance` (the bound :func:`stochabs_nb.abstraction.abstract` enforces).
    memory_budget : int, optional
        Bytes the input grid ``U_q = [U]_mu`` may take (capped at the available memory; default half of it): a
        finer mu is refused (:class:`~stochabs_nb.core.memory.MemoryBudgetError`) before the grid is built.

    Returns
    -------
    Design
        The largest admissible eta, the binding condition, the counts and what the claim covers.

    Raises
    ------
    InputError
        ``epsilon``, ``tau`` or ``eta`` not a positive number, ``mu`` negative; an unknown theorem, convention, norm,
        ``h_method`` or successor mode; ``integration_error`` or ``h`` negative; ``finite_inputs`` not a boolean;
        ``system`` or ``cert`` of the wrong type, or ``cert`` made for another system (its fingerprint differs).
    ValueError
        ``mu > span(U)`` or ``eta > span(D)``; continuous inputs (``finite_inputs=False``) with ``mu = 0``; a rule
        that does not apply (q = 2 with Theorem 5.1 in the sound convention, the weighted rule with continuous
        inputs or in the paper convention; the message says which rule applies); a moment-bound method that does
        not apply to the system (:func:`~stochabs_nb.analysis.bounds.moment_bound`).
    CertificateError
        A failing certificate in the sound convention.
    MemoryBudgetError
        The input grid ``U_q = [U]_mu`` does not fit ``memory_budget`` (counted before it is built).
    NumericalRangeError
        Valid but extreme numbers whose conditions overflow in floating point (never an infinite or clipped
        result); with ``theorem="auto"``, when no rule can be evaluated.

    References
    ----------
    Theorem 5.1 (``main_theorem``) (Equation (5.3) (``bisim_cond1``), Equation (5.4) (``bisim_cond``), lower bound
    Equation (5.5) (``lower_bound``)) and Theorem 5.3 (``main_theorem2``) (Equation (5.14) (``bisim_cond2``)) for
    the abstraction of Equation (5.1) (``T2``), with finite inputs as in Remark 5.6 (``remark5``) and ``h`` of
    Equation (3.10) (``mismatch1``).  The sound convention departs as errata E1, E2, E3 (docs/errata.md) say and
    uses the transition radius of the successor mode and the exact covering radius (docs/sound_theorems.md); the
    P-weighted rule is not from the paper.
    """
    _check_cert_system(system, cert)
    tau, epsilon, mu, convention, eta_given = _validate(system, tau, epsilon, mu, theorem, convention, eta)
    if not isinstance(successors, str) or successors not in SUCCESSORS:
        raise coerce.InputError(
            f"successors must be 'nearest' (the abstraction's default) or 'all', got {successors!r}."
        )
    integration_error = coerce.real(
        "integration_error",
        integration_error,
        nonnegative=True,
        allow_none=True,
        hint="integration_error bounds ||computed xibar(tau) - xibar(tau)||_inf (>= 0), or None for the default.",
    )
    h = coerce.real(
        "h",
        h,
        nonnegative=True,
        allow_none=True,
        hint="h bounds the second moment E||xi - xibar||^2 (>= 0, finite; 0 for a noise-free system), or None.",
    )
    finite_inputs = None if finite_inputs is None else coerce.boolean("finite_inputs", finite_inputs)
    norm = _choice("norm", norm, ("inf", "2"))
    if h_method is not None:
        h_method = _choice("h_method", h_method, ("auto",) + _METHODS)
        h_method = None if h_method == "auto" else h_method
    budget = _memory.budget(memory_budget)
    cert.require_valid(convention)
    finite_inputs = default_finite_inputs(system, cert, finite_inputs)
    if not finite_inputs and mu <= 0 and not isinstance(system.U, FiniteSet):
        raise ValueError(
            "With a continuous input set (finite_inputs=False) give mu > 0: U_q = [U]_mu "
            "(or finite_inputs=True if the controller only uses U_q, Remark 5.6 (remark5))."
        )
    if finite_inputs:
        _check_input_grid(system, mu, budget)  # counted and refused before [U]_mu is built
    args = (epsilon, eta_given, successors, integration_error)
    if theorem != "auto":
        ctx = RuleContext(system, cert, tau, mu, convention, finite_inputs, h_method, norm, h, budget)
        check_rule(theorem, ctx)
        return _design_checked(theorem, ctx, *args)
    ctx = RuleContext(system, cert, tau, mu, convention, finite_inputs, h_method, norm, h, budget)
    results, skipped, out_of_range = [], [], False
    for r in RULES:
        try:
            check_rule(r, ctx)
        except ValueError as exc:
            skipped.append((r, str(exc)))
            continue
        try:
            results.append(_design_checked(r, ctx, *args))
        except coerce.NumericalRangeError as exc:  # one rule out of floating-point range does not sink the others
            skipped.append((r, str(exc)))
            out_of_range = True
    if not results and out_of_range:
        raise coerce.NumericalRangeError(
            "No rule can be evaluated in floating point for these values: " + "; ".join(m for _, m in skipped)
        )
    if not results:  # pragma: no cover - beta applies in every convention
        raise ValueError("No rule applies: " + "; ".join(m for _, m in skipped))
    feas = [d for d in results if d.feasible]
    if feas:
        best = max(feas, key=lambda d: (d.eta_max, -d.eps_lower_bound))
        why = "the largest eta"
    else:
        best = min(results, key=lambda d: (d.eps_lower_bound, -d.eta_max))
        why = "the smallest epsilon lower bound (none is feasible)"

    def _rule(d) -> str:
        if not math.isfinite(d.eps_lower_bound):
            return f"{_RULE_NAME[d.theorem]}: no epsilon works at this tau"
        eta = f"eta_max {d.eta_max:.4g}" if d.feasible else "no admissible eta"
        return f"{_RULE_NAME[d.theorem]}: eps > {d.eps_lower_bound:.4g}, {eta}"

    summary = ", ".join(_rule(d) for d in results)
    msg = (
        f"auto: {_RULE_NAME[best.theorem]} ({best.theorem!r}) gives {why} of the rules that apply "
        f"[{summary}]"
        + (f"; not applicable: {', '.join(r for r, _ in skipped)}" if skipped else "")
        + ". "
        + best.message
    )
    cands = tuple((d.theorem, d.eps_lower_bound, d.eta_max, d.feasible) for d in results) + tuple(skipped)
    return dataclasses.replace(best, binding=f"{best.theorem}: {best.binding}", message=msg, candidates=cands)


def _design_checked(rule: str, ctx: RuleContext, epsilon, eta_given, successors, integration_error) -> Design:
    """:func:`_design_rule` with floating-point range errors turned into a refusal that names the parameters.

    An overflow never becomes an infinite or NaN eta: the design is refused (a ValueError), not clipped.
    """
    where = f"tau={ctx.tau:g}, epsilon={epsilon:g}, mu={ctx.mu:g}" + (
        f", eta={eta_given:g}" if eta_given is not None else ""
    )
    hint = f"use less extreme values of tau, epsilon, mu or eta ({where})"
    with coerce.numeric(f"the conditions of {_RULE_NAME[rule]} at {where}", hint):
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            d = _design_rule(rule, ctx, epsilon, eta_given, successors, integration_error)
    finite = {"eta_max": d.eta_max, "eta": d.eta, "h": d.h, "h_moment": d.h_moment}
    bad = {k: v for k, v in finite.items() if not math.isfinite(v)}
    if bad or math.isnan(d.eps_lower_bound):
        raise coerce.NumericalRangeError(
            f"the conditions of {_RULE_NAME[rule]} at {where} give "
            + ", ".join(f"{k} = {v}" for k, v in {**bad, "eps_lower_bound": d.eps_lower_bound}.items())
            + f": they overflow in floating point; {hint}."
        )
    return d


def _design_rule(rule: str, ctx: RuleContext, epsilon: float, eta_given, successors: str, integration_error) -> Design:
    system, cert, k, q, tau, convention = ctx.system, ctx.cert, ctx.k, ctx.q, ctx.tau, ctx.convention
    sound = convention == "sound"
    mu, mu_cond = ctx.mu, ctx.mu_cond
    n_inputs = _n_inputs(system, mu)
    hval, method = ctx.hval, ctx.method
    notes = list(k.notes) + list(ctx.hnotes)
    hP = None
    spanD = system.D.span
    eq = epsilon**q
    eps_lb = rule_lower_bound(rule, ctx)

    # transition radius eta_eff(eta) and initial radius cover(eta)
    frac = integration_error_allowance(system, 1.0)
    if not sound:

        def e_int(e):
            return 0.0

        def eta_eff(e):
            return e

        def cover(e):
            return e

        def solve_T(T):
            return T
    else:

        def e_int(e):
            return float(integration_error) if integration_error is not None else frac * e

        if successors == "nearest":

            def eta_eff(e):
                return 0.5 * e + e_int(e)

            def solve_T(T):
                return 2.0 * (T - integration_error) if integration_error is not None else T / (0.5 + frac)
        else:

            def eta_eff(e):
                return e * (1 + GRID_TOL) + 2.0 * e_int(e)

            def solve_T(T):
                if integration_error is not None:
                    return (T - 2.0 * integration_error) / (1 + GRID_TOL)
                return T / (1 + GRID_TOL + 2 * frac)

        def cover(e):
            return covering_radius(system.D, min(e, spanD)) if e > 0 else 0.0

    m = h_term(hval, q, convention)
    if rule == "lyapunov":
        a, A_, g, kap = k.alpha_lo, k.alpha_hi, k.gamma_hat, k.kappa
        ekt = math.exp(-kap * tau)
        R = k.input_term(mu_cond, tau) if mu_cond > 0 else 0.0
        init_name, step_name = "bisim_cond1", "bisim_cond"
        C = epsilon * (a / A_) ** (1.0 / q)  # cover <= C
        T = (a * eq * (1 - ekt) - R) / g - m  # eta_eff <= T
        rv = "cover" if sound else "eta"

        def conds(e):
            return (
                Condition(init_name, f"alpha_hi({rv}^q) <= alpha_lo(eps^q)", A_ * cover(e) ** q, a * eq),
                Condition(
                    step_name,
                    "e^{-kappa tau} alpha_lo(eps^q) + rho-term + gamma_hat(h^{1/q} + "
                    + ("eta_eff" if sound else "eta")
                    + ") <= alpha_lo(eps^q)",
                    ekt * a * eq + R + g * (m + eta_eff(e)),
                    a * eq,
                ),
            )
    elif rule == "beta":
        Gm = float(k.gamma(mu_cond, t=tau)) if mu_cond > 0 else 0.0
        lhs0 = (k.beta_coef * eq * math.exp(-k.kappa * tau) + Gm) ** (1.0 / q) + m
        init_name, step_name = "bisim_cond2_init", "bisim_cond2"
        C = epsilon if sound else math.inf
        T = epsilon - lhs0

        def conds(e):
            c = (
                Condition(
                    step_name,
                    "(beta(eps^q, tau) + gamma(mu))^{1/q} + h^{1/q} + " + ("eta_eff" if sound else "eta") + " <= eps",
                    lhs0 + eta_eff(e),
                    epsilon,
                ),
            )
            if sound:
                c = (Condition(init_name, "cover <= eps", cover(e), epsilon),) + c
            return c
    else:  # weighted
        hP, _, hPnotes = ctx.h_P()
        notes += [n for n in hPnotes if n not in notes]
        wc = weighted_constants(cert)
        sv, cinf = math.sqrt(wc["vmax"]), wc["c_inf"]
        ek = math.exp(-cert.kappa_hat * tau / 2.0)
        r = epsilon / cinf
        m = math.sqrt(hP)
        init_name, step_name = "weighted_init", "weighted_step"
        C = r / sv
        T = (r * (1 - ek) - m) / sv

        def conds(e):
            return (
                Condition(init_name, "sqrt(vmax) cover <= r = eps / c_inf", sv * cover(e), r),
                Condition(
                    step_name,
                    "e^{-kappa_hat tau/2} r + sqrt(h_P) + sqrt(vmax) eta_eff <= r",
                    ek * r + m + sv * eta_eff(e),
                    r,
                ),
            )

    # largest eta
    if not sound:
        bounds = {init_name: C, step_name: solve_T(T)} if rule == "lyapunov" else {step_name: solve_T(T)}
        bad = [k for k, v in bounds.items() if math.isnan(v)]
        if bad:  # min() would silently skip a NaN bound and state the other one as the largest eta
            raise coerce.NumericalRangeError(
                f"the eta bound of condition {bad[0]} is NaN for these values (tau={tau:g}, epsilon={epsilon:g}); "
                "use less extreme parameters."
            )
        binding = min(bounds, key=bounds.get)
        eta_max = min(bounds.values())
        if eta_max > spanD:
            notes.append(f"eta capped at span(D) = {spanD:g}")
            eta_max, binding = spanD, "span(D)"
    else:
        eta_T = solve_T(T) if T > 0 else 0.0
        eta_hi = min(eta_T, spanD)
        eta_max = largest_eta_with_cover(system.D, C, eta_hi) if eta_hi > 0 else 0.0
        if eta_max <= 0:
            binding = step_name if eta_T <= 0 else init_name
        elif eta_max >= eta_hi * (1 - 1e-12):
            binding = step_name if eta_T <= spanD else "span(D)"
            if eta_T > spanD:
                notes.append(f"eta capped at span(D) = {spanD:g}")
        else:
            binding = init_name

    eta_eval = eta_given if eta_given is not None else (eta_max if eta_max > 0 else None)
    label = _THEOREM_LABEL[rule]
    name = _RULE_NAME[rule]
    covered = _inputs_covered(system, ctx.finite_inputs, mu)
    scope = _enclosure_scope(system)
    rigorous = bool(getattr(cert, "rigorous_enclosure", True))
    provenance = getattr(system, "provenance", {}) or {}
    estimated = sorted(k for k, v in provenance.items() if v == "estimate")
    if eta_eval is None:
        conditions = conds(0.0)
        feasible = False
        binding = next((c.name for c in conditions if not c.holds), binding)
        why = (
            f"epsilon = {epsilon:g} is below the lower bound {eps_lb:.4g} at tau = {tau:g}"
            if epsilon <= eps_lb
            else f"the input term for mu = {mu_cond:g} is too large"
        )
        if rule == "beta" and not math.isfinite(eps_lb):
            tmin = math.log(k.beta_coef) / k.kappa
            why = (
                f"beta(eps^q, tau)^(1/q) >= eps for every eps at tau = {tau:g}: Theorem 5.3 (main_theorem2) needs "
                f"tau > ln(beta_coef)/kappa = {tmin:.4g}"
            )
            if tau > tmin:  # the factor beta_coef e^{-kappa tau} rounds to 1 (tau far too small for floating point)
                why += (
                    f", and at tau = {tau:g} the contraction factor beta_coef e^(-kappa tau) rounds to 1 in floating "
                    "point: tau is too small to contract"
                )
        msg = (
            f"{cite_if_label(label) if rule != 'weighted' else name} ({convention}): no admissible eta: {why}. "
            "Increase epsilon or tau (or use another rule" + (", e.g. theorem='auto'" if sound else "") + ")."
        )
        n_states = 0
        eta_out = 0.0
        ee, cv, ei = 0.0, 0.0, 0.0
    else:
        conditions = conds(eta_eval)
        feasible = all(c.holds for c in conditions)
        eta_out = eta_eval
        ee, cv, ei = eta_eff(eta_eval), cover(eta_eval), e_int(eta_eval)
        if eta_eval > spanD * (1 + GRID_TOL):
            n_states = 0
        else:
            n_states, exact = _n_states(system, eta_eval)
            if not exact:  # far beyond any abstraction; the exact count is not worth computing
                notes.append(f"about {_sci(n_states)} states: far too many to build")
        head = f"{cite_if_label(label) if rule != 'weighted' else name} ({convention})"
        if feasible:
            msg = (
                f"{head}: epsilon = {epsilon:g} admissible with eta <= {eta_max:.6g} "
                f"({cite_if_label(binding)} binds); eta = {eta_eval:.6g} gives {_count_text(n_states)} states x "
                f"{_count_text(n_inputs)} inputs, {_mib(abstraction_memory(n_states, n_inputs))}."
            )
        else:
            bad = [c.name for c in conditions if not c.holds]
            binding = bad[0]
            msg = (
                f"{head}: eta = {eta_eval:g} violates {', '.join(cite_if_label(b) for b in bad)}; the largest "
                f"admissible eta is {eta_max:.6g}"
                + (" (none: epsilon below the lower bound)" if eta_max <= 0 else "")
                + "."
            )
    if sound and eta_eval is not None:
        msg += (
            f" Successors: {successors} (transition radius eta_eff = {ee:.4g}, integration error {ei:.3g}"
            f"{' given' if integration_error is not None else ' allowed'}; initial covering radius {cv:.4g})."
        )
        if integration_error is None and not system.is_linear:
            notes.append(
                "the integration error allowance is enforced by abstract() (it refuses a build whose "
                "validated bound exceeds it)"
            )
    msg += f" The claim holds {covered}."
    msg += _scope_text(system)
    if rule == "weighted":
        msg += (
            " Metric: sqrt(E (xi - x_q)^T P (xi - x_q)) <= eps / c_inf, hence (E ||xi - x_q||_inf^2)^(1/2) "
            "<= eps (and the first moment)."
        )
    if method == "given":
        msg += " It rests on the given h."
    certified = bool(sound and feasible and rigorous and not estimated)
    if sound and not rigorous:
        msg = (
            "Estimate (not certified): "
            + msg
            + (
                " The Jacobian enclosure is not rigorous (sampled): the "
                "certificate, and so this design, is an estimate."
            )
        )
    elif sound and estimated:
        msg = (
            "Estimate (not certified): "
            + msg
            + (
                f" {', '.join(estimated)} of the system "
                f"{'is an estimate' if len(estimated) == 1 else 'are estimates'} "
                "(the drift could not be enclosed; docs/enclosures.md)."
            )
        )
    return Design(
        feasible=feasible,
        theorem=rule,
        theorem_label=label,
        convention=convention,
        tau=tau,
        epsilon=epsilon,
        mu=mu,
        mu_cond=mu_cond,
        q=q,
        h=hval,
        h_method=method,
        h_moment=m,
        eps_lower_bound=eps_lb,
        eta_max=float(max(eta_max, 0.0)),
        eta=float(eta_out),
        n_states=int(n_states),
        n_inputs=int(n_inputs),
        memory_bytes=abstraction_memory(n_states, n_inputs),
        conditions=tuple(conditions),
        binding=binding,
        message=msg,
        constants=k,
        notes=tuple(notes),
        successors=successors,
        integration_error=float(ei),
        eta_eff=float(ee),
        cover=float(cv),
        certified=certified,
        inputs_covered=covered,
        scope=scope,
        h_P=None if hP is None else float(hP),
    )
