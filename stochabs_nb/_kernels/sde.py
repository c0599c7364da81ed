"""Numba kernels for :mod:`stochabs_nb.simulation` (private).

* A per-path pseudo-random generator: xoshiro256** seeded by splitmix64 from ``(seed, path index)``,
  Gaussian variates by Marsaglia's polar method (in pairs, no trigonometric functions).  Each path owns
  its stream, so results do not depend on how the paths are distributed over threads (reproducible
  across thread counts).
* The simulation kernels for Euler--Maruyama and Milstein (commuting linear diffusion
  ``sigma(x) = [sigma_1 x ... sigma_p x]``) with inputs held over each sampling interval, one per
  refinement mode and drift kind: :func:`open_loop_kernel` / :func:`open_loop_linear_kernel` (one
  input sequence, the paper's "unique input signal") and :func:`feedback_kernel` /
  :func:`feedback_linear_kernel` (quantise to ``[D]_eta`` at each sampling time, step the
  specification automaton, look up the strategy in the
  :class:`~stochabs_nb._kernels.games.FeedbackTables`).  They share one body, :func:`_block`, and take
  their arguments bundled: :class:`Diffusion`, :class:`Paths`, :class:`Outputs`.

The kernels are compiled with explicit signatures so that the drift can be passed as a Numba
first-class function and the compiled code can be cached on disk (``cache=True``).  The drift is the
abstraction's allocation-free ``f_into(x, u, out)`` (:func:`stochabs_nb.abstraction.drift_into`,
Numba type :data:`stochabs_nb._abstraction_kernels.DRIFT_TYPE`): a drift written as
``return np.array([...])`` is re-generated to write into ``out`` (no heap allocation per call), so
the fine-step loop allocates nothing.  Where the drift has the form for it, the row-wise
``f_rows(X, U, OUT, k)`` generated from the same source (:func:`stochabs_nb.abstraction.drift_rows`,
type :data:`ROWS_TYPE`) evaluates the drift of a whole block of paths in one call (no per-path call
or copies; same values bit for bit).  One ``prange`` iteration advances a block of
:data:`DEFAULT_BLOCK` paths in lock step, so the independent drift evaluations of different paths
(scalar ``sin`` etc.) overlap in the processor instead of forming one long dependency chain.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np
from numba import types

from stochabs_nb._kernels import filecache as _filecache  # noqa: F401 - kept: sde._filecache in older code

# the drift guards, moved by concept to drift_guard (re-exported: old imports keep working)
from stochabs_nb._kernels.drift_guard import (  # noqa: F401
    _GUARD_DRIFT_SRC,
    _GUARD_ROWS_SRC,
    _cached_guard,
    guard_drift,
    guard_rows,
)
from stochabs_nb._kernels.abstraction import DRIFT_TYPE as _DRIFT_INTO_TYPE
from stochabs_nb._kernels.games import FeedbackTables, nearest_state

__all__ = []

_U64 = np.uint64
_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_PATH_MULT = np.uint64(0xD1B54A32D192ED03)
_PATH_ADD = np.uint64(0x8CB92BA72F3D8DD7)
_TWO53_INV = 1.0 / 9007199254740992.0

#: the drift argument: the abstraction's allocation-free ``f_into(x, u, out) -> None`` (1-D contiguous
#: float64 arrays), see :func:`stochabs_nb.abstraction.drift_into`
DRIFT_TYPE = _DRIFT_INTO_TYPE
_a2 = types.float64[:, ::1]
_a1d = types.float64[::1]
#: the row-wise drift ``f_rows(X, U, OUT, k)``: ``OUT[r] = f(X[r], U[r])`` for ``r < k``, see
#: :func:`stochabs_nb.abstraction.drift_rows` (one call per fine step for a whole block of paths)
ROWS_TYPE = types.FunctionType(types.void(_a2, _a2, _a2, types.int64))


# no explicit signature: inlined into its callers, it is never compiled on its own (with one it was compiled at
# every import, ~1 s: an inline="always" function is not loaded from the cache)
@nb.njit(inline="always")
def _mix64(z):
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


# no explicit signature: compiled with its callers (every one calls it with (uint64, int64)), not at every import
@nb.njit(cache=True)
def _path_state(seed, path):
    """xoshiro256** state of path ``path`` for the run seed ``seed`` (splitmix64 seeding)."""
    key = _mix64(seed + _GAMMA)
    sm = _mix64(key ^ (np.uint64(path) * _PATH_MULT + _PATH_ADD))
    sm = sm + _GAMMA
    s0 = _mix64(sm)
    sm = sm + _GAMMA
    s1 = _mix64(sm)
    sm = sm + _GAMMA
    s2 = _mix64(sm)
    sm = sm + _GAMMA
    s3 = _mix64(sm)
    if (s0 | s1 | s2 | s3) == np.uint64(0):  # the all-zero state is forbidden (never happens in practice)
        s0 = _GAMMA
    return s0, s1, s2, s3


@nb.njit(inline="always")
def _rotl(x, k):
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@nb.njit(inline="always")
def _xoshiro(s0, s1, s2, s3):
    r = _rotl(s1 * np.uint64(5), 7) * np.uint64(9)
    t = s1 << np.uint64(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, 45)
    return r, s0, s1, s2, s3


@nb.njit(inline="always")
def _normal_pair(s0, s1, s2, s3):
    """Two independent standard normals by Marsaglia's polar method (rejection on the unit disc)."""
    while True:
        r, s0, s1, s2, s3 = _xoshiro(s0, s1, s2, s3)
        a = (r >> np.uint64(11)) * (2.0 * _TWO53_INV) - 1.0
        r, s0, s1, s2, s3 = _xoshiro(s0, s1, s2, s3)
        b = (r >> np.uint64(11)) * (2.0 * _TWO53_INV) - 1.0
        ss = a * a + b * b
        if ss < 1.0 and ss > 0.0:
            break
    f = np.sqrt(-2.0 * np.log(ss) / ss)
    return a * f, b * f, s0, s1, s2, s3


