"""The paper's figures (its Section 6, Case Studies) from a :class:`~stochabs_nb.simulation.Simulation`.

* :func:`plot_realizations` -- a few realisations of the closed-loop solution process and the
  (unique) input signal: Figure 1 (``fig1``) (pendulum: input on top, states below) and Figure 3 (``fig11``)
  (DC motor: states left, input right);
* :func:`plot_rms_distance` -- the square root of the average squared distance ``||xi(t)||_W^2``
  to regions (pendulum ``W1``, ``W2``), over the simulated experiments, on two vertical scales:
  Figure 2 (``fig3``) (2 x 2 panels);
* :func:`plot_mean_distance` -- the average distance ``||xi(t)||_W`` (DC motor ``W``, ``Z``),
  Figure 4 (``fig22``) (2 x 2 panels);
* :func:`write_case_figures` -- the case's figures as PNG files.

Given ``figure="fig1"`` (a figure label of the paper; :func:`case_figures` passes the tag of a paper's case), the
figure's title names the paper's printed figure it reproduces: "... (as Figure 1 (fig1) of the paper)".

Distances are the inf-norm point-to-set distances ``||x||_W = inf_{w in W} ||x - w||`` (errata E8).
The top row shows the full vertical range, the bottom row zooms to ``[0, 1.05 eps]`` with the
precision ``eps`` drawn as a dashed line, which is what the paper's two scales compare against.
Everything works with a non-interactive backend (``Agg``); functions return the ``Figure``.
"""

from __future__ import annotations

import os
from typing import Mapping, Optional, Sequence

import numpy as np
from matplotlib.figure import Figure

from stochabs_nb.core import paper as _paper
from stochabs_nb.core.coerce import InputError, choice, integer, real
from stochabs_nb.simulation.result import Simulation

__all__ = [
    "plot_realizations",
    "plot_rms_distance",
    "plot_mean_distance",
    "write_case_figures",
    "case_figures",
    "spec_horizon",
    "FIGURE_KINDS",
    "DEFAULT_FIGURES",
]


def _figure(figsize):
    return Figure(figsize=figsize, layout="constrained")


def _check_sim(sim) -> None:
    if not isinstance(sim, Simulation):
        raise InputError(f"sim must be a Simulation (the result of stochabs_nb.simulate), got {type(sim).__name__}.")


def _check_regions(regions, n: int) -> dict:
    if not hasattr(regions, "items"):
        raise InputError(f"regions must be a mapping {{name: Box or BoxUnion}}, got {type(regions).__name__}.")
    out = {}
    for nm, reg in regions.items():
        boxes = getattr(reg, "boxes", (reg,))
        if not all(hasattr(b, "lo") and hasattr(b, "hi") and np.shape(b.lo) == (n,) for b in boxes):
            raise InputError(f"regions[{nm!r}] must be a Box or BoxUnion of dimension {n} (the system's), got {reg!r}.")
        out[str(nm)] = reg
    return out


def _check_eps(eps) -> Optional[float]:
    return real("eps", eps, positive=True, allow_none=True, hint="It is the precision drawn on the zoomed panels.")


#: colours of the region bands (W, Z, W1, W2 ...), distinct from the realisations' first colours
_REGION_COLORS = ("tab:green", "tab:purple", "tab:olive", "tab:cyan")


def _check_t_end(t_end, t) -> float:
    """The end of the time axis: ``t_end`` (checked) or the simulation's last time."""
    t_end = real("t_end", t_end, positive=True, allow_none=True, hint="It is where the time axis ends (seconds).")
    return float(t[-1]) if t_end is None else float(t_end)


def _paper_figure(figure) -> str:
    """The title's suffix for a figure label of the paper (``"fig1"`` -> `` (as Figure 1 (fig1) of the paper)``)."""
    if figure is None:
        return ""
    if not isinstance(figure, str) or figure not in _paper.labels("figure"):
        raise InputError(
            f"figure must be a figure label of the paper ({', '.join(_paper.labels('figure'))}) or None, "
            f"got {figure!r}."
        )
    return f" (as {_paper.cite(figure)} of the paper)"


