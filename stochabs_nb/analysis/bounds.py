"""Moment bounds ``h(sigma, tau)`` on the mismatch between noisy and noise-free trajectories.

Every method returns a bound on the **second moment** ``E ||xi_{x u}(tau) - xibar_{x u}(tau)||^2``
(inf-norm), uniformly over initial states ``x`` in ``D`` and constant inputs ``u`` in ``U``
(errata E2: for ``q = 1`` the theorems then need ``sqrt(h)``, Jensen).

Methods
-------
``"corollary1"``
    Corollary 3.10 (`corollary1`), Equation (9.9) (`up_bound3`) (linear systems). Paper convention as printed
    (``e^{-kappa_hat t} int_0^t g(s)^2 ds``); sound convention with the comparison lemma
    (``int_0^t e^{-kappa_hat (t-s)} g(s)^2 ds``, errata E1).  The ``||e^{As}||`` integrals are
    computed by quadrature on a fine grid.
``"lem_moment_est"``
    Lemma 3.9 (`lem:moment est`), Equation (9.7) (`up_bound2`) (systems with ``f(0,0)=0``, ``sigma(0)=0``).  Sound: the
    same chain with the comparison lemma in both Gronwall steps.
``"lemma3"``
    Lemma 3.7 (`lemma3`), Equation (9.4) (`up_bound1`) (``q >= 2``, convex V).  Sound: comparison lemma, sound beta,
    gamma.
``"exact_linear"``
    Linear systems: the exact worst case over ``D x U`` (or D's vertices x the given finite inputs) of
    ``E ||xi(tau) - xibar(tau)||_2^2 >= E ||.||_inf^2`` from the moment ODEs; a PSD quadratic form in ``(x, u)``, so
    the maximum over the box is at a vertex.  Valid in both conventions.
``"contraction"``
    Nonlinear systems with linear diffusion: the certificate itself bounds the mismatch:
    ``E W(tau) <= (1 + 1/delta) int_0^tau e^{-(kappa_hat - delta l)(tau - s)} ||xibar(s)||_S^2 ds``
    with ``W = e^T P e``, ``l = lambda_max(P^{-1} S)``, ``S = sum_i sigma_i^T P sigma_i``, minimised over ``delta``;
    ``||xibar(s)||_S`` bounded by the pointwise minimum (in s) over reference points c in D (the origin, D's
    centre, each input's approximate equilibrium, accepted by its residual ``f(c, u)``, which the bound keeps) of
    contraction towards c: ``||c||_S + sqrt(l) (e^{-k0 s/2} max_D ||x - c||_P + 2 ||f(c, u)||_P (1 - e^{-k0 s/2})/k0)``,
    ``k0 >= kappa_hat`` the noise-free contraction rate.  ``E ||e||_inf^2 <= max_i (P^{-1})_ii E W``.  Assumes the
    segments between xi, xibar and the reference points stay where the Jacobian enclosure holds (dynamics on D).

``weight="P"`` (``exact_linear`` and ``contraction``): a bound on ``E (xi - xibar)^T P (xi - xibar)`` instead.
Derivations: docs/sound_moment_bounds.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from scipy.integrate import cumulative_trapezoid, simpson
from scipy.optimize import root

from stochabs_nb.analysis.lyapunov import Certificate, _choice, _convention, psqrt, vertex_max_quadratic
from stochabs_nb.core import coerce
from stochabs_nb.core.display import compact_repr, html_table
from stochabs_nb.core.paper import cite_if_label
from stochabs_nb.sets.boxes import FiniteSet
from stochabs_nb.systems.system import System, inf_norm

__all__ = ["moment_bound", "MomentBound", "METHODS", "WEIGHTS", "default_method", "exact_linear_mismatch"]

METHODS = ("corollary1", "lem_moment_est", "lemma3", "exact_linear", "contraction")
_N_QUAD = 2000  # quadrature intervals (even, for Simpson)
#: most vertices of D (times the inputs) the vertex maxima enumerate; counted before enumerating
MAX_VERTICES = 1 << 18


def _check_cert_system(system, cert) -> None:
    """Refuse a certificate made for another system (its fingerprint differs) and arguments of the wrong kind."""
    if not isinstance(system, System):
        raise coerce.InputError(f"system must be a LinearSystem or NonlinearSystem, got {type(system).__name__}.")
    if not isinstance(cert, Certificate):
        raise coerce.InputError(
            f"cert must be a Certificate (from stochabs_nb.certify(system, q)), got {type(cert).__name__}."
        )
    fp = getattr(cert, "system_fingerprint", "")
    if fp and fp != system.fingerprint():
        raise coerce.InputError(
            f"cert was made for another system (certificate fingerprint {fp}, {system.name!r} has "
            f"{system.fingerprint()}): its P and rate say nothing about this one. Certify this system: "
            "certify(system, q)."
        )
    if getattr(cert, "n", system.n) != system.n:
        raise coerce.InputError(f"cert is for dimension n = {cert.n}, the system has n = {system.n}.")


def _vertex_count(S) -> int:
    """Vertices of a box / union of boxes (``sum 2^n``), or the points of a finite set, counted without building.

    (A private stand-in for a vertex count of :mod:`stochabs_nb.sets`.)
    """
    if isinstance(S, FiniteSet):
        return len(S)
    return sum(2 ** int(np.asarray(b.lo).size) for b in _boxes(S))


def _require_vertices(count: int, what: str, method: str, n_inputs: int = 1) -> None:
    if count > MAX_VERTICES:
        tail = (
            f" The {n_inputs} inputs are the finite input set U_q: a larger input quantisation mu gives fewer."
            if n_inputs > 1
            else ""
        )
        raise coerce.InputError(
            f"method={method!r} maximises over {what}: {count:.3g} points, more than the {MAX_VERTICES} it "
            f"enumerates (2^n grows with the state dimension). Use method='corollary1' (no enumeration), a "
            f"smaller state dimension, or pass h=... to design.{tail}"
        )


@dataclass(frozen=True)
class MomentBound:
    """A bound ``h`` on ``E ||xi(tau) - xibar(tau)||^2`` (second moment, inf-norm).

    Attributes
    ----------
    value : float
        The bound ``h(sigma, tau)`` (finite, >= 0).
    method : str
        One of :data:`METHODS`.
    convention : {"sound", "paper"}
        The convention it was computed in.
    tau : float
        The time it bounds the mismatch at.
    equation : str
        The paper label implemented (``up_bound1``, ``up_bound2``, ``up_bound3``), or the toolkit's own method
        (moment ODEs, contraction) in words.
    notes : tuple of str
        How it was computed (norms, rates, the worst vertex, what it assumes).
    weight : {"inf-norm", "P"}
        ``"inf-norm"``: ``value`` bounds ``E ||xi(tau) - xibar(tau)||_inf^2``; ``"P"``: it bounds
        ``E (xi(tau) - xibar(tau))^T P (xi(tau) - xibar(tau))`` with the certificate's P.

    References
    ----------
    The function ``h(sigma, t)`` of Equation (3.10) (``mismatch1``): Lemma 3.7 (``lemma3``) (Equation (9.4)
    (``up_bound1``)), Lemma 3.9 (``lem:moment est``) (Equation (9.7) (``up_bound2``)) and Corollary 3.10
    (``corollary1``) (Equation (9.9) (``up_bound3``)); always the second moment, so that q = 1 needs ``sqrt(h)``:
    errata E2 (docs/errata.md).  The methods ``exact_linear`` and ``contraction`` are not from the paper
    (docs/sound_moment_bounds.md).
    """

    value: float
    method: str
    convention: str
    tau: float
    equation: str
    notes: tuple = ()
    weight: str = "inf-norm"

    def __float__(self) -> float:
        return float(self.value)

    @property
    def reference(self) -> str:
        """Where the bound comes from, for a reader: ``"Equation (9.9) (up_bound3)"`` or the project's own method."""
        return cite_if_label(self.equation)

    def __repr__(self) -> str:
        return compact_repr(
            "MomentBound",
            [("value", self.value), ("method", self.method), ("convention", self.convention), ("tau", self.tau)]
            + ([("weight", self.weight)] if self.weight != "inf-norm" else []),
        )

    def _repr_html_(self) -> str:
        what = "E (xi - xibar)^T P (xi - xibar)" if self.weight == "P" else "E ||xi(tau) - xibar(tau)||_inf^2"
        rows = [
            ("h(sigma, tau)", self.value),
            ("bounds", what),
            ("tau", self.tau),
            ("method", self.method),
            ("from", self.reference),
            ("convention", self.convention),
        ] + [("note", n) for n in self.notes]
        return html_table(f"Moment bound ({self.convention} convention)", rows)


