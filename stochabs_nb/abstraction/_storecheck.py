"""Content checks of a Zarr model store (:mod:`stochabs_nb.abstraction.chunked`): a store read from disk is untrusted.

The checks are those of :meth:`SymbolicModel.load` (``_model_from`` / ``_boxes_from`` of
:mod:`stochabs_nb.abstraction.model`), split in two because a store is never read whole:

* :func:`check_meta` and :func:`check_box_tables` run on every open (the metadata, ``domain_boxes``, ``eta`` and the
  lattice extent in exact integers, ``inputs``, the small box tables ``shapes`` / ``outside_*``);
* :func:`check_block` runs on every block before any kernel touches it (successors and codes in range, the CSR
  ``indptr`` non-decreasing within ``indices``, every row non-empty and holding the block's nearest successor, every
  outside pair of the block a pair whose successor is ``-1``).

Beyond the in-memory load, every box of an outside pair must meet the outside of ``[D]_eta`` (its nearest point is
the sink, so its row holds ``-1``): the side-table analogue of "the nearest successor is among its row".

:func:`content_digest` is the SHA-256 of the metadata and the small arrays written by ``finish_store``: like every
unkeyed digest it catches accidents, not an attacker (who recomputes it); the content checks are the boundary.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

from stochabs_nb.abstraction._store import _hash_array
from stochabs_nb.abstraction.model import (
    _CHUNK_PAIRS,
    _check_box_shapes,
    _check_domain_boxes,
    _check_inputs,
    _check_lattice_map,
    _check_side_tables,
    _int_dtype,
    _lattice_extent,
    _meta_number,
    _refuse_thin,
    _thin_shapes,
)

#: the store attribute holding :func:`content_digest`
DIGEST_KEY = "content_sha256"
#: the small arrays the digest covers (those present)
DIGEST_ARRAYS = ("domain_boxes", "inputs", "shapes", "outside_pairs", "outside_lo", "outside_hi")


def content_digest(attrs, arrays) -> str:
    """SHA-256 (hex) of the attributes (JSON, sorted keys, the digest itself left out) and of the small arrays."""
    h = hashlib.sha256()
    at = {k: v for k, v in dict(attrs).items() if k != DIGEST_KEY}
    h.update(json.dumps(at, sort_keys=True, default=str).encode())
    for name in DIGEST_ARRAYS:
        if name in arrays:
            h.update(name.encode())
            _hash_array(h, arrays[name])
    return h.hexdigest()


def check_meta(at, boxes_a, inputs, n_states_stored, bad):
    """Check the metadata, ``domain_boxes``, ``eta`` (lattice extent) and ``inputs``; returns ``(eta, kind)``."""

    def num(key, positive=False, nonnegative=False, finite=True, optional=False):
        return _meta_number(at.get(key), f"attribute {key}", bad, positive, nonnegative, finite, optional)

    for key in ("system_fingerprint", "grid_fingerprint", "domain_kind", "store_id"):
        if not isinstance(at.get(key), str):
            raise bad(f"attribute {key} is {at.get(key)!r:.80}, not a string")
    eta = num("eta", positive=True)
    num("tau", positive=True)
    num("mu", nonnegative=True, optional=True)
    num("max_integration_error", nonnegative=True, finite=False)
    num("build_time_s", nonnegative=True)
    mb = num("memory_bytes", nonnegative=True)
    if mb != int(mb):
        raise bad(f"attribute memory_bytes = {mb} is not a whole number")
    for key in ("integration_error_rigorous", "boxes", "csr", "complete"):
        if not isinstance(at.get(key, False), bool):
            raise bad(f"attribute {key} is {at.get(key)!r:.80}, not true or false")
    for key in ("chunk_states", "n_chunks", "n_states", "n_inputs"):
        v = at.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise bad(f"attribute {key} is {v!r:.80}, not a positive integer")
    _check_domain_boxes(boxes_a, bad)
    kind = at["domain_kind"]
    if kind not in ("Box", "BoxUnion") or (kind == "Box" and boxes_a.shape[0] != 1):
        raise bad(f"domain_kind {kind!r:.40} is neither 'Box' (one box) nor 'BoxUnion' ({boxes_a.shape[0]} boxes)")
    _check_inputs(inputs, bad)
    shape, total, work = _lattice_extent(boxes_a, eta, bad)
    N = int(n_states_stored)
    if total < 1 or (kind == "Box" and total != N) or N > total:
        raise bad(f"successors have {N} rows, but domain_boxes and eta give a lattice of {total} points")
    if kind == "BoxUnion":
        _check_lattice_map(boxes_a, total, work, f"the lattice map of the grid ({total} cells)", bad)
    return eta, kind


def check_box_tables(tabs, codes_dtype, grid, N, k, bad):
    """Check ``shapes`` and ``outside_*`` (as ``_boxes_from``) and that every outside box meets the outside."""
    n = grid.dim
    P = N * k
    shapes, op, olo, ohi = (tabs[x] for x in ("shapes", "outside_pairs", "outside_lo", "outside_hi"))
    if np.dtype(codes_dtype) not in (np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.uint32)):
        raise bad(f"codes have dtype {codes_dtype}, not uint8/uint16/uint32")
    bound = _check_box_shapes(shapes, n, "shapes", bad)
    olo, ohi = _check_side_tables(op, olo, ohi, grid, P, bound, "", bad)
    if op.shape[0]:
        tabs["outside_lo"], tabs["outside_hi"] = olo, ohi
    for arr in (shapes, op, olo, ohi):
        arr.setflags(write=False)


def check_block(i, a, b, k, N, out, tabs, bad):
    """Check block ``i`` (states ``a .. b - 1``) before a kernel touches it; ``out`` as ``ChunkedModel.chunk``."""
    s = out["successors"]
    if s.size:
        lo, hi = int(s.min()), int(s.max())
        if lo < -1 or hi >= N:
            e = int(np.argmax(((s < -1) | (s >= N)).reshape(-1)))
            raise bad(f"block {i}: successors[{a + e // k}, {e % k}] = {int(s.reshape(-1)[e])} is outside [-1, {N})")
    if "codes" in out:
        C = int(tabs["shapes"].shape[0])
        c = out["codes"].reshape(-1)
        badc = (s.reshape(-1) >= 0) & (c >= C)
        if badc.any():
            e = int(np.argmax(badc))
            raise bad(f"block {i}: codes[{a + e // k}, {e % k}] = {int(c[e])} is beyond the {C} shapes")
        op = tabs["outside_pairs"]
        i0, i1 = np.searchsorted(op, a * k), np.searchsorted(op, b * k)
        sel = op[i0:i1] - a * k
        badp = s.reshape(-1)[sel] != -1
        if badp.any():
            p = int(op[i0 + int(np.argmax(badp))])
            raise bad(
                f"block {i}: outside_pairs hold pair {p} (state {p // k}, input {p % k}) whose successor is a state"
            )
        sf = s.reshape(-1)
        thin = _thin_shapes(tabs["shapes"])
        if thin[c[sf >= 0]].any():
            _refuse_thin(a * k, k, sf, c, thin, tabs["shapes"], f"block {i}: codes", bad)
    if "post_indices" in out:
        ix = out["post_indices"]
        if ix.size and (int(ix.min()) < -1 or int(ix.max()) >= N):
            e = int(np.argmax((ix < -1) | (ix >= N)))
            raise bad(f"block {i}: post_indices[{e}] (relative to the block) = {int(ix[e])} is outside [-1, {N})")
        ip = out["post_indptr"]
        lens = np.diff(ip)
        flat = s.reshape(-1)
        # rows are non-empty (check_indptr); the nearest successor is one of the row's entries
        for p0 in range(0, flat.size, _CHUNK_PAIRS):
            p1 = min(flat.size, p0 + _CHUNK_PAIRS)
            r0, r1 = int(ip[p0]), int(ip[p1])
            hit = ix[r0:r1] == np.repeat(flat[p0:p1], lens[p0:p1])
            missing = ~np.logical_or.reduceat(hit, ip[p0:p1] - r0)
            if missing.any():
                p = a * k + p0 + int(np.argmax(missing))
                raise bad(
                    f"block {i}: successors[{p // k}, {p % k}] = {int(flat[p - a * k])} is not among the related "
                    "successors of its row in post_indices"
                )


def check_indptr(i, a, k, ip, n_indices, bad):
    """Check a block's raw ``post_indptr`` (as stored) before its indices are read: within ``[0, n_indices]``,
    non-decreasing, every row non-empty (block 0 starts at 0)."""
    if ip.dtype != np.int64:
        raise bad(f"block {i}: post_indptr has dtype {ip.dtype}, not int64")
    if (a == 0 and int(ip[0]) != 0) or int(ip[0]) < 0 or int(ip[-1]) > n_indices:
        e = 0 if (int(ip[0]) < 0 or (a == 0 and int(ip[0]) != 0)) else ip.size - 1
        raise bad(f"block {i}: post_indptr[{a * k + e}] = {int(ip[e])} is outside [0, {n_indices}] (len(post_indices))")
    lens = np.diff(ip)
    if lens.size and int(lens.min()) <= 0:
        e = int(np.argmax(lens <= 0))
        what = "decreases" if lens[e] < 0 else "leaves an empty row (every pair has a successor)"
        raise bad(
            f"block {i}: post_indptr[{a * k + e + 1}] = {int(ip[e + 1])} {what} after post_indptr[{a * k + e}] = "
            f"{int(ip[e])}"
        )


def check_csr_arrays(indptr_arr, indices_arr, N, k, bad):
    """Check the dtypes and shapes of the stored CSR arrays (their values are checked block by block)."""
    P = N * k
    if np.dtype(indptr_arr.dtype) != np.dtype(np.int64) or tuple(indptr_arr.shape) != (P + 1,):
        raise bad(f"post_indptr ({indptr_arr.dtype}, shape {indptr_arr.shape}) is not an int64 array of length {P + 1}")
    if not _int_dtype(np.empty(0, indices_arr.dtype)) or len(indices_arr.shape) != 1:
        raise bad(f"post_indices ({indices_arr.dtype}, shape {indices_arr.shape}) is not a 1-D int32/int64 array")
