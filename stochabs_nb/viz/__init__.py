"""Visualisation: matplotlib figures (:mod:`.plotting`) and the ipywidgets dashboard (:mod:`.dashboard`)."""
