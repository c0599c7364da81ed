"""The case studies' guarantees: the rows of Theorem 5.12 (``lemma2``), Theorem 5.8 (``lemma5``) and Theorem 5.10
(``lemma6``) (published next to computed, per convention, :func:`case_rows`) and their Monte Carlo check on the
refined closed loop (:func:`case_check`).

This is case-specific (the pendulum's Theorem 5.12 (``lemma2``) row, the DC motor's region ``Z`` and Theorem 5.8
(``lemma5``)),
so it lives in :mod:`stochabs_nb.studies`; the old names ``stochabs_nb.guarantees.case_rows`` etc. still resolve
(a compatibility hook in :mod:`stochabs_nb.guarantees`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Optional, Sequence

import numpy as np

from stochabs_nb.analysis.design import design, noise_free_precision
from stochabs_nb.core.coerce import InputError, integer, real
from stochabs_nb.core.conventions import check_convention
from stochabs_nb.core.paper import cite, cite_if_label
from stochabs_nb.guarantees.check import empirical_check, empirical_lemma2
from stochabs_nb.guarantees.lemmas import (
    hessian_trace_sup,
    lemma2_probability,
    lemma5_bisimulation_function,
    lemma5_bound,
    lemma6_alpha,
    lemma6_min_inflation,
    lemma6_probability_for_inflation,
)
from stochabs_nb.guarantees.statements import conditional_note
from stochabs_nb.simulation import domain_exits, simulate
from stochabs_nb.simulation.result import Simulation
from stochabs_nb.studies import cases as _cases

#: the paper's printed numbers of the theorems the rows come from ("Theorem 5.10 (lemma6)")
_L2, _L5, _L6 = cite("lemma2"), cite("lemma5"), cite("lemma6")

__all__ = ["case_rows", "case_empirical_check", "CaseCheck", "case_check", "design_check"]


def _as_case(case):
    case = _cases.get_case(case) if isinstance(case, str) else case
    if not all(hasattr(case, a) for a in ("name", "system", "params", "published", "labels")):
        raise InputError(f"case must be a Case or a case name, got {type(case).__name__}.")
    return case


def _published_case(case) -> None:
    """Refuse a case without the paper's published guarantees (only the pendulum and the DC motor have them)."""
    if case.name not in ("pendulum", "dc-motor"):
        raise InputError(
            f"no published guarantees for case {case.name!r} (only the paper's pendulum and dc-motor have them); "
            "use design_check for a case of no paper."
        )


def _case_region(case):
    """(region, name) the case's Theorem 5.10 (``lemma6``) constants hold on: ``D`` (pendulum), ``Z`` (DC motor)."""
    return (case.labels["Z"], "Z") if case.name == "dc-motor" else (case.system.D, "D")


