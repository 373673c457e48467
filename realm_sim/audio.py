"""Audio front end: WAV reading and writing (other formats decoded by ffmpeg), per-video-frame log-mel and
wav2vec2 features.

Frame k of a clip at `fps` takes its features from a window centred at (k + 0.5) / fps, and a clip
of duration d has T = floor(d * fps) frames (docs/design.md, "Time"), so features line up with motion.
"""

from __future__ import annotations

import functools
import math
import os
import subprocess
import warnings
from fractions import Fraction
from pathlib import Path

import numpy as np
import scipy.io.wavfile
import scipy.signal

from realm_sim.atomic import atomic_path
from realm_sim.errors import InputError

N_MELS = 80
FEATURE_DIM = N_MELS + 1  # 80 log-mel bands + log energy
MEL_FMIN_HZ = 0.0
MEL_FMAX_HZ = 8000.0  # capped at the Nyquist frequency of the file
LOG_FLOOR = 1e-10
WAV2VEC_RATE_HZ = 16000
MIN_SAMPLE_RATE_HZ = 8000  # telephone speech; below it the log-mel bands above 4 kHz would be empty
MAX_SAMPLE_RATE_HZ = 192000  # studio audio; the features' FFT windows grow with the rate
_CHUNK_FRAMES = 2048  # frames per FFT batch (bounds memory on long clips)
DECODE_RATE_HZ = 16000  # non-WAV audio is decoded to mono at this rate


def load_audio(path: str | os.PathLike) -> tuple[np.ndarray, int]:
    """A speaker recording: a WAV as `load_wav` reads it; any other file ffmpeg can read (mp3, m4a, flac,
    the audio track of an mp4 ...) decoded by imageio-ffmpeg's ffmpeg to mono float32 at DECODE_RATE_HZ."""
    path = Path(path)
    if path.suffix.lower() == ".wav":
        return load_wav(path)
    if not path.is_file():
        raise InputError(f"{path}: audio file not found")
    import imageio_ffmpeg

    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-nostdin", "-v", "error", "-i", str(path), "-vn", "-ac", "1",
           "-ar", str(DECODE_RATE_HZ), "-f", "f32le", "-"]
    done = subprocess.run(cmd, capture_output=True)
    if done.returncode != 0:
        reason = done.stderr.decode(errors="replace").strip().splitlines()
        raise InputError(f"{path}: ffmpeg cannot decode its audio ({reason[-1] if reason else 'no reason given'})")
    samples = np.frombuffer(done.stdout, dtype="<f4").astype(np.float32)
    if samples.size == 0:
        raise InputError(f"{path}: no audio samples (a file without an audio track?)")
    if not np.all(np.isfinite(samples)):
        raise InputError(f"{path}: sample {int(np.argmin(np.isfinite(samples)))} is not finite")
    return samples, DECODE_RATE_HZ


