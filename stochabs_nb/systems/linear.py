"""Linear stochastic control systems ``d xi = (A xi + B u) dt + sum_i sigma_i xi dW_i``.

The class of Corollary 3.5 (`corollary`).
"""

from __future__ import annotations


from dataclasses import dataclass

import numpy as np

from stochabs_nb.core.coerce import InputError, real_array
from stochabs_nb.sets.boxes import SetLike
from stochabs_nb.systems.system import (
    JacobianEnclosure,
    System,
    _batch,
    _domain,
    _input,
    _inputs,
    _matrix,
    _name,
    _sigmas,
    _state,
    inf_norm,
)

__all__ = ["LinearSystem"]


@dataclass(frozen=True, eq=False)
class LinearSystem(System):
    """Linear stochastic control system ``d xi = (A xi + B u) dt + sum_i sigma_i xi dW_i``.

    Parameters
    ----------
    A : (n, n) array_like
        The drift matrix (``n >= 1``).
    B : (n, m) array_like
        The input matrix (a 1-D array of length ``n`` is read as one input column).
    sigmas : sequence of (n, n) arrays, or None
        ``sigma(x) = [sigma_1 x ... sigma_p x]`` (Corollary 3.5 (`corollary`)); ``[]`` or None: no noise.
    U : Box, BoxUnion, FiniteSet or [[lo, hi], ...]
        Input set (dimension ``m``).
    D : Box, BoxUnion or [[lo, hi], ...]
        Domain of interest (dimension ``n``).
    name : str
        A name for messages and reports.

    Raises
    ------
    InputError
        If ``A`` is not a non-empty square real matrix, ``B`` has not ``n`` rows, ``sigmas`` is not a list of ``(n, n)``
        matrices, an entry is not finite or so large that a norm overflows, ``U`` or ``D`` cannot be read as a set of
        dimension ``m`` / ``n`` (``D`` a box or a union of boxes, not a finite set), or ``name`` is not a string.

    References
    ----------
    Corollary 3.5 (``corollary``): the linear drift ``f(x, u) = A x + B u`` and linear diffusion
    ``sigma(x) = [sigma_1 x ... sigma_p x]`` for which the LMI Equation (3.8) (``LMI``) certifies the Lyapunov function
    of Lemma 3.4 (``lem:lyapunov``); Corollary 3.10 (``corollary1``) bounds ``h`` for it.  The Lipschitz constants of
    Definition 2.1 (``Def_control_sys``) are ``L_x = ||A||``, ``L_u = ||B||`` in the infinity norm (errata E8
    (docs/errata.md)).
    """

    A: np.ndarray
    B: np.ndarray
    sigmas: np.ndarray
    U: SetLike
    D: SetLike
    name: str = "linear system"
    is_linear: bool = True

    def __init__(self, A, B, sigmas, U, D, name: str = "linear system"):
        A = real_array("A", A, allow_empty=True, hint="A is the (n, n) drift matrix of f(x, u) = A x + B u.")
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise InputError(f"A must be a square (n, n) matrix, got shape {A.shape}.")
        if A.shape[0] == 0:
            raise InputError("A is a 0 x 0 matrix: a system needs n >= 1 states; give A as an (n, n) matrix.")
        n = A.shape[0]
        A = _matrix(A, "A", (n, n))
        Bm = real_array("B", B, allow_empty=True, hint="B is the (n, m) input matrix of f(x, u) = A x + B u.")
        if Bm.ndim == 1 and Bm.size == n:
            Bm = Bm[:, None]
        if Bm.ndim != 2 or Bm.shape[0] != n:
            raise InputError(f"B must have {n} rows (one per state of A), got shape {Bm.shape}.")
        Bm = _matrix(Bm, "B", allow_empty=True)
        sig = _sigmas(sigmas, n)
        for nm, M in (("A", A), ("B", Bm), ("sigmas", sig)):
            with np.errstate(over="ignore"):
                big = not np.isfinite(np.sum(np.abs(M)))
            if big:
                raise InputError(
                    f"{nm} has entries so large that its norms overflow (max |entry| = {np.max(np.abs(M)):g}); "
                    "rescale the model (the Lipschitz constants would be infinite)."
                )
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", Bm)
        object.__setattr__(self, "sigmas", sig)
        object.__setattr__(self, "U", _inputs(U, Bm.shape[1]))
        object.__setattr__(self, "D", _domain(D, n))
        object.__setattr__(self, "name", _name(name))
        object.__setattr__(self, "is_linear", True)

    @property
    def n(self) -> int:
        """State dimension."""
        return int(self.A.shape[0])

    @property
    def m(self) -> int:
        """Input dimension."""
        return int(self.B.shape[1])

    @property
    def p(self) -> int:
        """Number of Brownian motions."""
        return int(self.sigmas.shape[0])

    _Z = None

    def f(self, x, u) -> np.ndarray:
        """The drift ``f(x, u)``.

        Parameters
        ----------
        x : (n,) array_like
        u : (m,) array_like

        Returns
        -------
        (n,) ndarray
        """
        return self.A @ _state(x, self.n) + self.B @ _input(u, self.m)

    def drift_batch(self, X, u) -> np.ndarray:
        """``f`` applied to each row of ``X`` (shape ``(N, n)``) with input ``u`` (shape ``(m,)`` or ``(N, m)``).

        Parameters
        ----------
        X : (N, n) array_like
        u : (m,) or (N, m) array_like

        Returns
        -------
        (N, n) ndarray
        """
        u0 = u
        X, _ = _batch(X, u, self.n, self.m)
        u = np.asarray(u0, dtype=float)
        return X @ self.A.T + (np.atleast_2d(u) @ self.B.T if u.ndim > 1 else self.B @ np.atleast_1d(u))

    def jacobian(self, x=None, u=None) -> np.ndarray:
        """The constant Jacobian ``A`` (``x`` and ``u`` are ignored).

        Parameters
        ----------
        x, u : array_like, optional

        Returns
        -------
        (n, n) ndarray
        """
        return np.array(self.A)

    def jacobian_vertices(self) -> np.ndarray:
        """The Jacobian is constant: one vertex ``A``.

        Returns
        -------
        (1, n, n) ndarray
        """
        return np.array(self.A)[None]

    def jacobian_enclosure(self, samples: int = 2000) -> JacobianEnclosure:
        """The exact enclosure ``(A, A, True)`` (valid on all of ``R^n``).

        Parameters
        ----------
        samples : int
            Unused (the signature of :meth:`NonlinearSystem.jacobian_enclosure`).

        Returns
        -------
        JacobianEnclosure
        """
        return JacobianEnclosure(
            np.array(self.A),
            np.array(self.A),
            True,
            "exact",
            "global",
            "The Jacobian of a linear system is the constant matrix A (exact, global).",
        )

    @property
    def enclosure_scope(self) -> str:
        """``"global"``: the Jacobian ``A`` and ``L_x``, ``L_u`` hold on all of ``R^n``."""
        return "global"

    @property
    def provenance(self) -> dict:
        """Every constant of a linear system is exact."""
        return {"jacobian": "exact", "L_x": "exact", "L_u": "exact", "Z": "exact"}

    @property
    def L_x(self) -> float:
        """Lipschitz constant in ``x`` (inf-norm): ``||A||_inf``."""
        return inf_norm(self.A)

    @property
    def L_u(self) -> float:
        """Lipschitz constant in ``u`` (inf-norm): ``||B||_inf``."""
        return inf_norm(self.B)

    def _fingerprint_parts(self):
        return ["linear", self.A.tobytes(), self.B.tobytes(), self.sigmas.tobytes(), *self._set_parts()]

    def __repr__(self) -> str:
        return f"LinearSystem({self.name!r}, n={self.n}, m={self.m}, p={self.p}, U={self.U!r}, D={self.D!r})"
