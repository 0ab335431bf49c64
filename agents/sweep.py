"""``jaxstl sweep``: a grid of ``jaxstl compare`` cells (envs x seeds; every named semantics
trains inside each cell) run as Ray tasks, on this machine or on a Ray cluster.

A cell is one run directory, ``RUN_DIR/ENV-seedN``, and one ``jaxstl compare
--resume-or-start`` process working in it. A cell started again, by a second sweep or by
Ray's retry of a task whose worker died, therefore continues from its latest checkpoint,
and a finished cell is never started again. What the sweep knows of a cell is written
beside it in ``cell.json``, and the grid in ``RUN_DIR/sweep.json``, so that
``jaxstl sweep --status RUN_DIR`` reads the same table from the directories alone.

Why a process per cell rather than training inside Ray's worker: the cell's cores are set
before XLA sizes its thread pool (a worker process is reused, its pool already sized),
a crash takes down only that cell, and its output goes to the cell's own ``cell.log``. The
process dies with the task's worker (``PR_SET_PDEATHSIG``), so a retried task never meets
an orphan still writing to its directory (the run directory's lock would refuse it anyway).

What Ray retries: a task whose worker or node died (Ray's own retries, ``max_retries``) and
a cell whose process was killed by a signal (the kernel's OOM killer, a SIGKILL). What it
does not: a cell that stops on the user's input (exit status 2, its one-line message kept)
or on a bug (its traceback is in ``cell.log``); both would stop the same way again.
Checkpoints and buffers stay in the run directories: a task returns only its status, so
nothing large travels through Ray's object store.
"""

from __future__ import annotations

import csv
import dataclasses
import errno
import json
import os
import pickle
import re
import socket
import subprocess
import sys
import tempfile
import time
from typing import Optional, Sequence

from agents.config import ConfigError, env_label
from agents.machine import host_memory_available, usable_cores
from agents.rundir import RunLock
from jaxstl.atomic import write_json

__all__ = ["Cell", "parse_seeds", "grid", "check_envs", "EnvChecks", "run_cell", "read_cell",
           "read_sweep", "sweep", "COMPILE_MEMORY", "CellCrashed"]

# What a cell holds beside its replay buffers (agents.train.memory_needed): XLA's compile of
# the chunk program, the runtime and the evaluation programs. docs/benchmarks.md measured
# every env's five-semantics cell with XLA's older fusion emitters (jaxstl/xla_cpu.py):
# peaks of 1.50 GiB (Swimmer) to 3.23 GiB (Humanoid, 1.22 GiB of buffers), 1.44-2.24 GiB
# beside the buffers (Hopper the most). 3 GiB leaves a margin of 0.76 GiB or more, for
# cells of other configs and robots. Ray schedules a cell only where this much memory is
# free (--memory-per-cell replaces it).
COMPILE_MEMORY = int(3.0 * 2**30)

# flags of `jaxstl compare` that the sweep sets for each cell itself
OWN_FLAGS = ("--run-dir", "--resume", "--resume-or-start", "--seed", "--seeds", "--env",
             "--xml", "--no-progress")

STATES = ("pending", "running", "done", "failed", "crashed", "stopped", "refused")


class CellCrashed(RuntimeError):
    """A cell's process ended by a signal: retried by Ray (it resumes from its checkpoint)."""


@dataclasses.dataclass(frozen=True)
class Cell:
    """One (env, seed) of the grid: where it runs and what ``jaxstl compare`` is told."""
    env: str                 # a benchmark, a module:function, an MJCF file or gym:NAME
    seed: int
    name: str                # its run directory's name under the sweep's: ENV-seedN
    args: tuple              # the compare flags that define it (not where it runs)
    memory: int = 0          # bytes Ray reserves for it


