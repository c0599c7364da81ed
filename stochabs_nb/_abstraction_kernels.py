"""Numba kernels behind :func:`stochabs_nb.abstraction.abstract` (the symbolic model ``S_q(Sigma)``, eq `T2`).

Private module.  Every kernel works on one *chunk* of states ``start .. stop`` of a
:class:`~stochabs_nb.grid.Grid` and runs ``prange`` over the states (or state-input
pairs) of that chunk; there is no Python loop over states.  All kernels are compiled
with ``parallel=True, cache=True``.

Lattice conventions are those of :mod:`stochabs_nb.grid`: state ``s`` of a box grid has
lattice index ``s`` (``state_to_lattice[s]`` for a union), its integer multiples ``k`` are
the C-order unravelling of the lattice index over ``shape`` plus ``k_lo`` and its
coordinates are ``float(k) * eta``; the nearest lattice point of ``y`` is
``k_i = sign(y_i/eta) * floor(|y_i/eta| + 0.5)`` (round half away from zero).  The
kernels repeat these formulas operation for operation, so that the NumPy reference
(``tests/reference_abstraction.py``) agrees bit for bit for linear systems.

Nonlinear drifts and caching
----------------------------
The Dormand--Prince kernels take the drift as a *first-class function* argument of Numba
type ``FunctionType(void(float64[::1], float64[::1], float64[::1]))``, i.e. a jitted
``f_into(x, u, out)`` that writes ``f(x, u)`` into ``out``.  Passing the dispatcher of
``system.drift_numba()`` directly as an argument also compiles (with ``parallel=True``),
but Numba keys such a specialisation on the identity of the dispatcher object, so the
on-disk cache never hits in a new process (measured: ``cache_misses`` on every run, 4-6 s
of compilation each time).  With the explicit function type the kernel is compiled once,
cached on disk, and reused for every drift; only the small ``f_into`` is compiled per
process.  The indirect call costs about 4 ns per evaluation compared with an inlined call
in a bare Euler loop, and nothing measurable inside the Dormand--Prince kernel (3.56 vs
3.53 us per pendulum trajectory on one core).  A closure factory (one kernel per drift)
would not help either: closures are never cached across processes.  The function type is
built in :func:`drift_signature`.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange, types

__all__ = [
    "DRIFT_TYPE", "drift_signature", "linear_nearest_chunk", "linear_flow_chunk", "round_chunk",
    "ball_count", "ball_fill", "get_dp45_grid_kernel", "get_dp45_points_kernel",
    "ST_OK", "ST_STEPS", "ST_NAN", "ST_ESCAPED",
]

#: trajectory status codes of the Dormand--Prince kernels
ST_OK, ST_STEPS, ST_NAN, ST_ESCAPED = 0, 1, 2, 3

_a1 = types.float64[::1]
#: Numba type of the drift argument: ``f_into(x, u, out) -> None``
DRIFT_TYPE = types.FunctionType(types.void(_a1, _a1, _a1))


def drift_signature():
    """The signature ``void(float64[::1], float64[::1], float64[::1])`` to compile ``f_into`` with."""
    return types.void(_a1, _a1, _a1)


# ---------------------------------------------------------------------------------------------
# lattice helpers (inlined by LLVM into the kernels)
# ---------------------------------------------------------------------------------------------
@njit(cache=True)
def _coords(s, is_box, s2l, k_lo, shape, eta, x):
    """Coordinates ``k * eta`` of state ``s`` into ``x`` (grid.points, same operations)."""
    n = x.shape[0]
    lat = s if is_box else s2l[s]
    # C order: last axis fastest; repeated divmod by the strides like Grid.multi_index
    rem = lat
    st = 1
    for i in range(n):
        st *= shape[i]
    for i in range(n):
        st //= shape[i]
        q = rem // st
        rem -= q * st
        x[i] = float(q + k_lo[i]) * eta


@njit(cache=True)
def _nearest(y, eta, k_lo, shape, strides, is_box, l2s):
    """State of the nearest lattice point of ``y`` if it lies in ``[D]_eta``, else -1 (grid.nearest)."""
    n = y.shape[0]
    lat = 0
    for i in range(n):
        q = y[i] / eta
        if not math.isfinite(q):
            return -1
        a = math.floor(abs(q) + 0.5)
        k = a if q >= 0 else -a
        kk = k - k_lo[i]
        if kk < 0 or kk >= shape[i]:
            return -1
        lat += np.int64(kk) * strides[i]
    if is_box:
        return lat
    return l2s[lat]


# ---------------------------------------------------------------------------------------------
# linear systems: exact discretisation xi(tau) = A_d x + B_d u
# ---------------------------------------------------------------------------------------------
@njit(parallel=True, cache=True)
def linear_nearest_chunk(start, stop, is_box, s2l, l2s, k_lo, shape, strides, eta, Ad, C, out):
    """Nearest-grid successors of states ``start..stop`` for every input (fused kernel).

    ``y = A_d x + c_j`` with ``c_j = B_d u_j`` (rows of ``C``), accumulated as
    ``((0 + A_d[i,0] x_0) + A_d[i,1] x_1 + ...) + c_j[i]``; ``out`` is the ``(stop-start, k)``
    block of the successor table.
    """
    n = Ad.shape[0]
    k = C.shape[0]
    m = stop - start
    nblocks = (m + 255) // 256
    for blk in prange(nblocks):
        x = np.empty(n)
        y = np.empty(n)
        for r in range(blk * 256, min(m, blk * 256 + 256)):
            _coords(start + r, is_box, s2l, k_lo, shape, eta, x)
            for j in range(k):
                for i in range(n):
                    acc = 0.0
                    for l in range(n):
                        acc += Ad[i, l] * x[l]
                    y[i] = acc + C[j, i]
                out[r, j] = _nearest(y, eta, k_lo, shape, strides, is_box, l2s)


@njit(parallel=True, cache=True)
def linear_flow_chunk(start, stop, is_box, s2l, k_lo, shape, eta, Ad, C, Y):
    """``Y[r*k + j] = A_d x_{start+r} + c_j`` (same operations as :func:`linear_nearest_chunk`)."""
    n = Ad.shape[0]
    k = C.shape[0]
    for r in prange(stop - start):
        x = np.empty(n)
        _coords(start + r, is_box, s2l, k_lo, shape, eta, x)
        for j in range(k):
            p = r * k + j
            for i in range(n):
                acc = 0.0
                for l in range(n):
                    acc += Ad[i, l] * x[l]
                Y[p, i] = acc + C[j, i]


@njit(parallel=True, cache=True)
def round_chunk(Y, eta, k_lo, shape, strides, is_box, l2s, out):
    """``out[p] = nearest state of Y[p]`` (-1 outside ``[D]_eta`` or for a non-finite row)."""
    for p in prange(Y.shape[0]):
        out[p] = _nearest(Y[p], eta, k_lo, shape, strides, is_box, l2s)


# ---------------------------------------------------------------------------------------------
# successors="all": every lattice point within radius R[p] (inf-norm) of Y[p], CSR
# ---------------------------------------------------------------------------------------------
@njit(cache=True)
def _axis_range(yi, r, eta):
    """Integer interval ``lo..hi`` of the k with ``|yi - float(k)*eta| <= r`` (empty: hi < lo)."""
    q = yi / eta
    c = math.floor(abs(q) + 0.5)
    if q < 0:
        c = -c
    m = int(r / eta) + 2
    lo = np.int64(c) - m
    hi = np.int64(c) + m
    while lo <= hi and abs(yi - float(lo) * eta) > r:
        lo += 1
    while hi >= lo and abs(yi - float(hi) * eta) > r:
        hi -= 1
    return lo, hi


@njit(cache=True)
def _ball(y, r, eta, k_lo, shape, strides, is_box, l2s, row, write):
    """Count (and, if ``write``, write into ``row``) the states within ``r`` of ``y``.

    Returns ``(count_inside, any_outside)``.  Written order: ``-1`` first when some lattice
    point of the ball lies outside ``[D]_eta`` (beyond the bounding lattice or in a hole of a
    union), then the states in ascending order.  A non-finite ``y`` gives the row ``[-1]``.
    """
    n = y.shape[0]
    lo = np.empty(n, np.int64)
    hi = np.empty(n, np.int64)
    for i in range(n):
        if not math.isfinite(y[i]):
            if write:
                row[0] = -1
            return 0, True
        a, b = _axis_range(y[i], r, eta)
        lo[i] = a
        hi[i] = b
        if b < a:
            return 0, False
    cnt = 0
    off = 0
    outside = False
    k = lo.copy()
    for sweep in range(2 if write else 1):
        if sweep == 1:
            if outside:
                row[0] = -1
            off = 1 if outside else 0
            cnt = 0
            for i in range(n):
                k[i] = lo[i]
        while True:
            inside = True
            lat = 0
            for i in range(n):
                kk = k[i] - k_lo[i]
                if kk < 0 or kk >= shape[i]:
                    inside = False
                    break
                lat += kk * strides[i]
            if inside:
                s = lat if is_box else l2s[lat]
                if s < 0:
                    outside = True
                else:
                    if sweep == 1:
                        row[off + cnt] = s
                    cnt += 1
            else:
                outside = True
            # odometer over lo..hi, last axis fastest (C order = ascending states)
            i = n - 1
            while i >= 0:
                k[i] += 1
                if k[i] <= hi[i]:
                    break
                k[i] = lo[i]
                i -= 1
            if i < 0:
                break
    return cnt, outside


@njit(parallel=True, cache=True)
def ball_count(Y, R, eta, k_lo, shape, strides, is_box, l2s, counts):
    """Row lengths of the ``"all"`` relation: states within ``R[p]`` of ``Y[p]`` (+1 for the sink)."""
    dummy = np.empty(1, np.int64)
    for p in prange(Y.shape[0]):
        c, o = _ball(Y[p], R[p], eta, k_lo, shape, strides, is_box, l2s, dummy, False)
        counts[p] = c + (1 if o else 0)


@njit(parallel=True, cache=True)
def ball_fill(Y, R, eta, k_lo, shape, strides, is_box, l2s, indptr, indices):
    """Fill the CSR rows ``indices[indptr[p]:indptr[p+1]]`` (see :func:`_ball` for the order)."""
    for p in prange(Y.shape[0]):
        a = indptr[p]
        b = indptr[p + 1]
        _ball(Y[p], R[p], eta, k_lo, shape, strides, is_box, l2s, indices[a:b], True)


# ---------------------------------------------------------------------------------------------
# nonlinear systems: embedded Dormand--Prince 5(4), per-trajectory error control
# ---------------------------------------------------------------------------------------------
_C2, _C3, _C4, _C5 = 1 / 5, 3 / 10, 4 / 5, 8 / 9
_A21 = 1 / 5
_A31, _A32 = 3 / 40, 9 / 40
_A41, _A42, _A43 = 44 / 45, -56 / 15, 32 / 9
_A51, _A52, _A53, _A54 = 19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729
_A61, _A62, _A63, _A64, _A65 = 9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656
_B1, _B3, _B4, _B5, _B6 = 35 / 384, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84
# b - b_hat (5th-order minus embedded 4th-order weights); the 7th stage is FSAL
_E1, _E3, _E4, _E5, _E6, _E7 = 71 / 57600, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40


@njit(cache=True)
def _dp45(f, x, u, tau, atol, h0, max_steps, escape, y, w):
    """Integrate ``x' = f(x, u)`` over ``[0, tau]`` from ``x``; result in ``y``.

    Error control per step (error per step): a step is accepted when the embedded error
    estimate ``||h sum_i (b_i - b^_i) k_i||_inf <= atol``; the 5th-order solution is
    propagated (local extrapolation), so the estimate bounds the local error of the
    4th-order solution and over-estimates that of the propagated one.  Returns
    ``(status, sum of accepted error estimates, steps tried)``; status ``ST_NAN`` when ``f`` is
    non-finite at the current state, at the trial points of 30 rejections in a row, or
    when the step control gets stuck after meeting non-finite values.  ``w`` is an ``(8, n)``
    work array (stages ``k1..k7`` and one temporary state).
    """
    n = x.shape[0]
    k1 = w[0]
    k2 = w[1]
    k3 = w[2]
    k4 = w[3]
    k5 = w[4]
    k6 = w[5]
    k7 = w[6]
    yt = w[7]
    for i in range(n):
        y[i] = x[i]
    f(y, u, k1)
    for i in range(n):
        if not math.isfinite(k1[i]):
            return ST_NAN, 0.0, 0
    t = 0.0
    h = min(h0, tau)
    errsum = 0.0
    steps = 0
    rejected = False
    nonfinite = 0
    saw_nonfinite = False
    hmin = 1e-13 * tau
    while t < tau:
        last = False
        if t + h >= tau * (1.0 - 1e-15):
            h = tau - t
            last = True
        if steps >= max_steps or h < hmin:
            # stuck: at NaN/inf values of f if any were met, else the tolerance is too tight
            return (ST_NAN if saw_nonfinite else ST_STEPS), errsum, steps
        steps += 1
        for i in range(n):
            yt[i] = y[i] + h * (_A21 * k1[i])
        f(yt, u, k2)
        for i in range(n):
            yt[i] = y[i] + h * (_A31 * k1[i] + _A32 * k2[i])
        f(yt, u, k3)
        for i in range(n):
            yt[i] = y[i] + h * (_A41 * k1[i] + _A42 * k2[i] + _A43 * k3[i])
        f(yt, u, k4)
        for i in range(n):
            yt[i] = y[i] + h * (_A51 * k1[i] + _A52 * k2[i] + _A53 * k3[i] + _A54 * k4[i])
        f(yt, u, k5)
        for i in range(n):
            yt[i] = y[i] + h * (_A61 * k1[i] + _A62 * k2[i] + _A63 * k3[i] + _A64 * k4[i] + _A65 * k5[i])
        f(yt, u, k6)
        for i in range(n):
            yt[i] = y[i] + h * (_B1 * k1[i] + _B3 * k3[i] + _B4 * k4[i] + _B5 * k5[i] + _B6 * k6[i])
        f(yt, u, k7)
        err = 0.0
        finite = True
        for i in range(n):
            e = abs(h * (_E1 * k1[i] + _E3 * k3[i] + _E4 * k4[i] + _E5 * k5[i] + _E6 * k6[i] + _E7 * k7[i]))
            if not math.isfinite(e) or not math.isfinite(yt[i]):
                finite = False
            elif e > err:
                err = e
        if finite and err <= atol:
            # accept: FSAL, k7 = f(y_new) becomes k1
            t = tau if last else t + h
            for i in range(n):
                y[i] = yt[i]
                k1[i] = k7[i]
            errsum += err
            big = 0.0
            for i in range(n):
                if abs(y[i]) > big:
                    big = abs(y[i])
            if big > escape:
                return ST_ESCAPED, errsum, steps
            # step-size control h_new = h * 0.9 (atol / err)^(1/4) in [h / 5, 5 h]; the 1/4 power
            # (two square roots) instead of 1/5 keeps pow() out of the loop (measured: the
            # pendulum build 15% faster for 5% more steps)
            if err * 625.0 < atol * 0.6561:
                fac = 5.0
            else:
                fac = 0.9 * math.sqrt(math.sqrt(atol / err))
                if fac > 5.0:
                    fac = 5.0
            if fac < 0.2:
                fac = 0.2
            hn = h * fac
            if rejected and hn > h:
                hn = h
            rejected = False
            nonfinite = 0
            h = hn
        else:
            if not finite:
                # f non-finite at a trial point: a too-long step into overflow shrinks away
                # within a few rejections; 30 in a row (h / 1e30) means f itself is NaN there
                nonfinite += 1
                saw_nonfinite = True
                if nonfinite >= 30:
                    return ST_NAN, errsum, steps
                h = h * 0.1
            else:
                fac = 0.9 * math.sqrt(math.sqrt(atol / err))
                if fac < 0.2:
                    fac = 0.2
                h = h * fac
            rejected = True
    for i in range(n):
        if not math.isfinite(k1[i]):
            return ST_NAN, errsum, steps
    return ST_OK, errsum, steps


def _dp45_grid_py(f, start, stop, is_box, s2l, k_lo, shape, eta, inputs, tau, atol, h0, max_steps, escape,
                  Y, ERR, STATUS, NSTEPS):
    """Integrate every pair ``(state, input)`` of states ``start..stop``; pair ``p = r*k + j``.

    ``prange`` runs over blocks of 64 pairs so the work buffers are allocated once per block.
    """
    n = Y.shape[1]
    k = inputs.shape[0]
    npairs = (stop - start) * k
    nblocks = (npairs + 63) // 64
    for blk in prange(nblocks):
        x = np.empty(n)
        y = np.empty(n)
        w = np.empty((8, n))
        for p in range(blk * 64, min(npairs, blk * 64 + 64)):
            r = p // k
            j = p - r * k
            _coords(start + r, is_box, s2l, k_lo, shape, eta, x)
            st, e, ns = _dp45(f, x, inputs[j], tau, atol, h0, max_steps, escape, y, w)
            for i in range(n):
                Y[p, i] = y[i] if st != ST_ESCAPED else np.nan
            ERR[p] = e
            STATUS[p] = st
            NSTEPS[p] = ns


def _dp45_points_py(f, X, U, tau, atol, h0, max_steps, escape, Y, ERR, STATUS, NSTEPS):
    """Integrate from explicit points ``X[p]`` under inputs ``U[p]`` (validation, tests)."""
    n = X.shape[1]
    for p in prange(X.shape[0]):
        y = np.empty(n)
        w = np.empty((8, n))
        st, e, ns = _dp45(f, X[p], U[p], tau, atol, h0, max_steps, escape, y, w)
        for i in range(n):
            Y[p, i] = y[i] if st != ST_ESCAPED else np.nan
        ERR[p] = e
        STATUS[p] = st
        NSTEPS[p] = ns


_i64 = types.int64
_f8 = types.float64
_GRID_SIG = types.void(
    DRIFT_TYPE, _i64, _i64, types.boolean, types.int64[::1], types.int64[::1], types.int64[::1], _f8,
    types.float64[:, ::1], _f8, _f8, _f8, _i64, _f8,
    types.float64[:, ::1], types.float64[::1], types.int8[::1], types.int64[::1])
_POINTS_SIG = types.void(
    DRIFT_TYPE, types.float64[:, ::1], types.float64[:, ::1], _f8, _f8, _f8, _i64, _f8,
    types.float64[:, ::1], types.float64[::1], types.int8[::1], types.int64[::1])

_KERNELS = {}


def get_dp45_grid_kernel():
    """The grid Dormand--Prince kernel, compiled (or loaded from the disk cache) on first use."""
    if "grid" not in _KERNELS:
        _KERNELS["grid"] = njit(_GRID_SIG, parallel=True, cache=True)(_dp45_grid_py)
    return _KERNELS["grid"]


def get_dp45_points_kernel():
    """The explicit-points Dormand--Prince kernel, compiled (or loaded from cache) on first use."""
    if "points" not in _KERNELS:
        _KERNELS["points"] = njit(_POINTS_SIG, parallel=True, cache=True)(_dp45_points_py)
    return _KERNELS["points"]
