"""A preallocated, functional circular replay buffer that lives on the device, and that
stores each observation once.

Layout. A transition (``Stored``) keeps its action, n-step reward and bootstrap weight,
and two int32 *references* to observations, not the observations themselves:

- ``frames`` holds the observation every env sees at every iteration, one row per
  (iteration, env), in a ring of ``frame_iterations`` iterations: the row of iteration
  ``i``, env ``e`` is ``(i % frame_iterations) * num_envs + e``. A transition's ``obs``
  and, when its episode goes on, its ``next_obs`` (the observation ``m`` steps later, which
  is the frame of that later iteration) point here: a reference ``r >= 0``.
- ``terminals`` holds the last observation of each episode that ended (terminated or
  truncated), which no frame holds since the env has been reset to a new start by then.
  A transition that reaches its episode's end points here: ``r < 0`` is slot ``-1 - r``.

So an observation costs ``obs_size`` floats once per env step, plus once per episode end,
instead of twice per transition (obs and next_obs).

The transitions themselves sit in a ring of ``capacity`` in the order they are written
(:func:`add`); transitions flagged invalid (non-finite physics) are not written at all.
:func:`sample` draws uniformly from the filled part, with the same indices as a buffer that
stored ``(obs, next_obs)`` pairs would: the same key gives the same batch.

Eviction. When a ring of observations comes round to a row that a stored transition
still points to (``terminals`` fill faster than expected when episodes are very short, or
invalid steps thin out the transitions), those oldest transitions are no longer sampled:
:func:`sample` draws from the newest ``window`` transitions only. ``frame_iterations`` is
sized so that this never happens without invalid steps, and ``terminals`` holds a quarter
of ``capacity`` (episodes of 4 steps on average before any eviction), so that in runs like
ours the buffer behaves exactly as a pair-storing one (``tests/test_buffer.py`` checks it
against one, batch by batch).
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

__all__ = ["Transition", "Stored", "ReplayBuffer", "init", "refs", "add", "sample", "nbytes",
           "layout", "restart_frames", "window", "observations", "trimmed", "restored",
           "filled_extents",
           "TERMINAL_FRACTION"]

TERMINAL_FRACTION = 4
"""``terminals`` holds ``capacity // TERMINAL_FRACTION`` episode ends (at least one
iteration's worth): until episodes average fewer than this many steps, nothing is evicted."""


@struct.dataclass
class Transition:
    """A sampled batch (or a batch of transitions with their observations)."""
    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    discount: jax.Array   # bootstrap weight: gamma^m (1 - terminated); a truncation bootstraps
    next_obs: jax.Array   # the true next observation (the terminal one at an episode end)


@struct.dataclass
class Stored:
    """A stored transition: observations by reference (see the module docstring)."""
    obs: jax.Array        # int32 frame row
    action: jax.Array
    reward: jax.Array
    discount: jax.Array
    next_obs: jax.Array   # int32: a frame row (>= 0) or a terminal slot (-1 - slot)


@struct.dataclass
class ReplayBuffer:
    data: Stored                  # each field [capacity, ...]
    frames: jax.Array             # [frame_iterations * num_envs, obs]
    terminals: jax.Array          # [terminal_slots, obs]
    position: jax.Array           # next write index into data
    size: jax.Array               # filled slots of data (<= capacity)
    written: jax.Array            # transitions written so far
    iterations: jax.Array         # iterations whose frames are written (frame 0 at init)
    ends: jax.Array               # terminal observations written so far
    evicted: jax.Array            # transitions [0, evicted) in write order are not sampled
    written_after: jax.Array      # [frame_iterations]: `written` after each iteration
    terminal_written_after: jax.Array  # [terminal_slots]: `written` after each end's iteration
    n_step: int = struct.field(pytree_node=False, default=1)

    # the sizes read the trailing axes, so that they hold behind a leading seed axis too
    @property
    def capacity(self) -> int:
        return self.data.reward.shape[-1]

    @property
    def frame_iterations(self) -> int:
        return self.written_after.shape[-1]

    @property
    def num_envs(self) -> int:
        return self.frames.shape[-2] // self.frame_iterations

    @property
    def terminal_slots(self) -> int:
        return self.terminals.shape[-2]


