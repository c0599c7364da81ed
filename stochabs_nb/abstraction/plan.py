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

from stochabs_nb._kernels.flow import LANES as _LANES
from stochabs_nb.analysis import design as _design
from stochabs_nb.core import coerce as _c
from stochabs_nb.core import memory as _mem
from stochabs_nb.core.memory import MemoryBudgetError, available_memory  # noqa: F401 - re-exported
from stochabs_nb.sets.boxes import Box, FiniteSet, as_set
from stochabs_nb.sets.grid import GRID_TOL, Grid, axis_range, index_dtype
from stochabs_nb.sets.grid import count_points as _count_points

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

#: the largest integration error, as a fraction of eta, that the successor boxes' offset bound provides for
#: (the build itself refuses any error over the design's allowance, far below it)
MAX_ERROR_FRACTION = 0.25

#: per-trajectory step limit of the Dormand--Prince kernel
MAX_STEPS = 50_000

#: the step tolerance rtol * eta may not go below this multiple of sup|D| (about 500 ulps of the states' size):
#: below it no step's error estimate can be met, and every trajectory would run to MAX_STEPS first
_RTOL_FLOOR = 1e-13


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
    relation : {"boxes", "csr", "both"}
        How ``successors="all"`` stores its relation: implicit successor boxes
        (:class:`~stochabs_nb.abstraction.boxes.SuccessorBoxes`), the explicit CSR, or both (``"boxes"`` above
        8 dimensions is built as ``"csr"``); ``"boxes"`` for ``"nearest"``.

    References
    ----------
    The quantisation triple ``(tau, eta, mu)`` and the input set ``U_q`` of Equation (5.1) (``T2``) (with
    ``eta <= span(D)`` and ``mu <= span(U)`` as Section 2.1 (``II.A``) defines ``[B]_eta``).  Not from the paper: the
    successor mode, tolerance, chunking, relation storage and memory budget (design choices of the toolkit).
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
    relation: str = "boxes"


