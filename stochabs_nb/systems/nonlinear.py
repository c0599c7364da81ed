"""Nonlinear stochastic control systems ``d xi = f(xi, u) dt + sigma(xi) dW`` with a user drift."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from stochabs_nb.core.coerce import InputError, integer, real
from stochabs_nb.sets.boxes import FiniteSet, SetLike
from stochabs_nb.sets.intervals import Interval, IntervalDomainError
from stochabs_nb.systems.expression import UnsupportedDrift, diffusion_expression, drift_expression, enclose_jacobian


from stochabs_nb.systems.system import (
    JacobianEnclosure,
    System,
    _batch,
    _bounds_pair,
    _call_user,
    _capped_vertices,
    _choice,
    _domain,
    _input,
    _inputs,
    _name,
    _sigmas,
    _state,
    inf_norm,
)

__all__ = ["NonlinearSystem"]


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

    References
    ----------
    Definition 2.1 (``Def_control_sys``) and Equation (2.1) (``eq0``): a stochastic control system with a nonlinear
    drift f and a linear diffusion; the pendulum of Equation (6.1) (``example``) is one.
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
            raise InputError("f must be a callable f(x, u) returning the drift as an array of length n.")
        enclosure = _choice(
            "enclosure", enclosure, ("D", "global"), hint="'D': constants valid on D; 'global': valid on R^n."
        )
        n = integer("n", n, low=1, hint="n is the state dimension (an integer >= 1).")
        m = integer("m", m, low=0, hint="m is the input dimension (an integer >= 0).")
        for nm, fn in (("diffusion", diffusion), ("jacobian", jacobian)):
            if fn is not None and not callable(fn):
                raise InputError(f"{nm} must be a callable or None, got {type(fn).__name__}.")
        if params is not None and not isinstance(params, Mapping):
            raise InputError(f"params must be a dict (or None), got {type(params).__name__}.")
        name = _name(name)
        hint_l = "It is a Lipschitz constant (inf-norm) over D x U, trusted as given: a finite number >= 0, or None."
        L_x = real("L_x", L_x, nonnegative=True, allow_none=True, hint=hint_l)
        L_u = real("L_u", L_u, nonnegative=True, allow_none=True, hint=hint_l)
        Z = real("Z", Z, nonnegative=True, allow_none=True, hint="It is the Lipschitz constant of sigma, or None.")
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
            if isinstance(jacobian_bounds, (str, bytes)) or not hasattr(jacobian_bounds, "__len__"):
                raise InputError(
                    f"jacobian_bounds must be a pair (Jlo, Jhi) of ({n}, {n}) arrays, got {jacobian_bounds!r}."
                )
            if len(jacobian_bounds) != 2:
                raise InputError(
                    f"jacobian_bounds must be a pair (Jlo, Jhi) of ({n}, {n}) arrays, got {len(jacobian_bounds)} items."
                )
            jl, jh = _bounds_pair(
                jacobian_bounds[0],
                jacobian_bounds[1],
                "jacobian_bounds Jlo",
                "jacobian_bounds Jhi",
                "jacobian_bounds",
                n,
                finite=True,
            )
            jacobian_bounds = (jl, jh)
        object.__setattr__(self, "jacobian_bounds", jacobian_bounds)
        object.__setattr__(self, "L_x_given", L_x)
        object.__setattr__(self, "L_u_given", L_u)
        object.__setattr__(self, "_Z", Z)
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "is_linear", False)
        object.__setattr__(self, "params", dict(params or {}))
        object.__setattr__(self, "enclosure", enclosure)
        object.__setattr__(self, "_cache", {})
        # validate the drift (and a diffusion callable) on the centre of D
        x0 = self.D.center
        u0 = self._u_sample()
        where = f"x={x0.tolist()}, u={u0.tolist()}"
        _call_user("f(x, u)", f, (x0.copy(), u0.copy()), (n,), where)
        if sig is None:
            s0 = _call_user("diffusion sigma(x)", diffusion, (x0.copy(),), None, f"x={x0.tolist()}")
            if s0.ndim != 2 or s0.shape[0] != n:
                raise InputError(
                    f"diffusion sigma(x) must return an ({n}, p) matrix (p Brownian motions; p = 1: "
                    f"np.array([[s_1], ..., [s_n]])), got shape {s0.shape} at x={x0.tolist()}."
                )
        if jacobian is not None:
            _call_user("jacobian(x, u)", jacobian, (x0.copy(), u0.copy()), (n, n), where)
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
        x, u = _state(x, self.n), _input(u, self.m)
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
        X, u = _batch(X, u, self.n, self.m)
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
        return np.asarray(self.diffusion(_state(x, self.n)), dtype=float)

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
        x, u = _state(x, self.n), _input(u, self.m)
        if self.jacobian_fn is not None:
            return np.asarray(self.jacobian_fn(x, u), dtype=float)
        return _fd_jacobian(self.f, x, u, self.n)

    def _samples(self, k: int = 2000, seed: int = 0):
        rng = np.random.default_rng(seed)
        X = np.concatenate([_capped_vertices(self.D), self.D.sample(k, rng)])
        if isinstance(self.U, FiniteSet):
            Uv = self.U.points
        elif self.m:
            Uv = np.concatenate([_capped_vertices(self.U), self.U.sample(16, rng)])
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
        method = _choice("method", method, ("auto", "interval", "sampled"))
        samples = integer("samples", samples, low=1, high=10_000_000, hint="It is the sample size of an estimate.")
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
                from stochabs_nb.systems.codegen import numba_reason

                raise UnsupportedDrift(
                    "Numba could not compile the drift f(x, u): write it with NumPy operations on 1-D float arrays "
                    "and return np.array([...]) of floats (no Python objects, no SciPy). "
                    f"Numba said: {numba_reason(exc)}"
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
