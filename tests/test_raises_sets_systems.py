"""Each exception documented in a ``Raises`` section of :mod:`stochabs_nb.sets` and of
:mod:`stochabs_nb.systems.expression` / ``.linear`` / ``.system`` is raised, with that class and that reason.

One case per documented entry that no other test pins to its class (``tests/test_hostile_sets_systems.py`` checks
that junk gives *a* ValueError naming the parameter; here the class is the documented one: ``InputError``,
``IntervalDomainError``, ``MemoryBudgetError``, ``UnsupportedDrift`` or a plain ``ValueError``).  Every case is
refused before any large allocation, so the whole file runs in a few seconds.
"""

from __future__ import annotations

import numpy as np
import pytest

from stochabs_nb.core.coerce import InputError
from stochabs_nb.core.memory import MemoryBudgetError
from stochabs_nb.sets import Box, BoxUnion, ErodedSet, FiniteSet, as_set
from stochabs_nb.sets import intervals as iv
from stochabs_nb.sets.grid import Grid, axis_range, count_points, index_dtype
from stochabs_nb.sets.intervals import Interval, IntervalDomainError, Taylor
from stochabs_nb.systems import expression as ex
from stochabs_nb.systems.linear import LinearSystem
from stochabs_nb.systems.system import JacobianEnclosure, inf_norm

U1 = Box([-1.0], [1.0])
D2 = Box([-1.0, -1.0], [1.0, 1.0])
NEG = Box([-2.0, -1.0], [-1.0, 1.0])  # x_0 < 0 everywhere: log(x_0) is undefined on it


def _log_drift(x, u):
    return np.array([np.log(x[0]) + u[0], -x[1]])


def _mixing_drift(x, u):
    return np.array([x[0] * x[1] + u[0], -x[1]])


LOG = ex.drift_expression(_log_drift, 2, 1, check=False)  # not finite on [-1, 1]^3: the check would refuse it
MIX = ex.drift_expression(_mixing_drift, 2, 1)


def _many_boxes(count: int, dim: int) -> BoxUnion:
    rng = np.random.default_rng(0)
    return BoxUnion([Box(lo, lo + rng.uniform(0.2, 1.0, dim)) for lo in rng.uniform(-2.0, 2.0, (count, dim))])


