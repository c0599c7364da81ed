"""Reports of a case study's build stages: the abstraction on the paper's grid and the synthesis of its
specification, with the paper's published figures beside this machine's.

One function, :func:`case_report`, reports the stage its arguments leave open (no model: build the abstraction
and report on it; a model: synthesise the case's specification on it and report; a model and a controller:
report on that controller), and one function, :func:`format_case_report`, prints either kind of report.  The
returned dict's ``"stage"`` is ``"abstraction"`` or ``"synthesis"``.
"""

from __future__ import annotations

from typing import Any, Mapping

import numba
import numpy as np

from stochabs_nb.analysis.design import integration_error_allowance
from stochabs_nb.core.coerce import InputError, real
from stochabs_nb.core.paper import cite
from stochabs_nb.studies.cases import Case, get_case, paper_grid, problem
from stochabs_nb.studies.textfmt import fit
from stochabs_nb.synthesis import normalize_semantics, synthesize, warm_up
from stochabs_nb.synthesis.explain import x0_explanation  # moved to the synthesis layer; re-exported here

__all__ = [
    "case_report",
    "format_case_report",
    "abstraction_report",
    "synthesis_report",
    "semantics_of",
    "x0_explanation",
    "STAGES",
]

#: the stages a report describes, in pipeline order
STAGES = ("abstraction", "synthesis")

_PESSOA_NOTE = (
    "Pessoa's time was measured by the paper's authors on a 2 GHz Core i7 laptop; this build ran on "
    "this machine (different hardware). Build time includes any first-use compilation."
)


def semantics_of(semantics, model) -> str:
    """The synthesis semantics ``synthesize`` will use on ``model`` (``"deterministic"`` or ``"game"``).

    Parameters
    ----------
    semantics : str or None
        As :func:`stochabs_nb.synthesis.synthesize` (``None``: the model's successor mode).
    model : SymbolicModel
        The model.

    Returns
    -------
    str
        The normalised semantics (for :func:`stochabs_nb.synthesis.warm_up`).

    Raises
    ------
    SpecError
        An unknown semantics name, or ``"game"`` on a model built without ``successors="all"``
        (:func:`stochabs_nb.synthesis.normalize_semantics`).

    References
    ----------
    Not from the paper: the toolkit's two synthesis semantics of a symbolic model (the deterministic successor
    relation of ``successors="nearest"`` or the game of ``successors="all"``).
    """
    return normalize_semantics(semantics, model)


def _as_case(case):
    case = get_case(case) if isinstance(case, str) else case
    if not isinstance(case, Case) and not all(hasattr(case, a) for a in ("name", "spec", "labels")):
        raise InputError(
            f"case must be a Case (or any object with name, spec and labels) or a case name, got {type(case).__name__}."
        )
    return case


def _check_model(model) -> None:
    if not all(hasattr(model, a) for a in ("successors", "n_states", "n_inputs", "grid")):
        raise InputError(
            f"model must be a SymbolicModel (stochabs_nb.abstraction.abstract), got {type(model).__name__}."
        )


def abstraction_report(case, model) -> dict:
    """Report on a symbolic model of a case study (the abstraction stage of :func:`case_report`).

    Parameters
    ----------
    case : stochabs_nb.studies.cases.Case
        The case study the model abstracts (its system and published numbers).
    model : stochabs_nb.abstraction.SymbolicModel
        The model built for it.

    Returns
    -------
    dict
        The fields listed in :func:`case_report` for the abstraction stage.

    Raises
    ------
    InputError
        When ``case`` is neither a case nor a case name (or names no case), or ``model`` is not a symbolic model
        (no ``successors`` table).

    References
    ----------
    The symbolic model of Equation (5.1) (``T2``) against the numbers the paper prints in its Section 6 for
    Equation (6.1) (``example``) and Equation (6.2) (``DCmotor``): the state and input counts and Pessoa's
    abstraction time (2 GHz Core i7; different hardware).
    """
    case = _as_case(case)
    _check_model(model)
    ood = int(np.count_nonzero(model.successors < 0))
    pub = case.published
    pt = pub.get("abstraction_time_s")
    return {
        "stage": "abstraction",
        "case": case.name,
        "system": getattr(case.system, "name", ""),
        "n_states": model.n_states,
        "n_inputs": model.n_inputs,
        "n_pairs": model.n_states * model.n_inputs,
        "tau": model.tau,
        "eta": model.eta,
        "mu": model.mu,
        "successors_mode": model.successors_mode,
        "index_dtype": str(model.successors.dtype),
        "build_time_s": model.build_time_s,
        "memory_bytes": int(model.memory_bytes),
        "max_integration_error": model.max_integration_error,
        "integration_error_rigorous": bool(model.integration_error_rigorous),
        "integration_error_allowance": integration_error_allowance(case.system, model.eta),
        "out_of_domain": ood,
        "out_of_domain_fraction": ood / max(1, model.successors.size),
        "published_n_states": pub.get("n_states"),
        "published_n_inputs": pub.get("n_inputs"),
        "matches_published": (pub.get("n_states") == model.n_states and pub.get("n_inputs") == model.n_inputs),
        "pessoa_time_s": pt,
        "speedup_vs_pessoa": (pt / model.build_time_s) if pt else None,
        "threads": int(numba.get_num_threads()),
        "model": model,
        "note": _PESSOA_NOTE,
    }