def case_empirical_check(case, sim, convention: str = "sound", confidence: float = 0.95, exits=None) -> dict:
    """The case study's bounds (:func:`case_rows`) next to Monte Carlo estimates on a simulated closed loop.

    Theorem 5.10 (``lemma6``) (the case's inflation over the simulated horizon; the bound is for the paper's
    horizon ``N`` and is only compared when ``sim.horizon <= N``, a shorter horizon having a larger
    probability) and, for the pendulum, Theorem 5.12 (``lemma2``) for ``<>W1^{0.28}``.  Theorem 5.8 (``lemma5``)
    is for ``U = {0}`` and is not compared with a controlled closed loop.  Both bounds hold if the paths
    stay in the region of their constants (``D`` for the pendulum, ``Z`` for ``alpha`` of the DC
    motor); the report puts the Monte Carlo exit probability next to them (``exits``: fine-time exit
    flags from :func:`stochabs_nb.simulation.domain_exits`; else from ``sim``).

    Parameters
    ----------
    case : Case or str
        The pendulum or the DC motor (or its name).
    sim : Simulation
        The refined closed loop, simulated from ``case.x0`` (:func:`stochabs_nb.simulation.simulate`;
        ``refinement="abstract-run"`` for the pendulum's Theorem 5.12 (``lemma2``) row).
    convention : {"sound", "paper"}
        Whose bounds are compared.
    confidence : float
        Confidence level of the Monte Carlo intervals, strictly between 0 and 1.
    exits : bool array, optional
        Fine-time exit flags of further paths (:func:`stochabs_nb.simulation.domain_exits`).

    Returns
    -------
    dict
        ``{"rows": [...], "report": str}``: per theorem compared, the bound, the estimate and whether they are
        consistent; the report's lines.

    Raises
    ------
    InputError
        When ``convention`` is neither ``"sound"`` nor ``"paper"``, ``case`` names no case or has no published
        guarantees, ``sim`` is not a :class:`~stochabs_nb.simulation.Simulation`, or ``confidence`` is not strictly
        between 0 and 1 (:func:`stochabs_nb.guarantees.check.empirical_check`).
    ValueError
        When the case's specification cannot be parsed into the simulated regions (as
        :func:`stochabs_nb.guarantees.check.empirical_check`).

    References
    ----------
    The Monte Carlo check of the bounds of Theorem 5.10 (``lemma6``) and Theorem 5.12 (``lemma2``) that the paper
    derives for its case studies (the 70 % of Equation (6.1) (``example``) and Equation (6.2) (``DCmotor``)); the
    estimates test the bounds, they prove nothing (errata E6, E7, docs/errata.md, for the sound bounds).
    """
    check_convention(convention)
    case = _as_case(case)
    if not isinstance(sim, Simulation):
        raise InputError(f"sim must be a Simulation (stochabs_nb.simulate), got {type(sim).__name__}.")
    rows = case_rows(case, convention)
    p = case.params
    region, rname = _case_region(case)
    out, lines = [], [f"{case.name}, {convention} convention: the bounds next to Monte Carlo estimates ({sim!r})"]
    r6 = float(p.get("inflation_lemma6", p.get("inflation", 0.0)))
    b6 = next(
        (
            r["computed"]
            for r in rows
            if r["quantity"].startswith(f"P[phi^{r6:g}] over") and r["quantity"].endswith(f"({_L6})")
        ),
        None,
    )
    ex = None
    if b6 is not None:
        chk = empirical_check(
            sim,
            case.spec,
            case.labels,
            r6,
            b6 if sim.horizon <= int(p["horizon_steps"]) else 0.0,
            confidence,
            region=region,
            region_name=rname,
            exits=exits,
        )
        out.append({"theorem": "lemma6", "inflation": r6, "bound": b6, **chk})
        lines.append(chk["report"])
        ex = chk.get("exit")
        if _on_boundary(region, case.x0):
            lines.append(
                f"  note: x0 = {tuple(float(v) for v in case.x0)} lies on the boundary of {rname}: a diffusion "
                f"started there leaves {rname} at once (probability 1), so the bound's assumption 'the paths stay "
                f"in {rname}' fails for every path and only the unconditional line above is a guarantee."
            )
    if case.name == "pendulum" and sim.abstract_run is not None:
        e2 = float(p["inflation_lemma2"])
        b2 = next((r["computed"] for r in rows if f"({_L2})" in r["quantity"]), None)
        res = empirical_lemma2(sim, case.labels["W1"], e2, confidence)
        if res["estimate"] is not None and b2 is not None:
            est = res["estimate"]
            ok = est.consistent_with_lower_bound(b2)
            cond = conditional_note(case.system, region_name="D", exit_estimate=ex)
            out.append(
                {
                    "theorem": "lemma2",
                    "inflation": e2,
                    "bound": b2,
                    "step": res["step"],
                    "estimate": est,
                    "consistent": ok,
                    "conditional": cond,
                }
            )
            lines.append(
                f"  {_L2} (one sampling time): xi(k* tau) in W1^{e2:g} at k* = {res['step']}, the first time "
                f"the abstract run is in W1: Monte Carlo {est}; compared with the bound >= {100 * b2:.1f}%"
                f"{', ' + cond if cond else ''} -> "
                f"{'consistent (the data do not contradict the bound)' if ok else 'VIOLATED'}"
            )
    return {"rows": out, "report": "\n".join(lines)}


def _on_boundary(region, x0) -> bool:
    """Whether ``x0`` lies on the boundary of a box ``region`` (inside, within 1e-12 of a face); False otherwise."""
    lo, hi = getattr(region, "lo", None), getattr(region, "hi", None)
    if lo is None or hi is None or len(getattr(region, "boxes", (region,))) != 1:
        return False
    x = np.asarray(x0, dtype=float)
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    if x.shape != lo.shape or not np.all((x >= lo) & (x <= hi)):
        return False
    tol = 1e-12 * max(1.0, float(np.max(np.abs(np.concatenate([lo, hi])))))
    return bool(np.min(np.minimum(x - lo, hi - x)) <= tol)


