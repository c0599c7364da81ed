"""Re-running an unchanged notebook stores the same bytes: the widgets' random model ids are replaced by ids derived
from the notebook's name and the widgets' order (notebooks/execute.py, issue 14 "running the notebooks dirties
tracked files")."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import uuid
from pathlib import Path

import nbformat

ROOT = Path(__file__).resolve().parents[1]
STATE = "application/vnd.jupyter.widget-state+json"


def _execute_module():
    spec = importlib.util.spec_from_file_location("notebooks_execute", ROOT / "notebooks" / "execute.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _notebook(ids):
    a, b = ids
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("dash")
    cell.id = "00-01"
    cell.outputs = [
        nbformat.v4.new_output(
            "execute_result",
            data={
                "application/vnd.jupyter.widget-view+json": {"model_id": a, "version_major": 2, "version_minor": 0},
                "text/plain": "VBox(...)",
                # a hex string that is not a widget id stays as it is
                "text/html": f"<img data-sha='{'ab' * 16}'>",
            },
            execution_count=1,
        )
    ]
    nb.cells = [cell]
    nb.metadata["widgets"] = {
        STATE: {
            "state": {
                a: {"model_name": "VBoxModel", "state": {"children": [f"IPY_MODEL_{b}"]}},
                b: {"model_name": "HTMLModel", "state": {"value": "x"}},
            },
            "version_major": 2,
            "version_minor": 0,
        }
    }
    return nb


def test_two_runs_with_different_random_ids_store_the_same_bytes():
    ex = _execute_module()
    runs = [ex.stable_widget_ids(_notebook((uuid.uuid4().hex, uuid.uuid4().hex)), "00_x") for _ in range(2)]
    assert nbformat.writes(runs[0]) == nbformat.writes(runs[1])
    first, second = (hashlib.sha256(f"00_x:{k}".encode()).hexdigest()[:32] for k in range(2))
    nb = runs[0]
    assert list(nb.metadata["widgets"][STATE]["state"]) == [first, second]
    assert nb.metadata["widgets"][STATE]["state"][first]["state"]["children"] == [f"IPY_MODEL_{second}"]
    data = nb.cells[0].outputs[0]["data"]
    assert data["application/vnd.jupyter.widget-view+json"]["model_id"] == first
    assert data["text/html"] == f"<img data-sha='{'ab' * 16}'>"
    nbformat.validate(nb)


def test_a_notebook_without_widgets_is_returned_as_it_is():
    ex = _execute_module()
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell("1 + 1")]
    assert ex.stable_widget_ids(nb, "01_x") is nb


def test_the_stored_dashboard_notebook_has_the_stable_ids():
    """notebooks/00_dashboard.ipynb was written by execute.py with stable ids: a re-run leaves it byte for byte (the
    file stores the state's keys sorted, so the set is compared)."""
    nb = json.loads((ROOT / "notebooks" / "00_dashboard.ipynb").read_text())
    ids = set(nb["metadata"]["widgets"][STATE]["state"])
    assert ids and ids == {hashlib.sha256(f"00_dashboard:{k}".encode()).hexdigest()[:32] for k in range(len(ids))}
    view = nb["cells"][1]["outputs"][0]["data"]["application/vnd.jupyter.widget-view+json"]["model_id"]
    assert view in ids
