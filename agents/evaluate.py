"""Evaluation: roll out a trained policy and compute the paper's metrics.

For each episode of ``T`` steps (up to and including the terminal one), with actions
``u_t`` of dimension ``m``:

- ``CC`` = (1/T) sum_t CC_t^2 with CC_t = sqrt(mean_i u_{t,i}^2) (the paper's definition:
  the mean over steps of mean_i u^2; at most 1 for actions in [-1, 1]);
- ``cc_code`` = sum_t (sum_i u_{t,i}^2)^2, what the paper's code reported as CC in Table 4,
  on the actions in the units of the gymnasium env the paper's code stepped (Humanoid-v5's
  are bounded by 0.4, so there u is the policy's action times 0.4; every other env acts in
  [-1, 1]), so that it compares with the paper's column;
- ``DC`` = the final x position (torso; Humanoid: centre of mass; Ant: the xy distance from
  the origin), read from the env's signals;
- ``MoS`` = mean over steps of the spec's online robustness under classical semantics;
- ``SAT`` = 1 when the safety part's classical online robustness is strictly positive at
  every step (HalfCheetah has no safety part: NaN); the table reports the count;
- ``DR`` = the env's own (Brax) return, summed over the episode's steps.

A step into non-finite physics (NaN/inf state) ends its episode uncounted, as in training;
``nonfinite`` flags such episodes.

The rollout env is the run's env with the *classical* semantics and the paper's spec as
written (for AGM runs too: they trained on its normalised form), so that MoS and SAT are
comparable across semantics. The STL return under the run's own semantics is reported too.
"""

from __future__ import annotations

import functools
import os
from typing import Optional

import chex
import jax
import jax.numpy as jnp
import numpy as np

import envs
import jaxstl
from envs.specs import resolve_spec
from jaxstl.atomic import write_csv, write_json
from agents import sac
from agents.metrics import EPISODE_METRICS
from agents.policies import load_policy
from agents.rundir import evaluation_dir
from agents.config import SACConfig, input_errors, with_solver

__all__ = ["episode_metrics", "rollout", "evaluate", "scored_on", "METRICS", "summarise_metrics",
           "evaluation_key", "selection_key"]

METRICS = EPISODE_METRICS


def episode_metrics(actions: chex.Array, robustness: chex.Array, safety: chex.Array,
                    distance: chex.Array, default_reward: chex.Array, own_reward: chex.Array,
                    alive: chex.Array, has_safety: bool = True,
                    cc_code_scale: float = 1.0) -> dict:
    """The metrics of one episode from per-step arrays of a fixed-length rollout.

    ``actions`` [S, m]; the others [S]; ``alive[t]`` marks the steps of the episode (the
    first ``T`` steps, the terminal one included). ``distance[t]`` is the DC signal after
    step t. An episode with no counted step (its first step broke the physics; the
    rollout flags it ``nonfinite``) has length 0 and CC = MoS = 0, not 0/0."""
    chex.assert_rank(actions, 2)
    chex.assert_equal_shape([robustness, safety, distance, default_reward, alive])
    mask = alive.astype(jnp.float32)
    length = jnp.sum(mask)
    # jnp.where, not a product with the mask: steps after the episode may hold NaN
    live = lambda x: jnp.where(alive, x, 0.0)  # noqa: E731
    per_step_sq = jnp.mean(actions ** 2, axis=-1)          # CC_t^2 = mean_i u_i^2
    last = jnp.maximum(length.astype(jnp.int32) - 1, 0)
    safe_everywhere = jnp.all(jnp.where(alive, safety > 0, True))
    steps = jnp.maximum(length, 1.0)  # sums over no step are 0, and so are their means
    return {
        "CC": jnp.sum(live(per_step_sq)) / steps,
        "cc_code": jnp.sum(live(jnp.sum((cc_code_scale * actions) ** 2, axis=-1) ** 2)),
        "DC": distance[last],
        "MoS": jnp.sum(live(robustness)) / steps,
        "SAT": safe_everywhere.astype(jnp.float32) if has_safety else jnp.nan,
        "DR": jnp.sum(live(default_reward)),
        "length": length,
        "stl_return": jnp.sum(live(own_reward)),
    }


