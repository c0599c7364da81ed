"""The one memory probe of the package, and the one budget check every large allocation goes through.

Count before allocating: every function that would allocate or enumerate something whose size depends on the
user's arguments first computes the bytes it needs, then calls :func:`require` with the budget from
:func:`budget`.  The budget a user passes is capped at the memory that is actually there, so that an optimistic
``memory_budget`` never turns into a ``MemoryError`` or the kernel's out-of-memory killer.
"""

from __future__ import annotations

import os
from typing import Optional

__all__ = [
    "available_memory",
    "physical_memory",
    "budget",
    "require",
    "check",
    "SMALL_BYTES",
    "format_bytes",
    "MemoryBudgetError",
    "FALLBACK_BYTES",
]

#: What :func:`available_memory` answers where the operating system tells nothing (a conservative 8 GiB).
FALLBACK_BYTES = 8 << 30


class MemoryBudgetError(ValueError):
    """A computation would need more memory than its budget (a :class:`ValueError`), refused before allocating.

    Parameters
    ----------
    *args
        The message: what would be allocated, the estimate, the budget and what fits.
    """


def available_memory() -> int:
    """Available RAM in bytes.

    Asks ``psutil.virtual_memory().available`` (free plus reclaimable memory), else ``MemAvailable`` of
    ``/proc/meminfo``, else ``SC_AVPHYS_PAGES * SC_PAGE_SIZE`` of ``os.sysconf``, else :data:`FALLBACK_BYTES`.

    Returns
    -------
    int
        Bytes available to a new allocation, as the operating system reports them.

    References
    ----------
    Not from the paper: the toolkit's rule that a large allocation is checked against the memory available first
    (``psutil.virtual_memory``, else the operating system's own counters), so that a too large request is refused with a
    :class:`MemoryBudgetError` instead of swapping or being killed.
    """
    try:
        import psutil

        return int(psutil.virtual_memory().available)
    except Exception:  # psutil missing or unsupported platform: fall back to the OS's own files
        pass
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return FALLBACK_BYTES


def physical_memory() -> int:
    """Total physical RAM in bytes (``psutil.virtual_memory().total``, else ``os.sysconf``, else the fallback).

    Returns
    -------
    int
        Total physical memory in bytes.

    References
    ----------
    Not from the paper: the toolkit's rule that a large allocation is checked against the memory available first
    (``psutil.virtual_memory``, else the operating system's own counters), so that a too large request is refused with a
    :class:`MemoryBudgetError` instead of swapping or being killed.
    """
    try:
        import psutil

        return int(psutil.virtual_memory().total)
    except Exception:
        pass
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return FALLBACK_BYTES


def format_bytes(n: float) -> str:
    """``n`` bytes in a readable unit (``"1.5 GiB"``).

    Parameters
    ----------
    n : float
        Bytes.

    Returns
    -------
    str
        The amount with one decimal in B, KiB, MiB, GiB, TiB or PiB.

    Raises
    ------
    TypeError, ValueError
        When ``n`` is not a number (``float(n)`` fails).

    References
    ----------
    Not from the paper: the toolkit's rule that a large allocation is checked against the memory available first
    (``psutil.virtual_memory``, else the operating system's own counters), so that a too large request is refused with a
    :class:`MemoryBudgetError` instead of swapping or being killed.
    """
    n = float(n)
    if n != n or n in (float("inf"), float("-inf")):
        return "more bytes than a float can count"
    if not abs(n) < 1e6 * 1024.0**5:  # beyond a million PiB (or inf/NaN): exponent notation, not 300 digits
        return f"{n:.3g} B"
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PiB"  # pragma: no cover


def budget(memory_budget=None, *, fraction: float = 0.5, name: str = "memory_budget") -> int:
    """The byte budget of one computation: the user's ``memory_budget`` capped at the available memory.

    Parameters
    ----------
    memory_budget : int, optional
        Bytes the user allows; None gives ``fraction`` of :func:`available_memory`.  A value above the available
        memory is capped there (the machine cannot give more, whatever the user asks).
    fraction : float
        Share of the available memory used when ``memory_budget`` is None.
    name : str
        The parameter's name, for the message.

    Returns
    -------
    int
        The budget in bytes.

    Raises
    ------
    ValueError
        If ``memory_budget`` is not a positive number of bytes.

    References
    ----------
    Not from the paper: the toolkit's rule that a large allocation is checked against the memory available first
    (``psutil.virtual_memory``, else the operating system's own counters), so that a too large request is refused with a
    :class:`MemoryBudgetError` instead of swapping or being killed.
    """
    avail = available_memory()
    if memory_budget is None:
        return max(1, int(avail * fraction))
    from stochabs_nb.core.coerce import real

    b = real(name, memory_budget, positive=True, finite=False, hint="Give a number of bytes, e.g. 2 * 2**30.")
    return int(min(b, avail))


def require(nbytes: float, what: str, limit: int, *, suggestion: str = "") -> int:
    """Refuse, before allocating, a computation that needs more than ``limit`` bytes.

    Parameters
    ----------
    nbytes : float
        The estimate (may be astronomically large: it is a float, never allocated).
    what : str
        What would be allocated (``"the input grid U_q (2e9 points)"``).
    limit : int
        The budget (:func:`budget`).
    suggestion : str
        What fits, or what to change.

    Returns
    -------
    int
        ``nbytes`` as an int when it fits.

    Raises
    ------
    MemoryBudgetError
        When it does not fit.

    References
    ----------
    Not from the paper: the toolkit's rule that a large allocation is checked against the memory available first
    (``psutil.virtual_memory``, else the operating system's own counters), so that a too large request is refused with a
    :class:`MemoryBudgetError` instead of swapping or being killed.
    """
    if not nbytes <= limit:  # also catches NaN
        tail = f" {suggestion}" if suggestion else ""
        raise MemoryBudgetError(
            f"{what} would need about {format_bytes(nbytes)}, over the memory budget of {format_bytes(limit)} "
            f"(available: {format_bytes(available_memory())}); refused before allocating.{tail}"
        )
    return int(nbytes)


#: :func:`check` does not probe the operating system for allocations up to this size (the probe costs ~0.3 ms,
#: more than allocating them; a machine without 16 MiB to spare fails anyway)
SMALL_BYTES = 1 << 24


def check(nbytes: float, what: str, memory_budget=None, *, fraction: float = 0.5, suggestion: str = "") -> int:
    """:func:`require` against :func:`budget` (``memory_budget``, ``fraction``), without a probe for small sizes.

    Parameters
    ----------
    nbytes : float
        The estimate.
    what : str
        What would be allocated.
    memory_budget : int, optional
        The user's budget (see :func:`budget`); given, it is always checked.
    fraction : float
        Share of the available memory when ``memory_budget`` is None.
    suggestion : str
        What fits, or what to change.

    Returns
    -------
    int
        ``nbytes`` as an int when it fits.

    Raises
    ------
    MemoryBudgetError
        When it does not fit.

    References
    ----------
    Not from the paper: the toolkit's rule that a large allocation is checked against the memory available first
    (``psutil.virtual_memory``, else the operating system's own counters), so that a too large request is refused with a
    :class:`MemoryBudgetError` instead of swapping or being killed.
    """
    if memory_budget is None and 0 <= nbytes <= SMALL_BYTES:
        return int(nbytes)
    return require(nbytes, what, budget(memory_budget, fraction=fraction), suggestion=suggestion)


def _cap(memory_budget: Optional[int]) -> Optional[int]:
    """Compat: a user budget capped at the available memory (None stays None)."""
    return None if memory_budget is None else budget(memory_budget)
