"""``agents.train.memory_needed`` against a measured peak RSS, not against its own formula.

Two processes train the same point-mass runs (200 observations wide), two semantics each,
until their buffers are full and a chunk beyond, with checkpoints of the full buffers saved:
one with a replay capacity of 600 thousand transitions and one with 6 thousand; the
difference of their peak RSS (``VmHWM``) is what the buffers cost, copies included (a
chunk that did not update the buffer in place, or a checkpoint that copied it, would show
here). ``memory_needed`` must account for it within a few percent, never below it.

Each process compiles the chunk program first, gives the compile's memory back and then
resets its peak counter (``/proc/self/clear_refs``, value 5): the compile's transient
(about 350 MB here) does not depend on the capacity, but where it lands beside the
buffers' allocation does (glibc's arenas): measured with it, the difference came out 5-9%
above ``memory_needed`` in repeated runs of these two processes, while the steady RSS
after the chunks differed by 0.98 of it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

_CHILD = r"""
import json, os, sys, tempfile
import jax.numpy as jnp
import envs
from tests.toy_env import POINT_SAFETY, POINT_SPEC, PointMass, point_signals

class Wide(PointMass):
    # the point mass with 200 observations, so that observations dominate the buffer
    observation_size = property(lambda self: 200)

    def _obs(self, ps):
        return jnp.concatenate([ps.qpos, ps.qvel, jnp.zeros(198)])

envs.register("wide-point", Wide, POINT_SPEC, point_signals, ("x", "v", "u"),
              safety=POINT_SAFETY)
from agents.config import config_from
from agents.machine import process_memory, reset_peak_memory
from agents.program import return_freed_memory
from agents.train import memory_needed, prepare, train

capacity = int(sys.argv[1])
# random steps fill the buffers to the brim, one training chunk follows; checkpoints are
# saved at both (the first with every row filled)
config = config_from("crossq", "wide-point", semantics=("sss", "classical"),
                     buffer_size=capacity, total_steps=capacity + 2000,
                     learning_starts=capacity, log_every=2000, num_envs=2,
                     hidden_sizes=(32, 32), batch_size=64, episode_length=50,
                     checkpoint_every=capacity, eval_every=0)
trainer = prepare(config)
trainer.compile(trainer.abstract_runs())     # train() finds it compiled; the compile's
return_freed_memory()                         # memory goes back before the peak is reset
reset_peak_memory()                           # VmHWM := VmRSS
before = process_memory("VmRSS")
train(config, os.path.join(tempfile.mkdtemp(), "run"), progress=False, trainer=trainer)
print(json.dumps({"peak": process_memory("VmHWM") - before,
                  "need": memory_needed(config, trainer.obs_size, trainer.action_size)}))
"""


def _measure(capacity: int) -> dict:
    env = {**os.environ, "PYTHONPATH": ROOT}
    out = subprocess.run([sys.executable, "-c", _CHILD, str(capacity)], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_memory_needed_covers_the_measured_peak_of_the_buffers():
    large, small = _measure(600_000), _measure(6_000)
    buffers = large["peak"] - small["peak"]      # what 594k transitions x 2 runs cost
    predicted = large["need"] - small["need"]
    assert predicted > 500 * 2**20                 # the buffers dominate the difference
    assert buffers <= 1.05 * predicted, (buffers / 2**20, predicted / 2**20)
    assert buffers >= 0.8 * predicted, (buffers / 2**20, predicted / 2**20)


_TRIM = """
import json
from agents.machine import process_memory
from agents.program import return_freed_memory

rss = process_memory

blocks = [bytearray(8192) for _ in range(40_000)]   # 320 MB in small (arena) allocations
keep = bytearray(8192)                                 # pins the heap's top: no automatic trim
before = rss()
del blocks
freed = rss()
return_freed_memory()
print(json.dumps({"before": before, "freed": freed, "trimmed": rss()}))
"""


def test_freed_memory_goes_back_to_the_system():
    """What glibc keeps of freed small allocations (XLA's compiles make many) is returned by
    agents.program.return_freed_memory: the process's RSS falls by most of it."""
    proc = subprocess.run([sys.executable, "-c", _TRIM], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    held = got["freed"] - got["trimmed"]
    assert got["before"] - got["freed"] < 100e6, got      # free() alone kept it
    assert held > 250e6, got                              # the trim gave it back
