"""The names of what the trainer logs and the evaluation reports: one list of each, which
every writer, reader, table and plot takes its names from.

- :data:`EPISODE_METRICS`: what :func:`agents.evaluate.evaluate` computes per episode (the
  paper's CC, cc_code, DC, MoS, SAT and DR, and ours; defined in ``agents/evaluate.py``);
- :data:`TABLE4_METRICS`: the paper's Table 4 columns, in its order;
- :data:`EVALUATE_SHOWN`: the columns ``jaxstl evaluate`` prints;
- :data:`EVAL_METRICS`: what an evaluation during training reports, as ``eval_<name>`` in
  ``metrics.csv``;
- :data:`EPISODE_FIELDS`, :data:`LOSS_FIELDS`: what a training chunk accumulates;
- :data:`LOG_COLUMNS`: the columns of ``metrics.csv``, in order.
"""

from __future__ import annotations

__all__ = ["EPISODE_METRICS", "TABLE4_METRICS", "EVALUATE_SHOWN", "EVAL_METRICS",
           "EPISODE_FIELDS", "LOSS_FIELDS", "LOG_COLUMNS", "eval_column"]

EPISODE_METRICS = ("CC", "cc_code", "DC", "MoS", "SAT", "DR", "length", "stl_return",
                   "nonfinite")
TABLE4_METRICS = ("cc_code", "DC", "MoS", "SAT", "DR")
EVALUATE_SHOWN = ("DC", "DR", "MoS", "SAT", "CC", "cc_code", "length")
EVAL_METRICS = ("MoS", "SAT", "DC")
EPISODE_FIELDS = ("stl_return", "default_return", "episode_length")
"""Per finished training episode (means over the episodes that ended in a chunk)."""
LOSS_FIELDS = ("critic_loss", "actor_loss", "alpha_loss", "alpha", "entropy", "q_mean")
"""Per gradient update (actor_loss, alpha_loss, entropy: per actor update)."""


def eval_column(name: str) -> str:
    """The metrics.csv column of an evaluation metric (``MoS`` -> ``eval_MoS``)."""
    return "eval_" + name


LOG_COLUMNS = ("env_steps", "semantics", "seed", "episodes", *EPISODE_FIELDS, "mean_reward",
               *LOSS_FIELDS, "nonfinite", *map(eval_column, EVAL_METRICS), "steps_per_s",
               "wall_s")

assert set(TABLE4_METRICS) <= set(EPISODE_METRICS) >= set(EVALUATE_SHOWN)
assert set(EVAL_METRICS) <= set(EPISODE_METRICS)
