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
  ``STLReward`` and the same spec), trained until the same wall-clock, its best and last
  policies scored the same way.

SAT counts the episodes whose safety part (the spec's top-level ``always`` part, or the
suite's ``safety``) holds at every step; DC is the final x position (Ant: the xy distance
from the origin). "To SAT >= 90%" is the wall-clock of the first evaluation during training
(10 episodes each, both learners) that satisfied at least 9 of 10.

A spec whose two result files exist is not run again (so an interrupted benchmark resumes
with the same command, at the first spec it had not finished); a spec that was cut off is
started again from scratch for both learners, since their wall-clocks must run side by side.
``--table`` only rewrites the table (``OUT/README.md`` and docs/benchmarks.md) from what is
there.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
import time
import tomllib
from typing import Optional

from _common import ROOT, write_readme_section
from jaxstl.atomic import write_json, write_text

SUITE = ROOT / "benchmarks" / "specs" / "unseen.toml"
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


def run_pair(entry: dict, minutes: float, episodes: int, where: str, cores) -> None:
    """Both learners on one spec at once, one core each; then ours evaluated."""
    ours, peer = os.path.join(where, "ours"), os.path.join(where, "peer")
    for path in (ours, peer):
        shutil.rmtree(path, ignore_errors=True)
    os.makedirs(where, exist_ok=True)
    logs = {name: open(os.path.join(where, f"{name}.log"), "w") for name in ("ours", "peer")}
    try:
        procs = {
            "ours": subprocess.Popen(
                ["taskset", "-c", str(cores[0]), *JAXSTL, "train", "--env", entry["env"],
                 *_spec_flags(entry), "--time-budget-min", str(minutes), "--run-dir", ours,
                 "--no-progress"], stdout=logs["ours"], stderr=subprocess.STDOUT, cwd=ROOT),
            "peer": subprocess.Popen(
                ["taskset", "-c", str(cores[1]), sys.executable,
                 str(ROOT / "benchmarks" / "peer_sbx.py"), "--env", entry["env"],
                 *_spec_flags(entry), "--minutes", str(minutes), "--out", peer,
                 "--episodes", str(episodes)],
                stdout=logs["peer"], stderr=subprocess.STDOUT, cwd=ROOT)}
        for name, proc in procs.items():
            if proc.wait() != 0:
                raise SystemExit(f"{entry['name']}: {name} failed (exit {proc.returncode}); "
                                 f"see {logs[name].name}")
        # ours: its best and its last policy, one core each
        evals = [subprocess.Popen(["taskset", "-c", str(core), *JAXSTL, "evaluate", ours,
                                   "--policy", which, "--episodes", str(episodes)],
                                  stdout=logs["ours"], stderr=subprocess.STDOUT, cwd=ROOT)
                 for which, core in zip(("best", "last"), cores)]
        for proc in evals:
            if proc.wait() != 0:
                raise SystemExit(f"{entry['name']}: jaxstl evaluate failed; see "
                                 f"{logs['ours'].name}")
    finally:
        for log in logs.values():
            log.close()


def _first_at_90(curve: dict) -> tuple:
    """Wall-clock seconds and env steps of a curve's first evaluation at SAT >= 90%."""
    for wall_s, steps, sat in zip(curve["wall_s"], curve["env_steps"], curve["SAT"]):
        # ours logs the fraction in float32: 9 of 10 is 0.8999999761581421 there
        if sat >= 0.9 - 1e-6:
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


def read_ours(run_dir: str) -> dict:
    from agents.rundir import evaluation_file

    curve = _ours_curve(run_dir)
    out = dict(zip(("env_steps", "wall_s"), curve["end"]))
    out["to_sat90_s"], out["to_sat90_steps"] = _first_at_90(curve)
    for which in ("best", "last"):
        with open(evaluation_file(run_dir, which, "evaluation.json")) as fh:
            results = json.load(fh)["results"]
        r = results[next(k for k in results if k != "random")]
        out[which] = {"SAT": r["SAT"]["count"], "DC": r["DC"]["mean"], "MoS": r["MoS"]["mean"],
                      "policy_steps": r.get("env_steps")}
    return out


def read_peer(out_dir: str) -> dict:
    with open(os.path.join(out_dir, "result.json")) as fh:
        result = json.load(fh)
    out = {"env_steps": result["env_steps"], "wall_s": result["trained_s"]}
    out["to_sat90_s"], out["to_sat90_steps"] = _first_at_90(_peer_curve(out_dir))
    for which in ("best", "last"):
        r = result["final"].get(which)
        out[which] = None if r is None else {"SAT": r["SAT"], "DC": r["DC"]["mean"],
                                             "MoS": r["MoS"]["mean"],
                                             "policy_steps": r["policy_steps"]}
    return out


