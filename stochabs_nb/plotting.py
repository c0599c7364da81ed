"""Compatibility alias: ``stochabs_nb.plotting`` is :mod:`stochabs_nb.viz.plotting` (moved in the layered layout)."""

import sys as _sys

from stochabs_nb.viz import plotting as _target

_sys.modules[__name__] = _target
