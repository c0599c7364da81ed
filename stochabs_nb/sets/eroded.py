"""The erosion ``A^{-r}`` of a box or a finite union of boxes (inf-norm), computed exactly on the faces' lattice.

An atom under an odd number of negations is eroded in the inflated formula ``phi^r``
(:mod:`stochabs_nb.guarantees`), and a synthesis robustness margin erodes the target
(:mod:`stochabs_nb.synthesis`); both use :class:`ErodedSet`.  Layer 1 (sets): imports only
:mod:`stochabs_nb.sets.boxes`.
"""

from __future__ import annotations

import math

import numpy as np

from stochabs_nb.core.coerce import InputError, real
from stochabs_nb.sets.boxes import Box, _points, _tol, as_set

#: most lattice cells an erosion enumerates (refused beyond, before allocating)
MAX_CELLS = 2_000_000

__all__ = ["ErodedSet"]


class ErodedSet:
    """The erosion ``A^{-r} = {x : x + [-r, r]^n is inside A}`` of a box or a finite union of boxes (inf-norm).

    An atom under an odd number of negations is *eroded* in the inflated formula ``phi^r``: a concrete
    state ``x`` satisfies the literal ``!A`` of ``phi^r`` iff ``x`` is not in ``A^{-r}``, i.e. iff ``x``
    is within ``r`` of the complement of ``A`` (see docs/sound_guarantees.md).

    The erosion is computed exactly on the lattice of the boxes' faces: the complement of ``A`` is a
    finite union of (possibly unbounded) lattice cells ``C_j`` and ``A^{-r} = R^n \\ U_j C_j^r``, with
    ``C_j^r`` the closed ``r``-neighbourhood of the closed cell.  The union of the eroded member boxes,
    ``U_i B_i^{-r}``, is only a subset (two boxes that touch erode to less than their union does);
    :attr:`member_erosion` gives it for comparison.

    Parameters
    ----------
    region : Box or BoxUnion
        The set ``A``.
    r : float
        Erosion radius (``>= 0``).

    Raises
    ------
    InputError
        If ``r`` is negative or not a finite real number, ``region`` is not a box or a union of boxes, or the
        lattice of the boxes' faces has more than :data:`MAX_CELLS` cells (refused before enumerating them).

    References
    ----------
    Not from the paper: the paper's case studies (Section 6, after Liu et al.) inflate every atom of an LTL
    formula by ``r``; the toolkit's sound reading of ``phi^r`` erodes the atoms under a negation instead
    (docs/sound_guarantees.md), so that the closeness event ``sup_k ||xi(k tau) - X(k)|| <= r`` bounded by
    Theorem 5.8 (``lemma5``) and Theorem 5.10 (``lemma6``) implies ``phi^r``.  The exact erosion on the lattice
    of the faces is the toolkit's own method.
    """

    def __init__(self, region, r: float):
        reg = as_set(region, "region")
        if not hasattr(reg, "boxes"):
            raise InputError(f"region: only boxes and unions of boxes can be eroded, got {type(reg).__name__}.")
        r = real(
            "r",
            r,
            nonnegative=True,
            hint="r is the erosion radius: the erosion radius must be a finite non-negative number.",
        )
        self.region, self.r = reg, r
        self.dim = int(reg.dim)
        lo = np.array([b.lo for b in reg.boxes])
        hi = np.array([b.hi for b in reg.boxes])
        n = self.dim
        # lattice cells of the complement: per dimension the breakpoints of all boxes, plus -inf/+inf
        cuts = [np.unique(np.concatenate([lo[:, i], hi[:, i]])) for i in range(n)]
        edges = [np.concatenate([[-np.inf], c, [np.inf]]) for c in cuts]
        shape = tuple(len(e) - 1 for e in edges)
        n_cells = math.prod(shape)
        if n_cells > MAX_CELLS:
            raise InputError(
                f"The erosion lattice of {len(reg.boxes)} boxes in {n} dimensions has {n_cells} cells; "
                "give the region with fewer boxes."
            )
        idx = np.indices(shape).reshape(n, -1).T
        clo = np.stack([edges[i][idx[:, i]] for i in range(n)], axis=1)
        chi = np.stack([edges[i][idx[:, i] + 1] for i in range(n)], axis=1)
        mid = np.where(
            np.isfinite(clo) & np.isfinite(chi), 0.5 * (clo + chi), np.where(np.isfinite(clo), clo + 1.0, chi - 1.0)
        )
        inside = reg.contains(mid, 0.0)
        self._clo, self._chi = clo[~inside], chi[~inside]

    def complement_distance(self, x) -> np.ndarray:
        """``dist_inf(x, closure of the complement of A)`` for points ``x`` (shape ``(..., n)``).

        Parameters
        ----------
        x : (..., n) array_like

        Returns
        -------
        ndarray
            Shape ``(...)``; ``inf`` where ``A`` is all of ``R^n``.
        """
        x = _points(x, self.dim)
        flat = x.reshape(-1, self.dim)
        out = np.empty(flat.shape[0])
        step = max(1, 2_000_000 // max(1, len(self._clo)))
        for s in range(0, flat.shape[0], step):
            p = flat[s : s + step, None, :]
            d = np.maximum(np.maximum(self._clo[None] - p, p - self._chi[None]), 0.0).max(axis=-1)
            out[s : s + step] = d.min(axis=1) if d.shape[1] else np.inf
        return out.reshape(x.shape[:-1])

    def contains(self, x, tol: float = 0.0) -> np.ndarray:
        """Membership of ``x`` in ``A^{-(r - tol)}``: the cube ``x + [-(r - tol), r - tol]^n`` lies in ``A``'s interior.

        A positive ``tol`` enlarges the set as for :meth:`Box.contains`; the formula evaluation passes a
        negative one, so that rounding can only make the literal ``!A`` easier to satisfy (a weaker claim).

        Parameters
        ----------
        x : (..., n) array_like
        tol : float
            Tolerance (positive: a larger set).

        Returns
        -------
        bool ndarray
            Shape ``(...)``.
        """
        return self.complement_distance(x) > self.r - _tol(tol)

    @property
    def is_empty(self) -> bool:
        """Whether ``A^{-r}`` is empty (then the literal ``!A`` of ``phi^r`` holds everywhere)."""
        return not self.boxes

    @property
    def boxes(self) -> tuple:
        """The closure of ``A^{-r}`` as lattice boxes (faces at the original faces ``+- r``); ``()`` when empty."""
        if not hasattr(self, "_boxes"):
            reg, r, n = self.region, self.r, self.dim
            cuts = [
                np.unique(
                    np.concatenate(
                        [
                            [b.lo[i] + s * r for b in reg.boxes for s in (-1, 1)],
                            [b.hi[i] + s * r for b in reg.boxes for s in (-1, 1)],
                        ]
                    )
                )
                for i in range(n)
            ]
            shape = tuple(len(c) - 1 for c in cuts)
            if math.prod(shape) > MAX_CELLS:
                raise InputError(
                    f"The erosion of region ({len(reg.boxes)} boxes in {n} dimensions) by r={r:g} has "
                    f"{math.prod(shape)} lattice cells to test; give the region with fewer boxes."
                )
            idx = np.indices(shape).reshape(n, -1).T
            clo = np.stack([cuts[i][idx[:, i]] for i in range(n)], axis=1)
            chi = np.stack([cuts[i][idx[:, i] + 1] for i in range(n)], axis=1)
            keep = self.complement_distance(0.5 * (clo + chi)) > r
            self._boxes = tuple(Box(a, b) for a, b in zip(clo[keep], chi[keep]))
        return self._boxes

    def member_erosion(self) -> tuple:
        """``U_i B_i^{-r}`` over the member boxes ``B_i`` (a subset of :attr:`boxes`' union), as boxes.

        Returns
        -------
        tuple of Box
        """
        out = []
        for b in self.region.boxes:
            lo, hi = b.lo + self.r, b.hi - self.r
            if np.all(lo < hi):
                out.append(Box(lo, hi))
        return tuple(out)

    def __repr__(self) -> str:
        return f"ErodedSet({self.region!r}, r={self.r:g})"
