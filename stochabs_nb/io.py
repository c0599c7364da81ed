"""The one file format of stochabs_nb: an atomic, checksummed, validated ``.npz``.

Every saved object (a :class:`~stochabs_nb.abstraction.SymbolicModel`, a controller, ...) is written by
:func:`save_npz` and read by :func:`load_npz`.

Layout (format version 1)
-------------------------
A NumPy ``.npz`` archive (read with ``allow_pickle=False``) holding

* the object's arrays under their own names (no name starts with ``__``);
* ``__format__``: the string ``"stochabs_nb.npz"``; ``__format_version__``: int64 ``1``;
* ``__kind__``: the kind of object (``"SymbolicModel"``, ``"Controller"``, ...);
* ``__meta__``: the object's scalar metadata as one JSON string (keys sorted);
* ``__checksum__``: SHA-256 (hex) over a canonical serialisation of all the above: the format tag and version, the
  kind, the JSON text, then for every array in name order its name, dtype (``dtype.str``, byte order included),
  shape and C-order bytes (:func:`checksum`).

Writing goes to a temporary file in the target's directory, which is flushed, ``fsync``-ed and moved into place with
:func:`os.replace`: a reader sees the old file or the new one, never a partial one.  Reading raises a
:class:`ValueError` naming the file for every failure: missing, not a zip archive, truncated, not a stochabs_nb file,
another format version, a checksum mismatch, another kind, or missing entries.  What the entries mean (dtypes,
shapes, index ranges) is checked by the loader of each object.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zipfile
from typing import Any, Callable, Iterable, Mapping, Optional

import numpy as np

__all__ = ["FORMAT", "FORMAT_VERSION", "save_npz", "load_npz", "checksum"]

#: the value of the ``__format__`` entry of every file
FORMAT = "stochabs_nb.npz"
#: the version of the container layout described in the module docstring
FORMAT_VERSION = 1
_RESERVED = ("__format__", "__format_version__", "__kind__", "__meta__", "__checksum__")


def _meta_json(meta: Mapping[str, Any]) -> str:
    try:
        return json.dumps(dict(meta), sort_keys=True, allow_nan=True, separators=(",", ":"))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"meta must be a JSON-serialisable mapping with string keys: {exc}") from exc


def checksum(arrays: Mapping[str, np.ndarray], meta_json: str, kind: str) -> str:
    """SHA-256 (hex) of the canonical serialisation of a file's content.

    Parameters
    ----------
    arrays : mapping of str to ndarray
        The object's arrays (no reserved ``__`` entries).
    meta_json : str
        The metadata as stored: the JSON text of ``__meta__``.
    kind : str
        The kind of object.

    Returns
    -------
    str
        64 hexadecimal digits.
    """
    h = hashlib.sha256()
    for part in (FORMAT, str(FORMAT_VERSION), kind, meta_json):
        b = part.encode("utf-8")
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        for part in (name, a.dtype.str, repr(tuple(int(s) for s in a.shape))):
            b = part.encode("utf-8")
            h.update(len(b).to_bytes(8, "little"))
            h.update(b)
        data = a.tobytes()
        h.update(len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()


def save_npz(path, arrays: Mapping[str, Any], meta: Mapping[str, Any], kind: str, *, compress: bool = False) -> str:
    """Write ``arrays`` and ``meta`` to ``path`` atomically, with a SHA-256 checksum.

    Parameters
    ----------
    path : str or path-like
        Target file; a missing ``.npz`` suffix is appended.
    arrays : mapping of str to array-like
        The object's arrays (numeric, boolean or fixed-width string dtypes; no object arrays; names must not start
        with ``__``).
    meta : mapping of str to JSON-serialisable values
        Scalar metadata (str, int, float including NaN and infinities, bool, None, lists of these).
    kind : str
        The kind of object, checked by :func:`load_npz`.
    compress : bool
        Write a compressed archive (``np.savez_compressed``).

    Returns
    -------
    str
        The path written.

    Raises
    ------
    ValueError
        A reserved or non-string array name, an object array, or metadata JSON cannot hold.
    """
    path = os.fspath(path)
    if not path.endswith(".npz"):
        path += ".npz"
    if not isinstance(kind, str) or not kind:
        raise ValueError(f"kind must be a non-empty string, got {kind!r}.")
    arrs = {}
    for name, value in arrays.items():
        if not isinstance(name, str) or name.startswith("__"):
            raise ValueError(f"array names must be strings not starting with '__', got {name!r}.")
        a = np.asarray(value)
        if a.dtype.hasobject:
            raise ValueError(
                f"array {name!r} has dtype object; only plain numeric, boolean or string arrays are "
                "saved (files are read with allow_pickle=False)."
            )
        arrs[name] = a
    mj = _meta_json(meta)
    d = dict(arrs)
    d["__format__"] = np.array(FORMAT)
    d["__format_version__"] = np.array(FORMAT_VERSION, dtype=np.int64)
    d["__kind__"] = np.array(kind)
    d["__meta__"] = np.array(mj)
    d["__checksum__"] = np.array(checksum(arrs, mj, kind))
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".npz", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            (np.savez_compressed if compress else np.savez)(fh, **d)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    try:  # make the rename durable (best effort: not every platform opens directories)
        dfd = os.open(folder, os.O_RDONLY)
    except OSError:
        return path
    try:
        os.fsync(dfd)
    except OSError:
        pass
    finally:
        os.close(dfd)
    return path


def _read_entries(path: str) -> dict:
    if not os.path.exists(path):
        raise ValueError(f"{path!r} does not exist.")
    try:
        z = np.load(path, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001 - not a zip, truncated, a pickle, ...
        raise ValueError(f"{path!r} is not a readable .npz file: {exc}") from exc
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise ValueError(f"{path!r} is not a readable .npz file (a bare .npy array).")
    try:
        with z:
            return {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as exc:
        raise ValueError(f"{path!r} is truncated or damaged: {exc}") from exc


def _str_entry(d: dict, key: str, path: str) -> str:
    a = d[key]
    if a.shape != () or a.dtype.kind != "U":
        raise ValueError(f"{path!r}: the entry {key!r} is not a string; the file is damaged.")
    return str(a)


def load_npz(
    path,
    kind: str,
    *,
    required_arrays: Iterable[str] = (),
    required_meta: Iterable[str] = (),
    legacy: Optional[Callable[[dict, str], tuple]] = None,
) -> tuple:
    """Read a file written by :func:`save_npz`, verifying its checksum and kind.

    Parameters
    ----------
    path : str or path-like
        The file.
    kind : str
        The kind of object expected.
    required_arrays, required_meta : iterable of str
        Arrays and metadata keys the file must hold.
    legacy : callable, optional
        ``legacy(entries, path) -> (arrays, meta)`` for files without a ``__format__`` entry (written before this
        format): it gets every entry of the archive and either converts them (after its own checks) or raises
        :class:`ValueError`.  Without it such files are refused.

    Returns
    -------
    arrays : dict of str to ndarray
        The object's arrays.
    meta : dict
        Its metadata.

    Raises
    ------
    ValueError
        Naming the file: missing, not a readable ``.npz`` (not a zip, truncated), not a stochabs_nb file, another
        format version, a failed checksum, another kind, or a missing entry.
    """
    path = os.fspath(path)
    d = _read_entries(path)
    if "__format__" not in d:
        if legacy is not None:
            arrays, meta = legacy(d, path)
        else:
            raise ValueError(f"{path!r} is not a stochabs_nb .npz file (no '__format__' entry {FORMAT!r}).")
    else:
        if _str_entry(d, "__format__", path) != FORMAT:
            raise ValueError(f"{path!r} is not a stochabs_nb .npz file ('__format__' is not {FORMAT!r}).")
        missing = [k for k in _RESERVED if k not in d]
        if missing:
            raise ValueError(f"{path!r} lacks the entries {missing}; the file is damaged.")
        fv = d["__format_version__"]
        if fv.shape != () or fv.dtype.kind not in "iu" or int(fv) != FORMAT_VERSION:
            raise ValueError(
                f"{path!r} has format version {fv!r}; this toolkit reads version {FORMAT_VERSION}: "
                "re-save it with this version."
            )
        file_kind = _str_entry(d, "__kind__", path)
        mj = _str_entry(d, "__meta__", path)
        stored = _str_entry(d, "__checksum__", path)
        arrays = {k: v for k, v in d.items() if not k.startswith("__")}
        if checksum(arrays, mj, file_kind) != stored:
            raise ValueError(f"{path!r} failed its checksum: the file was modified or truncated after it was written.")
        if file_kind != kind:
            raise ValueError(f"{path!r} holds a {file_kind!r}, not a {kind!r}.")
        try:
            meta = json.loads(mj)
        except ValueError as exc:
            raise ValueError(f"{path!r}: its metadata is not valid JSON ({exc}); the file is damaged.") from exc
        if not isinstance(meta, dict):
            raise ValueError(f"{path!r}: its metadata is not a JSON object; the file is damaged.")
    miss_a = [k for k in required_arrays if k not in arrays]
    miss_m = [k for k in required_meta if k not in meta]
    if miss_a or miss_m:
        raise ValueError(f"{path!r} lacks the entries {miss_a + miss_m} of a {kind!r}; the file is damaged.")
    return arrays, meta
