"""SAC training throughput on this machine, ours beside sbx and stable-baselines3, in one run.

All at the paper's network sizes ([256, 256]), batch 256, 1 env and one gradient update
per env step (UTD 1):

- ours: ``agents.Trainer`` on the Brax/MJX Hopper with the SSS STL reward, both env
  drivers (one jitted ``lax.scan`` per log interval, or a Python loop over the jitted
  iteration); the share of a training step spent in env + reward + replay writes (a chunk
  of random-action iterations without updates, against a training chunk); the update
  step's FLOPs (XLA's cost analysis of one update) and FLOP rate against this machine's
  large-matmul rate (a 2048^3 float32 matmul); and 8 vmapped seeds in one program;
- sbx (``sbx-rl``) and SB3 SAC on gymnasium's ``Hopper-v5`` (C MuJoCo), timed over
  ``model.learn`` after their warm-up.

    python benchmarks/sac_throughput.py [--steps 400] [--write-readme]

Install the peers with ``pip install torch==2.13.0 && pip install -e ".[bench]"``.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

import jax
import jax.numpy as jnp

from jaxstl.atomic import write_json
from _common import ROOT, best_time, random_buffer, write_readme_section
from agents import buffer as replay
from agents import sac
from agents.config import config_from
from agents.train import prepare


def paper_sized(**overrides):
    values = dict(num_envs=1, updates_per_step=1, hidden_sizes=(256, 256), batch_size=256,
                  buffer_size=100_000, semantics="sss")
    values.update(overrides)
    return config_from("quick", "hopper", **values)


def time_trainer(config, train: bool, repeats: int = 2) -> tuple[float, float]:
    """(first-call seconds incl. compile, best seconds per chunk)."""
    trainer = prepare(config)
    runs = trainer.init()
    # a filled buffer, as after learning_starts
    start = time.perf_counter()
    runs, _ = trainer.chunk(runs, False)
    jax.block_until_ready(runs)
    if train:
        runs, _ = trainer.chunk(runs, True)
        jax.block_until_ready(runs)
    compile_s = time.perf_counter() - start
    holder = [runs]

    def once():
        holder[0], acc = trainer.chunk(holder[0], train)
        return holder[0], acc

    return compile_s, best_time(once, repeats)


def update_flops(config) -> dict:
    """FLOPs of one update (XLA cost analysis) and the achieved rate of a scan of updates."""
    nets = sac.make_networks(config, 3)
    state = sac.init(jax.random.PRNGKey(0), nets, 11, 3)
    buf = random_buffer(10_000, 11, 3)
    one = jax.jit(lambda s, k: sac.update(nets, s, replay.sample(buf, k, config.batch_size),
                                          k))
    cost = one.lower(state, jax.random.PRNGKey(0)).compile().cost_analysis()
    if isinstance(cost, list):
        cost = cost[0]
    flops = float(cost["flops"])
    n = 200

    @jax.jit
    def many(s):
        def body(s, k):
            s, _ = sac.update(nets, s, replay.sample(buf, k, config.batch_size), k)
            return s, None
        return jax.lax.scan(body, s, jax.random.split(jax.random.PRNGKey(1), n))[0]

    jax.block_until_ready(many(state))
    seconds = best_time(lambda: many(state), 3) / n
    # analytic count of the matmuls: forward 2*m*k*n; backward 2x that (for parameters)
    return {"update_flops_xla": flops, "update_s": seconds, "update_gflops": flops / seconds / 1e9}


def matmul_gflops(size: int = 2048) -> float:
    a = jax.random.normal(jax.random.PRNGKey(0), (size, size), jnp.float32)
    f = jax.jit(lambda x: x @ x)
    jax.block_until_ready(f(a))
    return 2 * size ** 3 / best_time(lambda: f(a), 5) / 1e9


def peer(kind: str, steps: int) -> dict:
    import gymnasium as gym

    env = gym.make("Hopper-v5")
    kwargs = dict(learning_rate=3e-4, buffer_size=100_000, learning_starts=200,
                  batch_size=256, tau=0.005, gamma=0.99, train_freq=1, gradient_steps=1,
                  policy_kwargs=dict(net_arch=[256, 256]), verbose=0, seed=0)
    if kind == "sbx":
        from sbx import SAC
    else:
        import torch
        from stable_baselines3 import SAC

        kwargs["device"] = "cpu"
        torch.set_num_threads(max(1, torch.get_num_threads()))
    model = SAC("MlpPolicy", env, **kwargs)
    start = time.perf_counter()
    model.learn(total_timesteps=300)                 # warm-up: learning starts + compile
    warm = time.perf_counter() - start
    start = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    seconds = time.perf_counter() - start
    return {"warmup_s": warm, "steps_per_s": steps / seconds}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=400,
                        help="env steps per timed chunk (ours) and per peer learn() call")
    parser.add_argument("--skip-peers", action="store_true")
    parser.add_argument("--skip-semantics", action="store_true",
                        help="skip five semantics in one program vs five programs")
    parser.add_argument("--write-readme", action="store_true")
    parser.add_argument("--json", default=str(ROOT / "benchmarks/results/sac_throughput.json"))
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    jax.config.update("jax_compilation_cache_dir", str(ROOT / ".jax_cache"))
    device = jax.devices()[0]
    out = {"device": f"{device.platform}, {os.cpu_count()} cores, jax {jax.__version__}",
           "steps": args.steps}

    base = dict(log_every=args.steps, learning_starts=args.steps, total_steps=4 * args.steps)
    for driver in ("scan", "loop"):
        compile_s, seconds = time_trainer(paper_sized(driver=driver, **base), True)
        out[f"ours_{driver}_steps_per_s"] = args.steps / seconds
        out[f"ours_{driver}_compile_s"] = compile_s
        print(f"ours ({driver} driver), 1 env UTD 1: {args.steps / seconds:,.1f} steps/s "
              f"(compile {compile_s:.0f}s)", flush=True)
    driver = max(("scan", "loop"), key=lambda d: out[f"ours_{d}_steps_per_s"])
    out["driver"] = driver
    _, collect = time_trainer(paper_sized(driver=driver, **base), False)
    train_s = args.steps / out[f"ours_{driver}_steps_per_s"]
    out["env_reward_buffer_share_pct"] = 100 * collect / train_s
    print(f"env + STL reward + buffer: {100 * collect / train_s:.1f}% of a training step",
          flush=True)

    flops = update_flops(paper_sized())
    out.update(flops)
    out["matmul_gflops"] = matmul_gflops()
    out["update_vs_matmul_pct"] = 100 * out["update_gflops"] / out["matmul_gflops"]
    print(f"update: {flops['update_flops_xla'] / 1e9:.2f} GFLOP, {1e3 * flops['update_s']:.1f}"
          f" ms, {flops['update_gflops']:.1f} GFLOP/s = {out['update_vs_matmul_pct']:.0f}% of "
          f"the 2048^3 matmul's {out['matmul_gflops']:.1f} GFLOP/s", flush=True)

    _, seconds = time_trainer(paper_sized(driver=driver, seeds=8, **base), True)
    out["ours_8_seeds_updates_per_s"] = 8 * args.steps / seconds
    out["ours_1_seed_updates_per_s"] = out[f"ours_{driver}_steps_per_s"]
    out["seeds_speedup"] = out["ours_8_seeds_updates_per_s"] / out["ours_1_seed_updates_per_s"]
    print(f"8 vmapped seeds: {out['ours_8_seeds_updates_per_s']:,.1f} updates/s in all "
          f"({out['seeds_speedup']:.2f}x one seed)", flush=True)

    if not args.skip_semantics:
        # five semantics in one program (unrolled in one jit) against five programs run one
        # after another, at the quick preset's sizes
        quick = dict(semantics="classical,agm,lse,softmax,sss", hidden_sizes=(128, 128),
                     batch_size=128, num_envs=4, updates_per_step=4, **base)
        _, together = time_trainer(paper_sized(**quick), True)
        apart = 0.0
        for name in quick["semantics"].split(","):
            _, seconds = time_trainer(paper_sized(**{**quick, "semantics": name}), True)
            apart += seconds
        out["five_semantics_one_program_s"] = together
        out["five_semantics_separate_s"] = apart
        print(f"five semantics: one program {together:.2f}s per chunk, five programs "
              f"{apart:.2f}s ({apart / together:.2f}x)", flush=True)

    if not args.skip_peers:
        for kind in ("sbx", "sb3"):
            try:
                result = peer(kind, args.steps)
            except ImportError as err:
                print(f"{kind}: not installed ({err}); pip install -e '.[bench]'")
                continue
            out[f"{kind}_steps_per_s"] = result["steps_per_s"]
            out[f"{kind}_warmup_s"] = result["warmup_s"]
            print(f"{kind} SAC on Hopper-v5: {result['steps_per_s']:,.1f} steps/s", flush=True)

    write_json(args.json, out)
    if args.write_readme:
        write_readme_section("sac_throughput", render(out))
    print(render(out))


def render(r: dict) -> str:
    def rate(key):
        return f"{r[key]:,.1f}" if key in r else "not run"

    d = r["driver"]
    lines = [
        f"Measured by `python benchmarks/sac_throughput.py --write-readme` ({r['device']}, "
        f"one run; {r['steps']} env steps per timed chunk, best of two; [256, 256] nets, "
        "batch 256, 1 env, UTD 1):", "",
        "| trainer | env | env-steps/s (= updates/s) |", "|---|---|---|",
        f"| jaxstl SAC, scan driver | Brax/MJX Hopper, SSS reward | {rate('ours_scan_steps_per_s')} |",
        f"| jaxstl SAC, loop driver | Brax/MJX Hopper, SSS reward | {rate('ours_loop_steps_per_s')} |",
        f"| sbx SAC | gymnasium Hopper-v5 (C MuJoCo) | {rate('sbx_steps_per_s')} |",
        f"| stable-baselines3 SAC | gymnasium Hopper-v5 (C MuJoCo) | {rate('sb3_steps_per_s')} |",
        f"| jaxstl SAC, 8 vmapped seeds | Brax/MJX Hopper, SSS reward | "
        f"{r['ours_8_seeds_updates_per_s']:,.1f} in all ({r['seeds_speedup']:.2f}x one seed) |",
        "",
        f"- Env, STL reward and replay writes: {r['env_reward_buffer_share_pct']:.1f}% of a "
        f"training step ({d} driver).",
        f"- One update: {r['update_flops_xla'] / 1e9:.2f} GFLOP (XLA cost analysis), "
        f"{1e3 * r['update_s']:.1f} ms = {r['update_gflops']:.1f} GFLOP/s, "
        f"{r['update_vs_matmul_pct']:.0f}% of this machine's 2048^3 float32 matmul rate "
        f"({r['matmul_gflops']:.1f} GFLOP/s).",
    ]
    if "five_semantics_one_program_s" in r:
        lines.append(
            f"- All five semantics at the quick preset's sizes (4 envs, UTD 1, [128, 128]): "
            f"one program (unrolled in one `jit`) {r['five_semantics_one_program_s']:.2f} s "
            f"per {r['steps']} steps of every run, five separate programs "
            f"{r['five_semantics_separate_s']:.2f} s "
            f"({r['five_semantics_separate_s'] / r['five_semantics_one_program_s']:.2f}x).")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
