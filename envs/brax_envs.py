"""The Brax form: functional, jit-able environments whose reward is the online robustness.

``make(name, ...)`` validates everything (name, spec, signals, finiteness after a
reset, backend, sizes) before anything is built or compiled, then returns:

- ``STLEnv`` (``num_envs=None``): one Brax env. ``reset`` feeds ``s_0`` to a fresh
  :class:`jaxstl.Monitor` state kept in ``State.info["monitor"]``; ``step`` feeds
  ``s_{t+1}`` and returns its online robustness as ``State.reward``.
- ``BatchedSTLEnv`` (``num_envs=N``): ``N`` of them, vmapped, auto-resetting. A finished
  episode re-samples its initial state with a fresh key (not Brax's cached first state),
  starts a fresh monitor on the new ``s_0``, and keeps the true last observation in
  ``info["terminal_obs"]`` and its signals in ``info["signals"]``; ``info["terminated"]``
  and ``info["truncated"]`` are separate. Non-finite physics terminates its episode,
  zeroes that step's reward, clears ``info["valid"]`` (a learner must drop the
  transition) and is counted in ``metrics["nonfinite"]``.

Each stream's monitor state is its own (the monitor is vmapped with the env), so that a
reset can feed the new ``s_0`` to exactly the streams that restart.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
from typing import Callable, Optional, Sequence

import jax
import jax.numpy as jnp

import jaxstl
from envs import mjcf, quiet
from envs.specs import (ANT_MODELS, EnvSpec, check_unsafe_termination, get_spec,
                        resolve_spec)

__all__ = ["make", "register", "default_formula", "STLEnv", "BatchedSTLEnv", "BACKENDS",
           "ANT_MODELS"]

BACKENDS = ("mjx", "generalized", "positional", "spring")
_REGISTERED: dict[str, tuple] = {}


def _coordinates(pipeline_state):
    """qpos, qvel of an MJX (``qpos``/``qvel``) or a Brax pipeline (``q``/``qd``) state."""
    if hasattr(pipeline_state, "qpos"):
        return pipeline_state.qpos, pipeline_state.qvel
    return pipeline_state.q, pipeline_state.qd


def gym_start_ant_system(system):
    """Brax's Ant ``system`` (as its env built it, MJX solver settings included) rebuilt from
    its ``ant.xml`` with gymnasium Ant-v5's start pose and floor contacts (``ANT_MODELS``)."""
    import xml.etree.ElementTree as ElementTree

    from brax.io import mjcf as brax_mjcf
    from etils import epath

    path = epath.resource_path("brax") / "envs/assets/ant.xml"
    root = ElementTree.fromstring(path.read_text())
    start = root.find("./custom/numeric[@name='init_qpos']")
    # gymnasium's init_qpos: the free joint at (0, 0, 0.75) with the identity orientation,
    # the eight hinges at 0 (MuJoCo's qpos0 of gymnasium's file)
    start.set("data", " ".join(["0", "0", "0.75", "1"] + ["0"] * 11))
    for geom in root.iter("geom"):
        if geom.get("contype") == "0":
            geom.set("contype", "1")   # with the floor's conaffinity 1: touches the floor
    rebuilt = brax_mjcf.loads(ElementTree.tostring(root, encoding="unicode"),
                              asset_path=path.parent)
    # the MJX options Brax's Ant set on its own system (solver, iterations, flags)
    return rebuilt.replace(opt=system.opt)


def benchmark_signals(spec: EnvSpec, env) -> Callable:
    """``(previous pipeline state or None, pipeline state, action) -> signals`` for one of
    the six benchmarks. Humanoid's centre of mass comes from the Brax env's own ``_com``;
    its velocity is the displacement over one control step (0 at a reset)."""

    def read(previous, current, action):
        qpos, qvel = _coordinates(current)
        com = com_vel = None
        if spec.needs_com:
            com = env._com(current)[0]
            if previous is None:
                com_vel = jnp.zeros_like(com)
            else:
                com_vel = (com - env._com(previous)[0]) / env.dt
        # the torso (the first body) height in the world frame: see envs.specs._planar
        height = current.x.pos[0, 2] if hasattr(current, "x") else None
        values = spec.signals(qpos, qvel, action, com, com_vel, height)
        return {k: jnp.asarray(v, jnp.float32) for k, v in values.items()}

    return read


