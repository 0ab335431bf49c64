"""Two ways to drive a batched STL env on this machine, in one run: a Python loop over a
jitted ``step`` and one jitted ``lax.scan`` over ``step``; with compile times.

    python benchmarks/env_drivers.py --env hopper --num-envs 16,128 --steps 50 [--write-readme]

A first step towards ``benchmarks/env_throughput.py`` . What it showed first: a
Brax state whose leaves change weak type between ``reset`` and ``step`` makes the loop
re-compile the jitted step on its second call, which reads as a loop "orders of magnitude
slower" than a scan; ``envs.make`` returns strongly typed states, and the two drivers
then run at about the same speed.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp

import envs
from jaxstl.atomic import write_json
from _common import ROOT, best_time, write_readme_section


def measure(name: str, num_envs: int, steps: int, semantics: str) -> dict:
    backend = "generalized" if name == "swimmer" else "mjx"
    env = envs.make(name, semantics=semantics, num_envs=num_envs, backend=backend)
    action = jnp.zeros((num_envs, env.action_size))
    reset, step = jax.jit(env.reset), jax.jit(env.step)

    start = time.perf_counter()
    state = jax.block_until_ready(reset(jax.random.PRNGKey(0)))
    reset_compile = time.perf_counter() - start
    start = time.perf_counter()
    state = jax.block_until_ready(step(state, action))
    step_compile = time.perf_counter() - start

    def loop():
        s = state
        for _ in range(steps):
            s = step(s, action)
        return s

    rollout = jax.jit(lambda s: jax.lax.scan(lambda c, _: (env.step(c, action), None), s, None,
                                             length=steps)[0])
    start = time.perf_counter()
    jax.block_until_ready(rollout(state))
    scan_compile = time.perf_counter() - start
    return {"env": name, "backend": backend, "num_envs": num_envs,
            "reset_compile_s": reset_compile, "step_compile_s": step_compile,
            "scan_compile_s": scan_compile,
            "loop_ms_per_step": 1e3 * best_time(loop, 3) / steps,
            "scan_ms_per_step": 1e3 * best_time(lambda: rollout(state), 3) / steps}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="hopper", help="one of: " + ", ".join(envs.ENV_SPECS))
    parser.add_argument("--num-envs", default="16,128", help="comma-separated batch sizes")
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--semantics", default="sss")
    parser.add_argument("--write-readme", action="store_true")
    args = parser.parse_args()
    jax.config.update("jax_compilation_cache_dir", str(ROOT / ".jax_cache"))
    rows = [measure(args.env, int(n), args.steps, args.semantics)
            for n in args.num_envs.split(",")]
    write_json(ROOT / "benchmarks/results/env_drivers.json", rows)
    device = jax.devices()[0]
    lines = [f"Measured by `python benchmarks/env_drivers.py --write-readme` ({device.platform}, "
             f"jax {jax.__version__}, one run; {args.semantics} reward, zero actions, best of "
             f"three {args.steps}-step runs):", "",
             "| env | envs | Python loop over jitted step (ms/step) | one jitted lax.scan "
             "(ms/step) | loop / scan | compile: step, scan (s) |", "|---|---:|---:|---:|---:|---|"]
    for r in rows:
        lines.append(f"| {r['env']} ({r['backend']}) | {r['num_envs']} | "
                     f"{r['loop_ms_per_step']:.2f} | {r['scan_ms_per_step']:.2f} | "
                     f"{r['loop_ms_per_step'] / r['scan_ms_per_step']:.2f} | "
                     f"{r['step_compile_s']:.0f}, {r['scan_compile_s']:.0f} |")
    text = "\n".join(lines)
    print(text)
    if args.write_readme:
        write_readme_section("env_drivers", text)


if __name__ == "__main__":
    main()
