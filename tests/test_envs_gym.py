"""The gymnasium wrapper and the benchmarks' spec and signal tables (C MuJoCo: fast)."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings

import envs
import jaxstl
from envs import ENV_SPECS, get_spec, normalised_for_agm
from envs.gym import MONITORS, STLReward, STLSignals, STLVectorReward, make_vec, mujoco_signals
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


@pytest.mark.parametrize("monitor", MONITORS)
@pytest.mark.parametrize("gym_id", GYM_IDS)
def test_reward_is_the_online_robustness_of_the_recorded_signals(gym_id, monitor):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = STLReward(gym.make(gym_id), semantics="sss", monitor=monitor)
    spec = get_spec(gym_id)
    trace, rewards, infos = rollout(env, 40)
    assert set(trace) == set(spec.signal_doc)
    # reset fed s0: the reward of step t is the online robustness at s_{t+1} over s_0..s_{t+1}
    # (the host monitor computes in float64, the JAX reference in float32)
    online = np.asarray(jaxstl.Monitor(spec.spec, "sss").run(trace))
    np.testing.assert_allclose(rewards, online[1:], rtol=1e-5, atol=1e-5)
    if spec.safety is not None:
        safety = np.asarray(jaxstl.Monitor(spec.safety, "classical").run(trace))
        np.testing.assert_allclose([i["stl_safety"] for i in infos], safety[1:], atol=1e-5)
    assert all("default_reward" in i for i in infos)
    # the torso x is gym v5's own x_position, which every v5 env reports (Humanoid's x
    # is the centre of mass; gym v5 reports its torso there)
    x = trace["torso_x" if spec.name == "humanoid" else "x"]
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


@pytest.mark.parametrize("gym_id", sorted(envs.GYM_IDS.values()))
def test_registered_ids_pass_gymnasiums_env_checker(gym_id):
    """gymnasium.make("jaxstl/<Env>-v5") (our STLReward outside gym.make's own wrappers, so
    that it sees a max_episode_steps truncation) passes check_env, reset and step included."""
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = gym.make(gym_id, semantics="sss", disable_env_checker=True)
        assert isinstance(env, STLReward)
        check_env(env, skip_render_check=True)
        env.close()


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
    with pytest.raises(KeyError, match="'w', which hopper does not have.*foot"):
        STLReward(gym.make("Hopper-v5"), spec="eventually[0,5](w > 0)")
    with pytest.raises(ValueError, match="reward formula .* infinite right after a reset"):
        STLReward(gym.make("Hopper-v5"), spec="eventually[2,5](v > 0)")
    # a safety part that is +inf after a reset would count as satisfied
    with pytest.raises(ValueError, match="safety formula .* infinite right after a reset"):
        STLReward(gym.make("Hopper-v5"), safety="always[1,3](z > 0.7)")
    with pytest.raises(ValueError, match="unknown monitor 'numba'.*host, jax"):
        STLReward(gym.make("Hopper-v5"), monitor="numba")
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
    reference = jaxstl.Monitor(env.formula, "classical").run(trace)
    np.testing.assert_allclose(rewards, np.asarray(reference)[1:], atol=1e-6)

    broken = STLReward(gym.make("CartPole-v1"), spec="always[0,3](x < 1)",
                       signals=lambda env, obs, action: {"x": math.nan}, semantics="sss")
    broken.reset(seed=0)
    _, reward, terminated, _, info = broken.step(0)
    assert reward == 0.0 and terminated and info["stl_nonfinite"]


def test_terminate_when_unsafe_ends_the_gym_episode_at_the_first_violation():
    """Hopper with gym's health check off falls and lies there: the wrapper ends the
    episode at the first step whose safety value is negative, where the plain wrapper,
    given the same actions, runs on."""
    def hopper(**kwargs):
        return STLReward(gym.make("Hopper-v5", terminate_when_unhealthy=False), **kwargs)

    watched = hopper(terminate_when_unsafe=True)
    _, _, infos = rollout(watched, 400)
    assert infos[-1]["stl_unsafe"] and infos[-1]["stl_safety"] < 0
    assert all(i["stl_safety"] >= 0 and "stl_unsafe" not in i for i in infos[:-1])
    assert infos[-1]["stl_episode"]["sat"] == 0.0
    _, _, plain = rollout(hopper(), len(infos) + 5)
    assert len(plain) == len(infos) + 5 and plain[len(infos) - 1]["stl_safety"] < 0
    with pytest.raises(ValueError, match="needs a safety part"):
        STLReward(gym.make("CartPole-v1"), spec="eventually[0,3](x > 1)",
                  signals=lambda env, obs, action: {"x": float(obs[0])},
                  terminate_when_unsafe=True)


def test_spec_table():
    assert len(ENV_SPECS) == 6
    for spec in ENV_SPECS.values():
        phi = spec.formula
        assert set(phi.signals) <= set(spec.signal_doc), spec.name
        assert jaxstl.Monitor(phi).finite_from_start
    # the paper's Table 3 as docs/paper.md records it (typeset bounds where code differs)
    table = {
        "halfcheetah": ("eventually[0,10](v > 0.1)", None, 10),
        "hopper": ("eventually[0,15](v > 0.5)", "always[0,20]((z > 0.7) and (abs(a) < 1))", 20),
        "ant": ("eventually[0,5](vx > 0.2)", "always[0,10]((z < 1) and (z > 0.2))", 10),
        "walker2d": ("eventually[0,15](vx > 0.5)",
                     "always[0,20]((z > 0.8) and (z < 2) and (abs(a) < 1))", 20),
        "swimmer": ("eventually[0,15](vx > 0.1)",
                    "always[0,20]((abs(a1) < 1) and (abs(a2) < 1) and (abs(a3) < 1))", 20),
        "humanoid": ("eventually[0,5](vx > 0.5)", "always[0,5]((z > 1) and (z < 2))", 5),
    }
    for name, (liveness, safety, horizon) in table.items():
        spec = get_spec(name)
        assert jaxstl.parse(spec.liveness) == jaxstl.parse(liveness), name
        assert spec.formula.horizon == horizon, name
        if safety is None:
            assert spec.safety is None and spec.formula == jaxstl.parse(liveness)
        else:
            assert jaxstl.parse(spec.safety) == jaxstl.parse(safety), name
            assert spec.formula == jaxstl.parse(f"({liveness}) and ({safety})"), name
    assert get_spec("Hopper-v5") is get_spec("hopper")


# ---- the vector wrapper --------------------------------------------------------------------
def _vector_reference(phi, sem, signals, restarts):
    """Per sub-env, the JAX monitor stepped by hand with restarts (float32)."""
    mon = jaxstl.Monitor(phi, sem)
    n = len(restarts[0])
    state, out = mon.init((n,)), []
    for sig, restart in zip(signals, restarts):
        state = mon.reset(state, where=np.asarray(restart))
        state, value = mon.step(state, {k: np.asarray(v, np.float32) for k, v in sig.items()})
        out.append(np.asarray(value))
    return np.array(out)


def _run_vector(env, steps, seed=0):
    """(signals per step, reset-step flags per step, rewards, infos), step 0 = reset."""
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    signals, restarts, rewards, infos = [info["stl_signals"]], [np.ones(env.num_envs, bool)], [], [info]
    done = np.zeros(env.num_envs, bool)
    for _ in range(steps):
        obs, reward, term, trunc, info = env.step(env.action_space.sample())
        signals.append(info["stl_signals"])
        restarts.append(done.copy())      # NEXT_STEP: this step reset the ones done before
        rewards.append(reward)
        infos.append(info)
        done = np.logical_or(term, trunc)
    return signals, restarts, np.array(rewards), infos


@pytest.mark.parametrize("monitor", MONITORS)
def test_vector_wrapper_restarts_each_sub_env_at_its_autoreset(monitor):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # episodes of 5 and 7 steps: several autoresets, out of step with each other
        env = STLVectorReward(gym.vector.SyncVectorEnv(
            [lambda n=n: STLSignals(gym.make("Hopper-v5", max_episode_steps=n)) for n in (5, 7, 7)]),
            spec=get_spec("hopper").spec, safety=get_spec("hopper").safety, semantics="sss",
            monitor=monitor)
    signals, restarts, rewards, infos = _run_vector(env, 16)
    assert np.sum(restarts[1:]) >= 5
    reference = _vector_reference(env.formula, "sss",
                                  [{k: s[k] for k in "avz"} for s in signals], restarts)
    expected = np.where(np.array(restarts[1:]), 0.0, reference[1:])  # 0 on reset steps
    np.testing.assert_allclose(rewards, expected, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(infos[0]["stl_robustness"], reference[0], rtol=1e-5, atol=1e-5)
    assert all("default_reward" in i and "stl_safety" in i for i in infos[1:])
    safety = _vector_reference(env.safety_formula, "classical",
                               [{k: s[k] for k in "az"} for s in signals], restarts)
    np.testing.assert_allclose([i["stl_safety"] for i in infos[1:]], safety[1:], atol=1e-5)


def test_vector_wrapper_same_step_and_disabled_autoreset_modes():
    def make(mode):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return STLVectorReward(gym.vector.SyncVectorEnv(
                [lambda: STLSignals(gym.make("Hopper-v5", max_episode_steps=4))] * 2,
                autoreset_mode=mode), spec="always[0,2](z > 1.2)", semantics="classical")

    # SAME_STEP: the reward of an episode's last step is the robustness at its final state
    env = make(gym.vector.AutoresetMode.SAME_STEP)
    obs, info = env.reset(seed=1)
    env.action_space.seed(1)
    single = [STLReward(gym.make("Hopper-v5", max_episode_steps=4), spec="always[0,2](z > 1.2)",
                        signals=mujoco_signals(get_spec("hopper")), semantics="classical")
              for _ in range(2)]
    for i, e in enumerate(single):
        e.reset(seed=1 + i)  # SyncVectorEnv seeds sub-env i with seed + i
    for t in range(9):
        actions = env.action_space.sample()
        _, reward, term, trunc, info = env.step(actions)
        for i, e in enumerate(single):
            _, r, te, tr, _ = e.step(actions[i])
            assert reward[i] == pytest.approx(r, abs=1e-9), (t, i)
            if te or tr:
                e.reset()
    # DISABLED: the user resets the done sub-envs with a mask; only those restart
    env = make(gym.vector.AutoresetMode.DISABLED)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NEXT_STEP autoreset mode only"):
        STLVectorReward(env.env, spec="always[0,2](z > 1.2)", monitor="jax")
    for _ in range(4):
        _, reward, term, trunc, _ = env.step(env.action_space.sample())
    mask = np.logical_or(term, trunc)
    assert mask.all()
    _, info = env.reset(options={"reset_mask": np.array([True, False])})
    assert np.isfinite(info["stl_robustness"][0]) and np.isnan(info["stl_robustness"][1])


def test_make_vec_async_equals_sync_and_bad_setups_are_named():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sync = make_vec("Hopper-v5", 2, semantics="sss")
        asynchronous = make_vec("Hopper-v5", 2, semantics="sss", vectorization_mode="async")
    try:
        out = []
        for env in (sync, asynchronous):
            env.reset(seed=3)
            env.action_space.seed(3)
            out.append([env.step(env.action_space.sample())[1] for _ in range(6)])
        np.testing.assert_array_equal(out[0], out[1])
    finally:
        asynchronous.close()
    with pytest.raises(KeyError, match="wrap each in envs.gym.STLSignals"):
        env = STLVectorReward(gym.vector.SyncVectorEnv([lambda: gym.make("Hopper-v5")]))
        env.reset(seed=0)
    with pytest.raises(ValueError, match="not one of the six benchmarks: pass spec="):
        STLVectorReward(gym.vector.SyncVectorEnv([lambda: gym.make("CartPole-v1")]))


# ---- the gymnasium ids and the episode statistics ------------------------------------------------
def test_every_benchmark_has_a_gymnasium_id():
    import gymnasium

    import envs
    from envs.gym import STLReward

    for name, gym_id in envs.GYM_IDS.items():
        env = gymnasium.make(gym_id, semantics="classical")
        try:
            assert isinstance(env, STLReward), gym_id   # outside gymnasium.make's wrappers
            assert env.unwrapped.spec.id == gym_id
            obs, info = env.reset(seed=0)
            assert np.isfinite(info["stl_robustness"])
        finally:
            env.close()


def test_episode_statistics_equal_the_jax_metrics_of_the_trace():
    """At an episode's end info["stl_episode"] holds SAT, MoS (classical robustness of the
    spec as written, averaged over the episode's steps) and the STL return: the same as
    agents.evaluate.episode_metrics computes from the episode's signal trace."""
    import gymnasium
    import jax.numpy as jnp

    import envs  # noqa: F401  (registers the ids)
    import jaxstl
    from agents.evaluate import episode_metrics
    from envs.specs import get_spec

    steps, spec = 40, get_spec("hopper")
    env = gymnasium.make("jaxstl/Hopper-v5", semantics="sss", episode_steps=steps)
    rng = np.random.default_rng(0)
    obs, info = env.reset(seed=3)
    trace, rewards, actions = [info["signals"]], [], []
    for _ in range(steps):
        action = rng.uniform(-0.3, 0.3, 3)
        obs, reward, terminated, truncated, info = env.step(action)
        trace.append(info["signals"])
        rewards.append(reward)
        actions.append(action)
        if terminated or truncated:
            break
    stats = info["stl_episode"]
    assert truncated and stats["length"] == steps
    signals = {k: jnp.asarray([s[k] for s in trace], jnp.float32)
               for k in trace[0]}
    rho = np.asarray(jaxstl.Monitor(spec.formula, "classical").run(signals))[1:]
    safe = np.asarray(jaxstl.Monitor(spec.safety, "classical").run(signals))[1:]
    own = np.asarray(jaxstl.Monitor(spec.formula, "sss").run(signals))[1:]
    want = episode_metrics(jnp.asarray(actions), jnp.asarray(rho), jnp.asarray(safe),
                           jnp.zeros(steps), jnp.zeros(steps), jnp.asarray(own),
                           jnp.ones(steps, bool))
    assert stats["sat"] == float(want["SAT"])
    np.testing.assert_allclose(stats["mos"], float(want["MoS"]), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(stats["stl_return"], float(want["stl_return"]), rtol=1e-4,
                               atol=1e-4)
    np.testing.assert_allclose(stats["stl_return"], sum(rewards), rtol=1e-9)
    # under classical semantics the reward is that robustness: MoS is the mean reward
    env = gymnasium.make("jaxstl/Hopper-v5", semantics="classical", episode_steps=steps)
    env.reset(seed=3)
    rewards = []
    for action in actions:
        _, reward, terminated, truncated, info = env.step(action)
        rewards.append(reward)
    assert truncated
    np.testing.assert_allclose(info["stl_episode"]["mos"], np.mean(rewards), rtol=1e-9)
    np.testing.assert_allclose(info["stl_episode"]["mos"], stats["mos"], rtol=1e-6)
    # and through gymnasium.make_vec: per sub-env, with gymnasium's masks
    vec = gymnasium.make_vec("jaxstl/Hopper-v5", num_envs=2, semantics="sss", episode_steps=3)
    vec.reset(seed=0)
    for _ in range(3):
        *_, info = vec.step(np.zeros((2, 3)))
    assert info["_stl_episode"].all() and info["stl_episode"]["length"].tolist() == [3, 3]
    vec.close()


@pytest.mark.parametrize("name", ["halfcheetah", "hopper", "ant", "walker2d", "swimmer",
                                  "humanoid"])
def test_max_episode_steps_reports_the_episode_at_its_end(name):
    """gymnasium's own ``max_episode_steps=`` (what rl-zoo, CleanRL and make_vec users
    pass) adds a TimeLimit; the STL wrapper must sit outside it to see the truncation and
    report ``stl_episode`` at that step, in the single and the vector forms (issue 33)."""
    import gymnasium

    from envs import GYM_IDS

    steps = 6
    env = gymnasium.make(GYM_IDS[name], semantics="sss", max_episode_steps=steps)
    assert env.spec.max_episode_steps == steps
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape)
    for step in range(1, steps + 1):
        _, _, terminated, truncated, info = env.step(zero)
        assert not terminated, step
        assert truncated == (step == steps) and ("stl_episode" in info) == (step == steps)
    assert info["stl_episode"]["length"] == steps
    env.close()
    vec = gymnasium.make_vec(GYM_IDS[name], num_envs=2, semantics="classical",
                             max_episode_steps=steps)
    vec.reset(seed=0)
    for step in range(1, steps + 1):
        *_, info = vec.step(np.zeros((2,) + zero.shape))
        assert ("stl_episode" in info) == (step == steps), step
    assert info["_stl_episode"].all() and info["stl_episode"]["length"].tolist() == [steps] * 2
    vec.close()


