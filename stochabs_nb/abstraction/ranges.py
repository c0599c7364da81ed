"""Per-state-range builder of the ``successors="all"`` boxes (:class:`~stochabs_nb.abstraction.boxes.SuccessorBoxes`).

The in-process build of :func:`~stochabs_nb.abstraction.abstract` calls :func:`build_range` chunk by chunk; a worker
of a distributed build (another process, another machine) calls the same function on its own ranges of states and
the pieces agree bit for bit: every output of a pair depends on that pair alone.

* ``successors_out[s - start, j]``: the nearest successor of pair ``(s, j)`` (``-1`` outside ``[D]_eta``), exactly
  the ``successors`` of ``abstract(..., successors="all")``;
* ``codes_out[s - start, j]``: the *canonical* code of its box (:func:`shape_table`): per axis the digit
  ``a * (bound + 1) + b`` of the box ``c - a .. c + b`` around the nearest lattice point ``c``, the digits in mixed
  radix ``(bound + 1)^2`` (first axis most significant); ``bound`` (:func:`offset_bound`) depends on the plan
  alone, so the code table is known before the build and needs no remapping;
* the returned :class:`SideEntries`: the pairs of the range whose nearest point lies outside ``[D]_eta`` (with a
  finite flow), as *global* flat pair indices (sorted) and their boxes relative to ``grid.k_lo``.

A worker prepares once per process (:func:`prepare_range`: the exact discretisation and its rounding bound of a
linear system, the kernels compiled on first call) and then calls :func:`build_range` for every range;
:func:`assemble` joins the ranges' side entries into one :class:`SuccessorBoxes`.  Nonlinear systems: the flow and
its error bound of the range (the Dormand--Prince integration of
:mod:`stochabs_nb.abstraction.nonlinear`) are passed as ``flow`` and
``flow_error``; the radius of a pair is ``eta (1 + GRID_TOL) + flow_error``, as in the explicit relation.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Optional, Sequence

import numpy as np

from stochabs_nb._kernels import abstraction as _k
from stochabs_nb.abstraction.boxes import SuccessorBoxes
from stochabs_nb.abstraction.plan import MAX_ERROR_FRACTION, LatticeArgs
from stochabs_nb.core import coerce as _c
from stochabs_nb.core import memory as _mem
from stochabs_nb.sets.grid import GRID_TOL

__all__ = [
    "SideEntries",
    "RangeContext",
    "offset_bound",
    "code_dtype",
    "shape_table",
    "boxes_supported",
    "prepare_range",
    "build_range",
    "assemble",
    "canonical_side_boxes",
    "build_linear_boxes",
    "MAX_CODES",
]

#: most shapes of a code table (beyond it, i.e. above 8 dimensions, ``successors="all"`` is built as a CSR)
MAX_CODES = 1 << 16


class SideEntries(NamedTuple):
    """The side-table entries of one range (see :class:`~stochabs_nb.abstraction.boxes.SuccessorBoxes`).

    Attributes
    ----------
    pairs : (m,) int64 array
        Global flat pair indices ``s * n_inputs + j`` (sorted) with nearest point outside ``[D]_eta``.
    lo, hi : (m, n) int64 arrays
        Their boxes, lattice coordinates relative to ``grid.k_lo``.

    References
    ----------
    Equation (5.1) (``T2``): rows of the transition relation of ``S_q(Sigma)`` that leave ``[D]_eta``. Not from the
    paper: the sink standing for the points outside the domain and this side table (a storage choice of the
    toolkit; the paper's ``X_q = [R^n]_eta`` has no boundary).
    """

    pairs: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


def offset_bound(eta: float, max_radius: Optional[float] = None) -> int:
    """Largest offset of a box from its nearest lattice point, per side and axis, for radii up to ``max_radius``.

    A point ``y`` lies within ``eta / 2`` of its nearest lattice point ``c``, so a lattice point ``c + o`` within
    the radius ``r`` has ``|o| <= r / eta + 1/2``.  The default radius is the largest a build accepts:
    ``eta (1 + GRID_TOL)`` plus the integration error bound ``MAX_ERROR_FRACTION * eta`` (giving 1).

    Parameters
    ----------
    eta : float
        State quantisation.
    max_radius : float, optional
        The largest radius of a row.

    Returns
    -------
    int
        The bound (>= 1).

    Raises
    ------
    InputError
        ``eta`` is not a positive real, ``max_radius`` is not a positive finite number, or ``max_radius / eta``
        overflows the floating-point range (e.g. ``offset_bound(1e-300, 1e300)``: no finite number of lattice steps).

    References
    ----------
    Not from the paper: the lattice geometry of the toolkit's implicit successor boxes (the radius is that of the
    rows of Equation (5.1) (``T2``)).
    """
    eta = _c.real("eta", eta, positive=True)
    r = eta * (1.0 + GRID_TOL) + MAX_ERROR_FRACTION * eta if max_radius is None else float(max_radius)
    if not (math.isfinite(r) and r > 0):
        raise _c.InputError(f"max_radius must be a positive number, got {max_radius!r}.")
    q = r / eta + 0.5 + 1e-6
    if not math.isfinite(q):
        raise _c.InputError(
            f"max_radius / eta overflows (max_radius = {r!r}, eta = {eta!r}): no box offset bound is a finite number "
            "of lattice steps."
        )
    return max(1, int(math.floor(q)))


def _n_codes(n: int, bound: int) -> int:
    return (bound + 1) ** (2 * n)


def boxes_supported(n: int, bound: int = 1) -> bool:
    """Whether the code table of dimension ``n`` has at most :data:`MAX_CODES` shapes.

    Parameters
    ----------
    n : int
        State dimension.
    bound : int
        :func:`offset_bound`.

    Returns
    -------
    bool
        True up to 8 dimensions with the default bound.

    Raises
    ------
    InputError
        ``n`` or ``bound`` is not a non-negative integer.

    References
    ----------
    Not from the paper: a limit of the toolkit's implicit successor boxes (beyond it the relation is a CSR).
    """
    n = _c.integer("n", n, low=0)
    bound = _c.integer("bound", bound, low=0)
    return _n_codes(n, bound) <= MAX_CODES


def code_dtype(n: int, bound: int = 1):
    """The unsigned dtype of the canonical codes (uint8 up to 4 dimensions, uint16 up to 8, with bound 1).

    Parameters
    ----------
    n : int
        State dimension.
    bound : int
        :func:`offset_bound`.

    Returns
    -------
    numpy.dtype
        ``uint8``, ``uint16`` or ``uint32``.

    Raises
    ------
    InputError
        ``n`` or ``bound`` is not a non-negative integer, or the codes do not fit a uint32.

    References
    ----------
    Not from the paper: the storage of the toolkit's implicit successor boxes.
    """
    n = _c.integer("n", n, low=0)
    bound = _c.integer("bound", bound, low=0)
    c = _n_codes(n, bound)
    for dt in (np.uint8, np.uint16, np.uint32):
        if c - 1 <= np.iinfo(dt).max:
            return np.dtype(dt)
    raise _c.InputError(f"{c} box shapes do not fit a uint32 code; use relation='csr'.")


def shape_table(n: int, bound: int = 1) -> np.ndarray:
    """The shapes of every canonical code: ``(n_codes, 2, n)`` int16 (``[lo_off, hi_off]`` per axis).

    Code ``c`` has the digits ``d_0 .. d_{n-1}`` in radix ``(bound + 1)^2`` (``d_0`` most significant) and
    ``d_i = a_i (bound + 1) + b_i``: the box ``-a_i .. b_i`` on axis ``i``.

    Parameters
    ----------
    n : int
        State dimension.
    bound : int
        :func:`offset_bound`.

    Returns
    -------
    (n_codes, 2, n) int16 array
        The table (read-only).

    Raises
    ------
    InputError
        ``n`` or ``bound`` is not a non-negative integer, or the table would exceed :data:`MAX_CODES` shapes.

    References
    ----------
    Not from the paper: the shapes of the toolkit's implicit successor boxes (each the set of lattice points of one
    row of Equation (5.1) (``T2``) around its nearest point).
    """
    n = _c.integer("n", n, low=0)
    bound = _c.integer("bound", bound, low=0)
    if not boxes_supported(n, bound):
        raise _c.InputError(f"{_n_codes(n, bound)} box shapes exceed MAX_CODES = {MAX_CODES}; use relation='csr'.")
    base = bound + 1
    c = np.arange(_n_codes(n, bound), dtype=np.int64)
    out = np.empty((c.size, 2, n), dtype=np.int16)
    rem = c.copy()
    for i in range(n - 1, -1, -1):
        d = rem % (base * base)
        rem //= base * base
        out[:, 0, i] = -(d // base)
        out[:, 1, i] = d % base
    out.setflags(write=False)
    return out


class RangeContext:
    """What a process prepares once for :func:`build_range` (:func:`prepare_range`).

    Attributes
    ----------
    lattice : LatticeArgs
        The grid as the kernels take it.
    bound : int
        :func:`offset_bound` of the plan.
    dtype : numpy.dtype
        :func:`code_dtype`.
    linear : tuple or None
        ``(A_d, C)`` of a linear system (its rounding bound already checked against the plan), None for nonlinear.
    radius : float
        ``eta (1 + GRID_TOL)``, plus a linear system's proved rounding bound (every lattice point within ``eta`` of the
        exact flow is in the row); a nonlinear pair adds its own bound (:func:`build_range`).
    max_error, rigorous : float, bool
        A linear system's rounding bound and whether it is proved (nonlinear: NaN, False).

    References
    ----------
    Equation (5.1) (``T2``): what a build of the transition relation of ``S_q(Sigma)`` needs once per process (the
    exact discretisation of a linear system and the bound of its rounding, added to the radius ``eta``).
    """

    def __init__(self, system, grid, plan):
        self.key = (id(system), id(grid), id(plan))
        self.refs = (system, grid, plan)
        self.lattice = LatticeArgs(grid)
        self.n = int(grid.dim)
        self.n_inputs = int(plan.inputs.shape[0])
        self.eta = float(plan.eta)
        self.bound = offset_bound(plan.eta)
        self.dtype = code_dtype(self.n, self.bound)
        self.radius = plan.eta * (1.0 + GRID_TOL)
        self.linear = None
        self.max_error, self.rigorous = math.nan, False
        if plan.linear:
            from stochabs_nb.abstraction import linear as _lin  # the discretisation and its bound

            Ad, C, self.max_error, self.rigorous = _lin.discretisation_checked(system, grid, plan)
            self.linear = (Ad, C)
            self.radius += float(self.max_error)


_CACHE: list = []


def prepare_range(system, grid, plan) -> RangeContext:
    """Prepare a process for :func:`build_range` (the discretisation of a linear system; cached per process).

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
        The system.
    grid : Grid
        ``[D]_eta`` (``Grid(system.D, plan.eta)``).
    plan : BuildPlan
        :func:`~stochabs_nb.abstraction.plan.plan_build` with ``successors="all"``.

    Returns
    -------
    RangeContext
        The prepared context (the last one is kept for calls without ``context``).

    Raises
    ------
    ValueError
        A plan that is not ``successors="all"``, a dimension without a box code table (above 8), or a linear
        discretisation whose rounding bound the design refuses.

    References
    ----------
    Equation (5.1) (``T2``): prepares the build of the transition relation of ``S_q(Sigma)``; the box form is not
    from the paper (the toolkit's implicit successor boxes).
    """
    if plan.successors != "all":
        raise _c.InputError(f"build_range builds successors='all' boxes; the plan has successors={plan.successors!r}.")
    if not boxes_supported(grid.dim, offset_bound(plan.eta)):
        raise _c.InputError(f"successor boxes are built up to 8 dimensions, the grid has {grid.dim}; relation='csr'.")
    ctx = RangeContext(system, grid, plan)
    _CACHE[:] = [ctx]
    return ctx


def _context(system, grid, plan, context):
    if context is not None:
        return context
    if _CACHE and _CACHE[0].key == (id(system), id(grid), id(plan)):
        return _CACHE[0]
    return prepare_range(system, grid, plan)


def build_range(
    system,
    grid,
    plan,
    start,
    stop,
    successors_out,
    codes_out,
    *,
    context: Optional[RangeContext] = None,
    flow=None,
    flow_error=None,
) -> SideEntries:
    """Nearest successors and box codes of the states ``start .. stop`` (all inputs); the range's side entries.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
        The system.
    grid : Grid
        ``[D]_eta``.
    plan : BuildPlan
        The plan (``successors="all"``).
    start, stop : int
        The states ``start <= s < stop``.
    successors_out : (stop - start, n_inputs) array of ``grid.index_dtype``
        Output: the nearest successors (C-contiguous).
    codes_out : (stop - start, n_inputs) array of :func:`code_dtype`
        Output: the canonical box codes (0 where the successor is -1).
    context : RangeContext, optional
        :func:`prepare_range` (default: the process's last one for these objects, prepared if needed).
    flow, flow_error : arrays, optional
        Nonlinear systems (required there): the computed flows ``((stop - start) * n_inputs, n)`` of the range's
        pairs and their error bounds ``((stop - start) * n_inputs,)``.

    Returns
    -------
    SideEntries
        The range's pairs with nearest point outside ``[D]_eta`` (global indices) and their boxes.

    Raises
    ------
    ValueError
        Bad outputs or range (an :class:`~stochabs_nb.core.coerce.InputError`), a non-finite error bound of a
        finite flow, or a box beyond the code's offset bound (an integration error over what the design allows).

    References
    ----------
    Equation (5.1) (``T2``): the rows of the transition relation of ``S_q(Sigma)`` for a range of states (every
    lattice point within ``eta`` of the flow, the radius enlarged by the flow's error bound); Section 4
    (``symbolic``) for the systems. Not from the paper: the rows stored as implicit boxes (a nearest successor and a
    shape code) and the out-of-domain sink.
    """
    ctx = _context(system, grid, plan, context)
    la, n, k = ctx.lattice, ctx.n, ctx.n_inputs
    start = _c.integer("start", start, low=0, high=grid.n_states)
    stop = _c.integer("stop", stop, low=start, high=grid.n_states)
    m = stop - start
    for name, arr, dt in (("successors_out", successors_out, grid.index_dtype), ("codes_out", codes_out, ctx.dtype)):
        if not isinstance(arr, np.ndarray) or arr.shape != (m, k) or arr.dtype != dt or not arr.flags.c_contiguous:
            raise _c.InputError(f"{name} must be a C-contiguous ({m}, {k}) {np.dtype(dt)} array.")
    P = m * k
    if ctx.linear is not None:
        # fused: the flows are computed in the kernel and never stored; the pairs outside [D]_eta again
        offsets, marks, encoded = _linear_codes(ctx, start, stop, successors_out, codes_out)
        ns = int(offsets[-1])
        rows = np.empty(ns, dtype=np.int64)
        lo = np.empty((ns, n), dtype=np.int64)
        hi = np.empty((ns, n), dtype=np.int64)
        fin = _linear_side(ctx, start, successors_out, offsets, marks, rows, lo, hi, None, codes_out, encoded)
        if not fin.all():
            rows, lo, hi = rows[fin], lo[fin], hi[fin]
        return SideEntries(rows, *canonical_side_boxes(grid, lo, hi))
    else:
        if flow is None or flow_error is None:
            raise _c.InputError("a nonlinear system's range needs its flow= and flow_error= (the integrated pairs).")
        Y = np.ascontiguousarray(flow, dtype=np.float64)
        E = np.asarray(flow_error, dtype=np.float64)
        if Y.shape != (P, n) or E.shape != (P,):
            raise _c.InputError(f"flow must be ({P}, {n}) and flow_error ({P},) for states {start}..{stop}.")
        R = ctx.radius + E
        # a sink row (non-finite flow) keeps the base radius; a finite flow with a non-finite bound is refused
        sink = ~np.all(np.isfinite(Y), axis=1)
        R[sink] = ctx.radius
        if not np.all(np.isfinite(R)):
            q = int(np.flatnonzero(~np.isfinite(R))[0])
            raise ValueError(
                f"The integration error bound of the trajectory of pair {start * k + q} (state {start + q // k}, "
                f"input {q % k}) is not finite; use a shorter tau (now {plan.tau:g}) or a larger eta."
            )
    flags = np.empty(P, dtype=np.int8)
    succ = successors_out.reshape(-1)
    _k.box_codes(
        Y, R, ctx.eta, la.k_lo, la.shape, la.strides, la.is_box, la.l2s, ctx.bound, succ, codes_out.reshape(-1), flags
    )
    if np.any(flags == _k.BOX_BAD):
        q = int(np.flatnonzero(flags == _k.BOX_BAD)[0])
        raise ValueError(
            f"The related successors of pair {start * k + q} (state {start + q // k}, input {q % k}) reach beyond "
            f"{ctx.bound} lattice step(s) of its nearest point (radius {R[q]:.6g}, eta = {ctx.eta:g}): its "
            "integration error exceeds what the design allows; lower rtol, shorten tau or use a larger eta."
        )
    rows = np.flatnonzero(flags == _k.BOX_OUTSIDE)
    lo = np.empty((rows.size, n), dtype=np.int64)
    hi = np.empty((rows.size, n), dtype=np.int64)
    if rows.size:
        _k.side_boxes(Y, R, rows, ctx.eta, la.k_lo, lo, hi)
    return SideEntries(rows.astype(np.int64) + start * k, *canonical_side_boxes(grid, lo, hi))


def _linear_codes(ctx, start, stop, successors_out, codes_out):
    """Phase 1 of a linear range: successors and codes; the exclusive prefix sums of its sink counts per block and
    the marks of the states with sinks (``_kernels.relation.linear_box_codes``)."""
    la = ctx.lattice
    Ad, C = ctx.linear
    args = (la.is_box, la.s2l, la.l2s, la.k_lo, la.shape, la.strides, ctx.eta, Ad, C, ctx.radius, ctx.bound)
    sinks = np.empty(-(-(stop - start) // _k.BOX_BLOCK), dtype=np.int64)
    marks = np.empty(sinks.size * _k.MARK_WORDS, dtype=np.uint64)
    enc = np.ones(1, dtype=np.int64)  # the side boxes left encoded where the kernel can (phase 2 decodes them)
    nbad = _k.linear_box_codes(start, stop, *args, successors_out, codes_out, sinks, marks, enc)
    if nbad:
        raise ValueError(
            f"{nbad} pair(s) of states {start}..{stop} relate states beyond {ctx.bound} lattice step(s) of their "
            f"nearest point (radius {ctx.radius:.6g}, eta = {ctx.eta:g}); this is a defect, please report it."
        )
    offsets = np.zeros(sinks.size + 1, dtype=np.int64)
    np.cumsum(sinks, out=offsets[1:])
    return offsets, marks, bool(enc[0])


def _linear_side(ctx, start, successors_out, offsets, marks, rows, lo, hi, fin=None, codes_out=None, encoded=False):
    """Phase 2: the side boxes of the range's sink pairs into ``rows`` (global pairs), ``lo``, ``hi``; finite mask
    (into ``fin`` when given).  ``encoded``: phase 1 left them in ``successors_out`` and ``codes_out``
    (``_kernels.side_boxes.side_decode`` writes them and restores the outputs)."""
    la = ctx.lattice
    Ad, C = ctx.linear
    if fin is None:
        fin = np.empty(rows.shape[0], dtype=np.bool_)
    fin[:] = True
    if rows.shape[0]:
        if encoded:
            succ, codes = successors_out.reshape(-1), codes_out.reshape(-1)
            _k.side_decode(offsets, marks, ctx.n_inputs, succ, codes, la.shape, rows, lo, hi, fin)
        else:
            sargs = (la.is_box, la.s2l, la.k_lo, la.shape, ctx.eta, Ad, C, ctx.radius)
            _k.linear_side_blocks(offsets, successors_out.reshape(-1), start, *sargs, rows, lo, hi, fin, marks)
        rows += start * ctx.n_inputs
    return fin


def build_linear_boxes(system, grid, plan, successors, codes, chunks, context=None) -> SuccessorBoxes:
    """The in-process build of a linear system's boxes: :func:`build_range`'s two phases over all chunks.

    Phase 1 writes the successors and codes of every chunk and counts its sink pairs; the side table is then
    allocated once at its exact size and phase 2 fills it chunk by chunk (no concatenation: the peak memory holds
    the side table once).

    Parameters
    ----------
    system, grid, plan
        As for :func:`build_range` (a linear system).
    successors, codes : (n_states, n_inputs) arrays
        The outputs (``grid.index_dtype`` and :func:`code_dtype`).
    chunks : callable
        ``chunks(work)`` calls ``work(a, b)`` over consecutive state ranges covering ``0 .. n_states``.
    context : RangeContext, optional
        :func:`prepare_range`.

    Returns
    -------
    SuccessorBoxes
        The boxes.

    Raises
    ------
    ValueError
        As :func:`build_range`, or a side table over the memory budget.

    References
    ----------
    Equation (5.1) (``T2``): the transition relation of ``S_q(Sigma)`` of a linear system, every state. Not from the
    paper: its storage as implicit boxes.
    """
    ctx = _context(system, grid, plan, context)
    n = ctx.n
    parts = []

    def codes_of(a, b):
        parts.append((a, b, *_linear_codes(ctx, a, b, successors[a:b], codes[a:b])))

    chunks(codes_of)
    total = sum(int(o[-1]) for _, _, o, _, _ in parts)
    _mem.check(total * (8 + 16 * n + 1), f"the side table of {total} successor boxes outside [D]_eta", plan.budget)
    # one allocation for the three arrays (contiguous views): large enough for transparent huge pages, where the
    # three separate ones took ~4 KiB pages (thousands more page faults on the DC grid)
    buf = np.empty(total * (1 + 2 * n), dtype=np.int64)
    rows = buf[:total]
    lo = buf[total : total * (1 + n)].reshape(total, n)
    hi = buf[total * (1 + n) :].reshape(total, n)
    fin = np.empty(total, dtype=np.bool_)
    t = 0
    for a, b, off, marks, encoded in parts:
        ns = int(off[-1])
        sl = slice(t, t + ns)
        _linear_side(ctx, a, successors[a:b], off, marks, rows[sl], lo[sl], hi[sl], fin[sl], codes[a:b], encoded)
        t += ns
    if not fin.all():
        rows, lo, hi = rows[fin], lo[fin], hi[fin]
    # the kernel wrote the side boxes clipped already (canonical_side_boxes would find nothing to clip)
    return _assemble(grid, successors, codes, [SideEntries(rows, lo, hi)], ctx.bound, canonical=True)


def assemble(grid, successors, codes, entries: Sequence[SideEntries], bound: Optional[int] = None) -> SuccessorBoxes:
    """The :class:`SuccessorBoxes` of a build from its ranges (in any order) and their side entries.

    Parameters
    ----------
    grid : Grid
        ``[D]_eta``.
    successors, codes : (n_states, n_inputs) arrays
        The filled outputs of :func:`build_range` over all states.
    entries : sequence of SideEntries
        The side entries of every range.
    bound : int, optional
        :func:`offset_bound` of the plan (default 1, the bound of every accepted build).

    Returns
    -------
    SuccessorBoxes
        The boxes (the side table sorted by pair).

    Raises
    ------
    ValueError
        Side tables over the memory budget.

    References
    ----------
    Not from the paper: joins the pieces of the toolkit's implicit successor boxes (the relation of Equation (5.1)
    (``T2``) built range by range).
    """
    return _assemble(grid, successors, codes, entries, bound, canonical=False)


def _assemble(grid, successors, codes, entries, bound, canonical):
    """:func:`assemble`; ``canonical``: the side boxes are clipped already (a linear build's kernel clips them)."""
    n = grid.dim
    bound = 1 if bound is None else int(bound)
    m = sum(int(e.pairs.size) for e in entries)
    if len(entries) == 1:  # one piece: kept as it is (no copy)
        pairs, lo, hi = entries[0].pairs.astype(np.int64, copy=False), entries[0].lo, entries[0].hi
    elif entries:
        _mem.check(m * (8 + 16 * n) * 2.0, f"the side table of {m} successor boxes outside [D]_eta")
        pairs = np.concatenate([e.pairs for e in entries]).astype(np.int64, copy=False)
        lo = np.concatenate([e.lo for e in entries]).reshape(-1, n)
        hi = np.concatenate([e.hi for e in entries]).reshape(-1, n)
    else:
        pairs, lo, hi = np.empty(0, np.int64), np.empty((0, n), np.int64), np.empty((0, n), np.int64)
    if pairs.size > 1 and bool(np.any(pairs[1:] < pairs[:-1])):
        order = np.argsort(pairs, kind="stable")
        pairs, lo, hi = pairs[order], lo[order], hi[order]
    if not canonical:
        lo, hi = canonical_side_boxes(grid, lo, hi)
    for a in (pairs, lo, hi):
        a.setflags(write=False)
    return SuccessorBoxes(grid, successors, codes, shape_table(n, bound), pairs, lo, hi)


def canonical_side_boxes(grid, lo, hi):
    """Side boxes clipped to ``-1 .. shape`` on every axis: the same rows, coordinates within one step of the lattice.

    A box's row is its lattice points (clipping to ``-1 .. shape`` keeps them all) plus the sink when it meets a
    point outside ``[D]_eta`` (it still does: a box reaching beyond the lattice on an axis keeps the slab ``-1`` or
    ``shape`` there).  A flow far outside ``D`` thus gives a box next to the lattice, whatever its distance, and a
    saved model's side table stays within the bounds its load checks.

    Parameters
    ----------
    grid : Grid
        ``[D]_eta``.
    lo, hi : (m, n) int64 arrays
        The boxes (lattice coordinates relative to ``grid.k_lo``, ``lo <= hi``).

    Returns
    -------
    (lo, hi)
        The clipped boxes (the inputs themselves when nothing needs clipping).

    Raises
    ------
    ValueError
        ``lo`` or ``hi`` whose last axis is not the grid's dimension (NumPy cannot broadcast them).

    References
    ----------
    Not from the paper: a storage convention of the toolkit's implicit successor boxes (the same rows of Equation
    (5.1) (``T2``), the sink standing for the points outside ``[D]_eta``).
    """
    shape = np.asarray(grid.shape, np.int64)
    if lo.size == 0 or not (bool(np.any(lo < -1)) or bool(np.any(hi > shape))):
        return lo, hi
    return np.clip(lo, -1, shape), np.clip(hi, -1, shape)
