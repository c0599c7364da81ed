"""Benchmark: how abstraction and synthesis time and memory grow with the number of states (issue 12).

Run as ``python benchmarks/bench_scaling.py [--factors 1,4,16] [--modes nearest,all] [--rounds N] [--quick]``.

The DC motor of the paper (``cases.dc_motor()``), tau = 0.01, mu = 0.1; factor F uses eta = 0.01 / sqrt(F), i.e. about
F times the paper's 1001^2 states (x 11 inputs).  Every (factor, mode) runs in a FRESH interpreter, so the peak RSS
(``ru_maxrss`` of that child) is that build's alone.  In the child the Numba kernels are warmed first by a tiny build
and synthesis of the same mode (eta = 0.1), so compile / cache-load time is excluded from the timings; then

* ``stochabs_nb.abstract(case.system, tau=0.01, eta=..., mu=0.1, successors=mode)`` and
* ``stochabs_nb.synthesize(model, case.spec, case.labels)``

are timed separately (wall clock, ``time.perf_counter``); ``"all"`` is built as successor boxes (the default
``relation="boxes"``), and synthesis is skipped (reported) where it does not run on boxes.  Transitions are
``model.n_transitions`` (the entries of the explicit relation, counted from the boxes without building it).  The
peak RSS right after the abstraction is printed too, and the ratios all / nearest per factor.
With ``--rounds N`` every case runs N times
(rounds interleaved over the cases) and the medians are printed.  Exponents are least-squares slopes of log time and
log peak RSS against log states per mode and stage (peak RSS includes the interpreter and the warm-up, printed as
"base", so its exponent is below the increment's at small sizes).  The 16x ``"all"`` row is compared with the issue's
target (abstraction + synthesis <= 10 s and <= 3 GiB).  The largest cases run last; a case that the package refuses
(``MemoryBudgetError``) is printed as refused; the 16x ``"all"`` case is skipped when less than 4 GiB is available.
The load average is printed at start and end: other processes on this shared machine slow the timings down.

Each child also reports the abstraction's page faults (``ru_minflt``), its system and process CPU time.  With
``--in-process`` the same builds run once more in THIS interpreter, interleaved (every round: each factor, nearest
then all), timed the same way (medians, ratios, exponents of time, and of ``model.memory_bytes``: the bytes the model
holds; a process's peak RSS cannot be attributed to one of several builds).  The headline (the target) is the
fresh-interpreter table: its peak RSS is the build's own, and each build starts as a user's script does, with no
memory freed by an earlier build of the process.  In one process the ratios depend on the order of the builds: a
build after a larger one gets the transparent huge pages that one freed (measured at 16x: ``"nearest"`` after a
freed ``"all"`` model 0.65 s with 0.08 s of system time, the first ``"nearest"`` of the process 1.42 s with 0.96 s;
on this machine a huge page the kernel must first compact costs ~1.4 ms per MiB of first touch), so ``"nearest"``
(built first in each round, after the previous round's larger ``"all"``) is favoured there.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.join(HERE, "..")
GIB = 2.0**30
NEED_16_ALL = 4 * GIB  # successor boxes (issue 12): ~1.2 GiB; the explicit CSR (relation="csr") needed ~12 GiB

CHILD = r"""
import json, resource, sys, time
sys.path.insert(0, {root!r})
import stochabs_nb
from stochabs_nb.studies import cases

factor, mode = {factor!r}, {mode!r}
case = cases.dc_motor()
out = {{"factor": factor, "mode": mode}}
# warm-up: compile or load the cached kernels of this mode (excluded from the timings)
warm = stochabs_nb.abstract(case.system, tau=0.01, eta=0.1, mu=0.1, successors=mode)
try:
    stochabs_nb.synthesize(warm, case.spec, case.labels)
    can_synth = True
except Exception as exc:  # synthesis on successor boxes not wired yet: abstraction only
    can_synth = False
    out["synthesis_error"] = f"{{type(exc).__name__}}: {{str(exc)[:120]}}"
