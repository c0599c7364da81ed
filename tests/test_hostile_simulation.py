"""Hostile input to the simulation (issue 11): simulate, simulate_inputs, gaussian_increments, domain_exits and
pipeline.Problem.

Every bad argument is a ValueError naming the parameter (never TypeError/OverflowError); the memory check comes
from the counts before anything of the size of the paths is allocated (an address-space limit proves it) and counts
the kernels' scratch buffers; budgets are capped at the available memory; a drift that raises mid-trajectory, a
drift that returns NaN and a diverging scheme are reported with the path, the step and the state (no SystemError,
no silent NaN paths); non-finite Brownian increments are refused.
"""

from __future__ import annotations

import re
from types import SimpleNamespace

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hostile import JUNK_SCALARS, assert_clean, junk_arrays, junk_scalars, run_isolated, time_limit
from stochabs_nb.core.memory import MemoryBudgetError
from stochabs_nb.grid import Grid
from stochabs_nb.pipeline import Problem
from stochabs_nb.sets import Box
from stochabs_nb.simulation import (
    FLAG_MEANING,
    domain_exits,
    estimate_memory,
    gaussian_increments,
    simulate,
    simulate_inputs,
)
from stochabs_nb.systems import LinearSystem, NonlinearSystem

SETTINGS = dict(max_examples=40, deadline=None, derandomize=True, database=None)
SMALL = 2**26  # memory budget of the property tests: a valid value that slips through runs small or is refused
TAU = 0.1


class Ctl:
    """The controller contract of :func:`simulate` on a coarse grid: input 0 everywhere, one automaton state."""

    def __init__(self, system, eta=0.5, tau=TAU):
        grid = Grid(system.D, eta)
        self.model = SimpleNamespace(grid=grid, inputs=np.array([[0.0], [0.5]]), tau=tau)
        self.strategy = np.zeros((1, grid.n_states), np.int64)
        self.letter_of_state = np.zeros(grid.n_states, np.int64)
        self.aut_delta = np.zeros((1, 1), np.int64)
        self.aut_init = 0
        self.aps = ()

    def abstract_run(self, x0, steps):
        s = int(self.model.grid.nearest(np.asarray(x0)[None])[0])
        return np.full(steps + 1, s), np.zeros(steps, np.int64), np.zeros(steps + 1, np.int64)


@pytest.fixture(scope="module")
def lin():
    A = np.array([[-1.0, 0.5], [-0.5, -1.0]])
    s = LinearSystem(A, [[0.0], [1.0]], [0.1 * np.eye(2)], U=Box([-1.0], [1.0]), D=Box([-2, -2], [2, 2]), name="lin")
    return s, Ctl(s)


X0 = np.array([0.5, -0.5])


def _raising(x, u):
    if x[0] > 0.3:
        raise ValueError("boom: the drift is undefined here")
    return np.array([x[1], -x[0] + u[0]])


def _raising_wrapped(x, u):  # a body that is not "return np.array([...])": the kernels call a copying wrapper
    if x[0] > 0.3:
        raise ValueError("boom: the drift is undefined here")
    y = np.empty(2)
    y[0] = x[1]
    y[1] = -x[0] + u[0]
    return y


def _raising_outside(x, u):  # finite on D: the row-wise (batched) drift is used, and it raises off D
    if x[0] > 2.2:
        raise ValueError("boom: the drift is undefined here")
    return np.array([x[1], -x[0] + u[0]])


def _shape_drift(x, u):  # a result of the wrong length off x[0] <= 0.3
    if x[0] > 0.3:
        return np.array([x[1], -x[0], 0.0])
    return np.array([x[1], -x[0] + u[0]])


def _callback(v):
    if v > 0.3:
        raise RuntimeError("the Python callback failed")
    return v


def _objmode_drift(x, u):  # a Python callback inside the compiled drift: its exception cannot be caught there
    with numba.objmode(y="float64"):
        y = _callback(x[0])
    return np.array([x[1], -y + u[0]])


def _nan_drift(x, u):
    return np.array([1.0, np.sqrt(0.4 - x[0])])


def _nl(f, name):
    return NonlinearSystem(f, 2, 1, U=Box([-1.0], [1.0]), D=Box([-2, -2], [2, 2]), sigmas=[0.05 * np.eye(2)], name=name)


