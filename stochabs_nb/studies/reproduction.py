"""Reproduction tables: every published number of a case study, in both conventions.

:func:`reproduce` returns a :class:`ReproductionTable` whose rows give the published value, the value
computed in the *paper* convention (the paper's certificate and formulas as printed, NOTES section 2),
the value in the *sound* convention with the paper's printed P (where that certificate holds), the
value in the *sound* convention with the toolkit's own certificate, and a status: ``match`` (the paper
value rounds to the printed digits), ``close`` (within 0.1%), or ``deviation`` with the documented
reason (NOTES E1-E8).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from stochabs_nb.analysis.bounds import moment_bound
from stochabs_nb.analysis.certificates import CertificateError, certify
from stochabs_nb.analysis.design import design, noise_free_precision
from stochabs_nb.studies import cases as _cases

from stochabs_nb.studies.guarantees_table import case_rows as _case_rows

__all__ = ["reproduce", "ReproductionTable", "Row", "status_of"]


@dataclass(frozen=True)
class Row:
    """One row of a reproduction table.

    Attributes
    ----------
    quantity : str
        What is compared.
    published : Any
        The paper's number (``None`` when it prints none).
    paper, sound_printed, sound_own : Any
        This toolkit's value in the paper convention, in the sound convention with the printed ``P``, and in the
        sound convention with its own ``P``.
    status : str
        ``match``, ``close``, ``deviation``, ``derived``, ``sound only`` or ``n/a``.
    note : str
        Why it differs, or how it was computed.
    """

    quantity: str
    published: Any
    paper: Any
    sound_printed: Any
    sound_own: Any
    status: str
    note: str = ""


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
    """
    if published is None or value is None or isinstance(value, str):
        return "n/a"
    if isinstance(published, bool) or isinstance(value, bool):
        return "match" if bool(published) == bool(value) else "deviation"
    p, v = float(published), float(value)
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


@dataclass(frozen=True)
class ReproductionTable:
    """Every published number of a case study beside this toolkit's values.

    Attributes
    ----------
    case : str
        The case study's name.
    rows : tuple of Row
        The rows.
    notes : tuple of str
        Notes printed under the table.
    """

    case: str
    rows: tuple
    notes: tuple = ()

    def format(self) -> str:
        """The table as printed by ``stochabs-nb table``.

        Returns
        -------
        str
            Aligned columns, then the notes.
        """

        def fmt(v):
            if v is None:
                return "—"
            if isinstance(v, str):
                return v
            if isinstance(v, bool):
                return "yes" if v else "no"
            if isinstance(v, (int, np.integer)):
                return str(int(v))
            v = float(v)
            if not math.isfinite(v):
                return "inf"
            return f"{v:.6g}"

        head = ("quantity", "published", "paper", "sound (printed P)", "sound (own P)", "status")
        body = [
            (r.quantity, fmt(r.published), fmt(r.paper), fmt(r.sound_printed), fmt(r.sound_own), r.status)
            for r in self.rows
        ]
        w = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
        line = "  ".join(h.ljust(w[i]) for i, h in enumerate(head))
        out = [f"Reproduction table: {self.case}", line, "-" * len(line)]
        for b, r in zip(body, self.rows):
            out.append("  ".join(c.ljust(w[i]) for i, c in enumerate(b)))
        out.append("")
        out.append("Notes:")
        for r in self.rows:
            if r.note:
                out.append(f"  {r.quantity}: {r.note}")
        out += ["  " + n for n in self.notes]
        return "\n".join(out)

    def as_dicts(self) -> list:
        """The rows as dicts.

        Returns
        -------
        list of dict
            One dict per row (the fields of :class:`Row`).
        """
        return [r.__dict__.copy() for r in self.rows]


def _safe(fn: Callable, default="not certified"):
    try:
        return fn()
    except CertificateError:
        return default
    except ValueError as exc:
        return f"error: {exc}"[:60]


