"""The gymnasium wrapper and the benchmarks' spec and signal tables (C MuJoCo: fast)."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings

import jaxstl
from envs import ENV_SPECS, get_spec, normalised_for_agm
from envs.gym import STLReward, mujoco_signals
from tests.strategies import formulas, traces

GYM_IDS = [s.gym_id for s in ENV_SPECS.values()]


def rollout(env, steps, seed=0):
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    signals, rewards, infos = [info["signals"]], [], []
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        signals.append(info["signals"])
        rewards.append(r)
        infos.append(info)
        if term or trunc:
            break
    trace = {k: np.array([s[k] for s in signals]) for k in signals[0]}
    return trace, np.array(rewards), infos


@pytest.mark.parametrize("gym_id", GYM_IDS)
def test_reward_is_the_online_robustness_of_the_recorded_signals(gym_id):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = STLReward(gym.make(gym_id), semantics="sss")
    spec = get_spec(gym_id)
    trace, rewards, infos = rollout(env, 40)
    assert set(trace) == set(spec.signal_doc)
    # reset fed s0: the reward of step t is the online robustness at s_{t+1} over s_0..s_{t+1}
    online = np.asarray(jaxstl.Monitor(spec.spec, "sss").run(trace))
    np.testing.assert_allclose(rewards, online[1:], rtol=1e-6, atol=1e-6)
    if spec.safety is not None:
        safety = np.asarray(jaxstl.Monitor(spec.safety, "classical").run(trace))
        np.testing.assert_allclose([i["stl_safety"] for i in infos], safety[1:], atol=1e-6)
    assert all("default_reward" in i for i in infos)
    # the torso x is gym v5's own x_position (Humanoid's x is the centre of mass; gym v5
    # reports its torso there)
    x = trace["torso_x" if spec.name == "humanoid" else "x"]
    if "x_position" in infos[0]:
        np.testing.assert_allclose(x[1:], [i["x_position"] for i in infos], atol=1e-9)


def test_humanoid_com_velocity_matches_com_displacement():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = STLReward(gym.make("Humanoid-v5"), semantics="classical")
    trace, _, _ = rollout(env, 15, seed=3)
    dt = env.unwrapped.dt
    displacement = np.diff(trace["x"]) / dt
    mid_velocity = (trace["vx"][1:] + trace["vx"][:-1]) / 2
    err = np.abs(displacement - mid_velocity)
    assert np.all(err <= 0.05 + 0.1 * np.abs(mid_velocity)), (displacement, mid_velocity)


def test_passes_gymnasiums_env_checker():
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # the base env (not gym.make's checker wrappers), as check_env expects
        env = STLReward(gym.make("Hopper-v5").unwrapped, spec=get_spec("hopper").spec,
                        signals=mujoco_signals(get_spec("hopper")))
        check_env(env, skip_render_check=True)


def test_agm_uses_the_normalised_spec():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = STLReward(gym.make("Hopper-v5"), semantics="agm")
    spec = get_spec("hopper")
    assert env.monitor.formula == normalised_for_agm(spec.formula, spec.agm_scales)
    assert "((v - 0.5) / 2.0) > 0.0" in str(env.monitor.formula)


@settings(max_examples=25, deadline=None)
@given(phi=formulas(max_leaves=5), sig=traces(8))
def test_normalising_for_agm_keeps_signs(phi, sig):
    scaled = normalised_for_agm(phi, {"x": 4.0, "y": 0.5})
    a = np.asarray(jaxstl.robustness(phi, sig, "classical"))
    b = np.asarray(jaxstl.robustness(scaled, sig, "classical"))
    clear = np.abs(a) > 1e-5
    assert np.array_equal(np.sign(a[clear]), np.sign(b[clear]))


def test_bad_configuration_names_the_culprit():
    with pytest.raises(KeyError, match="'w' is not one of hopper's signals.*foot"):
        STLReward(gym.make("Hopper-v5"), spec="eventually[0,5](w > 0)")
    with pytest.raises(ValueError, match="infinite right after a reset"):
        STLReward(gym.make("Hopper-v5"), spec="eventually[2,5](v > 0)")
    with pytest.raises(ValueError, match="not one of the six benchmarks"):
        STLReward(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="signals= is needed"):
        STLReward(gym.make("CartPole-v1"), spec="always[0,3](x < 1)")
    with pytest.raises(ValueError, match="unknown semantics"):
        STLReward(gym.make("Hopper-v5"), semantics="fuzzy")
    with pytest.raises(ValueError, match="halfcheetah, hopper"):
        get_spec("cheetah3d")
    env = STLReward(gym.make("Hopper-v5"))
    with pytest.raises(RuntimeError, match="reset"):
        env.step(env.action_space.sample())


def test_custom_env_custom_signals_and_nonfinite_signals():
    def cartpole(env, obs, action):
        return {"x": float(obs[0]), "theta": float(obs[2])}

    env = STLReward(gym.make("CartPole-v1"), spec="always[0,10](abs(theta) < 0.2)",
                    signals=cartpole, semantics="classical")
    trace, rewards, _ = rollout(env, 20)
    np.testing.assert_allclose(rewards, np.asarray(env.monitor.run(trace))[1:], atol=1e-6)

    broken = STLReward(gym.make("CartPole-v1"), spec="always[0,3](x < 1)",
                       signals=lambda env, obs, action: {"x": math.nan}, semantics="sss")
    broken.reset(seed=0)
    _, reward, terminated, _, info = broken.step(0)
    assert reward == 0.0 and terminated and info["stl_nonfinite"]


def test_spec_table():
    assert len(ENV_SPECS) == 6
    for spec in ENV_SPECS.values():
        phi = spec.formula
        assert set(phi.signals) <= set(spec.signal_doc), spec.name
        assert jaxstl.Monitor(phi).finite_from_start
    assert get_spec("Hopper-v5").formula.horizon == 20
    assert get_spec("hopper").formula == jaxstl.parse(
        "eventually[0,15](v>0.5) and always[0,20]((z>0.7) and (abs(a)<1))")
    assert get_spec("halfcheetah").safety is None