def plan_build(
    system,
    tau,
    eta,
    mu=None,
    successors="nearest",
    inputs=None,
    memory_budget=None,
    rtol=None,
    chunk_size=None,
    *,
    keep_flow=False,
    relation=None,
) -> BuildPlan:
    """Check the arguments of :func:`~stochabs_nb.abstraction.abstract` and its memory estimate.

    Everything is counted before anything that depends on the arguments is allocated: the states of
    ``[D]_eta`` and the inputs of ``U_q = [U]_mu`` are numbers here (Python ints, never arrays), and the
    estimate (:func:`estimate_memory`: successor table, lattice maps, chunk and kernel work arrays, CSR of
    ``"all"``, the stored flow) is checked against the budget (``memory_budget`` capped at the available
    memory) before ``U_q`` is built.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
        The system (its domain ``D``, input set ``U`` and linearity are read).
    tau, eta, mu, successors, inputs, memory_budget, rtol, chunk_size
        As for :func:`~stochabs_nb.abstraction.abstract`.
    keep_flow : bool
        As for :func:`~stochabs_nb.abstraction.abstract` (the stored flow enters the estimate).
    relation : {"boxes", "csr", "both"}, optional
        As for :func:`~stochabs_nb.abstraction.abstract` (default ``"boxes"``).

    Returns
    -------
    BuildPlan
        The checked values.

    Raises
    ------
    InputError
        Bad ``system`` / ``tau`` / ``eta`` (or ``eta > span(D)``) / ``mu`` (missing for a box U, or
        ``mu > span(U)``) / ``inputs`` (not a non-empty ``(k, m)`` array in U) / ``rtol`` (not in ``(0, 0.05]``, or
        finer than the floating-point resolution of a nonlinear build) / ``chunk_size`` / ``successors`` /
        ``relation`` / ``keep_flow``, naming it.
    MemoryBudgetError
        A build over the memory budget (``memory_budget`` capped at the available memory), refused before anything
        is allocated, with an ``eta`` or ``mu`` that fits.

    References
    ----------
    The quantisation ``(tau, eta, mu)`` of Equation (5.1) (``T2``), with ``[D]_eta`` and ``[U]_mu`` defined for
    ``eta <= span(D)``, ``mu <= span(U)`` (Section 2.1 (``II.A``)) and a finite ``U_q`` as Remark 5.6
    (``remark5``) allows.  Not from the paper: the memory estimate and budget (design choices of the toolkit).
    """
    system = _check_system(system)
    tau = _c.real(
        "tau", tau, positive=True, hint="tau is the sampling time of S_q(Sigma), a positive number such as 0.1."
    )
    D = system.D
    eta = _c.real(
        "eta",
        eta,
        positive=True,
        hint=f"eta is the state quantisation of [D]_eta: 0 < eta <= span(D) = {D.span:g}.",
    )
    if eta > D.span * (1 + GRID_TOL):
        raise _c.InputError(
            f"eta={eta:g} exceeds span(D)={D.span:g}: [D]_eta is only defined for eta <= span(D) "
            f"(Section `II.A`). Choose eta <= {D.span:g}."
        )
    successors = _mode(successors)
    rtol = _c.real("rtol", rtol, allow_none=True, hint="rtol is the integration tolerance relative to eta.")
    if rtol is None:
        rtol = DEFAULT_RTOL
    if not (0 < rtol <= 0.05):
        raise _c.InputError(
            f"rtol={rtol} must be in (0, 0.05]: the local integration error rtol*eta has to stay well "
            "inside eta/2 for the nearest grid point to be related to the true xi_bar(tau)."
        )
    chunk_size = _c.integer(
        "chunk_size", chunk_size, low=1, allow_none=True, hint="chunk_size is a number of states per kernel call."
    )
    keep_flow = _c.boolean("keep_flow", keep_flow)
    relation = _relation(relation, successors, D.dim)
    budget = _mem.budget(memory_budget)
    linear = bool(system.is_linear)
    n_states, n_upper = _state_count(D, eta)
    U, mu, k = _count_inputs(system, mu, inputs)
    cs = chunk_size or _default_chunk(k or 1, linear)
    if n_states is None or k is None:
        est = math.inf
    else:
        est = estimate_memory(
            D, eta, k, successors, linear, cs, keep_flow=keep_flow, input_dim=system.m, relation=relation
        )
    if not est <= budget:
        _refuse(system, eta, mu, k, successors, linear, chunk_size, keep_flow, budget, est, n_states, n_upper, relation)
    if not system.is_linear:
        floor = _RTOL_FLOOR * max(1.0, float(D.sup_norm())) / eta
        if rtol < floor:
            raise _c.InputError(
                f"rtol={rtol:g} makes the step tolerance rtol*eta = {rtol * eta:.3g} finer than the floating-point "
                f"resolution of the states (about {_RTOL_FLOOR:g} x sup|D|): no step could be verified. Choose "
                f"rtol >= {_round_up(floor):.4g} (the default is {DEFAULT_RTOL:g}; rtol is at most 0.05, beyond that "
                "a larger eta)."
            )
    if U is None:
        U = _input_grid(system, mu)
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
        relation=relation,
    )


#: largest lattice index / number of lattice points a count may reach before it is called astronomical
_MAX_COUNT = float(1 << 62)


def _check_system(system):
    """``system`` itself when it is a :class:`~stochabs_nb.systems.system.System`, else an ``InputError``."""
    from stochabs_nb.systems.system import System

    if not isinstance(system, System):
        raise _c.InputError(
            "system must be a LinearSystem or NonlinearSystem (stochabs_nb.systems), got "
            f"{type(system).__name__} {_short(system)}."
        )
    return system


