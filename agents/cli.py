"""The ``jaxstl`` command line: ``monitor`` (from :mod:`jaxstl.cli`, which needs only the
engine), and ``train``, ``evaluate``, ``compare`` and ``render``, which need the RL stack
(``pip install "jaxstl[rl]"``) and say so when it is missing.

Every field of :class:`~agents.config.SACConfig` is a flag of ``train`` and ``compare``,
built from the dataclass's fields and their one-line docs.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import shlex
import sys
import time
from typing import Optional, Sequence

from agents.config import (PRESETS, ConfigError, SACConfig, canonical_env, config_from,
                           env_label, error_text)
from jaxstl import compile_cache, xla_cpu
from jaxstl.cli import CliError, Interrupted, add_monitor_command, run_command

__all__ = ["main", "build_parser", "add_train_arguments", "fields_given"]

# ---- command line ---------------------------------------------------------------------------


def _field_docs() -> dict:
    """Each config field's one-line help (``SACConfig``'s field metadata)."""
    from agents.config import SACConfig

    return {f.name: f.metadata.get("help", "") for f in dataclasses.fields(SACConfig)}


def _parse_field(field: dataclasses.Field, text):
    name = field.name
    default = field.default
    if isinstance(text, bool):   # a --flag/--no-flag
        return text
    try:
        if name in ("semantics",):
            if text.strip().lower() == "all":
                from agents.config import SEMANTICS_NAMES

                return tuple(SEMANTICS_NAMES)
            return tuple(s.strip() for s in text.split(",") if s.strip())
        if name in ("hidden_sizes", "critic_hidden_sizes"):
            return tuple(int(s) for s in text.split(",") if s.strip())
        if isinstance(default, bool):
            if text.lower() in ("1", "true", "yes", "on"):
                return True
            if text.lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError
        if name == "target_entropy":
            return None if text.lower() in ("none", "auto") else float(text)
        if isinstance(default, int):
            return int(text.replace("_", ""))
        if isinstance(default, float):
            return float(text)
        return text
    except ValueError:
        raise ConfigError(f"config field {name!r}: cannot read {text!r}") from None


_GROUP_TITLES = {
    "run": "run (what trains, where, for how long)",
    "algorithm": "algorithm (the learner and its hyperparameters)",
    "env": "env (the benchmark and its physics)",
    "evaluation": "evaluation during training (and the best policy)",
}


def add_train_arguments(parser: argparse.ArgumentParser, compare: bool = False) -> None:
    from agents.config import FIELD_GROUPS

    docs = _field_docs()
    groups = {name: parser.add_argument_group(title) for name, title in _GROUP_TITLES.items()}
    group_of = {field: name for name, fields in FIELD_GROUPS.items() for field in fields}
    run = groups["run"]
    run.add_argument("--preset", default="crossq", choices=sorted(PRESETS),
                        help="base configuration (default: crossq, sized for a 2-core CPU; "
                             "quick: SAC at the same scale; paper: the paper's SAC)")
    if compare:
        run.add_argument("--run-dir", help="where the experiment writes (default: "
                                           "runs/compare-ENV-TIME)")
    else:
        run.add_argument("--run-dir", help="where the run writes (default: runs/ENV-"
                                           "SEMANTICS-TIME); with --resume, the run to "
                                           "continue")
    run.add_argument("--resume", action="store_true",
                     help="continue the run in --run-dir from its latest checkpoint (its "
                          "config.json; --steps and --time-budget-min may extend it); "
                          "without it, a --run-dir that holds a run is refused")
    run.add_argument("--resume-or-start", action="store_true",
                     help="like --resume, but a run directory with no run, or with no "
                          "checkpoint yet, starts from scratch (for job schedulers that "
                          "rerun the same command)")
    run.add_argument("--no-progress", action="store_true",
                     help="no progress bar (or, off a terminal, no line per log point)")
    run.add_argument("--steps", dest="total_steps", metavar="N",
                     help="alias of --total-steps")
    for field in dataclasses.fields(SACConfig):
        flag = "--" + field.name.replace("_", "-")
        group = groups[group_of[field.name]]
        if field.name == "total_steps":
            group.add_argument(flag, dest="total_steps", help=docs.get(field.name))
        elif isinstance(field.default, bool):
            group.add_argument(flag, dest=field.name, action=argparse.BooleanOptionalAction,
                               default=None, help=docs.get(field.name))
        elif field.name == "env":
            group.add_argument(flag, dest="env", metavar="ENV", help=(
                f"{docs.get('env')} Choices: {', '.join(_env_names())}."))
            group.add_argument("--xml", dest="env", metavar="FILE", help=(
                "an env from any MJCF file (its actuators, sensors, joints and bodies; "
                "jaxstl envs --xml FILE lists its signals), or gym:NAME for gymnasium's "
                "own model of a benchmark (docs/your-robot.md)"))
        else:
            group.add_argument(flag, dest=field.name, metavar=_metavar(field),
                               help=docs.get(field.name))


_CHOICES = {"algorithm": "{sac,crossq}", "driver": "{scan,loop}",
            "spec_form": "{as-written,as-coded}", "backend": "{auto,mjx,generalized,...}",
            "semantics": "NAME[,NAME...]", "hidden_sizes": "N,N",
            "critic_hidden_sizes": "N,N", "ant_model": "{brax,gym-start}",
            "termination_value": "{zero,absorbing}"}


def _metavar(field: dataclasses.Field) -> str:
    """A short placeholder for --help: the field's choices, or its kind of value."""
    if field.name in _CHOICES:
        return _CHOICES[field.name]
    if isinstance(field.default, int):
        return "N"
    if isinstance(field.default, float) or field.name == "target_entropy":
        return "X"
    return "TEXT"


