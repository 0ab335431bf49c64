"""XLA's CPU fusion emitters against the older ones, on a Table 4 cell's programs.

    python benchmarks/xla_emitters.py [--env hopper humanoid] [--semantics all] [--core 0]
                                      [--chunks 1]

For each env, ``benchmarks/compile_memory.py ENV --chunks N`` (the crossq preset, all five
semantics or those of ``--semantics``, cold XLA cache) runs twice on one core, one after
the other: once with XLA's
default (``XLA_FLAGS=--xla_cpu_use_fusion_emitters=true``) and once with the project's
setting (:mod:`jaxstl.xla_cpu`: false). Each reports the chunk program's compile (seconds,
the peak resident memory during it, what the process holds after it), N training chunks
(seconds each: what the compiled program costs to run) and the evaluation program's
compile. Raw figures go to ``benchmarks/results/xla_emitters.json``, the table to
docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

from _common import ROOT, write_readme_section
from agents.machine import machine_name
from jaxstl.atomic import write_json

RESULTS = ROOT / "benchmarks" / "results" / "xla_emitters.json"
SETTINGS = {"XLA default (fusion emitters on)": "--xla_cpu_use_fusion_emitters=true",
            "jaxstl.xla_cpu (fusion emitters off)": "--xla_cpu_use_fusion_emitters=false"}


def measure(env: str, flags: str, core: int, chunks: int, semantics: str) -> dict:
    out = os.path.join(tempfile.mkdtemp(prefix="xla-emitters-"), "result.json")
    child_env = {**os.environ, "XLA_FLAGS": flags, "JAXSTL_XLA_CACHE": ""}
    proc = subprocess.run(["taskset", "-c", str(core), sys.executable,
                           str(ROOT / "benchmarks" / "compile_memory.py"), env,
                           "--chunks", str(chunks), "--semantics", semantics, "--out", out],
                          env=child_env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"compile_memory.py {env} with {flags} failed:\n{proc.stderr[-3000:]}")
    with open(out) as fh:
        return json.load(fh)


def table(results: dict) -> str:
    lines = ["| program | XLA's fusion emitters | chunk compile (s) | its peak (GiB) | held after it "
             "(GiB) | training chunk (s) | evaluation compile (s) | its peak (GiB) |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for program, by_setting in results["programs"].items():
        for setting, r in by_setting.items():
            chunk = r["chunk_compile"]
            evaluation = r["evaluation_compile"]
            per_chunk = ", ".join(f"{s:.1f}" for s in r["chunk_s"])
            lines.append(f"| {program} | {setting} | {chunk['seconds']:.0f} | {chunk['peak_gib']:.2f} "
                         f"| {chunk['rss_after_trim_gib']:.2f} | {per_chunk} | "
                         f"{evaluation['seconds']:.0f} | {evaluation['peak_gib']:.2f} |")
    lines += ["", "Each row one process (`benchmarks/compile_memory.py`, crossq preset, "
              "cold XLA cache) pinned to one core, the two settings of a program one after the "
              "other; a training chunk is 5,000 env steps of every semantics of the program, "
              "after a warm-up chunk. Peaks are each stage's own (`VmHWM`, reset before it). "
              "Commands: " + "; ".join(f"`{c}` ({when})" for c, when in results["commands"])
              + f". {results['machine']}; raw figures in "
              "`benchmarks/results/xla_emitters.json`."]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", nargs="+", default=["hopper", "humanoid"])
    parser.add_argument("--core", type=int, default=0)
    parser.add_argument("--chunks", type=int, default=1)
    parser.add_argument("--semantics", default="all", help="comma-separated, or all")
    parser.add_argument("--no-docs", action="store_true", help="leave docs/benchmarks.md")
    args = parser.parse_args(argv)
    # kept between invocations: each adds or replaces its programs' rows
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    results.setdefault("programs", {})
    results.setdefault("commands", [])
    results["machine"] = machine_name()
    what = "five semantics" if args.semantics == "all" else args.semantics
    for env in args.env:
        program = f"{env}, {what}"
        results["programs"][program] = {}
        for setting, flags in SETTINGS.items():
            got = measure(env, flags, args.core, args.chunks, args.semantics)
            results["programs"][program][setting] = got
            print(program, setting, json.dumps(got["chunk_compile"]), file=sys.stderr,
                  flush=True)
    command = "python benchmarks/xla_emitters.py " + " ".join(argv or sys.argv[1:])
    results["commands"] = [c for c in results["commands"] if c[0] != command.strip()] + [
        [command.strip(), time.strftime("%Y-%m-%d %H:%M")]]
    write_json(str(RESULTS), results)
    text = table(results)
    if not args.no_docs:
        write_readme_section("xla-emitters", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
