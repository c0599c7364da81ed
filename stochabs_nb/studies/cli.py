"""Command line: ``stochabs-nb case NAME`` runs a case study of the paper end to end.

Steps (each printed with its numbers and timings): the reproduction table (certificates, moment
bounds, both theorems, in the paper and sound conventions), the abstraction S_q on the paper's grid,
the controller synthesis for the paper's specification, Monte Carlo closed-loop simulation with the
paper's figures written as PNG files, and the probabilistic guarantees with their empirical check.

Every option is checked before any stage runs (exit status 2, one line on stderr); an error of a stage
prints one line ``error: ...`` (exit status 1; the traceback with ``--debug`` or ``STOCHABS_NB_DEBUG=1``);
Ctrl-C stops cleanly (exit status 130) and leaves no partial figure file.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

from stochabs_nb.core import coerce as _co
from stochabs_nb.studies import cases

__all__ = ["main", "run_case"]


#: environment variable that, set to a non-empty value other than 0, shows the tracebacks of errors
DEBUG_ENV = "STOCHABS_NB_DEBUG"
_SEED_MAX = 2**64 - 1


def _reproduce(name):
    from stochabs_nb.studies.reproduction import reproduce

    return reproduce(name)


def _horizon(case) -> int:
    """Sampling steps of the closed-loop figures (the DC motor's paper horizon, 12 for the pendulum)."""
    return int(case.params["horizon_steps"]) if case.name == "dc-motor" else 12


def _check_out_dir(out_dir, option: str = "out_dir") -> str:
    """``out_dir`` a folder that exists and is writable, or that can be created (checked, not created)."""
    if not isinstance(out_dir, (str, os.PathLike)) or not str(out_dir).strip():
        raise _co.InputError(f"{option} must be a folder path, got {out_dir!r:.60}.")
    out = os.path.abspath(os.fspath(out_dir))
    if os.path.exists(out):
        if not os.path.isdir(out):
            raise _co.InputError(f"{option} {out_dir}: exists and is not a folder; give a folder for the PNG files.")
        if not os.access(out, os.W_OK | os.X_OK):
            raise _co.InputError(f"{option} {out_dir}: the folder is not writable; choose another folder.")
        return out
    parent = os.path.dirname(out)
    while parent and not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not parent or not os.path.isdir(parent):
        raise _co.InputError(
            f"{option} {out_dir}: {parent!r} is not a folder; the figures' folder cannot be created there."
        )
    if not os.access(parent, os.W_OK | os.X_OK):
        raise _co.InputError(
            f"{option} {out_dir}: cannot create it in {parent!r} (not writable); choose another folder."
        )
    return out


def _check_paths_fit(case, n_paths: int, option: str = "n_paths") -> None:
    """Refuse (MemoryBudgetError) a number of paths whose simulation would not fit, before any stage runs."""
    from stochabs_nb.core.memory import MemoryBudgetError
    from stochabs_nb.simulation.integrate import _check_memory, choose_substeps

    n_sub, _ = choose_substeps(case.system, float(case.params["tau"]))
    try:
        _check_memory(n_paths, _horizon(case), n_sub, case.system, True, None)
    except MemoryBudgetError as exc:
        m = re.search(r"At most (\d+) paths fit", str(exc))
        need = str(exc).split(" would need about ")[-1].split(",")[0]
        fits = f"at most {m.group(1)} fit: use {option} {m.group(1)} or fewer" if m else "not even one path fits"
        raise MemoryBudgetError(
            f"{option} {n_paths}: the closed-loop simulation of the case would need about {need}, over its memory "
            f"budget; {fits}."
        ) from None


def _write_figures(case, sim, out_dir: str) -> list:
    """The case's figures in ``out_dir``: written into a hidden folder there, then moved (no partial file)."""
    from stochabs_nb.viz import plotting

    made = not os.path.isdir(out_dir)
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=".stochabs-nb-", dir=out_dir)
    done = False
    try:
        written = plotting.write_case_figures(case, sim, tmp)
        paths = []
        for p in written:
            target = os.path.join(out_dir, os.path.basename(p))
            os.replace(p, target)
            paths.append(target)
        done = True
        return paths
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        if not done and made:
            try:
                os.rmdir(out_dir)
            except OSError:
                pass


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
    mc_paths: int = 1000,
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
        Closed-loop realisations simulated for the figures.
    seed : int
        Seed of the simulation and of the guarantees' empirical check.
    stream : None
        Unused (kept for compatibility; everything is printed to stdout).
    mc_paths : int
        Realisations of the Monte Carlo check of the guarantees (and as many again for its domain-exit estimate).

    Returns
    -------
    dict
        ``case``, ``table`` and, as far as the run went, ``abstraction`` and ``synthesis`` (the reports of
        :func:`stochabs_nb.studies.report.case_report`), ``simulation``, ``figures`` (paths), ``guarantees``
        and ``problem`` (the Problem).
    """
    case = cases.get_case(name)
    n_paths = _co.integer("n_paths", n_paths, low=1, hint="The number of closed-loop realisations (e.g. 100).")
    mc_paths = _co.integer(
        "mc_paths", mc_paths, low=1, hint="The paths of the guarantees' Monte Carlo check (e.g. 1000)."
    )
    seed = _co.integer("seed", seed, low=0, high=_SEED_MAX, hint="An integer in [0, 2**64).")
    abstraction, synthesis, simulation = (
        _co.boolean(k, v)
        for k, v in (("abstraction", abstraction), ("synthesis", synthesis), ("simulation", simulation))
    )
    out_dir = _check_out_dir(out_dir) if abstraction and synthesis and simulation else out_dir
    if abstraction and synthesis and simulation:
        _check_paths_fit(case, n_paths)
        _check_paths_fit(case, mc_paths, "mc_paths")
    from stochabs_nb.studies import report

    results = {"case": case.name}
    _section(f"stochabs_nb — case study '{case.name}': {case.description}")
    t0 = time.perf_counter()
    table = _reproduce(case.name)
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
    horizon = _horizon(case)
    t1 = time.perf_counter()
    sim = prob.simulate(n_paths=n_paths, horizon=horizon, refinement="abstract-run", seed=seed)
    print(f"simulated {n_paths} paths x {horizon} sampling intervals in {time.perf_counter() - t1:.2f} s (seed {seed})")
    paths = _write_figures(case, sim, out_dir)
    for p in paths:
        print(f"wrote {os.path.abspath(p)}")
    results["simulation"] = sim
    results["figures"] = paths
    from stochabs_nb.studies.guarantees_table import case_check as check

    if check is not None:
        _section("Guarantees of the inflated formulas and their empirical check")
        print(f"Monte Carlo check over {mc_paths} paths (seed {seed}; --mc-paths)")
        out = check(case, controller, seed=seed, n_paths=mc_paths)
        print(out if isinstance(out, str) else getattr(out, "format", lambda: str(out))())
        results["guarantees"] = out
    return results


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (no usage block): ``stochabs-nb case: error: ...`` and exit status 2."""

    def error(self, message):  # noqa: D102 - argparse's hook
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())} (see {self.prog} --help)\n")


