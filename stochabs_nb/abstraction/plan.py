"""Planning a build of ``S_q(Sigma)``: the checks of the arguments, the lattice count and the memory budget.

Everything here runs before any large allocation: :func:`plan_build` validates ``tau``, ``eta``, ``successors``,
``rtol``, the inputs and the chunk size, counts ``[D]_eta`` without building it and refuses (``MemoryBudgetError``)
a build whose :func:`estimate_memory` exceeds the budget, with an ``eta`` that fits.  :func:`check_integration_error`
is the refusal rule of a built flow (the design's allowance, :mod:`stochabs_nb.analysis.design`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple, Optional

import numba
import numpy as np
from tqdm.auto import tqdm

from stochabs_nb.analysis import design as _design
from stochabs_nb.core.memory import MemoryBudgetError, available_memory
from stochabs_nb.sets.boxes import Box, FiniteSet, as_set
from stochabs_nb.sets.grid import GRID_TOL, axis_range, index_dtype

__all__ = [
    "MemoryBudgetError",
    "BuildPlan",
    "plan_build",
    "estimate_memory",
    "check_integration_error",
    "DEFAULT_RTOL",
    "MAX_ERROR_FRACTION",
    "MAX_STEPS",
]

_MODES = ("nearest", "all")
#: default integration tolerance relative to eta (local error per step <= rtol * eta)
DEFAULT_RTOL = 1e-3

#: the build is refused when the estimated global integration error exceeds this fraction of eta
MAX_ERROR_FRACTION = 0.25

#: per-trajectory step limit of the Dormand--Prince kernel
MAX_STEPS = 50_000


@dataclass(frozen=True)
class BuildPlan:
    """The checked arguments of one build (:func:`plan_build`).

    Attributes
    ----------
    tau, eta : float
        Sampling time and state quantisation.
    mu : float or None
        Input quantisation as stored on the model.
    inputs : (k, m) float64 array
        ``U_q``.
    successors : {"nearest", "all"}
        Successor mode.
    rtol : float
        Integration tolerance relative to ``eta``.
    linear : bool
        Exact discretisation (linear system) or Dormand--Prince (nonlinear).
    chunk_states : int
        States per kernel call.
    budget, estimate : int
        The memory budget and the build's estimate (bytes).
    """

    tau: float
    eta: float
    mu: Optional[float]
    inputs: np.ndarray
    successors: str
    rtol: float
    linear: bool
    chunk_states: int
    budget: int
    estimate: int


def plan_build(
    system, tau, eta, mu=None, successors="nearest", inputs=None, memory_budget=None, rtol=None, chunk_size=None
) -> BuildPlan:
    """Check the arguments of :func:`~stochabs_nb.abstraction.abstract` and its memory estimate.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
        The system (its domain ``D``, input set ``U`` and linearity are read).
    tau, eta, mu, successors, inputs, memory_budget, rtol, chunk_size
        As for :func:`~stochabs_nb.abstraction.abstract`.

    Returns
    -------
    BuildPlan
        The checked values.

    Raises
    ------
    ValueError
        Bad ``tau`` / ``eta`` / ``mu`` / ``inputs`` / ``rtol`` / ``chunk_size`` / ``successors``
        (:class:`MemoryBudgetError` over the memory budget), with the messages of ``abstract``.
    """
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
        raise ValueError(
            f"eta={eta:g} exceeds span(D)={D.span:g}: [D]_eta is only defined for eta <= span(D) "
            f"(Section `II.A`). Choose eta <= {D.span:g}."
        )
    if successors not in _MODES:
        raise ValueError(f"successors must be 'nearest' or 'all', got {successors!r}.")
    if rtol is None:
        rtol = DEFAULT_RTOL
    rtol = float(rtol)
    if not (0 < rtol <= 0.05):
        raise ValueError(
            f"rtol={rtol} must be in (0, 0.05]: the local integration error rtol*eta has to stay well "
            "inside eta/2 for the nearest grid point to be related to the true xi_bar(tau)."
        )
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
            f"(or fewer inputs, successors='nearest', or a larger memory_budget)."
        )
    return BuildPlan(
        tau=tau,
        eta=eta,
        mu=mu,
        inputs=U,
        successors=successors,
        rtol=rtol,
        linear=linear,
        chunk_states=cs,
        budget=budget,
        estimate=int(est),
    )


def _lattice(D, eta):
    """``(k_lo, shape, n_states_upper, lattice_size)`` of ``[D]_eta`` without allocating anything."""
    ranges = [[axis_range(a, b, eta) for a, b in zip(bx.lo, bx.hi)] for bx in D.boxes]
    k_lo = np.min([[r[0] for r in rr] for rr in ranges], axis=0)
    k_hi = np.max([[r[1] for r in rr] for rr in ranges], axis=0)
    shape = np.maximum(k_hi - k_lo + 1, 0)
    lattice = int(np.prod(shape.astype(object)))
    per_box = sum(int(np.prod([max(r1 - r0 + 1, 0) for r0, r1 in rr], dtype=object)) for rr in ranges)
    return k_lo, shape, min(per_box, lattice), lattice


def estimate_memory(
    D,
    eta: float,
    n_inputs: int,
    successors: str = "nearest",
    is_linear: bool = True,
    chunk_states: Optional[int] = None,
) -> int:
    """Upper estimate (bytes) of what :func:`~stochabs_nb.abstraction.abstract` allocates for ``[D]_eta x U_q``.

    Counts the successor table, the lattice maps of a union of boxes, the chunk work arrays
    and, for ``successors="all"``, the CSR arrays with at most ``3^n + 1`` entries per pair
    (the stored flow of a nonlinear system included).

    Parameters
    ----------
    D : Box or BoxUnion
        The domain.
    eta : float
        State quantisation.
    n_inputs : int
        ``|U_q|``.
    successors : {"nearest", "all"}
        The successor mode of the build.
    is_linear : bool
        A linear system (exact discretisation) or a nonlinear one (Dormand--Prince work arrays).
    chunk_states : int, optional
        States per kernel call (default as in ``abstract``).

    Returns
    -------
    int
        Bytes.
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
        total += (pairs + 1) * 8 + pairs * (3**n + 1) * isz + cp * (8 * n + 16)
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
    return math.ceil(x / 10.0**e) * 10.0**e


