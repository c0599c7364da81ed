"""Code generation from the user's drift: allocation-free, row-wise and lane-wise Numba variants of ``f(x, u)``.

The kernels of the abstraction and of the simulation call the drift as a first-class Numba function.  Written as a
plain ``def f(x, u): ... return np.array([e_0, ..., e_{n-1}])``, the drift's source is rewritten through its AST into

* :func:`drift_into`: ``f_into(x, u, out)`` (``out[i] = e_i``; no heap allocation per evaluation), checked bit for bit
  against ``system.drift_numba()``; otherwise a jitted wrapper that copies the result;
* :func:`drift_rows`: ``f_rows(X, U, OUT, k)`` (``OUT[r] = f(X[r], U[r])`` for ``r < k``), for the simulation kernel's
  blocks of paths, checked bit for bit;
* :func:`drift_lanes`: ``f_lanes(X, U, OUT, L)`` (structure of arrays, ``np.sin`` / ``np.cos`` replaced by the
  branch-free, vectorisable ``vsin`` / ``vcos`` of :mod:`stochabs_nb._kernels.abstraction`), for the lock-step
  Dormand--Prince kernel, checked to ``1e-10 (1 + |f|)``.

Their Numba types are ``DRIFT_TYPE`` / ``LANES_TYPE`` of :mod:`stochabs_nb._kernels.abstraction`.  This module belongs
to the ``systems`` layer: it imports nothing from the abstraction or the analysis.
"""

from __future__ import annotations

import ast
import inspect
import math
import os
import re
import textwrap

import numpy as np
from numba import njit, types

from stochabs_nb._kernels import abstraction as _kern
from stochabs_nb._kernels import filecache as _filecache
from stochabs_nb.core.coerce import real_array
from stochabs_nb.sets.boxes import FiniteSet
from stochabs_nb.systems.system import _capped_vertices

__all__ = ["drift_into", "drift_rows", "drift_lanes", "check_drift", "numba_reason"]

_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_GENERIC = (
    "Failed in nopython mode pipeline",
    "Failed in object mode pipeline",
    "During:",
    "raised from ",
    "There are ",
    "Overload in function",
    "With argument(s)",
    "Rejected as the implementation raised a specific error",
    "Of which",
    "- Of which",
    "<source elided>",
    "^",
    ">>>",
)


def numba_reason(exc: BaseException, limit: int = 700) -> str:
    """What a Numba compilation error says about *why*, in a few lines: the reason, the specific errors of the
    rejected implementations, and the user's source line (ANSI colours and Numba's generic lines dropped).

    Parameters
    ----------
    exc : BaseException
        The exception raised by ``numba.njit(f)(...)``.
    limit : int
        Longest result (characters).

    Returns
    -------
    str
        E.g. ``"Unknown attribute 'erf' of type Module(scipy.special); at line 5 of model.py:
        `return np.array([sp.erf(x[0]), x[1]])`"``.

    References
    ----------
    Not from the paper: a summary of Numba's compilation error messages (https://numba.readthedocs.io).
    """
    text = _ANSI.sub("", str(exc))
    if not text.strip():
        return repr(exc)
    lines = [ln.rstrip() for ln in text.splitlines()]
    reasons, where, src = [], None, None
    i = 0
    while i < len(lines):
        ln = lines[i].strip()
        m = re.match(r'File "(.+)", line (\d+):', ln)
        if m:
            if where is None:
                where = f"line {m.group(2)} of {os.path.basename(m.group(1))}"
                code = []
                j = i + 1
                while j < len(lines) and lines[j].strip() and not lines[j].strip().startswith("^"):
                    if not lines[j].strip().startswith("<source elided>"):
                        code.append(lines[j].strip())
                    j += 1
                src = code[-1] if code else None
            i += 1
            continue
        if ln.startswith("TypingError:") or ln.startswith("NumbaError:"):
            ln = ln.split(":", 1)[1].strip()
            if ln and ln not in reasons:
                reasons.append(ln)
        elif ln and not ln.startswith(_GENERIC) and where is None and ln not in reasons and not ln.startswith("def "):
            reasons.append(ln)
        i += 1
    reasons = [re.sub(r"<module '([\w.]+)' from '[^']*'>", r"\1", r).rstrip(":") for r in reasons]
    reasons = [re.sub(r" at 0x[0-9a-f]+", "", r) for r in reasons]
    out = "; ".join(reasons) if reasons else lines[0].strip()
    if where:
        out += f"; at {where}" + (f": `{src}`" if src else "")
    return out if len(out) <= limit else out[: limit - 3] + "..."


