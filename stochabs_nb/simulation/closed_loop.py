"""Open- and closed-loop simulation: :func:`simulate_inputs`, :func:`simulate`, :func:`domain_exits`."""

from __future__ import annotations

from types import MappingProxyType
from typing import Optional

import numpy as np

from stochabs_nb.core import coerce as _co
from stochabs_nb.core import memory as _mem
from stochabs_nb.simulation.integrate import (
    NONFINITE,
    _budget,
    _c,
    _check_memory,
    _f,
    _count,
    _nonfinite,
    _num,
    _run_kernel,
    _scheme,
    _seed,
    choose_substeps,
    estimate_memory,
)
from stochabs_nb.simulation.result import Simulation, _region, _ro
from stochabs_nb.synthesis.controller import refine_feedback_tables

__all__ = ["simulate", "simulate_inputs", "domain_exits", "REFINEMENTS"]

REFINEMENTS = ("abstract-run", "feedback")


_SYSTEM_ATTRS = ("n", "m", "D", "sigmas")


def _check_system(system):
    """The system argument: an object with ``n``, ``m``, ``D`` and ``sigmas`` (a LinearSystem/NonlinearSystem)."""
    if (
        system is None
        or isinstance(system, (str, bytes, int, float, complex, np.ndarray))
        or not all(hasattr(system, a) for a in _SYSTEM_ATTRS)
    ):
        raise _co.InputError(
            f"system must be a LinearSystem or NonlinearSystem (with n, m, D and sigmas), got {type(system).__name__}."
        )
    return system


def _check_controller(controller, system):
    """The controller argument: a Controller (``model`` with ``grid``, ``inputs``, ``tau``); returns ``tau``."""
    model = getattr(controller, "model", None)
    if controller is None or model is None or not all(hasattr(model, a) for a in ("grid", "inputs", "tau")):
        raise _co.InputError(
            f"controller must be a Controller from synthesize() (with .model.grid, .model.inputs and "
            f".model.tau), got {type(controller).__name__}."
        )
    tau = _co.real("controller.model.tau", model.tau, positive=True)
    if model.grid.dim != system.n:
        raise _co.InputError(
            f"controller: its grid has dimension {model.grid.dim}, the system n={system.n}; simulate the system "
            "the controller was synthesised for."
        )
    return tau


def _check_x0(system, x0, n_paths):
    """``x0`` checked without broadcasting it to the paths: a finite ``(n,)`` point, or ``(n_paths, n)`` points in D."""
    n = int(system.n)
    x0 = _co.real_array(
        "x0", x0, hint=f"Give one initial state of {n} numbers (or one per path, shape ({n_paths}, {n}))."
    )
    if x0.ndim == 1:
        if x0.shape != (n,):
            raise _co.InputError(f"x0 must have {n} entries, got shape {x0.shape}.")
    elif not (x0.ndim == 2 and x0.shape == (n_paths, n)):
        raise _co.InputError(f"x0 must have shape ({n},) or ({n_paths}, {n}), got {x0.shape}.")
    pts = x0.reshape(-1, n)
    inside = np.asarray(system.D.contains(pts, 1e-12)).reshape(-1)
    if not np.all(inside):
        bad = pts[int(np.argmin(inside))]
        raise _co.InputError(
            f"x0 = {bad.tolist()} lies outside the domain D = {system.D!r}; the abstraction and its "
            "guarantees only cover initial states in D."
        )
    return x0


def _broadcast(x0, n_paths):
    """``(n_paths, n)`` initial states (allocated after the memory check)."""
    if x0.ndim == 2:
        return x0
    return np.broadcast_to(x0, (int(n_paths), x0.shape[0])).copy()


def _check_common(system, x0, n_paths, horizon):
    """Compat: the checked ``(n_paths, n)`` initial states (counts and ``x0`` checked first)."""
    n_paths = _count("n_paths", n_paths)
    _count("horizon", horizon, hint="A positive number of sampling steps N (times 0, tau, ..., N tau).")
    return _broadcast(_check_x0(system, x0, n_paths), n_paths)


def _input_matrix(u, m, N=None):
    u = _co.real_array("u_seq", u, hint="Give the input of each sampling interval, shape (N, m).")
    if u.ndim == 1 and m == 1:
        u = u[:, None]
    elif u.ndim == 1 and u.size == m:
        u = u[None, :] if N is None else np.broadcast_to(u, (N, m))
    if u.ndim != 2 or u.shape[1] != m or (N is not None and u.shape[0] != N):
        want = f"({'N' if N is None else N}, {m})"
        raise _co.InputError(
            f"u_seq (the input sequence) must have shape {want} (one input per sampling interval), got {u.shape}."
        )
    return _c(u)


