"""jaxstl.xla_cpu: XLA's CPU settings are added to XLA_FLAGS before JAX's backend starts,
never over a user's own value of the same flag, and not at all once the backend runs
(XLA would no longer read them). Each case in a fresh interpreter: this one has applied
them already (tests/conftest.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

PROBE = r"""
import json, os, sys
if sys.argv[1] == "compute-first":
    import jax
    jax.numpy.ones(2).block_until_ready()
from jaxstl import xla_cpu
added = xla_cpu.apply()
import jax
value = float(jax.jit(lambda x: (x * 2.0).sum())(jax.numpy.ones(3)))
print(json.dumps({"added": added, "flags": os.environ.get("XLA_FLAGS", ""), "value": value}))
"""


def _probe(mode: str, xla_flags=None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["PYTHONPATH"] = ROOT
    if xla_flags is not None:
        env["XLA_FLAGS"] = xla_flags
    proc = subprocess.run([sys.executable, "-c", PROBE, mode], env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_the_settings_are_added_where_xla_flags_says_nothing():
    out = _probe("fresh")
    assert out["added"] == {"xla_cpu_use_fusion_emitters": "false"}
    assert out["flags"] == "--xla_cpu_use_fusion_emitters=false"
    assert out["value"] == 6.0   # XLA took the flag (an unknown one aborts the process)


@pytest.mark.parametrize("users", ["--xla_cpu_use_fusion_emitters=true",
                                   "--xla_cpu_use_fusion_emitters",
                                   "--xla_cpu_enable_fast_math=false "
                                   "--xla_cpu_use_fusion_emitters=true"])
def test_a_users_own_value_of_the_flag_wins(users):
    out = _probe("fresh", users)
    assert out["added"] == {} and out["flags"] == users


def test_other_user_flags_are_kept_beside_ours():
    out = _probe("fresh", "--xla_cpu_enable_fast_math=false")
    assert out["flags"] == ("--xla_cpu_enable_fast_math=false "
                            "--xla_cpu_use_fusion_emitters=false")


def test_nothing_is_set_once_the_backend_has_started():
    out = _probe("compute-first")
    assert out["added"] == {} and out["flags"] == ""
