"""Cold start (issue 14): generated drift variants and their guards are cached on disk across processes."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from numba import types

from stochabs_nb._kernels import filecache

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

_CHILD = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    from stochabs_nb.studies.cases import pendulum
    from stochabs_nb.systems.codegen import drift_into, drift_rows, drift_lanes
    from stochabs_nb._kernels import sde
    s = pendulum().system
    fi, kind = drift_into(s)
    fr, fl = drift_rows(s), drift_lanes(s)
    gi, gr = sde.guard_drift(fi), sde.guard_rows(fr)
    X = np.ascontiguousarray(np.random.default_rng(7).uniform(-3, 3, (16, 2)))
    U = np.ascontiguousarray(np.random.default_rng(8).uniform(-1, 1, (16, 1)))
    out = np.empty(2)
    vals = []
    for x, u in zip(X, U):
        gi(x, u, out)
        vals.append(out.tolist())
    OUT = np.empty((16, 2))
    gr(X, U, OUT, 16)
    d = {"kind": kind, "into": vals, "rows": OUT.tolist()}
    for name, f in (("fi", fi), ("fr", fr), ("fl", fl), ("gi", gi), ("gr", gr)):
        st = f.stats
        d[name] = [sum(st.cache_hits.values()), sum(st.cache_misses.values()), st.cache_path is not None]
    print(json.dumps(d))
    """
)


def _child(cache_dir):
    env = dict(
        os.environ, NUMBA_CACHE_DIR=str(cache_dir), PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")
    )
    r = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_second_process_loads_the_generated_drifts_and_guards_from_the_cache(tmp_path):
    first = _child(tmp_path)
    second = _child(tmp_path)
    assert first["kind"] == "allocation-free"
    for name in ("fi", "fr", "fl", "gi", "gr"):
        hits, misses, on_disk = first[name]
        assert on_disk and misses == 1 and hits == 0, (name, first[name])
        hits, misses, on_disk = second[name]
        assert on_disk and hits == 1 and misses == 0, (name, second[name])
    # the same values from the compiled and the cached code, and from the Python drift
    assert first["into"] == second["into"] and first["rows"] == second["rows"]
    from stochabs_nb.studies.cases import pendulum

    s = pendulum().system
    X = np.random.default_rng(7).uniform(-3, 3, (16, 2))
    U = np.random.default_rng(8).uniform(-1, 1, (16, 1))
    jf = s.drift_numba()
    ref = np.array([jf(np.ascontiguousarray(x), np.ascontiguousarray(u)) for x, u in zip(X, U)])
    np.testing.assert_array_equal(np.array(second["into"]), ref)
    np.testing.assert_array_equal(np.array(second["rows"]), ref)
    assert len(list((tmp_path / "stochabs_nb_generated").glob("*.py"))) == 5


def _tree(src):
    return ast.parse(textwrap.dedent(src))


def test_the_key_follows_the_globals_values(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    src = "def f(x, out):\n    out[0] = x[0] * c\n"
    sig = types.void(types.float64[::1], types.float64[::1])
    f2 = filecache.cached_njit(_tree(src), "f", {"c": 2.0}, sig)
    f3 = filecache.cached_njit(_tree(src), "f", {"c": 3.0}, sig)
    assert f2 is not None and f3 is not None
    assert getattr(f2, filecache.KEY_ATTR) != getattr(f3, filecache.KEY_ATTR)
    out = np.empty(1)
    f2(np.array([1.5]), out)
    assert out[0] == 3.0
    f3(np.array([1.5]), out)
    assert out[0] == 4.5
    again = filecache.cached_njit(_tree(src), "f", {"c": 2.0}, sig)
    assert getattr(again, filecache.KEY_ATTR) == getattr(f2, filecache.KEY_ATTR)


@pytest.mark.parametrize("value", [object(), [1.0, 2.0], np.array([object()])])
def test_a_global_without_a_fingerprint_is_not_cached(tmp_path, monkeypatch, value):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    src = "def f(x, out):\n    out[0] = x[0] + len(c)\n"
    sig = types.void(types.float64[::1], types.float64[::1])
    assert filecache.cached_njit(_tree(src), "f", {"c": value}, sig) is None
    assert not (tmp_path / "stochabs_nb_generated").exists()


def test_a_nonlinear_build_compiles_no_grid_kernel():
    # the pendulum's build runs the lock-step kernel over the grid's pairs through the explicit-points kernels that
    # its set-up needs anyway (pilot, fallbacks): neither grid kernel (seconds of compiling each on a cold start)
    # is loaded
    code = textwrap.dedent(
        """
        from stochabs_nb.abstraction import abstract
        from stochabs_nb._kernels import flow
        from stochabs_nb.studies.cases import pendulum
        m = abstract(pendulum().system, 3.0, 0.1, 0.5, progress=False)
        assert dict(m.build_stats)["fixed_steps"] > 0
        print(sorted(flow._KERNELS))
        """
    )
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    kernels = r.stdout.strip().splitlines()[-1]
    assert kernels == "['fixed_points', 'points']", kernels