def load_wav(path: str | os.PathLike) -> tuple[np.ndarray, int]:
    """Read a PCM or float WAV: (mono float32 samples in [-1, 1], sample_rate_hz); stereo is averaged."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: WAV file not found")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: WAV file is empty")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # scipy only warns on a truncated data chunk
        try:
            rate, data = scipy.io.wavfile.read(path, mmap=False)
        except Exception as err:  # ValueError, struct.error, WavFileWarning: all mean "bad file"
            raise InputError(f"{path}: not a readable WAV file ({err})") from None
    if not MIN_SAMPLE_RATE_HZ <= rate <= MAX_SAMPLE_RATE_HZ:
        raise InputError(f"{path}: sample rate is {rate} Hz (speech audio is read at {MIN_SAMPLE_RATE_HZ} to "
                         f"{MAX_SAMPLE_RATE_HZ} Hz)")
    if data.size == 0:
        raise InputError(f"{path}: WAV file has no samples")
    if data.dtype == np.uint8:
        samples = (data.astype(np.float32) - 128.0) / 128.0
    elif np.issubdtype(data.dtype, np.integer):
        samples = data.astype(np.float32) / float(-np.iinfo(data.dtype).min)
    else:
        samples = data.astype(np.float32)
    if samples.ndim == 2:
        samples = samples.mean(axis=1)
    if not np.all(np.isfinite(samples)):
        raise InputError(f"{path}: sample {int(np.argmin(np.isfinite(samples)))} is not finite")
    return samples.astype(np.float32, copy=False), int(rate)


def save_wav(path: str | os.PathLike, samples: np.ndarray, sample_rate_hz: int) -> None:
    """Write mono 16-bit PCM atomically (clipped to [-1, 1]); the bytes depend only on the samples."""
    pcm = np.round(np.clip(np.asarray(samples, dtype=np.float64), -1.0, 1.0) * 32767.0).astype("<i2")
    with atomic_path(path) as tmp:
        scipy.io.wavfile.write(tmp, int(sample_rate_hz), pcm)


def frames_for_duration(duration_s: float, fps: float) -> int:
    """T = floor(duration * fps), exact for decimal durations (7.3 s at 30 fps is 219 frames, not 218)."""
    return math.floor(Fraction(duration_s).limit_denominator(10**6) * Fraction(fps).limit_denominator(10**6))


def frames_for_samples(n_samples: int, sample_rate_hz: float, fps: float) -> int:
    """Frame count of a clip of `n_samples` at `sample_rate_hz`: floor(n / sr * fps), in exact arithmetic."""
    return math.floor(Fraction(int(n_samples)) * Fraction(fps).limit_denominator(10**6)
                      / Fraction(sample_rate_hz).limit_denominator(10**6))


def _check_rates(sample_rate_hz: float, fps: float) -> None:
    if not (np.isfinite(sample_rate_hz) and MIN_SAMPLE_RATE_HZ <= sample_rate_hz <= MAX_SAMPLE_RATE_HZ):
        raise InputError(f"sample rate must be {MIN_SAMPLE_RATE_HZ} to {MAX_SAMPLE_RATE_HZ} Hz, got {sample_rate_hz}")
    if not (np.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be positive, got {fps}")


@functools.lru_cache(maxsize=16)
def mel_filterbank(sample_rate_hz: float, n_fft: int, n_mels: int = N_MELS) -> np.ndarray:
    """Triangular filters (n_mels x n_fft//2+1, peak 1) evenly spaced on the HTK mel scale (read-only,
    computed once per rate: a stream asks for them every frame)."""
    fmax = min(MEL_FMAX_HZ, sample_rate_hz / 2.0)
    mel = lambda f: 2595.0 * np.log10(1.0 + np.asarray(f) / 700.0)  # noqa: E731
    edges_hz = 700.0 * (10.0 ** (np.linspace(mel(MEL_FMIN_HZ), mel(fmax), n_mels + 2) / 2595.0) - 1.0)
    bins_hz = np.arange(n_fft // 2 + 1) * sample_rate_hz / n_fft
    lo, centre, hi = edges_hz[:-2, None], edges_hz[1:-1, None], edges_hz[2:, None]
    rise = (bins_hz[None, :] - lo) / (centre - lo)
    fall = (hi - bins_hz[None, :]) / (hi - centre)
    bank = np.clip(np.minimum(rise, fall), 0.0, None)
    bank.flags.writeable = False
    return bank


@functools.lru_cache(maxsize=16)
def _filterbank_f32(sample_rate_hz: float, n_fft: int) -> np.ndarray:
    bank = mel_filterbank(sample_rate_hz, n_fft).astype(np.float32)
    bank.flags.writeable = False
    return bank


def mel_band_centres_hz(sample_rate_hz: float, n_mels: int = N_MELS) -> np.ndarray:
    """Centre frequency of each mel band of `mel_filterbank` (Hz)."""
    fmax = min(MEL_FMAX_HZ, sample_rate_hz / 2.0)
    mel_max = 2595.0 * np.log10(1.0 + fmax / 700.0)
    mels = np.linspace(2595.0 * np.log10(1.0 + MEL_FMIN_HZ / 700.0), mel_max, n_mels + 2)[1:-1]
    return 700.0 * (10.0 ** (mels / 2595.0) - 1.0)


def frame_windows(samples: np.ndarray, sample_rate_hz: float, fps: float, k0: int, k1: int,
                  window_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Windows of frames k0..k1-1 ((k1-k0) x N) centred at (k + 0.5) / fps, zero beyond the clip; and the Hann
    window."""
    n = window_samples(window_s, sample_rate_hz)
    centres = np.floor((np.arange(k0, k1) + 0.5) / fps * sample_rate_hz).astype(np.int64)
    starts = centres - n // 2
    pad_left = int(max(0, -starts.min())) if k1 > k0 else 0
    pad_right = int(max(0, starts.max() + n - len(samples))) if k1 > k0 else 0
    padded = np.pad(np.asarray(samples, dtype=np.float32), (pad_left, pad_right))
    idx = (starts + pad_left)[:, None] + np.arange(n)[None, :]
    return padded[idx], scipy.signal.get_window("hann", n, fftbins=True).astype(np.float32)


