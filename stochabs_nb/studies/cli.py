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
from pathlib import Path

from stochabs_nb.core import coerce as _co
from stochabs_nb.core.paper import cite
from stochabs_nb.studies import _blas, cases
from stochabs_nb.studies.progress import CompileWatch, Stage, stage_bar
from stochabs_nb.studies.textfmt import WIDTH, fit, legend, wrap
from stochabs_nb.studies.textfmt import table as table_text

__all__ = ["main", "run_case"]


#: environment variable that, set to a non-empty value other than 0, shows the tracebacks of errors
DEBUG_ENV = "STOCHABS_NB_DEBUG"
_SEED_MAX = 2**64 - 1


def _reproduce(name):
    from stochabs_nb.studies.reproduction import reproduce

    return reproduce(name)


#: sampling steps of the paper's closed-loop figures where they differ from the guarantees' horizon N
_FIGURE_STEPS = {"pendulum": 12}


def _horizon(case) -> int:
    """Sampling steps of the closed-loop figures: ``params["figure_steps"]``, the paper's figures' horizon (12 for
    the pendulum), else ``params["horizon_steps"]`` (the specification's horizon N), else 10."""
    p = getattr(case, "params", {}) or {}
    if p.get("figure_steps") is not None:
        return int(p["figure_steps"])
    if case.name in _FIGURE_STEPS:
        return _FIGURE_STEPS[case.name]
    return int(p["horizon_steps"]) if p.get("horizon_steps") is not None else 10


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
    lines = wrap(title, WIDTH, "", "").splitlines()
    rule = "=" * max(len(x) for x in lines)
    print()
    print(rule)
    print("\n".join(lines))
    print(rule)


def _say(text: str = "") -> None:
    """Print ``text`` with every line at most 100 columns."""
    print(fit(text), flush=True)


def _format_reproduction(table) -> str:
    """The reproduction table within 100 columns: its own ``format()`` when it fits, else laid out here."""
    import dataclasses
    import inspect

    fmt = table.format
    try:
        text = fmt(width=WIDTH) if "width" in inspect.signature(fmt).parameters else fmt()
    except (TypeError, ValueError):
        text = fmt()
    has_legend = "legend" in text.lower()
    if all(len(line) <= WIDTH for line in text.splitlines()):
        return text if has_legend else text + "\n\n" + legend(_REPRO_LEGEND)
    rows = list(getattr(table, "rows", ()))
    if not rows or not dataclasses.is_dataclass(rows[0]):
        return fit(text)
    names = [f.name for f in dataclasses.fields(rows[0]) if f.name != "note"]
    titles = {
        "quantity": "quantity",
        "published": "published",
        "paper": "paper",
        "sound_printed": "sound (printed P)",
        "sound_own": "sound (own P)",
        "status": "status",
    }
    head = [titles.get(n, n.replace("_", " ")) for n in names]
    body = [[_cell(getattr(r, n)) for n in names] for r in rows]
    notes = [str(getattr(r, "note", "") or "") for r in rows]
    out = [f"Reproduction table: {getattr(table, 'case', '')}", table_text(head, body, notes)]
    extra = [str(n) for n in getattr(table, "notes", ()) or ()]
    if extra:
        out += ["", "Notes:"] + [wrap(n, WIDTH, "  ", "  ") for n in extra]
    own = getattr(table, "legend", None)
    if own:
        out += ["", legend(own() if callable(own) else own)]
    else:
        out += ["", legend(_REPRO_LEGEND)]
    return "\n".join(out)


def _cell(v) -> str:
    import math

    import numpy as np

    if v is None:
        return "—"
    if isinstance(v, str):
        return v
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    try:
        v = float(v)
    except (TypeError, ValueError):
        return str(v)
    return f"{v:.6g}" if math.isfinite(v) else "inf"


