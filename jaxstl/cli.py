"""The ``jaxstl`` command line.

``jaxstl monitor SPEC FILE.csv``: robustness of a spec over a CSV trace, offline
(rho(phi, t) for every t) or online (the reward trace), under one or several
semantics, printed as a table or written to ``--out`` as CSV.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import tempfile
from typing import Optional, Sequence

TIME_COLUMNS = ("t", "time")


class CliError(Exception):
    """A user error: printed as one clear line, exit status 2."""


def read_csv_signals(path: str, needed: Sequence[str]) -> tuple[dict, Optional[list], str | None]:
    """Read a CSV with a header row: the needed columns as float lists, plus the time
    column (``t`` or ``time``, when present and not a signal) checked for unit steps."""
    if not os.path.isfile(path):
        raise CliError(f"no such file: {path}")
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise CliError(f"{path} is empty (expected a header row of signal names)") from None
        header = [h.strip() for h in header]
        if len(set(header)) != len(header):
            dup = sorted({h for h in header if header.count(h) > 1})
            raise CliError(f"{path}: duplicate column name(s) {', '.join(dup)}")
        missing = [n for n in needed if n not in header]
        if missing:
            raise CliError(f"{path} has no column {missing[0]!r} that the spec reads "
                           f"(columns: {', '.join(header)})")
        time_col = next((c for c in TIME_COLUMNS if c in header and c not in needed), None)
        wanted = list(needed) + ([time_col] if time_col else [])
        index = {n: header.index(n) for n in wanted}
        columns: dict[str, list] = {n: [] for n in wanted}
        for lineno, row in enumerate(reader, start=2):
            if not row or all(not cell.strip() for cell in row):
                continue  # tolerate blank lines
            if len(row) != len(header):
                raise CliError(f"{path}, line {lineno}: {len(row)} cells, expected {len(header)}")
            for n in wanted:
                cell = row[index[n]].strip()
                try:
                    value = float(cell)
                except ValueError:
                    value = math.nan
                if not math.isfinite(value):
                    raise CliError(f"{path}, line {lineno}, column {n!r}: {cell!r} is not a "
                                   "finite number")
                columns[n].append(value)
    length = len(next(iter(columns.values()))) if columns else 0
    if length == 0:
        raise CliError(f"{path} has a header but no data rows")
    times = None
    if time_col:
        times = columns.pop(time_col)
        for k in range(1, len(times)):
            if abs(times[k] - times[k - 1] - 1.0) > 1e-9:
                raise CliError(f"{path}, line {k + 2}: time column {time_col!r} goes from "
                               f"{times[k - 1]:g} to {times[k]:g}; one sample is one time unit, "
                               "so it must step by exactly 1")
    return columns, times, time_col


def parse_params(items: Sequence[str], names: Sequence[str]) -> dict:
    """``--param sss.eta=10`` -> {"sss": {"eta": 10.0}}."""
    params: dict[str, dict] = {}
    for item in items:
        key, eq, value = item.partition("=")
        sem, dot, field = key.partition(".")
        if not (eq and dot and sem and field):
            raise CliError(f"--param {item!r}: expected SEMANTICS.NAME=VALUE, e.g. sss.eta=300")
        if sem not in names:
            raise CliError(f"--param {item!r}: semantics {sem!r} is not among those selected "
                           f"({', '.join(names)})")
        try:
            params.setdefault(sem, {})[field] = float(value)
        except ValueError:
            raise CliError(f"--param {item!r}: {value!r} is not a number") from None
    return params


def write_csv_atomically(path: str, header: Sequence[str], rows) -> None:
    """Write to a temporary file beside ``path`` and rename it into place, so that an
    interrupted write never leaves a half-written file."""
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise CliError(f"cannot write {path}: no such directory {directory}")
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".jaxstl-", suffix=".csv.tmp")
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(header)
            writer.writerows(rows)
        # mkstemp creates the file private (0600); give it the usual permissions
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def cmd_monitor(args) -> int:
    # Everything is validated before anything is computed or compiled.
    from jaxstl.parser import ParseError, parse
    from jaxstl.semantics import SEMANTICS, semantics

    try:
        phi = parse(args.spec)
    except ParseError as err:
        raise CliError(f"bad spec: {err}") from None
    names = SEMANTICS if args.semantics in (None, "all") else tuple(
        s.strip() for s in args.semantics.split(",") if s.strip())
    for name in names:
        if name not in SEMANTICS:
            raise CliError(f"unknown semantics {name!r}; choose from {', '.join(SEMANTICS)} "
                           "or 'all'")
    params = parse_params(args.param or [], names)
    try:
        sems = [semantics(n, **params.get(n, {})) for n in names]
    except ValueError as err:
        raise CliError(str(err)) from None
    if not phi.signals:
        raise CliError("the spec reads no signal, so there is nothing to monitor")
    columns, times, _ = read_csv_signals(args.file, phi.signals)

    import numpy as np

    from jaxstl.offline import robustness
    from jaxstl.online import Monitor

    signals = {k: np.asarray(v, np.float64) for k, v in columns.items()}
    results = []
    for sem in sems:
        if args.mode == "online":
            values = Monitor(phi, sem).run(signals)
        else:
            values = robustness(phi, signals, sem)
        results.append(np.asarray(values, np.float64))
    length = len(next(iter(columns.values())))
    ts = times if times is not None else list(range(length))
    header = ["t"] + [s.name for s in sems]
    rows = [[_fmt(ts[i])] + [_fmt(r[i]) for r in results] for i in range(length)]
    if args.out:
        write_csv_atomically(args.out, header, rows)
        print(f"wrote {length} rows x {len(sems)} semantics ({args.mode}) to {args.out}")
    else:
        print(f"# {args.mode} robustness of {phi}")
        widths = [max(len(h), 12) for h in header]
        print("  ".join(h.rjust(w) for h, w in zip(header, widths)))
        for row in rows:
            print("  ".join(c.rjust(w) for c, w in zip(row, widths)))
    return 0


def _fmt(x) -> str:
    x = float(x)
    if not math.isfinite(x):
        return str(x)
    if x == int(x) and abs(x) < 1e15:
        return str(int(x))
    return f"{x:.6g}"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxstl", description="Signal Temporal Logic robustness and STL-driven RL in JAX.")
    sub = parser.add_subparsers(dest="command", required=True)
    mon = sub.add_parser(
        "monitor", help="robustness of a spec over a CSV trace",
        description="Robustness of an STL spec over a CSV file with one column per signal "
                    "(an optional 't' or 'time' column must step by 1).")
    mon.add_argument("spec", help='the STL formula, e.g. "eventually[0,10](v > 0.5)"')
    mon.add_argument("file", help="CSV file with a header row naming the signals")
    mon.add_argument("--mode", choices=("offline", "online"), default="offline",
                     help="offline: rho(phi, t) for every t (default); online: the reward "
                          "trace (future operators read as past ones)")
    mon.add_argument("--semantics", default="all",
                     help="comma-separated semantics, or 'all' (default): "
                          "classical,agm,lse,softmax,sss")
    mon.add_argument("--param", action="append", metavar="SEM.NAME=VALUE",
                     help="a semantics parameter, e.g. --param sss.eta=300 (repeatable)")
    mon.add_argument("--out", help="write a CSV (columns t and one per semantics) here "
                                   "instead of printing a table")
    mon.set_defaults(func=cmd_monitor)

    from agents.run import add_train_arguments

    trn = sub.add_parser(
        "train", help="train SAC on an env's STL reward",
        description="Train SAC controllers on the online STL robustness reward: every "
                    "semantics and seed given in one compiled program. Each config field "
                    "has a flag; --preset picks the base (quick: sized for a 2-core CPU; "
                    "paper: the paper's 1M-step SAC).")
    add_train_arguments(trn)
    trn.set_defaults(func=cmd_train)

    ev = sub.add_parser(
        "evaluate", help="roll out a trained policy and compute the paper's metrics",
        description="Roll out every policy of a training run (each semantics and seed) on "
                    "N vmapped episodes and report CC, cc_code, DC, MoS, SAT and DR (see "
                    "agents/evaluate.py), beside a uniformly random policy; writes "
                    "evaluation.json and evaluation.csv (per episode).")
    ev.add_argument("run_dir", help="a run directory written by `jaxstl train`")
    ev.add_argument("--episodes", type=int, default=100, help="episodes per policy (100)")
    ev.add_argument("--deterministic", action="store_true",
                    help="the actor's mean action (default: sampled, as the paper)")
    ev.add_argument("--seed", type=int, default=0, help="evaluation seed")
    ev.add_argument("--out", help="output directory (default: the run directory)")
    ev.set_defaults(func=cmd_evaluate)

    cmp_ = sub.add_parser(
        "compare", help="the paper's experiment: train every semantics, evaluate, tabulate",
        description="Train SAC under each semantics (one compiled program; resumes from the "
                    "run directory's checkpoints), evaluate every policy, and write the "
                    "paper's Table 4 layout (table.md, table.csv) beside the paper's "
                    "numbers, plus learning curves, robustness traces and metric bars "
                    "(PNG and SVG). Every `jaxstl train` flag applies.")
    add_train_arguments(cmp_, compare=True)
    cmp_.add_argument("--episodes", type=int, default=100,
                      help="evaluation episodes per policy (100)")
    cmp_.add_argument("--deterministic", action="store_true",
                      help="evaluate the actors' mean actions (default: sampled)")
    cmp_.set_defaults(func=cmd_compare)

    ren = sub.add_parser(
        "render", help="a GIF of one episode of a trained policy, robustness beside it",
        description="Roll out one episode of a run's policy and write a GIF of it with the "
                    "spec's online robustness drawn beside it. Needs MuJoCo offscreen "
                    "rendering (EGL, or OSMesa: apt-get install libosmesa6).")
    ren.add_argument("run_dir", help="a run directory written by `jaxstl train`")
    ren.add_argument("--semantics", help="which policy of the run (default: its first)")
    ren.add_argument("--seed-index", type=int, default=0, help="which seed's policy (0)")
    ren.add_argument("--steps", type=int, help="at most this many steps (default: the "
                                               "episode length)")
    ren.add_argument("--stochastic", action="store_true", help="sample actions")
    ren.add_argument("--out", help="the GIF's path (default: RUN_DIR/episode-SEM.gif)")
    ren.set_defaults(func=cmd_render)
    return parser


def cmd_render(args) -> int:
    from agents.render import RenderUnavailable, choose_gl_platform

    if args.steps is not None and args.steps < 1:
        raise CliError(f"--steps must be positive, got {args.steps}")
    if not os.path.isfile(os.path.join(args.run_dir, "policy", "policy.json")):
        raise CliError(f"{args.run_dir} has no saved policy (policy/policy.json)")
    if "mujoco" not in sys.modules:
        choose_gl_platform()
    from agents.render import render_run

    try:
        path = render_run(args.run_dir, out=args.out, semantics=args.semantics,
                          seed_index=args.seed_index, steps=args.steps,
                          deterministic=not args.stochastic)
    except (RenderUnavailable, ValueError, IndexError) as err:
        raise CliError(str(err)) from None
    print(f"wrote {path}")
    return 0


def cmd_compare(args) -> int:
    if args.episodes < 1:
        raise CliError(f"--episodes must be positive, got {args.episodes}")
    from agents.compare import compare
    from agents.config import SEMANTICS_NAMES, ConfigError
    from agents.run import fields_given

    try:
        given = fields_given(args)
        env = given.pop("env", "hopper")
        semantics = given.pop("semantics", SEMANTICS_NAMES)
        steps = given.pop("total_steps", None)
        seeds = given.pop("seeds", 1)
        run_dir = args.run_dir or os.path.join("results", env)
        result = compare(env, semantics, steps, seeds, run_dir, episodes=args.episodes,
                         preset=args.preset, deterministic=args.deterministic,
                         progress=not args.no_progress, **given)
    except KeyError as err:
        raise CliError(err.args[0] if err.args else str(err)) from None
    except (ConfigError, ValueError) as err:
        raise CliError(str(err)) from None
    with open(os.path.join(run_dir, "table.md")) as fh:
        print(fh.read())
    print(f"table, plots and per-episode metrics in {run_dir}")
    return 0


def cmd_evaluate(args) -> int:
    if args.episodes < 1:
        raise CliError(f"--episodes must be positive, got {args.episodes}")
    from agents.config import ConfigError
    from agents.evaluate import METRICS, evaluate

    try:
        summary = evaluate(args.run_dir, episodes=args.episodes,
                           deterministic=args.deterministic, seed=args.seed, out=args.out)
    except (ConfigError, FileNotFoundError) as err:
        raise CliError(str(err)) from None
    shown = ("DC", "DR", "MoS", "SAT", "CC", "cc_code", "length")
    print(f"{summary['env']}: {summary['episodes']} episodes per policy, "
          f"{'deterministic' if args.deterministic else 'stochastic'} actions")
    print("policy".ljust(18) + "".join(m.rjust(18) for m in shown))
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
        print(label.ljust(18) + "".join(c.rjust(18) for c in cells))
    assert set(shown) <= set(METRICS)
    return 0


def cmd_train(args) -> int:
    from agents.config import ConfigError
    from agents.run import cmd_train as run_train

    try:
        return run_train(args)
    except ConfigError as err:
        raise CliError(str(err)) from None


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except CliError as err:
        print(f"jaxstl {args.command}: error: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `jaxstl monitor ... | head`: the reader left; not an error
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
