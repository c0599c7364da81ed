"""Validated bounds on the integration error of the nonlinear abstraction (private).

:func:`stochabs_nb.abstraction.abstract` proves, for every pair, a bound on ``||xibar(tau) - computed||``: over the
cells of a checked region it encloses the exact flow over one step (a-priori enclosure), the Jacobian (hence contraction
rates in a common P-norm), the local error of one Dormand--Prince step (affine Taylor-mode arithmetic, which keeps the
cancellation between the stages that plain intervals lose) and the rounding of a step; the kernels accumulate them
from each pair's own steps.  Method and proofs: docs/integration_error.md.

This module holds the per-cell plan (a-priori enclosures, contraction rates, the local-error and rounding tables);
the interval Taylor arithmetic is in :mod:`stochabs_nb.abstraction._flow_arith`, the affine one in
:mod:`stochabs_nb.abstraction._flow_affine` (both re-exported here); the orchestration is in
:mod:`stochabs_nb.abstraction.nonlinear`.
"""

from __future__ import annotations

import itertools
import math
from fractions import Fraction

import numpy as np
import scipy.linalg as sla
from scipy.optimize import minimize

# moved by concept (every name re-exported here: old imports keep working)
from stochabs_nb.abstraction._flow_affine import (  # noqa: F401
    _a_mag,
    _a_rad,
    _a_rnd,
    _a_add,
    _a_neg,
    _a_sub,
    _a_scale,
    _a_scale_iv,
    _a_mul,
    _a_divk,
    _a_nonlin,
    _AS,
    _aff_box,
    _aff_inputs,
    _aff_flow_coeffs,
    _aff_rk_coeffs,
)
from stochabs_nb.abstraction._flow_arith import (  # noqa: F401
    _LIBM,
    _NotEnclosable,
    _dn,
    _up,
    _i_add,
    _i_sub,
    _i_neg,
    _i_mul,
    _i_sqr,
    _i_scale,
    _i_div,
    _i_divk,
    _i_abs,
    _i_trig,
    _i_exp,
    _i_log,
    _i_sqrt,
    _i_tanh,
    _zero_like,
    _TS,
    _eval_series,
    _UNIT,
    _TRIG_ERR,
    _mag,
    _RE,
    _eval_objects,
    _RK_ORDER,
    _rational_iv,
    _dp_tableau,
)


def _box_ts(lo, hi, order):
    z = np.zeros_like(lo)
    return _TS([(lo, hi)] + [(z, z) for _ in range(order)])


def _flow_coeffs(f, Xlo, Xhi, Ulo, Uhi, order):
    """Interval enclosures of the Taylor coefficients ``x_k = xi^(k)(0) / k!`` (k <= order) of the exact
    solution from any ``x(0)`` in the boxes ``[Xlo, Xhi]`` (shape (n, B)) under inputs in ``[Ulo, Uhi]``."""
    n = Xlo.shape[0]
    coeffs = [[(Xlo[i], Xhi[i])] for i in range(n)]
    m = Ulo.shape[0]
    for k in range(order):
        xs = [_TS(coeffs[i]) for i in range(n)]
        us = [_box_ts(Ulo[j], Uhi[j], k) for j in range(m)]
        F = _eval_series(f, xs, us, n)
        for i in range(n):
            coeffs[i].append(_i_divk(F[i].c[k], k + 1))
    return coeffs


