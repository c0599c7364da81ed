"""Controller synthesis on the symbolic model ``S_q(Sigma)`` for LTL specifications.

The paper's case studies (its Section 6, for Equations (6.1) (``example``) and (6.2) (``DCmotor``)) synthesise
controllers for ``<>[]W1 & <>(W1 & <>W2)`` (pendulum) and ``<>[]W & []Z`` (DC motor) with Pessoa's fixpoint
algorithms ("standard algorithms from game theory"), and the method serves any LTL formula.
This module does that for any LTL formula in Spot's syntax:

1. Spot translates the formula into a deterministic, complete, state-based parity automaton
   (min-even parity: the run is accepting iff the smallest priority seen infinitely often is
   even).  The automaton becomes arrays: ``aut_delta[q, letter]`` (``-1`` = rejecting sink)
   and a priority per state.
2. The product with ``S_q`` is never built as objects.  Numba kernels
   (:mod:`stochabs_nb._kernels.games`) walk (automaton state, abstract state) pairs and
   compute attractors in time linear in the product transitions (reverse CSR, counters).
3. Zielonka's algorithm (recursive over the priorities; each level a loop of attractors)
   solves the parity game.  Safety (``[]Z``: only the sink matters), reachability and Büchi
   (two priorities), co-Büchi (``<>[]W``) are its special cases and cost one to a few
   attractors per iteration.  Two semantics: ``"deterministic"`` (the model's
   ``successors="nearest"``: the controller picks the input and the successor is the nearest
   grid point, no adversary) and ``"game"`` (``successors="all"``: the controller must win for
   every related successor).  The out-of-domain sink ``-1`` loses.
4. :class:`Controller` holds the winning region and a memoryful strategy (a positional
   strategy on the product: abstract state and automaton state → input index), whose
   reachability parts decrease the attractor rank.
5. Refinement (the paper's Proposition: ``S'_cont = S_cont || S_q`` used as a controller for
   ``S_tau(Sigma)``): :func:`refine_abstract_run` (mode a, the paper's "unique input signal":
   the controller runs ``S_q`` from the nearest grid point of ``x0``) and
   :func:`refine_feedback_tables` (mode b, quantise the concrete state to the nearest grid
   point at every sampling time; arrays for :func:`stochabs_nb._kernels.games.feedback_step`).

Conventions (docs/architecture.md): after observing the abstract state ``x`` the automaton moves
``q <- aut_delta[q, letter(x)]``; a run starts with ``q0 = aut_delta[aut_init, letter(x0)]``;
``strategy[q, x]`` and ``winning[q, x]`` refer to the pair after that update.  Pairs
``(q, x)`` that cannot occur after an update (``q`` not in ``aut_delta[:, letter(x)]``) are
not solved: ``winning`` is False and ``strategy`` is -1 there, ``losing_cause`` is -1.

The package's modules: :mod:`~stochabs_nb.synthesis.spec` (shortcut constructors, Spot parsing and
translation), :mod:`~stochabs_nb.synthesis.labels` (the letter of every grid state),
:mod:`~stochabs_nb.synthesis.games` (the product game and Zielonka's
algorithm, memory estimate), :mod:`~stochabs_nb.synthesis.controller` (:class:`Controller`, its
queries, abstract run and persistence; the file checks in the private ``_controller_file``),
:mod:`~stochabs_nb.synthesis.refinement` (the two refinements and the one :class:`FeedbackTables` type; re-exported
by ``controller``), :mod:`~stochabs_nb.synthesis.solver` (:func:`synthesize`),
:mod:`~stochabs_nb.synthesis.explain` (:func:`x0_explanation`: why an initial state is not winning) and
:mod:`~stochabs_nb.synthesis.distributed` (:func:`~stochabs_nb.synthesis.distributed.synthesize_distributed`).
"""

from stochabs_nb.synthesis.controller import Controller
from stochabs_nb.synthesis.explain import x0_explanation
from stochabs_nb.synthesis.refinement import (
    AbstractRunRefinement,
    FeedbackTables,
    feedback_step,
    refine_abstract_run,
    refine_feedback_tables,
)
from stochabs_nb.synthesis.games import _available_memory, _norm_semantics, estimate_memory, normalize_semantics
from stochabs_nb.synthesis.solver import synthesize, warm_up
from stochabs_nb.synthesis.labels import label_letters, occurring_letters
from stochabs_nb.synthesis.spec import (
    Automaton,
    SpecError,
    _parse,
    parse,
    reach,
    reach_and_stay,
    reach_avoid,
    reach_stay_while,
    safety,
    sequence,
    translate,
)

__all__ = [
    "synthesize",
    "Controller",
    "SpecError",
    "safety",
    "reach",
    "reach_avoid",
    "reach_and_stay",
    "reach_stay_while",
    "sequence",
    "refine_abstract_run",
    "refine_feedback_tables",
    "AbstractRunRefinement",
    "FeedbackTables",
    "feedback_step",
    "translate",
    "Automaton",
    "case_report",
    "format_case_report",
    "warm_up",
    "estimate_memory",
    "parse",
    "label_letters",
    "occurring_letters",
    "normalize_semantics",
    "x0_explanation",
]

# private names other modules import today (kept working)
_COMPAT = (_available_memory, _norm_semantics, _parse)


def __getattr__(name):
    """Compatibility: ``case_report`` / ``format_case_report`` moved to :mod:`stochabs_nb.studies.report`.

    Parameters
    ----------
    name : str
        The attribute asked for.

    Returns
    -------
    object
        The function of :mod:`stochabs_nb.studies.report` of that name.
    """
    if name in ("case_report", "format_case_report"):
        # the one upward import of the package, a documented compat exception of the layers contract
        # (studies imports synthesis, so this import cannot be at the top)
        from stochabs_nb.studies import report

        return getattr(report, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
