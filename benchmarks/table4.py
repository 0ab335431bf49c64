"""The paper's Table 4, ours beside the paper's: ``results/table4/README.md`` from the run
directories of ``jaxstl compare`` (one per env, every semantics in it).

    python benchmarks/table4.py results/table4/hopper results/table4/walker2d ...
    python benchmarks/table4.py --out results/table4/README.md results/table4/*/
    python benchmarks/table4.py --out grid/README.md grid     # a jaxstl sweep's directory

One env's seeds may come from several runs (``jaxstl compare --env hopper --seed 1
--run-dir results/table4/hopper-seed1``: a seed per run fits a working session where three
seeds in one program do not); they are pooled, and must be the same experiment.

For each run directory it reads the evaluations of the last policies
(``eval-last/evaluation.csv``; in runs evaluated before that layout, ``evaluation.csv``) and
of the best ones (``eval-best/evaluation.csv``), the config and ``metrics.csv``, and
writes, per env:

- a table: per semantics, SAT, MoS and DC of the best and of the last policies (pooled over
  every episode of every seed; with several seeds, the range of the per-seed means), and the
  paper's SAT, MoS and DC;
- the learning curves (``<env>-curves.png``: SAT, MoS, DC and STL return against env steps
  and wall-clock, one colour per semantics);
- one sentence per metric saying which semantics leads, and, where there are several
  seeds, whether its lead is beyond the spread between seeds (its worst seed beats the
  runner-up's best) or within it.

Nothing is typed in by hand: rerun it after any run changes.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

from agents.compare import PAPER_TABLE4  # noqa: E402
from agents.config import config_from, describe_training  # noqa: E402
from agents.metrics import TABLE4_METRICS  # noqa: E402
from agents.rundir import RunDirError, evaluation_file, load_config  # noqa: E402
from jaxstl.atomic import write_text  # noqa: E402

PRETTY = {"classical": "Classical", "agm": "AGM", "lse": "LSE", "softmax": "SoftMax",
          "sss": "SSS"}
SHOWN = ("SAT", "MoS", "DC")
PAPER_INDEX = {m: TABLE4_METRICS.index(m) for m in SHOWN}


def read_episodes(path: str) -> dict:
    """``{semantics: {seed: {metric: array over episodes}}}`` from an evaluation.csv
    (the random baseline left out)."""
    if not os.path.isfile(path):
        raise RunDirError(f"{path}: no such evaluation (run `jaxstl compare` or `jaxstl "
                          "evaluate` first)")
    out: dict = {}
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            if row["semantics"] == "random":
                continue
            seed = out.setdefault(row["semantics"], {}).setdefault(int(row["seed"]), {})
            for name in SHOWN + ("nonfinite",):
                seed.setdefault(name, []).append(float(row[name]))
    return {s: {k: {m: np.asarray(v) for m, v in d.items()} for k, d in seeds.items()}
            for s, seeds in out.items()}


def summarise(per_seed: dict) -> dict:
    """Per metric: the pooled mean over all (finite) episodes, and the per-seed means."""
    out = {}
    for name in SHOWN:
        pooled, means = [], []
        for metrics in per_seed.values():
            keep = metrics["nonfinite"] == 0
            values = metrics[name][keep]
            if name == "SAT" and np.all(np.isnan(values)):
                continue
            pooled.append(values)
            means.append(float(np.mean(values)) if values.size else np.nan)
        if not pooled:
            out[name] = None
            continue
        values = np.concatenate(pooled)
        out[name] = {"mean": float(np.mean(values)), "std": float(np.std(values)),
                     "count": int(np.sum(values)) if name == "SAT" else None,
                     "episodes": int(values.size), "seed_means": means}
    return out


def _cell(stat, name: str) -> str:
    if stat is None:
        return "–"
    if name == "SAT":
        text = f"{stat['count']}/{stat['episodes']}"
    else:
        text = f"{stat['mean']:.3g} ± {stat['std']:.2g}"
    if len(stat["seed_means"]) > 1:
        low, high = min(stat["seed_means"]), max(stat["seed_means"])
        text += (f" (seeds {low:.0%}–{high:.0%})" if name == "SAT"
                 else f" (seeds {low:.3g}–{high:.3g})")
    return text


def _paper(env: str, semantics: str, name: str) -> str:
    ref = PAPER_TABLE4.get(env, {}).get(semantics)
    if ref is None or ref[PAPER_INDEX[name]] is None:
        return "–"
    value = ref[PAPER_INDEX[name]]
    return f"{value}/100" if name == "SAT" else f"{value:g}"


def leader_sentence(env: str, stats: dict, which: str) -> str:
    """Which semantics leads on each metric, and whether beyond the seed spread."""
    parts = []
    for name in SHOWN:
        ranked = sorted(((s[name]["mean"], sem, s[name]) for sem, s in stats.items()
                         if s[name] is not None), key=lambda r: r[0], reverse=True)
        if not ranked:
            continue
        top_mean, top, top_stat = ranked[0]
        if len(ranked) == 1:
            parts.append(f"{name}: {PRETTY.get(top, top)} (alone)")
            continue
        second_mean, second, second_stat = ranked[1]
        tied = [PRETTY.get(sem, sem) for mean, sem, _ in ranked if mean == top_mean]
        if len(tied) > 1:
            parts.append(f"{name}: a tie of {', '.join(tied)}")
            continue
        text = f"{name}: {PRETTY.get(top, top)}, ahead of {PRETTY.get(second, second)}"
        if len(top_stat["seed_means"]) > 1 and len(second_stat["seed_means"]) > 1:
            beyond = min(top_stat["seed_means"]) > max(second_stat["seed_means"])
            text += (" beyond the spread between seeds" if beyond
                     else " within the spread between seeds")
        parts.append(text)
    return f"{which} policies: " + "; ".join(parts) + "."


# What may differ between the run directories of one env: which seeds each ran, and the
# wall-clock limit (a step limit is what makes the runs comparable).
PER_RUN_FIELDS = ("seed", "seeds", "time_budget_min")


def expand_sweeps(paths) -> list:
    """The run directories named: a directory that is not itself a run (no config.json),
    such as a ``jaxstl sweep`` directory or ``results/table4``, stands for every run in it
    whose compare finished (its table.json written), in name order."""
    runs = []
    for path in paths:
        if os.path.isfile(os.path.join(path, "config.json")) or not os.path.isdir(path):
            runs.append(path)
            continue
        inside = sorted(os.path.join(path, name) for name in os.listdir(path))
        finished = [run for run in inside if os.path.isfile(os.path.join(run, "table.json"))]
        unfinished = [run for run in inside if os.path.isfile(os.path.join(run, "config.json"))
                      and run not in finished]
        if unfinished:
            print(f"table4: left out, not finished: {', '.join(unfinished)}", file=sys.stderr)
        if not finished:
            raise RunDirError(f"{path} holds no finished jaxstl compare run (a directory "
                              "with table.json)")
        runs.extend(finished)
    return runs


def group_by_env(run_dirs) -> dict:
    """``{env: [(run dir, its config), ...]}`` in the order given. One env's seeds may come from
    several ``jaxstl compare`` runs (``--seed N`` each), which must then be the same
    experiment: the same config but for :data:`PER_RUN_FIELDS`."""
    groups: dict = {}
    for run in run_dirs:
        config = load_config(run)
        groups.setdefault(config.env, []).append((run, config))
    for env, configs in groups.items():
        (first_run, first), *others = configs
        first = dataclasses.asdict(first)
        for run, config in others:
            other = dataclasses.asdict(config)
            for name in first:
                if name not in PER_RUN_FIELDS and first[name] != other[name]:
                    raise RunDirError(f"{run} and {first_run} are both {env} but differ in "
                                      f"{name} ({other[name]!r} vs {first[name]!r}): not one "
                                      "experiment")
    return groups


def read_runs(runs, which: str) -> dict:
    """:func:`read_episodes` of each run's evaluation of its ``which`` policies (``last``,
    ``best``: ``agents.rundir.evaluation_file``), the seeds merged; a seed of a semantics
    found in two runs is refused."""
    merged: dict = {}
    where: dict = {}
    for run in runs:
        for sem, seeds in read_episodes(evaluation_file(run, which)).items():
            for seed, metrics in seeds.items():
                if (sem, seed) in where:
                    raise RunDirError(f"{sem} seed {seed} is in both {where[sem, seed]} and "
                                      f"{run}")
                where[sem, seed] = run
                merged.setdefault(sem, {})[seed] = metrics
    return merged


# What the paper's published code did differently (docs/paper.md), by semantics: the causes
# a gap between its row and ours can be put down to. Each held the paper's own row back, so
# each is offered only for a gap where ours is ahead of the paper's.
_AGM_CAUSE = ("the paper's AGM `eventually` over an all-negative window returned -(G+1) "
              "instead of 1-G, and a mostly negative reward with gym's termination on made "
              "dying early pay (its saved AGM controllers ended episodes within 7-77 steps); "
              "ours is the published AGM on the normalised spec")
_SOFTMAX_CAUSE = ("the paper's SoftMax `always` over a positive window used exp(s) instead of "
                  "exp(-nu s), a soft max where a soft min belongs; ours is the published "
                  "SoftMax")
KNOWN_CAUSES = {
    "agm": {"SAT": _AGM_CAUSE, "DC": _AGM_CAUSE},
    "softmax": {"SAT": _SOFTMAX_CAUSE, "DC": _SOFTMAX_CAUSE},
    "lse": {"DC": "unnormalised LSE with beta = 1 is offset by log(n) over an n-sample "
                  "window, which drowns the speed margin",
            "SAT": "the paper's LSE controllers, with gym's termination on and a mostly "
                   "negative reward from LSE's log(n) offset, learned to fall within 7-77 "
                   "steps, which SAT counts as a violation"},
}
"""Semantics -> metric -> the cause of a gap in that metric where ours is ahead."""
NEEDS_SAFETY = {"softmax", "lse"}
"""Semantics whose known cause acts through the spec's safety (``always``) part: the
SoftMax bug is in ``always``, LSE's offset drowns a margin only in a conjunction. An env
whose spec has none (HalfCheetah) does not get them."""
SAT_GAP = 20        # episodes of 100
DC_GAP = 2.0        # metres, and a factor of 2


def _leaders(values: dict) -> list:
    """The semantics with the top value (several where tied); none without values."""
    present = {s: v for s, v in values.items() if v is not None and np.isfinite(v)}
    if not present:
        return []
    top = max(present.values())
    return [s for s, v in present.items() if v == top]


def _names(group) -> str:
    return "/".join(PRETTY.get(s, s) for s in group)


def leaders_beside_paper(env: str, ours: dict, name: str) -> tuple[list, list]:
    """The semantics whose policies in ``ours`` lead on metric ``name``, and those whose
    rows lead in the paper's Table 4 (either empty where there are no values)."""
    mine = _leaders({s: (st[name]["mean"] if st.get(name) else None)
                     for s, st in ours.items()})
    theirs = _leaders({s: r[PAPER_INDEX[name]]
                       for s, r in PAPER_TABLE4.get(env, {}).items()})
    return mine, theirs


