"""The grammar of docs/semantics.md §2: precedence, flattening, the builder, round trips, every error."""

import pytest
from hypothesis import given, settings

import jaxstl
from jaxstl import F, ParseError, parse
from jaxstl import syntax as S
from tests.strategies import formulas

x, y, z = S.Var("x"), S.Var("y"), S.Var("z")
px, py, pz = S.Predicate(x, ">", 0.0), S.Predicate(y, ">", 0.0), S.Predicate(z, ">", 0.0)


def test_paper_hopper_spec_is_a_top_level_conjunction():
    phi = parse("eventually[0,15](v > 0.5) and always[0,20]((z > 0.7) and (abs(a) < 1))")
    assert isinstance(phi, S.And) and len(phi.children_) == 2
    ev, al = phi.children_
    assert ev == S.Eventually(S.Predicate(S.Var("v"), ">", 0.5), 0, 15)
    assert al == S.Always(S.And((S.Predicate(S.Var("z"), ">", 0.7),
                                 S.Predicate(S.Abs(S.Var("a")), "<", 1.0))), 0, 20)
    assert phi.signals == ("a", "v", "z")
    assert phi.horizon == 20


@pytest.mark.parametrize("text, expected", [
    ("x > 0 and y > 0 or z > 0", S.Or((S.And((px, py)), pz))),
    ("x > 0 or y > 0 and z > 0", S.Or((px, S.And((py, pz))))),
    ("x > 0 implies y > 0 implies z > 0", S.Implies(px, S.Implies(py, pz))),
    ("x > 0 or y > 0 implies z > 0", S.Implies(S.Or((px, py)), pz)),
    ("x > 0 and y > 0 until[0,3] z > 0", S.And((px, S.Until(py, pz, 0, 3)))),
    ("x > 0 until[0,3] y > 0 until[1,2] z > 0", S.Until(S.Until(px, py, 0, 3), pz, 1, 2)),
    ("not x > 0 and y > 0", S.And((S.Not(px), py))),
    ("not not x > 0", S.Not(S.Not(px))),
    ("eventually[0,5] x > 0 and y > 0", S.And((S.Eventually(px, 0, 5), py))),
    ("always[1:4] not x > 0", S.Always(S.Not(px), 1, 4)),
    ("once[0,2] historically[0,3] x > 0", S.Once(S.Historically(px, 0, 3), 0, 2)),
    ("x > 0 since[2,5] y > 0", S.Since(px, py, 2, 5)),
    ("(x > 0)", px),
    ("((x > 0))", px),
    ("true and x > 0", S.And((S.TrueF(), px))),
    ("false", S.FalseF()),
])
def test_precedence(text, expected):
    assert parse(text) == expected


@pytest.mark.parametrize("text", [
    "x > 0 and y > 0 and z > 0",
    "(x > 0 and y > 0) and z > 0",
    "x > 0 and (y > 0 and z > 0)",
    "((x > 0) and ((y > 0) and (z > 0)))",
])
def test_nested_conjunctions_flatten(text):
    assert parse(text) == S.And((px, py, pz))


def test_builder_flattens_the_same_way():
    assert (px & (py & pz)) == S.And((px, py, pz))
    assert ((px | py) | pz) == S.Or((px, py, pz))
    assert (px & (py | pz)) == S.And((px, S.Or((py, pz))))


def test_builder_builds_the_parsers_trees():
    v, z_, a = F.signals("v", "z", "a")
    built = F.eventually(v > 0.5, 0, 15) & F.always((z_ > 0.7) & (abs(a) < 1), 0, 20)
    assert built == parse("eventually[0,15](v > 0.5) and always[0,20]((z > 0.7) and (abs(a) < 1))")
    assert (~(v > 0) >> F.once(v < 1, 0, 2)) == parse("not (v > 0) implies once[0,2](v < 1)")
    assert F.until(v > 0, "z > 1", 0, 4) == parse("(v > 0) until[0,4] (z > 1)")
    assert F.since(v > 0, z_ <= 1, 0, 4) == parse("v > 0 since[0,4] z <= 1")
    assert (2 * v - a / 3 >= -1) == parse("2 * v - a / 3 >= -1")
    assert F.all_of(v > 0) == (v > 0)
    assert F.any_of(v > 0, "a < 2") == parse("v > 0 or a < 2")


