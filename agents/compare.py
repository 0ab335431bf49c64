"""The paper's experiment: train under several semantics, evaluate, tabulate and plot.

``compare(env, semantics, steps, seeds, run_dir)`` trains every semantics (and seed) in
one compiled program (resuming from the run's checkpoints when it has them, so a budget
can be spread over several sittings), evaluates each policy with :mod:`agents.evaluate`,
and writes into ``run_dir``:

- ``table.md`` / ``table.csv``: Table 4's layout (CC, DC, MoS, SAT, DR per semantics,
  mean ± std over all evaluation episodes of all seeds), with the paper's numbers beside;
- ``learning_curves.{png,svg}``: episode STL return and default return against env steps
  and minutes, one colour per semantics, a line per seed (``jaxstl plot``'s figure);
- ``robustness_traces.{png,svg}``: the classical robustness of the spec over one
  evaluation episode per semantics;
- ``metrics.{png,svg}``: the metrics as bars;
- ``eval-last/evaluation.{json,csv}`` of the last policies and, where the run kept best
  policies (``eval_every`` > 0), ``eval-best/evaluation.{json,csv}`` of those: 100 stochastic
  episodes each by default, with gym's unhealthy termination off.

``benchmarks/table4.py`` gathers such run directories (one per env) into one report.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import time
from typing import Optional, Sequence

import numpy as np

from agents.config import config_from
from agents.metrics import EPISODE_METRICS, TABLE4_METRICS
from jaxstl.atomic import atomic_write, write_json, write_text

__all__ = ["PAPER_CODE_PREFIX", "PAPER_TABLE4", "paper_row", "compare", "tabulate",
           "table_rows", "write_table", "plot_all", "plot_learning_curves"]

# The paper's Table 4 (Singh & Saha, AAAI 2023; means over 100 episodes of one trained
# controller each): env -> semantics -> (CC as its code computed it, DC, MoS, SAT out of
# 100 or None for HalfCheetah, DR = gym v3 return).
PAPER_TABLE4 = {
    "halfcheetah": {"classical": (16127.17, 307.66, 7.30, None, 5755.00),
                    "agm": (16599.73, 406.29, 10.03, None, 7716.32),
                    "lse": (15311.38, 111.86, 4.25, None, 1850.36),
                    "softmax": (14154.17, 471.29, 10.76, None, 9047.92),
                    "sss": (14647.78, 541.90, 12.04, None, 10453.96)},
    "hopper": {"classical": (1698.20, 12.08, 0.68, 99, 2505.08),
               "agm": (928.52, 12.72, 0.58, 0, 2196.76),
               "lse": (42.81, 0.02, -0.26, 0, 31.91),
               "softmax": (1571.84, 13.99, 0.69, 100, 2745.39),
               "sss": (1231.04, 17.25, 0.69, 100, 3153.21)},
    "ant": {"classical": (12055.73, 34.97, 0.32, 99, 13.95),
            "agm": (9089.84, 40.04, 0.31, 100, 366.71),
            "lse": (220.42, 0.32, 0.21, 100, -11.70),
            "softmax": (10938.52, 38.61, 0.32, 100, 150.44),
            "sss": (12678.64, 85.03, 0.30, 100, 967.26)},
    "walker2d": {"classical": (5614.93, 8.56, 0.71, 99, 2056.56),
                 "agm": (76.63, -0.07, -0.37, 0, -1.54),
                 "lse": (368.15, -0.08, -0.14, 0, 44.25),
                 "softmax": (10359.56, -4.53, 0.33, 94, 413.97),
                 "sss": (10743.50, 18.71, 0.59, 100, 3333.06)},
    "swimmer": {"classical": (626.38, -1.59, 0.37, 100, -40.05),
                "agm": (87.48, 0.78, 0.00, 100, 19.46),
                "lse": (56.31, 0.25, -0.06, 100, 6.35),
                "softmax": (573.94, 0.05, 0.07, 3, 0.98),
                "sss": (1256.99, 7.18, 0.37, 99, 179.09)},
    "humanoid": {"classical": (2072.98, 6.66, 0.28, 99, 5396.01),
                 "agm": (3143.56, 18.43, 0.24, 100, 6352.30),
                 "lse": (1531.31, 2.25, 0.09, 100, 5060.10),
                 "softmax": (2313.87, 7.94, 0.28, 100, 5505.03),
                 "sss": (2901.91, 26.79, 0.27, 100, 7054.92)},
}

PAPER_CODE_PREFIX = "paper-"
"""The prefix of the semantics that compute as the paper's published code did
(``paper-agm``, ``paper-softmax``; docs/paper.md)."""


def paper_row(env: str, semantics: str):
    """The paper's Table 4 figures for ``semantics`` in ``env``, or None. The paper's AGM and
    SoftMax rows were computed by its code's semantics, so they are set beside ``paper-agm``
    and ``paper-softmax`` as well as beside ``agm`` and ``softmax``."""
    rows = PAPER_TABLE4.get(env, {})
    return rows.get(semantics, rows.get(semantics.removeprefix(PAPER_CODE_PREFIX)))


_PRETTY = {"classical": "Classical", "agm": "AGM", "lse": "LSE", "softmax": "SoftMax",
           "sss": "SSS"}
_MEANS = tuple(m for m in EPISODE_METRICS if m not in ("SAT", "stl_return", "nonfinite"))
"""The metrics tabulated as mean ± std over episodes (SAT is a count)."""
TABLE_COLUMNS = ("semantics", "CC", "cc_code", "DC", "MoS", "SAT", "DR", "length",
                 *("paper_" + m for m in TABLE4_METRICS))


def _pooled(per_episode: Sequence[dict], name: str) -> np.ndarray:
    return np.concatenate([np.asarray(m[name], np.float64) for m in per_episode])


def table_rows(env: str, per_semantics: dict) -> list[dict]:
    """One row per semantics from ``{semantics: [per-episode metric dicts, one per
    seed]}``: mean and std over all episodes pooled; SAT as a count out of the total."""
    rows = []
    from agents.config import preset_env

    for name, seeds in per_semantics.items():
        row = {"semantics": name}
        # episodes whose physics went non-finite are counted, not averaged: their last
        # finite states can hold values of 1e10 that would swamp every mean
        finite = (_pooled(seeds, "nonfinite") == 0 if all("nonfinite" in m for m in seeds)
                  else np.ones(_pooled(seeds, "DC").shape, bool))
        for metric in _MEANS:
            values = _pooled(seeds, metric)[finite]
            row[metric] = ((float(np.mean(values)), float(np.std(values))) if values.size
                           else (math.nan, math.nan))
        row["nonfinite"] = (int(np.sum(_pooled(seeds, "nonfinite")))
                            if all("nonfinite" in m for m in seeds) else None)
        sat = _pooled(seeds, "SAT")[finite]
        row["SAT"] = None if np.all(np.isnan(sat)) else (int(np.sum(sat)), int(sat.size))
        # the paper trained on gym's models: gym:hopper's rows sit beside Hopper's
        ref = paper_row(preset_env(env), name)
        for i, metric in enumerate(TABLE4_METRICS):
            row["paper_" + metric] = None if ref is None else ref[i]
        rows.append(row)
    return rows


def _fmt_stat(value) -> str:
    if value is None:
        return "-"
    mean, std = value
    return f"{mean:.3g} ± {std:.2g}"


def write_table(rows: list[dict], env: str, out_dir: str, note: str = "") -> tuple[str, str]:
    """``table.md`` (the paper's layout, ours beside the paper's) and ``table.csv``;
    written to temporary files and renamed into place."""
    md = [f"### {env}", ""]
    if note:
        md += [note, ""]
    md += ["| Semantics | CC | cc_code | DC | MoS | SAT | DR | length | non-finite | "
           "paper cc_code | paper DC | paper MoS | paper SAT | paper DR |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        sat = "-" if r["SAT"] is None else f"{r['SAT'][0]}/{r['SAT'][1]}"
        paper = [("-" if r[f"paper_{m}"] is None else
                  (f"{r[f'paper_{m}']}/100" if m == "SAT" else f"{r[f'paper_{m}']:g}"))
                 for m in TABLE4_METRICS]
        md.append("| " + " | ".join([_PRETTY.get(r["semantics"], r["semantics"]),
                                     _fmt_stat(r["CC"]), _fmt_stat(r["cc_code"]),
                                     _fmt_stat(r["DC"]), _fmt_stat(r["MoS"]), sat,
                                     _fmt_stat(r["DR"]), _fmt_stat(r["length"]),
                                     "-" if r["nonfinite"] is None else str(r["nonfinite"])]
                                    + paper)
                  + " |")
    md_path, csv_path = os.path.join(out_dir, "table.md"), os.path.join(out_dir, "table.csv")
    write_text(md_path, "\n".join(md) + "\n")
    with atomic_write(csv_path, newline="") as fh:
        writer = csv.writer(fh)
        header = ["semantics"]
        for m in _MEANS:
            header += [m, m + "_std"]
        header += ["SAT", "episodes", "nonfinite", "paper_cc_code", "paper_DC", "paper_MoS", "paper_SAT",
                   "paper_DR"]
        writer.writerow(header)
        for r in rows:
            line = [r["semantics"]]
            for m in _MEANS:
                line += list(r[m])
            line += (["", ""] if r["SAT"] is None else list(r["SAT"]))
            line += ["" if r["nonfinite"] is None else r["nonfinite"]]
            line += ["" if r[f"paper_{m}"] is None else r[f"paper_{m}"]
                     for m in TABLE4_METRICS]
            writer.writerow(line)
    return md_path, csv_path


# ---- plots -----------------------------------------------------------------------------
def _save(fig, out_dir: str, stem: str) -> list[str]:
    paths = []
    for ext in ("png", "svg"):
        path = os.path.join(out_dir, f"{stem}.{ext}")
        with atomic_write(path, "wb") as fh:
            fig.savefig(fh, format=ext, dpi=110, bbox_inches="tight")
        paths.append(path)
    return paths


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_learning_curves(run_dir: str, env: str, out_dir: Optional[str] = None) -> list[str]:
    """``learning_curves.{png,svg}``: the episode STL and default returns of a run
    directory's metrics.csv against env steps and minutes, one colour per semantics
    (``jaxstl plot``'s figure, with these panels)."""
    from agents.plot import RETURN_PANELS, plot_runs

    out_dir = run_dir if out_dir is None else out_dir
    title = f"{env}: training returns, one colour per semantics (a line per seed)"
    return [plot_runs([run_dir], os.path.join(out_dir, f"learning_curves.{ext}"), [""], title,
                      RETURN_PANELS) for ext in ("png", "svg")]


def plot_all(run_dir: str, rows: list[dict], traces: dict, env: str,
             out_dir: Optional[str] = None) -> list[str]:
    """Learning curves, one robustness trace per semantics, and the metrics as bars."""
    plt = _pyplot()
    out_dir = run_dir if out_dir is None else out_dir
    paths = plot_learning_curves(run_dir, env, out_dir)

    fig, ax = plt.subplots(figsize=(7, 4))
    for name, trace in traces.items():
        ax.plot(np.arange(1, len(trace) + 1), trace, label=_PRETTY.get(name, name))
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("step")
    ax.set_ylabel("online robustness (classical)")
    ax.set_title(f"{env}: one evaluation episode per semantics")
    ax.legend()
    paths += _save(fig, out_dir, "robustness_traces")
    plt.close(fig)

    shown = [("CC", "CC (paper's definition)"), ("DC", "DC"), ("MoS", "MoS"),
             ("DR", "DR"), ("SAT", "SAT (fraction)")]
    fig, axes = plt.subplots(1, len(shown), figsize=(3.2 * len(shown), 3.4))
    labels = [_PRETTY.get(r["semantics"], r["semantics"]) for r in rows]
    for ax, (metric, title) in zip(axes, shown):
        if metric == "SAT":
            values = [np.nan if r["SAT"] is None else r["SAT"][0] / r["SAT"][1] for r in rows]
            errors = None
        else:
            values = [r[metric][0] for r in rows]
            errors = [r[metric][1] for r in rows]
        ax.bar(labels, values, yerr=errors, color=[f"C{i}" for i in range(len(rows))])
        ax.set_title(title)
        ax.tick_params(axis="x", rotation=45)
    fig.suptitle(f"{env}: evaluation metrics (mean ± std over episodes)")
    fig.tight_layout()
    paths += _save(fig, out_dir, "metrics")
    plt.close(fig)
    return paths


# ---- the experiment ----------------------------------------------------------------------
def compare(env: str, semantics: Sequence[str], steps: Optional[int], seeds: int, run_dir: str,
            episodes: int = 100, preset: str = "quick", deterministic: bool = False,
            progress: bool = True, resume: bool = False, start_if_new: bool = False,
            **overrides) -> dict:
    """Train (or, with ``resume``, continue: :func:`agents.train.train`), evaluate and write
    the table and plots; returns the rows."""
    from agents.evaluate import evaluate
    from agents.rundir import check_run_dir, load_config, resume_config
    from agents.train import prepare, train

    if steps is not None:
        overrides["total_steps"] = steps
    config = config_from(preset, env, semantics=tuple(semantics), seeds=seeds, **overrides)
    started = time.perf_counter()
    resume = resume or start_if_new
    if resume and os.path.isfile(os.path.join(run_dir, "config.json")):
        config = resume_config(load_config(run_dir), dataclasses.asdict(config), run_dir)
    check_run_dir(run_dir, config, resume, start_if_new)   # before the env is built
    trainer = prepare(config)
    train(config, run_dir, resume=resume, progress=progress, trainer=trainer,
          start_if_new=start_if_new, started=started)
    # the paper's protocol: stochastic episodes, gym's unhealthy termination off (a fall is
    # a violation the spec sees), MoS and SAT under classical semantics; the last policies
    # into eval-last/ (the table), the best ones into eval-best/
    protocol = dict(episodes=episodes, deterministic=deterministic,
                    terminate_when_unhealthy=False)
    summary = evaluate(run_dir, **protocol)
    if config.eval_every:
        evaluate(run_dir, which="best", **protocol)
    rows, note = tabulate(run_dir, config, summary)
    return {"rows": rows, "config": config, "summary": summary, "note": note}


def _paper_steps(env: str) -> str:
    """The env steps the paper trained ``env`` for (its preset: 1M, Humanoid 2M)."""
    try:
        steps = config_from("paper", env).total_steps
    except ValueError:      # an env of the user's (ConfigError is a ValueError)
        return "1M steps (2M for Humanoid)"
    return f"{steps / 1e6:g}M steps"


def tabulate(run_dir: str, config, summary: dict) -> tuple[list, str]:
    """Table 4 and the plots from a run directory's evaluation of its last policies
    (``eval-last/evaluation.csv``)."""
    from agents.rundir import evaluation_file

    per_semantics: dict = {}
    with open(evaluation_file(run_dir, "last"), newline="") as fh:
        for row in csv.DictReader(fh):
            if row["semantics"] == "random":
                continue
            seeds_of = per_semantics.setdefault(row["semantics"], {})
            metrics = seeds_of.setdefault(row["seed"], {})
            for key, value in row.items():
                if key not in ("semantics", "seed", "episode"):
                    metrics.setdefault(key, []).append(float(value))
    per_semantics = {k: list(v.values()) for k, v in per_semantics.items()}
    rows = table_rows(config.env, per_semantics)
    episodes, deterministic = summary["episodes"], summary["deterministic"]
    note = (f"Ours: {config.total_steps:,} env steps per run, {config.seeds} seed(s), "
            f"{list(config.hidden_sizes)} nets, batch {config.batch_size}, {config.num_envs} "
            f"envs, UTD {config.utd:g}; {episodes} "
            f"{'deterministic' if deterministic else 'stochastic'} evaluation episodes per "
            f"seed on Brax ({config.backend}"
            + (f", solver {config.solver}" if config.solver else "") + "); episodes whose "
            "physics went non-finite are counted apart and left out of the means. Paper: "
            f"{_paper_steps(config.env)} (SB3 SAC, gym v3 mujoco-py), 100 episodes; its CC "
            "column is our cc_code; "
            "Brax's default rewards differ from gym v3's in details, so DR compares loosely.")
    write_table(rows, config.env, run_dir, note)
    traces = {label.split("/")[0]: trace for label, trace in summary["traces"].items()
              if label.endswith(f"seed{config.seed}")}
    plot_all(run_dir, rows, traces, config.env)
    write_json(os.path.join(run_dir, "table.json"), {"note": note, "rows": rows})
    return rows, note
