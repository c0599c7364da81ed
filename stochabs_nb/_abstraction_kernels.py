"""Compatibility alias: ``stochabs_nb._abstraction_kernels`` is :mod:`stochabs_nb._kernels.abstraction`.

Moved in the layered layout; old imports and monkeypatching keep working.
"""

import sys as _sys

from stochabs_nb._kernels import abstraction as _target

_sys.modules[__name__] = _target
