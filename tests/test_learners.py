"""CrossQ, n-step returns and the policy delay against independent references: batch
renormalisation against a NumPy float64 formula, n-step transitions against a plain
loop over whole episodes (hypothesis), CrossQ's critic step against a hand-assembled
loss, the policy delay against the updates it must skip, and the trainer's wiring on the
point mass (CrossQ + n-step + delay: vmapped seeds == separate runs, resume == uninterrupted)."""


import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents import buffer as replay
from agents import nstep, sac
from agents.config import ConfigError, config_from
from agents.networks import BatchRenorm, squashed_sample
from tests.toy_env import register_point

register_point()

SMALL = dict(total_steps=1600, learning_starts=400, log_every=400, num_envs=4,
             hidden_sizes=(32, 32), batch_size=64, episode_length=50, buffer_size=5000,
             updates_per_step=2, checkpoint_every=800)


# ---- batch renormalisation ---------------------------------------------------------------------
def _renorm_reference(x, mean, var, r_max, d_max, eps, warm):
    x = np.asarray(x, np.float64)
    mu_b, var_b = x.mean(0), x.var(0)
    std_b, std = np.sqrt(var_b + eps), np.sqrt(var + eps)
    r = np.clip(std_b / std, 1 / r_max, r_max) if warm else 1.0
    d = np.clip((mu_b - mean) / std, -d_max, d_max) if warm else 0.0
    return (x - mu_b) / std_b * r + d, mu_b, var_b


@pytest.mark.parametrize("warm", [False, True])
def test_batch_renorm_matches_the_formula(warm):
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.normal(2.0, 3.0, size=(64, 5)), jnp.float32)
    layer = BatchRenorm(momentum=0.9, warmup_steps=0 if warm else 10)
    variables = layer.init(jax.random.PRNGKey(0), x)
    stats = dict(variables["batch_stats"])
    stats["mean"] = jnp.asarray(rng.normal(size=5), jnp.float32)   # running statistics away
    stats["var"] = jnp.asarray(rng.uniform(0.5, 20, size=5), jnp.float32)  # from the batch's
    variables = {**variables, "batch_stats": stats}
    y, changed = layer.apply(variables, x, train=True, mutable=["batch_stats"])
    want, mu_b, var_b = _renorm_reference(x, np.float64(stats["mean"]),
                                          np.float64(stats["var"]), 3.0, 5.0, 1e-3, warm)
    np.testing.assert_allclose(y, want, rtol=1e-4, atol=1e-4)
    new = changed["batch_stats"]
    np.testing.assert_allclose(new["mean"], 0.9 * np.float64(stats["mean"]) + 0.1 * mu_b,
                               rtol=1e-5)
    np.testing.assert_allclose(new["var"], 0.9 * np.float64(stats["var"]) + 0.1 * var_b,
                               rtol=1e-5)
    assert int(new["steps"]) == 1
    # out of training: the running statistics, and nothing changes
    z = layer.apply(variables, x)
    np.testing.assert_allclose(z, (np.float64(x) - np.float64(stats["mean"]))
                               / np.sqrt(np.float64(stats["var"]) + 1e-3), rtol=1e-4,
                               atol=1e-4)


def test_batch_renorm_corrections_carry_no_gradient():
    """r and d are constants in the backward pass: the gradient of sum(y * w) is that of
    plain batch normalisation scaled by r."""
    rng = np.random.default_rng(1)
    x = jnp.asarray(rng.normal(size=(32, 3)), jnp.float32)
    w = jnp.asarray(rng.normal(size=(32, 3)), jnp.float32)
    layer = BatchRenorm(warmup_steps=0)
    variables = layer.init(jax.random.PRNGKey(0), x)
    stats = {**variables["batch_stats"], "var": jnp.full(3, 4.0)}   # r = clip(std_b / 2)
    variables = {**variables, "batch_stats": stats}

    def f(x):
        y, _ = layer.apply(variables, x, train=True, mutable=["batch_stats"])
        return jnp.sum(y * w)

    def plain(x):
        mu = jnp.mean(x, 0)
        return jnp.sum((x - mu) / jnp.sqrt(jnp.var(x, 0) + 1e-3) * w)

    r = np.clip(np.sqrt(np.var(np.float64(x), 0) + 1e-3) / np.sqrt(4.0 + 1e-3), 1 / 3, 3)
    np.testing.assert_allclose(jax.grad(f)(x), jax.grad(plain)(x) * r, rtol=1e-4, atol=1e-5)


