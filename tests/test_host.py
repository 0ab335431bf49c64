"""jaxstl.HostMonitor (one stream, Python floats) against jaxstl.Monitor (JAX).

The host monitor is a second implementation of the online semantics, so it is checked
against the JAX monitor computed in float64: on random formulas with every operator
(future ones read as their past twins, windows with a > 0, true/false leaves), every
semantics, random resets, and infinities; and the aggregations one by one, NaN included.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxstl
from jaxstl import syntax as S
from tests.strategies import formulas, traces

T = 12


def _jax_online_float64(phi, sem, trace: dict, resets: np.ndarray) -> np.ndarray:
    """The JAX monitor's online values, step by step with the given resets, in float64."""
    with jax.enable_x64(True):
        mon = jaxstl.Monitor(phi, sem)
        state, out = mon.init(), []
        step = jax.jit(mon.step)
        for t in range(len(resets)):
            if resets[t]:
                state = mon.reset(state)
            state, value = step(state, {k: jnp.float64(v[t]) for k, v in trace.items()})
            out.append(float(value))
    return np.array(out)


def _host_online(phi, sem, trace: dict, resets: np.ndarray) -> np.ndarray:
    mon = jaxstl.HostMonitor(phi, sem)
    out = []
    for t in range(len(resets)):
        if resets[t]:
            mon.reset()
        out.append(mon.step({k: float(v[t]) for k, v in trace.items()}))
    return np.array(out)


def _assert_same(host, ref):
    same_inf = np.isinf(ref)
    assert np.array_equal(np.isnan(host), np.isnan(ref)), (host, ref)
    np.testing.assert_array_equal(host[same_inf], ref[same_inf])
    finite = np.isfinite(ref)
    np.testing.assert_allclose(host[finite], ref[finite], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("sem", jaxstl.SEMANTICS)
@settings(max_examples=30, deadline=None)
@given(phi=formulas(max_leaves=5, max_b=3, constants=True), sig=traces(T),
       resets=st.lists(st.booleans(), min_size=T, max_size=T))
def test_host_monitor_equals_the_jax_monitor_on_random_formulas(sem, phi, sig, resets):
    resets = np.array(resets)
    resets[0] = False  # a fresh monitor is already reset
    ref = _jax_online_float64(phi, sem, sig, resets)
    _assert_same(_host_online(phi, sem, sig, resets), ref)


@pytest.mark.parametrize("sem", jaxstl.SEMANTICS)
def test_host_monitor_on_the_hopper_spec_over_a_long_trace(sem):
    # windows of 16 and 21 samples, several episodes, values that cross the thresholds
    rng = np.random.default_rng(7)
    n = 150
    trace = {"v": rng.normal(0.5, 0.4, n), "z": rng.normal(0.9, 0.3, n),
             "a": rng.normal(0.0, 0.8, n)}
    resets = np.zeros(n, bool)
    resets[[40, 41, 97]] = True
    phi = "eventually[0,15](v > 0.5) and always[0,20]((z > 0.7) and (abs(a) < 1))"
    _assert_same(_host_online(phi, sem, trace, resets),
                 _jax_online_float64(phi, sem, trace, resets))


@pytest.mark.parametrize("sem", jaxstl.SEMANTICS)
@settings(max_examples=60, deadline=None)
@given(values=st.lists(st.one_of(st.floats(-3, 3, allow_subnormal=False),st.sampled_from([math.inf, -math.inf])),
                       min_size=1, max_size=9))
def test_float_aggregations_equal_the_array_ones(sem, values):
    # (no subnormals: XLA on a CPU flushes them to 0, and AGM jumps at 0)
    semantics = jaxstl.semantics(sem)
    with jax.enable_x64(True):
        x = jnp.asarray(values, jnp.float64)
        for host, ref in ((semantics.conj_floats(values), semantics.conj(x)),
                          (semantics.disj_floats(values), semantics.disj(x))):
            _assert_same(np.array([host]), np.array([float(ref)]))


@pytest.mark.parametrize("sem", jaxstl.SEMANTICS)
def test_nan_propagates_and_the_empty_window_is_the_identity(sem):
    semantics = jaxstl.semantics(sem)
    assert math.isnan(semantics.conj_floats([1.0, math.nan, -math.inf]))
    assert semantics.conj_floats([math.inf, math.inf]) == math.inf
    assert semantics.disj_floats([-math.inf]) == -math.inf
    mon = jaxstl.HostMonitor("once[2,4](x > 0)", sem)
    assert mon.step({"x": 1.0}) == -math.inf          # ages 2..4 are empty after a reset
    assert not mon.finite_from_start
    assert math.isnan(jaxstl.HostMonitor("x > 0", sem).step({"x": math.nan}))


def test_division_by_zero_follows_ieee_as_the_jax_monitor_does():
    phi = "(x / y) > 0"
    trace = {"x": np.array([1.0, -1.0, 0.0]), "y": np.zeros(3)}
    resets = np.zeros(3, bool)
    _assert_same(_host_online(phi, "classical", trace, resets),
                 _jax_online_float64(phi, "classical", trace, resets))


def test_bad_input_names_the_culprit():
    mon = jaxstl.HostMonitor("always[0,3](x < 1) and (y > 0)", "sss")
    assert mon.signals == ("x", "y") and mon.horizon == 3
    with pytest.raises(KeyError, match="'y' is read by the formula.*given: x"):
        mon.step({"x": 0.0})
    with pytest.raises(ValueError, match="unknown semantics"):
        jaxstl.HostMonitor("x > 0", "fuzzy")
    with pytest.raises(jaxstl.ParseError):
        jaxstl.HostMonitor("x >", "sss")
    assert isinstance(jaxstl.HostMonitor(S.Var("x") > 0).formula, S.Predicate)
