"""Argument checks shared by the guarantee modules (a positive number, a probability in (0, 1))."""

from __future__ import annotations

import numpy as np


def _pos(x, name):
    x = float(x)
    if not np.isfinite(x) or x <= 0:
        raise ValueError(f"{name} must be a positive number, got {x}.")
    return x


def _prob(p, name="p"):
    p = float(p)
    if not 0.0 < p < 1.0:
        raise ValueError(f"{name} must lie strictly between 0 and 1, got {p}.")
    return p
