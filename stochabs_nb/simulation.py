"""Closed-loop simulation of the stochastic control system under a refined symbolic controller.

The stochastic system ``d xi = f(xi, u) dt + sigma(xi) dW`` (Definition `Def_control_sys`) is
integrated with Euler--Maruyama, or with the Milstein scheme when the diffusion is linear,
``sigma(x) = [sigma_1 x ... sigma_p x]``, with pairwise commuting ``sigma_i`` (diagonal
``sigma_i`` in both case studies, eqs `example` and `DCmotor`).  The internal step ``dt`` is well
below the sampling time ``tau`` and the input is held constant over each sampling interval
(piecewise-constant curves of ``U_tau``, Section `existence`).

Two refinements of a controller synthesised on ``S_q(Sigma)``:

* ``"abstract-run"`` -- the controller's abstract run from the quantised initial state gives one
  input sequence that is applied to every path (the paper's "unique input signal", Figures
  `fig1` and `fig11`); the theorems `lemma5`/`lemma6` compare ``xi(k tau)`` with this run ``X(k)``;
* ``"feedback"`` -- each path quantises its own state to the nearest point of ``[D]_eta`` at each
  sampling time, steps the specification automaton and looks up the strategy.

Random numbers: every path has its own xoshiro256** stream seeded from ``(seed, path index)``, so a
seed gives bit-identical paths on every run and for every Numba thread count.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping, Optional

import numpy as np

from stochabs_nb.sets.boxes import as_set

__all__ = ["Simulation", "simulate", "simulate_inputs", "gaussian_increments", "estimate_memory",
           "DEFAULT_MEMORY_BUDGET", "choose_substeps", "REFINEMENTS", "domain_exits"]

#: default memory budget of :func:`simulate` (bytes)
DEFAULT_MEMORY_BUDGET = 2 * 1024 ** 3
REFINEMENTS = ("abstract-run", "feedback")
_SEED_MAX = 2 ** 64 - 1
FLAG_MEANING = {0: "none", 1: "left the domain D", 2: "left the winning region", 3: "automaton rejected"}


def _kern():
    from stochabs_nb._kernels import sde as k

    return k


def _c(a, dtype=np.float64):
    """A fresh writable C-contiguous copy (the kernels' signatures reject read-only arrays)."""
    return np.array(a, dtype=dtype, order="C", copy=True)


def _ro(a):
    if a is None:
        return None
    a = np.asarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Simulation:
    """Result of :func:`simulate` (immutable; every array is read-only).

    Attributes
    ----------
    t_fine : (n_fine+1,) array or None
        Fine time grid ``0, dt, ..., N tau`` (``None`` with ``store_fine=False``).
    paths : (n_paths, n_fine+1, n) array or None
        Fine-time paths.
    t_samples : (N+1,) array
        Sampling times ``k tau``.
    samples : (n_paths, N+1, n) array
        ``xi(k tau)`` per path.
    inputs : (n_paths, N, m) array
        Input applied on ``[k tau, (k+1) tau)`` per path.
    input_indices : (n_paths, N) int array
        Index into ``controller.model.inputs`` (-1 where not applicable).
    abstract_run : dict or None
        ``{"states", "input_indices", "aut_states", "points"}`` of the controller's abstract run
        (``"abstract-run"`` mode); ``points[k]`` is ``X(k)``.
    abstract_states, aut_states : (n_paths, N+1) int arrays or None
        Per-path quantised states and automaton states (``"feedback"`` mode).
    flag_step, flag_code : (n_paths,) int arrays
        First sampling index at which the path left the domain (1), the winning region (2) or was
        rejected by the automaton (3); -1 / 0 when it never did.  After a flag the feedback goes on
        best effort (automaton kept in its last state, strategy where defined, else the last input
        held); ``aut_states`` is -1 at rejected steps.
    seed : int
        The seed actually used (drawn and recorded when ``seed=None``).
    refinement, scheme : str
    tau, dt : float
    n_sub : int
        Fine steps per sampling interval.
    """

    t_fine: Optional[np.ndarray]
    paths: Optional[np.ndarray]
    t_samples: np.ndarray
    samples: np.ndarray
    inputs: np.ndarray
    input_indices: np.ndarray
    abstract_run: Optional[Mapping]
    abstract_states: Optional[np.ndarray]
    aut_states: Optional[np.ndarray]
    flag_step: np.ndarray
    flag_code: np.ndarray
    seed: int
    refinement: str
    scheme: str
    tau: float
    dt: float
    n_sub: int
    x0: np.ndarray
    system_name: str = ""
    meta: Mapping = field(default_factory=dict)

    @property
    def n_paths(self) -> int:
        return int(self.samples.shape[0])

    @property
    def horizon(self) -> int:
        """Number of sampling intervals ``N`` (sampling times ``0, tau, ..., N tau``)."""
        return int(self.samples.shape[1] - 1)

    @property
    def flagged(self) -> np.ndarray:
        """Boolean mask of the paths that left the domain / winning region or were rejected."""
        return self.flag_step >= 0

    def left_domain_between_samples(self, domain) -> np.ndarray:
        """Paths whose fine-time trajectory leaves ``domain`` at some time (not only at the samples).

        The flags only look at the sampling times; Theorems `lemma5`/`lemma6` argue in continuous
        time, so constants computed "on D" need the whole path in D.  Needs ``store_fine=True``.
        """
        if self.paths is None:
            raise ValueError("needs the fine paths (simulate with store_fine=True).")
        return ~np.all(as_set(domain, "domain").contains(self.paths, 1e-12), axis=1)

    @property
    def input_signal(self) -> np.ndarray:
        """Input per sampling interval, ``(N, m)``: the unique signal (abstract-run) or path 0's."""
        return np.asarray(self.inputs[0])

    def abstract_points(self) -> np.ndarray:
        """``X(k)``, shape ``(N+1, n)`` (abstract-run mode) or per path ``(n_paths, N+1, n)`` (feedback)."""
        if self.abstract_run is not None:
            return self.abstract_run["points"]
        if "abstract_points" in self.meta:
            return self.meta["abstract_points"]
        raise ValueError("This simulation has no abstract run.")

    def tube_deviation(self) -> np.ndarray:
        """``sup_{0<=k<=N} ||xi(k tau) - X(k)||_inf`` per path (Theorems `lemma5`, `lemma6`).

        In feedback mode ``X(k)`` is the path's own quantised state, so this is at most ``eta/2``
        while the path stays on the grid.
        """
        X = self.abstract_points()
        d = np.max(np.abs(self.samples - (X[None] if X.ndim == 2 else X)), axis=-1)
        return d.max(axis=1)

    def distance(self, region, fine: bool = True) -> np.ndarray:
        """Point-to-set distance ``||xi(t)||_W`` (inf-norm) along the fine paths (or at the samples)."""
        reg = as_set(region, "region")
        X = self.paths if (fine and self.paths is not None) else self.samples
        return reg.distance(X)

    def times(self, fine: bool = True) -> np.ndarray:
        return self.t_fine if (fine and self.t_fine is not None) else self.t_samples

    def summary(self) -> dict:
        return {
            "system": self.system_name, "refinement": self.refinement, "scheme": self.scheme,
            "n_paths": self.n_paths, "horizon": self.horizon, "tau": self.tau, "dt": self.dt,
            "seed": self.seed, "flagged": int(self.flagged.sum()),
        }

    def __repr__(self) -> str:
        return (f"Simulation({self.system_name!r}, {self.refinement}, {self.scheme}, {self.n_paths} paths x "
                f"{self.horizon} steps, tau={self.tau:g}, dt={self.dt:g}, seed={self.seed})")


# ----------------------------------------------------------------------------------------------
def estimate_memory(n_paths: int, horizon: int, n_sub: int, n: int, m: int, store_fine: bool = True) -> int:
    """Bytes allocated by :func:`simulate` for the outputs (estimated before allocating)."""
    n_fine = horizon * n_sub
    b = n_paths * (horizon + 1) * n * 8 + n_paths * horizon * m * 8 + n_paths * (3 * horizon + 4) * 8
    if store_fine:
        b += n_paths * (n_fine + 1) * n * 8
    return int(b)


def _seed(seed) -> int:
    if seed is None:
        return int(np.random.SeedSequence().entropy % (2 ** 64))
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be a non-negative integer (or None to draw one), got {seed!r}.")
    seed = int(seed)
    if not 0 <= seed <= _SEED_MAX:
        raise ValueError(f"seed must lie in [0, 2**64 - 1], got {seed}.")
    return seed


def _spectral_speed(system) -> float:
    try:
        Js = system.jacobian_vertices()
        return float(max(np.max(np.abs(np.linalg.eigvals(J))) for J in Js))
    except Exception:  # noqa: BLE001 - a speed estimate only
        return 0.0


def choose_substeps(system, tau: float, dt: Optional[float] = None) -> tuple[int, float]:
    """Fine steps per sampling interval and the step: ``dt = tau / n_sub``.

    Without ``dt``: ``n_sub = max(100, ceil(10 tau lambda))`` with ``lambda`` the largest modulus of
    an eigenvalue of the (vertex) Jacobians, so that ``|lambda| dt <= 0.1`` (stiff linear systems
    such as the DC motor stay stable under Euler--Maruyama).  With ``dt``: ``n_sub = ceil(tau/dt)``.
    """
    tau = float(tau)
    if not np.isfinite(tau) or tau <= 0:
        raise ValueError(f"tau must be positive, got {tau}.")
    if dt is None:
        lam = _spectral_speed(system)
        n_sub = max(100, int(np.ceil(10.0 * tau * lam)))
    else:
        dt = float(dt)
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt must be positive, got {dt}.")
        if dt > tau:
            raise ValueError(f"dt={dt:g} exceeds the sampling time tau={tau:g}; choose dt <= tau (default tau/100).")
        n_sub = int(np.ceil(tau / dt - 1e-9))
    return n_sub, tau / n_sub


def _commuting(sigmas: np.ndarray, tol: float = 1e-12) -> bool:
    for i in range(len(sigmas)):
        for j in range(i + 1, len(sigmas)):
            c = sigmas[i] @ sigmas[j] - sigmas[j] @ sigmas[i]
            if np.max(np.abs(c)) > tol * max(1.0, np.max(np.abs(sigmas[i])) * np.max(np.abs(sigmas[j]))):
                return False
    return True


def _scheme(system, scheme: str) -> int:
    if scheme not in ("auto", "euler", "milstein"):
        raise ValueError(f"scheme must be 'auto', 'euler' or 'milstein', got {scheme!r}.")
    if system.sigmas is None:
        if scheme == "milstein":
            raise ValueError("Milstein needs a linear diffusion sigma(x) = [sigma_1 x ... sigma_p x].")
        raise ValueError("The simulation kernels need a linear diffusion (sigmas); this system gives a general "
                         "diffusion callable.")
    if scheme == "euler":
        return 0
    comm = _commuting(np.asarray(system.sigmas))
    if scheme == "milstein" and not comm:
        raise ValueError("Milstein without Levy areas needs commuting sigma_i (diagonal noise); use scheme='euler'.")
    return 1 if comm else 0


_DRIFTS: dict = {}


def _drift(system):
    """``(f_into, f_rows, batched, linear)``: the drift for the kernel.

    Nonlinear systems use the abstraction's allocation-free ``f_into(x, u, out)``
    (:func:`stochabs_nb.abstraction.drift_into`: generated from the source of ``f_user`` and checked
    bit for bit against ``system.drift_numba()``, else a copying wrapper) and, where the drift has
    the form for it, the row-wise ``f_rows(X, U, OUT, k)`` (:func:`stochabs_nb.abstraction.drift_rows`)
    that evaluates a whole block of paths in one call.  Both are kept per user function, so a new
    system object with the same drift does not compile them again.  Linear systems get placeholders
    (the kernel uses ``A``, ``B``).
    """
    k = _kern()
    if getattr(system, "is_linear", False):
        return k.zero_drift, k.zero_rows, False, True
    key = getattr(system, "f_user", None)
    if key is not None and key in _DRIFTS:
        return _DRIFTS[key]
    from stochabs_nb.abstraction import drift_into, drift_rows

    fn, _kind = drift_into(system)
    rows = drift_rows(system)
    res = (fn, rows if rows is not None else k.zero_rows, rows is not None, False)
    if key is not None:
        _DRIFTS[key] = res
    return res


def _empty3():
    return np.zeros((0, 0, 0))


def _run_kernel(system, x0s, N, n_sub, dt, seed, scheme_id, mode, u_seq, fb, store_fine, given_dw=None,
                block=None):
    """Allocate the outputs and call the kernel; ``fb`` holds the feedback tables (or None)."""
    k = _kern()
    n, m = system.n, system.m
    n_paths = x0s.shape[0]
    sig = _c(np.asarray(system.sigmas, dtype=np.float64).reshape(-1, n, n))
    sig_sq = _c(sum((s @ s for s in sig), np.zeros((n, n))))
    diag = bool(all(np.count_nonzero(s - np.diag(np.diag(s))) == 0 for s in sig))
    sdiag = _c(np.array([np.diag(s) for s in sig]).reshape(sig.shape[0], n))
    if getattr(system, "is_linear", False):
        A = _c(system.A, dtype=np.float64)
        B = _c(system.B, dtype=np.float64)
    else:
        A = np.zeros((n, n))
        B = np.zeros((n, m))
    f, f_rows, batched, linear = _drift(system)
    dom = system.D.bounding_box()
    n_fine = N * n_sub
    fine = np.empty((n_paths, n_fine + 1, n)) if store_fine else _empty3()
    samples = np.empty((n_paths, N + 1, n))
    inputs_out = np.zeros((n_paths, N, m))
    uidx = np.full((n_paths, N), -1, dtype=np.int64)
    st = np.full((n_paths, N + 1), -1, dtype=np.int64)
    aut = np.full((n_paths, N + 1), -1, dtype=np.int64)
    fstep = np.empty(n_paths, dtype=np.int64)
    fcode = np.empty(n_paths, dtype=np.int64)
    if fb is None:
        fb = dict(inputs=np.zeros((1, m)), eta=1.0, k_lo=np.zeros(n, np.int64), shape=np.ones(n, np.int64),
                  strides=np.ones(n, np.int64), l2s=np.zeros(0, np.int64), use_map=False,
                  letter=np.zeros(1, np.int64), aut_delta=np.zeros((1, 1), np.int64),
                  strategy=np.zeros((1, 1), np.int64), aut_init=0)
    if block is None:
        block = k.DEFAULT_BLOCK
    use_dw = given_dw is not None
    gdw = _c(given_dw, dtype=np.float64) if use_dw else _empty3()
    if use_dw and gdw.shape != (n_paths, n_fine, sig.shape[0]):
        raise ValueError(f"increments must have shape {(n_paths, n_fine, sig.shape[0])}, got {gdw.shape}.")
    k.closed_loop_kernel(
        f, f_rows, bool(batched), linear, A, B, sig, sig_sq, diag, sdiag, scheme_id, _c(x0s, dtype=np.float64), int(N), int(n_sub),
        float(dt), np.uint64(seed), 0, use_dw, gdw, int(mode), _c(u_seq, dtype=np.float64),
        _c(fb["inputs"], dtype=np.float64), float(fb["eta"]), fb["k_lo"], fb["shape"],
        fb["strides"], fb["l2s"], bool(fb["use_map"]), fb["letter"], fb["aut_delta"], fb["strategy"],
        int(fb["aut_init"]), _c(dom.lo, dtype=np.float64),
        _c(dom.hi, dtype=np.float64), bool(store_fine), fine, samples, inputs_out, uidx, st, aut,
        fstep, fcode, int(block))
    return dict(fine=fine if store_fine else None, samples=samples, inputs=inputs_out, uidx=uidx, states=st,
                aut=aut, flag_step=fstep, flag_code=fcode)


def _check_common(system, x0, n_paths, horizon):
    if isinstance(horizon, (bool, np.bool_)) or not isinstance(horizon, (int, np.integer)):
        raise ValueError(f"horizon must be a positive integer number of sampling steps, got {horizon!r}.")
    if horizon <= 0:
        raise ValueError(f"horizon must be a positive number of sampling steps N (times 0, tau, ..., N tau); "
                         f"got {horizon}.")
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
        raise ValueError(f"x0 = {bad.tolist()} lies outside the domain D = {system.D!r}; the abstraction and its "
                         "guarantees only cover initial states in D.")
    return x0s


def _check_memory(n_paths, horizon, n_sub, system, store_fine, memory_budget):
    need = estimate_memory(int(n_paths), int(horizon), n_sub, system.n, system.m, store_fine)
    budget = DEFAULT_MEMORY_BUDGET if memory_budget is None else int(memory_budget)
    if need > budget:
        hint = "pass store_fine=False (keeps only the sampled states), " if store_fine else ""
        raise ValueError(
            f"The simulation would allocate about {need / 2 ** 20:.1f} MiB ({n_paths} paths x {horizon * n_sub} fine "
            f"steps x {system.n} states), over the memory budget of {budget / 2 ** 20:.1f} MiB: {hint}use fewer "
            "paths (run several batches with different seeds), a larger dt, or raise memory_budget.")
    return need


def _input_matrix(u, m, N):
    u = np.asarray(u, dtype=float)
    if u.ndim == 1 and m == 1:
        u = u[:, None]
    if u.ndim == 1 and u.size == m:
        u = np.broadcast_to(u, (N, m))
    if u.shape != (N, m):
        raise ValueError(f"the input sequence must have shape ({N}, {m}) (one input per sampling interval), "
                         f"got {u.shape}.")
    return _c(u)


def simulate_inputs(system, u_seq, x0, n_paths: int, tau: float, *, seed: Optional[int] = None,
                    dt: Optional[float] = None, store_fine: bool = True, scheme: str = "auto",
                    noise: bool = True, memory_budget: Optional[int] = None, increments=None) -> Simulation:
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
    out = _run_kernel(sysu, x0s, N, n_sub, dt, seed, sid, 0, u, None, store_fine, increments)
    return _make(out, system, x0s, N, n_sub, dt, tau, seed, sid, "open-loop", None, store_fine,
                 meta={"noise": bool(noise)})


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
        t_fine=_ro(t_fine), paths=_ro(out["fine"]), t_samples=_ro(t_samples), samples=_ro(out["samples"]),
        inputs=_ro(out["inputs"]), input_indices=_ro(out["uidx"]), abstract_run=abstract,
        abstract_states=_ro(out["states"]) if feedback else None, aut_states=_ro(out["aut"]) if feedback else None,
        flag_step=_ro(out["flag_step"]), flag_code=_ro(out["flag_code"]), seed=int(seed), refinement=refinement,
        scheme="milstein" if sid == 1 else "euler-maruyama", tau=float(tau), dt=float(dt), n_sub=int(n_sub),
        x0=_ro(np.array(x0s[0] if np.all(x0s == x0s[0]) else x0s)), system_name=getattr(system, "name", ""),
        meta=meta)


