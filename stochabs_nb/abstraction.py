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

Save format (``.npz``, layout version 1)
----------------------------------------
``format`` ("stochabs_nb.SymbolicModel"), ``layout_version`` (1), ``toolkit_version``
(``stochabs_nb.__version__``), ``system_fingerprint``, ``grid_fingerprint``, ``domain_kind``
("Box" | "BoxUnion"), ``domain_boxes`` (float64 (M, 2, n): ``[lo, hi]`` per box), ``eta``,
``tau``, ``mu`` (NaN for None), ``inputs`` (float64 (k, m)), ``successors_mode``,
``successors`` (int32/int64 (N, k)), ``post_indptr`` / ``post_indices`` (``"all"`` only),
``max_integration_error``, ``integration_error_rigorous`` (bool; absent in older files: read as
False), ``build_time_s``, ``memory_bytes`` and ``checksum`` (SHA-256 over
every other entry: name, dtype, shape and bytes).  Files are written to a temporary file
in the same directory and moved into place with :func:`os.replace`.
"""
from __future__ import annotations

import ast
import hashlib
import inspect
import math
import os
import tempfile
import textwrap
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .grid import GRID_TOL, Grid, axis_range, index_dtype
from .sets import Box, BoxUnion, FiniteSet, as_set

__all__ = ["abstract", "SymbolicModel", "MemoryBudgetError", "case_report", "format_case_report",
           "available_memory", "estimate_memory", "PAPER_GRIDS", "LAYOUT_VERSION", "validated_flow"]

LAYOUT_VERSION = 1
_FORMAT = "stochabs_nb.SymbolicModel"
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
def available_memory() -> int:
    """Available RAM in bytes (``MemAvailable`` of /proc/meminfo, else ``os.sysconf``)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 8 << 30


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
# the drift as a first-class Numba function f_into(x, u, out)
# ----------------------------------------------------------------------------------------------
def _alloc_free_variant(f, n, rows=False, lanes=False):
    """An allocation-free ``f_into(x, u, out)`` generated from the source of ``f``, or ``None``.

    With ``rows=True``: ``f_rows(X, U, OUT, k)`` instead, which writes ``f(X[r], U[r])`` into
    ``OUT[r]`` for ``r < k`` (2-D C-contiguous arrays), with every ``x[i]`` / ``u[i]`` of the body
    read as ``X[r, i]`` / ``U[r, i]``: one call evaluates the drift for a block of states (the
    simulation kernel's paths), no views and no copies.  Only when ``x`` and ``u`` appear in the
    body solely as read-only scalar subscripts ``x[...]``, ``u[...]`` (else ``None``).

    Applies when ``f`` is a plain ``def f(x, u): ...`` whose only ``return`` is its last
    statement, ``return np.array([e_0, ..., e_{n-1}])``: that statement becomes
    ``out[i] = e_i``.  Avoids one heap allocation per drift evaluation (about 15 ns, half of
    the cost of an evaluation of the pendulum's drift).  The caller checks the result
    bit for bit against ``system.drift_numba()``.
    """
    try:
        src = textwrap.dedent(inspect.getsource(f))
        tree = ast.parse(src)
    except (OSError, TypeError, SyntaxError, IndentationError):
        return None
    if len(tree.body) != 1 or not isinstance(tree.body[0], ast.FunctionDef):
        return None
    fn = tree.body[0]
    a = fn.args
    if len(a.args) != 2 or a.vararg or a.kwarg or a.kwonlyargs or a.defaults or getattr(a, "posonlyargs", []):
        return None
    last = fn.body[-1]
    for node in ast.walk(ast.Module(body=fn.body[:-1], type_ignores=[])):
        if isinstance(node, (ast.Return, ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.Yield,
                             ast.YieldFrom, ast.ClassDef, ast.Global, ast.Nonlocal)):
            return None
    if not (isinstance(last, ast.Return) and isinstance(last.value, ast.Call)):
        return None
    call = last.value
    g = dict(f.__globals__)
    if f.__closure__:
        for name, cell in zip(f.__code__.co_freevars, f.__closure__):
            try:
                g[name] = cell.cell_contents
            except ValueError:
                return None
    func = call.func
    ok = False
    if isinstance(func, ast.Attribute) and func.attr == "array" and isinstance(func.value, ast.Name):
        ok = g.get(func.value.id) is np
    elif isinstance(func, ast.Name):
        ok = g.get(func.id) is np.array
    if not ok or len(call.args) != 1 or call.keywords or not isinstance(call.args[0], (ast.List, ast.Tuple)):
        return None
    elts = call.args[0].elts
    if len(elts) != n or any(isinstance(e, ast.Starred) for e in elts):
        return None
    used = {node.id for node in ast.walk(fn) if isinstance(node, ast.Name)} | {x.arg for x in a.args}
    out = "_stochabs_out"
    while out in used:
        out += "_"
    if rows or lanes:
        return _rows_variant(tree, fn, elts, g, used, out, f, lanes=lanes)
    body = list(fn.body[:-1])
    for i, e in enumerate(elts):
        tgt = ast.Subscript(value=ast.Name(id=out, ctx=ast.Load()), slice=ast.Constant(value=i), ctx=ast.Store())
        body.append(ast.Assign(targets=[tgt], value=e, lineno=last.lineno))
    body.append(ast.Return(value=None))
    fn.body = body
    fn.args.args.append(ast.arg(arg=out))
    fn.decorator_list = []
    fn.name = "_stochabs_f_into"
    ast.fix_missing_locations(tree)
    try:
        code = compile(tree, filename=f"<stochabs_nb: allocation-free drift of {getattr(f, '__qualname__', f)}>",
                       mode="exec")
        exec(code, g)  # noqa: S102 - the user's own function, re-shaped
    except Exception:  # noqa: BLE001
        return None
    return g["_stochabs_f_into"]


def _rows_variant(tree, fn, elts, g, used, out, f, lanes=False):
    """The ``rows=True`` case of :func:`_alloc_free_variant` (``tree``/``fn`` already checked).

    ``lanes=True``: the structure-of-arrays variant ``f_lanes(X, U, OUT, L)`` with ``x[i]`` read
    as ``X[i, l]`` and ``OUT[i, l] = e_i``, and every call ``np.sin`` / ``np.cos`` /
    ``math.sin`` / ``math.cos`` replaced by the branch-free :func:`~stochabs_nb._abstraction_kernels.vsin`
    / ``vcos`` so that LLVM vectorises the loop over the lanes (not bit for bit: the caller
    checks it to 1e-13).
    """
    xname, uname = fn.args.args[0].arg, fn.args.args[1].arg

    def fresh(base):
        while base in used:
            base += "_"
        used.add(base)
        return base

    row, XN, UN, kn = fresh("_stochabs_r"), fresh("_stochabs_X"), fresh("_stochabs_U"), fresh("_stochabs_k")
    bad = []
    trig = {}
    if lanes:
        import math as _math

        from . import _abstraction_kernels as _k
        for name, impl in (("sin", _k.vsin), ("cos", _k.vcos)):
            trig[(np, name)] = trig[(_math, name)] = (fresh("_stochabs_v" + name), impl)

    def _idx(a, b):
        return [b, a] if lanes else [a, b]

    class _Rows(ast.NodeTransformer):
        def visit_Subscript(self, node):
            self.generic_visit(node)
            if isinstance(node.value, ast.Name) and node.value.id in (xname, uname):
                if not isinstance(node.ctx, ast.Load) or isinstance(node.slice, (ast.Slice, ast.Tuple)):
                    bad.append(node)
                    return node
                arr = XN if node.value.id == xname else UN
                return ast.Subscript(value=ast.Name(id=arr, ctx=ast.Load()),
                                     slice=ast.Tuple(elts=_idx(ast.Name(id=row, ctx=ast.Load()), node.slice),
                                                     ctx=ast.Load()), ctx=ast.Load())
            return node

        def visit_Call(self, node):
            self.generic_visit(node)
            fu = node.func
            if (trig and isinstance(fu, ast.Attribute) and isinstance(fu.value, ast.Name)
                    and len(node.args) == 1 and not node.keywords):
                mod_ = g.get(fu.value.id)
                for (mo, nm), (alias, impl) in trig.items():
                    if mod_ is mo and fu.attr == nm:
                        g[alias] = impl
                        node.func = ast.Name(id=alias, ctx=ast.Load())
                        break
            return node

    body = list(fn.body[:-1])
    for i, e in enumerate(elts):
        tgt = ast.Subscript(value=ast.Name(id=out, ctx=ast.Load()),
                            slice=ast.Tuple(elts=_idx(ast.Name(id=row, ctx=ast.Load()), ast.Constant(value=i)),
                                            ctx=ast.Load()), ctx=ast.Store())
        body.append(ast.Assign(targets=[tgt], value=e, lineno=fn.body[-1].lineno))
    mod = ast.Module(body=body, type_ignores=[])
    mod = _Rows().visit(mod)
    # x and u may only appear inside the rewritten subscripts
    if bad or any(isinstance(node, ast.Name) and node.id in (xname, uname) for node in ast.walk(mod)):
        return None
    loop = ast.For(target=ast.Name(id=row, ctx=ast.Store()),
                   iter=ast.Call(func=ast.Name(id="range", ctx=ast.Load()), args=[ast.Name(id=kn, ctx=ast.Load())],
                                 keywords=[]),
                   body=mod.body, orelse=[], lineno=fn.lineno)
    fn.body = [loop, ast.Return(value=None)]
    fn.args.args = [ast.arg(arg=XN), ast.arg(arg=UN), ast.arg(arg=out), ast.arg(arg=kn)]
    fn.decorator_list = []
    fn.name = "_stochabs_f_lanes" if lanes else "_stochabs_f_rows"
    ast.fix_missing_locations(tree)
    if "range" in g and g["range"] is not range:
        return None
    try:
        code = compile(tree, filename=f"<stochabs_nb: row-wise drift of {getattr(f, '__qualname__', f)}>",
                       mode="exec")
        exec(code, g)  # noqa: S102 - the user's own function, re-shaped
    except Exception:  # noqa: BLE001
        return None
    return g[fn.name]


def drift_rows(system):
    """The drift as a jitted ``f_rows(X, U, OUT, k)`` (``OUT[r] = f(X[r], U[r])``, ``r < k``), or ``None``.

    Generated from the source of ``system.f_user`` like the allocation-free ``f_into`` of
    :func:`drift_into` (``x[i]`` read as ``X[r, i]``), compiled with the signature
    ``void(float64[:, ::1], float64[:, ::1], float64[:, ::1], int64)`` (the simulation kernel's
    function type, so that the kernel is cached on disk) and checked bit for bit against
    ``system.drift_numba()`` at sample points.  ``None`` when the drift does not have that form.
    """
    from numba import njit, types

    cache = getattr(system, "_cache", None)
    if cache is not None and "f_rows" in cache:
        return cache["f_rows"]
    res = None
    n = system.n
    g = _alloc_free_variant(system.f_user, n, rows=True)
    if g is not None:
        try:
            a2 = types.float64[:, ::1]
            cand = njit(types.void(a2, a2, a2, types.int64), cache=False)(g)
            jf = system.drift_numba()
            X, U = _sample_points(system, np.asarray(_inputs_for_check(system)), 8)
            X = np.ascontiguousarray(X, dtype=np.float64)
            U = np.ascontiguousarray(U.reshape(X.shape[0], -1), dtype=np.float64)
            out = np.empty((X.shape[0], n))
            cand(X, U, out, X.shape[0])
            ref = np.array([np.asarray(jf(x, u)) for x, u in zip(X, U)], dtype=np.float64).reshape(out.shape)
            if np.array_equal(out, ref, equal_nan=True):
                res = cand
        except Exception:  # noqa: BLE001 - the kernel falls back to f_into
            res = None
    if cache is not None:
        cache["f_rows"] = res
    return res


