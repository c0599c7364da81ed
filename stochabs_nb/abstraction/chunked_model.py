"""The Zarr-backed symbolic model: :class:`ChunkedModel`, read block by block from its store, every block verified.

Opened by :func:`stochabs_nb.abstraction.chunked.open_zarr` (the store's layout and its checks are described
there); re-exported by :mod:`stochabs_nb.abstraction.chunked`, where it was defined before.
"""

from __future__ import annotations

import os

import numpy as np

from stochabs_nb.abstraction import _storecheck as _chk
from stochabs_nb.abstraction._store import _BOX_TABLES, _META_KEYS, StoreError, _digest, _zarr
from stochabs_nb.abstraction.model import SymbolicModel, _model_from
from stochabs_nb.core.coerce import integer
from stochabs_nb.core.memory import MemoryBudgetError, budget, format_bytes, require

__all__ = ["ChunkedModel", "MemoryBudgetError"]


class ChunkedModel:
    """A symbolic model whose ``(n_states, n_inputs)`` arrays live in a Zarr store (see the module docstring).

    Every attribute of :class:`~stochabs_nb.abstraction.model.SymbolicModel` is there; ``successors`` (and
    ``post_indptr`` / ``post_indices`` / ``boxes`` of ``successors="all"``) are read from the store on first use,
    every block checked against its completion marker, after a memory check (a :class:`MemoryBudgetError` when
    they do not fit; then use the distributed solver, which reads the blocks on the workers).

    Parameters
    ----------
    path : str
        The store.
    grid : Grid
        ``[D]_eta``.
    inputs : (k, m) float array
        ``U_q``.
    attrs : mapping
        The store's attributes.

    Attributes
    ----------
    path : str
        The store.
    chunk_states, n_chunks : int
        States per block and number of blocks.
    grid, inputs, tau, eta, mu, system_fingerprint, successors_mode, max_integration_error, build_time_s, \
memory_bytes, integration_error_rigorous
        As on :class:`SymbolicModel`.

    References
    ----------
    Equation (5.1) (``T2``): the symbolic model ``S_q(Sigma)``, exactly as
    :class:`~stochabs_nb.abstraction.model.SymbolicModel` holds it.  Not from the paper: its storage in blocks
    of states (Zarr v3 (zarr-python >= 3, https://zarr.readthedocs.io)), read lazily and verified block by block, so
    that models larger than one process can be solved on a Dask cluster.
    """

    flow = None
    flow_error = None

    def __init__(self, path, grid, inputs, attrs):
        self.path = os.fspath(path)
        self.grid = grid
        self.inputs = inputs
        self._attrs = dict(attrs)
        self.tau = float(attrs["tau"])
        self.eta = float(attrs["eta"])
        mu = attrs.get("mu")
        self.mu = None if mu is None else float(mu)
        self.system_fingerprint = str(attrs["system_fingerprint"])
        self.successors_mode = str(attrs["successors_mode"])
        self.max_integration_error = float(attrs["max_integration_error"])
        self.integration_error_rigorous = bool(attrs.get("integration_error_rigorous", False))
        self.build_time_s = float(attrs["build_time_s"])
        self.memory_bytes = int(attrs["memory_bytes"])
        self.chunk_states = int(attrs["chunk_states"])
        self.n_chunks = int(attrs["n_chunks"])
        self.has_boxes = bool(attrs.get("boxes", False))
        self.has_csr = bool(attrs.get("csr", False))
        self.store_id = str(attrs.get("store_id", ""))
        from types import MappingProxyType

        self.build_stats = MappingProxyType(dict(attrs.get("build_stats", {}) or {}))
        self._cache = {}
        self._group = None

    # -- the store ------------------------------------------------------------------------
    def _g(self):
        if self._group is None:
            self._group = _zarr().open_group(self.path, mode="r")
        return self._group

    def __getstate__(self):
        d = dict(self.__dict__)
        d["_group"] = None
        d["_cache"] = {}
        return d

    @property
    def n_states(self) -> int:
        """Number of abstract states ``|[D]_eta|``."""
        return int(self.grid.n_states)

    @property
    def n_inputs(self) -> int:
        """Number of abstract inputs ``|U_q|``."""
        return int(self.inputs.shape[0])

    @property
    def successors_dtype(self) -> np.dtype:
        """The dtype of the stored successors (int32 or int64)."""
        return np.dtype(self._g()["successors"].dtype)

    def block_range(self, i):
        """``(a, b)``: the states of block ``i``.

        Parameters
        ----------
        i : int
            The block.

        Returns
        -------
        tuple of int
        """
        i = integer("i", i, low=0, high=self.n_chunks - 1)
        return i * self.chunk_states, min(self.n_states, (i + 1) * self.chunk_states)

    def chunk(self, i) -> dict:
        """The arrays of block ``i``, checked against its marker and its index range.

        Parameters
        ----------
        i : int
            The block.

        Returns
        -------
        dict
            ``successors`` ``(rows, k)`` and, for ``"all"``, ``codes`` (boxes) or ``post_indptr`` (relative to the
            block's first row) and ``post_indices``.

        Raises
        ------
        StoreError
            The block's bytes do not reproduce its marker, or its content fails a check (successors or indices
            outside ``[-1, n_states)``, codes beyond ``shapes``, a side pair with a state successor, a CSR
            ``indptr`` decreasing, leaving a row empty or leaving ``post_indices``, a successor not in its row).
        """
        a, b = self.block_range(i)
        g = self._g()
        k = self.n_inputs
        s = np.ascontiguousarray(g["successors"][a:b])
        out = {"successors": s}
        parts = [s]
        if self.has_boxes:
            out["codes"] = np.ascontiguousarray(g["codes"][a:b])
            parts.append(out["codes"])
        crafted = self._crafted
        if self.has_csr:
            ip = np.ascontiguousarray(g["post_indptr"][a * k : b * k + 1])
            nix = int(g["post_indices"].shape[0])
            _chk.check_indptr(i, a, k, ip, nix, crafted)  # before the indices are sliced with it
            if b == self.n_states and int(ip[-1]) != nix:
                raise crafted(f"block {i}: post_indptr ends at {int(ip[-1])}, not at len(post_indices) = {nix}")
            ix = np.ascontiguousarray(g["post_indices"][int(ip[0]) : int(ip[-1])])
            parts += [ip, ix]
            out["post_indptr"], out["post_indices"] = ip - ip[0], ix
        stored = int(g["chunk_digest"][i])
        if _digest(*parts) != stored:
            raise StoreError(
                f"{self.path!r}: block {i} (states {a}..{b - 1}) does not match its completion marker: a torn or "
                "modified write; rebuild the model."
            )
        # the content, whatever the marker says (an unkeyed digest is recomputed by whoever crafts the block)
        _chk.check_block(i, a, b, k, self.n_states, out, self._box_tables() if self.has_boxes else None, crafted)
        for x in out.values():
            x.setflags(write=False)
        return out

    def _crafted(self, msg):
        return StoreError(f"{self.path!r}: {msg}; the store is damaged or was crafted (rebuild it with to_zarr()).")

    def _box_tables(self):
        """``shapes`` / ``outside_*`` of a store with box codes, checked (read-only; read once per process)."""
        tabs = self._cache.get("tables")
        if tabs is None:
            g = self._g()
            tabs = {n: np.ascontiguousarray(g[n][:]) for n in _BOX_TABLES}
            _chk.check_box_tables(tabs, g["codes"].dtype, self.grid, self.n_states, self.n_inputs, self._crafted)
            self._cache["tables"] = tabs
        return tabs

    def _whole(self, name, nbytes):
        if name in self._cache:
            return self._cache[name]
        require(
            nbytes,
            f"loading {name} of the Zarr-backed model {self.path!r} into this process",
            budget(None),
            suggestion="Use the distributed solver (synthesize(..., executor=client)) which reads the blocks "
            "on the workers, or a machine with more memory.",
        )
        if name in ("post_indptr", "post_indices"):
            self._load_csr()
        else:
            parts = [self.chunk(i)[name] for i in range(self.n_chunks)]
            arr = np.concatenate(parts, axis=0) if parts else np.empty((0, self.n_inputs), self.successors_dtype)
            arr.setflags(write=False)
            self._cache[name] = arr
        return self._cache[name]

    def _load_csr(self):
        k = self.n_inputs
        ips, ixs, off = [np.zeros(1, np.int64)], [], 0
        for i in range(self.n_chunks):
            c = self.chunk(i)
            ips.append(c["post_indptr"][1:] + off)
            ixs.append(c["post_indices"])
            off += int(c["post_indices"].size)
        indptr = np.concatenate(ips)
        indices = np.concatenate(ixs) if ixs else np.empty(0, self.successors_dtype)
        assert indptr.size == self.n_states * k + 1
        for a in (indptr, indices):
            a.setflags(write=False)
        self._cache["post_indptr"], self._cache["post_indices"] = indptr, indices

    @property
    def successors(self) -> np.ndarray:
        """The ``(n_states, n_inputs)`` successors, read from the store on first use (read-only)."""
        return self._whole("successors", self.n_states * self.n_inputs * self.successors_dtype.itemsize)

    @property
    def post_indptr(self):
        """CSR index pointer of a store that holds the explicit relation (read on first use; else None)."""
        if self.successors_mode != "all" or not self.has_csr:
            return None
        return self._whole("post_indptr", 8 * (self.n_states * self.n_inputs + 1) + self._csr_bytes())

    @property
    def post_indices(self):
        """CSR indices of a store that holds the explicit relation (read on first use; else None)."""
        if self.successors_mode != "all" or not self.has_csr:
            return None
        return self._whole("post_indices", 8 * (self.n_states * self.n_inputs + 1) + self._csr_bytes())

    def _csr_bytes(self):
        arr = self._g()["post_indices"]
        return int(arr.shape[0]) * np.dtype(arr.dtype).itemsize

    @property
    def boxes(self):
        """The :class:`~stochabs_nb.abstraction.boxes.SuccessorBoxes` of a store with box codes (else None)."""
        if not self.has_boxes:
            return None
        if "boxes" not in self._cache:
            from stochabs_nb.abstraction.boxes import SuccessorBoxes

            codes = self._whole("codes", self.n_states * self.n_inputs * np.dtype(self._g()["codes"].dtype).itemsize)
            tabs = self._box_tables()
            self._cache["boxes"] = SuccessorBoxes(self.grid, self.successors, codes, **tabs)
        return self._cache["boxes"]

    @property
    def n_transitions(self) -> int:
        """Entries of the explicit relation, as :attr:`SymbolicModel.n_transitions` (reads the arrays)."""
        return SymbolicModel.n_transitions.fget(self)

    def post(self, state, input_index) -> np.ndarray:
        """The successors of the pair ``(state, input_index)``, as :meth:`SymbolicModel.post`.

        Parameters
        ----------
        state : int
            A state.
        input_index : int
            An input.

        Returns
        -------
        int64 array
            The row.
        """
        return SymbolicModel.post(self, state, input_index)

    def region(self, region, inflate: float = 0.0) -> np.ndarray:
        """Boolean mask of the abstract states in a region (as :meth:`SymbolicModel.region`).

        Parameters
        ----------
        region : Box or BoxUnion
            The region.
        inflate : float
            Inflation (> 0) or deflation (< 0) radius.

        Returns
        -------
        (n_states,) bool array
        """
        return SymbolicModel.region(self, region, inflate)

    # -- conversion -------------------------------------------------------------------------
    def to_memory(self) -> SymbolicModel:
        """The in-memory :class:`SymbolicModel` (every check of :meth:`SymbolicModel.load` applied).

        Returns
        -------
        SymbolicModel

        Raises
        ------
        MemoryBudgetError
            The arrays do not fit this process's memory budget.
        StoreError
            A damaged block.
        """
        dom = self.grid.domain
        arrays = {
            "domain_boxes": np.array([[b.lo, b.hi] for b in dom.boxes], dtype=np.float64),
            "inputs": np.asarray(self.inputs),
            "successors": self.successors,
        }
        if self.successors_mode == "all":
            if self.has_boxes:
                bx = self.boxes
                for name in ("codes",) + _BOX_TABLES:
                    arrays["box_" + name] = getattr(bx, name)
            if self.has_csr:
                arrays["post_indptr"], arrays["post_indices"] = self.post_indptr, self.post_indices
        meta = {k: self._attrs.get(k) for k in _META_KEYS}
        return _model_from(SymbolicModel, arrays, meta, self.path)

    def save(self, path) -> str:
        """Write the model in the single-file format of :meth:`SymbolicModel.save` (loads it into memory).

        Parameters
        ----------
        path : str or path-like
            Target file.

        Returns
        -------
        str
            The path written.
        """
        return self.to_memory().save(path)

    def memory_estimate(self) -> int:
        """Bytes the model's arrays take once loaded into one process.

        Returns
        -------
        int
        """
        b = self.n_states * self.n_inputs * self.successors_dtype.itemsize
        if self.successors_mode == "all" and self.has_csr:
            b += 8 * (self.n_states * self.n_inputs + 1) + self._csr_bytes()
        return int(b)

    def __repr__(self) -> str:
        return (
            f"ChunkedModel({self.n_states} states x {self.n_inputs} inputs, tau={self.tau:g}, eta={self.eta:g}, "
            f"mode={self.successors_mode!r}, {self.n_chunks} blocks of {self.chunk_states} states, "
            f"{format_bytes(self.memory_estimate())} at {self.path!r})"
        )