def paper_comparison(env: str, ours: dict, steps: int) -> list:
    """Sentences setting our last policies beside the paper's Table 4 (its final models):
    whose lead agrees, and each row whose SAT or DC is far from the paper's: where ours is
    ahead, with the known cause where docs/paper.md gives one (the paper's bugs held its own
    rows back); where ours is behind, the budget."""
    paper = PAPER_TABLE4.get(env, {})
    if not paper:
        return []
    agree, differ = [], []
    for name in SHOWN:
        mine, theirs = leaders_beside_paper(env, ours, name)
        if not theirs or not mine:
            continue
        if set(mine) & set(theirs):
            agree.append(f"{name} ({_names(mine)})")
        else:
            differ.append(f"{name} (ours {_names(mine)}, the paper's {_names(theirs)})")
    lines = []
    if agree or differ:
        lines.append("Beside the paper's final models, our last policies' leaders "
                     + (f"agree on {', '.join(agree)}" if agree else "agree on none")
                     + (f"; they differ on {', '.join(differ)}" if differ else "") + ".")
    has_safety = any(stat.get("SAT") is not None for stat in ours.values())
    theirs = config_from("paper", env).total_steps
    budget = f"{steps:,} env steps of our CrossQ against {theirs // 10**6}M of the paper's SAC"
    for sem, stat in ours.items():
        row = paper.get(sem)
        if row is None:
            continue
        ahead, behind = [], []       # (metric, "SAT 99 vs 0")
        sat, their_sat = stat.get("SAT"), row[PAPER_INDEX["SAT"]]
        if sat is not None and their_sat is not None and \
                abs(100 * sat["mean"] - their_sat) >= SAT_GAP:
            (ahead if 100 * sat["mean"] > their_sat else behind).append(
                ("SAT", f"SAT {100 * sat['mean']:.0f} vs {their_sat}"))
        dc, their_dc = stat.get("DC"), row[PAPER_INDEX["DC"]]
        if dc is not None and their_dc is not None:
            low, high = sorted((dc["mean"], their_dc))
            if high - low >= DC_GAP and (low <= 0 or high >= 2 * low):
                (ahead if dc["mean"] > their_dc else behind).append(
                    ("DC", f"DC {dc['mean']:.3g} vs {their_dc:g} m"))
        if not (ahead or behind):
            continue
        causes = KNOWN_CAUSES.get(sem, {}) if has_safety or sem not in NEEDS_SAFETY else {}
        parts, by_cause = [], {}
        for metric, gap in ahead:      # gaps sharing a cause share its sentence
            cause = causes.get(metric, f"no cause known; ours is ahead with fewer steps "
                                       f"({budget})")
            by_cause.setdefault(cause, []).append(gap)
        parts += [f"ahead on {', '.join(gaps)}: {cause}" for cause, gaps in by_cause.items()]
        if behind:
            parts.append(f"behind on {', '.join(g for _, g in behind)}: no cause known beyond "
                         f"the budget ({budget})")
        split = _seeds_split(sat, their_sat)
        lines.append(f"- {PRETTY.get(sem, sem)}: ours against the paper's, "
                     f"{split + '; ' if split else ''}{'; '.join(parts)}.")
    return lines


