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

Eight modules: :mod:`.params` (one setting of the controls, the names, the certificate cache), :mod:`.certstore`
(the certificates on disk: a fresh kernel re-verifies a stored ``P`` instead of solving the SDP), :mod:`.state`
(every read-out as plain data, no widgets), :mod:`.build` (the "Build and synthesise" button as functions, one
progress callback for the whole build, the labels a grid cannot represent), :mod:`.render` (HTML and figures of
that data, a static snapshot), :mod:`.controls` (exact typed values beside fine log sliders, the debouncer),
:mod:`.view` (the :class:`Dashboard` widget and its layout: a header with Build and the progress display above
three tabs, Design, Guarantees and Build, that fit 1280 x 800) and :mod:`.app` (:func:`dashboard`, :func:`warm`).
How to use it and what each read-out means: docs/dashboard.md.
The "Build and synthesise" button is a
thin client of :class:`stochabs_nb.pipeline.Problem` (a rebuild after a change of the specification alone reuses
the symbolic model).  Every number says which convention produced it ("sound", the default, or "paper").
"""

from stochabs_nb.viz.dashboard.build import BUILD_STAGES, label_problem
from stochabs_nb.viz.dashboard.render import (
    BUILD_PLOT_PX,
    PLOT_PX,
    math_html,
    snapshot_html,
    _fmt,
    _fmt_bytes,
    _fmt_int,
    _val,
    figure_bound_vs_tau,  # noqa: F401
    figure_build,
    figure_guarantees,
    format_bytes,
    format_count,
    format_number,
    render_readouts,
)
from stochabs_nb.viz.dashboard.state import (
    CERTIFICATE_SOURCES,
    CONTROL_NAMES,
    CONVENTIONS,  # noqa: F401
    GUARANTEE_POINTS,
    READOUT_NAMES,
    RULES,
    SHORT_NAMES,
    THEOREMS,
    BuildResult,
    CertificateCache,
    Params,
    Setting,
    _auto_bound,
    _default_finite_inputs,
    _eps_lower_bound,
    _eps_lower_bounds,
    _h_method_options,
    _split_method,
    as_params,
    build_and_synthesize,
    build_problem,
    compute_readouts,
    eta_explanation,
    guarantee_curve,
    guarantee_rows,
    initial_setting,
    lower_bound_curve,
    refusal_line,
    winning_initial_mask,
)
from stochabs_nb.viz.dashboard.controls import SLIDER_DECADES, _Debouncer  # noqa: F401
from stochabs_nb.viz.dashboard.view import TAB_TITLES, Dashboard
from stochabs_nb.viz.dashboard.app import dashboard, warm

_params = as_params
_SHORT = SHORT_NAMES

__all__ = [
    "Params",
    "CertificateCache",
    "compute_readouts",
    "lower_bound_curve",
    "guarantee_rows",
    "guarantee_curve",
    "render_readouts",
    "figure_bound_vs_tau",
    "figure_guarantees",
    "figure_build",
    "build_and_synthesize",
    "BuildResult",
    "Dashboard",
    "dashboard",
    "THEOREMS",
    "CONVENTIONS",
    "READOUT_NAMES",
    "CONTROL_NAMES",
    "RULES",
    "CERTIFICATE_SOURCES",
    "refusal_line",
    "winning_initial_mask",
    "build_problem",
    "initial_setting",
    "Setting",
    "as_params",
    "GUARANTEE_POINTS",
    "SHORT_NAMES",
    "warm",
    "eta_explanation",
    "math_html",
    "snapshot_html",
    "PLOT_PX",
    "BUILD_PLOT_PX",
    "BUILD_STAGES",
    "TAB_TITLES",
    "SLIDER_DECADES",
    "label_problem",
]
