"""The guard against late collapse (``config.rollback_band``, ``BestPolicies.roll_back``): an
actor whose evaluation fell below its best policy's SAT by more than the band gets the best
actor back and a fresh actor optimiser, the other seeds and the critic untouched; a fall
within the band, or the evaluation that chose the best, changes nothing; the rollbacks are
kept in the checkpoint's host state and in policy/best/policy.json, and a last policy rolled
back at its last evaluation is not reported as fallen. On the toy point env, two seeds."""

from __future__ import annotations

import json
import os
import types

import jax
import numpy as np
import pytest

from agents.best import BestPolicies, last_below_best
from agents.config import ConfigError, config_from
from jaxstl.atomic import write_json
from tests.toy_env import register_point

register_point()

TINY = dict(semantics="sss", seeds=2, total_steps=800, learning_starts=400, log_every=400,
            num_envs=4, updates_per_step=1, hidden_sizes=(16, 16), batch_size=32,
            episode_length=30, buffer_size=2000, checkpoint_every=400, eval_every=400,
            eval_episodes=2, rollback_band=0.2)


def trained_runs(fields: dict) -> tuple:
    """A tiny trainer of the point env's ``fields`` and its runs after one training chunk
    (the actors have moved, Adam's moments are not zero)."""
    from agents.train import prepare

    trainer = prepare(config_from("quick", "point", **fields))
    runs = trainer.init()
    runs, _ = trainer.chunk(runs, False, 0)
    runs, _ = trainer.chunk(runs, True, 400)
    return trainer, runs


@pytest.fixture(scope="module")
def trained():
    return trained_runs(TINY)


def _result(sat: float) -> dict:
    return {"SAT": sat, "MoS": 0.1, "DC": 1.0}


def _with_best(trainer, runs, sats: list, step: int = 400, run_dir=None) -> BestPolicies:
    """A BestPolicies whose best actors (kept at ``step``, at SAT rates ``sats`` per seed)
    are the current actors plus one, so that a rollback is seen in every parameter."""
    best = BestPolicies(trainer, run_dir)
    best.params = [jax.tree.map(lambda x: np.asarray(x) + 1.0,
                                jax.device_get(runs[0].learner.actor_params))]
    best.best = [[(0.1, step, _result(sat)) for sat in sats]]
    return best


def _leaves(tree, seed: int) -> list:
    return [np.asarray(x[seed]) for x in jax.tree.leaves(tree)]


def test_a_fall_beyond_the_band_puts_that_seeds_actor_back_and_resets_its_optimiser(trained):
    trainer, runs = trained
    best = _with_best(trainer, runs, [1.0, 1.0])
    # seed 0 fell by 0.5 (beyond the band 0.2); seed 1 by 0.1 (within)
    after, said = best.roll_back(runs, [[_result(0.5), _result(0.9)]], 800)
    assert len(said) == 1 and said[0].startswith("sss/seed0: SAT 50% at 800 env steps")
    before, now = runs[0].learner, after[0].learner
    for kept, got in zip(_leaves(best.params[0], 0), _leaves(now.actor_params, 0)):
        np.testing.assert_array_equal(got, kept)
    for was, got in zip(_leaves(before.actor_params, 1), _leaves(now.actor_params, 1)):
        np.testing.assert_array_equal(got, was)            # seed 1 kept its own actor
    fresh = trainer.nets.actor_opt.init(
        jax.tree.map(lambda x: x[0], before.actor_params)["params"])
    for want, got in zip(jax.tree.leaves(fresh), _leaves(now.actor_opt_state, 0)):
        np.testing.assert_array_equal(got, np.asarray(want))
    moved = [np.abs(np.asarray(x)).max() for x in _leaves(before.actor_opt_state, 0)]
    assert max(moved) > 0                                   # the reset changed something
    for was, got in zip(_leaves(before.actor_opt_state, 1), _leaves(now.actor_opt_state, 1)):
        np.testing.assert_array_equal(got, was)
    for was, got in zip(jax.tree.leaves(before.critic_params),
                        jax.tree.leaves(now.critic_params)):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(was))
    assert best.rolled_back == [[[800], []]]
    assert best.host_state()[0][0][3] == [800] and best.host_state()[0][1][3] == []


def test_nothing_rolls_back_within_the_band_at_the_best_itself_or_with_the_guard_off(trained):
    trainer, runs = trained
    best = _with_best(trainer, runs, [1.0, 0.9])
    # seed 0: exactly the band below (not more); seed 1: the evaluation that chose its best
    best.best[0][1] = (0.1, 800, _result(0.9))
    same, said = best.roll_back(runs, [[_result(0.8), _result(0.0)]], 800)
    assert said == [] and best.rolled_back == [[[], []]]
    for was, got in zip(jax.tree.leaves(runs[0].learner), jax.tree.leaves(same[0].learner)):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(was))
    guard_off = types.SimpleNamespace(config=trainer.config.replace(rollback_band=0.0))
    off = _with_best(guard_off, runs, [1.0, 1.0])
    assert off.roll_back(runs, [[_result(0.0), _result(0.0)]], 800) == (runs, [])


