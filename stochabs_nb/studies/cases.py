"""The paper's two case studies as data (its Section 6, Case Studies), and the cases of no paper.

:func:`pendulum` -- the noisy pendulum of Equation (6.1) (``example``) (nonlinear, q = 2,
"sequential target tracking" ``<>[]W1 & <>(W1 & <>W2)``);
:func:`dc_motor` -- the noisy DC motor of Equation (6.2) (``DCmotor``) (linear, q = 1,
"reach and stay while staying" ``<>[]W & []Z``);
:func:`room_temperature` -- a room-temperature network of no paper (the ARCH-COMP benchmark as in AMYTISS, adapted:
:mod:`stochabs_nb.studies.room_temperature`).

Each returns a :class:`Case`: the system, the paper's parameters (tau, eps, eta,
mu, q, P, ...) and the numbers the paper publishes.

Inputs: both studies use Remark 5.6 (``remark5``) (the controller only uses the finite ``U_q = [U]_mu``), so
``params["finite_inputs"]`` is True and :func:`paper_certificate` / :func:`sound_certificate` pass it to
``certify`` explicitly; their designs (and every claim built on them) then hold for inputs in ``U_q`` only.
(``certify``'s own default follows the input set: a box U is not finite.)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from stochabs_nb.core.coerce import InputError
from stochabs_nb.pipeline import Problem, register_case_resolver
from stochabs_nb.sets.boxes import Box
from stochabs_nb.systems import LinearSystem, NonlinearSystem

from stochabs_nb.studies.paper_grids import PAPER_GRIDS

__all__ = [
    "Case",
    "pendulum",
    "dc_motor",
    "room_temperature",
    "get_case",
    "CASE_NAMES",
    "paper_certificate",
    "sound_certificate",
    "paper_grid",
    "problem",
]


@dataclass(frozen=True)
class Case:
    """A case study: the system, the paper's parameters, specification and published numbers.

    Parameters
    ----------
    name : str
        ``"pendulum"`` or ``"dc-motor"`` (any name for a user's case).
    system : LinearSystem or NonlinearSystem
        The system.
    params : Mapping
        The paper's parameters (``q``, ``tau``, ``epsilon``, ``eta``, ``mu``, ``P``, ...).
    spec : str
        The specification (Spot LTL).
    labels : Mapping
        Proposition name -> region.
    x0 : ndarray
        The paper's initial state.
    published : Mapping
        The numbers the paper publishes.
    description : str
        One line.
    figures : tuple
        The paper's figures of the closed loop, as data for :func:`stochabs_nb.viz.plotting.write_case_figures`:
        ``(tag, kind, options)`` with ``kind`` ``"realizations"``, ``"rms_distance"`` or ``"mean_distance"``
        (empty: realisations and mean distances to all labels).
    printed_constants : Mapping
        The published constants :func:`paper_certificate` passes to ``certify`` with the printed ``P``
        (``kappa``/``rho`` or ``kappa_hat``).
    warm_settings : Mapping
        Coarse dashboard settings (``epsilon``, ``tau``) whose build is small (at most 200 000 states), for the
        Numba cache warm-up (:func:`stochabs_nb.viz.dashboard.warm`).
    source : str
        Where the model and its numbers come from (the citation; empty for the paper's own cases).

    References
    ----------
    The data of the paper's case studies (its Section 6): the pendulum of Equation (6.1) (``example``) and the DC
    motor of Equation (6.2) (``DCmotor``), with the closed-loop figures Figure 1 (``fig1``), Figure 2 (``fig3``),
    Figure 3 (``fig11``) and Figure 4 (``fig22``); a case of no paper names its source in ``source`` (the
    room-temperature network: the ARCH-COMP benchmark as in AMYTISS).
    """

    name: str
    system: Any
    params: Mapping[str, Any]
    spec: str
    labels: Mapping[str, Any]
    x0: np.ndarray
    published: Mapping[str, Any] = field(default_factory=dict)
    description: str = ""
    figures: tuple = ()
    printed_constants: Mapping[str, Any] = field(default_factory=dict)
    warm_settings: Mapping[str, Any] = field(default_factory=dict)
    source: str = ""

    def paper_certificate(self):
        """The paper's certificate of this case (:func:`paper_certificate`).

        Returns
        -------
        Certificate
            Made from the printed ``P`` and published constants.
        """
        return paper_certificate(self)


# --- pendulum ------------------------------------------------------------------------------------
G, LEN, MASS, FRIC = 9.8, 0.5, 0.6, 2.0
_A21 = G / LEN  # 19.6
_A22 = FRIC / MASS  # 10/3
_BU = 1.0 / (MASS * LEN**2)  # 20/3


def _pendulum_f(x, u):
    return np.array([x[1], -19.6 * np.sin(x[0]) - (10.0 / 3.0) * x[1] + (20.0 / 3.0) * u[0]])


def _pendulum_jac(x, u):
    return np.array([[0.0, 1.0], [-19.6 * np.cos(x[0]), -10.0 / 3.0]])


def pendulum() -> Case:
    """The noisy pendulum of Equation (6.1) (``example``) (q = 2, tau = 3, eps = 0.085, U = [-1.5, 1.5], mu = 0.5).

    ``d xi_1 = xi_2 dt + 0.03 xi_1 dW``, ``d xi_2 = (-(g/l) sin xi_1 - (k/m) xi_2 + u/(m l^2)) dt + 0.03 xi_2 dW``
    with one Brownian motion (p = 1, ``sigma_1 = 0.03 I``), ``D = [-1, 1]^2``.  The Jacobian
    enclosure over D uses ``cos xi_1 in [cos 1, 1]`` (rigorous: ``|xi_1| <= 1`` on D).

    Returns
    -------
    Case
        The system, the paper's parameters, specification, labels, ``x0`` and published numbers.

    References
    ----------
    Equation (6.1) (``example``) and the numbers the paper prints for it: ``P``, ``kappa = 0.7691`` and
    ``rho(r) = 8.76 r`` of Definition 3.2 (``delta_PISS_Lya``), the ``beta``/``gamma`` of Theorem 3.3 (``the_Lya``),
    the precision lower bounds 0.0778 of Theorem 5.3 (``main_theorem2``) and 0.4848 of Theorem 5.1
    (``main_theorem``), ``eta = 0.0033``, 370881 states and 7 inputs, the 0.31-inflation with probability 70 % of
    Theorem 5.10 (``lemma6``) and the 0.28-inflation of Theorem 5.12 (``lemma2``); Figure 1 (``fig1``) and
    Figure 2 (``fig3``) are its closed-loop figures.  The printed ``P`` fails the contraction condition over the
    Jacobian enclosure (errata E5, docs/errata.md).
    """
    D = Box([-1.0, -1.0], [1.0, 1.0])
    U = Box([-1.5], [1.5])
    jlo = np.array([[0.0, 1.0], [-_A21 * 1.0, -_A22]])
    jhi = np.array([[0.0, 1.0], [-_A21 * np.cos(1.0), -_A22]])
    sys = NonlinearSystem(
        _pendulum_f,
        n=2,
        m=1,
        U=U,
        D=D,
        sigmas=[0.03 * np.eye(2)],
        jacobian=_pendulum_jac,
        jacobian_bounds=(jlo, jhi),
        L_u=_BU,
        Z=0.03,
        name="pendulum",
        params={"g": G, "l": LEN, "m": MASS, "k": FRIC},
    )
    A_lin = np.array([[0.0, 1.0], [-_A21, -_A22]])
    params = MappingProxyType(
        dict(
            q=2,
            tau=3.0,
            epsilon=0.085,
            mu=0.5,
            finite_inputs=True,
            P=np.array([[1.5, 0.3], [0.3, 1.5]]),
            kappa=0.7691,
            rho_coef=8.76,
            V_scale="unscaled",
            eta=0.0033,
            eta_grid=0.003288,
            horizon_steps=9,
            A_lin=A_lin,
            B_lin=np.array([[0.0], [_BU]]),
            theorem="beta",
            h_method_paper="corollary1",
            h_norm_paper="2",
            inflation_lemma6=0.31,
            inflation_lemma2=0.28,
        )
    )
    published = MappingProxyType(
        {
            "alpha_lo": 1.2,
            "alpha_hi": 3.6,
            "kappa": 0.7691,
            "rho": 8.76,
            "beta_coef": 3.0,
            "gamma": 3.49,
            "gamma_hat": 7.2,
            "h": None,
            "eps_lb_beta": 0.0778,
            "eps_lb_lyapunov": 0.4848,
            "eta": 0.0033,
            "n_states": 370881,
            "n_inputs": 7,
            "abstraction_time_s": 17278.0,
            "synthesis_time_s": 3.02,
            "precision_lemma6": 0.005,
            "alpha_lemma6": 0.0032,
            "inflation_lemma6": 0.31,
            "prob_lemma6": 0.70,
            "inflation_lemma2": 0.28,
            "prob_lemma2": 0.70,
        }
    )
    W1 = Box([0.48, -1.0], [0.58, 1.0])
    W2 = Box([-0.58, -1.0], [-0.48, 1.0])
    return Case(
        name="pendulum",
        system=sys,
        params=params,
        spec="F G W1 & F (W1 & F W2)",
        labels=MappingProxyType({"W1": W1, "W2": W2}),
        x0=np.array([0.0, 0.0]),
        published=published,
        description="Noisy pendulum (nonlinear, 2nd moment), sequential target tracking <>[]W1 & <>(W1 & <>W2).",
        figures=(
            ("fig1", "realizations", MappingProxyType({"layout": "vertical", "regions": True, "domain": True})),
            ("fig3", "rms_distance", MappingProxyType({})),
        ),
        printed_constants=MappingProxyType({"kappa": params["kappa"], "rho": params["rho_coef"]}),
        warm_settings=MappingProxyType({"epsilon": 0.15}),
    )


# --- DC motor ------------------------------------------------------------------------------------
B_DAMP, J_INERTIA, K_EMF, L_IND, R_RES = 1e-4, 25e-5, 5e-2, 3e-4, 0.5


def dc_motor() -> Case:
    """The noisy DC motor of Equation (6.2) (``DCmotor``) (linear, q = 1, tau = 0.01, eps = 1, eta = 0.01, mu = 0.1).

    ``A = [[-b/J, K/J], [-K/L, -R/L]]``, ``B = [0; 1/L]``, ``sigma_1 = diag(0.15, 0)``,
    ``sigma_2 = diag(0, 0.15)`` (p = 2), ``D = [-5, 5]^2``, ``U = [-0.5, 0.5]``.

    Returns
    -------
    Case
        The system, the paper's parameters, specification, labels, ``x0`` and published numbers.

    References
    ----------
    Equation (6.2) (``DCmotor``) and the numbers the paper prints for it: ``P`` and ``kappa_hat = 40`` of
    Equation (3.8) (``LMI``), ``eta = 0.01`` from Theorem 5.1 (``main_theorem``) for ``eps = 1``, ``tau < 0.026``
    where Theorem 5.3 (``main_theorem2``) does not apply, 1002001 states and 11 inputs, the probabilities 79 % of
    Theorem 5.8 (``lemma5``) and 70 % of Theorem 5.10 (``lemma6``) with ``alpha = 0.6917``; Figure 3 (``fig11``)
    and Figure 4 (``fig22``) are its closed-loop figures.  The published numbers rest on errata E1-E3 and E7
    (docs/errata.md).
    """
    A = np.array([[-B_DAMP / J_INERTIA, K_EMF / J_INERTIA], [-K_EMF / L_IND, -R_RES / L_IND]])
    B = np.array([[0.0], [1.0 / L_IND]])
    sigmas = [np.diag([0.15, 0.0]), np.diag([0.0, 0.15])]
    sys = LinearSystem(A, B, sigmas, U=Box([-0.5], [0.5]), D=Box([-5.0, -5.0], [5.0, 5.0]), name="dc-motor")
    params = MappingProxyType(
        dict(
            q=1,
            tau=0.01,
            epsilon=1.0,
            eta=0.01,
            mu=0.1,
            finite_inputs=True,
            P=np.array([[1.2201, 0.2224], [0.2224, 1.2248]]),
            kappa_hat=40.0,
            V_scale="lemma",
            theorem="lyapunov",
            h_method_paper="corollary1",
            h_norm_paper="inf",
            horizon_steps=100,
            inflation=1.0,
        )
    )
    published = MappingProxyType(
        {
            "kappa_hat": 40.0,
            "eta": 0.01,
            "tau_min_beta": 0.026,
            "n_states": 1002001,
            "n_inputs": 11,
            "abstraction_time_s": 148.092,
            "synthesis_time_s": 3.88,
            "precision_cor": 0.08,
            "prob_lemma5": 0.79,
            "alpha_lemma6": 0.6917,
            "prob_lemma6": 0.70,
            "inflation": 1.0,
        }
    )
    W = Box([4.5, -0.25], [5.0, 0.25])
    Zs = Box([-5.0, -0.25], [5.0, 0.25])
    return Case(
        name="dc-motor",
        system=sys,
        params=params,
        spec="F G W & G Z",
        labels=MappingProxyType({"W": W, "Z": Zs}),
        x0=np.array([-5.0, 0.0]),
        published=published,
        description="Noisy DC motor (linear, 1st moment), reach and stay while staying <>[]W & []Z.",
        figures=(
            ("fig11", "realizations", MappingProxyType({"layout": "horizontal", "regions": True, "domain": True})),
            ("fig22", "mean_distance", MappingProxyType({})),
        ),
        printed_constants=MappingProxyType({"kappa_hat": params["kappa_hat"]}),
        warm_settings=MappingProxyType({"epsilon": 0.6, "tau": 0.01}),
    )


def room_temperature(n_rooms: int = 4) -> Case:
    """The room-temperature network (4 or 5 rooms; :func:`stochabs_nb.studies.room_temperature.room_temperature`).

    Parameters
    ----------
    n_rooms : int
        4 (default) or 5.

    Returns
    -------
    Case
        The system (adapted from the ARCH-COMP/AMYTISS benchmark, cited in ``source``), its parameters,
        specification ``G C & F G W``, labels and ``x0``; no published numbers.

    Raises
    ------
    InputError
        When ``n_rooms`` is not the integer 4 or 5.

    References
    ----------
    Not from the paper: the room-temperature network of the ARCH-COMP stochastic-models benchmark as shipped with
    AMYTISS (Lavaei, Khaled, Soudjani, Zamani, HSCC 2020), adapted to the paper's class of linear SDEs with
    multiplicative noise (the adaptations: :mod:`stochabs_nb.studies.room_temperature`).
    """
    from stochabs_nb.studies.room_temperature import room_temperature as _room_temperature

    return _room_temperature(n_rooms)


CASE_NAMES = ("pendulum", "dc-motor", "room-temperature")


def get_case(name: str) -> Case:
    """Case by name.

    Parameters
    ----------
    name : str
        ``"pendulum"``, ``"dc-motor"`` (also ``"dc_motor"``, ``"dcmotor"``, ``"motor"``) or
        ``"room-temperature"`` (also ``"room_temperature"``, ``"rooms"``).

    Returns
    -------
    Case
        A fresh case object.

    Raises
    ------
    InputError
        When ``name`` is not a string or names no case (the message lists :data:`CASE_NAMES`).

    References
    ----------
    Not from the paper: a lookup by the toolkit's case names (those of the command line); the cases it returns are
    those of :func:`pendulum` (Equation (6.1) (``example``)), :func:`dc_motor` (Equation (6.2) (``DCmotor``)) and
    :func:`room_temperature` (no paper).
    """
    if not isinstance(name, str):
        raise InputError(f"case name must be a string, one of {', '.join(CASE_NAMES)}; got {type(name).__name__}.")
    key = name.strip().lower().replace("_", "-")
    if key == "pendulum":
        return pendulum()
    if key in ("dc-motor", "dcmotor", "motor"):
        return dc_motor()
    if key in ("room-temperature", "roomtemperature", "rooms"):
        return room_temperature()
    raise InputError(f"Unknown case {name!r}; choose one of {', '.join(CASE_NAMES)}.")


def _check_case(case, who: str, need=("system", "params")) -> None:
    """Refuse an object that is not a case (a :class:`Case` or an object with ``need``), naming ``who``."""
    if not isinstance(case, Case) and not all(hasattr(case, a) for a in need):
        raise InputError(
            f"{who}: case must be a Case (e.g. stochabs_nb.studies.cases.get_case('dc-motor')), got "
            f"{type(case).__name__}."
        )


def paper_certificate(case: Case):
    """The paper's certificate for the case: its printed P and published constants (paper convention).

    Pendulum: ``V = (x-x')^T P (x-x')`` with kappa = 0.7691 and rho = 8.76 r taken as given (the printed P
    does not satisfy the contraction LMI).  DC motor: the printed P with kappa_hat = 40 (the LMI
    holds only with 39.998 for the rounded P).  Made with ``finite_inputs=True`` (Remark 5.6 (``remark5``), as the
    paper).
    The published constants are the case's ``printed_constants``.

    Parameters
    ----------
    case : Case
        The case study.

    Returns
    -------
    Certificate
        The certificate of the printed ``P``.

    Raises
    ------
    InputError
        When ``case`` is not a case, or a case of no paper (no printed ``P`` in its ``params``: use
        :func:`sound_certificate`).
    ValueError
        From :func:`~stochabs_nb.analysis.certificates.certify` when the printed ``P`` is not positive definite or
        of the wrong shape (never for the paper's two cases).

    References
    ----------
    The certificates the paper prints in its Section 6: for Equation (6.1) (``example``) the ``V`` of
    Definition 3.2 (``delta_PISS_Lya``) with the printed ``P``, ``kappa`` and ``rho`` taken as given (errata E5,
    docs/errata.md: that ``P`` fails the condition); for Equation (6.2) (``DCmotor``) the ``P`` and
    ``kappa_hat = 40`` of Equation (3.8) (``LMI``), the ``V`` of Equation (3.5) (``V``); finite inputs as in
    Remark 5.6 (``remark5``).
    """
    from stochabs_nb.analysis.certificates import certify  # lazy: `import stochabs_nb` loads this module

    _check_case(case, "paper_certificate")
    p = case.params
    if "P" not in p:
        raise InputError(
            f"paper_certificate: case {getattr(case, 'name', '?')!r} has no printed P (a case of no paper); use "
            "sound_certificate(case) for the toolkit's own certificate."
        )
    kw = dict(getattr(case, "printed_constants", None) or {})
    return certify(case.system, p["q"], P=p["P"], V_scale=p["V_scale"], finite_inputs=p["finite_inputs"], **kw)


def sound_certificate(case: Case, **kw):
    """The toolkit's own certificate for the case (SDP search, best-conditioned P near the best rate).

    Made with ``finite_inputs=True`` for the paper's cases (Remark 5.6 (``remark5``), as the paper; the case's
    ``params["finite_inputs"]``): its designs cover inputs in ``U_q`` only.

    Parameters
    ----------
    case : Case
        The case study.
    **kw
        Further keywords of :func:`stochabs_nb.analysis.certificates.certify`.

    Returns
    -------
    Certificate
        The toolkit's certificate.

    Raises
    ------
    InputError
        When ``case`` is not a case.
    CertificateError
        When no quadratic ``P`` certifies the system (not delta-ISS-M_q on ``D``).
    SolverFailure
        When the SDP solver fails (a numerical problem, not a proof that no certificate exists).
    ValueError
        For keywords :func:`~stochabs_nb.analysis.certificates.certify` refuses.
    TypeError
        For a keyword it does not take (or one this function sets: ``V_scale``, ``finite_inputs``).

    References
    ----------
    A ``V`` of Definition 3.2 (``delta_PISS_Lya``) of the form Equation (3.5) (``V``), found as an SDP: the LMI
    Equation (3.8) (``LMI``) of Corollary 3.5 (``corollary``) for a linear system, the matrix inequality
    Equation (3.9) (``contraction``) over the Jacobian enclosure on ``D`` for a nonlinear one; the sound
    convention's constants (errata E1-E8, docs/errata.md).
    """
    from stochabs_nb.analysis.certificates import certify  # lazy: `import stochabs_nb` loads this module

    _check_case(case, "sound_certificate")
    p = case.params
    return certify(case.system, p["q"], V_scale=p["V_scale"], finite_inputs=p["finite_inputs"], **kw)


def paper_grid(case: Case) -> dict:
    """The paper's grid ``{"tau", "eta", "mu"}`` of a case (its parameters where the paper gives none).

    A case of no paper (e.g. ``"room-temperature"``): its default grid ``params["tau"]``, ``params["eta"]``,
    ``params["mu"]``.

    Parameters
    ----------
    case : Case
        The case study.

    Returns
    -------
    dict
        ``tau``, ``eta`` and ``mu`` (a fresh dict the caller may change).

    Raises
    ------
    InputError
        When ``case`` is not a case (an object with ``name`` and ``params``).
    KeyError
        When a case of no paper lacks ``params["tau"]`` or ``params["eta"]``.

    References
    ----------
    The grids of the paper's Section 6: ``tau = 3``, ``[U]_0.5`` for Equation (6.1) (``example``) with the ``eta``
    its 370881 states imply (0.003288; the printed 0.0033 would give 607^2 states), ``tau = 0.01``, ``eta = 0.01``,
    ``[U]_0.1`` for Equation (6.2) (``DCmotor``); the abstraction of Equation (5.1) (``T2``) is built on them.
    """
    _check_case(case, "paper_grid", need=("name", "params"))
    return dict(
        PAPER_GRIDS.get(case.name, {"tau": case.params["tau"], "eta": case.params["eta"], "mu": case.params.get("mu")})
    )


def problem(case, *, grid: str = "paper", **changes) -> Problem:
    """The case study as a :class:`~stochabs_nb.pipeline.Problem` (its system, specification, labels, ``x0``).

    Parameters
    ----------
    case : Case or str
        The case study or its name.
    grid : {"paper", "design"}
        ``"paper"``: the model is built on the paper's grid (:func:`paper_grid`; no design) -- for a case of no
        paper (not in the paper's grids, with ``params["epsilon"]``): its default grid with its ``epsilon``, so the
        design checks that the grid's ``eta`` is admissible and the guarantees follow; ``"design"``: the
        paper's ``tau``, ``epsilon`` and ``mu`` with the toolkit's own certificate (``finite_inputs`` as the case)
        and the largest admissible ``eta``.
    **changes
        Any field of :class:`~stochabs_nb.pipeline.Problem` (e.g. ``eta``, ``successors``, ``abstract_kwargs``,
        ``spec``, ``inflation``).

    Returns
    -------
    Problem
        The problem.

    Raises
    ------
    InputError
        When ``case`` is neither a :class:`Case` nor a case name (or names no case), ``grid`` is neither
        ``"paper"`` nor ``"design"``, or :class:`~stochabs_nb.pipeline.Problem` refuses a value of ``changes``
        (e.g. ``eta <= 0``).
    TypeError
        For a keyword that is not a field of :class:`~stochabs_nb.pipeline.Problem`.

    References
    ----------
    The case studies of the paper's Section 6 (Equation (6.1) (``example``), Equation (6.2) (``DCmotor``)) as a
    pipeline problem: the symbolic model of Equation (5.1) (``T2``) on the paper's grid, or a design by
    Theorem 5.1 (``main_theorem``) / Theorem 5.3 (``main_theorem2``) and the toolkit's sound rules (errata E1-E8,
    docs/errata.md).
    """
    case = get_case(case) if isinstance(case, str) else case
    if not isinstance(case, Case):
        raise InputError(f"case must be a Case or a case name ({', '.join(CASE_NAMES)}), got {type(case).__name__}.")
    p = case.params
    base = dict(
        system=case.system,
        q=int(p["q"]),
        spec=case.spec,
        labels=dict(case.labels),
        x0=case.x0,
        horizon=int(p.get("horizon_steps", 10)),
    )
    if grid == "paper":
        base.update(paper_grid(case))
        if case.name not in PAPER_GRIDS and p.get("epsilon") is not None:
            base.update(
                epsilon=float(p["epsilon"]),
                theorem=str(p.get("theorem", "auto")),
                certify_kwargs={"V_scale": p["V_scale"], "finite_inputs": p["finite_inputs"]},
                finite_inputs=p.get("finite_inputs"),
            )
            if p.get("inflation") is not None:
                base["inflation"] = float(p["inflation"])
    elif grid == "design":
        base.update(
            tau=float(p["tau"]),
            epsilon=float(p["epsilon"]),
            mu=p.get("mu"),
            certify_kwargs={"V_scale": p["V_scale"], "finite_inputs": p["finite_inputs"]},
            finite_inputs=p.get("finite_inputs"),
        )
        infl = p.get("inflation", p.get("inflation_lemma2"))
        if infl is not None:
            base["inflation"] = float(infl)
    else:
        raise InputError(f"grid must be 'paper' or 'design', got {grid!r}.")
    base.update(changes)
    return Problem(**base)


register_case_resolver(get_case, CASE_NAMES)
