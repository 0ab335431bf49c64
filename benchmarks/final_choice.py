"""The final choice replayed on finished runs: had each run scored its best policy and its
last again on fresh episodes at the end of training (``--rescore-episodes``,
:meth:`agents.best.BestPolicies.rescore`), which would it have kept, and would that policy
satisfy the spec more often than the best-policy rule's choice?

For each run (a ``jaxstl train`` directory whose best and last policies were both scored by
``jaxstl evaluate``, in ``eval-best/`` and ``eval-last/``), both actors are rolled out on the
final choice's own episodes (:func:`agents.evaluate.rescore_keys`: neither the evaluations
during training nor ``jaxstl evaluate`` roll them out), with the evaluation program that
training uses (:func:`agents.best.evaluation_program`), and :func:`agents.best.final_choice`
picks one. The kept policy's SAT is then read from the run's own evaluation of it (100
episodes of evaluate's stream), so that the choice and the score share no episode. A run
trained with the choice on starts from the same actors and makes the same choice, but for
the seconds of training its time budget sets aside for the choice (not measured here).
A run whose best policy is its last (chosen, or put back, at its last evaluation) has
nothing to choose between.

    python benchmarks/final_choice.py               # every finished run of results/unseen-specs
    python benchmarks/final_choice.py RUN [RUN ...] --episodes 30
    python benchmarks/final_choice.py --shard 0/2 & python benchmarks/final_choice.py --shard 1/2
    python benchmarks/final_choice.py --report      # tabulate what is there

Each run's choice is kept in ``results/final-choice/runs/`` as soon as it is made (one file a
run, so that shards on two cores never write the same file, and a stopped replay goes on
where it stopped); ``--report`` (and every replay, at its end) writes
``results/final-choice/README.md`` and the ``final-choice`` section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import glob
import hashlib
import json
import os
import time

from _common import ROOT, write_section
from jaxstl.atomic import write_json, write_text

RESULTS = ROOT / "results" / "final-choice"
RUNS = ROOT / "results" / "unseen-specs"
DOCS = ROOT / "docs" / "benchmarks.md"
EPISODES = 30
"""The final choice's episodes per policy: set before any run was replayed."""


def finished_runs(root: str = str(RUNS)) -> list[str]:
    """The run directories under ``root`` whose best and last policies were both scored."""
    found = sorted(glob.glob(os.path.join(root, "*", "ours"))
                   + glob.glob(os.path.join(root, "candidates", "*", "*", "ours")))
    return [run for run in found
            if all(os.path.isfile(os.path.join(run, f"eval-{w}", "evaluation.json"))
                   for w in ("best", "last"))]


def _name(run_dir: str) -> str:
    """The run's path from the repository root (results/...)."""
    return os.path.relpath(os.path.abspath(run_dir), ROOT)


def _record_path(run_dir: str, episodes: int) -> str:
    digest = hashlib.sha1(f"{_name(run_dir)}|{episodes}".encode()).hexdigest()[:16]
    return str(RESULTS / "runs" / f"{digest}.json")


def _evaluation(run_dir: str, which: str) -> dict:
    """``jaxstl evaluate``'s summary of the run's ``which`` policies."""
    with open(os.path.join(run_dir, f"eval-{which}", "evaluation.json")) as fh:
        return json.load(fh)


def _reported(summary: dict, label: str) -> dict:
    """The SAT count and episodes of one policy in an evaluation summary."""
    return {"SAT": summary["results"][label]["SAT"]["count"], "episodes": summary["episodes"]}


def _stacked(params: dict, names) -> dict:
    """``load_policy``'s actors (per semantics, per seed) as one tree ``[semantics, seed]``."""
    import jax
    import numpy as np

    per_semantics = [jax.tree.map(lambda *x: np.stack(x), *params[n]) for n in names]
    return jax.tree.map(lambda *x: np.stack(x), *per_semantics)


def replay(run_dir: str, episodes: int) -> list[dict]:
    """The final choice of every (semantics, seed) of ``run_dir``: one record each."""
    from agents.best import (episode_means, evaluation_program, final_choice, last_is_best,
                             rescored_episodes)
    from agents.policies import load_policy

    config, best_meta, best_params = load_policy(run_dir, which="best")
    _, last_meta, last_params = load_policy(run_dir, which="last")
    config = config.replace(rescore_episodes=episodes)
    names = tuple(config.semantics)
    # the program does not read the seed (the keys carry it): one compile for every seed
    program = evaluation_program(config.replace(seed=0))
    was = rescored_episodes(program, _stacked(best_params, names), config)
    now = rescored_episodes(program, _stacked(last_params, names), config)
    reported = {which: _evaluation(run_dir, which) for which in ("best", "last")}
    last_steps = int(last_meta["env_steps"])
    records = []
    for s, name in enumerate(names):
        for i in range(config.seeds):
            label = f"{name}/seed{config.seed + i}"
            chosen = best_meta["chosen"][label]
            same = last_is_best(chosen, last_steps)
            before, after = episode_means(was, s, i), episode_means(now, s, i)
            kept = "best" if same or not final_choice(before, after, config.best_tie_band) \
                else "last"
            records.append({
                "run": _name(run_dir), "label": label, "env": config.env,
                "seed": config.seed + i, "episodes": episodes, "same_actor": same,
                "best": {"env_steps": int(chosen["env_steps"]), "rescored": before,
                         "reported": _reported(reported["best"], label)},
                "last": {"env_steps": last_steps, "rescored": after,
                         "reported": _reported(reported["last"], label)},
                "kept": kept})
    return records