@dataclass(frozen=True)
class CaseCheck:
    """Result of :func:`case_check`: the per-convention comparisons and the simulation they used.

    Attributes
    ----------
    case : str
        The case's name.
    checks : mapping
        Convention -> :func:`case_empirical_check` result.
    simulation : Simulation
        The closed-loop simulation the estimates come from.

    References
    ----------
    The Monte Carlo check of the bounds of Theorem 5.10 (``lemma6``) and Theorem 5.12 (``lemma2``) for a case
    study; it tests the bounds, it proves nothing.
    """

    case: str
    checks: Mapping
    simulation: object

    def format(self) -> str:
        """The reports of every convention, one after the other.

        Returns
        -------
        str
            The report of each convention (:func:`case_empirical_check`), in the order of ``checks``.
        """
        return "\n".join(c["report"] for c in self.checks.values())

    def __str__(self) -> str:
        return self.format()


def case_check(
    case,
    controller,
    seed: int = 0,
    n_paths: int = 1000,
    horizon: Optional[int] = None,
    conventions: Sequence[str] = ("paper", "sound"),
    confidence: float = 0.95,
    *,
    exit_paths: Optional[int] = None,
    progress=None,
) -> CaseCheck:
    """Simulate the refined controller (abstract-run, the paper's unique input signal) and compare the case's
    bounds (Theorem 5.10 (``lemma6``), Theorem 5.12 (``lemma2``)) with Monte Carlo estimates, in each convention.

    ``horizon`` defaults to the paper's ``N`` (pendulum 9: ``{0, 3, ..., 27}``; DC motor 100).  The
    bounds hold if the paths stay in the region of their constants; ``exit_paths`` further paths
    (default ``n_paths``; ``0``: only the sampling times of the main simulation) are simulated with
    fine time, in memory-bounded chunks (:func:`stochabs_nb.simulation.domain_exits`, seed ``seed + 1``),
    to estimate how often they leave it.

    Parameters
    ----------
    case : Case or str
        The pendulum or the DC motor (or its name).
    controller : Controller
        Synthesised for the case's specification on a model of its system.
    seed, n_paths, horizon, conventions, confidence
        Of the Monte Carlo check: the seed, the number of paths (at least 1), the number of sampling steps (default
        the paper's ``N``), the conventions compared and the confidence level (strictly between 0 and 1).
    exit_paths : int, optional
        Paths of the fine-time exit estimate (default ``n_paths``; 0: none).
    progress : callable, optional
        Called with the name of each step when it is done (``"simulation"``, ``"exits"``, then each convention).

    Returns
    -------
    CaseCheck
        One :func:`case_empirical_check` result per convention, and the simulation.

    Raises
    ------
    InputError
        When ``case`` names no case or has no published guarantees, ``n_paths`` / ``horizon`` is not an integer
        of at least 1, ``exit_paths`` not one of at least 0, ``confidence`` not strictly between 0 and 1, or a
        convention is neither ``"sound"`` nor ``"paper"``.
    ValueError
        From :func:`stochabs_nb.simulation.simulate`: ``x0`` outside ``D`` or outside the winning region, a
        controller of another system, a bad seed, or more paths than the memory budget allows
        (:class:`~stochabs_nb.core.memory.MemoryBudgetError`).

    References
    ----------
    The paper's closed loop of its case studies (Equation (6.1) (``example``), Equation (6.2) (``DCmotor``): the
    unique input signal of the abstract run, over ``{0, 3, ..., 27}`` s and ``{0, 0.01, ..., 1}`` s) against the
    bounds of Theorem 5.10 (``lemma6``) and Theorem 5.12 (``lemma2``); a Monte Carlo test of the bounds, not a
    proof.
    """
    case = _as_case(case)
    _published_case(case)
    n_paths = integer("n_paths", n_paths, low=1)
    N = int(case.params["horizon_steps"]) if horizon is None else integer("horizon", horizon, low=1)
    confidence = real("confidence", confidence, low=0.0, high=1.0)
    if not 0.0 < confidence < 1.0:
        raise InputError(f"confidence must lie strictly between 0 and 1, got {confidence:g}.")
    if isinstance(conventions, str):
        conventions = (conventions,)
    conventions = tuple(check_convention(c) for c in conventions)
    n_exit = n_paths if exit_paths is None else integer("exit_paths", exit_paths, low=0)
    say = progress if callable(progress) else (lambda step: None)
    sim = simulate(case.system, controller, case.x0, n_paths, N, refinement="abstract-run", seed=seed, store_fine=False)
    say("simulation")
    exits = None
    if n_exit > 0:
        exits = domain_exits(case.system, controller, case.x0, n_exit, N, _case_region(case)[0], seed=int(seed) + 1)
    say("exits")
    checks = {}
    for conv in conventions:
        checks[conv] = case_empirical_check(case, sim, conv, confidence, exits=exits)
        say(conv)
    return CaseCheck(case.name, checks, sim)


