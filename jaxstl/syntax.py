"""The STL syntax tree: immutable, hashable dataclasses, and a Python builder.

Formulas and expressions are frozen dataclasses, so a formula can be a static
argument to ``jax.jit`` and two formulas compare equal exactly when their trees
do. Boolean nodes of the same kind are flattened on construction (docs/semantics.md §2):
``And((a, And((b, c))))`` *is* ``And((a, b, c))``, because the smooth
semantics aggregate n-ary conjunctions differently from nested binary ones.

``str(phi)`` prints text that :func:`jaxstl.parse` reads back to an equal tree.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Iterator, Mapping, Union

__all__ = [
    "Expr", "Const", "Var", "BinOp", "Neg", "Abs",
    "Formula", "TrueF", "FalseF", "Predicate", "Not", "And", "Or", "Implies",
    "Eventually", "Always", "Until", "Once", "Historically", "Since",
    "to_past", "transform", "fold", "F",
]

ExprLike = Union["Expr", float, int, str]


# --------------------------------------------------------------------------
# Arithmetic expressions over signals
# --------------------------------------------------------------------------

class Expr:
    """Base class of arithmetic expressions; comparisons build predicates."""

    __slots__ = ()

    def __add__(self, other: ExprLike) -> "Expr":
        return BinOp("+", self, as_expr(other))

    def __radd__(self, other: ExprLike) -> "Expr":
        return BinOp("+", as_expr(other), self)

    def __sub__(self, other: ExprLike) -> "Expr":
        return BinOp("-", self, as_expr(other))

    def __rsub__(self, other: ExprLike) -> "Expr":
        return BinOp("-", as_expr(other), self)

    def __mul__(self, other: ExprLike) -> "Expr":
        return BinOp("*", self, as_expr(other))

    def __rmul__(self, other: ExprLike) -> "Expr":
        return BinOp("*", as_expr(other), self)

    def __truediv__(self, other: ExprLike) -> "Expr":
        return BinOp("/", self, as_expr(other))

    def __rtruediv__(self, other: ExprLike) -> "Expr":
        return BinOp("/", as_expr(other), self)

    def __neg__(self) -> "Expr":
        return negate(self)

    def __abs__(self) -> "Expr":
        return Abs(self)

    # Comparisons build predicates.  ``==`` stays structural equality (the
    # dataclasses need it for hashing), as the grammar has no ``==`` anyway.
    def __gt__(self, other: ExprLike) -> "Predicate":
        return Predicate(self, ">", as_expr(other))

    def __ge__(self, other: ExprLike) -> "Predicate":
        return Predicate(self, ">=", as_expr(other))

    def __lt__(self, other: ExprLike) -> "Predicate":
        return Predicate(self, "<", as_expr(other))

    def __le__(self, other: ExprLike) -> "Predicate":
        return Predicate(self, "<=", as_expr(other))

    @property
    def signals(self) -> tuple[str, ...]:
        return tuple(sorted(set(_expr_names(self))))


@dataclasses.dataclass(frozen=True, eq=True, order=False)
class Const(Expr):
    value: float

    def __post_init__(self):
        value = float(self.value)
        if not math.isfinite(value):
            raise ValueError(f"constants must be finite, got {self.value!r}")
        object.__setattr__(self, "value", value)

    def __str__(self) -> str:
        return repr(self.value)


@dataclasses.dataclass(frozen=True, eq=True, order=False)
class Var(Expr):
    name: str

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"a signal name must be a non-empty string, got {self.name!r}")

    def __str__(self) -> str:
        return self.name


@dataclasses.dataclass(frozen=True, eq=True, order=False)
class BinOp(Expr):
    op: str
    left: Expr
    right: Expr

    def __post_init__(self):
        if self.op not in ("+", "-", "*", "/"):
            raise ValueError(f"unknown arithmetic operator {self.op!r}")

    def __str__(self) -> str:
        return f"({self.left} {self.op} {self.right})"


@dataclasses.dataclass(frozen=True, eq=True, order=False)
class Neg(Expr):
    operand: Expr

    def __str__(self) -> str:
        return f"-({self.operand})"


@dataclasses.dataclass(frozen=True, eq=True, order=False)
class Abs(Expr):
    operand: Expr

    def __str__(self) -> str:
        return f"abs({self.operand})"


def negate(expr: Expr) -> Expr:
    """``-expr``; a negated literal is folded so that ``-1`` is ``Const(-1.0)``."""
    if isinstance(expr, Const):
        return Const(-expr.value)
    return Neg(expr)


def as_expr(x: ExprLike) -> Expr:
    if isinstance(x, Expr):
        return x
    if isinstance(x, bool):
        raise TypeError("a Boolean is not an arithmetic expression; use F.true / F.false")
    if isinstance(x, (int, float)):
        return Const(x)
    if isinstance(x, str):
        return Var(x)
    raise TypeError(f"cannot use {type(x).__name__} {x!r} as an STL expression")


def _expr_names(e: Expr) -> Iterator[str]:
    if isinstance(e, Var):
        yield e.name
    elif isinstance(e, BinOp):
        yield from _expr_names(e.left)
        yield from _expr_names(e.right)
    elif isinstance(e, (Neg, Abs)):
        yield from _expr_names(e.operand)


# --------------------------------------------------------------------------
# Formulas
# --------------------------------------------------------------------------

FormulaLike = Union["Formula", str]


class Formula:
    """Base class of STL formulas; ``&``, ``|``, ``~`` and ``>>`` (implies) build trees."""

    __slots__ = ()

    def __and__(self, other: FormulaLike) -> "Formula":
        return And((self, as_formula(other)))

    def __rand__(self, other: FormulaLike) -> "Formula":
        return And((as_formula(other), self))

    def __or__(self, other: FormulaLike) -> "Formula":
        return Or((self, as_formula(other)))

    def __ror__(self, other: FormulaLike) -> "Formula":
        return Or((as_formula(other), self))

    def __invert__(self) -> "Formula":
        return Not(self)

    def __rshift__(self, other: FormulaLike) -> "Formula":
        return Implies(self, as_formula(other))

    def children(self) -> tuple["Formula", ...]:
        return ()

    def with_children(self, children: tuple["Formula", ...]) -> "Formula":
        """The same node (kind, bounds, comparison) over other children."""
        if children:
            raise ValueError(f"{type(self).__name__} has no children")
        return self

    @property
    def signals(self) -> tuple[str, ...]:
        """The signal names the formula reads, sorted."""
        return tuple(sorted(set(_formula_names(self))))

    @property
    def horizon(self) -> int:
        """The depth of history (or future) the formula reads (docs/semantics.md §5)."""
        return _horizon(self)

    @property
    def is_past(self) -> bool:
        """True when the formula has no future operator."""
        return not any(isinstance(n, (Eventually, Always, Until)) for n in self.walk())

    def walk(self) -> Iterator["Formula"]:
        """Every node of the tree, parents before children."""
        yield self
        for child in self.children():
            yield from child.walk()


@dataclasses.dataclass(frozen=True)
class TrueF(Formula):
    def __str__(self) -> str:
        return "true"


@dataclasses.dataclass(frozen=True)
class FalseF(Formula):
    def __str__(self) -> str:
        return "false"


COMPARISONS = ("<", "<=", ">", ">=")


@dataclasses.dataclass(frozen=True)
class Predicate(Formula):
    """``lhs op rhs``; robustness is ``lhs - rhs`` for ``>``/``>=``, ``rhs - lhs`` otherwise."""

    lhs: Expr
    op: str
    rhs: Expr

    def __post_init__(self):
        if self.op not in COMPARISONS:
            raise ValueError(f"unknown comparison {self.op!r}; expected one of {COMPARISONS}")
        object.__setattr__(self, "lhs", as_expr(self.lhs))
        object.__setattr__(self, "rhs", as_expr(self.rhs))

    def __str__(self) -> str:
        return f"({self.lhs} {self.op} {self.rhs})"


@dataclasses.dataclass(frozen=True)
class Not(Formula):
    child: Formula

    def __post_init__(self):
        object.__setattr__(self, "child", as_formula(self.child))

    def children(self):
        return (self.child,)

    def with_children(self, children):
        (child,) = children
        return dataclasses.replace(self, child=child)

    def __str__(self) -> str:
        return f"(not {self.child})"


class _NaryBool(Formula):
    """Shared flattening for ``And`` and ``Or``."""

    __slots__ = ()
    _word = ""

    def __post_init__(self):
        flat: list[Formula] = []
        for child in self.children_:
            child = as_formula(child)
            if type(child) is type(self):
                flat.extend(child.children_)
            else:
                flat.append(child)
        if len(flat) < 2:
            raise ValueError(f"'{self._word}' needs at least two operands, got {len(flat)}")
        object.__setattr__(self, "children_", tuple(flat))

    def children(self):
        return self.children_

    def with_children(self, children):
        return type(self)(tuple(children))

    def __str__(self) -> str:
        return "(" + f" {self._word} ".join(str(c) for c in self.children_) + ")"


@dataclasses.dataclass(frozen=True)
class And(_NaryBool):
    children_: tuple
    _word = "and"


@dataclasses.dataclass(frozen=True)
class Or(_NaryBool):
    children_: tuple
    _word = "or"


@dataclasses.dataclass(frozen=True)
class Implies(Formula):
    lhs: Formula
    rhs: Formula

    def __post_init__(self):
        object.__setattr__(self, "lhs", as_formula(self.lhs))
        object.__setattr__(self, "rhs", as_formula(self.rhs))

    def children(self):
        return (self.lhs, self.rhs)

    def with_children(self, children):
        lhs, rhs = children
        return dataclasses.replace(self, lhs=lhs, rhs=rhs)

    def __str__(self) -> str:
        return f"({self.lhs} implies {self.rhs})"


def _check_bounds(word: str, a, b) -> tuple[int, int]:
    for name, v in (("lower", a), ("upper", b)):
        # ints and integer-like objects (numpy ints) only: never a float or a Boolean
        if isinstance(v, bool) or not hasattr(v, "__index__"):
            raise ValueError(f"{word}: the {name} bound must be an integer sample offset, "
                             f"got {v!r}")
    a, b = int(a), int(b)
    if a < 0:
        raise ValueError(f"{word}[{a},{b}]: bounds must be non-negative")
    if b < a:
        raise ValueError(f"{word}[{a},{b}]: the upper bound must be >= the lower bound")
    return a, b


class _Unary(Formula):
    """A unary temporal operator with an integer window ``[a, b]``."""

    __slots__ = ()
    _word = ""

    def __post_init__(self):
        object.__setattr__(self, "child", as_formula(self.child))
        a, b = _check_bounds(self._word, self.a, self.b)
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)

    def children(self):
        return (self.child,)

    def with_children(self, children):
        (child,) = children
        return dataclasses.replace(self, child=child)

    def __str__(self) -> str:
        return f"({self._word}[{self.a},{self.b}] {self.child})"


class _Binary(Formula):
    """``lhs until[a,b] rhs`` / ``lhs since[a,b] rhs``."""

    __slots__ = ()
    _word = ""

    def __post_init__(self):
        object.__setattr__(self, "lhs", as_formula(self.lhs))
        object.__setattr__(self, "rhs", as_formula(self.rhs))
        a, b = _check_bounds(self._word, self.a, self.b)
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)

    def children(self):
        return (self.lhs, self.rhs)

    def with_children(self, children):
        lhs, rhs = children
        return dataclasses.replace(self, lhs=lhs, rhs=rhs)

    def __str__(self) -> str:
        return f"({self.lhs} {self._word}[{self.a},{self.b}] {self.rhs})"


@dataclasses.dataclass(frozen=True)
class Eventually(_Unary):
    child: Formula
    a: int
    b: int
    _word = "eventually"


@dataclasses.dataclass(frozen=True)
class Always(_Unary):
    child: Formula
    a: int
    b: int
    _word = "always"


@dataclasses.dataclass(frozen=True)
class Once(_Unary):
    child: Formula
    a: int
    b: int
    _word = "once"


@dataclasses.dataclass(frozen=True)
class Historically(_Unary):
    child: Formula
    a: int
    b: int
    _word = "historically"


@dataclasses.dataclass(frozen=True)
class Until(_Binary):
    lhs: Formula
    rhs: Formula
    a: int
    b: int
    _word = "until"


@dataclasses.dataclass(frozen=True)
class Since(_Binary):
    lhs: Formula
    rhs: Formula
    a: int
    b: int
    _word = "since"


_TEXT_PARSER: list = []
"""The parser for formulas given as text, registered by :mod:`jaxstl.parser` when it is
imported (the package's ``__init__`` does), so that this module, which the parser builds
on, never imports it."""


def register_text_parser(parse: Callable[[str], "Formula"]) -> None:
    _TEXT_PARSER[:] = [parse]


def as_formula(x: FormulaLike) -> Formula:
    if isinstance(x, Formula):
        return x
    if isinstance(x, str):
        if not _TEXT_PARSER:
            raise RuntimeError("no text parser registered: import jaxstl (or jaxstl.parser)")
        return _TEXT_PARSER[0](x)
    raise TypeError(f"expected an STL formula or its text, got {type(x).__name__} {x!r}")


def _formula_names(phi: Formula) -> Iterator[str]:
    for node in phi.walk():
        if isinstance(node, Predicate):
            yield from _expr_names(node.lhs)
            yield from _expr_names(node.rhs)


def fold(phi: Formula, rules: Mapping[type, Callable], what: str = "formula"):
    """Evaluate ``phi`` bottom-up: a node's value is ``rule(node, *values of its
    children)`` (children in ``children()`` order, so post-order), where ``rule`` is the
    entry of ``rules`` for the node's class or its nearest base class (``_Unary`` covers
    the four windows, ``Formula`` every node). The one recursion that every reader of a
    formula shares: the horizon, ``transform`` (``to_past``, AGM's normalisation), the
    offline robustness, the online step, the host monitor's compiler and the infinity
    analysis; each is a table of small rules. A node without a rule raises TypeError
    naming it and ``what`` the table is for."""
    values = [fold(c, rules, what) for c in phi.children()]
    for cls in type(phi).__mro__:
        rule = rules.get(cls)
        if rule is not None:
            return rule(phi, *values)
    raise TypeError(f"not a {what} node: {phi!r}")


_HORIZON_RULES = {
    _Unary: lambda node, child: node.b + child,
    _Binary: lambda node, lhs, rhs: node.b + max(lhs, rhs),
    Formula: lambda node, *children: max(children, default=0),
}


def _horizon(phi: Formula) -> int:
    return fold(phi, _HORIZON_RULES)


def transform(phi: FormulaLike, rewrite: Callable[[Formula], Formula]) -> Formula:
    """Rebuild ``phi`` bottom-up: every node, its children already transformed, goes
    through ``rewrite`` (which returns it, or what replaces it): the :func:`fold` whose
    values are formulas (``to_past``, AGM's normalisation)."""
    return fold(as_formula(phi), {Formula: lambda node, *children: rewrite(
        node.with_children(children) if children else node)})


def _past_twin(node: Formula) -> Formula:
    if isinstance(node, Eventually):
        return Once(node.child, node.a, node.b)
    if isinstance(node, Always):
        return Historically(node.child, node.a, node.b)
    if isinstance(node, Until):
        return Since(node.lhs, node.rhs, node.a, node.b)
    return node


def to_past(phi: FormulaLike) -> Formula:
    """``phi`` with every future operator replaced by its past twin (docs/semantics.md §5)."""
    return transform(phi, _past_twin)


def _shifted(pred: "Predicate", margin: float) -> "Predicate":
    """``pred`` with its threshold moved ``margin`` towards the stricter side (the looser,
    for a negative ``margin``): ``lhs > rhs`` as ``lhs > rhs + margin``, ``lhs < rhs`` as
    ``lhs < rhs - margin``; a constant threshold stays one constant."""
    by = margin if pred.op in (">", ">=") else -margin
    if isinstance(pred.rhs, Const):   # rounded to 12 digits: 0.4 - 0.05 reads 0.35
        rhs = Const(float(f"{pred.rhs.value + by:.12g}"))
    else:
        rhs = BinOp("+" if by >= 0 else "-", pred.rhs, Const(abs(by)))
    return dataclasses.replace(pred, rhs=rhs)


def _signed_rules(rewrite_predicate: Callable) -> dict:
    """A :func:`fold` table whose node values are functions of a signed parameter ``p``
    (a margin, a break weight) and return the rewritten node: every predicate becomes
    ``rewrite_predicate(node, p)``, while a negation, and an implication's premise, hand
    their children ``-p``, since there the formula's robustness is the child's negated. So
    every predicate is rewritten on the side that the whole formula's robustness reads."""
    return {
        Predicate: lambda node: lambda p: rewrite_predicate(node, p),
        Not: lambda node, child: lambda p: Not(child(-p)),
        Implies: lambda node, lhs, rhs: lambda p: Implies(lhs(-p), rhs(p)),
        Formula: lambda node, *children: lambda p: (
            node.with_children(tuple(c(p) for c in children)) if children else node),
    }


# The margin each predicate moves by: the opposite one under a negation or in a premise, so
# that every predicate moves the way that lowers the whole formula's robustness.
_TIGHTEN_RULES = _signed_rules(_shifted)


def tightened(phi: FormulaLike, margin: float) -> Formula:
    """``phi`` made stricter by ``margin``, in its signals' units: every predicate's
    threshold moves ``margin`` towards its strict side (``z < 1`` becomes ``z < 1 - margin``,
    ``v > 0.5`` becomes ``v > 0.5 + margin``), and one under a negation or in an
    implication's premise moves as far the other way. The classical robustness of the
    result is then exactly ``rho(phi) - margin`` at every step, as ``min``, ``max`` and every
    window commute with a shift and a negation flips its sign; so a signal satisfies the
    tightened spec just where it satisfies ``phi`` with ``margin`` to spare. What a trainer's
    ``spec_margin`` rewards (docs/training.md)."""
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) \
            or not math.isfinite(margin):
        raise ValueError(f"a margin must be a finite number, got {margin!r}")
    return fold(as_formula(phi), _TIGHTEN_RULES, "tightening")(float(margin))


MAX_BREAK_WEIGHT = 1e6
"""The largest break weight: float32's rounding of ``g`` (below) keeps every sign for
weights up to about 2^24; 10^6 leaves a factor of 16 to spare."""


def check_break_weight(weight) -> None:
    """Refuse a break weight (:func:`break_weighted`'s) outside (0, ``MAX_BREAK_WEIGHT``],
    naming it."""
    if isinstance(weight, bool) or not isinstance(weight, (int, float)) \
            or not 0 < weight <= MAX_BREAK_WEIGHT:
        raise ValueError(f"a break weight must be a number in (0, {MAX_BREAK_WEIGHT:g}], "
                         f"got {weight!r}")


def _break_weighted(pred: "Predicate", weight: float) -> "Predicate":
    """``pred`` as ``g(r) > 0``, with ``r`` its robustness (``lhs - rhs`` for ``>``, ``rhs -
    lhs`` for ``<``) and ``g(r) = r`` where ``r >= 0`` and ``weight * r`` where ``r < 0``,
    written with ``abs`` as ``(1 + w)/2 r - (w - 1)/2 |r|`` (in float32 the two terms
    round to within about ``w`` ulps of ``g``, never across 0 for ``w`` up to
    ``MAX_BREAK_WEIGHT``). A negative ``weight`` stands for the mirror image under a
    negation: ``|w| r`` where ``r > 0``, ``r`` where ``r <= 0`` (``(1 + |w|)/2 r + (|w| -
    1)/2 |r|``). A non-strict comparison stays non-strict."""
    high = pred.op in (">", ">=")
    r = BinOp("-", pred.lhs, pred.rhs) if high else BinOp("-", pred.rhs, pred.lhs)
    w = abs(weight)
    bend = (1.0 - w) / 2.0 if weight > 0 else (w - 1.0) / 2.0   # the |r| term's coefficient
    g = BinOp("+" if bend >= 0 else "-", BinOp("*", Const((1.0 + w) / 2.0), r),
              BinOp("*", Const(abs(bend)), Abs(r)))
    return Predicate(g, ">=" if pred.op in (">=", "<=") else ">", Const(0.0))


# The weight's sign says which side of a predicate is the whole formula's break: under a
# negation or in a premise, the predicate's room to spare is.
_BREAK_WEIGHT_RULES = _signed_rules(_break_weighted)


def break_weighted(phi: FormulaLike, weight: float) -> Formula:
    """``phi`` whose breaks count ``weight`` times: every predicate's robustness ``r`` is
    read as ``weight * r`` where it is negative and as ``r`` where it is not (mirrored under
    a negation or in an implication's premise). The map is increasing and keeps every
    sign, so it commutes with ``min``, ``max`` and every window: the classical robustness of
    the result is exactly ``rho(phi)`` where that is >= 0 and ``weight * rho(phi)`` where it
    is negative, and a signal satisfies the result just where it satisfies ``phi``. What a
    trainer's ``safety_break_weight`` does to the reward's safety part (docs/training.md).
    ``weight`` must lie in (0, ``MAX_BREAK_WEIGHT``]; 1 returns ``phi`` unchanged."""
    check_break_weight(weight)
    phi = as_formula(phi)
    if weight == 1:
        return phi
    return fold(phi, _BREAK_WEIGHT_RULES, "break weighting")(float(weight))


# --------------------------------------------------------------------------
# The builder: ``F.signal("v") > 0.5``, ``F.eventually(phi, 0, 15)``, ...
# --------------------------------------------------------------------------

class _Builder:
    """Builds the same trees as :func:`jaxstl.parse` from Python.

    >>> from jaxstl import F
    >>> v, z = F.signals("v", "z")
    >>> phi = F.eventually(v > 0.5, 0, 15) & F.always(z > 0.7, 0, 20)
    """

    true = TrueF()
    false = FalseF()

    @staticmethod
    def signal(name: str) -> Var:
        return Var(name)

    @staticmethod
    def signals(*names: str) -> tuple[Var, ...]:
        return tuple(Var(n) for n in names)

    @staticmethod
    def const(value: float) -> Const:
        return Const(value)

    @staticmethod
    def abs(expr: ExprLike) -> Abs:
        return Abs(as_expr(expr))

    @staticmethod
    def all_of(*phis: FormulaLike) -> Formula:
        return phis[0] if len(phis) == 1 else And(tuple(phis))

    @staticmethod
    def any_of(*phis: FormulaLike) -> Formula:
        return phis[0] if len(phis) == 1 else Or(tuple(phis))

    @staticmethod
    def implies(phi: FormulaLike, psi: FormulaLike) -> Implies:
        return Implies(phi, psi)

    @staticmethod
    def eventually(phi: FormulaLike, a: int, b: int) -> Eventually:
        return Eventually(phi, a, b)

    @staticmethod
    def always(phi: FormulaLike, a: int, b: int) -> Always:
        return Always(phi, a, b)

    @staticmethod
    def once(phi: FormulaLike, a: int, b: int) -> Once:
        return Once(phi, a, b)

    @staticmethod
    def historically(phi: FormulaLike, a: int, b: int) -> Historically:
        return Historically(phi, a, b)

    @staticmethod
    def until(phi: FormulaLike, psi: FormulaLike, a: int, b: int) -> Until:
        return Until(phi, psi, a, b)

    @staticmethod
    def since(phi: FormulaLike, psi: FormulaLike, a: int, b: int) -> Since:
        return Since(phi, psi, a, b)


F = _Builder()
