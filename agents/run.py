"""Training runs on disk: ``jaxstl train`` / ``python -m agents.train``.

A run directory holds

- ``config.json``: the full :class:`~agents.config.SACConfig` (resuming reads it back);
- ``metrics.csv``: one row per log point, semantics and seed (episode STL return, default
  return, episode length, losses, temperature, steps/s, wall time);
- ``tb/``: the same as TensorBoard scalars (tensorboardX);
- ``checkpoints/<env_steps>/``: orbax checkpoints of every run's whole state (learner,
  optimisers, replay buffer, envs, keys), so that a resumed run continues bit for bit.
  Orbax writes each into a temporary directory and renames it when complete, so a killed
  run leaves no half-written checkpoint that a resume could pick up;
- ``policy/``: the actors' parameters with ``policy.json`` beside them, which
  ``jaxstl evaluate`` loads.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import shutil
import sys
import time
from typing import Optional, Sequence

import jax
import numpy as np

from agents import buffer as replay
from agents.config import PRESETS, ConfigError, SACConfig, config_from, validate

__all__ = ["prepare", "train", "main", "build_parser", "memory_needed", "METRIC_COLUMNS",
           "load_config"]

METRIC_COLUMNS = ("env_steps", "semantics", "seed", "episodes", "stl_return",
                  "default_return", "episode_length", "mean_reward", "critic_loss",
                  "actor_loss", "alpha", "entropy", "q_mean", "nonfinite", "steps_per_s",
                  "wall_s")


# ---- memory -----------------------------------------------------------------------------
def _available_memory() -> Optional[int]:
    device = jax.devices()[0]
    if device.platform != "cpu":
        stats = device.memory_stats() or {}
        if "bytes_limit" in stats:
            return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def memory_needed(config: SACConfig, obs_size: int, action_size: int) -> int:
    """Bytes of the replay buffers of all runs, twice (XLA may hold an input and an output
    copy around a chunk, and a checkpoint save stages one more)."""
    runs = config.seeds * len(config.semantics)
    return 2 * runs * replay.nbytes(config.buffer_size, obs_size, action_size)


def check_memory(config: SACConfig, obs_size: int, action_size: int) -> None:
    need, free = memory_needed(config, obs_size, action_size), _available_memory()
    if free is not None and need > 0.9 * free:
        runs = config.seeds * len(config.semantics)
        raise ConfigError(
            f"config field 'buffer_size' = {config.buffer_size}: {runs} replay buffers need "
            f"about {need / 2**30:.2f} GiB, more than the {free / 2**30:.2f} GiB available; "
            "lower buffer_size, seeds or the number of semantics")


# ---- run directory ------------------------------------------------------------------------
def load_config(run_dir: str) -> SACConfig:
    path = os.path.join(run_dir, "config.json")
    if not os.path.isfile(path):
        raise ConfigError(f"{run_dir} is not a run directory (no config.json)")
    with open(path) as fh:
        values = json.load(fh)
    values["semantics"] = tuple(values["semantics"])
    values["hidden_sizes"] = tuple(values["hidden_sizes"])
    return validate(SACConfig(**values))


def write_json_atomically(path: str, obj) -> None:
    """Write JSON to a temporary file beside ``path`` and rename it into place."""
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(obj, fh, indent=2)
    os.replace(tmp, path)


def _checkpointer(run_dir: str):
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


def _save(manager, step: int, runs, host: dict) -> None:
    import orbax.checkpoint as ocp

    manager.save(step, args=ocp.args.Composite(
        state=ocp.args.StandardSave(nonempty_leaves(runs)), host=ocp.args.JsonSave(host)),
        force=True)
    manager.wait_until_finished()


def _restore(manager, trainer):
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


def save_policy(run_dir: str, trainer, runs) -> None:
    """The actors (all semantics and seeds) as ``policy/params.npz`` + ``policy.json``,
    written into a temporary directory and renamed into place."""
    cfg = trainer.config
    final = os.path.join(run_dir, "policy")
    tmp = final + ".tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    arrays = {}
    for name, run in zip(cfg.semantics, runs):
        flat, _ = jax.tree_util.tree_flatten_with_path(run.learner.actor_params)
        for path, leaf in flat:
            arrays[name + "/" + jax.tree_util.keystr(path)] = np.asarray(leaf)
    np.savez(os.path.join(tmp, "params.npz"), **arrays)
    meta = {"env": cfg.env, "semantics": list(cfg.semantics), "seeds": cfg.seeds,
            "seed": cfg.seed, "hidden_sizes": list(cfg.hidden_sizes),
            "obs_size": trainer.obs_size, "action_size": trainer.action_size,
            "backend": cfg.backend, "episode_length": cfg.episode_length,
            "terminate_when_unhealthy": cfg.terminate_when_unhealthy,
            "env_steps": cfg.total_steps}
    write_json_atomically(os.path.join(tmp, "policy.json"), meta)
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)


class _Logs:
    """metrics.csv (rows up to the resumed step kept) and TensorBoard."""

    def __init__(self, run_dir: str, resumed_at: int):
        self.path = os.path.join(run_dir, "metrics.csv")
        rows = []
        if resumed_at and os.path.isfile(self.path):
            with open(self.path, newline="") as fh:
                rows = [r for r in csv.DictReader(fh) if int(r["env_steps"]) <= resumed_at]
        tmp = self.path + ".tmp"
        with open(tmp, "w", newline="") as fh:
            writer = csv.DictWriter(fh, METRIC_COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
        os.replace(tmp, self.path)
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


# ---- the loop ------------------------------------------------------------------------------
def prepare(config: SACConfig):
    """The Trainer of ``config``, after every check that needs no compile: the env, its
    spec and signals (``envs.make``) and the replay buffers' memory."""
    from agents.train import Trainer

    trainer = Trainer(config)
    check_memory(config, trainer.obs_size, trainer.action_size)
    return trainer


