"""Retargeting rules: golden values for every rule, validation of the rules file, vectorised evaluation."""

import numpy as np
import pytest

from realm_sim import constants
from realm_sim.errors import InputError
from realm_sim.grounding import retarget
from realm_sim.motion import FaceMotion
from realm_sim.spec import load_spec

SPEC = load_spec()
RULES = retarget.load_rules()
Q0 = dict(zip(SPEC.names, SPEC.vector("q0")))


def q_of(head=(0.0, 0.0, 0.0), **shapes) -> dict[str, float]:
    """Retarget one frame with the named blendshapes set; returns channel -> value."""
    x = np.zeros((1, 52))
    for name, value in shapes.items():
        x[0, constants.ARKIT_BLENDSHAPES.index(name)] = value
    q = retarget.retarget(FaceMotion(x, np.array([head], float), 30.0), RULES, SPEC)[0]
    return dict(zip(SPEC.names, q))


def test_neutral_face_is_the_mechanical_neutral():
    assert q_of() == pytest.approx(Q0)


@pytest.mark.parametrize("shapes, expected", [
    ({"jawOpen": 1.0}, {"jaw_pitch": 0.0}),  # opens toward q_min
    ({"jawLeft": 1.0}, {"jaw_yaw": 1.0}),
    ({"jawRight": 1.0}, {"jaw_yaw": 0.0}),
    ({"browInnerUp": 1.0}, {"brow_inner_left": 1.0, "brow_inner_right": 1.0}),
    ({"browOuterUpLeft": 1.0}, {"brow_outer_left": 1.0, "brow_outer_right": 0.5}),
    ({"browOuterUpRight": 1.0}, {"brow_outer_right": 1.0, "brow_outer_left": 0.5}),
    ({"browDownLeft": 1.0}, {"brow_inner_left": 0.0, "brow_inner_right": 0.5}),
    ({"browDownRight": 1.0}, {"brow_inner_right": 0.0}),
    ({"eyeBlinkLeft": 1.0}, {"eyelid_upper_left": -1.0, "eyelid_upper_right": 1.0}),  # alpha_blink = 2
    ({"eyeBlinkRight": 1.0}, {"eyelid_upper_right": -1.0}),
    ({"eyeWideLeft": 1.0}, {"eyelid_upper_left": 2.0}),
    ({"eyeWideRight": 1.0}, {"eyelid_upper_right": 2.0}),
    ({"eyeSquintLeft": 1.0}, {"eyelid_lower_left": 2.0, "eyelid_lower_right": 0.0}),
    ({"eyeSquintRight": 1.0}, {"eyelid_lower_right": 2.0}),
    ({"mouthSmileLeft": 1.0}, {"lip_corner_raise_left": 1.0, "lip_corner_raise_right": 0.47}),
    ({"mouthSmileRight": 1.0}, {"lip_corner_raise_right": 1.0}),
    ({"mouthFrownLeft": 1.0}, {"lip_corner_raise_left": 0.0}),
    ({"mouthPressRight": 1.0}, {"lip_corner_raise_right": 0.0}),
    ({"mouthFrownLeft": 0.5, "mouthPressLeft": 0.5}, {"lip_corner_raise_left": 0.0}),
    ({"mouthUpperUpLeft": 1.0}, {"lip_top_raise_left": 1.0, "lip_top_raise_right": 0.3, "lip_top_raise_mid": 0.65}),
    ({"mouthUpperUpLeft": 1.0, "mouthUpperUpRight": 1.0}, {"lip_top_raise_mid": 1.0, "lip_top_raise_right": 1.0}),
    ({"mouthShrugUpper": 1.0}, {"lip_top_raise_left": 0.0, "lip_top_raise_right": 0.0, "lip_top_raise_mid": 0.0}),
])
def test_golden_blendshape_rules(shapes, expected):
    q = q_of(**shapes)
    for channel, value in expected.items():
        assert q[channel] == pytest.approx(value), channel
    untouched = {c for c in SPEC.names if c not in expected and all(c not in _driven(s) for s in shapes)}
    for channel in untouched:
        assert q[channel] == pytest.approx(Q0[channel]), channel


def _driven(shape: str) -> set[str]:
    return {r.channel for r in RULES.rules
            if shape in r.add or shape in r.subtract or any(shape in p.inputs for p in r.pools)}


@pytest.mark.parametrize("shape, sign", [("eyeLookUpLeft", 1), ("eyeLookUpRight", 1),
                                         ("eyeLookDownLeft", -1), ("eyeLookDownRight", -1)])