def default_method(system: System, convention: str) -> str:
    """``exact_linear`` / ``contraction`` (sound) and ``corollary1`` / ``lem_moment_est`` (paper).

    Parameters
    ----------
    system : System
        The system (only its linearity is read).
    convention : {"sound", "paper"}
        The convention.

    Returns
    -------
    str
        The method :func:`moment_bound` uses for ``method="auto"``.

    Raises
    ------
    InputError
        ``convention`` is neither ``"sound"`` nor ``"paper"``, or ``system`` is not a System.

    References
    ----------
    The paper convention uses Corollary 3.10 (``corollary1``) for linear systems and Lemma 3.9 (``lem:moment est``)
    otherwise, as the case studies do; the sound defaults (the exact moment ODEs, the certificate's contraction) are
    not from the paper (errata E1, E2 (docs/errata.md); docs/sound_moment_bounds.md).
    """
    convention = _convention(convention)
    if not isinstance(system, System):
        raise coerce.InputError(f"system must be a LinearSystem or NonlinearSystem, got {type(system).__name__}.")
    if convention == "paper":
        return "corollary1" if system.is_linear else "lem_moment_est"
    return "exact_linear" if system.is_linear else "contraction"


def _sup_norm(S, norm: str) -> float:
    if isinstance(S, FiniteSet):
        pts = S.points
        return float(np.max(np.abs(pts))) if norm == "inf" else float(np.max(np.linalg.norm(pts, axis=1)))
    return S.sup_norm() if norm == "inf" else S.sup_norm2()


def _mat_norm(M: np.ndarray, norm: str) -> np.ndarray:
    """Induced norm of a stack of matrices (..., n, k)."""
    if norm == "inf":
        return np.max(np.sum(np.abs(M), axis=-1), axis=-1)
    return np.linalg.norm(M, ord=2, axis=(-2, -1))


def _kappa_hat(cert: Certificate, convention: str) -> float:
    if convention == "paper":
        if "kappa_hat" in cert.claimed:
            return float(cert.claimed["kappa_hat"])
        if "kappa" in cert.claimed:
            return 2.0 * float(cert.claimed["kappa"])  # kappa = kappa_hat / 2 (Lemma 3.4 (lem:lyapunov))
    return cert.kappa_hat


def _S_P(system: System, P: np.ndarray) -> np.ndarray:
    if not system.p:
        return np.zeros_like(P)
    return np.einsum("pki,kl,plj->ij", system.sigmas, P, system.sigmas)


def _time_grid(tau: float, N: int = _N_QUAD) -> np.ndarray:
    return np.linspace(0.0, tau, N + 1)


