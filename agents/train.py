"""The host training loop: ``train(config, run_dir)`` drives the compiled program of
:mod:`agents.program` chunk by chunk, logs each log point, evaluates during training and
keeps the best policies, checkpoints and resumes (the run directory: :mod:`agents.rundir`).
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
import warnings
from typing import Optional

import jax
import numpy as np

from agents import buffer as replay
from agents import checkpoints, policies, rundir
from agents.best import BestPolicies
from agents.machine import host_memory_available, usable_cores
from agents.metrics_log import MetricsLog
from agents.program import Trainer, summarise
from agents.config import ConfigError, SACConfig, input_errors
from jaxstl import xla_cpu
from jaxstl.atomic import write_json

__all__ = ["prepare", "train", "available_memory", "memory_needed", "check_memory",
           "TrainingInterrupted"]

# ---- memory -----------------------------------------------------------------------------
def available_memory() -> Optional[int]:
    """Bytes free for the replay buffers: the accelerator's unused memory where JAX runs on
    one that says, else the host's (agents.machine.host_memory_available)."""
    device = jax.devices()[0]
    if device.platform != "cpu":
        stats = device.memory_stats() or {}
        if "bytes_limit" in stats:
            return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
    return host_memory_available()


def memory_needed(config: SACConfig, obs_size: int, action_size: int) -> int:
    """Bytes of the replay buffers of all runs (``config.replay_capacity`` transitions
    each, :func:`agents.buffer.nbytes`)."""
    runs = config.seeds * len(config.semantics)
    return runs * replay.nbytes(config.replay_capacity, obs_size, action_size,
                                config.num_envs, config.n_step)


def check_memory(config: SACConfig, obs_size: int, action_size: int) -> None:
    need, free = memory_needed(config, obs_size, action_size), available_memory()
    if free is not None and need > 0.9 * free:
        runs = config.seeds * len(config.semantics)
        raise ConfigError(
            f"config field 'buffer_size' = {config.buffer_size}: {runs} replay buffers of "
            f"{config.replay_capacity:,} transitions need "
            f"about {need / 2**30:.2f} GiB, more than 90% of the {free / 2**30:.2f} GiB "
            "available now (other processes hold the rest); lower buffer_size, seeds or the "
            "number of semantics")



# ---- the loop ------------------------------------------------------------------------------
def prepare(config: SACConfig):
    """The Trainer of ``config``, after every check that needs no compile: the env, its
    spec and signals (``envs.make``) and the replay buffers' memory. What the user's input
    gets wrong there (a spec naming an unknown signal, an env module that is not there) is
    a ConfigError naming it. XLA's CPU settings for a trainer's programs
    (:func:`jaxstl.xla_cpu.apply`) are set first, where JAX has not computed yet."""
    xla_cpu.apply()
    with input_errors():
        trainer = Trainer(config)
    check_memory(config, trainer.obs_size, trainer.action_size)
    return trainer


class TrainingInterrupted(KeyboardInterrupt):
    """A Ctrl-C during training: ``env_steps`` done when it came, in ``run_dir`` (None
    without one); the run resumes from its latest checkpoint."""

    def __init__(self, env_steps: int, run_dir: Optional[str]):
        super().__init__(env_steps, run_dir)
        self.env_steps, self.run_dir = env_steps, run_dir


