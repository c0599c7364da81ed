"""Theorem 5.8 (``lemma5``), over the infinite horizon: Equation (5.20) (``simultaneous``) from a quadratic
stochastic bisimulation function found by an SDP (:func:`lemma5_bisimulation_function`, ``U = {0}``), and the inverse
query.

Re-exported from :mod:`stochabs_nb.guarantees.lemmas` and :mod:`stochabs_nb.guarantees`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from stochabs_nb.core import coerce
from stochabs_nb.core.display import compact_repr, html_table
from stochabs_nb.core.paper import cite
from stochabs_nb.guarantees._args import (
    _convention as check_convention,
    _finite_inflation,
    _nonneg,
    _pos,
    _prob,
    _region_vertices,
)
from stochabs_nb.sets.boxes import as_set

__all__ = [
    "BisimulationFunction",
    "lemma5_bisimulation_function",
    "lemma5_bound",
    "lemma5_min_inflation",
]


@dataclass(frozen=True)
class BisimulationFunction:
    """A quadratic stochastic bisimulation function ``phi(x, xb) = z^T M z``, ``z = (x, xb)``.

    Attributes
    ----------
    M : (2n, 2n) ndarray
    sqrt_phi_max : float
        ``max sqrt(phi(x0, x0))`` over the region's vertices.
    region : Box or BoxUnion
    status : str
        The solver's status.
    solver : str
    generator_residual : float
        Largest eigenvalue of the generator matrix (``<= 0`` up to the tolerance).
    lower_bound_residual : float
        Smallest eigenvalue of ``M - [[I, -I], [-I, I]]`` (``>= 0`` up to the tolerance).
    valid : bool
        Both residuals within the tolerance.
    note : str

    References
    ----------
    Theorem 5.8 (``lemma5``): the stochastic bisimulation function ``phi`` of its hypothesis (defined in the paper's
    reference [julius1]) and ``sqrt(phi(x0, x0))`` of Equation (5.20) (``simultaneous``).
    """

    M: np.ndarray
    sqrt_phi_max: float
    region: object
    status: str
    solver: str
    generator_residual: float
    lower_bound_residual: float
    valid: bool
    note: str = ""

    def __repr__(self) -> str:
        return compact_repr(
            "BisimulationFunction",
            [("sqrt_phi_max", self.sqrt_phi_max), ("valid", self.valid), ("solver", self.solver)],
        )

    def _repr_html_(self) -> str:
        rows = [
            ("max sqrt(phi(x0, x0))", self.sqrt_phi_max),
            ("over", str(self.region)),
            ("M", self.M),
            ("solver", f"{self.solver} ({self.status})"),
            ("generator residual (<= 0)", self.generator_residual),
            ("lower-bound residual (>= 0)", self.lower_bound_residual),
            ("valid", self.valid),
        ]
        return html_table(f"Stochastic bisimulation function of {cite('lemma5')}", rows, note=self.note or None)

    def phi(self, x, xb) -> np.ndarray:
        """``phi(x, xb) = z^T M z`` with ``z = (x, xb)``, per row of ``x`` and ``xb``.

        Parameters
        ----------
        x, xb : (k, n) array_like
            States of the stochastic and of the noise-free system.

        Returns
        -------
        (k,) ndarray
        """
        z = np.concatenate([np.atleast_2d(x), np.atleast_2d(xb)], axis=1)
        return np.einsum("ki,ij,kj->k", z, self.M, z)

    def sqrt_phi_diag(self, x0) -> float:
        """``sqrt(phi(x0, x0))``, the quantity in Equation (5.20) (`simultaneous`).

        Parameters
        ----------
        x0 : (n,) array_like
            The initial state (of both systems).

        Returns
        -------
        float
        """
        x0 = np.asarray(x0, dtype=float)
        return float(np.sqrt(max(0.0, self.phi(x0, x0)[0])))


def lemma5_bisimulation_function(
    system, region=None, solver: Optional[str] = None, tol: float = 1e-6
) -> BisimulationFunction:
    """Quadratic stochastic bisimulation function between ``Sigma`` and ``Sigma-bar`` (``U = {0}``) by an SDP.

    Theorem 5.8 (`lemma5`) needs ``phi(xi, xi-bar)`` a non-negative supermartingale with
    ``phi >= ||x - xb||^2``.  For a linear system with ``U = {0}`` (verification, as in the DC-motor
    study; the paper points to the LMIs of its reference [julius1]) the pair
    ``z = (xi, xi-bar)`` obeys ``dz = A_bar z dt + sum_i Sigma_i z dW_i`` with
    ``A_bar = blkdiag(A, A)``, ``Sigma_i = blkdiag(sigma_i, 0)``; for ``phi = z^T M z``

    * ``L phi = z^T (M A_bar + A_bar^T M + sum_i Sigma_i^T M Sigma_i) z <= 0``  (LMI),
    * ``M >= [[I, -I], [-I, I]]`` (so ``phi >= ||x - xb||_2^2 >= ||x - xb||_inf^2``),
    * minimise ``max_{v in vertices(region)} v^T (M11 + M12 + M21 + M22) v`` (the worst
      ``phi(x0, x0)`` over the region, default ``D``; exact because the form is PSD).

    The solution is re-checked in floating point; ``valid`` requires the LMI residuals (largest
    eigenvalue of the generator matrix, smallest of ``M - E``) within ``tol`` relative to ``||M||``.
    Does not apply to nonlinear drifts or non-zero inputs: with a persistent input the noise does
    not die out and no supermartingale of this kind exists.

    Parameters
    ----------
    system : LinearSystem
    region : Box or BoxUnion, optional
        Where the worst ``phi(x0, x0)`` is minimised (default ``system.D``).
    solver : str, optional
        cvxpy solver (default Clarabel, then SCS).
    tol : float
        Relative tolerance of the re-check of the LMI residuals.

    Returns
    -------
    BisimulationFunction

    Raises
    ------
    InputError
        If ``tol`` is not a finite number ``> 0``, ``solver`` is not an installed cvxpy solver, ``region`` is not a box
        or union of boxes, or it has more than ``MAX_REGION_VERTICES`` vertices.
    ValueError
        If ``system`` is not linear, no SDP solver (Clarabel, SCS) is installed, or every solver tried failed.

    References
    ----------
    Theorem 5.8 (``lemma5``): its stochastic bisimulation function for ``U = {0}``. The SDP itself is not printed in the
    paper, which points to the LMIs of its reference [julius1] (equations (39), (40)); this quadratic search with a
    floating-point re-check is the toolkit's (cvxpy, Clarabel or SCS).
    """
    import cvxpy as cp  # lazy: cvxpy takes seconds to import and only the SDP searches need it

    if not getattr(system, "is_linear", False):
        raise ValueError("lemma5_bisimulation_function needs a LinearSystem (quadratic phi, U = {0}).")
    tol = coerce.real("tol", tol, positive=True, hint="tol is the relative tolerance of the re-check, e.g. 1e-6.")
    installed = list(cp.installed_solvers())
    if solver is not None:
        if not isinstance(solver, str) or solver.strip().upper() not in installed:
            raise coerce.InputError(
                f"solver={solver!r} is not an installed cvxpy solver; installed: {', '.join(installed) or 'none'} "
                "(SDP-capable: CLARABEL, SCS). Pass one of them or solver=None."
            )
        solver = solver.strip().upper()
    elif not any(s in installed for s in ("CLARABEL", "SCS")):
        raise ValueError(
            f"lemma5_bisimulation_function needs an SDP solver: neither CLARABEL nor SCS is installed (installed: "
            f"{', '.join(installed) or 'none'}); pip install clarabel."
        )
    A = np.asarray(system.A, dtype=float)
    n = A.shape[0]
    Z = np.zeros((n, n))
    Ab = np.block([[A, Z], [Z, A]])
    Sig = [np.block([[s, Z], [Z, Z]]) for s in np.asarray(system.sigmas)]
    I = np.eye(n)
    E = np.block([[I, -I], [-I, I]])
    reg = as_set(system.D if region is None else region, "region")
    if getattr(reg, "boxes", None) is None:
        raise coerce.InputError("region must be a Box or BoxUnion (the worst phi(x0, x0) is over a set of states).")
    V = _region_vertices(reg, "the SDP of Theorem 5.8 (lemma5)", "give a region of lower dimension.")
    M = cp.Variable((2 * n, 2 * n), symmetric=True)
    t = cp.Variable()
    Lm = M @ Ab + Ab.T @ M + sum(S.T @ M @ S for S in Sig)
    Ms = M[:n, :n] + M[:n, n:] + M[n:, :n] + M[n:, n:]
    cons = [0.5 * (Lm + Lm.T) << 0, M - E >> 0] + [t >= v @ Ms @ v for v in V]
    prob = cp.Problem(cp.Minimize(t), cons)
    tried = [solver] if solver else [s for s in ("CLARABEL", "SCS") if s in installed]
    last = None
    for s in tried:
        try:
            prob.solve(solver=s)
        except Exception as exc:  # noqa: BLE001 - try the next solver
            last = exc
            continue
        if M.value is None:
            continue
        Mv = 0.5 * (M.value + M.value.T)
        Lv = Mv @ Ab + Ab.T @ Mv + sum(S.T @ Mv @ S for S in Sig)
        gres = float(np.max(np.linalg.eigvalsh(0.5 * (Lv + Lv.T))))
        lres = float(np.min(np.linalg.eigvalsh(Mv - E)))
        scale = max(1.0, float(np.max(np.abs(Mv))))
        valid = gres <= tol * scale and lres >= -tol * scale
        Msv = Mv[:n, :n] + Mv[:n, n:] + Mv[n:, :n] + Mv[n:, n:]
        worst = float(np.max(np.einsum("ki,ij,kj->k", V, Msv, V)))
        if valid or s == tried[-1]:
            return BisimulationFunction(
                Mv,
                float(np.sqrt(max(worst, 0.0))),
                reg,
                str(prob.status),
                s,
                gres,
                lres,
                bool(valid),
                "" if valid else "LMI residuals above tolerance",
            )
    raise ValueError(
        f"The SDP for the stochastic bisimulation function failed ({last!r}); try solver='SCS' or 'CLARABEL'."
    )


def _phi0_eps(sqrt_phi0, eps):
    """``(sqrt_phi0, eps)`` of Theorem 5.8 (lemma5), each a finite number ``>= 0`` (InputError otherwise)."""
    a = _nonneg(sqrt_phi0, "sqrt_phi0", "sqrt_phi0 = sqrt(phi(x0, x0)) (a finite number >= 0).")
    return a, _nonneg(eps, "eps", "eps is the precision of the noise-free run (a finite number >= 0).")


def lemma5_bound(sqrt_phi0: float, eps: float, inflation: float, convention: str = "sound") -> float:
    """Lower bound on ``P{sup_k ||xi(k tau) - X(k)|| <= e}`` over the infinite horizon (Theorem 5.8 (`lemma5`)).

    ``phi(xi, xi-bar)`` is a non-negative supermartingale, so is ``sqrt(phi)`` (increasing concave),
    and the maximal inequality gives ``P{sup sqrt(phi) >= l} <= sqrt(phi(x0, x0)) / l``.  With the
    noise-free run within ``eps`` of the abstract run:

    * ``"sound"``: ``P{sup ||xi - X|| > e} <= sqrt(phi0) / (e - eps)`` (needs ``e > eps``) -- what the
      proof's last step actually yields;
    * ``"paper"``: Equation (5.20) (`simultaneous`) as printed, ``(sqrt(phi0) + eps) / e``; it is weaker whenever it
      is non-trivial (``(a + eps)/e >= a/(e - eps)`` iff ``e >= a + eps``), hence also valid.

    Parameters
    ----------
    sqrt_phi0 : float
        ``sqrt(phi(x0, x0))``.
    eps : float
        Precision of the noise-free run against the abstract run.
    inflation : float
        The radius ``e`` (> 0).
    convention : {"sound", "paper"}

    Returns
    -------
    float
        The probability lower bound (>= 0).

    Raises
    ------
    InputError
        If ``sqrt_phi0`` or ``eps`` is negative or not finite, ``inflation`` is not a finite number ``> 0`` or
        ``convention`` is unknown.
    ValueError
        If ``inflation <= eps`` in the sound convention (the theorem needs ``e > eps``).

    References
    ----------
    Theorem 5.8 (``lemma5``): Equation (5.20) (``simultaneous``) as printed (``convention='paper'``);
    ``convention='sound'`` gives what the last step of its proof yields, ``sqrt(phi0)/(e - eps)``, which is never weaker
    where the printed bound is informative (not an erratum: the printed bound is valid).
    """
    check_convention(convention)
    e = _pos(inflation, "inflation e")
    a, eps = _phi0_eps(sqrt_phi0, eps)
    if convention == "paper":
        return max(0.0, 1.0 - (a + float(eps)) / e)
    if e <= eps:
        raise ValueError(f"Theorem 5.8 (lemma5) needs the inflation e={e:g} > the precision eps={eps:g}.")
    return max(0.0, 1.0 - a / (e - float(eps)))


def lemma5_min_inflation(sqrt_phi0: float, eps: float, p: float, convention: str = "sound") -> float:
    """Smallest ``e`` with :func:`lemma5_bound` ``>= p``: ``eps + a/(1-p)`` (sound), ``(a + eps)/(1-p)`` (paper).

    Parameters
    ----------
    sqrt_phi0, eps : float
        As :func:`lemma5_bound`.
    p : float
        Wanted probability, in ``(0, 1)``.
    convention : {"sound", "paper"}

    Returns
    -------
    float

    Raises
    ------
    InputError
        If ``sqrt_phi0`` or ``eps`` is negative or not finite, ``p`` is not strictly between 0 and 1 or ``convention``
        is unknown.
    NumericalRangeError
        If the radius overflows in floating point (``p`` too close to 1).

    References
    ----------
    Theorem 5.8 (``lemma5``), Equation (5.20) (``simultaneous``) solved for the radius (see :func:`lemma5_bound` for the
    two conventions).
    """
    check_convention(convention)
    p = _prob(p)
    a, eps = _phi0_eps(sqrt_phi0, eps)
    r = (eps + a / (1 - p)) if convention == "sound" else (a + eps) / (1 - p)
    return _finite_inflation(r, "sqrt_phi0, eps and p")