# ------------------------------------------------------------------------------------------------ memory
def test_memory_refused_before_any_allocation_under_an_address_space_limit():
    """simulate(n_paths=10**9) used to copy x0 to every path before its check; a tiny dt used to allocate the
    kernel's 8 x n_sub x p scratch per block without counting it.  Under RLIMIT_AS = now + 256 MiB every refusal
    must come first (a MemoryError, a crash or a timeout fails)."""
    code = """
    import numpy as np
    from stochabs_nb.sets import Box
    from stochabs_nb.systems import LinearSystem
    from stochabs_nb.simulation import simulate, simulate_inputs, gaussian_increments, domain_exits
    from stochabs_nb.core.memory import MemoryBudgetError
    from test_hostile_simulation import Ctl
    s = LinearSystem([[-1.0, 0.5], [-0.5, -1.0]], [[0.0], [1.0]], [0.1 * np.eye(2)], U=Box([-1.0], [1.0]),
                     D=Box([-2, -2], [2, 2]))
    ctl = Ctl(s)
    x0 = np.array([0.5, -0.5])
    simulate(s, ctl, x0, 4, 3, seed=1)                       # warm-up: kernels loaded, threads started
    simulate(s, ctl, x0, 4, 3, "feedback", seed=1)
    simulate_inputs(s, np.zeros((2, 1)), x0, 4, 0.1, seed=1)
    gaussian_increments(1, 2, 3, 1)
    limit_memory()
    calls = [
        lambda: simulate(s, ctl, x0, 10**9, 3, seed=1),
        lambda: simulate(s, ctl, x0, 10**9, 3, "feedback", seed=1, store_fine=False),
        lambda: simulate(s, ctl, x0, 10**9, 3, seed=1, memory_budget=1e30),
        lambda: simulate(s, ctl, x0, 1, 1, seed=1, dt=1e-10, store_fine=False),   # scratch: 8 x 1e9 x 8 bytes
        lambda: simulate_inputs(s, np.zeros((3, 1)), x0, 10**9, 0.1, seed=1),
        lambda: simulate_inputs(s, np.zeros((3, 1)), x0, 1, 0.1, dt=1e-10, store_fine=False),
        lambda: gaussian_increments(1, 10**9, 1000, 2),
        lambda: domain_exits(s, ctl, x0, 10**12, 3, seed=1),
    ]
    for call in calls:
        try:
            call()
        except MemoryBudgetError as exc:
            print("REFUSED", str(exc).splitlines()[0][:160])
        else:
            print("ACCEPTED")
    print("END")
    """
    res = run_isolated(code, address_space=256 << 20, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith(("REFUSED", "ACCEPTED"))]
    assert len(lines) == 8 and all(ln.startswith("REFUSED") for ln in lines), res.stdout
    assert res.stdout.rstrip().endswith("END")


def test_scratch_buffer_is_counted(lin):
    s, ctl = lin
    small = estimate_memory(1, 1, 10**9, 2, 1, False, p=1, threads=1)
    assert small >= 8 * 8 * 10**9  # one block of 8 paths x n_sub x max(p, 1) doubles
    assert estimate_memory(1, 1, 10**9, 2, 1, False, p=2, threads=4) >= 8 * 8 * 10**9 * 2
    # 16 paths in blocks of 8 on 4 threads: two blocks' scratch at a time, not four
    assert estimate_memory(16, 1, 10, 2, 1, False, threads=4) == estimate_memory(16, 1, 10, 2, 1, False, threads=2)
    with pytest.raises(MemoryBudgetError, match="Not even one path fits"):
        simulate(s, ctl, X0, 1, 1, dt=TAU / 10**8, store_fine=False, seed=1)


