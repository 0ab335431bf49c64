"""The five quantitative semantics as masked n-ary aggregations (docs/semantics.md §3).

Every semantics is a pair ``conj`` / ``disj`` with ``disj(r) = -conj(-r)``. The
mathematics lives in each semantics' ``_aggregate``, which reduces along one given axis
of an array of any shape (so that a window-major ``[W, *streams]`` buffer reduces across
all streams at once), written so that every intermediate is finite for finite input: the
public ``conj``/``disj`` handle the infinities first (``+inf`` entries dropped, a ``-inf``
entry gives ``-inf``, the empty set gives ``+inf``) and replace every entry that does not
take part by a safe in-range value (the double-``where`` idiom, so that no ``0 * inf``
reaches a backward pass).

A NaN entry that takes part makes the result NaN: a broken signal should be seen,
not silently aggregated away.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import ClassVar, Optional, Sequence

import chex
import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["Semantics", "Classical", "LSE", "SoftMax", "AGM", "SSS", "semantics", "SEMANTICS",
           "PaperAGM", "PaperSoftMax", "VARIANTS", "UnboundedAGM", "EXTENSIONS",
           "ALL_SEMANTICS", "float_dtype"]


def float_dtype():
    """float32, or float64 when ``jax_enable_x64`` is on."""
    return jax.dtypes.canonicalize_dtype(jnp.float64)


def _underflow_exponent(dtype) -> float:
    """-log of the smallest positive subnormal: exp(-x) is exactly 0 beyond it."""
    return float(-np.log(np.finfo(dtype).smallest_subnormal)) + 1.0


def _log_sum_exp_nonpos(z: chex.Array, mask: chex.Array, axis: int) -> chex.Array:
    """log of the masked sum of exp(z) along ``axis`` (kept), for z <= 0 with at least one
    z = 0 in the mask; 0 where the mask is empty (a branch that `where` discards)."""
    total = jnp.sum(jnp.where(mask, jnp.exp(z), 0.0), axis=axis, keepdims=True)
    return jnp.log(jnp.where(total > 0, total, 1.0))


_SQRT_TINY_FLOAT64 = math.sqrt(np.finfo(np.float64).tiny)


def _nonzero(x):
    """x, or 1 where x is 0 (only in a branch that `where` discards)."""
    return jnp.where(x == 0, 1.0, x)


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
        if x.ndim == 0:
            raise ValueError("conj/disj aggregate along an axis; got a scalar")
        axis = int(axis) % x.ndim
        where = None if where is None else jnp.broadcast_to(jnp.asarray(where, bool), x.shape)
        if x.shape[axis] == 0:
            return jnp.full(x.shape[:axis] + x.shape[axis + 1:], jnp.inf, x.dtype)
        return _conj_along(self, axis, x, where)

    def disj(self, x, axis: int = -1, where=None) -> jax.Array:
        """n-ary disjunction: ``-conj(-x)``."""
        return -self.conj(-jnp.asarray(x), axis=axis, where=where)

    # ---- one stream on the host, in Python floats ------------------------------------
    def conj_floats(self, values: Sequence[float]) -> float:
        """conj of a non-empty list of Python floats, in float64 on the host.

        The same conventions as :meth:`conj` (docs/semantics.md §3): a NaN gives NaN, a
        ``-inf`` gives ``-inf``, ``+inf`` entries are dropped, the empty set is ``+inf``.
        It serves :class:`jaxstl.host.HostMonitor`, which steps one stream at a time where
        a jitted call's dispatch would cost a hundred times the arithmetic
        (tests/test_host.py checks it against :meth:`conj` in float64)."""
        total = sum(values)
        # One C-level sum screens the common case: a finite total means no NaN and no
        # infinity among the values (inf - inf and NaN both give NaN, one inf gives inf).
        if total - total != 0.0:
            if any(v != v for v in values):
                return math.nan
            if -math.inf in values:
                return -math.inf
            values = [v for v in values if v != math.inf]
            if not values:
                return math.inf
            total = sum(values)
        if len(values) == 1:
            return self._single_float(values[0])
        return self._aggregate_floats(values, total)

    def disj_floats(self, values: Sequence[float]) -> float:
        """disj of Python floats: ``-conj(-x)``."""
        return -self.conj_floats([-v for v in values])

    def _single_float(self, x: float) -> float:
        return x

    def _aggregate_floats(self, values: list, total: float) -> float:
        """conj of two or more finite floats whose sum is ``total``."""
        raise NotImplementedError

    # ---- along one axis ------------------------------------------------------------
    def _conj_axis(self, r: chex.Array, where: Optional[chex.Array], axis: int) -> chex.Array:
        """conj along ``axis`` (docs/semantics.md §3): infinities first, then the semantics' formula.

        Written over one axis of an array rather than over one vector, so that the online
        monitor can keep its rings as ``[window, *streams]`` and every reduction runs
        across streams, which vectorises on a CPU; there are no transposes anywhere."""
        taking_part = jnp.ones(r.shape, bool) if where is None else where
        chex.assert_equal_shape([r, taking_part])
        # One reduction tells NaN (min propagates it), -inf and the finite minimum.
        smallest = jnp.min(jnp.where(taking_part, r, jnp.inf), axis=axis, keepdims=True)
        finite = taking_part & jnp.isfinite(r)
        n = jnp.sum(finite, axis=axis, keepdims=True)
        # Where the result is decided by a -inf, a NaN or an empty set, the formula runs on
        # zeros instead, so that its (discarded) branch stays finite in the backward pass.
        decided = ~jnp.isfinite(smallest)
        low = jnp.where(decided, 0.0, smallest)          # else the finite minimum
        finite = finite & ~decided
        safe = jnp.where(finite, r, low)  # in range: every exponent below stays <= 0
        value = self._aggregate(safe, finite, n, low, axis)
        out = jnp.where(n == 1, self._single(low), value)  # one finite entry gives itself
        out = jnp.where(n == 0, jnp.inf, out)
        out = jnp.where(smallest == -jnp.inf, -jnp.inf, out)
        out = jnp.where(jnp.isnan(smallest), jnp.nan, out)
        return jnp.squeeze(out, axis).astype(r.dtype)

    def _single(self, x: chex.Array) -> chex.Array:
        """conj of one finite entry."""
        return x

    def _aggregate(self, r, mask, n, low, axis) -> chex.Array:
        """conj of the finite entries ``r[mask]`` along ``axis`` (kept), ``n`` of them with
        minimum ``low``; entries outside the mask hold ``low``. Finite for any mask."""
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

    def _conj_axis(self, r, where, axis):
        # min already is docs/semantics.md §3's conj: +inf entries never win, -inf always does, NaN
        # propagates, and the empty set (all masked) gives +inf. One reduction.
        if where is not None:
            r = jnp.where(where, r, jnp.inf)
        return jnp.min(r, axis=axis)

    def _aggregate_floats(self, values, total):
        return min(values)


@dataclasses.dataclass(frozen=True)
class LSE(Semantics):
    """Unnormalised log-sum-exp: ``-(1/beta) log sum exp(-beta r)``."""

    beta: float = 1.0
    name: ClassVar[str] = "lse"
    reference: ClassVar[str] = "Li, Ma & Belta 2018; Pant et al. 2017"

    def _aggregate(self, r, mask, n, low, axis):
        low = jax.lax.stop_gradient(low)  # the shift cancels in value and gradient
        return low - _log_sum_exp_nonpos(-self.beta * (r - low), mask, axis) / self.beta

    def _aggregate_floats(self, values, total):
        low, beta, exp = min(values), self.beta, math.exp
        return low - math.log(sum([exp(-beta * (v - low)) for v in values])) / beta


@dataclasses.dataclass(frozen=True)
class SoftMax(Semantics):
    """Várnai & Dimarogonas's sound and shadow-lifting soft minimum."""

    nu: float = 3.0
    name: ClassVar[str] = "softmax"
    reference: ClassVar[str] = "Várnai & Dimarogonas 2020"

    def _aggregate(self, r, mask, n, low, axis):
        # Below sqrt(smallest normal) (1e-19 in float32) 1/low**2, which the backward
        # pass of s forms, overflows. There the result lies in [low, 36 low] (only entries
        # whose weight does not underflow count), i.e. within 4e-18 of the m = 0 case,
        # which is what it is taken as.
        low = jnp.where(jnp.abs(low) < np.sqrt(np.finfo(r.dtype).tiny), 0.0, low)
        safe_low = jnp.where(low == 0, 1.0, low)
        # Entries whose weight is exactly 0 in this dtype are taken out before the
        # division by `low`, so that a tiny |low| never meets a zero weight as 0 * inf in
        # the backward pass. Values are unchanged.
        cutoff = _underflow_exponent(r.dtype)
        live = mask & (self.nu * jnp.abs(r - low) < cutoff * jnp.abs(safe_low))
        s = (jnp.where(live, r, low) - low) / safe_low  # >= 0 if low > 0, <= 0 if low < 0
        positive = low > 0
        # low > 0: sum r e^{-nu s} / sum e^{-nu s}; low < 0: sum low e^{s} e^{nu s} / sum
        # e^{nu s}. Either way every exponent is <= 0.
        weight = jnp.where(live, jnp.exp(jnp.where(positive, -self.nu, self.nu) * s), 0.0)
        term = jnp.where(positive, r, low * jnp.exp(jnp.where(positive, 0.0, s)))
        num = jnp.sum(weight * term, axis=axis, keepdims=True)
        den = jnp.sum(weight, axis=axis, keepdims=True)
        return jnp.where(low == 0, 0.0, num / _nonzero(den))

    def _aggregate_floats(self, values, total):
        low, nu, exp = min(values), self.nu, math.exp
        if abs(low) < _SQRT_TINY_FLOAT64:  # as in _aggregate, in float64's range
            return 0.0
        # exp(-nu s) with s = (v - low) / low >= 0 (low > 0), exp((1 + nu) s) with s <= 0
        # (low < 0): every exponent is <= 0, and an underflow to 0 drops the entry.
        if low > 0:
            weights = [exp(-nu * (v - low) / low) for v in values]
            return sum([w * v for w, v in zip(weights, values)]) / sum(weights)
        weights = [exp(nu * (v - low) / low) for v in values]
        return low * sum([w * exp((v - low) / low) for w, v in zip(weights, values)]) / sum(weights)


