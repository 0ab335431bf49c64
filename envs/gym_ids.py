"""The gymnasium ids of the six benchmarks with the STL reward: ``jaxstl/Hopper-v5`` and so
on, registered when ``envs`` is imported (gymnasium's own ``module:id`` form,
``gymnasium.make("envs:jaxstl/Hopper-v5")``, imports it first). Each takes ``semantics=``,
``spec=``, ``safety=``, ``monitor=``, ``spec_form=`` and the gymnasium env's own keyword
arguments; :func:`envs.gym.base_for_stl` and :func:`envs.gym.stl_reward_outside_time_limit`
build it. Registering imports only gymnasium (the
envs are built on ``make``)."""

from __future__ import annotations

from envs.specs import ENV_SPECS

__all__ = ["GYM_IDS", "register_gym_ids"]

GYM_IDS = {name: f"jaxstl/{spec.gym_id}" for name, spec in ENV_SPECS.items()}
"""Benchmark name -> its gymnasium id with the STL reward."""


def register_gym_ids() -> None:
    """Register :data:`GYM_IDS` with gymnasium (once; nothing where it is not installed)."""
    try:
        import gymnasium
    except ImportError:   # the engine-only install
        return
    for name, gym_id in GYM_IDS.items():
        if gym_id not in gymnasium.registry:
            # no time limit of our own: the wrapped gymnasium env keeps its 1000 steps.
            # The STL wrapper is an additional wrapper, which gymnasium.make applies outside
            # the TimeLimit that a max_episode_steps= argument adds: so it sees that
            # truncation and reports the episode (an entry point's wrapper would sit inside)
            stl = gymnasium.envs.registration.WrapperSpec(
                name="STLReward", entry_point="envs.gym:stl_reward_outside_time_limit",
                kwargs={})
            gymnasium.register(gym_id, entry_point="envs.gym:base_for_stl",
                               kwargs={"base_id": ENV_SPECS[name].gym_id},
                               max_episode_steps=None, disable_env_checker=False,
                               additional_wrappers=(stl,))
