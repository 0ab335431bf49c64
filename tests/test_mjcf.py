"""envs.mjcf: an env from any MJCF file. Its physics, signals and observations are checked
against MuJoCo's C engine and gymnasium's own envs (independent references), and every bad
input is one line, exit 2, before anything is compiled or written."""

import os
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs import mjcf

ROOT = pathlib.Path(__file__).resolve().parents[1]
CARTPOLE = str(ROOT / "examples" / "robots" / "cartpole.xml")

# a free-floating box with two hinged arms, a range sensor-free, actuated by two motors of
# ctrlrange [0, 2] and [-3, 1]
FLOATING = """
<mujoco model="floater">
  <option timestep="0.005"/>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <body name="trunk" pos="0 0 0.5">
      <freejoint name="root"/>
      <geom type="box" size="0.2 0.1 0.05" mass="2"/>
      <site name="imu"/>
      <body name="arm" pos="0.2 0 0">
        <joint name="shoulder" type="hinge" axis="0 1 0" range="-1 1"/>
        <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.03"/>
      </body>
      <body name="arm2" pos="-0.2 0 0">
        <joint name="elbow" type="hinge" axis="0 1 0" range="-1 1"/>
        <geom type="capsule" fromto="0 0 0 -0.2 0 0" size="0.03"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="m1" joint="shoulder" ctrllimited="true" ctrlrange="0 2"/>
    <motor name="m2" joint="elbow" ctrllimited="true" ctrlrange="-3 1"/>
  </actuator>
  <sensor>
    <gyro name="gyro" site="imu"/>
    <jointpos name="shoulder_angle" joint="shoulder"/>
    <framequat name="orientation" objtype="site" objname="imu"/>
  </sensor>
  <keyframe>
    <key name="tilted" qpos="0 0 0.6 0.9950042 0 0.0998334 0 0.3 -0.2"/>
  </keyframe>
</mujoco>
"""


@pytest.fixture(scope="module")
def floating(tmp_path_factory):
    path = tmp_path_factory.mktemp("robots") / "floater.xml"
    path.write_text(FLOATING)
    return str(path)


def test_signal_names_follow_the_file(floating):
    robot = mjcf.load_robot(floating)
    names = robot.signal_names
    assert names[:10] == ("x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw", "u")
    for name in ("gyro_x", "gyro_y", "gyro_z", "shoulder_angle", "orientation_w",
                 "orientation_z", "shoulder", "shoulder_vel", "elbow", "elbow_vel",
                 "trunk_x", "trunk_vz", "arm2_y"):
        assert name in names, name
    assert "root" not in names   # a free joint's signals are the base's
    units = {s.name: s.unit for s in robot.signals}
    assert units["gyro_x"] == "rad/s" and units["shoulder_angle"] == "rad"
    assert units["trunk_vz"] == "m/s" and units["z"] == "m"
    # the free base's x and y are not observed; everything else is, then qvel, then sensors
    m = robot.mj_model
    assert list(robot.observed_qpos) == list(range(2, m.nq))
    assert sum(size for _, size in robot.observation_layout) == (m.nq - 2) + m.nv + 3 + 1 + 4


def test_a_name_taken_twice_keeps_the_first_and_says_so(tmp_path):
    # a joint named like a body's signal: the sensor and joint come before the body
    path = tmp_path / "clash.xml"
    path.write_text(FLOATING.replace('"elbow"', '"arm_x"'))
    robot = mjcf.load_robot(str(path))
    meanings = {s.name: s.meaning for s in robot.signals}
    assert meanings["arm_x"] == "hinge joint 'arm_x' position"
    assert any(name == "arm_x" and "body 'arm'" in why for name, why in robot.left_out)


def _mujoco_c_steps(model, qpos, qvel, ctrl, steps):
    """The reference: MuJoCo's C engine, ``steps`` physics steps at a fixed ctrl, its data
    as ``mj_step`` leaves it (qpos and qvel integrated; body poses and sensors of the last
    step's start, MuJoCo's convention, which MJX and gymnasium share)."""
    import mujoco

    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:], data.ctrl[:] = qpos, qvel, ctrl
    mujoco.mj_forward(model, data)
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return data


