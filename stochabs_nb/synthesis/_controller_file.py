"""The controller's file format and the checks of :meth:`~stochabs_nb.synthesis.controller.Controller.load`.

The labels as JSON, the model's identity (SHA-256 of its transitions; CRC32 in layout-1 files), the reader of
layout-1 files, and the content validation that keeps a crafted or damaged file from making a kernel index out of
bounds or the controller wrong (:func:`_checked_arrays`, :func:`_check_strategy`).  Private: re-exported by
:mod:`stochabs_nb.synthesis.controller`, where they were defined before.
"""

from __future__ import annotations

import hashlib
import json
import zlib

import numpy as np

from stochabs_nb._kernels import games_boxes as _KB
from stochabs_nb.synthesis._box_args import box_args
from stochabs_nb.io import parse_json
from stochabs_nb.sets.boxes import Box, BoxUnion, as_set


def _labels_json(labels) -> str:
    out = {}
    for k, v in labels.items():
        r = as_set(v)
        out[k] = {"boxes": [b.to_list() for b in r.boxes], "union": isinstance(r, BoxUnion)}
    return json.dumps(out)


def _labels_from_json(s: str, path: str = "<labels>") -> dict:
    d = parse_json(s, path, "labels")
    if not isinstance(d, dict):
        raise ValueError(f"labels are a JSON {type(d).__name__}, not an object")
    out = {}
    for k, v in d.items():
        if not isinstance(v, dict) or not isinstance(v.get("boxes"), list) or not isinstance(v.get("union"), bool):
            raise ValueError(f"label {k!r} is not {{'boxes': [...], 'union': bool}}")
        if not v["boxes"] or (not v["union"] and len(v["boxes"]) != 1):
            raise ValueError(f"label {k!r} has {len(v['boxes'])} boxes")
        boxes = []
        for b in v["boxes"]:
            if not isinstance(b, list) or not all(isinstance(c, list) and len(c) == 2 for c in b):
                raise ValueError(f"label {k!r} holds a box that is not a list of [lo, hi] pairs")
            boxes.append(Box([a for a, _ in b], [c for _, c in b]))
        out[k] = BoxUnion(boxes) if v["union"] else boxes[0]
    return out


def _model_checksum(model) -> str:
    """CRC32 of the transitions (the identity of the model in layout-1 controller files)."""
    succ = np.ascontiguousarray(np.asarray(model.successors))
    c = zlib.crc32(succ.view(np.uint8).reshape(-1))
    if getattr(model, "successors_mode", "nearest") == "all" and getattr(model, "post_indices", None) is not None:
        c = zlib.crc32(np.ascontiguousarray(model.post_indices).view(np.uint8).reshape(-1), c)
    return f"{c:08x}"


def _model_sha256(model) -> str:
    """SHA-256 of the transitions (dtype, shape and bytes of ``successors`` and, for ``"all"``, of the successor boxes
    when the model has them, else of ``post_indptr``/``post_indices``)."""
    h = hashlib.sha256()
    parts = [np.asarray(model.successors)]
    bx = getattr(model, "boxes", None)
    if getattr(model, "successors_mode", "nearest") == "all" and bx is not None:
        h.update(b"boxes")
        parts += [bx.codes, bx.shapes, bx.outside_pairs, bx.outside_lo, bx.outside_hi]
    elif getattr(model, "successors_mode", "nearest") == "all" and getattr(model, "post_indices", None) is not None:
        parts.append(np.asarray(model.post_indptr))
        parts.append(np.asarray(model.post_indices))
    for a in parts:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.view(np.uint8).reshape(-1).tobytes())
    return h.hexdigest()


_KIND = "Controller"
_LAYOUT_VERSION = 2
#: winning pairs checked at a time by the strategy check
_CHUNK_PAIRS = 2**18
_ARRAYS = ("letter_of_state", "aut_delta", "priority", "strategy", "winning", "losing_cause")
_META = (
    "layout_version",
    "spec",
    "aps",
    "semantics",
    "aut_init",
    "system_fingerprint",
    "grid_fingerprint",
    "n_inputs",
    "model_checksum",
    "labels",
    "info",
)


def _legacy_layout1(d: dict, path: str):
    """``(arrays, meta)`` of a file written before :mod:`stochabs_nb.io` (JSON ``meta`` entry, CRC32 model checksum)."""
    if "meta" not in d or "labels" not in d:
        raise ValueError(f"{path!r} is not a stochabs_nb Controller file.")
    meta = parse_json(str(d["meta"]), path)
    if not isinstance(meta, dict) or meta.get("format_version") != 1:
        raise ValueError(
            f"{path}: unsupported controller format "
            f"{meta.get('format_version') if isinstance(meta, dict) else meta!r}; re-save it with this "
            "version."
        )
    meta = dict(meta, layout_version=1, labels=str(d["labels"]))
    arrays = {k: d[k] for k in _ARRAYS if k in d}
    return arrays, meta


