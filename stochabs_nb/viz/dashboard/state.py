"""The dashboard's state: its parameters and every read-out as plain data (no widgets, no figures).

:class:`Params` is one setting of the controls; :func:`compute_readouts`, :func:`lower_bound_curve`,
:func:`guarantee_rows` and :func:`guarantee_curve` compute what the dashboard shows for it; :func:`initial_setting`
turns the arguments of :func:`~stochabs_nb.viz.dashboard.dashboard` into a setting; :func:`build_problem` and
:func:`build_and_synthesize` are the "Build and synthesise" button, thin clients of
:class:`stochabs_nb.pipeline.Problem`.  The certificate is computed once per ``q`` (:class:`CertificateCache`), so
one control change costs one call of :func:`stochabs_nb.analysis.design.design` per rule.

Every number says which convention produced it ("sound", the default, or "paper", the formulas as printed).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Mapping, Optional

import numpy as np

from stochabs_nb.analysis import bounds
from stochabs_nb.analysis.certificates import certify
from stochabs_nb.analysis.design import design as _design
from stochabs_nb.core.conventions import CONVENTIONS
from stochabs_nb.pipeline import Problem, inflated_guarantees, resolve_case
from stochabs_nb.sets.boxes import FiniteSet

__all__ = [
    "Params",
    "CertificateCache",
    "compute_readouts",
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

#: theorem keys of :func:`stochabs_nb.bisimulation.design` and how the dashboard names them
THEOREMS = {
    "lyapunov": "Thm main_theorem (Lyapunov V; eqs bisim_cond1, bisim_cond)",
    "beta": "Thm main_theorem2 (beta, gamma; eq bisim_cond2)",
    "weighted": "P-weighted L2 rule (sound, finite inputs; docs/sound_theorems.md)",
    "auto": "auto (the applicable rule with the largest eta)",
}
#: the single rules (``"auto"`` chooses among them); short names for tables and plots
RULES = ("lyapunov", "beta", "weighted")
SHORT_NAMES = {
    "lyapunov": "Thm main_theorem",
    "beta": "Thm main_theorem2",
    "weighted": "P-weighted L2",
    "auto": "auto (smallest)",
}
#: names of the read-out widgets (``Dashboard.readouts[name]``; also attributes ``Dashboard.<name>_out``)
READOUT_NAMES = ("status", "h", "eps_lb", "conditions", "eta", "sizes", "guarantees")
#: names of the control widgets (``Dashboard.controls[name]``; also attributes ``Dashboard.<name>``)
CONTROL_NAMES = (
    "epsilon",
    "tau",
    "eta",
    "eta_auto",
    "mu",
    "finite_inputs",
    "q",
    "certificate",
    "theorem",
    "h_method",
    "convention",
    "inflation",
    "horizon",
    "target",
)
#: certificate sources: the toolkit's own (LMI search) or the paper's printed P with its published constants
CERTIFICATE_SOURCES = {"own": "toolkit's own P (LMI search)", "printed": "printed P, published constants"}
#: radii of the default guarantee curve (:func:`guarantee_curve`)
GUARANTEE_POINTS = 60


# ------------------------------------------------------------------------------------------------ parameters
@dataclass(frozen=True)
class Params:
    """One setting of the dashboard's controls.

    Parameters
    ----------
    epsilon : float
        Precision ``epsilon`` of the approximate bisimulation (> 0).
    tau : float
        Sampling time ``tau`` (> 0).
    eta : float or None
        State quantisation ``eta``; ``None`` lets :func:`~stochabs_nb.bisimulation.design` choose the largest
        admissible one.
    mu : float
        Input quantisation ``mu`` (the input set is ``[U]_mu``).
    q : int
        Moment order ``q`` of the delta-ISS-M_q property (1 or 2).
    theorem : {"lyapunov", "beta", "weighted", "auto"}
        Theorem `main_theorem` (``"lyapunov"``; the sound convention refuses it for q = 2), Theorem
        `main_theorem2` (``"beta"``), the P-weighted L2 rule (``"weighted"``, sound convention with finite inputs)
        or ``"auto"`` (the applicable rule with the largest eta), as :func:`~stochabs_nb.bisimulation.design`.
    h_method : str or None
        Method for ``h(sigma, tau)`` (:func:`stochabs_nb.bounds.moment_bound`); ``None`` = automatic.
    norm : {"inf", "2"}
        Matrix norm of Corollary `corollary1` (the paper's pendulum ``h`` used 2-norms, NOTES E8).
    certificate : {"own", "printed"}
        Which certificate (see :class:`CertificateCache`).
    convention : {"sound", "paper"}
        Formulas supported by the proofs (default) or as printed in the paper.
    finite_inputs : bool or None
        ``True``: inputs are piecewise constant in ``[U]_mu`` (Remark `remark5`, ``mu = 0`` in the conditions);
        ``None``: the design module's default (what the input set is, or the certificate's explicit choice).
    inflation : float or None
        Inflation radius ``epsilon'`` of the formula for the guarantee table (``None``: ``2 * epsilon``).
    horizon : int
        Number ``N`` of sampling steps for Theorem `lemma6`.
    target : float
        Wanted probability for the inverse query (smallest inflation radius that guarantees it).
    """

    epsilon: float
    tau: float
    eta: Optional[float] = None
    mu: float = 0.0
    q: int = 2
    theorem: str = "lyapunov"
    h_method: Optional[str] = None
    norm: str = "inf"
    certificate: str = "own"
    convention: str = "sound"
    finite_inputs: Optional[bool] = None
    inflation: Optional[float] = None
    horizon: int = 10
    target: float = 0.7

    def with_(self, **changes) -> "Params":
        """Copy with some fields replaced.

        Parameters
        ----------
        **changes
            Field names and their new values.

        Returns
        -------
        Params
            The copy.
        """
        return replace(self, **changes)


def as_params(params) -> Params:
    """A :class:`Params` from a :class:`Params` or a mapping of its fields (other keys are ignored).

    Parameters
    ----------
    params : Params or Mapping
        The setting.

    Returns
    -------
    Params
        The setting.

    Raises
    ------
    TypeError
        For anything else.
    """
    if isinstance(params, Params):
        return params
    if isinstance(params, Mapping):
        known = {k: v for k, v in params.items() if k in Params.__dataclass_fields__}
        return Params(**known)
    raise TypeError(f"params must be a Params or a mapping, got {type(params).__name__}.")


# ------------------------------------------------------------------------------------------------ certificates
class CertificateCache:
    """Certify a system once per ``q`` and keep the result.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
        The system to certify.
    cert : Certificate, optional
        A certificate already computed; it is used for its own ``q``.
    **certify_kwargs
        Passed to :func:`stochabs_nb.certificates.certify` (e.g. ``P``, ``kappa_hat``, ``V_scale``).

    Notes
    -----
    Certification solves an LMI (cvxpy), typically a fraction of a second to a few seconds; the dashboard never
    repeats it when only ``epsilon``, ``tau``, ``eta`` or ``mu`` change.
    """

    def __init__(self, system, cert=None, *, printed: Optional[Callable[[], Any]] = None, **certify_kwargs):
        self.system = system
        self.certify_kwargs = dict(certify_kwargs)
        self.printed = printed
        self._certs: dict = {}
        self.n_certify_calls = 0
        if cert is not None:
            self._certs[(int(cert.q), "own")] = cert

    def get(self, q: int, source: str = "own"):
        """The certificate for moment order ``q`` from ``source`` (computed on first use).

        ``source="printed"`` calls the ``printed`` factory (e.g. :func:`stochabs_nb.cases.paper_certificate`);
        a ``ValueError`` says so when there is none or when it was made for another ``q``.

        Parameters
        ----------
        q : int
            Moment order.
        source : {"own", "printed"}
            Which certificate (:data:`CERTIFICATE_SOURCES`).

        Returns
        -------
        Certificate
            The cached certificate.
        """
        q = int(q)
        key = (q, source)
        if key not in self._certs:
            if source == "own":
                self.n_certify_calls += 1
                self._certs[key] = certify(self.system, q, **self.certify_kwargs)
            elif source == "printed":
                if self.printed is None:
                    raise ValueError(
                        "No printed certificate for this system: pass case= (a case study) to the "
                        "dashboard, or use the toolkit's own certificate."
                    )
                c = self._certs.get("printed")
                if c is None:
                    c = self._certs["printed"] = self.printed()
                    self.n_certify_calls += 1
                if int(c.q) != q:
                    raise ValueError(f"The printed certificate is for q = {c.q}; set q = {c.q} to use it.")
                self._certs[key] = c
            else:
                raise ValueError(f"certificate source must be one of {tuple(CERTIFICATE_SOURCES)}, got {source!r}.")
        return self._certs[key]

    def __contains__(self, q) -> bool:
        return (int(q), "own") in self._certs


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
        ``conditions`` (list of dicts ``name, lhs, rhs, holds``), ``binding``,
        ``eta_max``, ``eta``, ``n_states``, ``n_inputs``, ``memory_bytes``, ``guarantees``
        (:func:`guarantee_rows`) and ``design`` (the :class:`~stochabs_nb.bisimulation.Design`, or ``None``).
        Nothing here raises for bad settings: the message is returned instead.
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
    out["guarantees"] = guarantee_rows(system, cert, d, p, spec=spec, labels=labels) if d.feasible else []
    return out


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
    """

    model: Any
    controller: Any
    simulation: Any
    n_winning: int
    x0_winning: bool
    times: dict = field(default_factory=dict)