def _rk_coeffs(f, Ylo, Yhi, Ulo, Uhi, hmax, order):
    """Interval enclosures of the Taylor coefficients ``0..order`` in ``theta`` of one Dormand--Prince step
    ``Psi_theta(y)`` from ``y`` in the boxes, expanded at every base point ``theta_0 in [0, hmax]``
    (``hmax = 0``: at ``theta_0 = 0``), and the hulls of the stage points (shape (n, B) each)."""
    A, b = _dp_tableau()
    n, B = Ylo.shape
    m = Ulo.shape[0]
    z = np.zeros(B)
    theta = _TS([(z, z + hmax), (z + 1.0, z + 1.0)] + [(z, z) for _ in range(order - 1)])
    ys = [_box_ts(Ylo[i], Yhi[i], order) for i in range(n)]
    us = [_box_ts(Ulo[j], Uhi[j], order) for j in range(m)]
    ks = []
    zlo, zhi = Ylo.copy(), Yhi.copy()
    for s in range(6):
        if s == 0:
            zs = ys
        else:
            zs = []
            for i in range(n):
                acc = None
                for j, a in enumerate(A[s]):
                    t = _ts_iv_scale(ks[j][i], _rational_iv(a))
                    acc = t if acc is None else acc + t
                zs.append(ys[i] + theta * acc)
            for i in range(n):
                zlo[i] = np.minimum(zlo[i], zs[i].c[0][0])
                zhi[i] = np.maximum(zhi[i], zs[i].c[0][1])
        ks.append(_eval_series(f, zs, us, n))
    psi = []
    for i in range(n):
        acc = None
        for j, bj in enumerate(b):
            if bj == 0:
                continue
            t = _ts_iv_scale(ks[j][i], _rational_iv(bj))
            acc = t if acc is None else acc + t
        psi.append(ys[i] + theta * acc)
    return [p.c for p in psi], (zlo, zhi)


def _ts_iv_scale(ts, iv):
    return _TS([_i_mul(a, iv) for a in ts.c])


def _jacobian_boxes(f, Xlo, Xhi, Ulo, Uhi):
    """Interval Jacobian ``df_i/dx_j`` over each box: arrays ``(n, n, B)`` lo and hi (forward mode, order 1)."""
    n, B = Xlo.shape
    m = Ulo.shape[0]
    Jlo = np.empty((n, n, B))
    Jhi = np.empty((n, n, B))
    z = np.zeros(B)
    for j in range(n):
        xs = [_TS([(Xlo[i], Xhi[i]), (z + (1.0 if i == j else 0.0), z + (1.0 if i == j else 0.0))]) for i in range(n)]
        us = [_box_ts(Ulo[l], Uhi[l], 1) for l in range(m)]
        F = _eval_series(f, xs, us, n)
        for i in range(n):
            Jlo[i, j], Jhi[i, j] = F[i].c[1]
    return Jlo, Jhi


def _drift_boxes(f, Xlo, Xhi, Ulo, Uhi):
    n = Xlo.shape[0]
    F = _eval_series(
        f, [_box_ts(Xlo[i], Xhi[i], 0) for i in range(n)], [_box_ts(Ulo[j], Uhi[j], 0) for j in range(Ulo.shape[0])], n
    )
    return np.array([v.c[0][0] for v in F]), np.array([v.c[0][1] for v in F])


def _picard(f, Slo, Shi, Ulo, Uhi, h, iters=12):
    """A-priori enclosures ``E`` with ``S + [0, h] f(E) subset E`` (then every solution from ``S`` stays in
    ``E`` on ``[0, h]``): ``(Elo, Ehi, ok)`` per box."""
    Flo, Fhi = _drift_boxes(f, Slo, Shi, Ulo, Uhi)
    Elo = _dn(Slo + np.minimum(0.0, h * Flo))
    Ehi = _up(Shi + np.maximum(0.0, h * Fhi))
    w = Ehi - Elo
    Elo, Ehi = Elo - 0.1 * w - 1e-12, Ehi + 0.1 * w + 1e-12
    ok = np.zeros(Slo.shape[1], dtype=bool)
    for _ in range(iters):
        try:
            Flo, Fhi = _drift_boxes(f, Elo, Ehi, Ulo, Uhi)
        except _NotEnclosable:
            raise
        Nlo = _dn(Slo + np.minimum(0.0, _dn(h * Flo)))
        Nhi = _up(Shi + np.maximum(0.0, _up(h * Fhi)))
        inside = np.all((Nlo >= Elo) & (Nhi <= Ehi), axis=0)
        ok |= inside
        # validated boxes keep their (valid) contracted enclosure; the others are widened
        w = Nhi - Nlo
        Elo = np.where(inside, Nlo, np.minimum(Elo, Nlo - 0.2 * w - 1e-12))
        Ehi = np.where(inside, Nhi, np.maximum(Ehi, Nhi + 0.2 * w + 1e-12))
        if np.all(ok):
            break
    return Elo, Ehi, ok


