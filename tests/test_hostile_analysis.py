"""Hostile inputs to analysis/ (issue 11, classes 2, 4, 5, 6): certify, design, moment bounds, the theorems' formulas.

Every public call either returns a sane result (finite where finite is promised) or raises a ValueError naming the
parameter; configuration errors of the SDP solver are never reported as infeasibility; counts come before
enumerations and allocations; an overflow is a refusal, never an infinite or clipped number.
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
from hostile import EXTREME_FLOATS, JUNK_SCALARS, assert_clean, junk_arrays, junk_scalars, run_isolated, time_limit

from stochabs_nb import Box, LinearSystem, cases
from stochabs_nb.analysis import bounds, design as design_mod, theorems
from stochabs_nb.analysis.bounds import moment_bound
from stochabs_nb.analysis.certificates import CertificateError, SolverFailure, certify
from stochabs_nb.analysis.design import (
    Design,
    abstraction_memory,
    covering_radius,
    design,
    integration_error_allowance,
    largest_eta_with_cover,
)
from stochabs_nb.analysis.lyapunov import MAX_EXACT_VERTEX_DIM, vertex_max_quadratic
from stochabs_nb.analysis.theorems import epsilon_lower_bound, noise_free_precision, weighted_constants
from stochabs_nb.core.coerce import InputError, NumericalRangeError
from stochabs_nb.core.memory import MemoryBudgetError

SETTINGS = settings(max_examples=40, deadline=None, derandomize=True, database=None)
SMALL = settings(max_examples=15, deadline=None, derandomize=True, database=None)


def _lin(a=-1.0, sig=0.3, sigmas=None):
    return LinearSystem(
        [[a]],
        [[1.0]],
        [np.array([[sig]])] if sigmas is None else sigmas,
        U=Box([-1.0], [1.0]),
        D=Box([-1.0], [1.0]),
        name=f"lin{a}",
    )


@pytest.fixture(scope="module")
def lin():
    s = _lin()
    return s, certify(s, 2, finite_inputs=True)


@pytest.fixture(scope="module")
def dc():
    c = cases.dc_motor()
    return c, cases.sound_certificate(c)


def _sane_design(d):
    assert isinstance(d, Design)
    assert math.isfinite(d.eta_max) and d.eta_max >= 0
    assert math.isfinite(d.eta) and d.eta >= 0
    assert math.isfinite(d.h) and d.h >= 0 and math.isfinite(d.h_moment)
    assert not math.isnan(d.eps_lower_bound)
    assert isinstance(d.n_states, int) and d.n_states >= 0
    if d.feasible:
        assert d.eta > 0 and all(math.isfinite(c.lhs) and math.isfinite(c.rhs) and c.holds for c in d.conditions)


# ----------------------------------------------------------------------------- certify (classes 2, 5, 6)
def test_certify_n24_does_not_enumerate_the_vertices_of_D():
    """Before: 2^24 difference vertices of D enumerated in the constants (past 120 s, 3 GB).  After: closed-form
    upper bounds beyond MAX_EXACT_VERTEX_DIM, so certify (with its sampled check) and the constants are quick."""
    n = 24
    s = LinearSystem(-np.eye(n), np.eye(n)[:, :1], [0.1 * np.eye(n)], U=Box([-1], [1]), D=Box(-np.ones(n), np.ones(n)))
    with time_limit(90):
        cert = certify(s, 2, check_pairs=200)
        k = cert.constants("sound")
        kp = cert.constants("paper")
    assert cert.valid and cert.sampled_check["passed"]
    assert all(math.isfinite(v) and v > 0 for v in (k.alpha_hi, k.gamma_hat, kp.gamma_hat))
    assert any("no vertex enumeration" in note for note in k.notes)
    # the upper bounds really are upper bounds (P = I: max s^T s = n, max ||P d||_1 = sum w)
    assert k.alpha_hi >= k.alpha_lo * n * (1 - 1e-9)


def test_vertex_max_quadratic_upper_bound_beyond_the_enumeration():
    rng = np.random.default_rng(0)
    n = MAX_EXACT_VERTEX_DIM
    M = rng.normal(size=(n, n))
    P = M @ M.T + np.eye(n)
    exact = vertex_max_quadratic(P)
    # embed P in a larger matrix with a tiny extra block: the bound must not be below the exact maximum
    Q = np.eye(n + 1) * 1e-9
    Q[:n, :n] = P
    assert vertex_max_quadratic(Q) >= exact


def test_certify_unknown_solver_is_a_configuration_error(lin):
    """Before: solver="NOSUCH" gave 'not incrementally stable, add feedback'.  After: a ValueError naming the solver
    and the installed ones, and never a CertificateError."""
    s, _ = lin
    with pytest.raises(InputError, match="NOSUCH.*installed") as exc:
        certify(s, 2, solver="NOSUCH")
    assert not isinstance(exc.value, CertificateError)
    with pytest.raises(InputError, match="solver"):
        certify(s, 2, solver=3)


def test_certify_solver_exception_is_not_infeasibility(lin, monkeypatch):
    import cvxpy as cp

    s, _ = lin

    def boom(self, *a, **k):
        raise cp.error.SolverError("the solver crashed")

    monkeypatch.setattr(cp.Problem, "solve", boom)
    with pytest.raises(SolverFailure, match="CLARABEL.*solver crashed") as exc:
        certify(s, 2)
    assert not isinstance(exc.value, CertificateError)
    assert "not a proof" in str(exc.value)


def test_certify_non_sdp_solver_is_not_infeasibility(lin):
    import cvxpy as cp

    s, _ = lin
    other = [x for x in ("OSQP", "HIGHS", "SCIPY") if x in cp.installed_solvers()]
    if not other:
        pytest.skip("no installed non-SDP solver")
    with pytest.raises(SolverFailure, match=other[0]):
        certify(s, 2, solver=other[0])


def test_certify_genuinely_unstable_is_still_a_certificate_error():
    with pytest.raises(CertificateError, match="add feedback"):
        certify(_lin(a=1.0), 2)


def test_certify_noise_free_system():
    """Before: sigmas=[] failed inside the sampled check ('need at least one array to stack').  After: certified."""
    s = _lin(sigmas=[])
    cert = certify(s, 2)
    assert cert.valid and cert.kappa_hat > 0 and cert.sampled_check["passed"]
    d = design(s, cert, 1.0, 0.5, mu=0.5, theorem="beta", finite_inputs=True)
    _sane_design(d)
    assert d.h < 1e-12  # no noise: only the rounding of the moment ODEs


def test_certify_P_messages(lin):
    """Before: P with NaN -> 'must be symmetric'; a complex P silently cut to its real part.  After: 'finite',
    'complex'."""
    s, _ = lin
    with pytest.raises(InputError, match="P must be finite"):
        certify(s, 2, P=[[np.nan]])
    with pytest.raises(InputError, match="P.*complex"):
        certify(s, 2, P=np.array([[1.0 + 1.0j]]))
    with pytest.raises(InputError, match="P"):
        certify(s, 2, P="abc")
    with pytest.raises(InputError, match=r"P must be \(1, 1\)"):
        certify(s, 2, P=np.eye(2))
    with pytest.raises(ValueError, match="positive definite"):
        certify(s, 2, P=[[-1.0]])
    with pytest.raises(ValueError, match="P"):
        certify(s, 2, P=[[1e200]])


@pytest.mark.parametrize(
    "kw",
    [
        {"q": 3},
        {"q": "2"},
        {"q": None},
        {"q": 2.5},
        {"V_scale": "nope"},
        {"V_scale": np.array(["lemma"])},
        {"optimize": None},
        {"finite_inputs": "yes"},
        {"kappa_hat": "1"},
        {"kappa": 1j},
        {"rho": [1, 2]},
        {"tau": -1.0},
        {"mu": float("nan")},
        {"kappa_slack": 1.0},
        {"tol": 0},
        {"cond_max": float("inf")},
        {"check_pairs": -1},
        {"check_pairs": 2.5},
        {"seed": "0"},
        {"strict": 1},
    ],
    ids=lambda kw: next(iter(kw)),
)
def test_certify_refuses_junk_keywords_by_name(lin, kw):
    s, _ = lin
    name = next(iter(kw))
    args = {"q": 2, **kw}
    with pytest.raises(ValueError, match=name):
        certify(s, args.pop("q"), **args)


def test_certify_refuses_a_non_system():
    with pytest.raises(InputError, match="system"):
        certify("not a system", 2)


# ----------------------------------------------------------------------------- design (classes 2, 4, 5)
def test_design_refuses_a_certificate_of_another_system(lin):
    """Before: a certificate of another system (fingerprints differ) gave 'feasible'.  After: refused."""
    s, cert = lin
    other = _lin(a=-2.0)
    with pytest.raises(InputError, match="another system"):
        design(other, cert, 1.0, 1.0, mu=0.5, theorem="beta")
    with pytest.raises(InputError, match="another system"):
        moment_bound(other, cert, 1.0)
    with pytest.raises(InputError, match="another system"):
        epsilon_lower_bound(other, cert, 1.0, theorem="beta")
    assert design(s, cert, 1.0, 1.0, mu=0.5, theorem="beta").feasible


def test_design_h_nan_is_refused(lin):
    """Before: design(h=nan) printed 'needs tau > ... = 0' at tau = 1.  After: a ValueError naming h."""
    s, cert = lin
    for bad in (float("nan"), float("inf"), -1.0, "0", 1j):
        with pytest.raises(InputError, match="h "):
            design(s, cert, 1.0, 1.0, mu=0.5, theorem="beta", h=bad)
    _sane_design(design(s, cert, 1.0, 1.0, mu=0.5, theorem="beta", h=0.0))


def test_design_tiny_tau_message_does_not_contradict_itself(lin):
    s, cert = lin
    d = design(s, cert, 1.5e-47, 1.0, mu=0.5, theorem="beta")
    _sane_design(d)
    assert not d.feasible and "rounds to 1" in d.message


def test_design_fine_mu_refused_before_building_the_grid(lin):
    """Before: mu = 1e-9 built a 2e9-point input grid before any check.  After: counted and refused naming mu."""
    s, cert = lin
    with time_limit(20):
        with pytest.raises(MemoryBudgetError, match="mu"):
            design(s, cert, 1.0, 1.0, mu=1e-9, theorem="beta")
        with pytest.raises(MemoryBudgetError, match="mu"):
            design(s, cert, 1.0, 1.0, mu=5e-324, theorem="beta")
        with pytest.raises(MemoryBudgetError, match="mu"):
            epsilon_lower_bound(s, cert, 1.0, theorem="beta", mu=1e-9)


def test_design_memory_budget_is_capped_at_available_memory(lin):
    """A memory_budget above the machine's memory is capped: a 640 GB grid is refused whatever the budget says."""
    s, cert = lin
    with time_limit(20):
        with pytest.raises(MemoryBudgetError, match="mu"):
            design(s, cert, 1.0, 1.0, mu=1e-11, theorem="beta", memory_budget=10**30)
    with pytest.raises(ValueError, match="memory_budget"):
        design(s, cert, 1.0, 1.0, mu=0.5, theorem="beta", memory_budget="lots")
    with pytest.raises(MemoryBudgetError, match="mu"):  # a small budget refuses a small grid too
        design(s, cert, 1.0, 1.0, mu=1e-4, theorem="beta", memory_budget=1000)


