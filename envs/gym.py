"""Gymnasium wrappers that put the online STL robustness reward on any env.

    import gymnasium as gym
    from envs.gym import STLReward, make_vec
    env = STLReward(gym.make("Hopper-v5"), semantics="sss")       # the paper's spec
    envs = make_vec("Hopper-v5", 8, semantics="sss")              # gymnasium.vector, batched

For the six MuJoCo benchmarks (``Hopper-v5`` etc.) the spec and signal table of
``envs/specs.py`` are the defaults; any other env gives ``spec`` and a ``signals``
callable ``(env, obs, action) -> {name: value}``. The reward of the step into
``s_{t+1}`` is the online robustness at ``s_{t+1}`` over ``s_0 .. s_{t+1}`` (``reset``
feeds ``s_0``), the same online robustness as the Brax form's :class:`jaxstl.Monitor`, so the two give
the same rewards for the same signal sequence. The env's own reward is kept in
``info["default_reward"]``.

By default the monitors run on the host in Python floats (``monitor="host"``,
:class:`jaxstl.HostMonitor`): one stream stepped from Python is what a gymnasium env is,
and there a jitted call's dispatch, and XLA's thread pool competing with torch's,
cost more than the robustness itself (``benchmarks/gym_wrapper.py`` measures both;
the README has the figures). ``monitor="jax"`` steps a jitted :class:`jaxstl.Monitor`
instead (for the vector wrapper: one batched call per vector step).
"""

from __future__ import annotations

import math
from typing import Callable, Mapping, Optional, Sequence

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np

import jaxstl
from envs.specs import EnvSpec, check_unsafe_termination, get_spec, resolve_spec

__all__ = ["STLReward", "STLSignals", "STLVectorReward", "make_vec", "mujoco_signals",
           "MONITORS"]

MONITORS = ("host", "jax")
"""How the wrappers compute the robustness: on the host in Python floats (the default,
picked by ``benchmarks/gym_wrapper.py``), or by a jitted :class:`jaxstl.Monitor`."""


def _known_spec(env: gymnasium.Env) -> Optional[EnvSpec]:
    env_id = getattr(getattr(env, "spec", None), "id", None)
    if env_id is None:
        return None
    # our own ids (jaxstl/Hopper-v5) wrap the benchmark of the same name
    env_id = env_id.removeprefix("jaxstl/")
    try:
        return get_spec(env_id)
    except ValueError:
        return None


def mujoco_signals(spec: EnvSpec) -> Callable:
    """The signal map of one of the six benchmarks, read off a gymnasium MuJoCo env."""
    import mujoco

    def read(env, obs, action) -> dict:
        base = env.unwrapped
        model, data = base.model, base.data
        com = com_vel = None
        if spec.needs_com:
            mass = model.body_mass[:, None]
            com = (mass * data.xipos).sum(0) / mass.sum()
            mujoco.mj_subtreeVel(model, data)
            com_vel = data.subtree_linvel[1].copy()  # body 1 roots the whole robot
        # Python floats for the coordinates: indexing and arithmetic on them cost a tenth
        # of NumPy scalars', and this runs every env step. Body 1 is the torso (the first
        # body after the world): see envs.specs._planar.
        values = spec.signals(data.qpos.tolist(), data.qvel.tolist(),
                              np.asarray(action, np.float64).ravel().tolist(), com, com_vel,
                              float(data.xpos[1, 2]))
        if spec.needs_com:
            return {k: float(v) for k, v in values.items()}
        return values

    return read


def _resolve(known: Optional[EnvSpec], env, spec, semantics, safety, signal_names=None,
             spec_form: str = "as-written", margin: float = 0.0,
             safety_break_weight: float = 1.0):
    """``(reward formula, safety formula or None, semantics)`` of a wrapper, checked by
    the one spec resolver, ``envs.specs.resolve_spec`` (both formulas tightened by
    ``margin``, the reward's safety part's breaks weighted by ``safety_break_weight``)."""
    name = known.name if known is not None else repr(env)
    resolved = resolve_spec(name, semantics, spec, safety, spec_form, bench=known,
                            signal_names=None if signal_names is None else tuple(signal_names),
                            margin=margin, safety_break_weight=safety_break_weight)
    return resolved.formula, resolved.safety, resolved.semantics