# ---- n-step returns ------------------------------------------------------------------------------
def _nstep_reference(steps, n, gamma, absorbing=False):
    """Every written transition, from whole episodes: a plain loop. ``steps`` is a list of
    (reward, terminated, truncated, valid); returns (start, reward, discount, boot_index).
    With ``absorbing`` a terminated episode's trace goes on after its end, its last reward
    (where negative) repeated, summed over 400 steps (0.9^400 < 1e-18)."""
    out, episode = [], []

    def flush(episode, bootstrap_from, terminated):
        for j in range(len(episode)):
            ret = sum(gamma ** (k - j) * episode[k][1] for k in range(j, len(episode)))
            m = len(episode) - j
            if absorbing and terminated:
                ret += sum(gamma ** (m + k) * min(episode[-1][1], 0.0) for k in range(400))
            out.append((episode[j][0], ret, gamma ** m * (1 - terminated), bootstrap_from))

    for t, (reward, terminated, truncated, valid) in enumerate(steps):
        if not valid:
            if episode:
                flush(episode, episode[-1][0], 0.0)
            episode = []
            continue
        episode.append((t, reward))
        if terminated or truncated:
            flush(episode, t, float(terminated))
            episode = []
        elif len(episode) == n:
            j0 = episode[0][0]
            ret = sum(gamma ** k * episode[k][1] for k in range(n))
            out.append((j0, ret, gamma ** n, t))
            episode = episode[1:]
    return out


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 4), st.lists(st.tuples(st.floats(-5, 5), st.booleans(), st.booleans(),
                                            st.booleans()), min_size=1, max_size=25),
       st.booleans())
def test_nstep_matches_whole_episode_loop(n, raw, absorbing):
    gamma = 0.9
    steps = [(r, term and u % 3 == 0, trunc and u % 4 == 0, not (valid is False and u % 5 == 0))
             for u, (r, term, trunc, valid) in enumerate(raw)]
    want = _nstep_reference(steps, n, gamma, absorbing)
    push = jax.jit(lambda p, *x: nstep.push(p, *x, gamma=gamma, absorbing=absorbing))
    pending = nstep.init(n, 1, 1)
    got = []
    for t, (reward, terminated, truncated, valid) in enumerate(steps):
        # obs = t marks the step; next_obs = t + 0.5 marks "the state after step t"
        pending, out, mask = push(pending, jnp.array([t], jnp.float32),
                                  jnp.array([0.0]), jnp.float32(reward),
                                  jnp.float32(terminated), jnp.array([t + 0.5], jnp.float32),
                                  jnp.asarray(terminated or truncated), jnp.asarray(valid))
        for j in np.flatnonzero(np.asarray(mask)):
            got.append((int(out.obs[j, 0]), float(out.reward[j]), float(out.discount[j]),
                        int(out.next_obs[j, 0] - 0.5)))
    assert sorted(x[0] for x in got) == sorted(x[0] for x in want)
    for g, w in zip(sorted(got), sorted(want)):
        assert g[0] == w[0] and g[3] == w[3], (g, w)
        np.testing.assert_allclose(g[1:3], w[1:3], rtol=1e-5, atol=1e-5)


def test_nstep_by_hand():
    """n = 3, gamma = 0.5: r = 1, 2, 4, then a termination at the 4th step (r = 8)."""
    push = jax.jit(lambda p, *x: nstep.push(p, *x, gamma=0.5))
    pending = nstep.init(3, 1, 1)
    written = []
    for t, (r, term) in enumerate([(1.0, 0), (2.0, 0), (4.0, 0), (8.0, 1)]):
        pending, out, mask = push(pending, jnp.array([float(t)]), jnp.zeros(1),
                                  jnp.float32(r), jnp.float32(term), jnp.array([t + 1.0]),
                                  jnp.asarray(bool(term)), jnp.asarray(True))
        written += [(float(out.obs[j, 0]), float(out.reward[j]), float(out.discount[j]),
                     float(out.next_obs[j, 0])) for j in np.flatnonzero(np.asarray(mask))]
    assert written == [(0.0, 1 + 1 + 1, 0.125, 3.0),     # 1 + 0.5*2 + 0.25*4, gamma^3, s3
                       (1.0, 2 + 2 + 2, 0.0, 4.0),       # 2 + 0.5*4 + 0.25*8, terminated
                       (2.0, 4 + 4, 0.0, 4.0), (3.0, 8.0, 0.0, 4.0)]
    assert int(pending.count) == 0


