"""Stochastic control systems ``d xi = f(xi, u) dt + sigma(xi) dW`` (Definition 2.1 (`Def_control_sys`)).

Two classes:

* :class:`LinearSystem` -- ``f(x, u) = A x + B u`` and ``sigma(x) = [sigma_1 x ... sigma_p x]``
  (Corollary 3.5 (`corollary`), Corollary 3.10 (`corollary1`));
* :class:`NonlinearSystem` -- a user drift ``f(x, u)`` (a plain Python function on 1-D
  arrays, compiled with Numba for the kernels), a diffusion that is either linear
  (``sigmas``) or a callable, a Jacobian given or by central finite differences, and an
  interval enclosure of the Jacobian over ``D x U`` for the contraction LMI (Remark after
  Corollary 3.5 (`corollary`), Equation (3.9) (`contraction`)).

Both carry the input set ``U`` and the domain of interest ``D`` (Section `existence`),
and the Lipschitz constants ``L_x``, ``L_u`` and ``Z`` of Definition 2.1 (`Def_control_sys`) with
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
from typing import Optional


import numpy as np

from stochabs_nb.core import memory as _memory
from stochabs_nb.core.coerce import InputError, choice, real, real_array
from stochabs_nb.sets.boxes import FiniteSet, SetLike, as_set
from stochabs_nb.sets.grid import Grid

__all__ = ["System", "JacobianEnclosure", "inf_norm"]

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

    Raises
    ------
    InputError
        If ``lo`` or ``hi`` is not a square real matrix (the two of one shape), contains NaN, has ``lo > hi``
        somewhere, ``lo = +inf`` or ``hi = -inf``; ``rigorous`` is not a bool; ``source`` or ``scope`` is not one of
        the values above; or ``dfdu`` is not a ``(2, n, m)`` array without NaN.

    References
    ----------
    Equation (3.9) (``contraction``): the matrix inequality of the Remark after Corollary 3.5 (``corollary``) is asked
    for every Jacobian ``df/dx(z, u)``; ``certify`` imposes it at the vertices of this entrywise enclosure, and the
    Lipschitz constants ``L_x``, ``L_u`` of Definition 2.1 (``Def_control_sys``) follow from it by the mean value
    theorem (docs/enclosures.md).
    """

    def __new__(cls, lo, hi, rigorous, source="estimate", scope="D", message="", dfdu=None):
        lo, hi = _bounds_pair(lo, hi, "lo", "hi", "JacobianEnclosure")
        if not isinstance(rigorous, (bool, np.bool_)):
            raise InputError(f"rigorous must be True or False, got {rigorous!r}.")
        source = _choice("source", source, ("exact", "user-supplied", "interval", "estimate"))
        scope = _choice("scope", scope, ("D", "global"))
        if dfdu is not None:
            dfdu = real_array("dfdu", dfdu, finite=False, allow_empty=True)
            if dfdu.ndim != 3 or dfdu.shape[:2] != (2, lo.shape[0]) or np.any(np.isnan(dfdu)):
                raise InputError(f"dfdu must be a (2, {lo.shape[0]}, m) array [lo, hi] without NaN, got {dfdu.shape}.")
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
    """Induced infinity norm of a matrix (max row sum), or the inf-norm of a vector (errata E8).

    Parameters
    ----------
    M : array_like
        A matrix ``(r, c)`` or a vector.

    Returns
    -------
    float
        ``max_i sum_j |M_ij|`` (a matrix), ``max_i |M_i|`` (a vector); 0 for an empty one.

    Raises
    ------
    InputError
        If ``M`` is not real (a string, complex, None), has more than two dimensions, or contains NaN.

    References
    ----------
    Section 2.1 (``II.A``): the paper's norms, ``||x|| = max_i |x_i|`` and ``||M|| = max_i sum_j |m_ij|``, used
    throughout (errata E8 (docs/errata.md)).
    """
    M = real_array("M", M, finite=False, allow_empty=True)
    if M.ndim > 2:
        raise InputError(f"M must be a matrix or a vector, got shape {M.shape}.")
    if np.any(np.isnan(M)):
        raise InputError("M must not contain NaN.")
    if M.ndim == 0:
        return float(abs(M))
    if M.ndim == 1:
        return float(np.max(np.abs(M))) if M.size else 0.0
    return float(np.max(np.sum(np.abs(M), axis=1))) if M.size else 0.0