def test_design_fine_mu_refused_under_rlimit_as():
    """The refusal comes before the allocation: under RLIMIT_AS (+600 MB) mu = 1e-9 is a MemoryBudgetError."""
    code = """
    import numpy as np
    from stochabs_nb import Box, LinearSystem
    from stochabs_nb.analysis.certificates import certify
    from stochabs_nb.analysis.design import design
    from stochabs_nb.core.memory import MemoryBudgetError
    s = LinearSystem([[-1.0]], [[1.0]], [np.array([[0.3]])], U=Box([-1.0], [1.0]), D=Box([-1.0], [1.0]))
    cert = certify(s, 2, finite_inputs=True)
    design(s, cert, 1.0, 1.0, mu=0.5, theorem="beta")  # warm every import
    limit_memory()
    try:
        design(s, cert, 1.0, 1.0, mu=1e-9, theorem="beta")
    except MemoryBudgetError as exc:
        assert "mu" in str(exc), exc
        print("REFUSED")
    """
    out = run_isolated(code, timeout=240, address_space=600 << 20)
    assert out.returncode == 0 and "REFUSED" in out.stdout, out.stderr[-2000:]


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"eta": 1e-320}, None),
        ({"eta": 5e-324}, None),
        ({"tau": 1.5e-47}, None),
        ({"epsilon": 1e300}, "epsilon"),
        ({"epsilon": 1.7976931348623157e308}, "epsilon"),
        ({"tau": 1e259}, "tau"),
        ({"tau": 1.7976931348623157e308}, "tau"),
        ({"epsilon": 5e-324}, None),
        ({"mu": 5e-324}, "mu"),
        ({"mu": 2.0}, None),
    ],
    ids=lambda v: str(v),
)
def test_design_extreme_floats(lin, kw, name):
    """Before: OverflowError / ZeroDivisionError / NaN bounds.  After: a sane Design or a ValueError naming the
    parameter (never an infinite or NaN eta)."""
    s, cert = lin
    args = {"tau": 1.0, "epsilon": 1.0, "mu": 0.5, **kw}
    for theorem in ("beta", "weighted", "auto"):
        out = assert_clean(design, s, cert, theorem=theorem, names=(name or next(iter(kw)),), **args)
        if isinstance(out, Design):
            _sane_design(out)
        elif name is None:
            raise AssertionError(f"{kw}: expected a result, got {out!r}")


