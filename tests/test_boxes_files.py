"""Crafted model files with successor boxes (layout 3): every damaged box entry is refused on load, naming the file
and the entry, before any kernel reads it; a crafted file that passes the checks is harmless to every box kernel.

The files are re-signed with a correct checksum (:func:`stochabs_nb.io.save_npz`): the unkeyed SHA-256 is no
security boundary, the content validation of :meth:`SymbolicModel.load` is.  Layout-2 files (the explicit CSR only)
still load.
"""

from __future__ import annotations

import numpy as np
import pytest

from stochabs_nb import io as sio
from stochabs_nb.abstraction import SymbolicModel, abstract
from stochabs_nb.studies.cases import dc_motor


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("boxes_files")
    dc = dc_motor().system
    m = abstract(dc, 0.1, 0.5, 0.25, successors="all", progress=False)
    assert m.boxes.outside_pairs.size >= 3
    return {"dc": dc, "m": m, "src": m.save(d / "model.npz"), "dir": d}


def _resign(src, dst, edit):
    arrays, meta = sio.load_npz(src, "SymbolicModel")
    arrays = {k: np.array(v) for k, v in arrays.items()}
    edit(arrays, meta)
    return sio.save_npz(dst, arrays, meta, "SymbolicModel")


def _first_state_pair(a):
    return tuple(int(x) for x in np.argwhere(a["successors"] >= 0)[0])


def _codes_beyond(a, m):
    a["box_codes"][_first_state_pair(a)] = a["box_shapes"].shape[0]


def _shape_positive_lo(a, m):
    a["box_shapes"][3, 0, 1] = 1
    a["box_shapes"][3, 1, 1] = 1


def _shape_huge(a, m):
    a["box_shapes"][5, 1, 0] = 1000


def _pairs_unsorted(a, m):
    a["box_outside_pairs"][[0, 1]] = a["box_outside_pairs"][[1, 0]]


def _pairs_state(a, m):
    s, j = _first_state_pair(a)
    p = s * a["successors"].shape[1] + j
    a["box_outside_pairs"][0] = min(p, int(a["box_outside_pairs"][1]) - 1)
    a["successors"].reshape(-1)[a["box_outside_pairs"][0]] = max(0, int(a["successors"].reshape(-1)[p]))


def _pairs_range(a, m):
    a["box_outside_pairs"][-1] = a["successors"].size


def _lo_above_hi(a, m):
    a["box_outside_lo"][1, 0] = a["box_outside_hi"][1, 0] + 1


def _too_wide(a, m):
    a["box_outside_lo"][0, 0] = -60
    a["box_outside_hi"][0, 0] = 200


def _side_inside(a, m):
    # a side box moved inside [D]_eta (one state, no sink): the pair would look safe
    a["box_outside_lo"][0] = 5
    a["box_outside_hi"][0] = 5


def _side_wide(a, m):
    a["box_outside_lo"][0] = 2
    a["box_outside_hi"][0] = 5


def _shapes_swapped(a, m):
    a["box_shapes"][[1, 2]] = a["box_shapes"][[2, 1]]


def _far(a, m):
    a["box_outside_lo"][0] -= 10**6
    a["box_outside_hi"][0] -= 10**6


