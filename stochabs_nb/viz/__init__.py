"""Visualisation: matplotlib figures (:mod:`.plotting`) and the ipywidgets dashboard (:mod:`.dashboard`)."""

__all__: list = []  # the API lives in the submodules (importing the package loads none of them)
