"""The run folder and its summary: every field, and violation counts made apart from the limiter."""

import csv
import json

import numpy as np
import pytest

from realm_sim.atomic import output_folder
from realm_sim.errors import InputError
from realm_sim.spec import load_spec
from realm_sim.twin import runlog
from realm_sim.twin.sim import SimResult

SPEC = load_spec()
RATE = SPEC.timing.servo_hz
C = len(SPEC)
CHANNEL_KEYS = {"rmse", "max_abs_error", "lag_ms", "saturated_fraction", "rate_limited_fraction",
                "peak_force_ratio", "jerk_rms", "command_jerk_rms", "overshoots"}


def _at_rest(ticks):
    return np.tile(SPEC.vector("q0"), (ticks, 1))


def _jerk_ramp(channel, ticks, jerk):
    """A stream at rest at q0 that leaves with constant jerk on one channel (positions exact)."""
    u = _at_rest(ticks)
    t = np.arange(ticks) / RATE
    u[:, SPEC.index(channel)] += jerk * t**3 / 6
    return u


def test_smooth_stream_has_no_violations():
    t = np.arange(600) / RATE
    u = _at_rest(600)
    u[:, SPEC.index("head_yaw")] = 0.1 * np.sin(2 * np.pi * 0.5 * t) ** 3  # starts at rest at q0
    v = runlog.count_violations(u, SPEC, RATE, start=SPEC.vector("q0"))
    assert (v.limit, v.velocity, v.acceleration, v.jerk) == (0, 0, 0, 0)
    assert all(f is None for f in v.first.values())


def test_jerk_exactly_at_the_limit_is_not_a_violation_and_just_beyond_is():
    channel = SPEC["head_pitch"]
    ticks = int(channel.a_max / channel.j_max * RATE)  # stays under a_max and v_max
    at_limit = runlog.count_violations(_jerk_ramp("head_pitch", ticks, channel.j_max), SPEC, RATE,
                                       start=SPEC.vector("q0"))
    assert (at_limit.limit, at_limit.rate) == (0, 0)
    beyond = runlog.count_violations(_jerk_ramp("head_pitch", ticks, 1.01 * channel.j_max), SPEC, RATE,
                                     start=SPEC.vector("q0"))
    assert beyond.jerk > 0 and beyond.velocity == beyond.acceleration == 0
    assert beyond.first["jerk"]["channel"] == "head_pitch"
    assert beyond.first["jerk"]["value"] == pytest.approx(1.01 * channel.j_max, rel=1e-6)


def test_injected_range_violation_is_counted_at_its_tick():
    u = _at_rest(300)
    j = SPEC.index("gaze_yaw")
    u[120, j] = SPEC["gaze_yaw"].q_max + 1e-6
    v = runlog.count_violations(u, SPEC, RATE)
    assert v.limit == 1
    assert v.first["limit"] == {"tick": 120, "channel": "gaze_yaw", "value": u[120, j],
                                "limit": SPEC["gaze_yaw"].q_max}
    u[120, j] = SPEC["gaze_yaw"].q_max + 1e-12  # within the 1e-9-of-span tolerance
    assert runlog.count_violations(u, SPEC, RATE).limit == 0


def test_injected_rate_violation_is_counted_at_its_tick():
    u = _at_rest(300)
    j = SPEC.index("jaw_pitch")
    channel = SPEC["jaw_pitch"]
    u[200:, j] -= 1.5 * channel.v_max / RATE  # one step of 1.5 v_max dt, a plateau after it
    v = runlog.count_violations(u, SPEC, RATE)
    assert v.velocity == 1 and v.first["velocity"]["tick"] == 200
    assert v.first["velocity"]["value"] == pytest.approx(1.5 * channel.v_max)
    assert v.acceleration >= 1 and v.jerk >= 1 and v.limit == 0
    assert v.rate == v.velocity + v.acceleration + v.jerk


