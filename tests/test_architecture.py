"""Architecture and code-quality checks, run by the README's test command (``python -m pytest``).

- **Layers** (import-linter, contracts in ``pyproject.toml``): each layer of ``stochabs_nb`` imports only the layers
  below it, and no module inside the layers imports one of the old top-level alias shims (docs/architecture.md).
- **Lint and format** (ruff, configuration in ``pyproject.toml``) over the package, the tests, the benchmarks and the
  notebooks' text sources (``notebooks/*.py``; the ``.ipynb`` are generated from them).
- **Docstrings** (numpydoc, in the spirit of python-control's ``docstrings_test.py``): every function and class that a
  public module exports in ``__all__`` has a numpydoc docstring with

  * a summary;
  * functions: a ``Parameters`` section when the signature has a parameter other than ``self`` / ``cls``, and a
    ``Returns`` (or ``Yields``) section when the function returns something other than ``None``.  The rule for
    "returns something": the return annotation when there is one (``None`` / ``NoReturn`` means no); without one, the
    source: a ``yield`` or a ``return <value>`` whose value is not the literal ``None`` in the function's own body
    (nested functions, lambdas and classes do not count);
  * classes: a ``Parameters`` or an ``Attributes`` section (a dataclass's generated ``Name(field, ...)`` docstring is
    not a docstring); an exception class that keeps the standard constructor needs only the summary;
  * no numpydoc parse warning (unknown section, malformed section header);
  * a ``Raises`` section on every function that takes a parameter (bad input is refused with a clear exception) and on
    every class whose own ``__init__`` / ``__new__`` / ``__post_init__`` raises, each exception named there being a
    built-in exception or one of the package's exception classes; the few functions that refuse nothing are listed in
    :data:`NO_RAISES` with the reason;
  * a ``References`` section that either cites the results of the paper the object implements by their printed number
    and label key, ``Theorem 5.1 (``main_theorem``)`` / ``Equation (4.2) (``T2``)`` / ``Section 4 (``symbolic``)``,
    each pair checked against :data:`stochabs_nb.core.paper.LABELS`, or begins with ``Not from the paper:`` and says
    what the object rests on instead (a library, a format, a design choice of the toolkit).

  A public module is one of ``stochabs_nb``'s modules whose dotted path has no component starting with ``_`` and that is
  not an alias shim (a module object registered under another name).  Names in ``__all__`` that are not functions or
  classes (constants) are skipped; so are functions and classes defined outside the package (re-exported NumPy, ...).
  Each object is checked once, under the module that defines it.

The tools are in the ``test`` extra; each check skips, naming the tool, only when that tool is not installed.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil
import re
import shutil
import subprocess
import sys
import textwrap
import typing
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "stochabs_nb"
LINTED = ["stochabs_nb", "tests", "benchmarks", "notebooks"]  # notebooks: the .py sources (.ipynb excluded in config)
ALIAS_SHIMS = {
    f"{PACKAGE}.{m}"
    for m in (
        "bounds",
        "bisimulation",
        "certificates",
        "expression",
        "intervals",
        "grid",
        "plotting",
        "widgets",
        "cases",
        "reproduction",
        "cli",
        "_abstraction_kernels",
        "_simulation_kernels",
        "_synthesis_kernels",
        "_flow_enclosure",
    )
}


# ---------------------------------------------------------------------------------------------------- tools


def _ruff() -> str:
    try:
        from ruff.__main__ import find_ruff_bin

        return str(find_ruff_bin())
    except (ImportError, FileNotFoundError):
        exe = shutil.which("ruff")
        if exe is None:
            pytest.skip("ruff is not installed (pip install '.[test]')")
        return exe


def _run(cmd: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_import_layers():
    """``lint-imports``: the layers contract and the no-alias-shim contract of pyproject.toml are kept."""
    pytest.importorskip("importlinter", reason="import-linter is not installed (pip install '.[test]')")
    r = _run(
        [
            sys.executable,
            "-c",
            "from importlinter.cli import lint_imports_command; lint_imports_command()",
            "--no-cache",
        ]
    )
    assert r.returncode == 0, f"lint-imports found broken contracts:\n{r.stdout[-8000:]}\n{r.stderr[-2000:]}"
    assert re.search(r"Contracts: [1-9][0-9]* kept, 0 broken", r.stdout), r.stdout[-2000:]


def test_layer_contract_matches_the_package():
    """Every subpackage / top-level module of stochabs_nb is either in a layer or a documented alias shim."""
    import tomllib

    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]
    layers = next(c for c in cfg if c["type"] == "layers")["layers"]
    in_layers = {m.strip().strip("()") for layer in layers for m in layer.split("|")}
    forbidden = next(c for c in cfg if c["type"] == "forbidden")
    assert set(forbidden["forbidden_modules"]) == ALIAS_SHIMS
    assert set(forbidden["source_modules"]) == in_layers, "the shim contract must cover every layer"
    pkg_dir = ROOT / PACKAGE
    top = {f"{PACKAGE}.{p.stem}" for p in pkg_dir.glob("*.py") if p.stem != "__init__"}
    top |= {f"{PACKAGE}.{p.parent.name}" for p in pkg_dir.glob("*/__init__.py")}
    unplaced = sorted(top - in_layers - ALIAS_SHIMS)
    assert not unplaced, f"modules in no layer of the import-linter contract (pyproject.toml): {unplaced}"
    missing = sorted(m for m in in_layers if m not in top)
    assert not missing, f"layers of the contract that do not exist in the package: {missing}"


def _module_file(name: str) -> Path:
    base = ROOT.joinpath(*name.split("."))
    return base / "__init__.py" if base.is_dir() else base.with_suffix(".py")


def test_ignored_imports_are_compat_hooks_only():
    """Each ``ignore_imports`` exception of the layers contract is an import inside a module ``__getattr__`` only."""
    import tomllib

    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]
    ignored = [c for c in cfg if c["type"] == "layers"][0].get("ignore_imports", [])
    offenders = []
    for line in ignored:
        importer, imported = (x.strip() for x in line.split("->"))
        path = _module_file(importer)
        tree = ast.parse(path.read_text())
        pkg = importer if path.name == "__init__.py" else importer.rpartition(".")[0]
        hits = []  # (line, inside __getattr__)

        def visit(node, in_hook):
            for child in ast.iter_child_nodes(node):
                hook = in_hook or (isinstance(child, ast.FunctionDef) and child.name == "__getattr__" and node is tree)
                if isinstance(child, ast.ImportFrom):
                    base = child.module or ""
                    if child.level:
                        parts = pkg.split(".")[: len(pkg.split(".")) - child.level + 1]
                        base = ".".join(parts + ([child.module] if child.module else []))
                    names = {base} | {f"{base}.{a.name}" for a in child.names}
                    if imported in names:
                        hits.append((child.lineno, hook))
                elif isinstance(child, ast.Import) and any(a.name == imported for a in child.names):
                    hits.append((child.lineno, hook))
                visit(child, hook)

        visit(tree, False)
        if not hits:
            offenders.append(f"{line}: no such import in {path.relative_to(ROOT)} (remove the exception)")
        offenders += [
            f"{line}: {path.relative_to(ROOT)}:{ln} imports it outside the module's __getattr__"
            for ln, hook in hits
            if not hook
        ]
    assert not offenders, "\n".join(offenders)


def test_ruff_check():
    """``ruff check`` over the package, tests, benchmarks and notebook sources."""
    r = _run([_ruff(), "check", "--no-cache", "--output-format", "concise", *LINTED])
    assert r.returncode == 0, f"ruff check:\n{r.stdout[-12000:]}\n{r.stderr[-2000:]}"


def test_ruff_format():
    """``ruff format --check``: the code is formatted (run ``ruff format`` on the same paths to fix)."""
    r = _run([_ruff(), "format", "--check", "--no-cache", "--output-format", "concise", *LINTED])
    assert r.returncode == 0, (
        f"ruff format --check: files that `ruff format` would change (then run "
        f"`python notebooks/execute.py --no-exec` so the .ipynb follow their sources):\n"
        f"{r.stdout[-12000:]}\n{r.stderr[-2000:]}"
    )


# ---------------------------------------------------------------------------------------------------- docstrings


def public_modules() -> tuple[list, list[str]]:
    """Import every public module of the package; return (modules, import failures)."""
    pkg = importlib.import_module(PACKAGE)
    mods, failures = [pkg], []
    for info in pkgutil.walk_packages(pkg.__path__, prefix=f"{PACKAGE}.", onerror=lambda name: failures.append(name)):
        name = info.name
        if name in ALIAS_SHIMS or any(part.startswith("_") for part in name.split(".")[1:]):
            continue
        try:
            mod = importlib.import_module(name)
        except Exception as exc:  # noqa: BLE001 - reported as an offender
            failures.append(f"{name}: import failed: {type(exc).__name__}: {exc}")
            continue
        if mod.__name__ != name:  # an alias shim that is not in the list above
            continue
        mods.append(mod)
    return mods, failures


def _target(obj):
    obj = inspect.unwrap(obj)
    return getattr(obj, "py_func", obj)  # a Numba dispatcher: its Python function


def _returns_value(func) -> bool:
    """Does ``func`` return something other than None (see the module docstring for the rule)?"""
    try:
        hints = typing.get_type_hints(func)
    except Exception:  # noqa: BLE001 - unresolvable annotation: fall back on the raw one
        hints = {}
    if "return" in hints or "return" in getattr(func, "__annotations__", {}):
        ann = hints.get("return", func.__annotations__.get("return"))
        return ann not in (None, type(None), "None", typing.NoReturn, "NoReturn")
    if inspect.isgeneratorfunction(func):
        return True
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(func)))
    except (OSError, TypeError, SyntaxError):
        return True  # no source: assume it returns something (the stricter side)
    fdef = tree.body[0]

    def walk(node):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
                continue
            yield child
            yield from walk(child)

    for node in walk(fdef):
        if isinstance(node, (ast.Yield, ast.YieldFrom)):
            return True
        if isinstance(node, ast.Return) and node.value is not None:
            if not (isinstance(node.value, ast.Constant) and node.value.value is None):
                return True
    return False


def _own_doc(obj) -> str | None:
    doc = obj.__dict__.get("__doc__") if inspect.isclass(obj) else obj.__doc__
    if not doc or not doc.strip():
        return None
    if inspect.isclass(obj) and doc.startswith(f"{obj.__name__}(") and doc.rstrip().endswith(")"):
        return None  # generated by @dataclass / NamedTuple
    return inspect.cleandoc(doc)


def docstring_problems(obj) -> list[str]:
    """The ways in which ``obj``'s docstring misses the numpydoc rule (empty list: none)."""
    from numpydoc.docscrape import NumpyDocString

    doc = _own_doc(obj)
    if doc is None:
        return ["no docstring"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            parsed = NumpyDocString(doc)
        except Exception as exc:  # noqa: BLE001 - numpydoc raises ValueError on malformed sections
            return [f"numpydoc cannot parse it: {exc}"]
    problems = [f"numpydoc: {w.message}" for w in caught]
    if not "".join(parsed["Summary"]).strip():
        problems.append("no summary")
    if inspect.isclass(obj):
        if issubclass(obj, BaseException) and "__init__" not in obj.__dict__:
            return problems  # an exception with the standard constructor: the summary says when it is raised
        if not (parsed["Parameters"] or parsed["Attributes"]):
            problems.append("no Parameters or Attributes section")
        if issubclass(obj, BaseException):
            return problems  # an exception: what raises it is documented where it is raised
        raises = any(
            _raises_in_body(obj.__dict__[m]) for m in ("__init__", "__new__", "__post_init__") if m in obj.__dict__
        )
        problems += _raises_problems(obj, parsed, required=raises) + _references_problems(parsed)
        return problems
    try:
        params = [p for p in inspect.signature(obj).parameters if p not in ("self", "cls")]
    except (TypeError, ValueError):
        params = []
    if params and not (parsed["Parameters"] or parsed["Other Parameters"]):
        problems.append(f"no Parameters section (takes {', '.join(params)})")
    if _returns_value(obj) and not (parsed["Returns"] or parsed["Yields"]):
        problems.append("no Returns section (returns a value)")
    required = bool(params) and f"{obj.__module__}.{obj.__qualname__}" not in NO_RAISES
    problems += _raises_problems(obj, parsed, required=required) + _references_problems(parsed)
    return problems


#: Public functions that take parameters yet refuse nothing (no ``Raises`` section needed), each with the reason.
NO_RAISES: dict[str, str] = {
    "stochabs_nb.core.display.format_value": "formats any value (falls back on str(value)); used inside reprs",
    "stochabs_nb.core.paper.cite_if_label": "returns any non-label text unchanged (str(text))",
    "stochabs_nb.guarantees.statements.enclosure_scope": "reads system.enclosure_scope with a default for any object",
    "stochabs_nb.viz.dashboard.render.math_html": "escapes str(text) of any value (html.escape)",
    "stochabs_nb.systems.codegen.numba_reason": "turns any exception into a one-line reason",
    "stochabs_nb._kernels.games.feedback_step": (
        "a Numba kernel of the feedback loop: no checks "
        "(its tables come from refine_feedback_tables, which checks them)"
    ),
}

NOT_FROM_PAPER = "Not from the paper:"
_CITE = re.compile(
    r"\b(Theorem|Lemma|Corollary|Proposition|Definition|Remark|Equation|Figure|Section)\s+\(?(\d+(?:\.\d+)*)\)?"
    r"\s*\(\s*`{0,2}([A-Za-z0-9_.:\- ]+?)`{0,2}\s*\)"
)


def _raises_in_body(func) -> bool:
    """Does ``func``'s own body (nested functions and classes excluded) contain a ``raise``?"""
    func = getattr(func, "__func__", func)
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(func)))
    except (OSError, TypeError, SyntaxError):
        return False

    def walk(node):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
                continue
            yield child
            yield from walk(child)

    return any(isinstance(n, ast.Raise) for n in walk(tree.body[0]))