#: the legend of the reproduction table (used where the table prints none of its own)
_REPRO_LEGEND = (
    ("published", "the number printed in the paper ('—': the paper prints none)"),
    ("paper", "the paper's formulas and printed certificate as printed (paper convention, errata not applied)"),
    ("sound (printed P)", "the sound convention (errata E1-E8 applied) with the paper's printed P, where it holds"),
    ("sound (own P)", "the sound convention with this toolkit's own certificate"),
    (
        "status",
        "judges the paper column against the published number: match = rounds to the printed digits; close = "
        "within 0.1%; rounded up = the paper claims 'at least p' but its own formula gives less; deviation = "
        "differs (the note says why, with the erratum); derived = not printed, computed from printed numbers; "
        "sound only = a rule the paper does not have; n/a = nothing to compare. A sound value is never judged "
        "against a published unsound one",
    ),
)

#: the legend of the guarantees' Monte Carlo check
_CHECK_LEGEND = (
    ("bound", "the theorem's guaranteed lower bound on the probability (sound or paper convention)"),
    (
        "Monte Carlo",
        "the fraction of simulated paths for which the event held, with its 95% Clopper-Pearson (CP) interval",
    ),
    (
        "consistent",
        "the bound is at most the upper CP end: the simulation does not contradict it (a check of the "
        "bound, not a proof); VIOLATED: the bound is above the whole interval",
    ),
    (
        "slack",
        "the radius the empirical fraction needs next to the radius r the bound uses (smaller: the bound is "
        "conservative)",
    ),
    (
        "leaving D / Z",
        "the constants of the bound hold on D (Z); a path that leaves it is outside the theorem's "
        "assumption; 'left D' at a sampling time is the domain, 'left the winning region' the controller's domain",
    ),
)

#: the legend of the sound design (cases without published numbers)
_DESIGN_LEGEND = (
    ("rule", "the admissibility rule of the sound design that gives the largest eta (theorem='auto')"),
    ("binds", "the condition of that rule that limits eta"),
    ("eta used / largest admissible eta", "the grid's quantisation and the largest one the rule admits"),
    (
        "guarantee",
        "a lower bound on the probability of the inflated formula, sound convention; 'if the paths stay in "
        "D' where a constant is a supremum over D",
    ),
)


def _format_design(case, prob) -> str:
    """The sound design of a case without published numbers, and the guarantees it gives."""
    d = prob.design()
    out = [f"Sound design of '{case.name}' (no published numbers: nothing to reproduce)"]
    rows = [
        ("convention", d.convention),
        ("rule", f"{getattr(d, 'theorem_label', d.theorem)} (theorem={d.theorem!r})"),
        ("feasible", "yes" if d.feasible else "no"),
        ("tau", f"{d.tau:g}"),
        ("epsilon", f"{d.epsilon:g}"),
        ("eta used", _cell(getattr(d, "eta", None))),
        ("largest admissible eta", _cell(getattr(d, "eta_max", None))),
        ("smallest certifiable epsilon", _cell(getattr(d, "eps_lower_bound", None))),
        ("binds", str(getattr(d, "binding", "") or "—")),
        ("|X_q| x |U_q|", f"{getattr(d, 'n_states', 0):,} x {getattr(d, 'n_inputs', 0):,}"),
        ("memory", f"{getattr(d, 'memory_bytes', 0) / 2**20:.1f} MiB"),
        ("moment order q", str(getattr(d, "q", "—"))),
    ]
    out.append(table_text(("quantity", "value"), rows, wrap_col=1))
    msg = str(getattr(d, "message", "") or "")
    if msg:
        out += ["", wrap("design: " + msg, WIDTH, "", "  ")]
    if d.feasible:
        try:
            g = prob.guarantees()
        except ValueError as exc:
            out += ["", f"guarantees: not available ({_one_line(exc)})"]
        else:
            grow = [
                (
                    f"Theorem {r['theorem']}",
                    r["what"],
                    f"{r['radius']:g}",
                    "—" if r["probability"] is None else f">= {100 * r['probability']:.1f}%",
                )
                for r in g
            ]
            out += [
                "",
                f"Guarantees of the formula {case.spec} inflated by r (sound convention, N = {prob.horizon} steps):",
                table_text(
                    ("theorem", "event", "r", "probability"), grow, [str(r.get("note", "")) for r in g], wrap_col=1
                ),
            ]
    out += ["", legend(_DESIGN_LEGEND)]
    return "\n".join(out)


