"""SAC pieces against hand-computed numbers, the replay buffer, and the trainer on the
tiny point-mass env: determinism, vmapped seeds == separate runs, resume == uninterrupted,
sharding, learning, config errors before any compile."""

import math
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents import buffer as replay
from agents import losses, sac
from agents.config import ConfigError, config_from
from agents.networks import squashed_sample
from tests.toy_env import register_point

register_point()

SMALL = dict(total_steps=1600, learning_starts=400, log_every=400, num_envs=4,
             hidden_sizes=(32, 32), batch_size=64, episode_length=50, buffer_size=5000,
             updates_per_step=2, checkpoint_every=800)


# ---- losses --------------------------------------------------------------------------------
def test_soft_target_by_hand():
    reward = jnp.array([1.0, 2.0])
    discount = jnp.array([0.9, 0.0])          # gamma = 0.9; second: terminated, no bootstrap
    next_q = jnp.array([[3.0, 5.0], [4.0, 1.0]])
    next_log_prob = jnp.array([-1.0, 0.5])
    y = losses.soft_target(reward, discount, next_q, next_log_prob, jnp.array(0.2))
    # 1 + 0.9 * (min(3,4) - 0.2 * -1) = 1 + 0.9 * 3.2 = 3.88 ; 2 + 0 = 2
    np.testing.assert_allclose(y, [3.88, 2.0], rtol=1e-6)


def test_soft_target_bootstraps_by_the_discount_it_is_given():
    args = (jnp.array([[2.0], [3.0]]), jnp.array([0.0]), jnp.array(1.0))
    truncated = losses.soft_target(jnp.array([1.0]), jnp.array([0.99]), *args)
    terminated = losses.soft_target(jnp.array([1.0]), jnp.array([0.0]), *args)
    np.testing.assert_allclose(truncated, [1.0 + 0.99 * 2.0], rtol=1e-6)
    np.testing.assert_allclose(terminated, [1.0], rtol=1e-6)


def test_critic_actor_alpha_losses_by_hand():
    q = jnp.array([[1.0, 2.0], [0.0, 4.0]])
    target = jnp.array([2.0, 2.0])
    # 0.5 * (mean(1, 0) + mean(4, 4)) = 0.5 * (0.5 + 4)
    np.testing.assert_allclose(losses.critic_loss(q, target), 2.25, rtol=1e-6)
    log_prob = jnp.array([-1.0, 1.0])
    # mean(0.5 * -1 - 0, 0.5 * 1 - 2) = mean(-0.5, -1.5)
    np.testing.assert_allclose(losses.actor_loss(q, log_prob, jnp.array(0.5)), -1.0,
                               rtol=1e-6)
    # -mean(log_alpha * (log_prob - 3)) with log_alpha = 0.5: -0.5 * mean(-4, -2) = 1.5
    np.testing.assert_allclose(losses.alpha_loss(jnp.array(0.5), log_prob, -3.0), 1.5,
                               rtol=1e-6)
    # the temperature's gradient has the sign that raises alpha under low entropy
    grad = jax.grad(losses.alpha_loss)(jnp.array(0.0), jnp.array([5.0]), -1.0)
    assert grad < 0


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=2, max_size=2),
       st.lists(st.floats(-4, 1.5), min_size=2, max_size=2), st.integers(0, 2**16))
def test_squashed_sample_is_finite_and_bounded(mean, log_std, seed):
    mean, log_std = jnp.array(mean, jnp.float32), jnp.array(log_std, jnp.float32)
    action, log_prob = squashed_sample(jax.random.PRNGKey(seed), mean, log_std)
    assert np.isfinite(log_prob) and np.all(np.abs(np.asarray(action)) <= 1)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1.5, 1.5), min_size=2, max_size=2),
       st.lists(st.floats(-2, 0.5), min_size=2, max_size=2), st.integers(0, 2**16))
