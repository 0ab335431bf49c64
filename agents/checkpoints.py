"""A run's checkpoints: ``RUN/checkpoints/<env_steps>/``, orbax checkpoints of every run's
whole state (learner, optimisers, replay buffer, envs, keys) and of the best policies kept
so far, so that a resumed run continues bit for bit. Orbax writes each into a temporary
directory and renames it when complete, so a killed run leaves no half-written checkpoint
that a resume could pick up (:func:`agents.rundir.latest_checkpoint` finds the newest).

The replay buffers are saved trimmed to their filled rows, as arrays that alias the
buffers' memory (no copy of the largest state at a save: ``tests/test_memory.py``)."""

from __future__ import annotations

import os

import jax
import numpy as np

from agents import buffer as replay
from agents.rundir import RunDirError

__all__ = ["checkpointer", "save", "restore", "nonempty_leaves", "rebuild"]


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