def test_budget_is_capped_at_available_memory_and_proposes_a_batch_size(lin):
    s, ctl = lin
    from stochabs_nb.core.memory import available_memory

    for b in (1e30, float("inf"), 10 * available_memory()):
        with pytest.raises(MemoryBudgetError, match="available") as e:
            simulate(s, ctl, X0, 10**9, 3, seed=1, memory_budget=b)
        assert "batches of" in str(e.value)
    budget = 2**20
    with pytest.raises(MemoryBudgetError) as e:
        simulate(s, ctl, X0, 10**5, 3, seed=1, memory_budget=budget)
    k = int(re.search(r"At most (\d+) paths fit", str(e.value)).group(1))
    assert 1 <= k < 10**5
    sim = simulate(s, ctl, X0, k, 3, seed=1, memory_budget=budget)  # what it proposes does fit
    assert sim.n_paths == k
    with pytest.raises(MemoryBudgetError):
        simulate(s, ctl, X0, k + 1, 3, seed=1, memory_budget=budget)
    for bad in (-1, 0, "2GB", 1j, float("nan"), [1, 2]):
        assert_clean(simulate, s, ctl, X0, 2, 3, seed=1, memory_budget=bad, names="memory_budget")
        with pytest.raises(ValueError, match="memory_budget"):
            simulate(s, ctl, X0, 2, 3, seed=1, memory_budget=bad)


# ------------------------------------------------------------------------------------------------ non-finite
@pytest.mark.parametrize("f,x0,lim", [(_raising, 0.0, 0.3), (_raising_wrapped, 0.0, 0.3), (_raising_outside, 1.5, 2.2)])
def test_a_drift_that_raises_mid_trajectory_is_a_value_error_naming_drift_state_and_step(f, x0, lim):
    s = _nl(f, "raiser")
    x0 = np.array([x0, 1.9 if lim > 2 else 0.6])
    with pytest.raises(ValueError) as e:
        simulate_inputs(s, np.ones((6, 1)), x0, 3, TAU * 10, seed=1)
    msg = str(e.value)
    assert not isinstance(e.value, SystemError)
    assert f.__name__ in msg and "boom" in msg and "raised ValueError" in msg
    m = re.search(r"path (\d+) became non-finite at fine step (\d+) .*x = \[([^\]]*)\]", msg)
    assert m, msg
    x = np.array([float(v) for v in m.group(3).split(",")])
    assert x[0] > lim  # the state where the drift raised
    # with nonfinite="flag" the paths come back flagged (code 4), not as if fine
    sim = simulate_inputs(s, np.ones((6, 1)), x0, 3, TAU * 10, seed=1, nonfinite="flag")
    assert np.all(sim.flag_code == 4) and FLAG_MEANING[4].startswith("non-finite")
    steps = np.asarray(sim.meta["nonfinite_steps"])
    assert np.all(steps >= 0) and int(m.group(2)) == steps.min()


def test_a_python_callback_that_raises_in_the_drift_is_a_value_error():
    s = _nl(_objmode_drift, "callback")
    with pytest.raises(ValueError, match="'callback' raised") as e:
        simulate_inputs(s, np.ones((3, 1)), np.array([0.0, 0.6]), 2, 1.0, seed=1)
    assert not isinstance(e.value, SystemError) and "objmode" in str(e.value)
    with pytest.raises(ValueError, match="'callback' raised"):  # flag mode cannot trust the paths either
        simulate_inputs(s, np.ones((3, 1)), np.array([0.0, 0.6]), 2, 1.0, seed=1, nonfinite="flag")


def test_a_drift_that_raises_in_feedback_mode():
    s = _nl(_raising, "raiser")
    ctl = Ctl(s, eta=0.5, tau=1.0)
    with pytest.raises(ValueError, match="raised ValueError: boom"):
        simulate(s, ctl, np.array([0.0, 0.6]), 2, 4, "feedback", seed=3)
    with pytest.raises(ValueError, match="raised ValueError: boom"):
        simulate(s, ctl, np.array([0.0, 0.6]), 2, 4, seed=3)


def test_a_drift_returning_nan_is_reported_not_returned():
    s = _nl(_nan_drift, "sqrt")
    with pytest.raises(ValueError, match=r"returned the non-finite value .*nan") as e:
        simulate_inputs(s, np.zeros((10, 1)), np.array([0.0, 0.0]), 2, 0.5, seed=1)
    assert "_nan_drift" in str(e.value) and "fine step" in str(e.value)


def test_a_drift_of_the_wrong_length_is_reported():
    s = _nl(_shape_drift, "shape")
    with pytest.raises(ValueError, match=r"_shape_drift\(x, u\) of 'shape' returned an array of shape \(3,\)"):
        simulate_inputs(s, np.ones((6, 1)), np.array([0.0, 0.6]), 2, 1.0, seed=1)


