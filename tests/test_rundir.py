"""The run directory under misuse and faults (``agents/rundir.py``): a run is never
clobbered, a resume needs something to resume, one process at a time, every output whole
(``policy/`` never absent, never half old and half new), no process-wide umask change, and
each damaged file reported in one line that names it. The kill-and-resume check is
``tests/test_faults.py``."""

import csv
import json
import os
import pathlib
import stat
import subprocess
import sys

import jax
import numpy as np
import pytest

from agents import checkpoints, metrics_log, policies, rundir
from agents.config import ConfigError, config_from
from agents.rundir import RunDirError
from jaxstl.atomic import write_json
from tests.toy_env import register_point

register_point()

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

TINY = dict(semantics="sss", seeds=1, total_steps=1200, learning_starts=400, log_every=400,
            num_envs=4, updates_per_step=1, hidden_sizes=(16, 16), batch_size=32,
            episode_length=30, buffer_size=2000, checkpoint_every=400, eval_every=400,
            eval_episodes=2)


TINY_BAND = config_from("quick", "point", **TINY).best_tie_band


@pytest.fixture(scope="module")
def tiny():
    from agents.train import prepare

    return prepare(config_from("quick", "point", **TINY))


@pytest.fixture(scope="module")
def finished(tiny, tmp_path_factory):
    """A finished tiny run (its directory is copied by the tests that damage it)."""
    from agents.train import train

    run = str(tmp_path_factory.mktemp("finished") / "run")
    train(tiny.config, run, progress=False, trainer=tiny)
    return run


def _copy(run: str, tmp_path) -> str:
    import shutil

    target = str(tmp_path / "copy")
    shutil.copytree(run, target, symlinks=True)
    return target


def _snapshot(run: str) -> dict:
    out = {}
    for parent, _, files in os.walk(run):
        for name in files:
            path = os.path.join(parent, name)
            with open(path, "rb") as fh:
                out[os.path.relpath(path, run)] = fh.read()
    return out


def _no_compile(monkeypatch):
    """Make any build of a trainer (the step before every compile) fail the test."""
    from agents import train as train_module

    def refuse(*_):
        raise AssertionError("a trainer was built (a compile would follow)")

    monkeypatch.setattr(train_module, "prepare", refuse)


# ---- refuse to clobber ------------------------------------------------------------------------
def test_train_refuses_a_directory_holding_a_run(finished, tmp_path, monkeypatch):
    from agents.train import train

    run = _copy(finished, tmp_path)
    before = _snapshot(run)
    _no_compile(monkeypatch)
    config = config_from("quick", "point", **{**TINY, "batch_size": 16})
    with pytest.raises(RunDirError, match="already holds a run.*--resume.*--run-dir"):
        train(config, run, progress=False)
    assert _snapshot(run) == before          # config, metrics, policies untouched


