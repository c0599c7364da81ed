"""The exceptions that the Raises sections of stochabs_nb.guarantees and stochabs_nb.pipeline document (issue 15,
item 6): each entry point refuses what its docstring says, with the exception type and a message naming the cause.
The hostile-input tests (tests/test_hostile_guarantees.py) cover the InputError of every argument; these cover the
refusals that are not about one argument's type or range (ValueError, NumericalRangeError) and the checks added with
the docstrings."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import stochabs_nb.guarantees as G
from stochabs_nb import Box, LinearSystem, pipeline
from stochabs_nb.core.coerce import InputError, NumericalRangeError

BOX = Box([0.0], [1.0])


def _plain_value_error(excinfo):
    """A ValueError that is not an InputError: the refusal is about the combination, not one argument's type."""
    return type(excinfo.value) is ValueError


# ----------------------------------------------------------------------------- lemmas
def test_lemma2_refuses_an_inflation_below_the_precision():
    with pytest.raises(ValueError, match=r"inflation e=0.05 >= the precision eps=0.1") as ex:
        G.lemma2_probability(0.1, 0.05)
    assert _plain_value_error(ex)
    assert G.lemma2_probability(0.1, 0.1) == 0.0  # e = eps is allowed: eps_hat = 1


def test_lemma2_and_lemma5_min_inflation_overflow_is_a_numerical_range_error():
    with pytest.raises(NumericalRangeError, match="overflow"):
        G.lemma2_min_inflation(1e300, 1 - 1e-16)
    with pytest.raises(NumericalRangeError, match="overflow"):
        G.lemma5_min_inflation(1e300, 1e300, 1 - 1e-16)


def test_lemma5_bound_sound_needs_inflation_above_precision():
    with pytest.raises(ValueError, match=r"lemma5\) needs the inflation e=0.5 > the precision eps=0.5") as ex:
        G.lemma5_bound(0.1, 0.5, 0.5)
    assert _plain_value_error(ex)
    assert G.lemma5_bound(0.1, 0.5, 0.5, convention="paper") == 0.0  # Equation (5.20) as printed: vacuous here


def test_lemma6_refusals():
    with pytest.raises(ValueError, match=r"inflation r=0.1 must exceed the precision eps=0.2") as ex:
        G.lemma6_probability_for_inflation(0.1, 0.2, 0.01, 1.0, 0.5, 2, 10, 0.1)
    assert _plain_value_error(ex)
    with pytest.raises(NumericalRangeError, match=r"alpha_lo\(e\^q\) = 0"):
        G.lemma6_bound(0.01, 1.0, 1e-300, 2, 1e-300, 10, 0.1)
    with pytest.raises(NumericalRangeError, match="overflow"):
        G.lemma6_min_inflation(0.5, 0.0, 1e300, 1e-300, 1e-300, 1, 10, 1.0)


def test_precision_bisim_cond200_without_contraction():
    # beta_coef e^{-kappa tau} = 3 e^{-0.01} > 1: no precision in either convention
    with pytest.raises(ValueError, match=r"no precision satisfies Equation \(5.19\)") as ex:
        G.precision_bisim_cond200(0.1, 3.0, 1.0, 0.01, 2)
    assert _plain_value_error(ex)
    with pytest.raises(ValueError, match=r"Equation \(5.19\) \(bisim_cond200\) has no solution"):
        G.precision_bisim_cond200(0.1, 3.0, 1.0, 0.01, 2, convention="paper")


def test_precision_bisim_cond0_overflow():
    with pytest.raises(NumericalRangeError, match="overflow"):
        G.precision_bisim_cond0(1e300, 1e300, 1.0, 1.0, 1.0, 1.0)


def test_hessian_trace_sup_and_alpha_refusals():
    with pytest.raises(ValueError, match="positive semidefinite") as ex:
        G.hessian_trace_sup(np.eye(1)[None], [[-1.0]], BOX)
    assert _plain_value_error(ex)
    n = 19  # 2^19 vertices > MAX_REGION_VERTICES = 2^18: refused before enumerating
    with pytest.raises(InputError, match="vertices"):
        G.hessian_trace_sup(np.eye(n)[None], np.eye(n), Box(np.zeros(n), np.ones(n)))
    assert G.hessian_trace_sup(np.eye(n)[None], np.eye(n), Box(np.zeros(n), np.ones(n)), method="eigen") > 0
    with pytest.raises(ValueError, match="q must be 1 or 2"):
        G.lemma6_alpha(np.eye(1)[None], [[1.0]], BOX, 3)


