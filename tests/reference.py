"""Independent references for the tests: the semantics' literal formulas in 50-digit
mpmath arithmetic, and a robustness evaluator that loops over time.

Nothing here shares code with ``jaxstl``: the aggregations are docs/semantics.md §3's formulas as
written (SSS's D in the paper's pairwise form, LSE and SoftMax unshifted), so a
shifting or masking mistake in the library cannot cancel out against its reference.
"""

from __future__ import annotations

import math

import mpmath
import numpy as np

from jaxstl import syntax as S

mpmath.mp.dps = 50
INF = math.inf

DEFAULTS = {"classical": {}, "lse": {"beta": 1.0}, "softmax": {"nu": 3.0},
            "agm": {"bound": 1}, "agm-unbounded": {"bound": INF},
            "sss": {"mu": 0.3, "eta": 300.0}}


def _finite_conj(name: str, r: list, p: dict) -> float:
    r = [mpmath.mpf(x) for x in r]
    n = len(r)
    if name == "classical":
        return float(min(r))
    if name == "lse":
        beta = mpmath.mpf(p["beta"])
        return float(-mpmath.log(mpmath.fsum(mpmath.exp(-beta * x) for x in r)) / beta)
    if name == "softmax":
        nu = mpmath.mpf(p["nu"])
        m = min(r)
        if m == 0:
            return 0.0
        s = [(x - m) / m for x in r]
        if m > 0:
            w = [mpmath.exp(-nu * si) for si in s]
            return float(mpmath.fsum(x * wi for x, wi in zip(r, w)) / mpmath.fsum(w))
        w = [mpmath.exp(nu * si) for si in s]
        return float(mpmath.fsum(m * mpmath.exp(si) * wi for si, wi in zip(s, w)) / mpmath.fsum(w))
    if name in ("agm", "agm-unbounded"):
        bound = p["bound"]
        r = [min(max(x, -bound), bound) for x in r]
        if any(x <= 0 for x in r):
            return float(mpmath.fsum(min(x, 0) for x in r) / n)
        return float(mpmath.root(mpmath.fprod(1 + x for x in r), n) - 1)
    if name == "sss":
        mu, eta = mpmath.mpf(p["mu"]), mpmath.mpf(p["eta"])
        pairs = mpmath.fsum(mpmath.exp(eta * (ri - rj))
                            for i, ri in enumerate(r) for j, rj in enumerate(r) if i != j)
        d = mpmath.log(n + pairs) / eta
        return float((mpmath.fsum(r) - d * mpmath.erf(mu * d)) / n)
    raise ValueError(name)


def ref_conj(name: str, values, **params) -> float:
    """docs/semantics.md §3's conj: infinities as Boolean constants first, then the formula."""
    p = {**DEFAULTS[name], **params}
    values = [float(v) for v in values]
    if any(math.isnan(v) for v in values):
        return math.nan
    if any(v == -INF for v in values):
        return -INF
    finite = [v for v in values if v != INF]
    if not finite:
        return INF
    return _finite_conj(name, finite, p)


def ref_disj(name: str, values, **params) -> float:
    return -ref_conj(name, [-float(v) for v in values], **params)


def _expr(e: S.Expr, sig: dict, t: int) -> float:
    if isinstance(e, S.Const):
        return e.value
    if isinstance(e, S.Var):
        return float(sig[e.name][t])
    if isinstance(e, S.Neg):
        return -_expr(e.operand, sig, t)
    if isinstance(e, S.Abs):
        return abs(_expr(e.operand, sig, t))
    left, right = _expr(e.left, sig, t), _expr(e.right, sig, t)
    return {"+": left + right, "-": left - right, "*": left * right,
            "/": left / right if right != 0 else math.copysign(INF, left) * math.copysign(1, right)
            }[e.op]