def test_cli_refuses_a_run_directory_before_compiling(finished, tmp_path, capsys,
                                                      monkeypatch):
    from agents.cli import main

    run = _copy(finished, tmp_path)
    before = _snapshot(run)
    _no_compile(monkeypatch)
    argv = ["train", "--env", "point", "--run-dir", run, "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and run in err[0] and "--resume" in err[0]
    assert _snapshot(run) == before


def test_resume_needs_a_run_and_a_checkpoint(tiny, tmp_path, monkeypatch):
    from agents.train import train

    _no_compile(monkeypatch)
    missing = str(tmp_path / "missing")
    with pytest.raises(RunDirError, match="holds no run to resume"):
        train(tiny.config, missing, resume=True, progress=False)
    assert not os.path.exists(missing)       # a refused run leaves no directory behind
    # a run killed before its first checkpoint: config.json, no checkpoint
    early = tmp_path / "early"
    early.mkdir()
    write_json(str(early / "config.json"), tiny.config.to_dict())
    with pytest.raises(RunDirError, match="no checkpoint to resume from.*--resume-or-start"):
        train(tiny.config, str(early), resume=True, progress=False)


def test_resume_or_start_starts_a_run_without_checkpoint_afresh(tiny, finished, tmp_path):
    from agents.train import train

    early = tmp_path / "early"
    early.mkdir()
    write_json(str(early / "config.json"), tiny.config.to_dict())
    (early / "metrics.csv").write_text("env_steps,semantics\n999999,sss\n")
    train(tiny.config, str(early), resume=True, start_if_new=True, progress=False,
          trainer=tiny)
    with open(early / "metrics.csv") as fh:
        assert [int(r["env_steps"]) for r in csv.DictReader(fh)] == [400, 800, 1200]
    ref = rundir.read_npz(os.path.join(finished, "policy", "params.npz"))
    got = rundir.read_npz(str(early / "policy" / "params.npz"))
    assert all(np.array_equal(ref[k], got[k]) for k in ref)
    # on an absent directory it simply starts
    train(tiny.config, str(tmp_path / "new"), resume=True, start_if_new=True,
          progress=False, trainer=tiny)
    assert (tmp_path / "new" / "policy" / "best" / "policy.json").is_file()


def test_the_python_api_checks_the_resumed_config(finished, tmp_path, monkeypatch):
    from agents.train import train

    _no_compile(monkeypatch)
    config = config_from("quick", "point", **{**TINY, "batch_size": 16})
    with pytest.raises(ConfigError, match="'batch_size' differs"):
        train(config, _copy(finished, tmp_path), resume=True, progress=False)


# ---- one process at a time --------------------------------------------------------------------
_HOLD = """
import sys, time
from agents.rundir import RunLock
lock = RunLock(sys.argv[1]).acquire()
print("locked", flush=True)
time.sleep(120)
"""


def test_a_second_process_is_refused_and_a_killed_one_leaves_no_stuck_lock(tiny, tmp_path,
                                                                          monkeypatch):
    from agents.train import train

    run = tmp_path / "run"
    run.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(run)], stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(RunDirError, match=f"in use by another training process "
                                              f"\\(pid {holder.pid}\\)"):
            train(tiny.config, str(run), progress=False, trainer=tiny)
        assert not (run / "config.json").exists()
    finally:
        holder.kill()
        holder.wait()
        holder.stdout.close()
    assert (run / ".lock").exists()          # SIGKILL: the file stays, the lock does not
    with rundir.RunLock(str(run)):
        # in one process, a second open file of the same lock is refused as well
        with pytest.raises(RunDirError, match="in use"):
            rundir.RunLock(str(run)).acquire()
    assert not (run / ".lock").exists()


# ---- atomic outputs ---------------------------------------------------------------------------
def test_policy_is_never_absent_nor_half_written(tiny, finished, tmp_path, monkeypatch):
    """At every rename of a policy write, ``policy/`` and ``policy/best/`` hold a complete
    version; a write that fails half-way leaves the old version in place and nothing
    stranded after the next write."""
    run = _copy(finished, tmp_path)
    runs = tiny.init()
    old_last = rundir.read_npz(os.path.join(run, "policy", "params.npz"))
    seen = []
    real_replace = os.replace

    def checking_replace(src, dst):
        for sub in ((), ("best",)):
            meta = os.path.join(run, "policy", *sub, "policy.json")
            params = os.path.join(run, "policy", *sub, "params.npz")
            assert os.path.isfile(meta) and os.path.isfile(params), (src, dst)
            rundir.read_npz(params)
        seen.append(os.path.basename(dst))
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", checking_replace)
    policies.save_policy(run, tiny, runs, 1200)
    assert "policy" in seen                  # the link swap was one of the checked renames
    monkeypatch.setattr(os, "replace", real_replace)
    assert os.path.islink(os.path.join(run, "policy"))
    new_last = rundir.read_npz(os.path.join(run, "policy", "params.npz"))
    assert any(not np.array_equal(old_last[k], new_last[k]) for k in old_last)

    # a failure inside the best policy's write: the old version stays whole
    def failing(directory, *args):
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(policies, "_write_actors", failing)
    with pytest.raises(OSError, match="disk full"):
        policies.write_policy(run, tiny, [runs[0].learner.actor_params], {"env_steps": 1}, best=True)
    monkeypatch.undo()
    from agents.policies import load_policy

    load_policy(run, "last"), load_policy(run, "best")
    assert rundir.clean_stranded(run)        # the failed write's version directory
    assert sorted(n for n in os.listdir(run) if n.startswith("policy")) == \
        ["policy", os.path.basename(os.path.realpath(os.path.join(run, "policy")))]