def design_check(
    case,
    problem,
    controller,
    seed: int = 0,
    n_paths: int = 1000,
    confidence: float = 0.95,
    *,
    exit_paths: Optional[int] = None,
    progress=None,
) -> CaseCheck:
    """The Monte Carlo check of a case without published numbers: its sound design's Theorem 5.10 (``lemma6``) bound.

    The bound is the pipeline's (:meth:`stochabs_nb.pipeline.Problem.guarantees`, sound convention) for the
    problem's inflation radius over its horizon ``N``; the refined controller (abstract-run) is simulated from
    ``case.x0`` for ``N`` steps and compared with it (:func:`stochabs_nb.guarantees.check.empirical_check`),
    with the fine-time exit probability of ``D`` from ``exit_paths`` further paths (default ``n_paths``).

    Parameters
    ----------
    case : Case
        The case (``system``, ``spec``, ``labels``, ``x0``).
    problem : Problem
        Its pipeline problem (with ``epsilon``: the design and guarantees).
    controller : Controller
        Synthesised on the problem's model.
    seed, n_paths, confidence
        Of the Monte Carlo check.
    exit_paths : int, optional
        Paths of the exit estimate (0: none).
    progress : callable, optional
        Called with the name of each step when it is done.

    Returns
    -------
    CaseCheck
        With one entry, ``"sound"``.

    Raises
    ------
    InputError
        When ``n_paths`` is not an integer of at least 1, ``exit_paths`` not one of at least 0, ``confidence`` not
        strictly between 0 and 1, or ``problem`` is not a pipeline problem.
    ValueError
        When the problem has no guarantees (no ``epsilon``, an infeasible design), or from
        :func:`stochabs_nb.simulation.simulate` (``x0`` outside the winning region, a controller of another system,
        more paths than the memory budget allows).

    References
    ----------
    The bound of Theorem 5.10 (``lemma6``) in the sound convention (errata E6, E7, docs/errata.md) for the
    problem's inflated formula, tested by Monte Carlo on the refined closed loop (a test, not a proof).
    """
    if not hasattr(problem, "guarantees") or not hasattr(problem, "horizon"):
        raise InputError(f"problem must be a stochabs_nb.pipeline.Problem, got {type(problem).__name__}.")
    n_paths = integer("n_paths", n_paths, low=1)
    confidence = real("confidence", confidence, low=0.0, high=1.0)
    if not 0.0 < confidence < 1.0:
        raise InputError(f"confidence must lie strictly between 0 and 1, got {confidence:g}.")
    n_exit = n_paths if exit_paths is None else integer("exit_paths", exit_paths, low=0)
    say = progress if callable(progress) else (lambda step: None)
    rows = problem.guarantees()
    r = float(rows[0]["radius"])
    b6 = next((g["probability"] for g in rows if g["theorem"] == "lemma6"), None)
    N = int(problem.horizon)
    sim = simulate(case.system, controller, case.x0, n_paths, N, refinement="abstract-run", seed=seed, store_fine=False)
    say("simulation")
    D = case.system.D
    exits = domain_exits(case.system, controller, case.x0, n_exit, N, D, seed=int(seed) + 1) if n_exit else None
    say("exits")
    lines = [f"{case.name}, sound convention: the design's bounds next to Monte Carlo estimates ({sim!r})"]
    out = []
    if b6 is None:
        lines.append(f"  {_L6} gives no bound here: {rows[-1].get('note', '')}")
    else:
        cond = bool(next((g.get("conditional") for g in rows if g["theorem"] == "lemma6"), ""))
        chk = empirical_check(
            sim,
            case.spec,
            case.labels,
            r,
            float(b6),
            confidence,
            region=D,
            region_name="D",
            exits=exits,
            conditional=cond,
        )
        out.append({"theorem": "lemma6", "inflation": r, "bound": float(b6), **chk})
        lines.append(chk["report"])
        if _on_boundary(D, case.x0):
            lines.append("  note: x0 lies on the boundary of D: a diffusion started there leaves D at once.")
    say("sound")
    return CaseCheck(case.name, {"sound": {"rows": out, "report": "\n".join(lines)}}, sim)


