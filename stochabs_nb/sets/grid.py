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
from dataclasses import dataclass
from typing import Iterator, Optional

import numpy as np

from stochabs_nb.sets.boxes import Box, FiniteSet, SetLike, as_set

__all__ = ["Grid", "count_points", "axis_range", "GRID_TOL", "index_dtype"]

#: relative tolerance used when deciding whether ``k * eta`` lies on a boundary
GRID_TOL = 1e-9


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
    """
    return np.int32 if count < np.iinfo(np.int32).max else np.int64


def _check_eta(eta: float, span: float, what: str = "eta", setname: str = "D") -> float:
    eta = float(eta)
    if not np.isfinite(eta) or eta <= 0:
        raise ValueError(f"{what} must be a positive number, got {eta}.")
    if eta > span * (1 + GRID_TOL):
        raise ValueError(
            f"{what}={eta:g} exceeds span({setname})={span:g}; the paper's [{setname}]_{what} is only defined for "
            f"{what} <= span({setname}). Choose {what} <= {span:g}."
        )
    return eta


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
        the boundary.
    """
    k_lo = int(np.ceil(lo / eta - GRID_TOL * max(1.0, abs(lo / eta))))
    k_hi = int(np.floor(hi / eta + GRID_TOL * max(1.0, abs(hi / eta))))
    return k_lo, k_hi


def count_points(domain: SetLike, eta: float) -> int:
    """Exact ``|[domain]_eta|`` without building the grid (boxes overlapping in a union counted once).

    Parameters
    ----------
    domain : Box, BoxUnion or FiniteSet
        The set.
    eta : float
        Quantisation (``0 < eta <= span(domain)``; ignored for a finite set).

    Returns
    -------
    int
        The number of points.
    """
    dom = as_set(domain, "domain")
    if isinstance(dom, FiniteSet):
        return len(dom)
    eta = _check_eta(eta, dom.span)
    if isinstance(dom, Box):
        return int(np.prod([axis_range(a, b, eta)[1] - axis_range(a, b, eta)[0] + 1 for a, b in zip(dom.lo, dom.hi)]))
    return Grid(dom, eta).n_states


@dataclass(frozen=True, eq=False)
class Grid:
    """The origin-aligned grid ``[D]_eta`` of a box or finite union of boxes.

    Parameters
    ----------
    domain : Box or BoxUnion
        The set ``D`` (or ``U``) to quantise.
    eta : float
        Quantisation parameter; must satisfy ``0 < eta <= span(domain)``.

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

    def __init__(self, domain: SetLike, eta: float):
        dom = as_set(domain, "domain")
        if isinstance(dom, FiniteSet):
            raise ValueError("A finite set is already finite; it needs no grid (Remark remark5: use U_q = U).")
        eta = _check_eta(eta, dom.span)
        ranges = [[axis_range(a, b, eta) for a, b in zip(bx.lo, bx.hi)] for bx in dom.boxes]
        k_lo = np.min([[r[0] for r in rr] for rr in ranges], axis=0).astype(np.int64)
        k_hi = np.max([[r[1] for r in rr] for rr in ranges], axis=0).astype(np.int64)
        shape = (k_hi - k_lo + 1).astype(np.int64)
        object.__setattr__(self, "domain", dom)
        object.__setattr__(self, "eta", eta)
        object.__setattr__(self, "k_lo", k_lo)
        object.__setattr__(self, "shape", shape)
        for a in (k_lo, shape):
            a.setflags(write=False)
        if isinstance(dom, Box):
            object.__setattr__(self, "n_states", int(np.prod(shape)))
            object.__setattr__(self, "lattice_to_state", None)
            object.__setattr__(self, "state_to_lattice", None)
        else:
            total = int(np.prod(shape))
            valid = np.zeros(tuple(shape), dtype=bool)
            for rr in ranges:
                sl = tuple(slice(r0 - kl, r1 - kl + 1) for (r0, r1), kl in zip(rr, k_lo))
                valid[sl] = True
            flat = valid.ravel()
            s2l = np.flatnonzero(flat).astype(index_dtype(total))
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
        return index_dtype(max(self.n_states, int(np.prod(self.shape))))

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
        s = np.asarray(states, dtype=np.int64)
        return s if self.is_box else self.state_to_lattice[s].astype(np.int64)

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
        x = np.atleast_2d(np.asarray(x, dtype=float))
        q = x / self.eta
        k = (np.sign(q) * np.floor(np.abs(q) + 0.5)).astype(np.int64) - self.k_lo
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
            raise ValueError(f"Region has dimension {reg.dim}, the grid has {self.dim}.")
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
