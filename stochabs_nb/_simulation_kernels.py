"""Compatibility alias: ``stochabs_nb._simulation_kernels`` is :mod:`stochabs_nb._kernels.sde` (layered layout)."""

import sys as _sys

from stochabs_nb._kernels import sde as _target

_sys.modules[__name__] = _target
