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
:func:`os.replace`: a reader sees the old file or the new one, never a partial one; a write that fails names the
target, not the temporary file.  Reading raises a :class:`ValueError` naming the file for every failure: a path that
is not a str/os.PathLike, missing, a directory, unreadable, a bare ``.npy``, not a zip archive, truncated or damaged
(BadZipFile, EOFError, zlib.error, a CRC mismatch, ...), an entry holding pickled objects (read from the entry's
header and refused: nothing is ever unpickled), arrays larger than the memory budget (from the headers, before any
data is read), not a stochabs_nb file, another format version, a checksum mismatch, another kind, metadata that is
not a JSON object, or missing entries.

The checksum is not a security boundary: the SHA-256 is unkeyed, so anyone who edits a file can recompute it.  It
detects accidents (truncation, bit rot, edits by hand).  What protects the kernels from crafted files is the content
validation each object's loader runs on every load (dtypes, shapes, index ranges, consistency between the arrays and
with the objects they are loaded against): :meth:`stochabs_nb.abstraction.SymbolicModel.load`,
:meth:`stochabs_nb.synthesis.Controller.load`.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
import zipfile
from typing import Any, Callable, Iterable, Mapping, Optional

import numpy as np

from stochabs_nb.core import memory as _memory

__all__ = ["FORMAT", "FORMAT_VERSION", "save_npz", "load_npz", "checksum", "as_path", "parse_json"]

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

    Raises
    ------
    AttributeError, TypeError
        When ``meta_json`` or ``kind`` is not a string, or an array cannot be made contiguous.

    References
    ----------
    Not from the paper: NumPy's ``.npz`` container with a SHA-256 checksum of the canonical content and JSON metadata; a
    file read from disk is untrusted, so every entry is checked before use (docs/architecture.md).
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
        A path that is not a str/os.PathLike, a reserved or non-string array name, an object array, or metadata
        JSON cannot hold; a target that cannot be written (a directory, a missing folder, no permission, disk
        full: an error that is also an OSError), named by the target path, not by the hidden temporary file.

    References
    ----------
    Not from the paper: NumPy's ``.npz`` container with a SHA-256 checksum of the canonical content and JSON metadata; a
    file read from disk is untrusted, so every entry is checked before use (docs/architecture.md).
    """
    path = as_path(path)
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
    if os.path.isdir(path):
        raise _SaveError(
            f"cannot write {path!r}: it is a directory; choose a file name (e.g. {path + '/model.npz'!r})."
        )
    if not os.path.isdir(folder):
        raise _SaveError(f"cannot write {path!r}: the directory {folder!r} does not exist; create it first.")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".npz", dir=folder)
    except OSError as exc:
        raise _SaveError(
            f"cannot write {path!r}: no file can be created in {folder!r} ({exc.strerror or exc}); check its "
            "permissions and free space, or choose another path."
        ) from exc
    try:
        with os.fdopen(fd, "wb") as fh:
            (np.savez_compressed if compress else np.savez)(fh, **d)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError) and not isinstance(exc, _SaveError):
            raise _SaveError(
                f"cannot write {path!r} ({exc.strerror or exc}); check the free space and permissions of "
                f"{folder!r}, or choose another path. The previous file, if any, is unchanged."
            ) from exc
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


class _FileError(ValueError):
    """A file that cannot be read as a stochabs_nb ``.npz`` (a ValueError naming the file)."""


class _SaveError(OSError, ValueError):
    """A file that cannot be written; names the target (not the hidden temporary file).  An OSError and a
    ValueError, so that both ``except OSError`` and the promise "bad input is a ValueError" hold."""


#: most entries a file may hold (an object has a handful; more is a crafted archive)
_MAX_ENTRIES = 64
#: the magic bytes of a bare ``.npy`` file and of a zip archive
_NPY_MAGIC = b"\x93NUMPY"
_ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")


def as_path(path, what: str = "path") -> str:
    """The file name ``path`` as a ``str``, or a ValueError saying what to pass.

    Parameters
    ----------
    path : str or os.PathLike
        A file name (bytes, None, numbers, open files and other objects are refused).
    what : str
        The parameter's name, for the message.

    Returns
    -------
    str
        ``os.fspath(path)``.

    Raises
    ------
    ValueError
        ``path`` is not a non-empty ``str`` / ``os.PathLike`` naming a file.

    References
    ----------
    Not from the paper: NumPy's ``.npz`` container with a SHA-256 checksum of the canonical content and JSON metadata; a
    file read from disk is untrusted, so every entry is checked before use (docs/architecture.md).
    """
    if isinstance(path, str):
        p = path
    elif isinstance(path, os.PathLike):
        try:
            p = os.fspath(path)
        except Exception as exc:  # noqa: BLE001 - a foreign __fspath__
            raise ValueError(f"{what}: os.fspath({path!r:.80}) failed ({exc}); pass a file name as a str.") from exc
        if not isinstance(p, str):
            raise ValueError(f"{what} must name a file as a str, got the bytes path {p!r:.80}; decode it first.")
    else:
        raise ValueError(
            f"{what} must be a file name (str or os.PathLike), got {type(path).__name__} {path!r:.80}; "
            "pass e.g. 'model.npz'."
        )
    if not p or "\0" in p:
        raise ValueError(f"{what} {p!r:.80} is not a file name (empty, or holds a NUL character).")
    return p


#: deepest nesting of a JSON text read from a file (ours nest 2 levels), and its longest length
MAX_JSON_DEPTH = 64
_MAX_JSON_CHARS = 2**26


def _json_depth(text: str) -> int:
    """Deepest nesting of ``[``/``{`` outside string literals, in linear time and without recursion.

    A quote opens or closes a string unless an odd number of backslashes precedes it.  Where the text is not JSON
    (a backslash outside a string) the count may differ from the decoder's, but only after the point where the
    decoder stops.
    """
    a = np.frombuffer(text.encode("utf-8", "surrogatepass"), dtype=np.uint8)
    if a.size == 0:
        return 0
    idx = np.arange(a.size)
    last_other = np.maximum.accumulate(np.where(a == 92, -1, idx))
    run = idx - last_other  # backslashes ending at each position
    before = np.concatenate(([0], run[:-1]))
    inside = np.cumsum((a == 34) & (before % 2 == 0)) % 2 == 1
    step = (((a == 91) | (a == 123)) & ~inside).astype(np.int64) - (((a == 93) | (a == 125)) & ~inside)
    return int(np.cumsum(step).max())


def parse_json(text, path: str, what: str = "metadata", max_depth: int = MAX_JSON_DEPTH):
    """``json.loads(text)`` for text read from the file ``path``, or a ValueError naming the file.

    The nesting depth is measured first, without recursion: the JSON decoder recurses once per level, and with a
    raised recursion limit (``sys.setrecursionlimit``) a text nested 10**5 deep overflows the C stack and kills the
    interpreter instead of raising RecursionError.

    Parameters
    ----------
    text : str
        The JSON text.
    path : str
        The file it comes from (for the message).
    what : str
        What the text is (for the message).
    max_depth : int
        Deepest nesting of arrays and objects accepted.

    Returns
    -------
    object
        The decoded value.

    Raises
    ------
    ValueError
        Not a string, nested deeper than ``max_depth``, or not valid JSON.

    References
    ----------
    Not from the paper: NumPy's ``.npz`` container with a SHA-256 checksum of the canonical content and JSON metadata; a
    file read from disk is untrusted, so every entry is checked before use (docs/architecture.md).
    """
    if not isinstance(text, str):
        raise ValueError(f"{path!r}: its {what} is {type(text).__name__}, not JSON text; the file is damaged.")
    if len(text) > _MAX_JSON_CHARS:
        raise ValueError(f"{path!r}: its {what} is {len(text)} characters long (at most {_MAX_JSON_CHARS}).")
    depth = _json_depth(text)
    if depth > max_depth:
        raise ValueError(
            f"{path!r}: its {what} nests {depth} levels deep (at most {max_depth}); the file is damaged or crafted."
        )
    try:
        return json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise ValueError(f"{path!r}: its {what} is not valid JSON ({exc}); the file is damaged.") from exc


def _npy_header(fh, path: str, name: str):
    """``(shape, fortran_order, dtype, header_bytes)`` of one ``.npy`` member, without reading its data."""
    fmt = np.lib.format
    version = fmt.read_magic(fh)
    if version == (1, 0):
        shape, fortran, dtype = fmt.read_array_header_1_0(fh)
    elif version == (2, 0):
        shape, fortran, dtype = fmt.read_array_header_2_0(fh)
    else:
        raise _FileError(
            f"{path!r}: the entry {name!r} has .npy version {version}, not 1.0 or 2.0; the file is damaged."
        )
    if dtype.hasobject:
        raise _FileError(
            f"{path!r}: the entry {name!r} holds Python objects (dtype {dtype}); such entries are pickles and are "
            "never loaded (allow_pickle=False). Re-save the object with this toolkit."
        )
    return tuple(int(s) for s in shape), bool(fortran), dtype, fh.tell()


def _read_entries(path: str, max_bytes: Optional[int] = None) -> dict:
    """Every entry of the archive at ``path``, after checking sizes and types from the headers alone."""
    if not os.path.exists(path):
        raise _FileError(f"{path!r} does not exist; check the name (or save the object there first).")
    if os.path.isdir(path):
        raise _FileError(f"{path!r} is a directory, not a .npz file; pass the path of a file saved by this toolkit.")
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
    except OSError as exc:
        raise _FileError(f"{path!r} cannot be read ({exc.strerror or exc}); check its permissions.") from exc
    if head.startswith(_NPY_MAGIC):
        raise _FileError(
            f"{path!r} is a bare .npy array, not a .npz archive of stochabs_nb; load the .npz file that save() wrote."
        )
    if not head.startswith(_ZIP_MAGIC):
        raise _FileError(
            f"{path!r} is not a .npz (zip) archive (it starts with {head[:8]!r}); pass a file saved by this toolkit."
        )
    limit = _memory.budget(None, fraction=0.8) if max_bytes is None else int(max_bytes)
    out = {}
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
            if len(infos) > _MAX_ENTRIES:
                raise _FileError(
                    f"{path!r} holds {len(infos)} entries (at most {_MAX_ENTRIES}); it was not written by this toolkit."
                )
            plan, total = [], 0
            for info in infos:
                name = info.filename
                if not name.endswith(".npy") or name[:-4] in out or any(n == name[:-4] for n, _, _ in plan):
                    raise _FileError(f"{path!r}: unexpected or repeated entry {name!r}; the file is damaged.")
                with zf.open(info) as fh:
                    shape, _fortran, dtype, hdr = _npy_header(fh, path, name)
                nbytes = math.prod(shape) * dtype.itemsize
                if hdr + nbytes != info.file_size:
                    raise _FileError(
                        f"{path!r}: the entry {name!r} declares {nbytes} bytes of data but holds "
                        f"{info.file_size - hdr}; the file is damaged."
                    )
                total += nbytes
                if total > limit:
                    raise _FileError(
                        f"{path!r}: its arrays would need {total} bytes, over the memory budget of {limit} bytes; "
                        "refused before reading. Load it on a machine with more memory, or rebuild a smaller object."
                    )
                plan.append((name[:-4], info, dtype))
            for key, info, _dtype in plan:
                with zf.open(info) as fh:
                    arr = np.lib.format.read_array(fh, allow_pickle=False)
                    if fh.read(1):  # also completes the member, so that zipfile checks its CRC-32
                        raise _FileError(f"{path!r}: the entry {key!r} has trailing data; the file is damaged.")
                out[key] = arr
    except _FileError:
        raise
    except MemoryError as exc:
        raise _FileError(
            f"{path!r}: not enough memory to read it ({exc}); free memory or use a larger machine."
        ) from exc
    except Exception as exc:  # noqa: BLE001 - BadZipFile, EOFError, zlib.error, KeyError, OSError, ...
        raise _FileError(
            f"{path!r} is truncated or damaged ({type(exc).__name__}: {exc}); it cannot be read. Re-save the "
            "object, or restore the file from a copy."
        ) from exc
    return out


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
    max_bytes: Optional[int] = None,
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
    max_bytes : int, optional
        Most bytes the arrays may take once read (checked from the entries' headers before any data is read;
        default 80 % of the available memory).

    Returns
    -------
    arrays : dict of str to ndarray
        The object's arrays.
    meta : dict
        Its metadata.

    Raises
    ------
    ValueError
        Naming the file, for every failure of reading or parsing: a path that is not a str/os.PathLike, missing,
        a directory, unreadable, a bare ``.npy``, not a zip archive, truncated or damaged (BadZipFile, EOFError,
        zlib.error, CRC, ...), an entry holding pickled objects (never loaded), arrays over ``max_bytes``, not a
        stochabs_nb file, another format version, a failed checksum, another kind, metadata that is not a JSON
        object, or a missing entry.

    Notes
    -----
    The SHA-256 is unkeyed: anyone can recompute it, so it detects accidents (truncation, bit rot, edits by
    hand), not tampering.  It is **not a security boundary**.  What protects the kernels from a crafted file is
    the content validation of each object's loader (dtypes, shapes, index ranges, consistency), which runs on
    every load whatever the checksum says.

    References
    ----------
    Not from the paper: NumPy's ``.npz`` container with a SHA-256 checksum of the canonical content and JSON metadata; a
    file read from disk is untrusted, so every entry is checked before use (docs/architecture.md).
    """
    path = as_path(path)
    if max_bytes is not None and (
        isinstance(max_bytes, (bool, np.bool_)) or not isinstance(max_bytes, (int, np.integer)) or max_bytes <= 0
    ):
        raise ValueError(f"max_bytes must be a positive number of bytes (an int) or None, got {max_bytes!r:.80}.")
    d = _read_entries(path, max_bytes)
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
        try:
            ok = checksum(arrays, mj, file_kind) == stored
        except (UnicodeError, ValueError) as exc:  # e.g. a lone surrogate in a string entry
            raise ValueError(f"{path!r}: its entries cannot be checksummed ({exc}); the file is damaged.") from exc
        if not ok:
            raise ValueError(f"{path!r} failed its checksum: the file was modified or truncated after it was written.")
        if file_kind != kind:
            raise ValueError(f"{path!r} holds a {file_kind!r}, not a {kind!r}.")
        meta = parse_json(mj, path)
        if not isinstance(meta, dict):
            raise ValueError(f"{path!r}: its metadata is not a JSON object; the file is damaged.")
    miss_a = [k for k in required_arrays if k not in arrays]
    miss_m = [k for k in required_meta if k not in meta]
    if miss_a or miss_m:
        raise ValueError(f"{path!r} lacks the entries {miss_a + miss_m} of a {kind!r}; the file is damaged.")
    return arrays, meta
