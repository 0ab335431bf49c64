"""XLA's CPU compiler, set for programs as large as an MJX env's and a trainer's.

jaxlib 0.10's XLA compiles the fused kernels of a CPU program through its MLIR fusion
emitters by default. On the programs this project compiles, the older emitters
(``--xla_cpu_use_fusion_emitters=false``) compile in about half the time and a small part
of the memory, and the compiled programs run as fast: ``benchmarks/compile_memory.py``,
table in docs/benchmarks.md ("XLA's fusion emitters"). A Table 4 cell's peak memory is its
compiles', so this setting is what fits it in a laptop's memory.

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

