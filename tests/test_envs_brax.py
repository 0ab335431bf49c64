"""The Brax form: the STL reward, auto-reset, termination vs truncation, non-finite
physics and configuration errors, on a tiny pure-JAX env (fast), plus one MJX Hopper
run (slow: MJX compiles take tens of seconds on a CPU)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
import jaxstl
from tests.toy_env import POINT_SPEC, PointMass, point_signals, register_point

register_point()


def rollout(env, actions, key=0):
    """Scan the batched env; returns per-step arrays [T, N]."""
    state = jax.jit(env.reset)(jax.random.PRNGKey(key))
    first_obs = state.obs

    def body(s, a):
        s = env.step(s, a)
        return s, (s.obs, s.info["terminal_obs"], s.reward, s.info["terminated"],
                   s.info["truncated"], s.info["valid"], s.metrics["safety"])

    _, out = jax.jit(lambda s, a: jax.lax.scan(body, s, a))(state, actions)
    return (np.asarray(first_obs),) + tuple(np.asarray(x) for x in out)


def episodes(first_obs, obs, terminal_obs, done, actions):
    """Per stream, the signal sequence of each episode: s0 from a reset, then the states
    reached (terminal_obs); the next episode starts from the post-reset obs."""
    T, N = done.shape
    out = []
    for i in range(N):
        seq = [(first_obs[i], 0.0)]
        steps = []
        for t in range(T):
            seq.append((terminal_obs[t, i], abs(float(actions[t, i, 0]))))
            steps.append(t)
            if done[t, i]:
                out.append((i, steps, seq))
                seq, steps = [(obs[t, i], 0.0)], []
        if steps:
            out.append((i, steps, seq))
    return out


def to_signals(seq):
    return {"x": np.array([o[0] for o, _ in seq], np.float32),
            "v": np.array([o[1] for o, _ in seq], np.float32),
            "u": np.array([u for _, u in seq], np.float32)}


@pytest.mark.parametrize("name", ["sss", "classical", "softmax"])
def test_reward_auto_reset_and_truncation(name):
    env = envs.make("point", semantics=name, num_envs=3, episode_length=6)
    T = 20
    actions = jnp.asarray(np.random.default_rng(0).uniform(-1, 1, (T, 3, 1)), jnp.float32)
    first, obs, term_obs, reward, terminated, truncated, valid, safety = rollout(env, actions)
    assert valid.all() and not terminated.any()
    # truncation every 6 steps, reported apart from termination
    assert truncated[5].all() and truncated[11].all() and truncated.sum() == 9
    done = terminated | truncated
    mon = jaxstl.Monitor(POINT_SPEC, name)
    safe_mon = jaxstl.Monitor("always[0,5](abs(x) < 1.5)", "classical")
    compared = []
    for i, steps, seq in episodes(first, obs, term_obs, done, np.asarray(actions)):
        compared.append(len(steps))
        sig = to_signals(seq)
        # the reward of the step into s_{t+1} is the online robustness over s_0..s_{t+1}
        np.testing.assert_allclose(reward[steps, i], np.asarray(mon.run(sig))[1:], rtol=1e-5,
                                   atol=1e-6)
        np.testing.assert_allclose(safety[steps, i], np.asarray(safe_mon.run(sig))[1:],
                                   atol=1e-6)
    # every step of every stream was compared: 3 streams x 20 steps, in episodes of 6
    # steps (the last one cut by the end of the rollout)
    assert sum(compared) == 3 * T and sorted(set(compared)) == [2, 6] and len(compared) == 12
    # each reset re-samples the initial state with a fresh key
    starts = [seq[0][0][0] for _, _, seq in episodes(first, obs, term_obs, done,
                                                     np.asarray(actions))]
    assert len(set(np.round(starts, 6))) == len(starts)
    # the terminal observation is the real last state, not the reset one
    t_done = np.argwhere(done)
    assert not np.allclose(term_obs[done], obs[done])
    assert len(t_done) == 9


def test_a_restart_at_the_next_iteration_is_the_same_rollout():
    """The trainer's order (every stream unstarted at first; the finished streams restarted
    at the start of the next iteration) against reset and the auto-resetting step: the
    same keys, the same states, the same rewards, the state before a restart being the
    episode's last."""
    env = envs.make("point", semantics="sss", num_envs=3, episode_length=4, limit=0.6)
    key = jax.random.PRNGKey(7)
    actions = jnp.asarray(np.random.default_rng(1).uniform(-1, 1, (14, 3, 1)), jnp.float32)
    reference = jax.jit(env.reset)(key)
    late = jax.jit(env.restart_finished)(env.unstarted(key))
    # what the next step reads is the same; the last transition's flags, signals and
    # metrics are the placeholder's (no transition was made)
    transition = {"signals", "terminal_obs", "terminated", "truncated", "valid", "steps"}
    assert set(late.info) == set(reference.info)
    for name in ("pipeline_state", "obs"):
        for a, b in zip(jax.tree.leaves(getattr(reference, name)),
                        jax.tree.leaves(getattr(late, name))):
            np.testing.assert_array_equal(a, b)
    for name in set(reference.info) - transition:
        for a, b in zip(jax.tree.leaves(reference.info[name]), jax.tree.leaves(late.info[name])):
            np.testing.assert_array_equal(a, b, err_msg=name)
    assert np.asarray(env.unstarted(key).info["terminated"]).all()
    step, half, restart = (jax.jit(env.step), jax.jit(env.step_without_restart),
                           jax.jit(env.restart_finished))
    late = env.unstarted(key)
    restarts = 0
    for a in actions:
        late = half(restart(late), a)
        reference = step(reference, a)
        done = np.asarray(late.info["terminated"] | late.info["truncated"])
        restarts += done.sum()
        # before its restart a finished stream holds its episode's last observation
        np.testing.assert_array_equal(late.obs, reference.info["terminal_obs"])
        np.testing.assert_array_equal(late.reward, reference.reward)
        np.testing.assert_array_equal(restart(late).obs, reference.obs)
        for a_, b_ in zip(jax.tree.leaves(restart(late).info["monitor"]),
                          jax.tree.leaves(reference.info["monitor"])):
            np.testing.assert_array_equal(a_, b_)
    assert restarts >= 4