# ---- the grid ------------------------------------------------------------------------------
def parse_seeds(text: str) -> tuple[int, ...]:
    """``"1-3"`` -> (1, 2, 3); ``"0,2,5"``; ``"0-2,7"``: seeds in the order given, once each."""
    seeds: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        span = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if span is None or (span[2] is not None and int(span[2]) < int(span[1])):
            raise ConfigError(f"--seeds {text!r}: cannot read {part!r} (seeds are "
                              "non-negative integers: 1-3, 0,2,5 or 0-2,7)")
        first = int(span[1])
        last = first if span[2] is None else int(span[2])
        seeds.extend(v for v in range(first, last + 1) if v not in seeds)
    return tuple(seeds)


def cell_name(env: str, seed: int) -> str:
    return f"{env_label(env)}-seed{seed}"


def cell_memory(env: str, preset: str, fields: dict) -> int:
    """Bytes one cell of ``env`` needs (its buffers, agents.train.memory_needed, plus
    COMPILE_MEMORY), after the checks ``jaxstl compare`` makes before it compiles (the env,
    the spec and its signals, the config's values): a ConfigError names what is wrong.
    ``fields``: the config fields the cells' flags set."""
    from agents.config import SEMANTICS_NAMES, canonical_env, config_from, input_errors
    from agents.train import memory_needed, prepare

    given = {k: v for k, v in fields.items() if k not in ("env", "seed", "seeds")}
    semantics = given.pop("semantics", SEMANTICS_NAMES)
    with input_errors():
        config = config_from(preset, canonical_env(env), semantics=tuple(semantics),
                             seeds=1, **given)
        trainer = prepare(config)
    return memory_needed(config, trainer.obs_size, trainer.action_size) + COMPILE_MEMORY


def config_drift(cell_dir: str, env: str, seed: int, preset: str, fields: dict) -> list[str]:
    """The settings a cell's run directory was made with that the grid's flags no longer
    give (the preset or a default changed since it started), each as ``field: VALUE in the
    cell, VALUE now``; [] for a cell not started or not readable. The sweep keeps such a
    cell as it is (finished, it is not trained again; stopped, it resumes with its own
    settings), so that a grid never mixes settings unsaid."""
    from agents.config import SEMANTICS_NAMES, canonical_env, config_from
    from agents.rundir import RunDirError, load_config

    if not os.path.isfile(os.path.join(cell_dir, "config.json")):
        return []
    try:
        was = load_config(cell_dir).to_dict()
    except RunDirError:
        return []
    given = {k: v for k, v in fields.items() if k not in ("env", "seed", "seeds")}
    semantics = given.pop("semantics", SEMANTICS_NAMES)
    try:
        now = config_from(preset, canonical_env(env), semantics=tuple(semantics), seed=seed,
                          **given).to_dict()
    except ConfigError:
        return []                  # (the env checks refuse it, with the message)
    return [f"{name}: {was[name]!r} in the cell, {now[name]!r} now" for name in now
            if name != "seeds" and was[name] != now[name]]


def grid(envs: Sequence[str], seeds: Sequence[int], compare_args: Sequence[str]) -> list[Cell]:
    """The grid's cells, env by env (their memory not yet known)."""
    return [Cell(env, seed, cell_name(env, seed), ("--env", env, "--seed", str(seed),
                                                    *compare_args))
            for env in envs for seed in seeds]


def check_envs(envs: Sequence[str], preset: str, fields: dict,
               memory_per_cell: Optional[float] = None) -> tuple[dict, dict]:
    """``({env: bytes a cell needs}, {env: message})``: the second for the envs whose
    cells ``jaxstl compare`` would refuse (they are not started; the others are)."""
    memory, refused = {}, {}
    for env in envs:
        try:
            memory[env] = cell_memory(env, preset, fields)
        except ConfigError as err:
            refused[env] = str(err)
            continue
        if memory_per_cell:
            memory[env] = int(memory_per_cell * 2**30)
    return memory, refused


# The checks run in a child process started beside Ray's start: they build each env, which
# starts JAX, and the sweep's own process must not hold JAX when it forks Ray's processes
# (nor a built env for the whole sweep); and they take about as long as Ray's start, which
# they then hide. The request (this process's sys.path, so that an env named module:function
# imports there as here, and check_envs' arguments) and the answer travel pickled, the answer
# on a copy of the child's stdout (its own stdout goes to its stderr: no print can mix in).
_CHECK = r"""
import os, pickle, sys
answer = os.fdopen(os.dup(1), "wb")
os.dup2(2, 1)
path, request = pickle.load(sys.stdin.buffer)
sys.path[:] = path
from agents.sweep import check_envs
pickle.dump(check_envs(*request), answer)
answer.close()
"""


