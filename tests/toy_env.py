"""A tiny pure-JAX Brax env (a 1-D point mass) for testing the STL wrappers without
MuJoCo's compile times. Its pipeline state has ``qpos``/``qvel`` like MJX's."""

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State
from flax import struct


@struct.dataclass
class PointState:
    qpos: jax.Array   # [position]
    qvel: jax.Array   # [velocity]


class PointMass(Env):
    """x'' = u; unhealthy (terminates) when |x| > limit; a NaN action gives NaN physics."""

    def __init__(self, limit: float = 2.0, dt: float = 0.1):
        self.limit, self._dt = limit, dt

    dt = property(lambda self: self._dt)
    observation_size = property(lambda self: 2)
    action_size = property(lambda self: 1)
    backend = property(lambda self: "toy")

    def reset(self, rng):
        x0 = jax.random.uniform(rng, (1,), minval=-0.5, maxval=0.5)
        ps = PointState(x0, jnp.zeros(1))
        zero = jnp.zeros(())
        return State(ps, self._obs(ps), zero, zero, {"x_position": zero})

    def step(self, state, action):
        ps = state.pipeline_state
        vel = ps.qvel + self._dt * action[:1]
        pos = ps.qpos + self._dt * vel
        new = PointState(pos, vel)
        done = (jnp.abs(pos[0]) > self.limit).astype(jnp.float32)
        state.metrics.update(x_position=pos[0])
        return state.replace(pipeline_state=new, obs=self._obs(new), reward=vel[0], done=done)

    def _obs(self, ps):
        return jnp.concatenate([ps.qpos, ps.qvel])


def point_signals(previous, current, action):
    return {"x": current.qpos[0], "v": current.qvel[0], "u": jnp.abs(action[0])}


POINT_SPEC = "eventually[0,3](v > 0.2) and always[0,5](abs(x) < 1.5)"
POINT_SAFETY = "always[0,5](abs(x) < 1.5)"


def register_point() -> None:
    """Register the point mass as env "point" with POINT_SPEC (once per process)."""
    import envs

    if "point" not in envs.brax_envs._REGISTERED:
        envs.register("point", PointMass, POINT_SPEC, point_signals, ("x", "v", "u"),
                      safety=POINT_SAFETY)


class Drifter(PointMass):
    """A point mass that never sets ``done`` (like Brax's HalfCheetah): its episodes end
    only by truncation."""

    def step(self, state, action):
        nxt = super().step(state, action)
        return nxt.replace(done=state.done)


def point():
    """The point mass as a command-line env (``--env tests.toy_env:point``, from the
    repository's root): what the sweep's tests run as cells."""
    import envs

    return envs.EnvDefinition(PointMass, POINT_SPEC, point_signals, ("x", "v", "u"),
                              POINT_SAFETY)


def point_without_position():
    """The point mass without its ``x`` signal: a spec reading ``x`` is refused on it."""
    import envs

    def signals(previous, current, action):
        return {"v": current.qvel[0], "u": jnp.abs(action[0])}

    return envs.EnvDefinition(PointMass, "eventually[0,3](v > 0.2)", signals, ("v", "u"))
