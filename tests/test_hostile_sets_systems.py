"""Hostile inputs to the sets and systems layers (issue 11, defect classes 2, 4, 5, 6).

Every public constructor and function of :mod:`stochabs_nb.sets` and :mod:`stochabs_nb.systems` either returns a
sane result or raises a ValueError whose message names the parameter: no TypeError, OverflowError,
ZeroDivisionError, no complex value cut to its real part, no enumeration or allocation before the refusal.
"""

from __future__ import annotations

import os
import re
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

sys.path.insert(0, os.path.dirname(__file__))
from hostile import EXTREME_FLOATS, JUNK_SCALARS, assert_clean, junk_arrays, junk_scalars, run_isolated  # noqa: E402

from stochabs_nb.core.memory import MemoryBudgetError  # noqa: E402
from stochabs_nb.sets import Box, BoxUnion, ErodedSet, FiniteSet, as_set  # noqa: E402
from stochabs_nb.sets import intervals as iv  # noqa: E402
from stochabs_nb.sets.grid import Grid, axis_range, count_points, index_dtype  # noqa: E402
from stochabs_nb.systems import JacobianEnclosure, LinearSystem, NonlinearSystem, inf_norm  # noqa: E402
from stochabs_nb.systems import expression as ex  # noqa: E402
from stochabs_nb.systems.codegen import numba_reason  # noqa: E402
from stochabs_nb.systems.system import _capped_vertices  # noqa: E402

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True, database=None)
FEW = settings(max_examples=30, deadline=None, derandomize=True, database=None)

U1 = Box([-1.0], [1.0])
D2 = Box([-1.0, -1.0], [1.0, 1.0])


def _pend(x, u):
    return np.array([x[1], -np.sin(x[0]) + u[0]])


def _raises(fn, *names, **kw):
    """``fn`` must raise a ValueError naming one of ``names`` (and nothing else)."""
    out = assert_clean(fn, names=names, **kw)
    assert isinstance(out, ValueError), f"accepted: {out!r}"
    return str(out)


# ----------------------------------------------------------------------------- boxes: hand-written cases
def test_box_refuses_empty_complex_and_junk_naming_the_corner():
    # before: Box([], []) was a 0-dimensional box; complex corners were cut to their real part
    assert "n >= 1" in _raises(lambda: Box([], []), "lo")
    assert "complex" in _raises(lambda: Box([0.0 + 1j], [2.0]), "lo")
    assert "complex" in _raises(lambda: Box(np.array([0.0]), np.array([1.0 + 0j])), "hi")
    _raises(lambda: Box(None, [1.0]), "lo")
    _raises(lambda: Box("0", "1"), "lo")
    _raises(lambda: Box([0.0], [object()]), "hi")
    _raises(lambda: Box([[0.0, 1.0]], [[1.0, 2.0]]), "lo")
    _raises(lambda: Box([0.0, 1.0], [1.0]), "lo", "hi")
    _raises(lambda: Box([0.0], [np.nan]), "hi")


def test_box_extreme_corners():
    # subnormal widths are boxes; corners so large that hi - lo overflows are refused (not an inf span)
    b = Box([1e-320], [1e-319])
    assert b.span > 0 and b.dim == 1
    assert "too large" in _raises(lambda: Box([-1e308], [1e308]), "lo", "hi")
    assert "too large" in _raises(lambda: Box([0.0], [1.7976931348623157e308]), "lo", "hi")
    big = Box([-1e300], [1e300])
    assert np.isfinite(big.span) and np.isfinite(big.center).all()


def test_box_methods_coerce_their_arguments():
    b = D2
    _raises(lambda: b.contains([0.0, 0.0, 0.0]), "x")
    _raises(lambda: b.contains("ab"), "x")
    _raises(lambda: b.contains([0.0, 1j]), "x")
    _raises(lambda: b.contains([0.0, 0.0], tol="1"), "tol")
    _raises(lambda: b.distance(None), "x")
    _raises(lambda: b.inflate(None), "r")
    _raises(lambda: b.inflate(-5.0), "r")
    _raises(lambda: b.sample(2.5, np.random.default_rng(0)), "k")
    _raises(lambda: b.sample(3, 0), "rng")
    _raises(lambda: b.contains_box(U1), "b")
    _raises(lambda: b.intersects(U1), "other")
    # valid calls are unchanged
    assert b.contains([[0.0, 0.0], [2.0, 0.0]]).tolist() == [True, False]
    assert b.distance(np.array([[3.0, 0.0]]))[0] == 2.0
    assert not b.contains([np.nan, 0.0])


def test_vertex_count_before_enumeration():
    # before: vertices() of a 24-dimensional box built a (2^24, 24) int64 bit matrix (3 GB) without a check
    b = Box(np.zeros(40), np.ones(40))
    assert b.n_vertices == 2**40
    assert "max_count" in _raises(lambda: b.vertices(max_count=4096), "max_count", "vertices")
    _raises(b.vertices, "vertices")  # refused by the memory budget, before allocating
    small = Box([0.0, 0.0, 0.0], [1.0, 2.0, 3.0])
    V = small.vertices(max_count=8)
    bits = ((np.arange(8)[:, None] >> np.arange(3)[None, :]) & 1).astype(bool)
    assert np.array_equal(V, np.where(bits, small.hi, small.lo))  # the same order as before
    u = BoxUnion([Box(np.zeros(30), np.ones(30)), Box(np.ones(30), 2 * np.ones(30))])
    assert u.n_vertices == 2 * 2**30
    _raises(lambda: u.vertices(max_count=10), "max_count")
    # a sufficient check that would enumerate 2^30 vertices answers "not shown" at once
    assert u.contains_box(Box(np.zeros(30), np.ones(30)))
    assert not u.contains_box(Box(0.5 * np.ones(30), 1.5 * np.ones(30)))
    assert FiniteSet([[0.0], [1.0]]).n_vertices == 2