@pytest.mark.parametrize("text, expected", [
    ("x > 3", S.Predicate(x, ">", 3.0)),
    ("x > 0.5", S.Predicate(x, ">", 0.5)),
    ("x > .5", S.Predicate(x, ">", 0.5)),
    ("x > 1e-3", S.Predicate(x, ">", 1e-3)),
    ("x > 2.5E+2", S.Predicate(x, ">", 250.0)),
    ("x > -1", S.Predicate(x, ">", -1.0)),
    ("1 - x * 2 <= y / 4 + 3", S.Predicate(S.BinOp("-", S.Const(1), S.BinOp("*", x, S.Const(2))),
                                            "<=", S.BinOp("+", S.BinOp("/", y, S.Const(4)),
                                                          S.Const(3)))),
    ("x - y - z > 0", S.Predicate(S.BinOp("-", S.BinOp("-", x, y), z), ">", 0.0)),
    ("(x + 1) * 2 > 0", S.Predicate(S.BinOp("*", S.BinOp("+", x, S.Const(1)), S.Const(2)),
                                    ">", 0.0)),
    ("abs(x - 0.6) < 0.4", S.Predicate(S.Abs(S.BinOp("-", x, S.Const(0.6))), "<", 0.4)),
    ("-x >= 0", S.Predicate(S.Neg(x), ">=", 0.0)),
    ("x_1 > 0", S.Predicate(S.Var("x_1"), ">", 0.0)),
])
def test_expressions_and_numbers(text, expected):
    assert parse(text) == expected


def test_horizon_and_signals():
    assert parse("x > 0").horizon == 0
    assert parse("once[0,5] x > 0").horizon == 5
    assert parse("eventually[2,7] always[0,3] x > 0").horizon == 10
    assert parse("(always[0,4] x > 0) until[1,6] (y > 0)").horizon == 10
    assert parse("eventually[0,3] x > 0 or historically[0,9] y > 0").horizon == 9
    assert parse("abs(b - a) > c and a > 0").signals == ("a", "b", "c")
    assert parse("true").signals == ()


def test_fold_is_post_order_by_nearest_base_class_and_names_a_missing_rule():
    """The one traversal every reader of a formula shares (jaxstl.syntax.fold)."""
    phi = parse("(x > 0 since[1,3] y > 0) and not once[0,2] z > 0")
    order = S.fold(phi, {S.Formula: lambda node, *kids: [n for k in kids for n in k]
                         + [type(node).__name__]})
    assert order == ["Predicate", "Predicate", "Since", "Predicate", "Once", "Not", "And"]
    # a rule for a base class covers its subclasses; the nearest class wins
    depth = {S._Unary: lambda node, child: child + 1, S.Once: lambda node, child: child + 10,
             S.Formula: lambda node, *kids: max(kids, default=0)}
    assert S.fold(parse("always[0,1] once[0,1] eventually[0,1] x > 0"), depth) == 12
    with pytest.raises(TypeError, match="not a past formula node: .*Eventually"):
        S.fold(parse("eventually[0,1] x > 0"), {S.Predicate: lambda node: 0}, "past formula")


def test_parse_accepts_formula_objects():
    phi = parse("x > 0")
    assert parse(phi) is phi
    with pytest.raises(TypeError):
        parse(3)


@settings(max_examples=150, deadline=None)
@given(phi=formulas(constants=True, max_leaves=8))
def test_printing_round_trips(phi):
    assert parse(str(phi)) == phi
    assert hash(parse(str(phi))) == hash(phi)


