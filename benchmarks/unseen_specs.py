"""Specs no one tuned to: the default learner and sbx's CrossQ, side by side, on the suite of
held-out user specs in ``benchmarks/specs/unseen.toml``.

    python benchmarks/unseen_specs.py [--only NAME ...] [--minutes 30] [--episodes 100]
                                      [--out results/unseen-specs] [--cores 0,1] [--table]

For each spec of the suite (or those named by ``--only``), at the same time, one core each:

- **ours**: ``jaxstl train --env ENV --spec SPEC [--safety S] --time-budget-min MINUTES``
  (the default preset, as a user would run it; the run ends within the budget by its own
  clock), then ``jaxstl evaluate --policy best`` and ``--policy last`` on ``--episodes``
  stochastic episodes (gym's termination off);
- **peer**: ``benchmarks/peer_sbx.py`` (sbx's CrossQ on gymnasium's ``ENV-v5`` with our
  ``STLReward``, the same spec and the semantics the default gives it), trained until the
  same wall-clock, its best and last policies scored the same way.

SAT counts the episodes whose safety part (the spec's top-level ``always`` part, or the
suite's ``safety``) holds at every step; DC is the final x position (Ant: the xy distance
from the origin). "To SAT >= 90%" is the wall-clock of the first evaluation during training
(10 episodes each, both learners) that satisfied at least 9 of 10.

A spec whose two result files exist is not run again (so an interrupted benchmark resumes
with the same command, at the first spec it had not finished); a spec that was cut off is
started again from scratch for both learners, since their wall-clocks must run side by side.
``--table`` only rewrites the table (``OUT/README.md`` and docs/benchmarks.md) from what is
there.

**Tuning candidates** (``--candidate NAME --flags="..." --why "..."``; the ``=`` lets the
flags start with ``--``): a setting tried for
the default preset runs ours alone, with ``--flags`` added to its ``jaxstl train`` command,
under ``OUT/candidates/NAME/SPEC/``, two specs at once, one core each (as ours ran beside the
peer: one core each, both busy), and scored as above. ``OUT/candidates/NAME/README.md``
then sets each spec's result beside the default's. The flags are checked as ``jaxstl
train`` would check them before anything runs, and kept in ``candidate.json``: a candidate
resumed with other flags is refused, so that all of its specs ran one setting.

Each spec's ``spec.json`` keeps the machine, the commit the run started from and the files
of ``agents/``, ``envs/`` and ``jaxstl/`` that differed from it (said on stderr at the start):
a run started on uncommitted code trained on that code, whatever its flags say.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import csv
import io
import json
import os
import pathlib
import queue
import shlex
import shutil
import subprocess
import sys
import time
import tomllib
from typing import Optional

import numpy as np

from _common import ROOT, write_readme_section
from jaxstl.atomic import write_json, write_text

SUITE = ROOT / "benchmarks" / "specs" / "unseen.toml"
MINUTES = 30.0
"""The benchmark's budget per run (``--minutes``), the issue's target: a default's run is one
of this many minutes."""
JAXSTL = [sys.executable, "-m", "agents"]


def load_suite(path=SUITE) -> list[dict]:
    """The suite's specs, each checked: a name, an env, a spec (and optional safety) that
    parses, reads only the env's signals and is finite from an episode's start, and its
    reasons; SystemExit naming the spec and what is wrong."""
    import jaxstl
    from envs import signal_names

    with open(path, "rb") as fh:
        entries = tomllib.load(fh).get("spec", [])
    names = set()
    for entry in entries:
        missing = {"name", "env", "spec", "varies", "why"} - set(entry)
        if missing:
            raise SystemExit(f"{path}: spec {entry.get('name', '?')!r} lacks {sorted(missing)}")
        if entry["name"] in names:
            raise SystemExit(f"{path}: two specs are named {entry['name']!r}")
        names.add(entry["name"])
        known = set(signal_names(entry["env"]))
        for field in ("spec", "safety"):
            if field in entry:
                try:
                    formula = jaxstl.parse(entry[field])
                except jaxstl.ParseError as err:
                    raise SystemExit(f"{path}: {entry['name']}'s {field}: {err}") from None
                unknown = set(formula.signals) - known
                if unknown:
                    raise SystemExit(f"{path}: {entry['name']}'s {field} reads {sorted(unknown)}, "
                                     f"which {entry['env']} does not have")
                if not jaxstl.Monitor(formula, "sss").finite_from_start:
                    raise SystemExit(f"{path}: {entry['name']}'s {field} is not finite from an "
                                     "episode's first step (a window not starting at 0): no "
                                     "reward for it")
    return entries


def _spec_flags(entry: dict) -> list[str]:
    flags = ["--spec", entry["spec"]]
    if "safety" in entry:
        flags += ["--safety", entry["safety"]]
    return flags


def _train_ours(entry: dict, minutes: float, run_dir: str, extra=()) -> list[str]:
    """Ours' train command for a spec: the default preset as a user runs it, plus a tuning
    candidate's ``extra`` flags."""
    return [*JAXSTL, "train", "--env", entry["env"], *_spec_flags(entry), "--time-budget-min",
            str(minutes), "--run-dir", run_dir, "--no-progress", *extra]


def _evaluate_ours(run_dir: str, which: str, episodes: int) -> list[str]:
    return [*JAXSTL, "evaluate", run_dir, "--policy", which, "--episodes", str(episodes)]


def seed_dir(out: str, seed: int) -> str:
    """Where the pairs of ``seed`` are: ``OUT`` for seed 0 (the main table's), else
    ``OUT/seed-N``."""
    return out if seed == 0 else os.path.join(out, f"seed-{seed}")


def pair_seeds(out: str) -> list[int]:
    """The seeds other than 0 with pairs under ``OUT/seed-N``, in order."""
    root = pathlib.Path(out)
    names = [p.name.removeprefix("seed-") for p in root.glob("seed-*") if p.is_dir()]
    return sorted(int(n) for n in names if n.isdigit())


def run_pair(entry: dict, minutes: float, episodes: int, where: str, cores,
             seed: int = 0) -> None:
    """Both learners on one spec at once, one core each, both on ``seed``; then ours
    evaluated."""
    ours, peer = os.path.join(where, "ours"), os.path.join(where, "peer")
    for path in (ours, peer):
        shutil.rmtree(path, ignore_errors=True)
    os.makedirs(where, exist_ok=True)
    # the peer is rewarded as ours is: the semantics (and any margin and break weight) the
    # default gives the spec; sbx's CrossQ keeps its own termination rules
    config = default_config(entry, minutes)
    reward = config["semantics"][0]
    margin = ["--spec-margin", str(config["spec_margin"])] if config["spec_margin"] else []
    weight = config.get("safety_break_weight", 1.0)
    margin += ["--safety-break-weight", str(weight)] if weight != 1 else []
    logs = {name: open(os.path.join(where, f"{name}.log"), "w") for name in ("ours", "peer")}
    try:
        procs = {
            "ours": subprocess.Popen(
                ["taskset", "-c", str(cores[0]),
                 *_train_ours(entry, minutes, ours, ["--seed", str(seed)] if seed else [])],
                stdout=logs["ours"], stderr=subprocess.STDOUT, cwd=ROOT),
            "peer": subprocess.Popen(
                ["taskset", "-c", str(cores[1]), sys.executable,
                 str(ROOT / "benchmarks" / "peer_sbx.py"), "--env", entry["env"],
                 *_spec_flags(entry), "--minutes", str(minutes), "--out", peer,
                 "--semantics", reward, *margin, "--episodes", str(episodes),
                 "--seed", str(seed)],
                stdout=logs["peer"], stderr=subprocess.STDOUT, cwd=ROOT)}
        for name, proc in procs.items():
            if proc.wait() != 0:
                raise SystemExit(f"{entry['name']}: {name} failed (exit {proc.returncode}); "
                                 f"see {logs[name].name}")
        # ours: its best and its last policy, one core each
        evals = [subprocess.Popen(["taskset", "-c", str(core),
                                   *_evaluate_ours(ours, which, episodes)],
                                  stdout=logs["ours"], stderr=subprocess.STDOUT, cwd=ROOT)
                 for which, core in zip(("best", "last"), cores)]
        for proc in evals:
            if proc.wait() != 0:
                raise SystemExit(f"{entry['name']}: jaxstl evaluate failed; see "
                                 f"{logs['ours'].name}")
    finally:
        for log in logs.values():
            log.close()


