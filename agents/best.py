"""The best policies of a run: every run's actor evaluated during training, the best kept
per (semantics, seed) by :func:`choose_best` in the policy store's ``policy/best/``
(:mod:`agents.policies`), and the choices checkpointed with the run."""

from __future__ import annotations

import os
import threading
import time
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

from agents.evaluate import rescore_keys, rollout_program, selection_key
from agents.metrics_log import EVAL_COLUMNS
from agents.policies import load_policy, write_policy
from agents.program import return_freed_memory
from agents.rundir import policy_file, read_json

__all__ = ["BestPolicies", "choose_best", "final_choice", "evaluation_program",
           "rescored_episodes", "episode_means", "last_is_best", "last_below_best",
           "compare_evaluations", "HOLD_BAND"]


def _sat(result: dict) -> float:
    """An evaluation's SAT rate; 0 for specs without a safety part (NaN)."""
    sat = result["SAT"]
    return 0.0 if sat is None or not np.isfinite(sat) else float(sat)


def choose_best(incumbent: Optional[dict], top_mos: float, candidate: dict,
                tie_band: float) -> tuple[bool, float]:
    """The best-policy rule: whether ``candidate`` (an evaluation's ``{MoS, SAT, DC}``)
    replaces ``incumbent``, and the new ``top_mos`` (the highest MoS evaluated at the
    incumbent's SAT rate).

    A higher SAT rate wins. At the same SAT rate, MoS within ``tie_band`` x |top MoS| of
    the top one ties, and a tie goes to the larger DC; outside the band the higher MoS
    wins. Why the band: 10 episodes measure MoS to about 0.1-1.5 % (the committed Hopper
    policies' per-episode MoS spread over sqrt(10)), so a strict order on MoS picks among
    near-equal policies by noise, and can prefer a slow gait to a fast one (results/README:
    the best-policy rule)."""
    if incumbent is None or _sat(candidate) > _sat(incumbent):
        return True, candidate["MoS"]
    if _sat(candidate) < _sat(incumbent):
        return False, top_mos
    top = max(top_mos, candidate["MoS"])
    band = tie_band * abs(top)
    if incumbent["MoS"] < top - band:     # the candidate raised the top beyond the band
        return True, top
    ties = candidate["MoS"] >= top - band
    return bool(ties and candidate["DC"] > incumbent["DC"]), top


def episode_means(per_episode: dict, s: int, i: int) -> dict:
    """``{MoS, SAT, DC}``: the means over its episodes of semantics ``s``, seed ``i`` in an
    evaluation program's output (``{metric: [semantics, seed, episodes]}``)."""
    return {m: float(np.mean(per_episode[m][s][i])) for m in EVAL_COLUMNS}


def last_is_best(chosen: dict, last_steps: int) -> bool:
    """Whether a run's last actor, trained to ``last_steps``, is its best one (``chosen``: its
    entry in policy/best/policy.json or the like): chosen at that step, or put back to the
    best there (config.rollback_band)."""
    return last_steps == chosen["env_steps"] or last_steps in chosen.get("rolled_back_at", [])


def final_choice(best: dict, last: dict, tie_band: float) -> bool:
    """Whether the last policy replaces the best at the end of training, from the two
    policies' scores (``{MoS, SAT, DC}``) on the same fresh episodes: by
    :func:`choose_best`'s rule with the best as the incumbent, so that the last must score
    better than the best, not as well."""
    replace, _ = choose_best(best, best["MoS"], last, tie_band)
    return replace


def evaluation_program(config):
    """The rollout program of the evaluations during training and of the final choice: every
    semantics of ``config`` (the physics vmapped over them: five programs compiled the
    physics five times, benchmarks/trainer_footprint.py) and seeds, ``eval_episodes``
    stochastic episodes, called as ``program(actors [semantics, seed, ...], key)``. Gym's
    unhealthy termination is off whatever the training used: a fall is then a violation the
    spec sees, not an early exit (the protocol of results/satisfy/)."""
    protocol = config.replace(terminate_when_unhealthy=False)
    return rollout_program(protocol, tuple(config.semantics), config.eval_episodes,
                           config.scored_steps, over_seeds=True)


