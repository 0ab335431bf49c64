"""Learning curves of one or several training runs in one figure (``jaxstl plot``).

Columns: the evaluations during training (``eval_SAT``, ``eval_MoS``, ``eval_DC``) and the
episode STL return, from each run's ``metrics.csv``; rows: against env steps and against
the run's own clock (start-up and compiles included). One colour per run and semantics;
the seeds of one run and semantics share it.

    jaxstl plot results/satisfy/hopper results/satisfy/walker2d --out curves.png
"""

from __future__ import annotations

import os
from typing import Optional, Sequence

import numpy as np

from agents.metrics import eval_column
from agents.metrics_log import read_metric_table
from jaxstl.atomic import atomic_write

__all__ = ["read_curves", "plot_runs", "PANELS", "RETURN_PANELS"]

_TITLES = {"SAT": "SAT (fraction of eval episodes)", "MoS": "MoS (classical)", "DC": "DC (m)"}
PANELS = (*((eval_column(m), _TITLES[m]) for m in ("SAT", "MoS", "DC")),
          ("stl_return", "episode STL return (own semantics)"))
"""The plotted columns of metrics.csv and their axis titles."""
RETURN_PANELS = (("stl_return", "episode STL return (own semantics)"),
                 ("default_return", "episode default return (the env's own reward)"))
"""The training returns (``jaxstl compare``'s learning_curves)."""


def read_curves(run_dir: str, panels=PANELS) -> dict:
    """``{(semantics, seed): {column: array}}`` with ``env_steps``, ``minutes`` and the
    ``panels``' columns; NaN where a row has no value (no evaluation at that log point, no
    episode ended). RunDirError naming the file for a run without one of them."""
    table = read_metric_table(run_dir, ["wall_s", *(m for m, _ in panels)])
    for curves in table.values():
        curves["minutes"] = curves.pop("wall_s") / 60
    return table


def plot_runs(run_dirs: Sequence[str], out: str, labels: Optional[Sequence[str]] = None,
              title: str = "", panels=PANELS) -> str:
    """Draw the runs' curves into ``out`` (PNG, or SVG/PDF by its extension), written
    atomically; returns ``out``. ``labels``: one per run (default: the directories'
    names); runs with the same label share their colours (seeds run apart). ``panels``:
    ``(column, axis title)`` of metrics.csv, one column of the figure each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(labels) if labels else [os.path.basename(os.path.normpath(r))
                                          for r in run_dirs]
    if len(labels) != len(run_dirs):
        raise ValueError(f"{len(labels)} labels for {len(run_dirs)} runs")
    runs = [(label, read_curves(run, panels)) for label, run in zip(labels, run_dirs)]
    fig, axes = plt.subplots(2, len(panels), figsize=(4.0 * len(panels), 7), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    colour_of: dict = {}
    for label, curves in runs:
        several = len({s for s, _ in curves}) > 1
        for (semantics, seed), c in sorted(curves.items()):
            key = f"{label} {semantics}".strip() if several else label
            first = key not in colour_of
            colour = colours[colour_of.setdefault(key, len(colour_of)) % len(colours)]
            for row, x in enumerate(("env_steps", "minutes")):
                for col, (metric, _) in enumerate(panels):
                    y = c[metric]
                    ok = np.isfinite(y) & np.isfinite(c[x])
                    if not ok.any():
                        continue
                    axes[row][col].plot(c[x][ok], y[ok], marker="o" if metric.startswith(
                        "eval_") else None, ms=3, color=colour, alpha=0.85,
                        label=key if first and row == 0 and col == 0 else None)
    for col, (_, name) in enumerate(panels):
        axes[0][col].set_xlabel("env steps")
        axes[1][col].set_xlabel("minutes (the run's clock, start-up included)")
        for row in range(2):
            axes[row][col].set_ylabel(name)
            axes[row][col].grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    ext = os.path.splitext(out)[1].lstrip(".").lower() or "png"
    if ext not in ("png", "svg", "pdf"):
        raise ValueError(f"--out {out}: choose a .png, .svg or .pdf file")
    directory = os.path.dirname(os.path.abspath(out))
    os.makedirs(directory, exist_ok=True)
    with atomic_write(out, "wb") as fh:
        fig.savefig(fh, format=ext, dpi=110)
    plt.close(fig)
    return out
