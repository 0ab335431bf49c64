"""agents/machine.py: what the machine offers, read without JAX, against what the kernel
says by other means (os.sched_getaffinity, a fresh allocation's size, a child pinned with
taskset)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from agents import machine

linux_only = pytest.mark.skipif(not os.path.isfile("/proc/self/status"),
                                reason="reads Linux's /proc")


def test_usable_cores_follow_the_affinity_mask():
    if not hasattr(os, "sched_getaffinity"):
        pytest.skip("no affinity masks here")
    assert machine.usable_cores() == sorted(os.sched_getaffinity(0))
    first = machine.usable_cores()[0]
    child = subprocess.run(
        ["taskset", "-c", str(first), sys.executable, "-c",
         "import json; from agents import machine; print(json.dumps(machine.usable_cores()))"],
        capture_output=True, text=True, check=True)
    assert json.loads(child.stdout) == [first]


def test_the_cpu_is_named():
    name = machine.cpu_model()
    assert isinstance(name, str) and name.strip() == name and name


def test_the_machine_is_named_in_one_form(monkeypatch):
    monkeypatch.setattr(machine, "cpu_model", lambda: "Test CPU 9000")
    monkeypatch.setattr(machine.os, "cpu_count", lambda: 3)
    monkeypatch.setattr(machine, "vector_isa", lambda: "AVX2")
    assert machine.machine_name() == "3-core Test CPU 9000 (AVX2)"
    monkeypatch.setattr(machine, "vector_isa", lambda: None)
    assert machine.machine_name() == "3-core Test CPU 9000"
    import importlib.metadata

    with_jax = machine.machine_name(with_jax=True)
    assert with_jax == f"3-core Test CPU 9000, jax {importlib.metadata.version('jax')}"

    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(machine.importlib.metadata, "version", missing)
    assert machine.machine_name(with_jax=True) == "3-core Test CPU 9000, jax not installed"


@pytest.mark.parametrize("flags, isa", [
    ("fpu sse2 avx avx2 fma avx512f avx512bw", "AVX-512"),
    ("fpu sse2 avx avx2 fma", "AVX2"), ("fpu sse2 avx", "AVX"), ("fpu neon", None)])
def test_the_widest_vector_extension_is_read_from_the_cpus_flags(flags, isa, monkeypatch):
    import builtins
    import io

    real_open = builtins.open
    cpuinfo = f"processor\t: 0\nmodel name\t: Test CPU\nflags\t\t: {flags}\n\n"

    def fake_open(path, *args, **kwargs):
        if path == "/proc/cpuinfo":
            return io.StringIO(cpuinfo)
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", fake_open)
    assert machine.vector_isa() == isa


@linux_only
def test_this_cpus_vector_extension_is_one_its_flags_name():
    with open("/proc/cpuinfo") as fh:
        flags = next((set(line.split(":", 1)[1].split()) for line in fh
                      if line.startswith("flags")), set())
    want = {"AVX-512": "avx512f", "AVX2": "avx2", "AVX": "avx"}
    isa = machine.vector_isa()
    assert isa is None or want[isa] in flags
    if "avx2" in flags:
        assert isa in ("AVX-512", "AVX2")


@linux_only
def test_host_memory_available_is_within_the_total():
    with open("/proc/meminfo") as fh:
        total = next(int(line.split()[1]) * 1024 for line in fh if line.startswith("MemTotal:"))
    available = machine.host_memory_available()
    assert 0 < available <= total


@linux_only
def test_resident_memory_grows_by_an_allocation_and_its_peak_resets():
    child = subprocess.run([sys.executable, "-c", """
import json
from agents import machine
before = machine.process_memory("VmRSS")
block = bytearray(200 * 2**20)          # zero-filled: every page is touched
during = machine.process_memory("VmRSS")
del block
after = machine.process_memory("VmRSS")
peak = machine.process_memory("VmHWM")
machine.reset_peak_memory()
print(json.dumps(dict(before=before, during=during, after=after, peak=peak,
                      reset=machine.process_memory("VmHWM"),
                      now=machine.process_memory("VmRSS"))))
"""], capture_output=True, text=True, check=True)
    m = json.loads(child.stdout)
    grew = m["during"] - m["before"]
    assert 0.95 * 200 * 2**20 <= grew <= 1.1 * 200 * 2**20
    # the kernel folds per-thread RSS counts in lazily, so the peak may lag by a few pages
    assert m["peak"] >= m["during"] - 4 * 2**20
    assert m["after"] < m["during"] - 150 * 2**20      # a large block goes back at once
    # after the reset the peak is today's resident memory, not the 200 MiB block's
    assert m["reset"] < m["peak"] - 150 * 2**20
    assert abs(m["reset"] - m["now"]) < 8 * 2**20


@linux_only
def test_another_process_is_read_and_a_gone_one_is_none():
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        assert machine.process_memory("VmRSS", pid=child.pid) > 0
    finally:
        child.kill()
        child.wait()
    assert machine.process_memory("VmRSS", pid=child.pid) is None


@linux_only
def test_an_unknown_field_is_named():
    with pytest.raises(ValueError, match="VmNope"):
        machine.process_memory("VmNope")
