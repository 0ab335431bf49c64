"""Signal dictionaries: validation, casting, broadcasting, and predicate margins."""

from __future__ import annotations

from typing import Mapping

import jax
import jax.numpy as jnp

from jaxstl import syntax as S
from jaxstl.semantics import float_dtype

__all__ = ["prepare_signals", "predicate_margin", "state_rules"]


def prepare_signals(phi: S.Formula, signals: Mapping, *, what: str = "signals") -> dict:
    """The signals ``phi`` reads, cast to the float dtype and broadcast together.

    Raises ``KeyError`` naming a missing signal (and listing those given). Extra
    names are ignored. When ``phi`` reads no signal at all (``true``), every given
    array sets the shape.
    """
    if not isinstance(signals, Mapping):
        raise TypeError(f"{what} must be a mapping from signal names to arrays, "
                        f"got {type(signals).__name__}")
    names = phi.signals
    missing = [n for n in names if n not in signals]
    if missing:
        given = ", ".join(sorted(map(str, signals))) or "none"
        raise KeyError(f"signal {missing[0]!r} is read by the formula but missing from the "
                       f"{what} (given: {given})")
    used = names if names else tuple(signals)
    if not used:
        raise ValueError("the formula reads no signal, so at least one array must be given "
                         "to set the shape")
    dtype = float_dtype()
    arrays = []
    for n in used:
        x = signals[n]
        try:
            x = jnp.asarray(x)
        except TypeError as err:
            raise TypeError(f"signal {n!r} is not an array: {err}") from None
        if not (jnp.issubdtype(x.dtype, jnp.floating) or jnp.issubdtype(x.dtype, jnp.integer)
                or x.dtype == bool):
            raise TypeError(f"signal {n!r} has non-numeric dtype {x.dtype}")
        arrays.append(x.astype(dtype))
    try:
        arrays = jnp.broadcast_arrays(*arrays)
    except ValueError:
        shapes = ", ".join(f"{n}: {tuple(jnp.shape(signals[n]))}" for n in used)
        raise ValueError(f"the signals' shapes do not broadcast together ({shapes})") from None
    return dict(zip(used, arrays))


def _expr_value(e: S.Expr, sig: Mapping[str, jax.Array]):
    if isinstance(e, S.Const):
        return e.value
    if isinstance(e, S.Var):
        return sig[e.name]
    if isinstance(e, S.Neg):
        return -_expr_value(e.operand, sig)
    if isinstance(e, S.Abs):
        return jnp.abs(_expr_value(e.operand, sig))
    if isinstance(e, S.BinOp):
        left, right = _expr_value(e.left, sig), _expr_value(e.right, sig)
        if e.op == "+":
            return left + right
        if e.op == "-":
            return left - right
        if e.op == "*":
            return left * right
        return left / right
    raise TypeError(f"not an expression: {e!r}")


def predicate_margin(pred: S.Predicate, sig: Mapping[str, jax.Array], shape) -> jax.Array:
    """rho(pred): ``lhs - rhs`` for ``>``/``>=``, ``rhs - lhs`` for ``<``/``<=``."""
    lhs, rhs = _expr_value(pred.lhs, sig), _expr_value(pred.rhs, sig)
    margin = lhs - rhs if pred.op in (">", ">=") else rhs - lhs
    return jnp.broadcast_to(jnp.asarray(margin, float_dtype()), shape)


def state_rules(sem, sig: Mapping[str, jax.Array], shape, dtype) -> dict:
    """The :func:`jaxstl.syntax.fold` rules of the non-temporal nodes over arrays of
    ``shape``: constants, predicate margins and the Boolean connectives under ``sem``.
    The offline robustness and the online step share them and add their temporal rules."""
    return {
        S.TrueF: lambda node: jnp.full(shape, jnp.inf, dtype),
        S.FalseF: lambda node: jnp.full(shape, -jnp.inf, dtype),
        S.Predicate: lambda node: predicate_margin(node, sig, shape),
        S.Not: lambda node, child: -child,
        S.And: lambda node, *parts: sem.conj(jnp.stack(parts), axis=0),
        S.Or: lambda node, *parts: sem.disj(jnp.stack(parts), axis=0),
        S.Implies: lambda node, lhs, rhs: sem.disj(jnp.stack([-lhs, rhs]), axis=0),
    }
