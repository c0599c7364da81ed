"""Issue 14: the dashboard's Build tab says why x0 is not winning (stochabs_nb.synthesis.explain), as the CLI does.

The default dc-motor setting (epsilon = 1) puts x0 = (-5, 0) on the boundary of D, where it is not winning.  The
explanation's first line (x0's cell) is shown, the rest is folded under a details toggle; a failing explanation is
one line, never a traceback, and the build stands.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

pytest.importorskip("ipywidgets")

from stochabs_nb import cases  # noqa: E402
from stochabs_nb.studies import report  # noqa: E402
from stochabs_nb.synthesis import explain, x0_explanation  # noqa: E402
from stochabs_nb.viz.dashboard import build, certstore, dashboard  # noqa: E402
from stochabs_nb.viz.dashboard.build import winning_initial_mask  # noqa: E402
from stochabs_nb.viz.dashboard.render import _x0_reason_html  # noqa: E402


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv(certstore.CACHE_ENV, str(tmp_path_factory.mktemp("cache")))
    d = dashboard(case=cases.dc_motor(), debounce_s=0, curve_points=2, guarantee_points=8)
    res = d.build(n_paths=3)
    yield d, res
    mp.undo()


def _visible(html_text: str) -> str:
    """The text shown without opening any details toggle (the summary line stays visible)."""
    t = re.sub(r"<details.*?<summary>(.*?)</summary>.*?</details>", r"\1", html_text, flags=re.S)
    return re.sub(r"<[^>]+>", "", t)


def test_one_implementation_reexported_where_it_was():
    assert report.x0_explanation is x0_explanation is explain.x0_explanation
    assert "x0_explanation" in report.__all__ and "x0_explanation" in explain.__all__


def test_a_non_winning_x0_is_explained_in_the_build_tab(built):
    d, res = built
    assert res is not None and not res.x0_winning and res.simulation is None
    ctrl, grid = res.controller, res.model.grid
    lines = res.x0_explanation.splitlines()
    # independent of the explanation: x0's cell by brute force over the grid, the nearest winning state likewise
    pts = grid.points(np.arange(res.model.n_states))
    x0 = np.asarray(d.x0, dtype=float)
    cell = int(np.argmin(np.max(np.abs(pts - x0), axis=1)))
    assert f"(state {cell};" in lines[0] and lines[0].startswith("x0 = (-5, 0) lies in the cell")
    win = winning_initial_mask(ctrl)
    assert 0 < win.sum() == res.n_winning
    dist = np.max(np.abs(pts[win] - x0), axis=1)
    best = int(np.nonzero(win)[0][np.argmin(dist)])
    assert "nearest winning state: " in lines[-1] and f"(state {best}), {dist.min():.4g} from x0" in lines[-1]
    assert any("boundary of D (0 from it)" in ln for ln in lines)  # x0 lies on D's boundary
    assert any(ln.startswith("which part fails: ") for ln in lines)
    # the Build tab: the first line visible, the others under one details toggle
    out = d.build_out.value
    shown = _visible(out)
    assert "is not winning" in shown and lines[0] in shown
    assert "nearest winning state" not in shown and "boundary of D" not in shown
    assert out.count("<details") == 1 and "nearest winning state: " in out and "which part fails" in out
    assert "Traceback" not in out and not d.build_button.disabled


def test_a_failing_explanation_is_one_line_and_the_build_stands(built, monkeypatch):
    d, _ = built

    def broken(*args, **kwargs):
        raise RuntimeError("boom\n  with a second line")

    monkeypatch.setattr(build, "x0_explanation", broken)
    res = d.build(n_paths=3)  # the cached model and controller are reused
    assert res is not None and not res.x0_winning
    assert res.x0_explanation == "(no explanation: RuntimeError: boom with a second line)"
    out = d.build_out.value
    assert "(no explanation: RuntimeError: boom with a second line)" in _visible(out)
    assert "<details" not in out and "Traceback" not in out and not d.build_button.disabled


def test_the_reason_html_escapes_and_folds():
    assert _x0_reason_html("") == ""
    one = _x0_reason_html("a <b> & c")
    assert "a &lt;b&gt; &amp; c" in one and "<details" not in one
    many = _x0_reason_html("first\n\n  second   line \nthird")
    assert _visible(many).startswith("first") and "2 more lines" in many
    assert "<li>second line</li><li>third</li>" in many
