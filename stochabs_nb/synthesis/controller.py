"""The synthesised controller and its refinements to the concrete system.

:class:`Controller` holds the winning region and a memoryful strategy (a positional strategy on the
product: abstract state and automaton state -> input index), whose reachability parts decrease the
attractor rank.  Refinement (the paper's Proposition: ``S'_cont = S_cont || S_q`` used as a
controller for ``S_tau(Sigma)``): :func:`refine_abstract_run` (mode a, the paper's "unique input
signal": the controller runs ``S_q`` from the nearest grid point of ``x0``) and
:func:`refine_feedback_tables` (mode b, quantise the concrete state to the nearest grid point at
every sampling time; the one :class:`FeedbackTables` type, read by :func:`feedback_step` and by the
simulation kernels).
"""

from __future__ import annotations

import hashlib
import json
import zlib
from dataclasses import dataclass, field
from typing import Any, Mapping, NamedTuple

import numpy as np

from stochabs_nb._kernels import games as K
from stochabs_nb._kernels import games_boxes as _KB
from stochabs_nb.core import coerce as _coerce
from stochabs_nb.core.display import compact_repr, html_table
from stochabs_nb.io import as_path, load_npz, parse_json, save_npz
from stochabs_nb.sets.boxes import Box, BoxUnion, as_set

__all__ = [
    "Controller",
    "AbstractRunRefinement",
    "FeedbackTables",
    "refine_abstract_run",
    "refine_feedback_tables",
    "feedback_step",
]

feedback_step = K.feedback_step


def _labels_json(labels) -> str:
    out = {}
    for k, v in labels.items():
        r = as_set(v)
        out[k] = {"boxes": [b.to_list() for b in r.boxes], "union": isinstance(r, BoxUnion)}
    return json.dumps(out)


def _labels_from_json(s: str, path: str = "<labels>") -> dict:
    d = parse_json(s, path, "labels")
    if not isinstance(d, dict):
        raise ValueError(f"labels are a JSON {type(d).__name__}, not an object")
    out = {}
    for k, v in d.items():
        if not isinstance(v, dict) or not isinstance(v.get("boxes"), list) or not isinstance(v.get("union"), bool):
            raise ValueError(f"label {k!r} is not {{'boxes': [...], 'union': bool}}")
        if not v["boxes"] or (not v["union"] and len(v["boxes"]) != 1):
            raise ValueError(f"label {k!r} has {len(v['boxes'])} boxes")
        boxes = []
        for b in v["boxes"]:
            if not isinstance(b, list) or not all(isinstance(c, list) and len(c) == 2 for c in b):
                raise ValueError(f"label {k!r} holds a box that is not a list of [lo, hi] pairs")
            boxes.append(Box([a for a, _ in b], [c for _, c in b]))
        out[k] = BoxUnion(boxes) if v["union"] else boxes[0]
    return out


def _model_checksum(model) -> str:
    """CRC32 of the transitions (the identity of the model in layout-1 controller files)."""
    succ = np.ascontiguousarray(np.asarray(model.successors))
    c = zlib.crc32(succ.view(np.uint8).reshape(-1))
    if getattr(model, "successors_mode", "nearest") == "all" and getattr(model, "post_indices", None) is not None:
        c = zlib.crc32(np.ascontiguousarray(model.post_indices).view(np.uint8).reshape(-1), c)
    return f"{c:08x}"


def _model_sha256(model) -> str:
    """SHA-256 of the transitions (dtype, shape and bytes of ``successors`` and, for ``"all"``, of the successor boxes
    when the model has them, else of ``post_indptr``/``post_indices``)."""
    h = hashlib.sha256()
    parts = [np.asarray(model.successors)]
    bx = getattr(model, "boxes", None)
    if getattr(model, "successors_mode", "nearest") == "all" and bx is not None:
        h.update(b"boxes")
        parts += [bx.codes, bx.shapes, bx.outside_pairs, bx.outside_lo, bx.outside_hi]
    elif getattr(model, "successors_mode", "nearest") == "all" and getattr(model, "post_indices", None) is not None:
        parts.append(np.asarray(model.post_indptr))
        parts.append(np.asarray(model.post_indices))
    for a in parts:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.view(np.uint8).reshape(-1).tobytes())
    return h.hexdigest()


_KIND = "Controller"
_LAYOUT_VERSION = 2
#: winning pairs checked at a time by the strategy check
_CHUNK_PAIRS = 2**18
_ARRAYS = ("letter_of_state", "aut_delta", "priority", "strategy", "winning", "losing_cause")
_META = (
    "layout_version",
    "spec",
    "aps",
    "semantics",
    "aut_init",
    "system_fingerprint",
    "grid_fingerprint",
    "n_inputs",
    "model_checksum",
    "labels",
    "info",
)


def _legacy_layout1(d: dict, path: str):
    """``(arrays, meta)`` of a file written before :mod:`stochabs_nb.io` (JSON ``meta`` entry, CRC32 model checksum)."""
    if "meta" not in d or "labels" not in d:
        raise ValueError(f"{path!r} is not a stochabs_nb Controller file.")
    meta = parse_json(str(d["meta"]), path)
    if not isinstance(meta, dict) or meta.get("format_version") != 1:
        raise ValueError(
            f"{path}: unsupported controller format "
            f"{meta.get('format_version') if isinstance(meta, dict) else meta!r}; re-save it with this "
            "version."
        )
    meta = dict(meta, layout_version=1, labels=str(d["labels"]))
    arrays = {k: d[k] for k in _ARRAYS if k in d}
    return arrays, meta


