"""Monte Carlo estimates with Clopper--Pearson intervals of the guaranteed events on simulated closed loops,
and the check of a stated bound against them (:func:`empirical_check`), with the exit probability of the region
the bound's constants hold on (:func:`exit_estimate`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from stochabs_nb.core import coerce
from stochabs_nb.core.display import compact_repr, html_table
from stochabs_nb.core.paper import cite, cite_if_label
from stochabs_nb.guarantees._args import _nonneg, _prob
from stochabs_nb.guarantees.formulas import formula_satisfied, inflate_formula
from stochabs_nb.sets.boxes import as_set

__all__ = [
    "MCEstimate",
    "clopper_pearson",
    "mc_estimate",
    "empirical_tube",
    "empirical_min_inflation",
    "empirical_formula",
    "exit_estimate",
    "empirical_check",
    "empirical_lemma2",
]


@dataclass(frozen=True)
class MCEstimate:
    """Monte Carlo estimate ``k/n`` with a two-sided Clopper--Pearson interval ``[lo, hi]``.

    Attributes
    ----------
    k, n : int
        Successes and trials.
    p_hat : float
        ``k / n``.
    lo, hi : float
        The Clopper--Pearson interval.
    confidence : float

    References
    ----------
    Not from the paper: Monte Carlo estimation with the exact binomial (Clopper--Pearson) interval, computed from
    quantiles of ``scipy.stats.beta``; the paper's case studies report empirical averages only.
    """

    k: int
    n: int
    p_hat: float
    lo: float
    hi: float
    confidence: float

    @property
    def margin(self) -> float:
        """Confidence margin above the estimate, ``hi - p_hat``.

        ``p_hat >= bound - margin`` is ``bound <= hi``: the data do not reject (at level
        ``(1 - confidence)/2``) that the true probability is at least ``bound``.
        """
        return self.hi - self.p_hat

    def __repr__(self) -> str:
        return compact_repr(
            "MCEstimate", [("p_hat", self.p_hat), ("k", self.k), ("n", self.n), ("lo", self.lo), ("hi", self.hi)]
        )

    def _repr_html_(self) -> str:
        return html_table(
            "Monte Carlo estimate",
            [
                ("estimate k/n", f"{100 * self.p_hat:.2f} % ({self.k} of {self.n})"),
                (f"{100 * self.confidence:g} % interval", f"[{100 * self.lo:.2f} %, {100 * self.hi:.2f} %]"),
            ],
            note="Two-sided Clopper–Pearson interval (exact binomial); an estimate, not a bound.",
        )

    def consistent_with_lower_bound(self, bound: float) -> bool:
        """Whether a claimed lower bound on the probability is compatible with the estimate (``bound <= hi``).

        Parameters
        ----------
        bound : float
            The claimed lower bound.

        Returns
        -------
        bool
        """
        return bool(self.hi >= coerce.real("bound", bound, hint="bound is a probability."))

    def __str__(self) -> str:
        return (
            f"{100 * self.p_hat:.1f}% ({self.k}/{self.n}; {100 * self.confidence:g}% CP interval "
            f"[{100 * self.lo:.1f}%, {100 * self.hi:.1f}%])"
        )


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper--Pearson) two-sided interval for a binomial proportion (``scipy.stats.beta``).

    Parameters
    ----------
    k, n : int
        Successes and trials (``0 <= k <= n``, ``n > 0``).
    confidence : float
        In ``(0, 1)``.

    Returns
    -------
    (float, float)
        ``(lo, hi)``.

    Raises
    ------
    InputError
        If ``k`` or ``n`` is not an integer, ``k < 0``, ``n > 2^53``, or ``confidence`` is not strictly between 0 and 1.
    ValueError
        If ``n <= 0`` or ``k > n``.

    References
    ----------
    Not from the paper: C. J. Clopper and E. S. Pearson, "The use of confidence or fiducial limits illustrated in the
    case of the binomial", Biometrika 26 (1934), the exact interval from quantiles of ``scipy.stats.beta``.
    """
    from scipy.stats import beta  # lazy: scipy.stats is slow to import and only the Monte Carlo check needs it

    k = coerce.integer("k", k, low=0, high=2**53, hint="k is the number of successes.")
    n = coerce.integer("n", n, high=2**53, hint="n is the number of trials (> 0, at most 2^53).")
    if n <= 0 or not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n and n > 0, got k={k}, n={n}.")
    a = 1.0 - _prob(confidence, "confidence")
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def _outcomes(values, name: str) -> np.ndarray:
    """Boolean outcomes (a bool array, or integers 0/1); strings, None, NaN and other numbers refused by name."""
    if values is None or isinstance(values, (str, bytes)):
        raise coerce.InputError(f"{name} must be an array of booleans (one outcome per trial), got {values!r:.60}.")
    try:
        arr = np.asarray(values)
    except (ValueError, TypeError):
        raise coerce.InputError(f"{name} must be a rectangular array of booleans.") from None
    if arr.size == 0:
        raise coerce.InputError(f"{name} is empty: give at least one outcome (one boolean per trial).")
    if arr.dtype.kind == "b":
        return arr.ravel()
    if arr.dtype.kind in "iu" or (arr.dtype.kind == "f" and np.all(np.isfinite(arr))):
        if arr.size and not np.all((arr == 0) | (arr == 1)):
            raise coerce.InputError(f"{name} must hold booleans (or 0/1), got other values.")
        return arr.astype(bool).ravel()
    raise coerce.InputError(f"{name} must be an array of booleans (one outcome per trial), got dtype {arr.dtype}.")


