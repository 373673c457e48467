"""`realm-sim play`: channel-space replay, face motion through grounding, bad input, outputs, Rerun."""

import json

import numpy as np
import pytest

from realm_sim import constants
from realm_sim.cli import main
from realm_sim.spec import load_spec

SPEC = load_spec()
RATE = SPEC.timing.servo_hz


def _commands(ticks=300):
    """A smooth in-range stream that starts at rest at home: head yaw and one eyelid move."""
    t = np.arange(ticks) / RATE
    u = np.tile(SPEC.vector("q0"), (ticks, 1))
    u[:, SPEC.index("head_yaw")] = 0.2 * np.sin(np.pi * t / t[-1]) ** 4
    u[:, SPEC.index("eyelid_upper_left")] = 1.0 - 0.5 * np.sin(np.pi * t / t[-1]) ** 4
    return u


def _save(path, commands=None, channels=None, rate_hz=RATE):
    np.savez(path, channels=np.array(SPEC.names if channels is None else channels),
             commands=_commands() if commands is None else commands, rate_hz=np.float64(rate_hz))
    return path


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir())


def test_channel_stream_is_replayed_as_given(tmp_path, capsys):
    source = _save(tmp_path / "cmd.npz")
    out = tmp_path / "run"
    assert main(["play", str(source), "--out", str(out)]) == 0
    assert _leftovers(out) == ["commands.npz", "summary.json", "tracking.csv"]
    with np.load(out / "commands.npz") as data:
        np.testing.assert_array_equal(data["commands"], _commands())
        assert tuple(data["channels"]) == SPEC.names and float(data["rate_hz"]) == RATE
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 30 and summary["ticks"] == 300
    assert summary["limit_violations"] == 0 and summary["rate_violations"] == 0
    yaw = summary["channels"]["head_yaw"]
    assert yaw["rate_limited_fraction"] == 0 and yaw["saturated_fraction"] == 0  # target = command
    assert 0 < yaw["lag_ms"] < 100 and yaw["rmse"] < 0.02
    header = (out / "tracking.csv").read_text().splitlines()[0].split(",")
    assert len(header) == 1 + 4 * len(SPEC)
    printed = capsys.readouterr().out
    assert f"play: wrote {out}/" in printed and "violations: 0 range, 0 rate" in printed