# compiled with normals_kernel (its only caller), for the one signature it is called with
@nb.njit(cache=True)
def _fill_normals_one(seed, path, out):
    """Standard normals of one path's stream, in stream order, written row by row into ``out``."""
    s0, s1, s2, s3 = _path_state(seed, path)
    have = False
    spare = 0.0
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            if have:
                out[i, j] = spare
                have = False
            else:
                z, spare, s0, s1, s2, s3 = _normal_pair(s0, s1, s2, s3)
                out[i, j] = z
                have = True


def _normals_kernel(seed, first_path, out):
    """Fill ``out[i]`` (shape ``(n_steps, p)``) with the normals of path ``first_path + i``."""
    for i in nb.prange(out.shape[0]):
        # int64 both when typed and in the parallel body (where prange's index is uint64): one specialisation
        _fill_normals_one(seed, np.int64(first_path + np.int64(i)), out[i])


def _raw_output(seed, path, k):
    """The ``k``-th raw 64-bit output of a path's xoshiro256** stream (k >= 0), for tests."""
    s0, s1, s2, s3 = _path_state(seed, path)
    r = np.uint64(0)
    for _ in range(k + 1):
        r, s0, s1, s2, s3 = _xoshiro(s0, s1, s2, s3)
    return r


# zero_drift and zero_rows: compiled (or loaded) on first use (``__getattr__``), not at every import
def _zero_drift(x, u, out):
    """Placeholder drift for linear systems (the kernel uses ``A`` and ``B`` instead)."""
    for i in range(out.shape[0]):
        out[i] = 0.0


def _zero_rows(X, U, out, k):
    """Placeholder row-wise drift (for linear systems and drifts without a row-wise form)."""
    for r in range(k):
        for i in range(out.shape[1]):
            out[r, i] = 0.0


