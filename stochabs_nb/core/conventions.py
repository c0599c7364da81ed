"""The two conventions every analysis function accepts, and their one check."""

__all__ = ["CONVENTIONS", "check_convention"]

#: ``"sound"``: only what a correct proof supports (the default); ``"paper"``: the formulas as printed.
CONVENTIONS = ("sound", "paper")


def check_convention(convention: str) -> str:
    """Check a ``convention`` argument.

    Parameters
    ----------
    convention : str
        ``"sound"`` or ``"paper"``.

    Returns
    -------
    str
        The convention, unchanged.

    Raises
    ------
    ValueError
        (:class:`~stochabs_nb.core.coerce.InputError`) if it is neither, naming the parameter (also for None,
        arrays and other non-strings).

    References
    ----------
    Not from the paper: the paper has one convention, its printed formulas (``"paper"``); the toolkit adds ``"sound"``,
    which departs from them where a step of a proof does not hold (errata E1–E8, docs/errata.md).
    """
    from stochabs_nb.core.coerce import choice

    return choice(
        "convention",
        convention,
        CONVENTIONS,
        hint="'sound' computes only what a correct proof supports; 'paper' the formulas as printed.",
    )