def test_capped_vertices_for_sample_points():
    b = Box(np.zeros(24), np.ones(24))
    V = _capped_vertices(b)
    assert V.shape == (1024, 24) and set(np.unique(V)) <= {0.0, 1.0}
    assert np.array_equal(V[0], b.lo) and np.array_equal(V[1], b.hi)
    assert np.array_equal(_capped_vertices(D2), D2.vertices())


def test_boxunion_refuses_junk():
    # before: BoxUnion(5) raised TypeError ('int' object is not iterable)
    assert "boxes" in _raises(lambda: BoxUnion(5), "boxes")
    _raises(lambda: BoxUnion(None), "boxes")
    _raises(lambda: BoxUnion("ab"), "boxes")
    _raises(lambda: BoxUnion([]), "boxes")
    _raises(lambda: BoxUnion([([0.0], [1.0], [2.0])]), "boxes[0]")
    _raises(lambda: BoxUnion([Box([0.0], [1.0]), 3]), "boxes[1]")
    _raises(lambda: BoxUnion([([0.0], [1j])]), "boxes[0]")
    _raises(lambda: BoxUnion([Box([0.0], [1.0]), D2]), "dimension")
    u = BoxUnion([Box([0.0], [1.0]), ([2.0], [3.0])])
    assert len(u.boxes) == 2 and BoxUnion(Box([0.0], [1.0])).boxes == (Box([0.0], [1.0]),)
    assert BoxUnion([u]).boxes == u.boxes


def test_boxunion_sample_with_huge_volumes():
    u = BoxUnion([Box([-1e200] * 3, [1e200] * 3), Box([0.0] * 3, [1.0] * 3)])
    X = u.sample(50, np.random.default_rng(0))
    assert X.shape == (50, 3) and np.all(np.isfinite(X))


def test_finite_set_and_as_set():
    _raises(lambda: FiniteSet([]), "points")
    _raises(lambda: FiniteSet([[1j]]), "points")
    _raises(lambda: FiniteSet(None), "points")
    _raises(lambda: FiniteSet("ab"), "points")
    _raises(lambda: FiniteSet([[np.inf]]), "points")
    fs = FiniteSet([1.0, 2.0, 2.0])
    assert len(fs) == 2 and fs.contains([[1.0], [1.5]]).tolist() == [True, False]
    _raises(lambda: fs.contains([[1.0, 2.0]]), "x")
    # before: complex rows were cut to their real part, strings were parsed as numbers
    assert "complex" in _raises(lambda: as_set([[0.0, 1.0 + 1j]], "D"), "D")
    _raises(lambda: as_set("[[0, 1]]", "D"), "D")
    _raises(lambda: as_set(None, "U"), "U")
    _raises(lambda: as_set([[1.0, 0.0]], "D"), "D")
    _raises(lambda: as_set([[0.0, 1.0, 2.0]], "D"), "D")
    assert as_set([[0, 1], [2, 3]], "D") == Box([0, 2], [1, 3])


# ----------------------------------------------------------------------------- grids
def test_grid_extreme_eta_is_a_value_error():
    # before: Grid(D, 1e-320) raised OverflowError (cannot convert float infinity to integer)
    for eta in (1e-320, 5e-324, 1.5e-47):
        assert "eta" in _raises(lambda: Grid(D2, eta), "eta")
        assert "eta" in _raises(lambda: count_points(D2, eta), "eta")
    _raises(lambda: axis_range(0.0, 1.0, 1e-320), "eta")
    _raises(lambda: axis_range("0", 1.0, 0.1), "lo")
    for eta in JUNK_SCALARS:
        _raises(lambda: Grid(D2, eta), "eta")
    # a subnormal box with a subnormal eta is a grid like any other
    g = Grid(Box([0.0], [1e-319]), 1e-320)
    assert g.n_states == 11


@pytest.mark.parametrize("scale", [1e-6, 1e-3, 1.0, 1e3, 1e6])
def test_grid_exact_at_all_scales(scale):
    assert count_points(Box([-scale], [scale]), scale / 10) == 21
    assert count_points(Box([-scale, -scale], [scale, scale]), scale / 4) == 81
    u = BoxUnion([Box([0.0, 0.0], [scale, scale]), Box([0.5 * scale, 0.5 * scale], [2 * scale, scale])])
    g = Grid(u, scale / 4)
    assert g.n_states == count_points(u, scale / 4) == 37
    assert np.array_equal(g.nearest(g.points()), np.arange(37))


