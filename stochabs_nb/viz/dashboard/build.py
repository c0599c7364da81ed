"""The dashboard's "Build and synthesise" button as plain functions: :func:`build_problem` (a thin client of
:class:`stochabs_nb.pipeline.Problem`), :func:`build_and_synthesize` and :class:`BuildResult`.

One progress callback ``progress(fraction, stage)`` follows the whole build: the abstraction, the synthesis (its
stage callback: parse, labels, translate, prepare, solve) and the simulation.
"""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass, field
from typing import Any, Mapping, Optional

import numpy as np

from stochabs_nb.core.coerce import real
from stochabs_nb.pipeline import Problem
from stochabs_nb.sets.grid import axis_range
from stochabs_nb.synthesis.explain import x0_explanation

__all__ = [
    "BuildResult",
    "winning_initial_mask",
    "build_problem",
    "build_and_synthesize",
    "label_problem",
    "BUILD_STAGES",
]

#: the stages of a build and the part ``[start, end]`` of the one progress display each takes
BUILD_STAGES = (("abstraction", 0.0, 0.6), ("synthesis", 0.6, 0.9), ("simulation", 0.9, 1.0))
#: the synthesis' own stages (the names its ``progress`` callback receives), in order
_SYNTHESIS_STEPS = ("parse", "labels", "translate", "prepare", "solve", "done")


def _stage_span(name: str):
    for n, a, b in BUILD_STAGES:
        if n == name:
            return a, b
    raise KeyError(name)  # pragma: no cover - internal


def _synthesis_reporter(report):
    """A callback for the synthesis' stage names that moves the build's progress within the synthesis' span."""
    a, b = _stage_span("synthesis")

    def say(step):
        step = str(step)
        i = _SYNTHESIS_STEPS.index(step) if step in _SYNTHESIS_STEPS else 0
        report(a + (b - a) * i / (len(_SYNTHESIS_STEPS) - 1), f"synthesis: {step}")

    return say


def _controller(problem, say):
    """``problem.controller()``, with the synthesis' progress callback where the pipeline passes one on."""
    try:
        takes = "progress" in inspect.signature(problem.controller).parameters
    except (TypeError, ValueError):  # pragma: no cover - a builtin
        takes = False
    return problem.controller(progress=say) if takes else problem.controller()


# ------------------------------------------------------------------------------------------------ labels vs eta
def _axis_name(i: int) -> str:
    return "ξ" + "₀₁₂₃₄₅₆₇₈₉"[i + 1] if i < 9 else f"ξ_{i + 1}"


def _has_grid_point(box, domain, eta: float) -> bool:
    """Whether some point ``k * eta`` of ``[D]_eta`` (each member box of ``domain``) lies in ``box`` (with the grid's
    tolerance, :func:`stochabs_nb.sets.grid.axis_range`); ``True`` when it cannot tell (no box structure)."""
    dboxes = getattr(domain, "boxes", None)
    if not dboxes:
        return True
    for d in dboxes:
        lo = np.maximum(np.asarray(box.lo, float), np.asarray(d.lo, float))
        hi = np.minimum(np.asarray(box.hi, float), np.asarray(d.hi, float))
        if lo.shape != hi.shape:
            return True
        if all(k0 <= k1 for k0, k1 in (axis_range(float(a), float(b), eta) for a, b in zip(lo, hi))):
            return True
    return False