def test_physics_signals_and_action_scaling_match_mujoco_c(floating):
    robot = mjcf.load_robot(floating)
    env = envs.make(floating, semantics="classical", spec="always[0,5](z > 0.1)",
                    frame_skip=3)
    assert env.dt == pytest.approx(0.015)
    state = jax.jit(env.reset)(jax.random.PRNGKey(3))
    action = jnp.array([0.5, -1.0])
    nxt = jax.jit(env.step)(state, action)
    ps = state.pipeline_state
    # [-1, 1] onto each ctrlrange: 0.5 in [0, 2] is 1.5, -1 in [-3, 1] is -3
    ref = _mujoco_c_steps(robot.mj_model, np.asarray(ps.qpos), np.asarray(ps.qvel),
                          [1.5, -3.0], 3)
    got = nxt.pipeline_state
    np.testing.assert_allclose(got.qpos, ref.qpos, atol=2e-4)
    np.testing.assert_allclose(got.qvel, ref.qvel, atol=2e-3)
    signals = {k: float(v) for k, v in nxt.info["signals"].items()}
    np.testing.assert_allclose([signals["gyro_x"], signals["gyro_y"], signals["gyro_z"]],
                               ref.sensordata[:3], atol=2e-3)
    assert signals["shoulder_angle"] == pytest.approx(ref.sensordata[3], abs=2e-4)
    assert signals["shoulder"] == pytest.approx(ref.qpos[7], abs=2e-4)
    assert signals["elbow_vel"] == pytest.approx(ref.qvel[7], abs=2e-3)
    arm = 2   # body ids: world 0, trunk 1, arm 2
    np.testing.assert_allclose([signals["arm_x"], signals["arm_y"], signals["arm_z"]],
                               ref.xpos[arm], atol=2e-4)
    assert signals["z"] == pytest.approx(ref.xpos[1, 2], abs=2e-4)
    # the base's velocity is the world-frame linear velocity at the body's origin
    import mujoco

    vel = np.zeros(6)
    mujoco.mj_objectVelocity(robot.mj_model, ref, mujoco.mjtObj.mjOBJ_BODY, 1, vel, 0)
    assert signals["vx"] == pytest.approx(vel[3], abs=2e-3)
    assert signals["u"] == pytest.approx(np.sqrt((0.25 + 1.0) / 2), abs=1e-6)
    # the observation: qpos without x and y, qvel, sensordata
    expected = np.concatenate([ref.qpos[2:], ref.qvel, ref.sensordata])
    np.testing.assert_allclose(nxt.obs, expected, atol=2e-3)


def test_euler_angles_of_a_keyframe(floating):
    """The keyframe tilts the trunk by 0.2 rad about y: pitch 0.2, roll and yaw 0; the
    episode starts there (zero noise) and ``roll/pitch/yaw`` read it."""
    env = envs.make(floating, semantics="classical", spec="always[0,5](z > 0.1)",
                    keyframe="tilted", reset_noise_scale=0.0)
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    signals = {k: float(v) for k, v in state.info["signals"].items()}
    assert signals["pitch"] == pytest.approx(0.2, abs=1e-5)
    assert signals["roll"] == pytest.approx(0.0, abs=1e-6)
    assert signals["yaw"] == pytest.approx(0.0, abs=1e-6)
    assert signals["z"] == pytest.approx(0.6, abs=1e-6)
    assert signals["shoulder"] == pytest.approx(0.3, abs=1e-6)


def test_reset_noise_spares_the_quaternion(floating):
    robot = mjcf.load_robot(floating)
    env = envs.make(floating, semantics="classical", spec="always[0,5](z > 0.1)",
                    reset_noise_scale=0.1)
    qpos = np.stack([np.asarray(jax.jit(env.reset)(jax.random.PRNGKey(k)).pipeline_state.qpos)
                     for k in range(4)])
    np.testing.assert_array_equal(qpos[:, 3:7], np.tile(robot.mj_model.qpos0[3:7], (4, 1)))
    spread = np.abs(qpos - robot.mj_model.qpos0)
    assert spread[:, [0, 1, 2, 7, 8]].max() <= 0.1 and spread[:, [0, 1, 2, 7, 8]].max() > 0.01


def test_gym_hopper_is_gymnasiums_own_model():
    """gym:hopper reads gymnasium's hopper.xml: its observation is Hopper-v5's (gym clips
    qvel to +-10; unclipped here, equal in this state), its health check is Hopper-v5's
    is_healthy, and the paper's spec reads the file's signals."""
    import gymnasium

    env = envs.make("gym:hopper", semantics="classical")
    assert env.action_size == 3 and env.dt == pytest.approx(0.008)
    gym_env = gymnasium.make("Hopper-v5").unwrapped
    gym_env.reset(seed=0)
    state = jax.jit(env.reset)(jax.random.PRNGKey(1))
    qpos, qvel = (np.asarray(state.pipeline_state.qpos, np.float64),
                  np.asarray(state.pipeline_state.qvel, np.float64))
    gym_env.set_state(qpos, qvel)
    np.testing.assert_allclose(state.obs, gym_env._get_obs(), atol=1e-6)
    step = jax.jit(env.step)
    for z, angle in ((1.25, 0.0), (0.6, 0.0), (1.25, 0.3)):
        q = qpos.copy()
        q[1], q[2] = z, angle
        ps = state.pipeline_state.replace(qpos=jnp.asarray(q, jnp.float32))
        nxt = step(state.replace(pipeline_state=ps), jnp.zeros(3))
        gym_env.set_state(np.asarray(nxt.pipeline_state.qpos, np.float64),
                          np.asarray(nxt.pipeline_state.qvel, np.float64))
        assert bool(nxt.done) == (not gym_env.is_healthy), (z, angle)
    signals = state.info["signals"]
    assert float(signals["z"]) == pytest.approx(qpos[1], abs=1e-6)
    assert float(signals["rooty"]) == pytest.approx(qpos[2], abs=1e-6)
    assert str(envs.default_formula("gym:hopper", spec_form="as-coded")).startswith(
        "(eventually[0,15] ((vx > 0.5) and")


