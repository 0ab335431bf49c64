"""The five quantitative semantics as masked n-ary aggregations (SPEC §3).

Every semantics is a pair ``conj`` / ``disj`` with ``disj(r) = -conj(-r)``. The
mathematics lives in small unbatched functions over one vector (``_aggregate``),
written so that every intermediate is finite for finite input: the public
``conj``/``disj`` handle the infinities first (``+inf`` entries dropped, a ``-inf``
entry gives ``-inf``, the empty set gives ``+inf``), replace every entry that does
not take part by a safe in-range value (the double-``where`` idiom, so that no
``0 * inf`` reaches a backward pass), and batch with ``jnp.vectorize``.

A NaN entry that takes part makes the result NaN: a broken signal should be seen,
not silently aggregated away.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import ClassVar, Optional

import chex
import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["Semantics", "Classical", "LSE", "SoftMax", "AGM", "SSS", "semantics", "SEMANTICS",
           "float_dtype"]


def float_dtype():
    """float32, or float64 when ``jax_enable_x64`` is on."""
    return jax.dtypes.canonicalize_dtype(jnp.float64)


def _masked_min(r: chex.Array, mask: chex.Array) -> chex.Array:
    """min over the masked entries; 0 when there are none (a safe placeholder)."""
    return jnp.where(jnp.any(mask), jnp.min(jnp.where(mask, r, jnp.inf)), 0.0).astype(r.dtype)


def _masked_max(r: chex.Array, mask: chex.Array) -> chex.Array:
    return jnp.where(jnp.any(mask), jnp.max(jnp.where(mask, r, -jnp.inf)), 0.0).astype(r.dtype)


def _log_masked_sum_exp_nonpos(z: chex.Array, mask: chex.Array) -> chex.Array:
    """log sum over the mask of exp(z), for z <= 0 with at least one z = 0 in the mask."""
    total = jnp.sum(jnp.where(mask, jnp.exp(z), 0.0))
    return jnp.log(jnp.where(total > 0, total, 1.0))


def _underflow_exponent(dtype) -> float:
    """-log of the smallest positive subnormal: exp(-x) is exactly 0 beyond it."""
    return float(-np.log(np.finfo(dtype).smallest_subnormal)) + 1.0


@dataclasses.dataclass(frozen=True)
class Semantics:
    """A quantitative semantics: immutable and hashable (a static ``jit`` argument)."""

    name: ClassVar[str] = ""
    reference: ClassVar[str] = ""

    # ---- the public, batched API ------------------------------------------------
    def conj(self, x, axis: int = -1, where=None) -> jax.Array:
        """n-ary conjunction of ``x`` along ``axis``; ``where`` masks entries out."""
        x = jnp.asarray(x)
        if x.dtype != float_dtype():
            x = x.astype(float_dtype())
        if where is None:
            where = jnp.ones(x.shape, dtype=bool)
        else:
            where = jnp.broadcast_to(jnp.asarray(where, dtype=bool), x.shape)
        axis = int(axis) % max(x.ndim, 1)
        if x.shape[axis] == 0:
            return jnp.full(x.shape[:axis] + x.shape[axis + 1:], jnp.inf, x.dtype)
        return _conj_along(self, axis, x, where)

    def disj(self, x, axis: int = -1, where=None) -> jax.Array:
        """n-ary disjunction: ``-conj(-x)``."""
        return -self.conj(-jnp.asarray(x), axis=axis, where=where)

    # ---- one vector -----------------------------------------------------------------
    def _conj_vector(self, r: chex.Array, where: chex.Array) -> chex.Array:
        chex.assert_rank([r, where], 1)
        chex.assert_equal_shape([r, where])
        any_nan = jnp.any(where & jnp.isnan(r))
        any_neg_inf = jnp.any(where & (r == -jnp.inf))
        finite = where & jnp.isfinite(r)
        n = jnp.sum(finite)
        low = _masked_min(jnp.where(finite, r, 0.0), finite)
        safe = jnp.where(finite, r, low)  # in range, so every exponent below stays <= 0
        value = self._aggregate(safe, finite, n)
        # One finite entry gives itself (SPEC), exactly, whatever the formula's rounding.
        single = self._single(jnp.sum(jnp.where(finite, r, 0.0)))
        out = jnp.where(n == 1, single, value)
        out = jnp.where(n == 0, jnp.inf, out)
        out = jnp.where(any_neg_inf, -jnp.inf, out)
        return jnp.where(any_nan, jnp.nan, out).astype(r.dtype)

    def _single(self, x: chex.Array) -> chex.Array:
        """conj of one finite entry."""
        return x

    def _aggregate(self, r: chex.Array, mask: chex.Array, n: chex.Array) -> chex.Array:
        """conj of the finite entries ``r[mask]`` (n of them); finite for any mask."""
        raise NotImplementedError

    def params(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def __str__(self) -> str:
        args = ", ".join(f"{k}={v:g}" for k, v in self.params().items())
        return f"{self.name}({args})" if args else self.name

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
                raise ValueError(f"{self.name}: parameter {f.name} must be a number, got {value!r}")
            value = float(value)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{self.name}: parameter {f.name} must be positive and finite, "
                                 f"got {value!r}")
            object.__setattr__(self, f.name, value)


@dataclasses.dataclass(frozen=True)
class Classical(Semantics):
    name: ClassVar[str] = "classical"
    reference: ClassVar[str] = "Donzé & Maler 2010"

    def _aggregate(self, r, mask, n):
        return _masked_min(r, mask)


@dataclasses.dataclass(frozen=True)
class LSE(Semantics):
    """Unnormalised log-sum-exp: ``-(1/beta) log sum exp(-beta r)``."""

    beta: float = 1.0
    name: ClassVar[str] = "lse"
    reference: ClassVar[str] = "Li, Ma & Belta 2018; Pant et al. 2017"

    def _aggregate(self, r, mask, n):
        low = jax.lax.stop_gradient(_masked_min(r, mask))  # shift: cancels in value and gradient
        return low - _log_masked_sum_exp_nonpos(-self.beta * (r - low), mask) / self.beta


@dataclasses.dataclass(frozen=True)
class SoftMax(Semantics):
    """Várnai & Dimarogonas's sound and shadow-lifting soft minimum."""

    nu: float = 3.0
    name: ClassVar[str] = "softmax"
    reference: ClassVar[str] = "Várnai & Dimarogonas 2020"

    def _aggregate(self, r, mask, n):
        low = _masked_min(r, mask)
        # Below sqrt(smallest normal) (1e-19 in float32) 1/low**2, which the backward
        # pass of s forms, overflows. There the result lies in [low, 36 low] (only entries
        # whose weight does not underflow count), i.e. within 4e-18 of the m = 0 case,
        # which is what it is taken as.
        low = jnp.where(jnp.abs(low) < np.sqrt(np.finfo(r.dtype).tiny), 0.0, low)
        safe_low = jnp.where(low == 0, 1.0, low)
        # Entries whose weight is exactly 0 in this dtype are taken out before the
        # division by `low`, so that a tiny |low| never meets a zero weight as
        # 0 * inf in the backward pass. Values are unchanged.
        cutoff = _underflow_exponent(r.dtype)
        live = mask & (self.nu * jnp.abs(r - low) < cutoff * jnp.abs(safe_low))
        s = (jnp.where(live, r, low) - low) / safe_low
        s_pos = jnp.where(low > 0, s, 0.0)  # >= 0: every exponent below is <= 0
        s_neg = jnp.where(low < 0, s, 0.0)  # <= 0
        w_pos = jnp.where(live, jnp.exp(-self.nu * s_pos), 0.0)
        w_neg = jnp.where(live, jnp.exp(self.nu * s_neg), 0.0)
        w_num = jnp.where(live, jnp.exp((1.0 + self.nu) * s_neg), 0.0)
        positive = jnp.sum(w_pos * r) / _nonzero(jnp.sum(w_pos))
        negative = low * jnp.sum(w_num) / _nonzero(jnp.sum(w_neg))
        return jnp.where(low > 0, positive, jnp.where(low < 0, negative, 0.0))


