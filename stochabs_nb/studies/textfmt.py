"""Plain-text layout of what the command line prints: every line at most :data:`WIDTH` (100) columns.

:func:`table` lays out columns (the widest text column wraps inside its width), each row's note wrapped under
the row; :func:`wrap` wraps a paragraph with a hanging indent; :func:`legend` prints a table's legend;
:func:`fit` wraps the long lines of an already formatted text (keeping each line's indent).
"""

from __future__ import annotations

import textwrap
from typing import Iterable, Optional, Sequence

from stochabs_nb.core.coerce import InputError, integer

__all__ = ["WIDTH", "wrap", "fit", "table", "legend"]

#: the widest line the command line prints
WIDTH = 100


def _wrap_lines(text: str, width: int, first: str, rest: str) -> list:
    """The lines of ``text`` wrapped to ``width``: the first indented by ``first``, the others by ``rest`` (long words
    broken, never at hyphens)."""
    return textwrap.wrap(
        text,
        width=width,
        initial_indent=first,
        subsequent_indent=rest,
        break_long_words=True,
        break_on_hyphens=False,
    )


def wrap(text: str, width: int = WIDTH, indent: str = "", hang: str = "    ") -> str:
    """``text`` wrapped to ``width`` columns, the first line indented by ``indent``, the others by ``indent + hang``.

    Parameters
    ----------
    text : str
        One paragraph (its whitespace is normalised).
    width : int
        Widest line.
    indent, hang : str
        Indent of the first line; extra indent of the following lines.

    Returns
    -------
    str
        The wrapped lines joined by newlines (``indent`` alone for an empty text).

    Raises
    ------
    InputError
        When ``width`` is not an integer of at least 1.

    References
    ----------
    Not from the paper: plain-text layout of the command line's output with the standard library's
    :mod:`textwrap`.
    """
    width = integer("width", width, low=1)
    text = " ".join(str(text).split())
    if not text:
        return indent.rstrip()
    return "\n".join(_wrap_lines(text, width, indent, indent + hang))


def fit(text: str, width: int = WIDTH, hang: str = "    ") -> str:
    """The lines of ``text`` longer than ``width`` wrapped (each keeps its own indent, continuation lines hang).

    Parameters
    ----------
    text : str
        Formatted text.
    width : int
        Widest line.
    hang : str
        Extra indent of continuation lines.

    Returns
    -------
    str
        The text, every line at most ``width`` columns (a line whose indent alone is wider keeps one word a line).

    Raises
    ------
    InputError
        When ``width`` is not an integer of at least 1.

    References
    ----------
    Not from the paper: plain-text layout of the command line's output with the standard library's
    :mod:`textwrap`.
    """
    width = integer("width", width, low=1)
    out = []
    for line in str(text).splitlines():
        if len(line) <= width:
            out.append(line)
            continue
        ind = line[: len(line) - len(line.lstrip())]
        out += _wrap_lines(line.strip(), width, ind, ind + hang)
    return "\n".join(out)


def _cells(row, n):
    return [("" if c is None else str(c)) for c in list(row)[:n]] + [""] * max(0, n - len(row))


def table(
    head: Sequence[str],
    rows: Iterable[Sequence],
    notes: Optional[Sequence[str]] = None,
    *,
    width: int = WIDTH,
    wrap_col: int = 0,
    indent: str = "",
    note_prefix: str = "note: ",
) -> str:
    """Columns that fit ``width``: the column ``wrap_col`` wraps inside what the other columns leave.

    Parameters
    ----------
    head : sequence of str
        Column titles.
    rows : iterable of sequences
        The cells (``None`` prints empty).
    notes : sequence of str, optional
        One note per row (empty: none), wrapped under its row.
    width : int
        Widest line.
    wrap_col : int
        The column that wraps (the others keep their width; a cell wider than the room left wraps too).
    indent : str
        Indent of every line.
    note_prefix : str
        Text in front of each note.

    Returns
    -------
    str
        The title line, a rule, then the rows (and their notes).

    Raises
    ------
    InputError
        When ``width`` is not an integer of at least 1, ``head`` is empty, or ``wrap_col`` is not the index of a
        column.
    TypeError
        When ``head`` or a row is not iterable.

    References
    ----------
    Not from the paper: plain-text layout of the command line's output with the standard library's
    :mod:`textwrap`.
    """
    width = integer("width", width, low=1)
    head = [str(h) for h in head]
    n = len(head)
    if n == 0:
        raise InputError("table: head must name at least one column.")
    wrap_col = integer("wrap_col", wrap_col, low=0, high=n - 1, hint="It is the index of the column that wraps.")
    body = [_cells(r, n) for r in rows]
    notes = list(notes or [""] * len(body))
    sep = "  "
    w = [max([1, len(head[i])] + [len(b[i]) for b in body]) for i in range(n)]  # an empty column: 1 wide
    room = width - len(indent) - len(sep) * (n - 1)
    others = sum(w) - w[wrap_col]
    if others + w[wrap_col] > room:
        # shrink the wrapping column first, then the widest others, down to at least 8 columns each
        w[wrap_col] = max(8, room - others)
        while sum(w) > room:
            i = max(range(n), key=lambda j: w[j])
            if w[i] <= 8:
                break
            w[i] -= 1

    def lines_of(cells):
        cols = [textwrap.wrap(c, width=w[i], break_long_words=True) or [""] for i, c in enumerate(cells)]
        depth = max(len(c) for c in cols)
        out = []
        for k in range(depth):
            parts = [(cols[i][k] if k < len(cols[i]) else "").ljust(w[i]) for i in range(n)]
            out.append((indent + sep.join(parts)).rstrip())
        return out

    out = lines_of(head)
    out.append(indent + "-" * min(width - len(indent), sum(w) + len(sep) * (n - 1)))
    for b, note in zip(body, notes + [""] * (len(body) - len(notes))):
        out += lines_of(b)
        if note:
            out.append(wrap(note_prefix + note, width, indent + "    ", "  "))
    return "\n".join(out)


def legend(items: Iterable, title: str = "Legend", width: int = WIDTH, indent: str = "  ") -> str:
    """A legend: ``title:`` then one wrapped ``key: meaning`` line per item (or a plain line per string).

    Parameters
    ----------
    items : iterable of (str, str) or str
        ``(key, meaning)`` pairs, or sentences.
    title : str
        The heading.
    width : int
        Widest line.
    indent : str
        Indent of the items.

    Returns
    -------
    str
        The legend.

    Raises
    ------
    InputError
        When ``width`` is not an integer of at least 1, or an item is neither a string nor a ``(key, meaning)``
        pair.

    References
    ----------
    Not from the paper: plain-text layout of the command line's output with the standard library's
    :mod:`textwrap`.
    """
    width = integer("width", width, low=1)
    out = [f"{title}:"]
    for it in items:
        if isinstance(it, str):
            out.append(wrap(it, width, indent, "  "))
        else:
            try:
                k, v = it
            except (TypeError, ValueError):
                raise InputError(f"legend items must be strings or (key, meaning) pairs, got {it!r}.") from None
            out.append(wrap(f"{k}: {v}", width, indent, "  "))
    return "\n".join(out)
