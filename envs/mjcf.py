"""Any MuJoCo robot from its MJCF file: ``envs.make("robot.xml")``, ``jaxstl train --xml
robot.xml --spec "..."``; no Python to write (docs/your-robot.md).

What the file defines becomes the env:

- **actions**: the model's actuators, the policy's [-1, 1] scaled to each ``ctrlrange``
  (an actuator without one takes the action as it is);
- **observations**: the joint positions without a free base's x and y (gym's models: as
  gym leaves out), the joint velocities, then the data of every sensor MJX can compute, in
  the file's order (:attr:`Robot.observation_layout`);
- **signals**, named from the file (:func:`signal_table`, ``jaxstl envs --xml FILE``):
  a floating or planar base's ``x, y, z, vx, vy, vz, roll, pitch, yaw``; ``u`` the action
  magnitude; every named sensor (``name``, or ``name_x/_y/_z``, ``name_w/_x/_y/_z``,
  ``name_0...``); every named hinge or slide joint's position ``name`` and velocity
  ``name_vel``; every named body's world position ``name_x/_y/_z`` and linear velocity
  ``name_vx/_vy/_vz``. Where two would take one name, the earlier in that order keeps it.

``gym:NAME`` names the MJCF files that gymnasium ships for its MuJoCo envs (Hopper-v5's
``hopper.xml``, ...), with gym's control period, reset noise and health check, and the
paper's spec written over the file's own signals (:data:`GYM_MODELS`), so that the paper's
benchmarks can be trained on gym's models as well as on Brax's ports of them.

Every check here runs on the host, on MuJoCo's C compile of the file, before any XLA
compile: an XML MuJoCo cannot load (its message, with file and line), a model without
actuators, a model MJX cannot simulate, a sensor MJX cannot compute (dropped, and named
if a spec reads one of its signals).
"""

from __future__ import annotations

import dataclasses
import functools
import os
import re
from typing import Callable, Mapping, Optional

import numpy as np

__all__ = ["Robot", "Signal", "GymModel", "GYM_MODELS", "is_mjcf_name", "load_robot",
           "make_env", "signal_reader", "signal_table"]

# ---- names ----------------------------------------------------------------------------


def is_mjcf_name(name: str) -> bool:
    """Whether an env name is an MJCF file (``*.xml``) or one of gym's (``gym:NAME``)."""
    return isinstance(name, str) and (name.lower().endswith(".xml")
                                      or name.lower().startswith("gym:"))


@dataclasses.dataclass(frozen=True)
class GymModel:
    """One of gymnasium's MuJoCo models with the paper's spec over its own signals."""

    file: str                    # in gymnasium/envs/mujoco/assets
    benchmark: str               # the benchmark it is (envs.specs.ENV_SPECS)
    frame_skip: int              # gym's frame_skip
    reset_noise_scale: float     # gym's reset_noise_scale (drawn uniformly here, see docs)
    liveness: str
    safety: Optional[str]
    agm_scales: Mapping[str, float]
    healthy: Optional[Callable] = None   # (qpos, qvel) -> bool: gym's is_healthy
    hidden_qpos: int = 1         # gym's exclude_current_positions_from_observation: the
                                 # first qpos entries (rootx; Ant's and Swimmer's x and y)


def _hopper_healthy(qpos, qvel):
    # Hopper-v5: every state entry but rootx and rootz within 100, z > 0.7, |angle| < 0.2
    import jax.numpy as jnp

    state = jnp.concatenate([qpos[2:], qvel])
    return jnp.all(jnp.abs(state) < 100.0) & (qpos[1] > 0.7) & (jnp.abs(qpos[2]) < 0.2)


def _walker_healthy(qpos, qvel):
    # Walker2d-v5: 0.8 < z < 2, |angle| < 1
    import jax.numpy as jnp

    return (qpos[1] > 0.8) & (qpos[1] < 2.0) & (jnp.abs(qpos[2]) < 1.0)


def _ant_healthy(qpos, qvel):
    # Ant-v5: a finite state and 0.2 <= z <= 1
    import jax.numpy as jnp

    finite = jnp.all(jnp.isfinite(qpos)) & jnp.all(jnp.isfinite(qvel))
    return finite & (qpos[2] >= 0.2) & (qpos[2] <= 1.0)


