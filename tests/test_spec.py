"""The channel spec loader: the shipped file loads, and every kind of bad field is refused by name."""

import copy

import pytest
import yaml

from realm_sim import constants
from realm_sim.errors import InputError
from realm_sim.spec import TimeConfig, load_spec, save_spec


def _write(tmp_path, raw):
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


@pytest.fixture()
def raw():
    return yaml.safe_load(constants.CHANNEL_SPEC.read_text())


def test_shipped_spec_loads_in_table_order():
    spec = load_spec()
    assert spec.names == constants.CHANNELS
    assert spec.timing == TimeConfig(30, 300, 600)
    assert spec.timing.ticks_per_frame == 10 and spec.timing.steps_per_tick == 2
    assert spec["gaze_yaw"].actuators == ("eye_left_yaw", "eye_right_yaw")


def test_joint_map_round_trips():
    channel = load_spec()["jaw_pitch"]
    assert channel.from_joint(channel.to_joint(0.25)) == pytest.approx(0.25)


@pytest.mark.parametrize("field, value, message", [
    ("q_min", 5.0, "q_min (5.0) must be below q_max"),
    ("q0", 3.0, "q0 (3.0) is outside"),
    ("v_max", 0.0, "'v_max' must be positive"),
    ("a_max", -1.0, "'a_max' must be positive"),
    ("j_max", float("nan"), "'j_max' must be a finite number"),
    ("unit", "deg", "'unit' must be one of"),
    ("actuators", [], "'actuators' must be a non-empty list"),
    ("kp", -3.0, "'kp' must be positive"),
])
def test_bad_field_is_named(tmp_path, raw, field, value, message):
    bad = copy.deepcopy(raw)
    bad["channels"][3][field] = value
    with pytest.raises(InputError, match="spec.yaml: channel brow_inner_right: .*") as err:
        load_spec(_write(tmp_path, bad))
    assert message in str(err.value)


def test_missing_field_and_file(tmp_path, raw):
    bad = copy.deepcopy(raw)
    del bad["channels"][0]["j_max"]
    with pytest.raises(InputError, match="channel jaw_pitch: missing field 'j_max'"):
        load_spec(_write(tmp_path, bad))
    with pytest.raises(InputError, match="not found"):
        load_spec(tmp_path / "nope.yaml")


def test_exponents_without_a_dot_are_numbers_and_binary_files_are_refused(tmp_path):
    path = tmp_path / "spec.yaml"
    path.write_text(constants.CHANNEL_SPEC.read_text().replace("j_max: 6360,", "j_max: 6e3,", 1))
    assert load_spec(path)["jaw_pitch"].j_max == 6000.0  # YAML 1.2's float; PyYAML's 1.1 rules read a string
    path.write_bytes(b"\x00\xff\xfe")
    with pytest.raises(InputError, match=r"spec.yaml: cannot read spec file \(not UTF-8 text\)"):
        load_spec(path)


@pytest.mark.parametrize("timing, message", [
    ({"fps": 30, "servo_hz": 250, "physics_hz": 500}, "servo_hz: 250 Hz is not a whole multiple"),
    ({"fps": 30, "servo_hz": 300, "physics_hz": 450}, "physics_hz: 450 Hz is not a whole multiple"),
    ({"fps": 0, "servo_hz": 300, "physics_hz": 600}, "fps: must be a positive number"),
])
def test_rates_must_be_multiples(tmp_path, raw, timing, message):
    raw["timing"] = timing
    with pytest.raises(InputError, match=message):
        load_spec(_write(tmp_path, raw))


def test_save_round_trips(tmp_path):
    spec = load_spec().with_channel("head_yaw", v_max=1.5, kp=12.0)
    save_spec(spec, tmp_path / "tuned.yaml", header="tuned")
    again = load_spec(tmp_path / "tuned.yaml")
    assert again.channels == spec.channels and again.timing == spec.timing
