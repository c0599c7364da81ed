"""Certificates of incremental stability in the q-th moment (delta-ISS-M_q).

A certificate is a quadratic incremental Lyapunov function (Equation (3.5) (`V`))

    V(x, x') = c * ((x - x')^T P (x - x'))^{q/2},   q in {1, 2},

with ``c = (1/q)^{q/2}`` (``V_scale="lemma"``, Lemma 3.4 (`lem:lyapunov`)) or ``c = 1``
(``V_scale="unscaled"``, the pendulum study's ``V = (x-x')^T P (x-x')``, errata E6), and a
rate ``kappa_hat`` for which

* linear systems: ``P A + A^T P + sum_i sigma_i^T P sigma_i <= -kappa_hat P`` (LMI `LMI`,
  Corollary 3.5 (`corollary`));
* nonlinear systems with linear diffusion: the contraction inequality `contraction` (Remark
  after Corollary 3.5 (`corollary`)) imposed at every vertex of an interval enclosure of the
  Jacobian over ``D x U`` (the LMI is affine in the Jacobian, so the vertices imply the whole
  interval matrix).  The certificate then holds for trajectories whose segments stay in the set
  where the enclosure is valid ("as long as we are interested in its dynamics on D").

:func:`certify` verifies a given ``P`` (best ``kappa_hat`` by a generalized eigenvalue
problem) or searches for one (bisection over an SDP in cvxpy with Clarabel/SCS).
:meth:`Certificate.constants` derives the functions of Definition 3.2 (`delta_PISS_Lya`) and Theorem 3.3 (`the_Lya`) in
the *sound* convention (default; errata E1, E3) or the *paper* convention.

The certificate object itself, its constants and the generator of V are in :mod:`.lyapunov` (re-exported
here); ``optimize="epsilon"`` scores candidate ``P`` by the epsilon lower bound of :mod:`.theorems`.
"""

from __future__ import annotations

import math
import warnings
from typing import Optional

import numpy as np
import scipy.linalg as sla

from stochabs_nb.analysis.lyapunov import (
    Certificate,
    CertificateError,
    LyapunovConstants,
    _choice,
    _real_matrix,
    generator_V,
    symmetric_part,
)
from stochabs_nb.analysis.theorems import epsilon_lower_bound
from stochabs_nb.core import coerce
from stochabs_nb.core import memory as _memory
from stochabs_nb.core.conventions import CONVENTIONS, check_convention
from stochabs_nb.sets.boxes import FiniteSet
from stochabs_nb.systems.system import System

__all__ = [
    "certify",
    "Certificate",
    "LyapunovConstants",
    "CertificateError",
    "SolverFailure",
    "CONVENTIONS",
    "check_convention",
    "generator_V",
]


class SolverFailure(ValueError):
    """The SDP solver failed (an exception, or no usable answer): a solver or numerical problem, not a proof that
    no certificate exists (a :class:`ValueError`, never a :class:`CertificateError`).

    Parameters
    ----------
    *args
        The message: which solver, what it reported, and what to try.
    """


_DEFAULT_SOLVERS = ("CLARABEL", "SCS")


def _check_q(q) -> int:
    hint = (
        "The quadratic Lyapunov function of Equation (3.5) (V) (Lemma 3.4 (lem:lyapunov)) covers q in {1, 2} only: "
        "use q=1 or q=2."
    )
    q = coerce.integer("q", q, hint=hint)
    if q not in (1, 2):
        raise coerce.InputError(f"q={q!r}: {hint}")
    return q


def _import_cvxpy():
    try:
        import cvxpy as cp  # lazy: cvxpy takes seconds to import and only the SDP searches need it
    except ImportError as exc:  # pragma: no cover - cvxpy is a dependency
        raise SolverFailure(
            f"certify searches P by an SDP in cvxpy, which cannot be imported ({exc}); install cvxpy with an SDP "
            "solver (pip install cvxpy clarabel), or pass P=... to verify a given matrix."
        ) from None
    return cp