def _sign_vectors(n):
    return np.array([(1.0,) + s for s in itertools.product((-1.0, 1.0), repeat=n - 1)])


def _pnorm_of_box(P, v, S=None):
    """``max ||w||_P`` over ``|w| <= v`` (componentwise): ``sqrt(max_s (s o v)^T P (s o v))``."""
    S = _sign_vectors(P.shape[0]) if S is None else S
    W = S * v[None, :]
    return float(np.sqrt(max(np.max(np.einsum("ki,ij,kj->k", W, P, W)), 0.0)) * (1 + 1e-12))


def _contraction_options(Jlo, Jhi):
    """Rigorous rates ``c`` with ``||d(t)|| <= e^{-c t} ||d(0)||`` for ``d' = J(t) d``, ``J(t)`` in the interval
    matrix ``[Jlo, Jhi]``: ``[("inf", c, None), ("P", c, P)]`` (the P-norm option when an LMI gives one)."""

    n = Jlo.shape[0]
    # infinity-norm logarithmic norm: mu_inf(J) = max_i (J_ii + sum_{j != i} |J_ij|)
    absJ = np.maximum(np.abs(Jlo), np.abs(Jhi))
    mu = max(float(Jhi[i, i]) + float(sum(absJ[i, j] for j in range(n) if j != i)) for i in range(n))
    opts = [("inf", -_up(mu) - 1e-12 * (1.0 + abs(mu)), np.eye(n))]
    free = [(i, j) for i in range(n) for j in range(n) if Jhi[i, j] > Jlo[i, j]]
    if len(free) > 12:
        return opts
    V = np.empty((2 ** len(free), n, n))
    for t, choice in enumerate(itertools.product((0, 1), repeat=len(free))):
        M = Jlo.copy()
        for (i, j), c in zip(free, choice):
            if c:
                M[i, j] = Jhi[i, j]
        V[t] = M
    Jc = 0.5 * (Jlo + Jhi)

    def rate(P):
        Lc = np.linalg.cholesky(P)
        Li = np.linalg.inv(Lc)
        M = -(np.einsum("ij,vjk->vik", P, V))
        M = 0.5 * (M + np.transpose(M, (0, 2, 1)))
        W = np.einsum("ij,vjk,lk->vil", Li, M, Li)
        return float(np.min(np.linalg.eigvalsh(W)[:, 0]))

    def from_params(th):
        L = np.zeros((n, n))
        L[np.tril_indices(n)] = th
        L[np.diag_indices(n)] = np.exp(L[np.diag_indices(n)])
        return L @ L.T

    starts = [np.eye(n)]
    try:
        if np.all(np.linalg.eigvals(Jc).real < 0):
            Pl = sla.solve_continuous_lyapunov(Jc.T, -np.eye(n))
            Pl = 0.5 * (Pl + Pl.T)
            if np.all(np.linalg.eigvalsh(Pl) > 0):
                starts.append(Pl / np.trace(Pl) * n)
    except (np.linalg.LinAlgError, ValueError):
        pass
    best_c, best_P = -np.inf, None
    for P0 in starts:
        L0 = np.linalg.cholesky(P0)
        th0 = L0[np.tril_indices(n)].copy()
        d = np.diag_indices(n)
        Ld = L0.copy()
        Ld[d] = np.log(np.diag(L0))
        th0 = Ld[np.tril_indices(n)]
        try:
            res = minimize(
                lambda th: -rate(from_params(th)),
                th0,
                method="Nelder-Mead",
                options={"maxiter": 60 * n * n, "xatol": 1e-4, "fatol": 1e-7},
            )
            P = from_params(res.x)
        except (np.linalg.LinAlgError, ValueError):
            continue
        P = 0.5 * (P + P.T)
        c = rate(P)
        if c > best_c:
            best_c, best_P = c, P
    if best_P is not None:
        # floating-point eigenvalues: subtract a margin far above their rounding error
        scale = float(np.max(np.abs(V)) * np.max(np.abs(best_P)) / np.min(np.linalg.eigvalsh(best_P)))
        opts.append(("P", best_c - 1e-9 * (1.0 + scale), best_P))
    return opts


