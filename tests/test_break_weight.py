"""Breaks of the safety part weighted in the reward (``jaxstl.break_weighted``,
``SACConfig.safety_break_weight``): the classical robustness of a weighted formula is the
formula's where it is >= 0 and ``weight`` times it where it is negative, at every step of any
formula (negations and implications' premises included), so that a sound semantics keeps
every sign; hand-checked values; the reward's safety part alone is weighted, while SAT, a
termination and the evaluations read the spec as written; bad weights are refused naming the
culprit, and a reward without a safety part to weight is refused naming the formula."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxstl
from agents.config import ConfigError, config_from, describe_training
from envs.specs import break_weighted_safety, resolve_spec
from tests.strategies import formulas, traces
from tests.test_margin import SINKING, _episode, _height, _Sinking, paired_sinking_steps
from tests.toy_env import POINT_SAFETY, POINT_SPEC, register_point

register_point()

WEIGHTS = [0.5, 1.0, 3.0, 10.0, 100.0]


@settings(max_examples=150, deadline=None)
@given(phi=formulas(max_leaves=5), sig=traces(8), weight=st.sampled_from(WEIGHTS))
def test_a_weighted_formula_scales_the_negative_side_of_classical_robustness(phi, sig, weight):
    # against the formula as it was: the map r -> (r if r >= 0 else w r) is increasing, so it
    # commutes with min, max and every window; a transform blind to negations (weighting
    # each predicate's negative side alone) fails under `not` and in a premise
    rho = np.asarray(jaxstl.robustness(phi, sig, "classical"), np.float64)
    got = np.asarray(jaxstl.robustness(jaxstl.break_weighted(phi, weight), sig, "classical"),
                     np.float64)
    finite = np.isfinite(rho)
    np.testing.assert_array_equal(got[~finite], rho[~finite])
    want = np.where(rho >= 0, rho, weight * rho)[finite]
    np.testing.assert_allclose(got[finite], want, atol=1e-5 * max(1.0, weight), rtol=1e-5)


@settings(max_examples=100, deadline=None)
@given(phi=formulas(max_leaves=4, a_zero=True), sig=traces(8),
       weight=st.sampled_from([3.0, 100.0]))
def test_a_sound_semantics_keeps_every_sign_under_the_weight(phi, sig, weight):
    # what makes the weighted reward safe to train on: agm-unbounded's sign is classical's
    # (it is sound), and classical's sign is the weighted formula's
    rho = np.asarray(jaxstl.robustness(phi, sig, "classical"), np.float64)
    got = np.asarray(jaxstl.robustness(jaxstl.break_weighted(phi, weight), sig,
                                       "agm-unbounded"), np.float64)
    clear = np.isfinite(rho) & (np.abs(rho) > 1e-4)
    np.testing.assert_array_equal(np.sign(got[clear]), np.sign(rho[clear]))


SIG = {"z": np.array([0.5, 0.97, 1.2], np.float32), "v": np.array([0.0, 1.0, 2.0], np.float32)}


@pytest.mark.parametrize("text, weight, want", [
    ("z < 1", 10.0, [0.5, 0.03, -2.0]),                      # 1 - z, its break x10
    ("not (z < 1)", 10.0, [-5.0, -0.3, 0.2]),               # z - 1: the mirrored side
    ("(v > 0.5) implies (z < 1)", 4.0, [0.5, 0.03, -0.8]),  # max(0.5 - v, 1 - z)
    ("always[0,2](z >= 0.6)", 4.0, [-0.4, 0.37, 0.6]),      # min z - 0.6 over what is left
    ("z < 1", 0.5, [0.5, 0.03, -0.1]),                      # a weight below 1 softens it
])
def test_hand_computed_weighted_robustness(text, weight, want):
    got = jaxstl.robustness(jaxstl.break_weighted(text, weight), SIG, "classical")
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_the_weighted_predicate_reads_as_written_and_weight_1_is_the_formula_itself():
    assert str(jaxstl.break_weighted("z < 1", 10.0)) == \
        "(((5.5 * (1.0 - z)) - (4.5 * abs((1.0 - z)))) > 0.0)"
    assert str(jaxstl.break_weighted("not (x >= 2)", 3.0)) == \
        "(not (((2.0 * (x - 2.0)) + (1.0 * abs((x - 2.0)))) >= 0.0))"
    phi = jaxstl.parse("eventually[0,4](v > 1)")
    assert jaxstl.break_weighted(phi, 1) is phi
    # the printed formula parses back to itself (run directories keep formulas as text)
    weighted = jaxstl.break_weighted("always[0,3](abs(a) <= 0.4)", 7.0)
    assert jaxstl.parse(str(weighted)) == weighted


@pytest.mark.parametrize("weight", [0, -1.0, math.nan, math.inf, 2e6, True, "10", None])
def test_a_weight_outside_its_range_is_refused(weight):
    with pytest.raises(ValueError, match="break weight must be a number in"):
        jaxstl.break_weighted("z < 1", weight)


SPEC = "eventually[0,5](v > 1) and always[0,5](z > 0.8)"


def test_resolve_spec_weights_the_rewards_safety_part_alone_after_the_margin():
    resolved = resolve_spec("hopper", "agm-unbounded", SPEC, margin=0.1, safety_break_weight=10)
    tight = jaxstl.tightened(SPEC, 0.1)
    goal, safe = tight.children()
    assert resolved.formula.children() == (goal, jaxstl.break_weighted(safe, 10))
    assert resolved.safety == safe                 # SAT and a termination: by its sign alone
    assert resolve_spec("hopper", "agm-unbounded", SPEC).formula == jaxstl.parse(SPEC)


def test_a_spec_that_is_all_safety_is_weighted_whole():
    phi = jaxstl.parse("always[0,5](z > 0.8)")
    assert break_weighted_safety(phi, 3.0) == jaxstl.break_weighted(phi, 3.0)


@pytest.mark.parametrize("spec", ["eventually[0,5](v > 1)",
                                  "eventually[0,5](v > 1 and always[0,2](z > 0.8))"])
def test_a_reward_without_a_top_level_always_part_is_refused_naming_it(spec):
    with pytest.raises(ValueError, match=r"no top-level always part"):
        resolve_spec("hopper", "agm-unbounded", spec, safety_break_weight=10)


def test_the_papers_as_coded_spec_has_no_safety_part_to_weight():
    # its code trained on eventually(live and always(safe)): the safety part is inside
    from envs.specs import get_spec
    with pytest.raises(ValueError, match=r"no top-level always part"):
        resolve_spec("hopper", "sss", spec_form="as-coded", bench=get_spec("hopper"),
                     safety_break_weight=10)


def test_a_bad_weight_is_refused_before_the_spec_is_looked_at():
    with pytest.raises(ValueError, match="break weight must be a number in"):
        resolve_spec("hopper", "sss", "eventually[0,5](v > 1)", safety_break_weight=-2)


@pytest.mark.parametrize("weight", [0.0, -1.0, math.nan, math.inf, True, "3"])
def test_a_bad_safety_break_weight_is_refused_naming_the_field(weight):
    with pytest.raises(ConfigError, match="safety_break_weight"):
        config_from("quick", "point", safety_break_weight=weight)


def test_the_training_env_reads_the_weighted_reward_and_the_evaluation_the_written_spec(
        monkeypatch):
    import envs
    from agents import evaluate
    from agents.evaluate import scored_formula
    from agents.program import Trainer

    config = config_from("quick", "point", semantics="classical", seeds=1, num_envs=2,
                         hidden_sizes=(8, 8), safety_break_weight=5.0, episode_length=7)
    env = Trainer(config).envs[0].env        # the batched env's one env
    goal, safe = jaxstl.parse(POINT_SPEC).children()
    assert env.monitor.formula.children() == (goal, jaxstl.break_weighted(safe, 5.0))
    assert env.safety_monitor.formula == jaxstl.parse(POINT_SAFETY)
    assert scored_formula(config, "classical") == env.monitor.formula
    assert "safety breaks weighted 5x in the reward" in describe_training(config)

    made = []
    real_make = envs.make

    def recording_make(*args, **kwargs):
        made.append(kwargs)
        return real_make(*args, **kwargs)

    monkeypatch.setattr(envs, "make", recording_make)
    evaluate.rollout_program(config, "classical", 2, 7)
    assert [kwargs.get("safety_break_weight", 1.0) for kwargs in made] == [1.0]


@pytest.mark.parametrize("monitor", ["host", "jax"])
def test_the_gym_reward_weights_the_break_and_reports_the_safety_part_as_written(monitor):
    from envs.gym import STLReward

    env = STLReward(_Sinking(), spec=SINKING, signals=_height, semantics="classical",
                    monitor=monitor, safety_break_weight=4.0)
    rows = _episode(env)
    # z after step t is 1 - t/8; the always part's online robustness is the newest z - 0.5,
    # its breaks (from t = 5) counted 4 times in the reward and once in stl_safety
    for t, (reward, safety, _, _) in enumerate(rows):
        assert safety == pytest.approx(0.5 - t / 8)
        if reward is not None:
            r = 0.5 - t / 8
            assert reward == pytest.approx(r if r >= 0 else 4 * r)
    assert rows[-1][3]["stl_episode"]["sat"] == 0.0
    assert env.formula == jaxstl.break_weighted(SINKING, 4.0)
    assert env.safety_formula == jaxstl.parse(SINKING)


def test_the_vector_wrapper_and_the_gym_ids_hand_the_weight_on():
    import gymnasium

    import envs                                  # registers the jaxstl/<Env>-v5 ids

    for (plain, plain_info), (heavy, heavy_info) in paired_sinking_steps(
            7, safety_break_weight=3.0):
        np.testing.assert_allclose(heavy, np.where(plain >= 0, plain, 3 * plain), atol=1e-6)
        np.testing.assert_array_equal(heavy_info["stl_safety"], plain_info["stl_safety"])
    spec = "always[0,5](z > 0.8)"
    env = gymnasium.make(envs.GYM_IDS["hopper"], spec=spec, semantics="classical",
                         safety_break_weight=2.0)
    assert env.get_wrapper_attr("formula") == jaxstl.break_weighted(spec, 2.0)
    env.close()
