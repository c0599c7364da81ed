"""The grouping of the box game's pairs (issue 12) and the documented refusals of the box modules (issue 15).

``_kernels.box_groups`` groups the pairs by their box with a bit mask of the codes per nearest successor (up to 64
codes) and with a sort beyond; both must give the same groups, and the game on either must be the CSR game
(winning sets, strategies, losing causes) on models whose code tables take each path.
"""

from __future__ import annotations

import numpy as np
import pytest

from stochabs_nb._kernels import box_groups as KB
from stochabs_nb.abstraction import ranges as R
from stochabs_nb.abstraction.boxes import SuccessorBoxes
from stochabs_nb.core.coerce import InputError
from stochabs_nb.grid import Grid
from stochabs_nb.sets import Box
from stochabs_nb.synthesis import games as G
from stochabs_nb.synthesis.spec import SpecError

from test_games_boxes import compare, random_labels  # noqa: E402  (tests/ is on the path, as for reference_games)


@pytest.mark.parametrize("n_codes,used_all", [(1, True), (7, False), (64, True), (64, False)])
def test_mask_grouping_is_the_sorted_grouping(n_codes, used_all):
    rng = np.random.default_rng(17 + n_codes + used_all)
    N, M = 300, 7
    succ = rng.integers(-1, 40, size=N * M).astype(np.int32)  # many pairs per nearest successor, some sinks
    codes = rng.integers(0, n_codes, size=N * M).astype(np.uint8)
    used = np.ones(N, np.uint8) if used_all else (rng.random(N) < 0.7).astype(np.uint8)
    proto = np.empty(0, np.int32)
    n_side = 5
    a = KB._group_by_mask(succ, codes, N, M, used, n_side, proto)
    b = KB._group_by_sort(succ, codes, n_codes, N, M, used, n_side, proto)
    G_m, n_near = int(a[0][-1]), int(a[-1])
    assert n_near == b[-1] == int(((succ.reshape(N, M) >= 0) & (used[:, None] != 0)).sum())
    for x, y in zip(a[:3], b[:3]):  # grp_ptr, grp_m, grp_code
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a[3][:G_m], b[3][:G_m])  # grp_start (the side groups' part: box_groups)
    np.testing.assert_array_equal(a[4][:n_near], b[4][:n_near])  # the entries x << sh | u
    # an independent check: every group holds exactly its pairs, increasing, of one nearest successor and code
    sh = int(M - 1).bit_length()
    xu = a[4][:n_near].astype(np.int64)
    pairs = (xu >> sh) * M + (xu & ((1 << sh) - 1))
    for g in range(G_m):
        p = pairs[a[3][g] : a[3][g + 1]]
        assert p.size and np.all(np.diff(p) > 0)
        assert np.all(succ[p] == a[1][g]) and np.all(codes[p] == a[2][g])
    want = np.flatnonzero((succ >= 0) & np.repeat(used != 0, M))
    np.testing.assert_array_equal(np.sort(pairs), want)


@pytest.mark.parametrize("n_codes", [100, 5000])
def test_box_game_beyond_64_codes_is_the_csr_game(n_codes):
    """More than 64 shape codes take the sorted grouping (and beyond 4096 its merge sort): still the CSR game."""
    rng = np.random.default_rng(90 + n_codes)
    grid = Grid(Box([0.0], [15.0]), 1.0)
    N, M = grid.n_states, 12
    succ = rng.integers(5, 10, size=(N, M)).astype(np.int32)
    lo = rng.integers(-3, 1, size=(n_codes, 1))
    shapes = np.stack([lo, lo + rng.integers(0, 4, size=(n_codes, 1))], axis=1).astype(np.int16)
    codes = rng.integers(0, n_codes, size=(N, M)).astype(np.uint16)
    e = np.empty((0, 1), np.int64)
    boxes = SuccessorBoxes(grid, succ, codes, shapes, np.empty(0, np.int64), e, e)
    won = False
    for spec in ("F a", "G F a & F G b"):
        aps = [a for a in "ab" if a in spec]
        cb, _ = compare(boxes, spec, random_labels(rng, grid, aps))
        won |= bool(cb.winning.any())
    assert won


def test_documented_refusals():
    with pytest.raises(InputError, match="eta"):
        R.offset_bound(0.0)
    with pytest.raises(InputError, match="max_radius"):
        R.offset_bound(0.1, float("nan"))
    with pytest.raises(InputError, match="n"):
        R.boxes_supported("two")
    with pytest.raises(InputError, match="bound"):
        R.code_dtype(2, -1)
    with pytest.raises(InputError, match="n"):
        R.shape_table(2.5)
    with pytest.raises(InputError, match="MAX_CODES"):
        R.shape_table(9)
    assert R.boxes_supported(2) and R.code_dtype(2) == np.uint8 and R.shape_table(2).shape == (16, 2, 2)
    grid = Grid(Box([0.0, 0.0], [3.0, 3.0]), 1.0)
    with pytest.raises(ValueError):
        R.canonical_side_boxes(grid, np.full((2, 3), -5, np.int64), np.zeros((2, 3), np.int64))
    N = grid.n_states
    e = np.empty((0, 2), np.int64)
    with pytest.raises(InputError, match="successors must have shape"):
        SuccessorBoxes(
            grid,
            np.zeros((N + 1, 2), np.int32),
            np.zeros((N + 1, 2), np.uint8),
            R.shape_table(2),
            np.empty(0, np.int64),
            e,
            e,
        )
    with pytest.raises(InputError, match="codes must be"):
        SuccessorBoxes(
            grid, np.zeros((N, 2), np.int32), np.zeros((N, 2), np.int8), R.shape_table(2), np.empty(0, np.int64), e, e
        )
    with pytest.raises(SpecError, match="Unknown semantics"):
        G.normalize_semantics("sometimes", None)
    with pytest.raises(ValueError, match="n_states"):
        G.estimate_memory(-1, 2, 1, "game")
    with pytest.raises(ValueError, match="semantics"):
        G.estimate_memory(10, 2, 1, "maybe")
