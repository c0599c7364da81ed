"""Zarr-backed models, the distributed abstraction and the distributed synthesis (issue 13).

Every result is compared with the in-process path, exactly: successors, box codes and side tables, winning sets,
strategies and losing causes.  One LocalCluster of two single-threaded worker processes for the module.
"""

from __future__ import annotations

import os
import re

import numpy as np
import pytest

pytest.importorskip("zarr")
distributed = pytest.importorskip("distributed")

import dask  # noqa: E402

from stochabs_nb.abstraction import abstract  # noqa: E402
from stochabs_nb.abstraction import distributed as AD  # noqa: E402
from stochabs_nb.abstraction.chunked import (  # noqa: E402
    ChunkedModel,
    StoreError,
    create_store,
    finish_store,
    open_zarr,
    to_zarr,
    write_block,
)
from stochabs_nb.abstraction.model import SymbolicModel  # noqa: E402
from stochabs_nb.core.memory import MemoryBudgetError  # noqa: E402
from stochabs_nb.sets.boxes import Box  # noqa: E402
from stochabs_nb.simulation import simulate  # noqa: E402
from stochabs_nb.studies.cases import get_case, paper_grid  # noqa: E402
from stochabs_nb.synthesis import synthesize  # noqa: E402
from stochabs_nb.synthesis import distributed as SD  # noqa: E402
from stochabs_nb.synthesis.spec import SpecError  # noqa: E402
from stochabs_nb.systems import LinearSystem  # noqa: E402

BOX_FIELDS = ("codes", "shapes", "outside_pairs", "outside_lo", "outside_hi")


def _compile_layer_kernels():
    """Compile (or load) the layer kernels once in this process, so that the two workers load them from Numba's
    cache instead of compiling them side by side on a cold cache."""
    from stochabs_nb._kernels import chunked as KC

    s = np.array([[1, 0], [2, 0], [2, -1]], np.int32)
    letter, delta = np.zeros(3, np.int32), np.zeros((1, 1), np.int32)
    bits, none = np.packbits(np.ones(3, np.uint8), bitorder="little"), np.zeros(1, np.uint8)
    ids, pos = np.array([2], np.int64), np.array([0], np.int64)
    ip, ix = np.arange(7, dtype=np.int64), s.reshape(-1).copy()
    pb = np.packbits(np.ones(6, np.uint8), bitorder="little")
    s.setflags(write=False)  # the blocks' successors are read-only on the workers (ChunkedModel.chunk)
    KC.attr0_det_layer(0, s, letter, delta, bits, none, ids, pos, 3)
    KC.attr1_det_layer(0, s, letter, delta, bits, none, 3)
    KC.choose_stay_det_block(0, s, bits, bits, letter, delta, 3)
    ro_ip, ro_ix = ip.copy(), ix.copy()
    ro_ip.setflags(write=False)
    ro_ix.setflags(write=False)
    for ip, ix in ((ip, ix), (ro_ip, ro_ix)):  # rows expanded from boxes (writable) or read from a CSR store
        KC.live_block(0, ip, ix, bits, letter, delta, 3, 2)
        KC.attr0_game_layer(0, ip, ix, letter, delta, bits, pb, none, ids, pos, 3, 2)
        KC.rest1_after_attr0(0, ip, ix, letter, delta, bits, pb, none, 3, 2)
        KC.attr1_game_layer(0, ip, ix, letter, delta, bits, pb, none, 3, 2)
        KC.rest1_after_attr1(0, ip, ix, letter, delta, pb, none, 3, 2)
        KC.choose_stay_game_block(0, ip, ix, bits, bits, pb, letter, delta, 3, 2)


@pytest.fixture(scope="module")
def client():
    _compile_layer_kernels()
    # one reschedule of a task whose worker died (the kill-once test), a KilledWorker on the second death
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        cluster = distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, memory_limit="2GiB"
        )
        c = distributed.Client(cluster)
        try:
            yield c
        finally:
            c.close()
            cluster.close()


def _linear(n):
    """A stable n-D linear system (a chain of coupled first-order lags, one input on the first state)."""
    A = -np.eye(n) * 0.8 + np.diag(np.full(n - 1, 0.3), -1) + np.diag(np.full(n - 1, 0.1), 1)
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    sig = [np.eye(n) * 0.05]
    return LinearSystem(A, B, sig, U=Box([-1.0], [1.0]), D=Box([-1.0] * n, [1.0] * n), name=f"chain{n}")


