"""Synthesise the bundled example speech, assets/example_speech.wav, with espeak-ng (run once, offline).

Usage:
    apt-get install -y espeak-ng      # Debian / Ubuntu
    python assets/make_example_speech.py [--out assets/example_speech.wav]

About 30 s of one speaker telling a short story to a listener: varied sentences, rate and pitch,
natural pauses (so a listener has turns to react in), a question, and a laugh-like burst. The
result is mono 16 kHz 16-bit PCM; the WAV is committed, so nothing calls espeak-ng at run time.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
from scipy.io import wavfile
from scipy.signal import butter, resample_poly, sosfilt

SAMPLE_RATE_HZ = 16000
VOICE = "en-us+m3"

# (text, words per minute, pitch 0-99, pause after in s); None marks the laugh.
SCRIPT = (
    ("So, you will never guess what happened to me this morning.", 175, 48, 0.6),
    ("A dog ran straight out of the bakery with a whole loaf of bread!", 190, 58, 0.4),
    (None, 0, 0, 0.5),
    ("The baker came running after it, still in his apron, shouting.", 180, 52, 0.7),
    ("Honestly, I did not know whether to help him or just laugh.", 170, 46, 0.5),
    ("Have you ever seen anything like that?", 160, 62, 1.0),
    ("In the end, the dog dropped the bread and sat down, very pleased with itself.", 175, 44, 0.6),
    ("And the baker? He just gave it the loaf.", 160, 50, 0.8),
)


def espeak(text: str, wpm: int, pitch: int, workdir: Path) -> tuple[np.ndarray, int]:
    """One utterance from espeak-ng as float samples in [-1, 1] and its sample rate."""
    out = workdir / "utterance.wav"
    subprocess.run(["espeak-ng", "-v", VOICE, "-s", str(wpm), "-p", str(pitch), "-a", "160",
                    "-w", str(out), text], check=True)
    rate, samples = wavfile.read(out)
    return samples.astype(np.float64) / 32768.0, rate


def laugh(rate: int, rng: np.random.Generator) -> np.ndarray:
    """A laugh-like burst: five breathy 'ha' pulses, voiced (falling pitch) plus band-passed noise."""
    pieces = []
    for k in range(5):
        dur_s = 0.16 - 0.01 * k
        t = np.arange(int(dur_s * rate)) / rate
        f0 = 260.0 - 18.0 * k - 120.0 * t  # each pulse falls in pitch, the whole laugh too
        phase = 2 * np.pi * np.cumsum(f0) / rate
        voiced = sum(np.sin(h * phase) / h for h in range(1, 8))
        breath = sosfilt(butter(4, (600, 3500), btype="band", fs=rate, output="sos"), rng.normal(size=t.size))
        envelope = np.sin(np.pi * t / dur_s) ** 0.7 * (0.9 ** k)
        pieces += [envelope * (0.35 * voiced + 0.8 * breath), np.zeros(int(0.09 * rate))]
    return np.concatenate(pieces)


def make(out: Path) -> float:
    """Write the example speech to `out`; returns its duration in seconds."""
    if shutil.which("espeak-ng") is None:
        raise SystemExit("espeak-ng not found: apt-get install -y espeak-ng")
    rng = np.random.default_rng(7)
    parts, rate = [], None
    with tempfile.TemporaryDirectory() as tmp:
        for text, wpm, pitch, pause_s in SCRIPT:
            if text is None:
                samples = laugh(rate or 22050, rng)
            else:
                samples, rate = espeak(text, wpm, pitch, Path(tmp))
            parts += [samples, np.zeros(int(pause_s * rate))]
    audio = np.concatenate([np.zeros(int(0.5 * rate))] + parts)
    audio = resample_poly(audio, SAMPLE_RATE_HZ, rate)
    # Room tone: a faint noise floor, so silence is not digital zero.
    audio += 10 ** (-60 / 20) * rng.normal(size=audio.size)
    audio *= 0.7 / np.max(np.abs(audio))
    out.parent.mkdir(parents=True, exist_ok=True)
    wavfile.write(out, SAMPLE_RATE_HZ, (audio * 32767).astype(np.int16))
    return audio.size / SAMPLE_RATE_HZ


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "example_speech.wav")
    args = parser.parse_args()
    print(f"{args.out}: {make(args.out):.1f} s at {SAMPLE_RATE_HZ} Hz")


if __name__ == "__main__":
    main()
