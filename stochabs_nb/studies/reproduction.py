"""Reproduction tables: every published number of a case study, in both conventions.

:func:`reproduce` returns a :class:`ReproductionTable` whose rows give the published value, the value computed in the
*paper* convention (the paper's certificate and formulas as printed), the value in the *sound* convention (what the
proofs support, errata E1–E8 of ``docs/errata.md`` corrected) with the paper's printed P (where that certificate holds)
and with the toolkit's own certificate, and one status per convention (:data:`STATUS_LEGEND`): ``match`` (rounds to
the printed digits), ``close`` (within 0.1 %), ``deviation`` (the note says why), ``rounded up``, and, for the sound
convention, ``corrected (Ek)`` where the published number rests on erratum Ek — a sound value is never a ``match``
against a published number the proofs do not support.
"""

from __future__ import annotations

import math
import re
import textwrap
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from stochabs_nb.analysis.bounds import moment_bound
from stochabs_nb.analysis.certificates import CertificateError, certify
from stochabs_nb.analysis.design import design, noise_free_precision
from stochabs_nb.core.coerce import InputError, real
from stochabs_nb.core.display import compact_repr, html_table
from stochabs_nb.core.paper import cite, number
from stochabs_nb.core.tables import records_frame
from stochabs_nb.studies import cases as _cases

from stochabs_nb.studies.guarantees_table import case_rows as _case_rows

__all__ = ["reproduce", "ReproductionTable", "Row", "status_of", "sound_status_of", "STATUS_LEGEND", "CONVENTIONS"]

#: What each status value means; a row has one status per convention (the value against the published number).
STATUS_LEGEND = {
    "match": "rounds to the published number at its printed digits",
    "close": "within 0.1 % of the published number, not at its printed digits",
    "deviation": "differs by more (the note under the row says why)",
    "rounded up": "a probability the paper claims as 'at least p' that its own formula gives below p",
    "corrected (Ek)": "the published number rests on erratum Ek (docs/errata.md); the sound value is what the proofs "
    "support instead, never a match",
    "fails (E5)": "no value: the printed certificate does not hold (errata E5)",
    "derived": "no published number: an intermediate value of the computation",
    "sound only": "no published number: a result only the sound convention offers",
    "n/a": "nothing to compare",
}

#: The conventions of the value columns.
CONVENTIONS = {
    "paper": "the paper's certificate and formulas as printed",
    "sound": "what the proofs support (errata E1–E8 corrected, docs/errata.md); 'printed P' with the paper's "
    "certificate, 'own P' with the toolkit's",
}


@dataclass(frozen=True)
class Row:
    """One row of a reproduction table.

    Parameters
    ----------
    quantity : str
        What is compared.
    published : Any
        The paper's number (``None`` when it prints none).
    paper, sound_printed, sound_own : Any
        This toolkit's value in the paper convention, in the sound convention with the printed ``P``, and in the
        sound convention with its own ``P``.
    status : str
        The paper convention's status (:data:`STATUS_LEGEND`): ``match``, ``close``, ``deviation``, ``rounded up``,
        ``derived`` or ``n/a``.
    note : str
        Why it differs, or how it was computed.
    status_sound : str
        The sound convention's status (:func:`sound_status_of`; computed when left empty).
    erratum : str
        The errata the published number rests on (``"E2"``, ``"E5"``), empty when none.

    References
    ----------
    One number the paper prints in its Section 6 for Equation (6.1) (``example``) or Equation (6.2)
    (``DCmotor``) (or an intermediate value of its computation), beside this toolkit's values; ``erratum`` names
    the errata Ek (docs/errata.md) it rests on.
    """

    quantity: str
    published: Any
    paper: Any
    sound_printed: Any
    sound_own: Any
    status: str
    note: str = ""
    status_sound: str = ""
    erratum: str = ""

    def __post_init__(self):
        if not self.status_sound:
            object.__setattr__(
                self,
                "status_sound",
                sound_status_of(self.published, self.sound_printed, self.sound_own, self.erratum, self.paper),
            )

    @property
    def status_paper(self) -> str:
        """The paper convention's status (the same as :attr:`status`)."""
        return self.status


