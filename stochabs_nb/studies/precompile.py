"""Compile a case's later kernels in a background process on the second core (cold start, private).

Numba compiles serially within a process (one compiler lock), and a cold ``stochabs-nb case NAME`` spends most of
its time compiling.  :func:`start` launches, as the command starts (its analysis stage runs with one BLAS
thread meanwhile, :mod:`stochabs_nb.studies._blas`: OpenBLAS's busy-waiting workers made it 2-5x slower next to
another process), ``python -m stochabs_nb.studies.precompile NAME``, which
compiles, with ``cache=True``, the kernels the command needs
late (the synthesis kernels of the case's semantics, the simulation kernel of its drift kind and the drift guards
the simulation uses; for a nonlinear drift also the abstraction's second flow kernel) while the main process builds
the abstraction; when the main process reaches a kernel it
loads it from Numba's on-disk cache.
It runs at the same priority as the main process (a niced one starves on a loaded machine, and the main process
would wait for it).

Why this is safe:

* The main process never depends on the background one: a kernel the background has not finished is simply
  compiled by the main process (Numba's own cache lookup decides); a background process that is slow, fails or is
  missing changes nothing but the time.
* Numba writes every cache file (index and data) to a temporary name and renames it into place (atomic on POSIX);
  an index entry whose data file is not there yet is a cache miss.  Both processes compile the same source with
  the same explicit signatures, so they write the same entries.  The generated drift files are created once
  (``os.link``, first writer wins; :mod:`stochabs_nb._kernels.filecache`).
* It is not started when the cache already holds the kernels, on a single core, for ``--table-only``, or when
  ``STOCHABS_NB_NO_PRECOMPILE`` is set (``stochabs-nb case --no-precompile``); it is terminated when the command
  ends, and it stops by itself between two kernels when its parent has gone.

:meth:`Background.enter` tells the background which stage the main process has reached (it skips the kernels
the main process compiles now itself) and waits for a kernel of that stage that the background is compiling at that
moment (it is further along than a fresh compilation would be) instead of compiling it twice.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

from stochabs_nb.studies import _blas

__all__ = []

#: set to a non-empty value other than 0: no background compilation
ENV = "STOCHABS_NB_NO_PRECOMPILE"
#: the kernels each stage of the command needs (labels of :func:`plan`), stages in the command's order
STAGE_KERNELS = {
    "analysis": (),
    "abstraction": (),
    "synthesis": ("synthesis",),
    "simulation": ("simulation", "drift-guards"),
}
_STAGE_OF = {label: stage for stage, labels in STAGE_KERNELS.items() for label in labels}
#: kernels the main process needs in the middle of a stage (not at its start): the background compiles them while
#: the main process is in that stage, and skips them only once it has left it (the main process never waits for them)
DURING = {"flow": "abstraction"}
#: the kernels a stage waits for when the background is compiling them as the stage starts (the simulation needs
#: its small drift guards first, then the kernel: it waits for both)
STAGE_WAIT = {
    "analysis": (),
    "abstraction": (),
    "synthesis": ("synthesis",),
    "simulation": ("simulation", "drift-guards"),
}
_ORDER = tuple(STAGE_KERNELS)


def _disabled() -> bool:
    return os.environ.get(ENV, "").strip() not in ("", "0")


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def plan(case, simulation: bool = True) -> list:
    """``[(label, function, compile)]`` in the order the background compiles them.

    ``function`` is the Python function whose cache index tells whether the kernel is already compiled (``None``
    for generated code and for the synthesis kernels, which :func:`stochabs_nb.synthesis.warm_up` compiles by
    solving a toy game), ``compile`` a callable that compiles (or loads) it.  The background starts with the
    analysis and the abstraction, whose kernels the main process needs at once (it compiles them itself), but for a
    nonlinear drift the abstraction's second flow kernel (fixed-step points, needed after the first) comes first.
    Then the simulation kernel: it is needed last and takes longest to compile (5-8 s CPU, more than the
    abstraction's and the synthesis's kernels together), so the main process compiles the synthesis kernels itself
    meanwhile instead of waiting for them; the synthesis kernels come last (compiled here only while the main
    process has not reached the synthesis).  Nothing without the simulation (the command stops after the
    synthesis: the synthesis kernels alone are not worth a process).
    """
    from stochabs_nb._kernels import sde as _sde

    if not simulation:
        return []
    system = case.system
    if getattr(system, "is_linear", False):
        out = [("simulation", _sde._open_loop_linear_kernel, lambda: _sde.open_loop_linear_kernel)]
    else:
        from stochabs_nb._kernels import flow as _flow
        from stochabs_nb.simulation import integrate as _integrate

        out = [
            # the abstraction compiles the flow kernel of its explicit points (dp45) first, then this one: here
            # while the main process compiles that one (the drift is an argument: no drift needed to compile it)
            ("flow", _flow._fixed_points_py, _flow.get_fixed_points_kernel),
            ("simulation", _sde._open_loop_kernel, lambda: _sde.open_loop_kernel),
            ("drift-guards", None, lambda: _integrate._drift(system)),
        ]
    out.append(("synthesis", None, lambda: _warm_synthesis(case)))
    return out


def _warm_synthesis(case) -> None:
    """The synthesis kernels of the case's semantics (a nearest-successor model: the deterministic game)."""
    from stochabs_nb.studies import cases
    from stochabs_nb.synthesis import warm_up

    prob = cases.problem(case)
    sem = prob.semantics or ("deterministic" if getattr(prob, "successors", "nearest") == "nearest" else "game")
    warm_up((sem,))


