"""What the command line shows while it works: a one-time "compiling kernels" line, the compile time apart from the
run time of each stage, and tqdm progress bars (on stderr, so the tables on stdout stay clean).

:class:`CompileWatch` listens to Numba's ``numba:compile`` events (fired only when a function is really compiled,
not when it is loaded from the on-disk cache) and adds up the seconds of the outermost compilations; the first
compilation of a cached kernel prints the line ``compiling kernels (first run only) ...`` once.
:class:`Stage` times one stage of the command and splits its time into compile time and run time.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Optional

from stochabs_nb.core.coerce import integer

__all__ = ["COMPILE_MESSAGE", "CompileWatch", "Stage", "stage_bar"]

#: the line printed (once per process) when Numba compiles a kernel that it will cache
COMPILE_MESSAGE = "compiling kernels (first run only; later runs load them from Numba's cache) ..."


def _caches(dispatcher) -> bool:
    """Whether the dispatcher writes its compiled code to Numba's on-disk cache (``cache=True``)."""
    cache = getattr(dispatcher, "_cache", None)
    return cache is not None and type(cache).__name__ != "NullCache"


class CompileWatch:
    """Counts Numba's compile time while active (a context manager) and says once that kernels are compiling.

    Parameters
    ----------
    stream : file-like, optional
        Where the one-time message goes (default ``sys.stderr``; ``None``: no message).
    message : str
        The message (default :data:`COMPILE_MESSAGE`).

    Attributes
    ----------
    seconds : float
        Seconds spent compiling (outermost compilations only: a kernel compiling the functions it calls counts
        once).
    cached_seconds : float
        Of them, the compilations of kernels that go to the on-disk cache (not repeated on the next run).
    compiled : int
        Number of outermost compilations.
    announced : bool
        Whether the message was printed.

    References
    ----------
    Not from the paper: Numba's event API (``numba.core.event``, the ``numba:compile`` event) and its on-disk
    cache (``cache=True`` kernels); the message is printed with ``tqdm.write``.
    """

    def __init__(self, stream=None, message: str = COMPILE_MESSAGE):
        self.stream = sys.stderr if stream is None else stream
        self.quiet = stream is False
        self.message = message
        self.seconds = 0.0
        self.cached_seconds = 0.0
        self.compiled = 0
        self.announced = False
        self._depth = 0
        self._t0 = 0.0
        self._cached = False
        self._lock = threading.Lock()
        self._listener = None

    # the event hooks (numba.core.event.Listener protocol)
    def _start(self, event) -> None:
        with self._lock:
            disp = (getattr(event, "data", None) or {}).get("dispatcher")
            if self._depth == 0:
                self._t0 = time.perf_counter()
                self._cached = _caches(disp)
            self._depth += 1
            if not self.announced and not self.quiet and _caches(disp):
                self.announced = True
                try:
                    from tqdm import tqdm  # tqdm.write keeps an active progress bar intact below the line

                    tqdm.write(self.message, file=self.stream)
                    self.stream.flush()
                except (OSError, ValueError, AttributeError):  # a closed stream: the message is only a courtesy
                    pass

    def _end(self, event) -> None:
        with self._lock:
            self._depth = max(0, self._depth - 1)
            if self._depth == 0:
                dt = time.perf_counter() - self._t0
                self.seconds += dt
                self.cached_seconds += dt if self._cached else 0.0
                self.compiled += 1

    def __enter__(self) -> "CompileWatch":
        from numba.core import event as ev

        watch = self

        class _Listener(ev.Listener):
            def on_start(self, event):
                watch._start(event)

            def on_end(self, event):
                watch._end(event)

        self._listener = _Listener()
        ev.register("numba:compile", self._listener)
        return self

    def __exit__(self, *exc) -> None:
        from numba.core import event as ev

        if self._listener is not None:
            ev.unregister("numba:compile", self._listener)
            self._listener = None


class Stage:
    """The wall time of one stage, split into Numba compile time and run time (a context manager).

    Parameters
    ----------
    watch : CompileWatch or None
        The active watch (``None``: all the time counts as run time).

    Attributes
    ----------
    total_s, compile_s, run_s : float
        Wall seconds of the stage; of them, compiling; the rest.
    first_run_s : float
        Of ``compile_s``, the compilations of cached kernels (first run only).

    References
    ----------
    Not from the paper: wall-clock timing with :func:`time.perf_counter`, split by the compile seconds a
    :class:`CompileWatch` counts.
    """

    def __init__(self, watch: Optional[CompileWatch] = None):
        self.watch = watch
        self.total_s = self.compile_s = self.run_s = self.first_run_s = 0.0

    def __enter__(self) -> "Stage":
        self._t0 = time.perf_counter()
        self._c0 = self.watch.seconds if self.watch is not None else 0.0
        self._f0 = self.watch.cached_seconds if self.watch is not None else 0.0
        return self

    def __exit__(self, *exc) -> None:
        self.total_s = time.perf_counter() - self._t0
        c = (self.watch.seconds - self._c0) if self.watch is not None else 0.0
        self.compile_s = min(max(c, 0.0), self.total_s)
        self.run_s = self.total_s - self.compile_s
        f = (self.watch.cached_seconds - self._f0) if self.watch is not None else 0.0
        self.first_run_s = min(max(f, 0.0), self.compile_s)

    def timing(self) -> str:
        """``"1.23 s"``, or ``"1.23 s run + 4.56 s compiling kernels (3.2 s of it first run only)"``.

        Returns
        -------
        str
            The text (compilations of uncached code, e.g. a generated drift, recur on every run).
        """
        if self.compile_s < 0.005:
            return f"{self.total_s:.2f} s"
        text = f"{self.run_s:.2f} s run + {self.compile_s:.2f} s compiling kernels"
        if self.first_run_s >= self.compile_s - 0.005:
            return text + " (first run only)"
        if self.first_run_s >= 0.005:
            return text + f" ({self.first_run_s:.2f} s of it first run only)"
        return text + " (uncached code: on every run)"


def stage_bar(desc: str, steps: int, enabled: bool = True):
    """A tqdm progress bar over the ``steps`` steps of a stage (on stderr; a no-op object when disabled).

    Parameters
    ----------
    desc : str
        The bar's label.
    steps : int
        Number of steps.
    enabled : bool
        False: an object with the same methods that shows nothing.

    Returns
    -------
    tqdm.tqdm or object
        With ``update(n)``, ``set_postfix_str(text)`` and ``close()``.

    Raises
    ------
    InputError
        When ``steps`` is not a non-negative integer.

    References
    ----------
    Not from the paper: progress bars with tqdm (``tqdm.auto.tqdm``, written to stderr).
    """
    steps = integer("steps", steps, low=0, hint="It is the number of steps of the stage's progress bar.")
    if enabled:
        from tqdm.auto import tqdm

        return tqdm(total=steps, desc=desc, unit="step", leave=False, file=sys.stderr)

    class _Quiet:
        def update(self, n=1):
            return None

        def set_postfix_str(self, text="", refresh=True):
            return None

        def close(self):
            return None

    return _Quiet()
