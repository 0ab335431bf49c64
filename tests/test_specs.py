"""The spec forms: the formula as written (our grammar's top-level conjunction) and the form
the paper's code trained on (RTAMT's reading, docs/paper.md), without building any env."""

import jax.numpy as jnp
import numpy as np
import pytest

import envs
import jaxstl
from envs import ENV_SPECS


def test_as_coded_hopper_is_rtamts_reading():
    want = jaxstl.parse("eventually[0,15]((v > 0.5) and always[0,20]((z > 0.7) and "
                        "(abs(a) < 1)))")
    assert envs.default_formula("hopper", "sss", "as-coded") == want
    assert envs.default_formula("hopper", "sss") == jaxstl.parse(ENV_SPECS["hopper"].spec)


@pytest.mark.parametrize("name", sorted(ENV_SPECS))
def test_as_coded_forms(name):
    bench = ENV_SPECS[name]
    coded = bench.formula_as("as-coded")
    if bench.safety is None:           # HalfCheetah: one part, one form
        assert coded == bench.formula
        return
    live = jaxstl.parse(bench.liveness)
    assert isinstance(coded, jaxstl.syntax.Eventually) and (coded.a, coded.b) == (live.a, live.b)
    assert jaxstl.Monitor(coded, "sss").finite_from_start
    # AGM trains on the normalised as-coded form: same signs, scaled margins
    agm = envs.default_formula(name, "agm", "as-coded")
    assert agm != coded and agm.signals == coded.signals


def test_the_forms_differ_on_a_trace():
    """Speeding up only after falling: as written the safety part (always over the next
    20 steps) fails at t = 0; as coded, some t' in [0, 15] where v > 0.5 and safety holds
    from t' on suffices."""
    T = 60
    z = np.where(np.arange(T) < 3, 0.5, 1.2)       # fallen for 3 steps, then upright
    sig = {"v": jnp.asarray(np.where(np.arange(T) >= 5, 1.0, 0.0)), "z": jnp.asarray(z),
           "a": jnp.zeros(T)}
    written = jaxstl.robustness(envs.default_formula("hopper", "classical"), sig, "classical")
    coded = jaxstl.robustness(envs.default_formula("hopper", "classical", "as-coded"), sig,
                              "classical")
    assert float(written[0]) < 0 < float(coded[0])


def test_unknown_form_names_it():
    with pytest.raises(ValueError, match="'rtamt'"):
        ENV_SPECS["hopper"].formula_as("rtamt")
    with pytest.raises(ValueError, match="'rtamt'"):
        envs.make("hopper", spec_form="rtamt")


# ---- gym's health check against the safety part ---------------------------------------------
def _brax_healthy(env, z: float, angle: float) -> bool:
    low, high = env._healthy_z_range
    healthy = low < z < high
    if hasattr(env, "_healthy_angle_range"):
        a_low, a_high = env._healthy_angle_range
        healthy = healthy and a_low < angle < a_high
    return healthy


@pytest.mark.parametrize("name", ["hopper", "walker2d", "ant", "humanoid"])
def test_health_is_safety_as_declared(name):
    """``EnvSpec.health_is_safety`` (the crossq preset terminates on it) against Brax's own
    healthy ranges: on a grid of torso heights and angles the safety part's state formula
    is positive exactly where Brax calls the state healthy, and for Hopper (declared
    False) somewhere it is not. Nothing is compiled: the ranges are the env's attributes."""
    import brax.envs

    spec = ENV_SPECS[name]
    env = brax.envs.get_environment(spec.brax_name, backend="mjx")
    state_formula = jaxstl.parse(spec.safety).child   # always[0,b](state formula)
    monitor = jaxstl.HostMonitor(state_formula, "classical")
    agree = []
    for z in np.linspace(-0.45, 2.55, 61):
        for angle in np.linspace(-1.55, 1.55, 63):
            monitor.reset()
            values = {s: 0.0 for s in state_formula.signals}
            values.update({k: v for k, v in (("z", z), ("a", angle)) if k in values})
            agree.append((monitor.step(values) > 0) == _brax_healthy(env, z, angle))
    assert all(agree) == spec.health_is_safety
    assert sum(agree) > len(agree) // 2      # the grid covers healthy states too


def test_action_sizes_are_gymnasiums():
    import gymnasium

    from envs.specs import ENV_SPECS

    for spec in ENV_SPECS.values():
        env = gymnasium.make(spec.gym_id)
        try:
            assert env.action_space.shape == (spec.action_size,), spec.name
        finally:
            env.close()
