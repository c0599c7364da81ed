"""Compatibility alias: ``stochabs_nb._synthesis_kernels`` is :mod:`stochabs_nb._kernels.games` (layered layout)."""

import sys as _sys

from stochabs_nb._kernels import games as _target

_sys.modules[__name__] = _target