def test_design_huge_state_count_is_reported_not_overflowed(lin):
    s, cert = lin
    d = design(s, cert, 1.0, 1.0, mu=0.5, theorem="beta", eta=1e-320)
    assert d.n_states > 10**300 and "e+320 states" in d.message


def test_moment_bound_overflow_is_a_refusal(lin, dc):
    """Before: moment_bound(tau=1e259) returned NaN.  After: a ValueError naming tau."""
    s, cert = lin
    for method in ("exact_linear", "corollary1"):  # expm(L tau) overflows
        with pytest.raises(NumericalRangeError, match="tau"):
            moment_bound(s, cert, 1e259, method)
    for method in ("contraction", "lem_moment_est", "lemma3"):  # closed forms: finite (large) bounds
        out = assert_clean(moment_bound, s, cert, 1e259, method, names=("tau",))
        if not isinstance(out, ValueError):
            assert math.isfinite(out.value) and out.value >= 0
    c, dcert = dc
    for tau in (1e259, 1.7976931348623157e308):
        with pytest.raises(ValueError, match="tau"):
            moment_bound(c.system, dcert, tau)
    assert moment_bound(s, cert, 1.5e-47).value >= 0


def test_moment_bound_counts_vertices_before_enumerating():
    n = 20
    s = LinearSystem(-np.eye(n), np.eye(n)[:, :1], [0.05 * np.eye(n)], U=Box([-1], [1]), D=Box(-np.ones(n), np.ones(n)))
    cert = certify(s, 2, check_pairs=0)
    with time_limit(30):
        with pytest.raises(InputError, match="vertices"):
            moment_bound(s, cert, 0.5, "exact_linear")
        assert moment_bound(s, cert, 0.5, "corollary1").value > 0


