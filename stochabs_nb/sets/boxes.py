"""Sets of the paper: boxes, finite unions of boxes and finite input sets.

The paper (Section `II.A`) works with *boxes* ``B = prod_i [c_i, d_i]`` with
``c_i < d_i``, their *span* ``min_i |d_i - c_i|`` and finite unions of boxes
(for the input set ``U`` and the domain ``D``).  All norms are the infinity norm
(errata E8).

Every constructor validates its input and raises :class:`ValueError` with a
message that says what is wrong and how to fix it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence, Union

import numpy as np

from stochabs_nb.core import memory as _memory
from stochabs_nb.core.coerce import InputError, integer, real, real_array

__all__ = ["Box", "BoxUnion", "FiniteSet", "as_set", "SetLike"]

#: above this many vertices :meth:`BoxUnion.contains_box` answers False rather than enumerating them
_CONTAINS_BOX_VERTICES = 1 << 16

#: largest magnitude of a box corner: beyond it ``hi - lo`` or ``lo + hi`` (the centre) can overflow
MAX_CORNER = 4.0e307


def _as_vec(v, name: str, hint: str = "") -> np.ndarray:
    if type(v) is np.ndarray and v.dtype == np.float64 and v.ndim == 1 and v.size:  # fast path, same checks
        if not np.isfinite(v).all():
            return real_array(name, v, hint=hint.strip())  # raises, naming the entry
        return v.copy()
    a = np.atleast_1d(real_array(name, v, hint=hint.strip()))
    if a.ndim != 1:
        raise InputError(f"{name} must be a 1-D sequence of numbers (one per dimension), got shape {a.shape}.{hint}")
    return a


def _points(x, n: int, name: str = "x") -> np.ndarray:
    """Points ``(..., n)`` for the membership/distance queries: a float array is used as is (no copy of a large
    path array); anything else goes through :func:`~stochabs_nb.core.coerce.real_array` (NaN/inf are allowed:
    they are simply not members)."""
    if isinstance(x, np.ndarray) and x.dtype.kind == "f":
        a = x
    else:
        a = real_array(name, x, finite=False, allow_empty=True)
    if a.ndim == 0 or a.shape[-1] != n:
        raise InputError(
            f"{name} must be points of shape (..., {n}) (the set lives in R^{n}), got an array of shape {a.shape}."
        )
    return a


def _tol(tol, name: str = "tol") -> float:
    return real(name, tol, hint="It is a tolerance in the inf-norm (a small number such as 1e-12).")


def _rng(rng) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise InputError(
            f"rng must be a numpy.random.Generator (np.random.default_rng(seed)), got {type(rng).__name__}."
        )
    return rng


def _norm2(v: np.ndarray) -> float:
    """``||v||_2``, as ``sqrt(sum v^2)`` while that is finite, else scaled (no overflow for corners up to 4e307)."""
    with np.errstate(over="ignore"):
        r = float(np.sqrt(np.sum(v**2)))
    if np.isfinite(r):
        return r
    m = float(np.max(np.abs(v)))
    return m * float(np.sqrt(np.sum((v / m) ** 2)))


def _sample_count(k, n: int) -> int:
    k = integer("k", k, low=0, hint="It is the number of points to draw.")
    _memory.check(float(k) * n * 8, f"k={k} sample points in R^{n}", suggestion="Draw fewer points (k).")
    return k


def _same_dim(other, n: int, name: str):
    o = as_set(other, name)
    if o.dim != n:
        raise InputError(f"{name} has dimension {o.dim}, this set has {n}; both must live in the same R^n.")
    return o


def _box_arg(b, n: int, name: str = "b") -> "Box":
    if not isinstance(b, Box):
        b = as_set(b, name)
        if not isinstance(b, Box):
            raise InputError(f"{name} must be a Box, got a {type(b).__name__}.")
    if b.dim != n:
        raise InputError(f"{name} has dimension {b.dim}, this set has {n}; both must live in the same R^n.")
    return b


def _vertex_bits(count: int, n: int, what: str, max_count) -> None:
    """Refuse an enumeration of ``count`` vertices in ``n`` dimensions before allocating it."""
    if max_count is not None:
        cap = integer("max_count", max_count, low=0)
        if count > cap:
            raise InputError(
                f"{what} has {count} vertices (2^{n} per box), more than max_count={cap}: refused before "
                "enumerating them. Work with fewer dimensions, or check n_vertices first and use another method."
            )
    _memory.check(
        float(count) * n * 8 * 3,
        f"the {count} vertices of {what} (2^{n} per box)",
        suggestion="Check n_vertices before enumerating vertices of a high-dimensional box.",
    )


@dataclass(frozen=True, eq=False)
class Box:
    """A box ``prod_i [lo_i, hi_i]`` with ``lo_i < hi_i`` (paper, Section `II.A`).

    Parameters
    ----------
    lo, hi : array_like
        Lower and upper corners (same length ``n``).  A scalar gives a 1-D box.

    Raises
    ------
    InputError
        If ``lo`` or ``hi`` is neither a finite real number nor a non-empty 1-D sequence of them, their lengths
        differ, a corner exceeds :data:`MAX_CORNER` in magnitude, or ``lo_i >= hi_i`` in some dimension (an empty
        or flat box).

    References
    ----------
    Section 2.1 (``II.A``): the paper's boxes ``prod_i [c_i, d_i]`` with ``c_i < d_i``, their span
    ``min_i |d_i - c_i|`` and the infinity norm of the whole paper (errata E8 (docs/errata.md)).
    """

    lo: np.ndarray
    hi: np.ndarray

    def __init__(self, lo, hi):
        hint = " A box needs n >= 1 dimensions: give one lower and one upper bound per dimension."
        lo = _as_vec(lo, "Box lower corner lo", hint)
        hi = _as_vec(hi, "Box upper corner hi", hint)
        if lo.shape != hi.shape:
            raise InputError(
                f"Box corners lo and hi have different lengths ({lo.size} and {hi.size}); give one bound per dimension."
            )
        if max(-lo.min(), lo.max(), -hi.min(), hi.max()) > MAX_CORNER:
            big = np.nonzero((np.abs(lo) > MAX_CORNER) | (np.abs(hi) > MAX_CORNER))[0]
            i = int(big[0])
            raise InputError(
                f"Box corner lo={lo[i]:g} / hi={hi[i]:g} in dimension {i} is too large for floating point (|lo|, |hi| "
                f"must be at most {MAX_CORNER:g}, so that widths hi - lo and centres stay finite); rescale the state."
            )
        if not (lo < hi).all():
            i = int(np.nonzero(~(lo < hi))[0][0])
            raise InputError(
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

    @property
    def n_vertices(self) -> int:
        """``2**n``, the number of vertices (a Python int: count it before calling :meth:`vertices`)."""
        return 1 << self.dim

    def vertices(self, max_count=None) -> np.ndarray:
        """All ``2**n`` vertices, shape ``(2**n, n)``.

        Parameters
        ----------
        max_count : int, optional
            Refuse (ValueError, before enumerating) when there are more than this many vertices.  Without it the
            enumeration is still refused when it does not fit the memory budget
            (:func:`stochabs_nb.core.memory.budget`).

        Returns
        -------
        ndarray

        Raises
        ------
        ValueError
            More than ``max_count`` vertices, or more than fit in memory (check :attr:`n_vertices` first).
        """
        n = self.dim
        _vertex_bits(self.n_vertices, n, f"a box in R^{n}", max_count)
        idx = np.arange(self.n_vertices)
        out = np.empty((idx.size, n))
        for j in range(n):  # column by column: the same values as np.where over the full bit matrix
            out[:, j] = np.where((idx >> j) & 1, self.hi[j], self.lo[j])
        return out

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
        return _norm2(np.maximum(np.abs(self.lo), np.abs(self.hi)))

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
        return self._contains(_points(x, self.dim), _tol(tol))

    def _contains(self, x: np.ndarray, tol: float) -> np.ndarray:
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
        return self._distance(_points(x, self.dim))

    def _distance(self, x: np.ndarray) -> np.ndarray:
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
        r = real("r", r, hint="It is the inflation radius (negative: a deflation).")
        lo, hi = self.lo - r, self.hi + r
        if np.any(lo >= hi):
            raise InputError(f"Deflating {self} by r={-r:g} leaves an empty set; use a smaller |r|.")
        try:
            return Box(lo, hi)
        except InputError as exc:
            raise InputError(f"Inflating by r={r:g}: {exc} Use a smaller r.") from None

    def intersects(self, other: "Box") -> bool:
        """Whether the two boxes share a point.

        Parameters
        ----------
        other : Box

        Returns
        -------
        bool
        """
        other = _same_dim(other, self.dim, "other")
        if not isinstance(other, Box):
            return any(self.intersects(b) for b in getattr(other, "boxes", (other.bounding_box(),)))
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
        return _same_dim(other, self.dim, "other").contains_box(self, tol)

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
        b, tol = _box_arg(b, self.dim), _tol(tol)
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
        k = _sample_count(k, self.dim)
        return _rng(rng).uniform(self.lo, self.hi, size=(k, self.dim))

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

    Raises
    ------
    InputError
        If ``boxes`` is not a sequence, is empty, holds something that is neither a :class:`Box` nor a ``(lo, hi)``
        pair (or a pair that is no valid box), or holds boxes of different dimensions.

    References
    ----------
    Section 2.1 (``II.A``): finite unions of boxes ``A = U_j A_j`` with ``span(A) = min_j span(A_j)`` and
    ``[A]_eta = U_j [A_j]_eta``; the toolkit describes the input set ``U`` and the domain ``D`` with them.
    """

    boxes: tuple

    def __init__(self, boxes: Iterable[Box]):
        hint = " Give a list of Box objects (or of (lo, hi) pairs), e.g. BoxUnion([Box([0], [1]), Box([2], [3])])."
        if isinstance(boxes, (Box, BoxUnion)):
            boxes = boxes.boxes
        if boxes is None or isinstance(boxes, (str, bytes, dict, FiniteSet)) or not isinstance(boxes, Iterable):
            raise InputError(f"boxes must be a sequence of boxes, got {_describe(boxes)}.{hint}")
        if isinstance(boxes, np.ndarray) and boxes.ndim == 0:
            raise InputError(f"boxes must be a sequence of boxes, got {_describe(boxes)}.{hint}")
        bs = []
        for i, b in enumerate(boxes):
            if isinstance(b, Box):
                bs.append(b)
            elif isinstance(b, BoxUnion):
                bs.extend(b.boxes)
            elif not _is_pair(b):
                raise InputError(f"boxes[{i}] must be a Box or a (lo, hi) pair, got {_describe(b)}.{hint}")
            else:
                try:
                    bs.append(Box(b[0], b[1]))
                except InputError as exc:
                    raise InputError(f"boxes[{i}]: {exc}") from None
        bs = tuple(bs)
        if not bs:
            raise InputError(f"BoxUnion needs at least one box (boxes is empty).{hint}")
        dims = {b.dim for b in bs}
        if len(dims) != 1:
            raise InputError(f"All boxes of a union must have the same dimension, got {sorted(dims)}.")
        object.__setattr__(self, "boxes", bs)
        lo = np.min([b.lo for b in bs], axis=0)
        hi = np.max([b.hi for b in bs], axis=0)
        object.__setattr__(self, "_bbox", Box(lo, hi))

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
        return self._bbox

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

    @property
    def n_vertices(self) -> int:
        """``len(boxes) * 2**n``: the vertices :meth:`vertices` enumerates before removing duplicates (a Python
        int: count it before enumerating)."""
        return len(self.boxes) << self.dim

    def vertices(self, max_count=None) -> np.ndarray:
        """All vertices of the set's boxes, shape ``(k, n)``.

        Parameters
        ----------
        max_count : int, optional
            Refuse (before enumerating) when :attr:`n_vertices` exceeds it; the memory budget is checked anyway.

        Returns
        -------
        ndarray

        Raises
        ------
        ValueError
            Too many vertices (see :attr:`n_vertices`).
        """
        _vertex_bits(self.n_vertices, self.dim, f"a union of {len(self.boxes)} boxes in R^{self.dim}", max_count)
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
        x, tol = _points(x, self.dim), _tol(tol)
        out = self.boxes[0]._contains(x, tol)
        for b in self.boxes[1:]:  # accumulated: memory of one mask, not one per member
            out |= b._contains(x, tol)
        return out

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
        x = _points(x, self.dim)
        out = self.boxes[0]._distance(x)
        for b in self.boxes[1:]:
            out = np.minimum(out, b._distance(x))
        return out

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
        b, tol = _box_arg(b, self.dim), _tol(tol)
        if any(m.contains_box(b, tol) for m in self.boxes):
            return True
        if b.n_vertices > _CONTAINS_BOX_VERTICES:  # the check is only sufficient: "not shown" is the safe answer
            return False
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
        k, rng = _sample_count(k, self.dim), _rng(rng)
        with np.errstate(over="ignore", under="ignore", invalid="ignore"):
            vol = np.array([np.prod(b.widths) for b in self.boxes])
            p = vol / vol.sum()
        if not np.all(np.isfinite(p)):  # volumes beyond the float range: normalise in log space
            lv = np.array([np.sum(np.log(b.widths)) for b in self.boxes])
            p = np.exp(lv - lv.max())
            p = p / p.sum()
        idx = rng.choice(len(self.boxes), size=k, p=p)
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
    """A finite input set ``U = {u_1, ..., u_k}`` (Remark 5.6 (`remark5`)).

    With a finite input set the abstraction uses ``U_q = U`` and the
    bisimulation conditions are evaluated with ``mu = 0``.

    Parameters
    ----------
    points : (k, m) array_like
        The inputs (a 1-D array: ``k`` scalar inputs).

    Raises
    ------
    InputError
        If ``points`` is not a non-empty ``(k, m)`` (or 1-D) array of finite real numbers, or a point exceeds
        :data:`MAX_CORNER` in magnitude.

    References
    ----------
    Remark 5.6 (``remark5``): with a finite input set, Theorem 5.1 (``main_theorem``) and Theorem 5.3
    (``main_theorem2``) (and their corollaries) hold with ``U_q = U`` and ``mu = 0``.
    """

    points: np.ndarray

    def __init__(self, points):
        hint = " A FiniteSet needs a non-empty (k, m) array of points (a 1-D array: k scalar inputs)."
        p = real_array("FiniteSet points", points, allow_empty=True, hint=hint)
        if p.ndim == 1:
            p = p[:, None]
        if p.ndim != 2 or p.shape[0] == 0:
            raise InputError(f"FiniteSet points must be a non-empty (k, m) array, got shape {p.shape}.{hint}")
        if np.any(np.abs(p) > MAX_CORNER):
            raise InputError(f"FiniteSet points must have magnitudes at most {MAX_CORNER:g}; rescale the inputs.")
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

    @property
    def n_vertices(self) -> int:
        """The number of points."""
        return len(self)

    def vertices(self, max_count=None) -> np.ndarray:
        """The points themselves, shape ``(k, m)``.

        Parameters
        ----------
        max_count : int, optional
            Refuse more points than this.

        Returns
        -------
        ndarray

        Raises
        ------
        ValueError
            More than ``max_count`` points.
        """
        if max_count is not None and len(self) > integer("max_count", max_count, low=0):
            raise InputError(f"The finite set has {len(self)} points, more than max_count={max_count}.")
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
        with np.errstate(over="ignore"):
            r = float(np.max(np.linalg.norm(self.points, axis=1)))
        return r if np.isfinite(r) else max(_norm2(p) for p in self.points)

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
        x, tol = _points(x, self.dim), _tol(tol)
        if self.dim == 0:  # R^0 has one point, and the set holds it
            return np.ones(x.shape[:-1], dtype=bool)
        flat = x.reshape(-1, self.dim)
        out = np.empty(flat.shape[0], dtype=bool)
        step = max(1, (1 << 22) // (len(self) * self.dim))  # chunks of about 32 MiB of differences
        for a in range(0, flat.shape[0], step):
            d = np.max(np.abs(flat[a : a + step, None, :] - self.points), axis=-1)
            out[a : a + step] = np.any(d <= tol, axis=-1)
        return out.reshape(x.shape[:-1])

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
    InputError
        If ``obj`` is none of the accepted forms, or its corners make no valid box (``lo >= hi``, not finite, ...).

    References
    ----------
    Section 2.1 (``II.A``): the boxes and finite unions of boxes the paper's sets ``U`` and ``D`` are made of, and
    the finite input sets of Remark 5.6 (``remark5``); the accepted spellings are a design choice of the toolkit.
    """
    if isinstance(obj, (Box, BoxUnion, FiniteSet)):
        return obj
    if not isinstance(name, str):
        name = str(name)
    forms = "give a Box, a BoxUnion, a FiniteSet, or a list of [lo, hi] rows (one row per dimension)."
    if isinstance(obj, Sequence) and obj and all(isinstance(b, (Box, BoxUnion)) for b in obj):
        if len(obj) == 1:
            return obj[0]
        try:
            return BoxUnion(obj)
        except InputError as exc:
            raise InputError(f"{name}: {exc}") from None
    arr = real_array(name, obj, allow_empty=True, hint=f"Cannot read {name}: {forms}")
    try:
        if arr.ndim == 2 and arr.shape[1] == 2 and arr.shape[0] >= 1:
            return Box(arr[:, 0], arr[:, 1])
        if arr.ndim == 1 and arr.size == 2:
            return Box([arr[0]], [arr[1]])
    except InputError as exc:
        raise InputError(f"{name}: {exc}") from None
    raise InputError(f"Cannot read {name} from {_describe(obj)} (shape {arr.shape}): {forms}")


def _is_pair(b) -> bool:
    if isinstance(b, (str, bytes, dict)) or not hasattr(b, "__getitem__"):
        return False
    try:
        return len(b) == 2
    except TypeError:  # a 0-d array
        return False


def _describe(obj) -> str:
    r = repr(obj)
    if len(r) > 80:
        r = r[:77] + "..."
    return f"{r} (type {type(obj).__name__})"
