"""What one env step costs on Brax's port of a benchmark against gymnasium's own model of
it (``--xml gym:NAME``), in one run: the STL env (``envs.STLEnv``) vmapped over the
trainer's 2 streams and driven by one jitted ``lax.scan`` of zero actions, best of three.

Gym's Hopper and Walker2d files integrate with RK4 and leave MuJoCo's solver at its
defaults (100 iterations, 50 line-search steps); Brax's ports use Euler and 4 iterations.
A third row runs gym's model with the solver set to the port's 4 iterations, so that the
two causes can be told apart.

    python benchmarks/model_cost.py [--envs hopper,walker2d] [--out FILE]
    python benchmarks/model_cost.py --ant-models brax,gym-start [--out FILE]

``--ant-models`` times Ant's models (``envs.specs.ANT_MODELS``) instead, each under the
solver the crossq preset trains Ant with, relative to the first: ``gym-start`` lets every
geom touch the floor, where Brax's model lets only the feet, and MJX computes every pair's
contact at every step (``benchmarks/results/ant_models.json``).
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp

import envs
from _common import ROOT, best_time
from agents.machine import machine_name
from jaxstl.atomic import write_json


def steps_per_second(name: str, num_envs: int, steps: int, solver=None, **options) -> dict:
    env = envs.make(name, semantics="sss", solver=solver, **options)
    keys = jax.random.split(jax.random.PRNGKey(0), num_envs)
    state = jax.block_until_ready(jax.jit(jax.vmap(env.reset))(keys))
    action = jnp.zeros((num_envs, env.action_size))
    rollout = jax.jit(lambda s: jax.lax.scan(
        lambda c, _: (jax.vmap(env.step)(c, action), None), s, None, length=steps)[0])
    jax.block_until_ready(rollout(state))   # compile
    seconds = best_time(lambda: rollout(state), 3) / steps
    model = env.env.sys.mj_model
    return {"env": name, "solver": solver or {}, "integrator": int(model.opt.integrator),
            "iterations": int(model.opt.iterations),
            "timestep": float(model.opt.timestep), "control_period": float(env.dt),
            "colliding_geoms": int((model.geom_contype != 0).sum()),
            "steps_per_s": num_envs / seconds, **options}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", default="hopper,walker2d")
    parser.add_argument("--num-envs", type=int, default=2)
    parser.add_argument("--steps", type=int, default=50, help="scan length per timing")
    parser.add_argument("--out", default=None,
                        help="default benchmarks/results/model_cost.json (ant_models.json)")
    parser.add_argument("--ant-models", default="",
                        help="Ant's models to time instead, e.g. brax,gym-start")
    args = parser.parse_args()
    if args.ant_models:
        return ant_models(args)
    args.out = args.out or str(ROOT / "benchmarks" / "results" / "model_cost.json")
    rows = []
    for name in args.envs.split(","):
        port = steps_per_second(name, args.num_envs, args.steps)
        rows.append(port)
        for solver in (None, {"iterations": 4, "ls_iterations": 50}):
            rows.append(steps_per_second(f"gym:{name}", args.num_envs, args.steps, solver))
        for r in rows[-3:]:
            r["relative_to_port"] = r["steps_per_s"] / port["steps_per_s"]
    names = {0: "Euler", 1: "RK4", 2: "implicit", 3: "implicitfast"}
    print(f"{args.num_envs} envs, {machine_name(with_jax=True)}")
    print("| env | integrator | solver iterations | physics step (s) | control step (s) "
          "| env steps/s | vs Brax's port |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['env']} | {names.get(r['integrator'], r['integrator'])} | {r['iterations']} "
              f"| {r['timestep']:g} | {r['control_period']:g} | {r['steps_per_s']:,.0f} "
              f"| {r['relative_to_port']:.2f}x |")
    write_json(args.out, {"num_envs": args.num_envs, "steps": args.steps, "rows": rows})


def ant_models(args) -> None:
    from agents.config import config_from
    from envs.specs import ANT_MODELS

    models = args.ant_models.split(",")
    unknown = sorted(set(models) - set(ANT_MODELS))
    if unknown:
        raise SystemExit(f"--ant-models: unknown {unknown}; choose from {', '.join(ANT_MODELS)}")
    from jaxstl import xla_cpu

    xla_cpu.apply()                     # as the trainer compiles its programs
    solver = config_from("crossq", "ant").solver
    rows = [steps_per_second("ant", args.num_envs, args.steps, solver, ant_model=model)
            for model in models]
    for r in rows:
        r["relative_to_first"] = r["steps_per_s"] / rows[0]["steps_per_s"]
    print(f"ant, {args.num_envs} envs, solver {solver}, "
          f"{machine_name(with_jax=True)}")
    print("| Ant model | env steps/s | vs the first |\n|---|---:|---:|")
    for r in rows:
        print(f"| {r['ant_model']} | {r['steps_per_s']:,.0f} | {r['relative_to_first']:.2f}x |")
    write_json(args.out or str(ROOT / "benchmarks" / "results" / "ant_models.json"),
               {"num_envs": args.num_envs, "steps": args.steps, "solver": solver, "rows": rows})


if __name__ == "__main__":
    main()
