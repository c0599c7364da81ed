"""The CLI's background compilation (stochabs_nb.studies.precompile): when it starts, what it skips, how it stops.

The background process only fills Numba's on-disk cache, so the command's results cannot depend on it; these tests
check the protocol without compiling the heavy kernels (each child here exits before its first compilation).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from stochabs_nb.studies import cases, precompile
from stochabs_nb.studies import cli

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _env(tmp_path):
    return dict(
        os.environ,
        NUMBA_CACHE_DIR=str(tmp_path / "cache"),
        PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""),
    )


def _plan_entries(tmp_path):
    """Numba cache entries of the plan's kernels (the simulation and flow-points kernels) under ``tmp_path``."""
    names = ("_open_loop", "games", "guarded", "_fixed_points")
    return [p.name for p in (tmp_path / "cache").rglob("*.nbc") if any(n in p.name for n in names)]


def test_plan_lists_the_late_kernels():
    lin = [label for label, _, _ in precompile.plan(cases.get_case("dc-motor"))]
    assert lin == ["simulation", "synthesis"]  # the longest and latest first: the main process compiles the synthesis
    nl = [label for label, _, _ in precompile.plan(cases.get_case("pendulum"))]
    assert nl == ["flow", "simulation", "drift-guards", "synthesis"]
    assert set(precompile.DURING) <= set(nl) and set(precompile.DURING.values()) <= set(precompile.STAGE_KERNELS)
    assert precompile.plan(cases.get_case("pendulum"), simulation=False) == []
    # every label belongs to a stage of the command, and a stage waits only for its own kernels
    for stage, labels in precompile.STAGE_WAIT.items():
        assert set(labels) <= set(precompile.STAGE_KERNELS[stage])


def test_not_started_when_disabled_warm_or_on_one_core(monkeypatch):
    case = cases.get_case("dc-motor")
    monkeypatch.setenv(precompile.ENV, "1")
    assert precompile.start(case) is None
    monkeypatch.delenv(precompile.ENV)
    monkeypatch.setattr(precompile, "_cached", lambda func: True)  # every kernel already in the cache
    assert precompile.start(case) is None
    monkeypatch.setattr(precompile, "_cached", lambda func: False)
    monkeypatch.setattr(precompile, "_cores", lambda: 1)
    assert precompile.start(case) is None


def test_the_option_and_the_environment_switch_it_off(monkeypatch):
    seen = {}

    def fake_run_case(*a, **kw):
        seen.update(kw)
        return {}

    monkeypatch.setattr(cli, "run_case", fake_run_case)
    monkeypatch.setattr(cli, "_check_paths_fit", lambda *a, **kw: None)
    assert cli.main(["case", "dc-motor", "--no-precompile", "--no-progress"]) == 0
    assert seen["precompile"] is False
    assert cli.main(["case", "dc-motor", "--no-progress"]) == 0
    assert seen["precompile"] is True


def test_a_child_skips_the_kernels_of_stages_the_main_process_has_reached(tmp_path):
    status = tmp_path / "status"
    status.mkdir()
    (status / "main").write_text("simulation")  # the main process is past every stage of the plan
    t = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-m", "stochabs_nb.studies.precompile", "pendulum", str(status), str(os.getpid())],
        env=_env(tmp_path),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert not (status / "done").exists()
    assert (status / "current").read_text() == ""
    assert not _plan_entries(tmp_path)
    assert time.perf_counter() - t < 120


def test_a_child_whose_parent_has_gone_stops_before_compiling(tmp_path):
    status = tmp_path / "status"
    status.mkdir()
    r = subprocess.run(
        [sys.executable, "-m", "stochabs_nb.studies.precompile", "dc-motor", str(status), "1"],
        env=_env(tmp_path),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert not (status / "current").exists()
    assert not _plan_entries(tmp_path)


def test_stop_terminates_the_child_and_removes_its_status(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("PYTHONPATH", ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    monkeypatch.setattr(precompile, "_cached", lambda func: False)
    monkeypatch.setattr(precompile, "_cores", lambda: 2)
    bg = precompile.start(cases.get_case("dc-motor"))
    assert bg is not None and bg.alive() and bg.labels == ("simulation", "synthesis")
    # a stage whose kernels the child is not compiling does not wait
    assert bg.enter("abstraction") < 1.0
    assert (open(os.path.join(bg.status_dir, "main")).read()) == "abstraction"
    bg.stop()
    assert not bg.alive()
    assert not os.path.exists(bg.status_dir)
    bg.stop()  # twice is harmless


@pytest.mark.parametrize("value", ["", "0"])
def test_empty_or_zero_does_not_disable(monkeypatch, value):
    monkeypatch.setenv(precompile.ENV, value)
    assert not precompile._disabled()


def test_the_child_gets_one_blas_thread_unless_the_user_chose(monkeypatch):
    seen = {}

    class _Proc:
        def poll(self):
            return 0

    def fake_popen(cmd, env=None, **kw):
        seen["env"] = env
        return _Proc()

    monkeypatch.setattr(precompile, "_cached", lambda func: False)
    monkeypatch.setattr(precompile, "_cores", lambda: 2)
    monkeypatch.setattr(precompile.subprocess, "Popen", fake_popen)
    for k in precompile._blas.USER_ENV:
        monkeypatch.delenv(k, raising=False)
    bg = precompile.start(cases.get_case("dc-motor"))
    assert seen["env"]["OPENBLAS_NUM_THREADS"] == "1" and seen["env"][precompile.ENV] == "1"
    bg.stop()
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    bg = precompile.start(cases.get_case("dc-motor"))
    assert "OPENBLAS_NUM_THREADS" not in seen["env"]
    bg.stop()


def test_single_thread_sets_and_restores_every_loaded_openblas(monkeypatch):
    import numpy as np

    from stochabs_nb.studies import _blas

    np.ones((4, 4)) @ np.ones((4, 4))  # NumPy's OpenBLAS is loaded
    for k in _blas.USER_ENV:
        monkeypatch.delenv(k, raising=False)
    apis = [a for a in map(_blas._api, _blas._libraries()) if a is not None]
    if not apis:
        pytest.skip("no OpenBLAS with a thread API loaded (another BLAS, or not Linux)")
    before = [get() for get, _ in apis]
    for _, put in apis:
        put(2)
    two = [get() for get, _ in apis]  # 2, or what the library allows
    with _blas.single_thread() as changed:
        assert [get() for get, _ in apis] == [1] * len(apis)
        assert changed == sum(n != 1 for n in two)
    assert [get() for get, _ in apis] == two
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    with _blas.single_thread() as changed:
        assert changed == 0 and [get() for get, _ in apis] == two
    for (_, put), n in zip(apis, before):
        put(n)