def _alloc_free_variant(f, n, rows=False, lanes=False):
    """An allocation-free ``f_into(x, u, out)`` generated from the source of ``f``, or ``None``.

    With ``rows=True``: ``f_rows(X, U, OUT, k)`` instead, which writes ``f(X[r], U[r])`` into
    ``OUT[r]`` for ``r < k`` (2-D C-contiguous arrays), with every ``x[i]`` / ``u[i]`` of the body
    read as ``X[r, i]`` / ``U[r, i]``: one call evaluates the drift for a block of states (the
    simulation kernel's paths), no views and no copies.  Only when ``x`` and ``u`` appear in the
    body solely as read-only scalar subscripts ``x[...]``, ``u[...]`` (else ``None``).

    Applies when ``f`` is a plain ``def f(x, u): ...`` whose only ``return`` is its last
    statement, ``return np.array([e_0, ..., e_{n-1}])``: that statement becomes
    ``out[i] = e_i``.  Avoids one heap allocation per drift evaluation (about 15 ns, half of
    the cost of an evaluation of the pendulum's drift).  The caller checks the result
    bit for bit against ``system.drift_numba()``.
    """
    try:
        src = textwrap.dedent(inspect.getsource(f))
        tree = ast.parse(src)
    except (OSError, TypeError, SyntaxError, IndentationError):
        return None
    if len(tree.body) != 1 or not isinstance(tree.body[0], ast.FunctionDef):
        return None
    fn = tree.body[0]
    a = fn.args
    if len(a.args) != 2 or a.vararg or a.kwarg or a.kwonlyargs or a.defaults or getattr(a, "posonlyargs", []):
        return None
    last = fn.body[-1]
    for node in ast.walk(ast.Module(body=fn.body[:-1], type_ignores=[])):
        if isinstance(
            node,
            (
                ast.Return,
                ast.FunctionDef,
                ast.AsyncFunctionDef,
                ast.Lambda,
                ast.Yield,
                ast.YieldFrom,
                ast.ClassDef,
                ast.Global,
                ast.Nonlocal,
            ),
        ):
            return None
    if not (isinstance(last, ast.Return) and isinstance(last.value, ast.Call)):
        return None
    call = last.value
    g = dict(f.__globals__)
    if f.__closure__:
        for name, cell in zip(f.__code__.co_freevars, f.__closure__):
            try:
                g[name] = cell.cell_contents
            except ValueError:
                return None
    func = call.func
    ok = False
    if isinstance(func, ast.Attribute) and func.attr == "array" and isinstance(func.value, ast.Name):
        ok = g.get(func.value.id) is np
    elif isinstance(func, ast.Name):
        ok = g.get(func.id) is np.array
    if not ok or len(call.args) != 1 or call.keywords or not isinstance(call.args[0], (ast.List, ast.Tuple)):
        return None
    elts = call.args[0].elts
    if len(elts) != n or any(isinstance(e, ast.Starred) for e in elts):
        return None
    used = {node.id for node in ast.walk(fn) if isinstance(node, ast.Name)} | {x.arg for x in a.args}
    out = "_stochabs_out"
    while out in used:
        out += "_"
    if rows or lanes:
        return _rows_variant(tree, fn, elts, g, used, out, f, lanes=lanes)
    body = list(fn.body[:-1])
    for i, e in enumerate(elts):
        tgt = ast.Subscript(value=ast.Name(id=out, ctx=ast.Load()), slice=ast.Constant(value=i), ctx=ast.Store())
        body.append(ast.Assign(targets=[tgt], value=e, lineno=last.lineno))
    body.append(ast.Return(value=None))
    fn.body = body
    fn.args.args.append(ast.arg(arg=out))
    fn.decorator_list = []
    fn.name = "_stochabs_f_into"
    ast.fix_missing_locations(tree)
    try:
        code = compile(
            tree, filename=f"<stochabs_nb: allocation-free drift of {getattr(f, '__qualname__', f)}>", mode="exec"
        )
        exec(code, g)  # noqa: S102 - the user's own function, re-shaped
    except Exception:  # noqa: BLE001
        return None
    return _with_source(g["_stochabs_f_into"], tree, g)