def _checked_arrays(
    arrays: dict, path: str, *, n_states: int, n_inputs: int, n_letters: int, aut_init: int, fail=None
) -> dict:
    """The controller's arrays with the synthesis dtypes, after checking shapes and index ranges against the model.

    What the kernels read with them: :meth:`Controller.abstract_run` (``abstract_run_kernel``), the feedback
    refinement (:func:`refine_feedback_tables`, read by ``feedback_step`` and the simulation kernels of
    ``_kernels/sde.py``) and the queries index ``aut_delta[q, letter_of_state[s]]`` for ``q`` in ``aut_init`` and
    the values ``>= 0`` of ``aut_delta``, ``s < n_states``; ``strategy[q * n_states + s]``; and
    ``inputs[strategy[...]]`` for the values ``>= 0`` of ``strategy``.  So: ``letter_of_state`` (n_states,) in
    ``[0, n_letters)``, ``aut_delta`` (n_aut, n_letters) in ``[-1, n_aut)``, ``strategy``, ``winning`` and
    ``losing_cause`` (n_aut, n_states) with ``strategy`` in ``[-1, n_inputs)``, ``aut_init`` in ``[0, n_aut)``.
    """

    if fail is None:

        def fail(msg):
            raise ValueError(f"{path}: {msg}; the file is damaged or was not written for this model.")

    out = {}
    for k, dt in (
        ("letter_of_state", np.int32),
        ("aut_delta", np.int32),
        ("priority", np.int32),
        ("strategy", np.int32),
        ("losing_cause", np.int8),
    ):
        a = np.asarray(arrays[k])
        if a.dtype.kind not in "iu":
            fail(f"{k} has dtype {a.dtype}, expected integers")
        info = np.iinfo(dt)
        if a.size and (int(a.min()) < info.min or int(a.max()) > info.max):
            fail(f"{k} overflows {np.dtype(dt).name}")
        out[k] = np.ascontiguousarray(a, dtype=dt)
    w = np.asarray(arrays["winning"])
    if w.dtype != np.bool_:
        fail(f"winning has dtype {w.dtype}, expected bool")
    out["winning"] = np.ascontiguousarray(w)
    delta = out["aut_delta"]
    if delta.ndim != 2 or delta.shape[0] < 1 or delta.shape[1] != n_letters:
        fail(f"aut_delta has shape {delta.shape}, expected (n_aut, {n_letters})")
    n_aut = delta.shape[0]
    shapes = {
        "letter_of_state": (n_states,),
        "priority": (n_aut,),
        "strategy": (n_aut, n_states),
        "winning": (n_aut, n_states),
        "losing_cause": (n_aut, n_states),
    }
    for k, shp in shapes.items():
        if out[k].shape != shp:
            fail(f"{k} has shape {out[k].shape}, expected {shp}")
    ranges = {
        "letter_of_state": (0, n_letters - 1),
        "aut_delta": (-1, n_aut - 1),
        "strategy": (-1, n_inputs - 1),
        "losing_cause": (-1, 2),
        "priority": (0, np.iinfo(np.int32).max),
    }
    for k, (lo, hi) in ranges.items():
        a = out[k]
        if a.size and (int(a.min()) < lo or int(a.max()) > hi):
            fail(f"{k} holds values in [{int(a.min())}, {int(a.max())}], outside [{lo}, {hi}]")
    if not 0 <= aut_init < n_aut:
        fail(f"aut_init = {aut_init} is not an automaton state (0..{n_aut - 1})")
    return out


