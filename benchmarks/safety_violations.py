"""Where and how a trained policy breaks its spec's safety part: for each episode, the first
step whose safety robustness is not positive, and the safety signals' values there.

The episodes are the ones ``jaxstl evaluate RUN`` rolls out, so the SAT count is the same:
the same random stream (``agents.evaluate.EVAL_STREAM``) and the same XLA settings
(:mod:`jaxstl.xla_cpu`). Under another compiler setting the float rounding differs and so
do the episodes: Hopper's LSE controller of results/table4/hopper, scored on a held-out spec
near its edge, satisfied it in 3 of 20 episodes under XLA's default settings and in 0 of 20
under ours, as evaluate counts. They are rolled out under the run's own MJX solver or
another (``--solver-iterations``, ``--ls-iterations``). On Ant it tells a launch from the
reset pose (a violation in the first steps) from a gait that bounces the torso past 1 m
later on. ``--zero-action`` rolls out the run's env with every
action 0 instead (how often the reset states alone break the safety part). ``--spec`` (and
``--safety``) score the episodes on another spec, as ``jaxstl evaluate --spec`` does: which
part of a user's spec a trained controller breaks, and where. ``--deterministic`` rolls out
the actor's mean action (as ``jaxstl evaluate --deterministic``): whether the breaks are the
sampled actions' or the policy's own.

Beside the signals it counts, per broken episode, the steps at which the safety part is
broken, and it reads the reward the run trained on (the spec's online robustness under
``--semantics``) at the first of them: where that reward is still positive, the learner was
paid for the step that broke its spec. It also reads each top-level part of the spec the run
trained on (each conjunct: the goal and the safety part of ``eventually(goal) and
always(safe)``) there, as its own online robustness under ``--semantics``: which part the
reward was negative for, and by how much (for a spec trained as written, the reward is the
conjunction of these parts).

    python benchmarks/safety_violations.py RUN [--policy last|best] [--semantics sss]
        [--episodes 100] [--solver-iterations N --ls-iterations M] [--zero-action]
        [--deterministic] [--spec TEXT [--safety TEXT]] [--json OUT]

Prints a Markdown summary; ``--json`` keeps every episode's first violation and values.
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

import envs
import jaxstl
from agents.config import solver_options, with_solver
from agents.evaluate import evaluation_key, rollout, scored_formula, scored_on
from agents.policies import load_policy
from jaxstl import syntax as S
from jaxstl import xla_cpu
from jaxstl.atomic import write_json

STEP_BINS = (0, 50, 200, 1_000_000)
"""First-violation steps are counted in [0, 50), [50, 200) and from 200 on: the reset
transient, the early gait, the rest."""


def part_robustness(formula: S.Formula, semantics: str, first: dict, signals: dict) -> dict:
    """``{text: [episodes, steps]}``: the online robustness under ``semantics`` of each
    top-level conjunct of ``formula`` (the whole formula where it is no conjunction), over
    the traced episodes' ``signals`` ``[episodes, steps]``, after the reset state's
    ``first`` ``[episodes]`` (as the env's monitor reads them: the reset state, then each
    step's)."""
    parts = formula.children() if isinstance(formula, S.And) else (formula,)
    out = {}
    for part in parts:
        traces = {n: np.concatenate([first[n][:, None], signals[n]], axis=1)
                  for n in part.signals}
        out[str(part)] = np.asarray(jaxstl.Monitor(part, semantics).run(traces))[:, 1:]
    return out


def first_violations(run: str, policy: str, semantics: str, episodes: int, solver: dict,
                     seed: int = 0, zero_action: bool = False, spec=None,
                     safety=None, deterministic: bool = False) -> dict:
    config, meta, params = load_policy(run, policy)
    config = with_solver(config.replace(terminate_when_unhealthy=False), solver)
    config = scored_on(config, spec, safety)
    safety_text = envs.spec_texts(config.env, config.spec or None, config.safety or None)[1]
    if safety_text is None:
        raise SystemExit(f"{config.env}'s spec has no safety part to break")
    names = jaxstl.parse(safety_text).signals
    trained_on = scored_formula(config, semantics)
    traced = tuple(dict.fromkeys(names + trained_on.signals))
    # evaluate's own rollout and random stream, with the spec's signals traced
    _, trace = jax.device_get(rollout(
        config, semantics, params[semantics][0], episodes, evaluation_key(seed),
        deterministic=deterministic, policy="zero" if zero_action else None, signals=traced))
    safety, alive, reward = trace["safety"], trace["alive"], trace["reward"]
    signals = {n: trace[f"signal/{n}"] for n in traced}
    parts = part_robustness(trained_on, semantics,
                            {n: trace[f"first/{n}"] for n in traced}, signals)
    broken = alive & ~(safety > 0)
    rows = []
    for e in range(episodes):
        if broken[e].any():
            t = int(np.argmax(broken[e]))
            rows.append({"episode": e, "step": t, "broken_steps": int(broken[e].sum()),
                         "length": int(alive[e].sum()), "reward": float(reward[e, t]),
                         "mean_reward": float(reward[e][alive[e]].mean()),
                         "parts": {text: float(v[e, t]) for text, v in parts.items()},
                         **{n: float(signals[n][e, t]) for n in names}})
    return {"run": run, "policy": "zero action" if zero_action else policy,
            "actions": "mean" if deterministic and not zero_action else "sampled",
            "semantics": semantics, "env": config.env, "signals": list(names),
            "episodes": episodes, "safety": safety_text, "parts": list(parts),
            "solver": config.solver or "the env's own", "SAT": episodes - len(rows),
            "violations": rows}


def summary(result: dict) -> str:
    rows = result["violations"]
    steps = np.array([r["step"] for r in rows])
    bins = [f"{int(np.sum((steps >= lo) & (steps < hi)))} in [{lo}, "
            f"{hi if hi < 1_000_000 else 'end'})" for lo, hi in zip(STEP_BINS, STEP_BINS[1:])]
    who = "zero action" if result["policy"] == "zero action" else \
        f"{result['policy']} policy, {result['semantics']}"
    if result.get("actions") == "mean":
        who += ", mean actions"
    lines = [f"{result['run']} ({who}), "
             f"{result['episodes']} episodes, MJX solver {result['solver']}: "
             f"SAT {result['SAT']}/{result['episodes']}; safety part `{result['safety']}`.",
             f"- first violation steps: {', '.join(bins)}"]
    if not rows:
        return "\n".join(lines)
    spread = lambda key: _spread([r[key] for r in rows])  # noqa: E731
    names = result.get("signals") or [k for k in rows[0] if k not in ("episode", "step")]
    for n in names:
        lines.append(f"- `{n}` at the first violation: {spread(n)}")
    if "broken_steps" in rows[0]:
        paid = sum(r["reward"] > 0 for r in rows)
        lines += [f"- steps with the safety part broken, per broken episode: "
                  f"{spread('broken_steps')} (episodes of {spread('length')} steps)",
                  f"- the reward the run trained on ({result['semantics']}) at the first "
                  f"violation: {spread('reward')}; positive in {paid} of {len(rows)} "
                  f"(its mean over the episode: {spread('mean_reward')})"]
    for text in result.get("parts", ()):
        at = [r["parts"][text] for r in rows]
        lines.append(f"- part `{text}` ({result['semantics']}, online) at the first "
                     f"violation: {_spread(at)}; negative in {sum(v < 0 for v in at)} of "
                     f"{len(rows)}")
    return "\n".join(lines)


def _spread(values) -> str:
    """min, median and max of ``values`` (one number where they are all equal); whole
    numbers and those of 100 or more to the unit, never with an exponent (1000, not 1e+03)."""
    values = np.asarray(values, np.float64)
    as_text = lambda v: f"{v:.0f}" if v == round(v) or abs(v) >= 100 else f"{v:.3g}"  # noqa: E731
    if values.min() == values.max():
        return as_text(values.min())
    return (f"min {as_text(values.min())}, median {as_text(np.median(values))}, "
            f"max {as_text(values.max())}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run")
    parser.add_argument("--policy", choices=("last", "best"), default="last")
    parser.add_argument("--semantics", default="sss")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed (as evaluate)")
    parser.add_argument("--solver-iterations", type=int)
    parser.add_argument("--ls-iterations", type=int)
    parser.add_argument("--zero-action", action="store_true",
                        help="act 0 at every step instead of the policy")
    parser.add_argument("--deterministic", action="store_true",
                        help="the actor's mean action instead of a sampled one")
    parser.add_argument("--spec", help="score on this spec instead of the run's")
    parser.add_argument("--safety", help="... and this safety part (default its always part)")
    parser.add_argument("--json", help="write every episode's first violation here")
    args = parser.parse_args(argv)
    xla_cpu.apply()          # as jaxstl evaluate compiles its rollouts: the same episodes
    solver = solver_options(args.solver_iterations, args.ls_iterations)
    result = first_violations(args.run, args.policy, args.semantics, args.episodes, solver,
                              args.seed, args.zero_action, args.spec, args.safety,
                              args.deterministic)
    print(summary(result))
    if args.json:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