def _row(q, pub, paper, sp, so, note="", status=None):
    return Row(q, pub, paper, sp, so, status or status_of(pub, paper), note)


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
            "the printed P fails the contraction LMI over cos(xi1) in [cos 1, 1] (NOTES E5)",
            status="E5",
        ),
        _row("alpha_lo", pub["alpha_lo"], kp.alpha_lo, "—", ko.alpha_lo, "V = d^T P d (no 1/q, NOTES E6)"),
        _row("alpha_hi", pub["alpha_hi"], kp.alpha_hi, "—", ko.alpha_hi),
        _row(
            "kappa",
            pub["kappa"],
            kp.kappa,
            "—",
            ko.kappa,
            "paper: taken as given (E5); sound: kappa = kappa_hat with finite inputs",
        ),
        _row("rho coefficient", pub["rho"], kp.rho_coef, "—", "unused (mu = 0)", "cannot be recovered (E5); mu = 0"),
        _row(
            "beta coefficient", pub["beta_coef"], kp.beta_coef, "—", ko.beta_coef, "beta(r,s) = 3 r e^{-kappa s} (E4)"
        ),
        _row("gamma coefficient", pub["gamma"], kp.gamma_coef * kp.rho_coef, "—", "unused (mu = 0)"),
        _row("gamma_hat", pub["gamma_hat"], kp.gamma_hat, "—", ko.gamma_hat, "sound: l1 dual norm (E3)"),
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
            f"paper: Corollary corollary1 on the linearisation with 2-norms (inf-norms give {hinf:.5g}); "
            "sound: contraction bound for the nonlinear system (NOTES section 3)",
            status="derived",
        )
    )
    fi = bool(p["finite_inputs"])  # Remark remark5: the controller uses only U_q (explicit, the paper's choice)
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
        _row("eps lower bound, Thm main_theorem2", pub["eps_lb_beta"], dp_b.eps_lower_bound, "—", do_b.eps_lower_bound),
        _row(
            "eps lower bound, Thm main_theorem",
            pub["eps_lb_lyapunov"],
            dp_l.eps_lower_bound,
            "—",
            do_l,
            "paper value 0.484748 rounds to 0.4847; printed 0.4848 (rounded up); sound: refused for q = 2 "
            "(gamma_hat holds on D only, docs/sound_theorems.md)",
        ),
        _row(
            "eps lower bound, P-weighted L2 rule (sound)",
            None,
            "—",
            "—",
            do_w.eps_lower_bound,
            "sound only: sqrt(E (xi-x_q)^T P (xi-x_q)) contracts at e^{-kappa_hat tau/2} (docs/sound_theorems.md)",
            status="sound only",
        ),
        _row(
            "eps lower bound, best sound rule (auto)",
            None,
            "—",
            "—",
            do_a.eps_lower_bound,
            f"auto picks {do_a.theorem_label}",
            status="sound only",
        ),
        _row(
            "eta for eps = 0.085, best sound rule (auto, nearest successors)",
            None,
            "—",
            "—",
            do_a.eta_max if do_a.feasible else "infeasible",
            f"{do_a.theorem_label}: transition radius eta/2 + integration allowance, exact covering radius",
            status="sound only",
        ),
        _row(
            "eta for eps = 0.085 (Thm main_theorem2)",
            pub["eta"],
            dp_b.eta_max,
            "—",
            do_b.eta_max if do_b.feasible else "infeasible",
            "eta = eps(1 - sqrt(3 e^{-3 kappa})) - sqrt(h) = 0.003288; the grid uses this eta (609^2 points)",
        ),
        _row(
            "|X_q|",
            pub["n_states"],
            dp_b.n_states,
            "—",
            do_b.n_states if do_b.feasible else "infeasible",
            "the rounded 0.0033 would give 607^2 = 368449",
        ),
        _row("|U_q|", pub["n_inputs"], dp_b.n_inputs, "—", do_b.n_inputs),
        _row(
            "precision in simultaneous1/2 (eq bisim_cond200)",
            pub["precision_lemma6"],
            noise_free_precision(cp, tau, dp_b.eta_max, theorem="beta", convention="paper"),
            "—",
            noise_free_precision(co, tau, dp_b.eta_max, theorem="beta", convention="sound"),
            "paper reuses beta = 3 r e^{-kappa s} in first-moment form: 0.00469, printed 0.005; sound uses "
            "(beta_coef e^{-kappa tau})^{1/2}",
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
            "h(sigma, 0.01), Corollary corollary1",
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
            "NOTES section 3: valid, far tighter",
            status="derived",
        )
    )
    fi = bool(p["finite_inputs"])  # Remark remark5: the controller uses only U_q (explicit, the paper's choice)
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
            "eta = 0.01 admissible for eps = 1 (Thm main_theorem)",
            True,
            dp.feasible,
            f"{'yes' if ds.feasible else 'no'} (corollary1); {'yes' if de.feasible else 'no'} (exact)",
            do.feasible,
            "paper plugs h in as a first moment (E2); sound needs sqrt(h)",
        ),
        _row(
            "eps lower bound at tau = 0.01 (Thm main_theorem)",
            None,
            dp.eps_lower_bound,
            f"{ds.eps_lower_bound:.4g} (corollary1); {de.eps_lower_bound:.4g} (exact)",
            do.eps_lower_bound,
            status="derived",
        ),
        _row(
            "largest eta for eps = 1 (Thm main_theorem)",
            None,
            dp.eta_max,
            f"{max(ds.eta_max, 0):.4g} (corollary1); {de.eta_max:.4g} (exact)",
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
            status="sound only",
        ),
        _row(
            "largest eta for eps = 1, best sound rule (auto)",
            None,
            "—",
            "—",
            dauto.eta_max,
            f"auto picks {dauto.theorem_label}; {dauto.eta_max / 0.0243:.2f}x the 0.0243 of Thm main_theorem with "
            "successors='all'",
            status="sound only",
        ),
        _row(
            "Thm main_theorem2 needs tau >",
            pub["tau_min_beta"],
            math.log(kp.beta_coef) / kp.kappa,
            math.log(ks.beta_coef) / ks.kappa,
            math.log(ko.beta_coef) / ko.kappa,
            "paper prints 'tau < 0.026' (0.02653, truncated)",
            status=(
                "match" if math.floor(math.log(kp.beta_coef) / kp.kappa * 1000) / 1000 == pub["tau_min_beta"] else None
            ),
        ),
        _row("|X_q|", pub["n_states"], dp.n_states, ds.n_states, do.n_states),
        _row("|U_q|", pub["n_inputs"], dp.n_inputs, ds.n_inputs, do.n_inputs),
        _row(
            "precision in simultaneous (eqs bisim_cond10/bisim_cond0)",
            pub["precision_cor"],
            noise_free_precision(cp, tau, eta, theorem="lyapunov", convention="paper"),
            noise_free_precision(cs, tau, eta, theorem="lyapunov", convention="sound"),
            noise_free_precision(co, tau, eta, theorem="lyapunov", convention="sound"),
            "0.0797, printed 0.08; sound uses gamma_hat with the dual norm (E3)",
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
        out.append(Row(qty, pub, val, "—", sval, st, "; ".join(x for x in (note, snote) if x)))
    for qty, pub, val, _conv, note in smap.values():
        out.append(Row(qty, pub, None, "—", val, "sound only", note))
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
    """
    case = _cases.get_case(name)
    cp = _cases.paper_certificate(case)
    co = _cases.sound_certificate(case)
    if case.name == "pendulum":
        rows = _pendulum_rows(case, cp, co)
        notes = ("sound (printed P): the printed P fails (E5), so the sound convention has no certificate with it.",)
    else:
        cs = certify(case.system, 1, P=case.params["P"], finite_inputs=True)
        rows = _dc_rows(case, cp, cs, co)
        notes = ()
    rows += _guarantee_rows(case)
    return ReproductionTable(case=case.name, rows=tuple(rows), notes=notes)
