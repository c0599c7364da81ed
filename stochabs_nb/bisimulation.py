"""Compatibility alias: ``stochabs_nb.bisimulation`` is :mod:`stochabs_nb.analysis.design`
(moved in the layered layout)."""

import sys as _sys

from stochabs_nb.analysis import design as _target

_sys.modules[__name__] = _target
