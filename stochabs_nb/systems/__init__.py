"""Layer 2: the control systems dxi = f(xi, u) dt + sigma(xi) dW — the base class and the Jacobian enclosure
(:mod:`.system`), :mod:`.linear` and :mod:`.nonlinear` — and the drift's expression tree
(:mod:`.expression`), from which Jacobian enclosures and compiled drift code are derived."""

from stochabs_nb.systems.linear import LinearSystem
from stochabs_nb.systems.nonlinear import NonlinearSystem
from stochabs_nb.systems.system import RIGOROUS_PROVENANCES, JacobianEnclosure, System, inf_norm

__all__ = ["System", "LinearSystem", "NonlinearSystem", "JacobianEnclosure", "inf_norm", "RIGOROUS_PROVENANCES"]