class EnvChecks:
    """:func:`check_envs` running in a child process: ``EnvChecks(...)`` starts it,
    :meth:`result` waits for its answer, :meth:`stop` ends it where nobody waits."""

    def __init__(self, envs: Sequence[str], preset: str, fields: dict,
                 memory_per_cell: Optional[float] = None):
        self.stderr = tempfile.TemporaryFile()
        self.proc = subprocess.Popen([sys.executable, "-c", _CHECK], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self.stderr)
        # a few hundred bytes: the pipe takes them without waiting for the child to read
        self.proc.stdin.write(pickle.dumps(
            (list(sys.path), (list(envs), preset, dict(fields), memory_per_cell))))
        self.proc.stdin.close()

    def result(self) -> tuple[dict, dict]:
        """check_envs' answer; a RuntimeError with the child's traceback where it failed."""
        answer = self.proc.stdout.read()
        self.proc.wait()
        if self.proc.returncode != 0 or not answer:
            self.stderr.seek(0)
            tail = self.stderr.read().decode(errors="replace")[-3000:]
            raise RuntimeError(f"the env checks ended with exit status {self.proc.returncode}"
                               f":\n{tail}")
        return pickle.loads(answer)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        for pipe in (self.proc.stdin, self.proc.stdout):
            if pipe and not pipe.closed:
                pipe.close()
        self.stderr.close()


# ---- one cell, inside a Ray task ---------------------------------------------------------
# Run in the cell's process before it becomes `python -m agents compare`: it dies with the
# task's worker (a SIGKILLed worker's cell must not run on beside the retry) and keeps to its
# cores. Linux only; elsewhere both are skipped.
_LAUNCH = r"""
import os, sys
parent, cores = int(sys.argv[1]), sys.argv[2]
try:
    import ctypes
    ctypes.CDLL(None, use_errno=True).prctl(1, 9)   # PR_SET_PDEATHSIG, SIGKILL
except (OSError, AttributeError):
    pass
if os.getppid() != parent:                           # the worker died before the line above
    os._exit(137)
try:
    os.setpriority(os.PRIO_PROCESS, 0, 0)            # Ray's workers run at niceness 15
except (OSError, AttributeError):
    pass
if cores and hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {int(c) for c in cores.split(",")})
os.execv(sys.executable, [sys.executable, "-m", "agents", *sys.argv[3:]])
"""


def _core_lock_dir() -> str:
    path = os.path.join(tempfile.gettempdir(), f"jaxstl-sweep-cores-{os.getuid()}")
    os.makedirs(path, exist_ok=True)
    return path


