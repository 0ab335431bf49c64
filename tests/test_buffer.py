"""The replay buffer (agents/buffer.py) against an independent reference: a buffer that
stores every transition's (obs, next_obs) pair, as ours did before it stored observations
once. Driven by the same stream of env steps through the same n-step queues, the two must
sample the same batches from the same keys, bit for bit, wherever nothing is evicted; where
the observation rings do evict, every sampled transition must still be one the reference
holds, among the newest ones."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agents import buffer as replay
from agents import nstep


class PairBuffer:
    """The reference: numpy rows of (obs, action, reward, discount, next_obs), a ring of
    ``capacity`` written in order, invalid rows skipped, uniform draws from [0, size)."""

    def __init__(self, capacity: int):
        self.capacity, self.rows, self.position, self.size = capacity, [None] * capacity, 0, 0
        self.order: list = []   # every row written, in write order (for the eviction test)

    def add(self, transitions, mask) -> None:
        for j in np.flatnonzero(mask):
            row = tuple(np.asarray(getattr(transitions, f)[j]) for f in
                        ("obs", "action", "reward", "discount", "next_obs"))
            self.rows[self.position] = row
            self.order.append(row)
            self.position = (self.position + 1) % self.capacity
            self.size = min(self.size + 1, self.capacity)

    def sample(self, key, batch_size: int):
        index = np.asarray(jax.random.randint(key, (batch_size,), 0, max(self.size, 1)))
        return [self.rows[i] for i in index]


def _stream(seed: int, num_envs: int, obs_size: int, iterations: int, p_end: float,
            p_invalid: float):
    """Env steps as BatchedSTLEnv makes them: per iteration the observation, action,
    reward, flags, the true last observation and the next observation (after a reset)."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(num_envs, obs_size)).astype(np.float32)
    for _ in range(iterations):
        action = rng.normal(size=(num_envs, 1)).astype(np.float32)
        valid = rng.random(num_envs) >= p_invalid
        terminated = (rng.random(num_envs) < p_end / 2) | ~valid
        truncated = (rng.random(num_envs) < p_end / 2) & ~terminated
        reward = np.where(valid, rng.normal(size=num_envs), 0.0).astype(np.float32)
        last = rng.normal(size=(num_envs, obs_size)).astype(np.float32)
        last[~valid] = np.nan
        done = terminated | truncated
        fresh = rng.normal(size=(num_envs, obs_size)).astype(np.float32)
        nxt = np.where(done[:, None], fresh, last)
        yield obs, action, reward, terminated, truncated, valid, last, nxt
        obs = nxt


def _drive(capacity, num_envs, n, iterations, p_end, p_invalid, seed=0, obs_size=3,
           batch=16, restart_late=False):
    """Run both buffers over one stream; yields per iteration (ours, reference, batch
    sampled from ours, batch from the reference). ``restart_late``: ours is driven as the
    trainer drives it: the first frames are placeholders, each iteration's next frames
    are the steps' last observations, and the restarted envs' new first observations
    replace them at the start of the next iteration (``replay.restart_frames``)."""
    gamma = 0.9
    push = jax.jit(jax.vmap(lambda p, *x: nstep.push(p, *x, gamma=gamma)))
    stream = _stream(seed, num_envs, obs_size, iterations, p_end, p_invalid)
    first = next(stream)
    pairs = jax.vmap(lambda _: nstep.init(n, obs_size, 1))(jnp.arange(num_envs))
    queued = jax.vmap(lambda _: nstep.init(n, None, 1))(jnp.arange(num_envs))
    placeholder = jnp.full((num_envs, obs_size), 1e9, jnp.float32)
    ours = replay.init(capacity, placeholder if restart_late else jnp.asarray(first[0]), 1, n)
    restarting = jnp.ones(num_envs, bool)    # before the first iteration: every env
    reference = PairBuffer(capacity)
    add = jax.jit(replay.add)
    restart_frames = jax.jit(replay.restart_frames)
    refs = jax.jit(replay.refs)
    sample = jax.jit(replay.sample, static_argnums=2)
    key = jax.random.PRNGKey(seed)
    for step in [first, *stream]:
        obs, action, reward, terminated, truncated, valid, last, nxt = map(jnp.asarray, step)
        done = terminated | truncated
        if restart_late:
            ours = restart_frames(ours, obs, restarting)
            restarting = done
        pairs, out, mask = push(pairs, obs, action, reward, terminated.astype(jnp.float32),
                                last, done, valid)
        reference.add(jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), out),
                      np.asarray(mask).reshape(-1))
        ended = done & valid
        obs_ref, next_ref = refs(ours, ended)
        queued, out, mask = push(queued, obs_ref, action, reward,
                                 terminated.astype(jnp.float32), next_ref, done, valid)
        flat = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), out)
        ours = add(ours, flat, mask.reshape(-1), last if restart_late else nxt, last, ended)
        key, k = jax.random.split(key)
        yield ours, reference, sample(ours, k, batch), reference.sample(k, batch)


def _rows(batch):
    return [tuple(np.asarray(getattr(batch, f)[i]) for f in
                  ("obs", "action", "reward", "discount", "next_obs"))
            for i in range(batch.reward.shape[0])]


def _same(row, other) -> bool:
    return all(np.array_equal(a, b) for a, b in zip(row, other))


