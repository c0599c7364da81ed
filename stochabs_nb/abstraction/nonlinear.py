"""Nonlinear systems: Dormand--Prince 5(4) over the grid with a rigorous bound of every pair's integration error.

A build (:func:`build_nonlinear`) sets up (:func:`_nonlinear_setup`) a pilot step, the lock-step sequence shared by
blocks of 64 states (:func:`_pilot_fixed`), the validated region and per-cell table of the bound
(:func:`_rigorous_for`, arithmetic in :mod:`._flow_enclosure`); it then runs the lock-step kernel chunk by chunk,
the adaptive kernel for the pairs it flags, sends pairs that left the region to the sink, validates an estimate
a posteriori when the drift is outside the interval arithmetic (:func:`_validate_flow`) and builds the CSR relation
for ``successors="all"``.  :func:`validated_flow` and :func:`flow_points` expose the same integrators on explicit
points.  docs/integration_error.md.
"""

from __future__ import annotations

import hashlib
import math
import time

import numpy as np

from stochabs_nb._kernels import abstraction as _k
from stochabs_nb._kernels import flow as _flow
from stochabs_nb.abstraction._flow_enclosure import (
    _CELLS,
    _input_boxes,
    _NotEnclosable,
    _rig_vector,
    _rigorous_plan,
    _step_tables,
    _time_shift,
)
from stochabs_nb.abstraction._flow_enclosure import PLAN_MAX_BYTES as _PLAN_MAX_BYTES
from stochabs_nb.abstraction._flow_enclosure import fit_cells as _fit_cells
from stochabs_nb.abstraction._flow_enclosure import plan_bytes as _plan_bytes
from stochabs_nb.abstraction.plan import (
    MAX_STEPS,
    BuildResult,
    LatticeArgs,
    _Chunks,
    check_integration_error,
)
from stochabs_nb.abstraction._failures import (
    _ST_UNSET,
    _drift_raised,
    _fmt,
    _guarded_fixed,
    _refuse_failed,
    _where,
)
from stochabs_nb.analysis import design as _design
from stochabs_nb.core import coerce as _coerce
from stochabs_nb.sets.grid import GRID_TOL
from stochabs_nb.systems.codegen import _sample_points, drift_lanes

__all__ = ["build_nonlinear"]


