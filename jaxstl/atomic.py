"""One way to write an output file: into a temporary file beside it, renamed into place
when complete, so that an interrupted write never leaves a half-written file (the old
file, if any, stays until the new one is whole). Every output of the project goes through
:func:`atomic_write`: CSV, JSON, Markdown, PNG/SVG, GIF and npz."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import tempfile
from typing import Iterator, Sequence

__all__ = ["atomic_write", "write_json", "write_csv", "write_text"]


@contextlib.contextmanager
def atomic_write(path, mode: str = "w", **open_kwargs) -> Iterator:
    """``with atomic_write(path, "wb") as fh: ...``: ``fh`` is a temporary file in
    ``path``'s directory; on a clean exit it replaces ``path``, on an exception it is
    removed. A missing directory is an error naming it (nothing is created)."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise FileNotFoundError(f"cannot write {path}: no such directory {directory}")
    suffix = os.path.splitext(path)[1]
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{os.path.basename(path)}.",
                               suffix=f".tmp{suffix}")
    try:
        with os.fdopen(fd, mode, **open_kwargs) as fh:
            yield fh
        # mkstemp creates the file private (0600); give it the usual permissions
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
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