def train(config: SACConfig, run_dir: Optional[str] = None, resume: bool = False,
          progress: bool = True, on_chunk=None, trainer=None, start_if_new: bool = False,
          started: Optional[float] = None):
    """Train every run of ``config``; returns ``(trainer, runs)``.

    With ``run_dir`` the run writes config, logs, checkpoints and the policy there, holding
    the directory's lock (:class:`agents.rundir.RunLock`) throughout. A directory that
    already holds a run is refused unless ``resume=True``, which continues it from its
    latest checkpoint (its saved config must agree with ``config`` but for
    ``rundir.RESUMABLE_FIELDS``) and refuses a run without one unless ``start_if_new``
    (then it starts from scratch); every check runs before anything compiles
    (:func:`agents.rundir.check_run_dir`). ``started``: the ``time.perf_counter()`` the run's
    clock starts from (default: now; the CLI passes its start, before the env is built).
    ``on_chunk(env_steps, rows)`` is called after each log point (tests use it)."""
    started = time.perf_counter() if started is None else started
    if run_dir is None:
        return _train(config, None, False, progress, on_chunk, trainer, started)
    # first without writing anything: a refused run leaves no directory behind
    rundir.check_run_dir(run_dir, config, resume, start_if_new)
    os.makedirs(run_dir, exist_ok=True)
    with rundir.RunLock(run_dir):
        # again under the lock: another process may have started in the meantime
        continuing = rundir.check_run_dir(run_dir, config, resume, start_if_new)
        if not continuing and rundir.holds_run(run_dir):
            rundir.clear_outputs(run_dir)   # a run that never reached a checkpoint
        return _train(config, run_dir, continuing, progress, on_chunk, trainer, started)