del warm
out["base_rss"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
eta = 0.01 / factor ** 0.5
try:
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    t = time.perf_counter()
    model = stochabs_nb.abstract(case.system, tau=0.01, eta=eta, mu=0.1, successors=mode)
    out["abstraction_s"] = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    out["abstraction_minflt"] = r1.ru_minflt - r0.ru_minflt
    out["abstraction_sys_s"] = r1.ru_stime - r0.ru_stime
    out["abstraction_cpu_s"] = r1.ru_stime - r0.ru_stime + r1.ru_utime - r0.ru_utime
    out["abstraction_rss"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    out["states"] = int(model.n_states)
    out["transitions"] = int(model.n_transitions)
    if can_synth:
        t = time.perf_counter()
        stochabs_nb.synthesize(model, case.spec, case.labels)
        out["synthesis_s"] = time.perf_counter() - t
except stochabs_nb.MemoryBudgetError as exc:
    out["refused"] = str(exc)
out["peak_rss"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print("RESULT " + json.dumps(out))
"""


def _load():
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def _available():
    try:
        import psutil

        return psutil.virtual_memory().available
    except Exception:  # psutil missing or failing: do not guess
        return None


def run_case(factor, mode, timeout):
    """Run one (factor, mode) build and synthesis in a fresh interpreter.

    Parameters
    ----------
    factor : float
        Grid refinement: eta = 0.01 / sqrt(factor).
    mode : str
        ``"nearest"`` or ``"all"``.
    timeout : float
        Seconds before the child is killed.

    Returns
    -------
    dict
        The child's measurements, or ``{"failed": reason}``.
    """
    code = CHILD.format(root=ROOT, factor=factor, mode=mode)
    try:
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"factor": factor, "mode": mode, "failed": f"timed out after {timeout:.0f} s"}
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[len("RESULT ") :])
    tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or [""]
    return {"factor": factor, "mode": mode, "failed": f"exit code {proc.returncode}: {tail[0][:200]}"}


def _fit(xs, ys):
    """Least-squares slope of log y on log x (None with fewer than two points)."""
    pts = [(math.log(x), math.log(y)) for x, y in zip(xs, ys) if x and y and y > 0]
    if len(pts) < 2:
        return None
    mx = sum(p[0] for p in pts) / len(pts)
    my = sum(p[1] for p in pts) / len(pts)
    sxx = sum((p[0] - mx) ** 2 for p in pts)
    return sum((p[0] - mx) * (p[1] - my) for p in pts) / sxx if sxx > 0 else None


def _fmt(v, spec):
    return "-" if v is None else format(v, spec)


def main(argv=None):
    """Run the scaling benchmark and print the table, the exponents and the 16x target.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status (0).
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--factors", default="1,4,16", help="grid factors (states x F), comma-separated")
    ap.add_argument("--modes", default="nearest,all", help="successor modes, comma-separated")
    ap.add_argument("--rounds", type=int, default=1, help="rounds per case (medians printed)")
    ap.add_argument("--quick", action="store_true", help="factors 1,4 only")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per child")
    ap.add_argument(
        "--in-process", action="store_true", help="also the same builds interleaved in this interpreter (time only)"
    )
    args = ap.parse_args(argv)
    factors = [1.0, 4.0] if args.quick else sorted(float(f) for f in args.factors.split(","))
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    rounds = max(1, args.rounds)

    print(f"load average at start: {_load()}")
    print("DC motor, tau = 0.01, mu = 0.1, eta = 0.01/sqrt(F); fresh process per case; Numba warmed in the child")
    print(
        "(tiny build + synthesis, eta = 0.1) so compile time is excluded; wall-clock times, medians of "
        f"{rounds} round(s)"
    )
    # smallest first, nearest before all at each size: the largest (16x all) last
    order = sorted(((f, m) for f in factors for m in modes), key=lambda fm: (fm[0], modes.index(fm[1])))
    results = {fm: [] for fm in order}
    for _ in range(rounds):
        for f, m in order:
            if f >= 16 and m == "all":
                avail = _available()
                if avail is not None and avail < NEED_16_ALL:
                    results[(f, m)].append(
                        {"skipped": f"only {avail / GIB:.1f} GiB available, needs >= {NEED_16_ALL / GIB:.0f} GiB"}
                    )
                    continue
            r = run_case(f, m, args.timeout)
            results[(f, m)].append(r)
            print(f"  ran F={f:g} {m}: {json.dumps(r)}", flush=True)

    def med(rs, key):
        vals = [r[key] for r in rs if key in r]
        return statistics.median(vals) if vals else None

    print()
    hdr = (
        f"{'mode':8} {'F':>4} {'states':>10} {'transitions':>12} {'abstr s':>8} {'synth s':>8} "
        f"{'abstr GiB':>9} {'peak GiB':>9} {'base GiB':>9}"
    )
    print(hdr)
    print("-" * len(hdr))
    rows = {}
    for m in modes:
        for f in factors:
            rs = results[(f, m)]
            row = {
                k: med(rs, k)
                for k in (
                    "states",
                    "transitions",
                    "abstraction_s",
                    "synthesis_s",
                    "abstraction_rss",
                    "peak_rss",
                    "base_rss",
                )
            }
            for key in ("abstraction_minflt", "abstraction_sys_s", "abstraction_cpu_s"):
                row[key] = med(rs, key)
            rows[(f, m)] = row
            note = ""
            for r in rs:
                for k in ("refused", "failed", "skipped", "synthesis_error"):
                    if k in r:
                        note = f"  {k}: {r[k]}"
            if row["abstraction_s"] is None:
                row["peak_rss"] = None
            print(
                f"{m:8} {f:>4g} {_fmt(row['states'], '>10d')} {_fmt(row['transitions'], '>12d')} "
                f"{_fmt(row['abstraction_s'], '>8.3f')} {_fmt(row['synthesis_s'], '>8.3f')} "
                f"{_fmt(row['abstraction_rss'] and row['abstraction_rss'] / GIB, '>9.3f')} "
                f"{_fmt(row['peak_rss'] and row['peak_rss'] / GIB, '>9.3f')} "
                f"{_fmt(row['base_rss'] and row['base_rss'] / GIB, '>9.3f')}{note}"
            )
    print()
    print("fitted exponents (least squares of log quantity on log states):")
    for m in modes:
        xs = [rows[(f, m)]["states"] for f in factors]
        parts = []
        for key, name in (
            ("abstraction_s", "abstraction time"),
            ("synthesis_s", "synthesis time"),
            ("abstraction_rss", "abstraction peak RSS"),
            ("peak_rss", "peak RSS"),
        ):
            e = _fit(xs, [rows[(f, m)][key] for f in factors])
            parts.append(f"{name} {_fmt(e, '.2f')}")
            if key == "abstraction_rss":
                inc = [
                    (r["abstraction_rss"] - r["base_rss"]) if r["abstraction_rss"] and r["base_rss"] else None
                    for r in (rows[(f, m)] for f in factors)
                ]
                parts.append(f"its increment over base {_fmt(_fit(xs, inc), '.2f')}")
        print(f"  {m:8} " + ", ".join(parts))
    if "nearest" in modes and "all" in modes:
        print()
        print("'all' (successor boxes) / 'nearest' per factor (target: within 2x in time and memory):")
        for f in factors:
            a, b = rows[(f, "all")], rows[(f, "nearest")]
            if a["abstraction_s"] and b["abstraction_s"]:
                inc = [
                    (r["abstraction_rss"] - r["base_rss"]) if r["abstraction_rss"] and r["base_rss"] else None
                    for r in (a, b)
                ]
                mem = f"{inc[0] / inc[1]:.2f}x" if inc[0] and inc[1] and inc[1] > 0 else "-"
                print(
                    f"  F={f:g}: abstraction time {a['abstraction_s'] / b['abstraction_s']:.2f}x, abstraction "
                    f"peak RSS {a['abstraction_rss'] / b['abstraction_rss']:.2f}x (increment over base {mem}); "
                    f"process CPU {_ratio(a['abstraction_cpu_s'], b['abstraction_cpu_s'])}, page faults "
                    f"{_fmt(a['abstraction_minflt'], '.0f')} vs {_fmt(b['abstraction_minflt'], '.0f')}, system time "
                    f"{_fmt(a['abstraction_sys_s'], '.3f')} vs {_fmt(b['abstraction_sys_s'], '.3f')} s"
                )
    print()
    if 16.0 in factors and "all" in modes:
        row = rows[(16.0, "all")]
        if row["abstraction_s"] is not None and row["synthesis_s"] is None:
            print(
                f"16x 'all' target (abstraction + synthesis <= 10 s, <= 3 GiB): abstraction alone "
                f"{row['abstraction_s']:.2f} s, {row['abstraction_rss'] / GIB:.2f} GiB peak RSS (synthesis on "
                "boxes not measured)"
            )
        elif row["abstraction_s"] is None or row["synthesis_s"] is None:
            print("16x 'all' target (abstraction + synthesis <= 10 s, <= 3 GiB): not measured (see the table)")
        else:
            tot = row["abstraction_s"] + row["synthesis_s"]
            mem = row["peak_rss"] / GIB
            print(
                f"16x 'all' target: abstraction + synthesis {tot:.1f} s vs <= 10 s: {'met' if tot <= 10 else 'NOT met'}"
                f" ({tot / 10:.1f}x); peak RSS {mem:.2f} GiB vs <= 3 GiB: {'met' if mem <= 3 else 'NOT met'}"
                f" ({mem / 3:.1f}x)"
            )
    if args.in_process:
        in_process(factors, modes, rounds)
    print(f"load average at end: {_load()}")
    return 0


def _ratio(a, b):
    return f"{a / b:.2f}x" if a and b else "-"


def in_process(factors, modes, rounds):
    """The builds of :func:`main` in this interpreter, interleaved over rounds; medians, ratios and exponents.

    Parameters
    ----------
    factors : list of float
        Grid factors.
    modes : list of str
        Successor modes.
    rounds : int
        Rounds (each: every factor, every mode, smallest first).

    Returns
    -------
    dict
        ``{(factor, mode): {"abstraction_s": median, "memory_bytes": ..., "states": ...}}``.
    """
    import gc
    import resource
    import time

    sys.path.insert(0, ROOT)
    import stochabs_nb
    from stochabs_nb.studies import cases

    case = cases.dc_motor()
    for m in modes:  # the kernels compiled or loaded (not timed)
        stochabs_nb.abstract(case.system, tau=0.01, eta=0.1, mu=0.1, successors=m, progress=False)
    print()
    print(f"in one process, interleaved ({rounds} round(s); load average {_load()}):")
    res = {(f, m): [] for f in factors for m in modes}
    for _ in range(rounds):
        for f in factors:
            for m in modes:
                if f >= 16 and m == "all":
                    avail = _available()
                    if avail is not None and avail < NEED_16_ALL:
                        continue
                gc.collect()
                r0 = resource.getrusage(resource.RUSAGE_SELF)
                t = time.perf_counter()
                try:
                    model = stochabs_nb.abstract(
                        case.system, tau=0.01, eta=0.01 / f**0.5, mu=0.1, successors=m, progress=False
                    )
                except stochabs_nb.MemoryBudgetError:
                    continue
                dt = time.perf_counter() - t
                r1 = resource.getrusage(resource.RUSAGE_SELF)
                res[(f, m)].append(
                    {
                        "abstraction_s": dt,
                        "minflt": r1.ru_minflt - r0.ru_minflt,
                        "sys_s": r1.ru_stime - r0.ru_stime,
                        "memory_bytes": int(model.memory_bytes),
                        "states": int(model.n_states),
                    }
                )
                del model
    out = {}
    for (f, m), rs in res.items():
        if rs:
            out[(f, m)] = {k: statistics.median(r[k] for r in rs) for k in rs[0]}
            o = out[(f, m)]
            print(
                f"  {m:8} F={f:<4g} abstraction {o['abstraction_s']:.3f} s (median of {len(rs)}), model holds "
                f"{o['memory_bytes'] / GIB:.3f} GiB, page faults {o['minflt']:.0f}, system time {o['sys_s']:.3f} s"
            )
    for m in modes:
        fs = [f for f in factors if (f, m) in out]
        xs = [out[(f, m)]["states"] for f in fs]
        et = _fit(xs, [out[(f, m)]["abstraction_s"] for f in fs])
        em = _fit(xs, [out[(f, m)]["memory_bytes"] for f in fs])
        print(f"  fitted exponents, {m:8}: abstraction time {_fmt(et, '.2f')}, bytes held {_fmt(em, '.2f')}")
    if "nearest" in modes and "all" in modes:
        for f in factors:
            if (f, "all") in out and (f, "nearest") in out:
                a, b = out[(f, "all")], out[(f, "nearest")]
                print(
                    f"  F={f:g}: 'all' / 'nearest' abstraction time {a['abstraction_s'] / b['abstraction_s']:.2f}x, "
                    f"bytes held {a['memory_bytes'] / b['memory_bytes']:.2f}x (in one process)"
                )
    return out


if __name__ == "__main__":
    sys.exit(main())
