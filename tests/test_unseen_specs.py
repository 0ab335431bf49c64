"""The held-out spec suite (benchmarks/specs/unseen.toml) and its loader: the suite covers
what the benchmark promises (8 specs over Hopper, Walker2d, Ant and HalfCheetah; speed caps,
posture and effort limits, reach-then-hold, an until, a nested gait rhythm), and a malformed
suite is refused naming the spec and the culprit."""

from __future__ import annotations

import json
import os
import re
import sys

import pytest

import jaxstl
from jaxstl import syntax as S

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))

from unseen_specs import load_suite  # noqa: E402


def _nodes(formula):
    yield formula
    for child in formula.children():
        yield from _nodes(child)


def test_the_suite_covers_what_the_benchmark_promises():
    suite = load_suite()
    assert len(suite) >= 8
    assert {e["env"] for e in suite} == {"hopper", "walker2d", "ant", "halfcheetah"}
    texts = [e["spec"] for e in suite]
    formulas = [jaxstl.parse(t) for t in texts]
    assert any(isinstance(n, S.Until) for f in formulas for n in _nodes(f))
    # a gait rhythm: an eventually inside an always
    assert any(isinstance(n, S.Always) and any(isinstance(m, S.Eventually)
                                               for m in _nodes(n.children()[0]))
               for f in formulas for n in _nodes(f))
    assert any("u <" in t for t in texts)                  # effort limit
    assert any("abs(a) <" in t for t in texts)             # posture limit
    assert any("v < " in t or "vx < " in t for t in texts)  # speed cap
    assert any("(x > " in t and "always" in t for t in texts)  # reach then hold
    for entry in suite:
        assert entry["varies"].strip() and entry["why"].strip()


@pytest.mark.parametrize("body, says", [
    ('name = "s"\nenv = "hopper"\nspec = "always[0,5](speed > 1)"\nvaries = "x"\nwhy = "y"',
     "s's spec reads ['speed'], which hopper does not have"),
    ('name = "s"\nenv = "hopper"\nspec = "always[0,5](z > 1)"\nvaries = "x"',
     "spec 's' lacks ['why']"),
    ('name = "s"\nenv = "hopper"\nspec = "always[2,5](z > 1)"\nvaries = "x"\nwhy = "y"',
     "s's spec is not finite from an episode's first step"),
])
def test_a_malformed_suite_is_refused_naming_the_spec(tmp_path, body, says):
    path = tmp_path / "suite.toml"
    path.write_text("[[spec]]\n" + body + "\n")
    with pytest.raises(SystemExit, match=None) as err:
        load_suite(path)
    assert says in str(err.value)


def test_two_specs_of_one_name_are_refused(tmp_path):
    entry = 'name = "s"\nenv = "hopper"\nspec = "always[0,5](z > 1)"\nvaries = "x"\nwhy = "y"\n'
    path = tmp_path / "suite.toml"
    path.write_text(f"[[spec]]\n{entry}[[spec]]\n{entry}")
    with pytest.raises(SystemExit) as err:
        load_suite(path)
    assert "two specs are named 's'" in str(err.value)


def test_a_spec_that_does_not_parse_is_refused_with_the_parsers_message(tmp_path):
    path = tmp_path / "suite.toml"
    path.write_text('[[spec]]\nname = "s"\nenv = "hopper"\nspec = "always[0,5](z >)"\n'
                    'varies = "x"\nwhy = "y"\n')
    with pytest.raises(SystemExit) as err:
        load_suite(path)
    assert "s's spec: " in str(err.value) and "^" in str(err.value)   # the parser's caret


