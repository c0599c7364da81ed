"""The symbolic model ``S_q(Sigma)`` of Equation (5.1) (``T2``) (Section 5 (``existence``)).

Given a stochastic control system ``Sigma`` and quantisation parameters
``q = (tau, eta, mu)``, the finite system ``S_q(Sigma)`` has

* states ``X_q = [R^n]_eta``, restricted to the domain of interest: ``[D]_eta`` (the
  origin-aligned grid of :class:`~stochabs_nb.sets.grid.Grid`);
* inputs ``U_q = [U]_mu`` (or ``U_q = U`` for a finite input set, Remark 5.6 (``remark5``));
* transitions ``x_q --u_q--> x'_q`` whenever ``||xi_bar_{x_q u_q}(tau) - x'_q|| <= eta``,
  where ``xi_bar`` solves the *noise-free* ODE ``d/dt xi_bar = f(xi_bar, u_q)`` under the
  constant input ``u_q``.

:func:`abstract` computes, for every pair ``(x_q, u_q)``, the nearest lattice point of
``xi_bar(tau)`` (``successors="nearest"``; the relation holds for it since it lies within
``eta/2`` of ``xi_bar(tau)``), with ``-1`` when that point is not in ``[D]_eta`` (an explicit
out-of-domain sink that the synthesis treats as losing); ``successors="all"`` also builds
the whole non-deterministic relation (every lattice point within ``eta``): by default as implicit successor boxes
(:mod:`.boxes`, built range by range by :mod:`.ranges`), with ``relation="csr"`` in CSR form.

Soundness of the computed flow (the "sound" convention)
-------------------------------------------------------
``model.max_integration_error`` bounds ``||xi_bar(tau) - computed||_inf`` over the pairs whose
successor it can affect, and ``model.integration_error_rigorous`` says whether it is proved
(method and proofs: docs/integration_error.md).

*Linear systems* use the exact discretisation ``exp([[A, B], [0, 0]] tau)``: the bound covers
the error of ``scipy.linalg.expm`` (the exponential is enclosed in mpmath interval arithmetic)
and the rounding of the kernel's sums (standard model), about 1e-14 of the state's size.

*Nonlinear systems* are integrated by Dormand--Prince 5(4) (a lock-step kernel over blocks of
64 states with one shared step sequence, pairs it flags recomputed by the adaptive kernel).  The
bound is proved per pair: every computed state must stay in a region ``R`` (the hull of sampled
trajectories, widened; a pair that leaves it gets the sink ``-1``); over the cells of ``R``
interval and affine Taylor-mode arithmetic on the drift enclose (a) the a-priori enclosure of the
exact flow over one step, (b) the interval Jacobian, hence per-cell contraction rates in a
common P-norm (an LMI over the Jacobian's vertices), (c) the local error
``Psi_h(y) - Phi_h(y) = sum_j D_j(y) h^j + R_8`` and (d) the rounding of one step; the kernels
accumulate ``E <- e^{-c_cell h} E + local(cell, h) + rounding`` from each pair's own states and
steps.  The build is refused (``ValueError``) when the bound exceeds what the design assumes:
``integration_error_allowance(system, eta)`` of :mod:`stochabs_nb.analysis.design`, in both
successor modes (the design's transition radius is ``eta/2`` plus the allowance with
``successors="nearest"``, ``eta`` plus twice the allowance with ``"all"``, whose boxes have radius
``eta`` plus the pair's own bound).  A drift the arithmetic cannot
follow (``math.sin``, branches on the state) keeps the former *estimate*: embedded error sums
times a constant measured on a validation sample (``integration_error_rigorous=False``).

Layout of the package
---------------------
:mod:`.plan` (argument checks, lattice count, memory budget, the refusal rule), :mod:`.linear` (exact
discretisation and its rounding bound), :mod:`.nonlinear` (Dormand--Prince, lock-step and adaptive kernels, the
rigorous bound's set-up, the CSR build), :mod:`._flow_enclosure` (the validated integration-error arithmetic),
:mod:`.boxes` (:class:`~.boxes.SuccessorBoxes`, the ``"all"`` relation as one box per pair) and :mod:`.ranges` (their
per-state-range builder, the one implementation the in-process build and a distributed worker call), and
:mod:`.model` (:class:`SymbolicModel`, its file format and the checks on load); :func:`abstract` runs them in that
order.  The drift's code generation is :mod:`stochabs_nb.systems.codegen`.  Beyond one process:
:mod:`.chunked` (the Zarr model store: write, open, check; its layout basics in the private ``_store``),
:mod:`.chunked_model` (:class:`~.chunked_model.ChunkedModel`, the model read block by block from a store) and
:mod:`.distributed` (the build on a Dask cluster, block by block into a store).
"""