def _env_names() -> tuple:
    """The benchmarks' names, for --help (``envs.specs`` needs only the engine)."""
    try:
        from envs.specs import ENV_SPECS
    except ImportError:   # pragma: no cover - the engine is always installed
        return ()
    return tuple(ENV_SPECS)


def fields_given(args) -> dict:
    """The config fields set on the command line, parsed (ConfigError names a bad one)."""
    return {f.name: _parse_field(f, getattr(args, f.name)) for f in dataclasses.fields(SACConfig)
            if getattr(args, f.name, None) is not None}


def config_from_args(args) -> tuple[SACConfig, str, bool]:
    """``(config, run_dir, resume)``: a resumed run's config is its config.json with the
    resumable fields given on the command line (any other differing field is refused)."""
    given = fields_given(args)
    resume = args.resume or args.resume_or_start
    if resume and not args.run_dir:
        flag = "--resume" if args.resume else "--resume-or-start"
        raise ConfigError(f"{flag} needs --run-dir (the run to continue)")
    if resume and os.path.isfile(os.path.join(args.run_dir, "config.json")):
        from agents.rundir import load_config, resume_config

        config = resume_config(load_config(args.run_dir), given, args.run_dir)
        return config, args.run_dir, True
    env = given.pop("env", SACConfig.env)
    config = config_from(args.preset, env, **given)
    _say_what_spec_changed(args.preset, config, given)
    run_dir = args.run_dir or os.path.join(
        "runs", f"{env_label(config.env)}-{'-'.join(config.semantics)}-"
                f"{time.strftime('%Y%m%d-%H%M%S')}")
    return config, run_dir, resume


def _say_what_spec_changed(preset: str, config: SACConfig, given: dict) -> None:
    """``--spec`` switches the preset settings that are for the paper's specs (the spec
    form, and what ends a training episode and what it is then worth:
    agents.config.config_from): said on stderr, so that it is not silent."""
    from agents.config import is_own_model

    if not given.get("spec") or is_own_model(config.env):   # (a file's settings follow its spec)
        return
    preset_values = config_from(preset, config.env)
    changed = [f"{name} {getattr(config, name)!r} (the preset's: "
               f"{getattr(preset_values, name)!r})"
               for name in ("semantics", "spec_form", "terminate_when_unsafe",
                            "terminate_when_unsafe_from", "termination_value", "total_steps",
                            "spec_margin")
               if name not in given and getattr(config, name) != getattr(preset_values, name)]
    if changed:
        print(f"note: with --spec, {'; '.join(changed)}: the preset's settings are for the "
              "paper's specs (pass --semantics, --spec-form, --[no-]terminate-when-unsafe, "
              "--terminate-when-unsafe-from, --termination-value, --steps or --spec-margin "
              "to choose)",
              file=sys.stderr)


@contextlib.contextmanager
def _user_errors(*kinds):
    """Turn the errors a user's input causes (``kinds``) into a CliError: a message on
    stderr and exit status 2, not a traceback. A KeyError's message is its argument."""
    try:
        yield
    except kinds as err:
        raise CliError(error_text(err)) from None


