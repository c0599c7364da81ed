"""The exceptions documented in the Raises sections of stochabs_nb.studies (cli excepted) and stochabs_nb.viz.plotting
(issue 15 item 6): each entry point refuses bad input with the documented class and a message naming the argument,
before any expensive work (no case study is run here).  Also: the case figures' titles name the paper's printed
figure numbers (issue 15 item 3)."""

from __future__ import annotations

import types

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402

from stochabs_nb.core.coerce import InputError  # noqa: E402
from stochabs_nb.studies import cases, progress, report, reproduction, textfmt  # noqa: E402
from stochabs_nb.studies import guarantees_table as gt  # noqa: E402
from stochabs_nb.studies import room_temperature as rt  # noqa: E402
from stochabs_nb.synthesis import SpecError  # noqa: E402
from stochabs_nb.viz import plotting  # noqa: E402


# ------------------------------------------------------------------ cases
@pytest.mark.parametrize(
    "name, match",
    [(3, "case name must be a string"), (None, "case name must be a string"), ("nope", "Unknown case 'nope'")],
)
def test_get_case_refuses(name, match):
    with pytest.raises(InputError, match=match):
        cases.get_case(name)


def test_get_case_aliases_resolve():
    assert cases.get_case(" DC_Motor ").name == "dc-motor" and cases.get_case("rooms").name == "room-temperature"


def test_problem_refuses():
    with pytest.raises(InputError, match="grid must be 'paper' or 'design'"):
        cases.problem("dc-motor", grid="coarse")
    with pytest.raises(InputError, match="case must be a Case"):
        cases.problem(3.0)
    with pytest.raises(InputError, match="Unknown case"):
        cases.problem("nope")
    with pytest.raises(InputError, match="eta must be positive"):
        cases.problem("dc-motor", eta=-1.0)
    with pytest.raises(TypeError, match="unexpected keyword"):
        cases.problem("dc-motor", no_such_field=1)


def test_certificates_and_grid_refuse_what_is_not_a_paper_case():
    with pytest.raises(InputError, match="no printed P"):
        cases.paper_certificate(cases.room_temperature())
    for fn in (cases.paper_certificate, cases.sound_certificate, cases.paper_grid):
        with pytest.raises(InputError, match="case must be a Case"):
            fn("dc-motor")  # a name is not a case here
    # a case of no paper still has its own grid
    assert cases.paper_grid(cases.room_temperature()) == {"tau": 20.0, "eta": 0.22, "mu": None}


@pytest.mark.parametrize("n", [3, 6, 4.5, "4"])
def test_room_temperature_case_needs_4_or_5_rooms(n):
    with pytest.raises(InputError, match="n_rooms"):
        cases.room_temperature(n)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"n_rooms": 2}, "n_rooms must be at least 3"),
        ({"n_rooms": 9}, "n_rooms must be at most 8"),
        ({"sigma": -0.1}, "sigma"),
        ({"sigma": "a"}, "sigma"),
        ({"delta": 0.0}, "delta"),
        ({"delta": float("nan")}, "delta"),
        ({"half_width": "wide"}, "half_width"),
        ({"half_width": -1.0}, "half_width"),
    ],
)
def test_room_temperature_system_refuses(kw, match):
    with pytest.raises(InputError, match=match):
        rt.room_temperature_system(**kw)


def test_ring_drift_refuses_and_builds():
    with pytest.raises(InputError, match="n_rooms must be at least 3"):
        rt.ring_drift(2, 0.2, 0.022)
    with pytest.raises(InputError, match="eta_c"):
        rt.ring_drift(4, "0.2", 0.022)
    with pytest.raises(InputError, match="beta"):
        rt.ring_drift(4, 0.2, float("inf"))
    A = rt.ring_drift(4, 0.2, 0.022)  # independent: -(2 eta_c + beta) on the diagonal, eta_c for both neighbours
    ref = np.diag([-0.422] * 4) + 0.2 * (np.eye(4, k=1) + np.eye(4, k=-1) + np.eye(4, k=3) + np.eye(4, k=-3))
    np.testing.assert_allclose(A, ref)


