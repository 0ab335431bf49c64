"""A gymnasium wrapper that puts the online STL robustness reward on any env.

    import gymnasium as gym
    from envs.gym import STLReward
    env = STLReward(gym.make("Hopper-v5"), semantics="sss")       # the paper's spec

For the six MuJoCo benchmarks (``Hopper-v5`` etc.) the spec and signal table of
``envs/specs.py`` are the defaults; any other env gives ``spec`` and a ``signals``
callable ``(env, obs, action) -> {name: value}``. The reward of the step into
``s_{t+1}`` is the online robustness at ``s_{t+1}`` over ``s_0 .. s_{t+1}`` (``reset``
feeds ``s_0``), computed by the same :class:`jaxstl.Monitor` as the Brax form, so the
two give the same rewards for the same signal sequence. The env's own reward is kept
in ``info["default_reward"]``.
"""

from __future__ import annotations

import math
from typing import Callable, Optional

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np

import jaxstl
from envs.specs import EnvSpec, get_spec, normalised_for_agm

__all__ = ["STLReward", "mujoco_signals"]


def _known_spec(env: gymnasium.Env) -> Optional[EnvSpec]:
    env_id = getattr(getattr(env, "spec", None), "id", None)
    if env_id is None:
        return None
    try:
        return get_spec(env_id)
    except ValueError:
        return None


def mujoco_signals(spec: EnvSpec) -> Callable:
    """The signal map of one of the six benchmarks, read off a gymnasium MuJoCo env."""

    def read(env, obs, action) -> dict:
        import mujoco

        base = env.unwrapped
        model, data = base.model, base.data
        com = com_vel = None
        if spec.needs_com:
            mass = model.body_mass[:, None]
            com = (mass * data.xipos).sum(0) / mass.sum()
            mujoco.mj_subtreeVel(model, data)
            com_vel = data.subtree_linvel[1].copy()  # body 1 roots the whole robot
        # body 1 is the torso (the first body after the world): see envs.specs._planar
        values = spec.signals(np.asarray(data.qpos), np.asarray(data.qvel),
                              np.asarray(action, np.float64), com, com_vel,
                              float(data.xpos[1][2]))
        return {k: float(v) for k, v in values.items()}

    return read


class STLReward(gymnasium.Wrapper, gymnasium.utils.RecordConstructorArgs):
    """Replace an env's reward by the online robustness of an STL spec.

    ``spec``: a formula or its text (default: the paper's spec for the six benchmarks).
    ``signals``: ``(env, obs, action) -> {name: value}`` (default: the benchmark's table).
    ``semantics``: a semantics or its name. ``safety``: the formula whose classical online
    robustness goes to ``info["stl_safety"]`` (default: the benchmark's ``always`` part).
    With ``semantics="agm"`` and the default spec, the spec's normalised form is used.
    """

    def __init__(self, env: gymnasium.Env, spec=None, signals: Optional[Callable] = None,
                 semantics="sss", safety=None):
        # recorded so that gymnasium can re-create the wrapped env (env_checker does)
        gymnasium.utils.RecordConstructorArgs.__init__(
            self, spec=spec, signals=signals, semantics=semantics, safety=safety)
        gymnasium.Wrapper.__init__(self, env)
        known = _known_spec(env)
        sem = jaxstl.semantics(semantics)
        if spec is None:
            if known is None:
                raise ValueError(f"{env!r} is not one of the six benchmarks: pass spec= and "
                                 "signals=")
            phi = known.formula
            if sem.name == "agm":
                phi = normalised_for_agm(phi, known.agm_scales)
            if safety is None and known.safety is not None:
                safety = known.safety
        else:
            phi = jaxstl.parse(spec)
        if signals is None:
            if known is None:
                raise ValueError("signals= is needed for an env outside the six benchmarks")
            signals = mujoco_signals(known)
            available = set(known.signal_doc)
            for formula in (phi,) + ((jaxstl.parse(safety),) if safety is not None else ()):
                missing = [n for n in formula.signals if n not in available]
                if missing:
                    raise KeyError(f"signal {missing[0]!r} is not one of {known.name}'s signals "
                                   f"({', '.join(sorted(available))})")
        self.monitor = jaxstl.Monitor(phi, sem)
        if not self.monitor.finite_from_start:
            raise ValueError(f"the reward of {phi} can be infinite right after a reset (a "
                             "window with a > 0, or a bare true/false); start every window at 0")
        self.safety_monitor = (jaxstl.Monitor(safety, "classical") if safety is not None
                               else None)
        self.read_signals = signals
        # Per env step, one jitted call updates both monitors from one packed vector of the
        # signals they read, and one transfer brings both values back: on a CPU the
        # per-call and per-array overheads, not the monitor's arithmetic, dominate here.
        self._names = tuple(sorted(set(self.monitor.signals) | set(
            self.safety_monitor.signals if self.safety_monitor is not None else ())))
        self._step = jax.jit(self._step_monitors)
        self._state = None

    def _step_monitors(self, states, values):
        sig = {name: values[i] for i, name in enumerate(self._names)}
        state, rho = self.monitor.step(states[0], sig)
        if self.safety_monitor is None:
            return (state, None), jnp.stack([rho, rho])
        safe_state, safe = self.safety_monitor.step(states[1], sig)
        return (state, safe_state), jnp.stack([rho, safe])

    def _feed(self, obs, action, info: dict) -> float:
        sig = self.read_signals(self.env, obs, action)
        try:
            values = np.array([sig[name] for name in self._names], np.float32)
        except KeyError as err:  # checked only on failure: this runs every env step
            raise KeyError(f"the signals callable returned no {err.args[0]!r}, which the "
                           f"spec reads (it returned: {', '.join(sorted(sig))})") from None
        self._state, out = self._step(self._state, values)
        rho, safe = np.asarray(out).tolist()
        info["signals"] = sig
        if self.safety_monitor is not None:
            info["stl_safety"] = safe
        return rho

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._state = (self.monitor.init(), self.safety_monitor.init()
                       if self.safety_monitor is not None else None)
        zero = np.zeros(self.action_space.shape, np.float64)
        info = dict(info)
        info["stl_robustness"] = self._feed(obs, zero, info)
        return obs, info

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        obs, default_reward, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        info["default_reward"] = float(default_reward)
        reward = self._feed(obs, np.asarray(action), info)
        if not math.isfinite(reward):
            # Non-finite physics (or signals): end the episode rather than hand a learner
            # a NaN reward; the flag says so.
            info["stl_nonfinite"] = True
            reward, terminated = 0.0, True
        return obs, reward, terminated, truncated, info
