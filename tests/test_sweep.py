"""``jaxstl sweep`` (agents/sweep.py) on a real local Ray cluster: a grid of tiny point-mass
cells, one of whose workers is SIGKILLed mid-cell (Ray retries it, the cell resumes, and its
metrics.csv equals an uninterrupted run's but for the clocks), one env refused on its spec
while the others finish, and a second sweep, on a Ray cluster started apart and joined by
--address, that starts only the cell the first did not have."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from agents.cli import _cell_flags
from agents.config import ConfigError
from agents.sweep import parse_seeds, plain_line, read_cell, run_cell

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV = {**os.environ, "PYTHONPATH": ROOT}
POINT, NO_X = "tests.toy_env:point", "tests.toy_env:point_without_position"
# the cells: two semantics, 12k env steps, a checkpoint every 2k (the kill comes between)
CELL_FLAGS = ["--spec", "eventually[0,3](v > 0.2) and always[0,5](abs(x) < 1.5)",
              "--semantics", "sss,classical", "--steps", "12000", "--learning-starts", "400",
              "--log-every", "200", "--checkpoint-every", "2000", "--eval-every", "2000",
              "--eval-episodes", "2", "--episodes", "3", "--hidden-sizes", "32,32",
              "--batch-size", "32", "--episode-length", "50", "--buffer-size", "5000"]
CLOCKS = ("steps_per_s", "wall_s")
# Ray's command line, beside this interpreter (a PATH without it still runs the test)
RAY = os.path.join(os.path.dirname(sys.executable), "ray")


def _jaxstl(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "agents", *args], cwd=ROOT, env=ENV,
                          capture_output=True, text=True, **kwargs)


def _json(path):
    with open(path) as fh:
        return json.load(fh)


def _text(path):
    with open(path) as fh:
        return fh.read()


def _metrics(path):
    with open(path, newline="") as fh:
        return [{k: v for k, v in row.items() if k not in CLOCKS} for row in csv.DictReader(fh)]


def test_seeds_are_read_as_ranges_and_lists_and_bad_ones_are_named():
    assert parse_seeds("1-3") == (1, 2, 3)
    assert parse_seeds("0,2,5") == (0, 2, 5)
    assert parse_seeds("0-2,7,1") == (0, 1, 2, 7)
    for bad in ("", "3-1", "-1", "a", "1,,2", "1.5"):
        with pytest.raises(ConfigError, match="--seeds"):
            parse_seeds(bad)


@pytest.mark.parametrize("flags, says", [
    (["--env", POINT, "--seeds", "0", "--run-dir", "{tmp}", "--no-such-flag"],
     "unrecognized arguments: --no-such-flag"),
    (["--env", POINT, "--seeds", "0", "--run-dir", "{tmp}", "--seed", "3"],
     "--seed is set by the sweep"),
    (["--env", POINT, "--seeds", "0", "--run-dir", "{tmp}", "--steps", "many"],
     "cannot read 'many'"),
    (["--env", POINT, "--seeds", "x", "--run-dir", "{tmp}"], "--seeds 'x'"),
    (["--env", POINT, "--seeds", "0"], "--run-dir is required"),
    (["--seeds", "0", "--run-dir", "{tmp}"], "--env (or --xml) is required"),
    (["--status", "{tmp}"], "holds no sweep"),
])
def test_bad_sweeps_are_refused_in_one_line_before_ray_starts(tmp_path, flags, says):
    run_dir = str(tmp_path / "grid")
    proc = _jaxstl("sweep", *[f.replace("{tmp}", run_dir) for f in flags], timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip() and "warp" not in line]
    assert says in lines[-1], proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "grid").exists() or not os.listdir(run_dir)


# the config fields CELL_FLAGS set, parsed as the command line parses them for the checks
CELL_FIELDS = _cell_flags(CELL_FLAGS)[1]


def test_a_cell_started_under_other_settings_is_named_with_each_setting(tmp_path):
    """A preset changed since a cell started (here gamma, by a flag the grid no longer
    gives): the sweep names each setting, the cell's and today's; a cell not started, one
    that matches and a damaged one name none."""
    from agents.config import SEMANTICS_NAMES, config_from
    from agents.sweep import config_drift

    spec = "eventually[0,3](v > 0.2) and always[0,5](abs(x) < 1.5)"
    cell = tmp_path / "point-seed1"
    cell.mkdir()
    assert config_drift(str(cell), POINT, 1, "crossq", {"spec": spec}) == []   # not started
    started = config_from("crossq", POINT, spec=spec, seed=1, gamma=0.9,   # (compare's: all)
                          semantics=tuple(SEMANTICS_NAMES))
    (cell / "config.json").write_text(json.dumps(started.to_dict()))
    assert config_drift(str(cell), POINT, 1, "crossq", {"spec": spec}) == [
        "gamma: 0.9 in the cell, 0.99 now"]
    assert config_drift(str(cell), POINT, 1, "crossq", {"spec": spec, "gamma": 0.9}) == []
    (cell / "config.json").write_text("{")
    assert config_drift(str(cell), POINT, 1, "crossq", {"spec": spec}) == []


def test_env_checks_in_a_child_process_answer_as_in_this_one(monkeypatch, tmp_path):
    """EnvChecks runs check_envs in a child process (the sweep's own process never starts
    JAX): its answer, the bytes a cell needs and compare's message for the refused env, is
    check_envs' here; an env importable only through this process's sys.path is found."""
    from agents.sweep import EnvChecks, check_envs

    (tmp_path / "elsewhere_env.py").write_text(
        "from tests.toy_env import point\n\ndef make():\n    return point()\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    envs = [POINT, NO_X, "elsewhere_env:make"]
    checks = EnvChecks(envs, "crossq", CELL_FIELDS)
    try:
        memory, refused = checks.result()
    finally:
        checks.stop()
    assert (memory, refused) == check_envs(envs, "crossq", CELL_FIELDS)
    assert set(memory) == {POINT, "elsewhere_env:make"} and memory[POINT] > 0
    assert set(refused) == {NO_X} and "the spec reads 'x'" in refused[NO_X]


def test_env_checks_that_crash_say_why_and_leave_no_process(monkeypatch, tmp_path):
    """A check that fails on a bug (not the user's input) raises with the child's traceback;
    stop() ends a child nobody waits for."""
    from agents.sweep import EnvChecks

    (tmp_path / "broken_env.py").write_text(
        "def make():\n    raise RuntimeError('broken factory')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    checks = EnvChecks(["broken_env:make"], "crossq", CELL_FIELDS)
    with pytest.raises(RuntimeError, match="exit status 1(.|\\n)*broken factory"):
        checks.result()
    checks.stop()
    waiting = EnvChecks([POINT], "crossq", CELL_FIELDS)
    waiting.stop()
    assert waiting.proc.returncode is not None


def test_a_cell_stopped_by_its_input_is_failed_with_its_message_not_retried(tmp_path):
    """run_cell itself (no Ray): compare's exit status 2 is a failed cell with compare's
    one line; nothing is raised, so Ray would not retry it."""
    cell_dir = str(tmp_path / "cell")
    record = run_cell(cell_dir, ["--env", NO_X, "--seed", "0", *CELL_FLAGS], 1, ROOT)
    assert record["state"] == "failed" and record["returncode"] == 2
    assert "the spec reads 'x'" in record["error"] and "v, u" in record["error"]
    assert _json((os.path.join(cell_dir, "cell.json")))["state"] == "failed"
    row = read_cell(str(tmp_path), "cell")
    assert row["state"] == "failed" and "the spec reads 'x'" in plain_line(row)


def test_a_cell_killed_by_a_signal_raises_what_ray_retries_and_its_status_says_so(tmp_path):
    """run_cell (no Ray) whose process the OOM killer (here: a SIGKILL) takes: CellCrashed,
    the exception the sweep's tasks are retried on; cell.json says crashed."""
    import threading

    from agents.sweep import CellCrashed

    cell_dir = str(tmp_path / "cell")
    raised = []

    def run():
        try:
            run_cell(cell_dir, ["--env", POINT, "--seed", "0", *CELL_FLAGS], 1, ROOT)
        except CellCrashed as err:
            raised.append(err)

    thread = threading.Thread(target=run)
    thread.start()
    deadline = time.time() + 300
    while time.time() < deadline:
        path = os.path.join(cell_dir, "cell.json")
        if os.path.isfile(path) and _json(path).get("pid"):
            os.kill(_json(path)["pid"], signal.SIGKILL)
            break
        time.sleep(0.05)
    thread.join(timeout=300)
    assert raised and "killed by signal 9" in str(raised[0])
    record = _json(os.path.join(cell_dir, "cell.json"))
    assert record["state"] == "crashed" and record["returncode"] == -9
    row = read_cell(str(tmp_path), "cell")
    assert row["state"] == "crashed" and "killed by signal 9" in plain_line(row)


@pytest.mark.slow
def test_a_grid_on_ray_retries_a_killed_worker_resumes_and_is_not_run_twice(tmp_path):
    run_dir = str(tmp_path / "grid")
    sweep = subprocess.Popen(
        [sys.executable, "-m", "agents", "sweep", "--env", f"{POINT},{NO_X}", "--seeds", "0-1",
         "--run-dir", run_dir, "--memory-per-cell", "1", *CELL_FLAGS],
        cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # kill the worker of point-seed0 once it has a checkpoint and has not finished
    victim = os.path.join(run_dir, "tests.toy_env.point-seed0")
    killed, deadline = None, time.time() + 600
    while killed is None and time.time() < deadline and sweep.poll() is None:
        record = read_cell(run_dir, "tests.toy_env.point-seed0", probe_lock=False)
        cell = _json(os.path.join(victim, "cell.json")) \
            if os.path.isfile(os.path.join(victim, "cell.json")) else {}
        checkpoints = os.path.join(victim, "checkpoints")
        saved = os.path.isdir(checkpoints) and any(
            name.isdigit() for name in os.listdir(checkpoints))
        if cell.get("state") == "running" and saved and record["steps"] < 8000:
            os.kill(cell["worker_pid"], signal.SIGKILL)
            killed = record["steps"]
        time.sleep(0.05)
    out, err = sweep.communicate(timeout=900)
    assert killed is not None, (out, err)
    assert sweep.returncode == 1, err          # the refused env's cells are not done
    # the sweep's process never started JAX (its env checks ran in a child): no fork warning
    assert "os.fork() was called" not in err, err[-3000:]
    # the killed cell was started again, resumed and finished
    record = _json((os.path.join(victim, "cell.json")))
    assert record["state"] == "done" and record["attempt"] == 2, record
    log = _text(os.path.join(victim, "cell.log"))
    assert log.count("=== attempt") == 2 and "resum" in log.lower(), log[-3000:]
    # ... to the same metrics as a run never killed (every column but the clocks)
    alone = str(tmp_path / "alone")
    proc = _jaxstl("compare", "--env", POINT, "--seed", "0", "--run-dir", alone,
                   "--no-progress", *CELL_FLAGS, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert _metrics(os.path.join(victim, "metrics.csv")) == _metrics(
        os.path.join(alone, "metrics.csv"))
    # the other cells: the point's other seed done once; the env without x refused at once,
    # its cells never started
    assert _json((os.path.join(run_dir, "tests.toy_env.point-seed1",
                                       "cell.json")))["attempt"] == 1
    assert "tests.toy_env.point_without_position-seed0: refused: " in out
    assert "the spec reads 'x'" in out
    assert not os.path.exists(os.path.join(run_dir, "tests.toy_env.point_without_position-seed0"))
    assert "4 cells: 2 done, 2 refused" in out

    # a second sweep, on a cluster started apart (joined by --address), with one more seed:
    # only the new cell runs
    before = {name: os.path.getmtime(os.path.join(run_dir, name, "metrics.csv"))
              for name in ("tests.toy_env.point-seed0", "tests.toy_env.point-seed1")}
    head = subprocess.Popen(
        [RAY, "start", "--head", "--block", "--port", "6391", "--num-cpus", "2",
         "--include-dashboard", "false", "--disable-usage-stats"],
        env={**ENV, "RAY_worker_niceness": "0"}, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        for _ in range(120):     # the head takes a few seconds to come up
            if subprocess.run([RAY, "status", "--address", "127.0.0.1:6391"], env=ENV,
                              capture_output=True).returncode == 0:
                break
            time.sleep(1)
        again = _jaxstl("sweep", "--env", POINT, "--seeds", "0-2", "--run-dir", run_dir,
                        "--address", "127.0.0.1:6391", "--memory-per-cell", "1",
                        *CELL_FLAGS, timeout=900)
        assert again.returncode == 0, again.stderr[-3000:]
    finally:
        os.killpg(head.pid, signal.SIGTERM)
        head.wait(timeout=60)
    for name, stamp in before.items():
        assert os.path.getmtime(os.path.join(run_dir, name, "metrics.csv")) == stamp
        assert _json((os.path.join(run_dir, name, "cell.json")))["attempt"] in (1, 2)
    assert _json((os.path.join(run_dir, "tests.toy_env.point-seed2",
                                       "cell.json")))["state"] == "done"
    assert "3 cells: 3 done" in again.stdout
    # the table from the directories alone
    status = _jaxstl("sweep", "--status", run_dir, timeout=300)
    assert status.returncode == 0, status.stderr
    for name in ("point-seed0", "point-seed1", "point-seed2"):
        assert f"tests.toy_env.{name}" in status.stdout
    assert status.stdout.count("12,000/12,000") == 3
    assert "5 cells: 3 done, 2 refused" in status.stdout
    # the Table 4 report reads the sweep's directory as it is
    from benchmarks.table4 import main as table4

    report = tmp_path / "report" / "README.md"
    assert table4([run_dir, "--out", str(report)]) == 0
    assert "seed(s) 0, 1, 2" in report.read_text()