def _digits(x: float) -> int:
    s = repr(float(x))
    if "e" in s:
        mant, exp = s.split("e")
        dec = len(mant.split(".")[1]) if "." in mant else 0
        return max(dec - int(exp), 0)
    return len(s.split(".")[1].rstrip("0")) if "." in s else 0


def status_of(published, value) -> str:
    """``match`` if ``value`` rounds to ``published`` at its printed digits, ``close`` within 0.1%, else
    ``deviation``.

    Parameters
    ----------
    published : float or bool or None
        The paper's number.
    value : float or bool or str or None
        The computed one.

    Returns
    -------
    str
        ``match``, ``close``, ``deviation`` or ``n/a`` (nothing to compare).

    Raises
    ------
    InputError
        When ``published`` is not a finite real number, a boolean or None, or ``value`` is not a real number, a
        boolean, a string or None.

    References
    ----------
    Not from the paper: the toolkit's comparison of a computed value with a number the paper prints (at the
    printed digits), used by :func:`reproduce` for the numbers of its Section 6.
    """
    if published is None or value is None or isinstance(value, str):
        return "n/a"
    if isinstance(published, (bool, np.bool_)) or isinstance(value, (bool, np.bool_)):
        return "match" if bool(published) == bool(value) else "deviation"
    p = real("published", published, hint="It is the paper's printed number.")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"value must be a real number, a boolean, a string or None, got {value!r}.") from None
    if not math.isfinite(v):
        return "deviation"
    if float(published).is_integer() and abs(p) >= 100:
        return "match" if round(v) == p else ("close" if abs(v - p) <= 1e-3 * abs(p) else "deviation")
    d = _digits(p)
    if round(v, d) == round(p, d):
        return "match"
    if abs(v - p) <= 1e-3 * max(abs(p), 1e-300):
        return "close"
    return "deviation"


def _is_value(v) -> bool:
    return v is not None and not isinstance(v, str)


def sound_status_of(published, sound_printed, sound_own, erratum: str = "", paper=None) -> str:
    """The sound convention's status of a row.

    Parameters
    ----------
    published : float or bool or None
        The paper's number.
    sound_printed, sound_own : object
        The sound values with the printed and with the own certificate (a ``str`` where there is none); the printed
        certificate's value is judged where it is a number, the own one's otherwise.
    erratum : str
        The errata the published number rests on; then the status is ``corrected (<erratum>)``, never ``match``.
    paper : object, optional
        The paper convention's value (tells ``sound only`` from ``derived`` where nothing is published).

    Returns
    -------
    str
        ``match``, ``close``, ``deviation``, ``corrected (Ek)``, ``derived``, ``sound only`` or ``n/a``.

    Raises
    ------
    InputError
        As :func:`status_of`, for a ``published`` or sound value it cannot compare; or when ``erratum`` is not a
        string.

    References
    ----------
    Not from the paper: the toolkit's status of a sound value against a number the paper prints; a number resting
    on an erratum Ek (docs/errata.md) is never a match.
    """
    if not isinstance(erratum, str):
        raise InputError(f"erratum must be a string such as 'E5' (empty: none), got {type(erratum).__name__}.")
    value = sound_printed if _is_value(sound_printed) else sound_own
    if published is None:
        if not _is_value(value) and not _is_value(sound_own):
            return "n/a"
        return "sound only" if not _is_value(paper) else "derived"
    if erratum:
        return f"corrected ({erratum})"
    return status_of(published, value)


def _fmt(v) -> str:
    if v is None:
        return "—"
    if isinstance(v, str):
        return v
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    v = float(v)
    if not math.isfinite(v):
        return "inf"
    return f"{v:.6g}"


_CITE = re.compile(
    r"\b(?:Theorem|Lemma|Corollary|Remark|Definition|Proposition|Figure|Equation)s? \(?[\d.]+\)?(?: \(`?[^()\s]+`?\))?"
)


def _glue(m) -> str:
    return m.group(0).replace(" ", "\xa0")