def test_squashed_log_prob_matches_change_of_variables(mean, log_std, seed):
    """The reference reads the pre-tanh sample back off the action (atanh, float64), so it
    does not share the implementation's noise draw: the density of a = tanh(u) with
    u ~ N(mean, std) is N(u; mean, std) / (1 - a^2). Where |a| nears 1, atanh of a float32
    action is too coarse for a reference, so of 32 draws per example those are left out:
    with |mean| <= 1.5 and std <= 1.65 at least 8 remain, and every one is compared."""
    mean, log_std = jnp.array(mean, jnp.float32), jnp.array(log_std, jnp.float32)
    keys = jax.random.split(jax.random.PRNGKey(seed), 32)
    actions, log_probs = jax.vmap(lambda k: squashed_sample(k, mean, log_std))(keys)
    a = np.asarray(actions, np.float64)
    std = np.exp(np.float64(log_std))
    usable = np.all(np.abs(a) < 0.99, axis=-1)
    assert usable.sum() >= 8, usable.sum()
    u = np.arctanh(a[usable])
    normal = (-0.5 * ((u - np.float64(mean)) / std) ** 2 - np.log(std)
              - 0.5 * math.log(2 * math.pi))
    ref = np.sum(normal - np.log1p(-a[usable] ** 2), axis=-1)
    np.testing.assert_allclose(np.asarray(log_probs)[usable], ref, rtol=1e-4, atol=1e-3)


def test_squashed_log_prob_finite_far_in_the_tails():
    _, log_prob = squashed_sample(jax.random.PRNGKey(0), jnp.array([40.0, -60.0]),
                                  jnp.array([-20.0, 2.0]))
    grads = jax.grad(lambda m: squashed_sample(jax.random.PRNGKey(0), m,
                                               jnp.zeros(2))[1])(jnp.array([40.0, -60.0]))
    assert np.isfinite(log_prob) and np.all(np.isfinite(grads))


# ---- the update ------------------------------------------------------------------------------
def _batch(n=64, obs=2, act=1, seed=0):
    rng = np.random.default_rng(seed)
    f = lambda *s: jnp.asarray(rng.normal(size=s), jnp.float32)  # noqa: E731
    return replay.Transition(obs=f(n, obs), action=jnp.tanh(f(n, act)), reward=f(n),
                             discount=jnp.ones(n), next_obs=f(n, obs))


def test_update_is_deterministic_finite_and_fits_the_critic():
    cfg = config_from("quick", "point", hidden_sizes=(32, 32))
    nets = sac.make_networks(cfg, 1)
    state = sac.init(jax.random.PRNGKey(0), nets, 2, 1)
    batch = _batch()
    update = jax.jit(lambda s, k: sac.update(nets, s, batch, k))
    a, ma = update(state, jax.random.PRNGKey(1))
    b, mb = update(state, jax.random.PRNGKey(1))
    assert all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))
    assert all(np.isfinite(v) for v in jax.tree.leaves(ma))
    first = float(ma["critic_loss"])
    for i in range(200):
        a, m = update(a, jax.random.PRNGKey(i))
    assert float(m["critic_loss"]) < 0.5 * first
    assert int(a.updates) == 201
    # the target critics trail the critics by Polyak averaging: after one more update,
    # target = tau * critic + (1 - tau) * previous target, leaf by leaf
    b, _ = update(a, jax.random.PRNGKey(7))
    tau = cfg.tau
    for before, critic, after in zip(jax.tree.leaves(a.target_critic_params),
                                     jax.tree.leaves(b.critic_params),
                                     jax.tree.leaves(b.target_critic_params)):
        want = tau * np.asarray(critic, np.float64) + (1 - tau) * np.asarray(before, np.float64)
        np.testing.assert_allclose(after, want, rtol=1e-5, atol=1e-7)
    moved = [not np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a.target_critic_params),
                                                       jax.tree.leaves(b.target_critic_params))]
    assert all(moved)
    gap = [float(jnp.max(jnp.abs(t - c))) for t, c in
           zip(jax.tree.leaves(b.target_critic_params), jax.tree.leaves(b.critic_params))]
    assert max(gap) > 0   # and they trail: not a copy of the critics