def test_a_diverging_scheme_is_reported(lin):
    stiff = LinearSystem([[-1000.0]], [[1.0]], [0.01 * np.eye(1)], U=Box([-1.0], [1.0]), D=Box([-2], [2]))
    with pytest.raises(ValueError, match="overflowed") as e:
        simulate_inputs(stiff, np.zeros((300, 1)), np.array([1.0]), 2, 1.0, dt=1.0, seed=1)
    assert "path" in str(e.value) and "smaller dt" in str(e.value)


def test_non_finite_increments_are_refused(lin):
    s, ctl = lin
    sim = simulate_inputs(s, np.zeros((2, 1)), X0, 2, TAU, seed=1)
    dW = gaussian_increments(1, 2, 2 * sim.n_sub, 1, sim.dt)
    for bad in (np.nan, np.inf, -np.inf):
        d = dW.copy()
        d[1, 7, 0] = bad
        with pytest.raises(ValueError, match="increments must be finite"):
            simulate_inputs(s, np.zeros((2, 1)), X0, 2, TAU, seed=1, increments=d)
        with pytest.raises(ValueError, match="increments"):
            simulate(s, ctl, X0, 2, 2, seed=1, increments=d)
    for bad in (dW[:, :5], dW + 0j, "x", [[1.0]], dW.astype(bool)):
        assert_clean(simulate_inputs, s, np.zeros((2, 1)), X0, 2, TAU, seed=1, increments=bad, names="increments")
        with pytest.raises(ValueError):
            simulate_inputs(s, np.zeros((2, 1)), X0, 2, TAU, seed=1, increments=bad)
    # valid given increments still reproduce the internal draws bit for bit
    again = simulate_inputs(s, np.zeros((2, 1)), X0, 2, TAU, seed=99, increments=dW)
    assert np.array_equal(again.paths, sim.paths)


# ------------------------------------------------------------------------------------------------ coercion
BAD_COUNTS = [0, -1, 2.7, True, None, "10", 1j, np.nan, np.inf, [2, 3], np.array([1, 2])]
BAD_SEEDS = [-1, 2**64, 1.5, "1", True, 1j, np.nan, [1]]


def test_counts_seeds_and_steps_name_the_parameter(lin):
    s, ctl = lin
    for v in BAD_COUNTS:
        assert isinstance(assert_clean(simulate, s, ctl, X0, v, 3, seed=1, names="n_paths"), ValueError), v
        assert isinstance(assert_clean(simulate, s, ctl, X0, 2, v, seed=1, names="horizon"), ValueError), v
        assert isinstance(assert_clean(simulate_inputs, s, [[0.0]], X0, v, TAU, seed=1, names="n_paths"), ValueError)
        assert isinstance(assert_clean(domain_exits, s, ctl, X0, v, 3, names="n_paths"), ValueError), v
    for v in BAD_SEEDS:
        assert isinstance(assert_clean(simulate, s, ctl, X0, 2, 3, seed=v, names="seed"), ValueError), v
        assert isinstance(assert_clean(gaussian_increments, v, 2, 3, 1, names="seed"), ValueError), v
        assert isinstance(assert_clean(domain_exits, s, ctl, X0, 2, 3, seed=v, names="seed"), ValueError), v
    for v in (0.0, -0.1, np.nan, np.inf, "0.01", 1j, 5e-324, 1e-320, TAU * 2, [0.01, 0.02]):
        assert isinstance(assert_clean(simulate, s, ctl, X0, 2, 3, seed=1, dt=v, names="dt"), ValueError), v
    for v in (0.0, -1.0, np.nan, np.inf, None, "0.1", 1j, 1e300):
        assert isinstance(assert_clean(simulate_inputs, s, [[0.0]], X0, 2, v, seed=1, names=("tau", "dt")), ValueError)
    for name in ("store_fine", "noise"):
        for v in (1, 0, "yes", None, np.array([True, False])):
            assert isinstance(
                assert_clean(simulate_inputs, s, [[0.0]], X0, 2, TAU, seed=1, names=name, **{name: v}), ValueError
            )
    for name, v in (("refinement", "magic"), ("refinement", None), ("scheme", "rk4"), ("nonfinite", "ignore")):
        fn = simulate if name == "refinement" else simulate_inputs
        args = (s, ctl, X0, 2, 3) if fn is simulate else (s, [[0.0]], X0, 2, TAU)
        kw = {"refinement": v} if name == "refinement" else {name: v}
        assert isinstance(assert_clean(fn, *args, seed=1, names=name, **kw), ValueError)
    # system / controller junk
    for v in (None, "lin", 3, np.eye(2), object()):
        assert isinstance(assert_clean(simulate, v, ctl, X0, 2, 3, names="system"), ValueError)
        assert isinstance(assert_clean(simulate, s, v, X0, 2, 3, names="controller"), ValueError)
        assert isinstance(assert_clean(simulate_inputs, v, [[0.0]], X0, 2, TAU, names="system"), ValueError)


