"""Run directories on disk: what ``jaxstl train`` writes and ``evaluate`` reads.

A run directory holds

- ``config.json``: the full :class:`~agents.config.SACConfig` (resuming reads it back);
- ``metrics.csv``: one row per log point, semantics and seed (:data:`METRIC_COLUMNS`:
  episode STL return, default return, episode length, losses, temperature, the
  evaluations during training, steps/s, wall time);
- ``tb/``: the same as TensorBoard scalars (tensorboardX);
- ``checkpoints/<env_steps>/``: orbax checkpoints of every run's whole state (learner,
  optimisers, replay buffer, envs, keys) and of the best policies kept so far, so that a
  resumed run continues bit for bit. Orbax writes each into a temporary directory and
  renames it when complete, so a killed run leaves no half-written checkpoint that a
  resume could pick up;
- ``policy/``: the last actors' parameters with ``policy.json`` beside them, and
  ``policy/best/``: the best ones found by the evaluations during training (when
  ``eval_every`` > 0); ``jaxstl evaluate [--policy best]`` loads them. ``policy`` is a
  symbolic link to a versioned directory ``policy.v<N>``: a new version is written whole
  beside the old one and the link is swapped in one atomic rename, so that ``policy/`` and
  ``policy/best/`` are always both the old or both the new version, never absent;
- ``.lock`` while a process trains in it (:class:`RunLock`).

Every file is written by :func:`jaxstl.atomic.atomic_write` (complete or absent). A
damaged file is reported by :class:`RunDirError`, naming it, not by a traceback.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import errno
import json
import os
import re
import shutil
import zipfile
from typing import Optional

import jax
import numpy as np

from agents import buffer as replay
from agents.config import ConfigError, SACConfig, canonical_env, validate
from agents.metrics import EVAL_METRICS, LOG_COLUMNS
from jaxstl.atomic import (atomic_write, fsync_directory, is_stranded, temporary_name,
                           write_json)

__all__ = ["METRIC_COLUMNS", "EVAL_COLUMNS", "RunDirError", "MissingPolicy", "RunLock",
           "holds_run",
           "EVALUATIONS", "evaluation_dir", "evaluation_file",
           "check_run_dir", "load_config", "read_json", "read_npz", "write_policy",
           "save_policy", "policy_dir", "MetricsLog", "nonempty_leaves", "rebuild",
           "clean_stranded", "RESUMABLE_FIELDS", "resume_config"]

METRIC_COLUMNS = LOG_COLUMNS
"""The columns of metrics.csv (:data:`agents.metrics.LOG_COLUMNS`)."""
EVAL_COLUMNS = EVAL_METRICS
"""What an evaluation during training reports (as ``eval_<name>``: means over episodes)."""


class RunDirError(ConfigError):
    """A run directory that cannot be used as asked (it holds a run, holds none, is in
    use), or a damaged file in one; the message names the path."""


class MissingPolicy(RunDirError, FileNotFoundError):
    """A run directory without the policy asked for (training unfinished; no best policy
    kept): a user's error like any RunDirError, and a FileNotFoundError."""


# ---- reading, with errors that name the file ------------------------------------------------
def read_json(path: str, what: str = "file", opened=None) -> dict:
    """A JSON object from ``path`` (or from ``opened``, that file already open in binary
    mode); RunDirError naming the file if it is unreadable, not JSON or not an object."""
    try:
        if opened is not None:
            value = json.loads(opened.read().decode())
        else:
            with open(path) as fh:
                value = json.load(fh)
    except FileNotFoundError:
        raise RunDirError(f"{path}: no such {what}") from None
    except json.JSONDecodeError as err:
        raise RunDirError(f"{path} is damaged: not valid JSON ({err.msg} at line "
                          f"{err.lineno}, column {err.colno})") from None
    except (OSError, UnicodeDecodeError) as err:
        raise RunDirError(f"{path} cannot be read: {err}") from None
    if not isinstance(value, dict):
        raise RunDirError(f"{path} is damaged: expected a JSON object, found "
                          f"{type(value).__name__}")
    return value