def _state_names(n):
    return [f"$\\xi_{i + 1}$" for i in range(n)]


def plot_realizations(
    sim,
    n_show: int = 5,
    layout: str = "vertical",
    state_names: Optional[Sequence[str]] = None,
    input_name: str = "$\\upsilon$",
    regions: Optional[Mapping[str, object]] = None,
    title: Optional[str] = None,
    domain=None,
    t_end: Optional[float] = None,
    *,
    figure: Optional[str] = None,
):
    """A few realisations of ``xi_{x0 upsilon}`` and the input signal (Figure 1 (``fig1``) / Figure 3 (``fig11``)).

    Parameters
    ----------
    sim : Simulation
        Fine paths are used when stored, otherwise the sampled states.
    n_show : int
        Number of realisations drawn.
    layout : {"vertical", "horizontal"}
        ``"vertical"``: input on top, states below (Figure 1 (``fig1``)); ``"horizontal"``: states left,
        input right (Figure 3 (``fig11``)).
    regions : mapping, optional
        ``{name: Box}`` whose per-coordinate bounds are shaded in the state panels (not where a region
        spans the whole ``domain`` in that coordinate).
    domain : Box, optional
        The domain ``D``, drawn as dotted lines (the paths may leave it between sampling times).
    state_names : sequence of str, optional
        Axis labels of the states (default ``xi_1, xi_2, ...``).
    input_name : str
        Axis label of the input.
    title : str, optional
        The figure's title.
    t_end : float, optional
        End of the time axis (default: the simulation's last time, its horizon); the axis starts at 0.
    figure : str, optional
        The label of the paper's figure this one reproduces (``"fig1"``, ``"fig11"``): the default title ends with
        "(as Figure 1 (fig1) of the paper)".

    Returns
    -------
    matplotlib.figure.Figure
        The figure.  Every state panel has a legend naming the realisations, each shaded region band and the
        domain's bounds ``D`` (dotted); every axis is labelled.

    Raises
    ------
    InputError
        When ``sim`` is not a :class:`~stochabs_nb.simulation.Simulation`, ``layout`` is neither ``"vertical"``
        nor ``"horizontal"``, ``n_show`` is not an integer of at least 1, ``state_names`` does not give one label
        per state, a region is not a box (union) of the state's dimension, ``t_end`` is not a positive number, or
        ``figure`` is not a figure label of the paper.

    References
    ----------
    Figure 1 (``fig1``) and Figure 3 (``fig11``) of the paper: a few realisations of the closed-loop solution
    process of Equation (6.1) (``example``) / Equation (6.2) (``DCmotor``) and the (unique) input signal; drawn
    with matplotlib.
    """
    _check_sim(sim)
    suffix = _paper_figure(figure)
    choice("layout", layout, ("vertical", "horizontal"))
    n_show = max(1, min(integer("n_show", n_show, low=1, hint="It is the number of realisations drawn."), sim.n_paths))
    t = sim.times(fine=True)
    X = sim.paths if sim.paths is not None else sim.samples
    n = X.shape[2]
    names = list(state_names) if state_names else _state_names(n)
    if len(names) != n:
        raise InputError(f"state_names must give one label per state ({n}), got {len(names)}.")
    if regions is not None:
        regions = _check_regions(regions, n)
    if layout == "vertical":
        fig = _figure((8, 2.2 * (n + 1)))
        axes = fig.subplots(n + 1, 1, sharex=True)
        ax_u, ax_x = axes[0], list(axes[1:])
    else:
        fig = _figure((11, 2.6 * n))
        gs = fig.add_gridspec(n, 2)
        ax_x = [fig.add_subplot(gs[i, 0]) for i in range(n)]
        ax_u = fig.add_subplot(gs[:, 1])
    t_end = _check_t_end(t_end, t)
    colors = [f"C{i % 10}" for i in range(n_show)]
    for i, ax in enumerate(ax_x):
        for p in range(n_show):
            ax.plot(t, X[p, :, i], lw=0.8, color=colors[p], alpha=0.85, label="realisations" if p == 0 else None)
        if regions:
            for j, (nm, reg) in enumerate(regions.items()):
                shown = False
                for b in getattr(reg, "boxes", (reg,)):
                    lo, hi = float(b.lo[i]), float(b.hi[i])
                    full = domain is not None and lo <= float(domain.lo[i]) and hi >= float(domain.hi[i])
                    if not full:
                        col = _REGION_COLORS[j % len(_REGION_COLORS)]
                        ax.axhspan(lo, hi, color=col, alpha=0.28, lw=0, label=None if shown else f"{nm} ({names[i]})")
                        for v in (lo, hi):
                            ax.axhline(v, color=col, lw=0.8, alpha=0.9)
                        shown = True
        if domain is not None:
            for k, v in enumerate((float(domain.lo[i]), float(domain.hi[i]))):
                ax.axhline(v, ls=":", color="0.3", lw=1.0, label="bounds of D" if k == 0 else None)
        ax.set_ylabel(names[i])
        ax.set_xlim(0.0, t_end)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize="x-small", framealpha=0.85)
    ax_x[-1].set_xlabel("time [s]")
    # the input signal, held over each sampling interval
    U = np.asarray(sim.inputs)
    ts = np.asarray(sim.t_samples)
    same = bool(np.all(U == U[0]))
    for p in range(1 if same else n_show):
        for j in range(U.shape[2]):
            ax_u.step(
                ts,
                np.append(U[p, :, j], U[p, -1, j]),
                where="post",
                lw=1.2,
                color=colors[p] if not same else "k",
                label=("input (all paths)" if same else "input per path") if p == 0 and j == 0 else None,
            )
    ax_u.set_ylabel(input_name)
    ax_u.set_xlabel("time [s]")
    ax_u.set_xlim(0.0, t_end)
    ax_u.grid(alpha=0.3)
    ax_u.legend(loc="best", fontsize="x-small", framealpha=0.85)
    ax_u.set_title("input signal" + (" (unique, abstract run)" if same else " (per path, feedback)"), fontsize="small")
    fig.suptitle(
        title or f"{sim.system_name}: {n_show} realisations from x0 = {np.round(sim.x0, 4).tolist()}{suffix}",
        fontsize="medium",
    )
    return fig


