"""The five semantics against hand-computed values, the exact mpmath reference, and the
properties docs/semantics.md §3 states (and the ones it says do not hold)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import jaxstl
from jaxstl.semantics import EXTENSIONS, SEMANTICS, semantics
from tests.reference import ref_conj, ref_disj

ALL = list(SEMANTICS + EXTENSIONS)


# ---------------------------------------------------------------------------- hand values
def test_hand_computed_values():
    r = jnp.array([0.3, -0.2, 0.5])
    cl, lse, sm, agm, sss = (semantics(n) for n in ("classical", "lse", "softmax", "agm", "sss"))
    assert float(cl.conj(r)) == pytest.approx(-0.2)
    assert float(cl.disj(r)) == pytest.approx(0.5)
    # LSE: -log(e^-0.3 + e^0.2 + e^-0.5)
    assert float(lse.conj(r)) == pytest.approx(-math.log(math.exp(-0.3) + math.exp(0.2)
                                                         + math.exp(-0.5)), rel=1e-6)
    # AGM with a non-positive entry: mean of the negative parts = -0.2 / 3.
    assert float(agm.conj(r)) == pytest.approx(-0.2 / 3, rel=1e-6)
    # AGM all positive: geometric mean of 1 + r, minus 1.
    assert float(agm.conj(jnp.array([0.3, 0.5]))) == pytest.approx(math.sqrt(1.3 * 1.5) - 1,
                                                                   rel=1e-6)
    # SoftMax, m = 0.3 > 0: s = (0, 2/3); weights (1, e^-2).
    w = math.exp(-3 * (0.5 - 0.3) / 0.3)
    assert float(sm.conj(jnp.array([0.3, 0.5]))) == pytest.approx((0.3 + 0.5 * w) / (1 + w),
                                                                  rel=1e-6)
    # SoftMax, m = -0.2 < 0: s_i = (r_i - m) / m.
    s = [(x + 0.2) / -0.2 for x in (0.3, -0.2, 0.5)]
    num = sum(-0.2 * math.exp(si) * math.exp(3 * si) for si in s)
    den = sum(math.exp(3 * si) for si in s)
    assert float(sm.conj(r)) == pytest.approx(num / den, rel=1e-6)
    # SSS: D = (lse(300 r) + lse(-300 r)) / 300 ~ 0.7 + tiny; (sum - D erf(0.3 D)) / 3.
    d = (math.log(sum(math.exp(300 * (x - 0.5)) for x in (0.3, -0.2, 0.5)))
         + math.log(sum(math.exp(-300 * (x + 0.2)) for x in (0.3, -0.2, 0.5)))) / 300 + 0.7
    assert float(sss.conj(r)) == pytest.approx((0.6 - d * math.erf(0.3 * d)) / 3, rel=1e-6)


def test_sss_idempotence_slack_at_defaults():
    # docs/semantics.md §3: conj(x, x) = x - 3.6e-6 at the defaults.
    out = float(semantics("sss").conj(jnp.array([0.25, 0.25])))
    assert out == pytest.approx(0.25 - 3.6e-6, abs=2e-7)


def test_lse_offset_over_a_window():
    # Unnormalised LSE sits log(n)/beta below the min over n equal values.
    out = float(semantics("lse").conj(jnp.zeros(21)))
    assert out == pytest.approx(-math.log(21), rel=1e-6)


# ------------------------------------------------------------------ against the reference
values = st.floats(-50, 50, allow_nan=False, width=32)


@pytest.mark.parametrize("name", ALL)
@settings(max_examples=60, deadline=None)
@given(r=st.lists(values, min_size=1, max_size=7))
def test_conj_and_disj_match_exact_reference(name, r):
    if name.startswith("agm"):  # discontinuous at 0: compare away from it (docs/semantics.md §3)
        r = [x if abs(x) > 1e-3 else 0.5 for x in r]
    sem = semantics(name)
    x = jnp.asarray(r, jnp.float32)
    scale = max(1.0, max(abs(v) for v in r))
    tol = dict(rel=2e-5, abs=5e-6 * scale)
    assert float(sem.conj(x)) == pytest.approx(ref_conj(name, r), **tol)
    assert float(sem.disj(x)) == pytest.approx(ref_disj(name, r), **tol)


@pytest.mark.parametrize("name", ALL)
def test_infinities_are_boolean_constants(name):
    sem = semantics(name)
    inf = jnp.inf
    alone = float(sem.conj(jnp.array([0.3])))
    assert float(sem.conj(jnp.array([inf, 0.3]))) == pytest.approx(alone)
    assert float(sem.conj(jnp.array([-inf, 0.3, 5.0]))) == -inf
    assert float(sem.conj(jnp.array([inf, inf]))) == inf
    alone = float(sem.disj(jnp.array([0.3])))
    assert float(sem.disj(jnp.array([-inf, 0.3]))) == pytest.approx(alone)
    assert float(sem.disj(jnp.array([inf, -2.0]))) == inf
    # the empty set is the identity
    assert float(sem.conj(jnp.zeros((0,)))) == inf
    assert float(sem.disj(jnp.zeros((0,)))) == -inf
    assert float(sem.conj(jnp.array([1.0, 2.0]), where=jnp.array([False, False]))) == inf
    # one finite entry gives itself (AGM: clipped)
    expected = 1.0 if name == "agm" else 7.5  # agm-unbounded: itself
    assert float(sem.conj(jnp.array([7.5]))) == pytest.approx(expected)


@pytest.mark.parametrize("name", ALL)
def test_where_masks_entries_and_axis(name):
    sem = semantics(name)
    x = jnp.array([[0.4, 0.9, -0.3], [0.2, jnp.nan, 0.6]])
    mask = jnp.array([[True, True, False], [True, False, True]])
    out = sem.conj(x, where=mask)
    assert out[0] == pytest.approx(ref_conj(name, [0.4, 0.9]), rel=1e-5, abs=1e-6)
    assert out[1] == pytest.approx(ref_conj(name, [0.2, 0.6]), rel=1e-5, abs=1e-6)
    # axis=0 is the same as transposing
    y = jnp.array([[0.4, 0.2], [0.9, 0.7]])
    np.testing.assert_allclose(sem.conj(y, axis=0), sem.conj(y.T), rtol=1e-6)
    # `where` broadcasts against x
    np.testing.assert_allclose(sem.disj(y, where=jnp.array([True, False])), y[:, 0], rtol=1e-6)


@pytest.mark.parametrize("name", ALL)
def test_nan_propagates_but_masked_nan_does_not(name):
    sem = semantics(name)
    assert math.isnan(float(sem.conj(jnp.array([0.3, jnp.nan]))))
    assert math.isnan(float(sem.disj(jnp.array([jnp.nan, -jnp.inf]))))
    assert not math.isnan(float(sem.conj(jnp.array([0.3, jnp.nan]),
                                         where=jnp.array([True, False]))))


# ----------------------------------------------------------------------------- properties
wide = st.floats(-1e3, 1e3, allow_nan=False, width=32)
entries = st.one_of(wide, wide, wide, st.sampled_from([math.inf, -math.inf]))


@pytest.mark.parametrize("name", ALL)
@settings(max_examples=40, deadline=None)
@given(r=st.lists(entries, min_size=1, max_size=8), data=st.data())
def test_never_nan_and_gradients_finite(name, r, data):
    sem = semantics(name)
    mask = jnp.asarray(data.draw(st.lists(st.booleans(), min_size=len(r), max_size=len(r))))
    x = jnp.asarray(r, jnp.float32)
    for fn in (sem.conj, sem.disj):
        value = fn(x, where=mask)
        assert not jnp.isnan(value)
        grad = jax.grad(lambda v: fn(v, where=mask))(x)
        assert bool(jnp.all(jnp.isfinite(grad))), (r, grad)
        if jnp.isfinite(value):
            # entries masked out or infinite get no gradient
            assert bool(jnp.all(jnp.where(mask & jnp.isfinite(x), True, grad == 0)))


@pytest.mark.parametrize("name", ALL)
@settings(max_examples=40, deadline=None)
@given(r=st.lists(values, min_size=1, max_size=8))
def test_duality(name, r):
    sem = semantics(name)
    x = jnp.asarray(r, jnp.float32)
    assert float(sem.disj(x)) == pytest.approx(-float(sem.conj(-x)), rel=1e-6, abs=1e-7)


@settings(max_examples=80, deadline=None)
@given(r=st.lists(wide, min_size=1, max_size=30))
def test_sss_min_max_bounded_up_to_its_slack(r):
    sem = semantics("sss")
    n = len(r)
    slack = 2 * math.log(n) / (n * sem.eta)
    out = float(sem.conj(jnp.asarray(r, jnp.float32)))
    tol = 1e-6 * max(1.0, max(abs(v) for v in r)) * n  # float32 summation
    assert min(r) - slack - tol <= out <= max(r) + tol


def test_sss_large_values_in_float32_do_not_overflow():
    r = [1000.0, -1000.0, 999.0, -999.5, 0.0]
    out = float(semantics("sss").conj(jnp.asarray(r, jnp.float32)))
    assert math.isfinite(out)
    assert out == pytest.approx(ref_conj("sss", r), rel=1e-5)


@pytest.mark.parametrize("n", [2, 3, 7, 21])
@pytest.mark.parametrize("value", [-2.0, 0.0, 0.3, 50.0])
def test_sss_shadow_lifting_gradient_is_one_over_n(n, value):
    grad = jax.grad(semantics("sss").conj)(jnp.full(n, value, jnp.float32))
    np.testing.assert_allclose(grad, 1.0 / n, rtol=1e-5)
    gdisj = jax.grad(semantics("sss").disj)(jnp.full(n, value, jnp.float32))
    np.testing.assert_allclose(gdisj, 1.0 / n, rtol=1e-5)


def test_sss_lifts_the_shadowed_entries_classical_does_not():
    x = jnp.array([0.1, 0.5, 0.9])
    g_classical = jax.grad(semantics("classical").conj)(x)
    g_sss = jax.grad(semantics("sss").conj)(x)
    assert g_classical[1] == 0 and g_classical[2] == 0
    assert g_sss[1] > 0.3  # the middle entry moves the result: no shadowing


@settings(max_examples=60, deadline=None)
@given(r=st.lists(st.floats(-10, 10, allow_nan=False, width=32).filter(lambda v: abs(v) > 1e-6),
                  min_size=1, max_size=8))
def test_classical_soundness(r):
    sem = semantics("classical")
    x = jnp.asarray(r, jnp.float32)
    assert (float(sem.conj(x)) > 0) == all(v > 0 for v in r)
    assert (float(sem.disj(x)) > 0) == any(v > 0 for v in r)


def test_sss_is_not_sound():
    # docs/semantics.md §3: SSS is not sound. One violated entry among satisfied ones can still give > 0.
    out = float(semantics("sss").conj(jnp.array([1.0, 1.0, -0.1])))
    assert out > 0


@settings(max_examples=30, deadline=None)
@given(r=st.lists(st.floats(0.125, 0.875, width=32), min_size=1, max_size=6))
def test_agm_and_softmax_are_sound_on_positive_inputs(r):
    for name in ("agm", "softmax", "agm-unbounded"):
        x = jnp.asarray(r, jnp.float32)
        assert float(semantics(name).conj(x)) > 0
        assert float(semantics(name).conj(-x)) < 0


def test_agm_unbounded_hand_values_and_what_the_clip_hides():
    agm, unbounded = semantics("agm"), semantics("agm-unbounded")
    # A reach goal 2 m away (x - 2 = -2) beside a met safety part (0.4): AGM clips the goal
    # to -1, so the reward cannot tell x = 0 from x = 1; unbounded it can.
    assert float(agm.conj(jnp.array([-2.0, 0.4]))) == pytest.approx(-0.5)
    assert float(agm.conj(jnp.array([-1.5, 0.4]))) == pytest.approx(-0.5)
    assert float(unbounded.conj(jnp.array([-2.0, 0.4]))) == pytest.approx(-1.0)
    assert float(unbounded.conj(jnp.array([-1.5, 0.4]))) == pytest.approx(-0.75)
    # all positive: the geometric mean of 1 + r, minus 1, on unclipped entries
    assert float(unbounded.conj(jnp.array([3.0, 0.44]))) == pytest.approx(
        math.sqrt(4.0 * 1.44) - 1, rel=1e-6)
    assert float(agm.conj(jnp.array([3.0, 0.44]))) == pytest.approx(
        math.sqrt(2.0 * 1.44) - 1, rel=1e-6)
    # an eventually over a window 2-3 m short: -(geometric mean of 1 - r) + 1
    assert float(unbounded.disj(jnp.array([-2.0, -3.0]))) == pytest.approx(
        1 - math.sqrt(3.0 * 4.0), rel=1e-6)
    assert float(agm.disj(jnp.array([-2.0, -3.0]))) == pytest.approx(-1.0)
    assert str(unbounded) == "agm-unbounded" and str(agm) == "agm"
    # the online monitor's sliding windows use AGM's statistics without the clip
    from jaxstl.sliding import window_monoid
    assert window_monoid(unbounded).bound == math.inf and window_monoid(agm).bound == 1.0
    assert unbounded != agm and semantics("agm-unbounded") == unbounded


@settings(max_examples=60, deadline=None)
@given(r=st.lists(st.floats(-1e3, 1e3, width=32).filter(lambda v: abs(v) > 1e-3),
                  min_size=1, max_size=8), i=st.integers(0, 7), step=st.floats(1e-3, 10))
def test_agm_unbounded_is_sound_and_monotone(r, i, step):
    sem = semantics("agm-unbounded")
    x = jnp.asarray(r, jnp.float32)
    assert (float(sem.conj(x)) > 0) == all(v > 0 for v in r)
    assert (float(sem.disj(x)) > 0) == any(v > 0 for v in r)
    # raising one entry never lowers the conjunction (float32 rounding aside)
    higher = x.at[i % len(r)].add(step)
    tol = 1e-5 * max(1.0, max(abs(v) for v in r))
    assert float(sem.conj(higher)) >= float(sem.conj(x)) - tol


def test_agm_unbounded_is_named_by_configs_and_envs():
    from agents.config import ConfigError, config_from
    from envs.specs import ENV_SPECS, resolve_spec

    assert jaxstl.EXTENSIONS == ("agm-unbounded",)
    assert not set(jaxstl.EXTENSIONS) & set(jaxstl.SEMANTICS + jaxstl.VARIANTS)
    # one list of every name semantics() takes, the one configs check against
    assert jaxstl.ALL_SEMANTICS == jaxstl.SEMANTICS + jaxstl.VARIANTS + jaxstl.EXTENSIONS
    for name in jaxstl.ALL_SEMANTICS:
        assert jaxstl.semantics(name).name == name
        assert config_from("crossq", "hopper", semantics=(name,)).semantics == (name,)
    config = config_from("crossq", "ant", semantics=("agm-unbounded", "sss"))
    assert config.semantics == ("agm-unbounded", "sss")
    with pytest.raises(ConfigError, match="agm-unbounded"):
        config_from("crossq", "ant", semantics=("agm-unclipped",))
    # a user's spec is read as written; the benchmark's own spec normalised as under agm
    user = resolve_spec("ant", "agm-unbounded", spec="eventually[0,50](x > 2)")
    assert str(user.formula) == str(resolve_spec("ant", "agm", spec="eventually[0,50](x > 2)")
                                    .formula)
    bench = resolve_spec("ant", "agm-unbounded", bench=ENV_SPECS["ant"])
    assert str(bench.formula) == str(resolve_spec("ant", "agm", bench=ENV_SPECS["ant"]).formula)


# --------------------------------------------------------------------------- the objects
def test_semantics_objects_are_hashable_and_compare_by_parameters():
    assert semantics("sss") == semantics("sss", mu=0.3, eta=300.0)
    assert semantics("sss", eta=300) == semantics("sss")  # ints become floats
    assert semantics("sss") != semantics("sss", eta=10.0)
    assert len({semantics("lse"), semantics("lse", beta=1.0), semantics("classical")}) == 2
    sem = semantics("softmax", nu=2.0)
    assert semantics(sem) is sem
    f = jax.jit(lambda x, s: s.conj(x), static_argnums=1)
    assert float(f(jnp.array([1.0, 2.0]), semantics("classical"))) == 1.0
    with pytest.raises(dataclass_frozen_error()):
        sem.nu = 3.0


def dataclass_frozen_error():
    import dataclasses

    return dataclasses.FrozenInstanceError


@pytest.mark.parametrize("bad, match", [
    (("nope",), "classical, agm, lse, softmax, sss"),
    (("sss",), None),
])
def test_unknown_names_and_bad_parameters(bad, match):
    if match:
        with pytest.raises(ValueError, match=match):
            semantics(*bad)
    for params in ({"eta": 0.0}, {"eta": -1.0}, {"mu": float("nan")}, {"mu": float("inf")}):
        with pytest.raises(ValueError, match="positive"):
            semantics("sss", **params)
    with pytest.raises(ValueError, match="its parameters are: mu, eta"):
        semantics("sss", beta=1.0)
    with pytest.raises(ValueError, match="none"):
        semantics("classical", beta=1.0)
    with pytest.raises(ValueError, match="must be a number"):
        semantics("lse", beta="1")


def test_float64_when_x64_is_enabled():
    with jax.enable_x64(True):
        out = semantics("sss").conj(np.array([0.1, 0.2], np.float64))
        assert out.dtype == jnp.float64
        assert float(out) == pytest.approx(ref_conj("sss", [0.1, 0.2]), rel=1e-12)
    out = jaxstl.semantics("lse").conj(np.array([0.1, 0.2], np.float64))
    assert out.dtype == jnp.float32
