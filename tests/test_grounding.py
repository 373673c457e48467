"""The whole grounding path: ground() composes retarget, smoothing, calibration, clamp and Ruckig."""

import numpy as np
import pytest

from realm_sim import grounding
from realm_sim.errors import InputError
from realm_sim.grounding import retarget, smoothing
from realm_sim.motion import FaceMotion
from realm_sim.spec import load_spec

SPEC = load_spec()
Q_MIN, Q_MAX, Q0 = SPEC.vector("q_min"), SPEC.vector("q_max"), SPEC.vector("q0")


def smile_motion(frames=60, fps=30.0, rest=0.1):
    x = np.full((frames, 52), rest)
    x[2 * frames // 3:, 23:25] = 0.8  # mouthSmileLeft/Right, after the default 1 s reference
    return FaceMotion(x, np.zeros((frames, 3)), fps)


def test_shapes_rates_and_target_definition():
    motion = smile_motion()
    g = grounding.ground(motion, SPEC)
    assert g.rate_hz == 300.0 and g.fps == 30.0 and g.ticks_per_frame == 10
    assert g.target.shape == g.command.shape == (600, len(SPEC))
    assert g.saturated.shape == (60, len(SPEC)) and g.saturated.dtype == bool
    rules = retarget.load_rules()
    q_s, _, _ = smoothing.smooth(retarget.retarget(motion, rules, SPEC), 30.0)
    u = Q0 + q_s - q_s[:30].mean(axis=0)
    assert np.allclose(g.target[::10], np.clip(u, Q_MIN, Q_MAX))  # the frame's own state at its first tick
    # between frames the target moves continuously: no tick steps further than the frames around it
    step = np.abs(np.diff(g.target, axis=0)).reshape(-1)
    assert step.max() <= np.abs(np.diff(np.clip(u, Q_MIN, Q_MAX), axis=0)).max()


def test_calibration_removes_the_subjects_resting_face():
    g = grounding.ground(smile_motion(rest=0.3), SPEC)
    assert np.allclose(g.target[:100], Q0, atol=1e-9)
    assert np.allclose(g.command[:100], Q0, atol=1e-9)
    i = SPEC.index("lip_corner_raise_left")
    assert g.command[-1, i] == pytest.approx(0.47 + 0.53 * 0.5, abs=1e-3)  # 0.8 - 0.3 of the smile travel


def test_neutral_clip_and_neutral_frames():
    motion = smile_motion(rest=0.0)
    neutral_x = np.zeros((20, 52))
    neutral_x[:, 23:25] = 0.2  # the subject's resting smile
    neutral = FaceMotion(neutral_x, np.zeros((20, 3)), 30.0)
    i = SPEC.index("lip_corner_raise_left")
    with_clip = grounding.ground(motion, SPEC, neutral=neutral)
    assert with_clip.target[0, i] == pytest.approx(0.47 - 0.53 * 0.2)
    all_frames = grounding.ground(motion, SPEC, neutral_frames=60)
    assert all_frames.target[0, i] == pytest.approx(0.47 - 0.53 * 0.8 / 3, abs=1e-3)


def test_saturation_flags_the_frames_the_clamp_changed():
    x = np.zeros((60, 52))
    x[40:, 17] = 5.0  # jawOpen far past 1 after the 1 s reference: the jaw target hits q_min = 0
    g = grounding.ground(FaceMotion(x, np.zeros((60, 3)), 30.0), SPEC)
    j = SPEC.index("jaw_pitch")
    assert g.saturated[40:, j].all() and not g.saturated[:37, j].any()
    assert not np.delete(g.saturated, j, axis=1).any()
    assert g.command[:, j].min() >= 0.0


def test_excess_marks_the_frames_the_clamp_changed():
    """The clamped amounts the summary warns by, and grounding's own clamp mask, mark the same frames."""
    rng = np.random.default_rng(0)
    frames = 120
    blend = np.clip(np.cumsum(rng.normal(0, 0.08, (frames, 52)), axis=0), 0, 1)  # wanders into both bounds
    head = np.cumsum(rng.normal(0, 0.05, (frames, 3)), axis=0)
    spec = load_spec()
    grounded = grounding.ground(FaceMotion(expression=blend, pose=head, fps=30.0), spec)
    span = spec.vector("q_max") - spec.vector("q_min")
    assert grounded.excess.shape == grounded.saturated.shape and grounded.saturated.any()
    np.testing.assert_array_equal(grounded.excess > 1e-9 * span, grounded.saturated)


def test_sixty_fps_motion_gets_five_ticks_per_frame():
    g = grounding.ground(smile_motion(frames=30, fps=60.0), SPEC)
    assert g.ticks_per_frame == 5 and g.command.shape[0] == 150


def test_bad_input():
    x = np.zeros((10, 52))
    x[4, 3] = np.nan
    with pytest.raises(InputError, match="frame 4, expression column 'eyeLookOutLeft'"):
        grounding.ground(FaceMotion(x, np.zeros((10, 3)), 30.0), SPEC)
    with pytest.raises(InputError, match="not a whole multiple"):
        grounding.ground(smile_motion(fps=24.0), SPEC)
    with pytest.raises(InputError, match="robot preset"):
        grounding.ground(FaceMotion(np.zeros((10, 64)), np.zeros((10, 6)), 30.0,
                                    names=tuple(f"exp{i}" for i in range(64))), SPEC)
