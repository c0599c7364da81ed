"""The drift's source read into an expression tree, and the evaluation of a tree (the reader behind
:mod:`stochabs_nb.systems.expression`, which re-exports every name).

:class:`_Reader` walks the ``ast`` of a plain Python drift ``f(x, u)`` (or a diffusion ``sigma(x)``) and builds one
tree per component from nested tuples: ``("c", value, lo, hi)`` constants (an inexact decimal literal enclosed by
its two neighbouring doubles), ``("x", i)`` / ``("u", j)`` variables, ``+ - * /``, ``neg``, integer and real
powers, the elementary functions (``("fn", name, arg)``) and ``min`` / ``max``.  The supported constructs are listed
in :mod:`stochabs_nb.systems.expression`; anything else raises :class:`UnsupportedDrift` naming it.
:func:`_evaluate_node` evaluates a tree over floats, :class:`~stochabs_nb.sets.intervals.Interval`,
:class:`~stochabs_nb.sets.intervals.Taylor` or mpmath numbers through
:func:`stochabs_nb.sets.intervals.apply`.
"""

from __future__ import annotations

import ast
import builtins
import inspect
import math
import textwrap
from fractions import Fraction

import numpy as np

from stochabs_nb.sets import intervals as iv
from stochabs_nb.sets.intervals import Interval, Taylor

__all__ = ["UnsupportedDrift"]


class UnsupportedDrift(ValueError):
    """The drift uses a construct the expression reader does not support (the message names it).

    Parameters
    ----------
    message : str
        The unsupported construct and how to write the drift instead.
    """


# ------------------------------------------------------------------------------------------------
# known functions (matched by identity of the Python object the name resolves to)
# ------------------------------------------------------------------------------------------------
def _known_functions():
    table = {}
    for name, objs in {
        "sin": [np.sin, math.sin],
        "cos": [np.cos, math.cos],
        "tan": [np.tan, math.tan],
        "tanh": [np.tanh, math.tanh],
        "exp": [np.exp, math.exp],
        "log": [np.log, math.log],
        "sqrt": [np.sqrt, math.sqrt],
        "arctan": [np.arctan, math.atan],
        "abs": [np.abs, np.absolute, np.fabs, math.fabs, builtins.abs],
        "square": [np.square],
        "power": [np.power, math.pow],
        "min": [builtins.min],
        "max": [builtins.max],
        "minimum": [np.minimum, np.fmin],
        "maximum": [np.maximum, np.fmax],
        "dot": [np.dot],
        "sum": [np.sum, builtins.sum],
    }.items():
        for o in objs:
            table[id(o)] = (name, o)
    return table


_FUNCS = _known_functions()
_MAX_PARAM_SIZE = 100_000  # entries of a parameter array read into the expression
_UNARY = {"sin", "cos", "tan", "tanh", "exp", "log", "sqrt", "arctan", "abs"}
_NONSMOOTH = {"abs", "min", "max"}


def _const_node(c: float):
    try:
        c = float(c)
    except OverflowError:
        bits = c.bit_length() if isinstance(c, int) else "many"
        raise UnsupportedDrift(f"an integer constant beyond the float range ({bits} bits) in the drift.") from None
    if not math.isfinite(c):
        raise UnsupportedDrift(f"non-finite constant {c!r} in the drift.")
    lo = hi = c
    if not c.is_integer():
        try:
            exact = Fraction(repr(c)) == Fraction(c)
        except (ValueError, OverflowError):  # pragma: no cover
            exact = False
        if not exact:  # the decimal the user wrote lies strictly between the neighbouring doubles
            lo, hi = float(np.nextafter(c, -np.inf)), float(np.nextafter(c, np.inf))
    return ("c", c, lo, hi)


class _Vec(list):
    """A vector of expression trees while reading (x, u, array parameters, np.array([...]))."""


class _Mat(list):
    """A matrix (rows of _Vec) of constants while reading (for ``A @ x``)."""


def _is_zero_const(t) -> bool:
    return isinstance(t, tuple) and t[0] == "c" and t[2] == 0.0 and t[3] == 0.0