def test_astronomical_counts_are_refused_as_memory(lin):
    s, ctl = lin
    big = 10**400  # float(big) raises OverflowError: the counts are compared as floats that saturate at inf
    for fn, args, kw, name in (
        (simulate, (s, ctl, X0, big, 2), {}, "n_paths"),
        (simulate, (s, ctl, X0, 2, big), {}, "horizon"),
        (domain_exits, (s, ctl, X0, big, 2), {}, "n_paths"),
        (gaussian_increments, (1, 2, big, 1), {}, "n_steps"),
        (gaussian_increments, (1, 2, 2, 1), {"first_path": big}, "first_path"),
        (simulate, (s, ctl, X0, 2, 2), {"memory_budget": big}, "memory_budget"),
    ):
        e = assert_clean(fn, *args, names=name, **kw)
        assert isinstance(e, ValueError) and len(str(e)) < 1000, (name, str(e)[:200])
    assert estimate_memory(big, 2, 100, 2, 1) >= 2**1000


def test_x0_is_checked_without_broadcasting(lin):
    s, ctl = lin
    for v in (None, "x", [0.5], [0.5, np.nan], [0.5, 1j], [[0.5, 0.5]] * 3, [3.0, 0.0], np.zeros((2, 2, 2))):
        assert isinstance(assert_clean(simulate, s, ctl, v, 2, 3, seed=1, names="x0"), ValueError), v
    # n_paths = 10**9 with one bad x0: the x0 error, not a copy of 10**9 states first
    with pytest.raises(ValueError, match="x0"):
        simulate(s, ctl, [3.0, 0.0], 10**9, 3, seed=1)
    sim = simulate(s, ctl, np.tile(X0, (3, 1)), 3, 2, "feedback", seed=1)
    assert sim.n_paths == 3


def test_results_of_valid_inputs_are_unchanged(lin):
    s, ctl = lin
    a = simulate(s, ctl, X0, 5, 3, seed=7)
    b = simulate(s, ctl, list(X0), np.int64(5), 3.0, seed=np.uint64(7))  # integral floats, NumPy integers
    assert np.array_equal(a.paths, b.paths) and a.seed == b.seed == 7
    assert not a.flagged.any() and "nonfinite_steps" not in a.meta


def test_problem_arguments_are_coerced(lin):
    s, _ = lin
    good = dict(tau=1.0, epsilon=0.5, mu=0.5, x0=[1.0, 1.0], horizon=4, spec="F G W", labels={"W": Box([0], [1])})
    p = Problem(s, **good)
    assert p.tau == 1.0 and p.horizon == 4 and p.x0.shape == (2,)
    cases = {
        "tau": [None, 0.0, -1.0, "1", 1j, np.nan, np.inf, [1.0, 2.0], True],
        "epsilon": [0.0, -1.0, "0.5", 1j, np.nan, np.inf, True],
        "eta": [0.0, "x", 1j, np.nan, [0.1, 0.2]],
        "mu": [-0.1, "x", 1j, np.nan],
        "q": [0, 2.5, "2", True, 1j],
        "horizon": [0, -2, 2.7, None, "4", True],
        "inflation": [0.0, -1.0, "x", np.nan],
        "target": [0.0, 1.0, 1.5, -0.1, "0.9", np.nan],
        "x0": ["x", [1.0], [1.0, np.nan], [1.0, 1j], [[1.0, 1.0]]],
        "successors": ["some", 3, None],
        "finite_inputs": ["yes", 1],
        "spec": [3, ["F G W"]],
        "labels": [3, "W"],
        "certify_kwargs": [3, "x"],
        "cache": [{}, 3],
    }
    for name, values in cases.items():
        for v in values:
            kw = dict(good, **{name: v})
            assert isinstance(assert_clean(Problem, s, names=name, **kw), ValueError), (name, v)
            assert isinstance(assert_clean(p.with_, names=name, **{name: v}), ValueError), (name, v)
    for v in (None, "lin", 3):
        assert isinstance(assert_clean(Problem, v, tau=1.0, names="system"), ValueError)
    for name, v in (("n_paths", 0), ("n_paths", 2.5), ("n_paths", None), ("seed", -1), ("horizon", "3")):
        assert isinstance(assert_clean(p.simulate, names=name, **{name: v}), ValueError), (name, v)
    assert isinstance(assert_clean(p.simulate, x0="x", names="x0"), ValueError)
    assert isinstance(assert_clean(p.guarantees, "x", names="inflation"), ValueError)
    from stochabs_nb.pipeline import register_case_resolver

    for r, names in ((3, ()), (None, ()), (print, 3), (print, "pendulum"), (print, [1, 2])):
        assert isinstance(assert_clean(register_case_resolver, r, names, names=("resolve", "names")), ValueError)


