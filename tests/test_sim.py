"""The simulation runner: tick count and timing, held commands reached, frame callbacks, divergence."""

import numpy as np
import pytest

from realm_sim.twin import Twin
from realm_sim.twin.sim import SimulationError, simulate


@pytest.fixture(scope="module")
def twin():
    return Twin()


def _held(twin, ticks, fraction):
    """Every channel held from tick 0 at q0 + fraction of the way to the bound it moves toward."""
    spec = twin.spec
    q0, lo, hi = spec.vector("q0"), spec.vector("q_min"), spec.vector("q_max")
    bound = np.where(hi - q0 >= q0 - lo, hi, lo)
    return np.tile(q0 + fraction * (bound - q0), (ticks, 1))


def test_runner_logs_one_row_per_tick_and_starts_at_home(twin):
    spec = twin.spec
    command = _held(twin, 451, 0.5)  # not a whole number of frames
    result = simulate(twin, command)
    assert result.ticks == 451 and result.servo_hz == spec.timing.servo_hz
    for array in (result.command, result.achieved, result.force):
        assert array.shape == (451, len(spec))
    np.testing.assert_allclose(result.time_s, np.arange(451) / spec.timing.servo_hz)
    np.testing.assert_array_equal(result.command, command)
    np.testing.assert_allclose(result.achieved[0], spec.vector("q0"), atol=1e-9)  # read before tick 0 acts
    # Physics ran steps_per_tick steps per tick.
    assert twin.data.time == pytest.approx(451 / spec.timing.servo_hz)


def test_held_commands_are_reached_and_held(twin):
    spec = twin.spec
    span = spec.vector("q_max") - spec.vector("q_min")
    ticks = int(1.0 * spec.timing.servo_hz)
    for fraction in (0.8, -0.8):  # toward each channel's far bound, then past q0 the other way
        command = _held(twin, ticks, fraction)
        command = np.clip(command, spec.vector("q_min"), spec.vector("q_max"))
        result = simulate(twin, command)
        settled = result.achieved[int(0.5 * spec.timing.servo_hz):]  # from 0.5 s on
        error = np.abs(settled - command[0]).max(axis=0) / span
        worst = int(np.argmax(error))
        assert error[worst] < 0.02, f"{spec.names[worst]} off by {error[worst]:.1%} of its span"
        assert np.all(np.isfinite(result.force)) and np.abs(result.force).max() > 0


def test_frame_callback_sees_the_state_at_each_frame_time(twin):
    spec = twin.spec
    times = []
    result = simulate(twin, _held(twin, 95, 0.3), on_frame=lambda k: times.append((k, twin.data.time)))
    assert [k for k, _ in times] == list(range(10))  # ceil(95 / 10)
    np.testing.assert_allclose([t for _, t in times], np.arange(10) / spec.timing.fps, atol=1e-12)
    assert result.ticks == 95
    frames = []
    simulate(twin, _held(twin, 60, 0.3), on_frame=frames.append, ticks_per_frame=5)
    assert frames == list(range(12))


def test_whole_log_maps_agree_with_the_per_tick_methods(twin):
    """The runner maps whole logs (ctrl_for, channels_from_qpos/force); they must match the per-tick API."""
    rng = np.random.default_rng(0)
    for _ in range(5):
        twin.data.qpos[:] = rng.uniform(-0.05, 0.05, twin.model.nq)
        twin.data.actuator_force[:] = rng.normal(size=twin.model.nu)
        np.testing.assert_allclose(twin.channels_from_qpos(twin.data.qpos[None])[0], twin.achieved(), rtol=1e-12)
        np.testing.assert_allclose(twin.channels_from_force(twin.data.actuator_force[None])[0],
                                   twin.actuator_force())
        u = rng.uniform(twin.spec.vector("q_min"), twin.spec.vector("q_max"))
        twin.set_command(u)
        np.testing.assert_allclose(twin.ctrl_for(u[None])[0], twin.data.ctrl)
    twin.reset()


def test_divergence_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT into the working directory
    unstable = Twin()
    actuator = unstable.model.actuator("neck_pitch").id
    unstable.model.actuator_forcelimited[actuator] = 0
    unstable.model.actuator_gainprm[actuator, 0] = 1e13
    unstable.model.actuator_biasprm[actuator, 1] = -1e13
    command = _held(unstable, 300, 0.5)
    with pytest.raises(SimulationError, match=r"MuJoCo warning BADQACC .* in ticks 0-10 \(t = 0.0000-0.0333 s\)"):
        simulate(unstable, command)


def test_bad_command_array_is_refused(twin):
    with pytest.raises(ValueError, match="ticks x 21"):
        simulate(twin, np.zeros((10, 20)))
    command = _held(twin, 10, 0.0)
    command[3, 2] = np.nan
    with pytest.raises(ValueError, match="tick 3, channel brow_inner_left is not finite"):
        simulate(twin, command)