def drift_lanes(system):
    """The drift as a jitted ``f_lanes(X, U, OUT, L)`` (``OUT[:, l] = f(X[:, l], U[:, l])``), or ``None``.

    Structure-of-arrays variant of :func:`drift_rows` for the lock-step fixed-step kernel:
    generated from the source of ``system.f_user`` with ``x[i]`` read as ``X[i, l]`` and
    ``np.sin`` / ``np.cos`` (and ``math.*``) replaced by the branch-free, vectorisable
    ``vsin`` / ``vcos`` of :mod:`stochabs_nb._abstraction_kernels` (absolute error <= 1e-14).
    Compiled with :func:`~stochabs_nb._abstraction_kernels.lanes_signature` and checked
    against ``system.drift_numba()`` at sample points to ``1e-10 (1 + |f|)`` (not bit for bit
    because of the sine).  ``None`` when the drift does not have that form or the check fails.
    """
    from numba import njit

    from . import _abstraction_kernels as _k

    cache = getattr(system, "_cache", None)
    if cache is not None and "f_lanes" in cache:
        return cache["f_lanes"]
    res = None
    n = system.n
    g = _alloc_free_variant(system.f_user, n, lanes=True)
    if g is not None:
        try:
            cand = njit(_k.lanes_signature(), cache=False, fastmath={"contract"})(g)
            jf = system.drift_numba()
            X, U = _sample_points(system, np.asarray(_inputs_for_check(system)), 8)
            U = U.reshape(X.shape[0], -1)
            XT = np.ascontiguousarray(X.T, dtype=np.float64)
            UT = np.ascontiguousarray(U.T if U.shape[1] else np.zeros((1, X.shape[0])), dtype=np.float64)
            out = np.empty((n, X.shape[0]))
            cand(XT, UT, out, X.shape[0])
            ref = np.array([np.asarray(jf(x, u)) for x, u in zip(X, U)], dtype=np.float64).reshape(X.shape[0], n).T
            if np.all(np.isfinite(ref)) and np.all(np.abs(out - ref) <= 1e-10 * (1.0 + np.abs(ref))):
                res = cand
        except Exception:  # noqa: BLE001 - the adaptive kernel is used instead
            res = None
    if cache is not None:
        cache["f_lanes"] = res
    return res


def drift_into(system):
    """``(f_into, kind)``: the drift as a jitted ``f_into(x, u, out)`` for the kernels.

    ``kind`` is ``"allocation-free"`` (generated from the source of ``system.f_user`` and
    checked bit for bit against ``system.drift_numba()`` at sample points) or ``"wrapped"``
    (a jitted wrapper that calls ``system.drift_numba()`` and copies its result; a result of
    the wrong length is turned into NaN so the kernel reports it).

    Raises
    ------
    ValueError
        If Numba cannot compile the drift (message from ``drift_numba``).
    """
    from numba import njit

    from . import _abstraction_kernels as _k

    cache = getattr(system, "_cache", None)
    if cache is not None and "f_into" in cache:
        return cache["f_into"]
    jf = system.drift_numba()
    n = system.n
    res = None
    g = _alloc_free_variant(system.f_user, n)
    if g is not None:
        try:
            cand = njit(_k.drift_signature(), cache=False)(g)
            X, U = _sample_points(system, np.asarray(_inputs_for_check(system)), 8)
            out = np.empty(n)
            same = True
            for x, u in zip(X, U):
                cand(x, u, out)
                if not np.array_equal(out, np.asarray(jf(x, u)), equal_nan=True):
                    same = False
                    break
            if same:
                res = (cand, "allocation-free")
        except Exception:  # noqa: BLE001 - fall back to the wrapper
            res = None
    if res is None:
        def _wrapped(x, u, out):
            r = jf(x, u)
            if r.shape[0] != out.shape[0]:
                for i in range(out.shape[0]):
                    out[i] = np.nan
            else:
                for i in range(out.shape[0]):
                    out[i] = r[i]

        res = (njit(_k.drift_signature(), cache=False)(_wrapped), "wrapped")
    if cache is not None:
        cache["f_into"] = res
    return res


def _inputs_for_check(system):
    if isinstance(system.U, FiniteSet):
        return system.U.points
    if system.m == 0:
        return np.zeros((1, 0))
    return system.U.vertices()


def _sample_points(system, inputs, k_random=16, seed=12345):
    """Pairs ``(x, u)``: vertices and centre of each box of D and random points, cycling the inputs."""
    D = system.D
    rng = np.random.default_rng(seed)
    X = [b.vertices() for b in D.boxes] + [np.array([b.center for b in D.boxes]), D.sample(k_random, rng)]
    X = np.ascontiguousarray(np.concatenate(X), dtype=np.float64)
    inputs = np.ascontiguousarray(np.atleast_2d(inputs), dtype=np.float64)
    if inputs.shape[0] > 64:
        inputs = inputs[rng.choice(inputs.shape[0], 64, replace=False)]
    XX = np.repeat(X, inputs.shape[0], axis=0)
    UU = np.tile(inputs, (X.shape[0], 1))
    return np.ascontiguousarray(XX), np.ascontiguousarray(UU)


def _check_drift(system, inputs):
    """Evaluate ``f`` (Python and Numba) at a few points of ``D x U_q``; clear errors for bad drifts."""
    jf = system.drift_numba()
    X, U = _sample_points(system, inputs)
    n = system.n
    for x, u in zip(X, U):
        where = f"x={np.round(x, 6).tolist()}, u={np.round(u, 6).tolist()}"
        try:
            yp = np.asarray(system.f_user(x.copy(), u.copy()), dtype=float)
        except Exception as exc:  # noqa: BLE001
            raise ValueError(f"The drift f(x, u) failed at {where}: {exc!r}") from exc
        if yp.shape != (n,):
            raise ValueError(f"The drift f(x, u) returned an array of shape {yp.shape} at {where}; "
                             f"it must return shape ({n},) everywhere on D x U.")
        if not np.all(np.isfinite(yp)):
            raise ValueError(f"The drift f(x, u) returned non-finite values {yp.tolist()} at {where}; "
                             "f must be finite on D x U (check divisions, logs and square roots).")
        yj = np.asarray(jf(x, u))
        if yj.shape != (n,) or not np.allclose(yj, yp, rtol=1e-9, atol=1e-12):
            raise ValueError(f"The Numba-compiled drift returned {yj.tolist()} but the Python drift {yp.tolist()} "
                             f"at {where}: make f use float arithmetic only (no integer division, no global "
                             "state) so that both agree.")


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
    def _arrays(self) -> dict:
        from . import __version__

        dom = self.grid.domain
        boxes = np.array([[b.lo, b.hi] for b in dom.boxes], dtype=np.float64)
        d = {
            "format": np.array(_FORMAT),
            "layout_version": np.array(LAYOUT_VERSION, dtype=np.int64),
            "toolkit_version": np.array(__version__),
            "system_fingerprint": np.array(self.system_fingerprint),
            "grid_fingerprint": np.array(self.grid.fingerprint()),
            "domain_kind": np.array(type(dom).__name__),
            "domain_boxes": boxes,
            "eta": np.array(self.eta, dtype=np.float64),
            "tau": np.array(self.tau, dtype=np.float64),
            "mu": np.array(np.nan if self.mu is None else self.mu, dtype=np.float64),
            "inputs": np.asarray(self.inputs, dtype=np.float64),
            "successors_mode": np.array(self.successors_mode),
            "successors": self.successors,
            "max_integration_error": np.array(self.max_integration_error, dtype=np.float64),
            "integration_error_rigorous": np.array(bool(self.integration_error_rigorous)),
            "build_time_s": np.array(self.build_time_s, dtype=np.float64),
            "memory_bytes": np.array(self.memory_bytes, dtype=np.int64),
        }
        if self.successors_mode == "all":
            d["post_indptr"] = self.post_indptr
            d["post_indices"] = self.post_indices
        return d

    def save(self, path) -> str:
        """Write the model to ``path`` (``.npz``, layout in the module docstring), atomically.

        A missing ``.npz`` suffix is appended.  Returns the path written.
        """
        path = os.fspath(path)
        if not path.endswith(".npz"):
            path += ".npz"
        d = self._arrays()
        d["checksum"] = np.array(_checksum(d))
        folder = os.path.dirname(os.path.abspath(path))
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".npz", dir=folder)
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, **d)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise
        return path

    @classmethod
    def load(cls, path, system=None, *, allow_version_mismatch: bool = False) -> "SymbolicModel":
        """Read a model written by :meth:`save`.

        Parameters
        ----------
        path : str or path-like
        system : System, optional
            When given, the file's system fingerprint must equal ``system.fingerprint()``.
        allow_version_mismatch : bool
            Accept a file written by another toolkit version (rejected by default).

        Raises
        ------
        ValueError
            Not a model file, another layout version, a failed checksum (tampered or
            truncated file), another toolkit version, or another system.
        """
        from . import __version__

        path = os.fspath(path)
        try:
            z = np.load(path, allow_pickle=False)
        except Exception as exc:  # noqa: BLE001
            raise ValueError(f"{path!r} is not a readable .npz file: {exc}") from exc
        with z:
            d = {k: z[k] for k in z.files}
        if "format" not in d or str(d["format"]) != _FORMAT:
            raise ValueError(f"{path!r} is not a stochabs_nb SymbolicModel file (no 'format' entry {_FORMAT!r}).")
        lv = int(d.get("layout_version", -1))
        if lv != LAYOUT_VERSION:
            raise ValueError(f"{path!r} has layout version {lv}; this toolkit reads layout {LAYOUT_VERSION}. "
                             "Rebuild the model with abstract().")
        need = ["toolkit_version", "system_fingerprint", "grid_fingerprint", "domain_kind", "domain_boxes", "eta",
                "tau", "mu", "inputs", "successors_mode", "successors", "max_integration_error", "build_time_s",
                "memory_bytes", "checksum"]
        missing = [k for k in need if k not in d]
        if missing:
            raise ValueError(f"{path!r} lacks the entries {missing} of layout {LAYOUT_VERSION}; the file is damaged.")
        mode = str(d["successors_mode"])
        if mode not in _MODES or (mode == "all" and ("post_indptr" not in d or "post_indices" not in d)):
            raise ValueError(f"{path!r} has an invalid successors_mode {mode!r} or lacks its CSR arrays.")
        stored = str(d.pop("checksum"))
        if _checksum(d) != stored:
            raise ValueError(f"{path!r} failed its checksum: the file was modified or truncated after it was "
                             "written. Rebuild the model with abstract().")
        ver = str(d["toolkit_version"])
        if ver != __version__ and not allow_version_mismatch:
            raise ValueError(f"{path!r} was written by stochabs_nb {ver}, this is {__version__}; rebuild the model "
                             "or pass allow_version_mismatch=True.")
        fp = str(d["system_fingerprint"])
        if system is not None and system.fingerprint() != fp:
            raise ValueError(f"{path!r} abstracts a system with fingerprint {fp}, not the given system "
                             f"({system.fingerprint()}); rebuild the model for this system.")
        boxes = [Box(b[0], b[1]) for b in d["domain_boxes"]]
        dom = boxes[0] if str(d["domain_kind"]) == "Box" and len(boxes) == 1 else BoxUnion(boxes)
        grid = Grid(dom, float(d["eta"]))
        if grid.fingerprint() != str(d["grid_fingerprint"]):
            raise ValueError(f"{path!r}: the stored grid does not reproduce its fingerprint; the file is damaged.")
        succ = d["successors"]
        inputs = d["inputs"]
        if succ.shape != (grid.n_states, inputs.shape[0]):
            raise ValueError(f"{path!r}: successors have shape {succ.shape}, expected "
                             f"({grid.n_states}, {inputs.shape[0]}).")
        mu = float(d["mu"])
        indptr = d.get("post_indptr") if mode == "all" else None
        indices = d.get("post_indices") if mode == "all" else None
        for arr in (inputs, succ, indptr, indices):
            if arr is not None:
                arr.setflags(write=False)
        return cls(grid=grid, inputs=inputs, tau=float(d["tau"]), eta=float(d["eta"]),
                   mu=None if math.isnan(mu) else mu, system_fingerprint=fp, successors_mode=mode,
                   successors=succ, post_indptr=indptr, post_indices=indices,
                   max_integration_error=float(d["max_integration_error"]),
                   build_time_s=float(d["build_time_s"]), memory_bytes=int(d["memory_bytes"]),
                   integration_error_rigorous=bool(d.get("integration_error_rigorous", False)))

    def __repr__(self) -> str:
        return (f"SymbolicModel({self.n_states} states x {self.n_inputs} inputs, tau={self.tau:g}, "
                f"eta={self.eta:g}, mode={self.successors_mode!r}, {self.memory_bytes / 2**20:.1f} MiB)")


