"""The helpers that now serve two places each (one implementation per primitive): the metadata checks shared by
saved models and model stores, the box arrays' kernel order, the re-export lists built from their modules."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from stochabs_nb.abstraction import _storecheck, model as M
from stochabs_nb.abstraction._store import _META_KEYS


class _Bad(Exception):
    pass


def _bad(msg):
    return _Bad(msg)


def test_need_meta_is_the_store_keys_without_the_optional_flag():
    # the list a saved model must hold, written out independently of how model.py derives it
    need = "toolkit_version system_fingerprint grid_fingerprint domain_kind eta tau mu successors_mode"
    assert M._NEED_META == tuple(f"{need} max_integration_error build_time_s memory_bytes".split())
    assert set(_META_KEYS) - set(M._NEED_META) == {"integration_error_rigorous"}


@pytest.mark.parametrize(
    "value, kw, match",
    [
        (True, {}, "not a number"),
        ("1.0", {}, "not a number"),
        (10**400, {}, "not a float64 number"),
        (0.0, {"positive": True}, "not a positive number"),
        (float("inf"), {}, "not finite"),
        (-1.0, {"nonnegative": True}, "not a non-negative number"),
        (None, {}, "not a number"),
    ],
)
def test_meta_number_refuses(value, kw, match):
    with pytest.raises(_Bad, match=f"^eta.*{match}"):
        M._meta_number(value, "eta", _bad, **kw)


def test_meta_number_accepts():
    assert M._meta_number(3, "eta", _bad, positive=True) == 3.0
    assert M._meta_number(None, "mu", _bad, optional=True) is None
    assert M._meta_number(float("inf"), "max_integration_error", _bad, nonnegative=True, finite=False) == np.inf


def _attrs(**over):
    at = {
        "system_fingerprint": "s",
        "grid_fingerprint": "g",
        "domain_kind": "Box",
        "store_id": "i",
        "eta": 0.5,
        "tau": 0.1,
        "mu": None,
        "max_integration_error": 0.0,
        "build_time_s": 1.0,
        "memory_bytes": 10,
        "chunk_states": 1,
        "n_chunks": 1,
        "n_states": 9,
        "n_inputs": 1,
    }
    at.update(over)
    return at


_BOXES = np.array([[[0.0, 0.0], [1.0, 1.0]]])  # one box [0, 1]^2: a 3 x 3 lattice at eta = 0.5
_INPUTS = np.zeros((1, 1))


def test_store_check_meta_uses_the_shared_checks():
    eta, kind = _storecheck.check_meta(_attrs(), _BOXES, _INPUTS, 9, _bad)
    assert (eta, kind) == (0.5, "Box")
    # an attribute beyond float64 is the store's own error (it escaped as OverflowError before the checks were shared)
    with pytest.raises(_Bad, match="attribute eta = .* is not a float64 number"):
        _storecheck.check_meta(_attrs(eta=10**400), _BOXES, _INPUTS, 9, _bad)
    with pytest.raises(_Bad, match="attribute tau = 0.0 is not a positive number"):
        _storecheck.check_meta(_attrs(tau=0), _BOXES, _INPUTS, 9, _bad)
    with pytest.raises(_Bad, match="^domain_boxes .* is not a float64"):
        _storecheck.check_meta(_attrs(), _BOXES.astype(np.float32), _INPUTS, 9, _bad)
    with pytest.raises(_Bad, match="^inputs .* is not a finite float64"):
        _storecheck.check_meta(_attrs(), _BOXES, np.full((1, 1), np.nan), 9, _bad)
    with pytest.raises(_Bad, match="successors have 8 rows"):
        _storecheck.check_meta(_attrs(), _BOXES, _INPUTS, 8, _bad)


def test_box_args_follow_the_strategy_check_kernel():
    from stochabs_nb._kernels import games_boxes as KB
    from stochabs_nb.synthesis._box_args import BOX_FIELDS, box_args

    params = list(inspect.signature(KB.box_check_strategy.py_func).parameters)
    i = params.index("succ") + 1
    assert tuple(params[i : i + len(BOX_FIELDS)]) == BOX_FIELDS
    b = {k: object() for k in reversed(BOX_FIELDS)}  # insertion order must not matter
    assert [id(x) for x in box_args(b)] == [id(b[k]) for k in BOX_FIELDS]


def test_reexport_lists_keep_their_names_and_order():
    from stochabs_nb.guarantees import lemmas
    from stochabs_nb.sets import intervals

    lem = "markov_bound lemma2_probability lemma2_min_inflation hessian_trace_sup AlphaResult lemma6_alpha"
    lem += " Lemma6Bound lemma6_bound lemma6_probability_for_inflation lemma6_min_inflation precision_bisim_cond200"
    lem += " precision_bisim_cond0 BisimulationFunction lemma5_bisimulation_function lemma5_bound lemma5_min_inflation"
    assert lemmas.__all__ == (lem + " bisect_monotone").split()
    ivl = "Interval Taylor IntervalDomainError TRANSCENDENTAL_ULPS sqrt exp log sin cos tan tanh arctan iabs minimum"
    assert (
        intervals.__all__
        == (ivl + " maximum pow_int pow_real hull intersection width midpoint stack apply as_interval").split()
    )
    for mod in (lemmas, intervals):
        assert all(hasattr(mod, n) for n in mod.__all__)
