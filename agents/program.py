"""The SAC training loop as pure JAX: batched STL envs, the replay buffer and the gradient
updates inside one ``jit``.

One *run* is one seed of one semantics. Its whole state is a :class:`RunState`; one
*iteration* steps the run's ``num_envs`` envs once, writes their transitions, then does
``updates_per_step`` gradient updates. A *chunk* is ``config.iterations_per_log``
iterations between two host syncs, as one ``lax.scan`` (or, with ``driver='loop'``, a
Python loop over the jitted iteration).

:class:`Trainer` puts every run of a config into one program: the semantics (static
Python objects with their own envs) are unrolled inside one ``jit``, and the seeds of each
run one after another (``lax.map``, see ``Trainer._over_seeds``); with several devices
the seed axis is vmapped and sharded over them. The
learning-starts chunks (uniform random actions, no updates) are a second program.

The host loop that drives it (logs, evaluations, checkpoints) is :mod:`agents.train`; run
directories are :mod:`agents.rundir`; the command line is :mod:`agents.cli`.
"""

from __future__ import annotations

import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

import envs
from agents import buffer as replay
from agents import nstep, sac
from agents import metrics as metric_names
from agents.config import SACConfig

__all__ = ["RunState", "Trainer", "EPISODE_FIELDS", "return_freed_memory"]

EPISODE_FIELDS = metric_names.EPISODE_FIELDS


@struct.dataclass
class RunState:
    learner: sac.TrainState
    buffer: replay.ReplayBuffer
    env_state: Any
    key: jax.Array
    env_steps: jax.Array
    episode: dict   # running sums of the unfinished episodes, each [num_envs]
    pending: nstep.Pending  # per env: steps not yet written as n-step transitions


def _zeros_like_tree(tree):
    return jax.tree.map(jnp.zeros_like, tree)


