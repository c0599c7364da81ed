"""The nonlinear abstraction's integrators on explicit points: :func:`flow_points` (adaptive Dormand--Prince 5(4),
with its error estimate) and :func:`validated_flow` (the build's own lock-step and adaptive kernels with the proved
bound of every pair's integration error).  The same code as :func:`~stochabs_nb.abstraction.nonlinear.build_nonlinear`
on the grid, for a user's own points; docs/integration_error.md.
"""

from __future__ import annotations

import numpy as np

from stochabs_nb._kernels import abstraction as _k
from stochabs_nb.abstraction._failures import _guarded_fixed
from stochabs_nb.abstraction.nonlinear import (
    _TAU_HINT,
    _nonlinear_setup,
    _pilot_step,
    _points,
    _points_array,
)
from stochabs_nb.abstraction.plan import DEFAULT_RTOL, MAX_STEPS
from stochabs_nb.core import coerce as _coerce
from stochabs_nb.systems.codegen import drift_into

__all__ = ["flow_points", "validated_flow"]


def flow_points(system, tau, X, U, rtol=DEFAULT_RTOL, eta=1.0, h0=None, max_steps=MAX_STEPS):
    """Noise-free ``xi_bar_{x,u}(tau)`` from explicit points by the adaptive Dormand--Prince kernel.

    Parameters
    ----------
    system : NonlinearSystem
        The system.
    tau : float
        Integration time.
    X : (P, n) array
        Initial states.
    U : (P, m) array
        Inputs (broadcast to ``P`` rows).
    rtol, eta : float
        Tolerance ``rtol * eta`` on the local error estimate of every step.
    h0 : float, optional
        Initial step (default: from a pilot on sample trajectories).
    max_steps : int
        Step limit per trajectory.

    Returns
    -------
    Y : (P, n) array
        The computed states (NaN when escaped).
    err_sum : (P,) array
        Per-trajectory sum of the accepted local error estimates.
    status : (P,) int8 array
        0 ok, 1 step limit, 2 non-finite drift, 3 escaped.
    steps : (P,) int64 array
        Accepted steps.

    Raises
    ------
    InputError
        ``system`` is not a System; ``tau`` or ``h0`` not a positive number, ``rtol`` or ``eta`` not positive,
        ``max_steps`` not an integer in ``[1, 10^9]``; ``X`` not real ``(P, n)`` points, ``U`` not one input or one
        per point (each naming the parameter).
    ValueError
        The drift raised inside the compiled integrator (the message names the point and the input).

    References
    ----------
    Not from the paper: the noise-free solution ``xibar_{x u}(tau)`` of the transitions of Equation (5.1) (``T2``)
    computed by an adaptive Dormand--Prince 5(4) pair (Dormand and Prince, 1980) with its embedded error estimate
    (not a bound; :func:`validated_flow` has the bound; docs/integration_error.md).
    """
    from stochabs_nb.abstraction.plan import _check_system

    system = _check_system(system)
    tau = _coerce.real("tau", tau, positive=True, hint="tau is the integration time.")
    # +inf is a valid tolerance here (one step of length h0, as the tests of the tableau use)
    rtol = _coerce.real("rtol", rtol, positive=True, finite=False, hint="rtol * eta is the tolerance of every step.")
    eta = _coerce.real("eta", eta, positive=True, finite=False, hint="rtol * eta is the tolerance of every step.")
    h0 = _coerce.real("h0", h0, positive=True, allow_none=True, hint="h0 is the initial step.")
    max_steps = _coerce.integer("max_steps", max_steps, low=1, high=10**9)
    X = _points_array("X", X, system.n)
    U = _coerce.real_array("U", U, allow_empty=True, hint=f"U holds the inputs: (P, {system.m}) or one ({system.m},).")
    try:
        U = np.ascontiguousarray(np.broadcast_to(np.atleast_2d(U), (X.shape[0], system.m)), dtype=np.float64)
    except ValueError:
        raise _coerce.InputError(
            f"U must be one input ({system.m},) or one per point of X ({X.shape[0]}, {system.m}), got shape {U.shape}."
        ) from None
    f_into, _ = drift_into(system)
    atol = rtol * eta
    escape = 1e6 * (1.0 + system.D.sup_norm())
    if h0 is None:
        h0 = _pilot_step(f_into, system, U[:1], tau, atol, escape)
    return _points(f_into, X, U, tau, atol, h0, max_steps, escape)


