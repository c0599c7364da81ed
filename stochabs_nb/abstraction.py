"""The symbolic model ``S_q(Sigma)`` of eq `T2` (Section `existence`).

Given a stochastic control system ``Sigma`` and quantisation parameters
``q = (tau, eta, mu)``, the finite system ``S_q(Sigma)`` has

* states ``X_q = [R^n]_eta``, restricted to the domain of interest: ``[D]_eta`` (the
  origin-aligned grid of :class:`~stochabs_nb.grid.Grid`);
* inputs ``U_q = [U]_mu`` (or ``U_q = U`` for a finite input set, Remark `remark5`);
* transitions ``x_q --u_q--> x'_q`` whenever ``||xi_bar_{x_q u_q}(tau) - x'_q|| <= eta``,
  where ``xi_bar`` solves the *noise-free* ODE ``d/dt xi_bar = f(xi_bar, u_q)`` under the
  constant input ``u_q``.

:func:`abstract` computes, for every pair ``(x_q, u_q)``, the nearest lattice point of
``xi_bar(tau)`` (``successors="nearest"``; the relation holds for it since it lies within
``eta/2`` of ``xi_bar(tau)``), with ``-1`` when that point is not in ``[D]_eta`` (an explicit
out-of-domain sink that the synthesis treats as losing); ``successors="all"`` also builds
the whole non-deterministic relation (every lattice point within ``eta``) in CSR form.

Soundness of the computed flow (the "sound" convention)
-------------------------------------------------------
``model.max_integration_error`` bounds ``||xi_bar(tau) - computed||_inf`` over the pairs whose
successor it can affect, and ``model.integration_error_rigorous`` says whether it is proved
(method and proofs: docs/integration_error.md).

*Linear systems* use the exact discretisation ``exp([[A, B], [0, 0]] tau)``: the bound covers
the error of ``scipy.linalg.expm`` (the exponential is enclosed in mpmath interval arithmetic)
and the rounding of the kernel's sums (standard model), about 1e-14 of the state's size.

*Nonlinear systems* are integrated by Dormand--Prince 5(4) (a lock-step kernel over blocks of
64 states with one shared step sequence, pairs it flags recomputed by the adaptive kernel).  The
bound is proved per pair: every computed state must stay in a region ``R`` (the hull of sampled
trajectories, widened; a pair that leaves it gets the sink ``-1``); over the cells of ``R``
interval and affine Taylor-mode arithmetic on the drift enclose (a) the a-priori enclosure of the
exact flow over one step, (b) the interval Jacobian, hence per-cell contraction rates in a
common P-norm (an LMI over the Jacobian's vertices), (c) the local error
``Psi_h(y) - Phi_h(y) = sum_j D_j(y) h^j + R_8`` and (d) the rounding of one step; the kernels
accumulate ``E <- e^{-c_cell h} E + local(cell, h) + rounding`` from each pair's own states and
steps.  The build is refused (``ValueError``) when the bound exceeds what the design assumes:
``integration_error_allowance(system, eta)`` of :mod:`stochabs_nb.bisimulation` for
``successors="nearest"`` (transition radius ``eta/2`` plus the allowance), ``eta/4`` for
``successors="all"`` (radius ``eta`` plus the pair's bound).  A drift the arithmetic cannot
follow (``math.sin``, branches on the state) keeps the former *estimate*: embedded error sums
times a constant measured on a validation sample (``integration_error_rigorous=False``).

Save format (layout version 2)
-----------------------------
The format of :mod:`stochabs_nb.io` (atomic, SHA-256 checksummed) with kind ``"SymbolicModel"``.  Arrays:
``domain_boxes`` (float64 (M, 2, n): ``[lo, hi]`` per box), ``inputs`` (float64 (k, m)), ``successors``
(int32/int64 (N, k), values in ``[-1, N)``), ``post_indptr`` (int64 (N k + 1,), non-decreasing from 0 to
``len(post_indices)``) and ``post_indices`` (int32/int64, values in ``[-1, N)``) for ``"all"`` only.  Metadata:
``layout_version`` (2), ``toolkit_version`` (``stochabs_nb.__version__``), ``system_fingerprint``,
``grid_fingerprint``, ``domain_kind`` ("Box" | "BoxUnion"), ``eta``, ``tau``, ``mu`` (null for None),
``successors_mode``, ``max_integration_error``, ``integration_error_rigorous``, ``build_time_s``, ``memory_bytes``.
:meth:`SymbolicModel.load` checks all of these (dtypes, shapes, index ranges) before it builds the model, and still
reads the layout-1 files of earlier versions (the same entries as 0-d arrays next to a ``format`` tag
"stochabs_nb.SymbolicModel" and a SHA-256 ``checksum`` over name, dtype, shape and bytes of every entry).
"""
from __future__ import annotations

import hashlib
import math
import os
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np

from stochabs_nb._version import __version__
from stochabs_nb.core.memory import available_memory
from stochabs_nb.io import load_npz, save_npz
from stochabs_nb.sets.grid import GRID_TOL, Grid, axis_range, index_dtype
from stochabs_nb.sets.boxes import Box, BoxUnion, FiniteSet, as_set
from stochabs_nb.systems.codegen import (_alloc_free_variant, _check_drift, _inputs_for_check, _rows_variant,  # noqa: F401
                                         _sample_points, drift_into, drift_lanes, drift_rows)
from stochabs_nb._flow_enclosure import (_CELLS, _UNIT, _NotEnclosable, _dn, _rig_vector, _rigorous_plan, _step_tables,
                              _time_shift, _up)

__all__ = ["abstract", "SymbolicModel", "MemoryBudgetError", "case_report", "format_case_report",
           "available_memory", "estimate_memory", "PAPER_GRIDS", "LAYOUT_VERSION", "validated_flow"]

#: layout 2: the format of :mod:`stochabs_nb.io` (layout-1 files of earlier versions are still read)
LAYOUT_VERSION = 2
_FORMAT = "stochabs_nb.SymbolicModel"  # the format tag of layout-1 files
_KIND = "SymbolicModel"
_MODES = ("nearest", "all")
#: default integration tolerance relative to eta (local error per step <= rtol * eta)
DEFAULT_RTOL = 1e-3
#: the build is refused when the estimated global integration error exceeds this fraction of eta
MAX_ERROR_FRACTION = 0.25
#: per-trajectory step limit of the Dormand--Prince kernel
MAX_STEPS = 50_000

#: the paper's grids (Section `Case Studies`): the pendulum's eta is the one its state count
#: implies (NOTES section 2: 609^2 = 370881 needs eta in (1/305, 1/304]; the printed 0.0033
#: would give 607^2), the DC motor's is the printed one (1001^2 = 1002001).
PAPER_GRIDS = {
    "pendulum": {"tau": 3.0, "eta": 0.003288, "mu": 0.5},
    "dc-motor": {"tau": 0.01, "eta": 0.01, "mu": 0.1},
}


class MemoryBudgetError(ValueError):
    """The abstraction would need more memory than the budget allows."""


# ----------------------------------------------------------------------------------------------
# memory
# ----------------------------------------------------------------------------------------------


def _lattice(D, eta):
    """``(k_lo, shape, n_states_upper, lattice_size)`` of ``[D]_eta`` without allocating anything."""
    ranges = [[axis_range(a, b, eta) for a, b in zip(bx.lo, bx.hi)] for bx in D.boxes]
    k_lo = np.min([[r[0] for r in rr] for rr in ranges], axis=0)
    k_hi = np.max([[r[1] for r in rr] for rr in ranges], axis=0)
    shape = np.maximum(k_hi - k_lo + 1, 0)
    lattice = int(np.prod(shape.astype(object)))
    per_box = sum(int(np.prod([max(r1 - r0 + 1, 0) for r0, r1 in rr], dtype=object)) for rr in ranges)
    return k_lo, shape, min(per_box, lattice), lattice


def estimate_memory(D, eta: float, n_inputs: int, successors: str = "nearest", is_linear: bool = True,
                    chunk_states: Optional[int] = None) -> int:
    """Upper estimate (bytes) of what :func:`abstract` allocates for ``[D]_eta x U_q``.

    Counts the successor table, the lattice maps of a union of boxes, the chunk work arrays
    and, for ``successors="all"``, the CSR arrays with at most ``3^n + 1`` entries per pair
    (the stored flow of a nonlinear system included).
    """
    D = as_set(D, "D")
    _, shape, n_states, lattice = _lattice(D, eta)
    n = len(shape)
    pairs = n_states * n_inputs
    isz = np.dtype(index_dtype(max(n_states, lattice))).itemsize
    total = pairs * isz
    if not isinstance(D, Box):
        total += lattice * (isz + 8) + n_states * (isz + 8)
    cs = chunk_states or _default_chunk(n_inputs, is_linear)
    cp = min(cs, n_states) * n_inputs
    if not is_linear:
        total += cp * (8 * n + 8 + 1 + 8)
    if successors == "all":
        total += (pairs + 1) * 8 + pairs * (3 ** n + 1) * isz + cp * (8 * n + 16)
        if not is_linear:
            total += pairs * (n + 1) * 8
    return int(total)


def _eta_that_fits(D, eta, n_inputs, successors, is_linear, budget, chunk_states):
    n = D.dim
    est = estimate_memory(D, eta, n_inputs, successors, is_linear, chunk_states)
    e = eta * max(1.0, (est / max(budget, 1)) ** (1.0 / n))
    for _ in range(200):
        if e > D.span:
            return None
        if estimate_memory(D, e, n_inputs, successors, is_linear, chunk_states) <= budget:
            return e
        e *= 1.02
    return None


