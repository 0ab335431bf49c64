"""benchmarks/reset_states.py: where our envs start an episode, beside gymnasium's. Its
report is checked on fabricated figures; one real comparison checks that gymnasium's Hopper
model under MJX (``gym:hopper``) starts where gymnasium's Hopper-v5 does."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))

import reset_states  # noqa: E402


def _fabricated(env: str, ours_height: float, broken: int) -> dict:
    spread = {"min": 0.1, "p5": 0.2, "median": 0.5, "p95": 0.6, "max": 0.7}
    positions = lambda h: {"mean": [0.0, 0.0, h], "std": [0.1, 0.1, 0.05]}  # noqa: E731
    return {"env": env, "resets": 10, "settle_steps": 5, "solver": "the env's own",
            "safety_broken": {"ours": broken, "gymnasium": 0},
            "qpos": {"ours": positions(ours_height), "gymnasium": positions(0.75)},
            "qvel": {"ours": positions(0.0), "gymnasium": positions(0.0)},
            "qpos_settled": {"ours": positions(0.5), "gymnasium": positions(0.5)},
            "settle_heights": {w: {"lowest": spread, "highest": spread}
                               for w in ("ours", "gymnasium")}}


def test_the_report_names_each_env_and_its_broken_starts():
    assert reset_states.base_env("gym:ant") == "ant" and reset_states.base_env("ant") == "ant"
    assert reset_states.base_env("ant (gym-start)") == "ant"
    kept = {"ant": _fabricated("ant", 0.55, 3), "gym:ant": _fabricated("gym:ant", 0.75, 0)}
    text = reset_states.overview(kept)
    assert "| ant | the env's own | 10 | 0.550 ± 0.050 / 0.750 ± 0.050 | 0.200, 0.500 / " \
           "0.200, 0.500 | 3 / 0 |" in text
    assert "| gym:ant |" in text and "then 5 steps of zero action" in text
    detail = reset_states.summary(kept["ant"])
    assert "| qpos[2] | +0.550 ± 0.050 | +0.750 ± 0.050 |" in detail
    assert "| episodes whose safety part breaks in those steps (the paper's spec) | 3 of 10 | " \
           "0 of 10 |" in detail


def test_bad_arguments_are_refused_before_anything_is_built():
    with pytest.raises(SystemExit, match="--resets takes 2 or more"):
        reset_states.main(["--env", "hopper", "--resets", "1", "--no-docs"])
    with pytest.raises(SystemExit):
        reset_states.main(["--env", "nope", "--no-docs"])
    with pytest.raises(SystemExit, match="--settle takes 1 or more"):
        reset_states.compare("hopper", 4, 0)
    with pytest.raises(SystemExit, match="--ant-model: choose one of brax, gym-start"):
        reset_states.main(["--env", "ant", "--ant-model", "nope", "--no-docs"])
    with pytest.raises(SystemExit, match="--env ant only"):
        reset_states.main(["--env", "hopper", "--ant-model", "gym-start", "--no-docs"])


@pytest.mark.slow
def test_gymnasiums_hopper_under_mjx_starts_where_hopper_v5_does():
    result = reset_states.compare("gym:hopper", 64, 3)
    ours, theirs = (np.array(result["qpos"][w]["mean"]) for w in ("ours", "gymnasium"))
    # both draw every position uniformly within 0.005 of the same model's qpos0: the means
    # of 64 draws agree within a few standard errors (0.0029 / 8 each)
    assert np.max(np.abs(ours - theirs)) < 0.003
    assert abs(result["qpos"]["ours"]["mean"][1] - 1.25) < 0.003        # the torso's height
    spread = np.array(result["qpos"]["ours"]["std"])
    assert np.all((spread > 0.002) & (spread < 0.0040))                 # uniform: 0.0029
    assert result["safety_broken"] == {"ours": 0, "gymnasium": 0}


@pytest.mark.slow
def test_the_gym_start_ant_starts_where_ant_v5_does_and_stands():
    """``ant_model="gym-start"``: Brax's Ant with Ant-v5's start pose and floor contacts
    starts where Ant-v5 does (every position drawn within 0.1 of the same qpos0: the means
    of 64 draws agree within a few standard errors, 0.058 / 8 each) and, standing still, keeps
    the paper's safety part, as Ant-v5 does; Brax's own start is 0.2 m lower."""
    result = reset_states.compare("ant", 64, 30, ant_model="gym-start")
    assert result["env"] == "ant (gym-start)"
    ours, theirs = (np.array(result["qpos"][w]["mean"]) for w in ("ours", "gymnasium"))
    assert np.max(np.abs(ours - theirs)) < 0.04
    assert abs(ours[2] - 0.75) < 0.03
    assert result["safety_broken"] == {"ours": 0, "gymnasium": 0}
    assert result["settle_heights"]["ours"]["lowest"]["min"] > 0.2
