"""A run's policy store: ``RUN/policy/``, the last actors' parameters (``params.npz``) with
``policy.json`` beside them, and ``RUN/policy/best/``, the best ones found by the
evaluations during training (when ``eval_every`` > 0; chosen by :mod:`agents.best`).

``policy`` is a symbolic link to a versioned directory ``policy.v<N>``: a new version is
written whole beside the old one and the link is swapped in one atomic rename, so that
``policy/`` and ``policy/best/`` are always both the old or both the new version, never
absent (:func:`write_policy`). A reader (:func:`load_policy`: ``jaxstl evaluate``,
``render``, ``load_controller``) takes both files of one version, even while a training
run publishes new ones."""

from __future__ import annotations

import contextlib
import os
import shutil
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

from agents import sac
from agents.rundir import (POLICIES, MissingPolicy, RunDirError, clean_stranded, load_config,
                           policy_dir, policy_file, policy_versions, read_json, read_npz)
from jaxstl.atomic import atomic_write, fsync_directory, temporary_name, write_json

__all__ = ["POLICIES", "load_policy", "write_policy", "save_policy"]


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
    version = max(policy_versions(run_dir), default=0) + 1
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


# ---- reading ---------------------------------------------------------------------------
_POLICY_KEYS = ("semantics", "seeds", "seed", "obs_size", "action_size", "env_steps")


def load_policy(run_dir: str, which: str = "last"):
    """``(config, meta, params)``: params[semantics][seed index] is an actor's variables.
    A missing policy is a MissingPolicy (a RunDirError and a FileNotFoundError); a damaged
    ``policy.json`` or ``params.npz`` a RunDirError naming the file."""
    if which not in POLICIES:
        raise ValueError(f"unknown policy {which!r}; choose one of {', '.join(POLICIES)}")
    config = load_config(run_dir)
    meta_path, meta, npz_path, stored = _read_policy_files(run_dir, which)
    missing = [k for k in _POLICY_KEYS if k not in meta]
    if missing:
        raise RunDirError(f"{meta_path} is damaged: no {missing[0]!r}")
    nets = sac.make_networks(config, meta["action_size"])
    template = nets.actor.init(jax.random.PRNGKey(0), jnp.zeros((1, meta["obs_size"])))
    flat, treedef = jax.tree_util.tree_flatten_with_path(template)
    params = {}
    for name in meta["semantics"]:
        leaves = []
        for p, leaf in flat:
            key = name + "/" + jax.tree_util.keystr(p)
            want = (meta["seeds"],) + tuple(leaf.shape)
            if key not in stored or stored[key].shape != want:
                found = "missing" if key not in stored else f"of shape {stored[key].shape}"
                raise RunDirError(f"{npz_path} does not match {meta_path} and config.json: "
                                  f"array {key!r} {found}, expected shape {want}")
            leaves.append(stored[key])
        stacked = jax.tree_util.tree_unflatten(treedef, [jnp.asarray(x) for x in leaves])
        params[name] = [jax.tree.map(lambda x, i=i: x[i], stacked)
                        for i in range(meta["seeds"])]
    return config, meta, params


_READ_ATTEMPTS = 20
"""How many newer policy versions :func:`load_policy` follows before it gives up."""


def _read_policy_files(run_dir: str, which: str) -> tuple:
    """``(meta path, meta, npz path, arrays)`` of the policy ``which``, both files from
    one version. A training run may publish a new version while we read
    (:func:`write_policy` swaps the ``policy`` link, then deletes the old
    version): the link is resolved once and both files opened at once (an open file reads
    on after its deletion); a version deleted before they opened is read again from the
    new one."""
    link = policy_dir(run_dir)
    sub = ("best",) if which == "best" else ()
    # read from the version, named in messages as the user knows it (RUN/policy/...)
    meta_path, npz_path = (policy_file(run_dir, which, name)
                           for name in ("policy.json", "params.npz"))
    for _ in range(_READ_ATTEMPTS):
        version = os.path.realpath(link)
        try:
            with open(os.path.join(version, *sub, "policy.json"), "rb") as meta_fh:
                try:
                    npz_fh = open(os.path.join(version, *sub, "params.npz"), "rb")
                except FileNotFoundError:
                    if os.path.realpath(link) != version:
                        continue
                    raise RunDirError(f"{npz_path}: no such file") from None
                with npz_fh:
                    return (meta_path, read_json(meta_path, "policy metadata", meta_fh),
                            npz_path, read_npz(npz_path, npz_fh))
        except FileNotFoundError:
            if os.path.realpath(link) != version:   # deleted by a publish: read the new one
                continue
            if which == "best":
                raise MissingPolicy(f"{run_dir} has no best policy (policy/best/policy.json); "
                                    "it is kept only by runs with eval_every > 0") from None
            raise MissingPolicy(f"{run_dir} has no saved policy (policy/policy.json); "
                                "has its training finished?") from None
    raise RunDirError(f"{link} was replaced {_READ_ATTEMPTS} times while being read; is "
                      "something publishing policies in a loop?")