def _round_up(x: float, digits: int = 4) -> float:
    """``x`` rounded up to ``digits`` significant digits."""
    e = math.floor(math.log10(abs(x))) - digits + 1
    return math.ceil(x / 10.0 ** e) * 10.0 ** e


def _default_chunk(n_inputs: int, is_linear: bool) -> int:
    pairs = (1 << 20) if is_linear else (1 << 16)
    return max(1, pairs // max(1, n_inputs))


# ----------------------------------------------------------------------------------------------
# the model
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class SymbolicModel:
    """The finite symbolic model ``S_q(Sigma)`` of eq `T2` (built by :func:`abstract`).

    Attributes
    ----------
    grid : Grid
        ``[D]_eta`` (state ``s`` has coordinates ``grid.points([s])``).
    inputs : (k, m) float array
        ``U_q`` (``[U]_mu`` or the finite ``U``, Remark `remark5`); input ``j`` is ``inputs[j]``.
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
        ``"all"`` mode: CSR over the pair index ``s * n_inputs + j``; row = every state within
        ``eta`` (inf-norm, plus the per-trajectory integration error) of ``xi_bar(tau)``, with
        ``-1`` first when the ball meets the outside of ``[R^n]_eta cap D``.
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

    @property
    def n_states(self) -> int:
        return int(self.grid.n_states)

    @property
    def n_inputs(self) -> int:
        return int(self.inputs.shape[0])

    def region(self, region, inflate: float = 0.0) -> np.ndarray:
        """Boolean mask of the abstract states in a region (box or union of boxes).

        ``inflate=0``: states ``x_q`` in the region; ``inflate=r > 0``: states with
        ``||x_q||_region <= r`` (the r-inflated region used by the inflated formulas
        ``phi^r`` of Theorem `lemma6`); ``inflate=-r < 0``: states of the region deflated by
        ``r`` (each box shrunk by ``r`` on every side).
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
        if self.successors_mode == "all":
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
            successor indices out of range, CSR arrays not monotone or out of bounds).
        """
        path = os.fspath(path)
        arrays, meta = load_npz(path, _KIND, legacy=_legacy_layout1)
        lv = meta.get("layout_version", -1)
        if lv not in (1, LAYOUT_VERSION):
            raise ValueError(f"{path!r} has layout version {lv}; this toolkit reads layout {LAYOUT_VERSION}. "
                             "Rebuild the model with abstract().")
        missing = [k for k in _NEED_ARRAYS if k not in arrays] + [k for k in _NEED_META if k not in meta]
        if missing:
            raise ValueError(f"{path!r} lacks the entries {missing} of layout {LAYOUT_VERSION}; the file is damaged.")
        ver = str(meta["toolkit_version"])
        if ver != __version__ and not allow_version_mismatch:
            raise ValueError(f"{path!r} was written by stochabs_nb {ver}, this is {__version__}; rebuild the model "
                             "or pass allow_version_mismatch=True.")
        fp = str(meta["system_fingerprint"])
        if system is not None and system.fingerprint() != fp:
            raise ValueError(f"{path!r} abstracts a system with fingerprint {fp}, not the given system "
                             f"({system.fingerprint()}); rebuild the model for this system.")
        return _model_from(cls, arrays, meta, path)

    def __repr__(self) -> str:
        return (f"SymbolicModel({self.n_states} states x {self.n_inputs} inputs, tau={self.tau:g}, "
                f"eta={self.eta:g}, mode={self.successors_mode!r}, {self.memory_bytes / 2**20:.1f} MiB)")


_NEED_ARRAYS = ("domain_boxes", "inputs", "successors")
_NEED_META = ("toolkit_version", "system_fingerprint", "grid_fingerprint", "domain_kind", "eta", "tau", "mu",
              "successors_mode", "max_integration_error", "build_time_s", "memory_bytes")


def _model_from(cls, arrays, meta, path):
    """The model of a file's verified content, after the cheap checks that keep every kernel index in bounds."""
    def bad(msg):
        return ValueError(f"{path!r}: {msg}; the file is damaged.")

    def num(key, positive=False, allow_none=False):
        v = meta[key]
        if v is None and allow_none:
            return None
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise bad(f"{key} is {v!r}, not a number")
        v = float(v)
        if positive and not (math.isfinite(v) and v > 0):
            raise bad(f"{key} = {v} is not a positive number")
        return v

    mode = meta["successors_mode"]
    if mode not in _MODES or (mode == "all" and ("post_indptr" not in arrays or "post_indices" not in arrays)):
        raise ValueError(f"{path!r} has an invalid successors_mode {mode!r} or lacks its CSR arrays.")
    eta, tau = num("eta", positive=True), num("tau", positive=True)
    mu = num("mu", allow_none=True)
    if mu is not None and math.isnan(mu):
        mu = None
    if mu is not None and not (math.isfinite(mu) and mu >= 0):
        raise bad(f"mu = {mu} is not a non-negative number")
    boxes_a = arrays["domain_boxes"]
    if (boxes_a.dtype != np.float64 or boxes_a.ndim != 3 or boxes_a.shape[0] < 1 or boxes_a.shape[1] != 2
            or boxes_a.shape[2] < 1 or not np.all(np.isfinite(boxes_a)) or np.any(boxes_a[:, 0] > boxes_a[:, 1])):
        raise bad(f"domain_boxes ({boxes_a.dtype}, shape {boxes_a.shape}) is not a float64 (M, 2, n) array of "
                  "finite boxes lo <= hi")
    kind = meta["domain_kind"]
    if kind not in ("Box", "BoxUnion"):
        raise bad(f"domain_kind {kind!r} is neither 'Box' nor 'BoxUnion'")
    inputs = arrays["inputs"]
    if inputs.dtype != np.float64 or inputs.ndim != 2 or inputs.shape[0] < 1 or not np.all(np.isfinite(inputs)):
        raise bad(f"inputs ({inputs.dtype}, shape {inputs.shape}) is not a finite float64 (k, m) array, k >= 1")
    try:
        boxes = [Box(b[0], b[1]) for b in boxes_a]
        dom = boxes[0] if kind == "Box" and len(boxes) == 1 else BoxUnion(boxes)
        grid = Grid(dom, eta)
    except ValueError as exc:
        raise bad(f"its domain and eta do not make a grid ({exc})") from exc
    if grid.fingerprint() != str(meta["grid_fingerprint"]):
        raise ValueError(f"{path!r}: the stored grid does not reproduce its fingerprint; the file is damaged.")
    succ = arrays["successors"]
    N, k = grid.n_states, inputs.shape[0]
    if succ.shape != (N, k):
        raise ValueError(f"{path!r}: successors have shape {succ.shape}, expected ({N}, {k}).")
    if succ.dtype not in (np.int32, np.int64):
        raise bad(f"successors have dtype {succ.dtype}, not int32 or int64")
    if succ.size and (int(succ.min()) < -1 or int(succ.max()) >= N):
        raise bad(f"successor indices lie in [{int(succ.min())}, {int(succ.max())}], outside [-1, {N})")
    indptr = indices = None
    if mode == "all":
        indptr, indices = arrays["post_indptr"], arrays["post_indices"]
        if indptr.dtype != np.int64 or indptr.shape != (N * k + 1,):
            raise bad(f"post_indptr ({indptr.dtype}, shape {indptr.shape}) is not an int64 array of length {N * k + 1}")
        if indices.dtype not in (np.int32, np.int64) or indices.ndim != 1:
            raise bad(f"post_indices ({indices.dtype}, shape {indices.shape}) is not a 1-D int32/int64 array")
        if indptr[0] != 0 or np.any(np.diff(indptr) < 0) or int(indptr[-1]) != indices.shape[0]:
            raise bad("post_indptr does not start at 0, is not non-decreasing or does not end at len(post_indices)")
        if indices.size and (int(indices.min()) < -1 or int(indices.max()) >= N):
            raise bad(f"post_indices lie in [{int(indices.min())}, {int(indices.max())}], outside [-1, {N})")
    for arr in (inputs, succ, indptr, indices):
        if arr is not None:
            arr.setflags(write=False)
    rig = meta.get("integration_error_rigorous", False)
    return cls(grid=grid, inputs=inputs, tau=tau, eta=eta, mu=mu, system_fingerprint=str(meta["system_fingerprint"]),
               successors_mode=mode, successors=succ, post_indptr=indptr, post_indices=indices,
               max_integration_error=num("max_integration_error"), build_time_s=num("build_time_s"),
               memory_bytes=int(num("memory_bytes")), integration_error_rigorous=rig is True)


def _checksum(d: dict) -> str:
    """The SHA-256 of a layout-1 file (before :mod:`stochabs_nb.io`): name, dtype, shape and bytes of every entry."""
    h = hashlib.sha256()
    for k in sorted(d):
        if k == "checksum":
            continue
        a = np.ascontiguousarray(d[k])
        h.update(k.encode())
        h.update(str(a.dtype).encode())
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


_LEGACY_SCALARS = ("toolkit_version", "system_fingerprint", "grid_fingerprint", "domain_kind", "successors_mode")
_LEGACY_FLOATS = ("eta", "tau", "mu", "max_integration_error", "build_time_s")