# ---- config ----------------------------------------------------------------------------------
@pytest.mark.parametrize("field, value, words", [
    ("batch_size", 0, "batch_size"), ("gamma", 1.5, "gamma"), ("semantics", "sss,foo", "foo"),
    ("semantics", "sss,sss", "twice"), ("log_every", 401, "multiple of num_envs"),
    ("learning_starts", 1600, "no training steps"), ("hidden_sizes", (0,), "hidden_sizes"),
    ("driver", "thread", "driver"), ("nonsense", 1, "unknown config field 'nonsense'")])
def test_config_errors_name_the_field(field, value, words):
    with pytest.raises(ConfigError, match=words):
        config_from("quick", "point", **{**SMALL, field: value})


def test_ants_model_is_checked_and_reaches_envs_make_only_where_it_is_not_brax():
    with pytest.raises(ConfigError, match="'ant_model' = 'gym': must be one of brax, gym-start"):
        config_from("crossq", "ant", ant_model="gym")
    with pytest.raises(ConfigError, match="is a model of the ant benchmark, and hopper is not"):
        config_from("crossq", "hopper", ant_model="gym-start")
    # the crossq preset trains on Ant-v5's start; the others, and a run on Brax's own
    # backend (the model is for MJX), on Brax's file as it is
    assert config_from("crossq", "ant").env_options == {"ant_model": "gym-start"}
    assert config_from("crossq", "ant", ant_model="brax").env_options == {}
    assert config_from("paper", "ant").env_options == {} == config_from("quick", "ant").env_options
    assert config_from("crossq", "ant", backend="generalized").ant_model == "brax"
    with pytest.raises(ConfigError, match="ant_model"):
        config_from("crossq", "ant", backend="generalized", ant_model="gym-start")


def test_presets():
    paper = config_from("paper", "swimmer")
    assert (paper.gamma, paper.batch_size, paper.buffer_size, paper.hidden_sizes) == \
        (0.9999, 256, 1_000_000, (256, 256))
    assert (paper.learning_starts, paper.total_steps, paper.tau, paper.utd) == \
        (10_000, 1_000_000, 0.005, 1.0)
    assert config_from("paper", "humanoid").total_steps == 2_000_000
    # crossq's Swimmer: gamma 0.999 and its safety check from 140k steps, both for the
    # paper's spec: off for a spec of one's own, and turning the check off drops its delay
    swim = config_from("crossq", "swimmer")
    assert (swim.gamma, swim.terminate_when_unsafe, swim.terminate_when_unsafe_from) == \
        (0.999, True, 140_000)
    assert not config_from("crossq", "hopper").terminate_when_unsafe
    # crossq's Ant: MJX's solver at 4 iterations, 20 line-search steps; the others: the env's
    assert config_from("crossq", "ant").solver == {"iterations": 4, "ls_iterations": 20}
    from agents.config import describe_solver

    assert describe_solver(config_from("crossq", "ant").solver) == \
        "4 iterations, 20 line-search steps"
    assert config_from("crossq", "hopper").solver == {} == config_from("paper", "ant").solver
    own = config_from("crossq", "swimmer", spec="eventually[0,15](vx > 0.2)")
    assert (own.terminate_when_unsafe, own.terminate_when_unsafe_from) == (False, 0)
    assert config_from("crossq", "swimmer",
                       terminate_when_unsafe=False).terminate_when_unsafe_from == 0
    with pytest.raises(ConfigError, match="preset"):
        config_from("fast", "hopper")


