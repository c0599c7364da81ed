"""The layout basics of a Zarr model store, shared by the writer/opener and the model they give.

The ``format`` / version attributes, the metadata keys, :class:`StoreError`, the lazy Zarr import, the block
digest (the completion marker) and the marker scan.  Private: :mod:`stochabs_nb.abstraction.chunked` re-exports
every name (where they were defined before), :mod:`stochabs_nb.abstraction.chunked_model` reads them.
"""

from __future__ import annotations

import hashlib

import numpy as np

#: the ``format`` attribute of a store
STORE_FORMAT = "stochabs_nb.ChunkedModel"
#: the store layout this module writes and reads
STORE_VERSION = 1
#: default bytes of one block of ``successors`` (a worker holds a few of them at a time)
DEFAULT_BLOCK_BYTES = 16 << 20
_META_KEYS = (
    "toolkit_version",
    "system_fingerprint",
    "grid_fingerprint",
    "domain_kind",
    "eta",
    "tau",
    "mu",
    "successors_mode",
    "max_integration_error",
    "integration_error_rigorous",
    "build_time_s",
    "memory_bytes",
)
_BOX_TABLES = ("shapes", "outside_pairs", "outside_lo", "outside_hi")


class StoreError(ValueError):
    """A Zarr store that is not a complete, intact model store (a :class:`ValueError`, naming the store).

    Parameters
    ----------
    *args
        The message: what is wrong and what to do (rebuild the model, or finish the build).
    """


def _zarr():
    try:
        import zarr
    except ImportError as exc:  # pragma: no cover - zarr is in the distributed extra
        raise ImportError("Zarr-backed models need zarr >= 3: pip install 'stochabs_nb[distributed]'.") from exc
    return zarr


def _hash_array(h, a) -> None:
    """Feed an array to the hash ``h``: its dtype, its shape and its bytes (C order).  The one array encoding of the
    block markers (:func:`_digest`), the store's content digest and the layout-1 file checksum."""
    a = np.ascontiguousarray(a)
    h.update(str(a.dtype).encode())
    h.update(repr(a.shape).encode())
    h.update(a.tobytes())


def _digest(*arrays) -> int:
    """The completion marker of a block: SHA-256 over dtype, shape and bytes of its arrays, top bit set (never 0)."""
    h = hashlib.sha256()
    for a in arrays:
        _hash_array(h, a)
    return int.from_bytes(h.digest()[:8], "little") | (1 << 63)


def _grid_meta(grid):
    dom = grid.domain
    boxes = np.array([[b.lo, b.hi] for b in dom.boxes], dtype=np.float64)
    return boxes, type(dom).__name__


def _missing_blocks(g):
    dig = np.asarray(g["chunk_digest"][:])
    return np.flatnonzero(dig == 0)
