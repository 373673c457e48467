"""Model tests in the style of mujoco_menagerie: load, random controls, step responses, spec agreement."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from realm_sim import constants
from realm_sim.errors import InputError
from realm_sim.spec import load_spec
from realm_sim.twin import Twin

SPEC = load_spec()
CHANNELS = SPEC.names


@pytest.fixture(scope="module")
def twin():
    return Twin(SPEC)


@pytest.mark.parametrize("path", [constants.ROBOT_XML, constants.SCENE_XML, constants.PRIMITIVE_ROBOT_XML,
                                  constants.PRIMITIVE_SCENE_XML])
def test_model_loads(path):
    model = mujoco.MjModel.from_xml_path(str(path))
    assert model.nu == sum(len(c.actuators) for c in SPEC.channels)
    assert model.opt.gravity[2] < 0


@pytest.mark.parametrize("scene", constants.FACE_SCENES.values(), ids=constants.FACE_SCENES.keys())
def test_scene_has_cameras_and_home_key(scene):
    model = mujoco.MjModel.from_xml_path(str(scene))
    assert {model.camera(i).name for i in range(model.ncam)} >= {"front", "three_quarter", "side"}
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home") >= 0


def test_timestep_from_spec(twin):
    assert twin.model.opt.timestep == pytest.approx(1.0 / SPEC.timing.physics_hz)


@pytest.mark.parametrize("face", constants.FACE_SCENES)
def test_random_controls_no_warning_no_nan(twin, face):
    """5 s of random controls inside ctrlrange (new sample every 50 ms) stay stable, for both faces."""
    twin = twin if face == "skin" else Twin(SPEC, constants.FACE_SCENES[face])
    rng = np.random.default_rng(0)
    model, data = twin.model, twin.data
    twin.reset()
    lo, hi = model.actuator_ctrlrange.T
    steps_per_sample = round(0.05 / model.opt.timestep)
    for _ in range(round(5.0 / 0.05)):
        data.ctrl[:] = rng.uniform(lo, hi)
        twin.step(steps_per_sample)
        assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()
    assert twin.warnings() == {}
    twin.check_warnings()


@pytest.mark.parametrize("name", CHANNELS)
def test_step_response_reaches_and_holds(twin, name):
    """Driven alone to q_min, q_max, then q0: within 2% of span in 0.5 s, and held for 0.5 s more."""
    k, channel = SPEC.index(name), SPEC[name]
    steps = round(0.5 * SPEC.timing.physics_hz)
    twin.reset()
    for target in (channel.q_min, channel.q_max, channel.q0):
        u = SPEC.vector("q0")
        u[k] = target
        twin.set_command(u)
        twin.step(steps)
        assert abs(twin.achieved()[k] - target) <= 0.02 * channel.span, f"{name} -> {target}: not reached"
        worst = 0.0
        for _ in range(10):
            twin.step(steps // 10)
            worst = max(worst, abs(twin.achieved()[k] - target))
        assert worst <= 0.02 * channel.span, f"{name} at {target}: sags {worst / channel.span:.1%} of span"
    assert twin.warnings() == {}


def _track(twin, channel: int, command: np.ndarray) -> np.ndarray:
    """From reset, one physics step per command value on `channel` (the rest at neutral): the achieved series."""
    q0 = SPEC.vector("q0")
    twin.reset()
    achieved = []
    for value in command:
        u = q0.copy()
        u[channel] = value
        twin.set_command(u)
        twin.step(1)
        achieved.append(twin.achieved()[channel])
    return np.array(achieved)


def test_blink_and_nod_are_tracked(twin):
    """A 290 ms blink keeps >= 85% of its lid travel; a 2 Hz, 0.15 rad nod lags < 50 ms."""
    dt = 1.0 / SPEC.timing.physics_hz
    lid, pitch = SPEC.index("eyelid_upper_left"), SPEC.index("head_pitch")
    q0 = SPEC.vector("q0")
    t = np.arange(0, 0.6, dt)
    closing = np.where(t < 0.29, 0.5 - 0.5 * np.cos(2 * np.pi * t / 0.29), 0.0)  # 0 -> 1 -> 0
    lid_cmd = q0[lid] - closing * (q0[lid] - SPEC["eyelid_upper_left"].q_min)
    achieved = _track(twin, lid, lid_cmd)
    travel = q0[lid] - min(achieved)
    assert travel >= 0.85 * (q0[lid] - lid_cmd.min())

    t = np.arange(0, 2.0, dt)
    nod = 0.15 * np.sin(2 * np.pi * 2.0 * t)
    achieved = _track(twin, pitch, nod)
    half = len(t) // 2  # skip the start-up transient
    lags = np.arange(0, round(0.1 / dt))
    errors = [np.abs(achieved[half:] - np.roll(nod, lag)[half:]).mean() for lag in lags]
    assert lags[int(np.argmin(errors))] * dt < 0.050
    assert twin.warnings() == {}


def test_spec_and_mjcf_agree(twin):
    model = twin.model
    for channel in SPEC.channels:
        lo, hi = sorted(channel.to_joint([channel.q_min, channel.q_max]))
        for name in channel.actuators:
            a = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
            assert a >= 0, f"{channel.name}: actuator {name} missing"
            np.testing.assert_allclose(model.actuator_ctrlrange[a], [lo, hi], rtol=0, atol=1e-12)
            joint = model.actuator_trnid[a, 0]
            key_q = model.key_qpos[0, model.jnt_qposadr[joint]]
            assert channel.from_joint(key_q) == pytest.approx(channel.q0, abs=1e-9)
    assert model.nu == sum(len(c.actuators) for c in SPEC.channels)
    twin.reset()
    np.testing.assert_allclose(twin.achieved(), SPEC.vector("q0"), atol=1e-9)


def test_command_round_trip_and_force_shapes(twin):
    rng = np.random.default_rng(1)
    u = rng.uniform(SPEC.vector("q_min"), SPEC.vector("q_max"))
    twin.reset()
    twin.set_command(u)
    gaze = SPEC["gaze_yaw"]
    for name in gaze.actuators:
        a = mujoco.mj_name2id(twin.model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
        assert twin.data.ctrl[a] == pytest.approx(gaze.to_joint(u[SPEC.index("gaze_yaw")]))
    twin.step(600)
    span = SPEC.vector("q_max") - SPEC.vector("q_min")
    assert np.all(np.abs(twin.achieved() - u) <= 0.02 * span)
    force, limit = twin.actuator_force(), twin.force_limit()
    assert force.shape == limit.shape == (len(SPEC),)
    assert np.all(np.abs(force) <= limit + 1e-9) and np.all(limit > 0)


def test_spec_gains_override_mjcf():
    spec = SPEC.with_channel("jaw_pitch", kp=50.0, kv=0.7, forcerange=(-1.5, 2.0))
    model = Twin(spec).model
    a = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "jaw_pitch")
    assert model.actuator_gainprm[a, 0] == 50.0
    np.testing.assert_allclose(model.actuator_biasprm[a, :3], [0.0, -50.0, -0.7])
    np.testing.assert_allclose(model.actuator_forcerange[a], [-1.5, 2.0])


def test_twin_refuses_unknown_actuator():
    spec = SPEC.with_channel("nose_wrinkle", actuators=("nose_twitch",))
    with pytest.raises(InputError, match="nose_wrinkle.*nose_twitch"):
        Twin(spec)


def test_twin_refuses_range_mismatch():
    spec = SPEC.with_channel("head_yaw", q_max=0.7)
    with pytest.raises(InputError, match="head_yaw"):
        Twin(spec)


def test_unstable_gains_are_reported():
    spec = SPEC.with_channel("eyelid_upper_left", kp=1e6, kv=0.0, forcerange=(-1e6, 1e6))
    twin = Twin(spec)
    u = SPEC.vector("q0")
    u[SPEC.index("eyelid_upper_left")] = -1.0
    twin.set_command(u)
    twin.step(600)
    with pytest.raises(InputError, match="MuJoCo warning"):
        twin.check_warnings()