def _resolve_with_margin(known: Optional[EnvSpec], env, spec, semantics, safety, signal_names,
                        spec_form: str, margin: float, safety_break_weight: float = 1.0):
    """``(reward formula, safety part trained on, safety part as written, semantics)`` of a
    wrapper: the reward and the trained safety part tightened by ``margin``
    (:func:`_resolve`); the part as written, which ``info["stl_safety"]`` and SAT report,
    resolved a second time only where there is a margin."""
    phi, trained, sem = _resolve(known, env, spec, semantics, safety, signal_names, spec_form,
                                 margin, safety_break_weight)
    written = trained if not margin else \
        _resolve(known, env, spec, semantics, safety, signal_names, spec_form)[1]
    return phi, trained, written, sem


def _scored_spec(known: Optional[EnvSpec], env, spec, safety, phi, sem):
    """What the wrappers' episode statistics score: the spec as written under classical
    semantics (whatever the reward's semantics and form), as agents.evaluate does; None
    where the reward already is that robustness (a classical reward on the spec as
    written), so that no second monitor runs on the per-step path."""
    scored = _resolve(known, env, spec, "classical", safety, None, "as-written")[0]
    return None if (sem.name == "classical" and scored == phi) else scored


class _MonitorBank:
    """The reward and safety monitors of ``streams`` streams, stepped together.

    ``step(signals, restart)`` takes one signal mapping per stream and restarts the streams
    where ``restart`` is True before feeding them; it returns the robustness and the
    safety value of each stream (NumPy, float64 on the host, float32 under ``jax``)."""

    def __init__(self, phi, safety, sem, streams: int, kind: str):
        if kind not in MONITORS:
            raise ValueError(f"unknown monitor {kind!r}; choose one of {', '.join(MONITORS)}")
        self.kind, self.streams = kind, streams
        self.names = tuple(sorted(set(phi.signals) | set(safety.signals if safety else ())))
        if kind == "host":
            self.reward = [jaxstl.HostMonitor(phi, sem) for _ in range(streams)]
            self.safety = ([jaxstl.HostMonitor(safety, "classical") for _ in range(streams)]
                           if safety is not None else None)
            return
        self.reward_monitor = jaxstl.Monitor(phi, sem)
        self.safety_monitor = jaxstl.Monitor(safety, "classical") if safety is not None else None
        # One jitted call updates both monitors of every stream from one packed
        # [streams, signals] array, and one transfer brings the values back: on a CPU the
        # per-call and per-array overheads, not the arithmetic, dominate here.
        self._step = jax.jit(self._jax_step)
        self._state = (self.reward_monitor.init((streams,)),
                       self.safety_monitor.init((streams,)) if safety is not None else None)

    def _jax_step(self, states, values, restart):
        sig = {name: values[:, i] for i, name in enumerate(self.names)}
        reward_state = self.reward_monitor.reset(states[0], where=restart)
        reward_state, rho = self.reward_monitor.step(reward_state, sig)
        if self.safety_monitor is None:
            return (reward_state, None), jnp.stack([rho, rho])
        safe_state = self.safety_monitor.reset(states[1], where=restart)
        safe_state, safe = self.safety_monitor.step(safe_state, sig)
        return (reward_state, safe_state), jnp.stack([rho, safe])

    def step(self, signals: Sequence[Mapping], restart, active=None
             ) -> tuple[np.ndarray, Optional[np.ndarray]]:
        """Feed ``signals[i]`` to stream i, restarting it first where ``restart[i]``; with
        ``active``, only the active streams are fed (the others' values are NaN)."""
        if self.kind == "host":
            rho = np.full(self.streams, np.nan)
            safe = np.full(self.streams, np.nan) if self.safety is not None else None
            for i, sig in enumerate(signals):
                if active is not None and not active[i]:
                    continue
                if restart[i]:
                    self.reward[i].reset()
                    if safe is not None:
                        self.safety[i].reset()
                rho[i] = self.reward[i].step(sig)
                if safe is not None:
                    safe[i] = self.safety[i].step(sig)
            return rho, safe
        if active is not None and not np.all(active):
            # The batched Monitor's write positions are shared by its streams, so they
            # step together or not at all (jaxstl/online.py).
            raise ValueError("monitor='jax' steps every stream at once; use monitor='host'")
        values = np.array([[sig[name] for name in self.names] for sig in signals], np.float32)
        self._state, out = self._step(self._state, values, np.asarray(restart, bool))
        out = np.asarray(out).astype(np.float64)
        return out[0], (out[1] if self.safety_monitor is not None else None)