def mc_estimate(successes, confidence: float = 0.95) -> MCEstimate:
    """The estimate ``k/n`` of a probability from boolean outcomes, with its Clopper--Pearson interval.

    Parameters
    ----------
    successes : array_like of bool
        One outcome per trial.
    confidence : float

    Returns
    -------
    MCEstimate

    Raises
    ------
    InputError
        If ``successes`` is empty, None, a string, or holds values other than booleans (or 0/1), or ``confidence`` is
        not strictly between 0 and 1.

    References
    ----------
    Not from the paper: Monte Carlo estimation with the exact binomial (Clopper--Pearson) interval, computed from
    quantiles of ``scipy.stats.beta``; the paper's case studies report empirical averages only.
    """
    s = _outcomes(successes, "successes")
    k, n = int(s.sum()), int(s.size)
    lo, hi = clopper_pearson(k, n, confidence)
    return MCEstimate(k, n, k / n, lo, hi, _prob(confidence, "confidence"))


def empirical_tube(sim, r: float, reference=None, confidence: float = 0.95) -> MCEstimate:
    """Monte Carlo estimate of ``P{sup_{0<=k<=N} ||xi(k tau) - X(k)||_inf <= r}``.

    ``reference`` defaults to the simulation's abstract run ``X(k)``; pass the noise-free run
    ``xi-bar(k tau)`` (an ``(N+1, n)`` array) to check the stochastic part of Theorem 5.8 (``lemma5``) / Theorem 5.10
    (``lemma6``) alone.

    Parameters
    ----------
    sim : Simulation
    r : float
        The tube's radius.
    reference : (N+1, n) array_like, optional
        The run the tube is around (default the abstract run).
    confidence : float

    Returns
    -------
    MCEstimate

    Raises
    ------
    InputError
        If ``r`` is negative or not finite, ``confidence`` is not strictly between 0 and 1, or ``reference`` is not a
        finite array of the simulation's ``(N+1, n)`` shape.

    References
    ----------
    Not from the paper: a Monte Carlo estimate (Clopper--Pearson interval) of the event that Theorem 5.10 (``lemma6``)
    and Theorem 5.8 (``lemma5``) bound, to check their numbers against simulated closed loops.
    """
    r = _nonneg(r, "r", "r is the tube's radius (a finite number >= 0).")
    _prob(confidence, "confidence")
    d = _distances(sim, reference)
    return mc_estimate(d <= r, confidence)