def synthesis_report(case, model, controller, *, kernel_load_s: float = 0.0) -> dict:
    """Report on a controller synthesised for a case study (the synthesis stage of :func:`case_report`).

    Parameters
    ----------
    case : stochabs_nb.studies.cases.Case or object
        The case study (``name``, ``x0`` and optionally ``published``).
    model : stochabs_nb.abstraction.SymbolicModel
        The symbolic model the controller was synthesised on.
    controller : stochabs_nb.synthesis.Controller
        The controller.
    kernel_load_s : float, optional
        Seconds spent loading the compiled kernels before the synthesis (not counted in its time).

    Returns
    -------
    dict
        The fields listed in :func:`case_report` for the synthesis stage.

    Raises
    ------
    InputError
        When ``controller`` is not a controller (no ``summary``), ``model`` not a symbolic model, ``case`` has no
        ``name``, or ``kernel_load_s`` is not a finite real ``>= 0``.

    References
    ----------
    The synthesis the paper runs with Pessoa on its case studies (Section 6: standard game algorithms; the
    specifications of Equation (6.1) (``example``) and Equation (6.2) (``DCmotor``), 3.02 s and 3.88 s on a 2 GHz
    Core i7), reported beside this machine's time.
    """
    if not hasattr(controller, "summary"):
        raise InputError(
            f"controller must be a Controller (stochabs_nb.synthesis.synthesize), got {type(controller).__name__}."
        )
    if not hasattr(model, "grid"):
        raise InputError(f"model must be a SymbolicModel, got {type(model).__name__}.")
    if not hasattr(case, "name"):
        raise InputError(f"case must be a Case (or an object with name and x0), got {type(case).__name__}.")
    kernel_load_s = real("kernel_load_s", kernel_load_s, nonnegative=True, hint="Seconds spent loading kernels.")
    d = {"stage": "synthesis", "case": case.name, "kernel_load_s": kernel_load_s}
    d.update(controller.summary(x0=case.x0))
    d["published_synthesis_time_s"] = (getattr(case, "published", {}) or {}).get("synthesis_time_s")
    d["eta"] = float(model.grid.eta)
    d["controller"] = controller
    x0 = getattr(case, "x0", None)
    if x0 is not None and (not d.get("x0_winning", True) or d.get("winning_states", 1) == 0):
        try:
            d["x0_explanation"] = x0_explanation(
                controller, x0, getattr(case, "labels", None), getattr(getattr(case, "system", None), "D", None)
            )
        except Exception as exc:  # noqa: BLE001 - a read-out; the report still prints
            d["x0_explanation"] = f"(no explanation: {exc})"
    return d


