"""The learners: SAC and CrossQ, one immutable TrainState and a pure ``update``.

``init(key, nets, obs_size, action_size) -> TrainState`` and
``update(nets, state, batch, key, actor_step) -> (state, metrics)``; both are free of Python
side effects so that the trainer can scan, vmap and shard them.

- **SAC** (Haarnoja et al. 2018): twin critics with Polyak-averaged target critics.
- **CrossQ** (Bhatt et al., ICLR 2024): batch renormalisation in the critics and the actor,
  no target critics: the critics run once, jointly, over ``(s, a)`` and ``(s', a')`` in
  training mode, so that both halves are normalised with the same batch statistics (with
  separate passes the statistics of ``s'`` and of ``s`` differ, and it does not learn).

The actor (and the temperature) step only where ``actor_step`` is true: the policy delay.
The trainer derives it from an update counter that is the same for every seed, so that
under ``jax.vmap`` it stays a real branch and a skipped actor update costs nothing.

Parameters are Flax variable dicts (``{"params": ...}``, plus ``"batch_stats"`` with batch
renormalisation); the optimisers see only ``"params"``.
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

__all__ = ["TrainState", "Networks", "make_networks", "init", "update", "policy_action",
           "ACTOR_METRICS"]

ACTOR_METRICS = ("actor_loss", "alpha_loss", "entropy")
"""Metrics computed only on actor steps (averaged over those)."""


class Networks(NamedTuple):
    actor: Actor
    critic: TwinCritic
    actor_opt: optax.GradientTransformation
    critic_opt: optax.GradientTransformation
    alpha_opt: optax.GradientTransformation
    tau: float
    target_entropy: float
    crossq: bool   # joint critic pass in training mode, no target critics


@struct.dataclass
class TrainState:
    actor_params: dict          # Flax variables of the actor
    critic_params: dict         # Flax variables of the twin critics
    target_critic_params: dict  # SAC: Polyak average of critic_params; CrossQ: empty
    log_alpha: jax.Array
    actor_opt_state: optax.OptState
    critic_opt_state: optax.OptState
    alpha_opt_state: optax.OptState
    updates: jax.Array  # critic updates done


def make_networks(config: SACConfig, action_size: int) -> Networks:
    target = (-float(action_size) if config.target_entropy is None
              else float(config.target_entropy))
    crossq = config.algorithm == "crossq"
    actor_warmup, critic_warmup = config.renorm_warmup_calls
    norm = dict(batch_renorm=crossq, momentum=config.renorm_momentum)
    adam = lambda lr: optax.adam(lr, b1=config.adam_beta1)  # noqa: E731
    return Networks(Actor(tuple(config.hidden_sizes), action_size, warmup_steps=actor_warmup,
                          **norm),
                    TwinCritic(tuple(config.critic_hidden_sizes or config.hidden_sizes),
                               warmup_steps=critic_warmup, **norm),
                    adam(config.actor_lr), adam(config.critic_lr), adam(config.alpha_lr),
                    config.tau, target, crossq)


def init(key: chex.PRNGKey, nets: Networks, obs_size: int, action_size: int,
         init_alpha: float = 1.0) -> TrainState:
    actor_key, critic_key = jax.random.split(key)
    obs, act = jnp.zeros((1, obs_size)), jnp.zeros((1, action_size))
    actor_params = nets.actor.init(actor_key, obs)
    critic_params = nets.critic.init(critic_key, obs, act)
    log_alpha = jnp.asarray(jnp.log(init_alpha), jnp.float32)
    return TrainState(actor_params, critic_params, {} if nets.crossq else critic_params,
                      log_alpha, nets.actor_opt.init(actor_params["params"]),
                      nets.critic_opt.init(critic_params["params"]),
                      nets.alpha_opt.init(log_alpha), jnp.zeros((), jnp.int32))


def policy_action(nets: Networks, actor_params, obs: jax.Array, key=None) -> jax.Array:
    """A sampled action (``key`` given) or the deterministic one (``key=None``), with the
    running statistics of any batch renormalisation."""
    return actor_action(nets.actor, actor_params, obs, key)


def actor_action(actor: Actor, actor_params, obs: jax.Array, key=None) -> jax.Array:
    """:func:`policy_action` of the actor network alone (what a deployed controller holds)."""
    mean, log_std = actor.apply(actor_params, obs)
    if key is None:
        return squashed_mode(mean)
    return squashed_sample(key, mean, log_std)[0]


def _apply_train(module, variables, *args):
    """Apply in training mode; returns (output, variables with updated batch stats)."""
    out, changed = module.apply(variables, *args, train=True, mutable=["batch_stats"])
    return out, {**variables, **changed}


def _step(opt, grads, opt_state, variables):
    steps, opt_state = opt.update(grads, opt_state, variables["params"])
    return {**variables, "params": optax.apply_updates(variables["params"], steps)}, opt_state


def update(nets: Networks, state: TrainState, batch: Transition, key: chex.PRNGKey,
           actor_step=True):
    """One gradient step of the critics; then, where ``actor_step``, of the actor (on the
    updated critics) and the temperature; then (SAC) Polyak averaging of the targets."""
    chex.assert_rank(batch.reward, 1)
    next_key, actor_key = jax.random.split(key)
    alpha = jnp.exp(state.log_alpha)

    mean, log_std = nets.actor.apply(state.actor_params, batch.next_obs)
    next_action, next_log_prob = squashed_sample(next_key, mean, log_std)

    def critic_objective(params):
        variables = {**state.critic_params, "params": params}
        if nets.crossq:
            both, variables = _apply_train(
                nets.critic, variables, jnp.concatenate([batch.obs, batch.next_obs]),
                jnp.concatenate([batch.action, next_action]))
            q, next_q = jnp.split(both, 2, axis=1)
        else:
            q, variables = _apply_train(nets.critic, variables, batch.obs, batch.action)
            next_q = nets.critic.apply(state.target_critic_params, batch.next_obs, next_action)
        target = losses.soft_target(batch.reward, batch.discount, next_q, next_log_prob, alpha)
        return losses.critic_loss(q, target), (q, variables)

    (critic_loss, (q, critic_vars)), grads = jax.value_and_grad(
        critic_objective, has_aux=True)(state.critic_params["params"])
    critic_params, critic_opt_state = _step(nets.critic_opt, grads, state.critic_opt_state,
                                            critic_vars)

    def actor_and_alpha(_):
        def actor_objective(params):
            (mean, log_std), variables = _apply_train(
                nets.actor, {**state.actor_params, "params": params}, batch.obs)
            action, log_prob = squashed_sample(actor_key, mean, log_std)
            q_pi = nets.critic.apply(critic_params, batch.obs, action)
            return losses.actor_loss(q_pi, log_prob, alpha), (log_prob, variables)

        (actor_loss, (log_prob, actor_vars)), grads = jax.value_and_grad(
            actor_objective, has_aux=True)(state.actor_params["params"])
        actor_params, actor_opt_state = _step(nets.actor_opt, grads, state.actor_opt_state,
                                              actor_vars)
        alpha_loss, grad = jax.value_and_grad(losses.alpha_loss)(
            state.log_alpha, log_prob, nets.target_entropy)
        steps, alpha_opt_state = nets.alpha_opt.update(grad, state.alpha_opt_state,
                                                       state.log_alpha)
        log_alpha = optax.apply_updates(state.log_alpha, steps)
        metrics = {"actor_loss": actor_loss, "alpha_loss": alpha_loss,
                   "entropy": -jnp.mean(log_prob)}
        return (actor_params, actor_opt_state, log_alpha, alpha_opt_state), metrics

    def skip(_):
        zero = jnp.zeros((), jnp.float32)
        return ((state.actor_params, state.actor_opt_state, state.log_alpha,
                 state.alpha_opt_state), {name: zero for name in ACTOR_METRICS})

    if actor_step is True:
        actor_out, actor_metrics = actor_and_alpha(None)
    else:
        actor_out, actor_metrics = jax.lax.cond(actor_step, actor_and_alpha, skip, None)
    actor_params, actor_opt_state, log_alpha, alpha_opt_state = actor_out

    if nets.crossq:
        target_critic_params = state.target_critic_params
    else:
        target_critic_params = optax.incremental_update(critic_params,
                                                        state.target_critic_params, nets.tau)
    new = TrainState(actor_params, critic_params, target_critic_params, log_alpha,
                     actor_opt_state, critic_opt_state, alpha_opt_state, state.updates + 1)
    metrics = {"critic_loss": critic_loss, "alpha": alpha, "q_mean": jnp.mean(q),
               **actor_metrics}
    return new, metrics