def _integrate_kernel(values: np.ndarray, s: np.ndarray, tau: float, rate: float, convention: str) -> float:
    """``e^{-rate tau} int g`` (paper) or ``int e^{-rate (tau - s)} g(s) ds`` (sound, comparison lemma)."""
    if convention == "paper":
        return math.exp(-rate * tau) * float(simpson(values, x=s))
    return float(simpson(np.exp(-rate * (tau - s)) * values, x=s))


def _linear_AB(system: System, linearize: bool):
    if system.is_linear:
        return system.A, system.B
    if not linearize:
        raise ValueError(
            f"This method needs a linear system ({system.name!r} is nonlinear). In the sound convention use "
            "method='contraction' or 'lem_moment_est'; convention='paper' applies it to the linearisation at the "
            "origin, as the paper's pendulum study evidently did (not a bound for the nonlinear system)."
        )
    z = np.zeros(system.n)
    u0 = np.zeros(system.m)
    A = system.jacobian(z, u0)
    h = 1e-6
    B = np.column_stack([(system.f(z, u0 + h * e) - system.f(z, u0 - h * e)) / (2 * h) for e in np.eye(system.m)])
    return A, B


def _corollary1(system, cert, tau, convention, norm, linearize):
    A, B = _linear_AB(system, linearize)
    P = cert.P
    n = system.n
    S = _S_P(system, P)
    lmax_S = float(np.linalg.eigvalsh(S)[-1]) if system.p else 0.0
    lmin = cert.lambda_min
    kh = _kappa_hat(cert, convention)
    s = _time_grid(tau)
    E = sla.expm(A[None, :, :] * s[:, None, None])
    nE = _mat_norm(E, norm)
    nEB = _mat_norm(E @ B, norm)
    G = cumulative_trapezoid(nEB, s, initial=0.0)
    if convention == "sound" and norm == "2":
        # xibar^T S xibar <= lambda_max(S) ||xibar||_2^2 and ||xibar(s)||_2 <= ||e^{As}||_2 sup_D ||x||_2
        # + int ||e^{Ar} B||_2 dr sup_U ||u||_2: the 2-norm chain needs 2-norm sup terms and no factor n
        # (the inf-norm sup terms with the factor n miss sqrt(m/n) on the input term when m > n)
        g = nE * _sup_norm(system.D, "2") + G * _sup_norm(system.U, "2")
        coef = lmax_S / lmin
    else:
        # inf-norm chain: ||xibar||_2^2 <= n ||xibar||_inf^2.  The published pendulum h (paper convention) used
        # 2-norms for the matrices but inf-norm sup terms (errata E8)
        g = nE * _sup_norm(system.D, "inf") + G * _sup_norm(system.U, "inf")
        coef = n * lmax_S / lmin
    val = coef * _integrate_kernel(g * g, s, tau, kh, convention)
    notes = [f"norm={norm}", f"kappa_hat={kh:g}"]
    if convention == "sound" and norm == "2":
        notes.append("2-norm chain: lambda_max(S)/lambda_min(P) with 2-norm sup terms over D and U")
    if not system.is_linear:
        notes.append(
            "applied to the linearisation at the origin (paper convention; not a bound for the nonlinear system)"
        )
    return val, tuple(notes)


def exact_linear_mismatch(system: System, tau: float, x, u) -> np.ndarray:
    """``E[(xi(tau) - xibar(tau))(xi(tau) - xibar(tau))^T]`` of a linear SDE from ``x`` under constant ``u``.

    With ``zeta = (xi, u)``: ``d zeta = Abar zeta dt + sum_i sigmabar_i zeta dW_i`` and the second
    moment ``X = E zeta zeta^T`` obeys ``X' = Abar X + X Abar^T + sum_i sigmabar_i X sigmabar_i^T``; the
    covariance of ``xi`` is the mismatch covariance since ``E xi = xibar`` (linear drift).

    Parameters
    ----------
    system : LinearSystem
    tau : float
        Time (> 0).
    x : (n,) array_like
        Initial state.
    u : (m,) array_like
        Constant input.

    Returns
    -------
    (n, n) ndarray
        The mismatch covariance at ``tau``.

    Raises
    ------
    InputError
        ``system`` is not a linear System; ``tau`` not a positive number; ``x`` (``u``) not ``n`` (``m``) real
        numbers (each naming the parameter).
    NumericalRangeError
        The matrix exponentials overflow in floating point (``tau`` too large for the dynamics).

    References
    ----------
    Not from the paper: the second-moment ODE of a linear SDE (Ito's formula; docs/sound_moment_bounds.md).  Its
    worst case over ``D x U`` is the sound convention's ``h`` of Equation (3.10) (``mismatch1``) for linear
    systems, in place of Corollary 3.10 (``corollary1``) (errata E1, E2 (docs/errata.md)).
    """
    if not isinstance(system, System) or not system.is_linear:
        raise coerce.InputError(f"system must be a LinearSystem, got {type(system).__name__}.")
    n, m = system.n, system.m
    tau = coerce.real("tau", tau, positive=True, hint="tau is the time (> 0).")
    x = coerce.real_array("x", x, hint=f"x is an initial state of dimension {n}.").reshape(-1)
    u = coerce.real_array("u", u, allow_empty=True, hint=f"u is a constant input of dimension {m}.").reshape(-1)
    if x.size != n:
        raise coerce.InputError(f"x must have {n} entries (the state dimension), got {x.size}.")
    if u.size != m:
        raise coerce.InputError(f"u must have {m} entries (the input dimension), got {u.size}.")
    with coerce.numeric(f"the mismatch covariance at tau={tau:g}", "use a smaller tau"):
        with np.errstate(over="ignore", invalid="ignore"):
            Ab, sig = _augmented(system)
            L = _lyap_generator(Ab, sig)
            z = np.concatenate([x, u])
            X = (sla.expm(L * tau) @ np.outer(z, z).ravel()).reshape(n + m, n + m)
            mvec = sla.expm(Ab * tau) @ z
            out = X[:n, :n] - np.outer(mvec[:n], mvec[:n])
    if not np.all(np.isfinite(out)):
        raise coerce.NumericalRangeError(
            f"the mismatch covariance at tau={tau:g} is not finite (expm overflows in floating point); use a smaller "
            "tau."
        )
    return out