def test_absorbing_termination_by_hand():
    """gamma = 0.5, n = 2: r = 1, then -3 at a termination. The absorbing state repeats -3:
    -3 (0.5 + 0.25 + ...) = -3 after the last step; a positive last reward adds nothing."""
    push = jax.jit(lambda p, *x: nstep.push(p, *x, gamma=0.5, absorbing=True))

    def written(rewards):
        pending, rows = nstep.init(2, 1, 1), []
        for t, r in enumerate(rewards):
            term = t == len(rewards) - 1
            pending, out, mask = push(pending, jnp.array([float(t)]), jnp.zeros(1),
                                      jnp.float32(r), jnp.float32(term), jnp.array([t + 1.0]),
                                      jnp.asarray(term), jnp.asarray(True))
            rows += [(float(out.reward[j]), float(out.discount[j]))
                     for j in np.flatnonzero(np.asarray(mask))]
        return rows

    # from step 0: 1 + 0.5 (-3) + 0.25 (-3 / 0.5) = -2; from step 1: -3 + 0.5 (-3 / 0.5) = -6
    assert written([1.0, -3.0]) == [(-2.0, 0.0), (-6.0, 0.0)]
    assert written([1.0, 2.0]) == [(2.0, 0.0), (2.0, 0.0)]     # as with the zero value
    # the flag is the config's termination_value; any other word is refused by name
    assert config_from("crossq", "hopper", termination_value="absorbing").termination_value \
        == "absorbing"
    with pytest.raises(ConfigError, match="termination_value"):
        config_from("crossq", "hopper", termination_value="none")


# ---- CrossQ ----------------------------------------------------------------------------------------
def _batch(n=64, obs=2, act=1, seed=0):
    rng = np.random.default_rng(seed)
    f = lambda *s: jnp.asarray(rng.normal(size=s), jnp.float32)  # noqa: E731
    return replay.Transition(obs=f(n, obs), action=jnp.tanh(f(n, act)), reward=f(n),
                             discount=jnp.full(n, 0.99), next_obs=f(n, obs))


def _crossq_nets(**kw):
    cfg = config_from("crossq", "point", hidden_sizes=(16, 16), **kw)
    return cfg, sac.make_networks(cfg, 1)


def test_crossq_critic_step_is_the_joint_train_mode_loss():
    """The critic gradient equals that of a loss assembled by hand: one train-mode pass over
    [(s, a); (s', a')], the second half's soft value as a constant target."""
    cfg, nets = _crossq_nets()
    state = sac.init(jax.random.PRNGKey(0), nets, 2, 1)
    assert state.target_critic_params == {} and "batch_stats" in state.critic_params
    batch, key = _batch(), jax.random.PRNGKey(3)
    new, metrics = sac.update(nets, state, batch, key, actor_step=False)

    next_key, _ = jax.random.split(key)
    mean, log_std = nets.actor.apply(state.actor_params, batch.next_obs)  # running stats
    next_action, next_log_prob = squashed_sample(next_key, mean, log_std)
    alpha = 1.0

    def by_hand(params):
        both, _ = nets.critic.apply({**state.critic_params, "params": params},
                                    jnp.concatenate([batch.obs, batch.next_obs]),
                                    jnp.concatenate([batch.action, next_action]),
                                    train=True, mutable=["batch_stats"])
        q, next_q = both[:, :64], jax.lax.stop_gradient(both[:, 64:])
        y = batch.reward + batch.discount * (jnp.min(next_q, 0) - alpha * next_log_prob)
        return 0.5 * jnp.sum(jnp.mean((q - y) ** 2, axis=-1))

    loss, grads = jax.value_and_grad(by_hand)(state.critic_params["params"])
    np.testing.assert_allclose(metrics["critic_loss"], loss, rtol=1e-5)
    # Adam's first step moves each parameter by about -lr * sign(grad)
    moved = jax.tree.map(lambda a, b: a - b, new.critic_params["params"],
                         state.critic_params["params"])
    for step, g in zip(jax.tree.leaves(moved), jax.tree.leaves(grads)):
        big = np.abs(np.asarray(g)) > 1e-4
        np.testing.assert_allclose(np.asarray(step)[big], -cfg.critic_lr * np.sign(g)[big],
                                   rtol=1e-2)
    # the running statistics of the critic moved (train mode), the actor's did not
    assert not np.allclose(new.critic_params["batch_stats"]["Vmap_Critic_0"]["MLP_0"]
                           ["BatchRenorm_0"]["mean"], 0.0)
    assert jax.tree.all(jax.tree.map(np.array_equal, new.actor_params, state.actor_params))


