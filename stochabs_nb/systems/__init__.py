"""Layer 2: the control systems dxi = f(xi, u) dt + sigma(xi) dW (:mod:`.system`) and the drift's expression tree
(:mod:`.expression`), from which Jacobian enclosures and compiled drift code are derived."""

from stochabs_nb.systems.system import (
    RIGOROUS_PROVENANCES,
    JacobianEnclosure,
    LinearSystem,
    NonlinearSystem,
    System,
    inf_norm,
)

__all__ = ["System", "LinearSystem", "NonlinearSystem", "JacobianEnclosure", "inf_norm", "RIGOROUS_PROVENANCES"]
