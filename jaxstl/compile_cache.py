"""JAX's persistent compilation cache, shared by the command line and the test suite.

On a CPU an MJX env and a trainer take a minute or two to compile; with the cache a second
run of the same program (another seed, a resumed run, an evaluation) loads them instead.
``JAXSTL_XLA_CACHE`` names the folder (default ``~/.cache/jaxstl/xla``); an empty value
turns the cache off, e.g. to time a cold start.
"""

from __future__ import annotations

import os
import pathlib
from typing import Optional

import jax

__all__ = ["ENV_VAR", "enable"]

ENV_VAR = "JAXSTL_XLA_CACHE"


def enable() -> Optional[str]:
    """Turn the cache on (compiles of a second or more are kept); returns its folder, or
    None where ``JAXSTL_XLA_CACHE`` is empty."""
    path = os.environ.get(ENV_VAR, str(pathlib.Path.home() / ".cache" / "jaxstl" / "xla"))
    if not path:
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    return path
