"""The skinned face: the skin is bound to the actuated bodies and the actuators visibly deform it,
measured from the skin's own vertices projected into the front camera at 640x480."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from realm_sim import constants
from realm_sim.spec import load_spec
from realm_sim.twin import Twin
from realm_sim.twin.render import FaceRenderer

SPEC = load_spec()
MARKS = {name: np.array(ids) for name, ids in json.loads(constants.FACE_LANDMARKS.read_text()).items()}
BROWS = ("brow_inner_left", "brow_inner_right", "brow_outer_left", "brow_outer_right")


@pytest.fixture(scope="module")
def twin():
    return Twin(SPEC)


@pytest.fixture(scope="module")
def front(twin):
    with FaceRenderer(twin, "front", 640, 480) as r:
        yield r


def pixels(twin, front, **values):
    """Projected skin vertices (N x 2 px) with the named channels set and the rest at q0."""
    u = SPEC.vector("q0")
    for name, value in values.items():
        u[SPEC.index(name)] = value
    twin.settle(u, 0.5)
    return front.project(front.skin_points())


def row(px, mark):
    """Mean image row (px from the top) of a landmark's vertices."""
    return float(px[MARKS[mark], 1].mean())


def test_skin_is_large_and_bound_to_the_actuated_bodies(twin):
    model = twin.model
    assert model.nskin == 1 and model.skin_vertnum[0] >= 3000
    actuated = {int(model.jnt_bodyid[model.actuator_trnid[a, 0]]) for a in range(model.nu)}
    bones = set(model.skin_bonebodyid.tolist())
    assert len(bones & actuated) >= 10
    assert {"head", "jaw", "lip_corner_left", "eyelid_upper_left", "brow_inner_left", "nose_wrinkle"} <= \
        {model.body(b).name for b in bones}
    # Every vertex's weights sum to 1.
    total = np.zeros(model.skin_vertnum[0])
    np.add.at(total, model.skin_bonevertid, model.skin_bonevertweight)
    np.testing.assert_allclose(total, 1.0, atol=1e-4)


def test_skin_rests_where_the_file_puts_it(twin, front):
    twin.reset()
    np.testing.assert_allclose(front.skin_points(), twin.model.skin_vert.reshape(-1, 3), atol=1e-6)


def test_smile_lifts_the_mouth_corners(twin, front):
    neutral = pixels(twin, front)
    smile = pixels(twin, front, lip_corner_raise_left=SPEC["lip_corner_raise_left"].q_max,
                   lip_corner_raise_right=SPEC["lip_corner_raise_right"].q_max)
    for side in ("left", "right"):
        assert row(neutral, f"mouth_corner_{side}") - row(smile, f"mouth_corner_{side}") >= 8.0


def test_jaw_opening_parts_the_lips(twin, front):
    closed = pixels(twin, front)
    opened = pixels(twin, front, jaw_pitch=SPEC["jaw_pitch"].q_min)
    gap_closed = row(closed, "lower_lip_margin") - row(closed, "upper_lip_margin")
    gap_open = row(opened, "lower_lip_margin") - row(opened, "upper_lip_margin")
    assert gap_open - gap_closed >= 15.0 and gap_open >= 15.0


def test_brows_raise_the_skin(twin, front):
    neutral = pixels(twin, front)
    raised = pixels(twin, front, **{name: SPEC[name].q_max for name in BROWS})
    for side in ("left", "right"):
        assert row(neutral, f"brow_{side}") - row(raised, f"brow_{side}") >= 6.0


def test_closed_upper_lid_covers_the_iris(twin, front):
    closed = pixels(twin, front, eyelid_upper_left=SPEC["eyelid_upper_left"].q_min,
                    eyelid_upper_right=SPEC["eyelid_upper_right"].q_min)
    model, data = twin.model, twin.data
    for side in ("left", "right"):
        iris = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"iris_{side}")
        bottom = data.geom_xpos[iris] - model.geom_size[iris, 0] * np.array([0.0, 0.0, 1.0])
        iris_bottom = front.project(bottom[None])[0, 1]
        margin = closed[MARKS[f"upper_lid_margin_{side}"]]
        assert margin[:, 1].min() > iris_bottom, side
    assert front.visible_eye_pixels() == {"left": 0, "right": 0}


def test_primitive_and_skinned_robots_share_their_mechanism():
    skin = mujoco.MjModel.from_xml_path(str(constants.ROBOT_XML))
    primitive = mujoco.MjModel.from_xml_path(str(constants.PRIMITIVE_ROBOT_XML))
    for kind, count in ((mujoco.mjtObj.mjOBJ_BODY, "nbody"), (mujoco.mjtObj.mjOBJ_JOINT, "njnt"),
                        (mujoco.mjtObj.mjOBJ_ACTUATOR, "nu")):
        names = [[mujoco.mj_id2name(m, kind, i) for i in range(getattr(m, count))] for m in (skin, primitive)]
        assert names[0] == names[1]
    for field in ("body_pos", "body_quat", "body_mass", "jnt_axis", "jnt_range", "actuator_ctrlrange",
                  "actuator_gainprm", "actuator_biasprm", "actuator_forcerange", "key_qpos"):
        np.testing.assert_array_equal(getattr(skin, field), getattr(primitive, field), err_msg=field)
