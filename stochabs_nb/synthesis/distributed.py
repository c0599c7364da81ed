"""Synthesis on a Dask cluster: the fixpoints of the product game as iterations over blocks of states.

The model's successors stay on the workers, one Zarr block (:mod:`stochabs_nb.abstraction.chunked`) per task
result; the driver holds only sets over the product's controller vertices ``V0`` (automaton states x abstract
states) and the strategy.  Zielonka's algorithm is the in-process one (:class:`stochabs_nb.synthesis.games._Game`'s
``zielonka`` and ``solve``, reused as they are); each attractor is computed layer by layer: the driver broadcasts the
current attractor and its last layer (bitsets and the layer's vertex ids), every worker computes the controllable
(or forced) predecessors of its blocks, the driver merges them into the next layer.  The product with the automaton
stays implicit (the kernels read ``delta[q, letter[x']]``).

Bit-identical to the in-process solver: the in-process attractor is a breadth-first search whose queue is ordered by
layers; within a layer a vertex comes in the order of ``(position of the vertex that attracted it, pair, automaton
state)`` and takes the input of the first pair that attracted it.  The layer kernels return exactly those keys, and
the driver orders each new layer by them, so the strategies (not only the winning sets) equal the in-process ones.

Every value a task needs travels as a recomputable dependency (:func:`~stochabs_nb.abstraction.distributed.ship`:
the constants, each layer's bitsets), and the blocks are tasks reading the store: a worker that dies is replaced
by Dask recomputing what it held, a worker that joins fetches or recomputes it (scattered data lost with its last
worker could not be recovered).

Both semantics: the deterministic one reads the blocks' successors; the game semantics of ``successors="all"``
reads the blocks' explicit rows, which each worker expands from the block's successor boxes
(:mod:`stochabs_nb.abstraction.boxes`, the Numba row kernels of the abstraction) or reads from a store holding the
CSR.  In the game semantics an environment vertex ``(q, x, u)`` is attracted when the last of its successors is, so
its layer key is the largest queue position among them, as in the in-process counters.  The driver holds the
environment vertices' mask (one byte per automaton state and pair) besides the controller vertices' sets.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any, Mapping, Optional

import numpy as np

from stochabs_nb._kernels import chunked as _KC
from stochabs_nb.abstraction.distributed import _block_error, _cluster_hint, ship, worker_memory_limits
from stochabs_nb._kernels import games as _K
from stochabs_nb.core import coerce as _coerce
from stochabs_nb.core.memory import MemoryBudgetError, budget, format_bytes, require
from stochabs_nb.synthesis.controller import Controller
from stochabs_nb.synthesis.games import _Game, normalize_semantics
from stochabs_nb.synthesis.solver import _check_labels_spec, _controller, _formula_aps, _game_outcome, _solve_info
from stochabs_nb.synthesis.labels import label_letters, occurring_letters
from stochabs_nb.synthesis.spec import (
    SpecError,
    _short,
    translate,
)

__all__ = ["synthesize_distributed", "worker_memory_limits", "MemoryBudgetError"]

#: share of a worker's memory limit the blocks and a layer's buffers may take (Dask pauses a worker at 80 %)
WORKER_FRACTION = 0.5

_MODELS: dict = {}  # per worker process: path -> ChunkedModel (opened once)


def _open(path, store_id):
    m = _MODELS.get((path, store_id))
    if m is None:
        from stochabs_nb.abstraction.chunked import StoreError, open_zarr

        m = open_zarr(path, verify=False, allow_version_mismatch=True)
        if m.store_id != store_id:
            raise StoreError(f"{path!r} was rewritten while the synthesis ran (another store id); run it again.")
        if len(_MODELS) > 8:
            _MODELS.pop(next(iter(_MODELS)))
        _MODELS[(path, store_id)] = m
    return m


def _load_block(path, store_id, i):
    m = _open(path, store_id)
    a, _ = m.block_range(i)
    s = m.chunk(i)["successors"]
    return a, s


def _load_rows(path, store_id, i):
    """Block ``i`` as ``(a, indptr, indices)``: the explicit rows of its pairs (from the store's CSR or boxes)."""
    m = _open(path, store_id)
    a, b = m.block_range(i)
    c = m.chunk(i)  # every block checked (indices, indptr, codes, outside pairs) before a kernel reads it
    if "post_indptr" in c:
        return a, np.ascontiguousarray(c["post_indptr"], np.int64), np.ascontiguousarray(c["post_indices"])
    from stochabs_nb._kernels import abstraction as _ka
    from stochabs_nb.abstraction.plan import LatticeArgs

    tabs = _MODELS.get(("tables", path, store_id))
    if tabs is None:
        tabs = dict(m._box_tables())  # checked on open: lo <= 0 <= hi, side boxes in bounds, meeting the outside
        tabs["la"] = LatticeArgs(m.grid)
        _MODELS[("tables", path, store_id)] = tabs
    k = m.n_inputs
    op = tabs["outside_pairs"]
    lo_i, hi_i = np.searchsorted(op, a * k), np.searchsorted(op, b * k)
    sel = (op[lo_i:hi_i] - a * k).astype(np.int64)
    la = tabs["la"]
    succ = np.ascontiguousarray(c["successors"])
    codes = np.ascontiguousarray(c["codes"])
    args = (succ, codes, tabs["shapes"], sel, tabs["outside_lo"][lo_i:hi_i], tabs["outside_hi"][lo_i:hi_i])
    lat = (la.shape, la.strides, la.is_box, la.s2l, la.l2s)
    Pb = (b - a) * k
    counts = np.empty(Pb, np.int64)
    _ka.box_row_counts(0, Pb, *args, *lat, counts)
    indptr = np.zeros(Pb + 1, np.int64)
    np.cumsum(counts, out=indptr[1:])
    indices = np.empty(int(indptr[-1]), succ.dtype)
    _ka.box_row_fill(0, Pb, *args, *lat, indptr, indices)
    return a, indptr, indices


def _t_live(blk, const, alive0):
    a, ip, ix = blk
    letter, delta, N, M = const
    return _KC.live_block(a, ip, ix, alive0, letter, delta, N, M)


def _t_attr0g(blk, const, alive0, alive1, attr, fr_ids, fr_pos):
    a, ip, ix = blk
    letter, delta, N, M = const
    return _KC.attr0_game_layer(a, ip, ix, letter, delta, alive0, alive1, attr, fr_ids, fr_pos, N, M)


def _t_rest0g(blk, const, alive0, alive1, attr):
    a, ip, ix = blk
    letter, delta, N, M = const
    return _KC.rest1_after_attr0(a, ip, ix, letter, delta, alive0, alive1, attr, N, M)


def _t_attr1g(blk, const, alive0, alive1, attr):
    a, ip, ix = blk
    letter, delta, N, M = const
    return _KC.attr1_game_layer(a, ip, ix, letter, delta, alive0, alive1, attr, N, M)


def _t_rest1g(blk, const, alive1, attr):
    a, ip, ix = blk
    letter, delta, N, M = const
    return _KC.rest1_after_attr1(a, ip, ix, letter, delta, alive1, attr, N, M)


def _t_stayg(blk, const, U, alive0, alive1):
    a, ip, ix = blk
    letter, delta, N, M = const
    return _KC.choose_stay_game_block(a, ip, ix, U, alive0, alive1, letter, delta, N, M)


def _t_attr0(blk, const, alive0, attr, fr_ids, fr_pos):
    a, s = blk
    letter, delta, N, _ = const
    return _KC.attr0_det_layer(a, s, letter, delta, alive0, attr, fr_ids, fr_pos, N)


def _t_attr1(blk, const, alive0, attr):
    a, s = blk
    letter, delta, N, _ = const
    return _KC.attr1_det_layer(a, s, letter, delta, alive0, attr, N)


def _t_stay(blk, const, U, alive0):
    a, s = blk
    letter, delta, N, _ = const
    return _KC.choose_stay_det_block(a, s, U, alive0, letter, delta, N)


def _bits(mask):
    return np.packbits(np.asarray(mask).view(bool), bitorder="little")


class _ModeOf:
    """What :func:`normalize_semantics` reads of a Zarr-backed model, without loading its arrays."""

    def __init__(self, model):
        self.successors_mode = model.successors_mode
        rel = model.successors_mode == "all" and (model.has_boxes or model.has_csr)
        self.boxes = True if rel else None
        self.post_indptr = self.post_indices = self.boxes


class _DistGame:
    """The product game with its successors on the workers; Zielonka's driver is :class:`_Game`'s."""

    zielonka = _Game.zielonka
    solve = _Game.solve
    _minus = staticmethod(_Game._minus)

    def __init__(self, client, blocks, letter, aut, N, M, semantics="deterministic", deadline=None, timeout=None):
        self.client = client
        self.blocks = blocks
        self.N, self.M, self.A = N, M, aut.n_aut
        self.letter = np.ascontiguousarray(letter, dtype=np.int32 if letter.dtype.itemsize <= 4 else np.int64)
        self.delta = np.ascontiguousarray(aut.delta, dtype=np.int32)
        self.semantics = semantics
        self.deadline, self.timeout = deadline, timeout
        self.alive_consistent = _K.consistent_mask(self.letter, self.delta, N)
        self.strat = np.full(self.A * N, -1, np.int32)
        self.n_attractors = 0
        self.n_layers = 0
        self.prio_node = np.repeat(aut.priority.astype(np.int32), N)
        self.const = ship(client, (self.letter, self.delta, N, M), "stochabs-game")
        if semantics == "game":
            self.alive1 = self._gather_pairs(self._map(_t_live, _bits(self.alive_consistent)))

    def _map(self, fn, *args):
        c = self.client
        sc = [ship(c, a, "stochabs-layer") for a in args]
        futs = [c.submit(fn, b, self.const, *sc, pure=False) for b in self.blocks]
        try:
            out = _gather(c, futs, fn.__name__[3:], self.deadline, self.timeout)
        except BaseException:
            c.cancel(futs)
            raise
        del futs, sc
        self.n_layers += 1
        return out

    def _gather_pairs(self, parts):
        """The blocks' ``(n_aut, rows * n_inputs)`` masks as one ``n_aut * n_states * n_inputs`` mask."""
        A, P = self.A, self.N * self.M
        out = np.zeros((A, P), np.uint8)
        o = 0
        for part in parts:
            out[:, o : o + part.shape[1]] = part
            o += part.shape[1]
        return out.reshape(-1)

    def _layers0(self, attr, run):
        """The controller attractor's layers from ``attr`` (its first layer): strategies and the queue order."""
        frontier = np.flatnonzero(attr).astype(np.int64)  # the queue's first layer: increasing vertex ids
        start = 0
        while frontier.size:
            order = np.argsort(frontier, kind="stable")
            fr_ids = np.ascontiguousarray(frontier[order])
            fr_pos = (start + order).astype(np.int64)
            res = run(_bits(attr), fr_ids, fr_pos)
            pos = np.concatenate([r[0] for r in res])
            if not pos.size:
                break
            pair = np.concatenate([r[1] for r in res])
            q = np.concatenate([r[2] for r in res])
            v = np.concatenate([r[3] for r in res])
            u = np.concatenate([r[4] for r in res])
            o = np.lexsort((q, pair, pos))
            start += frontier.size
            frontier = v[o]
            attr[v] = 1
            self.strat[v] = u

    def _layers1(self, attr, run):
        while True:
            new = np.concatenate(run(_bits(attr)))
            if not new.size:
                break
            attr[new] = 1

    def attr(self, player, alive0, alive1, target):
        """Attractor of ``target`` for ``player`` inside ``alive0``; as :meth:`_Game.attr` (strategies written)."""
        self.n_attractors += 1
        attr = (np.asarray(alive0).view(bool) & np.asarray(target).view(bool)).view(np.uint8).copy()
        a0 = _bits(alive0)
        if self.semantics == "deterministic":
            if player == 0:
                self._layers0(attr, lambda at, fi, fp: self._map(_t_attr0, a0, at, fi, fp))
            else:
                self._layers1(attr, lambda at: self._map(_t_attr1, a0, at))
            return attr, None
        a1 = _bits(alive1)
        if player == 0:
            self._layers0(attr, lambda at, fi, fp: self._map(_t_attr0g, a0, a1, at, fi, fp))
            rest = self._gather_pairs(self._map(_t_rest0g, a0, a1, _bits(attr)))
        else:
            self._layers1(attr, lambda at: self._map(_t_attr1g, a0, a1, at))
            rest = self._gather_pairs(self._map(_t_rest1g, a1, _bits(attr)))
        return attr, rest

    def choose_stay(self, U, alive0, alive1):
        """For every vertex of ``U`` an input staying in the subgame (as the in-process ``choose_stay_*``)."""
        if self.semantics == "deterministic":
            res = self._map(_t_stay, _bits(U), _bits(alive0))
        else:
            res = self._map(_t_stayg, _bits(U), _bits(alive0), _bits(alive1))
        for v, u in res:
            self.strat[v] = u


def _gather(client, futs, what, deadline=None, timeout=None):
    """The results of one layer's block tasks; a failure names its block, a deadline passed raises TimeoutError."""
    from distributed import wait

    left = None if deadline is None else deadline - time.perf_counter()
    try:
        if left is not None:
            wait(futs, timeout=max(left, 1e-3))
        return client.gather(futs)
    except TimeoutError as exc:
        if not any(f.status == "error" for f in futs):
            raise TimeoutError(
                f"The distributed synthesis did not finish within timeout={timeout} s (in a {what!r} layer, "
                f"{sum(f.status != 'finished' for f in futs)} of {len(futs)} blocks left); the tasks are cancelled. "
                "Run it again with a larger timeout or more workers."
            ) from exc
        raise _failed(client, futs, what, exc)  # its __cause__ is exc (or it is exc, with a note)
    except Exception as exc:  # noqa: BLE001 - a worker's error, a KilledWorker, a cancelled task
        raise _failed(client, futs, what, exc)


def _failed(client, futs, what, exc):
    """The error of a layer: the first failed block's own exception (its class kept), the block named."""
    i = next((n for n, f in enumerate(futs) if f.status in ("error", "cancelled")), None)
    where = f"Block {i} of the store" if i is not None else "A block of the store"
    where += f" (a {what!r} layer of the distributed synthesis)"
    if isinstance(exc, ValueError):
        return _block_error(exc, where)
    hint = _cluster_hint(client, exc)
    err = RuntimeError(f"{where} failed: {type(exc).__name__}: {exc}{hint}; run the synthesis again.")
    err.__cause__ = exc
    return err


def _check_workers(client, model, A, sem="deterministic"):
    """Refuse, before loading anything, blocks or layer buffers that do not fit the workers' memory."""
    limits = worker_memory_limits(client)
    nw = len(limits)
    lim = int(WORKER_FRACTION * min(limits.values()))
    N, M = model.n_states, model.n_inputs
    item = model.successors_dtype.itemsize
    per_block = model.chunk_states * M * item
    if sem == "game":  # the block's explicit rows (3^n entries per pair at most) and the environment bitsets
        per_block = model.chunk_states * M * (8 + item * 3**model.grid.dim)
    nblk = model.n_chunks
    share = -(-nblk // nw) * per_block  # the blocks a worker holds (an even spread)
    bcast = 4 * N + 3 * (A * N // 8 + 1) + 16 * A * N  # letter, bitsets, a layer's ids and positions (worst case)
    if sem == "game":
        bcast += A * N * M // 8 + 1 + A * model.chunk_states * M  # alive1's bitset, a block's environment mask
    out = 40 * model.chunk_states * A  # one layer's result of a block
    need = share + bcast + 2 * out
    require(
        per_block + bcast + 2 * out,
        f"One block of {model.chunk_states} states x {M} inputs and a layer's buffers on a worker",
        lim,
        suggestion=f"Rewrite the store with a smaller chunk_states (to_zarr(model, path, chunk_states=...)) or give "
        f"the workers more memory (each has {format_bytes(min(limits.values()))}; {WORKER_FRACTION:.0%} is used).",
    )
    require(
        need,
        f"The successors of {N} states x {M} inputs spread over {nw} workers ({format_bytes(share)} each)",
        lim,
        suggestion=f"Add workers or memory (each has {format_bytes(min(limits.values()))}; "
        f"{WORKER_FRACTION:.0%} is used).",
    )
    return {"workers": nw, "worker_limit": min(limits.values()), "per_worker_bytes": need}


def synthesize_distributed(
    model,
    spec: str,
    labels: Mapping[str, Any],
    *,
    client,
    semantics: Optional[str] = None,
    system=None,
    memory_budget=None,
    timeout=None,
) -> Controller:
    """Synthesise a controller on a Dask cluster; the same :class:`Controller` as :func:`synthesize`, bit for bit.

    Parameters
    ----------
    model : ChunkedModel or SymbolicModel
        A Zarr-backed model (:func:`~stochabs_nb.abstraction.chunked.open_zarr` or a distributed build), read block
        by block on the workers; an in-memory model is refused (use :func:`synthesize`).
    spec : str
        LTL formula in Spot's syntax over the label names.
    labels : mapping
        ``{proposition: Box or BoxUnion}``.
    client : distributed.Client
        The cluster.
    semantics : {"deterministic", "game"}, optional
        As :func:`synthesize` (default: ``"deterministic"`` for ``successors="nearest"``, ``"game"`` for
        ``"all"``).
    system : LinearSystem or NonlinearSystem, optional
        When given, the model's ``system_fingerprint`` must match ``system.fingerprint()``.
    memory_budget : int, optional
        Bytes the driver may use for the product's sets (default: half the available memory).
    timeout : float, optional
        Seconds the solve may take on the cluster (default: no limit); on expiry the layer's tasks are cancelled
        and ``TimeoutError`` is raised.

    Returns
    -------
    Controller
        ``info`` also holds ``n_layers`` (broadcast rounds), ``workers`` and ``per_worker_bytes``.

    Raises
    ------
    SpecError
        As :func:`~stochabs_nb.synthesis.synthesize`; also a model that is not Zarr-backed.
    InputError
        A ``memory_budget`` that is not a positive number of bytes, a ``timeout`` that is not a positive number.
    MemoryBudgetError
        The automaton's table does not fit the memory budget, a block and a layer's buffers do not fit a worker's
        memory (from ``client.scheduler_info()``), the blocks do not fit the workers together, or the product's
        sets do not fit the driver.
    ValueError
        A cluster without workers.
    StoreError
        A block that fails its checks when a worker reads it, or a store rewritten while the synthesis runs
        (raised on the worker, re-raised here with the block named).
    RuntimeError
        A client that is closed or has lost its scheduler; a block's task that failed otherwise (the message
        names the block and the worker's error).  A worker that dies or joins during the solve is no failure:
        the blocks and the broadcast values are recomputable tasks (Dask reschedules them).
    TimeoutError
        The solve did not finish within ``timeout`` seconds.
    ImportError
        Spot, Zarr or Dask's distributed is not installed.

    References
    ----------
    Not from the paper: the same algorithm as :func:`~stochabs_nb.synthesis.synthesize` (Spot's translation,
    Zielonka's algorithm on the product with ``S_q(Sigma)`` of Equation (5.1) (``T2``)), its attractors computed
    layer by layer over the blocks of a Zarr store on a Dask cluster (https://distributed.dask.org); the controller
    is that of the in-process solver, bit for bit, and carries the same guarantees.
    """
    from stochabs_nb.abstraction.chunked import ChunkedModel

    t0 = time.perf_counter()
    if timeout is not None:
        timeout = _coerce.real("timeout", timeout, positive=True)
    if not isinstance(model, ChunkedModel):
        raise SpecError(
            f"synthesize_distributed needs a Zarr-backed model (to_zarr(model, path) or a distributed build), got "
            f"{_short(model)}; an in-memory model is solved by synthesize()."
        )
    if system is not None and getattr(system, "fingerprint", lambda: None)() != model.system_fingerprint:
        raise SpecError(
            f"The model was built for another system (model fingerprint {model.system_fingerprint}); rebuild it."
        )
    labels = _check_labels_spec(labels, spec)
    sem = normalize_semantics(semantics, _ModeOf(model))
    f, aps = _formula_aps(spec, labels)
    letter = label_letters(model, aps, labels)
    occ, letter_idx = occurring_letters(letter, len(aps))
    t1 = time.perf_counter()
    aut = translate(str(f), aps, memory_budget=memory_budget)
    t2 = time.perf_counter()
    N, M, A = model.n_states, model.n_inputs, aut.n_aut
    require(
        48 * A * N + 8 * N + (3 * A * N * M if sem == "game" else 0),
        f"The product's sets on the driver ({A} automaton states x {N} states)",
        budget(memory_budget),
        suggestion="Use a simpler formula, a coarser grid or a driver with more memory.",
    )
    wk = _check_workers(client, model, A, sem)
    game_aut = replace(aut, delta=np.ascontiguousarray(aut.delta[:, occ]), letters=occ)
    loader = _load_block if sem == "deterministic" else _load_rows
    blocks = [client.submit(loader, model.path, model.store_id, i, pure=False) for i in range(model.n_chunks)]
    try:
        deadline = None if timeout is None else time.perf_counter() + timeout
        game = _DistGame(client, blocks, letter_idx, game_aut, N, M, sem, deadline, timeout)
        t3 = time.perf_counter()
        win, doomed = game.solve()
        t4 = time.perf_counter()
    finally:
        del blocks
    winning, cause, strategy = _game_outcome(game, win, doomed, A, N)
    letter.setflags(write=False)
    info = {**_solve_info(aut, occ, (t0, t1, t2, t3, t4), game, n_layers=game.n_layers), "distributed": True, **wk}
    return _controller(model, spec, aps, labels, sem, letter, aut, strategy, winning, cause, info)
