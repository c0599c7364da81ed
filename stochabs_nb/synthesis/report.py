"""The synthesis part of a case report (CLI); moves to :mod:`stochabs_nb.studies.report`."""
from __future__ import annotations

from typing import Mapping

from stochabs_nb.synthesis.games import normalize_semantics
from stochabs_nb.synthesis.solver import synthesize, warm_up

__all__ = ["case_report", "format_case_report"]


def case_report(case, model, *, semantics=None) -> dict:
    """Synthesise the paper's specification of ``case`` on ``model`` and report.

    Returns
    -------
    dict
        ``case``, ``spec``, ``n_states``, ``n_inputs``, ``semantics``, ``winning_states``,
        ``winning_fraction``, ``x0``, ``x0_winning``, ``time_s`` (synthesis), ``n_aut``,
        ``acceptance``, ``published_synthesis_time_s`` (Pessoa, 2 GHz Core i7),
        ``kernel_load_s`` (first use of the Numba kernels in this process, not counted), and
        ``explanation`` when nothing is winning, and ``controller`` (the :class:`Controller`,
        for the simulation).
    """
    sem = normalize_semantics(semantics, model)
    t_load = warm_up((sem,))
    ctrl = synthesize(model, case.spec, case.labels, semantics=sem, system=getattr(case, "system", None))
    d = {"case": case.name, "kernel_load_s": t_load}
    d.update(ctrl.summary(x0=case.x0))
    d["published_synthesis_time_s"] = (getattr(case, "published", {}) or {}).get("synthesis_time_s")
    d["eta"] = float(model.grid.eta)
    d["controller"] = ctrl
    return d


def format_case_report(d: Mapping) -> str:
    """Human-readable text of :func:`case_report`'s dict."""
    lines = [
        f"case {d.get('case')}: {d.get('spec')}  ({d.get('semantics')} semantics)",
        f"  symbolic model: {d.get('n_states')} states x {d.get('n_inputs')} inputs "
        f"(eta = {d.get('eta', float('nan')):g})",
        f"  automaton: {d.get('n_aut')} states ({d.get('automaton_kind')}, Spot acceptance {d.get('acceptance')})",
        f"  winning region: {d.get('winning_states')} states ({100 * d.get('winning_fraction', 0.0):.2f}%)",
    ]
    if "x0" in d:
        lines.append(f"  paper's x0 = {tuple(d['x0'])}: {'winning' if d.get('x0_winning') else 'NOT winning'}")
    t = d.get("time_s")
    pub = d.get("published_synthesis_time_s")
    if t is not None:
        s = f"  synthesis time: {t:.3f} s"
        if pub:
            s += f" (Pessoa: {pub} s on a 2 GHz Core i7; different hardware)"
        if d.get("kernel_load_s"):
            s += f"; loading the compiled kernels took {d['kernel_load_s']:.2f} s more"
        lines.append(s)
    if d.get("explanation"):
        lines.append("  " + d["explanation"].replace("\n", "\n  "))
    return "\n".join(lines)