def test_termination_is_not_truncation():
    env = envs.make("point", semantics="classical", num_envs=2, episode_length=100,
                    limit=0.6)
    actions = jnp.ones((15, 2, 1))
    first, obs, term_obs, reward, terminated, truncated, valid, _ = rollout(env, actions)
    assert terminated.any() and not truncated.any()
    t, i = np.argwhere(terminated)[0]
    assert abs(term_obs[t, i, 0]) > 0.6 >= abs(obs[t, i, 0])


def test_nonfinite_physics_terminates_and_never_reaches_a_learner():
    env = envs.make("point", semantics="sss", num_envs=2, episode_length=50)
    actions = np.zeros((6, 2, 1), np.float32)
    actions[2, 1, 0] = np.nan
    first, obs, term_obs, reward, terminated, truncated, valid, _ = rollout(
        env, jnp.asarray(actions))
    assert not valid[2, 1] and valid[2, 0] and valid.sum() == 11
    assert terminated[2, 1] and reward[2, 1] == 0.0
    assert np.isfinite(obs).all()             # the stream restarted from a finite state
    assert np.isfinite(reward).all()


def test_single_env_reset_feeds_s0():
    env = envs.make("point", semantics="classical")
    state = env.reset(jax.random.PRNGKey(1))
    x0 = float(state.obs[0])
    state = env.step(state, jnp.array([0.0]))
    # always[0,5](abs(x) < 1.5) over {s0, s1}: both count (v = 0 so the liveness is -0.2)
    expected = min(-0.2, 1.5 - abs(x0))
    assert float(state.reward) == pytest.approx(expected, abs=1e-6)
    assert float(state.metrics["default_reward"]) == 0.0


