"""Interactive design dashboard (Jupyter widgets) for the quantisation parameters ``(tau, eta, mu)``.

A person tunes the precision ``epsilon``, the sampling time ``tau``, the state quantisation ``eta`` and the input
quantisation ``mu`` (plus ``q``, the theorem, the method for ``h(sigma, tau)`` and the convention) and sees at once

* ``h(sigma, tau)``, the lower bounds on ``epsilon`` of every rule (eq `lower_bound` for Theorem `main_theorem`,
  ``epsilon - beta(epsilon^q, tau)^{1/q} > h^{1/q}`` for Theorem `main_theorem2`, the P-weighted L2 rule of the sound
  convention, and ``"auto"``, the smallest of those that apply); a rule that does not apply (Theorem
  `main_theorem` for q = 2 in the sound convention, the weighted rule with continuous inputs or in the paper
  convention) shows one line "refused: ..." (docs/sound_theorems.md),
* which conditions of the chosen theorem hold and which one binds (eqs `bisim_cond1`/`bisim_cond`, or `bisim_cond2`),
* the largest admissible ``eta``, ``|X_q|``, ``|U_q|`` and the memory the abstraction would need,
* the guarantees of the inflated formula (Theorems `lemma2` and `lemma6`) as a table and as a plot of probability
  against inflation radius, and a plot of the ``epsilon`` lower bound against ``tau`` for every rule.

All the logic lives in pure functions (:func:`compute_readouts`, :func:`lower_bound_curve`,
:func:`guarantee_rows`, :func:`guarantee_curve`, :func:`build_and_synthesize`, the ``render_*`` and ``figure_*``
functions), which tests call directly; :class:`Dashboard` only renders their results.  The certificate is computed
once per ``q`` (:class:`CertificateCache`), so one control change costs one call of
:func:`stochabs_nb.bisimulation.design` per rule (the other rules for their lower bounds on ``epsilon``).

Every number says which convention produced it ("sound", the default, or "paper", the formulas as printed).
"""
from __future__ import annotations

import html
import math
import threading
import time
import traceback
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Mapping, Optional

import numpy as np

from stochabs_nb.core.conventions import CONVENTIONS

