"""A run's metrics log: ``RUN/metrics.csv`` (one row per log point, semantics and seed;
:data:`METRIC_COLUMNS`: episode STL return, default return, episode length, losses,
temperature, the evaluations during training, steps/s, wall time) and ``RUN/tb/``, the same
as TensorBoard scalars (tensorboardX). One writer (:class:`MetricsLog`) and one reader
(:func:`read_metric_rows`, and :func:`read_metric_table` for plots), which needs neither
the physics nor the learner: ``jaxstl plot`` runs without them."""

from __future__ import annotations

import csv
import os
from typing import Optional

import numpy as np

from agents.metrics import EVAL_METRICS, LOG_COLUMNS
from agents.rundir import RunDirError
from jaxstl.atomic import atomic_write

__all__ = ["METRIC_COLUMNS", "EVAL_COLUMNS", "read_metric_rows", "read_metric_table",
           "MetricsLog"]

METRIC_COLUMNS = LOG_COLUMNS
"""The columns of metrics.csv (:data:`agents.metrics.LOG_COLUMNS`)."""
EVAL_COLUMNS = EVAL_METRICS
"""What an evaluation during training reports (as ``eval_<name>``: means over episodes)."""


def read_metric_rows(path: str, up_to: Optional[int] = None) -> list[dict]:
    """The rows of a metrics.csv (those with ``env_steps <= up_to`` where given);
    RunDirError naming the file and line where it is damaged."""
    try:
        with open(path, newline="") as fh:
            reader = csv.DictReader(fh)
            if reader.fieldnames is None or "env_steps" not in reader.fieldnames:
                raise RunDirError(f"{path} is damaged: no header row with env_steps")
            rows = []
            for row in reader:
                try:
                    steps = int(row["env_steps"])
                except (TypeError, ValueError):
                    raise RunDirError(f"{path}, line {reader.line_num}: env_steps "
                                      f"{row.get('env_steps')!r} is not an integer "
                                      "(the file is damaged)") from None
                if None in row or any(v is None for v in row.values()):
                    raise RunDirError(f"{path}, line {reader.line_num}: expected "
                                      f"{len(reader.fieldnames)} cells (the file is "
                                      "damaged)")
                if up_to is None or steps <= up_to:
                    rows.append(row)
            return rows
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise RunDirError(f"{path} cannot be read: {err}") from None


def read_metric_table(run_dir: str, columns=None) -> dict:
    """``{(semantics, seed): {column: float array over log points}}`` from the run's
    metrics.csv, for ``columns`` (default: every numeric column of its header) and
    ``env_steps``; NaN where a row has no value (no evaluation at that log point, no episode
    ended). RunDirError naming the file when it is missing or damaged, or when it has no
    column asked for (a run of an older version)."""
    path = os.path.join(run_dir, "metrics.csv")
    if not os.path.isfile(path):
        raise RunDirError(f"{run_dir} has no metrics.csv (not a run directory?)")
    rows = read_metric_rows(path)
    header = list(rows[0]) if rows else list(METRIC_COLUMNS)
    wanted = [c for c in header if c not in ("semantics", "seed")] if columns is None \
        else ["env_steps", *(c for c in columns if c != "env_steps")]
    missing = [c for c in wanted if c not in header]
    if rows and missing:
        raise RunDirError(f"{path} has no column {missing[0]!r} (written by an older "
                          "version of jaxstl?)")
    table: dict = {}
    for row in rows:
        per_run = table.setdefault((row["semantics"], int(row["seed"])), {})
        for column in wanted:
            try:
                value = float(row[column])
            except (TypeError, ValueError):
                value = np.nan
            per_run.setdefault(column, []).append(value)
    return {key: {c: np.asarray(v) for c, v in per_run.items()} for key, per_run in table.items()}


class MetricsLog:
    """metrics.csv (rows up to the resumed step kept) and TensorBoard. The CSV is
    rewritten whole, atomically, at every flush (a few hundred rows), so a kill leaves the
    old complete file, never a torn last line."""

    def __init__(self, run_dir: str, resumed_at: int):
        self.path = os.path.join(run_dir, "metrics.csv")
        self.rows = []
        if resumed_at and os.path.isfile(self.path):
            self.rows = [{k: r.get(k, "") for k in METRIC_COLUMNS}
                         for r in read_metric_rows(self.path, up_to=resumed_at)]
        self._write_csv()
        try:
            from tensorboardX import SummaryWriter

            # purge_step: TensorBoard drops the events a killed run logged after its
            # checkpoint, which the resumed run logs again
            self.tb = SummaryWriter(os.path.join(run_dir, "tb"),
                                    purge_step=resumed_at + 1 if resumed_at else None)
        except ImportError:  # pragma: no cover - tensorboardX is a dependency
            self.tb = None

    def _write_csv(self) -> None:
        with atomic_write(self.path, newline="") as fh:
            writer = csv.DictWriter(fh, METRIC_COLUMNS)
            writer.writeheader()
            writer.writerows(self.rows)

    def write(self, row: dict) -> None:
        unknown = sorted(set(row) - set(METRIC_COLUMNS))
        if unknown:   # a name missing from agents.metrics: never dropped silently
            raise ValueError(f"metrics.csv has no column {unknown[0]!r} "
                             "(add it to agents.metrics.LOG_COLUMNS)")
        self.rows.append({k: row.get(k, "") for k in METRIC_COLUMNS})
        if self.tb is not None:
            tag = f"{row['semantics']}/seed{row['seed']}"
            for key in METRIC_COLUMNS[3:]:
                value = row.get(key)
                if isinstance(value, (int, float)) and np.isfinite(value):
                    self.tb.add_scalar(f"{tag}/{key}", value, row["env_steps"])

    def flush(self) -> None:
        self._write_csv()
        if self.tb is not None:
            self.tb.flush()

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()