def test_more_entry_points_name_the_parameter(lin):
    from stochabs_nb.pipeline import format_number, inflated_guarantees

    s, ctl = lin
    for name, v in (("n_paths", None), ("horizon", 2.5), ("n_sub", "100"), ("n", -1), ("p", 1j), ("store_fine", 1)):
        args = dict(n_paths=10, horizon=3, n_sub=100, n=2, m=1, store_fine=True, p=1)
        args[name] = v
        assert isinstance(assert_clean(estimate_memory, names=name, **args), ValueError), (name, v)
    p = Problem(s, tau=1.0, eta=0.5, x0=[1.0, 1.0], spec="F G W", labels={"W": Box([0, 0], [1, 1])})
    e = assert_clean(p.simulate, n_paths=2, nosuch=1, names="nosuch")
    assert isinstance(e, ValueError) and "store_fine" in str(e)
    d = SimpleNamespace(epsilon=0.5, tau=1.0, q=2)
    for name, v in (("radius", "x"), ("radius", -1.0), ("horizon", 0), ("horizon", None), ("target", "0.9")):
        kw = dict(radius=1.0, horizon=3, target=None)
        kw[name] = v
        assert isinstance(assert_clean(inflated_guarantees, s, None, d, names=name, **kw), ValueError), (name, v)
    assert isinstance(assert_clean(inflated_guarantees, s, None, "d", 1.0, 3, names="design_result"), ValueError)
    for v in ("abc", 1j, [1.0], object()):
        assert isinstance(assert_clean(format_number, v, names="x"), ValueError)
    assert format_number(float("nan")) == "nan" and format_number(None) == "—" and format_number(2.5) == "2.5"
    # Simulation's read-outs: a region of another dimension, junk flags
    sim = simulate(s, ctl, X0, 2, 2, seed=1)
    for v in (Box([0.0], [1.0]), [0.1, 0.2], None, "W", 3.0):
        assert isinstance(assert_clean(sim.distance, v, names="region"), ValueError), v
        assert isinstance(assert_clean(sim.left_domain_between_samples, v, names="domain"), ValueError), v
        if v is not None:  # None: the default region D
            assert isinstance(assert_clean(domain_exits, s, ctl, X0, 2, 2, v, names="region"), ValueError), v
    for v in ("yes", None, np.array([True, False]), 1):
        assert isinstance(assert_clean(sim.times, v, names="fine"), ValueError), v
        assert isinstance(assert_clean(sim.distance, s.D, v, names="fine"), ValueError), v
    assert sim.distance(s.D).shape == sim.paths.shape[:2] and sim.times(False) is sim.t_samples
    # a controller for another input dimension
    bad = Ctl(s)
    bad.model.inputs = np.zeros((3, 2))
    assert isinstance(assert_clean(simulate, s, bad, X0, 2, 3, names="controller"), ValueError)


# ------------------------------------------------------------------------------------------------ properties
@settings(**SETTINGS)
@given(v=junk_scalars(), which=st.sampled_from(["n_paths", "horizon", "seed", "dt", "memory_budget", "store_fine"]))
def test_property_simulate_scalars(lin, v, which):
    s, ctl = lin
    kw = dict(n_paths=2, horizon=2, seed=1, memory_budget=SMALL)
    kw[which] = v
    with time_limit(60):
        r = assert_clean(simulate, s, ctl, X0, names=which, **kw)
    if not isinstance(r, ValueError):
        assert np.all(np.isfinite(r.samples))