def _augmented(system):
    n, m = system.n, system.m
    Ab = np.zeros((n + m, n + m))
    Ab[:n, :n] = system.A
    Ab[:n, n:] = system.B
    sig = []
    for s in system.sigmas:
        sb = np.zeros((n + m, n + m))
        sb[:n, :n] = s
        sig.append(sb)
    return Ab, sig


def _lyap_generator(Ab, sig):
    k = Ab.shape[0]
    I = np.eye(k)
    L = np.kron(Ab, I) + np.kron(I, Ab)
    for sb in sig:
        L = L + np.kron(sb, sb)
    return L


def _exact_linear(system, tau, weight=None, inputs=None, P=None):
    """Worst case over the vertices of D x U (or D's vertices x the given ``inputs``) of ``E e^T Pi e``.

    ``Pi = I`` (``weight=None``: ``E ||e||_2^2 >= E ||e||_inf^2``) or ``Pi = P`` (``weight="P"``).  The value is a
    PSD quadratic form in ``z = (x, u)`` (it is ``Tr(Pi Cov_z) >= 0``), convex, so its maximum over a box is at a
    vertex; for a fixed input it is convex in x, so D's vertices suffice for each of finitely many inputs.
    """
    if not system.is_linear:
        raise ValueError("method='exact_linear' needs a LinearSystem; for nonlinear systems use 'contraction'.")
    n, m = system.n, system.m
    Ab, sig = _augmented(system)
    L = _lyap_generator(Ab, sig)
    k = n + m
    Pi = np.zeros((k, k))
    Pi[:n, :n] = np.eye(n) if weight is None else P
    # Tr(Pi X[:n,:n]) = vec(Pi) . expm(L tau) vec(z z^T) = z^T Q1 z
    Q1 = (sla.expm(L.T * tau) @ Pi.ravel()).reshape(k, k)
    Phi = sla.expm(Ab * tau)
    Q2 = Phi.T @ Pi @ Phi
    Q = 0.5 * (Q1 + Q1.T) - Q2
    Q = 0.5 * (Q + Q.T)
    nU = len(inputs) if inputs is not None else _vertex_count(system.U)
    _require_vertices(_vertex_count(system.D) * nU, "the vertices of D times the inputs", "exact_linear", nU)
    Dv = _domain_vertices(system.D, "exact_linear")
    if inputs is not None:
        Uv = np.asarray(inputs, float)  # (k, m), normalised by moment_bound
    else:
        Uv = system.U.points if isinstance(system.U, FiniteSet) else system.U.vertices()
    Z = np.array([np.concatenate([x, u]) for x in Dv for u in Uv])
    vals = np.einsum("ni,ij,nj->n", Z, Q, Z)
    i = int(np.argmax(vals))
    w = np.linalg.eigvalsh(Q)
    notes = (f"worst vertex x={Z[i, :n].tolist()}, u={Z[i, n:].tolist()}", f"quadratic form PSD up to {w[0]:.2e}")
    if inputs is not None:
        notes = notes + ("over the given finite inputs",)
    return float(max(vals[i], 0.0)), notes


def _xi_moment_bound(system, cert, s, kh):
    """Sound bound on ``E ||xi(s)||_inf^2`` from ``x in D`` under inputs in ``U`` (Lemma 3.9 (`lem:moment est`), step
    2).

    ``W0 = xi^T P xi`` satisfies ``L W0 <= -(kappa_hat/2) W0 + (2/kappa_hat) n ||sqrt P||^2 L_u^2 ||u||^2`` (LMI plus a
    Young split of the input term), so
    ``E W0(s) <= W0(0) e^{-kappa_hat s/2} + 4 n ||sqrt P||^2 L_u^2 ||u||^2 / kappa_hat^2``
    uniformly in time.  The paper's first term (``n lambda_max``, rate ``kappa_tilde/2 <= kappa_hat/2``) is kept,
    so that the sound bound is never below the printed one for the same certificate.
    """
    n = system.n
    lmin, lmax = cert.lambda_min, cert.lambda_max
    X = _sup_norm(system.D, "inf")
    Umax = _sup_norm(system.U, "inf")
    sP = inf_norm(psqrt(cert.P))
    kt = cert.q * kh / 2.0
    inp = 4.0 * n * sP**2 * system.L_u**2 * Umax**2 / kh**2
    return (n * lmax * X**2 * np.exp(-kt * s / 2) + inp) / lmin


def _lem_moment_est(system, cert, tau, convention):
    n, p = system.n, system.p
    q = cert.q
    P = cert.P
    lmin, lmax = cert.lambda_min, cert.lambda_max
    sP = inf_norm(psqrt(P))
    Z = system.Z
    X = _sup_norm(system.D, "inf")
    Umax = _sup_norm(system.U, "inf")
    kh = _kappa_hat(cert, convention)
    if convention == "paper":
        kt = q * kh / 2.0  # kappa_tilde
        val = (
            2
            * sP**2
            * n**2
            * min(n, p)
            * Z**2
            * math.exp(-2 * kt * tau / q)
            / (lmin**2 * kt)
            * (lmax * (1 - math.exp(-kt * tau / 2)) * X**2 + sP**2 * system.L_u**2 * Umax**2 * tau / (math.e * kt))
        )
        return float(val), (f"kappa_tilde={kt:g}", "Equation (9.7) (up_bound2) as printed")
    s = _time_grid(tau)
    Csig = sP**2 * n * min(n, p) * Z**2
    xi2 = _xi_moment_bound(system, cert, s, kh)
    val = Csig * float(simpson(np.exp(-kh * (tau - s)) * xi2, x=s)) / lmin
    return float(val), (f"kappa_hat={kh:g}", "comparison lemma in both Gronwall steps (errata E1)")


