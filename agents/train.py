"""The SAC training loop as pure JAX: batched STL envs, the replay buffer and the gradient
updates inside one ``jit``.

One *run* is one seed of one semantics. Its whole state is a :class:`RunState`; one
*iteration* steps the run's ``num_envs`` envs once, writes their transitions, then does
``updates_per_step`` gradient updates. A *chunk* is ``config.iterations_per_log``
iterations between two host syncs, as one ``lax.scan`` (or, with ``driver='loop'``, a
Python loop over the jitted iteration).

:class:`Trainer` puts every run of a config into one program: the semantics (static
Python objects with their own envs) are unrolled inside one ``jit``, and the seeds of each
are ``jax.vmap``-ed; with several devices the seed axis is sharded over them. The
learning-starts chunks (uniform random actions, no updates) are a second program.

The command line, run directories, checkpoints and logs are in :mod:`agents.run`.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

import envs
from agents import buffer as replay
from agents import sac
from agents.config import SACConfig

__all__ = ["RunState", "Trainer", "EPISODE_FIELDS"]

EPISODE_FIELDS = ("stl_return", "default_return", "episode_length")


@struct.dataclass
class RunState:
    learner: sac.TrainState
    buffer: replay.ReplayBuffer
    env_state: Any
    key: jax.Array
    env_steps: jax.Array
    episode: dict   # running sums of the unfinished episodes, each [num_envs]


def _zeros_like_tree(tree):
    return jax.tree.map(jnp.zeros_like, tree)


class Trainer:
    """All runs of ``config`` (semantics x seeds) as one compiled program."""

    def __init__(self, config: SACConfig):
        self.config = config
        self.envs = tuple(
            envs.make(config.env, semantics=name, num_envs=config.num_envs,
                      episode_length=config.episode_length, backend=config.backend,
                      terminate_when_unhealthy=config.terminate_when_unhealthy,
                      solver=config.solver or None)
            for name in config.semantics)
        env = self.envs[0]
        self.obs_size, self.action_size = env.observation_size, env.action_size
        self.nets = sac.make_networks(config, self.action_size)
        self.seed_sharding = _seed_sharding(config.seeds)
        donate = dict(donate_argnums=0)
        self._init = jax.jit(self._init_all)
        self._chunk = {train: jax.jit(lambda runs, t=train: self._chunk_all(runs, t), **donate)
                       for train in (False, True)}
        self._iteration = {train: jax.jit(lambda runs, t=train: self._iteration_all(runs, t),
                                          **donate) for train in (False, True)}

    # ---- one run -------------------------------------------------------------------
    def _init_run(self, env, key) -> RunState:
        learner_key, env_key, key = jax.random.split(key, 3)
        learner = sac.init(learner_key, self.nets, self.obs_size, self.action_size,
                           self.config.init_alpha)
        buf = replay.init(self.config.buffer_size, self.obs_size, self.action_size)
        env_state = env.reset(env_key)
        n = self.config.num_envs
        episode = {name: jnp.zeros(n, jnp.float32) for name in EPISODE_FIELDS}
        return RunState(learner, buf, env_state, key, jnp.zeros((), jnp.int32), episode)

    def _iteration_run(self, env, run: RunState, acc: dict, train: bool):
        cfg = self.config
        key, act_key, update_key = jax.random.split(run.key, 3)
        obs = run.env_state.obs
        if train:
            act_keys = jax.random.split(act_key, cfg.num_envs)
            action = jax.vmap(lambda o, k: sac.policy_action(self.nets, run.learner.actor_params,
                                                             o, k))(obs, act_keys)
        else:
            action = jax.random.uniform(act_key, (cfg.num_envs, self.action_size),
                                        minval=-1.0, maxval=1.0)
        nxt = env.step(run.env_state, action)
        info = nxt.info
        terminated, truncated, valid = info["terminated"], info["truncated"], info["valid"]
        transition = replay.Transition(obs=obs, action=action, reward=nxt.reward,
                                       discount=1.0 - terminated.astype(jnp.float32),
                                       next_obs=info["terminal_obs"])
        buf = replay.add(run.buffer, transition, valid)

        # episode bookkeeping: finished episodes' totals go to the chunk's accumulator
        done = terminated | truncated
        episode = {"stl_return": run.episode["stl_return"] + nxt.reward,
                   "default_return": run.episode["default_return"]
                   + nxt.metrics["default_reward"],
                   "episode_length": run.episode["episode_length"] + 1.0}
        finished = done.astype(jnp.float32)
        acc = {**acc, "episodes": acc["episodes"] + jnp.sum(finished),
               "reward_sum": acc["reward_sum"] + jnp.sum(jnp.where(valid, nxt.reward, 0.0)),
               "nonfinite": acc["nonfinite"] + jnp.sum(nxt.metrics["nonfinite"]),
               **{name: acc[name] + jnp.sum(finished * episode[name]) for name in episode}}
        episode = {name: jnp.where(done, 0.0, value) for name, value in episode.items()}

        learner = run.learner
        if train:
            def one_update(carry, k):
                learner, sums = carry
                batch = replay.sample(buf, k, cfg.batch_size)
                learner, metrics = sac.update(self.nets, learner, batch, k)
                return (learner, jax.tree.map(jnp.add, sums, metrics)), None

            sums = {name: acc[name] for name in _LOSS_FIELDS}
            (learner, sums), _ = jax.lax.scan(
                one_update, (learner, sums), jax.random.split(update_key, cfg.updates_per_step))
            acc = {**acc, **sums}
        run = RunState(learner, buf, nxt, key, run.env_steps + cfg.num_envs, episode)
        return run, acc

    def _chunk_run(self, env, run: RunState, train: bool):
        acc = _empty_accumulator()

        def body(carry, _):
            return self._iteration_run(env, *carry, train), None

        (run, acc), _ = jax.lax.scan(body, (run, acc), None,
                                     length=self.config.iterations_per_log)
        return run, acc

    # ---- all runs: semantics unrolled, seeds vmapped --------------------------------
    def _init_all(self, keys):
        return tuple(jax.vmap(lambda k, e=env: self._init_run(e, k))(keys)
                     for env in self.envs)

    def _chunk_all(self, runs, train: bool):
        out = [jax.vmap(lambda r, e=env: self._chunk_run(e, r, train))(run)
               for env, run in zip(self.envs, runs)]
        return tuple(r for r, _ in out), tuple(a for _, a in out)

    def _iteration_all(self, carry, train: bool):
        runs, accs = carry
        out = [jax.vmap(lambda r, a, e=env: self._iteration_run(e, r, a, train))(run, acc)
               for env, run, acc in zip(self.envs, runs, accs)]
        return tuple(r for r, _ in out), tuple(a for _, a in out)

    # ---- host-side API --------------------------------------------------------------
    def seed_keys(self) -> jax.Array:
        seeds = np.arange(self.config.seed, self.config.seed + self.config.seeds)
        keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(seeds))
        return self.place(keys)

    def place(self, tree):
        """Put a tree with a leading seed axis on the devices (sharded when several)."""
        if self.seed_sharding is None:
            return tree
        return jax.device_put(tree, self.seed_sharding)

    def init(self):
        """The initial state of every run: a tuple (per semantics) of RunStates with a
        leading seed axis."""
        return self._init(self.seed_keys())

    def chunk(self, runs, train: bool):
        """Advance every run by one chunk; returns (runs, accumulators), the latter summed
        over the chunk (see :func:`summarise`)."""
        if self.config.driver == "scan":
            return self._chunk[train](runs)
        n = self.config.seeds
        accs = tuple(jax.tree.map(lambda x: jnp.broadcast_to(x, (n,)), _empty_accumulator())
                     for _ in self.envs)
        carry = (runs, self.place(accs))
        for _ in range(self.config.iterations_per_log):
            carry = self._iteration[train](carry)
        return carry

    def abstract_runs(self):
        """Shapes and dtypes of ``init()``'s output (for restoring checkpoints)."""
        return jax.eval_shape(self._init_all, self.seed_keys())


