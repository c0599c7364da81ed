"""Cold start (issue 14): the first run after install, with an empty Numba cache, in a fresh process on 2 cores.

Measures, each in a fresh ``python`` process with ``NUMBA_NUM_THREADS=2``, a new, empty ``NUMBA_CACHE_DIR`` and no BLAS
thread count in the environment (the command then runs its NumPy/SciPy work on one BLAS thread):

* ``stochabs-nb case dc-motor``   (target <= 20 s),
* ``stochabs-nb case pendulum``   (target <= 25 s),
* notebook 00 ready: ``dashboard(case="dc-motor")`` built, with its first read-outs (target <= 10 s),

then the same command again on the now filled cache (the warm run: what compiling costs is ``cold - warm``), and
``python -c "import stochabs_nb"`` as the baseline of the interpreter's own start.  Rounds are interleaved (each
round runs every target cold then warm), medians over the rounds; the load average is printed before and after,
since on a shared machine it moves the numbers more than anything else.  The command's own compile-time line
(``compiling Numba kernels: ... s``) is quoted when it prints one.

With ``--compare-precompile`` each round also runs every case command cold with ``--no-precompile`` (on its own
empty cache, interleaved): the CLI's background compilation on the second core against none; the CPU seconds of a
case command include its background process (reaped by the command).

Run: ``python benchmarks/bench_cold_start.py [--rounds 3] [--only dc-motor,pendulum,notebook00] [--mc-paths 1000]
[--installed] [--compare-precompile]`` (by default the children import this checkout's source; ``--installed``: the
installed copy) (one round of the three targets takes about 2-3 minutes on 2 idle cores).
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

TARGETS = {
    "dc-motor": (["-m", "stochabs_nb.studies.cli", "case", "dc-motor", "--no-progress"], 20.0),
    "pendulum": (["-m", "stochabs_nb.studies.cli", "case", "pendulum", "--no-progress"], 25.0),
    "notebook00": (
        [
            "-c",
            "from stochabs_nb.viz.dashboard import dashboard; d = dashboard(case='dc-motor'); "
            "d._repr_mimebundle_() if hasattr(d, '_repr_mimebundle_') else repr(d); print('ready')",
        ],
        10.0,
    ),
}
BASELINE = ["-c", "import stochabs_nb"]


def _child_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: PYTHONPATH of the children: this checkout (default) or "" for the installed copy (--installed)
_PATH = {"value": ROOT}


def _run(args, cache: str, out_dir: str, extra=()) -> tuple[float, str, float]:
    # no BLAS thread count set (OMP_NUM_THREADS etc.): the command's own choice (one thread) is what a user gets
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, NUMBA_NUM_THREADS="2", MPLBACKEND="Agg")
    for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "GOTO_NUM_THREADS", "MKL_NUM_THREADS"):
        env.pop(k, None)
    env["STOCHABS_CACHE_DIR"] = os.path.join(cache, "stochabs")  # no certificate cached by an earlier run
    if _PATH["value"]:  # the children run in a temporary folder: without this they import the installed copy
        env["PYTHONPATH"] = _PATH["value"] + os.pathsep + os.environ.get("PYTHONPATH", "")
    cmd = [sys.executable, *args, *extra]
    if "case" in args:
        cmd += ["--out", out_dir]
    t, c0 = time.perf_counter(), _child_cpu()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=out_dir, timeout=1800)
    dt, cpu = time.perf_counter() - t, _child_cpu() - c0
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    m = re.search(r"compiling Numba kernels: ([0-9.]+) s", " ".join(r.stdout.split()))
    return dt, (m.group(1) if m else ""), cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--only", default=",".join(TARGETS))
    ap.add_argument("--mc-paths", type=int, default=None, help="pass --mc-paths to the case commands")
    ap.add_argument(
        "--installed", action="store_true", help="measure the installed stochabs_nb, not this checkout's source"
    )
    ap.add_argument(
        "--compare-precompile",
        action="store_true",
        help="also run each case command cold with --no-precompile (no background compilation)",
    )
    a = ap.parse_args()
    if a.installed:
        _PATH["value"] = ""
    where = subprocess.run(
        [sys.executable, "-c", "import stochabs_nb; print(stochabs_nb.__file__)"],
        env=dict(os.environ, PYTHONPATH=_PATH["value"] + os.pathsep + os.environ.get("PYTHONPATH", ""))
        if _PATH["value"]
        else dict(os.environ),
        capture_output=True,
        text=True,
        cwd=tempfile.gettempdir(),
    ).stdout.strip()
    print(f"measuring {where}")
    names = [n.strip() for n in a.only.split(",") if n.strip()]
    unknown = set(names) - set(TARGETS)
    if unknown:
        raise SystemExit(f"unknown target(s) {sorted(unknown)}; known: {', '.join(TARGETS)}")
    print(f"load average before: {os.getloadavg()}  (cpus: {os.cpu_count()}, NUMBA_NUM_THREADS=2)")
    cold = {n: [] for n in names}
    warm = {n: [] for n in names}
    comp = {n: [] for n in names}
    cold_cpu = {n: [] for n in names}
    warm_cpu = {n: [] for n in names}
    base = []
    nopre = {n: [] for n in names if a.compare_precompile and "case" in TARGETS[n][0]}
    nopre_cpu = {n: [] for n in nopre}
    work = tempfile.mkdtemp(prefix="stochabs-cold-")
    try:
        for k in range(a.rounds):
            empty = os.path.join(work, f"base-{k}")
            base.append(_run(BASELINE, empty, work)[0])
            for n in names:
                args, _ = TARGETS[n]
                extra = ["--mc-paths", str(a.mc_paths)] if (a.mc_paths and "case" in args) else []
                cache = os.path.join(work, f"cache-{n}-{k}")  # new and empty: nothing compiled yet
                t_cold, c, u_cold = _run(args, cache, work, extra)
                t_warm, _, u_warm = _run(args, cache, work, extra)
                cold_cpu[n].append(u_cold)
                warm_cpu[n].append(u_warm)
                cold[n].append(t_cold)
                warm[n].append(t_warm)
                comp[n].append(c)
                print(
                    f"round {k + 1}: {n:<10} cold {t_cold:6.1f} s ({u_cold:5.1f} s CPU)"
                    f"  warm {t_warm:6.1f} s ({u_warm:5.1f} s CPU)"
                    + (f"  (the command reports {c} s compiling)" if c else "")
                    + f"  load {os.getloadavg()[0]:.2f}",
                    flush=True,
                )
                if n in nopre:
                    np_cache = os.path.join(work, f"cache-{n}-{k}-np")
                    t_np, c_np, u_np = _run(args, np_cache, work, [*extra, "--no-precompile"])
                    nopre[n].append(t_np)
                    nopre_cpu[n].append(u_np)
                    print(
                        f"round {k + 1}: {n:<10} cold {t_np:6.1f} s ({u_np:5.1f} s CPU) with --no-precompile"
                        + (f"  (the command reports {c_np} s compiling)" if c_np else "")
                        + f"  load {os.getloadavg()[0]:.2f}",
                        flush=True,
                    )
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print()
    print(f"python -c 'import stochabs_nb' (fresh process): median {statistics.median(base):.2f} s")
    print(
        f"{'target':<11} {'cold [s]':>9} {'warm [s]':>9} {'cold/warm':>9} {'cold CPU':>9} {'warm CPU':>9}"
        f" {'target [s]':>10}  verdict"
    )
    for n in names:
        c, w = statistics.median(cold[n]), statistics.median(warm[n])
        uc, uw = statistics.median(cold_cpu[n]), statistics.median(warm_cpu[n])
        goal = TARGETS[n][1]
        print(
            f"{n:<11} {c:9.1f} {w:9.1f} {c / w:9.2f} {uc:9.1f} {uw:9.1f} {goal:10.0f}"
            f"  {'met' if c <= goal else 'NOT met'}"
        )
    for n in nopre:
        c, cn = statistics.median(cold[n]), statistics.median(nopre[n])
        uc, un = statistics.median(cold_cpu[n]), statistics.median(nopre_cpu[n])
        print(
            f"{n:<11} cold with background compilation {c:.1f} s ({uc:.1f} s CPU), without {cn:.1f} s ({un:.1f} s "
            f"CPU): wall ratio {c / cn:.2f}"
        )
    print(f"load average after: {os.getloadavg()}  (medians of {a.rounds} interleaved rounds)")


if __name__ == "__main__":
    main()
