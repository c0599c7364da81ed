"""The probability bounds of Theorem 5.12 (`lemma2`), Theorem 5.8 (`lemma5`) and Theorem 5.10 (`lemma6`), their inverse
queries, and the precisions of
the noise-free Corollaries they are used with.

* Theorem 5.12 (`lemma2`) -- pointwise in time: ``P{||xi(k tau) - X(k)|| >= e} <= (eps / e)^q`` (Markov on the q-th
  moment, :func:`markov_bound`);
* Theorem 5.10 (`lemma6`) -- finite horizon, Equation (5.21) (`simultaneous1`) / Equation (5.22) (`simultaneous2`)
  (Kushner's finite-time
  supermartingale inequality), with ``alpha`` of :func:`lemma6_alpha`;
* Theorem 5.8 (`lemma5`) -- infinite horizon, Equation (5.20) (`simultaneous`), from a quadratic stochastic bisimulation
  function
  found by an SDP (:func:`lemma5_bisimulation_function`, ``U = {0}``).

Every function takes plain numbers (the adapter over certificate and design objects is
:func:`stochabs_nb.guarantees.statements.lemma6_from_objects`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from stochabs_nb.core import coerce
from stochabs_nb.core.display import compact_repr, format_value, html_table
from stochabs_nb.core.paper import cite, cite_if_label
from stochabs_nb.guarantees._args import _convention, _int, _matrix, _nonneg, _pos, _prob, _text
from stochabs_nb.sets.boxes import as_set

check_convention = _convention  # every convention argument refused by name (arrays, None, ...)

#: most region vertices ``hessian_trace_sup`` / the SDP of Theorem 5.8 (`lemma5`) enumerate (counted before building)
MAX_REGION_VERTICES = 1 << 18


def _region_vertices(reg, what: str, alternative: str) -> np.ndarray:
    """The vertices of a box / union of boxes, counted first (``sum 2^n``) and refused beyond the limit."""
    count = sum(2 ** int(np.asarray(b.lo).size) for b in reg.boxes)
    if count > MAX_REGION_VERTICES:
        raise coerce.InputError(
            f"region has {count:.3g} vertices (2^n for each box), more than the {MAX_REGION_VERTICES} that {what} "
            f"enumerates; {alternative}"
        )
    return np.concatenate([b.vertices() for b in reg.boxes])


def _q(q, name="q"):
    q = _int(q, name, hint="The moment order q is an integer >= 1.")
    if q < 1:
        raise coerce.InputError(f"the moment order {name} must be >= 1, got {q}.")
    return q


__all__ = [
    "markov_bound",
    "lemma2_probability",
    "lemma2_min_inflation",
    "hessian_trace_sup",
    "AlphaResult",
    "lemma6_alpha",
    "Lemma6Bound",
    "lemma6_bound",
    "lemma6_probability_for_inflation",
    "lemma6_min_inflation",
    "precision_bisim_cond200",
    "precision_bisim_cond0",
    "BisimulationFunction",
    "lemma5_bisimulation_function",
    "lemma5_bound",
    "lemma5_min_inflation",
    "bisect_monotone",
]


def markov_bound(moment_q: float, q: int, e: float, convention: str = "paper") -> float:
    """Markov's inequality for ``P{||Y|| >= e}`` from the q-th moment ``E||Y||^q``.

    * ``convention="paper"`` (default, the proof of Theorem 5.12 (`lemma2`) as printed): Markov on the first
      moment, then Jensen, ``P <= E||Y|| / e <= (E||Y||^q)^{1/q} / e``;
    * ``convention="sound"``: Markov on ``||Y||^q`` itself, ``P = P{||Y||^q >= e^q} <= E||Y||^q / e^q``,
      which is never larger when the bound is informative (``(m^{1/q}/e)^q <= m^{1/q}/e`` iff
      ``m^{1/q} <= e``).

    Parameters
    ----------
    moment_q : float
        ``E||Y||^q`` (non-negative).
    q : int
        Moment order (``>= 1``).
    e : float
        Threshold (``> 0``).
    convention : {"paper", "sound"}

    Returns
    -------
    float
        The bound, capped at 1.

    Raises
    ------
    InputError
        If ``moment_q`` is negative or not a finite number, ``q`` is not an integer ``>= 1``, ``e`` is not a finite
        number ``> 0``, or ``convention`` is neither ``'paper'`` nor ``'sound'``.

    References
    ----------
    Theorem 5.12 (``lemma2``): the Markov step of its proof (the paper's reference [oksendal]), as printed with
    ``convention='paper'`` (first moment, then Jensen). ``convention='sound'`` applies Markov to ``||Y||^q`` directly,
    which is never weaker when the bound is informative; this is a choice, not an erratum (docs/sound_guarantees.md,
    section 2).
    """
    check_convention(convention)
    e = _pos(e, "e")
    q = _q(q)
    moment_q = _nonneg(moment_q, "moment_q", "the q-th moment E||Y||^q must be a finite number >= 0.")
    ratio = moment_q ** (1.0 / q) / e
    if not ratio < 1.0:  # also +inf: the bound is trivial
        return 1.0
    return min(1.0, ratio if convention == "paper" else ratio**q)


def _lemma2_q(q, convention):
    q = 1 if q is None else _q(q)
    return 1 if convention == "paper" else q


def lemma2_probability(eps: float, inflation: float, q: int = 1, convention: str = "sound") -> float:
    """Lower bound of Theorem 5.12 (`lemma2`) for ``<>W^e`` (pointwise in time): ``1 - (eps/e)^q`` (sound), ``1 -
    eps/e``
    (paper).

    Theorem 5.12 (`lemma2`) (with Definition 5.11 (`NAPSR`)): if ``S_tau(Sigma)`` and ``S_q(Sigma)`` are
    ``eps``-approximately bisimilar in the q-th moment (Theorem 5.1 (`main_theorem`)/Theorem 5.3 (`main_theorem2`):
    ``(E||xi - X||^q)^{1/q} <= eps`` for related states), then Markov's inequality on ``||xi - X||^q``
    gives ``P{||xi - X|| >= e} <= E||xi - X||^q / e^q <= (eps/e)^q``.  A refined controller that
    makes the abstract run visit ``W`` at step ``k`` gives ``xi(k tau) in W^e`` with probability
    ``>= 1 - (eps/e)^q``.  The paper's proof applies Markov to the first moment and then Jensen,
    ``<= eps/e``; ``convention="paper"`` keeps that (``q`` is then ignored).  With ``q = 2`` the radius
    for 90 % shrinks from ``10 eps`` to ``sqrt(10) eps`` (3.2x).

    Soundness rests on ``eps``: it must be a precision that the chosen convention certifies, in the
    moment ``q`` passed here (a design's ``q``); an ``eps`` from an unsound design makes the number
    unsupported, not merely loose.  For a system whose enclosures hold only on ``D`` the bound also
    needs the paths to stay in ``D`` (:func:`conditional_note`).

    Parameters
    ----------
    eps : float
        Certified precision in the q-th moment.
    inflation : float
        Radius ``e >= eps``.
    q : int
        Moment order of the precision (default 1: the first-moment bound).
    convention : {"sound", "paper"}

    Returns
    -------
    float

    Raises
    ------
    InputError
        If ``eps`` is negative or not finite, ``inflation`` is not a finite number ``> 0``, ``q`` is not an integer
        ``>= 1`` or ``convention`` is unknown.
    ValueError
        If ``inflation < eps`` (``eps_hat = eps/e`` must lie in ``[0, 1]``).

    References
    ----------
    Theorem 5.12 (``lemma2``) with Definition 5.11 (``NAPSR``): ``1 - eps_hat`` with ``eps_hat = eps/e`` (paper) or
    ``(eps/e)^q`` (sound, Markov on the q-th moment; docs/sound_guarantees.md, section 2); ``eps`` is the precision of
    Theorem 5.1 (``main_theorem``) or Theorem 5.3 (``main_theorem2``).
    """
    check_convention(convention)
    eps = _nonneg(eps, "eps", "eps is the certified precision (a finite number >= 0).")
    e = _pos(inflation, "inflation e")
    q = _lemma2_q(q, convention)
    if e < eps:
        raise ValueError(
            f"Theorem 5.12 (lemma2) needs the inflation e={e:g} >= the precision eps={eps:g} "
            "(eps_hat = eps/e in [0, 1]); choose a larger inflation."
        )
    return 1.0 - (eps / e) ** q


def lemma2_min_inflation(eps: float, p: float, q: int = 1, convention: str = "sound") -> float:
    """Smallest ``e`` with Theorem 5.12 (`lemma2`)'s bound ``>= p``: ``e = eps / (1 - p)^{1/q}`` (paper: ``eps / (1 -
    p)``).

    Parameters
    ----------
    eps : float
        Certified precision in the q-th moment.
    p : float
        Wanted probability, in ``(0, 1)``.
    q : int
        Moment order (default 1).
    convention : {"sound", "paper"}

    Returns
    -------
    float

    Raises
    ------
    InputError
        If ``eps`` is negative or not finite, ``p`` is not strictly between 0 and 1, ``q`` is not an integer ``>= 1`` or
        ``convention`` is unknown.
    NumericalRangeError
        If the radius overflows in floating point (``p`` too close to 1 for ``eps``).

    References
    ----------
    Theorem 5.12 (``lemma2``), solved for the radius: the pendulum study's ``W_1^{0.28}`` with probability at least 70 %
    is ``eps/(1 - p) = 0.085/0.3`` (paper convention); the q-th root is the sound convention's
    (docs/sound_guarantees.md, section 2).
    """
    check_convention(convention)
    eps = _nonneg(eps, "eps", "eps is the certified precision (a finite number >= 0).")
    p = _prob(p)
    q = _lemma2_q(q, convention)
    return _finite_inflation(eps / (1.0 - p) ** (1.0 / q), "eps, p")


def _finite_inflation(r, names: str) -> float:
    """An inflation radius must be a finite number: an overflow is refused (naming the inputs), never returned."""
    r = float(r)
    if not np.isfinite(r):
        raise coerce.NumericalRangeError(
            f"the smallest inflation radius is {r} (an overflow in floating point): {names} are too extreme; use "
            "a smaller precision or a probability further from 1."
        )
    return r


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
    N = _int(N, "N", low=0, hint="N is the horizon in steps (an integer >= 0).")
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
    precision = _nonneg(precision, "precision", "precision is the noise-free abstraction's (a finite number >= 0).")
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
    precision = _nonneg(precision, "precision", "precision is the noise-free abstraction's (a finite number >= 0).")
    q = _q(q)
    T = _int(N, "N", low=0, hint="N is the horizon in steps (an integer >= 0).") * _pos(tau, "tau")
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


def precision_bisim_cond200(
    eta: float, beta_coef: float, kappa: float, tau: float, q: int, gamma_mu: float = 0.0, convention: str = "sound"
) -> float:
    """Precision ``eps`` of the noise-free abstraction from Equation (5.19) (`bisim_cond200`) (Corollary 5.4
    (`theorem10`)).

    Theorem 5.8 (`lemma5`)/Theorem 5.10 (`lemma6`) need ``S_tau(Sigma-bar)`` and ``S_q(Sigma)`` ``eps``-bisimilar.  With
    ``beta(r, s) = beta_coef r e^{-kappa s}`` and ``gamma(mu) = gamma_mu``:

    * ``"paper"``: ``beta(eps, tau) + gamma(mu) + eta <= eps`` with the q-th-moment ``beta`` used
      as a delta-ISS ``beta``: ``eps = (eta + gamma_mu) / (1 - beta_coef e^{-kappa tau})`` (the
      pendulum's published 0.005: this gives 0.00469);
    * ``"sound"``: for the noise-free system the q-th moment is ``||.||^q``, so the delta-ISS ``beta``
      is ``(beta_coef r^q e^{-kappa s})^{1/q}``, i.e. Equation (5.14) (`bisim_cond2`) with ``h = 0``:
      ``(beta_coef e^{-kappa tau} eps^q + gamma_mu)^{1/q} + eta <= eps`` (solved by bisection; closed
      form for ``gamma_mu = 0``).

    Parameters
    ----------
    eta : float
        State quantisation (> 0).
    beta_coef, kappa : float
        ``beta(r, s) = beta_coef r e^{-kappa s}``.
    tau : float
        Sampling time (> 0).
    q : int
        Moment order.
    gamma_mu : float
        The input term ``gamma(mu)`` (0 with finite inputs).
    convention : {"sound", "paper"}

    Returns
    -------
    float
        The smallest precision.

    Raises
    ------
    InputError
        If ``eta``, ``beta_coef``, ``kappa`` or ``tau`` is not a finite number ``> 0``, ``q`` is not an integer
        ``>= 1``, ``gamma_mu`` is negative or not finite, or ``convention`` is unknown.
    ValueError
        If the contraction factor ``beta_coef e^{-kappa tau}`` (its q-th root in the sound convention) is ``>= 1``: no
        precision satisfies the condition.
    NumericalRangeError
        If the precision overflows in floating point.

    References
    ----------
    Equation (5.19) (``bisim_cond200``) of Corollary 5.4 (``theorem10``), which Theorem 5.8 (``lemma5``) and Theorem
    5.10 (``lemma6``) require. ``convention='paper'`` uses the q-th-moment ``beta`` as a delta-ISS ``beta`` (the
    pendulum's published 0.005); ``convention='sound'`` takes the q-th root, Equation (5.14) (``bisim_cond2``) with
    ``h = 0`` for the noise-free system (not an erratum: the noise-free q-th moment is ``||.||^q``).
    """
    check_convention(convention)
    eta = _pos(eta, "eta")
    beta_coef = _pos(beta_coef, "beta_coef")
    kappa, tau = _pos(kappa, "kappa"), _pos(tau, "tau")
    q = _q(q)
    gamma_mu = _nonneg(gamma_mu, "gamma_mu", "gamma_mu is the input term gamma(mu) (a finite number >= 0).")
    with coerce.numeric(
        "the precision of Equation (5.19) (bisim_cond200)", "use less extreme eta, beta_coef, kappa, tau or gamma_mu"
    ):
        out = _precision_bisim_cond200(eta, beta_coef, kappa, tau, q, gamma_mu, convention)
    return _finite_inflation(out, "eta, beta_coef, kappa, tau and gamma_mu")


def _precision_bisim_cond200(eta, beta_coef, kappa, tau, q, gamma_mu, convention) -> float:
    c = beta_coef * math.exp(-kappa * tau)
    if convention == "paper":
        if c >= 1:
            raise ValueError(
                f"beta_coef e^(-kappa tau) = {c:.4g} >= 1: Equation (5.19) (bisim_cond200) has no solution; use a "
                "larger tau."
            )
        return (eta + float(gamma_mu)) / (1.0 - c)
    cq = c ** (1.0 / q)
    if cq >= 1:
        raise ValueError(
            f"(beta_coef e^(-kappa tau))^(1/q) = {cq:.4g} >= 1: no precision satisfies Equation (5.19) "
            "(bisim_cond200); "
            "use a larger tau."
        )
    if gamma_mu == 0:
        return eta / (1.0 - cq)
    g = lambda e: (c * e**q + gamma_mu) ** (1.0 / q) + eta - e  # noqa: E731 (decreasing for large e)
    hi = (eta + gamma_mu ** (1.0 / q)) / (1.0 - cq) * 2 + 1.0
    return bisect_monotone(lambda e: g(e) <= 0, 0.0, hi)


def precision_bisim_cond0(
    eta: float,
    gamma_hat: float,
    alpha_lo: float,
    alpha_hi: float,
    kappa: float,
    tau: float,
    rho_mu: float = 0.0,
    convention: str = "sound",
    q: int = 1,
) -> float:
    """Precision from Equation (5.12) (`bisim_cond10`) and Equation (5.13) (`bisim_cond0`) (Corollary 5.2 (`theorem1`),
    linear alphas).

    ``alpha_hi eta <= alpha_lo eps`` and ``e^{-kappa tau} alpha_lo eps + I(mu) + gamma_hat eta <= alpha_lo eps``
    with ``I(mu) = rho(mu)/(e kappa)`` (paper) or ``rho(mu)(1 - e^{-kappa tau})/kappa`` (sound, errata E1).
    In the sound convention with ``q = 2`` the alphas act on ``||.||^2`` and the result is the square
    root, ``eps = max(eta (alpha_hi/alpha_lo)^{1/2}, ((gamma_hat eta + I)/(alpha_lo (1 - e^{-kappa tau})))^{1/2})``;
    the paper convention always uses the first-moment form.
    The DC motor (``gamma_hat = lambda_max/sqrt(lambda_min) = 1.44484`` as printed, ``eta = 0.01``,
    ``kappa = 20``, ``tau = 0.01``) gives 0.0797 (paper); with the dual-norm ``gamma_hat`` of errata E3
    (1.69992) it is 0.0938 (sound).  Which ``gamma_hat`` is passed is the caller's choice.

    Parameters
    ----------
    eta : float
        State quantisation (> 0).
    gamma_hat, alpha_lo, alpha_hi, kappa : float
        The certificate's constants.
    tau : float
        Sampling time (> 0).
    rho_mu : float
        The input term ``rho(mu)`` (0 with finite inputs).
    convention : {"sound", "paper"}
    q : int
        Moment order.

    Returns
    -------
    float
        The smallest precision.

    Raises
    ------
    InputError
        If ``eta``, ``kappa``, ``tau``, ``alpha_lo`` or ``alpha_hi`` is not a finite number ``> 0``, ``gamma_hat`` or
        ``rho_mu`` is negative or not finite, ``convention`` is unknown, or (sound convention) ``q`` is not an integer
        ``>= 1``.
    NumericalRangeError
        If the precision overflows in floating point.

    References
    ----------
    Equation (5.12) (``bisim_cond10``) and Equation (5.13) (``bisim_cond0``) of Corollary 5.2 (``theorem1``) with linear
    class-K functions; the input term ``rho(mu)(1 - e^{-kappa tau})/kappa`` of the sound convention is errata E1
    (docs/errata.md), and ``gamma_hat`` with the dual norm (errata E3, docs/errata.md) is the caller's choice.
    """
    check_convention(convention)
    eta, k, tau = _pos(eta, "eta"), _pos(kappa, "kappa"), _pos(tau, "tau")
    a_lo, a_hi = _pos(alpha_lo, "alpha_lo"), _pos(alpha_hi, "alpha_hi")
    gamma_hat = _nonneg(gamma_hat, "gamma_hat", "gamma_hat is the certificate's constant (a finite number >= 0).")
    rho_mu = _nonneg(rho_mu, "rho_mu", "rho_mu is the input term rho(mu) (a finite number >= 0).")
    qq = 1 if convention == "paper" else _q(q)
    with coerce.numeric(
        "the precision of Equation (5.12) (bisim_cond10)/Equation (5.13) (bisim_cond0)",
        "use less extreme eta, gamma_hat, alpha_lo, alpha_hi, kappa, tau or rho_mu",
    ):
        I = rho_mu / (math.e * k) if convention == "paper" else rho_mu * (-math.expm1(-k * tau)) / k
        e0 = (gamma_hat * eta + I) / (a_lo * (-math.expm1(-k * tau)))
        out = max(e0 ** (1.0 / qq), eta * (a_hi / a_lo) ** (1.0 / qq))
    return _finite_inflation(out, "eta, gamma_hat, alpha_lo, alpha_hi, kappa, tau and rho_mu")


@dataclass(frozen=True)
class BisimulationFunction:
    """A quadratic stochastic bisimulation function ``phi(x, xb) = z^T M z``, ``z = (x, xb)``.

    Attributes
    ----------
    M : (2n, 2n) ndarray
    sqrt_phi_max : float
        ``max sqrt(phi(x0, x0))`` over the region's vertices.
    region : Box or BoxUnion
    status : str
        The solver's status.
    solver : str
    generator_residual : float
        Largest eigenvalue of the generator matrix (``<= 0`` up to the tolerance).
    lower_bound_residual : float
        Smallest eigenvalue of ``M - [[I, -I], [-I, I]]`` (``>= 0`` up to the tolerance).
    valid : bool
        Both residuals within the tolerance.
    note : str

    References
    ----------
    Theorem 5.8 (``lemma5``): the stochastic bisimulation function ``phi`` of its hypothesis (defined in the paper's
    reference [julius1]) and ``sqrt(phi(x0, x0))`` of Equation (5.20) (``simultaneous``).
    """

    M: np.ndarray
    sqrt_phi_max: float
    region: object
    status: str
    solver: str
    generator_residual: float
    lower_bound_residual: float
    valid: bool
    note: str = ""

    def __repr__(self) -> str:
        return compact_repr(
            "BisimulationFunction",
            [("sqrt_phi_max", self.sqrt_phi_max), ("valid", self.valid), ("solver", self.solver)],
        )

    def _repr_html_(self) -> str:
        rows = [
            ("max sqrt(phi(x0, x0))", self.sqrt_phi_max),
            ("over", str(self.region)),
            ("M", self.M),
            ("solver", f"{self.solver} ({self.status})"),
            ("generator residual (<= 0)", self.generator_residual),
            ("lower-bound residual (>= 0)", self.lower_bound_residual),
            ("valid", self.valid),
        ]
        return html_table(f"Stochastic bisimulation function of {cite('lemma5')}", rows, note=self.note or None)

    def phi(self, x, xb) -> np.ndarray:
        """``phi(x, xb) = z^T M z`` with ``z = (x, xb)``, per row of ``x`` and ``xb``.

        Parameters
        ----------
        x, xb : (k, n) array_like
            States of the stochastic and of the noise-free system.

        Returns
        -------
        (k,) ndarray
        """
        z = np.concatenate([np.atleast_2d(x), np.atleast_2d(xb)], axis=1)
        return np.einsum("ki,ij,kj->k", z, self.M, z)

    def sqrt_phi_diag(self, x0) -> float:
        """``sqrt(phi(x0, x0))``, the quantity in Equation (5.20) (`simultaneous`).

        Parameters
        ----------
        x0 : (n,) array_like
            The initial state (of both systems).

        Returns
        -------
        float
        """
        x0 = np.asarray(x0, dtype=float)
        return float(np.sqrt(max(0.0, self.phi(x0, x0)[0])))


def lemma5_bisimulation_function(
    system, region=None, solver: Optional[str] = None, tol: float = 1e-6
) -> BisimulationFunction:
    """Quadratic stochastic bisimulation function between ``Sigma`` and ``Sigma-bar`` (``U = {0}``) by an SDP.

    Theorem 5.8 (`lemma5`) needs ``phi(xi, xi-bar)`` a non-negative supermartingale with
    ``phi >= ||x - xb||^2``.  For a linear system with ``U = {0}`` (verification, as in the DC-motor
    study; the paper points to the LMIs of its reference [julius1]) the pair
    ``z = (xi, xi-bar)`` obeys ``dz = A_bar z dt + sum_i Sigma_i z dW_i`` with
    ``A_bar = blkdiag(A, A)``, ``Sigma_i = blkdiag(sigma_i, 0)``; for ``phi = z^T M z``

    * ``L phi = z^T (M A_bar + A_bar^T M + sum_i Sigma_i^T M Sigma_i) z <= 0``  (LMI),
    * ``M >= [[I, -I], [-I, I]]`` (so ``phi >= ||x - xb||_2^2 >= ||x - xb||_inf^2``),
    * minimise ``max_{v in vertices(region)} v^T (M11 + M12 + M21 + M22) v`` (the worst
      ``phi(x0, x0)`` over the region, default ``D``; exact because the form is PSD).

    The solution is re-checked in floating point; ``valid`` requires the LMI residuals (largest
    eigenvalue of the generator matrix, smallest of ``M - E``) within ``tol`` relative to ``||M||``.
    Does not apply to nonlinear drifts or non-zero inputs: with a persistent input the noise does
    not die out and no supermartingale of this kind exists.

    Parameters
    ----------
    system : LinearSystem
    region : Box or BoxUnion, optional
        Where the worst ``phi(x0, x0)`` is minimised (default ``system.D``).
    solver : str, optional
        cvxpy solver (default Clarabel, then SCS).
    tol : float
        Relative tolerance of the re-check of the LMI residuals.

    Returns
    -------
    BisimulationFunction

    Raises
    ------
    InputError
        If ``tol`` is not a finite number ``> 0``, ``solver`` is not an installed cvxpy solver, ``region`` is not a box
        or union of boxes, or it has more than ``MAX_REGION_VERTICES`` vertices.
    ValueError
        If ``system`` is not linear, no SDP solver (Clarabel, SCS) is installed, or every solver tried failed.

    References
    ----------
    Theorem 5.8 (``lemma5``): its stochastic bisimulation function for ``U = {0}``. The SDP itself is not printed in the
    paper, which points to the LMIs of its reference [julius1] (equations (39), (40)); this quadratic search with a
    floating-point re-check is the toolkit's (cvxpy, Clarabel or SCS).
    """
    import cvxpy as cp  # lazy: cvxpy takes seconds to import and only the SDP searches need it

    if not getattr(system, "is_linear", False):
        raise ValueError("lemma5_bisimulation_function needs a LinearSystem (quadratic phi, U = {0}).")
    tol = coerce.real("tol", tol, positive=True, hint="tol is the relative tolerance of the re-check, e.g. 1e-6.")
    installed = list(cp.installed_solvers())
    if solver is not None:
        if not isinstance(solver, str) or solver.strip().upper() not in installed:
            raise coerce.InputError(
                f"solver={solver!r} is not an installed cvxpy solver; installed: {', '.join(installed) or 'none'} "
                "(SDP-capable: CLARABEL, SCS). Pass one of them or solver=None."
            )
        solver = solver.strip().upper()
    elif not any(s in installed for s in ("CLARABEL", "SCS")):
        raise ValueError(
            f"lemma5_bisimulation_function needs an SDP solver: neither CLARABEL nor SCS is installed (installed: "
            f"{', '.join(installed) or 'none'}); pip install clarabel."
        )
    A = np.asarray(system.A, dtype=float)
    n = A.shape[0]
    Z = np.zeros((n, n))
    Ab = np.block([[A, Z], [Z, A]])
    Sig = [np.block([[s, Z], [Z, Z]]) for s in np.asarray(system.sigmas)]
    I = np.eye(n)
    E = np.block([[I, -I], [-I, I]])
    reg = as_set(system.D if region is None else region, "region")
    if getattr(reg, "boxes", None) is None:
        raise coerce.InputError("region must be a Box or BoxUnion (the worst phi(x0, x0) is over a set of states).")
    V = _region_vertices(reg, "the SDP of Theorem 5.8 (lemma5)", "give a region of lower dimension.")
    M = cp.Variable((2 * n, 2 * n), symmetric=True)
    t = cp.Variable()
    Lm = M @ Ab + Ab.T @ M + sum(S.T @ M @ S for S in Sig)
    Ms = M[:n, :n] + M[:n, n:] + M[n:, :n] + M[n:, n:]
    cons = [0.5 * (Lm + Lm.T) << 0, M - E >> 0] + [t >= v @ Ms @ v for v in V]
    prob = cp.Problem(cp.Minimize(t), cons)
    tried = [solver] if solver else [s for s in ("CLARABEL", "SCS") if s in installed]
    last = None
    for s in tried:
        try:
            prob.solve(solver=s)
        except Exception as exc:  # noqa: BLE001 - try the next solver
            last = exc
            continue
        if M.value is None:
            continue
        Mv = 0.5 * (M.value + M.value.T)
        Lv = Mv @ Ab + Ab.T @ Mv + sum(S.T @ Mv @ S for S in Sig)
        gres = float(np.max(np.linalg.eigvalsh(0.5 * (Lv + Lv.T))))
        lres = float(np.min(np.linalg.eigvalsh(Mv - E)))
        scale = max(1.0, float(np.max(np.abs(Mv))))
        valid = gres <= tol * scale and lres >= -tol * scale
        Msv = Mv[:n, :n] + Mv[:n, n:] + Mv[n:, :n] + Mv[n:, n:]
        worst = float(np.max(np.einsum("ki,ij,kj->k", V, Msv, V)))
        if valid or s == tried[-1]:
            return BisimulationFunction(
                Mv,
                float(np.sqrt(max(worst, 0.0))),
                reg,
                str(prob.status),
                s,
                gres,
                lres,
                bool(valid),
                "" if valid else "LMI residuals above tolerance",
            )
    raise ValueError(
        f"The SDP for the stochastic bisimulation function failed ({last!r}); try solver='SCS' or 'CLARABEL'."
    )


def lemma5_bound(sqrt_phi0: float, eps: float, inflation: float, convention: str = "sound") -> float:
    """Lower bound on ``P{sup_k ||xi(k tau) - X(k)|| <= e}`` over the infinite horizon (Theorem 5.8 (`lemma5`)).

    ``phi(xi, xi-bar)`` is a non-negative supermartingale, so is ``sqrt(phi)`` (increasing concave),
    and the maximal inequality gives ``P{sup sqrt(phi) >= l} <= sqrt(phi(x0, x0)) / l``.  With the
    noise-free run within ``eps`` of the abstract run:

    * ``"sound"``: ``P{sup ||xi - X|| > e} <= sqrt(phi0) / (e - eps)`` (needs ``e > eps``) -- what the
      proof's last step actually yields;
    * ``"paper"``: Equation (5.20) (`simultaneous`) as printed, ``(sqrt(phi0) + eps) / e``; it is weaker whenever it
      is non-trivial (``(a + eps)/e >= a/(e - eps)`` iff ``e >= a + eps``), hence also valid.

    Parameters
    ----------
    sqrt_phi0 : float
        ``sqrt(phi(x0, x0))``.
    eps : float
        Precision of the noise-free run against the abstract run.
    inflation : float
        The radius ``e`` (> 0).
    convention : {"sound", "paper"}

    Returns
    -------
    float
        The probability lower bound (>= 0).

    Raises
    ------
    InputError
        If ``sqrt_phi0`` or ``eps`` is negative or not finite, ``inflation`` is not a finite number ``> 0`` or
        ``convention`` is unknown.
    ValueError
        If ``inflation <= eps`` in the sound convention (the theorem needs ``e > eps``).

    References
    ----------
    Theorem 5.8 (``lemma5``): Equation (5.20) (``simultaneous``) as printed (``convention='paper'``);
    ``convention='sound'`` gives what the last step of its proof yields, ``sqrt(phi0)/(e - eps)``, which is never weaker
    where the printed bound is informative (not an erratum: the printed bound is valid).
    """
    check_convention(convention)
    e = _pos(inflation, "inflation e")
    a = _nonneg(sqrt_phi0, "sqrt_phi0", "sqrt_phi0 = sqrt(phi(x0, x0)) (a finite number >= 0).")
    eps = _nonneg(eps, "eps", "eps is the precision of the noise-free run (a finite number >= 0).")
    if convention == "paper":
        return max(0.0, 1.0 - (a + float(eps)) / e)
    if e <= eps:
        raise ValueError(f"Theorem 5.8 (lemma5) needs the inflation e={e:g} > the precision eps={eps:g}.")
    return max(0.0, 1.0 - a / (e - float(eps)))


def lemma5_min_inflation(sqrt_phi0: float, eps: float, p: float, convention: str = "sound") -> float:
    """Smallest ``e`` with :func:`lemma5_bound` ``>= p``: ``eps + a/(1-p)`` (sound), ``(a + eps)/(1-p)`` (paper).

    Parameters
    ----------
    sqrt_phi0, eps : float
        As :func:`lemma5_bound`.
    p : float
        Wanted probability, in ``(0, 1)``.
    convention : {"sound", "paper"}

    Returns
    -------
    float

    Raises
    ------
    InputError
        If ``sqrt_phi0`` or ``eps`` is negative or not finite, ``p`` is not strictly between 0 and 1 or ``convention``
        is unknown.
    NumericalRangeError
        If the radius overflows in floating point (``p`` too close to 1).

    References
    ----------
    Theorem 5.8 (``lemma5``), Equation (5.20) (``simultaneous``) solved for the radius (see :func:`lemma5_bound` for the
    two conventions).
    """
    check_convention(convention)
    p = _prob(p)
    a = _nonneg(sqrt_phi0, "sqrt_phi0", "sqrt_phi0 = sqrt(phi(x0, x0)) (a finite number >= 0).")
    eps = _nonneg(eps, "eps", "eps is the precision of the noise-free run (a finite number >= 0).")
    r = (eps + a / (1 - p)) if convention == "sound" else (a + eps) / (1 - p)
    return _finite_inflation(r, "sqrt_phi0, eps and p")


def bisect_monotone(pred: Callable[[float], bool], lo: float, hi: float, tol: float = 1e-12, it: int = 200) -> float:
    """Smallest ``x`` in ``[lo, hi]`` with ``pred(x)`` true, for a predicate monotone in ``x``.

    Parameters
    ----------
    pred : callable
        ``float -> bool``, false below and true above the answer.
    lo, hi : float
        The bracket (``pred(hi)`` must hold).
    tol : float
        Relative tolerance.
    it : int
        Most bisection steps.

    Returns
    -------
    float
        The upper end of the final bracket (where ``pred`` holds).

    Raises
    ------
    InputError
        If ``pred`` is not callable, ``lo`` or ``hi`` is not a finite number, ``hi < lo``, ``tol`` is not a finite
        number ``> 0`` or ``it`` is not an integer in ``[1, 10^6]``.
    ValueError
        If ``pred(hi)`` is false (the bracket holds no answer).

    References
    ----------
    Not from the paper: plain bisection, a numerical helper of the toolkit (it solves Equation (5.19)
    (``bisim_cond200``) in the sound convention when ``gamma_mu > 0``).
    """
    if not callable(pred):
        raise coerce.InputError(f"pred must be a callable float -> bool, got {type(pred).__name__}.")
    lo = coerce.real("lo", lo, hint="lo is the lower end of the bracket.")
    hi = coerce.real("hi", hi, hint="hi is the upper end of the bracket.")
    if hi < lo:
        raise coerce.InputError(f"the bracket must have lo <= hi, got lo={lo:g}, hi={hi:g}.")
    tol = coerce.real("tol", tol, positive=True, hint="tol is the relative tolerance, e.g. 1e-12.")
    it = coerce.integer("it", it, low=1, high=10**6, hint="it is the most bisection steps, e.g. 200.")
    if not pred(hi):
        raise ValueError(f"the predicate is false at the upper end hi={hi:g}; widen the bracket (a larger hi).")
    for _ in range(it):
        mid = 0.5 * (lo + hi)
        if pred(mid):
            hi = mid
        else:
            lo = mid
        if hi - lo <= tol * max(1.0, abs(hi)):
            break
    return hi
