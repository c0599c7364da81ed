"""Hostile input for ``abstract`` and the public functions of the abstraction package (issue 11, classes 2, 4, 5, 6).

Each public call either returns a sane model / result or raises a ValueError whose message names the parameter;
never a TypeError, OverflowError, ZeroDivisionError, LinAlgError, SystemError or MemoryError, and no large
allocation before the refusal (checked under an address-space limit in a subprocess).  The model's load/save are
tested elsewhere.
"""

from __future__ import annotations

import os
import re
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

sys.path.insert(0, os.path.dirname(__file__))

from hostile import EXTREME_FLOATS, JUNK_SCALARS, assert_clean, junk_arrays, junk_scalars, run_isolated, time_limit  # noqa: E402

from stochabs_nb.abstraction import MemoryBudgetError, SymbolicModel, abstract, estimate_memory  # noqa: E402
from stochabs_nb.abstraction import flow_points, validated_flow  # noqa: E402
from stochabs_nb.abstraction.plan import plan_build  # noqa: E402
from stochabs_nb.core.memory import available_memory  # noqa: E402
from stochabs_nb.sets import Box, FiniteSet  # noqa: E402
from stochabs_nb.studies import cases  # noqa: E402
from stochabs_nb.systems import NonlinearSystem  # noqa: E402

SETTINGS = settings(max_examples=40, deadline=None, derandomize=True, database=None)
FEW = settings(max_examples=12, deadline=None, derandomize=True, database=None)


@pytest.fixture(scope="module")
def dc():
    return cases.dc_motor().system


@pytest.fixture(scope="module")
def pend():
    return cases.pendulum().system


def _sane(m, system):
    assert isinstance(m, SymbolicModel)
    assert m.successors.shape == (m.n_states, m.n_inputs)
    assert m.successors.min() >= -1 and m.successors.max() < m.n_states
    assert np.all(np.isfinite(m.inputs)) and m.inputs.shape[1] == system.m
    assert np.isfinite(m.max_integration_error)


def _clean_build(system, *args, names, **kw):
    kw.setdefault("progress", False)
    with time_limit(60):
        res = assert_clean(abstract, system, *args, names=names, **kw)
    if not isinstance(res, ValueError):
        _sane(res, system)
    return res


def _f_raise(x, u):
    if x[0] > 1.2:
        raise ValueError("boom")
    return np.array([1.0 + 0.0 * x[1], -x[1] + u[0]])


def _f_nan(x, u):
    if x[0] > 1.2:
        return np.array([np.nan, 0.0])
    return np.array([1.0 + 0.0 * x[1], -x[1] + u[0]])


def _nl(f, name):
    return NonlinearSystem(f, n=2, m=1, U=FiniteSet([[-0.5], [0.0], [0.5]]), D=Box([-1.0, -1.0], [1.0, 1.0]), name=name)


# ------------------------------------------------------------------------------------------------
# class 6: messages that mislead
# ------------------------------------------------------------------------------------------------
def test_mu_beyond_span_of_u_names_mu_not_eta(dc):
    # before: "eta=3 exceeds span(D)=1; the paper's [D]_eta ..." (the input grid was built with the state's message)
    with pytest.raises(ValueError) as exc:
        abstract(dc, 0.01, 0.5, mu=3)
    msg = str(exc.value)
    assert msg.startswith("mu=3 exceeds span(U)=1") and "mu <= 1" in msg and "eta=3" not in msg


@pytest.mark.parametrize("value", [None, "0.1", 1j, np.nan, np.inf, True, [0.1, 0.2], -0.1, 0.0])
def test_mu_junk_names_mu(dc, value):
    with pytest.raises(ValueError, match="mu"):
        abstract(dc, 0.01, 0.5, value, progress=False)


@pytest.mark.parametrize("system", [None, 5, "dc", object(), np.eye(2)])
def test_system_that_is_not_a_system(system):
    # before: AttributeError 'NoneType' object has no attribute 'D'
    with pytest.raises(ValueError, match="system must be a LinearSystem or NonlinearSystem"):
        abstract(system, 0.01, 0.5, 0.5)