def _rows_variant(tree, fn, elts, g, used, out, f, lanes=False):
    """The ``rows=True`` case of :func:`_alloc_free_variant` (``tree``/``fn`` already checked).

    ``lanes=True``: the structure-of-arrays variant ``f_lanes(X, U, OUT, L)`` with ``x[i]`` read
    as ``X[i, l]`` and ``OUT[i, l] = e_i``, and every call ``np.sin`` / ``np.cos`` /
    ``math.sin`` / ``math.cos`` replaced by the branch-free :func:`~stochabs_nb._kernels.abstraction.vsin`
    / ``vcos`` so that LLVM vectorises the loop over the lanes (not bit for bit: the caller
    checks it to 1e-13).
    """
    xname, uname = fn.args.args[0].arg, fn.args.args[1].arg

    def fresh(base):
        while base in used:
            base += "_"
        used.add(base)
        return base

    row, XN, UN, kn = fresh("_stochabs_r"), fresh("_stochabs_X"), fresh("_stochabs_U"), fresh("_stochabs_k")
    bad = []
    trig = {}
    if lanes:
        for name, impl in (("sin", _kern.vsin), ("cos", _kern.vcos)):
            trig[(np, name)] = trig[(math, name)] = (fresh("_stochabs_v" + name), impl)

    def _idx(a, b):
        return [b, a] if lanes else [a, b]

    class _Rows(ast.NodeTransformer):
        def visit_Subscript(self, node):
            self.generic_visit(node)
            if isinstance(node.value, ast.Name) and node.value.id in (xname, uname):
                if not isinstance(node.ctx, ast.Load) or isinstance(node.slice, (ast.Slice, ast.Tuple)):
                    bad.append(node)
                    return node
                arr = XN if node.value.id == xname else UN
                return ast.Subscript(
                    value=ast.Name(id=arr, ctx=ast.Load()),
                    slice=ast.Tuple(elts=_idx(ast.Name(id=row, ctx=ast.Load()), node.slice), ctx=ast.Load()),
                    ctx=ast.Load(),
                )
            return node

        def visit_Call(self, node):
            self.generic_visit(node)
            fu = node.func
            if (
                trig
                and isinstance(fu, ast.Attribute)
                and isinstance(fu.value, ast.Name)
                and len(node.args) == 1
                and not node.keywords
            ):
                mod_ = g.get(fu.value.id)
                for (mo, nm), (alias, impl) in trig.items():
                    if mod_ is mo and fu.attr == nm:
                        g[alias] = impl
                        node.func = ast.Name(id=alias, ctx=ast.Load())
                        break
            return node

    body = list(fn.body[:-1])
    for i, e in enumerate(elts):
        tgt = ast.Subscript(
            value=ast.Name(id=out, ctx=ast.Load()),
            slice=ast.Tuple(elts=_idx(ast.Name(id=row, ctx=ast.Load()), ast.Constant(value=i)), ctx=ast.Load()),
            ctx=ast.Store(),
        )
        body.append(ast.Assign(targets=[tgt], value=e, lineno=fn.body[-1].lineno))
    mod = ast.Module(body=body, type_ignores=[])
    mod = _Rows().visit(mod)
    # x and u may only appear inside the rewritten subscripts
    if bad or any(isinstance(node, ast.Name) and node.id in (xname, uname) for node in ast.walk(mod)):
        return None
    loop = ast.For(
        target=ast.Name(id=row, ctx=ast.Store()),
        iter=ast.Call(func=ast.Name(id="range", ctx=ast.Load()), args=[ast.Name(id=kn, ctx=ast.Load())], keywords=[]),
        body=mod.body,
        orelse=[],
        lineno=fn.lineno,
    )
    fn.body = [loop, ast.Return(value=None)]
    fn.args.args = [ast.arg(arg=XN), ast.arg(arg=UN), ast.arg(arg=out), ast.arg(arg=kn)]
    fn.decorator_list = []
    fn.name = "_stochabs_f_lanes" if lanes else "_stochabs_f_rows"
    ast.fix_missing_locations(tree)
    if "range" in g and g["range"] is not range:
        return None
    try:
        code = compile(tree, filename=f"<stochabs_nb: row-wise drift of {getattr(f, '__qualname__', f)}>", mode="exec")
        exec(code, g)  # noqa: S102 - the user's own function, re-shaped
    except Exception:  # noqa: BLE001
        return None
    return _with_source(g[fn.name], tree, g)


