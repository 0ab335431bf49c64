"""Training with room to spare (``jaxstl.tightened``, ``SACConfig.spec_margin``): a tightened
spec's classical robustness is the spec's less the margin, at every step of any formula
(negations and implications' premises included); the threshold moves to the strict side,
hand-checked; a training env's reward and safety part read the tightened spec while the
evaluations score the spec as written; bad margins are refused naming the culprit."""

from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxstl
from agents.config import ConfigError, config_from, describe_training
from envs.specs import get_spec, resolve_spec
from tests.strategies import formulas, traces
from tests.toy_env import POINT_SPEC, register_point

register_point()


@settings(max_examples=150, deadline=None)
@given(phi=formulas(max_leaves=5), sig=traces(8),
       margin=st.sampled_from([0.0, 0.05, 0.3, 1.0, -0.2]))
def test_tightened_lowers_classical_robustness_by_the_margin_everywhere(phi, sig, margin):
    # the property that makes the transform a margin, against the formula as it was: min, max
    # and every window commute with the shift, and a negation flips which way a predicate
    # must move (a transform that shifted every threshold one way fails on `not`)
    rho = np.asarray(jaxstl.robustness(phi, sig, "classical"), np.float64)
    got = np.asarray(jaxstl.robustness(jaxstl.tightened(phi, margin), sig, "classical"),
                     np.float64)
    finite = np.isfinite(rho)
    np.testing.assert_array_equal(got[~finite], rho[~finite])
    np.testing.assert_allclose(got[finite], rho[finite] - margin, atol=2e-6)


@pytest.mark.parametrize("text, margin, want", [
    ("z < 1", 0.05, "(z < 0.95)"),
    ("v > 0.5", 0.05, "(v > 0.55)"),
    ("abs(a) <= 0.4", 0.05, "(abs(a) <= 0.35)"),
    ("not (x > 1)", 0.1, "(not (x > 0.9))"),
    ("(a > 0) implies (b < 2)", 0.5, "((a > -0.5) implies (b < 1.5))"),
    ("x > y", 0.25, "(x > (y + 0.25))"),
    ("x < y", 0.25, "(x < (y - 0.25))"),
    ("eventually[0,50](x > 2) and always[0,10]((z > 0.2) and (z < 1))", 0.05,
     "((eventually[0,50] (x > 2.05)) and (always[0,10] ((z > 0.25) and (z < 0.95))))"),
    ("v > 1", 0.0, "(v > 1.0)"),
])
def test_the_threshold_moves_to_the_strict_side(text, margin, want):
    assert str(jaxstl.tightened(text, margin)) == want


def test_a_hand_computed_margin_on_a_signal():
    sig = {"z": np.array([0.5, 0.97, 1.2], np.float32)}
    np.testing.assert_allclose(jaxstl.robustness(jaxstl.tightened("z < 1", 0.05), sig,
                                                 "classical"), [0.45, -0.02, -0.25], atol=1e-6)


@pytest.mark.parametrize("margin", [math.nan, math.inf, True, "0.05", None])
def test_a_margin_that_is_not_a_finite_number_is_refused(margin):
    with pytest.raises(ValueError, match="margin must be a finite number"):
        jaxstl.tightened("z < 1", margin)


SPEC = "eventually[0,5](v > 1) and always[0,5](z > 0.8)"


def test_resolve_spec_tightens_the_reward_and_the_safety_part():
    resolved = resolve_spec("hopper", "classical", SPEC, margin=0.1)
    assert str(resolved.formula) == ("((eventually[0,5] (v > 1.1)) and "
                                     "(always[0,5] (z > 0.9)))")
    assert str(resolved.safety) == "(always[0,5] (z > 0.9))"
    plain = resolve_spec("hopper", "classical", SPEC)
    assert str(plain.safety) == "(always[0,5] (z > 0.8))"


def _torso_predicates(phi) -> list:
    """The predicates of ``phi`` that read the torso's height ``z``, in order."""
    every = jaxstl.syntax.fold(phi, {jaxstl.syntax.Predicate: lambda node: [node],
                                     jaxstl.syntax.Formula: lambda node, *c: sum(c, [])})
    return [p for p in every if "z" in p.lhs.signals]