def _legacy_layout1(d: dict, path: str):
    """``(arrays, meta)`` of a layout-1 file (written before :mod:`stochabs_nb.io`), after its own checksum."""
    if "format" not in d or d["format"].shape != () or str(d["format"]) != _FORMAT:
        raise ValueError(f"{path!r} is not a stochabs_nb SymbolicModel file (no 'format' entry {_FORMAT!r}).")
    try:
        lv = int(d.get("layout_version", -1))
    except (TypeError, ValueError):
        lv = -1
    if lv != 1:
        raise ValueError(f"{path!r} has layout version {lv}; this toolkit reads layout {LAYOUT_VERSION}. "
                         "Rebuild the model with abstract().")
    need = list(_LEGACY_SCALARS + _LEGACY_FLOATS) + ["domain_boxes", "inputs", "successors", "memory_bytes",
                                                     "checksum"]
    missing = [k for k in need if k not in d]
    if missing:
        raise ValueError(f"{path!r} lacks the entries {missing} of layout 1; the file is damaged.")
    stored = str(d.pop("checksum"))
    if _checksum(d) != stored:
        raise ValueError(f"{path!r} failed its checksum: the file was modified or truncated after it was "
                         "written. Rebuild the model with abstract().")
    try:
        meta = {k: str(d[k]) for k in _LEGACY_SCALARS}
        meta.update({k: float(d[k]) for k in _LEGACY_FLOATS})
        meta["memory_bytes"] = int(d["memory_bytes"])
        meta["integration_error_rigorous"] = bool(d["integration_error_rigorous"]) if \
            "integration_error_rigorous" in d else False
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path!r}: a layout-1 scalar entry is malformed ({exc}); the file is damaged.") from exc
    meta["layout_version"] = 1
    arrays = {k: d[k] for k in ("domain_boxes", "inputs", "successors", "post_indptr", "post_indices") if k in d}
    return arrays, meta


# ----------------------------------------------------------------------------------------------
# building
# ----------------------------------------------------------------------------------------------
def _validate_inputs(system, mu, inputs):
    if inputs is not None:
        U = np.asarray(inputs, dtype=float)
        if U.ndim == 1:
            U = U[:, None] if system.m == 1 else U[None, :]
        if U.ndim != 2 or U.shape[1] != system.m or U.shape[0] == 0:
            raise ValueError(f"inputs must be a non-empty (k, {system.m}) array of input values, got shape "
                             f"{np.shape(inputs)}.")
        if not np.all(np.isfinite(U)):
            raise ValueError("inputs must be finite.")
        inside = np.atleast_1d(system.U.contains(U, tol=1e-9 * max(1.0, system.U.sup_norm())))
        if not np.all(inside):
            bad = U[~inside][0]
            raise ValueError(f"input {bad.tolist()} is not in U = {system.U!r}; U_q must be a subset of U.")
        return np.array(U, dtype=np.float64, order="C"), (None if mu is None else float(mu))
    if isinstance(system.U, FiniteSet):
        return np.array(system.U.points, dtype=np.float64, order="C"), 0.0
    if mu is None:
        raise ValueError("U is a box: give the input quantisation mu (U_q = [U]_mu, mu <= span(U)), an explicit "
                         "inputs=(k, m) array, or describe U as a FiniteSet (Remark remark5).")
    mu = float(mu)
    if not np.isfinite(mu) or mu <= 0:
        raise ValueError(f"mu must be a positive number, got {mu}.")
    return np.array(system.input_grid(mu), dtype=np.float64, order="C"), mu


def _discretise(system, tau):
    """Exact discretisation ``A_d = e^{A tau}``, ``B_d = int_0^tau e^{A s} ds B`` via the augmented matrix."""
    from scipy.linalg import expm

    n, m = system.n, system.m
    M = np.zeros((n + m, n + m))
    M[:n, :n] = system.A
    M[:n, n:] = system.B
    E = expm(M * tau)
    return np.ascontiguousarray(E[:n, :n]), np.ascontiguousarray(E[:n, n:])


def _input_offsets(Bd, inputs):
    """``C[j] = B_d u_j`` accumulated column by column from zero (the reference does the same)."""
    k, m = inputs.shape
    C = np.zeros((k, Bd.shape[0]))
    for l in range(m):
        C = C + Bd[:, l][None, :] * inputs[:, l][:, None]
    return np.ascontiguousarray(C)


class _Chunks:
    """Chunk loop with a tqdm.auto progress bar for builds projected over ~1 s; Ctrl-C safe."""

    def __init__(self, n_states, chunk_states, progress, desc):
        self.n = n_states
        self.cs = chunk_states
        self.progress = progress
        self.desc = desc

    def run(self, work):
        import numba

        bar = None
        t0 = time.perf_counter()
        # dynamic scheduling of the prange blocks (chunks of 4 blocks): with static scheduling a
        # thread whose core is busy with another process holds the whole parallel region up
        old = numba.get_parallel_chunksize()
        numba.set_parallel_chunksize(4)
        try:
            for a in range(0, self.n, self.cs):
                b = min(a + self.cs, self.n)
                work(a, b)
                if bar is None and self.progress is not False and b < self.n:
                    el = time.perf_counter() - t0
                    if self.progress is True or el / b * self.n > 1.0:
                        from tqdm.auto import tqdm

                        bar = tqdm(total=self.n, initial=b, desc=self.desc, unit="states", unit_scale=True,
                                   leave=False)
                elif bar is not None:
                    bar.update(b - a)
        finally:
            numba.set_parallel_chunksize(old)
            if bar is not None:
                bar.close()


