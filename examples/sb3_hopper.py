"""Stable-Baselines3's SAC on Hopper with the STL reward, then SAT over stochastic episodes.

    pip install torch==2.13.0 stable-baselines3==2.9.2   # a CPU torch: see docs/gymnasium.md
    python examples/sb3_hopper.py --steps 300000          # hours on a 2-core CPU

The env is the registered id ``jaxstl/Hopper-v5``: gymnasium's Hopper whose reward is the
online robustness of the paper's Hopper spec (``--semantics``, or your own ``--spec``). At
each episode's end ``info["stl_episode"]`` carries that episode's SAT, MoS and STL return;
a callback collects them during training, and the evaluation prints them with the distance
covered. Gym's unhealthy termination is off, as in the paper's evaluation: a fall is a
violation the spec sees, not an early exit.
"""
from __future__ import annotations

import argparse
import statistics
import sys

import gymnasium as gym
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback

import envs  # noqa: F401  (importing envs registers the jaxstl/<Env>-v5 ids)


class STLEpisodes(BaseCallback):
    """Keeps the ``info["stl_episode"]`` of every episode that ends during training."""

    def __init__(self):
        super().__init__()
        self.episodes: list[dict] = []

    def _on_step(self) -> bool:
        self.episodes += [info["stl_episode"] for info in self.locals["infos"]
                          if "stl_episode" in info]
        return True


def make_env(args) -> gym.Env:
    return gym.make("jaxstl/Hopper-v5", semantics=args.semantics, spec=args.spec,
                    episode_steps=args.episode_steps, terminate_when_unhealthy=False)


def evaluate(model: SAC, env: gym.Env, episodes: int, seed: int) -> list[dict]:
    """Each episode's STL statistics and distance covered (final torso x, m), with
    sampled actions (the paper scores stochastic episodes)."""
    out = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=False)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        out.append({**info["stl_episode"], "dc": float(info["x_position"])})
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300_000, help="env steps of training")
    parser.add_argument("--semantics", default="sss", help="the reward's STL semantics")
    parser.add_argument("--spec", default=None, help="an STL spec of your own (default: "
                        "the paper's Hopper spec); `jaxstl envs hopper` lists its signals")
    parser.add_argument("--episode-steps", type=int, default=1000, help="episode length")
    parser.add_argument("--learning-starts", type=int, default=10_000,
                        help="env steps of random actions before learning")
    parser.add_argument("--eval-episodes", type=int, default=20,
                        help="stochastic episodes scored after training")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    env = make_env(args)
    model = SAC("MlpPolicy", env, learning_starts=args.learning_starts, seed=args.seed,
                verbose=0)
    log = STLEpisodes()
    model.learn(total_timesteps=args.steps, callback=log)
    scored = evaluate(model, make_env(args), args.eval_episodes, seed=10_000 + args.seed)
    sat = sum(e["sat"] > 0 for e in scored)
    mos = statistics.fmean(e["mos"] for e in scored)
    dc = statistics.fmean(e["dc"] for e in scored)
    print(f"trained {args.steps} steps ({len(log.episodes)} episodes); "
          f"evaluation: SAT {sat}/{len(scored)}  MoS {mos:.3f}  DC {dc:.2f} m")
    return {"training": log.episodes, "evaluation": scored, "sat": sat, "mos": mos, "dc": dc}


if __name__ == "__main__":
    main(sys.argv[1:])
