"""What ``envs.gym.STLReward`` costs a gymnasium user, plain env beside wrapped, in one run.

- **per call**: a jitted no-op's dispatch, the JAX monitor bank's step (dispatch, transfer
  and arithmetic: the ``monitor="jax"`` path), the host monitor's step, and the signal read;
- **random-action loop**: all six benchmarks, all five semantics, plain vs wrapped
  (host monitors; and the jax path under SSS), in alternating rounds, best round kept;
- **vector envs**: 8 Hopper-v5 sub-envs, ``SyncVectorEnv`` and ``AsyncVectorEnv``, plain
  vs ``envs.gym.make_vec`` (host and jax monitors);
- **training**: stable-baselines3 SAC and sbx SAC on Hopper-v5, plain vs wrapped (host;
  and jax), alternating rounds of ``model.learn`` after a warm-up, best round kept.

    python benchmarks/gym_wrapper.py [--quick] [--write-readme]

The trainers need ``pip install torch==2.13.0 && pip install -e ".[bench]"``; without
them that part is skipped and says so. Default torch and XLA settings throughout.
"""

from __future__ import annotations

import argparse
import time
import warnings


from agents.machine import machine_name
from jaxstl.atomic import write_json
from _common import ROOT, write_readme_section

GYM_IDS = ("HalfCheetah-v5", "Hopper-v5", "Ant-v5", "Walker2d-v5", "Swimmer-v5", "Humanoid-v5")
SEMANTICS = ("classical", "agm", "lse", "softmax", "sss")


def _quiet():
    warnings.simplefilter("ignore")