def test_an_env_that_never_sets_done_runs_whole_episodes():
    """The wrapper's done flag of a truncated episode must not leak into the next one."""
    from tests.toy_env import Drifter

    if "drifter" not in envs.brax_envs._REGISTERED:
        envs.register("drifter", Drifter, POINT_SPEC, point_signals, ("x", "v", "u"))
    env = envs.make("drifter", semantics="classical", num_envs=2, episode_length=4)
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    flags = []
    for _ in range(13):
        state = step(state, jnp.zeros((2, 1)))
        flags.append((bool(state.info["terminated"].any()), bool(state.info["truncated"][0])))
    assert not any(term for term, _ in flags)
    assert [t for t, (_, trunc) in enumerate(flags) if trunc] == [3, 7, 11]


def test_configuration_errors_come_before_any_compile():
    with pytest.raises(ValueError, match="unknown env 'hoper'.*hopper"):
        envs.make("hoper")
    with pytest.raises(KeyError, match="'w', which hopper does not have.*thigh"):
        envs.make("hopper", spec="eventually[0,5](w > 0)")
    with pytest.raises(KeyError, match="safety reads 'q'"):
        envs.make("hopper", safety="always[0,3](q > 0)")
    with pytest.raises(ValueError, match="infinite right after a reset"):
        envs.make("hopper", spec="always[1,5](z > 0.7)")
    with pytest.raises(ValueError, match="unknown backend 'gpu'"):
        envs.make("hopper", backend="gpu")
    with pytest.raises(ValueError, match="num_envs"):
        envs.make("hopper", num_envs=0)
    with pytest.raises(ValueError, match="episode_length"):
        envs.make("hopper", episode_length=-1)
    with pytest.raises(ValueError, match="generalized"):
        envs.make("swimmer", backend="mjx")
    with pytest.raises(ValueError, match="unknown semantics"):
        envs.make("hopper", semantics="fuzzy")
    with pytest.raises(ValueError, match="already registered"):
        envs.register("point", PointMass, POINT_SPEC, point_signals, ("x", "v", "u"))
    with pytest.raises(KeyError, match="'y', which point2 does not have"):
        envs.register("point2", PointMass, "always[0,2](y > 0)", point_signals, ("x", "v"))
    with pytest.raises(ValueError, match="unknown solver option 'tolerance'"):
        envs.make("hopper", solver={"tolerance": 1e-3})
    with pytest.raises(ValueError, match="'iterations' must be a positive integer"):
        envs.make("hopper", solver={"iterations": 0})
    with pytest.raises(ValueError, match="backend='mjx' only"):
        envs.make("swimmer", backend="generalized", solver={"iterations": 1})


def test_solver_options_reach_the_mjx_model():
    env = envs.make("hopper", solver={"iterations": 1, "ls_iterations": 4})
    assert (int(env.env.sys.opt.iterations), int(env.env.sys.opt.ls_iterations)) == (1, 4)
    default = envs.make("hopper")
    assert int(default.env.sys.opt.iterations) > 1


