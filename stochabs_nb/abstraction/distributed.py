"""The abstraction on a Dask cluster: blocks of states built by the in-process kernels on the workers, written
straight into a Zarr store (:mod:`stochabs_nb.abstraction.chunked`); no process holds the whole relation.

The driver checks the arguments (:func:`~stochabs_nb.abstraction.plan.plan_build`, without its whole-build memory
refusal: the whole model never lives in one process), creates the store and submits one task per block.  A task
runs on a worker the same code as :func:`~stochabs_nb.abstraction.abstract` on its states only:

* linear systems: the exact discretisation (:func:`~stochabs_nb.abstraction.linear.discretisation_checked`, once
  per worker) and the linear nearest kernel, or for ``successors="all"`` the per-range box builder
  :func:`~stochabs_nb.abstraction.ranges.build_range`;
* nonlinear systems: :func:`~stochabs_nb.abstraction.nonlinear.build_nonlinear` restricted to the block's states
  (its chunk loop runs over the block only; its set-up -- pilot, validated region, lock-step sequence -- is computed
  once per worker and reused), so the drift is compiled and the set-up done once per worker.

Every output of a pair depends on that pair alone (the kernels and ``build_range`` say so), hence the blocks equal
the rows of the in-process model bit for bit.  Each block is written, then its completion marker; a task that dies
is retried by Dask (``retries``), and a build that fails leaves an incomplete store that :func:`open_zarr`
refuses.  The system and the plan travel as the results of two tasks (:func:`ship`), not as scattered data: the
scheduler holds them in its graph, so when the workers holding them die, or a new worker joins, Dask recomputes or
copies them like any other dependency (scattered data lost with its last worker cannot be recovered, and the build
failed; one copy per worker, as with a broadcast).  The side table of the boxes (pairs whose nearest point is
outside the domain) comes back to the driver (it is small: a layer of the domain's boundary).

``max_integration_error`` is the largest of the blocks' bounds, which is the in-process value when the bound is
rigorous.  For a drift whose error is an *estimate* (``integration_error_rigorous=False``: the interval arithmetic
cannot follow it), each block validates its own sample of trajectories, so the estimate can differ from the
in-process one (the successors do not).  The whole-build memory refusal of ``plan_build`` is lifted on the driver
and the nonlinear builder's chunk loop restricted to a block on the workers through private hooks of
:mod:`stochabs_nb.abstraction.plan` and :mod:`stochabs_nb.abstraction.nonlinear` (see ``_no_whole_refusal`` and
``_install_range_hooks``).
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
import uuid
import warnings

import numpy as np

from stochabs_nb.abstraction import plan as _plan
from stochabs_nb.abstraction.chunked import (
    ChunkedModel,
    StoreError,
    create_store,
    default_chunk_states,
    finish_store,
    open_zarr,
    write_block,
)
from stochabs_nb.core import coerce as _coerce
from stochabs_nb.core.memory import MemoryBudgetError, format_bytes, require
from stochabs_nb.sets.grid import Grid

__all__ = [
    "abstract_distributed",
    "block_memory",
    "worker_memory_limits",
    "ship",
    "MemoryBudgetError",
    "WORKER_FRACTION",
]

#: share of a worker's memory limit one block's build may take (Dask pauses a worker at 80 % of it)
WORKER_FRACTION = 0.5

_WORKER: dict = {}  # per worker process: compiled systems, grids, set-ups (keyed by fingerprints)
_LOCAL = threading.local()
_PATCH_LOCK = threading.Lock()


@contextlib.contextmanager
def _no_whole_refusal():
    """``plan_build`` without its refusal of a whole in-process build (the distributed build is checked per block)."""
    with _PATCH_LOCK:
        old = _plan._refuse
        _plan._refuse = lambda *a, **k: None
        try:
            yield
        finally:
            _plan._refuse = old


def worker_memory_limits(client) -> dict:
    """The memory limit of every worker of a Dask client (``client.scheduler_info()``), in bytes.

    Parameters
    ----------
    client : distributed.Client
        The cluster.

    Returns
    -------
    dict
        ``{worker address: bytes}``; a worker without a limit (``memory_limit=0``) reports this machine's
        available memory.

    Raises
    ------
    ValueError
        A cluster without workers.
    RuntimeError
        A client that is closed or has lost its scheduler (``client.status`` other than ``"running"``).

    References
    ----------
    Not from the paper: Dask's ``Client.scheduler_info`` (distributed, https://distributed.dask.org).
    """
    from stochabs_nb.core.memory import available_memory

    _check_client(client)
    try:
        info = client.scheduler_info(n_workers=-1)
    except TypeError:  # older distributed
        info = client.scheduler_info()
    ws = info.get("workers", {})
    if not ws:
        raise ValueError("The Dask cluster has no workers; start some (LocalCluster(n_workers=2)) and retry.")
    return {a: int(w.get("memory_limit") or 0) or available_memory() for a, w in ws.items()}


def _check_client(client):
    """Refuse a client that is closed or has lost its scheduler, before anything is created or submitted."""
    status = getattr(client, "status", "running")
    if status != "running":
        raise RuntimeError(
            f"The Dask client is {status!r} (closed, or its scheduler is gone); connect a new Client to a running "
            "scheduler and retry."
        )


def _cluster_hint(client, exc):
    """What a task's failure says about the cluster: the scheduler gone, or a worker killed on every try."""
    text = f"{type(exc).__name__}: {exc}"
    if "scheduler-connection-lost" in text or getattr(client, "status", "running") != "running":
        return " (the connection to the scheduler was lost: the scheduler is gone or unreachable; start it again)"
    if "KilledWorker" in text:
        return " (the workers running it died each time: look at their logs, their memory limit)"
    return ""


