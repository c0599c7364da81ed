"""Why an initial state is not winning: a diagnostic of a synthesised controller.

:func:`x0_explanation` says, in a few lines of text, why a controller of :func:`~stochabs_nb.synthesis.synthesize`
does not win from an initial state ``x0`` (or why nothing is winning): the cell of ``x0`` in the grid
``[D]_eta``, whether ``x0`` lies within ``eta / 2`` of the boundary of ``D`` (where the answer changes with the grid),
the atoms that hold at ``x0``, which part of the specification fails there (the losing cause the solver records) and
the nearest winning state.  It lives in the synthesis layer so that every layer above it (the dashboard of
:mod:`stochabs_nb.viz`, the reports of :mod:`stochabs_nb.studies`) gives the same reason.
"""

from __future__ import annotations

import numpy as np

from stochabs_nb.core.coerce import real_array

__all__ = ["x0_explanation"]


def _pt(x) -> str:
    return "(" + ", ".join(f"{float(v):.4g}" for v in np.asarray(x, dtype=float).reshape(-1)) + ")"


def x0_explanation(controller, x0, labels=None, domain=None) -> str:
    """Why ``x0`` is not winning (or why nothing is): its cell, the nearest winning state, what of the formula fails.

    Parameters
    ----------
    controller : stochabs_nb.synthesis.Controller
        The synthesised controller.
    x0 : (n,) array_like
        The initial state.
    labels : mapping, optional
        Proposition name -> region (the atoms that hold at ``x0`` are named).
    domain : Box, optional
        ``D`` (a line says when ``x0`` is within ``eta / 2`` of its boundary).

    Returns
    -------
    str
        Lines of text (empty when ``x0`` is winning).

    Raises
    ------
    InputError
        When ``x0`` is not a vector of finite real numbers.
    ValueError
        When ``x0`` does not have the state space's dimension.

    References
    ----------
    Not from the paper: a diagnostic of the toolkit's synthesis (the cell of ``x0`` in the grid ``[D]_eta``, the
    automaton state and losing cause the solver records, the nearest winning state); the grid is that of the
    symbolic model of Equation (5.1) (``T2``).
    """
    x0 = real_array("x0", x0, hint="It is the initial state.").reshape(-1)
    if controller.is_winning(x0):
        return ""
    grid = controller.model.grid
    eta = float(grid.eta)
    iw = np.asarray(controller.initial_winning)
    lines = []
    s0 = int(grid.nearest(x0)[0])
    D = domain
    if s0 < 0:
        lines.append(
            f"x0 = {_pt(x0)} has no cell: its nearest grid point (spacing eta = {eta:g}) is outside [D]_eta, so "
            "the controller is not defined there."
        )
    else:
        lines.append(
            f"x0 = {_pt(x0)} lies in the cell of the grid point {_pt(grid.points([s0])[0])} (state {s0}; "
            f"cells of half-width eta/2 = {eta / 2:g})."
        )
    lo, hi = getattr(D, "lo", None), getattr(D, "hi", None)
    if lo is not None and hi is not None and np.ndim(lo) == 1 and len(lo) == x0.size:
        gap = float(np.min(np.minimum(np.abs(x0 - np.asarray(lo)), np.abs(np.asarray(hi) - x0))))
        if gap <= 0.5 * eta + 1e-12:
            lines.append(
                f"x0 is within eta/2 of the boundary of D ({gap:.3g} from it): whether its cell belongs to [D]_eta "
                "and is winning changes with the grid (a state just inside D, or a finer eta, may be winning)."
            )
    if labels:
        holds = [k for k, reg in labels.items() if bool(np.asarray(reg.contains(x0, 1e-12)).reshape(-1)[0])]
        lines.append(f"atoms true at x0: {', '.join(holds) if holds else 'none'} (of {', '.join(labels)}).")
    if s0 >= 0:
        q0 = int(controller.aut_delta[controller.aut_init, controller.letter_of_state[s0]])
        if q0 < 0:
            lines.append(
                "which part fails: the specification's automaton rejects x0's label at once (a safety part of "
                f"{controller.spec!r} is false at x0)."
            )
        else:
            cause = int(controller.losing_cause[q0, s0])
            why = {
                1: "the safety part: from x0's cell every input may lead out of D or to a state that violates the "
                "safety part of the formula (the sink is forced)",
                2: "the liveness part: no strategy can enforce the acceptance condition (reaching / staying in the "
                "target) from x0's cell",
            }.get(cause, f"losing cause {cause}")
            lines.append(f"which part fails: {why}.")
    n_win = int(iw.sum())
    if n_win == 0:
        lines.append(f"the winning region is empty: no state of the {controller.n_states} wins {controller.spec!r}.")
        lines.append(controller.explain())
    else:
        idx = np.nonzero(iw)[0]
        best, dist = -1, np.inf
        for a in range(0, idx.size, 1 << 18):  # in chunks: a million states at most 8 MiB at a time
            pts = grid.points(idx[a : a + (1 << 18)])
            d = np.max(np.abs(pts - x0[None, :]), axis=1)
            j = int(np.argmin(d))
            if d[j] < dist:
                best, dist = int(idx[a + j]), float(d[j])
        lines.append(
            f"nearest winning state: {_pt(grid.points([best])[0])} (state {best}), {dist:.4g} from x0 in the "
            f"max norm (about {dist / eta:.3g} cells); {n_win} of {controller.n_states} states are winning."
        )
    return "\n".join(lines)
