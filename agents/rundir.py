"""Run directories on disk: their layout, who may use one, and their plain files.

A run directory holds

- ``config.json``: the full :class:`~agents.config.SACConfig` (resuming reads it back:
  :func:`load_config`);
- ``metrics.csv`` and ``tb/``: the metrics log (:mod:`agents.metrics_log`);
- ``checkpoints/<env_steps>/``: orbax checkpoints of every run's whole state
  (:mod:`agents.checkpoints`; :func:`latest_checkpoint`);
- ``policy/`` and ``policy/best/``: the last and the best actors, a symbolic link to a
  versioned ``policy.v<N>`` (the policy store, :mod:`agents.policies`);
- ``eval-last/``, ``eval-best/``: ``jaxstl evaluate``'s output per policy
  (:func:`evaluation_dir`);
- ``.lock`` while a process trains in it (:class:`RunLock`).

This module checks who may use a directory (:func:`check_run_dir`, :class:`RunLock`) and
cleans what a killed writer leaves (:func:`clean_stranded`). Every file is written by
:func:`jaxstl.atomic.atomic_write` (complete or absent). A damaged file is reported by
:class:`RunDirError`, naming it, not by a traceback. It needs neither the physics nor the
learner.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import os
import re
import shutil
import zipfile
from typing import Optional

import numpy as np

from agents.config import ConfigError, SACConfig, canonical_env, validate
from jaxstl.atomic import is_stranded

__all__ = ["RunDirError", "MissingPolicy", "RunLock", "holds_run", "latest_checkpoint",
           "check_run_dir", "load_config", "read_json", "read_npz", "POLICIES", "policy_dir",
           "policy_file", "policy_versions", "evaluation_dir", "evaluation_file", "clean_stranded",
           "clear_outputs", "RESUMABLE_FIELDS", "resume_config"]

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


RESUMABLE_FIELDS = ("total_steps", "time_budget_min", "checkpoint_every", "driver",
                    "rescore_episodes")
"""What a resumed run may change: anything else would no longer continue the same run (the
final choice only picks among the actors the run trained)."""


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

    @staticmethod
    def held(run_dir: str) -> bool:
        """Whether a process holds ``run_dir``'s lock now (a probe: a shared lock taken and
        dropped at once; a run directory without a lock file is not held)."""
        import fcntl

        path = os.path.join(run_dir, ".lock")
        try:
            fd = os.open(path, os.O_RDONLY)
        except FileNotFoundError:
            return False
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return True
        finally:
            os.close(fd)
        return False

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


# ---- policies: versioned directories behind one symbolic link ---------------------------------
_VERSION = re.compile(r"^policy\.v(\d+)$")
_LEGACY = ("policy.tmp", "policy.old", "policy.best")   # names of the old rename scheme


POLICIES = ("last", "best")
"""The policies a run keeps (:mod:`agents.policies`): the last actors, and the best ones
found by the evaluations during training; each has its evaluation (``RUN/eval-<policy>/``)."""


def policy_dir(run_dir: str) -> str:
    """Where the run's policies are read: ``RUN/policy`` (the link, or a plain directory
    in runs written before the link)."""
    return os.path.join(run_dir, "policy")


def policy_file(run_dir: str, which: str = "last", name: str = "policy.json") -> str:
    """``RUN/policy/NAME`` (the last policy) or ``RUN/policy/best/NAME``: where the policy
    store keeps ``which``'s files, as the user sees them (through the link)."""
    if which not in POLICIES:
        raise ValueError(f"unknown policy {which!r}; choose one of {', '.join(POLICIES)}")
    return os.path.join(policy_dir(run_dir), *(("best",) if which == "best" else ()), name)


def policy_versions(run_dir: str) -> list[int]:
    """The numbers ``N`` of the ``policy.v<N>`` directories in ``run_dir``, ascending."""
    if not os.path.isdir(run_dir):
        return []
    return sorted(int(m.group(1)) for m in map(_VERSION.match, os.listdir(run_dir)) if m)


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


def evaluation_dir(run_dir: str, which: str = "last") -> str:
    """Where ``jaxstl evaluate --policy WHICH`` writes by default: ``RUN/eval-WHICH/``, so
    that evaluating one policy never overwrites the other's files."""
    if which not in POLICIES:
        raise ValueError(f"unknown policy {which!r}; choose one of {', '.join(POLICIES)}")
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
    for which in POLICIES:
        shutil.rmtree(evaluation_dir(run_dir, which), ignore_errors=True)
    shutil.rmtree(os.path.join(run_dir, "tb"), ignore_errors=True)
    clean_stranded(run_dir)
