"""The errata E1-E8 in numbers: what each one changes in the case studies (the table of ``docs/errata.md``).

:func:`errata_rows` evaluates, for each erratum, a quantity of the case studies twice with the package's own
functions: as the paper computes it (the paper convention, the formula as printed) and with that one erratum
corrected, everything else left as the paper has it. The corrected column therefore isolates one erratum; the
values of the sound convention, where every erratum is corrected at once and the toolkit's own certificate is used,
are those of ``stochabs-nb table <case>`` (:func:`stochabs_nb.studies.reproduction.reproduce`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from stochabs_nb.analysis.bounds import moment_bound
from stochabs_nb.analysis.certificates import certify
from stochabs_nb.analysis.design import design
from stochabs_nb.analysis.theorems import noise_free_precision
from stochabs_nb.core.display import html_table
from stochabs_nb.core.paper import cite
from stochabs_nb.guarantees.lemmas import lemma6_alpha, lemma6_probability_for_inflation
from stochabs_nb.studies import cases as _cases

__all__ = ["ErratumRow", "ErrataTable", "errata_rows", "errata_table"]


@dataclass(frozen=True)
class ErratumRow:
    """One quantity of a case study as the paper computes it and with one erratum corrected.

    Attributes
    ----------
    erratum : str
        ``"E1"`` ... ``"E8"`` (the sections of ``docs/errata.md``).
    case : str
        ``"dc-motor"`` or ``"pendulum"``.
    quantity : str
        What is evaluated.
    printed : float or str
        The value with the formula as the paper prints or uses it (paper convention).
    corrected : float or str
        The value with this erratum corrected and nothing else changed (a text where no value exists).
    note : str
        How both were computed.

    References
    ----------
    One row of the effect of errata E1-E8 (docs/errata.md) on the paper's case studies, Equation (6.1)
    (``example``) and Equation (6.2) (``DCmotor``); :func:`errata_rows` says which result of the paper each row
    evaluates.
    """

    erratum: str
    case: str
    quantity: str
    printed: Any
    corrected: Any
    note: str = ""

    @property
    def change(self) -> str:
        """The corrected value relative to the printed one (``"x1.24"``), or ``"—"`` when either is not a number or the
        signs differ.

        Returns
        -------
        str
            The ratio ``corrected / printed`` in three significant digits.
        """
        a, b = self.printed, self.corrected
        if isinstance(a, (bool, str)) or isinstance(b, (bool, str)) or not a or float(a) * float(b) < 0:
            return "—"
        return f"x{float(b) / float(a):.3g}"


def _fmt(v: Any) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{float(v):.5g}"


@dataclass(frozen=True)
class ErrataTable:
    """The rows of :func:`errata_rows` with a text and an HTML rendering.

    Attributes
    ----------
    rows : tuple of ErratumRow
        One row per (erratum, case, quantity).

    References
    ----------
    The table of errata E1-E8 (docs/errata.md) on the paper's case studies, Equation (6.1) (``example``) and
    Equation (6.2) (``DCmotor``) (the rows: :func:`errata_rows`).
    """

    rows: tuple

    def format(self, notes: bool = True) -> str:
        """The table as aligned text.

        Parameters
        ----------
        notes : bool
            Append each row's note under the table.

        Returns
        -------
        str
            Aligned columns (erratum, case, quantity, paper, corrected, change), then the notes.
        """
        head = ("erratum", "case", "quantity", "as in the paper", "corrected", "change")
        body = [(r.erratum, r.case, r.quantity, _fmt(r.printed), _fmt(r.corrected), r.change) for r in self.rows]
        w = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
        line = "  ".join(h.ljust(w[i]) for i, h in enumerate(head))
        out = [line, "-" * len(line)] + ["  ".join(c.ljust(w[i]) for i, c in enumerate(b)).rstrip() for b in body]
        if notes:
            out += ["", "Notes:"] + [f"  {r.erratum} {r.case}, {r.quantity}: {r.note}" for r in self.rows if r.note]
        return "\n".join(out)

    def _repr_html_(self) -> str:
        rows = [
            (f"{r.erratum} · {r.case} · {r.quantity}", f"{_fmt(r.printed)} → {_fmt(r.corrected)} ({r.change})")
            for r in self.rows
        ]
        return html_table("Errata E1–E8: as in the paper → one erratum corrected", rows)

    def __repr__(self) -> str:
        return f"ErrataTable({len(self.rows)} rows: {', '.join(sorted({r.erratum for r in self.rows}))})"


def _dc_rows() -> list:
    case = _cases.dc_motor()
    sys, p = case.system, case.params
    tau, eta = float(p["tau"]), float(p["eta"])
    cp = _cases.paper_certificate(case)  # printed P, kappa_hat = 40 as published
    cs = certify(sys, 1, P=p["P"], finite_inputs=True)  # printed P, its own best kappa_hat (39.998)
    kp = cp.constants("paper")
    ks = cs.constants("sound")
    h_paper = moment_bound(sys, cp, tau, "corollary1", "paper").value
    h_e1 = moment_bound(sys, cs, tau, "corollary1", "sound").value
    den = 1.0 - math.exp(-kp.kappa * tau)

    def lb(gamma_hat, m):  # Equation (5.5) (lower_bound), q = 1: gamma_hat m / (alpha_lo (1 - e^{-kappa tau}))
        return gamma_hat * m / (kp.alpha_lo * den)

    sq = math.sqrt(h_paper)
    prec_paper = noise_free_precision(cp, tau, eta, theorem="lyapunov", convention="paper")
    k_e3 = dataclasses.replace(kp, gamma_hat=ks.gamma_hat)
    e2 = (k_e3.gamma_hat * eta) / (k_e3.alpha_lo * den)  # Equation (5.13) (bisim_cond0), dual-norm gamma_hat
    prec_e3 = max(eta * k_e3.alpha_hi / k_e3.alpha_lo, e2)  # Equation (5.12) (bisim_cond10) unchanged
    a_paper = lemma6_alpha(sys.sigmas, cp.P, case.labels["Z"], 1, "lemma", "paper", "eigen").value
    return [
        ErratumRow(
            "E1",
            "dc-motor",
            f"h(sigma, 0.01), {cite('corollary1')}",
            h_paper,
            h_e1,
            "e^{-kappa t} int g (paper) against int e^{-kappa (t-s)} g(s) ds (comparison lemma); the corrected "
            f"value uses the printed P's own kappa_hat = {cs.kappa_hat:.6g} instead of the published 40",
        ),
        ErratumRow(
            "E1",
            "dc-motor",
            f"eps lower bound at tau = 0.01, {cite('main_theorem')}",
            lb(kp.gamma_hat, h_paper),
            lb(kp.gamma_hat, h_e1),
            f"{cite('lower_bound')} with the paper's h in first-moment form (errata E2 not corrected)",
        ),
        ErratumRow(
            "E2",
            "dc-motor",
            f"first-moment term of {cite('main_theorem')}",
            h_paper,
            sq,
            "h bounds E||xi - xi_bar||^2; the first moment is at most sqrt(h) (Jensen)",
        ),
        ErratumRow(
            "E2",
            "dc-motor",
            f"eps lower bound at tau = 0.01, {cite('main_theorem')}",
            lb(kp.gamma_hat, h_paper),
            lb(kp.gamma_hat, sq),
            f"{cite('lower_bound')} with sqrt(h) for h: eps = 1 is no longer certified (above 1)",
        ),
        ErratumRow(
            "E3",
            "dc-motor",
            "gamma_hat",
            kp.gamma_hat,
            ks.gamma_hat,
            "lambda_max(P)/sqrt(lambda_min(P)) (a 2-norm constant) against max over s in {-1,1}^2 of sqrt(s^T P s)",
        ),
        ErratumRow(
            "E3",
            "dc-motor",
            f"eps lower bound at tau = 0.01, {cite('main_theorem')}",
            lb(kp.gamma_hat, h_paper),
            lb(ks.gamma_hat, h_paper),
            f"{cite('lower_bound')} with the dual-norm gamma_hat (errata E1, E2 not corrected)",
        ),
        ErratumRow(
            "E3",
            "dc-motor",
            f"precision of the noise-free {cite('theorem1')} (eta = 0.01)",
            prec_paper,
            prec_e3,
            f"{cite('bisim_cond10')} / {cite('bisim_cond0')} with the dual-norm gamma_hat",
        ),
        ErratumRow(
            "E7",
            "dc-motor",
            f"alpha of {cite('lemma6')} (q = 1, over Z)",
            a_paper,
            "none exists",
            "the paper uses the Hessian P of the q = 2 form; the Hessian of sqrt(d^T P d) is unbounded near d = 0. "
            "The sound convention uses V = 1/2 d^T P d of the same P (q = 2)",
        ),
    ]


def _pendulum_rows() -> list:
    case = _cases.pendulum()
    sys, p = case.system, case.params
    tau, eps, mu = float(p["tau"]), float(p["epsilon"]), float(p["mu"])
    cp = _cases.paper_certificate(case)
    co = _cases.sound_certificate(case)
    kp = cp.constants("paper")
    h2 = moment_bound(sys, cp, tau, "corollary1", "paper", norm="2").value
    hinf = moment_bound(sys, cp, tau, "corollary1", "paper", norm="inf").value
    c = math.sqrt(kp.beta_coef * math.exp(-kp.kappa * tau))
    kw = dict(mu=mu, theorem="beta", h_method="corollary1", convention="paper", finite_inputs=True)
    d2 = design(sys, cp, tau, eps, norm="2", **kw)
    dinf = design(sys, cp, tau, eps, norm="inf", **kw)
    # E6: alpha of Theorem 5.10 (lemma6) with the Hessian of the V actually used (V = d^T P d: 2P) instead of P
    a_paper = lemma6_alpha(sys.sigmas, cp.P, sys.D, 2, "unscaled", "paper").value
    a_e6 = lemma6_alpha(sys.sigmas, cp.P, sys.D, 2, "unscaled", "sound").value
    r, N = float(p["inflation_lemma6"]), int(p["horizon_steps"])
    prec = noise_free_precision(cp, tau, d2.eta_max, theorem="beta", convention="paper")

    def prob(alpha):
        return lemma6_probability_for_inflation(r, prec, alpha, kp.kappa, kp.alpha_lo, 2, N, tau).probability

    P = np.asarray(cp.P, dtype=float)
    return [
        ErratumRow(
            "E4",
            "pendulum",
            f"eps lower bound, {cite('main_theorem2')}",
            math.sqrt(h2) + math.sqrt(kp.beta_coef * math.exp(-kp.kappa * tau)),
            math.sqrt(h2) / (1.0 - c),
            "beta(r, s) = 3 e^{-kappa s} read literally (eps - sqrt(beta(eps^2, tau)) > sqrt(h) gives eps > sqrt(h) "
            "+ sqrt(3 e^{-3 kappa})) against beta(r, s) = 3 r e^{-kappa s}, which the paper's 0.0778 uses "
            f"({cite('main_theorem2')})",
        ),
        ErratumRow(
            "E5",
            "pendulum",
            "kappa_hat of the printed P",
            2.0 * kp.kappa,
            cp.kappa_hat,
            "published kappa = 0.7691 (kappa_hat = 2 kappa) against the best kappa_hat of the printed P over the "
            "Jacobian enclosure on D (negative: the certificate fails)",
        ),
        ErratumRow(
            "E5",
            "pendulum",
            "kappa_hat of the toolkit's own P",
            2.0 * kp.kappa,
            co.kappa_hat,
            "the SDP search over P (best-conditioned P near the best rate)",
        ),
        ErratumRow(
            "E6",
            "pendulum",
            "alpha_lo = lambda_min(P) of V = d^T P d",
            kp.alpha_lo,
            float(np.linalg.eigvalsh(P)[0]) / 2.0,
            "the lemma's V = 1/2 d^T P d halves alpha_lo and alpha_hi (their ratio, beta's 3, is unchanged)",
        ),
        ErratumRow(
            "E6",
            "pendulum",
            f"alpha of {cite('lemma6')} (over D)",
            a_paper,
            a_e6,
            "Hessian P (as the paper's 0.0032) against the Hessian 2P of the V = d^T P d the study uses",
        ),
        ErratumRow(
            "E6",
            "pendulum",
            f"P[phi^{r:g}] over {{0, 3, ..., 27}}, {cite('lemma6')}",
            prob(a_paper),
            prob(a_e6),
            f"{cite('simultaneous1')} with the computed precision {prec:.4g} and the alpha of the row above",
        ),
        ErratumRow(
            "E8",
            "pendulum",
            f"h(sigma, 3), {cite('corollary1')} on the linearisation",
            h2,
            hinf,
            "matrix norms ||e^{As}||, ||e^{As} B|| induced by the 2-norm (what reproduces the paper) against the "
            "inf-norm the paper states",
        ),
        ErratumRow(
            "E8",
            "pendulum",
            f"eps lower bound, {cite('main_theorem2')}",
            d2.eps_lower_bound,
            dinf.eps_lower_bound,
            "sqrt(h) / (1 - sqrt(3 e^{-3 kappa}))",
        ),
        ErratumRow(
            "E8",
            "pendulum",
            f"|X_q| for eps = {eps:g}",
            int(d2.n_states),
            int(dinf.n_states),
            f"eta = {d2.eta_max:.5g} (2-norm h) against {dinf.eta_max:.5g} (inf-norm h); (2 floor(1/eta) + 1)^2 states",
        ),
        ErratumRow(
            "E3",
            "pendulum",
            "gamma_hat of V = d^T P d (printed P)",
            kp.gamma_hat,
            cp.constants("sound").gamma_hat,
            "sup over D of ||dV/dy||_inf = 2 ||P d||_inf (the paper's 7.2) against the dual norm 2 ||P d||_1, over the "
            f"differences d of D; {cite('main_theorem')} with q = 2 is refused in the sound convention anyway "
            "(gamma_hat holds on D only)",
        ),
    ]


def errata_rows() -> tuple:
    """Each erratum's effect on the case studies, computed by the package (about a second).

    Returns
    -------
    tuple of ErratumRow
        Ordered by erratum: E1-E3 and E7 on the DC motor, E3-E6 and E8 on the pendulum. ``printed`` is the paper
        convention's value, ``corrected`` the same computation with that one erratum corrected.

    Raises
    ------
    stochabs_nb.analysis.certificates.SolverFailure
        If the SDP solver (cvxpy with Clarabel) fails on the certificate searches.

    References
    ----------
    The errata E1-E8 (docs/errata.md) of the paper's derivations, evaluated on its case studies Equation (6.1)
    (``example``) and Equation (6.2) (``DCmotor``): ``h`` of Corollary 3.10 (``corollary1``) (E1, E8), the
    precision lower bound Equation (5.5) (``lower_bound``) of Theorem 5.1 (``main_theorem``) (E1-E3), the
    ``gamma_hat`` of Equation (5.2) (``supplement``) and the noise-free precision of Corollary 5.2 (``theorem1``)
    (E3), the ``beta`` of Theorem 5.3 (``main_theorem2``) (E4), the certificate of Definition 3.2
    (``delta_PISS_Lya``) (E5), the ``alpha`` and probability of Theorem 5.10 (``lemma6``), Equation (5.21)
    (``simultaneous1``) (E6, E7).  ``docs/errata.md`` explains each erratum; the paper's numbers themselves are in
    ``stochabs-nb table <case>``.
    """
    rows = _dc_rows() + _pendulum_rows()
    return tuple(sorted(rows, key=lambda r: (r.erratum, r.case)))


def errata_table() -> ErrataTable:
    """:func:`errata_rows` as an :class:`ErrataTable` (text with :meth:`ErrataTable.format`, HTML in Jupyter).

    Returns
    -------
    ErrataTable
        The rows.

    Raises
    ------
    stochabs_nb.analysis.certificates.SolverFailure
        As :func:`errata_rows`.

    References
    ----------
    The errata E1-E8 (docs/errata.md) on the paper's case studies, Equation (6.1) (``example``) and
    Equation (6.2) (``DCmotor``); the results of the paper each row evaluates: :func:`errata_rows`.
    """
    return ErrataTable(rows=errata_rows())