# ----------------------------------------------------------------------------- property tests (class 4)
def _design_call(lin, **kw):
    s, cert = lin
    args = {"tau": 1.0, "epsilon": 1.0, "mu": 0.5, "theorem": "beta", **kw}
    return design(s, cert, **args)


@SETTINGS
@given(value=junk_scalars(), param=st.sampled_from(["tau", "epsilon", "mu", "eta", "h", "integration_error"]))
def test_design_any_scalar(lin, value, param):
    with time_limit(30):
        out = assert_clean(_design_call, lin, names=(param,), **{param: value})
    if isinstance(out, Design):
        _sane_design(out)


@SETTINGS
@given(value=st.one_of(st.sampled_from(EXTREME_FLOATS), st.floats(allow_nan=False, allow_infinity=False)))
def test_design_extreme_floats_property(lin, value):
    with time_limit(30):
        for param in ("tau", "epsilon", "eta", "mu"):
            out = assert_clean(_design_call, lin, names=(param,), **{param: value})
            if isinstance(out, Design):
                _sane_design(out)


@SMALL
@given(value=st.one_of(st.sampled_from(JUNK_SCALARS + ["beta", "sound", "nearest", "inf", "auto"]), junk_arrays()))
def test_design_option_arguments(lin, value):
    for param in ("theorem", "convention", "successors", "norm", "h_method", "finite_inputs"):
        out = assert_clean(_design_call, lin, names=(param,), **{param: value})
        if isinstance(out, Design):
            _sane_design(out)


@SETTINGS
@given(value=junk_scalars())
def test_bounds_and_theorems_any_tau(lin, value):
    s, cert = lin
    with time_limit(30):
        out = assert_clean(moment_bound, s, cert, value, names=("tau",))
        if not isinstance(out, ValueError):
            assert math.isfinite(out.value) and out.value >= 0
        for theorem in ("beta", "weighted", "auto"):
            out = assert_clean(epsilon_lower_bound, s, cert, value, theorem=theorem, names=("tau",))
            if not isinstance(out, ValueError):
                assert isinstance(out, float) and not math.isnan(out) and out >= 0
        for theorem in ("beta", "weighted"):
            out = assert_clean(noise_free_precision, cert, value, 0.01, theorem=theorem, names=("tau",))
            if not isinstance(out, ValueError):
                assert not math.isnan(out) and out >= 0


