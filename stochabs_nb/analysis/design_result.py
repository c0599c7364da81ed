"""The results of :func:`stochabs_nb.analysis.design.design`: :class:`Design` and its :class:`Condition` rows.

Frozen dataclasses (re-exported from :mod:`stochabs_nb.analysis.design`, where they were defined before).

Layer: analysis (imports core only).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from stochabs_nb.core.display import compact_repr, format_value, html_table
from stochabs_nb.core.paper import cite_if_label
from stochabs_nb.core.tables import records_frame

__all__ = ["Design", "Condition"]


@dataclass(frozen=True)
class Condition:
    """One inequality ``lhs <= rhs`` of a theorem, evaluated at the chosen eta.

    Attributes
    ----------
    name : str
        The equation's label (e.g. ``bisim_cond2``).
    text : str
        The inequality in words.
    lhs, rhs : float
        Its two sides.
    holds : bool
        ``lhs <= rhs`` (up to a relative 1e-12).
    margin : float
        ``rhs - lhs``.

    References
    ----------
    The inequalities of Theorem 5.1 (``main_theorem``) (Equation (5.3) (``bisim_cond1``), Equation (5.4)
    (``bisim_cond``)) and Theorem 5.3 (``main_theorem2``) (Equation (5.14) (``bisim_cond2``)), evaluated with the
    sound convention's radii where it departs (errata E1, E2, E3 (docs/errata.md)); ``bisim_cond2_init``,
    ``weighted_init`` and ``weighted_step`` are the toolkit's own conditions (docs/sound_theorems.md).
    """

    name: str
    text: str
    lhs: float
    rhs: float

    @property
    def holds(self) -> bool:
        """``lhs <= rhs`` up to a relative 1e-12 (and 1e-15 absolute)."""
        return bool(self.lhs <= self.rhs * (1 + 1e-12) + 1e-15)

    @property
    def margin(self) -> float:
        """``rhs - lhs``."""
        return float(self.rhs - self.lhs)


@dataclass(frozen=True)
class Design:
    """Result of :func:`design`: which ``(epsilon, tau, eta, mu)`` are admissible and what they cost.

    Attributes
    ----------
    feasible : bool
        The chosen (or largest) eta satisfies every condition of the theorem.
    theorem : {"lyapunov", "beta", "weighted"}
        The rule evaluated (the one chosen with ``theorem="auto"``).
    theorem_label : str
        ``main_theorem``, ``main_theorem2`` or ``weighted_L2``.
    convention : {"sound", "paper"}
    tau, epsilon, mu : float
    mu_cond : float
        The mu used in the conditions (0 with finite inputs, Remark 5.6 (`remark5`)).
    q : int
    h : float
        Moment bound ``h(sigma, tau)`` (second moment, inf-norm).
    h_method : str
    h_moment : float
        The term entering the conditions: ``h^{1/q}`` (paper), ``sqrt(h)`` (sound) or ``sqrt(h_P)`` (weighted).
    eps_lower_bound : float
        Infimum of the admissible epsilon at this tau (eta, mu -> 0); ``inf`` if none.
    eta_max : float
        Largest admissible eta (<= span(D)); ``0`` when none.
    eta : float
        The eta evaluated (given, else ``eta_max``).
    n_states, n_inputs : int
        ``|[D]_eta|`` and ``|U_q|`` (0 states when infeasible).
    memory_bytes : int
        Memory of the successor table ``n_states x n_inputs`` (int32/int64).
    conditions : tuple of Condition
    binding : str
        The condition that limits eta (or the one that fails); with ``theorem="auto"`` prefixed by the rule.
    message : str
    constants : LyapunovConstants
    notes : tuple of str
    successors : {"nearest", "all"}
        The abstraction's successor mode the conditions assume.
    integration_error : float
        The integration error ``e_int`` of ``xibar(tau)`` allowed for at ``eta`` (given, or
        :func:`integration_error_allowance`; 0 in the paper convention).
    eta_eff : float
        Transition radius at ``eta``: ``eta/2 + e_int`` (nearest), ``eta + 2 e_int`` (all), ``eta`` (paper).
    cover : float
        Radius of the initial-state relation at ``eta``: the covering radius of ``[D]_eta`` (sound) or ``eta``.
    certified : bool
        Sound convention, feasible, and resting on a rigorous Jacobian enclosure; False for the paper
        convention, an infeasible design or a sampled enclosure (then the message starts with
        "Estimate (not certified)").
    inputs_covered : str
        Which concrete inputs the claim covers.
    scope : {"global", "D"}
        Where the certificate's enclosure holds; ``"D"``: the claim holds for paths that stay in D.
    h_P : float or None
        The P-weighted mismatch bound ``E (xi - xibar)^T P (xi - xibar)`` (weighted rule).
    candidates : tuple
        With ``theorem="auto"``: ``(rule, eps_lower_bound, eta_max, feasible)`` of every rule evaluated, and
        ``(rule, message)`` for those that do not apply.

    References
    ----------
    The quantisation ``(tau, eta, mu)`` of Equation (5.1) (``T2``) admitted by Theorem 5.1 (``main_theorem``) or
    Theorem 5.3 (``main_theorem2``) (their noise-free forms Corollary 5.2 (``theorem1``), Corollary 5.4
    (``theorem10``)), with the finite inputs of Remark 5.6 (``remark5``) and the lower bound Equation (5.5)
    (``lower_bound``); the sound convention departs as errata E1, E2, E3 (docs/errata.md) say.  The weighted rule,
    the counts and the memory are the toolkit's own.
    """

    feasible: bool
    theorem: str
    theorem_label: str
    convention: str
    tau: float
    epsilon: float
    mu: float
    mu_cond: float
    q: int
    h: float
    h_method: str
    h_moment: float
    eps_lower_bound: float
    eta_max: float
    eta: float
    n_states: int
    n_inputs: int
    memory_bytes: int
    conditions: tuple
    binding: str
    message: str
    constants: object = field(repr=False, default=None)
    notes: tuple = ()
    successors: str = "nearest"
    integration_error: float = 0.0
    eta_eff: float = 0.0
    cover: float = 0.0
    certified: bool = False
    inputs_covered: str = ""
    scope: str = "global"
    h_P: Optional[float] = None
    candidates: tuple = ()

    def table(self) -> list:
        """Rows ``(quantity, value)`` for display.

        Returns
        -------
        list of tuple
        """
        rows = [
            ("theorem", f"{cite_if_label(self.theorem_label)} ({self.convention})"),
            ("tau", self.tau),
            ("epsilon", self.epsilon),
            ("mu (conditions)", self.mu_cond),
            (f"h ({self.h_method})", self.h),
            ("h term", self.h_moment),
            ("epsilon lower bound", self.eps_lower_bound),
            ("eta_max", self.eta_max),
            ("eta", self.eta),
            ("successors", self.successors),
            ("eta_eff", self.eta_eff),
            ("covering radius", self.cover),
            ("|X_q|", self.n_states),
            ("|U_q|", self.n_inputs),
            ("memory (bytes)", self.memory_bytes),
            ("binding", self.binding),
            ("feasible", self.feasible),
            ("certified", self.certified),
        ]
        return rows

    @property
    def reference(self) -> str:
        """The rule, for a reader: ``"Theorem 5.1 (main_theorem)"``, or the project's own rule's name."""
        return cite_if_label(self.theorem_label)

    def to_pandas(self):
        """The theorem's conditions as a :class:`pandas.DataFrame` (name, inequality, lhs, rhs, holds, margin).

        Returns
        -------
        pandas.DataFrame
            One row per condition, evaluated at :attr:`eta`.

        Raises
        ------
        ImportError
            pandas is not installed (``pip install 'stochabs_nb[tables]'``).
        """
        rows = [
            {
                "condition": cite_if_label(c.name),
                "text": c.text,
                "lhs": c.lhs,
                "rhs": c.rhs,
                "holds": c.holds,
                "margin": c.margin,
            }
            for c in self.conditions
        ]
        return records_frame(rows, "Design.to_pandas")

    def __repr__(self) -> str:
        return compact_repr(
            "Design",
            [
                ("theorem", self.reference),
                ("convention", self.convention),
                ("feasible", self.feasible),
                ("certified", self.certified),
                ("epsilon", self.epsilon),
                ("tau", self.tau),
                ("eta", self.eta),
                ("eps_lower_bound", self.eps_lower_bound),
                ("n_states", self.n_states),
            ],
        )

    def _repr_html_(self) -> str:
        rows = [("theorem", f"{self.reference} ({self.convention} convention)")] + self.table()[1:]
        rows += [
            (
                f"condition {cite_if_label(c.name)}",
                f"{c.text}: {format_value(c.lhs)} <= {format_value(c.rhs)} ({'holds' if c.holds else 'FAILS'})",
            )
            for c in self.conditions
        ]
        return html_table(
            f"Design at epsilon = {format_value(self.epsilon)}, tau = {format_value(self.tau)}",
            rows,
            note=self.message or None,
        )