def _cli(args, capsys):
    from agents.cli import main

    code = main(args)
    return code, capsys.readouterr().err


BAD_MODELS = {
    "unloadable": ("<mujoco>\n<worldbody>\n<body name='a'>\n<geom size='1' typo='x'/>\n"
                   "</body>\n</worldbody>\n</mujoco>\n",
                   ["MuJoCo cannot load it", "unrecognized attribute: 'typo'", "line 4"]),
    "no_actuators": ("<mujoco><worldbody><body><joint type='hinge'/><geom size='0.1'/></body>"
                     "</worldbody></mujoco>", ["the model has no actuators"]),
    "pgs": (FLOATING.replace('<option timestep="0.005"/>',
                             '<option timestep="0.005" solver="PGS"/>'),
            ["MJX cannot simulate this model", "PGS"]),
}


@pytest.mark.parametrize("case", sorted(BAD_MODELS))
def test_a_file_mujoco_or_mjx_refuses_is_one_line_before_anything(case, tmp_path, capsys):
    text, words = BAD_MODELS[case]
    path = tmp_path / f"{case}.xml"
    path.write_text(text)
    run = tmp_path / "run"
    code, err = _cli(["train", "--xml", str(path), "--spec", "always[0,5](z > 0)",
                      "--run-dir", str(run)], capsys)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("jaxstl train: error: "), err
    assert str(path) in err
    for w in words:
        assert w in err, err
    assert not run.exists()
    assert sorted(os.listdir(tmp_path)) == [path.name]


def test_a_spec_on_a_sensor_mjx_cannot_compute_names_it(tmp_path, capsys):
    path = tmp_path / "energy.xml"
    path.write_text(FLOATING.replace('<gyro name="gyro" site="imu"/>',
                                     '<gyro name="gyro" site="imu"/>\n'
                                     '    <distance name="gap" geom1="floor" body2="arm"/>'))
    robot = mjcf.load_robot(str(path))
    assert robot.dropped_sensors == (("gap", "geomdist", ("gap",)),)
    assert "gap" not in robot.signal_names and "gyro_x" in robot.signal_names
    run = tmp_path / "run"
    code, err = _cli(["train", "--xml", str(path), "--spec", "always[0,5](gap > 0.1)",
                      "--run-dir", str(run)], capsys)
    assert code == 2 and err.count("\n") == 1, err
    assert "sensor 'gap'" in err and "'geomdist' MJX cannot compute" in err, err
    assert not run.exists()
    # a spec that does not read it trains as usual: the env builds
    env = envs.make(str(path), semantics="classical", spec="always[0,5](z > 0.1)")
    assert env.observation_size == (robot.mj_model.nq - 2) + robot.mj_model.nv + 8


@pytest.mark.parametrize("args, words", [
    (["--spec", "always[0,5](height > 0.1)"],
     ["the spec reads 'height'", "its signals are: x, y, z, vx"]),
    (["--spec", "always[0,5](z > 0.1)", "--keyframe", "crouch"],
     ["no keyframe 'crouch'", "its keyframes: tilted"]),
    ([], ["defines no spec"]),
    (["--spec", "always[0,5](z > 0.1)", "--backend", "generalized"], ["backend='mjx' only"]),
])
def test_bad_specs_and_options_on_a_file_are_one_line(floating, tmp_path, capsys, args, words):
    run = tmp_path / "run"
    code, err = _cli(["train", "--xml", floating, *args, "--run-dir", str(run)], capsys)
    assert code == 2 and err.count("\n") == 1, err
    for w in words:
        assert w in err, err
    assert not run.exists()


def test_model_options_are_refused_on_a_benchmark(tmp_path, capsys):
    code, err = _cli(["train", "--env", "hopper", "--frame-skip", "2", "--run-dir",
                      str(tmp_path / "run")], capsys)
    assert code == 2 and "frame_skip" in err and "is an option of an MJCF env" in err, err


