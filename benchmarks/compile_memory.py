"""Where a Table 4 cell's memory goes before it trains: the resident memory (``VmRSS``) and
its peak (``VmHWM``) after the env build, the init program and the chunk program's
compile, each before and after ``malloc_trim(0)`` gives the memory glibc keeps in its arenas
back to the system (what :func:`agents.program.return_freed_memory` does after each
compile; this script trims at every stage, the compile's own trim included).

    python benchmarks/compile_memory.py hopper [--semantics sss] [--chunks 2]
                                               [--out benchmarks/results/compile_memory.json]

One process, cold XLA cache, the crossq preset with all five semantics (a Table 4 cell)
unless ``--semantics`` names fewer. Set ``MALLOC_ARENA_MAX`` or ``XLA_FLAGS`` in the
environment to measure them; ``--chunks N`` then runs N training chunks after the compile
and times them, so that a flag's cost in speed is measured beside its memory.
"""

from __future__ import annotations

import argparse
import json
import os
import time

from agents.machine import process_memory, reset_peak_memory


def _status(name: str) -> float:
    """A ``/proc/self/status`` memory field, in GiB."""
    return process_memory(name) / 2**30


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("env")
    parser.add_argument("--semantics", default="all", help="comma-separated, or all")
    parser.add_argument("--chunks", type=int, default=0,
                        help="training chunks to run (and time) after the compile")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    os.environ.setdefault("JAXSTL_XLA_CACHE", "")
    from jaxstl import xla_cpu

    xla_cpu.apply()   # the trainer's XLA settings, unless XLA_FLAGS names them
    import jax

    from agents.config import config_from
    from agents.program import return_freed_memory
    from agents.train import prepare
    from jaxstl import SEMANTICS, compile_cache

    compile_cache.enable()
    semantics = tuple(SEMANTICS) if args.semantics == "all" else tuple(
        args.semantics.split(","))
    result = {"env": args.env, "semantics": list(semantics), "malloc_arena_max": os.environ.get("MALLOC_ARENA_MAX", ""),
              "xla_flags": os.environ.get("XLA_FLAGS", ""),
              "machine": f"{jax.devices()[0].platform} ({os.cpu_count()} cores), "
                         f"jax {jax.__version__}"}

    def stage(name: str, seconds: float) -> None:
        """Record the stage just done: its seconds, the peak (since the last stage: each
        stage resets the peak to what the process then holds) and what it leaves."""
        result[name] = {"seconds": seconds, "peak_gib": _status("VmHWM"),
                        "rss_gib": _status("VmRSS")}
        return_freed_memory()
        result[name]["rss_after_trim_gib"] = _status("VmRSS")
        print(name, json.dumps(result[name]), flush=True)
        try:
            reset_peak_memory()          # so that the next stage's peak is its own
        except OSError:
            result[name]["peak_not_reset"] = True

    start = time.perf_counter()
    trainer = prepare(config_from("crossq", args.env, semantics=semantics))
    stage("build", time.perf_counter() - start)
    start = time.perf_counter()
    runs = jax.block_until_ready(trainer.init())
    stage("init", time.perf_counter() - start)
    start = time.perf_counter()
    trainer.compile(runs)
    stage("chunk_compile", time.perf_counter() - start)
    # a warm-up chunk (the buffers filled), then training chunks, each timed: what the
    # compiled program costs to run
    result["chunk_s"] = []
    for i in range(args.chunks + 1 if args.chunks else 0):
        start = time.perf_counter()
        runs, accs = trainer.chunk(runs, i > 0, trainer.config.learning_starts * (i > 0))
        jax.block_until_ready((runs, accs))
        if i > 0:
            result["chunk_s"].append(time.perf_counter() - start)
            print("chunk", result["chunk_s"][-1], flush=True)
    if args.chunks:
        stage("chunks", sum(result["chunk_s"]))
    # the evaluation program, compiled as a cell compiles it on one core: after the chunk
    # program, while the runs' state (buffers included) and the chunk executable are held
    from agents.best import BestPolicies

    start = time.perf_counter()
    BestPolicies(trainer, None).compile(runs)
    stage("evaluation_compile", time.perf_counter() - start)
    out = args.out or os.path.join(os.path.dirname(__file__), "results",
                                   f"compile_memory_{args.env}.json")
    from jaxstl.atomic import write_json

    write_json(out, result)


if __name__ == "__main__":
    main()
