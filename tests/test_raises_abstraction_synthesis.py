"""The exceptions documented in the ``Raises`` sections of the abstraction and synthesis entry points.

Each refusal is checked for its documented class (``InputError``, ``NumericalRangeError``, ``MemoryBudgetError``,
``SpecError``, ``StoreError``) and its message; all on a 9-state model, so the file runs in seconds.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from stochabs_nb.abstraction import abstract
from stochabs_nb.abstraction.chunked import default_chunk_states, to_zarr
from stochabs_nb.abstraction.distributed import abstract_distributed, block_memory
from stochabs_nb.core.coerce import InputError, NumericalRangeError
from stochabs_nb.core.memory import MemoryBudgetError
from stochabs_nb.sets import Box
from stochabs_nb.synthesis import (
    SpecError,
    occurring_letters,
    parse,
    refine_abstract_run,
    refine_feedback_tables,
    synthesize,
    translate,
    warm_up,
)
from stochabs_nb.synthesis.distributed import synthesize_distributed
from stochabs_nb.synthesis.spec import label_letters
from stochabs_nb.systems import LinearSystem

pytest.importorskip("spot")


def _toy(a=-1.0):
    return LinearSystem(
        np.array([[a]]), np.array([[1.0]]), [0.05 * np.eye(1)], U=Box([-1.0], [1.0]), D=Box([-1.0], [1.0]), name="toy"
    )


@pytest.fixture(scope="module")
def toy():
    return _toy()


@pytest.fixture(scope="module")
def model(toy):
    return abstract(toy, 0.1, 0.25, 0.5, progress=False)


@pytest.fixture(scope="module")
def controller(model):
    return synthesize(model, "G Z", {"Z": Box([-0.5], [0.5])})


# -- abstract -----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"eta": "0.25"}, "eta"),
        ({"eta": 3.0}, r"exceeds span\(D\)"),
        ({"mu": 5.0}, r"exceeds span\(U\)"),
        ({"mu": None}, "give the input quantisation mu"),
        ({"successors": "some"}, "successors"),
        ({"relation": "dense", "successors": "all"}, "relation"),
        ({"rtol": 0.3}, "rtol"),
        ({"keep_flow": "yes"}, "keep_flow"),
        ({"inputs": [[0.0], [2.0]]}, "not in U"),
        ({"store": "somewhere"}, "executor="),
    ],
)
def test_abstract_input_error(toy, kwargs, match):
    args = {"tau": 0.1, "eta": 0.25, "mu": 0.5, **kwargs}
    with pytest.raises(InputError, match=match):
        abstract(toy, progress=False, **args)


def test_abstract_system_input_error():
    with pytest.raises(InputError, match="system must be a LinearSystem or NonlinearSystem"):
        abstract("toy", 0.1, 0.25, 0.5)


@pytest.mark.parametrize("tau", [1e259, 710.0])
def test_abstract_numerical_range_error(tau):
    with pytest.raises(NumericalRangeError, match=r"tau=\S+ cannot be computed in floating point"):
        abstract(_toy(1.0), tau, 0.5, 0.5, progress=False)


def test_abstract_memory_budget_error(toy):
    with pytest.raises(MemoryBudgetError, match=r"eta >= ([0-9.e-]+) fits"):
        abstract(toy, 0.1, 1e-4, 0.5, memory_budget=100_000, progress=False)


# -- chunked / distributed: refusals before any store or cluster is touched -----------------------------------------
def test_chunked_and_distributed_input_errors(model, tmp_path):
    with pytest.raises(InputError, match="n_inputs"):
        default_chunk_states(0)
    with pytest.raises(InputError, match="n_states_block"):
        block_memory(-1, 3, 2, True, "nearest")
    with pytest.raises(InputError, match="successors"):
        block_memory(10, 3, 2, True, "some")
    with pytest.raises(InputError, match="linear"):
        block_memory(10, 3, 2, "yes", "all")
    assert block_memory(10, 3, 2, True, "nearest") == 10 * 3 * 4 * 2 + (1 << 22)
    with pytest.raises(InputError, match="model must be a SymbolicModel or ChunkedModel"):
        to_zarr(object(), tmp_path / "m.zarr")
    with pytest.raises(InputError, match="overwrite"):
        to_zarr(model, tmp_path / "m.zarr", overwrite="yes")
    with pytest.raises(InputError, match="relation='csr'"):
        abstract_distributed(_toy(), 0.1, 0.25, 0.5, "all", client=None, store=tmp_path / "d.zarr", relation="csr")
    with pytest.raises(InputError, match="retries"):
        abstract_distributed(_toy(), 0.1, 0.25, 0.5, client=None, store=tmp_path / "d.zarr", retries=-1)


def test_open_zarr_refusals(tmp_path):
    pytest.importorskip("zarr")
    from stochabs_nb.abstraction.chunked import StoreError, open_zarr

    with pytest.raises(InputError, match="verify"):
        open_zarr(tmp_path / "none.zarr", verify="yes")
    with pytest.raises(StoreError, match="is not a Zarr model store|not a stochabs_nb model store"):
        open_zarr(tmp_path / "none.zarr")


# -- synthesis ------------------------------------------------------------------------------------------------------
def test_synthesize_refusals(model, toy):
    Z = {"Z": Box([-0.5], [0.5])}
    with pytest.raises(InputError, match="memory_budget"):
        synthesize(model, "G Z", Z, memory_budget="lots")
    with pytest.raises(InputError, match="progress must be None, True, False or a callable"):
        synthesize(model, "G Z", Z, progress="loud")
    with pytest.raises(SpecError, match="labels must be a mapping"):
        synthesize(model, "G Z", [("Z", Box([-0.5], [0.5]))])
    with pytest.raises(SpecError, match="Spot could not parse"):
        synthesize(model, "G (Z", Z)
    with pytest.raises(SpecError, match="Unknown semantics"):
        synthesize(model, "G Z", Z, semantics="fair")
    with pytest.raises(SpecError, match="another system"):
        synthesize(model, "G Z", Z, system=_toy(-2.0))
    with pytest.raises(MemoryBudgetError, match="over the memory budget"):
        synthesize(model, "G Z", Z, memory_budget=64)
    with pytest.raises(SpecError, match="Zarr-backed model"):
        synthesize_distributed(model, "G Z", Z, client=None)


def test_spec_refusals(model):
    with pytest.raises(SpecError, match="non-empty LTL string"):
        parse("  ", [])
    with pytest.raises(SpecError, match="Spot could not parse"):
        parse("F (a", ["a"])
    with pytest.raises(SpecError, match="label_names must be an iterable"):
        parse("F a", "a")
    with pytest.raises(InputError, match="letters must hold values <= 1"):
        translate("F a", letters=[3])
    with pytest.raises(SpecError, match="strictly increasing"):
        translate('F "a" & G "b"', letters=[2, 1])
    with pytest.raises(InputError, match="memory_budget"):
        translate("F a", memory_budget="x")
    with pytest.raises(InputError, match="n_aps"):
        occurring_letters([0, 1], 63)
    with pytest.raises(SpecError, match=r"letter must hold letters in \[0, 3\]"):
        occurring_letters(np.array([5]), 2)
    with pytest.raises(SpecError, match="model must be a SymbolicModel"):
        label_letters(object(), ["a"], {"a": Box([0.0], [1.0])})
    with pytest.raises(SpecError, match="no label"):
        label_letters(model, ["a"], {})
    with pytest.raises(SpecError, match="semantics must be"):
        warm_up(5)


# -- refinements ----------------------------------------------------------------------------------------------------
def test_refine_abstract_run_refusals(controller):
    win = np.flatnonzero(controller.initial_winning)
    x0 = controller.model.grid.points(win[:1])[0]
    r = refine_abstract_run(controller, x0, 3)
    assert r.states.shape == (4,) and np.all(controller.initial_winning[r.states])
    for steps in (-1, 2.5, "3"):
        with pytest.raises(InputError, match="steps"):
            refine_abstract_run(controller, x0, steps)
    with pytest.raises(ValueError, match="not in the winning region"):
        refine_abstract_run(controller, [1.0], 3)
    with pytest.raises(ValueError, match="coordinates"):
        refine_abstract_run(controller, [0.0, 0.0], 3)
    with pytest.raises(InputError, match="controller must be a Controller"):
        refine_abstract_run(object(), x0, 3)


def _fake(controller, **over):
    d = {k: getattr(controller, k) for k in ("model", "strategy", "aut_delta", "letter_of_state", "aut_init")}
    d.update(over)
    return SimpleNamespace(**d)


def test_refine_feedback_tables_refusals(controller):
    t = refine_feedback_tables(controller)
    assert t.strategy_flat.size == controller.strategy.size
    assert np.array_equal(refine_feedback_tables(_fake(controller)).strategy_flat, t.strategy_flat)
    n_aut, N = controller.strategy.shape
    k = controller.model.n_inputs
    bad = [
        ({"strategy": np.zeros((n_aut, N + 1), np.int32)}, "strategy has"),
        ({"strategy": np.full((n_aut, N), k, np.int32)}, "strategy holds values"),
        ({"strategy": np.zeros((n_aut, N), np.float64)}, "strategy has dtype"),
        ({"letter_of_state": np.zeros(N - 1, np.int32)}, "letter_of_state has shape"),
        ({"letter_of_state": np.full(N, controller.aut_delta.shape[1], np.int32)}, "letter_of_state holds values"),
        ({"aut_delta": np.full(controller.aut_delta.shape, n_aut, np.int32)}, "aut_delta holds values"),
        ({"aut_delta": np.zeros(3, np.int32)}, "aut_delta has shape"),
        ({"aut_init": n_aut}, "aut_init"),
        ({"aut_init": True}, "aut_init"),
    ]
    for over, match in bad:
        with pytest.raises(InputError, match=match):
            refine_feedback_tables(_fake(controller, **over))
    with pytest.raises(InputError, match="controller must be a Controller"):
        refine_feedback_tables(object())
