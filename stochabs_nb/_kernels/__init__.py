"""Private Numba kernels, by primitive: the abstraction (:mod:`.abstraction`), the fixpoint games (:mod:`.games`)
and the SDE closed loop (:mod:`.sde`).  Only the layers above call them, through documented public functions."""
