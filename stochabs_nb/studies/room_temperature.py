"""A room-temperature network as a case study: 4 (or 5) rooms on a ring, one heater each, multiplicative noise.

The source is the room-temperature network of the ARCH-COMP stochastic-models category as shipped with AMYTISS:
A. Lavaei, M. Khaled, S. Soudjani, M. Zamani, "AMYTISS: Parallelized Automated Controller Synthesis for Large-Scale
Stochastic Systems", HSCC 2020, in its ARCH-COMP artifact ``examples/arch21_artifact/roomtemp3/roomtemp3.cfg`` of
https://github.com/mkhaled87/pFaces-AMYTISS (block ``post_dynamics``, also ``examples/arch20_artifact/roomtemp3/
sys_post.m``): the discrete-time model

    T_i(k+1) = (1 - 2 eta_c - beta - gamma u_i) T_i + eta_c (T_{i-1} + T_{i+1}) + gamma T_h u_i + beta T_e

with conduction ``eta_c = 0.20``, loss to the ambient ``beta = 0.022``, heater gain ``gamma = 0.05``,
``T_h = 50`` degC (heater), ``T_e = -1`` degC (ambient), heater input ``u_i in [0, 1]`` and additive Gaussian noise
of covariance ``0.02 I`` per step (``inv_covariance_matrix = "50,50,50"``).  That network has 3 rooms, all
neighbours of each other; here the rooms sit on a ring (the circular building of Meyer, Girard and Witrant), room
``i`` next to rooms ``i - 1`` and ``i + 1``.

What is adapted, and why (the claims of the pipeline are about this adapted model):

1. **Continuous time.**  The benchmark's map is the forward-Euler step (step 1) of
   ``dT_i/dt = eta_c (T_{i-1} + T_{i+1} - 2 T_i) + beta (T_e - T_i) + gamma (T_h - T_i) u_i``; the paper's class
   is continuous-time SDEs, so the rates are read per unit time, one time unit = one step of the benchmark.
2. **Linear heater.**  The heater's heat flow ``gamma (T_h - T_i) u_i`` is taken at the reference
   ``T_ref = 20`` degC, ``gamma (T_h - T_ref) u_i = 1.5 u_i`` (the error is ``gamma |T_i - T_ref| u_i <= 0.05 *
   2.5 * 0.33 ~ 0.04`` degC per time unit on D), so that the drift is linear (the class of Corollary 3.5
   (``corollary``)).
3. **Coordinates.**  The state is ``x_i = T_i - T_ref``; the constant loss ``beta (T_e - T_ref)`` is cancelled by the
   balance duty ``u_bal = beta (T_ref - T_e) / (gamma (T_h - T_ref)) = 0.308`` of every heater, and the input is
   the deviation ``v_i = u_i - u_bal``, so ``dx = (A x + B v) dt`` exactly, with ``A = eta_c L - beta I`` (``L``
   the ring's graph Laplacian, negated) and ``B = gamma (T_h - T_ref) I``.
4. **Finite inputs.**  Each heater has two power levels, ``u_i in {u_bal - delta, u_bal + delta}`` with
   ``delta = 0.015`` (duty 0.293 or 0.323): ``U = {-delta, +delta}^n``, 16 inputs for 4 rooms (Remark 5.6
   (``remark5``)).  The benchmark's full on/off (``u_i in {0, 1}``) moves a room by up to ~10 degC in one
   sampling period of ``tau = 20``; the comfort band W is 1.5 degC wide (19.25 to 20.75 degC).
5. **Multiplicative noise.**  The paper's class needs ``sigma(x)`` linear in ``x`` (Corollary 3.5 (``corollary``));
   the benchmark's additive noise is replaced by ``sigma x_i dW_i`` in each room (``p = n`` Brownian motions,
   ``sigma_i = sigma e_i e_i^T``, ``sigma = 0.005``): an uncertain exchange with the surroundings, proportional to
   the deviation from the reference.  Its size is chosen so that the sound design is feasible on a grid that fits
   in process: the smallest certifiable epsilon grows linearly with sigma (0.122, 0.244, 0.492 degC for sigma =
   0.005, 0.01, 0.02 at tau = 20) and the grid for epsilon = 0.75 has 23^4, 27^4, 55^4 states.  The benchmark's
   noise, standard deviation 0.14 per step, is larger than ``sigma |x| <= 0.0125`` here.

Specification: stay in the comfort region ``C`` (18--22 degC in every room) and reach and keep the band ``W``
(19.25--20.75 degC): ``G C & F G W`` (Spot syntax).
"""

from __future__ import annotations

import itertools
from types import MappingProxyType

import numpy as np

from stochabs_nb.core.coerce import integer, real
from stochabs_nb.sets.boxes import Box, FiniteSet
from stochabs_nb.systems import LinearSystem

__all__ = [
    "SOURCE",
    "ROOM_PARAMETERS",
    "room_temperature",
    "ring_drift",
    "room_temperature_system",
    "balance_duty",
]

