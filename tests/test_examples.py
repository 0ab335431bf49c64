"""The SB3 and CleanRL examples train with tiny budgets and report the STL episode
statistics they print (examples/sb3_hopper.py, examples/cleanrl_sac_hopper.py)."""
import math
import warnings

import pytest

pytest.importorskip("torch", reason="the examples need the test extra's torch")


def _quiet():
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    warnings.filterwarnings("ignore", category=UserWarning)


def test_sb3_example_trains_and_prints_sat(capsys):
    from examples import sb3_hopper

    _quiet()
    out = sb3_hopper.main(["--steps", "300", "--learning-starts", "100", "--episode-steps",
                           "50", "--eval-episodes", "2"])
    # 300 steps of 50-step episodes: six ended in training, each reported once
    assert [e["length"] for e in out["training"]] == [50] * 6
    assert [e["length"] for e in out["evaluation"]] == [50] * 2
    for e in out["training"] + out["evaluation"]:
        assert e["sat"] in (0.0, 1.0) and math.isfinite(e["mos"]) and \
            math.isfinite(e["stl_return"])
    assert out["sat"] == sum(e["sat"] for e in out["evaluation"])
    printed = capsys.readouterr().out
    assert f"SAT {out['sat']}/2" in printed and "(6 episodes)" in printed


def test_cleanrl_example_trains_on_a_user_spec_and_prints_sat(capsys):
    from examples import cleanrl_sac_hopper

    _quiet()
    episodes = cleanrl_sac_hopper.main([
        "--total-timesteps", "300", "--learning-starts", "100", "--episode-steps", "50",
        "--num-envs", "2", "--batch-size", "32",
        "--spec", "eventually[0,10](v > 0.5) and always[0,20]((z > 0.9) and (v < 1.5))"])
    # two sub-envs, 50-step episodes and gymnasium's NEXT_STEP autoreset (one step to
    # reset): both end at their 50th step, then at their 101st
    assert [(e["step"], e["length"]) for e in episodes] == [(98, 50)] * 2 + [(200, 50)] * 2
    for e in episodes:
        assert e["sat"] in (0.0, 1.0) and math.isfinite(e["mos"])
    printed = capsys.readouterr().out
    assert printed.count("SAT=") == 4 and "last 4 episodes: SAT" in printed
