"""The dashboard's rendering: HTML of the read-outs and the figures (PNG bytes or matplotlib figures).

Pure functions of :mod:`.state`'s data: :func:`render_readouts` (one HTML snippet per read-out widget, numbers
carried exactly in ``data-value`` attributes), :func:`figure_bound_vs_tau`, :func:`figure_guarantees` and
:func:`figure_build`.
"""

from __future__ import annotations

import base64
import html
import io
import math
import re
from typing import Optional, Sequence

import numpy as np
import matplotlib
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from stochabs_nb.core.paper import cite_if_label
from stochabs_nb.pipeline import format_number
from stochabs_nb.viz.dashboard.build import BuildResult, winning_initial_mask
from stochabs_nb.viz.dashboard.params import SHORT_NAMES, THEOREMS, as_params
from stochabs_nb.viz.dashboard.state import refusal_line

__all__ = [
    "render_readouts",
    "figure_bound_vs_tau",
    "figure_guarantees",
    "figure_build",
    "format_number",
    "format_count",
    "format_bytes",
    "math_html",
    "snapshot_html",
    "PLOT_PX",
    "BUILD_PLOT_PX",
]

#: size in pixels (width, height) of the design and guarantee plots (drawn at exactly this size, never rescaled)
PLOT_PX = (440, 300)
#: size in pixels of the build plot (winning region and realisations)
BUILD_PLOT_PX = (520, 400)
_DPI = 100

_fmt = format_number


def format_count(n) -> str:
    """An integer with thousands separators (``—`` for ``None``).

    Parameters
    ----------
    n : int or None
        The count.

    Returns
    -------
    str
        The text.

    Raises
    ------
    TypeError
        When ``n`` is neither None nor a number (``int(n)``).
    ValueError
        When ``n`` is a string that is not an integer, or NaN.
    OverflowError
        When ``n`` is an infinite float.

    References
    ----------
    Not from the paper: Python's ``format`` with the ``,`` thousands separator.
    """
    return "—" if n is None else f"{int(n):,}"


def format_bytes(b) -> str:
    """A size in B, KiB, MiB, GiB or TiB (``—`` for ``None``).

    Parameters
    ----------
    b : int or None
        Bytes.

    Returns
    -------
    str
        The text.

    Raises
    ------
    TypeError
        When ``b`` is neither None nor a number (``float(b)``).
    ValueError
        When ``b`` is a string that is not a number.

    References
    ----------
    Not from the paper: binary (IEC) prefixes, 1 KiB = 1024 B.
    """
    if b is None:
        return "—"
    b = float(b)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if b < 1024 or unit == "TiB":
            return f"{b:.0f} {unit}" if unit == "B" else f"{b:.1f} {unit}"
        b /= 1024.0
    return f"{b:.1f} TiB"  # pragma: no cover


_fmt_int = format_count
_fmt_bytes = format_bytes


def _val(name: str, value, text: str) -> str:
    """A span carrying the exact value in ``data-value`` (read by the browser test) and the text to show."""
    v = "" if value is None else repr(float(value)) if isinstance(value, float) else str(value)
    return (
        f'<span class="sab-val sab-{name}" data-name="{name}" data-value="{html.escape(v)}">{html.escape(text)}</span>'
    )


_SUP = re.compile(r"\^(\{[^}]*\}|[^\s,;:()\[\]]+)")
_SUB = re.compile(r"(?<=[A-Za-zξφηεμτ])_(\{[^}]*\}|[A-Za-z0-9]+)")


def math_html(text) -> str:
    """Escape ``text`` and render its ``a^b`` and ``a_b`` as HTML superscripts and subscripts.

    ``"φ^ε′ at each k"`` becomes ``φ<sup>ε′</sup> at each k`` and ``"X_q"`` becomes ``X<sub>q</sub>``: no literal
    caret or underscore in the dashboard.  Braces group (``W^{0.31}``).

    Parameters
    ----------
    text : str
        Plain text.

    Returns
    -------
    str
        The HTML.

    References
    ----------
    Not from the paper: HTML ``<sup>``/``<sub>`` for the ``^``/``_`` of the toolkit's plain-text statements.
    """
    t = html.escape(str(text))
    t = _SUP.sub(lambda m: f"<sup>{m.group(1).strip('{}')}</sup>", t)
    return _SUB.sub(lambda m: f"<sub>{m.group(1).strip('{}')}</sub>", t)


