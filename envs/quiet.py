"""The physics libraries' start-up noise, filtered out.

Importing ``mujoco.mjx`` (which Brax does) prints ``Failed to import warp: ...`` and
``Failed to import mujoco_warp: ...`` on a machine without NVIDIA's Warp, which no CPU or
JAX-only user needs, and Brax's MJCF loader warns that Brax's own pipelines are "not actively
being maintained" at every env it builds, although ours run on MJX. Both come before
anything of ours on every command. :func:`physics_imports` silences exactly these two
messages and passes everything else through: any other line those imports print, and every
other warning (a user's spec, a solver setting, NaN physics) is shown as before.
"""

from __future__ import annotations

import contextlib
import io
import re
import sys
import warnings

__all__ = ["physics_imports", "NOISE"]

NOISE = re.compile(r"^Failed to import (warp|mujoco_warp):")
"""The lines of ``mujoco.mjx``'s import that are dropped."""

_BRAX_NOTICE = r"Brax System, piplines and environments are not actively being maintained"


class _Filtered(io.TextIOBase):
    """A text stream that passes every line to ``target`` except those matching NOISE."""

    def __init__(self, target):
        self.target, self.pending = target, ""

    def write(self, text: str) -> int:
        self.pending += text
        *lines, self.pending = self.pending.split("\n")
        for line in lines:
            if not NOISE.match(line):
                self.target.write(line + "\n")
        return len(text)

    def flush(self) -> None:
        if self.pending and not NOISE.match(self.pending):
            self.target.write(self.pending)
        self.pending = ""
        self.target.flush()


@contextlib.contextmanager
def physics_imports():
    """Import Brax or MuJoCo inside this block: their start-up noise is dropped."""
    warnings.filterwarnings("ignore", message=_BRAX_NOTICE, category=UserWarning)
    if "mujoco.mjx.warp" in sys.modules:   # imported already: nothing more to print
        yield
        return
    stream = _Filtered(sys.stdout)
    try:
        with contextlib.redirect_stdout(stream):
            yield
    finally:
        stream.flush()
