"""Issue 14 leftovers of the dashboard: thin labels said before Build, no terminal escape in a build's output, and
the on-disk certificate cache (untrusted files re-verified or ignored)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

pytest.importorskip("ipywidgets")

from stochabs_nb import cases, widgets  # noqa: E402
from stochabs_nb.certificates import certify  # noqa: E402
from stochabs_nb.core.coerce import InputError  # noqa: E402
from stochabs_nb.pipeline import Problem  # noqa: E402
from stochabs_nb.sets.boxes import Box, BoxUnion  # noqa: E402
from stochabs_nb.synthesis.spec import SpecError  # noqa: E402
from stochabs_nb.viz.dashboard import certstore  # noqa: E402
from stochabs_nb.viz.dashboard.build import build_problem, label_problem  # noqa: E402
from stochabs_nb.viz.dashboard.params import CertificateCache  # noqa: E402


@pytest.fixture(scope="module")
def motor():
    case = cases.dc_motor()
    return case, certify(case.system, 1)


@pytest.fixture(autouse=True)
def _own_cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv(certstore.CACHE_ENV, str(tmp_path / "cache"))


def _dash(motor, **kw):
    case, cert = motor
    kw = {"epsilon": 1.5, "tau": 0.02, "theorem": "lyapunov", **kw}
    return widgets.dashboard(case=case, cert=cert, debounce_s=0, curve_points=2, **kw)


# ------------------------------------------------------------------------------------------------ (a) thin labels
def test_label_problem_names_the_thin_label_its_width_and_the_fix():
    D = Box([-5, -5], [5, 5])
    labels = {"W": Box([4.5, -0.25], [5, 0.25]), "Z": Box([-5, -0.05], [5, 0.05])}
    msg = label_problem(labels, 0.2, D)
    assert msg.startswith("label 'Z' is thinner than one grid cell: 0.1 wide along ξ₂ < η = 0.2")
    assert "type η ≤ 0.1" in msg and "widen 'Z'" in msg
    assert label_problem(labels, 0.1, D) is None  # exactly one cell wide is representable
    # a union is as thin as its thinnest member (as the synthesis' span)
    u = BoxUnion([Box([0, 0], [1, 1]), Box([2, 0], [2.01, 1])])
    assert "label 'A'" in label_problem({"A": u}, 0.05, D)
    # wide enough but outside D: no grid point
    msg = label_problem({"O": Box([6, 6], [7, 7])}, 0.3, D)
    assert msg.startswith("label 'O' holds no point of the grid") and "η = 0.3" in msg
    assert label_problem(None, 0.3, D) is None and label_problem(labels, None, D) is None
    with pytest.raises(InputError, match="eta"):
        label_problem(labels, -1.0, D)


def test_label_problem_agrees_with_the_synthesis_on_a_built_grid(motor):
    """An independent check: the synthesis' own label test on the built model refuses exactly what is reported."""
    from stochabs_nb.abstraction import abstract
    from stochabs_nb.synthesis.spec import label_letters

    case, _ = motor
    model = abstract(case.system, 0.02, 0.4, 1.0, progress=False)
    for lab, thin in ((Box([0, 0], [0.39, 1]), True), (Box([0, 0], [0.41, 1]), False), (Box([0, 0], [1, 1]), False)):
        msg = label_problem({"W": lab}, 0.4, case.system.D)
        assert (msg is not None) == thin, msg
        if thin:
            with pytest.raises(SpecError, match="thinner than one grid cell"):
                label_letters(model, ["W"], {"W": lab})
        else:
            assert label_letters(model, ["W"], {"W": lab}).any()


def test_thin_label_is_said_before_build_and_build_is_refused(motor, monkeypatch):
    from stochabs_nb.viz.dashboard import build as build_module

    d = _dash(motor)
    assert d.label_warning() is None and "Build will refuse" not in d.readouts["status"].value
    eta = d.state["eta"]
    d.labels = dict(d.labels, W=Box([4.5, -1.0], [4.5 + eta / 3, 1.0]))
    d.refresh()
    status = d.readouts["status"].value
    assert "Build will refuse: label &#x27;W&#x27; is thinner than one grid cell" in status
    assert f"η = {eta:.4g}" in status and "type η ≤" in status
    assert "thinner" in d.build_button.tooltip and not d.build_button.disabled
    # Build refuses at once with the same line, before the abstraction (the model is never asked for)
    model = []
    monkeypatch.setattr(build_module.Problem, "model", lambda self: model.append(1))
    assert d.build() is None
    out = d.build_out.value
    assert "Build failed: Nothing built: label &#x27;W&#x27; is thinner than one grid cell" in out, out
    assert model == [] and not d.build_button.disabled and "\n" not in out
    # a finer grid (a typed eta under the width) removes the warning
    d.controls["eta_auto"].value = False
    d.controls["eta"].value = float(f"{eta / 4:.4g}")
    assert d.label_warning() is None and "Build will refuse" not in d.readouts["status"].value


