"""Bottom layer: small primitives every layer shares, each implemented once — the memory probe and budget check
(:mod:`.memory`), the convention check (:mod:`.conventions`) and the argument coercion (:mod:`.coerce`).  Imports
nothing else of the package."""

from stochabs_nb.core.conventions import CONVENTIONS, check_convention
from stochabs_nb.core.coerce import InputError, NumericalRangeError
from stochabs_nb.core.memory import MemoryBudgetError, available_memory

__all__ = [
    "CONVENTIONS",
    "check_convention",
    "available_memory",
    "MemoryBudgetError",
    "InputError",
    "NumericalRangeError",
]