def _exception_class(name: str):
    """The exception class a ``Raises`` entry names: a built-in one or one of the package's (None: no such class)."""
    import builtins

    short = name.strip().strip("`~").rsplit(".", 1)[-1]
    candidates = [getattr(builtins, short, None)]
    candidates += [getattr(m, short, None) for n, m in list(sys.modules.items()) if n.startswith(PACKAGE) and m]
    for c in candidates:
        if inspect.isclass(c) and issubclass(c, BaseException):
            return c
    return None


def _raises_problems(obj, parsed, *, required: bool) -> list[str]:
    entries = parsed["Raises"]
    if not entries:
        return ["no Raises section (name the exceptions bad input gets)"] if required else []
    problems = []
    for entry in entries:
        for name in re.split(r"\s*(?:,|\bor\b)\s*", entry.type or entry.name):
            if name and _exception_class(name) is None:
                problems.append(
                    f"Raises names {name!r}, which is neither a built-in exception nor one of the package's"
                )
    return problems


def _references_problems(parsed) -> list[str]:
    from stochabs_nb.core.paper import LABELS

    text = " ".join(line.strip() for line in parsed["References"]).strip()
    if not text:
        return [
            "no References section (cite the paper's result as 'Theorem 5.1 (``main_theorem``)', "
            f"or begin with {NOT_FROM_PAPER!r} and say what it rests on)"
        ]
    problems = []
    cites = _CITE.findall(text)
    for kind, num, label in cites:
        entry = LABELS.get(label)
        if entry is None:
            problems.append(f"References cites {kind} {num} ({label}): the paper has no label {label!r}")
        elif (entry.kind, entry.number) != (kind, num):
            problems.append(f"References cites {kind} {num} ({label}), but the paper prints {entry.cite}")
    if not cites and not text.startswith(NOT_FROM_PAPER):
        problems.append(
            f"References neither cites a result of the paper ('Theorem 5.1 (``main_theorem``)') nor begins with "
            f"{NOT_FROM_PAPER!r}"
        )
    return problems