def _checked_arrays(
    arrays: dict, path: str, *, n_states: int, n_inputs: int, n_letters: int, aut_init: int, fail=None
) -> dict:
    """The controller's arrays with the synthesis dtypes, after checking shapes and index ranges against the model.

    What the kernels read with them: :meth:`Controller.abstract_run` (``abstract_run_kernel``), the feedback
    refinement (:func:`refine_feedback_tables`, read by ``feedback_step`` and the simulation kernels of
    ``_kernels/sde.py``) and the queries index ``aut_delta[q, letter_of_state[s]]`` for ``q`` in ``aut_init`` and
    the values ``>= 0`` of ``aut_delta``, ``s < n_states``; ``strategy[q * n_states + s]``; and
    ``inputs[strategy[...]]`` for the values ``>= 0`` of ``strategy``.  So: ``letter_of_state`` (n_states,) in
    ``[0, n_letters)``, ``aut_delta`` (n_aut, n_letters) in ``[-1, n_aut)``, ``strategy``, ``winning`` and
    ``losing_cause`` (n_aut, n_states) with ``strategy`` in ``[-1, n_inputs)``, ``aut_init`` in ``[0, n_aut)``.
    """

    if fail is None:

        def fail(msg):
            raise ValueError(f"{path}: {msg}; the file is damaged or was not written for this model.")

    out = {}
    for k, dt in (
        ("letter_of_state", np.int32),
        ("aut_delta", np.int32),
        ("priority", np.int32),
        ("strategy", np.int32),
        ("losing_cause", np.int8),
    ):
        a = np.asarray(arrays[k])
        if a.dtype.kind not in "iu":
            fail(f"{k} has dtype {a.dtype}, expected integers")
        info = np.iinfo(dt)
        if a.size and (int(a.min()) < info.min or int(a.max()) > info.max):
            fail(f"{k} overflows {np.dtype(dt).name}")
        out[k] = np.ascontiguousarray(a, dtype=dt)
    w = np.asarray(arrays["winning"])
    if w.dtype != np.bool_:
        fail(f"winning has dtype {w.dtype}, expected bool")
    out["winning"] = np.ascontiguousarray(w)
    delta = out["aut_delta"]
    if delta.ndim != 2 or delta.shape[0] < 1 or delta.shape[1] != n_letters:
        fail(f"aut_delta has shape {delta.shape}, expected (n_aut, {n_letters})")
    n_aut = delta.shape[0]
    shapes = {
        "letter_of_state": (n_states,),
        "priority": (n_aut,),
        "strategy": (n_aut, n_states),
        "winning": (n_aut, n_states),
        "losing_cause": (n_aut, n_states),
    }
    for k, shp in shapes.items():
        if out[k].shape != shp:
            fail(f"{k} has shape {out[k].shape}, expected {shp}")
    ranges = {
        "letter_of_state": (0, n_letters - 1),
        "aut_delta": (-1, n_aut - 1),
        "strategy": (-1, n_inputs - 1),
        "losing_cause": (-1, 2),
        "priority": (0, np.iinfo(np.int32).max),
    }
    for k, (lo, hi) in ranges.items():
        a = out[k]
        if a.size and (int(a.min()) < lo or int(a.max()) > hi):
            fail(f"{k} holds values in [{int(a.min())}, {int(a.max())}], outside [{lo}, {hi}]")
    if not 0 <= aut_init < n_aut:
        fail(f"aut_init = {aut_init} is not an automaton state (0..{n_aut - 1})")
    return out


def _check_strategy(arrays: dict, model, semantics: str, fail) -> None:
    """The strategy is defined exactly on the winning pairs and keeps every run inside them.

    A tampered ``strategy`` with values in range, or a ``winning`` mask that does not match it, would not make a
    kernel read out of bounds but would make the controller wrong (an abstract run that leaves the winning region,
    a feedback input that violates the specification).  Checked: ``strategy >= 0`` exactly where ``winning``,
    ``losing_cause == 0`` exactly there too, and for every winning pair ``(q, s)`` with ``u = strategy[q, s]``,
    every successor ``s'`` of ``(s, u)`` (the nearest one in the deterministic semantics, every related one in
    the game semantics; never the sink) has ``q' = aut_delta[q, letter_of_state[s']] >= 0`` and ``(q', s')``
    winning.  Also ``successors`` as the abstract run reads it.
    """
    strat, win, delta, letter = arrays["strategy"], arrays["winning"], arrays["aut_delta"], arrays["letter_of_state"]
    if not np.array_equal(strat >= 0, win):
        fail("strategy is not defined (>= 0) exactly on the winning pairs")
    if not np.array_equal(arrays["losing_cause"] == 0, win):
        fail("losing_cause is not 0 exactly on the winning pairs")
    N, M = strat.shape[1], int(model.n_inputs)
    succ = np.asarray(model.successors).reshape(-1)
    if succ.shape != (N * M,) or succ.dtype.kind not in "iu" or (succ.size and int(succ.min()) < -1):
        fail("the model's successors do not fit its n_states x n_inputs")
    if succ.size and int(succ.max()) >= N:
        fail("the model's successors do not fit its n_states x n_inputs")
    boxes = getattr(model, "boxes", None) if semantics == "game" else None
    if boxes is not None:
        _check_strategy_boxes(arrays, model, boxes, fail)
        semantics = "deterministic"  # what is left to check: the nearest successors (below)
    if semantics == "game":
        indptr, indices = np.asarray(model.post_indptr), np.asarray(model.post_indices)
        if (
            indptr.shape != (N * M + 1,)
            or indices.ndim != 1
            or indptr.dtype.kind not in "iu"
            or indptr[0] != 0
            or np.any(np.diff(indptr) < 0)
            or int(indptr[-1]) != indices.size
            or (indices.size and (int(indices.min()) < -1 or int(indices.max()) >= N))
        ):
            fail("the model's post_indptr/post_indices do not fit its n_states x n_inputs")
    q_all, s_all = np.nonzero(win)
    for a in range(0, q_all.size, _CHUNK_PAIRS):  # in chunks: the temporaries stay small on large models
        q, s = q_all[a : a + _CHUNK_PAIRS], s_all[a : a + _CHUNK_PAIRS]
        p = s.astype(np.int64) * M + strat[q, s]
        if semantics == "game":
            lens = indptr[p + 1] - indptr[p]
            total = int(lens.sum())
            qq = np.repeat(q, lens)
            nxt = indices[np.repeat(indptr[p] - np.cumsum(lens) + lens, lens) + np.arange(total)]
            if np.any(nxt < 0):
                fail("the strategy picks an input that can leave the domain (a related successor is the sink)")
        elif boxes is not None:  # the rows are checked; the abstract run follows the nearest successor
            qq, nxt = q, succ[p]
            if np.any(nxt < 0):
                fail("the model's nearest successors leave the winning region under the strategy")
        else:
            qq, nxt = q, succ[p]
            if np.any(nxt < 0):
                fail("the strategy picks an input whose successor leaves the domain")
        q2 = delta[qq, letter[nxt]]
        if np.any(q2 < 0) or not np.all(win[np.maximum(q2, 0), nxt]):
            if boxes is not None:
                fail("the model's nearest successors leave the winning region under the strategy")
            fail("the strategy leads out of the winning region (it is not the strategy of this winning region)")
        if semantics == "game":  # the abstract run follows the nearest successor: one of the related ones
            nxt = succ[p]
            q2 = delta[q, letter[np.maximum(nxt, 0)]]
            if np.any(nxt < 0) or np.any(q2 < 0) or not np.all(win[np.maximum(q2, 0), nxt]):
                fail("the model's nearest successors leave the winning region under the strategy")