# ---- tuning candidates: ours alone, with a setting added ----------------------------------
_SET_BY_THE_BENCHMARK = {"--env", "--xml", "--spec", "--safety", "--time-budget-min",
                         "--run-dir", "--resume", "--resume-or-start"}


def check_flags(suite: list, flags: list[str]) -> None:
    """A candidate's ``jaxstl train`` flags, checked on every spec of ``suite`` as ``jaxstl
    train`` checks them before it compiles (the parser, then the config); SystemExit
    naming the flag or the spec otherwise. Flags the benchmark sets itself are refused."""
    from agents.cli import build_parser, config_from_args
    from agents.config import ConfigError

    taken = sorted({f.split("=")[0] for f in flags} & _SET_BY_THE_BENCHMARK)
    if taken:
        raise SystemExit(f"--flags: {', '.join(taken)} is set by the benchmark for each spec")
    parser = build_parser()
    for entry in suite:
        argv = _train_ours(entry, 30, os.devnull, flags)[len(JAXSTL):]
        try:
            args = parser.parse_args(argv)
        except SystemExit:
            raise SystemExit(f"--flags {shlex.join(flags)!r}: jaxstl train refuses them "
                             "(its message is above)") from None
        args.argv = argv
        try:
            with contextlib.redirect_stderr(io.StringIO()):   # (its notes on --spec, per spec)
                config_from_args(args)
        except ConfigError as err:
            raise SystemExit(f"--flags on {entry['name']}: {err}") from None


CODE_DIRS = ("agents", "envs", "jaxstl")
"""The packages a run's result depends on; their uncommitted changes are recorded with it."""


def code_state(root=ROOT) -> dict:
    """The commit a run starts from and the files of ``CODE_DIRS`` that differ from it (staged
    or not, or untracked), kept in ``spec.json``: a run started on uncommitted code trained
    on that code, and its flags alone do not say so."""
    def git(*args):
        done = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True)
        return done.stdout if done.returncode == 0 else None

    head = git("rev-parse", "HEAD")
    changed = git("status", "--porcelain", "--untracked-files=all", "--", *CODE_DIRS)
    return {"commit": head.strip() if head else "unknown",
            "uncommitted": sorted(line[3:] for line in (changed or "").splitlines())}


def _warn_if_uncommitted(state: dict) -> None:
    if state["uncommitted"]:
        print(f"note: starting on uncommitted code ({', '.join(state['uncommitted'])}); "
              "spec.json records it", file=sys.stderr, flush=True)


def _machine() -> str:
    """The CPU a spec ran on, kept beside its result: wall-clock budgets reach further on a
    faster machine, so rows from different machines compare only within themselves."""
    from agents.machine import machine_name

    return machine_name()


def _spec_record(where: str) -> dict:
    """The ``spec.json`` a spec's run under ``where`` left, ``{}`` where there is none."""
    path = os.path.join(where, "spec.json")
    if not os.path.isfile(path):
        return {}
    with open(path) as fh:
        return json.load(fh)


def machine_of(where: str) -> str:
    """The machine a spec's run under ``where`` ran on, from its ``spec.json``."""
    return _spec_record(where).get("machine", "not recorded")


def _record(where: str) -> dict:
    with open(os.path.join(where, "candidate.json")) as fh:
        return json.load(fh)


def candidate_dir(out: str, name: str) -> str:
    return os.path.join(out, "candidates", name)


def candidate_names(out: str) -> list[str]:
    """The candidates under ``OUT/candidates``, in the order they were first run."""
    root = os.path.join(out, "candidates")
    return sorted((n for n in (os.listdir(root) if os.path.isdir(root) else ())
                   if os.path.isfile(os.path.join(root, n, "candidate.json"))),
                  key=lambda n: (_record(os.path.join(root, n))["date"], n))


def open_candidate(out: str, name: str, flags: list[str], why: str) -> str:
    """The candidate's directory, its ``candidate.json`` written on first use; SystemExit
    where it exists with other flags."""
    if not name or os.sep in name or name in (".", ".."):
        raise SystemExit(f"--candidate {name!r}: a name of one path component")
    where = candidate_dir(out, name)
    record = os.path.join(where, "candidate.json")
    if os.path.isfile(record):
        kept = _record(where)
        if kept["flags"] != flags:
            raise SystemExit(f"--candidate {name}: its runs were made with --flags "
                             f"{shlex.join(kept['flags'])!r}, not {shlex.join(flags)!r}; "
                             "name another candidate")
        return where
    if not why:
        raise SystemExit(f"--candidate {name}: say with --why why it is tried")
    os.makedirs(where, exist_ok=True)
    write_json(record, {"name": name, "flags": flags, "why": why,
                        "date": time.strftime("%Y-%m-%d %H:%M")})
    return where


def ours_finished(run_dir: str) -> bool:
    from agents.rundir import evaluation_file

    return all(os.path.isfile(evaluation_file(run_dir, w, "evaluation.json"))
               for w in ("best", "last"))


def run_ours_alone(entry: dict, minutes: float, episodes: int, where: str, core: int,
                   flags: list[str]) -> None:
    """Ours on one spec, on one core: trained with ``flags``, then its best and its last
    policy scored."""
    ours = os.path.join(where, "ours")
    shutil.rmtree(ours, ignore_errors=True)
    os.makedirs(where, exist_ok=True)
    start, code = time.perf_counter(), code_state()
    _warn_if_uncommitted(code)
    with open(os.path.join(where, "ours.log"), "w") as log:
        for command in (_train_ours(entry, minutes, ours, flags),
                        _evaluate_ours(ours, "best", episodes),
                        _evaluate_ours(ours, "last", episodes)):
            if subprocess.run(["taskset", "-c", str(core), *command], stdout=log,
                              stderr=subprocess.STDOUT, cwd=ROOT).returncode != 0:
                raise SystemExit(f"{entry['name']}: {shlex.join(command[2:4])} failed; see "
                                 f"{log.name}")
    write_json(os.path.join(where, "spec.json"), {
        **entry, "minutes": minutes, "episodes": episodes, "flags": flags, "core": core,
        "machine": _machine(), **code, "took_s": time.perf_counter() - start,
        "date": time.strftime("%Y-%m-%d %H:%M")})


def run_candidate(todo: list, minutes: float, episodes: int, where: str, cores,
                  flags: list[str]) -> None:
    """The candidate's specs ``todo``, as many at once as ``cores``, one core each."""
    free = queue.Queue()
    for core in cores:
        free.put(core)

    def one(entry):
        core = free.get()
        try:
            print(f"{entry['name']} (core {core}): {entry['env']}: {entry['spec']}",
                  file=sys.stderr, flush=True)
            run_ours_alone(entry, minutes, episodes, os.path.join(where, entry["name"]), core,
                           flags)
        finally:
            free.put(core)

    with concurrent.futures.ThreadPoolExecutor(len(cores)) as pool:
        for done in concurrent.futures.as_completed([pool.submit(one, e) for e in todo]):
            done.result()                  # a failed spec stops the benchmark, naming it


def _header(column: str) -> list:
    """The header of a table of runs (rows of ``_result_row``), its third column named
    ``column``."""
    return [f"| spec | env | {column} | env steps | SAT / DC best | SAT / DC last | last within "
            "5 of best | to SAT >= 90%: min (env steps) | machine |",
            "|---|---|---|---:|---|---|---|---:|---|"]