def run_case(
    name,
    out_dir: str = "figures",
    *,
    abstraction: bool = True,
    synthesis: bool = True,
    simulation: bool = True,
    n_paths: int = 100,
    seed: int = 2024,
    stream=None,
    mc_paths: int = 1000,
    progress: bool = True,
    precompile: bool = False,
) -> dict:
    """Run the case study ``name`` end to end and print every number (every line at most 100 columns).

    A thin client of :class:`stochabs_nb.pipeline.Problem` (:func:`stochabs_nb.studies.cases.problem` on the
    paper's grid): the model, the controller and the simulation are its cached stages.  A case with published
    numbers starts with its reproduction table; a case without (``published`` empty, e.g. ``"room-temperature"``)
    with its sound design and the guarantees it gives.  While Numba compiles a kernel for the first time a line
    says so (on stderr); each stage's time is printed as run time and compile time apart.

    Parameters
    ----------
    name : str or Case
        A case name (``"pendulum"``, ``"dc-motor"``, ``"room-temperature"``) or a case object.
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
    progress : bool
        Show tqdm progress bars (stderr) for the abstraction, the synthesis, the simulation and the check.
    precompile : bool
        On a cold Numba cache, compile the kernels of the later stages (simulation, the flow kernels of a nonlinear
        build) in a background process on the second core while this one works (the command's default; off when
        ``STOCHABS_NB_NO_PRECOMPILE`` is set).  The results do not depend on it.

    Returns
    -------
    dict
        ``case``, ``table`` (``None`` for a case without published numbers) and, as far as the run went,
        ``abstraction`` and ``synthesis`` (the reports of :func:`stochabs_nb.studies.report.case_report`),
        ``simulation``, ``figures`` (paths), ``guarantees``, ``problem`` (the Problem) and ``timings``
        (``{stage: (run seconds, compile seconds, of them first-run-only seconds)}``).

    Raises
    ------
    ValueError
        For an unknown case, a bad option (before any stage runs), or an error of a stage.

    References
    ----------
    Equation (6.1) (``example``) and Equation (6.2) (``DCmotor``): the paper's case studies end to end, the symbolic
    model of Equation (5.1) (``T2``) on the paper's grid, the controller for the case's specification refined to the
    SDE (Section 5 (``existence``)), and the guarantees of Theorem 5.10 (``lemma6``) and Theorem 5.12 (``lemma2``)
    with their Monte Carlo check (sound convention: errata E1-E8, docs/errata.md).
    """
    case = cases.get_case(name) if isinstance(name, str) else name
    if not all(hasattr(case, a) for a in ("name", "system", "params", "spec", "labels", "x0")):
        raise _co.InputError(f"name must be a case name or a Case, got {type(name).__name__}.")
    n_paths = _co.integer("n_paths", n_paths, low=1, hint="The number of closed-loop realisations (e.g. 100).")
    mc_paths = _co.integer(
        "mc_paths", mc_paths, low=1, hint="The paths of the guarantees' Monte Carlo check (e.g. 1000)."
    )
    seed = _co.integer("seed", seed, low=0, high=_SEED_MAX, hint="An integer in [0, 2**64).")
    abstraction, synthesis, simulation, progress = (
        _co.boolean(k, v)
        for k, v in (
            ("abstraction", abstraction),
            ("synthesis", synthesis),
            ("simulation", simulation),
            ("progress", progress),
        )
    )
    out_dir = _check_out_dir(out_dir) if abstraction and synthesis and simulation else out_dir
    if abstraction and synthesis and simulation:
        _check_paths_fit(case, n_paths)
        _check_paths_fit(case, mc_paths, "mc_paths")
    precompile = _co.boolean("precompile", precompile)
    holder = []  # the background compilation, once started
    try:
        with _blas.single_thread(), CompileWatch() as watch:
            return _run_case(
                case,
                out_dir,
                abstraction,
                synthesis,
                simulation,
                n_paths,
                seed,
                mc_paths,
                progress,
                watch,
                holder if precompile else None,
            )
    finally:
        for bg in holder:
            bg.stop()