def test_under_agm_the_margin_is_in_the_signals_units_before_the_normalisation():
    bench = get_spec("hopper")
    tight = resolve_spec("hopper", "agm", bench=bench, margin=0.1).formula
    plain = resolve_spec("hopper", "agm", bench=bench).formula
    z = {name: np.zeros(3, np.float32) for name in bench.signal_doc}
    z["z"] = np.array([0.5, 1.0, 1.5], np.float32)
    # the paper's Hopper spec asks z > 0.7 among others: compare the torso's predicate alone
    scale = bench.agm_scales.get("z", 1.0)
    for t, p in zip(_torso_predicates(tight), _torso_predicates(plain), strict=True):
        got = np.asarray(jaxstl.robustness(t, z, "classical"))
        want = np.asarray(jaxstl.robustness(p, z, "classical")) - 0.1 / scale
        np.testing.assert_allclose(got, want, atol=1e-6)


@pytest.mark.parametrize("margin", [-0.05, -1e-9, math.nan])
def test_resolve_spec_refuses_a_negative_or_nan_margin(margin):
    with pytest.raises(ValueError, match="spec margin must be a finite number >= 0"):
        resolve_spec("hopper", "classical", "always[0,5](z > 0.8)", margin=margin)


@pytest.mark.parametrize("margin", [-0.1, math.nan, math.inf, True, "0.1"])
def test_a_bad_spec_margin_is_refused_naming_the_field(margin):
    with pytest.raises(ConfigError, match="spec_margin"):
        config_from("quick", "point", spec_margin=margin)


def test_the_training_env_reads_the_tightened_spec_and_the_evaluation_the_written_one():
    from agents.evaluate import scored_formula
    from agents.program import Trainer

    config = config_from("quick", "point", semantics="classical", seeds=1, num_envs=2,
                         hidden_sizes=(8, 8), spec_margin=0.2)
    env = Trainer(config).envs[0].env        # the batched env's one env
    assert env.monitor.formula == jaxstl.tightened(POINT_SPEC, 0.2)
    assert str(env.safety_monitor.formula) == "(always[0,5] (abs(x) < 1.3))"
    # the run's own STL return sums the reward it trained on
    assert scored_formula(config, "classical") == env.monitor.formula
    assert "trained on the spec tightened by 0.2" in describe_training(config)


def test_the_evaluations_score_the_spec_as_written(monkeypatch):
    # the rollout program behind the evaluations during training and `jaxstl evaluate`
    # builds its env from the config: it must not hand the margin on
    import envs
    from agents import evaluate

    made = []
    real_make = envs.make

    def recording_make(*args, **kwargs):
        env = real_make(*args, **kwargs)
        made.append((kwargs, env))
        return env

    monkeypatch.setattr(envs, "make", recording_make)
    config = config_from("quick", "point", semantics="classical", seeds=1, num_envs=2,
                         hidden_sizes=(8, 8), spec_margin=0.3, episode_length=7)
    evaluate.rollout_program(config, "classical", 2, 7)
    ((kwargs, env),) = made
    assert not kwargs.get("margin")
    assert env.monitor.formula == jaxstl.parse(POINT_SPEC)
    assert str(env.safety_monitor.formula) == "(always[0,5] (abs(x) < 1.5))"


# --- the gymnasium wrappers (the peer's path): the same margin, the same scoring ---------

class _Sinking(gymnasium.Env):
    """A body whose height ``z`` falls by 1/8 a step from 1 (exact in binary floats), so
    that every robustness below is hand-computed."""

    observation_space = gymnasium.spaces.Box(-10.0, 10.0, (1,), np.float64)
    action_space = gymnasium.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.z = 1.0
        return np.array([self.z]), {}

    def step(self, action):
        self.z -= 0.125
        return np.array([self.z]), 0.0, False, self.z <= 0.0, {}


def _height(env, obs, action):
    return {"z": float(obs[0])}


SINKING = "always[0,3](z > 0.5)"


def _episode(env):
    _, info = env.reset(seed=0)
    rows = [(None, info["stl_safety"], False, info)]
    while True:
        _, reward, terminated, truncated, info = env.step(np.zeros(1, np.float32))
        rows.append((reward, info["stl_safety"], terminated, info))
        if terminated or truncated:
            return rows


