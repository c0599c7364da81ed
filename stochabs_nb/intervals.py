"""Compatibility alias: ``stochabs_nb.intervals`` is :mod:`stochabs_nb.sets.intervals` (moved in the layered layout)."""

import sys as _sys

from stochabs_nb.sets import intervals as _target

_sys.modules[__name__] = _target
