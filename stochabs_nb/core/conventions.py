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
        If it is neither.
    """
    if convention not in CONVENTIONS:
        raise ValueError(f"convention must be 'sound' or 'paper', got {convention!r}.")
    return convention
