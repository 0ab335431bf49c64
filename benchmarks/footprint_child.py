"""One measurement of :mod:`benchmarks.trainer_footprint`, in a process of its own.

Run as ``PYTHONPATH=CHECKOUT python benchmarks/footprint_child.py MODE ENV OUT.json``: it
imports ``agents`` from ``CHECKOUT`` (today's code, or an older commit's worktree), so that
the same measurement runs against both. It uses only what both have: ``config_from``,
``agents.train.train(config, run_dir, on_chunk=...)``, ``Trainer.chunk`` and
the checkpoint save (``agents.checkpoints.save``; ``agents.rundir.save`` in versions before
the run directory's split).

Modes:

- ``cell``: a Table 4 cell (the crossq preset, all five semantics, the preset's
  ``total_steps`` and so its replay capacity), stopped after its first two training chunks
  (an evaluation and a checkpoint among them); reports the peak RSS (``VmHWM``), the RSS
  after start-up, and each checkpoint save's seconds.
- ``first-update``: ``jaxstl train --env ENV`` as the Quick start runs it (crossq, SSS),
  stopped after two training chunks; reports the time to the first update: the process's
  clock at the end of the first training chunk less the second chunk's duration (one chunk's
  execution), so compile and warm-up are in it and the first chunk's own work is not.
- ``budget``: the same with ``--time-budget-min`` (default 15) run to its end; reports the
  env steps reached and the minutes of the budget left unused.

The XLA cache is off (cold start) unless ``JAXSTL_XLA_CACHE`` names one.
"""

from __future__ import annotations

import time

STARTED = time.perf_counter()   # before jax is imported: start-up is part of the figure

import json   # noqa: E402
import os     # noqa: E402
import sys    # noqa: E402
import tempfile   # noqa: E402


class _Stop(Exception):
    """Raised from ``on_chunk`` to end a measurement after its chunks."""


def _rss_kib(field: str) -> int:
    """A ``/proc/self/status`` memory field in KiB. Read here rather than with
    ``agents.machine.process_memory``: this child also runs against older checkouts
    (``--baseline``), which lack that module."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    return 0


def main(mode: str, env: str, out: str, budget_min: float = 15.0) -> None:
    os.environ.setdefault("JAXSTL_XLA_CACHE", "")
    from jaxstl import compile_cache

    compile_cache.enable()
    import agents
    try:
        from agents import checkpoints
    except ImportError:   # an older version: the saves were in rundir (the train loop
        from agents import rundir as checkpoints   # calls them through the module)
    from agents.config import config_from
    from agents.program import Trainer
    from agents.train import train

    chunks, saves = [], []
    chunk = Trainer.chunk

    def timed_chunk(self, runs, learning, env_steps=0):
        start = time.perf_counter()
        out_ = chunk(self, runs, learning, env_steps)
        import jax

        jax.block_until_ready(out_)
        chunks.append((bool(learning), start - STARTED, time.perf_counter() - STARTED))
        return out_

    Trainer.chunk = timed_chunk
    save = checkpoints.save

    def timed_save(*args, **kwargs):
        start = time.perf_counter()
        save(*args, **kwargs)
        saves.append(time.perf_counter() - start)

    checkpoints.save = timed_save

    if mode == "cell":
        from jaxstl import SEMANTICS

        config = config_from("crossq", env, semantics=tuple(SEMANTICS), checkpoint_every=5_000)
    elif mode == "first-update":
        config = config_from("crossq", env)
    elif mode == "budget":
        config = config_from("crossq", env, time_budget_min=budget_min)
    else:
        raise SystemExit(f"unknown mode {mode!r}")

    rows_seen: list = []

    def on_chunk(env_steps, rows):
        rows_seen.extend(rows)
        if mode != "budget" and sum(1 for c in chunks if c[0]) >= 2:
            raise _Stop

    run_dir = tempfile.mkdtemp(prefix=f"footprint-{env}-")
    rss_after_start = None
    try:
        train(config, os.path.join(run_dir, "run"), progress=False, on_chunk=on_chunk,
              started=STARTED)
    except _Stop:
        pass
    finally:
        import shutil

        shutil.rmtree(run_dir, ignore_errors=True)
    rss_after_start = _rss_kib("VmRSS")
    result = {"mode": mode, "env": env, "code": os.path.dirname(os.path.dirname(
        os.path.abspath(agents.__file__))), "semantics": list(config.semantics),
        "total_steps": config.total_steps, "buffer_size": config.buffer_size,
        "peak_rss_gib": _rss_kib("VmHWM") / 2**20, "rss_end_gib": rss_after_start / 2**20,
        "chunks": chunks, "checkpoint_save_s": saves,
        "process_s": time.perf_counter() - STARTED}
    trained = [c for c in chunks if c[0]]
    if len(trained) >= 2:
        result["first_update_s"] = trained[0][2] - (trained[1][2] - trained[1][1])
        result["chunk_s"] = trained[1][2] - trained[1][1]
    if mode == "budget":
        last = max(rows_seen, key=lambda r: r["env_steps"])
        result["env_steps"] = int(last["env_steps"])
        result["budget_min"] = budget_min
        result["run_clock_min"] = float(last["wall_s"]) / 60
        result["unused_min"] = budget_min - result["process_s"] / 60
    with open(out, "w") as fh:
        json.dump(result, fh, indent=1)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], *(float(a) for a in sys.argv[4:]))