def test_start_at_home_counts_a_jump_at_tick_zero():
    u = _at_rest(50)
    u[:, SPEC.index("head_roll")] = 0.2
    assert runlog.count_violations(u, SPEC, RATE).rate == 0
    v = runlog.count_violations(u, SPEC, RATE, start=SPEC.vector("q0"))
    assert v.first["velocity"]["tick"] == 0 and v.first["velocity"]["channel"] == "head_roll"


def test_lag_of_a_delayed_copy():
    t = np.arange(1500) / RATE
    command = np.sin(2 * np.pi * 2 * t)
    assert runlog.lag_s(command, np.sin(2 * np.pi * 2 * (t - 0.012)), RATE) == pytest.approx(0.012, abs=2e-4)
    assert runlog.lag_s(command, np.sin(2 * np.pi * 2 * (t + 0.020)), RATE) == pytest.approx(-0.020, abs=2e-4)
    assert runlog.lag_s(np.zeros(100), np.zeros(100), RATE) is None


def _fake_result(ticks=900):
    """A hand-made run: head_yaw moves and the achieved copy lags 10 ticks; forces known."""
    t = np.arange(ticks) / RATE
    command = _at_rest(ticks)
    j = SPEC.index("head_yaw")
    command[:, j] = 0.2 * np.sin(2 * np.pi * 1.0 * t)
    achieved = command.copy()
    achieved[:, j] = 0.2 * np.sin(2 * np.pi * 1.0 * (t - 10 / RATE))
    achieved[5, SPEC.index("jaw_yaw")] = 1.0 + 0.02  # an overshoot beyond q_max by 2% of the span
    force = np.zeros_like(command)
    force[:, j] = np.linspace(-1.0, 0.5, ticks)
    return SimResult(time_s=t, command=command, achieved=achieved, force=force, servo_hz=RATE)


def test_run_folder_has_every_file_field_and_column(tmp_path):
    result = _fake_result()
    target = result.command.copy()
    target[:90, SPEC.index("head_yaw")] += 0.5  # the first 90 ticks the limiter holds the command back
    saturated = np.zeros((90, C), dtype=bool)
    saturated[:9, SPEC.index("head_yaw")] = True
    force_limit = np.tile([-2.0, 2.0], (C, 1))
    out = tmp_path / "run"
    with output_folder(out) as folder:
        summary = runlog.write_run(folder, result, SPEC, fps=30.0, force_limit=force_limit,
                                   target=target, saturated=saturated, source="clip.npz")
    assert sorted(p.name for p in out.iterdir()) == ["commands.npz", "summary.json", "tracking.csv"]

    with open(out / "tracking.csv") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    assert header[0] == "time" and len(header) == 1 + 4 * C
    assert header[1:5] == ["jaw_pitch.target", "jaw_pitch.command", "jaw_pitch.achieved", "jaw_pitch.force"]
    assert header[-1] == "nose_wrinkle.force"
    assert len(rows) == 1 + result.ticks
    table = np.array(rows[1:], dtype=float)
    j = SPEC.index("head_yaw")
    np.testing.assert_allclose(table[:, 0], result.time_s, atol=1e-9)
    np.testing.assert_allclose(table[:, header.index("head_yaw.target")], target[:, j], atol=1e-9)
    np.testing.assert_allclose(table[:, header.index("head_yaw.achieved")], result.achieved[:, j], atol=1e-9)
    np.testing.assert_allclose(table[:, header.index("head_yaw.force")], result.force[:, j], atol=1e-9)

    with np.load(out / "commands.npz") as data:
        assert tuple(data["channels"]) == SPEC.names
        np.testing.assert_array_equal(data["commands"], result.command)
        assert float(data["rate_hz"]) == RATE
    assert runlog.load_commands(out / "commands.npz", SPEC).shape == (result.ticks, C)

    assert json.loads((out / "summary.json").read_text()) == summary
    for key in ("fps", "servo_hz", "frames", "limit_violations", "rate_violations", "overshoots", "channels"):
        assert key in summary
    assert (summary["fps"], summary["servo_hz"], summary["frames"], summary["ticks"]) == (30.0, RATE, 90, 900)
    assert summary["source"] == "clip.npz"
    assert summary["limit_violations"] == 0
    assert summary["overshoots"] == 1 and summary["channels"]["jaw_yaw"]["overshoots"] == 1
    assert list(summary["channels"]) == list(SPEC.names)
    for name, metrics in summary["channels"].items():
        assert set(metrics) == CHANNEL_KEYS, name
    yaw = summary["channels"]["head_yaw"]
    error = result.achieved[:, j] - result.command[:, j]
    assert yaw["rmse"] == pytest.approx(np.sqrt(np.mean(error**2)))
    assert yaw["max_abs_error"] == pytest.approx(np.abs(error).max())
    assert yaw["lag_ms"] == pytest.approx(1e3 * 10 / RATE, abs=0.2)
    assert yaw["saturated_fraction"] == pytest.approx(0.1)
    assert yaw["rate_limited_fraction"] == pytest.approx(0.1)
    assert yaw["peak_force_ratio"] == pytest.approx(0.5)  # -1.0 against -2.0
    assert yaw["jerk_rms"] > 0
    still = summary["channels"]["brow_inner_left"]
    assert still["lag_ms"] is None and still["rmse"] == 0 and still["jerk_rms"] == 0
    assert still["peak_force_ratio"] == 0


