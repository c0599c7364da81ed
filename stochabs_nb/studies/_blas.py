"""One BLAS thread for the command's NumPy/SciPy work while it runs (cold start, private).

The analysis stage of ``stochabs-nb case`` (certificates, matrix exponentials, small SDPs) makes many BLAS calls on
tiny matrices.  OpenBLAS's worker threads busy-wait between calls: with the default thread count (one per core)
they burn a core that the background compilation (:mod:`stochabs_nb.studies.precompile`) or the Numba compiler
needs, and on a loaded machine a call waits for a worker that is not scheduled.  Measured on 2 cores at load 10,
``reproduce('dc-motor')`` + ``reproduce('pendulum')``: 1.3-1.7 s CPU with one thread, 6.7-8.7 s CPU with two.  The
results do not depend on it (no reduction is split over threads at these sizes: the command's output is the same
byte for byte).

NumPy is imported before the command runs (the package imports it), so the environment variables are too late;
:func:`single_thread` sets the thread count of every OpenBLAS loaded in the process through its C API (the libraries
are found in ``/proc/self/maps``; elsewhere nothing is done) and restores it afterwards.  Nothing happens when the
user chose a count (``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS``, ``GOTO_NUM_THREADS`` or ``MKL_NUM_THREADS``).
"""

from __future__ import annotations

import contextlib
import ctypes
import os

__all__ = []

#: environment variables by which a user chooses the BLAS thread count (then :func:`single_thread` does nothing)
USER_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "GOTO_NUM_THREADS", "MKL_NUM_THREADS")
#: symbol prefixes of the OpenBLAS builds NumPy and SciPy ship (and of a plain OpenBLAS)
_PREFIXES = ("scipy_openblas", "openblas")
_SUFFIXES = ("64_", "")


def user_chose() -> bool:
    """Whether the environment sets a BLAS thread count."""
    return any(os.environ.get(k, "").strip() for k in USER_ENV)


def _libraries() -> list:
    """Paths of the OpenBLAS shared libraries loaded in this process (Linux; ``[]`` elsewhere)."""
    try:
        with open("/proc/self/maps") as fh:
            paths = {line.split()[-1] for line in fh if "openblas" in line.lower() and "/" in line}
    except OSError:
        return []
    return sorted(p for p in paths if os.path.basename(p).startswith("lib") and ".so" in p)


def _api(path):
    """``(get, set)`` of one loaded OpenBLAS, or ``None``."""
    try:
        # RTLD_NOLOAD only (local scope): RTLD_GLOBAL would promote the loaded BLAS to the global symbol scope for
        # the rest of the process, where libraries loaded later could bind to its unprefixed BLAS symbols
        lib = ctypes.CDLL(path, mode=getattr(os, "RTLD_NOLOAD", 0))
    except OSError:
        return None
    for pre in _PREFIXES:
        for suf in _SUFFIXES:
            get = getattr(lib, f"{pre}_get_num_threads{suf}", None)
            put = getattr(lib, f"{pre}_set_num_threads{suf}", None)
            if get is not None and put is not None:
                get.restype = ctypes.c_int
                get.argtypes = []
                put.restype = None
                put.argtypes = [ctypes.c_int]
                return get, put
    return None


@contextlib.contextmanager
def single_thread(enabled: bool = True):
    """Within the block every loaded OpenBLAS uses one thread (unless the user chose a count); restored after."""
    saved = []
    if enabled and not user_chose():
        for path in _libraries():
            api = _api(path)
            if api is None:
                continue
            get, put = api
            try:
                n = int(get())
                if n != 1:
                    put(1)
                    saved.append((put, n))
            except Exception:  # noqa: BLE001 - best effort: a library without the API keeps its threads
                continue
    try:
        yield len(saved)
    finally:
        for put, n in saved:
            try:
                put(n)
            except Exception:  # noqa: BLE001 - best effort
                pass
