"""Compatibility alias: ``stochabs_nb.widgets`` is :mod:`stochabs_nb.viz.dashboard` (moved in the layered layout).

``python -m stochabs_nb.widgets --warm`` runs ``python -m stochabs_nb.viz.dashboard --warm`` (the Numba warm-up).
"""

import sys as _sys

from stochabs_nb.viz import dashboard as _target

if __name__ == "__main__":  # pragma: no cover - python -m of the alias
    from stochabs_nb.viz.dashboard.view import main as _main

    raise SystemExit(_main())

_sys.modules[__name__] = _target
