"""Zarr-backed symbolic models: the ``(n_states, n_inputs)`` arrays of ``S_q(Sigma)`` chunked by blocks of states.

A store (a Zarr v3 group, on disk or any store Zarr opens) holds

* ``successors`` (int32/int64 ``(N, k)``, chunks ``(chunk_states, k)``), and for ``successors="all"`` either the
  implicit successor boxes of :class:`~stochabs_nb.abstraction.boxes.SuccessorBoxes` (``codes`` ``(N, k)`` chunked
  the same way, the small ``shapes`` / ``outside_*`` tables in one chunk each) or, for a model that carries the
  explicit relation, ``post_indptr`` (chunks of ``chunk_states * k`` rows) and ``post_indices``;
* ``domain_boxes`` and ``inputs`` (small, one chunk each), and the model's metadata as group attributes (the keys of
  :meth:`SymbolicModel.save`, plus ``format``, ``store_version``, ``chunk_states``, ``complete``);
* ``chunk_digest`` (uint64 ``(n_chunks,)``, one Zarr chunk per element): the completion marker of each state
  block, the first 8 bytes of the SHA-256 of its arrays with the top bit set, written *after* the block's data.

A block whose marker is missing (its writer died, or was still writing) makes :func:`open_zarr` refuse the store;
a block whose bytes do not reproduce their marker (a torn or modified write) is refused when it is read (and on
open with ``verify=True``, the default).  So a store with a half-written chunk is never accepted.

The markers and the ``content_sha256`` attribute (SHA-256 of the metadata and the small arrays, written by
:func:`finish_store`, checked on open) are unkeyed: they catch accidents, not a crafted store.  The boundary is the
content validation of :mod:`stochabs_nb.abstraction._storecheck`, the checks of :meth:`SymbolicModel.load`: on
every open the metadata, domain, lattice extent, inputs and box tables (every side box meeting the outside of
``[D]_eta``), and on every block read, before any kernel sees it, its successors, codes (no box one lattice
point wide), outside pairs and CSR rows.  These keep every kernel in bounds and refuse what no build writes; they
cannot show that the relation is the system's (a crafted store can hold another valid-looking one): the
guarantees rest on a store written by a build.

:class:`~stochabs_nb.abstraction.chunked_model.ChunkedModel` (in its own module, re-exported here) behaves as a
:class:`~stochabs_nb.abstraction.model.SymbolicModel` to every consumer: its arrays are read (each block verified)
when first used, after a memory check; :meth:`~stochabs_nb.abstraction.chunked_model.ChunkedModel.to_memory` gives
the in-memory model (with every check of :meth:`~stochabs_nb.abstraction.model.SymbolicModel.load`),
:func:`to_zarr` the converse.  Models that do not fit one process are solved by
:func:`stochabs_nb.synthesis.distributed.synthesize_distributed`, which reads the blocks on the workers.  The layout
basics (:class:`StoreError`, the block digest) are in the private ``_store``, also re-exported here.
"""

from __future__ import annotations

import json
import os
import uuid

import numpy as np

from stochabs_nb._version import __version__
from stochabs_nb.abstraction import _storecheck as _chk
from stochabs_nb.abstraction._store import (  # noqa: F401 - re-exported (defined here before)
    _BOX_TABLES,
    _META_KEYS,
    DEFAULT_BLOCK_BYTES,
    STORE_FORMAT,
    STORE_VERSION,
    StoreError,
    _digest,
    _grid_meta,
    _missing_blocks,
    _zarr,
)
from stochabs_nb.abstraction.chunked_model import ChunkedModel
from stochabs_nb.abstraction.model import LAYOUT_VERSION, SUCCESSOR_MODES
from stochabs_nb.core.coerce import InputError, boolean, integer
from stochabs_nb.core.memory import MemoryBudgetError
from stochabs_nb.sets.boxes import Box, BoxUnion
from stochabs_nb.sets.grid import Grid