def test_to_past_replaces_future_operators():
    phi = parse("eventually[0,3](x > 0) and always[1,2](y > 0 until[0,4] z > 0)")
    past = "once[0,3](x > 0) and historically[1,2](y > 0 since[0,4] z > 0)"
    assert jaxstl.to_past(phi) == parse(past)
    assert jaxstl.to_past(phi).is_past and not phi.is_past


# ------------------------------------------------------------------------------- errors
@pytest.mark.parametrize("text, position, message", [
    ("", 0, "empty formula"),
    ("   ", 3, "empty formula"),
    ("x > ", 4, "expected a number"),
    ("(x > 0", 6, "')'"),
    ("x > 0)", 5, "unexpected ')'"),
    ("((x > 0) and y > 0", 18, "')'"),
    ("eventually[0,5] (x > 0", 22, "')'"),
    ("eventually[5,2] x > 0", 13, "upper bound must be >="),
    ("eventually[-1,2] x > 0", 11, "non-negative"),
    ("eventually[0,2.5] x > 0", 13, "integer"),
    ("eventually[0.0,2] x > 0", 11, "integer"),
    ("eventually[0 2] x > 0", 13, "',' or ':'"),
    ("eventually x > 0", 0, "unbounded"),
    ("always(x > 0)", 0, "unbounded"),
    ("x > 0 until y > 0", 6, "unbounded"),
    ("F[0,5] x > 0", 0, "RTAMT"),
    ("G[0,5](x > 0)", 0, "RTAMT"),
    ("x > 0 U[0,5] y > 0", 6, "RTAMT"),
    ("O[0,1] x > 0", 0, "RTAMT"),
    ("H[0,1] x > 0", 0, "RTAMT"),
    ("x > 0 S[0,1] y > 0", 6, "RTAMT"),
    ("x > 0 & y > 0", 6, "write 'and'"),
    ("x > 0 | y > 0", 6, "write 'or'"),
    ("!(x > 0)", 0, "write 'not'"),
    ("x > 0 -> y > 0", 6, "write 'implies'"),
    ("x == 0", 2, "'=='"),
    ("x != 0", 2, "'!='"),
    ("prev x > 0", 0, "RTAMT"),
    ("next(x) > 0", 0, "RTAMT"),
    ("sin(x) > 0", 0, "unknown function 'sin'"),
    ("x > 0 y > 0", 6, "after a complete formula"),
    ("x > 0 and", 9, "end of the formula"),
    ("x", 1, "comparison"),
    ("0 < x < 1", 6, "do not chain"),
    ("x > 0 and and y > 0", 10, "keyword 'and'"),
    ("abs x > 0", 4, "'(' after abs"),
    ("x > 1e999", 4, "overflows"),
    ("x > 0 $", 6, "unexpected character '$'"),
    ("eventually[0,3] > 1", 16, "expected"),
])
def test_parse_errors_name_the_position(text, position, message):
    with pytest.raises(ParseError) as info:
        parse(text)
    err = info.value
    assert message in str(err)
    assert err.position == position, str(err)
    # the caret line points at the position
    lines = str(err).splitlines()
    assert lines[-2] == "  " + text
    assert lines[-1] == "  " + " " * position + "^"
    assert isinstance(err, ValueError)


def test_builder_rejects_bad_windows_and_values():
    with pytest.raises(ValueError, match="upper bound"):
        F.eventually("x > 0", 3, 1)
    with pytest.raises(ValueError, match="non-negative"):
        F.always("x > 0", -1, 1)
    with pytest.raises(ValueError, match="integer"):
        F.once("x > 0", 0, 2.5)
    with pytest.raises(ValueError, match="finite"):
        S.Const(float("inf"))
    with pytest.raises(TypeError):
        S.Var("x") > [1]
    with pytest.raises(ParseError):
        F.eventually("x >", 0, 1)
