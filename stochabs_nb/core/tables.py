"""Results that are tables, as :class:`pandas.DataFrame`: pandas is optional (``pip install 'stochabs_nb[tables]'``).

:func:`require_pandas` is the one place the package imports pandas; a missing pandas raises :class:`PandasMissingError`
(an :class:`ImportError`) that says how to install it.  Imports nothing else of the package.
"""

from __future__ import annotations

from typing import Any, Iterable, Mapping

__all__ = ["PandasMissingError", "require_pandas", "records_frame"]


class PandasMissingError(ImportError):
    """pandas is not installed; the message says ``pip install 'stochabs_nb[tables]'``.

    Parameters
    ----------
    *args
        The message.
    """


def require_pandas(what: str = "to_pandas()"):
    """The :mod:`pandas` module, or a clear error when it is not installed.

    Parameters
    ----------
    what : str
        What needs pandas (named in the message), e.g. ``"ReproductionTable.to_pandas"``.

    Returns
    -------
    module
        :mod:`pandas`.

    Raises
    ------
    PandasMissingError
        pandas cannot be imported (an :class:`ImportError`).

    References
    ----------
    Not from the paper: pandas, an optional dependency (the ``tables`` extra).
    """
    try:
        import pandas
    except ImportError as exc:
        raise PandasMissingError(
            f"{what} needs pandas, which is not installed: pip install 'stochabs_nb[tables]' (or pip install pandas)"
        ) from exc
    return pandas


def records_frame(records: Iterable[Mapping[str, Any]], what: str = "to_pandas()"):
    """A :class:`pandas.DataFrame` with one row per record.

    Parameters
    ----------
    records : iterable of mapping
        The rows (field name to value).
    what : str
        What asks (named in the error message when pandas is missing).

    Returns
    -------
    pandas.DataFrame
        The table.

    Raises
    ------
    PandasMissingError
        pandas is not installed.

    References
    ----------
    Not from the paper: pandas, an optional dependency (the ``tables`` extra).
    """
    return require_pandas(what).DataFrame(list(records))