def _gym_action_high(env_name: str) -> float:
    """The action bound of the gymnasium env behind a benchmark (1 for registered envs)."""
    try:
        return envs.get_spec(env_name).gym_action_high
    except ValueError:
        return 1.0


def _distance(env_name: str, signals: dict) -> jax.Array:
    from agents.config import preset_env

    if preset_env(env_name) == "ant":   # Ant and gym's model of it: the distance in the plane
        return jnp.hypot(signals["x"], signals["y"])
    return signals.get("x", jnp.zeros(()))


def scored_formula(config: SACConfig, semantics: str = "classical"):
    """The spec a run of ``config`` trains on under ``semantics`` (its own ``spec``, or the
    env's paper spec in its ``spec_form``; tightened by its ``spec_margin``, its safety
    part's breaks weighted by its ``safety_break_weight``, and then normalised for AGM where
    defaulted): what its own STL return sums."""
    shaping = dict(margin=config.spec_margin, safety_break_weight=config.safety_break_weight)
    if config.spec:
        return resolve_spec(config.env, semantics, config.spec, **shaping).formula
    return envs.default_formula(config.env, semantics, config.spec_form, **shaping)


def rollout(config: SACConfig, semantics: str, actor_params, episodes: int, key,
            deterministic: bool = False, steps: Optional[int] = None, policy=None,
            signals: tuple = ()):
    """Per-episode metrics of ``episodes`` vmapped episodes (a dict of [episodes] arrays)
    plus the per-step traces of each: ``robustness`` (the spec's Classical online
    robustness, which MoS averages), ``reward`` (the online robustness under ``semantics``:
    the reward the run trained on, which ``stl_return`` sums), ``alive``, ``safety``, and
    the env signals named in ``signals`` (as ``signal/NAME``, with the reset state's, which
    the monitors read before the first step, as ``first/NAME``: [episodes]).

    ``policy="random"`` rolls out uniformly random actions instead of the actor,
    ``policy="zero"`` every action 0. The program is compiled once per (config, semantics,
    episodes, steps, mode, signals) and takes the actor's parameters as an argument, so
    evaluating another policy does not re-compile."""
    if policy not in (None, "random", "zero"):
        raise ValueError(f"policy must be None (the actor), 'random' or 'zero', got {policy!r}")
    program = rollout_program(config, semantics, episodes,
                              config.scored_steps if steps is None else steps,
                              deterministic, actions=policy or "actor", signals=tuple(signals))
    return program(actor_params, key)


