"""The synthesised controller: :class:`Controller`, its queries, its abstract run and its persistence.

:class:`Controller` holds the winning region and a memoryful strategy (a positional strategy on the
product: abstract state and automaton state -> input index), whose reachability parts decrease the
attractor rank.  Its refinements to the concrete system (the paper's Proposition 5.5: ``S'_cont = S_cont || S_q``
used as a controller for ``S_tau(Sigma)``) are in :mod:`stochabs_nb.synthesis.refinement`
(:func:`refine_abstract_run`, :func:`refine_feedback_tables`, :class:`FeedbackTables`, :func:`feedback_step`) and its
file format's checks in :mod:`stochabs_nb.synthesis._controller_file`; both are re-exported here, where they were
defined before, so every import and saved object keeps working.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from stochabs_nb._kernels import games as K
from stochabs_nb.core import coerce as _coerce
from stochabs_nb.core.display import compact_repr, html_table
from stochabs_nb.io import as_path, load_npz, parse_json, save_npz
from stochabs_nb.synthesis._controller_file import (  # noqa: F401 - re-exported (tests and callers import them here)
    _ARRAYS,
    _CHUNK_PAIRS,
    _KIND,
    _LAYOUT_VERSION,
    _META,
    _check_strategy,
    _check_strategy_boxes,
    _checked_arrays,
    _labels_from_json,
    _labels_json,
    _legacy_layout1,
    _model_checksum,
    _model_sha256,
)
from stochabs_nb.synthesis.refinement import (
    AbstractRunRefinement,
    FeedbackTables,
    _c,
    _feedback_checked,
    feedback_step,
    refine_abstract_run,
    refine_feedback_tables,
)

__all__ = [
    "Controller",
    "AbstractRunRefinement",
    "FeedbackTables",
    "refine_abstract_run",
    "refine_feedback_tables",
    "feedback_step",
]

_COMPAT = (_c, _feedback_checked)  # private names of the refinement, importable from here as before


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
        from stochabs_nb.synthesis.labels import label_letters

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