def _bounds_pair(lo, hi, lname: str, hname: str, what: str, n=None, finite: bool = False):
    """Two (n, n) arrays ``lo <= hi`` entrywise, no NaN (infinite entries allowed unless ``finite``: an unbounded
    enclosure)."""
    lo = real_array(lname, lo, finite=False)
    hi = real_array(hname, hi, finite=False)
    want = (n, n) if n is not None else (lo.shape[0], lo.shape[0]) if lo.ndim == 2 else None
    for nm, a in ((lname, lo), (hname, hi)):
        if a.ndim != 2 or (want is not None and a.shape != want) or a.shape[0] != a.shape[1]:
            shape = f"({want[0]}, {want[1]})" if want is not None else "(n, n)"
            raise InputError(f"{what}: {nm} must be a square {shape} matrix, got shape {a.shape}.")
        if finite and not np.all(np.isfinite(a)):
            raise InputError(
                f"{what}: {nm} must be finite (NaN and +-inf bound nothing: no Lipschitz constant follows from them); "
                "leave it out to have the enclosure computed."
            )
        if np.any(np.isnan(a)):
            raise InputError(f"{what}: {nm} contains NaN; give numbers (+-inf for an unbounded entry).")
    if lo.shape != hi.shape:
        raise InputError(f"{what}: {lname} has shape {lo.shape} but {hname} has shape {hi.shape}.")
    if np.any(lo > hi):
        i, j = (int(v) for v in np.argwhere(lo > hi)[0])
        raise InputError(f"{what}: {lname} <= {hname} entrywise is needed, got {lo[i, j]} > {hi[i, j]} at ({i}, {j}).")
    if np.any(lo == np.inf) or np.any(hi == -np.inf):
        raise InputError(f"{what}: a lower bound cannot be +inf nor an upper bound -inf.")
    lo.setflags(write=False)
    hi.setflags(write=False)
    return lo, hi


def _matrix(M, name: str, shape=None, allow_empty: bool = False) -> np.ndarray:
    a = real_array(name, M, allow_empty=True)
    if a.ndim == 1 and shape is not None and len(shape) == 2 and shape[1] == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise InputError(f"{name} must be a 2-D matrix, got an array of shape {a.shape}.")
    if shape is not None:
        for k, (got, want) in enumerate(zip(a.shape, shape)):
            if want is not None and got != want:
                want = tuple(s if s is not None else "*" for s in shape)
                raise InputError(f"{name} has shape {a.shape}, expected {want}.")
    if a.size == 0 and not allow_empty:
        raise InputError(f"{name} must not be empty, got shape {a.shape}.")
    a.setflags(write=False)
    return a


def _sigmas(sigmas, n: int) -> np.ndarray:
    hint = (
        f"sigmas must be a list of p matrices of shape ({n}, {n}) (sigma(x) = [sigma_1 x ... sigma_p x]); "
        "give [] (or None) for a noise-free system."
    )
    if sigmas is None or (isinstance(sigmas, (list, tuple)) and len(sigmas) == 0):
        out = np.zeros((0, n, n))
    else:
        if isinstance(sigmas, (list, tuple)) and not all(
            isinstance(si, (np.ndarray, list, tuple)) for si in sigmas
        ):  # a list of numbers is not a list of matrices
            bad = next(si for si in sigmas if not isinstance(si, (np.ndarray, list, tuple)))
            raise InputError(f"sigmas must be a list of ({n}, {n}) matrices, got an element {bad!r}. {hint}")
        s = real_array("sigmas", sigmas, allow_empty=True, hint=hint)
        if s.ndim == 2:
            s = s[None]
        if s.ndim != 3 or s.shape[1:] != (n, n):
            raise InputError(f"sigmas has shape {s.shape}, not (p, {n}, {n}). {hint}")
        out = s
    out.setflags(write=False)
    return out