def _with_source(fn, tree, g):
    """``fn`` with the generated module and globals it came from (for :func:`_jit`'s on-disk cache)."""
    fn._stochabs_generated = (tree, g)
    return fn


def _jit(fn, signature, **options):
    """``njit(signature, **options)(fn)``: from the on-disk cache where ``fn`` was generated and can be cached.

    A generated drift has no source file, so Numba would compile it again in every process;
    :func:`stochabs_nb._kernels.filecache.cached_njit` writes its source to a file keyed by a hash of the source
    and the globals it reads, and compiles that with ``cache=True``.  Same code, same machine code.
    """
    gen = getattr(fn, "_stochabs_generated", None)
    if gen is not None:
        d = _filecache.cached_njit(gen[0], fn.__name__, gen[1], signature, **options)
        if d is not None:
            return d
    return njit(signature, cache=False, **options)(fn)


def drift_rows(system):
    """The drift as a jitted ``f_rows(X, U, OUT, k)`` (``OUT[r] = f(X[r], U[r])``, ``r < k``), or ``None``.

    Generated from the source of ``system.f_user`` like the allocation-free ``f_into`` of
    :func:`drift_into` (``x[i]`` read as ``X[r, i]``), compiled with the signature
    ``void(float64[:, ::1], float64[:, ::1], float64[:, ::1], int64)`` (the simulation kernel's
    function type, so that the kernel is cached on disk) and checked bit for bit against
    ``system.drift_numba()`` at sample points.  ``None`` when the drift does not have that form.

    Parameters
    ----------
    system : NonlinearSystem
        The system (``f_user``, ``drift_numba()``, ``D``, ``U``); the result is cached on ``system._cache``.

    Returns
    -------
    numba dispatcher or None
        The row-wise drift, or ``None``.

    Raises
    ------
    ValueError
        When ``system`` is not a NonlinearSystem (no ``f_user``, ``drift_numba`` or ``D``).

    References
    ----------
    Not from the paper: Numba code generation (https://numba.readthedocs.io) of the drift f of Equation (2.1)
    (``eq0``), a row-wise variant for the simulation kernels.
    """
    _need_system(system)
    cache = getattr(system, "_cache", None)
    if cache is not None and "f_rows" in cache:
        return cache["f_rows"]
    res = None
    n = system.n
    g = _alloc_free_variant(system.f_user, n, rows=True)
    if g is not None:
        try:
            a2 = types.float64[:, ::1]
            cand = _jit(g, types.void(a2, a2, a2, types.int64))
            jf = system.drift_numba()
            X, U = _sample_points(system, np.asarray(_inputs_for_check(system)), 8)
            X = np.ascontiguousarray(X, dtype=np.float64)
            U = np.ascontiguousarray(U.reshape(X.shape[0], -1), dtype=np.float64)
            out = np.empty((X.shape[0], n))
            cand(X, U, out, X.shape[0])
            ref = np.array([np.asarray(jf(x, u)) for x, u in zip(X, U)], dtype=np.float64).reshape(out.shape)
            if np.array_equal(out, ref, equal_nan=True):
                res = cand
        except Exception:  # noqa: BLE001 - the kernel falls back to f_into
            res = None
    if cache is not None:
        cache["f_rows"] = res
    return res