from __future__ import annotations

import time
from types import MappingProxyType

from stochabs_nb.abstraction.linear import build_linear
from stochabs_nb.abstraction.model import LAYOUT_VERSION, SymbolicModel
from stochabs_nb.abstraction.nonlinear import build_nonlinear
from stochabs_nb.abstraction.points import flow_points, validated_flow
from stochabs_nb.abstraction.plan import (
    DEFAULT_RTOL,
    MAX_ERROR_FRACTION,
    MAX_STEPS,
    MemoryBudgetError,
    estimate_memory,
    plan_build,
)
from stochabs_nb.core import coerce as _coerce
from stochabs_nb.core.memory import available_memory
from stochabs_nb.sets.grid import Grid
from stochabs_nb.systems.codegen import check_drift, drift_into, drift_lanes, drift_rows

__all__ = [
    "abstract",
    "SymbolicModel",
    "MemoryBudgetError",
    "available_memory",
    "estimate_memory",
    "LAYOUT_VERSION",
    "validated_flow",
    "flow_points",
    "drift_into",
    "drift_rows",
    "drift_lanes",
    "DEFAULT_RTOL",
    "MAX_ERROR_FRACTION",
    "MAX_STEPS",
]


def __getattr__(name):
    """Compatibility: ``stochabs_nb.abstraction.PAPER_GRIDS`` / ``case_report`` / ``format_case_report``.

    The case data and the case reports belong to :mod:`stochabs_nb.studies` (the only layer that knows a case);
    they are imported from there on first access (a documented exception of the import-linter layers contract).

    Parameters
    ----------
    name : str
        The attribute looked up.

    Returns
    -------
    object
        The object of :mod:`stochabs_nb.studies` of that name.
    """
    # upward imports on purpose, listed in the import-linter contract's ignore_imports
    if name == "PAPER_GRIDS":
        from stochabs_nb.studies.paper_grids import PAPER_GRIDS

        return PAPER_GRIDS
    if name in ("case_report", "format_case_report"):
        from stochabs_nb.studies import report

        return getattr(report, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def abstract(
    system,
    tau,
    eta,
    mu=None,
    successors="nearest",
    *,
    inputs=None,
    memory_budget=None,
    progress=None,
    rtol=None,
    chunk_size=None,
    keep_flow=False,
    relation=None,
    executor=None,
    store=None,
) -> SymbolicModel:
    """Build the symbolic model ``S_q(Sigma)`` of Equation (5.1) (``T2``) on ``[D]_eta x U_q``.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
        ``Sigma``; only its noise-free drift ``f`` enters ``S_q`` (Equation (5.1) (``T2``)).
    tau : float
        Sampling time ``tau > 0``.
    eta : float
        State quantisation, ``0 < eta <= span(D)``; states are the origin-aligned ``[D]_eta``.
    mu : float, optional
        Input quantisation (``U_q = [U]_mu``); not needed for a finite ``U`` (Remark 5.6 (``remark5``),
        stored as ``mu = 0``) or with ``inputs``.
    successors : {"nearest", "all"}
        ``"nearest"``: the nearest grid point of ``xi_bar(tau)``; ``"all"``: also the full
        relation of Equation (5.1) (``T2``) (every grid point within ``eta``), stored as ``relation`` says.
    inputs : (k, m) array, optional
        Explicit ``U_q`` (each row in ``U``).
    memory_budget : int, optional
        Bytes the build may allocate (default: half the available RAM; a larger value is capped at the
        available RAM).  Above it a :class:`MemoryBudgetError` (a ``ValueError``) gives the estimate and an
        ``eta`` (and, for ``U_q = [U]_mu``, a ``mu``) that fits; states and inputs are counted, never allocated,
        before this check.
    progress : bool or None
        Progress bar (tqdm.auto): ``None`` shows it when the build is projected to take more
        than about a second, ``True``/``False`` force it.
    rtol : float, optional
        Integration tolerance relative to ``eta`` (nonlinear systems): every accepted
        Dormand--Prince step has an estimated local error ``<= rtol * eta``.  Default 1e-3;
        at most 0.05 (the error must stay well inside ``eta/2``).  With a rigorous bound the
        steps are then refined until the bound meets the design's allowance.
    chunk_size : int, optional
        States per kernel call (default: about 2^24 pairs for linear ``"nearest"`` builds, 2^20 for linear
        ``"all"``, 2^16 for nonlinear systems).
    keep_flow : bool
        Nonlinear systems: keep the computed ``xi_bar(tau)`` of every pair and its error bound on
        the model (``model.flow`` (N*k, n), ``model.flow_error`` (N*k,), pair ``s * k + j``; not
        saved).  For checks against an independent integrator.
    relation : {"boxes", "csr", "both"}, optional
        How ``successors="all"`` stores its relation: ``"boxes"`` (default) the implicit successor boxes
        ``model.boxes`` (:class:`~stochabs_nb.abstraction.boxes.SuccessorBoxes`: the nearest successor plus one
        small code per pair, the memory order of ``"nearest"``; ``post_indptr`` / ``post_indices`` are None,
        :meth:`SymbolicModel.with_csr` materialises them), ``"csr"`` the explicit CSR only (as before), ``"both"``
        both.  Above 8 dimensions ``"boxes"`` is built as ``"csr"``.  Ignored for ``"nearest"``.
    executor : dask.distributed.Client, optional
        Build on a Dask cluster instead of in process
        (:func:`~stochabs_nb.abstraction.distributed.abstract_distributed`): blocks of ``chunk_size`` states are
        built by the same kernels on the workers and written straight to the Zarr store ``store``; the result is a
        :class:`~stochabs_nb.abstraction.chunked_model.ChunkedModel`, bit for bit the model of the in-process build.
        ``None`` (default): in process.
    store : str or path, optional
        With ``executor``: the Zarr store (a path every worker reaches).

    Returns
    -------
    SymbolicModel or ChunkedModel
        The model, with the build's diagnostics in ``model.build_stats`` (a ``ChunkedModel`` with ``executor``).

    Raises
    ------
    InputError
        A bad argument, naming it, before any large allocation: ``system`` not a ``LinearSystem`` /
        ``NonlinearSystem``; ``tau``, ``eta``, ``mu``, ``rtol``, ``chunk_size`` or ``memory_budget`` None where a
        number belongs, a string, boolean, complex or non-finite number, an array, or out of range (``eta`` above
        ``span(D)``, ``mu`` beyond ``span(U)``, ``rtol`` outside ``(0, 0.05]`` or below the floating-point
        resolution of the states); ``mu`` missing for a box ``U`` (without ``inputs``); ``inputs`` of the wrong shape or
        outside ``U``; ``successors`` or ``relation`` not one of the choices; ``progress`` / ``keep_flow`` not booleans;
        ``executor`` without ``store`` (or the converse, or either with ``keep_flow=True``).
    NumericalRangeError
        A ``tau`` whose exact discretisation (linear systems) leaves the floating-point range, naming ``tau``.
    MemoryBudgetError
        The build's estimate (states and inputs counted, never allocated) is over the memory budget; the message
        gives the estimate and an ``eta`` (and, for ``U_q = [U]_mu``, a ``mu``) that fits.
    ValueError
        A drift that raises, returns the wrong shape, complex or non-finite values along a trajectory (naming the
        state), or that Numba compiles to other values; an integration tolerance that cannot be met; an
        integration error bound over what the design assumes (over
        :func:`stochabs_nb.analysis.design.integration_error_allowance`, in both successor modes).  With
        ``executor``: every refusal of :func:`~stochabs_nb.abstraction.distributed.abstract_distributed`
        (a :class:`~stochabs_nb.abstraction.chunked.StoreError` for an existing store, a worker's
        ``MemoryBudgetError``).
    RuntimeError
        With ``executor``: a block's task failed after its retries (the store stays incomplete).
    KeyboardInterrupt
        Re-raised after closing the progress bar; nothing is kept.

    References
    ----------
    Equation (5.1) (``T2``) of Section 5 (``existence``): the symbolic model ``S_q(Sigma)`` of the quantisation
    parameters ``q = (tau, eta, mu)``, its states ``[R^n]_eta`` (here restricted to ``[D]_eta``), its inputs
    ``[U]_mu`` (or the finite ``U`` itself, Remark 5.6 (``remark5``)) and its transitions ``x_q -> x'_q``
    whenever ``||xi_bar_{x_q u_q}(tau) - x'_q|| <= eta`` for the noise-free flow ``xi_bar``.  A system in the
    sense of Definition 4.1 (``system``); that it is epsilon-approximately bisimilar (Definition 4.2
    (``APSR``)) to ``S_tau(Sigma)`` is Theorem 5.1 (``main_theorem``) or Theorem 5.3 (``main_theorem2``),
    whose conditions this function does not check (:mod:`stochabs_nb.analysis` does).  Not from the paper: the
    nearest-successor table (one transition of the relation per pair, within ``eta/2`` of ``xi_bar(tau)``), the
    out-of-domain sink ``-1``, and the rigorous bound of the integration error that makes the computed
    ``xi_bar(tau)`` stand for the exact one (docs/integration_error.md).

    Notes
    -----
    Linear systems: exact discretisation, ``xi_bar(tau) = A_d x + B_d u``, with a rigorous bound
    of its rounding error.  Nonlinear systems: Dormand--Prince 5(4) with a rigorous bound of the
    integration error of every pair (module docstring, docs/integration_error.md); a drift the
    interval arithmetic cannot follow gets the former *estimate* (``integration_error_rigorous``
    False on the model).  Successor ``-1`` marks a pair whose nearest lattice
    point of ``xi_bar(tau)`` is not in ``[D]_eta`` (or whose trajectory left every bounded
    region, ``||xi_bar|| > 1e6 (1 + sup ||D||)``, where it is not integrated further).
    """
    t_start = time.perf_counter()
    progress = None if progress is None else _coerce.boolean("progress", progress)
    keep_flow = _coerce.boolean("keep_flow", keep_flow)
    if executor is not None or store is not None:
        if executor is None or store is None or keep_flow:
            raise _coerce.InputError(
                "A distributed build needs both executor= (a dask.distributed.Client) and store= (a Zarr path every "
                "worker reaches), and keep_flow=False; leave both out for the in-process build."
            )
        from stochabs_nb.abstraction.distributed import abstract_distributed

        return abstract_distributed(
            system,
            tau,
            eta,
            mu,
            successors,
            client=executor,
            store=store,
            chunk_states=chunk_size,
            inputs=inputs,
            rtol=rtol,
            relation=relation,
        )
    plan = plan_build(
        system,
        tau,
        eta,
        mu,
        successors,
        inputs,
        memory_budget,
        rtol,
        chunk_size,
        keep_flow=keep_flow,
        relation=relation,
    )
    if not plan.linear:
        check_drift(system, plan.inputs)
        f_into, _kind = drift_into(system)
    grid = Grid(system.D, plan.eta, memory_budget=plan.budget)
    if plan.linear:
        res = build_linear(system, grid, plan, progress)
    else:
        res = build_nonlinear(system, grid, plan, f_into, progress, keep_flow)
    indptr, indices, boxes = res.post_indptr, res.post_indices, res.boxes
    if boxes is not None and plan.relation == "both":
        indptr, indices = boxes.csr(grid.index_dtype, memory_budget=plan.budget)
    for arr in (res.successors, indptr, indices) + (() if boxes is None else (boxes.codes,)):
        if arr is not None:
            arr.setflags(write=False)
    U = plan.inputs
    U.setflags(write=False)
    mem = (
        res.successors.nbytes
        + grid.memory_bytes()
        + (0 if indptr is None else indptr.nbytes + indices.nbytes)
        + (0 if boxes is None else boxes.memory_bytes)
    )
    return SymbolicModel(
        grid=grid,
        inputs=U,
        tau=plan.tau,
        eta=plan.eta,
        mu=plan.mu,
        system_fingerprint=system.fingerprint(),
        successors_mode=plan.successors,
        successors=res.successors,
        post_indptr=indptr,
        post_indices=indices,
        max_integration_error=float(res.max_error),
        build_time_s=time.perf_counter() - t_start,
        memory_bytes=int(mem),
        integration_error_rigorous=bool(res.rigorous),
        flow=res.flow,
        flow_error=res.flow_error,
        build_stats=MappingProxyType(dict(res.stats)),
        boxes=boxes,
    )
