"""Sets of the paper: boxes, finite unions of boxes and finite input sets.

The paper (Section `II.A`) works with *boxes* ``B = prod_i [c_i, d_i]`` with
``c_i < d_i``, their *span* ``min_i |d_i - c_i|`` and finite unions of boxes
(for the input set ``U`` and the domain ``D``).  All norms are the infinity norm
(NOTES E8).

Every constructor validates its input and raises :class:`ValueError` with a
message that says what is wrong and how to fix it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence, Union

import numpy as np

__all__ = ["Box", "BoxUnion", "FiniteSet", "as_set", "SetLike"]


def _as_vec(v, name: str) -> np.ndarray:
    a = np.atleast_1d(np.asarray(v, dtype=float))
    if a.ndim != 1:
        raise ValueError(f"{name} must be a 1-D sequence of numbers, got shape {a.shape}.")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}.")
    return a


@dataclass(frozen=True, eq=False)
class Box:
    """A box ``prod_i [lo_i, hi_i]`` with ``lo_i < hi_i`` (paper, Section `II.A`).

    Parameters
    ----------
    lo, hi : array_like
        Lower and upper corners (same length ``n``).  A scalar gives a 1-D box.
    """

    lo: np.ndarray
    hi: np.ndarray

    def __init__(self, lo, hi):
        lo = _as_vec(lo, "Box lower corner")
        hi = _as_vec(hi, "Box upper corner")
        if lo.shape != hi.shape:
            raise ValueError(
                f"Box corners have different lengths ({lo.size} and {hi.size}); give one bound per dimension."
            )
        bad = np.nonzero(~(lo < hi))[0]
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"Box is empty or inverted in dimension {i}: lo={lo[i]} >= hi={hi[i]}. "
                "Give lo < hi in every dimension (the paper's boxes have c_i < d_i)."
            )
        lo.setflags(write=False)
        hi.setflags(write=False)
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    # -- basic geometry -------------------------------------------------
    @property
    def dim(self) -> int:
        """Dimension ``n`` of the space."""
        return int(self.lo.size)

    @property
    def boxes(self) -> tuple["Box", ...]:
        """The box as a one-member tuple (the interface of :class:`BoxUnion`)."""
        return (self,)

    @property
    def span(self) -> float:
        """``span(B) = min_i |d_i - c_i|`` (Section `II.A`)."""
        return float(np.min(self.hi - self.lo))

    @property
    def widths(self) -> np.ndarray:
        """``hi - lo`` per dimension (of the bounding box, for a union)."""
        return self.hi - self.lo

    @property
    def center(self) -> np.ndarray:
        """Midpoint of the (bounding) box."""
        return 0.5 * (self.lo + self.hi)

    def vertices(self) -> np.ndarray:
        """All ``2**n`` vertices, shape ``(2**n, n)``.

        Returns
        -------
        ndarray
        """
        n = self.dim
        bits = ((np.arange(2**n)[:, None] >> np.arange(n)[None, :]) & 1).astype(bool)
        return np.where(bits, self.hi[None, :], self.lo[None, :])

    def bounding_box(self) -> "Box":
        """The box itself.

        Returns
        -------
        Box
        """
        return self

    def sup_norm(self) -> float:
        """``sup_{x in S} ||x||_inf``.

        Returns
        -------
        float
        """
        return float(np.max(np.maximum(np.abs(self.lo), np.abs(self.hi))))

    def sup_norm2(self) -> float:
        """``sup_{x in S} ||x||_2``.

        Returns
        -------
        float
        """
        return float(np.sqrt(np.sum(np.maximum(np.abs(self.lo), np.abs(self.hi)) ** 2)))

    def contains(self, x, tol: float = 0.0) -> np.ndarray:
        """Boolean membership of points ``x`` (shape ``(..., n)``), with tolerance ``tol``.

        Parameters
        ----------
        x : (..., n) array_like
        tol : float
            Points within ``tol`` (inf-norm) of the set count as members.

        Returns
        -------
        bool ndarray
            Shape ``(...)``.
        """
        x = np.asarray(x, dtype=float)
        return np.all((x >= self.lo - tol) & (x <= self.hi + tol), axis=-1)

    def distance(self, x) -> np.ndarray:
        """Point-to-set distance ``||x||_S = inf_{s in S} ||x - s||_inf``.

        Parameters
        ----------
        x : (..., n) array_like

        Returns
        -------
        ndarray
            Shape ``(...)``.
        """
        x = np.asarray(x, dtype=float)
        d = np.maximum(np.maximum(self.lo - x, x - self.hi), 0.0)
        return np.max(d, axis=-1)

    def inflate(self, r: float) -> "Box":
        """The r-inflation ``{x : ||x||_S <= r}`` (boxes again for the inf-norm; a negative r deflates).

        Parameters
        ----------
        r : float

        Returns
        -------
        same type as the set

        Raises
        ------
        ValueError
            A deflation that leaves an empty box.
        """
        lo, hi = self.lo - r, self.hi + r
        if np.any(lo >= hi):
            raise ValueError(f"Deflating {self} by {-r} leaves an empty set; use a smaller |r|.")
        return Box(lo, hi)

    def intersects(self, other: "Box") -> bool:
        """Whether the two boxes share a point.

        Parameters
        ----------
        other : Box

        Returns
        -------
        bool
        """
        return bool(np.all(self.lo <= other.hi) and np.all(other.lo <= self.hi))

    def is_subset(self, other: "SetLike", tol: float = 1e-12) -> bool:
        """Whether this box lies in ``other`` (up to ``tol``).

        Parameters
        ----------
        other : Box, BoxUnion or FiniteSet
        tol : float

        Returns
        -------
        bool
        """
        return as_set(other).contains_box(self, tol)

    def contains_box(self, b: "Box", tol: float = 1e-12) -> bool:
        """Whether the box ``b`` lies in the set (up to ``tol``).

        Parameters
        ----------
        b : Box
        tol : float

        Returns
        -------
        bool
        """
        return bool(np.all(b.lo >= self.lo - tol) and np.all(b.hi <= self.hi + tol))

    def sample(self, k: int, rng: np.random.Generator) -> np.ndarray:
        """``k`` points drawn uniformly from the set.

        Parameters
        ----------
        k : int
        rng : numpy.random.Generator

        Returns
        -------
        (k, n) ndarray
        """
        return rng.uniform(self.lo, self.hi, size=(k, self.dim))

    def to_list(self) -> list:
        """The set as nested lists of ``[lo_i, hi_i]`` pairs (JSON-friendly).

        Returns
        -------
        list
        """
        return [[float(a), float(b)] for a, b in zip(self.lo, self.hi)]

    def __repr__(self) -> str:
        return "Box(" + " x ".join(f"[{a:g}, {b:g}]" for a, b in zip(self.lo, self.hi)) + ")"

    def __eq__(self, other) -> bool:
        return isinstance(other, Box) and np.array_equal(self.lo, other.lo) and np.array_equal(self.hi, other.hi)

    def __hash__(self) -> int:
        return hash((self.lo.tobytes(), self.hi.tobytes()))


@dataclass(frozen=True, eq=False)
class BoxUnion:
    """A finite union of boxes of the same dimension (Section `II.A`).

    ``span`` is the minimum span of the members and ``[A]_eta`` the union of
    the members' grids.

    Parameters
    ----------
    boxes : sequence of Box
        The members (at least one; all of the same dimension).
    """

    boxes: tuple

    def __init__(self, boxes: Iterable[Box]):
        bs = tuple(b if isinstance(b, Box) else Box(*b) for b in boxes)
        if not bs:
            raise ValueError("BoxUnion needs at least one box.")
        dims = {b.dim for b in bs}
        if len(dims) != 1:
            raise ValueError(f"All boxes of a union must have the same dimension, got {sorted(dims)}.")
        object.__setattr__(self, "boxes", bs)

    @property
    def dim(self) -> int:
        """Dimension ``n`` of the space."""
        return self.boxes[0].dim

    @property
    def span(self) -> float:
        """``span`` of a union: the smallest span of its members."""
        return min(b.span for b in self.boxes)

    def bounding_box(self) -> Box:
        """The smallest box containing the set.

        Returns
        -------
        Box
        """
        return Box(np.min([b.lo for b in self.boxes], axis=0), np.max([b.hi for b in self.boxes], axis=0))

    @property
    def lo(self) -> np.ndarray:
        """Lower corner of the bounding box."""
        return self.bounding_box().lo

    @property
    def hi(self) -> np.ndarray:
        """Upper corner of the bounding box."""
        return self.bounding_box().hi

    @property
    def center(self) -> np.ndarray:
        """Midpoint of the (bounding) box."""
        return self.bounding_box().center

    @property
    def widths(self) -> np.ndarray:
        """``hi - lo`` per dimension (of the bounding box, for a union)."""
        return self.bounding_box().widths

    def vertices(self) -> np.ndarray:
        """All vertices of the set's boxes, shape ``(k, n)``.

        Returns
        -------
        ndarray
        """
        return np.unique(np.concatenate([b.vertices() for b in self.boxes]), axis=0)

    def sup_norm(self) -> float:
        """``sup_{x in S} ||x||_inf``.

        Returns
        -------
        float
        """
        return max(b.sup_norm() for b in self.boxes)

    def sup_norm2(self) -> float:
        """``sup_{x in S} ||x||_2``.

        Returns
        -------
        float
        """
        return max(b.sup_norm2() for b in self.boxes)

    def contains(self, x, tol: float = 0.0) -> np.ndarray:
        """Boolean membership of points ``x`` (shape ``(..., n)``), with tolerance ``tol``.

        Parameters
        ----------
        x : (..., n) array_like
        tol : float
            Points within ``tol`` (inf-norm) of the set count as members.

        Returns
        -------
        bool ndarray
            Shape ``(...)``.
        """
        return np.any([b.contains(x, tol) for b in self.boxes], axis=0)

    def distance(self, x) -> np.ndarray:
        """Point-to-set distance ``||x||_S = inf_{s in S} ||x - s||_inf``.

        Parameters
        ----------
        x : (..., n) array_like

        Returns
        -------
        ndarray
            Shape ``(...)``.
        """
        return np.min([b.distance(x) for b in self.boxes], axis=0)

    def inflate(self, r: float) -> "BoxUnion":
        """The r-inflation ``{x : ||x||_S <= r}`` (boxes again for the inf-norm; a negative r deflates).

        Parameters
        ----------
        r : float

        Returns
        -------
        same type as the set

        Raises
        ------
        ValueError
            A deflation that leaves an empty box.
        """
        return BoxUnion([b.inflate(r) for b in self.boxes])

    def contains_box(self, b: Box, tol: float = 1e-12) -> bool:
        # sufficient check: some member contains b, or all vertices & centre covered
        """Whether the box ``b`` lies in the union (up to ``tol``): some member contains it, or its vertices and
        centre are covered (a sufficient check).

        Parameters
        ----------
        b : Box
        tol : float

        Returns
        -------
        bool
        """
        if any(m.contains_box(b, tol) for m in self.boxes):
            return True
        pts = np.concatenate([b.vertices(), b.center[None, :]])
        return bool(np.all(self.contains(pts, tol)))

    def sample(self, k: int, rng: np.random.Generator) -> np.ndarray:
        """``k`` points drawn uniformly from the union (members chosen by volume; overlaps are counted twice).

        Parameters
        ----------
        k : int
        rng : numpy.random.Generator

        Returns
        -------
        (k, n) ndarray
        """
        vol = np.array([np.prod(b.widths) for b in self.boxes])
        idx = rng.choice(len(self.boxes), size=k, p=vol / vol.sum())
        out = np.empty((k, self.dim))
        for j, b in enumerate(self.boxes):
            sel = idx == j
            out[sel] = b.sample(int(sel.sum()), rng)
        return out

    def to_list(self) -> list:
        """The members as lists of ``[lo_i, hi_i]`` pairs.

        Returns
        -------
        list
        """
        return [b.to_list() for b in self.boxes]

    def __repr__(self) -> str:
        return "BoxUnion(" + " ∪ ".join(repr(b) for b in self.boxes) + ")"

    def __eq__(self, other) -> bool:
        return isinstance(other, BoxUnion) and self.boxes == other.boxes

    def __hash__(self) -> int:
        return hash(self.boxes)


@dataclass(frozen=True, eq=False)
class FiniteSet:
    """A finite input set ``U = {u_1, ..., u_k}`` (Remark `remark5`).

    With a finite input set the abstraction uses ``U_q = U`` and the
    bisimulation conditions are evaluated with ``mu = 0``.

    Parameters
    ----------
    points : (k, m) array_like
        The inputs (a 1-D array: ``k`` scalar inputs).
    """

    points: np.ndarray

    def __init__(self, points):
        p = np.asarray(points, dtype=float)
        if p.ndim == 1:
            p = p[:, None]
        if p.ndim != 2 or p.shape[0] == 0:
            raise ValueError("FiniteSet needs a non-empty (k, m) array of points.")
        if not np.all(np.isfinite(p)):
            raise ValueError("FiniteSet points must be finite.")
        p = np.unique(p, axis=0)
        p.setflags(write=False)
        object.__setattr__(self, "points", p)

    @property
    def dim(self) -> int:
        """Dimension ``n`` of the space."""
        return int(self.points.shape[1])

    @property
    def span(self) -> float:
        """0: a finite set has no grid."""
        return 0.0

    def bounding_box(self) -> Box:
        """The smallest box containing the points (degenerate axes widened by 1e-12).

        Returns
        -------
        Box
        """
        lo, hi = self.points.min(0), self.points.max(0)
        hi = np.where(hi > lo, hi, lo + 1e-12)
        return Box(lo, hi)

    def vertices(self) -> np.ndarray:
        """The points themselves, shape ``(k, m)``.

        Returns
        -------
        ndarray
        """
        return self.points

    def sup_norm(self) -> float:
        """``sup_{x in S} ||x||_inf``.

        Returns
        -------
        float
        """
        return float(np.max(np.abs(self.points)))

    def sup_norm2(self) -> float:
        """``sup_{x in S} ||x||_2``.

        Returns
        -------
        float
        """
        return float(np.max(np.linalg.norm(self.points, axis=1)))

    def contains(self, x, tol: float = 0.0) -> np.ndarray:
        """Boolean membership of points ``x`` (shape ``(..., n)``), with tolerance ``tol``.

        Parameters
        ----------
        x : (..., n) array_like
        tol : float
            Points within ``tol`` (inf-norm) of the set count as members.

        Returns
        -------
        bool ndarray
            Shape ``(...)``.
        """
        x = np.asarray(x, dtype=float)
        d = np.max(np.abs(x[..., None, :] - self.points), axis=-1)
        return np.any(d <= tol, axis=-1)

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def __repr__(self) -> str:
        return f"FiniteSet({len(self)} points in R^{self.dim})"


SetLike = Union[Box, BoxUnion, FiniteSet]


def as_set(obj, name: str = "set") -> SetLike:
    """Coerce ``obj`` to a :class:`Box`, :class:`BoxUnion` or :class:`FiniteSet`.

    Accepts a set object, ``(lo, hi)`` pairs, a list of ``[lo_i, hi_i]`` rows
    (one per dimension), or a list of boxes.

    Parameters
    ----------
    obj : Box, BoxUnion, FiniteSet, pair or sequence
        What to coerce.
    name : str
        Its name in error messages.

    Returns
    -------
    Box, BoxUnion or FiniteSet

    Raises
    ------
    ValueError
        If ``obj`` is none of the accepted forms.
    """
    if isinstance(obj, (Box, BoxUnion, FiniteSet)):
        return obj
    if isinstance(obj, Sequence) and obj and all(isinstance(b, Box) for b in obj):
        return obj[0] if len(obj) == 1 else BoxUnion(obj)
    arr = np.asarray(obj, dtype=float)
    if arr.ndim == 2 and arr.shape[1] == 2:
        return Box(arr[:, 0], arr[:, 1])
    if arr.ndim == 1 and arr.size == 2:
        return Box([arr[0]], [arr[1]])
    raise ValueError(
        f"Cannot read {name} from {obj!r}: give a Box, a BoxUnion, a FiniteSet, or a list of [lo, hi] rows "
        "(one row per dimension)."
    )