def _feedback_tables(controller) -> dict:
    model = controller.model
    grid = model.grid
    n = grid.dim
    use_map = not grid.is_box
    l2s = _c(grid.lattice_to_state, dtype=np.int64) if use_map else np.zeros(0, np.int64)
    return dict(
        inputs=_c(np.asarray(model.inputs, dtype=np.float64).reshape(len(model.inputs), -1)),
        eta=float(grid.eta), k_lo=_c(grid.k_lo, dtype=np.int64),
        shape=_c(grid.shape, dtype=np.int64), strides=_c(grid.strides, np.int64),
        l2s=l2s, use_map=use_map, letter=_c(controller.letter_of_state, dtype=np.int64),
        aut_delta=_c(controller.aut_delta, dtype=np.int64),
        strategy=_c(controller.strategy, dtype=np.int64), aut_init=int(controller.aut_init),
        n=n)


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
        raise ValueError(f"x0 = {bad.tolist()} is outside the controller's winning region (no input is defined for "
                         "its abstract state); choose an initial state the controller wins from "
                         "(controller.is_winning(x0)).")
    return s


def simulate(system, controller, x0, n_paths: int, horizon: int, refinement: str = "abstract-run", *,
             seed: Optional[int] = None, dt: Optional[float] = None, store_fine: bool = True, scheme: str = "auto",
             memory_budget: Optional[int] = None, increments=None) -> Simulation:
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
        raise ValueError(f"The controller's symbolic model was built for another system (fingerprint {fp}, this "
                         f"system {system.fingerprint()}); simulate the system the abstraction was computed for.")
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
        states, uidx = states[:N + 1], uidx[:N]
        if np.any(uidx < 0):
            k = int(np.argmax(uidx < 0))
            raise ValueError(f"The abstract run has no input at step {k} (it left the winning region); "
                             "choose a shorter horizon or another x0.")
        u_seq = inputs[uidx]
        points = model.grid.points(states)
        abstract = MappingProxyType({"states": _ro(states.copy()), "input_indices": _ro(uidx.copy()),
                                     "aut_states": _ro(np.asarray(auts)[:N + 1].copy()), "points": _ro(points)})
        out = _run_kernel(system, x0s, N, n_sub, dt, seed, sid, 0, u_seq, None, store_fine, increments)
        out["uidx"] = np.broadcast_to(uidx, (x0s.shape[0], N)).copy()
        return _make(out, system, x0s, N, n_sub, dt, tau, seed, sid, refinement, abstract, store_fine)
    _initial_check(controller, x0s)
    fb = _feedback_tables(controller)
    out = _run_kernel(system, x0s, N, n_sub, dt, seed, sid, 1, np.zeros((N, system.m)), fb, store_fine, increments)
    st = out["states"]
    pts = np.full(out["samples"].shape, np.nan)
    okm = st >= 0
    pts[okm] = model.grid.points(st[okm])
    return _make(out, system, x0s, N, n_sub, dt, tau, seed, sid, refinement, None, store_fine,
                 meta={"abstract_points": _ro(pts)})


def domain_exits(system, controller, x0, n_paths: int, horizon: int, region=None, *,
                 refinement: str = "abstract-run", seed: int = 0, chunk_bytes: int = 64 * 2 ** 20,
                 dt: Optional[float] = None) -> np.ndarray:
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
        out[s0:s0 + k] = sim.left_domain_between_samples(reg)
    return out


def gaussian_increments(seed: int, n_paths: int, n_steps: int, p: int, dt: float = 1.0,
                        first_path: int = 0) -> np.ndarray:
    """The Brownian increments the kernel draws: ``sqrt(dt) * Z``, shape ``(n_paths, n_steps, p)``.

    Path ``i`` uses the stream of path index ``first_path + i``; the normals come from xoshiro256**
    (seeded by splitmix64 from ``(seed, path)``) through Marsaglia's polar method (pairs), in the order
    (step, Brownian component).  A NumPy reference integrator fed with these increments reproduces
    :func:`simulate` exactly.
    """
    seed = _seed(seed)
    out = np.empty((int(n_paths), int(n_steps), int(p)))
    _kern().normals_kernel(np.uint64(seed), int(first_path), out)
    return out * np.sqrt(float(dt))
