"""The commands take any recording the bundled ffmpeg decodes: `demo --audio speech.mp3`, `generate --audio`
on an mp4's audio track."""

import json
import subprocess

import imageio_ffmpeg
import numpy as np

from realm_sim import audio, constants
from realm_sim.cli import main
from realm_sim.motion import load_motion_npz

FFMPEG = imageio_ffmpeg.get_ffmpeg_exe()


def _speech(tmp_path, seconds: float = 3.0):
    samples, sr = audio.load_wav(constants.ASSETS_DIR / "example_speech.wav")
    wav = tmp_path / "speech.wav"
    audio.save_wav(wav, samples[:int(seconds * sr)], sr)
    return wav, seconds


def test_demo_takes_an_mp3(tmp_path):
    wav, seconds = _speech(tmp_path)
    mp3 = tmp_path / "speech.mp3"
    subprocess.run([FFMPEG, "-v", "error", "-i", str(wav), str(mp3)], check=True)
    out = tmp_path / "run"
    assert main(["demo", "--audio", str(mp3), "--out", str(out), "--no-video"]) == 0
    assert load_motion_npz(out / "motion.npz").frames == int(seconds * 30)
    assert json.loads((out / "timings.json").read_text())["audio"] == str(mp3)


def test_generate_reads_the_audio_track_of_a_video(tmp_path):
    wav, seconds = _speech(tmp_path)
    mp4 = tmp_path / "speaker.mp4"  # a test picture with the speech as its sound track
    subprocess.run([FFMPEG, "-v", "error", "-f", "lavfi", "-i", f"testsrc=size=64x48:rate=25:duration={seconds}",
                    "-i", str(wav), "-c:v", "libx264", "-pix_fmt", "yuv420p", "-c:a", "aac", "-shortest", str(mp4)],
                   check=True)
    from_video, from_wav = tmp_path / "video.npz", tmp_path / "wav.npz"
    assert main(["generate", "--audio", str(mp4), "--out", str(from_video)]) == 0
    assert main(["generate", "--audio", str(wav), "--out", str(from_wav)]) == 0
    a, b = load_motion_npz(from_video), load_motion_npz(from_wav)
    assert abs(a.frames - b.frames) <= 1 and a.frames >= int(seconds * 30) - 1
    n = min(a.frames, b.frames)  # AAC's coding delay and loss: close to the WAV's motion, not equal
    assert np.abs(a.pose[:n] - b.pose[:n]).mean() < 0.02