def test_policy_delay_skips_the_actor_and_temperature():
    _, nets = _crossq_nets()
    state = sac.init(jax.random.PRNGKey(0), nets, 2, 1)
    update = jax.jit(lambda s, k, a: sac.update(nets, s, _batch(), k, a))
    skipped, ms = update(state, jax.random.PRNGKey(1), jnp.asarray(False))
    stepped, mt = update(state, jax.random.PRNGKey(1), jnp.asarray(True))
    same = lambda a, b: jax.tree.all(jax.tree.map(np.array_equal, a, b))  # noqa: E731
    assert same(skipped.actor_params, state.actor_params)
    assert same(skipped.actor_opt_state, state.actor_opt_state)
    assert float(skipped.log_alpha) == float(state.log_alpha)
    assert float(ms["actor_loss"]) == 0.0 and float(mt["actor_loss"]) != 0.0
    assert not same(stepped.actor_params, state.actor_params)
    assert float(stepped.log_alpha) != float(state.log_alpha)
    # the critic step is the same either way
    assert same(skipped.critic_params, stepped.critic_params)


def test_sac_polyak_averages_the_target_critics():
    cfg = config_from("quick", "point", hidden_sizes=(8,), tau=0.25)
    nets = sac.make_networks(cfg, 1)
    state = sac.init(jax.random.PRNGKey(0), nets, 2, 1)
    new, _ = sac.update(nets, state, _batch(), jax.random.PRNGKey(1))
    want = jax.tree.map(lambda c, t: 0.25 * c + 0.75 * t, new.critic_params,
                        state.target_critic_params)
    for g, w in zip(jax.tree.leaves(new.target_critic_params), jax.tree.leaves(want)):
        np.testing.assert_allclose(g, w, rtol=1e-6, atol=1e-7)
    moved = [not np.allclose(a, b) for a, b in zip(jax.tree.leaves(new.target_critic_params),
                                                     jax.tree.leaves(state.target_critic_params))]
    assert any(moved)


@pytest.mark.parametrize("field, value, words", [
    ("algorithm", "td3", "algorithm"), ("n_step", 0, "n_step"),
    ("policy_delay", 0, "policy_delay"), ("adam_beta1", 1.0, "adam_beta1"),
    ("spec_form", "rtamt", "spec_form"), ("eval_every", -1, "eval_every"),
    ("time_budget_min", -1.0, "time_budget_min"), ("time_budget_min", float("nan"), "minutes"),
    ("critic_hidden_sizes", (0,), "critic_hidden_sizes"),
    ("eval_episode_length", -1, "eval_episode_length")])
def test_new_config_errors_name_the_field(field, value, words):
    with pytest.raises(ConfigError, match=words):
        config_from("quick", "point", **{**SMALL, field: value})


def test_scored_episodes_take_eval_episode_length_steps():
    """Training episodes of episode_length steps, scored ones of eval_episode_length (when
    set): evaluation's rollouts (during training and jaxstl evaluate) take the latter."""
    from agents.evaluate import rollout

    cfg = config_from("quick", "point", **SMALL)
    assert cfg.scored_steps == cfg.episode_length == 50
    cfg = cfg.replace(eval_episode_length=30)
    assert cfg.scored_steps == 30
    metrics, traces = rollout(cfg, "classical", None, 3, jax.random.PRNGKey(0), policy="random",
                              signals=("x",))
    assert traces["robustness"].shape == traces["signal/x"].shape == (3, 30)
    # the run's own reward, per step: what stl_return sums; under Classical it is the
    # Classical robustness MoS averages, computed by the env's monitor, under SSS it is not
    alive = np.asarray(traces["alive"])
    np.testing.assert_allclose(np.where(alive, traces["reward"], 0).sum(axis=1),
                               metrics["stl_return"], rtol=1e-5)
    np.testing.assert_allclose(traces["reward"][alive], traces["robustness"][alive], rtol=1e-6)
    _, sss = rollout(cfg, "sss", None, 3, jax.random.PRNGKey(0), policy="random")
    np.testing.assert_array_equal(sss["robustness"], traces["robustness"])
    assert not np.allclose(sss["reward"][alive], traces["reward"][alive])
    assert np.all(np.asarray(metrics["length"]) <= 30)
    # a traced signal the env lacks, or an unknown kind of policy, is refused by name
    with pytest.raises(ValueError, match="point has no signal 'speed'"):
        rollout(cfg, "classical", None, 3, jax.random.PRNGKey(0), signals=("speed",))
    with pytest.raises(ValueError, match="'greedy'"):
        rollout(cfg, "classical", None, 3, jax.random.PRNGKey(0), policy="greedy")