def _result_row(entry: dict, label: str, result: dict, machine: str) -> str:
    """One learner's result (``read_ours`` or ``read_peer``) as a row of ``_header``; a
    result without a best policy has no 'last within 5 of best'."""
    best, last = result["best"], result["last"]
    holds = "-" if best is None else ("yes" if best["SAT"] - last["SAT"] <= 5 else "no")
    return (f"| {entry['name']} | {entry['env']} | {label} | {result['env_steps']:,} | "
            f"{_cell(best)} | {_cell(last)} | {holds} | {_to_90(result)} | "
            f"{machine} |")


def _placeholder_row(entry: dict, *cells: str) -> str:
    """A row of ``_header`` for a spec without a result: ``cells`` after the spec and env,
    the rest of the nine columns empty."""
    filled = [entry["name"], entry["env"], *cells]
    return "| " + " | ".join(filled) + " |" + " |" * (9 - len(filled))


def _run_row(entry: dict, label: str, run_dir: str) -> tuple[str, bool]:
    """A finished run of ours as a row of ``_header("run")``, and whether its best policy
    satisfied the spec in 90% of the episodes it was scored on or more (a share of them, not
    a count, so that a run scored on other than 100 episodes is judged as the rest)."""
    result = read_ours(run_dir)
    return (_result_row(entry, label, result, machine_of(os.path.dirname(run_dir))),
            _satisfies(result, "best"))


def _labelled(label: str, run_dir: str) -> str:
    """``label``, with the run's budget where it is not the benchmark's ``MINUTES``."""
    minutes = _spec_record(os.path.dirname(run_dir)).get("minutes")
    return label if minutes in (None, MINUTES) else f"{label} ({minutes:g} min)"


def candidate_baseline(entry: dict, out: str, run_dir: str) -> tuple[str, str]:
    """``(label, run_dir)`` of the run a candidate's run on ``entry`` is set beside, on the
    candidate run's seed (a setting is measured on its own seed, as seeds swing SAT
    widely), never the candidate's own: the run whose config differs from it in the
    candidate's setting alone (``baseline_run``); else today's default; else a run with no
    setting of its own; else the main table's run."""
    config = _saved_config(run_dir) if ours_finished(run_dir) else None
    if config is not None:
        seed = config["seed"]
        setting, _ = _setting_and_seed(_record(os.path.dirname(os.path.dirname(run_dir)))
                                       ["flags"])
        found = baseline_run(entry, out, run_dir, setting_fields(entry, setting)) \
            if setting else None
        if found:
            return f"{found[0]}, seed {seed}, without the setting", found[1]
        found = todays_default_runs(entry, out, MINUTES).get(seed)
        if found and os.path.realpath(found[1]) != os.path.realpath(run_dir):
            return f"today's default, seed {seed} ({found[0]})", found[1]
        main = os.path.realpath(os.path.join(out, entry["name"], "ours"))
        for label, other, _ in _plain_runs_on_seed(entry, out, run_dir, seed):
            if os.path.realpath(other) != main:              # (the main run: below)
                return f"an earlier default, seed {seed} ({label})", other
    return "default", os.path.join(out, entry["name"], "ours")


def at_equal_steps(base_dir: str, run_dir: str) -> Optional[dict]:
    """The two runs' evaluations during training (10 episodes each) at the env steps both
    made: how many, up to which step, and how many of each run's were at SAT >= 90% with
    their mean SAT. Env steps carry over between machines where minutes do not, so this
    compares runs made on machines of different speeds. None where they share no step."""
    curves = [_ours_curve(d) for d in (base_dir, run_dir)]
    by_step = [dict(zip(c["env_steps"], c["SAT"])) for c in curves]
    common = sorted(set(by_step[0]) & set(by_step[1]))
    if not common:
        return None
    sat = [np.array([b[s] for s in common]) for b in by_step]
    return {"evaluations": len(common), "to_steps": common[-1],
            "at_90": [int(sum(_at_90(x) for x in v)) for v in sat],
            "mean_sat": [float(v.mean()) for v in sat],
            "best_at": [read_ours(d)["best"]["policy_steps"] for d in (base_dir, run_dir)],
            "speed": [_early_speed(d) for d in (base_dir, run_dir)]}


EARLY_STEPS = 50_000
"""The env steps over which a run's training speed is read (``_early_speed``): before a
user spec's termination on its safety part starts (``agents.config.USER_SPEC_UNSAFE_FROM``),
so that two settings' runs do the same work per step there and the speeds compare the
machines."""


def _early_speed(run_dir: str) -> Optional[float]:
    """The median of a run's logged env steps per second over its first ``EARLY_STEPS``;
    None where its metrics.csv logs none."""
    with open(os.path.join(run_dir, "metrics.csv"), newline="") as fh:
        speeds = [float(r["steps_per_s"]) for r in csv.DictReader(fh)
                  if r.get("steps_per_s") and float(r["env_steps"]) <= EARLY_STEPS]
    return float(np.median(speeds)) if speeds else None


def _equal_steps_line(entry: dict, labels: tuple, compared: dict) -> str:
    base, run = labels
    return (f"- {entry['name']}, over the env steps both runs made (to "
            f"{_kilo(compared['to_steps'])}, {compared['evaluations']} evaluations of 10 "
            f"episodes): at SAT >= 9/10 in {compared['at_90'][0]} ({base}) and "
            f"{compared['at_90'][1]} ({run}); mean SAT {compared['mean_sat'][0]:.0%} and "
            f"{compared['mean_sat'][1]:.0%}" + _best_at(compared) + _speeds(compared) + ".")


def _speeds(compared: dict) -> str:
    speed = compared["speed"]
    if any(v is None for v in speed):
        return ""
    return (f"; training speed over the first {_kilo(EARLY_STEPS)} env steps {speed[0]:.0f} "
            f"and {speed[1]:.0f} env steps/s")


def _best_at(compared: dict) -> str:
    """Where each run's best policy was chosen, flagged where beyond the steps both made: a
    faster machine's run gets further in its minutes, and its best may come from there."""
    at = compared["best_at"]
    if any(n is None for n in at):
        return ""
    beyond = [n > compared["to_steps"] for n in at]
    said = [f"{_kilo(n)}{' (beyond)' if b else ''}" for n, b in zip(at, beyond)]
    return f"; best policies chosen at {said[0]} and {said[1]}"


def candidate_table(suite: list, out: str, name: str) -> str:
    """Each spec's candidate run beside its baseline (``candidate_baseline``), and the two
    runs' evaluations during training compared at equal env steps."""
    where = candidate_dir(out, name)
    record = _record(where)
    lines = [f"Candidate `{name}`: `jaxstl train ... {shlex.join(record['flags'])}`. "
             f"Why: {record['why']}", "", *_header("run")]
    both = [0, 0, 0]         # specs both ran; of them at SAT >= 90 (best): baseline, candidate
    equal_steps = []
    for entry in suite:
        run_dir = os.path.join(where, entry["name"], "ours")
        base_label, base_dir = candidate_baseline(entry, out, run_dir)
        runs = (("baselines", base_label, base_dir), (name, name, run_dir))
        done = [ours_finished(path) for _, _, path in runs]
        at_90 = []
        for (_, label, path), finished_run in zip(runs, done):
            if not finished_run:
                lines.append(_placeholder_row(entry, label, "not run yet"))
                continue
            row, best_at_90 = _run_row(entry, _labelled(label, path), path)
            lines.append(row)
            at_90.append(best_at_90)
        if all(done):
            both[0] += 1
            both[1] += at_90[0]
            both[2] += at_90[1]
            compared = at_equal_steps(base_dir, run_dir)
            if compared:
                equal_steps.append(_equal_steps_line(entry, ("baseline", name), compared))
    # counted where both ran, so that a baseline's row never counts without its candidate's
    lines += ["", f"On the {both[0]} of {len(suite)} specs both ran: SAT >= 90 (best policy) "
                  f"on {both[1]} (baseline) and {both[2]} ({name})."]
    if equal_steps:
        lines += ["", "At equal env steps (machine-independent, unlike the minutes):", "",
                  *equal_steps]
    return "\n".join(lines)