GYM_MODELS: dict[str, GymModel] = {
    # The specs of envs.specs.ENV_SPECS over the files' signals: the base's vx and z, and
    # the root hinge's angle (rooty) where the benchmark reads the torso's pitch angle.
    "hopper": GymModel("hopper.xml", "hopper", 4, 5e-3, "eventually[0,15](vx > 0.5)",
                       "always[0,20]((z > 0.7) and (abs(rooty) < 1))",
                       {"vx": 2.0, "z": 1.0, "rooty": 1.0}, _hopper_healthy),
    "walker2d": GymModel("walker2d_v5.xml", "walker2d", 4, 5e-3, "eventually[0,15](vx > 0.5)",
                         "always[0,20]((z > 0.8) and (z < 2) and (abs(rooty) < 1))",
                         {"vx": 2.0, "z": 1.0, "rooty": 1.0}, _walker_healthy),
    "halfcheetah": GymModel("half_cheetah.xml", "halfcheetah", 5, 0.1,
                            "eventually[0,10](vx > 0.1)", None, {"vx": 5.0}),
    "ant": GymModel("ant.xml", "ant", 5, 0.1, "eventually[0,5](vx > 0.2)",
                    "always[0,10]((z < 1) and (z > 0.2))", {"vx": 2.0, "z": 1.0}, _ant_healthy,
                    hidden_qpos=2),
    "swimmer": GymModel("swimmer.xml", "swimmer", 4, 0.1, "eventually[0,15](vx > 0.1)",
                        "always[0,20]((abs(free_body_rot) < 1) and (abs(motor1_rot) < 1) and "
                        "(abs(motor2_rot) < 1))",
                        {"vx": 0.5, "free_body_rot": 1.0, "motor1_rot": 1.0,
                         "motor2_rot": 1.0}, hidden_qpos=2),
}
"""``gym:NAME`` -> gym's model. Humanoid's file is not here: it asks for MuJoCo's PGS
solver, which MJX does not have."""


def gym_model(name: str) -> Optional[GymModel]:
    """The :class:`GymModel` that ``gym:NAME`` names, None for a file path; ValueError
    naming the known ones for an unknown NAME."""
    if not name.lower().startswith("gym:"):
        return None
    key = name[4:].lower().replace("-", "").replace("_", "")
    key = {"walker": "walker2d", "cheetah": "halfcheetah"}.get(key, key)
    if key not in GYM_MODELS:
        raise ValueError(f"unknown gym model {name!r}; choose one of "
                         f"{', '.join('gym:' + k for k in GYM_MODELS)}")
    return GYM_MODELS[key]


def model_path(name: str) -> str:
    """The file that an MJCF env name reads: the path itself, or gymnasium's asset."""
    model = gym_model(name)
    if model is None:
        return name
    import gymnasium

    return os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets",
                        model.file)


# ---- the signal table -------------------------------------------------------------------

_FREE, _BALL, _SLIDE, _HINGE = 0, 1, 2, 3   # mujoco.mjtJoint, as the model's int arrays hold them


@dataclasses.dataclass(frozen=True)
class Signal:
    """One named signal of a robot: where it is read from, its unit and meaning."""

    name: str
    unit: str
    meaning: str
    source: str      # "base", "action", "sensor", "joint" or "body"
    field: str       # what it reads: "base", "u", "sensordata", "qpos", "qvel", "xpos", "xvel"
    index: int       # the index into that field (for base: 0..8, x y z vx vy vz roll pitch yaw)


