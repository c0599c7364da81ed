"""Compatibility alias: ``stochabs_nb.expression`` is :mod:`stochabs_nb.systems.expression`
(moved in the layered layout)."""

import sys as _sys

from stochabs_nb.systems import expression as _target

_sys.modules[__name__] = _target
