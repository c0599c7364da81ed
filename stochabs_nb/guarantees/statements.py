"""What a guarantee says: its scope (:func:`enclosure_scope`), the conditional wording (:func:`conditional_note`),
the sentence (:func:`guarantee_statement`), and Theorem 5.10 (`lemma6`) from certificate and design objects
(:func:`lemma6_from_objects`)."""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from stochabs_nb.analysis.bounds import _check_cert_system
from stochabs_nb.analysis.theorems import noise_free_precision
from stochabs_nb.core import coerce
from stochabs_nb.core.paper import cite
from stochabs_nb.guarantees._args import _convention as check_convention
from stochabs_nb.guarantees._args import _int, _nonneg, _pos, _text
from stochabs_nb.guarantees.formulas import inflate_formula
from stochabs_nb.guarantees.lemmas import (
    lemma6_alpha,
    lemma6_probability_for_inflation,
    precision_bisim_cond0,
    precision_bisim_cond200,
)

__all__ = ["enclosure_scope", "conditional_note", "guarantee_statement", "lemma6_from_objects"]


def enclosure_scope(system) -> str:
    """Where the system's enclosures (Jacobian bounds, hence certificates, ``h``, ``alpha``) hold: ``"global"`` or
    ``"D"``.

    ``system.enclosure_scope`` when the system has it, else ``"global"`` for a linear system and ``"D"`` otherwise.

    Parameters
    ----------
    system : System

    Returns
    -------
    str
        ``"global"`` or ``"D"``.

    References
    ----------
    Not from the paper: the toolkit's record of where a system's enclosures hold; the paper's case studies qualify their
    constants with "as long as we are interested in dynamics of Sigma on D" (docs/sound_guarantees.md, section 3).
    """
    return str(getattr(system, "enclosure_scope", "global" if getattr(system, "is_linear", False) else "D"))


