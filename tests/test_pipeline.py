"""The pipeline object (stochabs_nb.pipeline.Problem): each stage equals the direct call, is cached by the
fingerprint of exactly its inputs, and copies made with ``with_`` share the cache; the case reports of
stochabs_nb.studies.report."""

from __future__ import annotations

import numpy as np
import pytest

from stochabs_nb.abstraction import abstract
from stochabs_nb.analysis.certificates import certify
from stochabs_nb.analysis.design import design
from stochabs_nb.pipeline import Problem, StageCache, fingerprint, resolve_case
from stochabs_nb.sets.boxes import Box
from stochabs_nb.studies import cases, report
from stochabs_nb.synthesis import synthesize
from stochabs_nb.systems import LinearSystem

W = Box([-0.5, -0.5], [0.5, 0.5])
Z = Box([-1.9, -1.9], [1.9, 1.9])


@pytest.fixture(scope="module")
def lin():
    A = np.array([[-1.0, 0.6], [-0.4, -1.5]])
    B = np.array([[0.0], [1.0]])
    s = LinearSystem(A, B, [0.1 * np.eye(2)], U=Box([-1.0], [1.0]), D=Box([-2.0, -2.0], [2.0, 2.0]), name="lin")
    return s, certify(s, 2, finite_inputs=True)


@pytest.fixture
def prob(lin):
    s, cert = lin
    return Problem(
        s,
        tau=1.0,
        epsilon=0.5,
        mu=0.5,
        cert=cert,
        finite_inputs=True,
        spec="F G W",
        labels={"W": W},
        x0=[1.0, 1.0],
        horizon=4,
    )


def test_stages_equal_the_direct_calls(prob, lin):
    s, cert = lin
    d = prob.design()
    ref = design(s, cert, 1.0, 0.5, mu=0.5, theorem="auto", finite_inputs=True)
    assert d.feasible and d.theorem == ref.theorem and d.eta == ref.eta and d.n_states == ref.n_states
    m = prob.model()
    mref = abstract(s, d.tau, d.eta, 0.5)
    assert m.n_states == d.n_states and np.array_equal(m.successors, mref.successors)
    c = prob.controller()
    cref = synthesize(mref, "F G W", {"W": W}, system=s)
    assert np.array_equal(c.winning, cref.winning) and np.array_equal(c.strategy, cref.strategy)
    sim = prob.simulate(n_paths=3, seed=1)
    assert sim.n_paths == 3 and np.allclose(sim.x0, [1.0, 1.0])
    rows = {r["theorem"]: r for r in prob.guarantees()}
    assert rows["lemma2"]["radius"] == 1.0 and rows["lemma2"]["probability"] == pytest.approx(1 - (0.5 / 1.0) ** 2)
    assert prob.certificate() is cert


def test_changing_the_spec_or_the_inflation_does_not_rebuild_the_model(prob):
    m = prob.model()
    c = prob.controller()
    prob.guarantees()
    n = dict(prob.cache.computed)
    assert n["model"] == 1 and n["design"] == 1 and n["controller"] == 1
    p2 = prob.with_(spec="G Z", labels={"Z": Z})
    assert p2.cache is prob.cache and p2.model() is m
    c2 = p2.controller()
    assert c2 is not c and c2.spec != c.spec
    assert prob.cache.computed["model"] == 1 and prob.cache.computed["controller"] == 2
    p3 = prob.with_(inflation=2.0)
    g3 = {r["theorem"]: r for r in p3.guarantees()}
    assert g3["lemma2"]["radius"] == 2.0 and prob.cache.computed["guarantees"] == 2
    assert p3.model() is m and p3.controller() is c and prob.cache.computed["design"] == 1
    # back to the first setting: everything from the cache
    assert prob.with_(inflation=None).guarantees() == prob.guarantees()
    assert prob.cache.computed["guarantees"] == 2 and prob.cache.computed["controller"] == 2


