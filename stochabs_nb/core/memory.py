"""The one memory probe of the package: how many bytes a new allocation may take."""

import os

__all__ = ["available_memory", "FALLBACK_BYTES"]

#: What :func:`available_memory` answers where the operating system tells nothing (a conservative 8 GiB).
FALLBACK_BYTES = 8 << 30


def available_memory() -> int:
    """Available RAM in bytes.

    Reads ``MemAvailable`` of ``/proc/meminfo`` (Linux: free plus reclaimable memory), else
    ``SC_AVPHYS_PAGES * SC_PAGE_SIZE`` of ``os.sysconf``, else :data:`FALLBACK_BYTES`.

    Returns
    -------
    int
        Bytes available to a new allocation, as the operating system reports them.
    """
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
