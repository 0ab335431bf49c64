"""One way to write an output file: into a temporary file beside it, flushed to disk and
renamed into place when complete, so that an interrupted write (an exception, a SIGKILL, a
power cut) never leaves a half-written file: the old file, if any, stays until the new one
is whole. Every output of the project goes through :func:`atomic_write`: CSV, JSON,
Markdown, PNG/SVG, GIF and npz.

Temporary files are named ``.NAME.<pid>-<random>.tmp<suffix>`` (:data:`TEMP_MARKER`), so
that a run directory's cleanup can find the ones a killed process left behind, and leave
alone the ones a live process (a concurrent ``jaxstl evaluate``) is still writing
(:func:`is_stranded`)."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import re
import secrets
from typing import Iterator, Optional, Sequence

__all__ = ["atomic_write", "write_json", "write_csv", "write_text", "fsync_directory",
           "TEMP_MARKER", "is_temporary", "is_stranded", "temporary_name"]

TEMP_MARKER = ".tmp"
"""The infix that marks :func:`atomic_write`'s temporary files (``.NAME.<hex>.tmp...``)."""


_WRITER = re.compile(r"\.(\d+)-[0-9a-z]+" + re.escape(TEMP_MARKER))


def is_temporary(name: str) -> bool:
    """Whether a file name is one of :func:`atomic_write`'s temporary files."""
    return name.startswith(".") and TEMP_MARKER in name


def temporary_name(base: str, tag: str, suffix: str = "") -> str:
    """``.BASE.<pid>-TAG.tmpSUFFIX``: a temporary name that records its writer's process."""
    return f".{base}.{os.getpid()}-{tag}{TEMP_MARKER}{suffix}"


def _writer(name: str) -> Optional[int]:
    match = _WRITER.search(name)
    return int(match.group(1)) if match else None


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:   # someone else's process: alive
        return True
    return True


def is_stranded(name: str) -> bool:
    """Whether ``name`` is a temporary file that no live process is writing: its writer's
    process has ended (or, in the older naming without a process id, is unknown). A
    cleanup removes only these, never a concurrent writer's file."""
    if not is_temporary(name):
        return False
    pid = _writer(name)
    return pid is None or not _alive(pid)


def _create_exclusive(directory: str, base: str, suffix: str) -> tuple[int, str]:
    # os.open with mode 0o666 lets the kernel apply the process's umask, as for any new
    # file; mkstemp would create it 0600, and reading the umask to widen that needs
    # os.umask(), which *sets* it process-wide and races with other threads' writes
    # (orbax's and tensorboardX's writer threads).
    for _ in range(100):
        path = os.path.join(directory, temporary_name(base, secrets.token_hex(6), suffix))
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
        fh = os.fdopen(fd, mode, **open_kwargs)
    except BaseException:   # a bad mode or encoding: the descriptor is still ours to close
        os.close(fd)
        os.unlink(tmp)
        raise
    try:
        with fh:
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