def _checksum(d: dict) -> str:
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
    from . import _abstraction_kernels as _k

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
    from . import _abstraction_kernels as _k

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
    from . import _abstraction_kernels as _k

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
    from . import _abstraction_kernels as _k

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
    from . import _abstraction_kernels as _k
    from .bisimulation import integration_error_allowance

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
    from . import _abstraction_kernels as _k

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
    from .bisimulation import LINEAR_INTEGRATION_FRACTION, NONLINEAR_INTEGRATION_FRACTION, integration_error_allowance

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

    from .bisimulation import integration_error_allowance
    from .cases import get_case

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


# ----------------------------------------------------------------------------------------------
# rigorous integration error: a small vectorised interval Taylor-mode arithmetic
# ----------------------------------------------------------------------------------------------
# A value is a truncated Taylor series in one variable s whose coefficients are intervals, held
# as two float arrays ``lo``, ``hi`` of shape ``(order + 1, B)`` (B boxes evaluated at once).
# Every operation rounds outward: + - x / of IEEE doubles are correctly rounded, so one
# ``nextafter`` step away from the computed value encloses the exact one; the elementary
# functions of NumPy (libm) are assumed accurate to 4 ulp and widened by ``_LIBM`` (absolute,
# for sin / cos / tanh, whose values are at most 1) or ``_LIBM`` relative (exp, log).  The
# user's drift is evaluated on these objects by operator overloading (``__array_ufunc__`` for
# ``np.sin`` & co.); anything else (``math.sin``, comparisons, ``float()``) raises
# :class:`_NotEnclosable`, and the build then reports an *estimate* instead of a bound.
_LIBM = 1e-15


class _NotEnclosable(TypeError):
    """The drift uses an operation the interval Taylor arithmetic does not enclose."""


def _dn(a):
    return np.nextafter(a, -np.inf)


def _up(a):
    return np.nextafter(a, np.inf)


def _i_add(a, b):
    return _dn(a[0] + b[0]), _up(a[1] + b[1])


def _i_sub(a, b):
    return _dn(a[0] - b[1]), _up(a[1] - b[0])


def _i_neg(a):
    return -a[1], -a[0]


def _i_mul(a, b):
    p1, p2, p3, p4 = a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]
    return (_dn(np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))),
            _up(np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))))


def _i_sqr(a):
    lo, hi = a
    m = np.maximum(np.abs(lo), np.abs(hi))
    mn = np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))
    return np.maximum(_dn(mn * mn), 0.0), _up(m * m)


def _i_scale(a, c):
    """``c * a`` for a float constant ``c`` (exact as a double)."""
    p, q = a[0] * c, a[1] * c
    return _dn(np.minimum(p, q)), _up(np.maximum(p, q))


def _i_div(a, b):
    blo, bhi = b
    if np.any((blo <= 0) & (bhi >= 0)):
        raise _NotEnclosable("division by an interval that contains 0")
    r = (_dn(1.0 / bhi), _up(1.0 / blo))
    # 1/b rounded outward, then a * (1/b) rounded outward: encloses a/b
    return _i_mul(a, r)


def _i_divk(a, k):
    """``a / k`` for a positive integer ``k``."""
    return _dn(a[0] / k), _up(a[1] / k)


def _i_abs(a):
    lo, hi = a
    mn = np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))
    return mn, np.maximum(np.abs(lo), np.abs(hi))


def _i_trig(a, phase):
    """``sin(a + phase)`` for phase 0 (sin) or pi/2 (cos, evaluated with np.cos)."""
    lo, hi = np.broadcast_arrays(*a)
    f = np.sin if phase == 0 else np.cos
    v1, v2 = f(lo), f(hi)
    mn = np.minimum(v1, v2) - _LIBM
    mx = np.maximum(v1, v2) + _LIBM
    # maxima of sin(x + phase) at x = pi/2 - phase + 2 k pi, minima at -pi/2 - phase + 2 k pi; the
    # endpoints are widened by 1e-9 (1 + |x|) for the test so that rounding can only add extrema
    d = 1e-9 * (1.0 + np.maximum(np.abs(lo), np.abs(hi)))
    lw, hw = lo - d, hi + d
    two_pi = 2.0 * math.pi
    cmax = 0.5 * math.pi - (0.0 if phase == 0 else 0.5 * math.pi)
    cmin = cmax - math.pi
    has_max = np.floor((hw - cmax) / two_pi) * two_pi + cmax >= lw
    has_min = np.floor((hw - cmin) / two_pi) * two_pi + cmin >= lw
    wide = ((hi - lo) >= 6.0) | ~np.isfinite(hi - lo)
    mx = np.where(has_max | wide, 1.0, np.minimum(mx, 1.0))
    mn = np.where(has_min | wide, -1.0, np.maximum(mn, -1.0))
    return mn, mx


def _i_exp(a):
    lo, hi = a
    return np.maximum(_dn(np.exp(lo) * (1.0 - _LIBM)), 0.0), _up(np.exp(hi) * (1.0 + _LIBM))


def _i_log(a):
    lo, hi = a
    if np.any(lo <= 0):
        raise _NotEnclosable("log of an interval that reaches 0")
    l1, l2 = np.log(lo), np.log(hi)
    return _dn(l1 - _LIBM * (1.0 + np.abs(l1))), _up(l2 + _LIBM * (1.0 + np.abs(l2)))


def _i_sqrt(a):
    lo, hi = a
    if np.any(lo < 0):
        raise _NotEnclosable("sqrt of an interval that reaches below 0")
    return np.maximum(_dn(np.sqrt(lo)), 0.0), _up(np.sqrt(hi))


def _i_tanh(a):
    lo, hi = a
    return np.maximum(np.tanh(lo) - _LIBM, -1.0), np.minimum(np.tanh(hi) + _LIBM, 1.0)


def _zero_like(a):
    z = np.zeros_like(np.asarray(a[0], dtype=float))
    return z, z.copy()


