"""Where an episode starts: our env's reset states (Brax's env under MJX) beside
gymnasium's ``ENV-v5`` (C MuJoCo), the benchmark the paper trained on.

    python benchmarks/reset_states.py [--env ant ...] [--resets 1000] [--settle 50]
        [--solver-iterations N --ls-iterations M] [--ant-model gym-start] [--no-docs]

For each env, ``--resets`` seeded resets of each: the torso height and the joint angles
(``qpos``, mean and spread over the resets), the speeds (``qvel``), and the torso height
over the first ``--settle`` steps of zero action (where the reset pose comes to rest, and
how far it falls or bounces on its way: the lowest and highest height of each episode).
Ours under the env's own MJX solver, or under ``--solver-iterations`` / ``--ls-iterations``
(the Table 4 preset trains Ant under 4 and 20), and Ant's model under ``--ant-model``
(``envs.specs.ANT_MODELS``; default Brax's). The figures go to
``benchmarks/results/reset_states.json`` (kept between invocations: each adds or replaces
its env and solver's entry), the overview table to docs/benchmarks.md ("Where an episode
starts"), and each env's full table is printed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from _common import ROOT, write_readme_section
from agents.config import describe_solver
from agents.machine import machine_name
from jaxstl.atomic import write_json

RESULTS = ROOT / "benchmarks" / "results" / "reset_states.json"

# qpos index of the torso's height: the free joint's z in the 3-D robots, the slide joint
# rootz in the planar ones (gymnasium's and Brax's models agree on these)
HEIGHT_INDEX = {"ant": 2, "humanoid": 2, "hopper": 1, "walker2d": 1, "halfcheetah": 1,
                "swimmer": None}
ENVS = (*HEIGHT_INDEX, *(f"gym:{name}" for name in HEIGHT_INDEX if name != "humanoid"))
"""The benchmarks (Brax's models), and gymnasium's own models under MJX (``gym:NAME``, the
``--xml gym:NAME`` of ``jaxstl train``: docs/your-robot.md), each beside gymnasium's env."""


def base_env(env: str) -> str:
    """The benchmark an env name or label stands for (``gym:ant``, ``ant (gym-start)`` ->
    ``ant``)."""
    return env.split(" ")[0].split(":", 1)[-1]


def ours(env: str, resets: int, settle: int, solver=None, ant_model: str = "brax") -> dict:
    import jax
    import jax.numpy as jnp

    import envs
    from jaxstl import xla_cpu

    xla_cpu.apply()                     # as the trainer compiles its programs
    model = {} if ant_model == "brax" else {"ant_model": ant_model}
    stl_env = envs.make(env, terminate_when_unhealthy=False, solver=solver or None, **model)
    keys = jax.random.split(jax.random.PRNGKey(0), resets)
    h = HEIGHT_INDEX[base_env(env)]

    def positions(ps):      # MJX's data has qpos/qvel, Brax's generalized pipeline q/qd
        return (ps.qpos, ps.qvel) if hasattr(ps, "qpos") else (ps.q, ps.qd)

    @jax.jit
    def episodes(keys):
        state = jax.vmap(stl_env.reset)(keys)
        zero = jnp.zeros((resets, stl_env.action_size))

        def body(s, _):
            s = jax.vmap(stl_env.step)(s, zero)
            safety = s.metrics.get("safety", jnp.ones(resets))
            return s, (positions(s.pipeline_state)[0][:, h if h is not None else 0], safety)
        after, (heights, safety) = jax.lax.scan(body, state, None, length=settle)
        return (positions(state.pipeline_state), positions(after.pipeline_state)[0], heights,
                safety)

    (qpos, qvel), settled, heights, safety = jax.device_get(episodes(keys))
    return {"qpos": np.asarray(qpos), "qvel": np.asarray(qvel),
            "qpos_settled": np.asarray(settled), "heights": np.asarray(heights).T,
            "broken": np.any(np.asarray(safety).T <= 0, axis=1)}


def gymnasium_resets(env: str, resets: int, settle: int) -> dict:
    from peer_sbx import make_env

    # gymnasium's env as the peer benchmark scores it (termination off, in our wrapper,
    # whose info["stl_safety"] is the paper's safety part under classical semantics)
    gym_env = make_env(env, "classical", None, None)
    qpos, qvel, settled, heights, broken = [], [], [], [], []
    zero = np.zeros(gym_env.action_space.shape)
    h = HEIGHT_INDEX[env]
    for seed in range(resets):
        gym_env.reset(seed=seed)
        data = gym_env.unwrapped.data
        qpos.append(data.qpos.copy())
        qvel.append(data.qvel.copy())
        episode, safe = [], True
        for _ in range(settle):
            _, _, _, _, info = gym_env.step(zero)
            episode.append(float(data.qpos[h if h is not None else 0]))
            safe &= bool(info.get("stl_safety", 1.0) > 0)
        heights.append(episode)
        broken.append(not safe)
        settled.append(data.qpos.copy())
    return {"qpos": np.array(qpos), "qvel": np.array(qvel), "qpos_settled": np.array(settled),
            "heights": np.array(heights), "broken": np.array(broken)}


def _spread(values) -> dict:
    """Quantiles of one figure per episode."""
    q = np.quantile(values, [0.0, 0.05, 0.5, 0.95, 1.0])
    return dict(zip(("min", "p5", "median", "p95", "max"), map(float, q)))


def compare(env: str, resets: int, settle: int, solver=None, ant_model: str = "brax") -> dict:
    """Per-coordinate mean and std of both envs' reset states; the spread of each
    episode's lowest and highest torso height while it settles."""
    if settle < 1:
        raise SystemExit("--settle takes 1 or more")
    mine = ours(env, resets, settle, solver, ant_model)
    theirs = gymnasium_resets(base_env(env), resets, settle)
    out = {"env": env if ant_model == "brax" else f"{env} ({ant_model})", "resets": resets,
           "settle_steps": settle,
           "solver": describe_solver(solver) if solver else "the env's own",
           "safety_broken": {"ours": int(mine["broken"].sum()),
                             "gymnasium": int(theirs["broken"].sum())}}
    if HEIGHT_INDEX[base_env(env)] is not None:
        out["settle_heights"] = {
            who: {"lowest": _spread(d["heights"].min(1)),
                  "highest": _spread(d["heights"].max(1))}
            for who, d in (("ours", mine), ("gymnasium", theirs))}
    for field in ("qpos", "qvel", "qpos_settled"):
        if mine[field].shape[1] != theirs[field].shape[1]:
            raise SystemExit(f"{env}: {field} has {mine[field].shape[1]} coordinates here and "
                             f"{theirs[field].shape[1]} in gymnasium's model")
        out[field] = {who: {"mean": values.mean(0).tolist(), "std": values.std(0).tolist()}
                      for who, values in (("ours", mine[field]), ("gymnasium", theirs[field]))}
    return out


def summary(result: dict) -> str:
    env = result["env"]
    lines = [f"**{env}** ({result['resets']} resets each; MJX solver {result['solver']}; the "
             f"last rows over {result['settle_steps']} steps of zero action)", "",
             "| coordinate | ours: mean ± std | gymnasium: mean ± std |", "|---|---|---|"]
    for field in ("qpos", "qvel"):
        a, b = result[field]["ours"], result[field]["gymnasium"]
        for i, (ma, sa, mb, sb) in enumerate(zip(a["mean"], a["std"], b["mean"], b["std"])):
            lines.append(f"| {field}[{i}] | {ma:+.3f} ± {sa:.3f} | {mb:+.3f} ± {sb:.3f} |")
    h = HEIGHT_INDEX[base_env(env)]
    if h is not None:
        a, b = result["qpos_settled"]["ours"], result["qpos_settled"]["gymnasium"]
        lines.append(f"| torso height after {result['settle_steps']} zero-action steps | "
                     f"{a['mean'][h]:.3f} ± {a['std'][h]:.3f} | "
                     f"{b['mean'][h]:.3f} ± {b['std'][h]:.3f} |")
        for which in ("lowest", "highest"):
            a, b = (result["settle_heights"][w][which] for w in ("ours", "gymnasium"))
            show = lambda s: ("{min:.3f} / {p5:.3f} / {median:.3f} / {p95:.3f} / {max:.3f}"  # noqa: E731
                              .format(**s))
            lines.append(f"| {which} torso height in those steps, min / 5% / median / 95% / "
                         f"max over the episodes | {show(a)} | {show(b)} |")
    broken = result["safety_broken"]
    lines.append(f"| episodes whose safety part breaks in those steps (the paper's spec) | "
                 f"{broken['ours']} of {result['resets']} | {broken['gymnasium']} of "
                 f"{result['resets']} |")
    return "\n".join(lines)


def overview(kept: dict) -> str:
    """One row per env and solver measured: where the torso starts and comes to rest, and
    how often standing still breaks the paper's safety part."""
    lines = ["| env | MJX solver | resets | torso height at reset: ours / gymnasium | lowest "
             "torso height in the first steps, 5% / median: ours / gymnasium | zero-action "
             "episodes breaking the safety part: ours / gymnasium |",
             "|---|---|---:|---|---|---|"]
    for result in kept.values():
        h = HEIGHT_INDEX[base_env(result["env"])]
        if h is None:
            start = low = "-"
        else:
            start = " / ".join(f"{result['qpos'][w]['mean'][h]:.3f} ± "
                               f"{result['qpos'][w]['std'][h]:.3f}" for w in ("ours", "gymnasium"))
            low = " / ".join("{p5:.3f}, {median:.3f}".format(
                **result["settle_heights"][w]["lowest"]) for w in ("ours", "gymnasium"))
        broken = result["safety_broken"]
        lines.append(f"| {result['env']} | {result['solver']} | {result['resets']} | {start} | "
                     f"{low} | {broken['ours']} / {broken['gymnasium']} |")
    steps = {r["settle_steps"] for r in kept.values()}
    lines += ["", f"Each row: `python benchmarks/reset_states.py --env ENV` (seeded resets of "
              f"each env, then {', '.join(map(str, sorted(steps)))} steps of zero action); "
              "ours is the env `jaxstl train --env ENV` trains on (Brax's model under MJX, "
              "`gym:ENV`: gymnasium's model under MJX; `ant (gym-start)`: `--ant-model "
              "gym-start`), gymnasium's is `ENV-v5` in C MuJoCo. "
              "Every coordinate's figures: `benchmarks/results/reset_states.json`."]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", nargs="+", default=["ant"], choices=ENVS)
    parser.add_argument("--resets", type=int, default=1000)
    parser.add_argument("--settle", type=int, default=50)
    parser.add_argument("--solver-iterations", type=int)
    parser.add_argument("--ls-iterations", type=int)
    parser.add_argument("--ant-model", default="brax",
                        help="Ant's model (envs.specs.ANT_MODELS; the ant env only)")
    parser.add_argument("--no-docs", action="store_true", help="leave docs/benchmarks.md")
    args = parser.parse_args(argv)
    from envs.specs import ANT_MODELS

    if args.ant_model not in ANT_MODELS:
        raise SystemExit(f"--ant-model: choose one of {', '.join(ANT_MODELS)}")
    if args.ant_model != "brax" and args.env != ["ant"]:
        raise SystemExit("--ant-model is a model of the ant env: --env ant only")
    if args.resets < 2:
        raise SystemExit("--resets takes 2 or more")
    from agents.config import solver_options

    solver = solver_options(args.solver_iterations, args.ls_iterations)
    for env in args.env:
        result = compare(env, args.resets, args.settle, solver, args.ant_model)
        result.update(machine=machine_name(),
                      date=time.strftime("%Y-%m-%d"))
        print(summary(result), end="\n\n", flush=True)
        # read again before writing: another invocation may have added an entry
        kept = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
        kept[f"{result['env']} | solver {result['solver']}"] = result
        write_json(RESULTS, kept)
        if not args.no_docs:
            write_readme_section("reset-states", overview(kept))
    return 0


if __name__ == "__main__":
    sys.exit(main())
