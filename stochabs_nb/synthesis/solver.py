"""``synthesize``: a controller for ``S_q(Sigma)`` enforcing an LTL specification.

Parse (Spot), label the states, translate to a deterministic parity automaton, check the memory,
solve the product game (:mod:`stochabs_nb.synthesis.games`) and wrap the result in a
:class:`~stochabs_nb.synthesis.controller.Controller`.
"""

from __future__ import annotations

import re
import sys
import time
from typing import Any, Callable, Mapping, Optional

import numpy as np

from stochabs_nb.sets.boxes import Box
from stochabs_nb.sets.grid import Grid
from stochabs_nb.synthesis import games as _games
from stochabs_nb.synthesis.controller import Controller
from stochabs_nb.synthesis.games import _Game, normalize_semantics
from stochabs_nb.synthesis.spec import SpecError, _import_spot, label_letters, parse, translate

__all__ = ["synthesize", "warm_up"]


def _progress_fn(progress) -> Callable[[str], None]:
    if progress is None or progress is False:
        return lambda stage: None
    if callable(progress):
        return progress
    if progress is True:
        t0 = time.perf_counter()
        return lambda stage: print(f"[synthesize {time.perf_counter() - t0:7.3f}s] {stage}", file=sys.stderr)
    raise ValueError("progress must be None, True or a callable taking a stage name.")


def synthesize(
    model, spec: str, labels: Mapping[str, Any], *, semantics: Optional[str] = None, system=None, progress=None
) -> Controller:
    """Synthesise a controller for ``S_q(Sigma)`` enforcing an LTL specification.

    Parameters
    ----------
    model : SymbolicModel
        The symbolic model (``.grid``, ``.inputs``, ``.successors`` with ``-1`` = out-of-domain
        sink; for the game semantics ``.post_indptr``/``.post_indices``).
    spec : str
        LTL formula in Spot's syntax over the label names (e.g. ``"F G W & G Z"``; names that
        Spot reads as operators, such as ``W``, are quoted automatically when that makes the
        formula parse with exactly the label names).
    labels : mapping
        ``{proposition: Box or BoxUnion}``; each region is mapped to the grid states inside it.
    semantics : {"deterministic", "game"}, optional
        Default: ``"deterministic"`` for ``successors_mode == "nearest"``, ``"game"`` for
        ``"all"`` (every related successor is adversarial).
    system : LinearSystem or NonlinearSystem, optional
        When given, the model's ``system_fingerprint`` must match ``system.fingerprint()``.
    progress : None, True or callable
        ``True`` prints stages to stderr; a callable receives stage names.

    Returns
    -------
    Controller
        An empty winning region is a valid result; :meth:`Controller.explain` says why.

    Raises
    ------
    SpecError (a ValueError)
        Unparsable formula (Spot's message is shown), a proposition without a label or a label
        without a proposition, a label outside D or thinner than one cell, a model built for
        another system, a semantics the model cannot support.
    """
    t0 = time.perf_counter()
    say = _progress_fn(progress)
    if system is not None:
        fp = system.fingerprint()
        mfp = getattr(model, "system_fingerprint", None)
        if mfp != fp:
            raise SpecError(
                f"The model was built for another system (model fingerprint {mfp}, "
                f"{getattr(system, 'name', 'system')} has {fp}); rebuild it with abstract(system, ...)."
            )
    if labels is None:
        labels = {}
    if not isinstance(labels, Mapping):
        raise SpecError("labels must be a mapping {proposition: region}.")
    for k in labels:
        if not isinstance(k, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", k):
            raise SpecError(f"Label name {k!r} must be an identifier (letters, digits, underscore).")
    sem = normalize_semantics(semantics, model)
    say("parse")
    spot, _ = _import_spot()
    f = parse(spec, labels.keys())
    f_aps = {a.ap_name() for a in spot.atomic_prop_collect(f)}
    missing = sorted(f_aps - set(labels))
    extra = sorted(set(labels) - f_aps)
    if missing:
        raise SpecError(f"Proposition(s) {missing} of {spec!r} have no label; give a region for each in labels.")
    if extra:
        raise SpecError(
            f"Label(s) {extra} do not appear in {spec!r} (as Spot parsed it: {str(f)!r}); "
            "remove them or use them in the formula."
        )
    aps = tuple(k for k in labels if k in f_aps)
    say("labels")
    letter = label_letters(model, aps, labels)
    say("translate")
    t1 = time.perf_counter()
    aut = translate(str(f), aps)
    t2 = time.perf_counter()
    _games.check_memory(model, aut.n_aut, sem)
    say("prepare")
    game = _Game(model, letter, aut, sem)
    t3 = time.perf_counter()
    say("solve")
    win, doomed = game.solve()
    t4 = time.perf_counter()
    A, N = aut.n_aut, game.N
    winning = win.reshape(A, N) != 0
    cause = np.full((A, N), -1, np.int8)
    cons = game.alive_consistent.reshape(A, N) != 0
    cause[cons] = 2
    cause[cons & (doomed.reshape(A, N) != 0)] = 1
    cause[winning] = 0
    strategy = game.strat.reshape(A, N)
    for a in (letter, strategy, winning, cause):
        a.setflags(write=False)
    info = {
        "acceptance": aut.acceptance,
        "automaton_kind": aut.kind,
        "n_spot_states": aut.n_spot_states,
        "translate_s": t2 - t1,
        "prepare_s": t3 - t2,
        "solve_s": t4 - t3,
        "time_s": time.perf_counter() - t0,
        "n_attractors": game.n_attractors,
        "formula": aut.formula,
    }
    say("done")
    return Controller(
        model=model,
        spec=spec,
        aps=aps,
        labels=dict(labels),
        semantics=sem,
        letter_of_state=letter,
        aut_delta=aut.delta,
        aut_init=aut.init,
        priority=aut.priority,
        strategy=strategy,
        winning=winning,
        losing_cause=cause,
        info=info,
    )


_WARM = {}


class _ToyModel:
    """Three-state stand-in used to load the compiled kernels once per process."""

    def __init__(self, mode):
        self.grid = Grid(Box([0.0], [2.0]), 1.0)
        self.successors = np.array([[1, 0], [2, 0], [2, -1]], np.int32)
        self.inputs = np.array([[0.0], [1.0]])
        self.n_states, self.n_inputs, self.system_fingerprint = 3, 2, ""
        self.successors_mode = mode
        self.post_indptr = np.array([0, 1, 2, 4, 5, 6, 8], np.int64) if mode == "all" else None
        self.post_indices = np.array([1, 0, 2, 1, 0, 2, -1, 2], np.int32) if mode == "all" else None

    def region(self, r, inflate=0.0):
        return self.grid.mask(r, inflate)


def warm_up(semantics=("deterministic", "game")) -> float:
    """Load (or compile, on first use) the synthesis kernels; returns the seconds it took.

    :func:`stochabs_nb.studies.report.case_report` calls it so that the reported synthesis time is
    that of the synthesis, not of loading Numba's cache.

    Parameters
    ----------
    semantics : iterable of {"deterministic", "game"}
        The semantics whose kernels to load.

    Returns
    -------
    float
        Seconds it took (0 when already loaded in this process).
    """
    t = time.perf_counter()
    for sem in semantics:
        if sem not in _WARM:
            m = _ToyModel("nearest" if sem == "deterministic" else "all")
            synthesize(m, 'F "a" & G F "b"', {"a": Box([1.5], [2.5]), "b": Box([-0.5], [0.5])}, semantics=sem)
            _WARM[sem] = True
    return time.perf_counter() - t
