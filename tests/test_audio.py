"""Audio front end: frame alignment with the motion, mel-band placement, bad WAV files, wav2vec2 on a tiny model."""

import struct

import numpy as np
import pytest
import scipy.io.wavfile

from realm_sim import audio
from realm_sim.errors import InputError


@pytest.mark.parametrize("sr", [8000, 16000, 22050, 44100, 48000])
@pytest.mark.parametrize("duration_s", [7.3, 2.71, 5.003])
def test_frame_count_matches_the_motion(tmp_path, sr, duration_s):
    n = int(round(duration_s * sr))
    x = (0.1 * np.random.default_rng(0).standard_normal((n, 2))).astype(np.float32)  # stereo, float WAV
    scipy.io.wavfile.write(tmp_path / "a.wav", sr, x)
    samples, rate = audio.load_wav(tmp_path / "a.wav")
    assert rate == sr and samples.shape == (n,)
    for fps in (30.0, 25.0):
        frames = audio.frames_for_duration(duration_s, fps)  # the motion's T = floor(d * fps)
        feats = audio.audio_features(samples, rate, fps)
        assert feats.shape == (frames, audio.FEATURE_DIM) and feats.dtype == np.float32
        assert np.all(np.isfinite(feats))
    assert audio.frames_for_duration(7.3, 30.0) == 219


@pytest.mark.parametrize("sr", [16000, 44100])
def test_tone_burst_lights_the_expected_band_at_the_expected_frames(sr):
    fps, tone_hz, on_s, off_s = 30.0, 1000.0, 1.0, 1.5
    t = np.arange(int(3.0 * sr)) / sr
    x = np.where((t >= on_s) & (t < off_s), 0.5 * np.sin(2 * np.pi * tone_hz * t), 0.0).astype(np.float32)
    feats = audio.audio_features(x, sr, fps)
    mels = feats[:, :audio.N_MELS]
    centres = (np.arange(len(feats)) + 0.5) / fps
    inside = (centres > on_s + 1 / fps) & (centres < off_s - 1 / fps)  # window wholly in the burst
    outside = (centres < on_s - 1 / fps) | (centres > off_s + 1 / fps)  # window wholly in silence
    expected_band = int(np.argmin(np.abs(audio.mel_band_centres_hz(sr) - tone_hz)))
    assert abs(int(np.argmax(mels[inside].mean(axis=0))) - expected_band) <= 1
    assert np.all(mels[inside, expected_band] > mels[outside, expected_band].max() + 20.0)
    assert np.all(feats[inside, audio.N_MELS] > feats[outside, audio.N_MELS].max() + 20.0)
    lit = np.flatnonzero(mels[:, expected_band] > mels[outside, expected_band].max() + 10.0)
    assert abs(lit[0] - on_s * fps) <= 2 and abs(lit[-1] + 1 - off_s * fps) <= 2


def test_pitch_of_a_harmonic_tone():
    sr, fps = 16000, 30.0
    t = np.arange(sr * 2) / sr
    x = sum(np.sin(2 * np.pi * 140.0 * k * t) / k for k in range(1, 6)).astype(np.float32)
    f0 = audio.pitch_hz(x, sr, fps)
    assert np.all(np.abs(f0[2:-2] - 140.0) < 4.0)
    assert np.all(audio.pitch_hz(np.zeros(sr, np.float32), sr, fps) == 0)


def _wav_header(rate: int, n_bytes: int) -> bytes:
    fmt = struct.pack("<HHIIHH", 1, 1, rate, rate * 2, 2, 16)
    return b"RIFF" + struct.pack("<I", 36 + n_bytes) + b"WAVE" + b"fmt " + struct.pack("<I", 16) + fmt + \
        b"data" + struct.pack("<I", n_bytes)