def _distances(sim, reference) -> np.ndarray:
    """``sup_k ||xi(k tau) - X(k)||_inf`` per path; ``reference`` checked against the samples' shape."""
    if reference is None:
        X = sim.abstract_points()
    else:
        X = coerce.real_array("reference", reference, hint="reference is an (N+1, n) run.")
    S = np.asarray(sim.samples)
    if X.shape != S.shape[1:] and X.shape != S.shape:
        raise coerce.InputError(
            f"reference must have shape {S.shape[1:]} (one state per sampling time), got {X.shape}."
        )
    return np.max(np.abs(S - (X[None] if X.ndim == 2 else X)), axis=-1).max(axis=1)


def empirical_min_inflation(sim, p: float, reference=None) -> float:
    """Smallest ``r`` with empirical ``P{sup_k ||xi(k tau) - X(k)|| <= r} >= p`` (the empirical ``p``-quantile).

    The Monte Carlo counterpart of :func:`lemma6_min_inflation` / :func:`lemma5_min_inflation`.

    Parameters
    ----------
    sim : Simulation
    p : float
        In ``(0, 1)``.
    reference : (N+1, n) array_like, optional
        As :func:`empirical_tube`.

    Returns
    -------
    float

    Raises
    ------
    InputError
        If ``p`` is not strictly between 0 and 1, or ``reference`` does not fit the simulation (as
        :func:`empirical_tube`).

    References
    ----------
    Not from the paper: the empirical quantile of ``sup_k ||xi(k tau) - X(k)||`` over simulated paths, the counterpart
    of the radius that Theorem 5.10 (``lemma6``) and Theorem 5.8 (``lemma5``) guarantee.
    """
    p = _prob(p)
    d = np.sort(_distances(sim, reference))
    return float(d[min(d.size - 1, int(math.ceil(p * d.size)) - 1)])


def empirical_formula(sim, spec: str, labels, r: float, confidence: float = 0.95) -> MCEstimate:
    """Monte Carlo estimate of the probability that the sampled closed-loop traces satisfy ``spec^r`` (LTLf).

    Parameters
    ----------
    sim : Simulation
    spec : str
    labels : mapping
        Proposition name -> region.
    r : float
        Inflation radius.
    confidence : float

    Returns
    -------
    MCEstimate

    Raises
    ------
    InputError
        If ``r`` is negative or not finite, ``confidence`` is not strictly between 0 and 1, ``spec`` is not a string,
        ``labels`` is not a mapping of names to regions, or the traces do not fit the regions.
    ValueError
        If the formula cannot be parsed (a :class:`~stochabs_nb.synthesis.spec.SpecError`), uses an operator without a
        finite-trace meaning, or a proposition without a region.

    References
    ----------
    Not from the paper: a Monte Carlo estimate (Clopper--Pearson interval) of the probability of the inflated formula
    ``phi^r`` (LTL on finite traces, :func:`~stochabs_nb.guarantees.formulas.formula_satisfied`).
    """
    r = _nonneg(r, "r", "r is the inflation radius (a finite number >= 0).")
    _prob(confidence, "confidence")
    return mc_estimate(formula_satisfied(spec, labels, sim.samples, r), confidence)