def _inputs(U, m: int) -> SetLike:
    Us = as_set(U, "U")
    if Us.dim != m:
        raise InputError(f"U has dimension {Us.dim} but the system has m={m} inputs.")
    return Us


def _domain(D, n: int) -> SetLike:
    Ds = as_set(D, "D")
    if isinstance(Ds, FiniteSet):
        raise InputError("D must be a box or a union of boxes, not a finite set.")
    if Ds.dim != n:
        raise InputError(f"D has dimension {Ds.dim} but the system has n={n} states.")
    return Ds


def _state(x, n: int, name: str = "x") -> np.ndarray:
    """One state ``(n,)`` (or a stack ``(..., n)``) as floats; complex, strings and wrong lengths refused."""
    a = x if isinstance(x, np.ndarray) and x.dtype == np.float64 else real_array(name, x, finite=False)
    if a.ndim == 0 or a.shape[-1] != n:
        raise InputError(f"{name} must have length {n} (one entry per state), got shape {a.shape}.")
    return a


def _input(u, m: int, name: str = "u") -> np.ndarray:
    a = (
        u
        if isinstance(u, np.ndarray) and u.dtype == np.float64
        else real_array(name, u, finite=False, allow_empty=True)
    )
    a = np.atleast_1d(a)
    if a.shape[-1] != m:
        raise InputError(f"{name} must have length {m} (one entry per input), got shape {a.shape}.")
    return a


def _batch(X, u, n: int, m: int):
    X = real_array("X", X, finite=False, allow_empty=True)
    if X.ndim != 2 or X.shape[1] != n:
        raise InputError(f"X must be an (N, {n}) array of states, got shape {X.shape}.")
    u = real_array("u", u, finite=False, allow_empty=True)
    if u.ndim == 0:
        u = u[None]
    if u.shape[-1] != m or u.ndim > 2 or (u.ndim == 2 and u.shape[0] not in (1, X.shape[0])):
        raise InputError(f"u must have shape ({m},) or ({X.shape[0]}, {m}), got {u.shape}.")
    return X, np.broadcast_to(u, (X.shape[0], m))


def _call_user(what: str, fn, args, shape, where: str) -> np.ndarray:
    """Call the user's ``f`` / ``sigma``; its exceptions and non-numeric results become a ValueError naming it."""
    try:
        out = fn(*args)
    except Exception as exc:  # noqa: BLE001 - report what the user's function did
        raise InputError(f"Calling {what} at {where} failed: {type(exc).__name__}: {exc}") from exc
    if out is None:
        raise InputError(f"{what} at {where} returned None; it must return an array (np.array([...])).")
    try:
        raw = np.asarray(out)
        if np.iscomplexobj(raw):
            raise InputError(f"{what} at {where} returned complex values; it must return real numbers.")
        y = np.asarray(raw, dtype=float)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(
            f"{what} at {where} returned {type(out).__name__}, not an array of real numbers ({exc})."
        ) from None
    if shape is not None and y.shape != shape:
        raise InputError(f"{what} at {where} must return an array of shape {shape}, got shape {y.shape}.")
    if not np.all(np.isfinite(y)):
        raise InputError(f"{what} returned non-finite values {y.tolist()} at {where}.")
    return y


def _capped_vertices(S, cap: int = 1024, seed: int = 0) -> np.ndarray:
    """The vertices of a set's boxes, or (beyond ``cap`` per box) ``cap`` seeded random vertices of each box,
    corners ``lo`` and ``hi`` included: sample points for checks, never an enumeration of 2^n vertices."""
    if isinstance(S, FiniteSet):
        return np.array(S.points)
    if S.n_vertices <= cap:
        return S.vertices()
    rng = np.random.default_rng(seed)
    out = []
    for b in S.boxes:
        bits = rng.integers(0, 2, size=(cap, b.dim)).astype(bool)
        bits[0], bits[1] = False, True
        out.append(np.where(bits, b.hi[None, :], b.lo[None, :]))
    return np.concatenate(out)


