"""The nearest linear kernel (``_kernels.abstraction.linear_nearest_chunk``, issue 12 item 3) is bit for bit the
previous per-pair kernel (``_linear_nearest_chunk_ref``) and the pure-NumPy reference (``x' = A_d x + c_j`` summed
in the kernel's order, then ``sign(q) floor(|q| + 1/2)``, ``q = y / eta``): seeded random 1-D/2-D/3-D systems on box
and union grids, chunks that start and stop inside lattice rows and prange blocks, successors outside the domain
(the sink), exact half-lattice ties, non-finite flows, a lattice beyond 2^52 (the reference path), and the DC motor
through ``abstract`` in both successor modes.  No timings.
"""

from __future__ import annotations

import numpy as np
import pytest

import reference_abstraction as ref
from stochabs_nb._kernels import abstraction as K
from stochabs_nb.abstraction import abstract
from stochabs_nb.abstraction import linear as L
from stochabs_nb.abstraction.plan import LatticeArgs
from stochabs_nb.sets import Box, BoxUnion
from stochabs_nb.sets.grid import Grid
from stochabs_nb.studies.cases import dc_motor


def _numpy(grid, Ad, C):
    """The NumPy reference table ``(N, k)`` (int64)."""
    Y = ref.linear_flow(grid, Ad, C)
    N, k, n = Y.shape
    la = LatticeArgs(grid)
    s = ref.lattice_nearest(Y.reshape(-1, n), grid.eta, la.k_lo, la.shape, grid.is_box, la.l2s)
    return s.reshape(N, k)


def _kernel(fn, grid, Ad, C, cuts=None):
    """``fn`` over the grid in chunks ``cuts`` (default: one chunk), into the grid's index dtype."""
    la = LatticeArgs(grid)
    N, k = grid.n_states, C.shape[0]
    out = np.full((N, k), -7, dtype=grid.index_dtype)
    cuts = [0, N] if cuts is None else [0, *cuts, N]
    args = (la.is_box, la.s2l, la.l2s, la.k_lo, la.shape, la.strides, grid.eta, np.ascontiguousarray(Ad))
    for a, b in zip(cuts[:-1], cuts[1:]):
        fn(a, b, *args, np.ascontiguousarray(C), out[a:b])
    return out


def _check(grid, Ad, C, cuts=None):
    want = _numpy(grid, Ad, C)
    old = _kernel(K._linear_nearest_chunk_ref, grid, Ad, C)
    new = _kernel(K.linear_nearest_chunk, grid, Ad, C, cuts)
    np.testing.assert_array_equal(old, want)
    np.testing.assert_array_equal(new, want)
    return new


def _random_box(rng, n):
    lo = rng.uniform(-2.0, 0.5, n)
    return Box(lo, lo + rng.uniform(0.3, 2.0, n))


def _random_case(rng, n, grid):
    Ad = np.eye(n) + rng.normal(0.0, 0.3, (n, n))
    k = int(rng.integers(1, 9))
    C = rng.normal(0.0, 0.4, (k, n))
    return Ad, C


@pytest.mark.parametrize("n", [1, 2, 3])
@pytest.mark.parametrize("seed", range(6))
def test_random_box_grids(n, seed):
    rng = np.random.default_rng(1000 * n + seed)
    grid = Grid(_random_box(rng, n), float(rng.choice([0.013, 0.05, 0.1, 0.0625, 0.03])))
    Ad, C = _random_case(rng, n, grid)
    N = grid.n_states
    cuts = sorted({int(c) for c in rng.integers(1, N, 5)}) if N > 2 else None
    new = _check(grid, Ad, C, cuts)
    assert new.shape == (N, C.shape[0])


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("seed", range(4))
def test_random_union_grids(n, seed):
    rng = np.random.default_rng(5000 + 100 * n + seed)
    boxes = [_random_box(rng, n) for _ in range(3)]
    grid = Grid(BoxUnion(boxes), float(rng.choice([0.05, 0.1, 0.0625])))
    assert not grid.is_box
    Ad, C = _random_case(rng, n, grid)
    N = grid.n_states
    cuts = sorted({int(c) for c in rng.integers(1, N, 4)}) if N > 2 else None
    _check(grid, Ad, C, cuts)