def train(config: SACConfig, run_dir: Optional[str] = None, resume: bool = False,
          progress: bool = True, on_chunk=None, trainer=None):
    """Train every run of ``config``; returns ``(trainer, runs)``.

    With ``run_dir`` the run writes config, logs, checkpoints and the policy there, and
    ``resume=True`` continues from its latest checkpoint. ``on_chunk(env_steps, rows)`` is
    called after each log point (tests use it)."""
    from agents.train import summarise

    trainer = prepare(config) if trainer is None else trainer
    manager = logs = None
    done_steps, wall_before = 0, 0.0
    runs = None
    if run_dir is not None:
        os.makedirs(run_dir, exist_ok=True)
        write_json_atomically(os.path.join(run_dir, "config.json"), config.to_dict())
        manager = _checkpointer(run_dir)
        if resume:
            restored = _restore(manager, trainer)
            if restored is not None:
                runs, host = restored
                done_steps, wall_before = int(host["env_steps"]), float(host["wall_s"])
        logs = _Logs(run_dir, done_steps)
    if runs is None:
        runs = trainer.init()

    per_chunk = config.iterations_per_log * config.num_envs
    bar = _ProgressBar(config.total_steps, done_steps, enabled=progress)
    start = time.perf_counter()
    last_checkpoint = done_steps
    try:
        while done_steps < config.total_steps:
            learning = done_steps >= config.learning_starts
            chunk_start = time.perf_counter()
            runs, accs = trainer.chunk(runs, learning)
            accs = jax.device_get(accs)
            seconds = time.perf_counter() - chunk_start
            done_steps += per_chunk
            wall = wall_before + time.perf_counter() - start
            rows = []
            for name, acc in zip(config.semantics, accs):
                for i in range(config.seeds):
                    row = summarise(jax.tree.map(lambda x: x[i], acc), config, learning)
                    row.update(env_steps=done_steps, semantics=name, seed=config.seed + i,
                               steps_per_s=per_chunk / seconds, wall_s=wall)
                    rows.append(row)
            if logs is not None:
                for row in rows:
                    logs.write(row)
                logs.flush()
            bar.update(done_steps, rows, per_chunk / seconds)
            if on_chunk is not None:
                on_chunk(done_steps, rows)
            due = config.checkpoint_every and done_steps - last_checkpoint >= \
                config.checkpoint_every
            if manager is not None and (due or done_steps >= config.total_steps):
                _save(manager, done_steps, runs, {"env_steps": done_steps, "wall_s": wall})
                last_checkpoint = done_steps
    finally:
        bar.close()
        if logs is not None:
            logs.close()
    if run_dir is not None:
        save_policy(run_dir, trainer, runs)
    return trainer, runs


class _ProgressBar:
    """A rich progress bar: steps, steps/s, ETA, the latest mean returns."""

    def __init__(self, total: int, done: int, enabled: bool):
        self.progress = None
        if not enabled:
            return
        from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                                   TimeElapsedColumn, TimeRemainingColumn)

        self.progress = Progress(TextColumn("train"), BarColumn(), MofNCompleteColumn(),
                                 TextColumn("{task.fields[rate]}"), TimeElapsedColumn(),
                                 TextColumn("ETA"), TimeRemainingColumn(),
                                 TextColumn("{task.fields[returns]}"))
        self.task = self.progress.add_task("train", total=total, completed=done,
                                           rate="", returns="")
        self.progress.start()

    def update(self, done: int, rows, rate: float) -> None:
        if self.progress is None:
            return
        by_semantics: dict = {}
        for row in rows:
            by_semantics.setdefault(row["semantics"], []).append(row["stl_return"])
        returns = " ".join(f"{k} {np.nanmean(v):.3g}" if np.isfinite(v).any() else f"{k} -"
                           for k, v in by_semantics.items())
        self.progress.update(self.task, completed=done, rate=f"{rate:,.0f} steps/s",
                             returns="STL return: " + returns)

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()


# ---- command line ---------------------------------------------------------------------------
_FIELD_HELP = {}