def _run_case(case, out_dir, abstraction, synthesis, simulation, n_paths, seed, mc_paths, progress, watch, holder=None):
    from stochabs_nb.simulation.integrate import show_progress
    from stochabs_nb.studies import report

    timings = {}
    results = {"case": case.name, "timings": timings}
    waited = {}

    def start_background():
        # started at the beginning: the analysis runs meanwhile with one BLAS thread (run_case), whose busy-waiting
        # workers had slowed it down 2-5x next to another process; the stages after it are single-threaded
        # compilation most of the time, which leaves the second core free
        if holder is None or not abstraction:
            return
        from stochabs_nb.studies import precompile as _pre

        bg = _pre.start(case, simulation=synthesis and simulation)
        if bg is not None:
            holder.append(bg)
            results["_background"] = (bg, waited)

    def wait_for(stage):
        # a kernel of this stage that the background process is compiling right now: wait for it rather than
        # compile it a second time here (a kernel it has not started is compiled here as usual)
        for bg in holder or ():
            waited[stage] = bg.enter(stage)

    def done(stage, st):
        timings[stage] = (st.run_s, st.compile_s, st.first_run_s)
        _trace(f"main done {stage}")

    _section(f"stochabs_nb — case study '{case.name}': {case.description}")
    published = bool(getattr(case, "published", None))
    prob = None
    from stochabs_nb.studies.precompile import _trace

    _trace("main start")
    start_background()
    with Stage(watch) as st:
        if published:
            table = _reproduce(case.name)
            print(_format_reproduction(table))
        else:
            table = None
            prob = cases.problem(case, abstract_kwargs={"progress": progress})
            print(_format_design(case, prob))
    done("analysis", st)
    print(f"\n(analysis in {st.timing()})")
    results["table"] = table
    if not abstraction:
        return _finish(results)

    if prob is None:
        prob = cases.problem(case, abstract_kwargs={"progress": progress})
    results["problem"] = prob
    _section(
        f"Symbolic model S_q(Sigma) on the paper's grid ({cite('T2')})" if published else "Symbolic model S_q(Sigma)"
    )
    with Stage(watch) as st:
        wait_for("abstraction")
        rep = report.abstraction_report(case, prob.model())
    done("abstraction", st)
    _say(report.format_case_report(rep))
    _say(f"  wall time      : {st.timing()}")
    results["abstraction"] = rep
    model = rep.get("model")
    if not synthesis or model is None:
        return _finish(results)

    _section(f"Controller synthesis for {case.spec}")
    with Stage(watch) as st:
        wait_for("synthesis")
        t_load = report.warm_up((report.semantics_of(prob.semantics, model),))
        bar = stage_bar("synthesis", len(_SYNTH_STEPS), progress)

        def step(name):
            if name in _SYNTH_STEPS:
                bar.set_postfix_str(name, refresh=False)
                bar.update(1)

        try:
            ctrl = prob.controller(progress=step)
        finally:
            bar.close()
        srep = report.synthesis_report(case, model, ctrl, kernel_load_s=t_load)
    done("synthesis", st)
    _say(report.format_case_report(srep))
    _say(f"  wall time: {st.timing()}")
    results["synthesis"] = srep
    controller = srep.get("controller")
    if not simulation or controller is None:
        return _finish(results)
    if not srep.get("x0_winning", True):
        _say(
            "\nThe closed loop is not simulated: x0 is not winning, the controller is not defined along its run "
            "(see above)."
        )
        return _finish(results)

    _section(f"Closed loop: {n_paths} Monte Carlo realisations of the SDE")
    horizon = _horizon(case)
    with Stage(watch) as st:
        wait_for("simulation")
        with show_progress("simulating" if progress else None):
            sim = prob.simulate(n_paths=n_paths, horizon=horizon, refinement="abstract-run", seed=seed)
    done("simulation", st)
    _say(f"simulated {n_paths} paths x {horizon} sampling intervals in {st.timing()} (seed {seed})")
    paths = _write_figures(case, sim, out_dir)
    for p in paths:
        _say(f"wrote {os.path.abspath(p)}")
    results["simulation"] = sim
    results["figures"] = paths
    from stochabs_nb.studies import guarantees_table as gt

    _section("Guarantees of the inflated formulas and their empirical check")
    _say(f"Monte Carlo check over {mc_paths} paths (seed {seed}; --mc-paths)")
    with Stage(watch) as st:
        bar = stage_bar("Monte Carlo check", 4 if published else 3, progress)

        def step(name):
            bar.set_postfix_str(name, refresh=False)
            bar.update(1)

        try:
            with show_progress("  paths" if progress else None):
                if published:
                    out = gt.case_check(case, controller, seed=seed, n_paths=mc_paths, progress=step)
                else:
                    out = gt.design_check(case, prob, controller, seed=seed, n_paths=mc_paths, progress=step)
        finally:
            bar.close()
    done("check", st)
    _say(out if isinstance(out, str) else getattr(out, "format", lambda: str(out))())
    _say(f"(check in {st.timing()})")
    _say("")
    _say(legend(_CHECK_LEGEND))
    results["guarantees"] = out
    return _finish(results)