def _check_strategy(arrays: dict, model, semantics: str, fail) -> None:
    """The strategy is defined exactly on the winning pairs and keeps every run inside them.

    A tampered ``strategy`` with values in range, or a ``winning`` mask that does not match it, would not make a
    kernel read out of bounds but would make the controller wrong (an abstract run that leaves the winning region,
    a feedback input that violates the specification).  Checked: ``strategy >= 0`` exactly where ``winning``,
    ``losing_cause == 0`` exactly there too, and for every winning pair ``(q, s)`` with ``u = strategy[q, s]``,
    every successor ``s'`` of ``(s, u)`` (the nearest one in the deterministic semantics, every related one in
    the game semantics; never the sink) has ``q' = aut_delta[q, letter_of_state[s']] >= 0`` and ``(q', s')``
    winning.  Also ``successors`` as the abstract run reads it.
    """
    strat, win, delta, letter = arrays["strategy"], arrays["winning"], arrays["aut_delta"], arrays["letter_of_state"]
    if not np.array_equal(strat >= 0, win):
        fail("strategy is not defined (>= 0) exactly on the winning pairs")
    if not np.array_equal(arrays["losing_cause"] == 0, win):
        fail("losing_cause is not 0 exactly on the winning pairs")
    N, M = strat.shape[1], int(model.n_inputs)
    succ = np.asarray(model.successors).reshape(-1)
    if succ.shape != (N * M,) or succ.dtype.kind not in "iu" or (succ.size and int(succ.min()) < -1):
        fail("the model's successors do not fit its n_states x n_inputs")
    if succ.size and int(succ.max()) >= N:
        fail("the model's successors do not fit its n_states x n_inputs")
    boxes = getattr(model, "boxes", None) if semantics == "game" else None
    if boxes is not None:
        _check_strategy_boxes(arrays, model, boxes, fail)
        semantics = "deterministic"  # what is left to check: the nearest successors (below)
    if semantics == "game":
        indptr, indices = np.asarray(model.post_indptr), np.asarray(model.post_indices)
        if (
            indptr.shape != (N * M + 1,)
            or indices.ndim != 1
            or indptr.dtype.kind not in "iu"
            or indptr[0] != 0
            or np.any(np.diff(indptr) < 0)
            or int(indptr[-1]) != indices.size
            or (indices.size and (int(indices.min()) < -1 or int(indices.max()) >= N))
        ):
            fail("the model's post_indptr/post_indices do not fit its n_states x n_inputs")
    q_all, s_all = np.nonzero(win)
    for a in range(0, q_all.size, _CHUNK_PAIRS):  # in chunks: the temporaries stay small on large models
        q, s = q_all[a : a + _CHUNK_PAIRS], s_all[a : a + _CHUNK_PAIRS]
        p = s.astype(np.int64) * M + strat[q, s]
        if semantics == "game":
            lens = indptr[p + 1] - indptr[p]
            total = int(lens.sum())
            qq = np.repeat(q, lens)
            nxt = indices[np.repeat(indptr[p] - np.cumsum(lens) + lens, lens) + np.arange(total)]
            if np.any(nxt < 0):
                fail("the strategy picks an input that can leave the domain (a related successor is the sink)")
        elif boxes is not None:  # the rows are checked; the abstract run follows the nearest successor
            qq, nxt = q, succ[p]
            if np.any(nxt < 0):
                fail("the model's nearest successors leave the winning region under the strategy")
        else:
            qq, nxt = q, succ[p]
            if np.any(nxt < 0):
                fail("the strategy picks an input whose successor leaves the domain")
        q2 = delta[qq, letter[nxt]]
        if np.any(q2 < 0) or not np.all(win[np.maximum(q2, 0), nxt]):
            if boxes is not None:
                fail("the model's nearest successors leave the winning region under the strategy")
            fail("the strategy leads out of the winning region (it is not the strategy of this winning region)")
        if semantics == "game":  # the abstract run follows the nearest successor: one of the related ones
            nxt = succ[p]
            q2 = delta[q, letter[np.maximum(nxt, 0)]]
            if np.any(nxt < 0) or np.any(q2 < 0) or not np.all(win[np.maximum(q2, 0), nxt]):
                fail("the model's nearest successors leave the winning region under the strategy")


def _check_strategy_boxes(arrays: dict, model, boxes, fail) -> None:
    """The game-semantics part of :func:`_check_strategy` on the model's successor boxes (no explicit rows)."""
    from stochabs_nb.synthesis.games import _box_arrays

    strat, win = arrays["strategy"], arrays["winning"]
    N, M = strat.shape[1], int(model.n_inputs)
    try:
        b = _box_arrays(boxes, N, M)
    except ValueError as exc:
        fail(f"the model's successor boxes do not fit it ({exc})")
    succ = np.ascontiguousarray(np.asarray(boxes.successors)).reshape(-1)
    if succ.dtype not in (np.dtype(np.int32), np.dtype(np.int64)):
        succ = succ.astype(np.int64)
    code, v = _KB.box_check_strategy(
        np.ascontiguousarray(win).reshape(-1).view(np.uint8),
        np.ascontiguousarray(strat, dtype=np.int64).reshape(-1),
        succ,
        *box_args(b),
        np.ascontiguousarray(arrays["letter_of_state"], dtype=np.int64),
        np.ascontiguousarray(arrays["aut_delta"], dtype=np.int64),
    )
    if code == 1:
        fail("the strategy picks an input that can leave the domain (a related successor is the sink)")
    if code == 2:
        fail("the strategy leads out of the winning region (it is not the strategy of this winning region)")