def conditional_note(
    system=None, region=None, region_name: str = "D", sup_region: bool = False, exit_estimate=None
) -> str:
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
        A constant of the guarantee is a supremum over the region (e.g. ``alpha`` of Theorem 5.10 (`lemma6`)).
    exit_estimate : MCEstimate, optional
        Monte Carlo estimate of the probability that a path leaves the region.

    Returns
    -------
    str
        ``""`` when the guarantee is unconditional, else e.g. ``"if the paths stay in D (constants on D;
        Monte Carlo exit 3.1%, CP upper 4.0%)"``.

    Raises
    ------
    InputError
        If ``region_name`` is not a string or ``sup_region`` is not a boolean.

    References
    ----------
    Theorem 5.10 (``lemma6``): the condition under which its ``alpha`` (a supremum over a set) and a rate that holds on
    ``D`` only support the bound, worded as the paper's "as long as we are interested in dynamics of Sigma on D"; making
    it explicit is the sound convention's choice (docs/sound_guarantees.md, section 3).
    """
    if not isinstance(region_name, str):
        raise coerce.InputError(f"region_name must be a string (the region's name), got {type(region_name).__name__}.")
    sup_region = coerce.boolean("sup_region", sup_region)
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


def guarantee_statement(
    spec: str,
    r: float,
    p: float,
    theorem: str = "lemma6",
    N: Optional[int] = None,
    tau: Optional[float] = None,
    convention: str = "sound",
    *,
    labels=None,
    condition: str = "",
    q: Optional[int] = None,
) -> str:
    """A readable sentence, e.g. "the refined controller satisfies phi^{0.31} with probability at least 67.9%
    over {0, 3, ..., 27}".

    Parameters
    ----------
    spec : str
        The formula (or a name for it, e.g. ``"phi"``).
    r, p : float
        Inflation radius and probability lower bound.
    theorem : {"lemma6", "lemma5", "lemma2"}
        The label key of the theorem: Theorem 5.10 (``lemma6``), 5.8 (``lemma5``) or 5.12 (``lemma2``); the sentence
        cites it by its printed number.
    N, tau : optional
        Horizon (Theorem 5.10 (`lemma6`)).
    convention : str
    labels : mapping, optional
        With the formula's labels the sentence says which atoms are inflated and which (negated) eroded.
    condition : str
        A condition the guarantee needs (:func:`conditional_note`), appended as ", <condition>".
    q : int, optional
        Moment order used (Theorem 5.12 (`lemma2`): ``1 - (eps/e)^q``).

    Returns
    -------
    str

    Raises
    ------
    InputError
        If ``spec`` or ``condition`` is not a string, ``r`` is negative or not finite, ``p`` is not in ``[0, 1]``,
        ``theorem`` is not ``'lemma6'``, ``'lemma5'`` or ``'lemma2'``, ``convention`` is unknown, ``q`` is not an
        integer ``>= 1``, ``N`` not an integer ``>= 0`` or ``tau`` not a finite number ``> 0``.
    ValueError
        For Theorem 5.10 (``lemma6``) without ``N`` or ``tau``.

    References
    ----------
    Theorem 5.10 (``lemma6``), Theorem 5.8 (``lemma5``) and Theorem 5.12 (``lemma2``): the sentence follows the paper's
    wording of their case-study conclusions ("the refinement of a controller ... satisfies phi^{0.31} with probability
    at least 70 % over ...").
    """
    if not isinstance(spec, str):
        raise coerce.InputError(f"spec must be a string (the formula or its name), got {type(spec).__name__}.")
    r = _nonneg(r, "r", "r is the inflation radius (a finite number >= 0).")
    p = coerce.real("p", p, low=0.0, high=1.0, hint="p is the probability lower bound, in [0, 1].")
    theorem = _text(theorem, "theorem", ("lemma6", "lemma5", "lemma2"))
    convention = check_convention(convention)
    if not isinstance(condition, str):
        raise coerce.InputError(f"condition must be a string (a wording), got {type(condition).__name__}.")
    q = _int(q, "q", low=1, hint="q is the moment order (an integer >= 1), or None.") if q is not None else None
    if theorem == "lemma6":
        if N is None or tau is None:
            raise ValueError("Theorem 5.10 (lemma6) statements need the horizon N and tau.")
        N = _int(N, "N", low=0, hint="N is the horizon in steps (an integer >= 0).")
        tau = _pos(tau, "tau")
        times = (
            f"{{0, {tau:g}, ..., {N * tau:g}}}"
            if N > 2
            else "{" + ", ".join(f"{k * tau:g}" for k in range(N + 1)) + "}"
        )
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
    return (
        f"[{cite(theorem)}, {convention} convention] the refined controller satisfies "
        f"({spec})^{{{r:g}}}{atoms} with probability at least {100 * p:.1f}% {where}{cond}."
    )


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
    eta, tau, qc = float(design.eta), float(design.tau), int(cert.q)
    rule = _design_rule_name(design)
    # as before: Equation (5.19) (bisim_cond200) for "beta", else (or without solution) Equation (5.13) (bisim_cond0)
    if convention == "paper":
        if rule == "beta":
            try:
                return precision_bisim_cond200(eta, k.beta_coef, k.kappa, tau, qc, 0.0, convention), "beta"
            except ValueError:
                pass
        return (
            precision_bisim_cond0(eta, k.gamma_hat, k.alpha_lo, k.alpha_hi, k.kappa, tau, 0.0, convention, qc),
            "lyapunov",
        )

    def one(r):
        if r == "beta":  # Equation (5.19) (bisim_cond200) with the finite-input constants this function uses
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
        raise ValueError(
            f"No noise-free rule gives a precision of the abstraction at tau = {tau:g}, eta = {eta:g} "
            f"({'; '.join(reasons)}); use a larger tau or a smaller eta."
        )
    return best


def lemma6_from_objects(
    system,
    cert,
    design,
    inflation: float,
    N: int,
    region=None,
    convention: str = "sound",
    *,
    spec: str = "phi",
    labels=None,
    region_name: Optional[str] = None,
    exit_estimate=None,
) -> dict:
    """Theorem 5.10 (`lemma6`) from a certificate and a design (thin adapter over :func:`lemma6_bound`).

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

    * ``"beta"``: Equation (5.19) (`bisim_cond200`) (Corollary 5.4 (`theorem10`));
    * ``"weighted"``: the P-weighted L2 rule with ``h = 0``, ``c_inf sqrt(vmax) eta / (1 - e^{-kappa_hat tau/2})``
      (sound convention; docs/sound_theorems.md);
    * ``"lyapunov"``: Equation (5.12) (`bisim_cond10`)/Equation (5.13) (`bisim_cond0`) (Corollary 5.2 (`theorem1`));
    * ``"auto"``: :func:`~stochabs_nb.bisimulation.design` returns the rule it chose in ``design.theorem``
      (``binding`` is prefixed by it); a design object that still says ``"auto"`` takes the rule named in
      ``binding``, else the smallest precision of the rules that apply.

    Where the design's rule has no solution at this ``tau`` (Equation (5.19) (`bisim_cond200`) with a contraction factor
    ``>= 1``) or does not apply (Corollary 5.2 (`theorem1`) with ``q = 2`` in the sound convention: its ``gamma_hat``
    holds on D only), the smallest precision of the other rules that apply is used and ``precision_rule`` says
    which (the paper convention keeps its former fallback, Equation (5.12) (`bisim_cond10`)/Equation (5.13)
    (`bisim_cond0`)).  A precision of
    any sound rule bounds the same relation (the abstraction depends on ``(tau, eta)`` only), so the choice is
    sound.  In the sound convention and ``q = 1`` the ``q = 2`` form of the same ``P`` is used (``V = 1/2 d^T P d``,
    ``alpha_lo = lambda_min(P)/2``, ``kappa = kappa_hat``) for ``alpha`` and the rate.

    Parameters
    ----------
    system : System
    cert : Certificate
    design : Design
        Gives ``eta``, ``tau`` and the rule (``theorem``, ``binding``).
    inflation : float
        The radius ``r`` of ``phi^r``.
    N : int
        Horizon in steps.
    region : Box or BoxUnion, optional
        The set of the supremum ``alpha`` (default ``system.D``).
    convention : {"sound", "paper"}
    spec : str
        The formula (or its name), for the statement.
    labels : mapping, optional
        The formula's regions, for the statement.
    region_name : str, optional
        The region's name in the wording (default ``"D"`` for ``system.D``).
    exit_estimate : MCEstimate, optional
        Monte Carlo exit probability quoted next to the conditional statement.

    Returns
    -------
    dict
        ``alpha`` (:class:`~stochabs_nb.guarantees.finite_horizon.AlphaResult`), ``precision``, ``precision_rule``
        (the rule that gave it), ``bound`` (:class:`~stochabs_nb.guarantees.finite_horizon.Lemma6Bound`), ``q``,
        ``alpha_lo``, ``kappa``, ``valid``, ``conditional`` and ``statement``.

    Raises
    ------
    InputError
        If ``convention`` is unknown, ``system`` and ``cert`` do not belong together, ``design`` has no ``eta``/``tau``
        or they are not finite numbers ``> 0``, ``inflation`` is not a finite number ``> 0``, ``N`` is not an integer
        ``>= 0``, ``region_name`` is not a string or None, or the region and the diffusion matrices are refused as by
        :func:`~stochabs_nb.guarantees.finite_horizon.lemma6_alpha`.
    ValueError
        If no noise-free rule gives a precision at this ``(tau, eta)``, or ``inflation`` does not exceed that precision.
    NumericalRangeError
        If the bound cannot be computed in floating point (as
        :func:`~stochabs_nb.guarantees.finite_horizon.lemma6_bound`).

    References
    ----------
    Theorem 5.10 (``lemma6``) with the precision of the noise-free abstraction from Equation (5.19) (``bisim_cond200``)
    or Equation (5.12) (``bisim_cond10``) and Equation (5.13) (``bisim_cond0``); the Hessian of the certificate's own
    ``V``, errata E6 (docs/errata.md); the ``q = 2`` form for ``q = 1``, errata E7 (docs/errata.md). The P-weighted rule
    is not from the paper (docs/sound_theorems.md, section 5).
    """
    check_convention(convention)
    _check_cert_system(system, cert)  # the certificate must be this system's
    for attr in ("eta", "tau"):
        if not hasattr(design, attr):
            raise coerce.InputError(
                f"design must be a Design (from stochabs_nb.design(...)), got {type(design).__name__} without .{attr}."
            )
    _pos(design.eta, "design.eta")
    _pos(design.tau, "design.tau")
    inflation = _pos(inflation, "inflation")
    N = _int(N, "N", low=0, hint="N is the horizon in steps (an integer >= 0).")
    if region_name is not None and not isinstance(region_name, str):
        raise coerce.InputError(f"region_name must be a string or None, got {type(region_name).__name__}.")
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
    return {
        "alpha": a,
        "precision": prec,
        "precision_rule": prec_rule,
        "bound": b,
        "q": q,
        "alpha_lo": alpha_lo,
        "kappa": kappa,
        "valid": bool(getattr(cert, "valid", True)),
        "conditional": cond,
        "statement": guarantee_statement(
            spec, inflation, b.probability, "lemma6", N, design.tau, convention, labels=labels, condition=cond
        ),
    }