@contextlib.contextmanager
def _resumable(args, run_dir: str, resume_command: str):
    """A Ctrl-C during training becomes one line: the env step it came at, the latest
    checkpoint, and the command that resumes (``jaxstl.cli.run_command``: exit 130)."""
    from agents.rundir import latest_checkpoint
    from agents.train import TrainingInterrupted

    try:
        yield
    except TrainingInterrupted as stop:
        saved = latest_checkpoint(run_dir)
        if saved is None:
            # nothing to resume from: the same command starts it again from scratch
            command = resume_command.replace("--resume", "--resume-or-start", 1)
            where = "no checkpoint yet"
        else:
            command, where = resume_command, f"the latest checkpoint is at {saved:,}"
        raise Interrupted(f"interrupted at env step {stop.env_steps:,} ({where}); resume "
                          f"with: {command}") from None


class _Renamed(argparse.Action):
    """A flag's old name, kept for one release: it sets the new flag's value (through
    ``convert``) and says, once, on stderr, which name to use."""

    def __init__(self, option_strings, dest, new: str, convert=None, **kwargs):
        self.new, self.convert = new, convert
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog}: {option_string} is deprecated and will be removed in the next "
              f"release; use {self.new}", file=sys.stderr)
        setattr(namespace, self.dest, values if self.convert is None else self.convert(values))


def _add_action_choice(parser, default_deterministic: bool, what: str) -> None:
    """``--deterministic`` / ``--stochastic``, one pair for every command that rolls out
    an actor (their defaults differ by purpose and are said in the help)."""
    pick = parser.add_mutually_exclusive_group()
    pick.add_argument("--deterministic", dest="deterministic", action="store_true",
                      default=default_deterministic,
                      help="the actor's mean action" + (" (default)" if default_deterministic
                                                        else ""))
    pick.add_argument("--stochastic", dest="deterministic", action="store_false",
                      help="actions sampled from the actor" + (
                          "" if default_deterministic else f" (default: {what})"))


def _check_episodes(args) -> None:
    if args.episodes < 1:
        raise CliError(f"--episodes must be positive, got {args.episodes}")


def cmd_train(args) -> int:
    """Raises ConfigError (or the KeyError/ValueError of envs.make) before any compile."""
    _need_rl("train")
    started = time.perf_counter()
    import jax

    from agents.best import last_below_best
    from agents.rundir import check_run_dir
    from agents.train import prepare, train

    config, run_dir, resume = config_from_args(args)
    check_run_dir(run_dir, config, resume, start_if_new=args.resume_or_start)
    trainer = prepare(config)   # a ConfigError names what the env or spec gets wrong
    print(f"training {config.env} with {', '.join(config.semantics)} x {config.seeds} seed(s), "
          f"{config.total_steps:,} env steps each"
          + (f" or {config.time_budget_min:g} minutes each, whichever ends first"
             if config.time_budget_min else "")
          + f", on {jax.devices()[0].platform}; "
          f"run directory {run_dir}", file=sys.stderr)
    with _resumable(args, run_dir, f"jaxstl train --resume --run-dir {shlex.quote(run_dir)}"):
        train(config, run_dir, resume=resume, progress=not args.no_progress, trainer=trainer,
              start_if_new=args.resume_or_start, started=started)
    print(f"done: policy in {os.path.join(run_dir, 'policy')}, metrics in "
          f"{os.path.join(run_dir, 'metrics.csv')}", file=sys.stderr)
    _say_if_last_fell(last_below_best(run_dir))
    return 0


def _say_if_last_fell(lines) -> None:
    """Say which last policies fell below their best (agents.best.HOLD_BAND)."""
    for line in lines:
        print(f"note: {line}", file=sys.stderr)


def _need_rl(command: str) -> None:
    """Refuse, with the install line, a command whose RL stack is not installed."""
    import importlib.util

    missing = [m for m in _RL_MODULES if importlib.util.find_spec(m) is None]
    if missing:
        raise CliError(f"`jaxstl {command}` needs the rl extra ({', '.join(missing)} "
                       "missing): pip install 'jaxstl[rl]' (from a checkout: "
                       "pip install -e '.[rl]')")