def _default_chunk(n_inputs: int, is_linear: bool) -> int:
    pairs = (1 << 20) if is_linear else (1 << 16)
    return max(1, pairs // max(1, n_inputs))


def _validate_inputs(system, mu, inputs):
    if inputs is not None:
        U = np.asarray(inputs, dtype=float)
        if U.ndim == 1:
            U = U[:, None] if system.m == 1 else U[None, :]
        if U.ndim != 2 or U.shape[1] != system.m or U.shape[0] == 0:
            raise ValueError(
                f"inputs must be a non-empty (k, {system.m}) array of input values, got shape {np.shape(inputs)}."
            )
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
        raise ValueError(
            "U is a box: give the input quantisation mu (U_q = [U]_mu, mu <= span(U)), an explicit "
            "inputs=(k, m) array, or describe U as a FiniteSet (Remark remark5)."
        )
    mu = float(mu)
    if not np.isfinite(mu) or mu <= 0:
        raise ValueError(f"mu must be a positive number, got {mu}.")
    return np.array(system.input_grid(mu), dtype=np.float64, order="C"), mu


class _Chunks:
    """Chunk loop with a tqdm.auto progress bar for builds projected over ~1 s; Ctrl-C safe."""

    def __init__(self, n_states, chunk_states, progress, desc):
        self.n = n_states
        self.cs = chunk_states
        self.progress = progress
        self.desc = desc

    def run(self, work):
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
                        bar = tqdm(total=self.n, initial=b, desc=self.desc, unit="states", unit_scale=True, leave=False)
                elif bar is not None:
                    bar.update(b - a)
        finally:
            numba.set_parallel_chunksize(old)
            if bar is not None:
                bar.close()


class LatticeArgs:
    """The grid as the kernels take it: writable int64 copies of ``k_lo``, ``shape``, ``strides`` and the maps."""

    def __init__(self, grid):
        self.is_box = grid.is_box
        self.k_lo = np.array(grid.k_lo, dtype=np.int64)
        self.shape = np.array(grid.shape, dtype=np.int64)
        self.strides = np.array(grid.strides, dtype=np.int64)
        empty = np.zeros(1, dtype=np.int64)
        self.s2l = empty if self.is_box else np.array(grid.state_to_lattice, dtype=np.int64)
        self.l2s = empty if self.is_box else np.array(grid.lattice_to_state, dtype=np.int64)


def check_integration_error(system, eta, successors, max_err, rigorous, ctx, rtol):
    """Refuse a build whose integration error breaks the design's assumption.

    ``successors="nearest"``: at most :func:`stochabs_nb.analysis.design.integration_error_allowance`;
    ``"all"``: at most ``MAX_ERROR_FRACTION * eta`` (see :func:`~stochabs_nb.abstraction.abstract`).

    Parameters
    ----------
    system : System
        The system abstracted.
    eta : float
        State quantisation.
    successors : {"nearest", "all"}
        Successor mode.
    max_err : float
        The build's integration error (bound or estimate).
    rigorous : bool
        Whether ``max_err`` is a proved bound.
    ctx : dict or None
        The nonlinear set-up (its ``note`` says why a bound is an estimate).
    rtol : float
        The integration tolerance (quoted in the message).

    Returns
    -------
    None

    Raises
    ------
    ValueError
        When ``max_err`` exceeds what the design assumes.
    """
    linear = bool(getattr(system, "is_linear", False))
    what = ("rigorous rounding bound" if linear else "rigorous bound") if rigorous else "estimate"
    if not linear and not rigorous and ctx is not None and ctx.get("note"):
        what += f" ({ctx['note']})"
    if successors == "nearest":
        allow = _design.integration_error_allowance(system, eta)
        frac = _design.LINEAR_INTEGRATION_FRACTION if linear else _design.NONLINEAR_INTEGRATION_FRACTION
        if not (max_err <= allow):
            fix = (
                "Use a larger eta (the allowance scales with it) or successors='all' (radius eta plus the "
                "per-pair bound)."
                if linear
                else f"Use a shorter tau, a larger eta, a smaller rtol (now {rtol:g}) or successors='all' (radius eta "
                "plus the per-pair bound)."
            )
            raise ValueError(
                f"The integration error {what} {max_err:.3g} of xi_bar(tau) exceeds what the design assumes for "
                f"successors='nearest': at most integration_error_allowance = {frac:g} x eta = {allow:.3g} (the "
                f"transition radius is eta/2 plus this allowance; docs/integration_error.md). {fix}"
            )
    elif not (max_err <= MAX_ERROR_FRACTION * eta):
        raise ValueError(
            f"The integration error {what} {max_err:.3g} exceeds eta/4 = {eta / 4:.3g} (successors='all' uses the "
            f"radius eta plus the per-pair bound; above eta/4 the relation is too coarse): lower rtol (now {rtol:g}), "
            "shorten tau or use a larger eta."
        )


_check_integration_error = check_integration_error


class BuildResult(NamedTuple):
    """What a builder (:mod:`.linear`, :mod:`.nonlinear`) hands to :func:`~stochabs_nb.abstraction.abstract`."""

    successors: np.ndarray
    post_indptr: Optional[np.ndarray]
    post_indices: Optional[np.ndarray]
    max_error: float
    rigorous: bool
    flow: Optional[np.ndarray]
    flow_error: Optional[np.ndarray]
    stats: dict