_SENSOR_UNITS = {
    "touch": "N", "accelerometer": "m/s^2", "velocimeter": "m/s", "gyro": "rad/s",
    "force": "N", "torque": "N m", "magnetometer": "T", "rangefinder": "m",
    "camprojection": "px", "tendonpos": "m", "tendonvel": "m/s", "actuatorfrc": "N or N m",
    "jointactfrc": "N or N m", "tendonactfrc": "N", "ballquat": "1", "ballangvel": "rad/s",
    "framepos": "m", "framequat": "1", "framexaxis": "1", "frameyaxis": "1",
    "framezaxis": "1", "framelinvel": "m/s", "frameangvel": "rad/s",
    "framelinacc": "m/s^2", "frameangacc": "rad/s^2", "subtreecom": "m",
    "subtreelinvel": "m/s", "subtreeangmom": "kg m^2/s", "clock": "s",
    "actuatorpos": "actuator length", "actuatorvel": "actuator length/s",
}
_BASE = (("x", "m", "x position"), ("y", "m", "y position"), ("z", "m", "height"),
         ("vx", "m/s", "forward (x) velocity"), ("vy", "m/s", "y velocity"),
         ("vz", "m/s", "vertical velocity"), ("roll", "rad", "roll (about x)"),
         ("pitch", "rad", "pitch (about y, within +-pi/2)"), ("yaw", "rad", "yaw (about z)"))


def _sensor_type_name(t: int) -> str:
    import mujoco

    return mujoco.mjtSensor(t).name[len("mjSENS_"):].lower()


def _components(name: str, dim: int, type_name: str) -> list[str]:
    if dim == 1:
        return [name]
    if dim == 3:
        return [f"{name}_{c}" for c in "xyz"]
    if dim == 4 and type_name in ("framequat", "ballquat"):
        return [f"{name}_{c}" for c in "wxyz"]
    return [f"{name}_{i}" for i in range(dim)]


def _valid_signal_name(name: str) -> bool:
    from jaxstl.parser import KEYWORDS

    return re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name) is not None and name not in KEYWORDS


def _mjcf_names(model, kind) -> list[str]:
    import mujoco

    count = {mujoco.mjtObj.mjOBJ_SENSOR: model.nsensor, mujoco.mjtObj.mjOBJ_JOINT: model.njnt,
             mujoco.mjtObj.mjOBJ_BODY: model.nbody}[kind]
    return [mujoco.mj_id2name(model, kind, i) or "" for i in range(count)]


def _base_body(model) -> Optional[int]:
    """The first body under the world with a free joint or a slide joint: a floating or
    planar base (None for a fixed base, such as an arm on the table)."""

    for body in range(1, model.nbody):
        if model.body_parentid[body] != 0:
            continue
        types = [int(model.jnt_type[j]) for j in range(model.njnt) if model.jnt_bodyid[j] == body]
        if _FREE in types or _SLIDE in types:
            return body
    return None


def signal_table(model) -> tuple[list[Signal], list[tuple[str, str]]]:
    """The signals of ``model`` (a compiled ``mujoco.MjModel`` whose sensors MJX can all
    compute) in priority order, and the ``(name, what it would have been)`` pairs that an
    earlier signal, a spec keyword or an invalid name kept out."""
    import mujoco

    candidates: list[Signal] = []
    base = _base_body(model)
    if base is not None:
        body = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, base) or f"body {base}"
        candidates += [Signal(n, u, f"base ({body}) {m}", "base", "base", i)
                       for i, (n, u, m) in enumerate(_BASE)]
    candidates.append(Signal("u", "1", "action magnitude sqrt(mean u_i^2)", "action", "u", 0))
    for i, name in enumerate(_mjcf_names(model, mujoco.mjtObj.mjOBJ_SENSOR)):
        if not name:
            continue
        kind = _sensor_type_name(model.sensor_type[i])
        unit = _SENSOR_UNITS.get(kind, "")
        if kind in ("jointpos", "jointvel"):
            joint = model.sensor_objid[i]
            linear = int(model.jnt_type[joint]) == _SLIDE
            unit = ("m" if linear else "rad") + ("/s" if kind == "jointvel" else "")
        dim, adr = int(model.sensor_dim[i]), int(model.sensor_adr[i])
        for k, component in enumerate(_components(name, dim, kind)):
            part = f" {component[len(name) + 1:]}" if dim > 1 else ""
            candidates.append(Signal(component, unit, f"{kind} sensor {name!r}{part}",
                                     "sensor", "sensordata", adr + k))
    for j, name in enumerate(_mjcf_names(model, mujoco.mjtObj.mjOBJ_JOINT)):
        kind = int(model.jnt_type[j])
        if not name or kind not in (_HINGE, _SLIDE):
            continue
        unit = "m" if kind == _SLIDE else "rad"
        what = "slide" if kind == _SLIDE else "hinge"
        candidates.append(Signal(name, unit, f"{what} joint {name!r} position", "joint", "qpos",
                                 int(model.jnt_qposadr[j])))
        candidates.append(Signal(f"{name}_vel", unit + "/s", f"{what} joint {name!r} velocity",
                                 "joint", "qvel", int(model.jnt_dofadr[j])))
    for b, name in enumerate(_mjcf_names(model, mujoco.mjtObj.mjOBJ_BODY)):
        if b == 0 or not name:
            continue
        for k, c in enumerate("xyz"):
            candidates.append(Signal(f"{name}_{c}", "m", f"body {name!r} world {c}", "body",
                                     "xpos", 3 * (b - 1) + k))
        for k, c in enumerate("xyz"):
            candidates.append(Signal(f"{name}_v{c}", "m/s", f"body {name!r} world {c} velocity",
                                     "body", "xvel", 3 * (b - 1) + k))
    kept, left_out, seen = [], [], {}
    for s in candidates:
        if not _valid_signal_name(s.name):
            left_out.append((s.name, f"{s.meaning}: not a name a spec can write"))
        elif s.name in seen:
            left_out.append((s.name, f"{s.meaning}: the name is {seen[s.name].meaning}'s"))
        else:
            seen[s.name] = s
            kept.append(s)
    return kept, left_out