def label_problem(labels: Optional[Mapping], eta, domain=None) -> Optional[str]:
    """The first label (a region of the specification: ``W``, ``Z``, a target or an obstacle) that the grid at
    ``eta`` cannot represent, as one line: what is thin, its width against ``eta``, and how to fix it.

    The synthesis refuses such a label (:func:`stochabs_nb.synthesis.spec.label_letters`: span below ``eta``, or
    no grid point) only after the abstraction is built; the dashboard says it in the read-outs before Build and
    :func:`build_problem` refuses before building anything.

    Parameters
    ----------
    labels : mapping or None
        Proposition name -> region (``Box`` or ``BoxUnion``; other objects are left to the synthesis' checks).
    eta : float or None
        The state quantisation of the grid (``None``: nothing to check).
    domain : Box or BoxUnion, optional
        The state set ``D``: a label with no point of ``[D]_eta`` is reported too.

    Returns
    -------
    str or None
        ``"label 'W' is thinner than one grid cell: 0.05 wide along ξ₂ < η = 0.1; ..."`` or ``"label 'W' holds no
        point of the grid [D]_η at η = ...; ..."``; ``None`` when every label has grid points.

    Raises
    ------
    InputError
        When ``eta`` is given but is not a positive number (:func:`stochabs_nb.sets.grid.axis_range`), or so
        small that the lattice indices of ``domain`` leave 64 bits.

    References
    ----------
    Section 2.1 (``II.A``): ``span`` of a box and the lattice ``[D]_eta``; Section 4 (``symbolic``): the states of
    the abstraction are the points of ``[D]_eta``, so a region narrower than ``eta`` may hold none of them.
    """
    if not labels or eta is None:
        return None
    eta = real("eta", eta, positive=True, hint="eta is the state quantisation of the grid.")
    for name, reg in labels.items():
        boxes = getattr(reg, "boxes", None)
        if not boxes:
            continue
        for b in boxes:
            widths = np.asarray(b.hi, float) - np.asarray(b.lo, float)
            i = int(np.argmin(widths))
            if widths[i] < eta * (1 - 1e-9):
                return (
                    f"label {name!r} is thinner than one grid cell: {widths[i]:.4g} wide along {_axis_name(i)} "
                    f"< η = {eta:.4g}; untick 'η = largest admissible' and type η ≤ {widths[i]:.4g}, or widen "
                    f"{name!r} to at least η."
                )
        if domain is not None and not any(_has_grid_point(b, domain, eta) for b in boxes):
            return (
                f"label {name!r} holds no point of the grid [D]_η at η = {eta:.4g} (it lies outside D or between "
                f"grid points); choose a smaller η or move {name!r} into D."
            )
    return None


# ------------------------------------------------------------------------------------------------ build + synthesise
@dataclass
class BuildResult:
    """What the "Build and synthesise" button produced.

    Attributes
    ----------
    model : SymbolicModel
    controller : Controller
    simulation : Simulation or None
        Closed-loop realisations from ``x0`` (``None`` when ``x0`` is not in the winning region).
    n_winning : int
        Number of abstract states from which the specification can be enforced.
    x0_winning : bool
    times : dict
        Seconds spent in ``abstract``, ``synthesize`` and ``simulate``.
    x0_explanation : str
        Why ``x0`` is not winning (:func:`stochabs_nb.synthesis.explain.x0_explanation`: its cell, whether it lies
        within ``eta / 2`` of the boundary of ``D``, which part of the specification fails, the nearest winning
        state), one line per fact; ``""`` when ``x0`` is winning or not given, one line ``"(no explanation: ...)"``
        when the diagnostic itself failed.

    References
    ----------
    Section 4 (``symbolic``): ``model`` is the symbolic model ``S_q(Sigma)`` on ``[D]_eta``, approximately
    bisimilar to the system by Theorem 5.1 (``main_theorem``) or Theorem 5.3 (``main_theorem2``) for the design's
    ``(tau, eta, mu)``; the controller (an automaton game on that model) and the realisations are the toolkit's
    own (the paper synthesises with the symbolic model but prints no algorithm for it).
    """

    model: Any
    controller: Any
    simulation: Any
    n_winning: int
    x0_winning: bool
    times: dict = field(default_factory=dict)
    x0_explanation: str = ""


def winning_initial_mask(controller) -> np.ndarray:
    """Abstract states from which the specification can be enforced (a run starting there is won).

    Parameters
    ----------
    controller : Controller
        :func:`stochabs_nb.synthesis.synthesize`'s result.

    Returns
    -------
    (n_states,) bool ndarray
        ``True`` where the state is winning from the automaton's initial state.

    Raises
    ------
    AttributeError
        When ``controller`` has neither ``initial_winning`` nor the tables ``letter_of_state``, ``aut_delta``,
        ``aut_init`` and ``winning`` of a :class:`~stochabs_nb.synthesis.controller.Controller`.

    References
    ----------
    Not from the paper: the winning region of the toolkit's synthesis (the product of the symbolic model with the
    specification's automaton), read at the automaton's initial state and each state's letter.
    """
    iw = getattr(controller, "initial_winning", None)
    if iw is not None:
        return np.asarray(iw() if callable(iw) else iw, dtype=bool)
    letters = np.asarray(controller.letter_of_state)
    q0 = np.asarray(controller.aut_delta)[int(controller.aut_init), letters]
    win = np.zeros(letters.shape[0], dtype=bool)
    ok = q0 >= 0
    idx = np.nonzero(ok)[0]
    win[idx] = np.asarray(controller.winning)[q0[idx], idx]
    return win


