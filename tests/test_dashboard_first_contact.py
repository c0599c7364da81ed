"""Issue 14 re-checked item by item (audit): a failing warm-up fails binder/postBuild, an empty grid is said in
words, the guarantee plot names its theorems as the table does, and the build plot marks a non-winning x0."""

from __future__ import annotations

import dataclasses

import pytest

pytest.importorskip("ipywidgets")

from stochabs_nb import cases  # noqa: E402
from stochabs_nb.core.paper import cite  # noqa: E402
from stochabs_nb.studies.cases import get_case  # noqa: E402
from stochabs_nb.viz.dashboard import app, certstore, dashboard, view  # noqa: E402
from stochabs_nb.viz.dashboard.render import figure_build, figure_guarantees  # noqa: E402
from stochabs_nb.viz.dashboard.state import guarantee_curve  # noqa: E402


@pytest.fixture(autouse=True)
def _own_cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv(certstore.CACHE_ENV, str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def motor_dash():
    return dashboard(case=cases.dc_motor(), debounce_s=0, curve_points=2, guarantee_points=8)


def _with_warm(name, **warm_settings):
    return dataclasses.replace(get_case(name), warm_settings=warm_settings)


# ------------------------------------------------------------------------------------------------ the warm-up
def test_warm_builds_and_simulates_a_buildable_setting(monkeypatch):
    built = []
    original = view.Dashboard.build

    def counting(self, n_paths=None):
        res = original(self, n_paths=n_paths)
        built.append(res)
        return res

    monkeypatch.setattr(view.Dashboard, "build", counting)
    dt = app.warm([_with_warm("pendulum", epsilon=0.15)])  # eta = 0.095 < the 0.1 width of W1, 441 states
    assert dt > 0 and len(built) == 1 and built[0] is not None and built[0].x0_winning
    assert built[0].simulation is not None  # the simulation kernels were compiled (and cached)


def test_warm_fails_when_x0_is_not_winning_and_nothing_is_simulated():
    """dc-motor at eps = 1.5, tau = 0.02 (441 states): the winning region is empty, the simulation never runs, so its
    kernels (the longest compilation) would not be in the cache: the warm-up must fail, not pass."""
    with pytest.raises(RuntimeError, match=r"dc-motor: x0 is not winning at the warm setting \(0 of 441 states"):
        app.warm([_with_warm("dc-motor", epsilon=1.5, tau=0.02)])


def test_warm_fails_when_the_build_of_its_setting_fails():
    """eps = 3 gives eta = 0.59 > the 0.5 width of W: the build refuses, and the warm-up must say so (it used to return
    as if the kernels were compiled, and binder/postBuild passed)."""
    with pytest.raises(RuntimeError, match=r"dc-motor: Build failed: .*'W' is thinner than one grid cell"):
        app.warm([_with_warm("dc-motor", epsilon=3.0)])


def test_warm_fails_when_its_setting_is_not_feasible():
    with pytest.raises(RuntimeError, match=r"dc-motor: the warm setting is not feasible \(.*below the lower bound"):
        app.warm([_with_warm("dc-motor", epsilon=0.01)])


def test_warm_fails_when_its_setting_is_too_large(monkeypatch):
    monkeypatch.setattr(app, "WARM_MAX_STATES", 10)
    with pytest.raises(RuntimeError, match=r"dc-motor: the warm setting has [\d,]+ states, more than the warm-up's 10"):
        app.warm([get_case("dc-motor")])


def test_main_warm_failure_exits_non_zero_with_one_line(monkeypatch, capsys):
    def boom(cases=None):
        raise RuntimeError("dashboard warm-up failed: x: y")

    monkeypatch.setattr(app, "warm", boom)
    assert app.main(["--warm"]) == 1
    err = capsys.readouterr().err
    assert err == "error: dashboard warm-up failed: x: y\n"


@pytest.mark.parametrize("name", ["pendulum", "dc-motor", "room-temperature"])
def test_every_case_warms_up(name):
    """binder/postBuild's warm-up of each registered case builds, synthesises and simulates."""
    assert app.warm([name]) > 0


# ------------------------------------------------------------------------------------------------ read-outs
def test_an_empty_input_grid_is_said_in_words_not_as_memory_0_B(motor_dash):
    d = motor_dash
    d.controls["finite_inputs"].value = True
    try:
        d.controls["mu"].value = 0.0
        assert d.state["n_inputs"] == 0  # the design module's count: [U]_0 has no point
        sizes = d.readouts["sizes"].value
        assert "nothing to build" in sizes and "input grid U<sub>q</sub> has no point" in sizes
        assert "0 B" not in sizes and "≈" not in sizes
        assert d.build_button.disabled
    finally:
        d.controls["mu"].value = 0.1
    sizes = d.readouts["sizes"].value
    assert "nothing to build" not in sizes and "≈" in sizes and not d.build_button.disabled


# ------------------------------------------------------------------------------------------------ figures
def test_the_guarantee_plot_names_the_theorems_as_the_table_does(motor_dash):
    d = motor_dash
    p = d.params()
    curve = guarantee_curve(d.system, d.cert, d.state["design"], p, n=8)
    fig = figure_guarantees(curve, as_png=False)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert cite("lemma2") in labels and cite("lemma6") in labels
    assert "lemma2" not in labels and "lemma6" not in labels  # never a bare LaTeX label


def test_the_build_plot_marks_a_non_winning_x0_and_claims_no_realisation(motor_dash):
    d = motor_dash
    res = d.build(n_paths=3)
    assert res is not None and not res.x0_winning  # eps = 1: x0 = (-5, 0), on the boundary of D, is not winning
    assert res.simulation is None
    fig = figure_build(res, d.labels, as_png=False, x0=d.x0)
    ax = fig.axes[0]
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "x₀ (not winning: not simulated)" in legend and not any(t.startswith("realisations") for t in legend)
    assert "realisations" not in ax.get_title()
    marks = [ln for ln in ax.get_lines() if ln.get_marker() == "x"]
    assert len(marks) == 1 and tuple(marks[0].get_xydata()[0]) == (-5.0, 0.0)
    # without x0 nothing is marked (the old call keeps working)
    fig0 = figure_build(res, d.labels, as_png=False)
    assert not [ln for ln in fig0.axes[0].get_lines() if ln.get_marker() == "x"]