def case_report(case, model=None, controller=None, **kw) -> dict:
    """Report on the stage of a case study that the arguments leave open.

    Without ``model``, build the abstraction on the paper's grid and report on it; with ``model`` (and no
    ``controller``), synthesise the case's specification on it and report; with both, report on
    ``controller``.

    Parameters
    ----------
    case : stochabs_nb.studies.cases.Case or str
        ``"pendulum"`` (tau = 3, eta = 0.003288, [U]_0.5: 609^2 = 370881 states x 7 inputs)
        or ``"dc-motor"`` (tau = 0.01, eta = 0.01, [U]_0.1: 1001^2 = 1002001 states x 11 inputs), or a case
        object (``name``, ``system``, ``params``, ``spec``, ``labels``, ``x0``, ``published``).
    model : stochabs_nb.abstraction.SymbolicModel, optional
        A symbolic model of the case: the synthesis stage is reported.
    controller : stochabs_nb.synthesis.Controller, optional
        A controller synthesised on ``model``: reported as it is (no synthesis).
    **kw
        Abstraction stage: overrides ``tau``, ``eta``, ``mu`` and any keyword of
        :func:`stochabs_nb.abstraction.abstract` (``successors``, ``progress``, ``memory_budget``, ``rtol``,
        ``chunk_size``).  Synthesis stage: ``semantics`` (default: the model's successor mode).

    Returns
    -------
    dict
        Abstraction stage: ``stage, case, system, n_states, n_inputs, n_pairs, tau, eta, mu, successors_mode,
        index_dtype, build_time_s, memory_bytes, max_integration_error, integration_error_rigorous,
        integration_error_allowance, out_of_domain, out_of_domain_fraction, published_n_states,
        published_n_inputs, matches_published, pessoa_time_s, speedup_vs_pessoa, threads, model (the
        SymbolicModel), note``.
        Synthesis stage: ``stage``, ``case``, ``spec``, ``n_states``, ``n_inputs``, ``semantics``,
        ``winning_states``, ``winning_fraction``, ``x0``, ``x0_winning``, ``time_s`` (synthesis), ``n_aut``,
        ``acceptance``, ``published_synthesis_time_s`` (Pessoa, 2 GHz Core i7), ``kernel_load_s`` (first use
        of the Numba kernels in this process, not counted), ``eta``, ``explanation`` when nothing is winning,
        and ``controller`` (the Controller, for the simulation); the other fields of ``Controller.summary``.

    Raises
    ------
    InputError
        When ``case`` is neither a case nor a case name (or names no case), or a grid value (``tau``, ``eta``,
        ``mu``) or an abstraction keyword is refused.
    ValueError
        For a controller without its model, or keywords the synthesis stage does not take.
    TypeError
        For a keyword the abstraction stage does not take.
    MemoryBudgetError
        When the abstraction or the synthesis does not fit the memory budget (refused before allocating).
    SpecError
        When the case's specification or labels are refused by the synthesis, or the semantics does not suit the
        model.

    References
    ----------
    The build stages of the paper's Section 6: the symbolic model of Equation (5.1) (``T2``) on the paper's grid
    and the controller for the specification of Equation (6.1) (``example``) or Equation (6.2) (``DCmotor``),
    with the state and input counts and Pessoa's times the paper prints beside this machine's.
    """
    if controller is not None and model is None:
        raise ValueError("case_report: a controller needs the model it was synthesised on (model=...).")
    if model is None:
        case = _as_case(case)
        grid = paper_grid(case)
        for key in ("tau", "eta", "mu"):
            if key in kw:
                grid[key] = kw.pop(key)
        successors = kw.pop("successors", "nearest")
        prob = problem(case, successors=successors, abstract_kwargs=kw, **grid)
        return abstraction_report(case, prob.model())
    semantics = kw.pop("semantics", None)
    if kw:
        raise ValueError(f"case_report: unknown keyword(s) for the synthesis stage: {', '.join(sorted(kw))}.")
    case = _as_case(case)
    if controller is not None:
        return synthesis_report(case, model, controller)
    sem = semantics_of(semantics, model)
    t_load = warm_up((sem,))
    ctrl = synthesize(model, case.spec, case.labels, semantics=sem, system=getattr(case, "system", None))
    return synthesis_report(case, model, ctrl, kernel_load_s=t_load)


def _stage(d: Mapping[str, Any]) -> str:
    stage = d.get("stage")
    if stage in STAGES:
        return stage
    return "synthesis" if ("spec" in d or "winning_states" in d) else "abstraction"


