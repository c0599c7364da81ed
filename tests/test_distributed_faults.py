"""The distributed build and synthesis survive the death of the only worker holding their inputs, and workers that
join mid-run (which never received a broadcast): the system, the plan and the synthesis's constants and layer
bitsets are recomputable tasks (``abstraction.distributed.ship``), no longer scattered data, which the scheduler
could not recover once its last holder died ("Removing worker ... caused the cluster to lose scattered data").

One LocalCluster of a single single-threaded worker process behind a nanny, for the module: a worker that kills
itself is restarted bare by its nanny.  Every result is compared with the in-process path, exactly.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time

import numpy as np
import pytest

pytest.importorskip("zarr")
distributed = pytest.importorskip("distributed")

import dask  # noqa: E402

from stochabs_nb.abstraction import abstract  # noqa: E402
from stochabs_nb.abstraction import distributed as AD  # noqa: E402
from stochabs_nb.abstraction.chunked import open_zarr, to_zarr  # noqa: E402
from stochabs_nb.sets.boxes import Box  # noqa: E402
from stochabs_nb.synthesis import synthesize  # noqa: E402
from stochabs_nb.synthesis import distributed as SD  # noqa: E402
from stochabs_nb.systems import LinearSystem  # noqa: E402


def _system():
    A = np.array([[-0.8, 0.1, 0.0], [0.3, -0.8, 0.1], [0.0, 0.3, -0.8]])
    B = np.array([[1.0], [0.0], [0.0]])
    return LinearSystem(A, B, [np.eye(3) * 0.05], U=Box([-1.0], [1.0]), D=Box([-1.0] * 3, [1.0] * 3), name="chain3")


SYSTEM, TAU, ETA, MU = _system(), 0.5, 0.2, 0.5
LABELS = {"T": Box([-0.3] * 3, [0.3] * 3), "S": Box([-0.9] * 3, [0.9] * 3)}
SPEC = "F T & G S"


@pytest.fixture(scope="module")
def model():
    return abstract(SYSTEM, TAU, ETA, MU, progress=False)


@pytest.fixture(scope="module")
def solo():
    """A cluster of one worker (a nanny restarts it when it dies); ``(cluster, client)``."""
    with dask.config.set({"distributed.scheduler.allowed-failures": 3}):
        cluster = distributed.LocalCluster(
            n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None, memory_limit="2GiB"
        )
        c = distributed.Client(cluster)
        try:
            yield cluster, c
        finally:
            c.close()
            cluster.close()


def _pids(d):
    return {int(n.split("-")[1]) for n in os.listdir(d) if n.startswith("wrote-")}


class _Writer(distributed.WorkerPlugin):
    """Every block writer records its pid; the first one waits for ``go`` (if set), then kills its worker once."""

    def __init__(self, d, wait_for_go=False):
        self.d, self.wait_for_go = d, wait_for_go

    def setup(self, worker):
        import stochabs_nb.abstraction.chunked as ch
        import stochabs_nb.abstraction.distributed as dm

        d, wait_for_go = self.d, self.wait_for_go

        def write(path, i, successors, codes=None):
            try:
                os.close(os.open(os.path.join(d, "killed"), os.O_CREAT | os.O_EXCL | os.O_WRONLY))
                first = True
            except FileExistsError:
                first = False
            if first:
                t = time.monotonic()
                while wait_for_go and not os.path.exists(os.path.join(d, "go")) and time.monotonic() - t < 60:
                    time.sleep(0.05)
                os._exit(1)  # the worker holding the system and the plan dies
            open(os.path.join(d, f"wrote-{os.getpid()}-{i}"), "w").close()
            return ch.write_block(path, i, successors, codes)

        dm.write_block = write

    def teardown(self, worker):
        import stochabs_nb.abstraction.chunked as ch
        import stochabs_nb.abstraction.distributed as dm

        dm.write_block = ch.write_block


def _build(c, store, model, **kw):
    return AD.abstract_distributed(
        SYSTEM, TAU, ETA, MU, client=c, store=store, chunk_states=model.n_states // 6 + 1, retries=0, **kw
    )


def test_only_holder_killed_mid_build(solo, model, tmp_path):
    """The only worker, which holds the system and plan, dies in its first block; the nanny's bare restart
    (a worker that never got them) recomputes them and finishes the build (before: RuntimeError)."""
    cluster, c = solo
    c.wait_for_workers(1, timeout=60)
    pid0 = set(c.run(os.getpid).values())
    c.register_plugin(_Writer(str(tmp_path)), name="writer")
    try:
        z = _build(c, tmp_path / "m.zarr", model)
    finally:
        c.unregister_worker_plugin("writer")
    assert (tmp_path / "killed").exists()
    assert np.array_equal(z.successors, model.successors) and z.n_chunks == 6
    assert np.array_equal(open_zarr(tmp_path / "m.zarr").successors, model.successors)
    assert _pids(tmp_path) and not (_pids(tmp_path) & pid0)  # every block written by the restarted worker


def test_worker_joins_mid_build_then_holder_dies(solo, model, tmp_path):
    """A second worker joins while the first holds the only copies and runs a block; then the first dies: the
    newcomer (never broadcast to) builds blocks, and the model equals the in-process one."""
    cluster, c = solo
    c.wait_for_workers(1, timeout=60)
    pid0 = set(c.run(os.getpid).values())
    c.register_plugin(_Writer(str(tmp_path), wait_for_go=True), name="writer")
    out = {}

    def run():
        try:
            out["z"] = _build(c, tmp_path / "j.zarr", model)
        except BaseException as exc:  # noqa: BLE001 - reported by the assertion below
            out["exc"] = exc

    th = threading.Thread(target=run)
    th.start()
    try:
        t = time.monotonic()
        while not (tmp_path / "killed").exists() and time.monotonic() - t < 60:
            time.sleep(0.05)  # the first worker is inside its first block, holding the system and plan
        cluster.scale(2)
        c.wait_for_workers(2, timeout=60)
        new = set(c.run(os.getpid).values()) - pid0
        (tmp_path / "go").touch()
        th.join(120)
    finally:
        (tmp_path / "go").touch()
        th.join(120)
        c.unregister_worker_plugin("writer")
        cluster.scale(1)
    assert "exc" not in out, out.get("exc")
    assert np.array_equal(out["z"].successors, model.successors)
    assert _pids(tmp_path) & new  # the worker that joined wrote blocks
    assert not _pids(tmp_path) & pid0


class _LayerKiller(distributed.WorkerPlugin):
    """The first controller-attractor layer task kills its worker (once): the blocks, constants and bitsets it held
    are lost with it."""

    def __init__(self, d):
        self.d = d

    def setup(self, worker):
        import stochabs_nb.synthesis.distributed as sd

        d, orig = self.d, sd.__dict__.get("_orig_t_attr0", sd._t_attr0)
        sd._orig_t_attr0 = orig

        def t_attr0(*a):
            try:
                os.close(os.open(os.path.join(d, "killed-layer"), os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            except FileExistsError:
                return orig(*a)
            os._exit(1)

        sd._t_attr0 = t_attr0

    def teardown(self, worker):
        import stochabs_nb.synthesis.distributed as sd

        sd._t_attr0 = sd.__dict__.get("_orig_t_attr0", sd._t_attr0)


def test_only_worker_killed_mid_synthesis(solo, model, tmp_path):
    cluster, c = solo
    z = to_zarr(model, tmp_path / "s.zarr", chunk_states=model.n_states // 4 + 1)
    ref = synthesize(model, SPEC, LABELS, semantics="deterministic")
    c.wait_for_workers(1, timeout=60)
    c.register_plugin(_LayerKiller(str(tmp_path)), name="layer-killer")
    try:
        got = SD.synthesize_distributed(z, SPEC, LABELS, client=c, semantics="deterministic")
    finally:
        c.unregister_worker_plugin("layer-killer")
    assert (tmp_path / "killed-layer").exists()
    assert np.array_equal(got.winning, ref.winning) and np.array_equal(got.strategy, ref.strategy)
    assert np.array_equal(got.losing_cause, ref.losing_cause)


def test_scheduler_gone_mid_build(tmp_path, model):
    """The scheduler closes while a block runs: a RuntimeError naming the block and the lost scheduler, at once."""
    import sys

    sys.path.insert(0, os.path.dirname(__file__))
    from test_distributed import _FailPlugin

    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None)
    c = distributed.Client(cluster)
    try:
        c.register_plugin(_FailPlugin(1, sleep=2.0), name="slow")
        timer = threading.Timer(1.0, lambda: cluster.sync(cluster.scheduler.close))
        timer.start()
        t0 = time.monotonic()
        with pytest.raises(RuntimeError, match=r"(?s)Block \d+ \(states .*connection to the scheduler was lost"):
            _build(c, tmp_path / "g.zarr", model)
        assert time.monotonic() - t0 < 30
        timer.join()
    finally:
        for close in (c.close, cluster.close):  # the scheduler is gone: do not wait for its reply
            with contextlib.suppress(TimeoutError):
                close(timeout=2)