# ------------------------------------------------------------------ reproduction
@pytest.mark.parametrize(
    "name, match",
    [
        ("room-temperature", "no published numbers"),
        ("rooms", "no published numbers"),
        ("nope", "Unknown case"),
        (7, "case name must be a string"),
    ],
)
def test_reproduce_refuses_before_any_computation(name, match):
    with pytest.raises(InputError, match=match):
        reproduction.reproduce(name)


def test_status_functions_refuse_what_they_cannot_compare():
    with pytest.raises(InputError, match="published"):
        reproduction.status_of("0.08", 0.0797)
    with pytest.raises(InputError, match="published"):
        reproduction.status_of(float("nan"), 0.0797)
    with pytest.raises(InputError, match="value must be"):
        reproduction.status_of(0.08, [0.0797])
    with pytest.raises(InputError, match="erratum must be a string"):
        reproduction.sound_status_of(0.08, 0.0797, 0.07, erratum=5)
    # what they do compare, checked by hand: 0.0797 rounds to the printed 0.08; 0.07787 rounds to 0.0779, but lies
    # within 0.1 % (7.78e-5) of 0.0778
    assert reproduction.status_of(0.08, 0.0797) == "match"
    assert reproduction.status_of(0.0778, 0.07787) == "close"
    assert reproduction.status_of(0.0778, 0.09) == "deviation"
    assert reproduction.sound_status_of(0.08, 0.0797, 0.07, erratum="E3") == "corrected (E3)"


# ------------------------------------------------------------------ guarantees table
def test_guarantees_table_refuses_cases_of_no_paper():
    with pytest.raises(InputError, match="no published guarantees"):
        gt.case_rows(cases.room_temperature(), "sound")
    with pytest.raises(InputError, match="no published guarantees"):
        gt.case_rows("room-temperature")
    with pytest.raises(InputError, match="convention"):
        gt.case_rows(cases.dc_motor(), "mine")
    with pytest.raises(InputError, match="case must be a Case"):
        gt.case_rows(42)
    with pytest.raises(InputError, match="no published guarantees"):
        gt.case_check("room-temperature", controller=None)  # refused before any simulation
    with pytest.raises(InputError, match="sim must be a Simulation"):
        gt.case_empirical_check(cases.dc_motor(), object())
    with pytest.raises(InputError, match="problem must be"):
        gt.design_check(cases.room_temperature(), object(), None)
    prob = types.SimpleNamespace(guarantees=lambda: [], horizon=3)
    with pytest.raises(InputError, match="confidence"):
        gt.design_check(cases.room_temperature(), prob, None, confidence=1.0)


# ------------------------------------------------------------------ reports
def test_reports_refuse_wrong_arguments():
    case = cases.dc_motor()
    with pytest.raises(InputError, match="needs the dict of case_report"):
        report.format_case_report("abstraction")
    with pytest.raises(KeyError):
        report.format_case_report({"stage": "abstraction", "case": "dc-motor"})
    with pytest.raises(InputError, match="model must be a SymbolicModel"):
        report.abstraction_report(case, object())
    with pytest.raises(InputError, match="Unknown case"):
        report.abstraction_report("nope", object())
    with pytest.raises(InputError, match="controller must be a Controller"):
        report.synthesis_report(case, object(), object())
    fake = types.SimpleNamespace(summary=lambda **kw: {})
    with pytest.raises(InputError, match="model must be a SymbolicModel"):
        report.synthesis_report(case, object(), fake)
    with pytest.raises(InputError, match="kernel_load_s"):
        report.synthesis_report(case, types.SimpleNamespace(grid=None), fake, kernel_load_s=-1.0)
    with pytest.raises(ValueError, match="needs the model"):
        report.case_report(case, controller=fake)
    with pytest.raises(InputError, match="Unknown case"):
        report.case_report("nope")
    with pytest.raises(InputError, match="x0"):
        report.x0_explanation(object(), "origin")
    with pytest.raises(SpecError, match="semantics"):
        report.semantics_of("sideways", object())
    assert report.semantics_of(None, types.SimpleNamespace(successors_mode="nearest")) == "deterministic"