def test_public_modules_import_and_declare___all__():
    """Every public module imports, declares ``__all__`` (unless it exports nothing) and defines what it lists."""
    mods, failures = public_modules()
    offenders = list(failures)
    for mod in mods:
        names = getattr(mod, "__all__", None)
        if names is None:
            exported = sorted(
                n
                for n, v in vars(mod).items()
                if not n.startswith("_") and not inspect.ismodule(v) and (inspect.isclass(v) or callable(v))
            )
            if exported:  # a package __init__ holding only submodules needs no __all__
                offenders.append(f"{mod.__name__}: no __all__ (public names: {', '.join(exported)})")
            continue
        offenders += [
            f"{mod.__name__}: __all__ names {n!r}, which the module does not define"
            for n in names
            if not hasattr(mod, n)
        ]
    assert not offenders, f"{len(offenders)} public-module problem(s):\n" + "\n".join(sorted(offenders))


def test_public_api_numpydoc_docstrings():
    """Every function and class in a public module's ``__all__`` has a numpydoc docstring (rules: module docstring)."""
    pytest.importorskip("numpydoc", reason="numpydoc is not installed (pip install '.[test]')")
    mods, _ = public_modules()
    seen: dict[int, str] = {}
    offenders = []
    for mod in mods:
        for name in getattr(mod, "__all__", ()):
            obj = getattr(mod, name, None)
            if obj is None:
                continue
            target = _target(obj)
            if not (inspect.isclass(target) or inspect.isfunction(target)):
                continue
            if not getattr(target, "__module__", "").startswith(PACKAGE) or id(target) in seen:
                continue
            where = f"{target.__module__}.{target.__qualname__}"
            seen[id(target)] = where
            offenders += [f"{where}: {p}" for p in docstring_problems(target)]
    assert seen, "no public function or class found"
    assert not offenders, (
        f"{len(offenders)} docstring problem(s) in {len({o.split(': ')[0] for o in offenders})} "
        f"public object(s) of {len(seen)}:\n" + "\n".join(sorted(offenders))
    )


