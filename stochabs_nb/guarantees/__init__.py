"""Probabilistic guarantees of refined controllers, the inflated formulas, and their Monte Carlo check.

What a controller synthesised on ``S_q(Sigma)`` guarantees on the stochastic system:

* Theorem 5.12 (`lemma2`) -- pointwise in time: ``P{||xi(k tau) - X(k)|| >= e} <= (eps / e)^q`` (Markov on the
  q-th moment; the paper's first-moment form ``eps / e`` in the paper convention), so a run that visits
  ``W`` gives ``<>W^e`` with probability ``>= 1 - (eps/e)^q``;
* Theorem 5.10 (`lemma6`) -- finite horizon ``{0, tau, ..., N tau}``, Equation (5.21) (`simultaneous1`) / Equation
  (5.22) (`simultaneous2`)
  (Kushner's finite-time supermartingale inequality);
* Theorem 5.8 (`lemma5`) -- infinite horizon, Equation (5.20) (`simultaneous`), from a stochastic bisimulation function
  (here quadratic, found by an SDP, ``U = {0}``);
* the inflated formula ``phi^r`` (atoms under an even number of negations inflated by ``r``, those under an
  odd number eroded by ``r``; docs/sound_guarantees.md) and inverse queries;
* the conditional wording of guarantees whose constants hold only on ``D`` or are suprema over a region, with
  Monte Carlo estimates of the exit probability next to them;
* Monte Carlo estimates with Clopper--Pearson intervals of the same events on simulated closed loops.

Modules: :mod:`.pointwise` (Theorem 5.12 (`lemma2`)), :mod:`.finite_horizon` (Theorem 5.10 (`lemma6`) and its
``alpha``), :mod:`.infinite_horizon` (Theorem 5.8 (`lemma5`) and its SDP), :mod:`.precisions` (the noise-free
precisions of Equation (5.19) (`bisim_cond200`) and Equations (5.12)/(5.13)), each with its inverse queries, all
gathered in :mod:`.lemmas`; :mod:`.formulas` (the inflated formula, LTL on finite traces), :mod:`.statements`
(scope, conditional wording, sentences, Theorem 5.10 (`lemma6`) from certificate and design objects),
:mod:`.check` (Monte Carlo).  The case studies' rows and checks (``case_rows``, ``case_check``, ...) are in
:mod:`stochabs_nb.studies.guarantees_table` and still resolve here.  Layer: guarantees (above simulation and
synthesis; knows no case by name).

Every function takes plain numbers; adapters take (system, cert, design) objects.  Two conventions:
``"sound"`` (default; what the proofs support, errata E1–E8 and the corrections noted in each
docstring) and ``"paper"`` (the formulas and constants as printed).
"""

from __future__ import annotations

from stochabs_nb.core.conventions import check_convention
from stochabs_nb.guarantees.check import (
    MCEstimate,
    clopper_pearson,
    empirical_check,
    empirical_formula,
    empirical_lemma2,
    empirical_min_inflation,
    empirical_tube,
    exit_estimate,
    mc_estimate,
)
from stochabs_nb.guarantees.formulas import (
    InflatedFormula,
    atom_polarity,
    eval_ltlf,
    formula_satisfied,
    formula_tree,
    inflate_formula,
    negation_normal_form,
    parse_ltl,
)
from stochabs_nb.guarantees.lemmas import (
    AlphaResult,
    BisimulationFunction,
    Lemma6Bound,
    bisect_monotone,
    hessian_trace_sup,
    lemma2_min_inflation,
    lemma2_probability,
    lemma5_bisimulation_function,
    lemma5_bound,
    lemma5_min_inflation,
    lemma6_alpha,
    lemma6_bound,
    lemma6_min_inflation,
    lemma6_probability_for_inflation,
    markov_bound,
    precision_bisim_cond0,
    precision_bisim_cond200,
)
from stochabs_nb.guarantees.statements import (
    conditional_note,
    enclosure_scope,
    guarantee_statement,
    lemma6_from_objects,
)
from stochabs_nb.sets.eroded import ErodedSet

__all__ = [
    "check_convention",
    "lemma2_probability",
    "lemma2_min_inflation",
    "markov_bound",
    "hessian_trace_sup",
    "lemma6_alpha",
    "AlphaResult",
    "lemma6_bound",
    "Lemma6Bound",
    "lemma6_probability_for_inflation",
    "lemma6_min_inflation",
    "precision_bisim_cond200",
    "precision_bisim_cond0",
    "BisimulationFunction",
    "lemma5_bisimulation_function",
    "lemma5_bound",
    "lemma5_min_inflation",
    "inflate_formula",
    "guarantee_statement",
    "bisect_monotone",
    "MCEstimate",
    "clopper_pearson",
    "mc_estimate",
    "parse_ltl",
    "eval_ltlf",
    "formula_satisfied",
    "empirical_tube",
    "empirical_min_inflation",
    "empirical_formula",
    "empirical_check",
    "empirical_lemma2",
    "case_empirical_check",
    "CaseCheck",
    "case_check",
    "ErodedSet",
    "InflatedFormula",
    "negation_normal_form",
    "formula_tree",
    "atom_polarity",
    "enclosure_scope",
    "conditional_note",
    "exit_estimate",
    "lemma6_from_objects",
    "case_rows",
]

#: names that moved to :mod:`stochabs_nb.studies.guarantees_table` (they know the case studies by name); still
#: reachable here through :func:`__getattr__`, a documented exception to the layers (studies is above guarantees)
_CASE_NAMES = ("case_rows", "case_empirical_check", "CaseCheck", "case_check")


def __getattr__(name: str):
    """Compatibility: ``stochabs_nb.guarantees.case_rows`` etc. resolve to :mod:`stochabs_nb.studies.guarantees_table`.

    Parameters
    ----------
    name : str
        The attribute asked for.

    Returns
    -------
    object
        The name from :mod:`stochabs_nb.studies.guarantees_table`.

    Raises
    ------
    AttributeError
        For any other name.
    """
    if name in _CASE_NAMES:
        from stochabs_nb.studies import guarantees_table  # compat hook: studies is above guarantees

        return getattr(guarantees_table, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