def finished(where: str) -> bool:
    from agents.rundir import evaluation_file

    ours = os.path.join(where, "ours")
    return (os.path.isfile(os.path.join(where, "peer", "result.json"))
            and all(os.path.isfile(evaluation_file(ours, w, "evaluation.json"))
                    for w in ("best", "last")))


def _cell(policy) -> str:
    return "-" if policy is None else f"{policy['SAT']} / {policy['DC']:.1f}"


def _minutes(seconds) -> str:
    return "never" if seconds is None else f"{seconds / 60:.1f}"


def table(suite: list, out: str, minutes: float, episodes: int) -> str:
    lines = ["| spec | env | learner | env steps | SAT / DC best | SAT / DC last | last within "
             "5 of best | to SAT >= 90% (min) |", "|---|---|---|---:|---|---|---|---:|"]
    done = 0
    for entry in suite:
        where = os.path.join(out, entry["name"])
        if not finished(where):
            lines.append(f"| {entry['name']} | {entry['env']} | not run yet | | | | | |")
            continue
        done += 1
        for learner, result in (("ours (default preset)", read_ours(os.path.join(where, "ours"))),
                                ("sbx CrossQ", read_peer(os.path.join(where, "peer")))):
            best, last = result["best"], result["last"]
            holds = "-" if best is None else ("yes" if best["SAT"] - last["SAT"] <= 5 else "no")
            lines.append(f"| {entry['name']} | {entry['env']} | {learner} | "
                         f"{result['env_steps']:,} | {_cell(best)} | {_cell(last)} | {holds} | "
                         f"{_minutes(result['to_sat90_s'])} |")
    lines += ["", f"{done} of {len(suite)} specs run. Each row: {minutes:g} minutes of "
              f"wall-clock, one core each, both learners at the same time; SAT out of "
              f"{episodes} stochastic episodes with gym's termination off, DC in metres. "
              "`python benchmarks/unseen_specs.py`; the runs are under "
              "`results/unseen-specs/`."]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", nargs="+", default=None, help="names of the suite's specs")
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--out", default=str(ROOT / "results" / "unseen-specs"))
    parser.add_argument("--cores", default="0,1", help="ours, then the peer")
    parser.add_argument("--table", action="store_true", help="only rewrite the table")
    parser.add_argument("--no-docs", action="store_true", help="leave docs/benchmarks.md")
    args = parser.parse_args(argv)
    suite = load_suite()
    if args.only:
        unknown = set(args.only) - {e["name"] for e in suite}
        if unknown:
            raise SystemExit(f"--only: no spec named {sorted(unknown)} in {SUITE}")
    cores = [int(c) for c in args.cores.split(",")]
    if len(cores) != 2:
        raise SystemExit(f"--cores takes two cores (ours, the peer), got {args.cores!r}")
    if not args.table:
        for entry in suite:
            where = os.path.join(args.out, entry["name"])
            if (args.only and entry["name"] not in args.only) or finished(where):
                continue
            start = time.perf_counter()
            print(f"{entry['name']}: {entry['env']}: {entry['spec']}", file=sys.stderr,
                  flush=True)
            run_pair(entry, args.minutes, args.episodes, where, cores)
            write_json(os.path.join(where, "spec.json"), {
                **entry, "minutes": args.minutes, "episodes": args.episodes,
                "took_s": time.perf_counter() - start,
                "date": time.strftime("%Y-%m-%d %H:%M")})
    text = table(suite, args.out, args.minutes, args.episodes)
    os.makedirs(args.out, exist_ok=True)
    curves = plot_curves(suite, args.out, os.path.join(args.out, "curves.png"))
    if curves:
        text += ("\n\nCurves (SAT of the evaluations during training, 10 episodes each, and "
                 f"their DC, against wall-clock): `{os.path.relpath(curves, ROOT)}`.")
    write_text(os.path.join(args.out, "README.md"),
               "# Specs no one tuned to: ours against sbx's CrossQ\n\n"
               "The suite: `benchmarks/specs/unseen.toml`. The benchmark: "
               "`benchmarks/unseen_specs.py` (its docstring says how each learner runs "
               "and is scored).\n\n" + text + "\n")
    if not args.no_docs:
        write_readme_section("unseen-specs", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
