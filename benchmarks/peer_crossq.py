"""Controllers that satisfy the spec, ours against a peer's trainer at the same wall-clock
budget, in one run on this machine.

- **ours**: ``jaxstl train --env ENV --preset crossq --time-budget-min MINUTES`` (MJX
  env, the whole loop in one ``jit``; the run ends within the budget by its own clock),
  then ``jaxstl evaluate --policy best`` over ``--episodes`` stochastic episodes.
- **peer**: sbx's ``CrossQ`` (256-wide actor and critics, its other defaults) on gymnasium's
  ``ENV-v5`` (C MuJoCo) with our ``envs.gym.STLReward(..., semantics="sss")`` as its reward,
  trained until the same wall-clock budget, then the same number of stochastic episodes.

Both with gym's unhealthy termination **off** (a fall is a violation, not an early exit) and
episodes of 1000 steps. SAT = the safety part's classical online robustness is positive at
every step; DC = the final x position; MoS = the mean classical online robustness of the
spec.

    pip install torch==2.13.0 && pip install -e ".[rl,bench]"
    python benchmarks/peer_crossq.py --env hopper [--minutes 20] [--episodes 100]

Writes ``benchmarks/results/peer_crossq-ENV.json``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time

from _common import ROOT
from agents.rundir import evaluation_file
from jaxstl.atomic import write_json


def run_ours(env: str, minutes: float, episodes: int, run_dir: str) -> dict:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "agents", "train", "--env", env, "--preset", "crossq",
                    "--time-budget-min", str(minutes), "--run-dir", run_dir, "--no-progress"],
                   check=True, cwd=ROOT)
    wall = time.perf_counter() - start
    with open(os.path.join(run_dir, "metrics.csv")) as fh:
        last = list(csv.DictReader(fh))[-1]
    subprocess.run([sys.executable, "-m", "agents", "evaluate", run_dir, "--policy",
                    "best", "--episodes", str(episodes)], check=True, cwd=ROOT)
    with open(evaluation_file(run_dir, "best", "evaluation.json")) as fh:
        results = json.load(fh)["results"]
    label = next(k for k in results if k != "random")
    r = results[label]
    # wall_s: the whole process (Python start-up, imports and env construction included);
    # run_clock_s: the run's own clock, which its time budget bounds
    return {"wall_s": wall, "run_clock_s": float(last["wall_s"]),
            "env_steps": int(last["env_steps"]), "SAT": r["SAT"]["count"], "DC": r["DC"],
            "MoS": r["MoS"]}


def run_peer(env: str, minutes: float, episodes: int, seed: int = 0) -> dict:
    """sbx's CrossQ on the paper's spec (benchmarks/peer_sbx.py, in this process), its last
    policy scored on ``episodes`` stochastic episodes."""
    import tempfile

    import peer_sbx

    out = tempfile.mkdtemp(prefix=f"peer-{env}-")
    start = time.perf_counter()
    # no evaluations during training (the last policy is the one scored): one past the end
    peer_sbx.main(["--env", env, "--minutes", str(minutes - 5 / 60), "--out", out,
                   "--episodes", str(episodes), "--seed", str(seed),
                   "--eval-every", str(10**12)])
    wall = time.perf_counter() - start
    with open(os.path.join(out, "result.json")) as fh:
        result = json.load(fh)
    last = result["final"]["last"]
    return {"wall_s": wall, "env_steps": result["env_steps"], "SAT": last["SAT"],
            "DC": last["DC"], "MoS": last["MoS"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="hopper")
    parser.add_argument("--minutes", type=float, default=20.0,
                        help="both trainers' wall-clock budget (ours: --time-budget-min)")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--run-dir", default=None, help="ours (default: runs/peer-ENV)")
    args = parser.parse_args()
    run_dir = args.run_dir or os.path.join(ROOT, "runs", f"peer-{args.env}")
    out = {"env": args.env, "episodes": args.episodes,
           "ours": run_ours(args.env, args.minutes, args.episodes, run_dir),
           "peer_sbx_crossq": run_peer(args.env, args.minutes, args.episodes)}
    print(json.dumps(out, indent=2))
    path = ROOT / "benchmarks" / "results" / f"peer_crossq-{args.env}.json"
    os.makedirs(path.parent, exist_ok=True)
    write_json(path, out)


if __name__ == "__main__":
    main()
