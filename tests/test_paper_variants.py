"""The paper's code's own AGM and SoftMax (jaxstl.semantics.PaperAGM, PaperSoftMax; the bugs
docs/paper.md describes): hand-computed values, agreement with the published semantics
wherever the bug does not act, float64 host path against the jitted one, no NaN for finite
input, the online monitor's rings against offline robustness, and their use in envs and
configs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

import jaxstl
from jaxstl import Monitor, robustness, semantics, to_past

PAPER_AGM, PAPER_SOFTMAX = semantics("paper-agm"), semantics("paper-softmax")
AGM, SOFTMAX = semantics("agm"), semantics("softmax")


def test_paper_agm_eventually_over_an_all_negative_window_by_hand():
    # G = ((1 + 0.5) (1 + 0.2))^(1/2); AGM gives 1 - G, the paper's code -(G + 1)
    g = math.sqrt(1.5 * 1.2)
    window = np.array([-0.5, -0.2], np.float32)
    assert float(AGM.disj(window)) == pytest.approx(1 - g, abs=1e-6)
    assert float(PAPER_AGM.disj(window)) == pytest.approx(-(g + 1), abs=1e-6)
    assert PAPER_AGM.disj_floats([-0.5, -0.2]) == pytest.approx(-(g + 1), abs=1e-12)
    # one negative sample: G = 1 - r, so -(G + 1) = r - 2
    assert float(PAPER_AGM.disj(np.array([-0.3]))) == pytest.approx(-2.3, abs=1e-6)
    # a window with a non-negative entry, and every conjunction, are AGM's
    mixed = np.array([-0.5, 0.4], np.float32)
    assert float(PAPER_AGM.disj(mixed)) == pytest.approx(float(AGM.disj(mixed)))
    assert float(PAPER_AGM.conj(window)) == pytest.approx(float(AGM.conj(window)))
    # an empty window stays -inf
    assert float(PAPER_AGM.disj(window, where=np.array([False, False]))) == -math.inf


def test_paper_softmax_always_over_a_positive_window_by_hand():
    # low = 1, s = (r - 1) / 1 = (0, 1): weights e^0, e^1 instead of e^0, e^-nu
    e, nu = math.e, SOFTMAX.nu
    window = np.array([1.0, 2.0], np.float32)
    assert float(PAPER_SOFTMAX.conj(window)) == pytest.approx((1 + 2 * e) / (1 + e), abs=1e-6)
    assert float(SOFTMAX.conj(window)) == pytest.approx(
        (1 + 2 * math.exp(-nu)) / (1 + math.exp(-nu)), abs=1e-6)
    assert PAPER_SOFTMAX.conj_floats([1.0, 2.0]) == pytest.approx((1 + 2 * e) / (1 + e))
    # it is a soft max: above the mean, below the max
    assert 1.5 < float(PAPER_SOFTMAX.conj(window)) < 2.0
    # a window with an entry <= 0 is SoftMax's
    for mixed in ([-1.0, 2.0], [0.0, 3.0], [-2.0, -1.0]):
        x = np.array(mixed, np.float32)
        assert float(PAPER_SOFTMAX.conj(x)) == pytest.approx(float(SOFTMAX.conj(x)))


# float32 values (XLA on the CPU flushes subnormals to zero, float64 on the host does not:
# a disagreement of the published AGM's own, left out here)
finite = st.floats(-1e30, 1e30, allow_nan=False).map(lambda v: float(np.float32(v))).filter(
    lambda v: v == 0 or abs(v) > 1e-30)


@settings(max_examples=60, deadline=None)
@given(st.lists(finite, min_size=1, max_size=8))
@example([1.0, 6.056670507640056e-29])   # a positive window below float32's sqrt(tiny)
def test_finite_for_finite_input_and_the_host_path_agrees(values):
    x = np.array(values, np.float32)
    for sem in (PAPER_AGM, PAPER_SOFTMAX):
        for got, host in ((sem.conj(x), sem.conj_floats([float(v) for v in x])),
                          (sem.disj(x), sem.disj_floats([float(v) for v in x]))):
            assert np.isfinite(float(got)), (sem, values)
            assert float(got) == pytest.approx(host, rel=1e-4, abs=1e-4 * max(1.0, abs(host)))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-3, 3, allow_nan=False, width=32, allow_subnormal=False),
                min_size=1, max_size=8))
def test_the_published_semantics_wherever_the_bug_does_not_act(values):
    x = np.array(values, np.float32)
    assert float(PAPER_AGM.conj(x)) == float(AGM.conj(x))
    if x.max() >= 0:
        assert float(PAPER_AGM.disj(x)) == float(AGM.disj(x))
    else:
        assert float(PAPER_AGM.disj(x)) == pytest.approx(float(AGM.disj(x)) - 2.0, abs=1e-6)
    if x.min() <= 0:
        assert float(PAPER_SOFTMAX.conj(x)) == pytest.approx(float(SOFTMAX.conj(x)),
                                                             rel=1e-6, abs=1e-7)


@pytest.mark.parametrize("name", jaxstl.VARIANTS)
@pytest.mark.parametrize("sliding", [False, True], ids=["rings", "sliding"])
def test_the_online_monitor_applies_the_variant_as_offline_robustness_does(name, sliding):
    """No sliding-window statistics of the published semantics leak in: the variants'
    windows go through their own conj/disj (sliding=True falls back to rings)."""
    rng = np.random.default_rng(1)
    sig = {"v": rng.uniform(-1.5, 0.2, 30).astype(np.float32),
           "z": rng.uniform(0.3, 1.5, 30).astype(np.float32)}
    spec = "eventually[0,4](v > 0.5) and always[0,6](z > 0.2)"
    online = Monitor(spec, name).run(sig, sliding=sliding)
    offline = robustness(to_past(jaxstl.parse(spec)), sig, name)
    np.testing.assert_allclose(np.asarray(online), np.asarray(offline), rtol=1e-5, atol=1e-5)
    published = Monitor(spec, name.removeprefix("paper-")).run(sig, sliding=sliding)
    assert not np.allclose(np.asarray(online), np.asarray(published))   # the bug shows


def test_named_by_configs_and_envs_but_not_among_the_five():
    from agents.config import ConfigError, config_from

    assert set(jaxstl.VARIANTS) == {"paper-agm", "paper-softmax"}
    assert not set(jaxstl.VARIANTS) & set(jaxstl.SEMANTICS)
    config = config_from("crossq", "hopper", semantics=("sss", "paper-agm", "paper-softmax"))
    assert config.semantics == ("sss", "paper-agm", "paper-softmax")
    with pytest.raises(ConfigError, match="paper-agm, paper-softmax"):
        config_from("crossq", "hopper", semantics=("paper-lse",))
    with pytest.raises(ValueError, match="paper-softmax"):
        semantics("paper-sss")
    # the paper's code's AGM reads the benchmark's spec normalised as AGM does
    from envs.specs import ENV_SPECS, resolve_spec

    agm = resolve_spec("hopper", "agm", bench=ENV_SPECS["hopper"])
    paper = resolve_spec("hopper", "paper-agm", bench=ENV_SPECS["hopper"])
    assert str(paper.formula) == str(agm.formula)
