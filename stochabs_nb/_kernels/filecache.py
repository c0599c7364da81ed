"""Generated functions compiled once and cached on disk (private): the drift variants and their guards.

A function made at run time (``exec`` of generated source, or a closure) has no source file, so Numba compiles it
again in every process (``cache=True`` needs a file).  :func:`cached_njit` writes the generated source to a file
named by a hash of the source, the values of the globals it reads and the Numba / Python versions, imports it as
a module whose globals are exactly those values, and compiles it with ``cache=True``: a second process with the
same drift finds the file and loads the machine code from Numba's cache instead of compiling it.

Numba's cache does not see globals (it freezes them as constants), hence the hash over their values; a global
whose value cannot be fingerprinted (anything but modules, NumPy ufuncs, numbers, strings, tuples of those,
arrays, and functions already cached this way) makes :func:`cached_njit` return ``None`` and the caller compiles
as before.  The files live in ``NUMBA_CACHE_DIR/stochabs_nb_generated`` (else ``~/.cache/stochabs_nb/generated``,
else nowhere: ``None``).
"""

from __future__ import annotations

import ast
import builtins
import hashlib
import importlib.util
import inspect
import os
import sys
import tempfile
import types as _pytypes
import warnings

import numba
import numba.core.registry
import numpy as np

__all__ = []

#: the attribute a dispatcher made by :func:`cached_njit` carries: the hash of what it was made from
KEY_ATTR = "_stochabs_source_key"


def _base_dir():
    d = os.environ.get("NUMBA_CACHE_DIR") or ""
    if d:
        return os.path.join(d, "stochabs_nb_generated")
    home = os.path.expanduser("~")
    if not home or home == "~":
        return None
    return os.path.join(home, ".cache", "stochabs_nb", "generated")


def _fingerprint(v, depth=0):
    """A stable description of a global's value, or raise TypeError (then the function is not cached)."""
    if depth > 4:
        raise TypeError("nested too deep")
    if isinstance(v, _pytypes.ModuleType):
        return ("module", v.__name__)
    if isinstance(v, np.ufunc):
        if getattr(np, v.__name__, None) is v:
            return ("ufunc", v.__name__)
        raise TypeError("foreign ufunc")
    if v is None or isinstance(v, (bool, int, float, complex, str, bytes, np.number, np.bool_)):
        return (type(v).__name__, repr(v))
    if isinstance(v, tuple):
        return ("tuple", tuple(_fingerprint(e, depth + 1) for e in v))
    if isinstance(v, np.ndarray):
        if v.dtype.hasobject:
            raise TypeError("object array")
        a = np.ascontiguousarray(v)
        return ("ndarray", str(v.dtype), v.shape, hashlib.sha256(a.tobytes()).hexdigest())
    key = getattr(v, KEY_ATTR, None)
    if key is not None:
        return ("cached", key)
    py = getattr(v, "py_func", None)
    if isinstance(v, numba.core.registry.CPUDispatcher) and py is not None:
        # one of the package's own kernels (e.g. vsin): its source is part of what the caller inlines
        mod = sys.modules.get(py.__module__ or "")
        if mod is not None and py.__module__.startswith("stochabs_nb.") and getattr(mod, py.__name__, None) is v:
            return (
                "kernel",
                py.__module__,
                py.__qualname__,
                hashlib.sha256(inspect.getsource(py).encode()).hexdigest(),
            )
        raise TypeError("foreign dispatcher")
    fn = getattr(v, "__module__", None), getattr(v, "__qualname__", None)
    if callable(v) and fn[0] in ("math", "cmath", "numpy") and fn[1]:
        mod = sys.modules.get(fn[0])
        if mod is not None and getattr(mod, fn[1], None) is v:
            return ("function", fn[0], fn[1])
    raise TypeError(f"cannot fingerprint a {type(v).__name__}")


def _names(tree):
    return sorted({node.id for node in ast.walk(tree) if isinstance(node, ast.Name)})


def _pickle_by_value(mod) -> None:
    """Pickle the functions of a generated module by value (code and globals), never by a reference to the module:
    another process (a Dask worker) has no such module to import, only the pickled function."""
    import numba.cloudpickle as _ncp  # the pickler of Numba's dispatchers

    _ncp.register_pickle_by_value(mod)
    try:
        import cloudpickle as _cp  # Dask's pickler, where installed
    except ImportError:  # pragma: no cover - cloudpickle comes with the distributed extra
        return
    _cp.register_pickle_by_value(mod)


def cached_njit(tree, name, g, signature, **options):
    """``numba.njit(signature, cache=True, **options)`` of the function ``name`` defined by ``tree``, or ``None``.

    Parameters
    ----------
    tree : ast.Module
        The generated module (one or more ``def``).
    name : str
        The function to compile.
    g : dict
        The globals the source reads (only the names it uses are taken).
    signature : numba signature
        The explicit signature.
    **options
        Further ``njit`` options (e.g. ``fastmath``).

    Returns
    -------
    numba dispatcher or None
        The compiled function (carrying :data:`KEY_ATTR`), or ``None`` when it cannot be cached (the caller
        compiles without the cache).
    """
    base = _base_dir()
    if base is None:
        return None
    try:
        src = ast.unparse(tree)
    except Exception:  # noqa: BLE001 - an AST that does not unparse: not cached
        return None
    used = {}
    try:
        for k in _names(tree):
            if k in g and not (k.startswith("__") and k.endswith("__")):
                if getattr(builtins, k, None) is g[k]:
                    continue
                used[k] = g[k]
        fp = tuple((k, _fingerprint(v)) for k, v in sorted(used.items()))
    except TypeError:
        return None
    h = hashlib.sha256()
    for part in (src, repr(fp), repr(sorted(options.items())), str(signature), numba.__version__, sys.version):
        h.update(part.encode())
        h.update(b"\0")
    key = h.hexdigest()[:32]
    modname = f"_stochabs_nb_generated_{key}"
    try:
        mod = sys.modules.get(modname)
        if mod is None:
            os.makedirs(base, exist_ok=True)
            path = os.path.join(base, modname + ".py")
            if not os.path.exists(path):  # written once: its time stamp is what Numba's cache index checks
                fd, tmp = tempfile.mkstemp(dir=base, suffix=".tmp")
                try:
                    with os.fdopen(fd, "w") as fh:
                        fh.write("# generated by stochabs_nb (a drift variant); safe to delete\n" + src + "\n")
                    try:
                        # first writer wins, atomically: a second process (the background compilation of the
                        # CLI) never replaces the file, whose time stamp a cache entry may already carry
                        os.link(tmp, path)
                    except FileExistsError:
                        pass
                    except OSError:  # a file system without hard links
                        if not os.path.exists(path):
                            os.replace(tmp, path)
                finally:
                    if os.path.exists(tmp):
                        os.unlink(tmp)
            spec = importlib.util.spec_from_file_location(modname, path)
            mod = importlib.util.module_from_spec(spec)
            mod.__dict__.update(used)
            sys.modules[modname] = mod  # Numba's cache rebuilds the function's environment by module name
            try:
                spec.loader.exec_module(mod)
            except BaseException:
                sys.modules.pop(modname, None)
                raise
            _pickle_by_value(mod)
        py = getattr(mod, name)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", numba.NumbaWarning)  # "cannot cache": then it is compiled each run
            disp = numba.njit(signature, cache=True, **options)(py)
    except Exception:  # noqa: BLE001 - a read-only cache folder, a source that does not load: not cached
        return None
    setattr(disp, KEY_ATTR, key)
    return disp
