"""The trainer's memory and start-up, measured beside an older version of the code.

    python benchmarks/trainer_footprint.py --baseline be4390e [--core 1] [--only ...]

Each measurement is one process (``benchmarks/footprint_child.py``) pinned to one core with
a cold XLA cache, run once against this checkout and once against ``--baseline`` (a git
worktree of that commit, made under ``/tmp``), on the same machine:

- ``cell ENV``: peak RSS of a Table 4 cell (crossq, five semantics, the preset's budget
  and replay capacity) through start-up, its first two training chunks, an evaluation and
  two checkpoint saves (the buffers are preallocated, so the peak is reached by then), and
  the seconds of each save;
- ``first-update ENV``: ``jaxstl train --env ENV``'s time to its first gradient update;
- ``budget hopper``: a 15-minute ``--time-budget-min`` run (both versions at once, one core
  each): env steps reached and the minutes left unused.

Results go to ``benchmarks/results/trainer_footprint.json`` (kept between invocations:
``--only`` re-measures some) and the table to docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

from _common import ROOT, write_readme_section
from agents.machine import machine_name
from jaxstl.atomic import write_text

RESULTS = ROOT / "benchmarks" / "results" / "trainer_footprint.json"
CHILD = ROOT / "benchmarks" / "footprint_child.py"
CELL_ENVS = ("hopper", "humanoid", "walker2d", "halfcheetah", "ant", "swimmer")
MEASUREMENTS = (*(f"cell {env}" for env in CELL_ENVS), "first-update hopper",
                "first-update humanoid", "budget hopper")
# issue 31's targets: a Humanoid cell within 4 GB, every other env's within 3 GB
PEAK_TARGET_GB = {"humanoid": 4.0}
DEFAULT_PEAK_TARGET_GB = 3.0


def _commit(path: str) -> str:
    """The commit checked out at ``path``, marked ``+changes`` where its tree differs."""
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=path,
                          capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=path,
                           capture_output=True, text=True).stdout.strip()
    return head + ("+changes" if dirty else "")


def worktree(ref: str) -> str:
    """A checkout of ``ref`` under /tmp (made once)."""
    sha = subprocess.run(["git", "rev-parse", ref], cwd=ROOT, check=True, capture_output=True,
                         text=True).stdout.strip()
    path = os.path.join(tempfile.gettempdir(), f"jaxstl-{sha[:10]}")
    if not os.path.isdir(path):
        subprocess.run(["git", "worktree", "add", "--detach", path, sha], cwd=ROOT, check=True,
                       capture_output=True)
    return path


def launch(code: str, mode: str, env: str, core: int, out: str) -> subprocess.Popen:
    environment = {**os.environ, "PYTHONPATH": code, "JAXSTL_XLA_CACHE": ""}
    return subprocess.Popen(["taskset", "-c", str(core), sys.executable, str(CHILD), mode, env,
                             out], env=environment, cwd=code, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


def measure(code: str, mode: str, env: str, core: int) -> dict:
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as fh:
        out = fh.name
    process = launch(code, mode, env, core, out)
    _, err = process.communicate()
    if process.returncode:
        raise SystemExit(f"{mode} {env} on {code} failed:\n{err[-2000:]}")
    with open(out) as fh:
        return json.load(fh)


def measure_side_by_side(codes: dict, mode: str, env: str) -> dict:
    """Both versions at once, one per core (the 15-minute budget runs)."""
    outs, running = {}, {}
    for core, (name, code) in enumerate(codes.items()):
        with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as fh:
            outs[name] = fh.name
        running[name] = launch(code, mode, env, core, outs[name])
    results = {}
    for name, process in running.items():
        _, err = process.communicate()
        if process.returncode:
            raise SystemExit(f"{mode} {env} ({name}) failed:\n{err[-2000:]}")
        with open(outs[name]) as fh:
            results[name] = json.load(fh)
    return results


def table(results: dict, baseline: str) -> str:
    def get(name, key):
        entry = results.get(name)
        return None if entry is None else entry.get(key)

    def pair(metric, fmt, name):
        old, new = (get(f"{v} {name}", metric) for v in ("baseline", "current"))
        shown = ["not measured" if x is None else fmt.format(x) for x in (old, new)]
        ratio = f"{new / old:.2f}x" if old and new is not None else ""
        return (*shown, ratio)

    lines = [f"Measured by `python benchmarks/trainer_footprint.py --baseline {baseline}` on "
             f"{results.get('machine', 'this machine')}: each figure is one process pinned "
             "to one core, cold XLA cache, the baseline commit's code and today's on the "
             "same machine in one session (the other core running at most one other "
             "measurement or the test suite: compare the ratios, not the seconds across "
             "tables).",
             "",
             f"| measurement | {baseline} | now | now / then |", "|---|---|---|---|"]
    for env in ("hopper", "humanoid"):
        lines.append("| peak RSS, Table 4 cell (crossq, 5 semantics), %s | %s | %s | %s |"
                     % (env, *pair("peak_rss_gib", "{:.2f} GiB", f"cell {env}")))
        old = get(f"baseline cell {env}", "checkpoint_save_s")
        new = get(f"current cell {env}", "checkpoint_save_s")
        if old and new:
            lines.append(f"| checkpoint save, {env} cell (first, second) | "
                         + ", ".join(f"{x:.1f} s" for x in old) + " | "
                         + ", ".join(f"{x:.1f} s" for x in new) + f" | "
                         f"{sum(new) / sum(old):.2f}x |")
    for env in ("hopper", "humanoid"):
        lines.append("| time to first update, `jaxstl train --env %s` | %s | %s | %s |"
                     % (env, *pair("first_update_s", "{:.0f} s", f"first-update {env}")))
    for env in ("hopper", "humanoid"):
        lines.append("| time to first update, Table 4 cell (5 semantics), %s | %s | %s | %s |"
                     % (env, *pair("first_update_s", "{:.0f} s", f"cell {env}")))
    lines.append("| 15-min budget, hopper: env steps reached | %s | %s | %s |"
                 % pair("env_steps", "{:,}", "budget hopper"))
    lines.append("| 15-min budget, hopper: minutes left unused | %s | %s | %s |"
                 % pair("unused_min", "{:.1f}", "budget hopper"))
    tried = results.get("per-semantics-programs cell hopper")
    if tried:
        lines += ["", f"Tried and not kept: one chunk program per semantics instead of the five "
                  f"unrolled in one (the Hopper cell measured the same way): peak "
                  f"{tried['peak_rss_gib']:.2f} GiB, time to first update "
                  f"{tried['first_update_s']:.0f} s (five compiles one after another)."]
    shared = results.get("shared-physics cell hopper")
    # the code it was measured beside (before XLA's older emitters), else today's
    current = results.get("default-emitters cell hopper") or results.get("current cell hopper")
    if shared and current:
        lines += ["", "Tried and not kept yet: the semantics' physics stepped as one vmapped "
                  f"computation ({shared['code']}; the Hopper cell measured the same way, "
                  "beside the other measurements): peak "
                  f"{shared['peak_rss_gib']:.2f} GiB against {current['peak_rss_gib']:.2f}, "
                  f"time to first update {shared['first_update_s']:.0f} s against "
                  f"{current['first_update_s']:.0f} s, a training chunk "
                  f"{shared['chunk_s']:.0f} s against {current['chunk_s']:.0f} s."]
    lines += ["", "Peak RSS of every env's Table 4 cell (crossq, five semantics, its preset "
              "budget and replay capacity), today's code, against the targets:", "",
              "| env | peak RSS | target | met | measured on |", "|---|---:|---:|---|---|"]
    for env in CELL_ENVS:
        entry = results.get(f"current cell {env}")
        target = PEAK_TARGET_GB.get(env, DEFAULT_PEAK_TARGET_GB)
        if entry is None:
            lines.append(f"| {env} | not measured | {target:g} GB | | |")
            continue
        gb = entry["peak_rss_gib"] * 2**30 / 1e9
        lines.append(f"| {env} | {entry['peak_rss_gib']:.2f} GiB ({gb:.2f} GB) | {target:g} GB | "
                     f"{'yes' if gb <= target else 'no'} | {entry.get('commit', 'not recorded')} |")
    earlier = [(env, results.get(f"{label} cell {env}"), what) for env in CELL_ENVS
               for label, what in (("default-emitters", "with XLA's default fusion emitters"),
                                   ("compile-after-init", "with the older emitters, the chunk "
                                    "program compiled after the init"))
               if results.get(f"{label} cell {env}")]
    if earlier:
        lines += ["", "The same cells on earlier code: " + "; ".join(
            f"{env} {entry['peak_rss_gib']:.2f} GiB {what} ({entry['commit']})"
            for env, entry, what in earlier) + "."]
    lines += ["", *results.get("notes", [])] if results.get("notes") else []
    budget = results.get("current budget hopper", {}).get("measured_on")
    if budget:
        lines += ["", f"The 15-minute budget's \"now\" was measured on {budget}."]
    for env in ("hopper", "humanoid"):
        old, new = (get(f"{v} first-update {env}", "chunk_s") for v in ("baseline", "current"))
        if old and new:
            lines.append(f"- A training chunk of `jaxstl train --env {env}` (5,000 env steps) "
                         f"took {new:.1f} s against {old:.1f} s ({new / old:.2f}x).")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, help="git ref of the code to compare with")
    parser.add_argument("--core", type=int, default=1, help="core of the one-core runs")
    parser.add_argument("--only", nargs="*", choices=MEASUREMENTS, default=None,
                        help="measure these again (default: those not in the results yet)")
    parser.add_argument("--versions", nargs="*", choices=("baseline", "current"),
                        default=("baseline", "current"))
    parser.add_argument("--merge", nargs="*", default=(),
                        help="file these footprint_child.py outputs (JSON) into the results, "
                             "under today's code or the baseline by the code they ran: for "
                             "measurements of two invocations that ran at once")
    args = parser.parse_args(argv)
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    for path in args.merge:
        with open(path) as fh:
            result = json.load(fh)
        version = "current" if os.path.samefile(result["code"], ROOT) else "baseline"
        results[f"{version} {result['mode']} {result['env']}"] = result
    if args.merge:
        write_text(RESULTS, json.dumps(results, indent=1) + "\n")
        if args.only is None:
            args.only = []     # merging only
    codes = {"baseline": worktree(args.baseline), "current": str(ROOT)}
    for measurement in MEASUREMENTS:
        wanted = [v for v in args.versions if args.only is None and f"{v} {measurement}"
                  not in results or args.only is not None and measurement in args.only]
        if not wanted:
            continue
        mode, env = measurement.split()
        print(f"measuring {measurement} ({', '.join(wanted)}) ...", flush=True)
        if mode == "budget":
            got = measure_side_by_side({v: codes[v] for v in wanted}, mode, env)
        else:
            got = {v: measure(codes[v], mode, env, args.core) for v in wanted}
        # read again before writing: another invocation may have measured something else
        results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
        for version, result in got.items():
            result["commit"] = _commit(codes[version])
            results[f"{version} {measurement}"] = result
        results["machine"] = machine_name()
        results["baseline"] = args.baseline
        write_text(RESULTS, json.dumps(results, indent=1) + "\n")
    text = table(results, args.baseline)
    print(text)
    write_readme_section("trainer-footprint", text)


if __name__ == "__main__":
    main()