def abstract(system, tau, eta, mu=None, successors="nearest", *, inputs=None, memory_budget=None, progress=None,
             rtol=None, chunk_size=None, keep_flow=False) -> SymbolicModel:
    """Build the symbolic model ``S_q(Sigma)`` of eq `T2` on ``[D]_eta x U_q``.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
        ``Sigma``; only its noise-free drift ``f`` enters ``S_q`` (eq `T2`).
    tau : float
        Sampling time ``tau > 0``.
    eta : float
        State quantisation, ``0 < eta <= span(D)``; states are the origin-aligned ``[D]_eta``.
    mu : float, optional
        Input quantisation (``U_q = [U]_mu``); not needed for a finite ``U`` (Remark `remark5`,
        stored as ``mu = 0``) or with ``inputs``.
    successors : {"nearest", "all"}
        ``"nearest"``: the nearest grid point of ``xi_bar(tau)``; ``"all"``: also the full
        relation of eq `T2` (every grid point within ``eta``) as CSR arrays.
    inputs : (k, m) array, optional
        Explicit ``U_q`` (each row in ``U``).
    memory_budget : int, optional
        Bytes the build may allocate (default: half the available RAM).  Above it a
        :class:`MemoryBudgetError` (a ``ValueError``) gives the estimate and an ``eta`` that fits.
    progress : bool or None
        Progress bar (tqdm.auto): ``None`` shows it when the build is projected to take more
        than about a second, ``True``/``False`` force it.
    rtol : float, optional
        Integration tolerance relative to ``eta`` (nonlinear systems): every accepted
        Dormand--Prince step has an estimated local error ``<= rtol * eta``.  Default 1e-3;
        at most 0.05 (the error must stay well inside ``eta/2``).  With a rigorous bound the
        steps are then refined until the bound meets the design's allowance.
    chunk_size : int, optional
        States per kernel call (default: about 2^20 pairs for linear, 2^16 for nonlinear systems).
    keep_flow : bool
        Nonlinear systems: keep the computed ``xi_bar(tau)`` of every pair and its error bound on
        the model (``model.flow`` (N*k, n), ``model.flow_error`` (N*k,), pair ``s * k + j``; not
        saved).  For checks against an independent integrator.

    Returns
    -------
    SymbolicModel

    Raises
    ------
    ValueError
        Bad ``tau``/``eta``/``mu``/``inputs``/``rtol``, a drift that is NaN, of the wrong shape or
        not compilable, a state count over the memory budget (all before any large
        allocation), an integration tolerance that cannot be met, or an integration error bound
        over what the design assumes (``successors="nearest"``: over
        :func:`stochabs_nb.bisimulation.integration_error_allowance`; ``"all"``: over ``eta/4``).
    KeyboardInterrupt
        Re-raised after closing the progress bar; nothing is kept.

    Notes
    -----
    Linear systems: exact discretisation, ``xi_bar(tau) = A_d x + B_d u``, with a rigorous bound
    of its rounding error.  Nonlinear systems: Dormand--Prince 5(4) with a rigorous bound of the
    integration error of every pair (module docstring, docs/integration_error.md); a drift the
    interval arithmetic cannot follow gets the former *estimate* (``integration_error_rigorous``
    False on the model).  Successor ``-1`` marks a pair whose nearest lattice
    point of ``xi_bar(tau)`` is not in ``[D]_eta`` (or whose trajectory left every bounded
    region, ``||xi_bar|| > 1e6 (1 + sup ||D||)``, where it is not integrated further).
    """
    from stochabs_nb._kernels import abstraction as _k

    t_start = time.perf_counter()
    # ---- validation (cheap, before any allocation) ----
    try:
        tau = float(tau)
    except (TypeError, ValueError):
        raise ValueError(f"tau must be a number, got {tau!r}.") from None
    if not np.isfinite(tau) or tau <= 0:
        raise ValueError(f"The sampling time tau must be positive and finite, got {tau}.")
    try:
        eta = float(eta)
    except (TypeError, ValueError):
        raise ValueError(f"eta must be a number, got {eta!r}.") from None
    D = system.D
    if not np.isfinite(eta) or eta <= 0:
        raise ValueError(f"The state quantisation eta must be positive and finite, got {eta}.")
    if eta > D.span * (1 + GRID_TOL):
        raise ValueError(f"eta={eta:g} exceeds span(D)={D.span:g}: [D]_eta is only defined for eta <= span(D) "
                         f"(Section `II.A`). Choose eta <= {D.span:g}.")
    if successors not in _MODES:
        raise ValueError(f"successors must be 'nearest' or 'all', got {successors!r}.")
    if rtol is None:
        rtol = DEFAULT_RTOL
    rtol = float(rtol)
    if not (0 < rtol <= 0.05):
        raise ValueError(f"rtol={rtol} must be in (0, 0.05]: the local integration error rtol*eta has to stay well "
                         "inside eta/2 for the nearest grid point to be related to the true xi_bar(tau).")
    U, mu = _validate_inputs(system, mu, inputs)
    k = U.shape[0]
    linear = bool(getattr(system, "is_linear", False))
    if chunk_size is not None:
        chunk_size = int(chunk_size)
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be a positive number of states, got {chunk_size}.")
    cs = chunk_size or _default_chunk(k, linear)
    budget = int(memory_budget) if memory_budget is not None else available_memory() // 2
    est = estimate_memory(D, eta, k, successors, linear, cs)
    if est > budget:
        _, shape, n_up, _ = _lattice(D, eta)
        e_fit = _eta_that_fits(D, eta, k, successors, linear, budget, cs)
        hint = f"eta >= {_round_up(e_fit):.4g} fits" if e_fit else "no eta <= span(D) fits"
        raise MemoryBudgetError(
            f"The abstraction on [D]_eta with eta={eta:g} has {n_up:,} states x {k} inputs and needs about "
            f"{est / 2**20:,.1f} MiB, over the memory budget of {budget / 2**20:,.1f} MiB; {hint} "
            f"(or fewer inputs, successors='nearest', or a larger memory_budget).")
    if not linear:
        _check_drift(system, U)
        f_into, _kind = drift_into(system)

    # ---- allocation ----
    grid = Grid(D, eta)
    N = grid.n_states
    idt = grid.index_dtype
    is_box = grid.is_box
    k_lo = np.array(grid.k_lo, dtype=np.int64)  # writable copies (the kernels' signatures)
    shape = np.array(grid.shape, dtype=np.int64)
    strides = np.array(grid.strides, dtype=np.int64)
    empty = np.zeros(1, dtype=np.int64)
    s2l = empty if is_box else np.array(grid.state_to_lattice, dtype=np.int64)
    l2s = empty if is_box else np.array(grid.lattice_to_state, dtype=np.int64)
    succ = np.empty((N, k), dtype=idt)
    chunks = _Chunks(N, cs, progress, f"S_q({getattr(system, 'name', 'system')})")
    n = system.n
    R_base = eta * (1.0 + GRID_TOL)
    indptr = indices = None

    if linear:
        Ad, Bd = _discretise(system, tau)
        C = _input_offsets(Bd, U)
        max_err, rigorous = _linear_error_bound(system, tau, Ad, Bd, C, U, grid)
        flow = flow_err = None
        _check_integration_error(system, eta, successors, max_err, rigorous, None, rtol)
        if successors == "nearest":
            def work(a, b):
                _k.linear_nearest_chunk(a, b, is_box, s2l, l2s, k_lo, shape, strides, eta, Ad, C, succ[a:b])

            chunks.run(work)
        else:
            indptr = np.zeros(N * k + 1, dtype=np.int64)
            Rc = np.full(min(cs, N) * k, R_base)
            Yc = np.empty((min(cs, N) * k, n))

            def work_count(a, b):
                p = (b - a) * k
                _k.linear_flow_chunk(a, b, is_box, s2l, k_lo, shape, eta, Ad, C, Yc[:p])
                _k.round_chunk(Yc[:p], eta, k_lo, shape, strides, is_box, l2s, succ[a:b].reshape(-1))
                cnt = np.empty(p, dtype=np.int64)
                _k.ball_count(Yc[:p], Rc[:p], eta, k_lo, shape, strides, is_box, l2s, cnt)
                np.cumsum(cnt, out=indptr[a * k + 1:b * k + 1])
                indptr[a * k + 1:b * k + 1] += indptr[a * k]

            chunks.run(work_count)
            indices = np.empty(int(indptr[-1]), dtype=idt)

            def work_fill(a, b):
                p = (b - a) * k
                _k.linear_flow_chunk(a, b, is_box, s2l, k_lo, shape, eta, Ad, C, Yc[:p])
                ip = indptr[a * k:b * k + 1] - indptr[a * k]
                _k.ball_fill(Yc[:p], Rc[:p], eta, k_lo, shape, strides, is_box, l2s, ip,
                             indices[indptr[a * k]:indptr[b * k]])

            _Chunks(N, cs, False, "").run(work_fill)
    else:
        flow = flow_err = None
        ctx = _nonlinear_setup(system, f_into, U, tau, eta, rtol, grid=grid)
        fkern = _k.get_fixed_grid_kernel()
        kern = _k.get_dp45_grid_kernel()
        H_fixed, n_fixed = ctx["H"], (0 if ctx["H"] is None else int(ctx["H"].size))
        rig, rlo, rhi, TAB, INBOX = ctx["rigargs"]
        TS, EXPC = ctx["TS"], ctx["EXPC"]
        atol, escape, h0, f_lanes = ctx["atol"], ctx["escape"], ctx["h0"], ctx["f_lanes"]
        cp = min(cs, N) * k
        Yc = np.empty((cp, n))
        Ec = np.empty(cp)
        Sc = np.empty(cp, dtype=np.int8)
        Nc = np.empty(cp, dtype=np.int64)
        Fc = np.empty(cp, dtype=np.int8)
        keep_all = successors == "all" or keep_flow
        margin = R_base if successors == "all" else 0.5 * eta  # reach of a row beyond the lattice
        cell_lo = k_lo * eta - margin
        cell_hi = (k_lo + shape - 1) * eta + margin
        if keep_all:
            Y_all = np.empty((N * k, n))
            E_all = np.empty(N * k)
        rng = np.random.default_rng(20240611)
        samp = {"X": [], "U": [], "Y": [], "E": []}
        stats = {"err": 0.0, "steps": 0, "escaped": 0, "fallback": 0, "left_region": 0}
        rigorous = ctx["plan"] is not None

        def work(a, b):
            p = (b - a) * k
            if n_fixed:
                fkern(f_lanes, a, b, is_box, s2l, k_lo, shape, eta, U, H_fixed, atol, escape,
                      Yc[:p], Ec[:p], Sc[:p], Nc[:p], Fc[:p], rig, rlo, rhi, TS, EXPC, INBOX)
                fb = np.flatnonzero(Fc[:p])
                if fb.size:
                    stats["fallback"] += int(fb.size)
                    Yf, Ef, Sf, Nf = _points(f_into, grid.points(a + fb // k), U[fb % k], tau, atol, h0, MAX_STEPS,
                                             escape, ctx["rigargs"], fb % k)
                    Yc[fb] = Yf
                    Ec[fb] = Ef
                    Sc[fb] = Sf
                    Nc[fb] = Nf
            else:
                kern(f_into, a, b, is_box, s2l, k_lo, shape, eta, U, tau, atol, h0, MAX_STEPS, escape,
                     Yc[:p], Ec[:p], Sc[:p], Nc[:p], rig, rlo, rhi, TAB, INBOX)
            st = Sc[:p]
            bad = np.flatnonzero((st == _k.ST_STEPS) | (st == _k.ST_NAN))
            if bad.size:
                q = int(bad[0])
                x = grid.points([a + q // k])[0]
                u = U[q % k]
                where = f"x={np.round(x, 6).tolist()}, u={np.round(u, 6).tolist()}"
                if st[q] == _k.ST_NAN:
                    raise ValueError(f"The drift returned NaN/inf (or an array of the wrong length) along the "
                                     f"trajectory from {where}; f must be finite wherever xi_bar goes within tau.")
                raise ValueError(f"The integration tolerance {atol:.3g} (rtol={rtol:g} x eta) could not be met within "
                                 f"{MAX_STEPS} steps for the trajectory from {where} (stiff or fast dynamics). "
                                 f"Use a larger rtol (<= 0.05), a smaller tau, or a larger eta.")
            rb = np.flatnonzero(st == _k.ST_BOUND)
            cap = ctx["rigargs"][0][1]
            for _ in range(4):
                if not rb.size:
                    break
                # a pair whose running bound grew past the cap: again with shorter steps
                cap *= 0.5
                rig2 = ctx["rigargs"][0].copy()
                rig2[1] = cap
                Yf, Ef, Sf, Nf = _points(f_into, grid.points(a + rb // k), U[rb % k], tau, atol, h0, MAX_STEPS,
                                         escape, (rig2,) + ctx["rigargs"][1:], rb % k)
                Yc[rb], Ec[rb], Sc[rb], Nc[rb] = Yf, Ef, Sf, Nf
                rb = rb[Sf == _k.ST_BOUND]
            if np.any(st == _k.ST_BOUND):
                q = int(np.flatnonzero(st == _k.ST_BOUND)[0])
                _check_integration_error(system, eta, successors, max(float(Ec[q]), 2.0 * ctx["allowance"]),
                                         True, ctx, rtol)
            # pairs that left the validated region have no bound: their successor is the sink
            # (Y = NaN -> -1), which the synthesis treats as losing
            lr = st == _k.ST_REGION
            if np.any(lr):
                stats["left_region"] += int(np.count_nonzero(lr))
                Ec[:p][lr] = 0.0
            # errors matter only where they could change the successor: trajectories that end
            # farther outside the lattice's cells than their error bound are sinks anyway
            Yp = Yc[:p]
            with np.errstate(invalid="ignore"):
                gap = np.max(np.maximum(np.maximum(cell_lo - Yp, Yp - cell_hi), 0.0), axis=1)
            ok = (st == _k.ST_OK) & (gap <= Ec[:p])
            stats["escaped"] += int(np.count_nonzero(st == _k.ST_ESCAPED))
            if np.any(ok):
                stats["err"] = max(stats["err"], float(Ec[:p][ok].max()))
            stats["steps"] = max(stats["steps"], int(Nc[:p].max()))
            _k.round_chunk(Yc[:p], eta, k_lo, shape, strides, is_box, l2s, succ[a:b].reshape(-1))
            if not rigorous:
                # validation sample of the estimate: the worst trajectory of the chunk and a few random ones
                okidx = np.flatnonzero(ok)
                if okidx.size:
                    pick = np.unique(np.concatenate([[okidx[np.argmax(Ec[:p][okidx])]],
                                                     rng.choice(okidx, size=min(8, okidx.size), replace=False)]))
                    samp["X"].append(grid.points(a + pick // k))
                    samp["U"].append(U[pick % k])
                    samp["Y"].append(Yc[pick].copy())
                    samp["E"].append(Ec[pick].copy())
            if keep_all:
                Y_all[a * k:b * k] = Yc[:p]
                E_all[a * k:b * k] = Ec[:p]

        chunks.run(work)
        LAST_BUILD_STATS.clear()
        LAST_BUILD_STATS.update(fixed_steps=n_fixed, fallback=stats["fallback"], pairs=N * k,
                                max_steps=stats["steps"], left_region=stats["left_region"],
                                rigorous=rigorous, setup_s=ctx["setup_s"], note=ctx["note"])
        if ctx["plan"] is not None:
            LAST_BUILD_STATS.update(contraction=ctx["plan"]["c"], norm=ctx["plan"]["name"],
                                    hmax=ctx["plan"]["hmax"], region=(ctx["plan"]["Rlo"].tolist(),
                                                                      ctx["plan"]["Rhi"].tolist()))
        if rigorous:
            max_err = float(stats["err"])
        else:
            max_err = _validate_flow(f_into, samp, stats["err"], tau, atol, h0, escape)
        _check_integration_error(system, eta, successors, max_err, rigorous, ctx, rtol)
        if successors == "all":
            R_all = R_base + E_all
            cnt = np.empty(N * k, dtype=np.int64)
            _k.ball_count(Y_all, R_all, eta, k_lo, shape, strides, is_box, l2s, cnt)
            indptr = np.zeros(N * k + 1, dtype=np.int64)
            np.cumsum(cnt, out=indptr[1:])
            del cnt
            indices = np.empty(int(indptr[-1]), dtype=idt)
            _k.ball_fill(Y_all, R_all, eta, k_lo, shape, strides, is_box, l2s, indptr, indices)
            del R_all
        if keep_flow:
            flow, flow_err = Y_all, E_all
        if keep_all:
            del Y_all, E_all

    for arr in (succ, indptr, indices):
        if arr is not None:
            arr.setflags(write=False)
    U.setflags(write=False)
    mem = succ.nbytes + grid.memory_bytes() + (0 if indptr is None else indptr.nbytes + indices.nbytes)
    return SymbolicModel(grid=grid, inputs=U, tau=tau, eta=eta, mu=mu, system_fingerprint=system.fingerprint(),
                         successors_mode=successors, successors=succ, post_indptr=indptr, post_indices=indices,
                         max_integration_error=float(max_err), build_time_s=time.perf_counter() - t_start,
                         memory_bytes=int(mem), integration_error_rigorous=bool(rigorous), flow=flow,
                         flow_error=flow_err)


def flow_points(system, tau, X, U, rtol=DEFAULT_RTOL, eta=1.0, h0=None, max_steps=MAX_STEPS):
    """Noise-free ``xi_bar_{x,u}(tau)`` from explicit points by the Dormand--Prince kernel.

    ``X`` is ``(P, n)``, ``U`` ``(P, m)``; returns ``(Y, err_sum, status, steps)`` with the
    per-trajectory sum of accepted local error estimates (tolerance ``rtol * eta`` per step).
    Status codes: 0 ok, 1 step limit, 2 non-finite drift, 3 escaped (``Y`` is NaN).
    """
    f_into, _ = drift_into(system)
    X = np.ascontiguousarray(X, dtype=np.float64)
    U = np.ascontiguousarray(np.broadcast_to(np.atleast_2d(U), (X.shape[0], system.m)), dtype=np.float64)
    atol = float(rtol) * float(eta)
    escape = 1e6 * (1.0 + system.D.sup_norm())
    if h0 is None:
        h0 = _pilot_step(f_into, system, U[:1], tau, atol, escape)
    return _points(f_into, X, U, tau, atol, h0, max_steps, escape)


def validated_flow(system, tau, eta, X, input_index, inputs, rtol=None):
    """Computed ``xi_bar(tau)`` from explicit points with the rigorous bound that :func:`abstract` uses.

    The same set-up as a build on ``[D]_eta x inputs`` (region, table, lock-step sequence; the
    pilot samples uniform points of D instead of grid points), the same kernels.

    Parameters
    ----------
    system : NonlinearSystem
    tau, eta : float
        As for :func:`abstract` (``eta`` fixes the allowance the steps are chosen for).
    X : (P, n) array
        Initial states.
    input_index : (P,) int array
        Row of ``inputs`` applied to each point.
    inputs : (k, m) array
        The input set ``U_q`` of the build.
    rtol : float, optional
        As for :func:`abstract`.

    Returns
    -------
    dict
        ``Y`` (P, n), ``bound`` (P,) (inf-norm; an estimate when ``rigorous`` is False), ``status``
        (P,) (0 ok, 3 escaped, 4 left the validated region: no bound, NaN), ``rigorous``, ``steps``
        (the lock-step sequence or None), ``plan`` (the bound's data or None), ``setup_s``.

    Raises
    ------
    ValueError
        Bad shapes or indices.
    """
    from stochabs_nb._kernels import abstraction as _k

    if getattr(system, "is_linear", False):
        raise ValueError("validated_flow integrates nonlinear systems; a linear system's flow is exact (A_d x + B_d u).")
    U = np.ascontiguousarray(np.asarray(inputs, dtype=np.float64).reshape(-1, system.m))
    X = np.ascontiguousarray(np.asarray(X, dtype=np.float64).reshape(-1, system.n))
    j = np.asarray(input_index, dtype=np.int64).reshape(-1)
    if j.shape[0] != X.shape[0] or np.any(j < 0) or np.any(j >= U.shape[0]):
        raise ValueError(f"input_index must hold one row index of inputs (0..{U.shape[0] - 1}) per point of X.")
    rtol = DEFAULT_RTOL if rtol is None else float(rtol)
    f_into, _ = drift_into(system)
    ctx = _nonlinear_setup(system, f_into, U, float(tau), float(eta), rtol, grid=None)
    rig, rlo, rhi, TAB, INBOX = ctx["rigargs"]
    P = X.shape[0]
    Y = np.empty_like(X)
    E = np.empty(P)
    S = np.zeros(P, dtype=np.int8)
    atol, escape, h0 = ctx["atol"], ctx["escape"], ctx["h0"]
    if ctx["H"] is not None:
        order = np.argsort(INBOX[j], kind="stable")
        Xo, Uo, jo = X[order], np.ascontiguousarray(U[j[order]]), j[order]
        Yo = np.empty_like(Xo)
        Eo = np.empty(P)
        Fo = np.empty(P, dtype=np.int8)
        _k.get_fixed_points_kernel()(ctx["f_lanes"], np.ascontiguousarray(Xo), Uo, ctx["H"], float(atol),
                                     float(escape), Yo, Eo, Fo, rig, rlo, rhi, ctx["TS"], ctx["EXPC"],
                                     np.ascontiguousarray(INBOX[jo]))
        Y[order], E[order] = Yo, Eo
        fb = order[np.flatnonzero(Fo)]
    else:
        fb = np.arange(P)
    if fb.size:
        Yf, Ef, Sf, _ = _points(f_into, X[fb], U[j[fb]], tau, atol, h0, MAX_STEPS, escape, ctx["rigargs"], j[fb])
        Y[fb], E[fb], S[fb] = Yf, Ef, Sf
    if ctx["plan"] is None:
        E = E * 1.0  # embedded estimates (no bound): see ``rigorous``
    return dict(Y=Y, bound=E, status=S, rigorous=ctx["plan"] is not None, steps=ctx["H"], plan=ctx["plan"],
                setup_s=ctx["setup_s"], fallback=int(fb.size))


def _rig_off():
    """Kernel arguments ``(rig, rlo, rhi, TAB, INBOX)`` that switch the rigorous bound off."""
    return (_rig_vector(None), np.full(1, -np.inf), np.full(1, np.inf), np.zeros((1, 1, 1)),
            np.zeros(1, dtype=np.int64))


def _points(f_into, X, U, tau, atol, h0, max_steps, escape, rigargs=None, jidx=None):
    """The adaptive kernel from explicit points; ``rigargs = (rig, rlo, rhi, TAB, INBOX)`` with ``INBOX``
    indexed by ``jidx`` (the input index of every point), else the bound is off."""
    from stochabs_nb._kernels import abstraction as _k

    X = np.array(X, dtype=np.float64, order="C")  # writable, contiguous (the kernel's signature)
    U = np.array(U, dtype=np.float64, order="C")
    P, n = X.shape
    Y = np.empty((P, n))
    E = np.empty(P)
    S = np.empty(P, dtype=np.int8)
    Ns = np.empty(P, dtype=np.int64)
    if rigargs is None:
        rig, rlo, rhi, TAB, _ = _rig_off()
        ib = np.zeros(P, dtype=np.int64)
    else:
        rig, rlo, rhi, TAB, INBOX = rigargs
        ib = np.ascontiguousarray(INBOX[np.asarray(jidx, dtype=np.int64)], dtype=np.int64)
    _k.get_dp45_points_kernel()(f_into, X, U, float(tau), float(atol), float(h0), int(max_steps), float(escape),
                                Y, E, S, Ns, rig, rlo, rhi, TAB, ib)
    return Y, E, S, Ns


def _pilot_step(f_into, system, U, tau, atol, escape):
    """Initial step for the kernels: ``tau / median(steps)`` over a few sample trajectories."""
    X, UU = _sample_points(system, U, 8)
    X, UU = X[:64], UU[:64]
    _, _, S, Ns = _points(f_into, X, UU, tau, atol, tau, MAX_STEPS, escape)
    good = Ns[(S == 0) & (Ns > 0)]
    if good.size == 0:
        return tau / 16.0
    return float(min(tau, 1.5 * tau / np.median(good)))


#: diagnostics of the last nonlinear build: ``fixed_steps`` (0: adaptive kernel only),
#: ``fallback`` (pairs recomputed by the adaptive kernel), ``pairs``, ``max_steps``
LAST_BUILD_STATS: dict = {}


def _pilot_fixed(f_into, f_lanes, grid, U, tau, atol, h0, escape, n_sample=4096, max_fallback=0.002, sampler=None):
    """Step sequence ``H`` (summing to ``tau``) of the lock-step kernel, or ``None`` (adaptive kernel only).

    The sequence is built by integrating a random sample of ``(state, input)`` pairs in lock
    step with one shared, error-controlled step: a step is taken when the largest embedded
    estimate over the sample is at most ``target = safety * atol`` (same step-size rule as
    :func:`~stochabs_nb._abstraction_kernels._dp45`, exponent 1/4).  Then a second, independent
    sample is integrated with ``H``; if more than ``max_fallback`` of it would fall back to the
    adaptive kernel (a step's estimate above ``atol``, NaN, escape), ``safety`` is halved and the
    sequence rebuilt (at most 4 times).  Soundness does not depend on ``H``: every pair with a
    step over ``atol`` is recomputed by the adaptive kernel.
    """
    from stochabs_nb._kernels import abstraction as _k

    rng = np.random.default_rng(7)
    fk0 = _k.get_fixed_points_kernel()
    off = _rig_off()

    def fk(fl, X, Uu, H, atol_, escape_, Y, E, F):
        fk0(fl, X, Uu, H, atol_, escape_, Y, E, F, *off[:4], np.ones((1, len(H), 1)), np.zeros(X.shape[0], dtype=np.int64))

    def sample():
        if sampler is not None:
            X_, U_, _ = sampler(rng, n_sample)
            return X_, U_
        N, k = grid.n_states, U.shape[0]
        pairs = rng.choice(N * k, size=min(n_sample, N * k), replace=False)
        return (np.ascontiguousarray(grid.points(pairs // k), dtype=np.float64),
                np.ascontiguousarray(U[pairs % k], dtype=np.float64))

    Xa, Ua = sample()
    Xb, Ub = sample()
    Y = np.empty_like(Xa)
    E = np.empty(Xa.shape[0])
    F = np.empty(Xa.shape[0], dtype=np.int8)
    safety = 0.5
    for _ in range(4):
        target = safety * atol
        X = Xa.copy()
        live = np.ones(X.shape[0], dtype=bool)
        H = []
        t = 0.0
        h = min(h0, tau)
        rejected = False
        while t < tau:
            last = t + h >= tau * (1.0 - 1e-15)
            if last:
                h = tau - t
            if len(H) >= MAX_STEPS or h < 1e-13 * tau:
                return None
            fk(f_lanes, X, Ua, np.array([h]), np.inf, float(escape), Y, E, F)
            fin = np.isfinite(E) & np.all(np.isfinite(Y), axis=1) & live
            err = float(E[fin].max()) if np.any(fin) else 0.0
            if err <= target:
                H.append(h)
                t = tau if last else t + h
                X[:] = np.where(fin[:, None], Y, X)
                live &= fin & (np.max(np.abs(Y), axis=1) <= escape)
                fac = 5.0 if err * 625.0 < target * 0.6561 else min(5.0, 0.9 * math.sqrt(math.sqrt(target / err)))
                fac = max(fac, 0.2)
                hn = h * fac
                h = min(hn, h) if rejected else hn
                rejected = False
            else:
                h *= max(0.2, 0.9 * math.sqrt(math.sqrt(target / err)))
                rejected = True
        H = np.array(H, dtype=np.float64)
        # the steps must add up to tau exactly as the adaptive kernel's do (t = tau on the last)
        Yb = np.empty_like(Xb)
        Eb = np.empty(Xb.shape[0])
        Fb = np.empty(Xb.shape[0], dtype=np.int8)
        fk(f_lanes, Xb, Ub, H, float(atol), float(escape), Yb, Eb, Fb)
        if np.count_nonzero(Fb) <= max_fallback * Fb.size:
            return H
        safety *= 0.5
    return None


def _validate_flow(f_into, samp, err_max, tau, atol, h0, escape):
    """A posteriori global-error check: re-integrate the sample with a 1000x tighter tolerance.

    Returns ``max(1, c_hat) * err_max`` joined with the largest measured error, where ``c_hat``
    is the largest ratio of measured global error to the trajectory's sum of local estimates.
    """
    if not samp["X"]:
        return float(err_max)
    X = np.ascontiguousarray(np.concatenate(samp["X"]))
    U = np.ascontiguousarray(np.concatenate(samp["U"]))
    Y = np.concatenate(samp["Y"])
    E = np.concatenate(samp["E"])
    Yf, _, S, _ = _points(f_into, X, U, tau, atol * 1e-3, h0 / 4.0, 20 * MAX_STEPS, escape)
    ok = S == 0
    if not np.any(ok):
        return float(err_max)
    d = np.max(np.abs(Y[ok] - Yf[ok]), axis=1)
    c_hat = float(np.max(d / np.maximum(E[ok], 1e-3 * atol)))
    return float(max(max(1.0, c_hat) * err_max, d.max()))


# ----------------------------------------------------------------------------------------------
# the rigorous integration error: set-up of a build, refusal, and the linear rounding bound
# ----------------------------------------------------------------------------------------------
#: the lock-step step sequence is refined until the largest bound over a sample of pairs is at most
#: this fraction of the allowance (the rest is margin for the pairs outside the sample)
_SAMPLE_FRACTION = 0.7
#: relative widening of the sampled trajectories' hull that becomes the validated region
_REGION_MARGIN = 0.1


def _split_steps(H, hcap, m=1):
    """Every step of ``H`` cut into ``max(m, ceil(h / hcap))`` equal pieces (the last piece closes the step)."""
    out = []
    for h in H:
        q = max(int(m), int(math.ceil(h / hcap * (1 + 1e-12))))
        piece = h / q
        out.extend([piece] * (q - 1))
        out.append(h - piece * (q - 1))
    return np.array(out, dtype=np.float64)


def _nonlinear_setup(system, f_into, U, tau, eta, rtol, grid=None):
    """Everything the nonlinear kernels need: tolerances, the lock-step sequence and the rigorous bound's data.

    The sample pairs come from ``grid`` (a build) or from uniform points of D (:func:`validated_flow`).
    Returns a dict (keys used by :func:`abstract` and :func:`validated_flow`).
    """
    from stochabs_nb._kernels import abstraction as _k
    from stochabs_nb.analysis.design import integration_error_allowance

    t0 = time.perf_counter()
    D = system.D
    n, k = system.n, U.shape[0]
    atol = rtol * eta
    escape = 1e6 * (1.0 + D.sup_norm())
    h0 = _pilot_step(f_into, system, U, tau, atol, escape)
    f_lanes = drift_lanes(system)

    def sampler(rng, size):
        if grid is not None:
            N = grid.n_states
            pairs = rng.choice(N * k, size=min(size, N * k), replace=False)
            j = pairs % k
            X = grid.points(pairs // k)
        else:
            X = D.sample(size, rng)
            j = rng.integers(0, k, size=X.shape[0])
        return (np.ascontiguousarray(X, dtype=np.float64), np.ascontiguousarray(U[j], dtype=np.float64),
                np.asarray(j, dtype=np.int64))

    H = None
    if f_lanes is not None:
        H = _pilot_fixed(f_into, f_lanes, grid, U, tau, atol, h0, escape, sampler=sampler)
    allow = integration_error_allowance(system, eta)
    plan, note = None, ""
    try:
        plan, H, hcap = _rigorous_for(system, f_into, f_lanes, U, tau, atol, h0, escape, H, allow, sampler)
    except _NotEnclosable as exc:
        note = (f"the drift is outside what the interval arithmetic encloses ({exc}); the integration error is "
                "an estimate")
    ctx = dict(atol=atol, escape=escape, h0=h0, f_lanes=f_lanes, H=H, plan=plan, note=note, allowance=allow)
    if plan is None:
        off = _rig_off()
        ctx["rigargs"] = off[:4] + (np.zeros(k, dtype=np.int64),)
        ctx["TS"] = np.zeros((1, 1 if H is None else len(H), 1))
        ctx["EXPC"] = np.ones((1, 1 if H is None else len(H), 1))
    else:
        rig = _rig_vector(plan, 0.0 if H is None else _time_shift(plan, H, tau))
        rig[1] = hcap
        ctx["rigargs"] = (rig, plan["Rlo"].copy(), plan["Rhi"].copy(), plan["tab"], plan["inbox"])
        if H is None:
            ctx["TS"], ctx["EXPC"] = np.zeros((1, 1, 1)), np.ones((1, 1, 1))
        else:
            ctx["TS"], ctx["EXPC"] = _step_tables(plan, H)
    ctx["setup_s"] = time.perf_counter() - t0
    return ctx


def _sample_hull(f_into, X, Uu, tau, atol, h0, escape, times=16):
    """Bounding box of the sample trajectories at ``tau * i / times`` (adaptive kernel), or None."""
    lo = X.min(axis=0)
    hi = X.max(axis=0)
    for i in range(1, times + 1):
        Y, _, S, _ = _points(f_into, X, Uu, tau * i / times, atol, h0, MAX_STEPS, escape)
        good = (S == 0) & np.all(np.isfinite(Y), axis=1)
        if np.any(good):
            lo = np.minimum(lo, Y[good].min(axis=0))
            hi = np.maximum(hi, Y[good].max(axis=0))
    return lo, hi


def _rigorous_for(system, f_into, f_lanes, U, tau, atol, h0, escape, H, allow, sampler):
    """``(plan, H, hcap)``: the bound's data for this build and the (refined) lock-step sequence.

    The region is the hull of a sample of trajectories (and of D), widened by ``_REGION_MARGIN``;
    the table is built for steps up to ``hmax`` (the pilot's largest step, reduced until the
    a-priori enclosures validate); then the lock-step sequence (or, without one, the adaptive
    kernel's step cap ``hcap``) is refined until the largest bound over a second sample is at most
    ``_SAMPLE_FRACTION * allow``.  Plans are cached on the system (same inputs, region, steps).
    """
    from stochabs_nb._kernels import abstraction as _k

    n, k = system.n, U.shape[0]
    rng = np.random.default_rng(20251216)
    X, Uu, j = sampler(rng, 1024)
    corners = np.concatenate([b.vertices() for b in system.D.boxes])
    Xc = np.repeat(corners, k, axis=0)
    Uc = np.tile(U, (corners.shape[0], 1))
    Xs = np.ascontiguousarray(np.concatenate([X, Xc]))
    Us = np.ascontiguousarray(np.concatenate([Uu, Uc]))
    lo, hi = _sample_hull(f_into, Xs, Us, tau, atol, h0, escape)
    Dlo = np.min([b.lo for b in system.D.boxes], axis=0)
    Dhi = np.max([b.hi for b in system.D.boxes], axis=0)
    lo, hi = np.minimum(lo, Dlo), np.maximum(hi, Dhi)
    span = np.maximum(hi - lo, 1e-3 * (1.0 + np.abs(hi) + np.abs(lo)))
    bcap = float(allow)
    Rlo = _round_out(lo - _REGION_MARGIN * span - 4 * bcap, -1)
    Rhi = _round_out(hi + _REGION_MARGIN * span + 4 * bcap, 1)
    # half the pilot's longest step: smaller a-priori enclosures, hence tighter rates and remainders
    hmax = 0.5 * float(np.max(H)) if H is not None else float(min(tau, 1.5 * h0))
    plan = None
    cells = _CELLS.get(n, 3)
    if allow >= 1e-3 * float(np.max(span)):
        cells = max(2, cells // 2)  # a loose allowance: a coarser (4x cheaper) table suffices
    for _ in range(8):
        plan = _cached_plan(system, U, Rlo, Rhi, hmax, bcap, tau, cells)
        if plan["ok"]:
            break
        hmax *= 0.7
    if not plan["ok"]:
        raise _NotEnclosable(f"the a-priori enclosures of the flow did not validate for steps down to {hmax:.3g}")
    # refine the steps on a second sample
    Xb, Ub, jb = sampler(rng, 2048)
    order = np.argsort(plan["inbox"][jb], kind="stable")
    Xb, Ub, jb = Xb[order], Ub[order], jb[order]
    target = _SAMPLE_FRACTION * allow
    rig0 = _rig_vector(plan)
    fk = _k.get_fixed_points_kernel()
    ib = np.ascontiguousarray(plan["inbox"][jb])
    if H is not None:
        # candidates, cheapest first: cap the longest steps (the local error grows like h^6), then split all
        hm = plan["hmax"]
        cands = [_split_steps(H, hm * f) for f in (1.0, 0.85, 0.72, 0.6, 0.5, 0.42, 0.35)]
        cands += [_split_steps(H, hm * 0.35, m) for m in (2, 3, 4, 6, 8, 12, 16, 24, 32)]
        for Hm in cands:
            if Hm.size > MAX_STEPS:
                break
            rig = rig0.copy()
            rig[11] = _time_shift(plan, Hm, tau)
            TS, EXPC = _step_tables(plan, Hm)
            Y = np.empty_like(Xb)
            E = np.empty(Xb.shape[0])
            F = np.empty(Xb.shape[0], dtype=np.int8)
            fk(f_lanes, Xb, Ub, Hm, float(atol), float(escape), Y, E, F, rig, plan["Rlo"], plan["Rhi"], TS, EXPC, ib)
            fb = np.flatnonzero(F)
            if fb.size:
                _, Ef, Sf, _ = _points(f_into, Xb[fb], Ub[fb], tau, atol, h0, MAX_STEPS, escape,
                                       (rig, plan["Rlo"], plan["Rhi"], plan["tab"], plan["inbox"]), jb[fb])
                E[fb] = np.where((Sf == _k.ST_OK) | (Sf == _k.ST_BOUND), Ef, 0.0)
            if float(np.max(E)) <= target and fb.size <= 0.01 * Xb.shape[0]:
                break
        # the adaptive kernel (pairs the lock-step kernel flags) gets a step cap that meets the target
        # on the same sample
        H = Hm
        hcap = min(plan["hmax"], float(np.max(Hm)))
    else:
        hcap = plan["hmax"]
    for _ in range(12):
        rig = rig0.copy()
        rig[1] = hcap
        _, E, S, _ = _points(f_into, Xb, Ub, tau, atol, h0, MAX_STEPS, escape,
                             (rig, plan["Rlo"], plan["Rhi"], plan["tab"], plan["inbox"]), jb)
        if float(np.max(np.where((S == _k.ST_OK) | (S == _k.ST_BOUND), E, 0.0))) <= target:
            break
        hcap *= 0.7
    return plan, H, hcap


#: plans by drift identity (see :func:`_cached_plan`); a few entries, oldest dropped first
_PLAN_CACHE: dict = {}


def _drift_key(f):
    """Identity of a drift for the plan cache: the function object, its code, constants, and the numeric
    values of the globals and closure cells it reads (a changed parameter gives another key)."""
    code = getattr(f, "__code__", None)
    parts = [id(f)]
    if code is not None:
        parts += [code.co_code, repr(code.co_consts)]
        g = getattr(f, "__globals__", {})
        for nm in code.co_names:
            v = g.get(nm)
            if isinstance(v, (int, float, complex, np.number)):
                parts.append((nm, repr(v)))
            elif isinstance(v, np.ndarray):
                parts.append((nm, v.tobytes()))
        for c in getattr(f, "__closure__", None) or ():
            try:
                v = c.cell_contents
            except ValueError:
                continue
            if isinstance(v, (int, float, complex, np.number)):
                parts.append(repr(v))
            elif isinstance(v, np.ndarray):
                parts.append(v.tobytes())
    return hashlib.sha256(repr(parts).encode()).hexdigest()


def _cached_plan(system, U, Rlo, Rhi, hmax, bcap, tau, cells):
    key = (_drift_key(system.f_user), system.n, U.tobytes(), Rlo.tobytes(), Rhi.tobytes(), float(hmax), float(bcap),
           float(tau), int(cells))
    hit = _PLAN_CACHE.get(key)
    if hit is not None and hit[0] is system.f_user:
        return hit[1]
    plan = _rigorous_plan(system.f_user, system.n, U, Rlo, Rhi, hmax, bcap, tau, cells=cells)
    if len(_PLAN_CACHE) >= 32:
        _PLAN_CACHE.pop(next(iter(_PLAN_CACHE)))
    _PLAN_CACHE[key] = (system.f_user, plan)  # the function is kept alive: its id cannot be reused
    return plan


def _round_out(v, direction):
    """``v`` rounded outward to 3 significant digits (a stable region, so that plans can be cached)."""
    v = np.asarray(v, dtype=float)
    out = np.empty_like(v)
    for i, x in enumerate(v):
        if x == 0:
            out[i] = 0.0
            continue
        e = 10.0 ** (math.floor(math.log10(abs(x))) - 2)
        out[i] = (math.ceil(x / e) if direction > 0 else math.floor(x / e)) * e
    return out


def _check_integration_error(system, eta, successors, max_err, rigorous, ctx, rtol):
    """Refuse a build whose integration error breaks the design's assumption (see :func:`abstract`)."""
    from stochabs_nb.analysis.design import LINEAR_INTEGRATION_FRACTION, NONLINEAR_INTEGRATION_FRACTION, integration_error_allowance

    linear = bool(getattr(system, "is_linear", False))
    what = ("rigorous rounding bound" if linear else "rigorous bound") if rigorous else "estimate"
    if not linear and not rigorous and ctx is not None and ctx.get("note"):
        what += f" ({ctx['note']})"
    if successors == "nearest":
        allow = integration_error_allowance(system, eta)
        frac = LINEAR_INTEGRATION_FRACTION if linear else NONLINEAR_INTEGRATION_FRACTION
        if not (max_err <= allow):
            fix = ("Use a larger eta (the allowance scales with it) or successors='all' (radius eta plus the "
                   "per-pair bound)." if linear else
                   f"Use a shorter tau, a larger eta, a smaller rtol (now {rtol:g}) or successors='all' (radius eta "
                   "plus the per-pair bound).")
            raise ValueError(
                f"The integration error {what} {max_err:.3g} of xi_bar(tau) exceeds what the design assumes for "
                f"successors='nearest': at most integration_error_allowance = {frac:g} x eta = {allow:.3g} (the "
                f"transition radius is eta/2 plus this allowance; docs/integration_error.md). {fix}")
    elif not (max_err <= MAX_ERROR_FRACTION * eta):
        raise ValueError(
            f"The integration error {what} {max_err:.3g} exceeds eta/4 = {eta / 4:.3g} (successors='all' uses the "
            f"radius eta plus the per-pair bound; above eta/4 the relation is too coarse): lower rtol (now {rtol:g}), "
            "shorten tau or use a larger eta.")


def _linear_error_bound(system, tau, Ad, Bd, C, U, grid):
    """``(bound, rigorous)``: a bound of ``|computed A_d x + c_j - (e^{A tau} x + B_d u_j)|_inf`` over the grid.

    The exact ``e^{M tau}`` of the augmented matrix is enclosed in mpmath interval arithmetic
    (scaling and squaring of a Taylor polynomial with its remainder bound), so the bound covers the
    error of ``scipy.linalg.expm`` and the rounding of the kernel's sums (standard model,
    ``gamma_j = j u / (1 - j u)``).  Falls back to the former estimate (``rigorous=False``) if
    the enclosure fails.
    """
    n, m = system.n, system.m
    u = _UNIT
    key = (np.asarray(system.A, dtype=float).tobytes(), np.asarray(system.B, dtype=float).tobytes(), float(tau))
    Eenc = _EXPM_CACHE.get(key)
    if Eenc is None:
        try:
            Eenc = _expm_enclosure(system.A, system.B, tau)
        except Exception:  # noqa: BLE001 - a failed enclosure only loses rigour
            Eenc = None
        if Eenc is not None:
            if len(_EXPM_CACHE) >= 64:
                _EXPM_CACHE.pop(next(iter(_EXPM_CACHE)))
            _EXPM_CACHE[key] = Eenc
    Xmax = np.max(np.abs(np.array([np.asarray(grid.k_lo), np.asarray(grid.k_lo) + np.asarray(grid.shape) - 1],
                                  dtype=float)), axis=0) * grid.eta * (1 + 2 * u)
    Umax = np.max(np.abs(U), axis=0) if m else np.zeros(0)
    absA = np.abs(Ad)
    if Eenc is None:
        scale = np.max(np.sum(absA, axis=1)) * system.D.sup_norm() + float(np.max(np.abs(C)))
        return float(4.0 * (n + 2) * np.finfo(float).eps * scale), False
    lo, hi = Eenc
    dAd = np.maximum(np.abs(Ad - lo[:n, :n]), np.abs(hi[:n, :n] - Ad))
    dBd = np.maximum(np.abs(Bd - lo[:n, n:]), np.abs(hi[:n, n:] - Bd)) if m else np.zeros((n, 0))
    g = lambda j: j * u / (1 - j * u)  # noqa: E731
    absC = np.max(np.abs(C), axis=0)
    err = (dAd @ Xmax + (dBd @ Umax if m else 0.0) + g(n + 1) * (absA @ Xmax + absC)
           + (g(2 * m) * (np.abs(Bd) @ Umax) if m else 0.0))
    return float(_up(np.max(err) * (1 + 1e-9) + 1e-300)), True


#: interval enclosures of e^{M tau} by (A, B, tau) (about 0.1 s each in mpmath)
_EXPM_CACHE: dict = {}


def _expm_enclosure(A, B, tau, prec=113):
    """Interval enclosure ``(lo, hi)`` (float arrays) of ``exp([[A, B], [0, 0]] tau)`` (mpmath ``iv``)."""
    from mpmath import iv

    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    n, m = A.shape[0], B.shape[1]
    d = n + m
    Mf = np.zeros((d, d))
    Mf[:n, :n] = A
    Mf[:n, n:] = B
    old = iv.prec
    iv.prec = prec
    try:
        t = iv.mpf(float(tau))
        nrm = float(np.max(np.sum(np.abs(Mf), axis=1))) * float(tau)
        s = max(0, int(math.ceil(math.log2(max(nrm, 1e-300) / 0.25)))) if nrm > 0.25 else 0
        scale = iv.mpf(2) ** (-s)
        X = iv.matrix(d, d)
        for i in range(d):
            for j in range(d):
                X[i, j] = iv.mpf(float(Mf[i, j])) * t * scale
        K = 24
        T = iv.eye(d)
        term = iv.eye(d)
        for q in range(1, K + 1):
            term = term * X / q
            T = T + term
        # remainder: ||sum_{q > K} X^q / q!||_inf <= r^{K+1} / (K+1)! / (1 - r / (K+2)),  r = ||X||_inf
        r = max(sum(float(abs(X[i, j]).b) for j in range(d)) for i in range(d)) * (1 + 1e-12)
        rem = r ** (K + 1) / math.factorial(K + 1) / (1 - r / (K + 2)) * (1 + 1e-9)
        for i in range(d):
            for j in range(d):
                T[i, j] = T[i, j] + iv.mpf([-rem, rem])
        for _ in range(s):
            T = T * T
        lo = np.array([[float(T[i, j].a) for j in range(d)] for i in range(d)])
        hi = np.array([[float(T[i, j].b) for j in range(d)] for i in range(d)])
        lo, hi = _dn(lo), _up(hi)
    finally:
        iv.prec = old
    return lo, hi


# ----------------------------------------------------------------------------------------------
# the paper's grids
# ----------------------------------------------------------------------------------------------
def case_report(case, **kw) -> dict:
    """Build the abstraction of the paper's grid for a case study and report on it.

    Parameters
    ----------
    case : stochabs_nb.cases.Case or str
        ``"pendulum"`` (tau = 3, eta = 0.003288, [U]_0.5: 609^2 = 370881 states x 7 inputs)
        or ``"dc-motor"`` (tau = 0.01, eta = 0.01, [U]_0.1: 1001^2 = 1002001 states x 11 inputs).
    **kw
        Overrides ``tau``, ``eta``, ``mu`` and any keyword of :func:`abstract`
        (``successors``, ``progress``, ``memory_budget``, ``rtol``, ``chunk_size``).

    Returns
    -------
    dict
        ``case, system, n_states, n_inputs, n_pairs, tau, eta, mu, successors_mode, index_dtype,
        build_time_s, memory_bytes, max_integration_error, integration_error_rigorous,
        integration_error_allowance, out_of_domain, out_of_domain_fraction,
        published_n_states, published_n_inputs, matches_published, pessoa_time_s,
        speedup_vs_pessoa, threads, model (the SymbolicModel), note``.
    """
    import numba

    from stochabs_nb.analysis.design import integration_error_allowance
    from stochabs_nb.studies.cases import get_case

    if isinstance(case, str):
        case = get_case(case)
    grid = dict(PAPER_GRIDS.get(case.name, {"tau": case.params["tau"], "eta": case.params["eta"],
                                            "mu": case.params.get("mu")}))
    for key in ("tau", "eta", "mu"):
        if key in kw:
            grid[key] = kw.pop(key)
    model = abstract(case.system, grid["tau"], grid["eta"], grid["mu"], **kw)
    ood = int(np.count_nonzero(model.successors < 0))
    pub = case.published
    pt = pub.get("abstraction_time_s")
    return {
        "case": case.name,
        "system": getattr(case.system, "name", ""),
        "n_states": model.n_states,
        "n_inputs": model.n_inputs,
        "n_pairs": model.n_states * model.n_inputs,
        "tau": model.tau,
        "eta": model.eta,
        "mu": model.mu,
        "successors_mode": model.successors_mode,
        "index_dtype": str(model.successors.dtype),
        "build_time_s": model.build_time_s,
        "memory_bytes": int(model.memory_bytes),
        "max_integration_error": model.max_integration_error,
        "integration_error_rigorous": bool(model.integration_error_rigorous),
        "integration_error_allowance": integration_error_allowance(case.system, model.eta),
        "out_of_domain": ood,
        "out_of_domain_fraction": ood / max(1, model.successors.size),
        "published_n_states": pub.get("n_states"),
        "published_n_inputs": pub.get("n_inputs"),
        "matches_published": (pub.get("n_states") == model.n_states and pub.get("n_inputs") == model.n_inputs),
        "pessoa_time_s": pt,
        "speedup_vs_pessoa": (pt / model.build_time_s) if pt else None,
        "threads": int(numba.get_num_threads()),
        "model": model,
        "note": ("Pessoa's time was measured by the paper's authors on a 2 GHz Core i7 laptop; this build ran on "
                 "this machine (different hardware). Build time includes any first-use compilation."),
    }


def format_case_report(d: dict) -> str:
    """Human-readable text of a :func:`case_report` dict."""
    lines = [
        f"Symbolic model S_q(Sigma) (eq T2) of the {d['case']} case study",
        f"  grid           : tau = {d['tau']:g}, eta = {d['eta']:g}, mu = {d['mu']}",
        f"  states         : {d['n_states']:,}"
        + (f"   (paper: {d['published_n_states']:,})" if d.get("published_n_states") else ""),
        f"  inputs         : {d['n_inputs']}"
        + (f"   (paper: {d['published_n_inputs']})" if d.get("published_n_inputs") else ""),
        f"  pairs          : {d['n_pairs']:,}  (successors: {d['successors_mode']}, {d['index_dtype']})",
        f"  out of domain  : {d['out_of_domain']:,} pairs ({100 * d['out_of_domain_fraction']:.2f}%) -> sink -1",
        f"  max integration error : {d['max_integration_error']:.3g} ({d['max_integration_error'] / d['eta']:.2e} eta, "
        f"{'rigorous bound' if d.get('integration_error_rigorous') else 'estimate'}; the design allows "
        f"{d.get('integration_error_allowance', float('nan')):.3g}, docs/integration_error.md)",
        f"  time           : {d['build_time_s']:.3f} s on {d['threads']} threads",
        f"  memory         : {d['memory_bytes'] / 2**20:.1f} MiB",
    ]
    if d.get("pessoa_time_s"):
        lines.append(f"  Pessoa (paper) : {d['pessoa_time_s']:g} s -> {d['speedup_vs_pessoa']:.0f}x faster "
                     "(different hardware)")
    return "\n".join(lines)
