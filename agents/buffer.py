"""A preallocated, functional circular replay buffer that lives on the device.

``add`` writes a batch of transitions at the write position (modulo the capacity);
transitions flagged invalid (non-finite physics) are not written at all: their scatter
index lies out of bounds and is dropped, so they can never be sampled. ``sample`` draws
uniformly from the filled part.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct

__all__ = ["Transition", "ReplayBuffer", "init", "add", "sample", "nbytes"]


@struct.dataclass
class Transition:
    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    discount: jax.Array   # 1 - terminated (a truncation bootstraps)
    next_obs: jax.Array   # the true next observation (the terminal one at an episode end)


@struct.dataclass
class ReplayBuffer:
    data: Transition      # each field [capacity, ...]
    position: jax.Array   # next write index
    size: jax.Array       # number of filled slots (<= capacity)

    @property
    def capacity(self) -> int:
        return self.data.reward.shape[0]


def init(capacity: int, obs_size: int, action_size: int) -> ReplayBuffer:
    f32 = jnp.float32
    data = Transition(obs=jnp.zeros((capacity, obs_size), f32),
                      action=jnp.zeros((capacity, action_size), f32),
                      reward=jnp.zeros((capacity,), f32), discount=jnp.zeros((capacity,), f32),
                      next_obs=jnp.zeros((capacity, obs_size), f32))
    return ReplayBuffer(data, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32))


def nbytes(capacity: int, obs_size: int, action_size: int) -> int:
    """Bytes of one buffer (float32 storage)."""
    return 4 * capacity * (2 * obs_size + action_size + 2)


def add(buffer: ReplayBuffer, batch: Transition, valid: jax.Array) -> ReplayBuffer:
    """Write the ``valid`` rows of ``batch`` (leading axis ``n``) in order."""
    chex.assert_rank(valid, 1)
    capacity = buffer.capacity
    offset = jnp.cumsum(valid.astype(jnp.int32)) - 1
    index = jnp.where(valid, (buffer.position + offset) % capacity, capacity)
    data = jax.tree.map(lambda store, x: store.at[index].set(x, mode="drop"),
                        buffer.data, batch)
    written = jnp.sum(valid.astype(jnp.int32))
    return ReplayBuffer(data, (buffer.position + written) % capacity,
                        jnp.minimum(buffer.size + written, capacity))


def sample(buffer: ReplayBuffer, key: chex.PRNGKey, batch_size: int) -> Transition:
    """``batch_size`` transitions drawn uniformly (with replacement) from the filled part."""
    index = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buffer.size, 1))
    return jax.tree.map(lambda store: store[index], buffer.data)