def simulate_inputs(
    system,
    u_seq,
    x0,
    n_paths: int,
    tau: float,
    *,
    seed: Optional[int] = None,
    dt: Optional[float] = None,
    store_fine: bool = True,
    scheme: str = "auto",
    noise: bool = True,
    memory_budget: Optional[int] = None,
    increments=None,
    nonfinite: str = "raise",
) -> Simulation:
    """Open-loop simulation: one input sequence held over the sampling intervals, many paths.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
        With a linear diffusion ``sigma(x) = [sigma_1 x ... sigma_p x]``.
    u_seq : (N, m) array_like
        Input on ``[k tau, (k+1) tau)``; ``N`` is the horizon.
    x0 : (n,) or (n_paths, n) array_like
        Initial state(s) in ``D``.
    n_paths : int
    tau : float
        Sampling time.
    seed : int, optional
        Seed in ``[0, 2**64)``; drawn and recorded in ``Simulation.seed`` when ``None``.
    dt : float, optional
        Internal step (default: :func:`choose_substeps`).
    store_fine : bool
        Keep the fine-time paths.
    scheme : {"auto", "euler", "milstein"}
        ``"auto"``: Milstein when the ``sigma_i`` commute, else Euler--Maruyama.
    noise : bool
        ``False`` integrates the noise-free system ``Sigma-bar`` with the same scheme (the
        trajectory ``xi-bar`` of Lemma 3.7 (``lemma3``) and of the proof of Theorem 5.10 (``lemma6``)).
    memory_budget : int, optional
        Bytes (default :data:`DEFAULT_MEMORY_BUDGET`, capped at the available memory); checked before allocating.
    increments : (n_paths, N*n_sub, p) array, optional
        Pre-drawn Brownian increments (``dW``, not normalised, finite), instead of the internal generator.
    nonfinite : {"raise", "flag"}
        A path whose state becomes NaN or inf (the drift raised or returned a non-finite value, or the step
        overflowed): ``"raise"`` a ValueError naming the path, the step, the state and the cause (default), or
        ``"flag"`` it (flag code 4, ``meta["nonfinite_steps"]`` the fine step per path, -1 elsewhere).

    Returns
    -------
    Simulation
        With ``refinement="open-loop"``.

    Raises
    ------
    ValueError
        A bad argument (named), memory over budget (:class:`~stochabs_nb.core.memory.MemoryBudgetError`, with
        the number of paths that fit), a non-finite state (``nonfinite="raise"``).

    References
    ----------
    Equation (2.1) (``eq0``): solution processes of the SDE of Definition 2.1 (``Def_control_sys``) under a
    piecewise-constant input held over each sampling interval (the input curves of S_tau(Sigma), Section 5
    (``existence``)); with ``noise=False`` the noise-free trajectory xi-bar of Lemma 3.7 (``lemma3``). Not from the
    paper: the schemes, Euler--Maruyama and Milstein (P. E. Kloeden and E. Platen, Numerical Solution of Stochastic
    Differential Equations, Springer 1992, Sections 9.1 and 10.3).
    """
    system = _check_system(system)
    n_paths = _count("n_paths", n_paths, hint="The number of simulated paths must be a positive integer.")
    u = _input_matrix(u_seq, int(system.m))
    N = int(u.shape[0])
    store_fine = _co.boolean("store_fine", store_fine)
    noise = _co.boolean("noise", noise)
    _co.choice("nonfinite", nonfinite, NONFINITE)
    x0 = _check_x0(system, x0, n_paths)
    tau = _co.real("tau", tau, positive=True, hint="The sampling time must be a positive number of seconds.")
    seed = _seed(seed)
    sid = _scheme(system, scheme)
    n_sub, dt = choose_substeps(system, tau, dt)
    _check_memory(n_paths, N, n_sub, system, store_fine, memory_budget, increments=increments is not None)
    sysu = system if noise else _NoiseFree(system)
    x0s = _broadcast(x0, n_paths)
    out = _run_kernel(sysu, x0s, N, n_sub, dt, seed, sid, u, None, store_fine, increments)
    bad = _nonfinite(out, system, n_sub, dt, nonfinite, "simulate_inputs")
    meta = {"noise": bool(noise)}
    if bad.size:
        meta["nonfinite_steps"] = _ro(out["bad_step"].copy())
    return _make(out, system, x0s, N, n_sub, dt, tau, seed, sid, "open-loop", None, store_fine, meta=meta)