def read_npz(path: str, opened=None) -> dict:
    """Every array of an ``.npz`` file (or of ``opened``, that file already open in binary
    mode), loaded now; RunDirError naming the file if it is missing, truncated or not an
    npz archive."""
    try:
        with np.load(path if opened is None else opened, allow_pickle=False) as stored:
            return {name: stored[name] for name in stored.files}
    except FileNotFoundError:
        raise RunDirError(f"{path}: no such file") from None
    except (zipfile.BadZipFile, EOFError, ValueError, OSError, KeyError) as err:
        raise RunDirError(f"{path} is damaged or truncated ({type(err).__name__}: "
                          f"{err}); delete the policy or restore it from a copy") from None


def load_config(run_dir: str) -> SACConfig:
    path = os.path.join(run_dir, "config.json")
    if not os.path.isfile(path):
        raise RunDirError(f"{run_dir} is not a run directory (no config.json)")
    values = read_json(path, "config")
    fields = {f.name for f in dataclasses.fields(SACConfig)}
    unknown = sorted(set(values) - fields)
    if unknown:
        raise RunDirError(f"{path}: unknown config field {unknown[0]!r} (written by another "
                          "version of jaxstl?)")
    try:
        values["semantics"] = tuple(values.get("semantics", SACConfig.semantics))
        if isinstance(values.get("env"), str):   # runs of older versions kept "Ant" as typed
            values["env"] = canonical_env(values["env"])
        for name in ("hidden_sizes", "critic_hidden_sizes"):
            if name in values:
                values[name] = tuple(values[name])
        return validate(SACConfig(**values))
    except ConfigError as err:
        raise RunDirError(f"{path}: {err}") from None
    except TypeError as err:
        raise RunDirError(f"{path} is damaged: {err}") from None


# ---- who may use a run directory -----------------------------------------------------------
def holds_run(run_dir: str) -> bool:
    """Whether ``run_dir`` holds (part of) a training run."""
    return any(os.path.lexists(os.path.join(run_dir, name))
               for name in ("config.json", "metrics.csv", "checkpoints", "policy"))


def latest_checkpoint(run_dir: str) -> Optional[int]:
    """The env steps of the newest complete checkpoint (orbax renames a checkpoint's
    directory to its step only once it is whole), or None."""
    path = os.path.join(run_dir, "checkpoints")
    if not os.path.isdir(path):
        return None
    steps = [int(name) for name in os.listdir(path)
             if name.isdigit() and os.path.isdir(os.path.join(path, name))]
    return max(steps) if steps else None


RESUMABLE_FIELDS = ("total_steps", "time_budget_min", "checkpoint_every", "driver")
"""What a resumed run may change: anything else would no longer continue the same run."""


def resume_config(saved: SACConfig, changes: dict, run_dir: str) -> SACConfig:
    """The config a run saved in ``run_dir`` continues with, given the fields asked for
    (``changes``); a field outside :data:`RESUMABLE_FIELDS` that differs from the saved
    one is refused, naming it. ``jaxstl train --resume``, ``jaxstl compare`` and
    :func:`agents.train.train` all ask this one question."""
    differing = sorted(k for k, v in changes.items()
                       if k not in RESUMABLE_FIELDS and v != getattr(saved, k))
    if differing:
        raise ConfigError(f"config field {differing[0]!r} differs from the config.json of "
                          f"{run_dir}; a resumed run may change only "
                          f"{', '.join(RESUMABLE_FIELDS)} (choose another run directory, or "
                          "the same settings)")
    return validate(saved.replace(**{k: v for k, v in changes.items()
                                     if k in RESUMABLE_FIELDS}))