# ---- loading a file ---------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class Robot:
    """An MJCF file read and checked on the host: its model (with the sensors MJX cannot
    compute removed), its signals, and its defaults."""

    name: str                          # the env name: the path as given, or gym:NAME
    path: str
    mj_model: object                   # mujoco.MjModel
    signals: tuple                     # Signal, ...
    left_out: tuple                    # (signal name, why), ...
    dropped_sensors: tuple             # (sensor name, its type, its signal names), ...
    spec: Optional[str]                # the default spec: gym's table, or the file's text
    safety: Optional[str]              # jaxstl_spec and jaxstl_safety custom entries
    gym: Optional[GymModel]
    keyframes: tuple                   # the file's keyframe names

    @property
    def signal_names(self) -> tuple:
        return tuple(s.name for s in self.signals)

    @property
    def frame_skip(self) -> int:
        """The default control period in physics steps: gym's for its models, else the
        file's ``jaxstl_frame_skip`` custom numeric, else the fewest steps of at least
        20 ms (50 Hz control)."""
        if self.gym is not None:
            return self.gym.frame_skip
        custom = _custom_numeric(self.mj_model, "jaxstl_frame_skip")
        if custom is not None:
            return int(custom)
        return max(1, int(np.ceil(0.02 / self.mj_model.opt.timestep - 1e-9)))

    @property
    def reset_noise_scale(self) -> float:
        """The default half-width of the uniform noise on the initial qpos and qvel."""
        if self.gym is not None:
            return self.gym.reset_noise_scale
        custom = _custom_numeric(self.mj_model, "jaxstl_reset_noise")
        return 0.005 if custom is None else float(custom)

    @functools.cached_property
    def observed_qpos(self) -> np.ndarray:
        """The qpos entries in an observation: all but a free root joint's x and y (for
        gym's models, gym's own: all but the first one or two)."""
        m = self.mj_model
        if self.gym is not None:
            return np.arange(self.gym.hidden_qpos, m.nq, dtype=np.int32)
        hidden = set()
        for j in range(m.njnt):
            if m.body_parentid[m.jnt_bodyid[j]] == 0 and int(m.jnt_type[j]) == _FREE:
                adr = int(m.jnt_qposadr[j])
                hidden |= {adr, adr + 1}
        return np.array([i for i in range(m.nq) if i not in hidden], np.int32)

    @property
    def observation_layout(self) -> list[tuple[str, int]]:
        """``(what, size)`` blocks of an observation, in order."""
        return [("qpos (joint positions, a free base's x and y left out)",
                 len(self.observed_qpos)), ("qvel (joint velocities)", self.mj_model.nv),
                ("sensordata (every sensor MJX computes, in the file's order)",
                 self.mj_model.nsensordata)]

    def required_spec(self) -> str:
        """The file's default spec; ValueError saying how to give one where it has none."""
        if self.spec is None:
            raise ValueError(f"{self.name} defines no spec (a <custom><text name=\"jaxstl_spec\" "
                             "data=\"...\"/></custom> entry): pass one")
        return self.spec

    def missing_signals(self, names) -> list[tuple[str, str, str]]:
        """``(signal, sensor, sensor type)`` for each of ``names`` that a dropped sensor
        would have defined."""
        found = []
        for sensor, kind, signals in self.dropped_sensors:
            found += [(n, sensor, kind) for n in names if n in signals]
        return found