#: The citation of the benchmark the numbers come from.
SOURCE = (
    "A. Lavaei, M. Khaled, S. Soudjani, M. Zamani, 'AMYTISS: Parallelized Automated Controller Synthesis for "
    "Large-Scale Stochastic Systems', HSCC 2020 (ARCH-COMP stochastic-models room-temperature benchmark): "
    "the parameters of its artifact examples/arch21_artifact/roomtemp3/roomtemp3.cfg, block post_dynamics "
    "(eta = 0.20, beta = 0.022, gamma = 0.05, T_h = 50, T_e = -1; noise covariance 0.02 I), "
    "https://github.com/mkhaled87/pFaces-AMYTISS; rooms on a ring as in the circular building of "
    "P.-J. Meyer, A. Girard, E. Witrant."
)

#: The benchmark's numbers (``eta_c, beta, gamma, T_h, T_e``) and this case's choices (``T_ref, delta, sigma``).
ROOM_PARAMETERS = MappingProxyType(
    {
        "eta_c": 0.20,  # conduction between neighbouring rooms (benchmark: eta)
        "beta": 0.022,  # loss to the ambient (benchmark)
        "gamma": 0.05,  # heater gain (benchmark)
        "T_h": 50.0,  # heater temperature, degC (benchmark)
        "T_e": -1.0,  # ambient temperature, degC (benchmark)
        "benchmark_noise_covariance": 0.02,  # per step, additive (benchmark; replaced, see the module docstring)
        "T_ref": 20.0,  # reference temperature, degC (adapted: the heater is linearised here, x = T - T_ref)
        "delta": 0.015,  # heater power levels u_bal -/+ delta (adapted)
        "sigma": 0.005,  # multiplicative noise per room (adapted)
    }
)


def ring_drift(n_rooms: int, eta_c: float, beta: float) -> np.ndarray:
    """The drift matrix ``A = eta_c L - beta I`` of ``n_rooms`` rooms on a ring (``L``: minus the ring's Laplacian).

    Parameters
    ----------
    n_rooms : int
        Number of rooms (at least 3).
    eta_c : float
        Conduction between neighbouring rooms.
    beta : float
        Loss to the ambient.

    Returns
    -------
    ndarray
        ``(n_rooms, n_rooms)``: ``-2 eta_c - beta`` on the diagonal, ``eta_c`` for the two neighbours.

    Raises
    ------
    InputError
        When ``n_rooms`` is not an integer of at least 3, or ``eta_c`` / ``beta`` is not a finite real number.

    References
    ----------
    Not from the paper: the ring of rooms of the circular building of Meyer, Girard and Witrant with the conduction
    and loss of the ARCH-COMP room-temperature benchmark (AMYTISS; :data:`SOURCE`).
    """
    n = integer("n_rooms", n_rooms, low=3, hint="A ring needs at least 3 rooms (the case uses 4 or 5).")
    eta_c = real("eta_c", eta_c, hint="It is the conduction between neighbouring rooms.")
    beta = real("beta", beta, hint="It is the loss to the ambient.")
    A = -(2.0 * eta_c + beta) * np.eye(n)
    for i in range(n):
        A[i, (i + 1) % n] += eta_c
        A[i, (i - 1) % n] += eta_c
    return A


def room_temperature_system(n_rooms: int = 4, *, sigma: float = None, delta: float = None, half_width: float = 2.5):
    """The linear SDE of the network in ``x = T - T_ref`` (module docstring), with ``U = {-delta, +delta}^n``.

    Parameters
    ----------
    n_rooms : int
        4 or 5 (any ``>= 3`` builds; the input set has ``2^n_rooms`` points).
    sigma : float, optional
        Multiplicative noise per room (default ``ROOM_PARAMETERS["sigma"]``).
    delta : float, optional
        Heater power levels ``u_bal -/+ delta`` (default ``ROOM_PARAMETERS["delta"]``).
    half_width : float
        ``D = [-half_width, half_width]^n`` (degC around ``T_ref``).

    Returns
    -------
    LinearSystem
        ``d x = (A x + B v) dt + sum_i sigma e_i e_i^T x dW_i``.

    Raises
    ------
    InputError
        When ``n_rooms`` is not an integer from 3 to 8, ``sigma`` is not a finite real ``>= 0``, or ``delta`` or
        ``half_width`` is not a finite real ``> 0``.

    References
    ----------
    Not from the paper: the room-temperature network of the ARCH-COMP stochastic-models benchmark as shipped with
    AMYTISS (:data:`SOURCE`), adapted as the module docstring says; the result belongs to the class of
    Corollary 3.5 (``corollary``) (linear drift, diffusion linear in the state).
    """
    p = ROOM_PARAMETERS
    n = integer("n_rooms", n_rooms, low=3, high=8, hint="The ring has 3 to 8 rooms (the case uses 4 or 5).")
    sigma = real("sigma", p["sigma"] if sigma is None else sigma, nonnegative=True, hint="It is the noise per room.")
    delta = real("delta", p["delta"] if delta is None else delta, positive=True, hint="It is the heater's step.")
    half_width = real("half_width", half_width, positive=True, hint="D is [-half_width, half_width]^n (degC).")
    A = ring_drift(n, p["eta_c"], p["beta"])
    B = p["gamma"] * (p["T_h"] - p["T_ref"]) * np.eye(n)
    sigmas = [sigma * np.diag(np.eye(n)[i]) for i in range(n)]
    U = FiniteSet(np.array(list(itertools.product((-delta, delta), repeat=n))))
    D = Box([-half_width] * n, [half_width] * n)
    return LinearSystem(A, B, sigmas, U=U, D=D, name=f"room-temperature-{n}")