def check_run_dir(run_dir: str, config: SACConfig, resume: bool,
                  start_if_new: bool = False) -> bool:
    """Whether training into ``run_dir`` continues a checkpoint (True) or starts afresh
    (False), or RunDirError saying why neither may happen. Reads files only: it runs before
    anything compiles.

    - Without ``resume`` a directory that already holds a run is refused (its config,
      metrics, checkpoints and best policy would be overwritten or, worse, picked up).
    - With ``resume`` the run's saved config must agree with ``config`` (:func:
      `resume_config`), and there must be a checkpoint; ``start_if_new`` starts a run that
      has none from scratch instead (a scheduler that reruns the same command)."""
    if not resume:
        if holds_run(run_dir):
            raise RunDirError(f"{run_dir} already holds a run; continue it with --resume, "
                              "or choose a new --run-dir")
        return False
    if not os.path.isfile(os.path.join(run_dir, "config.json")):
        if start_if_new:
            return False
        raise RunDirError(f"{run_dir} holds no run to resume (no config.json); leave out "
                          "--resume to start one there")
    resume_config(load_config(run_dir), config.to_dict(), run_dir)
    if latest_checkpoint(run_dir) is None:
        if start_if_new:
            return False
        raise RunDirError(f"{run_dir} has no checkpoint to resume from (the run stopped "
                          "before its first one); start it again with --resume-or-start, "
                          "or choose a new --run-dir")
    return True


class RunLock:
    """An exclusive lock on a run directory for one training process: ``.lock``, held by
    ``fcntl.flock``. The kernel drops the lock when its process ends, however it ends
    (SIGKILL included), so a killed run never leaves it stuck; the file holds the owner's
    pid for the message a second process gets."""

    def __init__(self, run_dir: str):
        self.path = os.path.join(run_dir, ".lock")
        self.fd = None

    def acquire(self) -> "RunLock":
        import fcntl

        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as err:
                os.close(fd)
                if err.errno not in (errno.EAGAIN, errno.EACCES):
                    raise RunDirError(f"cannot lock {self.path} ({err.strerror}); a file "
                                      "system without flock? use a local --run-dir") from None
                raise RunDirError(f"{os.path.dirname(self.path)} is in use by another "
                                  f"training process ({self._owner()}); wait for it to end "
                                  "or choose another --run-dir") from None
            # the holder before us may have removed the file after we opened it: then we
            # hold a lock on a name nobody else sees; open the path afresh
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self.fd = fd
        return self

    def _owner(self) -> str:
        try:
            with open(self.path) as fh:
                pid = fh.read().strip()
        except OSError:
            pid = ""
        return f"pid {pid}" if pid.isdigit() else "pid unknown"

    def release(self) -> None:
        if self.fd is None:
            return
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)   # while still locked: a waiting process re-opens the path
        os.close(self.fd)
        self.fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


# ---- checkpoints ---------------------------------------------------------------------------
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


def rebuild(abstract, kept: dict):
    """Inverse of :func:`nonempty_leaves` given the tree's abstract shapes (placing the
    result on the devices is the caller's: ``Trainer.place``)."""
    import jax.numpy as jnp

    leaves, treedef = jax.tree.flatten(abstract)
    out = [kept[str(i)] if str(i) in kept else jnp.zeros(leaf.shape, leaf.dtype)
           for i, leaf in enumerate(leaves)]
    return jax.tree.unflatten(treedef, out)


