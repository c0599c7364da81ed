"""State labels: the letter of every grid state, from the label regions of the propositions.

:func:`label_letters` maps each proposition's region to a bit of the letter of every state of the symbolic model;
:func:`occurring_letters` lists the letters that occur.  Moved from :mod:`stochabs_nb.synthesis.spec`, which
re-exports both.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from stochabs_nb.core.coerce import int_array, integer
from stochabs_nb.sets.grid import GRID_TOL
from stochabs_nb.synthesis.spec import SpecError, _region, _short

__all__ = ["label_letters", "occurring_letters"]


def _regions_intersect(reg, dom) -> bool:
    return any(b.intersects(d) for b in reg.boxes for d in dom.boxes)


def _region_mask(model, reg, axis_values=None) -> np.ndarray:
    """States of the model inside ``reg`` (same test as ``Grid.mask(reg, 0)``, per axis on box grids).

    ``axis_values``: the grid's coordinates per axis, when the caller has them (one label after another).
    """
    grid = model.grid
    if not grid.is_box:
        m = model.region(reg) if hasattr(model, "region") else grid.mask(reg)
        return np.asarray(m, dtype=bool)
    if axis_values is None:
        axis_values = [grid.axis_values(i) for i in range(grid.dim)]
    tol = GRID_TOL * grid.eta
    out = np.zeros(tuple(int(s) for s in grid.shape), dtype=bool)
    for b in reg.boxes:
        # per axis the points within tol of [lo, hi]: an interval of indices (both distances are monotone in
        # x, also in floating point), so the box's states are one slice of the lattice
        index = []
        for i, xs in enumerate(axis_values):
            d = np.maximum(np.maximum(b.lo[i] - xs, xs - b.hi[i]), 0.0)
            nz = np.flatnonzero(d <= tol)
            if nz.size == 0:
                break
            index.append(slice(int(nz[0]), int(nz[-1]) + 1))
        else:
            out[tuple(index)] = True
    return out.reshape(-1)


def label_letters(model, aps, labels) -> np.ndarray:
    """The letter of every state of ``model``: bit ``j`` set iff the state lies in ``labels[aps[j]]``.

    Parameters
    ----------
    model : SymbolicModel
        Its ``grid`` (``[D]_eta``) gives the states.
    aps : sequence of str
        Proposition order (bit ``j`` is ``aps[j]``).
    labels : mapping
        ``{proposition: Box or BoxUnion}``.

    Returns
    -------
    (n_states,) int32 array
        The letter of every state (int64 above 31 propositions).

    Raises
    ------
    SpecError
        A ``model`` without a grid, ``aps`` that are a string, not strings or more than 62, ``labels`` that are
        not a mapping, a proposition without a label, a label that is not a region (or a finite set), of the
        wrong dimension, outside ``D``, thinner than one cell, or containing no grid point.

    References
    ----------
    Equation (5.1) (``T2``): the output ``H_q(x_q)`` of a state of ``S_q(Sigma)`` is its grid point, and the paper's
    LTL semantics are over these outputs (its case studies); a state carries proposition ``j`` iff its grid point
    lies in ``labels[aps[j]]``.  Not from the paper: the refusals of labels that miss the grid, and the rounding
    tolerance of the membership test (that of :meth:`~stochabs_nb.sets.grid.Grid.mask`).
    """
    grid = getattr(model, "grid", None)
    if grid is None or not hasattr(grid, "n_states") or not hasattr(grid, "domain"):
        raise SpecError(f"model must be a SymbolicModel (with a grid), got {_short(model)}.")
    if isinstance(aps, (str, bytes)):
        raise SpecError(f"aps must be a sequence of proposition names, got the string {_short(aps)}.")
    try:
        aps = list(aps)
    except TypeError:
        raise SpecError(f"aps must be a sequence of proposition names, got {_short(aps)}.") from None
    if len(aps) > 62:
        raise SpecError(f"{len(aps)} propositions do not fit a 64-bit letter; use at most 62.")
    if not isinstance(labels, Mapping):
        raise SpecError(f"labels must be a mapping {{proposition: region}}, got {_short(labels)}.")
    dom = grid.domain
    dim, eta = grid.dim, grid.eta
    letter = np.zeros(grid.n_states, np.int32 if len(aps) <= 31 else np.int64)
    axis_values = [grid.axis_values(i) for i in range(dim)] if aps and grid.is_box else None
    for j, ap in enumerate(aps):
        if not isinstance(ap, str):
            raise SpecError(f"aps must hold proposition names (strings), got {_short(ap)}.")
        if ap not in labels:
            raise SpecError(f"Proposition {ap!r} has no label; give a region for it in labels.")
        reg = _region(f"label {ap!r}", labels[ap])
        if reg.dim != dim:
            raise SpecError(f"Label {ap!r} has dimension {reg.dim}, the model's state space has {dim}.")
        if not _regions_intersect(reg, dom):
            raise SpecError(f"Label {ap!r} = {reg!r} lies outside the domain D = {dom!r}; give a region that meets D.")
        if reg.span < eta * (1 - 1e-9):
            raise SpecError(
                f"Label {ap!r} = {reg!r} is thinner than one grid cell (span {reg.span:g} < eta = {eta:g}); "
                "widen it to at least eta in every dimension or refine the grid."
            )
        mask = _region_mask(model, reg, axis_values)
        if mask.shape != (grid.n_states,):
            raise SpecError(f"The region mask of label {ap!r} has shape {mask.shape}, expected ({grid.n_states},).")
        if not mask.any():
            raise SpecError(f"Label {ap!r} = {reg!r} contains no point of the grid [D]_eta (eta = {grid.eta:g}).")
        letter |= mask.astype(letter.dtype) << j
    return letter


def occurring_letters(letter, n_aps: int):
    """The distinct letters of ``letter`` and every state's index among them.

    Parameters
    ----------
    letter : (n_states,) int array
        The letter of every state (:func:`label_letters`).
    n_aps : int
        Number of propositions (letters are ``< 2**n_aps``).

    Returns
    -------
    letters : (n_letters,) int64
        The letters that occur, increasing (at most ``min(n_states, 2**n_aps)``).
    index : (n_states,) int32
        ``letters[index[x]] == letter[x]``.

    Raises
    ------
    InputError
        ``n_aps`` is not an integer in ``0..62``, or ``letter`` (not an integer NumPy array) is not a 1-D array
        of integers in ``[0, 2**n_aps)``.
    SpecError
        A 1-D integer NumPy ``letter`` with values outside ``[0, 2**n_aps)``.

    References
    ----------
    Not from the paper: a toolkit design choice (the product game reads the automaton's table over the letters that
    occur on the grid only, so many propositions cost what one does).
    """
    n_aps = integer("n_aps", n_aps, low=0, high=62)
    top = (1 << n_aps) - 1
    if isinstance(letter, np.ndarray) and letter.dtype.kind in "iu" and letter.ndim == 1:  # no copy
        if letter.size and (int(letter.min()) < 0 or int(letter.max()) > top):
            raise SpecError(f"letter must hold letters in [0, {top}] (bit masks over {n_aps} propositions).")
    else:
        letter = int_array("letter", letter, ndim=1, low=0, high=top, dtype=np.int64)
    if letter.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int32)
    if n_aps <= 20:  # a presence table is O(n_states), cheaper than sorting
        present = np.zeros(1 << n_aps, bool)
        present[letter] = True
        letters = np.flatnonzero(present).astype(np.int64)
        pos = np.zeros(1 << n_aps, np.int32)
        pos[letters] = np.arange(letters.size, dtype=np.int32)
        return letters, pos[letter]
    letters, index = np.unique(letter, return_inverse=True)
    return letters.astype(np.int64), index.astype(np.int32).reshape(-1)


_label_masks = label_letters