def _check_strategy_boxes(arrays: dict, model, boxes, fail) -> None:
    """The game-semantics part of :func:`_check_strategy` on the model's successor boxes (no explicit rows)."""
    from stochabs_nb.synthesis.games import _box_arrays

    strat, win = arrays["strategy"], arrays["winning"]
    N, M = strat.shape[1], int(model.n_inputs)
    try:
        b = _box_arrays(boxes, N, M)
    except ValueError as exc:
        fail(f"the model's successor boxes do not fit it ({exc})")
    succ = np.ascontiguousarray(np.asarray(boxes.successors)).reshape(-1)
    if succ.dtype not in (np.dtype(np.int32), np.dtype(np.int64)):
        succ = succ.astype(np.int64)
    code, v = _KB.box_check_strategy(
        np.ascontiguousarray(win).reshape(-1).view(np.uint8),
        np.ascontiguousarray(strat, dtype=np.int64).reshape(-1),
        succ,
        b["codes"],
        b["shapes"],
        b["side_pairs"],
        b["side_lo"],
        b["side_hi"],
        b["shape"],
        b["strides"],
        b["l2s"],
        b["s2l"],
        b["is_box"],
        np.ascontiguousarray(arrays["letter_of_state"], dtype=np.int64),
        np.ascontiguousarray(arrays["aut_delta"], dtype=np.int64),
    )
    if code == 1:
        fail("the strategy picks an input that can leave the domain (a related successor is the sink)")
    if code == 2:
        fail("the strategy leads out of the winning region (it is not the strategy of this winning region)")