def _bad(tmp_path, kind):
    path = tmp_path / f"{kind}.npz"
    u = _commands()
    if kind == "nan":
        u[17, SPEC.index("gaze_pitch")] = np.nan
        return _save(path, u), "tick 17, channel gaze_pitch: command is not finite"
    if kind == "unknown":
        names = list(SPEC.names)
        names[4] = "ear_wiggle"
        return _save(path, channels=names), "unknown channel 'ear_wiggle'"
    if kind == "shape":
        return _save(path, u[:, :-1]), r"'commands' must be ticks x 21"
    if kind == "range":
        j = SPEC.index("head_roll")
        u[42, j] = SPEC["head_roll"].q_max + 2e-9 * SPEC["head_roll"].span
        return _save(path, u), "tick 42, channel head_roll: command 0.3 is outside"
    if kind == "rate":
        return _save(path, rate_hz=250.0), "rate_hz = 250.0 Hz, but the spec's servo rate is 300"
    if kind == "corrupt":
        path.write_bytes(b"not a zip file")
        return path, "not a readable .npz file"
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["nan", "unknown", "shape", "range", "rate", "corrupt"])
def test_bad_channel_file_exits_2_and_leaves_no_folder(tmp_path, capsys, kind):
    source, message = _bad(tmp_path, kind)
    out = tmp_path / "runs" / "bad"
    assert main(["play", str(source), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(source) in err and message.split(" is outside")[0] in err
    assert not out.exists()
    assert _leftovers(out.parent) == []  # no temporary folder either


def test_existing_output_is_not_overwritten_without_the_flag(tmp_path, capsys):
    source = _save(tmp_path / "cmd.npz")
    out = tmp_path / "run"
    out.mkdir()
    (out / "mine.txt").write_text("keep me")
    assert main(["play", str(source), "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert _leftovers(out) == ["mine.txt"] and (out / "mine.txt").read_text() == "keep me"
    assert main(["play", str(source), "--out", str(out), "--overwrite"]) == 0
    assert _leftovers(out) == ["commands.npz", "summary.json", "tracking.csv"]


def test_video_and_rerun_recording(tmp_path):
    import imageio_ffmpeg
    from rerun.chunk import RrdReader

    source = _save(tmp_path / "cmd.npz")
    out = tmp_path / "run"
    assert main(["play", str(source), "--out", str(out), "--video", "--rerun", "--size", "96x72"]) == 0
    assert _leftovers(out) == ["commands.npz", "recording.rrd", "summary.json", "tracking.csv", "video.mp4"]
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(out / "video.mp4"))
    assert frames == 30
    assert (out / "recording.rrd").read_bytes()[:4] == b"RRF2"
    store = RrdReader(out / "recording.rrd").store()
    rows = {}
    for line in str(store.summary()).splitlines():
        entity, rest = line.split(" rows=", 1)
        rows[entity] = rows.get(entity, 0) + int(rest.split()[0])
    for name in SPEC.names:
        for series in ("target", "command", "achieved"):
            assert rows[f"/channels/{name}/{series}"] == 300
    assert rows["/camera/front"] == 30
    assert "timelines=['time']" in str(store.summary())  # one timeline, simulated seconds


def _motion_npz(path, frames=60, fps=30.0):
    """A blink of the left eye (raised cosine, 290 ms) and a small nod, after a neutral second."""
    t = np.arange(frames) / fps
    blend = np.zeros((frames, 52))
    blink = np.abs(t - 1.5) < 0.145
    eye = constants.ARKIT_BLENDSHAPES.index("eyeBlinkLeft")
    blend[blink, eye] = 0.5 + 0.5 * np.cos(np.pi * (t[blink] - 1.5) / 0.145)
    head = np.zeros((frames, 3))
    head[:, 0] = 0.1 * np.sin(np.pi * np.clip(t - 1.0, 0, 1)) ** 2
    np.savez(path, blendshapes=blend, head=head, fps=np.float64(fps), names=np.array(constants.ARKIT_BLENDSHAPES))
    return path


def test_face_motion_goes_through_grounding(tmp_path, capsys):
    source = _motion_npz(tmp_path / "motion.npz")
    out = tmp_path / "run"
    assert main(["play", str(source), "--out", str(out)]) == 0
    assert _leftovers(out) == ["commands.npz", "motion.npz", "summary.json", "tracking.csv"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 60 and summary["ticks"] == 600
    assert summary["limit_violations"] == 0 and summary["rate_violations"] == 0
    lid = summary["channels"]["eyelid_upper_left"]
    assert lid["lag_ms"] is not None and lid["rmse"] > 0
    assert summary["channels"]["eyelid_upper_right"]["lag_ms"] is None
    table = np.loadtxt(out / "tracking.csv", delimiter=",", skiprows=1)
    header = (out / "tracking.csv").read_text().splitlines()[0].split(",")
    lid_command = table[:, header.index("eyelid_upper_left.command")]
    assert lid_command.min() < SPEC["eyelid_upper_left"].q0 - 1.0  # the blink closed the lid in the commands
    with np.load(out / "commands.npz") as data:  # the run folder's stream replays through play
        assert data["commands"].shape == (600, len(SPEC))
    assert main(["play", str(out / "commands.npz"), "--out", str(tmp_path / "replay")]) == 0
    capsys.readouterr()
    odd = _motion_npz(tmp_path / "at24.npz", frames=48, fps=24.0)  # 300 Hz servos cannot follow 24 fps frames
    assert main(["play", str(odd), "--out", str(tmp_path / "odd")]) == 2
    assert "at24.npz: " in capsys.readouterr().err and not (tmp_path / "odd").exists()
    assert main(["play", str(source), "--out", str(tmp_path / "odd"), "--camera", "bogus"]) == 2  # no --video
    assert "--camera bogus: no such camera" in capsys.readouterr().err
    assert main(["play", str(source), "--out", str(tmp_path / "odd"), "--size", "7x7"]) == 2
    assert "--size 7x7: must be within 16x16" in capsys.readouterr().err
    assert main(["play", str(source), "--out", str(tmp_path), "--overwrite"]) == 2  # the folder holds the input
    assert "is or holds this command's input" in capsys.readouterr().err and source.exists()


def test_live_link_csv_at_60_fps(tmp_path):
    frames = 90
    names = [n[0].upper() + n[1:] for n in constants.ARKIT_BLENDSHAPES]
    lines = [",".join(["Timecode", "BlendShapeCount", *names, "HeadYaw", "HeadPitch", "HeadRoll"])]
    for k in range(frames):
        values = np.zeros(55)
        values[constants.ARKIT_BLENDSHAPES.index("jawOpen")] = 0.4 * np.sin(np.pi * k / frames) ** 2
        lines.append(",".join([f"00:00:{k // 60:02d}:{k % 60:02d}.000", "61", *(f"{v:.6f}" for v in values)]))
    source = tmp_path / "take.csv"
    source.write_text("\n".join(lines) + "\n")
    out = tmp_path / "run"
    assert main(["play", str(source), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fps"] == 60.0 and summary["frames"] == 90 and summary["ticks"] == 450
    assert summary["channels"]["jaw_pitch"]["lag_ms"] is not None


def _yaw_and_sneer_npz(path, yaw_rad, sneer, fps=30.0):
    """Face motion with head yaw (rad, ARKit sign) and both nose sneers per frame, the rest neutral."""
    frames = len(yaw_rad)
    blend, head = np.zeros((frames, 52)), np.zeros((frames, 3))
    head[:, 1] = yaw_rad
    for name in ("noseSneerLeft", "noseSneerRight"):
        blend[:, constants.ARKIT_BLENDSHAPES.index(name)] = sneer
    np.savez(path, blendshapes=blend, head=head, fps=np.float64(fps), names=np.array(constants.ARKIT_BLENDSHAPES))
    return path


def _ramp(x):
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(x, 0.0, 1.0))


def test_head_yaw_past_its_range_for_40_percent_of_the_run_warns(tmp_path, capsys):
    t = np.arange(150) / 30.0  # 5 s: neutral for the first 1.5 s (the calibration's reference second)
    yaw = -0.8 * (_ramp((t - 1.5) / 0.2) - _ramp((t - 3.5) / 0.2))  # head_yaw = -headYaw: +0.8 rad, q_max 0.5
    source = _yaw_and_sneer_npz(tmp_path / "turn.npz", yaw, np.zeros_like(t))
    assert main(["play", str(source), "--out", str(tmp_path / "run")]) == 0
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["limit_violations"] == 0  # the clamp kept every command in range ...
    assert summary["saturation"]["warnings"] == ["head_yaw"]  # ... and the summary says it had to
    assert summary["saturation"]["clamped_fraction"]["head_yaw"] == pytest.approx(0.4, abs=0.03)
    assert summary["channels"]["head_yaw"]["saturated_fraction"] == pytest.approx(0.4, abs=0.03)
    printed = capsys.readouterr().out
    assert "share of frames: head_yaw 39." in printed
    assert "share of ticks: head_yaw " in printed  # the limiter held the command back on the ramps
    warning = [line for line in printed.splitlines() if "warning:" in line]
    assert len(warning) == 1 and "head_yaw saturated for 39." in warning[0] and "of the run" in warning[0]


def test_a_target_touching_its_limit_by_a_hair_does_not_warn(tmp_path, capsys):
    t = np.arange(150) / 30.0
    sneer = np.where(t < 1.5, 0.02, 0.02 - 1e-4)  # nose_wrinkle (q0 = q_min = 0) just below its reference
    source = _yaw_and_sneer_npz(tmp_path / "hair.npz", np.zeros_like(t), sneer)
    assert main(["play", str(source), "--out", str(tmp_path / "run")]) == 0
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["channels"]["nose_wrinkle"]["saturated_fraction"] > 0.5  # the clamp's exact mask
    assert summary["saturation"]["clamped_fraction"]["nose_wrinkle"] == 0
    assert summary["saturation"]["warnings"] == []
    printed = capsys.readouterr().out
    assert "nose_wrinkle 70.7% [0%]" in printed and "warning" not in printed


def test_video_carries_the_audio_and_the_strip(tmp_path, capsys):
    from video_probe import read_video, video_streams

    from realm_sim.audio import save_wav

    source = _motion_npz(tmp_path / "motion.npz")
    speech = tmp_path / "speech.wav"
    save_wav(speech, 0.3 * np.sin(2 * np.pi * 220 * np.arange(32000) / 16000).astype(np.float32), 16000)
    out = tmp_path / "run"
    assert main(["play", str(source), "--out", str(out), "--video", "--audio", str(speech), "--size", "96x72"]) == 0
    assert _leftovers(out) == ["commands.npz", "motion.npz", "summary.json", "tracking.csv", "video.mp4"]
    _, video = read_video(out / "video.mp4")
    assert video.shape == (60, 72 + 36, 96, 3)  # the face and the strip under it
    assert np.abs(video[0, 72:].astype(int) - video[-1, 72:].astype(int)).max() > 100  # the cursor moves
    assert len([s for s in video_streams(out / "video.mp4") if "Audio:" in s]) == 1
    err = capsys.readouterr().err
    assert "ground" in err and "simulate" in err and "encode" in err  # a progress bar per stage
    bare = tmp_path / "bare"
    assert main(["play", str(source), "--out", str(bare), "--video", "--no-strip", "--size", "96x72"]) == 0
    _, video = read_video(bare / "video.mp4")
    assert video.shape == (60, 72, 96, 3)
    assert not [s for s in video_streams(bare / "video.mp4") if "Audio:" in s]
    capsys.readouterr()
    assert main(["play", str(source), "--out", str(tmp_path / "no"), "--audio", str(speech)]) == 2
    assert "--audio" in capsys.readouterr().err and not (tmp_path / "no").exists()
    assert main(["play", str(source), "--out", str(tmp_path / "no"), "--video", "--size", "97x72"]) == 2
    assert "even" in capsys.readouterr().err