def strongly_typed(tree):
    """Every leaf as a strongly typed array (see STLEnv.step)."""
    return jax.tree.map(lambda x: jnp.asarray(x, dtype=jnp.result_type(x)), tree)


class STLEnv:
    """One Brax env with the online robustness of ``formula`` as its reward."""

    def __init__(self, env, formula, semantics, signals: Callable, safety=None,
                 terminate_when_unsafe: bool = False):
        self.env = env
        self.monitor = jaxstl.Monitor(formula, semantics)
        self.safety_monitor = jaxstl.Monitor(safety, "classical") if safety is not None else None
        self.terminate_when_unsafe = terminate_when_unsafe
        self.read_signals = signals

    @functools.cached_property
    def observation_size(self) -> int:
        # Brax's own property runs a reset op by op, which on a CPU compiles some 800 small
        # programs (27 s for Hopper); the shape of a traced reset costs no compile
        return int(jax.eval_shape(self.env.reset, jax.random.PRNGKey(0)).obs.shape[-1])

    action_size = property(lambda self: self.env.action_size)
    dt = property(lambda self: self.env.dt)

    def _feed(self, info: dict, metrics: dict, previous, current, action, fresh: bool):
        sig = self.read_signals(previous, current, action)
        mon = self.monitor.init(sliding=False) if fresh else info["monitor"]
        mon, rho = self.monitor.step(mon, sig)
        info = {**info, "monitor": mon, "signals": sig}
        # gym-style position and speed for the paper's metrics (DC): from the signals
        zero = jnp.zeros((), jnp.float32)
        metrics = {**metrics, "x_position": sig.get("x", zero),
                   "x_velocity": sig.get("vx", sig.get("v", zero))}
        if self.safety_monitor is not None:
            safe = self.safety_monitor.init(sliding=False) if fresh else info["safety_monitor"]
            safe, safety = self.safety_monitor.step(safe, sig)
            info["safety_monitor"] = safe
            metrics = {**metrics, "safety": safety}
        return info, metrics, rho

    def reset(self, rng: jax.Array):
        state = strongly_typed(self.env.reset(rng))
        zero = jnp.zeros((self.action_size,), jnp.float32)
        metrics = {**state.metrics, "default_reward": jnp.zeros(())}
        info, metrics, _ = self._feed(state.info, metrics, None, state.pipeline_state, zero,
                                      fresh=True)
        if self.terminate_when_unsafe:
            # whether a violation ends the episode now: a caller (the trainer's
            # terminate_when_unsafe_from) may switch it off for a while by editing the state
            info["unsafe_ends_episode"] = jnp.array(True)
        return state.replace(reward=jnp.zeros(()), info=info, metrics=metrics)

    def step(self, state, action: jax.Array):
        # Brax envs return some metrics weakly typed after a step (walker2d's healthy
        # reward, for one) though not after a reset: a jitted step called on its own output
        # would then re-trace and re-compile every call. Every leaf is made strong here.
        nxt = strongly_typed(self.env.step(state, action))
        metrics = {**nxt.metrics, "default_reward": nxt.reward}
        info, metrics, rho = self._feed(nxt.info, metrics, state.pipeline_state,
                                        nxt.pipeline_state, action, fresh=False)
        done = nxt.done
        if self.terminate_when_unsafe:
            # the spec's own safety part as the health check: a violation ends the episode,
            # and with it the positive rewards a shadow-lifting semantics would still pay
            ends = state.info["unsafe_ends_episode"]
            info["unsafe_ends_episode"] = ends
            done = jnp.maximum(done, ((metrics["safety"] < 0) & ends).astype(done.dtype))
        return nxt.replace(reward=rho, done=done, info=info, metrics=metrics)