def _apriori(f, Slo, Shi, Ulo, Uhi, h, k=4, iters=12):
    """High-order a-priori enclosures (Nedialkov, Jackson and Pryce 2001): boxes ``E`` with
    ``S + sum_{j<k} [0,h]^j x_j(S) + [0,h]^k x_k(E) subset E``; then every solution from ``S`` stays in
    ``E`` on ``[0, h]``.  Returns ``(Elo, Ehi, ok)`` per box (``ok`` False where the test failed)."""
    n, B = Slo.shape
    cS = _flow_coeffs(f, Slo, Shi, Ulo, Uhi, k - 1)
    blo, bhi = Slo.copy(), Shi.copy()
    for i in range(n):
        acc = cS[i][0]
        for j in range(1, k):
            acc = _i_add(acc, _i_mul(cS[i][j], (0.0, _up(h**j))))
        blo[i], bhi[i] = acc
    Tk = (0.0, _up(h**k))
    w = bhi - blo
    Elo, Ehi = blo - 0.5 * w - 1e-9, bhi + 0.5 * w + 1e-9
    ok = np.zeros(B, dtype=bool)
    fin_lo, fin_hi = Elo.copy(), Ehi.copy()
    for _ in range(iters):
        try:
            cE = _flow_coeffs(f, Elo, Ehi, Ulo, Uhi, k)
        except _NotEnclosable:
            # the enclosures grew until the drift overflowed (or left its domain): not validated
            return fin_lo, fin_hi, np.zeros(B, dtype=bool)
        Nlo, Nhi = np.empty_like(Elo), np.empty_like(Ehi)
        for i in range(n):
            Nlo[i], Nhi[i] = _i_add((blo[i], bhi[i]), _i_mul(cE[i][k], Tk))
        inside = np.all((Nlo >= Elo) & (Nhi <= Ehi), axis=0) & ~ok
        fin_lo[:, inside] = Nlo[:, inside]
        fin_hi[:, inside] = Nhi[:, inside]
        ok |= inside
        if np.all(ok):
            break
        w = Nhi - Nlo
        Elo = np.where(ok, fin_lo, np.minimum(Elo, Nlo - 0.3 * w - 1e-9))
        Ehi = np.where(ok, fin_hi, np.maximum(Ehi, Nhi + 0.3 * w + 1e-9))
    return fin_lo, fin_hi, ok


def _partition(lo, hi, counts):
    """Sub-boxes of the box ``[lo, hi]`` (``counts[i]`` pieces along axis i): ``(Slo, Shi)`` of shape (n, B)."""
    axes = [np.linspace(l, h, c + 1) for l, h, c in zip(lo, hi, counts)]
    grids_lo = np.meshgrid(*[a[:-1] for a in axes], indexing="ij")
    grids_hi = np.meshgrid(*[a[1:] for a in axes], indexing="ij")
    Slo = np.array([g.reshape(-1) for g in grids_lo])
    Shi = np.array([g.reshape(-1) for g in grids_hi])
    # neighbouring pieces share their faces exactly (same linspace values), so they cover [lo, hi]
    return Slo, Shi


