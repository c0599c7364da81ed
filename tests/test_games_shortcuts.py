"""The pruned game solver (issue 12) against the general one: the same winning sets, strategies and losing causes.

What changed, and what each comparison covers:

- ``_Game.zielonka`` skips the attractor of a subgame of one priority (the attractor of the whole subgame is the
  subgame, so the textbook loop returns at once); ``_Game.shortcuts = False`` runs every attractor;
- the deterministic attractors (``attr0_det``, ``attr1_det``) do not expand a vertex whose predecessors lie only in
  automaton layers with nothing left to attract (the previous kernels: ``tests/reference_games_det.py``), and the
  predecessor lists leave out the pairs of states without a consistent automaton state;
- on successor boxes, ``box_attr0_rest`` gives no counter to, and does not search for, such layers, and
  ``box_choose_stay`` counts a group's box once per automaton state (compared with the CSR game of the same rows,
  which runs the unchanged CSR kernels, every attractor of the recursion).

On seeded random models (deterministic, explicit CSR and successor boxes) and formulas of every class (safety, reach,
until, weak/obligation, Büchi, co-Büchi, parity), the solved game must equal the general path's bit for bit, and the
strategy must win from every winning vertex on the finite model (``reference_synthesis.check_strategy``: closure of
the winning region, no odd cycle; for reach, following the strategy reaches the target within ``|V0|`` steps).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from stochabs_nb import synthesis as S
from stochabs_nb.sets import Box
from stochabs_nb._kernels import games as K
from stochabs_nb.synthesis.games import _Game
from stochabs_nb.synthesis.spec import label_letters, occurring_letters, parse, translate

import reference_games_det as RD  # noqa: E402
import reference_synthesis as R  # noqa: E402
from test_games_boxes import BoxModel, random_boxes, random_grid  # noqa: E402
from test_games_boxes import random_labels as box_labels  # noqa: E402
from test_games_speed_equivalence import CSR_KINDS, FakeModel, random_csr, random_labels  # noqa: E402

spot = pytest.importorskip("spot")

SPECS = {
    "safety": "G a",
    "reach": "F a",
    "until": "a U b",
    "reach-avoid": "!b U a",
    "weak-obligation": "G a | F b",
    "weak-until-stay": "a U (b & G a)",
    "co-buchi": "F G a & G !b",
    "buchi": "G F a & G !b",
    "parity": "(G F a -> G F b) & (F G c | G F !a)",
}
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True, database=None)


class GeneralGame(_Game):
    """The general path: every attractor of the textbook recursion, the previous (unpruned) deterministic kernels
    on predecessor lists over every pair."""

    shortcuts = False

    def __init__(self, model, letter, aut, semantics, **kw):
        super().__init__(model, letter, aut, semantics, **kw)
        if semantics == "deterministic":
            self.pred_indptr, self.pred_pairs = RD.pred_lists_all(self.succ, self.N)

    def attr(self, player, alive0, alive1, target):
        if self.semantics != "deterministic":
            return super().attr(player, alive0, alive1, target)
        self.n_attractors += 1
        args = (self.succ, self.letter, self.delta, self.pred_indptr, self.pred_pairs, self.inv_indptr, self.inv_q)
        if player == 0:
            return RD.attr0_det(alive0, target, self.strat, *args, self.N, self.M), None
        return RD.attr1_det(alive0, target, *args, self.N, self.M), None


def general(model, spec, labels, semantics, csr_model=None):
    """The general path's ``(winning, doomed, strategy)`` of the game ``synthesize`` solves (the same letters and
    automaton table over the occurring letters)."""
    aps = tuple(k for k in labels)
    f = parse(spec, labels.keys())
    f_aps = {a.ap_name() for a in spot.atomic_prop_collect(f)}
    aps = tuple(a for a in aps if a in f_aps)
    m = csr_model if csr_model is not None else model
    letter = label_letters(m, aps, {a: labels[a] for a in aps})
    occ, idx = occurring_letters(letter, len(aps))
    aut = translate(str(f), aps)
    aut = replace(aut, delta=np.ascontiguousarray(aut.delta[:, occ]), letters=occ)
    g = GeneralGame(m, idx, aut, semantics)
    win, doomed = g.solve()
    return win.reshape(aut.n_aut, -1) != 0, doomed.reshape(aut.n_aut, -1) != 0, g.strat.reshape(aut.n_aut, -1)


def reach_walk(c, post_none=True):
    """Deterministic reach: from every winning vertex, the strategy reaches an even-priority automaton state that
    is the accepting sink within ``|V0|`` steps (the attractor's rank decreases)."""
    succ = np.asarray(c.model.successors)
    delta, letter, pr = np.asarray(c.aut_delta), np.asarray(c.letter_of_state), np.asarray(c.priority)
    A, N = c.winning.shape
    for q, x in zip(*np.nonzero(c.winning)):
        for _ in range(A * N + 1):
            if pr[q] % 2 == 0:
                break
            u = int(c.strategy[q, x])
            x = int(succ[x, u])
            q = int(delta[q, letter[x]])
            assert q >= 0 and c.winning[q, x]
        else:
            raise AssertionError("the strategy does not reach the target")


def check(c, ref, post):
    win, doomed, strat = ref
    np.testing.assert_array_equal(c.winning, win)
    np.testing.assert_array_equal(c.strategy, strat)
    np.testing.assert_array_equal(c.losing_cause == 1, doomed & (c.losing_cause >= 0))
    letter, delta, pr = (np.asarray(a) for a in (c.letter_of_state, c.aut_delta, c.priority))
    succ = np.asarray(c.model.successors)
    assert not R.check_strategy(succ, post, letter, delta, pr, c.strategy, c.winning)
    assert np.all((c.strategy >= 0) == c.winning)


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), cls=st.sampled_from(sorted(SPECS)), kind=st.sampled_from(["det", "csr"]))
def test_random_csr_and_det_games_as_general_path(seed, cls, kind):
    rng = np.random.default_rng(seed)
    spec = SPECS[cls]
    aps = [a for a in "abc" if a in spec]
    n, M = int(rng.integers(3, 26)), int(rng.integers(1, 4))
    succ, indptr, indices = random_csr(rng, n, M, **CSR_KINDS[seed % (len(CSR_KINDS) - 1)])  # no empty rows
    m = FakeModel(n, succ, indptr, indices)
    labels = random_labels(rng, n, aps)
    sem = "deterministic" if kind == "det" else "game"
    c = S.synthesize(m, spec, labels, semantics=sem)
    check(c, general(m, spec, labels, sem), None if kind == "det" else (m.post_indptr, m.post_indices))
    if kind == "det" and cls == "reach":
        reach_walk(c)