def test_envs_lists_a_files_signals_with_units(floating, capsys):
    from agents.cli import main

    assert main(["envs", "--xml", floating]) == 0
    out = capsys.readouterr().out
    assert "2 actions in [-1, 1]" in out and "keyframes:  tilted" in out
    assert "    gyro_x" in out and "rad/s" in out
    assert "observation (23)" in out
    assert main(["envs", "--xml", "gym:hopper"]) == 0
    out = capsys.readouterr().out
    assert "spec:       eventually[0,15](vx > 0.5) and always[0,20]((z > 0.7)" in out
    assert "4 per control step (control period 0.008 s)" in out
    assert main(["envs", "--xml", "gym:nope"]) == 2
    assert "unknown gym model 'gym:nope'; choose one of gym:hopper" in capsys.readouterr().err


def test_an_own_file_ends_training_episodes_at_a_violation_gyms_models_as_the_benchmark():
    from agents.config import config_from

    own = config_from("crossq", CARTPOLE)
    assert own.terminate_when_unsafe and own.spec_form == "as-written"
    # a spec without a safety part has nothing to watch
    assert not config_from("crossq", CARTPOLE, spec="eventually[0,5](x > 0.1)").terminate_when_unsafe
    assert config_from("crossq", CARTPOLE, terminate_when_unsafe=False).terminate_when_unsafe is False
    # gym's models take their benchmark's preset: Walker2d's health check, both as coded
    hopper, walker = config_from("crossq", "gym:hopper"), config_from("crossq", "gym:walker2d")
    assert (hopper.terminate_when_unhealthy, walker.terminate_when_unhealthy) == (False, True)
    assert hopper.spec_form == walker.spec_form == "as-coded"
    assert walker.total_steps == config_from("crossq", "walker2d").total_steps


def test_the_example_cartpole_learns_its_own_spec(tmp_path, capsys):
    """examples/robots/cartpole.xml, trained on the spec in the file with 30k env steps,
    three seeds in one run, satisfies it in at least 18 of 20 stochastic evaluation episodes
    of 1000 steps on at least one seed; the run directory names the file, and an evaluation
    reads it from there. One seed is not enough: which seeds learn depends on the CPU's
    float rounding (results/robots/cartpole-seeds: seeds 0, 1, 2 satisfied 0, 20 and 20 of
    20 on a 2-core AMD EPYC with AVX-512, where seed 0 had satisfied 100 of 100 on an AVX2
    one, results/robots/cartpole)."""
    import json

    from agents.cli import main

    run = tmp_path / "cartpole"
    assert main(["train", "--xml", CARTPOLE, "--steps", "30000", "--seeds", "3",
                 "--run-dir", str(run), "--no-progress"]) == 0
    config = json.loads((run / "config.json").read_text())
    assert config["env"] == CARTPOLE and config["terminate_when_unsafe"] is True
    assert main(["evaluate", str(run), "--episodes", "20"]) == 0
    summary = json.loads((run / "eval-last" / "evaluation.json").read_text())
    assert summary["spec"] == mjcf.load_robot(CARTPOLE).spec
    counts = [summary["results"][f"sss/seed{i}"]["SAT"]["count"] for i in range(3)]
    assert max(counts) >= 18, counts


def test_the_files_own_defaults_and_the_default_control_period(tmp_path, floating):
    """A file may carry its spec, safety part, frame skip and reset noise as custom
    entries; without them the control period is the fewest physics steps of >= 20 ms."""
    robot = mjcf.load_robot(floating)
    assert robot.frame_skip == 4 and robot.reset_noise_scale == 0.005   # 0.005 s steps
    assert robot.spec is None
    path = tmp_path / "own.xml"
    path.write_text(FLOATING.replace('<worldbody>', '''<custom>
    <text name="jaxstl_spec" data="eventually[0,10](vx &gt; 0.1) and always[0,5](z &gt; 0.2)"/>
    <text name="jaxstl_safety" data="always[0,5](z &gt; 0.3)"/>
    <numeric name="jaxstl_frame_skip" data="3"/>
    <numeric name="jaxstl_reset_noise" data="0.02"/>
  </custom>
  <worldbody>''', 1))
    own = mjcf.load_robot(str(path))
    assert (own.frame_skip, own.reset_noise_scale) == (3, 0.02)
    assert envs.spec_texts(str(path)) == ("eventually[0,10](vx > 0.1) and always[0,5](z > 0.2)",
                                          "always[0,5](z > 0.3)")
    env = envs.make(str(path), semantics="classical")
    assert env.dt == pytest.approx(0.015)
    assert str(env.safety_monitor.formula) == "(always[0,5] (z > 0.3))"