class _Reader:
    def __init__(self, f, n, m):
        self.f, self.n, self.m = f, n, m
        env = dict(getattr(f, "__globals__", {}))
        code = getattr(f, "__code__", None)
        if getattr(f, "__closure__", None) and code is not None:
            for name, cell in zip(code.co_freevars, f.__closure__):
                try:
                    env[name] = cell.cell_contents
                except ValueError as exc:
                    raise UnsupportedDrift(f"closure variable {name!r} is not bound yet.") from exc
        self.env = env
        self.locals = {}
        self.nonsmooth = False

    def fail(self, node, what):
        try:
            src = ast.unparse(node)
        except Exception:  # noqa: BLE001  # pragma: no cover
            src = type(node).__name__
        line = getattr(node, "lineno", None)
        where = f" (line {line} of the drift's source)" if line else ""
        raise UnsupportedDrift(
            f"The drift uses {what}: `{src}`{where}. Supported: + - * /, ** with a constant exponent, "
            "np./math. sin cos tan tanh exp log sqrt arctan abs, min/max, x[i]/u[j] with constant indices, numeric "
            "constants and parameters (arrays too), A @ x, simple assignments and one final return of a vector. "
            "Without an expression the enclosures are estimates; give jacobian_bounds for a trusted one."
        )

    # -- resolution of names and attributes to Python objects --------------------------------------
    def resolve(self, node):
        if isinstance(node, ast.Name):
            if node.id in self.env:
                return self.env[node.id]
            if hasattr(builtins, node.id):
                return getattr(builtins, node.id)
            self.fail(node, f"an unknown name {node.id!r}")
        if isinstance(node, ast.Attribute):
            base = self.resolve(node.value)
            if not hasattr(base, node.attr):
                self.fail(node, f"an unknown attribute {node.attr!r}")
            return getattr(base, node.attr)
        self.fail(node, "a callee or value that is not a plain (dotted) name")

    # -- expressions -------------------------------------------------------------------------------
    def const_index(self, node):
        try:
            v = self.float_value(self.expr(node))
        except UnsupportedDrift:
            self.fail(node, "an index that is not a constant integer")
        if not float(v).is_integer():
            self.fail(node, "a non-integer index")
        return int(v)

    def float_value(self, tree):
        try:
            return float(_evaluate_node(tree, (), (), "float", {}))
        except Exception as exc:  # noqa: BLE001 - depends on x or u: not a constant
            raise UnsupportedDrift("not a constant") from exc

    # -- vectors: lists of trees (x, u, numeric array parameters, np.array([...]), A @ v) ------------------
    def scalar(self, node, v):
        if isinstance(v, (_Vec, _Mat)):
            self.fail(node, "a vector where a number is needed")
        return v

    def elementwise(self, node, fn, *vals):
        if any(isinstance(v, _Mat) for v in vals):
            self.fail(node, "a matrix outside `A @ v` / np.dot(A, v)")
        lens = {len(v) for v in vals if isinstance(v, _Vec)}
        if not lens:
            return fn(*vals)
        if len(lens) > 1:
            self.fail(node, f"vectors of different lengths {sorted(lens)}")
        k = lens.pop()
        return _Vec(fn(*[v[i] if isinstance(v, _Vec) else v for v in vals]) for i in range(k))

    def matmul(self, node, a, b):
        def dot(r, c):
            acc = None
            for p, q in zip(r, c):
                if _is_zero_const(p) or _is_zero_const(q):
                    continue
                t = ("*", p, q)
                acc = t if acc is None else ("+", acc, t)
            return acc if acc is not None else _const_node(0.0)

        if isinstance(a, _Mat) and isinstance(b, _Vec):
            if any(len(r) != len(b) for r in a):
                self.fail(node, "a matrix-vector product of mismatched sizes")
            return _Vec(dot(r, b) for r in a)
        if isinstance(a, _Vec) and isinstance(b, _Vec):
            if len(a) != len(b):
                self.fail(node, "a dot product of vectors of different lengths")
            return dot(a, b)
        if isinstance(a, _Vec) and isinstance(b, _Mat):
            if len(b) != len(a):
                self.fail(node, "a vector-matrix product of mismatched sizes")
            return _Vec(dot(a, [row[j] for row in b]) for j in range(len(b[0])))
        self.fail(node, "a matrix product other than matrix @ vector, vector @ vector or vector @ matrix")

    def sequence(self, node, elts):
        if any(isinstance(e, ast.Starred) for e in elts):
            self.fail(node, "a starred element")
        vals = [self.expr(e) for e in elts]
        if all(isinstance(v, _Vec) for v in vals) and vals:
            return _Mat(vals)
        for e, v in zip(elts, vals):
            if isinstance(v, (_Vec, _Mat)):
                self.fail(e, "a ragged nested list")
        return _Vec(vals)

    def expr(self, node):  # noqa: C901 - one branch per construct
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                self.fail(node, "a constant that is not a real number")
            return _const_node(node.value)
        if isinstance(node, ast.Name):
            if node.id in self.locals:
                return self.locals[node.id]
            return self.value(node, self.resolve(node))
        if isinstance(node, ast.Attribute):
            return self.value(node, self.resolve(node))
        if isinstance(node, (ast.List, ast.Tuple)):
            return self.sequence(node, node.elts)
        if isinstance(node, ast.Subscript):
            idx = node.slice
            if isinstance(idx, ast.Slice):
                self.fail(node, "a slice")
            base = self.expr(node.value)
            idxs = idx.elts if isinstance(idx, ast.Tuple) else [idx]
            for ix in idxs:
                if not isinstance(base, (_Vec, _Mat)):
                    self.fail(node, "a subscript of a number")
                i = self.const_index(ix)
                if not -len(base) <= i < len(base):
                    self.fail(node, f"an index out of range (length {len(base)})")
                base = base[i % len(base)]
            return base
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.USub):
                return self.elementwise(node, lambda a: ("neg", a), self.expr(node.operand))
            if isinstance(node.op, ast.UAdd):
                return self.expr(node.operand)
            self.fail(node, "a unary operator other than + and -")
        if isinstance(node, ast.BinOp):
            ops = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
            if type(node.op) in ops:
                op = ops[type(node.op)]
                return self.elementwise(node, lambda a, b: (op, a, b), self.expr(node.left), self.expr(node.right))
            if isinstance(node.op, ast.Pow):
                return self.power(node, self.expr(node.left), node.right)
            if isinstance(node.op, ast.MatMult):
                return self.matmul(node, self.expr(node.left), self.expr(node.right))
            self.fail(node, f"the operator {type(node.op).__name__}")
        if isinstance(node, ast.Call):
            return self.call(node)
        self.fail(node, f"a {type(node).__name__} expression")

    def value(self, node, obj):
        if isinstance(obj, (bool, np.bool_)):
            self.fail(node, "a boolean parameter")
        if isinstance(obj, (int, float, np.integer, np.floating)):
            return _const_node(obj)
        if isinstance(obj, (np.ndarray, list, tuple)):
            try:
                raw = np.asarray(obj)
            except (TypeError, ValueError):
                self.fail(node, f"a name bound to a non-numeric {type(obj).__name__}")
            if np.iscomplexobj(raw):
                self.fail(node, "a complex parameter array (complex values are never cut to their real part)")
            if raw.size > _MAX_PARAM_SIZE:
                self.fail(node, f"a parameter array of {raw.size} entries (at most {_MAX_PARAM_SIZE} are read)")
            try:
                arr = raw.astype(float)
            except (TypeError, ValueError, OverflowError):
                self.fail(node, f"a name bound to a non-numeric {type(obj).__name__}")
            if arr.ndim == 0:
                return _const_node(float(arr))
            if arr.ndim == 1:
                return _Vec(_const_node(v) for v in arr)
            if arr.ndim == 2:
                return _Mat(_Vec(_const_node(v) for v in row) for row in arr)
            self.fail(node, "a parameter array of more than 2 dimensions")
        self.fail(node, f"a name bound to a {type(obj).__name__}, not a number")

    def power(self, node, base, exp_node):
        try:
            e = self.float_value(self.scalar(exp_node, self.expr(exp_node)))
        except UnsupportedDrift:
            self.fail(node, "a power whose exponent is not a constant")
        if float(e).is_integer():
            if abs(e) > 1 << 20:
                self.fail(node, "an integer power beyond 2^20")
            return self.elementwise(node, lambda a: ("powi", a, int(e)), base)
        return self.elementwise(node, lambda a: ("powr", a, float(e)), base)

    def call(self, node):
        if any(isinstance(a, ast.Starred) for a in node.args):
            self.fail(node, "a call with *args")
        fobj = self.resolve(node.func)
        args = node.args
        if fobj in (np.array, np.asarray, np.asanyarray, list, tuple):
            for kw in node.keywords:
                if kw.arg != "dtype" or self.resolve(kw.value) not in (float, np.float64, np.double):
                    self.fail(node, "an np.array keyword other than dtype=float")
            if len(args) != 1:
                self.fail(node, "np.array with other than one argument")
            v = self.expr(args[0])
            if not isinstance(v, (_Vec, _Mat)):
                self.fail(node, "np.array of a number")
            return v
        if node.keywords:
            self.fail(node, "a call with keyword arguments")
        hit = _FUNCS.get(id(fobj))
        if hit is None:
            self.fail(node, f"a call of {getattr(fobj, '__name__', fobj)!r} (not a supported function)")
        name = hit[0]
        if name in _UNARY or name in ("square", "sum"):
            if len(args) != 1:
                self.fail(node, f"{name} with {len(args)} arguments")
            a = self.expr(args[0])
            if name == "square":
                return self.elementwise(node, lambda t: ("powi", t, 2), a)
            if name == "sum":
                if not isinstance(a, _Vec):
                    self.fail(node, "np.sum of something other than a vector")
                out = a[0]
                for t in a[1:]:
                    out = ("+", out, t)
                return out
            if name in _NONSMOOTH:
                self.nonsmooth = True
            return self.elementwise(node, lambda t: ("fn", name, t), a)
        if name == "dot":
            if len(args) != 2:
                self.fail(node, "np.dot with other than 2 arguments")
            return self.matmul(node, self.expr(args[0]), self.expr(args[1]))
        if name == "power":
            if len(args) != 2:
                self.fail(node, "power with other than 2 arguments")
            return self.power(node, self.expr(args[0]), args[1])
        if name in ("min", "max", "minimum", "maximum"):
            if len(args) < 2 or (name in ("minimum", "maximum") and len(args) != 2):
                self.fail(node, f"{name} with {len(args)} arguments")
            self.nonsmooth = True
            op = "min" if name in ("min", "minimum") else "max"
            out = self.expr(args[0])
            for a in args[1:]:
                out = self.elementwise(node, lambda p, q: (op, p, q), out, self.expr(a))
            return out
        self.fail(node, f"the function {name}")  # pragma: no cover

    # -- statements --------------------------------------------------------------------------------
    def returned(self, node):
        v = self.expr(node)
        shape = getattr(self, "shape", None)
        if shape is not None:  # a diffusion matrix (n, p), flattened row by row
            rows = v if isinstance(v, _Mat) else None
            if rows is None and isinstance(v, _Vec) and shape[1] == 1:
                rows = [[t] for t in v]
            if rows is None or len(rows) != shape[0] or any(len(r) != shape[1] for r in rows):
                self.fail(node, f"a return that is not an ({shape[0]}, {shape[1]}) matrix")
            return [t for r in rows for t in r]
        if isinstance(v, _Mat):
            self.fail(node, "a return of a matrix (the drift must be a flat vector of n components)")
        comps = list(v) if isinstance(v, _Vec) else [v]
        if len(comps) != self.n:
            self.fail(node, f"a return of {len(comps)} components (the system has n={self.n})")
        return comps

    def assign_name(self, target, value_tree, node):
        if not isinstance(target, ast.Name):
            self.fail(node, "an assignment to something other than a plain name")
        self.locals[target.id] = value_tree

    def statement(self, st):
        if isinstance(st, ast.Expr) and isinstance(st.value, ast.Constant) and isinstance(st.value.value, str):
            return  # docstring
        if isinstance(st, ast.Pass):
            return
        if isinstance(st, ast.Assign):
            if len(st.targets) != 1:
                self.fail(st, "a chained assignment")
            t = st.targets[0]
            if isinstance(t, (ast.Tuple, ast.List)):
                if any(not isinstance(e, ast.Name) for e in t.elts):
                    self.fail(st, "an unpacking into something other than names")
                v = self.expr(st.value)
                if not isinstance(v, (_Vec, _Mat)) or len(v) != len(t.elts):
                    self.fail(st, "an unpacking of something other than a vector of the same length")
                trees = list(v)
                for e, tr in zip(t.elts, trees):
                    self.assign_name(e, tr, st)
                return
            self.assign_name(t, self.expr(st.value), st)
            return
        if isinstance(st, ast.AnnAssign) and st.value is not None:
            self.assign_name(st.target, self.expr(st.value), st)
            return
        if isinstance(st, ast.AugAssign):
            ops = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
            if not isinstance(st.target, ast.Name) or type(st.op) not in ops:
                self.fail(st, "an augmented assignment other than name += / -= / *= / /=")
            cur = self.expr(ast.Name(id=st.target.id, ctx=ast.Load(), lineno=st.lineno))
            op = ops[type(st.op)]
            self.locals[st.target.id] = self.elementwise(st, lambda a, b: (op, a, b), cur, self.expr(st.value))
            return
        self.fail(st, f"a {type(st).__name__} statement")

    def function(self, args, body, is_lambda, nargs: int = 2, shape=None):
        pos = list(getattr(args, "posonlyargs", [])) + list(args.args)
        defaults = list(getattr(self.f, "__defaults__", None) or ())
        kwdefaults = dict(getattr(self.f, "__kwdefaults__", None) or {})
        if (
            len(pos) - len(defaults) != nargs
            or args.vararg
            or args.kwarg
            or any(a.arg not in kwdefaults for a in args.kwonlyargs)
        ):
            sig = "f(x, u) of two arguments" if nargs == 2 else "sigma(x) of one argument"
            raise UnsupportedDrift(
                f"The function must be {sig} (further arguments only with default values, read as parameters)."
            )
        for a, d in zip(pos[nargs:], defaults):
            self.env[a.arg] = d
        for a in args.kwonlyargs:
            self.env[a.arg] = kwdefaults[a.arg]
        self.locals = {pos[0].arg: _Vec(("x", i) for i in range(self.n))}
        if nargs == 2:
            self.locals[pos[1].arg] = _Vec(("u", j) for j in range(self.m))
        self.shape = shape
        if is_lambda:
            return self.returned(body)
        if not body or not isinstance(body[-1], ast.Return) or body[-1].value is None:
            raise UnsupportedDrift("The drift's last statement must be `return np.array([...])`.")
        for st in body[:-1]:
            self.statement(st)
        return self.returned(body[-1].value)


