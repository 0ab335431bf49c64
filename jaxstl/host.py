"""The online monitor for one stream on the host, in Python floats.

:class:`jaxstl.Monitor` is built for batches inside jitted programs. A gymnasium env steps
one stream at a time from Python, where each call into a jitted function pays its
dispatch (about a hundred microseconds on a CPU, more when torch's and XLA's thread pools
share two cores) for a few dozen floating-point operations. :class:`HostMonitor` computes
the same online robustness (docs/semantics.md §5: future operators read as their past
twins, windows cut at the last reset) with the same conventions, in float64 Python
arithmetic, with no JAX call at all: the formula is compiled once into nested closures,
and each temporal node keeps the last ``b + 1`` values of its children in a deque.

tests/test_host.py checks it against :class:`jaxstl.Monitor` in float64 on random formulas
(every operator, every semantics, resets, infinities, NaN).
"""

from __future__ import annotations

import collections
import itertools
import math
import operator
from typing import Callable, Mapping

from jaxstl import syntax as S
from jaxstl.online import OnlineFormula

__all__ = ["HostMonitor"]

_ARITHMETIC = {"+": operator.add, "-": operator.sub, "*": operator.mul, "/": operator.truediv}


def _divide(left: float, right: float) -> float:
    # IEEE division, as the JAX monitor does it: x/0 is +-inf (0/0 NaN), not an exception.
    try:
        return left / right
    except ZeroDivisionError:
        if left != left or left == 0:
            return math.nan
        return math.copysign(math.inf, left) * math.copysign(1.0, right)


def _compile_expr(e: S.Expr) -> Callable[[Mapping], float]:
    if isinstance(e, S.Const):
        value = float(e.value)
        return lambda sig: value
    if isinstance(e, S.Var):
        name = e.name
        return lambda sig: sig[name]
    if isinstance(e, S.Neg):
        inner = _compile_expr(e.operand)
        return lambda sig: -inner(sig)
    if isinstance(e, S.Abs):
        inner = _compile_expr(e.operand)
        return lambda sig: abs(inner(sig))
    if isinstance(e, S.BinOp):
        left, right = _compile_expr(e.left), _compile_expr(e.right)
        op = _divide if e.op == "/" else _ARITHMETIC[e.op]
        return lambda sig: op(left(sig), right(sig))
    raise TypeError(f"not an expression: {e!r}")


def _compile_predicate(phi: S.Predicate) -> Callable[[Mapping], float]:
    lhs, rhs = _compile_expr(phi.lhs), _compile_expr(phi.rhs)
    if phi.op in (">", ">="):
        return lambda sig: float(lhs(sig) - rhs(sig))
    return lambda sig: float(rhs(sig) - lhs(sig))


class HostMonitor(OnlineFormula):
    """Online robustness of ``phi`` under ``sem`` for one stream, one sample at a time.

    >>> mon = HostMonitor("eventually[0,15](v > 0.5)", "sss")
    >>> reward = mon.step({"v": 0.7})        # a Python float
    >>> mon.reset()                          # a new episode

    The values equal :meth:`jaxstl.Monitor.step`'s for one stream (computed in float64
    here); ``signals`` maps names to Python or NumPy scalars."""

    def __init__(self, phi, sem="classical"):
        super().__init__(phi, sem)
        self._windows: list[collections.deque] = []
        self._evaluate = self._compile(self.past_formula)

    def reset(self) -> None:
        """Start a new stream: every window forgets the samples before this call."""
        for window in self._windows:
            window.clear()

    def step(self, signals: Mapping[str, float]) -> float:
        """Feed one sample; returns the online robustness at it."""
        try:
            return self._evaluate(signals)
        except KeyError as err:
            given = ", ".join(sorted(map(str, signals))) or "none"
            raise KeyError(f"signal {err.args[0]!r} is read by the formula but missing from "
                           f"the step's signals (given: {given})") from None

    # ---- compilation: one closure per node ----------------------------------------------
    def _deque(self, length: int) -> collections.deque:
        window = collections.deque(maxlen=length)
        self._windows.append(window)
        return window

    def _compile(self, phi: S.Formula) -> Callable[[Mapping], float]:
        conj, disj = self.semantics.conj_floats, self.semantics.disj_floats
        rules = {
            S.TrueF: lambda node: lambda sig: math.inf,
            S.FalseF: lambda node: lambda sig: -math.inf,
            S.Predicate: _compile_predicate,
            S.Not: lambda node, child: lambda sig: -child(sig),
            S.And: lambda node, *parts: lambda sig: conj([part(sig) for part in parts]),
            S.Or: lambda node, *parts: lambda sig: disj([part(sig) for part in parts]),
            S.Implies: lambda node, lhs, rhs: lambda sig: disj([-lhs(sig), rhs(sig)]),
            S.Once: self._compile_window,
            S.Historically: self._compile_window,
            S.Since: self._compile_since,
        }
        return S.fold(phi, rules, "past formula")

    def _compile_window(self, phi, child) -> Callable[[Mapping], float]:
        # The deque holds the child's values since the reset, newest first, so the window
        # [a, b] is the slice from index a on (its length caps the ages at b).
        a, window = phi.a, self._deque(phi.b + 1)
        if isinstance(phi, S.Once):
            agg, empty = self.semantics.disj_floats, -math.inf
        else:
            agg, empty = self.semantics.conj_floats, math.inf

        def temporal(sig):
            window.appendleft(child(sig))
            if len(window) <= a:
                return empty
            return agg(list(itertools.islice(window, a, None)) if a else list(window))

        return temporal

    def _compile_since(self, phi, lhs, rhs) -> Callable[[Mapping], float]:
        # lhs since[a,b] rhs: disj over ages d in [a, b] of conj(rhs_d, conj(lhs_0..d)).
        conj, disj, a = self.semantics.conj_floats, self.semantics.disj_floats, phi.a
        lhs_window, rhs_window = self._deque(phi.b + 1), self._deque(phi.b + 1)

        def since(sig):
            lhs_window.appendleft(lhs(sig))
            rhs_window.appendleft(rhs(sig))
            lhs_values = list(lhs_window)
            entries = [conj([rhs_window[d], conj(lhs_values[:d + 1])])
                       for d in range(a, len(lhs_values))]
            return disj(entries) if entries else -math.inf

        return since