def audio_features(samples: np.ndarray, sample_rate_hz: float, fps: float,
                   frames: int | None = None, first: int = 0) -> np.ndarray:
    """Per-frame features ((T - first) x 81 float32) of frames first..T-1: 80 log-mel bands (natural log
    of power) and log energy.

    The window is 2 frame periods long (Hann), centred at (k + 0.5) / fps; log energy is the log of
    the windowed mean square. T = floor(duration * fps) unless `frames` is given (the motion's T:
    windows past the end of the audio see silence). Frame k reads samples up to `support_end(k)` only.
    """
    _check_rates(sample_rate_hz, fps)
    samples = np.asarray(samples, dtype=np.float32)
    if samples.ndim != 1:
        raise InputError(f"audio must be mono (1-D), got shape {samples.shape}")
    if frames is None:
        frames = frames_for_samples(len(samples), sample_rate_hz, fps)
    window_s = 2.0 / fps
    n = window_samples(window_s, sample_rate_hz)
    n_fft = 1 << max(8, (n - 1).bit_length())
    fbank = _filterbank_f32(float(sample_rate_hz), n_fft)
    out = np.empty((max(0, frames - first), FEATURE_DIM), dtype=np.float32)
    for k0 in range(first, frames, _CHUNK_FRAMES):
        k1 = min(frames, k0 + _CHUNK_FRAMES)
        win, hann = frame_windows(samples, sample_rate_hz, fps, k0, k1, window_s)
        x = win * hann
        power = np.abs(np.fft.rfft(x, n=n_fft, axis=1)) ** 2
        out[k0 - first:k1 - first, :N_MELS] = np.log(np.maximum(power @ fbank.T, LOG_FLOOR))
        out[k0 - first:k1 - first, N_MELS] = np.log(np.maximum((x ** 2).sum(axis=1) / (hann ** 2).sum(), LOG_FLOOR))
    return out


def window_samples(window_s: float, sample_rate_hz: float) -> int:
    """Samples in an analysis window of `window_s` seconds (at least 2)."""
    return max(2, int(round(window_s * sample_rate_hz)))


def support(k: int, sample_rate_hz: float, fps: float) -> tuple[int, int]:
    """The samples [start, end) that frame k's feature window reads (`frame_windows`): it ends about
    (k + 1.5) / fps seconds in, so a stream can compute frame k once `end` samples are in."""
    n = window_samples(2.0 / fps, sample_rate_hz)
    start = int(np.floor((k + 0.5) / fps * sample_rate_hz)) - n // 2
    return start, start + n


def support_end(k: int, sample_rate_hz: float, fps: float) -> int:
    """The end of frame k's feature support (`support`)."""
    return support(k, sample_rate_hz, fps)[1]