def _field_docs() -> dict:
    """Each config field's one-line docstring (read from the source of SACConfig)."""
    if _FIELD_HELP:
        return _FIELD_HELP
    import inspect

    from agents import config as config_module

    lines = inspect.getsource(config_module.SACConfig).splitlines()
    for i, line in enumerate(lines[:-1]):
        stripped = line.strip()
        if ":" in stripped and not stripped.startswith(("\"", "def", "@", "class", "return")):
            name = stripped.split(":")[0].strip()
            doc = lines[i + 1].strip()
            if doc.startswith('"""'):
                _FIELD_HELP[name] = doc.strip('"')
    return _FIELD_HELP


def _parse_field(field: dataclasses.Field, text: str):
    name = field.name
    default = field.default
    try:
        if name in ("semantics",):
            return tuple(s.strip() for s in text.split(",") if s.strip())
        if name == "hidden_sizes":
            return tuple(int(s) for s in text.split(",") if s.strip())
        if isinstance(default, bool):
            if text.lower() in ("1", "true", "yes", "on"):
                return True
            if text.lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError
        if name == "target_entropy":
            return None if text.lower() in ("none", "auto") else float(text)
        if isinstance(default, int):
            return int(text.replace("_", ""))
        if isinstance(default, float):
            return float(text)
        return text
    except ValueError:
        raise ConfigError(f"config field {name!r}: cannot read {text!r}") from None


def add_train_arguments(parser: argparse.ArgumentParser, compare: bool = False) -> None:
    docs = _field_docs()
    parser.add_argument("--preset", default="quick", choices=sorted(PRESETS),
                        help="base configuration (default: quick, sized for a 2-core CPU)")
    if compare:
        parser.add_argument("--run-dir", help="where the experiment writes (default: "
                                              "results/ENV); an existing one is resumed")
    else:
        parser.add_argument("--run-dir", help="where the run writes (default: runs/ENV-"
                                              "SEMANTICS-TIME); with --resume, the run to "
                                              "continue")
        parser.add_argument("--resume", action="store_true",
                            help="continue the run in --run-dir from its latest checkpoint "
                                 "(its config.json; --steps may extend it)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--steps", dest="total_steps", metavar="N",
                        help="alias of --total-steps")
    for field in dataclasses.fields(SACConfig):
        flag = "--" + field.name.replace("_", "-")
        if field.name == "total_steps":
            parser.add_argument(flag, dest="total_steps", help=docs.get(field.name))
            continue
        parser.add_argument(flag, dest=field.name, metavar=field.name.upper(),
                            help=docs.get(field.name))


def fields_given(args) -> dict:
    """The config fields set on the command line, parsed (ConfigError names a bad one)."""
    return {f.name: _parse_field(f, getattr(args, f.name)) for f in dataclasses.fields(SACConfig)
            if getattr(args, f.name, None) is not None}


def config_from_args(args) -> tuple[SACConfig, str, bool]:
    given = fields_given(args)
    if args.resume:
        if not args.run_dir:
            raise ConfigError("--resume needs --run-dir (the run to continue)")
        config = load_config(args.run_dir)
        allowed = {"total_steps", "checkpoint_every", "driver"}
        changed = sorted(k for k, v in given.items() if k not in allowed
                         and v != getattr(config, k))
        if changed:
            raise ConfigError(f"config field {changed[0]!r} differs from the run's "
                              "config.json; a resumed run may only change total_steps, "
                              "checkpoint_every and driver")
        config = validate(config.replace(**{k: v for k, v in given.items() if k in allowed}))
        return config, args.run_dir, True
    env = given.pop("env", SACConfig.env)
    config = config_from(args.preset, env, **given)
    run_dir = args.run_dir or os.path.join(
        "runs", f"{config.env}-{'-'.join(config.semantics)}-{time.strftime('%Y%m%d-%H%M%S')}")
    return config, run_dir, False


def cmd_train(args) -> int:
    """Raises ConfigError (or the KeyError/ValueError of envs.make) before any compile."""
    config, run_dir, resume = config_from_args(args)
    try:
        trainer = prepare(config)
    except KeyError as err:
        raise ConfigError(err.args[0] if err.args else str(err)) from None
    except ValueError as err:
        raise ConfigError(str(err)) from None
    print(f"training {config.env} with {', '.join(config.semantics)} x {config.seeds} seed(s), "
          f"{config.total_steps:,} env steps each, on {jax.devices()[0].platform}; "
          f"run directory {run_dir}", file=sys.stderr)
    train(config, run_dir, resume=resume, progress=not args.no_progress, trainer=trainer)
    print(f"done: policy in {os.path.join(run_dir, 'policy')}, metrics in "
          f"{os.path.join(run_dir, 'metrics.csv')}", file=sys.stderr)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m agents.train",
                                     description="Train SAC on an STL reward.")
    add_train_arguments(parser)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return cmd_train(args)
    except ConfigError as err:
        print(f"train: error: {err}", file=sys.stderr)
        return 2