_LOSS_FIELDS = ("critic_loss", "actor_loss", "alpha_loss", "alpha", "q_mean", "entropy")


def _empty_accumulator() -> dict:
    names = ("episodes", "reward_sum", "nonfinite") + EPISODE_FIELDS + _LOSS_FIELDS
    return {name: jnp.zeros((), jnp.float32) for name in names}


def summarise(acc: dict, config: SACConfig, train: bool) -> dict:
    """Host-side means of one chunk's accumulator for one run (a dict of floats)."""
    acc = {k: float(v) for k, v in acc.items()}
    episodes = acc["episodes"]
    out = {"episodes": int(episodes), "nonfinite": int(acc["nonfinite"]),
           "mean_reward": acc["reward_sum"] / (config.iterations_per_log * config.num_envs)}
    for name in EPISODE_FIELDS:
        out[name] = acc[name] / episodes if episodes else float("nan")
    updates = config.iterations_per_log * config.updates_per_step
    for name in _LOSS_FIELDS:
        out[name] = acc[name] / updates if train else float("nan")
    return out


def _seed_sharding(seeds: int):
    devices = jax.devices()
    if len(devices) < 2:
        return None
    count = max(d for d in range(1, len(devices) + 1) if seeds % d == 0)
    if count < 2:
        return None
    mesh = jax.sharding.Mesh(np.array(devices[:count]), ("seeds",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("seeds"))


if __name__ == "__main__":  # python -m agents.train
    import sys

    from agents.run import main

    sys.exit(main())
