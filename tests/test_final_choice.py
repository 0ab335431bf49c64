"""The final choice (``config.rescore_episodes``, ``BestPolicies.rescore``): at the end of
training the best actor and the last are scored again on the same fresh episodes, and the last
becomes the best only where it scores better by the best-policy rule; a best chosen at the
last evaluation, or put back there, is not rescored; the choice is kept through a checkpoint
and in policy/best/policy.json, and a later best clears it. On the toy point env, two seeds."""

from __future__ import annotations

import json
import os
import sys
import types

import jax
import numpy as np
import pytest

from agents.best import BestPolicies, final_choice
from agents.config import ConfigError, config_from
from agents.evaluate import evaluation_key, rescore_keys, selection_key
from jaxstl.atomic import write_json
from tests.test_rollback import TINY, _leaves, _result, _with_best, trained_runs
from tests.toy_env import register_point

register_point()
sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                "benchmarks"))

RESCORE = dict(TINY, rescore_episodes=4, rollback_band=0.0)   # two batches of eval_episodes=2


def _scripted_program(best: BestPolicies, sat_of_best: list, sat_of_last: list, calls: list):
    """A stand-in for the evaluation program: per seed, SAT ``sat_of_best[i]`` for the best
    actors (``best.params``, told apart by their values) and ``sat_of_last[i]`` for any other;
    the keys it was called with go into ``calls``."""
    kept = jax.tree.leaves(best.params[0])

    def program(actors, key):
        calls.append(np.asarray(key))
        leaves = [np.asarray(x)[0] for x in jax.tree.leaves(actors)]     # semantics 0
        every = {}
        for metric in ("MoS", "SAT", "DC"):
            rows = []
            for i in range(len(sat_of_best)):
                is_best = all(np.array_equal(a[i], b[i]) for a, b in zip(leaves, kept))
                sat = (sat_of_best if is_best else sat_of_last)[i]
                value = {"SAT": sat, "MoS": 0.1, "DC": 1.0}[metric]
                rows.append(np.full(2, value, np.float32))
            every[metric] = np.stack(rows)[None]      # [semantics, seed, episodes]
        return every, None

    return program


def _rescoring(trainer, runs, sat_of_best, sat_of_last, run_dir=None, step=400):
    """A BestPolicies whose best actors (the current ones plus one, kept at ``step``) and
    last actors score ``sat_of_best`` and ``sat_of_last`` per seed, and the program's calls."""
    best = _with_best(trainer, runs, [1.0, 1.0], step, run_dir)
    calls = []
    best.program = _scripted_program(best, sat_of_best, sat_of_last, calls)
    return best, calls


@pytest.fixture(scope="module")
def trained():
    return trained_runs(RESCORE)


@pytest.mark.parametrize("best, last, replaced", [
    ({"SAT": 0.8, "MoS": 0.3, "DC": 1.0}, {"SAT": 0.9, "MoS": 0.1, "DC": 0.5}, True),
    ({"SAT": 0.9, "MoS": 0.1, "DC": 0.5}, {"SAT": 0.8, "MoS": 0.3, "DC": 9.0}, False),
    # at equal SAT: MoS within the band ties, and the larger DC wins; the same DC keeps the best
    ({"SAT": 1.0, "MoS": 1.00, "DC": 1.0}, {"SAT": 1.0, "MoS": 0.99, "DC": 2.0}, True),
    ({"SAT": 1.0, "MoS": 1.00, "DC": 1.0}, {"SAT": 1.0, "MoS": 1.00, "DC": 1.0}, False),
    # ... and MoS beyond the band decides either way
    ({"SAT": 1.0, "MoS": 1.00, "DC": 1.0}, {"SAT": 1.0, "MoS": 1.10, "DC": 0.1}, True),
    ({"SAT": 1.0, "MoS": 1.00, "DC": 1.0}, {"SAT": 1.0, "MoS": 0.90, "DC": 9.0}, False),
])
def test_the_last_replaces_the_best_only_where_it_scores_better(best, last, replaced):
    assert final_choice(best, last, 0.02) is replaced


