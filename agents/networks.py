"""Flax networks of SAC and CrossQ: a tanh-squashed Gaussian actor and twin Q critics.

The two critics are one module vmapped over a leading axis of size 2 (``nn.vmap``), so
both run as one batched matmul per layer instead of two.

With ``batch_renorm=True`` (CrossQ, Bhatt et al. ICLR 2024) every network normalises its
input and each hidden layer's output with :class:`BatchRenorm`; its running statistics
live in the ``batch_stats`` collection beside ``params``. Every module takes
``train``: batch statistics (and an update of the running ones) when True, the running
statistics when False (acting, evaluation, the actor's loss through the critic).
"""

from __future__ import annotations

from typing import Sequence

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp

__all__ = ["BatchRenorm", "MLP", "Actor", "TwinCritic", "LOG_STD_MIN", "LOG_STD_MAX",
           "squashed_sample", "squashed_mode"]

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # SB3's clip of the actor's log-std
_LOG2 = 0.6931471805599453


class BatchRenorm(nn.Module):
    """Batch renormalisation (Ioffe 2017) over every axis but the last.

    In training, ``y = (x - mu_B) / sigma_B * r + d`` with the batch's mean and standard
    deviation and the (gradient-free) corrections ``r = clip(sigma_B / sigma, 1/r_max,
    r_max)``, ``d = clip((mu_B - mu) / sigma, -d_max, d_max)`` towards the running
    statistics ``mu, sigma``. For the first ``warmup_steps`` training calls ``r = 1`` and
    ``d = 0`` (plain batch normalisation), since the running statistics are still poor.
    Out of training, ``y = (x - mu) / sigma``. Then a learned scale and bias.
    """
    momentum: float = 0.99
    epsilon: float = 1e-3
    warmup_steps: int = 100_000
    r_max: float = 3.0
    d_max: float = 5.0

    @nn.compact
    def __call__(self, x, train: bool = False):
        features = x.shape[-1]
        running_mean = self.variable("batch_stats", "mean", jnp.zeros, (features,), jnp.float32)
        running_var = self.variable("batch_stats", "var", jnp.ones, (features,), jnp.float32)
        steps = self.variable("batch_stats", "steps", jnp.zeros, (), jnp.int32)
        scale = self.param("scale", nn.initializers.ones, (features,))
        bias = self.param("bias", nn.initializers.zeros, (features,))
        running_std = jnp.sqrt(running_var.value + self.epsilon)
        if train and not self.is_initializing():
            axes = tuple(range(x.ndim - 1))
            mean = jnp.mean(x, axis=axes)
            var = jnp.mean(jnp.square(x - mean), axis=axes)
            std = jnp.sqrt(var + self.epsilon)
            warm = steps.value >= self.warmup_steps
            r = jax.lax.stop_gradient(jnp.clip(std / running_std, 1 / self.r_max, self.r_max))
            d = jax.lax.stop_gradient(
                jnp.clip((mean - running_mean.value) / running_std, -self.d_max, self.d_max))
            r, d = jnp.where(warm, r, 1.0), jnp.where(warm, d, 0.0)
            y = (x - mean) / std * r + d
            m = self.momentum
            running_mean.value = m * running_mean.value + (1 - m) * jax.lax.stop_gradient(mean)
            running_var.value = m * running_var.value + (1 - m) * jax.lax.stop_gradient(var)
            steps.value = steps.value + 1
        else:
            y = (x - running_mean.value) / running_std
        return y * scale + bias


class MLP(nn.Module):
    """Dense + ReLU layers, then a linear output; with ``batch_renorm`` the input and each
    hidden activation are batch-renormalised (CrossQ's placement)."""
    hidden_sizes: Sequence[int]
    out_size: int
    batch_renorm: bool = False
    momentum: float = 0.99
    warmup_steps: int = 100_000

    @nn.compact
    def __call__(self, x, train: bool = False):
        norm = lambda: BatchRenorm(self.momentum, warmup_steps=self.warmup_steps)  # noqa: E731
        if self.batch_renorm:
            x = norm()(x, train)
        for width in self.hidden_sizes:
            x = nn.relu(nn.Dense(width)(x))
            if self.batch_renorm:
                x = norm()(x, train)
        return nn.Dense(self.out_size)(x)


class Actor(nn.Module):
    """obs -> (mean, log_std) of the Gaussian before the tanh squashing."""
    hidden_sizes: Sequence[int]
    action_size: int
    batch_renorm: bool = False
    momentum: float = 0.99
    warmup_steps: int = 100_000

    @nn.compact
    def __call__(self, obs, train: bool = False):
        out = MLP(self.hidden_sizes, 2 * self.action_size, self.batch_renorm, self.momentum,
                  self.warmup_steps)(obs, train)
        mean, log_std = jnp.split(out, 2, axis=-1)
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)


class _Critic(nn.Module):
    hidden_sizes: Sequence[int]
    batch_renorm: bool = False
    momentum: float = 0.99
    warmup_steps: int = 100_000

    @nn.compact
    def __call__(self, obs, action, train: bool = False):
        x = jnp.concatenate([obs, action], axis=-1)
        return MLP(self.hidden_sizes, 1, self.batch_renorm, self.momentum,
                   self.warmup_steps)(x, train)[..., 0]


class TwinCritic(nn.Module):
    """(obs, action) -> Q values of both critics, shape ``[2, *batch]``."""
    hidden_sizes: Sequence[int]
    batch_renorm: bool = False
    momentum: float = 0.99
    warmup_steps: int = 100_000

    @nn.compact
    def __call__(self, obs, action, train: bool = False):
        twin = nn.vmap(_Critic, variable_axes={"params": 0, "batch_stats": 0},
                       split_rngs={"params": True}, in_axes=None, out_axes=0, axis_size=2)
        return twin(self.hidden_sizes, self.batch_renorm, self.momentum,
                    self.warmup_steps)(obs, action, train)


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
