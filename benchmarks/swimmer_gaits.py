"""Does the Swimmer's STL reward pay for swimming? Hand-made gaits, scored by the reward the
trainer uses and by the paper's metrics.

Each gait is a travelling wave tracked by a PD loop on the two rotors,
``u_j = clip(kp (A sin(w t + j phase) - q_j) - kd dq_j, -1, 1)``, run on gymnasium's
``Swimmer-v5`` (C MuJoCo) through ``jaxstl/Swimmer-v5``: the reward is the online
robustness the trainer optimises (``--semantics``, ``--spec-form``), SAT and MoS score the
spec as written under classical semantics, DC is the tip's x displacement. Standing still
(zero action) is the baseline: a learner stuck there earns its reward without swimming.

    python benchmarks/swimmer_gaits.py [--episodes 3] [--write]

Prints a Markdown table (the standing-still row first, then the gaits by mean reward) and,
with ``--write``, puts it into results/satisfy/README.md between
``<!-- swimmer_gaits:begin -->`` and ``<!-- swimmer_gaits:end -->``.
"""

from __future__ import annotations

import argparse
import itertools
import math

import numpy as np

from agents.machine import machine_name

AMPLITUDES = (0.4, 0.6, 0.8)
"""Rotor-angle amplitudes of the target wave (rad); the spec bounds every angle by 1."""
PERIODS = (15, 25, 40)
"""Wave periods in env steps (0.04 s each)."""
PHASES = (-math.pi / 2, -2 * math.pi / 3, math.pi / 2)
"""Phase of the second rotor's wave against the first's: negative travels tail-wards
(forward swimming in +x), positive head-wards."""
KP, KD = 3.0, 0.3
"""PD gains on the rotor angles (torque per rad, per rad/s), chosen by hand."""


def run_episode(gait, seed: int, semantics: str, spec_form: str) -> dict:
    """One 1000-step episode of ``gait = (A, period, phase)`` (None: zero action)."""
    import gymnasium

    import envs  # noqa: F401  (registers the jaxstl/<Env>-v5 ids)

    env = gymnasium.make("jaxstl/Swimmer-v5", semantics=semantics, spec_form=spec_form)
    env.reset(seed=seed)
    data = env.unwrapped.data
    x0, total = float(data.qpos[0]), 0.0
    for t in itertools.count():
        if gait is None:
            action = np.zeros(2, np.float32)
        else:
            amplitude, period, phase = gait
            w = 2 * math.pi / period
            target = amplitude * np.sin(w * t + np.array([0.0, phase]))
            action = np.clip(KP * (target - data.qpos[3:5]) - KD * data.qvel[3:5], -1, 1)
        _, reward, terminated, truncated, info = env.step(action.astype(np.float32))
        total += reward
        if terminated or truncated:
            break
    env.close()
    episode = info["stl_episode"]
    return {"reward": total / episode["length"], "DC": float(data.qpos[0]) - x0,
            "sat": episode["sat"], "mos": episode["mos"]}


def score(gait, episodes: int, semantics: str, spec_form: str) -> dict:
    runs = [run_episode(gait, seed, semantics, spec_form) for seed in range(episodes)]
    return {key: float(np.mean([r[key] for r in runs])) for key in runs[0]} | {
        "sat_count": int(sum(r["sat"] for r in runs))}


def table(episodes: int, semantics: str, spec_form: str) -> str:
    gaits = list(itertools.product(AMPLITUDES, PERIODS, PHASES))
    scored = [(gait, score(gait, episodes, semantics, spec_form)) for gait in gaits]
    scored.sort(key=lambda item: -item[1]["reward"])
    still = score(None, episodes, semantics, spec_form)
    lines = [f"`python benchmarks/swimmer_gaits.py --episodes {episodes}` ({semantics} reward, "
             f"spec {spec_form}; gymnasium `Swimmer-v5`, {machine_name()}): {len(gaits)} "
             f"PD-tracked travelling waves (kp {KP}, kd {KD}) against standing still, "
             f"{episodes} episodes of 1000 steps each.", "",
             "| gait (A rad, period steps, phase) | reward per step | SAT | MoS | DC (m) |",
             "|---|---|---|---|---|",
             f"| standing still (zero action) | {still['reward']:.3f} | "
             f"{still['sat_count']}/{episodes} | {still['mos']:.3f} | {still['DC']:.2f} |"]
    for (amplitude, period, phase), s in scored:
        lines.append(f"| {amplitude}, {period}, {phase / math.pi:+.2f}π | {s['reward']:.3f} | "
                     f"{s['sat_count']}/{episodes} | {s['mos']:.3f} | {s['DC']:.2f} |")
    better = [s for _, s in scored if s["reward"] > still["reward"]]
    swim = [s for s in better if s["sat_count"] == episodes and s["DC"] >= 7.2]
    lines += ["", f"{len(better)} of {len(gaits)} gaits earn more reward per step than "
              f"standing still; {len(swim)} of those hold the safety part in every episode "
              "and cover at least 7.2 m."]
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=3, help="episodes per gait (seeds 0..)")
    parser.add_argument("--semantics", default="sss", help="the reward's semantics")
    parser.add_argument("--spec-form", default="as-coded", choices=("as-coded", "as-written"),
                        help="the reward's spec form (the crossq preset trains as-coded)")
    parser.add_argument("--write", action="store_true",
                        help="put the table into results/satisfy/README.md")
    args = parser.parse_args(argv)
    text = table(args.episodes, args.semantics, args.spec_form)
    print(text)
    if args.write:
        from _common import ROOT, write_section  # run as a script: its folder is on the path

        write_section(ROOT / "results" / "satisfy" / "README.md", "swimmer_gaits", text)


if __name__ == "__main__":
    main()
