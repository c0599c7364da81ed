"""The exceptions the docstrings of analysis/ and abstraction.linear/points/plan document (issue 15, item 6).

Each test provokes one documented ``Raises`` entry of a public entry point -- certify, the moment bounds, the
theorems' formulas, design, the covering radius, the build plan, the linear builder, the integrators on points -- and
checks its type and that the message names the cause.  No SDP is solved: every certificate is made from a given P
(a generalised eigenvalue problem), and the systems are one-dimensional.
"""

from __future__ import annotations

import numpy as np
import pytest

from stochabs_nb import Box, FiniteSet, LinearSystem, abstract
from stochabs_nb.abstraction.linear import build_linear, discretisation_checked
from stochabs_nb.abstraction.plan import check_integration_error, estimate_memory, plan_build
from stochabs_nb.abstraction.points import flow_points, validated_flow
from stochabs_nb.analysis.bounds import default_method, exact_linear_mismatch, moment_bound
from stochabs_nb.analysis.certificates import CertificateError, certify
from stochabs_nb.analysis.design import (
    abstraction_memory,
    covering_radius,
    design,
    integration_error_allowance,
    largest_eta_with_cover,
)
from stochabs_nb.analysis.lyapunov import generator_V, psqrt, symmetric_part, vertex_max_quadratic
from stochabs_nb.analysis.theorems import epsilon_lower_bound, noise_free_precision, weighted_constants
from stochabs_nb.core.coerce import InputError, NumericalRangeError
from stochabs_nb.core.memory import MemoryBudgetError
from stochabs_nb.sets.grid import Grid


def _lin(a=-1.0, sig=0.3, name=None):
    return LinearSystem(
        [[a]], [[1.0]], [np.array([[sig]])], U=Box([-1.0], [1.0]), D=Box([-1.0], [1.0]), name=name or f"lin{a}"
    )


@pytest.fixture(scope="module")
def stable():
    s = _lin()
    return s, certify(s, 2, P=[[1.0]], finite_inputs=True, check_pairs=0)


@pytest.fixture(scope="module")
def stable_q1():
    s = _lin()
    return s, certify(s, 1, P=[[1.0]], finite_inputs=True, check_pairs=0)


@pytest.fixture(scope="module")
def unstable():
    """An unstable system with the failing certificate of a given P (``valid=False``)."""
    s = _lin(a=1.0, name="unstable")
    cert = certify(s, 2, P=[[1.0]], finite_inputs=True, check_pairs=0)
    assert not cert.valid
    return s, cert


# ----------------------------------------------------------------------------------------------------------- certify
def test_certify_raises():
    s = _lin()
    with pytest.raises(InputError, match="system must be a LinearSystem"):
        certify("not a system", 1)
    with pytest.raises(InputError, match="q=3"):
        certify(s, 3, P=[[1.0]])
    with pytest.raises(InputError, match="kappa_slack must be below 1"):
        certify(s, 1, P=[[1.0]], kappa_slack=1.0)
    with pytest.raises(InputError, match=r"P must be \(1, 1\)"):
        certify(s, 1, P=np.eye(2))
    with pytest.raises(ValueError, match="V_scale='unscaled'"):
        certify(s, 1, P=[[1.0]], V_scale="unscaled")
    with pytest.raises(ValueError, match="optimize='epsilon' needs tau"):
        certify(s, 1, optimize="epsilon")
    s2 = LinearSystem(
        np.diag([-1.0, -2.0]), np.eye(2), [0.1 * np.eye(2)], U=Box([-1, -1], [1, 1]), D=Box([-1, -1], [1, 1])
    )
    with pytest.raises(ValueError, match="P must be symmetric"):
        certify(s2, 2, P=[[1.0, 0.5], [0.0, 1.0]], check_pairs=0)
    with pytest.raises(ValueError, match="P must be positive definite"):
        certify(s2, 2, P=[[1.0, 0.0], [0.0, -1.0]], check_pairs=0)
    with pytest.raises(CertificateError, match="does not certify"):
        certify(_lin(a=1.0), 2, P=[[1.0]], strict=True, check_pairs=0)
    with pytest.raises(MemoryBudgetError, match="sampled check"):
        certify(s, 2, P=[[1.0]], check_pairs=10**15)


