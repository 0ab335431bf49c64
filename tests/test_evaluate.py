"""The paper's metrics on hand-built traces, the table writer, and the train / evaluate /
compare commands end to end on the tiny point-mass env (errors before any compile)."""

import csv
import json
import os
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agents.compare import PAPER_TABLE4, table_rows, write_table
from agents.evaluate import episode_metrics
from agents.cli import main
from jaxstl.atomic import is_temporary
from tests.toy_env import register_point

register_point()


def _metrics(**changes):
    base = dict(actions=jnp.array([[1.0, 0.0], [0.5, 0.5], [0.2, 0.2]]),
                robustness=jnp.array([0.5, -0.1, 9.0]), safety=jnp.array([0.3, 0.1, -5.0]),
                distance=jnp.array([0.2, 0.7, 3.0]), default_reward=jnp.array([1.0, 2.0, 50.0]),
                own_reward=jnp.array([0.4, 0.6, 7.0]), alive=jnp.array([True, True, False]))
    base.update(changes)
    return {k: float(v) for k, v in episode_metrics(**base).items()}


def test_metrics_by_hand():
    m = _metrics()
    # two steps alive (the third is after the episode ended and must not count)
    assert m["length"] == 2
    # CC_t^2 = mean_i u^2: 0.5 and 0.25 -> CC = 0.375
    assert m["CC"] == pytest.approx(0.375)
    # cc_code = sum_t (sum_i u^2)^2 = 1^2 + 0.5^2
    assert m["cc_code"] == pytest.approx(1.25)
    assert m["DC"] == pytest.approx(0.7)         # position after the terminal step
    assert m["MoS"] == pytest.approx(0.2)        # (0.5 - 0.1) / 2
    assert m["SAT"] == 1.0                       # safety > 0 on both live steps
    assert m["DR"] == pytest.approx(3.0)
    assert m["stl_return"] == pytest.approx(1.0)


def test_cc_code_in_the_gym_envs_action_units():
    # Humanoid-v5 bounds its actions by 0.4: cc_code (the paper's code's CC) scales by 0.4^4
    args = (jnp.full((2, 3), 0.5), jnp.ones(2), jnp.ones(2), jnp.ones(2), jnp.ones(2),
            jnp.ones(2), jnp.ones(2, bool))
    plain = episode_metrics(*args)
    scaled = episode_metrics(*args, cc_code_scale=0.4)
    assert float(plain["cc_code"]) == pytest.approx(2 * 0.75 ** 2)
    assert float(scaled["cc_code"]) == pytest.approx(0.4 ** 4 * float(plain["cc_code"]))
    assert float(scaled["CC"]) == float(plain["CC"])   # CC stays on the policy's actions
    from agents.evaluate import _gym_action_high

    assert _gym_action_high("humanoid") == 0.4 and _gym_action_high("hopper") == 1.0
    assert _gym_action_high("point") == 1.0


def test_sat_is_strict_and_optional():
    assert _metrics(safety=jnp.array([0.3, 0.0, 1.0]))["SAT"] == 0.0   # 0 is not > 0
    assert _metrics(safety=jnp.array([0.3, -0.2, 1.0]))["SAT"] == 0.0
    assert np.isnan(float(episode_metrics(
        jnp.ones((2, 1)), jnp.ones(2), jnp.ones(2), jnp.ones(2), jnp.ones(2), jnp.ones(2),
        jnp.ones(2, bool), has_safety=False)["SAT"]))


def test_steps_after_the_episode_may_be_nan():
    m = _metrics(robustness=jnp.array([0.5, -0.1, jnp.nan]),
                 default_reward=jnp.array([1.0, 2.0, jnp.inf]))
    assert m["MoS"] == pytest.approx(0.2) and m["DR"] == pytest.approx(3.0)


def test_an_episode_broken_at_its_first_step_has_finite_metrics():
    m = _metrics(alive=jnp.array([False, False, False]),
                 robustness=jnp.array([jnp.nan, jnp.nan, jnp.nan]))
    assert m["length"] == 0 and m["CC"] == 0.0 and m["MoS"] == 0.0
    assert all(np.isfinite(float(m[k])) for k in ("CC", "cc_code", "DC", "MoS", "DR"))


def test_full_episode_counts_every_step():
    m = _metrics(alive=jnp.array([True, True, True]))
    assert m["length"] == 3 and m["DC"] == pytest.approx(3.0)
    assert m["CC"] == pytest.approx((0.5 + 0.25 + 0.04) / 3)
    assert m["SAT"] == 0.0


