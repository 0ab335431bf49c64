"""MJX solver tuning, measured: each env's own solver settings against Newton with 1
iteration and 4 line-search steps (what Brax already uses for Ant and Humanoid), in one run.

For each env: env-steps/s of the STL env at ``--num-envs`` (one jitted ``lax.scan``, best
of three), and how far the tuned physics drifts from the default: the same initial states
and the same random actions for ``--horizon`` steps, then the largest and the mean
absolute difference of ``qpos``, the non-finite states, and the mean forward speed of both.

    python benchmarks/mjx_solver.py [--envs halfcheetah,hopper,walker2d] [--write-readme]
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

import envs
from agents.machine import machine_name
from jaxstl.atomic import write_json
from _common import ROOT, best_time, write_readme_section

TUNED = {"iterations": 1, "ls_iterations": 4}


def measure(name: str, solver, num_envs: int, steps: int, horizon: int) -> dict:
    env = envs.make(name, semantics="sss", solver=solver)
    keys = jax.random.split(jax.random.PRNGKey(0), num_envs)
    state = jax.jit(jax.vmap(env.reset))(keys)
    opt = env.env.sys.opt
    zero = jnp.zeros((num_envs, env.action_size))
    scan = jax.jit(lambda s: jax.lax.scan(lambda c, _: (jax.vmap(env.step)(c, zero), None),
                                          s, None, length=steps)[0])
    start = time.perf_counter()
    jax.block_until_ready(scan(state))
    compile_s = time.perf_counter() - start
    rate = num_envs * steps / best_time(lambda: scan(state), 3)

    actions = jax.random.uniform(jax.random.PRNGKey(1), (horizon, num_envs, env.action_size),
                                 minval=-1.0, maxval=1.0)

    @jax.jit
    def trajectory(s):
        def body(c, a):
            c = jax.vmap(env.step)(c, a)
            return c, (c.pipeline_state.qpos, c.metrics["x_velocity"])
        return jax.lax.scan(body, s, actions)[1]

    qpos, speed = jax.device_get(trajectory(state))
    return {"iterations": int(opt.iterations), "ls_iterations": int(opt.ls_iterations),
            "steps_per_s": rate, "compile_s": compile_s, "qpos": qpos, "speed": speed}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", default="halfcheetah,hopper,walker2d")
    parser.add_argument("--num-envs", type=int, default=128)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--horizon", type=int, default=100)
    parser.add_argument("--write-readme", action="store_true")
    parser.add_argument("--json", default=str(ROOT / "benchmarks/results/mjx_solver.json"))
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    jax.config.update("jax_compilation_cache_dir", str(ROOT / ".jax_cache"))
    results = {}
    for name in args.envs.split(","):
        default = measure(name, None, args.num_envs, args.steps, args.horizon)
        tuned = measure(name, TUNED, args.num_envs, args.steps, args.horizon)
        diff = np.abs(default["qpos"] - tuned["qpos"])
        finite = np.isfinite(tuned["qpos"]).all(axis=(0, 2))
        results[name] = {
            "default_solver": f"{default['iterations']} iterations, "
                              f"{default['ls_iterations']} line search",
            "default_steps_per_s": default["steps_per_s"],
            "tuned_steps_per_s": tuned["steps_per_s"],
            "speedup": tuned["steps_per_s"] / default["steps_per_s"],
            "compile_s": [default["compile_s"], tuned["compile_s"]],
            "qpos_max_abs_diff": float(np.nanmax(diff)),
            "qpos_mean_abs_diff": float(np.nanmean(diff)),
            "qpos_mean_abs_diff_first_10": float(np.nanmean(diff[:10])),
            "nonfinite_envs": int(np.sum(~finite)),
            "mean_speed_default": float(np.mean(default["speed"])),
            "mean_speed_tuned": float(np.mean(tuned["speed"])),
        }
        print(name, json.dumps(results[name]), flush=True)
    device = jax.devices()[0]
    out = {"machine": f"{machine_name(with_jax=True)} ({device.platform})",
           "num_envs": args.num_envs, "horizon": args.horizon, "results": results}
    write_json(args.json, out)
    text = render(out)
    print(text)
    if args.write_readme:
        write_readme_section("mjx_solver", text)


def render(out: dict) -> str:
    lines = [f"Measured by `python benchmarks/mjx_solver.py --write-readme` ({out['machine']}, one "
             f"run, {out['num_envs']} envs, SSS reward, best of three 20-step scans; drift: "
             f"{out['horizon']} steps of the same random actions from the same states):", "",
             "| env | its solver | env-steps/s | tuned (Newton, 1 it., 4 ls) | speed-up | "
             "qpos drift: mean (first 10 steps) / mean / max | non-finite | mean speed "
             "default / tuned |", "|---|---|---:|---:|---:|---|---:|---|"]
    for name, r in out["results"].items():
        lines.append(
            f"| {name} | {r['default_solver']} | {r['default_steps_per_s']:,.0f} | "
            f"{r['tuned_steps_per_s']:,.0f} | {r['speedup']:.2f}x | "
            f"{r['qpos_mean_abs_diff_first_10']:.2g} / {r['qpos_mean_abs_diff']:.2g} / "
            f"{r['qpos_max_abs_diff']:.2g} | {r['nonfinite_envs']} | "
            f"{r['mean_speed_default']:.3f} / {r['mean_speed_tuned']:.3f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