def every_candidate(suite: list, out: str) -> str:
    """Every candidate under ``OUT/candidates``, in the order they were first run: each
    one's table beside the default's (docs/benchmarks.md)."""
    names = candidate_names(out)
    if not names:
        return "No candidate run yet."
    parts = [f"### {name}\n\n{candidate_table(suite, out, name)}" for name in names]
    return ("\n\n".join(parts) + "\n\nEach candidate run: ours alone, two specs at once, one "
            "core each; the default's rows are the table above. `python "
            "benchmarks/unseen_specs.py --candidate NAME`; the runs are under "
            "`results/unseen-specs/candidates/`.")


# ---- the default as it is today: whichever committed run it reproduces ---------------------

def default_config(entry: dict, minutes: float) -> dict:
    """The config ``jaxstl train`` gives today for the benchmark's own command on a spec (the
    default preset and its ``--spec`` settings, as a user runs it), as config.json holds it."""
    from agents.cli import build_parser, config_from_args

    argv = _train_ours(entry, minutes, "unused")[len(JAXSTL):]
    with contextlib.redirect_stderr(io.StringIO()):        # (its notes on --spec)
        config, _, _ = config_from_args(build_parser().parse_args(argv))
    return config.to_dict()


def _saved_config(run_dir: str) -> Optional[dict]:
    """The run's config.json as a config, None where it holds none."""
    from agents.rundir import RunDirError, load_config

    try:
        return load_config(run_dir).to_dict()
    except (RunDirError, OSError, TypeError, ValueError):
        return None


CHOSEN_ON_SEEDS = (0, 1, 2, 4, 5)
"""The seeds whose runs chose a setting of the default: seed 0 every setting but three (each
spec's main-table run and every candidate's run whose flags name no seed), seed 1 the
time budget's rule for a spec of one's own (candidate ``budget-seed1``, Walker2d), seed 2
the reward's semantics for a spec of one's own (``agents.config.USER_SPEC_SEMANTICS``:
candidates default-seed2, softmax-seed2, agm-seed2, agm-unbounded-seed2), seeds 4 and 5 its
margin (``agents.config.USER_SPEC_MARGIN``: candidates margin-seed4 and margin-seed5 beside
default-seed4 and default-seed5; 4 screened it, 5 tested it by a rule written before its
last three specs ended). Runs of today's default on other seeds are its held-out measure:
seed 3's runs are an earlier default's (no margin), so that is seed 6 on."""


def _ours_runs(entry: dict, out: str, plain: bool = False) -> list:
    """``[(label, run_dir), ...]``: ours' runs of ``entry``: the main table's, each other
    seed's pair (``OUT/seed-N``), then each candidate's (with ``plain``, only those whose
    flags name a seed at most: runs with no setting of their own)."""
    runs = [("the default's run", os.path.join(out, entry["name"], "ours"))]
    runs += [(f"the pair of seed {n}", os.path.join(seed_dir(out, n), entry["name"], "ours"))
             for n in pair_seeds(out)]
    return runs + [(f"candidate {n}", os.path.join(candidate_dir(out, n), entry["name"], "ours"))
                   for n in candidate_names(out) if not plain
                   or not _setting_and_seed(_record(candidate_dir(out, n))["flags"])[0]]


def todays_default_runs(entry: dict, out: str, minutes: float) -> dict:
    """``{seed: (label, run_dir)}``: per seed, a finished run of ``entry`` whose config is
    exactly today's default's but for the seed: the main table's run or a seed's pair, else
    a candidate's (the first candidate run that matches).
    A run is deterministic given its config and machine, so such a run is the default's run
    as it stands, whichever command made it."""
    config = default_config(entry, minutes)
    found = {}
    for label, run_dir in _ours_runs(entry, out):
        was = _saved_config(run_dir) if ours_finished(run_dir) else None
        if was is not None and all(was.get(k) == v for k, v in config.items()
                                   if k not in ("seeds", "seed")):
            found.setdefault(was["seed"], (label, run_dir))
    return dict(sorted(found.items()))


def todays_default_table(suite: list, out: str, minutes: float) -> str:
    """Per spec and seed, the run that today's default reproduces, its scores and where it
    came from; per seed, the count at SAT >= 90 over the specs that have one, the seed the
    settings were chosen on apart from the held-out ones."""
    lines = _header("run")
    counts = {}                                   # seed: [specs with a run, at SAT >= 90]
    runs = [(entry, todays_default_runs(entry, out, minutes)) for entry in suite]
    for entry, found in runs:
        if not found:
            lines.append(_placeholder_row(entry, "none with today's config"))
            continue
        for seed, (label, run_dir) in found.items():
            row, best_at_90 = _run_row(entry, f"{label}, seed {seed}", run_dir)
            lines.append(row)
            count = counts.setdefault(seed, [0, 0])
            count[0] += 1
            count[1] += best_at_90
    said = []
    for seed, (have, at_90) in sorted(counts.items()):
        kind = ("a seed its settings were chosen on" if seed in CHOSEN_ON_SEEDS
                else "held out")
        said.append(f"seed {seed} ({kind}): SAT >= 90 (best policy) on {at_90} of the "
                    f"{have} specs with a run")
    lines += ["", f"Today's default, {'; '.join(said) or 'no run yet'} ({len(suite)} in the "
              "suite). A run is today's default's where its config.json equals what the "
              "benchmark's own `jaxstl train` command gives now, but for the seed."]
    over_seeds = seeds_table(runs)
    if over_seeds:
        lines += ["", over_seeds]
    settings = settings_table(suite, out)
    if settings:
        lines += ["", "**Settings tried beside a baseline.** " + settings]
    return "\n".join(lines)


def episode_sat(run_dir: str, which: str) -> np.ndarray:
    """Per episode, 1.0 where the run's ``which`` policy satisfied the safety part, from its
    evaluation.csv (the random policy's rows left out)."""
    from agents.rundir import evaluation_file

    with open(evaluation_file(run_dir, which, "evaluation.csv"), newline="") as fh:
        return np.array([float(r["SAT"]) for r in csv.DictReader(fh)
                         if r["semantics"] != "random"])


def _interval_cell(per_seed: list) -> str:
    from intervals import bootstrap_interval

    mean, low, high = (100 * v for v in bootstrap_interval(per_seed))
    return f"{mean:.0f} [{low:.0f}, {high:.0f}]"


def seeds_table(runs: list) -> str:
    """Per spec of ``runs`` (``(entry, todays_default_runs(entry, ...))`` pairs) with today's
    default run on two held-out seeds or more (none of ``CHOSEN_ON_SEEDS``: the statistics
    come from seeds no setting was chosen on): the env steps each reached, and SAT of the
    best and the last policy, the mean over seeds with its 95% two-stage bootstrap interval
    (seeds, then each seed's episodes: benchmarks/intervals.py); '' where no spec has two."""
    from intervals import LEVEL

    lines = [f"| spec | held-out seeds | env steps | SAT best: mean over seeds [{LEVEL:.0%} "
             "interval] | SAT last: mean [interval] |", "|---|---|---|---|---|"]
    for entry, found in runs:
        held = {seed: run for seed, run in found.items() if seed not in CHOSEN_ON_SEEDS}
        if len(held) < 2:
            continue
        steps = ", ".join(_kilo(_ours_curve(run_dir)["end"][0]) for _, run_dir in held.values())
        cells = [_interval_cell([episode_sat(run_dir, which) for _, run_dir in held.values()])
                 for which in ("best", "last")]
        lines.append(f"| {entry['name']} | {', '.join(map(str, held))} | {steps} | {cells[0]} | "
                     f"{cells[1]} |")
    if len(lines) == 2:
        return ""
    chosen = ", ".join(map(str, CHOSEN_ON_SEEDS))
    return "\n".join(lines + [
        "", f"Held-out seeds only (settings were chosen on seeds {chosen}). With two seeds the "
        "interval over seeds is the bootstrap's: it reaches from about one seed's value to "
        "the other's. A run ends at its budget of minutes, so its env steps are its "
        "machine's speed (the machine column above)."])


