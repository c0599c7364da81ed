"""Benchmarks of the dashboard (issue 6, "Speed").

1. Update latency: setting ``.value`` on a control recomputes and redisplays the cheap read-outs; the median over
   many changes must stay under 50 ms (the plots are debounced and not part of this path).
2. Start-up: a fresh process (and a fresh Jupyter kernel) that imports the package and opens the dashboard must be
   ready in under 10 s on the second start, i.e. with Numba's on-disk cache filled by the first.

Run::

    python benchmarks/bench_widgets.py            # both, prints a table, exits 1 when a target is missed
    python benchmarks/bench_widgets.py --latency  # only the update latency
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LATENCY_TARGET_S = 0.050
START_TARGET_S = 10.0

_START_SNIPPET = r"""
import time
t0 = time.perf_counter()
import stochabs_nb
from stochabs_nb.widgets import dashboard
d = dashboard(case=CASE)
assert d.state.get("ok"), d.state
print("READY", time.perf_counter() - t0)
d.flush()  # let the debounced plot thread finish before the interpreter exits
"""

# start, then one press of the button at a coarse setting (Numba kernels: compiled, or loaded from the cache)
_BUILD_SNIPPET = r"""
import time
t0 = time.perf_counter()
from stochabs_nb.widgets import dashboard
d = dashboard(case="dc-motor", epsilon=1.5, tau=0.02)
res = d.build(n_paths=5)
assert res is not None, d.build_out.value
print("BUILT", time.perf_counter() - t0)
d.flush()
"""


def latency(case: str = "dc-motor", n: int = 60) -> dict:
    """Median / p90 seconds of one control change (``.value`` set -> read-outs updated), per control."""
    import numpy as np

    from stochabs_nb.widgets import dashboard

    d = dashboard(case=case, debounce_s=30.0)  # plots wait; we time the cheap path only
    eps0, tau0 = d.epsilon.value, d.tau.value
    out = {}
    for name, values in (
        ("epsilon", eps0 * np.geomspace(0.8, 1.6, n)),
        ("tau", tau0 * np.geomspace(0.7, 1.4, n)),
        ("mu", np.linspace(0.05, 0.2, n)),
    ):
        ctl = d.controls[name]
        ts = []
        for v in values:
            t = time.perf_counter()
            ctl.value = float(v)
            ts.append(time.perf_counter() - t)
            assert d.state["epsilon"] == d.epsilon.value
        ctl.value = {"epsilon": eps0, "tau": tau0, "mu": 0.1}[name]
        ts.sort()
        out[name] = {"median_s": statistics.median(ts), "p90_s": ts[int(0.9 * (len(ts) - 1))], "n": len(ts)}
    d._plots.flush()
    return out


def _env(cache_dir: str) -> dict:
    env = dict(os.environ)
    env.update(
        NUMBA_CACHE_DIR=cache_dir,
        NUMBA_NUM_THREADS=env.get("NUMBA_NUM_THREADS", "2"),
        OMP_NUM_THREADS=env.get("OMP_NUM_THREADS", "2"),
        MPLBACKEND="Agg",
    )
    return env


def start_process(case: str, cache_dir: str, snippet: str = _START_SNIPPET) -> float:
    """Wall seconds for a fresh ``python`` process to import the package and build the dashboard."""
    t = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-c", snippet.replace("CASE", repr(case))],
        cwd=ROOT,
        env=_env(cache_dir),
        capture_output=True,
        text=True,
        timeout=600,
    )
    wall = time.perf_counter() - t
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-3000:])
    return wall


def start_kernel(case: str, cache_dir: str) -> float:
    """Wall seconds from starting a fresh Jupyter kernel to the dashboard being built in it."""
    from jupyter_client.manager import start_new_kernel

    t = time.perf_counter()
    km, kc = start_new_kernel(kernel_name="python3", env=_env(cache_dir), cwd=str(ROOT))
    try:
        reply = kc.execute_interactive(
            _START_SNIPPET.replace("CASE", repr(case)), timeout=600, output_hook=lambda msg: None
        )
        wall = time.perf_counter() - t
        if reply["content"]["status"] != "ok":
            raise RuntimeError(reply["content"])
    finally:
        kc.stop_channels()
        km.shutdown_kernel(now=True)
    return wall


def startup(case: str = "dc-motor") -> dict:
    """First (cold Numba cache) and second (warm cache) start, as a process and as a Jupyter kernel."""
    with tempfile.TemporaryDirectory(prefix="sab-numba-") as cache:
        first = start_process(case, cache)
        second = start_process(case, cache)
        kernel = start_kernel(case, cache)
        build_first = start_process(case, cache, _BUILD_SNIPPET)
        build_second = start_process(case, cache, _BUILD_SNIPPET)
    return {
        "first_process_s": first,
        "second_process_s": second,
        "second_kernel_s": kernel,
        "first_start_and_build_s": build_first,
        "second_start_and_build_s": build_second,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--latency", action="store_true", help="only the update latency")
    ap.add_argument("--startup", action="store_true", help="only the start-up time")
    ap.add_argument("--case", default="dc-motor")
    a = ap.parse_args(argv)
    res, ok = {}, True
    if not a.startup:
        res["latency"] = lat = latency(a.case)
        for name, v in lat.items():
            good = v["median_s"] < LATENCY_TARGET_S
            ok &= good
            print(
                f"update latency [{name:8s}] median {1e3 * v['median_s']:6.1f} ms, p90 {1e3 * v['p90_s']:6.1f} ms "
                f"(target < {1e3 * LATENCY_TARGET_S:.0f} ms) {'OK' if good else 'MISSED'}"
            )
    if not a.latency:
        res["startup"] = st = startup(a.case)
        good = max(st["second_process_s"], st["second_kernel_s"]) < START_TARGET_S
        ok &= good
        print(
            f"start-up: first {st['first_process_s']:.1f} s, second {st['second_process_s']:.1f} s (process), "
            f"{st['second_kernel_s']:.1f} s (fresh kernel) (target < {START_TARGET_S:.0f} s) "
            f"{'OK' if good else 'MISSED'}"
        )
        print(
            f"start + first build (coarse DC motor): {st['first_start_and_build_s']:.1f} s with an empty Numba "
            f"cache, {st['second_start_and_build_s']:.1f} s with the cache filled"
        )
    print(json.dumps(res, indent=1, default=float))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
