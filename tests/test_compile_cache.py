"""jaxstl.compile_cache: where the command line keeps its compiles, and how to turn it off."""

import jax

from jaxstl import compile_cache


def _recorded(monkeypatch):
    calls = {}
    monkeypatch.setattr(jax.config, "update", lambda name, value: calls.__setitem__(name, value))
    return calls


def test_cache_goes_where_the_variable_says(monkeypatch, tmp_path):
    calls = _recorded(monkeypatch)
    monkeypatch.setenv(compile_cache.ENV_VAR, str(tmp_path))
    assert compile_cache.enable() == str(tmp_path)
    assert calls == {"jax_compilation_cache_dir": str(tmp_path),
                     "jax_persistent_cache_min_compile_time_secs": 1.0}


def test_default_folder_and_off_switch(monkeypatch, tmp_path):
    calls = _recorded(monkeypatch)
    monkeypatch.delenv(compile_cache.ENV_VAR, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert compile_cache.enable() == str(tmp_path / ".cache" / "jaxstl" / "xla")
    calls.clear()
    monkeypatch.setenv(compile_cache.ENV_VAR, "")
    assert compile_cache.enable() is None and calls == {}


def test_train_command_enables_it(monkeypatch, tmp_path):
    """``jaxstl train`` turns the cache on before it compiles anything (here it stops at a
    bad field, which fails before any compile)."""
    from agents import cli

    calls = _recorded(monkeypatch)
    monkeypatch.setenv(compile_cache.ENV_VAR, str(tmp_path))
    assert cli.main(["train", "--env", "hopper", "--batch-size", "0", "--run-dir",
                     str(tmp_path / "run")]) == 2
    assert calls.get("jax_compilation_cache_dir") == str(tmp_path)
