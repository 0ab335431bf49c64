"""Shared test set-up: JAX's persistent compilation cache, so that the MJX envs and small
trainers the suite compiles (most of its time) are compiled once per machine, not once per
run. ``JAXSTL_XLA_CACHE`` moves it; an empty value turns it off."""

import os
import pathlib

import jax

_cache = os.environ.get("JAXSTL_XLA_CACHE",
                        str(pathlib.Path.home() / ".cache" / "jaxstl" / "xla"))
if _cache:
    jax.config.update("jax_compilation_cache_dir", _cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
