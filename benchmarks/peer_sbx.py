"""The peer learner: sbx's CrossQ on gymnasium's MuJoCo env, rewarded by our STL wrapper.

    python benchmarks/peer_sbx.py --env hopper [--spec TEXT] [--safety TEXT] --minutes 30 \\
        --out DIR [--semantics sss] [--spec-margin 0] [--safety-break-weight 1] \\
        [--eval-every 10000] [--eval-episodes 10] [--episodes 100] [--seed 0]

What ``benchmarks/peer_crossq.py`` and ``benchmarks/unseen_specs.py`` run beside
``jaxstl train``. sbx's ``CrossQ`` (256-wide actor and critics, sbx's other defaults) trains
on ``ENV-v5`` (C MuJoCo, gym's unhealthy termination off, 1000-step episodes) wrapped in
``envs.gym.STLReward(spec, semantics=...)`` (``--semantics``: the reward ours trains on for
the spec; ``sss`` by default; ``--spec-margin``: the reward read with that much to spare,
as ours' ``--spec-margin`` trains; ``--safety-break-weight``: a break of its safety part
counting that many times its size, as ours'), until ``--minutes`` of wall-clock from this
process's start. Every ``--eval-every`` env steps it is scored on ``--eval-episodes``
stochastic episodes (the same reset seeds each time), and the best policy so far is kept by
our rule's order (SAT first, then MoS). At the end the best and the last policies are each
scored on ``--episodes`` fresh stochastic episodes.

Scored as ``jaxstl evaluate`` scores ours: SAT = episodes whose safety part (``--safety``,
default the spec's top-level ``always`` part) has positive classical online robustness at
every step; DC = the final x position (Ant: the xy distance from the origin); MoS = the mean
classical online robustness of the spec. Writes ``DIR/metrics.csv`` (one row per
evaluation: env steps, wall-clock, SAT, DC, MoS), ``DIR/result.json`` and the two actors'
variables, parameters and batch statistics (``DIR/policy-best.msgpack``,
``DIR/policy-last.msgpack``, flax serialisation).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

STARTED = time.perf_counter()   # the budget counts the imports and the env's construction

import numpy as np  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

# the gymnasium info field that holds each env's DC
DC_FIELD = {"ant": "distance_from_origin"}
# gymnasium envs without an unhealthy termination to turn off
NO_HEALTH_CHECK = ("halfcheetah", "swimmer")


def make_env(env: str, semantics: str, spec, safety, margin: float = 0.0,
             safety_break_weight: float = 1.0):
    from envs.gym import make_stl_env
    from envs.specs import get_spec

    kwargs = {} if env in NO_HEALTH_CHECK else {"terminate_when_unhealthy": False}
    return make_stl_env(get_spec(env).gym_id, semantics=semantics, spec=spec, safety=safety,
                        episode_steps=1000, margin=margin,
                        safety_break_weight=safety_break_weight, **kwargs)


def score(model, env, episodes: int, first_seed: int, dc_field: str) -> dict:
    """SAT count, DC and MoS (mean, std) of ``episodes`` stochastic episodes of ``model``
    on ``env`` (an STLReward with classical semantics), resets seeded ``first_seed, ...``."""
    sat, dc, mos = [], [], []
    for e in range(episodes):
        obs, info = env.reset(seed=first_seed + e)
        safe, rewards = True, []
        while True:
            action, _ = model.predict(obs, deterministic=False)
            obs, reward, terminated, truncated, info = env.step(action)
            rewards.append(float(reward))
            if "stl_safety" in info:
                safe &= bool(info["stl_safety"] > 0)
            if terminated or truncated:
                break
        sat.append(safe)
        dc.append(float(info[dc_field]))
        mos.append(float(np.mean(rewards)))
    stat = lambda v: {"mean": float(np.mean(v)), "std": float(np.std(v))}  # noqa: E731
    return {"SAT": int(np.sum(sat)), "episodes": episodes, "DC": stat(dc), "MoS": stat(mos)}


def better(a: dict, b: dict) -> bool:
    """Is evaluation ``a`` better than ``b`` (SAT first, then mean MoS)?"""
    return (a["SAT"], a["MoS"]["mean"]) > (b["SAT"], b["MoS"]["mean"])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", required=True)
    parser.add_argument("--spec", default=None, help="default: the paper's spec")
    parser.add_argument("--safety", default=None, help="default: the spec's always part")
    parser.add_argument("--minutes", type=float, required=True)
    parser.add_argument("--semantics", default="sss", help="of the training reward")
    parser.add_argument("--spec-margin", type=float, default=0.0,
                        help="the training reward's spec tightened by this much (signal units)")
    parser.add_argument("--safety-break-weight", type=float, default=1.0,
                        help="a break of the training reward's safety part counts this many "
                             "times its size")
    parser.add_argument("--out", required=True)
    parser.add_argument("--eval-every", type=int, default=10_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    from jaxstl import semantics

    try:                                      # a wrong name is said before sbx is imported
        semantics(args.semantics)
    except ValueError as err:
        parser.error(f"--semantics: {err}")
    from envs.specs import check_spec_margin

    try:                                      # and a bad margin, the same way
        check_spec_margin(args.spec_margin)
    except ValueError as err:
        parser.error(f"--spec-margin: {err}")
    from jaxstl.syntax import check_break_weight

    try:
        check_break_weight(args.safety_break_weight)
    except ValueError as err:
        parser.error(f"--safety-break-weight: {err}")

    import flax.serialization
    from sbx import CrossQ
    from stable_baselines3.common.callbacks import BaseCallback

    from jaxstl.atomic import atomic_write, write_csv, write_json

    os.makedirs(args.out, exist_ok=True)
    dc_field = DC_FIELD.get(args.env, "x_position")
    train_env = make_env(args.env, args.semantics, args.spec, args.safety, args.spec_margin,
                         args.safety_break_weight)
    eval_env = make_env(args.env, "classical", args.spec, args.safety)   # as written
    deadline = STARTED + 60 * args.minutes
    rows, kept = [], {}

    def actor_variables(model) -> dict:
        # CrossQ's actor has batch renormalisation: its statistics are part of the policy
        state = model.policy.actor_state
        return {"params": state.params, "batch_stats": state.batch_stats}

    def actor_bytes(model) -> bytes:
        return flax.serialization.to_bytes(actor_variables(model))

    class Evaluations(BaseCallback):
        """Stops at the deadline; scores the policy every eval_every steps."""

        def _on_step(self) -> bool:
            if self.num_timesteps % args.eval_every == 0:
                result = score(self.model, eval_env, args.eval_episodes, 1_000_000, dc_field)
                row = {"env_steps": self.num_timesteps,
                       "wall_s": time.perf_counter() - STARTED, "SAT": result["SAT"],
                       "episodes": result["episodes"], "DC": result["DC"]["mean"],
                       "MoS": result["MoS"]["mean"]}
                rows.append(row)
                print(json.dumps(row), file=sys.stderr, flush=True)
                if not kept or better(result, kept["result"]):
                    kept.update(result=result, steps=self.num_timesteps,
                                params=actor_bytes(self.model))
            return time.perf_counter() < deadline

    model = CrossQ("MlpPolicy", train_env, policy_kwargs={"net_arch": [256, 256]},
                   seed=args.seed, verbose=0)
    model.learn(total_timesteps=100_000_000, callback=Evaluations())
    trained_s = time.perf_counter() - STARTED
    last_params = actor_bytes(model)

    final = {"last": score(model, eval_env, args.episodes, 2_000_000, dc_field)}
    final["last"]["policy_steps"] = int(model.num_timesteps)
    if kept:
        best = flax.serialization.from_bytes(actor_variables(model), kept["params"])
        model.policy.actor_state = model.policy.actor_state.replace(**best)
        final["best"] = score(model, eval_env, args.episodes, 2_000_000, dc_field)
        final["best"]["policy_steps"] = kept["steps"]
        with atomic_write(os.path.join(args.out, "policy-best.msgpack"), "wb") as fh:
            fh.write(kept["params"])
    with atomic_write(os.path.join(args.out, "policy-last.msgpack"), "wb") as fh:
        fh.write(last_params)
    columns = ["env_steps", "wall_s", "SAT", "episodes", "DC", "MoS"]
    write_csv(os.path.join(args.out, "metrics.csv"), columns,
              [[row[c] for c in columns] for row in rows])
    write_json(os.path.join(args.out, "result.json"), {
        "learner": "sbx CrossQ [256, 256]", "env": args.env, "spec": args.spec,
        "safety": args.safety, "semantics": args.semantics,
        "spec_margin": args.spec_margin, "safety_break_weight": args.safety_break_weight,
        "minutes": args.minutes,
        "seed": args.seed,
        "env_steps": int(model.num_timesteps), "trained_s": trained_s,
        "eval_every": args.eval_every, "eval_episodes": args.eval_episodes,
        "episodes": args.episodes, "final": final})
    return 0


if __name__ == "__main__":
    sys.exit(main())
