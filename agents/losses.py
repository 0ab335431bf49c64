"""SAC's three losses (Haarnoja et al. 2018, with a learned temperature), as small pure
functions of arrays (Q values, log-probabilities, rewards), so that they can be checked on
tiny hand-made inputs; the networks are applied by the caller (:mod:`agents.sac`). CrossQ
uses the same losses, with its Q values for ``s'`` from the joint pass instead of target
critics."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

__all__ = ["soft_target", "critic_loss", "actor_loss", "alpha_loss"]


def soft_target(reward: chex.Array, discount: chex.Array, next_q: chex.Array,
                next_log_prob: chex.Array, alpha: chex.Array) -> chex.Array:
    """``r + discount * (min_j Q'_j(s', a') - alpha * log pi(a'|s'))``.

    ``next_q`` is ``[2, B]`` (both critics at ``s'``); ``discount`` is the bootstrap weight
    stored with the transition, ``gamma^m (1 - terminated)`` for an ``m``-step return
    (:mod:`agents.nstep`): a truncated episode still bootstraps from its true next state."""
    chex.assert_rank(next_q, 2)
    chex.assert_equal_shape([reward, discount, next_log_prob, next_q[0]])
    soft_value = jnp.min(next_q, axis=0) - alpha * next_log_prob
    return jax.lax.stop_gradient(reward + discount * soft_value)


def critic_loss(q: chex.Array, target: chex.Array) -> chex.Array:
    """``0.5 * sum_j mean_b (Q_j - y)^2`` (SB3's form), ``q`` of shape ``[2, B]``."""
    chex.assert_rank(q, 2)
    chex.assert_equal_shape([q[0], target])
    return 0.5 * jnp.sum(jnp.mean((q - target[None]) ** 2, axis=-1))


def actor_loss(q: chex.Array, log_prob: chex.Array, alpha: chex.Array) -> chex.Array:
    """``mean_b (alpha * log pi(a|s) - min_j Q_j(s, a))`` with ``a`` drawn from pi."""
    chex.assert_rank(q, 2)
    chex.assert_equal_shape([q[0], log_prob])
    return jnp.mean(jax.lax.stop_gradient(alpha) * log_prob - jnp.min(q, axis=0))


def alpha_loss(log_alpha: chex.Array, log_prob: chex.Array,
               target_entropy: float) -> chex.Array:
    """``-mean_b log_alpha * (log pi(a|s) + target_entropy)``: raises the temperature while
    the policy's entropy is under target (SB3 differentiates log_alpha, as here)."""
    chex.assert_rank(log_alpha, 0)
    return -jnp.mean(log_alpha * jax.lax.stop_gradient(log_prob + target_entropy))
