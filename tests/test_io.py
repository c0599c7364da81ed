"""Tests of the one file format (stochabs_nb.io): atomic, checksummed, validated .npz."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from stochabs_nb import io as sio


def _content():
    arrays = {
        "a": np.arange(12, dtype=np.int32).reshape(3, 4),
        "b": np.linspace(0, 1, 5),
        "flags": np.array([True, False]),
        "name": np.array("hello"),
    }
    meta = {"x": 0.003288, "n": 7, "s": "text", "none": None, "nan": float("nan"), "inf": float("inf"), "ok": True}
    return arrays, meta


def test_roundtrip_exact(tmp_path):
    arrays, meta = _content()
    path = sio.save_npz(tmp_path / "f", arrays, meta, "Thing")
    assert path.endswith(".npz") and os.path.exists(path)
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".tmp-")]
    a2, m2 = sio.load_npz(path, "Thing", required_arrays=("a", "b"), required_meta=("x",))
    assert sorted(a2) == sorted(arrays)
    for k in arrays:
        assert a2[k].dtype == arrays[k].dtype
        np.testing.assert_array_equal(a2[k], arrays[k])
    assert m2["x"] == 0.003288 and m2["n"] == 7 and m2["none"] is None and np.isnan(m2["nan"])
    assert m2["inf"] == float("inf") and m2["ok"] is True and m2["s"] == "text"
    c = sio.save_npz(tmp_path / "c", arrays, meta, "Thing", compress=True)
    assert os.path.getsize(c) > 0
    np.testing.assert_array_equal(sio.load_npz(c, "Thing")[0]["a"], arrays["a"])


def _raw(path):
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def test_every_failure_is_a_value_error_naming_the_file(tmp_path):
    arrays, meta = _content()
    path = sio.save_npz(tmp_path / "good.npz", arrays, meta, "Thing")
    cases = {}
    cases["missing.npz"] = None
    (tmp_path / "notzip.npz").write_bytes(b"this is not a zip archive")
    cases["notzip.npz"] = None
    data = open(path, "rb").read()
    (tmp_path / "truncated.npz").write_bytes(data[: len(data) // 2])
    cases["truncated.npz"] = None
    np.savez(tmp_path / "foreign.npz", a=np.zeros(3))
    cases["foreign.npz"] = "not a stochabs_nb"
    d = _raw(path)
    d["a"] = d["a"].copy()
    d["a"][0, 0] += 1
    np.savez(tmp_path / "tampered.npz", **d)
    cases["tampered.npz"] = "checksum"
    d = _raw(path)
    d["__meta__"] = np.array(json.dumps({**meta, "x": 1.0}, sort_keys=True))
    np.savez(tmp_path / "meta.npz", **d)
    cases["meta.npz"] = "checksum"
    d = _raw(path)
    d.pop("b")
    np.savez(tmp_path / "dropped.npz", **d)
    cases["dropped.npz"] = "checksum"
    d = _raw(path)
    d.pop("__checksum__")
    np.savez(tmp_path / "nosum.npz", **d)
    cases["nosum.npz"] = "lacks"
    d = _raw(path)
    d["__format_version__"] = np.array(99)
    np.savez(tmp_path / "version.npz", **d)
    cases["version.npz"] = "re-save"
    np.save(tmp_path / "bare.npy", np.zeros(3))
    os.replace(tmp_path / "bare.npy", tmp_path / "bare.npz")
    cases["bare.npz"] = None
    for name, match in cases.items():
        with pytest.raises(ValueError, match=match) as exc:
            sio.load_npz(tmp_path / name, "Thing")
        assert name in str(exc.value), (name, str(exc.value))
    with pytest.raises(ValueError, match="not a 'Other'") as exc:
        sio.load_npz(path, "Other")
    assert "good.npz" in str(exc.value)
    with pytest.raises(ValueError, match="lacks") as exc:
        sio.load_npz(path, "Thing", required_arrays=("zz",))
    assert "good.npz" in str(exc.value)
    with pytest.raises(ValueError, match="lacks"):
        sio.load_npz(path, "Thing", required_meta=("zz",))


def test_pickles_are_refused(tmp_path):
    np.savez(tmp_path / "p.npz", __format__=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ValueError, match="p.npz"):
        sio.load_npz(tmp_path / "p.npz", "Thing")
    with pytest.raises(ValueError, match="object"):
        sio.save_npz(tmp_path / "q", {"o": np.array([{"a": 1}], dtype=object)}, {}, "Thing")
    with pytest.raises(ValueError, match="__"):
        sio.save_npz(tmp_path / "q", {"__kind__": np.zeros(1)}, {}, "Thing")
    with pytest.raises(ValueError, match="JSON"):
        sio.save_npz(tmp_path / "q", {}, {"x": object()}, "Thing")


def test_legacy_hook(tmp_path):
    np.savez(tmp_path / "old.npz", v=np.arange(3))

    def legacy(d, path):
        assert path.endswith("old.npz")
        return {"v": d["v"]}, {"legacy": True}

    arrays, meta = sio.load_npz(tmp_path / "old.npz", "Thing", legacy=legacy)
    np.testing.assert_array_equal(arrays["v"], np.arange(3))
    assert meta == {"legacy": True}


def test_save_is_atomic(tmp_path, monkeypatch):
    arrays, meta = _content()
    target = tmp_path / "t.npz"
    sio.save_npz(target, arrays, meta, "Thing")
    before = target.read_bytes()

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(RuntimeError):
        sio.save_npz(target, {"a": np.zeros(2)}, {}, "Thing")
    assert target.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["t.npz"]


def test_checksum_depends_on_every_part():
    a = {"x": np.arange(4, dtype=np.int64)}
    ref = sio.checksum(a, "{}", "K")
    assert sio.checksum({"x": np.arange(4, dtype=np.int32)}, "{}", "K") != ref
    assert sio.checksum({"x": np.arange(4, dtype=np.int64).reshape(2, 2)}, "{}", "K") != ref
    assert sio.checksum({"y": np.arange(4, dtype=np.int64)}, "{}", "K") != ref
    assert sio.checksum(a, '{"a":1}', "K") != ref
    assert sio.checksum(a, "{}", "L") != ref
    assert sio.checksum({"x": np.arange(4, dtype=np.int64)}, "{}", "K") == ref