def _input_boxes(U):
    """Boxes covering the inputs ``U`` (k, m): each input itself for k <= 8, else a split of their hull."""
    if U.shape[1] == 0:
        return np.zeros((0, 1)), np.zeros((0, 1))
    if U.shape[0] <= 8:
        return U.T.copy(), U.T.copy()
    lo, hi = U.min(axis=0), U.max(axis=0)
    counts = [4 if h > l else 1 for l, h in zip(lo, hi)]
    while np.prod(counts) > 16:
        counts[int(np.argmax(counts))] //= 2
    return _partition(lo, hi, counts)


#: Taylor order of the local-error table: the powers h^6 .. h^(_TAB_ORDER - 1) get the affine
#: coefficients of Psi - Phi at theta = 0, h^_TAB_ORDER the Lagrange remainder over theta in [0, hmax]
_TAB_ORDER = 8
#: table cells per axis of the region, by state dimension
_CELLS = {1: 128, 2: 16, 3: 6, 4: 4}

#: the largest (estimated) working memory of one validated plan; above it the cells per axis are reduced (a coarser
#: table is still a bound), and a plan that does not fit with one cell is not built (the error is then an estimate)
PLAN_MAX_BYTES = 1 << 30


def plan_bytes(n: int, m: int, n_input_boxes: int, cells: int) -> int:
    """Estimated peak working memory (bytes) of :func:`_rigorous_plan` for ``cells`` per axis.

    The interval / affine Taylor series of every (cell, input box) pair (``order + 2`` coefficients, ``n + m + 2``
    noise symbols, a few dozen live temporaries) and the sign vectors of the P-norm (``2^(n-1)`` per pair).

    Parameters
    ----------
    n, m : int
        State and input dimensions.
    n_input_boxes : int
        Boxes covering the inputs (:func:`_input_boxes`).
    cells : int
        Cells per axis.

    Returns
    -------
    int
        Bytes (a Python int; nothing allocated).
    """
    boxes = int(cells) ** int(n) * max(1, int(n_input_boxes))
    series = boxes * n * (n + m + 2) * (_TAB_ORDER + 2) * 8 * 48
    signs = boxes * (1 << max(n - 1, 0)) * n * 8 * 3
    return int(series + signs)


def fit_cells(n: int, m: int, n_input_boxes: int, cells: int):
    """The most cells per axis (at most ``cells``) whose plan fits :data:`PLAN_MAX_BYTES`, or None.

    Parameters
    ----------
    n, m, n_input_boxes, cells : int
        As for :func:`plan_bytes`.

    Returns
    -------
    int or None
        Cells per axis; None when even one cell does not fit.
    """
    c = int(cells)
    while c > 1 and plan_bytes(n, m, n_input_boxes, c) > PLAN_MAX_BYTES:
        c -= 1
    return c if plan_bytes(n, m, n_input_boxes, c) <= PLAN_MAX_BYTES else None


def _pnorm_rows(P, V):
    """``max ||w||_P`` over ``|w| <= V[r]`` for every row ``r`` of ``V`` (rows: componentwise bounds)."""
    S = _sign_vectors(P.shape[0])
    W = S[None, :, :] * V[:, None, :]
    q = np.einsum("rki,ij,rkj->rk", W, P, W)
    return _up(np.sqrt(np.maximum(q.max(axis=1), 0.0)) * (1 + 1e-12))


