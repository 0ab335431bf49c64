"""The paper's Table 4, ours beside the paper's: ``results/table4/README.md`` from the run
directories of ``jaxstl compare`` (one per env and seed, every semantics in each).

    python benchmarks/table4.py --out results/table4/README.md results/table4
    python benchmarks/table4.py results/table4/hopper results/table4/hopper-seed1 ...

A directory that is not a run itself (``results/table4``, a ``jaxstl sweep`` directory)
stands for every finished run in it. One env's seeds may come from several runs (``jaxstl
compare --env hopper --seed 1 --run-dir results/table4/hopper-seed1``, or a sweep's
``hopper-seed1``); they are pooled, and must be the same experiment.

For each run directory it reads the evaluations of the last policies
(``eval-last/evaluation.csv``; in runs evaluated before that layout, ``evaluation.csv``) and
of the best ones (``eval-best/evaluation.csv``), the config and ``metrics.csv``, and
writes, per env:

- a table: per semantics, SAT, MoS and DC of the best and of the last policies (the mean
  over seeds with its 95% two-stage bootstrap interval, benchmarks/intervals.py, and each
  seed's mean), the training episode length late in training, and the paper's figures.
  The seeds the preset was tuned on (TUNING_SEEDS) are kept apart where held-out seeds
  exist;
- one sentence per metric saying which semantics leads: only where its interval lies
  above every other's, otherwise a tie within the interval;
- the probability that a seed of SSS beats a seed of each other semantics, with its
  interval (two seeds or more);
- the paper's figures that lie outside our intervals, with no cause put to them ("not
  measured"), and the other evaluations found in the run directories (the same policies
  under another setting), by file;
- the learning curves (``<env>-curves.png``);

and, across the envs, each semantics' SAT of the last policies averaged over envs, with
its interval from a bootstrap stratified by env (rliable's, with envs as its tasks), in a
table and a figure (``aggregate-sat.png``).

Nothing is typed in by hand: rerun it after any run changes.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import os
import sys
from typing import Optional

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

from agents.compare import PAPER_CODE_PREFIX, PAPER_TABLE4, paper_row  # noqa: E402
from agents.config import config_from, describe_training  # noqa: E402
from agents.metrics import TABLE4_METRICS  # noqa: E402
from agents.rundir import RunDirError, evaluation_file, load_config  # noqa: E402
from benchmarks.intervals import (LEVEL, REPS, bootstrap_interval,  # noqa: E402
                                  improvement_interval, resampled_seed_means, separated)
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
    """Per metric: the mean over seeds of each seed's mean over its (finite) episodes, with
    its 95% two-stage bootstrap interval (benchmarks/intervals.py), the pooled count of
    satisfied episodes, the per-seed means and the per-seed episode values."""
    out = {}
    for name in SHOWN:
        values = []
        for metrics in per_seed.values():
            keep = metrics["nonfinite"] == 0
            kept = metrics[name][keep]
            if name == "SAT" and np.all(np.isnan(kept)):
                continue
            if kept.size:
                values.append(kept)
        if not values:
            out[name] = None
            continue
        interval = bootstrap_interval(values)
        out[name] = {"mean": interval[0], "interval": interval,
                     "count": int(sum(v.sum() for v in values)) if name == "SAT" else None,
                     "episodes": int(sum(v.size for v in values)),
                     "seed_means": [float(v.mean()) for v in values], "values": values}
    return out


def _number(value: float, name: str) -> str:
    return f"{value:.0%}" if name == "SAT" else f"{value:.3g}"


def _cell(stat, name: str) -> str:
    """SAT as satisfied/episodes, MoS and DC as the mean; then the 95% interval, and with
    several seeds each seed's mean."""
    if stat is None:
        return "–"
    _, low, high = stat["interval"]
    text = (f"{stat['count']}/{stat['episodes']}" if name == "SAT"
            else f"{stat['mean']:.3g}") + f" [{_number(low, name)}, {_number(high, name)}]"
    if len(stat["seed_means"]) > 1:
        text += " (seeds " + ", ".join(_number(m, name) for m in stat["seed_means"]) + ")"
    return text


