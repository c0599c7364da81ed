"""The dashboard's entry points: :func:`dashboard` (from a system or a case study), :func:`warm` (fill the caches
once per case study) and :func:`main` (``python -m stochabs_nb.viz.dashboard --warm``)."""

from __future__ import annotations

import argparse
import html
import re
import sys
import time

from stochabs_nb.pipeline import case_names, resolve_case
from stochabs_nb.viz.dashboard.params import GUARANTEE_POINTS
from stochabs_nb.viz.dashboard.state import initial_setting
from stochabs_nb.viz.dashboard.view import Dashboard, _w

__all__ = ["dashboard", "warm"]

#: The largest warm setting :func:`warm` builds (a case's ``warm_settings`` are chosen below it).
WARM_MAX_STATES = 200_000


def dashboard(
    system=None,
    cert=None,
    *,
    case=None,
    spec=None,
    labels=None,
    x0=None,
    epsilon=None,
    tau=None,
    eta=None,
    mu=None,
    q=None,
    theorem=None,
    h_method=None,
    norm="inf",
    certificate="own",
    convention="sound",
    finite_inputs=None,
    inflation=None,
    horizon=None,
    debounce_s=0.3,
    curve_points=40,
    n_paths=20,
    certify_kwargs=None,
    max_states=5_000_000,
    guarantee_points=GUARANTEE_POINTS,
) -> Dashboard:
    """The interactive design dashboard: tune ``epsilon, tau, eta, mu`` and see bounds, sizes and guarantees.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem, optional
        The system (default: ``case.system``).
    cert : Certificate, optional
        Its certificate; computed once per ``q`` with :func:`stochabs_nb.certificates.certify` when omitted.
    case : Case or str, optional
        A case study (``"dc-motor"``, ``"pendulum"`` or a :class:`~stochabs_nb.cases.Case`): supplies the
        system, the specification, labels, ``x0`` and the paper's ``tau``, ``epsilon``, ``mu``, ``q``.
    spec, labels, x0
        Specification (Spot LTL), its regions and an initial state for the "Build and synthesise" button.
    epsilon, tau, eta, mu, q, theorem, h_method, norm, certificate, convention, finite_inputs, inflation, horizon
        Initial values of the controls (see :class:`Params`); ``certificate="printed"`` (with a case) starts
        from the paper's printed P and published constants (the case's ``paper_certificate``).
        ``eta=None`` selects "largest admissible";
        ``theorem=None`` picks ``"auto"`` in the sound convention (the applicable rule with the largest eta;
        Theorem `main_theorem` is refused there for q = 2) and, in the paper convention, the theorem with the
        smaller lower bound on ``epsilon`` at ``tau``.  ``finite_inputs=None`` takes the case's value (True for
        the case studies, Remark `remark5`), else the design module's default (the certificate's explicit
        choice, else True for a FiniteSet U and False for a box).
    debounce_s : float
        Delay before the plots follow a control change (0: synchronously).
    curve_points : int
        Number of ``tau`` values of the lower-bound plot.
    n_paths : int
        Closed-loop realisations drawn after a build.
    certify_kwargs : dict, optional
        Passed to ``certify`` (e.g. ``{"P": case.params["P"]}`` to try the paper's printed matrix).
    max_states : int
        The button refuses to build larger abstractions.
    guarantee_points : int
        Number of radii of the guarantee plot (:func:`~.state.guarantee_curve`).

    Returns
    -------
    Dashboard
        An ``ipywidgets.VBox``; ``.controls`` and ``.readouts`` give the widgets by name, ``.state`` the last
        read-outs (:func:`compute_readouts`).

    Raises
    ------
    ImportError
        Without ipywidgets.
    ValueError
        As :func:`~.state.initial_setting`: no system and no case, an unknown case name, a non-positive ``epsilon``
        or ``tau``, an unknown theorem, convention, certificate source or norm, ``q`` not 1 or 2,
        ``certificate="printed"`` without a printed ``P``, or an ``h_method`` that does not apply.  A setting the
        design module rejects is not raised: the read-outs say it.

    References
    ----------
    Theorem 5.1 (``main_theorem``) and Theorem 5.3 (``main_theorem2``): the quantisation ``(tau, eta, mu)`` for a
    precision ``epsilon`` (Equation (5.5) (``lower_bound``): the lower bound on ``epsilon``); Theorem 5.12
    (``lemma2``) and Theorem 5.10 (``lemma6``): the guarantees of the inflated formula; see :class:`Dashboard`.
    """
    if _w is None:  # pragma: no cover
        raise ImportError("The dashboard needs ipywidgets >= 8 (pip install ipywidgets).")
    st = initial_setting(
        system,
        cert,
        case=case,
        spec=spec,
        labels=labels,
        x0=x0,
        epsilon=epsilon,
        tau=tau,
        eta=eta,
        mu=mu,
        q=q,
        theorem=theorem,
        h_method=h_method,
        norm=norm,
        certificate=certificate,
        convention=convention,
        finite_inputs=finite_inputs,
        inflation=inflation,
        horizon=horizon,
        certify_kwargs=certify_kwargs,
    )
    return Dashboard(
        st.system,
        cert,
        spec=st.spec,
        labels=st.labels,
        x0=st.x0,
        params=st.params,
        debounce_s=debounce_s,
        curve_points=curve_points,
        n_paths=n_paths,
        certify_kwargs=certify_kwargs,
        max_states=max_states,
        certificates=st.certificates,
        guarantee_points=guarantee_points,
    )


