"""The one coercion layer: every public entry point turns its arguments into numbers and arrays here.

Each function names the parameter it checks, so that a bad argument always raises a :class:`ValueError`
(:class:`InputError`) that says *which* argument is wrong and what it must be — never a ``TypeError`` from
``float(None)``, Python's bare "could not convert string to float", a complex value silently cut to its real part, or
a NaN that travels on.  :func:`numeric` turns the arithmetic exceptions of valid but extreme numbers
(``OverflowError``, ``ZeroDivisionError``, ``FloatingPointError``, ``numpy.linalg.LinAlgError``) into a
:class:`NumericalRangeError` that names the computation.

Imports nothing else of the package.
"""

from __future__ import annotations

import numbers
import operator
from contextlib import contextmanager
from typing import Iterable, Optional

import numpy as np

__all__ = [
    "InputError",
    "NumericalRangeError",
    "real",
    "integer",
    "real_array",
    "int_array",
    "choice",
    "boolean",
    "numeric",
]


class InputError(ValueError):
    """A bad argument (a :class:`ValueError`); the message names the parameter and says what it must be.

    Parameters
    ----------
    *args
        The message.
    """


class NumericalRangeError(ValueError):
    """Valid but extreme numbers made a computation overflow, divide by zero or lose rank (a :class:`ValueError`).

    Parameters
    ----------
    *args
        The message: the computation, the arithmetic error and what to change.
    """


def _describe(value) -> str:
    r = repr(value)
    return r if len(r) <= 80 else r[:77] + "..."


def _kind(value) -> str:
    if value is None:
        return "None"
    if isinstance(value, (str, bytes)):
        return f"the string {_describe(value)}"
    if isinstance(value, (complex, np.complexfloating)):
        return f"the complex number {value!r}"
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape}"
    if isinstance(value, (list, tuple)):
        return f"a {type(value).__name__} of length {len(value)}"
    return f"{_describe(value)} (type {type(value).__name__})"


def real(
    name: str,
    value,
    *,
    finite: bool = True,
    positive: bool = False,
    nonnegative: bool = False,
    low: Optional[float] = None,
    high: Optional[float] = None,
    allow_none: bool = False,
    hint: str = "",
) -> Optional[float]:
    """Check that ``value`` is one real number and return it as a Python float.

    Parameters
    ----------
    name : str
        The parameter's name, as the user typed it (``"eta"``, ``"tau"``).
    value : object
        The argument: a Python or NumPy real number, or a 0-d / one-element real array.  Booleans, strings, complex
        numbers, None (unless ``allow_none``) and arrays of more than one element are refused.
    finite : bool
        Refuse NaN and ±inf (default).  With ``finite=False`` NaN is still refused; +inf is accepted.
    positive, nonnegative : bool
        Require ``value > 0`` / ``value >= 0``.
    low, high : float, optional
        Inclusive bounds.
    allow_none : bool
        Return None for None.
    hint : str
        A sentence appended to every message (what the parameter means, what to try).

    Returns
    -------
    float or None
        The number.

    Raises
    ------
    InputError
        Naming ``name``: what was given and what is required.

    References
    ----------
    Not from the paper: the toolkit's rule that bad input is refused with a :class:`ValueError` subclass that says what
    is wrong and how to fix it, before any large allocation (docs/architecture.md).
    """
    tail = f" {hint}" if hint else ""
    if value is None:
        if allow_none:
            return None
        raise InputError(f"{name} must be a real number, got None.{tail}")
    if isinstance(value, (bool, np.bool_)) or isinstance(value, (str, bytes)):
        raise InputError(f"{name} must be a real number, got {_kind(value)}.{tail}")
    if isinstance(value, (complex, np.complexfloating)):
        raise InputError(f"{name} must be a real number, got {_kind(value)}; complex values are not accepted.{tail}")
    if isinstance(value, np.ndarray) or isinstance(value, (list, tuple)):
        arr = np.asarray(value, dtype=object) if not isinstance(value, np.ndarray) else value
        if arr.size != 1:
            raise InputError(f"{name} must be one real number, got {_kind(value)}.{tail}")
        if np.iscomplexobj(arr):
            raise InputError(f"{name} must be a real number, got a complex array; complex values are not accepted.")
        value = arr.reshape(-1)[0]
        return real(
            name,
            value,
            finite=finite,
            positive=positive,
            nonnegative=nonnegative,
            low=low,
            high=high,
            allow_none=allow_none,
            hint=hint,
        )
    if not isinstance(value, numbers.Real):
        raise InputError(f"{name} must be a real number, got {_kind(value)}.{tail}")
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{name} must be a real number representable as a float, got {_kind(value)}.{tail}") from None
    if np.isnan(x):
        raise InputError(f"{name} must be a number, got NaN.{tail}")
    if finite and not np.isfinite(x):
        raise InputError(f"{name} must be finite, got {x}.{tail}")
    if positive and not x > 0:
        raise InputError(f"{name} must be positive, got {x:g}.{tail}")
    if nonnegative and not x >= 0:
        raise InputError(f"{name} must be nonnegative, got {x:g}.{tail}")
    if low is not None and x < low:
        raise InputError(f"{name} must be at least {low:g}, got {x:g}.{tail}")
    if high is not None and x > high:
        raise InputError(f"{name} must be at most {high:g}, got {x:g}.{tail}")
    return x