def _mode(successors) -> str:
    """``successors`` checked against :data:`_MODES` (only strings are compared: ``array in tuple`` raises)."""
    hint = "'all' also builds the whole relation (successor boxes, or the CSR with relation='csr')."
    if not isinstance(successors, str):
        raise _c.InputError(f"successors must be 'nearest' or 'all', got {_short(successors)}. {hint}")
    return _c.choice("successors", successors, _MODES, hint=hint)


_RELATIONS = ("boxes", "csr", "both")


def _relation(relation, successors, dim) -> str:
    """``relation`` checked (None: ``"boxes"``); ``"boxes"`` above 8 dimensions (no code table) becomes ``"csr"``."""
    hint = "relation='boxes' stores successors='all' as successor boxes, 'csr' as the explicit CSR, 'both' both."
    if relation is None:
        relation = "boxes"
    if not isinstance(relation, str):
        raise _c.InputError(f"relation must be 'boxes', 'csr' or 'both', got {_short(relation)}. {hint}")
    relation = _c.choice("relation", relation, _RELATIONS, hint=hint)
    if successors == "nearest":
        return "boxes"
    if relation != "csr" and (_BOX_BOUND + 1) ** (2 * int(dim)) > _MAX_CODES:
        return "csr"  # no code table above 8 dimensions: the explicit relation (ranges.boxes_supported)
    return relation


#: the offset bound of every accepted build (ranges.offset_bound) and the most shapes of a code table
_BOX_BOUND = 1
_MAX_CODES = 1 << 16


def _short(value) -> str:
    r = repr(value)
    return r if len(r) <= 60 else r[:57] + "..."


def _float_count(S, q: float) -> float:
    """An upper bound of ``|[S]_q|`` as a float (``inf`` when astronomically large); no array, no exception."""
    if not q > 0:
        return math.inf
    total = 0.0
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for bx in S.boxes:
            p = 1.0
            for a, b in zip(bx.lo, bx.hi):
                p *= (float(b) - float(a)) / q * (1.0 + 4 * GRID_TOL) + 2.0
            total += p
    return float(total) if total == total else math.inf


def _index_ok(S, q: float) -> bool:
    """Whether every lattice index ``x / q`` of the points of ``S`` stays in the 64-bit range."""
    if not q > 0:
        return False
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        big = max(max(abs(float(a)), abs(float(b))) for bx in S.boxes for a, b in zip(bx.lo, bx.hi)) / q
    return bool(big <= _MAX_COUNT)


def _state_count(D, eta):
    """``(n_states upper bound or None, float upper bound)`` of ``[D]_eta``: None when astronomically large."""
    up = _float_count(D, eta)
    if not up <= _MAX_COUNT or not _index_ok(D, eta):
        return None, up
    return _lattice(D, eta)[2], up


def _grid_count(S, q: float):
    """``|[S]_q|`` exactly (a Python int, nothing allocated), or None when astronomically large."""
    if not _float_count(S, q) <= _MAX_COUNT or not _index_ok(S, q):
        return None
    if isinstance(S, Box):
        return math.prod(max(0, r1 - r0 + 1) for r0, r1 in (axis_range(a, b, q) for a, b in zip(S.lo, S.hi)))
    return int(_count_points(S, q))


