"""Hypothesis strategies: random formulas over the signals x and y, and traces."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from jaxstl import syntax as S

SIGNALS = ("x", "y")


def _bounds(max_b: int, min_a: int = 0, a_zero: bool = False):
    return st.integers(0, max_b).flatmap(
        lambda b: st.tuples(st.just(0) if a_zero else st.integers(min(min_a, b), b), st.just(b)))


@st.composite
def predicates(draw):
    name = draw(st.sampled_from(SIGNALS))
    op = draw(st.sampled_from(S.COMPARISONS))
    c = draw(st.sampled_from([-0.5, -0.1, 0.0, 0.2, 0.7]))
    form = draw(st.integers(0, 2))
    x = S.Var(name)
    if form == 0:
        lhs = x
    elif form == 1:
        lhs = S.Abs(x)
    else:
        lhs = S.BinOp("-", x, S.Var(SIGNALS[1 - SIGNALS.index(name)]))
    return S.Predicate(lhs, op, S.Const(c))


def formulas(*, past_only: bool = False, a_zero: bool = False, max_b: int = 3,
             booleans=("not", "and", "or", "implies"), max_leaves: int = 6,
             constants: bool = False):
    """Random formulas. ``past_only``: no future operator. ``a_zero``: every window
    starts at 0. ``constants``: ``true``/``false`` leaves too."""
    leaves = predicates()
    if constants:
        leaves = st.one_of(leaves, st.just(S.TrueF()), st.just(S.FalseF()))
    unary = ["once", "historically"] + ([] if past_only else ["eventually", "always"])
    binary = ["since"] + ([] if past_only else ["until"])

    def extend(children):
        ops = []
        if "not" in booleans:
            ops.append(children.map(S.Not))
        if "and" in booleans:
            ops.append(st.lists(children, min_size=2, max_size=3).map(lambda c: S.And(tuple(c))))
        if "or" in booleans:
            ops.append(st.lists(children, min_size=2, max_size=3).map(lambda c: S.Or(tuple(c))))
        if "implies" in booleans:
            ops.append(st.tuples(children, children).map(lambda p: S.Implies(*p)))
        classes = {"eventually": S.Eventually, "always": S.Always, "once": S.Once,
                   "historically": S.Historically, "until": S.Until, "since": S.Since}
        for word in unary:
            ops.append(st.tuples(children, _bounds(max_b, a_zero=a_zero)).map(
                lambda p, cls=classes[word]: cls(p[0], *p[1])))
        for word in binary:
            ops.append(st.tuples(children, children, _bounds(max_b, a_zero=a_zero)).map(
                lambda p, cls=classes[word]: cls(p[0], p[1], *p[2])))
        return st.one_of(ops)

    return st.recursive(leaves, extend, max_leaves=max_leaves)


def traces(T: int, n_signals=SIGNALS, scale: float = 1.0):
    """Float32-representable traces for each signal, values away from exact ties."""
    return st.fixed_dictionaries({
        name: st.lists(st.floats(-scale, scale, allow_nan=False, width=32), min_size=T,
                       max_size=T).map(lambda v: np.asarray(v, np.float32))
        for name in n_signals})
