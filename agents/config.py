"""Every hyperparameter of the SAC trainer, in one typed, immutable config.

``PRESETS`` names the configurations we ship:

- ``paper``: the paper's SAC (docs/paper.md: stable-baselines3 with rl-baselines3-zoo's MuJoCo
  settings): lr 3e-4, batch 256, buffer 1e6, tau 0.005, gamma 0.99 (Swimmer 0.9999),
  10k learning starts, [256, 256] nets, target entropy -|A|, 1e6 steps (Humanoid 2e6),
  one env, one gradient update per env step.
- ``crossq``: the CLI default. CrossQ (Bhatt et al. 2024) with 256-wide nets, two envs
  and one update per step of both (UTD 0.5), 3-step returns, actor every 3rd update,
  Adam(1e-3, beta1 0.5), 200k env steps (Walker2d, HalfCheetah: ``_CROSSQ_STEPS``),
  an evaluation every 10k steps; gym's unhealthy termination off where it is not the spec's
  safety part (Swimmer: gamma 0.999, and its safety part ends episodes from 140k steps
  on); the reward spec in the
  form the paper's code trained on (``spec_form="as-coded"``; evaluation scores the spec
  as written).
- ``quick``: the SAC baseline sized sized so that ``jaxstl train --env hopper`` finishes in
  about 15 minutes on a 2-core CPU: [128, 128] nets, batch 128, 100k buffer, 4 envs
  with 4 updates per batched step (UTD 1), 5k learning starts, 200k env steps, and gym's
  unhealthy termination off (see ``_quick``).

``config_from(preset, env, **overrides)`` applies a preset's per-env rules and then the
overrides, and validates every field, naming the culprit, before anything compiles. With a
spec of your own (``spec=``) it trains that spec as written, and what ends a training
episode follows the env (``_user_spec_termination``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
from dataclasses import dataclass
from typing import Optional

from jaxstl import ALL_SEMANTICS, SEMANTICS
from jaxstl.syntax import MAX_BREAK_WEIGHT, check_break_weight

__all__ = ["SACConfig", "PRESETS", "config_from", "ConfigError", "SEMANTICS_NAMES",
           "input_errors", "error_text"]

SEMANTICS_NAMES = SEMANTICS
"""The semantics a run may train on: jaxstl's own list."""

TERMINATION_VALUES = ("zero", "absorbing")
"""What a terminated episode bootstraps from (``SACConfig.termination_value``)."""

_MJX_BACKENDS = ("auto", "mjx")
"""The backends under which Ant's models other than Brax's own file exist (MJX's)."""


def _field(default, help: str):
    """A config field with its one-line help, which the CLI shows for its flag."""
    return dataclasses.field(default=default, metadata={"help": help})


class ConfigError(ValueError):
    """A bad hyperparameter; the message names the field."""


def error_text(err: Exception) -> str:
    """An error's message; a KeyError's is its argument (``str`` would quote it)."""
    return err.args[0] if isinstance(err, KeyError) and err.args else str(err)


@contextlib.contextmanager
def input_errors():
    """Around the checks of the user's input (``envs.make``, a spec's parse, solver
    options), which raise KeyError or ValueError: those become a ConfigError with the same
    message, which the command line prints as one line."""
    try:
        yield
    except ConfigError:
        raise
    except (KeyError, ValueError) as err:
        raise ConfigError(error_text(err)) from None