@functools.lru_cache(maxsize=16)
def rollout_program(config: SACConfig, semantics, episodes: int, steps: int,
                    deterministic: bool = False, actions: str = "actor",
                    over_seeds: bool = False, signals: tuple = ()):
    """The jitted ``(actor_params, key) -> (metrics, traces)`` behind :func:`rollout`
    (``actions``: "actor", "random" or "zero"); with ``over_seeds`` the parameters carry a
    leading seed axis (one key for all seeds). ``semantics`` a tuple of names: the
    parameters carry a leading semantics axis before that, and so do the outputs; the
    physics of every semantics is then one vmapped copy in the program (their rollouts
    differ only in the actor and in the run's own STL return), not one per semantics."""
    unknown = sorted(set(signals) - set(envs.signal_names(config.env)))
    if unknown:
        raise ValueError(f"{config.env} has no signal {unknown[0]!r}; its signals: "
                         f"{', '.join(envs.signal_names(config.env))}")
    several = not isinstance(semantics, str)
    names = tuple(semantics) if several else (semantics,)
    env = envs.make(config.env, semantics="classical", backend=config.env_backend,
                    terminate_when_unhealthy=config.terminate_when_unhealthy,
                    solver=config.solver or None, **config.env_spec, **config.env_options)
    owns = [jaxstl.Monitor(scored_formula(config, name), name) for name in names]
    has_safety = env.safety_monitor is not None
    nets = sac.make_networks(config, env.action_size)
    cc_code_scale = _gym_action_high(config.env)

    def act(actor_params, obs, k):
        if actions == "random":
            return jax.random.uniform(k, (env.action_size,), minval=-1.0, maxval=1.0)
        if actions == "zero":
            return jnp.zeros(env.action_size)
        return sac.policy_action(nets, actor_params, obs, None if deterministic else k)

    def one_episode(actor_params, k):
        """The physics of one episode: its first signals and its per-step record."""
        reset_key, k = jax.random.split(k)
        state = env.reset(reset_key)

        def body(carry, k):
            state, alive = carry
            action = act(actor_params, state.obs, k)
            nxt = env.step(state, action)
            # a step into non-finite physics ends the episode and is not counted (the
            # trainer drops such transitions too); the episode is flagged
            finite = jnp.all(jnp.isfinite(nxt.obs)) & jnp.isfinite(nxt.reward)
            counted = alive & finite
            record = {"action": action, "robustness": nxt.reward,
                      "safety": nxt.metrics.get("safety", jnp.ones(())),
                      "distance": _distance(config.env, nxt.info["signals"]),
                      "default_reward": nxt.metrics["default_reward"],
                      "alive": counted, "broke": alive & ~finite,
                      "signals": nxt.info["signals"]}
            still = counted & (nxt.done == 0)
            return (nxt, still), record

        _, trace = jax.lax.scan(body, (state, jnp.array(True)), jax.random.split(k, steps))
        return state.info["signals"], trace

    def scored(own, first_signals, trace):
        """One episode's metrics, with its STL return under ``own`` (the run's semantics)."""
        own_state, _ = own.step(own.init(sliding=False), first_signals)
        _, own_reward = jax.lax.scan(own.step, own_state, trace["signals"])
        metrics = episode_metrics(trace["action"], trace["robustness"], trace["safety"],
                                  trace["distance"], trace["default_reward"], own_reward,
                                  trace["alive"], has_safety, cc_code_scale)
        metrics["nonfinite"] = jnp.any(trace["broke"]).astype(jnp.float32)
        traces = {name: trace[name] for name in ("robustness", "alive", "safety")}
        traces["reward"] = own_reward          # the run's own (training) reward, per step
        traces.update({f"signal/{n}": trace["signals"][n] for n in signals})
        # the reset state's signals too: every monitor (the env's, ``own``) reads them first
        traces.update({f"first/{n}": first_signals[n] for n in signals})
        return metrics, traces

    def physics(actor_params, key):
        keys = jax.random.split(key, episodes)
        return jax.vmap(one_episode, in_axes=(None, 0))(actor_params, keys)

    batch_axes = 1 + over_seeds              # episodes, and seeds before them
    if over_seeds:
        physics = jax.vmap(physics, in_axes=(0, None))
    if several:
        physics = jax.vmap(physics, in_axes=(0, None))   # one key: the same episodes

    def program(actor_params, key):
        first, trace = physics(actor_params, key)
        out = []
        for s, own in enumerate(owns):
            score = functools.partial(scored, own)
            for _ in range(batch_axes):
                score = jax.vmap(score)
            pick = (lambda x, s=s: x[s]) if several else (lambda x: x)
            out.append(score(jax.tree.map(pick, first), jax.tree.map(pick, trace)))
        if not several:
            return out[0]
        return jax.tree.map(lambda *x: jnp.stack(x), *out)

    return jax.jit(program)


