"""Run directories on disk: what ``jaxstl train`` writes and ``evaluate`` reads.

A run directory holds

- ``config.json``: the full :class:`~agents.config.SACConfig` (resuming reads it back);
- ``metrics.csv``: one row per log point, semantics and seed (:data:`METRIC_COLUMNS`:
  episode STL return, default return, episode length, losses, temperature, the
  evaluations during training, steps/s, wall time);
- ``tb/``: the same as TensorBoard scalars (tensorboardX);
- ``checkpoints/<env_steps>/``: orbax checkpoints of every run's whole state (learner,
  optimisers, replay buffer, envs, keys), so that a resumed run continues bit for bit.
  Orbax writes each into a temporary directory and renames it when complete, so a killed
  run leaves no half-written checkpoint that a resume could pick up;
- ``policy/``: the last actors' parameters with ``policy.json`` beside them, and
  ``policy/best/``: the best ones found by the evaluations during training (when
  ``eval_every`` > 0); ``jaxstl evaluate [--policy best]`` loads them.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
from typing import Optional

import jax
import numpy as np

from agents.config import ConfigError, SACConfig, validate
from jaxstl.atomic import atomic_write, write_json

__all__ = ["METRIC_COLUMNS", "EVAL_COLUMNS", "load_config", "write_policy", "save_policy",
           "MetricsLog", "nonempty_leaves", "rebuild"]

METRIC_COLUMNS = ("env_steps", "semantics", "seed", "episodes", "stl_return",
                  "default_return", "episode_length", "mean_reward", "critic_loss",
                  "actor_loss", "alpha_loss", "alpha", "entropy", "q_mean", "nonfinite",
                  "eval_MoS", "eval_SAT", "eval_DC", "steps_per_s", "wall_s")
EVAL_COLUMNS = ("MoS", "SAT", "DC")
"""What an evaluation during training reports (as ``eval_<name>``: means over episodes)."""



# ---- run directory ------------------------------------------------------------------------
def load_config(run_dir: str) -> SACConfig:
    path = os.path.join(run_dir, "config.json")
    if not os.path.isfile(path):
        raise ConfigError(f"{run_dir} is not a run directory (no config.json)")
    with open(path) as fh:
        values = json.load(fh)
    values["semantics"] = tuple(values["semantics"])
    for name in ("hidden_sizes", "critic_hidden_sizes"):
        if name in values:
            values[name] = tuple(values[name])
    return validate(SACConfig(**values))


RESUMABLE_FIELDS = ("total_steps", "time_budget_min", "checkpoint_every", "driver")
"""What a resumed run may change: anything else would no longer continue the same run."""


def resume_config(saved: SACConfig, changes: dict, run_dir: str) -> SACConfig:
    """The config a run saved in ``run_dir`` continues with, given the fields asked for
    (``changes``); a field outside :data:`RESUMABLE_FIELDS` that differs from the saved
    one is refused, naming it. ``jaxstl train --resume`` and ``jaxstl compare`` both ask
    this one question."""
    differing = sorted(k for k, v in changes.items()
                       if k not in RESUMABLE_FIELDS and v != getattr(saved, k))
    if differing:
        raise ConfigError(f"config field {differing[0]!r} differs from the config.json of "
                          f"{run_dir}; a resumed run may change only "
                          f"{', '.join(RESUMABLE_FIELDS)} (choose another run directory, or "
                          "the same settings)")
    return validate(saved.replace(**{k: v for k, v in changes.items()
                                     if k in RESUMABLE_FIELDS}))


def checkpointer(run_dir: str):
    import orbax.checkpoint as ocp

    options = ocp.CheckpointManagerOptions(max_to_keep=2, create=True,
                                           enable_async_checkpointing=False,
                                           cleanup_tmp_directories=True)
    return ocp.CheckpointManager(os.path.abspath(os.path.join(run_dir, "checkpoints")),
                                 options=options)


def nonempty_leaves(tree) -> dict:
    """The tree's leaves with at least one element, keyed by their flat index. Orbax
    refuses zero-size arrays, and MJX states have some (``act`` of a model without
    actuator state); they are rebuilt from the abstract tree on restore."""
    return {str(i): x for i, x in enumerate(jax.tree.leaves(tree)) if np.size(x)}


def rebuild(abstract, kept: dict, sharding=None):
    """Inverse of :func:`nonempty_leaves` given the tree's abstract shapes."""
    import jax.numpy as jnp

    leaves, treedef = jax.tree.flatten(abstract)
    out = []
    for i, leaf in enumerate(leaves):
        if str(i) in kept:
            out.append(kept[str(i)])
        else:
            zeros = jnp.zeros(leaf.shape, leaf.dtype)
            out.append(zeros if sharding is None else jax.device_put(zeros, sharding))
    return jax.tree.unflatten(treedef, out)


