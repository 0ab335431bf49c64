"""What a conjunction pays for breaking one part while another is unmet
(benchmarks/conjunction_trade.py): its changes against the mpmath reference's formulas, the
signs each semantics' formula gives by hand, and the ranges where breaking pays."""

from __future__ import annotations

import os
import sys

import pytest

import jaxstl
from tests.reference import ref_conj

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))

from conjunction_trade import GOALS, change, paying_goals, table  # noqa: E402


@pytest.mark.parametrize("name", jaxstl.SEMANTICS + jaxstl.EXTENSIONS)
@pytest.mark.parametrize("goal", GOALS)
def test_each_change_is_the_reference_formulas(name, goal):
    expected = ref_conj(name, [goal, -0.1]) - ref_conj(name, [goal, 0.1])
    assert change(jaxstl.semantics(name), goal) == pytest.approx(expected, abs=1e-9)


def test_the_signs_by_hand_with_the_goal_unmet_by_two():
    """goal -2, safety +0.1 then -0.1: Classical's min is the goal both times (0); AGM's mean
    of the negative parts falls by 0.1 / 2; SoftMax (m = -2, nu = 3) weights the safety entry
    by e^{3 s} with s = (r - m) / m, which grows as r falls towards m faster than its factor
    e^{s} does, so the value rises; SSS's (r1 + r2 - D erf(mu D)) / 2 with D about the spread
    2.1 then 1.9: the sum falls by 0.2, D erf(0.3 D) by 0.215."""
    import math

    sem = {n: jaxstl.semantics(n) for n in jaxstl.SEMANTICS}
    assert change(sem["classical"], -2.0) == 0
    assert change(sem["agm"], -1.0) == pytest.approx(-0.05)        # clipped to [-1, 1]

    def softmax_negative(m, r, nu=3.0):
        s = (r - m) / m
        return m * (1 + math.exp(s) * math.exp(nu * s)) / (1 + math.exp(nu * s))

    by_hand = softmax_negative(-2.0, -0.1) - softmax_negative(-2.0, 0.1)
    assert by_hand > 0
    assert change(sem["softmax"], -2.0) == pytest.approx(by_hand, rel=1e-9)

    def sss_pair(a, b, mu=0.3):        # eta = 300: D is the spread to within 1e-6 here
        d = abs(a - b)
        return (a + b - d * math.erf(mu * d)) / 2

    by_hand = sss_pair(-2.0, -0.1) - sss_pair(-2.0, 0.1)
    assert by_hand > 0
    assert change(sem["sss"], -2.0) == pytest.approx(by_hand, abs=1e-6)
    # SoftMax is not monotone among positive entries either (m = 0.1: the weight e^{-nu s}
    # of the entry at 0.3, s = 2, grows by more as it falls than the entry does)
    assert sem["softmax"].conj_floats([0.1, 0.29]) > sem["softmax"].conj_floats([0.1, 0.3])
    assert ref_conj("softmax", [0.1, 0.29]) > ref_conj("softmax", [0.1, 0.3])
    # with the goal met, every semantics makes breaking cost
    assert all(change(s, 0.3) < -0.1 for s in sem.values())


def test_where_breaking_pays():
    sem = {n: jaxstl.semantics(n) for n in jaxstl.SEMANTICS}
    for name in ("classical", "agm", "lse"):
        assert paying_goals(sem[name]) is None
    # agm-unbounded: with one part negative, the mean of the negative parts, which the
    # broken part's -0.1 lowers by 0.1 / 2 at every goal below 0 (no clip to stop it)
    unbounded = jaxstl.semantics("agm-unbounded")
    assert paying_goals(unbounded) is None
    assert all(change(unbounded, g) == pytest.approx(-0.05) for g in (-0.3, -2.0, -5.0))
    # SoftMax: wherever the goal is the minimum, i.e. below the broken part's -0.1
    assert paying_goals(sem["softmax"]) == pytest.approx((-0.11, -20.0))
    # SSS: from where the derivative of D erf(mu D) in D passes 1, i.e. erf(x) + x erf'(x)
    # = 1 at x = mu D, x about 0.53 (by hand): D about 1.77, and D is -g on average over
    # the move (0.1 - g to -0.1 - g), so g about -1.77; out to where erf saturates and the
    # change is 0 to float64 rounding
    high, low = paying_goals(sem["sss"])
    assert -1.85 < high < -1.7 and -13 < low < -11
    text = table()
    assert "| softmax | -0.2005 | +0.0134 |" in text and "| classical | -0.2000 | 0 |" in text
    assert "| agm-unbounded | " in text
