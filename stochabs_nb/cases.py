"""Compatibility alias: ``stochabs_nb.cases`` is :mod:`stochabs_nb.studies.cases` (moved in the layered layout)."""

import sys as _sys

from stochabs_nb.studies import cases as _target

_sys.modules[__name__] = _target