def build_problem(
    problem: Problem,
    *,
    progress=None,
    n_paths=20,
    horizon=None,
    seed=0,
    max_states=5_000_000,
    refinement="abstract-run",
) -> BuildResult:
    """The "Build and synthesise" button on a :class:`~stochabs_nb.pipeline.Problem`: model, controller, simulation.

    Parameters
    ----------
    problem : Problem
        With a precision ``epsilon`` (its design fixes the grid) or a grid ``(tau, eta, mu)``, a specification and
        labels, and ``x0`` for the closed-loop realisations (none without it).  Its cached stages are reused: a
        build after a change of the specification only re-synthesises.
    progress : callable, optional
        ``progress(fraction, stage)`` is called at the start of each stage (``"abstraction"``, ``"synthesis"``,
        ``"simulation"``, with the shares of :data:`BUILD_STAGES`), at each step of the synthesis
        (``"synthesis: solve"`` ...) where :meth:`Problem.controller` passes a progress callback on, and with
        ``(1.0, "done")`` at the end.  The fraction never decreases within a build.
    n_paths, horizon, seed, refinement
        Passed to :meth:`Problem.simulate` (``horizon`` in sampling steps, default 10).
    max_states : int
        Refuse (``ValueError``) to build more states than this.

    Returns
    -------
    BuildResult
        The model, the controller, the simulation (``None`` when ``x0`` is not winning), the winning count and the
        seconds spent in each stage.

    Raises
    ------
    ValueError
        Before anything is built: an infeasible design, more than ``max_states`` states, or a label the grid cannot
        represent (:func:`label_problem`: thinner than one cell at the design's ``eta``, or without a grid point);
        later, from the stages: no grid (neither ``epsilon`` nor ``eta``), no specification, or the synthesis'
        :class:`~stochabs_nb.synthesis.spec.SpecError` (a ``ValueError``) for a formula or labels it refuses.
    MemoryBudgetError
        When the abstraction, the synthesis or the simulation would exceed the memory budget (a ``ValueError``).

    References
    ----------
    Theorem 5.1 (``main_theorem``) and Theorem 5.3 (``main_theorem2``): the design's ``(tau, eta, mu)`` give the
    symbolic model of Section 4 (``symbolic``) that is approximately bisimilar to the system; the synthesis on it
    and the closed-loop realisations are the toolkit's (:class:`stochabs_nb.pipeline.Problem`).
    """
    if problem.epsilon is not None:
        d = problem.design()
        if not d.feasible:
            raise ValueError(f"The design is infeasible; nothing to build. {d.message}")
        if d.n_states is not None and d.n_states > max_states:
            raise ValueError(
                f"|X_q| = {d.n_states:,} exceeds the dashboard's limit of {max_states:,} "
                "states; increase epsilon or tau (or call stochabs_nb.abstract directly)."
            )
        eta = d.eta
    else:
        eta = getattr(problem, "eta", None)
    labels, system = getattr(problem, "labels", None), getattr(problem, "system", None)
    why = label_problem(labels, eta, getattr(system, "D", None)) if getattr(problem, "spec", None) else None
    if why:  # the synthesis would refuse it after the abstraction: say it before building anything
        raise ValueError(f"Nothing built: {why}")
    times = {}
    report = progress or (lambda fraction, stage: None)
    t = time.perf_counter()
    report(_stage_span("abstraction")[0], "abstraction")
    model = problem.model()
    times["abstract"] = time.perf_counter() - t
    t = time.perf_counter()
    report(_stage_span("synthesis")[0], "synthesis")
    ctrl = _controller(problem, _synthesis_reporter(report))
    times["synthesize"] = time.perf_counter() - t
    report(_stage_span("simulation")[0], "simulation")
    win = winning_initial_mask(ctrl)
    sim = None
    x0_win, x0_why = False, ""
    if problem.x0 is not None:
        x0_win = bool(ctrl.is_winning(problem.x0))
        if x0_win and n_paths > 0:
            t = time.perf_counter()
            sim = problem.simulate(int(n_paths), int(horizon or 10), refinement=refinement, seed=seed)
            times["simulate"] = time.perf_counter() - t
        if not x0_win:
            x0_why = _explain_x0(ctrl, problem.x0, labels, getattr(system, "D", None))
    report(1.0, "done")
    return BuildResult(
        model=model,
        controller=ctrl,
        simulation=sim,
        n_winning=int(win.sum()),
        x0_winning=x0_win,
        times=times,
        x0_explanation=x0_why,
    )


