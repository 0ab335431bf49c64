"""The online monitor: the paper's reward (docs/semantics.md §5).

Future operators are read as their past twins (``eventually`` -> ``once``,
``always`` -> ``historically``, ``until`` -> ``since``). Every stream keeps the number
of samples since its last reset; windows reaching before it use only the samples since.

Two kinds of temporal node:

- ``once``/``historically`` under classical, LSE, AGM and SSS *slide*: their conj is a
  monoid over a few statistics, so a step costs O(1) combines plus one suffix scan per
  ``W`` steps (``jaxstl/sliding.py``), instead of re-aggregating ``W`` samples.
- ``since``, and SoftMax windows (not a monoid), keep a *ring* of their children's last
  ``b + 1`` values. Every semantics aggregates a set, so a window is read straight off
  the ring: the age of slot ``i`` is ``(head - i) mod (b+1)`` and the window is a mask on
  ages; ``since`` reads a ``(b+1) x (b+1)`` age mask for its inner conjunctions.

All streams step together, so write positions (``head``, ``pos``) are scalars shared by
the batch (one dynamic-update-slice per step), while ``count`` is per stream, which is
what a per-stream reset needs. Buffers are window-major (``[W, *batch]``): reductions
run across streams, which vectorises on a CPU.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Mapping, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxstl import syntax as S
from jaxstl.parser import parse
from jaxstl.semantics import Semantics, float_dtype, semantics as get_semantics
from jaxstl.signals import prepare_signals, state_rules
from jaxstl.sliding import tree_where, window_monoid

__all__ = ["Monitor", "MonitorState"]


@functools.partial(jax.tree_util.register_dataclass,
                   data_fields=["count", "nodes"], meta_fields=[])
@dataclasses.dataclass(frozen=True)
class MonitorState:
    """``count``: samples since the last reset, per stream (saturates at the longest
    window). ``nodes``: per temporal node (post-order), a dict of its arrays:

    - a ring node (``since``; SoftMax windows): ``head`` (ring slot of the newest sample,
      shared by the streams) and ``rings``, one ``[b+1, *batch]`` ring per child;
    - a sliding node (the other windows): ``pos`` (position in the block schedule),
      ``block`` ``[W, *batch]`` (this block's samples), ``front`` (suffix statistics of
      the previous block, ``[W+1, *batch]`` each), ``back`` (statistics of this block's
      samples since the block start or the stream's reset), and for ``a > 0`` a delay
      ring ``delay`` ``[a+1, *batch]`` with its ``delay_head``.

    Rings are window-major so that every aggregation reduces across streams."""

    count: jax.Array
    nodes: tuple


_PAST = (S.Once, S.Historically, S.Since)

# From this many streams on, `init` keeps windows as sliding statistics (see `init`).
SLIDING_MIN_STREAMS = 128


def _temporal_nodes(phi: S.Formula) -> list:
    """The temporal nodes of a past formula in the order `step` claims their state: the
    post-order of :func:`jaxstl.syntax.fold`, which `step` evaluates by."""
    def collect(node, *children):
        return [n for nodes in children for n in nodes] + ([node] if isinstance(node, _PAST)
                                                           else [])
    return S.fold(phi, {S.Formula: collect})


# Which infinite values a node can take at some step after a reset (for finite signals).
_INF, _NINF = "+inf", "-inf"


def _flip(values: frozenset) -> frozenset:
    return frozenset({_INF: _NINF, _NINF: _INF}[v] for v in values)


def _conj_infinities(*parts: frozenset) -> frozenset:
    """-inf if any part can be; +inf only if every part can be."""
    out = set()
    if any(_NINF in p for p in parts):
        out.add(_NINF)
    if all(_INF in p for p in parts):
        out.add(_INF)
    return frozenset(out)


def _disj_infinities(*parts: frozenset) -> frozenset:
    return _flip(_conj_infinities(*map(_flip, parts)))


def _window_infinities(node, child: frozenset) -> frozenset:
    # the window is empty for the first a samples after a reset: the aggregation's identity
    empty = {_NINF if isinstance(node, S.Once) else _INF} if node.a > 0 else set()
    return frozenset(child | empty)


_INFINITY_RULES = {
    S.TrueF: lambda node: frozenset({_INF}),
    S.FalseF: lambda node: frozenset({_NINF}),
    S.Predicate: lambda node: frozenset(),
    S.Not: lambda node, child: _flip(child),
    S.And: lambda node, *parts: _conj_infinities(*parts),
    S.Or: lambda node, *parts: _disj_infinities(*parts),
    S.Implies: lambda node, lhs, rhs: _disj_infinities(_flip(lhs), rhs),
    S.Once: _window_infinities,
    S.Historically: _window_infinities,
    # an empty window (the first a samples) is the disjunction's identity, -inf
    S.Since: lambda node, lhs, rhs: _conj_infinities(rhs, lhs) | (
        {_NINF} if node.a > 0 else frozenset()),
}


def possible_infinities(phi: S.Formula) -> frozenset:
    """Which infinite values (``"+inf"``, ``"-inf"``) the past formula ``phi`` can take at
    some step after a reset, for finite signals."""
    return S.fold(phi, _INFINITY_RULES, "past formula")


class OnlineFormula:
    """What every online monitor holds: the formula, its past form (future operators read
    as their past twins), the semantics, and whether its value is finite from a reset."""

    def __init__(self, phi, sem="classical"):
        self.formula: S.Formula = parse(phi)
        self.past_formula: S.Formula = S.to_past(self.formula)
        self.semantics: Semantics = get_semantics(sem)
        self.finite_from_start: bool = not possible_infinities(self.past_formula)

    @property
    def signals(self) -> tuple[str, ...]:
        return self.formula.signals

    @property
    def horizon(self) -> int:
        return self.formula.horizon

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self.formula)!r}, {self.semantics})"


class Monitor(OnlineFormula):
    """Online robustness of ``phi`` under ``sem``, one sample at a time.

    >>> mon = Monitor("eventually[0,15](v > 0.5)", "sss")
    >>> state = mon.init(batch_shape=(8,))
    >>> state, reward = mon.step(state, {"v": v_t})      # v_t: [8]
    """

    def __init__(self, phi, sem="classical"):
        super().__init__(phi, sem)
        self._nodes = _temporal_nodes(self.past_formula)
        self._monoid = window_monoid(self.semantics)
        # `count` only needs to reach the longest window: older ages are never read.
        self._count_cap = max((n.b + 1 for n in self._nodes), default=1)

    def __eq__(self, other) -> bool:
        return (isinstance(other, Monitor) and self.formula == other.formula
                and self.semantics == other.semantics)

    def __hash__(self) -> int:
        return hash((Monitor, self.formula, self.semantics))

    # ---- the state machine --------------------------------------------------
    def init(self, batch_shape: Sequence[int] = (), *, sliding: Optional[bool] = None
             ) -> MonitorState:
        """A fresh state for streams of ``batch_shape`` (``()`` for one stream).

        ``sliding`` picks how windows are kept (the values are the same either way):
        sliding statistics, O(1) amortised per step, pay off from about a hundred
        streams; rings, O(W) per step but with less fixed cost, win below that and under
        ``jax.vmap`` (whose per-stream block schedule turns the once-per-block update into
        an every-step select). The default chooses by ``batch_shape``. SoftMax windows and
        ``since`` always use rings."""
        if isinstance(batch_shape, (int, np.integer)):
            batch_shape = (batch_shape,)
        batch_shape = tuple(int(d) for d in batch_shape)
        if sliding is None:
            sliding = int(np.prod(batch_shape, dtype=np.int64)) >= SLIDING_MIN_STREAMS
        dtype = float_dtype()
        nodes = tuple(self._node_init(node, batch_shape, dtype, sliding) for node in self._nodes)
        return MonitorState(jnp.zeros(batch_shape, jnp.int32), nodes)

    def _node_init(self, node, batch_shape, dtype, sliding: bool) -> dict:
        slides = isinstance(node, (S.Once, S.Historically)) and self._monoid is not None
        if not (sliding and slides):
            L = node.b + 1
            rings = tuple(jnp.zeros((L,) + batch_shape, dtype)
                          for _ in range(2 if isinstance(node, S.Since) else 1))
            return {"head": jnp.zeros((), jnp.int32), "rings": rings}
        width = node.b - node.a + 1
        identity = self._monoid.identity
        out = {
            "pos": jnp.full((), width - 1, jnp.int32),  # the first sample opens a block
            "block": jnp.zeros((width,) + batch_shape, dtype),
            "front": identity((width + 1,) + batch_shape, dtype),
            "back": identity(batch_shape, dtype),
        }
        if node.a > 0:
            out["delay"] = jnp.zeros((node.a + 1,) + batch_shape, dtype)
            out["delay_head"] = jnp.zeros((), jnp.int32)
        return out

    def reset(self, state: MonitorState, where=None) -> MonitorState:
        """Restart the streams where ``where`` is True (all of them without ``where``).

        Nothing else is cleared: samples from before the reset are masked by age."""
        if where is None:
            count = jnp.zeros_like(state.count)
        else:
            where = jnp.broadcast_to(jnp.asarray(where, bool), state.count.shape)
            count = jnp.where(where, 0, state.count)
        return dataclasses.replace(state, count=count)

    def step(self, state: MonitorState, signals: Mapping) -> tuple[MonitorState, jax.Array]:
        """Feed one sample per stream; returns the new state and the online robustness."""
        sig = prepare_signals(self.formula, signals, what="step's signals")
        batch_shape = state.count.shape
        try:
            sig = {k: jnp.broadcast_to(v, batch_shape) for k, v in sig.items()}
        except ValueError:
            raise ValueError(f"step's signals have shape {next(iter(sig.values())).shape}, "
                             f"but the state's streams are {batch_shape}") from None
        count = jnp.minimum(state.count + 1, self._count_cap)
        run = _Step(self, sig, state, count, batch_shape)
        value = run.eval(self.past_formula)
        return MonitorState(count, tuple(run.nodes)), value

    def run(self, signals: Mapping, *, sliding: Optional[bool] = None) -> jax.Array:
        """Online robustness of whole traces ``[..., T]`` from a fresh state (a scan of
        ``step``); equals ``robustness(to_past(phi), signals)``. ``sliding``: as in
        :meth:`init`."""
        sig = prepare_signals(self.formula, signals)
        shape = next(iter(sig.values())).shape
        if len(shape) == 0 or shape[-1] == 0:
            raise ValueError(f"run() needs traces with a non-empty time axis, got shape {shape}")
        return _run(self, sliding, sig)


@functools.partial(jax.jit, static_argnums=(0, 1))
def _run(monitor: Monitor, sliding: Optional[bool], sig: dict) -> jax.Array:
    batch_shape = next(iter(sig.values())).shape[:-1]
    xs = {k: jnp.moveaxis(v, -1, 0) for k, v in sig.items()}
    _, values = jax.lax.scan(monitor.step, monitor.init(batch_shape, sliding=sliding), xs)
    return jnp.moveaxis(values, 0, -1)


class _Step:
    """One step's evaluation: folds the past formula in the order `_temporal_nodes` lists."""

    def __init__(self, monitor: Monitor, sig, state, count, batch_shape):
        self.monitor, self.sem, self.sig, self.state = monitor, monitor.semantics, sig, state
        self.count, self.batch_shape = count, batch_shape
        self.nodes: list = []

    def eval(self, phi: S.Formula) -> jax.Array:
        rules = {
            **state_rules(self.sem, self.sig, self.batch_shape, float_dtype()),
            S.Once: self._window,
            S.Historically: self._window,
            S.Since: self._since,
        }
        return S.fold(phi, rules, "past formula")

    def _window(self, phi, child: jax.Array) -> jax.Array:
        slot = self._claim_slot()
        if "block" in self.state.nodes[slot]:  # init chose sliding statistics
            return self._sliding_window(phi, slot, child)
        (ring,), ages = self._write(slot, phi.b + 1, (child,))
        in_window = self._column(ages >= phi.a) & self._seen(ages)  # [L, *batch]
        if isinstance(phi, S.Once):
            return self.sem.disj(ring, axis=0, where=in_window)
        return self.sem.conj(ring, axis=0, where=in_window)

    def _since(self, phi, lhs: jax.Array, rhs: jax.Array) -> jax.Array:
        sem = self.sem
        slot = self._claim_slot()
        (lhs_ring, rhs_ring), ages = self._write(slot, phi.b + 1, (lhs, rhs))
        seen = self._seen(ages)                                  # [L, *batch]
        in_window = self._column(ages >= phi.a) & seen
        # Inner conjunction for the window entry of age d: lhs over ages 0..d.
        between = ages[None, :] <= ages[:, None]                 # [L(entry), L(inner)]
        inner_mask = self._column(between) & seen[None]
        inner_vals = jnp.broadcast_to(lhs_ring[None], inner_mask.shape)
        lhs_conj = sem.conj(inner_vals, axis=1, where=inner_mask)  # [L, *batch]
        pair = sem.conj(jnp.stack([rhs_ring, lhs_conj]), axis=0)
        return sem.disj(pair, axis=0, where=in_window)

    # ---- sliding windows (O(1) amortised per step; see jaxstl/sliding.py) -----------
    def _sliding_window(self, phi, slot: int, child: jax.Array) -> jax.Array:
        monoid, old = self.monitor._monoid, self.state.nodes[slot]
        a, width = phi.a, phi.b - phi.a + 1
        new = {}
        if a > 0:
            # Delay the child by a samples: the window [a, b] of the child is the window
            # [0, b-a] of the delayed child. The sample of age a is the ring's oldest.
            head = (old["delay_head"] + 1) % (a + 1)
            delay = jax.lax.dynamic_update_slice_in_dim(old["delay"], child[None], head, axis=0)
            child = jax.lax.dynamic_index_in_dim(delay, (head + 1) % (a + 1), axis=0,
                                                 keepdims=False)
            new.update(delay=delay, delay_head=head)
        sign = 1.0 if isinstance(phi, S.Historically) else -1.0  # disj(r) = -conj(-r)
        valid = self.count - a          # samples of the delayed child since the reset
        pos = (old["pos"] + 1) % width
        block = jax.lax.dynamic_update_slice_in_dim(old["block"], child[None], pos, axis=0)
        lifted = monoid.lift(sign * child)
        restart = (pos == 0) | (valid <= 1)
        opened = tree_where(valid >= 1, lifted, monoid.identity(valid.shape, child.dtype))
        back = tree_where(restart, opened, monoid.combine(old["back"], lifted))
        # When this sample completes the block, `front` becomes the block's suffixes. The
        # flip happens before the read below: that lets XLA update `front` in place (a
        # read of the old buffer after the conditional forced a copy of it every step),
        # and is exact, since on that step the read is j0 = W, the identity either way.
        front = jax.lax.cond(pos == width - 1, lambda f, blk: self._suffixes(blk, sign),
                             lambda f, blk: f, old["front"], block)
        # The previous block's samples still in the window and since the reset: j >= j0.
        j0 = jnp.clip(jnp.maximum(pos + 1, pos + width - valid + 1), 0, width)
        front_part = {k: jnp.take_along_axis(v, j0[None], axis=0)[0] for k, v in front.items()}
        value = sign * monoid.finalize(monoid.combine(back, front_part))
        new.update(pos=pos, block=block, front=front, back=back)
        self.nodes[slot] = new
        return value

    def _suffixes(self, block: jax.Array, sign: float) -> dict:
        """front[j] = statistics of block[j:], and the identity at j = W."""
        monoid = self.monitor._monoid
        empty = monoid.identity((1,) + block.shape[1:], block.dtype)

        def accumulate(later, entry):
            merged = monoid.combine(entry, later)
            return merged, merged

        _, suffix = jax.lax.scan(accumulate, {k: v[0] for k, v in empty.items()},
                                 monoid.lift(sign * block), reverse=True)
        return {k: jnp.concatenate([suffix[k], empty[k]], axis=0) for k in suffix}

    # ---- rings (since; SoftMax windows) --------------------------------------------
    def _claim_slot(self) -> int:
        # Claimed after the children are evaluated (fold's post-order), as _temporal_nodes.
        self.nodes.append(None)
        return len(self.nodes) - 1

    def _write(self, slot: int, length: int, values: tuple):
        old = self.state.nodes[slot]
        head = (old["head"] + 1) % length
        rings = tuple(
            jax.lax.dynamic_update_slice_in_dim(ring, v[None].astype(ring.dtype), head, axis=0)
            for ring, v in zip(old["rings"], values))
        self.nodes[slot] = {"head": head, "rings": rings}
        ages = (head - jnp.arange(length)) % length
        return rings, ages

    def _column(self, x: jax.Array) -> jax.Array:
        """``x`` with trailing unit axes, to broadcast against ``[..., *batch]``."""
        return x.reshape(x.shape + (1,) * len(self.batch_shape))

    def _seen(self, ages: jax.Array) -> jax.Array:
        """Which ring slots hold samples since the stream's last reset: ``[L, *batch]``."""
        return self._column(ages) < self.count[None]