#: the synthesis stages reported to the progress bar (synthesize's progress callback)
_SYNTH_STEPS = ("parse", "labels", "translate", "prepare", "solve")


def _finish(results: dict) -> dict:
    t = results["timings"]
    bg, waited = results.pop("_background", (None, {}))
    if t:
        run = sum(x[0] for x in t.values())
        comp = sum(x[1] for x in t.values())
        first = sum(x[2] for x in t.values())
        parts = ", ".join(
            f"{k} {x[0]:.2f} s" + (f" (+{x[1]:.2f} s compiling)" if x[1] >= 0.005 else "") for k, x in t.items()
        )
        _section("Timings")
        _say(f"run time {run:.2f} s: {parts}")
        if comp >= 0.005:
            rest = comp - first
            _say(
                f"compiling Numba kernels: {comp:.2f} s in all, {first:.2f} s of it first run only (those kernels "
                "are cached on disk, NUMBA_CACHE_DIR)"
                + (
                    f"; {rest:.2f} s (generated code, e.g. a nonlinear drift) recurs on every run"
                    if rest >= 0.005
                    else ""
                )
            )
        else:
            _say("no kernel was compiled (all loaded from Numba's cache)")
    if bg is not None:
        done = bg.done()
        results["precompile"] = {
            "kernels": bg.labels,
            "finished": tuple(x for x in bg.labels if x in done),
            "waited_s": float(sum(waited.values())),
        }
        fin = ", ".join(results["precompile"]["finished"]) or "none"
        _say(
            f"compiled in a background process on the second core: {fin} (of {', '.join(bg.labels)}); this "
            f"process waited {results['precompile']['waited_s']:.2f} s for it (--no-precompile: all compiled here)"
        )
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


_DESCRIPTION = (
    "stochabs-nb runs the case studies of Zamani et al., 'Symbolic control of stochastic systems via "
    "approximately bisimilar finite abstractions', end to end: the reproduction table (or, for a case without "
    "published numbers, the sound design), the symbolic model, the controller, the closed-loop simulation with "
    "the paper's figures, and the guarantees with their Monte Carlo check."
)
_EPILOG = (
    "Every option is checked before any stage runs (exit status 2). An error of a stage prints one line "
    f"(exit status 1; the traceback with --debug or {DEBUG_ENV}=1); Ctrl-C stops cleanly (exit status 130). "
    "Tables go to stdout, at most 100 columns wide; progress bars and the one-time 'compiling kernels' line go "
    "to stderr."
)