@dataclass(frozen=True, eq=False)
class Controller:
    """A controller for ``S_q(Sigma)`` enforcing an LTL specification (result of :func:`synthesize`).

    Attributes
    ----------
    model : SymbolicModel
        The symbolic model it was synthesised on.
    spec : str
        The specification (as parsed by Spot).
    aps : tuple of str
        Propositions; bit ``j`` of a letter is ``aps[j]``.
    labels : dict
        ``{ap: region}``.
    semantics : str
        ``"deterministic"`` or ``"game"``.
    letter_of_state : (n_states,) int32
        Bit ``j`` set iff the abstract state lies in the region of ``aps[j]``.
    aut_delta : (n_aut, 2**len(aps)) int32
        Automaton transitions, ``-1`` = rejecting sink.
    aut_init : int
        Automaton state before the first observation.
    priority : (n_aut,) int32
        Min-even parity priorities of the automaton states.
    strategy : (n_aut, n_states) int32
        Input index for (automaton state after the update, abstract state); -1 outside the
        winning region.
    winning : (n_aut, n_states) bool
        Winning pairs (after the update).
    losing_cause : (n_aut, n_states) int8
        0 winning, 1 the sink is forced (leaving D or violating the safety part), 2 the
        acceptance condition cannot be enforced, -1 pair that cannot occur after an update.
    info : dict
        Timings (``time_s``, ``translate_s``, ``prepare_s``, ``solve_s``), ``acceptance``,
        ``automaton_kind``, ``n_spot_states``, ``n_attractors``.

    References
    ----------
    Not from the paper: the controller ``S_cont`` of a parity game on the product of Spot's automaton with
    ``S_q(Sigma)`` of Equation (5.1) (``T2``), solved by Zielonka's algorithm
    (:func:`~stochabs_nb.synthesis.synthesize`); the paper's case studies use Pessoa's fixpoint algorithms.  Its
    refinements to ``Sigma`` (:func:`refine_abstract_run`, :func:`refine_feedback_tables`) rest on the paper's
    Proposition 5.5 (quoted from Tabuada's book, it has no label): ``S'_cont = S_cont || S_q(Sigma)`` used as a
    controller of ``S_tau(Sigma)`` gives ``S'_cont || S_tau(Sigma)`` epsilon-close to the specification when
    ``S_tau(Sigma)`` and ``S_q(Sigma)`` are epsilon-approximately bisimilar (Definition 4.2 (``APSR``), Theorem 5.1
    (``main_theorem``) or Theorem 5.3 (``main_theorem2``)); the probability that the refined closed loop satisfies
    the inflated formula is that of Theorem 5.10 (``lemma6``), Theorem 5.8 (``lemma5``) or Theorem 5.12 (``lemma2``)
    (:mod:`stochabs_nb.guarantees`).
    """

    model: Any
    spec: str
    aps: tuple
    labels: Mapping
    semantics: str
    letter_of_state: np.ndarray
    aut_delta: np.ndarray
    aut_init: int
    priority: np.ndarray
    strategy: np.ndarray
    winning: np.ndarray
    losing_cause: np.ndarray
    info: Mapping = field(default_factory=dict)

    # -- basic queries -------------------------------------------------------------------
    @property
    def n_aut(self) -> int:
        """Number of automaton states."""
        return int(self.aut_delta.shape[0])

    @property
    def n_states(self) -> int:
        """Number of abstract states."""
        return int(self.letter_of_state.size)

    def initial_aut_states(self) -> np.ndarray:
        """``aut_delta[aut_init, letter_of_state]``: the automaton state of a run starting at each state.

        Returns
        -------
        (n_states,) int array
            ``-1`` where the automaton rejects at once.
        """
        return self.aut_delta[self.aut_init, self.letter_of_state]

    @property
    def initial_winning(self) -> np.ndarray:
        """Bool (n_states,): abstract states from which a run starting there is won."""
        q0 = self.initial_aut_states()
        ok = q0 >= 0
        out = np.zeros(self.n_states, bool)
        idx = np.nonzero(ok)[0]
        out[idx] = self.winning[q0[idx], idx]
        return out

    def next_aut(self, aut_state: int, state: int) -> int:
        """Automaton state after observing abstract ``state`` in ``aut_state`` (-1 = rejected).

        Parameters
        ----------
        aut_state, state : int
            Automaton state before the observation and the observed abstract state.

        Returns
        -------
        int
        """
        if aut_state < 0:
            return -1
        return int(self.aut_delta[int(aut_state), int(self.letter_of_state[int(state)])])

    def input_for(self, state: int, aut_state: int) -> int:
        """Input index of the strategy at (abstract ``state``, ``aut_state`` after the update); -1 if losing.

        Parameters
        ----------
        state, aut_state : int
            Abstract state and automaton state (after the update).

        Returns
        -------
        int
        """
        if aut_state < 0 or state < 0:
            return -1
        return int(self.strategy[int(aut_state), int(state)])

    def _start(self, x0):
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.size != self.model.grid.dim:
            raise ValueError(f"x0 has {x0.size} coordinates, the state space has {self.model.grid.dim}.")
        s0 = int(self.model.grid.nearest(x0)[0])
        if s0 < 0:
            return s0, -1
        return s0, int(self.aut_delta[self.aut_init, self.letter_of_state[s0]])

    def is_winning(self, x0) -> bool:
        """Whether the run from the nearest grid point of the concrete ``x0`` is winning.

        Parameters
        ----------
        x0 : (n,) array_like
            Concrete state.

        Returns
        -------
        bool
        """
        s0, q0 = self._start(x0)
        return bool(s0 >= 0 and q0 >= 0 and self.winning[q0, s0])

    def abstract_run(self, x0, steps: int):
        """Closed-loop run of ``S_cont || S_q`` from the nearest grid point of ``x0`` (mode a).

        The controller picks ``u_k = strategy[q_k, x_k]`` and ``S_q`` moves to the nearest
        successor ``successors[x_k, u_k]`` (also in the game semantics, where that successor
        is one of the related ones); this is the paper's "unique input signal" (Figure 1).

        Parameters
        ----------
        x0 : (n,) array_like
            Concrete initial state.
        steps : int
            Number of steps (``>= 0``).

        Returns
        -------
        states : (steps+1,) int64
        input_indices : (steps,) int64
        aut_states : (steps+1,) int64

        Raises
        ------
        InputError
            ``steps`` is not a non-negative integer.
        ValueError
            If ``x0`` has the wrong number of coordinates, is outside ``[D]_eta`` or not in the winning region.
        """
        steps = _coerce.integer("steps", steps, low=0, hint="steps is a number of sampling steps (>= 0).")
        s0, q0 = self._start(x0)
        if s0 < 0:
            raise ValueError(f"x0 = {np.asarray(x0).tolist()} is outside the grid [D]_eta of the model.")
        if q0 < 0 or not self.winning[q0, s0]:
            raise ValueError(
                f"x0 = {np.asarray(x0).tolist()} (grid state {s0}) is not in the winning region of "
                f"{self.spec!r}. " + self.explain(max_examples=3)
            )
        succ = np.ascontiguousarray(np.asarray(self.model.successors).reshape(-1))
        st, us, qs, n = K.abstract_run_kernel(
            s0,
            q0,
            steps,
            succ,
            self.letter_of_state,
            self.aut_delta,
            self.strategy.reshape(-1),
            self.n_states,
            int(self.model.n_inputs),
        )
        if n < steps:  # pragma: no cover - cannot happen inside the winning region
            raise RuntimeError(f"The abstract run left the winning region after {n} steps.")
        return st, us, qs

    # -- explanation / summary -----------------------------------------------------------
    def explain(self, max_examples: int = 5) -> str:
        """A readable account of where the controller loses (which states, at which automaton state).

        Parameters
        ----------
        max_examples : int
            Example states listed per line.

        Returns
        -------
        str
        """
        iw = self.initial_winning
        n_win = int(iw.sum())
        lines = []
        if n_win == 0:
            lines.append(
                f"The winning region of {self.spec!r} is empty ({self.semantics} semantics): "
                "no abstract state has a winning strategy."
            )
        else:
            lines.append(f"{n_win} of {self.n_states} abstract states are winning for {self.spec!r}.")
        pts = self.model.grid
        q0 = self.initial_aut_states()
        rej = np.nonzero(q0 < 0)[0]
        if rej.size:
            ex = ", ".join("(" + ", ".join(f"{c:g}" for c in row) + ")" for row in pts.points(rej[:max_examples]))
            lines.append(
                f"  {rej.size} states violate the specification at once (the automaton rejects their "
                f"label in its initial state {self.aut_init}); e.g. at {ex}."
            )
        for q in range(self.n_aut):
            lc = self.losing_cause[q]
            n1, n2 = int((lc == 1).sum()), int((lc == 2).sum())
            nw = int((lc == 0).sum())
            if n1 + n2 == 0:
                continue
            msg = (
                f"  automaton state {q} (priority {int(self.priority[q])}): {nw} winning, "
                f"{n1} lose because the sink is forced (leaving D or violating the safety part), "
                f"{n2} lose because acceptance cannot be enforced"
            )
            bad = np.nonzero(lc > 0)[0][:max_examples]
            if bad.size:
                ex = ", ".join("(" + ", ".join(f"{c:g}" for c in row) + ")" for row in pts.points(bad))
                msg += f"; e.g. at {ex}"
            lines.append(msg + ".")
        lines.append(
            f"Automaton: {self.n_aut} states, {self.info.get('automaton_kind', '?')}, "
            f"acceptance {self.info.get('acceptance', '?')}; a run starts in "
            f"aut_delta[{self.aut_init}, letter(x0)]."
        )
        return "\n".join(lines)

    def summary(self, x0=None) -> dict:
        """Dict for printing: winning-region size, x0 winning?, timings, automaton size/acceptance.

        Parameters
        ----------
        x0 : (n,) array_like, optional
            Adds ``x0`` and ``x0_winning``.

        Returns
        -------
        dict
        """
        iw = self.initial_winning
        d = {
            "spec": self.spec,
            "aps": list(self.aps),
            "semantics": self.semantics,
            "n_states": self.n_states,
            "n_inputs": int(self.model.n_inputs),
            "winning_states": int(iw.sum()),
            "winning_fraction": float(iw.mean()) if iw.size else 0.0,
            "winning_pairs": int(self.winning.sum()),
            "n_aut": self.n_aut,
            "n_spot_states": int(self.info.get("n_spot_states", self.n_aut)),
            "acceptance": self.info.get("acceptance"),
            "automaton_kind": self.info.get("automaton_kind"),
            "time_s": self.info.get("time_s"),
            "translate_s": self.info.get("translate_s"),
            "prepare_s": self.info.get("prepare_s"),
            "solve_s": self.info.get("solve_s"),
            "n_attractors": self.info.get("n_attractors"),
        }
        if x0 is not None:
            d["x0"] = np.asarray(x0, float).tolist()
            d["x0_winning"] = self.is_winning(x0)
        if d["winning_states"] == 0:
            d["explanation"] = self.explain()
        return d

    # -- persistence ---------------------------------------------------------------------
    def save(self, path) -> str:
        """Save to ``.npz`` in the one format of :mod:`stochabs_nb.io` (atomic, SHA-256 checksummed).

        The model is not stored; :meth:`load` needs it and checks its fingerprints.

        Parameters
        ----------
        path : str or path-like
            Target file (``.npz`` is appended if missing).

        Returns
        -------
        str
            The path written.
        """
        meta = {
            "layout_version": _LAYOUT_VERSION,
            "spec": self.spec,
            "aps": list(self.aps),
            "semantics": self.semantics,
            "aut_init": int(self.aut_init),
            "system_fingerprint": str(getattr(self.model, "system_fingerprint", "")),
            "grid_fingerprint": self.model.grid.fingerprint(),
            "n_states": self.n_states,
            "n_inputs": int(self.model.n_inputs),
            "successors_mode": str(getattr(self.model, "successors_mode", "")),
            "model_checksum": _model_sha256(self.model),
            "labels": _labels_json(self.labels),
            "info": json.dumps(
                {k: (v if isinstance(v, (int, float, str, bool, type(None))) else str(v)) for k, v in self.info.items()}
            ),
        }
        arrays = {k: getattr(self, k) for k in _ARRAYS}
        return save_npz(path, arrays, meta, _KIND, compress=True)

    @classmethod
    def load(cls, path, model) -> "Controller":
        """Load a controller saved by :meth:`save` for ``model`` (fingerprints and arrays checked).

        Files of the earlier layout (CRC32, before :mod:`stochabs_nb.io`) are still read.

        Parameters
        ----------
        path : str or path-like
            The file.
        model : SymbolicModel
            The model the controller was synthesised on.

        Returns
        -------
        Controller

        Raises
        ------
        ValueError
            Naming the file: unreadable or damaged (see :func:`stochabs_nb.io.load_npz`), synthesised
            on another model, or arrays whose shapes, dtypes or values do not fit the model (no file
            can make a kernel index out of bounds), a ``letter_of_state`` that is not the letter of the
            saved labels, or a strategy that is not defined exactly on the winning pairs or leads out of
            them.

        Notes
        -----
        The file's SHA-256 is unkeyed (anyone can recompute it): it catches accidents, it is not a
        security boundary.  The content validation protects: every array the kernels index with is
        checked against the model (see ``_checked_arrays`` and ``_check_strategy``) on every load.
        """
        path = as_path(path)
        if model is None:
            raise ValueError(
                "Controller.load needs the SymbolicModel it was synthesised on (e.g. SymbolicModel.load(...))."
            )
        try:
            n_states, n_inputs = int(model.n_states), int(model.n_inputs)
            grid_fp = model.grid.fingerprint()
            model.successors  # noqa: B018 - presence check
        except (AttributeError, TypeError, ValueError) as exc:
            raise ValueError(
                f"model must be the SymbolicModel {path!r} was synthesised on (with grid, n_states, n_inputs and "
                f"successors), got {type(model).__name__} ({exc})."
            ) from None
        arrays, meta = load_npz(path, _KIND, required_arrays=_ARRAYS, required_meta=_META, legacy=_legacy_layout1)

        def fail(msg):
            raise ValueError(f"{path}: {msg}; the file is damaged or was not written for this model.")

        legacy = meta.get("layout_version") == 1
        if not legacy and meta.get("layout_version") != _LAYOUT_VERSION:
            fail(f"layout_version is {meta.get('layout_version')!r:.40}, not {_LAYOUT_VERSION}")
        for key in ("system_fingerprint", "grid_fingerprint", "model_checksum", "spec", "semantics"):
            if not isinstance(meta[key], str):
                fail(f"{key} is {meta[key]!r:.80}, not a string")
        n_in = meta["n_inputs"]
        if isinstance(n_in, bool) or not isinstance(n_in, int):
            fail(f"n_inputs is {n_in!r:.80}, not an integer")
        checks = [
            ("system fingerprint", meta["system_fingerprint"], str(getattr(model, "system_fingerprint", ""))),
            ("grid fingerprint", meta["grid_fingerprint"], grid_fp),
            ("number of inputs", n_in, n_inputs),
            ("transition checksum", meta["model_checksum"], _model_checksum(model) if legacy else _model_sha256(model)),
        ]
        if "n_states" in meta:
            checks.append(("number of states", meta["n_states"], n_states))
        if not legacy and "successors_mode" in meta:
            checks.append(("successor mode", meta["successors_mode"], str(getattr(model, "successors_mode", ""))))
        for what, a, b in checks:
            if type(a) is not type(b) or a != b:
                raise ValueError(
                    f"{path} was synthesised on another model ({what}: saved {a!r:.80}, given {b!r:.80}); "
                    "load it with the model it was built for."
                )
        semantics = meta["semantics"]
        if semantics not in ("deterministic", "game"):
            fail(f"semantics is {semantics!r:.80}, not 'deterministic' or 'game'")
        if (
            semantics == "game"
            and getattr(model, "boxes", None) is None
            and (getattr(model, "post_indptr", None) is None or getattr(model, "post_indices", None) is None)
        ):
            fail("it was synthesised in the game semantics, which needs a model with successors='all'")
        aps, aut_init = meta["aps"], meta["aut_init"]
        if not isinstance(aps, list) or not all(isinstance(a, str) for a in aps) or len(set(aps)) != len(aps):
            fail(f"aps is {aps!r:.80}, not a list of distinct proposition names")
        if len(aps) > 30:
            fail(f"it has {len(aps)} propositions; a controller table over 2**{len(aps)} letters is not plausible")
        if isinstance(aut_init, bool) or not isinstance(aut_init, int):
            fail(f"aut_init is {aut_init!r:.80}, not an integer")
        try:
            labels = _labels_from_json(meta["labels"], path) if isinstance(meta["labels"], str) else None
            info = parse_json(meta["info"], path, "info") if isinstance(meta["info"], str) else meta["info"]
        except (ValueError, TypeError, KeyError, AttributeError, RecursionError) as exc:
            raise ValueError(f"{path}: unreadable controller metadata ({exc}); the file is damaged.") from None
        if labels is None or set(labels) != set(aps):
            fail(f"its labels {sorted(labels) if labels else labels!r:.80} are not one region per proposition {aps}")
        if not isinstance(info, dict):
            fail(f"info is {type(info).__name__}, not a JSON object")
        arrays = _checked_arrays(
            arrays,
            path,
            n_states=n_states,
            n_inputs=n_inputs,
            n_letters=1 << len(aps),
            aut_init=aut_init,
            fail=fail,
        )
        from stochabs_nb.synthesis.spec import label_letters

        try:
            letters = label_letters(model, tuple(aps), labels)
        except ValueError as exc:
            fail(f"its labels do not fit the model ({exc})")
        if not np.array_equal(letters, arrays["letter_of_state"]):
            fail("letter_of_state is not the letter of the saved labels on the model's grid")
        try:
            _check_strategy(arrays, model, semantics, fail)
        except IndexError as exc:  # a duck-typed model whose own arrays are inconsistent
            fail(f"the model's arrays do not fit the controller ({exc})")
        for a in arrays.values():
            a.setflags(write=False)
        return cls(
            model=model,
            spec=meta["spec"],
            aps=tuple(aps),
            labels=labels,
            semantics=semantics,
            aut_init=aut_init,
            info=info,
            **arrays,
        )

    def _rows(self):
        iw = self.initial_winning
        mdl = self.model
        rel = "nearest successor"
        if self.semantics == "game":
            rel = "successor boxes" if getattr(mdl, "boxes", None) is not None else "explicit relation (CSR)"
        t = self.info.get("time_s")
        return [
            ("spec", self.spec),
            ("semantics", f"{self.semantics} ({rel})"),
            ("winning states", f"{int(iw.sum())} / {self.n_states} ({float(iw.mean()) if iw.size else 0.0:.1%})"),
            ("winning pairs", int(self.winning.sum())),
            ("automaton", f"{self.n_aut} states, {self.info.get('acceptance', '?')}"),
            ("inputs", int(mdl.n_inputs)),
            ("attractors", self.info.get("n_attractors")),
            ("synthesis time", "—" if t is None else f"{float(t):.3g} s"),
        ]

    def __repr__(self) -> str:
        iw = self.initial_winning
        return compact_repr(
            "Controller",
            [
                ("spec", repr(self.spec)),
                ("semantics", self.semantics),
                ("winning", f"{int(iw.sum())}/{self.n_states} states"),
                ("n_aut", self.n_aut),
            ],
        )

    def _repr_html_(self) -> str:
        note = None
        if not bool(self.initial_winning.any()):
            note = "Empty winning region: Controller.explain() says why."
        return html_table("Controller", self._rows(), note)


