"""The dashboard's on-disk certificate cache: a fresh kernel re-verifies a stored ``P`` instead of solving the SDP.

:func:`stochabs_nb.analysis.certificates.certify` without ``P`` searches for one (bisection over an SDP in cvxpy;
about 2 s in a fresh kernel, most of it importing cvxpy and its solvers).  The dashboard stores the ``P`` it found
in a small JSON file named by a hash of everything the search depends on (:func:`certificate_key`: the system's
fingerprint, ``q``, the ``certify`` keywords, the package's and the solvers' versions) and, in a later kernel,
calls ``certify(system, q, P=stored_P, **same_keywords)``: the given-``P`` path re-checks the LMI (the best rate
``kappa_hat`` for this ``P`` by a generalized eigenvalue problem, and the sampled check) without cvxpy.

The file is untrusted: it is read only if it is a small JSON object of the expected form, ``P`` must be a finite
symmetric positive definite ``(n, n)`` matrix, and the re-verified certificate must be valid with the stored rate
(relative difference at most :data:`RATE_RTOL`); anything else is ignored and the SDP is solved (and the file
rewritten).  A stored ``P`` is never a soundness shortcut: every constant comes from the re-verification.

Where the files live (:func:`cache_dir`): ``$STOCHABS_CACHE_DIR/certificates`` when that variable is set (``"off"``,
``"0"`` or ``"none"`` switch the cache off), else the platform's user cache directory (``$XDG_CACHE_HOME`` or
``~/.cache`` on Linux, ``~/Library/Caches`` on macOS, ``%LOCALAPPDATA%`` on Windows) under
``stochabs_nb/certificates``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import sys
import tempfile
from importlib import metadata
from typing import Mapping, Optional

import numpy as np

from stochabs_nb._version import __version__

__all__ = [
    "cache_dir",
    "certificate_key",
    "load_certificate",
    "store_certificate",
    "CACHE_ENV",
    "FORMAT",
    "RATE_RTOL",
    "MAX_FILE_BYTES",
]

#: the environment variable naming the cache's root directory (``off``, ``0`` or ``none``: no disk cache)
CACHE_ENV = "STOCHABS_CACHE_DIR"
#: the file format's version (part of the key: a new format never reads an old file)
FORMAT = 1
#: the largest relative difference between the stored and the re-verified rate ``kappa_hat`` that is accepted
RATE_RTOL = 1e-6
#: files larger than this are not read (a certificate of a 100-state system is ~200 KiB)
MAX_FILE_BYTES = 1 << 20
_OFF = ("off", "0", "none", "false", "no")
#: the keywords of ``certify`` that only steer the search (ignored when ``P`` is given)
_SEARCH_ONLY = ("optimize", "kappa_slack", "solver", "tol", "cond_max")
#: the solver packages whose versions the search depends on
_SOLVER_PACKAGES = ("cvxpy", "clarabel", "scs", "numpy", "scipy")


def cache_dir(create: bool = False) -> Optional[str]:
    """The directory of the certificate files, or ``None`` when the disk cache is off or there is no home.

    Parameters
    ----------
    create : bool
        Create the directory (and its parents) when it does not exist; ``None`` when that fails.

    Returns
    -------
    str or None
        ``$STOCHABS_CACHE_DIR/certificates``, else the platform's user cache directory's
        ``stochabs_nb/certificates``.

    Raises
    ------
    TypeError
        When ``create`` is not a bool.

    References
    ----------
    Not from the paper: the XDG base directory specification (``$XDG_CACHE_HOME``) and the platforms' user cache
    directories (macOS ``~/Library/Caches``, Windows ``%LOCALAPPDATA%``), as the ``platformdirs`` package chooses.
    """
    if not isinstance(create, bool):
        raise TypeError(f"create must be a bool, got {type(create).__name__}.")
    env = os.environ.get(CACHE_ENV)
    if env is not None and env.strip().lower() in _OFF:
        return None
    if env:
        root = os.path.expanduser(env)
    else:
        home = os.path.expanduser("~")
        if sys.platform.startswith("win"):
            base = os.environ.get("LOCALAPPDATA") or (os.path.join(home, "AppData", "Local") if home != "~" else "")
            root = os.path.join(base, "stochabs_nb", "Cache") if base else ""
        elif sys.platform == "darwin":
            root = os.path.join(home, "Library", "Caches", "stochabs_nb") if home != "~" else ""
        else:
            base = os.environ.get("XDG_CACHE_HOME") or (os.path.join(home, ".cache") if home != "~" else "")
            root = os.path.join(base, "stochabs_nb") if base else ""
        if not root:
            return None
    d = os.path.join(root, "certificates")
    if create:
        try:
            os.makedirs(d, exist_ok=True)
        except OSError:
            return None
    return d


def _describe(v):
    """A stable, JSON-able description of a keyword's value for the key (arrays by dtype, shape and digest)."""
    if v is None or isinstance(v, (bool, int, str)):
        return v
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (np.generic,)):
        return repr(v.item())
    if isinstance(v, np.ndarray) or (isinstance(v, (list, tuple)) and v and not isinstance(v[0], str)):
        a = np.ascontiguousarray(np.asarray(v, dtype=float))
        return ["array", a.shape, hashlib.sha256(a.tobytes()).hexdigest()]
    if isinstance(v, (list, tuple)):
        return [_describe(e) for e in v]
    raise TypeError(f"cannot fingerprint a keyword value of type {type(v).__name__}")


