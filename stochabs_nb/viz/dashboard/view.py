"""The dashboard's view: the ipywidgets controls, read-outs, plots and the build button, and their layout.

:class:`Dashboard` reads :class:`~.state.Params` from its controls, asks :mod:`.state` for the read-outs and
:mod:`.render` for their HTML and figures; its exact-value controls with their log sliders are in
:mod:`.controls`, and :func:`~.app.dashboard` (re-exported here) builds it from a system or a case study.
"""

from __future__ import annotations

import html
import time
import traceback
from typing import Optional

import numpy as np

from stochabs_nb.core.conventions import CONVENTIONS
from stochabs_nb.pipeline import Problem, StageCache
from stochabs_nb.simulation import show_progress
from stochabs_nb.viz.dashboard.build import label_problem
from stochabs_nb.viz.dashboard.controls import SLIDER_DECADES, _Debouncer, _SliderControls
from stochabs_nb.viz.dashboard.render import (
    _fmt_int,
    _val,
    _x0_reason_html,
    figure_bound_vs_tau,
    figure_build,
    figure_guarantees,
    render_readouts,
    snapshot_html,
    BUILD_PLOT_PX,
    PLOT_PX,
)
from stochabs_nb.viz.dashboard.state import (
    CERTIFICATE_SOURCES,
    GUARANTEE_POINTS,
    READOUT_NAMES,
    THEOREMS,
    _NORM2,
    BuildResult,
    CertificateCache,
    Params,
    _default_finite_inputs,
    _h_method_options,
    _split_method,
    build_problem,
    compute_readouts,
    guarantee_curve,
    lower_bound_curve,
)

try:  # the widget class needs ipywidgets; the pure functions do not
    import ipywidgets as _w

    _VBox = _w.VBox
except ImportError:  # pragma: no cover
    _w = None
    _VBox = object

__all__ = ["Dashboard", "dashboard", "warm", "PLOT_PX", "BUILD_PLOT_PX", "TAB_TITLES", "SLIDER_DECADES"]  # noqa: F822

#: names defined in :mod:`.app` (the entry points build a Dashboard, so they import this module) and
#: re-exported here on first access, so that ``from stochabs_nb.viz.dashboard.view import dashboard`` keeps working
_FROM_APP = ("dashboard", "warm", "main")

#: compact type for the read-outs (the widgets' default line height is the 28 px of a control)
_CSS = (
    ".sab-dashboard .widget-html-content{line-height:1.35;font-size:13px}"
    ".sab-dashboard .widget-html{margin-top:1px;margin-bottom:1px}"
    ".sab-table{border-collapse:collapse}.sab-table td,.sab-table th{padding:0 6px;line-height:1.3;"
    "vertical-align:top}.sab-table td:first-child{white-space:nowrap}"
    ".sab-dashboard details summary{cursor:pointer}"
)
#: the tabs of the dashboard, in order (the header with Build and the progress display is above them)
TAB_TITLES = ("Design", "Guarantees", "Build")