def test_changing_the_grid_rebuilds_and_equal_inputs_share(prob):
    m = prob.model()
    p_eta = prob.with_(eta=prob.design().eta / 2)
    assert p_eta.model() is not m and p_eta.model().n_states > m.n_states
    assert prob.cache.computed["model"] == 2 and prob.cache.computed["design"] == 2
    # an independent problem with equal inputs has an equal fingerprint (a fresh cache recomputes)
    fresh = Problem(prob.system, tau=1.0, epsilon=0.5, mu=0.5, cert=prob.cert, finite_inputs=True)
    assert fresh.cache is not prob.cache and fresh._key_model() == prob._key_model()
    assert prob.with_(successors="all")._key_model() != prob._key_model()


def test_direct_grid_without_design(lin):
    s, _ = lin
    p = Problem(s, tau=1.0, eta=0.5, mu=0.5, spec="F G W", labels={"W": W})
    m = p.model()
    assert m.eta == 0.5 and m.n_states == 9**2
    assert "design" not in p.cache.computed and "certificate" not in p.cache.computed
    with pytest.raises(ValueError, match="epsilon"):
        p.guarantees()
    with pytest.raises(ValueError, match="x0"):
        p.simulate()


def test_problem_is_frozen_and_checks_its_inputs(prob):
    with pytest.raises(AttributeError):
        prob.epsilon = 1.0
    with pytest.raises(ValueError, match="no field"):
        prob.with_(epsilonn=1.0)
    with pytest.raises(ValueError, match="tau"):
        Problem(prob.system)
    with pytest.raises(ValueError, match="infeasible"):
        prob.with_(eta=1.9).model()
    with pytest.raises(ValueError, match="specification"):
        prob.with_(spec=None).controller()
    assert isinstance(prob.cache, StageCache)


def test_fingerprint_is_by_value():
    a = np.arange(4.0)
    assert fingerprint(a, {"x": Box([0.0], [1.0])}) == fingerprint(a.copy(), {"x": Box([0.0], [1.0])})
    assert fingerprint(a) != fingerprint(a.astype(np.float32))
    assert fingerprint({"x": Box([0.0], [1.0])}) != fingerprint({"x": Box([0.0], [2.0])})
    assert fingerprint(1, 2) != fingerprint(12) and fingerprint(None) != fingerprint("None")


def test_case_problem_and_resolver():
    assert resolve_case("dc-motor").name == "dc-motor"
    with pytest.raises(ValueError, match="Unknown case"):
        resolve_case("nope")
    p = cases.problem("dc-motor", eta=0.25)
    assert p.tau == 0.01 and p.eta == 0.25 and p.mu == 0.1 and p.spec == "F G W & G Z" and p.epsilon is None
    pd = cases.problem("pendulum", grid="design")
    assert pd.epsilon == 0.085 and pd.q == 2 and pd.eta is None and pd.inflation == 0.28


def test_case_reports_abstraction_and_synthesis():
    case = cases.dc_motor()
    d = report.case_report(case, eta=0.25, progress=False)
    assert d["stage"] == "abstraction" and d["n_states"] == 41**2 and d["n_inputs"] == 11
    txt = report.format_case_report(d)
    assert "dc-motor case study" in txt and "1,681" in txt and "Pessoa" in txt
    s = report.case_report(case, d["model"])
    assert s["stage"] == "synthesis" and s["spec"] == case.spec and s["controller"].n_states == 41**2
    txt = report.format_case_report(s)
    assert "case dc-motor: F G W & G Z" in txt and "3.88" in txt
    again = report.case_report(case, d["model"], s["controller"])
    assert again["winning_states"] == s["winning_states"] and again["kernel_load_s"] == 0.0
    with pytest.raises(ValueError, match="unknown keyword"):
        report.case_report(case, d["model"], eta=0.1)
    with pytest.raises(ValueError, match="model"):
        report.case_report(case, None, s["controller"])