def exit_estimate(sim, region, confidence: float = 0.95, exits=None) -> tuple:
    """Monte Carlo estimate of the probability that a closed-loop path leaves ``region`` before ``N tau``.

    Parameters
    ----------
    sim : Simulation
        With fine paths (``store_fine=True``) the whole path is checked; without, only the sampling
        times (a lower estimate: paths may leave and come back between samples).
    region : Box or BoxUnion
        The set the guarantee's constants hold on (``D``, or the region of a supremum such as ``alpha``).
    confidence : float
        Of the Clopper--Pearson interval.
    exits : bool array, optional
        Precomputed per-path exit flags (e.g. :func:`stochabs_nb.simulation.domain_exits`), used instead
        of ``sim``; counted as fine-time exits.

    Returns
    -------
    (MCEstimate, str)
        The estimate and ``"fine time"`` or ``"sampling times only"``.

    Raises
    ------
    InputError
        If ``confidence`` is not strictly between 0 and 1, ``exits`` is not an array of booleans, ``region`` is not a
        set of states, or (without ``exits``) ``sim`` is not a Simulation.

    References
    ----------
    Not from the paper: a Monte Carlo estimate (Clopper--Pearson interval) of leaving the set that a guarantee's
    constants hold on; the paper qualifies its case studies' guarantees with "as long as we are interested in dynamics
    of Sigma on D" without estimating it (docs/sound_guarantees.md, section 3).
    """
    _prob(confidence, "confidence")
    if exits is not None:
        return mc_estimate(_outcomes(exits, "exits"), confidence), "fine time"
    reg = as_set(region, "region")
    if not (hasattr(sim, "paths") and hasattr(sim, "samples")):
        raise coerce.InputError(
            f"sim must be a Simulation (from stochabs_nb.simulate), got {type(sim).__name__}; or pass exits=."
        )
    if sim.paths is not None:
        return mc_estimate(sim.left_domain_between_samples(reg), confidence), "fine time"
    out = ~np.all(np.asarray(reg.contains(sim.samples, 1e-12)), axis=1)
    return mc_estimate(out, confidence), "sampling times only"