def test_bad_wavs_name_the_file(tmp_path):
    good = tmp_path / "good.wav"
    audio.save_wav(good, np.zeros(1600), 16000)
    cases = {
        "empty.wav": b"",
        "truncated.wav": good.read_bytes()[:1000],
        "text.wav": b"this is not a wav file at all",
        "rate0.wav": _wav_header(0, 200) + bytes(200),
        "rate1.wav": _wav_header(1, 200) + bytes(200),
        "rate4k.wav": _wav_header(4000, 200) + bytes(200),
        "rate1G.wav": _wav_header(10**9, 200) + bytes(200),
        "nosamples.wav": _wav_header(16000, 0),
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(InputError, match=name):
            audio.load_wav(tmp_path / name)
    with pytest.raises(InputError, match="missing.wav"):
        audio.load_wav(tmp_path / "missing.wav")
    for rate in (0, 1, 4000, 10**9):
        with pytest.raises(InputError, match="sample rate must be 8000 to 192000 Hz"):
            audio.audio_features(np.zeros(100, np.float32), rate, 30.0)


def test_save_wav_is_deterministic_pcm(tmp_path):
    x = np.sin(np.arange(8000) / 7.0) * 0.5
    audio.save_wav(tmp_path / "a.wav", x, 16000)
    audio.save_wav(tmp_path / "b.wav", x, 16000)
    assert (tmp_path / "a.wav").read_bytes() == (tmp_path / "b.wav").read_bytes()
    y, sr = audio.load_wav(tmp_path / "a.wav")
    assert sr == 16000 and np.max(np.abs(y - x)) < 1e-4


def test_wav2vec2_features_from_a_tiny_random_model_on_disk(tmp_path):
    transformers = pytest.importorskip("transformers")  # the optional `wav2vec` extra
    config = transformers.Wav2Vec2Config(
        hidden_size=32, num_hidden_layers=2, num_attention_heads=2, intermediate_size=64,
        conv_dim=(16,) * 7, num_conv_pos_embeddings=16, num_conv_pos_embedding_groups=2)
    transformers.Wav2Vec2Model(config).save_pretrained(tmp_path / "w2v")
    sr, fps = 22050, 30.0
    x = (0.1 * np.random.default_rng(1).standard_normal(int(2.5 * sr))).astype(np.float32)
    feats = audio.wav2vec2_features(x, sr, fps, tmp_path / "w2v")
    assert feats.shape == (audio.frames_for_samples(len(x), sr, fps), 32) and np.all(np.isfinite(feats))
    assert audio.wav2vec2_features(x, sr, fps, tmp_path / "w2v", frames=80).shape == (80, 32)
    with pytest.raises(InputError, match="nowhere"):
        audio.wav2vec2_features(x, sr, fps, tmp_path / "nowhere")


def test_other_formats_are_decoded_by_ffmpeg_and_a_bad_one_names_the_file(tmp_path):
    import subprocess

    import imageio_ffmpeg

    sr = 22050
    t = np.arange(int(1.5 * sr)) / sr
    tone = (0.5 * np.sin(2 * np.pi * 440.0 * t) * (t > 0.5)).astype(np.float32)  # silence, then a tone
    wav = tmp_path / "talk.wav"
    audio.save_wav(wav, tone, sr)
    m4a = tmp_path / "talk.m4a"
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(wav), str(m4a)], check=True)
    samples, rate = audio.load_audio(m4a)
    assert rate == audio.DECODE_RATE_HZ and len(samples) == pytest.approx(1.5 * rate, abs=0.05 * rate)
    half = len(samples) // 3
    assert np.abs(samples[:half // 2]).max() < 0.05 and np.abs(samples[2 * half:]).max() > 0.3
    assert np.array_equal(audio.load_audio(wav)[0], audio.load_wav(wav)[0])  # a WAV is read as before
    bad = tmp_path / "talk.mp3"
    bad.write_bytes(b"not audio at all")
    with pytest.raises(InputError, match="talk.mp3: ffmpeg cannot decode"):
        audio.load_audio(bad)
    with pytest.raises(InputError, match="missing.ogg: audio file not found"):
        audio.load_audio(tmp_path / "missing.ogg")
