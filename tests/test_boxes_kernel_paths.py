"""The fast paths of the linear successor-box kernels (issue 12) against their general forms; offset_bound's refusal.

* ``_linear_box_rows``'s bound-1 path (only the offsets +-1 tested) against the per-pair integer kernel
  ``_linear_box_pairs`` (every offset tested), for radii inside and outside its window, box grids and unions, flows on
  the half-lattice points (rounding ties);
* ``linear_side_blocks`` (block sums, ends searched outwards, clipped in the kernel) against ``linear_side_boxes``
  (per-pair flows, ``_axis_range``) clipped with ``np.clip``;
* ``_axis_ends`` against ``_axis_range`` on adversarial values;
* the sink marks of both box kernels (one bit per state with a pair of successor -1) against NumPy, and the side
  boxes found through them equal to those of a full visit of the blocks.
"""

from __future__ import annotations

import numpy as np
import pytest

from stochabs_nb._kernels import relation as KR
from stochabs_nb._kernels import side_boxes as KS
from stochabs_nb.abstraction.plan import LatticeArgs
from stochabs_nb.abstraction.ranges import offset_bound
from stochabs_nb.core.coerce import InputError
from stochabs_nb.sets import Box, BoxUnion
from stochabs_nb.sets.grid import GRID_TOL, Grid


def test_offset_bound_refuses_an_overflowing_ratio():
    with pytest.raises(InputError, match="overflows"):
        offset_bound(1e-300, 1e300)
    assert offset_bound(0.01) == 1 and offset_bound(0.01, 0.03) == 3


def _grid(union, eta):
    D = Box([-1, -1], [1, 1.2])
    if union:
        D = BoxUnion([Box([-1, -1], [0, 1.2]), Box([0, -1], [1, 0.1])])
    return Grid(D, eta)


def _system(rng, eta, k, ties):
    if ties:  # flows on the lattice and half-lattice points: every rounding a tie or exact
        Ad = np.eye(2)
        C = (rng.integers(-6, 7, size=(k, 2)) * 0.5) * eta
    else:
        Ad = np.eye(2) + 0.3 * rng.standard_normal((2, 2))
        C = 0.3 * rng.standard_normal((k, 2))
    return Ad, np.ascontiguousarray(C)


