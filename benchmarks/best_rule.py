"""What the best-policy rule picks, replayed on the evaluations a run logged.

Each run's ``metrics.csv`` holds the evaluations during training (``eval_SAT``,
``eval_MoS``, ``eval_DC`` every ``eval_every`` steps); this replays
:func:`agents.best.choose_best` over them, for each tie band, and prints the step each
band keeps with that evaluation's SAT, MoS and DC. Band 0 is the strict order (SAT, then
MoS) that runs used before the band.

    python benchmarks/best_rule.py results/satisfy/hopper* results/satisfy/walker2d
    python benchmarks/best_rule.py --bands 0,0.01,0.02,0.05 RUN [RUN ...]

Writes ``benchmarks/results/best_rule.json`` (``--out``).
"""

from __future__ import annotations

import argparse
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

from agents import metrics_log  # noqa: E402
from agents.best import choose_best  # noqa: E402
from jaxstl.atomic import write_json  # noqa: E402


def evaluations(run_dir: str) -> dict:
    """Per (semantics, seed): the logged evaluations in order, ``[(steps, {SAT, MoS,
    DC})]``."""
    out: dict = {}
    for row in metrics_log.read_metric_rows(os.path.join(run_dir, "metrics.csv")):
        if row["eval_MoS"] in ("", None):
            continue
        result = {k: float(row["eval_" + k]) for k in metrics_log.EVAL_COLUMNS}
        out.setdefault(f"{row['semantics']}/seed{row['seed']}", []).append(
            (int(row["env_steps"]), result))
    return out


def replay(logged: list, band: float) -> tuple[int, dict]:
    kept, top = None, -np.inf
    for steps, result in logged:
        replace, top = choose_best(None if kept is None else kept[1], top, result, band)
        if replace:
            kept = (steps, result)
    return kept


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="run directories")
    parser.add_argument("--bands", default="0,0.02", help="tie bands to replay (0,0.02)")
    parser.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "results",
                                                      "best_rule.json"))
    args = parser.parse_args(argv)
    bands = [float(b) for b in args.bands.split(",")]
    table = []
    for run in args.runs:
        for label, logged in evaluations(run).items():
            entry = {"run": os.path.relpath(run, ROOT), "policy": label}
            for band in bands:
                steps, result = replay(logged, band)
                entry[f"band {band:g}"] = {"env_steps": steps, **result}
            table.append(entry)
    header = f"{'run':40s} {'policy':12s} " + " ".join(f"{'band ' + format(b, 'g'):>24s}"
                                                       for b in bands)
    print(header)
    for entry in table:
        cells = []
        for band in bands:
            c = entry[f"band {band:g}"]
            cells.append(f"{c['env_steps'] // 1000:>4d}k SAT {c['SAT']:.1f} MoS {c['MoS']:.3f} "
                         f"DC {c['DC']:5.1f}")
        print(f"{entry['run']:40s} {entry['policy']:12s} " + " ".join(cells))
    write_json(args.out, {"command": "python benchmarks/best_rule.py " + " ".join(
        sys.argv[1:] if argv is None else argv), "runs": table})
    return 0


if __name__ == "__main__":
    sys.exit(main())