@dataclasses.dataclass(frozen=True)
class AGM(Semantics):
    """Arithmetic-geometric mean robustness; inputs clipped to [-bound, bound]: [-1, 1]."""

    name: ClassVar[str] = "agm"
    reference: ClassVar[str] = "Mehdipour, Vasile & Belta 2019"
    bound: ClassVar[float] = 1.0  # a class constant, not a parameter: agm's str stays "agm"

    def _single(self, x):
        return jnp.clip(x, -self.bound, self.bound)

    def _aggregate(self, r, mask, n, low, axis):
        r = jnp.clip(r, -self.bound, self.bound)
        count = jnp.maximum(n, 1).astype(r.dtype)
        some_nonpositive = low <= 0  # the minimum of the finite entries
        negative = jnp.sum(jnp.where(mask, jnp.minimum(r, 0.0), 0.0), axis=axis,
                           keepdims=True) / count
        pos_safe = jnp.where(some_nonpositive | ~mask, 0.5, r)  # log1p never sees -1
        positive = jnp.expm1(jnp.sum(jnp.where(mask, jnp.log1p(pos_safe), 0.0), axis=axis,
                                     keepdims=True) / count)
        return jnp.where(some_nonpositive, negative, positive)

    def _single_float(self, x):
        return min(max(x, -self.bound), self.bound)

    def _aggregate_floats(self, values, total):
        # min(clipped) <= 0 exactly when min(values) <= 0; clipping then only touches the
        # entries below -bound (negative branch) or above bound (positive branch).
        n, bound = len(values), self.bound
        if min(values) <= 0:
            return sum([v if v > -bound else -bound for v in values if v < 0.0]) / n
        log1p = math.log1p
        if max(values) <= bound:
            return math.expm1(sum(map(log1p, values)) / n)
        return math.expm1(sum([log1p(v if v < bound else bound) for v in values]) / n)