_HEAD = (
    ("quantity", ""),
    ("published", ""),
    ("paper", ""),
    ("sound", "printed P"),
    ("sound", "own P"),
    ("status", "paper"),
    ("status", "sound"),
)


@dataclass(frozen=True)
class ReproductionTable:
    """Every published number of a case study beside this toolkit's values.

    Parameters
    ----------
    case : str
        The case study's name.
    rows : tuple of Row
        The rows.
    notes : tuple of str
        Notes printed under the table.

    References
    ----------
    The numbers the paper prints in its Section 6 for Equation (6.1) (``example``) or Equation (6.2)
    (``DCmotor``), in the paper convention and the sound convention (errata E1-E8, docs/errata.md); the rows:
    :func:`reproduce`.
    """

    case: str
    rows: tuple
    notes: tuple = ()

    def format(self, width: int = 100, legend: bool = True) -> str:
        """The table as printed by ``stochabs-nb table``, at most ``width`` columns wide.

        Parameters
        ----------
        width : int
            The widest line (default 100); long quantities and values wrap within their column, each row's note
            wraps under the row.
        legend : bool
            Print the conventions and the status values used under the table.

        Returns
        -------
        str
            The title, the aligned columns with the notes under their rows, the table's notes and the legend.
        """
        cells = [
            (r.quantity, _fmt(r.published), _fmt(r.paper), _fmt(r.sound_printed), _fmt(r.sound_own))
            + (r.status, r.status_sound)
            for r in self.rows
        ]
        w = [0] * 7
        for i in range(1, 7):
            cap = 14 if i >= 5 else 11
            w[i] = max(len(_HEAD[i][0]), len(_HEAD[i][1]), *(min(len(c[i]), cap) for c in cells))
        w[0] = max(16, width - sum(w[1:]) - 2 * 6)

        def block(items) -> list:
            cols = [textwrap.wrap(t, w[i], break_on_hyphens=False) or [""] for i, t in enumerate(items)]
            n = max(len(c) for c in cols)
            lines = []
            for k in range(n):
                parts = [(c[k] if k < len(c) else "").ljust(w[i]) for i, c in enumerate(cols)]
                lines.append("  ".join(parts).rstrip())
            return lines

        def wrap(text, **kw) -> list:  # a citation "Theorem 5.1 (main_theorem)" is never split over two lines
            return [x.replace("\xa0", " ") for x in textwrap.wrap(_CITE.sub(_glue, text), width, **kw)]

        title = f"Reproduction table: {self.case} (values in both conventions; legend below)"
        out = wrap(title)
        out += block([h[0] for h in _HEAD]) + block([h[1] for h in _HEAD])
        out.append("-" * min(width, sum(w) + 12))
        for c, r in zip(cells, self.rows):
            if len(c[0]) > w[0]:  # a long quantity gets its own line(s), the values follow
                out += wrap(c[0])
                c = ("",) + tuple(c[1:])
            out += block(c)
            if r.note:
                out += wrap(r.note, initial_indent="    note: ", subsequent_indent="          ")
        for n in self.notes:
            out += [""] + wrap(n)
        if legend:
            out += ["", "Conventions:"]
            for k, v in CONVENTIONS.items():
                out += textwrap.wrap(f"{k}: {v}", width, initial_indent="  ", subsequent_indent="    ")
            out += ["Status, per convention (the value against the published number):"]
            for k, v in self.legend().items():
                out += textwrap.wrap(f"{k:<15} {v}", width, initial_indent="  ", subsequent_indent=" " * 18)
        return "\n".join(out)

    def legend(self) -> dict:
        """The status values this table uses, with their meaning.

        Returns
        -------
        dict
            ``{status: meaning}`` in the order of :data:`STATUS_LEGEND` (``corrected (E2)`` etc. under
            ``corrected (Ek)``).
        """
        used = {r.status for r in self.rows} | {r.status_sound for r in self.rows}
        out = {}
        for k, v in STATUS_LEGEND.items():
            if k == "corrected (Ek)":
                if any(u.startswith("corrected (") for u in used):
                    out[k] = v
            elif k in used:
                out[k] = v
        return out

    def as_dicts(self) -> list:
        """The rows as dicts.

        Returns
        -------
        list of dict
            One dict per row (the fields of :class:`Row`).
        """
        return [dict(r.__dict__) for r in self.rows]

    def to_pandas(self):
        """The rows as a :class:`pandas.DataFrame` (one column per field of :class:`Row`).

        Returns
        -------
        pandas.DataFrame
            One row per quantity.

        Raises
        ------
        ImportError
            pandas is not installed (``pip install 'stochabs_nb[tables]'``).
        """
        return records_frame(self.as_dicts(), "ReproductionTable.to_pandas")

    def __repr__(self) -> str:
        counts = {}
        for r in self.rows:
            counts[r.status] = counts.get(r.status, 0) + 1
        return compact_repr(
            "ReproductionTable", [("case", self.case), ("rows", len(self.rows))] + sorted(counts.items())
        )

    def _repr_html_(self) -> str:
        rows = [
            (
                r.quantity,
                f"published {_fmt(r.published)} · paper {_fmt(r.paper)} [{r.status}] · sound "
                f"{_fmt(r.sound_printed)} (printed P) / {_fmt(r.sound_own)} (own P) [{r.status_sound}]"
                + (f" — {r.note}" if r.note else ""),
            )
            for r in self.rows
        ]
        legend = "; ".join(f"{k}: {v}" for k, v in self.legend().items())
        conv = "; ".join(f"{k}: {v}" for k, v in CONVENTIONS.items())
        return html_table(f"Reproduction table: {self.case}", rows, note=f"{conv}. Status — {legend}")