def test_a_better_last_becomes_the_best_and_a_worse_one_does_not(trained, tmp_path):
    trainer, runs = trained
    run_dir = str(tmp_path / "run")
    os.makedirs(run_dir)
    write_json(os.path.join(run_dir, "config.json"), trainer.config.to_dict())
    # seed 0: the best scores 50% on the fresh episodes, the last 100%; seed 1 the reverse
    best, calls = _rescoring(trainer, runs, [0.5, 1.0], [1.0, 0.5], run_dir)
    kept_before = [np.array(x) for x in jax.tree.leaves(best.params[0])]
    at_end = [[_result(0.9), _result(0.9)]]
    said = best.rescore(runs, at_end, 800)
    assert len(said) == 2 and "the last is kept" in said[0] and "the best is kept" in said[1]
    assert said[0].startswith("sss/seed0: the final choice, on 4 fresh episodes: the best "
                              "(at 400 env steps) SAT 50%, the last (at 800) 100%")
    # two batches of the program's 2 episodes for each of the two actors, on the final
    # choice's own keys, which are neither the selection's nor the reported evaluation's
    assert len(calls) == 4
    want = [np.asarray(k) for k in rescore_keys(trainer.config.seed, 2)]
    for got, expected in zip(calls, want + want):
        np.testing.assert_array_equal(got, expected)
    others = [selection_key(trainer.config.seed), evaluation_key(0)]
    assert not any(np.array_equal(k, np.asarray(o)) for k in want for o in others)
    assert not np.array_equal(want[0], want[1])
    # seed 0's best is now its last actor, chosen at 800 on the evaluation at the end;
    # seed 1 keeps its best
    last = jax.device_get(runs[0].learner.actor_params)
    for got, want_leaf in zip(_leaves(best.params[0], 0), _leaves(last, 0)):
        np.testing.assert_array_equal(got, want_leaf)
    for got, was in zip(_leaves(best.params[0], 1), [x[1] for x in kept_before]):
        np.testing.assert_array_equal(got, was)
    assert best.best[0][0][1:] == (800, at_end[0][0]) and best.best[0][1][1] == 400
    records = best.rescored[0]
    assert [r["kept"] for r in records] == ["last", "best"]
    assert records[0]["episodes"] == 4 and records[0]["best"]["env_steps"] == 400
    assert records[0]["best"]["SAT"] == 0.5 and records[0]["last"]["SAT"] == 1.0
    with open(os.path.join(run_dir, "policy", "best", "policy.json")) as fh:
        meta = json.load(fh)
    assert meta["chosen"]["sss/seed0"]["rescored"]["kept"] == "last"
    assert meta["chosen"]["sss/seed0"]["env_steps"] == 800
    assert meta["chosen"]["sss/seed1"]["rescored"]["kept"] == "best"
    assert "scored again on 4 fresh episodes" in meta["criterion"]
    # through a checkpoint, an old checkpoint's entries (no record), and policy.json
    again = BestPolicies(trainer, run_dir)
    again.restore(best.host_state(), best.params)
    assert again.rescored == best.rescored
    old = BestPolicies(trainer, run_dir)
    old.restore([[entry[:4] for entry in best.host_state()[0]]], best.params)
    assert old.rescored == [[None, None]]
    written = BestPolicies(trainer, run_dir)
    written.load_written()
    assert written.rescored == best.rescored


def test_a_best_chosen_or_put_back_at_the_end_or_the_choice_off_rescores_nothing(
        trained):
    trainer, runs = trained
    best, calls = _rescoring(trainer, runs, [0.0, 0.0], [1.0, 1.0])
    best.best[0][0] = (0.1, 800, _result(1.0))        # chosen at the last evaluation
    best.rolled_back[0][1] = [800]                     # put back at the last evaluation
    assert best.rescore(runs, [[_result(1.0), _result(1.0)]], 800) == [] and calls == []
    assert best.rescored == [[None, None]]
    off = types.SimpleNamespace(config=trainer.config.replace(rescore_episodes=0))
    quiet, calls = _rescoring(off, runs, [0.0, 0.0], [1.0, 1.0])
    assert quiet.rescore(runs, [[_result(1.0), _result(1.0)]], 800) == [] and calls == []


def test_a_later_best_clears_the_record_of_a_final_choice(trained, monkeypatch):
    """A run resumed after its end trains on: a best chosen afterwards was not the final
    choice's, and policy.json must not say it was."""
    trainer, runs = trained
    best, _ = _rescoring(trainer, runs, [0.5, 0.5], [1.0, 1.0])
    best.rescore(runs, [[_result(0.9), _result(0.9)]], 800)
    assert [r["kept"] for r in best.rescored[0]] == ["last", "last"]
    real = best.program

    def better(actors, key):                 # every evaluation now scores 100% on seed 0
        every, extra = real(actors, key)
        every["SAT"] = every["SAT"].copy()
        every["SAT"][0, 0] = 1.0
        every["SAT"][0, 1] = 0.0
        return every, extra

    best.program = better
    best.best[0][0] = (0.1, 800, _result(0.5))
    best.evaluate(runs, 1200)
    assert best.rescored[0][0] is None and best.rescored[0][1]["kept"] == "last"


@pytest.mark.parametrize("episodes, words", [(3, "multiple of eval_episodes"),
                                             (-2, "non-negative"), (True, "non-negative"),
                                             (4, "eval_every")])
def test_a_bad_rescore_episodes_is_refused_naming_it(episodes, words):
    extra = {"eval_every": 0, "rollback_band": 0.0} if words == "eval_every" else {}
    with pytest.raises(ConfigError, match=f"rescore_episodes.*{words}"):
        config_from("quick", "point", **{**TINY, "rescore_episodes": episodes, **extra})


