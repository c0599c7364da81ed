"""The dashboard's parameters: one setting of its controls (:class:`Params`), the names of its controls and
read-outs, and the certificate cache (:class:`CertificateCache`, one certification per ``q``).

No widgets, no figures; :mod:`.state` computes the read-outs of a setting, :mod:`.build` the "Build" button.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from typing import Any, Callable, Mapping, Optional

from stochabs_nb.analysis import bounds
from stochabs_nb.analysis.certificates import certify
from stochabs_nb.core.conventions import CONVENTIONS
from stochabs_nb.core.paper import cite
from stochabs_nb.sets.boxes import FiniteSet
from stochabs_nb.viz.dashboard import certstore

__all__ = [
    "Params",
    "CertificateCache",
    "as_params",
    "THEOREMS",
    "RULES",
    "SHORT_NAMES",
    "CONVENTIONS",
    "READOUT_NAMES",
    "CONTROL_NAMES",
    "CERTIFICATE_SOURCES",
    "GUARANTEE_POINTS",
]

#: theorem keys of :func:`stochabs_nb.bisimulation.design` and how the dashboard names them
THEOREMS = {
    "lyapunov": f"{cite('main_theorem')}: Lyapunov V; {cite('bisim_cond1')}, {cite('bisim_cond')}",
    "beta": f"{cite('main_theorem2')}: beta, gamma; {cite('bisim_cond2')}",
    "weighted": "P-weighted L2 rule (sound, finite inputs; docs/sound_theorems.md)",
    "auto": "auto (the applicable rule with the largest eta)",
}
#: the single rules (``"auto"`` chooses among them); short names for tables and plots
RULES = ("lyapunov", "beta", "weighted")
SHORT_NAMES = {
    "lyapunov": cite("main_theorem"),
    "beta": cite("main_theorem2"),
    "weighted": "P-weighted L2",
    "auto": "auto (smallest)",
}
#: names of the read-out widgets (``Dashboard.readouts[name]``; also attributes ``Dashboard.<name>_out``)
READOUT_NAMES = ("status", "h", "eps_lb", "conditions", "eta", "sizes", "guarantees")
#: names of the control widgets (``Dashboard.controls[name]``; also attributes ``Dashboard.<name>``)
CONTROL_NAMES = (
    "epsilon",
    "tau",
    "eta",
    "eta_auto",
    "mu",
    "finite_inputs",
    "q",
    "certificate",
    "theorem",
    "h_method",
    "convention",
    "inflation",
    "horizon",
    "target",
)
#: certificate sources: the toolkit's own (LMI search) or the paper's printed P with its published constants
CERTIFICATE_SOURCES = {"own": "toolkit's own P (LMI search)", "printed": "printed P, published constants"}
#: radii of the default guarantee curve (:func:`guarantee_curve`)
GUARANTEE_POINTS = 60


# ------------------------------------------------------------------------------------------------ parameters
@dataclass(frozen=True)
class Params:
    """One setting of the dashboard's controls.

    Parameters
    ----------
    epsilon : float
        Precision ``epsilon`` of the approximate bisimulation (> 0).
    tau : float
        Sampling time ``tau`` (> 0).
    eta : float or None
        State quantisation ``eta``; ``None`` lets :func:`~stochabs_nb.bisimulation.design` choose the largest
        admissible one.
    mu : float
        Input quantisation ``mu`` (the input set is ``[U]_mu``).
    q : int
        Moment order ``q`` of the delta-ISS-M_q property (1 or 2).
    theorem : {"lyapunov", "beta", "weighted", "auto"}
        Theorem `main_theorem` (``"lyapunov"``; the sound convention refuses it for q = 2), Theorem
        `main_theorem2` (``"beta"``), the P-weighted L2 rule (``"weighted"``, sound convention with finite inputs)
        or ``"auto"`` (the applicable rule with the largest eta), as :func:`~stochabs_nb.bisimulation.design`.
    h_method : str or None
        Method for ``h(sigma, tau)`` (:func:`stochabs_nb.bounds.moment_bound`); ``None`` = automatic.
    norm : {"inf", "2"}
        Matrix norm of Corollary 3.10 (`corollary1`) (the paper's pendulum ``h`` used 2-norms, errata E8).
    certificate : {"own", "printed"}
        Which certificate (see :class:`CertificateCache`).
    convention : {"sound", "paper"}
        Formulas supported by the proofs (default) or as printed in the paper.
    finite_inputs : bool or None
        ``True``: inputs are piecewise constant in ``[U]_mu`` (Remark `remark5`, ``mu = 0`` in the conditions);
        ``None``: the design module's default (what the input set is, or the certificate's explicit choice).
    inflation : float or None
        Inflation radius ``epsilon'`` of the formula for the guarantee table (``None``: ``2 * epsilon``).
    horizon : int
        Number ``N`` of sampling steps for Theorem `lemma6`.
    target : float
        Wanted probability for the inverse query (smallest inflation radius that guarantees it).

    References
    ----------
    Theorem 5.1 (``main_theorem``) with Equation (5.3) (``bisim_cond1``) and Equation (5.4) (``bisim_cond``), and
    Theorem 5.3 (``main_theorem2``) with Equation (5.14) (``bisim_cond2``): the precision ``epsilon``, the
    sampling time ``tau`` and the quantisations ``eta``, ``mu`` of their conditions; Definition 3.1 (``dISS``):
    the moment order ``q``; Remark 5.6 (``remark5``): finite inputs; Theorem 5.12 (``lemma2``) and Theorem 5.10
    (``lemma6``): the inflation radius and the horizon ``N`` of the guarantees.  ``"weighted"`` and the sound
    convention depart from the printed formulas (errata E1, E3 in docs/errata.md; docs/sound_theorems.md).
    """

    epsilon: float
    tau: float
    eta: Optional[float] = None
    mu: float = 0.0
    q: int = 2
    theorem: str = "lyapunov"
    h_method: Optional[str] = None
    norm: str = "inf"
    certificate: str = "own"
    convention: str = "sound"
    finite_inputs: Optional[bool] = None
    inflation: Optional[float] = None
    horizon: int = 10
    target: float = 0.7

    def with_(self, **changes) -> "Params":
        """Copy with some fields replaced.

        Parameters
        ----------
        **changes
            Field names and their new values.

        Returns
        -------
        Params
            The copy.
        """
        return replace(self, **changes)


def as_params(params) -> Params:
    """A :class:`Params` from a :class:`Params` or a mapping of its fields (other keys are ignored).

    Parameters
    ----------
    params : Params or Mapping
        The setting.

    Returns
    -------
    Params
        The setting.

    Raises
    ------
    TypeError
        For anything else.

    References
    ----------
    Not from the paper: the conversion of the dashboard's setting (a frozen dataclass or a mapping of its fields).
    """
    if isinstance(params, Params):
        return params
    if isinstance(params, Mapping):
        known = {k: v for k, v in params.items() if k in Params.__dataclass_fields__}
        return Params(**known)
    raise TypeError(f"params must be a Params or a mapping, got {type(params).__name__}.")


# ------------------------------------------------------------------------------------------------ certificates
class CertificateCache:
    """Certify a system once per ``q`` and keep the result.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
        The system to certify.
    cert : Certificate, optional
        A certificate already computed; it is used for its own ``q``.
    **certify_kwargs
        Passed to :func:`stochabs_nb.certificates.certify` (e.g. ``P``, ``kappa_hat``, ``V_scale``).

    printed : callable, optional
        Makes the paper's printed certificate (e.g. a case's ``paper_certificate``) for ``source="printed"``.
    disk_cache : bool or None
        Keep the toolkit's own certificates on disk (:mod:`.certstore`): a fresh kernel re-verifies the stored
        ``P`` (no SDP, no cvxpy import) instead of solving.  ``None`` (default): on unless the environment
        variable ``STOCHABS_CACHE_DIR`` is ``off``; ``False``: never read or write.
    cache_dir : str, optional
        The directory of the files (default: :func:`.certstore.cache_dir`).

    Attributes
    ----------
    n_certify_calls : int
        How many certificates were made (solved, re-verified from disk or printed).
    loaded_from_disk : dict
        ``{q: path}`` of the certificates re-verified from a stored ``P``.

    Raises
    ------
    TypeError
        When ``disk_cache`` is neither a bool nor None.

    Notes
    -----
    Certification solves an LMI (cvxpy), typically a fraction of a second to a few seconds (about 2 s in a fresh
    kernel, most of it importing cvxpy); the dashboard never repeats it when only ``epsilon``, ``tau``, ``eta``
    or ``mu`` change, and a stored ``P`` is re-verified in a few tens of milliseconds.  A stored file is
    untrusted: whatever it holds, the certificate's numbers come from the re-verification, and a file that does
    not re-verify is ignored (the SDP is solved).

    References
    ----------
    Corollary 3.5 (``corollary``) and Equation (3.8) (``LMI``): the quadratic certificate of Lemma 3.4
    (``lem:lyapunov``) that :func:`stochabs_nb.analysis.certificates.certify` finds or re-verifies; the cache
    itself is not from the paper (a design choice of the toolkit).
    """

    def __init__(
        self,
        system,
        cert=None,
        *,
        printed: Optional[Callable[[], Any]] = None,
        disk_cache: Optional[bool] = None,
        cache_dir: Optional[str] = None,
        **certify_kwargs,
    ):
        if disk_cache is not None and not isinstance(disk_cache, bool):
            raise TypeError(f"disk_cache must be True, False or None, got {type(disk_cache).__name__}.")
        self.system = system
        self.certify_kwargs = dict(certify_kwargs)
        self.printed = printed
        self.disk_cache = disk_cache
        self.cache_dir = cache_dir
        self._certs: dict = {}
        self.n_certify_calls = 0
        self.loaded_from_disk: dict = {}
        if cert is not None:
            self._certs[(int(cert.q), "own")] = cert

    def _own(self, q: int):
        """The toolkit's own certificate: a stored ``P`` re-verified, else the SDP search (then stored)."""
        if self.disk_cache is False:
            return certify(self.system, q, **self.certify_kwargs)
        directory = self.cache_dir if self.cache_dir is not None else certstore.cache_dir()
        if directory is None:  # switched off by the environment, or no home
            return certify(self.system, q, **self.certify_kwargs)
        key = certstore.certificate_key(self.system, q, self.certify_kwargs)
        if key is not None:
            got = certstore.load_certificate(self.system, q, self.certify_kwargs, directory=directory)
            if got is not None:
                self.loaded_from_disk[q] = os.path.join(directory, f"cert-{key}.json")
                return got
        cert = certify(self.system, q, **self.certify_kwargs)
        certstore.store_certificate(cert, key, directory=directory)
        return cert

    def get(self, q: int, source: str = "own"):
        """The certificate for moment order ``q`` from ``source`` (computed on first use).

        ``source="printed"`` calls the ``printed`` factory (e.g. :func:`stochabs_nb.cases.paper_certificate`);
        a ``ValueError`` says so when there is none or when it was made for another ``q``.

        Parameters
        ----------
        q : int
            Moment order.
        source : {"own", "printed"}
            Which certificate (:data:`CERTIFICATE_SOURCES`).

        Returns
        -------
        Certificate
            The cached certificate.
        """
        q = int(q)
        key = (q, source)
        if key not in self._certs:
            if source == "own":
                self.n_certify_calls += 1
                self._certs[key] = self._own(q)
            elif source == "printed":
                if self.printed is None:
                    raise ValueError(
                        "No printed certificate for this system: pass case= (a case study) to the "
                        "dashboard, or use the toolkit's own certificate."
                    )
                c = self._certs.get("printed")
                if c is None:
                    c = self._certs["printed"] = self.printed()
                    self.n_certify_calls += 1
                if int(c.q) != q:
                    raise ValueError(f"The printed certificate is for q = {c.q}; set q = {c.q} to use it.")
                self._certs[key] = c
            else:
                raise ValueError(f"certificate source must be one of {tuple(CERTIFICATE_SOURCES)}, got {source!r}.")
        return self._certs[key]

    def printed_q(self) -> Optional[int]:
        """The moment order of the printed certificate (``None`` when there is none).

        Returns
        -------
        int or None
            ``q`` of the printed certificate (computed on first use); the dashboard fixes its ``q`` control to it
            while the printed certificate is selected.
        """
        if self.printed is None:
            return None
        c = self._certs.get("printed")
        if c is None:
            c = self._certs["printed"] = self.printed()
            self.n_certify_calls += 1
        return int(c.q)

    def __contains__(self, q) -> bool:
        return (int(q), "own") in self._certs


def _h_method_options(system) -> list:
    """Choices for the ``h`` method dropdown: ``"auto"`` (the convention's default) and the methods that apply."""
    opts = ["auto"]
    for m in getattr(bounds, "METHODS", ()):
        if m == "exact_linear" and not system.is_linear:
            continue
        if m == "contraction" and system.is_linear:
            continue
        opts.append(str(m))
        if m == "corollary1":
            opts.append(str(m) + _NORM2)
    return opts


_NORM2 = " (2-norms)"


def _split_method(value: str):
    """Dropdown value -> ``(h_method or None, norm)``."""
    norm = "2" if value.endswith(_NORM2) else "inf"
    m = value[: -len(_NORM2)] if norm == "2" else value
    return (None if m == "auto" else m), norm


def _default_finite_inputs(system, certs: CertificateCache, q, source) -> bool:
    """What :func:`~stochabs_nb.bisimulation.design` assumes for ``finite_inputs=None`` (for the checkbox)."""
    if isinstance(system.U, FiniteSet):
        return True
    try:
        return bool(getattr(certs.get(q, source), "finite_inputs_default", False))
    except ValueError:
        return False