def save(manager, step: int, runs, host: dict) -> None:
    import orbax.checkpoint as ocp

    manager.save(step, args=ocp.args.Composite(
        state=ocp.args.StandardSave(nonempty_leaves(runs)), host=ocp.args.JsonSave(host)),
        force=True)
    manager.wait_until_finished()


def restore(manager, trainer):
    import orbax.checkpoint as ocp

    step = manager.latest_step()
    if step is None:
        return None
    abstract = trainer.abstract_runs()
    sharding = trainer.seed_sharding
    if sharding is not None:
        abstract = jax.tree.map(
            lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding), abstract)
    restored = manager.restore(step, args=ocp.args.Composite(
        state=ocp.args.StandardRestore(nonempty_leaves(abstract)),
        host=ocp.args.JsonRestore()))
    return rebuild(abstract, restored["state"], sharding), restored["host"]


def write_policy(final: str, trainer, actors, extra: Optional[dict] = None) -> None:
    """``actors`` (per semantics: the actor variables with a leading seed axis) as
    ``params.npz`` + ``policy.json`` in ``final``, written into a temporary directory and
    renamed into place."""
    cfg = trainer.config
    tmp = final + ".tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    arrays = {}
    for name, actor in zip(cfg.semantics, actors):
        flat, _ = jax.tree_util.tree_flatten_with_path(actor)
        for path, leaf in flat:
            arrays[name + "/" + jax.tree_util.keystr(path)] = np.asarray(leaf)
    with atomic_write(os.path.join(tmp, "params.npz"), "wb") as fh:
        np.savez(fh, **arrays)
    meta = {"env": cfg.env, "semantics": list(cfg.semantics), "seeds": cfg.seeds,
            "seed": cfg.seed, "algorithm": cfg.algorithm,
            "hidden_sizes": list(cfg.hidden_sizes),
            "obs_size": trainer.obs_size, "action_size": trainer.action_size,
            "backend": cfg.backend, "episode_length": cfg.episode_length,
            "terminate_when_unhealthy": cfg.terminate_when_unhealthy,
            "env_steps": cfg.total_steps, **(extra or {})}
    write_json(os.path.join(tmp, "policy.json"), meta)
    backup = final + ".old"
    shutil.rmtree(backup, ignore_errors=True)
    if os.path.isdir(final):
        os.replace(final, backup)
    os.replace(tmp, final)
    shutil.rmtree(backup, ignore_errors=True)


def save_policy(run_dir: str, trainer, runs, env_steps: Optional[int] = None) -> None:
    """The last actors (all semantics and seeds) in ``policy/`` (``policy/best/``, kept by
    :class:`BestPolicies`, is carried over); ``env_steps``: how far they trained (default
    total_steps; less where a time budget stopped the run)."""
    final = os.path.join(run_dir, "policy")
    best = os.path.join(final, "best")
    keep = None
    if os.path.isdir(best):
        keep = final + ".best"
        shutil.rmtree(keep, ignore_errors=True)
        os.replace(best, keep)
    write_policy(final, trainer, [run.learner.actor_params for run in runs],
                 None if env_steps is None else {"env_steps": int(env_steps)})
    if keep is not None:
        os.replace(keep, best)



class MetricsLog:
    """metrics.csv (rows up to the resumed step kept) and TensorBoard."""

    def __init__(self, run_dir: str, resumed_at: int):
        self.path = os.path.join(run_dir, "metrics.csv")
        rows = []
        if resumed_at and os.path.isfile(self.path):
            with open(self.path, newline="") as fh:
                rows = [r for r in csv.DictReader(fh) if int(r["env_steps"]) <= resumed_at]
        with atomic_write(self.path, newline="") as fh:
            writer = csv.DictWriter(fh, METRIC_COLUMNS, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(rows)
        self.fh = open(self.path, "a", newline="")
        self.writer = csv.DictWriter(self.fh, METRIC_COLUMNS)
        try:
            from tensorboardX import SummaryWriter

            self.tb = SummaryWriter(os.path.join(run_dir, "tb"))
        except ImportError:  # pragma: no cover - tensorboardX is a dependency
            self.tb = None

    def write(self, row: dict) -> None:
        self.writer.writerow({k: row.get(k, "") for k in METRIC_COLUMNS})
        if self.tb is not None:
            tag = f"{row['semantics']}/seed{row['seed']}"
            for key in METRIC_COLUMNS[3:]:
                value = row.get(key)
                if isinstance(value, (int, float)) and np.isfinite(value):
                    self.tb.add_scalar(f"{tag}/{key}", value, row["env_steps"])

    def flush(self) -> None:
        self.fh.flush()
        if self.tb is not None:
            self.tb.flush()

    def close(self) -> None:
        self.fh.close()
        if self.tb is not None:
            self.tb.close()