class BatchedSTLEnv:
    """``num_envs`` STLEnvs, vmapped and auto-resetting (see the module docstring)."""

    def __init__(self, env: STLEnv, num_envs: int, episode_length: int):
        self.env, self.num_envs, self.episode_length = env, num_envs, episode_length

    observation_size = property(lambda self: self.env.observation_size)
    action_size = property(lambda self: self.env.action_size)
    dt = property(lambda self: self.env.dt)
    monitor = property(lambda self: self.env.monitor)

    def reset(self, rng: jax.Array):
        keys = jax.random.split(rng, self.num_envs)
        reset_keys, carry_keys = jax.vmap(jax.random.split, out_axes=1)(keys)
        state = jax.vmap(self.env.reset)(reset_keys)
        n = self.num_envs
        info = {**state.info, "key": carry_keys, "steps": jnp.zeros(n, jnp.int32),
                "terminal_obs": state.obs, "terminated": jnp.zeros(n, bool),
                "truncated": jnp.zeros(n, bool), "valid": jnp.ones(n, bool)}
        metrics = {**state.metrics, "nonfinite": jnp.zeros(n, jnp.float32)}
        return state.replace(info=info, metrics=metrics, done=jnp.zeros(n))

    def step(self, state, action: jax.Array):
        """One step of every stream; the streams whose episode ends restart at once."""
        return self.restart_finished(self.step_without_restart(state, action))

    # The two halves of ``step``, for a caller that restarts the finished streams at the
    # start of its next iteration instead (the trainer: its first iteration then starts
    # every stream from :meth:`unstarted`, so that no program but the chunk's holds a
    # reset, whose physics is most of a compile).
    _TRANSITION = ("steps", "terminal_obs", "terminated", "truncated", "valid")

    def step_without_restart(self, state, action: jax.Array):
        """One step of every stream, without restarting the finished ones: their state is
        the episode's last (``obs`` is the terminal observation), ``info["terminated"]`` /
        ``["truncated"]`` mark them, and :meth:`restart_finished` restarts them. The
        streams' keys are split there too, so that the two together are :meth:`step`."""
        carried = {k: state.info[k] for k in ("key",) + self._TRANSITION}
        # The inner env sees done = 0: this wrapper's done marks the episode that just ended
        # (those streams were reset), and envs that never set ``done`` themselves (Brax's
        # HalfCheetah, Swimmer) would otherwise carry it into every later step.
        inner = state.replace(info={k: v for k, v in state.info.items() if k not in carried},
                              metrics={k: v for k, v in state.metrics.items()
                                       if k != "nonfinite"},
                              done=jnp.zeros_like(state.done))
        nxt = jax.vmap(self.env.step)(inner, action)
        steps = carried["steps"] + 1
        finite = jnp.all(jnp.isfinite(nxt.obs), axis=-1) & jnp.isfinite(nxt.reward)
        terminated = (nxt.done > 0) | ~finite
        truncated = (steps >= self.episode_length) & ~terminated
        done = terminated | truncated
        info = {**nxt.info, "key": carried["key"], "steps": jnp.where(done, 0, steps),
                "terminal_obs": nxt.obs, "terminated": terminated, "truncated": truncated,
                "valid": finite}
        metrics = {**nxt.metrics, "nonfinite": (~finite).astype(jnp.float32)}
        return nxt.replace(info=info, reward=jnp.where(finite, nxt.reward, 0.0),
                           done=done.astype(jnp.float32), metrics=metrics)

    @staticmethod
    def finished(state) -> jax.Array:
        """The streams whose episode ended at the last step: [num_envs] bool."""
        return state.info["terminated"] | state.info["truncated"]

    def restart_finished(self, state):
        """The streams whose episode ended (:meth:`finished`) continue from a fresh initial
        state and monitor, drawn with their own keys; every stream's key is split. The
        step's reward, metrics, signals and the transition's flags stay those of the
        transition just made."""
        done = self.finished(state)
        reset_keys, carry_keys = jax.vmap(jax.random.split, out_axes=1)(state.info["key"])
        kept = {k: state.info[k] for k in ("signals",) + self._TRANSITION}

        def restart(_):
            fresh = jax.vmap(self.env.reset)(reset_keys)
            pick = lambda new, old: jnp.where(  # noqa: E731
                done.reshape(done.shape + (1,) * (new.ndim - 1)), new, old)
            own = {k: state.info[k] for k in fresh.info}   # the inner env's info fields
            return (jax.tree.map(pick, fresh.pipeline_state, state.pipeline_state),
                    pick(fresh.obs, state.obs),
                    {**state.info, **jax.tree.map(pick, fresh.info, own)})

        # Resets are computed only on steps where some stream finished.
        pipeline_state, obs, info = jax.lax.cond(
            jnp.any(done), restart, lambda _: (state.pipeline_state, state.obs, state.info),
            None)
        return state.replace(pipeline_state=pipeline_state, obs=obs,
                             info={**info, **kept, "key": carry_keys})

    def unstarted(self, rng: jax.Array):
        """A state of the shape :meth:`reset` returns, holding zeros, every stream marked
        finished: :meth:`restart_finished` of it is ``reset(rng)`` (the same keys and
        initial states), and building it costs no physics."""
        shapes = self._reset_shapes
        state = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), shapes)
        keys = jax.random.split(rng, self.num_envs)
        n = self.num_envs
        # (the other flags are zeros already: not truncated)
        return state.replace(info={**state.info, "key": keys,
                                   "terminated": jnp.ones(n, bool),
                                   "valid": jnp.ones(n, bool)})

    @functools.cached_property
    def _reset_shapes(self):
        return jax.eval_shape(self.reset, jax.random.PRNGKey(0))