def balance_duty() -> float:
    """The heater duty ``u_bal = beta (T_ref - T_e) / (gamma (T_h - T_ref))`` that holds ``T_ref`` (0.308).

    Returns
    -------
    float
        The duty of :data:`ROOM_PARAMETERS` (``0.462 / 1.5``).

    References
    ----------
    Not from the paper: the steady state of the ARCH-COMP room-temperature benchmark's heat balance (AMYTISS;
    :data:`SOURCE`) at ``T_ref``.
    """
    p = ROOM_PARAMETERS
    return p["beta"] * (p["T_ref"] - p["T_e"]) / (p["gamma"] * (p["T_h"] - p["T_ref"]))


def room_temperature(n_rooms: int = 4):
    """The room-temperature case: ``n_rooms`` rooms on a ring, ``G C & F G W``, sound-convention pipeline.

    Model, source and adaptations: the module docstring (:data:`SOURCE`).  Parameters: ``q = 2``,
    ``tau = 20`` (benchmark steps), ``epsilon = 0.75`` degC, the grid ``eta = 0.22`` (4 rooms: 23^4 = 279 841
    states; the design's largest admissible eta is 0.2234), ``U_q = U`` (16 inputs), Theorem 5.10 (``lemma6``) over 12
    sampling steps, the guarantees' inflation radius 2 degC.  No published numbers (``published = {}``).

    Parameters
    ----------
    n_rooms : int
        4 (the default grid, well under a minute in process) or 5 (``epsilon = 1.75``, ``eta = 0.5``: 11^5 =
        161 051 states x 32 inputs; the largest admissible eta is 0.516).

    Returns
    -------
    Case
        The case study.

    Raises
    ------
    InputError
        When ``n_rooms`` is not the integer 4 or 5.

    References
    ----------
    Not from the paper: the ARCH-COMP room-temperature benchmark as shipped with AMYTISS (:data:`SOURCE`; the
    adaptations in the module docstring).  The pipeline then applies the paper's results to it in the sound
    convention: the design of Theorem 5.1 (``main_theorem``) / Theorem 5.3 (``main_theorem2``) or the toolkit's
    rules, and the guarantee of Theorem 5.10 (``lemma6``) over 12 sampling steps.
    """
    from stochabs_nb.studies.cases import Case

    n = integer("n_rooms", n_rooms, low=4, high=5, hint="The case study has 4 or 5 rooms.")
    system = room_temperature_system(n)
    params = MappingProxyType(
        dict(
            q=2,
            tau=20.0,
            epsilon=0.75 if n == 4 else 1.75,
            eta=0.22 if n == 4 else 0.5,
            finite_inputs=True,
            V_scale="lemma",
            theorem="auto",
            horizon_steps=12,
            inflation=2.0 if n == 4 else 3.5,
            n_rooms=n,
            T_ref=ROOM_PARAMETERS["T_ref"],
            u_bal=balance_duty(),
            model=dict(ROOM_PARAMETERS),
        )
    )
    C = Box([-2.0] * n, [2.0] * n)  # 18--22 degC
    W = Box([-0.75] * n, [0.75] * n)  # 19.25--20.75 degC
    x0 = np.array([-1.5, -1.0, -1.5, -0.5, -1.0][:n])  # 18.5, 19, 18.5, 19.5 (, 19) degC
    return Case(
        name="room-temperature",
        system=system,
        params=params,
        spec="G C & F G W",
        labels=MappingProxyType({"C": C, "W": W}),
        x0=x0,
        published=MappingProxyType({}),
        description=(
            f"Room-temperature network ({n} rooms on a ring, linear, 2nd moment, ARCH-COMP/AMYTISS benchmark "
            "adapted), stay comfortable and reach the band []C & <>[]W."
        ),
        figures=(
            ("realizations", "realizations", MappingProxyType({"layout": "vertical", "regions": True})),
            ("distance", "mean_distance", MappingProxyType({})),
        ),
        warm_settings=MappingProxyType({"epsilon": 1.5, "tau": 20.0}),
        source=SOURCE,
    )
