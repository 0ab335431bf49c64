"""Fault injection: SIGKILL a training run again and again, resume it each time, and check
that nothing is lost, duplicated or left half-written.

A small run of the point-mass env (``tests/toy_env.py``; the real CLI, ``jaxstl train
--resume-or-start``, in a child process) is killed ``--kills`` times, each time in one of
three ways, in turn:

- ``random``: a random 0-0.3 s (a few log points' work) after a log line;
- ``checkpoint``: a random 0-40 ms after the run announces that a checkpoint write begins
  (orbax's writes of this run take tens of milliseconds), so that the kill falls inside it;
- ``rename``: the child kills itself just before its k-th ``os.replace`` (k random in
  1-6), the commit point of every atomic file write and of the policy link swap: inside
  the writes of metrics.csv, params.npz, policy.json and ``policy/best/``.

The i-th kill of n comes once the run has logged i/(n+1) of its env steps, so that every
kill lands in a run that is still training.

After every kill, before resuming, the run directory must read cleanly: ``config.json``
and ``metrics.csv`` parse, and ``policy/`` and ``policy/best/``, where present, load.
After the last kill the run is resumed to its end and compared with an uninterrupted run
of the same config and seed: every log row exactly once and in order, the same values in
every column but the clocks (``steps_per_s``, ``wall_s``), bit-identical last and best
policies, ``jaxstl evaluate`` working, and no temporary or stranded file left.

    python benchmarks/faults.py --kills 24          # writes benchmarks/results/faults.json

``tests/test_faults.py`` runs the same check with three kills.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import selectors
import signal
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

# The run: 40 log points, a checkpoint every second one, an evaluation (and so a possible
# new best policy) at each checkpoint.
RUN_ARGS = ["--env", "point", "--preset", "quick", "--semantics", "sss", "--steps", "16000",
            "--learning-starts", "400", "--log-every", "400", "--num-envs", "4",
            "--updates-per-step", "2", "--hidden-sizes", "16,16", "--batch-size", "32",
            "--episode-length", "30", "--buffer-size", "4000", "--checkpoint-every", "800",
            "--eval-every", "800", "--eval-episodes", "2"]
CLOCK_COLUMNS = ("steps_per_s", "wall_s")
KILL_MODES = ("random", "checkpoint", "rename")


# ---- the child: the CLI, with the point mass registered and its writes announced ----------
def child_evaluate(run_dir: str) -> int:
    """``jaxstl evaluate RUN --policy best`` with the point mass registered."""
    from tests.toy_env import register_point

    register_point()
    from agents import cli

    return cli.main(["evaluate", run_dir, "--episodes", "3", "--policy", "best"])


def child(run_dir: str, replace_kill_at: int, arm_at_steps: int) -> int:
    """``jaxstl train --resume-or-start`` on the point mass in ``run_dir``; prints
    ``BEGIN checkpoint`` / ``END checkpoint`` around each checkpoint write, and with
    ``replace_kill_at`` = k > 0 kills itself just before its k-th ``os.replace`` after a
    log row at ``arm_at_steps`` or later was written."""
    from tests.toy_env import register_point

    register_point()
    from agents import checkpoints, cli, metrics_log

    save = checkpoints.save

    def announced_save(*args, **kwargs):
        print("BEGIN checkpoint", flush=True)
        save(*args, **kwargs)
        print("END checkpoint", flush=True)

    checkpoints.save = announced_save
    if replace_kill_at > 0:
        replace, count, armed = os.replace, [0], [False]
        write = metrics_log.MetricsLog.write

        def arming_write(self, row):
            armed[0] = armed[0] or int(row["env_steps"]) >= arm_at_steps
            return write(self, row)

        def replace_or_die(*args, **kwargs):
            count[0] += armed[0]
            if count[0] == replace_kill_at:
                os.kill(os.getpid(), signal.SIGKILL)
            return replace(*args, **kwargs)

        metrics_log.MetricsLog.write = arming_write
        os.replace = replace_or_die
    return cli.main(["train", *RUN_ARGS, "--run-dir", run_dir, "--resume-or-start"])


# ---- the parent -------------------------------------------------------------------------------
def _start(run_dir: str, replace_kill_at: int = 0, arm_at_steps: int = 0) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, os.path.abspath(__file__), "child", run_dir,
                             str(replace_kill_at), str(arm_at_steps)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, cwd=ROOT, env=env)


def _steps_of(line: str) -> int:
    """The env steps of a plain progress line (``steps 1,200/16,000 ...``)."""
    return int(line.split()[1].split("/")[0].replace(",", ""))


def _wait_for(proc: subprocess.Popen, accept, timeout: float, log: list) -> bool:
    """Read the child's output until a line for which ``accept(line)`` holds; False if the
    child ended (or the time ran out) first."""
    selector = selectors.DefaultSelector()
    selector.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            if not selector.select(timeout=0.5):
                if proc.poll() is not None:
                    return False
                continue
            line = proc.stdout.readline()
            if not line:
                return False
            log.append(line.rstrip())
            if accept(line):
                return True
        return False
    finally:
        selector.unregister(proc.stdout)


def _reached(target: int):
    return lambda line: line.startswith("steps ") and _steps_of(line) >= target


def _kill(proc: subprocess.Popen) -> bool:
    """SIGKILL the child; True if it was still running."""
    alive = proc.poll() is None
    if alive:
        proc.send_signal(signal.SIGKILL)
    proc.wait()
    proc.stdout.close()
    return alive


def check_readable(run_dir: str) -> list[str]:
    """What of the run directory loads now (raises on anything damaged)."""
    from agents import metrics_log, rundir
    from agents.policies import load_policy

    read = []
    if os.path.isfile(os.path.join(run_dir, "config.json")):
        rundir.load_config(run_dir)
        read.append("config.json")
    metrics = os.path.join(run_dir, "metrics.csv")
    if os.path.isfile(metrics):
        rows = metrics_log.read_metric_rows(metrics)
        steps = [int(r["env_steps"]) for r in rows]
        if steps != sorted(steps):
            raise AssertionError(f"{metrics}: env_steps out of order {steps}")
        read.append(f"metrics.csv ({len(rows)} rows)")
    for which in ("last", "best"):
        try:
            load_policy(run_dir, which)
            read.append(f"{which} policy")
        except FileNotFoundError:
            pass
    return read


def stranded(run_dir: str) -> list[str]:
    """Temporary or stranded names anywhere in the run directory (checkpoints' own
    temporary directories included)."""
    from agents import rundir
    from jaxstl.atomic import is_temporary

    found = []
    for parent, dirs, files in os.walk(run_dir):
        for name in dirs + files:
            if is_temporary(name) or "orbax-checkpoint-tmp" in name or name == ".lock" \
                    or name in ("policy.tmp", "policy.old", "policy.best"):
                found.append(os.path.relpath(os.path.join(parent, name), run_dir))
    link = rundir.policy_dir(run_dir)
    live = os.path.basename(os.path.realpath(link))
    found += [n for n in os.listdir(run_dir) if n.startswith("policy.v") and n != live]
    return found


def _metric_rows(run_dir: str) -> list[dict]:
    from agents import metrics_log

    return [{k: v for k, v in r.items() if k not in CLOCK_COLUMNS}
            for r in metrics_log.read_metric_rows(os.path.join(run_dir, "metrics.csv"))]


def _arrays(path: str) -> dict:
    from agents.rundir import read_npz

    return read_npz(path)


def run_faults(work_dir: str, kills: int, seed: int = 0, log=print) -> dict:
    """Kill a run ``kills`` times (the modes in turn), resume it, compare it with an
    uninterrupted one; returns the figures (raises AssertionError on any loss)."""
    import numpy as np

    rng = random.Random(seed)
    reference, faulted = os.path.join(work_dir, "reference"), os.path.join(work_dir, "faulted")
    start = time.perf_counter()
    proc = _start(reference)
    out = proc.communicate()[0]
    if proc.returncode != 0:
        raise RuntimeError(f"the uninterrupted run failed:\n{out[-3000:]}")
    reference_s = time.perf_counter() - start
    log(f"uninterrupted run: {reference_s:.1f} s")

    # the kills are spread over the run: the i-th waits until the run has logged
    # i/(kills+1) of its steps (a resume rolls back to the last checkpoint), so the run
    # is still training at every kill
    total = int(RUN_ARGS[RUN_ARGS.index("--steps") + 1])
    outcomes = []
    for index in range(kills):
        mode = KILL_MODES[index % len(KILL_MODES)]
        target = total * (index + 1) // (kills + 1)
        lines: list = []
        if mode == "rename":
            proc = _start(faulted, rng.randint(1, 6), target)
            try:
                proc.wait(timeout=600)
            except subprocess.TimeoutExpired:
                pass
            killed = proc.returncode == -signal.SIGKILL
            if proc.poll() is None:
                killed = _kill(proc)
            else:
                proc.stdout.close()
        else:
            proc = _start(faulted)
            if _wait_for(proc, _reached(target), 600, lines):
                if mode == "random":    # within the next log points' work
                    time.sleep(rng.uniform(0.0, 0.3))
                elif _wait_for(proc, lambda line: line.startswith("BEGIN checkpoint"), 600,
                               lines):
                    time.sleep(rng.uniform(0.0, 0.04))
            killed = _kill(proc)
        read = check_readable(faulted)
        outcomes.append({"mode": mode, "target_steps": target, "killed": bool(killed),
                         "readable": read})
        log(f"kill {index + 1}/{kills} ({mode}, after {target:,} steps): "
            f"{'killed' if killed else 'had ended'}; readable: {', '.join(read) or 'nothing yet'}")
    proc = _start(faulted)
    out = proc.communicate()[0]
    if proc.returncode != 0:
        raise RuntimeError(f"the last resume failed:\n{out[-3000:]}")
    total_s = time.perf_counter() - start

    rows_ref, rows_got = _metric_rows(reference), _metric_rows(faulted)
    keys = [(r["semantics"], r["seed"], int(r["env_steps"])) for r in rows_got]
    duplicated = len(keys) - len(set(keys))
    lost = len({(r["semantics"], r["seed"], int(r["env_steps"])) for r in rows_ref}
               - set(keys))
    same_rows = rows_ref == rows_got
    identical = {}
    for which, sub in (("last", ()), ("best", ("best",))):
        a = _arrays(os.path.join(reference, "policy", *sub, "params.npz"))
        b = _arrays(os.path.join(faulted, "policy", *sub, "params.npz"))
        identical[which] = a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    proc = subprocess.run([sys.executable, os.path.abspath(__file__), "child-evaluate",
                           faulted], capture_output=True, text=True, cwd=ROOT)
    figures = {
        "kills_tried": kills,
        "kills_landed": sum(o["killed"] for o in outcomes),
        "by_mode": {m: sum(o["mode"] == m and o["killed"] for o in outcomes)
                    for m in KILL_MODES},
        "recovered": proc.returncode == 0 and check_readable(faulted) != [],
        "rows": len(rows_got), "rows_reference": len(rows_ref),
        "rows_lost": lost, "rows_duplicated": duplicated,
        "rows_equal_to_uninterrupted": same_rows,
        "parameters_bit_identical": identical,
        "evaluate_works": proc.returncode == 0,
        "stranded": stranded(faulted),
        "uninterrupted_s": round(reference_s, 1), "total_s": round(total_s, 1),
        "outcomes": outcomes,
    }
    return figures


def _machine() -> str:
    from agents.machine import machine_name

    return f"{machine_name()}, {time.strftime('%Y-%m-%d')}"


def summary_text(f: dict) -> str:
    """The figures in a sentence or two, for the README."""
    modes = ", ".join(f"{n} {m}" for m, n in f["by_mode"].items())
    bits = "bit-identical" if all(f["parameters_bit_identical"].values()) else \
        f"NOT bit-identical ({f['parameters_bit_identical']})"
    return (f"`{f['command']}` on the {f['machine']}: {f['kills_tried']} kills tried, "
            f"{f['kills_landed']} landed in a running process ({modes}); the run "
            f"{'recovered every time' if f['recovered'] else 'did NOT recover'} and finished. "
            f"`metrics.csv`: {f['rows']} rows of {f['rows_reference']}, {f['rows_lost']} lost, "
            f"{f['rows_duplicated']} duplicated, "
            + ("equal to the uninterrupted run's in every column but the clocks"
               if f["rows_equal_to_uninterrupted"] else "DIFFERENT from the uninterrupted run's")
            + f"; last and best policies {bits} to the uninterrupted run's; `evaluate` "
            + ("worked" if f["evaluate_works"] else "FAILED")
            + f"; stranded files: {', '.join(f['stranded']) or 'none'}. Time: "
            f"{f['uninterrupted_s']:.0f} s uninterrupted, {f['total_s']:.0f} s for both runs "
            "with every restart (each restart loads Python, JAX and the compiled programs).")


def main(argv=None) -> int:
    if argv is None and len(sys.argv) > 1 and sys.argv[1] == "child":
        return child(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))
    if argv is None and len(sys.argv) > 1 and sys.argv[1] == "child-evaluate":
        return child_evaluate(sys.argv[2])
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kills", type=int, default=24, help="SIGKILLs (24)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the kill times (0)")
    parser.add_argument("--work-dir", help="where the two runs go (default: a temp dir)")
    parser.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "results",
                                                      "faults.json"))
    parser.add_argument("--write-readme", action="store_true",
                        help="put the figures into README.md's faults section")
    args = parser.parse_args(argv)
    import tempfile

    from jaxstl.atomic import write_json

    with tempfile.TemporaryDirectory() as tmp:
        figures = run_faults(args.work_dir or tmp, args.kills, args.seed)
    figures["command"] = "python benchmarks/faults.py " + " ".join(
        sys.argv[1:] if argv is None else argv)
    figures["machine"] = _machine()
    write_json(args.out, figures)
    if args.write_readme:
        from benchmarks._common import write_readme_section

        write_readme_section("faults", summary_text(figures))
    print(json.dumps({k: v for k, v in figures.items() if k != "outcomes"}, indent=2))
    ok = (figures["rows_lost"] == 0 and figures["rows_duplicated"] == 0
          and figures["rows_equal_to_uninterrupted"] and figures["recovered"]
          and all(figures["parameters_bit_identical"].values()) and not figures["stranded"])
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