@dataclasses.dataclass(frozen=True)
class EnvDefinition:
    """What an env factory named on the command line (``--env package.module:function``)
    returns: how to build the Brax env and read its signals, and its default spec (the
    arguments of :func:`register`)."""
    factory: Callable               # (**options) -> a Brax Env
    spec: str
    signals: Callable               # (previous pipeline state or None, state, action) -> dict
    signal_names: Sequence[str]
    safety: Optional[str] = None


def import_env(name: str) -> str:
    """Register the env that ``"package.module:function"`` names (once per process) and
    return its registered name (``name`` itself, so a run's config.json names it and a
    resume or an evaluation imports it again). ValueError naming what failed: the module,
    the function, or what it returned."""
    key = name.lower()
    if key in _REGISTERED:
        return name
    module_name, _, attribute = name.partition(":")
    if not module_name or not attribute:
        raise ValueError(f"--env {name!r}: write package.module:function")
    import importlib

    try:
        with quiet.physics_imports():   # a user's env module imports Brax
            module = importlib.import_module(module_name)
    except ImportError as err:
        raise ValueError(f"--env {name!r}: cannot import {module_name!r} ({err}); is it on "
                         "the Python path (run from its folder, or install it)?") from None
    function = getattr(module, attribute, None)
    if not callable(function):
        raise ValueError(f"--env {name!r}: {module_name} has no function {attribute!r}")
    with quiet.physics_imports():
        definition = function()
    if not isinstance(definition, EnvDefinition):
        raise ValueError(f"--env {name!r}: {attribute}() returned "
                         f"{type(definition).__name__}, not an envs.EnvDefinition")
    register(name, definition.factory, definition.spec, definition.signals,
             definition.signal_names, definition.safety)
    return name


def register(name: str, factory: Callable, spec: str, signals: Callable,
             signal_names, safety: Optional[str] = None) -> None:
    """Add an env to ``make``: ``factory(**options)`` builds the Brax env; ``signals``
    maps ``(previous pipeline state or None, pipeline state, action)`` to
    ``{name: value}`` for the names in ``signal_names``; ``spec`` is its default spec."""
    key = name.lower()
    if key in _REGISTERED:
        raise ValueError(f"an env named {name!r} is already registered")
    resolve_spec(name, "classical", spec, safety, signal_names=tuple(signal_names))  # checks
    _REGISTERED[key] = (factory, spec, signals, tuple(signal_names), safety)


