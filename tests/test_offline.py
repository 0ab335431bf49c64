"""Offline robustness (docs/semantics.md §4) against hand-computed traces and the loop-over-time
mpmath reference, plus jit/vmap/grad, broadcasting and bad input."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import jaxstl
from jaxstl import parse, robustness
from tests.reference import ref_boolean, ref_trace
from tests.strategies import formulas, traces

INF = math.inf


def test_hand_computed_windows():
    x = np.array([1.0, -2.0, 3.0, 0.5, -1.0], np.float32)
    sig = {"x": x}
    np.testing.assert_array_equal(robustness("eventually[0,2] x > 0", sig), [3, 3, 3, 0.5, -1])
    np.testing.assert_array_equal(robustness("always[0,2] x > 0", sig), [-2, -2, -1, -1, -1])
    # windows are cut at the end; an empty window gives the identity
    np.testing.assert_array_equal(robustness("eventually[1,2] x > 0", sig), [3, 3, 0.5, -1, -INF])
    np.testing.assert_array_equal(robustness("always[3,4] x > 0", sig), [-1, -1, INF, INF, INF])
    np.testing.assert_array_equal(robustness("once[0,1] x > 0", sig), [1, 1, 3, 3, 0.5])
    np.testing.assert_array_equal(robustness("historically[1,2] x > 0", sig),
                                  [INF, 1, -2, -2, 0.5])
    np.testing.assert_array_equal(robustness("x < 1", sig), 1 - x)


def test_hand_computed_until_and_since():
    x = np.array([2.0, 1.0, -1.0, 4.0], np.float32)
    y = np.array([-3.0, 0.5, 2.0, -1.0], np.float32)
    sig = {"x": x, "y": y}
    # t=0: t'=0: min(y0, x0) = -3; t'=1: min(y1, x0, x1) = 0.5; t'=2: min(2, 2, 1, -1) = -1
    got = robustness("x > 0 until[0,2] y > 0", sig)
    np.testing.assert_array_equal(got, [0.5, 0.5, -1, -1])
    # t'=t is in the phi window (the paper's definition, not RTAMT's)
    np.testing.assert_array_equal(robustness("x > 0 until[0,0] y > 0", sig), np.minimum(x, y))
    # since at t=3: t'=3: min(y3, x3) = -1; t'=2: min(y2, x2, x3) = -1; t'=1: min(.5, 1, -1, 4)
    got = robustness("x > 0 since[0,2] y > 0", sig)
    np.testing.assert_array_equal(got, [-3, 0.5, -1, -1])
    np.testing.assert_array_equal(robustness("x > 0 since[1,2] y > 0", sig), [-INF, -3, -1, -1])


def test_boolean_constants_and_implies():
    x = np.array([0.5, -0.5], np.float32)
    np.testing.assert_array_equal(robustness("true", {"x": x}), [INF, INF])
    np.testing.assert_array_equal(robustness("false or x > 0", {"x": x}), x)
    np.testing.assert_array_equal(robustness("x > 0 implies false", {"x": x}), -x)
    np.testing.assert_array_equal(robustness("x > 0 implies x > 1", {"x": x}),
                                  np.maximum(-x, x - 1))


@pytest.mark.parametrize("name", list(jaxstl.SEMANTICS))
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(phi=formulas(max_leaves=5, constants=True), data=st.data())
def test_random_formulas_match_the_reference(name, phi, data):
    # AGM is discontinuous where an entry crosses 0 (docs/semantics.md §3), so its traces live on a grid
    # of odd sixteenths: every margin is then exactly 0 or clear of it, in float32 and in
    # the exact reference alike.
    sig = data.draw(grid_traces(7) if name == "agm" else traces(7))
    got = np.asarray(robustness(phi, sig, name), np.float64)
    want = ref_trace(phi, sig, name)
    assert_close_robustness(got, want)


def grid_traces(T):
    odd_sixteenths = st.integers(-8, 7).map(lambda k: k / 8 + 1 / 16)
    return st.fixed_dictionaries({
        n: st.lists(odd_sixteenths, min_size=T, max_size=T).map(lambda v: np.asarray(v, np.float32))
        for n in ("x", "y")})


def assert_close_robustness(got, want, rtol=2e-4, atol=2e-4):
    same_inf = np.isinf(want) & (got == want)
    np.testing.assert_allclose(np.where(same_inf, 0, got), np.where(same_inf, 0, want),
                               rtol=rtol, atol=atol)


@settings(max_examples=25, deadline=None)
@given(phi=formulas(max_leaves=6), sig=traces(8))
def test_classical_sign_is_boolean_satisfaction(phi, sig):
    rho = np.asarray(robustness(phi, sig, "classical"))
    T = 8
    for t in range(T):
        if abs(rho[t]) < 1e-6:
            continue  # the sign of a margin that is exactly 0 is not Boolean-decisive
        assert (rho[t] > 0) == ref_boolean(phi, sig, t, T), (str(phi), t, rho)


def test_jit_vmap_grad_and_broadcasting():
    phi = parse("eventually[0,3](v > 0.5) and always[0,4](abs(a) < 1)")
    key = jax.random.PRNGKey(0)
    v = jax.random.normal(key, (4, 30))
    a = jax.random.normal(jax.random.PRNGKey(1), (30,))    # broadcasts over the batch
    for sem in jaxstl.SEMANTICS:
        batched = robustness(phi, {"v": v, "a": a}, sem)
        assert batched.shape == (4, 30)
        jitted = jax.jit(lambda v_, a_: robustness(phi, {"v": v_, "a": a_}, sem))(v, a)
        np.testing.assert_allclose(jitted, batched, rtol=1e-6)
        mapped = jax.vmap(lambda v_: robustness(phi, {"v": v_, "a": a}, sem))(v)
        np.testing.assert_allclose(mapped, batched, rtol=1e-5, atol=1e-6)
        grad = jax.grad(lambda v_: robustness(phi, {"v": v_, "a": a}, sem).sum())(v)
        assert grad.shape == v.shape and bool(jnp.all(jnp.isfinite(grad)))
    # extra names are ignored; integer inputs are cast
    out = robustness("x > 1", {"x": np.array([0, 1, 3]), "unused": np.zeros(7)})
    assert out.dtype == jnp.float32
    np.testing.assert_array_equal(out, [-1, 0, 2])


def test_gradient_matches_finite_differences():
    phi = parse("always[0,4](x > 0.1) and eventually[0,3](y < 0.5) or x - y > 1")
    rng = np.random.default_rng(3)
    with jax.enable_x64(True):
        sig = {"x": rng.normal(size=12), "y": rng.normal(size=12)}
        f = lambda x: robustness(phi, {"x": x, "y": sig["y"]}, "sss").sum()  # noqa: E731
        grad = np.asarray(jax.grad(f)(sig["x"]))
        eps = 1e-6
        for i in (0, 5, 11):
            e = np.zeros(12)
            e[i] = eps
            fd = (float(f(sig["x"] + e)) - float(f(sig["x"] - e))) / (2 * eps)
            assert grad[i] == pytest.approx(fd, rel=1e-4, abs=1e-6)


def test_nan_signal_gives_nan_where_it_is_read():
    x = np.array([0.1, np.nan, 0.3, 0.4, 0.5, 0.6], np.float32)
    out = np.asarray(robustness("eventually[0,1] x > 0", {"x": x}, "sss"))
    assert np.isnan(out[0]) and np.isnan(out[1])
    assert np.all(np.isfinite(out[2:]))


def test_bad_input():
    with pytest.raises(KeyError, match="'y'.*given: x"):
        robustness("x > 0 and y > 0", {"x": np.zeros(3)})
    with pytest.raises(ValueError, match="unknown semantics 'bogus'"):
        robustness("x > 0", {"x": np.zeros(3)}, "bogus")
    with pytest.raises(jaxstl.ParseError):
        robustness("x >", {"x": np.zeros(3)})
    with pytest.raises(ValueError, match="time axis"):
        robustness("x > 0", {"x": 1.0})
    with pytest.raises(ValueError, match="do not broadcast"):
        robustness("x > y", {"x": np.zeros(3), "y": np.zeros(4)})
    with pytest.raises(TypeError, match="mapping"):
        robustness("x > 0", [np.zeros(3)])
    with pytest.raises(ValueError, match="empty"):
        robustness("x > 0", {"x": np.zeros(0)})