def _lemma3(system, cert, tau, convention):
    if cert.q < 2:
        raise ValueError(
            "Lemma 3.7 (lemma3) (Equation (9.4) (up_bound1)) needs q >= 2; use method='lem_moment_est' or "
            "'corollary1' for q = 1."
        )
    n, p = system.n, system.p
    q = cert.q
    H = (2.0 if cert.V_scale == "unscaled" else 1.0) * cert.P  # Hessian d_xx V of the quadratic V
    sH2 = inf_norm(psqrt(H)) ** 2
    Z = system.Z
    X = _sup_norm(system.D, "inf")
    Umax = _sup_norm(system.U, "inf")
    k_gen = cert.constants(convention, finite_inputs=False)
    s = _time_grid(tau)
    if convention == "paper":
        inner = (k_gen.beta(X**q, s) + k_gen.gamma(Umax)) ** (2.0 / q)
        val = 0.5 * sH2 * n * min(n, p) * Z**2 * _integrate_kernel(inner, s, tau, k_gen.kappa, "paper")
        return float(val / k_gen.alpha_lo), ("Equation (9.4) (up_bound1) as printed",)
    # sound: the printed chain with the comparison lemma (kernel e^{-kappa (t-s)}) and gamma = rho/(kappa alpha_lo)
    # (errata E1); beta keeps the printed alpha_hi = c (n lambda_max)^{q/2}, kappa = kappa_hat/2 (general inputs)
    beta_coef = cert.scale * (n * cert.lambda_max) ** (q / 2.0) / k_gen.alpha_lo
    inner = (beta_coef * X**q * np.exp(-k_gen.kappa * s) + float(k_gen.gamma(Umax))) ** (2.0 / q)
    val = 0.5 * sH2 * n * min(n, p) * Z**2 * _integrate_kernel(inner, s, tau, k_gen.kappa, "sound")
    return float(val / k_gen.alpha_lo), ("comparison lemma; gamma = rho/(kappa alpha_lo) (errata E1)",)


_FP_SLACK = 1e-12  # relative allowance for the floating-point evaluation of f in a residual


def _boxes(S):
    """The boxes of a BoxUnion, or ``(S,)`` for a single Box."""
    return tuple(getattr(S, "boxes", (S,)))


def _domain_vertices(D, method: str = "contraction") -> np.ndarray:
    _require_vertices(_vertex_count(D), "the vertices of D", method)
    return np.concatenate([b.vertices() for b in _boxes(D)])


def _noise_free_rate(system, cert, convention, kh):
    """Rate ``k0`` with ``P J + J^T P <= -k0 P`` on every vertex of the Jacobian enclosure.

    Sound convention: ``min_J lambda_min(-(P J + J^T P), P)`` over the vertices (the LMI is affine in J, so the
    vertices imply the whole interval matrix).  It is ``>= kappa_hat`` (the contraction LMI has ``+S >= 0`` on the
    left).  Paper convention: ``kappa_hat`` as taken.
    """
    if convention == "paper":
        return kh
    P = cert.P
    return min(float(sla.eigh(-(P @ J + J.T @ P), P, eigvals_only=True)[0]) for J in system.jacobian_vertices())


def _approx_equilibrium(system, u):
    """A point near an equilibrium of ``f(., u)`` in D (``scipy.optimize.root``), or None.

    The point is kept whatever the solver's ``success`` flag says: the bound uses its residual ``f(c, u)``, so any
    point of D gives a valid bound (a poor one is simply not the minimum).
    """
    for guess in (np.asarray(_boxes(system.D)[0].center, float), np.zeros(system.n)):
        try:
            sol = root(lambda x: system.f(x, u), guess, jac=lambda x: system.jacobian(x, u), tol=1e-14)
            x = np.asarray(sol.x, float)
            for _ in range(2):  # Newton polish (the residual is what counts)
                step = np.linalg.solve(system.jacobian(x, u), system.f(x, u))
                if not np.all(np.isfinite(step)):
                    break
                x = x - step
        except Exception:  # noqa: BLE001 - a failed search only loses a candidate
            continue
        if np.all(np.isfinite(x)) and bool(system.D.contains(x, 0.0)):
            return x
    return None


def _common_points(system):
    """Reference points used for every input: the origin (if in D) and the centres of D's boxes (if in D)."""
    pts = []
    for c in [np.zeros(system.n)] + [np.asarray(b.center, float) for b in _boxes(system.D)]:
        if bool(system.D.contains(c, 0.0)) and not any(np.array_equal(c, d) for d in pts):
            pts.append(c)
    return pts


def _p_norm(P, v) -> float:
    return math.sqrt(max(float(v @ P @ v), 0.0))


def _residual_bound(system, P, c, u, sqrt_vm, scale):
    """``||f(c, u)||_P`` plus an allowance for the rounding of the evaluation of f."""
    r = np.asarray(system.f(c, u), float)
    b = _p_norm(P, r) + sqrt_vm * _FP_SLACK * (1.0 + scale)
    if not math.isfinite(b):  # a NaN would vanish in the max over inputs/boxes (nan > x is False): refuse it here
        raise coerce.NumericalRangeError(
            f"the drift's residual ||f(c, u)||_P at the reference point c = {np.asarray(c).tolist()}, u = "
            f"{np.asarray(u).tolist()} is not finite ({b}); the contraction moment bound needs f finite on D x U."
        )
    return b