def integer(
    name: str,
    value,
    *,
    low: Optional[int] = None,
    high: Optional[int] = None,
    allow_none: bool = False,
    hint: str = "",
) -> Optional[int]:
    """Check that ``value`` is one integer and return it as a Python int.

    Parameters
    ----------
    name : str
        The parameter's name.
    value : object
        A Python or NumPy integer, or a float with an integral value (``2.0``); ``2.7``, booleans, strings and None
        (unless ``allow_none``) are refused.
    low, high : int, optional
        Inclusive bounds.
    allow_none : bool
        Return None for None.
    hint : str
        A sentence appended to every message.

    Returns
    -------
    int or None
        The integer.

    Raises
    ------
    InputError
        Naming ``name``.

    References
    ----------
    Not from the paper: the toolkit's rule that bad input is refused with a :class:`ValueError` subclass that says what
    is wrong and how to fix it, before any large allocation (docs/architecture.md).
    """
    tail = f" {hint}" if hint else ""
    if value is None:
        if allow_none:
            return None
        raise InputError(f"{name} must be an integer, got None.{tail}")
    if isinstance(value, (bool, np.bool_)) or isinstance(value, (str, bytes, complex, np.complexfloating)):
        raise InputError(f"{name} must be an integer, got {_kind(value)}.{tail}")
    if isinstance(value, np.ndarray) and value.size == 1 and value.ndim <= 1:
        value = value.reshape(-1)[0]
    if isinstance(value, (numbers.Integral, np.integer)):
        k = operator.index(value)
    elif isinstance(value, (float, np.floating)):
        if not np.isfinite(value) or float(value) != np.floor(value):
            raise InputError(f"{name} must be an integer, got {float(value)!r}.{tail}")
        k = int(value)
    else:
        raise InputError(f"{name} must be an integer, got {_kind(value)}.{tail}")
    if low is not None and k < low:
        raise InputError(f"{name} must be at least {low}, got {k}.{tail}")
    if high is not None and k > high:
        raise InputError(f"{name} must be at most {high}, got {k}.{tail}")
    return k


