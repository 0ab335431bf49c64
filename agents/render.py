"""``jaxstl render RUN_DIR``: a GIF of one episode of a trained policy, with the online
robustness drawn beside it.

Frames come from MuJoCo's offscreen renderer, which needs an OpenGL platform: EGL (a GPU
driver) or OSMesa (software; on Debian ``apt-get install libosmesa6``), picked with the
``MUJOCO_GL`` environment variable (``jaxstl render`` probes ``egl`` then ``osmesa`` when
it is unset).
Without one, :class:`RenderUnavailable` says so, before any rollout.
"""

from __future__ import annotations

import functools
import os
import shutil
import tempfile
from typing import Optional

import jax
import numpy as np

from jaxstl.atomic import atomic_write

__all__ = ["RenderUnavailable", "choose_gl_platform", "renderer_for", "render_run"]


class RenderUnavailable(RuntimeError):
    """No OpenGL platform for MuJoCo's offscreen renderer."""


_PROBE = ("import mujoco; m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom "
          "size=\\'1\\'/></worldbody></mujoco>'); mujoco.Renderer(m, 8, 8)")


def choose_gl_platform() -> Optional[str]:
    """Set ``MUJOCO_GL`` to the first of egl / osmesa that can render (probed in a
    subprocess: MuJoCo binds its GL platform when first imported). Call it before
    anything imports mujoco; a ``MUJOCO_GL`` already set is kept."""
    import subprocess
    import sys

    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    for platform in ("egl", "osmesa"):
        env = {**os.environ, "MUJOCO_GL": platform, "PYOPENGL_PLATFORM": platform}
        try:
            ok = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                                timeout=120).returncode == 0
        except (OSError, subprocess.TimeoutExpired):
            ok = False
        if ok:
            os.environ["MUJOCO_GL"] = os.environ["PYOPENGL_PLATFORM"] = platform
            return platform
    return None


def renderer_for(mj_model, width: int, height: int):
    """A ``mujoco.Renderer``, or RenderUnavailable with what to install."""
    import mujoco

    try:
        return mujoco.Renderer(mj_model, height=height, width=width)
    except Exception as err:  # noqa: BLE001 - any GL failure means "not available"
        raise RenderUnavailable(
            f"MuJoCo rendering is not available here (MUJOCO_GL="
            f"{os.environ.get('MUJOCO_GL', 'unset')}: {type(err).__name__}); it needs EGL "
            "(a GPU driver) or OSMesa (Debian: apt-get install libosmesa6), chosen with "
            "MUJOCO_GL=egl|osmesa") from None


@functools.lru_cache(maxsize=8)
def _episode_program(config, steps: int, deterministic: bool):
    """``(env, jitted (actor_params, key) -> (qpos, reward, alive))`` for one episode of
    ``steps``: the actor's parameters are an argument, so rendering another policy of
    the same config does not compile again."""
    import jax.numpy as jnp

    import envs
    from agents import sac

    env = envs.make(config.env, semantics="classical", backend=config.env_backend,
                    terminate_when_unhealthy=config.terminate_when_unhealthy,
                    solver=config.solver or None, **config.env_spec, **config.env_options)
    nets = sac.make_networks(config, env.action_size)

    @jax.jit
    def episode(actor, key):
        reset_key, key = jax.random.split(key)
        state = env.reset(reset_key)

        def body(carry, k):
            state, alive = carry
            action = sac.policy_action(nets, actor, state.obs, None if deterministic else k)
            nxt = env.step(state, action)
            qpos = getattr(nxt.pipeline_state, "qpos", None)
            qpos = nxt.pipeline_state.q if qpos is None else qpos
            return (nxt, alive & (nxt.done == 0)), (qpos, nxt.reward, alive)

        _, (qpos, reward, alive) = jax.lax.scan(body, (state, jnp.array(True)),
                                                jax.random.split(key, steps))
        return qpos, reward, alive

    return env, episode


def render_run(run_dir: str, out: Optional[str] = None, semantics: Optional[str] = None,
               seed: Optional[int] = None, steps: Optional[int] = None,
               deterministic: bool = True, which: str = "last", width: int = 320,
               height: int = 240, fps: int = 30, seed_index: Optional[int] = None) -> str:
    """Render one episode of the run's policy (``which``: last or best; ``seed``: the
    training seed, as in ``load_controller``, default the run's first); returns the GIF's
    path. ``seed_index`` (the seed's position in the run) is the older name of ``seed``."""
    from agents.policies import load_policy

    config, meta, params = load_policy(run_dir, which)
    semantics = semantics or meta["semantics"][0]
    if semantics not in params:
        raise ValueError(f"the run has no {semantics!r} policy; it has "
                         f"{', '.join(params)}")
    if seed is None:
        seed = meta["seed"] + (seed_index or 0)
    seed_index = seed - meta["seed"]
    if not 0 <= seed_index < meta["seeds"]:
        raise ValueError(f"the run has no seed {seed}; its seeds are "
                         f"{meta['seed']}..{meta['seed'] + meta['seeds'] - 1}")
    steps = config.scored_steps if steps is None else steps
    env, episode = _episode_program(config, steps, deterministic)
    mj_model = getattr(getattr(env.env, "sys", None), "mj_model", None)
    if mj_model is None:
        raise RenderUnavailable(f"{config.env} has no MuJoCo model to render")
    renderer = renderer_for(mj_model, width, height)
    actor = params[semantics][seed_index]
    qpos, reward, alive = jax.device_get(episode(actor, jax.random.PRNGKey(0)))
    length = int(np.sum(alive))
    qpos, reward = qpos[:length], reward[:length]

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import mujoco
    from matplotlib.animation import FuncAnimation, PillowWriter

    data = mujoco.MjData(mj_model)
    frames = []
    camera = 0 if mj_model.ncam > 0 else -1
    for q in qpos:
        data.qpos[:] = q
        mujoco.mj_forward(mj_model, data)
        renderer.update_scene(data, camera=camera)
        frames.append(renderer.render().copy())
    fig, (left, right) = plt.subplots(1, 2, figsize=(8, 3.2))
    image = left.imshow(frames[0])
    left.axis("off")
    right.plot(np.arange(1, length + 1), reward, lw=1)
    right.axhline(0.0, color="k", lw=0.5)
    marker, = right.plot([1], [reward[0]], "ro")
    right.set_xlabel("step")
    right.set_ylabel("online robustness (classical)")
    fig.suptitle(f"{config.env}, policy trained with {semantics}")
    fig.tight_layout()

    def draw(i):
        image.set_data(frames[i])
        marker.set_data([i + 1], [reward[i]])
        return image, marker

    out = out or os.path.join(run_dir, f"episode-{semantics}.gif")
    # Pillow writes the GIF by name: render to a temporary name, then move it into place
    # through the one atomic writer
    scratch = tempfile.mkdtemp(dir=os.path.dirname(os.path.abspath(out)))
    try:
        frames_path = os.path.join(scratch, "episode.gif")
        FuncAnimation(fig, draw, frames=length, blit=True).save(frames_path,
                                                                 writer=PillowWriter(fps=fps))
        plt.close(fig)
        with open(frames_path, "rb") as src, atomic_write(out, "wb") as fh:
            shutil.copyfileobj(src, fh)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return out
