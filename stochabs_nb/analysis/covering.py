"""The covering radius of the grid ``[D]_eta`` and the largest eta whose radius meets a bound.

:func:`covering_radius` is the radius of the initial-state relation of the sound convention (the paper uses eta);
:func:`largest_eta_with_cover` the largest eta whose radius meets the initial condition of a rule.  Used by
:func:`stochabs_nb.analysis.design.design` (and re-exported there).

Layer: analysis (imports sets and core only).
"""

from __future__ import annotations

import math

import numpy as np

from stochabs_nb.core import coerce
from stochabs_nb.sets.boxes import FiniteSet, as_set
from stochabs_nb.sets.grid import GRID_TOL

__all__ = ["covering_radius", "largest_eta_with_cover"]


def _box_cover(lo: np.ndarray, hi: np.ndarray, etas: np.ndarray) -> np.ndarray:
    """Exact inf-norm covering radius of ``[B]_eta`` within the box ``B = [lo, hi]``, for each eta of ``etas``.

    Per axis the grid points ``k eta`` (``k_lo..k_hi``, :func:`stochabs_nb.grid.axis_range`) leave the gaps
    ``k_lo eta - lo`` and ``hi - k_hi eta`` at the ends and ``eta/2`` between neighbours; the inf-norm covering
    radius of the product grid is the largest of these over the axes.  ``inf`` where an axis has no point.
    """
    etas = np.atleast_1d(np.asarray(etas, dtype=float))
    out = np.zeros(etas.shape)
    for a, b in zip(lo, hi):
        qa, qb = a / etas, b / etas
        k_lo = np.ceil(qa - GRID_TOL * np.maximum(1.0, np.abs(qa)))
        k_hi = np.floor(qb + GRID_TOL * np.maximum(1.0, np.abs(qb)))
        gap = np.maximum(np.maximum(k_lo * etas - a, b - k_hi * etas), 0.0)
        gap = np.where(k_hi > k_lo, np.maximum(gap, 0.5 * etas), gap)
        gap = np.where(k_hi < k_lo, np.inf, gap)
        out = np.maximum(out, gap)
    return out


def covering_radius(domain, eta: float) -> float:
    """Covering radius ``sup_{x in D} min_{x_q in [D]_eta} ||x - x_q||_inf`` of the origin-aligned grid.

    Exact for a box (``<= eta``; ``eta/2`` where the box's faces lie on the lattice).  For a union of boxes the
    largest covering radius of its members by their own grids (an upper bound: ``[A_j]_eta`` is a subset of
    ``[A]_eta``, and every point of ``A`` lies in some ``A_j``).

    Parameters
    ----------
    domain : Box or BoxUnion
        The set ``D`` (anything :func:`~stochabs_nb.sets.boxes.as_set` reads).
    eta : float
        ``0 < eta <= span(domain)``.

    Returns
    -------
    float
        The covering radius (``<= eta``).

    Raises
    ------
    InputError
        ``domain`` is not a set :func:`~stochabs_nb.sets.boxes.as_set` can read, or ``eta`` is not a positive
        number.
    ValueError
        A finite set, or ``eta`` above ``span(domain)``.

    References
    ----------
    The grid ``[D]_eta`` and ``span`` of Section 2.1 (``II.A``), whose balls of radius eta cover ``D``.  The sound
    convention relates each initial state to a grid point within this exact radius: in the initial condition
    Equation (5.3) (``bisim_cond1``) of Theorem 5.1 (``main_theorem``), where the paper uses eta, and in the initial
    condition ``cover <= eps`` it adds to Theorem 5.3 (``main_theorem2``) (docs/sound_theorems.md).
    """
    dom = as_set(domain, "domain")
    if isinstance(dom, FiniteSet):
        raise ValueError("A finite set has no grid: its covering radius is 0 (every point is a grid point).")
    eta = coerce.real("eta", eta, positive=True, hint=f"eta must lie in (0, span(D)] = (0, {dom.span:g}].")
    if eta > dom.span * (1 + GRID_TOL):
        raise ValueError(f"eta must lie in (0, span(D)] = (0, {dom.span:g}], got {eta}.")
    return float(max(_box_cover(b.lo, b.hi, np.array([eta]))[0] for b in dom.boxes))