def _safe(fn: Callable, default="not certified"):
    try:
        return fn()
    except CertificateError:
        return default
    except ValueError as exc:
        return f"error: {exc}"[:60]


def _row(q, pub, paper, sp, so, note="", status=None, erratum="", status_sound=""):
    return Row(q, pub, paper, sp, so, status or status_of(pub, paper), note, status_sound, erratum)


def _truncated_status(published, value) -> str:
    # the paper prints 'tau < 0.026' for 0.02653: truncated, not rounded, to its three decimals
    return "match" if math.floor(value * 1000) / 1000 == published else status_of(published, value)


_COR = f"Cor. {number('corollary1')}"  # short form in a value cell: "no (h of Cor. 3.10)"


def _pendulum_rows(case, cp, co):
    p, pub, sys = case.params, case.published, case.system
    tau, eps, mu = p["tau"], p["epsilon"], p["mu"]
    kp = cp.constants("paper")
    ko = co.constants("sound")
    rows = [
        _row(
            "best kappa_hat of printed P",
            None,
            cp.kappa_hat,
            "fails (E5)",
            co.kappa_hat,
            "the printed P fails the contraction LMI over cos(xi1) in [cos 1, 1] (errata E5)",
            status="derived",
            status_sound="fails (E5)",
        ),
        _row(
            "alpha_lo", pub["alpha_lo"], kp.alpha_lo, "—", ko.alpha_lo, "V = d^T P d (no 1/q, errata E6)", erratum="E5"
        ),
        _row("alpha_hi", pub["alpha_hi"], kp.alpha_hi, "—", ko.alpha_hi, erratum="E5"),
        _row(
            "kappa",
            pub["kappa"],
            kp.kappa,
            "—",
            ko.kappa,
            "paper: taken as given (E5); sound: kappa = kappa_hat with finite inputs",
            erratum="E5",
        ),
        _row(
            "rho coefficient",
            pub["rho"],
            kp.rho_coef,
            "—",
            "unused (mu = 0)",
            "cannot be recovered (E5); mu = 0",
            erratum="E5",
        ),
        _row(
            "beta coefficient",
            pub["beta_coef"],
            kp.beta_coef,
            "—",
            ko.beta_coef,
            "beta(r,s) = 3 r e^{-kappa s} (E4)",
            erratum="E4, E5",
        ),
        _row("gamma coefficient", pub["gamma"], kp.gamma_coef * kp.rho_coef, "—", "unused (mu = 0)", erratum="E5"),
        _row(
            "gamma_hat", pub["gamma_hat"], kp.gamma_hat, "—", ko.gamma_hat, "sound: l1 dual norm (E3)", erratum="E3, E5"
        ),
    ]
    hp = moment_bound(sys, cp, tau, "corollary1", "paper", norm="2").value
    hinf = moment_bound(sys, cp, tau, "corollary1", "paper", norm="inf").value
    inputs = sys.input_grid(mu)
    ho = moment_bound(sys, co, tau, "contraction", "sound", inputs=inputs).value
    rows.append(
        _row(
            "h(sigma, 3)",
            None,
            hp,
            "—",
            ho,
            f"paper: {cite('corollary1')} on the linearisation with 2-norms (inf-norms give {hinf:.5g}, errata E8); "
            "sound: the certificate's own contraction bound for the nonlinear system (docs/sound_moment_bounds.md)",
            status="derived",
        )
    )
    fi = bool(p["finite_inputs"])  # Remark 5.6 (remark5): the controller uses only U_q (the paper's choice)
    kwp = dict(h_method="corollary1", convention="paper", norm="2", finite_inputs=fi)
    dp_b = design(sys, cp, tau, eps, mu=mu, theorem="beta", **kwp)
    dp_l = design(sys, cp, tau, eps, mu=mu, theorem="lyapunov", **kwp)
    do_b = design(sys, co, tau, eps, mu=mu, theorem="beta", finite_inputs=fi)
    do_w = design(sys, co, tau, eps, mu=mu, theorem="weighted", finite_inputs=fi)
    do_a = design(sys, co, tau, eps, mu=mu, theorem="auto", finite_inputs=fi)
    do_l = _safe(
        lambda: design(sys, co, tau, eps, mu=mu, theorem="lyapunov", finite_inputs=fi).eps_lower_bound, "not certified"
    )
    if isinstance(do_l, str) and do_l.startswith("error"):
        do_l = "refused (q = 2)"
    rows += [
        _row(
            f"eps lower bound, {cite('main_theorem2')}",
            pub["eps_lb_beta"],
            dp_b.eps_lower_bound,
            "—",
            do_b.eps_lower_bound,
            erratum="E5",
        ),
        _row(
            f"eps lower bound, {cite('main_theorem')}",
            pub["eps_lb_lyapunov"],
            dp_l.eps_lower_bound,
            "—",
            do_l,
            "paper value 0.484748 rounds to 0.4847; printed 0.4848 (rounded up); sound: refused for q = 2 "
            "(gamma_hat holds on D only, docs/sound_theorems.md)",
            erratum="E5",
        ),
        _row(
            "eps lower bound, P-weighted L2 rule (sound)",
            None,
            "—",
            "—",
            do_w.eps_lower_bound,
            "sound only: sqrt(E (xi-x_q)^T P (xi-x_q)) contracts at e^{-kappa_hat tau/2} (docs/sound_theorems.md)",
            status="n/a",
        ),
        _row(
            "eps lower bound, best sound rule (auto)",
            None,
            "—",
            "—",
            do_a.eps_lower_bound,
            f"auto picks {do_a.reference}",
            status="n/a",
        ),
        _row(
            "eta for eps = 0.085, best sound rule (auto, nearest successors)",
            None,
            "—",
            "—",
            do_a.eta_max if do_a.feasible else "infeasible",
            f"{do_a.reference}: transition radius eta/2 + integration allowance, exact covering radius",
            status="n/a",
        ),
        _row(
            f"eta for eps = 0.085 ({cite('main_theorem2')})",
            pub["eta"],
            dp_b.eta_max,
            "—",
            do_b.eta_max if do_b.feasible else "infeasible",
            "eta = eps(1 - sqrt(3 e^{-3 kappa})) - sqrt(h) = 0.003288; the grid uses this eta (609^2 points)",
            erratum="E5",
        ),
        _row(
            "|X_q|",
            pub["n_states"],
            dp_b.n_states,
            "—",
            do_b.n_states if do_b.feasible else "infeasible",
            "the rounded 0.0033 would give 607^2 = 368449",
            erratum="E5",
        ),
        _row("|U_q|", pub["n_inputs"], dp_b.n_inputs, "—", do_b.n_inputs),
        _row(
            f"precision in {cite('simultaneous1')} and {cite('simultaneous2')}, from {cite('bisim_cond200')}",
            pub["precision_lemma6"],
            noise_free_precision(cp, tau, dp_b.eta_max, theorem="beta", convention="paper"),
            "—",
            noise_free_precision(co, tau, dp_b.eta_max, theorem="beta", convention="sound"),
            "paper reuses beta = 3 r e^{-kappa s} in first-moment form: 0.00469, printed 0.005; sound uses "
            "(beta_coef e^{-kappa tau})^{1/2}",
            erratum="E5",
        ),
    ]
    return rows


