"""Compatibility alias: ``stochabs_nb.widgets`` is :mod:`stochabs_nb.viz.dashboard` (moved in the layered layout)."""
import sys as _sys

from stochabs_nb.viz import dashboard as _target

_sys.modules[__name__] = _target