class _TS:
    """A truncated Taylor series with interval coefficients over ``B`` boxes (see the section comment)."""

    __slots__ = ("c",)
    __array_priority__ = 1000

    def __init__(self, coeffs):
        self.c = list(coeffs)

    # -- construction --------------------------------------------------------------------
    @staticmethod
    def const(value, order, like):
        v = float(value)
        z = np.zeros_like(like)
        return _TS([(z + v, z + v)] + [(z, z.copy()) for _ in range(order)])

    @property
    def order(self):
        return len(self.c) - 1

    def _coerce(self, other):
        if isinstance(other, _TS):
            return other
        if isinstance(other, (bool, np.bool_)):
            raise _NotEnclosable("boolean operand")
        if isinstance(other, (int, float, np.integer, np.floating)) and np.isfinite(other):
            return _TS.const(other, self.order, self.c[0][0])
        raise _NotEnclosable(f"operand of type {type(other).__name__}")

    # -- arithmetic ----------------------------------------------------------------------
    def __add__(self, other):
        if isinstance(other, (int, float, np.integer, np.floating)) and not isinstance(other, (bool, np.bool_)):
            v = float(other)
            return _TS([_i_add(self.c[0], (v, v))] + self.c[1:])
        o = self._coerce(other)
        K = min(len(self.c), len(o.c))
        return _TS([_i_add(self.c[i], o.c[i]) for i in range(K)])

    __radd__ = __add__

    def __neg__(self):
        return _TS([_i_neg(a) for a in self.c])

    def __pos__(self):
        return self

    def __sub__(self, other):
        return self + (-self._coerce(other))

    def __rsub__(self, other):
        return (-self) + other

    def __mul__(self, other):
        if isinstance(other, (int, float, np.integer, np.floating)) and not isinstance(other, (bool, np.bool_)):
            v = float(other)
            if not np.isfinite(v):
                raise _NotEnclosable("non-finite constant")
            return _TS([_i_scale(a, v) for a in self.c])
        o = self._coerce(other)
        a, b = self.c, o.c
        K = min(len(a), len(b))
        out = []
        for k in range(K):
            acc = _i_mul(a[0], b[k])
            for j in range(1, k + 1):
                acc = _i_add(acc, _i_mul(a[j], b[k - j]))
            out.append(acc)
        return _TS(out)

    __rmul__ = __mul__

    def _square(self):
        a = self.c
        out = []
        for k in range(len(a)):
            acc = None
            for j in range((k + 1) // 2):
                t = _i_scale(_i_mul(a[j], a[k - j]), 2.0)
                acc = t if acc is None else _i_add(acc, t)
            if k % 2 == 0:
                t = _i_sqr(a[k // 2])
                acc = t if acc is None else _i_add(acc, t)
            out.append(acc)
        return _TS(out)

    def _recip_div(self, num):
        """``num / self`` (series division)."""
        b = self.c
        a = num.c
        K = min(len(a), len(b))
        q = []
        for k in range(K):
            acc = a[k]
            for j in range(1, k + 1):
                acc = _i_sub(acc, _i_mul(b[j], q[k - j]))
            q.append(_i_div(acc, b[0]))
        return _TS(q)

    def __truediv__(self, other):
        if isinstance(other, (int, float, np.integer, np.floating)) and not isinstance(other, (bool, np.bool_)):
            v = float(other)
            if v == 0 or not np.isfinite(v):
                raise _NotEnclosable("division by zero")
            return _TS([_i_div(a, (v, v)) for a in self.c])
        return self._coerce(other)._recip_div(self)

    def __rtruediv__(self, other):
        return self._recip_div(self._coerce(other))

    def __pow__(self, e):
        if isinstance(e, (int, np.integer)) or (isinstance(e, float) and float(e).is_integer() and abs(e) <= 64):
            e = int(e)
            if e == 0:
                return _TS.const(1.0, self.order, self.c[0][0])
            if e < 0:
                return 1.0 / (self ** (-e))
            result, base = None, self
            while e:
                if e & 1:
                    result = base if result is None else result * base
                e >>= 1
                if e:
                    base = base._square()
            return result
        if isinstance(e, float) and e == 0.5:
            return self.sqrt()
        raise _NotEnclosable(f"power {e!r}")

    # -- elementary functions ------------------------------------------------------------
    def sincos(self):
        a = self.c
        s, c = [_i_trig(a[0], 0)], [_i_trig(a[0], 1)]
        for k in range(1, len(a)):
            ss = cc = None
            for j in range(1, k + 1):
                ja = _i_scale(a[j], float(j))
                ts, tc = _i_mul(ja, c[k - j]), _i_mul(ja, s[k - j])
                ss = ts if ss is None else _i_add(ss, ts)
                cc = tc if cc is None else _i_add(cc, tc)
            s.append(_i_divk(ss, k))
            c.append(_i_neg(_i_divk(cc, k)))
        return _TS(s), _TS(c)

    def exp(self):
        a = self.c
        e = [_i_exp(a[0])]
        for k in range(1, len(a)):
            acc = None
            for j in range(1, k + 1):
                t = _i_mul(_i_scale(a[j], float(j)), e[k - j])
                acc = t if acc is None else _i_add(acc, t)
            e.append(_i_divk(acc, k))
        return _TS(e)

    def log(self):
        a = self.c
        lg = [_i_log(a[0])]
        for k in range(1, len(a)):
            acc = a[k]
            for j in range(1, k):
                acc = _i_sub(acc, _i_divk(_i_mul(_i_scale(lg[j], float(j)), a[k - j]), k))
            lg.append(_i_div(acc, a[0]))
        return _TS(lg)

    def sqrt(self):
        a = self.c
        r = [_i_sqrt(a[0])]
        if len(a) > 1 and np.any(r[0][0] <= 0):
            raise _NotEnclosable("sqrt of a series at 0")
        for k in range(1, len(a)):
            acc = a[k]
            for j in range(1, k):
                acc = _i_sub(acc, _i_mul(r[j], r[k - j]))
            r.append(_i_div(acc, _i_scale(r[0], 2.0)))
        return _TS(r)

    def tanh(self):
        a = self.c
        t = [_i_tanh(a[0])]
        w = []  # w = 1 - t^2
        for k in range(1, len(a)):
            m = k - 1
            acc = None
            for j in range(m + 1):
                p = _i_sqr(t[j]) if j == m - j else _i_mul(t[j], t[m - j])
                acc = p if acc is None else _i_add(acc, p)
            w.append(_i_sub((1.0, 1.0), acc) if m == 0 else _i_neg(acc))
            s = None
            for j in range(1, k + 1):
                p = _i_mul(_i_scale(a[j], float(j)), w[k - j])
                s = p if s is None else _i_add(s, p)
            t.append(_i_divk(s, k))
        return _TS(t)

    def __abs__(self):
        lo, hi = self.c[0]
        if len(self.c) == 1:
            return _TS([_i_abs(self.c[0])])
        if np.all(lo > 0):
            return self
        if np.all(hi < 0):
            return -self
        raise _NotEnclosable("abs of a series whose value reaches 0")

    # -- numpy and Python protocols ------------------------------------------------------
    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        if method != "__call__" or kwargs:
            raise _NotEnclosable(f"numpy ufunc {ufunc.__name__}.{method}")
        name = ufunc.__name__
        unary = {"sin": lambda x: x.sincos()[0], "cos": lambda x: x.sincos()[1], "exp": lambda x: x.exp(),
                 "log": lambda x: x.log(), "sqrt": lambda x: x.sqrt(), "tanh": lambda x: x.tanh(), "absolute": abs,
                 "negative": lambda x: -x, "positive": lambda x: x, "square": lambda x: x._square(),
                 "tan": lambda x: (lambda sc: sc[0] / sc[1])(x.sincos())}
        if name in unary and len(inputs) == 1:
            return unary[name](inputs[0])
        binary = {"add": lambda x, y: x + y, "subtract": lambda x, y: x - y, "multiply": lambda x, y: x * y,
                  "true_divide": lambda x, y: x / y, "divide": lambda x, y: x / y, "power": lambda x, y: x ** y}
        if name in binary and len(inputs) == 2:
            x, y = inputs
            if not isinstance(x, _TS):
                x = y._coerce(x)
            return binary[name](x, y)
        raise _NotEnclosable(f"numpy function {name}")

    def __float__(self):
        raise _NotEnclosable("float() of an interval series (math.* functions are not enclosed; use np.*)")

    def __bool__(self):
        raise _NotEnclosable("a comparison or branch on the state")

    def __lt__(self, other):
        raise _NotEnclosable("comparison")

    __le__ = __gt__ = __ge__ = __lt__

    def __index__(self):
        raise _NotEnclosable("index")


def _eval_series(f, xs, us, n):
    """``f`` on lists of :class:`_TS` (state ``xs``, input ``us``): the list of its ``n`` component series."""
    x = np.empty(len(xs), dtype=object)
    for i, v in enumerate(xs):
        x[i] = v
    u = np.empty(len(us), dtype=object)
    for i, v in enumerate(us):
        u[i] = v
    try:
        with np.errstate(all="ignore"):
            out = f(x, u)
    except _NotEnclosable:
        raise
    except Exception as exc:  # noqa: BLE001 - anything the overloading cannot follow
        raise _NotEnclosable(f"{type(exc).__name__}: {exc}") from None
    out = np.asarray(out, dtype=object).reshape(-1)
    if out.shape[0] != n:
        raise _NotEnclosable("the drift returned the wrong number of components")
    order = xs[0].order
    res = []
    for v in out:
        if isinstance(v, _TS):
            res.append(v)
        else:
            res.append(xs[0]._coerce(float(v)) if np.isscalar(v) else xs[0]._coerce(v))
    for v in res:
        for cf in v.c:
            if not all(np.all(np.isfinite(a)) for a in cf):
                raise _NotEnclosable("the interval evaluation of the drift overflowed")
    return res


# running floating-point error analysis of one drift evaluation: value enclosure + error bound
_UNIT = 2.0 ** -53
#: absolute error bound of the sine / cosine the kernels call (libm, and the lanes' vsin / vcos:
#: derivation in docs/integration_error.md, measured 4.4e-16, asserted <= 1e-14 in the tests)
_TRIG_ERR = 1e-14


def _mag(v):
    return np.maximum(np.abs(v[0]), np.abs(v[1]))


class _RE:
    """A drift node: enclosure ``v`` of its exact value and a bound ``e`` of the computed value's error."""

    __slots__ = ("v", "e")
    __array_priority__ = 1000

    def __init__(self, v, e):
        self.v = v
        self.e = e

    def _co(self, o):
        if isinstance(o, _RE):
            return o
        if isinstance(o, (int, float, np.integer, np.floating)) and not isinstance(o, (bool, np.bool_)):
            c = float(o)
            if not np.isfinite(c):
                raise _NotEnclosable("non-finite constant")
            z = np.zeros_like(self.e)
            # a constant may itself be a float expression of literals (10.0 / 3.0): 4 roundings
            return _RE((z + c, z + c), z + 4.0 * _UNIT * abs(c))
        raise _NotEnclosable(f"operand of type {type(o).__name__}")

    def _rnd(self, v, e):
        return _RE(v, _up(e + _UNIT * (_mag(v) + e)))

    def __add__(self, o):
        o = self._co(o)
        return self._rnd(_i_add(self.v, o.v), self.e + o.e)

    __radd__ = __add__

    def __sub__(self, o):
        o = self._co(o)
        return self._rnd(_i_sub(self.v, o.v), self.e + o.e)

    def __rsub__(self, o):
        return self._co(o) - self

    def __neg__(self):
        return _RE(_i_neg(self.v), self.e)

    def __pos__(self):
        return self

    def __mul__(self, o):
        o = self._co(o)
        return self._rnd(_i_mul(self.v, o.v), _mag(self.v) * o.e + _mag(o.v) * self.e + self.e * o.e)

    __rmul__ = __mul__

    def __truediv__(self, o):
        o = self._co(o)
        mig = _i_abs(o.v)[0] - o.e
        if np.any(mig <= 0):
            raise _NotEnclosable("division by a value that may be 0")
        q = _i_div(self.v, o.v)
        return self._rnd(q, (self.e + _mag(q) * o.e) / mig * (1 + 4 * _UNIT))

    def __rtruediv__(self, o):
        return self._co(o) / self

    def __pow__(self, e):
        if isinstance(e, (int, np.integer)) or (isinstance(e, float) and float(e).is_integer() and abs(e) <= 64):
            e = int(e)
            if e == 0:
                return self._co(1.0)
            if e < 0:
                return 1.0 / (self ** (-e))
            r = self
            for _ in range(e - 1):
                r = r * self
            return r
        if isinstance(e, float) and e == 0.5:
            return self._f("sqrt")
        raise _NotEnclosable(f"power {e!r}")

    def __abs__(self):
        return _RE(_i_abs(self.v), self.e)

    def _f(self, name):
        v, e = self.v, self.e
        if name in ("sin", "cos"):
            return _RE(_i_trig(v, 0 if name == "sin" else 1), e + _TRIG_ERR)
        if name == "tanh":
            return _RE(_i_tanh(v), e + _LIBM + _UNIT)
        if name == "exp":
            r = _i_exp(_i_add(v, (-e, e)))
            return _RE(_i_exp(v), _up(_mag(r) * (np.expm1(e) * (1 + 4 * _UNIT) + 2 * _LIBM)))
        if name == "sqrt":
            r = _i_sqrt(v)
            mig = r[0]
            err = np.where(mig > 0, e / np.maximum(mig, 1e-300), np.sqrt(e))
            return _RE(r, _up(np.minimum(err, np.sqrt(e)) + _UNIT * _mag(r)))
        if name == "log":
            mig = v[0] - e
            if np.any(mig <= 0):
                raise _NotEnclosable("log near 0")
            r = _i_log(v)
            return _RE(r, _up(e / mig * (1 + 4 * _UNIT) + 2 * _LIBM * (1 + _mag(r))))
        raise _NotEnclosable(name)

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        if method != "__call__" or kwargs:
            raise _NotEnclosable(f"numpy ufunc {ufunc.__name__}.{method}")
        name = ufunc.__name__
        if len(inputs) == 1 and name in ("sin", "cos", "tanh", "exp", "sqrt", "log"):
            return inputs[0]._f(name)
        if len(inputs) == 1 and name in ("absolute", "negative", "positive", "square"):
            x = inputs[0]
            return {"absolute": abs, "negative": _RE.__neg__, "positive": _RE.__pos__,
                    "square": lambda y: y * y}[name](x)
        if len(inputs) == 2 and name in ("add", "subtract", "multiply", "true_divide", "divide", "power"):
            x, y = inputs
            if not isinstance(x, _RE):
                x = y._co(x)
            return {"add": _RE.__add__, "subtract": _RE.__sub__, "multiply": _RE.__mul__,
                    "true_divide": _RE.__truediv__, "divide": _RE.__truediv__, "power": _RE.__pow__}[name](x, y)
        raise _NotEnclosable(f"numpy function {name}")

    def __float__(self):
        raise _NotEnclosable("float()")

    def __bool__(self):
        raise _NotEnclosable("a comparison or branch on the state")

    def __lt__(self, other):
        raise _NotEnclosable("comparison")

    __le__ = __gt__ = __ge__ = __lt__


def _eval_objects(f, xs, us, n):
    x = np.empty(len(xs), dtype=object)
    for i, v in enumerate(xs):
        x[i] = v
    u = np.empty(len(us), dtype=object)
    for i, v in enumerate(us):
        u[i] = v
    try:
        with np.errstate(all="ignore"):
            out = f(x, u)
    except _NotEnclosable:
        raise
    except Exception as exc:  # noqa: BLE001 - anything the overloading cannot follow
        raise _NotEnclosable(f"{type(exc).__name__}: {exc}") from None
    out = np.asarray(out, dtype=object).reshape(-1)
    if out.shape[0] != n:
        raise _NotEnclosable("the drift returned the wrong number of components")
    return [v if isinstance(v, type(xs[0])) else xs[0]._co(v) if isinstance(xs[0], _RE) else xs[0]._coerce(v)
            for v in out]


# ----------------------------------------------------------------------------------------------
# the rigorous bound: a-priori enclosures, contraction rate, local-error constant, rounding
# ----------------------------------------------------------------------------------------------
#: order of the propagated Dormand--Prince solution; the local error is O(h^(ORDER+1))
_RK_ORDER = 5


def _rational_iv(fr):
    v = float(fr)
    return (_dn(v), _up(v)) if v != fr else (v, v)


def _dp_tableau():
    """Exact rational Butcher tableau of Dormand--Prince 5(4) (propagated 5th-order weights)."""
    from fractions import Fraction as F
    A = [[], [F(1, 5)], [F(3, 40), F(9, 40)], [F(44, 45), F(-56, 15), F(32, 9)],
         [F(19372, 6561), F(-25360, 2187), F(64448, 6561), F(-212, 729)],
         [F(9017, 3168), F(-355, 33), F(46732, 5247), F(49, 176), F(-5103, 18656)]]
    b = [F(35, 384), F(0), F(500, 1113), F(125, 192), F(-2187, 6784), F(11, 84)]
    return A, b


def _box_ts(lo, hi, order):
    z = np.zeros_like(lo)
    return _TS([(lo, hi)] + [(z, z) for _ in range(order)])


def _flow_coeffs(f, Xlo, Xhi, Ulo, Uhi, order):
    """Interval enclosures of the Taylor coefficients ``x_k = xi^(k)(0) / k!`` (k <= order) of the exact
    solution from any ``x(0)`` in the boxes ``[Xlo, Xhi]`` (shape (n, B)) under inputs in ``[Ulo, Uhi]``."""
    n = Xlo.shape[0]
    coeffs = [[(Xlo[i], Xhi[i])] for i in range(n)]
    m = Ulo.shape[0]
    for k in range(order):
        xs = [_TS(coeffs[i]) for i in range(n)]
        us = [_box_ts(Ulo[j], Uhi[j], k) for j in range(m)]
        F = _eval_series(f, xs, us, n)
        for i in range(n):
            coeffs[i].append(_i_divk(F[i].c[k], k + 1))
    return coeffs


def _rk_coeffs(f, Ylo, Yhi, Ulo, Uhi, hmax, order):
    """Interval enclosures of the Taylor coefficients ``0..order`` in ``theta`` of one Dormand--Prince step
    ``Psi_theta(y)`` from ``y`` in the boxes, expanded at every base point ``theta_0 in [0, hmax]``
    (``hmax = 0``: at ``theta_0 = 0``), and the hulls of the stage points (shape (n, B) each)."""
    A, b = _dp_tableau()
    n, B = Ylo.shape
    m = Ulo.shape[0]
    z = np.zeros(B)
    theta = _TS([(z, z + hmax), (z + 1.0, z + 1.0)] + [(z, z) for _ in range(order - 1)])
    ys = [_box_ts(Ylo[i], Yhi[i], order) for i in range(n)]
    us = [_box_ts(Ulo[j], Uhi[j], order) for j in range(m)]
    ks = []
    zlo, zhi = Ylo.copy(), Yhi.copy()
    for s in range(6):
        if s == 0:
            zs = ys
        else:
            zs = []
            for i in range(n):
                acc = None
                for j, a in enumerate(A[s]):
                    t = _ts_iv_scale(ks[j][i], _rational_iv(a))
                    acc = t if acc is None else acc + t
                zs.append(ys[i] + theta * acc)
            for i in range(n):
                zlo[i] = np.minimum(zlo[i], zs[i].c[0][0])
                zhi[i] = np.maximum(zhi[i], zs[i].c[0][1])
        ks.append(_eval_series(f, zs, us, n))
    psi = []
    for i in range(n):
        acc = None
        for j, bj in enumerate(b):
            if bj == 0:
                continue
            t = _ts_iv_scale(ks[j][i], _rational_iv(bj))
            acc = t if acc is None else acc + t
        psi.append(ys[i] + theta * acc)
    return [p.c for p in psi], (zlo, zhi)


def _ts_iv_scale(ts, iv):
    return _TS([_i_mul(a, iv) for a in ts.c])


def _jacobian_boxes(f, Xlo, Xhi, Ulo, Uhi):
    """Interval Jacobian ``df_i/dx_j`` over each box: arrays ``(n, n, B)`` lo and hi (forward mode, order 1)."""
    n, B = Xlo.shape
    m = Ulo.shape[0]
    Jlo = np.empty((n, n, B))
    Jhi = np.empty((n, n, B))
    z = np.zeros(B)
    for j in range(n):
        xs = [_TS([(Xlo[i], Xhi[i]), (z + (1.0 if i == j else 0.0), z + (1.0 if i == j else 0.0))])
              for i in range(n)]
        us = [_box_ts(Ulo[l], Uhi[l], 1) for l in range(m)]
        F = _eval_series(f, xs, us, n)
        for i in range(n):
            Jlo[i, j], Jhi[i, j] = F[i].c[1]
    return Jlo, Jhi


def _drift_boxes(f, Xlo, Xhi, Ulo, Uhi):
    n = Xlo.shape[0]
    F = _eval_series(f, [_box_ts(Xlo[i], Xhi[i], 0) for i in range(n)],
                     [_box_ts(Ulo[j], Uhi[j], 0) for j in range(Ulo.shape[0])], n)
    return np.array([v.c[0][0] for v in F]), np.array([v.c[0][1] for v in F])


def _picard(f, Slo, Shi, Ulo, Uhi, h, iters=12):
    """A-priori enclosures ``E`` with ``S + [0, h] f(E) subset E`` (then every solution from ``S`` stays in
    ``E`` on ``[0, h]``): ``(Elo, Ehi, ok)`` per box."""
    Flo, Fhi = _drift_boxes(f, Slo, Shi, Ulo, Uhi)
    Elo = _dn(Slo + np.minimum(0.0, h * Flo))
    Ehi = _up(Shi + np.maximum(0.0, h * Fhi))
    w = Ehi - Elo
    Elo, Ehi = Elo - 0.1 * w - 1e-12, Ehi + 0.1 * w + 1e-12
    ok = np.zeros(Slo.shape[1], dtype=bool)
    for _ in range(iters):
        try:
            Flo, Fhi = _drift_boxes(f, Elo, Ehi, Ulo, Uhi)
        except _NotEnclosable:
            raise
        Nlo = _dn(Slo + np.minimum(0.0, _dn(h * Flo)))
        Nhi = _up(Shi + np.maximum(0.0, _up(h * Fhi)))
        inside = np.all((Nlo >= Elo) & (Nhi <= Ehi), axis=0)
        ok |= inside
        # validated boxes keep their (valid) contracted enclosure; the others are widened
        w = Nhi - Nlo
        Elo = np.where(inside, Nlo, np.minimum(Elo, Nlo - 0.2 * w - 1e-12))
        Ehi = np.where(inside, Nhi, np.maximum(Ehi, Nhi + 0.2 * w + 1e-12))
        if np.all(ok):
            break
    return Elo, Ehi, ok


def _sign_vectors(n):
    import itertools
    return np.array([(1.0,) + s for s in itertools.product((-1.0, 1.0), repeat=n - 1)])


def _pnorm_of_box(P, v, S=None):
    """``max ||w||_P`` over ``|w| <= v`` (componentwise): ``sqrt(max_s (s o v)^T P (s o v))``."""
    S = _sign_vectors(P.shape[0]) if S is None else S
    W = S * v[None, :]
    return float(np.sqrt(max(np.max(np.einsum("ki,ij,kj->k", W, P, W)), 0.0)) * (1 + 1e-12))


def _contraction_options(Jlo, Jhi):
    """Rigorous rates ``c`` with ``||d(t)|| <= e^{-c t} ||d(0)||`` for ``d' = J(t) d``, ``J(t)`` in the interval
    matrix ``[Jlo, Jhi]``: ``[("inf", c, None), ("P", c, P)]`` (the P-norm option when an LMI gives one)."""
    import itertools

    import scipy.linalg as sla
    n = Jlo.shape[0]
    # infinity-norm logarithmic norm: mu_inf(J) = max_i (J_ii + sum_{j != i} |J_ij|)
    absJ = np.maximum(np.abs(Jlo), np.abs(Jhi))
    mu = max(float(Jhi[i, i]) + float(sum(absJ[i, j] for j in range(n) if j != i)) for i in range(n))
    opts = [("inf", -_up(mu) - 1e-12 * (1.0 + abs(mu)), np.eye(n))]
    free = [(i, j) for i in range(n) for j in range(n) if Jhi[i, j] > Jlo[i, j]]
    if len(free) > 12:
        return opts
    V = np.empty((2 ** len(free), n, n))
    for t, choice in enumerate(itertools.product((0, 1), repeat=len(free))):
        M = Jlo.copy()
        for (i, j), c in zip(free, choice):
            if c:
                M[i, j] = Jhi[i, j]
        V[t] = M
    Jc = 0.5 * (Jlo + Jhi)

    def rate(P):
        Lc = np.linalg.cholesky(P)
        Li = np.linalg.inv(Lc)
        M = -(np.einsum("ij,vjk->vik", P, V))
        M = 0.5 * (M + np.transpose(M, (0, 2, 1)))
        W = np.einsum("ij,vjk,lk->vil", Li, M, Li)
        return float(np.min(np.linalg.eigvalsh(W)[:, 0]))

    def from_params(th):
        L = np.zeros((n, n))
        L[np.tril_indices(n)] = th
        L[np.diag_indices(n)] = np.exp(L[np.diag_indices(n)])
        return L @ L.T

    starts = [np.eye(n)]
    try:
        if np.all(np.linalg.eigvals(Jc).real < 0):
            Pl = sla.solve_continuous_lyapunov(Jc.T, -np.eye(n))
            Pl = 0.5 * (Pl + Pl.T)
            if np.all(np.linalg.eigvalsh(Pl) > 0):
                starts.append(Pl / np.trace(Pl) * n)
    except (np.linalg.LinAlgError, ValueError):
        pass
    best_c, best_P = -np.inf, None
    from scipy.optimize import minimize
    for P0 in starts:
        L0 = np.linalg.cholesky(P0)
        th0 = L0[np.tril_indices(n)].copy()
        d = np.diag_indices(n)
        Ld = L0.copy()
        Ld[d] = np.log(np.diag(L0))
        th0 = Ld[np.tril_indices(n)]
        try:
            res = minimize(lambda th: -rate(from_params(th)), th0, method="Nelder-Mead",
                           options={"maxiter": 60 * n * n, "xatol": 1e-4, "fatol": 1e-7})
            P = from_params(res.x)
        except (np.linalg.LinAlgError, ValueError):
            continue
        P = 0.5 * (P + P.T)
        c = rate(P)
        if c > best_c:
            best_c, best_P = c, P
    if best_P is not None:
        # floating-point eigenvalues: subtract a margin far above their rounding error
        scale = float(np.max(np.abs(V)) * np.max(np.abs(best_P)) / np.min(np.linalg.eigvalsh(best_P)))
        opts.append(("P", best_c - 1e-9 * (1.0 + scale), best_P))
    return opts


def _apriori(f, Slo, Shi, Ulo, Uhi, h, k=4, iters=12):
    """High-order a-priori enclosures (Nedialkov, Jackson and Pryce 2001): boxes ``E`` with
    ``S + sum_{j<k} [0,h]^j x_j(S) + [0,h]^k x_k(E) subset E``; then every solution from ``S`` stays in
    ``E`` on ``[0, h]``.  Returns ``(Elo, Ehi, ok)`` per box (``ok`` False where the test failed)."""
    n, B = Slo.shape
    cS = _flow_coeffs(f, Slo, Shi, Ulo, Uhi, k - 1)
    blo, bhi = Slo.copy(), Shi.copy()
    for i in range(n):
        acc = cS[i][0]
        for j in range(1, k):
            acc = _i_add(acc, _i_mul(cS[i][j], (0.0, _up(h ** j))))
        blo[i], bhi[i] = acc
    Tk = (0.0, _up(h ** k))
    w = bhi - blo
    Elo, Ehi = blo - 0.5 * w - 1e-9, bhi + 0.5 * w + 1e-9
    ok = np.zeros(B, dtype=bool)
    fin_lo, fin_hi = Elo.copy(), Ehi.copy()
    for _ in range(iters):
        try:
            cE = _flow_coeffs(f, Elo, Ehi, Ulo, Uhi, k)
        except _NotEnclosable:
            # the enclosures grew until the drift overflowed (or left its domain): not validated
            return fin_lo, fin_hi, np.zeros(B, dtype=bool)
        Nlo, Nhi = np.empty_like(Elo), np.empty_like(Ehi)
        for i in range(n):
            Nlo[i], Nhi[i] = _i_add((blo[i], bhi[i]), _i_mul(cE[i][k], Tk))
        inside = np.all((Nlo >= Elo) & (Nhi <= Ehi), axis=0) & ~ok
        fin_lo[:, inside] = Nlo[:, inside]
        fin_hi[:, inside] = Nhi[:, inside]
        ok |= inside
        if np.all(ok):
            break
        w = Nhi - Nlo
        Elo = np.where(ok, fin_lo, np.minimum(Elo, Nlo - 0.3 * w - 1e-9))
        Ehi = np.where(ok, fin_hi, np.maximum(Ehi, Nhi + 0.3 * w + 1e-9))
    return fin_lo, fin_hi, ok


def _partition(lo, hi, counts):
    """Sub-boxes of the box ``[lo, hi]`` (``counts[i]`` pieces along axis i): ``(Slo, Shi)`` of shape (n, B)."""
    axes = [np.linspace(l, h, c + 1) for l, h, c in zip(lo, hi, counts)]
    grids_lo = np.meshgrid(*[a[:-1] for a in axes], indexing="ij")
    grids_hi = np.meshgrid(*[a[1:] for a in axes], indexing="ij")
    Slo = np.array([g.reshape(-1) for g in grids_lo])
    Shi = np.array([g.reshape(-1) for g in grids_hi])
    # neighbouring pieces share their faces exactly (same linspace values), so they cover [lo, hi]
    return Slo, Shi


def _input_boxes(U):
    """Boxes covering the inputs ``U`` (k, m): each input itself for k <= 8, else a split of their hull."""
    if U.shape[1] == 0:
        return np.zeros((0, 1)), np.zeros((0, 1))
    if U.shape[0] <= 8:
        return U.T.copy(), U.T.copy()
    lo, hi = U.min(axis=0), U.max(axis=0)
    counts = [4 if h > l else 1 for l, h in zip(lo, hi)]
    while np.prod(counts) > 16:
        counts[int(np.argmax(counts))] //= 2
    return _partition(lo, hi, counts)




# affine Taylor series: every coefficient is an affine form  c + sum_p G[p] eps_p + [-e, e]  over the noise
# symbols eps_p in [-1, 1] of a box (one per state / input direction), so that the linear dependence on the
# position inside a box cancels exactly (the interval version loses it at every RK stage)
def _a_mag(a):
    c, G, e = a
    return _up(np.abs(c) + np.sum(np.abs(G), axis=0) + e)


def _a_rad(a):
    return _up(np.sum(np.abs(a[1]), axis=0) + a[2])


def _a_rnd(c, G, e, extra):
    """Attach the rounding error of computing ``c`` and ``G`` (``extra``: sum of the magnitudes involved)."""
    return c, G, _up(e + 4.0 * _UNIT * extra + 1e-300)


def _a_add(a, b):
    c, G = a[0] + b[0], a[1] + b[1]
    return _a_rnd(c, G, a[2] + b[2], np.abs(c) + np.sum(np.abs(G), axis=0))


def _a_neg(a):
    return -a[0], -a[1], a[2]


def _a_sub(a, b):
    return _a_add(a, _a_neg(b))


def _a_scale(a, v):
    c, G = a[0] * v, a[1] * v
    return _a_rnd(c, G, abs(v) * a[2], np.abs(c) + np.sum(np.abs(G), axis=0))


def _a_scale_iv(a, iv):
    lo, hi = iv
    m = 0.5 * (lo + hi)
    r = _up(0.5 * (hi - lo) + _UNIT * abs(m))
    c, G = a[0] * m, a[1] * m
    return _a_rnd(c, G, abs(m) * a[2] + r * _a_mag(a), np.abs(c) + np.sum(np.abs(G), axis=0))


def _a_mul(a, b):
    c1, G1, e1 = a
    c2, G2, e2 = b
    c = c1 * c2
    G = c1 * G2 + c2 * G1
    R1, R2 = _a_rad(a), _a_rad(b)
    a1, a2 = np.abs(c1), np.abs(c2)
    e = a1 * e2 + a2 * e1 + R1 * R2
    # |c1 c2| + sum |c1 G2| + |c2 G1| <= |c1| (|c2| + R2) + |c2| R1
    return _a_rnd(c, G, e, a1 * (a2 + R2) + a2 * R1)


def _a_divk(a, k):
    c, G = a[0] / k, a[1] / k
    return _a_rnd(c, G, a[2] / k, np.abs(c) + np.sum(np.abs(G), axis=0))


def _a_nonlin(a, v0, d1, d2max, libm):
    """``g(a)`` by its linearisation at the centre: ``g(c) + g'(c) (a - c)`` plus ``d2max R^2 / 2``."""
    c, G, e = a
    R = _a_rad(a)
    G2 = d1 * G
    err = np.abs(d1) * e + 0.5 * d2max * R * R + libm * (1.0 + np.abs(v0) + np.sum(np.abs(G), axis=0))
    return _a_rnd(v0, G2, err, np.abs(v0) + np.sum(np.abs(G2), axis=0))


class _AS:
    """Affine Taylor series (see the comment above); same protocol as :class:`_TS`."""

    __slots__ = ("c",)
    __array_priority__ = 1000

    def __init__(self, coeffs):
        self.c = list(coeffs)

    @property
    def order(self):
        return len(self.c) - 1

    def _zero(self):
        c, G, e = self.c[0]
        return np.zeros_like(c), np.zeros_like(G), np.zeros_like(e)

    def _coerce(self, o):
        if isinstance(o, _AS):
            return o
        if isinstance(o, (int, float, np.integer, np.floating)) and not isinstance(o, (bool, np.bool_)):
            v = float(o)
            if not np.isfinite(v):
                raise _NotEnclosable("non-finite constant")
            z = self._zero()
            return _AS([(z[0] + v, z[1], z[2])] + [self._zero() for _ in range(self.order)])
        raise _NotEnclosable(f"operand of type {type(o).__name__}")

    _co = _coerce

    def __add__(self, o):
        o = self._coerce(o)
        K = min(len(self.c), len(o.c))
        return _AS([_a_add(self.c[i], o.c[i]) for i in range(K)])

    __radd__ = __add__

    def __neg__(self):
        return _AS([_a_neg(a) for a in self.c])

    def __pos__(self):
        return self

    def __sub__(self, o):
        return self + (-self._coerce(o))

    def __rsub__(self, o):
        return (-self) + o

    def __mul__(self, o):
        if isinstance(o, (int, float, np.integer, np.floating)) and not isinstance(o, (bool, np.bool_)):
            v = float(o)
            if not np.isfinite(v):
                raise _NotEnclosable("non-finite constant")
            return _AS([_a_scale(a, v) for a in self.c])
        o = self._coerce(o)
        a, b = self.c, o.c
        K = min(len(a), len(b))
        out = []
        for k in range(K):
            acc = _a_mul(a[0], b[k])
            for j in range(1, k + 1):
                acc = _a_add(acc, _a_mul(a[j], b[k - j]))
            out.append(acc)
        return _AS(out)

    __rmul__ = __mul__

    def _square(self):
        return self * self

    def _recip0(self):
        c, G, e = self.c[0]
        R = _a_rad(self.c[0])
        mig = np.abs(c) - R
        if np.any(mig <= 0):
            raise _NotEnclosable("division by a value that may be 0")
        v0 = 1.0 / c
        return _a_nonlin(self.c[0], v0, -v0 * v0, 2.0 / mig ** 3, 4 * _UNIT)

    def _recip_div(self, num):
        b, a = self.c, num.c
        K = min(len(a), len(b))
        r0 = self._recip0()
        q = []
        for k in range(K):
            acc = a[k]
            for j in range(1, k + 1):
                acc = _a_sub(acc, _a_mul(b[j], q[k - j]))
            q.append(_a_mul(acc, r0))
        return _AS(q)

    def __truediv__(self, o):
        if isinstance(o, (int, float, np.integer, np.floating)) and not isinstance(o, (bool, np.bool_)):
            v = float(o)
            if v == 0 or not np.isfinite(v):
                raise _NotEnclosable("division by zero")
            iv = (_dn(1.0 / v), _up(1.0 / v))
            return _AS([_a_scale_iv(a, iv) for a in self.c])
        return self._coerce(o)._recip_div(self)

    def __rtruediv__(self, o):
        return self._recip_div(self._coerce(o))

    def __pow__(self, e):
        if isinstance(e, (int, np.integer)) or (isinstance(e, float) and float(e).is_integer() and abs(e) <= 64):
            e = int(e)
            if e == 0:
                return self._coerce(1.0)
            if e < 0:
                return 1.0 / (self ** (-e))
            r = self
            for _ in range(e - 1):
                r = r * self
            return r
        if isinstance(e, float) and e == 0.5:
            return self.sqrt()
        raise _NotEnclosable(f"power {e!r}")

    def sincos(self):
        a = self.c
        c0 = a[0][0]
        sc, cc = np.sin(c0), np.cos(c0)
        s = [_a_nonlin(a[0], sc, cc, 1.0, _LIBM)]
        c = [_a_nonlin(a[0], cc, -sc, 1.0, _LIBM)]
        for k in range(1, len(a)):
            ss = cs = None
            for j in range(1, k + 1):
                ja = _a_scale(a[j], float(j))
                t1, t2 = _a_mul(ja, c[k - j]), _a_mul(ja, s[k - j])
                ss = t1 if ss is None else _a_add(ss, t1)
                cs = t2 if cs is None else _a_add(cs, t2)
            s.append(_a_divk(ss, k))
            c.append(_a_neg(_a_divk(cs, k)))
        return _AS(s), _AS(c)

    def exp(self):
        a = self.c
        c0 = a[0][0]
        R = _a_rad(a[0])
        v = np.exp(c0)
        e = [_a_nonlin(a[0], v, v, v * np.exp(R), _LIBM * (1 + v))]
        for k in range(1, len(a)):
            acc = None
            for j in range(1, k + 1):
                t = _a_mul(_a_scale(a[j], float(j)), e[k - j])
                acc = t if acc is None else _a_add(acc, t)
            e.append(_a_divk(acc, k))
        return _AS(e)

    def tanh(self):
        a = self.c
        c0 = a[0][0]
        t0 = np.tanh(c0)
        t = [_a_nonlin(a[0], t0, 1.0 - t0 * t0, 0.7699, _LIBM)]
        w = []
        for k in range(1, len(a)):
            m = k - 1
            acc = None
            for j in range(m + 1):
                p = _a_mul(t[j], t[m - j])
                acc = p if acc is None else _a_add(acc, p)
            w.append(_a_sub(self._coerce(1.0).c[0], acc) if m == 0 else _a_neg(acc))
            s = None
            for j in range(1, k + 1):
                p = _a_mul(_a_scale(a[j], float(j)), w[k - j])
                s = p if s is None else _a_add(s, p)
            t.append(_a_divk(s, k))
        return _AS(t)

    def sqrt(self):
        a = self.c
        c0 = a[0][0]
        R = _a_rad(a[0])
        mig = c0 - R
        if np.any(mig <= 0):
            raise _NotEnclosable("sqrt near 0")
        r0 = np.sqrt(c0)
        r = [_a_nonlin(a[0], r0, 0.5 / r0, 0.25 * mig ** -1.5, 2 * _UNIT)]
        inv2r0 = (2.0 * _AS([r[0]]))._recip0()
        for k in range(1, len(a)):
            acc = a[k]
            for j in range(1, k):
                acc = _a_sub(acc, _a_mul(r[j], r[k - j]))
            r.append(_a_mul(acc, inv2r0))
        return _AS(r)

    def log(self):
        a = self.c
        c0 = a[0][0]
        R = _a_rad(a[0])
        mig = c0 - R
        if np.any(mig <= 0):
            raise _NotEnclosable("log near 0")
        lg = [_a_nonlin(a[0], np.log(c0), 1.0 / c0, 1.0 / mig ** 2, _LIBM * (1 + np.abs(np.log(c0))))]
        inv = _AS([a[0]])._recip0()
        for k in range(1, len(a)):
            acc = a[k]
            for j in range(1, k):
                acc = _a_sub(acc, _a_divk(_a_mul(_a_scale(lg[j], float(j)), a[k - j]), k))
            lg.append(_a_mul(acc, inv))
        return _AS(lg)

    def __abs__(self):
        c, G, e = self.c[0]
        R = _a_rad(self.c[0])
        if np.all(c - R > 0):
            return self
        if np.all(c + R < 0):
            return -self
        raise _NotEnclosable("abs of a value that may be 0")

    __array_ufunc__ = _TS.__array_ufunc__
    __float__ = _TS.__float__
    __bool__ = _TS.__bool__
    __lt__ = __le__ = __gt__ = __ge__ = _TS.__lt__


def _aff_box(c, r, P0, P, order):
    """Affine series of the box ``c +- r`` (arrays (B,)) on noise symbol ``P0`` of ``P`` (``r = 0``: a point)."""
    B = c.shape[0]
    G = np.zeros((P, B))
    if P0 is not None:
        G[P0] = r
    z = (np.zeros(B), np.zeros((P, B)), np.zeros(B))
    return _AS([(c.copy(), G, np.zeros(B))] + [z for _ in range(order)])


def _aff_inputs(Xlo, Xhi, Ulo, Uhi, order, extra=0):
    """Affine series for the state boxes and the input boxes (one noise symbol per direction, ``extra`` more)."""
    n, m = Xlo.shape[0], Ulo.shape[0]
    P = n + m + extra
    xs = []
    for i in range(n):
        c = 0.5 * (Xlo[i] + Xhi[i])
        r = _up(np.maximum(Xhi[i] - c, c - Xlo[i]))
        xs.append(_aff_box(c, r, i, P, order))
    us = []
    for j in range(m):
        c = 0.5 * (Ulo[j] + Uhi[j])
        r = _up(np.maximum(Uhi[j] - c, c - Ulo[j]))
        us.append(_aff_box(c, r, n + j, P, order))
    return xs, us


def _aff_flow_coeffs(f, Xlo, Xhi, Ulo, Uhi, order):
    n = Xlo.shape[0]
    xs0, us0 = _aff_inputs(Xlo, Xhi, Ulo, Uhi, order)
    coeffs = [[xs0[i].c[0]] for i in range(n)]
    for k in range(order):
        xs = [_AS(coeffs[i]) for i in range(n)]
        us = [_AS(u.c[:k + 1]) for u in us0]
        F = _eval_series(f, xs, us, n)
        for i in range(n):
            coeffs[i].append(_a_divk(F[i].c[k], k + 1))
    return coeffs


def _aff_rk_coeffs(f, Ylo, Yhi, Ulo, Uhi, order, hmax=0.0):
    """Affine Taylor coefficients ``0..order`` in theta of one Dormand--Prince step from ``y`` in the boxes,
    expanded at ``theta_0 = 0`` (``hmax = 0``) or at every ``theta_0 in [0, hmax]`` (one more noise symbol)."""
    A, b = _dp_tableau()
    n = Ylo.shape[0]
    ys, us = _aff_inputs(Ylo, Yhi, Ulo, Uhi, order, extra=1 if hmax > 0 else 0)
    theta = None
    if hmax > 0:
        P = ys[0].c[0][1].shape[0]
        B = Ylo.shape[1]
        G = np.zeros((P, B))
        G[P - 1] = 0.5 * hmax
        one = (np.ones(B), np.zeros((P, B)), np.zeros(B))
        z = (np.zeros(B), np.zeros((P, B)), np.zeros(B))
        theta = _AS([(np.full(B, 0.5 * hmax), G, np.full(B, _UNIT * hmax)), one] + [z for _ in range(order - 1)])
    ks = []
    for s in range(6):
        if s == 0:
            zs = ys
        else:
            zs = []
            for i in range(n):
                acc = None
                for j, a in enumerate(A[s]):
                    t = _AS([_a_scale_iv(cf, _rational_iv(a)) for cf in ks[j][i].c])
                    acc = t if acc is None else acc + t
                # theta * acc; with theta = s exactly (theta_0 = 0) a shift of the coefficients
                zs.append(ys[i] + (_AS([acc._zero()] + acc.c[:-1]) if theta is None else theta * acc))
        ks.append(_eval_series(f, zs, us, n))
    psi = []
    for i in range(n):
        acc = None
        for j, bj in enumerate(b):
            if bj == 0:
                continue
            t = _AS([_a_scale_iv(cf, _rational_iv(bj)) for cf in ks[j][i].c])
            acc = t if acc is None else acc + t
        psi.append(ys[i] + (_AS([acc._zero()] + acc.c[:-1]) if theta is None else theta * acc))
    return [p.c for p in psi]


#: Taylor order of the local-error table: the powers h^6 .. h^(_TAB_ORDER - 1) get the affine
#: coefficients of Psi - Phi at theta = 0, h^_TAB_ORDER the Lagrange remainder over theta in [0, hmax]
_TAB_ORDER = 8
#: table cells per axis of the region, by state dimension
_CELLS = {1: 128, 2: 16, 3: 6, 4: 4}


def _pnorm_rows(P, V):
    """``max ||w||_P`` over ``|w| <= V[r]`` for every row ``r`` of ``V`` (rows: componentwise bounds)."""
    S = _sign_vectors(P.shape[0])
    W = S[None, :, :] * V[:, None, :]
    q = np.einsum("rki,ij,rkj->rk", W, P, W)
    return _up(np.sqrt(np.maximum(q.max(axis=1), 0.0)) * (1 + 1e-12))


def _rigorous_plan(f, n, U, Rlo, Rhi, hmax, bcap, tau, cells=None):
    """The data of the rigorous integration-error bound (method: docs/integration_error.md).

    Parameters
    ----------
    f : callable
        The drift ``f(x, u)`` (evaluated on interval / affine Taylor objects).
    n : int
    U : (k, m) array
        The inputs ``U_q``.
    Rlo, Rhi : (n,) arrays
        The region every computed state ``y_k`` must stay in (checked by the kernels).
    hmax : float
        Largest step.
    bcap : float
        Largest error bound allowed at any step (the cells are inflated by it).
    tau : float

    Returns
    -------
    dict
        ``ok`` (False: the a-priori enclosures failed, retry with a smaller ``hmax``), the
        contraction rate ``c`` and norm (``P``, ``conv_out``), the table ``tab`` (input boxes, cells,
        powers) of P-norm local-error coefficients, ``inbox`` (input box of every input), ``nurho``
        (rounding per step), ``M`` (speed bound), ``cells``.

    Raises
    ------
    _NotEnclosable
        The drift uses an operation the arithmetic does not enclose.
    """
    A, b = _dp_tableau()
    N = _TAB_ORDER
    nc = cells or _CELLS.get(n, 3)
    Rlo = np.asarray(Rlo, dtype=float)
    Rhi = np.asarray(Rhi, dtype=float)
    # input boxes: each input itself (k <= 8) or a split of the hull; inbox[j] = box of input j
    Ulo, Uhi = _input_boxes(U)
    Bu = max(Ulo.shape[1], 1)
    if U.shape[1] == 0:
        inbox = np.zeros(U.shape[0], dtype=np.int64)
    else:
        inside = np.all((U[:, :, None] >= Ulo[None, :, :]) & (U[:, :, None] <= Uhi[None, :, :]), axis=1)
        inbox = np.argmax(inside, axis=1).astype(np.int64)
    # cells of the region, slightly overlapping (the kernels' cell index may round across a face)
    Cl, Ch = _partition(Rlo, Rhi, [nc] * n)
    w = (Rhi - Rlo)[:, None] / nc
    Cl, Ch = _dn(Cl - 1e-6 * w), _up(Ch + 1e-6 * w)
    Bx = Cl.shape[1]
    Ylo, Yhi = np.repeat(Cl, Bu, axis=1), np.repeat(Ch, Bu, axis=1)       # pair (cell, input box) = cell * Bu + ib
    ulo = np.tile(Ulo, (1, Bx)) if U.shape[1] else np.zeros((0, Bx * Bu))
    uhi = np.tile(Uhi, (1, Bx)) if U.shape[1] else np.zeros((0, Bx * Bu))
    # a-priori enclosures of every exact trajectory from within bcap of a cell, over [0, hmax]
    Slo, Shi = _dn(Ylo - bcap), _up(Yhi + bcap)
    Elo, Ehi, ok = _apriori(f, Slo, Shi, ulo, uhi, hmax)
    if not np.all(ok):
        return {"ok": False, "failed": int(np.count_nonzero(~ok)), "boxes": int(ok.size)}
    Flo, Fhi = _drift_boxes(f, Elo, Ehi, ulo, uhi)
    M = float(np.max(np.maximum(np.abs(Flo), np.abs(Fhi))))
    Jlo, Jhi = _jacobian_boxes(f, Elo, Ehi, ulo, uhi)
    JL, JH = Jlo.min(axis=2), Jhi.max(axis=2)
    # local error coefficients, componentwise: |Psi_j - Phi_j| (j = 6 .. N-1) and the order-N remainder
    cps = _aff_rk_coeffs(f, Ylo, Yhi, ulo, uhi, N - 1)
    cph = _aff_flow_coeffs(f, Ylo, Yhi, ulo, uhi, N - 1)
    D = np.array([[_a_mag(_a_sub(cps[i][j], cph[i][j])) for i in range(n)] for j in range(_RK_ORDER + 1, N)])
    cpsN = _aff_rk_coeffs(f, Ylo, Yhi, ulo, uhi, N, hmax=hmax)
    cphN = _aff_flow_coeffs(f, Elo, Ehi, ulo, uhi, N)
    RN = np.array([_up(_a_mag(cpsN[i][N]) + _a_mag(cphN[i][N])) for i in range(n)])
    comp = np.concatenate([D, RN[None]], axis=0)           # (powers, n, boxes): componentwise bounds
    # rounding of one step (inf-norm): drift evaluation over the stage hulls, then the stage recursion
    cst, (zlo, zhi) = _rk_coeffs(f, Ylo, Yhi, ulo, uhi, hmax, 0)
    zlo, zhi = _dn(np.minimum(zlo, Slo)), _up(np.maximum(zhi, Shi))
    Fz = _eval_objects(f, [_RE((zlo[i], zhi[i]), np.zeros(zlo.shape[1])) for i in range(n)],
                       [_RE((ulo[j], uhi[j]), np.zeros(zlo.shape[1])) for j in range(ulo.shape[0])], n)
    dfl = float(max(np.max(v.e) for v in Fz))
    Kmax = float(max(np.max(_mag(v.v)) for v in Fz))
    Jzl, Jzh = _jacobian_boxes(f, zlo, zhi, ulo, uhi)
    L = float(np.max(np.sum(np.maximum(np.abs(Jzl), np.abs(Jzh)), axis=1)))
    Ymax = float(np.max(np.maximum(np.abs(zlo), np.abs(zhi))))
    gam = 10 * _UNIT / (1 - 10 * _UNIT)
    h = hmax
    dk = [dfl]
    for s in range(1, 6):
        sa = sum(abs(float(a)) for a in A[s])
        dz = h * sum(abs(float(a)) * dk[j] for j, a in enumerate(A[s])) + gam * (Ymax + h * sa * (Kmax + max(dk)))
        dk.append(dfl + L * dz)
    sb = sum(abs(float(x)) for x in b)
    rho = float(_up((h * sum(abs(float(x)) * dk[j] for j, x in enumerate(b))
                     + gam * (Ymax + h * sb * (Kmax + max(dk)))) * (1 + 1e-6)))
    # the norm: the P-norm of a contraction LMI or the infinity norm, whichever bounds the table better
    best = None
    for name, c, P in _contraction_options(JL, JH):
        if name == "P":
            conv_out = float(np.sqrt(np.max(np.diag(np.linalg.inv(P))))) * (1 + 1e-9)
            tab = np.stack([_pnorm_rows(P, comp[j].T) for j in range(comp.shape[0])], axis=1)  # (boxes, powers)
            nurho = float(_pnorm_rows(P, np.full((1, n), rho))[0])
        else:
            conv_out = 1.0
            tab = np.max(comp, axis=1).T.copy()
            nurho = rho
        hs = np.array([h ** j for j in range(_RK_ORDER + 1, N + 1)])
        growth = math.exp(max(-c, 0.0) * tau)
        score = conv_out * float(np.median(tab @ hs)) * growth
        if best is None or score < best["score"]:
            best = dict(name=name, c=float(c), P=P, conv_out=conv_out, tab=tab, nurho=nurho, score=score)
    tab = best.pop("tab")
    crate = _cell_rates(best["name"], best["P"], Jlo, Jhi, best["c"])
    tab = np.concatenate([tab, crate[:, None]], axis=1)
    # (cell, input box) -> [input box, cell, power] (the last column: the cell's contraction rate)
    tab = np.ascontiguousarray(tab.reshape(Bx, Bu, -1).transpose(1, 0, 2))
    return dict(ok=True, hmax=float(hmax), bcap=float(bcap), Rlo=Rlo, Rhi=Rhi, cells=int(nc), tab=tab,
                inbox=inbox, M=M, rho=rho, L=L, drift_rounding=dfl, J=(JL, JH), boxes=int(Ylo.shape[1]),
                p0=_RK_ORDER + 1, n_powers=int(tab.shape[2]) - 1, **best)


def _cell_rates(name, P, Jlo, Jhi, c_hull):
    """Contraction rate of every box in the chosen norm (``Jlo``, ``Jhi``: (n, n, B) interval Jacobians):
    ``min`` over the vertices of the box's interval matrix (P-norm) or the box's mu_inf; never below
    the hull's rate ``c_hull``."""
    import itertools
    n, _, B = Jlo.shape
    if name != "P":
        absJ = np.maximum(np.abs(Jlo), np.abs(Jhi))
        off = np.sum(absJ, axis=1) - np.abs(np.diagonal(absJ, axis1=0, axis2=1).T)
        mu = np.max(np.diagonal(Jhi, axis1=0, axis2=1).T + off, axis=0)
        return np.maximum(-_up(mu) - 1e-12 * (1.0 + np.abs(mu)), c_hull)
    free = [(i, j) for i in range(n) for j in range(n) if np.any(Jhi[i, j] > Jlo[i, j])]
    if len(free) > 8:
        return np.full(B, c_hull)
    Li = np.linalg.inv(np.linalg.cholesky(P))
    rate = np.full(B, np.inf)
    scale = 0.0
    for choice in itertools.product((0, 1), repeat=len(free)):
        V = np.transpose(Jlo, (2, 0, 1)).copy()
        for (i, j), ch in zip(free, choice):
            if ch:
                V[:, i, j] = Jhi[i, j]
        M = -np.einsum("ij,bjk->bik", P, V)
        M = 0.5 * (M + np.transpose(M, (0, 2, 1)))
        W = np.einsum("ij,bjk,lk->bil", Li, M, Li)
        rate = np.minimum(rate, np.linalg.eigvalsh(W)[:, 0])
        scale = max(scale, float(np.max(np.abs(V))))
    scale *= float(np.max(np.abs(P)) / np.min(np.linalg.eigvalsh(P)))
    return np.maximum(rate - 1e-9 * (1.0 + scale), c_hull)


def _rig_vector(plan, shift=0.0):
    """The kernels' ``rig`` parameter vector (layout ``_abstraction_kernels.RIG_FIELDS``)."""
    if plan is None:
        return np.array([0.0, np.inf, 0.0, 0.0, 1.0, np.inf, 0.0, 0.0, 1.0, 0.0, 6.0, 0.0])
    return np.array([1.0, plan["hmax"], plan["c"], plan["nurho"], plan["conv_out"], plan["bcap"],
                     float(plan["n_powers"]), plan["M"], float(plan["cells"]), 0.0, float(plan["p0"]), float(shift)])


def _step_tables(plan, H):
    """Per-step tables ``TS[ib, s, cell] = sum_j tab[ib, cell, j] H[s]^(p0 + j)`` and
    ``EXC[ib, s, cell] = e^{-c_cell H[s]}`` (rounded up)."""
    tab = plan["tab"]
    npw = plan["n_powers"]
    pw = np.array([[float(h) ** (plan["p0"] + j) for j in range(npw)] for h in H])  # (steps, powers)
    TS = _up(np.einsum("bcj,sj->bsc", tab[:, :, :npw], pw) * (1 + 1e-12))
    EXC = _up(np.exp(-tab[:, :, npw][:, None, :] * np.asarray(H, dtype=float)[None, :, None]) * (1 + 4 * _UNIT))
    return np.ascontiguousarray(TS), np.ascontiguousarray(EXC)


def _time_shift(plan, H, tau):
    """``M (|sum H - tau| + 2 u tau)``: the exact time of the lock-step sequence differs from tau by rounding."""
    from fractions import Fraction
    d = abs(float(sum(Fraction(float(h)) for h in H) - Fraction(float(tau))))
    return float(_up(plan["M"] * (2.0 * d + 2.0 * _UNIT * tau)))