def _rigorous_plan(f, n, U, Rlo, Rhi, hmax, bcap, tau, cells=None):
    """The data of the rigorous integration-error bound (method: docs/integration_error.md).

    Parameters
    ----------
    f : callable
        The drift ``f(x, u)`` (evaluated on interval / affine Taylor objects).
    n : int
    U : (k, m) array
        The inputs ``U_q``.
    Rlo, Rhi : (n,) arrays
        The region every computed state ``y_k`` must stay in (checked by the kernels).
    hmax : float
        Largest step.
    bcap : float
        Largest error bound allowed at any step (the cells are inflated by it).
    tau : float

    Returns
    -------
    dict
        ``ok`` (False: the a-priori enclosures failed, retry with a smaller ``hmax``), the
        contraction rate ``c`` and norm (``P``, ``conv_out``), the table ``tab`` (input boxes, cells,
        powers) of P-norm local-error coefficients, ``inbox`` (input box of every input), ``nurho``
        (rounding per step), ``M`` (speed bound), ``cells``.

    Raises
    ------
    _NotEnclosable
        The drift uses an operation the arithmetic does not enclose.
    """
    A, b = _dp_tableau()
    N = _TAB_ORDER
    nc = cells or _CELLS.get(n, 3)
    Rlo = np.asarray(Rlo, dtype=float)
    Rhi = np.asarray(Rhi, dtype=float)
    # input boxes: each input itself (k <= 8) or a split of the hull; inbox[j] = box of input j
    Ulo, Uhi = _input_boxes(U)
    Bu = max(Ulo.shape[1], 1)
    if U.shape[1] == 0:
        inbox = np.zeros(U.shape[0], dtype=np.int64)
    else:
        inside = np.all((U[:, :, None] >= Ulo[None, :, :]) & (U[:, :, None] <= Uhi[None, :, :]), axis=1)
        inbox = np.argmax(inside, axis=1).astype(np.int64)
    # cells of the region, slightly overlapping (the kernels' cell index may round across a face)
    Cl, Ch = _partition(Rlo, Rhi, [nc] * n)
    w = (Rhi - Rlo)[:, None] / nc
    Cl, Ch = _dn(Cl - 1e-6 * w), _up(Ch + 1e-6 * w)
    Bx = Cl.shape[1]
    Ylo, Yhi = np.repeat(Cl, Bu, axis=1), np.repeat(Ch, Bu, axis=1)  # pair (cell, input box) = cell * Bu + ib
    ulo = np.tile(Ulo, (1, Bx)) if U.shape[1] else np.zeros((0, Bx * Bu))
    uhi = np.tile(Uhi, (1, Bx)) if U.shape[1] else np.zeros((0, Bx * Bu))
    # a-priori enclosures of every exact trajectory from within bcap of a cell, over [0, hmax]
    Slo, Shi = _dn(Ylo - bcap), _up(Yhi + bcap)
    Elo, Ehi, ok = _apriori(f, Slo, Shi, ulo, uhi, hmax)
    if not np.all(ok):
        return {"ok": False, "failed": int(np.count_nonzero(~ok)), "boxes": int(ok.size)}
    Flo, Fhi = _drift_boxes(f, Elo, Ehi, ulo, uhi)
    M = float(np.max(np.maximum(np.abs(Flo), np.abs(Fhi))))
    Jlo, Jhi = _jacobian_boxes(f, Elo, Ehi, ulo, uhi)
    JL, JH = Jlo.min(axis=2), Jhi.max(axis=2)
    # local error coefficients, componentwise: |Psi_j - Phi_j| (j = 6 .. N-1) and the order-N remainder
    cps = _aff_rk_coeffs(f, Ylo, Yhi, ulo, uhi, N - 1)
    cph = _aff_flow_coeffs(f, Ylo, Yhi, ulo, uhi, N - 1)
    D = np.array([[_a_mag(_a_sub(cps[i][j], cph[i][j])) for i in range(n)] for j in range(_RK_ORDER + 1, N)])
    cpsN = _aff_rk_coeffs(f, Ylo, Yhi, ulo, uhi, N, hmax=hmax)
    cphN = _aff_flow_coeffs(f, Elo, Ehi, ulo, uhi, N)
    RN = np.array([_up(_a_mag(cpsN[i][N]) + _a_mag(cphN[i][N])) for i in range(n)])
    comp = np.concatenate([D, RN[None]], axis=0)  # (powers, n, boxes): componentwise bounds
    # rounding of one step (inf-norm): drift evaluation over the stage hulls, then the stage recursion
    cst, (zlo, zhi) = _rk_coeffs(f, Ylo, Yhi, ulo, uhi, hmax, 0)
    zlo, zhi = _dn(np.minimum(zlo, Slo)), _up(np.maximum(zhi, Shi))
    Fz = _eval_objects(
        f,
        [_RE((zlo[i], zhi[i]), np.zeros(zlo.shape[1])) for i in range(n)],
        [_RE((ulo[j], uhi[j]), np.zeros(zlo.shape[1])) for j in range(ulo.shape[0])],
        n,
    )
    dfl = float(max(np.max(v.e) for v in Fz))
    Kmax = float(max(np.max(_mag(v.v)) for v in Fz))
    Jzl, Jzh = _jacobian_boxes(f, zlo, zhi, ulo, uhi)
    L = float(np.max(np.sum(np.maximum(np.abs(Jzl), np.abs(Jzh)), axis=1)))
    Ymax = float(np.max(np.maximum(np.abs(zlo), np.abs(zhi))))
    gam = 10 * _UNIT / (1 - 10 * _UNIT)
    h = hmax
    dk = [dfl]
    for s in range(1, 6):
        sa = sum(abs(float(a)) for a in A[s])
        dz = h * sum(abs(float(a)) * dk[j] for j, a in enumerate(A[s])) + gam * (Ymax + h * sa * (Kmax + max(dk)))
        dk.append(dfl + L * dz)
    sb = sum(abs(float(x)) for x in b)
    rho = float(
        _up(
            (h * sum(abs(float(x)) * dk[j] for j, x in enumerate(b)) + gam * (Ymax + h * sb * (Kmax + max(dk))))
            * (1 + 1e-6)
        )
    )
    # the norm: the P-norm of a contraction LMI or the infinity norm, whichever bounds the table better
    best = None
    for name, c, P in _contraction_options(JL, JH):
        if name == "P":
            conv_out = float(np.sqrt(np.max(np.diag(np.linalg.inv(P))))) * (1 + 1e-9)
            tab = np.stack([_pnorm_rows(P, comp[j].T) for j in range(comp.shape[0])], axis=1)  # (boxes, powers)
            nurho = float(_pnorm_rows(P, np.full((1, n), rho))[0])
        else:
            conv_out = 1.0
            tab = np.max(comp, axis=1).T.copy()
            nurho = rho
        hs = np.array([h**j for j in range(_RK_ORDER + 1, N + 1)])
        growth = math.exp(min(max(-c, 0.0) * tau, 700.0))  # capped: a huge tau must not overflow
        score = conv_out * float(np.median(tab @ hs)) * growth
        if best is None or score < best["score"]:
            best = dict(name=name, c=float(c), P=P, conv_out=conv_out, tab=tab, nurho=nurho, score=score)
    tab = best.pop("tab")
    crate = _cell_rates(best["name"], best["P"], Jlo, Jhi, best["c"])
    tab = np.concatenate([tab, crate[:, None]], axis=1)
    # (cell, input box) -> [input box, cell, power] (the last column: the cell's contraction rate)
    tab = np.ascontiguousarray(tab.reshape(Bx, Bu, -1).transpose(1, 0, 2))
    return dict(
        ok=True,
        hmax=float(hmax),
        bcap=float(bcap),
        Rlo=Rlo,
        Rhi=Rhi,
        cells=int(nc),
        tab=tab,
        inbox=inbox,
        M=M,
        rho=rho,
        L=L,
        drift_rounding=dfl,
        J=(JL, JH),
        boxes=int(Ylo.shape[1]),
        p0=_RK_ORDER + 1,
        n_powers=int(tab.shape[2]) - 1,
        **best,
    )