@pytest.mark.slow
def test_mjx_hopper_reward_is_the_monitor_of_its_signals():
    env = envs.make("hopper", semantics="sss", num_envs=2, episode_length=1000)
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    s0 = {k: np.asarray(v) for k, v in state.info["signals"].items()}
    T = 25
    actions = jnp.zeros((T, 2, env.action_size))

    def body(s, a):
        s = env.step(s, a)
        return s, (s.reward, s.done, s.info["signals"], s.metrics["default_reward"],
                   s.pipeline_state.qvel[:, 0])

    _, (reward, done, sig, default, qvel0) = jax.jit(
        lambda s, a: jax.lax.scan(body, s, a))(state, actions)
    reward, done = np.asarray(reward), np.asarray(done)
    np.testing.assert_allclose(np.asarray(sig["v"]), np.asarray(qvel0), atol=1e-6)
    assert np.isfinite(np.asarray(default)).all()
    mon = jaxstl.Monitor(envs.get_spec("hopper").spec, "sss")
    compared = []
    for i in range(2):
        # a zero action may fall over: compare each stream's steps before its first end
        # (the step that ends an episode resets the env, and its signals with it)
        end = int(np.argmax(done[:, i])) if done[:, i].any() else T
        trace = {k: np.concatenate([s0[k][i:i + 1], np.asarray(v)[:end, i]])
                 for k, v in sig.items()}
        np.testing.assert_allclose(reward[:end, i], np.asarray(mon.run(trace))[1:],
                                   rtol=1e-5, atol=1e-5)
        compared.append(end)
    assert min(compared) >= 10, compared   # most of every stream was compared


def test_swimmer_builds_with_the_default_arguments():
    """Brax's swimmer exists only on the generalized backend: the default picks it."""
    env = envs.make("swimmer")
    assert env.env.backend == "generalized"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["halfcheetah", "ant", "walker2d", "swimmer", "humanoid"])
def test_every_benchmark_resets_and_steps_batched_under_jit(name):
    env = envs.make(name, semantics="sss", num_envs=2)   # each env's own backend by default
    assert env.env.env.backend == ("generalized" if name == "swimmer" else "mjx")
    spec = envs.get_spec(name)
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    assert set(state.info["signals"]) == set(spec.signal_doc)

    def body(s, _):
        s = env.step(s, jnp.zeros((2, env.action_size)))
        return s, (s.reward, s.metrics["default_reward"], s.info["valid"])

    _, (reward, default, valid) = jax.jit(
        lambda s: jax.lax.scan(body, s, None, length=3))(state)
    assert np.isfinite(np.asarray(reward)).all() and np.asarray(valid).all()
    assert np.isfinite(np.asarray(default)).all()
    # the reward reads the paper's windows (Table 3): 10, 10, 20, 20 and 5 samples back
    horizons = {"halfcheetah": 10, "ant": 10, "walker2d": 20, "swimmer": 20, "humanoid": 5}
    assert env.monitor.horizon == horizons[name]


@pytest.mark.parametrize("name", ["walker2d", "point"])
def test_step_returns_the_types_reset_returns(name):
    # A weakly typed leaf after a step (Brax's walker2d healthy reward) makes a jitted step
    # re-compile on every call; traced only (jax.eval_shape), nothing is compiled.
    env = envs.make(name, num_envs=2)
    s = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
    s2 = jax.eval_shape(env.step, s, jax.ShapeDtypeStruct((2, env.action_size), jnp.float32))
    kinds = lambda tree: [(jax.tree_util.keystr(p), x.shape, x.dtype, x.weak_type)  # noqa: E731
                          for p, x in jax.tree_util.tree_flatten_with_path(tree)[0]]
    assert kinds(s) == kinds(s2)


@pytest.mark.parametrize("name", ["hopper", "walker2d", "halfcheetah", "ant", "swimmer",
                                  pytest.param("humanoid", marks=pytest.mark.slow)])