def summarise_metrics(per_episode: dict) -> dict:
    """Mean and std of each metric; SAT also as a count."""
    out = {}
    for name, values in per_episode.items():
        values = np.asarray(values, np.float64)
        if np.all(np.isnan(values)):
            out[name] = {"mean": None, "std": None}
            continue
        out[name] = {"mean": float(np.mean(values)), "std": float(np.std(values))}
        if name == "SAT":
            out[name]["count"] = int(np.sum(values))
    return out


# ---- saved policies --------------------------------------------------------------------------
EVAL_STREAM = 0x5E1EC7
"""Folded into ``PRNGKey(seed)`` for :func:`evaluate`'s episodes, so that the evaluation of
seed 0 does not replay the random stream that seed 0's training started from
(``PRNGKey(0)``)."""


def evaluation_key(seed: int = 0) -> jax.Array:
    """The root key of :func:`evaluate`'s episodes for evaluation ``seed``."""
    return jax.random.fold_in(jax.random.PRNGKey(seed), EVAL_STREAM)


SELECTION_STREAM = 0xBE57
"""Folded into ``PRNGKey(seed)`` for the evaluations during training that choose the best
policy (:mod:`agents.best`): every one of them rolls out the same episodes (common random
numbers), and none of them the episodes :func:`evaluate` later scores the choice on."""


def selection_key(seed: int = 0) -> jax.Array:
    """The one key of every evaluation during training of the run whose first seed is
    ``seed``: the same at every evaluation, so that the policies compared differ by their
    actors, not by the luck of their episodes' draws."""
    return jax.random.fold_in(jax.random.PRNGKey(seed), SELECTION_STREAM)


RESCORE_STREAM = 0x2E5C02E
"""Folded into ``PRNGKey(seed)`` for the final choice between the best policy and the last
(``config.rescore_episodes``, :mod:`agents.best`): episodes that neither the evaluations
during training chose on nor :func:`evaluate` later scores on."""


def rescore_keys(seed: int, rounds: int) -> list:
    """The keys of the final choice's ``rounds`` batches of episodes for the run whose first
    seed is ``seed``: one batch per call of the evaluation program, so that the choice reuses
    the program the evaluations during training compiled."""
    root = jax.random.fold_in(jax.random.PRNGKey(seed), RESCORE_STREAM)
    return [jax.random.fold_in(root, r) for r in range(rounds)]


def _trained_steps(meta: dict, label: str) -> int:
    """The env steps a saved actor had trained for: for a best policy, the step it was
    chosen at (``chosen``), else how far the run trained."""
    chosen = meta.get("chosen", {}).get(label)
    return int(chosen["env_steps"]) if chosen else int(meta["env_steps"])


def scored_on(config, spec=None, safety=None, signal_names=None):
    """``config`` set to score its episodes on ``spec`` (default the run's own) and its
    safety part ``safety`` (default that spec's always part), as written; checked against
    the env's signals (``signal_names``, default the env's) before anything is built.
    Both None: ``config`` unchanged."""
    if spec is None and safety is None:
        return config
    if signal_names is None:
        signal_names = envs.signal_names(config.env)
    spec = spec if spec is not None else envs.spec_texts(config.env, config.spec or None)[0]
    config = config.replace(spec=spec, safety=safety or "", spec_form="as-written")
    resolve_spec(config.env, "classical", spec, safety, signal_names=signal_names)
    return config