def test_case_labels_become_thin_at_a_coarse_eta(motor):
    """The dc motor's W is 0.5 x 0.5: at ε = 2 the largest admissible η (0.548) cannot represent it."""
    d = _dash(motor, epsilon=2.0)
    assert d.state["feasible"] and d.state["eta"] > 0.5, d.state["message"]
    status = d.readouts["status"].value
    assert "label &#x27;W&#x27; is thinner than one grid cell: 0.5 wide along ξ₁ &lt; η = 0.5483" in status
    assert d.unbuildable_reason() is None  # said, and refused by Build, but the button is not locked


def test_build_problem_refuses_a_thin_label_before_the_abstraction(motor):
    case, cert = motor
    p = Problem(case.system, tau=0.02, eta=0.6, mu=1.0, spec=case.spec, labels=case.labels, x0=case.x0, cert=cert)
    seen = []
    with pytest.raises(ValueError, match=r"^Nothing built: label 'W' is thinner"):
        build_problem(p, progress=lambda f, s: seen.append(s))
    assert seen == []  # not even the abstraction started


# ------------------------------------------------------------------------------------------------ (b) no escape
def test_a_build_writes_no_terminal_escape_and_shows_no_tqdm_bar(motor, capfd):
    from stochabs_nb.simulation import show_progress

    d = _dash(motor, n_paths=3)
    capfd.readouterr()
    with show_progress("simulating"):  # a caller's progress bars stay out of the dashboard's build
        res = d.build()
    assert res is not None and res.simulation is not None, d.build_out.value
    out, err = capfd.readouterr()
    assert "\x1b" not in out + err and "\r" not in out + err, (out, err)
    assert "paths" not in err  # no tqdm bar of the simulation
    assert d.build_log.outputs == ()
    assert "\x1b" not in d.build_out.value and "\x1b" not in d.progress_label.value
    # a second build starts from an empty log, still without an escape
    d.build(n_paths=0)
    out, err = capfd.readouterr()
    assert "\x1b" not in out + err


# ------------------------------------------------------------------------------------------------ (c) disk cache
def test_a_second_cache_reverifies_the_stored_P_instead_of_solving(motor, tmp_path, monkeypatch):
    case, _ = motor
    first = CertificateCache(case.system, cache_dir=str(tmp_path))
    c1 = first.get(1)
    assert first.loaded_from_disk == {} and len(os.listdir(tmp_path)) == 1
    from stochabs_nb.analysis import certificates

    def no_sdp(*a, **k):
        raise AssertionError("the SDP search ran although a stored P re-verifies")

    monkeypatch.setattr(certificates, "_sdp_kappa_search", no_sdp)
    second = CertificateCache(case.system, cache_dir=str(tmp_path))
    c2 = second.get(1)
    assert second.loaded_from_disk and second.n_certify_calls == 1
    assert c2.valid and c2.source == "lmi" and c2.q == 1
    np.testing.assert_array_equal(c2.P, c1.P)
    # the rate is recomputed from P (independently: certify's given-P path), equal to the solved one
    assert c2.kappa_hat == certify(case.system, 1, P=c1.P).kappa_hat
    assert c2.kappa_hat == pytest.approx(c1.kappa_hat, rel=1e-12)


def test_the_cache_key_follows_system_q_and_solver_settings(motor):
    case, _ = motor
    k = certstore.certificate_key(case.system, 1)
    assert len(k) == 64 and k == certstore.certificate_key(case.system, 1, {})
    assert k != certstore.certificate_key(case.system, 2)
    assert k != certstore.certificate_key(case.system, 1, {"tol": 1e-4})
    assert k != certstore.certificate_key(cases.pendulum().system, 1)
    assert certstore.certificate_key(case.system, 1, {"P": np.eye(2)}) is None  # nothing to save
    with pytest.raises(TypeError, match="string keys"):
        certstore.certificate_key(case.system, 1, {1: 2})


def _stored(case, tmp_path):
    CertificateCache(case.system, cache_dir=str(tmp_path)).get(1)
    (path,) = [tmp_path / f for f in os.listdir(tmp_path)]
    return path, json.loads(path.read_text())