def ref_rho(phi: S.Formula, sig: dict, name: str, t: int, T: int, **p) -> float:
    """rho(phi, t) by the definitions of docs/semantics.md §4, one t at a time."""
    conj = lambda vals: ref_conj(name, vals, **p)  # noqa: E731
    disj = lambda vals: ref_disj(name, vals, **p)  # noqa: E731
    rec = lambda f, u: ref_rho(f, sig, name, u, T, **p)  # noqa: E731
    if isinstance(phi, S.TrueF):
        return INF
    if isinstance(phi, S.FalseF):
        return -INF
    if isinstance(phi, S.Predicate):
        lhs, rhs = _expr(phi.lhs, sig, t), _expr(phi.rhs, sig, t)
        return lhs - rhs if phi.op in (">", ">=") else rhs - lhs
    if isinstance(phi, S.Not):
        return -rec(phi.child, t)
    if isinstance(phi, S.And):
        return conj([rec(c, t) for c in phi.children_])
    if isinstance(phi, S.Or):
        return disj([rec(c, t) for c in phi.children_])
    if isinstance(phi, S.Implies):
        return disj([-rec(phi.lhs, t), rec(phi.rhs, t)])
    if isinstance(phi, (S.Eventually, S.Always)):
        ts = [u for u in range(t + phi.a, t + phi.b + 1) if u <= T - 1]
        vals = [rec(phi.child, u) for u in ts]
        return disj(vals) if isinstance(phi, S.Eventually) else conj(vals)
    if isinstance(phi, (S.Once, S.Historically)):
        ts = [u for u in range(t - phi.b, t - phi.a + 1) if u >= 0]
        vals = [rec(phi.child, u) for u in ts]
        return disj(vals) if isinstance(phi, S.Once) else conj(vals)
    if isinstance(phi, S.Until):
        outer = [u for u in range(t + phi.a, t + phi.b + 1) if u <= T - 1]
        return disj([conj([rec(phi.rhs, u), conj([rec(phi.lhs, w) for w in range(t, u + 1)])])
                     for u in outer])
    if isinstance(phi, S.Since):
        outer = [u for u in range(t - phi.b, t - phi.a + 1) if u >= 0]
        return disj([conj([rec(phi.rhs, u), conj([rec(phi.lhs, w) for w in range(u, t + 1)])])
                     for u in outer])
    raise TypeError(phi)


def ref_trace(phi: S.Formula, sig: dict, name: str, **p) -> np.ndarray:
    T = len(next(iter(sig.values())))
    return np.array([ref_rho(phi, sig, name, t, T, **p) for t in range(T)])


def ref_boolean(phi: S.Formula, sig: dict, t: int, T: int) -> bool:
    """Boolean satisfaction (strict comparisons), for the soundness of classical robustness."""
    rec = lambda f, u: ref_boolean(f, sig, u, T)  # noqa: E731
    if isinstance(phi, S.TrueF):
        return True
    if isinstance(phi, S.FalseF):
        return False
    if isinstance(phi, S.Predicate):
        lhs, rhs = _expr(phi.lhs, sig, t), _expr(phi.rhs, sig, t)
        return lhs > rhs if phi.op in (">", ">=") else lhs < rhs
    if isinstance(phi, S.Not):
        return not rec(phi.child, t)
    if isinstance(phi, S.And):
        return all(rec(c, t) for c in phi.children_)
    if isinstance(phi, S.Or):
        return any(rec(c, t) for c in phi.children_)
    if isinstance(phi, S.Implies):
        return (not rec(phi.lhs, t)) or rec(phi.rhs, t)
    if isinstance(phi, (S.Eventually, S.Always, S.Once, S.Historically)):
        if isinstance(phi, (S.Eventually, S.Always)):
            ts = [u for u in range(t + phi.a, t + phi.b + 1) if u <= T - 1]
        else:
            ts = [u for u in range(t - phi.b, t - phi.a + 1) if u >= 0]
        vals = [rec(phi.child, u) for u in ts]
        return any(vals) if isinstance(phi, (S.Eventually, S.Once)) else all(vals)
    if isinstance(phi, S.Until):
        outer = [u for u in range(t + phi.a, t + phi.b + 1) if u <= T - 1]
        return any(rec(phi.rhs, u) and all(rec(phi.lhs, w) for w in range(t, u + 1))
                   for u in outer)
    if isinstance(phi, S.Since):
        outer = [u for u in range(t - phi.b, t - phi.a + 1) if u >= 0]
        return any(rec(phi.rhs, u) and all(rec(phi.lhs, w) for w in range(u, t + 1))
                   for u in outer)
    raise TypeError(phi)


# ---- the best-policy rule --------------------------------------------------------------------
def best_evaluation(evaluations: list, band: float) -> int:
    """The index of the evaluation the best-policy rule keeps, from its statement alone:
    each evaluation in turn is compared with the one kept so far; a higher SAT rate wins, a
    lower loses; at equal SAT, MoS more than ``band`` x |top| below the top MoS seen at
    that SAT rate (the candidate's included) loses, and between two within the band the
    larger DC wins (the kept one on equal DC)."""
    def sat(e):
        return 0.0 if e["SAT"] is None or math.isnan(e["SAT"]) else e["SAT"]

    kept, top = None, None
    for index, e in enumerate(evaluations):
        if kept is None or sat(e) > sat(evaluations[kept]):
            kept, top = index, e["MoS"]
            continue
        if sat(e) < sat(evaluations[kept]):
            continue
        top = max(top, e["MoS"])
        near = lambda x: x["MoS"] >= top - band * abs(top)  # noqa: E731
        old = evaluations[kept]
        if not near(old) or (near(e) and e["DC"] > old["DC"]):
            kept = index
    return kept
