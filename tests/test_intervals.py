"""benchmarks/intervals.py against references computed another way: the two-stage
bootstrap's exact distribution, enumerated resample by resample, for a grid small enough to
list; hand-computed probabilities of improvement; and its refusals."""

from __future__ import annotations

import itertools
from fractions import Fraction

import numpy as np
import pytest

from benchmarks.intervals import (bootstrap_interval, improvement_interval,
                                  probability_of_improvement, resampled_seed_means,
                                  seed_means, separated)

# two seeds: one with 2 episodes, one with 3 (different episode counts on purpose)
PER_SEED = [np.array([0.0, 1.0]), np.array([2.0, 2.0, 5.0])]


def _exact_distribution(per_seed) -> dict:
    """{statistic: probability} of the two-stage bootstrap, every resample enumerated:
    the seeds drawn with replacement, then each drawn seed's episodes with replacement."""
    n = len(per_seed)
    per_seed_means = []            # for each seed: {mean of a resample: probability}
    for values in per_seed:
        m = len(values)
        dist: dict = {}
        for draw in itertools.product(range(m), repeat=m):
            mean = Fraction(sum(Fraction(values[i]) for i in draw), m)
            dist[mean] = dist.get(mean, 0) + Fraction(1, m ** m)
        per_seed_means.append(dist)
    out: dict = {}
    for seeds in itertools.product(range(n), repeat=n):
        for means in itertools.product(*(per_seed_means[s].items() for s in seeds)):
            stat = sum(v for v, _ in means) / n
            p = Fraction(1, n ** n)
            for _, q in means:
                p *= q
            out[stat] = out.get(stat, 0) + p
    assert sum(out.values()) == 1
    return out


def test_the_bootstrap_draws_seeds_then_episodes_as_the_exact_enumeration_does():
    exact = _exact_distribution(PER_SEED)
    draws = resampled_seed_means(PER_SEED, reps=60_000, seed=3).mean(axis=1)
    # the distribution function at every point of the exact support
    for value in sorted(exact):
        expected = float(sum(p for v, p in exact.items() if v <= value))
        assert np.mean(draws <= float(value) + 1e-12) == pytest.approx(expected, abs=0.01)
    # its variance: a bootstrap over seeds alone (episodes fixed) gives 0.78125, over
    # episodes alone (each seed once) 0.198; the two-stage one is their sum, 0.979
    mean = sum(float(v) * float(p) for v, p in exact.items())
    variance = sum((float(v) - mean) ** 2 * float(p) for v, p in exact.items())
    assert draws.var() == pytest.approx(variance, rel=0.03)
    seeds_only = np.var([np.mean(m) for m in itertools.product(seed_means(PER_SEED),
                                                                repeat=2)])
    assert abs(variance - seeds_only) > 0.1         # the test tells the two apart


def test_the_interval_covers_the_exact_quantiles():
    exact = _exact_distribution(PER_SEED)
    point, low, high = bootstrap_interval(PER_SEED, reps=60_000, seed=5)
    assert point == pytest.approx((0.5 + 3.0) / 2)
    below = float(sum(p for v, p in exact.items() if v < low - 1e-9))
    above = float(sum(p for v, p in exact.items() if v > high + 1e-9))
    assert below <= 0.025 + 0.01 and above <= 0.025 + 0.01
    assert low <= point <= high


def test_a_fixed_seed_gives_the_same_interval_and_constant_values_a_point():
    assert bootstrap_interval(PER_SEED, seed=1) == bootstrap_interval(PER_SEED, seed=1)
    assert bootstrap_interval(PER_SEED, seed=1) != bootstrap_interval(PER_SEED, seed=2)
    assert bootstrap_interval([np.full(100, 0.7), np.full(40, 0.7)]) == \
        pytest.approx((0.7, 0.7, 0.7))
    # one seed: only its episodes vary
    point, low, high = bootstrap_interval([np.r_[np.ones(90), np.zeros(10)]], seed=0)
    assert point == pytest.approx(0.9) and 0.82 < low < 0.88 and 0.93 < high < 0.97


