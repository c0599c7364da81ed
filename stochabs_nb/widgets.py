"""Compatibility alias: ``stochabs_nb.widgets`` is :mod:`stochabs_nb.viz.dashboard` (moved in the layered layout).

``python -m stochabs_nb.widgets --warm`` (binder/postBuild) fills Numba's cache by opening both case dashboards
(:func:`stochabs_nb.studies.cli.warm_dashboards`).
"""
import sys as _sys

from stochabs_nb.viz import dashboard as _target

if __name__ == "__main__":  # pragma: no cover - used by binder/postBuild
    from stochabs_nb.studies.cli import main as _main

    raise SystemExit(_main(["warm"] if "--warm" in _sys.argv[1:] else ["--help"]))

_sys.modules[__name__] = _target