def _solvers(solver) -> list:
    """The cvxpy solvers to try: ``[solver]`` (checked against the installed ones) or the installed defaults.

    Raises :class:`~stochabs_nb.core.coerce.InputError` naming ``solver`` (and the installed solvers) for an
    unknown or missing one: a configuration error, never reported as infeasibility.
    """
    if solver is not None and not isinstance(solver, str):
        raise coerce.InputError(f"solver must be a cvxpy solver name (a string) or None, got {solver!r}.")
    cp = _import_cvxpy()
    installed = list(cp.installed_solvers())
    if solver is None:
        out = [s for s in _DEFAULT_SOLVERS if s in installed]
        if not out:
            raise SolverFailure(
                f"certify needs an SDP solver: neither {' nor '.join(_DEFAULT_SOLVERS)} is installed (installed "
                f"cvxpy solvers: {', '.join(installed) or 'none'}); pip install clarabel, or pass solver=<name> of "
                "an installed SDP solver."
            )
        return out
    name = solver.strip().upper()
    if name not in installed:
        raise coerce.InputError(
            f"solver={solver!r} is not an installed cvxpy solver; installed: {', '.join(installed) or 'none'} "
            f"(SDP-capable defaults: {', '.join(_DEFAULT_SOLVERS)}). Pass one of them or solver=None."
        )
    return [name]


