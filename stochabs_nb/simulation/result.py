"""The result of a simulation: :class:`Simulation` (frozen, read-only arrays)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Optional

import numpy as np

from stochabs_nb.core.display import format_value, html_table
from stochabs_nb.core.tables import require_pandas
from stochabs_nb.sets.boxes import as_set

__all__ = ["Simulation", "FLAG_MEANING"]

#: meaning of :attr:`Simulation.flag_code`
FLAG_MEANING = {
    0: "none",
    1: "left the domain D",
    2: "left the winning region",
    3: "automaton rejected",
    4: "non-finite state (the drift raised or returned NaN/inf, or the step overflowed)",
}


def _region(name: str, region, n: int):
    """``region`` as a set of dimension ``n`` (a ValueError naming ``name`` otherwise)."""
    from stochabs_nb.core.coerce import InputError

    reg = as_set(region, name)
    dim = getattr(reg, "dim", None)
    if dim is not None and int(dim) != int(n):
        raise InputError(f"{name} lives in R^{dim}, but the paths in R^{n}; give a set of dimension {n}.")
    return reg


def _ro(a):
    if a is None:
        return None
    a = np.asarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Simulation:
    """Result of :func:`simulate` (immutable; every array is read-only).

    Attributes
    ----------
    t_fine : (n_fine+1,) array or None
        Fine time grid ``0, dt, ..., N tau`` (``None`` with ``store_fine=False``).
    paths : (n_paths, n_fine+1, n) array or None
        Fine-time paths.
    t_samples : (N+1,) array
        Sampling times ``k tau``.
    samples : (n_paths, N+1, n) array
        ``xi(k tau)`` per path.
    inputs : (n_paths, N, m) array
        Input applied on ``[k tau, (k+1) tau)`` per path.
    input_indices : (n_paths, N) int array
        Index into ``controller.model.inputs`` (-1 where not applicable).
    abstract_run : dict or None
        ``{"states", "input_indices", "aut_states", "points"}`` of the controller's abstract run
        (``"abstract-run"`` mode); ``points[k]`` is ``X(k)``.
    abstract_states, aut_states : (n_paths, N+1) int arrays or None
        Per-path quantised states and automaton states (``"feedback"`` mode).
    flag_step, flag_code : (n_paths,) int arrays
        First sampling index at which the path left the domain (1), the winning region (2) or was
        rejected by the automaton (3), or the sampling interval in which its state became non-finite (4, only
        with ``nonfinite="flag"``: by default a non-finite state raises); -1 / 0 when it never did.  After a
        flag the feedback goes on best effort (automaton kept in its last state, strategy where defined,
        else the last input held); ``aut_states`` is -1 at rejected steps.
    seed : int
        The seed actually used (drawn and recorded when ``seed=None``).
    refinement, scheme : str
    tau, dt : float
    n_sub : int
        Fine steps per sampling interval.

    References
    ----------
    Equation (2.1) (``eq0``): sample paths of the SDE at the sampling times k tau (the states of S_tau(Sigma),
    Section 5 (``existence``)) and, where kept, at the fine times of the numerical scheme (not from the paper: Euler
    --Maruyama or Milstein).
    """

    t_fine: Optional[np.ndarray]
    paths: Optional[np.ndarray]
    t_samples: np.ndarray
    samples: np.ndarray
    inputs: np.ndarray
    input_indices: np.ndarray
    abstract_run: Optional[Mapping]
    abstract_states: Optional[np.ndarray]
    aut_states: Optional[np.ndarray]
    flag_step: np.ndarray
    flag_code: np.ndarray
    seed: int
    refinement: str
    scheme: str
    tau: float
    dt: float
    n_sub: int
    x0: np.ndarray
    system_name: str = ""
    meta: Mapping = field(default_factory=dict)

    @property
    def n_paths(self) -> int:
        """Number of simulated paths."""
        return int(self.samples.shape[0])

    @property
    def horizon(self) -> int:
        """Number of sampling intervals ``N`` (sampling times ``0, tau, ..., N tau``)."""
        return int(self.samples.shape[1] - 1)

    @property
    def flagged(self) -> np.ndarray:
        """Boolean mask of the paths that left the domain / winning region or were rejected."""
        return self.flag_step >= 0

    def left_domain_between_samples(self, domain) -> np.ndarray:
        """Paths whose fine-time trajectory leaves ``domain`` at some time (not only at the samples).

        The flags only look at the sampling times; Theorems 5.8 (`lemma5`) and 5.10 (`lemma6`) argue in continuous
        time, so constants computed "on D" need the whole path in D.  Needs ``store_fine=True``.

        Parameters
        ----------
        domain : Box or BoxUnion
            The region (inf-norm membership with tolerance ``1e-12``).

        Returns
        -------
        (n_paths,) bool array
        """
        if self.paths is None:
            raise ValueError("needs the fine paths (simulate with store_fine=True).")
        return ~np.all(_region("domain", domain, self.samples.shape[-1]).contains(self.paths, 1e-12), axis=1)

    @property
    def input_signal(self) -> np.ndarray:
        """Input per sampling interval, ``(N, m)``: the unique signal (abstract-run) or path 0's."""
        return np.asarray(self.inputs[0])

    def abstract_points(self) -> np.ndarray:
        """``X(k)``, shape ``(N+1, n)`` (abstract-run mode) or per path ``(n_paths, N+1, n)`` (feedback).

        Returns
        -------
        array
            NaN where a feedback path is off the grid.

        Raises
        ------
        ValueError
            An open-loop simulation (no abstract run).
        """
        if self.abstract_run is not None:
            return self.abstract_run["points"]
        if "abstract_points" in self.meta:
            return self.meta["abstract_points"]
        raise ValueError("This simulation has no abstract run.")

    def tube_deviation(self) -> np.ndarray:
        """``sup_{0<=k<=N} ||xi(k tau) - X(k)||_inf`` per path (Theorem 5.8 (`lemma5`), Theorem 5.10 (`lemma6`)).

        In feedback mode ``X(k)`` is the path's own quantised state, so this is at most ``eta/2``
        while the path stays on the grid.

        Returns
        -------
        (n_paths,) array
        """
        X = self.abstract_points()
        d = np.max(np.abs(self.samples - (X[None] if X.ndim == 2 else X)), axis=-1)
        return d.max(axis=1)

    def distance(self, region, fine: bool = True) -> np.ndarray:
        """Point-to-set distance ``||xi(t)||_W`` (inf-norm) along the fine paths (or at the samples).

        Parameters
        ----------
        region : Box or BoxUnion
            The set ``W``.
        fine : bool
            Along the fine paths (when stored), else at the sampling times.

        Returns
        -------
        (n_paths, n_times) array
        """
        from stochabs_nb.core.coerce import boolean

        reg = _region("region", region, self.samples.shape[-1])
        X = self.paths if (boolean("fine", fine) and self.paths is not None) else self.samples
        return reg.distance(X)

    def times(self, fine: bool = True) -> np.ndarray:
        """The time grid matching :meth:`distance`.

        Parameters
        ----------
        fine : bool
            The fine grid (when stored), else the sampling times.

        Returns
        -------
        array
        """
        from stochabs_nb.core.coerce import boolean

        return self.t_fine if (boolean("fine", fine) and self.t_fine is not None) else self.t_samples

    def summary(self) -> dict:
        """Dict for printing: system, refinement, scheme, sizes, steps, seed and flagged paths.

        Returns
        -------
        dict
        """
        return {
            "system": self.system_name,
            "refinement": self.refinement,
            "scheme": self.scheme,
            "n_paths": self.n_paths,
            "horizon": self.horizon,
            "tau": self.tau,
            "dt": self.dt,
            "seed": self.seed,
            "flagged": int(self.flagged.sum()),
        }

    def __repr__(self) -> str:
        return (
            f"Simulation({self.system_name!r}, {self.refinement}, {self.scheme}, {self.n_paths} paths x "
            f"{self.horizon} steps, tau={self.tau:g}, dt={self.dt:g}, seed={self.seed})"
        )

    _FLAGS = {1: "left the domain", 2: "left the winning region", 3: "rejected by the automaton", 4: "non-finite"}

    def _repr_html_(self) -> str:
        codes = self.flag_code[self.flagged]
        flags = ", ".join(f"{int(np.sum(codes == c))} {why}" for c, why in self._FLAGS.items() if np.any(codes == c))
        rows = [
            ("system", self.system_name or "—"),
            ("refinement", self.refinement),
            ("scheme", f"{self.scheme}, dt = {format_value(self.dt)} ({self.n_sub} steps per tau)"),
            ("paths", self.n_paths),
            ("sampling", f"{self.horizon} intervals of tau = {format_value(self.tau)}"),
            ("initial state", self.x0),
            ("flagged paths", f"{int(self.flagged.sum())}" + (f" ({flags})" if flags else "")),
            ("seed", self.seed),
            ("fine paths stored", self.paths is not None),
        ]
        return html_table("Closed-loop simulation", rows)

    def to_pandas(self):
        """The sampled paths as a long :class:`pandas.DataFrame`: one row per path and sampling time.

        Returns
        -------
        pandas.DataFrame
            Columns ``path``, ``k``, ``t``, ``x1 .. xn`` (``xi(k tau)``), ``u1 .. um`` (the input applied on
            ``[k tau, (k+1) tau)``, NaN at the last time) and ``flagged`` (the path was flagged at or before ``k``).

        Raises
        ------
        ImportError
            pandas is not installed (``pip install 'stochabs_nb[tables]'``).
        """
        pd = require_pandas("Simulation.to_pandas")
        n_paths, n_t, n = self.samples.shape
        m = self.inputs.shape[2] if self.inputs.ndim == 3 else 0
        cols = {
            "path": np.repeat(np.arange(n_paths), n_t),
            "k": np.tile(np.arange(n_t), n_paths),
            "t": np.tile(np.asarray(self.t_samples, dtype=float), n_paths),
        }
        for i in range(n):
            cols[f"x{i + 1}"] = self.samples[:, :, i].reshape(-1)
        u = np.full((n_paths, n_t, m), np.nan)
        u[:, : n_t - 1, :] = self.inputs
        for j in range(m):
            cols[f"u{j + 1}"] = u[:, :, j].reshape(-1)
        step = np.where(self.flag_step >= 0, self.flag_step, n_t)
        cols["flagged"] = (np.arange(n_t)[None, :] >= step[:, None]).reshape(-1)
        return pd.DataFrame(cols)
