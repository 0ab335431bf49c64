"""agents.best.last_below_best and compare_evaluations: a run whose last policy fell below
its best by more than HOLD_BAND says so (after `jaxstl train` and `jaxstl compare`, and in
`jaxstl evaluate`'s output), and one whose last policy holds says nothing. Hand-made run
directories, and the committed results/custom/hopper-capped (best 100/100, last 0/100)."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

from agents.best import HOLD_BAND, compare_evaluations, last_below_best

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CAPPED = os.path.join(ROOT, "results", "custom", "hopper-capped")


def _run_dir(tmp_path, best: dict, evaluations: list) -> str:
    """A run directory with policy/best/policy.json choosing ``best`` ({label: (steps,
    SAT)}) and metrics.csv rows ``(steps, semantics, seed, eval_SAT)``."""
    run = tmp_path / "run"
    (run / "policy" / "best").mkdir(parents=True)
    chosen = {label: {"env_steps": steps, "result": {"SAT": sat, "MoS": 0.1, "DC": 1.0}}
              for label, (steps, sat) in best.items()}
    (run / "policy" / "best" / "policy.json").write_text(json.dumps({"chosen": chosen}))
    with open(run / "metrics.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["env_steps", "semantics", "seed", "eval_SAT"])
        for steps, semantics, seed, sat in evaluations:
            writer.writerow([steps, semantics, seed, "" if sat is None else sat])
    return str(run)


def test_a_last_policy_below_its_best_is_named_and_one_that_holds_is_not(tmp_path):
    run = _run_dir(tmp_path, {"sss/seed0": (20000, 1.0), "agm/seed0": (30000, 0.9)},
                   [(20000, "sss", 0, 1.0), (20000, "agm", 0, 0.5),
                    (25000, "sss", 0, None),            # a row without an evaluation
                    (30000, "sss", 0, 0.8), (30000, "agm", 0, 0.9)])
    lines = last_below_best(run)
    assert len(lines) == 1 and lines[0].startswith("sss/seed0: ")
    assert "80%" in lines[0] and "100%" in lines[0] and "20,000" in lines[0]


def test_a_fall_within_the_band_is_not_reported(tmp_path):
    run = _run_dir(tmp_path, {"sss/seed0": (10000, 1.0)},
                   [(10000, "sss", 0, 1.0), (20000, "sss", 0, 1.0 - HOLD_BAND)])
    assert last_below_best(run) == []


def test_a_run_without_a_best_policy_says_nothing(tmp_path):
    assert last_below_best(str(tmp_path)) == []


def test_the_committed_capped_run_says_its_last_policy_fell():
    lines = last_below_best(CAPPED)
    assert len(lines) == 1 and "sss/seed0" in lines[0] and "0%" in lines[0]
    with open(os.path.join(CAPPED, "eval-last", "evaluation.json")) as fh:
        last = json.load(fh)
    with open(os.path.join(CAPPED, "eval-best", "evaluation.json")) as fh:
        best = json.load(fh)
    assert compare_evaluations(last, best) == [
        "sss/seed0: the last policy satisfied 0/100 episodes, the best one 100/100: use "
        "--policy best"]
    assert compare_evaluations(best, best) == []
    # evaluations on different specs are not compared
    assert compare_evaluations({**last, "spec": "always[0,5](z > 0)"}, best) == []


def test_jaxstl_evaluate_of_the_last_policy_says_the_best_is_better(tmp_path):
    """End to end: `jaxstl evaluate RUN --policy last` (5 episodes, written elsewhere) on
    the capped run notes that its best policy, scored on the same spec, satisfied more."""
    proc = subprocess.run([sys.executable, "-m", "agents", "evaluate", CAPPED, "--policy",
                           "last", "--episodes", "5", "--out", str(tmp_path / "eval")],
                          capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert ("note: sss/seed0: the last policy satisfied 0/5 episodes, the best one "
            "100/100: use --policy best") in proc.stderr