def test_describe_training_names_what_differs_from_the_defaults():
    from agents.config import describe_training

    hopper = describe_training(config_from("crossq", "hopper"))
    assert hopper == "crossq [256, 256] n=3, UTD 0.5, reward spec as-coded"
    swimmer = describe_training(config_from("crossq", "swimmer", time_budget_min=20))
    assert swimmer == ("crossq [256, 256] n=3, UTD 0.5, reward spec as-coded, gamma 0.999, "
                       "episodes ended at a safety violation in training from 140,000 env "
                       "steps on, 20-min budget")
    ant = describe_training(config_from("crossq", "ant", episode_length=200,
                                        eval_episode_length=1000, ant_model="gym-start"))
    assert ant.endswith("gym's termination on in training, MJX solver 4 iterations, 20 "
                        "line-search steps, Ant model gym-start, training episodes of 200 "
                        "steps, scored ones of 1,000")
    # Ant's model is said even where it is the plain default, as it is not the preset's
    brax = describe_training(config_from("crossq", "ant", ant_model="brax"))
    assert brax.endswith("20 line-search steps, Ant model brax")


def test_crossq_preset():
    cfg = config_from("crossq", "hopper")
    assert (cfg.algorithm, cfg.policy_delay, cfg.adam_beta1, cfg.actor_lr, cfg.critic_lr) == \
        ("crossq", 3, 0.5, 1e-3, 1e-3)
    # two envs, one update per step of both: UTD 0.5 (results/satisfy/README.md)
    assert (cfg.num_envs, cfg.updates_per_step, cfg.utd, cfg.hidden_sizes, cfg.batch_size) == \
        (2, 1, 0.5, (256, 256), 256)
    assert cfg.terminate_when_unhealthy is False
    # on where gym's health check is the spec's safety part (EnvSpec.health_is_safety)
    assert [config_from("crossq", e).terminate_when_unhealthy
            for e in ("walker2d", "ant", "humanoid", "halfcheetah", "swimmer")] == \
        [True, True, True, False, False]
    assert config_from("crossq", "point").terminate_when_unhealthy is False
    # fixed env steps (no time budget): Walker2d's and HalfCheetah's physics cost more per step
    assert [config_from("crossq", e).total_steps for e in ("hopper", "walker2d", "halfcheetah")] \
        == [200_000, 150_000, 150_000]
    assert (cfg.time_budget_min, cfg.eval_every) == (0.0, 10_000)
    # trained on the spec as the paper's code read it; the other presets keep it as written
    assert cfg.spec_form == "as-coded"
    assert config_from("quick", "hopper").spec_form == "as-written"
    # every env on its own backend by default (Brax's Swimmer: generalized only)
    assert config_from("crossq", "swimmer").env_backend is None


@pytest.mark.parametrize("preset", ["crossq", "paper", "quick"])
@pytest.mark.parametrize("env, spellings", [
    ("ant", ["Ant", "ANT", "Ant-v5", "ant_v5"]),
    ("humanoid", ["Humanoid", "Humanoid-v5"]),
    ("halfcheetah", ["HalfCheetah", "HalfCheetah-v5", "half_cheetah"]),
    ("walker2d", ["Walker2d-v5"]), ("swimmer", ["Swimmer"]), ("hopper", ["Hopper-v5"])])
def test_every_spelling_of_an_env_gets_its_canonical_config(preset, env, spellings):
    # a preset's per-env rules (solver, termination, steps) key on the canonical name: a
    # name as typed once got Ant none of them (issue 33, defect 1)
    canonical = config_from(preset, env)
    for name in spellings:
        assert config_from(preset, name) == canonical, name


def test_a_run_directory_of_an_alias_loads_canonical(tmp_path):
    import json

    from agents.rundir import load_config

    values = config_from("crossq", "ant").to_dict()
    (tmp_path / "config.json").write_text(json.dumps({**values, "env": "Ant-v5"}))
    assert load_config(str(tmp_path)).env == "ant"


def test_the_paper_distance_follows_the_canonical_name():
    from agents.evaluate import _distance

    signals = {"x": jnp.asarray(3.0), "y": jnp.asarray(4.0)}
    assert float(_distance(config_from("crossq", "Ant-v5").env, signals)) == 5.0


