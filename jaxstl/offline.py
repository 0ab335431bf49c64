"""Offline robustness over whole traces (docs/semantics.md §4).

``rho(phi, t)`` for every ``t`` at once. Each temporal operator gathers a
``[..., W, T]`` view of its child (``W`` = window length; ``until``/``since`` a
``[..., W, b+1, T]`` view for their inner conjunctions) through one static index
array, masks the samples that fall outside the trace, and aggregates along the
window axis with the semantics' masked ``conj``/``disj``; classical windows use
``lax.reduce_window`` instead, which needs no view. Work is O(T·W) (O(T·W·b) for
``until``/``since``), never O(T²).
"""

from __future__ import annotations

import functools
from typing import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from jaxstl import syntax as S
from jaxstl.parser import parse
from jaxstl.semantics import Classical, Semantics, semantics as get_semantics
from jaxstl.signals import prepare_signals, state_rules

__all__ = ["robustness"]


def _shifted(x: jax.Array, offsets: np.ndarray):
    """``x[..., t + offsets]`` for every t: values ``[..., *offsets.shape, T]`` and the
    static mask of the samples that lie inside the trace. Time stays the minor axis, so
    the aggregations below reduce over a major one (vectorised across time)."""
    T = x.shape[-1]
    idx = offsets[..., None] + np.arange(T)
    inside = (idx >= 0) & (idx < T)
    return jnp.take(x, np.clip(idx, 0, T - 1), axis=-1), inside


def _classical_window(node, child: jax.Array) -> jax.Array:
    """min/max over the window with ``lax.reduce_window``: O(T·W) without materialising
    the view. Padding with the identity (-inf for max, +inf for min) cuts the window at
    the trace's ends exactly as docs/semantics.md §4 does (an empty window gives the identity)."""
    a, b = node.a, node.b
    is_max = isinstance(node, (S.Eventually, S.Once))
    identity = -jnp.inf if is_max else jnp.inf
    T, width = child.shape[-1], b - a + 1
    pad = [(0, 0)] * (child.ndim - 1)
    if isinstance(node, (S.Eventually, S.Always)):   # t' in [t+a, t+b]
        padded = jnp.pad(child, pad + [(0, b)], constant_values=identity)[..., a:]
    else:                                            # t' in [t-b, t-a]
        padded = jnp.pad(child, pad + [(b, 0)], constant_values=identity)[..., :T + b - a]
    return jax.lax.reduce_window(padded, identity, jax.lax.max if is_max else jax.lax.min,
                                 (1,) * (child.ndim - 1) + (width,), (1,) * child.ndim, "VALID")


def _window(node, child: jax.Array, sem: Semantics) -> jax.Array:
    if isinstance(sem, Classical):
        return _classical_window(node, child)
    a, b = node.a, node.b
    future = isinstance(node, (S.Eventually, S.Always))
    offsets = np.arange(a, b + 1) if future else -np.arange(a, b + 1)
    view, inside = _shifted(child, offsets)                     # [..., W, T]
    if isinstance(node, (S.Eventually, S.Once)):
        return sem.disj(view, axis=-2, where=inside)
    return sem.conj(view, axis=-2, where=inside)


def _until_since(node, lhs: jax.Array, rhs: jax.Array, sem: Semantics) -> jax.Array:
    """disj over t' in the window of conj2(rhs(t'), conj{lhs(t'') : t'' between t and t'})."""
    a, b = node.a, node.b
    sign = 1 if isinstance(node, S.Until) else -1
    outer = np.arange(a, b + 1)        # |t' - t| for each window entry
    inner = np.arange(b + 1)           # |t'' - t| for each inner entry
    rhs_view, rhs_inside = _shifted(rhs, sign * outer)          # [..., W, T]
    lhs_view, lhs_inside = _shifted(lhs, sign * inner)          # [..., L, T]
    between = inner[None, :] <= outer[:, None]                  # [W, L]
    lhs_mask = between[:, :, None] & lhs_inside[None]           # [W, L, T]
    lhs_view = jnp.broadcast_to(lhs_view[..., None, :, :], lhs_view.shape[:-2] + lhs_mask.shape)
    lhs_conj = sem.conj(lhs_view, axis=-2, where=lhs_mask)      # [..., W, T]
    pair = sem.conj(jnp.stack([rhs_view, lhs_conj]), axis=0)    # conj2
    return sem.disj(pair, axis=-2, where=rhs_inside)


def evaluate(phi: S.Formula, sem: Semantics, sig: Mapping[str, jax.Array], shape) -> jax.Array:
    """rho(phi, t) for every t of signals already prepared to ``shape`` ([..., T])."""
    rules = {
        **state_rules(sem, sig, shape, sem_dtype(sig)),
        **{op: lambda node, child: _window(node, child, sem)
           for op in (S.Eventually, S.Always, S.Once, S.Historically)},
        **{op: lambda node, lhs, rhs: _until_since(node, lhs, rhs, sem)
           for op in (S.Until, S.Since)},
    }
    return S.fold(phi, rules)


def sem_dtype(sig: Mapping[str, jax.Array]):
    return next(iter(sig.values())).dtype


@functools.partial(jax.jit, static_argnums=(0, 1))
def _robustness(phi: S.Formula, sem: Semantics, sig: dict) -> jax.Array:
    shape = next(iter(sig.values())).shape
    return evaluate(phi, sem, sig, shape)


def robustness(phi, signals: Mapping, sem="classical") -> jax.Array:
    """Offline robustness ``rho(phi, t)`` for every ``t`` of the traces in ``signals``.

    ``phi``: a formula or its text. ``signals``: name -> array ``[..., T]`` (time last;
    arrays broadcast together, extra names ignored). ``sem``: a semantics or its name.
    Returns ``[..., T]``. Works under ``jit``, ``vmap`` and ``grad``.
    """
    phi = parse(phi)
    sem = get_semantics(sem)
    sig = prepare_signals(phi, signals)
    shape = next(iter(sig.values())).shape
    if len(shape) == 0:
        raise ValueError("signals need a time axis (the last one); got scalars")
    if shape[-1] == 0:
        raise ValueError("the traces are empty (T = 0)")
    return _robustness(phi, sem, sig)
