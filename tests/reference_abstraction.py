"""Straightforward NumPy reference for the symbolic model S_q(Sigma) (eq `T2`).

Used by ``tests/test_abstraction.py`` (correctness, the kernels' primitives included: lattice
coordinates and rounding, the Dormand--Prince step and step controller) and
``benchmarks/bench_abstraction.py`` (the vectorised NumPy baseline).  Nothing here uses Numba or
the toolkit's kernels; the only toolkit pieces used are the grid (``Grid.points`` / ``Grid.nearest``) and the system's
``drift_batch``.

* linear systems: ``expm`` of the augmented matrix ``[[A, B], [0, 0]] tau`` and rounding;
  the sums ``A_d x + B_d u`` are accumulated term by term in the same order as the kernels
  (``((0 + a_i0 x_0) + a_i1 x_1 + ...) + c_i``), so the results agree bit for bit;
* nonlinear systems: a vectorised fixed-step classical RK4 (all points in lock step) and
  SciPy's ``solve_ivp`` (DOP853, ``rtol=1e-10``) point by point.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from stochabs_nb.grid import GRID_TOL


def discretise(A, B, tau):
    """``(A_d, B_d)`` from ``expm([[A, B], [0, 0]] * tau)``."""
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = expm(M * tau)
    return np.ascontiguousarray(E[:n, :n]), np.ascontiguousarray(E[:n, n:])


def input_offsets(Bd, inputs):
    """``C[j] = B_d u_j``, accumulated column by column from zero."""
    inputs = np.atleast_2d(np.asarray(inputs, dtype=float))
    C = np.zeros((inputs.shape[0], Bd.shape[0]))
    for l in range(inputs.shape[1]):
        C = C + Bd[:, l][None, :] * inputs[:, l][:, None]
    return C


def linear_flow(grid, Ad, C, states=None):
    """``Y[s, j] = A_d x_s + c_j`` of shape ``(len(states), k, n)``."""
    X = grid.points(states)
    n = X.shape[1]
    acc = np.zeros((X.shape[0], n))
    for i in range(n):
        for l in range(n):
            acc[:, i] = acc[:, i] + Ad[i, l] * X[:, l]
    return acc[:, None, :] + C[None, :, :]


def nearest(grid, Y):
    """Nearest-state table of flows ``Y`` (shape ``(N, k, n)``), -1 outside ``[D]_eta``."""
    N, k, n = Y.shape
    return grid.nearest(Y.reshape(-1, n)).reshape(N, k)


def linear_successors(system, grid, tau, inputs, chunk=1 << 16):
    """The successor table of a linear system, chunk by chunk (vectorised NumPy)."""
    Ad, Bd = discretise(system.A, system.B, tau)
    C = input_offsets(Bd, inputs)
    out = np.empty((grid.n_states, C.shape[0]), dtype=np.int64)
    for a in range(0, grid.n_states, chunk):
        b = min(a + chunk, grid.n_states)
        out[a:b] = nearest(grid, linear_flow(grid, Ad, C, np.arange(a, b)))
    return out


def rk4_flow(system, X, U, tau, steps):
    """Vectorised classical RK4 with ``steps`` fixed steps from every row of ``X`` (inputs ``U``)."""
    Y = np.array(X, dtype=float)
    U = np.broadcast_to(np.atleast_2d(np.asarray(U, dtype=float)), (Y.shape[0], system.m))
    h = tau / steps
    f = system.drift_batch
    for _ in range(steps):
        k1 = f(Y, U)
        k2 = f(Y + 0.5 * h * k1, U)
        k3 = f(Y + 0.5 * h * k2, U)
        k4 = f(Y + h * k3, U)
        Y = Y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return Y


def ivp_flow(system, X, U, tau, rtol=1e-10, atol=1e-12):
    """``xi_bar(tau)`` point by point with ``solve_ivp`` (DOP853)."""
    X = np.atleast_2d(np.asarray(X, dtype=float))
    U = np.broadcast_to(np.atleast_2d(np.asarray(U, dtype=float)), (X.shape[0], system.m))
    out = np.empty_like(X)
    for p, (x, u) in enumerate(zip(X, U)):
        sol = solve_ivp(lambda t, y, u=u: system.f(y, u), (0.0, tau), x, method="DOP853", rtol=rtol, atol=atol)
        out[p] = sol.y[:, -1]
    return out


def nonlinear_pairs(grid, inputs):
    """All pairs ``(x_s, u_j)`` in the pair order ``s * k + j``: ``(X, U)`` of shapes ``(N k, n)``, ``(N k, m)``."""
    P = grid.points()
    k = inputs.shape[0]
    return np.repeat(P, k, axis=0), np.tile(inputs, (grid.n_states, 1))


def boundary_distance(Y, eta):
    """Inf-norm distance of each row of ``Y`` to the nearest cell boundary ``(k + 1/2) eta``."""
    q = np.asarray(Y) / eta
    frac = np.abs(np.abs(q) - np.floor(np.abs(q)) - 0.5)
    return eta * np.min(frac, axis=-1)


def ball_rows(grid, Y, R):
    """The ``"all"`` relation, brute force: for each row ``Y[p]`` the states within ``R[p]``.

    Returns a list of integer lists: ``-1`` first when a lattice point of the ball is not in
    ``[D]_eta``, then the states in ascending order.
    """
    eta = grid.eta
    rows = []
    for y, r in zip(np.atleast_2d(Y), np.broadcast_to(R, (len(Y),))):
        if not np.all(np.isfinite(y)):
            rows.append([-1])
            continue
        axes = []
        for yi in y:
            c = int(np.round(yi / eta))
            m = int(r / eta) + 3
            axes.append([kk for kk in range(c - m, c + m + 1) if abs(yi - float(kk) * eta) <= r])
        mesh = np.array(np.meshgrid(*axes, indexing="ij")).reshape(len(y), -1).T
        states = grid.nearest(mesh.astype(float) * eta) if mesh.size else np.zeros(0, dtype=np.int64)
        row = sorted(int(s) for s in states if s >= 0)
        if np.any(states < 0):
            row = [-1] + row
        rows.append(row)
    return rows


def default_radius(eta):
    """Radius of the ``"all"`` rows for an exact flow: ``eta`` with the grid tolerance."""
    return eta * (1.0 + GRID_TOL)


_DP_A = (
    (),
    (1 / 5,),
    (3 / 40, 9 / 40),
    (44 / 45, -56 / 15, 32 / 9),
    (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
    (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
    (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84),
)
_DP_E = np.array([71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40])


def dp45_numpy(system, X, U, tau, atol, h0):
    """Dormand--Prince 5(4) with per-trajectory error control, vectorised over the trajectories.

    The straightforward NumPy port of the toolkit's kernel (same tableau, same acceptance
    test ``err <= atol`` per step, elementary step-size control): every iteration advances
    all unfinished trajectories by one trial step of their own size.  Returns ``(Y, err_sum)``.
    """
    Y = np.array(X, dtype=float)
    U = np.broadcast_to(np.atleast_2d(np.asarray(U, dtype=float)), (Y.shape[0], system.m))
    P = Y.shape[0]
    f = system.drift_batch
    t = np.zeros(P)
    h = np.full(P, float(h0))
    K1 = f(Y, U)
    E = np.zeros(P)
    act = np.arange(P)
    while act.size:
        y, u, k1 = Y[act], U[act], K1[act]
        hh = np.minimum(h[act], tau - t[act])[:, None]
        ks = [k1]
        for row in _DP_A[1:]:
            yt = y + hh * sum(a * kk for a, kk in zip(row, ks) if a != 0.0)
            ks.append(f(yt, u))
        ynew = yt  # the last row is the 5th-order solution, ks[6] = f(ynew)
        err = np.max(np.abs(hh * sum(e * kk for e, kk in zip(_DP_E, ks) if e != 0.0)), axis=1)
        ok = err <= atol
        idx = act[ok]
        Y[idx] = ynew[ok]
        K1[idx] = ks[6][ok]
        t[idx] = t[idx] + hh[ok, 0]
        E[idx] += err[ok]
        with np.errstate(divide="ignore"):
            fac = np.where(err > 0, 0.9 * (atol / err) ** 0.2, 5.0)
        h[act] = hh[:, 0] * np.clip(fac, 0.2, 5.0)
        done = t[act] >= tau * (1 - 1e-15)
        act = act[~done]
    return Y, E


# ------------------------------------------------------------------------------------------------
# the kernels' primitives, written from their conventions (stochabs_nb._kernels.lattice / .flow)
# ------------------------------------------------------------------------------------------------
def lattice_points(states, k_lo, shape, eta, is_box=True, s2l=None):
    """Coordinates ``(k_lo + unravel(lat)) * eta`` of ``states`` (C order; ``lat = s2l[s]`` for a union)."""
    states = np.asarray(states, dtype=np.int64)
    lat = states if is_box else np.asarray(s2l)[states]
    idx = np.stack(np.unravel_index(lat, tuple(int(s) for s in shape)), axis=1)
    return (idx + np.asarray(k_lo, dtype=np.int64)).astype(float) * eta


def lattice_nearest(Y, eta, k_lo, shape, is_box=True, l2s=None):
    """State of the nearest lattice point ``sign(q) floor(|q| + 1/2)``, ``q = y / eta``, or -1 (outside, non-finite)."""
    Y = np.atleast_2d(np.asarray(Y, dtype=float))
    k_lo = np.asarray(k_lo, dtype=np.int64)
    shape = np.asarray(shape, dtype=np.int64)
    with np.errstate(invalid="ignore", over="ignore"):
        q = Y / eta
        finite = np.all(np.isfinite(q), axis=1)
        a = np.floor(np.abs(q) + 0.5)
        k = np.where(q >= 0, a, -a) - k_lo
        inside = finite & np.all((k >= 0) & (k < shape), axis=1)
    kk = np.where(inside[:, None], k, 0).astype(np.int64)
    strides = np.array([int(np.prod(shape[i + 1 :])) for i in range(len(shape))], dtype=np.int64)
    lat = (kk * strides).sum(axis=1)
    s = lat if is_box else np.asarray(l2s)[lat]
    return np.where(inside, s, -1)


def dp45_accept_factor(err, atol):
    """Step-size factor after an accepted step: ``0.9 (atol / err)^(1/4)`` in ``[0.2, 5]`` (5 where it exceeds 5)."""
    err = np.asarray(err, dtype=float)
    with np.errstate(divide="ignore"):
        fac = np.clip(0.9 * np.sqrt(np.sqrt(atol / err)), 0.2, 5.0)
    return np.where(err * 625.0 < atol * 0.6561, 5.0, fac)


def dp45_reject_factor(err, atol):
    """Step-size factor after a rejected step: ``max(0.2, 0.9 (atol / err)^(1/4))``."""
    return np.maximum(0.2, 0.9 * np.sqrt(np.sqrt(atol / np.asarray(err, dtype=float))))


def dp45_step(system, X, U, h):
    """One Dormand--Prince 5(4) step of size ``h`` from every row of ``X``: ``(5th-order solution, error estimate)``."""
    y = np.array(X, dtype=float)
    u = np.broadcast_to(np.atleast_2d(np.asarray(U, dtype=float)), (y.shape[0], system.m))
    f = system.drift_batch
    ks = [f(y, u)]
    for row in _DP_A[1:]:
        yt = y + h * sum(a * kk for a, kk in zip(row, ks) if a != 0.0)
        ks.append(f(yt, u))
    err = np.max(np.abs(h * sum(e * kk for e, kk in zip(_DP_E, ks) if e != 0.0)), axis=1)
    return yt, err