# ------------------------------------------------------------------------------------------
# refinement (Proposition: S'_cont = S_cont || S_q)
# ------------------------------------------------------------------------------------------
class AbstractRunRefinement(NamedTuple):
    """Mode (a): the input signal of the abstract closed-loop run, to apply to ``S_tau(Sigma)``.

    ``inputs[k]`` is held on ``[k tau, (k+1) tau)``.

    Attributes
    ----------
    x0 : (n,) array
        The concrete initial state.
    states : (steps+1,) int64
        Abstract states of the run.
    points : (steps+1, n) array
        Their grid points ``X(k)``.
    input_indices : (steps,) int64
        Input index per step.
    inputs : (steps, m) array
        The input signal.
    aut_states : (steps+1,) int64
        Automaton states of the run.
    tau : float
        Sampling time (``nan`` if the model has none).

    References
    ----------
    The input signal of a state run ``X_{x_q0 u}`` of ``S_q(Sigma)`` (Section 5 (``existence``)) under the
    controller, applied open loop to ``S_tau(Sigma)``: the paper's "unique input signal" of Figure 1 (``fig1``), the
    refinement of the paper's Proposition 5.5 (quoted from Tabuada's book, it has no label): ``S'_cont = S_cont ||
    S_q(Sigma)`` used as a controller of ``S_tau(Sigma)`` gives ``S'_cont || S_tau(Sigma)`` epsilon-close to the
    specification when ``S_tau(Sigma)`` and ``S_q(Sigma)`` are epsilon-approximately bisimilar (Definition 4.2
    (``APSR``), Theorem 5.1 (``main_theorem``) or Theorem 5.3 (``main_theorem2``)).
    """

    x0: np.ndarray
    states: np.ndarray
    points: np.ndarray
    input_indices: np.ndarray
    inputs: np.ndarray
    aut_states: np.ndarray
    tau: float


