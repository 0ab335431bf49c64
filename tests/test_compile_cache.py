"""jaxstl.compile_cache: where the command line keeps its compiles, and how to turn it off.
Each check runs in a fresh process (the cache is process-wide configuration) and reads
what JAX really did: its configuration, the cache's files, its hit and miss events."""

import json
import subprocess
import sys

from jaxstl import compile_cache

# A child that enables the cache as the command line does, compiles one program, and
# reports JAX's cache events. JAX keeps only compiles longer than the threshold that
# enable() sets (1 s, so that small programs do not fill the folder): the child lowers it
# after reading it, since a program that compiles for a second would slow the suite.
_CHILD = """
import json, sys
import jax, jax.numpy as jnp
from jaxstl import compile_cache

events = []
jax.monitoring.register_event_listener(lambda name, **kw: events.append(name))
path = compile_cache.enable()
threshold = jax.config.jax_persistent_cache_min_compile_time_secs
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.jit(lambda x: jnp.sin(x) * 2.0 + SALT)(jnp.ones(7)).block_until_ready()
print(json.dumps({"path": path, "dir": jax.config.jax_compilation_cache_dir,
                  "threshold": threshold,
                  "hits": sum(e.endswith("/cache_hits") for e in events),
                  "misses": sum(e.endswith("/cache_misses") for e in events)}))
"""


def _child(env: dict, salt: float = 0.25) -> dict:
    proc = subprocess.run([sys.executable, "-c", _CHILD.replace("SALT", repr(salt))],
                          capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _env(tmp_path, **extra) -> dict:
    import os

    env = {k: v for k, v in os.environ.items() if k != compile_cache.ENV_VAR}
    env["HOME"] = str(tmp_path / "home")
    return {**env, **extra}


def test_a_second_process_loads_the_first_ones_compile(tmp_path):
    cache = tmp_path / "xla"
    env = _env(tmp_path, **{compile_cache.ENV_VAR: str(cache)})
    first = _child(env)
    assert first["path"] == first["dir"] == str(cache) and first["threshold"] == 1.0
    assert first["hits"] == 0 and first["misses"] >= 1
    written = sorted(p.name for p in cache.iterdir())
    assert written, "the compile was not written to the cache folder"
    second = _child(env)
    assert second["hits"] >= 1 and second["misses"] == 0
    assert sorted(p.name for p in cache.iterdir()) == written   # read, not written again
    # another program is another entry
    assert _child(env, salt=0.5)["misses"] >= 1
    assert len(list(cache.iterdir())) > len(written)


def test_default_folder_and_off_switch(tmp_path):
    default = _child(_env(tmp_path))
    assert default["path"] == str(tmp_path / "home" / ".cache" / "jaxstl" / "xla")
    assert any((tmp_path / "home" / ".cache" / "jaxstl" / "xla").iterdir())
    off = _child(_env(tmp_path, **{compile_cache.ENV_VAR: ""}))
    assert off["path"] is None and off["dir"] in (None, "")
    assert off["hits"] == 0


def test_train_command_enables_it(tmp_path):
    """``jaxstl train`` turns the cache on before it compiles anything (here it stops at a
    bad field, which fails before any compile): the process's JAX points at the folder."""
    code = ("import sys, jax\nfrom agents import cli\n"
            f"code = cli.main(['train', '--env', 'hopper', '--batch-size', '0', '--run-dir', "
            f"{str(tmp_path / 'run')!r}])\n"
            "print(code, jax.config.jax_compilation_cache_dir)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300,
                          env=_env(tmp_path, **{compile_cache.ENV_VAR: str(tmp_path / "xla")}))
    assert proc.stdout.split() == ["2", str(tmp_path / "xla")], proc.stderr[-2000:]
    assert "'batch_size'" in proc.stderr
