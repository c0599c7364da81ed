"""Stochastic control systems ``d xi = f(xi, u) dt + sigma(xi) dW`` (Definition `Def_control_sys`).

Two classes:

* :class:`LinearSystem` -- ``f(x, u) = A x + B u`` and ``sigma(x) = [sigma_1 x ... sigma_p x]``
  (Corollary `corollary`, Corollary `corollary1`);
* :class:`NonlinearSystem` -- a user drift ``f(x, u)`` (a plain Python function on 1-D
  arrays, compiled with Numba for the kernels), a diffusion that is either linear
  (``sigmas``) or a callable, a Jacobian given or by central finite differences, and an
  interval enclosure of the Jacobian over ``D x U`` for the contraction LMI (Remark after
  Corollary `corollary`, eq `contraction`).

Both carry the input set ``U`` and the domain of interest ``D`` (Section `existence`),
and the Lipschitz constants ``L_x``, ``L_u`` and ``Z`` of Definition `Def_control_sys` with
respect to the infinity norm, computed over ``D x U``.  A system is immutable.

Rigour (docs/enclosures.md): for a nonlinear drift that :mod:`stochabs_nb.expression` can read, the
Jacobian enclosure, ``L_x`` and ``L_u`` are computed by outward-rounded interval arithmetic over
``D x U`` (``rigorous=True``); otherwise they are sampled *estimates* (``rigorous=False``).  User-supplied
``jacobian_bounds``/``L_x``/``L_u``/``Z`` are trusted as given.  ``system.provenance`` says, for each of
``jacobian``, ``L_x``, ``L_u`` and ``Z``, which of ``"exact"``, ``"user-supplied"``, ``"interval"`` or
``"estimate"`` it is, and ``system.enclosure_scope`` whether the constants hold on ``D`` only (``"D"``)
or on all of ``R^n`` (``"global"``: every linear system; a nonlinear one built with ``enclosure="global"``).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from stochabs_nb.sets.boxes import FiniteSet, SetLike, as_set
from stochabs_nb.sets.grid import Grid
from stochabs_nb.sets.intervals import Interval, IntervalDomainError
from stochabs_nb.systems.expression import UnsupportedDrift, diffusion_expression, drift_expression, enclose_jacobian

__all__ = ["System", "LinearSystem", "NonlinearSystem", "JacobianEnclosure", "inf_norm"]

#: provenances that count as rigorous (``"user-supplied"`` is trusted: the user vouches for it)
RIGOROUS_PROVENANCES = ("exact", "user-supplied", "interval")


class JacobianEnclosure(tuple):
    """Entrywise enclosure ``(Jlo, Jhi, rigorous)`` of ``df/dx``, with its provenance.

    Unpacks as the 3-tuple ``Jlo, Jhi, rigorous`` (as before); the attributes say more.

    Attributes
    ----------
    lo, hi : (n, n) arrays
    rigorous : bool
        True for ``"exact"``, ``"user-supplied"`` and ``"interval"`` enclosures.
    source : {"exact", "user-supplied", "interval", "estimate"}
    scope : {"D", "global"}
        Where it holds: on ``D x U`` (the bounding box of D, which contains every segment between
        points of D) or on ``R^n x U``.
    dfdu : (2, n, m) array or None
        ``[lo, hi]`` of ``df/du`` when computed by interval arithmetic.
    message : str
        One sentence for users ("estimate" when it is one).
    """

    def __new__(cls, lo, hi, rigorous, source="estimate", scope="D", message="", dfdu=None):
        self = super().__new__(cls, (lo, hi, bool(rigorous)))
        self.source, self.scope, self.message, self.dfdu = source, scope, message, dfdu
        return self

    def __reduce__(self):
        return (JacobianEnclosure, (self[0], self[1], self[2], self.source, self.scope, self.message, self.dfdu))

    @property
    def lo(self):
        """Entrywise lower bounds of ``df/dx``."""
        return self[0]

    @property
    def hi(self):
        """Entrywise upper bounds of ``df/dx``."""
        return self[1]

    @property
    def rigorous(self) -> bool:
        """Whether the enclosure is proved (interval arithmetic, exact or user-supplied)."""
        return self[2]


def inf_norm(M) -> float:
    """Induced infinity norm of a matrix (max row sum), or the inf-norm of a vector (NOTES E8).

    Parameters
    ----------
    M : array_like
        A matrix ``(r, c)`` or a vector.

    Returns
    -------
    float
        ``max_i sum_j |M_ij|`` (a matrix), ``max_i |M_i|`` (a vector); 0 for an empty one.
    """
    M = np.asarray(M, dtype=float)
    if M.ndim == 1:
        return float(np.max(np.abs(M))) if M.size else 0.0
    return float(np.max(np.sum(np.abs(M), axis=1))) if M.size else 0.0


def _matrix(M, name: str, shape=None) -> np.ndarray:
    a = np.asarray(M, dtype=float)
    if a.ndim == 1 and shape is not None and len(shape) == 2 and shape[1] == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise ValueError(f"{name} must be a 2-D matrix, got an array of shape {a.shape}.")
    if shape is not None:
        for k, (got, want) in enumerate(zip(a.shape, shape)):
            if want is not None and got != want:
                want = tuple(s if s is not None else "*" for s in shape)
                raise ValueError(f"{name} has shape {a.shape}, expected {want}.")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} has non-finite entries.")
    a = a.copy()
    a.setflags(write=False)
    return a


def _sigmas(sigmas, n: int) -> np.ndarray:
    if sigmas is None or (hasattr(sigmas, "__len__") and len(sigmas) == 0):
        out = np.zeros((0, n, n))
    else:
        s = np.asarray(sigmas, dtype=float)
        if s.ndim == 2:
            s = s[None]
        if s.ndim != 3 or s.shape[1:] != (n, n):
            raise ValueError(
                f"sigmas must be a list of p matrices of shape ({n}, {n}) (sigma(x) = [sigma_1 x ... sigma_p x]); "
                f"got an array of shape {s.shape}."
            )
        if not np.all(np.isfinite(s)):
            raise ValueError("sigmas have non-finite entries.")
        out = s.copy()
    out.setflags(write=False)
    return out


def _inputs(U, m: int) -> SetLike:
    Us = as_set(U, "U")
    if Us.dim != m:
        raise ValueError(f"U has dimension {Us.dim} but the system has m={m} inputs.")
    return Us


def _domain(D, n: int) -> SetLike:
    Ds = as_set(D, "D")
    if isinstance(Ds, FiniteSet):
        raise ValueError("D must be a box or a union of boxes, not a finite set.")
    if Ds.dim != n:
        raise ValueError(f"D has dimension {Ds.dim} but the system has n={n} states.")
    return Ds


class System:
    """Common interface of the stochastic control systems.

    Attributes
    ----------
    n, m, p : int
        State, input and Brownian-motion dimensions.
    U : Box, BoxUnion or FiniteSet
        Input set.
    D : Box or BoxUnion
        Compact domain of interest (Section `existence`).
    sigmas : (p, n, n) array or None
        Linear diffusion ``sigma(x) = [sigma_1 x ... sigma_p x]`` when known.
    """

    n: int
    m: int
    p: int
    U: SetLike
    D: SetLike
    sigmas: Optional[np.ndarray]
    name: str
    is_linear: bool = False

    @property
    def enclosure_scope(self) -> str:
        """Where the Jacobian enclosure and ``L_x``, ``L_u`` hold: ``"D"`` (paths must stay in D for the
        guarantees built on them) or ``"global"`` (all of ``R^n``: the guarantees are unconditional)."""
        return "D"

    @property
    def provenance(self) -> dict:
        """How each constant was obtained: ``{"jacobian", "L_x", "L_u", "Z"} -> "exact" | "user-supplied" |
        "interval" | "estimate" | "unavailable"``."""
        raise NotImplementedError  # pragma: no cover

    @property
    def rigorous_constants(self) -> dict:
        """``{"jacobian", "L_x", "L_u", "Z"} -> bool``: whether each constant rests on a proof (or on the
        user's word, ``"user-supplied"``) rather than on an estimate."""
        return {k: v in RIGOROUS_PROVENANCES for k, v in self.provenance.items()}

    def _z_provenance(self) -> str:
        if self._Z is not None:
            return "user-supplied"
        return "exact" if self.sigmas is not None else "unavailable"

    # -- dynamics -----------------------------------------------------------
    def f(self, x, u) -> np.ndarray:  # pragma: no cover - overridden
        """The drift ``f(x, u)``.

        Parameters
        ----------
        x : (n,) array_like
        u : (m,) array_like

        Returns
        -------
        (n,) ndarray
        """
        raise NotImplementedError

    def sigma(self, x) -> np.ndarray:
        """Diffusion matrix ``sigma(x)`` of shape ``(n, p)``.

        Parameters
        ----------
        x : (n,) array_like

        Returns
        -------
        (n, p) ndarray
        """
        x = np.asarray(x, dtype=float)
        if self.sigmas is None:
            raise NotImplementedError
        return np.stack([s @ x for s in self.sigmas], axis=-1)

    @property
    def has_linear_diffusion(self) -> bool:
        """Whether ``sigma(x) = [sigma_1 x ... sigma_p x]`` (``sigmas`` given)."""
        return self.sigmas is not None

    @property
    def S(self) -> np.ndarray:
        """``sum_i sigma_i^T sigma_i`` building block (requires linear diffusion)."""
        self._need_linear_diffusion("S")
        return np.einsum("pki,pkj->ij", self.sigmas, self.sigmas)

    def _need_linear_diffusion(self, what: str):
        if self.sigmas is None:
            raise ValueError(
                f"{what} needs a linear diffusion sigma(x) = [sigma_1 x ... sigma_p x]; pass sigmas=[...] "
                "when constructing the system."
            )

    @property
    def Z(self) -> float:
        """Lipschitz constant of sigma in the inf-norm (Definition `Def_control_sys`)."""
        if self._Z is not None:
            return self._Z
        self._need_linear_diffusion("Z")
        # ||sigma(x)-sigma(x')||_inf = max_i sum_j |(sigma_j d)_i| <= (max_i sum_j ||row_i sigma_j||_1) ||d||_inf
        return float(np.max(np.sum(np.abs(self.sigmas), axis=(0, 2)))) if self.p else 0.0

    def check_origin(self, tol: float = 1e-12) -> None:
        """Check the Section `existence` assumptions ``f(0, 0) = 0`` and ``sigma(0) = 0``.

        Parameters
        ----------
        tol : float
            Largest entry of ``|f(0, 0)|`` / ``|sigma(0)|`` taken as 0.

        Returns
        -------
        None

        Raises
        ------
        ValueError
            If either fails (the moment bounds of Lemmas `lemma3`, `lem:moment est` and
            Corollary `corollary1` need both).
        """
        z = np.zeros(self.n)
        u0 = np.zeros(self.m)
        f0 = np.asarray(self.f(z, u0), dtype=float)
        if np.max(np.abs(f0)) > tol:
            raise ValueError(
                f"f(0, 0) = {f0.tolist()} != 0: the moment bounds of Section 3 need the origin to be an equilibrium "
                "(shift the coordinates so that it is)."
            )
        if self.sigmas is None:
            s0 = np.asarray(self.sigma(z))
            if np.max(np.abs(s0)) > tol:
                raise ValueError(f"sigma(0) != 0 ({s0.tolist()}): the moment bounds of Section 3 need sigma(0) = 0.")

    def input_grid(self, mu: float) -> np.ndarray:
        """The finite input set ``U_q``: ``[U]_mu`` for a box/union, ``U`` itself when finite.

        Parameters
        ----------
        mu : float
            Input quantisation (ignored for a finite U).

        Returns
        -------
        (k, m) ndarray

        Raises
        ------
        ValueError
            A box U and ``mu`` not positive.
        """
        if isinstance(self.U, FiniteSet):
            return np.array(self.U.points)
        if mu is None or mu <= 0:
            raise ValueError(
                "The input set U is a box: give a positive input quantisation mu (U_q = [U]_mu), "
                "or describe U as a FiniteSet (Remark remark5)."
            )
        return Grid(self.U, mu).points()

    def fingerprint(self) -> str:
        """A short SHA-256 digest of everything that defines the system (matrices or drift source, sets, constants).

        Returns
        -------
        str
            16 hex digits.
        """
        h = hashlib.sha256()
        for part in self._fingerprint_parts():
            h.update(part if isinstance(part, bytes) else repr(part).encode())
        return h.hexdigest()[:16]

    def _set_parts(self):
        out = []
        for S in (self.U, self.D):
            if isinstance(S, FiniteSet):
                out.append(S.points.tobytes())
            else:
                for b in S.boxes:
                    out += [b.lo.tobytes(), b.hi.tobytes()]
        return out

    # vectorised drift for reference implementations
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
        X = np.asarray(X, dtype=float)
        u = np.broadcast_to(np.asarray(u, dtype=float), (X.shape[0], self.m))
        return np.stack([np.asarray(self.f(x, uu), dtype=float) for x, uu in zip(X, u)]) if X.size else X.copy()


@dataclass(frozen=True, eq=False)
class LinearSystem(System):
    """Linear stochastic control system ``d xi = (A xi + B u) dt + sum_i sigma_i xi dW_i``.

    Parameters
    ----------
    A : (n, n) array_like
    B : (n, m) array_like (a 1-D array is read as one input column)
    sigmas : sequence of (n, n) arrays
        ``sigma(x) = [sigma_1 x ... sigma_p x]`` (Corollary `corollary`).
    U : Box, BoxUnion, FiniteSet or [[lo, hi], ...]
        Input set.
    D : Box, BoxUnion or [[lo, hi], ...]
        Domain of interest.
    name : str
    """

    A: np.ndarray
    B: np.ndarray
    sigmas: np.ndarray
    U: SetLike
    D: SetLike
    name: str = "linear system"
    is_linear: bool = True

    def __init__(self, A, B, sigmas, U, D, name: str = "linear system"):
        A = np.asarray(A, dtype=float)
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise ValueError(f"A must be a square (n, n) matrix, got shape {A.shape}.")
        n = A.shape[0]
        A = _matrix(A, "A", (n, n))
        Bm = np.asarray(B, dtype=float)
        if Bm.ndim == 1:
            Bm = Bm[:, None]
        if Bm.ndim != 2 or Bm.shape[0] != n:
            raise ValueError(f"B must have {n} rows (one per state), got shape {Bm.shape}.")
        Bm = _matrix(Bm, "B")
        sig = _sigmas(sigmas, n)
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", Bm)
        object.__setattr__(self, "sigmas", sig)
        object.__setattr__(self, "U", _inputs(U, Bm.shape[1]))
        object.__setattr__(self, "D", _domain(D, n))
        object.__setattr__(self, "name", str(name))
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
        return self.A @ np.asarray(x, dtype=float) + self.B @ np.atleast_1d(np.asarray(u, dtype=float))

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
        X = np.asarray(X, dtype=float)
        u = np.asarray(u, dtype=float)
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


def _fd_jacobian(f, x, u, n, h=1e-6):
    J = np.empty((n, x.size))
    for j in range(x.size):
        e = np.zeros(x.size)
        step = h * max(1.0, abs(x[j]))
        e[j] = step
        J[:, j] = (np.asarray(f(x + e, u), dtype=float) - np.asarray(f(x - e, u), dtype=float)) / (2 * step)
    return J


@dataclass(frozen=True, eq=False)
class NonlinearSystem(System):
    """Nonlinear stochastic control system ``d xi = f(xi, u) dt + sigma(xi) dW``.

    Parameters
    ----------
    f : callable
        Drift ``f(x, u) -> (n,)`` on 1-D NumPy arrays, written with NumPy functions so that
        Numba can compile it (``np.array([x[1], -np.sin(x[0]) + u[0]])``).
    n, m : int
        State and input dimensions.
    U, D : sets
        Input set and domain of interest.
    sigmas : sequence of (n, n) arrays, optional
        Linear diffusion ``sigma(x) = [sigma_1 x ... sigma_p x]`` (needed by the contraction LMI).
    diffusion : callable, optional
        General diffusion ``sigma(x) -> (n, p)`` (when ``sigmas`` is not given).
    jacobian : callable, optional
        ``df/dx (x, u) -> (n, n)``; central finite differences otherwise.
    jacobian_bounds : (Jlo, Jhi), optional
        An entrywise enclosure of ``df/dx`` over ``D x U`` (over ``R^n x U`` with ``enclosure="global"``),
        trusted as given ("user-supplied").  Without it the enclosure is computed by interval arithmetic
        from the drift's source (rigorous) or, when the drift uses constructs outside
        :mod:`stochabs_nb.expression`, estimated by sampling (``rigorous=False``, an *estimate*).
    L_x, L_u, Z : float, optional
        Lipschitz constants (inf-norm) over ``D x U``, trusted as given; computed otherwise
        (rigorously where the drift can be read, see :attr:`provenance`).
    name : str
    params : dict, optional
        Free-form parameters (recorded in the fingerprint).
    enclosure : {"D", "global"}
        ``"D"`` (default): the Jacobian enclosure and ``L_x``, ``L_u`` hold on (the bounding box of)
        ``D``, so guarantees hold while paths stay in D.  ``"global"``: they hold on all of ``R^n``
        (computed with ``x`` in ``[-inf, inf]^n``; e.g. the pendulum, ``cos`` in ``[-1, 1]``), which makes
        the guarantees unconditional.

    Raises
    ------
    ValueError
        Bad dimensions, sets or bounds; a drift that fails at the centre of D; ``enclosure="global"``
        when the global enclosure is unbounded or cannot be computed (the message says which).
    """

    f_user: Callable
    n_: int
    m_: int
    U: SetLike
    D: SetLike
    sigmas: Optional[np.ndarray]
    diffusion: Optional[Callable]
    jacobian_fn: Optional[Callable]
    jacobian_bounds: Optional[tuple]
    L_x_given: Optional[float]
    L_u_given: Optional[float]
    _Z: Optional[float]
    name: str
    is_linear: bool = False
    params: dict = field(default_factory=dict)
    enclosure: str = "D"

    def __init__(
        self,
        f,
        n: int,
        m: int,
        U,
        D,
        sigmas=None,
        diffusion=None,
        jacobian=None,
        jacobian_bounds=None,
        L_x=None,
        L_u=None,
        Z=None,
        name: str = "nonlinear system",
        params=None,
        enclosure: str = "D",
    ):
        if not callable(f):
            raise ValueError("f must be a callable f(x, u) returning the drift as an array of length n.")
        if enclosure not in ("D", "global"):
            raise ValueError(
                f"enclosure must be 'D' (constants valid on D) or 'global' (valid on R^n), got {enclosure!r}."
            )
        n, m = int(n), int(m)
        if n < 1 or m < 0:
            raise ValueError(f"Need n >= 1 and m >= 0, got n={n}, m={m}.")
        sig = _sigmas(sigmas, n) if sigmas is not None else None
        if sig is None and diffusion is None:
            sig = _sigmas(None, n)
        object.__setattr__(self, "f_user", f)
        object.__setattr__(self, "n_", n)
        object.__setattr__(self, "m_", m)
        object.__setattr__(self, "U", _inputs(U, m))
        object.__setattr__(self, "D", _domain(D, n))
        object.__setattr__(self, "sigmas", sig)
        object.__setattr__(self, "diffusion", diffusion)
        object.__setattr__(self, "jacobian_fn", jacobian)
        if jacobian_bounds is not None:
            jl, jh = (np.asarray(a, dtype=float) for a in jacobian_bounds)
            if jl.shape != (n, n) or jh.shape != (n, n) or np.any(jl > jh):
                raise ValueError(f"jacobian_bounds must be two ({n}, {n}) arrays with Jlo <= Jhi entrywise.")
            jacobian_bounds = (jl, jh)
        object.__setattr__(self, "jacobian_bounds", jacobian_bounds)
        object.__setattr__(self, "L_x_given", None if L_x is None else float(L_x))
        object.__setattr__(self, "L_u_given", None if L_u is None else float(L_u))
        object.__setattr__(self, "_Z", None if Z is None else float(Z))
        object.__setattr__(self, "name", str(name))
        object.__setattr__(self, "is_linear", False)
        object.__setattr__(self, "params", dict(params or {}))
        object.__setattr__(self, "enclosure", enclosure)
        object.__setattr__(self, "_cache", {})
        # validate the drift on the centre of D
        x0 = self.D.center
        u0 = self._u_sample()
        try:
            y = np.asarray(f(x0, u0), dtype=float)
        except Exception as exc:  # noqa: BLE001 - report what the user function did
            raise ValueError(f"Calling f(x, u) at x={x0.tolist()}, u={u0.tolist()} failed: {exc!r}") from exc
        if y.shape != (n,):
            raise ValueError(f"f(x, u) must return an array of shape ({n},), got shape {y.shape}.")
        if not np.all(np.isfinite(y)):
            raise ValueError(f"f(x, u) returned non-finite values {y.tolist()} at x={x0.tolist()}, u={u0.tolist()}.")
        if enclosure == "global":
            self._check_global()

    def _check_global(self):
        """Refuse ``enclosure="global"`` when the constants cannot be bounded on ``R^n x U``."""
        need_u = self.L_u_given is None and self.m > 0
        if self.jacobian_bounds is not None and (self.L_u_given is not None or not need_u):
            return
        expr, why = self._expression()
        if expr is None:
            raise ValueError(
                "enclosure='global' needs a Jacobian enclosure valid on all of R^n, but the drift cannot be read "
                f"for interval arithmetic ({why}). Give jacobian_bounds (and L_u) valid on R^n x U, or use "
                "enclosure='D'."
            )
        enc = self._interval_enclosure()
        if enc is None:
            raise ValueError(f"enclosure='global' refused: {self._cache.get('enc_error', '')}. Use enclosure='D'.")
        bad = []
        if self.jacobian_bounds is None and not np.all(np.isfinite(enc.lo) & np.isfinite(enc.hi)):
            bad += [f"df{i + 1}/dx{j + 1}" for i, j in np.argwhere(~(np.isfinite(enc.lo) & np.isfinite(enc.hi)))]
        if need_u and not np.all(np.isfinite(enc.dfdu)):
            bad += [f"df{i + 1}/du{j + 1}" for i, j in np.argwhere(~np.all(np.isfinite(enc.dfdu), axis=0))]
        if self.sigmas is None and self._Z is None and self._diffusion_Z()[0] is None:
            bad.append(f"Z ({self._diffusion_Z()[1]})")
        if bad:
            raise ValueError(
                f"enclosure='global' refused: the constants are unbounded on R^n x U (no finite enclosure of "
                f"{', '.join(bad)} there). Use enclosure='D' (constants on D; guarantees hold while paths stay in D), "
                "or give jacobian_bounds / L_u / Z valid on R^n x U if you can prove them."
            )

    def _u_sample(self):
        if isinstance(self.U, FiniteSet):
            return np.array(self.U.points[0])
        return np.array(self.U.bounding_box().center) if self.m else np.zeros(0)

    @property
    def n(self) -> int:
        """State dimension."""
        return self.n_

    @property
    def m(self) -> int:
        """Input dimension."""
        return self.m_

    @property
    def p(self) -> int:
        """Number of Brownian motions."""
        if self.sigmas is not None:
            return int(self.sigmas.shape[0])
        return int(np.asarray(self.diffusion(self.D.center)).shape[1])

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
        x, u = np.asarray(x, dtype=float), np.atleast_1d(np.asarray(u, dtype=float))
        return np.asarray(self.f_user(x, u), dtype=float)

    def drift_batch(self, X, u) -> np.ndarray:
        """Vectorised drift: tries ``f(X.T, u.T)`` (NumPy broadcasting), falls back to a loop.

        Parameters
        ----------
        X : (N, n) array_like
        u : (m,) or (N, m) array_like

        Returns
        -------
        (N, n) ndarray
        """
        X = np.asarray(X, dtype=float)
        u = np.broadcast_to(np.atleast_1d(np.asarray(u, dtype=float)), (X.shape[0], self.m))
        try:
            Y = np.asarray(self.f_user(X.T, u.T), dtype=float)
            if Y.shape == (self.n, X.shape[0]):
                return Y.T
        except Exception:  # noqa: BLE001
            pass
        return super().drift_batch(X, u)

    def sigma(self, x) -> np.ndarray:
        """Diffusion matrix ``sigma(x)`` of shape ``(n, p)``.

        Parameters
        ----------
        x : (n,) array_like

        Returns
        -------
        (n, p) ndarray
        """
        if self.sigmas is not None:
            return super().sigma(x)
        return np.asarray(self.diffusion(np.asarray(x, dtype=float)), dtype=float)

    def jacobian(self, x, u) -> np.ndarray:
        """The Jacobian ``df/dx`` at ``(x, u)``: the given one, else central finite differences.

        Parameters
        ----------
        x : (n,) array_like
        u : (m,) array_like

        Returns
        -------
        (n, n) ndarray
        """
        x = np.asarray(x, dtype=float)
        u = np.atleast_1d(np.asarray(u, dtype=float))
        if self.jacobian_fn is not None:
            return np.asarray(self.jacobian_fn(x, u), dtype=float)
        return _fd_jacobian(self.f, x, u, self.n)

    def _samples(self, k: int = 2000, seed: int = 0):
        rng = np.random.default_rng(seed)
        X = np.concatenate([self.D.vertices(), self.D.sample(k, rng)])
        if isinstance(self.U, FiniteSet):
            Uv = self.U.points
        elif self.m:
            Uv = np.concatenate([self.U.vertices(), self.U.sample(16, rng)])
        else:
            Uv = np.zeros((1, 0))
        return X, Uv

    @property
    def enclosure_scope(self) -> str:
        """``"D"`` or ``"global"`` (the ``enclosure`` keyword): where the Jacobian enclosure, ``L_x`` and
        ``L_u`` hold."""
        return self.enclosure

    def drift_expression(self):
        """The drift as a :class:`~stochabs_nb.expression.DriftExpression` (cached).

        Returns
        -------
        DriftExpression

        Raises
        ------
        UnsupportedDrift
            When the drift uses a construct outside :mod:`stochabs_nb.expression` (the message names it).
        """
        expr, why = self._expression()
        if expr is None:
            raise UnsupportedDrift(why)
        return expr

    def _expression(self):
        if "expr" not in self._cache:
            try:
                self._cache["expr"] = (drift_expression(self), "")
            except UnsupportedDrift as exc:
                self._cache["expr"] = (None, str(exc))
        return self._cache["expr"]

    def _enclosure_boxes(self):
        """``X`` (bounding box of D, or R^n for a global enclosure) and ``U`` (its bounding box)."""
        if self.enclosure == "global":
            X = Interval(np.full(self.n, -np.inf), np.full(self.n, np.inf))
        else:
            bb = self.D.bounding_box()
            X = Interval(np.array(bb.lo, dtype=float), np.array(bb.hi, dtype=float))
        if self.m == 0:
            U = Interval(np.zeros(0), np.zeros(0))
        elif isinstance(self.U, FiniteSet):
            P = np.asarray(self.U.points, dtype=float)
            U = Interval(P.min(axis=0), P.max(axis=0))
        else:
            ub = self.U.bounding_box()
            U = Interval(np.array(ub.lo, dtype=float), np.array(ub.hi, dtype=float))
        return X, U

    def _interval_enclosure(self, max_boxes: int = 4096):
        """The interval enclosure of ``df/dx`` and ``df/du`` (cached), or None when the drift is unreadable."""
        key = ("jenc-interval", max_boxes)
        if key not in self._cache:
            expr, why = self._expression()
            if expr is None:
                self._cache[key] = None
            else:
                X, U = self._enclosure_boxes()
                try:
                    jb = enclose_jacobian(expr, X, U, max_boxes=max_boxes)
                except IntervalDomainError as exc:
                    self._cache[key] = None
                    self._cache["enc_error"] = f"interval evaluation over D x U failed: {exc}"
                    return None
                where = "R^n x U" if self.enclosure == "global" else "D x U"
                lo, hi = np.array(jb.dfdx.lo), np.array(jb.dfdx.hi)
                msg = (
                    f"Jacobian enclosure by outward-rounded interval arithmetic on the drift's expression over "
                    f"{where} ({jb.n_boxes} sub-boxes): rigorous."
                )
                if not np.all(np.isfinite(lo) & np.isfinite(hi)):
                    msg += " Some entries are unbounded (the drift has a singularity or grows without bound there)."
                self._cache[key] = JacobianEnclosure(
                    lo, hi, True, "interval", self.enclosure, msg, np.stack([jb.dfdu.lo, jb.dfdu.hi])
                )
        return self._cache[key]

    def jacobian_enclosure(self, samples: int = 2000, *, method: str = "auto") -> JacobianEnclosure:
        """Entrywise interval enclosure ``(Jlo, Jhi, rigorous)`` of ``df/dx`` over ``D x U``.

        Parameters
        ----------
        samples : int
            Sample size of the estimate (used only when the enclosure is sampled).
        method : {"auto", "interval", "sampled"}
            ``"auto"``: the user's ``jacobian_bounds`` when given (``source="user-supplied"``, trusted),
            else interval arithmetic on the drift's expression (``source="interval"``, rigorous, over the
            bounding box of D -- or ``R^n`` for ``enclosure="global"`` -- times the bounding box of U),
            else the min/max over a seeded sample of ``D x U`` plus the vertices, widened by 1 % of the
            entry range (``source="estimate"``, ``rigorous=False``: a sample can miss narrow extremes).

        Returns
        -------
        JacobianEnclosure
            Unpacks as ``Jlo, Jhi, rigorous``; ``.source``, ``.scope``, ``.message``, ``.dfdu``.

        Raises
        ------
        ValueError
            Unknown ``method``; ``method="interval"`` for a drift that cannot be read (the message says why).
        """
        if method not in ("auto", "interval", "sampled"):
            raise ValueError(f"method must be 'auto', 'interval' or 'sampled', got {method!r}.")
        if self.jacobian_bounds is not None and method == "auto":
            where = "R^n x U" if self.enclosure == "global" else "D x U"
            return JacobianEnclosure(
                self.jacobian_bounds[0],
                self.jacobian_bounds[1],
                True,
                "user-supplied",
                self.enclosure,
                f"Jacobian enclosure over {where}: user-supplied jacobian_bounds, trusted as given.",
            )
        if method in ("auto", "interval"):
            enc = self._interval_enclosure()
            if enc is not None:
                return enc
            if method == "interval":
                raise ValueError(
                    f"No interval enclosure for {self.name!r}: "
                    f"{self._expression()[1] or self._cache.get('enc_error', '')}"
                )
        key = ("jenc", samples)
        if key not in self._cache:
            X, Uv = self._samples(samples)
            Js = np.array([self.jacobian(x, Uv[i % len(Uv)]) for i, x in enumerate(X)])
            lo, hi = Js.min(0), Js.max(0)
            pad = 0.01 * (hi - lo)
            why = (
                (self._expression()[1] or self._cache.get("enc_error", ""))
                if method == "auto"
                else "method='sampled' was asked for."
            )
            msg = (
                f"Jacobian enclosure is an estimate (min/max over {len(X)} sampled points of D x U, widened by "
                f"1 %), not rigorous: a narrow extreme can be missed. Reason: {why}"
            )
            self._cache[key] = JacobianEnclosure(lo - pad, hi + pad, False, "estimate", "D", msg)
        return self._cache[key]

    def jacobian_vertices(self, samples: int = 2000) -> np.ndarray:
        """Vertices of the interval enclosure (one matrix per combination of non-constant entries).

        An entry narrower than ``max(1e-14, 1e-12 |entry|)`` counts as constant (its lower end): outward
        rounding gives a constant entry such as ``-1e7`` a width of a few ulps, which must not multiply the
        number of LMI vertices; the effect on the LMI is far below the SDP solver's tolerance.

        Parameters
        ----------
        samples : int
            Sample count of a sampled (estimated) enclosure.

        Returns
        -------
        (k, n, n) ndarray
        """
        lo, hi, _ = self.jacobian_enclosure(samples)
        mag = np.maximum(np.abs(lo), np.abs(hi))
        free = np.argwhere(hi - lo > np.maximum(1e-14, 1e-12 * np.where(np.isfinite(mag), mag, 0.0)))
        if len(free) > 12:
            raise ValueError(
                f"The Jacobian enclosure has {len(free)} non-constant entries: 2^{len(free)} LMI vertices is too many. "
                "Give tighter jacobian_bounds (fewer varying entries)."
            )
        out = []
        for bits in range(2 ** len(free)):
            J = lo.copy()
            for j, (a, b) in enumerate(free):
                if (bits >> j) & 1:
                    J[a, b] = hi[a, b]
            out.append(J)
        return np.array(out)

    @property
    def L_x(self) -> float:
        """Lipschitz constant in ``x`` (inf-norm): max row sum of ``max(|Jlo|, |Jhi|)`` of the Jacobian
        enclosure (the mean value theorem on the convex bounding box of D); see :attr:`provenance`."""
        if self.L_x_given is not None:
            return self.L_x_given
        lo, hi, _ = self.jacobian_enclosure()
        return inf_norm(np.maximum(np.abs(lo), np.abs(hi)))

    @property
    def L_u(self) -> float:
        """Lipschitz constant in ``u`` (inf-norm) over ``D x U``: from the interval enclosure of ``df/du``
        (rigorous) when the drift can be read, else by finite differences over a sample (an estimate)."""
        if self.L_u_given is not None:
            return self.L_u_given
        if "L_u" not in self._cache:
            if self.m == 0 or isinstance(self.U, FiniteSet) and len(self.U) == 1:
                self._cache["L_u"] = (0.0, "exact")
            elif self._interval_enclosure() is not None:
                du = self._interval_enclosure().dfdu
                self._cache["L_u"] = (inf_norm(np.maximum(np.abs(du[0]), np.abs(du[1]))), "interval")
            else:
                X, Uv = self._samples(500)
                g = lambda uu, x: self.f(x, uu)  # noqa: E731
                best = 0.0
                for i, x in enumerate(X):
                    Ju = _fd_jacobian(g, Uv[i % len(Uv)], x, self.n)
                    best = max(best, inf_norm(Ju))
                self._cache["L_u"] = (best, "estimate")
        return self._cache["L_u"][0]

    @property
    def Z(self) -> float:
        """Lipschitz constant of sigma in the inf-norm over D (R^n for a global enclosure): exact for a linear
        diffusion; for a diffusion callable ``max_i sum_j sum_k max |d sigma_ij / d x_k|`` by interval
        arithmetic on its expression (rigorous).

        Raises
        ------
        ValueError
            A diffusion callable that cannot be read or whose derivative is unbounded (give ``Z=``).
        """
        if self._Z is not None or self.sigmas is not None:
            return System.Z.fget(self)
        z, why = self._diffusion_Z()
        if z is None:
            raise ValueError(
                f"Z (the Lipschitz constant of sigma) is not available for {self.name!r}: {why} "
                "Give Z=... (a bound you can prove) or a linear diffusion sigmas=[...]."
            )
        return z

    def _diffusion_Z(self):
        if "Z" not in self._cache:
            try:
                e = diffusion_expression(self.diffusion, self.n, self.p, D=self.D.bounding_box())
                X, _ = self._enclosure_boxes()
                jb = enclose_jacobian(e, X, None)
                mag = np.maximum(np.abs(jb.dfdx.lo), np.abs(jb.dfdx.hi)).reshape(self.n, self.p, self.n)
                z = float(np.max(np.sum(mag, axis=(1, 2))))
                if not np.isfinite(z):
                    where = "R^n" if self.enclosure == "global" else "D"
                    self._cache["Z"] = (None, f"the derivative of sigma is unbounded on {where}.")
                else:
                    self._cache["Z"] = (z, "")
            except (UnsupportedDrift, IntervalDomainError) as exc:
                self._cache["Z"] = (None, f"the diffusion cannot be enclosed ({exc}).")
        return self._cache["Z"]

    def _z_provenance(self) -> str:
        if self._Z is not None:
            return "user-supplied"
        if self.sigmas is not None:
            return "exact"
        return "interval" if self._diffusion_Z()[0] is not None else "unavailable"

    @property
    def provenance(self) -> dict:
        """``{"jacobian", "L_x", "L_u", "Z"} -> "user-supplied" | "interval" | "exact" | "estimate" |
        "unavailable"`` (``"unavailable"``: Z of a diffusion callable that cannot be read)."""
        jac = self.jacobian_enclosure().source
        self.L_u  # noqa: B018 - fills the cache
        return {
            "jacobian": jac,
            "L_x": "user-supplied" if self.L_x_given is not None else jac,
            "L_u": "user-supplied" if self.L_u_given is not None else self._cache["L_u"][1],
            "Z": self._z_provenance(),
        }

    def drift_numba(self):
        """The drift compiled with Numba (``numba.njit``), cached on the system.

        Returns
        -------
        numba dispatcher
            ``f(x, u)`` compiled for 1-D float64 arrays.

        Raises
        ------
        ValueError
            If Numba cannot compile ``f`` (the message says why and how to write it).
        """
        if "njit" not in self._cache:
            import numba  # lazy: numba takes about a second to import and only the kernels' callers need it

            try:
                jf = numba.njit(cache=False)(self.f_user)
                x0 = np.ascontiguousarray(self.D.center, dtype=np.float64)
                u0 = np.ascontiguousarray(self._u_sample(), dtype=np.float64)
                y = np.asarray(jf(x0, u0))
                if y.shape != (self.n,):
                    raise ValueError(f"compiled f returned shape {y.shape}")
            except Exception as exc:  # noqa: BLE001
                raise ValueError(
                    "Numba could not compile the drift f(x, u): write it with NumPy operations on 1-D float arrays "
                    "and return np.array([...]) of floats (no Python objects, no SciPy). "
                    f"Numba said: {str(exc).splitlines()[0] if str(exc) else exc!r}"
                ) from exc
            self._cache["njit"] = jf
        return self._cache["njit"]

    def _fingerprint_parts(self):
        f = self.f_user
        code = getattr(f, "__code__", None)
        parts = ["nonlinear", self.n, self.m, getattr(f, "__qualname__", repr(f))]
        if code is not None:
            parts += [code.co_code, repr(code.co_consts), repr(code.co_names)]
            cv = getattr(f, "__closure__", None)
            if cv:
                parts.append(repr([c.cell_contents for c in cv if isinstance(c.cell_contents, (int, float))]))
        if self.sigmas is not None:
            parts.append(self.sigmas.tobytes())
        parts.append(repr(sorted(self.params.items())))
        if self.enclosure != "D":
            parts.append(("enclosure", self.enclosure))
        return parts + self._set_parts()

    def __repr__(self) -> str:
        return f"NonlinearSystem({self.name!r}, n={self.n}, m={self.m}, U={self.U!r}, D={self.D!r})"
