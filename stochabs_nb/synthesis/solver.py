"""``synthesize``: a controller for ``S_q(Sigma)`` enforcing an LTL specification.

Parse (Spot), label the states, translate to a deterministic parity automaton, check the memory,
solve the product game (:mod:`stochabs_nb.synthesis.games`) and wrap the result in a
:class:`~stochabs_nb.synthesis.controller.Controller`.
"""

from __future__ import annotations

import re
import sys
import time
from dataclasses import replace
from typing import Any, Callable, Mapping, Optional

import numpy as np

from stochabs_nb._kernels import games as _K
from stochabs_nb.abstraction.boxes import SuccessorBoxes
from stochabs_nb.core import memory as _mem
from stochabs_nb.core.coerce import InputError, integer
from stochabs_nb.sets.boxes import Box
from stochabs_nb.sets.grid import Grid
from stochabs_nb.synthesis import games as _games
from stochabs_nb.synthesis.controller import Controller
from stochabs_nb.synthesis.games import _BoxGame, _Game, normalize_semantics
from stochabs_nb.synthesis.labels import label_letters, occurring_letters
from stochabs_nb.synthesis.spec import (
    _MAX_APS,
    SpecError,
    _import_spot,
    _short,
    parse,
    translate,
)

__all__ = ["synthesize", "warm_up"]


def _progress_fn(progress) -> Callable[[str], None]:
    if progress is None or progress is False:
        return lambda stage: None
    if callable(progress):
        return progress
    if progress is True:
        t0 = time.perf_counter()
        return lambda stage: print(f"[synthesize {time.perf_counter() - t0:7.3f}s] {stage}", file=sys.stderr)
    raise InputError(f"progress must be None, True, False or a callable taking a stage name, got {_short(progress)}.")


def _int_array(name: str, a, *, ndim=None) -> np.ndarray:
    """An integer array of the model, as it is (no copy when int32/int64); a SpecError naming it otherwise."""
    try:
        a = np.asarray(a)
    except (ValueError, TypeError) as exc:
        raise SpecError(f"{name} is not an array ({exc}); the model is damaged: rebuild it.") from None
    if a.dtype.kind not in "iu":
        raise SpecError(f"{name} has dtype {a.dtype}, expected integers; the model is damaged: rebuild it.")
    if ndim is not None and a.ndim != ndim:
        raise SpecError(f"{name} has shape {a.shape}, expected {ndim} dimension(s); the model is damaged: rebuild it.")
    return a


def _check_model(model, sem: str):
    """Cheap consistency checks of what the kernels will index (lengths, CSR bounds, index ranges).

    ``SymbolicModel.load`` validates files; this guards in-memory models (hand-made or modified) so
    that no model can make a kernel read out of bounds.  Returns ``(succ, post)`` to hand to the game.
    """
    if model is None or getattr(model, "grid", None) is None:
        raise SpecError(
            f"model must be a SymbolicModel (abstract(system, tau, eta, mu) or SymbolicModel.load), got "
            f"{_short(model)}."
        )
    try:
        N = integer("model.n_states", getattr(model, "n_states", None), low=0)
        M = integer("model.n_inputs", getattr(model, "n_inputs", None), low=0)
        gN = integer("model.grid.n_states", getattr(model.grid, "n_states", None), low=0)
    except ValueError as exc:
        raise SpecError(f"{exc} The model is not a usable SymbolicModel.") from None
    if N == 0 or M == 0:
        raise SpecError(
            f"The model is empty ({N} states x {M} inputs); synthesis needs at least one state and one input: "
            "rebuild it with a domain that holds grid points and a non-empty input set."
        )
    if gN != N:
        raise SpecError(f"model.n_states = {N} but its grid has {gN} states; the model is inconsistent: rebuild it.")
    P = N * M
    succ = _int_array("model.successors", getattr(model, "successors", None))
    if succ.size != P:
        raise SpecError(
            f"model.successors has {succ.size} entries (shape {succ.shape}), expected n_states x n_inputs = "
            f"{N} x {M}; the model is inconsistent: rebuild it."
        )
    if succ.size and (int(succ.min()) < -1 or int(succ.max()) >= N):
        raise SpecError(
            f"model.successors holds values in [{int(succ.min())}, {int(succ.max())}], outside [-1, {N - 1}] "
            "(-1 = out of the domain); the model is damaged: rebuild it."
        )
    post = None
    if sem == "game" and getattr(model, "boxes", None) is not None:
        return succ, None  # the boxes are checked where the game reads them (games._box_arrays)
    if sem == "game":
        indptr = _int_array("model.post_indptr", model.post_indptr, ndim=1)
        indices = _int_array("model.post_indices", model.post_indices, ndim=1)
        if indptr.size != P + 1:
            raise SpecError(
                f"model.post_indptr has {indptr.size} entries, expected n_states x n_inputs + 1 = {P + 1}; "
                "the model is inconsistent: rebuild it."
            )
        indptr = np.ascontiguousarray(indptr, dtype=np.int64)
        indices = _games._int_kernel_array(indices)
        first, last, decreases = _K.check_indptr(indptr)
        if int(first) != 0 or int(last) > indices.size or decreases:
            raise SpecError(
                "model.post_indptr must rise from 0 to at most len(post_indices) "
                f"({indices.size}); got {int(first)} .. {int(last)}"
                f"{' and a decrease' if decreases else ''}; the model is damaged: rebuild it."
            )
        lo, hi = _K.index_range(indices, int(last))
        if last > 0 and (lo < -1 or hi >= N):
            raise SpecError(
                f"model.post_indices holds values in [{int(lo)}, {int(hi)}], outside [-1, {N - 1}]; "
                "the model is damaged: rebuild it."
            )
        post = (indptr, indices)
    return succ, post