def _fake_pair(where, ours_sat, peer_sat, best_sat, last_sat, config=None, peer_reward=None,
               policy_steps=9000, speed=100, peer_final=(40, 30), episodes=100,
               peer_episodes=100):
    """A finished spec's directories as the benchmark leaves them: ours' metrics.csv (one
    evaluation row per entry of ``ours_sat``, a minute apart) with both evaluations (each on
    ``episodes``), and the peer's metrics.csv and result.json (its final policies scored on
    ``peer_episodes``; its reward's semantics kept where given, as peer_sbx.py has kept it
    since it took --semantics)."""
    import csv

    ours, peer = where / "ours", where / "peer"
    for which, sat in (("best", best_sat), ("last", last_sat)):
        (ours / f"eval-{which}").mkdir(parents=True)
        (ours / f"eval-{which}" / "evaluation.json").write_text(json.dumps({
            "episodes": episodes, "results": {
                "sss/seed0": {"SAT": {"count": sat}, "DC": {"mean": 3.5}, "MoS": {"mean": 0.1},
                              "env_steps": policy_steps}, "random": {}}}))
        with open(ours / f"eval-{which}" / "evaluation.csv", "w", newline="") as fh:
            writer = csv.writer(fh)  # `episodes` episodes, the first `sat` of them satisfied
            writer.writerow(["semantics", "seed", "episode", "SAT"])
            writer.writerows([["sss", 0, i, float(i < sat)] for i in range(episodes)]
                             + [["random", "", i, 1.0] for i in range(100)])
    (ours / "config.json").write_text(json.dumps(config or {"env": "hopper",
                                                            "semantics": ["sss"]}))
    with open(ours / "metrics.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["env_steps", "eval_SAT", "eval_DC", "steps_per_s", "wall_s"])
        for i, sat in enumerate(ours_sat):
            # a training row (its speed varies around `speed`), then the evaluation's
            writer.writerow([1000 * (i + 1), "", "", speed + (-1) ** i * 10 * i, 60 * i + 30])
            writer.writerow([1000 * (i + 1), sat, 2.0 * i, "", 60 * (i + 1)])
    peer.mkdir()
    with open(peer / "metrics.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["env_steps", "wall_s", "SAT", "episodes", "DC", "MoS"])
        for i, sat in enumerate(peer_sat):
            writer.writerow([2000 * (i + 1), 90 * (i + 1), sat, 10, 1.0 * i, 0.0])
    final = {w: {"SAT": s, "episodes": peer_episodes, "DC": {"mean": 1.5}, "MoS": {"mean": 0.0},
                 "policy_steps": 4000} for w, s in zip(("best", "last"), peer_final)}
    kept = {} if peer_reward is None else {"semantics": peer_reward}
    (peer / "result.json").write_text(json.dumps({"env_steps": 8000, "trained_s": 1800.0,
                                                  "final": final, **kept}))


def test_the_table_and_curves_read_what_both_learners_left(tmp_path):
    from unseen_specs import finished, plot_curves, read_ours, read_peer, table

    suite = load_suite()
    first, second = suite[0]["name"], suite[1]["name"]
    # 9 of 10 as ours' metrics.csv holds it (a float32 fraction) counts as 90%
    _fake_pair(tmp_path / first, ours_sat=[0.2, 0.8999999761581421, 1.0], peer_sat=[1, 8, 9, 10],
               best_sat=97, last_sat=90)
    (tmp_path / second / "ours").mkdir(parents=True)            # cut off: not finished
    assert finished(str(tmp_path / first)) and not finished(str(tmp_path / second))
    ours = read_ours(str(tmp_path / first / "ours"))
    # the first evaluation at SAT >= 0.9 is the second (wall 120 s, 2000 env steps)
    assert (ours["to_sat90_s"], ours["to_sat90_steps"]) == (120.0, 2000)
    assert ours["best"]["SAT"] == 97 and ours["last"]["SAT"] == 90
    assert ours["env_steps"] == 3000
    peer = read_peer(str(tmp_path / first / "peer"))
    assert (peer["to_sat90_s"], peer["to_sat90_steps"]) == (270.0, 6000)
    # the machine it ran on, from the spec's record (wall-clocks compare only on one)
    (tmp_path / first / "spec.json").write_text(json.dumps({"machine": "2-core Box"}))
    text = table(suite, str(tmp_path), 30, 100)
    rows = [line for line in text.splitlines() if line.startswith(f"| {first} |")]
    assert rows[0] == (f"| {first} | {suite[0]['env']} | ours (default preset, sss reward) | "
                       "3,000 | "
                       "97 / 3.5 | 90 / 3.5 | no | 2.0 (2k) | 2-core Box |")
    assert rows[1] == (f"| {first} | {suite[0]['env']} | sbx CrossQ (sss reward) | 8,000 | "
                       "40 / 1.5 | "
                       "30 / 1.5 | no | 4.5 (6k) | 2-core Box |")
    assert f"| {second} | {suite[1]['env']} | not run yet |" in text
    assert f"1 of {len(suite)} specs run." in text
    assert "the first evaluation during training (10 episodes) at 9 of 10 or more" in text
    # an Ant row names the model it trained on (the preset's changed between the suite's
    # runs), and each row the semantics of its reward (so did the default's)
    ant = next(e for e in suite if e["env"] == "ant")
    _fake_pair(tmp_path / ant["name"], ours_sat=[1.0], peer_sat=[1], best_sat=9, last_sat=9,
               config={"env": "ant", "semantics": ["agm-unbounded"]},
               peer_reward="agm-unbounded")
    text = table(suite, str(tmp_path), 30, 100)
    assert (f"| {ant['name']} | ant | ours (default preset, agm-unbounded reward, Ant model "
            "brax) | " in text)
    assert f"| {ant['name']} | ant | sbx CrossQ (agm-unbounded reward) | " in text
    path = plot_curves(suite, str(tmp_path), str(tmp_path / "curves.png"))
    assert path and (tmp_path / "curves.png").stat().st_size > 10_000
    # nothing finished: no figure, nothing written
    assert plot_curves(suite, str(tmp_path / second), str(tmp_path / "none.png")) is None
    assert not (tmp_path / "none.png").exists()


@pytest.mark.parametrize("flags, says", [
    (["--spec", "v > 1"], "--spec is set by the benchmark"),
    (["--run-dir=elsewhere"], "--run-dir is set by the benchmark"),
    (["--steps", "1000001"], "multiple of log_every"),        # the config's own check
    (["--no-such-flag"], "jaxstl train refuses them"),         # the parser's
])
def test_a_candidates_flags_are_checked_as_train_checks_them(flags, says):
    from unseen_specs import check_flags

    with pytest.raises(SystemExit) as err:
        check_flags(load_suite(), flags)
    assert says in str(err.value)


def test_a_candidate_keeps_its_flags_and_refuses_others(tmp_path):
    from unseen_specs import candidate_dir, open_candidate

    with pytest.raises(SystemExit, match="--why"):
        open_candidate(str(tmp_path), "budget", ["--steps", "1000000"], "")
    assert not (tmp_path / "candidates").exists()            # nothing left behind
    for bad in ("", "..", "a/b"):
        with pytest.raises(SystemExit, match="one path component"):
            open_candidate(str(tmp_path), bad, [], "why")
    where = open_candidate(str(tmp_path), "budget", ["--steps", "1000000"], "use the budget")
    assert where == candidate_dir(str(tmp_path), "budget")
    # the same flags resume it (no --why needed); other flags are another candidate
    assert open_candidate(str(tmp_path), "budget", ["--steps", "1000000"], "") == where
    with pytest.raises(SystemExit, match="name another candidate"):
        open_candidate(str(tmp_path), "budget", ["--steps", "500000"], "why")


def test_the_candidate_table_sets_each_run_beside_the_default(tmp_path):
    import shutil

    from unseen_specs import candidate_dir, candidate_table, every_candidate, open_candidate

    suite = load_suite()
    first, second = suite[0]["name"], suite[1]["name"]
    _fake_pair(tmp_path / first, ours_sat=[0.2, 1.0], peer_sat=[1], best_sat=80, last_sat=70)
    _fake_pair(tmp_path / second, ours_sat=[0.2], peer_sat=[1], best_sat=95, last_sat=93)
    where = open_candidate(str(tmp_path), "budget", ["--steps", "1000000"], "use the budget")
    _fake_pair(tmp_path / "scratch", ours_sat=[0.0, 0.5, 1.0], peer_sat=[1], best_sat=99,
               last_sat=92, policy_steps=2000, speed=250)
    shutil.copytree(tmp_path / "scratch" / "ours", tmp_path / where / first / "ours")
    text = candidate_table(suite, str(tmp_path), "budget")
    assert "`jaxstl train ... --steps 1000000`. Why: use the budget" in text
    rows = [line for line in text.splitlines() if line.startswith(f"| {first} |")]
    assert rows == [f"| {first} | {suite[0]['env']} | default | 2,000 | 80 / 3.5 | 70 / 3.5 | "
                    "no | 2.0 (2k) | not recorded |",
                    f"| {first} | {suite[0]['env']} | budget | 3,000 | 99 / 3.5 | 92 / 3.5 | "
                    "no | 3.0 (3k) | not recorded |"]
    assert f"| {second} | {suite[1]['env']} | budget | not run yet |" in text
    # counted over the specs both ran: the second's baseline (95) has no candidate beside it
    assert (f"On the 1 of {len(suite)} specs both ran: SAT >= 90 (best policy) on 0 "
            "(baseline) and 1 (budget).") in text
    # their evaluations during training at the env steps both made (1k and 2k of 3k):
    # the default at 9/10 or more at 2k only (0.2, 1.0), the candidate at neither (0.0, 0.5)
    assert (f"- {first}, over the env steps both runs made (to 2k, 2 evaluations of 10 "
            "episodes): at SAT >= 9/10 in 1 (baseline) and 0 (budget); mean SAT 60% and "
            "25%; best policies chosen at 9k (beyond) and 2k; training speed over the first 50k "
            "env steps 95 and 250 env steps/s.") in text    # medians of 100, 90 and 250, 240, 270
    assert candidate_dir(str(tmp_path), "budget") == where
    # the docs' section: every candidate in the order first run
    later = open_candidate(str(tmp_path), "another", ["--n-step", "1"], "shorter returns")
    record = json.loads((tmp_path / later / "candidate.json").read_text())
    (tmp_path / later / "candidate.json").write_text(json.dumps({**record, "date": "2999-01-01"}))
    every = every_candidate(suite, str(tmp_path))
    assert every.index("### budget") < every.index("### another")
    assert every_candidate(suite, str(tmp_path / "none")) == "No candidate run yet."


def test_a_candidate_on_a_seed_is_set_beside_todays_default_on_that_seed(tmp_path):
    """Seeds swing SAT widely: a candidate's run on seed 2 is compared with today's default on
    seed 2 where one exists, not with the main table's seed-0 run; a budget other than the
    benchmark's is named beside the run."""
    from unseen_specs import (MINUTES, candidate_baseline, candidate_table, default_config,
                              open_candidate)

    suite = load_suite()
    first = suite[0]
    today = default_config(first, MINUTES)
    _fake_pair(tmp_path / first["name"], ours_sat=[1.0], peer_sat=[1], best_sat=99,
               last_sat=99, config=today)
    held = open_candidate(str(tmp_path), "default-seed2", ["--seed", "2"], "held out")
    _fake_pair(tmp_path / held / first["name"], ours_sat=[0.0, 0.0, 0.1], peer_sat=[1],
               best_sat=1, last_sat=0, config={**today, "seed": 2})
    where = open_candidate(str(tmp_path), "soft", ["--semantics", "softmax", "--seed", "2"],
                           "a sound semantics")
    _fake_pair(tmp_path / where / first["name"], ours_sat=[0.0, 1.0, 1.0, 1.0], peer_sat=[1],
               best_sat=97, last_sat=96,
               config={**today, "seed": 2, "semantics": ["softmax"], "time_budget_min": 100.0})
    (tmp_path / where / first["name"] / "spec.json").write_text(json.dumps({"minutes": 100.0}))
    run_dir = os.path.join(where, first["name"], "ours")
    assert candidate_baseline(first, str(tmp_path), run_dir) == (
        "today's default, seed 2 (candidate default-seed2)",
        os.path.join(held, first["name"], "ours"))
    # today's default's own run on the seed is no baseline of itself: the main table's is
    assert candidate_baseline(first, str(tmp_path), os.path.join(held, first["name"], "ours")) \
        == ("default", str(tmp_path / first["name"] / "ours"))
    text = candidate_table(suite, str(tmp_path), "soft")
    rows = [line for line in text.splitlines() if line.startswith(f"| {first['name']} |")]
    assert rows[0].startswith(f"| {first['name']} | {first['env']} | today's default, seed 2 "
                              "(candidate default-seed2) | 3,000 | 1 / 3.5 | 0 / 3.5 |")
    assert rows[1].startswith(f"| {first['name']} | {first['env']} | soft (100 min) | 4,000 | "
                              "97 / 3.5 | 96 / 3.5 | yes | 2.0 (2k) |")
    assert ("to 3k, 3 evaluations of 10 episodes): at SAT >= 9/10 in 0 (baseline) and 2 "
            "(soft); mean SAT 3% and 67%; best policies chosen at 9k (beyond) and 9k "
            "(beyond); training speed") in text
    assert (f"On the 1 of {len(suite)} specs both ran: SAT >= 90 (best policy) on 0 "
            "(baseline) and 1 (soft).") in text
    # a setting whose config differs from a plain run's in it alone is set beside that run,
    # even where today's default is another run on the seed (the default changed since)
    old = open_candidate(str(tmp_path), "old-default-seed2", ["--seed", "2"], "before")
    _fake_pair(tmp_path / old / first["name"], ours_sat=[0.5], peer_sat=[1], best_sat=40,
               last_sat=40, config={**today, "seed": 2, "n_step": 7})
    tried = open_candidate(str(tmp_path), "nstep", ["--n-step", "7", "--seed", "2"], "why")
    _fake_pair(tmp_path / tried / first["name"], ours_sat=[1.0], peer_sat=[1], best_sat=60,
               last_sat=60, config={**today, "seed": 2, "n_step": 7, "spec_margin": 0.3})
    mine = os.path.join(tried, first["name"], "ours")
    assert candidate_baseline(first, str(tmp_path), mine)[0] == (
        "today's default, seed 2 (candidate default-seed2)")    # differs in spec_margin too
    (tmp_path / tried / first["name"] / "ours" / "config.json").write_text(json.dumps(
        {**today, "seed": 2, "n_step": 7, "gamma": 0.5}))
    assert candidate_baseline(first, str(tmp_path), mine)[0] == (
        "today's default, seed 2 (candidate default-seed2)")    # gamma is not its setting
    (tmp_path / tried / first["name"] / "ours" / "config.json").write_text(json.dumps(
        {**today, "seed": 2, "n_step": today["n_step"]}))
    assert candidate_baseline(first, str(tmp_path), mine) == (
        "candidate old-default-seed2, seed 2, without the setting",
        os.path.join(old, first["name"], "ours"))
    # no run of today's default on the seed: a plain run of that seed, not seed 0's
    for d in (held, tried):
        (tmp_path / d / first["name"] / "ours" / "config.json").write_text(json.dumps(
            {**today, "seed": 2, "gamma": 0.5}))
    assert candidate_baseline(first, str(tmp_path), run_dir) == (
        "an earlier default, seed 2 (candidate default-seed2)",
        os.path.join(held, first["name"], "ours"))


def test_a_candidate_runs_as_many_specs_at_once_as_cores_one_core_each(monkeypatch):
    import threading
    import time

    import unseen_specs

    busy, seen, lock = set(), [], threading.Lock()

    def fake_run(entry, minutes, episodes, where, core, flags):
        with lock:
            assert core not in busy                  # never two specs on one core
            busy.add(core)
            seen.append((entry["name"], core, len(busy)))
        time.sleep(0.05)
        with lock:
            busy.discard(core)
        if entry["name"] == "boom":
            raise SystemExit("boom failed")

    monkeypatch.setattr(unseen_specs, "run_ours_alone", fake_run)
    todo = [{"name": f"s{i}", "env": "hopper", "spec": "v > 0"} for i in range(5)]
    unseen_specs.run_candidate(todo, 1, 1, "unused", [0, 1], [])
    assert sorted(name for name, _, _ in seen) == [e["name"] for e in todo]
    assert max(at_once for _, _, at_once in seen) == 2
    with pytest.raises(SystemExit, match="boom failed"):
        unseen_specs.run_candidate([{"name": "boom", "env": "hopper", "spec": "v > 0"}], 1, 1,
                                   "unused", [0, 1], [])


def test_a_candidate_on_one_core_runs_its_specs_one_after_another(monkeypatch):
    import unseen_specs

    seen = []
    monkeypatch.setattr(unseen_specs, "run_ours_alone",
                        lambda entry, minutes, episodes, where, core, flags:
                        seen.append((entry["name"], core)))
    todo = [{"name": f"s{i}", "env": "hopper", "spec": "v > 0"} for i in range(3)]
    unseen_specs.run_candidate(todo, 1, 1, "unused", [1], [])
    assert seen == [("s0", 1), ("s1", 1), ("s2", 1)]


@pytest.mark.parametrize("cores", ["1,1", "0,1,2", ""])
def test_a_candidate_refuses_cores_it_cannot_use(cores, tmp_path):
    import unseen_specs

    with pytest.raises(SystemExit, match="--cores"):
        unseen_specs.main(["--candidate", "x", "--cores", cores, "--out", str(tmp_path)])
    assert not any(tmp_path.iterdir())                  # refused before anything is written


def test_todays_default_is_the_run_whose_config_it_reproduces(tmp_path, monkeypatch):
    """The "after" table: per spec, the finished run (the main table's, else a candidate's)
    whose config.json is exactly what the benchmark's own train command gives today."""
    import unseen_specs
    from unseen_specs import (default_config, open_candidate, todays_default_runs,
                              todays_default_table)

    monkeypatch.setattr(unseen_specs, "CHOSEN_ON_SEEDS", (0, 1))   # seeds 2, 3 held out here

    def todays_default_run(entry, minutes, seed=0):
        return todays_default_runs(entry, str(tmp_path), minutes).get(seed)

    suite = load_suite()
    first, second = suite[0], suite[1]
    today = default_config(first, 30.0)
    assert (today["env"], today["spec"], today["time_budget_min"]) == \
        (first["env"], first["spec"], 30.0)
    # the main run under another config, a candidate's run under today's
    _fake_pair(tmp_path / first["name"], ours_sat=[1.0], peer_sat=[1], best_sat=50,
               last_sat=40, config={**today, "n_step": 1})
    where = open_candidate(str(tmp_path), "fix", ["--n-step", "3"], "why")
    _fake_pair(tmp_path / where / first["name"], ours_sat=[1.0], peer_sat=[1], best_sat=95,
               last_sat=94, config=today)
    assert todays_default_run(first, 30.0) == \
        ("candidate fix", os.path.join(where, first["name"], "ours"))
    # another budget is another config; a run without a full config matches nothing
    assert todays_default_run(first, 20.0) is None
    _fake_pair(tmp_path / second["name"], ours_sat=[1.0], peer_sat=[1], best_sat=99,
               last_sat=99, config={"env": second["env"]})
    assert todays_default_run(second, 30.0) is None
    # a run of today's config on another seed is its held-out measure, counted apart
    held = open_candidate(str(tmp_path), "held-out", ["--seed", "2"], "why")
    _fake_pair(tmp_path / held / first["name"], ours_sat=[1.0], peer_sat=[1], best_sat=70,
               last_sat=70, config={**today, "seed": 2})
    _fake_pair(tmp_path / held / second["name"], ours_sat=[1.0], peer_sat=[1], best_sat=90,
               last_sat=90, config={**default_config(second, 30.0), "seed": 2, "n_step": 1})
    assert todays_default_runs(first, str(tmp_path), 30.0) == {
        0: ("candidate fix", os.path.join(where, first["name"], "ours")),
        2: ("candidate held-out", os.path.join(held, first["name"], "ours"))}
    assert todays_default_run(first, 30.0)[0] == "candidate fix"
    assert todays_default_run(first, 30.0, seed=2)[0] == "candidate held-out"
    assert todays_default_runs(second, str(tmp_path), 30.0) == {}   # n_step differs
    text = todays_default_table(suite, str(tmp_path), 30.0)
    assert (f"| {first['name']} | {first['env']} | candidate fix, seed 0 | 1,000 | 95 / 3.5 | "
            "94 / 3.5 | yes | 1.0 (1k) | not recorded |") in text
    assert (f"| {first['name']} | {first['env']} | candidate held-out, seed 2 | 1,000 | "
            "70 / 3.5 | 70 / 3.5 | yes | 1.0 (1k) | not recorded |") in text
    assert f"| {second['name']} | {second['env']} | none with today's config |" in text
    assert ("seed 0 (a seed its settings were chosen on): SAT >= 90 (best policy) on 1 of "
            "the 1 specs with a run; seed 2 (held out): SAT >= 90 (best policy) on 0 of the 1 "
            "specs with a run") in text
    # seed 0 chose settings: the statistics over seeds wait for a second held-out seed
    assert f"| {first['name']} | 0, 2 |" not in text and "held-out seeds |" not in text
    held3 = open_candidate(str(tmp_path), "held-out-3", ["--seed", "3"], "why")
    _fake_pair(tmp_path / held3 / first["name"], ours_sat=[1.0], peer_sat=[1], best_sat=96,
               last_sat=96, config={**today, "seed": 3})
    text = todays_default_table(suite, str(tmp_path), 30.0)
    # over the two held-out seeds: the mean of 70 and 96 with its two-stage bootstrap
    # interval, which reaches from about one seed's value to the other's
    from unseen_specs import episode_sat

    assert episode_sat(os.path.join(held, first["name"], "ours"), "best").sum() == 70
    row = next(line for line in text.splitlines()
               if line.startswith(f"| {first['name']} | 2, 3 | 1k, 1k |"))
    mean, low, high = (float(v) for v in re.findall(r"(\d+) \[(\d+), (\d+)\]", row)[0])
    assert mean == 83 and 58 < low < 75 and 93 < high <= 100
    assert f"| {second['name']} | 2, 3 |" not in text           # one seed: no interval
    assert "settings were chosen on seeds 0, 1" in text
    # once the main run is today's too, it is the one named
    (tmp_path / first["name"] / "ours" / "config.json").write_text(json.dumps(today))
    assert todays_default_run(first, 30.0)[0] == "the default's run"


def test_todays_default_counts_a_share_of_the_episodes_scored_not_a_count(tmp_path):
    """93 satisfied of 200 episodes is 46.5%, short of 90, though 93 is a count above 90;
    95 of 100 is at 90; the "before and after" table of a candidate judges alike."""
    from unseen_specs import candidate_table, default_config, open_candidate, \
        todays_default_table

    suite = load_suite()
    first, second = suite[0], suite[1]
    _fake_pair(tmp_path / first["name"], ours_sat=[1.0], peer_sat=[1], best_sat=93,
               last_sat=93, config=default_config(first, 30.0), episodes=200)
    _fake_pair(tmp_path / second["name"], ours_sat=[1.0], peer_sat=[1], best_sat=95,
               last_sat=95, config=default_config(second, 30.0))
    text = todays_default_table(suite, str(tmp_path), 30.0)
    assert "SAT >= 90 (best policy) on 1 of the 2 specs with a run" in text
    where = open_candidate(str(tmp_path), "fix", ["--n-step", "3"], "why")
    _fake_pair(tmp_path / where / first["name"], ours_sat=[1.0], peer_sat=[1], best_sat=190,
               last_sat=190, config={**default_config(first, 30.0), "n_step": 3},
               episodes=200)
    compared = candidate_table(suite, str(tmp_path), "fix")
    assert "SAT >= 90 (best policy) on 0 (baseline) and 1 (fix)" in compared


def test_a_run_records_the_commit_and_the_uncommitted_code_it_started_on(tmp_path, capsys):
    """A candidate once trained on an uncommitted rule in the working tree while its flags
    said otherwise: spec.json now keeps the commit and the code files that differ from it."""
    import subprocess

    from unseen_specs import _warn_if_uncommitted, code_state

    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    git("config", "user.email", "t@example.org")
    git("config", "user.name", "t")
    (tmp_path / "agents").mkdir()
    (tmp_path / "agents" / "config.py").write_text("A = 1\n")
    (tmp_path / "notes.md").write_text("x\n")
    git("add", ".")
    git("commit", "-qm", "first")
    clean = code_state(tmp_path)
    assert len(clean["commit"]) == 40 and clean["uncommitted"] == []
    _warn_if_uncommitted(clean)
    assert capsys.readouterr().err == ""
    (tmp_path / "agents" / "config.py").write_text("A = 2\n")     # changed, not staged
    (tmp_path / "agents" / "new.py").write_text("B = 1\n")        # untracked
    (tmp_path / "notes.md").write_text("y\n")                     # outside the code: ignored
    dirty = code_state(tmp_path)
    assert dirty == {"commit": clean["commit"],
                     "uncommitted": ["agents/config.py", "agents/new.py"]}
    _warn_if_uncommitted(dirty)
    assert "uncommitted code (agents/config.py, agents/new.py)" in capsys.readouterr().err
    # not a repository: said, not raised
    bare = tmp_path.parent / f"{tmp_path.name}-bare"
    bare.mkdir()
    assert code_state(bare) == {"commit": "unknown", "uncommitted": []}


@pytest.fixture
def started(monkeypatch) -> list:
    """The argv of every process the benchmark starts, each done at once with status 0."""
    import unseen_specs

    commands = []

    class Done:
        returncode = 0

        def __init__(self, argv, **kwargs):
            commands.append(argv)

        def wait(self):
            return 0

    monkeypatch.setattr(unseen_specs.subprocess, "Popen", Done)
    return commands


@pytest.mark.parametrize("margin, flags", [(0.0, []), (0.05, ["--spec-margin", "0.05"])])
def test_the_peer_is_rewarded_with_the_semantics_and_margin_the_default_gives(
        tmp_path, monkeypatch, started, margin, flags):
    import unseen_specs

    monkeypatch.setattr(unseen_specs, "default_config", lambda entry, minutes: {
        "semantics": ["agm-unbounded", "sss"], "spec_margin": margin})
    entry = {"name": "s", "env": "hopper", "spec": "always[0,5](z > 0.8)"}
    unseen_specs.run_pair(entry, 1, 10, str(tmp_path / "s"), [0, 1])
    (peer,) = [argv for argv in started if any("peer_sbx.py" in a for a in argv)]
    after = peer[peer.index("--semantics"):peer.index("--episodes")]
    assert after == ["--semantics", "agm-unbounded", *flags]


def test_the_pairs_on_another_seed_run_both_learners_on_it_under_a_folder_of_their_own(
        tmp_path, started):
    """--seed N: both learners get --seed N, the pairs go to OUT/seed-N with a table of
    their own, and their ours runs count as today's default's on seed N; a --candidate
    names its seed in its flags, and a negative seed is refused before anything runs."""
    import unseen_specs
    from unseen_specs import (MINUTES, default_config, pair_seeds, seed_dir, table,
                              todays_default_runs, write_seed_tables)

    entry = {"name": "s", "env": "hopper", "spec": "always[0,5](z > 0.8)"}
    unseen_specs.run_pair(entry, 1, 10, str(tmp_path / "s"), [0, 1], seed=6)
    ours, peer = started[0], started[1]
    assert ours[ours.index("--seed") + 1] == "6" and peer[peer.index("--seed") + 1] == "6"
    started.clear()
    unseen_specs.run_pair(entry, 1, 10, str(tmp_path / "s"), [0, 1])
    assert "--seed" not in started[0] and started[1][started[1].index("--seed") + 1] == "0"

    out = tmp_path / "out"
    assert seed_dir(str(out), 0) == str(out) and pair_seeds(str(out)) == []
    assert seed_dir(str(out), 6) == str(out / "seed-6")
    suite = load_suite()
    first = suite[0]
    _fake_pair(out / "seed-6" / first["name"], ours_sat=[1.0], peer_sat=[1], best_sat=93,
               last_sat=91, config={**default_config(first, MINUTES), "seed": 6})
    (out / "seed-x").mkdir()                                        # not a seed: passed over
    assert pair_seeds(str(out)) == [6]
    assert todays_default_runs(first, str(out), MINUTES) == {
        6: ("the pair of seed 6", str(out / "seed-6" / first["name"] / "ours"))}
    text = table(suite, str(out), MINUTES, 100, seed=6)
    assert f"| {first['name']} | {first['env']} | ours (default preset, " in text
    assert "93 / 3.5 | 91 / 3.5 | yes |" in text and "--seed 6`" in text
    assert "1 of 8 specs run" in text and table(suite, str(out), MINUTES, 100) != text
    # the targets read off the seed: 93 and 91 are at 90, the peer's 40 and 30 not
    assert ("**The targets on seed 6** (held out: no setting was chosen on it). " in text
            and "Best policies: ours at SAT >= 90 on 1 of 1, the peer on 0; the peer there "
            "where ours is not: none. Last policies: ours at SAT >= 90 on 1 of 1" in text)
    # a spec where the peer satisfies and ours does not is named, best and last apart
    second = suite[1]
    _fake_pair(out / "seed-6" / second["name"], ours_sat=[1.0], peer_sat=[1], best_sat=89,
               last_sat=95, config={**default_config(second, MINUTES), "seed": 6},
               peer_final=(90, 12))
    text = table(suite, str(out), MINUTES, 100, seed=6)
    assert (f"Best policies: ours at SAT >= 90 on 1 of 2, the peer on 1; the peer there where "
            f"ours is not: {second['name']}. Last policies: ours at SAT >= 90 on 2 of 2, the "
            "peer on 0; the peer there where ours is not: none." in text)
    # a seed a setting was chosen on says so; a seed with no pair run yet has no targets
    from unseen_specs import read_ours, read_peer, targets_line
    where = out / "seed-6" / first["name"]
    line = targets_line({"x": (read_ours(str(where / "ours")), read_peer(str(where / "peer")))},
                        8, seed=5)
    assert line.startswith("**The targets on seed 5** (a seed settings were chosen on). "
                           "The targets: ")
    # SAT is a count of the episodes each policy was scored on, read from its own files: 93
    # of 200 is not 90%, 180 of 200 is, whatever the other learner was scored on
    on_200 = tmp_path / "on-200"
    _fake_pair(on_200, ours_sat=[1.0], peer_sat=[1], best_sat=93, last_sat=93,
               episodes=200, peer_final=(180, 179), peer_episodes=200)
    scored_on_200 = targets_line({"x": (read_ours(str(on_200 / "ours")),
                                        read_peer(str(on_200 / "peer")))}, 8, 6)
    assert ("Best policies: ours at SAT >= 90 on 0 of 1, the peer on 1; the peer there where "
            "ours is not: x. Last policies: ours at SAT >= 90 on 0 of 1, the peer on 0"
            in scored_on_200)
    assert "The targets" not in table(suite, str(tmp_path / "none"), MINUTES, 100, seed=7)
    write_seed_tables(suite, str(out), MINUTES, 100, docs=False)
    readme = (out / "seed-6" / "README.md").read_text()
    assert readme.startswith("# Specs no one tuned to, seed 6") and text in readme
    for argv, says in ((["--seed", "-1"], "--seed takes a seed >= 0"),
                       (["--seed", "6", "--candidate", "c", "--flags=--seed 6", "--why", "w"],
                        "a --candidate names its seed in --flags")):
        with pytest.raises(SystemExit, match=says):
            unseen_specs.main([*argv, "--out", str(tmp_path / "refused")])
    assert not (tmp_path / "refused").exists()


@pytest.mark.parametrize("margin", ["-0.1", "nan", "inf"])
def test_the_peer_refuses_a_bad_margin_before_it_starts(margin, tmp_path, capsys):
    import peer_sbx

    with pytest.raises(SystemExit):
        peer_sbx.main(["--env", "hopper", "--minutes", "1", "--out", str(tmp_path / "p"),
                       "--spec-margin", margin])
    assert "--spec-margin: a spec margin must be a finite number >= 0" in capsys.readouterr().err
    assert not (tmp_path / "p").exists()


def test_a_setting_is_set_beside_the_runs_whose_configs_differ_in_it_alone(
        tmp_path, monkeypatch):
    """A setting (a candidate's flags less its seed) tried on several seeds is read per spec
    beside the run of the same seed whose config differs from its own in the setting's
    fields alone: means with intervals, the probability of improvement, the count at SAT >=
    90, whether each pair ran at once, their env steps, the seeds settings were chosen on
    marked. Configs decide, not today's default, so the table stays when the default
    changes."""
    import unseen_specs
    from unseen_specs import (CHOSEN_ON_SEEDS, MINUTES, _setting_and_seed, default_config,
                              open_candidate, setting_fields, settings_table, tried_settings)

    assert _setting_and_seed(["--seed", "5", "--spec-margin", "0.05"]) == \
        (("--spec-margin", "0.05"), 5)
    assert _setting_and_seed(["--seed=4", "--n-step", "3"]) == (("--n-step", "3"), 4)
    assert _setting_and_seed(["--n-step", "3"]) == (("--n-step", "3"), None)
    suite = load_suite()
    first, second = suite[0], suite[1]
    assert setting_fields(first, ("--spec-margin", "0.05")) == {"spec_margin"}
    assert setting_fields(first, ("--steps", "1000000", "--n-step", "3")) == \
        {"total_steps", "n_step"}
    today = {**default_config(first, MINUTES), "spec_margin": 0.0}
    held = [s for s in range(3, 20) if s not in CHOSEN_ON_SEEDS][:2]
    chosen = CHOSEN_ON_SEEDS[0]

    def run(candidate, flags, entry, best, seed, config, date="2026-12-24 12:00"):
        where = open_candidate(str(tmp_path), candidate, flags, "why")
        _fake_pair(tmp_path / where / entry["name"], ours_sat=[1.0], peer_sat=[1],
                   best_sat=best, last_sat=best - 10, config={**config, "seed": seed})
        (tmp_path / where / entry["name"] / "spec.json").write_text(json.dumps(
            {"machine": "box", "date": date}))

    margin = {**today, "spec_margin": 0.05}
    a, b = held
    run(f"default-seed{a}", ["--seed", str(a)], first, 80, a, today, date="2026-12-20 10:00")
    run(f"default-seed{b}", ["--seed", str(b)], first, 60, b, today)
    run(f"default-seed{b}", ["--seed", str(b)], second, 95, b, today)
    run(f"margin-seed{a}", ["--seed", str(a), "--spec-margin", "0.05"], first, 90, a, margin)
    run(f"margin-seed{b}", ["--seed", str(b), "--spec-margin", "0.05"], first, 100, b, margin,
        date="2026-12-24 12:05")
    # on a seed a setting was chosen on: in, and marked
    run(f"default-seed{chosen}", ["--seed", str(chosen)], first, 20, chosen, today)
    run(f"margin-seed{chosen}", ["--seed", str(chosen), "--spec-margin", "0.05"], first, 30,
        chosen, margin)
    # its second spec's baseline differs in a field that is not the setting's: no pair
    run(f"margin-seed{b}", ["--seed", str(b), "--spec-margin", "0.05"], second, 40, b,
        {**margin, "n_step": 7})
    # a setting whose run's config equals its seed's baseline has nothing beside it
    run(f"same-seed{a}", ["--seed", str(a), "--n-step", str(today["n_step"])], second, 50, a,
        today)
    tried = tried_settings(str(tmp_path))
    assert {k: sorted(v) for k, v in tried.items()} == {
        ("--spec-margin", "0.05"): sorted([(f"margin-seed{a}", a), (f"margin-seed{b}", b),
                                           (f"margin-seed{chosen}", chosen)]),
        ("--n-step", str(today["n_step"])): [(f"same-seed{a}", a)]}
    order = [seed for _, seed in tried["--spec-margin", "0.05"]]     # (the candidates' order)
    text = settings_table(suite, str(tmp_path))
    row = next(line for line in text.splitlines() if line.startswith(f"| {first['name']} |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == ", ".join(f"{s}*" if s == chosen else str(s) for s in order)
    assert cells[2] == ", ".join("no" if s == a else "yes" for s in order)  # a's: days apart
    assert cells[3] == "1k / 1k, 1k / 1k, 1k / 1k"
    assert cells[4].startswith("73 [") and cells[5].startswith("53 [")
    assert cells[7].startswith("63 [") and cells[8].startswith("43 [")
    assert "in spec_margin alone" in text
    assert "Over the 3 (spec, seed) pairs: SAT >= 90 (best policy) in 2 (the setting) and 0 " \
        "(the baseline)." in text
    assert f"a setting of today's default was chosen on ({chosen})" in text
    assert f"| {second['name']} |" not in text and "--n-step" not in text
    # the default changes: the pairs stay
    monkeypatch.setattr(unseen_specs, "default_config", lambda entry, minutes: margin)
    assert settings_table(suite, str(tmp_path)) == text
    # nothing to set beside: no section
    for seed in (a, b, chosen):
        (tmp_path / "candidates" / f"default-seed{seed}" / "candidate.json").unlink()
    assert settings_table(suite, str(tmp_path)) == ""


def test_both_learners_over_the_held_out_seeds_with_intervals(tmp_path):
    """Seeds 6 and 7 are held out, seed 5 is not and stays out; the probability that ours
    beats the peer is the share of seed pairs (hand-counted: 93 and 85 against 40 and 90 wins
    3 of 4), and a (spec, seed) pair where only the peer reaches 90 is named."""
    from unseen_specs import MINUTES, held_out_pairs_table, peer_episode_sat, write_seed_tables

    out = tmp_path / "out"
    suite = load_suite()
    first, second = suite[0], suite[1]
    assert held_out_pairs_table(suite, str(out)) == ""
    for seed, ours, peer in ((5, 0, 100), (6, 93, 40), (7, 85, 90)):
        _fake_pair(out / f"seed-{seed}" / first["name"], ours_sat=[1.0], peer_sat=[1],
                   best_sat=ours, last_sat=ours, peer_final=(peer, peer))
    _fake_pair(out / "seed-6" / second["name"], ours_sat=[1.0], peer_sat=[1], best_sat=100,
               last_sat=100, peer_final=(100, 100))
    result = out / "seed-6" / second["name"] / "peer" / "result.json"
    kept = json.loads(result.read_text())
    del kept["final"]["best"]             # peer_sbx.py keeps no best policy when none was saved
    result.write_text(json.dumps(kept))
    assert peer_episode_sat(str(out / "seed-7" / first["name"] / "peer"), "best").sum() == 90
    assert peer_episode_sat(str(result.parent), "best") is None
    text = held_out_pairs_table(suite, str(out))
    row = next(line for line in text.splitlines() if line.startswith(f"| {first['name']} |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "6, 7"                                            # seed 5 left out
    assert cells[2].startswith("89 [") and cells[3].startswith("65 [")
    assert cells[4].startswith("0.75 [") and cells[7].startswith("0.75 [")
    second_row = next(line for line in text.splitlines()
                      if line.startswith(f"| {second['name']} |"))
    assert "| 100 [100, 100] | - | - | 100 [100, 100] | 100 [100, 100] | 0.50 [" in second_row
    assert ("Over the 3 (spec, held-out seed) pairs: the best policy at SAT >= 90 in 2 (ours) "
            f"and 1 (the peer); the peer's there where ours' is not: {first['name']} (seed 7)."
            in text)
    write_seed_tables(suite, str(out), MINUTES, 100, docs=False)      # a seed's own README
    assert "over the held-out seeds" not in (out / "seed-6" / "README.md").read_text()


def test_the_interval_footnote_names_the_episode_count_only_where_every_run_shares_it():
    """The tables' shared footnote says "each seed's 100 episodes" only when every run was
    scored on 100, and names both sides of the probability of improvement."""
    from intervals import LEVEL
    from unseen_specs import _intervals_prose

    same = _intervals_prose({100}, ("ours", "ours"), ("peer", "the peer"))
    assert f"with {LEVEL:.0%} two-stage" in same and "each seed's 100 episodes:" in same
    assert ("P(ours > peer) is the probability that a seed of ours scores above a seed of the "
            "peer" in same)
    mixed = _intervals_prose({100, 200}, ("setting", "the setting"), ("baseline", "the baseline"))
    assert "each seed's episodes:" in mixed and "100" not in mixed
    assert "P(setting > baseline)" in mixed
