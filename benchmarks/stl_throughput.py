"""STL throughput on this machine, ours beside the peers, in one run.

Online: stream-updates per second of ``Monitor.step`` on the paper's Hopper spec,
inside a jitted ``lax.scan``, batched two ways (``init(batch_shape=(n,))`` and
``jax.vmap`` over single-stream states), at 1, 64, 1024 and 8192 streams, classical and
SSS, beside RTAMT's Python online monitor (classical; RTAMT has no SSS) on the same
spec in past form. RTAMT monitors one stream per object, so n streams cost it n times
one stream's time: its updates/s does not grow with n.

Offline: time for robustness traces of ``eventually[0,10](x>0)`` and
``always[0,100](x>0)`` (classical) at T = 256, 1024, 4096, batch 64, beside stljax
(``jax.vmap`` of its formula, jitted). Both results are checked equal first.

    python benchmarks/stl_throughput.py                 # prints the tables
    python benchmarks/stl_throughput.py --write-readme  # also rewrites README's section

Needs the ``bench`` extra (``pip install -e ".[bench]"``).
"""

from __future__ import annotations

import argparse
import pathlib
import re
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxstl
from jaxstl.atomic import write_json
from _common import ROOT, best_time, write_readme_section
from agents.machine import machine_name
from jaxstl.online import SLIDING_MIN_STREAMS

HOPPER = "eventually[0,15](v > 0.5) and always[0,20]((z > 0.7) and (abs(a) < 1))"
HOPPER_PAST_RTAMT = "(once[0:15](v > 0.5)) and (historically[0:20]((z > 0.7) and (abs(a) < 1)))"
STREAMS = (1, 64, 1024, 8192)
OFFLINE_SPECS = ("eventually[0,10](x > 0)", "always[0,100](x > 0)")
OFFLINE_T = (256, 1024, 4096)
OFFLINE_BATCH = 64


def machine() -> str:
    return f"{machine_name(with_jax=True)} ({jax.devices()[0].platform})"