def _setups():
    """(name, system, tau, eta, mu, specs, labels) of the coarse test grids."""
    out = []
    for name, f in (("dc-motor", 8), ("pendulum", 8)):
        c = get_case(name)
        g = paper_grid(c)
        w, z = list(c.labels)
        specs = [c.spec, f"G {z}", f"G F {w}"]  # the case's own, safety, Büchi
        out.append((name, c.system, g["tau"], g["eta"] * f, g["mu"], specs, dict(c.labels)))
    for n, eta in ((3, 0.1), (4, 0.25)):
        lab = {"T": Box([-0.3] * n, [0.3] * n), "S": Box([-0.9] * n, [0.9] * n)}
        specs = ["F T & G S", "F G T", "F T"]  # reach-avoid, co-Büchi, reach
        out.append((f"chain{n}", _linear(n), 0.5, eta, 0.5, specs, lab))
    return out


SETUPS = _setups()


def _labels(labels, spec):
    words = set(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", spec))
    return {k: v for k, v in labels.items() if k in words}


def _same_boxes(m1, m2):
    b1, b2 = m1.boxes, m2.boxes
    return all(np.array_equal(getattr(b1, f), getattr(b2, f)) for f in BOX_FIELDS)


def _same_controller(c1, c2):
    assert np.array_equal(c1.winning, c2.winning)
    assert np.array_equal(c1.strategy, c2.strategy)
    assert np.array_equal(c1.losing_cause, c2.losing_cause)
    assert np.array_equal(c1.letter_of_state, c2.letter_of_state)


_MODELS = {}


def _model(i, mode):
    key = (i, mode)
    if key not in _MODELS:
        name, system, tau, eta, mu, _, _ = SETUPS[i]
        _MODELS[key] = abstract(system, tau, eta, mu, successors=mode, progress=False)
    return _MODELS[key]


# --------------------------------------------------------------------------------------------------------------
# Zarr storage, in-process
# --------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["nearest", "all"])
@pytest.mark.parametrize("i", [0, 1])
def test_zarr_roundtrip_and_consumers(tmp_path, i, mode):
    name, system, tau, eta, mu, specs, labels = SETUPS[i]
    m = _model(i, mode)
    z = to_zarr(m, tmp_path / "m.zarr", chunk_states=1000 + 37 * i)
    assert isinstance(z, ChunkedModel) and z.n_chunks == -(-m.n_states // z.chunk_states)
    z = open_zarr(tmp_path / "m.zarr", system=system)
    assert np.array_equal(z.successors, m.successors) and z.successors.dtype == m.successors.dtype
    if mode == "all":
        assert _same_boxes(z, m) and z.post_indptr is None
        assert z.n_transitions == m.n_transitions
        assert np.array_equal(z.post(5, 1), m.post(5, 1))
    mm = z.to_memory()
    assert isinstance(mm, SymbolicModel) and np.array_equal(mm.successors, m.successors)
    assert mm.max_integration_error == m.max_integration_error and mm.eta == m.eta and mm.tau == m.tau
    reg = labels[list(labels)[0]]
    assert np.array_equal(z.region(reg), m.region(reg))
    assert np.array_equal(z.region(reg, 0.05), m.region(reg, 0.05))
    for spec in specs[:2]:  # the deterministic semantics (the game on boxes: test_zarr_csr_relation, test_games_boxes)
        lab = _labels(labels, spec)
        sem = "deterministic"
        _same_controller(synthesize(z, spec, lab, semantics=sem), synthesize(m, spec, lab, semantics=sem))
    # save/load through the single-file format, and back to a store
    p = z.save(tmp_path / "m.npz")
    back = SymbolicModel.load(p)
    assert np.array_equal(back.successors, m.successors)
    z2 = to_zarr(back, tmp_path / "m2.zarr", chunk_states=999)
    assert np.array_equal(z2.successors, m.successors)
    if mode == "all":
        assert _same_boxes(z2, m)
    with pytest.raises(StoreError, match="exists"):
        to_zarr(m, tmp_path / "m2.zarr")


def test_zarr_csr_relation(tmp_path):
    m = _model(0, "all").with_csr()
    z = to_zarr(m, tmp_path / "c.zarr", chunk_states=4000)
    z = open_zarr(z.path)
    assert np.array_equal(z.post_indptr, m.post_indptr) and np.array_equal(z.post_indices, m.post_indices)
    assert np.array_equal(z.to_memory().post_indices, m.post_indices)
    name, system, tau, eta, mu, specs, labels = SETUPS[0]
    mc = z.to_memory()
    object.__setattr__(mc, "boxes", None)  # the CSR game (the box game is checked against it in test_games_boxes)
    mr = SymbolicModel.load(m.save(tmp_path / "c.npz"))
    object.__setattr__(mr, "boxes", None)
    lab = _labels(labels, specs[1])
    _same_controller(synthesize(mc, specs[1], lab, semantics="game"), synthesize(mr, specs[1], lab, semantics="game"))


def test_simulate_on_chunked_controller(tmp_path):
    name, system, tau, eta, mu, specs, labels = SETUPS[0]
    m = _model(0, "nearest")
    z = to_zarr(m, tmp_path / "s.zarr", chunk_states=5000)
    c1, c2 = synthesize(m, specs[1], _labels(labels, specs[1])), synthesize(z, specs[1], _labels(labels, specs[1]))
    x0 = m.grid.points(np.flatnonzero(c1.winning[c1.aut_init]))[:1][0]
    s1 = simulate(system, c1, x0, 3, 4, seed=7)
    s2 = simulate(system, c2, x0, 3, 4, seed=7)
    assert np.array_equal(s1.samples, s2.samples) and np.array_equal(s1.input_indices, s2.input_indices)


def test_incomplete_and_torn_stores_are_refused(tmp_path):
    m = _model(0, "nearest")
    path = tmp_path / "half.zarr"
    meta = {
        "system_fingerprint": m.system_fingerprint,
        "eta": m.eta,
        "tau": m.tau,
        "mu": m.mu,
        "successors_mode": "nearest",
        "max_integration_error": m.max_integration_error,
        "integration_error_rigorous": m.integration_error_rigorous,
        "build_time_s": 0.0,
        "memory_bytes": 0,
    }
    cs = m.n_states // 4 + 1  # four blocks
    create_store(path, m.grid, m.inputs, meta, chunk_states=cs, index_dtype=m.successors.dtype)
    write_block(path, 0, m.successors[:cs])
    # block 1 written without its marker (a writer that died between data and marker)
    import zarr

    zarr.open_group(str(path), mode="r+")["successors"][cs : 2 * cs] = m.successors[cs : 2 * cs]
    with pytest.raises(StoreError, match="incomplete"):
        open_zarr(path)
    with pytest.raises(StoreError, match="no completion marker"):
        finish_store(path)
    for i in range(1, 4):
        write_block(path, i, m.successors[i * cs : (i + 1) * cs])
    finish_store(path)
    z = open_zarr(path)
    assert np.array_equal(z.successors, m.successors)
    # a torn block: bytes that do not reproduce the marker are refused on open and on read
    zarr.open_group(str(path), mode="r+")["successors"][cs + 5] = np.full(m.n_inputs, 3, m.successors.dtype)
    with pytest.raises(StoreError, match="does not match its completion marker"):
        open_zarr(path)
    z = open_zarr(path, verify=False)
    with pytest.raises(StoreError, match="block 1"):
        z.chunk(1)
    with pytest.raises(StoreError, match="not a Zarr model store|not a stochabs_nb"):
        open_zarr(tmp_path / "nothing.zarr")


# --------------------------------------------------------------------------------------------------------------
# distributed build and synthesis
# --------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["nearest", "all"])
@pytest.mark.parametrize("i", range(len(SETUPS)))
def test_distributed_equals_in_process(client, tmp_path, i, mode):
    name, system, tau, eta, mu, specs, labels = SETUPS[i]
    m = _model(i, mode)
    cs = max(1, m.n_states // 4 + 3)
    z = AD.abstract_distributed(system, tau, eta, mu, mode, client=client, store=tmp_path / "d.zarr", chunk_states=cs)
    assert z.n_chunks == -(-m.n_states // cs) >= 4
    assert np.array_equal(z.successors, m.successors) and z.successors.dtype == m.successors.dtype
    assert z.max_integration_error == m.max_integration_error
    assert z.integration_error_rigorous == m.integration_error_rigorous
    if mode == "all":
        assert _same_boxes(z, m)
    # nearest: the deterministic semantics for every objective; all: the game semantics on the distributed boxes
    sem = "deterministic" if mode == "nearest" else None
    for spec in specs if mode == "nearest" else specs[:2]:
        lab = _labels(labels, spec)
        ref = synthesize(m, spec, lab, semantics=sem)
        got = SD.synthesize_distributed(z, spec, lab, client=client, semantics=sem)
        assert got.semantics == ref.semantics == ("deterministic" if mode == "nearest" else "game")
        _same_controller(got, ref)
        assert got.info["distributed"] and got.info["n_layers"] >= 1


def test_distributed_game_on_csr_store(client, tmp_path):
    name, system, tau, eta, mu, specs, labels = SETUPS[1]
    m = _model(1, "all")
    mc = m.with_csr()
    object.__setattr__(mc, "boxes", None)  # a store with the explicit relation only
    z = to_zarr(mc, tmp_path / "csr.zarr", chunk_states=m.n_states // 3 + 1)
    assert z.has_csr and not z.has_boxes
    for spec in specs[:2]:
        lab = _labels(labels, spec)
        _same_controller(SD.synthesize_distributed(z, spec, lab, client=client), synthesize(m, spec, lab))


def test_distributed_refusals(client, tmp_path, monkeypatch):
    name, system, tau, eta, mu, specs, labels = SETUPS[2]
    m = _model(2, "all")
    z = to_zarr(m, tmp_path / "r.zarr", chunk_states=500)
    with pytest.raises(SpecError, match="Unknown semantics"):
        SD.synthesize_distributed(z, specs[0], labels, client=client, semantics="bogus")
    with pytest.raises(SpecError, match="Zarr-backed"):
        SD.synthesize_distributed(m, specs[0], labels, client=client)
    monkeypatch.setattr(SD, "WORKER_FRACTION", 1e-7)
    with pytest.raises(MemoryBudgetError, match="smaller chunk_states"):
        SD.synthesize_distributed(z, specs[0], labels, client=client, semantics="deterministic")
    monkeypatch.setattr(AD, "WORKER_FRACTION", 1e-7)
    with pytest.raises(MemoryBudgetError, match="smaller chunk_states"):
        AD.abstract_distributed(system, tau, eta, mu, client=client, store=tmp_path / "x.zarr")
    assert not os.path.exists(tmp_path / "x.zarr")  # refused before the store is created
    with pytest.raises(ValueError, match="eta"):
        AD.abstract_distributed(system, tau, -1.0, mu, client=client, store=tmp_path / "y.zarr")


def _killer(always):
    """A block writer that kills its own worker process half-way (once per marker file, or always)."""
    import zarr

    import stochabs_nb.abstraction.chunked as ch

    def killer(path, i, successors, codes=None):
        flag = os.path.join(os.path.dirname(os.fspath(path)), "killed-once")
        try:
            os.close(os.open(flag, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            first = True
        except FileExistsError:
            first = False
        if first or always:
            g = zarr.open_group(os.fspath(path), mode="r+")
            cs = int(g.attrs["chunk_states"])
            g["successors"][i * cs : i * cs + len(successors) // 2] = successors[: len(successors) // 2]
            os._exit(1)  # the worker process dies between the data and the marker
        return ch.write_block(path, i, successors, codes)

    return killer


class _KillPlugin(distributed.WorkerPlugin):
    """Installed on every worker, also on those the nanny restarts after a death."""

    def __init__(self, always):
        self.always = always

    def setup(self, worker):
        import stochabs_nb.abstraction.distributed as d

        d.write_block = _killer(self.always)

    def teardown(self, worker):
        import stochabs_nb.abstraction.chunked as ch
        import stochabs_nb.abstraction.distributed as d

        d.write_block = ch.write_block


def _set_allowed_failures(n, dask_scheduler=None):
    dask_scheduler.allowed_failures = n


@pytest.mark.parametrize("always", [False, True])
def test_worker_killed_mid_build(client, tmp_path, always):
    name, system, tau, eta, mu, specs, labels = SETUPS[2]
    m = _model(2, "nearest")
    store = tmp_path / "k" / "m.zarr"
    store.parent.mkdir()
    # no wait for both workers: a worker killed by the previous test may still be restarting, the system and plan
    # are recomputable tasks (before: scattered data lost with the only worker holding it, test_distributed_faults)
    client.register_plugin(_KillPlugin(always), name="killer")
    try:
        if not always:  # the scheduler reschedules the block of the dead worker: the build finishes
            z = AD.abstract_distributed(
                system, tau, eta, mu, client=client, store=store, chunk_states=m.n_states // 4 + 1, retries=1
            )
            assert np.array_equal(z.successors, m.successors)
            assert np.array_equal(open_zarr(store).successors, m.successors)
        else:  # every try dies: a clear error, and the half-written store is refused
            # a KilledWorker at the first death (the system and plan are recomputable now: with the module's one
            # allowed failure every block would kill a worker twice before failing, restarts the load makes slow)
            client.run_on_scheduler(_set_allowed_failures, 0)
            with pytest.raises(RuntimeError, match="failed after .* retries.*KilledWorker.*incomplete"):
                AD.abstract_distributed(
                    system, tau, eta, mu, client=client, store=store, chunk_states=m.n_states // 4 + 1, retries=0
                )
            with pytest.raises(StoreError, match="incomplete"):
                open_zarr(store)
    finally:
        client.run_on_scheduler(_set_allowed_failures, 1)
        client.unregister_worker_plugin("killer")
        client.wait_for_workers(2, timeout=180)
    assert (tmp_path / "k" / "killed-once").exists()


def test_executor_keywords_of_abstract_and_synthesize(client, tmp_path):
    """``abstract(..., executor=client, store=...)`` and ``synthesize(..., executor=client)`` are the distributed
    paths: the same model and controller as in process; half the arguments is refused before any work."""
    from stochabs_nb.abstraction import abstract
    from stochabs_nb.abstraction.chunked import ChunkedModel
    from stochabs_nb.core.coerce import InputError

    name, system, tau, eta, mu, specs, labels = SETUPS[0]
    m = _model(0, "nearest")
    z = abstract(system, tau, eta, mu, executor=client, store=tmp_path / "k.zarr", chunk_size=m.n_states // 3 + 1)
    assert isinstance(z, ChunkedModel) and np.array_equal(z.successors, m.successors)
    lab = _labels(labels, specs[0])
    _same_controller(synthesize(z, specs[0], lab, executor=client), synthesize(m, specs[0], lab))
    for kw in ({"executor": client}, {"store": tmp_path / "x.zarr"}):
        with pytest.raises(InputError, match="executor= .* and store="):
            abstract(system, tau, eta, mu, **kw)


# --------------------------------------------------------------------------------------------------------------
# a store read from disk is untrusted: content checks on open and on every block (the digests are no boundary)
# --------------------------------------------------------------------------------------------------------------
def _small_system():
    return LinearSystem(
        A=[[0.5, 0], [0, 0.5]],
        B=[[1.0, 0], [0, 1.0]],
        sigmas=[[[0.01, 0], [0, 0.01]]],
        U=Box([-1, -1], [1, 1]),
        D=Box([-2, -2], [2, 2]),
    )


_SMALL = {}


def _small(relation):
    if relation not in _SMALL:
        inputs = np.array([[0, 0], [1, 0], [-1, 0.0]])
        _SMALL[relation] = abstract(_small_system(), 0.5, 0.25, successors="all", inputs=inputs, relation=relation)
    return _SMALL[relation]


def _resign(path, block=None):
    """What an attacker does after editing a store: recompute the block marker and the content SHA-256."""
    import zarr

    from stochabs_nb.abstraction import _storecheck as chk
    from stochabs_nb.abstraction.chunked import _digest

    g = zarr.open_group(str(path), mode="r+")
    at = dict(g.attrs)
    if block is not None:
        cs, k = int(at["chunk_states"]), int(at["n_inputs"])
        a, b = block * cs, min(int(at["n_states"]), (block + 1) * cs)
        parts = [np.asarray(g["successors"][a:b])]
        if at["boxes"]:
            parts.append(np.asarray(g["codes"][a:b]))
        if at["csr"]:
            ip = np.asarray(g["post_indptr"][a * k : b * k + 1])
            parts += [ip, np.asarray(g["post_indices"][max(0, int(ip[0])) : max(0, int(ip[-1]))])]
        g["chunk_digest"][block : block + 1] = np.array([_digest(*parts)], np.uint64)
    small = {n: np.asarray(g[n][:]) for n in chk.DIGEST_ARRAYS if n in g}
    g.update_attributes({chk.DIGEST_KEY: chk.content_digest(at, small)})
    return g


def test_crafted_csr_indptr_refused_before_a_kernel(tmp_path):
    """(a) a non-monotone indptr with both digests recomputed: refused on open and on the worker's read, no crash."""
    import subprocess
    import sys

    m = _small("csr")
    p = tmp_path / "a.zarr"
    to_zarr(m, p)
    g = _resign(p)
    ip = np.array(g["post_indptr"][:])
    ip[5] = -(10**12)
    g["post_indptr"][:] = ip
    _resign(p, block=0)
    with pytest.raises(StoreError, match=r"post_indptr\[5\] = -1000000000000 decreases"):
        open_zarr(p)
    z = open_zarr(p, verify=False)  # what the workers open
    with pytest.raises(StoreError, match="block 0"):
        SD._load_rows(str(p), z.store_id, 0)
    # the reviewer's crash case, in a child process: the worker path must refuse, never reach live_block
    code = (
        "import sys, numpy as np\n"
        "from stochabs_nb.abstraction.chunked import open_zarr, StoreError\n"
        "from stochabs_nb.synthesis import distributed as SD\n"
        "from stochabs_nb._kernels import chunked as KC\n"
        f"z = open_zarr({str(p)!r}, verify=False)\n"
        "try:\n"
        "    a, ip, ix = SD._load_rows(z.path, z.store_id, 0)\n"
        "except StoreError as e:\n"
        "    print('refused:', e); sys.exit(0)\n"
        "N = z.n_states\n"
        "KC.live_block(a, ip, ix, np.packbits(np.ones(N, np.uint8), bitorder='little'), np.zeros(N, np.int32),\n"
        "              np.zeros((1, 1), np.int32), N, z.n_inputs)\n"
        "print('accepted'); sys.exit(3)\n"
    )
    env = dict(os.environ, PYTHONPATH=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0 and "refused:" in r.stdout and "post_indptr[5]" in r.stdout, (r.returncode, r.stderr)
    # the other block checks: an index out of range, an empty row, a nearest successor missing from its row
    for edit, msg in (
        (lambda ip, ix, s: ix.__setitem__(7, m.n_states), r"post_indices\[7\].*outside \[-1, 289\)"),
        (lambda ip, ix, s: ip.__setitem__(slice(1, 2), ip[0]), "leaves an empty row"),
        (lambda ip, ix, s: s.__setitem__((0, 0), (int(s[0, 0]) + 50) % m.n_states), "not among the related"),
    ):
        to_zarr(m, p, overwrite=True)
        g = _resign(p)
        ip, ix, s = (np.array(g[n][:]) for n in ("post_indptr", "post_indices", "successors"))
        edit(ip, ix, s)
        g["post_indptr"][:], g["post_indices"][:], g["successors"][:] = ip, ix, s
        _resign(p, block=0)
        with pytest.raises(StoreError, match=msg):
            open_zarr(p)
        with pytest.raises(StoreError, match=msg):
            SD._load_rows(str(p), open_zarr(p, verify=False).store_id, 0)


def test_crafted_side_boxes_refused(tmp_path):
    """(b) every side box moved onto the centre state (no sink) would make every state winning: refused."""
    m = _small("boxes")
    assert m.boxes.outside_pairs.size
    p = tmp_path / "b.zarr"
    to_zarr(m, p)
    import zarr

    g = zarr.open_group(str(p), mode="r+")
    c = np.array(m.grid.shape) // 2
    lo = np.array(g["outside_lo"][:])
    lo[:] = c
    g["outside_lo"][:], g["outside_hi"][:] = lo, lo
    with pytest.raises(StoreError, match="content_sha256"):  # an accident: the digest catches it
        open_zarr(p)
    _resign(p)  # an attacker: the digest matches, the content check refuses (on the workers' open too)
    for verify in (True, False):
        with pytest.raises(StoreError, match=r"outside box 0 .* lies inside \[D\]_eta.*sink -1"):
            open_zarr(p, verify=verify)
    # independent check of the rule on the honest model: every side box's row holds the sink
    assert all(m.boxes.row_reference(int(q))[0] == -1 for q in m.boxes.outside_pairs)
    assert (
        synthesize(
            open_zarr(to_zarr(m, p, overwrite=True).path), "G a", {"a": Box([-2, -2], [2, 2])}
        ).initial_winning.sum()
        == 0
    )


def test_crafted_shapes_and_tables_refused(tmp_path):
    """(c) shapes with lo_off > hi_off, a side table of the wrong length, codes beyond shapes, a wrong outside pair."""
    import zarr

    m = _small("boxes")
    p = tmp_path / "c.zarr"
    to_zarr(m, p)
    g = zarr.open_group(str(p), mode="r+")
    sh = np.array(g["shapes"][:])
    sh[:, 0, :], sh[:, 1, :] = 1, 0
    g["shapes"][:] = sh
    _resign(p)
    with pytest.raises(StoreError, match=r"shapes\[0\] = .* outside"):
        open_zarr(p, verify=False)
    with pytest.raises(StoreError, match=r"shapes\[0\]"):
        SD._open(str(p), "any")
    to_zarr(m, p, overwrite=True)
    g = zarr.open_group(str(p), mode="r+")
    lo = np.array(g["outside_lo"][:])
    del g["outside_lo"]
    g.create_array("outside_lo", data=lo[:1])
    _resign(p)
    with pytest.raises(StoreError, match=r"outside_lo \(int64, shape \(1, 2\)\) is not an int64 array of shape"):
        open_zarr(p, verify=False)
    # block content: codes beyond the shapes, and an outside pair whose successor is a state
    k = m.n_inputs
    q = int(m.boxes.outside_pairs[0])
    for name, edit, msg in (
        ("codes", lambda a: a.__setitem__((3, 1), 250), r"codes\[3, 1\] = 250 is beyond"),
        ("successors", lambda a: a.__setitem__((q // k, q % k), 0), f"outside_pairs hold pair {q}"),
    ):
        to_zarr(m, p, overwrite=True)
        g = zarr.open_group(str(p), mode="r+")
        a = np.array(g[name][:])
        edit(a)
        g[name][:] = a
        _resign(p, block=0)
        with pytest.raises(StoreError, match=msg):
            open_zarr(p)
        with pytest.raises(StoreError, match=msg):
            SD._load_rows(str(p), open_zarr(p, verify=False).store_id, 0)


def test_union_domain_side_boxes(tmp_path):
    """On a union with a hole, a side box inside the bounding lattice is accepted only when it meets the hole."""
    import zarr

    from stochabs_nb.sets.boxes import BoxUnion

    dom = BoxUnion([Box([-2, -2], [2, -0.6]), Box([-2, 0.6], [2, 2]), Box([-2, -2], [-0.6, 2])])
    sysm = LinearSystem(
        A=[[0.5, 0], [0, 0.5]], B=[[1.0, 0], [0, 1.0]], sigmas=[[[0.01, 0], [0, 0.01]]], U=Box([-1, -1], [1, 1]), D=dom
    )
    m = abstract(sysm, 0.5, 0.25, successors="all", inputs=np.array([[0, 0], [1, 0], [-1, 0.0]]))
    op = m.boxes.outside_pairs
    hi = m.boxes.outside_hi
    inner = np.all(m.boxes.outside_lo >= 0, 1) & np.all(hi <= np.array(m.grid.shape) - 1, 1)
    assert inner.any()  # side boxes in the hole, inside the bounding lattice
    p = tmp_path / "u.zarr"
    z = to_zarr(m, p)
    assert open_zarr(p).n_states == m.n_states and _same_boxes(z, m)
    # one of them moved onto a cell of the domain (its row would lose the sink)
    st = int(np.flatnonzero(m.grid.lattice_to_state >= 0)[0])
    cell = np.array(np.unravel_index(st, m.grid.shape))
    assert m.grid.lattice_to_state[st] >= 0
    g = zarr.open_group(str(p), mode="r+")
    lo, hi2 = np.array(g["outside_lo"][:]), np.array(g["outside_hi"][:])
    t = int(np.flatnonzero(inner)[0])
    lo[t], hi2[t] = cell, cell
    g["outside_lo"][:], g["outside_hi"][:] = lo, hi2
    _resign(p)
    with pytest.raises(StoreError, match=f"outside box {t} \\(pair {int(op[t])}"):
        open_zarr(p, verify=False)


# --------------------------------------------------------------------------------------------------------------
# failure paths: a closed client, an unwritable store, a block's error, a timeout
# --------------------------------------------------------------------------------------------------------------
class _FailPlugin(distributed.WorkerPlugin):
    """Block ``block``'s writer raises ``exc`` (or sleeps ``sleep`` seconds first) on every worker."""

    def __init__(self, block, exc=None, sleep=0.0):
        self.block, self.exc, self.sleep = block, exc, sleep

    def setup(self, worker):
        import time

        import stochabs_nb.abstraction.chunked as ch
        import stochabs_nb.abstraction.distributed as d

        block, exc, sleep = self.block, self.exc, self.sleep

        def write(path, i, successors, codes=None):
            if i == block:
                time.sleep(sleep)
                if exc is not None:
                    raise exc
            return ch.write_block(path, i, successors, codes)

        d.write_block = write

    def teardown(self, worker):
        import stochabs_nb.abstraction.chunked as ch
        import stochabs_nb.abstraction.distributed as d

        d.write_block = ch.write_block


def test_distributed_failure_paths(client, tmp_path):
    from stochabs_nb.core.coerce import InputError

    name, system, tau, eta, mu, specs, labels = SETUPS[3]
    m = _model(3, "nearest")
    cs = m.n_states // 4 + 1
    kw = dict(client=client, chunk_states=cs, retries=0)
    # a store that cannot be created: StoreError before anything is submitted
    (tmp_path / "file").write_text("x")
    with pytest.raises(StoreError, match="cannot create the store.*writable"):
        AD.abstract_distributed(system, tau, eta, mu, store=tmp_path / "file" / "m.zarr", **kw)
    with pytest.raises(InputError, match="timeout"):
        AD.abstract_distributed(system, tau, eta, mu, store=tmp_path / "t0.zarr", timeout=0, **kw)
    with pytest.raises(InputError, match="timeout"):
        SD.synthesize_distributed(to_zarr(m, tmp_path / "s.zarr"), specs[0], labels, client=client, timeout=-1.0)
    # a block's refusal keeps its class, names the block; an OSError on a worker says where the store must be
    for exc, cls, msg in (
        (ValueError("drift refused"), ValueError, r"Block 2 \(states %d\.\.%d\): ValueError: drift refused"),
        (PermissionError(13, "denied"), RuntimeError, r"Block 2 \(states %d\.\.%d\).*every worker can reach"),
    ):
        client.register_plugin(_FailPlugin(2, exc), name="fail")
        try:
            with pytest.raises(cls, match=msg % (2 * cs, 3 * cs - 1)):
                AD.abstract_distributed(system, tau, eta, mu, store=tmp_path / f"{cls.__name__}.zarr", **kw)
        finally:
            client.unregister_worker_plugin("fail")
        with pytest.raises(StoreError, match="incomplete"):
            open_zarr(tmp_path / f"{cls.__name__}.zarr")
    # a timeout: the build is cancelled, TimeoutError names the blocks left, the store stays incomplete
    client.register_plugin(_FailPlugin(1, sleep=2.0), name="slow")
    try:
        with pytest.raises(TimeoutError, match=r"within timeout=0.5 s: [1-4] of 4 blocks left"):
            AD.abstract_distributed(system, tau, eta, mu, store=tmp_path / "slow.zarr", timeout=0.5, **kw)
    finally:
        client.unregister_worker_plugin("slow")
    with pytest.raises(StoreError, match="incomplete"):
        open_zarr(tmp_path / "slow.zarr")
    z = AD.abstract_distributed(system, tau, eta, mu, store=tmp_path / "ok.zarr", timeout=600, **kw)
    assert np.array_equal(z.successors, m.successors)
    spec = specs[0]
    lab = _labels(labels, spec)
    with pytest.raises(TimeoutError, match="synthesis did not finish within timeout=1e-06 s"):
        SD.synthesize_distributed(z, spec, lab, client=client, timeout=1e-6)
    _same_controller(SD.synthesize_distributed(z, spec, lab, client=client, timeout=600), synthesize(m, spec, lab))
    # a torn block read by a worker: StoreError naming the block of the store
    import zarr

    g = zarr.open_group(z.path, mode="r+")
    g["successors"][cs + 3] = (np.asarray(g["successors"][cs + 3]) + 1) % m.n_states
    with pytest.raises(StoreError, match=r"Block 1 of the store .*block 1"):
        SD.synthesize_distributed(open_zarr(z.path, verify=False), spec, lab, client=client)
    # a closed client: refused before the store is created
    c2 = distributed.Client(client.cluster)
    c2.close()
    with pytest.raises(RuntimeError, match="client is 'closed'"):
        AD.abstract_distributed(system, tau, eta, mu, client=c2, store=tmp_path / "closed.zarr")
    assert not os.path.exists(tmp_path / "closed.zarr")
    with pytest.raises(RuntimeError, match="client is 'closed'"):
        SD.synthesize_distributed(z, spec, lab, client=c2)
