"""The symbolic model ``S_q(Sigma)`` as an object: :class:`SymbolicModel`, its persistence and its checks on load.

Save format (layout version 3)
------------------------------
The format of :mod:`stochabs_nb.io` (atomic, SHA-256 checksummed) with kind ``"SymbolicModel"``.  Arrays:
``domain_boxes`` (float64 (M, 2, n): ``[lo, hi]`` per box), ``inputs`` (float64 (k, m)), ``successors``
(int32/int64 (N, k), values in ``[-1, N)``); for ``"all"`` the successor boxes (:mod:`stochabs_nb.abstraction.boxes`)
``box_codes``
(uint8/uint16/uint32 (N, k), below ``len(box_shapes)`` where the successor is a state), ``box_shapes`` (int16
(C, 2, n), ``lo_off <= 0 <= hi_off``, at most :data:`MAX_BOX_OFFSET` in size), ``box_outside_pairs`` (int64,
strictly increasing, pairs whose successor is ``-1``), ``box_outside_lo`` / ``box_outside_hi`` (int64 (m, n),
``lo <= hi`` within :data:`MAX_BOX_OFFSET` of the lattice), and/or the explicit relation ``post_indptr`` (int64
(N k + 1,), non-decreasing from 0 to ``len(post_indices)``) and ``post_indices`` (int32/int64, values in
``[-1, N)``).  Layout 2 (the explicit relation only) and layout 1 are still read.  Metadata:
``layout_version`` (3), ``toolkit_version`` (``stochabs_nb.__version__``), ``system_fingerprint``,
``grid_fingerprint``, ``domain_kind`` ("Box" | "BoxUnion"), ``eta``, ``tau``, ``mu`` (null for None),
``successors_mode``, ``max_integration_error``, ``integration_error_rigorous``, ``build_time_s``, ``memory_bytes``.
:meth:`SymbolicModel.load` checks all of these (dtypes, shapes, index ranges, the lattice extent in exact integers,
every successor among the related ones of its pair) before it builds the model; the file's SHA-256 is unkeyed and no
security boundary, so this content validation is what keeps a crafted file from making a kernel index out of
bounds.  It still reads the layout-1 files of earlier versions (the same entries as 0-d arrays next to a ``format`` tag
"stochabs_nb.SymbolicModel" and a SHA-256 ``checksum`` over name, dtype, shape and bytes of every entry).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any, Mapping, Optional

import numpy as np

from stochabs_nb._version import __version__
from stochabs_nb.abstraction._store import _META_KEYS, _hash_array
from stochabs_nb.abstraction.boxes import SuccessorBoxes
from stochabs_nb.core import coerce as _coerce
from stochabs_nb.core.display import compact_repr, html_table
from stochabs_nb.io import as_path, load_npz, save_npz
from stochabs_nb.sets.boxes import Box, BoxUnion, as_set
from stochabs_nb.sets.grid import Grid

__all__ = ["SymbolicModel", "LAYOUT_VERSION", "SUCCESSOR_MODES", "MAX_BOX_OFFSET"]

#: layout 3: successor boxes for ``"all"`` (layout-2 files, the explicit relation only, and layout 1 are still read)
LAYOUT_VERSION = 3
#: the layouts :meth:`SymbolicModel.load` reads
READ_LAYOUTS = (1, 2, 3)
#: largest offset of a stored box from its nearest point, or beyond the lattice (a radius of ``eta`` gives 1)
MAX_BOX_OFFSET = 64
#: the values of ``successors``: the nearest lattice point, or every lattice point within the radius (CSR)
SUCCESSOR_MODES = ("nearest", "all")
_MODES = SUCCESSOR_MODES
_FORMAT = "stochabs_nb.SymbolicModel"  # the format tag of layout-1 files
_KIND = "SymbolicModel"


@dataclass(frozen=True, eq=False)
class SymbolicModel:
    """The finite symbolic model ``S_q(Sigma)`` of Equation (5.1) (``T2``) (built by :func:`abstract`).

    Attributes
    ----------
    grid : Grid
        ``[D]_eta`` (state ``s`` has coordinates ``grid.points([s])``).
    inputs : (k, m) float array
        ``U_q`` (``[U]_mu`` or the finite ``U``, Remark 5.6 (``remark5``)); input ``j`` is ``inputs[j]``.
    tau, eta : float
        Sampling time and state quantisation.
    mu : float or None
        Input quantisation (0 for a finite input set, None for explicit inputs).
    system_fingerprint : str
        ``system.fingerprint()`` of the system it abstracts.
    successors_mode : {"nearest", "all"}
    successors : (n_states, n_inputs) int32/int64 array
        Nearest grid state of ``xi_bar_{x,u}(tau)``; ``-1`` = out-of-domain sink (losing).
    post_indptr, post_indices : arrays or None
        ``"all"`` mode with ``relation="csr"`` / ``"both"`` (or after :meth:`with_csr`): CSR over the pair index
        ``s * n_inputs + j``; row = every state within ``eta`` (inf-norm, plus the per-trajectory integration
        error) of ``xi_bar(tau)``, with ``-1`` first when the ball meets the outside of ``[R^n]_eta cap D``.
    max_integration_error : float
        Largest error ``||xi_bar(tau) - computed||_inf`` over the pairs whose successor it can
        affect: a rigorous bound when ``integration_error_rigorous`` (see the module docstring and
        docs/integration_error.md), else an estimate.
    build_time_s : float
    memory_bytes : int
        Bytes held by the arrays of the model.
    integration_error_rigorous : bool
        ``max_integration_error`` is a proved bound (True) or an estimate (False: a drift the
        interval arithmetic does not follow, or a file written before the bound existed).
    flow, flow_error : arrays or None
        ``abstract(..., keep_flow=True)`` (nonlinear): computed ``xi_bar(tau)`` of every pair
        ``s * n_inputs + j`` and its error bound (NaN / 0 for a pair sent to the sink); not saved.
    build_stats : mapping
        Read-only diagnostics of the build (not saved; empty for a loaded model).  Nonlinear:
        ``fixed_steps`` (0: adaptive kernel only), ``fallback`` (pairs recomputed by the adaptive
        kernel), ``pairs``, ``max_steps``, ``left_region``, ``rigorous``, ``setup_s``, ``note`` and,
        with a rigorous bound, ``contraction``, ``norm``, ``hmax``, ``region``.  Linear: ``pairs``,
        ``rigorous``.
    boxes : SuccessorBoxes or None
        ``"all"`` mode (the default ``relation="boxes"``): the same relation as one box per pair
        (:class:`~stochabs_nb.abstraction.boxes.SuccessorBoxes`; ``boxes.to_csr()`` are its rows).

    References
    ----------
    Equation (5.1) (``T2``): the finite system ``S_q(Sigma) = (X_q, X_q0, U_q, ->_q, Y_q, H_q)`` of Section 5
    (``existence``), a system in the sense of Definition 4.1 (``system``), with ``X_q = X_q0 = [R^n]_eta``
    restricted to ``[D]_eta`` (``grid``), ``U_q = [U]_mu`` or, for a finite ``U``, ``U`` itself (Remark 5.6
    (``remark5``), stored as ``mu = 0``), and ``->_q`` held as ``successors`` (one related successor per pair)
    or, for ``"all"``, the whole relation (``boxes`` / ``post_indptr``, ``post_indices``).  The output map
    ``H_q`` (the inclusion of grid points) is implicit.  Not from the paper: the sink ``-1`` for a successor
    outside ``[D]_eta`` (the paper's ``[R^n]_eta`` has no boundary), ``max_integration_error`` (the paper takes
    ``xi_bar(tau)`` as exact; docs/integration_error.md) and the checked file format of :meth:`save` /
    :meth:`load`.
    """

    grid: Grid
    inputs: np.ndarray
    tau: float
    eta: float
    mu: Optional[float]
    system_fingerprint: str
    successors_mode: str
    successors: np.ndarray
    post_indptr: Optional[np.ndarray]
    post_indices: Optional[np.ndarray]
    max_integration_error: float
    build_time_s: float
    memory_bytes: int
    integration_error_rigorous: bool = False
    flow: Optional[np.ndarray] = None
    flow_error: Optional[np.ndarray] = None
    build_stats: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    boxes: Optional[SuccessorBoxes] = None

    @property
    def n_states(self) -> int:
        """Number of abstract states ``|[D]_eta|``."""
        return int(self.grid.n_states)

    @property
    def n_inputs(self) -> int:
        """Number of abstract inputs ``|U_q|``."""
        return int(self.inputs.shape[0])

    @property
    def n_transitions(self) -> int:
        """Entries of the explicit relation (``-1`` entries included), counted without materialising it.

        ``n_states * n_inputs`` for ``"nearest"``, ``len(post_indices)`` for a CSR, the box count otherwise.
        """
        if self.successors_mode == "nearest":
            return int(self.successors.size)
        if self.post_indices is not None:
            return int(self.post_indices.size)
        return self.boxes.n_transitions

    def post(self, state, input_index) -> np.ndarray:
        """The successors of the pair ``(state, input_index)``: one row of the relation.

        Parameters
        ----------
        state : int
            A state ``0 <= state < n_states``.
        input_index : int
            An input ``0 <= input_index < n_inputs``.

        Returns
        -------
        int64 array
            ``"nearest"``: ``[successors[state, input_index]]``; ``"all"``: the row (``-1`` first when it meets the
            outside of ``[D]_eta``, then the states ascending).

        Raises
        ------
        ValueError
            A state or input out of range (an :class:`~stochabs_nb.core.coerce.InputError`).
        """
        s = _coerce.integer("state", state, low=0, high=self.n_states - 1, hint="It is a state index.")
        j = _coerce.integer("input_index", input_index, low=0, high=self.n_inputs - 1, hint="It is an input index.")
        if self.successors_mode == "nearest":
            return np.array([int(self.successors[s, j])], dtype=np.int64)
        p = s * self.n_inputs + j
        if self.post_indptr is not None:
            return np.asarray(self.post_indices[int(self.post_indptr[p]) : int(self.post_indptr[p + 1])], np.int64)
        return self.boxes.row(p)

    def with_csr(self, memory_budget=None) -> "SymbolicModel":
        """This model with the explicit relation ``post_indptr`` / ``post_indices`` (from its boxes, Numba).

        Parameters
        ----------
        memory_budget : int, optional
            Bytes the CSR may take (checked before it is allocated).

        Returns
        -------
        SymbolicModel
            ``self`` when it has the CSR already, else a copy with it (and its boxes).

        Raises
        ------
        ValueError
            A ``"nearest"`` model (no relation beyond ``successors``) or a CSR over the memory budget.
        """
        if self.successors_mode != "all":
            raise _coerce.InputError("with_csr: a successors='nearest' model has no relation beyond its successors.")
        if self.post_indptr is not None:
            return self
        indptr, indices = self.boxes.csr(self.grid.index_dtype, memory_budget=memory_budget)
        indptr.setflags(write=False)
        indices.setflags(write=False)
        mem = int(self.memory_bytes) + indptr.nbytes + indices.nbytes
        return replace(self, post_indptr=indptr, post_indices=indices, memory_bytes=mem)

    def _rows(self):
        rel = "—"
        if self.successors_mode == "all":
            rel = " + ".join(([] if self.boxes is None else ["boxes"]) + ([] if self.post_indptr is None else ["CSR"]))
        return [
            ("states", self.n_states),
            ("inputs", self.n_inputs),
            ("tau", self.tau),
            ("eta", self.eta),
            ("mu", self.mu),
            ("successors", self.successors_mode),
            ("relation", rel),
            ("max integration error", self.max_integration_error),
            ("error bound rigorous", bool(self.integration_error_rigorous)),
            ("memory", f"{self.memory_bytes / 2**20:.1f} MiB"),
            ("build time", f"{self.build_time_s:.3g} s"),
        ]

    def _repr_html_(self) -> str:
        note = None if self.integration_error_rigorous else "The integration error is an estimate, not a proved bound."
        return html_table("SymbolicModel S_q(Sigma)", self._rows(), note)

    def region(self, region, inflate: float = 0.0) -> np.ndarray:
        """Boolean mask of the abstract states in a region (box or union of boxes).

        ``inflate=0``: states ``x_q`` in the region; ``inflate=r > 0``: states with
        ``||x_q||_region <= r`` (the r-inflated region used by the inflated formulas
        ``phi^r`` of Theorem 5.10 (``lemma6``)); ``inflate=-r < 0``: states of the region deflated by
        ``r`` (each box shrunk by ``r`` on every side).

        Parameters
        ----------
        region : Box or BoxUnion
            The region.
        inflate : float
            Inflation (> 0) or deflation (< 0) radius.

        Returns
        -------
        (n_states,) bool array
            The mask over the abstract states.
        """
        reg = as_set(region, "region")
        if inflate < 0:
            reg = reg.inflate(float(inflate))
            return self.grid.mask(reg, 0.0)
        return self.grid.mask(reg, float(inflate))

    # -- persistence ------------------------------------------------------------------------
    def _content(self):
        """``(arrays, meta)`` of the file layout (module docstring)."""
        dom = self.grid.domain
        arrays = {
            "domain_boxes": np.array([[b.lo, b.hi] for b in dom.boxes], dtype=np.float64),
            "inputs": np.asarray(self.inputs, dtype=np.float64),
            "successors": self.successors,
        }
        if self.successors_mode == "all" and self.boxes is not None:
            bx = self.boxes
            arrays.update(
                box_codes=bx.codes,
                box_shapes=bx.shapes,
                box_outside_pairs=bx.outside_pairs,
                box_outside_lo=bx.outside_lo,
                box_outside_hi=bx.outside_hi,
            )
        if self.successors_mode == "all" and self.post_indptr is not None:
            arrays["post_indptr"] = self.post_indptr
            arrays["post_indices"] = self.post_indices
        meta = {
            "layout_version": LAYOUT_VERSION,
            "toolkit_version": __version__,
            "system_fingerprint": self.system_fingerprint,
            "grid_fingerprint": self.grid.fingerprint(),
            "domain_kind": type(dom).__name__,
            "eta": float(self.eta),
            "tau": float(self.tau),
            "mu": None if self.mu is None else float(self.mu),
            "successors_mode": self.successors_mode,
            "max_integration_error": float(self.max_integration_error),
            "integration_error_rigorous": bool(self.integration_error_rigorous),
            "build_time_s": float(self.build_time_s),
            "memory_bytes": int(self.memory_bytes),
        }
        return arrays, meta

    def save(self, path) -> str:
        """Write the model to ``path`` atomically (the checksummed format of :mod:`stochabs_nb.io`).

        Parameters
        ----------
        path : str or path-like
            Target file; a missing ``.npz`` suffix is appended.

        Returns
        -------
        str
            The path written.
        """
        arrays, meta = self._content()
        return save_npz(path, arrays, meta, _KIND)

    @classmethod
    def load(cls, path, system=None, *, allow_version_mismatch: bool = False) -> "SymbolicModel":
        """Read a model written by :meth:`save` (or a layout-1 file of an earlier version).

        Parameters
        ----------
        path : str or path-like
            The file.
        system : System, optional
            When given, the file's system fingerprint must equal ``system.fingerprint()``.
        allow_version_mismatch : bool
            Accept a file written by another toolkit version (rejected by default).

        Returns
        -------
        SymbolicModel
            Its arrays read-only.

        Raises
        ------
        ValueError
            Naming the file: not a model file, another layout version, a failed checksum (tampered or truncated
            file), another toolkit version, another system, or entries that are inconsistent (dtypes, shapes,
            successor indices out of range, CSR arrays not monotone or out of bounds, a successor that is not among
            the related ones of its pair, a grid extent that does not fit the successors).

        Notes
        -----
        The file's SHA-256 is unkeyed (anyone can recompute it): it catches accidents, it is not a security
        boundary.  What makes a crafted file harmless is the content validation, which runs on every load: every
        array a kernel indexes with is checked against the dimensions it is used with (see ``_model_from``), so no
        file can make a kernel read or write out of bounds.  It also refuses what no build produces (a successor
        outside its pair's related states, a successor box one lattice point wide along an axis, a side box
        inside ``[D]_eta``), but it cannot show that the relation is the one of ``system``: a crafted file can
        still hold another valid-looking relation (a box two points wide where the build made three, other
        nearest successors), and a smaller relation makes more states winning than the system supports.  The
        guarantees rest on a model built by :func:`~stochabs_nb.abstraction.abstract`; for a file of unknown
        origin, rebuild the model and compare (``np.array_equal`` of ``successors`` and of the boxes' codes).
        """
        path = as_path(path)
        if system is not None and not callable(getattr(system, "fingerprint", None)):
            raise ValueError(
                f"system must be a LinearSystem or NonlinearSystem (with fingerprint()), got "
                f"{type(system).__name__}; pass the system the model of {path!r} was built for, or None."
            )
        if not isinstance(allow_version_mismatch, (bool, np.bool_)):
            raise ValueError(f"allow_version_mismatch must be True or False, got {allow_version_mismatch!r:.80}.")
        arrays, meta = load_npz(path, _KIND, legacy=_legacy_layout1)
        lv = meta.get("layout_version", -1)
        if isinstance(lv, bool) or not isinstance(lv, int) or lv not in READ_LAYOUTS:
            raise ValueError(
                f"{path!r} has layout version {lv!r:.40}; this toolkit reads layout {LAYOUT_VERSION}. "
                "Rebuild the model with abstract()."
            )
        missing = [k for k in _NEED_ARRAYS if k not in arrays] + [k for k in _NEED_META if k not in meta]
        if missing:
            raise ValueError(f"{path!r} lacks the entries {missing} of layout {LAYOUT_VERSION}; the file is damaged.")
        ver = meta["toolkit_version"]
        if not isinstance(ver, str):
            raise ValueError(f"{path!r}: toolkit_version is {ver!r:.80}, not a string; the file is damaged.")
        if ver != __version__ and not allow_version_mismatch:
            raise ValueError(
                f"{path!r} was written by stochabs_nb {ver}, this is {__version__}; rebuild the model "
                "or pass allow_version_mismatch=True."
            )
        fp = meta["system_fingerprint"]
        if not isinstance(fp, str):
            raise ValueError(f"{path!r}: system_fingerprint is {fp!r:.80}, not a string; the file is damaged.")
        if system is not None and system.fingerprint() != fp:
            raise ValueError(
                f"{path!r} abstracts a system with fingerprint {fp}, not the given system "
                f"({system.fingerprint()}); rebuild the model for this system."
            )
        return _model_from(cls, arrays, meta, path, system)

    def __repr__(self) -> str:
        keep = ("states", "inputs", "tau", "eta", "successors", "relation", "memory")
        return compact_repr("SymbolicModel", [(k, v) for k, v in self._rows() if k in keep])


_NEED_ARRAYS = ("domain_boxes", "inputs", "successors")


#: the metadata a saved model must hold: the store's keys (one list, :mod:`stochabs_nb.abstraction._store`) but
#: ``integration_error_rigorous``, absent from files written before it (read as ``False``)
_NEED_META = tuple(k for k in _META_KEYS if k != "integration_error_rigorous")


#: most boxes of a saved domain, and most dimensions (a crafted file could hold millions, each a Python loop step)
_MAX_BOXES = 4096
_MAX_DIM = 64
#: lattice indices beyond this are not exact in float64 (a crafted ``eta`` of 1e-300 gives k of 1e300)
_MAX_LATTICE_INDEX = 2**52
#: pairs checked at a time (bounds the temporaries of the CSR consistency check)
_CHUNK_PAIRS = 2**18


def _int_dtype(a) -> bool:
    """``a`` has the native int32 or int64 dtype the kernels are compiled for."""
    return a.dtype in (np.dtype(np.int32), np.dtype(np.int64)) and a.dtype.isnative


def _lattice_extent(boxes_a, eta, bad):
    """``(shape, total, work)`` of the bounding lattice of the saved boxes, in exact Python integers.

    Computed before :class:`Grid` is built: a crafted ``eta`` or box would otherwise overflow int64 (a lattice of
    2**32 x 2**32 points has ``np.prod(shape) == 0``), allocate a dense mask of astronomical size, or make the
    mask loop run for hours.  ``work`` is the sum of the boxes' own lattice volumes (the cells the mask loop fills).
    """
    from stochabs_nb.sets.grid import axis_range

    M, _, n = boxes_a.shape
    lo_k, hi_k, work = [None] * n, [None] * n, 0
    for b in range(M):
        vol = 1
        for i in range(n):
            lo, hi = float(boxes_a[b, 0, i]) / eta, float(boxes_a[b, 1, i]) / eta
            if not (abs(lo) <= _MAX_LATTICE_INDEX and abs(hi) <= _MAX_LATTICE_INDEX):
                raise bad(
                    f"domain_boxes[{b}] / eta reaches lattice index {max(abs(lo), abs(hi)):.3g}, beyond "
                    f"{_MAX_LATTICE_INDEX:.3g}: eta = {eta:g} does not fit this domain"
                )
            k0, k1 = axis_range(float(boxes_a[b, 0, i]), float(boxes_a[b, 1, i]), eta)
            vol *= max(0, k1 - k0 + 1)
            lo_k[i] = k0 if lo_k[i] is None else min(lo_k[i], k0)
            hi_k[i] = k1 if hi_k[i] is None else max(hi_k[i], k1)
        work += vol
    shape = [max(0, h - l + 1) for l, h in zip(lo_k, hi_k)]
    return shape, math.prod(shape), work


def _meta_number(v, name, bad, positive=False, nonnegative=False, finite=True, optional=False):
    """The metadata number ``v`` (called ``name`` in the messages) as a float, or ``None`` when ``optional``.

    One check for a saved file (:func:`_model_from`) and a model store (``_storecheck.check_meta``): a bool, a
    non-number or an int beyond float64 raises ``bad(...)``, as does one that is not positive / finite / ``>= 0``
    where asked.
    """
    if v is None and optional:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise bad(f"{name} is {v!r:.80}, not a number")
    try:
        v = float(v)
    except OverflowError:
        raise bad(f"{name} = {v!r:.80} is not a float64 number") from None
    if positive and not (math.isfinite(v) and v > 0):
        raise bad(f"{name} = {v} is not a positive number")
    if finite and not math.isfinite(v):
        raise bad(f"{name} = {v} is not finite")
    if nonnegative and not v >= 0:
        raise bad(f"{name} = {v} is not a non-negative number")
    return v


def _check_domain_boxes(boxes_a, bad) -> None:
    """``domain_boxes`` is a native float64 ``(M, 2, n)`` array of finite boxes ``lo <= hi`` within the caps."""
    if (
        boxes_a.dtype != np.float64
        or not boxes_a.dtype.isnative
        or boxes_a.ndim != 3
        or not 1 <= boxes_a.shape[0] <= _MAX_BOXES
        or boxes_a.shape[1] != 2
        or not 1 <= boxes_a.shape[2] <= _MAX_DIM
        or not np.all(np.isfinite(boxes_a))
        or np.any(boxes_a[:, 0] > boxes_a[:, 1])
    ):
        raise bad(
            f"domain_boxes ({boxes_a.dtype}, shape {boxes_a.shape}) is not a float64 (M, 2, n) array of "
            f"finite boxes lo <= hi (1 <= M <= {_MAX_BOXES}, 1 <= n <= {_MAX_DIM})"
        )


def _check_inputs(inputs, bad) -> None:
    """``inputs`` is a native, finite float64 ``(k, m)`` array, ``k, m >= 1``."""
    if (
        inputs.dtype != np.float64
        or not inputs.dtype.isnative
        or inputs.ndim != 2
        or inputs.shape[0] < 1
        or inputs.shape[1] < 1
        or not np.all(np.isfinite(inputs))
    ):
        raise bad(f"inputs ({inputs.dtype}, shape {inputs.shape}) is not a finite float64 (k, m) array, k, m >= 1")


def _check_lattice_map(boxes_a, total, work, what, bad) -> None:
    """A union domain: its lattice map (``17 * total`` bytes, named ``what``) fits the memory budget and its boxes
    do not overlap more than 64 times over the lattice (the ``work`` of :func:`_lattice_extent`)."""
    from stochabs_nb.core.memory import budget, require

    try:
        require(17 * total, what, budget())
    except ValueError as exc:
        raise bad(str(exc)) from None
    if work > 64 * total + 2**20:
        raise bad(f"its {boxes_a.shape[0]} domain boxes overlap {work / total:.3g} times over their lattice")


def _model_from(cls, arrays, meta, path, system=None):
    """The model of a file's verified content, after the checks that keep every kernel index in bounds.

    What the kernels read, and what is checked for it: the synthesis kernels (``_kernels/games.py``, through
    ``synthesis/games.py``) index ``letter[successors[p]]`` for every pair ``p < n_states * n_inputs`` whose
    successor is not the sink ``-1``, and in the game semantics ``letter[post_indices[k]]`` for ``k`` in
    ``post_indptr[p] .. post_indptr[p + 1]`` (a row holding ``-1`` is a sink pair and is skipped): so
    ``successors`` has shape ``(n_states, n_inputs)`` with values in ``[-1, n_states)``, ``post_indptr`` is an int64
    array of length ``n_states * n_inputs + 1``, starts at 0, never decreases and ends at ``len(post_indices)``, and
    ``post_indices`` lies in ``[-1, n_states)``.  The abstract run follows ``successors`` in both semantics, so in
    ``"all"`` mode ``successors[p]`` must be one of the related successors of row ``p`` (every row non-empty).  The
    simulation and region queries read the grid (``k_lo``, ``shape``, strides, ``lattice_to_state``) rebuilt here
    from ``domain_boxes`` and ``eta``, after an exact-integer check of its extent, and ``inputs[u]`` for
    ``u < n_inputs``; with ``system`` given, the grid dimension and the width of ``inputs`` must be the system's
    ``n`` and ``m``.
    """

    def bad(msg):
        return ValueError(f"{path!r}: {msg}; the file is damaged or was crafted (rebuild the model with abstract()).")

    def num(key, positive=False, nonnegative=False, allow_none=False, finite=True):
        return _meta_number(meta[key], key, bad, positive, nonnegative, finite, allow_none)

    def text(key):
        v = meta[key]
        if not isinstance(v, str):
            raise bad(f"{key} is {v!r:.80}, not a string")
        return v

    mode = meta["successors_mode"]
    if not isinstance(mode, str) or mode not in _MODES:
        raise ValueError(f"{path!r} has an invalid successors_mode {mode!r:.80} (not one of {_MODES}).")
    has_csr = "post_indptr" in arrays or "post_indices" in arrays
    has_box = any(key in arrays for key in _BOX_ARRAYS)
    if mode == "all":
        lack_csr = [key for key in ("post_indptr", "post_indices") if key not in arrays]
        lack_box = [key for key in _BOX_ARRAYS if key not in arrays]
        if (has_csr and lack_csr) or (has_box and lack_box) or not (has_csr or has_box):
            raise ValueError(
                f"{path!r} has successors_mode 'all' but lacks its relation: the CSR arrays post_indptr/post_indices "
                f"or the successor boxes {list(_BOX_ARRAYS)} (missing: {lack_csr if has_csr else lack_box})."
            )
    for key in ("toolkit_version", "system_fingerprint", "grid_fingerprint", "domain_kind"):
        text(key)
    eta, tau = num("eta", positive=True), num("tau", positive=True)
    mu = meta["mu"]
    if isinstance(mu, float) and math.isnan(mu):
        mu = None
    mu = None if mu is None else num("mu", nonnegative=True)
    max_err = num("max_integration_error", nonnegative=True, finite=False)
    build_time = num("build_time_s", nonnegative=True)
    memory_bytes = num("memory_bytes", nonnegative=True)
    if memory_bytes != int(memory_bytes):
        raise bad(f"memory_bytes = {memory_bytes} is not a whole number")
    rig = meta.get("integration_error_rigorous", False)
    if not isinstance(rig, bool):
        raise bad(f"integration_error_rigorous is {rig!r:.80}, not true or false")
    boxes_a = arrays["domain_boxes"]
    _check_domain_boxes(boxes_a, bad)
    kind = meta["domain_kind"]
    if kind not in ("Box", "BoxUnion") or (kind == "Box" and boxes_a.shape[0] != 1):
        raise bad(f"domain_kind {kind!r} is neither 'Box' (one box) nor 'BoxUnion' ({boxes_a.shape[0]} boxes)")
    inputs = arrays["inputs"]
    _check_inputs(inputs, bad)
    succ = arrays["successors"]
    if not _int_dtype(succ):
        raise bad(f"successors have dtype {succ.dtype}, not int32 or int64")
    k = inputs.shape[0]
    if succ.ndim != 2 or succ.shape[1] != k or succ.shape[0] < 1:
        raise ValueError(f"{path!r}: successors have shape {succ.shape}, expected (n_states, {k}) (one per input).")
    # the extent of the grid, in exact integers, before Grid allocates anything
    shape, total, work = _lattice_extent(boxes_a, eta, bad)
    N = succ.shape[0]
    if total < 1 or (kind == "Box" and total != N) or N > total:
        raise ValueError(
            f"{path!r}: successors have shape {succ.shape}, but domain_boxes and eta give a lattice of {total} "
            f"points ({' x '.join(map(str, shape))}); the file is damaged."
        )
    if kind == "BoxUnion":
        _check_lattice_map(boxes_a, total, work, f"the lattice map of the grid of {path!r} ({total} cells)", bad)
    try:
        boxes = [Box(b[0], b[1]) for b in boxes_a]
        dom = boxes[0] if kind == "Box" else BoxUnion(boxes)
        grid = Grid(dom, eta)
    except (ValueError, ArithmeticError) as exc:
        raise bad(f"its domain and eta do not make a grid ({exc})") from exc
    if grid.fingerprint() != meta["grid_fingerprint"]:
        raise ValueError(f"{path!r}: the stored grid does not reproduce its fingerprint; the file is damaged.")
    if grid.n_states != N:
        raise ValueError(f"{path!r}: successors have shape {succ.shape}, expected ({grid.n_states}, {k}).")
    if system is not None:
        n, m = getattr(system, "n", None), getattr(system, "m", None)
        ints = (int, np.integer)
        if (isinstance(n, ints) and grid.dim != n) or (isinstance(m, ints) and inputs.shape[1] != m):
            raise ValueError(
                f"{path!r}: its grid has dimension {grid.dim} and its inputs {inputs.shape[1]} components, the "
                f"given system has n = {n}, m = {m}; load it with the system it was built for."
            )
    if int(succ.min()) < -1 or int(succ.max()) >= N:
        raise bad(f"successors hold indices in [{int(succ.min())}, {int(succ.max())}], outside [-1, {N})")
    succ = np.ascontiguousarray(succ)
    inputs = np.ascontiguousarray(inputs)
    indptr = indices = boxes = None
    if mode == "all" and has_box:
        boxes = _boxes_from(arrays, grid, succ, bad)
    if mode == "all" and has_csr:
        indptr, indices = arrays["post_indptr"], arrays["post_indices"]
        P = N * k
        if indptr.dtype != np.int64 or not indptr.dtype.isnative or indptr.shape != (P + 1,):
            raise bad(f"post_indptr ({indptr.dtype}, shape {indptr.shape}) is not an int64 array of length {P + 1}")
        if not _int_dtype(indices) or indices.ndim != 1:
            raise bad(f"post_indices ({indices.dtype}, shape {indices.shape}) is not a 1-D int32/int64 array")
        lens = np.diff(indptr)
        if indptr[0] != 0 or np.any(lens < 0) or int(indptr[-1]) != indices.shape[0]:
            raise bad("post_indptr does not start at 0, is not non-decreasing or does not end at len(post_indices)")
        if indices.size and (int(indices.min()) < -1 or int(indices.max()) >= N):
            raise bad(f"post_indices lie in [{int(indices.min())}, {int(indices.max())}], outside [-1, {N})")
        if np.any(lens == 0):
            raise bad(f"post_indptr has {int(np.count_nonzero(lens == 0))} empty rows (every pair has a successor)")
        indices = np.ascontiguousarray(indices)
        flat = succ.reshape(-1)
        for a in range(0, P, _CHUNK_PAIRS):  # in chunks: the temporaries stay small on models of 10**7 pairs
            b = min(P, a + _CHUNK_PAIRS)
            lo, hi = int(indptr[a]), int(indptr[b])
            hit = indices[lo:hi] == np.repeat(flat[a:b], lens[a:b])
            missing = ~np.logical_or.reduceat(hit, indptr[a:b] - lo)
            if np.any(missing):
                p = a + int(np.argmax(missing))
                raise bad(
                    f"successors[{p // k}, {p % k}] = {int(flat[p])} is not among the related successors "
                    f"of its row in post_indices"
                )
    if boxes is not None and indptr is not None:  # relation="both": the two forms must be one relation
        ip2, ix2 = boxes.csr(index_dtype=indices.dtype)
        if not (np.array_equal(ip2, indptr) and np.array_equal(ix2, indices)):
            raise bad("its explicit relation (post_indptr/post_indices) differs from the rows of its successor boxes")
    for arr in (inputs, succ, indptr, indices):
        if arr is not None:
            arr.setflags(write=False)
    return cls(
        grid=grid,
        inputs=inputs,
        tau=tau,
        eta=eta,
        mu=mu,
        system_fingerprint=meta["system_fingerprint"],
        successors_mode=mode,
        successors=succ,
        post_indptr=indptr,
        post_indices=indices,
        max_integration_error=max_err,
        build_time_s=build_time,
        memory_bytes=int(memory_bytes),
        integration_error_rigorous=rig,
        boxes=boxes,
    )


_BOX_ARRAYS = ("box_codes", "box_shapes", "box_outside_pairs", "box_outside_lo", "box_outside_hi")


def _boxes_from(arrays, grid, succ, bad):
    """The :class:`SuccessorBoxes` of a file, after the checks that keep the box kernels in bounds.

    The kernels (``_kernels/relation.py``: ``box_row_counts`` / ``box_row_fill``, and the games on boxes) read
    ``shapes[codes[p]]`` for every pair with ``successors[p] >= 0`` and ``outside_*[t]`` found by a binary search
    of ``outside_pairs``; they clip every box to the lattice.  So: ``codes`` an unsigned ``(N, k)`` array below
    ``len(shapes)`` where the successor is a state; ``shapes`` int16 ``(C, 2, n)`` with ``lo_off <= 0 <= hi_off``
    (the nearest successor is related, as the CSR check demands) within :data:`MAX_BOX_OFFSET`;
    ``outside_pairs`` strictly increasing pair indices whose successor is ``-1``; their boxes ``lo <= hi``,
    at most ``2 MAX_BOX_OFFSET`` wide and within :data:`MAX_BOX_OFFSET` of the lattice (a row's work stays small).
    """
    N, k = succ.shape
    n = grid.dim
    P = N * k
    codes, shapes = arrays["box_codes"], arrays["box_shapes"]
    op, olo, ohi = arrays["box_outside_pairs"], arrays["box_outside_lo"], arrays["box_outside_hi"]
    if codes.dtype not in (np.uint8, np.uint16, np.uint32) or not codes.dtype.isnative or codes.shape != (N, k):
        raise bad(f"box_codes ({codes.dtype}, shape {codes.shape}) is not a uint8/uint16/uint32 ({N}, {k}) array")
    bound = _check_box_shapes(shapes, n, "box_shapes", bad)
    C = shapes.shape[0]
    thin = _thin_shapes(shapes)
    flat_s, flat_c = succ.reshape(-1), codes.reshape(-1)
    for a in range(0, P, _CHUNK_PAIRS):
        b = min(P, a + _CHUNK_PAIRS)
        cs = flat_c[a:b][flat_s[a:b] >= 0]
        if cs.size and int(cs.max()) >= C:
            raise bad(f"box_codes reach {int(cs.max())}, beyond the {C} box_shapes")
    olo, ohi = _check_side_tables(op, olo, ohi, grid, P, bound, "box_", bad, flat_s)
    for a in range(0, P, _CHUNK_PAIRS):  # after the side tables: a pair wrongly taken out of them is named so
        b = min(P, a + _CHUNK_PAIRS)
        cs = flat_c[a:b][flat_s[a:b] >= 0]
        if cs.size and thin[cs].any():
            _refuse_thin(a, k, flat_s[a:b], flat_c[a:b], thin, shapes, "box_codes", bad)
    codes, shapes = np.ascontiguousarray(codes), np.ascontiguousarray(shapes)
    op, olo, ohi = np.ascontiguousarray(op), np.ascontiguousarray(olo), np.ascontiguousarray(ohi)
    for arr in (codes, shapes, op, olo, ohi):
        arr.setflags(write=False)
    try:
        return SuccessorBoxes(grid, succ, codes, shapes, op, olo, ohi)
    except ValueError as exc:
        raise bad(f"its successor boxes are inconsistent ({exc})") from None


def _thin_shapes(shapes) -> np.ndarray:
    """Per shape (C, 2, n): one point wide along an axis?  No build makes one (radius >= eta: >= 2 points)."""
    s32 = np.asarray(shapes).astype(np.int32)
    return np.any(s32[:, 1] - s32[:, 0] < 1, axis=1)


def _refuse_thin(a, k, succ_part, codes_part, thin, shapes, name, bad) -> None:
    """Raise ``bad`` for the first pair (from pair ``a`` on) whose successor is a state and whose box is thin."""
    e = int(np.argmax((succ_part >= 0) & thin[np.minimum(codes_part, thin.size - 1)]))
    p, c = a + e, int(codes_part[e])
    raise bad(
        f"{name}[{p // k}, {p % k}] = {c} names the box {np.asarray(shapes)[c].astype(int).tolist()}, one lattice "
        "point wide along an axis: a built successor box spans at least two points per axis (radius >= eta), so "
        "this relation is not one the abstraction produces"
    )


def _check_box_shapes(shapes, n, name, bad) -> int:
    """``shapes`` (called ``name``): a native int16 ``(C, 2, n)`` array, ``1 <= C <= 65536``, every row
    ``-MAX_BOX_OFFSET <= lo_off <= 0 <= hi_off <= MAX_BOX_OFFSET``; returns :func:`_canonical_bound` of it.

    One check for a saved file (:func:`_boxes_from`) and a model store (``_storecheck.check_box_tables``).
    """
    if (
        shapes.dtype != np.int16
        or not shapes.dtype.isnative
        or shapes.ndim != 3
        or shapes.shape[1:] != (2, n)
        or not 1 <= shapes.shape[0] <= 1 << 16
    ):
        raise bad(f"{name} ({shapes.dtype}, shape {shapes.shape}) is not an int16 (C, 2, {n}) array, 1 <= C <= 65536")
    s32 = shapes.astype(np.int32)
    badc = np.any(s32[:, 0] > 0, axis=1) | np.any(s32[:, 1] < 0, axis=1) | np.any(np.abs(s32) > MAX_BOX_OFFSET, (1, 2))
    if badc.any():
        c = int(np.argmax(badc))
        raise bad(
            f"{name}[{c}] = {s32[c].tolist()} is outside -{MAX_BOX_OFFSET} <= lo_off <= 0 <= hi_off <= {MAX_BOX_OFFSET}"
        )
    return _canonical_bound(n, shapes, name, bad)


def _check_side_tables(op, olo, ohi, grid, P, bound, prefix, bad, flat_succ=None):
    """The side tables ``outside_pairs`` / ``outside_lo`` / ``outside_hi`` (named with ``prefix``) of ``P`` pairs;
    returns ``(olo, ohi)`` clipped as a build clips them (``ranges.canonical_side_boxes``: the same rows).

    int64 arrays of shapes ``(m,)``, ``(m, n)``, ``(m, n)``; the pairs strictly increasing in ``[0, P)`` (and, with
    ``flat_succ``, pairs whose nearest successor is ``-1``); every box non-empty, at most ``2 MAX_BOX_OFFSET`` wide,
    within ``MAX_BOX_OFFSET`` of the lattice, after clipping at most ``2 bound + 1`` points wide, and meeting the
    outside of ``[D]_eta`` (its pair's nearest point is the sink, so its row holds ``-1``).  One check for a saved
    file (:func:`_boxes_from`) and a model store (``_storecheck.check_box_tables``).
    """
    n = grid.dim
    m = op.shape[0] if op.ndim == 1 else -1
    for name, arr, shp in (("outside_pairs", op, (m,)), ("outside_lo", olo, (m, n)), ("outside_hi", ohi, (m, n))):
        if arr.dtype != np.int64 or not arr.dtype.isnative or arr.shape != shp or m < 0:
            raise bad(f"{prefix}{name} ({arr.dtype}, shape {arr.shape}) is not an int64 array of shape {shp}")
    if not m:
        return olo, ohi
    if int(op[0]) < 0 or int(op[-1]) >= P or np.any(op[1:] <= op[:-1]):
        raise bad(f"{prefix}outside_pairs are not strictly increasing pair indices in [0, {P})")
    if flat_succ is not None and np.any(flat_succ[op] != -1):
        raise bad(f"{prefix}outside_pairs hold a pair whose successor is a state (only pairs with successor -1)")

    def refuse(mask, what, show=True):  # the first side box in ``mask`` (its bounds as they are now, when ``show``)
        if mask.any():
            t = int(np.argmax(mask))
            box = f": lo {olo[t].tolist()}, hi {ohi[t].tolist()}" if show else ""
            raise bad(f"{prefix}outside_lo/hi: outside box {t} (pair {int(op[t])}{box}) {what}")

    shape = np.asarray(grid.shape, np.int64)
    badb = (
        np.any(olo > ohi, axis=1)
        | np.any(ohi - olo > 2 * MAX_BOX_OFFSET, axis=1)
        | np.any(olo < -MAX_BOX_OFFSET, axis=1)
        | np.any(ohi > shape - 1 + MAX_BOX_OFFSET, axis=1)
    )
    refuse(badb, f"is empty, wider than {2 * MAX_BOX_OFFSET} or farther than {MAX_BOX_OFFSET} from the lattice")
    from stochabs_nb.abstraction import ranges as _ranges

    # the nearest point of an outside pair is the sink: its box must hold a point outside [D]_eta, after the
    # clipping of a build (the same rows), at most 2 bound + 1 wide
    olo, ohi = _ranges.canonical_side_boxes(grid, olo, ohi)
    wide = np.any(ohi - olo > 2 * bound, axis=1)
    refuse(wide, f"is wider than {2 * bound + 1} points, more than a build writes", show=False)
    refuse(
        ~_side_meets_outside(grid, olo, ohi),
        "lies inside [D]_eta, but the pair's nearest successor is the sink -1 (its row must hold -1)",
    )
    return olo, ohi


def _canonical_bound(n, shapes, name, bad) -> int:
    """The offset bound of a build whose code table is ``shapes``; refused unless ``shapes`` is that canonical table
    (``ranges.shape_table(n, bound)``): a box's code must mean the shape every build gives it."""
    from stochabs_nb.abstraction import ranges as _ranges  # the canonical code table a build writes

    C = int(shapes.shape[0])
    bound = next((b for b in range(1, MAX_BOX_OFFSET + 1) if _ranges._n_codes(n, b) >= C), None)
    if bound is None or _ranges._n_codes(n, bound) != C or not np.array_equal(shapes, _ranges.shape_table(n, bound)):
        raise bad(f"{name} ({C} shapes) is not the canonical code table of a build (ranges.shape_table(n, bound))")
    return bound


def _side_meets_outside(grid, lo, hi) -> np.ndarray:
    """Per side box (lattice coordinates, at most ``2 MAX_BOX_OFFSET + 1`` wide): does it hold a point outside
    ``[D]_eta`` (beyond the lattice, or, for a union, in a hole)?"""
    shape = np.asarray(grid.shape, np.int64)
    beyond = np.any(lo < 0, axis=1) | np.any(hi > shape - 1, axis=1)
    if grid.is_box or bool(beyond.all()):
        return beyond
    out = beyond.copy()
    rest = np.flatnonzero(~beyond)
    l2s = np.asarray(grid.lattice_to_state)
    strides = np.asarray(grid.strides, np.int64)
    width = int((hi[rest] - lo[rest]).max()) + 1
    for off in np.ndindex(*([width] * grid.dim)):  # at most 3^n offsets for the boxes of a build
        o = np.asarray(off, np.int64)
        ok = np.all(lo[rest] + o <= hi[rest], axis=1)
        lat = (lo[rest] + o) @ strides
        out[rest] |= ok & (l2s[np.where(ok, lat, 0)] < 0)
    return out


def _checksum(d: dict) -> str:
    """The SHA-256 of a layout-1 file (before :mod:`stochabs_nb.io`): name, dtype, shape and bytes of every entry."""
    h = hashlib.sha256()
    for k in sorted(d):
        if k == "checksum":
            continue
        h.update(k.encode())
        _hash_array(h, d[k])
    return h.hexdigest()


_LEGACY_SCALARS = ("toolkit_version", "system_fingerprint", "grid_fingerprint", "domain_kind", "successors_mode")


_LEGACY_FLOATS = ("eta", "tau", "mu", "max_integration_error", "build_time_s")


def _legacy_layout1(d: dict, path: str):
    """``(arrays, meta)`` of a layout-1 file (written before :mod:`stochabs_nb.io`), after its own checksum."""
    if "format" not in d or d["format"].shape != () or str(d["format"]) != _FORMAT:
        raise ValueError(f"{path!r} is not a stochabs_nb SymbolicModel file (no 'format' entry {_FORMAT!r}).")
    try:
        lv = int(d.get("layout_version", -1))
    except (TypeError, ValueError, OverflowError):
        lv = -1
    if lv != 1:
        raise ValueError(
            f"{path!r} has layout version {lv}; this toolkit reads layout {LAYOUT_VERSION}. "
            "Rebuild the model with abstract()."
        )
    need = list(_LEGACY_SCALARS + _LEGACY_FLOATS) + ["domain_boxes", "inputs", "successors", "memory_bytes", "checksum"]
    missing = [k for k in need if k not in d]
    if missing:
        raise ValueError(f"{path!r} lacks the entries {missing} of layout 1; the file is damaged.")
    stored = str(d.pop("checksum"))
    if _checksum(d) != stored:
        raise ValueError(
            f"{path!r} failed its checksum: the file was modified or truncated after it was "
            "written. Rebuild the model with abstract()."
        )
    meta, key = {}, None
    try:
        for key in _LEGACY_SCALARS:
            meta[key] = str(d[key])
        for key in _LEGACY_FLOATS:
            meta[key] = float(d[key])
        key = "memory_bytes"
        meta[key] = int(d[key])
        key = "integration_error_rigorous"
        meta[key] = bool(d[key]) if key in d else False
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(f"{path!r}: the layout-1 entry {key!r} is malformed ({exc}); the file is damaged.") from exc
    meta["layout_version"] = 1
    arrays = {k: d[k] for k in ("domain_boxes", "inputs", "successors", "post_indptr", "post_indices") if k in d}
    return arrays, meta