def validated_flow(system, tau, eta, X, input_index, inputs, rtol=None):
    """Computed ``xi_bar(tau)`` from explicit points with the rigorous bound that :func:`abstract` uses.

    The same set-up as a build on ``[D]_eta x inputs`` (region, table, lock-step sequence; the
    pilot samples uniform points of D instead of grid points), the same kernels.

    Parameters
    ----------
    system : NonlinearSystem
    tau, eta : float
        As for :func:`abstract` (``eta`` fixes the allowance the steps are chosen for).
    X : (P, n) array
        Initial states.
    input_index : (P,) int array
        Row of ``inputs`` applied to each point.
    inputs : (k, m) array
        The input set ``U_q`` of the build.
    rtol : float, optional
        As for :func:`abstract`.

    Returns
    -------
    dict
        ``Y`` (P, n), ``bound`` (P,) (inf-norm; an estimate when ``rigorous`` is False), ``status``
        (P,) (0 ok, 3 escaped, 4 left the validated region: no bound, NaN), ``rigorous``, ``steps``
        (the lock-step sequence or None), ``plan`` (the bound's data or None), ``setup_s``.

    Raises
    ------
    InputError
        ``system`` is not a System; ``tau`` or ``eta`` not a positive number; ``inputs`` not real ``(k, m)`` points
        or one of them outside U; ``X`` not real ``(P, n)`` points; ``input_index`` not one row index of ``inputs``
        per point; ``rtol`` not in ``(0, 0.05]`` (each naming the parameter).
    ValueError
        A linear system (its flow is exact: no integration); the drift raised inside the integrator; the
        tolerance cannot be met within the step limit on most sample trajectories (``tau`` too long).
    NumericalRangeError
        The validated integration leaves the floating-point range (extreme ``tau`` or dynamics).

    References
    ----------
    Not from the paper: ``xibar_{x u}(tau)`` of the transitions of Equation (5.1) (``T2``) by the build's own
    Dormand--Prince kernels with a proved bound of every pair's integration error (a priori enclosures and the
    local error of each step; docs/integration_error.md), the bound the design's allowance needs
    (:func:`~stochabs_nb.analysis.design.integration_error_allowance`).
    """
    from stochabs_nb.abstraction.plan import _check_system

    system = _check_system(system)
    if getattr(system, "is_linear", False):
        raise ValueError(
            "validated_flow integrates nonlinear systems; a linear system's flow is exact (A_d x + B_d u)."
        )
    tau = _coerce.real("tau", tau, positive=True, hint="tau is the sampling time, as for abstract().")
    eta = _coerce.real("eta", eta, positive=True, hint="eta is the state quantisation, as for abstract().")
    U = _points_array("inputs", inputs, system.m)
    inside = np.atleast_1d(system.U.contains(U, tol=1e-9 * max(1.0, system.U.sup_norm())))
    if not np.all(inside):
        raise _coerce.InputError(
            f"inputs: the input {U[~inside][0].tolist()} is not in U = {system.U!r}; U_q must be a subset of U."
        )
    X = _points_array("X", X, system.n)
    j = _coerce.int_array("input_index", input_index).reshape(-1)
    if j.shape[0] != X.shape[0] or np.any(j < 0) or np.any(j >= U.shape[0]):
        raise _coerce.InputError(f"input_index must hold one row index of inputs (0..{U.shape[0] - 1}) per point of X.")
    rtol = _coerce.real("rtol", rtol, allow_none=True, hint="rtol is the tolerance relative to eta.")
    rtol = DEFAULT_RTOL if rtol is None else rtol
    if not 0 < rtol <= 0.05:
        raise _coerce.InputError(f"rtol={rtol} must be in (0, 0.05], as for abstract().")
    f_into, _ = drift_into(system)
    with _coerce.numeric(f"The validated integration of the drift over tau={tau:g}", _TAU_HINT):
        ctx = _nonlinear_setup(system, f_into, U, tau, eta, rtol, grid=None)
    rig, rlo, rhi, TAB, INBOX = ctx["rigargs"]
    P = X.shape[0]
    Y = np.empty_like(X)
    E = np.empty(P)
    S = np.zeros(P, dtype=np.int8)
    atol, escape, h0 = ctx["atol"], ctx["escape"], ctx["h0"]
    if ctx["H"] is not None:
        order = np.argsort(INBOX[j], kind="stable")
        Xo, Uo, jo = X[order], np.ascontiguousarray(U[j[order]]), j[order]
        Yo = np.empty_like(Xo)
        Eo = np.empty(P)
        Fo = np.empty(P, dtype=np.int8)
        _guarded_fixed(
            _k.get_fixed_points_kernel(),
            ctx["f_lanes"],
            np.ascontiguousarray(Xo),
            Uo,
            ctx["H"],
            float(atol),
            float(escape),
            Yo,
            Eo,
            Fo,
            rig,
            rlo,
            rhi,
            ctx["TS"],
            ctx["EXPC"],
            np.ascontiguousarray(INBOX[jo]),
            flags=Fo,
        )
        Y[order], E[order] = Yo, Eo
        fb = order[np.flatnonzero(Fo)]
    else:
        fb = np.arange(P)
    if fb.size:
        Yf, Ef, Sf, _ = _points(f_into, X[fb], U[j[fb]], tau, atol, h0, MAX_STEPS, escape, ctx["rigargs"], j[fb])
        Y[fb], E[fb], S[fb] = Yf, Ef, Sf
    if ctx["plan"] is None:
        E = E * 1.0  # embedded estimates (no bound): see ``rigorous``
    return dict(
        Y=Y,
        bound=E,
        status=S,
        rigorous=ctx["plan"] is not None,
        steps=ctx["H"],
        plan=ctx["plan"],
        setup_s=ctx["setup_s"],
        fallback=int(fb.size),
    )
