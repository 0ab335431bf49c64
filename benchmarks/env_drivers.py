"""Two ways to drive a batched STL env on this machine, in one run: a Python loop over a
jitted ``step`` and one jitted ``lax.scan`` over ``step``; with compile times.

    python benchmarks/env_drivers.py --env hopper --num-envs 16 --steps 50

A first step towards ``benchmarks/env_throughput.py`` (issue 3). What it showed first: a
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="hopper", help="one of: " + ", ".join(envs.ENV_SPECS))
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--semantics", default="sss")
    args = parser.parse_args()
    backend = "generalized" if args.env == "swimmer" else "mjx"
    env = envs.make(args.env, semantics=args.semantics, num_envs=args.num_envs,
                    backend=backend)
    action = jnp.zeros((args.num_envs, env.action_size))
    reset, step = jax.jit(env.reset), jax.jit(env.step)

    start = time.perf_counter()
    state = jax.block_until_ready(reset(jax.random.PRNGKey(0)))
    reset_compile = time.perf_counter() - start
    start = time.perf_counter()
    state = jax.block_until_ready(step(state, action))
    step_compile = time.perf_counter() - start
    start = time.perf_counter()
    for _ in range(args.steps):
        state = step(state, action)
    jax.block_until_ready(state)
    loop = (time.perf_counter() - start) / args.steps

    rollout = jax.jit(lambda s: jax.lax.scan(lambda c, _: (env.step(c, action), None), s, None,
                                             length=args.steps)[0])
    start = time.perf_counter()
    state = jax.block_until_ready(rollout(state))
    scan_compile = time.perf_counter() - start
    start = time.perf_counter()
    state = jax.block_until_ready(rollout(state))
    scan = (time.perf_counter() - start) / args.steps

    n = args.num_envs
    print(f"{args.env} ({backend}), {n} envs, {args.semantics} reward, {jax.devices()[0]}")
    print(f"  compile: reset {reset_compile:.1f}s, step {step_compile:.1f}s, "
          f"scan of {args.steps} steps {scan_compile:.1f}s")
    for label, seconds in (("python loop over jitted step:", loop),
                           ("jitted lax.scan over step:   ", scan)):
        print(f"  {label} {1e3 * seconds:8.2f} ms/step  {n / seconds:10,.0f} env-steps/s")


if __name__ == "__main__":
    main()
