"""The box arrays of a game on successor boxes, in the order the box kernels take them (private).

``synthesis.games._box_arrays`` checks a :class:`~stochabs_nb.abstraction.boxes.SuccessorBoxes` and returns its
arrays as a dict; :data:`BOX_FIELDS` is the order of the kernels that take the whole set
(``_kernels.games_boxes.box_groups`` and ``box_check_strategy``: ``succ``, then these ten), and
:func:`box_args` gives them in that order, so that the game and the controller-file check pass them the same way.
"""

from __future__ import annotations

#: the arrays of ``_box_arrays``, in the order of the kernels' parameters after ``succ``
BOX_FIELDS = ("codes", "shapes", "side_pairs", "side_lo", "side_hi", "shape", "strides", "l2s", "s2l", "is_box")


def box_args(b: dict) -> tuple:
    """The arrays of ``b`` (a dict of ``_box_arrays``) in :data:`BOX_FIELDS` order, to unpack into a kernel call."""
    return tuple(b[k] for k in BOX_FIELDS)