def _spec_and_candidate(run: str) -> tuple[str, str]:
    parts = run.split(os.sep)
    if "candidates" in parts:
        at = parts.index("candidates")
        return parts[at + 2], parts[at + 1]
    return parts[-2], "the main table"


def _sat(entry: dict) -> float:
    """A policy's reported SAT, in % of its episodes."""
    return 100.0 * entry["reported"]["SAT"] / entry["reported"]["episodes"]


def report(records: list[dict]) -> str:
    """The Markdown table of every run's choice and the counts over them."""
    from intervals import bootstrap_interval

    records = sorted(records, key=lambda r: _spec_and_candidate(r["run"]) + (r["seed"],))
    lines = ["| spec | run | seed | best (env steps) | last (env steps) | rescored SAT, best / "
             "last | kept | reported SAT of 100, best / last / kept |",
             "|---|---|---|---|---|---|---|---|"]
    for r in records:
        spec, candidate = _spec_and_candidate(r["run"])
        kept = r[r["kept"]]
        rescored = ("the same actor" if r["same_actor"] else
                    f"{r['best']['rescored']['SAT']:.0%} / {r['last']['rescored']['SAT']:.0%}")
        lines.append(f"| {spec} | {candidate} | {r['seed']} | {r['best']['env_steps']:,} | "
                     f"{r['last']['env_steps']:,} | {rescored} | {r['kept']} | "
                     f"{_sat(r['best']):.0f} / {_sat(r['last']):.0f} / **{_sat(kept):.0f}** |")
    changed = [r for r in records if r["kept"] == "last"]
    better = sum(_sat(r["last"]) > _sat(r["best"]) for r in changed)
    worse = sum(_sat(r["last"]) < _sat(r["best"]) for r in changed)
    at_90 = (sum(_sat(r["best"]) >= 90 for r in records),
             sum(_sat(r[r["kept"]]) >= 90 for r in records))
    lines += ["", f"{len(records)} runs, {sum(not r['same_actor'] for r in records)} with a "
              f"choice to make (the others' best policy is their last). The final choice, on "
              f"{records[0]['episodes'] if records else EPISODES} fresh episodes a policy, "
              f"kept the last in {len(changed)}: its reported SAT higher than the best's in "
              f"{better}, lower in {worse}. Best policies at SAT >= 90 of 100: "
              f"{at_90[0]} with the best-policy rule alone, {at_90[1]} with the final choice."]
    if changed:
        gains = [[_sat(r["last"]) - _sat(r["best"])] for r in changed]
        mean, low, high = bootstrap_interval(gains)
        lines[-1] += (f" Where it kept the last, the reported SAT moved by {mean:+.1f} "
                      f"[{low:+.1f}, {high:+.1f}] (mean over those runs, 95% bootstrap "
                      "interval over runs).")
    return "\n".join(lines)


def _load_records() -> list[dict]:
    out = []
    for path in sorted(glob.glob(str(RESULTS / "runs" / "*.json"))):
        with open(path) as fh:
            out.extend(json.load(fh)["records"])
    return out


def _write_report() -> None:
    records = _load_records()
    text = report(records)
    command = "python benchmarks/final_choice.py"
    write_text(str(RESULTS / "README.md"),
               "# The final choice, replayed on finished runs\n\n"
               f"Written by `{command}` (module docstring: what it replays and why the "
               "scores are fair). Every run of results/unseen-specs whose best and last "
               "policies were both scored.\n\n" + text + "\n")
    write_section(DOCS, "final-choice", text)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="*", help="run directories (default: every finished "
                        "run of results/unseen-specs)")
    parser.add_argument("--episodes", type=int, default=EPISODES,
                        help="fresh episodes a policy (a multiple of the run's eval_episodes)")
    parser.add_argument("--shard", default="0/1",
                        help="K/N: replay the runs of every N-th spec from the K-th (in "
                             "name order), so that two shards on two cores share no program")
    parser.add_argument("--report", action="store_true", help="only tabulate what is there")
    args = parser.parse_args(argv)
    try:
        k, n = (int(x) for x in args.shard.split("/"))
        assert 0 <= k < n
    except (ValueError, AssertionError):
        parser.error(f"--shard {args.shard!r}: expected K/N with 0 <= K < N, e.g. 0/2")
    if args.episodes < 1:
        parser.error(f"--episodes {args.episodes}: must be a positive number of episodes")
    runs = args.runs or finished_runs()
    missing = [r for r in runs if not os.path.isdir(r)]
    if missing:
        parser.error(f"no run directory {missing[0]!r}")
    if not args.report:
        from agents.machine import machine_name
        from jaxstl import xla_cpu

        xla_cpu.apply()     # as jaxstl train compiles its evaluations
        # the runs of one spec share compiled programs (lru-cached per config, the seed
        # aside): a shard takes whole specs
        specs = sorted({_spec_and_candidate(_name(r))[0] for r in runs})
        mine = [r for r in sorted(runs, key=lambda r: _spec_and_candidate(_name(r)))
                if specs.index(_spec_and_candidate(_name(r))[0]) % n == k]
        for run in mine:
            path = _record_path(run, args.episodes)
            if os.path.isfile(path):
                continue
            records = replay(run, args.episodes)
            os.makedirs(os.path.dirname(path), exist_ok=True)
            # the machine, as the runs' own spec.json keep theirs: rollouts on two CPUs of
            # other instruction sets need not agree to the bit
            write_json(path, {"records": records, "machine": machine_name(),
                              "date": time.strftime("%Y-%m-%d %H:%M")})
            for r in records:
                print(f"{r['run']} {r['label']}: kept the {r['kept']}", flush=True)
    _write_report()


if __name__ == "__main__":
    main()