def test_probability_of_improvement_by_hand():
    # 1 vs 2: loses; 2 vs 2: ties (1/2); 3 vs 2: wins -> (0 + 1/2 + 1) / 3 per y
    assert probability_of_improvement([1, 2, 3], [2, 2]) == pytest.approx(0.5)
    assert probability_of_improvement([3, 4], [1, 2]) == 1.0
    assert probability_of_improvement([0.9], [0.1, 0.95]) == 0.5
    x, y = [0.2, 0.5, 0.9], [0.3, 0.5]
    assert probability_of_improvement(x, y) + probability_of_improvement(y, x) == \
        pytest.approx(1.0)
    assert probability_of_improvement(x, x) == pytest.approx(0.5)


def test_the_improvement_interval_is_certain_only_where_every_resample_agrees():
    high = [np.full(50, 1.0), np.full(50, 0.9)]
    low = [np.full(50, 0.1), np.r_[np.zeros(25), np.ones(25)]]
    assert improvement_interval(high, low) == pytest.approx((1.0, 1.0, 1.0))
    p, lo, hi = improvement_interval([np.r_[np.ones(60), np.zeros(40)]] * 3,
                                     [np.r_[np.ones(50), np.zeros(50)]] * 3, seed=0)
    assert p == 1.0 and lo < 1.0 <= hi       # equal seeds, but their episodes vary
    assert separated((0.9, 0.8, 1.0), (0.5, 0.3, 0.7))
    assert not separated((0.9, 0.6, 1.0), (0.5, 0.3, 0.7))


@pytest.mark.parametrize("per_seed, says", [
    ([], "no seeds"),
    ([np.array([])], "seed 0: expected a non-empty 1-D array"),
    ([np.ones(3), np.ones((2, 2))], "seed 1: expected a non-empty 1-D array"),
    ([np.ones(3), np.array([1.0, np.nan])], "seed 1: non-finite"),
])
def test_bad_inputs_are_refused_naming_the_seed(per_seed, says):
    with pytest.raises(ValueError, match=says):
        bootstrap_interval(per_seed)


def test_ours_agrees_with_rliable_where_it_is_installed():
    """With one episode per seed, the two-stage bootstrap is a bootstrap over runs, which is
    rliable's (one task, so its stratification is trivial): the point estimates agree
    exactly, the percentile intervals of the mean to Monte-Carlo error at 20,000 resamples
    (about 0.002 here, so 0.01 is five times that). The probability of improvement agrees
    exactly, and its interval to one step of its grid: over 7 x 5 pairs of runs it takes
    only multiples of 1/35, and a percentile near a step falls on either side of it."""
    pytest.importorskip("rliable")
    from rliable import library, metrics

    rng = np.random.default_rng(3)
    x, y = rng.normal(0.6, 0.2, 7), rng.normal(0.45, 0.2, 5)
    sat_x, sat_y = np.array([1.0, 0.9, 0.9, 0.4]), np.array([0.9, 0.5, 0.0])   # with ties
    for a, b in ((x, y), (sat_x, sat_y), (y, x)):
        assert probability_of_improvement(a, b) == pytest.approx(
            metrics.probability_of_improvement(a[:, None], b[:, None]), abs=1e-12)
    reps = 20_000
    points, intervals = library.get_interval_estimates(
        {"x": x[:, None]}, lambda scores: np.array([scores.mean()]), reps=reps)
    mean, low, high = bootstrap_interval([np.array([v]) for v in x], reps=reps)
    assert mean == pytest.approx(points["x"][0], abs=1e-12)
    assert (low, high) == pytest.approx((intervals["x"][0, 0], intervals["x"][1, 0]), abs=0.01)
    points, intervals = library.get_interval_estimates(
        {"x,y": (x[:, None], y[:, None])},
        lambda a, b: np.array([metrics.probability_of_improvement(a, b)]), reps=reps)
    p, low, high = improvement_interval([np.array([v]) for v in x],
                                        [np.array([v]) for v in y], reps=reps)
    assert p == pytest.approx(points["x,y"][0], abs=1e-12)
    assert (low, high) == pytest.approx((intervals["x,y"][0, 0], intervals["x,y"][1, 0]),
                                        abs=1.01 / (x.size * y.size))