def _cell_rates(name, P, Jlo, Jhi, c_hull):
    """Contraction rate of every box in the chosen norm (``Jlo``, ``Jhi``: (n, n, B) interval Jacobians):
    ``min`` over the vertices of the box's interval matrix (P-norm) or the box's mu_inf; never below
    the hull's rate ``c_hull``."""
    n, _, B = Jlo.shape
    if name != "P":
        absJ = np.maximum(np.abs(Jlo), np.abs(Jhi))
        off = np.sum(absJ, axis=1) - np.abs(np.diagonal(absJ, axis1=0, axis2=1).T)
        mu = np.max(np.diagonal(Jhi, axis1=0, axis2=1).T + off, axis=0)
        return np.maximum(-_up(mu) - 1e-12 * (1.0 + np.abs(mu)), c_hull)
    free = [(i, j) for i in range(n) for j in range(n) if np.any(Jhi[i, j] > Jlo[i, j])]
    if len(free) > 8:
        return np.full(B, c_hull)
    Li = np.linalg.inv(np.linalg.cholesky(P))
    rate = np.full(B, np.inf)
    scale = 0.0
    for choice in itertools.product((0, 1), repeat=len(free)):
        V = np.transpose(Jlo, (2, 0, 1)).copy()
        for (i, j), ch in zip(free, choice):
            if ch:
                V[:, i, j] = Jhi[i, j]
        M = -np.einsum("ij,bjk->bik", P, V)
        M = 0.5 * (M + np.transpose(M, (0, 2, 1)))
        W = np.einsum("ij,bjk,lk->bil", Li, M, Li)
        rate = np.minimum(rate, np.linalg.eigvalsh(W)[:, 0])
        scale = max(scale, float(np.max(np.abs(V))))
    scale *= float(np.max(np.abs(P)) / np.min(np.linalg.eigvalsh(P)))
    return np.maximum(rate - 1e-9 * (1.0 + scale), c_hull)


