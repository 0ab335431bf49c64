"""Classical semantics against RTAMT's online discrete-time monitor, an independent
implementation, on random past-time formulas whose windows start at 0.

Two RTAMT conventions shape the comparison (docs/semantics.md §4):
- RTAMT's ``since`` leaves t' out of the left operand's window; ours keeps it, so our
  ``phi since[0,b] psi`` is compared with RTAMT's ``phi since[0,b] (phi and psi)``;
- RTAMT shares textually equal stateful sub-formulas and then steps them twice, so the
  left operand of ``since`` is kept free of temporal operators and formulas with two equal
  temporal sub-formulas are skipped.
"""

import math

import numpy as np
from hypothesis import HealthCheck, assume, given, settings, strategies as st

from jaxstl import Monitor
from jaxstl import syntax as S
from tests.strategies import SIGNALS, formulas, predicates, traces

import rtamt  # noqa: E402  (a declared test dependency: missing, the suite fails, not skips)


def to_rtamt(phi: S.Formula) -> str:
    """RTAMT text for a past formula, fully parenthesised (RTAMT's precedence differs)."""
    if isinstance(phi, S.Predicate):
        return f"({expr_text(phi.lhs)} {phi.op} {expr_text(phi.rhs)})"
    if isinstance(phi, S.Not):
        return f"(not {to_rtamt(phi.child)})"
    if isinstance(phi, (S.And, S.Or)):
        word = " and " if isinstance(phi, S.And) else " or "
        return "(" + word.join(to_rtamt(c) for c in phi.children_) + ")"
    if isinstance(phi, S.Implies):
        return f"({to_rtamt(phi.lhs)} implies {to_rtamt(phi.rhs)})"
    if isinstance(phi, (S.Once, S.Historically)):
        word = "once" if isinstance(phi, S.Once) else "historically"
        return f"({word}[{phi.a}:{phi.b}] {to_rtamt(phi.child)})"
    if isinstance(phi, S.Since):
        lhs = to_rtamt(phi.lhs)
        return f"({lhs} since[{phi.a}:{phi.b}] ({lhs} and {to_rtamt(phi.rhs)}))"
    raise TypeError(phi)


def expr_text(e: S.Expr) -> str:
    if isinstance(e, S.Const):
        return repr(e.value)
    if isinstance(e, S.Var):
        return e.name
    if isinstance(e, S.Abs):
        return f"abs({expr_text(e.operand)})"
    if isinstance(e, S.Neg):
        return f"(0 - {expr_text(e.operand)})"
    return f"({expr_text(e.left)} {e.op} {expr_text(e.right)})"


def rtamt_online(phi: S.Formula, sig: dict) -> np.ndarray:
    spec = rtamt.StlDiscreteTimeSpecification()
    for name in SIGNALS:
        spec.declare_var(name, "float")
    spec.spec = to_rtamt(phi)
    spec.parse()
    T = len(next(iter(sig.values())))
    return np.array([spec.update(t, [(n, float(sig[n][t])) for n in SIGNALS]) for t in range(T)])


def _since_lhs_is_atemporal(phi: S.Formula) -> bool:
    return all(not isinstance(n, S.Since) or not any(
        isinstance(m, (S.Once, S.Historically, S.Since)) for m in n.lhs.walk())
        for n in phi.walk())


def _no_repeated_temporal_subformula(phi: S.Formula) -> bool:
    # `since` is printed with its lhs twice, which is fine (atemporal); everything else
    # stateful must be textually unique.
    texts = [to_rtamt(n) for n in phi.walk() if isinstance(n, (S.Once, S.Historically, S.Since))]
    return len(texts) == len(set(texts))


past_formulas = formulas(past_only=True, a_zero=True, max_b=4, max_leaves=6).filter(
    _since_lhs_is_atemporal)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.filter_too_much])
@given(phi=past_formulas, sig=traces(12))
def test_classical_online_matches_rtamt(phi, sig):
    assume(_no_repeated_temporal_subformula(phi))
    ours = np.asarray(Monitor(phi, "classical").run(sig), np.float64)
    theirs = rtamt_online(phi, sig)
    np.testing.assert_allclose(ours, theirs, rtol=1e-5, atol=1e-5, err_msg=to_rtamt(phi))


def test_paper_hopper_spec_in_past_form_matches_rtamt():
    spec = S.And((S.Once(S.Predicate(S.Var("x"), ">", 0.5), 0, 15),
                  S.Historically(S.And((S.Predicate(S.Var("y"), ">", 0.7),
                                        S.Predicate(S.Abs(S.Var("x")), "<", 1.0))), 0, 20)))
    rng = np.random.default_rng(7)
    sig = {"x": rng.uniform(-1.5, 1.5, 60).astype(np.float32),
           "y": rng.uniform(0.3, 1.5, 60).astype(np.float32)}
    np.testing.assert_allclose(Monitor(spec, "classical").run(sig), rtamt_online(spec, sig),
                               rtol=1e-6, atol=1e-6)


@settings(max_examples=20, deadline=None)
@given(lhs=predicates(), rhs=predicates(), b=st.integers(0, 5), sig=traces(10))
def test_since_with_rtamts_left_exclusive_window(lhs, rhs, b, sig):
    # The conversion the module docstring describes, isolated: ours == RTAMT's rewrite.
    phi = S.Since(lhs, rhs, 0, b)
    np.testing.assert_allclose(Monitor(phi).run(sig), rtamt_online(phi, sig), rtol=1e-5,
                               atol=1e-5)
    assert math.isfinite(float(Monitor(phi).run(sig)[0]))
