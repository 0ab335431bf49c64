"""Flax networks of SAC: a tanh-squashed Gaussian actor and twin Q critics.

The two critics are one module vmapped over a leading axis of size 2 (``nn.vmap``), so
both run as one batched matmul per layer instead of two.
"""

from __future__ import annotations

from typing import Sequence

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp

__all__ = ["MLP", "Actor", "TwinCritic", "LOG_STD_MIN", "LOG_STD_MAX", "squashed_sample",
           "squashed_mode"]

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # SB3's clip of the actor's log-std
_LOG2 = 0.6931471805599453


class MLP(nn.Module):
    hidden_sizes: Sequence[int]
    out_size: int

    @nn.compact
    def __call__(self, x):
        for width in self.hidden_sizes:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(self.out_size)(x)


class Actor(nn.Module):
    """obs -> (mean, log_std) of the Gaussian before the tanh squashing."""
    hidden_sizes: Sequence[int]
    action_size: int

    @nn.compact
    def __call__(self, obs):
        out = MLP(self.hidden_sizes, 2 * self.action_size)(obs)
        mean, log_std = jnp.split(out, 2, axis=-1)
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)


class _Critic(nn.Module):
    hidden_sizes: Sequence[int]

    @nn.compact
    def __call__(self, obs, action):
        return MLP(self.hidden_sizes, 1)(jnp.concatenate([obs, action], axis=-1))[..., 0]


class TwinCritic(nn.Module):
    """(obs, action) -> Q values of both critics, shape ``[2, *batch]``."""
    hidden_sizes: Sequence[int]

    @nn.compact
    def __call__(self, obs, action):
        twin = nn.vmap(_Critic, variable_axes={"params": 0}, split_rngs={"params": True},
                       in_axes=None, out_axes=0, axis_size=2)
        return twin(self.hidden_sizes)(obs, action)


def squashed_sample(key: chex.PRNGKey, mean: chex.Array, log_std: chex.Array):
    """One action ``tanh(mean + std * eps)`` and its log-density (summed over the action).

    The tanh correction ``log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))`` is written
    in the form that stays finite for large |u| (no ``log(0)``, no epsilon)."""
    chex.assert_equal_shape([mean, log_std])
    eps = jax.random.normal(key, mean.shape, mean.dtype)
    pre_tanh = mean + jnp.exp(log_std) * eps
    gaussian = -0.5 * eps ** 2 - log_std - 0.5 * jnp.log(2 * jnp.pi)
    correction = 2.0 * (_LOG2 - pre_tanh - jax.nn.softplus(-2.0 * pre_tanh))
    return jnp.tanh(pre_tanh), jnp.sum(gaussian - correction, axis=-1)


def squashed_mode(mean: chex.Array) -> chex.Array:
    """The deterministic action: tanh of the Gaussian's mean."""
    return jnp.tanh(mean)
