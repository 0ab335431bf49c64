"""The table of results/satisfy/README.md, from each run directory's own files: the run's
wall-clock (its metrics.csv, compile and evaluations during training included), its config,
and ``eval-best/evaluation.json`` (written by ``jaxstl evaluate RUN --policy best``).

    python benchmarks/satisfy_table.py results/satisfy/hopper results/satisfy/walker2d ...
    (an item RUN@EVAL_DIR reads the evaluation from EVAL_DIR, e.g. one with termination on)

Prints the Markdown table and, with ``--write``, puts it into results/satisfy/README.md
between ``<!-- satisfy_table:begin -->`` and ``<!-- satisfy_table:end -->``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os

from _common import ROOT, write_section
from agents.config import ConfigError, describe_solver, describe_training
from agents.rundir import evaluation_file, load_config


def _best_evaluation(run_dir: str) -> str:
    """The run's evaluation of its best policies: ``eval-best/evaluation.json``, or in runs
    evaluated before that layout the run directory's own, when it says it is of those."""
    path = evaluation_file(run_dir, "best", "evaluation.json")
    legacy = os.path.join(run_dir, "evaluation.json")
    if not os.path.isfile(path) and os.path.isfile(legacy):
        with open(legacy) as fh:
            if json.load(fh).get("policy") == "best":
                return legacy
    return path


def row(item: str) -> list[str]:
    """``RUN_DIR`` or ``RUN_DIR@EVAL_DIR`` (an evaluation written elsewhere with ``--out``)."""
    run_dir, _, eval_dir = item.partition("@")
    cfg = load_config(run_dir)   # the trainer's own reader: defaults for older runs' fields
    with open(os.path.join(run_dir, "metrics.csv"), newline="") as fh:
        rows = list(csv.DictReader(fh))
    wall = max(float(r["wall_s"]) for r in rows)
    path = os.path.join(eval_dir, "evaluation.json") if eval_dir else _best_evaluation(run_dir)
    eval_dir = eval_dir or os.path.dirname(path)   # (a bare RUN: where its best evaluation is)
    with open(path) as fh:
        ev = json.load(fh)
    out = []
    for label, r in ev["results"].items():
        if label == "random":
            continue
        sat = r["SAT"]
        sat_text = "–" if sat["mean"] is None else f"{sat['count']}/{ev['episodes']}"
        out.append([cfg.env, f"`{os.path.relpath(eval_dir, ROOT)}`", label,
                    describe_training(cfg),
                    f"{max(int(r['env_steps']) for r in rows):,}",
                    f"{r['env_steps']:,}" if "env_steps" in r else "–",
                    f"{wall / 60:.1f}" + (f" ({cfg.seeds} seeds)" if cfg.seeds > 1 else ""),
                    ev.get("policy", "last") + ("" if ev.get("terminate_when_unhealthy") is False
                                                else ", termination on")
                    + (f", rolled out under MJX solver {describe_solver(ev['solver'])}"
                       if isinstance(ev.get("solver"), dict) and ev["solver"] != cfg.solver
                       else ""), sat_text,
                    f"{r['DC']['mean']:.2f} ± {r['DC']['std']:.2f}",
                    f"{r['MoS']['mean']:.3f} ± {r['MoS']['std']:.3f}"])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--write", action="store_true",
                        help="put the table between the satisfy_table markers of --readme")
    parser.add_argument("--readme", default=str(ROOT / "results" / "satisfy" / "README.md"),
                        help="the page to write (default results/satisfy/README.md)")
    args = parser.parse_args()
    header = ["env", "run", "policy", "learner", "env steps", "policy's steps",
              "wall-clock (min)", "which",
              "SAT", "DC (m)", "MoS"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for run_dir in args.runs:
        try:
            lines += ["| " + " | ".join(r) + " |" for r in row(run_dir)]
        except ConfigError as err:   # not a run directory, or a config.json that is not one
            raise SystemExit(f"satisfy_table: {err}") from None
    text = "\n".join(lines)
    print(text)
    if args.write:
        write_section(args.readme, "satisfy_table", text)


if __name__ == "__main__":
    main()
