"""Compatibility alias: ``stochabs_nb.certificates`` is :mod:`stochabs_nb.analysis.certificates`
(moved in the layered layout)."""

import sys as _sys

from stochabs_nb.analysis import certificates as _target

_sys.modules[__name__] = _target