def make(name: str, semantics="sss", spec=None, backend: Optional[str] = None,
         num_envs: Optional[int] = None, episode_length: int = 1000, safety=None,
         terminate_when_unhealthy: bool = True, solver: Optional[dict] = None,
         spec_form: str = "as-written", terminate_when_unsafe: bool = False,
         ant_model: str = "brax", margin: float = 0.0, safety_break_weight: float = 1.0,
         **options):
    """One of the six benchmarks (or a registered env) with the STL reward.

    ``backend``: the Brax physics backend (default: the env's own, MJX; Swimmer:
    ``generalized``). ``spec``: a formula over the env's signals (default: the paper's; under ``agm`` its
    normalised form; ``spec_form="as-coded"``: the form the paper's code trained on,
    ``envs.specs.SPEC_FORMS``). ``safety``: the formula behind ``metrics["safety"]`` (default: the
    spec's ``always`` part). ``solver``: MJX solver options set on the model, e.g.
    ``{"iterations": 1, "ls_iterations": 4}`` (what Brax itself uses for Ant and Humanoid;
    ``benchmarks/mjx_solver.py`` measures speed and drift). ``terminate_when_unsafe``: end an
    episode at the first step whose safety part has negative classical robustness (the
    spec's safety part as the health check; ValueError without one). ``ant_model``: Ant's
    model, one of ``ANT_MODELS``. ``margin``: the reward and the safety part (its
    termination and ``metrics["safety"]``) ``jaxstl.tightened`` by this much, for training
    with room to spare (``envs.specs.resolve_spec``); 0 keeps the spec as written, as a
    scored env must. ``safety_break_weight``: a break of the reward's safety part counts
    this many times its size (``envs.specs.break_weighted_safety``; 1, as a scored env
    keeps: as written). ``options`` go to the Brax env's constructor."""
    sem = jaxstl.semantics(semantics)
    robot = _robot(name)
    entry = None if robot is not None else _registered(name)
    if robot is not None:   # an MJCF file: its signals, and the paper's spec for gym's models
        bench, factory, signals = mjcf.paper_spec(robot), None, None
        names, default_spec, default_safety = robot.signal_names, robot.spec, robot.safety
        mjcf.check_reads(robot, spec or default_spec, safety or default_safety)
        if spec is None:
            robot.required_spec()
    elif entry is not None:
        factory, default_spec, signals, names, default_safety = entry
        bench = None
    else:
        bench = _benchmark(name)
        factory = signals = None
        names, default_spec, default_safety = tuple(bench.signal_doc), bench.spec, bench.safety
    resolved = resolve_spec(name, sem, spec, safety, spec_form, bench=bench,
                            default_spec=default_spec, default_safety=default_safety,
                            signal_names=names, margin=margin,
                            safety_break_weight=safety_break_weight)
    formula, safety = resolved.formula, resolved.safety
    check_unsafe_termination(terminate_when_unsafe, safety, formula)
    if backend is None:   # each env's own: MJX, but Brax's Swimmer exists only on generalized
        backend = "generalized" if bench is not None and bench.name == "swimmer" else "mjx"
    if robot is not None and backend != "mjx":
        raise ValueError(f"an MJCF env runs on backend='mjx' only (got {backend!r})")
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    if num_envs is not None and (isinstance(num_envs, bool) or not isinstance(num_envs, int)
                                 or num_envs < 1):
        raise ValueError(f"num_envs must be a positive integer or None, got {num_envs!r}")
    if isinstance(episode_length, bool) or not isinstance(episode_length, int) \
            or episode_length < 1:
        raise ValueError(f"episode_length must be a positive integer, got {episode_length!r}")

    if ant_model not in ANT_MODELS:
        raise ValueError(f"unknown Ant model {ant_model!r}; choose one of {', '.join(ANT_MODELS)}")
    if ant_model != "brax" and (bench is None or bench.name != "ant" or backend != "mjx"):
        raise ValueError(f"ant_model {ant_model!r} is a model of the ant benchmark on "
                         f"backend='mjx' (got {name!r} on {backend!r})")

    solver = dict(solver or {})
    unknown = sorted(set(solver) - {"iterations", "ls_iterations"})
    if unknown:
        raise ValueError(f"unknown solver option {unknown[0]!r}; choose iterations, "
                         "ls_iterations")
    for key, value in solver.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"solver option {key!r} must be a positive integer, got {value!r}")
    if solver and robot is None and (backend != "mjx" or bench is None):
        raise ValueError("solver options apply to the six benchmarks on backend='mjx' only "
                         f"(got {name!r} on {backend!r}); set a registered env's own model")

    if robot is not None:
        unknown = sorted(set(options) - set(mjcf.MODEL_OPTIONS))
        if unknown:
            raise ValueError(f"unknown option {unknown[0]!r} for an MJCF env; choose "
                             f"{', '.join(mjcf.MODEL_OPTIONS)}")
        env = mjcf.make_env(robot, terminate_when_unhealthy=terminate_when_unhealthy,
                            solver=solver, **options)
        signals = mjcf.signal_reader(robot)
    elif bench is None:
        env = factory(**options)
    else:
        if bench.name == "swimmer" and backend != "generalized":
            raise ValueError("Brax's swimmer supports only backend='generalized'")
        with quiet.physics_imports():
            from brax import envs as brax_envs

        if bench.name == "swimmer":
            from envs import brax_fluid

            brax_fluid.install()  # Brax's fluid code predates current JAX

        cls = brax_envs._envs[bench.brax_name]
        accepted = inspect.signature(cls.__init__).parameters
        if "terminate_when_unhealthy" in accepted:
            options = {"terminate_when_unhealthy": terminate_when_unhealthy, **options}
        env = brax_envs.get_environment(bench.brax_name, backend=backend, **options)
        if ant_model == "gym-start":
            env.sys = gym_start_ant_system(env.sys)
        signals = benchmark_signals(bench, env)
    if solver and robot is None:
        env.sys = env.sys.tree_replace({f"opt.{k}": v for k, v in solver.items()})
    stl = STLEnv(env, formula, sem, signals, safety, terminate_when_unsafe)
    return stl if num_envs is None else BatchedSTLEnv(stl, num_envs, episode_length)