class Diffusion(NamedTuple):
    """The linear diffusion ``sigma(x) = [sigma_1 x ... sigma_p x]`` and the scheme, as the kernels read them.

    Attributes
    ----------
    sigmas : (p, n, n) float64
        The ``sigma_i``.
    sig_sq : (n, n) float64
        ``sum_i sigma_i @ sigma_i`` (Milstein's correction).
    sdiag : (p, n) float64
        The diagonals of the ``sigma_i`` (used when ``diag``).
    diag : bool
        Every ``sigma_i`` is diagonal (fast path).
    scheme : int
        0 Euler--Maruyama, 1 Milstein.
    """

    sigmas: np.ndarray
    sig_sq: np.ndarray
    sdiag: np.ndarray
    diag: bool
    scheme: int


class Paths(NamedTuple):
    """The paths to simulate: initial states, time grid, random streams, domain box.

    Attributes
    ----------
    x0s : (n_paths, n) float64
        Initial states.
    n_samples : int
        Sampling intervals ``N``.
    n_sub : int
        Fine steps per sampling interval.
    dt : float
        Fine step.
    seed : numpy.uint64
        Run seed (path ``i`` uses the stream of ``first_path + i``).
    first_path : int
        Stream offset.
    dom_lo, dom_hi : (n,) float64
        Bounding box of ``D`` (the domain flag).
    given_dw : (n_paths, N n_sub, p) float64 or (0, 0, 0)
        Pre-drawn Brownian increments (``sqrt(dt) Z``); empty: draw them from the streams.
    block : int
        Paths advanced in lock step by one ``prange`` iteration (results do not depend on it).
    """

    x0s: np.ndarray
    n_samples: int
    n_sub: int
    dt: float
    seed: np.uint64
    first_path: int
    dom_lo: np.ndarray
    dom_hi: np.ndarray
    given_dw: np.ndarray
    block: int


class Outputs(NamedTuple):
    """Output arrays the kernels fill (allocated by the caller).

    Attributes
    ----------
    fine : (n_paths, N n_sub + 1, n) float64 or (0, 0, 0)
        Fine-time paths; empty: not stored.
    samples : (n_paths, N + 1, n) float64
        States at the sampling times.
    inputs : (n_paths, N, m) float64
        Input applied on each sampling interval.
    uidx, states, aut : int64 arrays (n_paths, N), (n_paths, N + 1), (n_paths, N + 1)
        Feedback mode: input index, quantised state, automaton state (-1 elsewhere).
    flag_step, flag_code : (n_paths,) int64
        First flagged sampling index and its code (see :func:`open_loop_kernel`).
    bad_step : (n_paths,) int64
        First fine step ``j`` (``0 <= j < N n_sub``) whose update gave a non-finite state (NaN or inf: the drift
        returned one or raised, or the scheme overflowed); -1 when the path stayed finite.
    bad_x : (n_paths, n) float64
        The (finite) state from which that step was taken (unset where ``bad_step`` is -1).
    """

    fine: np.ndarray
    samples: np.ndarray
    inputs: np.ndarray
    uidx: np.ndarray
    states: np.ndarray
    aut: np.ndarray
    flag_step: np.ndarray
    flag_code: np.ndarray
    bad_step: np.ndarray
    bad_x: np.ndarray


_f1, _f2, _f3 = types.float64[::1], types.float64[:, ::1], types.float64[:, :, ::1]
_i1, _i2 = types.int64[::1], types.int64[:, ::1]
DIFFUSION_TYPE = types.NamedTuple((_f3, _f2, _f2, types.boolean, types.int64), Diffusion)
PATHS_TYPE = types.NamedTuple(
    (_f2, types.int64, types.int64, types.float64, types.uint64, types.int64, _f1, _f1, _f3, types.int64), Paths
)
OUTPUTS_TYPE = types.NamedTuple((_f3, _f3, _f3, _i2, _i2, _i2, _i1, _i1, _i1, _f2), Outputs)
#: :class:`stochabs_nb._kernels.games.FeedbackTables` with the kernels' dtypes
TABLES_TYPE = types.NamedTuple(
    (_i1, _i2, _i1, types.int64, _f2, types.float64, _i1, _i1, _i1, _i1, types.boolean, types.int64, types.float64),
    FeedbackTables,
)