def test_table_rows_and_writer(tmp_path):
    seed0 = {"CC": [0.1, 0.3], "cc_code": [1.0, 3.0], "DC": [1.0, 2.0], "MoS": [0.5, 0.5],
             "DR": [10.0, 20.0], "length": [5, 7], "SAT": [1.0, 0.0]}
    seed1 = {**seed0, "DC": [3.0, 4.0], "SAT": [1.0, 1.0]}
    rows = table_rows("hopper", {"sss": [seed0, seed1], "lse": [seed0]})
    sss = rows[0]
    assert sss["DC"][0] == pytest.approx(2.5)                 # pooled over both seeds
    assert sss["DC"][1] == pytest.approx(np.std([1, 2, 3, 4]))
    assert sss["SAT"] == (3, 4)
    assert sss["paper_DC"] == 17.25 and sss["paper_SAT"] == 100
    md_path, csv_path = write_table(rows, "hopper", str(tmp_path), note="budget")
    text = pathlib.Path(md_path).read_text()
    assert "| SSS |" in text and "3/4" in text and "17.25" in text and "100/100" in text
    assert "| LSE |" in text and "0.02" in text
    with open(csv_path) as fh:
        table = list(csv.DictReader(fh))
    assert [r["semantics"] for r in table] == ["sss", "lse"]
    assert float(table[0]["DC"]) == pytest.approx(2.5) and table[0]["SAT"] == "3"
    assert not [n for n in os.listdir(tmp_path) if is_temporary(n)]
    # HalfCheetah has no safety part: SAT shows as '-'
    rows = table_rows("halfcheetah", {"sss": [{**seed0, "SAT": [np.nan, np.nan]}]})
    assert rows[0]["SAT"] is None and PAPER_TABLE4["halfcheetah"]["sss"][3] is None


# ---- commands ---------------------------------------------------------------------------
SMALL = ["--steps", "800", "--learning-starts", "400", "--log-every", "400", "--num-envs", "4",
         "--hidden-sizes", "16,16", "--batch-size", "32", "--episode-length", "30",
         "--buffer-size", "2000", "--no-progress"]


@pytest.mark.parametrize("argv, words", [
    (["train", "--env", "nope"], "unknown env 'nope'"),
    (["train", "--env", "point", "--batch-size", "0"], "'batch_size'"),
    (["train", "--env", "point", "--semantics", "sss,fuzzy"], "fuzzy"),
    (["train", "--env", "point", "--gamma", "high"], "'gamma': cannot read 'high'"),
    (["train", "--resume"], "--resume needs --run-dir"),
    (["evaluate", "/nonexistent/run"], "not a run directory"),
    (["compare", "--env", "point", "--seeds", "0"], "'seeds'"),
    (["render", "/nonexistent/run"], "no saved last policy"),
    (["render", "/nonexistent/run", "--policy", "best"], "no saved best policy"),
    (["evaluate", "/nonexistent/run", "--episodes", "0"], "--episodes must be positive"),
])
def test_command_errors_name_the_culprit(argv, words, capsys):
    assert main(argv) == 2
    assert words in capsys.readouterr().err


def _stop_at_rollout(monkeypatch, record) -> list:
    """Replace evaluate's rollout by one that appends ``record(config)`` to the returned
    list and stops the evaluation there (RuntimeError "stop here")."""
    import agents.evaluate as evaluate_module

    seen = []

    def fake_rollout(config, *args, **kwargs):
        seen.append(record(config))
        raise RuntimeError("stop here")

    monkeypatch.setattr(evaluate_module, "rollout", fake_rollout)
    return seen


def test_evaluate_defaults_to_the_papers_protocol(monkeypatch, tmp_path, capsys):
    # a committed Ant run trained with gym's termination on: the evaluation (the command and
    # the function alike) rolls out with it off unless asked, as compare's always did
    import agents.evaluate as evaluate_module

    run = os.path.join(os.path.dirname(__file__), "..", "results", "satisfy", "ant-ep200")
    seen = _stop_at_rollout(monkeypatch, lambda config: config.terminate_when_unhealthy)
    for argv, expected in ([[], False], [["--terminate-when-unhealthy"], True],
                           [["--no-terminate-when-unhealthy"], False],
                           # the older flag, for one release
                           [["--termination", "run"], True], [["--termination", "off"], False]):
        with pytest.raises(RuntimeError, match="stop here"):
            main(["evaluate", run, "--out", str(tmp_path), *argv])
        assert seen[-1] is expected, argv
    with pytest.raises(RuntimeError, match="stop here"):
        evaluate_module.evaluate(run, out=str(tmp_path))
    assert seen[-1] is False and os.listdir(tmp_path) == []


def test_evaluate_rolls_out_under_the_solver_asked_for(monkeypatch, tmp_path):
    # the committed Hopper run (trained under the env's own solver): the override must reach
    # the rollout's config, be recorded, and a bad value be refused before any rollout
    import agents.evaluate as evaluate_module

    run = os.path.join(os.path.dirname(__file__), "..", "results", "satisfy", "hopper")
    seen = _stop_at_rollout(monkeypatch, lambda config: config.solver)
    with pytest.raises(RuntimeError, match="stop here"):
        evaluate_module.evaluate(run, out=str(tmp_path), solver={"iterations": 4,
                                                                 "ls_iterations": 20})
    assert seen == [{"iterations": 4, "ls_iterations": 20}]
    with pytest.raises(RuntimeError, match="stop here"):
        evaluate_module.evaluate(run, out=str(tmp_path), solver={"iterations": 2})
    assert seen[-1] == {"iterations": 2}
    with pytest.raises(ValueError, match="'solver_iterations'"):
        evaluate_module.evaluate(run, out=str(tmp_path), solver={"iterations": -1})
    with pytest.raises(ValueError, match="unknown solver option 'tolerance'"):
        evaluate_module.evaluate(run, out=str(tmp_path), solver={"tolerance": 1})
    assert len(seen) == 2 and os.listdir(tmp_path) == []