@pytest.mark.parametrize(
    "kw,name",
    [
        (dict(tau="1"), "tau"),  # before: accepted (float("1"))
        (dict(tau=True), "tau"),  # before: accepted as tau = 1.0
        (dict(tau=1j), "tau"),
        (dict(rtol=1j), "rtol"),  # before: TypeError
        (dict(rtol="x"), "rtol"),  # before: "could not convert string to float"
        (dict(chunk_size=1.5), "chunk_size"),  # before: silently int(1.5)
        (dict(chunk_size=np.nan), "chunk_size"),  # before: "cannot convert float NaN to integer"
        (dict(chunk_size="a"), "chunk_size"),
        (dict(memory_budget=-1), "memory_budget"),  # before: "over the memory budget of -0.0 MiB"
        (dict(memory_budget="a"), "memory_budget"),
        (dict(successors=["all"]), "successors"),
        (dict(progress="x"), "progress"),  # before: accepted
        (dict(keep_flow="yes"), "keep_flow"),
        (dict(inputs=np.array([[0.1 + 1j]])), "inputs"),  # before: cut to its real part
        (dict(inputs="a"), "inputs"),
        (dict(inputs=[[0.0], [np.nan]]), "inputs"),
        (dict(inputs=np.zeros((1, 1, 1))), "inputs"),
        (dict(inputs=[[0.0, 0.1]]), "inputs"),
        (dict(inputs=[[0.0], [0.9]]), "not in U"),
    ],
)
def test_bad_argument_names_it(dc, kw, name):
    args = dict(tau=0.01, eta=0.5, mu=0.5, progress=False)
    args.update(kw)
    with pytest.raises(ValueError, match=name):
        abstract(dc, **args)


# ------------------------------------------------------------------------------------------------
# class 4: extreme floats give ValueErrors naming the parameter, never Overflow/ZeroDivision/LinAlg errors
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("tau", EXTREME_FLOATS)
def test_extreme_tau_linear(dc, tau):
    # before: tau=1e259 -> "integration error ... nan ... use a larger eta" (blamed eta)
    res = _clean_build(dc, tau, 0.5, 0.5, names="tau")
    if tau >= 1e259:
        assert isinstance(res, ValueError)


@pytest.mark.parametrize("eta", EXTREME_FLOATS)
def test_extreme_eta(dc, eta):
    # before: eta=1e-320 -> OverflowError "cannot convert float infinity to integer"
    res = _clean_build(dc, 0.01, eta, 0.5, names="eta")
    if 0 < eta < 1e-3:
        assert isinstance(res, MemoryBudgetError) and "eta >=" in str(res)


@pytest.mark.parametrize("mu", EXTREME_FLOATS)
def test_extreme_mu(dc, mu):
    res = _clean_build(dc, 0.01, 0.5, mu, names="mu")
    if 0 < mu < 1e-8:
        assert isinstance(res, MemoryBudgetError) and "mu >=" in str(res)


@pytest.mark.parametrize("tau", [1.5e-47, 1e12, 1e259, 1.7976931348623157e308])
def test_extreme_tau_nonlinear(pend, tau):
    # before: tau=1e259 -> OverflowError (34, 'Numerical result out of range') in the validated set-up;
    # tau=1e12 -> every sample of the set-up and every pair ran to MAX_STEPS first (about 2 minutes)
    res = _clean_build(pend, tau, 0.5, 0.5, names="tau")  # under time_limit(60): a hang guard
    if tau > 1:
        assert isinstance(res, ValueError)


def test_huge_tau_of_linear_system_is_not_a_garbage_model(dc):
    with pytest.raises(ValueError, match="tau=1e\\+259"):
        abstract(dc, 1e259, 0.5, 0.5, progress=False)


@pytest.mark.parametrize("rtol", [5e-324, 1e-300, 1e-20])
def test_rtol_below_float_resolution_is_refused_before_integrating(pend, rtol):
    # before: accepted; every trajectory (and every sample of the set-up) ran to MAX_STEPS first (minutes)
    with time_limit(60), pytest.raises(ValueError, match="rtol=.*floating-point resolution.*Choose rtol >="):
        abstract(pend, 3.0, 0.5, 0.5, rtol=rtol, progress=False)