def _count_inputs(system, mu, inputs):
    """``(U_q or None, mu as stored, |U_q|)``: ``U_q`` is None for ``[U]_mu``, counted here, built after the check."""
    m = system.m
    if inputs is not None:
        U = _c.real_array(
            "inputs", inputs, allow_empty=True, hint=f"inputs is U_q: a (k, {m}) array of input values in U."
        )
        if U.ndim == 1:
            U = U[:, None] if m == 1 else U[None, :]
        if U.ndim != 2 or U.shape[1] != m or U.shape[0] == 0:
            raise _c.InputError(f"inputs must be a non-empty (k, {m}) array of input values, got shape {np.shape(U)}.")
        inside = np.atleast_1d(system.U.contains(U, tol=1e-9 * max(1.0, system.U.sup_norm())))
        if not np.all(inside):
            bad = U[~inside][0]
            raise _c.InputError(
                f"inputs: the input {bad.tolist()} is not in U = {system.U!r}; U_q must be a subset of U."
            )
        mu = _c.real("mu", mu, nonnegative=True, allow_none=True, hint="mu is stored with explicit inputs.")
        return np.array(U, dtype=np.float64, order="C"), mu, int(U.shape[0])
    if isinstance(system.U, FiniteSet):
        _c.real("mu", mu, nonnegative=True, allow_none=True, hint="mu is not needed for a finite U (Remark remark5).")
        U = np.array(system.U.points, dtype=np.float64, order="C")
        return U, 0.0, int(U.shape[0])
    if mu is None:
        raise _c.InputError(
            "U is a box: give the input quantisation mu (U_q = [U]_mu, mu <= span(U)), an explicit "
            "inputs=(k, m) array, or describe U as a FiniteSet (Remark remark5)."
        )
    span = float(system.U.span)
    hint = f"mu is the input quantisation of U_q = [U]_mu: 0 < mu <= span(U) = {span:g}."
    mu = _c.real("mu", mu, positive=True, hint=hint)
    if mu > span * (1 + GRID_TOL):
        ex = f", e.g. mu={span / 10:g} ({_grid_count(system.U, span / 10)} inputs)" if span > 0 else ""
        raise _c.InputError(
            f"mu={mu:g} exceeds span(U)={span:g}: mu is the input quantisation, U_q = [U]_mu is only defined for "
            f"0 < mu <= span(U) (it is not eta, the state quantisation). Choose mu <= {span:g}{ex}"
            + ("." if span > 0 else "; a U of span 0 is one point: give it as a FiniteSet or as inputs=.")
        )
    return None, mu, _grid_count(system.U, mu)


def _input_grid(system, mu):
    """``U_q = [U]_mu`` (the same points as ``system.input_grid(mu)``), after the memory check."""
    return np.array(Grid(system.U, mu, name="mu", setname="U").points(), dtype=np.float64, order="C")


def _lattice(D, eta):
    """``(k_lo, shape, n_states_upper, lattice_size)`` of ``[D]_eta`` without allocating anything."""
    ranges = [[axis_range(a, b, eta) for a, b in zip(bx.lo, bx.hi)] for bx in D.boxes]
    k_lo = np.min([[r[0] for r in rr] for rr in ranges], axis=0)
    k_hi = np.max([[r[1] for r in rr] for rr in ranges], axis=0)
    shape = np.maximum(k_hi - k_lo + 1, 0)
    lattice = math.prod(int(s) for s in shape)
    per_box = sum(math.prod(max(r1 - r0 + 1, 0) for r0, r1 in rr) for rr in ranges)
    return k_lo, shape, min(per_box, lattice), lattice


def _setup_bytes(D, n: int, k: int, m: int) -> int:
    """What the nonlinear set-up allocates whatever eta is: the drift check, pilot and region samples (the
    vertices of D under every input among them)."""
    corners = len(D.boxes) * (1 << n)
    check = (corners + len(D.boxes) + 16) * min(k, 64)
    rows = corners * k + 1024 + 8192 + check
    return int(rows * (n + m + 2) * 8 * 8)