def test_certificate_require_valid_raises(unstable):
    _, cert = unstable
    cert.require_valid("paper")  # the paper convention uses the claimed constants
    with pytest.raises(CertificateError, match="does not hold"):
        cert.require_valid("sound")


# ----------------------------------------------------------------------------------------------------- moment bounds
def test_moment_bound_raises(stable, stable_q1, unstable):
    s, cert = stable
    with pytest.raises(InputError, match="another system"):
        moment_bound(_lin(a=-2.0), cert, 0.1)
    with pytest.raises(InputError, match="tau must be positive"):
        moment_bound(s, cert, 0.0)
    with pytest.raises(InputError, match="method must be one of"):
        moment_bound(s, cert, 0.1, method="nope")
    with pytest.raises(ValueError, match="weight must be None"):
        moment_bound(s, cert, 0.1, weight="Q")
    with pytest.raises(ValueError, match="weight='P' is supported"):
        moment_bound(s, cert, 0.1, method="corollary1", weight="P")
    with pytest.raises(ValueError, match="inputs is empty"):
        moment_bound(s, cert, 0.1, inputs=np.zeros((0, 1)))
    s1, cert1 = stable_q1
    with pytest.raises(ValueError, match="needs q >= 2"):
        moment_bound(s1, cert1, 0.1, method="lemma3")
    su, cu = unstable
    with pytest.raises(CertificateError, match="does not hold"):
        moment_bound(su, cu, 0.1, method="corollary1")
    # exact_linear does not use the certificate's rate; e^{1000} overflows: refused, never an infinite bound
    with pytest.raises(NumericalRangeError, match="tau=1000"):
        moment_bound(su, cu, 1000.0, method="exact_linear")


def test_default_method_and_exact_linear_mismatch_raise(stable):
    s, _ = stable
    assert default_method(s, "sound") == "exact_linear"
    with pytest.raises(InputError, match="convention"):
        default_method(s, "neither")
    with pytest.raises(InputError, match="system must be"):
        default_method(None, "sound")
    with pytest.raises(InputError, match="system must be a LinearSystem"):
        exact_linear_mismatch("x", 0.1, [0.0], [0.0])
    with pytest.raises(InputError, match="x must have 1 entries"):
        exact_linear_mismatch(s, 0.1, [0.0, 1.0], [0.0])
    with pytest.raises(InputError, match="u must have 1 entries"):
        exact_linear_mismatch(s, 0.1, [0.0], [])
    with pytest.raises(NumericalRangeError, match="not finite"):
        exact_linear_mismatch(_lin(a=1.0), 1000.0, [1.0], [1.0])


# --------------------------------------------------------------------------------------------------------- theorems
def test_epsilon_lower_bound_raises(stable, unstable):
    s, cert = stable
    with pytest.raises(ValueError, match="refused in the sound convention"):
        epsilon_lower_bound(s, cert, 0.5, theorem="lyapunov")
    with pytest.raises(ValueError, match="not a theorem of the paper"):
        epsilon_lower_bound(s, cert, 0.5, theorem="weighted", convention="paper")
    with pytest.raises(InputError, match="tau must be positive"):
        epsilon_lower_bound(s, cert, -1.0, theorem="beta")
    with pytest.raises(InputError, match="theorem must be one of"):
        epsilon_lower_bound(s, cert, 0.5, theorem="nope")
    su, cu = unstable
    with pytest.raises(CertificateError, match="does not hold"):
        epsilon_lower_bound(su, cu, 0.5, theorem="beta")
    with pytest.raises(MemoryBudgetError, match="input grid"):
        epsilon_lower_bound(s, cert, 0.5, theorem="beta", mu=1e-7, memory_budget=10**6)


def test_noise_free_precision_and_weighted_constants_raise(stable, unstable):
    _, cert = stable
    with pytest.raises(ValueError, match="refused in the sound convention"):
        noise_free_precision(cert, 0.5, 0.1, theorem="lyapunov")
    with pytest.raises(ValueError, match="theorem='weighted' is a sound rule"):
        noise_free_precision(cert, 0.5, 0.1, theorem="weighted", convention="paper")
    with pytest.raises(InputError, match="eta must be positive"):
        noise_free_precision(cert, 0.5, 0.0)
    with pytest.raises(InputError, match="cert must be a Certificate"):
        noise_free_precision("cert", 0.5, 0.1)
    with pytest.raises(CertificateError, match="does not hold"):
        noise_free_precision(unstable[1], 0.5, 0.1)
    with pytest.raises(InputError, match="cert must be a Certificate"):
        weighted_constants(np.eye(1))


