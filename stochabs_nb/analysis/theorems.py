"""The formulas and applicability conditions of the bisimulation theorems (eq numbers of the paper).

What :func:`stochabs_nb.analysis.design.design` searches over, and what
:func:`stochabs_nb.analysis.certificates.certify` (``optimize="epsilon"``) scores candidate ``P`` by:

* :func:`epsilon_lower_bound` -- the infimum of the admissible precision at ``tau`` of Theorem 5.1 (`main_theorem`)
  (Equation (5.5) (`lower_bound`)), Theorem 5.3 (`main_theorem2`) and the P-weighted L2 rule;
* :func:`noise_free_precision` -- the noise-free Corollary 5.2 (`theorem1`) / Corollary 5.4 (`theorem10`) (and the
  weighted rule
  with ``h = 0``);
* :func:`weighted_constants` -- the norm-equivalence constants of the P-weighted L2 rule;
* :class:`RuleContext`, :func:`check_rule`, :func:`rule_lower_bound` -- what every rule shares for one call
  (constants, inputs, the moment bound ``h``), which rules the sound convention refuses, and each rule's bound.

Layer: analysis (imports :mod:`.lyapunov`, :mod:`.bounds`, systems, sets and core).
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import Optional

import numpy as np

from stochabs_nb.analysis.bounds import METHODS as _METHODS
from stochabs_nb.analysis.bounds import _check_cert_system, default_method, moment_bound
from stochabs_nb.analysis.lyapunov import Certificate, _choice, _convention, vertex_max_quadratic
from stochabs_nb.core import coerce
from stochabs_nb.core import memory as _memory
from stochabs_nb.sets.boxes import FiniteSet
from stochabs_nb.systems.system import System

__all__ = ["THEOREMS", "RULES", "epsilon_lower_bound", "noise_free_precision", "weighted_constants"]

#: the theorem choices of :func:`design` (``"auto"`` picks among the others)
THEOREMS = ("lyapunov", "beta", "weighted", "auto")
#: the rules ``"auto"`` evaluates
RULES = ("lyapunov", "beta", "weighted")


def h_term(h: float, q: int, convention: str) -> float:
    return h ** (1.0 / q) if convention == "paper" else math.sqrt(h)


# ------------------------------------------------------------------------------------------------ counting
def _boxes_of(S):
    return tuple(getattr(S, "boxes", (S,)))


def _lattice_count(S, step: float, pad: int = 0) -> int:
    """``|[S]_step|`` in exact integer arithmetic, never allocating (members of a union summed: an upper bound).

    Each axis counts ``floor(hi/step) - ceil(lo/step) + 1 + 2 pad`` points from the exact rationals of the floats, so a
    spacing of 1e-320 gives a (huge) Python int instead of an OverflowError; ``pad`` widens each axis (an
    over-estimate for a refusal that must not under-count the tolerance of the grid).
    """
    if isinstance(S, FiniteSet):
        return len(S)
    st = Fraction(float(step))
    total = 0
    for b in _boxes_of(S):
        c = 1
        for lo, hi in zip(np.asarray(b.lo, float), np.asarray(b.hi, float)):
            a = -((-Fraction(float(lo))) // st)  # ceil
            z = Fraction(float(hi)) // st
            c *= max(int(z - a + 1) + 2 * pad, 0)
        total += c
    return total


def _approx(k: int) -> float:
    """A (possibly astronomically large) int as a float for comparisons (``1e308`` stands for anything above)."""
    return float(k) if k < 10**308 else 1e308


def _sci(k) -> str:
    """A (possibly astronomically large) count in three significant digits (``"2e+320"``), never overflowing."""
    from decimal import Decimal

    return format(Decimal(int(k)), ".3g")


def _check_input_grid(system: System, mu: float, memory_budget=None) -> None:
    """Refuse, before it is built, an input grid ``[U]_mu`` whose points do not fit the memory budget (naming mu)."""
    if isinstance(system.U, FiniteSet) or not mu or mu <= 0:
        return
    k = _lattice_count(system.U, mu, pad=1)
    m = max(int(system.m), 1)
    # the points (float64) plus the copies the moment bound and the design make of them
    nbytes = k * m * 8 * 4
    limit = _memory.budget(memory_budget)
    if nbytes > limit:
        if nbytes > 10**30:  # beyond any budget: say so in exponent notation
            raise _memory.MemoryBudgetError(
                f"the input grid U_q = [U]_mu for mu = {mu:g} would have about {_sci(k)} points ({_sci(nbytes)} "
                f"bytes), over the memory budget of {_memory.format_bytes(limit)}; refused before allocating. The "
                "input quantisation mu is far too fine: choose a larger mu."
            )
        widths = np.asarray(system.U.bounding_box().widths, dtype=float)
        per_point = m * 8 * 4
        fit = max(limit // per_point, 1)
        with np.errstate(all="ignore"):
            mu_fit = float(np.prod(widths) / fit) ** (1.0 / m) if np.all(np.isfinite(widths)) else float("nan")
        tip = f"choose mu >= about {mu_fit:.3g}" if math.isfinite(mu_fit) and mu_fit > 0 else "choose a larger mu"
        _memory.require(
            _approx(nbytes),
            f"the input grid U_q = [U]_mu for mu = {mu:g} (about {_sci(k)} points)",
            limit,
            suggestion=f"The input quantisation mu is too fine: {tip}, or a larger memory_budget.",
        )


def finite_input_points(system: System, mu: float, memory_budget=None):
    """``U_q`` when it is finite and known (FiniteSet U, or [U]_mu with mu > 0), else None.

    The grid ``[U]_mu`` is counted first and refused (a :class:`~stochabs_nb.core.memory.MemoryBudgetError` naming
    mu) when it does not fit ``memory_budget`` (default: half the available memory).
    """
    if isinstance(system.U, FiniteSet):
        return system.U.points
    if mu and mu > 0:
        _check_input_grid(system, mu, memory_budget)
        return system.input_grid(mu)
    return None


def default_finite_inputs(system: System, cert: Certificate, finite_inputs: Optional[bool]) -> bool:
    """Item: the default follows the input set (FiniteSet: finite, box: not), or the certificate's explicit choice.

    :func:`~stochabs_nb.certificates.certify` records ``finite_inputs`` (its own default again follows the input
    set), so a certificate made with ``finite_inputs=True`` for a box U (the case studies, Remark 5.6 (`remark5`))
    carries that choice into the design.
    """
    if finite_inputs is not None:
        return bool(finite_inputs)
    return bool(isinstance(system.U, FiniteSet) or cert.finite_inputs_default)


def closed_form_lower_bound(theorem, k, m, tau, q):
    if theorem == "lyapunov":
        den = 1 - math.exp(-k.kappa * tau)
        if not den > 0:  # tau so small that e^{-kappa tau} rounds to 1: no admissible epsilon
            return math.inf
        return (k.gamma_hat * m / (k.alpha_lo * den)) ** (1.0 / q)
    c = (k.beta_coef * math.exp(-k.kappa * tau)) ** (1.0 / q)
    return m / (1 - c) if c < 1 else math.inf


def weighted_constants(cert: Certificate) -> dict:
    """Constants of the P-weighted L2 rule for a certificate.

    Parameters
    ----------
    cert : Certificate
        The certificate whose ``P`` weights the rule.

    Returns
    -------
    dict
        ``vmax = max_{s in {-1,1}^n} s^T P s`` (so ``||d||_P <= sqrt(vmax) ||d||_inf``) and
        ``c_inf = sqrt(max_i (P^{-1})_{ii})`` (so ``||d||_inf <= c_inf ||d||_P``; ``c_inf <= 1/sqrt(lambda_min(P))``).

    Raises
    ------
    InputError
        ``cert`` is not a :class:`~stochabs_nb.analysis.lyapunov.Certificate`.
    NumericalRangeError
        ``P`` cannot be inverted in floating point, or the constants are not finite and positive (a badly
        conditioned ``P``).

    References
    ----------
    Not from the paper: the norm-equivalence constants of the toolkit's P-weighted L2 rule (docs/sound_theorems.md),
    which uses the certificate's contraction in place of the ``gamma_hat`` of Equation (5.2) (``supplement``).
    """
    _check_cert(cert)
    with coerce.numeric("the constants of the P-weighted rule (the inverse of P)", "give a well-conditioned P"):
        Pinv = np.linalg.inv(cert.P)
        out = {"vmax": float(vertex_max_quadratic(cert.P)), "c_inf": float(math.sqrt(np.max(np.diag(Pinv))))}
    if not all(math.isfinite(v) and v > 0 for v in out.values()):
        raise coerce.NumericalRangeError(
            f"the constants of the P-weighted rule are not finite and positive for this P ({out}); the certificate's "
            "P is too badly conditioned: certify again (a smaller cond_max) or rescale the system."
        )
    return out


def _check_cert(cert) -> Certificate:
    if not isinstance(cert, Certificate):
        raise coerce.InputError(
            f"cert must be a Certificate (from stochabs_nb.certify(system, q)), got {type(cert).__name__}."
        )
    return cert


#: moment-bound methods with a P-weighted form (``moment_bound(..., weight="P")``)
_WEIGHT_METHODS = ("exact_linear", "contraction")


class RuleContext:
    """What every rule shares for one call: constants, inputs, h (computed once)."""

    def __init__(self, system, cert, tau, mu, convention, finite_inputs, h_method, norm, h, memory_budget=None):
        self.system, self.cert, self.tau, self.mu, self.convention = system, cert, tau, mu, convention
        self.finite_inputs = finite_inputs
        self.q = cert.q
        self.k = cert.constants(convention, finite_inputs)
        self.mu_cond = 0.0 if finite_inputs else mu
        self.inputs = finite_input_points(system, mu, memory_budget) if finite_inputs else None
        self.norm = norm
        if h is None:
            self.method = h_method or default_method(system, convention)
            hb = moment_bound(system, cert, tau, self.method, convention, norm=norm, inputs=self.inputs)
            self.hval, self.hnotes = float(hb.value), tuple(hb.notes)
        else:
            self.method, self.hval, self.hnotes = "given", float(h), ("h given by the caller",)
        self._hP = None

    def h_P(self):
        """``(h_P, method, notes)``: bound on ``E (xi - xibar)^T P (xi - xibar)`` over D x U_q."""
        if self._hP is None:
            if self.method == "given":
                v = weighted_constants(self.cert)["vmax"] * self.hval
                self._hP = (v, "given", (f"h_P = vmax * h = {v:.4g} from the given h (d^T P d <= vmax ||d||_inf^2)",))
            else:
                hb = None
                if self.method in _WEIGHT_METHODS:
                    try:
                        hb = moment_bound(
                            self.system,
                            self.cert,
                            self.tau,
                            self.method,
                            self.convention,
                            norm=self.norm,
                            inputs=self.inputs,
                            weight="P",
                        )
                    except TypeError:  # a moment_bound without the weight keyword
                        hb = None
                if hb is not None:
                    self._hP = (float(hb.value), self.method, tuple(hb.notes))
                else:  # the always-valid vmax * h (d^T P d <= vmax ||d||_inf^2)
                    v = weighted_constants(self.cert)["vmax"] * self.hval
                    self._hP = (
                        v,
                        self.method,
                        (
                            f"h_P = vmax * h = {v:.4g} ({self.method} has no P-weighted "
                            "bound; d^T P d <= vmax ||d||_inf^2)",
                        ),
                    )
        return self._hP


def check_rule(rule: str, ctx: RuleContext) -> None:
    """Raise ValueError (saying which rules do apply) where ``rule`` does not apply."""
    if rule == "lyapunov" and ctx.convention == "sound" and ctx.q == 2:
        raise ValueError(
            "Theorem 5.1 (main_theorem) (theorem='lyapunov') with q = 2 is refused in the sound convention: its "
            "gamma_hat "
            "is a Lipschitz constant of V = c (x-x')^T P (x-x') valid only for points of D, but the proof applies it "
            "to V(xi(tau), .) with xi(tau) random and not confined to D (a counterexample is in "
            "docs/sound_theorems.md). Use theorem='beta' (Theorem 5.3 (main_theorem2)), theorem='weighted' (the "
            "P-weighted "
            "L2 rule) or theorem='auto' (the best of the rules that apply); convention='paper' evaluates the theorem "
            "as printed."
        )
    if rule == "weighted":
        if ctx.convention != "sound":
            raise ValueError(
                "theorem='weighted' (the P-weighted L2 rule) is a sound rule of this toolkit, not a "
                "theorem of the paper: use convention='sound', or theorem='lyapunov'/'beta' with "
                "convention='paper'."
            )
        if not ctx.finite_inputs:
            raise ValueError(
                "theorem='weighted' needs the concrete inputs restricted to U_q (finite_inputs=True or a "
                "FiniteSet U; Remark 5.6 (remark5)): with continuous inputs (mu > 0 in the conditions) use "
                "theorem='beta'" + (" or theorem='lyapunov'" if ctx.q == 1 else "") + "."
            )


def rule_lower_bound(rule: str, ctx: RuleContext) -> float:
    check_rule(rule, ctx)
    with coerce.numeric(
        f"the epsilon lower bound of theorem={rule!r} at tau={ctx.tau:g}", "use a less extreme tau (or epsilon, mu)"
    ):
        if rule == "weighted":
            hP = ctx.h_P()[0]
            wc = weighted_constants(ctx.cert)
            ek = math.exp(-ctx.cert.kappa_hat * ctx.tau / 2.0)
            out = wc["c_inf"] * math.sqrt(hP) / (1.0 - ek) if ek < 1.0 else math.inf
        else:
            out = closed_form_lower_bound(rule, ctx.k, h_term(ctx.hval, ctx.q, ctx.convention), ctx.tau, ctx.q)
    if math.isnan(out) or out < 0:
        raise coerce.NumericalRangeError(
            f"the epsilon lower bound of theorem={rule!r} at tau={ctx.tau:g} is {out} (not a number >= 0): the "
            "constants overflow in floating point for this tau; use a less extreme tau."
        )
    return out


def _tau(tau) -> float:
    return coerce.real("tau", tau, positive=True, hint="tau is the sampling time (> 0), e.g. 0.1.")


def _mu(mu) -> float:
    return coerce.real(
        "mu", 0.0 if mu is None else mu, nonnegative=True, hint="mu is the input quantisation (>= 0; 0: none)."
    )


def _opt_bool(name, value):
    return None if value is None else coerce.boolean(name, value)


def epsilon_lower_bound(
    system: System,
    cert: Certificate,
    tau: float,
    theorem: str = "lyapunov",
    h_method: Optional[str] = None,
    convention: str = "sound",
    finite_inputs: Optional[bool] = None,
    mu: float = 0.0,
    norm: str = "inf",
    *,
    memory_budget=None,
) -> float:
    """Infimum of the admissible precision at ``tau`` (eta, mu -> 0).

    Theorem 5.1 (`main_theorem`): Equation (5.5) (`lower_bound`), ``(alpha_lo^{-1}(gamma_hat(h^{1/q}) / (1 - e^{-kappa
    tau})))^{1/q}``.
    Theorem 5.3 (`main_theorem2`): the solution of ``epsilon - beta(epsilon^q, tau)^{1/q} = h^{1/q}``, i.e.
    ``h^{1/q} / (1 - (beta_coef e^{-kappa tau})^{1/q})``; ``inf`` when ``beta_coef e^{-kappa tau} >= 1``
    (tau too small: needs ``tau > ln(beta_coef) / kappa``).  Sound convention: ``sqrt(h)`` in place of ``h^{1/q}``.
    The weighted rule: ``c_inf sqrt(h_P) / (1 - e^{-kappa_hat tau / 2})``.  ``"auto"``: the smallest of the rules
    that apply.

    Parameters
    ----------
    system : System
    cert : Certificate
    tau : float
        Sampling time (> 0).
    theorem : {"lyapunov", "beta", "weighted", "auto"}
    h_method : str, optional
        Moment-bound method (default per convention).
    convention : {"sound", "paper"}
    finite_inputs : bool, optional
        Default: a FiniteSet U, or the certificate's explicit choice (see :func:`design`).
    mu : float
        Input quantisation ``U_q = [U]_mu`` the moment bound is computed for (finite inputs).
    norm : {"inf", "2"}
        Matrix norm of Corollary 3.10 (``corollary1``) (:func:`~stochabs_nb.analysis.bounds.moment_bound`).
    memory_budget : int, optional
        Bytes the input grid ``[U]_mu`` may take (capped at the available memory; default half of it): a finer mu
        is refused before the grid is built.

    Returns
    -------
    float
        The infimum (``inf`` when no epsilon is admissible at this tau, or with ``"auto"`` when no rule applies).

    Raises
    ------
    InputError
        An unknown theorem, convention, norm or ``h_method``; ``tau`` not a positive number, ``mu`` negative,
        ``finite_inputs`` not a boolean; ``system`` or ``cert`` of the wrong type, or ``cert`` made for another
        system.
    ValueError
        A rule that does not apply (``"lyapunov"`` with q = 2 in the sound convention, ``"weighted"`` in the paper
        convention or with continuous inputs; the message says which does), or a moment-bound method that does
        not apply to the system (:func:`~stochabs_nb.analysis.bounds.moment_bound`).
    CertificateError
        A failing certificate in the sound convention.
    MemoryBudgetError
        The input grid ``[U]_mu`` does not fit ``memory_budget`` (counted before it is built).
    NumericalRangeError
        The bound (or the moment bound it uses) overflows in floating point: never an infinite or clipped value.

    References
    ----------
    Theorem 5.1 (``main_theorem``): Equation (5.5) (``lower_bound``); Theorem 5.3 (``main_theorem2``): the limit
    of Equation (5.14) (``bisim_cond2``) as eta, mu -> 0.  Sound convention: ``sqrt(h)`` for q = 1 (errata E2
    (docs/errata.md)), the sound constants (errata E1, E3), Theorem 5.1 refused for q = 2 (docs/sound_theorems.md).
    The weighted rule is not from the paper (docs/sound_theorems.md).
    """
    convention = _convention(convention)
    theorem = _choice("theorem", theorem, THEOREMS)
    tau = _tau(tau)
    mu = _mu(mu)
    finite_inputs = _opt_bool("finite_inputs", finite_inputs)
    norm = _choice("norm", norm, ("inf", "2"))
    if h_method is not None:
        h_method = _choice("h_method", h_method, ("auto",) + _METHODS)
    _check_cert_system(system, cert)
    cert.require_valid(convention)
    finite_inputs = default_finite_inputs(system, cert, finite_inputs)
    ctx = RuleContext(system, cert, tau, mu, convention, finite_inputs, h_method, norm, None, memory_budget)
    if theorem != "auto":
        return rule_lower_bound(theorem, ctx)
    vals = []
    for r in RULES:
        try:
            vals.append(rule_lower_bound(r, ctx))
        except ValueError:
            continue
    return min(vals) if vals else math.inf


def noise_free_precision(
    cert: Certificate,
    tau: float,
    eta: float,
    mu: float = 0.0,
    theorem: str = "beta",
    convention: str = "sound",
    finite_inputs: Optional[bool] = None,
) -> float:
    """Smallest epsilon of the noise-free Corollaries for the quantisation ``(tau, eta, mu)``.

    ``theorem="beta"``: Corollary 5.4 (`theorem10`), Equation (5.19) (`bisim_cond200`): ``beta(eps, tau) + gamma(mu) +
    eta <= eps``.
    ``theorem="lyapunov"``: Corollary 5.2 (`theorem1`), Equation (5.12) (`bisim_cond10`), Equation (5.13)
    (`bisim_cond0`).

    ``theorem="weighted"`` (sound, mu = 0): the P-weighted rule with ``h = 0`` and transition and initial radius
    eta: ``c_inf sqrt(vmax) eta / (1 - e^{-kappa_hat tau/2})`` (docs/sound_theorems.md).

    These are the precisions the paper quotes for Theorem 5.8 (`lemma5`)/Theorem 5.10 (`lemma6`) (pendulum 0.005, DC
    motor
    0.08).  Paper convention: the certificate's beta and alphas used as they are, in first-moment
    form (the pendulum reuses ``beta = 3 r e^{-kappa s}`` of its q = 2 certificate).  Sound convention:
    the noise-free delta-ISS bound in the norm itself: ``||d(t)|| <= (beta_coef e^{-kappa t})^{1/q} ||d0||``
    (and ``alpha`` functions of ``||.||^q``).

    Parameters
    ----------
    cert : Certificate
        The certificate (the sound convention refuses a failing one).
    tau, eta : float
        Sampling time and state quantisation (> 0).
    mu : float
        Input quantisation in the conditions (0 with finite inputs).
    theorem : {"beta", "lyapunov", "weighted"}
        Corollary 5.4, Corollary 5.2 or the P-weighted rule.
    convention : {"sound", "paper"}
        The convention.
    finite_inputs : bool, optional
        Default: the certificate's choice.

    Returns
    -------
    float
        The smallest admissible epsilon (``inf`` when the contraction factor is not below 1 at this tau).

    Raises
    ------
    InputError
        An unknown theorem or convention; ``cert`` not a Certificate; ``tau`` or ``eta`` not positive, ``mu``
        negative, ``finite_inputs`` not a boolean.
    ValueError
        ``"lyapunov"`` with q = 2 in the sound convention (its gamma_hat holds on D only: use "beta" or
        "weighted"); ``"weighted"`` in the paper convention or with mu > 0.
    CertificateError
        A failing certificate in the sound convention.
    NumericalRangeError
        The precision overflows in floating point (extreme tau, eta or mu).

    References
    ----------
    Corollary 5.4 (``theorem10``) (Equation (5.19) (``bisim_cond200``)) and Corollary 5.2 (``theorem1``)
    (Equation (5.12) (``bisim_cond10``), Equation (5.13) (``bisim_cond0``)), the precisions quoted for Theorem 5.8
    (``lemma5``) and Theorem 5.10 (``lemma6``); the sound constants: errata E1, E3, E4 (docs/errata.md).  The
    weighted rule is not from the paper (docs/sound_theorems.md).
    """
    convention = _convention(convention)
    theorem = _choice("theorem", theorem, RULES)
    _check_cert(cert)
    tau = _tau(tau)
    eta = coerce.real("eta", eta, positive=True, hint="eta is the state quantisation (> 0).")
    mu = _mu(mu)
    finite_inputs = _opt_bool("finite_inputs", finite_inputs)
    cert.require_valid(convention)
    with coerce.numeric(
        f"the noise-free precision at tau={tau:g}, eta={eta:g}, mu={mu:g}", "use less extreme tau, eta or mu"
    ):
        out = _noise_free_precision(cert, tau, eta, mu, theorem, convention, finite_inputs)
    if math.isnan(out):
        raise coerce.NumericalRangeError(
            f"the noise-free precision at tau={tau:g}, eta={eta:g}, mu={mu:g} is not a number (overflow); use less "
            "extreme tau, eta or mu."
        )
    return out


def _noise_free_precision(cert, tau, eta, mu, theorem, convention, finite_inputs) -> float:
    if theorem == "lyapunov" and convention == "sound" and cert.q == 2:
        raise ValueError(
            "Corollary 5.2 (theorem1) (theorem='lyapunov') with q = 2 is refused in the sound convention: its "
            "gamma_hat holds for points of D only (docs/sound_theorems.md). Use theorem='beta' or "
            "theorem='weighted'."
        )
    if theorem == "weighted":
        if convention != "sound" or (mu and mu > 0):
            raise ValueError(
                "theorem='weighted' is a sound rule for equal inputs (mu = 0): use convention='sound' "
                "and mu = 0, or theorem='beta'."
            )
        wc = weighted_constants(cert)
        den = -math.expm1(-cert.kappa_hat * tau / 2.0)
        return wc["c_inf"] * math.sqrt(wc["vmax"]) * float(eta) / den if den > 0 else math.inf
    k = cert.constants(convention, finite_inputs)  # None: the certificate's choice (which follows its input set)
    q = 1 if convention == "paper" else cert.q
    ekt = math.exp(-k.kappa * tau)
    if theorem == "beta":
        G = float(k.gamma(mu, t=tau)) if mu > 0 else 0.0
        c = (k.beta_coef * ekt) ** (1.0 / q)
        return (eta + G ** (1.0 / q)) / (1 - c) if c < 1 else math.inf
    R = k.input_term(mu, tau) if mu > 0 else 0.0
    e1 = eta * (k.alpha_hi / k.alpha_lo) ** (1.0 / q)  # Equation (5.12) (bisim_cond10)
    if not 1 - ekt > 0:  # tau so small that e^{-kappa tau} rounds to 1: no finite precision
        return math.inf
    e2 = ((k.gamma_hat * eta + R) / (k.alpha_lo * (1 - ekt))) ** (1.0 / q)  # Equation (5.13) (bisim_cond0)
    return max(e1, e2)
