"""What ``jaxstl sweep`` costs over starting the same cells by hand.

    python benchmarks/sweep_overhead.py                     # Hopper, two cells, two cores
    python benchmarks/sweep_overhead.py --steps 20000 --repeats 2

Two ``jaxstl compare`` cells (two seeds of one env, the same flags) run twice, on this
machine's first two cores:

- **by hand**: each started as ``taskset -c N jaxstl compare ...``, one per core, at once;
- **sweep**: ``jaxstl sweep --seeds A,B ...``, which starts a local Ray cluster, runs the
  two cells as Ray tasks (each pinned to a core it claims) and stops the cluster.

The wall-clock of each arm runs from the start of its first process to the end of its last,
so the sweep's figure includes Ray's start and stop. One untimed cell first fills the XLA
compile cache, so that neither arm compiles more than the other; with ``--repeats`` the arms
alternate (by hand, sweep, sweep, by hand, ...). Raw figures go to
``benchmarks/results/sweep_overhead.json``, the table to docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from agents.machine import machine_name, process_memory  # noqa: E402
from agents.sweep import cell_name  # noqa: E402
from benchmarks._common import write_readme_section  # noqa: E402
from jaxstl.atomic import write_json  # noqa: E402

JAXSTL = [sys.executable, "-m", "agents"]


def cell_flags(args) -> list[str]:
    return ["--semantics", args.semantics, "--steps", str(args.steps),
            "--eval-every", str(args.steps // 2), "--episodes", str(args.episodes)]


def by_hand(env: str, seeds, flags, cores, work: str) -> float:
    start = time.perf_counter()
    procs = [subprocess.Popen(["taskset", "-c", str(core), *JAXSTL, "compare", "--env", env,
                               "--seed", str(seed), "--no-progress", "--run-dir",
                               os.path.join(work, f"{env}-seed{seed}"), *flags],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                              cwd=ROOT)
             for seed, core in zip(seeds, cores)]
    for proc in procs:
        _, err = proc.communicate()
        if proc.returncode != 0:
            raise SystemExit(f"a cell by hand failed:\n{err[-3000:]}")
    return time.perf_counter() - start


def _rss(pid: int) -> int:
    """Resident bytes of process ``pid`` now (0 once it is gone)."""
    return process_memory("VmRSS", pid) or 0


def by_sweep(env: str, seeds, flags, work: str) -> dict:
    """One sweep of the cells: its wall-clock, where that went (from its launch to the first
    cell's start, the cells, the last cell's end to the sweep's exit; the cells' clocks are
    their cell.json records) and the peak resident memory of the sweep's own process."""
    launched, start = time.time(), time.perf_counter()
    proc = subprocess.Popen([*JAXSTL, "sweep", "--env", env, "--seeds",
                             ",".join(map(str, seeds)), "--run-dir", work, "--no-progress",
                             *flags], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=ROOT)
    peak = 0
    while proc.poll() is None:
        peak = max(peak, _rss(proc.pid))
        time.sleep(0.2)
    out, err = proc.communicate()
    took, ended = time.perf_counter() - start, time.time()
    if proc.returncode != 0:
        raise SystemExit(f"the sweep failed:\n{out[-2000:]}\n{err[-3000:]}")
    records = []
    for seed in seeds:
        with open(os.path.join(work, cell_name(env, seed), "cell.json")) as fh:
            records.append(json.load(fh))
    first, last = min(r["started"] for r in records), max(r["ended"] for r in records)
    return {"wall_s": took, "to_first_cell_s": first - launched, "cells_s": last - first,
            "after_last_cell_s": ended - last, "driver_peak_rss_bytes": peak}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="hopper")
    parser.add_argument("--semantics", default="sss")
    parser.add_argument("--steps", type=int, default=10000,
                        help="env steps per cell (a multiple of the preset's log_every)")
    parser.add_argument("--episodes", type=int, default=20,
                        help="episodes of each cell's final evaluation")
    parser.add_argument("--seeds", default="11,12", help="the two cells' seeds")
    parser.add_argument("--repeats", type=int, default=1, help="timed runs of each arm")
    parser.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "results",
                                                      "sweep_overhead.json"))
    parser.add_argument("--no-docs", action="store_true", help="leave docs/benchmarks.md")
    args = parser.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    cores = sorted(os.sched_getaffinity(0))[:len(seeds)]
    if len(cores) < len(seeds):
        raise SystemExit(f"{len(seeds)} cells need {len(seeds)} cores; this process has "
                         f"{len(cores)}")
    flags = cell_flags(args)
    work = tempfile.mkdtemp(prefix="sweep-overhead-")
    try:
        warm = by_hand(args.env, seeds[:1], flags, cores[:1], os.path.join(work, "warm"))
        hand, swept = [], []
        for i in range(args.repeats):
            order = ("hand", "sweep") if i % 2 == 0 else ("sweep", "hand")
            for arm in order:
                where = os.path.join(work, f"{arm}-{i}")
                if arm == "hand":
                    hand.append(by_hand(args.env, seeds, flags, cores, where))
                else:
                    swept.append(by_sweep(args.env, seeds, flags, where))
                took = hand[-1] if arm == "hand" else swept[-1]["wall_s"]
                print(f"{arm} {i}: {took:.1f} s", file=sys.stderr)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    walls = [run["wall_s"] for run in swept]

    def mean(key: str) -> float:
        return sum(run[key] for run in swept) / len(swept)

    result = {"env": args.env, "seeds": seeds, "cores": cores, "flags": flags,
              "warm_cell_s": warm, "by_hand_s": hand, "sweep_s": walls, "sweep_runs": swept,
              "ratio": sum(walls) / sum(hand), "machine": machine_name(),
              "date": time.strftime("%Y-%m-%d %H:%M")}
    write_json(args.out, result)
    table = "\n".join([
        "| arm | wall-clock per run (s) | mean (s) |",
        "|---|---|---:|",
        f"| two cells by hand (`taskset -c N jaxstl compare`, one per core) | "
        f"{', '.join(f'{t:.1f}' for t in hand)} | {sum(hand) / len(hand):.1f} |",
        f"| the same two cells through `jaxstl sweep` (Ray started and stopped) | "
        f"{', '.join(f'{t:.1f}' for t in walls)} | {sum(walls) / len(walls):.1f} |",
        f"| - of which: from the sweep's start to its first cell's (Ray's start, the env "
        f"checks beside it) | | {mean('to_first_cell_s'):.1f} |",
        f"| - the cells, from the first one's start to the last one's end | | "
        f"{mean('cells_s'):.1f} |",
        f"| - from the last cell's end to the sweep's exit (Ray's stop) | | "
        f"{mean('after_last_cell_s'):.1f} |",
        "",
        f"sweep / by hand: **{result['ratio']:.3f}** ({args.env}, cells of "
        f"{args.steps:,} env steps, semantics {args.semantics}, {args.episodes} final "
        f"episodes; {len(hand)} run(s) of each arm, alternating; one untimed cell first "
        f"warmed the compile cache, {warm:.0f} s). Measured on {result['machine']}, "
        f"{result['date']}; raw figures in "
        "`benchmarks/results/sweep_overhead.json`. The sweep's own process peaked at "
        f"{max(run['driver_peak_rss_bytes'] for run in swept) / 2**30:.2f} GiB resident "
        "(sampled every 0.2 s; Ray's processes and the cells apart).",
    ])
    if not args.no_docs:
        write_readme_section("sweep-overhead", table)
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