def _groups(system, P, inputs, sqrt_vm):
    """Input groups, each with its reference points ``c`` and bounds ``b_c >= sup_u ||f(c, u)||_P`` over the group.

    With finite inputs (given, or a FiniteSet U) each input is a group of its own (exact evaluation), with its
    approximate equilibrium among the points.  For a Box / BoxUnion U one group covers all of U, with the
    equilibria of the box centres among the points: ``b_c`` is the maximum over U's vertices for a LinearSystem
    (``||f(c, u)||_P`` is convex in u), else per box ``||f(c, u_B)||_P + sqrt(max s^T P s) L_u hw_B`` (``u_B`` the
    box centre, ``hw_B`` its half width; ``L_u`` an inf-norm Lipschitz constant in u on D x U).
    Returns a list of ``(label, points, b)`` and notes.
    """
    notes = []
    Dv = _domain_vertices(system.D)
    common = _common_points(system)

    def scale_at(us):
        return max(float(np.max(np.abs(system.f(v, u)), initial=0.0)) for v in Dv for u in us)

    if inputs is None and isinstance(system.U, FiniteSet):
        inputs = system.U.points
    nU = len(inputs) if inputs is not None else (1 if system.m == 0 else _vertex_count(system.U))
    _require_vertices(len(Dv) * nU, "the vertices of D times the inputs", "contraction", nU)
    if inputs is not None or system.m == 0:
        us = inputs if inputs is not None else [np.zeros(0)]
        out = []
        for u in us:
            u = np.asarray(u, float)
            pts = list(common)
            xe = _approx_equilibrium(system, u)
            if xe is not None:
                pts.append(xe)
            sc = scale_at([u])
            out.append((u, pts, np.array([_residual_bound(system, P, c, u, sqrt_vm, sc) for c in pts])))
        return out, notes
    boxes = _boxes(system.U)
    pts = list(common)
    for box in boxes:
        xe = _approx_equilibrium(system, np.asarray(box.center, float))
        if xe is not None:
            pts.append(xe)
    Uv = system.U.vertices()
    sc = scale_at(Uv)
    if system.is_linear:
        b = [max(_residual_bound(system, P, c, u, sqrt_vm, sc) for u in Uv) for c in pts]
        notes.append("sup over U at its vertices (drift affine in u)")
    else:
        Lu = float(system.L_u)
        try:
            lu_rigorous = bool(system.rigorous_constants["L_u"])
        except (AttributeError, KeyError, NotImplementedError):
            lu_rigorous = getattr(system, "L_u_given", None) is not None
        if not lu_rigorous:
            notes.append("L_u is an estimate (sampled): the term for a box U rests on it")
        b = [
            max(
                _residual_bound(system, P, c, np.asarray(box.center, float), sqrt_vm, sc)
                + sqrt_vm * Lu * float(np.max(box.widths)) / 2.0
                for box in boxes
            )
            for c in pts
        ]
        notes.append("sup over U: value at each box centre + sqrt(max s^T P s) L_u half-width")
    return [(None, pts, np.array(b))], notes


def _delta_grid(kh, lS, tau):
    hi = 1e4
    if lS > 0:
        hi = min(hi, (kh + 600.0 / tau) / lS)  # keep exp(-(kh - delta lS) tau) finite
    return np.exp(np.linspace(math.log(1e-4), math.log(max(hi, 2e-4)), 161))


def _interval_kernels(c: np.ndarray, s: np.ndarray, tau: float) -> np.ndarray:
    """``K[i, j] = int_{s_j}^{s_{j+1}} e^{-c_i (tau - r)} dr`` in closed form (rows: rates c_i)."""
    d = np.diff(s)[None, :]
    cc = c[:, None]
    right = np.exp(-cc * (tau - s[None, 1:]))
    small = np.abs(cc * d) < 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        fac = np.where(small, d, -np.expm1(-cc * d) / np.where(cc == 0, 1.0, cc))
    return right * fac


def _describe(c, b, sqrt_vm) -> str:
    if not np.any(c):
        return "origin"
    if b < 1e-6 * (1.0 + sqrt_vm):
        return f"equilibrium {np.round(c, 4).tolist()} (residual {b:.1e})"
    return f"point {np.round(c, 4).tolist()}"