def test_summary_counts_violations_from_the_file_read_back(tmp_path):
    result = _fake_result(300)
    result.command[150, SPEC.index("nose_wrinkle")] = 1.5  # out of range and a jump
    with output_folder(tmp_path / "run") as folder:
        summary = runlog.write_run(folder, result, SPEC, fps=30.0, force_limit=np.ones(C))
    assert summary["limit_violations"] == 1
    assert summary["violations"]["first"]["limit"]["tick"] == 150
    assert summary["rate_violations"] > 0 and summary["violations"]["velocity"] == 2


@pytest.mark.parametrize("change, message", [
    (lambda a: a.update(commands=a["commands"][:, :20]), r"'commands' must be ticks x 21"),
    (lambda a: a["commands"].__setitem__((7, 3), np.nan), r"tick 7, channel brow_inner_right: command is not finite"),
    (lambda a: a["channels"].__setitem__(2, "brow_middle"), r"unknown channel 'brow_middle'"),
    (lambda a: a.update(rate_hz=np.float64(100.0)), r"rate_hz = 100.0 Hz, but the spec's servo rate is 300"),
    (lambda a: a["commands"].__setitem__((4, 0), 1.0 + 1e-6),
     r"tick 4, channel jaw_pitch: command 1.000001 is outside"),
])
def test_bad_command_file_names_tick_and_channel(tmp_path, change, message):
    arrays = {"channels": np.array(SPEC.names, dtype="U32"), "commands": _at_rest(10), "rate_hz": np.float64(RATE)}
    change(arrays)
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    with pytest.raises(InputError, match=f"bad.npz: {message}"):
        runlog.load_commands(path, SPEC)


def test_command_file_in_another_channel_order_is_reordered(tmp_path):
    u = _at_rest(5) + 0.0
    order = list(reversed(range(C)))
    path = tmp_path / "rev.npz"
    np.savez(path, channels=np.array(SPEC.names)[order], commands=u[:, order], rate_hz=RATE)
    np.testing.assert_array_equal(runlog.load_commands(path, SPEC), u)
    u[2, 0] = 1.0 + 1e-10  # jaw_pitch over q_max by less than 1e-9 of its span: accepted as given
    np.savez(path, channels=np.array(SPEC.names), commands=u, rate_hz=RATE)
    assert runlog.load_commands(path, SPEC)[2, 0] == 1.0 + 1e-10


