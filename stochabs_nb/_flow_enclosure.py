"""Compatibility alias: ``stochabs_nb._flow_enclosure`` is :mod:`stochabs_nb.abstraction._flow_enclosure`.

Moved in the layered layout; old imports and monkeypatching keep working.
"""

import sys as _sys

from stochabs_nb.abstraction import _flow_enclosure as _target

_sys.modules[__name__] = _target