__all__ = [
    "Params", "CertificateCache", "compute_readouts", "lower_bound_curve", "guarantee_rows", "guarantee_curve",
    "render_readouts", "figure_bound_vs_tau", "figure_guarantees", "figure_build", "build_and_synthesize",
    "BuildResult", "Dashboard", "dashboard", "THEOREMS", "CONVENTIONS", "READOUT_NAMES", "CONTROL_NAMES",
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
_SHORT = {"lyapunov": "Thm main_theorem", "beta": "Thm main_theorem2", "weighted": "P-weighted L2",
          "auto": "auto (smallest)"}
#: names of the read-out widgets (``Dashboard.readouts[name]``; also attributes ``Dashboard.<name>_out``)
READOUT_NAMES = ("status", "h", "eps_lb", "conditions", "eta", "sizes", "guarantees")
#: names of the control widgets (``Dashboard.controls[name]``; also attributes ``Dashboard.<name>``)
CONTROL_NAMES = ("epsilon", "tau", "eta", "eta_auto", "mu", "finite_inputs", "q", "certificate", "theorem",
                 "h_method", "convention", "inflation", "horizon", "target")
#: certificate sources: the toolkit's own (LMI search) or the paper's printed P with its published constants
CERTIFICATE_SOURCES = {"own": "toolkit's own P (LMI search)", "printed": "printed P, published constants"}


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
        """Copy with some fields replaced."""
        return replace(self, **changes)


def _params(params) -> Params:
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
        """
        q = int(q)
        key = (q, source)
        if key not in self._certs:
            from stochabs_nb.analysis.certificates import certify

            if source == "own":
                self.n_certify_calls += 1
                self._certs[key] = certify(self.system, q, **self.certify_kwargs)
            elif source == "printed":
                if self.printed is None:
                    raise ValueError("No printed certificate for this system: pass case= (a case study) to the "
                                     "dashboard, or use the toolkit's own certificate.")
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
    from stochabs_nb.analysis.design import design as _design

    return float(_design(system, cert, tau, p.epsilon, mu=p.mu, theorem=theorem, h_method=p.h_method,
                         convention=p.convention, finite_inputs=p.finite_inputs, norm=p.norm).eps_lower_bound)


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
    p = _params(params)
    out: dict[str, Any] = dict(
        ok=False, error=None, feasible=False, message="", theorem=p.theorem, convention=p.convention, q=p.q,
        tau=p.tau, epsilon=p.epsilon, mu=p.mu, h=None, h_method=p.h_method, eps_lb={}, conditions=[],
        binding=None, eta_max=None, eta=p.eta, n_states=None, n_inputs=None, memory_bytes=None, guarantees=[],
        design=None, inflation=p.inflation, horizon=p.horizon, norm=p.norm, certificate=p.certificate,
        target=p.target, rule=None, refused=False)
    from stochabs_nb.analysis.design import design as _design

    try:
        d = _design(system, cert, p.tau, p.epsilon, mu=p.mu, theorem=p.theorem, h_method=p.h_method,
                    convention=p.convention, finite_inputs=p.finite_inputs, eta=p.eta, norm=p.norm)
    except ValueError as exc:
        out["error"] = str(exc)
        out["message"] = str(exc)
        try:
            out["eps_lb"] = _eps_lower_bounds(system, cert, p)
        except Exception:  # noqa: BLE001 - the message above is what the user must see
            pass
        if p.theorem != "auto":  # the rule does not apply while another one does: a refusal, not a bad setting
            try:
                _design(system, cert, p.tau, p.epsilon, mu=p.mu, theorem="auto", h_method=p.h_method,
                        convention=p.convention, finite_inputs=p.finite_inputs, eta=p.eta, norm=p.norm)
            except ValueError:
                pass
            else:
                out.update(refused=True, error=refusal_line(str(exc)))
        return out
    out.update(
        ok=True, design=d, feasible=bool(d.feasible), message=str(d.message or ""), h=_finite(d.h),
        h_method=getattr(d, "h_method", p.h_method), eta_max=_finite(d.eta_max), eta=_finite(d.eta),
        n_states=None if d.n_states is None else int(d.n_states),
        n_inputs=None if d.n_inputs is None else int(d.n_inputs),
        memory_bytes=None if d.memory_bytes is None else int(d.memory_bytes),
        binding=d.binding, rule=str(d.theorem),
        conditions=[dict(name=str(c.name), lhs=_finite(c.lhs), rhs=_finite(c.rhs), holds=bool(c.holds))
                    for c in (d.conditions or ())])
    # the other rules' bounds, with the same h and inputs ("auto": the design's rule is d.theorem)
    out["eps_lb"] = _eps_lower_bounds(system, cert, p, known={str(d.theorem): float(d.eps_lower_bound)})
    out["guarantees"] = guarantee_rows(system, cert, d, p, spec=spec, labels=labels) if d.feasible else []
    return out


# ------------------------------------------------------------------------------------------------ guarantees
def _atoms_line(spec, labels, r) -> str:
    """"W inflated by r; A eroded by r (negated)" for the formula, or "" (never raises)."""
    if not spec or not labels:
        return ""
    from stochabs_nb import guarantees as G

    try:
        return G.inflate_formula(spec, labels, r).describe()
    except Exception:  # noqa: BLE001 - a read-out line, never a traceback
        return ""


def _inflated_guarantees(system, cert, design_result, radius, horizon, convention="sound", target=None,
                         spec=None, labels=None) -> list:
    """Rows of the guarantee table for one inflation radius (see :func:`guarantee_rows`)."""
    from stochabs_nb import guarantees as G

    eps, r, N, tau = float(design_result.epsilon), float(radius), int(horizon), float(design_result.tau)
    q = int(getattr(design_result, "q", 1) or 1)
    q2 = 1 if convention == "paper" else q
    atoms = _atoms_line(spec, labels, r)
    cond_d = G.conditional_note(system)
    rows = []
    try:
        p2 = G.lemma2_probability(eps, r, q, convention)
        note2 = "; ".join(x for x in (f"Markov on E‖·‖^{q2}, each sampling instant", atoms, cond_d) if x)
    except ValueError as exc:
        p2, note2 = None, str(exc).splitlines()[0]
    row2 = dict(theorem="lemma2", what="pointwise in time (◇, ○): φ^ε′ at each k", radius=r, probability=p2,
                note=note2, min_radius=None, q=q2, atoms=atoms, conditional=cond_d)
    if target is not None and 0 < target < 1:
        row2["min_radius"] = float(G.lemma2_min_inflation(eps, target, q, convention))
    rows.append(row2)
    res = None
    cond6 = ""
    try:
        res = G.lemma6_from_objects(system, cert, design_result, r, N, convention=convention, region_name="D")
        b = res["bound"]
        p6 = float(b.probability)
        cond6 = res.get("conditional", "")
        note6 = "; ".join(x for x in (f"eq {b.regime}, α = {_fmt(res['alpha'].value)}, abstraction precision "
                                      f"{_fmt(res['precision'])}", atoms, cond6) if x)
    except ValueError as exc:
        p6, note6 = None, str(exc).splitlines()[0]
    row6 = dict(theorem="lemma6", what=f"over {{0, τ, …, {N}τ}}: φ^ε′ on the whole horizon", radius=r,
                probability=p6, note=note6, min_radius=None, atoms=atoms, conditional=cond6)
    if target is not None and 0 < target < 1:
        try:
            if res is None:  # r below the abstraction's precision: the inverse query does not depend on r
                res = G.lemma6_from_objects(system, cert, design_result, 1e3 * (1.0 + r + eps), N,
                                            convention=convention)
            row6["min_radius"] = float(G.lemma6_min_inflation(target, res["precision"], res["alpha"].value,
                                                              res["kappa"], res["alpha_lo"], res["q"], N, tau))
        except ValueError:
            pass
    rows.append(row6)
    return rows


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
    p = _params(params)
    eps = float(design_result.epsilon)
    r = float(p.inflation) if p.inflation is not None else 2.0 * eps
    return _inflated_guarantees(system, cert, design_result, r, p.horizon, convention=p.convention,
                                target=p.target, spec=spec, labels=labels)


def guarantee_curve(system, cert, design_result, params, radii=None) -> dict:
    """Probability lower bounds of Theorems `lemma2` and `lemma6` against the inflation radius.

    Parameters
    ----------
    system, cert, design_result, params
        As in :func:`guarantee_rows`.
    radii : array_like, optional
        Radii to evaluate (default: 60 points from ``epsilon`` to ``max(6 epsilon, 1.5 inflation)``).

    Returns
    -------
    dict
        ``radii``, ``radius`` (the current one) and one array per theorem key (``nan`` where it does not apply).
    """
    p = _params(params)
    eps = float(design_result.epsilon)
    r0 = float(p.inflation) if p.inflation is not None else 2.0 * eps
    if radii is None:
        radii = np.linspace(eps * 1.0001, max(6.0 * eps, 1.5 * r0), 60)
    radii = np.asarray(radii, dtype=float)
    series: dict = {}
    for r in radii:
        for row in _inflated_guarantees(system, cert, design_result, float(r), p.horizon,
                                        convention=p.convention):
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
    p = _params(params)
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


# ------------------------------------------------------------------------------------------------ formatting
def _fmt(x, digits=4) -> str:
    if x is None:
        return "—"
    x = float(x)
    if math.isinf(x):
        return "∞"
    if math.isnan(x):
        return "nan"
    if x == 0:
        return "0"
    if 1e-3 <= abs(x) < 1e5:
        return f"{x:.{digits}g}"
    return f"{x:.{digits - 1}e}"


def _fmt_int(n) -> str:
    return "—" if n is None else f"{int(n):,}"


def _fmt_bytes(b) -> str:
    if b is None:
        return "—"
    b = float(b)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if b < 1024 or unit == "TiB":
            return f"{b:.0f} {unit}" if unit == "B" else f"{b:.1f} {unit}"
        b /= 1024.0
    return f"{b:.1f} TiB"  # pragma: no cover


def _val(name: str, value, text: str) -> str:
    """A span carrying the exact value in ``data-value`` (read by the browser test) and the text to show."""
    v = "" if value is None else repr(float(value)) if isinstance(value, float) else str(value)
    return (f'<span class="sab-val sab-{name}" data-name="{name}" data-value="{html.escape(v)}">'
            f"{html.escape(text)}</span>")


def render_readouts(r: dict) -> dict:
    """HTML for each read-out widget from :func:`compute_readouts`'s dict.

    Parameters
    ----------
    r : dict
        :func:`compute_readouts`'s result.

    Returns
    -------
    dict
        ``{name: html}`` for every name of :data:`READOUT_NAMES`.  Numbers are wrapped in
        ``<span class="sab-val sab-NAME" data-value="...">`` carrying the exact value (``repr``), which the
        browser test reads.
    """
    conv = html.escape(str(r.get("convention")))
    out = {}
    if not r.get("ok") and r.get("refused"):
        full = str(r.get("message") or "")
        why = str(r.get("error") or "")
        why = why[len("refused: "):] if why.startswith("refused: ") else why
        out["status"] = (f'<div class="sab-message sab-refused" style="color:#b35900"><b>Refused</b> ({conv} '
                         f'convention): {html.escape(why)} — choose another theorem (e.g. auto)'
                         f'{"<details><summary>why</summary>" + html.escape(full) + "</details>" if full else ""}'
                         '</div>')
    elif not r.get("ok"):
        out["status"] = (f'<div class="sab-message sab-error" style="color:#b00020"><b>Setting rejected:</b> '
                         f'{html.escape(str(r.get("error")))}</div>')
    elif not r.get("feasible"):
        out["status"] = (f'<div class="sab-message sab-infeasible" style="color:#b35900"><b>Infeasible</b> '
                         f'({conv} convention): {html.escape(r.get("message") or "")}</div>')
    else:
        th = r["theorem"]
        thtxt = THEOREMS.get(th, th) + (f" → {_SHORT.get(r['rule'], r['rule'])}"
                                        if th == "auto" and r.get("rule") else "")
        out["status"] = (f'<div class="sab-message sab-feasible" style="color:#1b5e20"><b>Feasible</b> '
                         f'({conv} convention, {html.escape(thtxt)})'
                         f'{": " + html.escape(r["message"]) if r.get("message") else ""}</div>')
    out["h"] = (f"<b>h(σ, τ)</b> = {_val('h', r.get('h'), _fmt(r.get('h')))} "
                f"<small>(method {html.escape(str(r.get('h_method')))}"
                f"{', 2-norms' if r.get('norm') == '2' else ''}, second moment; {conv})</small>")
    lb = r.get("eps_lb") or {}
    cells = []
    for th in THEOREMS:
        v = lb.get(th)
        mark = " ◀" if th == r.get("theorem") else (" ◁" if th == r.get("rule") else "")
        if v is None and (lb.get(f"{th}_message") or th in lb):
            txt = refusal_line(lb.get(f"{th}_message", ""))
            cell = (f'<span class="sab-val sab-eps-lb-{th} sab-refused" data-name="eps-lb-{th}" data-value="">'
                    f"{html.escape(txt)}</span>")
        else:
            cell = f"ε &gt; {_val('eps-lb-' + th, v, _fmt(v))}"
        cells.append(f"<tr><td>{_SHORT[th]}{mark}</td><td>{cell}</td></tr>")
    out["eps_lb"] = (f"<b>ε lower bounds</b> at τ = {_fmt(r.get('tau'))} <small>({conv})</small>"
                     f"<table class='sab-table'>{''.join(cells)}</table>")
    rows = []
    for c in r.get("conditions") or []:
        bind = " (binding)" if c["name"] == r.get("binding") else ""
        ok = "✔" if c["holds"] else "✘"
        rows.append(f"<tr class='sab-cond'><td>{html.escape(c['name'])}{bind}</td><td>{_fmt(c['lhs'], 5)}</td>"
                    f"<td>≤</td><td>{_fmt(c['rhs'], 5)}</td><td>{ok}</td></tr>")
    out["conditions"] = ("<b>Conditions</b>" + (f"<table class='sab-table'><tr><th>condition</th><th>lhs</th>"
                                                f"<th></th><th>rhs</th><th></th></tr>{''.join(rows)}</table>"
                                                if rows else " —")
                         + f"<div>binding: {_val('binding', r.get('binding'), str(r.get('binding') or '—'))}</div>")
    em = r.get("eta_max")
    em_txt = "none" if (em is not None and em <= 0) else _fmt(em, 5)
    out["eta"] = (f"ε = {_val('epsilon', r.get('epsilon'), _fmt(r.get('epsilon'), 6))}, "
                  f"τ = {_val('tau', r.get('tau'), _fmt(r.get('tau'), 6))}; "
                  f"<b>largest admissible η</b> = {_val('eta-max', em, em_txt)}"
                  f"; η used = {_val('eta-used', r.get('eta'), _fmt(r.get('eta'), 5))}")
    out["sizes"] = (f"<b>|X_q|</b> = {_val('n-states', r.get('n_states'), _fmt_int(r.get('n_states')))}, "
                    f"<b>|U_q|</b> = {_val('n-inputs', r.get('n_inputs'), _fmt_int(r.get('n_inputs')))}, "
                    f"<b>memory</b> ≈ {_val('memory', r.get('memory_bytes'), _fmt_bytes(r.get('memory_bytes')))}")
    g = r.get("guarantees") or []
    if g:
        grow = []
        for row in g:
            prob = row.get("probability")
            ptxt = "n/a" if prob is None else f"{100 * prob:.1f} %"
            key = str(row["theorem"])
            mr = row.get("min_radius")
            grow.append(f"<tr><td>{html.escape(key)}</td><td>{html.escape(str(row.get('what', '')))}</td>"
                        f"<td>{_fmt(row.get('radius'))}</td>"
                        f"<td>{_val('prob-' + key, None if prob is None else float(prob), ptxt)}</td>"
                        f"<td>{_val('minr-' + key, mr, _fmt(mr))}</td>"
                        f"<td><small>{html.escape(str(row.get('note', '')))}</small></td></tr>")
        tgt = r.get("target")
        tgt_txt = "" if tgt is None else f" for {100 * float(tgt):.0f} %"
        out["guarantees"] = ("<b>Guarantees of the inflated formula</b>"
                             "<table class='sab-table'><tr><th>theorem</th><th>statement</th><th>radius ε′</th>"
                             f"<th>probability ≥</th><th>smallest ε′{tgt_txt}</th><th></th></tr>{''.join(grow)}"
                             "</table>")
    else:
        out["guarantees"] = "<b>Guarantees of the inflated formula</b>: — (needs a feasible design)"
    return out


# ------------------------------------------------------------------------------------------------ figures
def _png(fig) -> bytes:
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    return buf.getvalue()


def _figure(w=5.2, h=3.2):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h))


def figure_bound_vs_tau(curve: dict, params, eps_lb: Optional[dict] = None, as_png: bool = True):
    """Plot of the ``epsilon`` lower bounds against ``tau`` (both theorems), current ``(tau, epsilon)`` marked.

    Parameters
    ----------
    curve : dict
        :func:`lower_bound_curve`'s result.
    params : Params
        The current setting (``tau``, ``epsilon``, ``theorem``, ``convention``).
    eps_lb : dict, optional
        The bounds at the current ``tau`` (marked on the curves).
    as_png : bool
        Return PNG bytes (default) or the matplotlib ``Figure``.
    """
    p = _params(params)
    fig = _figure()
    ax = fig.add_subplot(111)
    styles = {"lyapunov": ("C0", "-", "Thm main_theorem"), "beta": ("C1", "-", "Thm main_theorem2"),
              "weighted": ("C2", "-", "P-weighted L2"), "auto": ("C3", ":", "auto (smallest)")}
    for th, (col, ls, lab) in styles.items():
        if curve.get(th) is None:
            continue
        y = np.asarray(curve.get(th), dtype=float)
        y = np.where(np.isfinite(y), y, np.nan)
        if not np.any(np.isfinite(y)):
            lab += " — n/a"  # the rule does not apply (or no epsilon works) at any tau shown
        ax.plot(curve["taus"], y, color=col, ls=ls, lw=2 if th == p.theorem else 1, label=lab)
        if eps_lb and eps_lb.get(th) is not None and np.isfinite(eps_lb[th]):
            ax.plot([p.tau], [eps_lb[th]], "o", color=col)
    ax.axhline(p.epsilon, color="k", ls="--", lw=1, label=f"ε = {_fmt(p.epsilon)}")
    ax.axvline(p.tau, color="grey", ls=":", lw=1)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("sampling time τ")
    ax.set_ylabel("lower bound on ε")
    ax.set_title(f"ε lower bound vs τ ({p.convention} convention)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    return _png(fig) if as_png else fig


def figure_guarantees(curve: dict, as_png: bool = True):
    """Plot of the probability lower bounds against the inflation radius.

    Parameters
    ----------
    curve : dict
        :func:`guarantee_curve`'s result.
    as_png : bool
        Return PNG bytes (default) or the matplotlib ``Figure``.
    """
    fig = _figure()
    ax = fig.add_subplot(111)
    for i, (k, v) in enumerate((k, v) for k, v in curve.items() if k not in ("radii", "radius")):
        ax.plot(curve["radii"], 100 * np.asarray(v, dtype=float), color=f"C{i}", label=str(k))
    ax.axvline(curve["radius"], color="k", ls="--", lw=1, label=f"ε′ = {_fmt(curve['radius'])}")
    ax.set_ylim(0, 100)
    ax.set_xlabel("inflation radius ε′")
    ax.set_ylabel("probability ≥ [%]")
    ax.set_title("Guarantee of the inflated formula", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    return _png(fig) if as_png else fig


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


def build_and_synthesize(system, design_result, spec, labels, x0=None, *, mu=None, progress=None, n_paths=20,
                         horizon=None, seed=0, max_states=5_000_000, refinement="abstract-run",
                         abstract_progress=None) -> BuildResult:
    """Build the abstraction of a design, synthesise ``spec`` on it and simulate closed-loop realisations.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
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
    """
    from stochabs_nb.abstraction import abstract
    from stochabs_nb.synthesis import synthesize

    if not design_result.feasible:
        raise ValueError(f"The design is infeasible; nothing to build. {design_result.message}")
    if design_result.n_states is not None and design_result.n_states > max_states:
        raise ValueError(f"|X_q| = {design_result.n_states:,} exceeds the dashboard's limit of {max_states:,} "
                         "states; increase epsilon or tau (or call stochabs_nb.abstract directly).")
    times = {}
    t = time.perf_counter()
    mu = design_result.mu if mu is None else mu
    report = progress or (lambda fraction, stage: None)
    report(0.0, "abstraction")
    model = abstract(system, design_result.tau, design_result.eta, mu=mu, progress=abstract_progress)
    times["abstract"] = time.perf_counter() - t
    report(0.7, "synthesis")
    t = time.perf_counter()
    ctrl = synthesize(model, spec, dict(labels))
    times["synthesize"] = time.perf_counter() - t
    report(0.9, "simulation")
    win = winning_initial_mask(ctrl)
    sim = None
    x0_win = False
    if x0 is not None:
        x0 = np.asarray(x0, dtype=float)
        x0_win = bool(ctrl.is_winning(x0))
        if x0_win and n_paths > 0:
            from stochabs_nb.simulation import simulate

            t = time.perf_counter()
            sim = simulate(system, ctrl, x0, n_paths, int(horizon or 10), refinement=refinement, seed=seed)
            times["simulate"] = time.perf_counter() - t
    report(1.0, "done")
    return BuildResult(model=model, controller=ctrl, simulation=sim, n_winning=int(win.sum()), x0_winning=x0_win,
                       times=times)


def figure_build(result: BuildResult, labels=None, as_png: bool = True):
    """Winning region and closed-loop realisations of a build.

    Parameters
    ----------
    result : BuildResult
        :func:`build_and_synthesize`'s result.
    labels : mapping, optional
        Regions to outline (boxes; their first two coordinates).
    as_png : bool
        Return PNG bytes (default) or the matplotlib ``Figure``.

    Notes
    -----
    A 2-D box grid is drawn as an image of the winning initial states; other grids as the first two coordinates of
    (at most 200 000) winning states.
    """
    model = result.model
    grid = model.grid
    win = winning_initial_mask(result.controller)
    fig = _figure(5.2, 4.2)
    ax = fig.add_subplot(111)
    if grid.dim == 2 and grid.lattice_to_state is None:
        img = win.reshape(tuple(int(s) for s in grid.shape))
        lo = grid.k_lo * grid.eta
        hi = (grid.k_lo + grid.shape - 1) * grid.eta
        ax.imshow(img.T, origin="lower", extent=(lo[0], hi[0], lo[1], hi[1]), aspect="auto", cmap="Greens",
                  vmin=0, vmax=1.6, interpolation="nearest")
    else:
        pts = grid.points(np.nonzero(win)[0][:200_000])
        ax.plot(pts[:, 0], pts[:, 1], ",", color="green")
    from matplotlib.patches import Rectangle

    for i, (name, reg) in enumerate((labels or {}).items()):
        for b in getattr(reg, "boxes", ()):
            if b.dim >= 2:
                ax.add_patch(Rectangle((b.lo[0], b.lo[1]), b.hi[0] - b.lo[0], b.hi[1] - b.lo[1], fill=False,
                                       ec=f"C{i + 1}", lw=1.5))
                ax.text(b.center[0], b.center[1], name, color=f"C{i + 1}", ha="center", va="center", fontsize=9)
    sim = result.simulation
    if sim is not None:
        for path in np.asarray(sim.paths)[:20]:
            ax.plot(path[:, 0], path[:, 1], lw=0.7, alpha=0.7, color="C0")
        ax.plot(*np.asarray(sim.paths)[0, 0, :2], "ko", ms=4)
    ax.set_xlabel("x₁")
    ax.set_ylabel("x₂")
    ax.set_title(f"winning region ({result.n_winning:,} of {grid.n_states:,} states) and realisations", fontsize=9)
    return _png(fig) if as_png else fig


# ------------------------------------------------------------------------------------------------ debounce
class _Debouncer:
    """Call ``fn`` once, ``delay`` seconds after the last :meth:`__call__` (synchronously when ``delay <= 0``)."""

    def __init__(self, fn: Callable[[], None], delay: float):
        self.fn = fn
        self.delay = float(delay)
        self._timer: Optional[threading.Timer] = None
        self._lock = threading.Lock()
        self.pending = False

    def __call__(self):
        if self.delay <= 0:
            self.fn()
            return
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
            self.pending = True
            self._timer = threading.Timer(self.delay, self._fire)
            self._timer.daemon = True
            self._timer.start()

    def _fire(self):
        with self._lock:
            self.pending = False
        self.fn()

    def flush(self):
        """Run a pending call now, or wait for a running one to finish (tests, notebooks and scripts use this
        instead of sleeping; it also keeps a worker thread from being cut off at interpreter exit)."""
        with self._lock:
            pending, timer = self.pending, self._timer
            if timer is not None:
                timer.cancel()
            self._timer = None
            self.pending = False
        if timer is not None and timer is not threading.current_thread():
            timer.join()
        if pending:
            self.fn()


# ------------------------------------------------------------------------------------------------ the widget
def _resolve_case(case):
    if case is None:
        return None
    if isinstance(case, str):
        from stochabs_nb.studies.cases import get_case

        return get_case(case)
    return case


try:  # the widget class needs ipywidgets; the pure functions above do not
    import ipywidgets as _w

    _VBox = _w.VBox
except ImportError:  # pragma: no cover
    _w = None
    _VBox = object


class Dashboard(_VBox):
    """The dashboard widget (an ``ipywidgets.VBox``); build it with :func:`dashboard`.

    Attributes
    ----------
    controls : dict
        Control widgets by name (:data:`CONTROL_NAMES`), also reachable as attributes (``dash.epsilon``...).
    readouts : dict
        Read-out ``HTML`` widgets by name (:data:`READOUT_NAMES`), also attributes ``dash.<name>_out``.
    state : dict
        The last :func:`compute_readouts` result.
    build_result : BuildResult or None
        The last result of the "Build and synthesise" button.
    certificates : CertificateCache
    timings : dict
        Seconds spent in the last cheap update, plot update and build.
    """

    def __init__(self, system, cert=None, *, spec=None, labels=None, x0=None, params: Params, eta_span=None,
                 debounce_s=0.3, curve_points=40, n_paths=20, certify_kwargs=None, max_states=5_000_000,
                 certificates: Optional[CertificateCache] = None):
        w = _w
        self.system = system
        self.spec = spec
        self.labels = dict(labels) if labels else {}
        self.x0 = None if x0 is None else np.asarray(x0, dtype=float)
        self.n_paths = int(n_paths)
        self.curve_points = int(curve_points)
        self.max_states = int(max_states)
        self.certificates = certificates or CertificateCache(system, cert, **(certify_kwargs or {}))
        self.state: dict = {}
        self.build_result: Optional[BuildResult] = None
        self.timings: dict = {}
        self._curve_cache: dict = {}
        self._syncing = False
        p = params
        span = float(eta_span if eta_span is not None else system.D.span)
        lay = w.Layout(width="420px")
        sty = {"description_width": "150px"}

        def logslider(desc, value, lo, hi, fmt=".4g", cont=True):
            value = float(value)
            return w.FloatLogSlider(value=value, base=10, min=lo, max=hi, step=0.01, description=desc,
                                    readout_format=fmt, continuous_update=cont, layout=lay, style=sty)

        le = math.log10(p.epsilon)
        lt = math.log10(p.tau)
        eta0 = p.eta if p.eta is not None else span / 100.0
        c = {
            "epsilon": logslider("precision ε", p.epsilon, le - 2, le + 1.5),
            "tau": logslider("sampling time τ", p.tau, lt - 1.5, lt + 1),
            "eta": logslider("state quantisation η", min(eta0, span), math.log10(span) - 5, math.log10(span)),
            "eta_auto": w.Checkbox(value=p.eta is None, description="η = largest admissible", indent=False),
            "mu": w.FloatText(value=float(p.mu), description="input quantisation μ", step=0.05, layout=lay,
                              style=sty),
            "finite_inputs": w.Checkbox(value=(_default_finite_inputs(system, self.certificates, p.q, p.certificate)
                                               if p.finite_inputs is None else bool(p.finite_inputs)),
                                        description="finite inputs [U]_μ (Remark remark5: μ = 0 in conditions)",
                                        indent=False, layout=w.Layout(width="420px")),
            "q": w.Dropdown(options=[1, 2], value=int(p.q), description="moment order q", layout=lay, style=sty),
            "certificate": w.Dropdown(options=[(v, k) for k, v in CERTIFICATE_SOURCES.items()
                                               if k == "own" or self.certificates.printed is not None],
                                      value=p.certificate, description="certificate", layout=lay, style=sty),
            "theorem": w.Dropdown(options=[(v, k) for k, v in THEOREMS.items()], value=p.theorem,
                                  description="theorem", layout=lay, style=sty),
            "h_method": w.Dropdown(options=_h_method_options(system),
                                   value=(p.h_method or "auto") + (_NORM2 if p.norm == "2" else ""),
                                   description="h(σ,τ) method", layout=lay, style=sty),
            "convention": w.ToggleButtons(options=list(CONVENTIONS), value=p.convention, description="convention",
                                          style=sty),
            "inflation": w.FloatText(value=float(p.inflation) if p.inflation is not None else 2.0 * p.epsilon,
                                     description="inflation radius ε′", step=0.01, layout=lay, style=sty),
            "horizon": w.BoundedIntText(value=int(p.horizon), min=1, max=100000, description="horizon N (steps)",
                                        layout=lay, style=sty),
            "target": w.BoundedFloatText(value=float(p.target), min=0.01, max=0.99, step=0.05,
                                         description="wanted probability", layout=lay, style=sty),
        }
        c["eta"].disabled = c["eta_auto"].value
        for name, ctl in c.items():
            ctl.add_class(f"sab-ctl-{name.replace('_', '-')}")
            setattr(self, name, ctl)
        self.controls = c
        self.readouts = {}
        for name in READOUT_NAMES:
            h = w.HTML(value="")
            h.add_class(f"sab-out-{name.replace('_', '-')}")
            self.readouts[name] = h
            setattr(self, f"{name}_out", h)
        self.tau_plot = w.Image(format="png", layout=w.Layout(width="460px"))
        self.guarantee_plot = w.Image(format="png", layout=w.Layout(width="460px"))
        self.build_button = w.Button(description="Build and synthesise", button_style="primary", icon="cogs",
                                     layout=w.Layout(width="220px"))
        self.build_button.add_class("sab-build")
        self.progress = w.FloatProgress(value=0.0, min=0.0, max=1.0, description="build",
                                        layout=w.Layout(width="420px"))
        self.build_out = w.HTML(value="")
        self.build_out.add_class("sab-out-build")
        self.build_log = w.Output()
        self.abstract_progress = None
        self.build_plot = w.Image(format="png", layout=w.Layout(width="520px", display="none"))  # shown after a build
        self._plots = _Debouncer(self._update_plots, debounce_s)

        for name, ctl in c.items():
            ctl.observe(self._on_change, names="value")
        self.build_button.on_click(self._on_build)

        ro = self.readouts
        left = w.VBox(layout=w.Layout(min_width="440px", width="440px"), children=[
                       w.HTML("<b>Quantisation parameters</b>"), c["epsilon"], c["tau"], c["eta_auto"], c["eta"],
                       c["mu"], c["finite_inputs"], w.HTML("<b>Method</b>"), c["q"], c["certificate"], c["theorem"],
                       c["h_method"],
                       c["convention"], w.HTML("<b>Guarantees</b>"), c["inflation"], c["horizon"],
                       c["target"]])
        right = w.VBox([ro["status"], ro["h"], ro["eps_lb"], ro["eta"], ro["sizes"], ro["conditions"]],
                       layout=w.Layout(flex="1 1 auto", padding="0 0 0 12px"))
        plots = w.HBox([w.VBox([self.tau_plot]), w.VBox([ro["guarantees"], self.guarantee_plot])])
        build = w.VBox([w.HBox([self.build_button, self.progress]), self.build_log, self.build_out, self.build_plot])
        title = w.HTML(f"<h3 style='margin:4px 0'>stochabs_nb design dashboard — {html.escape(system.name)}</h3>")
        super().__init__([title, w.HBox([left, right]), plots, build])
        self.add_class("sab-dashboard")
        self.refresh()
        self._plots()

    # -- reading the controls
    def params(self) -> Params:
        """The current setting of the controls."""
        c = self.controls
        return Params(epsilon=float(c["epsilon"].value), tau=float(c["tau"].value),
                      eta=None if c["eta_auto"].value else float(c["eta"].value), mu=float(c["mu"].value),
                      q=int(c["q"].value), theorem=c["theorem"].value, certificate=c["certificate"].value,
                      h_method=_split_method(c["h_method"].value)[0], norm=_split_method(c["h_method"].value)[1],
                      convention=c["convention"].value, finite_inputs=bool(c["finite_inputs"].value),
                      inflation=float(c["inflation"].value), horizon=int(c["horizon"].value),
                      target=float(c["target"].value))

    @property
    def cert(self):
        """The certificate for the current ``q`` and certificate source."""
        return self.certificates.get(self.controls["q"].value, self.controls["certificate"].value)

    # -- updates
    def _on_change(self, change):
        if self._syncing:
            return
        if change["owner"] is self.controls["eta_auto"]:
            self.controls["eta"].disabled = bool(change["new"])
        self.refresh()
        self._plots()

    def refresh(self) -> dict:
        """Recompute and display the cheap read-outs (called on every control change); returns the state."""
        t = time.perf_counter()
        p = self.params()
        try:
            cert = self.cert
            r = compute_readouts(self.system, cert, p, spec=self.spec, labels=self.labels)
        except ValueError as exc:
            r = dict(ok=False, error=str(exc), message=str(exc), convention=p.convention, theorem=p.theorem,
                     tau=p.tau, eps_lb={}, conditions=[], guarantees=[])
        except Exception as exc:  # noqa: BLE001 - the user sees a message, never a traceback
            r = dict(ok=False, error=f"internal error ({type(exc).__name__}): {exc}", convention=p.convention,
                     theorem=p.theorem, tau=p.tau, eps_lb={}, conditions=[], guarantees=[],
                     traceback=traceback.format_exc())
        self.state = r
        for name, text in render_readouts(r).items():
            self.readouts[name].value = text
        if r.get("ok") and self.controls["eta_auto"].value and r.get("eta"):
            self._syncing = True
            try:
                eta_ctl = self.controls["eta"]
                eta_ctl.value = min(max(float(r["eta"]), 10 ** eta_ctl.min), 10 ** eta_ctl.max)
            finally:
                self._syncing = False
        self.build_button.disabled = not (r.get("ok") and r.get("feasible") and self.spec)
        self.timings["refresh"] = time.perf_counter() - t
        return r

    def _curve(self, p: Params):
        key = (p.q, p.certificate, p.h_method, p.norm, p.convention, p.finite_inputs, p.mu)
        if key not in self._curve_cache:
            taus = np.geomspace(10 ** self.controls["tau"].min, 10 ** self.controls["tau"].max, self.curve_points)
            self._curve_cache[key] = lower_bound_curve(self.system, self.cert, p, taus=taus)
        return self._curve_cache[key]

    def _update_plots(self):
        t = time.perf_counter()
        p = self.params()
        r = self.state
        try:
            self.tau_plot.value = figure_bound_vs_tau(self._curve(p), p, r.get("eps_lb"))
            d = r.get("design")
            if r.get("ok") and d is not None and d.feasible:
                self.guarantee_plot.value = figure_guarantees(guarantee_curve(self.system, self.cert, d, p))
        except Exception as exc:  # noqa: BLE001 - shown, never raised into the front end
            self.readouts["status"].value += (f"<div class='sab-message' style='color:#b00020'>plot failed: "
                                              f"{html.escape(type(exc).__name__)}: {html.escape(str(exc))}</div>")
        self.timings["plots"] = time.perf_counter() - t

    def flush(self):
        """Run a pending (debounced) plot update now."""
        self._plots.flush()

    # -- build
    def _progress(self, fraction, stage=""):
        self.progress.value = min(max(float(fraction), 0.0), 1.0)
        self.progress.description = str(stage)[:12]

    def _on_build(self, _button=None):
        self.build(n_paths=self.n_paths)

    def build(self, n_paths=None) -> Optional[BuildResult]:
        """What the button does: build, synthesise, simulate and plot; problems are shown as a message."""
        t = time.perf_counter()
        r = self.state
        self.progress.value = 0.0
        self.build_plot.value = b""
        self.build_plot.layout.display = "none"
        if not (r.get("ok") and r.get("feasible")):
            self.build_out.value = "<span class='sab-message' style='color:#b35900'>Nothing to build: the current " \
                                   "setting is not feasible.</span>"
            return None
        if not self.spec:
            self.build_out.value = "<span class='sab-message'>No specification given (pass spec= and labels=).</span>"
            return None
        self.build_button.disabled = True
        self.build_out.value = f"Building {_fmt_int(r['n_states'])} states × {_fmt_int(r['n_inputs'])} inputs …"
        self.build_log.clear_output()
        try:
            with self.build_log:  # the abstraction's own (tqdm) progress bar appears here
                res = build_and_synthesize(self.system, r["design"], self.spec, self.labels, self.x0,
                                           mu=self.params().mu, progress=self._progress,
                                           n_paths=self.n_paths if n_paths is None else n_paths,
                                           horizon=self.params().horizon, max_states=self.max_states,
                                           abstract_progress=self.abstract_progress)
        except Exception as exc:  # noqa: BLE001 - the user sees a message, never a traceback
            self.build_out.value = (f"<span class='sab-message sab-error' style='color:#b00020'>Build failed: "
                                    f"{html.escape(str(exc))}</span>")
            self.build_button.disabled = False
            return None
        self.progress.value = 1.0
        self.build_result = res
        tt = ", ".join(f"{k} {v:.2f} s" for k, v in res.times.items())
        x0txt = "" if self.x0 is None else (f"; x0 = {np.array2string(self.x0, precision=3)} is "
                                           f"{'winning' if res.x0_winning else 'not winning'}")
        self.build_out.value = (f"winning region: {_val('n-winning', res.n_winning, _fmt_int(res.n_winning))} of "
                                f"{_fmt_int(res.model.n_states)} states{x0txt} <small>({tt})</small>")
        self.build_plot.value = figure_build(res, self.labels)
        self.build_plot.layout.display = ""
        self.build_button.disabled = False
        self.timings["build"] = time.perf_counter() - t
        return res


def _h_method_options(system) -> list:
    """Choices for the ``h`` method dropdown: ``"auto"`` (the convention's default) and the methods that apply."""
    from stochabs_nb.analysis import bounds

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


def dashboard(system=None, cert=None, *, case=None, spec=None, labels=None, x0=None, epsilon=None, tau=None,
              eta=None, mu=None, q=None, theorem=None, h_method=None, norm="inf", certificate="own",
              convention="sound", finite_inputs=None,
              inflation=None, horizon=None, debounce_s=0.3, curve_points=40, n_paths=20, certify_kwargs=None,
              max_states=5_000_000) -> Dashboard:
    """The interactive design dashboard: tune ``epsilon, tau, eta, mu`` and see bounds, sizes and guarantees.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem, optional
        The system (default: ``case.system``).
    cert : Certificate, optional
        Its certificate; computed once per ``q`` with :func:`stochabs_nb.certificates.certify` when omitted.
    case : Case or str, optional
        A case study (``"dc-motor"``, ``"pendulum"`` or a :class:`~stochabs_nb.cases.Case`): supplies the
        system, the specification, labels, ``x0`` and the paper's ``tau``, ``epsilon``, ``mu``, ``q``.
    spec, labels, x0
        Specification (Spot LTL), its regions and an initial state for the "Build and synthesise" button.
    epsilon, tau, eta, mu, q, theorem, h_method, norm, certificate, convention, finite_inputs, inflation, horizon
        Initial values of the controls (see :class:`Params`); ``certificate="printed"`` (with a case) starts
        from the paper's printed P and published constants (:func:`stochabs_nb.cases.paper_certificate`). ``eta=None`` selects "largest admissible";
        ``theorem=None`` picks ``"auto"`` in the sound convention (the applicable rule with the largest eta;
        Theorem `main_theorem` is refused there for q = 2) and, in the paper convention, the theorem with the
        smaller lower bound on ``epsilon`` at ``tau``.  ``finite_inputs=None`` takes the case's value (True for
        the case studies, Remark `remark5`), else the design module's default (the certificate's explicit
        choice, else True for a FiniteSet U and False for a box).
    debounce_s : float
        Delay before the plots follow a control change (0: synchronously).
    curve_points : int
        Number of ``tau`` values of the lower-bound plot.
    n_paths : int
        Closed-loop realisations drawn after a build.
    certify_kwargs : dict, optional
        Passed to ``certify`` (e.g. ``{"P": case.params["P"]}`` to try the paper's printed matrix).
    max_states : int
        The button refuses to build larger abstractions.

    Returns
    -------
    Dashboard
        An ``ipywidgets.VBox``; ``.controls`` and ``.readouts`` give the widgets by name, ``.state`` the last
        read-outs (:func:`compute_readouts`).
    """
    if _w is None:  # pragma: no cover
        raise ImportError("The dashboard needs ipywidgets >= 8 (pip install ipywidgets).")
    cs = _resolve_case(case)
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
    if cs is not None and "P" in cp:
        from stochabs_nb.studies.cases import paper_certificate

        printed = (lambda c=cs: paper_certificate(c))
    certs = CertificateCache(system, cert, printed=printed, **(certify_kwargs or {}))
    if finite_inputs is None:  # the design module's default: the certificate's explicit choice, else the input set
        finite_inputs = _default_finite_inputs(system, certs, q, certificate)
    if theorem is None and convention == "sound":
        theorem = "auto"  # the applicable sound rule with the largest eta (main_theorem is refused for q = 2)
    elif theorem is None:
        probe = Params(epsilon=epsilon, tau=tau, q=q, h_method=h_method, norm=norm, convention=convention,
                       finite_inputs=finite_inputs, mu=float(mu), certificate=certificate)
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
    params = Params(epsilon=float(epsilon), tau=float(tau), eta=None if eta is None else float(eta), mu=float(mu),
                    q=int(q), theorem=theorem, h_method=h_method, norm=norm, certificate=certificate,
                    convention=convention, finite_inputs=finite_inputs,
                    inflation=None if inflation is None else float(inflation), horizon=int(horizon))
    return Dashboard(system, cert, spec=spec, labels=labels, x0=x0, params=params, debounce_s=debounce_s,
                     curve_points=curve_points, n_paths=n_paths, certify_kwargs=certify_kwargs,
                     max_states=max_states, certificates=certs)


def _default_finite_inputs(system, certs: CertificateCache, q, source) -> bool:
    """What :func:`~stochabs_nb.bisimulation.design` assumes for ``finite_inputs=None`` (for the checkbox)."""
    from stochabs_nb.sets.boxes import FiniteSet

    if isinstance(system.U, FiniteSet):
        return True
    try:
        return bool(getattr(certs.get(q, source), "finite_inputs_default", False))
    except ValueError:
        return False


def _warm(cases=("dc-motor", "pendulum")) -> None:
    """Exercise the dashboard once per case study, including a small build (abstraction, synthesis, simulation),
    so that Numba's on-disk cache holds the compiled kernels."""
    coarse = {"dc-motor": dict(epsilon=1.5, tau=0.02), "pendulum": dict(epsilon=0.3)}
    for name in cases:
        d = dashboard(case=name, debounce_s=0, curve_points=8, **coarse.get(name, {}))
        if d.state.get("feasible") and d.state.get("n_states", 0) <= 200_000:
            d.build(n_paths=2)


if __name__ == "__main__":  # pragma: no cover - used by binder/postBuild
    import argparse

    ap = argparse.ArgumentParser(description="stochabs_nb dashboard helpers")
    ap.add_argument("--warm", action="store_true", help="fill the Numba cache by opening both case dashboards")
    a = ap.parse_args()
    if a.warm:
        t0 = time.perf_counter()
        _warm()
        print(f"dashboard warm-up done in {time.perf_counter() - t0:.1f} s")
