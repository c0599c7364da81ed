"""Quantised sets ``[B]_eta`` of the paper (Notations, Section `II.A`).

``[B]_eta = {b in B : b_i = k_i * eta, k_i integer}``: the grid is
*origin-aligned* (points are integer multiples of ``eta``), not aligned to the
corner of ``B``.  For a finite union ``A = U_j A_j``, ``[A]_eta = U_j [A_j]_eta``.
The span checks ``eta <= span(B)`` are enforced.

A :class:`Grid` stores no per-state Python objects: states are numbered in
C order over the bounding integer lattice ``k_lo .. k_hi``; for a union of
boxes an ``int32``/``int64`` map from lattice cells to states (``-1`` for cells
that are not in ``[A]_eta``) is kept.  Coordinates are computed on demand,
chunk by chunk.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from typing import Iterator, Optional

import numpy as np

from stochabs_nb.core import memory as _memory
from stochabs_nb.core.coerce import InputError, int_array, integer, real
from stochabs_nb.sets.boxes import Box, FiniteSet, SetLike, _points, as_set

__all__ = ["Grid", "count_points", "axis_range", "GRID_TOL", "index_dtype"]

#: relative tolerance used when deciding whether ``k * eta`` lies on a boundary
GRID_TOL = 1e-9
#: the most that tolerance may be, in lattice steps: a point of ``[D]_eta`` lies at most ``1e-6 eta`` outside ``D``
#: (a rounding allowance), however far from the origin ``D`` is (relative to ``|k|`` alone, a domain near ``1e7``
#: with ``eta = 1e-3`` would take in ten lattice points outside it)
GRID_TOL_STEPS = 1e-6

#: largest lattice index ``|k|`` (and number of lattice points) a grid may have: 64-bit indices, with head room
MAX_INDEX = 1 << 62


def index_dtype(count: int):
    """``int32`` while ``count`` fits, ``int64`` beyond.

    Parameters
    ----------
    count : int
        The largest index (plus one) to hold.

    Returns
    -------
    numpy integer type
        ``np.int32`` or ``np.int64``.

    Raises
    ------
    InputError
        If ``count`` is not a non-negative integer.

    References
    ----------
    Not from the paper: a storage choice of the toolkit (32-bit indices, while they suffice, halve the memory of
    the index arrays).
    """
    count = integer("count", count, low=0)
    return np.int32 if count < np.iinfo(np.int32).max else np.int64


def _check_eta(eta: float, span: float, what: str = "eta", setname: str = "D") -> float:
    eta = real(
        what, eta, positive=True, hint=f"{what} is the lattice spacing of [{setname}]_{what}: 0 < {what} <= span."
    )
    if eta > span * (1 + GRID_TOL):
        raise InputError(
            f"{what}={eta:g} exceeds span({setname})={span:g}; the paper's [{setname}]_{what} is only defined for "
            f"{what} <= span({setname}). Choose {what} <= {span:g}."
        )
    return eta


def _axis_steps(lo: float, hi: float, eta: float, what: str = "eta") -> None:
    """Refuse (ValueError naming ``what``) a spacing so small that ``x / eta`` leaves the 64-bit index range."""
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        q = max(abs(lo / eta), abs(hi / eta))
    if not q <= MAX_INDEX:
        need = max(abs(lo), abs(hi)) / MAX_INDEX
        raise InputError(
            f"{what}={eta:g} is too small for the interval [{lo:g}, {hi:g}]: the lattice indices k = x/{what} reach "
            f"{q:.3g}, beyond the 64-bit index range ({MAX_INDEX:.3g}). Choose {what} >= {need:.3g} (in practice "
            "far larger: the grid must fit in memory)."
        )


def axis_range(lo: float, hi: float, eta: float) -> tuple[int, int]:
    """Integer range ``k_lo..k_hi`` of the points ``k*eta`` in ``[lo, hi]`` (with tolerance).

    Parameters
    ----------
    lo, hi : float
        The interval.
    eta : float
        Lattice spacing.

    Returns
    -------
    (int, int)
        ``(k_lo, k_hi)`` (empty when ``k_hi < k_lo``); the relative tolerance :data:`GRID_TOL` keeps points on
        the boundary, capped at :data:`GRID_TOL_STEPS` lattice steps (no point lies more than ``1e-6 eta`` outside).

    Raises
    ------
    InputError
        ``lo``, ``hi`` not finite real numbers, ``eta`` not positive, or so small that the indices leave 64 bits.

    References
    ----------
    Section 2.1 (``II.A``): the points ``k eta`` (``k`` integer) of ``[B]_eta`` along one axis of a box.
    """
    lo, hi = real("lo", lo), real("hi", hi)
    eta = real("eta", eta, positive=True)
    _axis_steps(lo, hi, eta)
    return _axis_range(lo, hi, eta)


def _axis_range(lo: float, hi: float, eta: float) -> tuple[int, int]:
    k_lo = int(np.ceil(lo / eta - min(GRID_TOL * max(1.0, abs(lo / eta)), GRID_TOL_STEPS)))
    k_hi = int(np.floor(hi / eta + min(GRID_TOL * max(1.0, abs(hi / eta)), GRID_TOL_STEPS)))
    return k_lo, k_hi


def _ranges(dom, eta: float, what: str):
    """Per member box, per axis, ``(k_lo, k_hi)`` (refusing spacings beyond the index range first)."""
    for bx in dom.boxes:
        for a, b in zip(bx.lo, bx.hi):
            _axis_steps(float(a), float(b), eta, what)
    return [[_axis_range(float(a), float(b), eta) for a, b in zip(bx.lo, bx.hi)] for bx in dom.boxes]


def _union_count(ranges, max_cells: int = 2_000_000):
    """``|U_j prod_i [r0_ij, r1_ij]|`` over the integers, exactly, without a dense lattice (None: too many cells).

    The breakpoints of the member ranges cut every axis into pieces; a cell (a product of pieces) lies
    either wholly inside or wholly outside each member, so the count is the sum of the covered cells'
    sizes.  Cost: the number of cells, at most ``(2 * members)^n``; beyond ``max_cells`` None is returned
    (the caller counts on the dense lattice, within its memory budget).
    """
    n = len(ranges[0])
    rr = [[(r0, r1) for (r0, r1) in m] for m in ranges if all(r1 >= r0 for (r0, r1) in m)]
    if not rr:
        return 0
    if len(rr) == 1:
        return math.prod(r1 - r0 + 1 for (r0, r1) in rr[0])
    cuts = [sorted({m[i][0] for m in rr} | {m[i][1] + 1 for m in rr}) for i in range(n)]
    n_cells = math.prod(len(c) - 1 for c in cuts)
    if n_cells > max_cells:
        return None
    starts = [np.array(c[:-1], dtype=np.int64) for c in cuts]
    grids = np.meshgrid(*[np.arange(len(st)) for st in starts], indexing="ij")
    idx = [g.reshape(-1) for g in grids]
    covered = np.zeros(idx[0].size, dtype=bool)
    for m in rr:
        inside = np.ones(idx[0].size, dtype=bool)
        for i, (r0, r1) in enumerate(m):
            k = starts[i][idx[i]]
            inside &= (k >= r0) & (k <= r1)
        covered |= inside
    cells = np.flatnonzero(covered)
    fsz = np.ones(cells.size)
    for i in range(n):
        fsz *= np.diff(np.array(cuts[i], dtype=float))[idx[i][cells]]
    if fsz.sum() < 2.0**61:  # exact in int64
        isz = np.ones(cells.size, dtype=np.int64)
        for i in range(n):
            isz *= np.diff(np.array(cuts[i], dtype=np.int64))[idx[i][cells]]
        return int(isz.sum())
    sizes = [np.diff(np.array(c, dtype=object)) for c in cuts]  # Python ints: no overflow
    return int(sum(math.prod(int(sizes[i][idx[i][c]]) for i in range(n)) for c in cells))


def _dense_count(ranges, limit: int, what: str) -> int:
    """The count on the dense bounding lattice (many boxes in many dimensions), refused beyond ``limit`` bytes."""
    n = len(ranges[0])
    k_lo = [min(m[i][0] for m in ranges) for i in range(n)]
    shape = [max(0, max(m[i][1] for m in ranges) - k_lo[i] + 1) for i in range(n)]
    total = math.prod(shape)
    _memory.require(
        float(total),
        f"counting {what} on the dense lattice of its bounding box ({float(total):.3g} points; the union has too "
        "many boxes to count cell by cell)",
        limit,
        suggestion="Choose a larger eta or give the domain with fewer boxes.",
    )
    valid = np.zeros(tuple(shape), dtype=bool)
    for m in ranges:
        valid[tuple(slice(r0 - kl, r1 - kl + 1) for (r0, r1), kl in zip(m, k_lo))] = True
    return int(np.count_nonzero(valid))


def _fit_eta(dom, eta: float, nbytes_of, limit: float):
    """The smallest spacing (a few per cent above the least) whose grid needs at most ``limit`` bytes, or None."""
    span = dom.span
    try:
        ratio = nbytes_of(eta) / limit
    except InputError:
        ratio = float("inf")
    cand = eta * max(1.0, min(ratio, 1e300)) ** (1.0 / dom.dim) * 0.9 if math.isfinite(ratio) else eta
    for _ in range(400):
        cand = min(span, cand * 1.05)
        try:
            if nbytes_of(cand) <= limit:
                return cand
        except InputError:
            pass
        if cand >= span:
            return None
    return None  # pragma: no cover


def count_points(domain: SetLike, eta: float) -> int:
    """Exact ``|[domain]_eta|`` without building the grid (boxes overlapping in a union counted once).

    Counting never allocates the lattice: a box gives the product of the axis counts, a union is counted
    over the cells cut by its members' faces (so a count of 10^40 points is returned, not allocated).

    Parameters
    ----------
    domain : Box, BoxUnion or FiniteSet
        The set.
    eta : float
        Quantisation (``0 < eta <= span(domain)``; ignored for a finite set).

    Returns
    -------
    int
        The number of points (a Python int, possibly astronomically large).

    Raises
    ------
    InputError
        A bad domain or ``eta`` (not positive, above the span, or so small that the indices leave 64 bits).
    MemoryBudgetError
        A union with too many boxes to count cell by cell whose dense bounding lattice does not fit the memory
        budget (refused before allocating it).

    References
    ----------
    Section 2.1 (``II.A``): the number of points of ``[D]_eta``, i.e. of the states ``X_q`` of the symbolic model
    of Equation (5.1) (``T2``) inside ``D``.
    """
    dom = as_set(domain, "domain")
    if isinstance(dom, FiniteSet):
        return len(dom)
    eta = _check_eta(eta, dom.span)
    ranges = _ranges(dom, eta, "eta")
    k = _union_count(ranges)
    return k if k is not None else _dense_count(ranges, _memory.budget(None), f"[D]_eta (eta={eta:g})")


def _lattice_bytes(ranges, n_states: int) -> tuple[int, int]:
    """(lattice points of the bounding box, bytes of the union's maps: mask, lattice->state, state->lattice)."""
    n = len(ranges[0])
    k_lo = [min(m[i][0] for m in ranges) for i in range(n)]
    k_hi = [max(m[i][1] for m in ranges) for i in range(n)]
    total = math.prod(max(0, b - a + 1) for a, b in zip(k_lo, k_hi))
    isz = np.dtype(index_dtype(total)).itemsize
    return total, total * (1 + isz) + n_states * (8 + isz)


@dataclass(frozen=True, eq=False)
class Grid:
    """The origin-aligned grid ``[D]_eta`` of a box or finite union of boxes.

    Parameters
    ----------
    domain : Box or BoxUnion
        The set ``D`` (or ``U``) to quantise.
    eta : float
        Quantisation parameter; must satisfy ``0 < eta <= span(domain)``.
    memory_budget : int, optional
        Bytes the lattice maps of a union may take (capped at the available memory; default half of it).  A union
        whose dense map over the bounding lattice would need more is refused *before* allocating, with the
        smallest spacing that fits.  A single box allocates nothing.
    name, setname : str
        How the spacing and the set are called in messages (``"mu"``, ``"U"`` for an input grid).

    Raises
    ------
    InputError
        A bad domain (not a box or union of boxes: a finite set needs no grid) or spacing (not positive, above
        the span, or so small that the indices leave 64 bits, or a grid of more than 2**62 lattice points).
    MemoryBudgetError
        A union's lattice map over ``memory_budget`` (the message names the smallest spacing that fits).

    References
    ----------
    Section 2.1 (``II.A``): ``[B]_eta = {b in B : b_i = k_i eta}`` and ``[A]_eta = U_j [A_j]_eta`` for a union
    (``eta <= span``); it gives the states ``X_q = [R^n]_eta`` of Equation (5.1) (``T2``) inside ``D`` and the
    inputs ``U_q = [U]_mu``.  The state numbering and the lattice maps are the toolkit's own.

    Attributes
    ----------
    k_lo : (n,) int64
        Smallest integer multiple per axis over the bounding lattice.
    shape : (n,) int64
        Lattice extent per axis.
    n_states : int
        ``|[D]_eta|``.
    lattice_to_state : ndarray or None
        For a union, map from C-order lattice index to state index (-1 when the lattice
        point is not in ``[D]_eta``); ``None`` for a single box (identity).
    state_to_lattice : ndarray or None
        Inverse map for a union, ``None`` for a single box.
    """

    domain: SetLike
    eta: float
    k_lo: np.ndarray
    shape: np.ndarray
    n_states: int
    lattice_to_state: Optional[np.ndarray]
    state_to_lattice: Optional[np.ndarray]

    def __init__(self, domain: SetLike, eta: float, *, memory_budget=None, name: str = "eta", setname: str = "D"):
        dom = as_set(domain, "domain")
        if isinstance(dom, FiniteSet):
            raise InputError(
                "domain is a finite set: it is already finite and needs no grid (Remark 5.6 (remark5): use U_q = U)."
            )
        eta = _check_eta(eta, dom.span, name, setname)
        ranges = _ranges(dom, eta, name)
        k_lo = np.min([[r[0] for r in rr] for rr in ranges], axis=0).astype(np.int64)
        k_hi = np.max([[r[1] for r in rr] for rr in ranges], axis=0).astype(np.int64)
        shape_py = [int(b) - int(a) + 1 for a, b in zip(k_lo, k_hi)]
        total = math.prod(shape_py)
        if total > MAX_INDEX:
            raise InputError(
                f"[{setname}]_{name} with {name}={eta:g} has {float(total):.3g} lattice points, more than 64-bit "
                f"indices can number; choose a larger {name}."
            )
        shape = np.array(shape_py, dtype=np.int64)
        if not isinstance(dom, Box):
            limit = _memory.budget(memory_budget)
            n_states = _union_count(ranges)
            if n_states is None:  # too many boxes to count cell by cell: at most the bounding lattice
                n_states = total

            def need(e):
                r = _ranges(dom, e, name)
                c = _union_count(r)
                return _lattice_bytes(r, c if c is not None else _lattice_bytes(r, 0)[0])[1]

            nbytes = _lattice_bytes(ranges, n_states)[1]
            if nbytes > limit:
                fit = _fit_eta(dom, eta, need, limit)
                hint = (
                    f"Choose {name} >= {fit:.4g} (its lattice map fits), or give the domain as one box."
                    if fit is not None
                    else f"No {name} <= span({setname}) fits; give the domain as one box or raise the budget."
                )
                _memory.require(
                    nbytes,
                    f"the grid [{setname}]_{name} ({name}={eta:g}) of a union of {len(dom.boxes)} boxes: its "
                    f"lattice map over the bounding box ({float(total):.3g} lattice points, {n_states} states)",
                    limit,
                    suggestion=hint,
                )
        object.__setattr__(self, "domain", dom)
        object.__setattr__(self, "eta", eta)
        object.__setattr__(self, "k_lo", k_lo)
        object.__setattr__(self, "shape", shape)
        for a in (k_lo, shape):
            a.setflags(write=False)
        if isinstance(dom, Box):
            object.__setattr__(self, "n_states", int(total))
            object.__setattr__(self, "lattice_to_state", None)
            object.__setattr__(self, "state_to_lattice", None)
        else:
            valid = np.zeros(tuple(shape_py), dtype=bool)
            for rr in ranges:
                sl = tuple(slice(r0 - kl, r1 - kl + 1) for (r0, r1), kl in zip(rr, k_lo))
                valid[sl] = True
            flat = valid.ravel()
            s2l = np.flatnonzero(flat).astype(index_dtype(total))
            del valid, flat
            l2s = np.full(total, -1, dtype=index_dtype(total))
            l2s[s2l] = np.arange(s2l.size, dtype=l2s.dtype)
            s2l.setflags(write=False)
            l2s.setflags(write=False)
            object.__setattr__(self, "n_states", int(s2l.size))
            object.__setattr__(self, "lattice_to_state", l2s)
            object.__setattr__(self, "state_to_lattice", s2l)

    # ------------------------------------------------------------------
    @property
    def dim(self) -> int:
        """Dimension ``n``."""
        return int(self.k_lo.size)

    @property
    def is_box(self) -> bool:
        """The domain is one box (state index = lattice index)."""
        return self.lattice_to_state is None

    @property
    def index_dtype(self):
        """The integer type of state and lattice indices (``int32`` while they fit)."""
        return index_dtype(max(self.n_states, math.prod(int(s) for s in self.shape)))

    @property
    def strides(self) -> np.ndarray:
        """C-order strides of the lattice (int64)."""
        st = np.ones(self.dim, dtype=np.int64)
        for i in range(self.dim - 2, -1, -1):
            st[i] = st[i + 1] * self.shape[i + 1]
        return st

    def axis_values(self, i: int) -> np.ndarray:
        """Coordinates of the lattice along axis ``i``.

        Parameters
        ----------
        i : int
            The axis.

        Returns
        -------
        (shape[i],) float array
            ``(k_lo[i] + 0, 1, ...) * eta``.
        """
        i = integer("i", i, low=0, high=self.dim - 1, hint="It is an axis of the grid.")
        _memory.check(float(self.shape[i]) * 16, f"the {int(self.shape[i])} coordinates of axis {i}")
        return (self.k_lo[i] + np.arange(self.shape[i])) * self.eta

    def lattice_index(self, states) -> np.ndarray:
        """C-order lattice indices of the given states.

        Parameters
        ----------
        states : int array-like
            State indices.

        Returns
        -------
        int64 array
            Their lattice indices (the states themselves for a box).
        """
        s = self._states(states)
        return s if self.is_box else self.state_to_lattice[s].astype(np.int64)

    def _states(self, states) -> np.ndarray:
        if isinstance(states, np.ndarray) and states.dtype.kind in "iu" and states.dtype.itemsize <= 8:
            s = states.astype(np.int64, copy=False)
            if s.size and (s.min() < 0 or s.max() >= self.n_states):
                raise InputError(
                    f"states must be state indices in 0..{self.n_states - 1}, got values from {s.min()} to {s.max()}."
                )
        else:
            s = int_array("states", states, low=0, high=max(self.n_states - 1, 0), hint="They are state indices.")
        if s.ndim > 1:
            raise InputError(f"states must be a 1-D array of state indices, got shape {s.shape}.")
        return np.atleast_1d(s)

    def multi_index(self, states) -> np.ndarray:
        """Integer multiples ``k`` (shape ``(len, n)``) of the given states.

        Parameters
        ----------
        states : int array-like
            State indices.

        Returns
        -------
        (len, n) int64 array
            ``k`` with coordinates ``k * eta``.
        """
        lat = self.lattice_index(states)
        out = np.empty((lat.size, self.dim), dtype=np.int64)
        rem = lat.copy()
        for i, st in enumerate(self.strides):
            out[:, i] = rem // st
            rem -= out[:, i] * st
        return out + self.k_lo

    def points(self, states=None) -> np.ndarray:
        """Coordinates ``k * eta`` of the given states (all states if ``None``), shape ``(len, n)``.

        Parameters
        ----------
        states : int array-like, optional
            State indices (default: all).

        Returns
        -------
        (len, n) float array
            The points (the same operations as the kernels' ``_kernels.lattice.coords``).
        """
        if states is None:
            _memory.check(
                float(self.n_states) * self.dim * 8 * 3,
                f"the coordinates of all {self.n_states} points of the grid (eta={self.eta:g})",
                suggestion="Ask for the points chunk by chunk (Grid.chunks), or choose a larger eta.",
            )
            states = np.arange(self.n_states)
        return self.multi_index(states).astype(float) * self.eta

    def chunks(self, chunk_size: int = 1 << 16) -> Iterator[tuple[int, int]]:
        """Half-open ranges ``(start, stop)`` of state indices, for chunked kernels.

        Parameters
        ----------
        chunk_size : int
            States per range.

        Returns
        -------
        iterator of (int, int)
            The ranges, in order.
        """
        chunk_size = integer("chunk_size", chunk_size, low=1)
        for a in range(0, self.n_states, chunk_size):
            yield a, min(a + chunk_size, self.n_states)

    def nearest(self, x) -> np.ndarray:
        """Index of the nearest point of ``[R^n]_eta`` if it lies in ``[D]_eta``, else ``-1``.

        Points at exactly half a cell are rounded half-away-from-zero, like the kernels: this is the
        NumPy twin of :func:`stochabs_nb._kernels.lattice.nearest_state` (tested equal, non-finite and
        out-of-range points included).

        Parameters
        ----------
        x : (P, n) or (n,) array
            Points.

        Returns
        -------
        (P,) int64 array
            State indices, -1 outside ``[D]_eta``.
        """
        x = _points(x, self.dim)
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if x.ndim != 2:
            raise InputError(f"x must be points of shape (P, {self.dim}) or ({self.dim},), got shape {x.shape}.")
        with np.errstate(invalid="ignore", over="ignore"):
            q = x / self.eta
            r = np.sign(q) * np.floor(np.abs(q) + 0.5)
            r = np.where(np.isfinite(r) & (np.abs(r) <= MAX_INDEX), r, -(2.0**63))  # far outside: -1, as the kernels
            k = r.astype(np.int64) - self.k_lo
        inside = np.all((k >= 0) & (k < self.shape), axis=1)
        lat = np.where(inside, (np.clip(k, 0, self.shape - 1) * self.strides).sum(axis=1), 0)
        if self.is_box:
            return np.where(inside, lat, -1)
        s = self.lattice_to_state[lat].astype(np.int64)
        return np.where(inside, s, -1)

    def mask(self, region, inflate: float = 0.0) -> np.ndarray:
        """Boolean mask of the states ``x_q`` with ``||x_q||_region <= inflate``.

        ``inflate=0`` gives the states inside ``region`` (the inner version); ``inflate=r``
        gives the r-inflated version used by the inflated formulas ``phi^r``.

        Parameters
        ----------
        region : Box or BoxUnion
            The region.
        inflate : float
            Inflation radius ``r >= 0``.

        Returns
        -------
        (n_states,) bool array
            The mask.
        """
        reg = as_set(region, "region")
        if reg.dim != self.dim:
            raise InputError(f"region has dimension {reg.dim}, the grid has {self.dim}.")
        inflate = real("inflate", inflate, hint="It is the inflation radius r >= 0 of the region.")
        _memory.check(float(self.n_states), f"the mask of the {self.n_states} states of the grid")
        out = np.empty(self.n_states, dtype=bool)
        tol = GRID_TOL * self.eta
        for a, b in self.chunks(1 << 18):
            out[a:b] = reg.distance(self.points(np.arange(a, b))) <= inflate + tol
        return out

    def fingerprint(self) -> str:
        """Identity of the grid: SHA-256 (16 hex digits) of the domain's kind and boxes and of ``eta``.

        Returns
        -------
        str
            The fingerprint (stored in saved models, checked on load).
        """
        h = hashlib.sha256()
        h.update(repr(type(self.domain).__name__).encode())
        for bx in self.domain.boxes:
            h.update(bx.lo.tobytes())
            h.update(bx.hi.tobytes())
        h.update(np.float64(self.eta).tobytes())
        return h.hexdigest()[:16]

    def memory_bytes(self) -> int:
        """Bytes held by the lattice maps (0 for a box).

        Returns
        -------
        int
            Bytes.
        """
        extra = 0 if self.is_box else self.lattice_to_state.nbytes + self.state_to_lattice.nbytes
        return int(extra)

    def __repr__(self) -> str:
        return (
            f"Grid([{self.domain!r}]_{self.eta:g}: {self.n_states} points, lattice {tuple(int(s) for s in self.shape)})"
        )
