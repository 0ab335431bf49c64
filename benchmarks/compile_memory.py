"""Where a Table 4 cell's memory goes before it trains: the resident memory (``VmRSS``) and
its peak (``VmHWM``) after the env build, the init program and the chunk program's
compile, each before and after ``malloc_trim(0)`` gives the memory glibc keeps in its arenas
back to the system (what :func:`agents.program.return_freed_memory` does after each
compile; this script trims at every stage, the compile's own trim included).

    python benchmarks/compile_memory.py hopper [--out benchmarks/results/compile_memory.json]

One process, cold XLA cache, the crossq preset with all five semantics (a Table 4 cell).
Set ``MALLOC_ARENA_MAX`` or ``XLA_FLAGS`` in the environment to measure them.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import time


def _status(name: str) -> float:
    """A ``/proc/self/status`` memory field, in GiB."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(name + ":"):
                return int(line.split()[1]) / 2**20
    return float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("env")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    os.environ.setdefault("JAXSTL_XLA_CACHE", "")
    libc = ctypes.CDLL("libc.so.6")

    import jax

    from agents.config import config_from
    from agents.train import prepare
    from jaxstl import SEMANTICS, compile_cache

    compile_cache.enable()
    result = {"env": args.env, "malloc_arena_max": os.environ.get("MALLOC_ARENA_MAX", ""),
              "xla_flags": os.environ.get("XLA_FLAGS", ""),
              "machine": f"{jax.devices()[0].platform} ({os.cpu_count()} cores), "
                         f"jax {jax.__version__}"}

    def stage(name: str, seconds: float) -> None:
        result[name] = {"seconds": seconds, "peak_gib": _status("VmHWM"),
                        "rss_gib": _status("VmRSS")}
        libc.malloc_trim(0)
        result[name]["rss_after_trim_gib"] = _status("VmRSS")
        print(name, json.dumps(result[name]), flush=True)

    start = time.perf_counter()
    trainer = prepare(config_from("crossq", args.env, semantics=tuple(SEMANTICS)))
    stage("build", time.perf_counter() - start)
    start = time.perf_counter()
    runs = jax.block_until_ready(trainer.init())
    stage("init", time.perf_counter() - start)
    start = time.perf_counter()
    trainer.compile(runs)
    stage("chunk_compile", time.perf_counter() - start)
    out = args.out or os.path.join(os.path.dirname(__file__), "results",
                                   f"compile_memory_{args.env}.json")
    from jaxstl.atomic import write_json

    write_json(out, result)


if __name__ == "__main__":
    main()