@pytest.mark.parametrize(
    "name, edit, word",
    [
        ("codes_beyond", _codes_beyond, "box_codes"),
        ("codes_int8", lambda a, m: a.__setitem__("box_codes", a["box_codes"].astype(np.int8)), "box_codes"),
        ("codes_be", lambda a, m: a.__setitem__("box_codes", a["box_codes"].astype(">u2")), "box_codes"),
        ("codes_short", lambda a, m: a.__setitem__("box_codes", a["box_codes"][:-1]), "box_codes"),
        ("shapes_int32", lambda a, m: a.__setitem__("box_shapes", a["box_shapes"].astype(np.int32)), "box_shapes"),
        ("shapes_dim", lambda a, m: a.__setitem__("box_shapes", a["box_shapes"][:, :, :1].copy()), "box_shapes"),
        ("shapes_empty", lambda a, m: a.__setitem__("box_shapes", a["box_shapes"][:0]), "box_shapes"),
        ("shapes_lo_pos", _shape_positive_lo, "box_shapes"),
        ("shapes_huge", _shape_huge, "box_shapes"),
        ("pairs_unsorted", _pairs_unsorted, "box_outside_pairs"),
        ("pairs_state", _pairs_state, "box_outside_pairs"),
        ("pairs_range", _pairs_range, "box_outside_pairs"),
        (
            "pairs_int32",
            lambda a, m: a.__setitem__("box_outside_pairs", a["box_outside_pairs"].astype(np.int32)),
            "box_outside_pairs",
        ),
        (
            "pairs_2d",
            lambda a, m: a.__setitem__("box_outside_pairs", a["box_outside_pairs"][:, None].copy()),
            "box_outside_pairs",
        ),
        ("lo_short", lambda a, m: a.__setitem__("box_outside_lo", a["box_outside_lo"][:-1]), "box_outside_lo"),
        ("hi_float", lambda a, m: a.__setitem__("box_outside_hi", a["box_outside_hi"].astype(float)), "box_outside_hi"),
        ("lo_above_hi", _lo_above_hi, "box_outside_lo"),
        ("too_wide", _too_wide, "box_outside_lo"),
        ("far", _far, "box_outside_lo"),
        ("side_inside", _side_inside, "box_outside_lo"),
        ("side_wide", _side_wide, "box_outside_lo"),
        ("shapes_swapped", _shapes_swapped, "box_shapes"),
        ("no_shapes", lambda a, m: a.pop("box_shapes"), "box_shapes"),
        ("no_pairs", lambda a, m: a.pop("box_outside_pairs"), "box_outside_pairs"),
    ],
)
def test_crafted_boxes_refused(setup, name, edit, word):
    bad = _resign(setup["src"], setup["dir"] / f"{name}.npz", edit)
    with pytest.raises(ValueError) as exc:
        SymbolicModel.load(bad)
    msg = str(exc.value)
    assert f"{name}.npz" in msg and word in msg, msg


def _shrunk_to_nearest(a, m):
    """Every box of a pair whose successor is a state replaced by the zero shape (the nearest successor alone)."""
    zero = int(np.flatnonzero((a["box_shapes"] == 0).all(axis=(1, 2)))[0])
    a["box_codes"][a["successors"] >= 0] = zero


def test_shrunk_boxes_refused(setup):
    """A file whose boxes were shrunk to one point wide (a smaller relation: more states would win than the system
    supports; the audit found such a file accepted) is refused, naming the pair and the shape."""
    bad = _resign(setup["src"], setup["dir"] / "shrunk.npz", _shrunk_to_nearest)
    with pytest.raises(
        ValueError, match=r"shrunk\.npz.*box_codes\[\d+, \d+\] = \d+ names the box .* one lattice point"
    ):
        SymbolicModel.load(bad)


def test_shrunk_boxes_refused_in_a_store(tmp_path):
    """The same shrinking written into a Zarr store block: open_zarr refuses it."""
    pytest.importorskip("zarr")
    from stochabs_nb.abstraction.chunked import StoreError, open_zarr, to_zarr, write_block
    from stochabs_nb.sets import Box
    from stochabs_nb.systems import LinearSystem

    s = LinearSystem(np.array([[0.5]]), np.array([[1.0]]), [0.05 * np.eye(1)], U=Box([-1], [1]), D=Box([-2], [2]))
    m = abstract(s, 0.2, 0.1, 0.5, successors="all", progress=False)
    p = str(tmp_path / "u1.zarr")
    to_zarr(m, p, chunk_states=41)
    open_zarr(p, s)  # the genuine store loads
    zero = int(np.flatnonzero((np.asarray(m.boxes.shapes) == 0).all(axis=(1, 2)))[0])
    codes = np.array(m.boxes.codes)
    codes[np.asarray(m.successors) >= 0] = zero
    write_block(p, 0, np.array(m.successors), codes)
    with pytest.raises(StoreError, match="one lattice point wide"):
        open_zarr(p, s)


