"""Compatibility alias: ``stochabs_nb.cli`` is :mod:`stochabs_nb.studies.cli` (moved in the layered layout)."""

import sys as _sys

from stochabs_nb.studies import cli as _target

_sys.modules[__name__] = _target