def _distance_panels(
    sim, regions: Mapping[str, object], stat: str, eps: Optional[float], title: str, t_end=None, figure=None
):
    _check_sim(sim)
    suffix = _paper_figure(figure)
    regions = _check_regions(regions, sim.samples.shape[2])
    if not regions:
        raise InputError("regions must name at least one region {name: Box} to measure the distance to.")
    eps = _check_eps(eps)
    t = sim.times(fine=True)
    t_end = _check_t_end(t_end, t)
    names = list(regions)
    fig = _figure((5.0 * len(names), 6.4))
    axes = np.atleast_2d(fig.subplots(2, len(names), sharex=True, squeeze=False))
    for j, nm in enumerate(names):
        d = sim.distance(regions[nm], fine=True)
        y = np.sqrt(np.mean(d**2, axis=0)) if stat == "rms" else np.mean(d, axis=0)
        lab = f"$\\sqrt{{E\\,\\|\\xi(t)\\|^2_{{{nm}}}}}$" if stat == "rms" else f"$E\\,\\|\\xi(t)\\|_{{{nm}}}$"
        for i in range(2):
            ax = axes[i, j]
            ax.plot(t, y, lw=1.2, color="C0", label=f"{lab} ({sim.n_paths} paths)")
            ax.grid(alpha=0.3)
            ax.set_xlim(0.0, t_end)
            ax.set_ylabel(lab)
            if i == 0:
                ax.set_title(f"distance to {nm}: full range", fontsize="small")
                if eps:
                    ax.axhline(eps, ls="--", color="C3", lw=1, label=f"precision $\\varepsilon$ = {eps:g}")
            else:
                top = 1.05 * eps if eps else 1.05 * float(np.max(y[len(y) // 2 :]) or 1.0)
                ax.set_ylim(0, top)
                if eps:
                    ax.axhline(eps, ls="--", color="C3", lw=1, label=f"precision $\\varepsilon$ = {eps:g}")
                    cap = "zoom to [0, 1.05 $\\varepsilon$]"
                else:
                    cap = "zoom to the second half's range"
                ax.set_title(f"distance to {nm}: {cap}", fontsize="small")
                ax.set_xlabel("time [s]")
            ax.legend(loc="best", fontsize="x-small", framealpha=0.85)
    fig.suptitle(f"{title} over {sim.n_paths} experiments{suffix}", fontsize="medium")
    return fig


def plot_rms_distance(
    sim,
    regions: Mapping[str, object],
    eps: Optional[float] = None,
    t_end: Optional[float] = None,
    *,
    figure: Optional[str] = None,
):
    """Square root of the average squared distance to each region, two vertical scales (Figure 2 (``fig3``)).

    ``sqrt(mean_paths ||xi(t)||_W^2)`` against time; the top row autoscaled, the bottom row zoomed to
    ``[0, 1.05 eps]`` (``eps`` the precision, e.g. 0.085 for the pendulum).

    Parameters
    ----------
    sim : Simulation
        Fine paths are used when stored.
    regions : mapping
        ``{name: region}``, one column of panels each.
    eps : float, optional
        The precision (dashed line and zoom of the bottom row).
    t_end : float, optional
        End of the time axis (default: the simulation's horizon).
    figure : str, optional
        The label of the paper's figure this one reproduces (``"fig3"``): the title ends with
        "(as Figure 2 (fig3) of the paper)".

    Returns
    -------
    matplotlib.figure.Figure
        The figure: every panel has a y label, a legend (the distance, the precision) and a title saying which
        region and which scale (full range or zoom).

    Raises
    ------
    InputError
        When ``sim`` is not a :class:`~stochabs_nb.simulation.Simulation`, ``regions`` is not a non-empty mapping
        of boxes (unions) of the state's dimension, ``eps`` or ``t_end`` is not a positive number, or ``figure`` is
        not a figure label of the paper.

    References
    ----------
    Figure 2 (``fig3``) of the paper: the square root of the average (over the experiments) squared distance of
    the closed-loop solution process of Equation (6.1) (``example``) to ``W1`` and ``W2`` on two vertical scales;
    the distances are in the inf-norm (errata E8, docs/errata.md); drawn with matplotlib.
    """
    return _distance_panels(sim, regions, "rms", eps, "root mean squared distance", t_end, figure)


def plot_mean_distance(
    sim,
    regions: Mapping[str, object],
    eps: Optional[float] = None,
    t_end: Optional[float] = None,
    *,
    figure: Optional[str] = None,
):
    """Average distance to each region, two vertical scales (Figure 4 (``fig22``)).

    Parameters
    ----------
    sim : Simulation
        Fine paths are used when stored.
    regions : mapping
        ``{name: region}``, one column of panels each.
    eps : float, optional
        The precision (dashed line and zoom of the bottom row).
    t_end : float, optional
        End of the time axis (default: the simulation's horizon).
    figure : str, optional
        The label of the paper's figure this one reproduces (``"fig22"``): the title ends with
        "(as Figure 4 (fig22) of the paper)".

    Returns
    -------
    matplotlib.figure.Figure
        The figure: every panel has a y label, a legend (the distance, the precision) and a title saying which
        region and which scale (full range or zoom).

    Raises
    ------
    InputError
        When ``sim`` is not a :class:`~stochabs_nb.simulation.Simulation`, ``regions`` is not a non-empty mapping
        of boxes (unions) of the state's dimension, ``eps`` or ``t_end`` is not a positive number, or ``figure`` is
        not a figure label of the paper.

    References
    ----------
    Figure 4 (``fig22``) of the paper: the average (over the experiments) distance of the closed-loop solution
    process of Equation (6.2) (``DCmotor``) to ``W`` and ``Z`` on two vertical scales; the distances are in the
    inf-norm (errata E8, docs/errata.md); drawn with matplotlib.
    """
    return _distance_panels(sim, regions, "mean", eps, "mean distance", t_end, figure)


#: figure kinds of :func:`write_figures` and the function drawing each
FIGURE_KINDS = {
    "realizations": plot_realizations,
    "rms_distance": plot_rms_distance,
    "mean_distance": plot_mean_distance,
}
#: the figures of a case that names none: realisations and mean distances to all labels
DEFAULT_FIGURES = (("realizations", "realizations", {}), ("distance", "mean_distance", {}))


def case_figures(
    figures, sim, regions, eps: Optional[float] = None, domain=None, t_end: Optional[float] = None
) -> list:
    """Draw a list of figures given as data.

    Parameters
    ----------
    figures : sequence of (tag, kind, options)
        ``kind`` a key of :data:`FIGURE_KINDS`.  Options of ``"realizations"``: ``layout``, ``n_show``
        (default 5), ``regions`` / ``domain`` (True: shade ``regions`` / draw ``domain``); the distance kinds draw
        the distance to every region of ``regions`` with the precision ``eps``.
    sim : Simulation
        The closed-loop simulation.
    regions : mapping
        ``{name: region}`` (the case's labels).
    eps : float, optional
        The precision drawn on the zoomed panels.
    domain : Box, optional
        The domain ``D``'s bounding box.
    t_end : float, optional
        End of every time axis (the specification's horizon; default: the simulation's).

    Returns
    -------
    list of (str, Figure)
        The tags and figures (a tag that is a figure label of the paper, ``"fig1"`` ... ``"fig22"``, puts the
        paper's printed figure number in the title: "as Figure 1 (fig1) of the paper").

    Raises
    ------
    InputError
        When an entry of ``figures`` is not a ``(tag, kind, options)`` triple, its kind is not one of
        :data:`FIGURE_KINDS` or its options are not a mapping, or a plotting function refuses its arguments (as
        :func:`plot_realizations`, :func:`plot_rms_distance`, :func:`plot_mean_distance`).

    References
    ----------
    The figures of the paper's Section 6: Figure 1 (``fig1``), Figure 2 (``fig3``), Figure 3 (``fig11``) and
    Figure 4 (``fig22``) for the case studies; for a case of no paper the same kinds of figure with its own tags.
    """
    out = []
    for entry in figures:
        if not isinstance(entry, (tuple, list)) or len(entry) != 3:
            raise InputError(f"figures must be a sequence of (tag, kind, options) triples, got {entry!r}.")
        tag, kind, opts = entry
        if not isinstance(kind, str) or kind not in FIGURE_KINDS:
            raise InputError(f"Unknown figure kind {kind!r}; use one of {', '.join(FIGURE_KINDS)}.")
        if opts is not None and not hasattr(opts, "items"):
            raise InputError(f"the options of figure {tag!r} must be a dict, got {type(opts).__name__}.")
        opts = dict(opts or {})
        paper_fig = tag if isinstance(tag, str) and tag in _paper.labels("figure") else None
        if kind == "realizations":
            fig = plot_realizations(
                sim,
                opts.get("n_show", 5),
                opts.get("layout", "vertical"),
                regions=regions if opts.get("regions") else None,
                domain=domain if opts.get("domain") else None,
                t_end=t_end,
                figure=paper_fig,
            )
        else:
            fig = FIGURE_KINDS[kind](sim, regions, eps, t_end=t_end, figure=paper_fig)
        out.append((str(tag), fig))
    return out


def spec_horizon(case, sim) -> float:
    """Where the time axes of a case's figures end: the specification's horizon ``horizon_steps * tau`` of the
    case's parameters, or the simulation's last time when the case has none (or simulated less).

    Parameters
    ----------
    case : Case
        Its ``params`` (``horizon_steps``, ``tau``).
    sim : Simulation
        The simulation.

    Returns
    -------
    float
        Seconds.

    Raises
    ------
    InputError
        When ``sim`` is not a :class:`~stochabs_nb.simulation.Simulation`.

    References
    ----------
    The horizons of the paper's figures and guarantees: ``{0, 3, ..., 27}`` s for Equation (6.1) (``example``),
    ``{0, 0.01, ..., 1}`` s for Equation (6.2) (``DCmotor``) (the discrete horizon of Theorem 5.10 (``lemma6``)).
    """
    _check_sim(sim)
    t_last = float(np.asarray(sim.t_samples)[-1])
    p = getattr(case, "params", {}) or {}
    try:
        h = float(p["horizon_steps"]) * float(p["tau"])
    except (KeyError, TypeError, ValueError):
        return t_last
    return min(h, t_last) if h > 0 else t_last


def write_case_figures(case, sim, out_dir, dpi: int = 120) -> list:
    """Write the case study's figures as PNG files ``<case.name>_<tag>.png``; returns their paths.

    The figures are the case's data (``case.figures``, see :func:`case_figures`): for the pendulum
    ``pendulum_fig1.png`` (realisations and input, Figure 1 (``fig1``)) and ``pendulum_fig3.png`` (RMS distance
    to ``W1``, ``W2``, Figure 2 (``fig3``)); for the DC motor ``dc-motor_fig11.png`` (Figure 3 (``fig11``)) and
    ``dc-motor_fig22.png`` (mean distance to ``W``, ``Z``, Figure 4 (``fig22``)).  A case without figures:
    realisations and mean distances to all labels (:data:`DEFAULT_FIGURES`).

    Parameters
    ----------
    case : Case
        ``name``, ``params`` (``epsilon``), ``labels``, ``system`` (its domain) and ``figures``.
    sim : Simulation
        The closed-loop simulation.
    out_dir : str or path
        The folder (created when missing).
    dpi : int
        Resolution.

    Returns
    -------
    list of str
        The paths written.

    Raises
    ------
    InputError
        When ``dpi`` is not an integer from 10 to 1200, ``out_dir`` is not a path or names a file, or
        :func:`case_figures` refuses the case's figures or the simulation.
    OSError
        When the folder cannot be created or a file cannot be written.

    References
    ----------
    Figure 1 (``fig1``), Figure 2 (``fig3``), Figure 3 (``fig11``) and Figure 4 (``fig22``) of the paper's
    Section 6 as PNG files (matplotlib's Agg backend); a case of no paper gets the same kinds of figure.
    """
    dpi = integer("dpi", dpi, low=10, high=1200)
    if not isinstance(out_dir, (str, os.PathLike)):
        raise InputError(f"out_dir must be a folder path, got {type(out_dir).__name__}.")
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise InputError(f"out_dir {str(out_dir)!r} exists and is not a folder; give a folder for the PNG files.")
    os.makedirs(out_dir, exist_ok=True)
    eps = float(case.params.get("epsilon")) if case.params.get("epsilon") else None
    figures = tuple(getattr(case, "figures", ()) or ()) or DEFAULT_FIGURES
    paths = []
    t_end = spec_horizon(case, sim)
    for tag, fig in case_figures(figures, sim, case.labels, eps, domain=case.system.D.bounding_box(), t_end=t_end):
        p = os.path.join(str(out_dir), f"{case.name}_{tag}.png")
        tmp = os.path.join(str(out_dir), f".{case.name}_{tag}.{os.getpid()}.tmp.png")
        try:  # written beside the target and moved into place: an interrupt never leaves a partial PNG
            fig.savefig(tmp, dpi=dpi, format="png")
            os.replace(tmp, p)
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)
        paths.append(p)
    return paths