def test_docstring_rule_catches_offenders():
    """The rule itself: missing Parameters/Returns/Raises/References and a wrong paper citation are all reported."""
    pytest.importorskip("numpydoc", reason="numpydoc is not installed (pip install '.[test]')")
    no_raises = "no Raises section (name the exceptions bad input gets)"
    no_refs = (
        "no References section (cite the paper's result as 'Theorem 5.1 (``main_theorem``)', "
        "or begin with 'Not from the paper:' and say what it rests on)"
    )

    def bare(x, y=1):
        """Add."""
        return x + y

    def good(x):
        """Add one.

        Parameters
        ----------
        x : float
            A number.

        Returns
        -------
        float
            ``x + 1``.

        Raises
        ------
        TypeError
            When ``x`` is not a number.
        InputError, MemoryBudgetError
            Never in fact; named to test the resolution of package exceptions.

        References
        ----------
        Theorem 5.1 (``main_theorem``) and Equation (5.1) (``T2``).
        """
        return x + 1

    def procedure() -> None:
        """Print.

        References
        ----------
        Not from the paper: a toolkit utility.
        """
        print(1)

    def nested_only(x):
        """Make a function.

        Parameters
        ----------
        x : float
            Offset.

        Raises
        ------
        ValueError
            When ``x`` is negative.

        References
        ----------
        Not from the paper: a toolkit utility.
        """

        def inner():
            return x

        inner()

    def miscited(x):
        """Cite wrongly.

        Parameters
        ----------
        x : float
            A number.

        Raises
        ------
        NoSuchError
            Never.

        References
        ----------
        Theorem 9.9 (``main_theorem``), Lemma 1.1 (``no_such_label``).
        """

    def uncited(x):
        """Cite nothing.

        Parameters
        ----------
        x : float
            A number.

        Raises
        ------
        ValueError
            Always.

        References
        ----------
        The paper, somewhere.
        """

    class Plain:
        """A thing."""

    class WithAttrs:
        """A thing.

        Attributes
        ----------
        a : int
            A number.

        References
        ----------
        Definition 3.1 (``dISS``).
        """

    class Validating:
        """A thing.

        Parameters
        ----------
        a : int
            A number.

        References
        ----------
        Not from the paper: a toolkit utility.
        """

        def __init__(self, a):
            if a < 0:
                raise ValueError("a < 0")

    def badsection(x):
        """Do it.

        Parameters
        ----------
        x : int
            A number.

        Example
        -------
        >>> badsection(1)
        """

    from stochabs_nb.core.paper import LABELS

    assert LABELS["main_theorem"].cite == "Theorem 5.1 (main_theorem)" and LABELS["T2"].printed == "Equation (5.1)"
    assert LABELS["dISS"].printed == "Definition 3.1"
    assert docstring_problems(bare) == [
        "no Parameters section (takes x, y)",
        "no Returns section (returns a value)",
        no_raises,
        no_refs,
    ]
    assert docstring_problems(good) == []
    assert docstring_problems(procedure) == []
    assert docstring_problems(nested_only) == []
    assert docstring_problems(miscited) == [
        "Raises names 'NoSuchError', which is neither a built-in exception nor one of the package's",
        "References cites Theorem 9.9 (main_theorem), but the paper prints Theorem 5.1 (main_theorem)",
        "References cites Lemma 1.1 (no_such_label): the paper has no label 'no_such_label'",
    ]
    assert docstring_problems(uncited)[-1].startswith("References neither cites a result of the paper")
    assert docstring_problems(Plain) == ["no Parameters or Attributes section", no_refs]
    assert docstring_problems(WithAttrs) == []
    assert docstring_problems(Validating) == [no_raises]

    class Refused(ValueError):
        """Raised when the input is refused."""

    class RefusedWithData(ValueError):
        """Raised when the input is refused."""

        def __init__(self, value):
            super().__init__(value)

    assert docstring_problems(Refused) == []
    assert docstring_problems(RefusedWithData) == ["no Parameters or Attributes section"]
    assert any("numpydoc" in p for p in docstring_problems(badsection))
    assert docstring_problems(lambda: None) == ["no docstring"]