def test_a_spec_of_ones_own_with_a_time_budget_trains_until_the_budget_ends():
    """With --spec and --time-budget-min and no --steps, the budget ends the run: its step
    limit is USER_SPEC_STEPS (a preset's larger count stays); otherwise the preset's."""
    from agents.config import USER_SPEC_STEPS

    spec = "eventually[0,30](vx > 0.5) and always[0,50](z > 0.9)"
    assert USER_SPEC_STEPS == 1_000_000
    for env, preset_steps in (("walker2d", 150_000), ("ant", 200_000)):
        assert config_from("crossq", env).total_steps == preset_steps
        budget = config_from("crossq", env, spec=spec, time_budget_min=30)
        assert budget.total_steps == USER_SPEC_STEPS, env
        assert budget.replay_capacity == 1_000_000     # the preset's buffer, now filled
        # no budget: the preset's count, which keeps a run the same on any machine
        assert config_from("crossq", env, spec=spec).total_steps == preset_steps, env
        # steps given: as given, budget or not
        assert config_from("crossq", env, spec=spec, time_budget_min=30,
                           total_steps=300_000).total_steps == 300_000, env
        # the paper's spec with a budget: the preset's count (its table's runs)
        assert config_from("crossq", env, time_budget_min=30).total_steps == preset_steps
    assert config_from("crossq", "hopper", spec="eventually[0,15](v > 1)",
                       time_budget_min=30).total_steps == USER_SPEC_STEPS
    # a preset that already trains longer keeps its count (the paper's Humanoid: 2M)
    assert config_from("paper", "humanoid", spec=spec, time_budget_min=30).total_steps == (
        2_000_000)


def test_a_spec_of_ones_own_ends_episodes_on_its_safety_part_where_gyms_check_is_the_papers():
    """Walker2d, Ant, Humanoid (gym's check is the paper's safety part): your spec's safety
    part ends training episodes from 50k steps, terminations absorbing; Hopper, HalfCheetah
    (trained without a check) and Swimmer (its check is for its paper spec): no termination,
    the zero value, as the presets train them."""
    from agents.config import USER_SPEC_UNSAFE_FROM

    safe = "eventually[0,30](vx > 0.5) and always[0,50](z > 0.9)"
    for env in ("walker2d", "ant", "humanoid"):
        config = config_from("crossq", env, spec=safe)
        assert (config.terminate_when_unsafe, config.terminate_when_unsafe_from,
                config.termination_value) == (True, USER_SPEC_UNSAFE_FROM, "absorbing"), env
        assert config.terminate_when_unhealthy, env   # gym's own check stays on
        # the paper's spec keeps the preset's settings
        paper = config_from("crossq", env)
        assert (paper.terminate_when_unsafe, paper.termination_value) == (False, "zero"), env
    assert USER_SPEC_UNSAFE_FROM == 50_000
    # no safety part: nothing of it can end an episode, but gym's check still does, and
    # what that termination is worth is the absorbing value
    reach = config_from("crossq", "walker2d", spec="eventually[0,30](vx > 0.5)")
    assert (reach.terminate_when_unsafe, reach.terminate_when_unsafe_from,
            reach.termination_value) == (False, 0, "absorbing")
    for env, spec in (("hopper", "eventually[0,15](v > 1) and always[0,20](z > 0.8)"),
                      ("halfcheetah", "eventually[0,10](v > 2) and always[0,20](abs(a) < 0.5)"),
                      ("swimmer", "eventually[0,15](vx > 0.2) and always[0,20](abs(a1) < 1)")):
        config = config_from("crossq", env, spec=spec)
        assert (config.terminate_when_unsafe, config.terminate_when_unsafe_from,
                config.termination_value) == (False, 0, "zero"), env
    # a field given stays as given
    given = config_from("crossq", "ant", spec=safe, terminate_when_unsafe=False,
                        termination_value="zero")
    assert (given.terminate_when_unsafe, given.termination_value) == (False, "zero")
    assert config_from("crossq", "ant", spec=safe,
                       terminate_when_unsafe_from=10_000).terminate_when_unsafe_from == 10_000
    assert config_from("crossq", "hopper", spec=safe.replace("vx", "v"),
                       terminate_when_unsafe=True).terminate_when_unsafe
    # gym's check off (quick trains without it, or by hand): neither is switched on
    for off in (config_from("quick", "walker2d", spec=safe),
                config_from("crossq", "ant", spec=safe, terminate_when_unhealthy=False)):
        assert not off.terminate_when_unhealthy
        assert (off.terminate_when_unsafe, off.termination_value) == (False, "zero")
    # a spec that does not parse is refused naming it, before anything is built
    with pytest.raises(ConfigError, match="always"):
        config_from("crossq", "walker2d", spec="eventually[0,5](vx > 1) and always[0,5](z >)")