def _value(x):
    """The identity: the task whose result is ``x`` (:func:`ship`)."""
    return x


def ship(client, value, name="value"):
    """``value`` as a Dask future the scheduler can recompute: the result of a task holding it in the graph.

    Unlike ``client.scatter`` (data the scheduler cannot recompute: lost with the last worker holding it), the
    future survives the death of every worker holding its result, and a worker that joins later fetches or
    recomputes it as any other dependency.  For small values (a system, a plan, a layer's bitsets): the value is
    serialised into the task graph, and a copy lives on every worker that runs a task depending on it.

    Parameters
    ----------
    client : distributed.Client
        The cluster.
    value : object
        A picklable value.
    name : str
        The prefix of the task's key (shown on Dask's dashboard).

    Returns
    -------
    distributed.Future
        The future of ``value``; pass it to ``client.submit`` as an argument.

    Raises
    ------
    RuntimeError
        A client that is closed or has lost its scheduler.

    References
    ----------
    Not from the paper: Dask's task graph (a task's result is recomputed from its spec when lost,
    https://distributed.dask.org/en/stable/fault-tolerance.html).
    """
    _check_client(client)
    with warnings.catch_warnings():  # a layer's bitsets of a large grid: a few MiB in the graph, on purpose
        warnings.filterwarnings("ignore", message=".*[Ll]arge graph.*")
        return client.submit(_value, value, key=f"{name}-{uuid.uuid4().hex}", pure=False)


def _block_error(exc, what, hint=""):
    """``exc`` with ``what`` (the block) in its message: the same class when it takes a message (its ``__cause__``
    set to ``exc``), else ``exc`` itself with a note; raise the result without ``from exc`` (``exc`` would become
    its own cause)."""
    msg = f"{what}: {type(exc).__name__}: {exc}{hint}"
    try:
        new = type(exc)(msg)
    except Exception:  # noqa: BLE001 - an exception class whose constructor takes other arguments
        exc.add_note(msg)
        return exc
    new.__cause__ = exc
    return new