def empirical_check(
    sim,
    spec: str,
    labels,
    r: float,
    bound: float,
    confidence: float = 0.95,
    domain=None,
    *,
    region=None,
    region_name: Optional[str] = None,
    exits=None,
    conditional: bool = True,
    theorem: str = "lemma6",
) -> dict:
    """Monte Carlo estimates next to a bound, with a printable report.

    Parameters
    ----------
    sim : Simulation
    spec, labels : formula and its regions
    r : float
        Inflation radius of ``phi^r`` (positive atoms inflated, negated atoms eroded).
    bound : float
        The stated lower bound.
    confidence : float
    domain : Box or BoxUnion, optional
        ``D``: with fine paths, how many paths leave it between sampling times (``left_domain_fine``).
    region : optional
        The set the bound's constants hold on (default ``domain``); its exit probability is estimated
        (:func:`exit_estimate`) and quoted next to the bound.
    region_name : str, optional
        Its name in the report (default ``"D"``).
    exits : bool array, optional
        Precomputed fine-time exit flags (:func:`stochabs_nb.simulation.domain_exits`).
    conditional : bool
        Whether the bound is conditional on staying in ``region`` (the report words it so).
    theorem : str
        ``"lemma6"``: the report also gives ``bound - P(exit)``, what Theorem 5.10 (``lemma6``) gives without
        the assumption (Kushner's inequality up to the exit time), with the upper Clopper--Pearson end
        of the exit probability.

    Returns
    -------
    dict
        ``formula`` and ``tube`` (:class:`MCEstimate`), ``bound``, whether the abstract run's own finite
        prefix satisfies ``spec`` (the theorem transfers ``phi`` from the abstract run; on a finite
        horizon ``F G W`` needs the run to be in ``W`` at the last sample), ``flagged``, ``consistent``
        (the bound is at most the upper Clopper--Pearson end), ``exit`` (:class:`MCEstimate` or absent),
        ``unconditional_bound`` (Theorem 5.10 (``lemma6``) only) and ``report`` (text).

    Raises
    ------
    InputError
        If ``r`` is negative or not finite, ``bound`` is not in ``[0, 1]``, ``confidence`` is not strictly between 0 and
        1, ``theorem`` is not a string or None, ``conditional`` is not a boolean, or the formula and regions are refused
        as by :func:`empirical_formula`.
    ValueError
        If the formula cannot be parsed or uses a proposition without a region (as :func:`empirical_formula`).

    References
    ----------
    Not from the paper: Monte Carlo estimates (Clopper--Pearson intervals) next to a stated bound, e.g. of Theorem 5.10
    (``lemma6``); ``bound - P(exit)`` is Kushner's inequality up to the exit time (docs/sound_guarantees.md, section 3).
    """
    r = _nonneg(r, "r", "r is the inflation radius (a finite number >= 0).")
    bound = coerce.real("bound", bound, low=0.0, high=1.0, hint="bound is the stated probability lower bound.")
    _prob(confidence, "confidence")
    if theorem is not None and not isinstance(theorem, str):
        raise coerce.InputError(f"theorem must be a string (e.g. 'lemma6'), got {type(theorem).__name__}.")
    conditional = coerce.boolean("conditional", conditional)
    formula = empirical_formula(sim, spec, labels, r, confidence)
    out = {"formula": formula, "bound": float(bound), "flagged": int(np.sum(sim.flagged))}
    checked = cite_if_label(theorem) if theorem else "the bound"
    lines = [
        f"Monte Carlo check of {checked} ({sim.n_paths} paths, {sim.refinement}, "
        f"seed {sim.seed}), inflation radius r = {r:g}:"
    ]
    try:
        desc = inflate_formula(spec, labels, r).describe()
    except ValueError:
        desc = ""
    lines.append(
        f"  formula ({spec})^{r:g} on the sampling times {{0..{sim.horizon}}} tau"
        + (f" [{desc}]" if desc else "")
        + f": satisfied by {formula}"
    )
    rname = region_name or "D"
    cond_txt = f", if the paths stay in {rname}" if conditional else ""
    if sim.abstract_run is not None:
        tube = empirical_tube(sim, r, None, confidence)
        prefix_ok = bool(formula_satisfied(spec, labels, sim.abstract_run["points"], 0.0)[0])
        out.update(tube=tube, abstract_prefix_satisfies=prefix_ok)
        lines.append(
            f"  the abstract run X(k) satisfies {spec} on its finite prefix: {'yes' if prefix_ok else 'NO'} "
            "(the theorem transfers the formula from it)"
        )
        lines.append(f"  tube event sup_k ||xi(k tau) - X(k)|| <= {r:g} (what the bound is about): held by {tube}")
        est, what = tube, "the tube event"
    else:
        est, what = formula, "the formula"
    out["consistent"] = est.consistent_with_lower_bound(bound)
    verdict = "consistent (the data do not contradict the bound)" if out["consistent"] else "VIOLATED"
    lines.append(
        f"  compared: Monte Carlo estimate of {what} {100 * est.p_hat:.1f}% (upper {100 * confidence:g}% CP end "
        f"{100 * est.hi:.1f}%) against the bound >= {100 * bound:.1f}%{cond_txt} -> {verdict}"
    )
    if bound == 0.0:
        lines.append("  note: the bound is 0 (vacuous): nothing to check.")
    elif bound < 0.05:
        lines.append(
            f"  note: a bound of {100 * bound:.1f}% is too weak to test: almost any estimate is consistent with "
            "it; a larger radius or a finer abstraction gives a claim worth checking."
        )
    if sim.abstract_run is not None and 0 < bound < 1:
        q = empirical_min_inflation(sim, bound)
        out["empirical_min_inflation"] = q
        lines.append(
            f"  slack: the radius the bound uses is r = {r:g}; the empirical radius that {100 * bound:.1f}% of the "
            f"paths stay within is {q:.4g} ({q / r:.2g} r)" + (": the bound is conservative" if q < r else "")
        )
    reg = region if region is not None else domain
    if reg is not None and (exits is not None or sim.paths is not None or conditional):
        ex, how = exit_estimate(sim, reg, confidence, exits)
        out["exit"], out["exit_scope"] = ex, how
        lines.append(
            f"  leaving {rname} (where the constants hold): P[a path leaves {rname} before {sim.horizon} tau] ~ {ex} "
            f"({how}" + (": a lower estimate)" if how != "fine time" else ")")
        )
        if conditional and theorem == "lemma6":
            ub = max(0.0, float(bound) - ex.hi)
            out["unconditional_bound"] = ub
            lines.append(
                f"  without assuming the paths stay in {rname}: P >= bound - P(exit) >= {100 * ub:.1f}% "
                f"({cite('lemma6')} up to the exit time; upper CP end of the exit probability"
                + (", sampled exits only)" if how != "fine time" else ")")
            )
    if out["flagged"]:
        codes = np.asarray(getattr(sim, "flag_code", np.zeros(0)))
        steps = np.asarray(sim.flag_step)
        parts = []
        for code, text in (
            (1, "left D"),
            (2, "left the winning region"),
            (3, "rejected by the specification's automaton"),
            (4, "reached a non-finite state"),
        ):
            k = int(np.sum((steps >= 0) & (codes == code))) if codes.size else 0
            if k:
                parts.append(f"{k} {text}")
        if not parts:
            parts.append(f"{out['flagged']} flagged")
        lines.append(
            f"  at a sampling time (first event per path, of {sim.n_paths}): {', '.join(parts)}"
            + ("; 'left D' is the bounding box of D or off the grid" if any("left D" in x for x in parts) else "")
        )
    if domain is not None and sim.paths is not None:
        k = int(np.sum(sim.left_domain_between_samples(domain)))
        out["left_domain_fine"] = k
        lines.append(
            f"  {k} of {sim.n_paths} fine-time paths leave D at some time (constants 'on D' need the whole path in D)."
        )
    out["report"] = "\n".join(lines)
    return out