def _nonzero(x):
    """x, or 1 where x is 0 (only in a branch that `where` discards)."""
    return jnp.where(x == 0, 1.0, x)


@dataclasses.dataclass(frozen=True)
class AGM(Semantics):
    """Arithmetic-geometric mean robustness; inputs are clipped to [-1, 1]."""

    name: ClassVar[str] = "agm"
    reference: ClassVar[str] = "Mehdipour, Vasile & Belta 2019"

    def _single(self, x):
        return jnp.clip(x, -1.0, 1.0)

    def _aggregate(self, r, mask, n):
        r = jnp.clip(r, -1.0, 1.0)
        count = jnp.maximum(n, 1).astype(r.dtype)
        some_nonpositive = jnp.any(mask & (r <= 0))
        negative = jnp.sum(jnp.where(mask, jnp.minimum(r, 0.0), 0.0)) / count
        pos_safe = jnp.where(some_nonpositive | ~mask, 0.5, r)  # log1p never sees -1
        positive = jnp.expm1(jnp.sum(jnp.where(mask, jnp.log1p(pos_safe), 0.0)) / count)
        return jnp.where(some_nonpositive, negative, positive)


@dataclasses.dataclass(frozen=True)
class SSS(Semantics):
    """The paper's Smoothened-Summation-Subtraction: ``(sum r - D erf(mu D)) / n``."""

    mu: float = 0.3
    eta: float = 300.0
    name: ClassVar[str] = "sss"
    reference: ClassVar[str] = "Singh & Saha 2023"

    def _aggregate(self, r, mask, n):
        high = jax.lax.stop_gradient(_masked_max(r, mask))
        low = jax.lax.stop_gradient(_masked_min(r, mask))
        # D = (LSE(eta r) + LSE(-eta r)) / eta, each log-sum-exp shifted by its extreme,
        # so that every exponent is <= 0 whatever eta and the range of r.
        spread = (high - low) + (
            _log_masked_sum_exp_nonpos(self.eta * (r - high), mask)
            + _log_masked_sum_exp_nonpos(-self.eta * (r - low), mask)
        ) / self.eta
        count = jnp.maximum(n, 1).astype(r.dtype)
        total = jnp.sum(jnp.where(mask, r, 0.0))
        return (total - spread * jax.scipy.special.erf(self.mu * spread)) / count