def warm(cases=None) -> float:
    """Exercise the dashboard once per case study, including a small build (abstraction, synthesis, simulation),
    so that Numba's on-disk cache holds the compiled kernels (binder/postBuild).

    Parameters
    ----------
    cases : sequence of str or case objects, optional
        The case studies (default: every registered one, :func:`stochabs_nb.pipeline.case_names`); each case's
        ``warm_settings`` give its coarse setting.

    Returns
    -------
    float
        Seconds it took.

    Raises
    ------
    ValueError
        For an unknown case name (:func:`stochabs_nb.pipeline.resolve_case`) or a case whose warm settings the
        dashboard refuses (:func:`dashboard`).
    RuntimeError
        When a case's warm setting is not feasible, cannot be built (more than ``WARM_MAX_STATES`` states, an
        empty grid, no specification), its build fails or its ``x0`` is not winning (nothing simulated, so the
        simulation kernels are not compiled): a warm-up that compiles only part of the kernels must fail
        (binder/postBuild), not leave every session to compile the kernels.  The message names each case and why.

    References
    ----------
    Not from the paper: Numba's on-disk cache (``cache=True`` kernels, ``NUMBA_CACHE_DIR``) and the certificate
    cache (:mod:`.certstore`), filled once so that a fresh kernel starts faster.
    """
    t0 = time.perf_counter()
    failures = []
    for c in case_names() if cases is None else cases:
        cs = resolve_case(c)
        d = dashboard(case=cs, debounce_s=0, curve_points=8, **dict(getattr(cs, "warm_settings", {}) or {}))
        name = getattr(cs, "name", str(c))
        r = d.state
        if not (r.get("ok") and r.get("feasible")):
            why = r.get("error") or r.get("eta_explanation") or r.get("message") or "not feasible"
            failures.append(f"{name}: the warm setting is not feasible ({_plain(why)})")
            continue
        n_states = int(r.get("n_states") or 0)
        if n_states > WARM_MAX_STATES:
            failures.append(
                f"{name}: the warm setting has {n_states:,} states, more than the warm-up's {WARM_MAX_STATES:,} "
                "(choose a coarser warm_settings)"
            )
            continue
        reason = d.unbuildable_reason(r)
        if reason:
            failures.append(f"{name}: cannot build the warm setting ({reason})")
            continue
        res = d.build(n_paths=2)
        if res is None:
            failures.append(f"{name}: {_plain(d.build_out.value)}")
        elif res.simulation is None:  # the simulation kernels (the longest compilation) would not be cached
            why = (
                "the case has no x0"
                if getattr(cs, "x0", None) is None
                else f"x0 is not winning at the warm setting ({res.n_winning:,} of {n_states:,} states win)"
            )
            failures.append(
                f"{name}: {why}, so nothing was simulated (choose warm_settings whose winning region holds x0)"
            )
    if failures:
        raise RuntimeError("dashboard warm-up failed: " + "; ".join(failures))
    return time.perf_counter() - t0


def _plain(text) -> str:
    """One line of plain text from a read-out's HTML (tags dropped, entities decoded, whitespace collapsed)."""
    return " ".join(html.unescape(re.sub(r"<[^>]+>", " ", str(text))).split())


def main(argv=None) -> int:
    """``python -m stochabs_nb.viz.dashboard --warm``: fill the Numba cache (binder/postBuild).

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status: 0, or 1 when the warm-up failed (its message on stderr).
    """
    ap = argparse.ArgumentParser(
        prog="python -m stochabs_nb.viz.dashboard", description="stochabs_nb dashboard helpers"
    )
    ap.add_argument("--warm", action="store_true", help="fill the Numba cache by opening both case dashboards")
    a = ap.parse_args(argv)
    if a.warm:
        try:
            dt = warm()
        except RuntimeError as exc:  # one line on stderr and a non-zero status: binder/postBuild fails
            print(f"error: {exc}", file=sys.stderr)
            return 1
        print(f"dashboard warm-up done in {dt:.1f} s")
    return 0