def test_a_reader_racing_the_publisher_sees_whole_versions(tiny, finished, tmp_path):
    """``jaxstl evaluate`` or ``load_controller`` reading a run that is still training: over
    1000 publishes (last and best in turn), every read gets both files of one version (no
    mix of version N's policy.json with N+1's params.npz) and none fails."""
    import threading

    from agents.policies import load_policy

    run = _copy(finished, tmp_path)
    _, _, params = load_policy(run, "last")
    template = params["sss"][0]

    def actors(k):   # every leaf of version k holds k, and its policy.json says k
        return [jax.tree.map(lambda x: np.full((1,) + x.shape, k, np.float32), template)]

    for best in (False, True):   # version 0 of both, in the same marking
        policies.write_policy(run, tiny, actors(0), {"env_steps": 0}, best=best)
    publishes, done = 1000, threading.Event()
    failures = []

    def publish():
        try:
            for k in range(1, publishes + 1):
                policies.write_policy(run, tiny, actors(k), {"env_steps": k}, best=k % 2 == 0)
        except BaseException as err:   # noqa: BLE001  (reported by the test below)
            failures.append(err)
        finally:
            done.set()

    writer = threading.Thread(target=publish)
    writer.start()
    reads, errors, mixed = 0, [], 0
    while not done.is_set() or reads < 20:
        which = ("last", "best")[reads % 2]
        try:
            _, meta, got = load_policy(run, which)
        except Exception as err:   # noqa: BLE001  (counted: the test wants none)
            errors.append(repr(err))
        else:
            values = {float(v) for leaf in jax.tree.leaves(got["sss"][0])
                      for v in np.unique(np.asarray(leaf))}
            mixed += values != {float(meta["env_steps"])}
        reads += 1
    writer.join()
    assert not failures, failures
    assert (errors, mixed) == ([], 0), (errors[:3], mixed, reads)
    assert load_policy(run, "last")[1]["env_steps"] == publishes - 1
    assert load_policy(run, "best")[1]["env_steps"] == publishes
    assert sorted(n for n in os.listdir(run) if n.startswith("policy")) == \
        ["policy", os.path.basename(os.path.realpath(os.path.join(run, "policy")))]


def test_a_write_that_cannot_open_leaks_no_descriptor_nor_file(tmp_path):
    # os.fdopen refusing the mode used to leave the descriptor open and the file behind
    from jaxstl.atomic import atomic_write

    before = len(os.listdir("/proc/self/fd"))
    for _ in range(5):
        with pytest.raises(ValueError):
            with atomic_write(tmp_path / "x.json", "wz") as fh:   # not a mode
                fh.write("never")
    assert len(os.listdir("/proc/self/fd")) == before and os.listdir(tmp_path) == []


def test_training_closes_its_writers_however_it_ends(tiny, tmp_path, monkeypatch):
    """The checkpoint manager and the TensorBoard writer are closed when the run fails
    after they opened (here: the first chunk raises), not only at a clean finish; a new
    run's compile comes before either opens (it compiles before the replay buffers exist),
    so a failing compile leaves none open and writes no metrics."""
    import orbax.checkpoint as ocp

    from agents.train import train

    closed = []
    real_close = ocp.CheckpointManager.close
    monkeypatch.setattr(ocp.CheckpointManager, "close",
                        lambda self: (closed.append("checkpoints"), real_close(self)))
    real_log_close = metrics_log.MetricsLog.close
    monkeypatch.setattr(metrics_log.MetricsLog, "close",
                        lambda self: (closed.append("metrics"), real_log_close(self)))

    def failing(*args, **kwargs):
        raise RuntimeError("fails (simulated)")

    for step, opened in (("compile", []), ("chunk", ["checkpoints", "metrics"])):
        closed.clear()
        with monkeypatch.context() as patch:
            patch.setattr(tiny, step, failing)
            with pytest.raises(RuntimeError, match="simulated"):
                train(tiny.config, str(tmp_path / step), progress=False, trainer=tiny)
        assert sorted(closed) == opened, step
        assert os.path.exists(tmp_path / step / "metrics.csv") == bool(opened), step


def test_cleanup_leaves_a_live_writers_temporary_files(tmp_path):
    """A trainer's cleanup of stranded files must not delete the file a concurrent
    ``jaxstl evaluate`` (a live process) is writing; a dead writer's file goes."""
    import subprocess

    from jaxstl.atomic import atomic_write, temporary_name

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    stranded = tmp_path / temporary_name("evaluation.csv", "0a1b", ".csv").replace(
        f".{os.getpid()}-", f".{int(dead.stdout)}-")
    stranded.write_text("half")
    old_style = tmp_path / ".table.md.00ff00ff.tmp.md"   # named before writers had pids
    old_style.write_text("half")
    with atomic_write(tmp_path / "evaluation.csv") as fh:
        fh.write("semantics,seed\n")
        removed = rundir.clean_stranded(str(tmp_path))
        assert sorted(removed) == sorted([stranded.name, old_style.name])
    assert (tmp_path / "evaluation.csv").read_text() == "semantics,seed\n"