def test_unstable_linear_system_with_a_long_tau():
    from stochabs_nb.systems import LinearSystem

    sys_ = LinearSystem(
        np.eye(2), np.array([[0.0], [1.0]]), [0.05 * np.eye(2)], U=Box([-1], [1]), D=Box([-1, -1], [1, 1]), name="unst"
    )
    # e^(700) ~ 1e304: representable, but the rounding bound is far over the allowance: the message names tau
    with pytest.raises(ValueError, match="shorter tau"):
        abstract(sys_, 700.0, 0.5, 0.5, progress=False)
    # e^(710) overflows: refused naming tau (before: NaN successors rounded to the sink, then "use a larger eta")
    with pytest.raises(ValueError, match="tau=710"):
        abstract(sys_, 710.0, 0.5, 0.5, progress=False)


# ------------------------------------------------------------------------------------------------
# class 4/5: a drift that raises or is NaN during the integration
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("successors", ["nearest", "all"])
def test_drift_that_raises_mid_trajectory(successors):
    # before: SystemError "CPUDispatcher(<function _dp45_points_py ...>) returned a result with an exception set"
    with pytest.raises(ValueError) as exc:
        abstract(_nl(_f_raise, "raises"), 1.0, 0.1, successors=successors, progress=False)
    msg = str(exc.value)
    assert "drift" in msg and "boom" in msg and re.search(r"at x=\[1\.[23]", msg) and "u=" in msg, msg


def test_drift_that_raises_on_worker_threads_is_never_silent():
    # a drift raising on part of the points: numba drops the exception on worker threads (the pairs were left
    # unwritten); the unset statuses must still be reported, never returned as results
    sys_ = _nl(_f_raise, "raises")
    X = np.column_stack([np.linspace(-1.0, 1.0, 400), np.zeros(400)])
    with pytest.raises(ValueError, match="boom"):
        flow_points(sys_, 1.0, X, [0.0])


def test_nan_drift_names_the_state():
    with pytest.raises(ValueError, match=r"NaN/inf .*trajectory from x=\[.*\].*at x=\[1\.2"):
        abstract(_nl(_f_nan, "nan"), 1.0, 0.1, progress=False)


def test_a_kernel_stopped_by_the_drift_never_leaves_garbage(pend, monkeypatch):
    # numba stops a thread's loop where the drift raised and reports it as a SystemError (main thread) or not at
    # all (worker thread): the pairs it never wrote are reported, never rounded from np.empty
    from stochabs_nb.abstraction import nonlinear

    monkeypatch.setattr(nonlinear, "drift_lanes", lambda system: None)
    real = nonlinear._k.get_dp45_points_kernel()
    state = {"grid": False}

    def half_then_stop(f, X, U, *rest):
        if not state["grid"]:
            return real(f, X, U, *rest)
        h = X.shape[0] // 2
        # X, U | Y, ERR, STATUS, NSTEPS | INBOX: the first half written, the rest left as the kernel left them
        outs = [x[:h] for x in rest[5:9]]
        real(f, X[:h], U[:h], *rest[:5], *outs, *rest[9:13], rest[13][:h])
        raise SystemError("CPUDispatcher(...) returned a result with an exception set")

    def grid_pass(*args):
        state["grid"] = True
        try:
            return nonlinear._points(*args)
        finally:
            state["grid"] = False

    monkeypatch.setattr(nonlinear._k, "get_dp45_points_kernel", lambda: half_then_stop)
    monkeypatch.setattr(nonlinear, "_grid_adaptive", grid_pass)
    with pytest.raises(ValueError, match="inside the compiled integrator"):
        abstract(pend, 3.0, 0.2, 0.5, progress=False, chunk_size=40)


