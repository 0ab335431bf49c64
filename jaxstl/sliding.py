"""Sliding-window aggregation for the online monitor: O(1) amortised per step.

Classical, LSE, AGM and SSS conjunctions are functions of a few statistics that
combine associatively over disjoint parts of a window (a monoid): SSS needs the count,
the sum, and the max- and min-shifted exponential sums of its two log-sum-exps; LSE
the min-shifted exponential sum; AGM the sum of negative parts and of ``log1p``.
(SoftMax is not of this kind: its weights depend on the minimum of the whole set.)

The window is split along a block schedule shared by every stream: blocks of ``W``
samples, ``W`` the window length. A step combines the running aggregate of the
current block's samples (``back``) with the suffix aggregate of the previous block
that is still in the window (``front[j]``); ``front`` is recomputed once per block by
a reverse ``lax.scan`` over the block's samples (``online._suffixes``). Per-stream resets need no extra state: the samples since a reset
are always the newest ones, so they are a prefix of ``back`` (which restarts at the
reset) and a suffix ``front[j]`` with a larger ``j``.

Every statistic of an entry that does not take part is the monoid's identity, and
each combine guards the empty side with a double ``where``, so values and gradients
stay finite for finite input.
"""

from __future__ import annotations

from typing import Optional

import jax
import jax.numpy as jnp

from jaxstl.semantics import AGM, LSE, SSS, Classical, Semantics, UnboundedAGM

__all__ = ["window_monoid", "Monoid"]


def tree_where(cond, a: dict, b: dict) -> dict:
    """``jnp.where`` over two dicts of statistics with the same keys."""
    return {k: jnp.where(cond, a[k], b[k]) for k in a}


class Monoid:
    """Statistics of a conjunction over a set: ``lift`` one value, ``combine`` two
    disjoint sets, ``finalize`` into docs/semantics.md §3's conj. Stats are dicts of arrays."""

    def identity(self, shape, dtype) -> dict:
        raise NotImplementedError

    def lift(self, r: jax.Array) -> dict:
        raise NotImplementedError

    def combine(self, x: dict, y: dict) -> dict:
        raise NotImplementedError

    def finalize(self, s: dict) -> jax.Array:
        raise NotImplementedError


class _MinMonoid(Monoid):
    """Classical: min is already docs/semantics.md §3's conj (+inf identity, -inf absorbs, NaN spreads)."""

    def identity(self, shape, dtype):
        return {"min": jnp.full(shape, jnp.inf, dtype)}

    def lift(self, r):
        return {"min": r}

    def combine(self, x, y):
        return {"min": jnp.minimum(x["min"], y["min"])}

    def finalize(self, s):
        return s["min"]


class _Guarded(Monoid):
    """Infinities and NaN first (docs/semantics.md §3), then a semantics' finite statistics.

    ``n`` counts finite entries, ``neg_inf`` and ``nan`` flag entries that decide the
    result. Subclasses define ``_lift``, ``_combine`` (both sides non-empty is not
    assumed: ``nx``/``ny`` give the counts) and ``_finalize`` over finite entries.
    """

    fields: tuple = ()

    def identity(self, shape, dtype):
        out = {f: jnp.zeros(shape, dtype) for f in self.fields}
        out.update(n=jnp.zeros(shape, dtype), neg_inf=jnp.zeros(shape, bool),
                   nan=jnp.zeros(shape, bool))
        return out

    def lift(self, r):
        finite = jnp.isfinite(r)
        lifted = self._lift(jnp.where(finite, r, 0.0))
        empty = self.identity(r.shape, r.dtype)
        out = {f: jnp.where(finite, lifted[f], empty[f]) for f in self.fields}
        out.update(n=finite.astype(r.dtype), neg_inf=r == -jnp.inf, nan=jnp.isnan(r))
        return out

    def combine(self, x, y):
        nx, ny = x["n"], y["n"]
        merged = self._combine(x, y, nx, ny)
        # an empty side contributes nothing: take the other side as it is
        out = tree_where(nx == 0, {f: y[f] for f in self.fields},
                    tree_where(ny == 0, {f: x[f] for f in self.fields}, merged))
        out.update(n=nx + ny, neg_inf=x["neg_inf"] | y["neg_inf"], nan=x["nan"] | y["nan"])
        return out

    def finalize(self, s):
        n = s["n"]
        value = self._finalize(s, jnp.maximum(n, 1.0))
        out = jnp.where(n == 0, jnp.inf, value)
        out = jnp.where(s["neg_inf"], -jnp.inf, out)
        return jnp.where(s["nan"], jnp.nan, out)