def _custom_numeric(model, name: str):
    import mujoco

    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    return None if i < 0 else float(model.numeric_data[model.numeric_adr[i]])


def _custom_text(model, name: str) -> Optional[str]:
    import mujoco

    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXT, name)
    if i < 0:
        return None
    start = int(model.text_adr[i])
    return bytes(model.text_data[start:start + int(model.text_size[i]) - 1]).decode()


def _mjx_sensor_types() -> set:
    from envs import quiet

    with quiet.physics_imports():
        from mujoco.mjx._src.types import SensorType

    return {int(t) for t in SensorType}


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


@functools.lru_cache(maxsize=32)
def _load(name: str, path: str, mtime: float) -> Robot:
    import mujoco

    from envs import quiet

    if not os.path.isfile(path):
        raise ValueError(f"{name}: no such MJCF file ({os.path.abspath(path)})")
    try:
        spec = mujoco.MjSpec.from_file(path)
        model = spec.compile()
    except ValueError as err:
        raise ValueError(f"{path}: MuJoCo cannot load it: {_one_line(err)}") from None
    if model.nu == 0:
        raise ValueError(f"{path}: the model has no actuators, so there is nothing to control "
                         "(add an <actuator> section)")
    supported = _mjx_sensor_types()
    dropped = []
    for i, sensor in enumerate(list(spec.sensors)):
        if int(model.sensor_type[i]) in supported:
            continue
        sensor_name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, i) or f"sensor {i}"
        kind = _sensor_type_name(model.sensor_type[i])
        would_be = tuple(_components(sensor_name, int(model.sensor_dim[i]), kind))
        dropped.append((sensor_name, kind, would_be))
        spec.delete(sensor)
    if dropped:
        model = spec.compile()
    with quiet.physics_imports():
        from mujoco import mjx
    try:
        mjx.put_model(model)
    except NotImplementedError as err:
        raise ValueError(f"{path}: MJX cannot simulate this model: {_one_line(err)}") from None
    signals, left_out = signal_table(model)
    gym_entry = gym_model(name)
    text_spec = _custom_text(model, "jaxstl_spec")
    text_safety = _custom_text(model, "jaxstl_safety")
    if gym_entry is not None:
        default_safety = gym_entry.safety
        default_spec = gym_entry.liveness + ("" if default_safety is None
                                             else f" and {default_safety}")
    else:
        default_spec, default_safety = text_spec, text_safety
    keyframes = tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_KEY, k) or f"{k}"
                      for k in range(model.nkey))
    return Robot(name, path, model, tuple(signals), tuple(left_out), tuple(dropped),
                 default_spec, default_safety, gym_entry, keyframes)


def load_robot(name: str) -> Robot:
    """The :class:`Robot` of an MJCF env name (a path, or ``gym:NAME``), read once per
    file version; ValueError, one line naming the file, for anything MuJoCo or MJX
    refuses."""
    path = model_path(name)
    mtime = os.path.getmtime(path) if os.path.isfile(path) else -1.0
    return _load(name, path, mtime)


# ---- the env ----------------------------------------------------------------------------