def block_memory(n_states_block, n_inputs, n, linear, successors, index_itemsize=4) -> int:
    """Bytes one block's build takes on a worker: its outputs and the kernels' work arrays.

    Parameters
    ----------
    n_states_block : int
        States of the block.
    n_inputs : int
        Inputs ``k``.
    n : int
        State dimension.
    linear : bool
        Exact discretisation (linear) or Dormand--Prince (nonlinear: flows, bounds and statuses of every pair).
    successors : {"nearest", "all"}
        The mode (``"all"``: the flows and radii of the pairs and the box codes).
    index_itemsize : int
        Bytes of a successor (4 or 8).

    Returns
    -------
    int
        The estimate in bytes.

    Raises
    ------
    InputError
        A count that is not a non-negative integer (``n`` and ``index_itemsize``: positive), a ``linear`` that is
        not a boolean, or a ``successors`` other than ``"nearest"`` / ``"all"``.

    References
    ----------
    Not from the paper: the toolkit's count of the arrays of one block's build (kernel work arrays included).
    """
    n_states_block = _coerce.integer("n_states_block", n_states_block, low=0)
    n_inputs = _coerce.integer("n_inputs", n_inputs, low=0)
    n = _coerce.integer("n", n, low=1)
    linear = _coerce.boolean("linear", linear)
    successors = _coerce.choice("successors", successors, ("nearest", "all"))
    index_itemsize = _coerce.integer("index_itemsize", index_itemsize, low=1)
    P = int(n_states_block) * int(n_inputs)
    b = P * index_itemsize * 2  # the block and its copy on the way to the store
    if successors == "all":
        b += P * (8 * n + 8 + 1 + 4)  # flows, radii, flags, codes
    if not linear:
        b += P * (8 * n + 8 + 1 + 8 + 1) * (2 if successors == "all" else 1) + P * 8 * n  # Y, E, S, N, F; points
    return int(b + (1 << 22))


# ----------------------------------------------------------------------------------------------------------------
# worker side
# ----------------------------------------------------------------------------------------------------------------
def _cached_system(system):
    """One system object per fingerprint in this process: its compiled drift (``system._cache``) is kept."""
    fp = system.fingerprint()
    s = _WORKER.get(("system", fp))
    if s is None:
        _WORKER[("system", fp)] = s = system
    return s


def _cached_grid(system, eta):
    key = ("grid", system.fingerprint(), float(eta))
    g = _WORKER.get(key)
    if g is None:
        _WORKER[key] = g = Grid(system.D, eta, memory_budget=None)
    return g


class _RangeChunks(_plan._Chunks):
    """The chunk loop of the in-process builders, restricted to this thread's block (when one is set)."""

    def run(self, work):
        rng = getattr(_LOCAL, "range", None)
        if rng is None:
            return super().run(work)
        a0, b0 = rng
        for a in range(a0, b0, self.cs):
            work(a, min(a + self.cs, b0))


def _install_range_hooks():
    """Once per worker process: the nonlinear builder's chunk loop and set-up cache (inactive outside a block)."""
    if _WORKER.get("hooks"):
        return
    from stochabs_nb.abstraction import nonlinear as _nl

    setup = _nl._nonlinear_setup

    def cached_setup(system, f_into, U, tau, eta, rtol, grid=None):
        if getattr(_LOCAL, "range", None) is None:
            return setup(system, f_into, U, tau, eta, rtol, grid=grid)
        key = (
            "setup",
            system.fingerprint(),
            np.ascontiguousarray(U).tobytes(),
            float(tau),
            float(eta),
            float(rtol),
            None if grid is None else grid.fingerprint(),
        )
        ctx = _WORKER.get(key)
        if ctx is None:
            _WORKER[key] = ctx = setup(system, f_into, U, tau, eta, rtol, grid=grid)
        return ctx

    _nl._Chunks = _RangeChunks
    _nl._nonlinear_setup = cached_setup
    _WORKER["hooks"] = True