@dataclass(frozen=True)
class SACConfig:
    env: str = _field("hopper", "Env name (one of envs.ENV_SPECS or a registered one).")
    semantics: tuple = _field(
        ("sss",),
        "STL semantics of the reward; several train side by side in one compiled program "
        "(all: the five; a --spec of your own on a benchmark env: agm-unbounded).")
    seeds: int = _field(
        1, "Independent runs per semantics, vmapped in one program (seed0, seed0+1, ...).")
    seed: int = _field(0, "First seed.")
    total_steps: int = _field(200_000, "Env steps per run (all of its parallel envs together).")
    time_budget_min: float = _field(
        0.0,
        "Wall-clock minutes per run (its own clock, compile and evaluations included) to "
        "finish within: training ends at the last log point from which another chunk would "
        "not fit, evaluated and saved as at total_steps; 0 = no limit.")
    num_envs: int = _field(4, "Parallel envs per run; each iteration steps all of them once.")
    updates_per_step: int = _field(
        4,
        "Gradient updates per iteration (one step of all num_envs envs): UTD = this / "
        "num_envs.")
    learning_starts: int = _field(
        5_000, "Env steps with uniform random actions (and no updates) before learning starts.")
    buffer_size: int = _field(
        100_000, "Replay capacity in transitions, preallocated on the device.")
    batch_size: int = _field(128, "Transitions per gradient update.")
    algorithm: str = _field(
        "sac",
        "Learner: 'sac' (target critics, the paper's) or 'crossq' (batch renorm, no "
        "targets).")
    hidden_sizes: tuple = _field(
        (128, 128),
        "Hidden layer widths of the actor (and of each critic unless "
        "critic_hidden_sizes).")
    critic_hidden_sizes: tuple = _field(
        (), "Hidden layer widths of each critic; empty means hidden_sizes.")
    actor_lr: float = _field(3e-4, "Adam learning rate of the actor.")
    critic_lr: float = _field(3e-4, "Adam learning rate of the twin critics.")
    alpha_lr: float = _field(3e-4, "Adam learning rate of the log-temperature.")
    adam_beta1: float = _field(
        0.9, "Adam's first-moment decay for all three optimisers (CrossQ: 0.5).")
    policy_delay: int = _field(1, "Critic updates per actor (and temperature) update.")
    n_step: int = _field(1, "Steps of reward summed before bootstrapping (cut at episode ends).")
    renorm_momentum: float = _field(
        0.99, "CrossQ: momentum of the batch-renorm running statistics.")
    renorm_warmup: int = _field(
        100_000,
        "CrossQ: env steps of learning (after learning_starts) with plain batch norm before "
        "the batch-renorm corrections start, in every layer of actor and critics.")
    gamma: float = _field(0.99, "Discount (the paper's Swimmer: 0.9999).")
    tau: float = _field(0.005, "Polyak averaging rate of the target critics (every update).")
    init_alpha: float = _field(1.0, "Initial temperature (SB3's 'auto' starts at 1).")
    target_entropy: Optional[float] = _field(None, "Target policy entropy; None means -|A|.")
    episode_length: int = _field(
        1000, "Steps before an episode is truncated (bootstrapped, not terminated).")
    backend: str = _field(
        "auto",
        "Physics backend of the Brax env: 'auto' (the env's own: mjx; Swimmer: "
        "generalized).")
    terminate_when_unhealthy: bool = _field(
        True, "Gym's termination on unhealthy states (the paper keeps it on).")
    terminate_when_unsafe: bool = _field(
        False, "End a training episode at the first step where the spec's safety part is "
        "violated (its own health check; evaluation never does).")
    terminate_when_unsafe_from: int = _field(
        0, "With terminate_when_unsafe: env steps of training before it takes effect (0: from "
        "the first), so that a run can find a gait before violations end its episodes.")
    spec_margin: float = _field(
        0.0, "Train with room to spare: the reward, and a termination on the safety part, "
             "read every predicate tightened by this much in its signal's units (z < 1 as "
             "z < 1 - m); evaluations score the spec as written. 0: as written (the "
             "default but for a spec of your own on a benchmark env: 0.05, USER_SPEC_MARGIN).")
    safety_break_weight: float = _field(
        1.0, "A break of the reward's safety part (its top-level always parts) counts this "
             "many times its size in the reward, while room to spare pays as before "
             "(jaxstl.break_weighted: every sign, so what satisfies, stays). 1: as written.")
    termination_value: str = _field(
        "zero", "What a terminated training episode bootstraps from: 'zero', or 'absorbing' "
                "(its last reward, where negative, held for ever), so that ending early never "
                "pays where rewards are negative (agents/nstep.py).")
    solver_iterations: int = _field(
        0, "MJX solver iterations (0: the env's own; benchmarks/mjx_solver.py measures 1).")
    ls_iterations: int = _field(0, "MJX solver line-search iterations (0: the env's own).")
    frame_skip: int = _field(
        0, "An MJCF env's physics steps per control step (0: the file's default; gym's "
           "models: gym's).")
    reset_noise_scale: float = _field(
        -1.0, "An MJCF env's reset noise: half-width of the uniform noise on the initial qpos "
              "and qvel (negative: the default, 0.005; gym's models: gym's).")
    keyframe: str = _field(
        "", "An MJCF env's keyframe that episodes start from (empty: the model's qpos0).")
    ant_model: str = _field(
        "brax", "Ant's model: 'brax' (Brax's ant.xml: torso from 0.55 m, only the feet touch "
                "the floor) or 'gym-start' (the same with Ant-v5's start and floor contacts; "
                "the crossq preset's).")
    log_every: int = _field(
        5_000, "Env steps between host syncs (metrics, progress bar); a multiple of num_envs.")
    checkpoint_every: int = _field(
        25_000, "Env steps between checkpoints (rounded to log points); 0 = only at the end.")
    driver: str = _field(
        "scan", "Env driver between syncs: 'scan' (one jitted lax.scan) or 'loop' (Python loop).")
    spec: str = _field(
        "",
        "STL spec of the reward over the env's signals (empty: the env's paper spec); "
        "trained as written, tightened by spec_margin, and scored as written.")
    safety: str = _field(
        "",
        "The safety part that SAT scores (empty: the paper's for the paper's spec, else the "
        "spec's top-level always part).")
    spec_form: str = _field(
        "as-written",
        "The paper's spec read 'as-written' (liveness and safety) or 'as-coded' (as the "
        "paper's code read it); a --spec is always as written.")
    eval_every: int = _field(
        0, "Env steps between evaluations during training (at the next log point, with gym's "
           "unhealthy termination off; 0 = none).")
    eval_episodes: int = _field(10, "Stochastic episodes per evaluation during training.")
    eval_episode_length: int = _field(
        0, "Steps of a scored episode, in the evaluations during training and in jaxstl "
           "evaluate (0: episode_length), so that training episodes may be shorter.")
    best_tie_band: float = _field(
        0.02,
        "Best-policy choice: at equal SAT, an evaluation whose MoS is within this fraction "
        "of the top MoS ties with it, and the larger DC wins (0: SAT, then MoS strictly).")
    rollback_band: float = _field(
        0.0,
        "Guard against late collapse: an actor whose evaluation's SAT falls below its best "
        "policy's by more than this is put back to the best (its optimiser state reset); "
        "0: never.")
    rescore_episodes: int = _field(
        0,
        "Final choice: fresh episodes (a multiple of eval_episodes) on which the best policy "
        "and the last are scored again at the end of training, the better kept as the best "
        "(0: off).")

    @property
    def scored_steps(self) -> int:
        """Steps of an evaluation episode: ``eval_episode_length``, or ``episode_length``."""
        return self.eval_episode_length or self.episode_length

    @property
    def replay_capacity(self) -> int:
        """Transitions the replay buffer holds: ``buffer_size``, or ``total_steps`` where
        the run takes fewer (a run writes at most one transition per env step, so the rest
        would never be written)."""
        return min(self.buffer_size, self.total_steps)

    @property
    def iterations_per_log(self) -> int:
        return self.log_every // self.num_envs

    @property
    def solver(self) -> dict:
        """The MJX solver options for envs.make (empty: the env's own)."""
        return {k: v for k, v in (("iterations", self.solver_iterations),
                                  ("ls_iterations", self.ls_iterations)) if v}

    @property
    def model_options(self) -> dict:
        """An MJCF env's options for envs.make (empty: its defaults; none for another env)."""
        return {k: v for k, v in (("frame_skip", self.frame_skip),
                                  ("reset_noise_scale", self.reset_noise_scale),
                                  ("keyframe", self.keyframe))
                if v != getattr(SACConfig, k)}

    @property
    def env_options(self) -> dict:
        """The model options for envs.make: an MJCF env's (:attr:`model_options`), Ant's
        model where it is not Brax's."""
        ant = {"ant_model": self.ant_model} if self.ant_model != SACConfig.ant_model else {}
        return {**self.model_options, **ant}

    @property
    def env_backend(self):
        """The backend for envs.make (None: the env's own)."""
        return None if self.backend == "auto" else self.backend

    @property
    def env_spec(self) -> dict:
        """The reward spec and safety formula for envs.make (None: the env's own)."""
        return {"spec": self.spec or None, "safety": self.safety or None}

    @property
    def utd(self) -> float:
        return self.updates_per_step / self.num_envs

    @property
    def renorm_warmup_calls(self) -> tuple:
        """``renorm_warmup`` env steps as training calls of each batch-renorm layer:
        ``(actor, critic)``. A critic layer trains once per update (its joint pass), an
        actor layer once per ``policy_delay`` updates, so counted in calls the actor's
        warmup would end ``policy_delay`` times later than the critic's, and both later
        still at UTD < 1. The CrossQ paper's 100k are env steps at UTD 1; counted here in
        env steps, both switch on together, at ``learning_starts + renorm_warmup``."""
        critic = -(-self.renorm_warmup * self.updates_per_step // self.num_envs)
        return -(-critic // self.policy_delay), critic

    def replace(self, **changes) -> "SACConfig":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _paper(env: str) -> dict:
    return dict(
        total_steps=2_000_000 if env == "humanoid" else 1_000_000,
        gamma=0.9999 if env == "swimmer" else 0.99,
        num_envs=1, updates_per_step=1, learning_starts=10_000, buffer_size=1_000_000,
        batch_size=256, hidden_sizes=(256, 256), log_every=10_000, checkpoint_every=100_000)


def _quick(env: str) -> dict:
    # Unhealthy termination off: under a reward that is negative until the robot moves
    # forward, ending the episode early is optimal, and at this budget SSS on Hopper learned
    # exactly that with it on (episode length 116 -> 10 steps between 20k and 35k steps).
    return dict(gamma=0.9999 if env == "swimmer" else 0.99, terminate_when_unhealthy=False)


def _is_benchmark(env: str) -> bool:
    from envs.specs import ENV_SPECS  # here, not at import: the CLI parses before the rl check

    return env in ENV_SPECS


def _is_mjcf(env: str) -> bool:
    from envs.mjcf import is_mjcf_name  # here, not at import: the CLI parses before the rl check

    return is_mjcf_name(env)


def is_own_model(env: str) -> bool:
    """An MJCF file that is not one of gym's models."""
    from envs.mjcf import is_mjcf_name

    return is_mjcf_name(env) and not env.lower().startswith("gym:")


def _model_spec_has_safety(env: str, spec: Optional[str], safety: Optional[str]) -> bool:
    """Whether the spec a run on an MJCF file trains on (``spec``, else the file's) has a
    safety part (``safety``, the file's, or its top-level always part)."""
    from envs.brax_envs import spec_texts

    with input_errors():
        try:
            return spec_texts(env, spec or None, safety or None)[1] is not None
        except ValueError:
            if spec:
                raise
            return False   # the file defines no spec: envs.make says so


def preset_env(env: str) -> str:
    """The benchmark whose preset settings apply to ``env``: the benchmark itself, the one
    that a gym model (``gym:hopper``) is, else ``env``."""
    from envs.mjcf import gym_model, is_mjcf_name

    if is_mjcf_name(env):
        try:
            model = gym_model(env)
        except ValueError:
            return env
        return env if model is None else model.benchmark
    return env


def env_label(env: str) -> str:
    """A file-name-safe label of an env for default run directories: an MJCF file's base
    name (``cartpole`` for ``robots/cartpole.xml``), ``gym.hopper`` for ``gym:hopper``."""
    if env.lower().endswith(".xml"):
        return os.path.splitext(os.path.basename(env))[0]
    return env.replace(":", ".")


def _health_is_safety(env: str) -> bool:
    from envs.specs import ENV_SPECS  # here, not at import: the CLI parses before the rl check

    return env in ENV_SPECS and ENV_SPECS[env].health_is_safety


_CROSSQ_STEPS = {"walker2d": 150_000, "halfcheetah": 150_000}
"""The crossq preset's env steps where Hopper's 200k would not fit about 20 minutes: the
physics of Walker2d and HalfCheetah cost more per step. On the Intel machine of 2026-12-15,
150k took 17.6 and 17.7 min, Hopper seed 2's 200k 16.7 (results/satisfy/README.md)."""


def _crossq(env: str) -> dict:
    # CrossQ as published (Bhatt et al. 2024; sbx's defaults) at the widths this CPU affords:
    # 256-wide actor and critics, batch 256, actor every 3rd update, Adam(lr 1e-3, beta1
    # 0.5). Measured against quick in results/satisfy/.
    # Two envs and one update per step of both (UTD 0.5, where the paper's SAC and sbx's
    # CrossQ take UTD 1): on this CPU an update costs 10-15x an env step (benchmarks/step_cost.py),
    # so halving the updates per env step about doubles the env steps per minute, and on
    # Hopper the learner got more out of a minute that way: with a 20-minute budget on the
    # Intel machine of 2026-12-15, seeds 0, 1, 2 at UTD 1 (85-110k steps) reached SAT 96,
    # 100 and 0 of 100 with DC 16.0, 12.6 and 16.3 m; at UTD 0.5 (155-235k steps), SAT 99,
    # 100 and 100 with DC 17.3, 17.5 and 15.0 m (results/satisfy/README.md).
    # n-step returns (n = 3) learned faster than 1-step on Hopper at the same budget
    # (results/satisfy/README.md, the screening runs).
    # A fixed number of env steps, not a time budget: what a run learns should not depend on
    # the machine or its load; --time-budget-min bounds a run's time instead (the headline
    # runs in results/satisfy/ use it: --time-budget-min 20). Evaluated every 10k steps (a
    # few seconds each), so that the best policy is chosen from more of a swinging learner's
    # points.
    # The reward in the form the paper's code trained on (eventually[0,a]((live) and
    # always[0,b](safe)), envs.specs.SPEC_FORMS): on Hopper, seed 2 never satisfied the
    # spec as written in 150k steps (SAT 0/100) and did as coded (100/100); seeds 0 and 1
    # reached SAT 10/10 by 50k and 100k as coded, against 125k and 100k as written
    # (results/satisfy/README.md). Evaluation always scores the spec as written.
    # Gym's unhealthy termination on where it is the spec's own safety part (Walker2d, Ant,
    # Humanoid: envs.specs.EnvSpec.health_is_safety), so that a violation ends the
    # episode's positive rewards; off elsewhere (Hopper's health check is tighter than its
    # spec). On Walker2d with it off, SSS's shadow lifting paid for a crouch below the
    # spec's 0.8 m (SAT 0/100 as written and as coded); with it on, seed 0 reached SAT
    # 100/100 (DC 16.0 m) in 100k steps (results/satisfy/README.md).
    # Swimmer: gamma 0.999 (rl-baselines3-zoo's since its pull request 447) and its safety
    # part as the health check from 140k env steps on. With the paper's 0.9999 it never
    # swam in 20 minutes; with 0.999 it found a stroke by 140k but past the 1 rad bound
    # (SAT 0/100); with the check from the start it stayed safe and still. Switched on at
    # 140k, seeds 0 and 1 kept the stroke within the bound: best policies SAT 99 and
    # 100/100, DC 8.1 and 9.0 m (results/satisfy/README.md, Swimmer).
    swimmer = dict(gamma=0.999, terminate_when_unsafe=True,
                   terminate_when_unsafe_from=140_000) if env == "swimmer" else {}
    # Ant: MJX's Newton solver at 4 iterations and 20 line-search steps, not the 1 and 4
    # that Brax's Ant sets for speed (its model asks for 4). Under Brax's setting a
    # trained gait bounced the torso past the spec's 1 m: the same last policy scored SAT
    # 66/100 with 13 violations after step 200, against 86/100 and none after step 200
    # under 4 iterations (benchmarks/safety_violations.py). Trained under 4 iterations,
    # seed 0 walked from 90k steps (against 130k) and its last policy went 72 m with SAT
    # 83/100, against 34 m and 66/100, in the same 30 minutes on one core; seed 1: 67 m,
    # 77/100 (results/satisfy/README.md, Ant).
    # Its model: Brax's ant.xml with gymnasium Ant-v5's start (torso at 0.75 m, hinges at
    # 0) and floor contacts (every geom), the benchmark the paper trained on. From Brax's
    # start (torso from 0.55 m, feet alone touching the floor) standing still broke the
    # safety part in 128 of 1000 resets, from Ant-v5's in 0 (benchmarks/reset_states.py);
    # seed 0's SSS run (30 minutes, one core) reached SAT 100 best / 98 last against 74 / 83,
    # the census of first violations in steps 0-49 went from 16 to 0, and its last policy
    # went 46 m against 72 (results/satisfy/README.md, Ant). Its physics costs 2x per env
    # step (benchmarks/model_cost.py): 195k env steps in the 30 minutes, against 335k (the
    # two runs on different machines; the seed was the tuning seed of the other settings).
    ant = dict(solver_iterations=4, ls_iterations=20,
               ant_model="gym-start") if env == "ant" else {}
    return dict(_quick(env), **swimmer, **ant, terminate_when_unhealthy=_health_is_safety(env),
                algorithm="crossq", n_step=3, total_steps=_CROSSQ_STEPS.get(env, 200_000),
                num_envs=2,
                updates_per_step=1, learning_starts=5_000, buffer_size=1_000_000,
                batch_size=256, hidden_sizes=(256, 256), actor_lr=1e-3, critic_lr=1e-3,
                alpha_lr=1e-3, adam_beta1=0.5, policy_delay=3, log_every=5_000,
                checkpoint_every=25_000, eval_every=10_000,
                # (the form applies to the paper's specs: another env's is as written)
                spec_form="as-coded" if _is_benchmark(env) else "as-written")


PRESETS = {"paper": _paper, "quick": _quick, "crossq": _crossq}

FIELD_GROUPS = {
    "run": ("semantics", "seeds", "seed", "total_steps", "time_budget_min", "log_every",
            "checkpoint_every", "driver"),
    "algorithm": ("algorithm", "num_envs", "updates_per_step", "learning_starts",
                  "buffer_size", "batch_size", "hidden_sizes", "critic_hidden_sizes",
                  "actor_lr", "critic_lr", "alpha_lr", "adam_beta1", "policy_delay", "n_step",
                  "renorm_momentum", "renorm_warmup", "gamma", "tau", "init_alpha",
                  "target_entropy"),
    "env": ("env", "spec", "safety", "spec_form", "episode_length", "backend",
            "terminate_when_unhealthy", "terminate_when_unsafe", "terminate_when_unsafe_from",
            "termination_value", "spec_margin", "safety_break_weight", "solver_iterations",
            "ls_iterations", "frame_skip", "reset_noise_scale", "keyframe", "ant_model"),
    "evaluation": ("eval_every", "eval_episodes", "eval_episode_length", "best_tie_band",
                   "rollback_band", "rescore_episodes"),
}
"""Every config field in one group: the sections of ``jaxstl train --help``."""
"""Preset name -> (env name -> field values)."""


def solver_options(iterations: Optional[int] = None,
                   ls_iterations: Optional[int] = None) -> dict:
    """The ``solver`` dict of :func:`with_solver` from the ``--solver-iterations`` and
    ``--ls-iterations`` flags (None: not given, left out)."""
    return {k: v for k, v in (("iterations", iterations), ("ls_iterations", ls_iterations))
            if v is not None}


def with_solver(config: SACConfig, solver: dict) -> SACConfig:
    """``config`` with the MJX solver options of ``solver`` (the keys of
    ``SACConfig.solver``, either optional) set, validated; an unknown key is a ConfigError."""
    unknown = sorted(set(solver) - {"iterations", "ls_iterations"})
    if unknown:
        raise ConfigError(f"unknown solver option {unknown[0]!r}; choose iterations, "
                         "ls_iterations")
    return validate(config.replace(
        solver_iterations=solver.get("iterations", config.solver_iterations),
        ls_iterations=solver.get("ls_iterations", config.ls_iterations)))


def describe_solver(solver: dict) -> str:
    """MJX solver options (``SACConfig.solver``) in words: ``{"iterations": 4,
    "ls_iterations": 20}`` -> "4 iterations, 20 line-search steps"."""
    words = {"iterations": "iterations", "ls_iterations": "line-search steps"}
    return ", ".join(f"{value} {words[key]}" for key, value in solver.items())


def describe_training(config: SACConfig) -> str:
    """How a run trained, in words, for the tables of results/: the learner, its reward
    spec and the settings that differ from the plain defaults (gamma, termination, the MJX
    solver, Ant's model, shorter training episodes, a time budget)."""
    parts = [f"{config.algorithm} {list(config.hidden_sizes)} n={config.n_step}",
             f"UTD {config.utd:g}", f"reward spec {config.spec_form}"]
    if config.gamma != 0.99:
        parts.append(f"gamma {config.gamma:g}")
    if config.terminate_when_unhealthy:
        parts.append("gym's termination on in training")
    if config.solver:
        parts.append(f"MJX solver {describe_solver(config.solver)}")
    if config.env == "ant":   # always said: the preset's model changed between Ant's runs
        parts.append(f"Ant model {config.ant_model}")
    if config.terminate_when_unsafe:
        parts.append("episodes ended at a safety violation in training"
                     + (f" from {config.terminate_when_unsafe_from:,} env steps on"
                        if config.terminate_when_unsafe_from else ""))
    if config.termination_value != SACConfig.termination_value:
        parts.append(f"termination value {config.termination_value}")
    if config.spec_margin:
        parts.append(f"trained on the spec tightened by {config.spec_margin:g}")
    if config.safety_break_weight != 1:
        parts.append(f"safety breaks weighted {config.safety_break_weight:g}x in the reward")
    if config.scored_steps != config.episode_length:
        parts.append(f"training episodes of {config.episode_length:,} steps, scored ones "
                     f"of {config.scored_steps:,}")
    if config.time_budget_min:
        parts.append(f"{config.time_budget_min:g}-min budget")
    return ", ".join(parts)


def _fail(name: str, value, why: str):
    raise ConfigError(f"config field {name!r} = {value!r}: {why}")


def validate(config: SACConfig) -> SACConfig:
    """Check every field; raise ConfigError naming the first bad one."""
    ints = ("seeds", "total_steps", "num_envs", "updates_per_step", "buffer_size",
            "batch_size", "episode_length", "log_every", "policy_delay", "n_step",
            "eval_episodes")
    for name in ints:
        value = getattr(config, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            _fail(name, value, "must be a positive integer")
    for name in ("learning_starts", "checkpoint_every", "seed", "solver_iterations",
                 "ls_iterations", "renorm_warmup", "eval_every", "terminate_when_unsafe_from",
                 "eval_episode_length"):
        value = getattr(config, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            _fail(name, value, "must be a non-negative integer")
    budget = config.time_budget_min
    if isinstance(budget, bool) or not isinstance(budget, (int, float)) or not budget >= 0 \
            or budget == float("inf"):
        _fail("time_budget_min", budget, "must be a finite number of minutes >= 0 (0: none)")
    for name in ("actor_lr", "critic_lr", "alpha_lr", "init_alpha"):
        value = getattr(config, name)
        if not isinstance(value, (int, float)) or not value > 0 or value != value:
            _fail(name, value, "must be a positive number")
    if not 0 < config.gamma <= 1:
        _fail("gamma", config.gamma, "must lie in (0, 1]")
    if not 0 < config.tau <= 1:
        _fail("tau", config.tau, "must lie in (0, 1]")
    if not config.hidden_sizes or any(
            isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in config.hidden_sizes):
        _fail("hidden_sizes", config.hidden_sizes, "must be positive integers, e.g. 256,256")
    if any(isinstance(h, bool) or not isinstance(h, int) or h < 1
           for h in config.critic_hidden_sizes):
        _fail("critic_hidden_sizes", config.critic_hidden_sizes,
              "must be positive integers, e.g. 512,512 (or empty)")
    if config.algorithm not in ("sac", "crossq"):
        _fail("algorithm", config.algorithm, "choose 'sac' or 'crossq'")
    band = config.best_tie_band
    if isinstance(band, bool) or not isinstance(band, (int, float)) or not 0 <= band < 1:
        _fail("best_tie_band", band, "must lie in [0, 1)")
    margin = config.spec_margin
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) \
            or not (math.isfinite(margin) and margin >= 0):
        _fail("spec_margin", margin, "must be a finite number >= 0 (in the signals' units; "
              "0: the spec as written)")
    try:
        check_break_weight(config.safety_break_weight)
    except ValueError:
        _fail("safety_break_weight", config.safety_break_weight,
              f"must be a number in (0, {MAX_BREAK_WEIGHT:g}] (1: the reward as written)")
    band = config.rollback_band
    if isinstance(band, bool) or not isinstance(band, (int, float)) or not 0 <= band < 1:
        _fail("rollback_band", band, "must lie in [0, 1) (a SAT rate; 0: never roll back)")
    if band and not config.eval_every:
        _fail("rollback_band", band, "needs evaluations during training (eval_every > 0)")
    rescore = config.rescore_episodes
    if isinstance(rescore, bool) or not isinstance(rescore, int) or rescore < 0:
        _fail("rescore_episodes", rescore, "must be a non-negative integer (0: off)")
    if rescore and not config.eval_every:
        _fail("rescore_episodes", rescore, "needs evaluations during training (eval_every > 0)")
    if rescore % config.eval_episodes:
        _fail("rescore_episodes", rescore, f"must be a multiple of eval_episodes "
              f"({config.eval_episodes}): its episodes are batches of the evaluation program")
    for name in ("adam_beta1", "renorm_momentum"):
        value = getattr(config, name)
        if not isinstance(value, (int, float)) or not 0 <= value < 1:
            _fail(name, value, "must lie in [0, 1)")
    if config.termination_value not in TERMINATION_VALUES:
        _fail("termination_value", config.termination_value,
              f"choose one of {', '.join(map(repr, TERMINATION_VALUES))}")
    if config.spec_form not in ("as-written", "as-coded"):
        _fail("spec_form", config.spec_form, "choose 'as-written' or 'as-coded'")
    for name in ("spec", "safety"):
        if not isinstance(getattr(config, name), str):
            _fail(name, getattr(config, name), "must be STL text (or empty)")
    if config.spec and config.spec_form == "as-coded":
        _fail("spec_form", config.spec_form, "'as-coded' is how the paper's code read the "
              "paper's specs; a spec of your own (--spec) is trained as written")

    from envs.specs import ANT_MODELS   # here, not at import: the CLI parses before the rl check

    if config.ant_model not in ANT_MODELS:
        _fail("ant_model", config.ant_model, f"must be one of {', '.join(ANT_MODELS)}")
    if config.ant_model != SACConfig.ant_model and config.env != "ant":
        _fail("ant_model", config.ant_model, f"is a model of the ant benchmark, and "
              f"{config.env} is not it")
    if config.ant_model != SACConfig.ant_model and config.backend not in _MJX_BACKENDS:
        _fail("ant_model", config.ant_model, f"is a model for MJX, and the backend is "
              f"{config.backend!r} (--ant-model brax, or --backend mjx)")
    if config.model_options and not _is_mjcf(config.env):
        name = next(iter(config.model_options))
        _fail(name, getattr(config, name), f"is an option of an MJCF env (--xml FILE), and "
              f"{config.env} is not one")
    if isinstance(config.frame_skip, bool) or not isinstance(config.frame_skip, int) \
            or config.frame_skip < 0:
        _fail("frame_skip", config.frame_skip, "must be a non-negative integer (0: the default)")
    if not isinstance(config.reset_noise_scale, (int, float)) \
            or config.reset_noise_scale != config.reset_noise_scale:
        _fail("reset_noise_scale", config.reset_noise_scale, "must be a number")

    if not config.semantics:
        _fail("semantics", config.semantics, "name at least one semantics")
    for name in config.semantics:
        if name not in ALL_SEMANTICS:
            _fail("semantics", name, f"unknown; choose from {', '.join(ALL_SEMANTICS)}")
    if len(set(config.semantics)) != len(config.semantics):
        _fail("semantics", config.semantics, "names a semantics twice")
    if config.log_every % config.num_envs:
        _fail("log_every", config.log_every, f"must be a multiple of num_envs "
              f"({config.num_envs})")
    if config.total_steps % config.log_every:
        _fail("total_steps", config.total_steps, f"must be a multiple of log_every "
              f"({config.log_every})")
    if config.learning_starts % config.log_every:
        _fail("learning_starts", config.learning_starts,
              f"must be a multiple of log_every ({config.log_every})")
    if config.learning_starts >= config.total_steps:
        _fail("learning_starts", config.learning_starts,
              f"leaves no training steps (total_steps is {config.total_steps})")
    if config.batch_size > config.buffer_size:
        _fail("batch_size", config.batch_size, f"exceeds buffer_size ({config.buffer_size})")
    if max(config.learning_starts, config.num_envs) < config.batch_size:
        _fail("learning_starts", config.learning_starts,
              f"the buffer must hold a batch ({config.batch_size}) when updates start")
    if config.driver not in ("scan", "loop"):
        _fail("driver", config.driver, "choose 'scan' or 'loop'")
    if config.terminate_when_unsafe_from and not config.terminate_when_unsafe:
        _fail("terminate_when_unsafe_from", config.terminate_when_unsafe_from,
              "delays terminate_when_unsafe, which is off (--terminate-when-unsafe)")
    return config


def canonical_env(name: str) -> str:
    """The benchmark's own name for ``Ant``, ``Ant-v5`` and the like (so that its preset,
    metrics and paper figures apply); any other env name as given."""
    from envs.specs import canonical_name  # here, not at import: the CLI parses before the rl check

    return canonical_name(name)


USER_SPEC_UNSAFE_FROM = 50_000
"""With a spec of your own on Walker2d, Ant or Humanoid: the env steps of training before
its safety part starts to end training episodes (``_user_spec_termination``)."""


def _user_spec_termination(env: str, values: dict, overrides: dict) -> dict:
    """What ends a training episode, and what it is then worth, for a spec of your own on a
    benchmark env (``values``: the preset's, with ``overrides``; fields given stay as given).

    A preset's termination settings are for the paper's specs, so they are replaced where
    the preset ends episodes on gym's health check because that check is the paper's
    safety part (Walker2d, Ant, Humanoid: ``_health_is_safety``). There your spec's own
    safety part ends a training episode as well, from ``USER_SPEC_UNSAFE_FROM`` env steps
    on, and a terminated episode is worth its last reward held for ever where that is
    negative (``termination_value='absorbing'``), so that ending early never pays. On the
    held-out suite's Walker2d and Ant specs (docs/benchmarks.md, "Tuning the default on
    the suite": seed 0, best policies, SAT of 100) it took ant-reach from 4 to 84 and
    ant-gentle from 0 to 80, and left walker2d-until at 93 (97) and walker2d-capped at 0:
    the highest mean of the settings tried there (64; the old default 25, ``absorbing``
    alone 50, whose ant-reach 96 fell to 11 on seed 1). It was chosen on seed 0. Where the
    preset trains without a check (Hopper, HalfCheetah) it still does: there the same
    termination took hopper-brisk from SAT 100 to 0 (training episodes of 48-59 steps
    from 60k to 140k). Swimmer's delayed check is for its paper spec and is off.
    """
    out = {}
    # gym's check is on in training (a preset's or yours) and is the paper's safety part
    health_is_safety = _health_is_safety(env) and bool(values.get(
        "terminate_when_unhealthy", SACConfig.terminate_when_unhealthy))
    if "terminate_when_unsafe" not in overrides:
        out["terminate_when_unsafe"] = health_is_safety and _model_spec_has_safety(
            env, values.get("spec"), values.get("safety"))
    if health_is_safety and "terminate_when_unsafe_from" not in overrides:
        out["terminate_when_unsafe_from"] = USER_SPEC_UNSAFE_FROM
    if health_is_safety and "termination_value" not in overrides:
        out["termination_value"] = "absorbing"
    return out


USER_SPEC_SEMANTICS = ("agm-unbounded",)
"""With a spec of your own on a benchmark env: the semantics of its reward
(``_user_spec_semantics``)."""


def _user_spec_semantics(env: str, overrides: dict) -> dict:
    """The reward's semantics for a spec of your own on one of the six benchmark envs, where
    you name none: ``USER_SPEC_SEMANTICS``, AGM without its clip (UnboundedAGM). An env of
    your own (a Brax env, a model file) keeps the preset's: it was not measured there.

    The preset's SSS is for the paper's specs. Its conjunction can pay for breaking one
    part while another is unmet (benchmarks/conjunction_trade.py: +0.0076 at a goal of -2),
    and on the held-out suite the safety part's own SSS robustness was positive at the first
    violation in 100 of 100 hopper-gentle episodes and 67 of 67 ant-reach ones
    (``violations-best.md`` of candidate default-seed2). agm-unbounded is sound and
    monotone, so a break always costs, in proportion to its size, and unlike AGM it keeps a
    margin's size beyond 1. On the held-out suite (docs/benchmarks.md, 30 minutes a run,
    best policies at SAT >= 90 of 100): sss 5 of 8 on seed 2 (candidate default-seed2),
    agm-unbounded 6 of 8 on seed 2 (agm-unbounded-seed2, the seed it was chosen on: 2 is
    in CHOSEN_ON_SEEDS) and on held-out seed 3 (agm-unbounded-seed3), with the largest
    gains where sss missed: hopper-gentle 0 -> 94 and 95, ant-gentle 59 -> 85 and 97,
    ant-reach 30 -> 56 and 56 (seed 2 -> seeds 2 and 3). sss on seed 3 was run to 60-75k
    env steps on the Hopper specs alone, so seed 3 has no sss baseline at 30 minutes.
    """
    from envs.specs import ENV_SPECS  # here, not at import: the CLI parses before the rl check

    if "semantics" in overrides or env not in ENV_SPECS:
        return {}
    return {"semantics": USER_SPEC_SEMANTICS}


USER_SPEC_MARGIN = 0.05
"""With a spec of your own on a benchmark env: how much room to spare its reward is trained
with, in each signal's units (``_user_spec_margin``)."""


def _user_spec_margin(env: str, overrides: dict) -> dict:
    """The room to spare (``spec_margin``) for a spec of your own on one of the six benchmark
    envs, where you give none: ``USER_SPEC_MARGIN``. Every predicate of the reward (and of a
    termination on the safety part) is read tightened by it, ``z > 0.8`` as ``z > 0.85``;
    evaluations score the spec as written. An env of your own keeps none: not measured there.

    The idea: a policy trained on the spec as written is paid as soon as it is inside a
    threshold, so it may keep to the line, where a stochastic episode's noise breaks it
    (the idea as such is not measured; the effect is). On the held-out suite
    (docs/benchmarks.md, candidates margin-seed4 and margin-seed5 beside default-seed4 and
    default-seed5: 30 minutes a run, one core each, seed 5's two runs at the same time on
    one machine), over the 14 (spec, seed) pairs both finished,
    best policies at SAT >= 90 of 100 on 10 against 9 and last policies on 11 against 6:
    ant-gentle 77 -> 99 and 76 -> 97, ant-reach 71 -> 77 and 37 -> 79 (still short of 90),
    and the last policy held where the default's fell (hopper-gentle 2 -> 100, hopper-brisk
    57 -> 100, walker2d-capped 70 -> 99, seed 5). It cost hopper-gentle's best policy on
    seed 4 (100 -> 71, its last 100) and halfcheetah-level's on seed 5 (97 -> 86, its last
    98). Chosen on seeds 4 (screened) and 5 (tested, by a rule written down before its last
    three specs ended); 0.05 is the one margin tried, and it is one number in every
    signal's units (the suite's thresholds: 0.1 to 2 m, m/s, rad and effort).
    """
    from envs.specs import ENV_SPECS  # here, not at import: the CLI parses before the rl check

    if "spec_margin" in overrides or env not in ENV_SPECS:
        return {}
    return {"spec_margin": USER_SPEC_MARGIN}


USER_SPEC_STEPS = 1_000_000
"""With a spec of your own and a time budget, the env steps a run may take at most: the
paper's SAC budget (``_user_spec_steps``)."""


def _user_spec_steps(values: dict, overrides: dict) -> dict:
    """How far a run on a spec of your own trains where you gave a time budget and no env
    steps (``values``: the preset's, with ``overrides``): up to ``USER_SPEC_STEPS`` (a
    preset's larger count stays), so that the budget ends it, not the preset's step count.

    A preset's step count is there so that the paper's table does not depend on the
    machine; with a budget the run already does. On the held-out suite the preset's count
    stopped runs well inside their 30 minutes (Walker2d's 150k in 16.4-16.5 minutes on
    seed 1) with SAT still rising; with this rule the same runs (the same first 150k
    steps, row for row) went on to 215k and 235k env steps, and their best policies'
    SAT rose from 76 to 98 (walker2d-until) and from 89 to 99 (walker2d-capped; last
    policies 76 -> 78 and 97 -> 99): docs/benchmarks.md, "Tuning the default on the
    suite", candidate ``budget-seed1``. Chosen on those two seed-1 runs; Hopper, Ant and
    HalfCheetah have not been run under it. Its cost: the replay buffer fills to the
    preset's ``buffer_size`` (1M transitions, 0.08-0.17 GiB on the suite's envs).
    """
    if "total_steps" in overrides or not values.get("time_budget_min"):
        return {}
    return {"total_steps": max(int(values.get("total_steps", SACConfig.total_steps)),
                               USER_SPEC_STEPS)}


def config_from(preset: str = "quick", env: str = "hopper", **overrides) -> SACConfig:
    """The preset's config for ``env`` with ``overrides`` on top, validated."""
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    fields = {f.name for f in dataclasses.fields(SACConfig)}
    for name in overrides:
        if name not in fields:
            raise ConfigError(f"unknown config field {name!r}; fields are: "
                              f"{', '.join(sorted(fields))}")
    env = canonical_env(env)
    values = {**PRESETS[preset](preset_env(env)), **overrides, "env": env}
    if overrides.get("spec"):            # a spec of one's own, not the paper's
        if "spec_form" not in overrides:
            values["spec_form"] = "as-written"  # a preset's as-coded form is for the paper's specs
        if not is_own_model(env):
            values.update(_user_spec_termination(env, values, overrides))
            values.update(_user_spec_semantics(env, overrides))
            values.update(_user_spec_margin(env, overrides))
        values.update(_user_spec_steps(values, overrides))
    if "terminate_when_unsafe" not in overrides and is_own_model(env):
        # a file of your own has no health check but its spec's safety part: a violation
        # ends the training episode (on the example cart-pole, without it the learner saw
        # 950 steps of a hanging pole per episode and never balanced it: docs/your-robot.md)
        values["terminate_when_unsafe"] = _model_spec_has_safety(env, values.get("spec"),
                                                                 values.get("safety"))
    if values.get("backend", "auto") not in _MJX_BACKENDS and "ant_model" not in overrides:
        values["ant_model"] = "brax"   # the preset's Ant-v5 start is a model for MJX alone
    if not values.get("terminate_when_unsafe") and "terminate_when_unsafe_from" not in overrides:
        values["terminate_when_unsafe_from"] = 0  # the preset's delay of a check now off
    if isinstance(values.get("semantics"), str):
        values["semantics"] = tuple(s.strip() for s in values["semantics"].split(","))
    values["semantics"] = tuple(values.get("semantics", SACConfig.semantics))
    for name in ("hidden_sizes", "critic_hidden_sizes"):
        if name in values:
            values[name] = tuple(values[name])
    return validate(SACConfig(**values))