def empirical_lemma2(sim, region, e: float, confidence: float = 0.95) -> dict:
    """Monte Carlo check of Theorem 5.12 (``lemma2``): ``P{xi(k* tau) in W^e}`` at the first step ``k*`` the abstract
    run is in ``W``.

    Needs the abstract-run refinement (one deterministic abstract run, so ``k*`` is not random).

    Parameters
    ----------
    sim : Simulation
        With ``refinement="abstract-run"``.
    region : Box or BoxUnion
        ``W``.
    e : float
        The inflation of ``W``.
    confidence : float

    Returns
    -------
    dict
        ``{"step": k*, "estimate": MCEstimate}`` (both ``None`` when the run never visits ``W``).

    Raises
    ------
    ValueError
        If the simulation has no abstract run (``refinement`` other than ``'abstract-run'``).
    InputError
        If ``e`` is negative or not finite, ``confidence`` is not strictly between 0 and 1, or ``region`` is not a set
        of states.

    References
    ----------
    Not from the paper: a Monte Carlo estimate (Clopper--Pearson interval) of the event that Theorem 5.12 (``lemma2``)
    bounds, at the first step the abstract run visits ``W``.
    """
    if sim.abstract_run is None:
        raise ValueError(f"The check of {cite('lemma2')} needs refinement='abstract-run' (a fixed visiting time k*).")
    e = _nonneg(e, "e", "e is the inflation of W (a finite number >= 0).")
    _prob(confidence, "confidence")
    reg = as_set(region, "region")
    inside = np.asarray(reg.contains(sim.abstract_run["points"], 1e-12))
    if not inside.any():
        return {"step": None, "estimate": None}
    k = int(np.argmax(inside))
    hit = np.asarray(reg.inflate(e).contains(sim.samples[:, k], 1e-12))
    return {"step": k, "estimate": mc_estimate(hit, confidence)}