def _cover_many(dom, etas: np.ndarray) -> np.ndarray:
    out = np.zeros(np.shape(etas))
    for b in dom.boxes:
        out = np.maximum(out, _box_cover(b.lo, b.hi, etas))
    return out


def largest_eta_with_cover(domain, c: float, eta_hi: float) -> float:
    """Largest ``eta <= eta_hi`` with ``covering_radius(domain, eta) <= c`` (0 if none).

    The covering radius is piecewise linear in eta: between the breakpoints ``lo_i/k``, ``hi_i/k`` (where a
    face's nearest multiple changes) it is the maximum of ``k_lo eta - lo``, ``hi - k_hi eta`` and ``eta/2``.
    The largest feasible eta is therefore ``eta_hi``, ``2c``, a breakpoint (or just below one), or a root
    ``(c + lo)/k``, ``(hi - c)/k``; every candidate in ``(min(c, eta_hi), min(eta_hi, 2c)]`` is evaluated exactly
    (above ``2c`` two grid points on an axis already leave a gap ``eta/2 > c``, and one point per axis needs
    ``span <= 2c``).  ``eta <= c`` is always feasible (``covering radius <= eta``).

    Parameters
    ----------
    domain : Box or BoxUnion
        The set ``D`` (anything :func:`~stochabs_nb.sets.boxes.as_set` reads, but a finite set).
    c : float
        The largest covering radius allowed.
    eta_hi : float
        Upper end of the search (capped at ``span(domain)``).

    Returns
    -------
    float
        The largest such eta (``0.0`` when ``c <= 0`` or ``eta_hi <= 0``).

    Raises
    ------
    InputError
        ``domain`` is not a set :func:`~stochabs_nb.sets.boxes.as_set` can read; ``c`` is not a finite real number
        or ``eta_hi`` not a real number.
    ValueError
        ``domain`` is a finite set (it has no grid, as for :func:`covering_radius`).

    References
    ----------
    The grid ``[D]_eta`` of Section 2.1 (``II.A``); the largest eta whose exact covering radius meets an initial
    condition of the sound convention (Equation (5.3) (``bisim_cond1``) of Theorem 5.1 (``main_theorem``), or the
    ``cover <= eps`` it adds to Theorem 5.3 (``main_theorem2``); docs/sound_theorems.md).  The piecewise-linear
    search is a design choice of the toolkit.
    """
    dom = as_set(domain, "domain")
    if isinstance(dom, FiniteSet):
        raise ValueError("A finite set has no grid: its covering radius is 0 (every point is a grid point).")
    c = coerce.real("c", c, hint="c is the largest covering radius allowed.")
    eta_hi = coerce.real("eta_hi", eta_hi, finite=False, hint="eta_hi is the upper end of the search.")
    eta_hi = float(min(eta_hi, dom.span))
    if not (c > 0 and eta_hi > 0):
        return 0.0
    tol = 1 + 1e-12
    if _cover_many(dom, np.array([eta_hi]))[0] <= c * tol:
        return eta_hi
    L, U = min(c, eta_hi), min(eta_hi, 2 * c)
    if U <= L:
        return L
    cands = [np.array([U, 2 * c, L])]
    total = 0
    for b in dom.boxes:
        for X in np.concatenate([b.lo, b.hi, b.lo + c, b.hi - c]):
            if X == 0:
                continue
            ka, kb = sorted((X / U, X / L))
            if not (math.isfinite(ka) and math.isfinite(kb)) or total + (kb - ka) + 2 > 4_000_000:
                return L  # too many pieces to scan (a huge grid): fall back to the always-valid eta = c
            k = np.arange(math.floor(ka), math.ceil(kb) + 1, dtype=float)
            k = k[k != 0]
            total += k.size
            e = X / k
            cands.append(e[(e > L) & (e <= U)])
    e = np.concatenate(cands)
    e = np.concatenate([e, e * (1 - 1e-12)])
    e = e[(e > 0) & (e <= eta_hi)]
    ok = e[_cover_many(dom, e) <= c * tol]
    return float(max(ok.max(), L)) if ok.size else L
