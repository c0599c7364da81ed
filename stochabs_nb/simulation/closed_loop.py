"""Open- and closed-loop simulation: :func:`simulate_inputs`, :func:`simulate`, :func:`domain_exits`."""

from __future__ import annotations

from types import MappingProxyType
from typing import Optional

import numpy as np

from stochabs_nb.sets.boxes import as_set
from stochabs_nb.simulation.integrate import (
    _c,
    _check_memory,
    _run_kernel,
    _scheme,
    _seed,
    choose_substeps,
    estimate_memory,
)
from stochabs_nb.simulation.result import Simulation, _ro
from stochabs_nb.synthesis.controller import refine_feedback_tables

__all__ = ["simulate", "simulate_inputs", "domain_exits", "REFINEMENTS"]

REFINEMENTS = ("abstract-run", "feedback")


def _check_common(system, x0, n_paths, horizon):
    if isinstance(horizon, (bool, np.bool_)) or not isinstance(horizon, (int, np.integer)):
        raise ValueError(f"horizon must be a positive integer number of sampling steps, got {horizon!r}.")
    if horizon <= 0:
        raise ValueError(
            f"horizon must be a positive number of sampling steps N (times 0, tau, ..., N tau); got {horizon}."
        )
    if isinstance(n_paths, (bool, np.bool_)) or not isinstance(n_paths, (int, np.integer)) or n_paths <= 0:
        raise ValueError(f"n_paths must be a positive integer, got {n_paths!r}.")
    x0 = np.asarray(x0, dtype=float)
    if x0.ndim == 1:
        if x0.shape != (system.n,):
            raise ValueError(f"x0 must have {system.n} entries, got shape {x0.shape}.")
        x0s = np.broadcast_to(x0, (int(n_paths), system.n)).copy()
    elif x0.ndim == 2 and x0.shape == (n_paths, system.n):
        x0s = x0.copy()
    else:
        raise ValueError(f"x0 must have shape ({system.n},) or ({n_paths}, {system.n}), got {x0.shape}.")
    if not np.all(np.isfinite(x0s)):
        raise ValueError("x0 must be finite.")
    inside = np.asarray(system.D.contains(x0s, 1e-12))
    if not np.all(inside):
        bad = x0s[int(np.argmin(inside))]
        raise ValueError(
            f"x0 = {bad.tolist()} lies outside the domain D = {system.D!r}; the abstraction and its "
            "guarantees only cover initial states in D."
        )
    return x0s


