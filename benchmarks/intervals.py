"""Confidence intervals over seeds and episodes, and the probability of improvement.

The protocol is that of Agarwal et al., "Deep Reinforcement Learning at the Edge of the
Statistical Precipice" (NeurIPS 2021), the one rliable implements: a score is the mean over
seeds (runs) of each seed's score, its interval the percentile interval of a bootstrap, and
"X beats Y" is the probability of improvement P(X > Y) over pairs of runs. Written here in
numpy rather than taken from rliable, because a Table 4 cell has two levels of randomness
that rliable's score matrices (runs x tasks) do not: the seeds, and the 100 evaluation
episodes of each seed's policy. The bootstrap therefore draws both: seeds with
replacement, then, for each drawn seed, its episodes with replacement (a two-stage,
stratified bootstrap). With one seed only the episodes vary, and the interval says
nothing about another seed.

Checked in tests/test_intervals.py against an exact enumeration of the bootstrap, hand-computed
probabilities of improvement and, where rliable is installed, rliable itself (with one
episode per seed, where the two bootstraps are the same). rliable is not a dependency: on
this project's pins it pulls pandas 3, under which the arch 7.2 it imports fails; rliable
1.2.0 with pandas 2.3 in a virtual environment of its own agreed.

The caller passes ``per_seed``: a list with one 1-D array per seed, that seed's per-episode
values (SAT as 0/1, MoS, DC).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["LEVEL", "REPS", "seed_means", "resampled_seed_means", "bootstrap_interval",
           "probability_of_improvement", "improvement_interval", "separated"]

LEVEL = 0.95
"""Coverage of every interval."""
REPS = 2000
"""Bootstrap resamples per interval (rliable's examples use 2,000 to 50,000)."""


def _checked(per_seed: Sequence) -> list:
    if len(per_seed) == 0:
        raise ValueError("no seeds: per_seed needs one array of episode values per seed")
    arrays = [np.asarray(values, dtype=np.float64) for values in per_seed]
    for i, values in enumerate(arrays):
        if values.ndim != 1 or values.size == 0:
            raise ValueError(f"seed {i}: expected a non-empty 1-D array of episode values, "
                             f"got shape {values.shape}")
        if not np.all(np.isfinite(values)):
            raise ValueError(f"seed {i}: non-finite episode values (leave out the episodes "
                             "whose physics went non-finite before calling)")
    return arrays


def seed_means(per_seed: Sequence) -> np.ndarray:
    """Each seed's mean over its episodes."""
    return np.array([values.mean() for values in _checked(per_seed)])


def resampled_seed_means(per_seed: Sequence, reps: int = REPS, seed: int = 0) -> np.ndarray:
    """``reps`` draws of the two-stage bootstrap, shape ``(reps, n_seeds)``: in each draw,
    ``n_seeds`` seeds drawn with replacement, and for each drawn seed the mean of its
    episodes drawn with replacement (as many as it has)."""
    arrays = _checked(per_seed)
    rng = np.random.default_rng(seed)
    n = len(arrays)
    drawn = rng.integers(0, n, size=(reps, n))
    out = np.empty((reps, n))
    for s, values in enumerate(arrays):
        where = drawn == s
        count = int(where.sum())
        if count:
            episodes = rng.integers(0, values.size, size=(count, values.size))
            out[where] = values[episodes].mean(axis=1)
    return out


def bootstrap_interval(per_seed: Sequence, reps: int = REPS, seed: int = 0,
                       level: float = LEVEL) -> tuple[float, float, float]:
    """``(mean, low, high)``: the mean over seeds of the seeds' episode means, and the
    percentile interval of that statistic under :func:`resampled_seed_means`."""
    point = float(seed_means(per_seed).mean())
    stats = resampled_seed_means(per_seed, reps, seed).mean(axis=1)
    tail = 100 * (1 - level) / 2
    low, high = np.percentile(stats, [tail, 100 - tail])
    return point, float(low), float(high)


def probability_of_improvement(x: Sequence[float], y: Sequence[float]) -> float:
    """P(X > Y) + P(X = Y) / 2 over every pair of a run of X and a run of Y (each given by
    its score, e.g. its seed's mean): the Mann-Whitney statistic, normalised."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if x.ndim != 1 or y.ndim != 1 or x.size == 0 or y.size == 0:
        raise ValueError("probability_of_improvement needs two non-empty 1-D score arrays")
    wins = (x[:, None] > y[None, :]).mean()
    ties = (x[:, None] == y[None, :]).mean()
    return float(wins + ties / 2)


def improvement_interval(x_per_seed: Sequence, y_per_seed: Sequence, reps: int = REPS,
                         seed: int = 0, level: float = LEVEL) -> tuple[float, float, float]:
    """``(p, low, high)``: the probability that a seed of X scores above a seed of Y
    (:func:`probability_of_improvement` of their seed means), with the percentile interval
    of the two-stage bootstrap drawn for X and Y independently."""
    p = probability_of_improvement(seed_means(x_per_seed), seed_means(y_per_seed))
    xs = resampled_seed_means(x_per_seed, reps, seed)
    ys = resampled_seed_means(y_per_seed, reps, seed + 1)
    wins = (xs[:, :, None] > ys[:, None, :]).mean(axis=(1, 2))
    ties = (xs[:, :, None] == ys[:, None, :]).mean(axis=(1, 2))
    tail = 100 * (1 - level) / 2
    low, high = np.percentile(wins + ties / 2, [tail, 100 - tail])
    return p, float(low), float(high)


def separated(first: tuple, second: tuple) -> bool:
    """Whether interval ``first`` = (point, low, high) lies wholly above ``second``."""
    return first[1] > second[2]
