# Shared by binder/postBuild (build time) and binder/start (every session): the thread pools of the few cores a
# Binder pod has, and ONE Numba cache folder, so that the kernels compiled by postBuild's warm-up are the ones a
# session loads (a different NUMBA_CACHE_DIR at run time would recompile everything; check with
# NUMBA_DEBUG_CACHE=1).  A value set by the user wins.  Sourced, not executed.
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-2}"
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-2}"
export MKL_NUM_THREADS="${MKL_NUM_THREADS:-2}"
export NUMEXPR_NUM_THREADS="${NUMEXPR_NUM_THREADS:-2}"
export NUMBA_NUM_THREADS="${NUMBA_NUM_THREADS:-2}"
export NUMBA_CACHE_DIR="${NUMBA_CACHE_DIR:-${HOME:-/tmp}/.cache/numba}"
mkdir -p "$NUMBA_CACHE_DIR"
# the dashboard's certificates on disk (stochabs_nb.viz.dashboard.certstore): the same folder at build time and in
# every session, so that the certificates of postBuild's warm-up are found (re-verified, never trusted)
export STOCHABS_CACHE_DIR="${STOCHABS_CACHE_DIR:-${HOME:-/tmp}/.cache/stochabs_nb}"
mkdir -p "$STOCHABS_CACHE_DIR"