class STLReward(gymnasium.Wrapper, gymnasium.utils.RecordConstructorArgs):
    """Replace an env's reward by the online robustness of an STL spec.

    ``spec``: a formula or its text (default: the paper's spec for the six benchmarks).
    ``signals``: ``(env, obs, action) -> {name: value}`` (default: the benchmark's table).
    ``semantics``: a semantics or its name. ``safety``: the formula whose classical online
    robustness goes to ``info["stl_safety"]`` (default: the benchmark's ``always`` part).
    With ``semantics="agm"`` and the default spec, the spec's normalised form is used.
    ``monitor``: ``"host"`` (default) or ``"jax"`` (see :data:`MONITORS`). ``spec_form``:
    the default spec as written or as the paper's code trained on it
    (``envs.specs.SPEC_FORMS``). ``terminate_when_unsafe``: end the episode
    (``terminated``, ``info["stl_unsafe"]``) at the first step whose safety value is
    negative, as ``envs.make``'s option does for the Brax envs. ``margin``: train with room
    to spare, as ``envs.make``'s option (``SACConfig.spec_margin``): the reward, and the
    termination on the safety part, read the spec ``jaxstl.tightened`` by ``margin`` in the
    signals' units, while ``info["stl_safety"]`` and the episode statistics score the spec
    as written. ``safety_break_weight``: a break of the reward's safety part counts this many
    times its size, as ``envs.make``'s option (``SACConfig.safety_break_weight``).
    """

    def __init__(self, env: gymnasium.Env, spec=None, signals: Optional[Callable] = None,
                 semantics="sss", safety=None, monitor: str = "host",
                 spec_form: str = "as-written", terminate_when_unsafe: bool = False,
                 margin: float = 0.0, safety_break_weight: float = 1.0):
        # recorded so that gymnasium can re-create the wrapped env (env_checker does)
        gymnasium.utils.RecordConstructorArgs.__init__(
            self, spec=spec, signals=signals, semantics=semantics, safety=safety,
            monitor=monitor, spec_form=spec_form, terminate_when_unsafe=terminate_when_unsafe,
            margin=margin, safety_break_weight=safety_break_weight)
        gymnasium.Wrapper.__init__(self, env)
        known = _known_spec(env)
        if spec is None and known is None:
            raise ValueError(f"{env!r} is not one of the six benchmarks: pass spec= and "
                             "signals=")
        if signals is None and known is None:
            raise ValueError("signals= is needed for an env outside the six benchmarks")
        phi, tight_safety, safety, sem = _resolve_with_margin(
            known, env, spec, semantics, safety, known.signal_doc if signals is None else None,
            spec_form, margin, safety_break_weight)
        self.read_signals = mujoco_signals(known) if signals is None else signals
        check_unsafe_termination(terminate_when_unsafe, safety, phi)
        self.terminate_when_unsafe = bool(terminate_when_unsafe)
        self.formula, self.safety_formula, self.semantics = phi, safety, sem
        # With a margin, the termination watches the tightened safety part: a monitor of
        # its own, since the reported one scores the part as written.
        self._termination = (jaxstl.HostMonitor(tight_safety, "classical")
                             if terminate_when_unsafe and margin else None)
        self._bank = _MonitorBank(phi, safety, sem, 1, monitor)
        scored = _scored_spec(known, env, spec, safety, phi, sem)
        self._scored = None if scored is None else jaxstl.HostMonitor(scored, "classical")
        self._episode = None
        if monitor == "host":
            # one stream: its two monitors, called directly (no arrays on the way)
            self._host = (self._bank.reward[0],
                          self._bank.safety[0] if safety is not None else None)
        self._started = False

    @property
    def monitor(self):
        """The reward's monitor (a :class:`jaxstl.HostMonitor` or :class:`jaxstl.Monitor`)."""
        bank = self._bank
        return bank.reward[0] if bank.kind == "host" else bank.reward_monitor

    def _feed(self, obs, action, info: dict, restart: bool) -> float:
        sig = self.read_signals(self.env, obs, action)
        info["signals"] = sig
        try:
            if self._scored is not None:
                if restart:
                    self._scored.reset()
                self._classical = self._scored.step(sig)
            if self._termination is not None:
                if restart:
                    self._termination.reset()
                self._termination_value = self._termination.step(sig)
            if self._bank.kind == "host":
                reward_monitor, safety_monitor = self._host
                if restart:
                    reward_monitor.reset()
                    if safety_monitor is not None:
                        safety_monitor.reset()
                if safety_monitor is not None:
                    info["stl_safety"] = safety_monitor.step(sig)
                return reward_monitor.step(sig)
            rho, safe = self._bank.step((sig,), (restart,))
        except KeyError as err:  # checked only on failure: this runs every env step
            missing = next(n for n in self._bank.names if n not in sig)
            raise KeyError(f"the signals callable returned no {missing!r}, which the spec "
                           f"reads (it returned: {', '.join(sorted(sig))})") from err
        if safe is not None:
            info["stl_safety"] = float(safe[0])
        return float(rho[0])

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        zero = np.zeros(self.action_space.shape, np.float64)
        info = dict(info)
        info["stl_robustness"] = self._feed(obs, zero, info, restart=True)
        self._started = True
        self._episode = [0, 0.0, 0.0, True]    # steps, STL return, sum of classical rho, safe
        return obs, info

    def step(self, action):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        obs, default_reward, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        info["default_reward"] = float(default_reward)
        reward = self._feed(obs, np.asarray(action), info, restart=False)
        classical = self._classical if self._scored is not None else reward
        if not math.isfinite(reward):
            # Non-finite physics (or signals): end the episode rather than hand a learner
            # a NaN reward; the flag says so.
            info["stl_nonfinite"] = True
            reward, terminated = 0.0, True
        episode = self._episode
        episode[0] += 1
        episode[1] += reward
        episode[2] += classical
        if self.safety_formula is not None:
            episode[3] = episode[3] and info["stl_safety"] > 0
            watched = info["stl_safety"] if self._termination is None \
                else self._termination_value
            if self.terminate_when_unsafe and watched < 0:
                info["stl_unsafe"], terminated = True, True
        if terminated or truncated:
            # like RecordEpisodeStatistics' info["episode"]: the paper's SAT and MoS of the
            # episode (agents.evaluate.episode_metrics's definitions) and the STL return
            info["stl_episode"] = {
                "sat": float(episode[3]) if self.safety_formula is not None else math.nan,
                "mos": episode[2] / episode[0], "stl_return": episode[1],
                "length": episode[0]}
        return obs, reward, terminated, truncated, info