def real_array(
    name: str,
    value,
    *,
    ndim: Optional[int] = None,
    shape: Optional[tuple] = None,
    finite: bool = True,
    allow_empty: bool = False,
    max_size: Optional[int] = None,
    hint: str = "",
) -> np.ndarray:
    """Check that ``value`` is an array of real numbers and return it as a new float64 array.

    Parameters
    ----------
    name : str
        The parameter's name.
    value : array_like
        Numbers (nested lists, a NumPy array of a real or integer dtype).  Strings, None, objects, ragged lists and
        complex arrays are refused (a complex array is never cut to its real part).
    ndim : int, optional
        Required number of dimensions.
    shape : tuple, optional
        Required shape; an entry ``None`` matches any length.
    finite : bool
        Refuse NaN and ±inf (default).
    allow_empty : bool
        Accept an array with no element.
    max_size : int, optional
        Refuse more elements than this (checked before any copy).
    hint : str
        A sentence appended to every message.

    Returns
    -------
    float64 ndarray
        A fresh, writable copy.

    Raises
    ------
    InputError
        Naming ``name``.

    References
    ----------
    Not from the paper: the toolkit's rule that bad input is refused with a :class:`ValueError` subclass that says what
    is wrong and how to fix it, before any large allocation (docs/architecture.md).
    """
    tail = f" {hint}" if hint else ""
    if value is None or isinstance(value, (str, bytes)):
        raise InputError(f"{name} must be an array of real numbers, got {_kind(value)}.{tail}")
    if isinstance(value, np.ndarray):
        arr = value
    else:
        try:
            arr = np.asarray(value)
        except (ValueError, TypeError) as exc:  # ragged nesting
            raise InputError(
                f"{name} must be a rectangular array of real numbers: {str(exc).rstrip('.')}.{tail}"
            ) from None
    if max_size is not None and arr.size > max_size:
        raise InputError(f"{name} has {arr.size} elements, more than the {max_size} allowed.{tail}")
    if np.iscomplexobj(arr):
        raise InputError(
            f"{name} must be real, got a complex array; complex values are not accepted (they are never cut to "
            f"their real part).{tail}"
        )
    if arr.dtype.kind not in "biuf":
        if arr.dtype.kind == "O":
            try:
                arr = arr.astype(np.float64)
            except (TypeError, ValueError, OverflowError):
                raise InputError(
                    f"{name} must be an array of real numbers, got elements that are not numbers.{tail}"
                ) from None
        else:
            raise InputError(f"{name} must be an array of real numbers, got dtype {arr.dtype}.{tail}")
    if arr.dtype.kind == "b":
        raise InputError(f"{name} must be an array of real numbers, got a boolean array.{tail}")
    out = np.array(arr, dtype=np.float64, copy=True)
    if ndim is not None and out.ndim != ndim:
        raise InputError(f"{name} must be a {ndim}-D array, got shape {out.shape}.{tail}")
    if shape is not None:
        if out.ndim != len(shape) or any(s is not None and s != t for s, t in zip(shape, out.shape)):
            want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
            raise InputError(f"{name} must have shape {want}, got {out.shape}.{tail}")
    if out.size == 0 and not allow_empty:
        raise InputError(f"{name} must not be empty, got shape {out.shape}.{tail}")
    if finite and not np.all(np.isfinite(out)):
        bad = np.argwhere(~np.isfinite(out))[0]
        raise InputError(f"{name} must be finite, got {out[tuple(bad)]} at index {tuple(int(i) for i in bad)}.{tail}")
    return out


def int_array(
    name: str,
    value,
    *,
    ndim: Optional[int] = None,
    low: Optional[int] = None,
    high: Optional[int] = None,
    dtype=np.int64,
    hint: str = "",
) -> np.ndarray:
    """Check that ``value`` is an array of integers (within bounds) and return it as a new integer array.

    Parameters
    ----------
    name : str
        The parameter's name.
    value : array_like
        Integers; floats with integral values are accepted, other floats refused.
    ndim : int, optional
        Required number of dimensions.
    low, high : int, optional
        Inclusive bounds on every element.
    dtype : numpy integer type
        The result's dtype (default int64).
    hint : str
        A sentence appended to every message.

    Returns
    -------
    integer ndarray

    Raises
    ------
    InputError
        Naming ``name``.

    References
    ----------
    Not from the paper: the toolkit's rule that bad input is refused with a :class:`ValueError` subclass that says what
    is wrong and how to fix it, before any large allocation (docs/architecture.md).
    """
    tail = f" {hint}" if hint else ""
    if value is None or isinstance(value, (str, bytes)):
        raise InputError(f"{name} must be an array of integers, got {_kind(value)}.{tail}")
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError) as exc:
        raise InputError(f"{name} must be a rectangular array of integers: {str(exc).rstrip('.')}.{tail}") from None
    if arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)) or not np.all(arr == np.floor(arr)):
            raise InputError(f"{name} must hold integers, got non-integral values.{tail}")
    elif arr.dtype.kind not in "iu":
        raise InputError(f"{name} must be an array of integers, got dtype {arr.dtype}.{tail}")
    if ndim is not None and arr.ndim != ndim:
        raise InputError(f"{name} must be a {ndim}-D array, got shape {arr.shape}.{tail}")
    if arr.size:
        lo, hi = arr.min(), arr.max()
        if low is not None and lo < low:
            raise InputError(f"{name} must hold values >= {low}, got {lo}.{tail}")
        if high is not None and hi > high:
            raise InputError(f"{name} must hold values <= {high}, got {hi}.{tail}")
    info = np.iinfo(dtype)
    if arr.size and (arr.min() < info.min or arr.max() > info.max):
        raise InputError(f"{name} has values outside the range of {np.dtype(dtype).name}.{tail}")
    return np.array(arr, dtype=dtype, copy=True)


