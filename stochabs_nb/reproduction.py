"""Compatibility alias: ``stochabs_nb.reproduction`` is :mod:`stochabs_nb.studies.reproduction` (moved in the
layered layout)."""

import sys as _sys

from stochabs_nb.studies import reproduction as _target

_sys.modules[__name__] = _target