def _version(pkg: str) -> str:
    try:
        return metadata.version(pkg)
    except metadata.PackageNotFoundError:
        return "-"


def certificate_key(system, q, certify_kwargs: Optional[Mapping] = None) -> Optional[str]:
    """The hash naming the file of ``certify(system, q, **certify_kwargs)``; ``None`` when it cannot be cached.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
        The system (its ``fingerprint()``: matrices or drift source, sets, constants).
    q : int
        The moment order.
    certify_kwargs : mapping, optional
        The keywords of ``certify`` (solver settings included).  With ``P`` there is no search to save: ``None``.

    Returns
    -------
    str or None
        64 hex digits, or ``None`` (``P`` given, no fingerprint, or a keyword value that cannot be described).

    Raises
    ------
    TypeError
        When ``certify_kwargs`` is not a mapping with string keys.

    References
    ----------
    Not from the paper: a SHA-256 digest (Python's ``hashlib``) of the inputs of the SDP search, a design choice of
    the toolkit (as its generated-kernel files, ``stochabs_nb._kernels.filecache``).
    """
    kw = dict(certify_kwargs or {})
    if any(not isinstance(k, str) for k in kw):
        raise TypeError("certify_kwargs must have string keys (the keywords of certify).")
    if kw.get("P") is not None:
        return None
    fp = getattr(system, "fingerprint", None)
    if not callable(fp):
        return None
    try:
        desc = {k: _describe(v) for k, v in sorted(kw.items())}
        parts = [FORMAT, __version__, fp(), int(q), desc, {p: _version(p) for p in _SOLVER_PACKAGES}]
        text = json.dumps(parts, sort_keys=True, default=str)
    except (TypeError, ValueError):
        return None
    return hashlib.sha256(text.encode()).hexdigest()


def _path(key: str, directory: Optional[str]) -> Optional[str]:
    return None if directory is None else os.path.join(directory, f"cert-{key}.json")


def store_certificate(cert, key: Optional[str], directory: Optional[str] = None) -> Optional[str]:
    """Write the ``P`` and the rate of a certificate the SDP search found (atomically; failures are silent).

    Parameters
    ----------
    cert : Certificate
        A valid certificate (``certify`` without ``P``).
    key : str or None
        :func:`certificate_key` (``None``: nothing is written).
    directory : str, optional
        Where (default: :func:`cache_dir`).

    Returns
    -------
    str or None
        The file written, or ``None`` (no key, no directory, an invalid certificate, or the write failed).

    Raises
    ------
    TypeError
        When ``key`` is neither a string nor None.

    References
    ----------
    Not from the paper: a JSON file (Python's ``json``; floats written by ``repr`` read back exactly) replaced
    atomically with ``os.replace``.
    """
    if key is not None and not isinstance(key, str):
        raise TypeError(f"key must be a string or None, got {type(key).__name__}.")
    if key is None or not getattr(cert, "valid", False):
        return None
    directory = cache_dir(create=True) if directory is None else directory
    path = _path(key, directory)
    if path is None:
        return None
    P = np.asarray(cert.P, dtype=float)
    data = {
        "format": FORMAT,
        "key": key,
        "q": int(cert.q),
        "n": int(P.shape[0]),
        "P": P.tolist(),
        "kappa_hat": float(cert.kappa_hat),
        "system_fingerprint": str(getattr(cert, "system_fingerprint", "")),
    }
    try:
        os.makedirs(directory, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".cert-", suffix=".tmp", dir=directory)
        try:
            with os.fdopen(fd, "w") as fh:
                json.dump(data, fh)
            os.replace(tmp, path)
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise
    except OSError:
        return None
    return path