def save(manager, step: int, runs, host: dict, best=None) -> None:
    """Checkpoint ``runs`` (and ``best``, the best policies' host arrays, when given) with
    the JSON-able ``host`` state."""
    import orbax.checkpoint as ocp

    # the replay buffers' filled rows only, as arrays that alias the buffers' memory on a
    # CPU: orbax then writes them without a copy (a numpy array, view or not, it copies
    # whole; a sliced jax array is itself a copy of the filled part)
    # (and one buffer per seed: orbax copies an array whose leading axis is the seed axis)
    extents = [replay.filled_extents(run.buffer) for run in runs]
    runs = tuple(run.replace(buffer=[jax.tree.map(_aliased, replay.trimmed(seed, e))
                                     for seed in _seeds(jax.tree.map(_host_view, run.buffer))])
                 for run, e in zip(runs, extents))
    host = {**host, "buffer_rows": extents}
    items = dict(state=ocp.args.StandardSave(nonempty_leaves(runs)),
                 host=ocp.args.JsonSave(host))
    if best is not None:
        items["best"] = ocp.args.StandardSave(nonempty_leaves(best))
    manager.save(step, args=ocp.args.Composite(**items), force=True)
    manager.wait_until_finished()


def _seeds(buffer) -> list:
    """A buffer with a leading seed axis as one buffer per seed (views where numpy)."""
    return [jax.tree.map(lambda x, i=i: x[i], buffer) for i in range(buffer.size.shape[0])]


def _host_view(x):
    """A CPU array as a numpy view of its memory (no copy); other arrays as they are."""
    on_cpu = isinstance(x, jax.Array) and all(d.platform == "cpu" for d in x.devices())
    return np.asarray(x) if on_cpu else x


def _aliased(x):
    """A numpy view back as a jax array that aliases it (``device_put`` of host memory on
    a CPU copies nothing); a jax array as it is."""
    return jax.device_put(x) if isinstance(x, np.ndarray) else x


def restore(manager, trainer, best_abstract=None):
    """``(runs, host, best)`` from the latest checkpoint (``best`` None where the checkpoint
    holds none or ``best_abstract`` is None), or None without a checkpoint; a checkpoint
    that cannot be read is a RunDirError naming it."""
    import orbax.checkpoint as ocp

    step = manager.latest_step()
    if step is None:
        return None
    path = os.path.join(str(manager.directory), str(step))
    full = trainer.abstract_runs()

    def unreadable(err):
        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
        return RunDirError(f"checkpoint {path} cannot be read ({type(err).__name__}: "
                           f"{first[:200]}); delete that directory to resume from the one "
                           "before it")

    try:   # the host state first: it says how many rows of each replay buffer were saved
        host = dict(manager.restore(step, args=ocp.args.Composite(
            host=ocp.args.JsonRestore()))["host"])
        int(host["env_steps"]), float(host["wall_s"])
    except Exception as err:  # orbax raises many kinds (ValueError, KeyError, OSError, ...)
        raise unreadable(err) from None
    extents = host.get("buffer_rows")
    if extents is None:
        raise RunDirError(f"checkpoint {path} holds a replay buffer of (obs, next_obs) pairs, "
                          "written by a jaxstl before 2026-12-17: resume it with that version, "
                          "or start the run anew")
    for run, e in zip(full, extents):
        if e["data"] > run.buffer.capacity:
            raise RunDirError(
                f"checkpoint {path} holds {e['data']:,} transitions per replay buffer, more "
                f"than the {run.buffer.capacity:,} that total_steps = "
                f"{trainer.config.total_steps:,} keeps: resume with total_steps >= "
                f"{int(host['env_steps']):,}")
    abstract = tuple(jax.eval_shape(
        lambda r, e=e: r.replace(buffer=[replay.trimmed(b, e) for b in _seeds(r.buffer)]), run)
        for run, e in zip(full, extents))
    items = dict(state=ocp.args.StandardRestore(nonempty_leaves(abstract)))
    with_best = best_abstract is not None and os.path.isdir(os.path.join(path, "best"))
    if with_best:
        items["best"] = ocp.args.StandardRestore(nonempty_leaves(best_abstract))
    try:
        restored = manager.restore(step, args=ocp.args.Composite(**items))
        cut = rebuild(abstract, restored["state"])
        best = rebuild(best_abstract, restored["best"]) if with_best else None
    except Exception as err:
        raise unreadable(err) from None
    runs = tuple(c.replace(buffer=replay.restored(
        f.buffer, jax.tree.map(lambda *x: np.stack(x), *c.buffer), e))
        for f, c, e in zip(full, cut, extents))
    return trainer.place(runs), host, best