def test_a_lock_step_kernel_stopped_falls_back_to_the_adaptive_one(pend, monkeypatch):
    from stochabs_nb.abstraction import nonlinear

    def stopped(*args):
        raise SystemError("CPUDispatcher(...) returned a result with an exception set")

    monkeypatch.setattr(nonlinear, "_grid_lock_step", lambda: stopped)
    m = abstract(pend, 3.0, 0.2, 0.5, progress=False)
    _sane(m, pend)
    if m.build_stats["fixed_steps"]:
        assert m.build_stats["fallback"] == m.build_stats["pairs"]


# ------------------------------------------------------------------------------------------------
# class 2: count before allocating, budgets capped
# ------------------------------------------------------------------------------------------------
def test_tiny_mu_is_refused_without_building_the_input_grid(dc):
    # before: the 1e9-point input grid U_q was built first (the process was killed for memory)
    with time_limit(60), pytest.raises(MemoryBudgetError) as exc:
        abstract(dc, 0.01, 0.5, 1e-9, memory_budget=1 << 24)
    msg = str(exc.value)
    assert "1,000,000,001 inputs" in msg and "refused before allocating" in msg
    mu_fit = float(re.search(r"mu >= ([0-9.e+-]+) fits", msg).group(1))
    m = abstract(dc, 0.01, 0.5, mu_fit, memory_budget=1 << 24, progress=False)
    assert m.n_inputs > 1000


def test_memory_budget_is_capped_at_available_memory(dc):
    plan = plan_build(dc, 0.01, 0.5, 0.5, memory_budget=1e30)
    assert plan.budget <= available_memory()
    plan = plan_build(dc, 0.01, 0.5, 0.5, memory_budget=float("inf"))
    assert plan.budget <= available_memory()


def test_estimate_counts_the_inputs_and_the_kernels_buffers(dc, pend):
    base = estimate_memory(dc.D, 0.5, 11)
    assert estimate_memory(dc.D, 0.5, 11, input_dim=1) > base  # U_q itself
    nl = estimate_memory(pend.D, 0.5, 7, is_linear=False)
    assert estimate_memory(pend.D, 0.5, 7, is_linear=False, keep_flow=True) > nl  # the stored flow
    assert nl > 4096 * 8  # the set-up samples and the chunk work arrays


def test_refusals_come_before_allocation_under_rlimit_as():
    code = """
        import numpy as np
        from stochabs_nb.studies import cases
        from stochabs_nb.abstraction import abstract, MemoryBudgetError
        from stochabs_nb.sets import Box, BoxUnion
        from stochabs_nb.systems import LinearSystem
        dc = cases.dc_motor().system
        pend = cases.pendulum().system
        L = LinearSystem(
            np.array([[-0.3, 1.2], [-1.0, -0.4]]), np.array([[0.0], [1.0]]), [0.05 * np.eye(2)], U=Box([-1], [1]),
            D=BoxUnion([Box([-1, -1], [0, 1]), Box([0, -1], [1, 0])]), name="L-shape",
        )
        abstract(dc, 0.01, 0.5, 0.5, progress=False)  # compile the kernels with a tiny build
        limit_memory()
        cases_ = [
            (dc, 0.01, 0.5, 1e-9), (dc, 0.01, 1e-7, 0.5), (dc, 0.01, 1e-320, 0.5), (dc, 0.01, 0.5, 5e-324),
            (pend, 3.0, 0.5, 1e-9), (pend, 3.0, 1e-6, 0.5), (L, 0.1, 1e-6, 0.5), (L, 0.1, 0.1, 1e-10),
        ]
        for sys_, *args in cases_:
            try:
                abstract(sys_, *args, progress=False)
            except MemoryBudgetError as exc:
                print("refused", args, str(exc)[:60])
            else:
                print("built", args)
        try:
            np.ones(1 << 30)
        except MemoryError:
            print("limit works")
    """
    r = run_isolated(code, timeout=600, address_space=256 << 20)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.count("refused") == 8, r.stdout + r.stderr[-2000:]
    assert "limit works" in r.stdout