def drift_lanes(system):
    """The drift as a jitted ``f_lanes(X, U, OUT, L)`` (``OUT[:, l] = f(X[:, l], U[:, l])``), or ``None``.

    Structure-of-arrays variant of :func:`drift_rows` for the lock-step fixed-step kernel:
    generated from the source of ``system.f_user`` with ``x[i]`` read as ``X[i, l]`` and
    ``np.sin`` / ``np.cos`` (and ``math.*``) replaced by the branch-free, vectorisable
    ``vsin`` / ``vcos`` of :mod:`stochabs_nb._kernels.abstraction` (absolute error <= 1e-14).
    Compiled with :func:`~stochabs_nb._kernels.abstraction.lanes_signature` and checked
    against ``system.drift_numba()`` at sample points to ``1e-10 (1 + |f|)`` (not bit for bit
    because of the sine).  ``None`` when the drift does not have that form or the check fails.

    Parameters
    ----------
    system : NonlinearSystem
        The system; the result is cached on ``system._cache``.

    Returns
    -------
    numba dispatcher or None
        The lane-wise drift, or ``None``.

    Raises
    ------
    ValueError
        When ``system`` is not a NonlinearSystem (no ``f_user``, ``drift_numba`` or ``D``).

    References
    ----------
    Not from the paper: Numba code generation (https://numba.readthedocs.io) of the drift f of Equation (2.1)
    (``eq0``), a lane-wise (structure of arrays) variant for the lock-step Dormand--Prince kernel.
    """
    _need_system(system)
    cache = getattr(system, "_cache", None)
    if cache is not None and "f_lanes" in cache:
        return cache["f_lanes"]
    res = None
    n = system.n
    g = _alloc_free_variant(system.f_user, n, lanes=True)
    if g is not None:
        try:
            cand = _jit(g, _kern.lanes_signature(), fastmath={"contract"})
            jf = system.drift_numba()
            X, U = _sample_points(system, np.asarray(_inputs_for_check(system)), 8)
            U = U.reshape(X.shape[0], -1)
            XT = np.ascontiguousarray(X.T, dtype=np.float64)
            UT = np.ascontiguousarray(U.T if U.shape[1] else np.zeros((1, X.shape[0])), dtype=np.float64)
            out = np.empty((n, X.shape[0]))
            cand(XT, UT, out, X.shape[0])
            ref = np.array([np.asarray(jf(x, u)) for x, u in zip(X, U)], dtype=np.float64).reshape(X.shape[0], n).T
            if np.all(np.isfinite(ref)) and np.all(np.abs(out - ref) <= 1e-10 * (1.0 + np.abs(ref))):
                res = cand
        except Exception:  # noqa: BLE001 - the adaptive kernel is used instead
            res = None
    if cache is not None:
        cache["f_lanes"] = res
    return res


def drift_into(system):
    """``(f_into, kind)``: the drift as a jitted ``f_into(x, u, out)`` for the kernels.

    ``kind`` is ``"allocation-free"`` (generated from the source of ``system.f_user`` and
    checked bit for bit against ``system.drift_numba()`` at sample points) or ``"wrapped"``
    (a jitted wrapper that calls ``system.drift_numba()`` and copies its result; a result of
    the wrong length is turned into NaN so the kernel reports it).

    Parameters
    ----------
    system : NonlinearSystem
        The system; the result is cached on ``system._cache``.

    Returns
    -------
    (numba dispatcher, str)
        ``f_into`` and its kind.

    Raises
    ------
    ValueError
        If Numba cannot compile the drift (message from ``drift_numba``).

    References
    ----------
    Not from the paper: Numba code generation (numba.njit with an explicit signature, Numba's first-class function
    types; https://numba.readthedocs.io) of the drift f of Equation (2.1) (``eq0``), an allocation-free variant.
    """
    _need_system(system)
    cache = getattr(system, "_cache", None)
    if cache is not None and "f_into" in cache:
        return cache["f_into"]
    jf = system.drift_numba()
    n = system.n
    res = None
    g = _alloc_free_variant(system.f_user, n)
    if g is not None:
        try:
            cand = _jit(g, _kern.drift_signature())
            X, U = _sample_points(system, np.asarray(_inputs_for_check(system)), 8)
            out = np.empty(n)
            same = True
            for x, u in zip(X, U):
                cand(x, u, out)
                if not np.array_equal(out, np.asarray(jf(x, u)), equal_nan=True):
                    same = False
                    break
            if same:
                res = (cand, "allocation-free")
        except Exception:  # noqa: BLE001 - fall back to the wrapper
            res = None
    if res is None:

        def _wrapped(x, u, out):
            r = jf(x, u)
            if r.shape[0] != out.shape[0]:
                for i in range(out.shape[0]):
                    out[i] = np.nan
            else:
                for i in range(out.shape[0]):
                    out[i] = r[i]

        res = (njit(_kern.drift_signature(), cache=False)(_wrapped), "wrapped")
    if cache is not None:
        cache["f_into"] = res
    return res