# (callable, exception class, message pattern); each a documented Raises entry
CASES = {
    # sets.boxes
    "Box: lo >= hi": (lambda: Box([0.0, 1.0], [1.0, 1.0]), InputError, "empty or inverted in dimension 1"),
    "Box: corner too large": (lambda: Box([-1e308], [1e308]), InputError, "too large for floating point"),
    "Box: lengths differ": (lambda: Box([0.0], [1.0, 2.0]), InputError, "different lengths"),
    "BoxUnion: empty": (lambda: BoxUnion([]), InputError, "at least one box"),
    "BoxUnion: dimensions": (lambda: BoxUnion([U1, D2]), InputError, "same dimension"),
    "BoxUnion: junk member": (lambda: BoxUnion([U1, "box"]), InputError, r"boxes\[1\] must be a Box"),
    "FiniteSet: empty": (lambda: FiniteSet(np.zeros((0, 2))), InputError, "non-empty"),
    "FiniteSet: magnitude": (lambda: FiniteSet([[1e308]]), InputError, "magnitudes at most"),
    "as_set: junk": (lambda: as_set([1.0, 2.0, 3.0], "D"), InputError, "Cannot read D"),
    "as_set: inverted rows": (lambda: as_set([[1.0, 0.0]], "D"), InputError, "D: Box is empty or inverted"),
    # sets.eroded
    "ErodedSet: r < 0": (lambda: ErodedSet(D2, -0.1), InputError, "r must be nonnegative"),
    "ErodedSet: finite set": (lambda: ErodedSet(FiniteSet([1.0, 2.0]), 0.1), InputError, "only boxes and unions"),
    "ErodedSet: too many cells": (lambda: ErodedSet(_many_boxes(20, 5), 0.1), InputError, "erosion lattice"),
    # sets.grid
    "Grid: finite set": (lambda: Grid(FiniteSet([1.0, 2.0]), 0.1), InputError, "needs no grid"),
    "Grid: eta > span": (lambda: Grid(D2, 3.0), InputError, r"exceeds span\(D\)"),
    "Grid: 2**62 points": (lambda: Grid(Box([0.0] * 4, [1.0] * 4), 1e-5), InputError, "64-bit"),
    "Grid: union over budget": (
        lambda: Grid(_many_boxes(3, 2), 1e-3, memory_budget=10_000),
        MemoryBudgetError,
        "refused before allocating",
    ),
    "count_points: eta <= 0": (lambda: count_points(D2, 0.0), InputError, "eta must be positive"),
    "count_points: dense lattice over budget": (
        lambda: count_points(_many_boxes(30, 4), 1e-4),
        MemoryBudgetError,
        "dense lattice",
    ),
    "axis_range: eta too small": (lambda: axis_range(0.0, 1e300, 1e-300), InputError, "64-bit index range"),
    "axis_range: lo not finite": (lambda: axis_range(-np.inf, 1.0, 0.1), InputError, "lo must be finite"),
    "index_dtype: count < 0": (lambda: index_dtype(-1), InputError, "count must be at least 0"),
    # sets.intervals
    "Interval: lo > hi": (lambda: Interval(1.0, 0.0), InputError, "lo <= hi"),
    "Interval: NaN": (lambda: Interval([0.0, np.nan], 1.0), InputError, "NaN"),
    "Interval: lo = +inf": (lambda: Interval(np.inf, np.inf), InputError, r"lower endpoint lo cannot be \+inf"),
    "Interval: shapes": (lambda: Interval([0.0, 1.0], [1.0, 2.0, 3.0]), InputError, "do not broadcast"),
    "Taylor: empty": (lambda: Taylor([]), InputError, "at least one coefficient"),
    "Taylor: junk coefficient": (lambda: Taylor([1.0, "a"]), InputError, r"coeffs\[1\]"),
    "as_interval: junk": (lambda: iv.as_interval(None), InputError, "Cannot read NoneType"),
    "as_interval: huge integer": (lambda: iv.as_interval(10**400), InputError, "beyond the float range"),
    "exp: NaN": (lambda: iv.exp(np.nan), InputError, "NaN"),
    "sin: string": (lambda: iv.sin("x"), InputError, "Cannot read str"),
    "iabs: (lo, hi) inverted": (lambda: iv.iabs((1.0, 0.0)), InputError, "lo <= hi"),
    "width: None": (lambda: iv.width(None), InputError, "Cannot read NoneType"),
    "minimum: junk": (lambda: iv.minimum(1.0, "b"), InputError, "Cannot read str"),
    "sqrt: below 0": (lambda: iv.sqrt(Interval(-2.0, -1.0)), IntervalDomainError, "sqrt of an interval"),
    "log: at or below 0": (lambda: iv.log(Interval(-1.0, 0.0)), IntervalDomainError, "log of an interval"),
    "pow_real: below 0": (lambda: iv.pow_real(Interval(-2.0, -1.0), 0.5), IntervalDomainError, "non-integer c"),
    "pow_real: c not finite": (lambda: iv.pow_real(Interval(1.0, 2.0), np.inf), InputError, "c must be finite"),
    "pow_int: k out of range": (lambda: iv.pow_int(Interval(1.0, 2.0), 1 << 21), InputError, "k must be at most"),
    "intersection: empty": (
        lambda: iv.intersection(Interval(0.0, 1.0), Interval(2.0, 3.0)),
        IntervalDomainError,
        "do not intersect",
    ),
    "hull: no argument": (lambda: iv.hull(), InputError, "at least one interval"),
    "stack: shapes": (lambda: iv.stack([np.zeros(2), np.zeros(3)]), InputError, "do not broadcast"),
    "stack: axis": (lambda: iv.stack([1.0, 2.0], axis=5), InputError, "out of range"),
    "apply: name": (lambda: iv.apply("cosh", 1.0), InputError, "Unknown elementary function"),
    "apply: log of a Taylor series": (
        lambda: iv.apply("log", Taylor([Interval(-2.0, -1.0), 1.0])),
        IntervalDomainError,
        "log of an interval",
    ),
    # systems.system, systems.linear
    "JacobianEnclosure: dfdu": (
        lambda: JacobianEnclosure(np.zeros((2, 2)), np.zeros((2, 2)), True, dfdu=np.zeros((2, 3, 1))),
        InputError,
        "dfdu",
    ),
    "JacobianEnclosure: lo = +inf": (
        lambda: JacobianEnclosure(np.full((1, 1), np.inf), np.full((1, 1), np.inf), True),
        InputError,
        r"cannot be \+inf",
    ),
    "inf_norm: 3-D": (lambda: inf_norm(np.zeros((2, 2, 2))), InputError, "matrix or a vector"),
    "inf_norm: NaN": (lambda: inf_norm([1.0, np.nan]), InputError, "NaN"),
    "LinearSystem: A not square": (
        lambda: LinearSystem(np.ones((2, 3)), np.ones((2, 1)), [], U1, D2),
        InputError,
        r"A must be a square \(n, n\)",
    ),
    "LinearSystem: D finite": (
        lambda: LinearSystem(-np.eye(1), np.ones((1, 1)), [], U1, FiniteSet([0.0])),
        InputError,
        "not a finite set",
    ),
    "LinearSystem: name": (
        lambda: LinearSystem(-np.eye(2), np.ones((2, 1)), [], U1, D2, name=1),
        InputError,
        "name must be a string",
    ),
    # systems.expression
    "drift_expression: builtin": (lambda: ex.drift_expression(np.sin, 1, 0), ex.UnsupportedDrift, "plain Python"),
    "drift_expression: not finite": (
        lambda: ex.drift_expression(_log_drift, 2, 1),
        ex.UnsupportedDrift,
        "must be defined on all of D x U",
    ),
    "drift_expression: n missing": (lambda: ex.drift_expression(_mixing_drift), InputError, "give the state and"),
    "diffusion_expression: builtin": (lambda: ex.diffusion_expression(np.sin, 1, 1), ex.UnsupportedDrift, "plain"),
    "diffusion_expression: D": (
        lambda: ex.diffusion_expression(lambda x: np.array([[x[0]]]), 1, 1, D="D"),
        InputError,
        "D must be a Box",
    ),
    "evaluate: domain": (
        lambda: LOG.evaluate(list(ex.as_boxes(NEG, 2)), [Interval(0.0)]),
        IntervalDomainError,
        "log of an interval",
    ),
    "as_boxes: dim": (lambda: ex.as_boxes(D2, -1), InputError, "dim must be at least 0"),
    "as_boxes: None": (lambda: ex.as_boxes(None, 2, "xbox"), InputError, "xbox must be a box of dimension 2"),
    "as_boxes: length": (lambda: ex.as_boxes(D2, 3, "xbox"), InputError, "last axis of length 3"),
    "enclose_drift: expr": (lambda: ex.enclose_drift("f", D2, U1), InputError, "expr must be a DriftExpression"),
    "enclose_drift: broadcast": (
        lambda: ex.enclose_drift(MIX, Interval(np.zeros((3, 2))), Interval(np.zeros((4, 1)))),
        InputError,
        "do not broadcast",
    ),
    "enclose_drift: domain": (lambda: ex.enclose_drift(LOG, NEG, U1), IntervalDomainError, "log of an interval"),
    "enclose_jacobian: two boxes": (
        lambda: ex.enclose_jacobian(MIX, Interval(np.zeros((3, 2))), U1),
        InputError,
        "one box xbox",
    ),
    "enclose_jacobian: memory": (
        lambda: ex.enclose_jacobian(MIX, D2, U1, max_boxes=10**11),
        MemoryBudgetError,
        "interval Jacobian over",
    ),
    "enclose_jacobian: domain": (lambda: ex.enclose_jacobian(LOG, NEG, U1), IntervalDomainError, "log of an interval"),
    "evaluate_taylor: expr": (
        lambda: ex.evaluate_taylor("f", [1.0, 2.0], [0.0]),
        InputError,
        "expr must be a DriftExpression",
    ),
    "evaluate_taylor: x_series": (lambda: ex.evaluate_taylor(MIX, 5, [0.0]), InputError, "x_series must be a sequ"),
    "evaluate_taylor: junk coefficient": (lambda: ex.evaluate_taylor(MIX, ["a", 1.0], [0.0]), InputError, "coeffs"),
    "evaluate_taylor: orders": (
        lambda: ex.evaluate_taylor(MIX, [Taylor.variable(0.5, 2), Taylor.variable(0.5, 1)], [0.0]),
        ValueError,
        "different orders",
    ),
    "evaluate_taylor: domain": (
        lambda: ex.evaluate_taylor(LOG, [Taylor.variable(Interval(-2.0, -1.0), 1), Interval(0.0)], [Interval(0.0)]),
        IntervalDomainError,
        "log of an interval",
    ),
    "taylor_coefficients: order": (
        lambda: ex.taylor_coefficients(MIX, D2, U1, order=13),
        InputError,
        "order must be at most 12",
    ),
    "taylor_coefficients: broadcast": (
        lambda: ex.taylor_coefficients(MIX, Interval(np.zeros((3, 2))), Interval(np.zeros((4, 1)))),
        InputError,
        "do not broadcast",
    ),
    "taylor_coefficients: domain": (
        lambda: ex.taylor_coefficients(LOG, NEG, U1, 2),
        IntervalDomainError,
        "log of an interval",
    ),
    "apriori_enclosure: h": (lambda: ex.apriori_enclosure(MIX, D2, U1, h=-0.1), InputError, "h must be positive"),
    "apriori_enclosure: broadcast": (
        lambda: ex.apriori_enclosure(MIX, Interval(np.zeros((3, 2))), Interval(np.zeros((4, 1))), 0.1),
        InputError,
        "do not broadcast",
    ),
    "taylor_step: order": (lambda: ex.taylor_step(MIX, D2, U1, 0.1, order=12), InputError, "order must be at most 11"),
    "taylor_step: h": (lambda: ex.taylor_step(MIX, D2, U1, 0.0), InputError, "h must be positive"),
    "taylor_step: domain": (
        lambda: ex.taylor_step(LOG, NEG, U1, 0.1, order=2),
        IntervalDomainError,
        "log of an interval",
    ),
}


@pytest.mark.filterwarnings("ignore:invalid value encountered in log:RuntimeWarning")  # the self-check's NaN
@pytest.mark.parametrize("case", sorted(CASES))
def test_documented_exception_is_raised(case):
    fn, exc, pattern = CASES[case]
    with pytest.raises(exc, match=pattern) as info:
        fn()
    if exc is ValueError:  # the plain ValueError entries are not one of the package's subclasses
        assert type(info.value) is ValueError, type(info.value)


def test_cases_cover_each_documented_class():
    """A sanity check of the table: every documented exception class of these modules occurs in it."""
    used = {exc for _, exc, _ in CASES.values()}
    assert {InputError, IntervalDomainError, MemoryBudgetError, ex.UnsupportedDrift, ValueError} <= used