def _quaternion_to_euler(q):
    """(roll, pitch, yaw) of a unit quaternion (w, x, y, z), the z-y-x convention."""
    import jax.numpy as jnp

    w, x, y, z = q[0], q[1], q[2], q[3]
    roll = jnp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = jnp.arcsin(jnp.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return jnp.stack([roll, pitch, yaw])


def signal_reader(robot: Robot) -> Callable:
    """``(previous pipeline state or None, pipeline state, action) -> {name: value}``."""
    import jax.numpy as jnp

    from envs.specs import _rms   # the benchmarks' action magnitude, the same u

    base = _base_body(robot.mj_model)
    by_field: dict[str, list[tuple[str, int]]] = {}
    for s in robot.signals:
        by_field.setdefault(s.field, []).append((s.name, s.index))

    def read(previous, state, action):
        fields = {"qpos": state.qpos, "qvel": state.qvel, "sensordata": state.sensordata,
                  "xpos": state.x.pos.reshape(-1), "xvel": state.xd.vel.reshape(-1),
                  "u": _rms(action)[None]}
        if base is not None:
            fields["base"] = jnp.concatenate([state.x.pos[base - 1], state.xd.vel[base - 1],
                                              _quaternion_to_euler(state.x.rot[base - 1])])
        out = {}
        for field, entries in by_field.items():
            values = fields[field]
            for name, index in entries:
                out[name] = jnp.asarray(values[index], jnp.float32)
        return out

    return read


@functools.lru_cache(maxsize=1)
def _env_class():
    """:class:`MJCFEnv`'s class, made on first use: Brax is imported only then."""
    import jax
    import jax.numpy as jnp

    from envs import quiet

    with quiet.physics_imports():
        from brax.envs.base import PipelineEnv, State

    class MJCFEnv(PipelineEnv):
        """A Brax env (backend MJX) of a robot's model: see :func:`make_env`."""

        def __init__(self, system, frame_skip, qpos0, qvel0, noisy, noise, low, high,
                     healthy, observed_qpos):
            super().__init__(sys=system, backend="mjx", n_frames=frame_skip)
            self._qpos0, self._qvel0 = jnp.asarray(qpos0, jnp.float32), jnp.asarray(qvel0, jnp.float32)
            self._noisy, self._noise = jnp.asarray(noisy), float(noise)
            self._low, self._high = jnp.asarray(low), jnp.asarray(high)
            self._healthy, self._observed_qpos = healthy, jnp.asarray(observed_qpos)

        def _observe(self, ps):
            return jnp.concatenate([ps.qpos[self._observed_qpos], ps.qvel, ps.sensordata]
                                   ).astype(jnp.float32)

        def reset(self, rng):
            kq, kv = jax.random.split(rng)
            n = self._noise
            q = self._qpos0 + self._noisy * jax.random.uniform(
                kq, self._qpos0.shape, minval=-n, maxval=n)
            qd = self._qvel0 + jax.random.uniform(kv, self._qvel0.shape, minval=-n, maxval=n)
            ps = self.pipeline_init(q, qd)
            zero = jnp.zeros((), jnp.float32)
            return State(ps, self._observe(ps), zero, zero, {}, {})

        def step(self, state, action):
            # the policy's [-1, 1] onto each actuator's ctrlrange
            ctrl = self._low + (jnp.clip(action, -1.0, 1.0) + 1.0) * 0.5 * (self._high - self._low)
            ps = self.pipeline_step(state.pipeline_state, ctrl)
            done = jnp.zeros((), jnp.float32)
            if self._healthy is not None:
                done = 1.0 - self._healthy(ps.qpos, ps.qvel).astype(jnp.float32)
            return state.replace(pipeline_state=ps, obs=self._observe(ps),
                                 reward=jnp.zeros((), jnp.float32), done=done)

    return MJCFEnv


def make_env(robot: Robot, frame_skip: int = 0, reset_noise_scale: float = -1.0,
             keyframe: str = "", terminate_when_unhealthy: bool = True,
             solver: Optional[dict] = None):
    """The Brax env of ``robot`` (backend MJX). ``frame_skip`` physics steps per control
    step (0: the robot's default); ``reset_noise_scale`` the half-width of the uniform
    noise on the initial qpos and qvel (negative: the default); ``keyframe`` the file's
    keyframe to start from (empty: the model's reference pose ``qpos0``, at rest);
    ``terminate_when_unhealthy`` ends an episode at gym's health check (gym's models only);
    ``solver`` MJX solver options (``iterations``, ``ls_iterations``) set on the model."""
    import copy

    from envs import quiet

    check_options(robot, frame_skip, reset_noise_scale, keyframe)
    m = robot.mj_model
    if keyframe:
        k = robot.keyframes.index(keyframe)
        qpos0, qvel0 = np.array(m.key_qpos[k]), np.array(m.key_qvel[k])
    else:
        qpos0, qvel0 = np.array(m.qpos0), np.zeros(m.nv)
    # no noise on a quaternion's entries (free and ball joints): they must stay unit
    noisy = np.ones(m.nq, np.float32)
    for j in range(m.njnt):
        adr = int(m.jnt_qposadr[j])
        if int(m.jnt_type[j]) == _FREE:
            noisy[adr + 3:adr + 7] = 0.0
        elif int(m.jnt_type[j]) == _BALL:
            noisy[adr:adr + 4] = 0.0
    limited = m.actuator_ctrllimited.astype(bool)
    low = np.where(limited, m.actuator_ctrlrange[:, 0], -1.0).astype(np.float32)
    high = np.where(limited, m.actuator_ctrlrange[:, 1], 1.0).astype(np.float32)
    healthy = robot.gym.healthy if (robot.gym is not None and terminate_when_unhealthy) else None
    if solver:
        m = copy.deepcopy(m)   # the robot's model is shared by every env of the file
        for key, value in solver.items():
            setattr(m.opt, key, value)
    with quiet.physics_imports():
        from brax.io import mjcf as brax_mjcf

        system = brax_mjcf.load_model(m)
    noise = robot.reset_noise_scale if reset_noise_scale < 0 else reset_noise_scale
    return _env_class()(system, frame_skip or robot.frame_skip, qpos0, qvel0, noisy, noise,
                        low, high, healthy, robot.observed_qpos)


def check_options(robot: Robot, frame_skip: int = 0, reset_noise_scale: float = -1.0,
                  keyframe: str = "") -> None:
    """ValueError naming the option that ``robot`` cannot take."""
    if isinstance(frame_skip, bool) or not isinstance(frame_skip, int) or frame_skip < 0:
        raise ValueError(f"frame_skip must be a positive integer (0: the default), got "
                         f"{frame_skip!r}")
    if not np.isfinite(reset_noise_scale):
        raise ValueError(f"reset_noise_scale must be finite, got {reset_noise_scale!r}")
    if keyframe and keyframe not in robot.keyframes:
        have = ", ".join(robot.keyframes) or "none"
        raise ValueError(f"{robot.name} has no keyframe {keyframe!r}; its keyframes: {have}")


def paper_spec(robot: Robot):
    """For one of gym's models, an ``envs.specs.EnvSpec`` of the paper's spec over the
    file's signals (so that the spec forms and AGM's normalisation apply as to the
    benchmark); None for any other file."""
    if robot.gym is None:
        return None
    from envs.specs import EnvSpec

    g = robot.gym
    doc = {s.name: f"{s.meaning} ({s.unit})" for s in robot.signals}
    return EnvSpec(robot.name, robot.name, "", g.liveness, g.safety, doc, None,
                   dict(g.agm_scales))


def check_reads(robot: Robot, *texts) -> None:
    """KeyError, one line, when a spec (text or None) reads a signal that only a sensor
    MJX cannot compute would define: the sensor, its type, and the signals it takes."""
    from jaxstl import parse

    for text in texts:
        if not text:
            continue
        missing = robot.missing_signals(parse(text).signals)
        if missing:
            signal, sensor, kind = missing[0]
            lost = next(s for n, k, s in robot.dropped_sensors if n == sensor)
            raise KeyError(f"the spec reads {signal!r}, from {robot.name}'s sensor {sensor!r}, "
                           f"whose type {kind!r} MJX cannot compute, so its signals "
                           f"{', '.join(lost)} are missing")


MODEL_OPTIONS = ("frame_skip", "reset_noise_scale", "keyframe")
"""The options of :func:`make_env` that ``envs.make(..., **options)`` passes on."""