class Trainer:
    """All runs of ``config`` (semantics x seeds) as one compiled program."""

    def __init__(self, config: SACConfig):
        self.config = config
        self.envs = tuple(
            envs.make(config.env, semantics=name, num_envs=config.num_envs,
                      episode_length=config.episode_length, backend=config.env_backend,
                      terminate_when_unhealthy=config.terminate_when_unhealthy,
                      terminate_when_unsafe=config.terminate_when_unsafe,
                      solver=config.solver or None, spec_form=config.spec_form,
                      margin=config.spec_margin,
                      safety_break_weight=config.safety_break_weight,
                      **config.env_spec, **config.env_options)
            for name in config.semantics)
        env = self.envs[0]
        self.obs_size, self.action_size = env.observation_size, env.action_size
        self.nets = sac.make_networks(config, self.action_size)
        self.seed_sharding = _seed_sharding(config.seeds)
        self._init = jax.jit(self._init_all)
        # one program for the learning-starts chunks and the training ones: whether a chunk
        # learns is an argument, so that start-up compiles the env and learner once
        self._chunk = jax.jit(self._chunk_all, donate_argnums=0)
        self._iteration = jax.jit(self._iteration_all, donate_argnums=0)
        self._compiled = None   # the chunk program compiled ahead of time (compile())

    # ---- one run -------------------------------------------------------------------
    def _init_run(self, env, key) -> RunState:
        learner_key, env_key, key = jax.random.split(key, 3)
        learner = sac.init(learner_key, self.nets, self.obs_size, self.action_size,
                           self.config.init_alpha)
        # no reset here: the first iteration restarts every stream of this state
        # (BatchedSTLEnv.unstarted), so that the chunk program holds the only copy of the
        # reset's physics, and this program none (time to first update,
        # benchmarks/trainer_footprint.py); the buffer's first frames are written then
        env_state = env.unstarted(env_key)
        buf = replay.init(self.config.replay_capacity, env_state.obs, self.action_size,
                          self.config.n_step)
        n = self.config.num_envs
        episode = {name: jnp.zeros(n, jnp.float32) for name in EPISODE_FIELDS}
        # the n-step queues carry observations as references into the buffer
        pending = jax.vmap(lambda _: nstep.init(self.config.n_step, None,
                                                self.action_size))(jnp.arange(n))
        return RunState(learner, buf, env_state, key, jnp.zeros((), jnp.int32), episode,
                        pending)

    def _iteration_run(self, env, run: RunState, acc: dict, learning, index):
        """One iteration; ``learning`` (a bool, traced) says whether the actor acts and the
        learner updates, or uniform random actions fill the buffer (learning starts);
        ``index`` (the number of updates done before it, the same for every seed, so
        unbatched under ``jax.vmap``) sets which of its updates also step the actor (the
        policy delay)."""
        cfg = self.config
        key, act_key, update_key = jax.random.split(run.key, 3)
        # the streams whose episode ended at the last iteration (every stream, before the
        # first) start anew; their new first observations replace the frames written then
        restarting = env.finished(run.env_state)
        env_state = env.restart_finished(run.env_state)
        buf = replay.restart_frames(run.buffer, env_state.obs, restarting)
        obs = env_state.obs

        def policy(key):
            keys = jax.random.split(key, cfg.num_envs)
            return jax.vmap(lambda o, k: sac.policy_action(self.nets, run.learner.actor_params,
                                                           o, k))(obs, keys)

        def explore(key):
            return jax.random.uniform(key, (cfg.num_envs, self.action_size), minval=-1.0,
                                      maxval=1.0)

        # a cond, not a where: the learning-starts chunks skip the actor's forward pass
        # (benchmarks/step_cost.py times those chunks)
        action = jax.lax.cond(learning, policy, explore, act_key)
        if cfg.terminate_when_unsafe_from:
            # the safety part ends episodes only from this many env steps on
            ends = jnp.full((cfg.num_envs,), run.env_steps >= cfg.terminate_when_unsafe_from)
            env_state = env_state.replace(
                info={**env_state.info, "unsafe_ends_episode": ends})
        nxt = env.step_without_restart(env_state, action)
        info = nxt.info
        terminated, truncated, valid = info["terminated"], info["truncated"], info["valid"]
        done = terminated | truncated
        # an episode that ended with a finite last observation keeps it in the buffer's
        # terminal ring; every other next observation is the next iteration's frame
        ended = done & valid
        obs_ref, next_ref = replay.refs(buf, ended)
        # n-step transitions leave the per-env queues as they complete (agents/nstep.py)
        pending, out, mask = jax.vmap(
            lambda p, *x: nstep.push(p, *x, gamma=cfg.gamma,
                                     absorbing=cfg.termination_value == "absorbing"))(
                run.pending, obs_ref, action, nxt.reward, terminated.astype(jnp.float32),
                next_ref, done, valid)
        flat = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), out)
        # the next frames are the steps' last observations: those of the streams that
        # restart are replaced at the next iteration (replay.restart_frames), before any
        # transition refers to them
        buf = replay.add(buf, flat, mask.reshape(-1), nxt.obs, info["terminal_obs"], ended)

        # episode bookkeeping: finished episodes' totals go to the chunk's accumulator
        episode = {"stl_return": run.episode["stl_return"] + nxt.reward,
                   # a step into non-finite physics has no meaningful default reward
                   "default_return": run.episode["default_return"]
                   + jnp.where(valid, nxt.metrics["default_reward"], 0.0),
                   "episode_length": run.episode["episode_length"] + 1.0}
        finished = done.astype(jnp.float32)
        acc = {**acc, "episodes": acc["episodes"] + jnp.sum(finished),
               "reward_sum": acc["reward_sum"] + jnp.sum(jnp.where(valid, nxt.reward, 0.0)),
               "nonfinite": acc["nonfinite"] + jnp.sum(nxt.metrics["nonfinite"]),
               **{name: acc[name] + jnp.sum(finished * episode[name]) for name in episode}}
        episode = {name: jnp.where(done, 0.0, value) for name, value in episode.items()}

        def updates(carry):
            def one_update(carry, xs):
                learner, sums = carry
                k, u = xs
                sample_key, update_key = jax.random.split(k)
                batch = replay.sample(buf, sample_key, cfg.batch_size)
                number = index + u
                actor_step = True if cfg.policy_delay == 1 else number % cfg.policy_delay == 0
                learner, metrics = sac.update(self.nets, learner, batch, update_key,
                                              actor_step)
                return (learner, jax.tree.map(jnp.add, sums, metrics)), None

            return jax.lax.scan(one_update, carry,
                                (jax.random.split(update_key, cfg.updates_per_step),
                                 jnp.arange(cfg.updates_per_step)))[0]

        sums = {name: acc[name] for name in _LOSS_FIELDS}
        learner, sums = jax.lax.cond(learning, updates, lambda carry: carry,
                                     (run.learner, sums))
        acc = {**acc, **sums}
        run = RunState(learner, buf, nxt, key, run.env_steps + cfg.num_envs, episode, pending)
        return run, acc

    def _chunk_run(self, env, run: RunState, learning, first_update):
        acc = _empty_accumulator()

        def body(carry, index):
            return self._iteration_run(env, *carry, learning, index), None

        u = self.config.updates_per_step
        (run, acc), _ = jax.lax.scan(
            body, (run, acc), first_update + u * jnp.arange(self.config.iterations_per_log))
        return run, acc

    # ---- all runs: semantics unrolled, seeds mapped --------------------------------
    def _over_seeds(self, fn, *args):
        """``fn`` over the leading seed axis of ``args``. On one device the seeds run one
        after another (``lax.map``; one seed: called directly): on a 2-core CPU no
        batching of the seeds made an update cheaper per seed (``jax.vmap``-ed CrossQ: 1.16x
        one unbatched seed's time, ``benchmarks/seed_batching.py``), and mapping keeps the
        memory of one seed's intermediates. Sharded over several devices they are vmapped,
        so that each device takes its share."""
        if self.seed_sharding is not None:
            return jax.vmap(fn)(*args)
        if self.config.seeds == 1:
            out = fn(*jax.tree.map(lambda x: x[0], args))
            return jax.tree.map(lambda x: x[None], out)
        return jax.lax.map(lambda a: fn(*a), args)

    def _init_all(self, keys):
        return tuple(self._over_seeds(lambda k, e=env: self._init_run(e, k), keys)
                     for env in self.envs)

    def _chunk_all(self, runs, first_update, learning):
        out = [self._over_seeds(lambda r, e=env: self._chunk_run(e, r, learning, first_update),
                                run)
               for env, run in zip(self.envs, runs)]
        return tuple(r for r, _ in out), tuple(a for _, a in out)

    def _iteration_all(self, carry, index, learning):
        runs, accs = carry
        out = [self._over_seeds(lambda r, a, e=env: self._iteration_run(e, r, a, learning, index),
                                run, acc)
               for env, run, acc in zip(self.envs, runs, accs)]
        return tuple(r for r, _ in out), tuple(a for _, a in out)

    # ---- host-side API --------------------------------------------------------------
    def seed_keys(self) -> jax.Array:
        seeds = np.arange(self.config.seed, self.config.seed + self.config.seeds)
        keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(seeds))
        return self.place(keys)

    @property
    def runs_in_turn(self) -> int:
        """How many runs each device computes one after another: every semantics, and its
        seeds (or, sharded, the seeds of one device's share). A per-run time budget is this
        many times the program's."""
        devices = 1 if self.seed_sharding is None else self.seed_sharding.mesh.size
        return len(self.envs) * (self.config.seeds // devices)

    def place(self, tree):
        """Put a tree with a leading seed axis on the devices (sharded when several)."""
        if self.seed_sharding is None:
            return tree
        return jax.device_put(tree, self.seed_sharding)

    def init(self):
        """The initial state of every run: a tuple (per semantics) of RunStates with a
        leading seed axis."""
        return self._init(self.seed_keys())

    def chunk(self, runs, train: bool, env_steps: int = 0):
        """Advance every run by one chunk starting at ``env_steps``; returns (runs,
        accumulators), the latter summed over the chunk (see :func:`summarise`)."""
        cfg = self.config
        iterations_before = max(env_steps - cfg.learning_starts, 0) // cfg.num_envs
        # the policy delay's phase: only its remainder matters (and it fits in int32)
        first = jnp.asarray(iterations_before * cfg.updates_per_step % cfg.policy_delay,
                            jnp.int32)
        learning = jnp.asarray(bool(train))
        if self.config.driver == "scan":
            program = self._chunk if self._compiled is None else self._compiled
            return program(runs, first, learning)
        n = self.config.seeds
        accs = tuple(jax.tree.map(lambda x: jnp.broadcast_to(x, (n,)), _empty_accumulator())
                     for _ in self.envs)
        carry = (runs, self.place(accs))
        for index in range(self.config.iterations_per_log):
            number = first + index * cfg.updates_per_step
            carry = self._iteration(carry, number, learning)
        return carry

    def compile(self, runs) -> float:
        """Compile the chunk program for ``runs`` now (ahead of the first chunk, which then
        runs without compiling); returns the seconds it took. With ``driver='loop'`` the
        iteration compiles at its first call instead (0 s here)."""
        if self.config.driver != "scan" or self._compiled is not None:
            return 0.0
        start = time.perf_counter()
        self._compiled = self._chunk.lower(runs, jnp.zeros((), jnp.int32),
                                           jnp.asarray(True)).compile()
        return_freed_memory()
        return time.perf_counter() - start

    def abstract_runs(self):
        """Shapes and dtypes of ``init()``'s output (for restoring checkpoints)."""
        return jax.eval_shape(self._init_all, self.seed_keys())


def return_freed_memory() -> None:
    """Give back to the system the memory that XLA's compiles have freed: glibc keeps it
    in its arenas otherwise, and a five-semantics Hopper cell held 1.2 GB of it after its
    compiles (``benchmarks/compile_memory.py``: 2.88 -> 1.66 GiB after the chunk compile).
    A no-op where the C library has no ``malloc_trim``."""
    import ctypes

    try:
        trim = ctypes.CDLL("libc.so.6").malloc_trim
    except (OSError, AttributeError):
        return
    trim(0)


_LOSS_FIELDS = metric_names.LOSS_FIELDS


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
        # actor metrics are summed over the actor steps only (every policy_delay-th update)
        count = -(-updates // config.policy_delay) if name in sac.ACTOR_METRICS else updates
        out[name] = acc[name] / count if train else float("nan")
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