def _case_name(text: str) -> str:
    try:
        return cases.get_case(text).name
    except ValueError:
        known = ", ".join(cases.CASE_NAMES)
        raise argparse.ArgumentTypeError(f"unknown case {text!r}; known cases: {known}") from None


def _int_in(low: int, high: int, shown: str = ""):
    def parse(text: str) -> int:
        try:
            v = int(str(text).strip(), 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
        if not low <= v <= high:
            raise argparse.ArgumentTypeError(f"must be {shown or f'in [{low}, {high}]'}, got {v}")
        return v

    parse.__name__ = "integer"
    return parse


def _debug(args) -> bool:
    env = os.environ.get(DEBUG_ENV, "").strip()
    return bool(getattr(args, "debug", False)) or (env not in ("", "0"))


def _forget_interrupt() -> None:
    """Clear CPython's "unhandled KeyboardInterrupt" mark after the command handled Ctrl-C itself.

    CPython (3.11) sets it whenever a KeyboardInterrupt leaves code run through ``PyRun_*`` (some extension modules
    run code that way while being imported), even when a caller catches the exception later; at exit it then kills
    the process with SIGINT (status -2) instead of returning the command's 130.  Best effort: where the flag is not
    reachable the shell still reports 130 (128 + SIGINT).
    """
    try:
        import ctypes

        ctypes.c_int.in_dll(ctypes.pythonapi, "_Py_UnhandledKeyboardInterrupt").value = 0
    except Exception:  # noqa: BLE001 - not CPython 3.11, or the symbol is not exported
        pass


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def main(argv=None) -> int:
    """The ``stochabs-nb`` command (``case NAME``, ``table NAME`` or ``warm``).

    Every option is checked before any stage runs: a bad one prints one line on stderr and exits with status 2
    (``--out`` naming a file, ``--paths 0``, a seed outside ``[0, 2**64)``, an unknown case, a number of paths
    whose simulation would not fit in memory).  An error of a stage prints one line ``error: ...`` and exits with
    status 1 (the traceback with ``--debug`` or the environment variable ``STOCHABS_NB_DEBUG=1``).

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status: 0; 1 for an error of a stage; 2 for a refused option; 130 when interrupted (Ctrl-C).
    """
    parser = _Parser(prog="stochabs-nb", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true", help=f"show tracebacks of errors (or set {DEBUG_ENV}=1)")
    sub = parser.add_subparsers(dest="cmd", required=True)
    pc = sub.add_parser("case", help="run a case study of the paper end to end")
    pc.add_argument("name", type=_case_name, help=f"one of {', '.join(cases.CASE_NAMES)}")
    pc.add_argument("--out", default="figures", help="folder for the figures (default: ./figures)")
    pc.add_argument(
        "--paths",
        type=_int_in(1, 2**63 - 1, "a positive integer"),
        default=100,
        help="closed-loop realisations for the figures (default 100, as the paper)",
    )
    pc.add_argument(
        "--mc-paths",
        type=_int_in(1, 2**63 - 1, "a positive integer"),
        default=1000,
        help="paths of the guarantees' Monte Carlo check (default 1000)",
    )
    pc.add_argument("--seed", type=_int_in(0, _SEED_MAX, "an integer in [0, 2**64 - 1]"), default=2024)
    pc.add_argument("--table-only", action="store_true", help="only the reproduction table")
    pc.add_argument("--no-simulation", action="store_true", help="stop after synthesis")
    pc.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks of errors")
    pt = sub.add_parser("table", help="print the reproduction table of a case")
    pt.add_argument("name", type=_case_name, help=f"one of {', '.join(cases.CASE_NAMES)}")
    pt.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks of errors")
    pw = sub.add_parser("warm", help="fill the Numba cache by opening both case dashboards (binder/postBuild)")
    pw.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks of errors")
    args = parser.parse_args(argv)
    debug = _debug(args)
    try:
        if args.cmd == "case" and not (args.table_only or args.no_simulation):
            try:
                _check_out_dir(args.out, "--out")
                _check_paths_fit(cases.get_case(args.name), args.paths, "--paths")
                _check_paths_fit(cases.get_case(args.name), args.mc_paths, "--mc-paths")
            except ValueError as exc:
                parser.exit(2, f"stochabs-nb case: error: {_one_line(exc)}\n")
        if args.cmd == "table":
            print(_reproduce(args.name).format())
            return 0
        if args.cmd == "warm":
            from stochabs_nb.viz.dashboard import warm

            print(f"dashboard warm-up done in {warm():.1f} s")
            return 0
        run_case(
            args.name,
            args.out,
            abstraction=not args.table_only,
            simulation=not args.no_simulation,
            n_paths=args.paths,
            seed=args.seed,
            mc_paths=args.mc_paths,
        )
    except KeyboardInterrupt:
        print("\ninterrupted", file=sys.stderr)
        _forget_interrupt()
        return 130
    except Exception as exc:  # noqa: BLE001 - one line, the traceback on demand
        if debug:
            raise
        kind = "error" if isinstance(exc, ValueError) else f"error ({type(exc).__name__})"
        hint = "" if isinstance(exc, ValueError) else f" [rerun with --debug or {DEBUG_ENV}=1 for the traceback]"
        print(f"{kind}: {_one_line(exc)}{hint}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    _status = main()
    if _status == 130:  # interrupted: everything is cleaned up; exit now with the status (see _forget_interrupt)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    raise SystemExit(_status)