class _NoiseFree:
    """View of a system with the diffusion switched off (``Sigma-bar``)."""

    def __init__(self, system):
        self._s = system
        self.sigmas = np.zeros((0, system.n, system.n))

    def __getattr__(self, name):
        return getattr(self._s, name)


def _make(out, system, x0s, N, n_sub, dt, tau, seed, sid, refinement, abstract, store_fine, meta=None):
    t_samples = np.arange(N + 1) * float(tau)
    t_fine = np.arange(N * n_sub + 1) * dt if store_fine else None
    meta = MappingProxyType(dict(meta or {}))
    feedback = refinement == "feedback"
    return Simulation(
        t_fine=_ro(t_fine),
        paths=_ro(out["fine"]),
        t_samples=_ro(t_samples),
        samples=_ro(out["samples"]),
        inputs=_ro(out["inputs"]),
        input_indices=_ro(out["uidx"]),
        abstract_run=abstract,
        abstract_states=_ro(out["states"]) if feedback else None,
        aut_states=_ro(out["aut"]) if feedback else None,
        flag_step=_ro(out["flag_step"]),
        flag_code=_ro(out["flag_code"]),
        seed=int(seed),
        refinement=refinement,
        scheme="milstein" if sid == 1 else "euler-maruyama",
        tau=float(tau),
        dt=float(dt),
        n_sub=int(n_sub),
        x0=_ro(np.array(x0s[0] if np.all(x0s == x0s[0]) else x0s)),
        system_name=getattr(system, "name", ""),
        meta=meta,
    )


def _initial_check(controller, x0s):
    """x0 must quantise to a state of ``[D]_eta`` in the winning region (Section `existence`)."""
    grid = controller.model.grid
    s = np.asarray(grid.nearest(x0s)).astype(np.int64)
    if np.any(s < 0):
        bad = x0s[int(np.argmin(s))]
        raise ValueError(f"x0 = {bad.tolist()} quantises outside [D]_eta; choose x0 inside D.")
    letter = np.asarray(controller.letter_of_state)[s]
    q0 = np.asarray(controller.aut_delta)[int(controller.aut_init), letter]
    ok = q0 >= 0
    strat = np.asarray(controller.strategy)
    ok[ok] = strat[q0[ok], s[ok]] >= 0
    if not np.all(ok):
        bad = x0s[int(np.argmin(ok))]
        raise ValueError(
            f"x0 = {bad.tolist()} is outside the controller's winning region (no input is defined for "
            "its abstract state); choose an initial state the controller wins from "
            "(controller.is_winning(x0))."
        )
    return s