# ----------------------------------------------------------------------------------------------------------- design
def test_design_raises(stable, unstable):
    s, cert = stable
    with pytest.raises(InputError, match="epsilon must be positive"):
        design(s, cert, 0.5, 0.0, theorem="beta")
    with pytest.raises(InputError, match="successors must be"):
        design(s, cert, 0.5, 0.5, theorem="beta", successors="some")
    with pytest.raises(InputError, match="integration_error must be nonnegative"):
        design(s, cert, 0.5, 0.5, theorem="beta", integration_error=-1.0)
    with pytest.raises(ValueError, match="exceeds span"):
        design(s, cert, 0.5, 0.5, mu=5.0, theorem="beta")
    with pytest.raises(ValueError, match="exceeds span"):
        design(s, cert, 0.5, 0.5, theorem="beta", eta=5.0)
    with pytest.raises(ValueError, match="give mu > 0"):
        design(s, cert, 0.5, 0.5, theorem="beta", finite_inputs=False)
    with pytest.raises(ValueError, match="refused in the sound convention"):
        design(s, cert, 0.5, 0.5, theorem="lyapunov", mu=0.5)
    with pytest.raises(CertificateError, match="does not hold"):
        design(unstable[0], unstable[1], 0.5, 0.5, theorem="beta", mu=0.5)
    with pytest.raises(MemoryBudgetError, match="input grid"):
        design(s, cert, 0.5, 0.5, mu=1e-7, theorem="beta", memory_budget=10**6)


def test_covering_radius_and_largest_eta_raise():
    B = Box([0.0], [1.0])
    F = FiniteSet([[0.0], [1.0]])
    assert covering_radius(B, 0.5) == pytest.approx(0.25)
    with pytest.raises(ValueError, match="finite set has no grid"):
        covering_radius(F, 0.5)
    with pytest.raises(ValueError, match=r"eta must lie in \(0, span"):
        covering_radius(B, 2.0)
    with pytest.raises(InputError, match="eta must be positive"):
        covering_radius(B, 0.0)
    with pytest.raises(ValueError, match="finite set has no grid"):
        largest_eta_with_cover(F, 0.1, 1.0)
    with pytest.raises(InputError, match="c must be a real number"):
        largest_eta_with_cover(B, "c", 1.0)


def test_small_helpers_raise(stable):
    s, cert = stable
    with pytest.raises(InputError, match="system must be"):
        integration_error_allowance(None, 0.1)
    with pytest.raises(InputError, match="eta must be nonnegative"):
        integration_error_allowance(s, -0.1)
    with pytest.raises(InputError, match="n_states must be at least 0"):
        abstraction_memory(-1, 2)
    with pytest.raises(InputError, match="system must be"):
        generator_V("s", cert.P, 2, 0.5, [0.1], [0.0], [0.0], [0.0])
    with pytest.raises(InputError, match=r"P must be \(1, 1\)"):
        generator_V(s, np.eye(2), 2, 0.5, [0.1], [0.0], [0.0], [0.0])
    with pytest.raises(InputError, match=r"xp must have shape \(N, 1\)"):
        generator_V(s, cert.P, 2, 0.5, [0.1], [0.0, 0.0], [0.0], [0.0])
    with pytest.raises(InputError, match=r"up must have shape \(N, 1\)"):
        generator_V(s, cert.P, 2, 0.5, [0.1], [0.0], [0.0], np.zeros((1, 2)))
    for f in (psqrt, vertex_max_quadratic, symmetric_part):
        with pytest.raises(InputError, match="square"):
            f(np.ones((2, 3)))
    with pytest.raises(NumericalRangeError, match="d\\^T P d"):
        vertex_max_quadratic(np.full((17, 17), 1e308))
    for f in (psqrt, vertex_max_quadratic):  # a NaN would make the maximum -inf: not an upper bound
        for bad in (np.nan, np.inf):
            with pytest.raises(InputError, match="finite entries"):
                f(np.array([[bad, 0.0], [0.0, 1.0]]))


