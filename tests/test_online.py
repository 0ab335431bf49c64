"""The online monitor (docs/semantics.md §5): run == offline robustness of the past form, step by step,
per-stream resets, batching two ways, finite_from_start, bad input."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import jaxstl
from jaxstl import Monitor, robustness, to_past
from tests.reference import ref_trace
from tests.strategies import formulas, traces

HOPPER = "eventually[0,15](v > 0.5) and always[0,20]((z > 0.7) and (abs(a) < 1))"


def _close(got, want, rtol=1e-5, atol=1e-5):
    got, want = np.asarray(got, np.float64), np.asarray(want, np.float64)
    same = np.isinf(want) & (got == want)
    np.testing.assert_allclose(np.where(same, 0, got), np.where(same, 0, want), rtol=rtol,
                               atol=atol)


@pytest.mark.parametrize("sliding", [False, True], ids=["rings", "sliding"])
@pytest.mark.parametrize("name", list(jaxstl.SEMANTICS + jaxstl.EXTENSIONS))
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(phi=formulas(max_leaves=5, constants=True, max_b=4), sig=traces(9))
def test_run_equals_offline_robustness_of_the_past_form(name, sliding, phi, sig):
    online = Monitor(phi, name).run(sig, sliding=sliding)
    offline = robustness(to_past(phi), sig, name)
    _close(online, offline)


def test_hand_computed_reward_trace():
    # Online eventually[0,2] is once[0,2]: the max over the last three samples since reset.
    v = np.array([0.1, 0.9, 0.2, 0.3, 0.0, 0.6], np.float32)
    mon = Monitor("eventually[0,2](v > 0.5)", "classical")
    np.testing.assert_allclose(mon.run({"v": v}), [-0.4, 0.4, 0.4, 0.4, -0.2, 0.1], atol=1e-7)
    # stepping by hand gives the same, and a reset forgets the past
    state = mon.init()
    rewards = []
    for t, vt in enumerate(v):
        if t == 3:
            state = mon.reset(state)
        state, r = mon.step(state, {"v": vt})
        rewards.append(float(r))
    np.testing.assert_allclose(rewards, [-0.4, 0.4, 0.4, -0.2, -0.2, 0.1], atol=1e-7)


def test_hopper_spec_against_the_exact_reference():
    rng = np.random.default_rng(0)
    T = 40
    sig = {"v": rng.uniform(-1, 1.5, T).astype(np.float32),
           "z": rng.uniform(0.5, 1.5, T).astype(np.float32),
           "a": rng.uniform(-1.2, 1.2, T).astype(np.float32)}
    past = to_past(jaxstl.parse(HOPPER))
    for name in ("classical", "sss", "softmax", "lse"):
        _close(Monitor(HOPPER, name).run(sig), ref_trace(past, sig, name), rtol=1e-4, atol=1e-4)


def test_per_stream_reset_and_batching_two_ways():
    mon = Monitor("eventually[0,3](v > 0.5) and (x > 0 since[0,2] v < 1)", "sss")
    rng = np.random.default_rng(1)
    n, T = 5, 12
    v = rng.normal(size=(n, T)).astype(np.float32)
    x = rng.normal(size=(n, T)).astype(np.float32)
    done = np.zeros((n, T), bool)
    done[1, 4] = done[3, 7] = done[3, 8] = True      # reset these streams before step t

    def rollout_batched(sliding):
        state = mon.init(batch_shape=(n,), sliding=sliding)
        out = []
        for t in range(T):
            state = mon.reset(state, where=done[:, t])
            state, r = mon.step(state, {"v": v[:, t], "x": x[:, t]})
            out.append(r)
        return np.stack(out, -1)

    def rollout_vmapped():
        state = jax.vmap(lambda _: mon.init())(jnp.arange(n))
        step = jax.jit(jax.vmap(mon.step))
        reset = jax.vmap(mon.reset)
        out = []
        for t in range(T):
            state = reset(state, jnp.asarray(done[:, t]))
            state, r = step(state, {"v": v[:, t], "x": x[:, t]})
            out.append(r)
        return np.stack(out, -1)

    batched, mapped = rollout_batched(False), rollout_vmapped()
    np.testing.assert_allclose(batched, mapped, rtol=1e-6)
    np.testing.assert_allclose(rollout_batched(True), batched, rtol=1e-5, atol=1e-6)
    # each stream equals a fresh run of its own episode segments
    for i in range(n):
        starts = [0] + [t for t in range(T) if done[i, t]] + [T]
        for s, e in zip(starts[:-1], starts[1:]):
            if s == e:
                continue
            seg = mon.run({"v": v[i, s:e], "x": x[i, s:e]})
            _close(batched[i, s:e], seg, rtol=1e-6, atol=1e-6)


def test_step_under_jit_and_scan_and_grad():
    mon = Monitor(HOPPER, "sss")
    T = 25
    rng = np.random.default_rng(2)
    sig = {k: jnp.asarray(rng.normal(size=(3, T)), jnp.float32) for k in "vza"}

    @jax.jit
    def total(v):
        def body(state, xs):
            return mon.step(state, xs)
        xs = {"v": v.T, "z": sig["z"].T, "a": sig["a"].T}
        _, r = jax.lax.scan(body, mon.init((3,)), xs)
        return r.T

    _close(total(sig["v"]), mon.run(sig))
    grad = jax.grad(lambda v: total(v).sum())(sig["v"])
    assert bool(jnp.all(jnp.isfinite(grad))) and float(jnp.abs(grad).sum()) > 0


def test_ring_wraps_many_times():
    # 3 * (b+1) + 2 steps through a ring of length 5: still a sliding window.
    v = np.sin(np.arange(17, dtype=np.float32))
    got = Monitor("historically[0,4](v < 0.9)").run({"v": v})
    want = [min(0.9 - v[max(0, t - 4):t + 1]) for t in range(17)]
    np.testing.assert_allclose(got, want, rtol=1e-6)


@pytest.mark.parametrize("spec, finite", [
    (HOPPER, True),
    ("eventually[1,3](x > 0)", False),         # empty window right after a reset
    ("always[2,3](x > 0) or x > 1", False),
    ("true", False),
    ("true and x > 0", True),                 # conj drops +inf
    ("false or x > 0", True),
    ("x > 0 or true", False),
    ("not (x > 0 until[1,2] x < 1)", False),
    ("x > 0 until[0,2] x < 1", True),
    ("once[0,2](historically[0,3](x > 0)) implies x > 2", True),
    ("historically[0,3](x > 0 or false)", True),
])
def test_finite_from_start(spec, finite):
    mon = Monitor(spec)
    assert mon.finite_from_start is finite
    if finite:
        values = mon.run({n: np.linspace(-1, 1, 10, dtype=np.float32) for n in mon.signals})
        assert bool(jnp.all(jnp.isfinite(values)))


def test_infinite_right_after_reset_is_reported_and_seen():
    mon = Monitor("eventually[2,3](x > 0)")
    out = np.asarray(mon.run({"x": np.ones(5, np.float32)}))
    assert out[0] == -math.inf and out[1] == -math.inf and out[2] == 1


def test_bad_input():
    mon = Monitor(HOPPER, "classical")
    state = mon.init((2,))
    with pytest.raises(KeyError, match="'z'"):
        mon.step(state, {"v": jnp.zeros(2), "a": jnp.zeros(2)})
    with pytest.raises(ValueError, match="streams"):
        mon.step(state, {"v": jnp.zeros(3), "z": jnp.zeros(3), "a": jnp.zeros(3)})
    with pytest.raises(ValueError, match="unknown semantics"):
        Monitor(HOPPER, "fuzzy")
    with pytest.raises(jaxstl.ParseError):
        Monitor("eventually[0,1]")
    with pytest.raises(ValueError, match="time axis"):
        mon.run({"v": 1.0, "z": 1.0, "a": 1.0})


def test_monitor_describes_itself():
    mon = Monitor(HOPPER, "sss")
    assert mon.signals == ("a", "v", "z") and mon.horizon == 20
    assert mon.past_formula.is_past
    assert mon == Monitor(jaxstl.parse(HOPPER), jaxstl.semantics("sss"))
    assert hash(mon) == hash(Monitor(HOPPER, "sss"))
    state = mon.init((4,))
    leaves = jax.tree_util.tree_leaves(state)
    assert all(isinstance(leaf, jax.Array) for leaf in leaves)
    # a few streams: rings of the last b + 1 samples per window
    assert sorted(node["rings"][0].shape for node in state.nodes) == [(16, 4), (21, 4)]
    # many streams: SSS windows slide over blocks of W = b - a + 1 samples...
    many = mon.init((256,)).nodes
    assert sorted(node["block"].shape for node in many) == [(16, 256), (21, 256)]
    assert sorted(node["block"].shape for node in mon.init(4, sliding=True).nodes) == \
        [(16, 4), (21, 4)]
    # ...but SoftMax's stay rings (its aggregate is not a monoid)
    rings = Monitor(HOPPER, "softmax").init((256,)).nodes
    assert sorted(node["rings"][0].shape for node in rings) == [(16, 256), (21, 256)]


@pytest.mark.parametrize("name", list(jaxstl.SEMANTICS))
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_resets_anywhere_in_the_block_schedule(name, data):
    _resets_anywhere(name, data, sliding=True)


@pytest.mark.parametrize("name", ["classical", "sss"])
@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_resets_anywhere_with_rings(name, data):
    _resets_anywhere(name, data, sliding=False)


def _resets_anywhere(name, data, sliding):
    # Windows slide over blocks of W samples shared by all streams (jaxstl/sliding.py);
    # resets land at arbitrary positions of that schedule, per stream.
    a = data.draw(st.integers(0, 3))
    b = data.draw(st.integers(a, a + 6))
    spec = f"always[{a},{b}](x > 0.2) or eventually[0,{b}](abs(x) < 0.5)"
    n, T = 3, 30
    odd_sixteenths = st.integers(-8, 7).map(lambda k: k / 8 + 1 / 16)  # clear of AGM's 0
    x = np.asarray(data.draw(st.lists(odd_sixteenths, min_size=n * T, max_size=n * T)),
                   np.float32).reshape(n, T)
    done = np.asarray(data.draw(st.lists(st.booleans(), min_size=n * T, max_size=n * T)),
                      bool).reshape(n, T) & (np.random.default_rng(0).random((n, T)) < 0.3)
    mon = Monitor(spec, name)
    step = jax.jit(mon.step)
    state = mon.init((n,), sliding=sliding)
    out = []
    for t in range(T):
        state = mon.reset(state, where=done[:, t])
        state, r = step(state, {"x": x[:, t]})
        out.append(r)
    got = np.stack(out, -1)
    past = to_past(jaxstl.parse(spec))
    for i in range(n):
        starts = [0] + [t for t in range(1, T) if done[i, t]] + [T]
        for s, e in zip(starts[:-1], starts[1:]):
            _close(got[i, s:e], ref_trace(past, {"x": x[i, s:e]}, name), rtol=1e-4, atol=1e-4)


def test_online_gradient_equals_offline_gradient():
    phi = jaxstl.parse("eventually[0,4](v > 0.5) and always[1,6](abs(v) < 1.2)")
    rng = np.random.default_rng(4)
    v = jnp.asarray(rng.normal(size=(2, 20)), jnp.float32)
    for name in ("sss", "lse", "agm", "softmax"):
        mon = Monitor(phi, name)
        g_offline = jax.grad(lambda u: robustness(to_past(phi), {"v": u}, name).sum())(v)
        for sliding in (False, True):
            g_online = jax.grad(lambda u: mon.run({"v": u}, sliding=sliding).sum())(v)
            np.testing.assert_allclose(g_online, g_offline, rtol=1e-4, atol=1e-5)