def estimate_memory(
    D,
    eta: float,
    n_inputs: int,
    successors: str = "nearest",
    is_linear: bool = True,
    chunk_states: Optional[int] = None,
    *,
    keep_flow: bool = False,
    input_dim: int = 0,
    relation: Optional[str] = None,
) -> int:
    """Upper estimate (bytes) of what :func:`~stochabs_nb.abstraction.abstract` allocates for ``[D]_eta x U_q``.

    Counts the successor table, ``U_q`` (with ``input_dim``), the lattice maps of a union of boxes (the grid's,
    the kernels' 64-bit copies and the temporaries of their construction), the chunk work arrays of the kernels
    (nonlinear: flows, bounds, status, step counts, fallback flags, the fallback pairs' copies and the
    temporaries of the sink test), the per-thread Dormand--Prince workspaces, the set-up samples of a nonlinear
    build (the vertices of D under every input), the stored flow (``successors="all"`` or ``keep_flow``) and,
    for ``successors="all"``, the CSR arrays with at most ``3^n + 1`` entries per pair and their radii and counts
    (``relation="csr"`` or ``"both"``) or the successor boxes (``"boxes"``, the default): one code per pair, the chunk's
    flows, radii and flags, and a side table for pairs whose nearest point lies outside ``[D]_eta`` counted for one
    pair in 64 (an estimate: how many pairs leave ``D`` depends on the dynamics -- 3.5 % of the DC motor's pairs on
    its 101^2 grid, fewer on finer grids; the assembly of the side table is checked against the budget again when its
    size is known).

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
    keep_flow : bool
        The flow of every pair is kept on the model (nonlinear).
    input_dim : int
        ``m``, the dimension of the inputs (0: ``U_q`` itself not counted, as in earlier versions).
    relation : {"boxes", "csr", "both"}, optional
        The storage of the ``"all"`` relation (default ``"boxes"``).

    Returns
    -------
    int
        Bytes (a Python int, possibly astronomically large; nothing is allocated).

    Raises
    ------
    InputError
        A bad argument (naming it): ``D`` not a set, ``eta`` not positive, ``n_inputs`` not an integer >= 1, an
        unknown ``successors`` or ``relation``, a non-boolean ``is_linear`` / ``keep_flow``, a bad ``chunk_states``
        or ``input_dim``; or an ``eta`` so small that ``[D]_eta`` leaves the 64-bit index range.

    References
    ----------
    Not from the paper: the toolkit's arrays for ``S_q`` of Equation (5.1) (``T2``) on ``[D]_eta x U_q`` (successor
    table, lattice maps, kernel work arrays, the ``"all"`` relation), counted without allocating.
    """
    D = as_set(D, "D")
    eta = _c.real("eta", eta, positive=True)
    n_inputs = _c.integer("n_inputs", n_inputs, low=1)
    successors = _mode(successors)
    is_linear = bool(_c.boolean("is_linear", is_linear))
    chunk_states = _c.integer("chunk_states", chunk_states, low=1, allow_none=True)
    keep_flow = _c.boolean("keep_flow", keep_flow)
    m = _c.integer("input_dim", input_dim, low=0)
    if not _float_count(D, eta) <= _MAX_COUNT or not _index_ok(D, eta):
        raise _c.InputError(
            f"eta={eta:g} is too small for D: [D]_eta would have about {_float_count(D, eta):.3g} points, beyond "
            "any memory (and the 64-bit index range). Choose a larger eta."
        )
    _, shape, n_states, lattice = _lattice(D, eta)
    n = len(shape)
    relation = _relation(relation, successors, n)
    pairs = n_states * n_inputs
    isz = np.dtype(index_dtype(max(n_states, lattice))).itemsize
    total = pairs * isz  # the successor table
    total += n_inputs * m * 8 * 3  # U_q and the temporaries of its construction
    if not isinstance(D, Box):
        # the grid's mask and maps, the kernels' int64 copies, the state list's int64 temporary
        total += lattice * (isz + 8 + 1) + n_states * (isz + 8 + 8)
    cs = chunk_states or _default_chunk(n_inputs, is_linear)
    cp = min(cs, n_states) * n_inputs
    threads = max(1, int(numba.get_num_threads()))
    if is_linear:
        total += threads * 256 * 8 * (2 * n + 2)
    else:
        total += cp * (8 * n + 8 + 1 + 8 + 1)  # Yc, Ec, Sc, Nc, Fc
        total += cp * (3 * 8 * n + 8 + 3)  # the sink test's temporaries (gap, masks)
        total += cp * (8 + 3 * 8 * n + 2 * 8 * m + 8 + 1 + 8)  # fallback pairs: indices, points, copies, outputs
        total += threads * (_LANES * 8 * (10 * n + m + 12) + 8 * 10 * n)  # per-block work arrays of the kernels
        total += _setup_bytes(D, n, n_inputs, m)
        if successors == "all" or keep_flow:
            total += pairs * (n + 1) * 8  # the stored flow and its bounds
    if successors == "all" and relation != "boxes":
        total += (pairs + 1) * 8 + pairs * (3**n + 1) * isz + cp * (8 * n + 16)
        if not is_linear:
            total += pairs * 16  # radii and row counts over all pairs
    if successors == "all" and relation != "csr":
        cbytes = 1 if n <= 4 else 2
        total += pairs * cbytes + cp * (8 * n + 8 + 1)  # codes; the chunk's flows, radii and flags
        total += (pairs // 64) * (8 + 16 * n) * 2  # the side table (an estimate) and its concatenation
        total += (_BOX_BOUND + 1) ** (2 * n) * 2 * n * 2  # the code table (int16 shapes)
        if not is_linear:
            total += pairs * 8  # the radii of the stored flows, one chunk at a time at most
    return int(total)


def _fit(lo: float, hi: float, fits) -> Optional[float]:
    """The (about) smallest ``q`` in ``[lo, hi]`` with ``fits(q)``, rounded up to 4 digits (None if even ``hi``
    does not fit); bisection in ``log q``, then a check of the rounded value."""
    if not fits(hi):
        return None
    a, b = math.log(lo), math.log(hi)
    for _ in range(64):
        c = 0.5 * (a + b)
        if fits(math.exp(c)):
            b = c
        else:
            a = c
    q = _round_up(math.exp(b))
    for _ in range(50):
        if q >= hi or fits(q):
            return min(q, hi)
        q = _round_up(q * 1.01)
    return None  # pragma: no cover


def _eta_that_fits(
    D, eta, n_inputs, successors, is_linear, budget, chunk_states, keep_flow=False, input_dim=0, relation=None
):
    if n_inputs is None:
        return None

    def fits(e):
        try:
            need = estimate_memory(
                D,
                e,
                n_inputs,
                successors,
                is_linear,
                chunk_states,
                keep_flow=keep_flow,
                input_dim=input_dim,
                relation=relation,
            )
        except ValueError:
            return False
        return need <= budget

    return _fit(eta, D.span, fits)


def _mu_that_fits(system, eta, mu, successors, is_linear, budget, chunk_states, keep_flow, relation=None):
    U = system.U
    n_states, _ = _state_count(system.D, eta)
    if n_states is None:
        return None

    def fits(q):
        k = _grid_count(U, q)
        if k is None:
            return False
        cs = chunk_states or _default_chunk(k, is_linear)
        try:
            need = estimate_memory(
                system.D, eta, k, successors, is_linear, cs, keep_flow=keep_flow, input_dim=system.m, relation=relation
            )
        except ValueError:
            return False
        return need <= budget

    return _fit(mu, float(U.span), fits)


def _refuse(system, eta, mu, k, successors, linear, cs, keep_flow, budget, est, n_states, n_up, relation="csr"):
    """Raise the :class:`MemoryBudgetError` of a build over the budget, with what fits (eta, mu)."""
    D = system.D
    states = f"{n_states:,}" if n_states is not None else f"about {n_up:.3g}"
    inputs = f"{k:,}" if k is not None else f"about {_float_count(system.U, mu):.3g}"
    hints = []
    e_fit = _eta_that_fits(D, eta, k, successors, linear, budget, cs, keep_flow, system.m, relation)
    hints.append(f"eta >= {e_fit:.4g} fits" if e_fit else "no eta <= span(D) fits with these inputs")
    box_u = mu is not None and mu > 0 and not isinstance(system.U, FiniteSet)
    if box_u:
        mu_fit = _mu_that_fits(system, eta, mu, successors, linear, budget, None, keep_flow, relation)
        if mu_fit:
            hints.append(f"mu >= {mu_fit:.4g} fits (with eta={eta:g}; mu is the input quantisation)")
        elif k is None or k > 1:
            hints.append("no mu <= span(U) fits with this eta")
    if not linear and _setup_bytes(D, system.n, k or 1, system.m) > budget:
        hints.append(f"the set-up alone samples the {len(D.boxes) << system.n:.3g} vertices of D under every input")
    tail = "; ".join(hints) + " (or fewer inputs, successors='nearest', or a larger memory_budget)."
    what = (
        f"The abstraction on [D]_eta x U_q with eta={eta:g}"
        + (f", mu={mu:g}" if box_u else "")
        + f" ({states} states x {inputs} inputs, {est / 2**20:,.1f} MiB)"
    )
    if est < 1e21:
        _mem.require(est, what, budget, suggestion=tail)
    raise MemoryBudgetError(
        f"{what} is astronomically large, over the memory budget of {_mem.format_bytes(budget)}; refused before "
        f"allocating. {tail}"
    )


def _round_up(x: float, digits: int = 4) -> float:
    """``x`` rounded up to ``digits`` significant digits."""
    if not math.isfinite(x) or x <= 0:
        return x
    e = math.floor(math.log10(abs(x))) - digits + 1
    return math.ceil(x / 10.0**e) * 10.0**e


def _default_chunk(n_inputs: int, is_linear: bool) -> int:
    pairs = (1 << 20) if is_linear else (1 << 16)
    return max(1, pairs // max(1, n_inputs))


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

    Both successor modes: at most :func:`stochabs_nb.analysis.design.integration_error_allowance`, the
    ``e_int`` that :func:`stochabs_nb.analysis.design.design` assumes by default in the transition radius
    (``eta/2 + e_int`` nearest, ``eta + 2 e_int`` all); ``"all"`` used to allow up to ``eta/4``, more than the
    design assumed.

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
        When ``max_err`` exceeds what the design assumes (also when it is NaN).
    InputError
        When ``system`` is not a System, or ``eta`` not a number >= 0
        (:func:`~stochabs_nb.analysis.design.integration_error_allowance`).

    References
    ----------
    Not from the paper: the paper's Equation (5.1) (``T2``) relates the exact ``xibar(tau)`` to the grid; the
    toolkit computes it with an error bounded here by the allowance the sound design assumes
    (docs/integration_error.md, docs/sound_theorems.md).
    """
    linear = bool(getattr(system, "is_linear", False))
    what = ("rigorous rounding bound" if linear else "rigorous bound") if rigorous else "estimate"
    if not linear and not rigorous and ctx is not None and ctx.get("note"):
        what += f" ({ctx['note']})"
    allow = _design.integration_error_allowance(system, eta)
    frac = _design.LINEAR_INTEGRATION_FRACTION if linear else _design.NONLINEAR_INTEGRATION_FRACTION
    if not (max_err <= allow):
        radius = "eta/2 plus this allowance" if successors == "nearest" else "eta plus twice this allowance"
        fix = (
            "Use a larger eta (the allowance scales with it) or a shorter tau (the bound grows with the size of "
            "A_d = e^(A tau) and of its flow)."
            if linear
            else f"Use a shorter tau, a larger eta or a smaller rtol (now {rtol:g})."
        )
        raise ValueError(
            f"The integration error {what} {max_err:.3g} of xi_bar(tau) exceeds what the design assumes for "
            f"successors={successors!r}: at most integration_error_allowance = {frac:g} x eta = {allow:.3g} (the "
            f"transition radius the design's precision condition uses is {radius}; a larger error would make its "
            f"epsilon unsound; docs/integration_error.md). {fix}"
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
    boxes: Optional[object] = None
