"""Layer 1: sets and lattices — boxes, unions, finite sets (:mod:`.boxes`), the lattice [R^n]_eta (:mod:`.grid`),
outward-rounded interval arithmetic (:mod:`.intervals`, which re-exports :mod:`.interval_arith`, the interval type,
:mod:`.interval_functions`, the elementary functions, and :mod:`.taylor`, Taylor mode) and the erosion of a box or
union (:mod:`.eroded`).
Imports nothing else of the package."""

from stochabs_nb.sets.boxes import Box, BoxUnion, FiniteSet, SetLike, as_set
from stochabs_nb.sets.eroded import ErodedSet

__all__ = ["Box", "BoxUnion", "FiniteSet", "SetLike", "as_set", "ErodedSet"]