def test_union_with_a_hole_and_sink():
    # the L-shape of tests/test_abstraction.py: flows into the hole and beyond the bounding box are the sink
    grid = Grid(BoxUnion([Box([-1, -1], [0, 1]), Box([0, -1], [1, 0])]), 0.05)
    Ad = np.array([[0.9, 0.4], [-0.4, 0.9]])
    C = np.array([[0.0, 0.0], [0.3, 0.3], [-0.7, 0.2], [1.5, 0.0]])
    new = _check(grid, Ad, C)
    assert (new == -1).any() and (new >= 0).any()


def test_blocks_longer_than_rows_and_rows_longer_than_blocks():
    # rows of 3 states (many rows per prange block) and rows of 1500 (a row across several blocks)
    for box, eta in [(Box([0.0, 0.0], [60.0, 0.2]), 0.1), (Box([0.0, 0.0], [0.2, 149.9]), 0.1)]:
        grid = Grid(box, eta)
        Ad = np.array([[1.0, 0.01], [-0.02, 0.99]])
        C = np.array([[0.0, 0.0], [0.05, -0.05], [0.1, 0.1]])
        _check(grid, Ad, C, cuts=[1, 7, 513, 1024, 1025, grid.n_states - 2])


def test_exact_half_lattice_ties_round_away_from_zero():
    # dyadic eta and offsets: y = x + c is exactly a half-lattice point, on both sides of zero
    grid = Grid(Box([-1.0, -1.0], [1.0, 1.0]), 0.125)
    Ad = np.eye(2)
    C = np.array([[0.0625, -0.0625], [-0.0625, 0.0625], [0.1875, 0.0625], [0.0625, -0.3125], [0.0625, 0.0625]])
    new = _check(grid, Ad, C)
    la = LatticeArgs(grid)
    X = grid.points()
    Y = X[:, None, :] + C[None, :, :]
    q = Y / grid.eta
    assert np.all(q - np.floor(q) == 0.5)  # every coordinate is a tie
    k = np.sign(q) * np.floor(np.abs(q) + 0.5)  # away from zero
    kk = k - la.k_lo
    inside = np.all((kk >= 0) & (kk < la.shape), axis=2)
    lat = (kk * la.strides).sum(axis=2).astype(np.int64)
    np.testing.assert_array_equal(new, np.where(inside, lat, -1))
    # scaled ties: A_d = 0.5 I maps x = k eta to (k / 2) eta, a tie for every odd k
    _check(grid, 0.5 * np.eye(2), np.zeros((1, 2)))
    _check(Grid(Box([-3.0], [3.0]), 0.25), np.array([[1.5]]), np.array([[0.0], [0.125], [-0.125]]))


def test_just_below_and_above_a_tie():
    grid = Grid(Box([-1.0], [1.0]), 0.1)
    t = 0.05
    C = np.array([[np.nextafter(t, 0.0)], [t], [np.nextafter(t, 1.0)], [-t], [np.nextafter(-t, 0.0)]])
    _check(grid, np.array([[1.0]]), C)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 1e300, -1e300, 1e19, -1e19])
def test_non_finite_and_huge_flows_are_the_sink(bad):
    grid = Grid(Box([-1.0, -1.0], [1.0, 1.0]), 0.1)
    Ad = np.array([[0.9, 0.1], [0.0, 1.0]])
    C = np.array([[0.0, 0.0], [bad, 0.0], [0.0, bad]])
    new = _check(grid, Ad, C)
    assert np.all(new[:, 1:] == -1) and np.all(new[:, 0] >= -1)
    Ad2 = Ad.copy()
    Ad2[0, 1] = bad  # through the fastest-axis term (x_1 = 0 gives 0 * inf = NaN: the sink too)
    _check(grid, Ad2, C[:1])


def test_lattice_near_and_beyond_2_52():
    # a Grid this far out has millions of points per axis (GRID_TOL is relative): the kernel's arguments by hand
    for k0 in (2**51 + 3, -(2**51), 2**52 - 2, 2**52 + 6, -(2**52) - 9):  # new path for the first two
        k_lo = np.array([k0], dtype=np.int64)
        shape = np.array([6], dtype=np.int64)
        strides = np.array([1], dtype=np.int64)
        dummy = np.zeros(1, dtype=np.int64)
        Ad = np.array([[1.0]])
        C = np.array([[0.0], [1.0], [-2.0], [7.0]])
        outs = []
        for fn in (K._linear_nearest_chunk_ref, K.linear_nearest_chunk):
            out = np.full((6, 4), -7, dtype=np.int64)
            fn(0, 6, True, dummy, dummy, k_lo, shape, strides, 1.0, Ad, C, out)
            outs.append(out)
        np.testing.assert_array_equal(outs[0], outs[1])
        # the rounding rule in float64: beyond 2^52, |q| + 0.5 itself rounds (to even), as in the reference
        y = (np.arange(6, dtype=np.int64) + k0).astype(float)[:, None] + C[:, 0][None, :]
        a = np.floor(np.abs(y) + 0.5)
        kk = np.where(y >= 0, a, -a) - float(k0)
        want = np.where((kk >= 0) & (kk < 6), kk, -1).astype(np.int64)
        np.testing.assert_array_equal(outs[1], want)