#: the one feedback-table type (defined with the kernels that read it)
FeedbackTables = K.FeedbackTables


def refine_abstract_run(controller: Controller, x0, steps: int) -> AbstractRunRefinement:
    """Refinement mode (a): the controller runs ``S_q`` from the nearest grid point of ``x0``.

    The paper's Proposition (``S'_cont = S_cont || S_q``): the abstract closed loop produces a
    unique input signal, applied open-loop to the concrete system (the paper's Figure 1).

    Parameters
    ----------
    controller : Controller
    x0 : (n,) array_like
        Concrete initial state (in the winning region).
    steps : int
        Number of sampling steps.

    Returns
    -------
    AbstractRunRefinement
        The run's abstract states, grid points, automaton states and its input signal.

    Raises
    ------
    InputError
        ``controller`` has no ``abstract_run`` and ``model``, or ``steps`` is not a non-negative integer.
    ValueError
        ``x0`` has the wrong number of coordinates, lies outside ``[D]_eta``, or its nearest grid point is not in
        the winning region (the message says why, :meth:`Controller.explain`).

    References
    ----------
    Mode (a) of the refinement in the paper's Proposition 5.5 (quoted from Tabuada's book, it has no label):
    ``S'_cont = S_cont || S_q(Sigma)`` used as a controller of ``S_tau(Sigma)`` gives ``S'_cont || S_tau(Sigma)``
    epsilon-close to the specification when ``S_tau(Sigma)`` and ``S_q(Sigma)`` are epsilon-approximately bisimilar
    (Definition 4.2 (``APSR``), Theorem 5.1 (``main_theorem``) or Theorem 5.3 (``main_theorem2``)): the abstract
    closed loop ``S_cont || S_q(Sigma)`` run from the nearest grid point of ``x0`` gives one input signal (the
    paper's Figure 1 (``fig1``)), held constant over each sampling interval of ``S_tau(Sigma)`` (Section 5
    (``existence``)).  The guarantee on ``Sigma`` is that of Theorem 5.10 (``lemma6``) or Theorem 5.12 (``lemma2``),
    for runs of ``S_q(Sigma)`` related to those of ``S_tau(Sigma)``.
    """
    if not callable(getattr(controller, "abstract_run", None)) or getattr(controller, "model", None) is None:
        raise _coerce.InputError(
            f"controller must be a Controller from synthesize() (with abstract_run and model), got "
            f"{type(controller).__name__}."
        )
    st, us, qs = controller.abstract_run(x0, steps)
    model = controller.model
    inputs = np.asarray(model.inputs, float)
    if inputs.ndim == 1:
        inputs = inputs[:, None]
    return AbstractRunRefinement(
        x0=np.asarray(x0, float).reshape(-1),
        states=st,
        points=model.grid.points(st),
        input_indices=us,
        inputs=inputs[us],
        aut_states=qs,
        tau=float(getattr(model, "tau", np.nan)),
    )