def _rig_vector(plan, shift=0.0):
    """The kernels' ``rig`` parameter vector (layout ``_abstraction_kernels.RIG_FIELDS``)."""
    if plan is None:
        return np.array([0.0, np.inf, 0.0, 0.0, 1.0, np.inf, 0.0, 0.0, 1.0, 0.0, 6.0, 0.0])
    return np.array(
        [
            1.0,
            plan["hmax"],
            plan["c"],
            plan["nurho"],
            plan["conv_out"],
            plan["bcap"],
            float(plan["n_powers"]),
            plan["M"],
            float(plan["cells"]),
            0.0,
            float(plan["p0"]),
            float(shift),
        ]
    )


def _step_tables(plan, H):
    """Per-step tables ``TS[ib, s, cell] = sum_j tab[ib, cell, j] H[s]^(p0 + j)`` and
    ``EXC[ib, s, cell] = e^{-c_cell H[s]}`` (rounded up)."""
    tab = plan["tab"]
    npw = plan["n_powers"]
    pw = np.array([[float(h) ** (plan["p0"] + j) for j in range(npw)] for h in H])  # (steps, powers)
    TS = _up(np.einsum("bcj,sj->bsc", tab[:, :, :npw], pw) * (1 + 1e-12))
    EXC = _up(np.exp(-tab[:, :, npw][:, None, :] * np.asarray(H, dtype=float)[None, :, None]) * (1 + 4 * _UNIT))
    return np.ascontiguousarray(TS), np.ascontiguousarray(EXC)


def _time_shift(plan, H, tau):
    """``M (|sum H - tau| + 2 u tau)``: the exact time of the lock-step sequence differs from tau by rounding."""
    d = abs(float(sum(Fraction(float(h)) for h in H) - Fraction(float(tau))))
    return float(_up(plan["M"] * (2.0 * d + 2.0 * _UNIT * tau)))