def _merge_shifted(sx, shift_x, sy, shift_y, nx, ny, scale, use_max: bool):
    """Merge two exponential sums ``sum exp(scale (r - shift))`` onto a common shift (the
    max for ``scale > 0``, the min for ``scale < 0``), so every exponent stays <= 0."""
    shift = jnp.maximum(shift_x, shift_y) if use_max else jnp.minimum(shift_x, shift_y)
    dx = jnp.where((nx == 0) | (ny == 0), 0.0, shift_x - shift)
    dy = jnp.where((nx == 0) | (ny == 0), 0.0, shift_y - shift)
    return sx * jnp.exp(scale * dx) + sy * jnp.exp(scale * dy), shift


class _LSEMonoid(_Guarded):
    fields = ("low", "s_low")

    def __init__(self, beta: float):
        self.beta = beta

    def _lift(self, r):
        return {"low": r, "s_low": jnp.ones_like(r)}

    def _combine(self, x, y, nx, ny):
        s, low = _merge_shifted(x["s_low"], x["low"], y["s_low"], y["low"], nx, ny,
                                -self.beta, use_max=False)
        return {"low": low, "s_low": s}

    def _finalize(self, s, n):
        return s["low"] - jnp.log(jnp.where(s["s_low"] > 0, s["s_low"], 1.0)) / self.beta


class _SSSMonoid(_Guarded):
    fields = ("total", "high", "s_high", "low", "s_low")

    def __init__(self, mu: float, eta: float):
        self.mu, self.eta = mu, eta

    def _lift(self, r):
        one = jnp.ones_like(r)
        return {"total": r, "high": r, "s_high": one, "low": r, "s_low": one}

    def _combine(self, x, y, nx, ny):
        s_high, high = _merge_shifted(x["s_high"], x["high"], y["s_high"], y["high"], nx, ny,
                                      self.eta, use_max=True)
        s_low, low = _merge_shifted(x["s_low"], x["low"], y["s_low"], y["low"], nx, ny,
                                    -self.eta, use_max=False)
        return {"total": x["total"] + y["total"], "high": high, "s_high": s_high,
                "low": low, "s_low": s_low}

    def _finalize(self, s, n):
        safe_log = lambda v: jnp.log(jnp.where(v > 0, v, 1.0))  # noqa: E731
        spread = (s["high"] - s["low"]) + (safe_log(s["s_high"]) + safe_log(s["s_low"])) / self.eta
        return (s["total"] - spread * jax.scipy.special.erf(self.mu * spread)) / n


class _AGMMonoid(_Guarded):
    fields = ("low", "negative", "log_positive")

    def __init__(self, bound: float):
        self.bound = bound  # AGM's clip, [-bound, bound]

    def _lift(self, r):
        r = jnp.clip(r, -self.bound, self.bound)
        return {"low": r, "negative": jnp.minimum(r, 0.0),
                "log_positive": jnp.log1p(jnp.where(r > 0, r, 0.0))}

    def _combine(self, x, y, nx, ny):
        return {"low": jnp.minimum(x["low"], y["low"]),
                "negative": x["negative"] + y["negative"],
                "log_positive": x["log_positive"] + y["log_positive"]}

    def _finalize(self, s, n):
        value = jnp.where(s["low"] <= 0, s["negative"] / n, jnp.expm1(s["log_positive"] / n))
        return jnp.where(n == 1, s["low"], value)  # one entry gives itself (clipped)


def window_monoid(sem: Semantics) -> Optional[Monoid]:
    """The sliding-window monoid of ``sem``'s conj, or None (SoftMax, and the paper's code's
    variants, whose windows go through ``sem.conj``/``sem.disj`` on a ring: by exact type,
    so that a subclass that changes the formula never inherits its parent's monoid)."""
    kind = type(sem)
    if kind is Classical:
        return _MinMonoid()
    if kind is LSE:
        return _LSEMonoid(sem.beta)
    if kind is SSS:
        return _SSSMonoid(sem.mu, sem.eta)
    if kind in (AGM, UnboundedAGM):
        return _AGMMonoid(sem.bound)
    return None