def _c(a, dtype):
    """A fresh writable C-contiguous copy (the kernels' signatures reject read-only arrays)."""
    return np.array(a, dtype=dtype, order="C", copy=True)


def _feedback_checked(controller):
    """``(model, grid, inputs)`` of a controller whose arrays the feedback kernels may index (InputError if not)."""
    try:
        model = controller.model
        g = model.grid
        n_states = int(g.n_states)
        inputs = np.asarray(model.inputs, dtype=np.float64)
        arrays = {k: np.asarray(getattr(controller, k)) for k in ("strategy", "aut_delta", "letter_of_state")}
        aut_init = controller.aut_init
    except (AttributeError, TypeError, ValueError) as exc:
        raise _coerce.InputError(
            "controller must be a Controller (with model.grid, model.inputs, strategy, aut_delta, letter_of_state "
            f"and aut_init), got {type(controller).__name__} ({type(exc).__name__}: {exc})."
        ) from None
    inputs = inputs.reshape(len(inputs), -1) if inputs.ndim else inputs.reshape(1, 1)

    def bad(msg):
        raise _coerce.InputError(f"controller: {msg}; the feedback tables would index out of bounds.")

    for k, a in arrays.items():
        if a.dtype.kind not in "iu":
            bad(f"{k} has dtype {a.dtype}, not an integer dtype")
    delta, strat, letter = arrays["aut_delta"], arrays["strategy"], arrays["letter_of_state"]
    if delta.ndim != 2 or delta.shape[0] < 1 or delta.shape[1] < 1:
        bad(f"aut_delta has shape {delta.shape}, not (n_aut, n_letters)")
    n_aut, n_letters = delta.shape
    if strat.size != n_aut * n_states:
        bad(f"strategy has {strat.size} entries, not n_aut x n_states = {n_aut} x {n_states}")
    if letter.shape != (n_states,):
        bad(f"letter_of_state has shape {letter.shape}, not ({n_states},)")
    for k, a, lo, hi in (
        ("letter_of_state", letter, 0, n_letters - 1),
        ("aut_delta", delta, -1, n_aut - 1),
        ("strategy", strat, -1, inputs.shape[0] - 1),
    ):
        if a.size and (int(a.min()) < lo or int(a.max()) > hi):
            bad(f"{k} holds values in [{int(a.min())}, {int(a.max())}], outside [{lo}, {hi}]")
    if isinstance(aut_init, (bool, np.bool_)) or not isinstance(aut_init, (int, np.integer)):
        bad(f"aut_init is {aut_init!r:.60}, not an integer")
    if not 0 <= int(aut_init) < n_aut:
        bad(f"aut_init = {int(aut_init)} is not an automaton state (0..{n_aut - 1})")
    return model, g, inputs