_RL_MODULES = ("brax", "mujoco", "flax", "optax", "orbax.checkpoint", "gymnasium",
               "tensorboardX", "rich", "matplotlib")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxstl", description="Signal Temporal Logic robustness and STL-driven RL in JAX.")
    sub = parser.add_subparsers(dest="command", required=True)
    add_monitor_command(sub)

    trn = sub.add_parser(
        "train", help="train a controller (CrossQ or SAC) on an env's STL reward",
        usage="jaxstl train [--env ENV] [--steps N] [--run-dir DIR] [--resume] [options]",
        description="Train controllers on the online STL robustness reward: every "
                    "semantics and seed given in one compiled program. Each config field "
                    "has a flag; --preset picks the base (crossq: the default, sized for a "
                    "2-core CPU; quick: SAC at the same scale; paper: the paper's 1M-step "
                    "SAC).")
    add_train_arguments(trn)
    trn.set_defaults(func=cmd_train)

    ev = sub.add_parser(
        "evaluate", help="roll out a trained policy and compute the paper's metrics",
        description="Roll out every policy of a training run (each semantics and seed) on "
                    "N vmapped episodes and report CC, cc_code, DC, MoS, SAT and DR (see "
                    "agents/evaluate.py), beside a uniformly random policy; writes "
                    "evaluation.json and evaluation.csv (per episode) into RUN_DIR/eval-POLICY.")
    ev.add_argument("run_dir", help="a run directory written by `jaxstl train`")
    ev.add_argument("--episodes", type=int, default=100,
                    help="episodes per policy (100); --eval-episodes, like every eval_ "
                         "field, is about the evaluations during training")
    _add_action_choice(ev, False, "as the paper")
    ev.add_argument("--eval-seed", type=int, default=0, metavar="N",
                    help="seed of the evaluation's own random stream (0); never a training "
                         "seed's stream")
    ev.add_argument("--seed", dest="eval_seed", type=int, action=_Renamed,
                    new="--eval-seed", help=argparse.SUPPRESS)
    ev.add_argument("--out", help="output directory (default: RUN_DIR/eval-POLICY)")
    ev.add_argument("--terminate-when-unhealthy", action=argparse.BooleanOptionalAction,
                    default=False,
                    help="gym's unhealthy termination during the evaluation (default: off, "
                         "the paper's protocol: a fall is a violation the spec sees, whatever "
                         "the run trained with)")
    ev.add_argument("--termination", dest="terminate_when_unhealthy", action=_Renamed,
                    new="--[no-]terminate-when-unhealthy", choices=("off", "on", "run"),
                    convert={"off": False, "on": True, "run": None}.get, help=argparse.SUPPRESS)
    ev.add_argument("--spec", metavar="TEXT",
                    help="score the episodes on this spec instead of the one the run trained "
                         "on (its safety part: --safety, default its always part)")
    ev.add_argument("--safety", metavar="TEXT", help="the safety part SAT scores")
    ev.add_argument("--score-spec", dest="spec", action=_Renamed, new="--spec",
                    help=argparse.SUPPRESS)
    ev.add_argument("--score-safety", dest="safety", action=_Renamed, new="--safety",
                    help=argparse.SUPPRESS)
    ev.add_argument("--solver-iterations", type=int, metavar="N",
                    help="roll out under this many MJX solver iterations (default: as the run "
                         "trained)")
    ev.add_argument("--ls-iterations", type=int, metavar="N",
                    help="... and this many line-search iterations (default: as the run)")
    ev.add_argument("--policy", choices=("last", "best"), default="last",
                    help="the last actors (policy/) or the best ones kept by the evaluations "
                         "during training (policy/best/)")
    ev.set_defaults(func=cmd_evaluate)

    cmp_ = sub.add_parser(
        "compare", help="the paper's experiment: train every semantics, evaluate, tabulate",
        usage="jaxstl compare [--env ENV] [--steps N] [--seeds N] [--run-dir DIR] [--resume] "
              "[options]",
        description="Train SAC under each semantics (one compiled program; resumes from the "
                    "run directory's checkpoints), evaluate every policy, and write the "
                    "paper's Table 4 layout (table.md, table.csv) beside the paper's "
                    "numbers, plus learning curves, robustness traces and metric bars "
                    "(PNG and SVG). Every `jaxstl train` flag applies.")
    add_train_arguments(cmp_, compare=True)
    cmp_.add_argument("--episodes", type=int, default=100,
                      help="episodes per policy of the final evaluation (100); "
                           "--eval-episodes is about the evaluations during training")
    _add_action_choice(cmp_, False, "as the paper")
    cmp_.set_defaults(func=cmd_compare)

    ren = sub.add_parser(
        "render", help="a GIF of one episode of a trained policy, robustness beside it",
        description="Roll out one episode of a run's policy and write a GIF of it with the "
                    "spec's online robustness drawn beside it. Needs MuJoCo offscreen "
                    "rendering (EGL, or OSMesa: apt-get install libosmesa6).")
    ren.add_argument("run_dir", help="a run directory written by `jaxstl train`")
    ren.add_argument("--semantics", help="which policy of the run (default: its first)")
    ren.add_argument("--policy", choices=("last", "best"), default="last",
                     help="the last actors (default) or the best ones kept during training")
    ren.add_argument("--seed", type=int, metavar="N",
                     help="the training seed whose policy (default: the run's first)")
    ren.add_argument("--seed-index", dest="seed_index", type=int, action=_Renamed,
                     new="--seed (the training seed itself)", help=argparse.SUPPRESS)
    ren.add_argument("--episode-length", type=int, metavar="N",
                     help="the episode's steps (default: the run's scored episode length)")
    ren.add_argument("--steps", dest="episode_length", type=int, action=_Renamed,
                     new="--episode-length", help=argparse.SUPPRESS)
    _add_action_choice(ren, True, "")
    ren.add_argument("--out", help="the GIF's path (default: RUN_DIR/episode-SEM.gif)")
    ren.set_defaults(func=cmd_render)

    env_cmd = sub.add_parser(
        "envs", help="the benchmarks: their specs, action sizes and the signals a spec may read",
        description="List the benchmarks (and their paper specs); with ENV, that env's "
                    "signals with their units and meanings, its spec, safety part and action "
                    "size: what a --spec may read.")
    env_cmd.add_argument("env", nargs="?", metavar="ENV", help="one env to describe")
    env_cmd.add_argument("--xml", metavar="FILE",
                         help="an MJCF file (or gym:NAME): its signals with their units, its "
                              "observation layout, actions and defaults")
    env_cmd.set_defaults(func=cmd_envs)

    plo = sub.add_parser(
        "plot", help="learning curves of runs (SAT, MoS, DC, STL return) as a PNG",
        description="Draw the learning curves of one or several run directories: the "
                    "evaluations during training (SAT, MoS, DC) and the episode STL return, "
                    "against env steps and against the run's clock, one colour per run and "
                    "semantics.")
    plo.add_argument("run_dirs", nargs="+", metavar="RUN", help="run directories")
    plo.add_argument("--out", default="curves.png",
                     help="the figure (.png, .svg or .pdf; default curves.png)")
    plo.add_argument("--label", action="append",
                     help="a legend label per run, in order (default: directory names)")
    plo.add_argument("--title", default="", help="figure title")
    plo.set_defaults(func=cmd_plot)

    swp = sub.add_parser(
        "sweep", allow_abbrev=False,
        help="a grid of compare cells (envs x seeds) on Ray: this machine or a cluster",
        usage="jaxstl sweep --env ENV[,ENV...] --seeds 1-3 --run-dir DIR [--address ADDR] "
              "[--cpus-per-cell N] [compare flags]\n       jaxstl sweep --status DIR",
        description="Run every (env, seed) of a grid as one `jaxstl compare` cell (all the "
                    "named semantics in one program) in DIR/ENV-seedN, each a Ray task with "
                    "its cores and memory: on a Ray cluster started here for the sweep (the "
                    "default) or on the one at --address. A finished cell is not started "
                    "again, a cell whose worker died is retried and resumes from its "
                    "checkpoint, a cell refused on its input is reported and the others go "
                    "on. Every other flag goes to each cell's `jaxstl compare` "
                    "(docs/sweeps.md).")
    swp.add_argument("--env", default="", metavar="ENV[,ENV...]",
                     help="the envs of the grid (benchmarks, module:function or gym:NAME)")
    swp.add_argument("--xml", action="append", default=[], metavar="FILE",
                     help="an MJCF file as one more env of the grid (repeatable)")
    swp.add_argument("--seeds", default="0", metavar="SEEDS",
                     help="the seeds of the grid: 1-3, 0,2,5 or 0-2,7 (default 0)")
    swp.add_argument("--run-dir", help="the sweep's directory: a cell per ENV-seedN in it (on "
                                       "a cluster: a path every node sees)")
    swp.add_argument("--address", default=None,
                     help="a running Ray cluster to join (auto, or HOST:PORT); default: "
                          "start one on this machine for the sweep")
    swp.add_argument("--cpus-per-cell", type=int, default=1,
                     help="cores per cell, each cell pinned to its own (default 1)")
    swp.add_argument("--gpus-per-cell", type=float, default=0.0,
                     help="GPUs per cell (a cell per GPU: 1; default 0)")
    swp.add_argument("--memory-per-cell", type=float, default=None, metavar="GIB",
                     help="memory Ray reserves per cell (default: the cell's replay buffers "
                          "plus 3 GiB for its compiles)")
    swp.add_argument("--retries", type=int, default=3,
                     help="times a cell whose worker or process died is started again (3)")
    swp.add_argument("--no-progress", action="store_true",
                     help="no table of the cells while they run, only the summary")
    swp.add_argument("--status", metavar="DIR",
                     help="print the table of the sweep in DIR from its directories and exit")
    swp.set_defaults(func=cmd_sweep)
    return parser


