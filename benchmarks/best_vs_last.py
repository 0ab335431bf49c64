"""Does the best-policy rule pick a better policy than keeping the last one? The best
policies against the last ones on Hopper's seeds, for two versions of the selection.

For each ``--code`` checkout (``LABEL=DIR``; the label names the version), one ``jaxstl
train`` of the crossq preset on Hopper with ``--seeds`` seeds of ``--steps`` env steps
each (fixed steps, no time budget, so that both versions train the same), then ``jaxstl
evaluate`` of its last and of its best policies on ``--episodes`` stochastic episodes (the
paper's protocol: the same 100 episodes for both, from evaluate's own stream). The gap of
a seed is best minus last in SAT (episodes), MoS and DC.

    python benchmarks/best_vs_last.py --code before=/tmp/before --code after=. \\
        --steps 60000 --seeds 3

The runs go to ``results/best-selection/<label>/`` (a resume continues one that was
stopped: run the same command again); ``--report`` only tabulates what is there. Writes
``benchmarks/results/best_vs_last.json`` and the ``best-vs-last`` section of
docs/benchmarks.md. The versions run one after another, so that they share the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

from _common import ROOT, write_section
from jaxstl.atomic import write_json

RESULTS = ROOT / "results" / "best-selection"
OUT = ROOT / "benchmarks" / "results" / "best_vs_last.json"


def _run(code: str, argv: list) -> None:
    """``python -m agents ARGV`` with the package of checkout ``code``."""
    env = {**os.environ, "PYTHONPATH": os.path.abspath(code)}
    subprocess.run([sys.executable, "-m", "agents", *argv], check=True, cwd=code, env=env)


def train_and_evaluate(label: str, code: str, steps: int, seeds: int, episodes: int) -> None:
    run = str(RESULTS / label)
    _run(code, ["train", "--env", "hopper", "--preset", "crossq", "--steps", str(steps),
                "--seeds", str(seeds), "--run-dir", run, "--resume-or-start", "--no-progress"])
    for policy in ("last", "best"):
        # --out: the same place for either code version (older ones wrote the run directory)
        # (termination off: both versions' default, the paper's protocol)
        _run(code, ["evaluate", run, "--policy", policy, "--episodes", str(episodes),
                    "--out", os.path.join(run, f"eval-{policy}")])


def gaps(label: str) -> list[dict]:
    """Per seed: SAT, MoS and DC of the last and the best policies, and best minus last."""
    run = RESULTS / label
    read = {p: json.loads((run / f"eval-{p}" / "evaluation.json").read_text())
            for p in ("last", "best")}
    rows = []
    for name in (k for k in read["last"]["results"] if k != "random"):
        last, best = read["last"]["results"][name], read["best"]["results"][name]
        row = {"run": name, "chosen_at": best["env_steps"], "trained": last["env_steps"]}
        for metric, value in (("SAT", lambda r: r["SAT"]["count"]),
                              ("MoS", lambda r: r["MoS"]["mean"]),
                              ("DC", lambda r: r["DC"]["mean"])):
            row[f"last_{metric}"], row[f"best_{metric}"] = value(last), value(best)
            row[f"gap_{metric}"] = value(best) - value(last)
        rows.append(row)
    return rows


def table(report: dict) -> str:
    lines = ["| version | seed | chosen at | best SAT | last SAT | best MoS | last MoS | "
             "best DC | last DC |", "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for label, rows in report["versions"].items():
        for r in rows:
            lines.append(f"| {label} | {r['run']} | {r['chosen_at']:,} | {r['best_SAT']} | "
                         f"{r['last_SAT']} | {r['best_MoS']:.3f} | {r['last_MoS']:.3f} | "
                         f"{r['best_DC']:.2f} | {r['last_DC']:.2f} |")
    for label, rows in report["versions"].items():
        n = len(rows)
        mean = {m: sum(r[f"gap_{m}"] for r in rows) / n for m in ("SAT", "MoS", "DC")}
        lines.append("")
        lines.append(f"{label}: mean gap (best - last) over {n} seeds: SAT "
                     f"{mean['SAT']:+.1f} episodes, MoS {mean['MoS']:+.4f}, DC "
                     f"{mean['DC']:+.2f} m")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--code", action="append", default=[], metavar="LABEL=DIR",
                        help="a version to run: its label and checkout (repeatable)")
    parser.add_argument("--steps", type=int, default=60_000)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--report", action="store_true", help="only tabulate existing runs")
    args = parser.parse_args(argv)
    versions = []
    for item in args.code:
        label, sep, code = item.partition("=")
        if not sep or not label or not os.path.isdir(code):
            parser.error(f"--code {item!r}: write LABEL=DIR with an existing checkout DIR")
        versions.append((label, code))
    if not args.report:
        for label, code in versions:
            train_and_evaluate(label, code, args.steps, args.seeds, args.episodes)
    labels = [label for label, _ in versions] or sorted(
        p.name for p in RESULTS.iterdir() if (p / "eval-best" / "evaluation.json").exists())
    report = {"env": "hopper", "preset": "crossq", "steps": args.steps, "seeds": args.seeds,
              "episodes": args.episodes, "versions": {label: gaps(label) for label in labels}}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    write_json(OUT, report)
    text = table(report)
    write_section(ROOT / "docs" / "benchmarks.md", "best-vs-last", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