def choice(name: str, value, options: Iterable, *, hint: str = ""):
    """Check that ``value`` is one of ``options`` (compared with ``==`` on hashable values).

    Parameters
    ----------
    name : str
        The parameter's name.
    value : object
        The argument.
    options : iterable
        The accepted values.
    hint : str
        A sentence appended to the message.

    Returns
    -------
    object
        ``value``, unchanged.

    Raises
    ------
    InputError
        Listing the accepted values.

    References
    ----------
    Not from the paper: the toolkit's rule that bad input is refused with a :class:`ValueError` subclass that says what
    is wrong and how to fix it, before any large allocation (docs/architecture.md).
    """
    opts = tuple(options)
    try:
        ok = not isinstance(value, np.ndarray) and bool(value in opts)
    except (TypeError, ValueError):  # unhashable, uncomparable, or an array-like whose == is elementwise
        ok = False
    if not ok or isinstance(value, (bool, np.bool_)) and not any(isinstance(o, bool) for o in opts):
        tail = f" {hint}" if hint else ""
        raise InputError(f"{name} must be one of {', '.join(map(repr, opts))}; got {_describe(value)}.{tail}")
    return value


def boolean(name: str, value) -> bool:
    """Check that ``value`` is a boolean (Python or NumPy) and return it as a Python bool.

    Parameters
    ----------
    name : str
        The parameter's name.
    value : object
        ``True``/``False`` (``np.bool_`` too); ``0``, ``1``, strings and None are refused.

    Returns
    -------
    bool

    Raises
    ------
    InputError
        Naming ``name``.

    References
    ----------
    Not from the paper: the toolkit's rule that bad input is refused with a :class:`ValueError` subclass that says what
    is wrong and how to fix it, before any large allocation (docs/architecture.md).
    """
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise InputError(f"{name} must be True or False, got {_kind(value)}.")


@contextmanager
def numeric(context: str, hint: str = "use less extreme parameters"):
    """Turn the arithmetic exceptions of extreme but valid numbers into a :class:`NumericalRangeError`.

    Parameters
    ----------
    context : str
        What is being computed, for the message (``"the moment bound h(tau)"``).
    hint : str
        What to change.

    Yields
    ------
    None

    Raises
    ------
    NumericalRangeError
        In place of ``OverflowError``, ``ZeroDivisionError``, ``FloatingPointError`` and
        ``numpy.linalg.LinAlgError`` raised inside the block.

    References
    ----------
    Not from the paper: the toolkit's rule that bad input is refused with a :class:`ValueError` subclass that says what
    is wrong and how to fix it, before any large allocation (docs/architecture.md).
    """
    try:
        yield
    except (OverflowError, ZeroDivisionError, FloatingPointError, np.linalg.LinAlgError) as exc:
        raise NumericalRangeError(
            f"{context} cannot be computed in floating point for these values ({type(exc).__name__}: {exc}); {hint}."
        ) from exc