def _lmi_matrices(system: System, P: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    S = np.einsum("pki,kl,plj->ij", system.sigmas, P, system.sigmas) if system.p else np.zeros_like(P)
    return np.array([P @ J + J.T @ P + S for J in vertices])


def _best_kappa_for_P(system: System, P: np.ndarray, vertices: np.ndarray) -> float:
    """Largest ``k`` with ``M_J + k P <= 0`` for all vertices: ``min_J lambda_min(-M_J, P)``."""
    with coerce.numeric(
        "the rate kappa of the certificate (a generalised eigenvalue of the LMI)", "rescale the system"
    ):
        Ms = _lmi_matrices(system, P, vertices)
        if not np.all(np.isfinite(Ms)):
            raise OverflowError("the LMI matrices overflow for this P")
        k = float(min(sla.eigh(-0.5 * (M + M.T), P, eigvals_only=True)[0] for M in Ms))
    if not math.isfinite(k):
        raise coerce.NumericalRangeError(f"the rate kappa of the certificate is not finite ({k}); rescale the system.")
    return k


def _sampled_check(
    system: System, cert: Certificate, convention: str, n_pairs: int, seed: int, finite_inputs: bool
) -> dict:
    rng = np.random.default_rng(seed)
    D = system.D
    x = D.sample(n_pairs, rng)
    xp = D.sample(n_pairs, rng)
    if isinstance(system.U, FiniteSet):
        pts = system.U.points
        u = pts[rng.integers(len(pts), size=n_pairs)]
        up = u if finite_inputs else pts[rng.integers(len(pts), size=n_pairs)]
    elif system.m:
        u = system.U.sample(n_pairs, rng)
        up = u.copy() if finite_inputs else system.U.sample(n_pairs, rng)
    else:
        u = up = np.zeros((n_pairs, 0))
    k = cert.constants(convention, finite_inputs)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        LV = generator_V(system, cert.P, cert.q, cert.scale, x, xp, u, up)
        Vv = cert.V(x, xp)
        du = np.max(np.abs(u - up), axis=1) if system.m else np.zeros(n_pairs)
        rho = k.rho(du)
        slack = LV + k.kappa * Vv - rho
        rel = slack / np.maximum(Vv, 1e-300)
        # rounding allowance: 1e-7 relative, or 1e-12 of the terms' own size where they dwarf V (badly scaled data)
        tol = np.maximum(1e-7, 1e-12 * (np.abs(LV) + np.abs(k.kappa * Vv) + np.abs(rho)) / np.maximum(Vv, 1e-300))
    ok = np.isfinite(rel)
    out_of_range = int(n_pairs - np.count_nonzero(ok))
    if not ok.any():  # every pair overflowed: nothing was checked (not a failure of the inequality)
        return {
            "n_pairs": int(n_pairs),
            "max_violation": float("nan"),
            "max_slack_rel": float("nan"),
            "worst_pair": None,
            "passed": False,
            "convention": convention,
            "kappa": k.kappa,
            "seed": seed,
            "out_of_range": out_of_range,
            "note": "every sampled pair overflows in floating point (rescale the system): nothing was checked",
        }
    rel = np.where(ok, rel, -np.inf)
    i = int(np.argmax(rel))
    return {
        "n_pairs": int(n_pairs),
        "max_violation": float(max(rel[i], 0.0)),
        "max_slack_rel": float(rel[i]),
        "worst_pair": (x[i].tolist(), xp[i].tolist()),
        "passed": bool(np.all(rel <= np.where(ok, tol, np.inf))),
        "convention": convention,
        "kappa": k.kappa,
        "seed": seed,
        **({"out_of_range": out_of_range} if out_of_range else {}),
    }


#: the LMI data are rescaled for the SDP only when their magnitude leaves this range (else they go in unchanged)
_LMI_SCALE_RANGE = (1e-9, 1e9)


def _lmi_scaled(system, vertices):
    """``(c, sigmas / sqrt(c), vertices / c)``: the LMI ``P J + J^T P + S + k P <= 0`` is homogeneous in
    ``(J, S, k)``, so dividing by ``c`` leaves its solutions ``P`` unchanged and divides the rate by ``c``.  ``c`` is
    the data's magnitude (the geometric mean of the largest and smallest of ``|J|``, ``|sigma|^2``) when the largest
    lies outside :data:`_LMI_SCALE_RANGE` (an SDP solver cannot take entries of 1e300 or 1e-150), else 1
    (well-scaled data are passed exactly as given)."""
    sig = np.asarray(system.sigmas, dtype=float) if system.p else np.zeros((0, system.n, system.n))
    with np.errstate(over="ignore", under="ignore"):
        vals = np.concatenate([np.abs(np.asarray(vertices, dtype=float)).ravel(), (sig * sig).ravel()])
    vals = vals[np.isfinite(vals) & (vals > 0)]
    lo, hi = _LMI_SCALE_RANGE
    if not vals.size or lo <= vals.max() <= hi:
        return 1.0, sig, vertices
    # the geometric mean of the largest and smallest magnitudes: both ends come as close to 1 as they can
    c = math.exp(0.5 * (math.log(vals.max()) + math.log(vals.min())))
    return c, sig / math.sqrt(c), vertices / c


def _sdp_kappa_search(
    system: System, vertices: np.ndarray, solver: Optional[str], tol: float, cond_max: float
) -> tuple[float, np.ndarray]:
    solvers = _solvers(solver)
    cp = _import_cvxpy()

    n = system.n
    c, sigmas, verts = _lmi_scaled(system, vertices)
    Pv = cp.Variable((n, n), symmetric=True)
    kap = cp.Parameter(nonneg=False)
    S_terms = [s.T @ Pv @ s for s in sigmas] if system.p else []
    cons = [Pv >> np.eye(n), Pv << cond_max * np.eye(n)]
    for J in verts:
        M = Pv @ J + J.T @ Pv + (sum(S_terms) if S_terms else 0) + kap * Pv
        cons.append(0.5 * (M + M.T) << 0)
    prob = cp.Problem(cp.Minimize(0), cons)
    failures: list = []  # (solver, what went wrong) of the last feasibility problem without an answer

    def feasible(k: float):
        kap.value = k
        failures.clear()
        for s in solvers:
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    prob.solve(solver=s)
            except Exception as exc:  # noqa: BLE001 - a solver failure: try the next solver, report if all fail
                failures.append((s, f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"))
                continue
            if prob.status in ("optimal", "optimal_inaccurate") and Pv.value is not None:
                P = symmetric_part(Pv.value)
                if np.all(np.isfinite(P)) and np.linalg.eigvalsh(P)[0] > 0:
                    return P
                failures.append((s, f"status {prob.status} but the returned P is not positive definite"))
                continue
            if prob.status in ("infeasible", "infeasible_inaccurate"):
                failures.clear()  # a genuine answer: infeasible
                return None
            failures.append((s, f"status {prob.status}"))
        return None

    # bracket: the LMI implies P(J + k/2 I) + (J + k/2 I)^T P <= 0 for every vertex, so J + k/2 I has no
    # eigenvalue with positive real part: k <= -2 max_J max Re lambda(J)
    hi = -2.0 * max(float(np.max(np.linalg.eigvals(J).real)) for J in verts)
    if hi <= 0:
        return -math.inf, None
    hi *= 1.0 + 1e-9
    lo = 0.0
    with np.errstate(all="ignore"):
        P_lo = feasible(0.0)
    if P_lo is None:
        if failures:  # no solver answered: a solver problem, not a proof of infeasibility
            raise SolverFailure(
                f"The SDP solver{'s' if len(solvers) > 1 else ''} ({', '.join(solvers)}) gave no answer for the "
                f"LMI of {system.name!r} at kappa_hat = 0: "
                + "; ".join(f"{s}: {why}" for s, why in failures)
                + ". This is a solver or scaling problem, not a proof that no certificate exists: try another "
                "solver (solver='SCS' or 'CLARABEL'), rescale the system, or pass P=... to verify a matrix."
            )
        return -math.inf, None
    best_P, best_k = P_lo, _best_kappa_for_P(system, P_lo, vertices)
    lo = max(lo, best_k / c)  # the bisection runs on the scaled LMI; the rates are verified on the system itself
    for _ in range(60):
        if hi - lo <= tol * max(1.0 / c, hi):  # the unscaled rule hi - lo <= tol max(1, hi), in scaled units
            break
        mid = 0.5 * (lo + hi)
        P = feasible(mid)
        if P is None:
            hi = mid
        else:
            k = _best_kappa_for_P(system, P, vertices)
            if k > best_k:
                best_k, best_P = k, P
            lo = max(mid, k / c)
    return best_k, best_P


def _min_condition_P(system: System, vertices: np.ndarray, kappa: float, solver: Optional[str]):
    solvers = _solvers(solver)
    cp = _import_cvxpy()

    n = system.n
    c, sigmas, verts = _lmi_scaled(system, vertices)
    kappa = kappa / c
    Pv = cp.Variable((n, n), symmetric=True)
    t = cp.Variable()
    S_terms = [s.T @ Pv @ s for s in sigmas] if system.p else []
    cons = [Pv >> np.eye(n), Pv << t * np.eye(n)]
    for J in verts:
        M = Pv @ J + J.T @ Pv + (sum(S_terms) if S_terms else 0) + kappa * Pv
        cons.append(0.5 * (M + M.T) << 0)
    prob = cp.Problem(cp.Minimize(t), cons)
    for s in solvers:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                prob.solve(solver=s)
        except Exception:  # noqa: BLE001
            continue
        if prob.status in ("optimal", "optimal_inaccurate") and Pv.value is not None:
            P = symmetric_part(Pv.value)
            if np.all(np.isfinite(P)):
                return P
    return None


def certify(
    system: System,
    q: int,
    P=None,
    kappa_hat: Optional[float] = None,
    *,
    V_scale: str = "lemma",
    kappa: Optional[float] = None,
    rho: Optional[float] = None,
    finite_inputs: Optional[bool] = None,
    optimize: str = "kappa",
    tau: Optional[float] = None,
    mu: float = 0.0,
    kappa_slack: float = 0.02,
    solver: Optional[str] = None,
    tol: float = 1e-3,
    cond_max: float = 1e4,
    check_pairs: int = 2000,
    seed: int = 0,
    strict: bool = False,
) -> Certificate:
    """Certify delta-ISS-M_q with the quadratic V of Equation (3.5) (`V`) (Lemma 3.4 (`lem:lyapunov`), Corollary 3.5
    (`corollary`)).

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
        Needs a linear diffusion ``sigma(x) = [sigma_1 x ... sigma_p x]``.
    q : {1, 2}
        Moment order.
    P : (n, n) array, optional
        Verify this P: the returned ``kappa_hat`` is the largest rate for it (generalized eigenvalue
        problem ``min_J lambda_min(-(P J + J^T P + S), P)``).  A failing P gives ``valid=False``
        (or raises with ``strict=True``).
    kappa_hat : float, optional
        A published rate for P, kept in ``claimed`` (paper convention uses it, sound uses the verified one).
    V_scale : {"lemma", "unscaled"}
        ``"lemma"``: V = ((1/q) d^T P d)^{q/2}; ``"unscaled"``: V = d^T P d (q = 2; errata E6).
    kappa, rho : float, optional
        Published kappa and rho coefficient taken as given in the paper convention (errata E5).
    finite_inputs : bool, optional
        Default of :meth:`Certificate.constants` and of :func:`~stochabs_nb.bisimulation.design` (Remark 5.6
        (`remark5`): the controller uses only ``U_q``, so only u = u' matters).  Default: what the input set is
        (True for a FiniteSet U, False for a box or union of boxes); the case studies pass True explicitly.
    optimize : {"kappa", "epsilon"}
        Without P: ``"kappa"`` maximises kappa_hat by bisection, then picks the best-conditioned P at
        ``(1 - kappa_slack) * kappa_hat_max``; ``"epsilon"`` scans the rate and keeps the P with the
        smallest epsilon lower bound of Theorem 5.3 (`main_theorem2`) at ``tau`` (needs ``tau``; ``mu`` gives the
        input grid ``[U]_mu`` the bound is computed for).
    tau : float, optional
        Sampling time at which ``optimize="epsilon"`` minimises the bound (required there).
    mu : float
        Input quantisation of ``optimize="epsilon"`` (0: none).
    kappa_slack : float
        ``optimize="kappa"``: the fraction in ``[0, 1)`` of the largest rate given up for a better-conditioned P.
    solver : str, optional
        cvxpy solver name (default Clarabel, then SCS).
    tol : float
        Relative tolerance (> 0) of the bisection over the rate.
    cond_max : float
        Largest condition number (>= 1) of the P the SDP may return.
    check_pairs : int
        Random pairs in D for the sampled check of condition (iii) (0 disables).
    seed : int
        Seed (>= 0) of the sampled check.
    strict : bool
        Raise :class:`CertificateError` when a given P fails (else ``valid=False``).

    Returns
    -------
    Certificate
        Its ``kappa_hat`` verified for its ``P`` (a generalised eigenvalue problem), ``valid``, the sampled check and
        a message (a sampled, non-rigorous Jacobian enclosure makes it an estimate).

    Raises
    ------
    InputError
        ``system`` is not a System; ``q`` not in {1, 2}; a bad ``finite_inputs``, ``V_scale``, ``optimize``,
        ``strict``, ``kappa_hat``, ``kappa``, ``rho``, ``tau``, ``mu``, ``kappa_slack`` (not in ``[0, 1)``), ``tol``,
        ``cond_max``, ``check_pairs`` or ``seed``; ``solver`` not a string or not an installed cvxpy solver; ``P`` not a
        finite real ``(n, n)`` matrix, or with entries too large for the LMI in floating point (each naming the
        parameter).
    ValueError
        ``V_scale="unscaled"`` with q = 1; a diffusion that is not linear; ``optimize="epsilon"`` without P and
        without ``tau``; ``P`` not symmetric or not positive definite.
    CertificateError
        No P exists (the LMI is infeasible for every rate > 0: the system is not delta-ISS-M_q on D with a quadratic
        V), or ``strict`` and the given P fails.
    SolverFailure
        No SDP solver is installed, or none answered (a solver problem, not a proof that no certificate exists).
    NumericalRangeError
        The eigenvalues of P or the rate of the LMI cannot be computed in floating point (extreme values).
    MemoryBudgetError
        The sampled check's ``check_pairs`` pairs do not fit the memory budget (counted before sampling).

    References
    ----------
    Lemma 3.4 (``lem:lyapunov``) with the quadratic ``V`` of Equation (3.5) (``V``): for linear systems the LMI
    Equation (3.8) (``LMI``) of Corollary 3.5 (``corollary``), for nonlinear ones the contraction inequality
    Equation (3.9) (``contraction``) at the vertices of a Jacobian enclosure over ``D x U``; the sampled check is of
    Definition 3.2 (``delta_PISS_Lya``) (iii).  A published P that fails the LMI is marked invalid (errata E5
    (docs/errata.md)); ``V_scale="unscaled"``: errata E6; ``optimize="epsilon"`` scores P by Theorem 5.3
    (``main_theorem2``).  The search over P is not from the paper: a bisection over an SDP feasibility problem in
    cvxpy (Clarabel, then SCS).
    """
    if not isinstance(system, System):
        raise coerce.InputError(
            f"system must be a LinearSystem or NonlinearSystem, got {type(system).__name__}; build one with "
            "stochabs_nb.LinearSystem(A, B, sigmas, U, D) or NonlinearSystem(...)."
        )
    q = _check_q(q)
    if finite_inputs is None:
        finite_inputs = isinstance(system.U, FiniteSet)
    finite_inputs = coerce.boolean("finite_inputs", finite_inputs)
    V_scale = _choice("V_scale", V_scale, ("lemma", "unscaled"))
    optimize = _choice("optimize", optimize, ("kappa", "epsilon"))
    strict = coerce.boolean("strict", strict)
    kappa_hat = coerce.real("kappa_hat", kappa_hat, allow_none=True, hint="The published rate for P, or None.")
    kappa = coerce.real("kappa", kappa, allow_none=True, hint="The published kappa, or None.")
    rho = coerce.real("rho", rho, allow_none=True, hint="The published rho coefficient, or None.")
    tau = coerce.real("tau", tau, positive=True, allow_none=True, hint="The sampling time optimize='epsilon' uses.")
    mu = coerce.real("mu", 0.0 if mu is None else mu, nonnegative=True, hint="The input quantisation (0: none).")
    kappa_slack = coerce.real(
        "kappa_slack", kappa_slack, low=0.0, high=1.0, hint="A fraction in [0, 1) of the largest rate given up."
    )
    if kappa_slack >= 1.0:
        raise coerce.InputError(f"kappa_slack must be below 1, got {kappa_slack:g} (a fraction of the rate).")
    tol = coerce.real("tol", tol, positive=True, hint="The relative tolerance of the bisection, e.g. 1e-3.")
    cond_max = coerce.real("cond_max", cond_max, low=1.0, hint="The largest condition number of P, e.g. 1e4.")
    check_pairs = coerce.integer(
        "check_pairs", check_pairs, low=0, hint="Random pairs of the sampled check (0 disables it)."
    )
    seed = coerce.integer("seed", seed, low=0, hint="A non-negative integer seed.")
    if solver is not None:
        _solvers(solver)  # a configuration error is refused before any work
    if V_scale == "unscaled" and q != 2:
        raise ValueError("V_scale='unscaled' (V = d^T P d) is the q = 2 form; use V_scale='lemma' for q = 1.")
    if not system.has_linear_diffusion:
        raise ValueError(
            "certify needs a linear diffusion sigma(x) = [sigma_1 x ... sigma_p x] (Corollary corollary / the "
            "contraction Remark); construct the system with sigmas=[...]."
        )
    if optimize == "epsilon" and P is None and tau is None:
        raise ValueError("optimize='epsilon' needs tau (the sampling time at which to minimise the bound).")
    n = system.n
    vertices = system.jacobian_vertices()
    rigorous = True if system.is_linear else bool(system.jacobian_enclosure()[2])
    claimed = {}
    if kappa_hat is not None:
        claimed["kappa_hat"] = float(kappa_hat)
    if kappa is not None:
        claimed["kappa"] = float(kappa)
    if rho is not None:
        claimed["rho"] = float(rho)
        claimed["rho_power"] = 1.0  # the published rho is linear (pendulum: rho(r) = 8.76 r)
    msg = ""
    if P is not None:
        P = _real_matrix("P", P, (n, n), hint="P is the certificate's symmetric positive definite matrix.")
        with np.errstate(over="ignore", invalid="ignore"):
            big = float(np.abs(P).max())
            if not np.isfinite(big * big * n):
                raise coerce.InputError(
                    f"P has entries up to {big:g}: too large for the LMI to be evaluated in floating point; "
                    "scale P down (V's scale is immaterial)."
                )
        if not np.allclose(P, P.T, atol=1e-12 * max(1.0, big)):
            raise ValueError("P must be symmetric.")
        P = symmetric_part(P)
        with coerce.numeric("the eigenvalues of P", "give a well-scaled symmetric positive definite P"):
            lmin_P = np.linalg.eigvalsh(P)[0]
        if not lmin_P > 0:
            raise ValueError("P must be positive definite (all eigenvalues > 0).")
        with coerce.numeric("the best rate kappa_hat for the given P", "give a better-conditioned P"):
            k = _best_kappa_for_P(system, P, vertices)
        source = "given"
        valid = k > 0
        if not valid:
            msg = (
                f"The given P does not certify delta-ISS-M_{q}: the best rate for it is kappa_hat = {k:.4g} <= 0 "
                f"(the {'LMI `LMI`' if system.is_linear else 'contraction inequality over the Jacobian enclosure'} "
                "fails). Call certify without P to find one."
            )
            if strict:
                raise CertificateError(msg)
        elif kappa_hat is not None and kappa_hat > k * (1 + 1e-9):
            msg = (
                f"The published kappa_hat = {kappa_hat:g} does not hold for this P (LMI violated); "
                f"the best rate for this P is {k:.6g}."
            )
    else:
        k_max, P_opt = _sdp_kappa_search(system, vertices, solver, tol, cond_max)
        if P_opt is None or k_max <= 0:
            raise CertificateError(
                f"No quadratic delta-ISS-M_{q} certificate exists for {system.name!r} on D: the "
                f"{'LMI `LMI`' if system.is_linear else 'contraction LMI over the Jacobian enclosure'} is infeasible "
                "for every kappa_hat > 0. The system is not incrementally stable in this sense on D: add feedback, "
                "shrink D (tighter Jacobian enclosure) or reduce the noise."
            )
        source = "lmi"
        P, k = P_opt, k_max
        if optimize == "kappa":
            Pc = _min_condition_P(system, vertices, (1 - kappa_slack) * k_max, solver)
            if Pc is not None:
                kc = _best_kappa_for_P(system, Pc, vertices)
                if kc > 0:
                    P, k = Pc, kc
        else:  # optimize == "epsilon" (checked above)
            P, k = _optimize_for_epsilon(system, q, vertices, k_max, P_opt, tau, V_scale, finite_inputs, solver, mu)
        P = P / np.linalg.eigvalsh(P)[0]  # normalise lambda_min(P) = 1 (V's scale is immaterial)
        valid = True
    if not rigorous:
        why = getattr(system.jacobian_enclosure(), "message", "") if not system.is_linear else ""
        msg = (msg + " " if msg else "") + (
            "Estimate: the Jacobian enclosure was sampled, not rigorous"
            + (f" ({why})" if why else "")
            + "; give jacobian_bounds, or a drift the "
            "interval arithmetic can read, for a rigorous certificate "
            "(docs/enclosures.md)."
        )
    cert = Certificate(
        q=q,
        P=P,
        kappa_hat=float(k),
        V_scale=V_scale,
        valid=bool(valid),
        source=source,
        claimed=claimed,
        rigorous_enclosure=rigorous,
        n=n,
        L_u=float(system.L_u),
        widths_D=np.array(system.D.bounding_box().widths),
        system_fingerprint=system.fingerprint(),
        is_linear=system.is_linear,
        finite_inputs_default=bool(finite_inputs),
        message=msg,
    )
    if check_pairs:
        # the pairs, their inputs, drifts and diffusion differences (N x n x p), counted before sampling them
        per_pair = 8 * (system.n * (8 + 2 * system.p) + 4 * max(system.m, 1) + 16)
        _memory.check(
            float(check_pairs) * per_pair,
            f"the sampled check of {check_pairs} pairs",
            suggestion="Give fewer check_pairs (e.g. 2000).",
        )
        conv = "sound" if valid else "paper"
        object.__setattr__(cert, "sampled_check", _sampled_check(system, cert, conv, check_pairs, seed, finite_inputs))
    return cert


def _optimize_for_epsilon(system, q, vertices, k_max, P_opt, tau, V_scale, finite_inputs, solver, mu=0.0):
    best = (math.inf, P_opt, _best_kappa_for_P(system, P_opt, vertices))
    for slack in (0.0, 0.02, 0.05, 0.1, 0.2, 0.35, 0.5):
        Pc = P_opt if slack == 0.0 else _min_condition_P(system, vertices, (1 - slack) * k_max, solver)
        if Pc is None:
            continue
        kc = _best_kappa_for_P(system, Pc, vertices)
        if kc <= 0:
            continue
        trial = Certificate(
            q=q,
            P=Pc,
            kappa_hat=kc,
            V_scale=V_scale,
            valid=True,
            source="lmi",
            claimed={},
            rigorous_enclosure=True,
            n=system.n,
            L_u=float(system.L_u),
            widths_D=np.array(system.D.bounding_box().widths),
            system_fingerprint=system.fingerprint(),
            is_linear=system.is_linear,
            finite_inputs_default=finite_inputs,
        )
        try:
            eps = epsilon_lower_bound(system, trial, tau, theorem="beta", finite_inputs=finite_inputs, mu=mu)
        except ValueError:
            continue
        if eps < best[0]:
            best = (eps, Pc, kc)
    return best[1], best[2]
