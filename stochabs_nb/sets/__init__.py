"""Layer 1: sets and lattices — boxes, unions, finite sets (:mod:`.boxes`), the lattice [R^n]_eta (:mod:`.grid`) and
outward-rounded interval arithmetic (:mod:`.intervals`).  Imports nothing else of the package."""
from stochabs_nb.sets.boxes import Box, BoxUnion, FiniteSet, SetLike, as_set

__all__ = ["Box", "BoxUnion", "FiniteSet", "SetLike", "as_set"]
