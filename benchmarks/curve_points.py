"""The evaluations during training of several runs at the same env steps: a table of SAT
(of the 10 episodes each evaluation rolls out) and DC at each of ``--steps``, read from each
run's ``metrics.csv``, so that runs whose minutes bought different numbers of env steps
(another model, another machine) can be set side by side at equal experience.

    python benchmarks/curve_points.py --steps 40000,60000,80000 LABEL=RUN ...

Prints the Markdown table; with ``--write PAGE --section NAME`` puts it between the page's
``<!-- NAME:begin -->`` and ``<!-- NAME:end -->`` markers.
"""

from __future__ import annotations

import argparse
import csv
import os

from _common import write_section


def evaluations(run_dir: str) -> dict:
    """``{env steps: (SAT fraction, DC, wall-clock s)}`` of a run's evaluations during
    training (its first seed and semantics)."""
    with open(os.path.join(run_dir, "metrics.csv"), newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r.get("eval_SAT")]
    first = (rows[0]["semantics"], rows[0]["seed"]) if rows else None
    return {int(r["env_steps"]): (float(r["eval_SAT"]), float(r["eval_DC"]), float(r["wall_s"]))
            for r in rows if (r["semantics"], r["seed"]) == first}


def table(runs: list[tuple[str, str]], steps: list[int]) -> str:
    header = ["run", "directory"] + [f"{s // 1000}k: SAT, DC (m)" for s in steps] + [
        "env steps in the run", "at minute"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for label, run_dir in runs:
        points = evaluations(run_dir)
        cells = []
        for s in steps:
            if s in points:
                sat, dc, _ = points[s]
                cells.append(f"{round(10 * sat)}/10, {dc:.1f}")
            else:
                cells.append("–")
        last = max(points) if points else 0
        minute = f"{points[last][2] / 60:.1f}" if points else "–"
        lines.append(f"| {label} | `{run_dir}` | " + " | ".join(cells)
                     + f" | {last:,} | {minute} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="LABEL=RUN_DIR")
    parser.add_argument("--steps", required=True, help="env steps, comma-separated")
    parser.add_argument("--write", help="a page with the section's markers")
    parser.add_argument("--section", default="curve_points")
    args = parser.parse_args()
    runs = [tuple(item.split("=", 1)) if "=" in item else (item, item) for item in args.runs]
    text = table(runs, [int(s) for s in args.steps.split(",")])
    print(text)
    if args.write:
        write_section(args.write, args.section, text)


if __name__ == "__main__":
    main()