def _source_tree(f):
    try:
        src = textwrap.dedent(inspect.getsource(f))
    except (OSError, TypeError) as exc:
        raise UnsupportedDrift(
            f"The drift's source code is not available ({exc}); define f in a file or cell."
        ) from exc
    name = getattr(f, "__name__", "")
    try:
        tree = ast.parse(src)
    except SyntaxError:
        tree = None
        if name == "<lambda>":  # a lambda inside a larger expression: parse from the lambda keyword on
            k = src.find("lambda")
            for end in range(len(src), k, -1):
                try:
                    tree = ast.parse(src[k:end].strip().rstrip(",)"), mode="eval")
                    break
                except SyntaxError:
                    continue
        if tree is None:
            raise UnsupportedDrift("The drift's source could not be parsed on its own.") from None
    if name == "<lambda>":
        lams = [nd for nd in ast.walk(tree) if isinstance(nd, ast.Lambda)]
        if len(lams) != 1:
            raise UnsupportedDrift(f"Found {len(lams)} lambdas on the drift's source line(s); write f with def.")
        return lams[0].args, lams[0].body, True
    defs = [nd for nd in ast.walk(tree) if isinstance(nd, ast.FunctionDef) and nd.name == name]
    if len(defs) != 1:
        raise UnsupportedDrift(f"Could not find a unique `def {name}` in the drift's source.")
    fn = defs[0]
    inner = [
        nd
        for nd in ast.walk(fn)
        if nd is not fn
        and isinstance(
            nd,
            (
                ast.FunctionDef,
                ast.AsyncFunctionDef,
                ast.Lambda,
                ast.ClassDef,
                ast.Global,
                ast.Nonlocal,
                ast.Yield,
                ast.YieldFrom,
            ),
        )
    ]
    if inner:
        raise UnsupportedDrift(f"The drift contains a nested {type(inner[0]).__name__}; write it as one flat function.")
    return fn.args, fn.body, False


