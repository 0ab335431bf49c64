"""A trained controller as a plain function: ``load_controller(run_dir)`` returns a jitted
``act(obs) -> action`` for the run's env, to deploy or to roll out in your own code.

    import jax, envs
    from agents import load_controller

    act = load_controller("results/satisfy/hopper", which="best")
    env = envs.make("hopper", semantics="classical")
    state = env.reset(jax.random.PRNGKey(0))
    for _ in range(1000):
        state = env.step(state, act(state.obs))
"""

from __future__ import annotations

import functools
import os
from typing import Callable, Optional

import jax

from agents import sac
from agents.policies import load_policy
from agents.rundir import policy_file

__all__ = ["load_controller"]


def load_controller(run_dir: str, which: Optional[str] = None, semantics: str = "sss",
                    seed: int = 0, deterministic: bool = True) -> Callable:
    """The actor of one run of ``run_dir`` as a jitted function.

    ``which``: the ``"best"`` policy kept by the evaluations during training, or the
    ``"last"`` one (default: the best where the run kept one, else, ``eval_every = 0``, the
    last); ``semantics`` and ``seed``: which of the run's actors. With
    ``deterministic`` (the default) ``act(obs)`` returns the actor's mean action squashed
    into [-1, 1]; else ``act(obs, key)`` samples it. ``obs`` is one observation or a batch
    (any leading axes). A name the run does not hold is a ValueError listing what it has."""
    if which is None:
        which = "best" if os.path.isfile(policy_file(run_dir, "best")) else "last"
    config, meta, params = load_policy(run_dir, which)
    if semantics not in params:
        raise ValueError(f"{run_dir} has no {semantics!r} policy; it has "
                         f"{', '.join(params)}")
    index = seed - meta["seed"]
    if not 0 <= index < meta["seeds"]:
        raise ValueError(f"{run_dir} has no seed {seed}; its seeds are "
                         f"{meta['seed']}..{meta['seed'] + meta['seeds'] - 1}")
    actor = params[semantics][index]
    program = _acting(sac.make_networks(config, meta["action_size"]).actor, deterministic)
    # the parameters are an argument of the one program per network shape, not constants
    # baked into a new compile: a second load (another run, seed or policy) compiles nothing
    return functools.partial(program, actor)


@functools.lru_cache(maxsize=32)
def _acting(actor, deterministic: bool):
    """The jitted ``(params, obs[, key]) -> action`` of an actor network (flax modules
    compare by their fields, so equal networks share it)."""
    if deterministic:
        return jax.jit(lambda params, obs: sac.actor_action(actor, params, obs))
    return jax.jit(lambda params, obs, key: sac.actor_action(actor, params, obs, key))