def __getattr__(name):  # the old home of the explicit-point flows (now stochabs_nb.abstraction.points)
    if name in ("flow_points", "validated_flow"):
        from stochabs_nb.abstraction import points

        return getattr(points, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


_TAU_HINT = "use a smaller tau (the sampling time) or a smaller domain D"


def _tables_bytes(plan, H) -> int:
    """Bytes of the per-step tables ``TS``, ``EXPC`` (:func:`_step_tables`) for the step sequence ``H``."""
    tab = plan["tab"]
    return int(tab.shape[0]) * int(len(H)) * int(tab.shape[1]) * 8 * 3


def _points_array(name, value, n):
    """``value`` as a C-contiguous float64 ``(P, n)`` array (one ``(n,)`` point accepted), naming ``name``."""
    A = _coerce.real_array(name, value, hint=f"{name} must hold points of dimension {n}: shape (P, {n}).")
    if n == 0 or A.size % n or A.ndim > 2 or (A.ndim == 2 and A.shape[1] != n):
        raise _coerce.InputError(f"{name} must have shape (P, {n}) (or ({n},) for one point), got {A.shape}.")
    return np.ascontiguousarray(A.reshape(-1, n))


def build_nonlinear(system, grid, plan, f_into, progress=None, keep_flow=False) -> BuildResult:
    """The successors of a nonlinear system on ``grid x U_q`` (Dormand--Prince 5(4) with the rigorous bound).

    The set-up (:func:`_nonlinear_setup`: pilot step, lock-step sequence, validated region and table), then per
    chunk the lock-step kernel with the adaptive kernel for the pairs it flags (or the adaptive kernel alone),
    the retries of pairs whose running bound passed the cap, the sink for pairs that left the region, the
    validation of an estimate, and for ``successors="all"`` the CSR build with the per-pair radius.

    Parameters
    ----------
    system : NonlinearSystem
        The system.
    grid : Grid
        ``[D]_eta``.
    plan : BuildPlan
        The checked arguments (:func:`~stochabs_nb.abstraction.plan.plan_build`).
    f_into : numba function
        The drift ``f_into(x, u, out)`` (:func:`stochabs_nb.systems.codegen.drift_into`).
    progress : bool or None
        As for :func:`~stochabs_nb.abstraction.abstract`.
    keep_flow : bool
        Return the computed flow and its bound per pair.

    Returns
    -------
    BuildResult
        Successors (and CSR arrays), the largest bound (or estimate), the flow if kept, build statistics.

    Raises
    ------
    ValueError
        A drift that is NaN along a trajectory, a tolerance that cannot be met, or a bound over what the design
        assumes.

    References
    ----------
    Equation (5.1) (``T2``): the transitions of S_q(Sigma) from the noise-free flow xi-bar(tau) at every pair (x_q,
    u_q). Not from the paper: the integration, Dormand--Prince 5(4) (J. R. Dormand and P. J. Prince, J. Comput.
    Appl. Math. 6, 1980), and its rigorous error bound (docs/integration_error.md); the paper takes xi-bar(tau) as
    exact.
    """
    tau, eta, U, successors, rtol, cs = plan.tau, plan.eta, plan.inputs, plan.successors, plan.rtol, plan.chunk_states
    N, k, n = grid.n_states, U.shape[0], system.n
    idt = grid.index_dtype
    la = LatticeArgs(grid)
    is_box, l2s, k_lo, shape, strides = la.is_box, la.l2s, la.k_lo, la.shape, la.strides
    succ = np.empty((N, k), dtype=idt)
    chunks = _Chunks(N, cs, progress, f"S_q({getattr(system, 'name', 'system')})")
    R_base = eta * (1.0 + GRID_TOL)
    indptr = indices = None
    flow = flow_err = None
    with _coerce.numeric(f"The validated integration of the drift over tau={tau:g}", _TAU_HINT):
        ctx = _nonlinear_setup(system, f_into, U, tau, eta, rtol, grid=grid)
    H_fixed, n_fixed = ctx["H"], (0 if ctx["H"] is None else int(ctx["H"].size))
    # the grid's pairs go through the explicit-points kernels, which the set-up compiles anyway (the pilot, the
    # fallbacks): a cold start compiles no grid kernel (each parallel kernel costs seconds of compiling)
    fkern = _grid_lock_step() if n_fixed else None
    rig, rlo, rhi, TAB, INBOX = ctx["rigargs"]
    TS, EXPC = ctx["TS"], ctx["EXPC"]
    atol, escape, h0, f_lanes = ctx["atol"], ctx["escape"], ctx["h0"], ctx["f_lanes"]
    cp = min(cs, N) * k
    Yc = np.empty((cp, n))
    Ec = np.empty(cp)
    Sc = np.empty(cp, dtype=np.int8)
    Nc = np.empty(cp, dtype=np.int64)
    Fc = np.empty(cp, dtype=np.int8)
    keep_all = successors == "all" or keep_flow
    margin = R_base if successors == "all" else 0.5 * eta  # reach of a row beyond the lattice
    cell_lo = k_lo * eta - margin
    cell_hi = (k_lo + shape - 1) * eta + margin
    if keep_all:
        Y_all = np.empty((N * k, n))
        E_all = np.empty(N * k)
    rng = np.random.default_rng(20240611)
    samp = {"X": [], "U": [], "Y": [], "E": []}
    stats = {"err": 0.0, "steps": 0, "escaped": 0, "fallback": 0, "left_region": 0}
    rigorous = ctx["plan"] is not None

    def work(a, b):
        p = (b - a) * k
        if n_fixed:
            # what the grid kernel wrote for a finished pair (a flagged one is recomputed below)
            Sc[:p] = _k.ST_OK
            Nc[:p] = n_fixed
            for off, Xp, Up, jp in _pair_blocks(grid, U, a, b):
                q = off + Xp.shape[0]
                _guarded_fixed(
                    fkern,
                    f_lanes,
                    Xp,
                    Up,
                    H_fixed,
                    atol,
                    escape,
                    Yc[off:q],
                    Ec[off:q],
                    Fc[off:q],
                    rig,
                    rlo,
                    rhi,
                    TS,
                    EXPC,
                    np.ascontiguousarray(INBOX[jp], dtype=np.int64),
                    flags=Fc[off:q],
                )
            fb = np.flatnonzero(Fc[:p])
            if fb.size:
                stats["fallback"] += int(fb.size)
                Yf, Ef, Sf, Nf = _points(
                    f_into,
                    grid.points(a + fb // k),
                    U[fb % k],
                    tau,
                    atol,
                    h0,
                    MAX_STEPS,
                    escape,
                    ctx["rigargs"],
                    fb % k,
                )
                Yc[fb] = Yf
                Ec[fb] = Ef
                Sc[fb] = Sf
                Nc[fb] = Nf
        else:
            for off, Xp, Up, jp in _pair_blocks(grid, U, a, b):
                q = off + Xp.shape[0]
                # a drift that raised is reported by _points (with the state where it happened)
                Yc[off:q], Ec[off:q], Sc[off:q], Nc[off:q] = _grid_adaptive(
                    f_into, Xp, Up, tau, atol, h0, MAX_STEPS, escape, ctx["rigargs"], jp
                )
        st = Sc[:p]
        _refuse_failed(st, a, k, grid, U, atol, rtol, tau, f_into, ctx)
        rb = np.flatnonzero(st == _k.ST_BOUND)
        cap = ctx["rigargs"][0][1]
        for _ in range(4):
            if not rb.size:
                break
            # a pair whose running bound grew past the cap: again with shorter steps
            cap *= 0.5
            rig2 = ctx["rigargs"][0].copy()
            rig2[1] = cap
            Yf, Ef, Sf, Nf = _points(
                f_into,
                grid.points(a + rb // k),
                U[rb % k],
                tau,
                atol,
                h0,
                MAX_STEPS,
                escape,
                (rig2,) + ctx["rigargs"][1:],
                rb % k,
            )
            Yc[rb], Ec[rb], Sc[rb], Nc[rb] = Yf, Ef, Sf, Nf
            rb = rb[Sf == _k.ST_BOUND]
        _refuse_failed(st, a, k, grid, U, atol, rtol, tau, f_into, ctx)  # the retries' statuses too
        if np.any(st == _k.ST_BOUND):
            q = int(np.flatnonzero(st == _k.ST_BOUND)[0])
            check_integration_error(system, eta, successors, max(float(Ec[q]), 2.0 * ctx["allowance"]), True, ctx, rtol)
        # pairs that left the validated region have no bound: their successor is the sink
        # (Y = NaN -> -1), which the synthesis treats as losing
        lr = st == _k.ST_REGION
        if np.any(lr):
            stats["left_region"] += int(np.count_nonzero(lr))
            Ec[:p][lr] = 0.0
        # errors matter only where they could change the successor: trajectories that end
        # farther outside the lattice's cells than their error bound are sinks anyway
        Yp = Yc[:p]
        with np.errstate(invalid="ignore"):
            gap = np.max(np.maximum(np.maximum(cell_lo - Yp, Yp - cell_hi), 0.0), axis=1)
        ok = (st == _k.ST_OK) & (gap <= Ec[:p])
        # a non-finite flow is a sink only when the pair escaped or left the region; anything else is a failure
        # of the drift, never a successor silently rounded to -1
        lost = ~np.all(np.isfinite(Yp), axis=1) & (st != _k.ST_ESCAPED) & (st != _k.ST_REGION)
        if np.any(lost):
            q = int(np.flatnonzero(lost)[0])
            raise ValueError(
                f"The drift gave a non-finite xi_bar(tau) along the trajectory from {_where(grid, U, a, k, q)}; "
                "f must be finite wherever xi_bar goes within tau (check divisions, logs and square roots)."
            )
        stats["escaped"] += int(np.count_nonzero(st == _k.ST_ESCAPED))
        if np.any(ok):
            stats["err"] = max(stats["err"], float(Ec[:p][ok].max()))
        stats["steps"] = max(stats["steps"], int(Nc[:p].max()))
        _k.round_chunk(Yc[:p], eta, k_lo, shape, strides, is_box, l2s, succ[a:b].reshape(-1))
        if not rigorous:
            # validation sample of the estimate: the worst trajectory of the chunk and a few random ones
            okidx = np.flatnonzero(ok)
            if okidx.size:
                pick = np.unique(
                    np.concatenate(
                        [[okidx[np.argmax(Ec[:p][okidx])]], rng.choice(okidx, size=min(8, okidx.size), replace=False)]
                    )
                )
                samp["X"].append(grid.points(a + pick // k))
                samp["U"].append(U[pick % k])
                samp["Y"].append(Yc[pick].copy())
                samp["E"].append(Ec[pick].copy())
        if keep_all:
            Y_all[a * k : b * k] = Yc[:p]
            E_all[a * k : b * k] = Ec[:p]

    chunks.run(work)
    bstats = dict(
        fixed_steps=n_fixed,
        fallback=stats["fallback"],
        pairs=N * k,
        max_steps=stats["steps"],
        left_region=stats["left_region"],
        rigorous=rigorous,
        setup_s=ctx["setup_s"],
        note=ctx["note"],
    )
    if ctx["plan"] is not None:
        bstats.update(
            contraction=ctx["plan"]["c"],
            norm=ctx["plan"]["name"],
            hmax=ctx["plan"]["hmax"],
            region=(ctx["plan"]["Rlo"].tolist(), ctx["plan"]["Rhi"].tolist()),
        )
    if rigorous:
        max_err = float(stats["err"])
    else:
        max_err = _validate_flow(f_into, samp, stats["err"], tau, atol, h0, escape)
    check_integration_error(system, eta, successors, max_err, rigorous, ctx, rtol)
    boxes = None
    if successors == "all" and getattr(plan, "relation", "csr") != "csr":
        from stochabs_nb.abstraction import ranges as _r

        rctx = _r.prepare_range(system, grid, plan)
        codes = np.empty((N, k), dtype=rctx.dtype)
        entries = []

        def work_boxes(a, b):
            ya, yb = a * k, b * k
            entries.append(
                _r.build_range(
                    system,
                    grid,
                    plan,
                    a,
                    b,
                    succ[a:b],
                    codes[a:b],
                    context=rctx,
                    flow=Y_all[ya:yb],
                    flow_error=E_all[ya:yb],
                )
            )

        _Chunks(N, cs, False, "").run(work_boxes)
        boxes = _r.assemble(grid, succ, codes, entries, rctx.bound)
    elif successors == "all":
        R_all = R_base + E_all
        # a row's radius must be finite (the ball's index range is int(r / eta)): a sink row (NaN flow) gets the
        # base radius, and a finite flow with a non-finite bound is refused, never enumerated
        sink = ~np.all(np.isfinite(Y_all), axis=1)
        R_all[sink] = R_base
        if not np.all(np.isfinite(R_all)):
            q = int(np.flatnonzero(~np.isfinite(R_all))[0])
            raise ValueError(
                f"The integration error bound of the trajectory from {_where(grid, U, 0, k, q)} is not finite; "
                f"use a shorter tau (now {tau:g}) or a larger eta."
            )
        cnt = np.empty(N * k, dtype=np.int64)
        _k.ball_count(Y_all, R_all, eta, k_lo, shape, strides, is_box, l2s, cnt)
        indptr = np.zeros(N * k + 1, dtype=np.int64)
        np.cumsum(cnt, out=indptr[1:])
        del cnt
        indices = np.empty(int(indptr[-1]), dtype=idt)
        _k.ball_fill(Y_all, R_all, eta, k_lo, shape, strides, is_box, l2s, indptr, indices)
        del R_all
    if keep_flow:
        flow, flow_err = Y_all, E_all
    if keep_all:
        del Y_all, E_all
    return BuildResult(succ, indptr, indices, float(max_err), bool(rigorous), flow, flow_err, bstats, boxes)


def _grid_lock_step():
    """The lock-step kernel a build runs over the grid's pairs: the explicit-points one (a test stops it)."""
    return _k.get_fixed_points_kernel()


def _grid_adaptive(*args):
    """The adaptive pass over a block of the grid's pairs: :func:`_points` (a test stops it)."""
    return _points(*args)


#: pairs per call of the explicit-points kernels in a build (their points and inputs are materialised per call)
_SUB_PAIRS = 1 << 15


def _pair_blocks(grid, U, a, b):
    """``(offset, X, U_p, j)`` for the pairs ``p = r k + j`` of the states ``a..b``, in blocks of about
    :data:`_SUB_PAIRS` pairs: ``X[p]`` the point of state ``a + r`` (``Grid.points``, the same operations as the
    kernels' ``coords``), ``U_p[p] = U[j]``, ``offset`` the first pair's index within the chunk."""
    k = U.shape[0]
    step = max(1, _SUB_PAIRS // max(k, 1))
    for s in range(a, b, step):
        e = min(b, s + step)
        X = np.ascontiguousarray(np.repeat(grid.points(np.arange(s, e)), k, axis=0), dtype=np.float64)
        Up = np.ascontiguousarray(np.tile(U, (e - s, 1)), dtype=np.float64)
        yield (s - a) * k, X, Up, np.tile(np.arange(k, dtype=np.int64), e - s)


def _rig_off():
    """Kernel arguments ``(rig, rlo, rhi, TAB, INBOX)`` that switch the rigorous bound off."""
    return (
        _rig_vector(None),
        np.full(1, -np.inf),
        np.full(1, np.inf),
        np.zeros((1, 1, 1)),
        np.zeros(1, dtype=np.int64),
    )


def _points(f_into, X, U, tau, atol, h0, max_steps, escape, rigargs=None, jidx=None):
    """The adaptive kernel from explicit points; ``rigargs = (rig, rlo, rhi, TAB, INBOX)`` with ``INBOX``
    indexed by ``jidx`` (the input index of every point), else the bound is off."""
    X = np.array(X, dtype=np.float64, order="C")  # writable, contiguous (the kernel's signature)
    U = np.array(U, dtype=np.float64, order="C")
    P, n = X.shape
    Y = np.empty((P, n))
    E = np.empty(P)
    S = np.empty(P, dtype=np.int8)
    Ns = np.empty(P, dtype=np.int64)
    if rigargs is None:
        rig, rlo, rhi, TAB, _ = _rig_off()
        ib = np.zeros(P, dtype=np.int64)
    else:
        rig, rlo, rhi, TAB, INBOX = rigargs
        ib = np.ascontiguousarray(INBOX[np.asarray(jidx, dtype=np.int64)], dtype=np.int64)
    S.fill(_ST_UNSET)  # a pair the kernel leaves (the drift raised there) keeps it
    exc = None
    try:
        _k.get_dp45_points_kernel()(
            f_into,
            X,
            U,
            float(tau),
            float(atol),
            float(h0),
            int(max_steps),
            float(escape),
            Y,
            E,
            S,
            Ns,
            rig,
            rlo,
            rhi,
            TAB,
            ib,
        )
    except Exception as e:  # noqa: BLE001 - a drift that raised: numba reports it as a SystemError (or not at all)
        exc = e
    if exc is not None or np.any(S == _ST_UNSET):
        _drift_raised(f_into, X, U, S, tau, atol, h0, max_steps, escape, (rig, rlo, rhi, TAB), ib, exc)
    return Y, E, S, Ns


def _pilot_step(f_into, system, U, tau, atol, escape, rtol=None):
    """Initial step for the kernels: ``tau / median(steps)`` over a few sample trajectories.

    With ``rtol`` (a build): when at least half of them cannot meet the tolerance within ``MAX_STEPS`` steps,
    the build is refused at once (a tau far too long, or stiff dynamics) rather than after every sample of the
    set-up and every pair has run to the step limit.
    """
    X, UU = _sample_points(system, U, 8)
    X, UU = X[:64], UU[:64]
    _, _, S, Ns = _points(f_into, X, UU, tau, atol, tau, MAX_STEPS, escape)
    stuck = np.flatnonzero(S == _k.ST_STEPS)
    if rtol is not None and stuck.size and 2 * stuck.size >= S.size:
        q = int(stuck[0])
        raise ValueError(
            f"The integration tolerance {atol:.3g} (rtol={rtol:g} x eta) could not be met within {MAX_STEPS} steps "
            f"for {stuck.size} of {S.size} sample trajectories (the first from x={_fmt(X[q])}, u={_fmt(UU[q])}): "
            f"tau={tau:g} is too long for these dynamics, or they are stiff. Use a smaller tau, a larger rtol "
            "(<= 0.05), or a larger eta."
        )
    good = Ns[(S == 0) & (Ns > 0)]
    if good.size == 0:
        return tau / 16.0
    return float(min(tau, 1.5 * tau / np.median(good)))


def _pilot_fixed(f_into, f_lanes, grid, U, tau, atol, h0, escape, n_sample=4096, max_fallback=0.002, sampler=None):
    """Step sequence ``H`` (summing to ``tau``) of the lock-step kernel, or ``None`` (adaptive kernel only).

    The sequence is built by integrating a random sample of ``(state, input)`` pairs in lock
    step with one shared, error-controlled step: a step is taken when the largest embedded
    estimate over the sample is at most ``target = safety * atol`` (the kernels' step controller
    :func:`~stochabs_nb._kernels.flow.accept_factor` / ``reject_factor``, exponent 1/4).  Then a second, independent
    sample is integrated with ``H``; if more than ``max_fallback`` of it would fall back to the
    adaptive kernel (a step's estimate above ``atol``, NaN, escape), ``safety`` is halved and the
    sequence rebuilt (at most 4 times).  Soundness does not depend on ``H``: every pair with a
    step over ``atol`` is recomputed by the adaptive kernel.
    """
    rng = np.random.default_rng(7)
    fk0 = _k.get_fixed_points_kernel()
    off = _rig_off()

    def fk(fl, X, Uu, H, atol_, escape_, Y, E, F):
        _guarded_fixed(
            fk0,
            fl,
            X,
            Uu,
            H,
            atol_,
            escape_,
            Y,
            E,
            F,
            *off[:4],
            np.ones((1, len(H), 1)),
            np.zeros(X.shape[0], dtype=np.int64),
            flags=F,
        )

    def sample():
        if sampler is not None:
            X_, U_, _ = sampler(rng, n_sample)
            return X_, U_
        N, k = grid.n_states, U.shape[0]
        pairs = rng.choice(N * k, size=min(n_sample, N * k), replace=False)
        return (
            np.ascontiguousarray(grid.points(pairs // k), dtype=np.float64),
            np.ascontiguousarray(U[pairs % k], dtype=np.float64),
        )

    Xa, Ua = sample()
    Xb, Ub = sample()
    Y = np.empty_like(Xa)
    E = np.empty(Xa.shape[0])
    F = np.empty(Xa.shape[0], dtype=np.int8)
    safety = 0.5
    for _ in range(4):
        target = safety * atol
        X = Xa.copy()
        live = np.ones(X.shape[0], dtype=bool)
        H = []
        t = 0.0
        h = min(h0, tau)
        rejected = False
        while t < tau:
            last = t + h >= tau * (1.0 - 1e-15)
            if last:
                h = tau - t
            if len(H) >= MAX_STEPS or h < 1e-13 * tau:
                return None
            fk(f_lanes, X, Ua, np.array([h]), np.inf, float(escape), Y, E, F)
            fin = np.isfinite(E) & np.all(np.isfinite(Y), axis=1) & live
            err = float(E[fin].max()) if np.any(fin) else 0.0
            if err <= target:
                H.append(h)
                t = tau if last else t + h
                X[:] = np.where(fin[:, None], Y, X)
                live &= fin & (np.max(np.abs(Y), axis=1) <= escape)
                hn = h * _flow.accept_factor(err, target)
                h = min(hn, h) if rejected else hn
                rejected = False
            else:
                h *= _flow.reject_factor(err, target)
                rejected = True
        H = np.array(H, dtype=np.float64)
        # the steps must add up to tau exactly as the adaptive kernel's do (t = tau on the last)
        Yb = np.empty_like(Xb)
        Eb = np.empty(Xb.shape[0])
        Fb = np.empty(Xb.shape[0], dtype=np.int8)
        fk(f_lanes, Xb, Ub, H, float(atol), float(escape), Yb, Eb, Fb)
        if np.count_nonzero(Fb) <= max_fallback * Fb.size:
            return H
        safety *= 0.5
    return None


def _validate_flow(f_into, samp, err_max, tau, atol, h0, escape):
    """A posteriori global-error check: re-integrate the sample with a 1000x tighter tolerance.

    Returns ``max(1, c_hat) * err_max`` joined with the largest measured error, where ``c_hat``
    is the largest ratio of measured global error to the trajectory's sum of local estimates.
    """
    if not samp["X"]:
        return float(err_max)
    X = np.ascontiguousarray(np.concatenate(samp["X"]))
    U = np.ascontiguousarray(np.concatenate(samp["U"]))
    Y = np.concatenate(samp["Y"])
    E = np.concatenate(samp["E"])
    Yf, _, S, _ = _points(f_into, X, U, tau, atol * 1e-3, h0 / 4.0, 20 * MAX_STEPS, escape)
    ok = S == 0
    if not np.any(ok):
        return float(err_max)
    d = np.max(np.abs(Y[ok] - Yf[ok]), axis=1)
    c_hat = float(np.max(d / np.maximum(E[ok], 1e-3 * atol)))
    return float(max(max(1.0, c_hat) * err_max, d.max()))


#: the lock-step step sequence is refined until the largest bound over a sample of pairs is at most
#: this fraction of the allowance (the rest is margin for the pairs outside the sample)
_SAMPLE_FRACTION = 0.7


#: relative widening of the sampled trajectories' hull that becomes the validated region
_REGION_MARGIN = 0.1


def _split_steps(H, hcap, m=1):
    """Every step of ``H`` cut into ``max(m, ceil(h / hcap))`` equal pieces (the last piece closes the step)."""
    out = []
    for h in H:
        q = max(int(m), int(math.ceil(h / hcap * (1 + 1e-12))))
        piece = h / q
        out.extend([piece] * (q - 1))
        out.append(h - piece * (q - 1))
    return np.array(out, dtype=np.float64)


def _nonlinear_setup(system, f_into, U, tau, eta, rtol, grid=None):
    """Everything the nonlinear kernels need: tolerances, the lock-step sequence and the rigorous bound's data.

    The sample pairs come from ``grid`` (a build) or from uniform points of D (:func:`validated_flow`).
    Returns a dict (keys used by :func:`abstract` and :func:`validated_flow`).
    """
    t0 = time.perf_counter()
    D = system.D
    k = U.shape[0]
    atol = rtol * eta
    escape = 1e6 * (1.0 + D.sup_norm())
    h0 = _pilot_step(f_into, system, U, tau, atol, escape, rtol=rtol)
    f_lanes = drift_lanes(system)

    def sampler(rng, size):
        if grid is not None:
            N = grid.n_states
            pairs = rng.choice(N * k, size=min(size, N * k), replace=False)
            j = pairs % k
            X = grid.points(pairs // k)
        else:
            X = D.sample(size, rng)
            j = rng.integers(0, k, size=X.shape[0])
        return (
            np.ascontiguousarray(X, dtype=np.float64),
            np.ascontiguousarray(U[j], dtype=np.float64),
            np.asarray(j, dtype=np.int64),
        )

    H = None
    if f_lanes is not None:
        H = _pilot_fixed(f_into, f_lanes, grid, U, tau, atol, h0, escape, sampler=sampler)
    allow = _design.integration_error_allowance(system, eta)
    plan, note = None, ""
    try:
        plan, H, hcap = _rigorous_for(system, f_into, f_lanes, U, tau, atol, h0, escape, H, allow, sampler)
    except _NotEnclosable as exc:
        note = (
            f"the drift is outside what the interval arithmetic encloses ({exc}); the integration error is an estimate"
        )
    ctx = dict(atol=atol, escape=escape, h0=h0, f_lanes=f_lanes, H=H, plan=plan, note=note, allowance=allow)
    if plan is None:
        off = _rig_off()
        ctx["rigargs"] = off[:4] + (np.zeros(k, dtype=np.int64),)
        ctx["TS"] = np.zeros((1, 1 if H is None else len(H), 1))
        ctx["EXPC"] = np.ones((1, 1 if H is None else len(H), 1))
    else:
        rig = _rig_vector(plan, 0.0 if H is None else _time_shift(plan, H, tau))
        rig[1] = hcap
        ctx["rigargs"] = (rig, plan["Rlo"].copy(), plan["Rhi"].copy(), plan["tab"], plan["inbox"])
        if H is None:
            ctx["TS"], ctx["EXPC"] = np.zeros((1, 1, 1)), np.ones((1, 1, 1))
        else:
            ctx["TS"], ctx["EXPC"] = _step_tables(plan, H)
    ctx["setup_s"] = time.perf_counter() - t0
    return ctx


def _sample_hull(f_into, X, Uu, tau, atol, h0, escape, times=16):
    """Bounding box of the sample trajectories at ``tau * i / times`` (adaptive kernel), or None."""
    lo = X.min(axis=0)
    hi = X.max(axis=0)
    for i in range(1, times + 1):
        Y, _, S, _ = _points(f_into, X, Uu, tau * i / times, atol, h0, MAX_STEPS, escape)
        good = (S == 0) & np.all(np.isfinite(Y), axis=1)
        if np.any(good):
            lo = np.minimum(lo, Y[good].min(axis=0))
            hi = np.maximum(hi, Y[good].max(axis=0))
    return lo, hi


def _rigorous_for(system, f_into, f_lanes, U, tau, atol, h0, escape, H, allow, sampler):
    """``(plan, H, hcap)``: the bound's data for this build and the (refined) lock-step sequence.

    The region is the hull of a sample of trajectories (and of D), widened by ``_REGION_MARGIN``;
    the table is built for steps up to ``hmax`` (the pilot's largest step, reduced until the
    a-priori enclosures validate); then the lock-step sequence (or, without one, the adaptive
    kernel's step cap ``hcap``) is refined until the largest bound over a second sample is at most
    ``_SAMPLE_FRACTION * allow``.  Plans are cached on the system (same inputs, region, steps).
    """
    n, k = system.n, U.shape[0]
    rng = np.random.default_rng(20251216)
    X, Uu, j = sampler(rng, 1024)
    corners = np.concatenate([b.vertices() for b in system.D.boxes])
    Xc = np.repeat(corners, k, axis=0)
    Uc = np.tile(U, (corners.shape[0], 1))
    Xs = np.ascontiguousarray(np.concatenate([X, Xc]))
    Us = np.ascontiguousarray(np.concatenate([Uu, Uc]))
    lo, hi = _sample_hull(f_into, Xs, Us, tau, atol, h0, escape)
    Dlo = np.min([b.lo for b in system.D.boxes], axis=0)
    Dhi = np.max([b.hi for b in system.D.boxes], axis=0)
    lo, hi = np.minimum(lo, Dlo), np.maximum(hi, Dhi)
    span = np.maximum(hi - lo, 1e-3 * (1.0 + np.abs(hi) + np.abs(lo)))
    bcap = float(allow)
    Rlo = _round_out(lo - _REGION_MARGIN * span - 4 * bcap, -1)
    Rhi = _round_out(hi + _REGION_MARGIN * span + 4 * bcap, 1)
    # half the pilot's longest step: smaller a-priori enclosures, hence tighter rates and remainders
    hmax = 0.5 * float(np.max(H)) if H is not None else float(min(tau, 1.5 * h0))
    plan = None
    cells = _CELLS.get(n, 3)
    if allow >= 1e-3 * float(np.max(span)):
        cells = max(2, cells // 2)  # a loose allowance: a coarser (4x cheaper) table suffices
    fitted = _fit_cells(n, U.shape[1], _input_boxes(U)[0].shape[1] if U.shape[1] else 1, cells)
    if fitted is None:
        raise _NotEnclosable(
            f"the validated bound's tables for n={n} would need about "
            f"{_plan_bytes(n, U.shape[1], 1, 1) / 2**30:.3g} GiB even with one cell"
        )
    cells = fitted
    for _ in range(8):
        plan = _cached_plan(system, U, Rlo, Rhi, hmax, bcap, tau, cells)
        if plan["ok"]:
            break
        hmax *= 0.7
    if not plan["ok"]:
        raise _NotEnclosable(f"the a-priori enclosures of the flow did not validate for steps down to {hmax:.3g}")
    # refine the steps on a second sample
    Xb, Ub, jb = sampler(rng, 2048)
    order = np.argsort(plan["inbox"][jb], kind="stable")
    Xb, Ub, jb = Xb[order], Ub[order], jb[order]
    target = _SAMPLE_FRACTION * allow
    rig0 = _rig_vector(plan)
    fk = _k.get_fixed_points_kernel()
    ib = np.ascontiguousarray(plan["inbox"][jb])
    if H is not None:
        # candidates, cheapest first: cap the longest steps (the local error grows like h^6), then split all
        hm = plan["hmax"]
        cands = [_split_steps(H, hm * f) for f in (1.0, 0.85, 0.72, 0.6, 0.5, 0.42, 0.35)]
        cands += [_split_steps(H, hm * 0.35, m) for m in (2, 3, 4, 6, 8, 12, 16, 24, 32)]
        fitting = None
        for Hm in cands:
            if Hm.size > MAX_STEPS:
                break
            if _tables_bytes(plan, Hm) > _PLAN_MAX_BYTES:
                # the per-step tables (input boxes x steps x cells) would not fit: keep the last that did
                Hm = fitting
                break
            fitting = Hm
            rig = rig0.copy()
            rig[11] = _time_shift(plan, Hm, tau)
            TS, EXPC = _step_tables(plan, Hm)
            Y = np.empty_like(Xb)
            E = np.empty(Xb.shape[0])
            F = np.empty(Xb.shape[0], dtype=np.int8)
            _guarded_fixed(
                fk,
                f_lanes,
                Xb,
                Ub,
                Hm,
                float(atol),
                float(escape),
                Y,
                E,
                F,
                rig,
                plan["Rlo"],
                plan["Rhi"],
                TS,
                EXPC,
                ib,
                flags=F,
            )
            fb = np.flatnonzero(F)
            if fb.size:
                _, Ef, Sf, _ = _points(
                    f_into,
                    Xb[fb],
                    Ub[fb],
                    tau,
                    atol,
                    h0,
                    MAX_STEPS,
                    escape,
                    (rig, plan["Rlo"], plan["Rhi"], plan["tab"], plan["inbox"]),
                    jb[fb],
                )
                E[fb] = np.where((Sf == _k.ST_OK) | (Sf == _k.ST_BOUND), Ef, 0.0)
            if float(np.max(E)) <= target and fb.size <= 0.01 * Xb.shape[0]:
                break
        # the adaptive kernel (pairs the lock-step kernel flags) gets a step cap that meets the target
        # on the same sample
        H = Hm
        hcap = plan["hmax"] if Hm is None else min(plan["hmax"], float(np.max(Hm)))
    else:
        hcap = plan["hmax"]
    for _ in range(12):
        rig = rig0.copy()
        rig[1] = hcap
        _, E, S, _ = _points(
            f_into,
            Xb,
            Ub,
            tau,
            atol,
            h0,
            MAX_STEPS,
            escape,
            (rig, plan["Rlo"], plan["Rhi"], plan["tab"], plan["inbox"]),
            jb,
        )
        if float(np.max(np.where((S == _k.ST_OK) | (S == _k.ST_BOUND), E, 0.0))) <= target:
            break
        hcap *= 0.7
    return plan, H, hcap


#: plans by drift identity (see :func:`_cached_plan`); a few entries, oldest dropped first
_PLAN_CACHE: dict = {}


def _drift_key(f):
    """Identity of a drift for the plan cache: the function object, its code, constants, and the numeric
    values of the globals and closure cells it reads (a changed parameter gives another key)."""
    code = getattr(f, "__code__", None)
    parts = [id(f)]
    if code is not None:
        parts += [code.co_code, repr(code.co_consts)]
        g = getattr(f, "__globals__", {})
        for nm in code.co_names:
            v = g.get(nm)
            if isinstance(v, (int, float, complex, np.number)):
                parts.append((nm, repr(v)))
            elif isinstance(v, np.ndarray):
                parts.append((nm, v.tobytes()))
        for c in getattr(f, "__closure__", None) or ():
            try:
                v = c.cell_contents
            except ValueError:
                continue
            if isinstance(v, (int, float, complex, np.number)):
                parts.append(repr(v))
            elif isinstance(v, np.ndarray):
                parts.append(v.tobytes())
    return hashlib.sha256(repr(parts).encode()).hexdigest()


def _cached_plan(system, U, Rlo, Rhi, hmax, bcap, tau, cells):
    key = (
        _drift_key(system.f_user),
        system.n,
        U.tobytes(),
        Rlo.tobytes(),
        Rhi.tobytes(),
        float(hmax),
        float(bcap),
        float(tau),
        int(cells),
    )
    hit = _PLAN_CACHE.get(key)
    if hit is not None and hit[0] is system.f_user:
        return hit[1]
    plan = _rigorous_plan(system.f_user, system.n, U, Rlo, Rhi, hmax, bcap, tau, cells=cells)
    if len(_PLAN_CACHE) >= 32:
        _PLAN_CACHE.pop(next(iter(_PLAN_CACHE)))
    _PLAN_CACHE[key] = (system.f_user, plan)  # the function is kept alive: its id cannot be reused
    return plan


def _round_out(v, direction):
    """``v`` rounded outward to 3 significant digits (a stable region, so that plans can be cached)."""
    v = np.asarray(v, dtype=float)
    out = np.empty_like(v)
    for i, x in enumerate(v):
        if x == 0:
            out[i] = 0.0
            continue
        e = 10.0 ** (math.floor(math.log10(abs(x))) - 2)
        out[i] = (math.ceil(x / e) if direction > 0 else math.floor(x / e)) * e
    return out