@pytest.mark.parametrize("monitor", ["host", "jax"])
def test_the_gym_reward_reads_the_tightened_spec_and_reports_the_written_one(monitor):
    from envs.gym import STLReward

    env = STLReward(_Sinking(), spec=SINKING, signals=_height, semantics="classical",
                    monitor=monitor, margin=0.25)
    rows = _episode(env)
    # z after step t is 1 - t/8; the always part's online robustness is the newest z - 0.5
    for t, (reward, safety, _, _) in enumerate(rows):
        assert safety == pytest.approx(0.5 - t / 8)
        if reward is not None:
            assert reward == pytest.approx(0.5 - t / 8 - 0.25)
    assert len(rows) == 9 and rows[-1][3]["stl_episode"]["sat"] == 0.0
    assert env.formula == jaxstl.tightened(SINKING, 0.25)
    assert env.safety_formula == jaxstl.parse(SINKING)


def test_the_gym_termination_watches_the_tightened_safety_part():
    from envs.gym import STLReward

    env = STLReward(_Sinking(), spec=SINKING, signals=_height, semantics="classical",
                    terminate_when_unsafe=True, margin=0.25)
    rows = _episode(env)
    # tightened, z > 0.75 first fails at z = 0.625 (step 3), where the spec as written holds
    assert [r[2] for r in rows] == [False, False, False, True]
    last = rows[-1][3]
    assert last["stl_unsafe"] and last["stl_safety"] == pytest.approx(0.125)
    assert last["stl_episode"]["sat"] == 1.0 and last["stl_episode"]["length"] == 3
    # MoS scores the spec as written: the mean of 0.375, 0.25, 0.125
    assert last["stl_episode"]["mos"] == pytest.approx(0.25)
    # without the margin the same episode ends where the spec as written breaks (z = 0.375)
    plain = _episode(STLReward(_Sinking(), spec=SINKING, signals=_height,
                               semantics="classical", terminate_when_unsafe=True))
    assert len(plain) == 6 and plain[-1][3]["stl_episode"]["sat"] == 0.0


def paired_sinking_steps(steps: int, **options):
    """Two vector envs of :class:`_Sinking` (2 sub-envs each, classical semantics, the
    spec ``SINKING``): one plain, one with ``options`` (e.g. ``margin=0.25``), reset with
    seed 0 and stepped ``steps`` times with zero actions. Yields per step ``((reward,
    info), (reward, info))`` of the plain and the other env; both are closed at the end."""
    from envs.gym import make_vec

    if "jaxstl-test/Sinking-v0" not in gymnasium.registry:
        gymnasium.register("jaxstl-test/Sinking-v0", entry_point=_Sinking)
    vectors = [make_vec("jaxstl-test/Sinking-v0", 2, semantics="classical", spec=SINKING,
                        signals=_height, **extra) for extra in ({}, options)]
    try:
        for vec in vectors:
            vec.reset(seed=0)
        for _ in range(steps):
            yield tuple((reward, info) for _, reward, _, _, info in (
                vec.step(np.zeros((2, 1), np.float32)) for vec in vectors))
    finally:
        for vec in vectors:
            vec.close()


def test_the_vector_wrapper_tightens_the_reward_and_reports_the_written_safety():
    for (plain, plain_info), (tight, tight_info) in paired_sinking_steps(4, margin=0.25):
        np.testing.assert_allclose(tight, plain - 0.25)
        np.testing.assert_array_equal(tight_info["stl_safety"], plain_info["stl_safety"])


@pytest.mark.parametrize("margin", [-0.1, math.nan, True])
def test_the_gym_wrappers_refuse_a_bad_margin(margin):
    from envs.gym import STLReward, make_vec

    with pytest.raises(ValueError, match="spec margin must be a finite number"):
        STLReward(_Sinking(), spec=SINKING, signals=_height, margin=margin)
    # refused before any sub-env is made: the id is not even registered
    with pytest.raises(ValueError, match="spec margin must be a finite number"):
        make_vec("jaxstl-test/Unregistered-v0", 2, spec=SINKING, signals=_height,
                 margin=margin)


def test_the_registered_gym_ids_and_make_stl_env_hand_the_margin_on():
    import envs                                  # registers the jaxstl/<Env>-v5 ids
    from envs.gym import make_stl_env

    assert envs.GYM_IDS["hopper"] == "jaxstl/Hopper-v5"
    spec = "always[0,5](z > 0.8)"
    for env in (gymnasium.make("jaxstl/Hopper-v5", spec=spec, semantics="classical",
                               margin=0.1),
                make_stl_env("Hopper-v5", spec=spec, semantics="classical", margin=0.1)):
        assert env.get_wrapper_attr("formula") == jaxstl.tightened(spec, 0.1)
        assert env.get_wrapper_attr("safety_formula") == jaxstl.parse(spec)
        env.close()