def _row(quantity, published, computed, convention, note=""):
    return {"quantity": quantity, "published": published, "computed": computed, "convention": convention, "note": note}


def _case_inputs(case, convention):
    """(certificate, constants, eta, precision) for a case, from the core modules."""
    p = case.params
    cert = _cases.paper_certificate(case) if convention == "paper" else _cases.sound_certificate(case)
    k = cert.constants(convention=convention, finite_inputs=True)
    if case.name == "pendulum":
        cp = _cases.paper_certificate(case)
        d = design(
            case.system,
            cp,
            p["tau"],
            p["epsilon"],
            mu=p["mu"],
            theorem="beta",
            h_method="corollary1",
            convention="paper",
            norm="2",
        )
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
    rows = [
        _row(
            f"alpha ({_L6}, over {rname})",
            pub["alpha_lemma6"],
            a.value,
            convention,
            note_q
            + a.note
            + (
                "; eigen bound lambda_max(sum sigma_i^T P sigma_i) max ||x||_2^2 (exact vertex "
                f"max {hessian_trace_sup(s.sigmas, P, region):.4g})"
                if method == "eigen"
                else ""
            ),
        )
    ]
    horizon = f"{{0, {tau:g}, ..., {N * tau:g}}}"
    b = lemma6_probability_for_inflation(r, prec, a.value, kappa, alpha_lo, q, N, tau)
    if convention == "paper":
        printed = lemma6_probability_for_inflation(
            r, float(pub_prec), float(pub["alpha_lemma6"]), kappa, alpha_lo, q, N, tau
        )
        rows.append(
            _row(
                f"P[phi^{r:g}] over {horizon} ({_L6})",
                pub["prob_lemma6"],
                printed.probability,
                convention,
                f"{cite_if_label(printed.regime)} with the printed alpha = {pub['alpha_lemma6']:g}, "
                f"precision {pub_prec:g} (e = {printed.threshold:.4g}); the paper rounds up; "
                + conditional_note(s, region_name=rname, sup_region=True),
            )
        )
        rows.append(
            _row(
                f"P[phi^{r:g}] over {horizon} ({_L6}), computed alpha and precision",
                pub["prob_lemma6"],
                b.probability,
                convention,
                f"{cite_if_label(b.regime)}, alpha = {a.value:.4g}, precision = {prec:.4g}; "
                + conditional_note(s, region_name=rname, sup_region=True),
            )
        )
    else:
        rows.append(
            _row(
                f"P[phi^{r:g}] over {horizon} ({_L6})",
                pub["prob_lemma6"],
                b.probability,
                convention,
                f"{cite_if_label(b.regime)}, own certificate (kappa_hat = {cert.kappa_hat:.4g}), "
                f"alpha = {a.value:.4g}, "
                f"precision = {prec:.4g} (eta = {eta:.4g}); " + conditional_note(s, region_name=rname, sup_region=True),
            )
        )
    rows.append(
        _row(
            f"smallest inflation for 70% ({_L6})",
            r,
            lemma6_min_inflation(0.7, prec, a.value, kappa, alpha_lo, q, N, tau),
            convention,
            "inverse query, closed form",
        )
    )
    return rows, prec


def _lemma2_rows(case, convention, prec):
    p, pub = case.params, case.published
    e, eps = float(p["inflation_lemma2"]), float(p["epsilon"])
    if convention == "paper":
        return [
            _row(
                f"P[<>W1^{e:g}] ({_L2})",
                pub["prob_lemma2"],
                lemma2_probability(eps, e, 1, "paper"),
                convention,
                f"1 - {eps:g}/{e:g}; eps from the paper's (unsound) design; "
                + (conditional_note(case.system) or "unconditional"),
            )
        ]
    co = _cases.sound_certificate(case)
    d = design(case.system, co, p["tau"], eps, mu=p["mu"], theorem="beta")
    q = int(getattr(d, "q", co.q))
    cond = conditional_note(case.system)
    cond = f"; {cond}" if cond else ""
    if d.feasible:
        return [
            _row(
                f"P[<>W1^{e:g}] ({_L2})",
                pub["prob_lemma2"],
                lemma2_probability(eps, e, q),
                convention,
                f"1 - (eps/e)^{q} (Markov on E||.||^{q}), eps = {eps:g} certified soundly{cond}",
            )
        ]
    lb = float(d.eps_lower_bound)
    val = lemma2_probability(lb, e, q) if lb < e else 0.0
    return [
        _row(
            f"P[<>W1^{e:g}] ({_L2})",
            pub["prob_lemma2"],
            val,
            convention,
            f"eps = {eps:g} is not certified soundly (eps > {lb:.4g} needed); value of 1 - (eps/e)^{q} for "
            f"eps -> {lb:.4g}, an upper limit of what {_L2} can give here{cond}",
        )
    ]