def refine_feedback_tables(controller: Controller) -> FeedbackTables:
    """Refinement mode (b): arrays for state feedback by quantisation at every sampling time.

    Parameters
    ----------
    controller : Controller
        Or any object with ``model`` (``grid``, ``inputs``, optionally ``tau``), ``strategy``
        ``(n_aut, n_states)``, ``aut_delta``, ``letter_of_state`` and ``aut_init``.

    Returns
    -------
    FeedbackTables
        Fresh C-contiguous int64/float64 arrays for :func:`feedback_step` and the simulation
        kernels.

    Raises
    ------
    InputError
        ``controller`` lacks one of those attributes, or its arrays do not fit each other and the grid (shapes,
        integer dtypes, ``letter_of_state`` in ``[0, n_letters)``, ``aut_delta`` in ``[-1, n_aut)``,
        ``strategy`` in ``[-1, n_inputs)``, ``aut_init`` in ``[0, n_aut)``): the kernels index with them
        unchecked.

    References
    ----------
    Mode (b) of the refinement, a state feedback: at every sampling time the concrete state is quantised to its nearest
    grid point and the controller of ``S_q(Sigma)`` picks the input. Not from the paper: the paper refines a controller
    by its Proposition 5.5 (quoted from Tabuada's book, it has no label): ``S'_cont = S_cont || S_q(Sigma)`` used as a
    controller of ``S_tau(Sigma)`` gives ``S'_cont || S_tau(Sigma)`` epsilon-close to the specification when
    ``S_tau(Sigma)`` and ``S_q(Sigma)`` are epsilon-approximately bisimilar (Definition 4.2 (``APSR``), Theorem 5.1
    (``main_theorem``) or Theorem 5.3 (``main_theorem2``)), which mode (a) (:func:`refine_abstract_run`) implements;
    quantising the concrete state at every step is a toolkit design choice whose guarantee the paper's theorems do not
    state.
    """
    model, g, inputs = _feedback_checked(controller)
    l2s = np.zeros(1, np.int64) if g.is_box else _c(g.lattice_to_state, np.int64)
    return FeedbackTables(
        strategy_flat=_c(np.asarray(controller.strategy).reshape(-1), np.int64),
        aut_delta=_c(controller.aut_delta, np.int64),
        letter_of_state=_c(controller.letter_of_state, np.int64),
        aut_init=int(controller.aut_init),
        inputs=_c(inputs, np.float64),
        eta=float(g.eta),
        k_lo=_c(g.k_lo, np.int64),
        shape=_c(g.shape, np.int64),
        strides=_c(g.strides, np.int64),
        lattice_to_state=l2s,
        is_box=bool(g.is_box),
        n_states=int(g.n_states),
        tau=float(getattr(model, "tau", np.nan)),
    )