def _dc_rows(case, cp, cs, co):
    p, pub, sys = case.params, case.published, case.system
    tau, eps, mu, eta = p["tau"], p["epsilon"], p["mu"], p["eta"]
    kp = cp.constants("paper")
    ks = cs.constants("sound")
    ko = co.constants("sound")
    best = certify(sys, 1, kappa_slack=0.0, check_pairs=0)
    rows = [
        _row(
            "kappa_hat",
            pub["kappa_hat"],
            kp.kappa * 2,
            cs.kappa_hat,
            co.kappa_hat,
            f"the rounded printed P satisfies the LMI only up to kappa_hat = {cs.kappa_hat:.6g}; best over all P: "
            f"{best.kappa_hat:.5g}",
        ),
        _row("kappa = kappa_hat / 2", None, kp.kappa, ks.kappa, ko.kappa, status="derived"),
        _row("alpha_lo = sqrt(lambda_min P)", None, kp.alpha_lo, ks.alpha_lo, ko.alpha_lo, status="derived"),
        _row(
            "alpha_hi",
            None,
            kp.alpha_hi,
            ks.alpha_hi,
            ko.alpha_hi,
            "paper sqrt(n lambda_max); sound max over {-1,1}^n",
            status="derived",
        ),
        _row(
            "gamma_hat",
            None,
            kp.gamma_hat,
            ks.gamma_hat,
            ko.gamma_hat,
            "paper lambda_max/sqrt(lambda_min) (2-norm constant); sound max_s sqrt(s^T P s) (E3)",
            status="derived",
        ),
    ]
    hp = moment_bound(sys, cp, tau, "corollary1", "paper").value
    hs = moment_bound(sys, cs, tau, "corollary1", "sound").value
    he = moment_bound(sys, cs, tau, "exact_linear", "sound").value
    rows.append(
        _row(
            f"h(sigma, 0.01), {cite('corollary1')}",
            None,
            hp,
            hs,
            moment_bound(sys, co, tau, "corollary1", "sound").value,
            "sound: comparison lemma (E1)",
            status="derived",
        )
    )
    rows.append(
        _row(
            "h(sigma, 0.01), exact (moment ODE)",
            None,
            he,
            he,
            he,
            "the exact second moment of the linear SDE's mismatch (its moment ODE, worst case at a vertex of D x U): "
            "valid, far tighter (docs/sound_moment_bounds.md)",
            status="derived",
        )
    )
    fi = bool(p["finite_inputs"])  # Remark 5.6 (remark5): the controller uses only U_q (the paper's choice)
    dp = design(
        sys,
        cp,
        tau,
        eps,
        mu=mu,
        theorem="lyapunov",
        h_method="corollary1",
        convention="paper",
        eta=eta,
        finite_inputs=fi,
    )
    ds = design(
        sys,
        cs,
        tau,
        eps,
        mu=mu,
        theorem="lyapunov",
        h_method="corollary1",
        convention="sound",
        eta=eta,
        finite_inputs=fi,
    )
    de = design(
        sys,
        cs,
        tau,
        eps,
        mu=mu,
        theorem="lyapunov",
        h_method="exact_linear",
        convention="sound",
        eta=eta,
        finite_inputs=fi,
    )
    do = design(sys, co, tau, eps, mu=mu, theorem="lyapunov", convention="sound", eta=eta, finite_inputs=fi)
    da = design(
        sys, co, tau, eps, mu=mu, theorem="lyapunov", convention="sound", eta=eta, finite_inputs=fi, successors="all"
    )
    dw = design(sys, co, tau, eps, mu=mu, theorem="weighted", convention="sound", eta=eta, finite_inputs=fi)
    dauto = design(sys, co, tau, eps, mu=mu, theorem="auto", convention="sound", eta=eta, finite_inputs=fi)
    rows += [
        _row(
            f"eta = 0.01 admissible for eps = 1 ({cite('main_theorem')})",
            True,
            dp.feasible,
            f"{'yes' if ds.feasible else 'no'} (h of {_COR}); {'yes' if de.feasible else 'no'} (exact h)",
            do.feasible,
            "paper plugs h in as a first moment (E2); sound needs sqrt(h)",
            erratum="E2",
        ),
        _row(
            f"eps lower bound at tau = 0.01 ({cite('main_theorem')})",
            None,
            dp.eps_lower_bound,
            f"{ds.eps_lower_bound:.4g} (h of {_COR}); {de.eps_lower_bound:.4g} (exact h)",
            do.eps_lower_bound,
            status="derived",
        ),
        _row(
            f"largest eta for eps = 1 ({cite('main_theorem')})",
            None,
            dp.eta_max,
            f"{max(ds.eta_max, 0):.4g} (h of {_COR}); {de.eta_max:.4g} (exact h)",
            do.eta_max,
            f"sound: nearest successors (eta/2 + integration allowance); successors='all' gives {da.eta_max:.4g}",
            status="derived",
        ),
        _row(
            "eps lower bound at tau = 0.01, P-weighted L2 rule",
            None,
            "—",
            "—",
            dw.eps_lower_bound,
            "sound only (docs/sound_theorems.md)",
            status="n/a",
        ),
        _row(
            "largest eta for eps = 1, best sound rule (auto)",
            None,
            "—",
            "—",
            dauto.eta_max,
            f"auto picks {dauto.reference}; {dauto.eta_max / 0.0243:.2f}x the 0.0243 of {cite('main_theorem')} "
            "with successors='all'",
            status="n/a",
        ),
        _row(
            f"{cite('main_theorem2')} needs tau >",
            pub["tau_min_beta"],
            math.log(kp.beta_coef) / kp.kappa,
            math.log(ks.beta_coef) / ks.kappa,
            math.log(ko.beta_coef) / ko.kappa,
            "paper prints 'tau < 0.026' (0.02653, truncated)",
            status=_truncated_status(pub["tau_min_beta"], math.log(kp.beta_coef) / kp.kappa),
            status_sound=_truncated_status(pub["tau_min_beta"], math.log(ks.beta_coef) / ks.kappa),
        ),
        _row("|X_q|", pub["n_states"], dp.n_states, ds.n_states, do.n_states),
        _row("|U_q|", pub["n_inputs"], dp.n_inputs, ds.n_inputs, do.n_inputs),
        _row(
            f"precision in {cite('simultaneous')}, from {cite('bisim_cond10')} and {cite('bisim_cond0')}",
            pub["precision_cor"],
            noise_free_precision(cp, tau, eta, theorem="lyapunov", convention="paper"),
            noise_free_precision(cs, tau, eta, theorem="lyapunov", convention="sound"),
            noise_free_precision(co, tau, eta, theorem="lyapunov", convention="sound"),
            "0.0797, printed 0.08; sound uses gamma_hat with the dual norm (E3)",
            erratum="E3",
        ),
    ]
    return rows