def per_call_costs(repeats: int = 20000) -> dict:
    """Microseconds per call of the pieces of one wrapped step (Hopper, SSS)."""
    import gymnasium as gym
    import jax
    import jax.numpy as jnp

    import jaxstl
    from envs import get_spec
    from envs.gym import _MonitorBank, mujoco_signals

    spec = get_spec("hopper")
    env = gym.make("Hopper-v5")
    env.reset(seed=0)
    read = mujoco_signals(spec)
    action = env.action_space.sample()
    sig = read(env, None, action)

    def per_call(fn, n):
        fn()
        start = time.perf_counter()
        for _ in range(n):
            fn()
        return (time.perf_counter() - start) / n * 1e6

    noop = jax.jit(lambda x: x + 1)
    x = jnp.zeros(())
    jax.block_until_ready(noop(x))
    out = {"jit_noop_dispatch_us": per_call(lambda: noop(x).block_until_ready(), repeats // 4)}
    safety = jaxstl.parse(spec.safety)
    for kind in ("jax", "host"):
        bank = _MonitorBank(spec.formula, safety, jaxstl.semantics("sss"), 1, kind)
        out[f"{kind}_monitor_step_us"] = per_call(lambda: bank.step((sig,), (False,)),
                                                  repeats // (4 if kind == "jax" else 1))
    out["signal_read_us"] = per_call(lambda: read(env, None, action), repeats)
    return out


def _loop(env, steps: int, seed: int) -> float:
    """Env steps per second of a random-action loop (resets included)."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps)]
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def random_loops(steps: int, rounds: int) -> list:
    import gymnasium as gym

    from envs.gym import STLReward

    rows = []
    for gym_id in GYM_IDS:
        variants = {"plain": gym.make(gym_id)}
        for sem in SEMANTICS:
            variants[sem] = STLReward(gym.make(gym_id), semantics=sem)
        variants["sss, jax"] = STLReward(gym.make(gym_id), semantics="sss", monitor="jax")
        best = {name: 0.0 for name in variants}
        for r in range(rounds):
            for name, env in variants.items():
                best[name] = max(best[name], _loop(env, steps, seed=r))
        for name in variants:
            if name != "plain":
                rows.append({"env": gym_id, "semantics": name, "plain_steps_per_s": best["plain"],
                             "wrapped_steps_per_s": best[name],
                             "overhead_pct": 100 * (best["plain"] / best[name] - 1)})
        print(f"  {gym_id}: plain {best['plain']:,.0f} steps/s; " + ", ".join(
            f"{n} {100 * (best['plain'] / best[n] - 1):+.0f}%" for n in variants if n != "plain"),
            flush=True)
    return rows


def vector_envs(num_envs: int, steps: int, rounds: int) -> list:
    import gymnasium as gym

    from envs.gym import make_vec

    rows = []
    for mode in ("sync", "async"):
        variants = {"plain": gym.make_vec("Hopper-v5", num_envs, vectorization_mode=mode),
                    "host": make_vec("Hopper-v5", num_envs, vectorization_mode=mode),
                    "jax": make_vec("Hopper-v5", num_envs, vectorization_mode=mode,
                                    monitor="jax")}
        best = {name: 0.0 for name in variants}
        for r in range(rounds):
            for name, env in variants.items():
                env.reset(seed=r)
                env.action_space.seed(r)
                actions = [env.action_space.sample() for _ in range(steps)]
                start = time.perf_counter()
                for action in actions:
                    env.step(action)
                best[name] = max(best[name], steps * num_envs / (time.perf_counter() - start))
        for env in variants.values():
            env.close()
        for name in ("host", "jax"):
            rows.append({"mode": mode, "monitor": name, "num_envs": num_envs,
                         "plain_steps_per_s": best["plain"], "wrapped_steps_per_s": best[name],
                         "overhead_pct": 100 * (best["plain"] / best[name] - 1)})
        print(f"  {mode} x{num_envs}: plain {best['plain']:,.0f} env-steps/s; host "
              f"{rows[-2]['overhead_pct']:+.1f}%, jax {rows[-1]['overhead_pct']:+.1f}%", flush=True)
    return rows


def trainers(steps: int, warmup: int, rounds: int) -> list:
    import gymnasium as gym

    from envs.gym import STLReward

    rows = []
    for library in ("stable-baselines3", "sbx"):
        try:
            if library == "sbx":
                from sbx import SAC
            else:
                from stable_baselines3 import SAC
        except ImportError as err:
            print(f"  {library} skipped: {err}")
            rows.append({"library": library, "skipped": str(err)})
            continue
        makers = {"plain": lambda: gym.make("Hopper-v5"),
                  "host": lambda: STLReward(gym.make("Hopper-v5"), semantics="sss"),
                  "jax": lambda: STLReward(gym.make("Hopper-v5"), semantics="sss", monitor="jax")}
        models = {}
        for name, make in makers.items():
            model = SAC("MlpPolicy", make(), learning_starts=100, seed=0, verbose=0)
            model.learn(warmup)  # compiles (sbx), fills past learning_starts
            models[name] = model
        best = {name: 0.0 for name in models}
        for _ in range(rounds):
            for name, model in models.items():
                start = time.perf_counter()
                model.learn(steps, reset_num_timesteps=False)
                best[name] = max(best[name], steps / (time.perf_counter() - start))
        for name in ("host", "jax"):
            rows.append({"library": library, "monitor": name, "plain_steps_per_s": best["plain"],
                         "wrapped_steps_per_s": best[name],
                         "overhead_pct": 100 * (best["plain"] / best[name] - 1)})
        print(f"  {library} SAC: plain {best['plain']:.1f} steps/s; host "
              f"{rows[-2]['overhead_pct']:+.1f}%, jax {rows[-1]['overhead_pct']:+.1f}%", flush=True)
    return rows


def readme_text(result: dict) -> str:
    c = result["per_call_us"]
    lines = [f"Measured by `python benchmarks/gym_wrapper.py` on {result['machine']}; one run, "
             "plain and wrapped side by side in alternating rounds, the best round of each "
             "kept; default torch and XLA settings.", "",
             f"Per call (Hopper, SSS): the host monitors (reward and safety) "
             f"{c['host_monitor_step_us']:.1f} µs, the signal read {c['signal_read_us']:.1f} µs; "
             f"the jitted JAX monitors {c['jax_monitor_step_us']:.0f} µs, of which a jitted "
             f"no-op's dispatch alone is {c['jit_noop_dispatch_us']:.0f} µs.", ""]
    trainer_rows = [r for r in result["trainers"] if "skipped" not in r]
    if trainer_rows:
        lines += ["| trainer (Hopper-v5) | plain steps/s | wrapped, host | overhead | wrapped, jax | overhead |",
                  "|---|---:|---:|---:|---:|---:|"]
        for lib in dict.fromkeys(r["library"] for r in trainer_rows):
            host, jax_ = (next(r for r in trainer_rows if r["library"] == lib and r["monitor"] == m)
                          for m in ("host", "jax"))
            lines.append(f"| {lib} SAC | {host['plain_steps_per_s']:.1f} | "
                         f"{host['wrapped_steps_per_s']:.1f} | {host['overhead_pct']:+.1f}% | "
                         f"{jax_['wrapped_steps_per_s']:.1f} | {jax_['overhead_pct']:+.1f}% |")
        lines.append("")
    for r in result["trainers"]:
        if "skipped" in r:
            lines.append(f"({r['library']} not installed: skipped.)")
    lines += ["Random-action loop, env steps/s and the wrapper's overhead:", "",
              "| env | plain | " + " | ".join(SEMANTICS) + " | sss, jax |",
              "|---|---:|" + "---:|" * (len(SEMANTICS) + 1)]
    for gym_id in GYM_IDS:
        rows = [r for r in result["random_loop"] if r["env"] == gym_id]
        lines.append(f"| {gym_id} | {rows[0]['plain_steps_per_s']:,.0f} | " + " | ".join(
            f"{r['overhead_pct']:+.0f}%" for r in rows) + " |")
    lines += ["", f"Vector envs ({result['vector'][0]['num_envs']} Hopper-v5 sub-envs, "
              "`envs.gym.make_vec`), env steps/s:", "",
              "| vector env | plain | host monitors | overhead | one batched jax call | overhead |",
              "|---|---:|---:|---:|---:|---:|"]
    for mode in ("sync", "async"):
        host, jax_ = (next(r for r in result["vector"] if r["mode"] == mode and r["monitor"] == m)
                      for m in ("host", "jax"))
        lines.append(f"| {mode} | {host['plain_steps_per_s']:,.0f} | "
                     f"{host['wrapped_steps_per_s']:,.0f} | {host['overhead_pct']:+.1f}% | "
                     f"{jax_['wrapped_steps_per_s']:,.0f} | {jax_['overhead_pct']:+.1f}% |")
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps (a smoke run)")
    parser.add_argument("--write-readme", action="store_true",
                        help="write the figures into README.md")
    args = parser.parse_args(argv)
    _quiet()
    import jax

    loop_steps, rounds = (300, 1) if args.quick else (3000, 3)
    result = {"machine": f"{machine_name(with_jax=True)}, {jax.device_count()} device(s) "
                         f"({jax.devices()[0].platform})"}
    print("per call ...", flush=True)
    result["per_call_us"] = per_call_costs(2000 if args.quick else 20000)
    print(result["per_call_us"])
    print("random-action loops ...", flush=True)
    result["random_loop"] = random_loops(loop_steps, rounds)
    print("vector envs ...", flush=True)
    result["vector"] = vector_envs(8, 50 if args.quick else 400, rounds)
    print("trainers ...", flush=True)
    result["trainers"] = trainers(*((100, 200, 1) if args.quick else (1500, 500, 2)))
    if not args.quick:
        write_json(ROOT / "benchmarks" / "results" / "gym_wrapper.json", result)
    text = readme_text(result)
    print(text)
    if args.write_readme:
        write_readme_section("gym_wrapper", text)


if __name__ == "__main__":
    main()