# ------------------------------------------------------------------ text layout and progress
def test_textfmt_refuses():
    with pytest.raises(InputError, match="width must be at least 1"):
        textfmt.wrap("some words", width=0)
    with pytest.raises(InputError, match="width must be an integer"):
        textfmt.fit("x" * 200, width="wide")
    with pytest.raises(InputError, match="head must name at least one column"):
        textfmt.table([], [])
    with pytest.raises(InputError, match="wrap_col"):
        textfmt.table(["a", "b"], [["1", "2"]], wrap_col=2)
    with pytest.raises(InputError, match="legend items"):
        textfmt.legend([("key", "meaning", "extra")])
    with pytest.raises(InputError, match="legend items"):
        textfmt.legend([3])
    # an all-empty column (width 0 before) lays out
    assert textfmt.table(["", "b"], [["", "x"]]).splitlines() == [
        "   b",
        "----",
        "   x",
    ]  # widths 1 and 1, two spaces between


def test_stage_bar_refuses_bad_steps():
    with pytest.raises(InputError, match="steps"):
        progress.stage_bar("synthesis", -1)
    with pytest.raises(InputError, match="steps"):
        progress.stage_bar("synthesis", 2.5, enabled=False)
    quiet = progress.stage_bar("synthesis", 3, enabled=False)
    assert quiet.update(1) is None and quiet.close() is None


# ------------------------------------------------------------------ figures
@pytest.fixture(scope="module")
def motor():
    case = cases.dc_motor()
    p = cases.problem(case, eta=0.25, horizon=12)
    return case, p.simulate(n_paths=4, store_fine=True)


def test_plotting_refuses(motor, tmp_path):
    case, sim = motor
    with pytest.raises(InputError, match="figure must be a figure label of the paper"):
        plotting.plot_realizations(sim, 2, figure="fig9")
    with pytest.raises(InputError, match="figure must be a figure label"):
        plotting.plot_mean_distance(sim, case.labels, 1.0, figure="main_theorem")
    with pytest.raises(InputError, match="at least one region"):
        plotting.plot_rms_distance(sim, {}, 1.0)
    with pytest.raises(InputError, match="sim must be a Simulation"):
        plotting.spec_horizon(case, object())
    with pytest.raises(InputError, match="triples"):
        plotting.case_figures([("fig11",)], sim, case.labels)
    with pytest.raises(InputError, match="Unknown figure kind"):
        plotting.case_figures([("fig11", "histogram", {})], sim, case.labels)
    with pytest.raises(InputError, match="dpi"):
        plotting.write_case_figures(case, sim, tmp_path, dpi=5)
    with pytest.raises(InputError, match="out_dir must be a folder path"):
        plotting.write_case_figures(case, sim, 3)
    afile = tmp_path / "a_file"
    afile.write_text("")
    with pytest.raises(InputError, match="is not a folder"):
        plotting.write_case_figures(case, sim, afile)


def test_case_figure_titles_cite_the_papers_printed_figure_numbers(motor):
    import sys

    sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
    from test_paper_numbering import bare_labels

    case, sim = motor
    figs = plotting.case_figures(case.figures, sim, case.labels, 1.0, case.system.D.bounding_box())
    titles = {tag: fig._suptitle.get_text() for tag, fig in figs}
    assert titles["fig11"].endswith("(as Figure 3 (fig11) of the paper)")
    assert titles["fig22"].endswith("(as Figure 4 (fig22) of the paper)")
    for tag, fig in figs:
        texts = [fig._suptitle.get_text()] + [t for ax in fig.axes for t in (ax.get_title(), ax.get_ylabel())]
        assert bare_labels("\n".join(texts)) == [], tag
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        box = fig._suptitle.get_window_extent(canvas.get_renderer())
        assert box.x0 >= 0 and box.x1 <= fig.bbox.width  # the longer title still fits the figure
    # a tag that is not a paper figure (a case of no paper) keeps the plain title
    ((tag, fig),) = plotting.case_figures([("distance", "mean_distance", {})], sim, case.labels, 1.0)
    assert "of the paper" not in fig._suptitle.get_text()