def _input_matrix(u, m, N):
    u = np.asarray(u, dtype=float)
    if u.ndim == 1 and m == 1:
        u = u[:, None]
    if u.ndim == 1 and u.size == m:
        u = np.broadcast_to(u, (N, m))
    if u.shape != (N, m):
        raise ValueError(
            f"the input sequence must have shape ({N}, {m}) (one input per sampling interval), got {u.shape}."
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
        trajectory ``xi-bar`` of Lemma `lemma3` and Theorem `lemma6`'s proof).
    increments : (n_paths, N*n_sub, p) array, optional
        Pre-drawn Brownian increments (``dW``, not normalised), instead of the internal generator.

    Returns
    -------
    Simulation
        With ``refinement="open-loop"``.
    """
    N = int(np.asarray(u_seq, dtype=float).reshape(-1, system.m).shape[0]) if np.size(u_seq) else 0
    x0s = _check_common(system, x0, n_paths, N)
    u = _input_matrix(u_seq, system.m, N)
    n_sub, dt = choose_substeps(system, tau, dt)
    _check_memory(n_paths, N, n_sub, system, store_fine, memory_budget)
    seed = _seed(seed)
    sid = _scheme(system, scheme)
    sysu = system if noise else _NoiseFree(system)
    out = _run_kernel(sysu, x0s, N, n_sub, dt, seed, sid, u, None, store_fine, increments)
    return _make(
        out, system, x0s, N, n_sub, dt, tau, seed, sid, "open-loop", None, store_fine, meta={"noise": bool(noise)}
    )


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
        Bytes (default :data:`DEFAULT_MEMORY_BUDGET`); checked before allocating.
    increments : array, optional
        Pre-drawn Brownian increments ``(n_paths, N*n_sub, p)``.

    Returns
    -------
    Simulation

    Raises
    ------
    ValueError
        ``horizon <= 0``, ``x0`` outside ``D`` or outside the winning region, memory over budget,
        unknown refinement, a controller whose model was built for another system.
    """
    if refinement not in REFINEMENTS:
        raise ValueError(f"refinement must be one of {REFINEMENTS}, got {refinement!r}.")
    model = controller.model
    tau = float(model.tau)
    x0s = _check_common(system, x0, n_paths, horizon)
    N = int(horizon)
    if model.grid.dim != system.n:
        raise ValueError(f"The controller's grid has dimension {model.grid.dim}, the system n={system.n}.")
    fp = getattr(model, "system_fingerprint", None)
    if isinstance(fp, str) and fp and hasattr(system, "fingerprint") and fp != system.fingerprint():
        raise ValueError(
            f"The controller's symbolic model was built for another system (fingerprint {fp}, this "
            f"system {system.fingerprint()}); simulate the system the abstraction was computed for."
        )
    n_sub, dt = choose_substeps(system, tau, dt)
    _check_memory(n_paths, N, n_sub, system, store_fine, memory_budget)
    seed = _seed(seed)
    sid = _scheme(system, scheme)
    inputs = np.asarray(model.inputs, dtype=float).reshape(-1, system.m)
    if refinement == "abstract-run":
        if not np.all(x0s == x0s[0]):
            raise ValueError("abstract-run refinement uses one input signal for all paths: give a single x0.")
        _initial_check(controller, x0s[:1])
        states, uidx, auts = controller.abstract_run(np.array(x0s[0]), N)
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
        out = _run_kernel(system, x0s, N, n_sub, dt, seed, sid, u_seq, None, store_fine, increments)
        out["uidx"] = np.broadcast_to(uidx, (x0s.shape[0], N)).copy()
        return _make(out, system, x0s, N, n_sub, dt, tau, seed, sid, refinement, abstract, store_fine)
    _initial_check(controller, x0s)
    tables = refine_feedback_tables(controller)
    out = _run_kernel(system, x0s, N, n_sub, dt, seed, sid, None, tables, store_fine, increments)
    st = out["states"]
    pts = np.full(out["samples"].shape, np.nan)
    okm = st >= 0
    pts[okm] = model.grid.points(st[okm])
    return _make(
        out, system, x0s, N, n_sub, dt, tau, seed, sid, refinement, None, store_fine, meta={"abstract_points": _ro(pts)}
    )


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

    Returns
    -------
    (n_paths,) bool array
        True for the paths that leave ``region`` (inf-norm membership with tolerance ``1e-12``).

    Raises
    ------
    ValueError
        ``n_paths <= 0``, a negative seed, and everything :func:`simulate` raises.
    """
    n_paths = int(n_paths)
    if n_paths <= 0:
        raise ValueError(f"n_paths must be positive, got {n_paths}.")
    seed = _seed(seed)
    reg = as_set(system.D if region is None else region, "region")
    n_sub, _ = choose_substeps(system, float(controller.model.tau), dt)
    per_path = max(1, estimate_memory(1, int(horizon), n_sub, system.n, system.m, True))
    chunk = max(1, min(n_paths, int(chunk_bytes) // per_path))
    out = np.empty(n_paths, dtype=bool)
    for j, s0 in enumerate(range(0, n_paths, chunk)):
        k = min(chunk, n_paths - s0)
        sj = int(np.random.SeedSequence([seed, j]).generate_state(1, dtype=np.uint64)[0])
        sim = simulate(system, controller, x0, k, int(horizon), refinement, seed=sj, dt=dt, store_fine=True)
        out[s0 : s0 + k] = sim.left_domain_between_samples(reg)
    return out