def test_a_spec_of_ones_own_on_a_benchmark_env_is_rewarded_under_unbounded_agm():
    """--spec on a benchmark env: the reward's semantics is USER_SPEC_SEMANTICS where none is
    named; a semantics named stays; the paper's spec and an env of one's own keep the
    preset's SSS."""
    from agents.config import USER_SPEC_SEMANTICS

    assert USER_SPEC_SEMANTICS == ("agm-unbounded",)
    spec = "eventually[0,30](vx > 0.5) and always[0,50](z > 0.9)"
    for env in ("hopper", "walker2d", "ant", "halfcheetah", "humanoid", "swimmer"):
        assert config_from("crossq", env).semantics == ("sss",), env
        assert config_from("crossq", env, spec=spec).semantics == USER_SPEC_SEMANTICS, env
        assert config_from("crossq", env, spec=spec, semantics="lse").semantics == ("lse",)
        assert config_from("crossq", env, spec=spec,
                           semantics=("sss", "agm")).semantics == ("sss", "agm"), env
    # an env of one's own: the preset's (not measured there)
    assert config_from("crossq", "point", spec="eventually[0,3](v > 0.2)").semantics == ("sss",)


def test_a_spec_of_ones_own_on_a_benchmark_env_is_trained_with_room_to_spare():
    """--spec on a benchmark env: the reward reads the spec tightened by USER_SPEC_MARGIN
    where no margin is given; a margin given stays (0 too); the paper's spec and an env of
    one's own keep none."""
    from agents.config import USER_SPEC_MARGIN

    assert USER_SPEC_MARGIN == 0.05
    spec = "eventually[0,30](vx > 0.5) and always[0,50](z > 0.9)"
    for env in ("hopper", "walker2d", "ant", "halfcheetah", "humanoid", "swimmer"):
        assert config_from("crossq", env).spec_margin == 0.0, env
        assert config_from("crossq", env, spec=spec).spec_margin == USER_SPEC_MARGIN, env
        assert config_from("crossq", env, spec=spec, spec_margin=0.0).spec_margin == 0.0, env
        assert config_from("crossq", env, spec=spec, spec_margin=0.2).spec_margin == 0.2, env
    assert config_from("crossq", "point", spec="eventually[0,3](v > 0.2)").spec_margin == 0.0


def test_memory_check_refuses_before_building(monkeypatch):
    from agents import train as run

    monkeypatch.setattr(run, "available_memory", lambda: 1 << 30)
    cfg = config_from("quick", "point", **{**SMALL, "buffer_size": 50_000_000,
                                           "total_steps": 50_000_000})
    with pytest.raises(ConfigError, match="buffer_size.*GiB"):
        run.prepare(cfg)


# ---- the trainer on the point mass --------------------------------------------------------------
@pytest.fixture(scope="module")
def trainer2():
    """One compiled trainer (sss and classical, 2 seeds) shared by the tests below."""
    from agents.train import prepare

    return prepare(config_from("quick", "point", semantics="sss,classical", seeds=2, **SMALL))


def _run_to_end(trainer, runs=None, chunks=None):
    cfg = trainer.config
    runs = trainer.init() if runs is None else runs
    total = cfg.total_steps // cfg.log_every if chunks is None else chunks
    history = []
    for i in range(total):
        runs, acc = trainer.chunk(runs, i * cfg.log_every >= cfg.learning_starts)
        history.append(jax.device_get(acc))
    return runs, history


