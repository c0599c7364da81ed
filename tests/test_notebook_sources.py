"""The notebooks' text sources and their stored ``.ipynb`` hold the same cells.

Each notebook of ``notebooks/`` is a Jupytext pair: ``NN_name.py`` (percent format, the source of truth, linted by
ruff in tests/test_architecture.py) and ``NN_name.ipynb`` (the same cells plus the outputs that nbval compares in
tests/test_notebooks.py).  An edit made in one of the two and not synced (``python notebooks/execute.py``, or
``jupytext --sync``) fails here.
"""

from __future__ import annotations

import difflib
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NB_DIR = ROOT / "notebooks"
FORMATS = "ipynb,py:percent"
NOTEBOOKS = sorted(NB_DIR.glob("*.ipynb"))
SOURCES = sorted(NB_DIR.glob("[0-9][0-9]_*.py"))
# cell metadata that Jupyter or nbclient add and that the text format does not carry
VOLATILE = {"execution", "ExecuteTime", "collapsed", "scrolled", "jupyter", "trusted"}


def _cells(nb) -> list[tuple[str, str, dict]]:
    return [
        (
            c["cell_type"],
            c["source"] if isinstance(c["source"], str) else "".join(c["source"]),
            {k: v for k, v in c.get("metadata", {}).items() if k not in VOLATILE},
        )
        for c in nb["cells"]
    ]


def test_every_notebook_has_its_text_source():
    assert NOTEBOOKS, "no notebooks"
    assert [p.stem for p in NOTEBOOKS] == [p.stem for p in SOURCES], (
        f"unpaired: .ipynb without .py {sorted({p.stem for p in NOTEBOOKS} - {p.stem for p in SOURCES})}, "
        f".py without .ipynb {sorted({p.stem for p in SOURCES} - {p.stem for p in NOTEBOOKS})}"
    )
    assert not (NB_DIR / "make_notebooks.py").exists(), "notebook code must not live in Python strings"


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_ipynb_declares_the_pairing(nb):
    meta = json.loads(nb.read_text())["metadata"]
    assert meta.get("jupytext", {}).get("formats") == FORMATS, (
        f"{nb.name}: notebook metadata jupytext.formats must be {FORMATS!r} (jupytext --set-formats {FORMATS})"
    )


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_ipynb_cells_equal_text_source(nb):
    jupytext = pytest.importorskip("jupytext", reason="jupytext is not installed (it is in the 'test' extra)")
    src = nb.with_suffix(".py")
    assert src.is_file(), f"{src.name} missing"
    text = jupytext.read(src)
    assert text.metadata.get("jupytext", {}).get("formats") == FORMATS, f"{src.name}: header formats != {FORMATS!r}"
    stored, expected = _cells(json.loads(nb.read_text())), _cells(text)
    if stored == expected:
        return
    for i, (a, b) in enumerate(zip(stored, expected)):
        if a != b:
            diff = "\n".join(
                difflib.unified_diff(
                    b[1].splitlines(), a[1].splitlines(), f"{src.name} cell {i}", f"{nb.name} cell {i}", lineterm=""
                )
            )
            pytest.fail(
                f"{nb.name} and {src.name} differ at cell {i} (types {a[0]}/{b[0]}, metadata "
                f"{a[2]}/{b[2]}):\n{diff}\nsync with: python notebooks/execute.py {nb.stem[:2]} "
                f"(or jupytext --sync {src.relative_to(ROOT)})"
            )
    pytest.fail(
        f"{nb.name} has {len(stored)} cells, {src.name} has {len(expected)}: sync with "
        f"python notebooks/execute.py {nb.stem[:2]}"
    )