def test_a_plain_policy_directory_of_an_older_run_is_upgraded(tiny, finished, tmp_path):
    import shutil

    run = _copy(finished, tmp_path)
    live = os.path.realpath(os.path.join(run, "policy"))
    os.unlink(os.path.join(run, "policy"))
    shutil.move(live, os.path.join(run, "policy"))   # as runs were written before the link
    policies.save_policy(run, tiny, tiny.init(), 1200)
    assert os.path.islink(os.path.join(run, "policy"))
    assert os.path.isfile(os.path.join(run, "policy", "best", "params.npz"))
    assert sorted(n for n in os.listdir(run) if n.startswith("policy")) == \
        ["policy", os.path.basename(os.path.realpath(os.path.join(run, "policy")))]


def test_atomic_write_leaves_the_umask_alone(tmp_path, monkeypatch):
    from jaxstl.atomic import atomic_write

    current = os.umask(0o022)
    os.umask(current)

    def forbidden(*_):
        raise AssertionError("os.umask changes the umask of every thread")

    monkeypatch.setattr(os, "umask", forbidden)
    with atomic_write(tmp_path / "out.json") as fh:
        fh.write("{}")
    mode = stat.S_IMODE(os.stat(tmp_path / "out.json").st_mode)
    assert mode == 0o666 & ~current
    assert os.listdir(tmp_path) == ["out.json"]


def test_metrics_are_rewritten_whole(tmp_path):
    log = metrics_log.MetricsLog(str(tmp_path), 0)
    for steps in (400, 800):
        log.write({"env_steps": steps, "semantics": "sss", "seed": 0, "stl_return": 1.0})
        log.flush()
    log.close()
    # a resume at 400 keeps exactly the rows up to it
    log = metrics_log.MetricsLog(str(tmp_path), 400)
    log.close()
    rows = metrics_log.read_metric_rows(str(tmp_path / "metrics.csv"))
    assert [r["env_steps"] for r in rows] == ["400"]
    assert [n for n in os.listdir(tmp_path) if n.startswith(".")] == []


# ---- damaged files: one line naming the file --------------------------------------------------
def _damage_config(run):
    with open(os.path.join(run, "config.json"), "w") as fh:
        fh.write('{"env": "point", ')


def _unknown_key(run):
    path = os.path.join(run, "config.json")
    values = json.loads(pathlib.Path(path).read_text())
    values["learning_rate"] = 1e-3
    write_json(path, values)


def _damage_policy_json(run):
    with open(os.path.join(run, "policy", "policy.json"), "w") as fh:
        fh.write("not json")