def test_brax_and_gymnasium_forms_read_the_same_signals_at_reset(name):
    """Both forms start from the same pose up to reset noise, so every signal agrees there.
    This catches a convention that differs between the two models: Brax's Hopper and
    Walker2d give the rootz joint no reference, so its qpos[1] starts at 0, not 1.25, and
    reading z from it made `z > 0.7` unsatisfiable on the Brax form."""
    import gymnasium as gym

    from envs.gym import STLReward

    spec = envs.get_spec(name)
    brax_env = envs.make(name, semantics="classical")
    brax_signals = jax.device_get(jax.jit(brax_env.reset)(jax.random.PRNGKey(0)).info["signals"])
    gym_env = STLReward(gym.make(spec.gym_id), semantics="classical")
    _, info = gym_env.reset(seed=0)
    gym_signals = info["signals"]
    assert set(brax_signals) == set(gym_signals)
    # what the spec reads, positions and velocities; joint angles keep each model's own
    # reference (Brax's Ant starts with its ankles at about 1 rad, gym's at 0)
    read = set(spec.formula.signals) | {"x", "u"} | {k for k in gym_signals if k.startswith("v")}
    for key in sorted(read & set(gym_signals)):
        # reset noise: 0.005 (Hopper, Walker2d), 0.1 (HalfCheetah, Ant, Swimmer, Humanoid
        # joints), so 0.35 bounds every difference; the old z differed by 1.25
        assert abs(float(brax_signals[key]) - gym_signals[key]) < 0.35, (key, brax_signals[key],
                                                                          gym_signals[key])
    if "z" in gym_signals and name in ("hopper", "walker2d"):
        assert abs(float(brax_signals["z"]) - gym_signals["z"]) < 0.02
        assert float(brax_signals["z"]) > 1.2


def test_terminate_when_unsafe_ends_the_episode_at_the_first_violation():
    """With the spec's safety part as the health check, the first step whose safety
    robustness is negative (|x| > 1.5 for the point mass) terminates; without it the same
    actions run on (the point's own limit, 5, is never reached)."""
    actions = jnp.ones((25, 2, 1))         # x reaches 2.75-3.75: past 1.5, short of 5
    plain = envs.make("point", semantics="sss", num_envs=2, episode_length=100, limit=5.0)
    *_, terminated, truncated, _, _ = rollout(plain, actions)
    assert not terminated.any() and not truncated.any()
    watched = envs.make("point", semantics="sss", num_envs=2, episode_length=100, limit=5.0,
                        terminate_when_unsafe=True)
    first, obs, term_obs, reward, terminated, truncated, valid, _ = rollout(watched, actions)
    assert terminated.any() and not truncated.any()
    for i in range(2):
        t = int(np.argwhere(terminated[:, i])[0, 0])
        assert abs(term_obs[t, i, 0]) > 1.5             # the violating state ends it ...
        assert t == 0 or abs(term_obs[t - 1, i, 0]) <= 1.5   # ... and the first one does
    with pytest.raises(ValueError, match="needs a safety part"):
        envs.make("point", spec="eventually[0,3](v > 0.2)", terminate_when_unsafe=True)


def test_the_gym_start_ant_is_brax_ant_with_ant_v5s_start_and_floor():
    """``ant_model="gym-start"``: the same file and solver as Brax's Ant, with gymnasium's
    qpos0 (torso at 0.75 m, every hinge at 0) and every geom colliding with the floor; the
    option is refused on any other env, and an unknown model is named."""
    import numpy as np

    brax_ant, gym_start = (envs.make("ant", ant_model=m) for m in ("brax", "gym-start"))
    before, after = (e.env.sys for e in (brax_ant, gym_start))
    assert np.asarray(before.init_q)[2] == pytest.approx(0.55)
    np.testing.assert_array_equal(np.asarray(after.init_q),
                                  [0, 0, 0.75, 1, 0, 0, 0] + [0] * 8)
    assert int((np.asarray(before.geom_contype) != 0).sum()) == 4          # the feet
    assert np.all(np.asarray(after.geom_contype) == 1)
    assert np.array_equal(np.asarray(before.geom_conaffinity),
                          np.asarray(after.geom_conaffinity))                # the floor's 1
    assert (after.opt.iterations, after.opt.ls_iterations, after.opt.solver) == (
        before.opt.iterations, before.opt.ls_iterations, before.opt.solver)
    assert after.nbody == before.nbody and after.nq == before.nq
    with pytest.raises(ValueError, match="unknown Ant model 'gym'"):
        envs.make("ant", ant_model="gym")
    with pytest.raises(ValueError, match="a model of the ant benchmark"):
        envs.make("hopper", ant_model="gym-start")