def _cached(func) -> bool:
    """Whether Numba's cache holds a fresh entry for ``func`` (its index exists and matches the source)."""
    from numba.core.caching import FunctionCache

    try:
        return bool(FunctionCache(func)._cache_file._load_index())
    except Exception:  # noqa: BLE001 - no usable cache location, or another Numba: treat as warm (do nothing)
        return True


class Background:
    """A running background compilation (see the module docstring)."""

    def __init__(self, proc, status_dir: str, labels):
        self.proc = proc
        self.status_dir = status_dir
        self.labels = tuple(labels)

    def _read(self, name: str) -> str:
        return _read(self.status_dir, name)

    def done(self) -> set:
        """Labels the background has finished."""
        return set(self._read("done").split())

    def current(self) -> str:
        """The label it is compiling now (``""`` when none)."""
        cur = self._read("current")
        return "" if cur in self.done() else cur

    def alive(self) -> bool:
        return self.proc.poll() is None

    def enter(self, stage: str, timeout: float = 120.0) -> float:
        """The main process starts ``stage``: the background skips the kernels of this and earlier stages that it
        has not started (they are compiled here), and this waits while it compiles one of them (it is further
        along than a new compilation here would be).  Returns the seconds waited."""
        _write(self.status_dir, "main", stage)
        return self.wait_current(STAGE_WAIT.get(stage, ()), timeout)

    def wait_current(self, labels, timeout: float = 120.0) -> float:
        """Wait while the background compiles one of ``labels``; returns the seconds waited."""
        t0 = time.perf_counter()
        want = set(labels)
        while self.alive() and self.current() in want and time.perf_counter() - t0 < timeout:
            time.sleep(0.05)
        return time.perf_counter() - t0

    def stop(self) -> None:
        """Terminate it (if still running) and remove its status folder."""
        try:
            if self.proc.poll() is None:
                self.proc.terminate()
                try:
                    self.proc.wait(timeout=2.0)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(timeout=2.0)
        except (OSError, subprocess.TimeoutExpired):  # pragma: no cover - already gone, or unkillable (D state)
            pass
        import shutil

        shutil.rmtree(self.status_dir, ignore_errors=True)


def start(case, simulation: bool = True):
    """Start the background compilation for ``case`` (a Case); ``None`` where it is not worth it or disabled."""
    if _disabled() or _cores() < 2:
        return None
    try:
        items = plan(case, simulation)
        # warm when every kernel with a cache index of its own is cached (the generated drift guards and the
        # synthesis kernels, compiled with them on a cold start, are not looked up)
        if all(_cached(func) for _, func, _ in items if func is not None):
            return None
        todo = [label for label, func, _ in items if func is None or not _cached(func)]
        status = tempfile.mkdtemp(prefix="stochabs-nb-precompile-")
        env = dict(os.environ)
        env[ENV] = "1"  # never recursive
        if not _blas.user_chose():  # one BLAS thread: no busy-waiting workers on the main process's core
            env["OPENBLAS_NUM_THREADS"] = "1"
        cmd = [sys.executable, "-m", "stochabs_nb.studies.precompile", case.name, status, str(os.getpid())]
        if not simulation:
            cmd.append("--no-simulation")
        proc = subprocess.Popen(
            cmd,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            close_fds=True,
            # its own session: where the kernel groups processes by session for fair scheduling (Linux
            # autogroup), a child in the command's session would split the command's share instead of using the
            # second core; it is stopped by pid (stop) and stops by itself when the command has gone
            start_new_session=True,
        )
    except Exception:  # noqa: BLE001 - no background: the main process compiles everything itself
        return None
    return Background(proc, status, todo)


def _child(argv) -> int:
    name, status, parent = argv[0], argv[1], int(argv[2])
    simulation = "--no-simulation" not in argv[3:]
    _trace("bg imported-start")
    from stochabs_nb.studies import cases

    case = cases.get_case(name)
    _trace("bg imported")
    done = []
    for label, func, compile_ in plan(case, simulation):
        if os.getppid() != parent:  # the command has ended
            return 0
        if func is not None and _cached(func):
            continue
        main = _read(status, "main")
        if main in _ORDER and label in DURING:
            if _ORDER.index(main) > _ORDER.index(DURING[label]):
                continue  # the main process has left the stage that needs it
        elif main in _ORDER and _ORDER.index(main) >= _ORDER.index(_STAGE_OF.get(label, _ORDER[-1])):
            continue  # the main process is there already and compiles it itself
        _write(status, "current", label)
        _trace(f"bg start {label}")
        try:
            compile_()
        except Exception:  # noqa: BLE001 - the main process compiles it itself
            pass
        done.append(label)
        _trace(f"bg done {label}")
        _write(status, "done", " ".join(done))
    _write(status, "current", "")
    return 0


#: a file name: the main and the background process append a line per stage / kernel there (time, pid, CPU seconds;
#: a diagnostic for the cold-start benchmark)
TRACE_ENV = "STOCHABS_NB_PRECOMPILE_TRACE"


def _trace(msg: str) -> None:
    p = os.environ.get(TRACE_ENV)
    if p:
        with open(p, "a") as fh:
            fh.write(f"{time.time():.3f} {os.getpid()} {msg} cpu={sum(os.times()[:2]):.2f}\n")


def _read(folder: str, name: str) -> str:
    try:
        with open(os.path.join(folder, name)) as fh:
            return fh.read().strip()
    except OSError:
        return ""


def _write(folder: str, name: str, text: str) -> None:
    tmp = os.path.join(folder, f".{name}.{os.getpid()}")
    try:
        with open(tmp, "w") as fh:
            fh.write(text)
        os.replace(tmp, os.path.join(folder, name))
    except OSError:
        pass


if __name__ == "__main__":  # pragma: no cover - the background process
    raise SystemExit(_child(sys.argv[1:]))