def evaluate(run_dir: str, episodes: int = 100, deterministic: bool = False, seed: int = 0,
             out: Optional[str] = None, random_baseline: bool = True,
             which: str = "last", terminate_when_unhealthy: Optional[bool] = False,
             score_spec: Optional[str] = None, score_safety: Optional[str] = None,
             solver: Optional[dict] = None) -> dict:
    """Evaluate every (semantics, seed) policy of a run; write ``evaluation.json`` and
    ``evaluation.csv`` (per-episode values) into ``out`` (default: ``RUN/eval-<which>/``,
    :func:`agents.rundir.evaluation_dir`).

    The paper's protocol by default: gym's unhealthy termination off
    (``terminate_when_unhealthy=False``), whatever the run trained with, so that a fall is
    a violation the spec sees and not the end of the episode; ``True`` forces it on,
    ``None`` keeps the run's setting.

    The episodes are scored on the spec the run trained on (its ``spec``, else the env's
    paper spec as written); ``score_spec`` (and ``score_safety``, default its always part)
    scores them on another, checked before anything is built. ``solver``
    (``{"iterations": N, "ls_iterations": M}``, either key optional) rolls the episodes out
    under other MJX solver settings than the run trained with: Brax's Ant and Humanoid take
    one Newton iteration, and a policy's SAT can hinge on it (results/satisfy/README.md,
    Ant)."""

    config, meta, params = load_policy(run_dir, which)
    # what the user's input gets wrong (a spec, a solver option the env has not, an env
    # module gone) is a ConfigError naming it, before any rollout; anything failing after
    # that is not the input's fault, and keeps its traceback
    with input_errors():
        signal_names = envs.signal_names(config.env)   # imports a module:function env
        config = scored_on(config, score_spec, score_safety, signal_names)
        if terminate_when_unhealthy is not None:   # evaluate under another termination rule
            config = config.replace(terminate_when_unhealthy=terminate_when_unhealthy)
        if solver:                                 # ... or other physics solver settings
            config = with_solver(config, solver)
        # the programs' envs are built now (nothing compiles until a rollout calls them)
        # (called as rollout calls them: lru_cache keys on how the arguments are passed)
        for name in params:
            rollout_program(config, name, episodes, config.scored_steps, deterministic,
                            actions="actor", signals=())
        if random_baseline:
            rollout_program(config, config.semantics[0], episodes, config.scored_steps,
                            False, actions="random", signals=())
    out = evaluation_dir(run_dir, which) if out is None else out
    key = evaluation_key(seed)
    results, rows, traces = {}, [], {}
    for name, seeds in params.items():
        for index, actor in enumerate(seeds):
            metrics, trace = rollout(config, name, actor, episodes, key, deterministic)
            metrics, trace = jax.device_get((metrics, trace))
            label = f"{name}/seed{meta['seed'] + index}"
            results[label] = summarise_metrics(metrics)
            results[label]["env_steps"] = _trained_steps(meta, label)
            # the classical robustness over the first evaluation episode, for plots
            alive = np.asarray(trace["alive"][0], bool)
            traces[label] = [float(x) for x in np.asarray(trace["robustness"][0])[alive]]
            for e in range(episodes):
                rows.append([name, meta["seed"] + index, e]
                            + [float(metrics[m][e]) for m in METRICS])
    if random_baseline:
        metrics, _ = rollout(config, config.semantics[0], None, episodes, key, policy="random")
        metrics = jax.device_get(metrics)
        results["random"] = summarise_metrics(metrics)
        for e in range(episodes):
            rows.append(["random", "", e] + [float(metrics[m][e]) for m in METRICS])
    spec_text, safety_text = envs.spec_texts(config.env, config.spec or None,
                                             config.safety or None)
    summary = {"env": config.env, "spec": spec_text, "safety": safety_text,
               "episodes": episodes, "deterministic": deterministic,
               "policy": which, "terminate_when_unhealthy": config.terminate_when_unhealthy,
               "solver": config.solver or "the env's own",
               "env_steps_trained": meta["env_steps"],
               "env_steps_note": "per policy: results[label]['env_steps'] (for the best "
                                 "policy: the step it was chosen at)",
               "results": results,
               "traces": traces}
    os.makedirs(out, exist_ok=True)    # here: a rollout that refused leaves nothing behind
    write_json(os.path.join(out, "evaluation.json"), summary)
    write_csv(os.path.join(out, "evaluation.csv"),
                         ["semantics", "seed", "episode", *METRICS], rows)
    return summary
