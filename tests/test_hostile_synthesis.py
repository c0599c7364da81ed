"""Hostile inputs to ``synthesize`` and the specification functions (issue 11), and the occurring-letter path.

* Every bad argument of :func:`synthesize`, :func:`safety`, :func:`reach`, :func:`reach_avoid`,
  :func:`reach_and_stay`, :func:`reach_stay_while`, :func:`sequence`, :func:`parse`, :func:`translate`,
  :func:`label_letters` and :func:`estimate_memory` raises a ValueError naming the parameter (hand-written
  cases and hypothesis properties over junk values), never a TypeError/AttributeError/RuntimeError.
* In-memory models whose arrays do not fit together (lengths, index ranges, CSR bounds) are refused before
  any kernel runs; empty models too.
* Memory: the product game is refused before it is allocated (``memory_budget``, RLIMIT_AS in a subprocess).
* Class 3 (letters that occur): the automaton table of :func:`translate` equals the full enumeration of the
  earlier version (``reference_synthesis.ref_full_table``) and ``translate(..., letters=...)`` its columns;
  ``synthesize`` gives the same winning pairs and strategies as the product game over all ``2**k`` letters
  and as the pure-Python explicit product; ``G(p0 | ... | p15)`` with 16 labels synthesises within a
  per-case time limit and wins where the equivalent one-proposition specification does.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import reference_synthesis as R  # noqa: E402
from hostile import JUNK_SCALARS, assert_clean, junk_arrays, junk_scalars, run_isolated, time_limit  # noqa: E402

from stochabs_nb import synthesis as S  # noqa: E402
from stochabs_nb.core.memory import MemoryBudgetError  # noqa: E402
from stochabs_nb.sets import Box, BoxUnion, FiniteSet  # noqa: E402
from stochabs_nb.sets.grid import Grid  # noqa: E402
from stochabs_nb.synthesis.games import _Game  # noqa: E402
from stochabs_nb.synthesis.spec import Automaton  # noqa: E402

spot = pytest.importorskip("spot")

SETTINGS = dict(max_examples=40, deadline=None, derandomize=True, database=None)


@pytest.fixture(scope="module", autouse=True)
def _kernels_loaded():
    """Compile or load the synthesis kernels once, outside the per-case time limits."""
    S.warm_up()


# ------------------------------------------------------------------------------------------
# small duck-typed models
# ------------------------------------------------------------------------------------------
class Model:
    """Grid + successors (+ optional CSR) with the attributes synthesis reads."""

    def __init__(self, grid, succ, post=None):
        self.grid = grid
        self.successors = np.asarray(succ, dtype=np.int32)
        self.n_states = grid.n_states
        self.n_inputs = self.successors.shape[1] if self.successors.ndim == 2 else 1
        self.inputs = np.linspace(-1.0, 1.0, max(self.n_inputs, 1))[:, None]
        self.system_fingerprint = "fake"
        self.tau = 0.5
        if post is None:
            self.successors_mode, self.post_indptr, self.post_indices = "nearest", None, None
        else:
            self.successors_mode = "all"
            self.post_indptr = np.asarray(post[0], np.int64)
            self.post_indices = np.asarray(post[1], np.int32)

    def region(self, region, inflate=0.0):
        return self.grid.mask(region, inflate)


def chain(n=8, game=False):
    """0 = left, 1 = right, 2 = stay (game: noisy stay {x-1, x, x+1}); -1 outside."""
    grid = Grid(Box([0.0], [float(n - 1)]), 1.0)

    def ok(s):
        return s if 0 <= s < n else -1

    succ = np.array([[ok(x - 1), ok(x + 1), x] for x in range(n)])
    if not game:
        return Model(grid, succ)
    rows = []
    for x in range(n):
        rows += [[ok(x - 1)], [ok(x + 1)], sorted({ok(x - 1), x, ok(x + 1)})]
    return Model(grid, succ, post=csr(rows))


def csr(rows):
    indptr = np.zeros(len(rows) + 1, np.int64)
    indptr[1:] = np.cumsum([len(r) for r in rows])
    return indptr, np.array([s for r in rows for s in r], np.int32)


def seg(a, b):
    return Box([a - 0.5], [b + 0.5])


GOOD = ('F "W"', {"W": seg(5, 6)})


# ------------------------------------------------------------------------------------------
# synthesize: every argument
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("junk", JUNK_SCALARS + [Box([0.0], [1.0]), {"grid": 1}], ids=repr)
def test_synthesize_junk_model(junk):
    err = assert_clean(S.synthesize, junk, *GOOD, names=("model",))
    assert isinstance(err, ValueError)


@pytest.mark.parametrize(
    "spec", [None, 1, 1j, b'F "W"', "", "   ", "((((", "F", "W U", "a[*3]", "\x00F W", np.array(["F W"]), ["F W"]]
)
def test_synthesize_junk_spec(spec):
    err = assert_clean(S.synthesize, chain(), spec, {"W": seg(5, 6)}, names=("spec", "specification"))
    assert isinstance(err, ValueError)


def test_unparsable_spec_names_the_spec_and_spots_reason():
    with pytest.raises(S.SpecError) as ei:
        S.synthesize(chain(), "F (W &", {"W": seg(5, 6)})
    msg = str(ei.value)
    assert "F (W &" in msg and ("syntax error" in msg or "missing" in msg)
    with pytest.raises(S.SpecError, match="Spot could not parse"):
        S.parse("G (", [])
    with pytest.raises(S.SpecError, match="Spot could not parse"):
        S.translate("a U")


@pytest.mark.parametrize(
    "labels",
    [
        "W",
        [("W", seg(5, 6))],
        42,
        {"W": None},
        {"W": "abc"},
        {"W": 1j},
        {"W": 3.0},
        {"W": np.array([[0.0, 1j]])},
        {"W": [[0.0, np.nan]]},
        {"W": [[0.0, 1.0], [0.0, 1.0]]},  # two dimensions, the chain has one
        {"W": FiniteSet([[5.0]])},
        {"W": Box([100.0], [101.0])},  # outside D
        {"W": Box([5.0], [5.2])},  # thinner than one cell
        {"W": object()},
        {"W": {}},
        {1: seg(5, 6)},
        {"W x": seg(5, 6)},
        {"W": seg(5, 6), "Q": seg(1, 2)},  # a label that is not in the formula
        {},  # the proposition has no label
    ],
    ids=repr,
)
def test_synthesize_junk_labels(labels):
    err = assert_clean(S.synthesize, chain(), 'F "W"', labels, names=("label",))
    assert isinstance(err, ValueError)


def test_missing_and_extra_propositions():
    with pytest.raises(S.SpecError, match="no label"):
        S.synthesize(chain(), "F a & G b", {"a": seg(1, 2)})
    with pytest.raises(S.SpecError, match="do not appear"):
        S.synthesize(chain(), "F a", {"a": seg(1, 2), "b": seg(3, 4)})


@pytest.mark.parametrize("sem", [1, 1j, None.__class__, b"game", ["game"], "gaem", "", object()], ids=repr)
def test_synthesize_junk_semantics(sem):
    err = assert_clean(S.synthesize, chain(), *GOOD, semantics=sem, names=("semantics",))
    assert isinstance(err, ValueError)


@pytest.mark.parametrize("system", ["dc-motor", 1, object(), [1, 2]], ids=repr)
def test_synthesize_junk_system(system):
    err = assert_clean(S.synthesize, chain(), *GOOD, system=system, names=("system",))
    assert isinstance(err, ValueError)


@pytest.mark.parametrize("progress", ["yes", 1, 1j, [print]], ids=repr)
def test_synthesize_junk_progress(progress):
    err = assert_clean(S.synthesize, chain(), *GOOD, progress=progress, names=("progress",))
    assert isinstance(err, ValueError)


@pytest.mark.parametrize("budget", [None, 2**60, 1e30, 10**12, float("inf")])
def test_memory_budget_capped_at_available(budget):
    c = S.synthesize(chain(), *GOOD, memory_budget=budget)
    assert c.initial_winning.all()


# None and +inf mean "no budget of my own" (capped at the available memory)
@pytest.mark.parametrize(
    "junk",
    [j for j in JUNK_SCALARS if j is not None and not (isinstance(j, float) and j == float("inf"))]
    + [0, -5, float("-inf")],
    ids=repr,
)
def test_memory_budget_junk(junk):
    err = assert_clean(S.synthesize, chain(), *GOOD, memory_budget=junk, names=("memory_budget",))
    assert isinstance(err, ValueError)


def test_memory_budget_refuses_before_allocating():
    with pytest.raises(MemoryBudgetError, match="Synthesis"):
        S.synthesize(chain(), *GOOD, memory_budget=100)
    with pytest.raises(ValueError, match="transition table"):
        S.translate("G(a | b)", ("a", "b"), memory_budget=10)


def test_memory_refusal_comes_first_under_rlimit():
    """A product of 4e6 states x 4 inputs under a 48 MiB budget: refused, not a MemoryError."""
    code = """
        import numpy as np
        from stochabs_nb import synthesis as S
        from stochabs_nb.core.memory import MemoryBudgetError
        from stochabs_nb.sets import Box
        from stochabs_nb.sets.grid import Grid
        import spot
        n = 4_000_000

        class M:
            grid = Grid(Box([0.0], [float(n - 1)]), 1.0)
            n_states, n_inputs, successors_mode, system_fingerprint = n, 4, "nearest", ""
            successors = np.zeros((n, 4), np.int32)
            post_indptr = post_indices = None
            def region(self, r, inflate=0.0):
                return self.grid.mask(r, inflate)

        m = M()
        limit_memory()
        try:
            S.synthesize(m, 'F "W" & G F "Z"', {"W": Box([0.5], [9.5]), "Z": Box([20.5], [30.5])},
                         memory_budget=48 * 2**20)
        except MemoryBudgetError as exc:
            print("REFUSED", exc)
        """
    r = run_isolated(code, timeout=240, address_space=160 * 2**20)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "REFUSED" in r.stdout and "Synthesis" in r.stdout, r.stdout[-2000:] + r.stderr[-2000:]


# ------------------------------------------------------------------------------------------
# inconsistent and empty in-memory models: refused before any kernel
# ------------------------------------------------------------------------------------------
def _broken(kind):
    m = chain(6, game=kind.startswith("game"))
    if kind == "succ_big":
        m.successors = m.successors.copy()
        m.successors[2, 1] = 10**8
    elif kind == "succ_neg":
        m.successors = m.successors.copy()
        m.successors[0, 0] = -7
    elif kind == "succ_short":
        m.successors = m.successors[:-1]
    elif kind == "succ_float":
        m.successors = m.successors.astype(float)
    elif kind == "succ_none":
        m.successors = None
    elif kind == "n_states":
        m.n_states = 7
    elif kind == "n_states_str":
        m.n_states = "6"
    elif kind == "no_states":
        m.n_states = 0
    elif kind == "no_inputs":
        m.successors = np.zeros((6, 0), np.int32)
        m.n_inputs = 0
    elif kind == "game_indptr_short":
        m.post_indptr = m.post_indptr[:-1]
    elif kind == "game_indptr_decreasing":
        m.post_indptr = m.post_indptr.copy()
        m.post_indptr[3] = m.post_indptr[5] + 1
    elif kind == "game_indptr_past_end":
        m.post_indptr = m.post_indptr.copy()
        m.post_indptr[-1] += 50
    elif kind == "game_indptr_start":
        m.post_indptr = m.post_indptr + 1
    elif kind == "game_indices_big":
        m.post_indices = m.post_indices.copy()
        m.post_indices[4] = 10**8
    elif kind == "game_indices_neg":
        m.post_indices = m.post_indices.copy()
        m.post_indices[4] = -7
    elif kind == "game_indices_float":
        m.post_indices = m.post_indices.astype(float)
    elif kind == "game_indptr_2d":
        m.post_indptr = m.post_indptr[:, None]
    return m


@pytest.mark.parametrize(
    "kind",
    [
        "succ_big",
        "succ_neg",
        "succ_short",
        "succ_float",
        "succ_none",
        "n_states",
        "n_states_str",
        "no_states",
        "no_inputs",
        "game_indptr_short",
        "game_indptr_decreasing",
        "game_indptr_past_end",
        "game_indptr_start",
        "game_indices_big",
        "game_indices_neg",
        "game_indices_float",
        "game_indptr_2d",
    ],
)
def test_inconsistent_model_refused(kind):
    m = _broken(kind)
    err = assert_clean(S.synthesize, m, *GOOD, names=("model",))
    assert isinstance(err, ValueError), kind


def test_game_semantics_needs_the_csr():
    with pytest.raises(S.SpecError, match="successors='all'"):
        S.synthesize(chain(), *GOOD, semantics="game")


# ------------------------------------------------------------------------------------------
# the specification builders, parse and translate
# ------------------------------------------------------------------------------------------
REGION_JUNK = [None, "abc", 1j, 3.0, np.array([1j, 2.0]), [[0.0, np.nan]], object(), {}, FiniteSet([[1.0]]), []]


@pytest.mark.parametrize("junk", REGION_JUNK, ids=repr)
def test_builders_junk_regions(junk):
    W = seg(1, 2)
    assert isinstance(assert_clean(S.safety, junk, names=("Z",)), ValueError)
    assert isinstance(assert_clean(S.reach, junk, names=("W",)), ValueError)
    assert isinstance(assert_clean(S.reach_and_stay, junk, names=("W",)), ValueError)
    assert isinstance(assert_clean(S.reach_avoid, junk, W, names=("W",)), ValueError)
    assert isinstance(assert_clean(S.reach_avoid, W, junk, names=("A",)), ValueError)
    assert isinstance(assert_clean(S.reach_stay_while, W, junk, names=("Z",)), ValueError)
    assert isinstance(assert_clean(S.sequence, [W, junk], names=("targets",)), ValueError)


@pytest.mark.parametrize("junk", [None, 1, 1j, "", "1a", "a b", 'a"', b"W", ["W"], object()], ids=repr)
def test_builders_junk_names(junk):
    W = seg(1, 2)
    assert isinstance(assert_clean(S.safety, W, junk, names=("name",)), ValueError)
    assert isinstance(assert_clean(S.reach, W, junk, names=("name",)), ValueError)
    assert isinstance(assert_clean(S.reach_and_stay, W, junk, names=("name",)), ValueError)
    assert isinstance(assert_clean(S.reach_avoid, W, W, (junk, "A"), names=("names",)), ValueError)
    assert isinstance(assert_clean(S.reach_avoid, W, W, junk, names=("names",)), ValueError)
    assert isinstance(assert_clean(S.reach_stay_while, W, W, ("W", junk), names=("names",)), ValueError)
    assert isinstance(assert_clean(S.sequence, [W, W], ["W1", junk], names=("names",)), ValueError)
    if junk is not None:  # names=None: the default names
        assert isinstance(assert_clean(S.sequence, [W, W], junk, names=("names",)), ValueError)


@pytest.mark.parametrize("junk", [None, 5, 1j, "ab", Box([0.0], [1.0]), iter([]), [], {"a": 1}], ids=repr)
def test_sequence_junk_targets(junk):
    assert isinstance(assert_clean(S.sequence, junk, names=("target",)), ValueError)


def test_builders_still_build():
    W, A = seg(5, 6), seg(2, 3)
    assert S.safety(W) == ('G "Z"', {"Z": W})
    assert S.reach_avoid(W, A)[0] == '(!"A") U "W"'
    spec, lab = S.reach_avoid(Box([0.0], [4.0]), A, margin=0.5)
    assert lab["W"].lo[0] == 0.5 and lab["A"].hi[0] == 4.0
    spec, lab = S.sequence((t for t in [W, A]))
    assert spec == 'F ("W1" & F "W2")' and set(lab) == {"W1", "W2"}
    assert S.sequence([[[0.0, 1.0]]])[1]["W1"] == Box([0.0], [1.0])  # rows coerced to a Box


@settings(**SETTINGS)
@given(junk_scalars())
def test_property_reach_avoid_margin(margin):
    with time_limit(10):
        r = assert_clean(S.reach_avoid, Box([0.0], [9.0]), seg(2, 3), margin=margin, names=("margin", "target"))
    if not isinstance(r, ValueError):
        m = float(margin)
        assert np.isfinite(m) and m >= 0


@settings(**SETTINGS)
@given(junk_arrays())
def test_property_label_regions(value):
    with time_limit(10):
        r = assert_clean(S.synthesize, chain(), 'F "W"', {"W": value}, names=("label",))
    if not isinstance(r, ValueError):
        assert r.n_states == 8


@settings(**SETTINGS)
@given(st.one_of(junk_scalars(), st.text(max_size=12)))
def test_property_spec_strings(spec):
    with time_limit(15):
        r = assert_clean(S.synthesize, chain(), spec, {"W": seg(5, 6)}, names=("spec", "label", "W"))
    if not isinstance(r, ValueError):
        assert r.aps == ("W",)


@settings(**SETTINGS)
@given(st.one_of(junk_scalars(), st.text(max_size=8)))
def test_property_semantics(sem):
    with time_limit(10):
        r = assert_clean(S.synthesize, chain(game=True), *GOOD, semantics=sem, names=("semantics",))
    if not isinstance(r, ValueError):
        assert r.semantics in ("deterministic", "game")


@pytest.mark.parametrize("junk", [None, 1, 1j, b"F a", ["F a"], "", "F (", object()], ids=repr)
def test_parse_and_translate_junk_spec(junk):
    assert isinstance(assert_clean(S.parse, junk, ["a"], names=("specification",)), ValueError)
    assert isinstance(assert_clean(S.translate, junk, names=("specification",)), ValueError)


@pytest.mark.parametrize("junk", ["ab", 5, 1j, [1, 2], [None], object()], ids=repr)
def test_parse_and_translate_junk_names(junk):
    assert isinstance(assert_clean(S.parse, "F a", junk, names=("label_names",)), ValueError)
    assert isinstance(assert_clean(S.translate, "F a", junk, names=("aps",)), ValueError)
    assert isinstance(assert_clean(S.translate, "F a", ("a", "a"), names=("aps",)), ValueError)
    assert isinstance(assert_clean(S.translate, "F a & G b", ("a",), names=("aps",)), ValueError)


@pytest.mark.parametrize(
    "letters", [[], [3, 1], [1, 1], [0, 4], [-1], [0.5], "01", None.__class__, [[0, 1]], [1j], np.array([0, 2**40])]
)
def test_translate_junk_letters(letters):
    err = assert_clean(S.translate, "G(a | b)", ("a", "b"), letters=letters, names=("letters",))
    assert isinstance(err, ValueError)


def test_translate_many_propositions_needs_letters():
    aps = tuple(f"p{i}" for i in range(20))
    spec = "G(" + " | ".join(aps) + ")"
    with pytest.raises(S.SpecError, match="letters="):
        S.translate(spec, aps)
    a = S.translate(spec, aps, letters=[0, 1, 2**19, 2**20 - 1])
    assert a.delta.shape == (1, 4) and list(a.delta[0]) == [-1, 0, 0, 0] and list(a.letters) == [0, 1, 2**19, 2**20 - 1]


@pytest.mark.parametrize(
    "args", [(1.5, 2, 1, "game"), (10, 2, 1, "gaem"), (-1, 2, 1, "deterministic"), (10, 2, None, "game")]
)
def test_estimate_memory_junk(args):
    assert isinstance(assert_clean(S.estimate_memory, *args, names=("n_", "semantics")), ValueError)


def test_label_letters_junk():
    m = chain()
    for labels, name in [(None, "labels"), ({}, "label"), ({"a": "x"}, "label")]:
        assert isinstance(assert_clean(S.label_letters, m, ["a"], labels, names=(name,)), ValueError)
    assert isinstance(assert_clean(S.label_letters, None, ["a"], {"a": seg(1, 2)}, names=("model",)), ValueError)
    assert isinstance(assert_clean(S.label_letters, m, "a", {"a": seg(1, 2)}, names=("aps",)), ValueError)
    assert isinstance(assert_clean(S.label_letters, m, [1], {1: seg(1, 2)}, names=("aps",)), ValueError)


# ------------------------------------------------------------------------------------------
# class 3: letters that occur
# ------------------------------------------------------------------------------------------
def test_occurring_letters():
    letters, idx = S.occurring_letters(np.array([5, 0, 5, 3], np.int32), 3)
    assert list(letters) == [0, 3, 5] and list(idx) == [2, 0, 2, 1]
    letters, idx = S.occurring_letters(np.array([2**30, 7, 2**30], np.int64), 31)
    assert list(letters) == [7, 2**30] and list(idx) == [1, 0, 1]


FORMULAS = [
    ("F G W & G Z", ("W", "Z")),
    ("(F G a | G F b) & (F G b | G F c)", ("c", "b", "a")),
    ("(GF a & FG b) | (GF c & FG !a)", ("a", "b", "c", "d")),
    ("G(p0 | p1 | p2) & F x", ("x", "p0", "p1", "p2", "extra")),
    ("a U (b & X c)", ("a", "b", "c")),
    ("G !a", ("a",)),
    ("false", ()),
    ("true", ("a", "b")),
    ("G F (a <-> X b) & F G c", ("b", "a", "c")),
]


@pytest.mark.parametrize("formula,aps", FORMULAS)
def test_translate_equals_full_enumeration(formula, aps):
    s = str(S.parse(formula, aps))  # the string synthesize hands to translate
    a = S.translate(s, aps)
    delta, init, prio = R.ref_full_table(s, aps)
    assert np.array_equal(a.delta, delta) and a.init == init and np.array_equal(a.priority, prio)
    rng = np.random.default_rng(len(formula))
    L = 1 << len(aps)
    for _ in range(3):
        occ = np.unique(rng.integers(0, L, size=int(rng.integers(1, L + 1))))
        b = S.translate(s, aps, letters=occ)
        assert np.array_equal(b.delta, delta[:, occ]) and b.init == init and np.array_equal(b.priority, prio)


def _random_formulas(count=30):
    out = []
    for k, seed in ((1, 3), (2, 5), (3, 7), (4, 11)):
        aps = [f"p{i}" for i in range(k)]
        gen = spot.randltl(aps, seed=seed, tree_size=(3, 12), simplify=0)
        for _ in range(count // 4 + 1):
            out.append((str(next(gen)), tuple(reversed(aps)) if seed % 2 else tuple(aps)))
    return out[:count]


@pytest.mark.parametrize("formula,aps", _random_formulas())
def test_random_formulas_table_equals_full_enumeration(formula, aps):
    a = S.translate(formula, aps)
    delta, init, prio = R.ref_full_table(formula, aps)
    assert np.array_equal(a.delta, delta) and a.init == init and np.array_equal(a.priority, prio)
    occ = np.arange(0, 1 << len(aps), 3)
    b = S.translate(formula, aps, letters=occ)
    assert np.array_equal(b.delta, delta[:, occ]) and list(b.letters) == list(occ)


def _full_letter_game(model, ctrl):
    """The product game over all 2**k letters (the earlier path): winning and strategy."""
    aut = Automaton(
        aps=ctrl.aps,
        delta=np.asarray(ctrl.aut_delta),
        init=ctrl.aut_init,
        priority=np.asarray(ctrl.priority),
        acceptance="",
        n_spot_states=0,
        formula="",
    )
    g = _Game(model, np.asarray(ctrl.letter_of_state), aut, ctrl.semantics)
    win, _ = g.solve()
    A, N = aut.n_aut, model.n_states
    return win.reshape(A, N) != 0, g.strat.reshape(A, N)


@st.composite
def letter_cases(draw):
    n = draw(st.integers(3, 8))
    M = draw(st.integers(1, 3))
    game = draw(st.booleans())
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    succ = rng.integers(-1, n, size=(n, M))
    post = None
    if game:
        rows = []
        for x in range(n):
            for u in range(M):
                r = {int(s) for s in rng.integers(-1, n, size=int(rng.integers(0, 3)))} | {int(succ[x, u])}
                rows.append(sorted(r))
        post = csr(rows)
    model = Model(Grid(Box([0.0], [float(n - 1)]), 1.0), succ, post)
    k = draw(st.integers(1, 5))
    aps = [f"p{i}" for i in range(k)]
    labels = {}
    for a in aps:
        lo = draw(st.integers(0, n - 1))
        labels[a] = seg(lo, draw(st.integers(lo, n - 1)))
    shape = draw(st.sampled_from(["G_or", "F_and", "GF", "until", "FG_or", "seq"]))
    if shape == "G_or":
        spec = "G(" + " | ".join(aps) + ")"
    elif shape == "F_and":
        spec = " & ".join(f"F {a}" for a in aps[:3])
        labels = {a: labels[a] for a in aps[:3]}
    elif shape == "GF":
        spec = "G F " + aps[0] + ("" if k == 1 else " & G(!" + aps[-1] + " | X " + aps[0] + ")")
        labels = {a: labels[a] for a in {aps[0], aps[-1]}}
    elif shape == "until":
        spec = "(!(" + " | ".join(aps[1:]) + ")) U " + aps[0] if k > 1 else "F " + aps[0]
    elif shape == "FG_or":
        spec = "F G (" + " | ".join(aps) + ")"
    else:
        spec, labels = S.sequence([labels[a] for a in aps[:3]], aps[:3])
    return model, spec, labels


@settings(max_examples=50, deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(letter_cases())
def test_property_occurring_letters_equal_full_enumeration(case):
    model, spec, labels = case
    with time_limit(30):
        c = S.synthesize(model, spec, labels)
        # the controller's table is the full enumeration of the earlier version
        delta, init, prio = R.ref_full_table(str(S.parse(spec, c.aps)), c.aps)
        assert np.array_equal(c.aut_delta, delta) and c.aut_init == init and np.array_equal(c.priority, prio)
        # the game over the occurring letters = the game over all letters: same winning pairs, same strategy
        win, strat = _full_letter_game(model, c)
        assert np.array_equal(c.winning, win)
        assert np.array_equal(c.strategy, strat)
        assert c.info["n_letters"] == len(np.unique(c.letter_of_state))
        # and the pure-Python explicit product agrees
        post = (model.post_indptr, model.post_indices) if c.semantics == "game" else None
        ref = R.ref_winning_on_arrays(model.successors, post, c.letter_of_state, c.aut_delta, c.priority)
        assert np.array_equal(c.winning, ref)


def _strips(k, x_hi=3.0):
    e = np.linspace(-5.0, x_hi, k + 1)
    return [Box([e[i], -5.0], [e[i + 1], 5.0]) for i in range(k)]


@pytest.fixture(scope="module")
def dc_coarse():
    abstraction = pytest.importorskip("stochabs_nb.abstraction")
    from stochabs_nb import cases

    case = cases.get_case("dc-motor")
    return case, abstraction.abstract(case.system, 0.01, 0.5, 0.1, progress=False)


def test_sixteen_propositions_cost_what_one_does(dc_coarse):
    case, m = dc_coarse
    boxes = _strips(16)
    labels = {f"p{i}": b for i, b in enumerate(boxes)}
    spec16 = "G(" + " | ".join(labels) + ")"
    with time_limit(20):
        c16 = S.synthesize(m, spec16, labels)
    c1 = S.synthesize(m, 'G "q"', {"q": BoxUnion(boxes)})
    # the strips, the points on two strips' common edge, the unlabelled states: a few dozen letters of 65536
    assert c16.aut_delta.shape[1] == 2**16 and 17 <= c16.info["n_letters"] <= 33
    assert np.array_equal(c16.initial_winning, c1.initial_winning)
    assert 0 < c1.initial_winning.sum() < m.n_states
    # reach-avoid with 15 avoided boxes against one avoided union
    avoid = {f"a{i}": Box([-4.5 + 0.55 * i, -4.5], [-4.0 + 0.55 * i, -3.5]) for i in range(15)}
    with time_limit(20):
        r16 = S.synthesize(m, "(!(" + " | ".join(avoid) + ")) U W", dict(W=case.labels["W"], **avoid))
    r1 = S.synthesize(m, '(!"A") U "W"', {"W": case.labels["W"], "A": BoxUnion(list(avoid.values()))})
    assert np.array_equal(r16.initial_winning, r1.initial_winning)


def test_more_than_sixteen_propositions_refused_clearly(dc_coarse):
    _, m = dc_coarse
    labels = {f"p{i}": b for i, b in enumerate(_strips(17))}
    with pytest.raises(S.SpecError, match="at most 16"):
        S.synthesize(m, "G(" + " | ".join(labels) + ")", labels)


@pytest.mark.parametrize("junk", [None, 1, 1j, "gaem", ["deterministic", 5], object()], ids=repr)
def test_warm_up_junk(junk):
    assert isinstance(assert_clean(S.warm_up, junk, names=("semantics",)), ValueError)


def test_warm_up_accepts_one_name():
    assert S.warm_up("deterministic") >= 0.0 and S.warm_up(["game", "det"]) >= 0.0


@st.composite
def grids_and_regions(draw):
    n = draw(st.integers(1, 3))
    eta = draw(st.sampled_from([0.05, 0.1, 0.25, 0.3]))
    lo = np.array([draw(st.floats(-3, 0)) for _ in range(n)])
    hi = lo + np.array([draw(st.floats(0.5, 2.5)) for _ in range(n)])
    boxes = []
    for _ in range(draw(st.integers(1, 3))):
        a = np.array([draw(st.floats(float(lo[i]) - 0.5, float(hi[i]))) for i in range(n)])
        w = np.array([draw(st.floats(eta, 2.0)) for _ in range(n)])
        if draw(st.booleans()):  # corners on grid points: the tolerance decides
            a, w = np.round(a / eta) * eta, np.round(w / eta) * eta
        boxes.append(Box(a, a + w))
    return Grid(Box(lo, hi), eta), boxes[0] if len(boxes) == 1 else BoxUnion(boxes)


@settings(**SETTINGS)
@given(grids_and_regions())
def test_property_label_letters_equal_grid_mask(gr):
    """The per-box slices of label_letters select the states of Grid.mask (the earlier outer products)."""
    grid, reg = gr
    m = Model(grid, np.zeros((grid.n_states, 1), np.int32))
    expected = np.asarray(grid.mask(reg), bool)
    if not expected.any() or reg.span < grid.eta:
        return
    got = S.label_letters(m, ["a"], {"a": reg})
    assert np.array_equal(got != 0, expected)
