"""Shared pytest set-up: the suite is hermetic with respect to the toolkit's on-disk caches.

The dashboard keeps the certificates it computes on disk (``stochabs_nb.viz.dashboard.certstore``, in
``$STOCHABS_CACHE_DIR`` or the user's cache directory).  A test run must neither read what an earlier run (or the user)
stored there nor leave files behind, so the whole session points ``STOCHABS_CACHE_DIR`` at a fresh temporary folder,
unless the caller set it explicitly.  Notebook kernels started by nbval inherit it.
"""

from __future__ import annotations

import os

import pytest


@pytest.fixture(scope="session", autouse=True)
def _hermetic_stochabs_cache(tmp_path_factory):
    if "STOCHABS_CACHE_DIR" in os.environ:
        yield
        return
    os.environ["STOCHABS_CACHE_DIR"] = str(tmp_path_factory.mktemp("stochabs_cache"))
    try:
        yield
    finally:
        os.environ.pop("STOCHABS_CACHE_DIR", None)