def pitch_hz(samples: np.ndarray, sample_rate_hz: float, fps: float, frames: int | None = None,
             fmin_hz: float = 60.0, fmax_hz: float = 500.0, voicing: float = 0.5) -> np.ndarray:
    """Per-frame fundamental frequency (Hz) by normalised autocorrelation; 0 where unvoiced.

    Same frame rule as `audio_features` (window of 2 frame periods centred at (k + 0.5) / fps). A
    frame is voiced when its autocorrelation peak, relative to lag 0, exceeds `voicing`.
    """
    _check_rates(sample_rate_hz, fps)
    samples = np.asarray(samples, dtype=np.float32)
    if frames is None:
        frames = frames_for_samples(len(samples), sample_rate_hz, fps)
    out = np.zeros(frames, dtype=np.float32)
    for k0 in range(0, frames, _CHUNK_FRAMES):
        k1 = min(frames, k0 + _CHUNK_FRAMES)
        win, hann = frame_windows(samples, sample_rate_hz, fps, k0, k1, 2.0 / fps)
        x = (win - win.mean(axis=1, keepdims=True)) * hann
        n_fft = 1 << (2 * x.shape[1] - 1).bit_length()
        ac = np.fft.irfft(np.abs(np.fft.rfft(x, n=n_fft, axis=1)) ** 2, axis=1)
        ac_win = np.fft.irfft(np.abs(np.fft.rfft(hann, n=n_fft)) ** 2)  # unbias the window's taper
        lo = max(1, int(sample_rate_hz / fmax_hz))
        hi = min(x.shape[1] // 2, int(sample_rate_hz / fmin_hz))
        r = ac[:, lo:hi + 1] / np.maximum(ac[:, :1], LOG_FLOOR) / (ac_win[lo:hi + 1] / ac_win[0])
        best = np.argmax(r, axis=1)
        strength = r[np.arange(k1 - k0), best]
        f0 = sample_rate_hz / (best + lo)
        out[k0:k1] = np.where((strength > voicing) & (ac[:, 0] > LOG_FLOOR), f0, 0.0)
    return out


def resample(samples: np.ndarray, from_hz: float, to_hz: float) -> np.ndarray:
    """Samples at `from_hz` brought to `to_hz` (polyphase, `scipy.signal.resample_poly`); unchanged if equal."""
    rate = Fraction(to_hz).limit_denominator(10**6) / Fraction(from_hz).limit_denominator(10**6)
    return samples if rate == 1 else scipy.signal.resample_poly(samples, rate.numerator, rate.denominator)


def resample_to_frames(values: np.ndarray, times_s: np.ndarray, fps: float, frames: int) -> np.ndarray:
    """Linearly interpolate rows given at `times_s` to the frame times (k + 0.5) / fps."""
    t = (np.arange(frames) + 0.5) / fps
    out = np.empty((frames, values.shape[1]), dtype=np.float32)
    for j in range(values.shape[1]):
        out[:, j] = np.interp(t, times_s, values[:, j])
    return out


def wav2vec2_features(samples: np.ndarray, sample_rate_hz: float, fps: float,
                      model_dir: str | os.PathLike, frames: int | None = None) -> np.ndarray:
    """Per-frame wav2vec2 features (T x hidden_size float32) from a model saved on disk.

    Needs the `wav2vec` extra (transformers). The audio is resampled to 16 kHz and normalised to zero
    mean and unit variance; the model's outputs (one per 320 samples, centred at 320 j + 200) are
    linearly interpolated to the frame centres (k + 0.5) / fps. Never downloads: `model_dir` must
    hold a `config.json` and weights as written by `save_pretrained`.
    """
    _check_rates(sample_rate_hz, fps)
    model_dir = Path(model_dir)
    if not (model_dir / "config.json").is_file():
        raise InputError(f"{model_dir}: no wav2vec2 model here (expected config.json and weights)")
    try:
        import torch
        from transformers import Wav2Vec2Model
    except ImportError:
        raise InputError("wav2vec2 features need the 'wav2vec' extra: pip install 'realm-sim[wav2vec]'") from None
    samples = np.asarray(samples, dtype=np.float32)
    if frames is None:
        frames = frames_for_samples(len(samples), sample_rate_hz, fps)
    x = resample(samples, sample_rate_hz, WAV2VEC_RATE_HZ)
    x = ((x - x.mean()) / np.sqrt(x.var() + 1e-7)).astype(np.float32)
    x = np.pad(x, (0, max(0, 400 - len(x))))  # at least one receptive field
    try:
        model = Wav2Vec2Model.from_pretrained(model_dir, local_files_only=True)
    except Exception as err:
        raise InputError(f"{model_dir}: cannot load the wav2vec2 model ({err})") from None
    model.eval()
    with torch.no_grad():
        hidden = model(torch.from_numpy(x)[None]).last_hidden_state[0].numpy()
    times_s = (np.arange(hidden.shape[0]) * 320 + 200) / WAV2VEC_RATE_HZ
    return resample_to_frames(hidden, times_s, fps, frames)
