"""Compatibility alias: ``stochabs_nb.bounds`` is :mod:`stochabs_nb.analysis.bounds` (moved in the layered layout)."""

import sys as _sys

from stochabs_nb.analysis import bounds as _target

_sys.modules[__name__] = _target