@pytest.mark.parametrize(
    "tamper",
    [
        lambda d: d.update(P=[[1.0, 0.0], [0.0, -1.0]]),  # not positive definite
        lambda d: d.update(P=[[1.0, 2.0], [0.0, 1.0]]),  # not symmetric
        lambda d: d.update(P=[[1.0, 0.0, 0.0]] * 3, n=3),  # another dimension
        lambda d: d.update(P=[[1.0, "x"], [0.0, 1.0]]),  # not numbers
        lambda d: d.update(kappa_hat=d["kappa_hat"] * 1.5),  # a rate the P does not have
        lambda d: d.update(P=[[1.0, 0.0], [0.0, 1.0]]),  # a P that does not certify (or not with this rate)
        lambda d: d.update(key="0" * 64),  # another key
        lambda d: d.update(q=2),
        lambda d: d.update(format=99),
        lambda d: d.clear(),
    ],
)
def test_a_tampered_file_is_ignored_and_the_sdp_solved(motor, tmp_path, tamper):
    case, cert = motor
    path, data = _stored(case, tmp_path)
    tamper(data)
    path.write_text(json.dumps(data))
    cc = CertificateCache(case.system, cache_dir=str(tmp_path))
    c = cc.get(1)
    assert cc.loaded_from_disk == {}  # solved, not loaded
    assert c.valid and c.kappa_hat == pytest.approx(cert.kappa_hat, rel=1e-9)
    assert json.loads(path.read_text())["kappa_hat"] == pytest.approx(cert.kappa_hat, rel=1e-9)  # rewritten


@pytest.mark.parametrize(
    "content", [b"", b"\xff\xfe", b"[1, 2]", b"{" * 100_000, b" " * (certstore.MAX_FILE_BYTES + 1)]
)
def test_a_garbage_file_is_ignored(motor, tmp_path, content):
    case, _ = motor
    path, _ = _stored(case, tmp_path)
    path.write_bytes(content)
    cc = CertificateCache(case.system, cache_dir=str(tmp_path))
    assert cc.get(1).valid and cc.loaded_from_disk == {}


def test_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(certstore.CACHE_ENV, str(tmp_path / "x"))
    assert certstore.cache_dir() == str(tmp_path / "x" / "certificates")
    assert not (tmp_path / "x").exists()
    assert certstore.cache_dir(create=True) == str(tmp_path / "x" / "certificates") and (tmp_path / "x").is_dir()
    for off in ("off", "0", "none"):
        monkeypatch.setenv(certstore.CACHE_ENV, off)
        assert certstore.cache_dir() is None
    monkeypatch.delenv(certstore.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    if os.name == "posix" and not os.uname().sysname == "Darwin":
        assert certstore.cache_dir() == str(tmp_path / "xdg" / "stochabs_nb" / "certificates")
    with pytest.raises(TypeError, match="create"):
        certstore.cache_dir(create="yes")


def test_disk_cache_off_neither_reads_nor_writes(motor, tmp_path):
    case, _ = motor
    cc = CertificateCache(case.system, cache_dir=str(tmp_path), disk_cache=False)
    assert cc.get(1).valid and os.listdir(tmp_path) == []
    with pytest.raises(TypeError, match="disk_cache"):
        CertificateCache(case.system, disk_cache="yes")


def test_a_fresh_dashboard_uses_the_stored_certificate(motor):
    case, _ = motor
    d1 = widgets.dashboard(case=case, debounce_s=0, curve_points=2)
    d2 = widgets.dashboard(case=case, debounce_s=0, curve_points=2)
    assert not d1.certificates.loaded_from_disk and d2.certificates.loaded_from_disk
    for k in ("eta", "n_states", "h"):
        assert d2.state[k] == pytest.approx(d1.state[k], rel=1e-9), k
    assert d2.state["eps_lb"]["auto"] == pytest.approx(d1.state["eps_lb"]["auto"], rel=1e-9)


# ------------------------------------------------------------------------------------------------ documented refusals
@pytest.mark.parametrize(
    "kw, match",
    [
        ({"q": 3}, "q must be 1 or 2"),
        ({"certificate": "nope"}, "certificate must be one of"),
        ({"norm": "1"}, "norm must be"),
        ({"h_method": "no-such-method"}, "does not apply to this system"),
    ],
)
def test_dashboard_refuses_what_its_controls_cannot_show(kw, match):
    with pytest.raises(ValueError, match=match):
        widgets.dashboard(case="dc-motor", debounce_s=0, curve_points=2, **kw)


def test_printed_certificate_needs_a_case_with_a_printed_P(motor):
    case, cert = motor
    with pytest.raises(ValueError, match="certificate='printed' needs a case study"):
        widgets.dashboard(case.system, cert, certificate="printed", debounce_s=0, curve_points=2)