def _version() -> str:
    from stochabs_nb._version import __version__

    return __version__


def _parser() -> argparse.ArgumentParser:
    """The argument parser of ``stochabs-nb`` (plain-text help, no markup)."""
    names = ", ".join(cases.CASE_NAMES)
    parser = _Parser(
        prog="stochabs-nb",
        description=_DESCRIPTION,
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.description = wrap(_DESCRIPTION, 79, "", "")
    parser.epilog = wrap(_EPILOG, 79, "", "")
    parser.add_argument("--version", action="version", version=f"stochabs-nb {_version()}")
    parser.add_argument("--debug", action="store_true", help=f"show tracebacks of errors (or set {DEBUG_ENV}=1)")
    sub = parser.add_subparsers(dest="cmd", required=True, metavar="{case,table,warm}")
    case_help = (
        "run a case study end to end; prints the reproduction table (or the sound design), the symbolic model, "
        "the synthesis, the closed-loop simulation (writes the figures as PNG) and the guarantees' Monte Carlo "
        "check, with timings"
    )
    pc = sub.add_parser(
        "case",
        help=case_help,
        description=wrap(
            case_help[0].upper() + case_help[1:] + ". Each stage's time is printed as run time and Numba compile "
            "time apart (compiling happens on the first run only).",
            79,
            "",
            "",
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    pc.add_argument("name", type=_case_name, help=f"one of {names}")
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
    pc.add_argument(
        "--seed",
        type=_int_in(0, _SEED_MAX, "an integer in [0, 2**64 - 1]"),
        default=2024,
        help="seed of the simulation and of the check (default 2024)",
    )
    pc.add_argument("--table-only", action="store_true", help="print only the reproduction table (or design)")
    pc.add_argument("--no-simulation", action="store_true", help="stop after the synthesis (no figures, no check)")
    pc.add_argument("--no-progress", action="store_true", help="no progress bars on stderr")
    pc.add_argument(
        "--no-precompile",
        action="store_true",
        help="compile every kernel in this process (by default, on a cold Numba cache, a background process "
        "compiles the later stages' kernels on a second core; also STOCHABS_NB_NO_PRECOMPILE=1)",
    )
    pc.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks of errors")
    table_help = (
        "print the reproduction table of a case (published numbers beside the paper-convention and sound values, "
        "with a legend), or the sound design of a case without published numbers"
    )
    pt = sub.add_parser(
        "table",
        help=table_help,
        description=wrap(table_help[0].upper() + table_help[1:] + ".", 79, "", ""),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    pt.add_argument("name", type=_case_name, help=f"one of {names}")
    pt.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks of errors")
    warm_help = "fill the Numba cache by opening every case's dashboard (binder/postBuild); prints the time it took"
    pw = sub.add_parser(
        "warm",
        help=warm_help,
        description=wrap(warm_help[0].upper() + warm_help[1:] + ".", 79, "", ""),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    pw.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks of errors")
    return parser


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

    Raises
    ------
    SystemExit
        From argparse, for ``--help`` and ``--version`` (status 0) and for a refused option (status 2, one line on
        stderr); every other error becomes the returned status.

    References
    ----------
    Not from the paper: the command line (Python's argparse). The case studies it runs are those of the paper's
    case-study section: the pendulum of Equation (6.1) (``example``) and the DC motor of Equation (6.2)
    (``DCmotor``).
    """
    parser = _parser()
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
            case = cases.get_case(args.name)
            if getattr(case, "published", None):
                print(_format_reproduction(_reproduce(args.name)))
            else:
                print(_format_design(case, cases.problem(case)))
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
            progress=not args.no_progress,
            precompile=not args.no_precompile,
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