def test_outputs_that_cannot_be_written_are_input_errors_naming_them(tmp_path):
    from realm_sim.atomic import atomic_path
    (tmp_path / "notes.txt").write_text("the user's")
    with pytest.raises(InputError, match=r"run: cannot create its folder, .*notes.txt is a file"):
        with output_folder(tmp_path / "notes.txt" / "sub" / "run"):
            pass
    with pytest.raises(InputError, match=r"x.npz: cannot create its folder, .*notes.txt is a file"):
        with atomic_path(tmp_path / "notes.txt" / "x.npz"):
            pass
    assert (tmp_path / "notes.txt").read_text() == "the user's"
    (tmp_path / "frame.png").mkdir()
    with pytest.raises(InputError, match=r"frame.png: is a folder; give a file name"):
        with atomic_path(tmp_path / "frame.png"):
            pass


def test_overwrite_never_replaces_a_folder_that_holds_an_input(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "motion.npz").write_bytes(b"the user's")
    for given in (run / "motion.npz", run):
        with pytest.raises(InputError, match="is or holds this command's input"):
            with output_folder(run, overwrite=True, inputs=(None, given)):
                pass
    assert (run / "motion.npz").read_bytes() == b"the user's"
    with output_folder(run, overwrite=True, inputs=(tmp_path / "elsewhere.npz",)) as folder:
        (folder / "summary.json").write_text("{}")
    assert sorted(p.name for p in run.iterdir()) == ["summary.json"]


def _summary_with_clamps(excess):
    """A summary of a still run whose head_yaw target the clamp changed in frames 0-39 of 100 (excess:
    how far beyond the range, or None)."""
    result = _fake_result(1000)
    saturated = np.zeros((100, C), dtype=bool)
    saturated[:40, SPEC.index("head_yaw")] = True
    return runlog.summarize(result, SPEC, target=result.command, saturated=saturated, fps=30.0,
                            force_limit=np.tile([-2.0, 2.0], (C, 1)), excess=excess)


def test_saturation_warns_only_of_clamps_beyond_the_margin():
    j, span = SPEC.index("head_yaw"), SPEC["head_yaw"].span
    excess = np.zeros((100, C))
    excess[:40, j] = 2 * runlog.CLAMP_MARGIN * span  # 40% of the frames clamped by 2% of the span
    summary = _summary_with_clamps(excess)
    sat = summary["saturation"]
    assert sat["warnings"] == ["head_yaw"] and sat["clamped_fraction"]["head_yaw"] == pytest.approx(0.4)
    assert (sat["margin_fraction_of_span"], sat["warn_fraction"]) == (runlog.CLAMP_MARGIN, runlog.SATURATION_WARN)
    lines = runlog.format_limits(summary)
    assert "head_yaw 40.0% [40.0%]" in lines[0]
    assert lines[-1].startswith("warning: head_yaw saturated for 40.0% of the run")

    excess[:40, j] = 0.5 * runlog.CLAMP_MARGIN * span  # the same frames, clamped by a hair
    hair = _summary_with_clamps(excess)
    assert hair["saturation"]["warnings"] == [] and hair["saturation"]["clamped_fraction"]["head_yaw"] == 0
    assert hair["channels"]["head_yaw"]["saturated_fraction"] == pytest.approx(0.4)  # the mask itself is kept
    assert not any(line.startswith("warning") for line in runlog.format_limits(hair))
    assert "head_yaw 40.0% [0%]" in runlog.format_limits(hair)[0]

    excess[:4, j], excess[4:40, j] = span, 0.0  # 4% of the frames far out: under the 5% that warns
    assert _summary_with_clamps(excess)["saturation"]["warnings"] == []


def test_saturation_without_the_amounts_counts_every_clamped_frame():
    sat = _summary_with_clamps(None)["saturation"]
    assert sat["margin_fraction_of_span"] is None and sat["warnings"] == ["head_yaw"]
    with pytest.raises(ValueError, match="excess has shape"):
        _summary_with_clamps(np.zeros((99, C)))
