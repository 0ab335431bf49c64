"""Shared test set-up: JAX's persistent compilation cache (``jaxstl.compile_cache``), so that
the MJX envs and small trainers the suite compiles (most of its time) are compiled once per
machine, not once per run. ``JAXSTL_XLA_CACHE`` moves it; an empty value turns it off."""

from jaxstl import compile_cache

compile_cache.enable()
