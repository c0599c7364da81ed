"""The dashboard's rendering: HTML of the read-outs and the figures (PNG bytes or matplotlib figures).

Pure functions of :mod:`.state`'s data: :func:`render_readouts` (one HTML snippet per read-out widget, numbers
carried exactly in ``data-value`` attributes), :func:`figure_bound_vs_tau`, :func:`figure_guarantees` and
:func:`figure_build`.
"""

from __future__ import annotations

import html
import io
import math
from typing import Optional

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from stochabs_nb.pipeline import format_number
from stochabs_nb.viz.dashboard.state import (
    THEOREMS,
    SHORT_NAMES,
    BuildResult,
    as_params,
    refusal_line,
    winning_initial_mask,
)

__all__ = [
    "render_readouts",
    "figure_bound_vs_tau",
    "figure_guarantees",
    "figure_build",
    "format_number",
    "format_count",
    "format_bytes",
]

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
        why = why[len("refused: ") :] if why.startswith("refused: ") else why
        out["status"] = (
            f'<div class="sab-message sab-refused" style="color:#b35900"><b>Refused</b> ({conv} '
            f"convention): {html.escape(why)} — choose another theorem (e.g. auto)"
            f"{'<details><summary>why</summary>' + html.escape(full) + '</details>' if full else ''}"
            "</div>"
        )
    elif not r.get("ok"):
        out["status"] = (
            f'<div class="sab-message sab-error" style="color:#b00020"><b>Setting rejected:</b> '
            f"{html.escape(str(r.get('error')))}</div>"
        )
    elif not r.get("feasible"):
        out["status"] = (
            f'<div class="sab-message sab-infeasible" style="color:#b35900"><b>Infeasible</b> '
            f"({conv} convention): {html.escape(r.get('message') or '')}</div>"
        )
    else:
        th = r["theorem"]
        thtxt = THEOREMS.get(th, th) + (
            f" → {SHORT_NAMES.get(r['rule'], r['rule'])}" if th == "auto" and r.get("rule") else ""
        )
        out["status"] = (
            f'<div class="sab-message sab-feasible" style="color:#1b5e20"><b>Feasible</b> '
            f"({conv} convention, {html.escape(thtxt)})"
            f"{': ' + html.escape(r['message']) if r.get('message') else ''}</div>"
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
                "no ε works at this τ (the lower bound is infinite)</span>"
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
            f"<tr class='sab-cond'><td>{html.escape(c['name'])}{bind}</td><td>{_fmt(c['lhs'], 5)}</td>"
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
        + f"<div>binding: {_val('binding', r.get('binding'), str(r.get('binding') or '—'))}</div>"
    )
    em = r.get("eta_max")
    em_txt = "none" if (em is not None and em <= 0) else _fmt(em, 5)
    out["eta"] = (
        f"ε = {_val('epsilon', r.get('epsilon'), _fmt(r.get('epsilon'), 6))}, "
        f"τ = {_val('tau', r.get('tau'), _fmt(r.get('tau'), 6))}; "
        f"<b>largest admissible η</b> = {_val('eta-max', em, em_txt)}"
        f"; η used = {_val('eta-used', r.get('eta'), _fmt(r.get('eta'), 5))}"
    )
    if not r.get("feasible") and not r.get("n_states"):
        out["sizes"] = (
            f"<b>|X_q|</b> = {_val('n-states', r.get('n_states'), '—')}, "
            f"<b>|U_q|</b> = {_val('n-inputs', r.get('n_inputs'), '—')}, "
            f"<b>memory</b>: {_val('memory', r.get('memory_bytes'), '—')} "
            "<small>(no admissible design: nothing to build)</small>"
        )
    else:
        out["sizes"] = (
            f"<b>|X_q|</b> = {_val('n-states', r.get('n_states'), _fmt_int(r.get('n_states')))}, "
            f"<b>|U_q|</b> = {_val('n-inputs', r.get('n_inputs'), _fmt_int(r.get('n_inputs')))}, "
            f"<b>memory</b> ≈ {_val('memory', r.get('memory_bytes'), _fmt_bytes(r.get('memory_bytes')))}"
        )
    g = r.get("guarantees") or []
    if g:
        grow = []
        for row in g:
            prob = row.get("probability")
            ptxt = "n/a" if prob is None else f"{100 * prob:.1f} %"
            key = str(row["theorem"])
            mr = row.get("min_radius")
            grow.append(
                f"<tr><td>{html.escape(key)}</td><td>{html.escape(str(row.get('what', '')))}</td>"
                f"<td>{_fmt(row.get('radius'))}</td>"
                f"<td>{_val('prob-' + key, None if prob is None else float(prob), ptxt)}</td>"
                f"<td>{_val('minr-' + key, mr, _fmt(mr))}</td>"
                f"<td><small>{html.escape(str(row.get('note', '')))}</small></td></tr>"
            )
        tgt = r.get("target")
        tgt_txt = "" if tgt is None else f" for {100 * float(tgt):.0f} %"
        out["guarantees"] = (
            "<b>Guarantees of the inflated formula</b>"
            "<table class='sab-table'><tr><th>theorem</th><th>statement</th><th>radius ε′</th>"
            f"<th>probability ≥</th><th>smallest ε′{tgt_txt}</th><th></th></tr>{''.join(grow)}"
            "</table>"
        )
    else:
        out["guarantees"] = "<b>Guarantees of the inflated formula</b>: — (needs a feasible design)"
    return out


# ------------------------------------------------------------------------------------------------ figures
def _png(fig) -> bytes:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    return buf.getvalue()


def _figure(w=5.2, h=3.2):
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

    Returns
    -------
    bytes or matplotlib.figure.Figure
        The PNG image or the figure.
    """
    p = as_params(params)
    fig = _figure()
    ax = fig.add_subplot(111)
    styles = {
        "lyapunov": ("C0", "-", "Thm main_theorem"),
        "beta": ("C1", "-", "Thm main_theorem2"),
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

    Returns
    -------
    bytes or matplotlib.figure.Figure
        The PNG image or the figure.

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
    for i, (name, reg) in enumerate((labels or {}).items()):
        for b in getattr(reg, "boxes", ()):
            if b.dim >= 2:
                ax.add_patch(
                    Rectangle(
                        (b.lo[0], b.lo[1]), b.hi[0] - b.lo[0], b.hi[1] - b.lo[1], fill=False, ec=f"C{i + 1}", lw=1.5
                    )
                )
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