#: paths advanced together by one ``prange`` iteration (see :func:`open_loop_kernel`)
DEFAULT_BLOCK = 8


@nb.njit
def _block(
    blk,
    f,
    f_rows,
    batched,
    A,
    B,
    sigmas,
    sig_sq,
    sdiag,
    diag,
    scheme,
    x0s,
    N,
    n_sub,
    dt,
    seed,
    first_path,
    dom_lo,
    dom_hi,
    given_dw,
    bs,
    u_seq,
    inputs,
    eta,
    k_lo,
    shape,
    strides,
    l2s,
    is_box,
    letter,
    aut_delta,
    strategy,
    aut_init,
    n_states,
    fine_out,
    samples_out,
    inputs_out,
    uidx_out,
    state_out,
    aut_out,
    flag_step,
    flag_code,
    bad_step,
    bad_x,
):
    """Advance the paths of block ``blk`` over the whole horizon (the body of every kernel).

    Each kernel passes ``None`` for what it does not use, and Numba removes the code that reads it
    when it compiles the kernel (a branch on ``x is None`` of an argument typed ``None`` is pruned):
    ``f``, ``f_rows`` (the drift) in the linear kernels, ``inputs`` ... ``n_states`` (the feedback
    tables but ``aut_init``) in the open-loop kernels.  The nonlinear kernels pass zero ``A``, ``B``
    and the feedback kernels a zero ``u_seq`` of their own (read in branches they never take).

    Simulate ``run.x0s.shape[0]`` paths over ``N`` sampling intervals of ``n_sub`` fine steps.

    Flag codes (first event per path, at sampling index ``flag_step``): 1 = the state left the
    domain (outside the bounding box of D / off the grid), 2 = outside the winning region
    (strategy -1), 3 = the specification automaton rejected (aut_delta -1).  After a flag the
    simulation goes on "best effort": a rejected letter leaves the automaton in its last state, the
    strategy is used wherever it is defined, and the last input is held elsewhere.  Code 4: the state
    became non-finite (NaN or inf) during the interval ``flag_step`` (first flag of the path only); the
    fine step and the state it was taken from go to ``bad_step`` / ``bad_x`` whatever the earlier flags.

    Layout of the hot loop (no allocation, no view creation inside it): one ``prange`` iteration
    advances a block of ``run.block`` paths in lock step.  At each sampling time it draws the Brownian
    increments of the whole interval for every path of the block (each path from its own
    xoshiro256** stream, in stream order) into a small buffer; each fine step then calls the drift
    ``f_rows(X, U, OUT, k)`` once for the block (``batched``), else ``f(x, u, out)`` once per path
    on preallocated scratch vectors (independent evaluations, so the latency of ``sin`` etc. of one
    path overlaps with the next) and applies the scheme's update (linear kernels: ``A x + B u``).
    Every path sees the same floating-point operations in the same order whatever the block, the
    thread count or the position of the path in its block, so results are bit-for-bit reproducible.
    """
    store_fine = fine_out.shape[0] > 0
    use_given_dw = given_dw.shape[0] > 0
    n_paths = x0s.shape[0]
    n = x0s.shape[1]
    m = inputs_out.shape[2]
    p = sigmas.shape[0]
    pp = max(p, 1)
    sqdt = np.sqrt(dt)
    # dt * (sum_i sigma_i^2)_rr: the Milstein correction of the diagonal case, out of the loop
    cdiag = np.empty(n)
    for r in range(n):
        cdiag[r] = dt * sig_sq[r, r]
    cnt = n_sub * p  # Brownian increments per path and sampling interval
    a = blk * bs
    nbk = min(bs, n_paths - a)
    X = np.empty((bs, n))
    dx = np.empty(n)
    FX = np.empty((bs, n))
    Ub = np.zeros((bs, m))
    DW = np.zeros((bs, n_sub * pp))
    xs = np.empty(n)
    us = np.empty(m)
    fs = np.empty(n)
    y = np.empty(n)
    gy = np.empty(n)
    rs = np.empty((bs, 4), np.uint64)
    have = np.zeros(bs, np.bool_)
    spare = np.zeros(bs)
    q_aut = np.full(bs, aut_init, np.int64)
    flagged = np.zeros(bs, np.bool_)
    for b in range(nbk):
        ip = a + b
        for j in range(n):
            X[b, j] = x0s[ip, j]
        s0, s1, s2, s3 = _path_state(seed, first_path + ip)
        rs[b, 0] = s0
        rs[b, 1] = s1
        rs[b, 2] = s2
        rs[b, 3] = s3
        flag_step[ip] = -1
        flag_code[ip] = 0
        bad_step[ip] = -1
        if store_fine:
            for j in range(n):
                fine_out[ip, 0, j] = X[b, j]
    for k in range(N + 1):
        # ---- sampling time k tau: record, flags, feedback lookup (per path) ----
        for b in range(nbk):
            ip = a + b
            for j in range(n):
                xs[j] = X[b, j]
                samples_out[ip, k, j] = xs[j]
            if not flagged[b]:
                for j in range(n):
                    if xs[j] < dom_lo[j] or xs[j] > dom_hi[j]:
                        flagged[b] = True
                        flag_step[ip] = k
                        flag_code[ip] = 1
                        break
            if strategy is not None:
                s = nearest_state(xs, eta, k_lo, shape, strides, l2s, is_box)
                state_out[ip, k] = s
                if s < 0:
                    if not flagged[b]:
                        flagged[b] = True
                        flag_step[ip] = k
                        flag_code[ip] = 1
                    aut_out[ip, k] = -1
                else:
                    q_new = aut_delta[q_aut[b], letter[s]]
                    if q_new < 0:
                        # the specification automaton rejects: record it, keep the last automaton state
                        aut_out[ip, k] = -1
                        if not flagged[b]:
                            flagged[b] = True
                            flag_step[ip] = k
                            flag_code[ip] = 3
                    else:
                        q_aut[b] = q_new
                        aut_out[ip, k] = q_new
                    if k < N:
                        ui = strategy[q_aut[b] * n_states + s]
                        if ui < 0:
                            if not flagged[b]:
                                flagged[b] = True
                                flag_step[ip] = k
                                flag_code[ip] = 2
                        else:
                            uidx_out[ip, k] = ui
                            for j in range(m):
                                Ub[b, j] = inputs[ui, j]
                if k < N and uidx_out[ip, k] < 0 and k > 0:
                    uidx_out[ip, k] = uidx_out[ip, k - 1]  # held input after a flag
            elif k < N:
                for j in range(m):
                    Ub[b, j] = u_seq[k, j]
            if k < N:
                for j in range(m):
                    inputs_out[ip, k, j] = Ub[b, j]
        if k == N:
            break
        # ---- Brownian increments of the interval, per path in stream order (step, component) ----
        if p > 0:
            if use_given_dw:
                for b in range(nbk):
                    for it in range(n_sub):
                        for i in range(p):
                            DW[b, it * p + i] = given_dw[a + b, k * n_sub + it, i]
            else:
                for b in range(nbk):
                    s0 = rs[b, 0]
                    s1 = rs[b, 1]
                    s2 = rs[b, 2]
                    s3 = rs[b, 3]
                    hv = have[b]
                    j = 0
                    if hv:
                        DW[b, 0] = spare[b] * sqdt
                        j = 1
                        hv = False
                    while j + 1 < cnt:
                        z, z2, s0, s1, s2, s3 = _normal_pair(s0, s1, s2, s3)
                        DW[b, j] = z * sqdt
                        DW[b, j + 1] = z2 * sqdt
                        j += 2
                    if j < cnt:
                        z, z2, s0, s1, s2, s3 = _normal_pair(s0, s1, s2, s3)
                        DW[b, j] = z * sqdt
                        spare[b] = z2
                        hv = True
                    rs[b, 0] = s0
                    rs[b, 1] = s1
                    rs[b, 2] = s2
                    rs[b, 3] = s3
                    have[b] = hv
        # ---- the fine steps ----
        fbase = k * n_sub
        for it in range(n_sub):
            if f_rows is not None:
                if batched:
                    f_rows(X, Ub, FX, nbk)  # the drift of every path of the block, one call
            for b in range(nbk):
                # drift * dt
                for j in range(n):
                    xs[j] = X[b, j]
                if f is None:  # the linear kernels (A x + B u)
                    for r in range(n):
                        acc = 0.0
                        for c in range(n):
                            acc += A[r, c] * xs[c]
                        for c in range(m):
                            acc += B[r, c] * Ub[b, c]
                        dx[r] = acc * dt
                elif batched:
                    for r in range(n):
                        dx[r] = FX[b, r] * dt
                else:
                    for j in range(m):
                        us[j] = Ub[b, j]
                    f(xs, us, fs)
                    for r in range(n):
                        dx[r] = fs[r] * dt
                # diffusion
                if p == 0:
                    for r in range(n):
                        X[b, r] = xs[r] + dx[r]
                elif diag:
                    # diagonal sigma_i: G = diag(g), g_r = sum_i dW_i s_ir; Milstein adds
                    # 1/2 (g_r^2 - dt sum_i s_ir^2) x_r
                    for r in range(n):
                        g = 0.0
                        for i in range(p):
                            g += DW[b, it * p + i] * sdiag[i, r]
                        if scheme == 1:
                            X[b, r] = xs[r] + (dx[r] + xs[r] * (g + 0.5 * (g * g - cdiag[r])))
                        else:
                            X[b, r] = xs[r] + (dx[r] + xs[r] * g)
                else:
                    # y = sum_i dW_i sigma_i x
                    for r in range(n):
                        acc = 0.0
                        for i in range(p):
                            si = 0.0
                            for c in range(n):
                                si += sigmas[i, r, c] * xs[c]
                            acc += DW[b, it * p + i] * si
                        y[r] = acc
                    if scheme == 1:
                        # Milstein, commuting sigma_i: + 1/2 (G^2 - dt sum sigma_i^2) x, G = sum dW_i sigma_i
                        for r in range(n):
                            acc = 0.0
                            for i in range(p):
                                si = 0.0
                                for c in range(n):
                                    si += sigmas[i, r, c] * y[c]
                                acc += DW[b, it * p + i] * si
                            corr = 0.0
                            for c in range(n):
                                corr += sig_sq[r, c] * xs[c]
                            gy[r] = 0.5 * (acc - dt * corr)
                        for r in range(n):
                            X[b, r] = xs[r] + (dx[r] + y[r] + gy[r])
                    else:
                        for r in range(n):
                            X[b, r] = xs[r] + (dx[r] + y[r])
                # a non-finite state (the drift returned NaN/inf or raised, or the step overflowed): record it once
                if bad_step[a + b] < 0:
                    for r in range(n):
                        v = X[b, r]
                        if not (v - v == 0.0):
                            ip = a + b
                            bad_step[ip] = fbase + it
                            for j in range(n):
                                bad_x[ip, j] = xs[j]
                            if not flagged[b]:
                                flagged[b] = True
                                flag_step[ip] = k
                                flag_code[ip] = 4
                            break
            if store_fine:
                for b in range(nbk):
                    for j in range(n):
                        fine_out[a + b, fbase + it + 1, j] = X[b, j]