class STLSignals(gymnasium.Wrapper, gymnasium.utils.RecordConstructorArgs):
    """Put the named signals of every state into ``info["stl_signals"]`` (at reset and
    at every step): what :class:`STLVectorReward` reads from each sub-env, which may live
    in another process (``AsyncVectorEnv``). ``signals`` as in :class:`STLReward`;
    ``names``: report only these (default: all the callable returns). A vector env
    stacks every reported name into its own array at every step, so fewer is faster."""

    def __init__(self, env: gymnasium.Env, signals: Optional[Callable] = None,
                 names: Optional[Sequence[str]] = None):
        gymnasium.utils.RecordConstructorArgs.__init__(self, signals=signals, names=names)
        gymnasium.Wrapper.__init__(self, env)
        if signals is None:
            known = _known_spec(env)
            if known is None:
                raise ValueError("signals= is needed for an env outside the six benchmarks")
            signals = mujoco_signals(known)
        self.read_signals = signals
        self.names = None if names is None else tuple(names)

    def _read(self, obs, action) -> dict:
        sig = self.read_signals(self.env, obs, action)
        if self.names is None:
            return sig
        try:
            return {n: sig[n] for n in self.names}
        except KeyError as err:
            raise KeyError(f"the signals callable returned no {err.args[0]!r} (it returned: "
                           f"{', '.join(sorted(sig))})") from None

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        zero = np.zeros(self.action_space.shape, np.float64)
        return obs, {**info, "stl_signals": self._read(obs, zero)}

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info,
                                                    "stl_signals": self._read(obs, action)}


def _per_stream(stacked: Mapping, names: Sequence[str], streams: int) -> list:
    """gymnasium.vector's stacked info dict of signals -> one dict per sub-env."""
    missing = [n for n in names if n not in stacked]
    if missing:
        raise KeyError(f"the sub-envs' info['stl_signals'] has no {missing[0]!r}, which the "
                       f"spec reads (it has: {', '.join(sorted(k for k in stacked if not k.startswith('_')))})")
    columns = [np.asarray(stacked[n], np.float64).tolist() for n in names]
    return [dict(zip(names, row)) for row in zip(*columns)] if columns else [{}] * streams