def _paper(env: str, semantics: str, name: str) -> str:
    ref = paper_row(env, semantics)
    if ref is None or ref[PAPER_INDEX[name]] is None:
        return "–"
    value = ref[PAPER_INDEX[name]]
    return f"{value}/100" if name == "SAT" else f"{value:g}"


def leader_sentence(env: str, stats: dict, which: str) -> str:
    """Per metric, the semantics with the top mean and whether it leads: only when its
    interval lies above every other's; otherwise the semantics whose intervals reach the
    top one's are a tie within the interval."""
    parts = []
    for name in SHOWN:
        ranked = sorted(((s[name]["mean"], sem, s[name]) for sem, s in stats.items()
                         if s[name] is not None), key=lambda r: r[0], reverse=True)
        if not ranked:
            continue
        _, top, top_stat = ranked[0]
        if len(ranked) == 1:
            parts.append(f"{name}: {PRETTY.get(top, top)} (alone)")
            continue
        tied = [PRETTY.get(sem, sem) for _, sem, stat in ranked[1:]
                if not separated(top_stat["interval"], stat["interval"])]
        if tied:
            parts.append(f"{name}: tie within the interval of {PRETTY.get(top, top)} "
                         f"(highest mean), {', '.join(tied)}")
        else:
            parts.append(f"{name}: {PRETTY.get(top, top)} leads (its interval lies above "
                         "every other's)")
    one_seed = all(len(st[name]["seed_means"]) == 1 for st in stats.values()
                   for name in SHOWN if st[name] is not None)
    return (f"{which} policies: " + "; ".join(parts) + "."
            + (" One seed: the intervals are over its episodes only, not over seeds."
               if one_seed else ""))


def improvement_subject(stats: dict):
    """Whose probability of improvement a table reports: SSS, the paper's semantics; in a
    run without it that sets a semantics beside the paper's code's version of it (``agm``
    beside ``paper-agm``), the published one, as the measure of what the code's bug cost;
    else None."""
    if "sss" in stats:
        return "sss"
    for sem in stats:
        published = sem.removeprefix(PAPER_CODE_PREFIX)
        if published != sem and published in stats:
            return published
    return None