def _one_line_error(prefix: str, exc: BaseException) -> str:
    """An exception as one line of HTML: its message's lines joined (a ValueError's text says what to change)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    if not isinstance(exc, ValueError):
        text = f"internal error ({type(exc).__name__}): {text}"
    return (
        f"<span class='sab-message sab-error' style='color:#b00020'>{html.escape(prefix)}: {html.escape(text)}</span>"
    )


class Dashboard(_SliderControls, _VBox):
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
        One certificate per ``q`` and source (re-verified from disk in a fresh kernel, :mod:`.certstore`).
    timings : dict
        Seconds spent in the last cheap update, plot update and build.

    Notes
    -----
    The widget callbacks (a control change, a slider drag, the Build button) never raise into the front end: a
    rejected setting, a failed plot or a failed build is shown as one line (the methods :meth:`refresh`,
    :meth:`build` and :meth:`unbuildable_reason` return it instead of raising).

    References
    ----------
    Theorem 5.1 (``main_theorem``) (Equation (5.3) (``bisim_cond1``), Equation (5.4) (``bisim_cond``), its lower
    bound Equation (5.5) (``lower_bound``)) and Theorem 5.3 (``main_theorem2``) (Equation (5.14)
    (``bisim_cond2``)): the read-outs of the Design tab; Theorem 5.12 (``lemma2``) and Theorem 5.10
    (``lemma6``): the Guarantees tab; Section 4 (``symbolic``): the symbolic model the Build tab makes.  The sound
    convention (default) departs from the printed formulas (errata E1, E3 in docs/errata.md); the widgets are
    ipywidgets (not from the paper).
    """

    def __init__(
        self,
        system,
        cert=None,
        *,
        spec=None,
        labels=None,
        x0=None,
        params: Params,
        eta_span=None,
        debounce_s=0.3,
        curve_points=40,
        n_paths=20,
        certify_kwargs=None,
        max_states=5_000_000,
        certificates: Optional[CertificateCache] = None,
        guarantee_points: int = GUARANTEE_POINTS,
    ):
        w = _w
        self.system = system
        self.spec = spec
        self.labels = dict(labels) if labels else {}
        self.x0 = None if x0 is None else np.asarray(x0, dtype=float)
        self.n_paths = int(n_paths)
        self.curve_points = int(curve_points)
        self.guarantee_points = int(guarantee_points)
        self.pipeline_cache = StageCache()
        self.max_states = int(max_states)
        self.certificates = certificates or CertificateCache(system, cert, **(certify_kwargs or {}))
        self.state: dict = {}
        self.build_result: Optional[BuildResult] = None
        self.timings: dict = {}
        self._curve_cache: dict = {}
        self._syncing = False
        self.progress_history: list = []
        self._slider_set_at: dict = {}
        p = params
        span = float(eta_span if eta_span is not None else system.D.span)
        self._eta_span = span
        lay = w.Layout(width="370px")
        sty = {"description_width": "130px"}
        self.sliders = {}

        exact = self._exact
        eta0 = p.eta if p.eta is not None else span / 100.0
        c = {
            "epsilon": exact("epsilon", "precision ε", p.epsilon),
            "tau": exact("tau", "sampling τ", p.tau),
            "eta": exact("eta", "state quant. η", min(eta0, span)),
            "eta_auto": w.Checkbox(value=p.eta is None, description="η = largest admissible", indent=False),
            "mu": w.FloatText(value=float(p.mu), description="input quant. μ", step=0.05, layout=lay, style=sty),
            "finite_inputs": w.Checkbox(
                value=(
                    _default_finite_inputs(system, self.certificates, p.q, p.certificate)
                    if p.finite_inputs is None
                    else bool(p.finite_inputs)
                ),
                description="finite inputs [U]_μ (Remark remark5)",
                indent=False,
                layout=w.Layout(width="370px"),
            ),
            "q": w.Dropdown(options=[1, 2], value=int(p.q), description="moment order q", layout=lay, style=sty),
            "certificate": w.Dropdown(
                options=[
                    (v, k)
                    for k, v in CERTIFICATE_SOURCES.items()
                    if k == "own" or self.certificates.printed is not None
                ],
                value=p.certificate,
                description="certificate",
                layout=lay,
                style=sty,
            ),
            "theorem": w.Dropdown(
                options=[(v, k) for k, v in THEOREMS.items()],
                value=p.theorem,
                description="theorem",
                layout=lay,
                style=sty,
            ),
            "h_method": w.Dropdown(
                options=_h_method_options(system),
                value=(p.h_method or "auto") + (_NORM2 if p.norm == "2" else ""),
                description="h(σ,τ) method",
                layout=lay,
                style=sty,
            ),
            "convention": w.ToggleButtons(
                options=list(CONVENTIONS),
                value=p.convention,
                description="convention",
                style={"description_width": "130px", "button_width": "110px"},
            ),
            "inflation": w.FloatText(
                value=float(p.inflation) if p.inflation is not None else 2.0 * p.epsilon,
                description="inflation radius ε′",
                step=0.01,
                layout=lay,
                style=sty,
            ),
            "horizon": w.BoundedIntText(
                value=int(p.horizon), min=1, max=100000, description="horizon N (steps)", layout=lay, style=sty
            ),
            "target": w.BoundedFloatText(
                value=float(p.target),
                min=0.01,
                max=0.99,
                step=0.05,
                description="wanted probability",
                layout=lay,
                style=sty,
            ),
        }
        c["eta"].disabled = self.sliders["eta"].disabled = c["eta_auto"].value
        for name, ctl in c.items():
            ctl.add_class(f"sab-ctl-{name.replace('_', '-')}")
            setattr(self, name, ctl)
        self.controls = c
        self._tau_range = (p.tau / 30.0, p.tau * 10.0)  # the lower-bound plot's tau axis (fixed: cached curves)
        self.readouts = {}
        for name in READOUT_NAMES:
            h = w.HTML(value="")
            h.add_class(f"sab-out-{name.replace('_', '-')}")
            self.readouts[name] = h
            setattr(self, f"{name}_out", h)
        self.q_note = w.HTML(value="")
        self.q_note.add_class("sab-q-note")
        # fixed-size plots: the PNGs are drawn at exactly this size (PLOT_PX) and never follow the table's width
        pw, ph = PLOT_PX
        self.tau_plot = w.Image(format="png", layout=w.Layout(width=f"{pw}px", height=f"{ph}px", flex="0 0 auto"))
        self.guarantee_plot = w.Image(format="png", layout=w.Layout(width=f"{pw}px", height=f"{ph}px", flex="0 0 auto"))
        self.guarantee_plot.add_class("sab-guarantee-plot")
        self.tau_plot.add_class("sab-tau-plot")
        self.build_button = w.Button(
            description="Build and synthesise", button_style="primary", icon="cogs", layout=w.Layout(width="200px")
        )
        self.build_button.add_class("sab-build")
        # one progress display for the whole build: abstraction, synthesis (its stages), simulation
        self.progress = w.FloatProgress(value=0.0, min=0.0, max=1.0, description="", layout=w.Layout(width="260px"))
        self.progress.add_class("sab-progress")
        self.progress_label = w.HTML(value="")
        self.progress_label.add_class("sab-progress-label")
        self.build_out = w.HTML(value="")
        self.build_out.add_class("sab-out-build")
        self.build_log = w.Output(layout=w.Layout(max_height="80px", overflow="auto"))
        self.abstract_progress = False  # no second (tqdm) bar: the build's progress display is self.progress
        bw, bh = BUILD_PLOT_PX
        self.build_plot = w.Image(
            format="png", layout=w.Layout(width=f"{bw}px", height=f"{bh}px", display="none")
        )  # shown after a build
        self.build_plot.add_class("sab-build-plot")
        self._plots = _Debouncer(self._update_plots, debounce_s)

        for name, ctl in c.items():
            ctl.observe(self._on_change, names="value")
        self.build_button.on_click(self._on_build)

        def row(name):
            return (
                w.HBox([self.sliders[name], c[name]], layout=w.Layout(width="370px"))
                if name in self.sliders
                else c[name]
            )

        ro = self.readouts
        rows = {}
        for name in ("epsilon", "tau", "eta"):
            rows[name] = row(name)
            rows[name].add_class(f"sab-ctl-{name}")  # holds the slider and the exact value
        design_controls = w.VBox(
            [
                rows["epsilon"],
                rows["tau"],
                c["eta_auto"],
                rows["eta"],
                c["mu"],
                c["finite_inputs"],
                c["q"],
                self.q_note,
                c["certificate"],
                c["theorem"],
                c["h_method"],
                c["convention"],
            ],
            layout=w.Layout(width="405px", flex="0 0 405px"),
        )
        design_readouts = w.VBox(
            [ro["status"], ro["h"], ro["eps_lb"], ro["eta"], ro["sizes"], ro["conditions"]],
            layout=w.Layout(width="370px", flex="0 0 370px", padding="0 6px", overflow="hidden"),
        )
        design_tab = w.HBox([design_controls, design_readouts, self.tau_plot])
        guarantee_controls = w.VBox(
            [c["inflation"], c["horizon"], c["target"]], layout=w.Layout(width="380px", flex="0 0 380px")
        )
        guarantee_tab = w.VBox(
            [w.HBox([guarantee_controls, self.guarantee_plot]), ro["guarantees"]],
        )
        build_tab = w.VBox([self.build_out, w.HBox([self.build_plot, self.build_log])])
        self.tabs = w.Tab(children=[design_tab, guarantee_tab, build_tab])
        for i, t in enumerate(TAB_TITLES):
            self.tabs.set_title(i, t)
        self.tabs.add_class("sab-tabs")
        design_tab.add_class("sab-tab-design")
        guarantee_tab.add_class("sab-tab-guarantees")
        build_tab.add_class("sab-tab-build")
        title = w.HTML(
            f"<b style='font-size:15px'>stochabs_nb design dashboard — {html.escape(system.name)}</b>",
            layout=w.Layout(width="380px"),
        )
        header = w.HBox(
            [title, self.build_button, self.progress, self.progress_label],
            layout=w.Layout(align_items="center"),
        )
        header.add_class("sab-header")
        style = w.HTML(f"<style>{_CSS}</style>", layout=w.Layout(display="none"))
        super().__init__([header, self.tabs, style], layout=w.Layout(width="1240px"))
        self.add_class("sab-dashboard")
        self._sync_q()
        self.refresh()
        self._plots()

    # -- reading the controls
    def params(self) -> Params:
        """The current setting of the controls.

        Returns
        -------
        Params
            What the controls show.
        """
        c = self.controls
        return Params(
            epsilon=float(c["epsilon"].value),
            tau=float(c["tau"].value),
            eta=None if c["eta_auto"].value else float(c["eta"].value),
            mu=float(c["mu"].value),
            q=int(c["q"].value),
            theorem=c["theorem"].value,
            certificate=c["certificate"].value,
            h_method=_split_method(c["h_method"].value)[0],
            norm=_split_method(c["h_method"].value)[1],
            convention=c["convention"].value,
            finite_inputs=bool(c["finite_inputs"].value),
            inflation=float(c["inflation"].value),
            horizon=int(c["horizon"].value),
            target=float(c["target"].value),
        )

    def problem(self) -> Problem:
        """The current setting as a :class:`~stochabs_nb.pipeline.Problem` (sharing this dashboard's cache).

        Returns
        -------
        Problem
            The system, the certificate of the current ``q`` and source, the controls' parameters, the
            specification, labels and ``x0``; builds after a change of the specification alone reuse the model.
        """
        p = self.params()
        return Problem(
            self.system,
            tau=p.tau,
            epsilon=p.epsilon,
            eta=p.eta,
            mu=p.mu,
            q=p.q,
            theorem=p.theorem,
            convention=p.convention,
            h_method=p.h_method,
            norm=p.norm,
            finite_inputs=p.finite_inputs,
            cert=self.cert,
            spec=self.spec,
            labels=self.labels,
            x0=self.x0,
            inflation=p.inflation,
            horizon=p.horizon,
            target=p.target,
            abstract_kwargs={"progress": self.abstract_progress},
            cache=self.pipeline_cache,
        )

    @property
    def cert(self):
        """The certificate for the current ``q`` and certificate source."""
        return self.certificates.get(self.controls["q"].value, self.controls["certificate"].value)

    # -- updates
    def _sync_q(self):
        """The printed certificate fixes q: the q control is set to its q and disabled while it is selected."""
        c = self.controls
        if c["certificate"].value == "printed":
            try:
                pq = self.certificates.printed_q()
            except Exception as exc:  # noqa: BLE001 - the read-outs say it through the certificate's error
                pq = None
                self.q_note.value = f"<small style='color:#b00020'>printed certificate: {html.escape(str(exc))}</small>"
            if pq is not None:
                if int(c["q"].value) != pq:
                    self._syncing = True
                    try:
                        c["q"].value = pq
                    finally:
                        self._syncing = False
                c["q"].disabled = True
                self.q_note.value = (
                    f"<small class='sab-message'>q = {pq} is fixed by the printed certificate (its constants are "
                    f"for q = {pq}); choose the toolkit's own certificate for another q.</small>"
                )
        else:
            c["q"].disabled = False
            self.q_note.value = ""

    def _on_change(self, change):
        if self._syncing:
            return
        owner = change.get("owner")
        if owner is self.controls["eta_auto"]:
            self.controls["eta"].disabled = self.sliders["eta"].disabled = bool(change["new"])
        for name in self.sliders:
            if owner is self.controls[name]:
                self._set_slider(name, self.controls[name].value, recentre=True)
        if owner is self.controls["certificate"] or owner is self.controls["q"]:
            self._sync_q()  # the printed certificate keeps its own q
        self.refresh()
        self._plots()

    def refresh(self) -> dict:
        """Recompute and display the cheap read-outs (called on every control change).

        Returns
        -------
        dict
            The new state (:func:`~.state.compute_readouts`, or the message of a rejected setting).
        """
        t = time.perf_counter()
        p = self.params()
        try:
            cert = self.cert
            r = compute_readouts(self.system, cert, p, spec=self.spec, labels=self.labels)
        except ValueError as exc:
            r = dict(
                ok=False,
                error=str(exc),
                message=str(exc),
                convention=p.convention,
                theorem=p.theorem,
                tau=p.tau,
                eps_lb={},
                conditions=[],
                guarantees=[],
            )
        except Exception as exc:  # noqa: BLE001 - the user sees a message, never a traceback
            r = dict(
                ok=False,
                error=f"internal error ({type(exc).__name__}): {exc}",
                convention=p.convention,
                theorem=p.theorem,
                tau=p.tau,
                eps_lb={},
                conditions=[],
                guarantees=[],
                traceback=traceback.format_exc(),
            )
        self.state = r
        for name, text in render_readouts(r).items():
            self.readouts[name].value = text
        if r.get("ok") and self.controls["eta_auto"].value and r.get("eta"):
            # the eta shown is the eta used, exactly (the slider's range follows it)
            self._syncing = True
            try:
                self.controls["eta"].value = float(r["eta"])
            finally:
                self._syncing = False
            self._set_slider("eta", float(r["eta"]))
        reason = self.unbuildable_reason(r)
        if reason:
            self.readouts["status"].value += (
                f"<div class='sab-message sab-unbuildable' style='color:#b35900'>Cannot build: "
                f"{html.escape(reason)}</div>"
            )
        warning = None if reason else self.label_warning(r)
        if warning:
            self.readouts["status"].value += (
                f"<div class='sab-message sab-label-warning' style='color:#b35900'>Build will refuse: "
                f"{html.escape(warning)}</div>"
            )
        self.build_button.disabled = not (r.get("ok") and r.get("feasible")) or bool(reason)
        self.build_button.tooltip = (
            f"Cannot build: {reason}"
            if reason
            else f"Build will refuse: {warning}"
            if warning
            else "Build, synthesise and simulate"
        )
        self.timings["refresh"] = time.perf_counter() - t
        return r

    def unbuildable_reason(self, r: Optional[dict] = None) -> Optional[str]:
        """Why a feasible setting still cannot be built (shown in the read-outs before Build), or None.

        Parameters
        ----------
        r : dict, optional
            Read-outs (default: the current :attr:`state`).

        Returns
        -------
        str or None
            The reason and what to change: no specification, an empty input grid, no state, or more states than
            the dashboard's ``max_states``.  A label the grid cannot represent is :meth:`label_warning`'s (Build
            stays enabled and refuses it at once, before the abstraction, with the same line).
        """
        r = self.state if r is None else r
        if not (r.get("ok") and r.get("feasible")):
            return None  # the read-outs already say why
        if not self.spec:
            return "no specification given (pass spec= and labels= to dashboard)."
        n_in, n_st = r.get("n_inputs"), r.get("n_states")
        if n_in is not None and n_in <= 0:
            return "the input grid U_q has no point for this mu; choose a positive mu below the span of U."
        if n_st is not None and n_st <= 0:
            return "the state grid [D]_eta has no point; choose a smaller eta."
        if n_st is not None and n_st > self.max_states:
            return (
                f"|X_q| = {n_st:,} states exceeds the dashboard's limit of {self.max_states:,}; choose a larger "
                "epsilon or tau (a larger eta), or pass a larger max_states."
            )
        return None

    def label_warning(self, r: Optional[dict] = None) -> Optional[str]:
        """A label of the specification that the grid at the design's ``eta`` cannot represent, or None.

        Shown in the read-outs before Build ("Build will refuse: label 'W' is thinner than one grid cell: 0.5 wide
        along ξ₁ < η = 0.548; ..."); a click on Build then fails at once, before the abstraction, with that line
        (:func:`~.build.build_problem`), never with an empty label.

        Parameters
        ----------
        r : dict, optional
            Read-outs (default: the current :attr:`state`).

        Returns
        -------
        str or None
            :func:`~.build.label_problem`'s line for the labels at ``r["eta"]`` (``None`` for a setting that is
            not feasible: the read-outs already say why).
        """
        r = self.state if r is None else r
        if not (r.get("ok") and r.get("feasible")) or not self.spec:
            return None
        try:
            return label_problem(self.labels, r.get("eta"), getattr(self.system, "D", None))
        except ValueError as exc:  # a callback never raises into the front end: the message is the warning
            return str(exc)

    def _curve(self, p: Params):
        key = (p.q, p.certificate, p.h_method, p.norm, p.convention, p.finite_inputs, p.mu)
        if key not in self._curve_cache:
            taus = np.geomspace(*self._tau_range, self.curve_points)
            self._curve_cache[key] = lower_bound_curve(self.system, self.cert, p, taus=taus)
        return self._curve_cache[key]

    def _update_plots(self):
        t = time.perf_counter()
        p = self.params()
        r = self.state
        ok = bool(r.get("ok"))
        d = r.get("design")
        try:
            if ok or r.get("refused") or r.get("eps_lb"):
                self.tau_plot.value = figure_bound_vs_tau(self._curve(p), p, r.get("eps_lb"))
            else:  # a rejected setting: no curve rather than a stale one
                self.tau_plot.value = b""
            if ok and d is not None and d.feasible:
                self.guarantee_plot.value = figure_guarantees(
                    guarantee_curve(self.system, self.cert, d, p, n=self.guarantee_points)
                )
                self.guarantee_plot.layout.visibility = "visible"
            else:  # no design: the curve of another setting would be stale
                self.guarantee_plot.value = b""
                self.guarantee_plot.layout.visibility = "hidden"
        except Exception as exc:  # noqa: BLE001 - shown, never raised into the front end
            self.tau_plot.value = b""
            self.guarantee_plot.value = b""
            self.readouts["status"].value += (
                f"<div class='sab-message' style='color:#b00020'>plot failed: "
                f"{html.escape(type(exc).__name__)}: {html.escape(' '.join(str(exc).split()))}</div>"
            )
        self.timings["plots"] = time.perf_counter() - t

    def flush(self):
        """Run a pending (debounced) plot update now.

        Returns
        -------
        None
        """
        self._plots.flush()

    # -- a static picture of the dashboard (saved with a notebook, shown before it runs)
    def snapshot_html(self) -> str:
        """The dashboard as static HTML: the current setting, every read-out and the plots (inline PNGs).

        Saved with the notebook as the ``text/html`` part of the dashboard's output, it shows the design before
        the notebook is run (or where widgets cannot be displayed); the live widget replaces it in a kernel.

        Returns
        -------
        str
            The HTML fragment (no script).
        """
        self.flush()
        return snapshot_html(
            f"stochabs_nb design dashboard — {self.system.name}",
            self.params(),
            {name: self.readouts[name].value for name in READOUT_NAMES},
            [self.tau_plot.value, self.guarantee_plot.value],
        )

    def _repr_mimebundle_(self, **kwargs):
        data = super()._repr_mimebundle_(**kwargs) or {}
        try:
            data["text/html"] = self.snapshot_html()
        except Exception:  # noqa: BLE001 - the widget still displays without its snapshot
            pass
        return data

    # -- build
    def _progress(self, fraction, stage=""):
        """The build's one progress display: the fraction of the whole build and the stage's name."""
        f = min(max(float(fraction), 0.0), 1.0)
        self.progress.value = f
        self.progress_label.value = (
            f"<span class='sab-progress-text'>{html.escape(str(stage))} ({100 * f:.0f} %)</span>" if stage else ""
        )
        self.progress_history.append((f, str(stage)))

    def _reset_progress(self):
        self.progress.value = 0.0
        self.progress.bar_style = ""
        self.progress_label.value = ""
        self.progress_history = []

    def _on_build(self, _button=None):
        self.build(n_paths=self.n_paths)

    def build(self, n_paths=None) -> Optional[BuildResult]:
        """What the button does: build, synthesise, simulate and plot; problems are shown as a message.

        A thin client of :meth:`problem` (:func:`~.state.build_problem`): a build after a change of the
        specification alone reuses the symbolic model.

        Parameters
        ----------
        n_paths : int, optional
            Closed-loop realisations (default: the dashboard's ``n_paths``).

        Returns
        -------
        BuildResult or None
            ``None`` when there was nothing to build or the build failed (the message is shown).
        """
        t = time.perf_counter()
        r = self.state
        self._reset_progress()  # never a stale 100 % of the last build
        self.build_plot.value = b""
        self.build_plot.layout.display = "none"
        if not (r.get("ok") and r.get("feasible")):
            self.build_out.value = (
                "<span class='sab-message' style='color:#b35900'>Nothing to build: the current "
                "setting is not feasible.</span>"
            )
            return None
        reason = self.unbuildable_reason(r)
        if reason:
            self.build_out.value = (
                f"<span class='sab-message' style='color:#b35900'>Cannot build: {html.escape(reason)}</span>"
            )
            return None
        self.build_button.disabled = True
        self.build_out.value = f"Building {_fmt_int(r['n_states'])} states × {_fmt_int(r['n_inputs'])} inputs …"
        self.progress_label.value = "<span class='sab-progress-text'>starting …</span>"
        # not Output.clear_output(): outside a kernel (a script, a test, IPython in a terminal) IPython's
        # clear_output writes the terminal escape "\x1b[2K\r" to stdout and stderr; emptying the outputs is the same
        self.build_log.outputs = ()
        res, error = None, None
        try:
            # The try sits *inside* the Output context: in a kernel, ``Output.__exit__`` shows any exception that
            # reaches it as a traceback and swallows it, so an ``except`` around the ``with`` would never run.
            # no tqdm bar anywhere (abstraction: progress=False; simulation: show_progress(None), even inside a
            # caller's show_progress()): self.progress is the one progress display
            with self.build_log, show_progress(None):
                try:
                    res = build_problem(
                        self.problem(),
                        progress=self._progress,
                        n_paths=self.n_paths if n_paths is None else n_paths,
                        horizon=self.params().horizon,
                        max_states=self.max_states,
                    )
                except Exception as exc:  # noqa: BLE001 - the user sees a message, never a traceback
                    error = exc
        finally:
            self.build_button.disabled = False  # always usable again, whatever happened
        if res is None:
            if error is None:  # pragma: no cover - only an Output context that swallowed a BaseException
                error = RuntimeError("the build stopped before it finished")
            self.build_out.value = _one_line_error("Build failed", error)
            self._reset_progress()
            self.progress_label.value = "<span class='sab-progress-text' style='color:#b00020'>failed</span>"
            self.tabs.selected_index = TAB_TITLES.index("Build")  # where the one-line message is
            return None
        self.progress.bar_style = "success"
        self.build_result = res
        tt = ", ".join(f"{k} {v:.2f} s" for k, v in res.times.items())
        x0txt = (
            ""
            if self.x0 is None
            else (f"; x0 = {np.array2string(self.x0, precision=3)} is {'winning' if res.x0_winning else 'not winning'}")
        )
        why = "" if self.x0 is None or res.x0_winning else getattr(res, "x0_explanation", "")
        self.build_out.value = (
            f"winning region: {_val('n-winning', res.n_winning, _fmt_int(res.n_winning))} of "
            f"{_fmt_int(res.model.n_states)} states{x0txt} <small>({tt})</small>{_x0_reason_html(why)}"
        )
        self.build_plot.value = figure_build(res, self.labels, x0=self.x0)
        self.build_plot.layout.display = ""
        self.build_button.disabled = False
        self.tabs.selected_index = TAB_TITLES.index("Build")
        self.timings["build"] = time.perf_counter() - t
        return res


def __getattr__(name):
    """``dashboard``, ``warm`` and ``main`` live in :mod:`.app` (PEP 562: imported on first access)."""
    if name in _FROM_APP:
        from stochabs_nb.viz.dashboard import app

        return getattr(app, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
