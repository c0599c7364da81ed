"""Command line: ``stochabs-nb case NAME`` runs a case study of the paper end to end.

Steps (each printed with its numbers and timings): the reproduction table (certificates, moment
bounds, both theorems, in the paper and sound conventions), the abstraction S_q on the paper's grid,
the controller synthesis for the paper's specification, Monte Carlo closed-loop simulation with the
paper's figures written as PNG files, and the probabilistic guarantees with their empirical check.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from stochabs_nb.studies import cases, report
from stochabs_nb.studies.reproduction import reproduce
from stochabs_nb.viz import plotting
from stochabs_nb.viz.dashboard import warm

from stochabs_nb.studies.guarantees_table import case_check as _case_check

__all__ = ["main", "run_case"]


def _section(title: str) -> None:
    print()
    print("=" * len(title))
    print(title)
    print("=" * len(title))


def run_case(
    name: str,
    out_dir: str = "figures",
    *,
    abstraction: bool = True,
    synthesis: bool = True,
    simulation: bool = True,
    n_paths: int = 100,
    seed: int = 2024,
    stream=None,
) -> dict:
    """Run the case study ``name`` end to end and print every number.

    A thin client of :class:`stochabs_nb.pipeline.Problem` (:func:`stochabs_nb.studies.cases.problem` on the
    paper's grid): the model, the controller and the simulation are its cached stages.

    Parameters
    ----------
    name : str
        ``"pendulum"`` or ``"dc-motor"``.
    out_dir : str
        Folder for the figures (PNG).
    abstraction, synthesis, simulation : bool
        Stop before the abstraction, the synthesis or the simulation when False.
    n_paths : int
        Monte Carlo realisations of the closed loop.
    seed : int
        Seed of the simulation and of the guarantees' empirical check.
    stream : None
        Unused (kept for compatibility; everything is printed to stdout).

    Returns
    -------
    dict
        ``case``, ``table`` and, as far as the run went, ``abstraction`` and ``synthesis`` (the reports of
        :func:`stochabs_nb.studies.report.case_report`), ``simulation``, ``figures`` (paths), ``guarantees``
        and ``problem`` (the Problem).
    """
    case = cases.get_case(name)
    results = {"case": case.name}
    _section(f"stochabs_nb — case study '{case.name}': {case.description}")
    t0 = time.perf_counter()
    table = reproduce(case.name)
    print(table.format())
    print(f"\n(analysis in {time.perf_counter() - t0:.2f} s)")
    results["table"] = table
    if not abstraction:
        return results

    prob = cases.problem(case)
    results["problem"] = prob
    _section("Symbolic model S_q(Sigma) on the paper's grid (eq T2)")
    rep = report.abstraction_report(case, prob.model())
    print(report.format_case_report(rep))
    results["abstraction"] = rep
    model = rep.get("model")
    if not synthesis or model is None:
        return results

    _section(f"Controller synthesis for {case.spec}")
    t_load = report.warm_up((report.semantics_of(prob.semantics, model),))
    srep = report.synthesis_report(case, model, prob.controller(), kernel_load_s=t_load)
    print(report.format_case_report(srep))
    results["synthesis"] = srep
    controller = srep.get("controller")
    if not simulation or controller is None:
        return results

    _section(f"Closed loop: {n_paths} Monte Carlo realisations of the SDE")
    horizon = int(case.params["horizon_steps"]) if case.name == "dc-motor" else 12
    t1 = time.perf_counter()
    sim = prob.simulate(n_paths=n_paths, horizon=horizon, refinement="abstract-run", seed=seed)
    print(f"simulated {n_paths} paths x {horizon} sampling intervals in {time.perf_counter() - t1:.2f} s (seed {seed})")
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    paths = plotting.write_case_figures(case, sim, out_dir)
    for p in paths:
        print(f"wrote {os.path.abspath(p)}")
    results["simulation"] = sim
    results["figures"] = paths
    check = _case_check
    if check is not None:
        _section("Guarantees of the inflated formulas and their empirical check")
        out = check(case, controller, seed=seed)
        print(out if isinstance(out, str) else getattr(out, "format", lambda: str(out))())
        results["guarantees"] = out
    return results


def main(argv=None) -> int:
    """The ``stochabs-nb`` command (``case NAME`` or ``table NAME``).

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status (0; 2 for a refused setting, 130 when interrupted).
    """
    parser = argparse.ArgumentParser(prog="stochabs-nb", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    pc = sub.add_parser("case", help="run a case study of the paper end to end")
    pc.add_argument("name", choices=["pendulum", "dc-motor"])
    pc.add_argument("--out", default="figures", help="folder for the figures (default: ./figures)")
    pc.add_argument("--paths", type=int, default=100, help="Monte Carlo realisations (default 100, as the paper)")
    pc.add_argument("--seed", type=int, default=2024)
    pc.add_argument("--table-only", action="store_true", help="only the reproduction table")
    pc.add_argument("--no-simulation", action="store_true", help="stop after synthesis")
    pt = sub.add_parser("table", help="print the reproduction table of a case")
    pt.add_argument("name", choices=["pendulum", "dc-motor"])
    sub.add_parser("warm", help="fill the Numba cache by opening both case dashboards (binder/postBuild)")
    args = parser.parse_args(argv)
    try:
        if args.cmd == "table":
            print(reproduce(args.name).format())
            return 0
        if args.cmd == "warm":
            print(f"dashboard warm-up done in {warm():.1f} s")
            return 0
        run_case(
            args.name,
            args.out,
            abstraction=not args.table_only,
            simulation=not args.no_simulation,
            n_paths=args.paths,
            seed=args.seed,
        )
    except KeyboardInterrupt:
        print("\ninterrupted", file=sys.stderr)
        return 130
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