# --------------------------------------------------------------------------------------------------- abstraction
def test_plan_build_and_estimate_memory_raise():
    s = _lin()
    with pytest.raises(InputError, match="exceeds span"):
        plan_build(s, 0.1, 5.0, mu=0.5)
    with pytest.raises(InputError, match="give the input quantisation mu"):
        plan_build(s, 0.1, 0.1)
    with pytest.raises(InputError, match="rtol"):
        plan_build(s, 0.1, 0.1, mu=0.5, rtol=0.5)
    with pytest.raises(MemoryBudgetError, match="eta >= "):
        plan_build(s, 0.1, 1e-7, mu=0.5, memory_budget=10**5)
    with pytest.raises(InputError, match="too small for D"):
        estimate_memory(Box([0.0], [1.0]), 1e-300, 1)
    with pytest.raises(InputError, match="n_inputs must be at least 1"):
        estimate_memory(Box([0.0], [1.0]), 0.1, 0)


def test_check_integration_error_raises():
    s = _lin()
    check_integration_error(s, 0.1, "nearest", 0.0, True, None, 1e-3)  # within the allowance: no refusal
    with pytest.raises(ValueError, match="exceeds what the design assumes"):
        check_integration_error(s, 0.1, "nearest", 1e-3, True, None, 1e-3)
    # "all" is held to the same allowance: the design's transition radius eta + 2 e_int assumes it
    with pytest.raises(ValueError, match="exceeds what the design assumes for successors='all'"):
        check_integration_error(s, 0.1, "all", 0.05, True, None, 1e-3)
    with pytest.raises(ValueError, match="exceeds what the design assumes for successors='all'"):
        check_integration_error(s, 0.1, "all", 1e-3, True, None, 1e-3)
    check_integration_error(s, 0.1, "all", 0.0, True, None, 1e-3)
    with pytest.raises(ValueError, match="exceeds what the design assumes"):
        check_integration_error(s, 0.1, "nearest", float("nan"), True, None, 1e-3)


def test_build_linear_raises():
    s = _lin(a=1.0, name="fast growth")
    plan = plan_build(s, 1000.0, 0.5, mu=1.0)
    grid = Grid(s.D, plan.eta)
    with pytest.raises(NumericalRangeError, match="tau=1000"):
        build_linear(s, grid, plan)
    with pytest.raises(NumericalRangeError, match="tau=1000"):
        discretisation_checked(s, grid, plan)
    # e^{40} ~ 2e17: the rounding of A_d x exceeds the allowance 1e-6 eta of successors="nearest"
    plan = plan_build(s, 40.0, 0.5, mu=1.0)
    with pytest.raises(ValueError, match="exceeds what the design assumes"):
        build_linear(s, Grid(s.D, plan.eta), plan)


@pytest.mark.parametrize("successors", ["nearest", "all"])
def test_all_build_held_to_the_design_allowance(successors):
    # e^{25} ~ 7e10: the rounding of A_d x is ~2.7e-3 eta, over the 1e-6 eta the design assumes for either mode
    # (successors="all" used to accept it up to eta/4, so the design's epsilon did not cover the build)
    s = LinearSystem(
        np.array([[25.0, 0.0], [0.0, -1.0]]),
        np.array([[1.0], [1.0]]),
        [0.05 * np.eye(2)],
        U=Box([-1.0], [1.0]),
        D=Box([-1.0, -1.0], [1.0, 1.0]),
        name="fast",
    )
    with pytest.raises(ValueError, match=f"exceeds what the design assumes for successors='{successors}'"):
        abstract(s, 1.0, 0.1, 0.5, successors=successors, progress=False)


def test_points_integrators_raise():
    s = _lin()
    with pytest.raises(InputError, match="system must be"):
        flow_points("s", 0.1, [[0.0]], [[0.0]])
    with pytest.raises(InputError, match="tau must be positive"):
        flow_points(s, 0.0, [[0.0]], [[0.0]])
    with pytest.raises(InputError, match="max_steps must be at least 1"):
        flow_points(s, 0.1, [[0.0]], [[0.0]], max_steps=0)
    with pytest.raises(ValueError, match="validated_flow integrates nonlinear systems"):
        validated_flow(s, 0.1, 0.1, [[0.0]], [0], [[0.0]])
    with pytest.raises(InputError, match="system must be"):
        validated_flow(None, 0.1, 0.1, [[0.0]], [0], [[0.0]])
