"""The one coercion layer (stochabs_nb.core.coerce) and the one budget check (stochabs_nb.core.memory)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hostile import EXTREME_FLOATS, JUNK_SCALARS, junk_arrays, junk_scalars, run_isolated
from stochabs_nb.core import coerce as c
from stochabs_nb.core import memory as mem

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True, database=None)


@pytest.mark.parametrize("value", JUNK_SCALARS, ids=lambda v: type(v).__name__)
def test_real_refuses_junk_naming_the_parameter(value):
    with pytest.raises(c.InputError, match="eta"):
        c.real("eta", value)


@pytest.mark.parametrize("value", [0.1, 3, np.float32(0.5), np.int64(7), np.array(0.25), [0.5], np.array([2.0])])
def test_real_accepts_one_real_number(value):
    x = c.real("eta", value)
    assert type(x) is float and x == float(np.asarray(value).reshape(-1)[0])


def test_real_bounds_and_flags():
    assert c.real("tau", None, allow_none=True) is None
    assert c.real("budget", float("inf"), finite=False) == math.inf
    with pytest.raises(c.InputError, match="NaN"):
        c.real("budget", float("nan"), finite=False)
    with pytest.raises(c.InputError, match="tau must be positive, got 0"):
        c.real("tau", 0.0, positive=True)
    with pytest.raises(c.InputError, match="at most 1"):
        c.real("p", 1.5, high=1.0)
    with pytest.raises(c.InputError, match="Try a smaller one"):
        c.real("p", "x", hint="Try a smaller one.")
    for x in EXTREME_FLOATS:
        assert c.real("x", x) == x


def test_real_refuses_huge_python_int():
    with pytest.raises(c.InputError, match="n_paths"):
        c.real("n_paths", 10**400)


@SETTINGS
@given(junk_scalars())
def test_real_property(value):
    try:
        x = c.real("mu", value, positive=True)
    except c.InputError as exc:
        assert "mu" in str(exc)
    else:
        assert isinstance(x, float) and math.isfinite(x) and x > 0


@pytest.mark.parametrize("value", [2, np.int32(2), 2.0, np.array([2])])
def test_integer_accepts(value):
    assert c.integer("n", value) == 2 and type(c.integer("n", value)) is int


@pytest.mark.parametrize("value", [2.7, float("nan"), float("inf"), True, "2", None, 2j, [1, 2]])
def test_integer_refuses(value):
    with pytest.raises(c.InputError, match="n_paths"):
        c.integer("n_paths", value, low=1)


def test_integer_bounds():
    with pytest.raises(c.InputError, match="at least 1, got 0"):
        c.integer("n_paths", 0, low=1)
    assert c.integer("seed", 2**64 - 1, low=0, high=2**64 - 1) == 2**64 - 1


@SETTINGS
@given(junk_arrays())
def test_real_array_property(value):
    try:
        a = c.real_array("A", value, ndim=2)
    except c.InputError as exc:
        assert "A" in str(exc)
    else:
        assert a.dtype == np.float64 and a.ndim == 2 and a.size > 0 and np.all(np.isfinite(a))


def test_real_array_never_drops_imaginary_parts():
    with pytest.raises(c.InputError, match="complex"):
        c.real_array("P", np.eye(2) + 0j)
    with pytest.raises(c.InputError, match="complex"):
        c.real_array("lo", [1j, 2.0])


def test_real_array_shape_copy_and_size():
    src = np.ones((2, 3))
    out = c.real_array("B", src, shape=(2, None))
    assert out is not src and out.flags.writeable
    with pytest.raises(c.InputError, match=r"B must have shape \(3, any\)"):
        c.real_array("B", src, shape=(3, None))
    with pytest.raises(c.InputError, match="more than the 4 allowed"):
        c.real_array("B", src, max_size=4)
    with pytest.raises(c.InputError, match="not be empty"):
        c.real_array("lo", [])
    assert c.real_array("lo", [], allow_empty=True).shape == (0,)
    with pytest.raises(c.InputError, match=r"finite, got nan at index \(1,\)"):
        c.real_array("x0", [0.0, float("nan")])
    with pytest.raises(c.InputError, match="rectangular"):
        c.real_array("A", [[1.0, 2.0], [3.0]])
    with pytest.raises(c.InputError, match="boolean"):
        c.real_array("A", np.array([True]))


def test_int_array():
    assert c.int_array("succ", [1, 2.0]).tolist() == [1, 2]
    with pytest.raises(c.InputError, match=">= -1"):
        c.int_array("succ", [-7], low=-1)
    with pytest.raises(c.InputError, match="non-integral"):
        c.int_array("succ", [1.5])
    with pytest.raises(c.InputError, match="int32"):
        c.int_array("succ", [2**40], dtype=np.int32)


def test_choice_and_boolean():
    assert c.choice("successors", "all", ("nearest", "all")) == "all"
    with pytest.raises(c.InputError, match="successors must be one of 'nearest', 'all'"):
        c.choice("successors", "some", ("nearest", "all"))
    with pytest.raises(c.InputError, match="successors"):
        c.choice("successors", ["all"], ("nearest", "all"))  # unhashable
    for arr in (np.array(["all"]), np.array(["all", "nearest"]), np.zeros(3)):
        with pytest.raises(c.InputError, match="successors"):
            c.choice("successors", arr, ("nearest", "all"))
    assert c.boolean("store_fine", np.bool_(True)) is True
    with pytest.raises(c.InputError, match="store_fine"):
        c.boolean("store_fine", 1)


@pytest.mark.parametrize(
    "boom",
    [lambda: math.exp(1e300), lambda: 1 / 0, lambda: np.linalg.inv(np.zeros((2, 2)))],
    ids=["overflow", "zerodiv", "linalg"],
)
def test_numeric_turns_arithmetic_errors_into_value_errors(boom):
    with pytest.raises(c.NumericalRangeError, match="the moment bound h cannot be computed"):
        with c.numeric("the moment bound h"):
            boom()
    assert issubclass(c.NumericalRangeError, ValueError)


def test_numeric_lets_other_errors_through():
    with pytest.raises(KeyError):
        with c.numeric("x"):
            raise KeyError("k")


def test_budget_is_capped_at_available_memory():
    avail = mem.available_memory()
    assert 0 < avail <= mem.physical_memory()
    assert mem.budget(10**30) <= avail
    assert mem.budget(1 << 20) == 1 << 20
    assert 0 < mem.budget(None, fraction=0.5) <= avail
    for bad in (0, -5, "1GB", float("nan"), 1j):
        with pytest.raises(ValueError, match="memory_budget"):
            mem.budget(bad)


def test_require_refuses_before_allocating():
    assert mem.require(100, "x", 1000) == 100
    with pytest.raises(mem.MemoryBudgetError, match=r"the grid would need about .* PiB.*Use eta >= 0.1"):
        mem.require(1e20, "the grid", 1 << 30, suggestion="Use eta >= 0.1.")
    with pytest.raises(mem.MemoryBudgetError):
        mem.require(float("nan"), "the grid", 1 << 30)
    assert mem.format_bytes(1536) == "1.5 KiB" and mem.format_bytes(3) == "3 B"
    assert mem.format_bytes(1e308) == "1e+308 B" and mem.format_bytes(5 * 2**50) == "5.0 PiB"
    assert mem.format_bytes(float("inf")) == "more bytes than a float can count"


def test_memory_limit_helper_makes_large_allocations_fail():
    """The RLIMIT_AS harness the memory-refusal tests rely on: after limit_memory(), 2 GiB cannot be allocated."""
    r = run_isolated(
        """
        import numpy as np
        limit_memory()
        try:
            np.ones(2**28)
            print("allocated")
        except MemoryError:
            print("refused")
        """,
        address_space=256 << 20,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "refused"


def test_exceptions_are_exported_from_the_package_root():
    import stochabs_nb

    assert stochabs_nb.InputError is c.InputError
    assert stochabs_nb.MemoryBudgetError is mem.MemoryBudgetError
    assert stochabs_nb.NumericalRangeError is c.NumericalRangeError
    from stochabs_nb.abstraction import MemoryBudgetError

    assert MemoryBudgetError is mem.MemoryBudgetError


@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(st.floats(allow_nan=False, allow_infinity=False))
def test_real_roundtrip_of_every_finite_float(x):
    assert c.real("x", x) == x


def test_check_skips_the_probe_for_small_sizes_only(monkeypatch):
    calls = []
    real_probe = mem.available_memory
    monkeypatch.setattr(mem, "available_memory", lambda: calls.append(1) or real_probe())
    assert mem.check(1024, "a small array") == 1024 and calls == []
    assert mem.check(mem.SMALL_BYTES + 1, "a larger array") == mem.SMALL_BYTES + 1 and calls
    with pytest.raises(mem.MemoryBudgetError, match="a small array"):
        mem.check(1024, "a small array", memory_budget=100)  # a user budget is always checked
    with pytest.raises(mem.MemoryBudgetError):
        mem.check(1e30, "everything")
