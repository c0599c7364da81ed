"""Implicit successor boxes: the ``successors="all"`` relation without an explicit CSR.

For ``successors="all"`` the related successors of a pair ``p = s * n_inputs + j`` are the states within the
radius ``R[p]`` (inf-norm) of the computed point ``y = xi_bar_{x_s,u_j}(tau)``: on every axis ``i`` the integers
``k`` with ``|y_i - k eta| <= R[p]`` form one interval, so the row is the set of lattice points of one
axis-aligned box (clipped to ``[D]_eta``; the out-of-domain sink ``-1`` when the box meets a point outside it).

:class:`SuccessorBoxes` stores that box, not its points.  The box of a pair whose nearest successor
``m = successors[p] >= 0`` is the box ``multi_index(m) + shapes[codes[p]]`` (per axis ``[lo_off, hi_off]``,
inclusive, relative to the nearest lattice point): one byte (two or four with many shapes) per pair next to the
nearest successor, the same memory order as ``successors="nearest"``.  A pair whose nearest point lies outside
``[D]_eta`` (``successors[p] == -1``) keeps its box in a small side table (``outside_pairs``, ``outside_lo``,
``outside_hi``, absolute lattice coordinates ``k`` relative to ``grid.k_lo``); a pair with a non-finite flow has
no box at all (its row is ``[-1]``).

:meth:`SuccessorBoxes.to_csr` is the pure-NumPy definition of the rows: ``-1`` first when some lattice point of
the box lies outside ``[D]_eta`` (beyond the bounding lattice, or in a hole of a union), then the states of the box
in ascending order -- exactly the rows the explicit builder writes.  :meth:`SuccessorBoxes.csr`,
:meth:`SuccessorBoxes.row`, :meth:`SuccessorBoxes.row_counts` and :attr:`SuccessorBoxes.n_transitions` compute the
same with Numba kernels (``stochabs_nb._kernels.abstraction``), without enumerating more than they return.  The
builder of the boxes is :mod:`stochabs_nb.abstraction.ranges` (canonical codes: :func:`~.ranges.shape_table`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stochabs_nb.core.coerce import InputError
from stochabs_nb.sets.grid import Grid

__all__ = ["SuccessorBoxes"]


@dataclass(frozen=True, eq=False)
class SuccessorBoxes:
    """The ``"all"`` relation as one box per pair (see the module docstring).

    Attributes
    ----------
    grid : Grid
        ``[D]_eta`` (its ``k_lo``, ``shape``, ``strides`` and, for a union, ``lattice_to_state``).
    successors : (n_states, n_inputs) int array
        The nearest successor of every pair (``-1``: nearest point outside ``[D]_eta``); the model's own array.
    codes : (n_states, n_inputs) uint8, uint16 or uint32 array
        Index into ``shapes`` of the box of each pair with ``successors >= 0`` (ignored where ``successors < 0``).
    shapes : (n_codes, 2, n) int16 array
        ``shapes[c, 0]`` / ``shapes[c, 1]``: lowest / highest lattice offset per axis, relative to the nearest
        lattice point (inclusive; ``lo_off <= hi_off`` on every axis).
    outside_pairs : (n_out,) int64 array
        Sorted flat pair indices with ``successors == -1`` and a box (a finite flow); every other pair with
        ``successors == -1`` has the row ``[-1]``.
    outside_lo, outside_hi : (n_out, n) int64 arrays
        Their boxes in lattice coordinates relative to ``grid.k_lo`` (may leave ``0 .. shape - 1``).

    Raises
    ------
    InputError
        Arrays of the wrong shape or dtype (``successors`` not ``(n_states, n_inputs)``, ``codes`` not an unsigned
        array of that shape, ``shapes`` not ``(n_codes, 2, n)`` int16 or with ``lo_off > hi_off``, no shape while a
        pair has a nearest successor, side arrays of mismatched shapes).

    References
    ----------
    Equation (5.1) (``T2``): the transition relation of ``S_q(Sigma)`` (Section 4 (``symbolic``)), every row the
    lattice points within ``eta`` of the flow. Not from the paper: its storage as implicit boxes (a nearest successor
    and a shape code per pair, a side table at the boundary) and the out-of-domain sink.
    """

    grid: Grid
    successors: np.ndarray
    codes: np.ndarray
    shapes: np.ndarray
    outside_pairs: np.ndarray
    outside_lo: np.ndarray
    outside_hi: np.ndarray

    def __post_init__(self):
        n = self.grid.dim
        N, k = self.successors.shape if self.successors.ndim == 2 else (-1, -1)
        if self.successors.ndim != 2 or N != self.grid.n_states:
            raise InputError(f"successors must have shape (n_states, n_inputs) = ({self.grid.n_states}, k).")
        if self.codes.shape != self.successors.shape or self.codes.dtype not in (np.uint8, np.uint16, np.uint32):
            raise InputError("codes must be a uint8/uint16/uint32 array of the shape of successors.")
        if self.shapes.ndim != 3 or self.shapes.shape[1:] != (2, n) or self.shapes.dtype != np.int16:
            raise InputError(f"shapes must be an int16 array of shape (n_codes, 2, {n}).")
        if self.shapes.shape[0] == 0 and N * k > 0 and bool((self.successors >= 0).any()):
            raise InputError("shapes is empty while some pair has a nearest successor.")
        if self.shapes.shape[0] and bool((self.shapes[:, 0] > self.shapes[:, 1]).any()):
            raise InputError("every shape needs lo_off <= hi_off on every axis.")
        m = self.outside_pairs.shape[0]
        if self.outside_pairs.ndim != 1 or self.outside_lo.shape != (m, n) or self.outside_hi.shape != (m, n):
            raise InputError(f"outside_pairs must be (n_out,), outside_lo/outside_hi (n_out, {n}).")

    @property
    def n_pairs(self) -> int:
        """Number of pairs ``n_states * n_inputs``."""
        return int(self.successors.size)

    @property
    def memory_bytes(self) -> int:
        """Bytes held by the box arrays (``successors`` is the model's and not counted)."""
        return int(self.codes.nbytes + self.shapes.nbytes + self.outside_pairs.nbytes) + int(
            self.outside_lo.nbytes + self.outside_hi.nbytes
        )

    def pair_box(self, p: int):
        """``(lo, hi, has_box)`` of pair ``p``: its box in lattice coordinates relative to ``grid.k_lo``.

        ``has_box`` is False for a pair whose row is ``[-1]`` (non-finite flow).
        """
        p = int(p)
        k = self.successors.shape[1]
        s, j = divmod(p, k)
        m = int(self.successors[s, j])
        if m >= 0:
            c = self.grid.multi_index([m])[0] - self.grid.k_lo
            sh = self.shapes[int(self.codes[s, j])].astype(np.int64)
            return c + sh[0], c + sh[1], True
        i = int(np.searchsorted(self.outside_pairs, p))
        if i < self.outside_pairs.size and int(self.outside_pairs[i]) == p:
            return self.outside_lo[i].astype(np.int64), self.outside_hi[i].astype(np.int64), True
        n = self.grid.dim
        return np.zeros(n, np.int64), -np.ones(n, np.int64), False

    def row_reference(self, p: int) -> np.ndarray:
        """The CSR row of pair ``p`` (pure NumPy; the definition :meth:`to_csr` concatenates)."""
        lo, hi, has = self.pair_box(p)
        if not has:
            return np.array([-1], np.int64)
        if bool((hi < lo).any()):
            return np.empty(0, np.int64)
        shape = np.asarray(self.grid.shape, np.int64)
        axes = [np.arange(a, b + 1, dtype=np.int64) for a, b in zip(lo, hi)]
        mesh = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, lo.size)  # C order
        inside = ((mesh >= 0) & (mesh < shape)).all(axis=1)
        lat = mesh[inside] @ np.asarray(self.grid.strides, np.int64)
        states = lat if self.grid.is_box else np.asarray(self.grid.lattice_to_state)[lat].astype(np.int64)
        outside = (not bool(inside.all())) or bool((states < 0).any())
        states = states[states >= 0]
        return np.concatenate([np.array([-1], np.int64), states]) if outside else states

    def to_csr(self, index_dtype=None):
        """The explicit relation ``(post_indptr, post_indices)`` (pure NumPy reference; slow on large models).

        Returns
        -------
        indptr : (n_pairs + 1,) int64 array
        indices : int array
            ``index_dtype`` (default the model's successor dtype).
        """
        rows = [self.row_reference(p) for p in range(self.n_pairs)]
        indptr = np.zeros(self.n_pairs + 1, np.int64)
        indptr[1:] = np.cumsum([r.size for r in rows])
        dt = self.successors.dtype if index_dtype is None else index_dtype
        indices = np.concatenate(rows).astype(dt) if rows else np.empty(0, dt)
        return indptr, indices

    # -- fast (Numba) forms of the rows; equal to the NumPy definitions above (tests/test_boxes.py) -----------------
    def _kernel_args(self):
        g = self.grid
        empty = np.zeros(1, dtype=np.int64)
        s2l = empty if g.is_box else np.ascontiguousarray(g.state_to_lattice, dtype=np.int64)
        l2s = empty if g.is_box else np.ascontiguousarray(g.lattice_to_state, dtype=np.int64)
        return (
            self.successors,
            self.codes,
            self.shapes,
            np.ascontiguousarray(self.outside_pairs, dtype=np.int64),
            np.ascontiguousarray(self.outside_lo, dtype=np.int64).reshape(-1, g.dim),
            np.ascontiguousarray(self.outside_hi, dtype=np.int64).reshape(-1, g.dim),
            np.array(g.shape, dtype=np.int64),
            np.array(g.strides, dtype=np.int64),
            bool(g.is_box),
            s2l,
            l2s,
        )

    def row_counts(self, start: int = 0, stop=None) -> np.ndarray:
        """Lengths of the explicit rows of the pairs ``start .. stop`` (Numba; ``-1`` entries included).

        Parameters
        ----------
        start, stop : int
            Flat pair indices (default: all pairs).

        Returns
        -------
        int64 array
            ``np.diff(to_csr()[0])[start:stop]``.
        """
        from stochabs_nb._kernels import abstraction as _k

        a, b = self._pair_range(start, stop)
        out = np.empty(b - a, dtype=np.int64)
        _k.box_row_counts(a, b, *self._kernel_args(), out)
        return out

    def _pair_range(self, start, stop):
        P = self.n_pairs
        a = int(start)
        b = P if stop is None else int(stop)
        if not 0 <= a <= b <= P:
            raise InputError(f"pair range {a}..{b} is not within 0..{P}.")
        return a, b

    @property
    def n_transitions(self) -> int:
        """Entries of the explicit relation (``-1`` entries included), counted without building it."""
        from stochabs_nb._kernels import abstraction as _k

        return int(_k.box_row_counts(0, self.n_pairs, *self._kernel_args(), np.empty(0, np.int64)))

    def csr(self, index_dtype=None, *, start: int = 0, stop=None, memory_budget=None):
        """The explicit relation of the pairs ``start .. stop`` (Numba; equal to :meth:`to_csr`).

        Parameters
        ----------
        index_dtype : dtype, optional
            Of ``indices`` (default the successors' dtype).
        start, stop : int
            Flat pair range (default all pairs).
        memory_budget : int, optional
            Bytes the CSR may take (:func:`stochabs_nb.core.memory.check`, before it is allocated).

        Returns
        -------
        indptr : (stop - start + 1,) int64 array
            From 0.
        indices : int array
            The rows in the order of :meth:`to_csr`.

        Raises
        ------
        ValueError
            A CSR over the memory budget.
        """
        from stochabs_nb._kernels import abstraction as _k
        from stochabs_nb.core import memory as _mem

        a, b = self._pair_range(start, stop)
        dt = np.dtype(self.successors.dtype if index_dtype is None else index_dtype)
        _mem.check((b - a + 1) * 16.0, f"the row counts of {b - a} pairs", memory_budget)
        args = self._kernel_args()
        indptr = np.zeros(b - a + 1, dtype=np.int64)
        _k.box_row_counts(a, b, *args, indptr[1:])
        np.cumsum(indptr, out=indptr)
        nnz = int(indptr[-1])
        _mem.check(nnz * dt.itemsize, f"the explicit relation ({nnz} entries)", memory_budget)
        indices = np.empty(nnz, dtype=dt)
        _k.box_row_fill(a, b, *args, indptr, indices)
        return indptr, indices

    def row(self, p: int) -> np.ndarray:
        """The explicit row of pair ``p`` (Numba; equal to :meth:`row_reference`).

        Parameters
        ----------
        p : int
            Flat pair index ``s * n_inputs + j``.

        Returns
        -------
        int64 array
            ``-1`` first when the box meets the outside of ``[D]_eta``, then the states ascending.
        """
        p = int(p)
        return self.csr(np.int64, start=p, stop=p + 1)[1]
