"""A CleanRL-style single-file SAC (PyTorch) on ``jaxstl/Hopper-v5``, printing SAT as it trains.

    pip install torch==2.13.0        # a CPU torch: see docs/gymnasium.md
    python examples/cleanrl_sac_hopper.py --env-id jaxstl/Hopper-v5 --total-timesteps 300000

Every hyperparameter is a field of ``Args`` below, each with its one-line meaning, and a
``--flag`` of the same name. The env comes from ``gymnasium.make_vec`` with our registered
id, so its reward is the online STL robustness (``--semantics``, ``--spec``); each ended
episode's ``info["stl_episode"]`` (SAT, MoS, STL return, length), masked per sub-env by
``info["_stl_episode"]``, is printed the way CleanRL prints ``info["episode"]``.
"""
from __future__ import annotations

import argparse
import dataclasses
import random
import sys
import time
from typing import Optional

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

import envs  # noqa: F401  (importing envs registers the jaxstl/<Env>-v5 ids)


@dataclasses.dataclass
class Args:
    env_id: str = "jaxstl/Hopper-v5"
    """the registered gymnasium id (jaxstl/<Env>-v5)"""
    semantics: str = "sss"
    """the reward's STL semantics"""
    spec: Optional[str] = None
    """an STL spec of your own (default: the env's paper spec)"""
    episode_steps: int = 1000
    """steps per episode"""
    total_timesteps: int = 300_000
    """env steps of training, all sub-envs together"""
    num_envs: int = 1
    """parallel sub-envs"""
    buffer_size: int = 1_000_000
    """replay capacity in transitions"""
    gamma: float = 0.99
    """discount"""
    tau: float = 0.005
    """Polyak step of the target critics"""
    batch_size: int = 256
    """transitions per update"""
    learning_starts: int = 5_000
    """env steps of uniform random actions before learning"""
    policy_lr: float = 3e-4
    """actor learning rate"""
    q_lr: float = 1e-3
    """critic learning rate"""
    policy_frequency: int = 2
    """critic updates per actor update (the actor then takes that many steps)"""
    alpha_lr: float = 1e-3
    """learning rate of the log-temperature (tuned towards entropy -action_size)"""
    seed: int = 1
    """seed of numpy, torch and the envs"""


class SoftQ(nn.Module):
    def __init__(self, obs_size: int, action_size: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(obs_size + action_size, 256), nn.ReLU(),
                                 nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, 1))

    def forward(self, obs, action):
        return self.net(torch.cat([obs, action], 1))


class Actor(nn.Module):
    LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0

    def __init__(self, obs_size: int, action_space: gym.spaces.Box):
        super().__init__()
        self.trunk = nn.Sequential(nn.Linear(obs_size, 256), nn.ReLU(), nn.Linear(256, 256),
                                   nn.ReLU())
        size = action_space.shape[0]
        self.mean, self.log_std = nn.Linear(256, size), nn.Linear(256, size)
        self.register_buffer("scale", torch.tensor((action_space.high - action_space.low) / 2,
                                                   dtype=torch.float32))
        self.register_buffer("bias", torch.tensor((action_space.high + action_space.low) / 2,
                                                  dtype=torch.float32))

    def forward(self, obs):
        """(sampled action, its log-probability, the mean action), tanh-squashed."""
        h = self.trunk(obs)
        mean = self.mean(h)
        # tanh keeps the log-std inside its bounds smoothly, without a clip's zero gradient
        log_std = torch.tanh(self.log_std(h))
        log_std = self.LOG_STD_MIN + 0.5 * (self.LOG_STD_MAX - self.LOG_STD_MIN) * (log_std + 1)
        normal = torch.distributions.Normal(mean, log_std.exp())
        u = normal.rsample()
        squashed = torch.tanh(u)
        # change of variables through tanh and the scale; 1e-6 keeps log() finite at |a| = 1
        log_prob = normal.log_prob(u) - torch.log(self.scale * (1 - squashed.pow(2)) + 1e-6)
        return (squashed * self.scale + self.bias, log_prob.sum(1, keepdim=True),
                torch.tanh(mean) * self.scale + self.bias)


class Replay:
    """A ring buffer of transitions in preallocated NumPy arrays."""

    def __init__(self, capacity: int, obs_size: int, action_size: int):
        self.obs = np.zeros((capacity, obs_size), np.float32)
        self.next_obs = np.zeros((capacity, obs_size), np.float32)
        self.actions = np.zeros((capacity, action_size), np.float32)
        self.rewards = np.zeros((capacity, 1), np.float32)
        self.terminated = np.zeros((capacity, 1), np.float32)
        self.capacity, self.size, self.position = capacity, 0, 0

    def add(self, obs, action, reward, next_obs, terminated) -> None:
        i = self.position
        self.obs[i], self.actions[i], self.rewards[i] = obs, action, reward
        self.next_obs[i], self.terminated[i] = next_obs, terminated
        self.position = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, n: int, rng: np.random.Generator):
        idx = rng.integers(0, self.size, n)
        return [torch.as_tensor(a[idx]) for a in
                (self.obs, self.actions, self.rewards, self.next_obs, self.terminated)]


