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


def test_sizes_are_checked_before_any_data_is_read(tmp_path, monkeypatch):
    path = sio.save_npz(tmp_path / "big", {"a": np.zeros(10_000)}, {}, "Thing", compress=True)
    calls = []
    real = np.lib.format.read_array
    monkeypatch.setattr(np.lib.format, "read_array", lambda *a, **k: calls.append(1) or real(*a, **k))
    with pytest.raises(ValueError, match="memory budget") as exc:
        sio.load_npz(path, "Thing", max_bytes=1000)
    assert "big.npz" in str(exc.value) and calls == []
    assert sio.load_npz(path, "Thing", max_bytes=100_000)[0]["a"].shape == (10_000,)


def test_paths_are_coerced(tmp_path):
    for junk in (None, 3, 2.5, b"f.npz", ["f.npz"], "", "a\0b"):
        with pytest.raises(ValueError, match="path|file name"):
            sio.load_npz(junk, "Thing")
        with pytest.raises(ValueError, match="path|file name"):
            sio.save_npz(junk, {}, {}, "Thing")
    assert sio.as_path(tmp_path / "x.npz") == str(tmp_path / "x.npz")

    class Bad(os.PathLike):
        def __fspath__(self):
            raise RuntimeError("no")

    with pytest.raises(ValueError, match="fspath"):
        sio.as_path(Bad())


def test_hostile_archives(tmp_path):
    import zipfile

    arrays, meta = _content()
    good = sio.save_npz(tmp_path / "good", arrays, meta, "Thing")
    with pytest.raises(ValueError, match="directory") as exc:
        sio.load_npz(tmp_path, "Thing")
    assert str(tmp_path) in str(exc.value)
    # a zip member that is not an .npy entry, or a repeated one
    with zipfile.ZipFile(tmp_path / "member.npz", "w") as zf:
        zf.writestr("a.txt", b"hello")
    with pytest.raises(ValueError, match="member.npz.*unexpected"):
        sio.load_npz(tmp_path / "member.npz", "Thing")
    # an .npy entry whose header declares more data than the member holds
    with zipfile.ZipFile(good) as zin, zipfile.ZipFile(tmp_path / "short.npz", "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            zout.writestr(info.filename, data[:-8] if info.filename == "a.npy" else data)
    with pytest.raises(ValueError, match="short.npz.*'a.npy'"):
        sio.load_npz(tmp_path / "short.npz", "Thing")
    # a lone surrogate in a string entry, and a JSON text nested 10**5 deep
    for name, text in (("surrogate", '{"s": "\ud800"}'), ("deep", "[" * 100_000 + "]" * 100_000)):
        d = _raw(good)
        d["__meta__"] = np.array(text)
        try:
            d["__checksum__"] = np.array(
                sio.checksum({k: v for k, v in d.items() if not k.startswith("__")}, text, "Thing")
            )
        except UnicodeError:
            pass
        np.savez(tmp_path / f"{name}.npz", **d)
        with pytest.raises(ValueError, match=f"{name}.npz"):
            sio.load_npz(tmp_path / f"{name}.npz", "Thing")
    # every byte of the file flipped in turn: a ValueError naming the file, or the original content
    data = open(good, "rb").read()
    for i in range(0, len(data), 7):
        b = bytearray(data)
        b[i] ^= 0x41
        p = tmp_path / "flip.npz"
        p.write_bytes(bytes(b))
        try:
            a2, _ = sio.load_npz(p, "Thing")
        except ValueError as exc:
            assert "flip.npz" in str(exc)
        else:  # a byte the format does not read (a timestamp, an extra field)
            np.testing.assert_array_equal(a2["a"], arrays["a"])


def test_save_errors_name_the_target(tmp_path):
    target = tmp_path / "missing" / "f.npz"
    with pytest.raises(ValueError, match="does not exist") as exc:
        sio.save_npz(target, {"a": np.zeros(2)}, {}, "Thing")
    assert str(target) in str(exc.value) and ".tmp-" not in str(exc.value)
    assert isinstance(exc.value, OSError)
    (tmp_path / "d.npz").mkdir()
    with pytest.raises(ValueError, match="directory") as exc:
        sio.save_npz(tmp_path / "d.npz", {"a": np.zeros(2)}, {}, "Thing")
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, 0o500)
    try:
        if not os.access(ro, os.W_OK):  # not as root
            with pytest.raises(ValueError, match="permissions") as exc:
                sio.save_npz(ro / "f.npz", {"a": np.zeros(2)}, {}, "Thing")
            assert str(ro / "f.npz") in str(exc.value) and ".tmp-" not in str(exc.value)
    finally:
        os.chmod(ro, 0o700)
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".tmp-")]