def _explain_x0(controller, x0, labels, domain) -> str:
    """:func:`x0_explanation`, or one line saying why there is none (a read-out: the build stands without it)."""
    try:
        return x0_explanation(controller, x0, labels, domain)
    except Exception as exc:  # noqa: BLE001 - a diagnostic of a finished build never fails the build
        text = " ".join(str(exc).split()) or "no message"
        return f"(no explanation: {type(exc).__name__}: {text})"


def build_and_synthesize(
    system,
    design_result,
    spec,
    labels,
    x0=None,
    *,
    mu=None,
    progress=None,
    n_paths=20,
    horizon=None,
    seed=0,
    max_states=5_000_000,
    refinement="abstract-run",
    abstract_progress=None,
) -> BuildResult:
    """Build the abstraction of a design, synthesise ``spec`` on it and simulate closed-loop realisations.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
        The system.
    design_result : Design
        A feasible design (its ``tau``, ``eta`` and ``mu`` are used).
    spec : str
        LTL formula (Spot syntax) over the names of ``labels``.
    labels : mapping
        Proposition name -> region.
    x0 : array_like, optional
        Initial state for the closed-loop realisations.
    mu : float, optional
        Input quantisation (default: the design's ``mu``).
    progress : callable, optional
        ``progress(fraction, stage)`` is called after each stage (``"abstraction"``, ``"synthesis"``,
        ``"simulation"``).
    abstract_progress : bool or None
        Passed to :func:`stochabs_nb.abstraction.abstract` as ``progress`` (its tqdm bar).
    n_paths, horizon, seed, refinement
        Passed to :func:`stochabs_nb.simulation.simulate` (``horizon`` in sampling steps, default 10).
    max_states : int
        Refuse (``ValueError``) to build more states than this.

    Returns
    -------
    BuildResult
        As :func:`build_problem` on the design's grid.

    Raises
    ------
    ValueError
        For an infeasible design or more than ``max_states`` states; an
        :class:`~stochabs_nb.core.coerce.InputError` (a ``ValueError``) from :class:`~stochabs_nb.pipeline.Problem`
        for a bad ``mu`` or ``x0``; and as :func:`build_problem` (thin labels, the synthesis' ``SpecError``).
    MemoryBudgetError
        As :func:`build_problem`.

    References
    ----------
    Theorem 5.1 (``main_theorem``) and Theorem 5.3 (``main_theorem2``): the design's grid gives the approximately
    bisimilar symbolic model of Section 4 (``symbolic``); synthesis and simulation as :func:`build_problem`.
    """
    if not design_result.feasible:
        raise ValueError(f"The design is infeasible; nothing to build. {design_result.message}")
    if design_result.n_states is not None and design_result.n_states > max_states:
        raise ValueError(
            f"|X_q| = {design_result.n_states:,} exceeds the dashboard's limit of {max_states:,} "
            "states; increase epsilon or tau (or call stochabs_nb.abstract directly)."
        )
    mu = design_result.mu if mu is None else mu
    prob = Problem(
        system,
        tau=design_result.tau,
        eta=design_result.eta,
        mu=mu,
        spec=spec,
        labels=dict(labels),
        x0=x0,
        abstract_kwargs={"progress": abstract_progress},
    )
    return build_problem(
        prob,
        progress=progress,
        n_paths=n_paths,
        horizon=horizon,
        seed=seed,
        max_states=max_states,
        refinement=refinement,
    )