def _leaves_equal(a, b):
    return all(np.array_equal(np.asarray(x), np.asarray(y))
               for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def _digest(tree) -> str:
    import hashlib

    h = hashlib.sha256()
    for leaf in jax.tree.leaves(tree):
        h.update(np.ascontiguousarray(np.asarray(leaf)).tobytes())
    return h.hexdigest()


_DETERMINISM_CHILD = """
import sys
sys.path.insert(0, ROOT)
from tests.test_agents import SMALL, _digest, _run_to_end
from tests.toy_env import register_point
register_point()
from agents.config import config_from
from agents.train import prepare
trainer = prepare(config_from("quick", "point", semantics="sss,classical", seeds=2, **SMALL))
runs, _ = _run_to_end(trainer, chunks=2)
print(_digest([run.learner for run in runs]))
"""


def test_trainer_is_deterministic_across_processes(trainer2):
    """The same config gives bit-identical learners in a fresh process, with another
    hash seed and its own compile: no dependence on dict or set order, object ids or
    anything else of one process; and the two seeds of the run differ."""
    import subprocess
    import sys

    runs, _ = _run_to_end(trainer2, chunks=2)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    proc = subprocess.run([sys.executable, "-c", _DETERMINISM_CHILD.replace("ROOT", repr(root))],
                          capture_output=True, text=True, timeout=900,
                          env={**os.environ, "PYTHONHASHSEED": "12345"}, cwd=root)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip().splitlines()[-1] == _digest([run.learner for run in runs])
    seed0, seed1 = (jax.tree.map(lambda x, i=i: np.asarray(x)[i], runs[0].learner.actor_params)
                    for i in (0, 1))
    assert not _leaves_equal(seed0, seed1)


def test_vmapped_seeds_equal_separate_runs(trainer2):
    from agents.train import prepare

    both, _ = _run_to_end(trainer2)
    for index, seed in enumerate((0, 1)):
        alone = prepare(config_from("quick", "point", semantics="classical", seeds=1,
                                    seed=seed, **SMALL))
        runs, _ = _run_to_end(alone)
        got = jax.tree.map(lambda x: np.asarray(x)[index], both[1].learner.actor_params)
        want = jax.tree.map(lambda x: np.asarray(x)[0], runs[0].learner.actor_params)
        for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
            np.testing.assert_allclose(g, w, rtol=1e-5, atol=1e-6)


def test_resume_equals_uninterrupted(trainer2, tmp_path):
    from agents.train import train

    cfg = trainer2.config
    _, full = train(cfg, str(tmp_path / "full"), progress=False, trainer=trainer2)
    train(cfg.replace(total_steps=800), str(tmp_path / "cut"), progress=False,
          trainer=trainer2)
    # a killed save leaves only orbax's temporary directory, which a resume ignores
    os.makedirs(tmp_path / "cut" / "checkpoints" / "1200.orbax-checkpoint-tmp-1")
    _, resumed = train(cfg, str(tmp_path / "cut"), resume=True, progress=False,
                       trainer=trainer2)
    assert _leaves_equal(full, resumed)
    rows = (tmp_path / "cut" / "metrics.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 4 * 4   # header + 4 log points x 2 semantics x 2 seeds, no repeats
    assert (tmp_path / "cut" / "policy" / "policy.json").is_file()


def test_terminate_when_unsafe_from_changes_nothing_before_its_step():
    """With ``terminate_when_unsafe_from=800`` the run is the plain one, episode for
    episode, up to env step 800; from there violations of the safety part (here a tight
    |x| < 0.6, which random actions leave often) end episodes: more, shorter ones."""
    from agents.train import prepare

    tight = dict(spec="eventually[0,3](v > 0.2) and always[0,5](abs(x) < 0.6)",
                 safety="always[0,5](abs(x) < 0.6)", semantics="classical", seeds=1,
                 **SMALL)
    histories = []
    for extra in ({}, {"terminate_when_unsafe": True, "terminate_when_unsafe_from": 800}):
        trainer = prepare(config_from("quick", "point", **tight, **extra))
        runs, history = trainer.init(), []
        for i in range(4):                      # random actions only: no update compiled
            runs, acc = trainer.chunk(runs, False, env_steps=i * 400)
            (only,) = jax.device_get(acc)             # one semantics
            history.append({k: float(np.sum(v)) for k, v in only.items()})
        histories.append(history)
    plain, delayed = histories
    assert plain[:2] == delayed[:2]                          # steps 0-800: the same run
    for before, after in zip(plain[2:], delayed[2:]):        # steps 800-1600
        assert after["episodes"] > before["episodes"]
        assert after["episode_length"] / after["episodes"] < \
            before["episode_length"] / max(before["episodes"], 1)
    with pytest.raises(ConfigError, match="terminate_when_unsafe_from.*off"):
        config_from("quick", "point", terminate_when_unsafe_from=800)


def test_loop_driver_equals_scan(trainer2):
    from agents.train import prepare

    loop = prepare(trainer2.config.replace(driver="loop"))
    a, ha = _run_to_end(trainer2, chunks=2)
    b, hb = _run_to_end(loop, chunks=2)
    for x, y in zip(jax.tree.leaves((a, ha)), jax.tree.leaves((b, hb))):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-5)


def test_sharded_over_two_devices_equals_unsharded(tmp_path):
    """The seed axis sharded over two (forced host) devices gives the one-device result."""
    script = tmp_path / "shard.py"
    script.write_text(f"""
import sys, numpy as np, jax
sys.path.insert(0, {os.getcwd()!r})
from tests.toy_env import register_point
register_point()
from agents.config import config_from
from agents.train import prepare
devices = int(sys.argv[2])
trainer = prepare(config_from("quick", "point", semantics="sss", seeds=2, **{SMALL!r}))
assert len(jax.devices()) == devices and (trainer.seed_sharding is not None) == (devices > 1)
runs = trainer.init()
for i in range(3):
    runs, _ = trainer.chunk(runs, i >= 1)
assert len(runs[0].learner.log_alpha.sharding.device_set) == devices
np.save(sys.argv[1], np.concatenate([np.ravel(x) for x in
        jax.tree.leaves(jax.device_get(runs[0].learner.actor_params))]))
""")
    outs = []
    for devices in (2, 1):
        flags = f"--xla_force_host_platform_device_count={devices}"
        env = {**os.environ, "XLA_FLAGS": flags, "JAX_PLATFORMS": "cpu"}
        path = tmp_path / f"out{devices}.npy"
        proc = subprocess.run([sys.executable, str(script), str(path), str(devices)], env=env,
                              capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-2000:]
        outs.append(np.load(path))
    np.testing.assert_allclose(outs[0], outs[1], rtol=1e-5, atol=1e-6)


def test_agent_learns_the_point_mass_spec(trainer2):
    """Trained for 1600 steps the classical policy's spec robustness beats random's."""
    from agents.evaluate import rollout

    runs, history = _run_to_end(trainer2)
    cfg = trainer2.config
    # both seeds' classical policies, averaged: one seed alone is at the mercy of its RNG
    mos = []
    for seed in range(2):
        actor = jax.tree.map(lambda x, s=seed: x[s], runs[1].learner.actor_params)
        trained, _ = rollout(cfg, "classical", actor, 32, jax.random.PRNGKey(5),
                             deterministic=True)
        mos.append(float(np.mean(trained["MoS"])))
    random, _ = rollout(cfg, "classical", None, 32, jax.random.PRNGKey(5), policy="random")
    assert np.mean(mos) > float(np.mean(random["MoS"])) + 0.05, (mos, np.mean(random["MoS"]))
    # the training-time episode returns improved too
    first = history[0][1]["stl_return"][0] / history[0][1]["episodes"][0]
    last = history[-1][1]["stl_return"][0] / history[-1][1]["episodes"][0]
    assert last > first


def test_trainer_stores_true_next_states_and_cuts_bootstraps_only_at_terminations():
    """The trainer's own wiring, on a point mass that terminates at |x| > 0.3 and truncates
    every 5 steps: in the replay buffer, next_obs is the physics step from (obs, action),
    also at episode ends (the terminal state, not the reset one), and discount is
    gamma^m, 0 exactly at terminations and gamma at truncations."""
    import envs
    from agents.train import prepare
    from tests.toy_env import POINT_SPEC, PointMass, point_signals

    if "point_tight" not in envs.brax_envs._REGISTERED:
        envs.register("point_tight", lambda: PointMass(limit=0.3), POINT_SPEC, point_signals,
                      ("x", "v", "u"))
    config = config_from("quick", "point_tight", total_steps=400, learning_starts=200,
                         log_every=200, num_envs=4, updates_per_step=1, hidden_sizes=(8, 8),
                         batch_size=16, episode_length=5, buffer_size=1000, gamma=0.9)
    trainer = prepare(config)
    runs, _ = trainer.chunk(trainer.init(), False)
    buffer = jax.tree.map(lambda x: x[0], runs[0].buffer)      # the one seed
    size = int(buffer.size)
    stored = jax.tree.map(lambda x: x[:size], buffer.data)
    # the observations the references name (agents/buffer.py stores each once)
    data = replay.Transition(obs=np.asarray(replay.observations(buffer, stored.obs)),
                             action=np.asarray(stored.action), reward=np.asarray(stored.reward),
                             discount=np.asarray(stored.discount),
                             next_obs=np.asarray(replay.observations(buffer, stored.next_obs)))
    assert size == 200
    x, v = data.obs[:, 0], data.obs[:, 1]
    dt = 0.1
    v_next = v + dt * data.action[:, 0]
    np.testing.assert_allclose(data.next_obs[:, 1], v_next, atol=1e-6)
    np.testing.assert_allclose(data.next_obs[:, 0], x + dt * v_next, atol=1e-6)
    terminated = np.abs(data.next_obs[:, 0]) > 0.3
    assert 5 < terminated.sum() < size - 50   # both kinds of episode end occur
    np.testing.assert_array_equal(data.discount[terminated], 0.0)
    np.testing.assert_allclose(data.discount[~terminated], 0.9, rtol=1e-6)
    # the episodes are at most 5 steps long: truncations did happen, and bootstrap
    starts = np.abs(data.obs[:, 1]) == 0.0   # a reset state has zero velocity
    assert starts.sum() >= size // 5


def test_checkpoint_tree_with_zero_size_leaves(tmp_path):
    """MJX states hold zero-size arrays, which orbax refuses: they are left out and rebuilt."""
    from agents.checkpoints import checkpointer as _checkpointer, nonempty_leaves, rebuild

    tree = {"a": jnp.arange(3.0), "empty": jnp.zeros((2, 0)), "b": (jnp.ones(2, jnp.int32),)}
    manager = _checkpointer(str(tmp_path))
    import orbax.checkpoint as ocp

    manager.save(1, args=ocp.args.Composite(state=ocp.args.StandardSave(nonempty_leaves(tree))))
    manager.wait_until_finished()
    abstract = jax.eval_shape(lambda: tree)
    got = manager.restore(1, args=ocp.args.Composite(
        state=ocp.args.StandardRestore(nonempty_leaves(abstract))))["state"]
    back = rebuild(abstract, got)
    assert jax.tree.structure(back) == jax.tree.structure(tree)
    assert _leaves_equal(back, tree) and back["empty"].shape == (2, 0)


def test_memory_check_refuses_buffers_over_90_percent_of_free_memory(monkeypatch):
    """The refusal's threshold and message; what memory_needed counts is checked against a
    measured peak RSS in tests/test_memory.py."""
    import agents.train as train_module

    config = config_from("crossq", "hopper", semantics=("sss", "classical"))
    need = train_module.memory_needed(config, 11, 3)
    # the buffers hold total_steps transitions, not buffer_size (a run writes no more)
    assert need < 0.3 * train_module.memory_needed(config.replace(total_steps=10**6), 11, 3)
    monkeypatch.setattr(train_module, "available_memory", lambda: int(need / 0.9) + 1)
    train_module.check_memory(config, 11, 3)                  # just under 90%: accepted
    monkeypatch.setattr(train_module, "available_memory", lambda: int(need / 0.9) - 4096)
    with pytest.raises(ConfigError, match="'buffer_size' = 1000000: 2 replay buffers of "
                                          r"200,000 transitions need about .* more than 90%"):
        train_module.check_memory(config, 11, 3)
    monkeypatch.setattr(train_module, "available_memory", lambda: None)   # unknown: no check
    train_module.check_memory(config, 11, 3)