def winning_initial_mask(controller) -> np.ndarray:
    """Abstract states from which the specification can be enforced (a run starting there is won).

    Parameters
    ----------
    controller : Controller
        :func:`stochabs_nb.synthesis.synthesize`'s result.

    Returns
    -------
    (n_states,) bool ndarray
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
        ``progress(fraction, stage)`` is called after each stage (``"abstraction"``, ``"synthesis"``,
        ``"simulation"``).
    n_paths, horizon, seed, refinement
        Passed to :meth:`Problem.simulate` (``horizon`` in sampling steps, default 10).
    max_states : int
        Refuse (``ValueError``) to build more states than this.

    Returns
    -------
    BuildResult
        The model, the controller, the simulation (``None`` when ``x0`` is not winning), the winning count and the
        seconds spent in each stage.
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
    times = {}
    t = time.perf_counter()
    report = progress or (lambda fraction, stage: None)
    report(0.0, "abstraction")
    model = problem.model()
    times["abstract"] = time.perf_counter() - t
    report(0.7, "synthesis")
    t = time.perf_counter()
    ctrl = problem.controller()
    times["synthesize"] = time.perf_counter() - t
    report(0.9, "simulation")
    win = winning_initial_mask(ctrl)
    sim = None
    x0_win = False
    if problem.x0 is not None:
        x0_win = bool(ctrl.is_winning(problem.x0))
        if x0_win and n_paths > 0:
            t = time.perf_counter()
            sim = problem.simulate(int(n_paths), int(horizon or 10), refinement=refinement, seed=seed)
            times["simulate"] = time.perf_counter() - t
    report(1.0, "done")
    return BuildResult(
        model=model, controller=ctrl, simulation=sim, n_winning=int(win.sum()), x0_winning=x0_win, times=times
    )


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


def _h_method_options(system) -> list:
    """Choices for the ``h`` method dropdown: ``"auto"`` (the convention's default) and the methods that apply."""
    opts = ["auto"]
    for m in getattr(bounds, "METHODS", ()):
        if m == "exact_linear" and not system.is_linear:
            continue
        if m == "contraction" and system.is_linear:
            continue
        opts.append(str(m))
        if m == "corollary1":
            opts.append(str(m) + _NORM2)
    return opts


_NORM2 = " (2-norms)"


def _split_method(value: str):
    """Dropdown value -> ``(h_method or None, norm)``."""
    norm = "2" if value.endswith(_NORM2) else "inf"
    m = value[: -len(_NORM2)] if norm == "2" else value
    return (None if m == "auto" else m), norm


def _default_finite_inputs(system, certs: CertificateCache, q, source) -> bool:
    """What :func:`~stochabs_nb.bisimulation.design` assumes for ``finite_inputs=None`` (for the checkbox)."""
    if isinstance(system.U, FiniteSet):
        return True
    try:
        return bool(getattr(certs.get(q, source), "finite_inputs_default", False))
    except ValueError:
        return False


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
        Without a system or a case, for a non-positive ``epsilon`` or ``tau``, an unknown theorem or convention.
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
