"""How to run several seeds of one learner in one program on a CPU: ``jax.vmap`` (one
batched program), ``lax.map`` (one after another inside the program) or a Python loop
unrolled in the ``jit``; per seed, against a single unbatched seed, in one run.

Each variant runs ``--updates`` gradient updates (sampling from a filled replay buffer,
the policy delay as in the trainer) for SAC and CrossQ at the ``crossq`` preset's sizes
([256, 256], batch 256). The trainer (``agents.train.Trainer._over_seeds``) uses what this
measures: ``lax.map`` on one device.

    python benchmarks/seed_batching.py [--seeds 3] [--updates 60] [--write-readme]
"""

from __future__ import annotations

import argparse
import os

import jax
import jax.numpy as jnp

from jaxstl.atomic import write_json
from _common import ROOT, best_time, random_buffer, write_readme_section
from agents import buffer as replay
from agents import sac
from agents.config import config_from


def program(config, seeds: int, variant: str, updates: int):
    nets = sac.make_networks(config, 3)
    buf = random_buffer(100_000, 11, 3)

    def one_seed(state, key):
        def body(s, xs):
            k, i = xs
            batch = replay.sample(buf, k, config.batch_size)
            actor_step = True if config.policy_delay == 1 else i % config.policy_delay == 0
            return sac.update(nets, s, batch, k, actor_step)[0], None

        return jax.lax.scan(body, state, (jax.random.split(key, updates),
                                          jnp.arange(updates)))[0]

    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    states = jax.vmap(lambda k: sac.init(k, nets, 11, 3))(keys)
    if variant == "single":
        fn = one_seed
        states, keys = jax.tree.map(lambda x: x[0], (states, keys))
    elif variant == "vmap":
        fn = jax.vmap(one_seed)
    elif variant == "lax.map":
        def fn(s, k):
            return jax.lax.map(lambda a: one_seed(*a), (s, k))
    else:  # unrolled
        def fn(s, k):
            outs = [one_seed(jax.tree.map(lambda x: x[i], s), k[i]) for i in range(seeds)]
            return jax.tree.map(lambda *x: jnp.stack(x), *outs)
    fn = jax.jit(fn)
    return lambda: fn(states, keys)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--updates", type=int, default=60)
    parser.add_argument("--write-readme", action="store_true")
    args = parser.parse_args()
    rows = []
    for algorithm in ("sac", "crossq"):
        config = config_from("crossq", "hopper", algorithm=algorithm,
                             **({} if algorithm == "crossq" else
                                dict(policy_delay=1, adam_beta1=0.9, actor_lr=3e-4,
                                     critic_lr=3e-4, alpha_lr=3e-4)))
        base = None
        for variant in ("single", "vmap", "lax.map", "unrolled"):
            n = 1 if variant == "single" else args.seeds
            run = program(config, args.seeds, variant, args.updates)
            jax.block_until_ready(run())
            ms = 1e3 * best_time(run, 3) / (args.updates * n)
            base = ms if variant == "single" else base
            rows.append({"algorithm": algorithm, "variant": variant, "seeds": n,
                         "ms_per_update_per_seed": ms, "vs_single": ms / base})
            print(rows[-1], flush=True)
    out = ROOT / "benchmarks" / "results" / "seed_batching.json"
    os.makedirs(out.parent, exist_ok=True)
    write_json(out, rows)
    if args.write_readme:
        lines = [f"Measured by `python benchmarks/seed_batching.py` ({jax.devices()[0].platform},"
                 f" jax {jax.__version__}; {args.updates} updates, best of 3, [256, 256], batch "
                 "256, CrossQ with its policy delay 3):", "",
                 "| learner | seeds in one program | ms per update per seed | vs one seed alone |",
                 "|---|---|---:|---:|"]
        for r in rows:
            label = "one seed, unbatched" if r["variant"] == "single" else \
                f"{r['seeds']} seeds, {r['variant']}"
            lines.append(f"| {r['algorithm']} | {label} | {r['ms_per_update_per_seed']:.2f} | "
                         f"{r['vs_single']:.2f}x |")
        write_readme_section("seed_batching", "\n".join(lines))


if __name__ == "__main__":
    main()