def _cell_flags(cell_args: Sequence[str]) -> tuple[str, dict]:
    """A sweep's flags for its cells, parsed as ``jaxstl compare``'s (every train flag
    applies): ``(preset, the config fields they set)``. A flag compare does not know, a
    value a field cannot take, or a flag the sweep sets itself is a CliError."""
    import io

    from agents.sweep import OWN_FLAGS

    own = [a.split("=", 1)[0] for a in cell_args if a.split("=", 1)[0] in OWN_FLAGS]
    if own:
        raise CliError(f"{own[0]} is set by the sweep for each cell (use --env, --xml, "
                       "--seeds and --run-dir of jaxstl sweep)")
    said = io.StringIO()
    try:
        with contextlib.redirect_stderr(said):
            parsed = build_parser().parse_args(["compare", *cell_args])
    except SystemExit:
        lines = [line for line in said.getvalue().splitlines() if line.strip()]
        message = lines[-1].split("error: ", 1)[-1] if lines else "cannot read the flags"
        raise CliError(f"the flags for each cell: {message}") from None
    _check_episodes(parsed)
    return parsed.preset, fields_given(parsed)


def cmd_sweep(args) -> int:
    from rich.console import Console

    from agents import sweep

    if args.status:
        if args.cell_args or args.env or args.xml:
            raise CliError("--status reads a sweep's directory and takes no other flags")
        rows = sweep.read_sweep(args.status)
        Console(width=200).print(sweep.render_table(rows, title=f"sweep {args.status}"))
        print("\n".join(sweep.summary_lines(rows)))
        return 0
    if not args.run_dir:
        raise CliError("--run-dir is required (the sweep's directory; a cell per ENV-seedN "
                       "in it)")
    envs = [e.strip() for e in args.env.split(",") if e.strip()]
    envs += [os.path.abspath(f) if f.lower().endswith(".xml") else f for f in args.xml]
    if not envs:
        raise CliError("--env (or --xml) is required: the envs of the grid")
    import importlib.util

    if importlib.util.find_spec("ray") is None:
        raise CliError("`jaxstl sweep` needs Ray: pip install 'jaxstl[sweep]' (from a "
                       "checkout: pip install -e '.[rl,sweep]')")
    seeds = sweep.parse_seeds(args.seeds)
    preset, fields = _cell_flags(args.cell_args)     # the whole grid's flags: before Ray
    rows = sweep.sweep(envs, seeds, args.cell_args, args.run_dir, preset=preset,
                       fields=fields, address=args.address,
                       cpus_per_cell=args.cpus_per_cell, gpus_per_cell=args.gpus_per_cell,
                       memory_per_cell=args.memory_per_cell, retries=args.retries,
                       progress=not args.no_progress,
                       command=shlex.join(["jaxstl", *args.argv]))
    print("\n".join(sweep.summary_lines(rows)))
    print(f"cells in {args.run_dir}; jaxstl sweep --status {shlex.quote(args.run_dir)} "
          "shows them; python benchmarks/table4.py "
          f"{shlex.quote(args.run_dir)} tabulates them")
    return 0 if all(r["state"] == "done" for r in rows) else 1


