"""The quadratic incremental Lyapunov function of Equation (3.5) (`V`) and the constants it gives.

``V(x, x') = c ((x - x')^T P (x - x'))^{q/2}`` with ``c = (1/q)^{q/2}`` (``V_scale="lemma"``) or ``c = 1``
(``V_scale="unscaled"``).  :class:`Certificate` holds ``P`` and its verified rate ``kappa_hat`` (made by
:func:`stochabs_nb.analysis.certificates.certify`); :meth:`Certificate.constants` derives the functions of
Definition 3.2 (`delta_PISS_Lya`) and Theorem 3.3 (`the_Lya`) (:class:`LyapunovConstants`); :func:`generator_V` is the
infinitesimal generator of V.  The small matrix helpers every analysis module shares (:func:`psqrt`,
:func:`vertex_max_quadratic`, :func:`symmetric_part`) live here too.

Layer: analysis (imports systems, sets and core only).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, field
from typing import Callable, Hashable, Optional

import numpy as np

from stochabs_nb.core import coerce
from stochabs_nb.core.display import compact_repr, format_value, html_table
from stochabs_nb.core.paper import cite
from stochabs_nb.core.conventions import check_convention
from stochabs_nb.systems.system import System, inf_norm

__all__ = [
    "Certificate",
    "LyapunovConstants",
    "CertificateError",
    "generator_V",
    "psqrt",
    "vertex_max_quadratic",
    "symmetric_part",
]


class CertificateError(ValueError):
    """The system could not be certified delta-ISS-M_q (or a certificate is used where it fails).

    Parameters
    ----------
    message : str
        What failed and what to do instead.
    """


#: sign vectors up to this dimension are enumerated exactly (``2^(n-1)`` of them); beyond, closed-form upper bounds
#: that enumerate nothing are used (:func:`vertex_max_quadratic`, the ``gamma_hat`` of :meth:`Certificate.constants`)
MAX_EXACT_VERTEX_DIM = 16


# ------------------------------------------------------------------------------------------------ argument checks
def _choice(name: str, value, options) -> str:
    """A string option (:func:`~stochabs_nb.core.coerce.choice`)."""
    return coerce.choice(name, value, options)


def _convention(convention) -> str:
    """:func:`~stochabs_nb.core.conventions.check_convention` (names the parameter for every kind of junk)."""
    return check_convention(convention)


def _real_matrix(name: str, value, shape, hint: str = "") -> np.ndarray:
    """A finite real matrix of the given shape (complex, NaN/inf, strings and ragged input refused by name)."""
    A = coerce.real_array(name, value, finite=False, allow_empty=True, hint=hint)
    if A.shape != tuple(shape):
        raise coerce.InputError(f"{name} must be {tuple(shape)}, got {A.shape}.{(' ' + hint) if hint else ''}")
    if not np.all(np.isfinite(A)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(A))[0])
        raise coerce.InputError(
            f"{name} must be finite, got {A[bad]} at index {bad}; give a matrix of finite real numbers."
        )
    return A


def _square(name: str, value) -> np.ndarray:
    """A square real matrix (NaN/inf kept: the callers decide), junk and complex refused by name."""
    A = coerce.real_array(name, value, finite=False, hint=f"{name} is a square (n, n) matrix.")
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise coerce.InputError(f"{name} must be a square (n, n) matrix, got shape {A.shape}.")
    return A


def _finite_square(name: str, value, what: str) -> np.ndarray:
    """A square real matrix with finite entries (a NaN would make a maximum ``-inf`` and a bound unsound)."""
    A = _square(name, value)
    if not np.all(np.isfinite(A)):
        raise coerce.InputError(
            f"{name} must have finite entries for {what}, got NaN or inf; pass the certificate's P (a finite matrix)."
        )
    return A


def _num_array(name: str, value) -> np.ndarray:
    """Numbers (a scalar or an array, NaN/inf allowed as in NumPy) for the K-functions; junk refused by name."""
    return coerce.real_array(name, value, finite=False, allow_empty=True, hint=f"{name} is a number or an array.")


def symmetric_part(P) -> np.ndarray:
    """The symmetric part ``(P + P^T) / 2`` of a square matrix.

    Parameters
    ----------
    P : (n, n) array_like
        A square real matrix (NaN and inf pass through, as in NumPy).

    Returns
    -------
    (n, n) ndarray of float
        ``(P + P^T) / 2``.

    Raises
    ------
    InputError
        ``P`` is not a square real matrix (a string, complex values, a ragged or non-square array), naming ``P``.

    References
    ----------
    Not from the paper: a linear-algebra helper of the toolkit (the SDP of
    :func:`~stochabs_nb.analysis.certificates.certify` returns a matrix that is symmetric only up to rounding; the
    certificate's ``P`` of Equation (3.5) (``V``) is its symmetric part).
    """
    P = _square("P", P)
    return 0.5 * (P + P.T)


def vertex_max_quadratic(P: np.ndarray) -> float:
    """``max_{s in {-1,1}^n} s^T P s``: the maximum of ``d^T P d`` over the unit inf-ball (convex, so at a vertex).

    Parameters
    ----------
    P : (n, n) ndarray
        A symmetric matrix.

    Returns
    -------
    float
        For ``n <= MAX_EXACT_VERTEX_DIM``: the maximum over the ``2^(n-1)`` sign vectors with first entry 1 (``s``
        and ``-s`` give the same value).  Beyond (the enumeration would take ``2^(n-1)`` steps): the upper bound
        ``min(sum_ij |P_ij|, n lambda_max(P))`` (``s^T P s <= sum |P_ij|`` and ``<= lambda_max ||s||_2^2``), which is
        what every use of this maximum needs (an upper bound on ``d^T P d`` over the unit inf-ball).

    Raises
    ------
    InputError
        ``P`` is not a square real matrix, or holds NaN or inf (the maximum would not be an upper bound), naming
        ``P``.
    NumericalRangeError
        ``n > MAX_EXACT_VERTEX_DIM`` and the eigenvalues of ``P`` cannot be computed in floating point (non-finite
        or extreme entries).

    References
    ----------
    The exact ``alpha_hi = c (max_s s^T P s)^{q/2}`` of the sound convention, in place of the paper's
    ``c (n lambda_max(P))^{q/2}`` for the ``V`` of Equation (3.5) (``V``) in Lemma 3.4 (``lem:lyapunov``), and the
    exact ``gamma_hat`` of Equation (5.2) (``supplement``) for q = 1 with the dual norm: errata E3 (docs/errata.md).
    """
    P = _finite_square("P", P, "the maximum of d^T P d over the unit inf-ball")
    n = P.shape[0]
    if n > MAX_EXACT_VERTEX_DIM:
        with coerce.numeric("the maximum of d^T P d over the unit inf-ball", "give a well-scaled P"):
            Pa = np.abs(np.asarray(P, dtype=float))
            lmax = float(np.linalg.eigvalsh(0.5 * (P + P.T))[-1])
            bound = min(float(Pa.sum()), n * max(lmax, 0.0) * (1.0 + 1e-12) + 1e-300)
        return float(bound * (1.0 + 1e-12))
    best = -np.inf
    for signs in itertools.product((-1.0, 1.0), repeat=n - 1):
        s = np.array((1.0,) + signs)
        best = max(best, float(s @ P @ s))
    return best


def psqrt(P: np.ndarray) -> np.ndarray:
    """The symmetric positive semi-definite square root of a symmetric matrix (negative eigenvalues clipped to 0).

    Parameters
    ----------
    P : (n, n) ndarray
        A symmetric matrix.

    Returns
    -------
    (n, n) ndarray
        ``U diag(sqrt(max(w, 0))) U^T`` for the eigendecomposition ``P = U diag(w) U^T`` (of the lower
        triangle: ``P`` is taken as symmetric, as every certificate's is).

    Raises
    ------
    InputError
        ``P`` is not a square real matrix, or holds NaN or inf, naming ``P``.
    NumericalRangeError
        The eigendecomposition fails in floating point (``numpy.linalg.LinAlgError``: it does not converge).

    References
    ----------
    The principal square root ``sqrt P`` whose norm enters ``rho`` of Lemma 3.4 (``lem:lyapunov``) and the moment
    bounds of Lemma 3.9 (``lem:moment est``) (the induced inf-norm ``||sqrt P||``: errata E8 (docs/errata.md)).
    """
    P = _finite_square("P", P, "its square root")
    with coerce.numeric("the square root of P", "give a finite, well-scaled symmetric matrix"):
        w, U = np.linalg.eigh(P)
    return (U * np.sqrt(np.maximum(w, 0))) @ U.T


@dataclass(frozen=True)
class LyapunovConstants:
    """Constants of a quadratic delta-ISS-M_q Lyapunov function (all K-infinity functions linear).

    Attributes
    ----------
    alpha_lo, alpha_hi : float
        ``alpha_lo(r) = alpha_lo * r <= V <= alpha_hi * r`` with ``r = ||x-x'||^q`` (Definition 3.2 (`delta_PISS_Lya`)
        (ii)).
    kappa : float
        Decay rate of condition (iii).
    rho_coef, rho_power : float
        ``rho(r) = rho_coef * r**rho_power``.
    gamma_hat : float
        Coefficient of the linear ``gamma_hat`` of Equation (5.2) (`supplement`) (valid on D).
    beta_coef : float
        ``beta(r, s) = beta_coef * r * exp(-kappa s)`` (Theorem 3.3 (`the_Lya`), tight form for linear alphas).
    gamma_coef : float
        ``gamma(r) = gamma_coef * rho(r)``: ``1/(e kappa alpha_lo)`` (paper) or ``1/(kappa alpha_lo)`` (sound, E1).
    convention : {"sound", "paper"}
        The convention the constants were derived in.
    q : int
        Moment order of ``V`` (1 or 2).
    notes : tuple of str
        What was taken as published, or bounded instead of enumerated.

    References
    ----------
    The functions of Definition 3.2 (``delta_PISS_Lya``) ((ii) and (iii)) for the quadratic ``V`` of Lemma 3.4
    (``lem:lyapunov``), ``beta`` and ``gamma`` of Theorem 3.3 (``the_Lya``) (Equation (3.3) (``V-bound``); the sound
    ``gamma`` by the comparison lemma: errata E1 (docs/errata.md); ``beta`` in the tight linear form: errata E4),
    and ``gamma_hat`` of Equation (5.2) (``supplement``) (the dual norm in the sound convention: errata E3).
    """

    alpha_lo: float
    alpha_hi: float
    kappa: float
    rho_coef: float
    rho_power: float
    gamma_hat: float
    beta_coef: float
    gamma_coef: float
    convention: str
    q: int
    notes: tuple = ()

    def rho(self, r):
        """``rho(r) = rho_coef r^rho_power`` of Definition 3.2 (`delta_PISS_Lya`) (iii).

        Parameters
        ----------
        r : float or array_like
            ``||u - u'||`` (inf-norm).

        Returns
        -------
        float or ndarray

        Raises
        ------
        InputError
            ``r`` is not a number or an array of real numbers.
        """
        return self.rho_coef * _num_array("r", r) ** self.rho_power

    def beta(self, r, s):
        """``beta(r, s)`` of Theorem 3.3 (`the_Lya`) (tight linear form, errata E4).

        Parameters
        ----------
        r : float or array_like
            ``||x - x'||^q``.
        s : float or array_like
            Time.

        Returns
        -------
        float or ndarray

        Raises
        ------
        InputError
            ``r`` or ``s`` is not a number or an array of real numbers.
        """
        return self.beta_coef * _num_array("r", r) * np.exp(-self.kappa * _num_array("s", s))

    def gamma(self, r, t: Optional[float] = None):
        """``gamma(r)`` of Theorem 3.3 (`the_Lya`); sound convention with ``t`` gives the time-``t`` bound
        ``rho(r) (1 - e^{-kappa t}) / (kappa alpha_lo)`` (comparison lemma, errata E1).

        Parameters
        ----------
        r : float or array_like
            ``||u - u'||``.
        t : float, optional
            Time (sound convention).

        Returns
        -------
        float or ndarray

        Raises
        ------
        InputError
            ``r`` is not a number or an array of real numbers, or ``t`` is not None or a number >= 0.
        """
        g = self.gamma_coef * self.rho(r)
        t = coerce.real("t", t, nonnegative=True, allow_none=True, hint="t is a time (>= 0), or None.")
        if t is not None and self.convention == "sound":
            g = g * (1.0 - math.exp(-self.kappa * t))
        return g

    def input_term(self, mu: float, tau: float) -> float:
        """The input term of Equation (5.4) (`bisim_cond`): ``rho(mu)/(e kappa)`` (paper) or ``rho(mu)(1-e^{-kappa
        tau})/kappa``.

        Parameters
        ----------
        mu : float
            Input quantisation.
        tau : float
            Sampling time.

        Returns
        -------
        float

        Raises
        ------
        InputError
            ``mu`` is not a number >= 0 or ``tau`` not a positive number.
        """
        mu = coerce.real("mu", mu, nonnegative=True, hint="mu is the input quantisation (>= 0).")
        tau = coerce.real("tau", tau, positive=True, hint="tau is the sampling time (> 0).")
        r = float(self.rho(mu))
        if self.convention == "paper":
            return r / (math.e * self.kappa)
        return r * (1.0 - math.exp(-self.kappa * tau)) / self.kappa


@dataclass(frozen=True, eq=False)
class Certificate:
    """A quadratic delta-ISS-M_q certificate (Equation (3.5) (`V`)) for a system.

    Attributes
    ----------
    q : int
        Moment order (1 or 2).
    P : (n, n) array
        The symmetric positive definite matrix of ``V``.
    kappa_hat : float
        Verified rate of Equation (3.8) (``LMI``) / inequality Equation (3.9) (``contraction``) for ``P`` (the
        largest for this ``P``).
    V_scale : {"lemma", "unscaled"}
        ``"lemma"``: ``V = ((1/q) d^T P d)^{q/2}``; ``"unscaled"``: ``V = d^T P d`` (errata E6).
    valid : bool
        ``kappa_hat > 0``: the LMI holds (the sound convention refuses an invalid certificate).
    source : str
        ``"given"`` (P given) or ``"lmi"`` (found by the SDP).
    claimed : dict
        Published values taken as given in the paper convention (``kappa_hat``, ``kappa``, ``rho``).
    rigorous_enclosure : bool
        Whether the Jacobian enclosure is rigorous (always for linear systems).
    n : int
        State dimension.
    L_u : float
        Lipschitz constant of the drift in the input (enters ``rho``).
    widths_D : (n,) array
        Widths of D's bounding box (enter ``gamma_hat``).
    system_fingerprint : str
        :meth:`System.fingerprint` of the certified system.
    is_linear : bool
        Whether the certified system is linear.
    finite_inputs_default : bool
        The ``finite_inputs`` default of :meth:`constants` and of the design (Remark 5.6 (`remark5`)).
    sampled_check : dict
        Sampled check of Definition 3.2 (`delta_PISS_Lya`) (iii) on random pairs in D.
    message : str
        What the certification found worth saying (a failing P, a sampled enclosure).

    Notes
    -----
    The certificate is frozen; quantities derived from it (its constants per convention, the moment bounds of
    :func:`stochabs_nb.analysis.bounds.moment_bound`) are memoised on it through :meth:`memo`, in a private dict
    created by ``__post_init__``.  The constructor's ``_cache`` argument (default: a fresh memo) seeds that dict;
    :func:`dataclasses.replace` gives the new certificate a fresh memo unless ``_cache`` is passed.

    References
    ----------
    The quadratic ``V`` of Equation (3.5) (``V``) in Lemma 3.4 (``lem:lyapunov``), a delta-ISS-M_q Lyapunov
    function in the sense of Definition 3.2 (``delta_PISS_Lya``) under the LMI Equation (3.8) (``LMI``) of
    Corollary 3.5 (``corollary``) (linear systems) or the contraction inequality Equation (3.9) (``contraction``)
    over a Jacobian enclosure (nonlinear systems); the pendulum study's unscaled ``V``: errata E6
    (docs/errata.md); a published certificate that fails is marked invalid: errata E5.
    """

    q: int
    P: np.ndarray
    kappa_hat: float
    V_scale: str
    valid: bool
    source: str
    claimed: dict
    rigorous_enclosure: bool
    n: int
    L_u: float
    widths_D: np.ndarray
    system_fingerprint: str
    is_linear: bool
    finite_inputs_default: bool
    sampled_check: dict = field(default_factory=dict)
    message: str = ""
    _cache: dataclasses.InitVar[Optional[dict]] = None

    def __post_init__(self, _cache: Optional[dict]) -> None:
        object.__setattr__(self, "_memo", {} if _cache is None else _cache)

    def __repr__(self) -> str:
        return compact_repr(
            "Certificate",
            [
                ("q", self.q),
                ("n", self.n),
                ("kappa_hat", self.kappa_hat),
                ("valid", self.valid),
                ("source", self.source),
                ("V_scale", self.V_scale),
                ("rigorous_enclosure", self.rigorous_enclosure),
            ],
        )

    def _repr_html_(self) -> str:
        P = np.asarray(self.P)
        p_text = (
            np.array2string(P, precision=5, separator=", ", max_line_width=200) if P.size <= 16 else format_value(P)
        )
        rows = [
            ("V", f"{'((1/q) d^T P d)^(q/2)' if self.V_scale == 'lemma' else 'd^T P d'}, {cite('V')}"),
            ("q", self.q),
            ("P", p_text),
            ("kappa_hat", self.kappa_hat),
            ("valid", self.valid),
            ("source", "P given" if self.source == "given" else "P found by the SDP"),
            ("Jacobian enclosure", "rigorous" if self.rigorous_enclosure else "sampled (an estimate)"),
            ("linear system", self.is_linear),
        ]
        if self.claimed:
            rows.append(
                (
                    "taken as given (paper convention)",
                    ", ".join(f"{k}={format_value(v)}" for k, v in self.claimed.items()),
                )
            )
        title = f"Certificate for {cite('delta_PISS_Lya')} (LMI of {cite('LMI')})"
        return html_table(title, rows, note=self.message or None)

    def memo(self, key: Hashable, compute: Callable[[], object]):
        """The value memoised on this certificate under ``key``, computed by ``compute()`` the first time.

        Parameters
        ----------
        key : hashable
            Everything the value depends on besides the certificate itself (e.g. the system's fingerprint,
            tau, the method and convention).
        compute : callable
            Called without arguments when ``key`` is not memoised yet; its result is stored unless it is None.

        Returns
        -------
        object
            The memoised (or freshly computed) value.
        """
        memo = self._memo
        if key in memo:
            return memo[key]
        out = compute()
        if out is not None:
            memo[key] = out
        return out

    # -- basic matrix quantities --------------------------------------------------------------
    @property
    def kappa_tilde(self) -> float:
        """``kappa_tilde = q kappa_hat / 2`` of Equation (3.6) (`nonlinear ineq cond`) (proof of Corollary 3.5
        (`corollary`))."""
        return self.q * self.kappa_hat / 2.0

    @property
    def scale(self) -> float:
        """``c`` of Equation (3.5) (`V`): ``(1/q)^{q/2}`` (``V_scale="lemma"``) or 1 (``"unscaled"``)."""
        return 1.0 if self.V_scale == "unscaled" else (1.0 / self.q) ** (self.q / 2.0)

    @property
    def lambda_min(self) -> float:
        """Smallest eigenvalue of ``P``."""
        return float(np.linalg.eigvalsh(self.P)[0])

    @property
    def lambda_max(self) -> float:
        """Largest eigenvalue of ``P``."""
        return float(np.linalg.eigvalsh(self.P)[-1])

    @property
    def condition_number(self) -> float:
        """``lambda_max / lambda_min`` of ``P``."""
        return self.lambda_max / self.lambda_min

    @property
    def sqrtP(self) -> np.ndarray:
        """The symmetric square root of ``P`` (:func:`psqrt`)."""
        return psqrt(self.P)

    def V(self, x, xp) -> np.ndarray:
        """``V(x, x')`` of Equation (3.5) (`V`) (vectorised over leading axes).

        Parameters
        ----------
        x, xp : (..., n) array_like

        Returns
        -------
        ndarray
            Shape ``(...)``.

        Raises
        ------
        InputError
            ``x`` or ``xp`` is not an array of real numbers whose last axis is ``n``.
        """
        x = coerce.real_array("x", x, finite=False, hint=f"x holds states of dimension n = {self.n}.")
        xp = coerce.real_array("xp", xp, finite=False, hint=f"xp holds states of dimension n = {self.n}.")
        for name, a in (("x", x), ("xp", xp)):
            if a.ndim == 0 or a.shape[-1] != self.n:
                raise coerce.InputError(f"{name} must have shape (..., {self.n}), got {a.shape}.")
        d = x - xp
        W = np.einsum("...i,ij,...j->...", d, self.P, d)
        return self.scale * W ** (self.q / 2.0)

    # -- constants of Definition 3.2 (delta_PISS_Lya) and Theorem 3.3 (the_Lya) ---------------------------
    def constants(self, convention: str = "sound", finite_inputs: Optional[bool] = None) -> LyapunovConstants:
        """Functions alpha_lo, alpha_hi, kappa, rho, gamma_hat, beta, gamma in a convention.

        Parameters
        ----------
        convention : {"sound", "paper"}
            *paper*: Lemma 3.4 (`lem:lyapunov`) as printed (``alpha_hi = c (n lambda_max)^{q/2}``,
            ``kappa = kappa_hat/2``, ``rho(r) = c' n^{q/2} L_u^q ||sqrt P||^q r^q / kappa_tilde^{q-1}``),
            ``gamma_hat`` of Section 5 (``lambda_max/sqrt(lambda_min)`` for q = 1, ``sup ||dV/dy||_inf`` over
            D for q = 2), ``gamma = rho/(e kappa alpha_lo)``; published values in ``claimed`` are taken as
            given (errata E5).
            *sound*: the same with the corrections of the errata (docs/errata.md): ``gamma_hat`` with the dual (l1) norm
            of
            dV/dy (E3), ``gamma = rho/(kappa alpha_lo)`` (E1), ``alpha_hi`` the exact maximum of V over the
            unit inf-ball (``max_{s in {-1,1}^n} s^T P s``), and, with a finite input set (Remark 5.6 (`remark5`)) and q
            = 2, ``kappa = kappa_hat`` (no Young split is needed when u = u': the generator of V along two paths with
            the same input gives L V <= -kappa_hat V, docs/sound_theorems.md).
        finite_inputs : bool, optional
            Whether only equal inputs matter (Remark 5.6 (`remark5`)); default: as the certificate was made
            (:func:`certify`'s ``finite_inputs``, whose own default is what the input set is: True for a
            FiniteSet U, False for a box).

        Returns
        -------
        LyapunovConstants
            Memoised on the certificate (:meth:`memo`).

        Raises
        ------
        InputError
            ``convention`` is neither ``"sound"`` nor ``"paper"``, or ``finite_inputs`` is not None or a boolean.
        """
        convention = _convention(convention)
        if finite_inputs is None:
            finite_inputs = self.finite_inputs_default
        finite_inputs = coerce.boolean("finite_inputs", finite_inputs)
        return self.memo(
            ("const", convention, bool(finite_inputs)), lambda: self._constants(convention, bool(finite_inputs))
        )

    def _constants(self, convention: str, finite_inputs: bool) -> LyapunovConstants:
        q, n, c, P = self.q, self.n, self.scale, self.P
        lmin, lmax = self.lambda_min, self.lambda_max
        notes = []
        alpha_lo = c * lmin ** (q / 2.0)
        kappa_hat = self.kappa_hat
        if convention == "paper" and "kappa_hat" in self.claimed:
            kappa_hat = float(self.claimed["kappa_hat"])
            notes.append(f"kappa_hat = {kappa_hat:g} taken as published")
        kappa_tilde = q * kappa_hat / 2.0
        sqrtP_inf = inf_norm(self.sqrtP)
        rho_coef = n ** (q / 2.0) * self.L_u**q * sqrtP_inf**q / kappa_tilde ** (q - 1) if kappa_tilde > 0 else math.inf
        if self.V_scale == "unscaled":
            rho_coef *= q ** (q / 2.0)  # V is q^{q/2} times the lemma's V
        # gamma_hat (eq supplement), valid for x, y, z in D
        w = np.asarray(self.widths_D, dtype=float)
        exact = len(w) <= MAX_EXACT_VERTEX_DIM
        # D's difference vertices (+-w): 2^n of them, enumerated only while n <= MAX_EXACT_VERTEX_DIM
        Dverts = np.array(list(itertools.product(*[(-wi, wi) for wi in w]))) if exact and q == 2 else None
        if convention == "paper":
            alpha_hi = c * (n * lmax) ** (q / 2.0)
            kappa = kappa_tilde / q
            if q == 1:
                gamma_hat = lmax / math.sqrt(lmin)
            elif exact:
                gamma_hat = 2 * c * max(inf_norm(P @ d) for d in Dverts)
            else:  # max_d ||P d||_inf over d in {+-w}: max_i sum_j |P_ij| w_j, attained (d_j = w_j sign P_ij)
                gamma_hat = 2 * c * float(np.max(np.abs(P) @ w)) * (1.0 + 1e-12)
                notes.append(f"gamma_hat in closed form (n = {n} > {MAX_EXACT_VERTEX_DIM}: no vertex enumeration)")
            gamma_coef_fn = lambda k, a: 1.0 / (math.e * k * a)  # noqa: E731
        else:
            alpha_hi = c * vertex_max_quadratic(P) ** (q / 2.0)
            kappa = kappa_hat if (finite_inputs and q == 2) else kappa_hat / 2.0
            if finite_inputs and q == 2:
                notes.append(
                    "kappa = kappa_hat: finite inputs (u = u'), no Young split in the generator bound "
                    "(docs/sound_theorems.md)"
                )
            if q == 1:
                gamma_hat = c * math.sqrt(vertex_max_quadratic(P))
            elif exact:
                gamma_hat = 2 * c * max(float(np.sum(np.abs(P @ d))) for d in Dverts)
            else:  # max_d ||P d||_1 <= sum_ij |P_ij| w_j (triangle inequality): an upper bound, no enumeration
                gamma_hat = 2 * c * float(np.sum(np.abs(P) @ w)) * (1.0 + 1e-12)
                notes.append(
                    f"gamma_hat bounded by sum_ij |P_ij| w_j (n = {n} > {MAX_EXACT_VERTEX_DIM}: no vertex enumeration)"
                )
            if not exact:
                notes.append(f"alpha_hi from an upper bound of max s^T P s (n = {n} > {MAX_EXACT_VERTEX_DIM})")
            gamma_coef_fn = lambda k, a: 1.0 / (k * a)  # noqa: E731
        if convention == "paper" and "kappa" in self.claimed:
            kappa = float(self.claimed["kappa"])
            notes.append(f"kappa = {kappa:g} taken as published")
        if convention == "paper" and "rho" in self.claimed:
            rho_coef = float(self.claimed["rho"])
            notes.append(f"rho(r) = {rho_coef:g} r taken as published")
        rho_power = (
            float(self.claimed.get("rho_power", q)) if convention == "paper" and "rho" in self.claimed else float(q)
        )
        beta_coef = alpha_hi / alpha_lo
        gamma_coef = gamma_coef_fn(kappa, alpha_lo) if kappa > 0 else math.inf
        out = LyapunovConstants(
            alpha_lo=alpha_lo,
            alpha_hi=alpha_hi,
            kappa=kappa,
            rho_coef=rho_coef,
            rho_power=rho_power,
            gamma_hat=gamma_hat,
            beta_coef=beta_coef,
            gamma_coef=gamma_coef,
            convention=convention,
            q=q,
            notes=tuple(notes),
        )
        return out

    def require_valid(self, convention: str) -> None:
        """Raise :class:`CertificateError` if the sound convention is asked of a failing certificate.

        Parameters
        ----------
        convention : {"sound", "paper"}

        Returns
        -------
        None

        Raises
        ------
        CertificateError
            ``convention == "sound"`` and the certificate is not valid.
        """
        convention = _convention(convention)
        if convention == "sound" and not self.valid:
            raise CertificateError(
                f"The certificate does not hold (best kappa_hat for this P is {self.kappa_hat:.4g} <= 0): "
                "the sound convention cannot use it. Call certify(system, q) without P to search for a valid one, "
                "or use convention='paper' to reproduce the published numbers with the claimed constants."
            )

    def summary(self, convention: str = "sound") -> str:
        """A few lines: P, kappa_hat, the constants in ``convention``, the sampled check and the message.

        Parameters
        ----------
        convention : {"sound", "paper"}

        Returns
        -------
        str

        Raises
        ------
        InputError
            ``convention`` is neither ``"sound"`` nor ``"paper"``.
        """
        k = self.constants(_convention(convention))
        lines = [
            f"Certificate (q={self.q}, V_scale={self.V_scale}, source={self.source}, valid={self.valid})",
            f"  P = {np.array2string(self.P, precision=5)}",
            f"  kappa_hat = {self.kappa_hat:.6g} (verified for this P), cond(P) = {self.condition_number:.3g}",
            f"  [{convention}] alpha_lo = {k.alpha_lo:.6g}, alpha_hi = {k.alpha_hi:.6g}, kappa = {k.kappa:.6g}, "
            f"gamma_hat = {k.gamma_hat:.6g}, beta = {k.beta_coef:.4g} r e^(-kappa s), "
            f"rho = {k.rho_coef:.4g} r^{k.rho_power:g}",
        ]
        if self.sampled_check:
            sc = self.sampled_check
            lines.append(
                f"  sampled check of (iii): {sc['n_pairs']} pairs, max violation {sc['max_violation']:.3g} "
                f"({'passed' if sc['passed'] else 'FAILED'})"
                + (
                    f"; {sc['out_of_range']} pairs overflowed in floating point and were not checked"
                    if sc.get("out_of_range")
                    else ""
                )
            )
        if self.message:
            lines.append("  " + self.message)
        return "\n".join(lines)


def generator_V(system: System, P: np.ndarray, q: int, scale: float, x, xp, u, up) -> np.ndarray:
    """Infinitesimal generator ``L^{u,u'} V(x, x')`` of Definition 3.2 (`delta_PISS_Lya`) (iii) for Equation (3.5)
    (`V`).

    With ``W = d^T P d`` and ``V = scale * W^{q/2}``:
    ``L V = V'(W) (2 d^T P (f(x,u) - f(x',u')) + Tr(Ds^T P Ds)) + 2 V''(W) ||Ds^T P d||^2``,
    ``Ds = sigma(x) - sigma(x')``.  Vectorised over the leading axis of ``x`` etc.

    Parameters
    ----------
    system : System
        Gives ``f`` (``drift_batch``) and ``sigma``.
    P : (n, n) array
        The certificate's matrix.
    q : {1, 2}
        Moment order of V.
    scale : float
        ``c`` of Equation (3.5) (`V`) (:attr:`Certificate.scale`).
    x, xp : (N, n) array_like
        The pairs of states.
    u, up : (N, m) array_like
        The inputs applied at ``x`` and ``xp``.

    Returns
    -------
    (N,) ndarray
        ``L^{u,u'} V(x, x')`` per pair.

    Raises
    ------
    InputError
        ``system`` is not a :class:`~stochabs_nb.systems.system.System`; ``P`` is not a finite real ``(n, n)``
        matrix; ``q`` is not a positive number or ``scale`` not a real number; states whose last axis is not ``n``
        or inputs whose last axis is not ``m`` (each naming the parameter).

    References
    ----------
    The operator ``L^{u,u'}`` of Definition 3.2 (``delta_PISS_Lya``) (condition (iii)) applied to the ``V`` of
    Equation (3.5) (``V``) by Ito's formula, as in the proof of Lemma 3.4 (``lem:lyapunov``) (with both ``u`` and
    ``u'``, not only the equal inputs of Equation (3.6) (``nonlinear ineq cond``)).
    """
    if not isinstance(system, System):
        raise coerce.InputError(
            f"system must be a LinearSystem or NonlinearSystem, got {type(system).__name__}; generator_V evaluates "
            "the generator of V along its drift and diffusion."
        )
    n, m = int(system.n), int(system.m)
    P = _real_matrix("P", P, (n, n), hint="P is the certificate's (n, n) matrix.")
    coerce.real("q", q, positive=True, hint="q is the moment order of V (1 or 2).")
    coerce.real("scale", scale, hint="scale is the constant c of V (Certificate.scale).")
    arrays = []
    for name, a, dim, what in (
        ("x", x, n, "states"),
        ("xp", xp, n, "states"),
        ("u", u, m, "inputs"),
        ("up", up, m, "inputs"),
    ):
        a = np.atleast_2d(coerce.real_array(name, a, finite=False, allow_empty=True, hint=f"{name} holds {what}."))
        if a.shape[-1] != dim:
            raise coerce.InputError(f"{name} must have shape (N, {dim}) ({what}), got {a.shape}.")
        arrays.append(a)
    x, xp, u, up = arrays
    d = x - xp
    df = system.drift_batch(x, u) - system.drift_batch(xp, up)
    if getattr(system, "sigmas", None) is not None and system.p == 0:  # a noise-free system: no diffusion term
        Ds = np.zeros((len(x), system.n, 0))
    else:
        Ds = np.stack([system.sigma(a) - system.sigma(b) for a, b in zip(x, xp)])  # (N, n, p)
    W = np.einsum("ni,ij,nj->n", d, P, d)
    Wp = np.maximum(W, 1e-300)
    V1 = scale * (q / 2.0) * Wp ** (q / 2.0 - 1.0)
    V2 = scale * (q / 2.0) * (q / 2.0 - 1.0) * Wp ** (q / 2.0 - 2.0)
    tr = np.einsum("nip,ij,njp->n", Ds, P, Ds)
    g = np.einsum("nip,ij,nj->np", Ds, P, d)
    return V1 * (2 * np.einsum("ni,ij,nj->n", d, P, df) + tr) + 2 * V2 * np.sum(g * g, axis=1)