def test_a_fall_of_exactly_the_band_in_float32_episodes_is_not_beyond_it(trained):
    """SAT rates come as float32 means of 10 episodes: 2 of 10 is 0.2 + 3e-9, and a fall
    from it to 0 is the band itself, not more (the first rollback-seed2 run rolled back at
    50k env steps from a best of 2 in 10 for that reason); 3 of 10 to 0 is beyond it."""
    trainer, runs = trained
    two, three = (float(np.mean(np.float32([1.0] * k + [0.0] * (10 - k)))) for k in (2, 3))
    assert two - 0.0 > 0.2                                # the rounding the guard allows for
    best = _with_best(trainer, runs, [two, three])
    _, said = best.roll_back(runs, [[_result(0.0), _result(0.0)]], 800)
    assert len(said) == 1 and said[0].startswith("sss/seed1: ")


def test_rollbacks_are_kept_through_a_checkpoint_and_in_the_best_policys_file(trained,
                                                                                tmp_path):
    trainer, runs = trained
    run_dir = str(tmp_path / "run")
    os.makedirs(run_dir)
    write_json(os.path.join(run_dir, "config.json"), trainer.config.to_dict())
    best = _with_best(trainer, runs, [1.0, 1.0], run_dir=run_dir)
    best.roll_back(runs, [[_result(1.0), _result(0.3)]], 800)
    with open(os.path.join(run_dir, "policy", "best", "policy.json")) as fh:
        chosen = json.load(fh)["chosen"]
    assert chosen["sss/seed1"]["rolled_back_at"] == [800]
    assert "rolled_back_at" not in chosen["sss/seed0"]
    again = BestPolicies(trainer, run_dir)
    again.restore(best.host_state(), best.params)
    assert again.rolled_back == [[[], [800]]]
    old = BestPolicies(trainer, run_dir)              # a checkpoint from before rollbacks
    old.restore([[entry[:3] for entry in best.host_state()[0]]], best.params)
    assert old.rolled_back == [[[], []]] and old.best == again.best
    written = BestPolicies(trainer, run_dir)
    written.load_written()
    assert written.rolled_back == [[[], [800]]]


def test_a_last_policy_rolled_back_at_its_last_evaluation_is_not_reported(tmp_path):
    from tests.test_last_holds import _run_dir

    run = _run_dir(tmp_path, {"sss/seed0": (20000, 1.0)},
                   [(20000, "sss", 0, 1.0), (30000, "sss", 0, 0.4)])
    assert len(last_below_best(run)) == 1                 # fallen, not rolled back
    path = os.path.join(run, "policy", "best", "policy.json")
    with open(path) as fh:
        meta = json.load(fh)
    meta["chosen"]["sss/seed0"]["rolled_back_at"] = [30000]
    with open(path, "w") as fh:
        json.dump(meta, fh)
    assert last_below_best(run) == []


@pytest.mark.parametrize("band, words", [(-0.1, "must lie in"), (1.0, "must lie in"),
                                         (True, "must lie in"), (0.2, "eval_every")])
def test_a_bad_rollback_band_is_refused_naming_it(band, words):
    extra = {"eval_every": 0} if words == "eval_every" else {}
    with pytest.raises(ConfigError, match=f"rollback_band.*{words}"):
        config_from("quick", "point", **{**TINY, "rollback_band": band, **extra})


def test_training_rolls_a_collapsed_actor_back_and_saves_the_best_as_its_last(trained,
                                                                               tmp_path,
                                                                               monkeypatch):
    """Through ``agents.train.train``: evaluations made to read SAT 100% at 800 env steps
    (the first, the best) and 0% after (a collapse) put both seeds' actors back at 1200, the
    run goes on from them (the chunk program takes the rolled-back state), they are put back
    again at 1600, and its last policy is the best one."""
    from agents.policies import load_policy
    from agents.train import train

    trainer, _ = trained
    real = BestPolicies.evaluate

    def scripted(self, runs, env_steps):
        out = real(self, runs, env_steps)
        sat = 1.0 if env_steps <= 800 else 0.0
        for s, per_seed in enumerate(out):
            for i, result in enumerate(per_seed):
                result["SAT"] = sat
                if env_steps <= 800:
                    top, step, chosen = self.best[s][i]
                    self.best[s][i] = (top, step, {**chosen, "SAT": sat})
        return out

    monkeypatch.setattr(BestPolicies, "evaluate", scripted)
    # the first evaluation is the best one, whatever the later ones score
    monkeypatch.setattr("agents.best.choose_best",
                        lambda incumbent, top, candidate, band:
                        (incumbent is None, candidate["MoS"] if incumbent is None else top))
    run_dir = str(tmp_path / "run")
    config = trainer.config.replace(total_steps=1600)
    train(config, run_dir, progress=False, trainer=trainer)
    _, meta, best = load_policy(run_dir, which="best")
    assert meta["env_steps"] == 800
    assert [meta["chosen"][f"sss/seed{i}"]["rolled_back_at"] for i in (0, 1)] == \
        [[1200, 1600], [1200, 1600]]
    _, _, last = load_policy(run_dir, which="last")
    for want, got in zip(jax.tree.leaves(best["sss"]), jax.tree.leaves(last["sss"])):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    assert last_below_best(run_dir) == []