# ---- policies: versioned directories behind one symbolic link ---------------------------------
_VERSION = re.compile(r"^policy\.v(\d+)$")
_LEGACY = ("policy.tmp", "policy.old", "policy.best")   # names of the old rename scheme


def policy_dir(run_dir: str) -> str:
    """Where the run's policies are read: ``RUN/policy`` (the link, or a plain directory
    in runs written before the link)."""
    return os.path.join(run_dir, "policy")


def _versions(run_dir: str) -> list[int]:
    if not os.path.isdir(run_dir):
        return []
    return sorted(int(m.group(1)) for m in map(_VERSION.match, os.listdir(run_dir)) if m)


def _write_actors(directory: str, trainer, actors, meta_extra: dict) -> None:
    """``actors`` (per semantics: the actor variables with a leading seed axis) as
    ``params.npz`` + ``policy.json`` in the existing ``directory``."""
    cfg = trainer.config
    arrays = {}
    for name, actor in zip(cfg.semantics, actors):
        flat, _ = jax.tree_util.tree_flatten_with_path(actor)
        for path, leaf in flat:
            arrays[name + "/" + jax.tree_util.keystr(path)] = np.asarray(leaf)
    with atomic_write(os.path.join(directory, "params.npz"), "wb") as fh:
        np.savez(fh, **arrays)
    meta = {"env": cfg.env, "semantics": list(cfg.semantics), "seeds": cfg.seeds,
            "seed": cfg.seed, "algorithm": cfg.algorithm,
            "hidden_sizes": list(cfg.hidden_sizes),
            "obs_size": trainer.obs_size, "action_size": trainer.action_size,
            "backend": cfg.backend, "episode_length": cfg.episode_length,
            "terminate_when_unhealthy": cfg.terminate_when_unhealthy, **meta_extra}
    write_json(os.path.join(directory, "policy.json"), meta)


def _copy_tree(source: str, target: str) -> None:
    """A copy of ``source`` at ``target``, by hard links where the filesystem has them
    (the files are never written in place, only replaced, so sharing them is safe)."""
    shutil.copytree(source, target, symlinks=True, copy_function=_link_or_copy)


def _link_or_copy(source: str, target: str) -> None:
    try:
        os.link(source, target)
    except OSError:
        shutil.copy2(source, target)


def _publish(run_dir: str, last=None, best=None) -> str:
    """A new version of ``policy/``: ``last`` and ``best`` (each ``(trainer, actors,
    meta_extra)`` or None to keep the current one) written into ``policy.v<N+1>``, then the
    ``policy`` link swapped to it in one rename, then the old versions removed."""
    link = policy_dir(run_dir)
    current = os.path.realpath(link) if os.path.lexists(link) else None
    if current is not None and not os.path.isdir(current):
        current = None
    version = max(_versions(run_dir), default=0) + 1
    name = f"policy.v{version}"
    target = os.path.join(run_dir, name)
    os.makedirs(target)   # one past the highest version: never there (we hold the lock)
    if last is not None:
        _write_actors(target, *last)
    elif current is not None:
        for file in ("params.npz", "policy.json"):
            if os.path.isfile(os.path.join(current, file)):
                _link_or_copy(os.path.join(current, file), os.path.join(target, file))
    if best is not None:
        os.makedirs(os.path.join(target, "best"))
        _write_actors(os.path.join(target, "best"), *best)
    elif current is not None and os.path.isdir(os.path.join(current, "best")):
        _copy_tree(os.path.join(current, "best"), os.path.join(target, "best"))
    fsync_directory(target)
    if os.path.isdir(link) and not os.path.islink(link):
        # a plain policy/ directory of a run written before the link: moved aside once (the
        # only moment without policy/), then replaced by the link like any version
        os.replace(link, os.path.join(run_dir, "policy.v0"))
    pending = os.path.join(run_dir, temporary_name("policy", "link"))   # is_temporary
    with contextlib.suppress(FileNotFoundError):
        os.unlink(pending)
    os.symlink(name, pending)
    os.replace(pending, link)     # the one atomic switch
    fsync_directory(run_dir)
    clean_stranded(run_dir)
    return target


