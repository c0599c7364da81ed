"""Implicit successor boxes (issue 12 item 1): ``abstract(..., successors="all")`` stores one box per pair.

Every test compares with an independent computation: the previous explicit builder (``relation="csr"``, the ball
kernels ``ball_count`` / ``ball_fill``, kept as the reference), the pure-NumPy row definition
``SuccessorBoxes.to_csr`` and the brute-force ``reference_abstraction.ball_rows``: both case studies on coarse grids
(linear and nonlinear), Box and BoxUnion domains, random systems and random flows and radii (hypothesis, seeded), the
ranges built separately and in any order, ``post``, ``n_transitions``, save / load round trips.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import reference_abstraction as ref
from stochabs_nb._kernels import abstraction as K
from stochabs_nb.abstraction import SymbolicModel, abstract, estimate_memory
from stochabs_nb.abstraction import ranges as R
from stochabs_nb.abstraction.boxes import SuccessorBoxes
from stochabs_nb.abstraction.plan import LatticeArgs, plan_build
from stochabs_nb.sets import Box, BoxUnion
from stochabs_nb.sets.grid import GRID_TOL, Grid
from stochabs_nb.studies import cases
from stochabs_nb.systems import LinearSystem, NonlinearSystem

_HYP = settings(max_examples=20, deadline=None, derandomize=True, database=None)


@pytest.fixture(scope="module")
def dc():
    return cases.dc_motor().system


@pytest.fixture(scope="module")
def pend():
    return cases.pendulum().system


def _union():
    return BoxUnion([Box([-1, -1], [0, 1]), Box([0, -1], [1, 0]), Box([0.5, 0.5], [1, 1])])


def _same_relation(mb, mc):
    """``mb`` (boxes) and ``mc`` (explicit CSR) hold the same relation, by the NumPy definition and the kernels."""
    assert mb.boxes is not None and mb.post_indptr is None and mc.boxes is None
    np.testing.assert_array_equal(mb.successors, mc.successors)
    ip, ix = mb.boxes.to_csr()
    np.testing.assert_array_equal(ip, mc.post_indptr)
    np.testing.assert_array_equal(ix, mc.post_indices)
    assert ix.dtype == mc.post_indices.dtype
    ip2, ix2 = mb.boxes.csr()
    np.testing.assert_array_equal(ip2, mc.post_indptr)
    np.testing.assert_array_equal(ix2, mc.post_indices)
    assert mb.n_transitions == mc.n_transitions == ix.size
    np.testing.assert_array_equal(mb.boxes.row_counts(), np.diff(mc.post_indptr))
    w = mb.with_csr()
    np.testing.assert_array_equal(w.post_indices, mc.post_indices)
    assert w.boxes is mb.boxes and w.with_csr() is w


# ------------------------------------------------------------------------------------------------
# the case studies through abstract()
# ------------------------------------------------------------------------------------------------
def test_dc_motor_boxes_equal_the_explicit_builder(dc):
    kw = dict(successors="all", progress=False, chunk_size=37)
    mb = abstract(dc, 0.01, 0.25, 0.1, **kw)
    mc = abstract(dc, 0.01, 0.25, 0.1, relation="csr", **kw)
    _same_relation(mb, mc)
    big = abstract(dc, 0.01, 0.05, 0.1, successors="all", progress=False)  # 40 401 states, default chunks
    big_c = abstract(dc, 0.01, 0.05, 0.1, successors="all", progress=False, relation="csr")
    np.testing.assert_array_equal(big.successors, big_c.successors)
    ip, ix = big.boxes.csr()
    np.testing.assert_array_equal(ip, big_c.post_indptr)
    np.testing.assert_array_equal(ix, big_c.post_indices)
    assert mb.boxes.codes.dtype == np.uint8 and mb.boxes.shapes.shape == (16, 2, 2)
    assert mb.boxes.outside_pairs.size > 0  # pairs leave the domain: the side table is exercised
    both = abstract(dc, 0.01, 0.25, 0.1, relation="both", **kw)
    np.testing.assert_array_equal(both.post_indices, mc.post_indices)
    np.testing.assert_array_equal(both.boxes.codes, mb.boxes.codes)
    assert mb.memory_bytes < mc.memory_bytes


def test_pendulum_boxes_equal_the_explicit_builder(pend):
    kw = dict(successors="all", progress=False)
    mb = abstract(pend, 3.0, 0.15, 0.5, **kw)
    mc = abstract(pend, 3.0, 0.15, 0.5, relation="csr", **kw)
    _same_relation(mb, mc)


def test_union_domains_linear_and_nonlinear():
    D = _union()
    A = np.array([[-0.3, 1.2], [-1.0, -0.4]])
    lin = LinearSystem(A, np.array([[0.0], [1.0]]), [0.05 * np.eye(2)], U=Box([-1], [1]), D=D, name="U-lin")
    kw = dict(successors="all", progress=False)
    _same_relation(abstract(lin, 0.7, 0.1, 0.5, **kw), abstract(lin, 0.7, 0.1, 0.5, relation="csr", **kw))

    def f(x, u):
        return np.array([x[1], -np.sin(x[0]) - 0.3 * x[1] + u[0]])

    nl = NonlinearSystem(f, n=2, m=1, U=Box([-1], [1]), D=D, name="U-pend")
    mb = abstract(nl, 0.5, 0.125, 0.5, **kw)
    mc = abstract(nl, 0.5, 0.125, 0.5, relation="csr", **kw)
    _same_relation(mb, mc)
    # some rows meet a hole of the union: -1 first with states after it
    ip, ix = mc.post_indptr, mc.post_indices
    assert any(ix[a] == -1 and b - a > 1 for a, b in zip(ip[:-1], ip[1:]))


@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 3),
    union=st.booleans(),
    tau=st.sampled_from([0.1, 0.4, 1.0]),
)
@_HYP
def test_random_linear_systems(seed, n, union, tau):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) * 0.8
    B = rng.standard_normal((n, 1))
    lo = -1.0 - rng.random(n)
    hi = 1.0 + rng.random(n)
    D = Box(lo, hi)
    if union:
        mid = 0.5 * (lo + hi)
        D = BoxUnion([Box(lo, mid), Box(mid, hi)])
    sys_ = LinearSystem(A, B, [0.05 * np.eye(n)], U=Box([-1], [1]), D=D, name="rand")
    eta = {1: 0.13, 2: 0.31, 3: 0.53}[n]
    kw = dict(successors="all", progress=False, chunk_size=int(rng.integers(3, 40)))
    mb = abstract(sys_, tau, eta, 0.5, **kw)
    mc = abstract(sys_, tau, eta, 0.5, relation="csr", **kw)
    _same_relation(mb, mc)
    rows = ref.ball_rows(mb.grid, _flows(sys_, mb, tau), ref.default_radius(eta))
    for p in rng.choice(mb.successors.size, size=min(25, mb.successors.size), replace=False):
        s, j = divmod(int(p), mb.n_inputs)
        assert mb.post(s, j).tolist() == rows[p]


def _flows(sys_, m, tau):
    Ad, Bd = ref.discretise(sys_.A, sys_.B, tau)
    return ref.linear_flow(m.grid, Ad, ref.input_offsets(Bd, m.inputs)).reshape(-1, sys_.n)


# ------------------------------------------------------------------------------------------------
# the kernels on random flows and radii, against the ball kernels of the explicit builder
# ------------------------------------------------------------------------------------------------
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 4), union=st.booleans())
@_HYP
def test_box_kernels_equal_the_ball_kernels(seed, n, union):
    rng = np.random.default_rng(seed)
    lo, hi = -np.ones(n), np.ones(n) + 0.3 * rng.random(n)
    D = Box(lo, hi) if not union else BoxUnion([Box(lo, 0.5 * (lo + hi)), Box(0.5 * (lo + hi), hi)])
    eta = [0.1, 0.25, 0.5, 0.7][n - 1]
    g = Grid(D, eta)
    la = LatticeArgs(g)
    P = 400
    Y = rng.uniform(-1.5, 1.6, (P, n))
    ties = rng.random(P) < 0.3  # half-lattice ties and exact lattice points
    Y[ties] = (np.round(Y[ties] / eta * 2) / 2) * eta
    Y[rng.random(P) < 0.03, 0] = np.nan
    Rr = eta * (1 + GRID_TOL) + rng.uniform(0, 0.25 * eta, P) * (rng.random(P) < 0.5)
    cnt = np.empty(P, np.int64)
    K.ball_count(Y, Rr, eta, la.k_lo, la.shape, la.strides, la.is_box, la.l2s, cnt)
    ip = np.concatenate([[0], np.cumsum(cnt)])
    ix = np.empty(int(ip[-1]), np.int64)
    K.ball_fill(Y, Rr, eta, la.k_lo, la.shape, la.strides, la.is_box, la.l2s, ip, ix)
    # the same rows through the box kernels, as a 1-input model of P "states" on a P-state grid
    succ = np.empty(P, np.int64)
    codes = np.empty(P, R.code_dtype(n))
    flags = np.empty(P, np.int8)
    K.box_codes(Y, Rr, eta, la.k_lo, la.shape, la.strides, la.is_box, la.l2s, 1, succ, codes, flags)
    assert not np.any(flags == K.BOX_BAD)
    near = np.array([K._nearest(y, eta, la.k_lo, la.shape, la.strides, la.is_box, la.l2s) for y in Y])
    np.testing.assert_array_equal(succ, near)
    rows = np.flatnonzero(flags == K.BOX_OUTSIDE)
    olo = np.empty((rows.size, n), np.int64)
    ohi = np.empty((rows.size, n), np.int64)
    K.side_boxes(Y, Rr, rows, eta, la.k_lo, olo, ohi)
    # every box, coded ones decoded, as a side-table entry of a model of at least P pairs (no state successors)
    shapes = R.shape_table(n)
    blo = np.zeros((P, n), np.int64)
    bhi = np.zeros((P, n), np.int64)
    coded = flags == K.BOX_CODED
    c = g.multi_index(succ[coded]) - g.k_lo
    blo[coded] = c + shapes[codes[coded], 0]
    bhi[coded] = c + shapes[codes[coded], 1]
    blo[rows], bhi[rows] = olo, ohi
    has = np.flatnonzero(flags != K.BOX_NONE)
    k = -(-P // g.n_states)
    bx = SuccessorBoxes(
        g,
        np.full((g.n_states, k), -1, g.index_dtype),
        np.zeros((g.n_states, k), np.uint8),
        shapes,
        has.astype(np.int64),
        blo[has],
        bhi[has],
    )
    got_ip, got_ix = bx.csr(start=0, stop=P)
    np.testing.assert_array_equal(got_ip, ip)
    np.testing.assert_array_equal(got_ix, ix)
    for p in rng.choice(P, size=40, replace=False):  # the NumPy definition of the rows too
        assert bx.row_reference(int(p)).tolist() == ix[ip[p] : ip[p + 1]].tolist()


def test_shape_table_and_offset_bound():
    for n in (1, 2, 3):
        t = R.shape_table(n)
        assert t.shape == (4**n, 2, n) and t.dtype == np.int16
        assert np.all(t[:, 0] <= 0) and np.all(t[:, 1] >= 0) and np.all(np.abs(t) <= 1)
        assert len({tuple(x.ravel()) for x in t}) == t.shape[0]  # one code per shape
        # the kernel's mixed radix: digits a * 2 + b, first axis most significant
        a, b = -t[:, 0].astype(int), t[:, 1].astype(int)
        code = np.zeros(t.shape[0], int)
        for i in range(n):
            code = code * 4 + a[:, i] * 2 + b[:, i]
        np.testing.assert_array_equal(code, np.arange(t.shape[0]))
    assert R.offset_bound(0.1) == 1 and R.offset_bound(1.0, 1.6) == 2
    assert R.code_dtype(4) == np.uint8 and R.code_dtype(5) == np.uint16 and R.code_dtype(8) == np.uint16
    assert R.boxes_supported(8) and not R.boxes_supported(9)


# ------------------------------------------------------------------------------------------------
# ranges built separately agree with the in-process build
# ------------------------------------------------------------------------------------------------
def test_ranges_built_separately_agree(dc):
    m = abstract(dc, 0.01, 0.1, 0.1, successors="all", progress=False)
    plan = plan_build(dc, 0.01, 0.1, 0.1, "all")
    grid = Grid(dc.D, plan.eta)
    N, k = grid.n_states, plan.inputs.shape[0]
    succ = np.full((N, k), -7, grid.index_dtype)
    codes = np.full((N, k), 99, R.code_dtype(2))
    cuts = [0, 5, 1000, 1001, 4321, N]
    order = [3, 0, 4, 2, 1]  # out of order, each with a fresh context (another process)
    entries = []
    for i in order:
        a, b = cuts[i], cuts[i + 1]
        ctx = R.prepare_range(dc, grid, plan)
        entries.append(R.build_range(dc, grid, plan, a, b, succ[a:b], codes[a:b], context=ctx))
    bx = R.assemble(grid, succ, codes, entries, ctx.bound)
    np.testing.assert_array_equal(succ, m.successors)
    np.testing.assert_array_equal(codes, m.boxes.codes)
    np.testing.assert_array_equal(bx.outside_pairs, m.boxes.outside_pairs)
    np.testing.assert_array_equal(bx.outside_lo, m.boxes.outside_lo)
    np.testing.assert_array_equal(bx.outside_hi, m.boxes.outside_hi)
    with pytest.raises(ValueError, match="successors_out"):
        R.build_range(dc, grid, plan, 0, 5, succ[:4], codes[:5])
    with pytest.raises(ValueError, match="successors='all'"):
        R.prepare_range(dc, grid, plan_build(dc, 0.01, 0.1, 0.1, "nearest"))


# ------------------------------------------------------------------------------------------------
# the model's API
# ------------------------------------------------------------------------------------------------
def test_post_and_n_transitions(dc):
    mb = abstract(dc, 0.01, 0.2, 0.1, successors="all", progress=False)
    mc = mb.with_csr()
    for s in (0, 7, mb.n_states - 1):
        for j in (0, mb.n_inputs - 1):
            a, b = mc.post_indptr[s * mb.n_inputs + j], mc.post_indptr[s * mb.n_inputs + j + 1]
            assert mb.post(s, j).tolist() == mc.post_indices[a:b].tolist() == mc.post(s, j).tolist()
    mn = abstract(dc, 0.01, 0.2, 0.1, progress=False)
    assert mn.post(3, 2).tolist() == [int(mn.successors[3, 2])] and mn.n_transitions == mn.successors.size
    with pytest.raises(ValueError, match="state"):
        mb.post(mb.n_states, 0)
    with pytest.raises(ValueError, match="input_index"):
        mb.post(0, -1)
    with pytest.raises(ValueError, match="nearest"):
        mn.with_csr()
    with pytest.raises(ValueError, match="relation"):
        abstract(dc, 0.01, 0.2, 0.1, successors="all", relation="dense", progress=False)
    r = repr(mb)
    assert "relation=boxes" in r and "\n" not in r and len(r) < 200
    h = mb._repr_html_()
    assert "<table" in h and "boxes" in h


def test_memory_estimate_counts_the_boxes(dc):
    D = dc.D
    eta16 = 0.01 / 4
    near = estimate_memory(D, eta16, 11, "nearest")
    boxes = estimate_memory(D, eta16, 11, "all")
    csr = estimate_memory(D, eta16, 11, "all", relation="csr")
    assert near < boxes < 2 * near < csr
    assert boxes < 3 * 2**30  # the 16x DC grid fits easily
    m = abstract(dc, 0.01, 0.1, 0.1, successors="all", progress=False)
    assert m.memory_bytes <= estimate_memory(D, 0.1, 11, "all")


def test_save_load_roundtrip_boxes(tmp_path, pend):
    mb = abstract(pend, 3.0, 0.15, 0.5, successors="all", progress=False)
    m2 = SymbolicModel.load(mb.save(tmp_path / "b"), system=pend)
    assert m2.post_indptr is None and m2.boxes is not None
    for name in ("successors", "codes", "shapes", "outside_pairs", "outside_lo", "outside_hi"):
        np.testing.assert_array_equal(getattr(m2.boxes, name), getattr(mb.boxes, name))
    assert not m2.boxes.codes.flags.writeable
    np.testing.assert_array_equal(m2.with_csr().post_indices, mb.with_csr().post_indices)
    m3 = SymbolicModel.load(mb.with_csr().save(tmp_path / "both"))
    assert m3.boxes is not None and m3.post_indptr is not None
    assert m3.n_transitions == mb.n_transitions


@pytest.mark.parametrize("union", [False, True])
def test_linear_box_kernels_block_and_pair_forms_agree(union):
    """The vectorised block kernel and the per-pair form (taken for lattices beyond 2^52) write the same outputs."""
    rng = np.random.default_rng(7 + union)
    D = Box([-1, -1, -0.5], [1, 1.2, 0.7])
    if union:
        D = BoxUnion([Box([-1, -1, -0.5], [0, 1.2, 0.7]), Box([0, -1, -0.5], [1, 0, 0.2])])
    g = Grid(D, 0.1)
    la = LatticeArgs(g)
    Ad = np.eye(3) + 0.3 * rng.standard_normal((3, 3))
    C = 0.2 * rng.standard_normal((5, 3))
    N, k = g.n_states, 5
    r = 0.1 * (1 + GRID_TOL)
    outs = []
    from stochabs_nb._kernels import relation as KR

    for fn in (KR._linear_box_rows, KR._linear_box_pairs):
        succ = np.full((N - 3, k), -7, g.index_dtype)
        codes = np.full((N - 3, k), 99, np.uint8)
        sinks = np.empty(-(-(N - 3) // K.BOX_BLOCK), np.int64)
        args = (la.is_box, la.s2l, la.l2s, la.k_lo, la.shape, la.strides, 0.1, Ad, C, r, 1)
        assert fn(3, N, *args, succ, codes, sinks) == 0
        outs.append((succ, codes, sinks))
    for a, b in zip(*outs):
        np.testing.assert_array_equal(a, b)
    assert outs[0][2].sum() == np.count_nonzero(outs[0][0] == -1) > 0


def test_linear_rows_cover_the_exact_flow_far_from_the_origin():
    """A row holds every lattice point within eta of the EXACT flow: the radius adds the proved rounding bound.

    An integrator x+ = x + u with u = eta on D = [1e7, 1e7 + 0.2], eta = 1e-2: the exact successor of k eta is
    (k + 1) eta, so its row must hold the states s, s + 1, s + 2 (the rounding near 1e7 is ~4e-9, far larger than
    the 1e-12 eta of GRID_TOL, and within the design's allowance 1e-6 eta, which the build enforces); the grid
    itself stays in D (no lattice point below 1e7 or above 1e7 + 0.2)."""
    from stochabs_nb.systems import LinearSystem

    eta, x0 = 1e-2, 1e7
    sysm = LinearSystem(A=[[0.0]], B=[[1.0]], sigmas=[[[0.0]]], U=Box([-1], [1]), D=Box([x0], [x0 + 0.2]))
    for rel in ("boxes", "csr"):
        m = abstract(sysm, 1.0, eta, successors="all", inputs=np.array([[eta]]), relation=rel)
        pts = m.grid.points()[:, 0]
        assert pts.min() >= x0 - 1e-6 * eta and pts.max() <= x0 + 0.2 + 1e-6 * eta
        assert m.max_integration_error > 0 and m.integration_error_rigorous
        k = np.rint(pts / eta).astype(np.int64)
        for s in range(m.n_states):
            exact = (k[s] + 1) * eta  # the exact flow, in exact integer arithmetic on the lattice
            want = {t for t in range(m.n_states) if abs(int(k[t]) - (int(k[s]) + 1)) <= 1}
            row = {int(v) for v in m.post(s, 0)}
            assert want <= row, (rel, s, exact, sorted(row))