def layout(capacity: int, num_envs: int, n_step: int) -> tuple[int, int]:
    """``(frame_iterations, terminal_slots)`` for a buffer of ``capacity`` transitions.

    A transition leaves the n-step queue at most ``n_step - 1`` iterations after its
    observation was seen, so ``capacity / num_envs + 2 n_step`` iterations of frames cover
    every transition the ring still holds (when every step is valid)."""
    frame_iterations = -(-capacity // num_envs) + 2 * n_step
    return frame_iterations, max(capacity // TERMINAL_FRACTION, num_envs)


def init(capacity: int, first_obs: jax.Array, action_size: int, n_step: int = 1) -> ReplayBuffer:
    """An empty buffer whose first frames are ``first_obs`` ([num_envs, obs]: the envs'
    observations after their reset)."""
    chex.assert_rank(first_obs, 2)
    num_envs, obs_size = first_obs.shape
    frame_iterations, terminal_slots = layout(capacity, num_envs, n_step)
    f32, i32 = jnp.float32, jnp.int32
    data = Stored(obs=jnp.zeros((capacity,), i32), action=jnp.zeros((capacity, action_size), f32),
                  reward=jnp.zeros((capacity,), f32), discount=jnp.zeros((capacity,), f32),
                  next_obs=jnp.zeros((capacity,), i32))
    # one concatenation, not zeros then an update: XLA writes it into the output once
    frames = jnp.concatenate([first_obs.astype(f32),
                              jnp.zeros(((frame_iterations - 1) * num_envs, obs_size), f32)])
    zero = jnp.zeros((), i32)
    return ReplayBuffer(data, frames, jnp.zeros((terminal_slots, obs_size), f32),
                        position=zero, size=zero, written=zero, iterations=jnp.ones((), i32),
                        ends=zero, evicted=zero,
                        written_after=jnp.zeros((frame_iterations,), i32),
                        terminal_written_after=jnp.zeros((terminal_slots,), i32),
                        n_step=n_step)


def nbytes(capacity: int, obs_size: int, action_size: int, num_envs: int = 1,
           n_step: int = 1) -> int:
    """Bytes of one buffer: float32 observations once per frame and terminal slot, the
    transitions' actions, rewards, weights and references, and the eviction logs."""
    frame_iterations, terminal_slots = layout(capacity, num_envs, n_step)
    observations = 4 * obs_size * (frame_iterations * num_envs + terminal_slots)
    transitions = 4 * capacity * (action_size + 4)
    logs = 4 * (frame_iterations + terminal_slots)
    return observations + transitions + logs


def refs(buffer: ReplayBuffer, ended: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The references of this iteration's observations, and of each env's next one: the
    next iteration's frame, or for an env whose episode ``ended`` (and whose last
    observation :func:`add` will keep) its terminal slot, in env order."""
    chex.assert_rank(ended, 1)
    n = buffer.num_envs
    env = jnp.arange(n, dtype=jnp.int32)
    now = ((buffer.iterations - 1) % buffer.frame_iterations) * n + env
    following = (buffer.iterations % buffer.frame_iterations) * n + env
    slot = _end_numbers(buffer, ended) % buffer.terminal_slots
    return now, jnp.where(ended, -1 - slot, following)


def _end_numbers(buffer: ReplayBuffer, ended: jax.Array) -> jax.Array:
    """The number (counting every end written before) that each ``ended`` env's episode end
    gets, in env order; meaningless where not ended."""
    return buffer.ends + jnp.cumsum(ended.astype(jnp.int32)) - 1


def add(buffer: ReplayBuffer, batch: Stored, valid: jax.Array, next_obs: jax.Array,
        last_obs: jax.Array, ended: jax.Array) -> ReplayBuffer:
    """One iteration's writes: the ``valid`` rows of ``batch`` (leading axis ``m``, in
    order), the last observations ``last_obs`` of the envs whose episode ``ended``, and
    ``next_obs`` (every env's observation for the next iteration, after any reset) as
    the next frames. Rows of the observation rings still referenced are evicted first."""
    chex.assert_rank([valid, ended], 1)
    chex.assert_rank([next_obs, last_obs], 2)
    batch = Stored(batch.obs, batch.action, batch.reward, batch.discount, batch.next_obs)
    n, iterations = buffer.num_envs, buffer.frame_iterations
    slots = buffer.terminal_slots
    capacity = buffer.capacity

    # the transitions, in order (an invalid row's index lies out of bounds: dropped)
    offset = jnp.cumsum(valid.astype(jnp.int32)) - 1
    index = jnp.where(valid, (buffer.position + offset) % capacity, capacity)
    data = jax.tree.map(lambda store, x: store.at[index].set(x.astype(store.dtype), mode="drop"),
                        buffer.data, batch)
    count = jnp.sum(valid.astype(jnp.int32))
    written = buffer.written + count

    # the episode ends' last observations; a slot that comes round again evicts every
    # transition written up to the iteration that filled it before
    number = _end_numbers(buffer, ended)
    slot = jnp.where(ended, number % slots, slots)
    reused = ended & (number >= slots)
    evicted = jnp.maximum(buffer.evicted, jnp.max(jnp.where(
        reused, buffer.terminal_written_after[jnp.minimum(slot, slots - 1)], 0)))
    terminals = buffer.terminals.at[slot].set(last_obs.astype(buffer.terminals.dtype),
                                              mode="drop")
    terminal_written_after = buffer.terminal_written_after.at[slot].set(written, mode="drop")

    # the next iteration's frames overwrite those of `iterations` iterations before, whose
    # transitions left the n-step queues by n_step - 1 iterations later
    frame = buffer.iterations % iterations
    rows = frame * n + jnp.arange(n)
    frames = buffer.frames.at[rows].set(next_obs.astype(buffer.frames.dtype))
    overwritten = buffer.iterations - iterations          # the iteration those rows held
    done_by = overwritten + buffer.n_step - 1             # its transitions were written by it
    evicted = jnp.where(overwritten >= 0,
                        jnp.maximum(evicted, buffer.written_after[done_by % iterations]), evicted)
    this = (buffer.iterations - 1) % iterations           # the iteration just stepped
    written_after = buffer.written_after.at[this].set(written)

    return ReplayBuffer(data, frames, terminals, (buffer.position + count) % capacity,
                        jnp.minimum(buffer.size + count, capacity), written,
                        buffer.iterations + 1, buffer.ends + jnp.sum(ended.astype(jnp.int32)),
                        evicted,
                        written_after, terminal_written_after, n_step=buffer.n_step)


def restart_frames(buffer: ReplayBuffer, obs: jax.Array, restarted: jax.Array) -> ReplayBuffer:
    """The current iteration's frames of the envs that ``restarted`` replaced by ``obs``
    ([num_envs, obs]: their new first observations). :func:`add` wrote those frames as the
    episodes' last observations, which the terminal ring keeps: no stored transition refers
    to them (its next observation is the terminal slot), so only the new episode's
    transitions will."""
    chex.assert_rank(obs, 2)
    chex.assert_rank(restarted, 1)
    n = buffer.num_envs
    rows = ((buffer.iterations - 1) % buffer.frame_iterations) * n + jnp.arange(n)
    rows = jnp.where(restarted, rows, buffer.frames.shape[0])   # out of bounds: kept
    frames = buffer.frames.at[rows].set(obs.astype(buffer.frames.dtype), mode="drop")
    return buffer.replace(frames=frames)


def window(buffer: ReplayBuffer) -> jax.Array:
    """How many of the newest transitions may be sampled: the filled part, less the evicted."""
    return jnp.minimum(buffer.size, buffer.written - buffer.evicted)


def sample(buffer: ReplayBuffer, key: chex.PRNGKey, batch_size: int) -> Transition:
    """``batch_size`` transitions drawn uniformly (with replacement) from the sampled window,
    their observations looked up."""
    size = window(buffer)
    draw = jax.random.randint(key, (batch_size,), 0, jnp.maximum(size, 1))
    # with nothing evicted the window is the filled part: slots [0, size), as a buffer of
    # pairs draws them; otherwise the newest `size` slots before the write position
    index = jnp.where(size == buffer.size, draw,
                      (buffer.position - size + draw) % buffer.capacity)
    stored = jax.tree.map(lambda store: store[index], buffer.data)
    return Transition(obs=observations(buffer, stored.obs), action=stored.action,
                      reward=stored.reward, discount=stored.discount,
                      next_obs=observations(buffer, stored.next_obs))


def observations(buffer: ReplayBuffer, ref: jax.Array) -> jax.Array:
    """The observations that references ``ref`` ([k] int32) name: [k, obs]."""
    # both gathers are in bounds whatever the reference; where picks the right one
    frame = buffer.frames[jnp.maximum(ref, 0)]
    terminal = buffer.terminals[jnp.maximum(-1 - ref, 0)]
    return jnp.where((ref >= 0)[:, None], frame, terminal)


# ---- checkpoints: only the filled part -----------------------------------------------------
_FIELDS = ("data", "frames", "terminals", "written_after", "terminal_written_after")


def filled_extents(buffer: ReplayBuffer) -> dict:
    """How many leading rows of each array hold anything (host ints; with a leading seed
    axis, the largest over seeds)."""
    def top(x):
        return int(np.max(np.asarray(x)))

    iterations = min(top(buffer.iterations), buffer.frame_iterations)
    ends = min(top(buffer.ends), buffer.terminal_slots)
    return {"data": top(buffer.size), "frames": iterations * buffer.num_envs,
            "terminals": ends, "written_after": iterations, "terminal_written_after": ends}


def _axis(buffer: ReplayBuffer) -> int:
    """The row axis of the buffer's arrays: 0, or 1 behind a seed axis."""
    return 1 if np.ndim(buffer.size) == 1 else 0


def trimmed(buffer: ReplayBuffer, extents: dict) -> ReplayBuffer:
    """The buffer with each array cut to its filled rows (what a checkpoint saves)."""
    changes = {}
    for field in _FIELDS:
        cut = (slice(None),) * _axis(buffer) + (slice(0, extents[field]),)
        # basic slicing: a view of numpy arrays (no copy of the buffer at a save)
        changes[field] = jax.tree.map(lambda x, c=cut: x[c], getattr(buffer, field))
    return buffer.replace(**changes)


def restored(full: ReplayBuffer, cut: ReplayBuffer, extents: dict) -> ReplayBuffer:
    """``cut`` (a :func:`trimmed` buffer) back in ``full``'s shapes: the saved rows first,
    zeros after. ``full`` may be larger than the buffer that was saved (a resumed run with
    more ``total_steps``): that buffer never wrapped, so its rows keep their places; its
    terminal ring may have, and is laid out again for the larger ring."""
    cut = _reslot_terminals(cut, full.terminal_slots, extents)
    changes, axis = {}, _axis(full)
    for field in _FIELDS:
        def place(store, saved):
            pad = [(0, 0)] * store.ndim
            pad[axis] = (0, store.shape[axis] - saved.shape[axis])
            return jnp.pad(jnp.asarray(saved, store.dtype), pad)

        changes[field] = jax.tree.map(place, getattr(full, field), getattr(cut, field))
    scalars = {name: jnp.asarray(getattr(cut, name)) for name in
               ("position", "size", "written", "iterations", "ends", "evicted")}
    return full.replace(**changes, **scalars)


def _reslot_terminals(cut: ReplayBuffer, new: int, extents: dict) -> ReplayBuffer:
    """A saved terminal ring that wrapped, moved to a ring of ``new`` slots: the end number
    ``k`` goes from slot ``k % old`` to ``k % new``, and the references follow."""
    old = cut.terminal_slots
    if old == new or extents["terminals"] < old:   # unwrapped: slots keep their places
        return cut
    if np.ndim(cut.size):
        seeds = [jax.tree.map(lambda x, i=i: np.asarray(x)[i], cut)
                 for i in range(np.shape(cut.size)[0])]
        moved = [_reslot_terminals(s, new, extents) for s in seeds]
        return jax.tree.map(lambda *x: np.stack(x), *moved)
    ends = int(cut.ends)
    numbers = np.arange(max(ends - min(old, new), 0), ends)     # the ends the new ring keeps
    terminals = np.zeros((new,) + cut.terminals.shape[1:], np.float32)
    after = np.zeros(new, np.int32)
    terminals[numbers % new] = np.asarray(cut.terminals)[numbers % old]
    after[numbers % new] = np.asarray(cut.terminal_written_after)[numbers % old]
    # a reference -1 - s names the newest end k with k % old == s
    ref = np.asarray(cut.data.next_obs)
    slot = -1 - ref
    number = ends - 1 - ((ends - 1 - slot) % old)
    next_obs = np.where(ref < 0, -1 - (number % new), ref).astype(np.int32)
    # ends the new ring no longer holds evict the transitions written with them
    lost = np.arange(max(ends - old, 0), max(ends - new, 0))
    evicted = int(cut.evicted)
    if lost.size:
        evicted = max(evicted, int(np.asarray(cut.terminal_written_after)[lost[-1] % old]))
    return cut.replace(terminals=terminals, terminal_written_after=after,
                       data=cut.data.replace(next_obs=next_obs), evicted=np.int32(evicted))
