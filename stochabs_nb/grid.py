"""Compatibility alias: ``stochabs_nb.grid`` is :mod:`stochabs_nb.sets.grid` (moved in the layered layout)."""

import sys as _sys

from stochabs_nb.sets import grid as _target

_sys.modules[__name__] = _target