def _setting_and_seed(flags: list[str]) -> tuple[tuple, Optional[int]]:
    """A candidate's flags less its ``--seed N`` (the setting it tries), and N (None where
    its flags name no seed)."""
    setting, seed, rest = [], None, list(flags)
    while rest:
        flag = rest.pop(0)
        if flag == "--seed" and rest:
            seed = int(rest.pop(0))
        elif flag.startswith("--seed="):
            seed = int(flag.split("=", 1)[1])
        else:
            setting.append(flag)
    return tuple(setting), seed


def tried_settings(out: str) -> dict:
    """``{setting: [(candidate, seed), ...]}``: the settings tried by candidates that name a
    seed, a setting being a candidate's flags less its seed, in the order the candidates
    were first run; the first candidate of a seed kept."""
    groups = {}
    for name in candidate_names(out):
        setting, seed = _setting_and_seed(_record(candidate_dir(out, name))["flags"])
        if setting and seed is not None:
            members = groups.setdefault(setting, [])
            if seed not in (s for _, s in members):
                members.append((name, seed))
    return groups


SAME_TIME_S = 600
"""Two runs count as made at the same time when both ended within this many seconds of
each other on machines of one name (their ``spec.json``): then neither machine's speed nor
its load favours one of them."""


def _same_time(first: str, second: str) -> bool:
    """Whether the runs ``first`` and ``second`` (their ``ours`` directories) were made at
    the same time on one machine, from what their ``spec.json`` kept."""
    records = [_spec_record(os.path.dirname(d)) for d in (first, second)]
    if not all(r.get("date") and r.get("machine") for r in records):
        return False
    ends = [time.mktime(time.strptime(r["date"], "%Y-%m-%d %H:%M")) for r in records]
    return (records[0]["machine"] == records[1]["machine"]
            and abs(ends[0] - ends[1]) <= SAME_TIME_S)


def setting_fields(entry: dict, setting: tuple) -> frozenset:
    """The config fields that a setting's flags give on ``jaxstl train``'s command line."""
    from agents.cli import build_parser, fields_given

    parser = build_parser()

    def given(flags) -> set:
        argv = _train_ours(entry, MINUTES, os.devnull, list(flags))[len(JAXSTL):]
        return set(fields_given(parser.parse_args(argv)))

    return frozenset(given(setting) - given(()))


_NOT_A_SETTING = ("seed", "seeds")
"""Config fields that two runs of one setting may differ in."""


def _config_difference(first: dict, second: dict) -> set:
    return {k for k in first.keys() | second.keys()
            if k not in _NOT_A_SETTING and first.get(k) != second.get(k)}


def _plain_runs_on_seed(entry: dict, out: str, run_dir: str, seed: int):
    """``(label, run_dir, config)`` of each finished run of ``entry`` with no setting of its
    own (``_ours_runs(plain=True)``, in its order) on ``seed``, ``run_dir`` itself left
    out: the runs a setting's run may be set beside."""
    for label, other in _ours_runs(entry, out, plain=True):
        if os.path.realpath(other) == os.path.realpath(run_dir) or not ours_finished(other):
            continue
        theirs = _saved_config(other)
        if theirs is not None and theirs.get("seed") == seed:
            yield label, other, theirs


def baseline_run(entry: dict, out: str, run_dir: str, fields: frozenset) -> Optional[tuple]:
    """``(label, run_dir, differing fields)``: the run that a setting's run (``run_dir``,
    finished) is set beside on ``entry``: a finished run with no setting of its own (the
    main table's, or a candidate's whose flags name a seed at most) on the same seed, whose
    config.json differs from the setting run's in some of the setting's ``fields`` and in
    nothing else. Configs, not flags, decide, so the pair stays when the default changes;
    the first such run is taken, None where there is none."""
    mine = _saved_config(run_dir)
    if mine is None:
        return None
    for label, other, theirs in _plain_runs_on_seed(entry, out, run_dir, mine.get("seed")):
        differ = _config_difference(mine, theirs)
        if differ and differ <= fields:
            return label, other, differ
    return None


def setting_pairs(entry: dict, out: str, members: list, fields: frozenset) -> list:
    """``[(seed, setting's run_dir, baseline's run_dir, baseline's label), ...]``: the seeds
    on which a setting's candidates (``members``) finished ``entry`` and have a baseline run
    (``baseline_run``)."""
    pairs = []
    for name, seed in members:
        run_dir = os.path.join(candidate_dir(out, name), entry["name"], "ours")
        found = baseline_run(entry, out, run_dir, fields) if ours_finished(run_dir) else None
        if found:
            pairs.append((seed, run_dir, found[1], found[0]))
    return pairs


def settings_table(suite: list, out: str) -> str:
    """Per setting tried on named seeds (``tried_settings``) and spec, the setting's runs
    beside their baselines on the same seeds (``baseline_run``: configs that differ in the
    setting alone): SAT of the best and the last policy as the mean over those seeds with
    its two-stage bootstrap interval, the probability that a seed of the setting beats a
    seed of the baseline on the best policy's SAT, and the count of (spec, seed) pairs at
    SAT >= 90; the seeds a setting of the default was chosen on (``CHOSEN_ON_SEEDS``)
    marked; '' where no setting has a pair."""
    from intervals import improvement_interval

    parts, episodes = [], set()
    for setting, members in tried_settings(out).items():
        lines = ["| spec | seeds | at the same time | env steps: setting / baseline | "
                 "SAT best: setting | SAT best: baseline | P(setting > baseline), best | "
                 "SAT last: setting | SAT last: baseline |",
                 "|---|---|---|---|---|---|---|---|---|"]
        met, baselines, chosen = [], {}, set()
        fields = setting_fields(suite[0], setting)
        for entry in suite:
            pairs = setting_pairs(entry, out, members, fields)
            if not pairs:
                continue
            for _, _, _, label in pairs:
                baselines[label] = None
            chosen.update(p[0] for p in pairs if p[0] in CHOSEN_ON_SEEDS)
            sat = {(which, side): [episode_sat(p[1 + side], which) for p in pairs]
                   for which in ("best", "last") for side in (0, 1)}
            met += [(entry["name"], _sat_at_90(setting_sat), _sat_at_90(baseline_sat))
                    for setting_sat, baseline_sat in zip(sat["best", 0], sat["best", 1])]
            episodes.update(len(v) for runs in sat.values() for v in runs)
            p, low, high = improvement_interval(sat["best", 0], sat["best", 1])
            same = ", ".join("yes" if _same_time(q[1], q[2]) else "no" for q in pairs)
            seeds = ", ".join(f"{q[0]}*" if q[0] in CHOSEN_ON_SEEDS else str(q[0])
                              for q in pairs)
            steps = ", ".join(" / ".join(_kilo(_ours_curve(d)["end"][0]) for d in q[1:3])
                              for q in pairs)
            lines.append(
                f"| {entry['name']} | {seeds} | {same} | {steps} | "
                f"{_interval_cell(sat['best', 0])} | {_interval_cell(sat['best', 1])} | "
                f"{p:.2f} [{low:.2f}, {high:.2f}] | {_interval_cell(sat['last', 0])} | "
                f"{_interval_cell(sat['last', 1])} |")
        if not met:
            continue
        at_90 = _tally(met)
        names = ", ".join(name for name, _ in members)
        marked = (f" Seeds marked * are seeds a setting of today's default was chosen on "
                  f"({', '.join(map(str, sorted(chosen)))}); the others are held out."
                  if chosen else " Every seed here is held out.")
        parts.append("\n".join([
            f"Setting `{shlex.join(setting)}` (candidates {names}), beside runs on the same "
            f"seeds whose configs differ from its own in {', '.join(sorted(fields))} alone "
            f"({', '.join(baselines)}):", "", *lines, "",
            f"Over the {len(met)} (spec, seed) pairs: SAT >= 90 (best policy) in "
            f"{at_90[0]} (the setting) and {at_90[1]} (the baseline).{marked}"]))
    if not parts:
        return ""
    return "\n\n".join(parts + [
        _intervals_prose(episodes, ("setting", "the setting"), ("baseline", "the baseline"))
        + " \"At the same time\": both runs of the seed ended within "
        f"{SAME_TIME_S // 60} minutes of each other on one machine (their spec.json), "
        "else their machines' speeds (or loads) differ and so do the env steps they "
        "reached, one pair per seed in the column's order (the candidate tables compare them "
        "at equal env steps)."])