def _game_outcome(game, win, doomed, n_aut: int, n_states: int):
    """The solved game as the controller's tables: winning set, losing cause and strategy (read-only).

    Parameters
    ----------
    game : _Game or _BoxGame or the distributed game
        The solved game (``alive_consistent``, ``strat``).
    win, doomed : arrays
        :meth:`solve`'s winning and doomed product vertices.
    n_aut, n_states : int
        Automaton states and abstract states.

    Returns
    -------
    winning : (n_aut, n_states) bool array
    cause : (n_aut, n_states) int8 array
        0 winning, 1 doomed, 2 consistent but losing, -1 inconsistent.
    strategy : (n_aut, n_states) int array
    """
    A, N = int(n_aut), int(n_states)
    winning = win.reshape(A, N) != 0
    cause = np.full((A, N), -1, np.int8)
    cons = game.alive_consistent.reshape(A, N) != 0
    cause[cons] = 2
    cause[cons & (doomed.reshape(A, N) != 0)] = 1
    cause[winning] = 0
    strategy = game.strat.reshape(A, N)
    for a in (strategy, winning, cause):
        a.setflags(write=False)
    return winning, cause, strategy


def _check_labels_spec(labels, spec) -> Mapping:
    """The labels (``{}`` for None) after the checks of :func:`synthesize` and ``synthesize_distributed``: a mapping
    whose keys are identifiers, and ``spec`` a non-empty string (SpecError otherwise)."""
    if labels is None:
        labels = {}
    if not isinstance(labels, Mapping):
        raise SpecError(f"labels must be a mapping {{proposition: region}}, got {_short(labels)}.")
    for k in labels:
        if not isinstance(k, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", k):
            raise SpecError(f"Label name {_short(k)} must be an identifier (letters, digits, underscore).")
    if not isinstance(spec, str) or not spec.strip():
        raise SpecError(f"spec must be a non-empty LTL formula (a string in Spot's syntax), got {_short(spec)}.")
    return labels


def _formula_aps(spec: str, labels: Mapping):
    """``(f, aps)``: the formula as Spot parsed it and its propositions in the order of ``labels``; SpecError when a
    proposition has no label, a label is not in the formula, or there are more than ``_MAX_APS`` of them."""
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
    if len(aps) > _MAX_APS:
        raise SpecError(
            f"{len(aps)} propositions: the controller's automaton table has a column per letter (2**{len(aps)}); "
            f"at most {_MAX_APS} propositions are supported; merge labels that always occur together."
        )
    return f, aps


def _solve_info(aut, occ, times, game, **more) -> dict:
    """The ``info`` of a :class:`Controller`: the automaton's facts, the letters that occur, the phases' seconds
    (``times`` = start, parsed, translated, prepared, solved; ``time_s`` runs to now), the attractor count, then
    ``more`` (before ``formula``)."""
    t0, t1, t2, t3, t4 = times
    return {
        "acceptance": aut.acceptance,
        "automaton_kind": aut.kind,
        "n_spot_states": aut.n_spot_states,
        "n_letters": int(occ.size),
        "translate_s": t2 - t1,
        "prepare_s": t3 - t2,
        "solve_s": t4 - t3,
        "time_s": time.perf_counter() - t0,
        "n_attractors": game.n_attractors,
        **more,
        "formula": aut.formula,
    }


def _controller(model, spec, aps, labels, sem, letter, aut, strategy, winning, cause, info) -> Controller:
    """The :class:`Controller` of a solved game (the automaton's table, initial state and priorities from ``aut``)."""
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


def synthesize(
    model,
    spec: str,
    labels: Mapping[str, Any],
    *,
    semantics: Optional[str] = None,
    system=None,
    progress=None,
    memory_budget=None,
    executor=None,
) -> Controller:
    """Synthesise a controller for ``S_q(Sigma)`` enforcing an LTL specification.

    Only the letters that occur on the grid are handled (the distinct label combinations of the
    states, :func:`~stochabs_nb.synthesis.spec.occurring_letters`): the product game reads an
    automaton table over those letters, so many propositions cost what one does.  The controller
    keeps the full table over all ``2**len(aps)`` letters (:attr:`Controller.aut_delta`).

    Parameters
    ----------
    model : SymbolicModel
        The symbolic model (``.grid``, ``.inputs``, ``.successors`` with ``-1`` = out-of-domain
        sink; for the game semantics ``.boxes``, the implicit successor boxes, or the explicit
        ``.post_indptr``/``.post_indices``: the boxes are used when the model has them, without
        enumerating their rows, with the same winning sets and strategies).  Its array lengths and
        index ranges are checked before any kernel runs.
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
    memory_budget : int, optional
        Bytes the synthesis may use (capped at the available memory; default 90 % of it).
    executor : dask.distributed.Client, optional
        Solve on a Dask cluster (:func:`~stochabs_nb.synthesis.distributed.synthesize_distributed`): the fixpoints
        iterate over blocks of a Zarr-backed model (:class:`~stochabs_nb.abstraction.chunked_model.ChunkedModel`) on the
        workers; the same winning set and strategy as in process.  ``None`` (default): in process.

    Returns
    -------
    Controller
        An empty winning region is a valid result; :meth:`Controller.explain` says why.

    Raises
    ------
    SpecError
        An empty or unparsable formula (Spot's message is shown), ``labels`` that are not a mapping of
        identifiers, a proposition without a label or a label without a proposition, more than 16 propositions,
        a label outside D, thinner than one cell or holding no grid point, a ``system`` without
        ``fingerprint()`` or one the model was not built for, an unknown semantics or one the model cannot
        support, an empty or inconsistent model (array lengths, index ranges, CSR bounds).
    InputError
        A ``memory_budget`` that is not a positive number of bytes, a ``progress`` that is not None, a boolean
        or a callable.
    MemoryBudgetError
        The automaton's table or the product game does not fit the memory budget (refused before allocating).
    ImportError
        Spot is not installed.

    References
    ----------
    Not from the paper: the algorithm.  Spot translates the formula into a deterministic parity automaton
    (https://spot.lre.epita.fr) and Zielonka's recursive algorithm (W. Zielonka, "Infinite games on finitely
    coloured graphs with applications to automata on infinite trees", TCS 200, 1998) solves the product game with
    ``S_q(Sigma)`` of Equation (5.1) (``T2``), in the deterministic semantics on the nearest-successor table, in the
    game semantics against every related successor; the paper's case studies use Pessoa's fixpoint algorithms
    ("standard algorithms from game theory").  What the controller gives the concrete system rests on the paper: the
    paper's Proposition 5.5 (quoted from Tabuada's book, it has no label) uses ``S_cont || S_q(Sigma)`` as a
    controller of ``S_tau(Sigma)`` when the two are epsilon-approximately bisimilar (Theorem 5.1 (``main_theorem``)
    or Theorem 5.3 (``main_theorem2``)), and Theorem 5.10 (``lemma6``), Theorem 5.8 (``lemma5``) and Theorem 5.12
    (``lemma2``) bound the probability that the refined closed loop satisfies the inflated formula
    (:mod:`stochabs_nb.guarantees`; errata E7 (docs/errata.md) for Theorem 5.10 with q = 1).
    """
    if executor is not None:
        from stochabs_nb.synthesis.distributed import synthesize_distributed

        return synthesize_distributed(
            model, spec, labels, client=executor, semantics=semantics, system=system, memory_budget=memory_budget
        )
    t0 = time.perf_counter()
    say = _progress_fn(progress)
    if system is not None:
        fp_fn = getattr(system, "fingerprint", None)
        if not callable(fp_fn):
            raise SpecError(
                f"system must be a LinearSystem or NonlinearSystem (with fingerprint()), got {_short(system)}."
            )
        fp = fp_fn()
        mfp = getattr(model, "system_fingerprint", None)
        if mfp != fp:
            raise SpecError(
                f"The model was built for another system (model fingerprint {mfp}, "
                f"{getattr(system, 'name', 'system')} has {fp}); rebuild it with abstract(system, ...)."
            )
    labels = _check_labels_spec(labels, spec)
    if model is None or getattr(model, "grid", None) is None:
        _check_model(model, "deterministic")  # the message
    sem = normalize_semantics(semantics, model)
    succ, post = _check_model(model, sem)
    if memory_budget is not None:
        memory_budget = _mem.budget(memory_budget)
    say("parse")
    f, aps = _formula_aps(spec, labels)
    say("labels")
    letter = label_letters(model, aps, labels)
    occ, letter_idx = occurring_letters(letter, len(aps))
    say("translate")
    t1 = time.perf_counter()
    aut = translate(str(f), aps, memory_budget=memory_budget)
    t2 = time.perf_counter()
    _games.check_memory(model, aut.n_aut, sem, n_letters=aut.delta.shape[1] + occ.size, memory_budget=memory_budget)
    say("prepare")
    # the game reads the table over the occurring letters only (column i = letter occ[i])
    game_aut = replace(aut, delta=np.ascontiguousarray(aut.delta[:, occ]), letters=occ)
    if sem == "game" and post is None:
        game = _BoxGame(model, letter_idx, game_aut, model.boxes, succ=succ)
    else:
        game = _Game(model, letter_idx, game_aut, sem, succ=succ, post=post)
    t3 = time.perf_counter()
    say("solve")
    win, doomed = game.solve()
    t4 = time.perf_counter()
    A, N = aut.n_aut, game.N
    winning, cause, strategy = _game_outcome(game, win, doomed, A, N)
    letter.setflags(write=False)
    info = _solve_info(aut, occ, (t0, t1, t2, t3, t4), game)
    say("done")
    return _controller(model, spec, aps, labels, sem, letter, aut, strategy, winning, cause, info)


_WARM = {}


class _ToyModel:
    """Three-state stand-in used to load the compiled kernels once per process (``boxes=True``: the ``"all"``
    relation as successor boxes, the same rows as the CSR)."""

    def __init__(self, mode, boxes=False):
        self.grid = Grid(Box([0.0], [2.0]), 1.0)
        self.successors = np.array([[1, 0], [2, 0], [2, -1]], np.int32)
        self.inputs = np.array([[0.0], [1.0]])
        self.n_states, self.n_inputs, self.system_fingerprint = 3, 2, ""
        self.successors_mode = mode
        csr = mode == "all" and not boxes
        self.post_indptr = np.array([0, 1, 2, 4, 5, 6, 8], np.int64) if csr else None
        self.post_indices = np.array([1, 0, 2, 1, 0, 2, -1, 2], np.int32) if csr else None
        self.boxes = None
        if mode == "all" and boxes:
            self.boxes = SuccessorBoxes(
                self.grid,
                self.successors,
                np.array([[0, 0], [1, 0], [0, 0]], np.uint8),
                np.array([[[0], [0]], [[-1], [0]]], np.int16),
                np.array([5], np.int64),
                np.array([[2]], np.int64),
                np.array([[3]], np.int64),
            )

    def region(self, r, inflate=0.0):
        return self.grid.mask(r, inflate)


def warm_up(semantics=("deterministic", "game")) -> float:
    """Load (or compile, on first use) the synthesis kernels; returns the seconds it took.

    :func:`stochabs_nb.studies.report.case_report` calls it so that the reported synthesis time is
    that of the synthesis, not of loading Numba's cache.

    Parameters
    ----------
    semantics : {"deterministic", "game"} or iterable of them
        The semantics whose kernels to load.

    Returns
    -------
    float
        Seconds it took (0 when already loaded in this process).

    Raises
    ------
    SpecError
        ``semantics`` is not ``"deterministic"``, ``"game"`` or an iterable of them.

    References
    ----------
    Not from the paper: a toolkit design choice (Numba's on-disk cache of the compiled kernels, loaded by a
    synthesis on a three-state model, so that timings measure the synthesis).
    """
    t = time.perf_counter()
    if isinstance(semantics, str):
        semantics = (semantics,)
    try:
        semantics = tuple(semantics)
    except TypeError:
        raise SpecError(
            f"semantics must be 'deterministic', 'game' or a sequence of them, got {_short(semantics)}."
        ) from None
    for sem in semantics:
        sem = normalize_semantics(sem, _ToyModel("all"))
        if sem not in _WARM:
            toys = [_ToyModel("nearest")] if sem == "deterministic" else [_ToyModel("all"), _ToyModel("all", True)]
            for m in toys:  # the game semantics: on an explicit relation and on successor boxes
                synthesize(m, 'F "a" & G F "b"', {"a": Box([1.5], [2.5]), "b": Box([-0.5], [0.5])}, semantics=sem)
            _WARM[sem] = True
    return time.perf_counter() - t