@dataclasses.dataclass(frozen=True)
class UnboundedAGM(AGM):
    """AGM without its clip: the same two branches on robustness of any size.

    Mehdipour et al. clip to [-1, 1] because they read robustness as normalised; neither
    branch needs it (the mean of the negative parts and the geometric mean of ``1 + r_i``
    over positive entries are finite for any finite input). What the clip costs a user's
    spec that is not normalised: ``eventually(x > 2)`` is -1 wherever ``x < 1``, a reward
    flat in ``x`` until the robot is halfway there. Sound (its sign is Classical's, the
    clip never changed a sign) and monotone in each entry, like AGM: a conjunction with an
    unmet part still charges for breaking another, in proportion to the break
    (benchmarks/conjunction_trade.py)."""

    name: ClassVar[str] = "agm-unbounded"
    reference: ClassVar[str] = "Mehdipour, Vasile & Belta 2019, without the clip to [-1, 1]"
    bound: ClassVar[float] = math.inf


@dataclasses.dataclass(frozen=True)
class SSS(Semantics):
    """The paper's Smoothened-Summation-Subtraction: ``(sum r - D erf(mu D)) / n``."""

    mu: float = 0.3
    eta: float = 300.0
    name: ClassVar[str] = "sss"
    reference: ClassVar[str] = "Singh & Saha 2023"

    def _aggregate(self, r, mask, n, low, axis):
        low = jax.lax.stop_gradient(low)
        high = jax.lax.stop_gradient(jnp.max(r, axis=axis, keepdims=True))  # masked = low
        # D = (LSE(eta r) + LSE(-eta r)) / eta, each log-sum-exp shifted by its extreme,
        # so that every exponent is <= 0 whatever eta and the range of r.
        spread = (high - low) + (
            _log_sum_exp_nonpos(self.eta * (r - high), mask, axis)
            + _log_sum_exp_nonpos(-self.eta * (r - low), mask, axis)
        ) / self.eta
        count = jnp.maximum(n, 1).astype(r.dtype)
        total = jnp.sum(jnp.where(mask, r, 0.0), axis=axis, keepdims=True)
        return (total - spread * jax.scipy.special.erf(self.mu * spread)) / count

    def _aggregate_floats(self, values, total):
        low, high, eta, exp = min(values), max(values), self.eta, math.exp
        above = below = 0.0  # sum e^{eta (v - high)}, sum e^{-eta (v - low)}: exponents <= 0
        for v in values:
            above += exp(eta * (v - high))
            below += exp(eta * (low - v))
        spread = (high - low) + (math.log(above) + math.log(below)) / eta
        return (total - spread * math.erf(self.mu * spread)) / len(values)