def _at_90(sat: float) -> bool:
    """An evaluation's SAT fraction at 90% or more: ours logs it in float32, where 9 of 10 is
    0.8999999761581421."""
    return sat >= 0.9 - 1e-6


def _sat_at_90(sat: Optional[np.ndarray]) -> bool:
    """Whether a policy's per-episode SAT (``episode_sat``, ``peer_episode_sat``) is at 90% or
    more of the episodes it was scored on; a policy that does not exist (None) is not."""
    return sat is not None and _at_90(sat.mean())


def _tally(met: list) -> tuple:
    """From ``(label, first side at SAT >= 90, second side at SAT >= 90)`` per pair: the
    pairs where each side is at 90, and the labels of those where the second is and the first
    is not (the issue's second target, with the peer second)."""
    return (sum(first for _, first, _ in met), sum(second for _, _, second in met),
            [label for label, first, second in met if second and not first])


def _intervals_prose(episodes: set, first: tuple, second: tuple) -> str:
    """The footnote under a table of bootstrap intervals and P(first > second): how the
    intervals were drawn (``intervals.LEVEL``; each seed's episode count where every run in
    ``episodes`` has the same) and what the probability of improvement means. ``first`` and
    ``second`` name each side as its column does and as a sentence does, e.g. ``("setting",
    "the setting")``."""
    from intervals import LEVEL

    count = f"{next(iter(episodes))} " if len(episodes) == 1 else ""
    return (f"Means over the seeds listed, with {LEVEL:.0%} two-stage bootstrap intervals "
            f"(seeds, then each seed's {count}episodes: benchmarks/intervals.py); with one "
            f"seed only the episodes vary. P({first[0]} > {second[0]}) is the probability "
            f"that a seed of {first[1]} scores above a seed of {second[1]} (rliable's "
            "probability of improvement), 0.5 for a tie.")


def _first_at_90(curve: dict) -> tuple:
    """Wall-clock seconds and env steps of a curve's first evaluation at SAT >= 90%."""
    for wall_s, steps, sat in zip(curve["wall_s"], curve["env_steps"], curve["SAT"]):
        if _at_90(sat):
            return wall_s, steps
    return None, None


def _ours_curve(run_dir: str) -> dict:
    """Ours' evaluations during training (10 episodes each), from its metrics.csv: wall
    seconds, env steps, SAT fraction, DC; and the run's last row's steps and seconds."""
    with open(os.path.join(run_dir, "metrics.csv"), newline="") as fh:
        rows = list(csv.DictReader(fh))
    evals = [r for r in rows if r.get("eval_SAT")]
    return {"wall_s": [float(r["wall_s"]) for r in evals],
            "env_steps": [int(float(r["env_steps"])) for r in evals],
            "SAT": [float(r["eval_SAT"]) for r in evals],
            "DC": [float(r["eval_DC"]) for r in evals],
            "end": (int(rows[-1]["env_steps"]), float(rows[-1]["wall_s"]))}