def rescored_episodes(program, actors, config) -> dict:
    """``{metric: [semantics, seed, episodes]}``: ``actors`` (``[semantics, seed, ...]``)
    on the final choice's ``config.rescore_episodes`` fresh episodes, in batches of the
    evaluation ``program``'s ``eval_episodes``."""
    keys = rescore_keys(config.seed, config.rescore_episodes // config.eval_episodes)
    batches = [jax.device_get(program(actors, key)[0]) for key in keys]
    return {m: np.concatenate([b[m] for b in batches], axis=-1) for m in EVAL_COLUMNS}


class BestPolicies:
    """Evaluates every run's actor during training (``eval_episodes`` stochastic episodes
    of ``episode_length`` steps, the classical robustness of the spec as written) and keeps,
    per (semantics, seed), the best actor by :func:`choose_best` in ``policy/best/``
    (``policy.json`` lists the step and scores each was chosen at). One rollout program for
    every semantics, compiled once: the parameters are its arguments.

    Its state (:meth:`host_state`, :attr:`params`) goes into every checkpoint, so that a
    resumed run continues from the best policies of its checkpoint, not from a
    ``policy/best/`` that a killed run may have written after it."""

    def __init__(self, trainer, run_dir: Optional[str]):
        self.trainer, self.run_dir = trainer, run_dir
        cfg = trainer.config
        self.best = [[None] * cfg.seeds for _ in cfg.semantics]    # (top MoS, step, result)
        self.params = [None] * len(cfg.semantics)                   # host copies, seed axis
        # per semantics, per seed: the env steps at which its actor was rolled back to the
        # best (config.rollback_band)
        self.rolled_back = [[[] for _ in range(cfg.seeds)] for _ in cfg.semantics]
        # per semantics, per seed: the final choice's record (rescore), or None
        self.rescored = [[None] * cfg.seeds for _ in cfg.semantics]
        self.program = None      # the rollout program of every semantics, compiled (compile())
        self.compile_s = 0.0     # the seconds its compile took
        self._compiling: Optional[threading.Thread] = None
        self._compile_error: Optional[BaseException] = None

    def _program(self):
        return evaluation_program(self.trainer.config)

    @staticmethod
    def _actors(runs):
        """Every semantics' actors, stacked: [semantics, seed, ...]."""
        return jax.tree.map(lambda *x: jnp.stack(x), *[run.learner.actor_params
                                                        for run in runs])

    def compile(self, runs, background: bool = False) -> None:
        """Compile the rollout program for the shapes of ``runs``' actors, now or
        (``background``) in a thread, so that the first evaluation runs without compiling;
        :meth:`evaluate` waits for it."""
        shapes = jax.eval_shape(self._actors, runs)
        key = jax.ShapeDtypeStruct((2,), np.uint32)

        def work():
            try:
                start = time.perf_counter()
                self.program = self._program().lower(shapes, key).compile()
                self.compile_s = time.perf_counter() - start
                return_freed_memory()
            except BaseException as err:   # re-raised by evaluate, in the main thread
                self._compile_error = err

        if background:
            self._compiling = threading.Thread(target=work, name="compile-evaluation",
                                               daemon=True)
            self._compiling.start()
        else:
            work()

    def _ready(self, runs) -> None:
        """The rollout program compiled: the background compile waited for, or a compile
        now where none ran."""
        if self.program is None:
            self._wait()
        if self.program is None:
            self.compile(runs)

    def _wait(self) -> None:
        if self._compiling is not None:
            self._compiling.join()
            self._compiling = None
        if self._compile_error is not None:
            err, self._compile_error = self._compile_error, None
            raise err

    # -- checkpointed state
    def host_state(self) -> list:
        """The choices so far, JSON-able: per semantics, per seed, ``[step, result, top
        MoS, env steps of its rollbacks, the final choice's record or None]`` or None."""
        return [[None if b is None else [b[1], b[2], b[0], list(back), record]
                 for b, back, record in zip(per_seed, backs, records)]
                for per_seed, backs, records in zip(self.best, self.rolled_back, self.rescored)]

    def checkpoint_params(self, runs) -> list:
        """The best actors per semantics (seed axis first); the current actors stand in for
        semantics not evaluated yet (their choices are None, so they are never used)."""
        return [jax.device_get(run.learner.actor_params) if p is None else p
                for p, run in zip(self.params, runs)]

    def restore(self, host_state: list, params: list) -> None:
        for s, per_seed in enumerate(host_state):
            for i, entry in enumerate(per_seed):
                if entry is not None:
                    # a checkpoint written before rollbacks were kept holds three
                    step, result, top = entry[:3]
                    self.best[s][i] = (float(top), int(step), result)
                    self.rolled_back[s][i] = [int(n) for n in entry[3]] if len(entry) > 3 else []
                    self.rescored[s][i] = entry[4] if len(entry) > 4 else None
            if any(b is not None for b in self.best[s]):
                self.params[s] = jax.tree.map(np.array, params[s])

    def load_written(self) -> None:
        """The choices of ``policy/best/`` (a checkpoint written before best policies were
        checkpointed holds none)."""
        path = policy_file(self.run_dir, "best")
        if not os.path.isfile(path):
            return
        chosen = read_json(path, "policy metadata").get("chosen", {})
        _, _, params = load_policy(self.run_dir, which="best")
        cfg = self.trainer.config
        for s, name in enumerate(cfg.semantics):
            for i in range(cfg.seeds):
                entry = chosen.get(f"{name}/seed{cfg.seed + i}")
                if entry is not None:
                    self.best[s][i] = (entry.get("top_MoS", entry["result"]["MoS"]),
                                       entry["env_steps"], entry["result"])
                    self.rolled_back[s][i] = list(entry.get("rolled_back_at", []))
                    self.rescored[s][i] = entry.get("rescored")
            self.params[s] = jax.tree.map(lambda *x: np.stack(x), *params[name])

    def evaluate(self, runs, env_steps: int) -> list:
        """Evaluate every run; update and write the best; returns per semantics a list (per
        seed) of ``{MoS, SAT, DC}`` means."""
        cfg = self.trainer.config
        # one key for every evaluation (common random numbers): a key drawn anew each time
        # made the maximum over noisy 10-episode scores reward the luckiest draw
        key = selection_key(cfg.seed)
        out, improved = [], False
        self._ready(runs)
        every, _ = self.program(self._actors(runs), key)
        every = jax.device_get(every)
        for s, (name, run) in enumerate(zip(cfg.semantics, runs)):
            actors = jax.device_get(run.learner.actor_params)
            per_seed = []
            for i in range(cfg.seeds):
                result = episode_means(every, s, i)
                per_seed.append(result)
                previous = self.best[s][i]
                replace, top = choose_best(None if previous is None else previous[2],
                                           -np.inf if previous is None else previous[0],
                                           result, cfg.best_tie_band)
                if not replace:
                    self.best[s][i] = (top, previous[1], previous[2])
                else:
                    self.best[s][i] = (top, env_steps, result)
                    self.rescored[s][i] = None    # a final choice made before: of another
                    chosen = jax.tree.map(lambda x, i=i: np.asarray(x[i]), actors)
                    if self.params[s] is None:
                        self.params[s] = jax.tree.map(
                            lambda x: np.repeat(x[None], cfg.seeds, axis=0), chosen)
                    for leaf, new in zip(jax.tree.leaves(self.params[s]),
                                         jax.tree.leaves(chosen)):
                        leaf[i] = new
                    improved = True
            out.append(per_seed)
        if improved and self.run_dir is not None:
            self.write()
        return out

    def rescore(self, runs, results: list, env_steps: int) -> list:
        """The final choice (``config.rescore_episodes``): every run whose best actor was
        chosen before ``env_steps`` (and not just put back) has it and its last actor scored
        again, on the same fresh episodes (:func:`agents.evaluate.rescore_keys`); where the
        last scores better (:func:`final_choice`), it becomes the best, with its evaluation in
        ``results`` (:meth:`evaluate`'s, at ``env_steps``) as what it was chosen on.

        Why: the best is the highest of some 30 scores of the same 10 episodes, and the
        highest of noisy scores favours the policy that was lucky on those episodes (a
        halfcheetah-level best chosen at 10 of 10 at 70k env steps scored 86 of 100 fresh
        episodes, the run's last 98: candidate margin-seed5). Returns one line per run
        rescored."""
        cfg = self.trainer.config
        todo = [(s, i) for s in range(len(cfg.semantics)) for i in range(cfg.seeds)
                if self.best[s][i] is not None and not last_is_best(
                    {"env_steps": self.best[s][i][1], "rolled_back_at": self.rolled_back[s][i]},
                    env_steps)]
        if not cfg.rescore_episodes or not todo:
            return []
        self._ready(runs)
        best_actors = jax.tree.map(lambda *x: np.stack(x), *self.checkpoint_params(runs))
        was = rescored_episodes(self.program, best_actors, cfg)
        now = rescored_episodes(self.program, self._actors(runs), cfg)
        said = []
        for s, i in todo:
            before, after = episode_means(was, s, i), episode_means(now, s, i)
            step = self.best[s][i][1]
            keep_last = final_choice(before, after, cfg.best_tie_band)
            self.rescored[s][i] = {"episodes": cfg.rescore_episodes,
                                   "best": {**before, "env_steps": step},
                                   "last": {**after, "env_steps": int(env_steps)},
                                   "kept": "last" if keep_last else "best"}
            if keep_last:
                result = results[s][i]
                self.best[s][i] = (result["MoS"], int(env_steps), result)
                actor = jax.tree.map(lambda x, i=i: np.asarray(x[i]),
                                     jax.device_get(runs[s].learner.actor_params))
                for leaf, new in zip(jax.tree.leaves(self.params[s]), jax.tree.leaves(actor)):
                    leaf[i] = new
            said.append(f"{cfg.semantics[s]}/seed{cfg.seed + i}: the final choice, on "
                        f"{cfg.rescore_episodes} fresh episodes: the best (at {step:,} env "
                        f"steps) SAT {_sat(before):.0%}, the last (at {env_steps:,}) "
                        f"{_sat(after):.0%}: the {'last' if keep_last else 'best'} is kept "
                        "as the best")
        if self.run_dir is not None:
            self.write()
        return said

    def roll_back(self, runs, results: list, env_steps: int) -> tuple:
        """The guard against late collapse (``config.rollback_band``): every run whose SAT
        in ``results`` (:meth:`evaluate`'s, at ``env_steps``) fell below its best policy's
        by more than the band gets the best actor back, with a fresh actor optimiser state
        (Adam's moments point the way the collapse went). The critic is kept: it is the
        freshest estimate of the returns, and the best actor's own critic is not stored.
        Returns (runs, one line per rollback)."""
        cfg = self.trainer.config
        if not cfg.rollback_band:
            return runs, []
        out, said = [], []
        for s, (name, run, per_seed) in enumerate(zip(cfg.semantics, runs, results)):
            learner = run.learner
            for i, result in enumerate(per_seed):
                best = self.best[s][i]
                if best is None or best[1] == env_steps:
                    continue
                # a SAT rate is a float32 mean of episodes: a fall of exactly the band (2 of
                # 10 episodes at 0.2) reads as a hair more, and is not a fall beyond it
                if not _sat(best[2]) - _sat(result) > cfg.rollback_band + _SAT_ROUNDING:
                    continue
                params = jax.tree.map(lambda x, i=i: jnp.asarray(x[i]), self.params[s])
                fresh = self.trainer.nets.actor_opt.init(params["params"])
                learner = learner.replace(
                    actor_params=_set_seed(learner.actor_params, params, i),
                    actor_opt_state=_set_seed(learner.actor_opt_state, fresh, i))
                self.rolled_back[s][i].append(int(env_steps))
                said.append(f"{name}/seed{cfg.seed + i}: SAT {_sat(result):.0%} at "
                            f"{env_steps:,} env steps, below the best policy's "
                            f"{_sat(best[2]):.0%} (at {best[1]:,}) by more than the rollback "
                            f"band {cfg.rollback_band:g}: its actor is put back to the best")
            out.append(run.replace(learner=learner))
        if not said:
            return runs, []
        if self.run_dir is not None:
            self.write()
        return tuple(self.trainer.place(r) for r in out), said

    def write(self) -> None:
        cfg = self.trainer.config
        chosen = {f"{name}/seed{cfg.seed + i}": {
                      "env_steps": b[1], "result": b[2], "top_MoS": b[0],
                      **({"rolled_back_at": list(back)} if back else {}),
                      **({"rescored": record} if record else {})}
                  for s, name in enumerate(cfg.semantics)
                  for i, (b, back, record) in enumerate(zip(self.best[s], self.rolled_back[s],
                                                            self.rescored[s]))
                  if b is not None}
        final = (f"; at the end, the best and the last scored again on {cfg.rescore_episodes} "
                 "fresh episodes by the same rule, the last kept where it scores better"
                 if cfg.rescore_episodes else "")
        if any(p is None for p in self.params):
            return
        write_policy(self.run_dir, self.trainer, self.params, {
            # the env steps each actor was chosen at (the latest of them here; per run in
            # "chosen"), not how far the run went on training afterwards
            "env_steps": max(entry["env_steps"] for entry in chosen.values()),
            "criterion": "highest SAT rate, then highest MoS, where MoS within "
                         f"{cfg.best_tie_band:g} x the top MoS ties and the larger DC wins; "
                         f"over {cfg.eval_episodes} stochastic episodes{final}",
            "chosen": chosen}, best=True)


_SAT_ROUNDING = 1e-6
"""Below a SAT rate's resolution (an episode in a million) and above float32's rounding of
one."""


def _set_seed(tree, one, i: int):
    """``tree`` (a leading seed axis) with seed ``i``'s entries replaced by ``one``'s."""
    return jax.tree.map(lambda every, x: every.at[i].set(jnp.asarray(x, every.dtype)),
                        tree, one)


# ---- the last policy against the best ------------------------------------------------------
HOLD_BAND = 0.05
"""How far (a SAT rate) the last policy may fall below the best before the run says so."""


def _last_evaluations(run_dir: str) -> dict:
    """``{"SEMANTICS/seedN": (env_steps, SAT rate)}`` of each run's latest evaluation during
    training (metrics.csv's rows with an ``eval_SAT``)."""
    import csv

    last = {}
    try:
        with open(os.path.join(run_dir, "metrics.csv"), newline="") as fh:
            for row in csv.DictReader(fh):
                if row.get("eval_SAT") not in (None, "", "nan"):
                    last[f"{row['semantics']}/seed{row['seed']}"] = (
                        int(float(row["env_steps"])), float(row["eval_SAT"]))
    except OSError:
        return {}
    return last


def last_below_best(run_dir: str, band: float = HOLD_BAND) -> list[str]:
    """One line per run of ``run_dir`` whose last policy's SAT rate, at the last evaluation
    during training, is more than ``band`` below the rate its best policy was kept at
    (policy/best/policy.json); [] where every last policy holds, or there is no best."""
    path = policy_file(run_dir, "best")
    if not os.path.isfile(path):
        return []
    chosen = read_json(path, "policy metadata").get("chosen", {})
    lines = []
    for label, (steps, sat) in _last_evaluations(run_dir).items():
        entry = chosen.get(label)
        if entry is None:
            continue
        best = _sat(entry["result"])
        if sat < best - band and not last_is_best(entry, steps):
            lines.append(f"{label}: the last policy satisfied {sat:.0%} of the evaluation "
                         f"episodes at {steps:,} env steps, the best one {best:.0%} (kept "
                         f"at {entry['env_steps']:,}): use --policy best")
    return lines


def compare_evaluations(last: dict, best: dict, band: float = HOLD_BAND) -> list[str]:
    """One line per policy whose SAT rate in ``last`` (the evaluation.json of a run's last
    policies) is more than ``band`` below its rate in ``best`` (the best policies'); []
    where the two were not scored on the same spec and safety part."""
    if (last.get("spec"), last.get("safety")) != (best.get("spec"), best.get("safety")):
        return []
    lines = []
    for label, result in last["results"].items():
        other = best["results"].get(label)
        if label == "random" or other is None or result["SAT"]["mean"] is None \
                or other["SAT"]["mean"] is None:
            continue
        if result["SAT"]["mean"] < other["SAT"]["mean"] - band:
            lines.append(f"{label}: the last policy satisfied {result['SAT']['count']}/"
                         f"{last['episodes']} episodes, the best one "
                         f"{other['SAT']['count']}/{best['episodes']}: use --policy best")
    return lines