def _build_block(path, i, a, b, system, plan):
    """Build the states ``a .. b`` on this worker and write them as block ``i``; returns the block's summary."""
    t0 = time.perf_counter()
    system = _cached_system(system)
    grid = _cached_grid(system, plan.eta)
    k = plan.inputs.shape[0]
    succ = np.empty((b - a, k), dtype=grid.index_dtype)
    codes = None
    side = None
    if plan.linear:
        from stochabs_nb._kernels import abstraction as _k
        from stochabs_nb.abstraction import linear as _lin

        key = ("lin", system.fingerprint(), plan.tau, plan.eta, plan.successors, plan.inputs.tobytes())
        d = _WORKER.get(key)
        if d is None:
            _WORKER[key] = d = _lin.discretisation_checked(system, grid, plan)
        Ad, C, max_err, rigorous = d
        if plan.successors == "nearest":
            la = _plan.LatticeArgs(grid)
            cs = _lin.nearest_chunk_states(plan.chunk_states, k)
            for s0 in range(a, b, cs):
                s1 = min(b, s0 + cs)
                _k.linear_nearest_chunk(
                    s0,
                    s1,
                    la.is_box,
                    la.s2l,
                    la.l2s,
                    la.k_lo,
                    la.shape,
                    la.strides,
                    plan.eta,
                    Ad,
                    C,
                    succ[s0 - a : s1 - a],
                )
        else:
            from stochabs_nb.abstraction import ranges as _r

            ctx = _WORKER.get(("range", key))
            if ctx is None:
                _WORKER[("range", key)] = ctx = _r.prepare_range(system, grid, plan)
            codes = np.empty((b - a, k), dtype=ctx.dtype)
            side = _r.build_range(system, grid, plan, a, b, succ, codes, context=ctx)
        stats = {"pairs": (b - a) * k}
    else:
        from stochabs_nb.abstraction import nonlinear as _nl
        from stochabs_nb.systems.codegen import check_drift, drift_into

        _install_range_hooks()
        if not _WORKER.get(("checked", system.fingerprint())):
            check_drift(system, plan.inputs)
            _WORKER[("checked", system.fingerprint())] = True
        f_into, _ = drift_into(system)
        _LOCAL.range = (a, b)
        try:
            res = _nl.build_nonlinear(system, grid, plan, f_into, False, False)
        finally:
            _LOCAL.range = None
        succ[:] = res.successors[a:b]
        if plan.successors == "all":
            bx = res.boxes
            codes = np.ascontiguousarray(bx.codes[a:b])
            side = (bx.outside_pairs, bx.outside_lo, bx.outside_hi)
        max_err, rigorous = float(res.max_error), bool(res.rigorous)
        stats = {k_: v for k_, v in dict(res.stats).items() if isinstance(v, (int, float, bool, str))}
    write_block(path, i, succ, codes)
    return {
        "block": i,
        "max_error": float(max_err),
        "rigorous": bool(rigorous),
        "side": None if side is None else (np.asarray(side[0]), np.asarray(side[1]), np.asarray(side[2])),
        "seconds": time.perf_counter() - t0,
        "stats": stats,
    }


# ----------------------------------------------------------------------------------------------------------------
# driver side
# ----------------------------------------------------------------------------------------------------------------
def _states(i, chunk_states, N):
    return f"Block {i} (states {i * chunk_states}..{min(N, (i + 1) * chunk_states) - 1})"


def _run_blocks(client, path, system, plan, N, chunk_states, nch, retries, timeout):
    """Submit one task per block, the system and plan as recomputable dependencies; the blocks' summaries."""
    from distributed import as_completed

    sysf = ship(client, system, "stochabs-system")
    planf = ship(client, plan, "stochabs-plan")
    futs = [
        client.submit(
            _build_block,
            path,
            i,
            i * chunk_states,
            min(N, (i + 1) * chunk_states),
            sysf,
            planf,
            retries=retries,
            pure=False,
        )
        for i in range(nch)
    ]
    index = {f.key: n for n, f in enumerate(futs)}
    results = []
    incomplete = f"The store {path!r} is incomplete (open_zarr refuses it)"
    ok = False
    try:
        try:
            for fut in as_completed(futs, timeout=timeout):
                try:
                    results.append(fut.result())
                except Exception as exc:  # noqa: BLE001 - a worker's error, a KilledWorker, a cancelled task
                    i = index.get(fut.key, -1)
                    what = _states(i, chunk_states, N)
                    if isinstance(exc, ValueError):  # a refusal of the block's build: its class, the block named
                        raise _block_error(exc, what, f"; the store {path!r} is incomplete")  # its __cause__ is exc
                    hint = " (the store must be a path every worker can reach and write)"
                    hint = hint if isinstance(exc, OSError) else _cluster_hint(client, exc)
                    raise RuntimeError(
                        f"{what} of the distributed build failed after {retries} retries: {type(exc).__name__}: "
                        f"{exc}{hint}. {incomplete}; run the build again."
                    ) from exc
        except TimeoutError as exc:
            done = {r["block"] for r in results}
            left = [i for i in range(nch) if i not in done]
            raise TimeoutError(
                f"The distributed build did not finish within timeout={timeout} s: {len(left)} of {nch} blocks "
                f"left (first: {_states(left[0], chunk_states, N) if left else '-'}). {incomplete}; run it again "
                "with a larger timeout or more workers."
            ) from exc
        ok = True
    finally:
        if not ok:
            client.cancel(futs)
        del futs, sysf, planf
    return results


