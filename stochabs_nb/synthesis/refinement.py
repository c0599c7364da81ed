"""The refinements of a synthesised controller to the concrete system ``S_tau(Sigma)``.

The paper's Proposition 5.5 (it has no label): ``S'_cont = S_cont || S_q(Sigma)`` used as a controller for
``S_tau(Sigma)``.  :func:`refine_abstract_run` (mode a, the paper's "unique input signal": the controller runs
``S_q`` from the nearest grid point of ``x0``) and :func:`refine_feedback_tables` (mode b, quantise the concrete state
to the nearest grid point at every sampling time; the one :class:`FeedbackTables` type, read by
:func:`feedback_step` and by the simulation kernels).  Re-exported by :mod:`stochabs_nb.synthesis.controller`, where
they were defined before.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from stochabs_nb._kernels import games as K
from stochabs_nb.core import coerce as _coerce

if TYPE_CHECKING:  # the controller module re-exports this one: no import at run time (no cycle)
    from stochabs_nb.synthesis.controller import Controller

__all__ = [
    "AbstractRunRefinement",
    "FeedbackTables",
    "refine_abstract_run",
    "refine_feedback_tables",
    "feedback_step",
]

#: one sampling instant of the feedback refinement (the kernel that reads :class:`FeedbackTables`)
feedback_step = K.feedback_step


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
        The controller (of :func:`~stochabs_nb.synthesis.synthesize` or :meth:`Controller.load`).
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