@functools.partial(jax.jit, static_argnums=(0, 1))
def _conj_along(sem: Semantics, axis: int, x: jax.Array, where: jax.Array) -> jax.Array:
    x, where = jnp.moveaxis(x, axis, -1), jnp.moveaxis(where, axis, -1)
    return jnp.vectorize(sem._conj_vector, signature="(n),(n)->()")(x, where)


_REGISTRY = {cls.name: cls for cls in (Classical, AGM, LSE, SoftMax, SSS)}
SEMANTICS = tuple(_REGISTRY)


def semantics(name, **params) -> Semantics:
    """The semantics called ``name`` with its parameters (defaults per SPEC §3).

    ``semantics("sss", mu=0.3, eta=300.0)``; a :class:`Semantics` is returned as is.
    """
    if isinstance(name, Semantics):
        if params:
            raise ValueError("pass parameters with a semantics name, not with a semantics object")
        return name
    if not isinstance(name, str) or name.lower() not in _REGISTRY:
        raise ValueError(f"unknown semantics {name!r}; choose one of {', '.join(SEMANTICS)}")
    cls = _REGISTRY[name.lower()]
    valid = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise ValueError(f"{cls.name} has no parameter {', '.join(unknown)}; "
                         f"its parameters are: {', '.join(valid) or 'none'}")
    return cls(**params)
