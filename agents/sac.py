"""The SAC learner: an immutable TrainState and a pure ``update``.

``init(key, config, obs_size, action_size) -> TrainState`` and
``update(state, batch, key) -> (state, metrics)``; both are free of Python side effects so
that the trainer can scan, vmap and shard them.
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import optax
from flax import struct

from agents import losses
from agents.buffer import Transition
from agents.config import SACConfig
from agents.networks import Actor, TwinCritic, squashed_mode, squashed_sample

__all__ = ["TrainState", "Networks", "make_networks", "init", "update", "policy_action"]


class Networks(NamedTuple):
    actor: Actor
    critic: TwinCritic
    actor_opt: optax.GradientTransformation
    critic_opt: optax.GradientTransformation
    alpha_opt: optax.GradientTransformation
    gamma: float
    tau: float
    target_entropy: float


@struct.dataclass
class TrainState:
    actor_params: dict
    critic_params: dict
    target_critic_params: dict
    log_alpha: jax.Array
    actor_opt_state: optax.OptState
    critic_opt_state: optax.OptState
    alpha_opt_state: optax.OptState
    updates: jax.Array  # gradient updates done


def make_networks(config: SACConfig, action_size: int) -> Networks:
    target = (-float(action_size) if config.target_entropy is None
              else float(config.target_entropy))
    return Networks(Actor(tuple(config.hidden_sizes), action_size),
                    TwinCritic(tuple(config.hidden_sizes)),
                    optax.adam(config.actor_lr), optax.adam(config.critic_lr),
                    optax.adam(config.alpha_lr), config.gamma, config.tau, target)


def init(key: chex.PRNGKey, nets: Networks, obs_size: int, action_size: int,
         init_alpha: float = 1.0) -> TrainState:
    actor_key, critic_key = jax.random.split(key)
    obs, act = jnp.zeros((1, obs_size)), jnp.zeros((1, action_size))
    actor_params = nets.actor.init(actor_key, obs)
    critic_params = nets.critic.init(critic_key, obs, act)
    log_alpha = jnp.asarray(jnp.log(init_alpha), jnp.float32)
    return TrainState(actor_params, critic_params, critic_params, log_alpha,
                      nets.actor_opt.init(actor_params), nets.critic_opt.init(critic_params),
                      nets.alpha_opt.init(log_alpha), jnp.zeros((), jnp.int32))


def policy_action(nets: Networks, actor_params, obs: jax.Array, key=None) -> jax.Array:
    """A sampled action (``key`` given) or the deterministic one (``key=None``)."""
    mean, log_std = nets.actor.apply(actor_params, obs)
    if key is None:
        return squashed_mode(mean)
    return squashed_sample(key, mean, log_std)[0]


def update(nets: Networks, state: TrainState, batch: Transition, key: chex.PRNGKey):
    """One gradient step of the critics, then the actor (on the updated critics), then
    the temperature; then Polyak averaging of the target critics."""
    chex.assert_rank(batch.reward, 1)
    next_key, actor_key = jax.random.split(key)
    alpha = jnp.exp(state.log_alpha)

    mean, log_std = nets.actor.apply(state.actor_params, batch.next_obs)
    next_action, next_log_prob = squashed_sample(next_key, mean, log_std)
    next_q = nets.critic.apply(state.target_critic_params, batch.next_obs, next_action)
    target = losses.soft_target(batch.reward, batch.discount, nets.gamma, next_q,
                                next_log_prob, alpha)

    def critic_objective(params):
        q = nets.critic.apply(params, batch.obs, batch.action)
        return losses.critic_loss(q, target), q

    (critic_loss, q), grads = jax.value_and_grad(critic_objective, has_aux=True)(
        state.critic_params)
    steps, critic_opt_state = nets.critic_opt.update(grads, state.critic_opt_state,
                                                     state.critic_params)
    critic_params = optax.apply_updates(state.critic_params, steps)

    def actor_objective(params):
        mean, log_std = nets.actor.apply(params, batch.obs)
        action, log_prob = squashed_sample(actor_key, mean, log_std)
        q_pi = nets.critic.apply(critic_params, batch.obs, action)
        return losses.actor_loss(q_pi, log_prob, alpha), log_prob

    (actor_loss, log_prob), grads = jax.value_and_grad(actor_objective, has_aux=True)(
        state.actor_params)
    steps, actor_opt_state = nets.actor_opt.update(grads, state.actor_opt_state,
                                                   state.actor_params)
    actor_params = optax.apply_updates(state.actor_params, steps)

    alpha_loss, grad = jax.value_and_grad(losses.alpha_loss)(state.log_alpha, log_prob,
                                                             nets.target_entropy)
    steps, alpha_opt_state = nets.alpha_opt.update(grad, state.alpha_opt_state,
                                                   state.log_alpha)
    log_alpha = optax.apply_updates(state.log_alpha, steps)

    target_critic_params = optax.incremental_update(critic_params,
                                                    state.target_critic_params, nets.tau)
    new = TrainState(actor_params, critic_params, target_critic_params, log_alpha,
                     actor_opt_state, critic_opt_state, alpha_opt_state, state.updates + 1)
    metrics = {"critic_loss": critic_loss, "actor_loss": actor_loss,
               "alpha_loss": alpha_loss, "alpha": alpha, "q_mean": jnp.mean(q),
               "entropy": -jnp.mean(log_prob)}
    return new, metrics