@SETTINGS
@given(value=junk_scalars())
def test_theorems_any_eta_mu(lin, value):
    s, cert = lin
    out = assert_clean(noise_free_precision, cert, 1.0, value, names=("eta",))
    if not isinstance(out, ValueError):
        assert not math.isnan(out) and out >= 0
    out = assert_clean(noise_free_precision, cert, 1.0, 0.01, mu=value, names=("mu",))
    if not isinstance(out, ValueError):
        assert not math.isnan(out) and out >= 0
    out = assert_clean(epsilon_lower_bound, s, cert, 1.0, theorem="beta", mu=value, names=("mu",))
    if not isinstance(out, ValueError):
        assert not math.isnan(out) and out >= 0


@SMALL
@given(value=st.one_of(st.sampled_from(JUNK_SCALARS + ["nope"]), junk_arrays()))
def test_bounds_option_arguments(lin, value):
    s, cert = lin
    for param in ("method", "convention", "norm", "weight"):
        kw = {param: value}
        out = assert_clean(moment_bound, s, cert, 1.0, names=(param,), **kw)
        if not isinstance(out, ValueError):
            assert math.isfinite(out.value) and out.value >= 0
    out = assert_clean(moment_bound, s, cert, 1.0, "exact_linear", inputs=value, names=("inputs",))
    if not isinstance(out, ValueError):
        assert math.isfinite(out.value) and out.value >= 0
    for fn in (lambda v: cert.constants(v), lambda v: epsilon_lower_bound(s, cert, 1.0, theorem=v)):
        assert_clean(fn, value, names=("convention", "theorem"))


@SETTINGS
@given(P=junk_arrays(max_dims=3, max_side=3))
def test_certify_any_P(lin, P):
    s, _ = lin
    out = assert_clean(certify, s, 2, P=P, check_pairs=50, names=("P",))
    if not isinstance(out, ValueError):
        assert np.all(np.isfinite(out.P)) and math.isfinite(out.kappa_hat)


@SMALL
@given(value=junk_scalars(), param=st.sampled_from(["kappa_hat", "tol", "cond_max", "check_pairs", "seed", "mu"]))
def test_certify_any_scalar(lin, value, param):
    s, _ = lin
    kw = {param: value}
    if param == "mu":
        kw.update(optimize="epsilon", tau=1.0)
    with time_limit(60):
        out = assert_clean(
            certify, s, 2, P=None if param in ("tol", "cond_max", "mu") else [[1.0]], names=(param,), **kw
        )
    if not isinstance(out, ValueError):
        assert out.valid and math.isfinite(out.kappa_hat)


@SETTINGS
@given(value=junk_scalars())
def test_design_helpers_any_scalar(lin, value):
    s, cert = lin
    out = assert_clean(covering_radius, s.D, value, names=("eta",))
    if not isinstance(out, ValueError):
        assert math.isfinite(out) and out >= 0
    for name, args in (("c", (value, 1.0)), ("eta_hi", (0.1, value))):
        out = assert_clean(largest_eta_with_cover, s.D, *args, names=(name,))
        if not isinstance(out, ValueError):
            assert math.isfinite(out) and out >= 0
    out = assert_clean(integration_error_allowance, s, value, names=("eta",))
    if not isinstance(out, ValueError):
        assert math.isfinite(out) and out >= 0
    assert_clean(abstraction_memory, value, 3, names=("n_states",))
    assert_clean(abstraction_memory, 3, value, names=("n_inputs",))


@SETTINGS
@given(value=st.sampled_from(EXTREME_FLOATS))
def test_largest_eta_with_cover_extreme_radius_does_not_allocate(lin, value):
    s, _ = lin
    with time_limit(10):
        out = assert_clean(largest_eta_with_cover, s.D, value, 1.0, names=("c",))
    if not isinstance(out, ValueError):
        assert math.isfinite(out) and out >= 0


