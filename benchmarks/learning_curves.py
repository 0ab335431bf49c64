"""Learning curves of several training runs in one figure: the evaluations during training
(``eval_SAT``, ``eval_MoS``, ``eval_DC`` in each run's ``metrics.csv``) against wall-clock
minutes (the run's own clock, compile included) and against env steps.

    python benchmarks/learning_curves.py --out results/satisfy/hopper-learners \\
        "CrossQ 256=results/satisfy/curves/crossq-256" "SAC=results/satisfy/curves/sac-quick" ...

Each argument is ``label=run_dir``; a run with several seeds draws one line per seed, and
arguments with the same label (seeds run apart) share its colour and legend entry.
Writes ``OUT.png`` and ``OUT.svg``.
"""

from __future__ import annotations

import argparse
import csv
import os

from jaxstl.atomic import atomic_write

METRICS = (("eval_SAT", "SAT (fraction of episodes)"), ("eval_MoS", "MoS"),
           ("eval_DC", "DC (m)"))


def read_curves(run_dir: str) -> dict:
    """{(semantics, seed): {"env_steps": [...], "minutes": [...], metric: [...]}} from the
    rows of ``metrics.csv`` that carry an evaluation."""
    path = os.path.join(run_dir, "metrics.csv")
    if not os.path.isfile(path):
        raise SystemExit(f"{run_dir}: no metrics.csv")
    curves: dict = {}
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            if not row.get("eval_MoS"):
                continue
            c = curves.setdefault((row["semantics"], row["seed"]),
                                  {"env_steps": [], "minutes": [],
                                   **{m: [] for m, _ in METRICS}})
            c["env_steps"].append(int(row["env_steps"]))
            c["minutes"].append(float(row["wall_s"]) / 60)
            for m, _ in METRICS:
                c[m].append(float(row[m]))
    return curves


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="label=run_dir")
    parser.add_argument("--out", required=True, help="output path without extension")
    parser.add_argument("--title", default="")
    args = parser.parse_args()
    runs = []
    for item in args.runs:
        if "=" not in item:
            raise SystemExit(f"{item!r}: expected label=run_dir")
        label, run_dir = item.rsplit("=", 1)
        runs.append((label, read_curves(run_dir)))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(METRICS), figsize=(4.2 * len(METRICS), 7), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    labels: dict = {}   # one colour and one legend entry per label (runs of several seeds)
    for label, curves in runs:
        first = label not in labels
        k = labels.setdefault(label, len(labels))
        for n, ((semantics, seed), c) in enumerate(sorted(curves.items())):
            name = label if n == 0 and first else None
            n += 0 if first else 1
            for row, x in enumerate(("minutes", "env_steps")):
                for col, (m, _) in enumerate(METRICS):
                    axes[row][col].plot(c[x], c[m], marker="o", ms=3,
                                        color=colours[k % len(colours)], label=name,
                                        alpha=0.9 if n == 0 else 0.6)
    for col, (_, title) in enumerate(METRICS):
        axes[0][col].set_xlabel("wall-clock minutes (compile included)")
        axes[1][col].set_xlabel("env steps")
        for row in range(2):
            axes[row][col].set_ylabel(title)
            axes[row][col].grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    if args.title:
        fig.suptitle(args.title)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    for ext in ("png", "svg"):
        with atomic_write(f"{args.out}.{ext}", "wb") as fh:
            fig.savefig(fh, format=ext, dpi=110)
    print(f"wrote {args.out}.png and .svg")


if __name__ == "__main__":
    main()