@nb.njit(inline="always")
def _run_open(f, f_rows, batched, A, B, dif, run, u_seq, out):
    """Unpack the bundles (a parallel loop takes no named tuples) and run :func:`_block` over the blocks (open loop)."""
    sigmas, sig_sq, sdiag, diag, scheme = dif.sigmas, dif.sig_sq, dif.sdiag, dif.diag, dif.scheme
    x0s, N, n_sub, dt, seed = run.x0s, run.n_samples, run.n_sub, run.dt, run.seed
    first_path, dom_lo, dom_hi, given_dw = run.first_path, run.dom_lo, run.dom_hi, run.given_dw
    fine_out, samples_out, inputs_out = out.fine, out.samples, out.inputs
    uidx_out, state_out, aut_out, flag_step, flag_code = out.uidx, out.states, out.aut, out.flag_step, out.flag_code
    bad_step, bad_x = out.bad_step, out.bad_x
    bs = max(run.block, 1)
    for blk in nb.prange((x0s.shape[0] + bs - 1) // bs):
        _block(
            np.int64(blk),  # one specialisation: prange's index is uint64 in the parallel body, int64 when typed
            f,
            f_rows,
            batched,
            A,
            B,
            sigmas,
            sig_sq,
            sdiag,
            diag,
            scheme,
            x0s,
            N,
            n_sub,
            dt,
            seed,
            first_path,
            dom_lo,
            dom_hi,
            given_dw,
            bs,
            u_seq,
            None,
            None,
            None,
            None,
            None,
            None,
            None,
            None,
            None,
            None,
            0,
            None,
            fine_out,
            samples_out,
            inputs_out,
            uidx_out,
            state_out,
            aut_out,
            flag_step,
            flag_code,
            bad_step,
            bad_x,
        )


@nb.njit(inline="always")
def _run_feedback(f, f_rows, batched, A, B, dif, run, tb, out):
    """Unpack the bundles and run :func:`_block` over the blocks (state feedback through ``tb``)."""
    sigmas, sig_sq, sdiag, diag, scheme = dif.sigmas, dif.sig_sq, dif.sdiag, dif.diag, dif.scheme
    x0s, N, n_sub, dt, seed = run.x0s, run.n_samples, run.n_sub, run.dt, run.seed
    first_path, dom_lo, dom_hi, given_dw = run.first_path, run.dom_lo, run.dom_hi, run.given_dw
    fine_out, samples_out, inputs_out = out.fine, out.samples, out.inputs
    uidx_out, state_out, aut_out, flag_step, flag_code = out.uidx, out.states, out.aut, out.flag_step, out.flag_code
    bad_step, bad_x = out.bad_step, out.bad_x
    inputs, eta, k_lo, shape, strides = tb.inputs, tb.eta, tb.k_lo, tb.shape, tb.strides
    l2s, is_box, letter, aut_delta = tb.lattice_to_state, tb.is_box, tb.letter_of_state, tb.aut_delta
    strategy, aut_init, n_states = tb.strategy_flat, tb.aut_init, tb.n_states
    u_seq = np.zeros((1, inputs_out.shape[2]))  # read in a branch the feedback kernels never take
    bs = max(run.block, 1)
    for blk in nb.prange((x0s.shape[0] + bs - 1) // bs):
        _block(
            np.int64(blk),  # one specialisation: prange's index is uint64 in the parallel body, int64 when typed
            f,
            f_rows,
            batched,
            A,
            B,
            sigmas,
            sig_sq,
            sdiag,
            diag,
            scheme,
            x0s,
            N,
            n_sub,
            dt,
            seed,
            first_path,
            dom_lo,
            dom_hi,
            given_dw,
            bs,
            u_seq,
            inputs,
            eta,
            k_lo,
            shape,
            strides,
            l2s,
            is_box,
            letter,
            aut_delta,
            strategy,
            aut_init,
            n_states,
            fine_out,
            samples_out,
            inputs_out,
            uidx_out,
            state_out,
            aut_out,
            flag_step,
            flag_code,
            bad_step,
            bad_x,
        )


# The four kernels (compiled, or loaded from Numba's cache, when first used: see ``__getattr__``).
def _open_loop_kernel(f, f_rows, batched, dif, run, u_seq, out):
    """Open loop: ``u_seq[k]`` held on interval ``k``, drift ``f`` (``f_rows`` if ``batched``); see :func:`_block`."""
    n, m = run.x0s.shape[1], out.inputs.shape[2]
    _run_open(f, f_rows, batched, np.zeros((n, n)), np.zeros((n, m)), dif, run, u_seq, out)


def _open_loop_linear_kernel(A, B, dif, run, u_seq, out):
    """Open loop, linear drift ``A x + B u`` (no drift call); see :func:`_block`."""
    _run_open(None, None, False, A, B, dif, run, u_seq, out)


def _feedback_kernel(f, f_rows, batched, dif, run, tb, out):
    """State feedback through the tables ``tb``, drift ``f`` (``f_rows`` if ``batched``); see :func:`_block`."""
    n, m = run.x0s.shape[1], out.inputs.shape[2]
    _run_feedback(f, f_rows, batched, np.zeros((n, n)), np.zeros((n, m)), dif, run, tb, out)


def _feedback_linear_kernel(A, B, dif, run, tb, out):
    """State feedback through the tables ``tb``, linear drift ``A x + B u``; see :func:`_block`."""
    _run_feedback(None, None, False, A, B, dif, run, tb, out)


# The kernels compiled (or loaded from Numba's cache) when first used, not at import (see ``__getattr__``):
# name -> (function, argument types, return type, parallel).  The simulation kernels are serial and ``nogil``:
# stochabs_nb.simulation.integrate runs them over ranges of blocks of paths in Numba's number of threads (every
# path owns its stream and its outputs: the same values bit for bit); ``parallel=True`` cost seconds more of
# compiling on a cold start (the parfor passes) for no speed the threads do not give.
_KERNELS = {
    "zero_drift": (_zero_drift, (_a1d, _a1d, _a1d), types.void, False),
    "zero_rows": (_zero_rows, (_a2, _a2, _a2, types.int64), types.void, False),
    "normals_kernel": (_normals_kernel, (types.uint64, types.int64, _f3), types.void, True),
    "raw_output": (_raw_output, (types.uint64, types.int64, types.int64), types.uint64, False),
    "open_loop_kernel": (
        _open_loop_kernel,
        (DRIFT_TYPE, ROWS_TYPE, types.boolean, DIFFUSION_TYPE, PATHS_TYPE, _f2, OUTPUTS_TYPE),
        types.void,
        False,
    ),
    "open_loop_linear_kernel": (
        _open_loop_linear_kernel,
        (_f2, _f2, DIFFUSION_TYPE, PATHS_TYPE, _f2, OUTPUTS_TYPE),
        types.void,
        False,
    ),
    "feedback_kernel": (
        _feedback_kernel,
        (DRIFT_TYPE, ROWS_TYPE, types.boolean, DIFFUSION_TYPE, PATHS_TYPE, TABLES_TYPE, OUTPUTS_TYPE),
        types.void,
        False,
    ),
    "feedback_linear_kernel": (
        _feedback_linear_kernel,
        (_f2, _f2, DIFFUSION_TYPE, PATHS_TYPE, TABLES_TYPE, OUTPUTS_TYPE),
        types.void,
        False,
    ),
}


def __getattr__(name):
    """Compile (or load from the cache) one of the kernels of ``_KERNELS`` on first use.

    Parameters
    ----------
    name : str
        ``open_loop_kernel``, ``open_loop_linear_kernel``, ``feedback_kernel``, ``feedback_linear_kernel``,
        ``normals_kernel`` (the pre-drawn increments of :func:`stochabs_nb.simulation.gaussian_increments`) or
        ``raw_output`` (the generator's raw outputs, for tests), ``zero_drift`` / ``zero_rows`` (the placeholder
        drifts of the nonlinear kernels where the drift has no row-wise form).

    Returns
    -------
    numba dispatcher
        The kernel, compiled for its explicit signature (``cache=True``; the normals kernel ``parallel=True``, the
        simulation kernels serial and ``nogil``, run in threads by :mod:`stochabs_nb.simulation.integrate`).
    """
    if name not in _KERNELS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    fn, args, ret, parallel = _KERNELS[name]
    k = nb.njit(ret(*args), parallel=parallel, nogil=not parallel, cache=True)(fn)
    globals()[name] = k
    return k