def _known_vector_spec(env: gymnasium.vector.VectorEnv) -> Optional[EnvSpec]:
    """The benchmark a vector env runs: from its own spec (``make_vec``) or its sub-envs'."""
    env_id = getattr(getattr(env, "spec", None), "id", None)
    if env_id is None:
        try:
            env_id = getattr(env.get_attr("spec")[0], "id", None)
        except (AttributeError, IndexError):
            return None
    try:
        return None if env_id is None else get_spec(env_id)
    except ValueError:
        return None


class STLVectorReward(gymnasium.vector.VectorWrapper):
    """The STL reward on a ``gymnasium.vector`` env (``SyncVectorEnv``, ``AsyncVectorEnv``)
    whose sub-envs are wrapped in :class:`STLSignals` (:func:`make_vec` builds one).

    Every vector step steps all the sub-envs' monitors together (``monitor="jax"``: one
    batched jitted call) and restarts a sub-env's monitor where the vector env autoresets
    it, in each of gymnasium's autoreset modes: ``NEXT_STEP`` (the default: the step that
    returns a sub-env's reset state gets reward 0, as the vector env gives it, and feeds
    that state as the new episode's first sample), ``SAME_STEP`` (the reward is the
    robustness at the final state, read from ``info["final_info"]``; the reset state then
    starts the new episode) and ``DISABLED`` (``reset(options={"reset_mask": m})``
    restarts the masked streams). ``info`` gets ``stl_safety`` (the classical safety
    value per sub-env, when there is a safety part) and ``default_reward``, and at a
    step where sub-envs end their episodes, ``stl_episode`` (each ended sub-env's ``sat``,
    ``mos``, ``stl_return`` and ``length``, as :class:`STLReward` reports them) with the
    ``_stl_episode`` mask of the ended ones; arguments as in :class:`STLReward` (``margin``
    tightens the reward only: ``stl_safety`` and the statistics read the spec as written;
    so does ``safety_break_weight``)."""

    def __init__(self, env: gymnasium.vector.VectorEnv, spec=None, semantics="sss",
                 safety=None, monitor: str = "host", spec_form: str = "as-written",
                 margin: float = 0.0, safety_break_weight: float = 1.0):
        super().__init__(env)
        known = _known_vector_spec(env)
        phi, _, safety, sem = _resolve_with_margin(
            known, env, spec, semantics, safety,
            known.signal_doc if known is not None else None, spec_form, margin,
            safety_break_weight)
        self.formula, self.safety_formula, self.semantics = phi, safety, sem
        self._bank = _MonitorBank(phi, safety, sem, self.num_envs, monitor)
        scored = _scored_spec(known, env, spec, safety, phi, sem)
        self._scored = None if scored is None else \
            _MonitorBank(scored, None, jaxstl.semantics("classical"), self.num_envs, monitor)
        self._names = tuple(sorted(set(self._bank.names)
                                   | set(self._scored.names if self._scored else ())))
        self._episode = _VectorEpisodes(self.num_envs, safety is not None)
        self._mode = gymnasium.vector.AutoresetMode(
            env.metadata.get("autoreset_mode", gymnasium.vector.AutoresetMode.NEXT_STEP))
        if monitor == "jax" and self._mode != gymnasium.vector.AutoresetMode.NEXT_STEP:
            raise ValueError(f"monitor='jax' supports the NEXT_STEP autoreset mode only (the "
                             f"env's is {self._mode.name}): use monitor='host'")
        self._autoreset = np.zeros(self.num_envs, bool)
        self._started = False

    def _signals(self, info: Mapping) -> list:
        if "stl_signals" not in info:
            raise KeyError("the sub-envs report no info['stl_signals']: wrap each in "
                           "envs.gym.STLSignals (envs.gym.make_vec does)")
        return _per_stream(info["stl_signals"], self._names, self.num_envs)

    def _step_monitors(self, signals, restart, active=None):
        """(reward robustness, safety value or None, classical robustness of the scored
        spec) of every stream, each monitor restarted first where ``restart``."""
        rho, safe = self._bank.step(signals, restart, active)
        classical = rho if self._scored is None else \
            self._scored.step(signals, restart, active)[0]
        return rho, safe, classical

    def reset(self, *, seed=None, options=None):
        # read before the reset: gymnasium's vector envs pop "reset_mask" from options
        mask = None if options is None else options.get("reset_mask")
        obs, info = self.env.reset(seed=seed, options=options)
        if mask is None:
            restart = active = np.ones(self.num_envs, bool)
        else:
            if not self._started:
                raise RuntimeError("reset the whole vector env before a masked reset")
            restart = active = np.asarray(mask, bool)
        rho, safe, _ = self._step_monitors(self._signals(info), restart, active)
        self._episode.restart(restart)
        self._autoreset = np.zeros(self.num_envs, bool)
        self._started = True
        info = dict(info)
        info["stl_robustness"] = rho
        if safe is not None:
            info["stl_safety"] = safe
        return obs, info

    def step(self, actions):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        obs, default_reward, terminated, truncated, info = self.env.step(actions)
        info = dict(info)
        info["default_reward"] = np.asarray(default_reward, np.float64)
        signals = self._signals(info)
        done = np.logical_or(terminated, truncated)
        none = np.zeros(self.num_envs, bool)
        if self._mode == gymnasium.vector.AutoresetMode.SAME_STEP and done.any():
            # The final states end the old episodes and give the rewards; the reset
            # states then start the new ones.
            final = _per_stream(info["final_info"]["stl_signals"], self._names,
                                self.num_envs)
            ended = [final[i] if done[i] else signals[i] for i in range(self.num_envs)]
            rho, safe, classical = self._step_monitors(ended, none)
            self._step_monitors(signals, done, done)
            reward, counted = rho, ~none
        else:
            # NEXT_STEP: the sub-envs that ended last step were reset by this one: their
            # state is a new episode's first sample, and the vector env's reward there is 0.
            restart = self._autoreset if self._mode == gymnasium.vector.AutoresetMode.NEXT_STEP \
                else none
            rho, safe, classical = self._step_monitors(signals, restart)
            reward = np.where(restart, 0.0, rho)
            self._episode.restart(restart)
            counted = ~restart
        nonfinite = ~np.isfinite(reward)
        if nonfinite.any():
            # A NaN reward is replaced by 0 and flagged; unlike STLReward the episode is
            # not ended, since only the vector env itself can reset its sub-envs.
            info["stl_nonfinite"] = nonfinite
            reward = np.where(nonfinite, 0.0, reward)
        if safe is not None:
            info["stl_safety"] = safe
        self._episode.add(counted, reward, classical, safe)
        if done.any():
            # as gymnasium.wrappers.vector.RecordEpisodeStatistics reports info["episode"]:
            # the ended sub-envs' statistics, with the "_stl_episode" mask
            info["stl_episode"], info["_stl_episode"] = self._episode.report(done), done
            if self._mode == gymnasium.vector.AutoresetMode.SAME_STEP:
                self._episode.restart(done)    # the reset states started new episodes
        self._autoreset = done
        return obs, reward, terminated, truncated, info


