"""The quantisation grids of the paper's case studies (its Section 6, Case Studies).

The pendulum's ``eta`` is the one its state count implies (the reproduction table, ``stochabs-nb table``:
609^2 = 370881 states need ``eta`` in (1/305, 1/304]; the printed 0.0033 would give 607^2); the DC motor's is the
printed one (1001^2 = 1002001 states).
"""

from __future__ import annotations

__all__ = ["PAPER_GRIDS"]

#: ``{case name: {"tau": ..., "eta": ..., "mu": ...}}`` of the paper's two abstractions
PAPER_GRIDS = {
    "pendulum": {"tau": 3.0, "eta": 0.003288, "mu": 0.5},
    "dc-motor": {"tau": 0.01, "eta": 0.01, "mu": 0.1},
}