@SETTINGS
@given(
    seed=st.integers(0, 2**31 - 1),
    cls=st.sampled_from(sorted(SPECS)),
    dim=st.sampled_from([1, 2, 3]),
    union=st.booleans(),
)
def test_random_box_games_as_general_csr_path(seed, cls, dim, union):
    rng = np.random.default_rng(seed)
    grid = random_grid(rng, dim, union)
    M = int(rng.integers(2, 4))
    boxes = random_boxes(rng, grid, M, int(rng.integers(1, 4)))
    spec = SPECS[cls]
    labels = box_labels(rng, grid, [a for a in "abc" if a in spec])
    mb, mc = BoxModel(boxes, csr=False), BoxModel(boxes, csr=True)
    c = S.synthesize(mb, spec, labels)
    check(c, general(mb, spec, labels, "game", csr_model=mc), (mc.post_indptr, mc.post_indices))


def test_shortcut_skips_attractors_and_is_not_vacuous():
    """The shortcut really skips attractors (fewer than the general path) on a reach and a safety game whose
    strategies use several inputs; and the pruned kernels equal the previous ones on subgames that have a layer
    fully in the target (the case they prune)."""
    rng = np.random.default_rng(7)
    n, M = 40, 3
    succ, indptr, indices = random_csr(rng, n, M, **CSR_KINDS[0])
    m = FakeModel(n, succ, indptr, indices)
    for spec, labels in (("G a", {"a": Box([-0.5], [30.5])}), ("F a", {"a": Box([9.5], [14.5])})):
        for sem in ("deterministic", "game"):
            c = S.synthesize(m, spec, labels, semantics=sem)
            aps = ("a",)
            letter = label_letters(m, aps, labels)
            occ, idx = occurring_letters(letter, 1)
            aut = translate(spec, aps)
            aut = replace(aut, delta=np.ascontiguousarray(aut.delta[:, occ]), letters=occ)
            g = GeneralGame(m, idx, aut, sem)
            g.solve()
            if spec == "G a":  # the subgame after the sink attractor has one priority: no further attractor
                assert c.info["n_attractors"] == 1 < g.n_attractors
            assert c.info["n_attractors"] <= g.n_attractors
            assert c.winning.any() and len(set(c.strategy[c.winning].tolist())) > 1
    # kernels: a target holding a whole layer, random subgames
    A, N = 3, n
    delta = rng.integers(-1, A, size=(A, 2)).astype(np.int32)
    delta[:, 0] = np.arange(A)
    letter = rng.integers(0, 2, size=N).astype(np.int32)
    from stochabs_nb.synthesis.games import _inverse_table

    inv_indptr, inv_q = _inverse_table(delta)
    s = np.asarray(succ, np.int32).reshape(-1)
    used = np.ones(N, np.uint8)
    pi = K.pred_count_det(s, N, used)
    pp = np.empty(pi[-1], np.int32)
    K.pred_fill_det(s, used, pi, pp)
    ri, rp = RD.pred_lists_all(s, N)
    assert np.array_equal(pi, ri) and np.array_equal(pp, rp)
    for trial in range(40):
        alive0 = (rng.random(A * N) < 0.8).astype(np.uint8)
        target = (rng.random(A * N) < 0.1).astype(np.uint8)
        target[(trial % A) * N : (trial % A + 1) * N] = 1
        args = (s, letter, delta, pi, pp, inv_indptr, inv_q)
        s1, s2 = np.full(A * N, -1, np.int32), np.full(A * N, -1, np.int32)
        assert np.array_equal(
            K.attr0_det(alive0, target, s1, *args, N, M), RD.attr0_det(alive0, target, s2, *args, N, M)
        )
        assert np.array_equal(s1, s2)
        assert np.array_equal(K.attr1_det(alive0, target, *args, N, M), RD.attr1_det(alive0, target, *args, N, M))