@pytest.mark.parametrize("mode,monitor", [("NEXT_STEP", "host"), ("NEXT_STEP", "jax"),
                                          ("SAME_STEP", "host")])
def test_vector_episode_statistics_equal_the_single_env_ones(mode, monitor):
    """STLVectorReward's info["stl_episode"] per ended sub-env equals what STLReward reports
    for the same episode (tested against the JAX metrics above): sub-envs of 5 and 7 steps
    end out of step with each other, several times, in both autoreset modes."""
    lengths = (5, 7)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = STLVectorReward(gym.vector.SyncVectorEnv(
            [lambda n=n: STLSignals(gym.make("Hopper-v5", max_episode_steps=n))
             for n in lengths], autoreset_mode=gym.vector.AutoresetMode[mode]),
            semantics="sss", monitor=monitor)
        single = [STLReward(gym.make("Hopper-v5", max_episode_steps=n), semantics="sss")
                  for n in lengths]
    env.reset(seed=4)
    env.action_space.seed(4)
    for i, e in enumerate(single):
        e.reset(seed=4 + i)            # SyncVectorEnv seeds sub-env i with seed + i
    skip = np.zeros(2, bool)           # NEXT_STEP: the sub-env resets on this step
    ended = 0
    for t in range(16):
        actions = env.action_space.sample() * 0.4
        _, reward, term, trunc, info = env.step(actions)
        for i, e in enumerate(single):
            if skip[i]:
                skip[i] = False
                continue
            _, r, te, tr, inner = e.step(actions[i])
            assert reward[i] == pytest.approx(r, rel=1e-4, abs=1e-4), (t, i)
            if te or tr:
                assert info["_stl_episode"][i], (t, i)
                for key, value in inner["stl_episode"].items():
                    assert info["stl_episode"][key][i] == pytest.approx(
                        value, rel=1e-4, abs=1e-5), (t, i, key)
                ended += 1
                e.reset()
                skip[i] = mode == "NEXT_STEP"
            else:
                assert "_stl_episode" not in info or not info["_stl_episode"][i], (t, i)
    assert ended >= 4