# ------------------------------------------------------------------------------------------------
# properties: every junk value of every argument
# ------------------------------------------------------------------------------------------------
@SETTINGS
@given(value=junk_scalars(), which=st.sampled_from(["tau", "eta", "mu", "rtol", "chunk_size", "memory_budget"]))
def test_property_junk_scalars_of_abstract(dc, value, which):
    args = dict(tau=0.01, eta=0.5, mu=0.5, progress=False, memory_budget=1 << 26)
    args[which] = value
    _clean_build(dc, names=which, **args)


@SETTINGS
@given(value=junk_arrays(max_dims=3, max_side=3))
def test_property_junk_inputs(dc, value):
    _clean_build(dc, 0.01, 0.5, inputs=value, names=("inputs", "not in U"))


@SETTINGS
@given(value=junk_scalars(), which=st.sampled_from(["tau", "eta", "mu", "rtol", "chunk_size", "memory_budget"]))
def test_property_plan_build(dc, value, which):
    args = dict(tau=0.01, eta=0.5, mu=0.5, memory_budget=1 << 26)
    args[which] = value
    with time_limit(30):
        res = assert_clean(plan_build, dc, names=which, **args)
    if not isinstance(res, ValueError):
        assert res.inputs.ndim == 2 and np.all(np.isfinite(res.inputs)) and res.budget <= available_memory()


@SETTINGS
@given(value=st.one_of(junk_scalars(), st.integers(-5, 10**30)), which=st.sampled_from(["eta", "n_inputs"]))
def test_property_estimate_memory(dc, value, which):
    args = dict(eta=0.5, n_inputs=3)
    args[which] = value
    res = assert_clean(estimate_memory, dc.D, names=which, **args)
    if not isinstance(res, ValueError):
        assert isinstance(res, int) and res > 0


@SETTINGS
@given(value=st.sampled_from(JUNK_SCALARS + EXTREME_FLOATS))
def test_property_successors_progress_keep_flow_system(dc, value):
    for which in ("successors", "progress", "keep_flow"):
        args = dict(tau=0.01, eta=0.5, mu=0.5, progress=False)
        args[which] = value
        _clean_build(dc, names=which, **args)
    with time_limit(30):
        assert isinstance(assert_clean(abstract, value, 0.01, 0.5, 0.5, names="system"), ValueError)
        assert isinstance(assert_clean(plan_build, value, 0.01, 0.5, 0.5, names="system"), ValueError)


@FEW
@given(value=junk_arrays(max_dims=3, max_side=3), which=st.sampled_from(["X", "U"]))
def test_property_flow_points(pend, value, which):
    args = dict(X=np.zeros((2, 2)), U=[0.0])
    args[which] = value
    with time_limit(60):
        res = assert_clean(flow_points, pend, 1.0, names=which, **args)
    if not isinstance(res, ValueError):
        Y, E, S, Ns = res
        assert Y.shape[1] == 2 and np.all(np.isin(S, [0, 1, 2, 3]))


@FEW
@given(
    value=st.one_of(st.sampled_from(JUNK_SCALARS), junk_arrays(max_dims=2, max_side=3)),
    which=st.sampled_from(["tau", "eta", "X", "input_index", "inputs", "rtol"]),
)
def test_property_validated_flow(pend, value, which):
    args = dict(tau=1.0, eta=0.2, X=np.zeros((2, 2)), input_index=[0, 0], inputs=[[0.0]], rtol=None)
    args[which] = value
    with time_limit(60):
        res = assert_clean(validated_flow, pend, names=which, **args)
    if not isinstance(res, ValueError):
        assert res["Y"].shape[1] == 2 and res["bound"].shape == (res["Y"].shape[0],)


@FEW
@given(value=junk_scalars(), which=st.sampled_from(["tau", "eta", "mu", "rtol"]))
def test_property_junk_scalars_of_a_nonlinear_build(pend, value, which):
    # the nonlinear path: Dormand--Prince set-up, validated plan and kernels (a small budget keeps valid
    # draws small; a valid value must give a sane model)
    args = dict(tau=1.0, eta=0.5, mu=0.5, progress=False, memory_budget=1 << 22)
    args[which] = value
    _clean_build(pend, names=which, **args)