__all__ = [
    "ChunkedModel",
    "to_zarr",
    "open_zarr",
    "default_chunk_states",
    "create_store",
    "write_block",
    "finish_store",
    "StoreError",
    "STORE_FORMAT",
    "STORE_VERSION",
    "MemoryBudgetError",
]


def default_chunk_states(n_inputs, itemsize=4, block_bytes=DEFAULT_BLOCK_BYTES) -> int:
    """States per block: about ``block_bytes`` of successors (16 MiB by default), at least 1.

    Parameters
    ----------
    n_inputs : int
        Inputs per state (``k``).
    itemsize : int
        Bytes per successor (4 for int32, 8 for int64).
    block_bytes : int
        Target bytes of one block of ``successors``.

    Returns
    -------
    int
        The number of states per block.

    Raises
    ------
    InputError
        An argument that is not a positive integer (naming it).

    References
    ----------
    Not from the paper: a sizing rule of the toolkit's chunked store (one Zarr chunk and one Dask task per block
    of states, about 16 MiB of successors each).
    """
    k = integer("n_inputs", n_inputs, low=1)
    itemsize = integer("itemsize", itemsize, low=1)
    block_bytes = integer("block_bytes", block_bytes, low=1)
    return max(1, block_bytes // (k * itemsize))


def create_store(path, grid, inputs, meta, *, chunk_states, index_dtype, boxes_codes_dtype=None, overwrite=False):
    """Create an empty model store (the driver's first step of a chunked build or of :func:`to_zarr`).

    Parameters
    ----------
    path : str or path-like
        The store (a directory; Zarr v3 group).
    grid : Grid
        ``[D]_eta``.
    inputs : (k, m) float array
        ``U_q``.
    meta : mapping
        The model's metadata (the keys of :meth:`SymbolicModel.save` other than the grid's); ``complete`` is False
        until :func:`finish_store`.
    chunk_states : int
        States per block.
    index_dtype : numpy dtype
        int32 or int64 (the grid's ``index_dtype``).
    boxes_codes_dtype : numpy dtype, optional
        For ``successors="all"`` stored as boxes: the dtype of ``codes`` (uint8/16/32).
    overwrite : bool
        Replace an existing store (otherwise an existing path is refused).

    Returns
    -------
    str
        The path.

    Raises
    ------
    StoreError
        The path exists and ``overwrite`` is False, or the store cannot be created there (an ``OSError``: a
        directory that is not writable, a file in the way).
    InputError
        ``chunk_states`` is not a positive integer.
    ImportError
        Zarr is not installed (the ``distributed`` extra).

    References
    ----------
    Not from the paper: the toolkit's store layout (module docstring) on Zarr v3 (zarr-python >= 3,
    https://zarr.readthedocs.io); the arrays are those of :class:`~stochabs_nb.abstraction.model.SymbolicModel`.
    """
    zarr = _zarr()
    path = os.fspath(path)
    if os.path.exists(path) and not overwrite:
        raise StoreError(f"{path!r} exists; pass overwrite=True to replace it or choose another path.")
    N, k = int(grid.n_states), int(inputs.shape[0])
    cs = integer("chunk_states", chunk_states, low=1)
    nch = -(-N // cs)
    try:
        g = zarr.open_group(path, mode="w")
        boxes, kind = _grid_meta(grid)
        g.create_array("domain_boxes", data=boxes)
        g.create_array("inputs", data=np.asarray(inputs, dtype=np.float64))
        g.create_array("successors", shape=(N, k), chunks=(cs, k), dtype=np.dtype(index_dtype), fill_value=-1)
        if boxes_codes_dtype is not None:
            g.create_array("codes", shape=(N, k), chunks=(cs, k), dtype=np.dtype(boxes_codes_dtype), fill_value=0)
        g.create_array("chunk_digest", shape=(nch,), chunks=(1,), dtype=np.uint64, fill_value=0)
        attrs = {k_: meta[k_] for k_ in _META_KEYS if k_ in meta}
        attrs.update(
            format=STORE_FORMAT,
            store_version=STORE_VERSION,
            layout_version=LAYOUT_VERSION,
            toolkit_version=__version__,
            grid_fingerprint=grid.fingerprint(),
            domain_kind=kind,
            chunk_states=cs,
            n_chunks=nch,
            n_states=N,
            n_inputs=k,
            boxes=boxes_codes_dtype is not None,
            csr=False,
            complete=False,
            store_id=uuid.uuid4().hex,
        )
        g.update_attributes(attrs)
    except OSError as exc:  # a read-only directory, a file in the way, a full disk
        raise StoreError(
            f"{path!r}: cannot create the store ({type(exc).__name__}: {exc}); choose a writable directory (for a "
            "cluster, one every worker can reach)."
        ) from exc
    return path


def write_block(path, i, successors, codes=None):
    """Write block ``i`` of a store (its rows ``i * chunk_states ...``), then its completion marker.

    Called on the workers of a distributed build: each block is one Zarr chunk, written by exactly one task, so
    concurrent writers never share a chunk.  The marker is written after the data; a writer that dies in between
    leaves no marker and the store is refused on open.

    Parameters
    ----------
    path : str
        The store.
    i : int
        The block.
    successors : (rows, k) int array
        Its successors.
    codes : (rows, k) uint array, optional
        Its box codes (``successors="all"`` stored as boxes).

    Returns
    -------
    int
        The block's marker (digest).

    Raises
    ------
    StoreError
        A block of the wrong shape.
    ImportError
        Zarr is not installed (the ``distributed`` extra).

    References
    ----------
    Not from the paper: the toolkit's completion markers (SHA-256 of the block, written after its data) on
    Zarr v3 (zarr-python >= 3, https://zarr.readthedocs.io); one writer per chunk, as Dask schedules the tasks.
    """
    zarr = _zarr()
    g = zarr.open_group(os.fspath(path), mode="r+")
    cs, N = int(g.attrs["chunk_states"]), int(g.attrs["n_states"])
    a, b = i * cs, min(N, (i + 1) * cs)
    arr = g["successors"]
    successors = np.ascontiguousarray(successors, dtype=arr.dtype)
    if successors.shape != (b - a, arr.shape[1]):
        raise StoreError(f"block {i} of {path!r} has shape {successors.shape}, expected {(b - a, arr.shape[1])}.")
    parts = [successors]
    arr[a:b] = successors
    if codes is not None:
        carr = g["codes"]
        codes = np.ascontiguousarray(codes, dtype=carr.dtype)
        carr[a:b] = codes
        parts.append(codes)
    d = _digest(*parts)
    g["chunk_digest"][i : i + 1] = np.array([d], np.uint64)
    return d


def finish_store(path, **meta):
    """Mark a store complete after every block has its marker, with the build's final metadata.

    Parameters
    ----------
    path : str
        The store.
    **meta
        Metadata to record (``max_integration_error``, ``build_time_s``, ``memory_bytes``, ...).

    Returns
    -------
    str
        The path.

    Raises
    ------
    StoreError
        Some block has no marker (the build did not finish).
    ImportError
        Zarr is not installed (the ``distributed`` extra).

    References
    ----------
    Not from the paper: the toolkit's store layout and its content digest (SHA-256 of the metadata and small
    arrays) on Zarr v3 (zarr-python >= 3, https://zarr.readthedocs.io).
    """
    zarr = _zarr()
    g = zarr.open_group(os.fspath(path), mode="r+")
    miss = _missing_blocks(g)
    if miss.size:
        raise StoreError(
            f"{path!r}: {miss.size} of {int(g.attrs['n_chunks'])} blocks have no completion marker "
            f"(first: block {int(miss[0])}); the build did not finish: run it again."
        )
    attrs = dict(meta)
    attrs["complete"] = True
    # the content digest over the final attributes (as JSON gives them back) and the small arrays, in one update
    final = json.loads(json.dumps({**dict(g.attrs), **attrs}, default=str))
    small = {n: np.asarray(g[n][:]) for n in _chk.DIGEST_ARRAYS if n in g}
    attrs[_chk.DIGEST_KEY] = _chk.content_digest(final, small)
    g.update_attributes(attrs)
    return os.fspath(path)


def to_zarr(model, path, chunk_states=None, *, overwrite=False) -> "ChunkedModel":
    """Write an in-memory model to a Zarr store chunked by blocks of states (one call; :func:`open_zarr` reads it).

    Parameters
    ----------
    model : SymbolicModel or ChunkedModel
        The model (a :class:`~stochabs_nb.abstraction.chunked_model.ChunkedModel` is read block by block).
    path : str or path-like
        The store (a directory).
    chunk_states : int, optional
        States per block (default :func:`default_chunk_states`: about 16 MiB of successors).
    overwrite : bool
        Replace an existing store.

    Returns
    -------
    ChunkedModel
        The model of the new store.

    Raises
    ------
    StoreError
        The path exists and ``overwrite`` is False.
    InputError
        A ``chunk_states`` that is not a positive integer, an ``overwrite`` that is not a boolean, or a ``model``
        without ``grid`` / ``inputs``.
    MemoryBudgetError
        A ``ChunkedModel`` with ``successors="all"`` whose box codes or CSR do not fit this process (they are
        read whole).
    ImportError
        Zarr is not installed (the ``distributed`` extra).

    References
    ----------
    Not from the paper: a storage format of the toolkit (Zarr v3 (zarr-python >= 3, https://zarr.readthedocs.io)) for
    the symbolic model of Equation (5.1) (``T2``); the model written is the given one, unchanged.
    """
    overwrite = boolean("overwrite", overwrite)
    if getattr(model, "grid", None) is None or getattr(model, "inputs", None) is None:
        raise InputError(f"model must be a SymbolicModel or ChunkedModel, got {type(model).__name__}.")
    N, k = int(model.n_states), int(model.n_inputs)
    chunked = isinstance(model, ChunkedModel)
    succ_dtype = model.successors_dtype if chunked else np.asarray(model.successors).dtype
    cs = default_chunk_states(k, succ_dtype.itemsize) if chunk_states is None else chunk_states
    cs = integer("chunk_states", cs, low=1)
    mode = model.successors_mode
    bx = getattr(model, "boxes", None) if mode == "all" else None
    meta = {
        "system_fingerprint": model.system_fingerprint,
        "eta": float(model.eta),
        "tau": float(model.tau),
        "mu": None if model.mu is None else float(model.mu),
        "successors_mode": mode,
        "max_integration_error": float(model.max_integration_error),
        "integration_error_rigorous": bool(model.integration_error_rigorous),
        "build_time_s": float(model.build_time_s),
        "memory_bytes": int(model.memory_bytes),
    }
    path = create_store(
        path,
        model.grid,
        np.asarray(model.inputs),
        meta,
        chunk_states=cs,
        index_dtype=succ_dtype,
        boxes_codes_dtype=None if bx is None else bx.codes.dtype,
        overwrite=overwrite,
    )
    zarr = _zarr()
    g = zarr.open_group(path, mode="r+")
    nch = -(-N // cs)
    csr = mode == "all" and getattr(model, "has_csr", True) and getattr(model, "post_indptr", None) is not None
    if bx is not None:
        for name in _BOX_TABLES:
            g.create_array(name, data=np.ascontiguousarray(getattr(bx, name)))
    if csr:
        indptr = np.ascontiguousarray(model.post_indptr, dtype=np.int64)
        indices = np.ascontiguousarray(model.post_indices)
        g.create_array("post_indptr", data=indptr, chunks=(cs * k + 1,))
        g.create_array("post_indices", data=indices, chunks=(max(1, min(indices.size, 1 << 22)),))
        g.update_attributes({"csr": True})
    dig = g["chunk_digest"]
    for i in range(nch):
        a, b = i * cs, min(N, (i + 1) * cs)
        s = np.ascontiguousarray(model.successors[a:b] if not chunked else _rows(model, "successors", a, b))
        g["successors"][a:b] = s
        parts = [s]
        if bx is not None:
            c = np.ascontiguousarray(bx.codes[a:b])
            g["codes"][a:b] = c
            parts.append(c)
        if csr:
            ip = indptr[a * k : b * k + 1]
            parts += [ip, indices[ip[0] : ip[-1]]]
        dig[i : i + 1] = np.array([_digest(*parts)], np.uint64)
    finish_store(path)
    return open_zarr(path, verify=False)


def _rows(model, name, a, b):
    """Rows ``a .. b`` of a chunked model's array, block by block (never the whole array)."""
    out = []
    for i in range(a // model.chunk_states, -(-b // model.chunk_states)):
        a0, _ = model.block_range(i)
        blk = model.chunk(i)[name]
        out.append(blk[max(0, a - a0) : b - a0])
    return np.concatenate(out)


def open_zarr(path, system=None, *, verify=True, allow_version_mismatch=False) -> "ChunkedModel":
    """Open a model store written by :func:`to_zarr` or a distributed build.

    Parameters
    ----------
    path : str or path-like
        The store.
    system : LinearSystem or NonlinearSystem, optional
        When given, the store's system fingerprint must equal ``system.fingerprint()``.
    verify : bool
        Read every block once and check it against its marker and its content (one pass, one block in memory at a
        time).  Without it only the markers' presence is checked here; each block is still verified when read.  The
        metadata, domain, inputs and box tables are checked on every open (module docstring).
    allow_version_mismatch : bool
        Accept a store written by another toolkit version.

    Returns
    -------
    ChunkedModel
        The model; its arrays stay in the store until used.

    Raises
    ------
    StoreError
        Not a model store, an incomplete store (a block without its marker: a build that died or is still
        running), a block that does not match its marker, metadata or small arrays that do not match
        ``content_sha256``, content that fails the checks of :meth:`SymbolicModel.load` (whatever the digests say),
        another toolkit version (unless ``allow_version_mismatch``), or another system.
    InputError
        ``verify`` is not a boolean.
    ImportError
        Zarr is not installed (the ``distributed`` extra).

    References
    ----------
    Not from the paper: the toolkit's store layout and its checks (module docstring,
    :mod:`stochabs_nb.abstraction._storecheck`) on Zarr v3 (zarr-python >= 3, https://zarr.readthedocs.io); the model
    read is the ``S_q(Sigma)`` of Equation (5.1) (``T2``) that was written.
    """
    zarr = _zarr()
    verify = boolean("verify", verify)
    path = os.fspath(path)

    def bad(msg):
        return StoreError(f"{path!r}: {msg}")

    try:
        g = zarr.open_group(path, mode="r")
    except Exception as exc:  # noqa: BLE001 - zarr raises several kinds for a missing or foreign path
        raise bad(f"is not a Zarr model store ({type(exc).__name__}: {exc}); write one with to_zarr().") from None
    at = dict(g.attrs)
    if at.get("format") != STORE_FORMAT:
        raise bad(f"is not a stochabs_nb model store (format {at.get('format')!r:.60}); write one with to_zarr().")
    if at.get("store_version") != STORE_VERSION:
        raise bad(f"has store version {at.get('store_version')!r:.40}, this toolkit reads {STORE_VERSION}.")
    ver = at.get("toolkit_version")
    if ver != __version__ and not allow_version_mismatch:
        raise bad(f"was written by stochabs_nb {ver!r:.40}, this is {__version__}; pass allow_version_mismatch=True.")
    if not at.get("complete", False):
        miss = _missing_blocks(g) if "chunk_digest" in g else np.array([0])
        raise bad(
            f"is incomplete ({miss.size} blocks without a completion marker): its build died or is still "
            "running; run the build again (the store is never read half-written)."
        )
    miss = _missing_blocks(g)
    if miss.size:
        raise bad(f"block {int(miss[0])} has no completion marker although the store is marked complete; damaged.")
    if system is not None and system.fingerprint() != at.get("system_fingerprint"):
        raise bad(
            f"abstracts a system with fingerprint {at.get('system_fingerprint')}, not the given system "
            f"({system.fingerprint()}); rebuild the model for this system."
        )
    mode = at.get("successors_mode")
    if mode not in SUCCESSOR_MODES:
        raise bad(f"has an invalid successors_mode {mode!r:.60}")

    def crafted(msg):
        return StoreError(f"{path!r}: {msg}; the store is damaged or was crafted (rebuild it with to_zarr()).")

    need = ["domain_boxes", "inputs", "successors", "chunk_digest"]
    if at.get("boxes"):
        need += ["codes", *_BOX_TABLES]
    if at.get("csr"):
        need += ["post_indptr", "post_indices"]
    lack = [n for n in need if n not in g]
    if lack:
        raise crafted(f"lacks the arrays {lack}")
    small = {n: np.asarray(g[n][:]) for n in _chk.DIGEST_ARRAYS if n in g}
    dig = at.get(_chk.DIGEST_KEY)
    if not isinstance(dig, str) or _chk.content_digest(at, small) != dig:
        raise bad(
            "its metadata and small arrays do not reproduce their SHA-256 (attribute "
            f"{_chk.DIGEST_KEY!r}): modified after finish_store, or written before the digest existed; rebuild it."
        )
    boxes_a = small["domain_boxes"]
    inputs = np.ascontiguousarray(small["inputs"])
    sarr = g["successors"]
    if len(sarr.shape) != 2:
        raise crafted(f"successors have shape {sarr.shape}, not (n_states, n_inputs)")
    eta, _ = _chk.check_meta(at, boxes_a, inputs, sarr.shape[0], crafted)
    try:
        bs = [Box(b[0], b[1]) for b in boxes_a]
        dom = bs[0] if at.get("domain_kind") == "Box" else BoxUnion(bs)
        grid = Grid(dom, eta)
    except (KeyError, TypeError, ValueError, ArithmeticError) as exc:
        raise bad(f"its domain and eta do not make a grid ({exc}); damaged") from None
    if grid.fingerprint() != at.get("grid_fingerprint"):
        raise bad("the stored grid does not reproduce its fingerprint; damaged")
    N, k = int(grid.n_states), int(inputs.shape[0])
    sarr = g["successors"]
    if sarr.shape != (N, k) or at.get("n_states") != N or at.get("n_inputs") != k:
        raise bad(f"successors have shape {sarr.shape}, the grid and inputs give ({N}, {k}); damaged")
    if np.dtype(sarr.dtype) not in (np.dtype(np.int32), np.dtype(np.int64)):
        raise bad(f"successors have dtype {sarr.dtype}, not int32 or int64; damaged")
    cs = int(at["chunk_states"])
    if sarr.chunks != (cs, k) or int(at["n_chunks"]) != -(-N // cs):
        raise bad(f"successors are chunked {sarr.chunks}, the attributes say ({cs}, {k}); damaged")
    if mode == "all" and not (at.get("boxes") or at.get("csr")):
        raise bad("has successors_mode 'all' but neither box codes nor the CSR relation")
    if at.get("boxes"):
        carr = g["codes"]
        if tuple(carr.shape) != (N, k) or carr.chunks != (cs, k):
            raise crafted(f"codes have shape {carr.shape}, chunks {carr.chunks}, expected ({N}, {k}), ({cs}, {k})")
        tabs = {n: np.ascontiguousarray(small[n]) for n in _BOX_TABLES}
        _chk.check_box_tables(tabs, carr.dtype, grid, N, k, crafted)
    if at.get("csr"):
        _chk.check_csr_arrays(g["post_indptr"], g["post_indices"], N, k, crafted)
    grid_inputs = inputs
    inputs.setflags(write=False)
    model = ChunkedModel(path, grid, grid_inputs, at)
    if at.get("boxes"):
        model._cache["tables"] = tabs
    if verify:
        for i in range(model.n_chunks):
            model.chunk(i)
    return model