def simulate(
    system,
    controller,
    x0,
    n_paths: int,
    horizon: int,
    refinement: str = "abstract-run",
    *,
    seed: Optional[int] = None,
    dt: Optional[float] = None,
    store_fine: bool = True,
    scheme: str = "auto",
    memory_budget: Optional[int] = None,
    increments=None,
    nonfinite: str = "raise",
) -> Simulation:
    """Simulate the closed loop ``S_tau(Sigma)`` under a refined symbolic controller.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
        The stochastic system (linear diffusion required; nonlinear drifts via
        ``system.drift_numba()``).
    controller : Controller
        Synthesised on ``S_q(Sigma)`` (issue 4): uses ``model.grid``, ``model.inputs``,
        ``model.tau``, ``letter_of_state``, ``aut_delta``, ``aut_init``, ``strategy`` and
        ``abstract_run``.
    x0 : (n,) array_like (or (n_paths, n) in feedback mode)
        Initial state, in ``D`` and in the winning region.
    n_paths : int
        Number of independent realisations.
    horizon : int
        Number of sampling steps ``N`` (times ``0, tau, ..., N tau``).
    refinement : {"abstract-run", "feedback"}
        See the module docstring.
    seed : int, optional
        Explicit seed (reproducible across runs and thread counts); drawn and recorded if ``None``.
    dt : float, optional
        Internal step, default ``tau / max(100, ceil(10 tau lambda_max))`` (:func:`choose_substeps`).
    store_fine : bool
        Keep the fine-time paths (memory ``n_paths x n_fine x n x 8`` bytes).
    scheme : {"auto", "euler", "milstein"}
    memory_budget : int, optional
        Bytes (default :data:`DEFAULT_MEMORY_BUDGET`); capped at the available memory and checked, from the
        counts, before anything of the size of the paths is allocated.
    increments : array, optional
        Pre-drawn Brownian increments ``(n_paths, N*n_sub, p)`` (finite).
    nonfinite : {"raise", "flag"}
        As :func:`simulate_inputs`: a path whose state becomes NaN or inf raises a ValueError naming the path, the
        step, the state and the cause (a drift that raised or returned NaN), or is flagged (code 4).

    Returns
    -------
    Simulation

    Raises
    ------
    ValueError
        A bad argument (named: ``n_paths``, ``horizon``, ``seed``, ``dt``, ...), ``x0`` outside ``D`` or outside
        the winning region, memory over budget (:class:`~stochabs_nb.core.memory.MemoryBudgetError`, with the
        number of paths that fit per batch), unknown refinement, a controller whose model was built for another
        system, a non-finite state.

    References
    ----------
    Equation (2.1) (``eq0``): sample paths of the SDE of Definition 2.1 (``Def_control_sys``) under the controller
    synthesized on S_q(Sigma) (Equation (5.1) (``T2``)). ``"abstract-run"`` is the refinement of Section 5
    (``existence``): it holds the inputs of the abstract run from x0's cell, and the paper's guarantees are stated for
    it. ``"feedback"`` quantises the state at every sampling time; the paper states no guarantee for it. Not from
    the paper: the numerical schemes, Euler--Maruyama and Milstein (P. E. Kloeden and
    E. Platen, Numerical Solution of Stochastic Differential Equations, Springer 1992, Sections 9.1 and 10.3), and
    the counter-based random streams.
    """
    _co.choice("refinement", refinement, REFINEMENTS)
    system = _check_system(system)
    tau = _check_controller(controller, system)
    model = controller.model
    n_paths = _count("n_paths", n_paths, hint="The number of simulated paths must be a positive integer.")
    N = _count("horizon", horizon, hint="A positive number of sampling steps N (times 0, tau, ..., N tau).")
    store_fine = _co.boolean("store_fine", store_fine)
    _co.choice("nonfinite", nonfinite, NONFINITE)
    fp = getattr(model, "system_fingerprint", None)
    if isinstance(fp, str) and fp and hasattr(system, "fingerprint") and fp != system.fingerprint():
        raise ValueError(
            f"The controller's symbolic model was built for another system (fingerprint {fp}, this "
            f"system {system.fingerprint()}); simulate the system the abstraction was computed for."
        )
    x0 = _check_x0(system, x0, n_paths)
    seed = _seed(seed)
    sid = _scheme(system, scheme)
    n_sub, dt = choose_substeps(system, tau, dt)
    feedback = refinement == "feedback"
    _check_memory(
        n_paths, N, n_sub, system, store_fine, memory_budget, increments=increments is not None, feedback=feedback
    )
    inputs = _co.real_array("controller.model.inputs", model.inputs, allow_empty=True)
    if inputs.size % max(int(system.m), 1) or (inputs.ndim == 2 and inputs.shape[1] != system.m):
        raise _co.InputError(
            f"controller: its inputs U_q have shape {inputs.shape}, not (k, {system.m}) for this system's m = "
            f"{system.m}; simulate the system the controller was synthesised for."
        )
    inputs = inputs.reshape(-1, system.m)
    if refinement == "abstract-run":
        if x0.ndim == 2 and not np.all(x0 == x0[0]):
            raise _co.InputError("x0: abstract-run refinement uses one input signal for all paths: give a single x0.")
        x1 = x0.reshape(-1, system.n)[:1]
        _initial_check(controller, x1)
        states, uidx, auts = controller.abstract_run(np.array(x1[0]), N)
        states = np.asarray(states, dtype=np.int64)
        uidx = np.asarray(uidx, dtype=np.int64)
        if uidx.shape[0] < N or states.shape[0] < N + 1:
            raise ValueError(f"controller.abstract_run returned a run of {uidx.shape[0]} inputs; need {N}.")
        states, uidx = states[: N + 1], uidx[:N]
        if np.any(uidx < 0):
            k = int(np.argmax(uidx < 0))
            raise ValueError(
                f"The abstract run has no input at step {k} (it left the winning region); "
                "choose a shorter horizon or another x0."
            )
        u_seq = inputs[uidx]
        points = model.grid.points(states)
        abstract = MappingProxyType(
            {
                "states": _ro(states.copy()),
                "input_indices": _ro(uidx.copy()),
                "aut_states": _ro(np.asarray(auts)[: N + 1].copy()),
                "points": _ro(points),
            }
        )
        x0s = _broadcast(x0, n_paths)
        out = _run_kernel(system, x0s, N, n_sub, dt, seed, sid, u_seq, None, store_fine, increments)
        bad = _nonfinite(out, system, n_sub, dt, nonfinite)
        out["uidx"] = np.broadcast_to(uidx, (x0s.shape[0], N)).copy()
        meta = {"nonfinite_steps": _ro(out["bad_step"].copy())} if bad.size else None
        return _make(out, system, x0s, N, n_sub, dt, tau, seed, sid, refinement, abstract, store_fine, meta=meta)
    x0s = _broadcast(x0, n_paths)
    _initial_check(controller, x0s)
    tables = refine_feedback_tables(controller)
    out = _run_kernel(system, x0s, N, n_sub, dt, seed, sid, None, tables, store_fine, increments)
    bad = _nonfinite(out, system, n_sub, dt, nonfinite)
    st = out["states"]
    pts = np.full(out["samples"].shape, np.nan)
    okm = st >= 0
    pts[okm] = model.grid.points(st[okm])
    meta = {"abstract_points": _ro(pts)}
    if bad.size:
        meta["nonfinite_steps"] = _ro(out["bad_step"].copy())
    return _make(out, system, x0s, N, n_sub, dt, tau, seed, sid, refinement, None, store_fine, meta=meta)