def _lemma5_rows(case, convention, prec):
    p, pub = case.params, case.published
    r = float(p["inflation"])
    try:
        bf = lemma5_bisimulation_function(case.system)
    except Exception as exc:  # noqa: BLE001 - keep the table printable without a solver
        return [_row(_L5, pub["prob_lemma5"], None, convention, f"SDP failed: {exc}")]
    eps = float(pub["precision_cor"]) if convention == "paper" else prec
    form = (
        "1 - (sqrt(phi) + eps)/e as printed" if convention == "paper" else "1 - sqrt(phi)/(e - eps), maximal inequality"
    )
    return [
        _row(
            f"sqrt(phi(x0, x0)) worst over D ({_L5} SDP, U = {{0}})",
            None,
            bf.sqrt_phi_max,
            convention,
            f"quadratic phi by SDP ({bf.solver}, residuals ok: {bf.valid}); at x0 = {case.x0.tolist()}: "
            f"{bf.sqrt_phi_diag(case.x0):.4g}",
        ),
        _row(
            f"P[phi^{r:g}] infinite horizon ({_L5}, U = {{0}})",
            pub["prob_lemma5"],
            lemma5_bound(bf.sqrt_phi_max, eps, r, convention),
            convention,
            f"{form}, eps = {eps:.4g}",
        ),
    ]


def case_rows(case, convention: str = "sound") -> list[dict]:
    """Rows (quantity, published, computed, convention, note) of Theorems 5.12, 5.8 and 5.10 for a case.

    ``"paper"``: the printed certificate and constants (``cases.paper_certificate``; the reproduction
    table, ``stochabs-nb table``).
    ``"sound"``: the toolkit's own certificate (``cases.sound_certificate``), the corrected Hessian
    factor and the ``q = 2`` form for ``alpha`` (errata E7), the delta-ISS reading of Equation (5.19)
    (``bisim_cond200``) / the dual-norm ``gamma_hat`` (E3) for the precision, the maximal-inequality
    form of Equation (5.20) (``simultaneous``).  The same quantity names appear in both conventions (so the
    reproduction table can put them side by side).

    Parameters
    ----------
    case : Case or str
        The pendulum or the DC motor (:mod:`stochabs_nb.studies.cases`), or its name.
    convention : {"sound", "paper"}
        The paper's certificate and formulas as printed, or what the proofs support.

    Returns
    -------
    list of dict
        ``{"quantity", "published", "computed", "convention", "note"}`` per row (one row saying why when the
        convention has no valid certificate).

    Raises
    ------
    InputError
        A case without published guarantees (a case of no paper, e.g. ``"room-temperature"``), a name of no case,
        or an unknown convention.

    References
    ----------
    The guarantees the paper derives for its case studies Equation (6.1) (``example``) and Equation (6.2)
    (``DCmotor``): the ``alpha`` and the probability of Theorem 5.10 (``lemma6``) (Equation (5.21)
    (``simultaneous1``)), the probability of Theorem 5.12 (``lemma2``) for the pendulum and that of Theorem 5.8
    (``lemma5``) for the DC motor, with the precision of Equation (5.19) (``bisim_cond200``) or Equation (5.12)
    (``bisim_cond10``) / Equation (5.13) (``bisim_cond0``); the sound convention corrects errata E3, E6, E7
    (docs/errata.md).
    """
    check_convention(convention)
    case = _as_case(case)
    _published_case(case)
    try:
        rows, prec = _lemma6_rows(case, convention)
    except Exception as exc:  # noqa: BLE001 - e.g. no valid certificate in this convention
        return [_row(_L6, case.published.get("prob_lemma6"), None, convention, f"not available: {exc}")]
    if case.name == "pendulum":
        rows += _lemma2_rows(case, convention, prec)
    else:
        rows += _lemma5_rows(case, convention, prec)
    return rows