def test_valid_but_altered_boxes_are_harmless(setup):
    """Codes changed to other valid codes (boxes at least two points wide per axis) and side boxes moved within
    the limits: the file loads, and every box kernel stays in bounds and agrees with the NumPy definition of the
    rows."""
    rng = np.random.default_rng(5)

    def edit(a, m):
        c = a["box_codes"]
        sh = a["box_shapes"].astype(int)
        wide = np.flatnonzero(np.all(sh[:, 1] - sh[:, 0] >= 1, axis=1))
        c[...] = wide[rng.integers(0, wide.size, size=c.shape)]
        a["box_outside_lo"][:] = -64
        a["box_outside_hi"][:] = a["box_outside_lo"] + rng.integers(0, 3, size=a["box_outside_lo"].shape)

    path = _resign(setup["src"], setup["dir"] / "altered.npz", edit)
    m = SymbolicModel.load(path)
    ip, ix = m.boxes.csr()
    ip0, ix0 = m.boxes.to_csr()
    np.testing.assert_array_equal(ip, ip0)
    np.testing.assert_array_equal(ix, ix0)
    assert m.n_transitions == ix.size and np.all((ix >= -1) & (ix < m.n_states))


def test_layout2_csr_files_still_load(setup):
    """A layout-2 file (the explicit relation only, as earlier versions wrote it) loads with its CSR."""
    m = setup["m"].with_csr()

    def edit(a, meta):
        for k in [k for k in a if k.startswith("box_")]:
            a.pop(k)
        meta["layout_version"] = 2

    src = m.save(setup["dir"] / "both.npz")
    path = _resign(src, setup["dir"] / "layout2.npz", edit)
    m2 = SymbolicModel.load(path, system=setup["dc"])
    assert m2.boxes is None
    np.testing.assert_array_equal(m2.post_indices, m.post_indices)
    assert m2.post(3, 1).tolist() == m.post(3, 1).tolist()


def test_both_relations_must_agree(setup):
    """A relation="both" file whose explicit rows differ from its boxes' rows is refused (synthesis reads one, post()
    the other)."""
    m = setup["m"].with_csr()
    src = m.save(setup["dir"] / "both2.npz")

    def edit(a, meta):
        ip, ix = a["post_indptr"], a["post_indices"]
        p = int(np.flatnonzero(np.diff(ip) >= 2)[0])  # a row of two or more entries: drop its last one's state
        row = ix[ip[p] : ip[p + 1]]
        row[-1] = row[0] if row[0] >= 0 else row[1]

    bad = _resign(src, setup["dir"] / "both_differs.npz", edit)
    with pytest.raises(ValueError, match="differs from the rows of its successor boxes"):
        SymbolicModel.load(bad)
    assert SymbolicModel.load(src).post_indices is not None


def test_far_side_boxes_are_saved_next_to_the_lattice(tmp_path):
    """A flow far outside D gives a side box clipped next to the lattice (the same row): such a model saves and
    loads (it used to be refused on load as a box "farther than 64 from the lattice")."""
    m = abstract(dc_motor().system, 0.01, 0.02, 0.1, successors="all", progress=False)
    shape = np.asarray(m.grid.shape)
    assert m.boxes.outside_lo.min() >= -1 and np.all(m.boxes.outside_hi <= shape)
    m2 = SymbolicModel.load(m.save(tmp_path / "far.npz"))
    np.testing.assert_array_equal(m2.boxes.outside_lo, m.boxes.outside_lo)
    # the rows are those of the explicit builder (the ball around the flow, never clipped)
    ref = abstract(dc_motor().system, 0.01, 0.02, 0.1, successors="all", relation="csr", progress=False)
    ip, ix = m2.boxes.csr()
    np.testing.assert_array_equal(ip, ref.post_indptr)
    np.testing.assert_array_equal(ix, ref.post_indices)
