"""The precision ``eps`` of the noise-free abstraction that Theorem 5.8 (``lemma5``) and Theorem 5.10 (``lemma6``)
use: Equation (5.19) (``bisim_cond200``) (Corollary 5.4 (``theorem10``)) and Equation (5.12) (``bisim_cond10``) /
Equation (5.13) (``bisim_cond0``) (Corollary 5.2 (``theorem1``)), with the bisection they share.

Re-exported from :mod:`stochabs_nb.guarantees.lemmas` and :mod:`stochabs_nb.guarantees`.
"""

from __future__ import annotations

import math
from typing import Callable

from stochabs_nb.core import coerce
from stochabs_nb.guarantees._args import (
    _convention as check_convention,
    _finite_inflation,
    _nonneg,
    _pos,
    _q,
)

__all__ = [
    "precision_bisim_cond200",
    "precision_bisim_cond0",
    "bisect_monotone",
]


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
    5.10 (``lemma6``) require. ``convention='paper'`` uses the q-th-moment ``beta`` as the delta-ISS ``beta`` of the
    corollary (the pendulum's published 0.005); ``convention='sound'`` takes the delta-ISS ``beta`` implied by the
    q-th-moment one, its q-th root (for the noise-free system the q-th moment is ``||.||^q``): Equation (5.14)
    (``bisim_cond2``) with ``h = 0``.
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