class _VectorEpisodes:
    """Per sub-env, the running episode statistics of :class:`STLVectorReward`: the same as
    :class:`STLReward`'s ``info["stl_episode"]`` (a reset state starts an episode and is not
    one of its steps)."""

    def __init__(self, streams: int, has_safety: bool):
        self.has_safety = has_safety
        self.length = np.zeros(streams, np.int64)
        self.stl_return = np.zeros(streams)
        self.classical_sum = np.zeros(streams)
        self.safe = np.ones(streams, bool)

    def restart(self, where) -> None:
        where = np.asarray(where, bool)
        self.length[where] = 0
        self.stl_return[where] = self.classical_sum[where] = 0.0
        self.safe[where] = True

    def add(self, counted, reward, classical, safe) -> None:
        self.length += counted
        self.stl_return += np.where(counted, reward, 0.0)
        self.classical_sum += np.where(counted, classical, 0.0)
        if safe is not None:
            self.safe &= ~counted | (safe > 0)

    def report(self, done) -> dict:
        """The statistics of the sub-envs where ``done`` (zeros elsewhere, as gymnasium's
        vector statistics have)."""
        length = np.where(done, self.length, 0)
        sat = self.safe.astype(np.float64) if self.has_safety else np.full(len(done), np.nan)
        return {"sat": np.where(done, sat, 0.0),
                "mos": np.where(done, self.classical_sum / np.maximum(self.length, 1), 0.0),
                "stl_return": np.where(done, self.stl_return, 0.0), "length": length}


