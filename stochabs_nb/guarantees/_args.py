"""Argument checks shared by the guarantee modules (a positive number, a probability in (0, 1), ...), all through
:mod:`stochabs_nb.core.coerce`, so that None, strings, complex numbers, arrays and NaN are refused by name."""

from __future__ import annotations

import numpy as np

from stochabs_nb.core import coerce
from stochabs_nb.core.conventions import check_convention


def _pos(x, name):
    return coerce.real(name, x, positive=True, hint=f"{name} must be a finite number > 0.")


def _nonneg(x, name, hint=""):
    return coerce.real(name, x, nonnegative=True, hint=hint or f"{name} must be a finite number >= 0.")


def _real(x, name, hint=""):
    return coerce.real(name, x, hint=hint)


def _prob(p, name="p"):
    p = coerce.real(name, p, hint=f"{name} is a probability strictly between 0 and 1.")
    if not 0.0 < p < 1.0:
        raise coerce.InputError(f"{name} must lie strictly between 0 and 1, got {p}.")
    return p


def _int(x, name, low=None, high=None, hint=""):
    return coerce.integer(name, x, low=low, high=high, hint=hint)


def _text(x, name, options):
    """A string option (:func:`~stochabs_nb.core.coerce.choice`: arrays and other non-strings refused by name)."""
    return coerce.choice(name, x, options)


def _convention(convention):
    return check_convention(convention)


def _matrix(x, name, ndim=None, square=False):
    A = coerce.real_array(name, x, ndim=ndim)
    if square and (A.ndim != 2 or A.shape[0] != A.shape[1]):
        raise coerce.InputError(f"{name} must be a square (n, n) matrix, got shape {A.shape}.")
    return A


def _finite_result(value, what, hint):
    """Refuse a NaN (an overflow upstream) where a number is promised: never a silent NaN probability."""
    if isinstance(value, float) and np.isnan(value):
        raise coerce.NumericalRangeError(f"{what} is not a number (an overflow in floating point); {hint}.")
    return value


#: most region vertices ``hessian_trace_sup`` / the SDP of Theorem 5.8 (`lemma5`) enumerate (counted before building)
MAX_REGION_VERTICES = 1 << 18


def _region_vertices(reg, what: str, alternative: str) -> np.ndarray:
    """The vertices of a box / union of boxes, counted first (``sum 2^n``) and refused beyond the limit."""
    count = sum(2 ** int(np.asarray(b.lo).size) for b in reg.boxes)
    if count > MAX_REGION_VERTICES:
        raise coerce.InputError(
            f"region has {count:.3g} vertices (2^n for each box), more than the {MAX_REGION_VERTICES} that {what} "
            f"enumerates; {alternative}"
        )
    return np.concatenate([b.vertices() for b in reg.boxes])


def _q(q, name="q"):
    q = _int(q, name, hint="The moment order q is an integer >= 1.")
    if q < 1:
        raise coerce.InputError(f"the moment order {name} must be >= 1, got {q}.")
    return q


def _finite_inflation(r, names: str) -> float:
    """An inflation radius must be a finite number: an overflow is refused (naming the inputs), never returned."""
    r = float(r)
    if not np.isfinite(r):
        raise coerce.NumericalRangeError(
            f"the smallest inflation radius is {r} (an overflow in floating point): {names} are too extreme; use "
            "a smaller precision or a probability further from 1."
        )
    return r