def test_union_grid_counted_and_refused_before_the_lattice():
    # before: a union-of-boxes domain allocated its dense lattice mask first (931 GiB in a design call)
    u = BoxUnion([Box([0.0, 0.0], [1.0, 1.0]), Box([0.5, 0.5], [2.0, 1.0])])
    k = 10**7  # exact, with no lattice built: |box 1| + |box 2| - |overlap|
    assert count_points(u, 1e-7) == (k + 1) ** 2 + (3 * k // 2 + 1) * (k // 2 + 1) - (k // 2 + 1) ** 2
    msg = _raises(lambda: Grid(u, 1e-7), "eta")
    assert "refused before allocating" in msg
    with pytest.raises(MemoryBudgetError, match=r"Choose eta >= ([0-9.e+-]+)") as exc:
        Grid(u, 1e-3, memory_budget=1_000_000)
    fit = float(re.search(r"Choose eta >= ([0-9.e+-]+)", str(exc.value)).group(1))
    g = Grid(u, fit, memory_budget=1_000_000)
    assert g.memory_bytes() <= 1_000_000 and g.n_states == count_points(u, fit)


def test_union_grid_refusal_under_rlimit_as():
    code = """
    import numpy as np
    from stochabs_nb.sets import Box, BoxUnion
    from stochabs_nb.sets.grid import Grid, count_points
    u = BoxUnion([Box([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]), Box([0.5, 0.5, 0.5], [2.0, 1.0, 1.0])])
    limit_memory()
    print("count", count_points(u, 1e-4))
    try:
        Grid(u, 1e-4)
    except ValueError as exc:
        print("refused:", type(exc).__name__, exc)
    """
    r = run_isolated(code, timeout=240, address_space=256 << 20)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "refused: MemoryBudgetError" in r.stdout and "eta" in r.stdout, r.stdout + r.stderr[-2000:]
    assert "MemoryError" not in r.stderr


@FEW
@given(
    st.lists(
        st.tuples(
            st.lists(st.integers(-6, 6), min_size=2, max_size=2), st.lists(st.integers(1, 5), min_size=2, max_size=2)
        ),
        min_size=1,
        max_size=4,
    ),
    st.sampled_from([0.25, 0.5, 1.0]),
)
def test_union_count_matches_dense_grid(members, eta):
    boxes = [Box(np.array(lo) * 0.5, np.array(lo) * 0.5 + np.array(w) * 0.5) for lo, w in members]
    u = BoxUnion(boxes) if len(boxes) > 1 else boxes[0]
    if eta > u.span:
        return
    g = Grid(u, eta)
    ks = {tuple(np.round(p / eta).astype(int)) for p in g.points()}
    assert count_points(u, eta) == g.n_states == len(ks)


def test_grid_queries_refuse_junk():
    u = BoxUnion([Box([0.0, 0.0], [1.0, 1.0]), Box([0.5, 0.5], [2.0, 1.0])])
    for g in (Grid(D2, 0.5), Grid(u, 0.25)):
        _raises(lambda: g.points([g.n_states]), "states")  # before: IndexError (union) or a wrong point (box)
        _raises(lambda: g.points([-1]), "states")
        _raises(lambda: g.points([0.5]), "states")
        _raises(lambda: g.points("a"), "states")
        _raises(lambda: g.multi_index(None), "states")
        _raises(lambda: g.nearest([0.0, 0.0, 0.0]), "x")
        _raises(lambda: g.nearest("ab"), "x")
        _raises(lambda: list(g.chunks(0)), "chunk_size")
        _raises(lambda: g.axis_values(5), "i")
        _raises(lambda: g.mask(D2, inflate="0.1"), "inflate")
        _raises(lambda: g.mask(U1), "region")
        assert g.nearest([[np.nan, 0.0], [1e300, 0.0], [np.inf, np.inf]]).tolist() == [-1, -1, -1]
    _raises(lambda: Grid(FiniteSet([1.0, 2.0]), 0.1), "domain")
    _raises(lambda: Grid("D", 0.1), "domain")
    _raises(lambda: index_dtype(-1), "count")


# ----------------------------------------------------------------------------- erosion and intervals
def test_eroded_set_and_intervals_refuse_junk():
    for r in (-1.0, np.nan, "0.1", None, 1j):
        _raises(lambda: ErodedSet(D2, r), "r")
    e = ErodedSet(D2, 0.1)
    _raises(lambda: e.contains([0.0]), "x")
    assert e.contains([[0.0, 0.0], [0.95, 0.0]]).tolist() == [True, False]
    # before: Interval(1j) was the point 0 (with a ComplexWarning), Interval("1") the point 1
    _raises(lambda: iv.Interval(1j), "lo")
    _raises(lambda: iv.Interval("1"), "lo")
    _raises(lambda: iv.Interval(0.0, None if False else "x"), "hi")
    _raises(lambda: iv.Interval([0.0, 1.0], [1.0, 2.0, 3.0]), "lo")
    _raises(lambda: iv.as_interval(np.array([1j])), "value", "complex")
    x = iv.Interval(-1.0, 2.0)
    _raises(lambda: iv.pow_int(x, 2.5), "k")  # before: int(2.5) = 2 silently
    _raises(lambda: iv.pow_int(x, "2"), "k")
    _raises(lambda: iv.pow_real(x, None), "c")
    _raises(lambda: iv.stack(5), "xs")
    _raises(lambda: iv.stack([]), "xs")
    _raises(lambda: iv.apply("nosuch", 1.0), "name")
    _raises(lambda: iv.apply("sin", "a"), "v")
    _raises(lambda: iv.Taylor(5), "coeffs")
    _raises(lambda: iv.Taylor([1j]), "coeffs")
    _raises(lambda: iv.Taylor.constant(1.0, 10**9), "order")
    _raises(lambda: iv.Taylor.variable(1.0, 2.5), "order")
    p = iv.pow_int(x, 2)
    assert p.lo == 0.0 and p.hi >= 4.0


# ----------------------------------------------------------------------------- systems: hand-written cases
def test_linear_system_names_the_bad_argument():
    # before: a 0x0 A was blamed on sigmas; complex A/B were cut to their real part
    assert "A" in _raises(lambda: LinearSystem(np.zeros((0, 0)), np.zeros((0, 1)), [], U1, D2), "A")
    assert "complex" in _raises(lambda: LinearSystem(-np.eye(2) + 0j, np.ones((2, 1)), [], U1, D2), "A")
    assert "complex" in _raises(lambda: LinearSystem(-np.eye(2), np.ones((2, 1)) * 1j, [], U1, D2), "B")
    _raises(lambda: LinearSystem(None, np.ones((2, 1)), [], U1, D2), "A")
    _raises(lambda: LinearSystem("eye", np.ones((2, 1)), [], U1, D2), "A")
    _raises(lambda: LinearSystem(-np.eye(2), None, [], U1, D2), "B")
    _raises(lambda: LinearSystem(-np.eye(2), np.ones((3, 1)), [], U1, D2), "B")
    _raises(lambda: LinearSystem(-np.eye(2), np.ones((2, 1)), [np.eye(2) * 1j], U1, D2), "sigmas")
    _raises(lambda: LinearSystem(-np.eye(2), np.ones((2, 1)), [1.0, 2.0], U1, D2), "sigmas")
    _raises(lambda: LinearSystem(-np.eye(2), np.ones((2, 1)), "s", U1, D2), "sigmas")
    _raises(lambda: LinearSystem(-np.eye(2), np.ones((2, 1)), [np.eye(3)], U1, D2), "sigmas")
    _raises(lambda: LinearSystem(-np.eye(2), np.ones((2, 1)), [], D2, D2), "U")
    _raises(lambda: LinearSystem(-np.eye(2), np.ones((2, 1)), [], U1, "D"), "D")
    _raises(lambda: LinearSystem(-np.eye(2), np.ones((2, 1)), [], U1, D2, name=None), "name")
    s = LinearSystem(-np.eye(2), [1.0, 0.0], [0.1 * np.eye(2)], U1, D2)
    assert s.B.shape == (2, 1) and s.p == 1
    _raises(lambda: s.f([0.0], [0.0]), "x")
    _raises(lambda: s.f([0.0, 0.0], "u"), "u")
    _raises(lambda: s.drift_batch([[0.0, 0.0, 0.0]], [0.0]), "X")
    _raises(lambda: s.sigma([1j, 0.0]), "x")
    _raises(lambda: s.check_origin(tol="a"), "tol")
    assert np.allclose(s.f([1.0, 0.0], [1.0]), [0.0, 0.0])


def test_input_grid_names_mu_and_counts_first():
    s = LinearSystem(-np.eye(2), np.ones((2, 1)), [], U1, D2)
    assert s.input_grid(0.5).shape == (5, 1)
    _raises(lambda: s.input_grid(None), "mu")
    _raises(lambda: s.input_grid(-0.1), "mu")
    _raises(lambda: s.input_grid("0.1"), "mu")
    assert "mu" in _raises(lambda: s.input_grid(3.0), "mu")  # before: "eta=3 exceeds span(D)"
    msg = _raises(lambda: s.input_grid(1e-13), "mu")
    assert "refused before allocating" in msg and "Choose mu >=" in msg
    _raises(lambda: s.input_grid(1e-320), "mu")


def test_nonlinear_system_refuses_bad_constants():
    # before: L_u=-1, L_x=nan, nan/inf jacobian_bounds and n=2.7 (-> 2) were accepted
    _raises(lambda: NonlinearSystem(_pend, 2, 1, U1, D2, L_u=-1), "L_u")
    _raises(lambda: NonlinearSystem(_pend, 2, 1, U1, D2, L_x=float("nan")), "L_x")
    _raises(lambda: NonlinearSystem(_pend, 2, 1, U1, D2, L_x=np.inf), "L_x")
    _raises(lambda: NonlinearSystem(_pend, 2, 1, U1, D2, Z="0.1"), "Z")
    _raises(lambda: NonlinearSystem(_pend, 2.7, 1, U1, D2), "n")
    _raises(lambda: NonlinearSystem(_pend, 2, 1.5, U1, D2), "m")
    _raises(lambda: NonlinearSystem(_pend, True, 1, U1, D2), "n")
    _raises(lambda: NonlinearSystem(_pend, 0, 1, U1, D2), "n")
    inf = np.full((2, 2), np.inf)
    nan = np.full((2, 2), np.nan)
    _raises(lambda: NonlinearSystem(_pend, 2, 1, U1, D2, jacobian_bounds=(-inf, inf)), "jacobian_bounds")
    _raises(lambda: NonlinearSystem(_pend, 2, 1, U1, D2, jacobian_bounds=(nan, nan)), "jacobian_bounds")
    _raises(lambda: NonlinearSystem(_pend, 2, 1, U1, D2, jacobian_bounds=5), "jacobian_bounds")
    _raises(lambda: NonlinearSystem(_pend, 2, 1, U1, D2, jacobian_bounds=(np.ones((2, 2)),)), "jacobian_bounds")
    _raises(
        lambda: NonlinearSystem(_pend, 2, 1, U1, D2, jacobian_bounds=(np.ones((2, 2)), np.zeros((2, 2)))),
        "jacobian_bounds",
    )
    _raises(
        lambda: NonlinearSystem(_pend, 2, 1, U1, D2, jacobian_bounds=(np.ones((2, 2)) * 1j, np.ones((2, 2)))),
        "jacobian_bounds",
    )
    _raises(lambda: NonlinearSystem(_pend, 2, 1, U1, D2, enclosure="R^n"), "enclosure")
    _raises(lambda: NonlinearSystem(_pend, 2, 1, U1, D2, params=3), "params")
    _raises(lambda: NonlinearSystem(_pend, 2, 1, U1, D2, diffusion=3), "diffusion")
    _raises(lambda: NonlinearSystem(_pend, 2, 1, U1, D2, jacobian="J"), "jacobian")
    _raises(lambda: NonlinearSystem("f", 2, 1, U1, D2), "f")
    s = NonlinearSystem(_pend, 2, 1, U1, D2, L_x=2, L_u=1.0, Z=0)
    assert (s.L_x, s.L_u, s.Z) == (2.0, 1.0, 0.0)


def _raise_drift(x, u):
    raise KeyError("boom")


def test_user_drift_and_diffusion_failures_name_them():
    _raises(lambda: NonlinearSystem(_raise_drift, 2, 1, U1, D2), "f(x, u)")
    _raises(lambda: NonlinearSystem(lambda x, u: None, 2, 1, U1, D2), "f(x, u)")
    _raises(lambda: NonlinearSystem(lambda x, u: "ab", 2, 1, U1, D2), "f(x, u)")
    assert "complex" in _raises(lambda: NonlinearSystem(lambda x, u: np.array([1j, 0.0]), 2, 1, U1, D2), "f(x, u)")
    assert "non-finite" in _raises(
        lambda: NonlinearSystem(lambda x, u: np.array([np.nan, 0.0]), 2, 1, U1, D2), "f(x, u)"
    )
    assert "shape" in _raises(lambda: NonlinearSystem(lambda x, u: np.array([x[0]]), 2, 1, U1, D2), "f(x, u)")
    _raises(lambda: NonlinearSystem(_pend, 2, 1, U1, D2, diffusion=lambda x: np.array([0.1 * x[0], 0.0])), "diffusion")
    _raises(lambda: NonlinearSystem(_pend, 2, 1, U1, D2, diffusion=lambda x: 1 / 0), "diffusion")
    _raises(lambda: NonlinearSystem(_pend, 2, 1, U1, D2, diffusion=lambda x: np.full((2, 1), np.nan)), "diffusion")
    _raises(lambda: NonlinearSystem(_pend, 2, 1, U1, D2, jacobian=lambda x, u: np.eye(3)), "jacobian")
    s = NonlinearSystem(_pend, 2, 1, U1, D2, diffusion=lambda x: np.array([[0.1 * x[0]], [0.0]]))
    assert s.p == 1


def _erf_drift(x, u):
    import scipy.special as sp

    return np.array([sp.erf(x[0]), x[1] + u[0]])


class _Holder:
    a = 1.0


_HOLDER = _Holder()


def _object_drift(x, u):
    return np.array([_HOLDER.a * x[0], x[1] + u[0]])


def test_numba_error_keeps_the_reason():
    # before: "Numba said: Failed in nopython mode pipeline (step: nopython frontend)" and nothing else
    s = NonlinearSystem(_object_drift, 2, 1, U1, D2)
    with pytest.raises(ex.UnsupportedDrift) as exc:
        s.drift_numba()
    msg = str(exc.value)
    assert "_HOLDER" in msg and "Cannot determine Numba type" in msg, msg
    assert "line" in msg and "_HOLDER.a * x[0]" in msg, msg
    assert "Failed in nopython mode pipeline" not in msg and "\x1b[" not in msg


def test_numba_reason_of_known_messages():
    raw = (
        "Failed in nopython mode pipeline (step: nopython frontend)\n\x1b[1mUnknown attribute 'erf' of type "
        "Module(<module 'scipy.special' from '/x/scipy/special/__init__.py'>)\n\x1b[1m\n"
        'File "model.py", line 5:\x1b[0m'
        "\n\x1b[1mdef f(x, u):\n\x1b[1m    return np.array([sp.erf(x[0]), x[1]])\n\x1b[0m    \x1b[1m^\x1b[0m\n\n"
        "During: typing of get attribute at model.py (5)"
    )
    r = numba_reason(Exception(raw))
    assert r == (
        "Unknown attribute 'erf' of type Module(scipy.special); at line 5 of model.py: "
        "`return np.array([sp.erf(x[0]), x[1]])`"
    )
    assert numba_reason(Exception("")) == "Exception('')"


def test_high_dimensional_system_does_not_enumerate_vertices():
    n = 24
    A = -np.eye(n)
    s = NonlinearSystem(lambda x, u: -x + u[0], n, 1, U1, Box(-np.ones(n), np.ones(n)), L_x=1.0)
    assert s.L_x == 1.0 and s.jacobian_enclosure(method="sampled", samples=10)[0].shape == (n, n)
    lin = LinearSystem(A, np.ones((n, 1)), [], U1, Box(-np.ones(n), np.ones(n)))
    assert lin.D.n_vertices == 2**24


def test_jacobian_enclosure_and_inf_norm():
    _raises(lambda: JacobianEnclosure(np.zeros((2, 2)), np.zeros((2, 3)), True), "hi")
    _raises(lambda: JacobianEnclosure(np.ones((2, 2)), np.zeros((2, 2)), True), "lo")
    _raises(lambda: JacobianEnclosure(np.full((2, 2), np.nan), np.zeros((2, 2)), True), "lo")
    _raises(lambda: JacobianEnclosure(np.zeros((2, 2)) * 1j, np.zeros((2, 2)), True), "lo")
    _raises(lambda: JacobianEnclosure(None, np.zeros((2, 2)), True), "lo")
    _raises(lambda: JacobianEnclosure(np.zeros((2, 2)), np.zeros((2, 2)), "yes"), "rigorous")
    _raises(lambda: JacobianEnclosure(np.zeros((2, 2)), np.zeros((2, 2)), True, "guess"), "source")
    _raises(lambda: JacobianEnclosure(np.zeros((2, 2)), np.zeros((2, 2)), True, scope="R"), "scope")
    J = JacobianEnclosure(-np.ones((2, 2)), np.full((2, 2), np.inf), True, "interval")
    lo, hi, rig = J
    assert rig and J.source == "interval" and np.isinf(hi).all()
    _raises(lambda: inf_norm("M"), "M")
    _raises(lambda: inf_norm([[1j]]), "M")
    assert inf_norm([[1.0, -2.0], [0.5, 0.5]]) == 3.0 and inf_norm([]) == 0.0


def test_expression_functions_refuse_junk():
    s = NonlinearSystem(_pend, 2, 1, U1, D2)
    e = ex.drift_expression(s)
    _raises(lambda: ex.drift_expression(_pend, 2.5, 1), "n")
    _raises(lambda: ex.drift_expression(_pend, 2, "1"), "m")
    _raises(lambda: ex.drift_expression(_pend, 2, 1, samples=0), "samples")
    _raises(lambda: ex.drift_expression(5, 2, 1), "f")
    _raises(lambda: ex.diffusion_expression(5, 2, 1), "sigma")
    _raises(lambda: e.evaluate(5, [0.0]), "x")
    _raises(lambda: e.evaluate([0.0, 0.0], [0.0], kind="complex"), "kind")
    _raises(lambda: ex.enclose_jacobian(e, D2, U1, subdivisions=2.5), "subdivisions")
    _raises(lambda: ex.enclose_jacobian(e, D2, U1, subdivisions=[2, 2]), "subdivisions")
    _raises(lambda: ex.enclose_jacobian(e, D2, U1, subdivisions=10**6), "subdivisions")
    _raises(lambda: ex.enclose_jacobian(e, D2, U1, max_boxes="many"), "max_boxes")
    _raises(lambda: ex.enclose_jacobian(e, D2, U1, hull=1), "hull")
    _raises(lambda: ex.enclose_jacobian("e", D2, U1), "expr")
    _raises(lambda: ex.enclose_jacobian(e, None, U1), "xbox")
    _raises(lambda: ex.enclose_jacobian(e, (np.zeros(2), np.ones(2) * 1j), U1), "hi")
    _raises(lambda: ex.enclose_drift(e, D2, Box([0.0, 0.0], [1.0, 1.0])), "ubox")
    _raises(lambda: ex.taylor_coefficients(e, D2, U1, order=2.5), "order")
    _raises(lambda: ex.apriori_enclosure(e, D2, U1, h=np.nan), "h")
    _raises(lambda: ex.apriori_enclosure(e, D2, U1, h=0.1, max_iter=0), "max_iter")
    _raises(lambda: ex.taylor_step(e, D2, U1, h=0.1, order=99), "order")
    jb = ex.enclose_jacobian(e, D2, U1)
    assert jb.dfdx.shape == (2, 2) and jb.n_boxes >= 1


# ----------------------------------------------------------------------------- property tests
@SETTINGS
@given(junk_arrays(), junk_arrays())
def test_prop_box(lo, hi):
    b = assert_clean(Box, lo, hi, names=("lo", "hi"))
    if isinstance(b, Box):
        assert b.dim >= 1 and np.all(b.lo < b.hi) and np.isfinite(b.span) and np.all(np.isfinite(b.center))


@SETTINGS
@given(junk_scalars())
def test_prop_box_scalar_corner(v):
    b = assert_clean(Box, v, 1.0, names=("lo",))
    if isinstance(b, Box):
        assert b.dim == 1 and b.lo[0] < 1.0


@SETTINGS
@given(st.one_of(junk_scalars(), junk_arrays(), st.lists(junk_arrays(max_dims=2), max_size=3)))
def test_prop_boxunion_and_as_set(v):
    u = assert_clean(BoxUnion, v, names=("boxes",))
    if isinstance(u, BoxUnion):
        assert len(u.boxes) >= 1
    s = assert_clean(as_set, v, "D", names=("D",))
    if not isinstance(s, ValueError):
        assert s.dim >= 1


@SETTINGS
@given(junk_arrays())
def test_prop_finite_set(v):
    fs = assert_clean(FiniteSet, v, names=("points",))
    if isinstance(fs, FiniteSet):
        assert len(fs) >= 1 and np.all(np.isfinite(fs.points))


@SETTINGS
@given(junk_scalars())
def test_prop_grid_eta(eta):
    for dom in (D2, BoxUnion([Box([0.0, 0.0], [1.0, 1.0]), Box([0.5, 0.5], [2.0, 1.0])])):
        g = assert_clean(Grid, dom, eta, memory_budget=20_000_000, names=("eta",))
        if isinstance(g, Grid):
            assert g.n_states >= 1 and g.n_states == count_points(dom, eta)
        assert_clean(count_points, dom, eta, names=("eta",))


@SETTINGS
@given(st.sampled_from(EXTREME_FLOATS), st.sampled_from(EXTREME_FLOATS), st.sampled_from(EXTREME_FLOATS))
def test_prop_extreme_floats(a, w, eta):
    b = assert_clean(lambda: Box([a], [a + abs(w)]), names=("lo", "hi"))
    if isinstance(b, Box):
        n = assert_clean(count_points, b, eta, names=("eta",))
        if not isinstance(n, ValueError):
            assert n >= 1
        assert_clean(axis_range, float(b.lo[0]), float(b.hi[0]), eta, names=("eta",))
    assert_clean(lambda: D2.inflate(a), names=("r",))
    assert_clean(ErodedSet, D2, abs(a), names=("r",))


@SETTINGS
@given(junk_arrays(), junk_scalars())
def test_prop_set_queries(x, t):
    u = BoxUnion([Box([0.0, 0.0], [1.0, 1.0]), Box([0.5, 0.5], [2.0, 1.0])])
    for S in (D2, u, FiniteSet([[0.0, 0.0], [1.0, 1.0]])):
        assert_clean(S.contains, x, names=("x",))
        assert_clean(S.contains, [0.0, 0.0], t, names=("tol",))
        if hasattr(S, "distance"):
            assert_clean(S.distance, x, names=("x",))
            assert_clean(S.inflate, t, names=("r",))
            if not (isinstance(t, float) and abs(t) > 1e4):  # a valid large k draws that many points
                assert_clean(S.sample, t, np.random.default_rng(0), names=("k",))
            assert_clean(S.sample, 10**12, np.random.default_rng(0), names=("k",))


@SETTINGS
@given(st.one_of(junk_arrays(max_dims=2), junk_scalars()))
def test_prop_grid_queries(v):
    u = BoxUnion([Box([0.0, 0.0], [1.0, 1.0]), Box([0.5, 0.5], [2.0, 1.0])])
    for g in (Grid(D2, 0.5), Grid(u, 0.25)):
        P = assert_clean(g.points, v, names=("states",))
        if isinstance(P, np.ndarray):
            assert P.shape[-1] == 2 and np.all(g.domain.contains(P, 1e-9))
        s = assert_clean(g.nearest, v, names=("x",))
        if isinstance(s, np.ndarray):
            assert np.all((s >= -1) & (s < g.n_states))
        assert_clean(lambda: list(g.chunks(v)), names=("chunk_size",))
        assert_clean(g.axis_values, v, names=("i",))
        assert_clean(g.mask, D2, v, names=("inflate",))


@SETTINGS
@given(junk_arrays(), st.sampled_from(["A", "B", "sigmas"]))
def test_prop_linear_system(v, which):
    args = {"A": -np.eye(2), "B": np.ones((2, 1)), "sigmas": [0.1 * np.eye(2)]}
    args[which] = v
    s = assert_clean(LinearSystem, args["A"], args["B"], args["sigmas"], U1, D2, names=(which,) + ("U", "D"))
    if isinstance(s, LinearSystem):
        assert np.all(np.isfinite(s.A)) and s.A.shape == (s.n, s.n) and s.B.shape == (s.n, s.m)
        assert s.sigmas.shape == (s.p, s.n, s.n) and np.isrealobj(s.A)


@SETTINGS
@given(junk_scalars(), st.sampled_from(["n", "m", "L_x", "L_u", "Z", "jacobian_bounds"]))
def test_prop_nonlinear_system(v, which):
    kw = {"L_x": None, "L_u": None, "Z": None, "jacobian_bounds": None}
    n, m = 2, 1
    if which == "n":
        n = v
    elif which == "m":
        m = v
    else:
        kw[which] = v
    s = assert_clean(NonlinearSystem, _pend, n, m, U1, D2, names=(which, "U", "D"), **kw)
    if isinstance(s, NonlinearSystem):
        assert s.n == 2 and s.m == 1
        for k in ("L_x", "L_u", "Z"):
            if kw[k] is not None:
                assert np.isfinite(getattr(s, k)) and getattr(s, k) >= 0


@SETTINGS
@given(junk_arrays(max_dims=2), junk_arrays(max_dims=2))
def test_prop_jacobian_bounds_arrays(lo, hi):
    s = assert_clean(NonlinearSystem, _pend, 2, 1, U1, D2, jacobian_bounds=(lo, hi), names=("jacobian_bounds",))
    if isinstance(s, NonlinearSystem):
        jl, jh, rig = s.jacobian_enclosure()
        assert rig and np.all(np.isfinite(jl)) and np.all(jl <= jh)
    assert_clean(JacobianEnclosure, lo, hi, True, names=("lo", "hi"))


@SETTINGS
@given(st.one_of(junk_arrays(max_dims=2), junk_scalars()))
def test_prop_intervals(v):
    x = assert_clean(iv.Interval, v, names=("lo",))
    if isinstance(x, iv.Interval):
        assert not np.any(np.isnan(x.lo)) and np.all(x.lo <= x.hi)
    assert_clean(iv.as_interval, v, names=("value", "interval", "lo", "NaN"))
    assert_clean(iv.pow_int, iv.Interval(-1.0, 2.0), v, names=("k",))
    assert_clean(iv.pow_real, iv.Interval(0.5, 2.0), v, names=("c",))
    assert_clean(iv.apply, "exp", v, names=("v",))


@SETTINGS
@given(st.one_of(junk_arrays(max_dims=2), junk_scalars()), st.sampled_from(["xbox", "ubox", "h", "order"]))
def test_prop_expression(v, which):
    e = ex.drift_expression(NonlinearSystem(_pend, 2, 1, U1, D2))
    if which == "xbox":
        assert_clean(ex.enclose_drift, e, v, U1, names=("xbox", "lo", "hi", "interval", "value", "NaN"))
    elif which == "ubox":
        assert_clean(ex.enclose_jacobian, e, D2, v, names=("ubox", "lo", "hi", "interval", "value", "NaN"))
    elif which == "h":
        assert_clean(ex.apriori_enclosure, e, D2, U1, v, names=("h",))
    else:
        assert_clean(ex.taylor_coefficients, e, D2, U1, v, names=("order",))


def test_more_entry_points_refuse_junk():
    from stochabs_nb.systems import codegen as cg

    s = NonlinearSystem(_pend, 2, 1, U1, D2)
    for fn in (cg.drift_into, cg.drift_rows, cg.drift_lanes):
        _raises(lambda: fn(None), "system")
    _raises(lambda: cg.check_drift("s", np.zeros((1, 1))), "system")
    _raises(lambda: cg.check_drift(s, {}), "inputs")
    _raises(lambda: cg.check_drift(s, np.zeros((1, 3))), "inputs")
    _raises(lambda: s.jacobian_enclosure(samples="many"), "samples")
    _raises(lambda: s.jacobian_enclosure(method=np.array(["auto", "x"])), "method")
    _raises(lambda: s.jacobian([0.0, 0.0, 0.0], [0.0]), "x")
    _raises(lambda: s.sigma("x"), "x")
    _raises(iv.hull, "hull")
    _raises(lambda: iv.Interval(0.0, 1.0).contains(1j), "x")
    # extreme but valid corners: no overflow to inf in the 2-norm; inflating past the float range names r
    assert np.isfinite(Box([-4e307] * 2, [4e307] * 2).sup_norm2())
    assert np.isfinite(FiniteSet([[4e307, 4e307]]).sup_norm2())
    assert Box([3.0, 4.0], [5.0, 6.0]).sup_norm2() == float(np.sqrt(25.0 + 36.0))  # unchanged for normal values
    _raises(lambda: D2.inflate(1e308), "r")
    _raises(lambda: BoxUnion([D2, Box([2.0, 2.0], [3.0, 3.0])]).inflate(1e308), "r")
    _raises(lambda: LinearSystem(np.full((2, 2), 1e308), np.ones((2, 1)), [], U1, D2), "A")
    _raises(lambda: LinearSystem(-np.eye(2), np.full((2, 1), 1.7e308), [], U1, D2), "B")


def test_union_of_many_boxes_counts_on_the_dense_lattice_within_budget():
    # too many faces to count cell by cell (60^4 cells): the count falls back to the bounding lattice
    rng = np.random.default_rng(0)
    u = BoxUnion([Box(lo, lo + rng.uniform(0.2, 1.0, 4)) for lo in rng.uniform(-2.0, 2.0, (30, 4))])
    g = Grid(u, 0.1)
    assert count_points(u, 0.1) == g.n_states == int(np.count_nonzero(g.lattice_to_state >= 0))
    ks = np.round(g.points() / 0.1).astype(int)
    assert np.all(u.contains(ks * 0.1, 1e-9))


_BIG_INT = 10**400
_COMPLEX_PARAM = np.array([1j, 2.0])


def _big_int_drift(x, u):
    return np.array([_BIG_INT * x[0], x[1]])


def _complex_param_drift(x, u):
    return np.array([_COMPLEX_PARAM[0] * x[0], x[1]])


def _huge_power_drift(x, u):
    return np.array([x[0] ** (10**30), x[1]])


def test_expression_reader_refuses_out_of_range_constants():
    # before: an OverflowError (int too large to convert to float); a complex parameter array cut to its real part
    for f in (_big_int_drift, _complex_param_drift, _huge_power_drift):
        with pytest.raises(ex.UnsupportedDrift):
            ex.drift_expression(f, 2, 1, check=False)


@SETTINGS
@given(st.one_of(junk_arrays(max_dims=2), junk_scalars()), st.sampled_from(["f", "diffusion", "jacobian"]))
def test_prop_user_functions_returning_junk(out, which):
    kw = {}
    f = _pend
    if which == "f":
        f = lambda x, u: out  # noqa: E731
    elif which == "diffusion":
        kw["diffusion"] = lambda x: out
    else:
        kw["jacobian"] = lambda x, u: out
    s = assert_clean(NonlinearSystem, f, 2, 1, U1, D2, names=(which,), **kw)
    if isinstance(s, NonlinearSystem):  # junk that happens to be valid: finite, real, the right shape
        y = np.asarray(out)
        assert not np.iscomplexobj(y) and np.all(np.isfinite(np.asarray(y, dtype=float)))
