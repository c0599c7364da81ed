"""Theorem 5.10 (``lemma6``), over a finite horizon: Equation (5.21) (``simultaneous1``) / Equation (5.22)
(``simultaneous2``) (Kushner's finite-time supermartingale inequality), the constant ``alpha`` of the theorem
(:func:`lemma6_alpha`, :func:`hessian_trace_sup`) and the inverse queries.

Every function takes plain numbers (the adapter over certificate and design objects is
:func:`stochabs_nb.guarantees.statements.lemma6_from_objects`); re-exported from
:mod:`stochabs_nb.guarantees.lemmas` and :mod:`stochabs_nb.guarantees`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stochabs_nb.core import coerce
from stochabs_nb.core.display import compact_repr, format_value, html_table
from stochabs_nb.core.paper import cite, cite_if_label
from stochabs_nb.guarantees._args import (
    _convention as check_convention,
    _finite_inflation,
    _int,
    _matrix,
    _nonneg,
    _pos,
    _prob,
    _q,
    _region_vertices,
    _text,
)
from stochabs_nb.sets.boxes import as_set

__all__ = [
    "hessian_trace_sup",
    "AlphaResult",
    "lemma6_alpha",
    "Lemma6Bound",
    "lemma6_bound",
    "lemma6_probability_for_inflation",
    "lemma6_min_inflation",
]


def hessian_trace_sup(sigmas, H, region, method: str = "vertex") -> float:
    """``sup_{x in region} sum_i x^T sigma_i^T H sigma_i x`` for linear diffusion and PSD ``H``.

    ``method="vertex"``: exact -- a convex quadratic attains its maximum over a box at a vertex
    (for a union of boxes, the maximum over all members' vertices).  ``method="eigen"``:
    ``lambda_max(sum sigma_i^T H sigma_i) * sup ||x||_2^2`` (an upper bound, the reconstruction of
    the DC motor's published ``alpha = 0.6917``: this gives 0.6907, the vertex maximum 0.6880; errata E7).

    Parameters
    ----------
    sigmas : (p, n, n) array_like
        The linear diffusion's matrices.
    H : (n, n) array_like
        The (constant) Hessian of V's quadratic part.
    region : Box or BoxUnion
        The supremum is over this set.
    method : {"vertex", "eigen"}
        ``"vertex"``: the exact maximum over the vertices (the form is PSD); ``"eigen"``: the eigenvalue bound.

    Returns
    -------
    float

    Raises
    ------
    InputError
        If ``sigmas`` is not a ``(p, n, n)`` array matching the ``(n, n)`` matrix ``H``, ``method`` is neither
        ``'vertex'`` nor ``'eigen'``, ``region`` is not a box or union of boxes of dimension ``n``, or
        ``method='vertex'`` would enumerate more than ``MAX_REGION_VERTICES`` vertices.
    ValueError
        If ``H`` is not positive semidefinite.
    NumericalRangeError
        If the supremum overflows in floating point.

    References
    ----------
    Theorem 5.10 (``lemma6``): the uniform bound ``alpha`` on the trace term of Equation (5.24) (``bias``), taken over a
    set as the paper's case studies do ("as long as we are interested in dynamics of Sigma on D"); the ``'eigen'`` bound
    reconstructs the DC motor's published ``alpha``, errata E7 (docs/errata.md).
    """
    method = _text(method, "method", ("vertex", "eigen"))
    S = coerce.real_array("sigmas", sigmas, allow_empty=True, hint="sigmas is a (p, n, n) array of matrices.")
    if S.ndim == 2:
        S = S[None]
    H = _matrix(H, "H", square=True)
    n = H.shape[0]
    if S.ndim != 3 or S.shape[1:] != (n, n):
        raise coerce.InputError(f"sigmas must be a (p, {n}, {n}) array (H is {n} x {n}), got shape {S.shape}.")
    H = 0.5 * (H + H.T)
    with coerce.numeric("the Hessian trace sup (alpha)", "rescale sigmas, H or the region"):
        if np.min(np.linalg.eigvalsh(H)) < -1e-12 * max(1.0, np.max(np.abs(H))):
            raise ValueError("H must be positive semidefinite (the vertex maximum needs a convex quadratic).")
        Q = np.einsum("pki,kl,plj->ij", S, H, S)
        reg = as_set(region, "region")
        if getattr(reg, "boxes", None) is None:
            raise coerce.InputError("region must be a Box or BoxUnion (the supremum is over a set of states).")
        if np.asarray(reg.boxes[0].lo).size != n:
            raise coerce.InputError(
                f"region has dimension {np.asarray(reg.boxes[0].lo).size}, the matrices are {n} x {n}."
            )
        if method == "vertex":
            V = _region_vertices(reg, "method='vertex'", "use method='eigen' (an upper bound without enumeration).")
            out = float(np.max(np.einsum("ki,ij,kj->k", V, Q, V)))
        else:
            out = float(np.max(np.linalg.eigvalsh(Q)) * reg.sup_norm2() ** 2)
    if not np.isfinite(out):
        raise coerce.NumericalRangeError(
            f"the Hessian trace sup (alpha) is {out}: it overflows in floating point; rescale sigmas, H or the region."
        )
    return out


@dataclass(frozen=True)
class AlphaResult:
    """``alpha = sup Tr(sigma^T d_xx V sigma)`` of Theorem 5.10 (`lemma6`) over a set.

    ``exists`` is False when no finite bound exists (q = 1, errata E7); ``value`` is then ``inf``.

    Attributes
    ----------
    value : float
        The supremum (``inf`` when it does not exist).
    exists : bool
    hessian_factor : float
        The factor of ``d_xx V`` in front of ``P`` (``q = 2``: ``2c``).
    region : Box or BoxUnion
        The set of the supremum.
    convention : str
    method : {"vertex", "eigen"}
    note : str

    References
    ----------
    Theorem 5.10 (``lemma6``): its constant ``alpha``; ``exists`` is False for ``q = 1``, errata E7 (docs/errata.md),
    and ``hessian_factor`` records the scale of ``V``, errata E6 (docs/errata.md).
    """

    value: float
    exists: bool
    hessian_factor: float
    region: object
    convention: str
    method: str
    note: str = ""

    def __repr__(self) -> str:
        return compact_repr(
            "AlphaResult",
            [("value", self.value), ("exists", self.exists), ("method", self.method), ("convention", self.convention)],
        )

    def _repr_html_(self) -> str:
        rows = [
            ("alpha", self.value if self.exists else "does not exist (q = 1, errata E7)"),
            ("Hessian", f"{format_value(self.hessian_factor)} P"),
            ("over", str(self.region)),
            ("method", self.method),
            ("convention", self.convention),
        ]
        return html_table(f"alpha of {cite('lemma6')}", rows, note=self.note or None)


def lemma6_alpha(
    sigmas, P, region, q: int, V_scale: str = "lemma", convention: str = "sound", method: str = "vertex"
) -> AlphaResult:
    """``alpha`` of Theorem 5.10 (`lemma6`) for ``V`` of Equation (3.5) (`V`) and a linear diffusion, over ``region``.

    Theorem 5.10 (`lemma6`) asks for ``Tr(sigma(x)^T d_xx V(x, y) sigma(x)) <= alpha`` for all ``x, y``.
    For the quadratic ``V = c d^T P d`` the Hessian in ``x`` is ``2cP`` and the trace is
    ``2c sum_i x^T sigma_i^T P sigma_i x``, unbounded on ``R^n`` for a linear diffusion, so --
    as in the paper ("as long as we are interested in the dynamics on D" / "on Z") -- the supremum is
    taken over a set the paths are assumed to stay in; the bound says nothing about paths that leave
    it (the Monte Carlo check reports how many do).

    * ``convention="sound"``: ``q = 2`` with ``V_scale="lemma"`` (``V = 1/2 d^T P d``): Hessian ``P``;
      ``V_scale="unscaled"`` (``V = d^T P d``, the pendulum study): Hessian ``2P``.  ``q = 1``
      (``V = sqrt(d^T P d)``): the Hessian is unbounded near ``d = 0``, no ``alpha`` exists (E7) --
      use the ``q = 2`` form of the same ``P`` instead (a valid delta-ISS-M_2 Lyapunov function under
      the same LMI `LMI`).
    * ``convention="paper"``: Hessian ``P`` in every case (the pendulum's 0.0032 and the DC motor's
      0.6917 both use it; for the unscaled pendulum ``V`` this halves ``alpha`` against
      ``alpha_lo = lambda_min(P)``).

    Parameters
    ----------
    sigmas : (p, n, n) array_like
        The linear diffusion's matrices.
    P : (n, n) array_like
        The certificate's matrix.
    region : Box or BoxUnion
        The supremum is over this set.
    q : int
        Moment order of V.
    V_scale : {"lemma", "unscaled"}
    convention : {"sound", "paper"}
    method : {"vertex", "eigen"}
        As :func:`hessian_trace_sup`.

    Returns
    -------
    AlphaResult

    Raises
    ------
    InputError
        If ``q`` is not an integer, ``V_scale``, ``convention`` or ``method`` is not one of its options, or (as
        :func:`hessian_trace_sup`) the matrices or the region do not fit.
    ValueError
        If ``q`` is neither 1 nor 2, or ``P`` is not positive semidefinite.
    NumericalRangeError
        If the supremum overflows in floating point.

    References
    ----------
    Theorem 5.10 (``lemma6``) for ``V`` of Equation (3.5) (``V``) (Lemma 3.4 (``lem:lyapunov``)): the Hessian of one and
    the same ``V``, errata E6 (docs/errata.md); no ``alpha`` for ``q = 1``, errata E7 (docs/errata.md).
    ``convention='paper'`` takes the Hessian ``P``, as the published 0.0032 and 0.6917 do.
    """
    check_convention(convention)
    q = _int(q, "q", hint="q must be 1 or 2 (eq V).")
    if q not in (1, 2):
        raise ValueError(f"q must be 1 or 2 (eq V), got {q}.")
    method = _text(method, "method", ("vertex", "eigen"))
    V_scale = _text(V_scale, "V_scale", ("lemma", "unscaled"))
    if convention == "sound" and q == 1:
        return AlphaResult(
            float("inf"),
            False,
            float("nan"),
            region,
            convention,
            method,
            "q = 1: V = sqrt(d^T P d) has an unbounded Hessian near d = 0, so no uniform alpha "
            "exists (errata E7); use the q = 2 form of the same P.",
        )
    if convention == "paper":
        factor, note = 1.0, "Hessian taken as P (as the paper's numbers do)"
    elif V_scale == "unscaled":
        factor, note = 2.0, "V = d^T P d: Hessian 2P"
    elif V_scale == "lemma":
        factor, note = 1.0, "V = 1/2 d^T P d: Hessian P"
    else:
        raise ValueError(f"V_scale must be 'lemma' or 'unscaled', got {V_scale!r}.")
    val = factor * hessian_trace_sup(sigmas, P, region, method)
    return AlphaResult(val, True, factor, region, convention, method, note)


@dataclass(frozen=True)
class Lemma6Bound:
    """Result of :func:`lemma6_bound`: ``P{sup_k ||xi(k tau) - X(k)|| > e + eps} <= violation``.

    Attributes
    ----------
    violation : float
        The upper bound on the probability of leaving the tube.
    probability : float
        ``1 - violation``: the lower bound on satisfying ``phi^(e + eps)``.
    regime : str
        Which equation gave it (``simultaneous1`` or ``simultaneous2``).
    lam : float
        ``alpha_lo(e^q)``.
    threshold : float
        The threshold ``e`` of the stochastic part.
    horizon_time : float
        ``N tau``.

    References
    ----------
    Theorem 5.10 (``lemma6``): the bound of Equation (5.21) (``simultaneous1``) or Equation (5.22) (``simultaneous2``),
    named in ``regime``.
    """

    violation: float
    probability: float
    regime: str
    lam: float
    threshold: float
    horizon_time: float

    def __repr__(self) -> str:
        return compact_repr(
            "Lemma6Bound",
            [("probability", self.probability), ("violation", self.violation), ("regime", self.regime)],
        )

    def _repr_html_(self) -> str:
        rows = [
            ("P[phi^(e + eps)] >=", self.probability),
            ("violation <=", self.violation),
            ("from", cite_if_label(self.regime)),
            ("threshold e", self.threshold),
            ("alpha_lo(e^q)", self.lam),
            ("N tau", self.horizon_time),
        ]
        return html_table(f"Probability bound of {cite('lemma6')}", rows)


def _precision(precision) -> float:
    """The noise-free abstraction's precision ``eps``, a finite number ``>= 0`` (InputError otherwise)."""
    return _nonneg(precision, "precision", "precision is the noise-free abstraction's (a finite number >= 0).")


def _horizon(N) -> int:
    """The horizon ``N`` in steps, an integer ``>= 0`` (InputError otherwise)."""
    return _int(N, "N", low=0, hint="N is the horizon in steps (an integer >= 0).")


def lemma6_bound(
    alpha: float, kappa: float, alpha_lo_coef: float, q: int, eps: float, N: int, tau: float, V0: float = 0.0
) -> Lemma6Bound:
    """Theorem 5.10 (`lemma6`), Equation (5.21) (`simultaneous1`) (``lam >= alpha/(2 kappa)``) and Equation (5.22)
    (`simultaneous2`).

    With ``lam = alpha_lo(e^q) = alpha_lo_coef * e^q`` and ``T = N tau``, Kushner's finite-time
    inequality (Chapter III, Theorem 1) for ``L V <= -kappa V + alpha/2`` (Equation (5.24) (`bias`)) gives

    * ``P{sup_{t<=T} V >= lam} <= 1 - (1 - V0/lam) exp(-alpha T / (2 lam))`` if ``lam >= alpha/(2 kappa)``,
    * ``P{sup_{t<=T} V >= lam} <= (V0 + (e^{kappa T} - 1) alpha/(2 kappa)) / (lam e^{kappa T})`` otherwise;

    with ``V0 = V(x0, x0) = 0`` these are Equation (5.21) (`simultaneous1`)/Equation (5.22) (`simultaneous2`).  The
    event
    ``sup_k ||xi(k tau) - X(k)|| > e + eps`` implies ``sup_k V(xi, xi-bar) > lam`` because the abstract
    run stays within ``eps`` of the noise-free run (precision from Equation (5.19) (`bisim_cond200`) or
    Equation (5.12) (`bisim_cond10`)/Equation (5.13) (`bisim_cond0`)) and ``alpha_lo(||.||^q) <= V``.

    Assumptions: a delta-ISS-M_q Lyapunov function ``V`` with rate ``kappa`` valid for the pair
    (stochastic path, noise-free path) with the same input; ``alpha`` bounds the Hessian trace along
    the path (over the set the path stays in, see :func:`lemma6_alpha`).  The two regimes agree at
    ``lam = alpha/(2 kappa)``.

    Parameters
    ----------
    alpha : float
        ``alpha`` of Theorem 5.10 (`lemma6`) (:func:`lemma6_alpha`).
    kappa : float
        Rate of the certificate (> 0).
    alpha_lo_coef : float
        ``alpha_lo`` coefficient (> 0).
    q : int
        Moment order.
    eps : float
        The threshold ``e`` of the stochastic part (> 0).
    N : int
        Horizon in steps.
    tau : float
        Sampling time (> 0).
    V0 : float
        ``V`` at the initial pair (0: the runs start together).

    Returns
    -------
    Lemma6Bound

    Raises
    ------
    InputError
        If ``alpha`` or ``V0`` is negative or not finite, ``kappa``, ``alpha_lo_coef``, ``eps`` or ``tau`` is not a
        finite number ``> 0``, ``N`` is not an integer ``>= 0`` or ``q`` is not an integer ``>= 1``.
    NumericalRangeError
        If ``alpha_lo(e^q)`` or the bound cannot be computed in floating point (overflow).

    References
    ----------
    Theorem 5.10 (``lemma6``): Equation (5.21) (``simultaneous1``) and Equation (5.22) (``simultaneous2``), from
    Equation (5.23) (``final_probability``) and Equation (5.24) (``bias``) by Kushner's finite-time supermartingale
    inequality (the paper's reference [kushner], Chapter III, Theorem 1); the term with ``V0 > 0`` is that inequality's
    own, not printed in the paper (which starts the runs together, ``V0 = 0``).
    """
    alpha = coerce.real(
        "alpha",
        alpha,
        nonnegative=True,
        hint="alpha must be a finite non-negative number (for q = 1 it does not exist, errata E7).",
    )
    kappa = _pos(kappa, "kappa")
    a = _pos(alpha_lo_coef, "alpha_lo_coef")
    e = _pos(eps, "e")
    N = _horizon(N)
    tau = _pos(tau, "tau")
    q = _q(q)
    V0 = _nonneg(V0, "V0", "V0 is V at the initial pair (a finite number >= 0).")
    with coerce.numeric(
        "the bound of Theorem 5.10 (lemma6)", "use less extreme alpha, kappa, alpha_lo_coef, e, N, tau or V0"
    ):
        return _lemma6_bound(alpha, kappa, a, q, e, N, tau, V0)


def _lemma6_bound(alpha, kappa, a, q, e, N, tau, V0) -> Lemma6Bound:
    T = N * tau
    lam = a * e**q
    if not (lam > 0 and np.isfinite(lam)):
        raise coerce.NumericalRangeError(
            f"alpha_lo(e^q) = {lam:g} for e = {e:g}, q = {q}, alpha_lo_coef = {a:g}: not a positive finite number in "
            "floating point; use less extreme e or alpha_lo_coef."
        )
    if lam >= alpha / (2.0 * kappa):
        v = 1.0 - max(0.0, 1.0 - V0 / lam) * math.exp(-alpha * T / (2.0 * lam))
        regime = "simultaneous1"
    else:
        v = (V0 * math.exp(-kappa * T) + (-math.expm1(-kappa * T)) * alpha / (2.0 * kappa)) / lam
        regime = "simultaneous2"
    if np.isnan(v):
        raise coerce.NumericalRangeError(
            f"the bound of Theorem 5.10 (lemma6) is not a number for alpha = {alpha:g}, kappa = {kappa:g}, T = N tau "
            f"= {T:g} "
            "(an overflow); use less extreme values."
        )
    v = min(1.0, max(0.0, v))
    return Lemma6Bound(v, 1.0 - v, regime, lam, e, T)


def lemma6_probability_for_inflation(
    inflation: float, precision: float, alpha: float, kappa: float, alpha_lo_coef: float, q: int, N: int, tau: float
) -> Lemma6Bound:
    """Best lower bound of Theorem 5.10 (`lemma6`) for ``phi^r`` with ``r = inflation``: ``e = r - eps``.

    Parameters
    ----------
    inflation : float
        The radius ``r`` of ``phi^r`` (> 0).
    precision : float
        Precision of the noise-free abstraction (``r - precision`` is left for the stochastic part).
    alpha, kappa, alpha_lo_coef : float
        As :func:`lemma6_bound`.
    q, N : int
    tau : float

    Returns
    -------
    Lemma6Bound

    Raises
    ------
    InputError
        If ``inflation`` is not a finite number ``> 0``, ``precision`` is negative or not finite, or another argument is
        refused as by :func:`lemma6_bound`.
    ValueError
        If ``inflation <= precision`` (Theorem 5.10 (``lemma6``) needs ``e = r - eps > 0``).
    NumericalRangeError
        As :func:`lemma6_bound` (an overflow).

    References
    ----------
    Theorem 5.10 (``lemma6``), Equation (5.21) (``simultaneous1``) / Equation (5.22) (``simultaneous2``) with
    ``epsilon = r - eps``: the event bounded is ``sup_k ||xi(k tau) - X(k)|| > epsilon + eps``, ``eps`` the precision of
    Equation (5.19) (``bisim_cond200``) or of Equation (5.12) (``bisim_cond10``) and Equation (5.13) (``bisim_cond0``).
    """
    r = _pos(inflation, "inflation")
    precision = _precision(precision)
    if r <= precision:
        raise ValueError(
            f"The inflation r={r:g} must exceed the precision eps={precision:g} (Theorem 5.10 (lemma6) bounds "
            "P{sup > e + eps} with e > 0)."
        )
    try:
        return lemma6_bound(alpha, kappa, alpha_lo_coef, q, r - precision, N, tau)
    except coerce.NumericalRangeError as exc:
        raise coerce.NumericalRangeError(
            f"{exc} Here e = inflation - precision = {r - precision:g} (inflation {r:g}, precision {precision:g})."
        ) from exc


def lemma6_min_inflation(
    p: float, precision: float, alpha: float, kappa: float, alpha_lo_coef: float, q: int, N: int, tau: float
) -> float:
    """Smallest inflation ``r = eps + e`` with Theorem 5.10 (`lemma6`) probability ``>= p`` (closed forms).

    Regime Equation (5.21) (`simultaneous1`): ``exp(-alpha T/(2 lam)) >= p`` iff ``lam >= alpha T / (2 ln(1/p))``;
    regime Equation (5.22) (`simultaneous2`): ``lam >= (1 - e^{-kappa T}) alpha / (2 kappa (1 - p))``.  The bound is
    continuous and decreasing in ``lam``, so the answer is the regime-consistent solution.

    Parameters
    ----------
    p : float
        Wanted probability, in ``(0, 1)``.
    precision, alpha, kappa, alpha_lo_coef : float
        As :func:`lemma6_probability_for_inflation`.
    q, N : int
    tau : float

    Returns
    -------
    float
        The smallest inflation radius.

    Raises
    ------
    InputError
        If ``p`` is not strictly between 0 and 1, ``alpha`` or ``precision`` is negative or not finite, ``kappa``,
        ``alpha_lo_coef`` or ``tau`` is not a finite number ``> 0``, ``N`` is not an integer ``>= 0`` or ``q`` is not an
        integer ``>= 1``.
    NumericalRangeError
        If the radius cannot be computed in floating point (overflow).

    References
    ----------
    Theorem 5.10 (``lemma6``), Equation (5.21) (``simultaneous1``) and Equation (5.22) (``simultaneous2``) solved for
    the radius (closed forms in each regime).
    """
    p = _prob(p)
    alpha = _nonneg(alpha, "alpha", "alpha must be a finite non-negative number (errata E7).")
    kappa, a = _pos(kappa, "kappa"), _pos(alpha_lo_coef, "alpha_lo_coef")
    precision = _precision(precision)
    q = _q(q)
    T = _horizon(N) * _pos(tau, "tau")
    if alpha == 0 or T == 0:
        return precision
    with coerce.numeric(
        "the smallest inflation of Theorem 5.10 (lemma6)",
        "use less extreme alpha, kappa, alpha_lo_coef, N, tau, p or precision",
    ):
        thr = alpha / (2 * kappa)
        lam1 = alpha * T / (2.0 * math.log(1.0 / p))
        lam2 = -math.expm1(-kappa * T) * alpha / (2.0 * kappa * (1.0 - p))
        lam = lam1 if lam1 >= thr else lam2
        r = precision + (lam / a) ** (1.0 / q)
    return _finite_inflation(r, "alpha, kappa, alpha_lo_coef, N, tau and p")
