"""Theorem 5.12 (``lemma2``), pointwise in time: ``P{||xi(k tau) - X(k)|| >= e} <= (eps / e)^q`` (Markov on the
q-th moment, :func:`markov_bound`), and its inverse query.

Every function takes plain numbers; re-exported from :mod:`stochabs_nb.guarantees.lemmas` and
:mod:`stochabs_nb.guarantees`.
"""

from __future__ import annotations

from stochabs_nb.guarantees._args import (
    _convention as check_convention,
    _finite_inflation,
    _nonneg,
    _pos,
    _prob,
    _q,
)

__all__ = [
    "markov_bound",
    "lemma2_probability",
    "lemma2_min_inflation",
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


def _certified_eps(eps) -> float:
    """The certified precision ``eps`` of Theorem 5.12 (lemma2), a finite number ``>= 0`` (InputError otherwise)."""
    return _nonneg(eps, "eps", "eps is the certified precision (a finite number >= 0).")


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
    eps = _certified_eps(eps)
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
    eps = _certified_eps(eps)
    p = _prob(p)
    q = _lemma2_q(q, convention)
    return _finite_inflation(eps / (1.0 - p) ** (1.0 / q), "eps, p")