def test_weighted_constants_and_theorem_helpers_refuse_non_certificates(lin):
    s, cert = lin
    with pytest.raises(InputError, match="cert"):
        weighted_constants("P")
    with pytest.raises(InputError, match="cert"):
        noise_free_precision(None, 1.0, 0.1)
    with pytest.raises(InputError, match="cert"):
        design(s, {"P": 1}, 1.0, 1.0)
    with pytest.raises(InputError, match="system"):
        moment_bound(None, cert, 1.0)


def test_private_counting_helpers_never_overflow():
    assert theorems._lattice_count(Box([-1.0], [1.0]), 5e-324) > 10**323
    assert theorems._sci(10**400) == "1.00e+400"
    assert bounds._vertex_count(Box(-np.ones(30), np.ones(30))) == 2**30
    assert design_mod._count_text(10**320).startswith("about 1.00e+320")


@SMALL
@given(value=st.one_of(junk_arrays(), st.sampled_from(JUNK_SCALARS)))
def test_certificate_methods_and_matrix_helpers(lin, value):
    from stochabs_nb.analysis.bounds import exact_linear_mismatch
    from stochabs_nb.analysis.lyapunov import psqrt, symmetric_part

    s, cert = lin
    k = cert.constants("sound")
    for fn, name in (
        (lambda v: cert.V(v, [0.0]), "x"),
        (lambda v: cert.V([0.0], v), "xp"),
        (k.rho, "r"),
        (lambda v: k.beta(v, 1.0), "r"),
        (lambda v: k.beta(1.0, v), "s"),
        (lambda v: k.gamma(0.1, v), "t"),
        (lambda v: k.input_term(v, 1.0), "mu"),
        (lambda v: k.input_term(0.1, v), "tau"),
        (cert.require_valid, "convention"),
        (cert.summary, "convention"),
        (lambda v: exact_linear_mismatch(s, v, [0.5], [0.1]), "tau"),
        (lambda v: exact_linear_mismatch(s, 1.0, v, [0.1]), "x"),
        (lambda v: exact_linear_mismatch(s, 1.0, [0.5], v), "u"),
        (psqrt, "P"),
        (symmetric_part, "P"),
        (vertex_max_quadratic, "P"),
    ):
        assert_clean(fn, value, names=(name,))


@pytest.mark.parametrize("a, sig", [(-1e300, 0.0), (-1e150, 1e74), (-1e-150, 1e-76), (-1e9, 1e4)])
def test_certify_badly_scaled_stable_system_is_not_reported_unstable(a, sig):
    """Before: A = -1e300 gave 'No quadratic certificate exists ... add feedback' (the SDP solver cannot take 1e300).
    After: the LMI is rescaled for the solver (homogeneous in (A, sigma^2, kappa)) and the rate verified on the
    system itself; the sampled check allows for the rounding of terms of size 1e300."""
    s = _lin(a=a, sig=sig)
    cert = certify(s, 2, finite_inputs=True)
    assert cert.valid and cert.kappa_hat > 0 and cert.sampled_check["passed"]
    assert cert.kappa_hat == pytest.approx(-2 * a - sig**2, rel=0.05)


@pytest.mark.parametrize("mu", [1e-300, 5e-324])
def test_design_continuous_inputs_with_tiny_mu_counts_without_overflow(mu):
    """finite_inputs=False needs no input grid: the (huge) count is reported, never an OverflowError."""
    s = _lin()
    cert = certify(s, 2, check_pairs=0)
    with time_limit(20):
        d = design(s, cert, 1.0, 1.0, mu=mu, theorem="beta", finite_inputs=False)
    _sane_design(d)
    assert d.n_inputs > 10**299 and "e+3" in d.message and d.memory_bytes > 10**299


def test_a_nan_residual_is_refused_not_dropped_by_max():
    """max() over inputs silently drops a NaN that is not first (nan > x is False): the residual refuses it."""
    import types

    from stochabs_nb.analysis import bounds as B
    from stochabs_nb.core.coerce import NumericalRangeError

    stub = types.SimpleNamespace(f=lambda c, u: np.array([np.nan, 0.0]))
    with pytest.raises(NumericalRangeError, match="not finite"):
        B._residual_bound(stub, np.eye(2), np.zeros(2), np.zeros(1), 1.0, 1.0)
    ok = types.SimpleNamespace(f=lambda c, u: np.array([3.0, 4.0]))
    assert B._residual_bound(ok, np.eye(2), np.zeros(2), np.zeros(1), 1.0, 0.0) == pytest.approx(5.0, rel=1e-9)
