"""Hostile inputs to guarantees/ (issue 11, class 4): the lemma bounds, the inflated formula, the statements and the
Monte Carlo estimates.

Every public function either returns a sane result (a probability in [0, 1], a finite radius, ...) or raises a
ValueError naming the parameter: None, strings, complex numbers, arrays where a number belongs, NaN/inf and
extreme floats never give a TypeError, an OverflowError or a NaN probability.
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

sys.path.insert(0, os.path.dirname(__file__))
from hostile import EXTREME_FLOATS, JUNK_SCALARS, assert_clean, junk_arrays, junk_scalars, time_limit

import stochabs_nb.guarantees as G
from stochabs_nb import Box, LinearSystem
from stochabs_nb.analysis.certificates import certify
from stochabs_nb.analysis.design import design
from stochabs_nb.core.coerce import InputError, NumericalRangeError
from stochabs_nb.guarantees import _args

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True, database=None)
SMALL = settings(max_examples=20, deadline=None, derandomize=True, database=None)
BOX = Box([0.0], [1.0])
ANY = st.one_of(junk_scalars(), st.sampled_from(EXTREME_FLOATS))


def _prob_ok(x):
    return isinstance(x, float) and 0.0 <= x <= 1.0


def _radius_ok(x):
    return isinstance(x, float) and math.isfinite(x) and x >= 0


#: (function, positional arguments, index of the argument under test, its name, check of a result)
SCALAR_CASES = {
    "markov_bound.moment_q": (G.markov_bound, (0.01, 2, 0.1), 0, "moment_q", _prob_ok),
    "markov_bound.q": (G.markov_bound, (0.01, 2, 0.1), 1, "q", _prob_ok),
    "markov_bound.e": (G.markov_bound, (0.01, 2, 0.1), 2, "e", _prob_ok),
    "lemma2_probability.eps": (G.lemma2_probability, (0.1, 1.0, 2), 0, "eps", _prob_ok),
    "lemma2_probability.inflation": (G.lemma2_probability, (0.1, 1.0, 2), 1, "inflation", _prob_ok),
    "lemma2_probability.q": (G.lemma2_probability, (0.1, 1.0, 2), 2, "q", _prob_ok),
    "lemma2_min_inflation.eps": (G.lemma2_min_inflation, (0.1, 0.9, 2), 0, "eps", _radius_ok),
    "lemma2_min_inflation.p": (G.lemma2_min_inflation, (0.1, 0.9, 2), 1, "p", _radius_ok),
    "lemma6_bound.alpha": (G.lemma6_bound, (0.01, 1.0, 0.5, 2, 0.1, 10, 0.1), 0, "alpha", None),
    "lemma6_bound.kappa": (G.lemma6_bound, (0.01, 1.0, 0.5, 2, 0.1, 10, 0.1), 1, "kappa", None),
    "lemma6_bound.alpha_lo_coef": (G.lemma6_bound, (0.01, 1.0, 0.5, 2, 0.1, 10, 0.1), 2, "alpha_lo", None),
    "lemma6_bound.q": (G.lemma6_bound, (0.01, 1.0, 0.5, 2, 0.1, 10, 0.1), 3, "q", None),
    "lemma6_bound.e": (G.lemma6_bound, (0.01, 1.0, 0.5, 2, 0.1, 10, 0.1), 4, "e", None),
    "lemma6_bound.N": (G.lemma6_bound, (0.01, 1.0, 0.5, 2, 0.1, 10, 0.1), 5, "N", None),
    "lemma6_bound.tau": (G.lemma6_bound, (0.01, 1.0, 0.5, 2, 0.1, 10, 0.1), 6, "tau", None),
    "lemma6_pfi.inflation": (
        G.lemma6_probability_for_inflation,
        (0.5, 0.1, 0.01, 1.0, 0.5, 2, 10, 0.1),
        0,
        "inflation",
        None,
    ),
    "lemma6_pfi.precision": (
        G.lemma6_probability_for_inflation,
        (0.5, 0.1, 0.01, 1.0, 0.5, 2, 10, 0.1),
        1,
        "precision",
        None,
    ),
    "lemma6_min_inflation.p": (G.lemma6_min_inflation, (0.9, 0.1, 0.01, 1.0, 0.5, 2, 10, 0.1), 0, "p", _radius_ok),
    "lemma6_min_inflation.precision": (
        G.lemma6_min_inflation,
        (0.9, 0.1, 0.01, 1.0, 0.5, 2, 10, 0.1),
        1,
        "precision",
        _radius_ok,
    ),
    "lemma6_min_inflation.alpha": (
        G.lemma6_min_inflation,
        (0.9, 0.1, 0.01, 1.0, 0.5, 2, 10, 0.1),
        2,
        "alpha",
        _radius_ok,
    ),
    "lemma6_min_inflation.N": (G.lemma6_min_inflation, (0.9, 0.1, 0.01, 1.0, 0.5, 2, 10, 0.1), 6, "N", _radius_ok),
    "lemma6_min_inflation.tau": (
        G.lemma6_min_inflation,
        (0.9, 0.1, 0.01, 1.0, 0.5, 2, 10, 0.1),
        7,
        "tau",
        _radius_ok,
    ),
    "bisim_cond200.eta": (G.precision_bisim_cond200, (0.01, 1.0, 1.0, 1.0, 2), 0, "eta", _radius_ok),
    "bisim_cond200.beta_coef": (G.precision_bisim_cond200, (0.01, 1.0, 1.0, 1.0, 2), 1, "beta_coef", _radius_ok),
    "bisim_cond200.kappa": (G.precision_bisim_cond200, (0.01, 1.0, 1.0, 1.0, 2), 2, "kappa", _radius_ok),
    "bisim_cond200.tau": (G.precision_bisim_cond200, (0.01, 1.0, 1.0, 1.0, 2), 3, "tau", _radius_ok),
    "bisim_cond200.gamma_mu": (G.precision_bisim_cond200, (0.01, 1.0, 1.0, 1.0, 2, 0.1), 5, "gamma_mu", _radius_ok),
    "bisim_cond0.eta": (G.precision_bisim_cond0, (0.01, 1.0, 1.0, 2.0, 1.0, 1.0), 0, "eta", _radius_ok),
    "bisim_cond0.gamma_hat": (G.precision_bisim_cond0, (0.01, 1.0, 1.0, 2.0, 1.0, 1.0), 1, "gamma_hat", _radius_ok),
    "bisim_cond0.alpha_lo": (G.precision_bisim_cond0, (0.01, 1.0, 1.0, 2.0, 1.0, 1.0), 2, "alpha_lo", _radius_ok),
    "bisim_cond0.kappa": (G.precision_bisim_cond0, (0.01, 1.0, 1.0, 2.0, 1.0, 1.0), 4, "kappa", _radius_ok),
    "bisim_cond0.tau": (G.precision_bisim_cond0, (0.01, 1.0, 1.0, 2.0, 1.0, 1.0), 5, "tau", _radius_ok),
    "bisim_cond0.rho_mu": (G.precision_bisim_cond0, (0.01, 1.0, 1.0, 2.0, 1.0, 1.0, 0.1), 6, "rho_mu", _radius_ok),
    "lemma5_bound.sqrt_phi0": (G.lemma5_bound, (0.1, 0.1, 1.0), 0, "sqrt_phi0", _prob_ok),
    "lemma5_bound.eps": (G.lemma5_bound, (0.1, 0.1, 1.0), 1, "eps", _prob_ok),
    "lemma5_bound.inflation": (G.lemma5_bound, (0.1, 0.1, 1.0), 2, "inflation", _prob_ok),
    "lemma5_min_inflation.sqrt_phi0": (G.lemma5_min_inflation, (0.1, 0.1, 0.9), 0, "sqrt_phi0", _radius_ok),
    "lemma5_min_inflation.p": (G.lemma5_min_inflation, (0.1, 0.1, 0.9), 2, "p", _radius_ok),
    "clopper_pearson.k": (G.clopper_pearson, (3, 10), 0, "k", None),
    "clopper_pearson.n": (G.clopper_pearson, (3, 10), 1, "n", None),
    "clopper_pearson.confidence": (G.clopper_pearson, (3, 10, 0.95), 2, "confidence", None),
    "guarantee_statement.r": (G.guarantee_statement, ("phi", 0.1, 0.9, "lemma6", 10, 0.1), 1, "r", None),
    "guarantee_statement.p": (G.guarantee_statement, ("phi", 0.1, 0.9, "lemma6", 10, 0.1), 2, "p", None),
    "guarantee_statement.N": (G.guarantee_statement, ("phi", 0.1, 0.9, "lemma6", 10, 0.1), 4, "N", None),
    "guarantee_statement.tau": (G.guarantee_statement, ("phi", 0.1, 0.9, "lemma6", 10, 0.1), 5, "tau", None),
    "inflate_formula.r": (G.inflate_formula, ("F a", {"a": BOX}, 0.1), 2, "r", None),
    "formula_satisfied.inflation": (
        G.formula_satisfied,
        ("F a", {"a": BOX}, np.zeros((2, 3, 1)), 0.1),
        3,
        "inflation",
        None,
    ),
    "bisect_monotone.lo": (G.bisect_monotone, (lambda x: x > 0.5, 0.0, 1.0), 1, "lo", _radius_ok),
    "bisect_monotone.hi": (G.bisect_monotone, (lambda x: x > 0.5, 0.0, 1.0), 2, "hi", None),
    "bisect_monotone.tol": (G.bisect_monotone, (lambda x: x > 0.5, 0.0, 1.0, 1e-12), 3, "tol", None),
}


def _call(case, value):
    fn, args, i, name, check = SCALAR_CASES[case]
    args = list(args)
    args[i] = value
    with time_limit(20):
        out = assert_clean(fn, *args, names=(name,))
    if check is not None and not isinstance(out, ValueError):
        assert check(out), f"{case}({value!r}) -> {out!r}"
    if isinstance(out, G.Lemma6Bound):
        assert 0.0 <= out.violation <= 1.0 and 0.0 <= out.probability <= 1.0
        assert math.isfinite(out.lam) and out.lam > 0
    return out


@pytest.mark.parametrize("case", sorted(SCALAR_CASES))
@pytest.mark.parametrize("value", JUNK_SCALARS + EXTREME_FLOATS, ids=lambda v: repr(v)[:20])
def test_every_scalar_argument_junk_and_extremes(case, value):
    """Before: float() of None/str/complex (TypeError, 'could not convert string'), complex cut to its real part,
    OverflowError/ZeroDivisionError of extreme floats.  After: a sane result or a ValueError naming the parameter."""
    _call(case, value)


@SETTINGS
@given(case=st.sampled_from(sorted(SCALAR_CASES)), value=st.one_of(ANY, st.floats(), st.integers(-(10**30), 10**30)))
def test_every_scalar_argument_property(case, value):
    _call(case, value)


def test_args_helpers_route_through_coerce():
    """Before: _pos/_prob used bare float() (complex -> TypeError, '0.5' accepted as a string).  After: coerce."""
    with pytest.raises(InputError, match="tau"):
        _args._pos("0.5", "tau")
    with pytest.raises(InputError, match="tau.*complex"):
        _args._pos(0.5 + 0j, "tau")
    with pytest.raises(InputError, match="p must lie strictly"):
        _args._prob(1.0)
    with pytest.raises(InputError, match="confidence"):
        _args._prob(None, "confidence")
    with pytest.raises(InputError, match="confidence"):
        _args._prob(np.array([0.5, 0.6]), "confidence")
    assert _args._prob(np.float32(0.5)) == 0.5 and _args._pos(np.array([2.0]), "e") == 2.0


def test_extreme_values_give_refusals_not_infinite_radii():
    """Before: an overflow gave inf (or OverflowError).  After: a NumericalRangeError naming the inputs."""
    with pytest.raises(NumericalRangeError, match="eps"):
        G.lemma2_min_inflation(1.7e308, 0.999)
    with pytest.raises(NumericalRangeError, match="sqrt_phi0"):
        G.lemma5_min_inflation(1e308, 1e308, 0.9)
    with pytest.raises(ValueError, match="e"):
        G.lemma6_bound(0.01, 1.0, 1e300, 2, 1e300, 10, 0.1)
    b = G.lemma6_bound(0.01, 1.0, 0.5, 2, 0.1, 10**300, 1e300)  # T = inf: a certain violation, still a probability
    assert b.violation == 1.0 and b.probability == 0.0
    assert G.markov_bound(1e308, 2, 5e-324) == 1.0


@SMALL
@given(value=st.one_of(st.sampled_from(JUNK_SCALARS + ["sound", "paper", "lemma6"]), junk_arrays()))
def test_option_arguments(value):
    for fn, kw, name in (
        (G.markov_bound, dict(moment_q=0.01, q=2, e=0.1), "convention"),
        (G.lemma2_probability, dict(eps=0.1, inflation=1.0), "convention"),
        (G.lemma5_bound, dict(sqrt_phi0=0.1, eps=0.1, inflation=1.0), "convention"),
        (G.guarantee_statement, dict(spec="phi", r=0.1, p=0.9, N=10, tau=0.1), "theorem"),
        (G.guarantee_statement, dict(spec="phi", r=0.1, p=0.9, N=10, tau=0.1), "convention"),
        (G.lemma6_alpha, dict(sigmas=[[[0.1]]], P=[[1.0]], region=BOX, q=2), "V_scale"),
        (G.lemma6_alpha, dict(sigmas=[[[0.1]]], P=[[1.0]], region=BOX, q=2), "method"),
        (G.hessian_trace_sup, dict(sigmas=[[[0.1]]], H=[[1.0]], region=BOX), "method"),
    ):
        out = assert_clean(fn, names=(name,), **{**kw, name: value})
        if isinstance(out, float):
            assert math.isfinite(out)


@SETTINGS
@given(value=junk_arrays())
def test_matrix_arguments(value):
    for kw, name in ((dict(sigmas=[[[0.1]]], H=value), "H"), (dict(sigmas=value, H=[[1.0]]), "sigmas")):
        out = assert_clean(G.hessian_trace_sup, region=BOX, names=(name,), **kw)
        if not isinstance(out, ValueError):
            assert math.isfinite(out) and out >= 0
    out = assert_clean(G.lemma6_alpha, [[[0.1]]], value, BOX, 2, names=("P", "H"))
    if not isinstance(out, ValueError):
        assert out.value >= 0 and math.isfinite(out.value)


def test_hessian_trace_sup_counts_vertices_before_enumerating():
    n = 24
    region = Box(-np.ones(n), np.ones(n))
    with time_limit(10):
        with pytest.raises(InputError, match="vertices.*eigen"):
            G.hessian_trace_sup(0.1 * np.eye(n)[None], np.eye(n), region)
        assert G.hessian_trace_sup(0.1 * np.eye(n)[None], np.eye(n), region, method="eigen") > 0


@SETTINGS
@given(value=st.one_of(junk_arrays(), st.sampled_from([[True, False], [0, 1, 1], [0.5], [2], []])))
def test_mc_estimate_outcomes(value):
    """Before: np.asarray(x, dtype=bool) took strings and floats as outcomes.  After: booleans (or 0/1) only."""
    out = assert_clean(G.mc_estimate, value, names=("successes", "n"))
    if not isinstance(out, ValueError):
        assert 0.0 <= out.lo <= out.p_hat <= out.hi <= 1.0


@SMALL
@given(value=st.one_of(junk_arrays(), st.sampled_from([None, 3, "F a", ("ap",), ()])))
def test_formula_functions(value):
    labels = {"a": BOX}
    assert_clean(G.parse_ltl, value, names=("spec", "formula"))
    assert_clean(G.inflate_formula, value, labels, 0.1, names=("spec", "formula"))
    assert_clean(G.inflate_formula, "F a", value, 0.1, names=("labels", "a", "set", "region"))
    assert_clean(G.eval_ltlf, value, {"a": np.ones((1, 2), bool)}, names=("tree", "operator", "proposition"))
    out = assert_clean(G.formula_satisfied, "F a", labels, value, names=("traces",))
    if not isinstance(out, ValueError):
        assert out.dtype == bool


class _FakeSim:
    """The attributes of a Simulation the Monte Carlo checks read (3 paths, 4 samples, 1-D)."""

    n_paths, refinement, seed, horizon = 3, "feedback", 0, 3
    paths = None

    def __init__(self):
        self.samples = np.array(
            [[[0.1], [0.2], [0.5], [0.9]], [[0.1], [0.3], [0.6], [0.95]], [[0.1], [0.0], [0.2], [2.0]]]
        )
        self.abstract_run = {"points": np.array([[0.1], [0.2], [0.6], [0.9]])}
        self.flagged = np.zeros(3, bool)

    def abstract_points(self):
        return self.abstract_run["points"]


@SETTINGS
@given(value=ANY)
def test_monte_carlo_radii_and_probabilities(value):
    sim = _FakeSim()
    for fn, args, name in (
        (G.empirical_tube, (sim, value), "r"),
        (G.empirical_tube, (sim, 0.1, None, value), "confidence"),
        (G.empirical_min_inflation, (sim, value), "p"),
        (G.empirical_formula, (sim, "F a", {"a": BOX}, value), "r"),
        (G.empirical_lemma2, (sim, BOX, value), "e"),
        (G.exit_estimate, (sim, BOX, value), "confidence"),
        (G.empirical_check, (sim, "F a", {"a": BOX}, value, 0.5), "r"),
        (G.empirical_check, (sim, "F a", {"a": BOX}, 0.1, value), "bound"),
    ):
        out = assert_clean(fn, *args, names=(name,))
        if isinstance(out, G.MCEstimate):
            assert 0.0 <= out.lo <= out.p_hat <= out.hi <= 1.0
        elif isinstance(out, float):
            assert math.isfinite(out)


@SMALL
@given(value=st.one_of(junk_arrays(), st.sampled_from([None, "x", np.zeros((3, 1)), np.zeros((5, 1))])))
def test_monte_carlo_arrays(value):
    sim = _FakeSim()
    out = assert_clean(G.empirical_tube, sim, 0.1, value, names=("reference",))
    if isinstance(out, G.MCEstimate):
        assert 0.0 <= out.p_hat <= 1.0
    out = assert_clean(G.exit_estimate, sim, BOX, 0.95, value, names=("exits",))
    if not isinstance(out, ValueError):
        assert 0.0 <= out[0].p_hat <= 1.0


def test_monte_carlo_sane_values():
    sim = _FakeSim()
    est = G.empirical_tube(sim, 0.15)
    assert (est.k, est.n) == (2, 3)
    rep = G.empirical_check(sim, "F a", {"a": Box([0.8], [1.0])}, 0.1, 0.5, domain=BOX)
    assert "Monte Carlo check" in rep["report"]
    with pytest.raises(InputError, match="successes"):
        G.mc_estimate(["yes", "no"])
    with pytest.raises(InputError, match="successes"):
        G.mc_estimate([0.5, 1.0])


# ----------------------------------------------------------------------------- lemma6_from_objects
@pytest.fixture(scope="module")
def objects():
    s = LinearSystem([[-1.0]], [[1.0]], [np.array([[0.3]])], U=Box([-1.0], [1.0]), D=Box([-1.0], [1.0]))
    cert = certify(s, 2, finite_inputs=True)
    d = design(s, cert, 1.0, 1.0, mu=0.5, theorem="beta")
    return s, cert, d


def test_lemma6_from_objects_refuses_a_certificate_of_another_system(objects):
    s, cert, d = objects
    other = LinearSystem([[-2.0]], [[1.0]], [np.array([[0.3]])], U=Box([-1.0], [1.0]), D=Box([-1.0], [1.0]))
    with pytest.raises(InputError, match="another system"):
        G.lemma6_from_objects(other, cert, d, 2.0, 10)
    out = G.lemma6_from_objects(s, cert, d, 2.0, 10)
    assert 0.0 <= out["bound"].probability <= 1.0


@SETTINGS
@given(value=ANY, param=st.sampled_from(["inflation", "N", "convention", "region_name"]))
def test_lemma6_from_objects_any_argument(objects, value, param):
    s, cert, d = objects
    kw = {"inflation": 2.0, "N": 10, param: value}
    out = assert_clean(G.lemma6_from_objects, s, cert, d, names=(param,), **kw)
    if isinstance(out, dict):
        assert 0.0 <= out["bound"].probability <= 1.0 and math.isfinite(out["precision"])


def test_lemma6_from_objects_refuses_junk_objects(objects):
    s, cert, d = objects
    with pytest.raises(InputError, match="cert"):
        G.lemma6_from_objects(s, "cert", d, 2.0, 10)
    with pytest.raises(InputError, match="design"):
        G.lemma6_from_objects(s, cert, object(), 2.0, 10)
    with pytest.raises(InputError, match="system"):
        G.lemma6_from_objects(None, cert, d, 2.0, 10)


def test_lemma5_bisimulation_function_solver_errors(objects):
    s, _, _ = objects
    with pytest.raises(InputError, match="NOSUCH.*installed"):
        G.lemma5_bisimulation_function(s, solver="NOSUCH")
    with pytest.raises(InputError, match="tol"):
        G.lemma5_bisimulation_function(s, tol="x")


def test_conditional_note_arguments():
    with pytest.raises(InputError, match="region_name"):
        G.conditional_note(region_name=3)
    with pytest.raises(InputError, match="sup_region"):
        G.conditional_note(sup_region="yes")
    assert G.conditional_note(sup_region=True).startswith("if the paths stay in D")
