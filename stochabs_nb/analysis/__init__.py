"""Layer 3: analysis — the quadratic Lyapunov function and its constants (:mod:`.lyapunov`), delta-ISS-M_q
certificates (:mod:`.certificates`), moment bounds (:mod:`.bounds`), the theorems' formulas and conditions
(:mod:`.theorems`) and the choice of (epsilon, tau, eta, mu) by them (:mod:`.design`).

Import order, bottom to top: lyapunov < bounds < theorems < certificates, design (no cycle)."""

__all__: list[str] = []  # the names live in the submodules (imported by their full path)