def _one_line(text: str, limit: int = 110) -> str:
    """The first sentence of a (long) message, cut at ``limit`` characters."""
    t = " ".join(str(text or "").split())
    m = re.search(r"(?<=[.;])\s", t)
    first = t[: m.start()] if m else t
    return first if len(first) <= limit else first[: limit - 1].rstrip() + "…"


def _details(full: str, short: str) -> str:
    """``full`` folded under a "details" toggle when it says more than ``short``."""
    full = " ".join(str(full or "").split())
    if not full or full == short:
        return ""
    return f"<details><summary>details</summary><small>{html.escape(full)}</small></details>"


def _x0_reason_html(text: str) -> str:
    """Why ``x0`` is not winning as HTML: its first line shown, the others folded under a "details" toggle."""
    lines = [" ".join(ln.split()) for ln in str(text or "").splitlines()]
    lines = [ln for ln in lines if ln]
    if not lines:
        return ""
    out = f"<div class='sab-x0-why' style='color:#b35900'><small>{html.escape(lines[0])}</small></div>"
    if len(lines) > 1:
        items = "".join(f"<li>{html.escape(ln)}</li>" for ln in lines[1:])
        out += (
            f"<details class='sab-x0-why-details'><summary><small>why x0 is not winning ({len(lines) - 1} more "
            f"line{'s' if len(lines) > 2 else ''})</small></summary>"
            f"<ul style='margin:0;padding-left:18px;font-size:smaller'>{items}</ul></details>"
        )
    return out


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

    Raises
    ------
    AttributeError
        When ``r`` is not a mapping (it has no ``get``).
    KeyError
        When a feasible ``r`` lacks ``theorem``, or a condition lacks ``name``, ``lhs``, ``rhs`` or ``holds``
        (:func:`compute_readouts` always gives them).

    References
    ----------
    Theorem 5.1 (``main_theorem``) (Equation (5.5) (``lower_bound``): its lower bound on ``epsilon``; Equation
    (5.3) (``bisim_cond1``), Equation (5.4) (``bisim_cond``): its conditions) and Theorem 5.3
    (``main_theorem2``) (Equation (5.14) (``bisim_cond2``)); Theorem 5.12 (``lemma2``) and Theorem 5.10
    (``lemma6``): the guarantee table.  The sound convention's bounds depart from the printed ones (errata E1,
    E3 in docs/errata.md); the P-weighted rule is the toolkit's (docs/sound_theorems.md).
    """
    conv = html.escape(str(r.get("convention")))
    out = {}
    if not r.get("ok") and r.get("refused"):
        full = str(r.get("message") or "")
        why = str(r.get("error") or "")
        why = why[len("refused: ") :] if why.startswith("refused: ") else why
        out["status"] = (
            f'<div class="sab-message sab-refused" style="color:#b35900"><b>Refused</b> ({conv} '
            f"convention): {html.escape(why)} — choose another theorem (e.g. auto)"
            f"{'<details><summary>why</summary>' + html.escape(full) + '</details>' if full else ''}"
            "</div>"
        )
    elif not r.get("ok"):
        err = str(r.get("error"))
        short = _one_line(err)
        out["status"] = (
            f'<div class="sab-message sab-error" style="color:#b00020"><b>Setting rejected:</b> '
            f"{html.escape(short)}{_details(err, short)}</div>"
        )
    elif not r.get("feasible"):
        why = r.get("eta_explanation") or _one_line(r.get("message") or "")
        out["status"] = (
            f'<div class="sab-message sab-infeasible" style="color:#b35900"><b>Infeasible</b> '
            f"({conv} convention): {html.escape(why)}{_details(r.get('message'), why)}</div>"
        )
    else:
        th = r["theorem"]
        thtxt = SHORT_NAMES.get(th, th) + (
            f" → {SHORT_NAMES.get(r['rule'], r['rule'])}" if th == "auto" and r.get("rule") else ""
        )
        msg = str(r.get("message") or "")
        out["status"] = (
            f'<div class="sab-message sab-feasible" style="color:#1b5e20"><b>Feasible</b> '
            f"({conv} convention, {html.escape(thtxt)}){_details(msg, '')}</div>"
        )
    out["h"] = (
        f"<b>h(σ, τ)</b> = {_val('h', r.get('h'), _fmt(r.get('h')))} "
        f"<small>(method {html.escape(str(r.get('h_method')))}"
        f"{', 2-norms' if r.get('norm') == '2' else ''}, second moment; {conv})</small>"
    )
    lb = r.get("eps_lb") or {}
    cells = []
    for th in THEOREMS:
        v = lb.get(th)
        mark = " ◀" if th == r.get("theorem") else (" ◁" if th == r.get("rule") else "")
        if v is None and (lb.get(f"{th}_message") or th in lb):
            txt = refusal_line(lb.get(f"{th}_message", ""))
            cell = (
                f'<span class="sab-val sab-eps-lb-{th} sab-refused" data-name="eps-lb-{th}" data-value="">'
                f"{html.escape(txt)}</span>"
            )
        elif v is not None and math.isinf(v):
            cell = (
                f'<span class="sab-val sab-eps-lb-{th} sab-refused" data-name="eps-lb-{th}" data-value="inf">'
                "no ε works at this τ (infinite bound)</span>"
            )
        else:
            cell = f"ε &gt; {_val('eps-lb-' + th, v, _fmt(v))}"
        cells.append(f"<tr><td>{SHORT_NAMES[th]}{mark}</td><td>{cell}</td></tr>")
    out["eps_lb"] = (
        f"<b>ε lower bounds</b> at τ = {_fmt(r.get('tau'))} <small>({conv})</small>"
        f"<table class='sab-table'>{''.join(cells)}</table>"
    )
    rows = []
    for c in r.get("conditions") or []:
        bind = " (binding)" if c["name"] == r.get("binding") else ""
        ok = "✔" if c["holds"] else "✘"
        rows.append(
            f"<tr class='sab-cond'><td>{html.escape(_cond_name(c['name']))}{bind}</td><td>{_fmt(c['lhs'], 5)}</td>"
            f"<td>≤</td><td>{_fmt(c['rhs'], 5)}</td><td>{ok}</td></tr>"
        )
    out["conditions"] = (
        "<b>Conditions</b>"
        + (
            f"<table class='sab-table'><tr><th>condition</th><th>lhs</th>"
            f"<th></th><th>rhs</th><th></th></tr>{''.join(rows)}</table>"
            if rows
            else " —"
        )
        + f"<div>binding: {_val('binding', r.get('binding'), _cond_name(r.get('binding') or '—'))}</div>"
    )
    em = r.get("eta_max")
    no_eta = em is not None and em <= 0
    em_txt = "none — no η works" if no_eta else _fmt(em, 5)
    used = r.get("eta")
    used_txt = "—" if (used is None or (no_eta and not used)) else _fmt(used, 6)
    why = r.get("eta_explanation")
    out["eta"] = (
        f"ε = {_val('epsilon', r.get('epsilon'), _fmt(r.get('epsilon'), 6))}, "
        f"τ = {_val('tau', r.get('tau'), _fmt(r.get('tau'), 6))}; "
        f"<b>largest admissible η</b> = {_val('eta-max', em, em_txt)}"
        f"; η used = {_val('eta-used', used, used_txt)}"
        + (
            f"<div class='sab-message sab-no-eta' style='color:#b35900'><small>{html.escape(why)}</small></div>"
            if why
            else ""
        )
    )
    if not r.get("feasible") and not r.get("n_states"):
        out["sizes"] = (
            f"<b>|X<sub>q</sub>|</b> = {_val('n-states', r.get('n_states'), '—')}, "
            f"<b>|U<sub>q</sub>|</b> = {_val('n-inputs', r.get('n_inputs'), '—')}, "
            f"<b>memory</b>: {_val('memory', r.get('memory_bytes'), '—')} "
            "<small>(no admissible design: nothing to build)</small>"
        )
    else:
        n_st, n_in = r.get("n_states"), r.get("n_inputs")
        empty = [
            txt
            for n, txt in (
                (n_st, "the state grid [D]<sub>η</sub> has no point: choose a smaller η"),
                (n_in, "the input grid U<sub>q</sub> has no point for this μ: choose a positive μ below the span of U"),
            )
            if n is not None and int(n) <= 0
        ]
        # an empty grid is said in words, never as a bare "0, memory 0 B" (nothing would be built)
        mem = (
            _val("memory", r.get("memory_bytes"), "—")
            if empty
            else _val("memory", r.get("memory_bytes"), _fmt_bytes(r.get("memory_bytes")))
        )
        out["sizes"] = (
            f"<b>|X<sub>q</sub>|</b> = {_val('n-states', n_st, _fmt_int(n_st))}, "
            f"<b>|U<sub>q</sub>|</b> = {_val('n-inputs', n_in, _fmt_int(n_in))}, "
            f"<b>memory</b> {'' if empty else '≈ '}{mem}"
            + (
                "<div class='sab-message sab-empty-grid' style='color:#b35900'><small>nothing to build: "
                + "; ".join(empty)
                + ".</small></div>"
                if empty
                else ""
            )
        )
    g = r.get("guarantees") or []
    if g:
        grow = []
        for row in g:
            prob = row.get("probability")
            ptxt = "n/a" if prob is None else f"{100 * prob:.1f} %"
            key = str(row["theorem"])
            mr = row.get("min_radius")
            note = str(row.get("note", "") or "")
            grow.append(
                f"<tr><td>{html.escape(cite_if_label(key))}</td>"
                f"<td style='white-space:nowrap'>{math_html(row.get('what', ''))}</td>"
                f"<td>{_fmt(row.get('radius'))}</td>"
                f"<td>{_val('prob-' + key, None if prob is None else float(prob), ptxt)}</td>"
                f"<td>{_val('minr-' + key, mr, _fmt(mr))}</td></tr>"
                + (
                    f"<tr class='sab-note'><td></td><td colspan='4' style='font-size:11px;opacity:.8'>"
                    f"{math_html(note)}</td></tr>"
                    if note
                    else ""
                )
            )
        tgt = r.get("target")
        tgt_txt = "" if tgt is None else f" for {100 * float(tgt):.0f} %"
        out["guarantees"] = (
            "<b>Guarantees of the inflated formula</b>"
            "<table class='sab-table'><tr><th>theorem</th><th>statement</th><th>radius ε′</th>"
            f"<th>probability ≥</th><th>smallest ε′{tgt_txt}</th></tr>{''.join(grow)}"
            "</table>"
        )
    else:
        out["guarantees"] = "<b>Guarantees of the inflated formula</b>: — (needs a feasible design)"
    return out


# ------------------------------------------------------------------------------------------------ figures
def _png(fig) -> bytes:
    """PNG bytes of exactly the figure's size (no tight bounding box: every image of a plot has the same size)."""
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI)
    return buf.getvalue()


