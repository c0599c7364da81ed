"""Hostile input to the top layers: the case-study functions (studies) and the figures (viz).

Each call either works or raises a ValueError naming the argument; never a TypeError/AttributeError from deep inside
matplotlib or a case's parameters.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import given, settings  # noqa: E402

from hostile import JUNK_SCALARS, assert_clean, junk_scalars  # noqa: E402
from stochabs_nb.studies import cases  # noqa: E402
from stochabs_nb.studies.report import case_report  # noqa: E402
from stochabs_nb.studies.reproduction import reproduce  # noqa: E402
from stochabs_nb.viz import plotting  # noqa: E402

SETTINGS = settings(max_examples=30, deadline=None, derandomize=True, database=None)


@pytest.fixture(scope="module")
def motor_sim():
    p = cases.problem("dc-motor", eta=0.25, horizon=10)
    return p, p.simulate(n_paths=8, store_fine=True)


@pytest.mark.parametrize("name", [None, 3, 2.5, b"pendulum", ["pendulum"], "", "pendulum2"])
def test_get_case_refuses_naming_the_choices(name):
    with pytest.raises(ValueError, match="pendulum, dc-motor"):
        cases.get_case(name)


def test_get_case_accepts_spellings():
    assert cases.get_case(" DC_motor ").name == "dc-motor"


@pytest.mark.parametrize("case", [None, 5, object()])
def test_case_level_functions_refuse_non_cases(case):
    with pytest.raises(ValueError, match="case"):
        cases.problem(case)
    with pytest.raises(ValueError, match="case"):
        case_report(case)
    with pytest.raises(ValueError, match="pendulum, dc-motor"):
        reproduce(case)


def test_problem_grid_choice():
    with pytest.raises(ValueError, match="grid must be 'paper' or 'design'"):
        cases.problem("dc-motor", grid="fine")


@pytest.mark.parametrize("value", JUNK_SCALARS[:9] + [0, -3, 2.5], ids=repr)
def test_plot_realizations_n_show(motor_sim, value):
    _, sim = motor_sim
    assert_clean(plotting.plot_realizations, sim, value, names=("n_show",))


def test_plot_realizations_arguments(motor_sim):
    _, sim = motor_sim
    with pytest.raises(ValueError, match="layout must be one of 'vertical', 'horizontal'"):
        plotting.plot_realizations(sim, layout="diagonal")
    with pytest.raises(ValueError, match="sim must be a Simulation"):
        plotting.plot_realizations(None)
    with pytest.raises(ValueError, match="state_names must give one label per state"):
        plotting.plot_realizations(sim, state_names=["a"])
    with pytest.raises(ValueError, match="regions"):
        plotting.plot_realizations(sim, regions=[1, 2])
    with pytest.raises(ValueError, match=r"regions\['bad'\] must be a Box"):
        plotting.plot_realizations(sim, regions={"bad": 3})
    fig = plotting.plot_realizations(sim, n_show=10**9)  # more than the paths: all of them, no error
    assert len(fig.axes) == 3


@SETTINGS
@given(junk_scalars())
def test_distance_plots_eps_property(motor_sim, eps):
    p, sim = motor_sim
    r = assert_clean(plotting.plot_mean_distance, sim, dict(p.labels), eps, names=("eps",))
    if not isinstance(r, ValueError):
        assert r.axes


def test_distance_plots_regions(motor_sim):
    _, sim = motor_sim
    for regions in (None, {}, {"W": "box"}, 5):
        with pytest.raises(ValueError, match="regions"):
            plotting.plot_rms_distance(sim, regions)


def test_case_figures_entries(motor_sim):
    p, sim = motor_sim
    for figures in ([("a", "nosuch", {})], [("a", "realizations")], [("a", "realizations", 5)], [7]):
        with pytest.raises(ValueError, match="figure"):
            plotting.case_figures(figures, sim, dict(p.labels))
    with pytest.raises(ValueError, match="n_show"):
        plotting.case_figures([("a", "realizations", {"n_show": "many"})], sim, dict(p.labels))


def test_write_case_figures_out_dir_and_dpi(motor_sim, tmp_path):
    _, sim = motor_sim
    case = cases.dc_motor()
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ValueError, match="exists and is not a folder"):
        plotting.write_case_figures(case, sim, f)
    with pytest.raises(ValueError, match="out_dir"):
        plotting.write_case_figures(case, sim, None)
    with pytest.raises(ValueError, match="dpi"):
        plotting.write_case_figures(case, sim, tmp_path, dpi="high")
    assert not list(tmp_path.glob("*.png"))


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"n_paths": 0}, "n_paths"),
        ({"n_paths": "10"}, "n_paths"),
        ({"horizon": -1}, "horizon"),
        ({"confidence": 1.0}, "confidence"),
        ({"confidence": None}, "confidence"),
        ({"conventions": ("sound", "mine")}, "convention"),
        ({"exit_paths": 2.5}, "exit_paths"),
    ],
)
def test_case_check_arguments(motor_sim, kw, name):
    from stochabs_nb.studies.guarantees_table import case_check

    p, _ = motor_sim
    with pytest.raises(ValueError, match=name):
        case_check("dc-motor", p.controller(), **kw)


def test_numbers_of_a_valid_call_unchanged(motor_sim):
    _, sim = motor_sim
    fig = plotting.plot_mean_distance(sim, cases.dc_motor().labels, eps=1.0)
    y = fig.axes[0].lines[0].get_ydata()
    np.testing.assert_allclose(y, np.mean(cases.dc_motor().labels["W"].distance(sim.paths), axis=0))


def test_write_case_figures_is_atomic(motor_sim, tmp_path, monkeypatch):
    """An interrupt while a figure is written leaves neither a partial PNG nor a temporary file."""
    from matplotlib.figure import Figure

    _, sim = motor_sim

    def interrupted(self, fname, *a, **k):
        with open(fname, "wb") as fh:
            fh.write(b"\x89PNG partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(Figure, "savefig", interrupted)
    with pytest.raises(KeyboardInterrupt):
        plotting.write_case_figures(cases.dc_motor(), sim, tmp_path)
    assert list(tmp_path.iterdir()) == []