def _need_system(system) -> None:
    if not (hasattr(system, "f_user") and hasattr(system, "drift_numba") and hasattr(system, "D")):
        raise ValueError(
            f"system must be a NonlinearSystem (a drift f_user compiled by drift_numba), got {type(system).__name__}."
        )


def _inputs_for_check(system):
    if isinstance(system.U, FiniteSet):
        return system.U.points
    if system.m == 0:
        return np.zeros((1, 0))
    return _capped_vertices(system.U)


def _sample_points(system, inputs, k_random=16, seed=12345):
    """Pairs ``(x, u)``: vertices and centre of each box of D and random points, cycling the inputs."""
    D = system.D
    rng = np.random.default_rng(seed)
    X = [_capped_vertices(b) for b in D.boxes] + [np.array([b.center for b in D.boxes]), D.sample(k_random, rng)]
    X = np.ascontiguousarray(np.concatenate(X), dtype=np.float64)
    inputs = np.ascontiguousarray(np.atleast_2d(inputs), dtype=np.float64)
    if inputs.shape[0] > 64:
        inputs = inputs[rng.choice(inputs.shape[0], 64, replace=False)]
    XX = np.repeat(X, inputs.shape[0], axis=0)
    UU = np.tile(inputs, (X.shape[0], 1))
    return np.ascontiguousarray(XX), np.ascontiguousarray(UU)


def check_drift(system, inputs):
    """Evaluate ``f`` (Python and Numba) at a few points of ``D x U_q``; clear errors for bad drifts.

    Parameters
    ----------
    system : NonlinearSystem
        The system (``f_user``, ``drift_numba()``, ``D``).
    inputs : (k, m) array
        ``U_q`` (at most 64 of them are cycled through the sample points).

    Returns
    -------
    None

    Raises
    ------
    ValueError
        The drift raises, returns the wrong shape or non-finite values, or its Numba compilation disagrees with
        the Python function.

    References
    ----------
    Not from the paper: Numba code generation (numba.njit; https://numba.readthedocs.io) of the drift f of Equation
    (2.1) (``eq0``).
    """
    _need_system(system)
    inputs = real_array("inputs", inputs, allow_empty=True, hint="inputs is U_q, a (k, m) array.")
    if inputs.ndim > 2 or inputs.ndim == 2 and inputs.shape[1] != system.m or inputs.ndim < 2 and system.m != 1:
        raise ValueError(f"inputs must be a (k, {system.m}) array of inputs (U_q), got shape {inputs.shape}.")
    if inputs.ndim < 2:
        inputs = inputs.reshape(-1, 1)
    jf = system.drift_numba()
    X, U = _sample_points(system, inputs)
    n = system.n
    for x, u in zip(X, U):
        where = f"x={np.round(x, 6).tolist()}, u={np.round(u, 6).tolist()}"
        try:
            raw = np.asarray(system.f_user(x.copy(), u.copy()))
            if np.iscomplexobj(raw):
                raise TypeError("it returned complex values (the drift must be real)")
            yp = np.asarray(raw, dtype=float)
        except Exception as exc:  # noqa: BLE001
            raise ValueError(f"The drift f(x, u) failed at {where}: {type(exc).__name__}: {exc}") from exc
        if yp.shape != (n,):
            raise ValueError(
                f"The drift f(x, u) returned an array of shape {yp.shape} at {where}; "
                f"it must return shape ({n},) everywhere on D x U."
            )
        if not np.all(np.isfinite(yp)):
            raise ValueError(
                f"The drift f(x, u) returned non-finite values {yp.tolist()} at {where}; "
                "f must be finite on D x U (check divisions, logs and square roots)."
            )
        try:
            yj = np.asarray(jf(x, u))
        except Exception as exc:  # noqa: BLE001
            raise ValueError(
                f"The Numba-compiled drift f(x, u) failed at {where}: {type(exc).__name__}: {exc} (the Python drift "
                f"returned {yp.tolist()} there; Numba raises on a division by zero where NumPy returns inf)."
            ) from exc
        if yj.shape != (n,) or not np.allclose(yj, yp, rtol=1e-9, atol=1e-12):
            raise ValueError(
                f"The Numba-compiled drift returned {yj.tolist()} but the Python drift {yp.tolist()} "
                f"at {where}: make f use float arithmetic only (no integer division, no global "
                "state) so that both agree."
            )


_check_drift = check_drift