def test_lemma5_bisimulation_function_needs_a_linear_system():
    with pytest.raises(ValueError, match="needs a LinearSystem"):
        G.lemma5_bisimulation_function(SimpleNamespace(is_linear=False))


def test_bisect_monotone_refusals():
    with pytest.raises(ValueError, match="false at the upper end") as ex:
        G.bisect_monotone(lambda x: False, 0.0, 1.0)
    assert _plain_value_error(ex)
    with pytest.raises(InputError, match="pred must be a callable"):
        G.bisect_monotone(3, 0.0, 1.0)
    with pytest.raises(InputError, match="lo <= hi"):
        G.bisect_monotone(lambda x: True, 1.0, 0.0)
    assert G.bisect_monotone(lambda x: x >= 0.25, 0.0, 1.0) == pytest.approx(0.25, abs=1e-9)


# ----------------------------------------------------------------------------- Monte Carlo
def test_clopper_pearson_and_mc_estimate_refusals():
    with pytest.raises(ValueError, match=r"0 <= k <= n and n > 0, got k=5, n=3") as ex:
        G.clopper_pearson(5, 3)
    assert _plain_value_error(ex)
    with pytest.raises(ValueError, match="n > 0"):
        G.clopper_pearson(0, 0)
    with pytest.raises(InputError, match="confidence"):
        G.clopper_pearson(1, 3, confidence=1.0)
    with pytest.raises(InputError, match="successes is empty"):
        G.mc_estimate([])


def test_empirical_checks_refuse_before_simulating():
    with pytest.raises(InputError, match="bound"):
        G.empirical_check(None, "F a", {"a": BOX}, 0.1, 1.5)
    with pytest.raises(InputError, match="theorem must be a string"):
        G.empirical_check(None, "F a", {"a": BOX}, 0.1, 0.5, theorem=6)
    with pytest.raises(ValueError, match="refinement='abstract-run'"):
        G.empirical_lemma2(SimpleNamespace(abstract_run=None), BOX, 0.1)


# ----------------------------------------------------------------------------- formulas
def test_formula_refusals():
    with pytest.raises(ValueError, match="malformed formula"):
        G.parse_ltl("F (a")
    with pytest.raises(ValueError, match="cannot parse the formula"):
        G.parse_ltl("a $ b")
    with pytest.raises(InputError, match="spec must be an LTL formula"):
        G.parse_ltl(3)
    with pytest.raises(ValueError, match="unknown operator 'foo'"):
        G.negation_normal_form(("foo", ("ap", "a")))
    with pytest.raises(InputError, match="tree must be a formula tree"):
        G.atom_polarity("F a")
    with pytest.raises(ValueError, match="'b', which has no label region"):
        G.eval_ltlf(("ap", "b"), {"a": np.ones((1, 2), bool)})
    with pytest.raises(InputError, match="operands"):
        G.eval_ltlf(("F",), {"a": np.ones((1, 2), bool)})
    with pytest.raises(InputError, match="atoms is empty"):
        G.eval_ltlf(("const", True), {})
    assert G.eval_ltlf(("const", True), {"a": [[True, False]]}).tolist() == [[True, True]]  # a list, not only arrays


def test_malformed_trees_are_input_errors_not_index_errors():
    with pytest.raises(InputError, match="0 operands, operator 'F' takes 1"):
        G.negation_normal_form(("F",))
    with pytest.raises(InputError, match="operand that is not a formula tree"):
        G.atom_polarity(("&", ("ap", "a"), "b"))
    tree = G.parse_ltl("!(a U (b -> X c))")
    assert G.negation_normal_form(tree) == ("R", ("!", ("ap", "a")), ("&", ("ap", "b"), ("WX", ("!", ("ap", "c")))))


def test_formula_tree_label_names():
    with pytest.raises(InputError, match="label_names must be an iterable"):
        G.formula_tree("F a", 3)
    with pytest.raises(InputError, match="label_names must be an iterable"):
        G.formula_tree("F a", "a")
    assert G.formula_tree("F a", (k for k in ["a"])) == ("F", ("ap", "a"))  # a generator is read once