def cmd_envs(args) -> int:
    """Needs only the engine: the specs and signal tables are plain data."""
    from envs.mjcf import is_mjcf_name
    from envs.specs import ENV_SPECS, SPEC_FORMS

    if args.xml is not None or (args.env is not None and is_mjcf_name(args.env)):
        return _describe_robot(args.xml or args.env)
    if args.env is None:
        width = max(map(len, ENV_SPECS))
        print(f"{'env':{width}}  actions  spec (the paper's, as written)")
        for name, spec in ENV_SPECS.items():
            print(f"{name:{width}}  {spec.action_size:7d}  {spec.spec}")
        print("\njaxstl envs ENV: its signals; jaxstl train --env ENV --spec TEXT: your own spec")
        print("jaxstl envs --xml FILE: the signals of any MJCF file (gym:NAME: gymnasium's "
              "model of a benchmark); jaxstl train --xml FILE: train on it")
        return 0
    spec = ENV_SPECS.get(args.env.lower())
    if spec is None:
        raise CliError(f"unknown env {args.env!r}; choose one of {', '.join(ENV_SPECS)}")
    print(f"{spec.name} (gymnasium {spec.gym_id}, Brax {spec.brax_name}): {spec.action_size} "
          "actions in [-1, 1]")
    print(f"  spec:     {spec.spec}")
    print(f"  safety:   {spec.safety or 'none (SAT is not defined)'}")
    print(f"  as coded: {spec.formula_as(SPEC_FORMS[1])}")
    print("  signals:")
    width = max(map(len, spec.signal_doc))
    for name, meaning in spec.signal_doc.items():
        print(f"    {name:{width}}  {meaning}")
    return 0