# ---- the paper's code, bugs included (docs/paper.md): to measure what they did -----------
@dataclasses.dataclass(frozen=True)
class PaperAGM(AGM):
    """AGM as the paper's published code computed it: its ``eventually`` over an
    all-negative window returned ``-(G+1)`` instead of ``1-G``, with ``G`` the geometric
    mean of ``1 - r_i`` (docs/paper.md). Since AGM's disjunction is negative exactly when
    every entry is, that is AGM's value less 2 there, and AGM's value elsewhere. Applied
    to every disjunction (``or`` too: in the paper's specs only ``eventually`` is one).
    For measuring what the bug did to the paper's AGM rows, not for training."""

    name: ClassVar[str] = "paper-agm"
    reference: ClassVar[str] = "Singh & Saha 2023, their code's AGM"

    def disj(self, x, axis: int = -1, where=None) -> jax.Array:
        correct = super().disj(x, axis=axis, where=where)
        # where `correct` is -inf (an empty window, a -inf entry) it stays -inf
        return jnp.where(correct < 0, correct - 2.0, correct)

    def disj_floats(self, values: Sequence[float]) -> float:
        correct = super().disj_floats(values)
        return correct - 2.0 if correct < 0 else correct


@dataclasses.dataclass(frozen=True)
class PaperSoftMax(SoftMax):
    """SoftMax as the paper's published code computed it: its ``always`` over a positive
    window weighted each entry by ``exp(s)`` instead of ``exp(-nu s)``, ``s = (r - low) /
    low`` (docs/paper.md): a soft max where the soft min belongs. Windows with an entry
    <= 0 are SoftMax's. For measuring what the bug did to the paper's SoftMax rows, not
    for training (its gradients are not looked after: the reward is not differentiated)."""

    name: ClassVar[str] = "paper-softmax"
    reference: ClassVar[str] = "Singh & Saha 2023, their code's SoftMax"

    def _aggregate(self, r, mask, n, low, axis):
        correct = super()._aggregate(r, mask, n, low, axis)
        low = jax.lax.stop_gradient(low)
        high = jax.lax.stop_gradient(jnp.max(jnp.where(mask, r, low), axis=axis, keepdims=True))
        # every positive window, however small its least entry: its exponents (r - high) /
        # low are <= 0 and at most overflow to -inf, a weight of 0, so no floor is needed
        # (SoftMax's floor is for its backward pass, and this one is never differentiated;
        # with the floor, a window such as (1, 6e-29) read as SoftMax's 0 in float32 and
        # as the bug's 1 on the host)
        positive = low > 0
        safe_low = jnp.where(positive, low, 1.0)
        # exp(s) / sum exp(s) = exp(s - s_max) / sum ...: with s - s_max = (r - high) / low
        # <= 0 no weight overflows, and the largest entry's is exactly 1 (den >= 1)
        weight = jnp.where(mask, jnp.exp((r - high) / safe_low), 0.0)
        num = jnp.sum(weight * r, axis=axis, keepdims=True)
        den = jnp.sum(weight, axis=axis, keepdims=True)
        return jnp.where(positive, num / _nonzero(den), correct)

    def _aggregate_floats(self, values, total):
        low, high = min(values), max(values)
        if low <= 0:
            return super()._aggregate_floats(values, total)
        weights = [math.exp((v - high) / low) for v in values]
        return sum([w * v for w, v in zip(weights, values)]) / sum(weights)