def _format_abstraction(d: Mapping[str, Any]) -> str:
    err, allow = d["max_integration_error"], d.get("integration_error_allowance", float("nan"))
    lines = [
        f"Symbolic model S_q(Sigma) ({cite('T2')}) of the {d['case']} case study",
        f"  grid           : tau = {d['tau']:g}, eta = {d['eta']:g}, mu = {d['mu']}",
        f"  states         : {d['n_states']:,}"
        + (f"   (paper: {d['published_n_states']:,})" if d.get("published_n_states") else ""),
        f"  inputs         : {d['n_inputs']}"
        + (f"   (paper: {d['published_n_inputs']})" if d.get("published_n_inputs") else ""),
        f"  pairs          : {d['n_pairs']:,}  (successors: {d['successors_mode']}, {d['index_dtype']})",
        f"  out of domain  : {d['out_of_domain']:,} pairs ({100 * d['out_of_domain_fraction']:.2f}%) -> sink -1",
        f"  integration    : max error {err:.3g} ({err / d['eta']:.2e} eta, "
        f"{'rigorous bound' if d.get('integration_error_rigorous') else 'estimate'}); the design allows "
        f"{allow:.3g} (docs/integration_error.md)",
        f"  time           : {d['build_time_s']:.3f} s on {d['threads']} threads",
        f"  memory         : {d['memory_bytes'] / 2**20:.1f} MiB",
    ]
    if d.get("pessoa_time_s"):
        lines.append(
            f"  Pessoa (paper) : {d['pessoa_time_s']:g} s -> {d['speedup_vs_pessoa']:.0f}x faster (different hardware)"
        )
    return fit("\n".join(lines))


def _format_synthesis(d: Mapping[str, Any]) -> str:
    lines = [
        f"case {d.get('case')}: {d.get('spec')}  ({d.get('semantics')} semantics)",
        f"  symbolic model: {d.get('n_states')} states x {d.get('n_inputs')} inputs "
        f"(eta = {d.get('eta', float('nan')):g})",
        f"  automaton: {d.get('n_aut')} states ({d.get('automaton_kind')}, Spot acceptance {d.get('acceptance')})",
        f"  winning region: {d.get('winning_states')} states ({100 * d.get('winning_fraction', 0.0):.2f}%)",
    ]
    if "x0" in d:
        who = "paper's x0" if d.get("published_synthesis_time_s") is not None else "x0"
        lines.append(f"  {who} = {tuple(d['x0'])}: {'winning' if d.get('x0_winning') else 'NOT winning'}")
    if d.get("x0_explanation"):
        lines += ["    " + x for x in d["x0_explanation"].splitlines()]
    t = d.get("time_s")
    pub = d.get("published_synthesis_time_s")
    if t is not None:
        s = f"  synthesis time: {t:.3f} s"
        if pub:
            s += f" (Pessoa: {pub} s on a 2 GHz Core i7; different hardware)"
        if d.get("kernel_load_s"):
            s += f"; loading the compiled kernels took {d['kernel_load_s']:.2f} s more"
        lines.append(s)
    if d.get("explanation") and not d.get("x0_explanation"):
        lines.append("  " + d["explanation"].replace("\n", "\n  "))
    return fit("\n".join(lines))


def format_case_report(d: Mapping[str, Any]) -> str:
    """Human-readable text of a :func:`case_report` dict (either stage).

    Parameters
    ----------
    d : Mapping
        A dict returned by :func:`case_report` (its ``"stage"`` picks the layout; a dict without one is
        recognised by its keys: ``spec`` / ``winning_states`` mean a synthesis report).

    Returns
    -------
    str
        The report as printed by ``stochabs-nb case``.

    Raises
    ------
    InputError
        When ``d`` is not a mapping.
    KeyError
        When an abstraction report lacks one of its fields (``case``, ``tau``, ``eta``, ``n_states`` ...).

    References
    ----------
    Not from the paper: plain-text layout (:mod:`stochabs_nb.studies.textfmt`) of a :func:`case_report` dict;
    the symbolic model it describes is that of Equation (5.1) (``T2``).
    """
    if not isinstance(d, Mapping):
        raise InputError(f"format_case_report needs the dict of case_report, got {type(d).__name__}.")
    return _format_synthesis(d) if _stage(d) == "synthesis" else _format_abstraction(d)