def domain_exits(
    system,
    controller,
    x0,
    n_paths: int,
    horizon: int,
    region=None,
    *,
    refinement: str = "abstract-run",
    seed: int = 0,
    chunk_bytes: int = 64 * 2**20,
    dt: Optional[float] = None,
    memory_budget: Optional[int] = None,
) -> np.ndarray:
    """Which closed-loop paths leave ``region`` at some fine time in ``[0, N tau]`` (memory-bounded).

    The guarantees whose constants hold on ``D`` (or are suprema over a region) are conditional on
    the paths staying there; this estimates how often they do not, also between sampling times,
    without keeping all fine paths: the paths are simulated in chunks of at most ``chunk_bytes`` of
    fine-time storage, chunk ``j`` with the seed ``SeedSequence([seed, j])`` (independent paths, not
    those of a :func:`simulate` call with ``seed``).

    Parameters
    ----------
    system, controller, x0, horizon, refinement, dt
        As :func:`simulate`.
    n_paths : int
        Number of paths (``> 0``).
    region : Box or BoxUnion, optional
        Default ``system.D``.
    seed : int
        Base seed (explicit: the result is reproducible).
    chunk_bytes : int
        Fine-path memory per chunk.
    memory_budget : int, optional
        Budget of each chunk's simulation and of the result (default :data:`DEFAULT_MEMORY_BUDGET`, capped at the
        available memory).

    Returns
    -------
    (n_paths,) bool array
        True for the paths that leave ``region`` (inf-norm membership with tolerance ``1e-12``).

    Raises
    ------
    ValueError
        A bad argument (named: ``n_paths <= 0``, a negative seed, ...), and everything :func:`simulate` raises.

    References
    ----------
    Not from the paper: a Monte Carlo estimate of how often the closed-loop paths leave a region between or at
    sampling times. The constants of Theorem 5.10 (``lemma6``) hold on D (the paper: "as long as we are interested
    in dynamics of Sigma on D", with Equation (6.1) (``example``)), so a path that leaves D is outside that
    theorem's assumption; this says how often that happens.
    """
    _co.choice("refinement", refinement, REFINEMENTS)
    system = _check_system(system)
    tau = _check_controller(controller, system)
    n_paths = _count("n_paths", n_paths, hint="The number of simulated paths must be a positive integer.")
    horizon = _count("horizon", horizon, hint="A positive number of sampling steps N (times 0, tau, ..., N tau).")
    seed = _seed(seed)
    chunk_bytes = _co.real("chunk_bytes", chunk_bytes, positive=True, finite=False, hint="A number of bytes.")
    _check_x0(system, x0, n_paths)
    reg = _region("region", system.D if region is None else region, system.n)
    n_sub, _ = choose_substeps(system, tau, dt)
    _mem.require(
        _f(n_paths),
        f"domain_exits(n_paths={_num(n_paths)}): the result",
        _budget(memory_budget),
        suggestion="Estimate the exit frequency from fewer paths (the standard error falls like 1/sqrt(n_paths)).",
    )
    per_path = max(1, estimate_memory(1, horizon, n_sub, system.n, system.m, True))
    chunk = int(max(1, min(n_paths, chunk_bytes // per_path)))
    out = np.empty(n_paths, dtype=bool)
    for j, s0 in enumerate(range(0, n_paths, chunk)):
        k = min(chunk, n_paths - s0)
        sj = int(np.random.SeedSequence([seed, j]).generate_state(1, dtype=np.uint64)[0])
        sim = simulate(
            system,
            controller,
            x0,
            k,
            horizon,
            refinement,
            seed=sj,
            dt=dt,
            store_fine=True,
            memory_budget=memory_budget,
        )
        out[s0 : s0 + k] = sim.left_domain_between_samples(reg)
    return out