# ---- the trainer's wiring on the point mass ----------------------------------------------------------
CROSSQ_SMALL = dict(SMALL, algorithm="crossq", n_step=3, policy_delay=3, adam_beta1=0.5,
                    renorm_warmup=100)


@pytest.fixture(scope="module")
def crossq2():
    from agents.train import prepare

    return prepare(config_from("quick", "point", semantics="sss", seeds=2, **CROSSQ_SMALL))


def _run(trainer, chunks=None):
    cfg = trainer.config
    runs = trainer.init()
    for i in range(cfg.total_steps // cfg.log_every if chunks is None else chunks):
        runs, _ = trainer.chunk(runs, i * cfg.log_every >= cfg.learning_starts,
                                i * cfg.log_every)
    return runs


def test_crossq_vmapped_seeds_equal_separate_runs(crossq2):
    from agents.train import prepare

    both = _run(crossq2)
    for index, seed in enumerate((0, 1)):
        alone = prepare(config_from("quick", "point", semantics="sss", seeds=1, seed=seed,
                                    **CROSSQ_SMALL))
        runs = _run(alone)
        got = jax.tree.map(lambda x: np.asarray(x)[index], both[0].learner.actor_params)
        want = jax.tree.map(lambda x: np.asarray(x)[0], runs[0].learner.actor_params)
        for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
            np.testing.assert_allclose(g, w, rtol=1e-4, atol=1e-5)
    # the actor stepped once every 3 critic updates: 1200 steps / 4 envs * 2 updates = 600
    assert int(both[0].learner.updates[0]) == 600
    renorm = both[0].learner.actor_params["batch_stats"]["MLP_0"]["BatchRenorm_0"]["steps"]
    assert int(renorm[0]) == 200


def test_renorm_warmup_counts_env_steps(crossq2):
    """``renorm_warmup`` is in env steps of learning: after exactly that many, the actor's
    and the critics' batch-renorm layers have both trained as many times as their
    thresholds, so both switch their corrections on at the next call, together."""
    cfg = crossq2.config
    runs = _run(crossq2, chunks=2)          # learning_starts 400, then 400 env steps
    learned = 2 * cfg.log_every - cfg.learning_starts
    actor = runs[0].learner.actor_params["batch_stats"]["MLP_0"]["BatchRenorm_0"]["steps"]
    critic = jax.tree.leaves(runs[0].learner.critic_params["batch_stats"])
    critic_steps = {int(v) for x in critic if np.asarray(x).dtype == np.int32
                    for v in np.asarray(x).ravel()}
    assert len(critic_steps) == 1            # every critic layer, both twins
    assert cfg.replace(renorm_warmup=learned).renorm_warmup_calls == \
        (int(actor[0]), critic_steps.pop())
    # the crossq preset: UTD 0.5, actor every 3rd update: 100k env steps = 50k critic calls
    assert config_from("crossq", "hopper").renorm_warmup_calls == (16_667, 50_000)


def test_crossq_resume_and_best_policy(crossq2, tmp_path):
    """Resume == uninterrupted with CrossQ + n-step + delay; evaluations during training
    land in metrics.csv and keep policy/best/, which evaluate loads."""
    import csv
    import json

    from agents.policies import load_policy
    from agents.train import train
    from tests.reference import best_evaluation

    cfg = crossq2.config.replace(eval_every=700, eval_episodes=3)   # at 800, 1600 (+ end)
    _, full = train(cfg, str(tmp_path / "full"), progress=False, trainer=crossq2)
    train(cfg.replace(total_steps=800), str(tmp_path / "cut"), progress=False, trainer=crossq2)
    _, resumed = train(cfg, str(tmp_path / "cut"), resume=True, progress=False,
                       trainer=crossq2)
    for x, y in zip(jax.tree.leaves(full), jax.tree.leaves(resumed)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    with open(tmp_path / "full" / "metrics.csv") as fh:
        rows = list(csv.DictReader(fh))
    evaluated = [r for r in rows if r["eval_MoS"] != ""]
    assert [int(r["env_steps"]) for r in evaluated] == [800, 800, 1600, 1600]
    assert all(r["alpha_loss"] != "" for r in rows if int(r["env_steps"]) > 400)
    meta = json.loads((tmp_path / "full" / "policy" / "best" / "policy.json").read_text())
    chosen = meta["chosen"]
    assert set(chosen) == {"sss/seed0", "sss/seed1"}
    for label, entry in chosen.items():
        seed_rows = [r for r in evaluated if f"sss/seed{r['seed']}" == label]
        evaluations = [{k: float(r["eval_" + k]) for k in ("SAT", "MoS", "DC")}
                       for r in seed_rows]
        best = seed_rows[best_evaluation(evaluations, cfg.best_tie_band)]
        assert entry["env_steps"] == int(best["env_steps"])
    _, _, params = load_policy(str(tmp_path / "full"), which="best")
    assert len(params["sss"]) == 2 and "batch_stats" in params["sss"][0]
    assert (tmp_path / "full" / "policy" / "policy.json").is_file()
    from agents.rundir import policy_dir
    from jaxstl.atomic import is_temporary

    run = tmp_path / "full"
    live = os.path.basename(os.path.realpath(policy_dir(str(run))))
    assert sorted(n for n in os.listdir(run) if n.startswith("policy")) == ["policy", live]
    assert not [n for _, dirs, files in os.walk(run) for n in dirs + files if is_temporary(n)]


def test_time_budget_stops_at_the_next_log_point_and_resumes(crossq2, tmp_path, monkeypatch):
    """A spent time budget ends the run at the next log point as total_steps would (its
    evaluation, checkpoint and policy written); resumed without a budget, the run equals the
    uninterrupted one. The clock is faked: about 1 s per chunk, until the budget is spent."""
    import csv
    import json
    import types

    from agents import train as train_module

    clock = types.SimpleNamespace(now=0.0)

    def perf_counter():  # a millisecond per reading; the budget is spent only by `tick`
        clock.now += 1e-3
        return clock.now

    monkeypatch.setattr(train_module, "time", types.SimpleNamespace(perf_counter=perf_counter))

    def tick(done_steps, rows):  # after the log point at 800 steps the budget is spent
        clock.now += 1.0 if done_steps < 800 else 3600.0

    cfg = crossq2.config.replace(eval_every=700, eval_episodes=3)
    _, full = train_module.train(cfg, str(tmp_path / "full"), progress=False, trainer=crossq2)
    cut = str(tmp_path / "cut")
    train_module.train(cfg.replace(time_budget_min=1.0), cut, progress=False, trainer=crossq2,
                       on_chunk=tick)
    with open(os.path.join(cut, "metrics.csv")) as fh:
        rows = list(csv.DictReader(fh))
    assert sorted({int(r["env_steps"]) for r in rows}) == [400, 800, 1200]
    # evaluated at 800 (eval_every) and at the stop (1200), as at a run's end
    assert sorted({int(r["env_steps"]) for r in rows if r["eval_MoS"] != ""}) == [800, 1200]
    meta = json.loads((tmp_path / "cut" / "policy" / "policy.json").read_text())
    assert meta["env_steps"] == 1200
    assert (tmp_path / "cut" / "checkpoints" / "1200").is_dir()
    # a budget already spent: nothing more runs, and the user is told why
    with pytest.warns(UserWarning, match="time budget .* is spent at 1,200 env steps"):
        stopped = train_module.train(cfg.replace(time_budget_min=1.0), cut, resume=True,
                                     progress=False, trainer=crossq2)[1]
    with open(os.path.join(cut, "metrics.csv")) as fh:
        assert len(list(csv.DictReader(fh))) == len(rows)
    _, resumed = train_module.train(cfg, cut, resume=True, progress=False, trainer=crossq2,
                                    on_chunk=tick)
    for x, y in zip(jax.tree.leaves(full), jax.tree.leaves(resumed)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert not all(np.array_equal(np.asarray(x), np.asarray(y))
                   for x, y in zip(jax.tree.leaves(full), jax.tree.leaves(stopped)))


def test_time_budget_ends_the_run_within_it(crossq2, tmp_path, monkeypatch):
    """The run ends at the last log point from which another chunk would not fit: with
    chunks of 50 s (fake clock) and 1 minute per run (two seeds in turn: 120 s), it stops at
    the second chunk (100 s), not after the budget; its last row's clock is within it."""
    import csv
    import types

    from agents import train as train_module

    clock = types.SimpleNamespace(now=0.0)
    monkeypatch.setattr(train_module, "time",
                        types.SimpleNamespace(perf_counter=lambda: clock.now))
    chunk = crossq2.chunk

    def slow_chunk(*args):
        clock.now += 50.0
        return chunk(*args)

    monkeypatch.setattr(crossq2, "chunk", slow_chunk)
    assert crossq2.runs_in_turn == 2
    cfg = crossq2.config.replace(time_budget_min=1.0)
    train_module.train(cfg, str(tmp_path), progress=False, trainer=crossq2)
    with open(os.path.join(tmp_path, "metrics.csv")) as fh:
        rows = list(csv.DictReader(fh))
    assert sorted({int(r["env_steps"]) for r in rows}) == [400, 800]
    assert max(float(r["wall_s"]) for r in rows) <= 120.0
    assert (tmp_path / "checkpoints" / "800").is_dir()


def test_one_resume_check_for_train_and_compare():
    from agents.rundir import RESUMABLE_FIELDS, resume_config

    saved = config_from("quick", "point", **SMALL)
    assert resume_config(saved, {"total_steps": 3200, "batch_size": 64}, "d").total_steps == 3200
    with pytest.raises(ConfigError, match="'batch_size' differs"):
        resume_config(saved, {"total_steps": 3200, "batch_size": 32}, "d")
    with pytest.raises(ConfigError, match="'n_step'"):
        resume_config(saved, saved.replace(n_step=3).to_dict(), "d")
    assert set(RESUMABLE_FIELDS) == {"total_steps", "time_budget_min", "checkpoint_every", "driver",
                                     "rescore_episodes"}
    assert resume_config(saved, {"time_budget_min": 20.0}, "d").time_budget_min == 20.0
    # the final choice picks among the actors trained: a resumed run may turn it on
    evaluated = saved.replace(eval_every=400)
    assert resume_config(evaluated, {"rescore_episodes": 30}, "d").rescore_episodes == 30


# ---- the best-policy rule -----------------------------------------------------------------------
def _replay(evaluations, band):
    from agents.best import choose_best

    kept, top = None, -np.inf
    for index, e in enumerate(evaluations):
        replace, top = choose_best(None if kept is None else evaluations[kept], top, e, band)
        kept = index if replace else kept
    return kept


# Hopper seed 2's evaluations during training from 100k steps (results/satisfy/hopper-seed2,
# metrics.csv): SAT 10/10 at each but 160k
HOPPER_SEED2 = [(100, 1.0, 0.47, 8.04), (110, 1.0, 0.511, 10.24), (120, 1.0, 0.5182, 11.96),
                (130, 1.0, 0.5806, 11.73), (140, 1.0, 0.5647, 14.84),
                (150, 1.0, 0.5111, 15.57), (160, 0.7, 0.3098, 14.7), (170, 1.0, 0.5645, 16.41),
                (180, 1.0, 0.5177, 17.85), (190, 1.0, 0.5719, 17.32), (200, 1.0, 0.581, 14.99),
                (210, 1.0, 0.5295, 17.6), (220, 1.0, 0.5406, 18.27), (230, 1.0, 0.5703, 17.2)]


def test_best_rule_by_hand_on_hopper_seed2():
    evaluations = [{"SAT": s, "MoS": m, "DC": d} for _, s, m, d in HOPPER_SEED2]
    steps = [k for k, *_ in HOPPER_SEED2]
    # strict (SAT, MoS): 200k, by 0.0004 of MoS over 130k, at DC 15.0 m
    assert steps[_replay(evaluations, 0.0)] == 200
    # with the 2 % band (0.0116 at the top MoS 0.581): 190k ties with 200k (0.0091 below)
    # and goes 17.3 m; 230k (0.0107 below) ties too but is 0.1 m slower
    assert steps[_replay(evaluations, 0.02)] == 190
    # SAT first: no band makes the SAT-0.7 evaluation win
    assert steps[_replay(evaluations, 0.9)] != 160


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([0.0, 0.5, 1.0, float("nan")]),
                          st.floats(-2, 2), st.floats(0, 20)), min_size=1, max_size=12),
       st.sampled_from([0.0, 0.02, 0.1]))
def test_best_rule_equals_its_statement(evaluations, band):
    from tests.reference import best_evaluation

    evaluations = [{"SAT": s, "MoS": m, "DC": d} for s, m, d in evaluations]
    assert _replay(evaluations, band) == best_evaluation(evaluations, band)
    if band == 0.0:   # no band: the first of the lexicographic maxima of (SAT, MoS)
        key = [(0.0 if np.isnan(e["SAT"]) else e["SAT"], e["MoS"]) for e in evaluations]
        assert _replay(evaluations, band) == key.index(max(key)) or \
            key[_replay(evaluations, band)] == max(key)
