"""Rich display of results in Jupyter: one small HTML renderer every result class shares.

A result's ``_repr_html_`` lists its fields as a titled two-column table (:func:`html_table`), its ``__repr__`` as one
compact line (:func:`compact_repr`).  Everything is escaped; a value is shown as the text the package prints
(:func:`format_value`), never as a NumPy dump of a large array.
"""

from __future__ import annotations

import html
import math
from typing import Any, Iterable, Optional

import numpy as np

__all__ = ["format_value", "html_table", "compact_repr"]

_CSS = (
    "border-collapse:collapse;font-family:var(--jp-ui-font-family,sans-serif);font-size:13px;"
    "margin:2px 0;text-align:left"
)


def format_value(value: Any, digits: int = 6) -> str:
    """Short text for a value: numbers with ``digits`` significant digits, arrays by shape and dtype.

    Parameters
    ----------
    value : object
        The value.
    digits : int
        Significant digits of a float.

    Returns
    -------
    str
        ``"0.2863"``, ``"inf"``, ``"array (1001, 11) int32"``, a short list for a small 1-D array, ``str(value)``
        otherwise (cut at 200 characters).

    References
    ----------
    Not from the paper: IPython's rich display protocol (``_repr_html_``) and the toolkit's compact reprs.
    """
    if value is None:
        return "—"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return f"{int(value):,}".replace(",", " ")
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return str(v) if not math.isfinite(v) else f"{v:.{digits}g}"
    if isinstance(value, np.ndarray):
        if value.ndim <= 1 and value.size <= 6 and value.dtype.kind in "biuf":
            return "[" + ", ".join(format_value(x, digits) for x in value.tolist()) + "]"
        return f"array {tuple(value.shape)} {value.dtype}"
    text = str(value)
    return text if len(text) <= 200 else text[:197] + "..."


def html_table(title: str, rows: Iterable[tuple[str, Any]], note: Optional[str] = None) -> str:
    """A titled two-column HTML table of ``(name, value)`` rows (names and values escaped).

    Parameters
    ----------
    title : str
        The caption (e.g. ``"Certificate (sound convention)"``).
    rows : iterable of (str, object)
        Field name and value; a value is shown through :func:`format_value` unless it is already a ``str``.
    note : str, optional
        A line under the table (what the result rests on: an estimate, an assumption).

    Returns
    -------
    str
        The HTML fragment.

    Raises
    ------
    TypeError, ValueError
        When an item of ``rows`` is not a ``(name, value)`` pair.

    References
    ----------
    Not from the paper: IPython's rich display protocol (``_repr_html_``) and the toolkit's compact reprs.
    """
    body = "".join(
        f"<tr><th style='padding:1px 8px;font-weight:600'>{html.escape(str(k))}</th>"
        f"<td style='padding:1px 8px'>{html.escape(v if isinstance(v, str) else format_value(v))}</td></tr>"
        for k, v in rows
    )
    foot = f"<div style='font-size:12px;opacity:.8'>{html.escape(note)}</div>" if note else ""
    return (
        f"<div class='stochabs-result'><table style='{_CSS}'><caption style='font-weight:700;text-align:left'>"
        f"{html.escape(title)}</caption>{body}</table>{foot}</div>"
    )


def compact_repr(name: str, fields: Iterable[tuple[str, Any]]) -> str:
    """One-line ``Name(a=1, b=array (3, 2) float64)`` for a ``__repr__``.

    Parameters
    ----------
    name : str
        The class name.
    fields : iterable of (str, object)
        The fields shown.

    Returns
    -------
    str
        The line.

    Raises
    ------
    TypeError, ValueError
        When an item of ``fields`` is not a ``(name, value)`` pair.

    References
    ----------
    Not from the paper: IPython's rich display protocol (``_repr_html_``) and the toolkit's compact reprs.
    """
    return f"{name}(" + ", ".join(f"{k}={format_value(v)}" for k, v in fields) + ")"
