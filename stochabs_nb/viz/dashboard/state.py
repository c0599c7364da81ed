"""The dashboard's state: every read-out of one setting as plain data (no widgets, no figures).

:func:`compute_readouts`, :func:`lower_bound_curve`, :func:`guarantee_rows` and :func:`guarantee_curve` compute what
the dashboard shows for a :class:`~.params.Params`; :func:`eta_explanation` says in words why no ``eta`` works;
:func:`initial_setting` turns the arguments of :func:`~stochabs_nb.viz.dashboard.dashboard` into a setting.  The
parameters and the certificate cache live in :mod:`.params`, the "Build and synthesise" button in :mod:`.build`
(both re-exported here).  The certificate is computed once per ``q`` (:class:`CertificateCache`), so one control
change costs one call of :func:`stochabs_nb.analysis.design.design` per rule.

Every number says which convention produced it ("sound", the default, or "paper", the formulas as printed).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Optional

import numpy as np

from stochabs_nb.analysis.design import design as _design
from stochabs_nb.pipeline import inflated_guarantees, resolve_case
from stochabs_nb.viz.dashboard.build import BuildResult, build_and_synthesize, build_problem, winning_initial_mask
from stochabs_nb.viz.dashboard.params import (
    CERTIFICATE_SOURCES,
    CONTROL_NAMES,
    CONVENTIONS,
    GUARANTEE_POINTS,
    READOUT_NAMES,
    RULES,
    SHORT_NAMES,
    THEOREMS,
    _NORM2,  # re-exported for the view
    CertificateCache,
    Params,
    _default_finite_inputs,
    _h_method_options,
    _split_method,  # noqa: F401
    as_params,
)

__all__ = [
    "Params",
    "CertificateCache",
    "compute_readouts",
    "eta_explanation",
    "lower_bound_curve",
    "guarantee_rows",
    "guarantee_curve",
    "build_and_synthesize",
    "build_problem",
    "BuildResult",
    "winning_initial_mask",
    "initial_setting",
    "Setting",
    "refusal_line",
    "as_params",
    "THEOREMS",
    "RULES",
    "SHORT_NAMES",
    "CONVENTIONS",
    "READOUT_NAMES",
    "CONTROL_NAMES",
    "CERTIFICATE_SOURCES",
    "GUARANTEE_POINTS",
]


# ------------------------------------------------------------------------------------------------ pure read-outs
def _finite(x) -> Optional[float]:
    if x is None:
        return None
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x


def _eps_lower_bound(system, cert, tau: float, p: "Params", theorem: str) -> float:
    """Lower bound on epsilon of one theorem at ``tau``, with the same inputs (``[U]_mu``) and ``h`` as
    :func:`~stochabs_nb.bisimulation.design` uses for the setting ``p`` (``Design.eps_lower_bound``)."""
    return float(
        _design(
            system,
            cert,
            tau,
            p.epsilon,
            mu=p.mu,
            theorem=theorem,
            h_method=p.h_method,
            convention=p.convention,
            finite_inputs=p.finite_inputs,
            norm=p.norm,
        ).eps_lower_bound
    )


def refusal_line(message: str, limit: int = 140) -> str:
    """One short line for a rule that does not apply: ``"refused: <first clause of the message>"``.

    Parameters
    ----------
    message : str
        The ``ValueError`` message of :func:`~stochabs_nb.bisimulation.design`.
    limit : int
        Longest line (characters) before it is cut with an ellipsis.

    Returns
    -------
    str
        ``"refused: ..."`` (``"n/a"`` for an empty message).

    Raises
    ------
    TypeError
        When ``limit`` is not a number (any ``message`` is read as ``str(message)``).

    References
    ----------
    Not from the paper: the first clause of the design module's refusal message, for one line of the read-outs.
    """
    text = " ".join(str(message or "").split())
    if not text:
        return "n/a"
    for sep in (": ", ". "):
        i = text.find(sep)
        if 0 < i:
            text = text[:i]
            break
    if len(text) > limit:
        text = text[: limit - 1].rstrip() + "…"
    return "refused: " + text


def _auto_bound(bounds: dict) -> Optional[float]:
    """The ``"auto"`` lower bound: the smallest lower bound of the rules that apply (``None`` when none does)."""
    vals = [float(bounds[r]) for r in RULES if bounds.get(r) is not None]
    return min(vals) if vals else None


def _eps_lower_bounds(system, cert, p: "Params", known: Optional[dict] = None) -> dict:
    """Lower bounds of every rule at ``p.tau`` (``None`` and ``"<rule>_message"`` for a rule that does not apply)
    and ``"auto"``, the smallest of them (:func:`stochabs_nb.bisimulation.epsilon_lower_bound` with
    ``theorem="auto"``)."""
    out = dict(known or {})
    for th in RULES:
        if th in out:
            continue
        try:
            out[th] = _eps_lower_bound(system, cert, p.tau, p, th)
        except ValueError as exc:
            out[th] = None
            out[f"{th}_message"] = str(exc)
    out["auto"] = _auto_bound(out)
    if out["auto"] is None:
        out["auto_message"] = "no rule applies"
    return out


def compute_readouts(system, cert, params, *, spec=None, labels=None) -> dict:
    """Every cheap read-out of the dashboard for one setting, as plain data.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
        The system.
    cert : Certificate
        Its certificate for ``params.q`` (:func:`stochabs_nb.certificates.certify`).
    params : Params or mapping
        The setting (see :class:`Params`).
    spec, labels : optional
        The formula and its regions, for the guarantee rows (:func:`guarantee_rows`).

    Returns
    -------
    dict
        ``ok`` (False when the setting was rejected, e.g. ``epsilon <= 0`` or ``eta > span(D)``; then ``error``
        holds the message), ``feasible``, ``message``, ``theorem``, ``convention``, ``q``, ``tau``, ``epsilon``,
        ``mu``, ``h``, ``h_method``, ``eps_lb`` (one float per key of :data:`THEOREMS`, ``inf`` when no
        ``epsilon`` works at this ``tau``, ``None`` with ``"<key>_message"`` for a rule that does not apply;
        ``"auto"`` is the smallest of the rules), ``rule`` (the rule evaluated: the one ``"auto"`` chose),
        ``refused`` (True when the chosen theorem does not apply to this setting although another rule does;
        ``error`` then holds the one-line :func:`refusal_line` and ``message`` the full reason),
        ``conditions`` (list of dicts ``name, lhs, rhs, holds``), ``binding``, ``eta_explanation``
        (:func:`eta_explanation`: why no ``eta`` works, in words; ``None`` when feasible),
        ``eta_max``, ``eta``, ``n_states``, ``n_inputs``, ``memory_bytes``, ``guarantees``
        (:func:`guarantee_rows`) and ``design`` (the :class:`~stochabs_nb.bisimulation.Design`, or ``None``).
        Nothing here raises for bad settings: the message is returned instead.

    Raises
    ------
    TypeError
        When ``params`` is neither a :class:`Params` nor a mapping (:func:`as_params`).  A setting the design
        module rejects (a ``ValueError``) is not raised: it is the ``error`` of the result.

    References
    ----------
    Theorem 5.1 (``main_theorem``): its conditions Equation (5.3) (``bisim_cond1``) and Equation (5.4)
    (``bisim_cond``) and its lower bound Equation (5.5) (``lower_bound``); Theorem 5.3 (``main_theorem2``): its
    condition Equation (5.14) (``bisim_cond2``); the largest admissible ``eta`` they allow, the sizes of
    ``[D]_eta`` and ``[U]_mu`` (Section 4 (``symbolic``), Remark 5.6 (``remark5``)), and the guarantees of
    Theorem 5.12 (``lemma2``) and Theorem 5.10 (``lemma6``), in the sound convention by default (errata E1, E3
    in docs/errata.md; the P-weighted rule: docs/sound_theorems.md).
    """
    p = as_params(params)
    out: dict[str, Any] = dict(
        ok=False,
        error=None,
        feasible=False,
        message="",
        theorem=p.theorem,
        convention=p.convention,
        q=p.q,
        tau=p.tau,
        epsilon=p.epsilon,
        mu=p.mu,
        h=None,
        h_method=p.h_method,
        eps_lb={},
        conditions=[],
        binding=None,
        eta_max=None,
        eta=p.eta,
        n_states=None,
        n_inputs=None,
        memory_bytes=None,
        guarantees=[],
        design=None,
        inflation=p.inflation,
        horizon=p.horizon,
        norm=p.norm,
        certificate=p.certificate,
        target=p.target,
        rule=None,
        refused=False,
        eta_explanation=None,
    )
    try:
        d = _design(
            system,
            cert,
            p.tau,
            p.epsilon,
            mu=p.mu,
            theorem=p.theorem,
            h_method=p.h_method,
            convention=p.convention,
            finite_inputs=p.finite_inputs,
            eta=p.eta,
            norm=p.norm,
        )
    except ValueError as exc:
        out["error"] = str(exc)
        out["message"] = str(exc)
        try:
            out["eps_lb"] = _eps_lower_bounds(system, cert, p)
        except Exception:  # noqa: BLE001 - the message above is what the user must see
            pass
        if p.theorem != "auto":  # the rule does not apply while another one does: a refusal, not a bad setting
            try:
                _design(
                    system,
                    cert,
                    p.tau,
                    p.epsilon,
                    mu=p.mu,
                    theorem="auto",
                    h_method=p.h_method,
                    convention=p.convention,
                    finite_inputs=p.finite_inputs,
                    eta=p.eta,
                    norm=p.norm,
                )
            except ValueError:
                pass
            else:
                out.update(refused=True, error=refusal_line(str(exc)))
        return out
    out.update(
        ok=True,
        design=d,
        feasible=bool(d.feasible),
        message=str(d.message or ""),
        h=_finite(d.h),
        h_method=getattr(d, "h_method", p.h_method),
        eta_max=_finite(d.eta_max),
        eta=_finite(d.eta),
        n_states=None if d.n_states is None else int(d.n_states),
        n_inputs=None if d.n_inputs is None else int(d.n_inputs),
        memory_bytes=None if d.memory_bytes is None else int(d.memory_bytes),
        binding=d.binding,
        rule=str(d.theorem),
        conditions=[
            dict(name=str(c.name), lhs=_finite(c.lhs), rhs=_finite(c.rhs), holds=bool(c.holds))
            for c in (d.conditions or ())
        ],
    )
    # the other rules' bounds, with the same h and inputs ("auto": the design's rule is d.theorem)
    out["eps_lb"] = _eps_lower_bounds(system, cert, p, known={str(d.theorem): float(d.eps_lower_bound)})
    out["eta_explanation"] = eta_explanation(out)
    out["guarantees"] = guarantee_rows(system, cert, d, p, spec=spec, labels=labels) if d.feasible else []
    return out


def _short_num(x) -> str:
    return f"{float(x):.4g}"


def eta_explanation(r: Mapping) -> Optional[str]:
    """Why no ``eta`` works for a setting, in words (``None`` when the design is feasible).

    The design module's ``eta_max`` is the largest ``eta`` its conditions allow; in the paper convention it is the
    formula's value, negative when ``epsilon`` is below the lower bound (the formula of Theorem `main_theorem2`
    gives e.g. ``-0.2057``).  A negative or zero value is never shown as an ``eta``: this says which bound fails.

    Parameters
    ----------
    r : mapping
        :func:`compute_readouts`'s result.

    Returns
    -------
    str or None
        One sentence: "no η works: ..." with the failing bound and what to change, or "η = ... is larger than the
        largest admissible η = ..." for a fixed ``eta`` above it.

    Raises
    ------
    AttributeError
        When ``r`` is not a mapping (it has no ``get``).
    TypeError
        When ``r``'s ``epsilon``, ``tau``, ``eta`` or a bound is not a number.

    References
    ----------
    Equation (5.5) (``lower_bound``) (Theorem 5.1 (``main_theorem``)) and Equation (5.14) (``bisim_cond2``)
    (Theorem 5.3 (``main_theorem2``)): below the lower bound on ``epsilon`` the conditions leave no room for a
    positive ``eta``; the paper convention's formula then gives ``eta <= 0``, which is never shown as an ``eta``.
    """
    if not r.get("ok") or r.get("feasible"):
        return None
    em = r.get("eta_max")
    rule = r.get("rule") or r.get("theorem")
    name = SHORT_NAMES.get(rule, str(rule))
    eps, tau = r.get("epsilon"), r.get("tau")
    lb = (r.get("eps_lb") or {}).get(rule)
    formula = f" (the formula's largest η is {_short_num(em)} ≤ 0)" if em is not None and em < 0 else ""
    if lb is not None and not np.isfinite(lb):
        return (
            f"no η works: no ε works for {name} at τ = {_short_num(tau)} (its lower bound on ε is infinite)"
            f"{formula}; change τ or the theorem."
        )
    if lb is not None and eps is not None and float(eps) <= float(lb):
        return (
            f"no η works: ε = {_short_num(eps)} is below the lower bound {_short_num(lb)} of {name} at "
            f"τ = {_short_num(tau)}, so the conditions leave no room for quantisation{formula}; choose ε > "
            f"{_short_num(lb)}, another τ or another theorem."
        )
    eta = r.get("eta")
    if em is not None and em > 0 and eta is not None and float(eta) > float(em):
        return (
            f"η = {_short_num(eta)} is larger than the largest admissible η = {_short_num(em)} of {name}; choose a "
            "smaller η or tick 'η = largest admissible'."
        )
    if em is not None and em <= 0:
        return f"no η works for {name} at this (ε, τ){formula}; choose a larger ε or another τ."
    return None


# ------------------------------------------------------------------------------------------------ guarantees
def guarantee_rows(system, cert, design_result, params, *, spec=None, labels=None) -> list:
    """Probabilistic guarantees of the formula inflated by ``params.inflation`` (one dict per theorem).

    Parameters
    ----------
    system, cert
        The system and its certificate.
    design_result : Design
        A feasible design (its ``epsilon``, ``tau`` and moment order ``q`` are used).
    params : Params
        ``inflation`` (radius ``epsilon'``; default ``2 * epsilon``) and ``horizon`` (``N``).
    spec, labels : optional
        The formula and its regions: the rows then say which atoms are inflated and which (negated) eroded.

    Returns
    -------
    list of dict
        ``theorem`` (``"lemma2"``: :func:`stochabs_nb.guarantees.lemma2_probability`, ``1 - (eps/e)^q`` with the
        design's ``q`` in the sound convention, ``1 - eps/e`` in the paper's; ``"lemma6"``:
        :func:`stochabs_nb.guarantees.lemma6_from_objects`), ``what`` (the statement), ``radius``, ``probability``
        (lower bound on the probability that the concrete run satisfies the formula inflated by ``radius``;
        ``None`` when the theorem does not apply, with the reason in ``note``), ``note`` (one line: the method,
        the inflated/eroded atoms and, where the constants hold only on ``D`` or are suprema over it, "if the paths
        stay in D (...)"), ``atoms``, ``conditional`` and ``min_radius`` (the smallest inflation with probability
        ``>= params.target``: :func:`stochabs_nb.guarantees.lemma2_min_inflation`,
        :func:`stochabs_nb.guarantees.lemma6_min_inflation`; ``None`` when it does not apply).

    Raises
    ------
    TypeError
        When ``params`` is neither a :class:`Params` nor a mapping (:func:`as_params`).
    InputError
        When the inflation radius is not a finite number ``> 0``, the horizon not an integer ``>= 1``, the target
        not a number, or the convention unknown (:func:`stochabs_nb.pipeline.inflated_guarantees`).

    References
    ----------
    Theorem 5.12 (``lemma2``): the guarantee of the formula inflated by ``epsilon'`` (sound convention
    ``1 - (eps/e)^q``, docs/sound_guarantees.md section 2); Theorem 5.10 (``lemma6``): the ``N``-step guarantee, its
    bounds Equation (5.21) (``simultaneous1``) and Equation (5.22) (``simultaneous2``).
    """
    p = as_params(params)
    eps = float(design_result.epsilon)
    r = float(p.inflation) if p.inflation is not None else 2.0 * eps
    return inflated_guarantees(
        system, cert, design_result, r, p.horizon, convention=p.convention, target=p.target, spec=spec, labels=labels
    )


def guarantee_curve(system, cert, design_result, params, radii=None, n: int = GUARANTEE_POINTS) -> dict:
    """Probability lower bounds of Theorems `lemma2` and `lemma6` against the inflation radius.

    Parameters
    ----------
    system, cert, design_result, params
        As in :func:`guarantee_rows`.
    radii : array_like, optional
        Radii to evaluate (default: ``n`` points from ``epsilon`` to ``max(6 epsilon, 1.5 inflation)``).
    n : int
        Number of points of the default range (:data:`GUARANTEE_POINTS`).

    Returns
    -------
    dict
        ``radii``, ``radius`` (the current one) and one array per theorem key (``nan`` where it does not apply).

    Raises
    ------
    TypeError
        When ``params`` is neither a :class:`Params` nor a mapping (:func:`as_params`).
    InputError
        When a radius is not a finite number ``> 0`` or the horizon not an integer ``>= 1``
        (:func:`stochabs_nb.pipeline.inflated_guarantees`).

    References
    ----------
    Theorem 5.12 (``lemma2``) and Theorem 5.10 (``lemma6``): their probability lower bounds as functions of the
    inflation radius (sound convention: docs/sound_guarantees.md section 2 for Theorem 5.12).
    """
    p = as_params(params)
    eps = float(design_result.epsilon)
    r0 = float(p.inflation) if p.inflation is not None else 2.0 * eps
    if radii is None:
        radii = np.linspace(eps * 1.0001, max(6.0 * eps, 1.5 * r0), int(n))
    radii = np.asarray(radii, dtype=float)
    series: dict = {}
    for r in radii:
        for row in inflated_guarantees(system, cert, design_result, float(r), p.horizon, convention=p.convention):
            prob = row.get("probability")
            series.setdefault(row["theorem"], []).append(np.nan if prob is None else float(prob))
    out = {"radii": radii, "radius": r0}
    out.update({k: np.asarray(v) for k, v in series.items()})
    return out


# ------------------------------------------------------------------------------------------------ epsilon vs tau
def lower_bound_curve(system, cert, params, taus=None, n=40) -> dict:
    """Lower bounds on ``epsilon`` of both theorems as functions of ``tau``.

    Parameters
    ----------
    system, cert
        The system and its certificate.
    params : Params
        ``h_method``, ``convention``, ``finite_inputs``, ``mu`` (``tau`` centres the default range); the bounds are
        ``Design.eps_lower_bound`` of :func:`~stochabs_nb.bisimulation.design` (same ``h`` over ``[U]_mu``).
    taus : array_like, optional
        Sampling times (default ``n`` log-spaced points from ``tau/30`` to ``10 tau``).
    n : int
        Number of points of the default range.

    Returns
    -------
    dict
        ``taus`` and, per key of :data:`THEOREMS`, an array of lower bounds (``inf`` where no ``epsilon`` works,
        ``nan`` where the rule does not apply; ``"auto"``: the smallest of the rules).

    Raises
    ------
    TypeError
        When ``params`` is neither a :class:`Params` nor a mapping (:func:`as_params`).  A ``tau`` the design
        module rejects is a ``nan`` of the curve, not an exception.

    References
    ----------
    Equation (5.5) (``lower_bound``): the lower bound on ``epsilon`` of Theorem 5.1 (``main_theorem``); Theorem 5.3
    (``main_theorem2``): ``epsilon - beta(epsilon^q, tau)^{1/q} > h^{1/q}`` from Equation (5.14)
    (``bisim_cond2``); both with ``h`` of Lemma 3.9 (``lem:moment est``) or Corollary 3.10 (``corollary1``), in the
    sound convention by default (errata E1, E3 in docs/errata.md).
    """
    p = as_params(params)
    if taus is None:
        taus = np.geomspace(p.tau / 30.0, p.tau * 10.0, int(n))
    taus = np.asarray(taus, dtype=float)
    out = {"taus": taus}
    for th in RULES:
        vals = []
        for t in taus:
            try:
                vals.append(_eps_lower_bound(system, cert, float(t), p, th))
            except ValueError:
                vals.append(np.nan)
        out[th] = np.asarray(vals)
    stack = np.vstack([out[th] for th in RULES])
    with np.errstate(invalid="ignore"):
        applies = ~np.all(np.isnan(stack), axis=0)
        out["auto"] = np.where(applies, np.nanmin(np.where(np.isnan(stack), np.inf, stack), axis=0), np.nan)
    return out


@dataclass(frozen=True)
class Setting:
    """The dashboard's starting point: what :func:`initial_setting` resolved from its arguments.

    Attributes
    ----------
    system : LinearSystem or NonlinearSystem
        The system.
    spec : str or None
        The specification.
    labels : Mapping or None
        Its regions.
    x0 : array_like or None
        The initial state of the realisations.
    params : Params
        The initial setting of the controls.
    certificates : CertificateCache
        The certificate cache (with the case's printed certificate when it has one).

    References
    ----------
    Not from the paper: the resolved arguments of the dashboard (a frozen dataclass); the parameters' meaning is
    that of :class:`Params`.
    """

    system: Any
    spec: Optional[str]
    labels: Optional[Mapping]
    x0: Any
    params: Params
    certificates: CertificateCache


def initial_setting(
    system=None,
    cert=None,
    *,
    case=None,
    spec=None,
    labels=None,
    x0=None,
    epsilon=None,
    tau=None,
    eta=None,
    mu=None,
    q=None,
    theorem=None,
    h_method=None,
    norm="inf",
    certificate="own",
    convention="sound",
    finite_inputs=None,
    inflation=None,
    horizon=None,
    certify_kwargs=None,
) -> Setting:
    """Resolve the arguments of :func:`~stochabs_nb.viz.dashboard.dashboard` into a :class:`Setting`.

    Parameters
    ----------
    system, cert, case, spec, labels, x0, epsilon, tau, eta, mu, q, theorem, h_method, norm, certificate, \
convention, finite_inputs, inflation, horizon, certify_kwargs
        As :func:`~stochabs_nb.viz.dashboard.dashboard` (a case name is resolved by
        :func:`stochabs_nb.pipeline.resolve_case`; a case's ``paper_certificate`` method supplies the printed
        certificate).

    Returns
    -------
    Setting
        The system, specification, labels, ``x0``, initial :class:`Params` and the certificate cache.

    Raises
    ------
    ValueError
        Without a system or a case, for a non-positive ``epsilon`` or ``tau``, an unknown theorem, convention,
        certificate source or norm, ``q`` not 1 or 2, ``certificate="printed"`` without a case that has a printed
        ``P``, an ``h_method`` that does not apply to the system, or an unknown case name
        (:func:`stochabs_nb.pipeline.resolve_case`).

    References
    ----------
    Theorem 5.1 (``main_theorem``) and Theorem 5.3 (``main_theorem2``): in the paper convention ``theorem=None``
    picks the one with the smaller lower bound on ``epsilon`` at ``tau`` (Equation (5.5) (``lower_bound``) for
    Theorem 5.1); Remark 5.6 (``remark5``): the case studies' finite inputs.
    """
    cs = resolve_case(case)
    if system is None:
        if cs is None:
            raise ValueError("Pass a system or a case (e.g. dashboard(case='dc-motor')).")
        system = cs.system
    cp = dict(cs.params) if cs is not None else {}
    if cs is not None:
        spec = cs.spec if spec is None else spec
        labels = cs.labels if labels is None else labels
        x0 = cs.x0 if x0 is None else x0
    if q is None:
        q = int(cert.q) if cert is not None else int(cp.get("q", 2))
    if tau is None:
        tau = float(cp.get("tau", 0.1))
    if epsilon is None:
        epsilon = float(cp.get("epsilon", 0.1))
    if mu is None:
        mu = float(cp.get("mu", 0.0))
    if finite_inputs is None and "finite_inputs" in cp:
        finite_inputs = bool(cp["finite_inputs"])
    if horizon is None:
        horizon = int(cp.get("horizon_steps", 10))
    if inflation is None:
        inflation = cp.get("inflation", cp.get("inflation_lemma2"))
    for name, v in (("epsilon", epsilon), ("tau", tau)):
        if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v!r}.")
    printed = None
    if cs is not None and "P" in cp and callable(getattr(cs, "paper_certificate", None)):
        printed = cs.paper_certificate
    certs = CertificateCache(system, cert, printed=printed, **(certify_kwargs or {}))
    if finite_inputs is None:  # the design module's default: the certificate's explicit choice, else the input set
        finite_inputs = _default_finite_inputs(system, certs, q, certificate)
    if theorem is None and convention == "sound":
        theorem = "auto"  # the applicable sound rule with the largest eta (main_theorem is refused for q = 2)
    elif theorem is None:
        probe = Params(
            epsilon=epsilon,
            tau=tau,
            q=q,
            h_method=h_method,
            norm=norm,
            convention=convention,
            finite_inputs=finite_inputs,
            mu=float(mu),
            certificate=certificate,
        )
        try:
            lbs = _eps_lower_bounds(system, certs.get(q, certificate), probe)
        except ValueError:
            lbs = {}
        lyap, beta = lbs.get("lyapunov"), lbs.get("beta")
        theorem = "beta" if (beta is not None and (lyap is None or beta < lyap)) else "lyapunov"
    if theorem not in THEOREMS:
        raise ValueError(f"theorem must be one of {tuple(THEOREMS)}, got {theorem!r}.")
    if convention not in CONVENTIONS:
        raise ValueError(f"convention must be one of {CONVENTIONS}, got {convention!r}.")
    # what the controls cannot show is refused here, in words (a widget would raise a traitlets TraitError)
    if int(q) not in (1, 2):
        raise ValueError(f"q must be 1 or 2 (the moment order), got {q!r}.")
    if certificate not in CERTIFICATE_SOURCES:
        raise ValueError(f"certificate must be one of {tuple(CERTIFICATE_SOURCES)}, got {certificate!r}.")
    if certificate == "printed" and printed is None:
        raise ValueError(
            "certificate='printed' needs a case study with a printed P (e.g. dashboard(case='pendulum', "
            "certificate='printed')); use certificate='own' for this system."
        )
    if norm not in ("inf", "2"):
        raise ValueError(f"norm must be 'inf' or '2', got {norm!r}.")
    method = (h_method or "auto") + (_NORM2 if norm == "2" else "")
    if method not in _h_method_options(system):
        raise ValueError(
            f"h_method={h_method!r} with norm={norm!r} does not apply to this system; choose one of "
            f"{[m for m in _h_method_options(system) if m != 'auto']} or None (automatic)."
        )
    params = Params(
        epsilon=float(epsilon),
        tau=float(tau),
        eta=None if eta is None else float(eta),
        mu=float(mu),
        q=int(q),
        theorem=theorem,
        h_method=h_method,
        norm=norm,
        certificate=certificate,
        convention=convention,
        finite_inputs=finite_inputs,
        inflation=None if inflation is None else float(inflation),
        horizon=int(horizon),
    )
    return Setting(system=system, spec=spec, labels=labels, x0=x0, params=params, certificates=certs)
