"""Linear systems: the exact discretisation ``xi_bar(tau) = A_d x + B_d u`` and a rigorous bound of its rounding.

``A_d = e^{A tau}`` and ``B_d = int_0^tau e^{A s} ds B`` come from the exponential of the augmented matrix
``[[A, B], [0, 0]] tau``; the bound covers the error of ``scipy.linalg.expm`` (the exponential is enclosed in mpmath
interval arithmetic, when mpmath is installed) and the rounding of the kernel's sums (standard model), about 1e-14 of
the state's size.  docs/integration_error.md.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from stochabs_nb._kernels import abstraction as _k
from stochabs_nb.abstraction._flow_enclosure import _UNIT, _dn, _up
from stochabs_nb.core import coerce as _coerce
from stochabs_nb.abstraction.plan import BuildResult, LatticeArgs, _Chunks, _default_chunk, check_integration_error
from stochabs_nb.sets.grid import GRID_TOL

__all__ = ["build_linear", "discretisation_checked"]


def build_linear(system, grid, plan, progress=None) -> BuildResult:
    """The successors of a linear system on ``grid x U_q`` (exact discretisation ``A_d x + B_d u``).

    Parameters
    ----------
    system : LinearSystem
        The system.
    grid : Grid
        ``[D]_eta``.
    plan : BuildPlan
        The checked arguments (:func:`~stochabs_nb.abstraction.plan.plan_build`).
    progress : bool or None
        As for :func:`~stochabs_nb.abstraction.abstract`.

    Returns
    -------
    BuildResult
        Successors (and, for ``successors="all"``, the boxes of :mod:`.ranges` or with ``plan.relation="csr"`` the
        CSR arrays), the rigorous rounding bound, build statistics.

    Raises
    ------
    NumericalRangeError
        The exact discretisation with this ``tau`` leaves the floating-point range (``e^{A tau}``, ``B_d u`` or the
        rounding bound not finite): use a smaller ``tau``.
    ValueError
        The rounding bound exceeds what the design assumes
        (:func:`~stochabs_nb.abstraction.plan.check_integration_error`).

    References
    ----------
    The transitions of ``S_q`` of Equation (5.1) (``T2``): the grid points within eta of ``xibar(tau)``
    (``successors="all"``, radius eta plus the proved rounding bound) or the nearest one (``"nearest"``, the
    toolkit's default, whose transition radius the sound design uses; docs/sound_theorems.md).  Not from the
    paper: the exact discretisation by the exponential of the augmented matrix and the rigorous bound of its rounding
    (mpmath interval arithmetic; docs/integration_error.md).
    """
    eta, U, successors, cs = plan.eta, plan.inputs, plan.successors, plan.chunk_states
    N, k, n = grid.n_states, U.shape[0], system.n
    idt = grid.index_dtype
    la = LatticeArgs(grid)
    is_box, s2l, l2s, k_lo, shape, strides = la.is_box, la.s2l, la.l2s, la.k_lo, la.shape, la.strides
    succ = np.empty((N, k), dtype=idt)
    chunks = _Chunks(N, cs, progress, f"S_q({getattr(system, 'name', 'system')})")
    R_base = eta * (1.0 + GRID_TOL)
    indptr = indices = boxes = None
    relation = getattr(plan, "relation", "csr")
    if successors == "all" and relation != "csr":
        from stochabs_nb.abstraction import ranges as _r

        ctx = _r.prepare_range(system, grid, plan)
        codes = np.empty((N, k), dtype=ctx.dtype)
        # no flow scratch either: the chunks of the "nearest" build
        chunker = _Chunks(N, nearest_chunk_states(cs, k), progress, chunks.desc)
        boxes = _r.build_linear_boxes(system, grid, plan, succ, codes, chunker.run, ctx)
        stats = {"pairs": N * k, "rigorous": bool(ctx.rigorous)}
        return BuildResult(succ, None, None, float(ctx.max_error), bool(ctx.rigorous), None, None, stats, boxes)
    Ad, C, max_err, rigorous = discretisation_checked(system, grid, plan)
    if successors == "nearest":

        def work(a, b):
            _k.linear_nearest_chunk(a, b, is_box, s2l, l2s, k_lo, shape, strides, eta, Ad, C, succ[a:b])

        # no scratch in this mode: by default chunks of NEAREST_CHUNK_PAIRS pairs (each kernel call ends in a barrier
        # that waits for the slowest thread: a scheduler time slice on a loaded machine, ~2x the kernel at 2^20 pairs)
        _Chunks(N, nearest_chunk_states(cs, k), progress, chunks.desc).run(work)
    else:
        indptr = np.zeros(N * k + 1, dtype=np.int64)
        # the row holds every lattice point within eta of the EXACT flow: radius eta plus the proved rounding bound
        Rc = np.full(min(cs, N) * k, R_base + float(max_err))
        Yc = np.empty((min(cs, N) * k, n))

        def work_count(a, b):
            p = (b - a) * k
            _k.linear_flow_chunk(a, b, is_box, s2l, k_lo, shape, eta, Ad, C, Yc[:p])
            _k.round_chunk(Yc[:p], eta, k_lo, shape, strides, is_box, l2s, succ[a:b].reshape(-1))
            cnt = np.empty(p, dtype=np.int64)
            _k.ball_count(Yc[:p], Rc[:p], eta, k_lo, shape, strides, is_box, l2s, cnt)
            np.cumsum(cnt, out=indptr[a * k + 1 : b * k + 1])
            indptr[a * k + 1 : b * k + 1] += indptr[a * k]

        chunks.run(work_count)
        indices = np.empty(int(indptr[-1]), dtype=idt)

        def work_fill(a, b):
            p = (b - a) * k
            _k.linear_flow_chunk(a, b, is_box, s2l, k_lo, shape, eta, Ad, C, Yc[:p])
            ip = indptr[a * k : b * k + 1] - indptr[a * k]
            _k.ball_fill(
                Yc[:p], Rc[:p], eta, k_lo, shape, strides, is_box, l2s, ip, indices[indptr[a * k] : indptr[b * k]]
            )

        _Chunks(N, cs, False, "").run(work_fill)
    return BuildResult(
        succ, indptr, indices, float(max_err), bool(rigorous), None, None, {"pairs": N * k, "rigorous": bool(rigorous)}
    )


def discretisation_checked(system, grid, plan):
    """``(A_d, C, bound, rigorous)``: the exact discretisation, ``C[j] = B_d u_j`` and the checked rounding bound.

    Parameters
    ----------
    system : LinearSystem
        The system.
    grid : Grid
        ``[D]_eta``.
    plan : BuildPlan
        The plan (``tau``, ``eta``, inputs, mode, ``rtol``).

    Returns
    -------
    tuple
        ``A_d`` (n, n), ``C`` (k, n), the rigorous rounding bound (float) and whether it is proved.

    Raises
    ------
    NumericalRangeError
        A discretisation that leaves the floating-point range (a ``ValueError``; use a smaller ``tau``).
    ValueError
        A rounding bound over what the design assumes
        (:func:`~stochabs_nb.abstraction.plan.check_integration_error`).

    References
    ----------
    Not from the paper: the exact ``xibar(tau) = A_d x + B_d u`` of a linear drift (the flow in the transitions of
    Equation (5.1) (``T2``)) by the exponential of ``[[A, B], [0, 0]] tau``, and an interval enclosure (mpmath) of
    the error of ``scipy.linalg.expm`` and of the kernel's sums (docs/integration_error.md).
    """
    tau, eta, U = plan.tau, plan.eta, plan.inputs
    Ad, Bd = _discretise(system, tau)
    C = _input_offsets(Bd, U)
    with np.errstate(all="ignore"):
        max_err, rigorous = _linear_error_bound(system, tau, Ad, Bd, C, U, grid)
    if not (np.all(np.isfinite(C)) and math.isfinite(max_err)):
        raise _coerce.NumericalRangeError(
            f"The exact discretisation with tau={tau:g} leaves the floating-point range (B_d u or the rounding "
            f"bound of A_d x + B_d u is not finite: {max_err!r}); use a smaller tau (the sampling time)."
        )
    check_integration_error(system, eta, plan.successors, max_err, rigorous, None, plan.rtol)
    return Ad, C, float(max_err), bool(rigorous)


#: least pairs per kernel call of the ``"nearest"`` build (about 0.03 s of the kernel on 2 cores)
NEAREST_CHUNK_PAIRS = 1 << 24


def nearest_chunk_states(chunk_states, n_inputs):
    """States per kernel call of the ``"nearest"`` build.

    The plan's default chunk (``_default_chunk``: 2^20 pairs, sized for the ``"all"`` mode's scratch) is raised to
    ``NEAREST_CHUNK_PAIRS`` pairs; a ``chunk_size`` the caller chose (any other value) is kept.

    Parameters
    ----------
    chunk_states : int
        The plan's chunk (``BuildPlan.chunk_states``).
    n_inputs : int
        Inputs per state.

    Returns
    -------
    int
        The states per call.
    """
    if int(chunk_states) != _default_chunk(n_inputs, True):
        return int(chunk_states)
    return max(int(chunk_states), -(-NEAREST_CHUNK_PAIRS // max(int(n_inputs), 1)))


def _discretise(system, tau):
    """Exact discretisation ``A_d = e^{A tau}``, ``B_d = int_0^tau e^{A s} ds B`` via the augmented matrix.

    A ``tau`` so large (or small) that ``[[A, B], [0, 0]] tau`` or its exponential leaves the floating-point
    range is refused (a :class:`~stochabs_nb.core.coerce.NumericalRangeError`, a ValueError naming ``tau``): its
    successors would be garbage (NaN rounded to the sink), never an abstraction.
    """
    n, m = system.n, system.m
    M = np.zeros((n + m, n + m))
    M[:n, :n] = system.A
    M[:n, n:] = system.B
    hint = "use a smaller tau (the sampling time): e^{A tau} must be representable in floating point"
    with np.errstate(all="ignore"), _coerce.numeric(f"The exact discretisation e^(A tau) with tau={tau:g}", hint):
        Mt = M * tau
        if not np.all(np.isfinite(Mt)):
            raise OverflowError("[[A, B], [0, 0]] * tau overflows")
        E = expm(Mt)
        if not np.all(np.isfinite(E)):
            raise OverflowError("e^(A tau) has non-finite entries")
    return np.ascontiguousarray(E[:n, :n]), np.ascontiguousarray(E[:n, n:])


def _input_offsets(Bd, inputs):
    """``C[j] = B_d u_j`` accumulated column by column from zero (the reference does the same)."""
    k, m = inputs.shape
    C = np.zeros((k, Bd.shape[0]))
    for l in range(m):
        C = C + Bd[:, l][None, :] * inputs[:, l][:, None]
    return np.ascontiguousarray(C)


def _linear_error_bound(system, tau, Ad, Bd, C, U, grid):
    """``(bound, rigorous)``: a bound of ``|computed A_d x + c_j - (e^{A tau} x + B_d u_j)|_inf`` over the grid.

    The exact ``e^{M tau}`` of the augmented matrix is enclosed in mpmath interval arithmetic
    (scaling and squaring of a Taylor polynomial with its remainder bound), so the bound covers the
    error of ``scipy.linalg.expm`` and the rounding of the kernel's sums (standard model,
    ``gamma_j = j u / (1 - j u)``).  Falls back to the former estimate (``rigorous=False``) if
    the enclosure fails.
    """
    n, m = system.n, system.m
    u = _UNIT
    key = (np.asarray(system.A, dtype=float).tobytes(), np.asarray(system.B, dtype=float).tobytes(), float(tau))
    Eenc = _EXPM_CACHE.get(key)
    if Eenc is None:
        try:
            Eenc = _expm_enclosure(system.A, system.B, tau)
        except Exception:  # noqa: BLE001 - a failed enclosure only loses rigour
            Eenc = None
        if Eenc is not None:
            if len(_EXPM_CACHE) >= 64:
                _EXPM_CACHE.pop(next(iter(_EXPM_CACHE)))
            _EXPM_CACHE[key] = Eenc
    Xmax = (
        np.max(
            np.abs(np.array([np.asarray(grid.k_lo), np.asarray(grid.k_lo) + np.asarray(grid.shape) - 1], dtype=float)),
            axis=0,
        )
        * grid.eta
        * (1 + 2 * u)
    )
    Umax = np.max(np.abs(U), axis=0) if m else np.zeros(0)
    absA = np.abs(Ad)
    if Eenc is None:
        scale = np.max(np.sum(absA, axis=1)) * system.D.sup_norm() + float(np.max(np.abs(C)))
        return float(4.0 * (n + 2) * np.finfo(float).eps * scale), False
    lo, hi = Eenc
    dAd = np.maximum(np.abs(Ad - lo[:n, :n]), np.abs(hi[:n, :n] - Ad))
    dBd = np.maximum(np.abs(Bd - lo[:n, n:]), np.abs(hi[:n, n:] - Bd)) if m else np.zeros((n, 0))
    g = lambda j: j * u / (1 - j * u)  # noqa: E731
    absC = np.max(np.abs(C), axis=0)
    err = (
        dAd @ Xmax
        + (dBd @ Umax if m else 0.0)
        + g(n + 1) * (absA @ Xmax + absC)
        + (g(2 * m) * (np.abs(Bd) @ Umax) if m else 0.0)
    )
    return float(_up(np.max(err) * (1 + 1e-9) + 1e-300)), True


#: interval enclosures of e^{M tau} by (A, B, tau) (about 0.1 s each in mpmath)
_EXPM_CACHE: dict = {}


def _expm_enclosure(A, B, tau, prec=113):
    """Interval enclosure ``(lo, hi)`` (float arrays) of ``exp([[A, B], [0, 0]] tau)`` (mpmath ``iv``)."""
    from mpmath import iv  # optional (a test dependency): without it the bound is the former estimate

    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    n, m = A.shape[0], B.shape[1]
    d = n + m
    Mf = np.zeros((d, d))
    Mf[:n, :n] = A
    Mf[:n, n:] = B
    old = iv.prec
    iv.prec = prec
    try:
        t = iv.mpf(float(tau))
        nrm = float(np.max(np.sum(np.abs(Mf), axis=1))) * float(tau)
        s = max(0, int(math.ceil(math.log2(max(nrm, 1e-300) / 0.25)))) if nrm > 0.25 else 0
        scale = iv.mpf(2) ** (-s)
        X = iv.matrix(d, d)
        for i in range(d):
            for j in range(d):
                X[i, j] = iv.mpf(float(Mf[i, j])) * t * scale
        K = 24
        T = iv.eye(d)
        term = iv.eye(d)
        for q in range(1, K + 1):
            term = term * X / q
            T = T + term
        # remainder: ||sum_{q > K} X^q / q!||_inf <= r^{K+1} / (K+1)! / (1 - r / (K+2)),  r = ||X||_inf
        r = max(sum(float(abs(X[i, j]).b) for j in range(d)) for i in range(d)) * (1 + 1e-12)
        rem = r ** (K + 1) / math.factorial(K + 1) / (1 - r / (K + 2)) * (1 + 1e-9)
        for i in range(d):
            for j in range(d):
                T[i, j] = T[i, j] + iv.mpf([-rem, rem])
        for _ in range(s):
            T = T * T
        lo = np.array([[float(T[i, j].a) for j in range(d)] for i in range(d)])
        hi = np.array([[float(T[i, j].b) for j in range(d)] for i in range(d)])
        lo, hi = _dn(lo), _up(hi)
    finally:
        iv.prec = old
    return lo, hi
