"""`realm-sim render`: two motions give one labelled video twice as wide as a panel, with audio."""

from __future__ import annotations

import numpy as np
import pytest
from video_probe import read_video, video_streams

from realm_sim import constants
from realm_sim.audio import save_wav
from realm_sim.cli import main
from realm_sim.motion import neutral_motion, save_motion_npz

PANEL = (96, 96)
FRAMES = 40


def audio_streams(path) -> list[str]:
    return [s for s in video_streams(path) if "Audio:" in s]


@pytest.fixture
def two_motions(tmp_path):
    rest = neutral_motion(FRAMES)
    open_jaw = neutral_motion(FRAMES)
    # Grounding calibrates against the first second (30 frames): the jaw opens after it.
    open_jaw.expression[30:, constants.ARKIT_BLENDSHAPES.index("jawOpen")] = 1.0
    save_motion_npz(tmp_path / "rest.npz", rest)
    save_motion_npz(tmp_path / "jaw.npz", open_jaw)
    t = np.arange(int(16000 * FRAMES / 30)) / 16000
    save_wav(tmp_path / "speech.wav", 0.3 * np.sin(2 * np.pi * 220 * t), 16000)
    return tmp_path


def test_two_motions_side_by_side(two_motions, capsys):
    out = two_motions / "compare.mp4"
    assert main(["render", str(two_motions / "rest.npz"), str(two_motions / "jaw.npz"), "--labels", "rest", "jaw",
                 "--audio", str(two_motions / "speech.wav"), "--size", f"{PANEL[0]}x{PANEL[1]}",
                 "--out", str(out)]) == 0
    meta, frames = read_video(out)
    assert frames.shape[0] == FRAMES
    assert frames.shape[2] == 2 * PANEL[0]  # twice as wide as one panel
    assert frames.shape[1] > PANEL[1]  # panel plus its label bar
    assert len(audio_streams(out)) == 1
    # The panels differ (the jaw is open only on the right) and each is not blank.
    left, right = frames[-1][:, :PANEL[0]].astype(int), frames[-1][:, PANEL[0]:].astype(int)
    assert np.abs(left - right).mean() > 1.0 and left.std() > 10 and right.std() > 10
    # Nothing is overwritten without being asked.
    assert main(["render", str(two_motions / "rest.npz"), "--out", str(out), "--size", "96x96"]) == 2
    assert "exists" in capsys.readouterr().err


@pytest.mark.parametrize("extra, message", [
    (["--labels", "only-one"], "2 motions"),
    (["--size", "95x96"], "even"),
    (["--audio", "missing.wav"], "WAV file not found"),
])
def test_bad_input_fails_before_rendering(two_motions, capsys, extra, message):
    out = two_motions / "x.mp4"
    code = main(["render", str(two_motions / "rest.npz"), str(two_motions / "jaw.npz"), "--out", str(out)] + extra)
    assert code == 2 and message in capsys.readouterr().err and not out.exists()
