"""Learning curves of several training runs in one figure, with a label per run
(``jaxstl plot`` draws the same; this keeps the ``label=run_dir`` form the committed
figures were made with).

    python benchmarks/learning_curves.py --out results/satisfy/hopper-learners \\
        "CrossQ 256=results/satisfy/curves/crossq-256" "SAC=results/satisfy/curves/sac-quick" ...

Arguments with the same label (seeds run apart) share its colour and legend entry.
Writes ``OUT.png`` and ``OUT.svg``.
"""

from __future__ import annotations

import argparse
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from agents.plot import plot_runs  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="label=run_dir")
    parser.add_argument("--out", required=True, help="output path without extension")
    parser.add_argument("--title", default="")
    args = parser.parse_args()
    labels, dirs = [], []
    for item in args.runs:
        if "=" not in item:
            raise SystemExit(f"{item!r}: expected label=run_dir")
        label, run_dir = item.rsplit("=", 1)
        labels.append(label)
        dirs.append(run_dir)
    for ext in ("png", "svg"):
        plot_runs(dirs, f"{args.out}.{ext}", labels, args.title)
    print(f"wrote {args.out}.png and .svg")


if __name__ == "__main__":
    main()