def claim_cores(count: int) -> tuple[list[int], list[int]]:
    """``count`` of this process's cores that no other cell on this machine holds, and the
    open lock files that hold them (``flock``: the kernel releases them when the holder
    dies). Fewer cores than asked (or none) where others hold the rest."""
    import fcntl

    cores, fds = [], []
    for core in usable_cores():
        if len(cores) == count:
            break
        fd = os.open(os.path.join(_core_lock_dir(), f"core-{core}.lock"),
                     os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            os.close(fd)
            if err.errno not in (errno.EAGAIN, errno.EACCES):
                raise
            continue
        cores.append(core)
        fds.append(fd)
    return cores, fds


def _last_error_line(log_path: str, offset: int) -> str:
    """The last ``error:`` line the cell's process wrote (its one-line message), else its
    last line."""
    with open(log_path, errors="replace") as fh:
        fh.seek(offset)
        lines = [line.strip() for line in fh.read().splitlines() if line.strip()]
    errors = [line for line in lines if ": error: " in line]
    return (errors or lines or ["(no output)"])[-1]


def _write_cell(cell_dir: str, **fields) -> dict:
    record = read_json_quietly(os.path.join(cell_dir, "cell.json"))
    record.update(fields)
    write_json(os.path.join(cell_dir, "cell.json"), record)
    return record


def read_json_quietly(path: str) -> dict:
    try:
        with open(path) as fh:
            return json.load(fh)
    except (OSError, ValueError):
        return {}


def run_cell(cell_dir: str, args: Sequence[str], cpus: int, cwd: str) -> dict:
    """Train and evaluate one cell in its own process (``jaxstl compare --resume-or-start
    --run-dir cell_dir ARGS``) pinned to ``cpus`` free cores; returns its cell.json record
    (state ``done`` or ``failed`` with the process's message). A process killed by a
    signal raises CellCrashed, which Ray retries."""
    os.makedirs(cell_dir, exist_ok=True)
    cores, held = claim_cores(cpus)
    log_path = os.path.join(cell_dir, "cell.log")
    previous = read_json_quietly(os.path.join(cell_dir, "cell.json"))
    attempt = previous.get("attempt", 0) + 1 if previous.get("args") == list(args) else 1
    argv = ["compare", "--run-dir", cell_dir, "--resume-or-start", "--no-progress", *args]
    try:
        with open(log_path, "a") as log:
            offset = log.tell()
            log.write(f"\n=== attempt {attempt} on {socket.gethostname()}, cores "
                      f"{cores or 'any'}: jaxstl {' '.join(argv)}\n")
            log.flush()
            proc = subprocess.Popen(
                [sys.executable, "-c", _LAUNCH, str(os.getpid()),
                 ",".join(map(str, cores)), *argv],
                stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                cwd=cwd if os.path.isdir(cwd) else None)
            _write_cell(cell_dir, state="running", args=list(args), attempt=attempt,
                        host=socket.gethostname(), worker_pid=os.getpid(), pid=proc.pid,
                        cores=cores, started=time.time(), ended=None, error=None)
            code = proc.wait()
    finally:
        for fd in held:
            os.close(fd)
    if code == 0:
        return _write_cell(cell_dir, state="done", ended=time.time(), returncode=0)
    message = _last_error_line(log_path, offset)
    if code < 0:
        _write_cell(cell_dir, state="crashed", ended=time.time(), returncode=code,
                    error=f"killed by signal {-code}")
        raise CellCrashed(f"{os.path.basename(cell_dir)}: killed by signal {-code}")
    what = message if code == 2 else f"exit status {code} (traceback in {log_path}): {message}"
    return _write_cell(cell_dir, state="failed", ended=time.time(), returncode=code,
                       error=what)


# ---- what the directories say ------------------------------------------------------------
def read_cell(run_dir: str, name: str, env: str = "", seed: Optional[int] = None,
              args: Optional[Sequence[str]] = None, probe_lock: bool = True) -> dict:
    """A cell's row of the progress table, from its directory alone: state, env steps
    done and asked for, the latest steps/s, the latest evaluation's SAT (%) and DC (m) per
    semantics, and the ETA (s) at that rate. ``probe_lock``: a cell.json that says running
    is checked against the run directory's lock (a sweep that is itself running the cells
    knows better, and its probe could meet a cell taking the lock at that moment)."""
    cell_dir = os.path.join(run_dir, name)
    record = read_json_quietly(os.path.join(cell_dir, "cell.json"))
    config = read_json_quietly(os.path.join(cell_dir, "config.json"))
    state = record.get("state", "pending")
    if args is not None and record.get("args") not in (None, list(args)):
        state = "pending"          # finished or failed with other flags: this grid reruns it
    elif (state == "running" and probe_lock and not _recent(record)
          and not RunLock.held(cell_dir)):
        state = "stopped"          # its sweep ended without it: a new sweep resumes it
    row = {"name": name, "env": env or record.get("env", ""), "seed": seed, "state": state,
           "steps": 0, "total": config.get("total_steps"), "steps_per_s": None,
           "sat": [], "dc": [], "semantics": [], "eta_s": None,
           "error": record.get("error"), "attempt": record.get("attempt", 0)}
    metrics = os.path.join(cell_dir, "metrics.csv")
    if os.path.isfile(metrics):
        with open(metrics, newline="") as fh:
            rows = list(csv.DictReader(fh))
        if rows:
            last = max(int(r["env_steps"]) for r in rows)
            latest = [r for r in rows if int(r["env_steps"]) == last]
            row["steps"], row["steps_per_s"] = last, float(latest[0]["steps_per_s"])
            evaluated = [r for r in rows if r.get("eval_SAT") not in (None, "")]
            if evaluated:
                when = max(int(r["env_steps"]) for r in evaluated)
                at = [r for r in evaluated if int(r["env_steps"]) == when]
                row["sat"] = [round(100 * float(r["eval_SAT"])) for r in at]
                row["dc"] = [float(r["eval_DC"]) for r in at]
                row["semantics"] = [r["semantics"] for r in at]
            if row["total"] and row["steps_per_s"] and state == "running":
                row["eta_s"] = max(row["total"] - last, 0) / row["steps_per_s"]
    return row


def _recent(record: dict) -> bool:
    # a process that has just started has not taken the run directory's lock yet
    return time.time() - float(record.get("started") or 0) < 120


def read_sweep(run_dir: str) -> list[dict]:
    """Every cell's row (read_cell) of the sweep in ``run_dir`` (its sweep.json); a cell of
    an env the sweep refused, never started since, is ``refused`` with the message."""
    grid = read_json_quietly(os.path.join(run_dir, "sweep.json"))
    if not grid.get("cells"):
        raise ConfigError(f"{run_dir} holds no sweep (no sweep.json with cells); start one "
                          "with jaxstl sweep --env ENV --seeds N --run-dir DIR")
    refused = grid.get("refused", {})
    rows = []
    for c in grid["cells"]:
        row = read_cell(run_dir, c["name"], c["env"], c["seed"], c["args"])
        if c["env"] in refused and row["state"] == "pending":
            row = _refused_row(Cell(c["env"], c["seed"], c["name"], tuple(c["args"])),
                               refused[c["env"]])
        rows.append(row)
    return rows


def _record_grid(run_dir: str, cells: Sequence[Cell], refused: dict, command: str) -> None:
    """sweep.json: the grid, with the cells (and refused envs) of earlier sweeps into the
    same directory kept unless this one has them."""
    path = os.path.join(run_dir, "sweep.json")
    grid = read_json_quietly(path)
    known = {c["name"]: c for c in grid.get("cells", [])}
    for cell in cells:
        known[cell.name] = {"name": cell.name, "env": cell.env, "seed": cell.seed,
                            "args": list(cell.args)}
    ours = {cell.env for cell in cells}
    kept = {env: why for env, why in grid.get("refused", {}).items() if env not in ours}
    write_json(path, {"command": command, "cells": list(known.values()),
                      "refused": {**kept, **refused}})


# ---- the table ---------------------------------------------------------------------------
_COLUMNS = ("cell", "state", "env steps", "steps/s", "SAT %", "DC m", "ETA")


def _row_cells(row: dict) -> tuple:
    total = f"{row['total']:,}" if row["total"] else "?"
    rate = f"{row['steps_per_s']:.0f}" if row["steps_per_s"] else ""
    eta = "" if row["eta_s"] is None else f"{row['eta_s'] / 60:.0f} min"
    state = row["state"] + (f" ({row['attempt']})" if row["attempt"] > 1 else "")
    return (row["name"], state, f"{row['steps']:,}/{total}", rate,
            " ".join(str(s) for s in row["sat"]), " ".join(f"{d:.1f}" for d in row["dc"]), eta)


def render_table(rows: Sequence[dict], title: str = ""):
    from rich.table import Table

    orders = {tuple(r["semantics"]) for r in rows if r["semantics"]}
    order = f" ({' '.join(orders.pop())})" if len(orders) == 1 else ""
    table = Table(title=title or None)
    for column in _COLUMNS:
        table.add_column(column + (order if column in ("SAT %", "DC m") else ""),
                         justify="left" if column in ("cell", "state") else "right",
                         overflow="fold")
    for row in rows:
        table.add_row(*_row_cells(row))
    return table


def plain_line(row: dict) -> str:
    name, state, steps, rate, sat, dc, eta = _row_cells(row)
    parts = [f"{name}: {state}", f"{steps} env steps"]
    parts += [f"{rate} steps/s"] if rate else []
    if row["sat"]:
        parts.append("SAT % " + " ".join(f"{sem} {v}" for sem, v in
                                         zip(row["semantics"], row["sat"])))
    if row["dc"]:
        parts.append("DC m " + " ".join(f"{sem} {v:.1f}" for sem, v in
                                        zip(row["semantics"], row["dc"])))
    parts += [f"ETA {eta}"] if eta else []
    if row["error"] and row["state"] in ("failed", "refused", "crashed"):
        parts.append(row["error"])
    return ", ".join(parts)


class Progress:
    """The live table on a terminal (rich), one plain line per changed cell elsewhere."""

    def __init__(self, enabled: bool, stream=None):
        self.stream = stream or sys.stderr
        self.live = None
        self.shown: dict = {}
        self.enabled = enabled
        if enabled and self.stream.isatty():
            from rich.console import Console
            from rich.live import Live

            self.live = Live(console=Console(file=self.stream), refresh_per_second=1,
                             transient=False)
            self.live.start()

    def update(self, rows: Sequence[dict]) -> None:
        if not self.enabled:
            return
        if self.live is not None:
            self.live.update(render_table(rows))
            return
        for row in rows:
            key = _row_cells(row)[1:]
            if self.shown.get(row["name"]) != key:
                self.shown[row["name"]] = key
                print(plain_line(row), file=self.stream, flush=True)

    def close(self) -> None:
        if self.live is not None:
            self.live.stop()
            self.live = None


# ---- the sweep ---------------------------------------------------------------------------
def _start_ray(address: Optional[str], cpus_per_cell: int):
    """Join the cluster at ``address``, or start one on this machine sized to its cores and
    its free memory (stopped at the end). Ray's own start-up lines are kept quiet."""
    import logging

    import ray

    quiet = dict(log_to_driver=False, logging_level=logging.ERROR, configure_logging=True)
    if address:
        try:
            return ray.init(address=address, **quiet)
        except ConnectionError as err:
            raise ConfigError(f"--address {address}: no Ray cluster answers there "
                              f"({str(err).splitlines()[0]})") from None
    cores = len(usable_cores())
    free = host_memory_available() or 8 * 2**30
    if cpus_per_cell > cores:
        raise ConfigError(f"--cpus-per-cell {cpus_per_cell}: this machine has {cores} cores")
    # the object store holds only the cells' small status records
    # its workers at the user's priority, not Ray's default niceness of 15: a cell must not
    # yield its core to whatever else runs on the machine
    # address="local": a new cluster even where another one on this machine (or a stale
    # record of one in /tmp/ray) would be joined by default
    return ray.init(address="local", num_cpus=cores, _memory=int(0.9 * free),
                    object_store_memory=100 * 2**20,
                    include_dashboard=False, _system_config={"worker_niceness": 0}, **quiet)


def sweep(envs: Sequence[str], seeds: Sequence[int], compare_args: Sequence[str],
          run_dir: str, preset: str = "crossq", fields: Optional[dict] = None,
          address: Optional[str] = None, cpus_per_cell: int = 1,
          gpus_per_cell: float = 0.0, memory_per_cell: Optional[float] = None,
          retries: int = 3, progress: bool = True, poll_s: float = 2.0,
          command: str = "") -> list[dict]:
    """Run the grid envs x seeds (every cell ``jaxstl compare ARGS`` in
    ``RUN_DIR/ENV-seedN``) as Ray tasks; returns the cells' final rows (read_cell). Cells
    already done with the same flags are not started; the envs whose cells compare would
    refuse are reported (state ``refused``) and the rest run. ``preset`` and ``fields``
    (the config fields ARGS set) are what the cells' configs are checked with; the
    command line parses ARGS into them (agents.cli)."""
    if cpus_per_cell < 1:
        raise ConfigError(f"--cpus-per-cell must be at least 1, got {cpus_per_cell}")
    if retries < 0:
        raise ConfigError(f"--retries must be non-negative, got {retries}")
    cells = grid(envs, seeds, compare_args)
    run_dir = os.path.abspath(run_dir)
    os.makedirs(run_dir, exist_ok=True)
    refused: dict = {}

    def rows() -> list[dict]:
        return [_refused_row(c, refused[c.env]) if c.env in refused else
                read_cell(run_dir, c.name, c.env, c.seed, c.args, probe_lock=False)
                for c in cells]

    todo = [c for c, row in zip(cells, rows()) if row["state"] != "done"]
    for c in cells:
        drift = config_drift(os.path.join(run_dir, c.name), c.env, c.seed, preset, fields or {})
        if drift:
            print(f"note: {c.name} keeps the settings it was started with ({'; '.join(drift)});"
                  f" move {os.path.join(run_dir, c.name)} away to train it with today's",
                  file=sys.stderr)
    _record_grid(run_dir, cells, refused, command)
    shown = Progress(progress)
    try:
        shown.update(rows())
        if todo:
            checks = EnvChecks(list(dict.fromkeys(c.env for c in todo)), preset,
                               fields or {}, memory_per_cell)
            try:
                _start_ray(address, cpus_per_cell)
            except BaseException:
                checks.stop()
                raise
            try:
                try:
                    memory, found = checks.result()
                finally:
                    checks.stop()
                refused.update(found)
                _record_grid(run_dir, cells, refused, command)
                _run_cells([dataclasses.replace(c, memory=memory[c.env]) for c in todo
                            if c.env in memory], run_dir, cpus_per_cell, gpus_per_cell,
                           retries, poll_s, lambda: shown.update(rows()))
            finally:
                import ray

                ray.shutdown()
        final = rows()
        shown.update(final)
    finally:
        shown.close()
    return final


def _refused_row(cell: Cell, message: str) -> dict:
    return {"name": cell.name, "env": cell.env, "seed": cell.seed, "state": "refused",
            "steps": 0, "total": None, "steps_per_s": None, "sat": [], "dc": [],
            "semantics": [], "eta_s": None, "error": message, "attempt": 0}


def _run_cells(cells: Sequence[Cell], run_dir: str, cpus_per_cell: int,
               gpus_per_cell: float, retries: int, poll_s: float, on_poll) -> None:
    """Each cell a Ray task (its cores, GPUs and memory); returns when all have ended."""
    import ray

    task = ray.remote(run_cell)
    pending = {}
    for cell in cells:
        options = dict(num_cpus=cpus_per_cell, memory=cell.memory, max_retries=retries,
                       retry_exceptions=[CellCrashed])
        if gpus_per_cell:
            options["num_gpus"] = gpus_per_cell
        ref = task.options(name=f"cell {cell.name}", **options).remote(
            os.path.join(run_dir, cell.name), list(cell.args), cpus_per_cell, os.getcwd())
        pending[ref] = cell
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1, timeout=poll_s)
        for ref in done:
            cell = pending.pop(ref)
            try:
                ray.get(ref)
            except (CellCrashed, ray.exceptions.RayError) as err:
                # retries spent: say why in its cell.json (a lost worker wrote nothing)
                cell_dir = os.path.join(run_dir, cell.name)
                if read_json_quietly(os.path.join(cell_dir, "cell.json")).get("state") \
                        not in ("failed", "crashed") and os.path.isdir(cell_dir):
                    _write_cell(cell_dir, state="crashed", ended=time.time(),
                                error=str(err).splitlines()[-1][:300])
        on_poll()


def summary_lines(rows: Sequence[dict]) -> list[str]:
    counts = {s: sum(r["state"] == s for r in rows) for s in STATES}
    head = ", ".join(f"{n} {s}" for s, n in counts.items() if n)
    lines = [f"{len(rows)} cell{'s' if len(rows) != 1 else ''}: {head}"]
    lines += [f"  {r['name']}: {r['state']}: {r['error']}" for r in rows
              if r["state"] in ("failed", "refused", "crashed") and r["error"]]
    return lines