def parse_args(argv) -> Args:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for field in dataclasses.fields(Args):
        kind = {int: int, float: float}.get(type(field.default), str)
        parser.add_argument("--" + field.name.replace("_", "-"), type=kind,
                            default=field.default)
    return Args(**vars(parser.parse_args(argv)))


def main(argv=None) -> list[dict]:
    """Train; return every ended episode's ``info["stl_episode"]`` (with its env step)."""
    args = parse_args(argv)
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    vec = gym.make_vec(args.env_id, num_envs=args.num_envs, vectorization_mode="sync",
                       semantics=args.semantics, spec=args.spec,
                       episode_steps=args.episode_steps, terminate_when_unhealthy=False)
    obs_size = vec.single_observation_space.shape[0]
    space = vec.single_action_space
    action_size = space.shape[0]

    actor = Actor(obs_size, space)
    qf1, qf2 = SoftQ(obs_size, action_size), SoftQ(obs_size, action_size)
    qf1_target, qf2_target = SoftQ(obs_size, action_size), SoftQ(obs_size, action_size)
    qf1_target.load_state_dict(qf1.state_dict())
    qf2_target.load_state_dict(qf2.state_dict())
    q_optimizer = torch.optim.Adam(list(qf1.parameters()) + list(qf2.parameters()), lr=args.q_lr)
    actor_optimizer = torch.optim.Adam(actor.parameters(), lr=args.policy_lr)
    target_entropy = -float(action_size)
    log_alpha = torch.zeros(1, requires_grad=True)
    alpha_optimizer = torch.optim.Adam([log_alpha], lr=args.alpha_lr)
    alpha = log_alpha.exp().item()

    replay = Replay(args.buffer_size, obs_size, action_size)
    obs, _ = vec.reset(seed=args.seed)
    vec.action_space.seed(args.seed)
    reset_now = np.zeros(args.num_envs, bool)   # sub-envs that this step resets (NEXT_STEP)
    episodes, start = [], time.time()
    for step in range(0, args.total_timesteps, args.num_envs):
        if step < args.learning_starts:
            actions = vec.action_space.sample()
        else:
            with torch.no_grad():
                actions = actor(torch.as_tensor(obs, dtype=torch.float32))[0].numpy()
        next_obs, rewards, terminated, truncated, infos = vec.step(actions)
        if "_stl_episode" in infos:
            for i in np.flatnonzero(infos["_stl_episode"]):
                stats = {k: float(v[i]) for k, v in infos["stl_episode"].items()}
                episodes.append({**stats, "step": step})
                print(f"step={step} SAT={stats['sat']:.0f} MoS={stats['mos']:.3f} "
                      f"stl_return={stats['stl_return']:.1f} length={stats['length']:.0f}")
        for i in range(args.num_envs):
            # gymnasium's NEXT_STEP autoreset: the step after an episode's end only returns
            # the reset state; it is no transition of either episode
            if not reset_now[i]:
                replay.add(obs[i], actions[i], rewards[i], next_obs[i], terminated[i])
        reset_now = np.logical_or(terminated, truncated)
        obs = next_obs

        if step < args.learning_starts:
            continue
        b_obs, b_actions, b_rewards, b_next, b_terminated = replay.sample(args.batch_size, rng)
        with torch.no_grad():
            next_actions, next_log_prob, _ = actor(b_next)
            q_next = torch.min(qf1_target(b_next, next_actions), qf2_target(b_next, next_actions))
            target = b_rewards + (1 - b_terminated) * args.gamma * (q_next - alpha * next_log_prob)
        q_loss = F.mse_loss(qf1(b_obs, b_actions), target) + F.mse_loss(qf2(b_obs, b_actions), target)
        q_optimizer.zero_grad()
        q_loss.backward()
        q_optimizer.step()

        if step % args.policy_frequency == 0:
            # delayed, as in TD3: as many actor steps as critic steps went by
            for _ in range(args.policy_frequency):
                new_actions, log_prob, _ = actor(b_obs)
                q = torch.min(qf1(b_obs, new_actions), qf2(b_obs, new_actions))
                actor_loss = (alpha * log_prob - q).mean()
                actor_optimizer.zero_grad()
                actor_loss.backward()
                actor_optimizer.step()
                with torch.no_grad():
                    _, log_prob, _ = actor(b_obs)
                alpha_loss = (-log_alpha.exp() * (log_prob + target_entropy)).mean()
                alpha_optimizer.zero_grad()
                alpha_loss.backward()
                alpha_optimizer.step()
                alpha = log_alpha.exp().item()

        with torch.no_grad():
            for net, target_net in ((qf1, qf1_target), (qf2, qf2_target)):
                for p, tp in zip(net.parameters(), target_net.parameters()):
                    tp.mul_(1 - args.tau).add_(args.tau * p)

    vec.close()
    recent = episodes[-10:]
    if recent:
        sat = sum(e["sat"] > 0 for e in recent)
        print(f"{args.total_timesteps} steps in {time.time() - start:.0f} s; last "
              f"{len(recent)} episodes: SAT {sat}/{len(recent)}, "
              f"MoS {np.mean([e['mos'] for e in recent]):.3f}")
    return episodes


if __name__ == "__main__":
    main(sys.argv[1:])