def _guarantee_rows(case) -> list:
    fn = _case_rows
    if fn is None:
        return []
    try:
        paper = fn(case, "paper")
        sound = fn(case, "sound")
    except Exception as exc:  # noqa: BLE001 - reported in the table rather than aborting it
        return [Row("guarantees", None, f"error: {exc}"[:60], None, None, "n/a")]

    def norm(r):
        if isinstance(r, dict):
            return (r.get("quantity"), r.get("published"), r.get("computed"), r.get("convention"), r.get("note", ""))
        return tuple(r) + ("",) * (5 - len(r))

    paper = [norm(r) for r in paper]
    smap = {norm(r)[0]: norm(r) for r in sound}
    out = []
    for qty, pub, val, _conv, note in paper:
        s = smap.pop(qty, None)
        sval = s[2] if s is not None else None
        snote = s[4] if s is not None and s[4] and s[4] != note else ""
        st = status_of(pub, val)
        if qty.startswith("P[") and isinstance(val, float) and pub is not None and val < pub and st == "match":
            st = "rounded up"  # a probability claimed as 'at least p' that the formula gives only below p
        # what the published number rests on: the pendulum's printed certificate fails (E5); the DC motor's alpha of
        # Theorem 5.10 (lemma6) does not exist for q = 1 (E7)
        err = "E5" if case.name == "pendulum" else ("E7" if "lemma6" in qty else "")
        out.append(
            Row(qty, pub, val, "—", sval, st, "; ".join(x for x in (note, snote) if x), erratum=err if pub else "")
        )
    for qty, pub, val, _conv, note in smap.values():
        out.append(Row(qty, pub, None, "—", val, "n/a", note, status_sound="sound only"))
    return out