def improvement_lines(stats: dict, ours: str = "sss") -> list:
    """The probability that a seed of ``ours`` scores above a seed of each other semantics
    (benchmarks/intervals.py), per metric, with its interval: a table, or one line saying
    why there is none (fewer than two seeds)."""
    mine = stats.get(ours)
    others = [sem for sem in stats if sem != ours]
    if mine is None or not others:
        return []
    seeds = min(len(st[name]["seed_means"]) for st in stats.values() for name in SHOWN
                if st[name] is not None)
    if seeds < 2:
        return [f"Probability of improvement of {PRETTY.get(ours, ours)}: not computed "
                "(fewer than 2 seeds per semantics)."]
    lines = [f"Probability that a seed of {PRETTY.get(ours, ours)} scores above a seed of "
             "each other semantics (last policies; 95% interval):", "",
             "| metric | " + " | ".join(PRETTY.get(s, s) for s in others) + " |",
             "|---|" + "---|" * len(others)]
    for name in SHOWN:
        if mine[name] is None:
            continue
        cells = []
        for sem in others:
            theirs = stats[sem][name]
            if theirs is None:
                cells.append("–")
                continue
            p, low, high = improvement_interval(mine[name]["values"], theirs["values"])
            cells.append(f"{p:.2f} [{low:.2f}, {high:.2f}]")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines + [""]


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
    whose lead agrees, and per semantics each paper figure that lies outside our interval.
    No cause is put to a difference here: what would explain one is measured, or it is
    "not measured" (the other evaluations in the run directories are listed apart)."""
    if not PAPER_TABLE4.get(env):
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
    theirs_steps = config_from("paper", env).total_steps
    if agree or differ:
        lines.append("Beside the paper's final models, our last policies' leaders "
                     + (f"agree on {', '.join(agree)}" if agree else "agree on none")
                     + (f"; they differ on {', '.join(differ)}" if differ else "")
                     + f" (ours: {steps:,} env steps of CrossQ; the paper's: "
                     f"{theirs_steps / 1e6:g}M of SAC).")
    for sem, stat in ours.items():
        row = paper_row(env, sem)
        if row is None:
            continue
        outside = []
        for name in SHOWN:
            value, mine = row[PAPER_INDEX[name]], stat.get(name)
            if value is None or mine is None:
                continue
            _, low, high = mine["interval"]
            scaled = value / 100 if name == "SAT" else value
            if not low <= scaled <= high:
                side = "above" if scaled > high else "below"
                shown = f"{value}/100" if name == "SAT" else f"{value:g}"
                outside.append(f"{name} {shown} lies {side} ours "
                               f"[{_number(low, name)}, {_number(high, name)}]")
        if outside:
            lines.append(f"- {PRETTY.get(sem, sem)}: the paper's {'; its '.join(outside)}. "
                         "Cause: not measured.")
    return lines


def other_evaluations(runs) -> list:
    """The evaluations in the run directories besides ``eval-last`` and ``eval-best`` (the
    same policies under another setting, e.g. ``eval-last-solver4x20``): one line each with
    SAT per semantics, the file named."""
    lines = []
    for run in runs:
        for name in sorted(os.listdir(run)):
            path = os.path.join(run, name, "evaluation.csv")
            if not name.startswith("eval-") or name in ("eval-last", "eval-best") \
                    or not os.path.isfile(path):
                continue
            stats = {sem: summarise(seeds) for sem, seeds in read_episodes(path).items()}
            sat = ", ".join(f"{PRETTY.get(sem, sem)} {st['SAT']['count']}/"
                            f"{st['SAT']['episodes']}" for sem, st in stats.items()
                            if st.get("SAT"))
            where = os.path.relpath(os.path.join(run, name), ROOT)
            lines.append(f"- `{where}`: SAT {sat or '–'}")
    return (["Other evaluations of these policies (each directory names its setting):",
             *lines, ""] if lines else [])


def training_episode_lengths(runs, semantics, seeds) -> dict:
    """Per semantics, the mean training episode length (steps) over the last fifth of
    training, from the runs' metrics.csv (the given seeds): a semantics whose episodes end
    early (its policy falls, or dies on purpose) shows here."""
    per: dict = {}
    for run in runs:
        path = os.path.join(run, "metrics.csv")
        if not os.path.isfile(path):
            continue
        with open(path, newline="") as fh:
            rows = [r for r in csv.DictReader(fh) if r.get("episode_length") not in ("", None)]
        if not rows:
            continue
        last = max(int(r["env_steps"]) for r in rows)
        for r in rows:
            if int(r["env_steps"]) > 0.8 * last and int(r["seed"]) in seeds:
                per.setdefault(r["semantics"], []).append(float(r["episode_length"]))
    return {sem: float(np.mean(per[sem])) for sem in semantics if per.get(sem)}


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


# The seeds each env's preset settings were chosen on, and what was chosen (agents/config.py,
# the crossq preset's comments; the runs are in results/satisfy/). Their Table 4 runs are
# shown apart; the statistics come from the other (held-out) seeds where there are any.
TUNING_SEEDS = {
    "hopper": ((0, 1, 2), "UTD 0.5, 3-step returns and the as-coded spec form, from SSS runs "
                          "of seeds 0-2 (results/satisfy/hopper*)"),
    "walker2d": ((0,), "gym's termination on in training, from the SSS run of seed 0 "
                       "(results/satisfy/walker2d)"),
    "swimmer": ((0, 1), "gamma 0.999 and the safety check from 140k steps on, from SSS runs "
                        "of seeds 0-1 (results/satisfy/swimmer*)"),
    "ant": ((0, 1), "MJX's 4-iteration, 20-line-search solver, from SSS runs of seeds 0-1 "
                    "(results/satisfy/ant*)"),
    "halfcheetah": ((0,), "the preset's budget, checked on the SSS run of seed 0 "
                          "(results/satisfy/halfcheetah)"),
    "humanoid": ((0,), "the preset's budget, checked on the SSS run of seed 0 "
                       "(results/satisfy/humanoid)"),
}
DEFAULT_TUNING_SEEDS = (0,)
"""An env the preset was not tuned on (a user's) counts seed 0 as its tuning seed."""


MEASURED = {
    "hopper": (
        ("The paper's code's own AGM (`paper-agm`, its `eventually` bug) trained beside AGM "
         "with gym's termination on, as the paper trained, on held-out seeds 3-5 (200k env "
         "steps): last SAT 17, 99 and 100 of 100, AGM 100 on each; the bug alone does not "
         "give the paper's AGM row of 0/100, which lies below paper-agm's interval "
         "(72% [18%, 100%])",
         "results/paper-variants/table4.md"),
        ("The paper's code's own SoftMax (`paper-softmax`, its `always` a soft max), the same "
         "way: 0 of 300 episodes on seeds 3-5, best and last, with training episodes of "
         "about 200-380 steps, where the paper's SoftMax row is 100/100; SoftMax beside it "
         "100, 0 and 99. Trained as here the bug gives the opposite of the paper's row; "
         "what else made the paper's SoftMax satisfy is not measured",
         "results/paper-variants/softmax/table4.md"),
        ("Under this preset (gym's termination off), on the same held-out seeds 3-5: "
         "`paper-agm` satisfied in 300 of 300 episodes beside AGM's 300, going 11.9 m "
         "[8.49, 14.2] against 18.0 [16.9, 18.8], so the bug costs distance and no "
         "satisfaction there",
         "results/paper-variants/termination-off/table4.md"),
        ("Under this preset on seeds 3-5, the published SoftMax satisfied in 0 of 300 "
         "episodes, best and last, going 1.7 m [1.41, 2.14], where it satisfied on all of "
         "the tuning seeds 0-2 above; `paper-softmax` beside it: last 0 of 300, best 198 "
         "(100, 98 and 0). Why SoftMax stands still on these seeds is not measured",
         "results/paper-variants/termination-off/softmax/table4.md"),
    ),
    "ant": (
        ("The Ant run of seed 0 (`results/ant-brax-model`) trained on Brax's model, not "
         "gymnasium's Ant-v5 (the preset's `gym-start` came after it). Brax's model starts "
         "the torso at 0.55 m with the ankles bent (Ant-v5: 0.75 m, every joint at 0), and "
         "only its four feet touch the floor. Standing still breaks the safety part within "
         "50 steps in 128-135 of 1000 resets (the torso sinks through the floor), against 0 "
         "of 1000 in Ant-v5 and in gymnasium's model under MJX (`gym:ant`)",
         "benchmarks/results/reset_states.json"),
        ("Trained on Brax's Ant file with Ant-v5's start pose and floor contacts (`--ant-model "
         "gym-start`), the SSS seed-0 run of the preset (30 minutes, 195k env steps) "
         "satisfied the paper's spec in 100 (best) and 98 (last) of 100 episodes, with no "
         "violation in the first 50 steps, where the same command on Brax's model had 16 of "
         "its 17 (results/satisfy/README.md, Ant). So the start explains most of our Ant's "
         "SAT below the paper's for SSS; the other semantics have not been trained on it",
         "results/satisfy/ant-gym-start/violations-last.json"),
    ),
}
"""Per env, what has been measured that bears on its rows' differences from the paper:
``(sentence, the committed file that measures it)``. A sentence that is not here is "not
measured"; each file must exist (checked when the report is written)."""


def measured_lines(env: str, out_dir: Optional[str] = None) -> list:
    """The env's :data:`MEASURED` sentences, each naming its file; SystemExit for a file
    that is not there (a sentence may not outlive its measurement). A report written into
    ``out_dir`` leaves out the sentences that cite a file in that directory: those are its
    own figures (``results/paper-variants/table4.md`` is what its sentence cites)."""
    lines = []
    for sentence, path in MEASURED.get(env, ()):
        if not os.path.isfile(os.path.join(ROOT, path)):
            raise SystemExit(f"table4.MEASURED[{env!r}] cites {path}, which does not exist")
        if out_dir is not None and os.path.samefile(
                os.path.dirname(os.path.join(ROOT, path)), out_dir):
            continue
        lines.append(f"- Measured: {sentence} (`{path}`).")
    return lines + [""] if lines else []


def tuning_seeds(env: str) -> tuple:
    return TUNING_SEEDS.get(env, (DEFAULT_TUNING_SEEDS, ""))[0]


def _seed_list(seeds) -> str:
    return ", ".join(map(str, seeds))


def _held_out(per_sem: dict, env: str) -> tuple[dict, dict]:
    """``(held-out seeds, the tuning seeds)`` of ``{semantics: {seed: metrics}}``; where no
    held-out seed exists, the first is the tuning seeds' (and the second empty)."""
    tuned = tuning_seeds(env)
    held = {sem: {k: v for k, v in seeds.items() if k not in tuned}
            for sem, seeds in per_sem.items()}
    if not any(held.values()):
        return per_sem, {}
    tuning = {sem: {k: v for k, v in seeds.items() if k in tuned}
              for sem, seeds in per_sem.items()}
    return ({s: v for s, v in held.items() if v}, {s: v for s, v in tuning.items() if v})


def _table(env: str, semantics, best, last: dict, lengths: dict) -> list:
    """Per semantics: SAT, MoS and DC of the best and the last policies, the training
    episode length (where given), and the paper's figures."""
    header = ["semantics"]
    if best is not None:
        header += [f"best {m}" for m in SHOWN]
    header += [f"last {m}" for m in SHOWN]
    header += ["training episode length"] if lengths else []
    header += [f"paper {m}" for m in SHOWN]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for sem in semantics:
        cells = [PRETTY.get(sem, sem)]
        if best is not None:
            cells += [_cell(best.get(sem, {}).get(m), m) for m in SHOWN]
        cells += [_cell(last.get(sem, {}).get(m), m) for m in SHOWN]
        if lengths:
            cells.append(f"{lengths[sem]:.0f}" if sem in lengths else "–")
        cells += [_paper(env, sem, m) for m in SHOWN]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def env_section(configs: list, out_dir: str) -> tuple:
    """One env's section from its ``[(run dir, its config), ...]`` (:func:`group_by_env`),
    and its overview line (:func:`overview_row`)."""
    from agents.plot import plot_runs

    runs = [run for run, _ in configs]
    config = configs[0][1]
    env = config.env
    held, tuning = _held_out(read_runs(runs, "last"), env)
    last = {s: summarise(v) for s, v in held.items()}
    has_best = [os.path.isfile(evaluation_file(run, "best")) for run in runs]
    if any(has_best) and not all(has_best):
        missing = runs[has_best.index(False)]
        raise RunDirError(f"{missing}: no eval-best/evaluation.csv, which the other {env} "
                          "runs have")
    best_held, best_tuning = (_held_out(read_runs(runs, "best"), env) if all(has_best)
                              else ({}, {}))
    best = {s: summarise(v) for s, v in best_held.items()} if all(has_best) else None
    curves = plot_runs(runs, os.path.join(out_dir, f"{env}-curves.png"), [env] * len(runs),
                       f"{env}: evaluations during training, one colour per semantics")
    seeds = sorted({c.seed + k for _, c in configs for k in range(c.seeds)})
    where = ", ".join(f"`{os.path.relpath(run, ROOT)}`" for run in runs)
    tuned = tuning_seeds(env)
    tuned_here = [k for k in seeds if k in tuned]
    if tuning:
        which = (f"The statistics are of the held-out seeds "
                 f"{_seed_list(k for k in seeds if k not in tuned)}; seed(s) "
                 f"{_seed_list(tuned_here)}, on which the preset was tuned, are shown "
                 "apart below.")
    elif tuned_here:
        which = (f"Only seed(s) {_seed_list(tuned_here)} so far, on which the preset was "
                 "tuned: no held-out seed yet.")
    else:
        which = (f"Seed(s) {_seed_list(seeds)}: held out (no preset setting was chosen on "
                 "them).")
    lines = [f"## {env}", "",
             f"{where}: {', '.join(config.semantics)}; seed(s) "
             f"{', '.join(map(str, seeds))}; {config.total_steps:,} env steps per "
             f"run, {describe_training(config)}. {which}", ""]
    lengths = training_episode_lengths(
        runs, config.semantics, {k for per in held.values() for k in per})
    lines += _table(env, config.semantics, best, last, lengths)
    lines += ["", (leader_sentence(env, best, "Best") + " ") if best else "",
              leader_sentence(env, last, "Last"), ""]
    subject = improvement_subject(last)
    lines += improvement_lines(last, subject) if subject else []
    comparison = paper_comparison(env, last, config.total_steps)
    if comparison:
        lines += comparison + [""]
    lines += measured_lines(env, out_dir)
    if tuning:
        lines += [f"Seed(s) {_seed_list(tuned_here)}, on which the preset was tuned, apart:",
                  ""]
        tuned_best = ({s: summarise(v) for s, v in best_tuning.items()}
                      if best is not None else None)
        lines += _table(env, config.semantics, tuned_best,
                        {s: summarise(v) for s, v in tuning.items()}, {}) + [""]
    lines += other_evaluations(runs)
    lines += [f"![{env} curves]({os.path.relpath(curves, out_dir)})", ""]
    return "\n".join(lines), overview_row(env, last), last


def envs_with_sat(per_env: dict) -> list:
    """The envs of ``{env: {semantics: summarise(...)}}`` whose spec has a safety part
    (SAT; HalfCheetah's has none), in their order."""
    return [env for env in per_env
            if any(stat.get("SAT") is not None for stat in per_env[env].values())]


def aggregate_sat(per_env: dict, reps: int = REPS, seed: int = 0,
                  level: float = LEVEL) -> dict:
    """``{semantics: (mean, low, high)}`` for each semantics that every env of ``per_env``
    (``{env: {semantics: summarise(...)}}``, the last policies) with a SAT
    (:func:`envs_with_sat`) has: the mean over those envs of
    each env's SAT (its mean over seeds), with the percentile interval of a bootstrap
    stratified by env. Each resample draws, in every env independently, its seeds and then
    their episodes (benchmarks/intervals.py) and averages the envs' resampled means: the
    stratified bootstrap of rliable with envs as its tasks, each with its episodes drawn
    too."""
    envs = envs_with_sat(per_env)
    common = set.intersection(*(set(per_env[env]) for env in envs)) if envs else set()
    out = {}
    for sem in sorted(common):
        stats = [per_env[env][sem]["SAT"] for env in envs]
        if any(stat is None for stat in stats):
            continue
        draws = np.mean([resampled_seed_means(stat["values"], reps, seed + i).mean(axis=1)
                         for i, stat in enumerate(stats)], axis=0)
        tail = 100 * (1 - level) / 2
        low, high = np.percentile(draws, [tail, 100 - tail])
        out[sem] = (float(np.mean([stat["mean"] for stat in stats])), float(low), float(high))
    return out


def aggregate_lines(aggregate: dict, envs, figure: str, one_seed=()) -> list:
    """The across-envs section: a table of :func:`aggregate_sat`, the leader sentence (and
    which of ``envs`` have ``one_seed`` only), the figure."""
    if not aggregate:
        return []
    order = sorted(aggregate, key=lambda sem: -aggregate[sem][0])
    top = order[0]
    ties = [sem for sem in order[1:] if not separated(aggregate[top], aggregate[sem])]
    said = (f"{PRETTY.get(top, top)} leads (its interval lies above every other's)"
            if not ties else
            f"tie within the interval of {PRETTY.get(top, top)} (highest mean), "
            + ", ".join(PRETTY.get(sem, sem) for sem in ties))
    lines = ["## Across envs: SAT per semantics", "",
             f"The last policies' SAT averaged over the {len(envs)} envs "
             f"({', '.join(envs)}; per env, the seeds of its table's statistics), with its "
             f"{LEVEL:.0%} interval from a bootstrap stratified by env (each env's seeds, then "
             "their episodes, drawn independently in every env; `benchmarks/table4.py`, "
             "`aggregate_sat`).", "",
             "| semantics | mean SAT over envs | interval |", "|---|---|---|"]
    lines += [f"| {PRETTY.get(sem, sem)} | {aggregate[sem][0]:.0%} | "
              f"[{aggregate[sem][1]:.0%}, {aggregate[sem][2]:.0%}] |" for sem in order]
    caveat = (f" {', '.join(one_seed)}: one seed each, so their part of the interval is over "
              "episodes only and says nothing about another seed." if one_seed else "")
    lines += ["", f"Across envs: {said}.{caveat}", "", f"![SAT across envs]({figure})", ""]
    return lines


def aggregate_figure(aggregate: dict, path: str) -> str:
    """rliable's interval-estimate plot of :func:`aggregate_sat`: per semantics, its mean
    and interval; written atomically to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxstl.atomic import atomic_write

    order = [sem for sem in PRETTY if sem in aggregate] + sorted(set(aggregate) - set(PRETTY))
    fig, ax = plt.subplots(figsize=(4.5, 0.45 * len(order) + 1.0))
    for row, sem in enumerate(order):
        mean, low, high = aggregate[sem]
        ax.barh(row, 100 * (high - low), left=100 * low, height=0.6, alpha=0.6,
                color="tab:blue" if sem == "sss" else "tab:grey")
        ax.plot([100 * mean] * 2, [row - 0.3, row + 0.3], color="black", lw=1.5)
    ax.set_yticks(range(len(order)), [PRETTY.get(sem, sem) for sem in order])
    ax.invert_yaxis()                            # the paper's order, top to bottom
    ax.set_xlim(0, 100)
    ax.set_xlabel(f"SAT of the last policies (%):\nmean over envs, {LEVEL:.0%} interval",
                  fontsize=9)
    fig.tight_layout()
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=100)
    plt.close(fig)
    return path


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
        envs = paper_order(groups)
        sections, overview, lasts = zip(*(env_section(groups[env], out_dir) for env in envs))
    except RunDirError as err:
        raise SystemExit(f"table4: {err}") from None
    head = ["# Table 4, ours beside the paper's", "",
            "<!-- generated by benchmarks/table4.py; do not edit by hand -->", "",
            "Each env's run trains every semantics in one `jaxstl compare` program (the same "
            "preset and env steps for each), then evaluates the best and the last policy of "
            "every run on 100 stochastic episodes with gym's unhealthy termination off, "
            "scored on the spec as written under classical semantics (MoS, SAT). The "
            "paper also scored under classical semantics, but its code read every two-part "
            "spec as `eventually(live and always(safe))` (docs/paper.md). SAT counts the "
            "episodes whose safety part holds at every step; DC is the distance covered "
            "(m). Paper: SB3's SAC at 1M steps (Humanoid 2M), one seed, its code's AGM and "
            "SoftMax (docs/paper.md), whose rows are therefore set beside `paper-agm` and "
            "`paper-softmax` (the semantics that compute as that code did) as well.", "",
            "A cell is the mean over seeds of each seed's mean over its episodes, with its "
            "95% interval from a two-stage bootstrap (seeds, then each seed's episodes; "
            "benchmarks/intervals.py), and each seed's mean where there are several. "
            "The seeds each env's preset settings were chosen on are listed below; where "
            "an env has other seeds, the statistics are theirs and the tuning seeds are "
            "shown apart. A semantics "
            "leads only where its interval lies above every other's; otherwise the "
            "semantics are a tie within the interval. No difference from the paper is put "
            "down to a cause that is not measured.", "",
            "Settings chosen on some runs (agents/config.py, the crossq preset), by env:", "",
            *[f"- {env}: seed(s) {_seed_list(seeds)}: {what}"
              for env, (seeds, what) in TUNING_SEEDS.items()], "",
            "## Overview: who leads", "",
            "Per metric, the semantics whose last policies have the highest mean, ours / "
            "the paper's (whether the lead is beyond the interval is in each env's "
            "section); then SSS's last policies beside the paper's SSS. Each env's section "
            "below has the whole table, the best policies, the probability of improvement "
            "and the other evaluations.",
            "",
            "| env | SAT leader | MoS leader | DC leader | SSS SAT | SSS DC (m) |",
            "|---|---|---|---|---|---|", *overview, ""]
    aggregate = aggregate_sat(dict(zip(envs, lasts)))
    if aggregate:
        figure = aggregate_figure(aggregate, os.path.join(out_dir, "aggregate-sat.png"))
        with_sat = envs_with_sat(dict(zip(envs, lasts)))
        one_seed = [env for env, last in zip(envs, lasts) if env in with_sat and all(
            len(stat["SAT"]["seed_means"]) == 1 for stat in last.values() if stat["SAT"])]
        head += aggregate_lines(aggregate, with_sat, os.path.relpath(figure, out_dir),
                                one_seed)
    write_text(args.out, "\n".join(head + list(sections)))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
