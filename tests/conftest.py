"""Shared test set-up: XLA's CPU settings of the command line (``jaxstl.xla_cpu``: the MJX
envs and trainers compile in about half the time), and JAX's persistent compilation cache
(``jaxstl.compile_cache``), so that what the suite compiles (most of its time) is compiled
once per machine, not once per run. ``JAXSTL_XLA_CACHE`` moves the cache; an empty value
turns it off."""

from jaxstl import compile_cache, xla_cpu

xla_cpu.apply()
compile_cache.enable()