@settings(**SETTINGS)
@given(v=junk_scalars(), which=st.sampled_from(["n_paths", "tau", "seed", "dt", "noise", "memory_budget"]))
def test_property_simulate_inputs_scalars(lin, v, which):
    s, _ = lin
    kw = dict(n_paths=2, tau=TAU, seed=1, memory_budget=SMALL)
    kw[which] = v
    names = ("tau", "dt") if which == "tau" else which
    with time_limit(60):
        r = assert_clean(simulate_inputs, s, np.zeros((2, 1)), X0, names=names, **kw)
    if not isinstance(r, ValueError):
        assert np.all(np.isfinite(r.samples))


@settings(**SETTINGS)
@given(v=junk_arrays(), which=st.sampled_from(["x0", "u_seq", "increments"]))
def test_property_simulate_inputs_arrays(lin, v, which):
    s, _ = lin
    kw = dict(u_seq=np.zeros((2, 1)), x0=X0, increments=None)
    kw[which] = v
    with time_limit(60):
        r = assert_clean(
            simulate_inputs, s, kw["u_seq"], kw["x0"], 2, TAU, seed=1, increments=kw["increments"], names=which
        )
    if not isinstance(r, ValueError):
        assert np.all(np.isfinite(r.samples))


@settings(**SETTINGS)
@given(v=junk_scalars(), which=st.sampled_from(["seed", "n_paths", "n_steps", "p", "dt", "first_path"]))
def test_property_gaussian_increments(v, which):
    kw = dict(seed=1, n_paths=2, n_steps=3, p=1, dt=0.1, first_path=0, memory_budget=SMALL)
    kw[which] = v
    with time_limit(30):
        r = assert_clean(gaussian_increments, names=which, **kw)
    if not isinstance(r, ValueError):
        assert np.all(np.isfinite(r))


@settings(**SETTINGS)
@given(v=junk_scalars(), which=st.sampled_from(["n_paths", "horizon", "seed", "chunk_bytes", "dt"]))
def test_property_domain_exits(lin, v, which):
    s, ctl = lin
    kw = dict(n_paths=3, horizon=2, seed=1, chunk_bytes=2**20, memory_budget=SMALL)
    kw[which] = v
    with time_limit(60):
        r = assert_clean(domain_exits, s, ctl, X0, names=which, **kw)
    if not isinstance(r, ValueError):
        assert r.dtype == bool and r.shape == (3,)


@settings(**SETTINGS)
@given(
    v=st.one_of(junk_scalars(), junk_arrays(max_dims=2)),
    which=st.sampled_from(["tau", "epsilon", "eta", "mu", "q", "horizon", "inflation", "target", "x0"]),
)
def test_property_problem(lin, v, which):
    s, _ = lin
    kw = dict(tau=1.0, epsilon=0.5, x0=[1.0, 1.0])
    kw[which] = v
    r = assert_clean(Problem, s, names=which, **kw)
    if not isinstance(r, ValueError):
        assert isinstance(r.tau, float) and r.tau > 0


@settings(**SETTINGS)
@given(
    n_paths=st.integers(1, 10**12),
    horizon=st.integers(1, 10**6),
    budget=st.floats(1e3, 1e8),
    store_fine=st.booleans(),
)
def test_property_memory_refusal_or_result_within_budget(lin, n_paths, horizon, budget, store_fine):
    s, ctl = lin
    try:
        sim = simulate(s, ctl, X0, n_paths, horizon, seed=1, memory_budget=budget, store_fine=store_fine)
    except MemoryBudgetError as exc:
        assert "memory budget" in str(exc) and ("fit" in str(exc))
        return
    assert estimate_memory(n_paths, horizon, sim.n_sub, 2, 1, store_fine, p=1) <= budget
    assert sim.n_paths == n_paths


def test_junk_scalars_list_is_covered():
    # every fixed junk value is refused as a count (the hypothesis strategies above sample from it)
    for v in JUNK_SCALARS:
        with pytest.raises(ValueError, match="n_paths"):
            gaussian_increments(1, v, 3, 1)
