"""Bottom layer: small primitives every layer shares, each implemented once — the memory probe
(:mod:`.memory`) and the convention check (:mod:`.conventions`).  Imports nothing else of the package."""

from stochabs_nb.core.conventions import CONVENTIONS, check_convention
from stochabs_nb.core.memory import available_memory

__all__ = ["CONVENTIONS", "check_convention", "available_memory"]