def _relabelled_copy(run: str, dest: str, seed: int, **changes) -> str:
    """A copy of a one-seed run directory whose config and evaluations say ``seed``."""
    import shutil

    shutil.copytree(run, dest, ignore=shutil.ignore_patterns("checkpoints", "tb", ".lock"),
                    symlinks=True)
    config = json.loads(pathlib.Path(dest, "config.json").read_text())
    config.update(seed=seed, **changes)
    pathlib.Path(dest, "config.json").write_text(json.dumps(config))
    for name in (os.path.join("eval-last", "evaluation.csv"),
                 os.path.join("eval-best", "evaluation.csv")):
        path = os.path.join(dest, name)
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
        for row in rows:
            row["seed"] = str(seed) if row["semantics"] != "random" else row["seed"]
        with open(path, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    return dest


def test_compare_end_to_end_and_resume(tmp_path, capsys):
    run = str(tmp_path / "cmp")
    argv = ["compare", "--env", "point", "--semantics", "sss,classical", "--episodes", "4",
            "--run-dir", run] + SMALL
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "| SSS |" in out and "| Classical |" in out
    for name in ("table.md", "table.csv", "learning_curves.png", "learning_curves.svg",
                 "robustness_traces.png", "metrics.svg", "eval-last/evaluation.json",
                 "eval-last/evaluation.csv", "policy/policy.json", "metrics.csv"):
        assert (tmp_path / "cmp" / name).is_file(), name
    assert not (tmp_path / "cmp" / "evaluation.csv").exists()
    summary = json.loads((tmp_path / "cmp" / "eval-last" / "evaluation.json").read_text())
    assert set(summary["results"]) == {"sss/seed0", "classical/seed0", "random"}
    assert summary["terminate_when_unhealthy"] is False      # the paper's protocol
    best = json.loads((tmp_path / "cmp" / "eval-best" / "evaluation.json").read_text())
    assert best["policy"] == "best" and set(best["results"]) == set(summary["results"])
    # the Table 4 report from the run directory
    from benchmarks.table4 import main as table4

    report = tmp_path / "table4" / "README.md"
    assert table4([run, "--out", str(report)]) == 0
    text = report.read_text()
    assert "| SSS |" in text and "| Classical |" in text and "best SAT" in text
    assert "Best policies: SAT:" in text and "Last policies:" in text
    assert "## Overview: who leads" in text and text.count("\n| point | ") == 1
    assert (tmp_path / "table4" / "point-curves.png").is_file()
    # one env's seeds from two run directories are pooled (here a copy of the run relabelled
    # as seed 1); the same seed twice, or two different experiments, are refused by name
    twin = _relabelled_copy(run, str(tmp_path / "cmp-seed1"), seed=1)
    assert table4([run, twin, "--out", str(report)]) == 0
    text = report.read_text()
    assert "seed(s) 0, 1" in text and "cmp-seed1" in text
    # seed 0 is the tuning seed: the statistics are the held-out seed's, seed 0 apart
    assert "The statistics are of the held-out seeds 1;" in text
    assert "Seed(s) 0, on which the preset was tuned, apart:" in text
    assert text.count("## point") == 1
    # a directory of runs (a jaxstl sweep's) stands for its finished runs: the same report
    assert table4([str(tmp_path), "--out", str(report)]) == 0
    assert report.read_text() == text
    with pytest.raises(SystemExit, match="seed 0 is in both"):
        table4([run, run, "--out", str(report)])
    other = _relabelled_copy(run, str(tmp_path / "cmp-other"), seed=2, gamma=0.5)
    with pytest.raises(SystemExit, match="differ in gamma"):
        table4([run, other, "--out", str(report)])
    # the safety-violation census replays evaluate's episodes: the same SAT count
    from agents.evaluate import evaluation_key, rollout
    from agents.policies import load_policy
    from benchmarks.safety_violations import first_violations, summary as census

    found = first_violations(run, "last", "sss", 4, {})
    assert found["SAT"] == summary["results"]["sss/seed0"]["SAT"]["count"]
    assert all(0 <= v["step"] < 1000 and "x" in v for v in found["violations"])
    assert f"SAT {found['SAT']}/4" in census(found)
    # each broken episode counts its broken steps and reads the run's own reward at the
    # first of them
    assert all(1 <= v["broken_steps"] <= v["length"] <= 1000 and np.isfinite(v["reward"])
               for v in found["violations"])
    # ... and each top-level part's own online robustness there, whose conjunction is that
    # reward (the monitors replayed on the traced signals, aligned with the env's steps)
    import jaxstl
    from agents.evaluate import scored_formula
    from jaxstl import syntax as S

    trained_on = scored_formula(load_policy(run, "last")[0], "sss")
    expected = trained_on.children() if isinstance(trained_on, S.And) else (trained_on,)
    assert found["parts"] == [str(p) for p in expected]
    for v in found["violations"]:
        rebuilt = jaxstl.semantics("sss").conj_floats(list(v["parts"].values()))
        assert rebuilt == pytest.approx(v["reward"], abs=1e-4)
    # at every step of every episode, not only where one broke
    from benchmarks.safety_violations import part_robustness

    config, _, params = load_policy(run, "last")
    _, trace = rollout(config.replace(terminate_when_unhealthy=False), "sss", params["sss"][0],
                       2, evaluation_key(0), signals=trained_on.signals)
    parts = part_robustness(trained_on, "sss",
                            {n: np.asarray(trace[f"first/{n}"]) for n in trained_on.signals},
                            {n: np.asarray(trace[f"signal/{n}"]) for n in trained_on.signals})
    stacked = np.stack(list(parts.values()), axis=-1)             # [episodes, steps, parts]
    rebuilt = np.vectorize(lambda e, t: jaxstl.semantics("sss").conj_floats(
        [float(x) for x in stacked[e, t]]))(*np.indices(stacked.shape[:2]))
    np.testing.assert_allclose(rebuilt, np.asarray(trace["reward"]), atol=1e-4)
    # the actor's mean action: the episodes evaluate --deterministic rolls out
    mean = first_violations(run, "last", "sss", 4, {}, deterministic=True)
    config, _, params = load_policy(run, "last")
    metrics, _ = rollout(config.replace(terminate_when_unhealthy=False), "sss",
                         params["sss"][0], 4, evaluation_key(0), deterministic=True)
    assert mean["SAT"] == int(np.sum(metrics["SAT"])) and mean["actions"] == "mean"
    assert "mean actions" in census(mean) and "mean actions" not in census(found)
    still = first_violations(run, "last", "sss", 4, {}, zero_action=True)
    assert still["policy"] == "zero action" and "(zero action)" in census(still)
    # ... and on another spec, as evaluate --spec: a safety part no state meets breaks at
    # the first step of every episode
    unmet = first_violations(run, "last", "sss", 4, {},
                             spec="eventually[0,5](v > -1000) and always[0,5](x > 1000)")
    assert "(x > 1000" in unmet["safety"] and unmet["SAT"] == 0
    assert [v["step"] for v in unmet["violations"]] == [0, 0, 0, 0]
    # every step breaks it, and SSS's reward there is about -1000 (the conjunction of +1000
    # and -1000): the census says no broken step was paid
    assert all(v["broken_steps"] == v["length"] for v in unmet["violations"])
    assert all(-1100 < v["reward"] < -900 for v in unmet["violations"])
    # its parts are the scored spec's: the goal met by about 1000, the safety part broken
    goal, safe = unmet["parts"]
    assert goal.startswith("(eventually[0,5]") and safe.startswith("(always[0,5]")
    assert all(v["parts"][goal] > 900 and v["parts"][safe] < -900 for v in unmet["violations"])
    assert "negative in 4 of 4" in census(unmet)
    assert "positive in 0 of 4" in census(unmet) and "e+" not in census(unmet)
    with pytest.raises(Exception, match="nope"):
        first_violations(run, "last", "sss", 4, {}, spec="always[0,5](nope > 0)")
    # the point mass has no MJX solver to set: refused by name, before any rollout
    assert main(["evaluate", run, "--solver-iterations", "4", "--out",
                 str(tmp_path / "solver")]) == 2
    assert "solver options apply to the six benchmarks" in capsys.readouterr().err
    assert not (tmp_path / "solver").exists()
    rows_before = (tmp_path / "cmp" / "metrics.csv").read_text()
    # the same command again is refused: the directory holds a run, and nothing is touched
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"{run} already holds a run" in err and "--resume" in err
    assert (tmp_path / "cmp" / "metrics.csv").read_text() == rows_before
    # with --resume: training is already complete, nothing is re-run
    assert main(argv + ["--resume"]) == 0
    assert (tmp_path / "cmp" / "metrics.csv").read_text() == rows_before
    # a different config on the same directory is refused, naming the field
    assert main(argv[:-len(SMALL)] + SMALL[:-1] + ["--batch-size", "16", "--no-progress",
                                                   "--resume"]) == 2
    assert "batch_size" in capsys.readouterr().err
    # evaluate on its own: the best policies go to eval-best/, never over the last ones'
    # files, which the table reads; the paper's protocol (termination off) by default
    last_csv = (tmp_path / "cmp" / "eval-last" / "evaluation.csv").read_text()
    assert main(["evaluate", run, "--episodes", "2", "--policy", "best"]) == 0
    assert "eval-best" in capsys.readouterr().out
    assert (tmp_path / "cmp" / "eval-last" / "evaluation.csv").read_text() == last_csv
    again = json.loads((tmp_path / "cmp" / "eval-best" / "evaluation.json").read_text())
    assert again["episodes"] == 2 and again["terminate_when_unhealthy"] is False
    # a run evaluated before eval-last/ existed: the report reads its evaluation.csv
    import shutil

    legacy = str(tmp_path / "legacy")
    shutil.copytree(run, legacy, symlinks=True,
                    ignore=shutil.ignore_patterns("checkpoints", "tb", ".lock"))
    os.replace(os.path.join(legacy, "eval-last", "evaluation.csv"),
               os.path.join(legacy, "evaluation.csv"))
    from agents.rundir import evaluation_file

    assert evaluation_file(legacy, "last") == os.path.join(legacy, "evaluation.csv")
    assert evaluation_file(run, "last") == os.path.join(run, "eval-last", "evaluation.csv")
    # evaluate on its own, deterministic, into another directory
    assert main(["evaluate", run, "--episodes", "3", "--deterministic", "--out",
                 str(tmp_path / "ev")]) == 0
    assert "random" in capsys.readouterr().out
    assert (tmp_path / "ev" / "evaluation.csv").is_file()
    # render: the point mass has no MuJoCo model, which it says instead of failing oddly
    assert main(["render", run]) == 2
    assert "no MuJoCo model" in capsys.readouterr().err


def test_train_flags_are_grouped_and_booleans_negatable():
    import argparse
    import dataclasses

    from agents.cli import build_parser, fields_given
    from agents.config import FIELD_GROUPS, SACConfig

    grouped = [f for fields in FIELD_GROUPS.values() for f in fields]
    assert sorted(grouped) == sorted(f.name for f in dataclasses.fields(SACConfig))
    assert len(grouped) == len(set(grouped))       # each field in exactly one group
    parser = build_parser()
    train = next(a for a in parser._subparsers._group_actions
                 if isinstance(a, argparse._SubParsersAction)).choices["train"]
    text = train.format_help()
    for title in ("run (", "algorithm (", "env (", "evaluation during training"):
        assert title in text
    assert "--terminate-when-unhealthy, --no-terminate-when-unhealthy" in text
    assert "hopper, ant, walker2d, swimmer" in text.replace("\n", " ").replace("  ", " ") \
        or all(e in text for e in ("hopper", "walker2d", "swimmer", "humanoid"))
    args = parser.parse_args(["train", "--no-terminate-when-unhealthy", "--steps", "10_000"])
    assert fields_given(args) == {"terminate_when_unhealthy": False, "total_steps": 10_000}


def test_python_m_agents_train_help():
    proc = subprocess.run([sys.executable, "-m", "agents", "train", "--help"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "--updates-per-step" in proc.stdout
    assert "UTD" in proc.stdout   # field docstrings become the flags' help


@pytest.mark.slow
def test_render_hopper_gif_or_a_clear_message(tmp_path, capsys):
    """An (untrained) Hopper policy saved as a run, rendered for a few steps: a GIF where
    MuJoCo can render offscreen (EGL/OSMesa), otherwise exit 2 saying what to install."""
    import json as _json
    import os as _os

    from agents.config import config_from
    from agents.policies import save_policy
    from agents.train import prepare
    from jaxstl.atomic import write_json

    config = config_from("quick", "hopper", total_steps=10_000, hidden_sizes=(16, 16))
    trainer = prepare(config)
    run = str(tmp_path / "run")
    _os.makedirs(run)
    write_json(_os.path.join(run, "config.json"), config.to_dict())
    save_policy(run, trainer, trainer.init())
    assert _json.loads((tmp_path / "run" / "policy" / "policy.json").read_text())["obs_size"] == 11
    # whether MuJoCo can render here, probed on its own (a subprocess per GL platform)
    from agents.render import _PROBE, _episode_program

    can_render = any(subprocess.run(
        [sys.executable, "-c", _PROBE], capture_output=True, timeout=120,
        env={**_os.environ, "MUJOCO_GL": gl, "PYOPENGL_PLATFORM": gl}).returncode == 0
        for gl in ("egl", "osmesa"))
    # The command in a fresh process, as a user runs it: MuJoCo binds its GL platform when
    # first imported, which this test process did long ago.
    cache = {"JAX_COMPILATION_CACHE_DIR": jax.config.jax_compilation_cache_dir} \
        if jax.config.jax_compilation_cache_dir else {}
    env = {k: v for k, v in _os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    proc = subprocess.run([sys.executable, "-m", "agents", "render", run, "--episode-length", "5",
                           "--out", str(tmp_path / "ep.gif")], capture_output=True, text=True,
                          timeout=900, env={**env, **cache})
    if can_render:
        from PIL import Image

        assert proc.returncode == 0, proc.stderr[-2000:]
        with Image.open(tmp_path / "ep.gif") as gif:
            assert gif.n_frames == 5
    else:
        assert proc.returncode == 2 and "libosmesa6" in proc.stderr, proc.stderr[-2000:]
        assert not (tmp_path / "ep.gif").exists()
    # Another policy of the same config reuses the compiled episode: the actor's parameters
    # are an argument of the jitted program, not constants baked into a new compile.
    _, episode = _episode_program(config, 5, True)
    actor = jax.tree.map(np.asarray, trainer.init()[0].learner.actor_params)
    first = jax.tree.map(lambda x: x[0], actor)
    other = jax.tree.map(lambda x: x[0] + 0.01, actor)
    a = episode(first, jax.random.PRNGKey(0))
    b = episode(other, jax.random.PRNGKey(0))
    assert episode._cache_size() == 1
    assert not np.allclose(np.asarray(a[1]), np.asarray(b[1]))   # it did use the parameters


def test_table4_sets_our_rows_beside_the_papers_with_intervals_and_no_cause_by_rule():
    """Leaders agree or differ against PAPER_TABLE4; each paper figure outside our interval
    is listed and its cause said to be "not measured" (no cause by rule); a lead counts only
    where its interval lies above every other's; the probability of improvement needs two
    seeds."""
    from benchmarks.table4 import (improvement_lines, leader_sentence, paper_comparison,
                                   summarise)

    def stat(mean, low, high, seeds=1):
        return {"mean": mean, "interval": (mean, low, high), "count": None,
                "episodes": 100 * seeds, "seed_means": [mean] * seeds}

    ours = {"classical": {"SAT": stat(0.95, 0.9, 1.0), "MoS": stat(0.3, 0.2, 0.4),
                          "DC": stat(9.0, 8.0, 10.0)},            # paper 99, 0.71, 8.56
            "agm": {"SAT": stat(0.99, 0.97, 1.0), "MoS": stat(0.3, 0.25, 0.35),
                    "DC": stat(20.0, 19.0, 21.0)},                # paper 0, -0.37, -0.07
            "sss": {"SAT": stat(1.0, 1.0, 1.0), "MoS": stat(0.8, 0.7, 0.9),
                    "DC": stat(21.0, 20.5, 21.5)}}                # paper 100, ..., 18.71
    lines = paper_comparison("walker2d", ours, 150_000)
    assert lines[0].startswith("Beside the paper's final models")
    assert "SAT (SSS)" in lines[0] and "DC (SSS)" in lines[0]
    assert "they differ on MoS (ours SSS, the paper's Classical)" in lines[0]
    assert "150,000 env steps of CrossQ; the paper's: 1M of SAC" in lines[0]
    by_row = {line.split(":")[0]: line for line in lines[1:]}
    assert "the paper's SAT 0/100 lies below ours [97%, 100%]" in by_row["- AGM"]
    assert "its DC -0.07 lies below ours [19, 21]" in by_row["- AGM"]
    assert by_row["- AGM"].endswith("Cause: not measured.")
    # the paper's Classical SAT 99 is inside [90%, 100%]: not listed for SAT
    assert "SAT" not in by_row["- Classical"]
    for line in lines:
        for rule_word in ("bug", "budget", "offset", "dying early"):
            assert rule_word not in line, line
    assert paper_comparison("point", ours, 10) == []
    assert "the paper's: 2M of SAC" in paper_comparison(
        "humanoid", {"sss": ours["sss"]}, 200_000)[0]
    # leads only beyond the interval
    said = leader_sentence("walker2d", ours, "Last")
    assert "SAT: tie within the interval of SSS (highest mean), AGM, Classical" in said
    assert "MoS: SSS leads (its interval lies above every other's)" in said
    assert "DC: tie within the interval of SSS (highest mean), AGM" in said
    assert "One seed: the intervals are over its episodes only" in said
    assert "not computed (fewer than 2 seeds" in improvement_lines(ours)[0]
    # two seeds each: the probability of improvement, with its interval
    two = {sem: summarise({0: {"SAT": np.ones(20), "MoS": np.full(20, m), "DC": np.full(20, d),
                               "nonfinite": np.zeros(20)},
                           1: {"SAT": np.ones(20), "MoS": np.full(20, m + 0.1),
                               "DC": np.full(20, d + 1), "nonfinite": np.zeros(20)}})
           for sem, m, d in (("sss", 0.5, 10.0), ("classical", 0.1, 2.0))}
    table = "\n".join(improvement_lines(two))
    assert "| MoS | 1.00 [1.00, 1.00] |" in table and "| SAT | 0.50 [0.50, 0.50] |" in table


def test_the_papers_code_semantics_sit_beside_the_papers_rows_and_are_improved_upon():
    """The paper's AGM row was computed by its code's AGM: it is set beside ``paper-agm``
    (as beside ``agm``), and a run of the two reports P(agm > paper-agm); SSS stays the
    subject wherever it ran; a run of neither gets no probability table."""
    from agents.compare import paper_row
    from benchmarks.table4 import _paper, improvement_subject, paper_comparison, summarise

    assert paper_row("hopper", "paper-agm") == PAPER_TABLE4["hopper"]["agm"]
    assert paper_row("hopper", "paper-softmax") == PAPER_TABLE4["hopper"]["softmax"]
    assert paper_row("hopper", "paper-sss") == PAPER_TABLE4["hopper"]["sss"]
    assert paper_row("hopper", "paperagm") is None and paper_row("point", "agm") is None
    assert _paper("hopper", "paper-agm", "SAT") == "0/100"
    assert _paper("hopper", "paper-softmax", "DC") == "13.99"
    episodes = {"CC": [0.1], "cc_code": [1.0], "DC": [12.0], "MoS": [0.5], "DR": [10.0],
                "length": [5], "SAT": [0.0]}
    (row,) = table_rows("gym:hopper", {"paper-agm": [episodes]})
    assert (row["paper_DC"], row["paper_SAT"]) == (12.72, 0)

    def seeds(sat, dc):
        return {k: {"SAT": np.asarray(sat[k], float), "MoS": np.zeros(len(sat[k])),
                    "DC": np.full(len(sat[k]), dc), "nonfinite": np.zeros(len(sat[k]))}
                for k in range(len(sat))}

    stats = {"paper-agm": summarise(seeds([[0, 0, 1, 0], [0, 1, 0, 0]], 12.0)),
             "agm": summarise(seeds([[1, 1, 1, 1], [1, 1, 1, 0]], 18.0))}
    assert improvement_subject(stats) == "agm"
    assert improvement_subject({"sss": stats["agm"], **stats}) == "sss"
    assert improvement_subject({"classical": stats["agm"], "lse": stats["agm"]}) is None
    by_row = {line.split(":")[0]: line for line in paper_comparison("hopper", stats, 1)[1:]}
    # paper-agm: 2 of 8 episodes, an interval down to 0% that holds the paper's 0/100; its DC
    # 12.0 lies below the paper's 12.72
    assert "its DC 12.72 lies above ours [12, 12]" in by_row["- paper-agm"]
    assert "SAT" not in by_row["- paper-agm"]
    assert "the paper's SAT 0/100 lies below ours" in by_row["- AGM"]


def test_table4s_aggregate_is_a_bootstrap_stratified_by_env(tmp_path):
    """Across envs: a semantics some env lacks is left out; the interval is that of the mean
    over envs when every env's seeds and episodes are drawn on their own, checked against
    its distribution by hand; the sentence says a lead only beyond the interval."""
    from benchmarks.table4 import (aggregate_figure, aggregate_lines, aggregate_sat,
                                   envs_with_sat, summarise)

    def cell(*seeds):
        return summarise({k: {"SAT": np.asarray(v, float), "MoS": np.zeros(len(v)),
                              "DC": np.zeros(len(v)), "nonfinite": np.zeros(len(v))}
                          for k, v in enumerate(seeds)})

    per_env = {"hopper": {"sss": cell([0, 1]), "lse": cell([0, 0]), "agm": cell([1, 1])},
               "ant": {"sss": cell([1, 1]), "lse": cell([0, 0])},
               "halfcheetah": {"sss": cell([np.nan, np.nan])}}      # no safety part: no SAT
    assert envs_with_sat(per_env) == ["hopper", "ant"]
    aggregate = aggregate_sat(per_env, reps=4000)
    assert set(aggregate) == {"sss", "lse"}                  # AGM: Ant has none
    # SSS: Hopper's one seed resamples to a mean of 0, 1/2 or 1 (probability 1/4, 1/2,
    # 1/4), Ant's is always 1; so the mean over envs is 1/2, 3/4 or 1, whose 2.5% and
    # 97.5% percentiles are 1/2 and 1
    assert aggregate["sss"] == (0.75, 0.5, 1.0)
    assert aggregate["lse"] == (0.0, 0.0, 0.0)
    lines = aggregate_lines(aggregate, ["hopper", "ant"], "aggregate-sat.png")
    assert "| SSS | 75% | [50%, 100%] |" in lines and "| LSE | 0% | [0%, 0%] |" in lines
    assert "Across envs: SSS leads (its interval lies above every other's)." in lines
    tie = aggregate_lines({"sss": (0.6, 0.4, 0.8), "lse": (0.5, 0.3, 0.7)}, ["a", "b"], "f.png",
                          one_seed=["b"])
    assert ("Across envs: tie within the interval of SSS (highest mean), LSE. b: one seed "
            "each, so their part of the interval is over episodes only") in tie[-4]
    assert aggregate_lines({}, [], "f.png") == []
    path = aggregate_figure(aggregate, str(tmp_path / "aggregate.png"))
    assert os.path.getsize(path) > 5_000


def test_table4s_measured_sentences_name_committed_files(monkeypatch):
    """Each MEASURED sentence names a file of the repository, which git tracks; one whose
    file is gone stops the report, naming it; an env without any says nothing."""
    import subprocess

    from benchmarks import table4

    tracked = set(subprocess.run(["git", "ls-files"], cwd=table4.ROOT, capture_output=True,
                                 text=True, check=True).stdout.split())
    for env, entries in table4.MEASURED.items():
        for sentence, path in entries:
            assert path in tracked, (env, path)
        lines = table4.measured_lines(env)
        assert len(lines) == len(entries) + 1 and all(
            line.startswith("- Measured: ") and line.endswith("`).") for line in lines[:-1])
    assert table4.measured_lines("walker2d") == []
    # a report never cites its own directory's files: the paper-variants table leaves out
    # the sentence that cites it, and keeps the one citing its softmax/ table
    own = os.path.join(table4.ROOT, "results", "paper-variants")
    kept = table4.measured_lines("hopper", own)
    cited = [line for line in table4.measured_lines("hopper") if line not in kept]
    assert len(cited) == 1 and "(`results/paper-variants/table4.md`)." in cited[0]
    assert any("results/paper-variants/softmax/table4.md" in line for line in kept)
    monkeypatch.setitem(table4.MEASURED, "walker2d", (("a claim", "no/such/file.json"),))
    with pytest.raises(SystemExit, match="cites no/such/file.json"):
        table4.measured_lines("walker2d")


def test_one_vocabulary_and_the_old_names_for_one_release(capsys):
    """The same name means the same thing in every command; an older name still parses to
    its new meaning and says which name to use (issue 33)."""
    from agents.cli import build_parser

    parse = build_parser().parse_args
    ev = parse(["evaluate", "RUN", "--eval-seed", "3", "--spec", "x > 1", "--safety", "y > 0",
                "--terminate-when-unhealthy", "--stochastic"])
    assert (ev.eval_seed, ev.spec, ev.safety, ev.terminate_when_unhealthy, ev.deterministic) \
        == (3, "x > 1", "y > 0", True, False)
    assert parse(["evaluate", "RUN"]).deterministic is False          # sampled, as the paper
    assert parse(["render", "RUN"]).deterministic is True             # the mean action
    assert parse(["render", "RUN", "--stochastic"]).deterministic is False
    assert parse(["compare", "--deterministic"]).deterministic is True
    ren = parse(["render", "RUN", "--seed", "2", "--episode-length", "50", "--policy", "best"])
    assert (ren.seed, ren.episode_length, ren.policy) == (2, 50, "best")
    assert capsys.readouterr().err == ""
    old = parse(["evaluate", "RUN", "--seed", "4", "--score-spec", "x > 1", "--score-safety",
                 "y > 0", "--termination", "run"])
    assert (old.eval_seed, old.spec, old.safety, old.terminate_when_unhealthy) == \
        (4, "x > 1", "y > 0", None)
    err = capsys.readouterr().err
    for flag, new in (("--seed", "--eval-seed"), ("--score-spec", "--spec"),
                      ("--score-safety", "--safety"),
                      ("--termination", "--[no-]terminate-when-unhealthy")):
        assert f"{flag} is deprecated and will be removed in the next release; use {new}" in err
    old = parse(["render", "RUN", "--seed-index", "1", "--steps", "20"])
    assert (old.seed_index, old.episode_length) == (1, 20)
    assert "--seed-index is deprecated" in capsys.readouterr().err


def test_spec_says_what_it_changed_in_the_preset(capsys):
    from agents.cli import build_parser, config_from_args

    args = build_parser().parse_args(["train", "--env", "swimmer", "--spec",
                                      "eventually[0,5](v > 0.5)"])
    config, _, _ = config_from_args(args)
    assert (config.spec_form, config.terminate_when_unsafe) == ("as-written", False)
    err = capsys.readouterr().err
    assert err.startswith("note: with --spec, semantics ('agm-unbounded',) (the preset's: "
                          "('sss',)); spec_form 'as-written' (the preset's: 'as-coded')")
    assert "terminate_when_unsafe False (the preset's: True)" in err
    assert "termination_value" not in err          # Swimmer has no gym check to end on
    assert "spec_margin 0.05 (the preset's: 0.0)" in err
    args = build_parser().parse_args(["train", "--env", "walker2d", "--spec",
                                      "eventually[0,5](vx > 0.5) and always[0,5](z > 0.9)"])
    assert config_from_args(args)[0].termination_value == "absorbing"
    err = capsys.readouterr().err
    for said in ("terminate_when_unsafe True (the preset's: False)",
                 "terminate_when_unsafe_from 50000 (the preset's: 0)",
                 "termination_value 'absorbing' (the preset's: 'zero')"):
        assert said in err
    assert "total_steps" not in err                # no time budget: the preset's count
    args = build_parser().parse_args(["train", "--env", "walker2d", "--spec",
                                      "eventually[0,5](vx > 0.5) and always[0,5](z > 0.9)",
                                      "--termination-value", "zero", "--semantics", "lse"])
    assert config_from_args(args)[0].termination_value == "zero"
    err = capsys.readouterr().err
    assert "termination_value" not in err and "semantics (" not in err   # given: not said
    args = build_parser().parse_args(["train", "--env", "hopper", "--spec",
                                      "eventually[0,5](v > 0.5)", "--spec-margin", "0"])
    assert config_from_args(args)[0].spec_margin == 0.0
    assert "spec_margin" not in capsys.readouterr().err
    args = build_parser().parse_args(["train", "--env", "walker2d", "--spec",
                                      "eventually[0,5](vx > 0.5)", "--time-budget-min", "30"])
    assert config_from_args(args)[0].total_steps == 1_000_000
    assert "total_steps 1000000 (the preset's: 150000)" in capsys.readouterr().err


def test_ctrl_c_in_compare_names_the_command_that_resumes_it(tmp_path, capsys, monkeypatch):
    """compare's resume needs the same flags again: the line it prints is the command as
    typed with --resume (and the run directory it chose)."""
    import shlex

    from agents.program import Trainer

    def interrupted(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(Trainer, "chunk", interrupted)
    argv = ["compare", "--env", "point", "--semantics", "sss", "--episodes", "2",
            "--checkpoint-every", "400", *SMALL]
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 130
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith("jaxstl compare: interrupted at env step 0 (no checkpoint yet); "
                           "resume with: jaxstl compare --env point")
    command = shlex.split(last.split("resume with: ", 1)[1])
    assert command[:len(argv) + 1] == ["jaxstl", *argv]
    run_dir = command[command.index("--run-dir") + 1]
    assert run_dir.startswith("runs/compare-point-") and "--resume-or-start" in command


def test_one_rollout_program_for_every_semantics_equals_one_per_semantics():
    """BestPolicies rolls out every semantics' actors in one program (the physics vmapped
    over the semantics): the same episodes and metrics as one program per semantics; and
    under classical semantics the run's own STL return is the classical robustness summed
    over the episode (both monitors read the same spec as written)."""
    from agents import sac
    from agents.config import config_from
    from agents.evaluate import rollout_program

    names = ("sss", "classical", "lse")
    config = config_from("quick", "point", semantics=",".join(names), hidden_sizes=(8, 8))
    nets = sac.make_networks(config, 1)
    actors = [jax.vmap(lambda k: sac.init(k, nets, 2, 1).actor_params)(
        jax.random.split(jax.random.PRNGKey(s), 2)) for s in range(len(names))]
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *actors)
    key = jax.random.PRNGKey(3)
    every, traces = rollout_program(config, names, 4, 30, over_seeds=True)(stacked, key)
    assert every["MoS"].shape == (3, 2, 4)
    for s, name in enumerate(names):
        alone, alone_traces = rollout_program(config, name, 4, 30, over_seeds=True)(actors[s],
                                                                                     key)
        for metric in alone:
            np.testing.assert_allclose(every[metric][s], alone[metric], rtol=1e-6, atol=1e-6,
                                       err_msg=f"{name} {metric}")
        np.testing.assert_allclose(traces["robustness"][s], alone_traces["robustness"],
                                   rtol=1e-6)
    classical = every["stl_return"][1]
    np.testing.assert_allclose(classical, every["MoS"][1] * every["length"][1], rtol=1e-5)
    assert not np.allclose(every["stl_return"][0], classical)   # sss scores otherwise