def _peer_curve(out_dir: str) -> dict:
    """The peer's evaluations during training, in the same units."""
    with open(os.path.join(out_dir, "metrics.csv"), newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {"wall_s": [float(r["wall_s"]) for r in rows],
            "env_steps": [int(r["env_steps"]) for r in rows],
            "SAT": [int(r["SAT"]) / int(r["episodes"]) for r in rows],
            "DC": [float(r["DC"]) for r in rows]}


def plot_curves(suite: list, out: str, path: str) -> Optional[str]:
    """One panel per finished spec: both learners' SAT (solid, left axis) and DC (dashed,
    right axis) at their evaluations during training, against wall-clock minutes; written
    atomically to ``path``. None (and nothing written) where no spec has finished."""
    done = [e for e in suite if finished(os.path.join(out, e["name"]))]
    if not done:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxstl.atomic import atomic_write

    columns = min(4, len(done))
    rows = -(-len(done) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(4.2 * columns, 3.3 * rows),
                             squeeze=False)
    for ax in axes.flat[len(done):]:
        ax.set_visible(False)
    legend = []                        # the first panel's lines, for the figure's legend
    for ax, entry in zip(axes.flat, done):
        where = os.path.join(out, entry["name"])
        dc_axis = ax.twinx()
        for learner, curve, colour in (
                ("ours", _ours_curve(os.path.join(where, "ours")), "tab:blue"),
                ("sbx CrossQ", _peer_curve(os.path.join(where, "peer")), "tab:orange")):
            minutes = [s / 60 for s in curve["wall_s"]]
            sat = ax.plot(minutes, curve["SAT"], "-o", ms=2.5, color=colour,
                          label=f"{learner} SAT")
            dc = dc_axis.plot(minutes, curve["DC"], "--", color=colour, alpha=0.6,
                              label=f"{learner} DC")
            if entry is done[0]:
                legend += sat + dc
        ax.axhline(0.9, color="grey", lw=0.6, ls=":")
        ax.set_ylim(-0.03, 1.03)
        ax.set_title(f"{entry['name']} ({entry['env']})", fontsize=9)
        ax.set_xlabel("wall-clock (min)")
        ax.set_ylabel("SAT (10 episodes)")
        dc_axis.set_ylabel("DC (m)")
    fig.legend(legend, [line.get_label() for line in legend], loc="lower center", ncol=4,
               fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=100)
    plt.close(fig)
    return path


def _weight_label(settings: dict) -> str:
    """", safety breaks xK" where a run's reward weighted them (a config or a result.json)."""
    weight = settings.get("safety_break_weight", 1.0)
    return f", safety breaks x{weight:g}" if weight != 1 else ""


def _ours_label(run_dir: str) -> str:
    """The default's row label: its reward's semantics (the default's changed between runs of
    the suite) and, on Ant, its model (so did the preset's)."""
    with open(os.path.join(run_dir, "config.json")) as fh:
        config = json.load(fh)
    model = f", Ant model {config.get('ant_model', 'brax')}" if config.get("env") == "ant" else ""
    margin = f", margin {config['spec_margin']:g}" if config.get("spec_margin") else ""
    margin += _weight_label(config)
    return f"ours (default preset, {'+'.join(config['semantics'])} reward{margin}{model})"


def _peer_label(run_dir: str) -> str:
    with open(os.path.join(run_dir, "result.json")) as fh:     # (sss before it was kept)
        result = json.load(fh)
    margin = f", margin {result['spec_margin']:g}" if result.get("spec_margin") else ""
    margin += _weight_label(result)
    return f"sbx CrossQ ({result.get('semantics', 'sss')} reward{margin})"


def read_ours(run_dir: str) -> dict:
    from agents.rundir import evaluation_file

    curve = _ours_curve(run_dir)
    out = dict(zip(("env_steps", "wall_s"), curve["end"]))
    out["to_sat90_s"], out["to_sat90_steps"] = _first_at_90(curve)
    for which in ("best", "last"):
        with open(evaluation_file(run_dir, which, "evaluation.json")) as fh:
            evaluation = json.load(fh)
        results = evaluation["results"]
        r = results[next(k for k in results if k != "random")]
        out[which] = {"SAT": r["SAT"]["count"], "episodes": evaluation["episodes"],
                      "DC": r["DC"]["mean"], "MoS": r["MoS"]["mean"],
                      "policy_steps": r.get("env_steps")}
    return out


def read_peer(out_dir: str) -> dict:
    with open(os.path.join(out_dir, "result.json")) as fh:
        result = json.load(fh)
    out = {"env_steps": result["env_steps"], "wall_s": result["trained_s"]}
    out["to_sat90_s"], out["to_sat90_steps"] = _first_at_90(_peer_curve(out_dir))
    for which in ("best", "last"):
        r = result["final"].get(which)
        out[which] = None if r is None else {"SAT": r["SAT"], "episodes": r["episodes"],
                                             "DC": r["DC"]["mean"], "MoS": r["MoS"]["mean"],
                                             "policy_steps": r["policy_steps"]}
    return out


def finished(where: str) -> bool:
    return (os.path.isfile(os.path.join(where, "peer", "result.json"))
            and ours_finished(os.path.join(where, "ours")))


def _cell(policy) -> str:
    return "-" if policy is None else f"{policy['SAT']} / {policy['DC']:.1f}"


def _minutes(seconds) -> str:
    return "never" if seconds is None else f"{seconds / 60:.1f}"


def _to_90(result: dict) -> str:
    """Minutes to the first evaluation at SAT >= 90%, and the env steps there: the steps
    carry over between machines, the minutes do not."""
    if result["to_sat90_s"] is None:
        return "never"
    return f"{_minutes(result['to_sat90_s'])} ({_kilo(result['to_sat90_steps'])})"


def _kilo(steps: int) -> str:
    return f"{steps / 1000:.0f}k" if steps >= 1000 else str(steps)


def table(suite: list, out: str, minutes: float, episodes: int, seed: int = 0) -> str:
    """The pairs of ``seed`` (``seed_dir``), ours beside the peer, spec by spec."""
    lines = _header("learner")
    done = {}                                   # spec: (ours' result, the peer's)
    for entry in suite:
        where = os.path.join(seed_dir(out, seed), entry["name"])
        if not finished(where):
            lines.append(_placeholder_row(entry, "not run yet"))
            continue
        ours = os.path.join(where, "ours")
        peer = os.path.join(where, "peer")
        done[entry["name"]] = (read_ours(ours), read_peer(peer))
        for learner, result in zip((_ours_label(ours), _peer_label(peer)), done[entry["name"]]):
            lines.append(_result_row(entry, learner, result, machine_of(where)))
    lines += ["", f"{len(done)} of {len(suite)} specs run. Each row: {minutes:g} minutes of "
              f"wall-clock, one core each, both learners at the same time; SAT out of "
              f"{episodes} stochastic episodes with gym's termination off, DC in metres. "
              "'To SAT >= 90%': the first evaluation during training (10 episodes) at 9 of "
              f"10 or more, which the best policy's {episodes} episodes need not repeat. "
              f"`python benchmarks/unseen_specs.py{f' --seed {seed}' if seed else ''}`; the "
              f"runs are under `{_shown(seed_dir(out, seed))}/`."]
    if done:
        lines += ["", targets_line(done, len(suite), seed)]
    return "\n".join(lines)


def _satisfies(result: dict, which: str) -> bool:
    """Whether a learner's ``which`` policy (``read_ours``/``read_peer``) satisfied the spec
    in 90% of the episodes it was scored on or more (a share of its own episodes, not a count,
    so that a policy scored on other than 100 is judged as the rest); a learner without that
    policy did not."""
    policy = result[which]
    return policy is not None and _at_90(policy["SAT"] / policy["episodes"])


def targets_line(done: dict, suite_size: int, seed: int) -> str:
    """The issue's two targets read off one seed's pairs (``{spec: (ours, peer)}``, each
    policy judged on its own episodes: ``_satisfies``): the specs where ours' best policy
    reaches SAT >= 90%, and those where the peer's does while ours' does not; the same for
    the last policies; whether the seed is held out."""
    kind = ("a seed settings were chosen on" if seed in CHOSEN_ON_SEEDS else
            "held out: no setting was chosen on it")
    said = []
    for which in ("best", "last"):
        ours, peer, only_peer = _tally([(name, _satisfies(o, which), _satisfies(p, which))
                                        for name, (o, p) in done.items()])
        said.append(f"{which} policies: ours at SAT >= 90 on {ours} of {len(done)}, the peer "
                    f"on {peer}; the peer there where ours is not: "
                    f"{', '.join(only_peer) or 'none'}")
    return (f"**The targets on seed {seed}** ({kind}). The targets: ours' best policy at SAT "
            f">= 90 on 7 of the {suite_size} specs, and no spec where the peer's is and ours' "
            f"is not. {'. '.join(s[0].upper() + s[1:] for s in said)}.")


def _shown(path: str) -> str:
    """A path as the docs name it: from the repository's root where it is inside it."""
    path = os.path.abspath(path)
    return os.path.relpath(path, ROOT) if path.startswith(str(ROOT) + os.sep) else path


def peer_episode_sat(out_dir: str, which: str) -> Optional[np.ndarray]:
    """Per episode, 1.0 where the peer's ``which`` policy satisfied the safety part, None
    where it has no such policy. peer_sbx.py keeps the count of its ``episodes`` alone, and
    as the episodes are exchangeable the bootstrap needs no more than that: its first SAT
    episodes satisfied, the rest not."""
    with open(os.path.join(out_dir, "result.json")) as fh:
        policy = json.load(fh)["final"].get(which)
    if policy is None:
        return None
    return (np.arange(policy["episodes"]) < policy["SAT"]).astype(float)


def held_out_pairs(suite: list, out: str) -> dict:
    """``{spec: [(seed, ours' run, the peer's run), ...]}``: each spec's finished pairs on
    the held-out seeds (``pair_seeds`` less ``CHOSEN_ON_SEEDS``), in seed order; a spec
    without one left out."""
    held = [seed for seed in pair_seeds(out) if seed not in CHOSEN_ON_SEEDS]
    found = {}
    for entry in suite:
        for seed in held:
            where = os.path.join(seed_dir(out, seed), entry["name"])
            if finished(where):
                found.setdefault(entry["name"], []).append(
                    (seed, os.path.join(where, "ours"), os.path.join(where, "peer")))
    return found


def held_out_pairs_table(suite: list, out: str) -> str:
    """Both learners over the held-out seeds, spec by spec: SAT of the best and the last
    policy as the mean over seeds with its 95% two-stage bootstrap interval, and the
    probability that a seed of ours scores above a seed of the peer (``improvement_interval``);
    then the issue's second target over every (spec, seed) pair: where the peer's best policy
    is at SAT >= 90 and ours' is not. '' where no held-out seed has a finished pair."""
    from intervals import LEVEL, improvement_interval

    pairs = held_out_pairs(suite, out)
    if not pairs:
        return ""
    lines = [f"| spec | held-out seeds | SAT best: ours [{LEVEL:.0%} interval] | SAT best: peer | "
             "P(ours > peer), best | SAT last: ours | SAT last: peer | P(ours > peer), last |",
             "|---|---|---|---|---|---|---|---|"]
    met, episodes = [], set()
    for entry in suite:
        found = pairs.get(entry["name"], [])
        if not found:
            continue
        cells = []
        for which in ("best", "last"):
            ours = [episode_sat(o, which) for _, o, _ in found]
            peer = [peer_episode_sat(p, which) for _, _, p in found]
            episodes.update(len(sat) for sat in ours + peer if sat is not None)
            if which == "best":
                met += [(f"{entry['name']} (seed {seed})", _sat_at_90(o), _sat_at_90(p))
                        for (seed, _, _), o, p in zip(found, ours, peer)]
            if any(sat is None for sat in peer):
                cells += [_interval_cell(ours), "-", "-"]
                continue
            p, low, high = improvement_interval(ours, peer)
            cells += [_interval_cell(ours), _interval_cell(peer),
                      f"{p:.2f} [{low:.2f}, {high:.2f}]"]
        seeds = ", ".join(str(seed) for seed, _, _ in found)
        lines.append(f"| {entry['name']} | {seeds} | " + " | ".join(cells) + " |")
    at_90 = _tally(met)
    peer_only = at_90[2]
    return "\n".join(lines + [
        "", f"Over the {len(met)} (spec, held-out seed) pairs: the best policy at SAT >= 90 in "
        f"{at_90[0]} (ours) and {at_90[1]} (the peer); the peer's there where ours' is not: "
        f"{', '.join(peer_only) or 'none'}. "
        + _intervals_prose(episodes, ("ours", "ours"), ("peer", "the peer"))
        + " The peer keeps a count of its episodes, not each one, which is all the "
        "bootstrap needs (its episodes are exchangeable)."])


def write_seed_tables(suite: list, out: str, minutes: float, episodes: int,
                      docs: bool) -> None:
    """Each other seed's pairs (``OUT/seed-N``): its table in ``OUT/seed-N/README.md``, and
    all of them in docs/benchmarks.md's ``unseen-seeds`` section where ``docs``, followed by
    both learners over the held-out seeds (``held_out_pairs_table``)."""
    parts = []
    for seed in pair_seeds(out):
        text = table(suite, out, minutes, episodes, seed)
        write_text(os.path.join(seed_dir(out, seed), "README.md"),
                   f"# Specs no one tuned to, seed {seed}: ours against sbx's CrossQ\n\n"
                   "The benchmark's pairs on one more seed, both learners on it; the main "
                   f"table is seed 0's, `{_shown(os.path.join(out, 'README.md'))}`.\n\n"
                   + text + "\n")
        parts.append(f"**Seed {seed}.**\n\n{text}")
    over_seeds = held_out_pairs_table(suite, out)
    if over_seeds:
        parts.append(f"**Both learners over the held-out seeds.**\n\n{over_seeds}")
    if docs:
        write_readme_section("unseen-seeds", "\n\n".join(parts) or "No other seed run yet.")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", nargs="+", default=None, help="names of the suite's specs")
    parser.add_argument("--minutes", type=float, default=MINUTES)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--out", default=str(ROOT / "results" / "unseen-specs"))
    parser.add_argument("--cores", default="0,1",
                        help="ours, then the peer (a --candidate: one spec per core)")
    parser.add_argument("--table", action="store_true", help="only rewrite the table")
    parser.add_argument("--no-docs", action="store_true", help="leave docs/benchmarks.md")
    parser.add_argument("--candidate", metavar="NAME",
                        help="a tuning candidate: ours alone with --flags, two specs at once "
                             "(one core each), under OUT/candidates/NAME")
    parser.add_argument("--flags", default="",
                        help="with --candidate: the jaxstl train flags it adds, given with "
                             "'=' as they start with '--', e.g. --flags='--steps 1000000'")
    parser.add_argument("--why", default="", help="with --candidate: why it is tried (kept)")
    parser.add_argument("--seed", type=int, default=0,
                        help="the pairs' seed, both learners' (not 0: under OUT/seed-N, a "
                             "table of their own; a --candidate names its seed in --flags)")
    args = parser.parse_args(argv)
    if args.seed < 0:
        raise SystemExit(f"--seed takes a seed >= 0, got {args.seed}")
    suite = load_suite()
    if args.only:
        unknown = set(args.only) - {e["name"] for e in suite}
        if unknown:
            raise SystemExit(f"--only: no spec named {sorted(unknown)} in {SUITE}")
    try:
        cores = [int(c) for c in args.cores.split(",")]
    except ValueError:
        raise SystemExit(f"--cores takes core numbers joined by commas, got {args.cores!r}")
    if args.candidate is not None:
        # A candidate runs ours alone, one spec per core: one core leaves the other free.
        if not 1 <= len(cores) <= 2 or len(set(cores)) != len(cores):
            raise SystemExit(f"--cores with --candidate takes one or two distinct cores, "
                             f"got {args.cores!r}")
        if args.seed:
            raise SystemExit("--seed is for the pairs; a --candidate names its seed in "
                             "--flags (e.g. --flags='--seed 6')")
        return main_candidate(args, suite, cores)
    if len(cores) != 2:
        raise SystemExit(f"--cores takes two cores (ours, the peer), got {args.cores!r}")
    if args.flags or args.why:
        raise SystemExit("--flags and --why describe a --candidate")
    pairs_out = seed_dir(args.out, args.seed)
    if not args.table:
        for entry in suite:
            where = os.path.join(pairs_out, entry["name"])
            if (args.only and entry["name"] not in args.only) or finished(where):
                continue
            start, code = time.perf_counter(), code_state()
            print(f"{entry['name']}: {entry['env']}: {entry['spec']}", file=sys.stderr,
                  flush=True)
            _warn_if_uncommitted(code)
            run_pair(entry, args.minutes, args.episodes, where, cores, args.seed)
            write_json(os.path.join(where, "spec.json"), {
                **entry, "minutes": args.minutes, "episodes": args.episodes, "seed": args.seed,
                "machine": _machine(), **code, "took_s": time.perf_counter() - start,
                "date": time.strftime("%Y-%m-%d %H:%M")})
    write_seed_tables(suite, args.out, args.minutes, args.episodes, not args.no_docs)
    text = table(suite, args.out, args.minutes, args.episodes)
    os.makedirs(args.out, exist_ok=True)
    curves = plot_curves(suite, args.out, os.path.join(args.out, "curves.png"))
    if curves:
        text += ("\n\nCurves (SAT of the evaluations during training, 10 episodes each, and "
                 f"their DC, against wall-clock): `{os.path.relpath(curves, ROOT)}`.")
    today = todays_default_table(suite, args.out, args.minutes)
    write_text(os.path.join(args.out, "README.md"),
               "# Specs no one tuned to: ours against sbx's CrossQ\n\n"
               "The suite: `benchmarks/specs/unseen.toml`. The benchmark: "
               "`benchmarks/unseen_specs.py` (its docstring says how each learner runs "
               "and is scored).\n\n" + text + "\n\n## The default as it is today\n\n"
               + today + "\n")
    if not args.no_docs:
        write_readme_section("unseen-specs", text)
        write_readme_section("unseen-default", today)
    print(text)
    return 0


def main_candidate(args, suite: list, cores) -> int:
    flags = shlex.split(args.flags)
    check_flags(suite, flags)
    where = open_candidate(args.out, args.candidate, flags, args.why)
    if not args.table:
        todo = [e for e in suite if (not args.only or e["name"] in args.only)
                and not ours_finished(os.path.join(where, e["name"], "ours"))]
        run_candidate(todo, args.minutes, args.episodes, where, cores, flags)
    text = candidate_table(suite, args.out, args.candidate)
    if not args.no_docs:
        write_readme_section("unseen-candidates", every_candidate(suite, args.out))
    write_text(os.path.join(where, "README.md"),
               f"# Tuning candidate {args.candidate}: the default preset with a setting "
               "changed, on the held-out specs\n\n`python benchmarks/unseen_specs.py "
               f"--candidate {args.candidate}` (its docstring says how it runs); the default's "
               "rows are the main table's, `results/unseen-specs/README.md`.\n\n"
               + text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
