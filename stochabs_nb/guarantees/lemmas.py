"""The probability bounds of Theorem 5.12 (`lemma2`), Theorem 5.8 (`lemma5`) and Theorem 5.10 (`lemma6`), their inverse
queries, and the precisions of the noise-free Corollaries they are used with, gathered from the modules that define
them (every name imports from here as before):

* :mod:`~stochabs_nb.guarantees.pointwise` -- Theorem 5.12 (``lemma2``), pointwise in time:
  ``P{||xi(k tau) - X(k)|| >= e} <= (eps / e)^q`` (Markov on the q-th moment, :func:`markov_bound`);
* :mod:`~stochabs_nb.guarantees.finite_horizon` -- Theorem 5.10 (``lemma6``), finite horizon, Equation (5.21)
  (``simultaneous1``) / Equation (5.22) (``simultaneous2``) (Kushner's finite-time supermartingale inequality), with
  ``alpha`` of :func:`lemma6_alpha`;
* :mod:`~stochabs_nb.guarantees.infinite_horizon` -- Theorem 5.8 (``lemma5``), infinite horizon, Equation (5.20)
  (``simultaneous``), from a quadratic stochastic bisimulation function found by an SDP
  (:func:`lemma5_bisimulation_function`, ``U = {0}``);
* :mod:`~stochabs_nb.guarantees.precisions` -- the precisions of Equation (5.19) (``bisim_cond200``) and Equation
  (5.12) (``bisim_cond10``) / Equation (5.13) (``bisim_cond0``), and :func:`bisect_monotone`.

Every function takes plain numbers (the adapter over certificate and design objects is
:func:`stochabs_nb.guarantees.statements.lemma6_from_objects`).
"""

from __future__ import annotations

from stochabs_nb.guarantees import finite_horizon as _finite_horizon
from stochabs_nb.guarantees import infinite_horizon as _infinite_horizon
from stochabs_nb.guarantees import pointwise as _pointwise
from stochabs_nb.guarantees._args import MAX_REGION_VERTICES  # noqa: F401 - importable from here as before the split
from stochabs_nb.guarantees._args import _convention as check_convention  # noqa: F401 - as before the split
from stochabs_nb.guarantees.finite_horizon import (  # noqa: F401 - re-exported: __all__ lists them by module
    AlphaResult,
    Lemma6Bound,
    hessian_trace_sup,
    lemma6_alpha,
    lemma6_bound,
    lemma6_min_inflation,
    lemma6_probability_for_inflation,
)
from stochabs_nb.guarantees.infinite_horizon import (  # noqa: F401 - re-exported: __all__ lists them by module
    BisimulationFunction,
    lemma5_bisimulation_function,
    lemma5_bound,
    lemma5_min_inflation,
)
from stochabs_nb.guarantees.pointwise import lemma2_min_inflation, lemma2_probability, markov_bound  # noqa: F401
from stochabs_nb.guarantees.precisions import bisect_monotone, precision_bisim_cond0, precision_bisim_cond200

__all__ = [  # the names of the modules that define them, in this order (one list each: the module's)
    *_pointwise.__all__,
    *_finite_horizon.__all__,
    "precision_bisim_cond200",
    "precision_bisim_cond0",
    *_infinite_horizon.__all__,
    "bisect_monotone",
]
