"""The Python API: docs/api.md's example run as written on a short clip, its outputs, bad input, a light import."""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from video_probe import read_video, video_streams

import realm_sim
from realm_sim import api, constants
from realm_sim.apps.demo import EXAMPLE_SPEECH
from realm_sim.audio import load_wav, save_wav
from realm_sim.errors import InputError
from realm_sim.motion import FaceMotion, save_motion_npz

ROOT = Path(__file__).resolve().parents[1]
SECONDS = 3.0
FPS = 30.0


def example_code() -> str:
    """The one fenced python block of docs/api.md."""
    blocks = re.findall(r"^```python\n(.*?)^```", (ROOT / "docs" / "api.md").read_text(), re.DOTALL | re.MULTILINE)
    assert len(blocks) == 1
    return blocks[0]


def listener(frames: int) -> FaceMotion:
    """A moving robot-preset listener: each blendshape and head angle a slow sine of its own phase, a blink
    every 40 frames."""
    t = np.arange(frames)[:, None] / FPS
    phase = np.random.default_rng(0).uniform(0, 2 * np.pi, 55)
    x = 0.2 + 0.1 * np.sin(2 * np.pi * 0.7 * t + phase[:52])
    for start in range(20, frames - 4, 40):
        x[start:start + 4, [constants.ARKIT_BLENDSHAPES.index(f"eyeBlink{side}") for side in ("Left", "Right")]] = 1.0
    r = 0.05 * np.sin(2 * np.pi * 0.4 * t + phase[52:])
    return FaceMotion(x, r, FPS)


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    """docs/api.md's example executed in a fresh folder with speech.wav (the bundled speech cut to
    SECONDS) and listener.npz; its variables, the folder and the speech."""
    folder = tmp_path_factory.mktemp("api_example")
    samples, rate_hz = load_wav(EXAMPLE_SPEECH)
    samples = samples[: int(SECONDS * rate_hz)]
    save_wav(folder / "speech.wav", samples, rate_hz)
    save_motion_npz(folder / "listener.npz", listener(int(SECONDS * FPS)))
    namespace = {"__name__": "api_example"}
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        exec(compile(example_code(), "docs/api.md", "exec"), namespace)  # noqa: S102 (the documented example)
    finally:
        os.chdir(cwd)
    return namespace, folder, load_wav(folder / "speech.wav")


def test_the_example_runs_the_main_job(example):
    ns, folder, (samples, rate_hz) = example
    frames = math.floor(len(samples) / rate_hz * FPS)
    assert frames == 90
    motion = ns["motion"]
    assert motion.is_robot_preset and motion.frames == frames and motion.gate.shape == (frames,)
    summary = ns["run"].summary
    assert summary["limit_violations"] == 0 and summary["rate_violations"] == 0 and summary["frames"] == frames
    run_folder = folder / "runs" / "api"
    assert ns["run"].folder == Path("runs/api")
    for name in ("motion.npz", "commands.npz", "tracking.csv", "summary.json", "video.mp4"):
        assert (run_folder / name).is_file(), name
    assert ns["video"] == Path("runs/api/video.mp4")
    meta, video = read_video(run_folder / "video.mp4")
    assert video.shape == (frames, 480, 640, 3) and meta["fps"] == FPS
    assert len([s for s in video_streams(run_folder / "video.mp4") if "Audio:" in s]) == 1
    metrics = ns["report"]["metrics"]
    assert ns["report"]["clips"] == 1 and ns["report"]["frames"] == frames
    assert all(np.isfinite(metrics[b][k]) for b in ("expression", "pose") for k in ("l1", "fd", "var"))


def test_samples_and_a_file_give_the_same_motion_and_runs_repeat(example):
    ns, _, (samples, rate_hz) = example
    again = realm_sim.generate(samples, ns["policy"], sample_rate_hz=rate_hz, seed=0)
    np.testing.assert_array_equal(again.expression, ns["motion"].expression)
    np.testing.assert_array_equal(again.pose, ns["motion"].pose)
    run = realm_sim.run_twin(ns["grounded"])  # no folder: the same summary, nothing written
    assert run.folder is None
    assert run.summary["channels"] == ns["run"].summary["channels"]


def test_bad_input_is_one_line_naming_the_argument(example, tmp_path):
    ns, folder, (samples, rate_hz) = example
    cases = [
        (lambda: api._audio(samples, None), "samples need sample_rate_hz"),
        (lambda: api._audio(folder / "speech.wav", rate_hz), "sample_rate_hz goes with samples"),
        (lambda: api._audio(np.zeros((2, 100)), rate_hz), "1-D"),
        (lambda: api._audio(np.r_[samples[:10], np.nan], rate_hz), "sample 10 is not finite"),
        (lambda: api._audio(samples, 100), "sample_rate_hz: 100 Hz"),
        (lambda: realm_sim.run_twin(ns["grounded"], motion=ns["motion"]), "give out"),
        (lambda: realm_sim.evaluate([ns["motion"]], [listener(10)]), r"pred\[0\]: 90 frames"),
        (lambda: realm_sim.evaluate([ns["motion"]], []), "1 predictions, 0 truths"),
        (lambda: realm_sim.evaluate([ns["motion"]], [ns["motion"]], data=folder), "either data"),
        (lambda: realm_sim.evaluate([ns["motion"]], [ns["motion"]], split="test"), "go with data"),
        (lambda: realm_sim.evaluate(folder, [ns["motion"]]), "both be folders or both lists"),
        (lambda: realm_sim.render_video(ns["grounded"], folder / "runs" / "api" / "video.mp4"), "exists"),
    ]
    for call, message in cases:
        with pytest.raises(InputError, match=message) as err:
            call()
        assert "\n" not in str(err.value)


def test_render_video_with_the_strip_is_the_cli_video(example, tmp_path):
    """strip=True: the face over the demo's strip (half its height), the audio track; the gate of `motion`."""
    from realm_sim.twin.video import strip_height

    ns, folder, _ = example
    out = realm_sim.render_video(ns["grounded"], tmp_path / "strip.mp4", audio=folder / "speech.wav",
                                 motion=ns["motion"], size=(160, 120), strip=True)
    meta, video = read_video(out)
    assert video.shape == (ns["motion"].frames, 120 + strip_height(120), 160, 3) and meta["fps"] == FPS
    assert len([s for s in video_streams(out) if "Audio:" in s]) == 1
    with pytest.raises(InputError, match="motion: 10 frames"):
        realm_sim.render_video(ns["grounded"], tmp_path / "x.mp4", motion=listener(10), strip=True)
    with pytest.raises(InputError, match="face 'clay': no such face"):
        realm_sim.render_video(ns["grounded"], tmp_path / "x.mp4", face="clay")
    assert not (tmp_path / "x.mp4").exists()


def test_import_is_light_and_exports_resolve():
    """`import realm_sim` and looking its API up import neither torch, mujoco nor the policies."""
    code = ("import sys, realm_sim\n"
            "heavy = lambda: [m for m in ('torch', 'mujoco', 'policies') if m in sys.modules]\n"
            "print(heavy(), 'realm_sim.api' in sys.modules)\n"
            "[getattr(realm_sim, name) for name in realm_sim.__all__]\n"
            "print(heavy())\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert done.stdout.split("\n")[:2] == ["[] False", "[]"]
    assert realm_sim.__all__ == api.__all__ and set(api.__all__) <= set(dir(realm_sim))
    assert realm_sim.generate is api.generate and realm_sim.FaceMotion is FaceMotion
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        realm_sim.nope  # noqa: B018
    assert isinstance(realm_sim.__version__, str)
