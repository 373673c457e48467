"""`realm-sim demo` end to end on a few seconds of speech: every output of the run folder, and bad input."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from video_probe import read_video, video_streams

from realm_sim import constants
from realm_sim.apps.demo import EXAMPLE_SPEECH, run_demo
from realm_sim.audio import load_wav, save_wav
from realm_sim.cli import main
from realm_sim.motion import load_motion_npz
from realm_sim.spec import load_spec
from realm_sim.twin.runlog import load_commands

SECONDS = 3.0


def audio_streams(path) -> list[str]:
    return [s for s in video_streams(path) if "Audio:" in s]
SIZE = (160, 120)
CHANNEL_FIELDS = ("rmse", "max_abs_error", "lag_ms", "saturated_fraction", "rate_limited_fraction", "peak_force_ratio")


@pytest.fixture(scope="module")
def speech(tmp_path_factory):
    """The first seconds of the bundled example speech."""
    samples, rate = load_wav(EXAMPLE_SPEECH)
    path = tmp_path_factory.mktemp("audio") / "speech.wav"
    save_wav(path, samples[: int(SECONDS * rate)], rate)
    return path


@pytest.fixture(scope="module")
def demo_run(speech, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "demo"
    code = main(["demo", "--audio", str(speech), "--out", str(out), "--size", f"{SIZE[0]}x{SIZE[1]}",
                 "--seed", "1", "--rerun"])
    assert code == 0
    return out


def test_demo_writes_every_output(demo_run, capsys):
    out = demo_run
    frames = int(SECONDS * 30)
    for name in ("motion.npz", "commands.npz", "tracking.csv", "summary.json", "video.mp4", "still.png",
                 "timings.json", "recording.rrd"):
        assert (out / name).is_file(), name
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary files left
    assert (out / "recording.rrd").stat().st_size > 10_000  # frames and channel series were flushed

    spec = load_spec()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fps"] == 30.0 and summary["servo_hz"] == 300.0 and summary["frames"] == frames
    assert summary["limit_violations"] == 0 and summary["rate_violations"] == 0
    assert isinstance(summary["overshoots"], int)
    assert set(summary["channels"]) == set(spec.names)
    for name, channel in summary["channels"].items():
        assert set(CHANNEL_FIELDS) <= set(channel), name
        assert channel["rmse"] >= 0 and 0 <= channel["saturated_fraction"] <= 1
        assert channel["lag_ms"] is None or isinstance(channel["lag_ms"], float)

    motion = load_motion_npz(out / "motion.npz")
    assert motion.is_robot_preset and motion.frames == frames and motion.gate is not None
    commands = load_commands(out / "commands.npz", spec)  # in range, at the servo rate
    assert commands.shape == (frames * 10, len(spec))
    with open(out / "tracking.csv") as f:
        header = next(csv.reader(f))
    assert header[0] == "time" and len(header) == 1 + 4 * len(spec)
    assert {f"jaw_pitch.{k}" for k in ("target", "command", "achieved", "force")} <= set(header)

    meta, video = read_video(out / "video.mp4")
    assert video.shape[0] == frames  # one video frame per motion frame
    assert video.shape[1:] == (SIZE[1] + SIZE[1] // 2, SIZE[0], 3)  # the face, the strip under it
    assert meta["fps"] == 30.0 and len(audio_streams(out / "video.mp4")) == 1
    # The time cursor moves: the strips of the first and last frames differ.
    assert np.abs(video[0, SIZE[1]:].astype(int) - video[-1, SIZE[1]:].astype(int)).max() > 100
    timings = json.loads((out / "timings.json").read_text())
    assert {"load", "generate", "ground", "simulate + render", "encode"} <= set(timings["stages_s"])


def test_demo_summary_and_no_video(speech, tmp_path):
    result = run_demo(speech, tmp_path / "novideo", video=False, progress=False)
    assert not (tmp_path / "novideo" / "video.mp4").exists()
    assert result.frames == int(SECONDS * 30) and result.summary["rate_violations"] == 0
    from realm_sim.apps.demo import format_summary
    text = format_summary(result)
    assert "violations: 0 range, 0 rate" in text and "summary.json" in text and "wall time" in text


def test_demo_study_mode_and_primitive_face(speech, tmp_path):
    """--no-strip: the video is the face alone; --face primitive renders the primitive face."""
    out = tmp_path / "study"
    assert main(["demo", "--audio", str(speech), "--out", str(out), "--size", f"{SIZE[0]}x{SIZE[1]}",
                 "--no-strip", "--face", "primitive"]) == 0
    _, video = read_video(out / "video.mp4")
    assert video.shape[1:] == (SIZE[1], SIZE[0], 3)
    assert main(["demo", "--audio", str(speech), "--out", str(tmp_path / "bad"), "--face", "clay"]) == 2


def _bad_checkpoint(tmp_path):
    """A REALM checkpoint of the ViCo preset: the twin cannot play its output."""
    import torch

    from policies.realm.checkpoint import (
        Normalization,
        generator_payload,
        save_checkpoint,
    )
    from policies.realm.model import RealmConfig, RealmGenerator

    cfg = RealmConfig.for_preset("vico")
    d = cfg.motion_dim
    norm = Normalization(torch.zeros(cfg.audio_dim), torch.ones(cfg.audio_dim), torch.zeros(d), torch.ones(d),
                         torch.zeros(d), torch.ones(d))
    path = tmp_path / "vico.pt"
    save_checkpoint(path, generator_payload(RealmGenerator(cfg), norm, "vico", 30.0, [f"exp{i}" for i in range(64)]))
    return path


def test_bad_input_fails_at_once_with_one_line(speech, tmp_path, capsys):
    not_wav = tmp_path / "notes.wav"
    not_wav.write_text("not audio")
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    cases = [
        (["--audio", str(tmp_path / "missing.wav")], "WAV file not found"),
        (["--audio", str(not_wav)], "not a readable WAV"),
        (["--audio", str(speech), "--checkpoint", str(tmp_path / "none.pt")], "checkpoint not found"),
        (["--audio", str(speech), "--checkpoint", str(_bad_checkpoint(tmp_path))], "preset vico"),
        (["--audio", str(speech), "--checkpoint", str(not_wav)], "not a readable checkpoint"),
        (["--audio", str(speech), "--size", "161x120"], "even"),
        (["--audio", str(speech), "--camera", "ceiling"], "--camera ceiling: no such camera in the scene"),
        (["--audio", str(speech), "--camera", "ceiling", "--no-video"], "--camera ceiling: no such camera"),
    ]
    for extra, message in cases:
        out = tmp_path / "out"
        assert main(["demo", "--out", str(out)] + extra) == 2, extra
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], (extra, err)
        assert not out.exists()
    assert main(["demo", "--audio", str(speech), "--out", str(blocker / "run")]) == 2
    assert "not a writable folder" in capsys.readouterr().err
    existing = tmp_path / "existing"
    existing.mkdir()
    (existing / "keep.txt").write_text("mine")
    assert main(["demo", "--audio", str(speech), "--out", str(existing)]) == 2
    assert "--overwrite" in capsys.readouterr().err and (existing / "keep.txt").read_text() == "mine"


def test_interrupted_demo_leaves_no_video(speech, tmp_path, monkeypatch):
    from realm_sim.twin import strip

    calls = {"n": 0}
    original = strip.Strip.frame

    def failing_frame(self, t_s):
        calls["n"] += 1
        if calls["n"] == 20:
            raise KeyboardInterrupt
        return original(self, t_s)

    monkeypatch.setattr(strip.Strip, "frame", failing_frame)
    with pytest.raises(KeyboardInterrupt):
        run_demo(speech, tmp_path / "run", size=SIZE, progress=False)
    assert not (tmp_path / "run").exists()
    assert not list(tmp_path.rglob("*.mp4")) and not list(tmp_path.rglob("*.tmp*"))


def test_bundled_speech_is_long_enough():
    samples, rate = load_wav(EXAMPLE_SPEECH)
    assert len(samples) / rate >= 20.0
    assert (constants.ASSETS_DIR / "make_example_speech.py").is_file()


def test_summary_names_saturated_and_rate_limited_channels_and_warns():
    from realm_sim.apps.demo import DemoResult, Stages, format_summary
    from realm_sim.twin import runlog
    from realm_sim.twin.sim import SimResult

    spec = load_spec()
    ticks, frames = 900, 90
    command = np.tile(spec.vector("q0"), (ticks, 1))
    result = SimResult(time_s=np.arange(ticks) / 300.0, command=command, achieved=command.copy(),
                       force=np.zeros_like(command), servo_hz=300.0)
    target = command.copy()
    target[:90, spec.index("jaw_pitch")] -= 0.2  # the limiter holds the jaw back for 10% of the ticks
    saturated, excess = np.zeros((frames, len(spec)), bool), np.zeros((frames, len(spec)))
    saturated[:39, spec.index("head_yaw")], excess[:39, spec.index("head_yaw")] = True, 0.3  # 43% far out
    saturated[:88, spec.index("nose_wrinkle")], excess[:88, spec.index("nose_wrinkle")] = True, 1e-4  # a hair
    summary = runlog.summarize(result, spec, target=target, saturated=saturated, fps=30.0,
                               force_limit=np.tile([-2.0, 2.0], (len(spec), 1)), excess=excess)
    demo = DemoResult(out=Path("runs/x"), frames=frames, duration_s=3.0, summary=summary, stages=Stages(), files={},
                      listening={"nods": {"nods": 1, "pauses": 2}, "blinks_per_minute": 12.0})
    text = format_summary(demo)
    assert "violations: 0 range, 0 rate" in text
    assert "share of frames: nose_wrinkle 97.8% [0%], head_yaw 43.3% [43.3%]" in text
    assert "share of ticks: jaw_pitch 10.0%" in text
    warnings = [line for line in text.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "head_yaw saturated for 43.3% of the run" in warnings[0]