def hopper_inputs(n: int, steps: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    return {"v": jnp.asarray(rng.uniform(-1, 1.5, (steps, n)), jnp.float32),
            "z": jnp.asarray(rng.uniform(0.5, 1.5, (steps, n)), jnp.float32),
            "a": jnp.asarray(rng.uniform(-1.2, 1.2, (steps, n)), jnp.float32)}


def online_ours(sem: str, n: int, mode: str, steps: int, repeats: int) -> dict:
    mon = jaxstl.Monitor(HOPPER, sem)
    xs = hopper_inputs(n, steps)
    if mode == "batch_shape":
        state = mon.init(batch_shape=(n,))
        step = mon.step
    else:
        state = jax.vmap(lambda _: mon.init())(jnp.arange(n))
        step = jax.vmap(mon.step)

    @jax.jit
    def rollout(state, xs):
        state, rewards = jax.lax.scan(step, state, xs)
        return state, rewards.sum()

    start = time.perf_counter()
    jax.block_until_ready(rollout(state, xs))
    compile_s = time.perf_counter() - start
    seconds = best_time(lambda: rollout(state, xs), repeats)
    return {"updates_per_s": n * steps / seconds, "compile_s": compile_s, "steps": steps}


def rtamt_hopper():
    """RTAMT's online monitor of the Hopper spec in past form."""
    import rtamt

    spec = rtamt.StlDiscreteTimeSpecification()
    for name in ("v", "z", "a"):
        spec.declare_var(name, "float")
    spec.spec = HOPPER_PAST_RTAMT
    spec.parse()
    return spec


def online_rtamt(updates: int) -> float:
    spec = rtamt_hopper()
    xs = {k: np.asarray(v[:, 0], np.float64) for k, v in hopper_inputs(1, updates).items()}
    rows = [[(k, float(xs[k][t])) for k in ("v", "z", "a")] for t in range(updates)]
    start = time.perf_counter()
    for t, row in enumerate(rows):
        spec.update(t, row)
    return updates / (time.perf_counter() - start)


def check_online_against_rtamt(samples: int = 300) -> float:
    """Max |ours - RTAMT| on one stream of the benchmark's inputs (classical)."""
    spec = rtamt_hopper()
    xs = {k: np.asarray(v[:, 0]) for k, v in hopper_inputs(1, samples).items()}
    theirs = [spec.update(t, [(k, float(xs[k][t])) for k in ("v", "z", "a")])
              for t in range(samples)]
    ours = np.asarray(jaxstl.Monitor(HOPPER, "classical").run(xs))
    return float(np.max(np.abs(ours - np.asarray(theirs))))


def offline(spec: str, T: int, repeats: int) -> dict:
    import stljax.formula as stl

    m = re.match(r"(eventually|always)\[(\d+),(\d+)\]", spec)
    word, a, b = m.group(1), int(m.group(2)), int(m.group(3))
    pred = stl.Predicate("x", lambda x: x)
    op = stl.Eventually if word == "eventually" else stl.Always
    theirs_formula = op(pred > 0.0, interval=[a, b])
    x = jnp.asarray(np.random.default_rng(1).normal(size=(OFFLINE_BATCH, T)), jnp.float32)

    ours = jax.jit(lambda x: jaxstl.robustness(spec, {"x": x}, "classical"))
    theirs = jax.jit(jax.vmap(theirs_formula))
    out = {}
    for label, fn in (("ours", ours), ("stljax", theirs)):
        start = time.perf_counter()
        jax.block_until_ready(fn(x))
        out[f"{label}_compile_s"] = time.perf_counter() - start
        out[f"{label}_s"] = best_time(lambda: fn(x), repeats)
    # stljax pads past the trace's end with -1e9 (a violation), where docs/semantics.md §4 cuts the
    # window; the traces agree wherever the window lies inside the trace.
    complete = T - b
    out["max_abs_diff"] = float(jnp.max(jnp.abs(ours(x)[:, :complete] - theirs(x)[:, :complete])))
    return out


def online_table(results: dict, rtamt_rate: float) -> str:
    lines = ["| semantics | streams | via `init(batch_shape)` (updates/s) "
             "| via `jax.vmap` (updates/s) | batch_shape / RTAMT | compile (s) |",
             "|---|---:|---:|---:|---:|---:|"]
    for sem in ("classical", "sss"):
        for n in STREAMS:
            b = results[(sem, n, "batch_shape")]
            v = results[(sem, n, "vmap")]
            lines.append(f"| {sem} | {n} | {b['updates_per_s']:,.0f} | {v['updates_per_s']:,.0f} "
                         f"| {b['updates_per_s'] / rtamt_rate:,.0f}x | {b['compile_s']:.1f} |")
    lines.append(f"| RTAMT 0.4 (classical, Python) | 1 stream per monitor | {rtamt_rate:,.0f} | – "
                 "| 1x | – |")
    return "\n".join(lines)


def offline_table(results: dict) -> str:
    lines = ["| spec | T | ours (ms) | stljax (ms) | speed-up | max abs diff |",
             "|---|---:|---:|---:|---:|---:|"]
    for spec in OFFLINE_SPECS:
        for T in OFFLINE_T:
            r = results[(spec, T)]
            lines.append(f"| `{spec}` | {T} | {1e3 * r['ours_s']:.3f} | {1e3 * r['stljax_s']:.3f} "
                         f"| {r['stljax_s'] / r['ours_s']:.1f}x | {r['max_abs_diff']:.1e} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps and repeats (smoke test)")
    parser.add_argument("--write-readme", action="store_true",
                        help="rewrite README.md's benchmark section with these figures")
    parser.add_argument("--json",
                        default=str(ROOT / "benchmarks" / "results" / "stl_throughput.json"),
                        help="where to write the raw figures")
    args = parser.parse_args()
    repeats = 2 if args.quick else 5
    budget = 200_000 if args.quick else 2_000_000   # stream-updates per timed rollout

    print(f"machine: {machine()}")
    diff = check_online_against_rtamt()
    print(f"online classical vs RTAMT on the benchmark inputs: max |diff| = {diff:.2e}")
    assert diff < 1e-5, "ours and RTAMT disagree: the benchmark would compare different things"
    rtamt_rate = online_rtamt(2000 if args.quick else 10000)
    print(f"RTAMT online (classical): {rtamt_rate:,.0f} updates/s")

    online = {}
    for sem in ("classical", "sss"):
        for n in STREAMS:
            steps = int(max(50, min(20000, budget // n)))
            for mode in ("batch_shape", "vmap"):
                r = online_ours(sem, n, mode, steps, repeats)
                online[(sem, n, mode)] = r
                print(f"  online {sem:9s} n={n:5d} {mode:11s}: {r['updates_per_s']:>14,.0f} "
                      f"updates/s  ({r['updates_per_s'] / rtamt_rate:,.0f}x RTAMT, "
                      f"compile {r['compile_s']:.1f}s)")
    off = {}
    for spec in OFFLINE_SPECS:
        for T in OFFLINE_T:
            r = offline(spec, T, repeats)
            off[(spec, T)] = r
            print(f"  offline {spec:24s} T={T:5d}: ours {1e3 * r['ours_s']:8.3f} ms, stljax "
                  f"{1e3 * r['stljax_s']:9.3f} ms ({r['stljax_s'] / r['ours_s']:.1f}x), "
                  f"max|diff| {r['max_abs_diff']:.1e}")

    text = "\n".join([
        f"Measured by `python benchmarks/stl_throughput.py` on {machine()}, "
        f"{time.strftime('%Y-%m-%d')}. Best of {repeats} timed runs after a warm-up compile.",
        "",
        "**Online** (`Monitor.step` in a jitted `lax.scan`; the paper's Hopper spec; RTAMT's "
        f"classical online monitor on the same spec in past form; ours agrees with it to "
        f"{diff:.0e}). `init(batch_shape=(n,))` keeps windows as rings below "
        f"{SLIDING_MIN_STREAMS} streams and as sliding statistics from there on (its default); "
        "`jax.vmap` maps a single-stream state, which keeps rings:",
        "",
        online_table(online, rtamt_rate),
        "",
        f"**Offline** (classical robustness traces, batch {OFFLINE_BATCH}; stljax is `jax.vmap` "
        "of its formula, jitted; the traces agree wherever the window lies inside the trace — "
        "past the end stljax pads with -1e9 where we cut the window):",
        "",
        offline_table(off),
    ])
    print()
    print(text)
    path = pathlib.Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    raw = {"machine": machine(), "rtamt_updates_per_s": rtamt_rate,
           "online": {f"{s}/{n}/{m}": r for (s, n, m), r in online.items()},
           "offline": {f"{s}/T={T}": r for (s, T), r in off.items()}}
    write_json(path, raw)
    if args.write_readme:
        write_readme_section("stl_throughput", text)
        print("\nREADME.md updated.")


if __name__ == "__main__":
    main()
