"""n-step returns, formed as transitions are collected (before they reach the buffer).

Each env keeps its last ``n`` one-step transitions not yet written (``Pending``). A step
appends one; then

- when the episode goes on and ``n`` are pending, the oldest leaves as an ``n``-step
  transition: ``R = sum_k gamma^k r_k``, the observation ``n`` steps later, and the
  bootstrap weight ``gamma^n``;
- when the episode ends (terminated or truncated), every pending transition leaves with
  the return up to the end, the terminal observation and ``gamma^m (1 - terminated)``
  (``m`` steps to the end): returns never cross an episode boundary, a truncation still
  bootstraps and a termination does not;
- with ``absorbing``, a termination is read as an absorbing state that repeats the
  terminal step's reward ``r_T`` for ever where it is negative: each transition that ends
  there gains ``gamma^m min(r_T, 0) / (1 - gamma)``. With a zero terminal value and
  negative rewards (a reach goal not yet met, a spec being violated), ending an episode
  early pays better than living; this removes that pull, and it never makes ending pay
  more than the zero value does;
- a step into non-finite physics is not appended; the pending ones leave as at a
  truncation after the last finite step (the env restarts that episode).

With ``n = 1`` every transition leaves at once with weight ``gamma (1 - terminated)``.
The functions are for one env; the trainer ``jax.vmap``s them over its envs.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct

from agents.buffer import Transition

__all__ = ["Pending", "init", "push"]


@struct.dataclass
class Pending:
    obs: jax.Array          # [n, obs]
    action: jax.Array       # [n, act]
    reward: jax.Array       # [n]
    terminated: jax.Array   # [n] float
    next_obs: jax.Array     # [n, obs]
    count: jax.Array        # transitions pending (0..n-1 between steps)


def init(n: int, obs_size, action_size: int) -> Pending:
    """An empty queue of ``n`` steps. ``obs_size=None``: observations are int32 references
    into the replay buffer (``agents.buffer.refs``), which the queue carries as they are."""
    f32 = jnp.float32
    obs = jnp.zeros((n,), jnp.int32) if obs_size is None else jnp.zeros((n, obs_size), f32)
    return Pending(obs, jnp.zeros((n, action_size), f32), jnp.zeros((n,), f32),
                   jnp.zeros((n,), f32), obs, jnp.zeros((), jnp.int32))


def push(pending: Pending, obs: chex.Array, action: chex.Array, reward: chex.Array,
         terminated: chex.Array, next_obs: chex.Array, done: chex.Array, valid: chex.Array,
         gamma: float, absorbing: bool = False):
    """Append one step of one env; returns ``(pending, out, mask)``: ``out`` holds ``n``
    candidate transitions (``discount`` = bootstrap weight) and ``mask[j]`` says whether
    the ``j``-th is complete and to be written."""
    chex.assert_rank([reward, terminated, done, valid], 0)
    n = pending.reward.shape[0]
    c = pending.count
    slot = jnp.where(valid, c, n)          # out of bounds: not appended (dropped)

    def put(store, x):
        return store.at[slot].set(x.astype(store.dtype), mode="drop")

    pend = Pending(put(pending.obs, obs), put(pending.action, action),
                   put(pending.reward, reward), put(pending.terminated, terminated),
                   put(pending.next_obs, next_obs), c)
    last = jnp.where(valid, c, c - 1)      # index of the newest pending step (-1: none)
    flush = done | ~valid
    j = jnp.arange(n)
    k = jnp.arange(n)
    # weights[j, k] = gamma^(k - j) for j <= k <= last: the return from step j to the end
    exponent = (k[None, :] - j[:, None]).astype(jnp.float32)
    inside = (k[None, :] >= j[:, None]) & (k[None, :] <= last)
    weights = jnp.where(inside, gamma ** jnp.maximum(exponent, 0.0), 0.0)
    returns = weights @ pend.reward
    at_last = jnp.clip(last, 0, n - 1)
    steps = (last - j + 1).astype(jnp.float32)
    ended_here = pend.terminated[at_last]
    bootstrap = gamma ** steps * (1.0 - ended_here)
    if absorbing:
        held = jnp.minimum(pend.reward[at_last], 0.0) / (1.0 - gamma)
        returns = returns + ended_here * jnp.where(j <= last, gamma ** steps, 0.0) * held
    out = Transition(obs=pend.obs, action=pend.action, reward=returns, discount=bootstrap,
                     next_obs=jnp.broadcast_to(pend.next_obs[at_last], pend.obs.shape))
    full = last == n - 1
    mask = jnp.where(flush, j <= last, full & (j == 0))

    # what stays pending: nothing after a flush; the newest n - 1 after a full window
    count = jnp.where(flush, 0, jnp.where(full, n - 1, last + 1)).astype(jnp.int32)
    pend = pend.replace(count=count)
    shifted = jax.tree.map(lambda x: jnp.roll(x, -1, axis=0) if x.ndim else x, pend)
    keep = jax.tree.map(lambda a, b: jnp.where(full, b, a), pend, shifted)
    return keep, out, mask
