"""``python -m stochabs_nb.viz.dashboard --warm`` fills Numba's cache by opening the case dashboards."""

from stochabs_nb.viz.dashboard.app import main

if __name__ == "__main__":  # pragma: no cover - used by binder/postBuild
    raise SystemExit(main())