def _contraction(system, cert, tau, convention, inputs=None, weight=None):
    """Contraction bound on ``E W(tau)``, ``W = e^T P e``, ``e = xi - xibar`` (docs/sound_moment_bounds.md).

    ``E W(tau) <= min_delta (1 + 1/delta) int_0^tau e^{-(kappa_hat - delta l)(tau - s)} a(s)^2 ds`` with
    ``l = lambda_max(P^{-1} S)`` and ``a(s) >= ||xibar(s)||_S`` the pointwise minimum over reference points c in D of
    ``||c||_S + sqrt(l) (e^{-k0 s/2} max_{x in D} ||x - c||_P + (2 ||f(c,u)||_P / k0)(1 - e^{-k0 s/2}))``
    (``k0`` the noise-free contraction rate, >= kappa_hat).  ``weight=None`` returns the inf-norm second moment
    bound ``max_i (P^{-1})_ii E W``; ``weight="P"`` returns the bound on ``E W`` itself.
    """
    if not system.has_linear_diffusion:
        raise ValueError("method='contraction' needs a linear diffusion (sigmas=[...]).")
    P = cert.P
    S = _S_P(system, P)
    kh = _kappa_hat(cert, convention)
    lS = float(sla.eigh(S, P, eigvals_only=True)[-1]) if system.p else 0.0
    to_inf = float(np.max(np.diag(np.linalg.inv(P))))  # ||e||_inf^2 <= max_i (P^-1)_ii e^T P e
    if lS <= 0:
        return 0.0, ("no noise",)
    if kh <= 0:
        raise ValueError(f"method='contraction' needs a positive contraction rate (kappa_hat = {kh:g}).")
    k0 = _noise_free_rate(system, cert, convention, kh)
    if k0 <= 0:
        raise ValueError(f"method='contraction': the noise-free contraction rate for this P is {k0:g} <= 0.")
    sqrt_vm = math.sqrt(vertex_max_quadratic(P))
    groups, gnotes = _groups(system, P, inputs, sqrt_vm)
    if not any(len(g[1]) for g in groups):
        raise ValueError(
            "method='contraction' found no reference point in D (not even a box centre): give D as "
            "a Box or a union of boxes whose centres lie in D."
        )
    Dv = _domain_vertices(system.D)
    N = 2 * _N_QUAD
    s = _time_grid(tau, N)
    decay = np.exp(-0.5 * k0 * s)
    sl = math.sqrt(lS)
    A2 = np.empty((len(groups), N))
    profiles = []
    for i, (_, pts, b) in enumerate(groups):
        R = np.array([max(_p_norm(P, v - c) for v in Dv) for c in pts])  # max_x ||x - c||_P (convex: vertices)
        cS = np.array([_p_norm(S, c) for c in pts])  # ||c||_S
        a = cS[:, None] + sl * (R[:, None] * decay[None, :] + (2.0 * b[:, None] / k0) * (1.0 - decay[None, :]))
        # each a_c is monotone in s: its larger endpoint bounds it on an interval; then the minimum over c
        A2[i] = np.maximum(a[:, :-1], a[:, 1:]).min(axis=0) ** 2
        profiles.append(a)
    deltas = _delta_grid(kh, lS, tau)
    K = _interval_kernels(kh - deltas * lS, s, tau)  # (n_delta, N), exact kernel integrals
    vals = (1.0 + 1.0 / deltas)[:, None] * (K @ A2.T)  # (n_delta, groups)
    ibest = np.argmin(vals, axis=0)
    per_group = vals[ibest, np.arange(len(groups))]
    g = int(np.argmax(per_group))
    EW = float(per_group[g]) * (1.0 + 1e-9)  # rounding allowance
    label, pts, b = groups[g]
    used = sorted({int(j) for j in np.argmin(profiles[g], axis=0)})
    notes = [
        f"delta={deltas[ibest[g]]:.4g}",
        f"noise-free contraction rate k0={k0:.4g}",
        "xibar bounded by the pointwise minimum over reference points in D of contraction towards them (used: "
        + ", ".join(_describe(pts[j], float(b[j]), sqrt_vm) for j in used)
        + ")",
        *gnotes,
        "assumes the noise-free trajectories, and the segments between xi, xibar and the reference points, stay "
        "where the Jacobian enclosure holds (dynamics on D)",
    ]
    if label is not None and len(groups) > 1:
        notes.append(f"worst input u={np.asarray(label).tolist()}")
    if weight == "P":
        return EW, tuple(notes)
    return EW * to_inf, tuple(notes + [f"E||e||_inf^2 <= max_i (P^-1)_ii E W, factor {to_inf:.4g}"])


WEIGHTS = (None, "P")
_WEIGHT_METHODS = ("exact_linear", "contraction")


