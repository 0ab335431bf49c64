"""Where an env step of the ``crossq`` preset's training program goes, on this machine.

For each variant of the preset (``FIELD=VALUE`` overrides), one run on Hopper: the
milliseconds per env step of a learning-starts chunk (the MJX env, the STL reward, the
n-step queue and the replay buffer; random actions, no updates) and of a training chunk
(the same plus the critic update every step and the actor's every ``policy_delay``-th),
each the fastest of ``--repeats`` chunks of ``--chunk`` steps after a first that compiles.
The update's share is their difference. All variants in one run, so that their ratios
compare on the same machine under the same load.

    python benchmarks/step_cost.py [--chunk 1000] [--repeats 3] [VARIANT ...]

A variant is a comma-separated list of overrides, e.g. ``hidden_sizes=(128,128)`` or
``batch_size=128,policy_delay=1``; the preset itself is always the first.
Writes ``benchmarks/results/step_cost.json``.
"""

from __future__ import annotations

import argparse
import ast
import os
import time

import jax

from _common import ROOT
from agents.config import ConfigError, config_from
from agents.train import prepare
from jaxstl.atomic import write_json

DEFAULT_VARIANTS = ("num_envs=1", "policy_delay=1000000", "batch_size=128",
                    "hidden_sizes=(128,128)")
"""``num_envs=1`` is the preset at UTD 1 (one env step per update), as it was before UTD 0.5;
the others shrink the update."""


def parse_variant(text: str) -> dict:
    """``a=1,b=(2,3)`` -> ``{"a": 1, "b": (2, 3)}``: keyword arguments, values as Python
    literals."""
    try:
        call = ast.parse(f"variant({text})", mode="eval").body
        if call.args:
            raise ValueError("every override must be FIELD=VALUE")
        return {kw.arg: ast.literal_eval(kw.value) for kw in call.keywords}
    except (SyntaxError, ValueError) as err:
        raise SystemExit(f"variant {text!r}: {err}") from None


def variant_config(overrides: dict, chunk: int):
    """The preset with ``overrides``; a bad field or value raises ConfigError naming it."""
    return config_from("crossq", "hopper", log_every=chunk, learning_starts=chunk,
                       time_budget_min=0.0, **overrides)


def measure(config, overrides: dict, chunk: int, repeats: int) -> dict:
    trainer = prepare(config)
    runs = trainer.init()

    def timed(train: bool, env_steps: int) -> float:
        nonlocal runs
        start = time.perf_counter()
        runs, acc = trainer.chunk(runs, train, env_steps)
        jax.block_until_ready(acc)
        return time.perf_counter() - start

    first_env = timed(False, 0)
    env = min(timed(False, 0) for _ in range(repeats))
    first_train = timed(True, chunk)
    train = min(timed(True, chunk * (2 + i)) for i in range(repeats))
    return {"overrides": {k: repr(v) for k, v in overrides.items()},
            "env_ms_per_step": 1e3 * env / chunk, "train_ms_per_step": 1e3 * train / chunk,
            "update_ms_per_step": 1e3 * (train - env) / chunk,
            "first_chunks_s": [first_env, first_train]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("variants", nargs="*", default=list(DEFAULT_VARIANTS))
    parser.add_argument("--chunk", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    variants = [{}] + [parse_variant(v) for v in args.variants]
    try:   # every variant's config before anything compiles, so that bad input fails first
        configs = [variant_config(v, args.chunk) for v in variants]
    except ConfigError as err:
        raise SystemExit(f"step_cost: {err}") from None
    rows = []
    for config, overrides in zip(configs, variants):
        row = measure(config, overrides, args.chunk, args.repeats)
        rows.append(row)
        print(f"{row['overrides'] or 'crossq preset'}: env {row['env_ms_per_step']:.2f} ms, "
              f"train {row['train_ms_per_step']:.2f} ms per env step", flush=True)
    base = rows[0]["train_ms_per_step"]
    for row in rows:
        row["train_vs_preset"] = row["train_ms_per_step"] / base
    path = ROOT / "benchmarks" / "results" / "step_cost.json"
    os.makedirs(path.parent, exist_ok=True)
    write_json(path, {"machine": f"{jax.devices()[0].platform} ({os.cpu_count()} cores), "
                                 f"jax {jax.__version__}", "env": "hopper",
                      "chunk": args.chunk, "repeats": args.repeats, "results": rows})


if __name__ == "__main__":
    main()