def _train(config, run_dir, continuing, progress, on_chunk, trainer, started):
    # the checkpoint manager, the TensorBoard writer and the progress bar are closed
    # however the run ends: a finish, an exception, a Ctrl-C
    with contextlib.ExitStack() as closing:
        trainer = prepare(config) if trainer is None else trainer
        manager = logs = None
        done_steps, wall_before = 0, 0.0
        runs = None
        best = BestPolicies(trainer, run_dir) if config.eval_every else None
        spare_core = len(usable_cores()) > 1
        if progress:
            print("compiling the training program ...", file=sys.stderr, flush=True)
        compile_start = time.perf_counter()
        # A new run's chunk program compiles before the runs' state (the replay buffers)
        # exists, from its shapes: its compile is a cell's memory peak, and the buffers (1.2
        # GiB in a Humanoid cell) would sit under it (benchmarks/trainer_footprint.py). A
        # resumed run reads its checkpoint first, so that an unreadable one is refused before
        # the compile; sharded seeds compile for their placement, so after the init.
        if not continuing and trainer.seed_sharding is None:
            trainer.compile(trainer.abstract_runs())
        if run_dir is not None:
            rundir.clean_stranded(run_dir)
            write_json(os.path.join(run_dir, "config.json"), config.to_dict())
            manager = checkpoints.checkpointer(run_dir)
            closing.callback(manager.close)
            if continuing:
                best_abstract = None if best is None else [
                    run.learner.actor_params for run in trainer.abstract_runs()]
                runs, host, best_params = checkpoints.restore(manager, trainer, best_abstract)
                done_steps, wall_before = int(host["env_steps"]), float(host["wall_s"])
                if best is not None:
                    if best_params is not None and "best" in host:
                        best.restore(host["best"], jax.device_get(best_params))
                        # policy/best/ may hold a choice made after this checkpoint by the run
                        # that was killed: put the checkpoint's back
                        best.write()
                    else:
                        best.load_written()
            logs = MetricsLog(run_dir, done_steps)
            closing.callback(logs.close)
        # The evaluation program compiles, where this process has a second core, beside the
        # first chunks in a thread; on one core, threads would only share it: it then compiles
        # at the first evaluation. Compiles are timed apart, so that the time budget estimates
        # what a chunk or an evaluation costs without them.
        if runs is None:
            runs = trainer.init()
        trainer.compile(runs)   # a no-op where it compiled above
        if best is not None and spare_core and best.program is None:
            best.compile(runs, background=True)
        if progress:
            print(f"compiled it in {time.perf_counter() - compile_start:.0f} s",
                  file=sys.stderr, flush=True)

        per_chunk = config.iterations_per_log * config.num_envs
        # the budget is per run; the runs of one device take their turns (Trainer.runs_in_turn)
        budget_min = config.time_budget_min * trainer.runs_in_turn
        budget_s = 60.0 * budget_min
        bar = _ProgressBar(config.total_steps, done_steps, enabled=progress, budget_min=budget_min)
        closing.callback(bar.close)
        # the run's clock counts from `started`: building the env, init and the first compile
        # are part of what a run costs
        start = started
        last_checkpoint = done_steps
        # the latest durations of a chunk, an evaluation and a checkpoint: the estimates of the
        # next ones, so that the run ends within its budget rather than one chunk after it
        # (compiles not included: they are done by then)
        took = {"chunk": 0.0, "evaluate": 0.0, "save": 0.0}

        def out_of_time(wall: float, evaluating_now: bool = False) -> bool:
            if budget_s <= 0:
                return False
            evaluation = took["evaluate"]
            if best is not None and best.program is None and not evaluation:
                # no evaluation has run: its compile is still ahead, and costs about a chunk's
                evaluation = took["chunk"]
            left = budget_s - wall - (evaluation if evaluating_now else 0.0)
            # the final choice scores two actors on rescore_episodes more (BestPolicies.rescore)
            final_choice = 2 * evaluation * config.rescore_episodes / config.eval_episodes
            return left < took["chunk"] + evaluation + took["save"] + final_choice

        final = done_steps >= config.total_steps or out_of_time(wall_before)
        if final and done_steps < config.total_steps:
            warnings.warn(f"the run's time budget ({config.time_budget_min:g} min per run) is "
                          f"spent at {done_steps:,} env steps ({wall_before / 60:.1f} min by its "
                          "clock): nothing more trains; resume with a larger --time-budget-min "
                          "(it counts the run's whole clock) or 0 (no limit)", stacklevel=2)
        try:
            while not final:
                learning = done_steps >= config.learning_starts
                chunk_start = time.perf_counter()
                runs, accs = trainer.chunk(runs, learning, done_steps)
                accs = jax.device_get(accs)
                seconds = time.perf_counter() - chunk_start
                if learning or not took["chunk"]:   # the estimate: a training chunk's time
                    took["chunk"] = seconds
                done_steps += per_chunk
                wall = wall_before + time.perf_counter() - start
                # at the first log point on or after each multiple of eval_every, and at the end
                eval_due = best is not None and learning and (
                    done_steps // config.eval_every > (done_steps - per_chunk) // config.eval_every)
                # the last chunk: total_steps reached, or another chunk (with this evaluation, the
                # last one and its checkpoint) would not fit the time budget. It is evaluated,
                # checkpointed and saved as at total_steps.
                final = done_steps >= config.total_steps or out_of_time(wall, eval_due)
                rows = []
                for name, acc in zip(config.semantics, accs):
                    for i in range(config.seeds):
                        row = summarise(jax.tree.map(lambda x: x[i], acc), config, learning)
                        row.update(env_steps=done_steps, semantics=name, seed=config.seed + i,
                                   steps_per_s=per_chunk / seconds, wall_s=wall)
                        rows.append(row)
                if eval_due or (final and best is not None and learning):
                    eval_start = time.perf_counter()
                    compiled_before = best.compile_s
                    results = best.evaluate(runs, done_steps)
                    took["evaluate"] = time.perf_counter() - eval_start
                    if best.compile_s != compiled_before:   # it compiled the programs first
                        took["evaluate"] = max(took["evaluate"] - best.compile_s, 0.0)
                    runs, said = best.roll_back(runs, results, done_steps)
                    if final:   # the best and the last scored again on fresh episodes
                        said = said + best.rescore(runs, results, done_steps)
                    for line in said:
                        print(line, file=sys.stderr, flush=True)
                    flat = [r for per_seed in results for r in per_seed]
                    wall = wall_before + time.perf_counter() - start
                    for row, result in zip(rows, flat):
                        row.update({f"eval_{k}": v for k, v in result.items()}, wall_s=wall)
                if logs is not None:
                    for row in rows:
                        logs.write(row)
                    logs.flush()
                bar.update(done_steps, rows, per_chunk / seconds, wall)
                if on_chunk is not None:
                    on_chunk(done_steps, rows)
                due = config.checkpoint_every and done_steps - last_checkpoint >= \
                    config.checkpoint_every
                if manager is not None and (due or final):
                    save_start = time.perf_counter()
                    host = {"env_steps": done_steps, "wall_s": wall}
                    if best is not None:
                        host["best"] = best.host_state()
                    checkpoints.save(manager, done_steps, runs, host,
                                None if best is None else best.checkpoint_params(runs))
                    took["save"] = time.perf_counter() - save_start
                    last_checkpoint = done_steps
        except KeyboardInterrupt:
            raise TrainingInterrupted(done_steps, run_dir) from None
        if run_dir is not None:
            policies.save_policy(run_dir, trainer, runs, done_steps)
        return trainer, runs


def _progress_text(rows, wall: Optional[float] = None) -> str:
    """The latest log point in words: STL return per semantics (mean over seeds) and the
    last evaluation's SAT, MoS and DC, where there was one."""
    by_semantics: dict = {}
    for row in rows:
        by_semantics.setdefault(row["semantics"], []).append(row)
    parts = []
    for name, group in by_semantics.items():
        returns = np.array([r["stl_return"] for r in group], float)
        text = f"{name}: STL return " + (f"{np.nanmean(returns):.3g}"
                                         if np.isfinite(returns).any() else "-")
        evaluated = [r for r in group if r.get("eval_MoS") not in (None, "")]
        if evaluated:
            sat = np.mean([r["eval_SAT"] for r in evaluated])
            mos = np.mean([r["eval_MoS"] for r in evaluated])
            dc = np.mean([r["eval_DC"] for r in evaluated])
            text += (", eval SAT " + (f"{sat:.0%}" if np.isfinite(sat) else "–")
                     + f" MoS {mos:.3g} DC {dc:.3g}")
        parts.append(text)
    return "; ".join(parts) + (f" [{wall / 60:.1f} min]" if wall is not None else "")


class _ProgressBar:
    """A rich progress bar on a terminal: steps, steps/s, ETA, the latest mean returns and
    evaluation. Elsewhere (``nohup``, a batch job, a pipe) one plain line per log point on
    stdout, since a bar redrawn in place reads as nothing there."""

    def __init__(self, total: int, done: int, enabled: bool, budget_min: float = 0.0,
                 stream=None):
        self.progress = None
        self.stream = sys.stdout if stream is None else stream
        self.plain = enabled and not getattr(self.stream, "isatty", lambda: False)()
        self.total, self.last_eval = total, None
        if not enabled or self.plain:
            return
        from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                                   TimeElapsedColumn, TimeRemainingColumn)

        self.progress = Progress(TextColumn("train"), BarColumn(), MofNCompleteColumn(),
                                 TextColumn("{task.fields[rate]}"), TimeElapsedColumn(),
                                 TextColumn("ETA"), TimeRemainingColumn(),
                                 # the step-based ETA, unless the time budget ends it first
                                 TextColumn(f"(budget {budget_min:g} min)" if budget_min
                                            else ""),
                                 TextColumn("{task.fields[returns]}"))
        self.task = self.progress.add_task("train", total=total, completed=done,
                                           rate="", returns="")
        self.progress.start()

    def update(self, done: int, rows, rate: float, wall: Optional[float] = None) -> None:
        if any(r.get("eval_MoS") not in (None, "") for r in rows):
            self.last_eval = list(rows)
        shown = [dict(r, **{k: v for k, v in e.items() if k.startswith("eval_")})
                 for r, e in zip(rows, self.last_eval or rows)]
        if self.plain:
            print(f"steps {done:,}/{self.total:,}  {rate:,.0f} steps/s  "
                  + _progress_text(shown, wall), file=self.stream, flush=True)
            return
        if self.progress is None:
            return
        self.progress.update(self.task, completed=done, rate=f"{rate:,.0f} steps/s",
                             returns=_progress_text(shown))

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()
