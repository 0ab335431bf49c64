"""Shared test set-up: XLA's CPU settings of the command line (``jaxstl.xla_cpu``), so that
the suite compiles what the command line compiles, and JAX's persistent compilation cache
(``jaxstl.compile_cache``), so that what the suite compiles (most of its time) is compiled
once per machine, not once per run. ``JAXSTL_XLA_CACHE`` moves the cache; an empty value
turns it off."""

from jaxstl import compile_cache, xla_cpu

xla_cpu.apply()
compile_cache.enable()