def write_policy(run_dir: str, trainer, actors, extra: Optional[dict] = None,
                 best: bool = False) -> None:
    """``actors`` (per semantics: the actor variables with a leading seed axis) as the
    run's last policy (``policy/``) or, with ``best``, its best one (``policy/best/``);
    the other is carried over unchanged. ``extra`` is added to ``policy.json``."""
    entry = (trainer, actors, dict(extra or {}))
    _publish(run_dir, last=None if best else entry, best=entry if best else None)


def save_policy(run_dir: str, trainer, runs, env_steps: Optional[int] = None) -> None:
    """The last actors (all semantics and seeds) in ``policy/`` (``policy/best/`` is carried
    over); ``env_steps``: how far they trained (default total_steps; less where a time
    budget stopped the run)."""
    steps = trainer.config.total_steps if env_steps is None else int(env_steps)
    write_policy(run_dir, trainer, [run.learner.actor_params for run in runs],
                 {"env_steps": steps})


def clean_stranded(run_dir: str) -> list[str]:
    """Remove what a killed writer can leave in a run directory: policy versions the link
    does not point to, pending links, the old scheme's ``policy.tmp/.old/.best`` and
    :func:`~jaxstl.atomic.atomic_write`'s temporary files whose writer has ended (a
    concurrent ``jaxstl evaluate``'s are left alone: :func:`~jaxstl.atomic.is_stranded`).
    Returns the removed names."""
    if not os.path.isdir(run_dir):
        return []
    link = policy_dir(run_dir)
    live = os.path.basename(os.path.realpath(link)) if os.path.islink(link) else None
    removed = []
    for name in os.listdir(run_dir):
        path = os.path.join(run_dir, name)
        stale = (_VERSION.match(name) and name != live) or name in _LEGACY \
            or is_stranded(name)     # atomic_write's files and pending policy links
        if not stale:
            continue
        if os.path.isdir(path) and not os.path.islink(path):
            shutil.rmtree(path, ignore_errors=True)
        else:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(path)
        removed.append(name)
    return removed


EVALUATIONS = ("last", "best")
"""The policies a run keeps, and so the evaluations it can hold (``RUN/eval-<policy>/``)."""


def evaluation_dir(run_dir: str, which: str = "last") -> str:
    """Where ``jaxstl evaluate --policy WHICH`` writes by default: ``RUN/eval-WHICH/``, so
    that evaluating one policy never overwrites the other's files."""
    if which not in EVALUATIONS:
        raise ValueError(f"unknown policy {which!r}; choose one of {', '.join(EVALUATIONS)}")
    return os.path.join(run_dir, f"eval-{which}")


def evaluation_file(run_dir: str, which: str = "last", name: str = "evaluation.csv") -> str:
    """The path of ``name`` in the run's evaluation of its ``which`` policies. Runs
    evaluated by versions before ``eval-last/`` kept the last policies' files in the run
    directory itself: where only that file exists, it is the one returned."""
    path = os.path.join(evaluation_dir(run_dir, which), name)
    legacy = os.path.join(run_dir, name)
    if which == "last" and not os.path.exists(path) and os.path.exists(legacy):
        return legacy
    return path


