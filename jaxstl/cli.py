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
from typing import Optional, Sequence

from jaxstl.atomic import write_csv

TIME_COLUMNS = ("t", "time")


class CliError(Exception):
    """A user error: printed as one clear line, exit status 2."""


class Interrupted(KeyboardInterrupt):
    """A Ctrl-C with something to say (where the command stopped, how to go on): printed
    as that one line, exit status 130 as for any interrupted command."""

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message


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
    """:func:`jaxstl.atomic.write_csv`, its missing-directory error as a CliError."""
    try:
        write_csv(path, header, rows)
    except FileNotFoundError as err:
        raise CliError(str(err)) from None


def cmd_monitor(args) -> int:
    # Everything is validated before anything is computed or compiled.
    from jaxstl.parser import ParseError, parse
    from jaxstl.semantics import EXTENSIONS, SEMANTICS, semantics

    try:
        phi = parse(args.spec)
    except ParseError as err:
        raise CliError(f"bad spec: {err}") from None
    names = SEMANTICS if args.semantics in (None, "all") else tuple(
        s.strip() for s in args.semantics.split(",") if s.strip())
    for name in names:
        if name not in SEMANTICS + EXTENSIONS:
            raise CliError(f"unknown semantics {name!r}; choose from "
                           f"{', '.join(SEMANTICS + EXTENSIONS)} or 'all'")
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


def add_monitor_command(sub) -> None:
    """The ``monitor`` subcommand on an argparse subparsers object (``agents.cli`` adds it
    to the full ``jaxstl`` command line too)."""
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
                          "classical,agm,lse,softmax,sss (or agm-unbounded)")
    mon.add_argument("--param", action="append", metavar="SEM.NAME=VALUE",
                     help="a semantics parameter, e.g. --param sss.eta=300 (repeatable)")
    mon.add_argument("--out", help="write a CSV (columns t and one per semantics) here "
                                   "instead of printing a table")
    mon.set_defaults(func=cmd_monitor)



def build_parser() -> argparse.ArgumentParser:
    """The engine's own command line (``python -m jaxstl.cli monitor ...``)."""
    parser = argparse.ArgumentParser(
        prog="jaxstl", description="Signal Temporal Logic robustness in JAX.")
    sub = parser.add_subparsers(dest="command", required=True)
    add_monitor_command(sub)
    return parser


def run_command(args, errors: tuple = ()) -> int:
    """Run a parsed command: a CliError (or one of ``errors``: the user's input) prints
    ``jaxstl CMD: error: ...`` and gives exit code 2; an OSError (a full disk, a denied
    permission) that one line and exit code 1; Ctrl-C one line and 130; a closed pipe is
    not an error. Anything else is a bug, and keeps its traceback."""
    try:
        return args.func(args)
    except (CliError, *errors) as err:
        print(f"jaxstl {args.command}: error: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `jaxstl monitor ... | head`: the reader left; not an error
        sys.stderr.close()
        return 0
    except OSError as err:
        print(f"jaxstl {args.command}: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as err:
        text = err.message if isinstance(err, Interrupted) else "interrupted"
        print(f"\njaxstl {args.command}: {text}", file=sys.stderr)
        return 130


def main(argv: Optional[Sequence[str]] = None) -> int:
    return run_command(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