@pytest.mark.parametrize("keep_last", [False, True])
def test_training_ends_with_the_final_choice_on_the_real_program(trained, tmp_path,
                                                                 monkeypatch, keep_last):
    """Through ``agents.train.train`` and the evaluation program itself: with the first
    evaluation (800 env steps) made the best whatever the later ones score, the run's end
    scores it and the last actor again on 4 episodes and keeps what the rule says (scripted
    here; the rule is tested above); policy.json says which, and a kept last is the last
    policy."""
    from agents.policies import load_policy
    from agents.train import train

    trainer, _ = trained
    monkeypatch.setattr("agents.best.choose_best",
                        lambda incumbent, top, candidate, band:
                        (incumbent is None, candidate["MoS"] if incumbent is None else top))
    monkeypatch.setattr("agents.best.final_choice", lambda best, last, band: keep_last)
    config = trainer.config.replace(total_steps=1600)
    run_dir = str(tmp_path / "run")
    train(config, run_dir, progress=False, trainer=trainer)
    _, meta, best = load_policy(run_dir, which="best")
    _, _, last = load_policy(run_dir, which="last")
    for i in (0, 1):
        chosen = meta["chosen"][f"sss/seed{i}"]
        record = chosen["rescored"]
        assert record["episodes"] == 4 and record["kept"] == ("last" if keep_last else "best")
        assert record["best"]["env_steps"] == 800 and record["last"]["env_steps"] == 1600
        assert 0.0 <= record["best"]["SAT"] <= 1.0 and np.isfinite(record["last"]["MoS"])
        assert chosen["env_steps"] == (1600 if keep_last else 800)
        same = all(np.array_equal(np.asarray(a)[i], np.asarray(b)[i])
                   for a, b in zip(jax.tree.leaves(best["sss"]), jax.tree.leaves(last["sss"])))
        assert same == keep_last
    # benchmarks/final_choice.py replays the choice from the saved policies: the same
    # program on the same episodes scores them as the run did (a run-equivalence)
    import final_choice as replayed
    from agents.evaluate import evaluate

    for which in ("best", "last"):
        evaluate(run_dir, episodes=4, which=which, random_baseline=False)
    records = replayed.replay(run_dir, 4)
    assert [r["label"] for r in records] == ["sss/seed0", "sss/seed1"]
    for r in records:
        assert r["same_actor"] == keep_last
        assert r["best"]["reported"]["episodes"] == 4
        if not keep_last:
            record = meta["chosen"][r["label"]]["rescored"]
            for which in ("best", "last"):
                for metric in ("SAT", "MoS", "DC"):
                    assert r[which]["rescored"][metric] == pytest.approx(
                        record[which][metric], rel=1e-6, abs=1e-7), (which, metric)
        else:
            assert r["same_actor"] and r["kept"] == "best"


def _replayed(run, kept, best_sat, last_sat, same=False, seed=5) -> dict:
    """A replay record, as benchmarks/final_choice.py writes it, of reported SATs of 100."""
    return {"run": f"results/unseen-specs/candidates/{run}/ours", "label": f"sss/seed{seed}",
            "env": "hopper", "seed": seed, "episodes": 30, "same_actor": same, "kept": kept,
            "best": {"env_steps": 70000, "rescored": {"SAT": 0.8, "MoS": 0.1, "DC": 1.0},
                     "reported": {"SAT": best_sat, "episodes": 100}},
            "last": {"env_steps": 345000, "rescored": {"SAT": 0.9, "MoS": 0.1, "DC": 1.0},
                     "reported": {"SAT": last_sat, "episodes": 100}}}


def test_the_replays_report_counts_what_the_choice_changed():
    import final_choice as replayed

    records = [_replayed("margin-seed5/halfcheetah-level", "last", 86, 98),
               _replayed("margin-seed4/hopper-gentle", "last", 95, 80),
               _replayed("default-seed5/hopper-gentle", "best", 99, 2),
               _replayed("default-seed5/ant-reach", "best", 37, 37, same=True)]
    text = replayed.report(records)
    assert "4 runs, 3 with a choice to make" in text
    assert "kept the last in 2: its reported SAT higher than the best's in 1, lower in 1" in text
    # at SAT >= 90: 86, 95, 99 -> 2 by the rule alone; 98, 80, 99 -> 2 with the choice
    assert "2 with the best-policy rule alone, 2 with the final choice" in text
    assert "moved by -1.5 [" in text                        # (+12 - 15) / 2
    row = [line for line in text.splitlines() if "| halfcheetah-level |" in line][0]
    assert "| margin-seed5 | 5 | 70,000 | 345,000 | 80% / 90% | last | 86 / 98 / **98** |" \
        in row
    assert "the same actor" in [line for line in text.splitlines() if "| ant-reach |" in line][0]
