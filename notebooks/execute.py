"""Execute the notebooks of this folder from their text sources and store them with their outputs.

The source of truth of each notebook is its Jupytext text file ``NN_name.py`` (percent format); the paired
``NN_name.ipynb`` holds the same cells plus the outputs that nbval compares (tests/test_notebooks.py).  This script
reads the ``.py``, keeps the cell ids and outputs of the existing ``.ipynb`` for cells that did not change
(``jupytext`` combine), executes the notebook top to bottom in a fresh kernel (nbclient) that imports this checkout,
and writes the ``.ipynb``.  A notebook whose run fails or produces an error output is not saved.

Usage::

    python notebooks/execute.py            # every notebook
    python notebooks/execute.py 02 03      # only the notebooks whose name starts with 02 or 03
    python notebooks/execute.py --no-exec  # only bring the .ipynb inputs in line with the .py (outputs kept)
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import jupytext
import nbformat
from jupytext.combine import combine_inputs_with_outputs

HERE = Path(__file__).resolve().parent
FORMATS = "ipynb,py:percent"


def sources() -> list[Path]:
    """Return the notebook text sources of this folder, sorted by name.

    Returns
    -------
    list of pathlib.Path
        Every ``NN_name.py`` next to this script.
    """
    return sorted(p for p in HERE.glob("[0-9][0-9]_*.py"))


def paired(src: Path) -> nbformat.NotebookNode:
    """Read a text notebook and combine it with the outputs of its stored ``.ipynb``.

    Parameters
    ----------
    src : pathlib.Path
        The ``NN_name.py`` text source.

    Returns
    -------
    nbformat.NotebookNode
        The cells of ``src``; cell ids and outputs of the existing ``.ipynb`` are kept for cells whose source did
        not change, new cells get the next free stable id ``NN-ii``.
    """
    nb = jupytext.read(src)
    ipynb = src.with_suffix(".ipynb")
    if ipynb.exists():
        nb = combine_inputs_with_outputs(nb, nbformat.read(ipynb, as_version=4), fmt="py:percent")
    nb.metadata.setdefault("jupytext", {})["formats"] = FORMATS
    nb.metadata["jupytext"].pop("text_representation", None)
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.metadata.setdefault("language_info", {"name": "python"})
    prefix = src.stem[:2]
    kept: set[str] = set()
    for cell in nb.cells:  # ids carried over from the stored notebook stay; duplicates and foreign ids are renewed
        cid = cell.get("id")
        if cid and cid not in kept and re.fullmatch(rf"{prefix}-\d\d+", cid):
            kept.add(cid)
        else:
            cell["id"] = None
    for i, cell in enumerate(nb.cells):
        if cell["id"] is None:
            k = i
            while f"{prefix}-{k:02d}" in kept:
                k += 1
            cell["id"] = f"{prefix}-{k:02d}"
            kept.add(cell["id"])
    return nb


def execute(nb: nbformat.NotebookNode, timeout: int = 1800) -> float:
    """Run a notebook top to bottom in a fresh ``python3`` kernel that imports this checkout.

    Parameters
    ----------
    nb : nbformat.NotebookNode
        The notebook, executed in place (outputs and execution counts replaced).
    timeout : int, optional
        Seconds allowed per cell.

    Returns
    -------
    float
        Wall-clock seconds of the run.
    """
    from nbclient import NotebookClient

    root = str(HERE.parent)
    parts = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    if root not in parts:
        os.environ["PYTHONPATH"] = os.pathsep.join([root] + parts)
    t = time.perf_counter()
    NotebookClient(nb, timeout=timeout, kernel_name="python3", resources={"metadata": {"path": str(HERE)}}).execute()
    return time.perf_counter() - t


_WIDGET_STATE = "application/vnd.jupyter.widget-state+json"
_HEX32 = re.compile(r"(?<![0-9A-Za-z])[0-9a-f]{32}(?![0-9A-Za-z])")


def stable_widget_ids(nb: nbformat.NotebookNode, name: str) -> nbformat.NotebookNode:
    """Replace the random widget model ids of an executed notebook by ids derived from its name and their order.

    ipywidgets gives every widget a fresh random id on each run; stored as they are, a re-run of an unchanged
    notebook would rewrite thousands of lines of the ``.ipynb`` (its widget state and the outputs that name the
    widgets).  The ``k``-th widget of the saved state (in creation order) gets the id
    ``sha256(f"{name}:{k}")[:32]``, everywhere the old id appears: a re-run that creates the same widgets stores
    the same bytes.

    Parameters
    ----------
    nb : nbformat.NotebookNode
        An executed notebook.
    name : str
        The notebook's name (``NN_name``), part of each id.

    Returns
    -------
    nbformat.NotebookNode
        The notebook with the new ids (``nb`` itself when it holds no widget state).
    """
    state = nb.metadata.get("widgets", {}).get(_WIDGET_STATE, {}).get("state", {})
    if not state:
        return nb
    new = {old: hashlib.sha256(f"{name}:{k}".encode()).hexdigest()[:32] for k, old in enumerate(state)}
    text = _HEX32.sub(lambda m: new.get(m.group(0), m.group(0)), json.dumps(nb))
    return nbformat.from_dict(json.loads(text))


def errors(nb: nbformat.NotebookNode) -> list:
    """Return the error outputs of a notebook.

    Parameters
    ----------
    nb : nbformat.NotebookNode
        An executed notebook.

    Returns
    -------
    list
        Every output of type ``error``, in cell order.
    """
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    return [o for o in outputs if o.get("output_type") == "error"]


def main(argv: list[str]) -> int:
    """Execute (or only sync) the requested notebooks.

    Parameters
    ----------
    argv : list of str
        Name prefixes (``02``) and the flag ``--no-exec``.

    Returns
    -------
    int
        0 when every requested notebook was written, 1 otherwise.
    """
    run = "--no-exec" not in argv
    wanted = [a for a in argv if not a.startswith("--")]
    status = 0
    for src in sources():
        if wanted and not any(src.stem.startswith(w) for w in wanted):
            continue
        nb = paired(src)
        if run:
            try:
                dt = execute(nb)
            except Exception as exc:  # noqa: BLE001 - report and go on with the next notebook
                dbg = Path(tempfile.gettempdir()) / f"{src.stem}.failed.ipynb"
                nbformat.write(nb, dbg)
                msg = re.sub(r"\x1b\[[0-9;]*m", "", str(exc))
                print(f"{src.stem}: FAILED, partial run in {dbg}: {type(exc).__name__}: {msg[-1200:]}", flush=True)
                status = 1
                continue
            if errors(nb):
                print(f"{src.stem}: error outputs, not saved", flush=True)
                status = 1
                continue
            print(f"{src.stem}: executed in {dt:.1f} s", flush=True)
        for c in nb.cells:  # execution metadata holds timestamps: keep the stored files stable
            c.get("metadata", {}).pop("execution", None)
        nb = stable_widget_ids(nb, src.stem)  # and the widgets' random ids
        nbformat.write(nb, src.with_suffix(".ipynb"))
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