def reproduce(name: str) -> ReproductionTable:
    """Reproduction table of the case study ``name``.

    Parameters
    ----------
    name : str
        ``"pendulum"`` or ``"dc-motor"``.

    Returns
    -------
    ReproductionTable
        Certificates, moment bounds and both theorems in the paper and sound conventions, and the guarantees.

    Raises
    ------
    InputError
        When ``name`` is not a string, names no case, or names a case without published numbers (e.g.
        ``"room-temperature"``: nothing to reproduce).
    SolverFailure
        When the SDP solver fails on the toolkit's certificate search (a numerical problem, not a proof that no
        certificate exists).

    References
    ----------
    Reproduces the numbers of the paper's Section 6: for Equation (6.1) (``example``) the certificate of
    Definition 3.2 (``delta_PISS_Lya``) with ``beta``/``gamma`` of Theorem 3.3 (``the_Lya``), ``h`` of
    Corollary 3.10 (``corollary1``), the precision lower bounds of Theorem 5.3 (``main_theorem2``) and Theorem 5.1
    (``main_theorem``), ``eta``, the state and input counts and the precision of Equation (5.19)
    (``bisim_cond200``); for Equation (6.2) (``DCmotor``) ``kappa_hat`` of Equation (3.8) (``LMI``), ``eta`` of
    Theorem 5.1 (``main_theorem``), the ``tau`` bound of Theorem 5.3 (``main_theorem2``) and the precision of
    Equation (5.20) (``simultaneous``); for both the guarantees of Theorem 5.8 (``lemma5``), Theorem 5.10
    (``lemma6``) and Theorem 5.12 (``lemma2``).  Where a published number rests on an erratum the sound column
    says ``corrected (Ek)`` (errata E1-E8, docs/errata.md).
    """
    case = _cases.get_case(name)
    if case.name not in ("pendulum", "dc-motor") or not case.published:
        raise InputError(
            f"reproduce: case {case.name!r} has no published numbers (only the paper's pendulum and dc-motor); "
            "its sound design is shown by stochabs_nb.studies.cases.problem(case)."
        )
    cp = _cases.paper_certificate(case)
    co = _cases.sound_certificate(case)
    if case.name == "pendulum":
        rows = _pendulum_rows(case, cp, co)
        notes = (
            "sound (printed P): the printed P fails (errata E5), so the sound convention has no certificate with it; "
            "every published number rests on that certificate: corrected (E5).",
        )
    else:
        cs = certify(case.system, 1, P=case.params["P"], finite_inputs=True)
        rows = _dc_rows(case, cp, cs, co)
        notes = ()
    rows += _guarantee_rows(case)
    return ReproductionTable(case=case.name, rows=tuple(rows), notes=notes)
