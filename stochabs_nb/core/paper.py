"""The paper's printed numbering: what a reader of the printed paper calls each LaTeX label.

The package speaks of the paper's results by their LaTeX label keys (``main_theorem``, ``lemma6``, ``T2``…) because
those are stable; a reader of the printed paper knows them as "Theorem 5.1", "Theorem 5.10", "Equation (5.1)".
:func:`cite` gives both — ``cite("main_theorem") == "Theorem 5.1 (main_theorem)"`` — and is what user-facing text uses;
:func:`printed` gives the printed name alone.

The table (:data:`LABELS`) was derived from the environments and counters of the paper's LaTeX source (``amsart``:
theorems, lemmas, corollaries, propositions, definitions and remarks share one counter numbered within sections,
equations are numbered within sections, figures through the document) by :mod:`stochabs_nb.core._paper_parse` and is
shipped as the generated module :mod:`stochabs_nb.core._paper_numbers`; the tests check it against the source's
structure.  Imports nothing of the package but :mod:`.coerce`.

References
----------
M. Zamani, P. Mohajerin Esfahani, R. Majumdar, A. Abate, J. Lygeros, "Symbolic control of stochastic systems via
approximately bisimilar finite abstractions", IEEE Transactions on Automatic Control 59(12), 2014.  The numbers are
those the authors' LaTeX source prints (``amsart`` style, the preprint); the journal's typesetting may number
differently.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping, Optional, Tuple

from stochabs_nb.core._paper_numbers import ENTRIES
from stochabs_nb.core.coerce import InputError

__all__ = ["PaperLabel", "LABELS", "lookup", "printed", "cite", "cite_if_label", "number", "kind", "labels"]


@dataclass(frozen=True)
class PaperLabel:
    """One label of the paper with its printed kind and number.

    Parameters
    ----------
    label : str
        The LaTeX label key (``"main_theorem"``).
    kind : str
        The printed kind: ``"Theorem"``, ``"Lemma"``, ``"Corollary"``, ``"Proposition"``, ``"Definition"``,
        ``"Remark"``, ``"Equation"``, ``"Figure"`` or ``"Section"``.
    number : str or None
        The printed number (``"5.1"``); ``None`` for a label the source puts on an unnumbered equation row.
    env : str
        The LaTeX environment the label is in (``"theorem"``, ``"align"``…).

    References
    ----------
    Not from the paper: the printed numbering of the paper's LaTeX source (``amsart`` counters), derived by
    :mod:`stochabs_nb.core._paper_parse`; the numbered results themselves are the paper's.
    """

    label: str
    kind: str
    number: Optional[str]
    env: str

    @property
    def printed(self) -> str:
        """The printed name: ``"Theorem 5.1"``, ``"Equation (5.1)"``, ``"Figure 3"``, ``"Section 2.1"``."""
        if self.number is None:
            return f"an unnumbered {self.kind.lower()}"
        if self.kind == "Equation":
            return f"Equation ({self.number})"
        return f"{self.kind} {self.number}"

    @property
    def cite(self) -> str:
        """The printed name with the label key in parentheses: ``"Theorem 5.1 (main_theorem)"``."""
        return f"{self.printed} ({self.label})"

    def __str__(self) -> str:
        return self.cite


#: Every label of the paper (theorem-like environments, equations, figures, sections), in source order.
LABELS: Mapping[str, PaperLabel] = MappingProxyType({e[0]: PaperLabel(*e) for e in ENTRIES})


def labels(kind: Optional[str] = None) -> Tuple[str, ...]:
    """The label keys of the paper, in source order.

    Parameters
    ----------
    kind : str, optional
        Only the labels of this printed kind (``"Theorem"``, ``"Equation"``, ``"Figure"``…; case-insensitive).

    Returns
    -------
    tuple of str
        The label keys.

    Raises
    ------
    InputError
        ``kind`` is not one of the kinds in the table.

    References
    ----------
    Not from the paper: the printed numbering of the paper's LaTeX source (``amsart`` counters), derived by
    :mod:`stochabs_nb.core._paper_parse`; the numbered results themselves are the paper's.
    """
    if kind is None:
        return tuple(LABELS)
    kinds = sorted({e.kind for e in LABELS.values()})
    if not isinstance(kind, str) or kind.capitalize() not in kinds:
        raise InputError(f"kind must be one of {kinds}, got {kind!r}")
    return tuple(k for k, e in LABELS.items() if e.kind == kind.capitalize())


def lookup(label: str) -> PaperLabel:
    """The paper's entry for a LaTeX label key.

    Parameters
    ----------
    label : str
        A LaTeX label key of the paper (``"main_theorem"``, ``"lemma6"``, ``"T2"``, ``"fig11"``).

    Returns
    -------
    PaperLabel
        Its printed kind and number.

    Raises
    ------
    InputError
        ``label`` is not a label of the paper (the message lists the closest keys).

    References
    ----------
    Not from the paper: the printed numbering of the paper's LaTeX source (``amsart`` counters), derived by
    :mod:`stochabs_nb.core._paper_parse`; the numbered results themselves are the paper's.
    """
    if isinstance(label, PaperLabel):
        return label
    if not isinstance(label, str):
        raise InputError(f"label must be a LaTeX label key of the paper (a str such as 'main_theorem'), got {label!r}")
    entry = LABELS.get(label) or LABELS.get(label.strip())
    if entry is None:
        close = difflib.get_close_matches(label, list(LABELS), n=4, cutoff=0.5)
        hint = f"; closest: {', '.join(close)}" if close else ""
        raise InputError(
            f"{label!r} is not a label of the paper{hint} "
            "(stochabs_nb.core.paper.labels() lists all of them, e.g. 'main_theorem', 'lemma6', 'T2', 'fig11')"
        )
    return entry


def printed(label: str) -> str:
    """The printed name of a label: ``printed("main_theorem") == "Theorem 5.1"``.

    Parameters
    ----------
    label : str
        A LaTeX label key of the paper.

    Returns
    -------
    str
        ``"Theorem 5.1"``, ``"Equation (5.1)"``, ``"Figure 3"``, ``"Section 2.1"`` (``"an unnumbered equation"`` for
        the one label the source puts on an unnumbered row).

    Raises
    ------
    InputError
        ``label`` is not a label of the paper.

    References
    ----------
    Not from the paper: the printed numbering of the paper's LaTeX source (``amsart`` counters), derived by
    :mod:`stochabs_nb.core._paper_parse`; the numbered results themselves are the paper's.
    """
    return lookup(label).printed


def cite(label: str) -> str:
    """The printed name with the label key: ``cite("main_theorem") == "Theorem 5.1 (main_theorem)"``.

    This is the form user-facing text uses: a reader of the printed paper finds the number, a reader of the code the
    key.

    Parameters
    ----------
    label : str
        A LaTeX label key of the paper.

    Returns
    -------
    str
        ``"<printed> (<label>)"``.

    Raises
    ------
    InputError
        ``label`` is not a label of the paper.

    References
    ----------
    Not from the paper: the printed numbering of the paper's LaTeX source (``amsart`` counters), derived by
    :mod:`stochabs_nb.core._paper_parse`; the numbered results themselves are the paper's.
    """
    return lookup(label).cite


def cite_if_label(text: str) -> str:
    """:func:`cite` for a label of the paper, the text unchanged otherwise.

    For fields that hold either a paper label or the project's own description (``MomentBound.equation`` is
    ``"up_bound3"`` or ``"moment ODEs (docs/sound_moment_bounds.md)"``).

    Parameters
    ----------
    text : str
        A label key or any text.

    Returns
    -------
    str
        ``cite(text)`` when ``text`` is a label of the paper, else ``str(text)`` (never raises).

    References
    ----------
    Not from the paper: the printed numbering of the paper's LaTeX source (``amsart`` counters), derived by
    :mod:`stochabs_nb.core._paper_parse`; the numbered results themselves are the paper's.
    """
    return LABELS[text].cite if isinstance(text, str) and text in LABELS else str(text)


def number(label: str) -> Optional[str]:
    """The printed number of a label alone: ``number("main_theorem") == "5.1"``.

    Parameters
    ----------
    label : str
        A LaTeX label key of the paper.

    Returns
    -------
    str or None
        The number; ``None`` for a label on an unnumbered equation row.

    Raises
    ------
    InputError
        ``label`` is not a label of the paper.

    References
    ----------
    Not from the paper: the printed numbering of the paper's LaTeX source (``amsart`` counters), derived by
    :mod:`stochabs_nb.core._paper_parse`; the numbered results themselves are the paper's.
    """
    return lookup(label).number


def kind(label: str) -> str:
    """The printed kind of a label: ``kind("lemma6") == "Theorem"`` (the label key says lemma, the paper Theorem).

    Parameters
    ----------
    label : str
        A LaTeX label key of the paper.

    Returns
    -------
    str
        ``"Theorem"``, ``"Lemma"``, ``"Corollary"``, ``"Definition"``, ``"Remark"``, ``"Equation"``, ``"Figure"`` or
        ``"Section"``.

    Raises
    ------
    InputError
        ``label`` is not a label of the paper.

    References
    ----------
    Not from the paper: the printed numbering of the paper's LaTeX source (``amsart`` counters), derived by
    :mod:`stochabs_nb.core._paper_parse`; the numbered results themselves are the paper's.
    """
    return lookup(label).kind