def _figure(px=PLOT_PX):
    return Figure(figsize=(px[0] / _DPI, px[1] / _DPI), dpi=_DPI, layout="constrained")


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

    Returns
    -------
    bytes or matplotlib.figure.Figure
        The PNG image or the figure.

    Raises
    ------
    TypeError
        When ``params`` is neither a :class:`~.params.Params` nor a mapping (:func:`~.params.as_params`).
    KeyError
        When ``curve`` has a rule's values but no ``taus``.

    References
    ----------
    Equation (5.5) (``lower_bound``): the lower bound on ``epsilon`` of Theorem 5.1 (``main_theorem``); Theorem 5.3
    (``main_theorem2``): the smallest ``epsilon`` that Equation (5.14) (``bisim_cond2``) admits, both against
    ``tau`` (in the sound convention the bounds of docs/sound_theorems.md, errata E1, E3 in docs/errata.md).
    """
    p = as_params(params)
    fig = _figure()
    ax = fig.add_subplot(111)
    styles = {
        "lyapunov": ("C0", "-", SHORT_NAMES["lyapunov"]),
        "beta": ("C1", "-", SHORT_NAMES["beta"]),
        "weighted": ("C2", "-", "P-weighted L2"),
        "auto": ("C3", ":", "auto (smallest)"),
    }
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

    Returns
    -------
    bytes or matplotlib.figure.Figure
        The PNG image or the figure.

    Raises
    ------
    KeyError
        When ``curve`` has no ``radii`` or no ``radius``.

    References
    ----------
    Theorem 5.12 (``lemma2``) and Theorem 5.10 (``lemma6``): their lower bounds on the probability that the
    concrete run satisfies the formula inflated by the radius (sound convention: ``1 - (eps/e)^q``, Markov's inequality
    on the q-th moment, docs/sound_guarantees.md section 2; a choice, not an erratum).
    """
    fig = _figure()
    ax = fig.add_subplot(111)
    for i, (k, v) in enumerate((k, v) for k, v in curve.items() if k not in ("radii", "radius")):
        # the legend names the theorem as the table does ("Theorem 5.12 (lemma2)"), never a bare LaTeX label
        ax.plot(curve["radii"], 100 * np.asarray(v, dtype=float), color=f"C{i}", label=cite_if_label(str(k)))
    ax.axvline(curve["radius"], color="k", ls="--", lw=1, label=f"ε′ = {_fmt(curve['radius'])}")
    ax.set_ylim(0, 100)
    ax.set_xlabel("inflation radius ε′")
    ax.set_ylabel("probability ≥ [%]")
    ax.set_title("Guarantee of the inflated formula", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    return _png(fig) if as_png else fig


def figure_build(result: BuildResult, labels=None, as_png: bool = True, *, x0=None):
    """Winning region and closed-loop realisations of a build.

    Parameters
    ----------
    result : BuildResult
        :func:`build_and_synthesize`'s result.
    labels : mapping, optional
        Regions to outline (boxes; their first two coordinates).
    as_png : bool
        Return PNG bytes (default) or the matplotlib ``Figure``.
    x0 : array_like, optional
        The initial state, marked (and named in the legend) also when it is not winning and nothing was simulated.

    Returns
    -------
    bytes or matplotlib.figure.Figure
        The PNG image or the figure.

    Raises
    ------
    AttributeError
        When ``result`` is not a :class:`BuildResult` (no ``model``, ``controller`` or ``simulation``; see
        :func:`winning_initial_mask`).

    Notes
    -----
    A 2-D box grid is drawn as an image of the winning initial states; other grids as the first two coordinates of
    (at most 200 000) winning states.

    References
    ----------
    Section 4 (``symbolic``): the states drawn are the points of ``[D]_eta`` of the symbolic model; the winning
    region and the realisations are the toolkit's synthesis and simulation (a matplotlib figure).
    """
    model = result.model
    grid = model.grid
    win = winning_initial_mask(result.controller)
    fig = _figure(BUILD_PLOT_PX)
    ax = fig.add_subplot(111)
    handles = []
    if grid.dim == 2 and grid.lattice_to_state is None:
        img = win.reshape(tuple(int(s) for s in grid.shape))
        lo = grid.k_lo * grid.eta
        hi = (grid.k_lo + grid.shape - 1) * grid.eta
        ax.imshow(
            img.T,
            origin="lower",
            extent=(lo[0], hi[0], lo[1], hi[1]),
            aspect="auto",
            cmap="Greens",
            vmin=0,
            vmax=1.6,
            interpolation="nearest",
        )
    else:
        pts = grid.points(np.nonzero(win)[0][:200_000])
        ax.plot(pts[:, 0], pts[:, 1], ",", color="green")
    handles.append(Patch(facecolor=matplotlib.colormaps["Greens"](1 / 1.6), label="winning region"))
    for i, (name, reg) in enumerate((labels or {}).items()):
        boxes = [b for b in getattr(reg, "boxes", (reg,)) if getattr(b, "dim", 0) >= 2]
        if boxes:
            handles.append(Patch(fill=False, edgecolor=f"C{i + 1}", lw=1.5, label=f"region {name}"))
        for b in boxes:
            if b.dim >= 2:
                ax.add_patch(
                    Rectangle(
                        (b.lo[0], b.lo[1]), b.hi[0] - b.lo[0], b.hi[1] - b.lo[1], fill=False, ec=f"C{i + 1}", lw=1.5
                    )
                )
                ax.text(b.center[0], b.center[1], name, color=f"C{i + 1}", ha="center", va="center", fontsize=9)
    sim = result.simulation
    paths = None
    if sim is not None:
        paths = np.asarray(sim.paths if sim.paths is not None else sim.samples)
        if paths.ndim != 3 or paths.shape[0] == 0:
            paths = None
    if paths is not None:
        for path in paths[:20]:
            ax.plot(path[:, 0], path[:, 1], lw=0.7, alpha=0.7, color="C0")
        ax.plot(*paths[0, 0, :2], "ko", ms=4)
        handles.append(Line2D([], [], color="C0", lw=0.9, label=f"realisations ({min(len(paths), 20)})"))
        handles.append(Line2D([], [], color="k", marker="o", ls="", ms=4, label="x₀"))
    elif x0 is not None and np.size(x0) >= 2:
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        tag = "winning" if result.x0_winning else "not winning: not simulated"
        ax.plot(x0[0], x0[1], "kx", ms=7, mew=1.5, clip_on=False)
        handles.append(Line2D([], [], color="k", marker="x", ls="", ms=6, mew=1.5, label=f"x₀ ({tag})"))
    ax.set_xlabel("ξ₁")
    ax.set_ylabel("ξ₂")
    ax.legend(handles=handles, loc="best", fontsize=8, framealpha=0.85)
    what = " and realisations" if paths is not None else ""
    ax.set_title(f"winning region ({result.n_winning:,} of {grid.n_states:,} states){what}", fontsize=9)
    return _png(fig) if as_png else fig


def _cond_name(name) -> str:
    """A condition's name as users read it: a paper equation with its printed number ("Equation (5.4) (bisim_cond)"),
    also inside the ``"rule: condition"`` form of ``theorem="auto"``; the project's own names unchanged."""
    text = str(name)
    return ": ".join(cite_if_label(part.strip()) for part in text.split(":"))


def snapshot_html(title: str, params, readouts: dict, images: Sequence[bytes] = ()) -> str:
    """A static HTML picture of the dashboard: its setting, its read-outs and its plots (inline PNG).

    Parameters
    ----------
    title : str
        The heading.
    params : Params
        The setting shown.
    readouts : dict
        ``{name: html}`` of :func:`render_readouts`.
    images : sequence of bytes
        PNG images (empty ones are skipped).

    Returns
    -------
    str
        The HTML fragment: a note that it is a snapshot (run the notebook for the live controls), the setting,
        the read-outs and the images.

    Raises
    ------
    TypeError
        When ``params`` is neither a :class:`~.params.Params` nor a mapping, or an image is not bytes.

    References
    ----------
    Not from the paper: the ``text/html`` part of a Jupyter display bundle (saved with the notebook), PNGs inline
    as ``data:`` URIs.
    """
    p = as_params(params)
    setting = ", ".join(
        f"{k} = {html.escape(_fmt(v) if isinstance(v, float) else str(v))}"
        for k, v in (
            ("ε", p.epsilon),
            ("τ", p.tau),
            ("η", "largest admissible" if p.eta is None else p.eta),
            ("μ", p.mu),
            ("q", p.q),
            ("theorem", p.theorem),
            ("convention", p.convention),
            ("ε′", p.inflation),
            ("N", p.horizon),
        )
    )
    parts = "".join(f"<div>{readouts[k]}</div>" for k in readouts if readouts[k])
    imgs = "".join(
        f"<img alt='dashboard plot' style='margin:4px' src='data:image/png;base64,{base64.b64encode(b).decode()}'/>"
        for b in images
        if b
    )
    return (
        "<div class='sab-snapshot' style='font-family:sans-serif;font-size:13px;max-width:1240px'>"
        f"<b style='font-size:15px'>{html.escape(title)}</b> "
        "<small style='color:#555'>(static snapshot saved with the notebook: run the notebook, or open it in Voilà, "
        "for the live controls and the Build button)</small>"
        f"<div><small>{setting}</small></div>"
        f"<div style='display:flex;gap:12px'><div style='flex:0 0 420px'>{parts}</div><div>{imgs}</div></div></div>"
    )
