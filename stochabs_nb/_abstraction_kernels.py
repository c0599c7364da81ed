"""Compatibility alias: ``stochabs_nb._abstraction_kernels`` is :mod:`stochabs_nb._kernels.abstraction` (moved in the layered layout)."""
import sys as _sys

from stochabs_nb._kernels import abstraction as _target

_sys.modules[__name__] = _target
