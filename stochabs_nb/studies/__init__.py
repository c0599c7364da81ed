"""Case studies: the paper's two cases (:mod:`.cases`), the reproduction table (:mod:`.reproduction`) and the
command line (:mod:`.cli`).  The only layer that knows a case by name."""

__all__: list = []  # the API lives in the submodules (importing the package loads none of them)
