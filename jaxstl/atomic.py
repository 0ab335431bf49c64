"""One way to write an output file: into a temporary file beside it, flushed to disk and
renamed into place when complete, so that an interrupted write (an exception, a SIGKILL, a
power cut) never leaves a half-written file: the old file, if any, stays until the new one
is whole. Every output of the project goes through :func:`atomic_write`: CSV, JSON,
Markdown, PNG/SVG, GIF and npz.

Temporary files are named ``.NAME.<random>.tmp<suffix>`` (:data:`TEMP_MARKER`), so that a
run directory's cleanup can find the ones a killed process left behind."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import secrets
from typing import Iterator, Sequence

__all__ = ["atomic_write", "write_json", "write_csv", "write_text", "fsync_directory",
           "TEMP_MARKER", "is_temporary"]

TEMP_MARKER = ".tmp"
"""The infix that marks :func:`atomic_write`'s temporary files (``.NAME.<hex>.tmp...``)."""


def is_temporary(name: str) -> bool:
    """Whether a file name is one of :func:`atomic_write`'s temporary files."""
    return name.startswith(".") and TEMP_MARKER in name


def _create_exclusive(directory: str, base: str, suffix: str) -> tuple[int, str]:
    # os.open with mode 0o666 lets the kernel apply the process's umask, as for any new
    # file; mkstemp would create it 0600, and reading the umask to widen that needs
    # os.umask(), which *sets* it process-wide and races with other threads' writes
    # (orbax's and tensorboardX's writer threads).
    for _ in range(100):
        path = os.path.join(directory, f".{base}.{secrets.token_hex(6)}{TEMP_MARKER}{suffix}")
        try:
            return os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), path
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name for {base} in {directory}")


def fsync_directory(directory: str) -> None:
    """Make a rename in ``directory`` durable (a no-op where directories cannot be opened)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_write(path, mode: str = "w", **open_kwargs) -> Iterator:
    """``with atomic_write(path, "wb") as fh: ...``: ``fh`` is a temporary file in
    ``path``'s directory; on a clean exit it is flushed to disk and replaces ``path``, on an
    exception it is removed. A missing directory is an error naming it (nothing is
    created)."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise FileNotFoundError(f"cannot write {path}: no such directory {directory}")
    suffix = os.path.splitext(path)[1]
    fd, tmp = _create_exclusive(directory, os.path.basename(path), suffix)
    try:
        with os.fdopen(fd, mode, **open_kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        fsync_directory(directory)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json(path, obj) -> None:
    with atomic_write(path) as fh:
        json.dump(obj, fh, indent=2)


def write_csv(path, header: Sequence[str], rows) -> None:
    with atomic_write(path, newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        writer.writerows(rows)


def write_text(path, text: str) -> None:
    with atomic_write(path) as fh:
        fh.write(text)