def _robot(name: str):
    """The :class:`envs.mjcf.Robot` of an MJCF env name (``*.xml``, ``gym:NAME``), else None."""
    return mjcf.load_robot(name) if mjcf.is_mjcf_name(name) else None


def _registered(name: str) -> Optional[tuple]:
    """The registry entry ``(factory, spec, signals, signal_names, safety)`` of ``name``,
    or None (the six benchmarks, unknown names); a ``module:function`` name is imported
    and registered first."""
    if ":" in name:
        import_env(name)
    return _REGISTERED.get(name.lower())


def _benchmark(name: str) -> EnvSpec:
    """One of the six benchmarks; ValueError naming every known env for any other name."""
    try:
        return get_spec(name)
    except ValueError:
        raise ValueError(f"unknown env {name!r}; choose one of "
                         f"{', '.join(map(str, _available()))}") from None


def signal_names(name: str) -> tuple:
    """The signals a spec on env ``name`` may read (a benchmark's or a registered env's);
    ValueError naming the known envs for any other name."""
    robot = _robot(name)
    if robot is not None:
        return robot.signal_names
    entry = _registered(name)
    return entry[3] if entry is not None else tuple(_benchmark(name).signal_doc)


def spec_texts(name: str, spec: Optional[str] = None,
               safety: Optional[str] = None) -> tuple[str, Optional[str]]:
    """The spec and safety part a run on env ``name`` is scored on, as text, with the
    defaults ``envs.specs.resolve_spec`` applies: ``spec`` defaults to a benchmark's paper
    spec as written (with its safety part) or a registered env's spec; a safety part not
    given otherwise is the spec's top-level always part."""
    from envs.specs import always_part

    robot = _robot(name)
    if spec is None and robot is not None:
        spec, safety = robot.required_spec(), safety or robot.safety
    elif spec is None:
        entry = _registered(name)
        if entry is None:
            bench = get_spec(name)
            return bench.spec, safety or bench.safety
        spec, safety = entry[1], safety or entry[4]
    if safety is None:
        derived = always_part(jaxstl.parse(spec))
        safety = None if derived is None else str(derived)
    return spec, safety


def default_formula(name: str, semantics="sss", spec_form: str = "as-written",
                    margin: float = 0.0, safety_break_weight: float = 1.0):
    """The reward formula ``make(name, semantics, spec_form=..., margin=...,
    safety_break_weight=...)`` uses by default: the benchmark's spec in that form, tightened
    by ``margin``, its safety part's breaks weighted, and then normalised for AGM (built
    without any env)."""
    shaping = dict(margin=margin, safety_break_weight=safety_break_weight)
    robot = _robot(name)
    entry = None if robot is not None else _registered(name)
    if (robot is not None and robot.gym is None) or entry is not None:   # the env's own spec
        text = robot.required_spec() if robot is not None else entry[1]
        return resolve_spec(name, semantics, text, **shaping).formula
    bench = mjcf.paper_spec(robot) if robot is not None else get_spec(name)
    return resolve_spec(name, semantics, spec_form=spec_form, bench=bench,
                        **shaping).formula


def _available():
    from envs.specs import ENV_SPECS

    return list(ENV_SPECS) + sorted(_REGISTERED)