def _truncate_params(run):
    path = os.path.join(run, "policy", "params.npz")
    data = pathlib.Path(path).read_bytes()
    os.unlink(path)              # a hard link may share it with another version
    with open(path, "wb") as fh:
        fh.write(data[: len(data) // 2])


@pytest.mark.parametrize("damage, culprit, words", [
    (_damage_config, "config.json", "not valid JSON"),
    (_unknown_key, "config.json", "unknown config field 'learning_rate'"),
    (_damage_policy_json, os.path.join("policy", "policy.json"), "not valid JSON"),
    (_truncate_params, os.path.join("policy", "params.npz"), "damaged or truncated"),
])
def test_evaluate_names_the_damaged_file(finished, tmp_path, capsys, damage, culprit, words):
    from agents.cli import main

    run = _copy(finished, tmp_path)
    damage(run)
    assert main(["evaluate", run, "--episodes", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert os.path.join(run, culprit) in err[0] and words in err[0]


def test_resume_names_a_damaged_metrics_file(tiny, finished, tmp_path):
    from agents.train import train

    run = _copy(finished, tmp_path)
    path = os.path.join(run, "metrics.csv")
    text = pathlib.Path(path).read_text().splitlines()
    with open(path, "w") as fh:
        fh.write("\n".join(text[:2] + ["4x0,sss"]) + "\n")
    with pytest.raises(RunDirError, match="metrics.csv, line 3: env_steps '4x0'"):
        train(tiny.config.replace(total_steps=1600), run, resume=True, progress=False,
              trainer=tiny)


def test_resume_names_a_damaged_checkpoint(tiny, finished, tmp_path):
    from agents.train import train

    run = _copy(finished, tmp_path)
    latest = os.path.join(run, "checkpoints", str(rundir.latest_checkpoint(run)))
    damaged = 0
    for parent, _, files in os.walk(os.path.join(latest, "state")):
        for name in files:
            with open(os.path.join(parent, name), "wb") as fh:
                fh.write(b"\0garbage")
            damaged += 1
    assert damaged
    with pytest.raises(RunDirError, match=f"checkpoint {latest} cannot be read.*delete"):
        train(tiny.config.replace(total_steps=1600), run, resume=True, progress=False,
              trainer=tiny)


def test_best_policies_resume_from_the_checkpoint_not_from_disk(tiny, finished, tmp_path):
    """A best policy written after the latest checkpoint (the run was killed between the
    two) is not what the resumed run continues from: its choices come from the
    checkpoint."""
    from agents.best import BestPolicies
    from agents.train import train

    run = _copy(finished, tmp_path)
    meta_path = os.path.join(run, "policy", "best", "policy.json")
    meta = json.loads(pathlib.Path(meta_path).read_text())
    # pretend a later, better choice was written after the checkpoint
    fake = {k: dict(v, result={"MoS": 99.0, "SAT": 1.0, "DC": 0.0}, env_steps=99_999)
            for k, v in meta["chosen"].items()}
    write_json(meta_path, dict(meta, chosen=fake))
    best = BestPolicies(tiny, run)
    manager = checkpoints.checkpointer(run)
    abstract = [r.learner.actor_params for r in tiny.abstract_runs()]
    _, host, params = checkpoints.restore(manager, tiny, abstract)
    best.restore(host["best"], jax.device_get(params))
    assert best.best[0][0][1] == meta["chosen"]["sss/seed0"]["env_steps"]
    assert best.best[0][0][2] == meta["chosen"]["sss/seed0"]["result"]
    # and the resumed run writes the checkpoint's choice back
    train(tiny.config.replace(total_steps=1600), run, resume=True, progress=False,
          trainer=tiny)
    chosen = json.loads(pathlib.Path(meta_path).read_text())["chosen"]["sss/seed0"]
    assert chosen["env_steps"] != 99_999 and chosen["result"]["MoS"] != 99.0


def test_best_policy_records_the_steps_it_was_chosen_at(finished):
    meta = json.loads(pathlib.Path(finished, "policy", "best", "policy.json").read_text())
    chosen = meta["chosen"]["sss/seed0"]["env_steps"]
    assert meta["env_steps"] == chosen
    last = json.loads(pathlib.Path(finished, "policy", "policy.json").read_text())
    assert last["env_steps"] == 1200
    rows = metrics_log.read_metric_rows(os.path.join(finished, "metrics.csv"))
    from tests.reference import best_evaluation

    evaluated = [r for r in rows if r["eval_MoS"]]
    evaluations = [{k: float(r["eval_" + k]) for k in ("SAT", "MoS", "DC")} for r in evaluated]
    assert int(evaluated[best_evaluation(evaluations, TINY_BAND)]["env_steps"]) == chosen


# ---- what a run shows -------------------------------------------------------------------------
TINY_ARGS = ["--env", "point", "--preset", "quick", "--semantics", "sss", "--steps", "1200",
             "--learning-starts", "400", "--log-every", "400", "--num-envs", "4",
             "--updates-per-step", "1", "--hidden-sizes", "16,16", "--batch-size", "32",
             "--episode-length", "30", "--buffer-size", "2000", "--checkpoint-every", "400",
             "--eval-every", "400", "--eval-episodes", "2"]


def test_training_off_a_terminal_prints_a_line_per_log_point_and_plots(tmp_path, capsys):
    """Under nohup or a batch job (stdout not a terminal) each log point is one plain line
    with the evaluation; the compile phase is announced; `jaxstl plot` draws the run."""
    from agents.cli import main

    run = str(tmp_path / "run")
    assert main(["train", *TINY_ARGS, "--run-dir", run]) == 0
    captured = capsys.readouterr()
    lines = [l for l in captured.out.splitlines() if l.startswith("steps ")]
    assert [l.split()[1] for l in lines] == ["400/1,200", "800/1,200", "1,200/1,200"]
    assert "steps/s" in lines[1] and "sss: STL return" in lines[1] and "eval SAT" in lines[1]
    # one compile before the first chunk (warm-up and training are one program), said once
    assert captured.err.count("compiling the training program") == 1
    assert "compiled it in" in captured.err
    out = str(tmp_path / "curves.png")
    assert main(["plot", run, run, "--label", "a", "--label", "b", "--out", out]) == 0
    # the curves are drawn, in matplotlib's second colour (label b, drawn over a's, which
    # are the same run's), and both labels are in the legend
    from PIL import Image

    with Image.open(out) as png:
        pixels = np.asarray(png.convert("RGB"), np.int32)
    assert pixels.shape[0] > 500 and pixels.shape[1] > 1000

    def drawn(hex_colour):
        rgb = np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)])
        return int((np.abs(pixels - rgb).sum(-1) < 60).sum())

    assert drawn("#ff7f0e") > 100 and drawn("#1f77b4") > 10
    assert main(["plot", run, "--out", str(tmp_path / "x.txt")]) == 2
    assert ".png, .svg or .pdf" in capsys.readouterr().err
    assert not (tmp_path / "x.txt").exists()


def test_the_writers_temporary_names_are_recognised(tmp_path):
    """What the stranded-file checks look for is what atomic_write really creates."""
    from jaxstl.atomic import atomic_write, is_temporary

    with atomic_write(tmp_path / "table.md") as fh:
        fh.write("x")
        during = os.listdir(tmp_path)
    assert len(during) == 1 and is_temporary(during[0]) and not is_temporary("table.md")
    assert os.listdir(tmp_path) == ["table.md"]


def test_evaluation_draws_from_a_stream_of_its_own(finished, monkeypatch):
    """`evaluate --seed 0` must not replay the stream seed 0's training started from."""
    from agents import evaluate as ev

    seen = []

    class Stop(Exception):
        pass

    def capture(config, semantics, actor, episodes, key, *a, **k):
        seen.append(np.asarray(key))   # a raw uint32 key, as PRNGKey makes
        raise Stop

    monkeypatch.setattr(ev, "rollout", capture)
    with pytest.raises(Stop):
        ev.evaluate(finished, episodes=2, seed=0)
    training_root = np.asarray(jax.random.PRNGKey(0))
    assert not np.array_equal(seen[0], training_root)
    assert np.array_equal(seen[0], np.asarray(jax.random.fold_in(jax.random.PRNGKey(0),
                                                                 ev.EVAL_STREAM)))


# ---- a spec of your own --------------------------------------------------------------------
@pytest.mark.parametrize("extra, words", [
    (["--spec", "eventually[0,3](w > 0.2)"], "the spec reads 'w', which point does not have; "
                                            "its signals are: x, v, u"),
    (["--spec", "eventually[0,3](v > 0.2"], "expected"),
    (["--spec", "always[2,5](abs(x) < 1.5)"], "infinite right after a reset"),
    (["--spec", "eventually[0,3](v > 0.2)", "--spec-form", "as-coded"],
     "a spec of your own (--spec) is trained as written"),
    (["--spec", "eventually[0,3](v > 0.2)", "--safety", "always[0,5](y < 1)"],
     "the safety reads 'y'"),
])
def test_a_bad_spec_is_refused_before_anything_is_written(tmp_path, capsys, monkeypatch,
                                                          extra, words):
    from agents.cli import main

    monkeypatch.chdir(tmp_path)
    run = str(tmp_path / "run")
    assert main(["train", *TINY_ARGS, "--run-dir", run, *extra]) == 2
    err = capsys.readouterr().err
    assert words in err, err
    assert err.startswith("jaxstl train: error: ")
    assert not os.path.exists(run) and not (tmp_path / "runs").exists()


def test_a_run_on_its_own_spec_records_it_and_is_scored_on_it(tmp_path, capsys):
    from agents.cli import main

    run = str(tmp_path / "run")
    spec = "eventually[0,3](v > 0.1) and always[0,5]((abs(x) < 1) and (u < 0.9))"
    assert main(["train", *TINY_ARGS, "--run-dir", run, "--spec", spec, "--no-progress"]) == 0
    config = json.loads(pathlib.Path(run, "config.json").read_text())
    assert config["spec"] == spec and config["spec_form"] == "as-written"
    capsys.readouterr()
    assert main(["evaluate", run, "--episodes", "3"]) == 0
    out = capsys.readouterr().out
    summary = json.loads(pathlib.Path(run, "eval-last", "evaluation.json").read_text())
    assert summary["spec"] == spec
    assert summary["safety"] == "(always[0,5] ((abs(x) < 1.0) and (u < 0.9)))"
    assert "scored on" in out
    # scored on another spec, which is checked first
    assert main(["evaluate", run, "--episodes", "3", "--spec", "always[0,5](abs(x) < 0.5)",
                 "--out", str(tmp_path / "other")]) == 0
    other = json.loads(pathlib.Path(tmp_path / "other" / "evaluation.json").read_text())
    assert other["spec"] == "always[0,5](abs(x) < 0.5)"
    assert other["safety"] == "(always[0,5] (abs(x) < 0.5))"
    assert main(["evaluate", run, "--spec", "always[0,5](q < 1)"]) == 2
    assert "'q'" in capsys.readouterr().err
    # a resume with another spec is refused, naming the field
    assert main(["train", *TINY_ARGS, "--run-dir", run, "--resume", "--spec",
                 "eventually[0,3](v > 0.3)"]) == 2
    assert "'spec' differs" in capsys.readouterr().err


def test_jaxstl_envs_lists_the_benchmarks_and_one_envs_signals(capsys):
    from agents.cli import main
    from envs.specs import ENV_SPECS

    assert main(["envs"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in ENV_SPECS) and ENV_SPECS["hopper"].spec in out
    assert main(["envs", "walker2d"]) == 0
    out = capsys.readouterr().out
    assert "6 actions" in out and "torso height above the floor (m)" in out
    assert all(f"    {s} " in out for s in ENV_SPECS["walker2d"].signal_doc)
    assert main(["envs", "nope"]) == 2
    assert "unknown env 'nope'" in capsys.readouterr().err


def test_load_controller_acts_like_the_saved_actor(finished):
    from agents import load_controller, sac
    from agents.policies import load_policy

    act = load_controller(finished, which="best", semantics="sss", seed=0)
    config, meta, params = load_policy(finished, "best")
    obs = np.array([[0.3, -0.2], [1.0, 0.5], [-0.7, 0.0]], np.float32)
    got = np.asarray(act(obs))
    assert got.shape == (3, 1) and np.all(np.abs(got) <= 1)
    # the mean action of the stored parameters, computed by hand: tanh of the actor's mean
    nets = sac.make_networks(config, meta["action_size"])
    mean, _ = nets.actor.apply(params["sss"][0], obs)
    np.testing.assert_allclose(got, np.tanh(np.asarray(mean)), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(np.asarray(act(obs[0])), got[0], rtol=1e-6, atol=1e-6)
    sample = load_controller(finished, deterministic=False)
    a, b = sample(obs, jax.random.PRNGKey(1)), sample(obs, jax.random.PRNGKey(2))
    assert not np.allclose(a, b) and np.all(np.abs(np.asarray(a)) <= 1)
    with pytest.raises(ValueError, match="no 'lse' policy; it has sss"):
        load_controller(finished, semantics="lse")
    with pytest.raises(ValueError, match="no seed 3"):
        load_controller(finished, seed=3)


def test_the_best_policy_is_chosen_on_common_random_numbers(tiny):
    """Every evaluation during training rolls out the same episodes: the same actor
    evaluated at two log points scores the same, so that the best policy is the best actor,
    not the luckiest draw of 10 episodes (issue 33); and they are not the episodes that
    ``jaxstl evaluate`` scores the choice on."""
    from agents.best import BestPolicies
    from agents.evaluate import evaluation_key, selection_key

    best = BestPolicies(tiny, None)
    runs = tiny.init()
    first = best.evaluate(runs, 400)
    assert best.evaluate(runs, 800) == first and best.evaluate(runs, 1200) == first
    assert not np.array_equal(np.asarray(selection_key(tiny.config.seed)),
                              np.asarray(evaluation_key(tiny.config.seed)))


def test_a_second_controller_compiles_nothing(tiny, finished, tmp_path):
    """load_controller passes the parameters to one program per network: loading the other
    policy (or another run of the same networks) and acting compiles nothing new; a run
    that kept no best policy gives its last one by default."""
    import shutil

    from agents import load_controller
    from agents.controller import _acting

    from agents.policies import load_policy

    obs = np.full((4, 2), 0.3, np.float32)
    best = load_controller(finished)
    best(obs)
    program = best.func
    compiled = program._cache_size()
    # another run of the same networks, whose last actor differs
    run = _copy(finished, tmp_path)
    _, _, params = load_policy(run, "last")
    other = [jax.tree.map(lambda x: 1.5 * np.asarray(x)[None], params["sss"][0])]
    policies.write_policy(run, tiny, other, {"env_steps": 1200})
    last = load_controller(run, which="last")
    assert last.func is program
    assert not np.allclose(np.asarray(last(obs)), np.asarray(best(obs)))
    assert program._cache_size() == compiled
    # a run without policy/best/ (eval_every = 0): the default is its last policy
    version = os.path.realpath(os.path.join(run, "policy"))
    shutil.rmtree(os.path.join(version, "best"))
    np.testing.assert_array_equal(np.asarray(load_controller(run)(obs)), np.asarray(last(obs)))
    with pytest.raises(FileNotFoundError, match="no best policy"):
        load_controller(run, which="best")
    assert _acting.cache_info().currsize >= 1


@pytest.mark.slow
def test_your_own_env_trains_from_the_command_line(tmp_path, capsys, monkeypatch):
    """examples/custom_env.py: Brax's inverted pendulum (MJX) with a spec of its own, named
    on the command line as module:function, trained with a tiny budget, then evaluated
    (the evaluation imports it again from config.json's env)."""
    from agents.cli import main

    monkeypatch.syspath_prepend(ROOT)
    run = str(tmp_path / "pendulum")
    args = [a if a != "point" else "examples.custom_env:pendulum" for a in TINY_ARGS]
    assert main(["train", *args, "--run-dir", run]) == 0
    config = json.loads(pathlib.Path(run, "config.json").read_text())
    assert config["env"] == "examples.custom_env:pendulum"
    capsys.readouterr()
    assert main(["evaluate", run, "--episodes", "2"]) == 0
    summary = json.loads(pathlib.Path(run, "eval-last", "evaluation.json").read_text())
    from examples.custom_env import SPEC

    assert summary["spec"] == SPEC and summary["safety"] == "(always[0,10] (abs(theta) < 0.2))"
    assert summary["results"]["sss/seed0"]["SAT"]["mean"] is not None
    # a module or function that is not there is one clear line, before anything is built
    assert main(["train", "--env", "examples.custom_env:nothing", "--run-dir",
                 str(tmp_path / "x")]) == 2
    assert "has no function 'nothing'" in capsys.readouterr().err
    assert main(["train", "--env", "no_such_module:f", "--run-dir", str(tmp_path / "y")]) == 2
    assert "cannot import 'no_such_module'" in capsys.readouterr().err
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


# ---- what the command line says when a run stops -------------------------------------------
def _interrupt_at_chunk(monkeypatch, number: int) -> None:
    """Make the ``number``-th training chunk of any trainer raise KeyboardInterrupt."""
    from agents.program import Trainer

    real_chunk, calls = Trainer.chunk, []

    def chunk(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == number:
            raise KeyboardInterrupt
        return real_chunk(self, *args, **kwargs)

    monkeypatch.setattr(Trainer, "chunk", chunk)


def test_ctrl_c_names_the_step_and_the_resume_command(tmp_path, capsys, monkeypatch):
    from agents.cli import main

    run = str(tmp_path / "run")
    _interrupt_at_chunk(monkeypatch, 3)    # after the checkpoint at 800 steps
    assert main(["train", *TINY_ARGS, "--run-dir", run, "--no-progress"]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == (f"jaxstl train: interrupted at env step 800 (the latest checkpoint is "
                       f"at 800); resume with: jaxstl train --resume --run-dir {run}")
    assert "Traceback" not in "\n".join(err)
    monkeypatch.undo()
    assert main(["train", "--resume", "--run-dir", run, "--no-progress"]) == 0
    # before any checkpoint: the same command starts it again
    other = str(tmp_path / "other")
    _interrupt_at_chunk(monkeypatch, 1)
    assert main(["train", *TINY_ARGS, "--run-dir", other, "--no-progress"]) == 130
    assert capsys.readouterr().err.strip().splitlines()[-1].endswith(
        f"(no checkpoint yet); resume with: jaxstl train --resume-or-start --run-dir {other}")


def test_only_the_users_input_is_a_one_line_error(tmp_path, capsys, monkeypatch):
    """An internal failure after the checks (here: a KeyError inside evaluate's rollout)
    keeps its traceback instead of printing ``error: 'safety'``; a full disk is one line."""
    import agents.evaluate as evaluate_module
    from agents.cli import main

    run = os.path.join(ROOT, "results", "satisfy", "hopper")

    def broken(*args, **kwargs):
        raise KeyError("safety")

    monkeypatch.setattr(evaluate_module, "rollout", broken)
    with pytest.raises(KeyError, match="safety"):
        main(["evaluate", run, "--episodes", "2", "--out", str(tmp_path / "ev")])

    def disk_full(*args, **kwargs):
        raise OSError(28, "No space left on device", str(tmp_path / "ev"))

    monkeypatch.setattr(evaluate_module, "rollout", disk_full)
    assert main(["evaluate", run, "--episodes", "2", "--out", str(tmp_path / "ev")]) == 1
    assert capsys.readouterr().err.strip() == (
        f"jaxstl evaluate: error: [Errno 28] No space left on device: '{tmp_path / 'ev'}'")
    # the input's own mistakes stay one line, before anything is built
    assert main(["evaluate", run, "--spec", "always[0,5](q < 1)"]) == 2
    assert "'q'" in capsys.readouterr().err
