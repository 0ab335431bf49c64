"""Env-steps per second of the six benchmarks on this machine, in one run.

For each env, at 1 and 128 parallel envs: the Brax env alone (``jax.vmap`` of its
``step``) and with the STL reward (``jax.vmap`` of ``envs.STLEnv.step``: signals plus the
online monitor), both driven by one jitted ``lax.scan``; the reward's overhead in %;
compile times; and gymnasium's C-MuJoCo env stepped in a Python loop, with and without
``envs.gym.STLReward``. Compiles go to JAX's persistent cache (``.jax_cache/``), so a
second run skips them. At the end it runs the driver comparison of
``benchmarks/env_drivers.py`` on Hopper (16 and 128 envs) in the same run.

    python benchmarks/env_throughput.py [--envs hopper,ant] [--steps 20] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import time
import warnings

import jax
import jax.numpy as jnp

import envs
from jaxstl.atomic import write_json
from _common import ROOT, best_time, write_readme_section
from envs.brax_envs import strongly_typed


def timed_scan(step, state, action, steps: int):
    """(compile seconds, seconds per step) of a jitted lax.scan of ``step``."""
    rollout = jax.jit(lambda s: jax.lax.scan(lambda c, _: (step(c, action), None), s, None,
                                             length=steps)[0])
    start = time.perf_counter()
    state = jax.block_until_ready(rollout(state))
    compile_s = time.perf_counter() - start
    # best of three: this machine's timings are noisy
    return compile_s, best_time(lambda: rollout(state), 3) / steps


def brax_rates(name: str, n: int, steps: int) -> dict:
    backend = "generalized" if name == "swimmer" else "mjx"
    stl = envs.make(name, semantics="sss", backend=backend)   # one STLEnv
    raw = stl.env
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    action = jnp.zeros((n, stl.action_size))
    out = {"backend": backend}
    # Brax's own states change weak type after a step (see env_drivers.py); the plain env
    # gets the same strong typing as STLEnv, so that only the reward differs.
    plain_reset = lambda key: strongly_typed(raw.reset(key))  # noqa: E731
    plain_step = lambda s, a: strongly_typed(raw.step(s, a))  # noqa: E731
    for label, reset, step in (("plain", plain_reset, plain_step), ("stl", stl.reset, stl.step)):
        start = time.perf_counter()
        state = jax.block_until_ready(jax.jit(jax.vmap(reset))(keys))
        out[f"{label}_reset_compile_s"] = time.perf_counter() - start
        compile_s, seconds = timed_scan(jax.vmap(step), state, action, steps)
        out[f"{label}_compile_s"] = compile_s
        out[f"{label}_steps_per_s"] = n / seconds
    out["stl_overhead_pct"] = 100 * (out["plain_steps_per_s"] / out["stl_steps_per_s"] - 1)
    return out


def gym_rates(name: str, steps: int) -> dict:
    import gymnasium as gym

    from envs.gym import STLReward

    spec = envs.get_spec(name)
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for label, env in (("plain", gym.make(spec.gym_id)),
                           ("stl", STLReward(gym.make(spec.gym_id), semantics="sss"))):
            env.reset(seed=0)
            action = env.action_space.sample() * 0
            env.step(action)  # compiles the monitor step (STL)
            start = time.perf_counter()
            for _ in range(steps):
                _, _, term, trunc, _ = env.step(action)
                if term or trunc:
                    env.reset()
            out[f"{label}_steps_per_s"] = steps / (time.perf_counter() - start)
    out["stl_overhead_pct"] = 100 * (out["plain_steps_per_s"] / out["stl_steps_per_s"] - 1)
    return out


def table(results: dict, machine: str) -> str:
    lines = [f"Measured by `python benchmarks/env_throughput.py` on {machine}; best of three "
             "jitted `lax.scan`s of 20 steps, zero actions; gymnasium stepped in a Python loop.",
             "",
             "| env | backend | envs | Brax env alone | with STL reward | reward overhead "
             "| compile (s) |", "|---|---|---:|---:|---:|---:|---:|"]
    for key, r in results.items():
        name, size = key.split("/")
        if size == "gym":
            lines.append(f"| {name} | gymnasium C-MuJoCo | 1 | {r['plain_steps_per_s']:,.0f} "
                         f"| {r['stl_steps_per_s']:,.0f} | {r['stl_overhead_pct']:+.0f}% | – |")
        else:
            lines.append(f"| {name} | {r['backend']} | {size} | {r['plain_steps_per_s']:,.0f} "
                         f"| {r['stl_steps_per_s']:,.0f} | {r['stl_overhead_pct']:+.1f}% "
                         f"| {r['plain_compile_s']:.0f} |")
    lines.append("")
    lines.append("(env-steps/s. compile: seconds for the plain env's first scan in that run, "
                 "small where `.jax_cache/` already held it.)")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", default=",".join(envs.ENV_SPECS))
    parser.add_argument("--sizes", default="1,128")
    parser.add_argument("--steps", type=int, default=20, help="scan length per timing")
    parser.add_argument("--gym-steps", type=int, default=2000)
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" /
                                             "env_throughput.json"))
    parser.add_argument("--write-readme", action="store_true",
                        help="rewrite README.md's env throughput table with the figures")
    parser.add_argument("--drivers", default="16,128",
                        help="Hopper batch sizes for the loop-vs-scan driver comparison "
                             "(benchmarks/env_drivers.py), '' to skip")
    parser.add_argument("--render", metavar="JSON",
                        help="only render a results file (from an earlier run) as the table")
    args = parser.parse_args()
    machine = f"{jax.devices()[0]}, {os.cpu_count()} cores, jax {jax.__version__}"
    if args.render:
        raw = json.loads(pathlib.Path(args.render).read_text())
        # files from before the machine was recorded were written on this machine
        text = table(raw.get("results", raw), raw.get("machine", machine))
        print(text)
        if args.write_readme:
            write_readme_section("env_throughput", text)
        return
    names = [n.strip() for n in args.envs.split(",") if n.strip()]
    for n in names:
        envs.get_spec(n)  # unknown names fail here, before any compile
    sizes = [int(s) for s in args.sizes.split(",")]
    jax.config.update("jax_compilation_cache_dir", str(ROOT / ".jax_cache"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    print(machine, flush=True)
    results = {}
    for name in names:
        g = gym_rates(name, args.gym_steps)
        results[f"{name}/gym"] = g
        print(f"{name:12s} gymnasium C-MuJoCo (Python loop): {g['plain_steps_per_s']:9,.0f} "
              f"env-steps/s, with STLReward {g['stl_steps_per_s']:9,.0f} "
              f"(+{g['stl_overhead_pct']:.0f}%)", flush=True)
        for n in sizes:
            r = brax_rates(name, n, args.steps)
            results[f"{name}/{n}"] = r
            print(f"{name:12s} {r['backend']:11s} n={n:4d}: plain {r['plain_steps_per_s']:9,.0f}, "
                  f"STL {r['stl_steps_per_s']:9,.0f} env-steps/s (reward +"
                  f"{r['stl_overhead_pct']:.1f}%); compile plain {r['plain_compile_s']:.0f}s, "
                  f"STL {r['stl_compile_s']:.0f}s", flush=True)
    path = pathlib.Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, {"machine": machine, "results": results})
    text = table(results, machine)
    print(text)
    if args.write_readme:
        write_readme_section("env_throughput", text)
    if args.drivers:
        # the two drivers on Hopper, in the same run (why the two differ)
        from env_drivers import measure

        for n in (int(x) for x in args.drivers.split(",")):
            r = measure("hopper", n, 50, "sss")
            print(f"hopper n={n}: Python loop over jitted step {r['loop_ms_per_step']:.2f} "
                  f"ms/step, one jitted lax.scan {r['scan_ms_per_step']:.2f} ms/step",
                  flush=True)


if __name__ == "__main__":
    main()