def test_inflate_formula_refusals():
    with pytest.raises(ValueError, match=r"propositions \['b'\], which have no label region"):
        G.inflate_formula("F b", {"a": BOX}, 0.1)
    with pytest.raises(InputError, match="labels must be a mapping"):
        G.inflate_formula("F a", [BOX], 0.1)
    with pytest.raises(InputError, match="r must be nonnegative"):
        G.inflate_formula("F a", {"a": BOX}, -0.1)
    with pytest.raises(InputError, match="traces must"):
        G.formula_satisfied("F a", {"a": BOX}, np.zeros((2, 0, 1)))


# ----------------------------------------------------------------------------- statements
def test_statement_refusals():
    with pytest.raises(ValueError, match="need the horizon N and tau") as ex:
        G.guarantee_statement("phi", 0.1, 0.5, "lemma6")
    assert _plain_value_error(ex)
    with pytest.raises(InputError, match="theorem"):
        G.guarantee_statement("phi", 0.1, 0.5, "lemma7")
    with pytest.raises(InputError, match="region_name must be a string"):
        G.conditional_note(region_name=3)
    with pytest.raises(InputError, match="sup_region"):
        G.conditional_note(sup_region="yes")


@pytest.fixture(scope="module")
def objects():
    from stochabs_nb.analysis.certificates import certify
    from stochabs_nb.analysis.design import design

    s = LinearSystem([[-1.0]], [[1.0]], [np.array([[0.3]])], U=Box([-1.0], [1.0]), D=Box([-1.0], [1.0]))
    cert = certify(s, 2, finite_inputs=True)
    return s, cert, design(s, cert, 1.0, 1.0, mu=0.5, theorem="beta")


def test_lemma6_from_objects_inflation_below_the_precision(objects):
    s, cert, d = objects
    prec = G.lemma6_from_objects(s, cert, d, 2.0, 10)["precision"]
    assert prec > 1e-3
    with pytest.raises(ValueError, match="must exceed the precision"):
        G.lemma6_from_objects(s, cert, d, 1e-3, 10)
    with pytest.raises(InputError, match="convention"):
        G.lemma6_from_objects(s, cert, d, 2.0, 10, convention="exact")


# ----------------------------------------------------------------------------- pipeline
def test_pipeline_refusals(objects):
    s, _, d = objects
    with pytest.raises(InputError, match="digits"):
        pipeline.format_number(1.0, digits=0)
    with pytest.raises(InputError, match="digits"):
        pipeline.format_number(1.0, digits="4")
    assert pipeline.format_number(3.14159, 2) == "3.1"
    with pytest.raises(InputError, match="convention"):
        pipeline.inflated_guarantees(s, None, d, 1.0, 3, convention="exact")
    with pytest.raises(ValueError, match="Unknown case 'no-such-case'"):
        pipeline.resolve_case("no-such-case")
    with pytest.raises(InputError, match="resolve must be a function"):
        pipeline.register_case_resolver(3)
    with pytest.raises(InputError, match="tau: Problem needs a sampling time"):
        pipeline.Problem(s)
    with pytest.raises(InputError, match=r"target must be a probability in \(0, 1\)"):
        pipeline.Problem(s, tau=1.0, target=1.0)
    with pytest.raises(InputError, match="successors"):
        pipeline.Problem(s, tau=1.0, successors="some")


def test_exit_estimate_refuses_a_non_simulation_and_fingerprint_a_cycle():
    from stochabs_nb.guarantees.check import exit_estimate
    from stochabs_nb.pipeline import fingerprint
    from stochabs_nb.sets import Box

    with pytest.raises(InputError, match="sim must be a Simulation"):
        exit_estimate(object(), Box([0.0], [1.0]))
    cyclic = []
    cyclic.append(cyclic)
    with pytest.raises(InputError, match="holds itself"):
        fingerprint(cyclic)
    cyclic_map = {"a": [1, 2]}
    cyclic_map["a"].append(cyclic_map)
    with pytest.raises(InputError, match="holds itself"):
        fingerprint(cyclic_map)
    deep = []
    for _ in range(200):
        deep = [deep]
    with pytest.raises(InputError, match="nested more than"):
        fingerprint(deep)
    shared = [1.0, 2.0]  # the same list twice is not a cycle
    assert fingerprint([shared, shared]) == fingerprint([[1.0, 2.0], [1.0, 2.0]])
