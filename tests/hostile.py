"""Shared tools of the hostile-input suites (``tests/test_hostile_*.py``): junk values, the clean-error check, a
per-case timeout and a memory-limited subprocess.

The promise checked everywhere: a public call either returns a sane result or raises a :class:`ValueError`
(subclass) whose message names the offending parameter — no other exception type, no crash, no hang, and no large
allocation before the refusal.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import subprocess
import sys
import textwrap
import threading

import numpy as np
from hypothesis import strategies as st

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: values that no numeric parameter may accept silently (each must give a ValueError naming the parameter)
JUNK_SCALARS = [
    None,
    "0.1",
    "abc",
    b"1",
    1j,
    complex(0.1, 0.0),
    np.complex128(0.1),
    float("nan"),
    float("inf"),
    float("-inf"),
    True,
    [0.1, 0.2],
    np.array([0.1, 0.2]),
    {},
    object(),
]

#: extreme but representable floats: a call either works or refuses with a ValueError (never Overflow/ZeroDivision)
EXTREME_FLOATS = [5e-324, 1e-320, 1.5e-47, 1e-12, 1e12, 1e259, 1e300, 1.7976931348623157e308, -1e300, -1e-320, 0.0]


def junk_scalars():
    """A hypothesis strategy of values that are not one finite real number (plus a few that are, extreme ones)."""
    return st.one_of(
        st.sampled_from(JUNK_SCALARS),
        st.text(max_size=5),
        st.complex_numbers(allow_nan=True, allow_infinity=True).filter(lambda z: z.imag != 0),
        st.lists(st.floats(), min_size=2, max_size=3),
        st.floats(allow_nan=True, allow_infinity=True),
    )


def junk_arrays(max_dims: int = 3, max_side: int = 4):
    """A hypothesis strategy of array-like junk: arbitrary shapes and dtypes, NaN/inf, complex, ragged, None."""
    from hypothesis.extra import numpy as hnp

    dtypes = st.sampled_from([np.float64, np.float32, np.int64, np.int8, np.complex128, np.bool_, np.uint8])
    arrays = dtypes.flatmap(
        lambda dt: hnp.arrays(dt, hnp.array_shapes(min_dims=0, max_dims=max_dims, min_side=0, max_side=max_side))
    )
    return st.one_of(
        arrays,
        st.sampled_from([None, "x", [[1.0, 2.0], [3.0]], [], [[]], 3.0, [1j, 2.0], object()]),
    )


def _message(exc: BaseException) -> str:
    return str(exc)


def assert_clean(fn, *args, names=(), allow=(), **kwargs):
    """Call ``fn``; it must return or raise a ValueError whose message names one of ``names``.

    Parameters
    ----------
    fn : callable
    *args, **kwargs
        Its arguments.
    names : str or sequence of str
        Words of which at least one must appear in a ValueError's message (the parameter's name).  Empty: any
        ValueError with a non-empty message.
    allow : tuple of exception types
        Further exception types that are a correct answer here (rare; say why at the call).

    Returns
    -------
    object or ValueError
        The result, or the ValueError raised.
    """
    if isinstance(names, str):
        names = (names,)
    try:
        return fn(*args, **kwargs)
    except ValueError as exc:
        msg = _message(exc)
        assert msg.strip(), f"{fn.__name__}: a ValueError with an empty message"
        assert "Traceback" not in msg
        if names:
            assert any(n.lower() in msg.lower() for n in names), (
                f"{getattr(fn, '__name__', fn)}: the message does not name any of {names}: {msg!r}"
            )
        return exc
    except allow as exc:  # noqa: B014 - caller's explicit exceptions
        return exc
    except BaseException as exc:  # noqa: BLE001 - the point of the check
        if isinstance(exc, (KeyboardInterrupt, SystemExit, CaseTimeout)):
            raise
        raise AssertionError(
            f"{getattr(fn, '__name__', fn)} raised {type(exc).__name__} (not a ValueError): {exc!r}"
        ) from exc


class CaseTimeout(Exception):
    """Raised by :func:`time_limit` when one case runs too long (a hang)."""


@contextlib.contextmanager
def time_limit(seconds: float):
    """Fail a case that runs longer than ``seconds`` (SIGALRM in the main thread; a no-op elsewhere).

    A Numba kernel does not see the alarm until it returns, so a hang inside a kernel is caught only when it ends;
    :func:`run_isolated` is the hard limit for those.
    """
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "setitimer"):
        yield
        return

    def _raise(signum, frame):
        raise CaseTimeout(f"case ran past {seconds} s (a hang)")

    old = signal.signal(signal.SIGALRM, _raise)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def run_isolated(code: str, *, timeout: float = 300, address_space: int | None = None, env=None):
    """Run ``code`` in a fresh interpreter; return the CompletedProcess (a crash is a negative return code).

    Parameters
    ----------
    code : str
        Python source.  With ``address_space``, the code may call ``limit_memory()`` (defined for it) after its
        imports: it sets ``RLIMIT_AS`` to the current address space plus ``address_space`` bytes, so that any large
        allocation afterwards fails with a MemoryError — a refusal must come first.
    timeout : float
        Seconds (a hang fails the test through ``subprocess.TimeoutExpired``).
    address_space : int, optional
        Head room in bytes for ``limit_memory()``.
    env : dict, optional
        Extra environment variables.
    """
    prelude = textwrap.dedent(
        f"""
        import os, resource, sys
        sys.path.insert(0, {os.path.join(ROOT, "tests")!r})

        def _vm_size():
            with open("/proc/self/status") as fh:
                for line in fh:
                    if line.startswith("VmSize:"):
                        return int(line.split()[1]) * 1024
            return 0

        def limit_memory(extra={int(address_space or 0)}):
            cap = _vm_size() + extra
            resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
            return cap
        """
    )
    full_env = dict(os.environ)
    full_env.setdefault("NUMBA_NUM_THREADS", "1")
    if env:
        full_env.update(env)
    return subprocess.run(
        [sys.executable, "-c", prelude + "\n" + textwrap.dedent(code)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=full_env,
    )


def finite_or_none(x) -> bool:
    """True when ``x`` is None or a finite float (a sane scalar result)."""
    return x is None or (isinstance(x, (int, float, np.floating)) and math.isfinite(float(x)))