@pytest.mark.parametrize("union", [False, True])
@pytest.mark.parametrize("ties", [False, True])
@pytest.mark.parametrize("frac", [0.0, 0.25, 0.45, 0.6])
def test_box_rows_fast_path_equals_per_pair_kernel(union, ties, frac):
    """Radius eta (1 + GRID_TOL) + frac eta: inside the fast window up to 0.45, the general bound-1 path at 0.6."""
    eta, k = 0.05, 7
    rng = np.random.default_rng(int(100 * frac) + 2 * union + ties)
    g = _grid(union, eta)
    la = LatticeArgs(g)
    Ad, C = _system(rng, eta, k, ties)
    r = eta * (1 + GRID_TOL) + frac * eta
    N = g.n_states
    outs = []
    for fn in (KR._linear_box_rows, KR._linear_box_pairs):
        succ = np.full((N - 5, k), -7, g.index_dtype)
        codes = np.full((N - 5, k), 99, np.uint8)
        sinks = np.empty(-(-(N - 5) // KR.BOX_BLOCK), np.int64)
        args = (la.is_box, la.s2l, la.l2s, la.k_lo, la.shape, la.strides, eta, Ad, C, r, 1)
        nbad = fn(5, N, *args, succ, codes, sinks)
        outs.append((nbad, succ, codes, sinks))
    assert outs[0][0] == outs[1][0]
    for a, b in zip(outs[0][1:], outs[1][1:]):
        np.testing.assert_array_equal(a, b)
    assert np.count_nonzero(outs[0][1] == -1) > 0  # some sinks
    assert len(np.unique(outs[0][2])) > 1  # several shapes


@pytest.mark.parametrize("union", [False, True])
@pytest.mark.parametrize("far", [False, True])
def test_side_blocks_equal_per_pair_side_boxes_clipped(union, far):
    eta, k = 0.05, 6
    rng = np.random.default_rng(11 + 2 * union + far)
    g = _grid(union, eta)
    la = LatticeArgs(g)
    Ad, C = _system(rng, eta, k, ties=False)
    if far:  # flows many lattice steps beyond the lattice, and non-finite ones
        C[0] = [40.0, -3.0]
        C[1] = [np.inf, 0.0]
        C[2] = [0.0, np.nan]
    r = eta * (1 + GRID_TOL) + 0.2 * eta
    N = g.n_states
    start = 3
    succ = np.empty((N - start, k), g.index_dtype)
    codes = np.empty((N - start, k), np.uint8)
    sinks = np.empty(-(-(N - start) // KR.BOX_BLOCK), np.int64)
    args = (la.is_box, la.s2l, la.l2s, la.k_lo, la.shape, la.strides, eta, Ad, C, r, 1)
    with np.errstate(invalid="ignore"):
        assert KR.linear_box_codes(start, N, *args, succ, codes, sinks) == 0
    offsets = np.zeros(sinks.size + 1, np.int64)
    np.cumsum(sinks, out=offsets[1:])
    ns = int(offsets[-1])
    rows = np.empty(ns, np.int64)
    lo, hi = np.empty((ns, 2), np.int64), np.empty((ns, 2), np.int64)
    fin = np.ones(ns, np.bool_)
    sargs = (la.is_box, la.s2l, la.k_lo, la.shape, eta, Ad, C, r)
    KS.linear_side_blocks(offsets, succ.reshape(-1), start, *sargs, rows, lo, hi, fin)
    want_rows = np.flatnonzero(succ.reshape(-1) == -1)
    np.testing.assert_array_equal(rows, want_rows)
    lo2, hi2 = np.empty((ns, 2), np.int64), np.empty((ns, 2), np.int64)
    fin2 = np.ones(ns, np.bool_)
    KS.linear_side_boxes(want_rows, start, *sargs, lo2, hi2, fin2)
    np.testing.assert_array_equal(fin, fin2)
    assert (not far) or not fin.all()
    shape = np.asarray(g.shape, np.int64)
    np.testing.assert_array_equal(lo[fin], np.clip(lo2[fin], -1, shape))
    np.testing.assert_array_equal(hi[fin], np.clip(hi2[fin], -1, shape))
    assert np.all(lo[fin] <= hi[fin])


def test_axis_ends_equal_axis_range():
    rng = np.random.default_rng(5)
    for eta in (0.1, 0.01, 1e-3, 0.3):
        ks = rng.integers(-(10**6), 10**6, size=300).astype(np.float64)
        ys = np.concatenate(
            [
                ks * eta,  # on the lattice
                (ks + 0.5) * eta,  # ties
                (ks + rng.uniform(-0.5, 0.5, ks.size)) * eta,
                np.nextafter((ks + 0.5) * eta, np.inf),
                [1e15 * eta, -3e17 * eta, 0.0, -0.0],
            ]
        )
        for rf in (1.0 + GRID_TOL, 1.25, 0.4, 1.5, 2.0, 2.7):
            r = rf * eta
            for y in ys:
                assert KS._axis_ends(y, r, eta) == KR._axis_range(y, r, eta), (y, r, eta)


def test_side_box_of_an_astronomically_far_flow_is_the_sink_slab():
    """A finite flow beyond 2^63 lattice steps: the side box is the slab beyond the lattice (its row: the sink only),
    not an inverted box (the int64 conversion of the nearest point would overflow)."""
    eta, k = 0.05, 2
    g = _grid(False, eta)
    la = LatticeArgs(g)
    Ad = np.eye(2)
    C = np.array([[1e30, 0.0], [-1e30, 0.0]])
    r = eta * (1 + GRID_TOL)
    N = g.n_states
    succ = np.full((N, k), -1, g.index_dtype)
    per_block = np.add.reduceat(np.ones(N * k, np.int64), np.arange(0, N * k, KR.BOX_BLOCK * k))
    offsets = np.concatenate([[0], np.cumsum(per_block)])
    rows = np.empty(N * k, np.int64)
    lo, hi = np.empty((N * k, 2), np.int64), np.empty((N * k, 2), np.int64)
    fin = np.ones(N * k, np.bool_)
    sargs = (la.is_box, la.s2l, la.k_lo, la.shape, eta, Ad, C, r)
    KS.linear_side_blocks(offsets, succ.reshape(-1), 0, *sargs, rows, lo, hi, fin)
    assert fin.all()
    assert np.all(lo[0::2, 0] == g.shape[0]) and np.all(hi[0::2, 0] == g.shape[0])
    assert np.all(lo[1::2, 0] == -1) and np.all(hi[1::2, 0] == -1)
    assert np.all(lo <= hi)


def _marks_reference(succ, nblocks):
    """One bit per state with a successor -1, ``MARK_WORDS`` uint64 words per block (NumPy)."""
    has = np.zeros(nblocks * KR.BOX_BLOCK, np.uint64)
    has[: succ.shape[0]] = (succ == -1).any(axis=1)
    bits = has.reshape(-1, 64) << np.arange(64, dtype=np.uint64)
    return np.bitwise_or.reduce(bits, axis=1)


@pytest.mark.parametrize("union", [False, True])
@pytest.mark.parametrize("frac", [0.0, 0.6])
def test_sink_marks_and_the_side_boxes_through_them(union, frac):
    eta, k = 0.05, 6
    rng = np.random.default_rng(31 + 2 * union + int(10 * frac))
    g = _grid(union, eta)
    la = LatticeArgs(g)
    Ad, C = _system(rng, eta, k, ties=False)
    r = eta * (1 + GRID_TOL) + frac * eta
    N, start = g.n_states, 7
    M = N - start
    nb = -(-M // KR.BOX_BLOCK)
    args = (la.is_box, la.s2l, la.l2s, la.k_lo, la.shape, la.strides, eta, Ad, C, r, 1)
    outs = []
    rows_k = lambda *a: KR._linear_box_rows_k(*a, np.zeros(1, np.int64))  # noqa: E731 - not encoded
    for fn in (rows_k, KR._linear_box_pairs_k):
        succ = np.empty((M, k), g.index_dtype)
        codes = np.empty((M, k), np.uint8)
        sinks = np.empty(nb, np.int64)
        marks = np.full(nb * KR.MARK_WORDS, 12345, np.uint64)
        nbad = fn(start, N, *args, succ, codes, sinks, marks)  # 0.6: some boxes beyond the bound (both agree)
        np.testing.assert_array_equal(marks, _marks_reference(succ, nb))
        outs.append((np.int64(nbad), succ, codes, sinks, marks))
    for a, b in zip(*outs):
        np.testing.assert_array_equal(a, b)
    _, succ, _, sinks, marks = outs[0]
    assert 0 < np.count_nonzero(marks) and sinks.sum() > 0
    offsets = np.zeros(nb + 1, np.int64)
    np.cumsum(sinks, out=offsets[1:])
    ns = int(offsets[-1])
    sargs = (la.is_box, la.s2l, la.k_lo, la.shape, eta, Ad, C, r)
    got = []
    for mk in (marks, None):
        rows = np.full(ns, -5, np.int64)
        lo, hi = np.full((ns, 2), -9, np.int64), np.full((ns, 2), -9, np.int64)
        fin = np.ones(ns, np.bool_)
        KS.linear_side_blocks(offsets, succ.reshape(-1), start, *sargs, rows, lo, hi, fin, mk)
        got.append((rows, lo, hi, fin))
    for a, b in zip(*got):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(got[0][0], np.flatnonzero(succ.reshape(-1) == -1))


@pytest.mark.parametrize("union", [False, True])
@pytest.mark.parametrize("far", [False, True])
@pytest.mark.parametrize("frac", [0.0, 0.45, 0.6])
def test_encoded_side_boxes_equal_the_side_pass(union, far, frac):
    """Phase 1 leaving the side boxes encoded (``enc``) and ``side_decode``: the outputs of ``linear_side_blocks``
    (flows far beyond the lattice, astronomically far, non-finite; radii in and out of the window: 0.6 not encoded)."""
    eta, k = 0.05, 8
    rng = np.random.default_rng(41 + 2 * union + far + int(100 * frac))
    g = _grid(union, eta)
    la = LatticeArgs(g)
    Ad, C = _system(rng, eta, k, ties=False)
    if far:
        C[0], C[1], C[2], C[3], C[4] = [40.0, -3.0], [np.inf, 0.0], [0.0, np.nan], [1e30, 0.1], [-0.2, -1e300]
    r = eta * (1 + GRID_TOL) + frac * eta
    N, start = g.n_states, 4
    M = N - start
    nb = -(-M // KR.BOX_BLOCK)
    args = (la.is_box, la.s2l, la.l2s, la.k_lo, la.shape, la.strides, eta, Ad, C, r, 1)
    sargs = (la.is_box, la.s2l, la.k_lo, la.shape, eta, Ad, C, r)
    outs = []
    for want_enc in (True, False):
        succ = np.full((M, k), -7, g.index_dtype)
        codes = np.full((M, k), 99, np.uint8)
        sinks = np.empty(nb, np.int64)
        marks = np.empty(nb * KR.MARK_WORDS, np.uint64)
        enc = np.ones(1, np.int64)
        with np.errstate(invalid="ignore", over="ignore"):
            nbad = KR.linear_box_codes(start, N, *args, succ, codes, sinks, marks, enc if want_enc else None)
        encoded = want_enc and bool(enc[0])
        assert encoded == (want_enc and frac < 0.5)
        offsets = np.zeros(nb + 1, np.int64)
        np.cumsum(sinks, out=offsets[1:])
        ns = int(offsets[-1])
        rows = np.full(ns, -5, np.int64)
        lo, hi = np.full((ns, 2), -9, np.int64), np.full((ns, 2), -9, np.int64)
        fin = np.ones(ns, np.bool_)
        if encoded:
            assert np.any(succ < -1)  # left encoded until the decode
            KS.side_decode(offsets, marks, k, succ.reshape(-1), codes.reshape(-1), la.shape, rows, lo, hi, fin)
        else:
            KS.linear_side_blocks(offsets, succ.reshape(-1), start, *sargs, rows, lo, hi, fin, marks)
        outs.append((np.int64(nbad), succ, codes, sinks, rows, fin, lo[fin], hi[fin]))
    for a, b in zip(*outs):
        np.testing.assert_array_equal(a, b)
    assert outs[0][4].size > 0 and ((not far) or not outs[0][5].all())


@pytest.mark.parametrize("union", [False, True])
def test_box_codes_in_thread_pieces_equal_one_call(union):
    """``linear_box_codes`` runs its kernel over pieces of whole blocks in threads: the same outputs as one call."""
    import numba

    eta, k = 0.01, 3
    rng = np.random.default_rng(53 + union)
    g = _grid(union, eta)
    assert g.n_states > 8 * KR.BOX_BLOCK  # at least two threads' pieces
    la = LatticeArgs(g)
    Ad, C = _system(rng, eta, k, ties=False)
    r = eta * (1 + GRID_TOL) + 0.2 * eta
    N, start = g.n_states, 3
    M = N - start
    nb = -(-M // KR.BOX_BLOCK)
    args = (la.is_box, la.s2l, la.l2s, la.k_lo, la.shape, la.strides, eta, Ad, C, r, 1)
    outs = []
    for threads in (2, 1):
        old = numba.get_num_threads()
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        try:
            succ = np.empty((M, k), g.index_dtype)
            codes = np.empty((M, k), np.uint8)
            sinks = np.empty(nb, np.int64)
            marks = np.empty(nb * KR.MARK_WORDS, np.uint64)
            enc = np.ones(1, np.int64)
            nbad = KR.linear_box_codes(start, N, *args, succ, codes, sinks, marks, enc)
        finally:
            numba.set_num_threads(old)
        outs.append((np.int64(nbad), enc, succ, codes, sinks, marks))
    for a, b in zip(*outs):
        np.testing.assert_array_equal(a, b)
    assert outs[0][1][0] == 1 and np.any(outs[0][2] < -1)


@pytest.mark.parametrize("union", [False, True])
def test_side_decode_in_thread_pieces_equal_one_call(union):
    """``side_decode`` decodes the sink blocks in pieces over threads: the same side table and restored outputs as
    one thread, and as ``linear_side_blocks`` (the side pass from the flows)."""
    import numba

    eta, k = 0.01, 3
    rng = np.random.default_rng(61 + union)
    g = _grid(union, eta)
    la = LatticeArgs(g)
    Ad, C = _system(rng, eta, k, ties=False)
    r = eta * (1 + GRID_TOL) + 0.2 * eta
    N, start = g.n_states, 3
    M = N - start
    nb = -(-M // KR.BOX_BLOCK)
    args = (la.is_box, la.s2l, la.l2s, la.k_lo, la.shape, la.strides, eta, Ad, C, r, 1)
    sargs = (la.is_box, la.s2l, la.k_lo, la.shape, eta, Ad, C, r)
    outs = []
    for mode in (2, 1, "side pass"):
        succ = np.empty((M, k), g.index_dtype)
        codes = np.empty((M, k), np.uint8)
        sinks = np.empty(nb, np.int64)
        marks = np.empty(nb * KR.MARK_WORDS, np.uint64)
        enc = np.ones(1, np.int64) if mode != "side pass" else None
        KR.linear_box_codes(start, N, *args, succ, codes, sinks, marks, enc)
        offsets = np.zeros(nb + 1, np.int64)
        np.cumsum(sinks, out=offsets[1:])
        ns = int(offsets[-1])
        rows = np.full(ns, -5, np.int64)
        lo, hi = np.full((ns, 2), -9, np.int64), np.full((ns, 2), -9, np.int64)
        fin = np.ones(ns, np.bool_)
        if mode == "side pass":
            KS.linear_side_blocks(offsets, succ.reshape(-1), start, *sargs, rows, lo, hi, fin, marks)
        else:
            assert enc[0] == 1 and np.any(succ < -1)
            # enough sink blocks for several pieces
            assert np.count_nonzero(np.diff(offsets)) >= 8
            old = numba.get_num_threads()
            numba.set_num_threads(min(mode, numba.config.NUMBA_NUM_THREADS))
            try:
                KS.side_decode(offsets, marks, k, succ.reshape(-1), codes.reshape(-1), la.shape, rows, lo, hi, fin)
            finally:
                numba.set_num_threads(old)
        outs.append((succ, codes, rows, fin, lo, hi))
    for other in outs[1:]:
        for a, b in zip(outs[0], other):
            np.testing.assert_array_equal(a, b)
    assert outs[0][2].size > 0 and not np.any(outs[0][0] < -1)