def make_stl_env(base_id: str, semantics="sss", spec=None, safety=None, monitor: str = "host",
                 spec_form: str = "as-written", signals=None,
                 episode_steps: Optional[int] = None, terminate_when_unsafe: bool = False,
                 margin: float = 0.0, safety_break_weight: float = 1.0,
                 **gym_kwargs) -> STLReward:
    """The gymnasium env ``base_id`` (with ``gym_kwargs``) in :class:`STLReward`, as
    ``gymnasium.make("jaxstl/Hopper-v5", ...)`` builds it without the checker wrappers.

    ``episode_steps``: the episode length (default the env's own, 1000), enforced inside the
    STL wrapper so that it sees the truncation and reports ``info["stl_episode"]``."""
    inner = gymnasium.make(base_id, max_episode_steps=episode_steps, **gym_kwargs)
    return STLReward(inner, spec=spec, signals=signals, semantics=semantics, safety=safety,
                     monitor=monitor, spec_form=spec_form,
                     terminate_when_unsafe=terminate_when_unsafe, margin=margin,
                     safety_break_weight=safety_break_weight)


_STL_OPTIONS = "jaxstl_stl_options"
"""The attribute on which :func:`base_for_stl` leaves the STL options for
:func:`stl_reward_outside_time_limit`."""


def base_for_stl(base_id: str, semantics="sss", spec=None, safety=None, monitor: str = "host",
                 spec_form: str = "as-written", signals=None,
                 episode_steps: Optional[int] = None, terminate_when_unsafe: bool = False,
                 margin: float = 0.0, safety_break_weight: float = 1.0,
                 **gym_kwargs) -> gymnasium.Env:
    """The entry point of the ``jaxstl/<Env>-v5`` ids (``envs.gym_ids``): the gymnasium env
    ``base_id`` alone, with the STL options kept on it. Their registration applies
    :class:`STLReward` as an *additional wrapper*, which ``gymnasium.make`` puts outside
    its own ``TimeLimit``: so with ``max_episode_steps=N`` the STL wrapper sees the
    truncation at step ``N`` and reports ``info["stl_episode"]`` there."""
    env = gymnasium.make(base_id, max_episode_steps=episode_steps, **gym_kwargs)
    setattr(env, _STL_OPTIONS, dict(
        semantics=semantics, spec=spec, safety=safety, monitor=monitor, spec_form=spec_form,
        signals=signals, terminate_when_unsafe=terminate_when_unsafe, margin=margin,
        safety_break_weight=safety_break_weight))
    return env


def stl_reward_outside_time_limit(env: gymnasium.Env) -> STLReward:
    """The additional wrapper of the ``jaxstl/<Env>-v5`` ids: :class:`STLReward` with the
    options that :func:`base_for_stl` kept, around whatever ``gymnasium.make`` added."""
    return STLReward(env, **env.get_wrapper_attr(_STL_OPTIONS))


def make_vec(env_id: str, num_envs: int, semantics="sss", spec=None, safety=None,
             vectorization_mode: str = "sync", monitor: str = "host", signals=None,
             spec_form: str = "as-written", margin: float = 0.0,
             safety_break_weight: float = 1.0, **kwargs) -> STLVectorReward:
    """``gymnasium.make_vec(env_id, num_envs, vectorization_mode)`` with every sub-env in
    :class:`STLSignals` and the vector env in :class:`STLVectorReward`."""
    known = None
    try:
        known = get_spec(env_id)
    except ValueError:
        pass
    name = known.name if known is not None else env_id
    names = tuple(known.signal_doc) if known and signals is None else None
    # checked here, before the sub-envs start (a margin does not change the signals read)
    resolved = resolve_spec(name, semantics, spec, safety, spec_form, bench=known,
                            signal_names=names, margin=margin,
                            safety_break_weight=safety_break_weight)
    # the sub-envs report what the reward, the safety part and the scored spec read
    scored = resolve_spec(name, "classical", spec, safety, bench=known, signal_names=names)
    reported = tuple(sorted(set(resolved.signals) | set(scored.signals)))
    wrappers = [lambda e: STLSignals(e, signals, reported)]
    vec = gymnasium.make_vec(env_id, num_envs, vectorization_mode=vectorization_mode,
                             wrappers=wrappers, **kwargs)
    return STLVectorReward(vec, spec=spec, semantics=semantics, safety=safety,
                           monitor=monitor, spec_form=spec_form, margin=margin,
                           safety_break_weight=safety_break_weight)