def _read(path: str, key: str, q: int, n: int) -> Optional[tuple]:
    """The stored ``P`` and rate if the file has the expected form, else ``None``."""
    try:
        if os.path.getsize(path) > MAX_FILE_BYTES:
            return None
        with open(path, "rb") as fh:
            data = json.loads(fh.read(MAX_FILE_BYTES + 1).decode("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return None
    if not isinstance(data, dict):
        return None
    if data.get("format") != FORMAT or data.get("key") != key or data.get("q") != q or data.get("n") != n:
        return None
    P, rate = data.get("P"), data.get("kappa_hat")
    if not (isinstance(P, list) and len(P) == n and all(isinstance(r, list) and len(r) == n for r in P)):
        return None
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for r in P for x in r):
        return None
    if not (isinstance(rate, (int, float)) and not isinstance(rate, bool) and math.isfinite(rate) and rate > 0):
        return None
    P = np.array(P, dtype=float)
    if not np.all(np.isfinite(P)) or not np.allclose(P, P.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(P).max())):
        return None
    try:
        if not np.linalg.eigvalsh(0.5 * (P + P.T))[0] > 0:
            return None
    except np.linalg.LinAlgError:
        return None
    return P, float(rate)


def load_certificate(system, q, certify_kwargs: Optional[Mapping] = None, directory: Optional[str] = None):
    """The certificate of a stored ``P``, re-verified by ``certify(system, q, P=P, **certify_kwargs)``, or ``None``.

    ``None`` whenever the file is missing, unreadable, of another form, for another key, ``q`` or dimension, holds
    a ``P`` that is not finite, symmetric and positive definite, or whose re-verification is not valid with the
    stored rate (within :data:`RATE_RTOL`): the caller then solves the SDP.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
        The system.
    q : int
        The moment order.
    certify_kwargs : mapping, optional
        The keywords the SDP search was (or would be) called with; those that only steer the search are dropped
        for the re-verification.
    directory : str, optional
        Where (default: :func:`cache_dir`).

    Returns
    -------
    Certificate or None
        A certificate whose every number comes from the re-verification (``source="lmi"``: its ``P`` was found by
        the LMI search; the given-``P`` path reads ``"given"``), or ``None``.

    Raises
    ------
    TypeError
        When ``certify_kwargs`` is not a mapping with string keys (:func:`certificate_key`).

    References
    ----------
    Equation (3.8) (``LMI``) and Corollary 3.5 (``corollary``): the re-verification checks the stored ``P``
    against the LMI (Equation (3.9) (``contraction``) over the Jacobian enclosure for a nonlinear system), with
    the rate of Definition 3.2 (``delta_PISS_Lya``) recomputed.
    """
    key = certificate_key(system, q, certify_kwargs)
    directory = cache_dir() if directory is None else directory
    path = _path(key, directory) if key is not None else None
    if path is None or not os.path.isfile(path):
        return None
    got = _read(path, key, int(q), int(system.n))
    if got is None:
        return None
    P, rate = got
    from stochabs_nb.analysis.certificates import certify

    kw = {k: v for k, v in dict(certify_kwargs or {}).items() if k not in _SEARCH_ONLY and k != "P"}
    try:
        cert = certify(system, int(q), P=P, **kw)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError):  # InputError, CertificateError: of no use
        return None
    if not (cert.valid and cert.kappa_hat > 0 and abs(cert.kappa_hat - rate) <= RATE_RTOL * rate):
        return None
    return dataclasses.replace(cert, source="lmi")