@functools.partial(jax.jit, static_argnums=(0, 1))
def _conj_along(sem: Semantics, axis: int, x: jax.Array, where) -> jax.Array:
    return sem._conj_axis(x, where, axis)


_REGISTRY = {cls.name: cls for cls in (Classical, AGM, LSE, SoftMax, SSS)}
SEMANTICS = tuple(_REGISTRY)
"""The five semantics the paper compares, as published."""
_VARIANTS = {cls.name: cls for cls in (PaperAGM, PaperSoftMax)}
VARIANTS = tuple(_VARIANTS)
"""The paper's code's own AGM and SoftMax, bugs included (docs/paper.md)."""
_EXTENSIONS = {cls.name: cls for cls in (UnboundedAGM,)}
EXTENSIONS = tuple(_EXTENSIONS)
"""Semantics of our own beyond the paper's five (docs/semantics.md §3)."""
_ALL = {**_REGISTRY, **_VARIANTS, **_EXTENSIONS}
ALL_SEMANTICS = tuple(_ALL)
"""Every name ``semantics()`` takes, in that order: the paper's five, its code's variants,
ours."""


def semantics(name, **params) -> Semantics:
    """The semantics called ``name`` with its parameters (defaults per docs/semantics.md §3).

    ``semantics("sss", mu=0.3, eta=300.0)``; a :class:`Semantics` is returned as is.
    """
    if isinstance(name, Semantics):
        if params:
            raise ValueError("pass parameters with a semantics name, not with a semantics object")
        return name
    if not isinstance(name, str) or name.lower() not in _ALL:
        raise ValueError(f"unknown semantics {name!r}; choose one of "
                         f"{', '.join(ALL_SEMANTICS)}")
    cls = _ALL[name.lower()]
    valid = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise ValueError(f"{cls.name} has no parameter {', '.join(unknown)}; "
                         f"its parameters are: {', '.join(valid) or 'none'}")
    return cls(**params)