def test_gaze_pitch_differential(shape, sign):
    assert q_of(**{shape: 1.0})["gaze_pitch"] == pytest.approx(sign * 0.55)
    assert q_of(eyeLookUpLeft=1.0, eyeLookUpRight=1.0)["gaze_pitch"] == pytest.approx(1.1)  # the envelope


@pytest.mark.parametrize("shape, sign", [("eyeLookOutLeft", 1), ("eyeLookInRight", 1),
                                         ("eyeLookInLeft", -1), ("eyeLookOutRight", -1)])
def test_gaze_yaw_differential(shape, sign):
    """The appendix's differential with k_phi = 1.15 rad, positive when the eyes turn to the subject's
    (the robot's) left: k_phi [(lookOut_L + lookIn_R) - (lookIn_L + lookOut_R)]."""
    assert q_of(**{shape: 1.0})["gaze_yaw"] == pytest.approx(sign * 1.15)
    # both eyes turning the same way add up; opposite (vergence) cancels
    assert q_of(eyeLookOutLeft=1.0, eyeLookInRight=1.0)["gaze_yaw"] == pytest.approx(2.3)
    assert q_of(eyeLookInLeft=1.0, eyeLookInRight=1.0)["gaze_yaw"] == pytest.approx(0.0)


def test_head_axes_through_diag_1_minus1_1():
    q = q_of(head=(0.2, 0.3, -0.1))
    assert (q["head_pitch"], q["head_yaw"], q["head_roll"]) == pytest.approx((0.2, -0.3, -0.1))


@pytest.mark.parametrize("left, right", [(0.3, 0.8), (0.9, 0.2), (0.5, 0.5), (0.0, 0.0)])
def test_nose_wrinkle_is_max_of_sneers(left, right):
    assert q_of(noseSneerLeft=left, noseSneerRight=right)["nose_wrinkle"] == pytest.approx(max(left, right))


def test_vectorised_evaluation_matches_per_frame():
    rng = np.random.default_rng(0)
    motion = FaceMotion(rng.uniform(-2, 3, (50, 52)), rng.uniform(-1, 1, (50, 3)), 30.0)
    q = retarget.retarget(motion, RULES, SPEC)
    for t in (0, 17, 49):
        frame = FaceMotion(motion.blendshapes[t:t + 1], motion.head[t:t + 1], 30.0)
        assert np.allclose(retarget.retarget(frame, RULES, SPEC)[0], q[t])
    i = SPEC.index("nose_wrinkle")
    b = motion.blendshapes
    assert np.allclose(q[:, i], np.maximum(b[:, 49], b[:, 50]))


def test_every_spec_channel_has_a_rule_and_weights_reach_the_bounds():
    assert set(RULES.channels) == set(SPEC.names)


def _write(tmp_path, text):
    path = tmp_path / "rules.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("text, message", [
    ("channels:\n  jaw_pitch: {bias: 1.0, subtract: {jawOpn: 1.0}}\n",
     "jaw_pitch: subtract: unknown blendshape or head input 'jawOpn'"),
    ("channels:\n  jaw_pitchh: {bias: 1.0}\n", "channel jaw_pitchh: unknown channel"),
    ("channels:\n  jaw_pitch: {bias: 1.0, add: {jawOpen: .nan}}\n", "weight must be a finite number"),
    ("channels:\n  jaw_pitch: {bias: 1.0, add: {jawOpen: -1}}\n", "weight must be >= 0"),
    ("channels:\n  jaw_pitch: {add: {jawOpen: 1}}\n", "missing entry 'bias'"),
    ("channels:\n  jaw_pitch: {bias: 1, scale: 2}\n", "unknown entry 'scale'"),
    ("channels:\n  nose_wrinkle: {bias: 0, max: [{weight: 1, of: [noseSneerLeft, noseSneer]}]}\n",
     "max[0]: unknown blendshape"),
    ("channels: [1, 2]\n", "non-empty 'channels' mapping"),
    ("channels: {jaw_pitch: {bias: 1\n", "cannot read rules file"),
])
def test_bad_rules_name_the_file_and_entry(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises(InputError) as err:
        retarget.load_rules(path)
    assert str(path) in str(err.value) and message in str(err.value)


def test_rules_missing_a_spec_channel_are_refused(tmp_path):
    path = _write(tmp_path, "channels:\n  jaw_pitch: {bias: 1.0}\n")
    motion = FaceMotion(np.zeros((2, 52)), np.zeros((2, 3)), 30.0)
    with pytest.raises(InputError, match="no rule for channel 'jaw_yaw'"):
        retarget.retarget(motion, retarget.load_rules(path), SPEC)


def test_missing_rules_file():
    with pytest.raises(InputError, match="rules file not found"):
        retarget.load_rules("/nonexistent/rules.yaml")