def moment_bound(
    system: System,
    cert: Certificate,
    tau: float,
    method: str = "auto",
    convention: str = "sound",
    *,
    norm: str = "inf",
    inputs=None,
    weight=None,
) -> MomentBound:
    """Bound ``h(sigma, tau)`` on ``E ||xi_{x u}(tau) - xibar_{x u}(tau)||^2`` over ``x in D``, ``u in U``.

    Parameters
    ----------
    system : System
    cert : Certificate
        The delta-ISS-M_q certificate (its P and kappa_hat enter every method but ``exact_linear``).
    tau : float
        Sampling time (> 0).
    method : {"auto", "corollary1", "lem_moment_est", "lemma3", "exact_linear", "contraction"}
        See the module docstring; ``"auto"`` = :func:`default_method`.
    convention : {"sound", "paper"}
    norm : {"inf", "2"}
        Induced norm of ``||e^{As}||`` and ``||e^{Ar} B||`` in Corollary 3.10 (`corollary1`) (paper: inf-norm; the
        pendulum's published h used matrix 2-norms with inf-norm sup terms, errata E8).  In the sound convention
        ``"2"`` uses the 2-norm chain throughout (2-norm sup terms over D and U, constant
        ``lambda_max(S)/lambda_min(P)``; docs/sound_moment_bounds.md).
    inputs : (k, m) array, optional
        The finite input set ``U_q`` the abstraction uses (Remark 5.6 (`remark5`)); the bound then covers only these
        inputs.  ``contraction`` bounds ``xibar`` for each input separately (towards its equilibrium, among other
        reference points); ``exact_linear`` takes the worst case over D's vertices and these inputs.
    weight : {None, "P"}
        ``None``: the bound on ``E ||xi(tau) - xibar(tau)||_inf^2`` (``MomentBound.weight == "inf-norm"``).
        ``"P"``: a bound ``h_P`` on ``sup E[(xi(tau) - xibar(tau))^T P (xi(tau) - xibar(tau))]`` with
        ``P = cert.P`` (``MomentBound.weight == "P"``); only methods ``"exact_linear"`` and ``"contraction"``.

    Returns
    -------
    MomentBound
        Memoised on the certificate (:meth:`~stochabs_nb.analysis.lyapunov.Certificate.memo`).

    Raises
    ------
    InputError
        An unknown convention, method or norm; ``tau`` not a positive number; ``weight`` not None or a string;
        ``system`` or ``cert`` of the wrong type, or ``cert`` made for another system (its fingerprint differs);
        ``inputs`` not a real ``(k, m)`` array; a vertex maximum (``exact_linear``, ``contraction``) over more than
        ``MAX_VERTICES`` points.
    ValueError
        ``weight`` a string other than ``"P"``, or ``weight="P"`` with a method other than
        ``exact_linear``/``contraction``; empty ``inputs``; a method that does not apply to the system (a linear
        method for a nonlinear system in the sound convention, ``lemma3`` with q = 1, ``contraction`` without a
        linear diffusion or with a non-positive rate, ``f(0, 0) != 0`` or ``sigma(0) != 0`` for the paper's lemmas).
    CertificateError
        A failing certificate in the sound convention (every method but ``exact_linear``).
    NumericalRangeError
        The bound is not a finite number >= 0 in floating point (``tau`` or the system too extreme), never clipped.

    References
    ----------
    ``h(sigma, tau)`` of Equation (3.10) (``mismatch1``) by Corollary 3.10 (``corollary1``) (Equation (9.9)
    (``up_bound3``)), Lemma 3.9 (``lem:moment est``) (Equation (9.7) (``up_bound2``)) or Lemma 3.7 (``lemma3``)
    (Equation (9.4) (``up_bound1``)); the sound convention's comparison lemma: errata E1 (docs/errata.md); a
    second-moment bound for q = 1: errata E2; the norms: errata E8.  ``exact_linear`` and ``contraction`` are not
    from the paper (docs/sound_moment_bounds.md).
    """
    convention = _convention(convention)
    _check_cert_system(system, cert)
    tau = coerce.real("tau", tau, positive=True, hint="tau is the sampling time (> 0), e.g. 0.1.")
    norm = _choice("norm", norm, ("inf", "2"))
    if weight is not None and not isinstance(weight, str):
        raise coerce.InputError(f"weight must be None (inf-norm second moment) or 'P' (P-weighted), got {weight!r}.")
    if weight not in WEIGHTS:
        raise ValueError(f"weight must be None (inf-norm second moment) or 'P' (P-weighted), got {weight!r}.")
    method = _choice("method", method, ("auto",) + METHODS)
    if method == "auto":
        method = default_method(system, convention)
    if weight == "P" and method not in _WEIGHT_METHODS:
        raise ValueError(
            f"weight='P' is supported by methods {' and '.join(repr(m) for m in _WEIGHT_METHODS)} only, "
            f"not {method!r}: pass method='exact_linear' (linear systems) or 'contraction'."
        )
    if method != "exact_linear":
        cert.require_valid(convention)
        if method != "contraction":
            system.check_origin()
    if inputs is not None:
        inputs = coerce.real_array(
            "inputs", inputs, allow_empty=True, hint="inputs is the finite input set U_q, a (k, m) array."
        )
        if system.m and inputs.size % system.m:
            raise coerce.InputError(
                f"inputs must be a (k, {system.m}) array (one row per input), got shape {inputs.shape}."
            )
        inputs = inputs.reshape(-1, system.m) if system.m else np.zeros((max(len(inputs), 1), 0))
        if len(inputs) == 0:
            raise ValueError("inputs is empty: give at least one input (a (k, m) array) or None for all of U.")
    uses_inputs = method in ("contraction", "exact_linear")
    key = (
        "h",
        system.fingerprint(),
        tau,
        method,
        convention,
        norm,
        weight or "inf-norm",
        None if inputs is None or not uses_inputs else inputs.tobytes(),
    )
    return cert.memo(key, lambda: _compute_checked(system, cert, tau, method, convention, norm, inputs, weight))


def _compute_checked(system, cert, tau, method, convention, norm, inputs, weight) -> MomentBound:
    """:func:`_compute` with floating-point range errors and non-finite values turned into a refusal naming tau.

    An overflow never becomes an infinite or NaN bound: the bound is refused (a ValueError), not clipped.
    """
    hint = f"use a less extreme tau (tau={tau:g}) or a better-scaled system"
    with coerce.numeric(f"the moment bound h (method={method!r}, tau={tau:g})", hint):
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            out = _compute(system, cert, tau, method, convention, norm, inputs, weight)
    if not (math.isfinite(out.value) and out.value >= 0):
        raise coerce.NumericalRangeError(
            f"the moment bound h (method={method!r}, tau={tau:g}) is {out.value}, not a finite number >= 0: its "
            f"computation overflows in floating point; {hint}."
        )
    return out


def _compute(system, cert, tau, method, convention, norm, inputs, weight) -> MomentBound:
    """The bound of :func:`moment_bound` for validated arguments (not memoised)."""
    if method == "corollary1":
        v, notes = _corollary1(system, cert, tau, convention, norm, linearize=(convention == "paper"))
        eq = "up_bound3"
    elif method == "lem_moment_est":
        v, notes = _lem_moment_est(system, cert, tau, convention)
        eq = "up_bound2"
    elif method == "lemma3":
        v, notes = _lemma3(system, cert, tau, convention)
        eq = "up_bound1"
    elif method == "exact_linear":
        v, notes = _exact_linear(system, tau, weight=weight, inputs=inputs, P=cert.P)
        eq = "moment ODEs (docs/sound_moment_bounds.md)"
    else:
        v, notes = _contraction(system, cert, tau, convention, inputs, weight=weight)
        eq = "contraction (docs/sound_moment_bounds.md)"
    out = MomentBound(
        value=float(v),
        method=method,
        convention=convention,
        tau=tau,
        equation=eq,
        notes=tuple(notes),
        weight="P" if weight == "P" else "inf-norm",
    )
    return out