def test_make_vec_trains_as_coded_and_scores_as_written():
    """With spec_form="as-coded" the vector reward is the paper's coded form, and the
    episode statistics still score the spec as written (as STLReward's do)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        vec = make_vec("Hopper-v5", 1, semantics="sss", spec_form="as-coded",
                       max_episode_steps=6)
        single = STLReward(gym.make("Hopper-v5", max_episode_steps=6), semantics="sss",
                           spec_form="as-coded")
    assert vec.formula == single.formula == get_spec("hopper").formula_as("as-coded")
    vec.reset(seed=2)
    single.reset(seed=2)
    for _ in range(6):
        action = np.full((1, 3), 0.2)
        _, reward, *_, info = vec.step(action)
        _, r, *_, inner = single.step(action[0])
        assert reward[0] == pytest.approx(r, rel=1e-6, abs=1e-9)
    assert info["_stl_episode"][0]
    for key, value in inner["stl_episode"].items():
        assert info["stl_episode"][key][0] == pytest.approx(value, rel=1e-6, abs=1e-9), key
    vec.close()


def test_the_swimmer_reward_pays_a_swimming_stroke_more_than_standing_still():
    """benchmarks/swimmer_gaits.py's claim, on one episode each: a PD-tracked travelling wave
    swims forward with the safety part held and earns more SSS reward per step than the
    zero action (fails if the reward ignored speed or the safety bound were mis-signed)."""
    from benchmarks.swimmer_gaits import run_episode

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        still = run_episode(None, seed=0, semantics="sss", spec_form="as-coded")
        stroke = run_episode((0.6, 25, -np.pi / 2), seed=0, semantics="sss",
                             spec_form="as-coded")
        backwards = run_episode((0.6, 25, np.pi / 2), seed=0, semantics="sss",
                                spec_form="as-coded")
    assert stroke["sat"] == still["sat"] == 1.0
    assert stroke["DC"] > 7.2 and abs(still["DC"]) < 2.0 and backwards["DC"] < -5.0
    assert stroke["reward"] > still["reward"] + 0.1 > backwards["reward"] + 0.1


def test_unsafe_termination_without_a_safety_part_is_refused_alike():
    """The Brax form and the gymnasium form refuse ``terminate_when_unsafe`` on a spec
    with nothing to watch with one message (envs.specs.check_unsafe_termination), before
    any env is built."""
    import envs

    spec = "eventually[0,5](v > 0.5)"
    with pytest.raises(ValueError) as brax_form:
        envs.make("hopper", spec=spec, terminate_when_unsafe=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        base = gym.make("Hopper-v5")
    with pytest.raises(ValueError) as gym_form:
        STLReward(base, spec=spec, terminate_when_unsafe=True)
    base.close()
    assert str(brax_form.value) == str(gym_form.value)
    assert "needs a safety part to watch" in str(gym_form.value) and "v > 0.5" in str(gym_form.value)
