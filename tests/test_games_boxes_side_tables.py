"""The box game's group tables against a brute-force listing (issue 12).

``_kernels.box_groups.box_groups`` keeps the side-table rows of the used states only, lists the side groups of
kind 2 by the states of their boxes (``side_ptr``/``side_pred``, filled with ``side_ptr`` as its own cursor) and
marks the states some group of kind 2 covers; every table here is rebuilt point by point from the boxes.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from stochabs_nb._kernels import box_groups as KB
from stochabs_nb.synthesis import games as G

from test_games_boxes import random_boxes, random_grid  # noqa: E402  (tests/ is on the path)


def _points(lo, hi, grid):
    """The states of the lattice box ``[lo, hi]`` (None: a point outside the grid or a hole, the sink)."""
    if np.any(hi < lo):
        return []
    shape = np.asarray(grid.shape)
    if np.any(lo < 0) or np.any(hi >= shape):
        return None
    out = []
    for k in itertools.product(*[range(int(a), int(b) + 1) for a, b in zip(lo, hi)]):
        lat = int(np.dot(k, np.asarray(grid.strides)))
        s = lat if grid.is_box else int(np.asarray(grid.lattice_to_state)[lat])
        if s < 0:
            return None
        out.append(s)
    return out


@pytest.mark.parametrize("dim,union,seed", [(1, False, 0), (2, False, 1), (2, True, 2), (3, True, 3)])
def test_side_tables_kinds_and_cover_are_the_boxes(dim, union, seed):
    """Both paths of the side listing: some side group of kind 2 (2-D cases) and none (the 3-D case)."""
    rng = np.random.default_rng(4100 + seed)
    grid = random_grid(rng, dim, union)
    N, M = grid.n_states, 5
    boxes = random_boxes(rng, grid, M, 6, p_out=0.3, p_side=0.8)
    b = G._box_arrays(boxes, N, M)
    succ = np.ascontiguousarray(np.asarray(boxes.successors).reshape(-1), dtype=np.int32)
    used = (rng.random(N) < 0.75).astype(np.uint8)
    r = KB.box_groups(succ, *G.box_args(b), N, np.empty(0, np.int32), used)
    grp_ptr, grp_m, grp_code, grp_start, grp_xu, kind, side_ptr, side_pred, _, _, side_lo, side_hi, covered = r
    G_m = int(grp_ptr[-1])
    # the side rows kept: those of the used states, in order
    keep = np.flatnonzero(used[b["side_pairs"] // M] != 0)
    np.testing.assert_array_equal(side_lo, b["side_lo"][keep])
    np.testing.assert_array_equal(side_hi, b["side_hi"][keep])
    assert kind.size == G_m + keep.size and keep.size > 0
    k_of = grid.multi_index(np.arange(N)) - grid.k_lo
    want_cover = np.zeros(N, np.uint8)
    want_side = [[] for _ in range(N)]
    for g in range(kind.size):
        if g < G_m:
            lo = k_of[grp_m[g]] + b["shapes"][grp_code[g], 0]
            hi = k_of[grp_m[g]] + b["shapes"][grp_code[g], 1]
        else:
            lo, hi = side_lo[g - G_m], side_hi[g - G_m]
        pts = _points(np.asarray(lo), np.asarray(hi), grid)
        assert kind[g] == (1 if pts is None else (0 if not pts else 2))
        if pts:
            want_cover[pts] = 1
            if g >= G_m:
                for s in pts:
                    want_side[s].append(g)
    np.testing.assert_array_equal(covered, want_cover)
    np.testing.assert_array_equal(side_ptr, np.concatenate([[0], np.cumsum([len(v) for v in want_side])]))
    np.testing.assert_array_equal(side_pred, np.asarray([g for v in want_side for g in v], np.int64))
    if dim == 2:
        assert side_pred.size > 0  # the cursor path ran
    if dim == 3:
        assert side_pred.size == 0 and not side_ptr.any()  # the listing skipped