@pytest.mark.parametrize("capacity,num_envs,n,p_end", [
    (64, 2, 3, 0.1),     # wraps about four times; n-step queues across episode ends
    (50, 3, 1, 0.05),    # one-step returns, a capacity that is no multiple of num_envs
    (1000, 2, 3, 0.2),   # never fills: the Table 4 case (capacity = total_steps)
])
@pytest.mark.parametrize("restart_late", [False, True])
def test_same_batches_as_a_buffer_of_pairs(capacity, num_envs, n, p_end, restart_late):
    checked = 0
    for ours, reference, got, want in _drive(capacity, num_envs, n, 250, p_end, 0.0,
                                             restart_late=restart_late):
        assert int(ours.size) == reference.size and int(ours.position) == reference.position
        assert int(replay.window(ours)) == reference.size      # nothing evicted
        if reference.size:
            for g, w in zip(_rows(got), want):
                assert _same(g, w), (g, w)
            checked += 1
    assert checked > 200


@pytest.mark.parametrize("restart_late", [False, True])
def test_invalid_steps_are_never_sampled_and_match_the_reference(restart_late):
    for ours, reference, got, want in _drive(1000, 2, 3, 200, 0.1, 0.05,
                                             restart_late=restart_late):
        for g, w in zip(_rows(got), want):
            assert _same(g, w) and np.all(np.isfinite(g[0])) and np.all(np.isfinite(g[4]))


def test_eviction_samples_only_transitions_the_reference_holds_among_the_newest():
    """Episodes of ~1.5 steps fill the terminal ring (capacity / 4 slots) long before the
    transition ring comes round: the oldest transitions are evicted, never read wrong."""
    evicted = False
    for ours, reference, got, _ in _drive(80, 2, 2, 300, 0.7, 0.02):
        window = int(replay.window(ours))
        evicted |= window < reference.size
        newest = reference.order[-window:] if window else []
        for g in _rows(got):
            assert any(_same(g, w) for w in newest), g
    assert evicted


def test_nbytes_counts_every_array():
    buf = replay.init(1000, jnp.zeros((2, 11)), 3, n_step=3)
    real = sum(x.nbytes for x in jax.tree.leaves(buf)) - 6 * 4   # less the six counters
    assert replay.nbytes(1000, 11, 3, num_envs=2, n_step=3) == real
    # one observation per env step (and per episode end), not two per transition: for
    # Humanoid's 244 observations and 17 actions, under two thirds of the pairs' bytes
    pairs = 4 * 200_000 * (2 * 244 + 17 + 2)
    assert replay.nbytes(200_000, 244, 17, 2, 3) < 0.67 * pairs


def _filled(capacity=64, iterations=120, p_end=0.3, seed=1):
    for ours, *_ in _drive(capacity, 2, 3, iterations, p_end, 0.0, seed=seed):
        pass
    return ours


@pytest.mark.parametrize("iterations", [10, 120])
def test_trimmed_and_restored_give_the_same_buffer(iterations):
    ours = _filled(iterations=iterations)
    extents = replay.filled_extents(ours)
    cut = replay.trimmed(ours, extents)
    assert cut.frames.shape[0] == extents["frames"] <= ours.frames.shape[0]
    if iterations == 10:    # a young buffer: the checkpoint holds a fraction of it
        assert cut.frames.shape[0] < ours.frames.shape[0] / 2
    back = replay.restored(jax.tree.map(jnp.zeros_like, ours), jax.device_get(cut), extents)
    assert jax.tree.all(jax.tree.map(lambda a, b: bool(jnp.array_equal(a, b)), back, ours))


def test_restored_into_a_larger_buffer_keeps_every_sampled_transition():
    """A resumed run with more total_steps gets a larger ring; what it held stays, and a
    wrapped terminal ring is laid out again."""
    small = _filled(capacity=200, iterations=90, p_end=0.6)   # ~54 ends in 50 slots: wraps
    assert int(small.ends) > small.terminals.shape[0]
    extents = replay.filled_extents(small)
    cut = jax.device_get(replay.trimmed(small, extents))
    large = replay.init(400, jnp.zeros((2, 3)), 1, 3)
    back = replay.restored(large, cut, extents)
    assert back.capacity == 400 and int(back.size) == int(small.size)
    window = int(replay.window(back))
    assert 0 < window <= int(replay.window(small))
    # every transition the grown buffer may sample reads what the small one read
    for i in (int(back.position) - window + np.arange(window)) % 400:
        for field in ("obs", "next_obs"):
            got, want = (replay.observations(b, getattr(b.data, field)[i][None])
                         for b in (back, small))
            np.testing.assert_array_equal(got, want)
        for field in ("action", "reward", "discount"):
            np.testing.assert_array_equal(getattr(back.data, field)[i],
                                          getattr(small.data, field)[i])


def test_samples_only_the_filled_part_uniformly():
    """Ten transitions in a ring of 100: 20,000 draws hit each about 2,000 times and never
    an empty slot, and each drawn row's observations are its own."""
    obs = jnp.arange(11, dtype=jnp.float32)[:, None] * jnp.ones((1, 2))
    buf = replay.init(100, obs[:1], 1)
    for t in range(10):
        stored = replay.Stored(obs=jnp.array([t]), action=jnp.array([[float(t + 1)]]),
                               reward=jnp.array([t + 1.0]), discount=jnp.ones(1),
                               next_obs=jnp.array([t + 1]))
        buf = replay.add(buf, stored, jnp.ones(1, bool), obs[t + 1:t + 2], obs[t + 1:t + 2],
                         jnp.zeros(1, bool))
    batch = replay.sample(buf, jax.random.PRNGKey(0), 20000)
    values = np.asarray(batch.reward)
    assert set(np.unique(values)) == set(range(1, 11))
    counts = np.bincount(values.astype(int), minlength=11)[1:]
    assert counts.min() > 1700 and counts.max() < 2300
    np.testing.assert_array_equal(batch.obs[:, 0], values - 1)       # rows stay together
    np.testing.assert_array_equal(batch.next_obs[:, 0], values)
