"""XLA's CPU compiler, set for programs as large as an MJX env's and a trainer's.

jaxlib 0.10's XLA compiles the fused kernels of a CPU program through its MLIR fusion
emitters by default. With the older emitters (``--xla_cpu_use_fusion_emitters=false``) a
Table 4 cell's programs compile with less memory (its chunk program's compile peaked 0.8
GiB lower, Hopper and Humanoid alike, and that peak is the cell's) and run about as fast; the five-semantics chunk program takes 1.3-1.5x as long to compile, the
evaluation program and one-semantics programs less. Measured by
``benchmarks/xla_emitters.py``, table in docs/benchmarks.md ("XLA's fusion emitters").

:func:`apply` adds :data:`SETTINGS` to ``XLA_FLAGS`` for this process and the processes it
starts. A flag that the user's ``XLA_FLAGS`` already names is theirs and is left as it is
(``XLA_FLAGS=--xla_cpu_use_fusion_emitters=true`` restores XLA's default). XLA reads
``XLA_FLAGS`` once, when JAX starts its CPU backend at the first computation: the command
line and the test suite call :func:`apply` before that; in a program of one's own, call it
before the first ``jax`` computation.
"""

from __future__ import annotations

import os

__all__ = ["SETTINGS", "apply"]

SETTINGS = {"xla_cpu_use_fusion_emitters": "false"}
"""XLA flag -> value: what :func:`apply` sets where the user's ``XLA_FLAGS`` does not."""


def _named(flags: str) -> set:
    """The flag names that an ``XLA_FLAGS`` value sets."""
    return {part.lstrip("-").split("=", 1)[0] for part in flags.split() if part.startswith("-")}


def apply() -> dict:
    """Add :data:`SETTINGS` to ``XLA_FLAGS`` where it does not name them; returns the
    settings this call added ({} where the user's flags name them all, or where JAX's
    backend has started already and XLA would no longer read them)."""
    from jax._src import xla_bridge   # no public way to ask whether the backend started

    if xla_bridge.backends_are_initialized():
        return {}
    flags = os.environ.get("XLA_FLAGS", "")
    added = {k: v for k, v in SETTINGS.items() if k not in _named(flags)}
    if added:
        os.environ["XLA_FLAGS"] = " ".join(
            [flags.strip(), *(f"--{k}={v}" for k, v in added.items())]).strip()
    return added