def _choice(name: str, value, options, hint: str = ""):
    return choice(name, value, options, hint=hint)


def _name(name) -> str:
    if not isinstance(name, str):
        raise InputError(f"name must be a string, got {type(name).__name__}.")
    return name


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
    name : str
        A name for messages and reports.
    is_linear : bool
        Whether the drift is ``A x + B u``.

    References
    ----------
    Definition 2.1 (``Def_control_sys``): a stochastic control system with input set ``U``, drift ``f`` and
    diffusion ``sigma``, whose solution processes solve Equation (2.1) (``eq0``), and its Lipschitz constants
    ``L_x``, ``L_u`` and ``Z``; the compact domain ``D`` and the assumptions ``f(0, 0) = 0``, ``sigma(0) = 0`` of
    Lemma 3.7 (``lemma3``) and Lemma 3.9 (``lem:moment est``) (:meth:`check_origin`).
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
        x = _state(x, self.n)
        if self.sigmas is None:
            raise NotImplementedError
        return np.stack([s @ x for s in self.sigmas], axis=-1) if self.p else np.zeros((self.n, 0))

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
        """Lipschitz constant of sigma in the inf-norm (Definition 2.1 (`Def_control_sys`))."""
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
            If either fails (the moment bounds of Lemma 3.7 (`lemma3`), Lemma 3.9 (`lem:moment est`) and
            Corollary 3.10 (`corollary1`) need both).
        """
        tol = real("tol", tol, nonnegative=True)
        z = np.zeros(self.n)
        u0 = np.zeros(self.m)
        f0 = _call_user("f", self.f, (z, u0), (self.n,), "x=0, u=0")
        if np.max(np.abs(f0)) > tol:
            raise ValueError(
                f"f(0, 0) = {f0.tolist()} != 0: the moment bounds of Section 3 need the origin to be an equilibrium "
                "(shift the coordinates so that it is)."
            )
        if self.sigmas is None:
            s0 = _call_user("sigma", self.sigma, (z,), None, "x=0")
            if s0.size and np.max(np.abs(s0)) > tol:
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
        hint = (
            "The input set U is a box: give a positive input quantisation mu (U_q = [U]_mu), "
            "or describe U as a FiniteSet (Remark 5.6 (remark5))."
        )
        if mu is None:
            raise InputError(hint)
        mu = real("mu", mu, hint=hint)
        if mu <= 0:
            raise InputError(f"mu must be positive, got {mu:g}. {hint}")
        g = Grid(self.U, mu, name="mu", setname="U")
        limit = _memory.budget(None)
        need = float(g.n_states) * self.m * 8 * 3
        if need > limit:
            fit = min(self.U.span, mu * (need / limit) ** (1.0 / max(1, self.m)) * 1.05)
            _memory.require(
                need,
                f"the input grid U_q = [U]_mu with mu={mu:g} ({float(g.n_states):.3g} inputs)",
                limit,
                suggestion=f"Choose mu >= {fit:.4g}, or describe U as a FiniteSet.",
            )
        return g.points()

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
        X, u = _batch(X, u, self.n, self.m)
        return np.stack([np.asarray(self.f(x, uu), dtype=float) for x, uu in zip(X, u)]) if X.size else X.copy()


def __getattr__(name):
    """Compat: ``LinearSystem`` and ``NonlinearSystem`` live in :mod:`.linear` and :mod:`.nonlinear` now.

    Parameters
    ----------
    name : str
        The attribute asked for.

    Returns
    -------
    type
        The class, from its own module.
    """
    if name == "LinearSystem":
        from stochabs_nb.systems.linear import LinearSystem

        return LinearSystem
    if name == "NonlinearSystem":
        from stochabs_nb.systems.nonlinear import NonlinearSystem

        return NonlinearSystem
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