def _seeds_split(sat, their_sat) -> str:
    """Where seeds disagree about SAT across the paper's figure (some within SAT_GAP of it,
    some not), say so: the pooled gap is then some seeds' failure, not the semantics'."""
    if sat is None or their_sat is None or len(sat["seed_means"]) < 2:
        return ""
    near = [abs(100 * m - their_sat) < SAT_GAP for m in sat["seed_means"]]
    if all(near) or not any(near):
        return ""
    per_seed = ", ".join(f"{m:.0%}" for m in sat["seed_means"])
    return (f"the seeds disagree (SAT {per_seed} per seed): {sum(near)} of {len(near)} "
            "match the paper's, the gap is the others'")


def overview_row(env: str, last: dict) -> str:
    """One env's line of the overview: per metric, the semantics whose last policies lead,
    ours against the paper's, and SSS's SAT and DC beside the paper's."""
    cells = [env]
    for name in SHOWN:
        mine, theirs = leaders_beside_paper(env, last, name)
        cells.append(f"{_names(mine) or '–'} / {_names(theirs) or '–'}")
    sss = last.get("sss", {})
    cells += [_cell(sss.get("SAT"), "SAT") + " / " + _paper(env, "sss", "SAT"),
              _cell(sss.get("DC"), "DC") + " / " + _paper(env, "sss", "DC")]
    return "| " + " | ".join(cells) + " |"