def _describe_robot(name: str) -> int:
    """``jaxstl envs --xml FILE``: what a spec on the file may read, and the env it makes."""
    _need_rl("envs --xml")
    from envs.mjcf import load_robot

    with _user_errors(ValueError):
        robot = load_robot(name)
    m = robot.mj_model
    where = "" if robot.path == name else f" ({robot.path})"
    print(f"{name}{where}: {m.nu} action{'s' * (m.nu != 1)} in [-1, 1], scaled to each actuator's "
          f"ctrlrange; physics step {m.opt.timestep:g} s, {robot.frame_skip} per control "
          f"step (control period {m.opt.timestep * robot.frame_skip:g} s); reset noise "
          f"+-{robot.reset_noise_scale:g} on qpos and qvel")
    print(f"  spec:       {robot.spec or 'none in the file (pass --spec)'}")
    if robot.safety:
        print(f"  safety:     {robot.safety}")
    if robot.keyframes:
        print(f"  keyframes:  {', '.join(robot.keyframes)} (--keyframe NAME)")
    layout = ", ".join(f"{what}: {size}" for what, size in robot.observation_layout)
    print(f"  observation ({sum(size for _, size in robot.observation_layout)}): {layout}")
    print("  signals:")
    width = max(len(s.name) for s in robot.signals)
    unit_width = max(len(s.unit) for s in robot.signals)
    for s in robot.signals:
        print(f"    {s.name:{width}}  {s.unit:{unit_width}}  {s.meaning}")
    for sensor, kind, lost in robot.dropped_sensors:
        print(f"  not available: sensor {sensor!r} ({kind}, which MJX cannot compute): "
              f"{', '.join(lost)}")
    for signal, why in robot.left_out:
        print(f"  left out: {signal} ({why})")
    return 0


def cmd_plot(args) -> int:
    """Reads CSVs and draws: matplotlib is all it needs of the RL stack."""
    import importlib.util

    if importlib.util.find_spec("matplotlib") is None:
        raise CliError("`jaxstl plot` needs matplotlib: pip install matplotlib (or the rl "
                       "extra: pip install 'jaxstl[rl]')")
    from agents.plot import plot_runs

    with _user_errors(ValueError):   # RunDirError included: a damaged or older metrics.csv
        path = plot_runs(args.run_dirs, args.out, args.label, args.title)
    print(f"wrote {path}")
    return 0


def cmd_render(args) -> int:
    from agents.render import RenderUnavailable, choose_gl_platform

    if args.episode_length is not None and args.episode_length < 1:
        raise CliError(f"--episode-length must be positive, got {args.episode_length}")
    from agents.rundir import policy_file

    path = policy_file(args.run_dir, args.policy)
    if not os.path.isfile(path):
        raise CliError(f"{args.run_dir} has no saved {args.policy} policy "
                       f"({os.path.relpath(path, args.run_dir)})")
    if "mujoco" not in sys.modules:
        choose_gl_platform()
    from agents.render import render_run

    with _user_errors(RenderUnavailable, ValueError, IndexError):
        path = render_run(args.run_dir, out=args.out, semantics=args.semantics,
                          seed=args.seed, seed_index=getattr(args, "seed_index", None),
                          steps=args.episode_length, deterministic=args.deterministic,
                          which=args.policy)
    print(f"wrote {path}")
    return 0