# ------------------------------------------------------------------------------------------------
# evaluation
# ------------------------------------------------------------------------------------------------
def _evaluate_node(node, x, u, kind, memo):
    key = id(node)
    if key in memo:
        return memo[key]
    t = node[0]
    if t == "c":
        if kind == "interval":
            v = Interval(node[2], node[3], check=False)
        elif kind == "mp":
            import mpmath  # lazy: an optional (test) dependency, needed only for mp evaluation

            v = mpmath.mpf(node[1])
        elif kind == "mp-decimal":
            import mpmath  # lazy: an optional (test) dependency, needed only for mp evaluation

            v = mpmath.mpf(repr(node[1]))
        else:
            v = node[1]
    elif t == "x":
        v = x[node[1]]
    elif t == "u":
        v = u[node[1]]
    elif t == "neg":
        v = -_evaluate_node(node[1], x, u, kind, memo)
    elif t in ("+", "-", "*", "/"):
        a = _evaluate_node(node[1], x, u, kind, memo)
        b = _evaluate_node(node[2], x, u, kind, memo)
        if t == "+":
            v = a + b
        elif t == "-":
            v = a - b
        elif t == "*":
            v = a * b
        else:
            v = a / b
    elif t == "powi":
        v = iv._pow_int_any(_evaluate_node(node[1], x, u, kind, memo), node[2])
    elif t == "powr":
        a = _evaluate_node(node[1], x, u, kind, memo)
        if isinstance(a, Taylor):
            v = a.pow_real(node[2])
        elif isinstance(a, Interval):
            v = iv.pow_real(a, node[2])
        else:
            v = a ** node[2]
    elif t == "fn":
        v = iv.apply(node[1], _evaluate_node(node[2], x, u, kind, memo))
    elif t == "min":
        v = iv._min_any(_evaluate_node(node[1], x, u, kind, memo), _evaluate_node(node[2], x, u, kind, memo))
    elif t == "max":
        v = iv._max_any(_evaluate_node(node[1], x, u, kind, memo), _evaluate_node(node[2], x, u, kind, memo))
    else:  # pragma: no cover
        raise RuntimeError(f"unknown node {t!r}")
    memo[key] = v
    return v


def _node_str(node) -> str:
    t = node[0]
    if t == "c":
        return repr(node[1])
    if t in ("x", "u"):
        return f"{t}[{node[1]}]"
    if t == "neg":
        return f"(-{_node_str(node[1])})"
    if t in ("+", "-", "*", "/"):
        return f"({_node_str(node[1])} {t} {_node_str(node[2])})"
    if t in ("powi", "powr"):
        return f"({_node_str(node[1])})**{node[2]!r}"
    if t == "fn":
        return f"{node[1]}({_node_str(node[2])})"
    return f"{t}({_node_str(node[1])}, {_node_str(node[2])})"


def _kind_of(vals) -> str:
    for v in vals:
        if isinstance(v, Taylor):
            v = v.c[0]
        if isinstance(v, Interval):
            return "interval"
        if iv._is_mp(v):
            return "mp"
    return "float"