def paper_order(groups: dict) -> list:
    """The envs of ``groups`` in the paper's Table 4 order, any others after them."""
    known = list(PAPER_TABLE4)
    return sorted(groups, key=lambda env: known.index(env) if env in known else len(known))


def env_section(configs: list, out_dir: str) -> tuple:
    """One env's section from its ``[(run dir, its config), ...]`` (:func:`group_by_env`),
    and its overview line (:func:`overview_row`)."""
    from agents.plot import plot_runs

    runs = [run for run, _ in configs]
    config = configs[0][1]
    env = config.env
    last = {s: summarise(v) for s, v in read_runs(runs, "last").items()}
    has_best = [os.path.isfile(evaluation_file(run, "best")) for run in runs]
    if any(has_best) and not all(has_best):
        missing = runs[has_best.index(False)]
        raise RunDirError(f"{missing}: no eval-best/evaluation.csv, which the other {env} "
                          "runs have")
    best = ({s: summarise(v) for s, v in read_runs(runs, "best").items()}
            if all(has_best) else None)
    curves = plot_runs(runs, os.path.join(out_dir, f"{env}-curves.png"), [env] * len(runs),
                       f"{env}: evaluations during training, one colour per semantics")
    seeds = sorted({c.seed + k for _, c in configs for k in range(c.seeds)})
    where = ", ".join(f"`{os.path.relpath(run, ROOT)}`" for run in runs)
    lines = [f"## {env}", "",
             f"{where}: {', '.join(config.semantics)}; seed(s) "
             f"{', '.join(map(str, seeds))}; {config.total_steps:,} env steps per "
             f"run, {describe_training(config)}.", ""]
    header = ["semantics"]
    if best is not None:
        header += [f"best {m}" for m in SHOWN]
    header += [f"last {m}" for m in SHOWN] + [f"paper {m}" for m in SHOWN]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for sem in config.semantics:
        cells = [PRETTY.get(sem, sem)]
        if best is not None:
            cells += [_cell(best.get(sem, {}).get(m), m) for m in SHOWN]
        cells += [_cell(last.get(sem, {}).get(m), m) for m in SHOWN]
        cells += [_paper(env, sem, m) for m in SHOWN]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", (leader_sentence(env, best, "Best") + " ") if best else "",
              leader_sentence(env, last, "Last"), ""]
    comparison = paper_comparison(env, last, config.total_steps)
    if comparison:
        lines += comparison + [""]
    lines += [f"![{env} curves]({os.path.relpath(curves, out_dir)})", ""]
    return "\n".join(lines), overview_row(env, last)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="run directories of jaxstl compare, or "
                                                 "directories of them (a jaxstl sweep's)")
    parser.add_argument("--out", default=os.path.join(ROOT, "results", "table4", "README.md"))
    args = parser.parse_args(argv)
    out_dir = os.path.dirname(os.path.abspath(args.out))
    os.makedirs(out_dir, exist_ok=True)
    try:
        groups = group_by_env(expand_sweeps(args.runs))
        sections, overview = zip(*(env_section(groups[env], out_dir)
                                   for env in paper_order(groups)))
    except RunDirError as err:
        raise SystemExit(f"table4: {err}") from None
    head = ["# Table 4, ours beside the paper's", "",
            "<!-- generated by benchmarks/table4.py; do not edit by hand -->", "",
            "Each env's run trains every semantics in one `jaxstl compare` program (the same "
            "preset and env steps for each), then evaluates the best and the last policy of "
            "every run on 100 stochastic episodes with gym's unhealthy termination off, "
            "scored on the spec as written under classical semantics (MoS, SAT), as the "
            "paper did. SAT counts the episodes whose safety part holds at every step; DC "
            "is the distance covered (m). Paper: SB3's SAC at 1M steps (Humanoid 2M), one "
            "seed, its code's AGM and SoftMax (docs/paper.md). With several seeds a cell "
            "gives the range of the per-seed means.", "",
            "## Overview: who leads", "",
            "Per metric, the semantics whose last policies lead, ours / the paper's; then "
            "SSS's last policies beside the paper's SSS. Each env's section below has the "
            "whole table, the best policies, and whether a lead is beyond the seed spread.",
            "",
            "| env | SAT leader | MoS leader | DC leader | SSS SAT | SSS DC (m) |",
            "|---|---|---|---|---|---|", *overview, ""]
    write_text(args.out, "\n".join(head + list(sections)))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