def cmd_compare(args) -> int:
    _check_episodes(args)
    from agents.compare import compare
    from agents.config import SEMANTICS_NAMES

    # only the user's input is a one-line error (a ConfigError, which compare raises for
    # every check it makes before training); a failure after that keeps its traceback
    given = fields_given(args)
    env = canonical_env(given.pop("env", "hopper"))
    semantics = given.pop("semantics", SEMANTICS_NAMES)
    steps = given.pop("total_steps", None)
    seeds = given.pop("seeds", 1)
    run_dir = args.run_dir or os.path.join(
        "runs", f"compare-{env_label(env)}-{time.strftime('%Y%m%d-%H%M%S')}")
    again = shlex.join(["jaxstl", *args.argv] + ([] if args.run_dir else ["--run-dir", run_dir]))
    resume = again if "--resume" in args.argv else f"{again} --resume"
    chosen = {**given, "semantics": tuple(semantics)}   # compare names its semantics itself
    _say_what_spec_changed(args.preset, config_from(args.preset, env, **chosen), chosen)
    with _resumable(args, run_dir, resume):
        compare(env, semantics, steps, seeds, run_dir, episodes=args.episodes,
                preset=args.preset, deterministic=args.deterministic,
                progress=not args.no_progress, resume=args.resume,
                start_if_new=args.resume_or_start, **given)
    with open(os.path.join(run_dir, "table.md")) as fh:
        print(fh.read())
    print(f"table, plots and per-episode metrics in {run_dir}")
    from agents.best import last_below_best

    _say_if_last_fell(last_below_best(run_dir))
    return 0


def cmd_evaluate(args) -> int:
    _check_episodes(args)
    from agents.config import describe_solver, solver_options
    from agents.evaluate import evaluate
    from agents.metrics import EVALUATE_SHOWN

    # evaluate raises a ConfigError (or RunDirError) for everything the input gets wrong,
    # before any rollout; a failure after that keeps its traceback
    summary = evaluate(args.run_dir, episodes=args.episodes,
                       score_spec=args.spec, score_safety=args.safety,
                       deterministic=args.deterministic, seed=args.eval_seed, out=args.out,
                       which=args.policy,
                       solver=solver_options(args.solver_iterations, args.ls_iterations),
                       terminate_when_unhealthy=args.terminate_when_unhealthy)
    from rich.console import Console
    from rich.table import Table

    shown = EVALUATE_SHOWN
    table = Table(title=f"{summary['env']}: {summary['episodes']} episodes per policy "
                        f"({args.policy} policy), "
                        f"{'deterministic' if args.deterministic else 'stochastic'} actions; "
                        f"scored on {summary['spec']}"
                        + (f" (SAT: {summary['safety']})" if summary["safety"] else "")
                        + (f"; MJX solver {describe_solver(summary['solver'])}"
                           if isinstance(summary["solver"], dict) else ""))
    table.add_column("policy")
    for m in shown:
        table.add_column(m, justify="right")
    for label, result in summary["results"].items():
        cells = []
        for m in shown:
            r = result[m]
            if r["mean"] is None:
                cells.append("n/a")
            elif m == "SAT":
                cells.append(f"{r['count']}/{summary['episodes']}")
            else:
                cells.append(f"{r['mean']:.3g} ± {r['std']:.2g}")
        table.add_row(label, *cells)
    Console(width=200).print(table)
    from agents.best import compare_evaluations
    from agents.rundir import evaluation_dir, evaluation_file

    print(f"evaluation.json and evaluation.csv in "
          f"{args.out or evaluation_dir(args.run_dir, args.policy)}")
    # the last policies against the best ones, where both were scored alike
    other = "best" if args.policy == "last" else "last"
    path = evaluation_file(args.run_dir, other, "evaluation.json")
    if os.path.isfile(path):
        with open(path) as fh:
            theirs = json.load(fh)
        pair = (summary, theirs) if args.policy == "last" else (theirs, summary)
        _say_if_last_fell(compare_evaluations(*pair))
    return 0




def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args, rest = parser.parse_known_args(argv)
    if args.command == "sweep":
        args.cell_args = rest   # each cell's compare flags (checked by agents.sweep.plan)
    elif rest:
        parser.parse_args(argv)   # argparse's own message for the flags it does not know
    args.argv = argv   # the command as typed: what an interrupted compare resumes with
    if args.command not in ("monitor", "envs", "plot"):   # plot checks its one need itself
        command = args.func

        def needing_rl(a):
            _need_rl(a.command)
            # these compile MJX envs and trainers: with XLA's CPU settings for programs that
            # large (jaxstl.xla_cpu), and kept for the next run
            xla_cpu.apply()
            compile_cache.enable()
            return command(a)

        args.func = needing_rl
    return run_command(args, errors=(ConfigError,))


if __name__ == "__main__":
    sys.exit(main())