def _plan_for(system, tau, eta, mu, successors, inputs, rtol, chunk_states, relation):
    with _no_whole_refusal():
        return _plan.plan_build(
            system, tau, eta, mu, successors, inputs, None, rtol, chunk_states, keep_flow=False, relation=relation
        )


def abstract_distributed(
    system,
    tau,
    eta,
    mu=None,
    successors="nearest",
    *,
    client,
    store,
    chunk_states=None,
    inputs=None,
    rtol=None,
    relation=None,
    retries=1,
    overwrite=False,
    timeout=None,
) -> ChunkedModel:
    """Build ``S_q(Sigma)`` on a Dask cluster into a Zarr store; the same model as :func:`abstract`, bit for bit.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
        ``Sigma``.
    tau, eta, mu, successors, inputs, rtol
        As for :func:`~stochabs_nb.abstraction.abstract`.
    client : distributed.Client
        The cluster (``Client(LocalCluster(...))``, ``Client("tcp://scheduler:8786")``, a dask-jobqueue cluster).
    store : str or path-like
        The Zarr store to write (a directory every worker can reach: a shared file system, or a local path for a
        LocalCluster).
    chunk_states : int, optional
        States per block (one task and one Zarr chunk each; default about 16 MiB of successors, at most an even
        share of the states over four tasks per worker).
    relation : {"boxes"}, optional
        ``successors="all"`` is stored as the implicit successor boxes (the only relation of a distributed build).
    retries : int
        Dask's retries of a failed task (a worker that died; default 1).
    overwrite : bool
        Replace an existing store.
    timeout : float, optional
        Seconds the blocks may take together (default: no limit); on expiry the tasks are cancelled and
        ``TimeoutError`` is raised.

    Returns
    -------
    ChunkedModel
        The model of the finished store (:func:`~stochabs_nb.abstraction.chunked.open_zarr`).

    Raises
    ------
    InputError
        As :func:`~stochabs_nb.abstraction.abstract` for bad arguments (before anything is submitted); also
        ``relation`` other than None / ``"boxes"``, a ``retries`` outside ``0..100``, a ``chunk_states`` that is
        not a positive integer, a ``timeout`` that is not a positive number.
    NumericalRangeError
        As :func:`~stochabs_nb.abstraction.abstract`: a ``tau`` whose exact discretisation leaves the
        floating-point range (raised by the block's task, re-raised here).
    MemoryBudgetError
        One block's build does not fit a worker's memory (``client.scheduler_info()``): use a smaller
        ``chunk_states``.
    StoreError
        The store exists (without ``overwrite``), cannot be created (a path that is not writable), or a block
        reported a non-finite integration error bound.
    ValueError
        A cluster without workers; a refusal of a block's build on its worker (a drift that fails, an
        integration error bound over what the design assumes: as :func:`~stochabs_nb.abstraction.abstract`),
        re-raised with its class, the message naming the block and its states.
    RuntimeError
        A client that is closed or has lost its scheduler (before anything is created); a block's task failed
        otherwise after its retries (the message names the block and the worker's error: a store the worker
        cannot write, a scheduler gone, a worker killed on every try); the store stays incomplete and is refused
        by :func:`open_zarr`.  A worker that dies, or joins, during the build is no failure: the system and plan
        are recomputable dependencies (:func:`ship`), the block is rescheduled.
    TimeoutError
        The blocks did not finish within ``timeout`` seconds (the tasks are cancelled; the store is
        incomplete).
    ImportError
        Zarr or Dask's distributed is not installed (the ``distributed`` extra).

    References
    ----------
    Equation (5.1) (``T2``): the same symbolic model ``S_q(Sigma)`` as :func:`~stochabs_nb.abstraction.abstract`,
    bit for bit (every pair's successor depends on that pair alone).  Not from the paper: the distribution over
    a Dask cluster (https://distributed.dask.org) and the Zarr store it writes
    (:mod:`stochabs_nb.abstraction.chunked`).
    """
    t_start = time.perf_counter()
    retries = _coerce.integer("retries", retries, low=0, high=100)
    if relation not in (None, "boxes"):
        raise _coerce.InputError(
            f"relation={relation!r}: a distributed build stores successors='all' as successor boxes only; "
            "build the CSR in-process (model.to_memory().with_csr()) if you need it."
        )
    chunk_states = _coerce.integer("chunk_states", chunk_states, low=1, allow_none=True)
    if timeout is not None:
        timeout = _coerce.real("timeout", timeout, positive=True)
    plan = _plan_for(system, tau, eta, mu, successors, inputs, rtol, None, relation)
    grid = Grid(system.D, plan.eta, memory_budget=None)
    N, k, n = grid.n_states, plan.inputs.shape[0], grid.dim
    item = np.dtype(grid.index_dtype).itemsize
    limits = worker_memory_limits(client)
    nw = len(limits)
    if chunk_states is None:
        chunk_states = min(default_chunk_states(k, item), max(1, -(-N // (4 * nw))))
    lim = int(WORKER_FRACTION * min(limits.values()))
    need = block_memory(min(chunk_states, N), k, n, plan.linear, plan.successors, item)
    require(
        need,
        f"Building one block of {min(chunk_states, N)} states x {k} inputs on a worker",
        lim,
        suggestion=f"Use a smaller chunk_states or workers with more memory (each has "
        f"{format_bytes(min(limits.values()))}; {WORKER_FRACTION:.0%} is used).",
    )
    codes_dtype = None
    if plan.successors == "all":
        from stochabs_nb.abstraction import ranges as _r

        codes_dtype = _r.code_dtype(n, _r.offset_bound(plan.eta))
    meta = {
        "system_fingerprint": system.fingerprint(),
        "eta": float(plan.eta),
        "tau": float(plan.tau),
        "mu": None if plan.mu is None else float(plan.mu),
        "successors_mode": plan.successors,
        "max_integration_error": 0.0,
        "integration_error_rigorous": False,
        "build_time_s": 0.0,
        "memory_bytes": 0,
    }
    path = create_store(
        store,
        grid,
        plan.inputs,
        meta,
        chunk_states=chunk_states,
        index_dtype=grid.index_dtype,
        boxes_codes_dtype=codes_dtype,
        overwrite=overwrite,
    )
    nch = -(-N // chunk_states)
    results = _run_blocks(client, path, system, plan, N, chunk_states, nch, retries, timeout)
    results.sort(key=lambda r: r["block"])
    rig = all(r["rigorous"] for r in results)
    max_err = max((r["max_error"] for r in results), default=0.0)
    if plan.successors == "all":
        import zarr

        from stochabs_nb.abstraction import ranges as _r

        sides = [r["side"] for r in results]
        pairs = np.concatenate([s[0] for s in sides]).astype(np.int64)
        lo = np.concatenate([s[1] for s in sides]).reshape(-1, n).astype(np.int64)
        hi = np.concatenate([s[2] for s in sides]).reshape(-1, n).astype(np.int64)
        order = np.argsort(pairs, kind="stable")
        g = zarr.open_group(path, mode="r+")
        g.create_array("shapes", data=np.ascontiguousarray(_r.shape_table(n, _r.offset_bound(plan.eta))))
        g.create_array("outside_pairs", data=pairs[order])
        g.create_array("outside_lo", data=lo[order])
        g.create_array("outside_hi", data=hi[order])
    if not math.isfinite(max_err):
        raise StoreError(f"{path!r}: a block reported a non-finite integration error bound; the build is refused.")
    mem = N * k * item + (N * k * np.dtype(codes_dtype).itemsize if codes_dtype is not None else 0)
    finish_store(
        path,
        max_integration_error=float(max_err),
        integration_error_rigorous=bool(rig),
        build_time_s=time.perf_counter() - t_start,
        memory_bytes=int(mem + grid.memory_bytes()),
        build_stats={
            "blocks": nch,
            "workers": nw,
            "pairs": N * k,
            "block_seconds": float(sum(r["seconds"] for r in results)),
            "per_block_bytes": int(need),
        },
    )
    return open_zarr(path, verify=False)