@pytest.mark.parametrize("successors", ["nearest", "all"])
def test_dc_motor_abstraction_equals_previous_kernel(successors):
    system = dc_motor().system
    m = abstract(system, 0.01, 0.02, 0.1, successors=successors, progress=False)
    Ad, Bd = L._discretise(system, 0.01)
    C = L._input_offsets(Bd, m.inputs)
    old = _kernel(K._linear_nearest_chunk_ref, m.grid, Ad, C)
    np.testing.assert_array_equal(m.successors, old)
    assert m.successors.dtype == m.grid.index_dtype
    if successors == "nearest":
        np.testing.assert_array_equal(_kernel(K.linear_nearest_chunk, m.grid, Ad, C, cuts=[777, 250000]), old)


def test_non_contiguous_output_takes_the_reference_path():
    grid = Grid(Box([-1.0, -1.0], [1.0, 1.0]), 0.1)
    Ad = np.array([[0.95, 0.1], [-0.1, 0.95]])
    C = np.array([[0.0, 0.0], [0.2, -0.3], [0.9, 0.9]])
    want = _numpy(grid, Ad, C)
    la = LatticeArgs(grid)
    wide = np.full((grid.n_states, 2 * C.shape[0]), -7, dtype=np.int64)
    out = wide[:, ::2]
    assert not out.flags.c_contiguous
    K.linear_nearest_chunk(
        0, grid.n_states, la.is_box, la.s2l, la.l2s, la.k_lo, la.shape, la.strides, grid.eta, Ad, C, out
    )
    np.testing.assert_array_equal(out, want)
    assert np.all(wide[:, 1::2] == -7)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_linear_flow_chunk_equals_the_numpy_flow(n):
    # the "all" mode's flows (A_d x summed once per state) bit for bit the reference's, box and union grids
    rng = np.random.default_rng(77 + n)
    for grid in (Grid(_random_box(rng, n), 0.05), Grid(BoxUnion([_random_box(rng, n) for _ in range(2)]), 0.1)):
        Ad, C = _random_case(rng, n, grid)
        la = LatticeArgs(grid)
        N, k = grid.n_states, C.shape[0]
        Y = np.empty((N * k, n))
        K.linear_flow_chunk(0, N, la.is_box, la.s2l, la.k_lo, la.shape, grid.eta, Ad, C, Y)
        want = ref.linear_flow(grid, Ad, C).reshape(-1, n)
        assert Y.tobytes() == want.tobytes()


@pytest.mark.parametrize("seed", range(3))
def test_random_system_offsets_aimed_at_ties(seed):
    # c_j chosen so that A_d x + c_j of some states falls within a few ulps of a half-lattice point (either side)
    rng = np.random.default_rng(900 + seed)
    grid = Grid(Box([-1.0, -0.7], [0.9, 1.1]), 0.03)
    Ad = np.eye(2) + rng.normal(0.0, 0.2, (2, 2))
    X = grid.points()
    acc = np.zeros((grid.n_states, 2))
    for i in range(2):
        for l in range(2):
            acc[:, i] = acc[:, i] + Ad[i, l] * X[:, l]
    rows = []
    for s in rng.integers(0, grid.n_states, 6):
        h = (np.round(acc[s] / grid.eta) + 0.5) * grid.eta  # a half-lattice point near the state's A_d x
        c = h - acc[s]
        for d in (-2, -1, 0, 1, 2):
            rows.append(c + d * np.spacing(c))
    C = np.array(rows)
    q = np.abs(ref.linear_flow(grid, Ad, C) / grid.eta)
    assert np.count_nonzero(q - np.floor(q) == 0.5) >= 5  # exact ties among the pairs (the case is not vacuous)
    new = _check(grid, Ad, C)
    assert (new >= 0).any()
