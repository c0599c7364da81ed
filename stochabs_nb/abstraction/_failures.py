"""Failed trajectories of the nonlinear abstraction (private): what a build says when the drift raises, returns
NaN/inf, or an integration cannot meet its tolerance.

Numba's compiled integrators stop a thread's loop when the user's drift raises (a ``SystemError`` on the main thread,
nothing at all on a worker thread), so the kernels' statuses start at :data:`_ST_UNSET` and a pair left unset is
recomputed or reported.  The report replays the trajectory in Python (:func:`_replay`: the kernel's own code with the
drift's Python function) to name the exception and the state where ``f(x, u)`` failed.
"""

from __future__ import annotations

import numpy as np

from stochabs_nb._kernels import abstraction as _k
from stochabs_nb._kernels import flow as _flow
from stochabs_nb.abstraction.plan import MAX_STEPS

#: the status a kernel leaves on a pair it never finished: the drift raised there (numba's compiled code stops the
#: thread's loop and reports the exception as a SystemError on the main thread, or not at all on a worker thread)
_ST_UNSET = -1


def _where(grid, U, a, k, q):
    """``"x=[...], u=[...]"`` of pair ``q`` of the chunk starting at state ``a``."""
    x = grid.points([a + q // k])[0]
    return f"x={np.round(x, 6).tolist()}, u={np.round(U[q % k], 6).tolist()}"


def _refuse_failed(st, a, k, grid, U, atol, rtol, tau, f_into=None, ctx=None):
    """Raise the ValueError of the first pair of a chunk whose integration failed (NaN drift, step limit).

    With ``f_into`` and the set-up ``ctx``, a NaN trajectory is replayed in Python (:func:`_replay`) to name the
    state where the drift was not finite.
    """
    bad = np.flatnonzero((st == _k.ST_STEPS) | (st == _k.ST_NAN) | (st == _ST_UNSET))
    if not bad.size:
        return
    q = int(bad[0])
    where = _where(grid, U, a, k, q)
    if st[q] == _k.ST_STEPS:
        raise ValueError(
            f"The integration tolerance {atol:.3g} (rtol={rtol:g} x eta) could not be met within "
            f"{MAX_STEPS} steps for the trajectory from {where} (stiff or fast dynamics). "
            f"Use a larger rtol (<= 0.05), a smaller tau (now {tau:g}), or a larger eta."
        )
    at = ""
    if f_into is not None and ctx is not None:
        rig, rlo, rhi, TAB, INBOX = ctx["rigargs"]
        x0 = grid.points([a + q // k])[0]
        err, xr, xn = _replay(
            f_into, x0, U[q % k], tau, atol, ctx["h0"], MAX_STEPS, ctx["escape"], rig, rlo, rhi, TAB[INBOX[q % k]]
        )
        if err is not None:
            at = f" (it raised {type(err).__name__}: {err} at x={_fmt(xr)})"
        elif xn is not None:
            at = f" (last met at x={_fmt(xn)}, u={_fmt(U[q % k])})"
    raise ValueError(
        f"The drift returned NaN/inf (or an array of the wrong length) along the "
        f"trajectory from {where}{at}; f must be finite wherever xi_bar goes within tau={tau:g} (a tau so long "
        "that the flow overflows gives this too: use a smaller tau)."
    )


def _guarded_fixed(kernel, *args, flags):
    """Call a lock-step kernel; a block it leaves unfinished (the drift raised) falls back to the adaptive kernel.

    ``flags`` is the kernel's FALLBACK output: set to 1 before the call (a block that the kernel never finishes
    keeps it), and everywhere after an exception, so that the adaptive kernel recomputes those pairs and reports
    the drift's error with the state where it happened.  Outputs of finished blocks are the kernel's own.
    """
    flags[:] = 1
    try:
        kernel(*args)
    except Exception:  # noqa: BLE001 - numba reports a drift's exception as a SystemError (main thread only)
        flags[:] = 1


def _replay(f_into, x0, u, tau, atol, h0, max_steps, escape, rig, rlo, rhi, tab):
    """One trajectory of the adaptive integrator in Python (the kernel's own code, the drift's Python function).

    Returns ``(error, x_raised, x_nonfinite)``: the exception the drift raised (or None), the state it raised at,
    and the last state where it returned a non-finite value (or None).  Capped at 200 000 drift evaluations.
    """
    py_f = getattr(f_into, "py_func", None)
    if py_f is None:
        return None, None, None
    calls = [0]
    seen = {}

    def f_py(x, u_, out):
        calls[0] += 1
        if calls[0] > 200_000:
            raise _ReplayBudget()
        seen["x"] = np.array(x, dtype=float)
        py_f(x, u_, out)
        if not np.all(np.isfinite(out)) and np.all(np.isfinite(x)):
            seen["nan"] = np.array(x, dtype=float)

    n = x0.shape[0]
    try:
        with np.errstate(all="ignore"):
            _flow._dp45.py_func(
                f_py,
                np.array(x0, dtype=float),
                np.array(u, dtype=float),
                float(tau),
                float(atol),
                float(h0),
                int(max_steps),
                float(escape),
                np.empty(n),
                np.empty((8, n)),
                rig,
                rlo,
                rhi,
                tab,
            )
    except _ReplayBudget:
        return None, None, seen.get("nan")
    except Exception as err:  # noqa: BLE001 - the drift's own exception, reported by the caller
        return err, seen.get("x", x0), seen.get("nan")
    return None, None, seen.get("nan")


def _fmt(v):
    return np.round(np.asarray(v, dtype=float), 6).tolist()


def _drift_raised(f_into, X, U, S, tau, atol, h0, max_steps, escape, rig4, ib, exc):
    """Raise the ValueError of a drift that raised inside the compiled integrator.

    The first unfinished trajectories are replayed in Python (:func:`_replay`) to name the exception and the state
    ``x`` where ``f(x, u)`` raised; when the replay does not reproduce it, the message names the trajectory's start.
    """
    rig, rlo, rhi, TAB = rig4
    idx = np.flatnonzero(S == _ST_UNSET)
    if not idx.size:
        idx = np.arange(min(1, X.shape[0]))
    for q in idx[:4]:
        q = int(q)
        err, x, _ = _replay(f_into, X[q], U[q], tau, atol, h0, max_steps, escape, rig, rlo, rhi, TAB[int(ib[q])])
        if err is not None:
            raise ValueError(
                f"The drift f(x, u) raised {type(err).__name__}: {err} at x={_fmt(x)}, u={_fmt(U[q])} (on the "
                f"trajectory of xi_bar from x0={_fmt(X[q])} within tau={tau:g}); f must be defined wherever xi_bar "
                "goes within tau (outside D too: return finite values there, or enlarge D)."
            ) from err
    q = int(idx[0])
    cause = f" ({type(exc.__cause__ or exc).__name__}: {exc.__cause__ or exc})" if exc is not None else ""
    raise ValueError(
        f"The drift f(x, u) raised an exception inside the compiled integrator{cause} on the trajectory of xi_bar "
        f"from x0={_fmt(X[q])}, u={_fmt(U[q])} within tau={tau:g}; f must be defined wherever xi_bar goes within "
        "tau (outside D too)."
    ) from exc


class _ReplayBudget(Exception):
    """The Python replay of a trajectory ran past its budget of drift evaluations."""