def clear_outputs(run_dir: str) -> None:
    """Remove a run's outputs before it starts again from scratch (``--resume-or-start``
    on a run that never reached its first checkpoint)."""
    link = policy_dir(run_dir)
    if os.path.islink(link) or os.path.isfile(link):
        os.unlink(link)
    elif os.path.isdir(link):
        shutil.rmtree(link)
    for name in ("metrics.csv", "evaluation.json", "evaluation.csv"):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(os.path.join(run_dir, name))
    for which in EVALUATIONS:
        shutil.rmtree(evaluation_dir(run_dir, which), ignore_errors=True)
    shutil.rmtree(os.path.join(run_dir, "tb"), ignore_errors=True)
    clean_stranded(run_dir)


# ---- metrics ------------------------------------------------------------------------------
def read_metric_rows(path: str, up_to: Optional[int] = None) -> list[dict]:
    """The rows of a metrics.csv (those with ``env_steps <= up_to`` where given);
    RunDirError naming the file and line where it is damaged."""
    try:
        with open(path, newline="") as fh:
            reader = csv.DictReader(fh)
            if reader.fieldnames is None or "env_steps" not in reader.fieldnames:
                raise RunDirError(f"{path} is damaged: no header row with env_steps")
            rows = []
            for row in reader:
                try:
                    steps = int(row["env_steps"])
                except (TypeError, ValueError):
                    raise RunDirError(f"{path}, line {reader.line_num}: env_steps "
                                      f"{row.get('env_steps')!r} is not an integer "
                                      "(the file is damaged)") from None
                if None in row or any(v is None for v in row.values()):
                    raise RunDirError(f"{path}, line {reader.line_num}: expected "
                                      f"{len(reader.fieldnames)} cells (the file is "
                                      "damaged)")
                if up_to is None or steps <= up_to:
                    rows.append(row)
            return rows
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise RunDirError(f"{path} cannot be read: {err}") from None


class MetricsLog:
    """metrics.csv (rows up to the resumed step kept) and TensorBoard. The CSV is
    rewritten whole, atomically, at every flush (a few hundred rows), so a kill leaves the
    old complete file, never a torn last line."""

    def __init__(self, run_dir: str, resumed_at: int):
        self.path = os.path.join(run_dir, "metrics.csv")
        self.rows = []
        if resumed_at and os.path.isfile(self.path):
            self.rows = [{k: r.get(k, "") for k in METRIC_COLUMNS}
                         for r in read_metric_rows(self.path, up_to=resumed_at)]
        self._write_csv()
        try:
            from tensorboardX import SummaryWriter

            # purge_step: TensorBoard drops the events a killed run logged after its
            # checkpoint, which the resumed run logs again
            self.tb = SummaryWriter(os.path.join(run_dir, "tb"),
                                    purge_step=resumed_at + 1 if resumed_at else None)
        except ImportError:  # pragma: no cover - tensorboardX is a dependency
            self.tb = None

    def _write_csv(self) -> None:
        with atomic_write(self.path, newline="") as fh:
            writer = csv.DictWriter(fh, METRIC_COLUMNS)
            writer.writeheader()
            writer.writerows(self.rows)

    def write(self, row: dict) -> None:
        unknown = sorted(set(row) - set(METRIC_COLUMNS))
        if unknown:   # a name missing from agents.metrics: never dropped silently
            raise ValueError(f"metrics.csv has no column {unknown[0]!r} "
                             "(add it to agents.metrics.LOG_COLUMNS)")
        self.rows.append({k: row.get(k, "") for k in METRIC_COLUMNS})
        if self.tb is not None:
            tag = f"{row['semantics']}/seed{row['seed']}"
            for key in METRIC_COLUMNS[3:]:
                value = row.get(key)
                if isinstance(value, (int, float)) and np.isfinite(value):
                    self.tb.add_scalar(f"{tag}/{key}", value, row["env_steps"])

    def flush(self) -> None:
        self._write_csv()
        if self.tb is not None:
            self.tb.flush()

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()
