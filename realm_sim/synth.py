"""Synthetic dyadic benchmark: speaker audio and motion, a reacting listener, and the hidden truth.

Per clip the speaker talks in spurts (syllable-rate amplitude modulation, a declining pitch contour)
separated by pauses, with emphasis syllables (pitch and energy peaks) and laughter bursts. The
listener sways and drifts its gaze, nods after pause onsets and emphasis, raises its brows after
emphasis and smiles after laughter, each reaction starting `lag_frames` (+-1 frame jitter) after its
cue with a per-listener probability and amplitude, and blinks as a renewal process (some blinks tied
to pause onsets). Everything is drawn from `numpy.random.default_rng` seeded by (seed, clip), and
every file is written without timestamps, so the same seed gives byte-identical folders.

Conventions (the shared detectors' terms, so the truth can be checked from the signals):
- a cue at frame c starts at time c / fps in the audio (emphasis syllable start, end of speech
  before a pause of >= PAUSE_CUE_MIN_S, laughter start);
- a reaction at frame r has m[r] as its first moved frame, so its velocity ||m[r] - m[r-1]|| jumps at r;
- a blink's start_s and duration_s are the times its eyeBlink crosses 0.5 (50% openness) down and up.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import scipy.signal

from realm_sim import audio, constants
from realm_sim.atomic import atomic_path, output_folder
from realm_sim.errors import InputError
from realm_sim.motion import FaceMotion, save_motion_npz

GENERATOR_VERSION = 1
SAMPLE_RATE_HZ = 16000
PAUSE_CUE_MIN_S = 0.45  # silences at least this long start with a pause-onset cue
SHORT_PAUSE_S = (0.12, 0.3)  # hesitations inside a turn: never cues
CUE_SPACING_S = 1.5  # cues are at least this far apart, so reactions do not overlap
SPLIT_FRACTIONS = {"test": 0.15, "ood": 0.15}  # the rest is train
N_SEEN_LISTENERS, N_OOD_LISTENERS, N_SPEAKERS = 8, 4, 10
HEAD_LIMITS_RAD = ((-0.5, 0.3), (-0.5, 0.5), (-0.3, 0.3))  # robot pitch, yaw, roll ranges

B = {name: i for i, name in enumerate(constants.ARKIT_BLENDSHAPES)}


FPS_RANGE = (10.0, 240.0)  # frame rates the generator's timings (2-frame saccades, cue spacing) are meant for
CLIP_S_RANGE = (4.0, 3600.0)  # clip durations, s
MAX_CLIPS = 100_000  # about 1,250 hours at the default durations


@dataclass
class SynthConfig:
    clips: int = 240
    seed: int = 0
    lag_frames: int = 8
    fps: float = 30.0
    duration_s: tuple[float, float] = (30.0, 60.0)
    sample_rate_hz: int = SAMPLE_RATE_HZ


@dataclass
class Speaker:
    speaker_id: str
    f0_hz: float
    syllable_rate_hz: float
    spurt_s: float
    level: float
    emphasis_per_s: float
    laughter_prob: float
    jaw_gain: float
    bob_rad: float


@dataclass
class Listener:
    listener_id: str
    amplitude: float
    reactivity: float
    nod_rad: float
    smile: float
    brow: float
    blink_rate_bpm: float
    blink_duration_s: float
    pause_blink_prob: float
    sway_rad: float
    gaze: float
    pose_offset_rad: tuple[float, float, float]
    rest_smile: float


# --- deterministic files ------------------------------------------------------------------------

def save_json(path: str | Path, obj: dict) -> None:
    with atomic_path(path) as tmp:
        Path(tmp).write_text(json.dumps(obj, indent=2) + "\n")


# --- identities ---------------------------------------------------------------------------------

def make_speakers(rng: np.random.Generator) -> list[Speaker]:
    return [Speaker(f"spk{i:02d}", f0_hz=float(rng.uniform(95, 230)), syllable_rate_hz=float(rng.uniform(3.8, 5.5)),
                    spurt_s=float(rng.uniform(2.0, 4.0)), level=float(rng.uniform(0.18, 0.3)),
                    emphasis_per_s=float(rng.uniform(0.2, 0.35)), laughter_prob=float(rng.uniform(0.08, 0.2)),
                    jaw_gain=float(rng.uniform(0.35, 0.6)), bob_rad=float(rng.uniform(0.02, 0.05)))
            for i in range(N_SPEAKERS)]


def make_listeners(rng: np.random.Generator, n: int, prefix: str) -> list[Listener]:
    out = []
    for i in range(n):
        amp = float(rng.uniform(0.7, 1.3))
        out.append(Listener(
            f"{prefix}{i:02d}", amplitude=amp, reactivity=float(rng.uniform(0.65, 0.95)),
            nod_rad=float(amp * rng.uniform(0.06, 0.11)), smile=float(amp * rng.uniform(0.35, 0.6)),
            brow=float(amp * rng.uniform(0.25, 0.5)), blink_rate_bpm=float(rng.uniform(12.0, 17.5)),
            blink_duration_s=float(rng.uniform(0.26, 0.32)), pause_blink_prob=float(rng.uniform(0.2, 0.45)),
            sway_rad=float(amp * rng.uniform(0.012, 0.025)), gaze=float(rng.uniform(0.1, 0.25)),
            pose_offset_rad=tuple(float(v) for v in rng.uniform([-0.05, -0.08, -0.03], [0.05, 0.08, 0.03])),
            rest_smile=float(rng.uniform(0.0, 0.12))))
    return out


def identities(seed: int) -> tuple[list[Speaker], list[Listener]]:
    """The benchmark's speakers and listeners (seen ones, then out-of-domain ones) for `seed`."""
    rng = np.random.default_rng([seed, 2**31 - 1])
    speakers = make_speakers(rng)
    return speakers, make_listeners(rng, N_SEEN_LISTENERS, "lst") + make_listeners(rng, N_OOD_LISTENERS, "ood")


def clip_speaker(seed: int, index: int, speakers: list[Speaker]) -> Speaker:
    """The speaker of clip `index`."""
    return speakers[int(np.random.default_rng([seed, index, 1]).integers(N_SPEAKERS))]


# --- the speaker's timeline and waveform ----------------------------------------------------------

def speaker_timeline(rng: np.random.Generator, spk: Speaker, frames: int, fps: float) -> dict:
    """Talk spurts (as syllables), laughter bursts and cues, all on frame boundaries.

    Every silence of PAUSE_CUE_MIN_S or more starts with a pause-onset cue, and cues are at least
    CUE_SPACING_S apart (a turn goes on talking until the spacing allows its pause).
    """
    syllables, laughs, cues = [], [], []  # (start, end, emphasis), (start, end), (frame, type)
    spacing = int(np.ceil(CUE_SPACING_S * fps))
    min_pause = int(np.ceil(PAUSE_CUE_MIN_S * fps)) + 1
    last_cue = -10**9
    f = int(round(rng.uniform(0.3, 1.0) * fps))

    def add_syllable(f: int, allow_emphasis: bool) -> int:
        nonlocal last_cue
        length = max(3, int(round(fps / spk.syllable_rate_hz * rng.uniform(0.75, 1.3))))
        emph = bool(allow_emphasis and f - last_cue >= spacing
                    and rng.random() < 1.6 * spk.emphasis_per_s / spk.syllable_rate_hz)
        if emph:
            length = int(round(length * 1.3))
            cues.append((f, "emphasis"))
            last_cue = f
        syllables.append((f, min(frames, f + length), emph))
        return f + length

    while f < frames - 2 * fps:
        spurt_end = f + int(round(rng.uniform(0.6, 1.4) * spk.spurt_s * fps))
        while f < min(spurt_end, frames - 2 * fps):
            f = add_syllable(f, allow_emphasis=spurt_end - f > 0.5 * fps)
            if rng.random() < 0.12 and f < spurt_end:  # a hesitation inside the turn: never a cue
                f += int(round(rng.uniform(*SHORT_PAUSE_S) * fps))
        if rng.random() < spk.laughter_prob and f - last_cue >= spacing and f < frames - 4 * fps:
            start = f + int(round(rng.uniform(0.15, 0.3) * fps))
            f = start + int(round(rng.uniform(0.6, 1.2) * fps))
            laughs.append((start, f))
            cues.append((start, "laughter"))
            last_cue = start
        while f - last_cue < spacing and f < frames - min_pause:  # talk on until a cue may follow
            f = add_syllable(f, allow_emphasis=False)
        if f >= frames - min_pause:  # no room for a pause: talk to the end
            while f < frames:
                f = add_syllable(f, allow_emphasis=False)
            break
        cues.append((f, "pause_onset"))
        last_cue = f
        f += int(np.clip(rng.lognormal(np.log(0.8), 0.45) * fps, min_pause, 2.5 * fps))
    return {"syllables": syllables, "laughs": laughs, "cues": sorted(cues)}


def synthesize_speech(rng: np.random.Generator, spk: Speaker, timeline: dict, frames: int, fps: float,
                      sr: int) -> tuple[np.ndarray, np.ndarray]:
    """The waveform (n samples, float32) and the speech envelope at frame times (frames)."""
    n = int(np.ceil(frames * sr / fps))
    t = np.arange(n) / sr
    env = np.zeros(n)
    f0 = np.full(n, spk.f0_hz)
    syl = timeline["syllables"]
    if syl:
        starts = np.array([s for s, _, _ in syl]) / fps
        ends = np.array([e for _, e, _ in syl]) / fps
        emph = np.array([e for _, _, e in syl])
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(syl) - 1)
        inside = (t >= starts[idx]) & (t < ends[idx])
        u = np.clip((t - starts[idx]) / (ends[idx] - starts[idx]), 0.0, 1.0)
        gain = np.where(emph, 2.0, 1.0) * rng.uniform(0.75, 1.1, len(syl))
        shape = 0.12 + 0.88 * np.sin(np.pi * np.sqrt(u))
        env = np.where(inside, gain[idx] * shape, 0.0)
        # Pitch: per-syllable offsets, a slow declination, a rise-fall inside each syllable, emphasis peaks.
        offsets = 1.0 + 0.05 * rng.standard_normal(len(syl))
        decline = 1.08 - 0.16 * ((t * 0.25) % 1.0)
        f0 = spk.f0_hz * offsets[idx] * decline * (1.0 + 0.05 * np.sin(np.pi * u)) * np.where(emph[idx], 1.4, 1.0)
    phase = 2.0 * np.pi * np.cumsum(f0) / sr
    two_cos, s_prev, s_k = 2.0 * np.cos(phase), np.zeros(n), np.sin(phase)
    voiced = s_k.copy()
    for k in range(2, 11):  # sin(k phase) by the Chebyshev recurrence: 10 harmonics, 1/k roll-off
        s_prev, s_k = s_k, two_cos * s_k - s_prev
        voiced += s_k / k
    noise = rng.standard_normal(n)
    speech = env * (0.8 * voiced + 0.15 * noise)
    for start, end in timeline["laughs"]:  # "ha" pulses: breathy, high and falling pitch
        i0, i1 = int(np.ceil(start * sr / fps)), min(n, int(np.ceil(end * sr / fps)))
        tl = np.arange(i1 - i0) / sr
        pulse_hz = rng.uniform(4.0, 5.0)
        pulse = np.clip(np.sin(np.pi * ((tl * pulse_hz) % 1.0) / 0.7), 0.0, None) * ((tl * pulse_hz) % 1.0 < 0.7)
        pitch = spk.f0_hz * 1.7 * (1.0 - 0.25 * tl / max(tl[-1], 1e-3))
        ph = 2.0 * np.pi * np.cumsum(pitch) / sr
        burst = 0.5 * np.sin(ph) + 0.25 * np.sin(2 * ph) + 0.6 * noise[i0:i1]
        speech[i0:i1] += 1.5 * pulse * burst
    samples = spk.level * speech / 2.0 + 1e-3 * rng.standard_normal(n)
    env_frames = np.interp((np.arange(frames) + 0.5) / fps, t, env)
    return samples.astype(np.float32), env_frames


# --- motion --------------------------------------------------------------------------------------

def _tau(frames: int, fps: float, r: int) -> np.ndarray:
    """Time since a reaction starting at frame r, such that m[r] is its first moved frame."""
    return (np.arange(frames) - r + 1) / fps


def _pulse(tau: np.ndarray, rise_s: float, hold_s: float, fall_s: float) -> np.ndarray:
    """0 -> 1 (quarter sine, fast start) -> hold -> 1 -> 0 (raised cosine); 0 outside."""
    out = np.zeros_like(tau)
    a = (tau > 0) & (tau <= rise_s)
    out[a] = np.sin(0.5 * np.pi * tau[a] / rise_s)
    out[(tau > rise_s) & (tau <= rise_s + hold_s)] = 1.0
    c = (tau > rise_s + hold_s) & (tau < rise_s + hold_s + fall_s)
    out[c] = 0.5 * (1.0 + np.cos(np.pi * (tau[c] - rise_s - hold_s) / fall_s))
    return out


def _nod(tau: np.ndarray, dip_s: float, dips: int) -> np.ndarray:
    """Head-pitch nod (unit amplitude, down = negative): one or two dips of `dip_s`, the second smaller."""
    out = np.zeros_like(tau)
    for d, gain in zip(range(dips), (1.0, 0.55)):
        m = (tau > d * dip_s) & (tau <= (d + 1) * dip_s)
        out[m] = -gain * np.sin(np.pi * (tau[m] - d * dip_s) / dip_s)
    return out


def _smooth_noise(rng: np.random.Generator, frames: int, fps: float, cutoff_hz: float, dims: int) -> np.ndarray:
    """Low-pass Gaussian noise (frames x dims) with unit standard deviation per column."""
    sos = scipy.signal.butter(2, cutoff_hz, fs=fps, output="sos")
    x = scipy.signal.sosfiltfilt(sos, rng.standard_normal((frames + 2 * int(fps * 4), dims)), axis=0)
    x = x[int(fps * 4):int(fps * 4) + frames]
    return x / np.maximum(x.std(axis=0, keepdims=True), 1e-9)


def _gaze(rng: np.random.Generator, frames: int, fps: float, spread: float, out: np.ndarray) -> None:
    """Fixations with quick saccades plus drift, written into the eyeLook blendshapes of `out`."""
    gaze = np.zeros((frames, 2))  # yaw (+ = to the face's left), pitch (+ = up)
    k = 0
    target = np.zeros(2)
    while k < frames:
        nxt = min(frames, k + int(rng.uniform(0.6, 3.0) * fps))
        new = np.clip(rng.normal(0.0, spread, 2), -0.5, 0.5)
        ramp = np.clip((np.arange(nxt - k) + 1) / 2.0, 0.0, 1.0)[:, None]  # 2-frame saccade
        gaze[k:nxt] = target + (new - target) * ramp
        target, k = new, nxt
    gaze += 0.03 * _smooth_noise(rng, frames, fps, 0.5, 2)
    yaw, pitch = gaze[:, 0], gaze[:, 1]
    out[:, B["eyeLookOutLeft"]] = out[:, B["eyeLookInRight"]] = np.clip(yaw, 0, 1)
    out[:, B["eyeLookInLeft"]] = out[:, B["eyeLookOutRight"]] = np.clip(-yaw, 0, 1)
    out[:, B["eyeLookUpLeft"]] = out[:, B["eyeLookUpRight"]] = np.clip(pitch, 0, 1)
    out[:, B["eyeLookDownLeft"]] = out[:, B["eyeLookDownRight"]] = np.clip(-pitch, 0, 1)


def _blink(rng: np.random.Generator, start_s: float, duration_s: float, base: float) -> dict:
    """Shape of one blink whose eyeBlink crosses 0.5 at start_s (down) and start_s + duration_s (up)."""
    peak = rng.uniform(0.9, 1.0)
    c = (0.5 - base) / (peak - base)  # the crossing on the unit shape
    close_s = rng.uniform(0.07, 0.1)
    open_s = close_s * rng.uniform(2.2, 3.2)
    u_close = np.arccos(1.0 - 2.0 * c) / np.pi  # share of the closing before the crossing
    v_open = np.arccos(2.0 * c - 1.0) / np.pi  # share of the opening before the crossing
    hold_s = duration_s - close_s * (1.0 - u_close) - open_s * v_open
    if hold_s < 0:  # too short for this closing speed: shorten both phases
        scale = duration_s / (close_s * (1.0 - u_close) + open_s * v_open)
        close_s, open_s, hold_s = close_s * scale, open_s * scale, 0.0
    return {"t0": start_s - close_s * u_close, "close_s": close_s, "hold_s": hold_s, "open_s": open_s,
            "peak": peak, "start_s": start_s, "duration_s": duration_s}


def _blink_signal(blinks: list[dict], frames: int, fps: float, base: float) -> np.ndarray:
    """eyeBlink at the frame times: base + (peak - base) x (raised-cosine close, hold, raised-cosine open)."""
    t = np.arange(frames) / fps
    out = np.full(frames, base)
    for b in blinks:
        u = t - b["t0"]
        s = np.zeros(frames)
        a = (u > 0) & (u <= b["close_s"])
        s[a] = 0.5 * (1.0 - np.cos(np.pi * u[a] / b["close_s"]))
        s[(u > b["close_s"]) & (u <= b["close_s"] + b["hold_s"])] = 1.0
        o = (u > b["close_s"] + b["hold_s"]) & (u < b["close_s"] + b["hold_s"] + b["open_s"])
        s[o] = 0.5 * (1.0 + np.cos(np.pi * (u[o] - b["close_s"] - b["hold_s"]) / b["open_s"]))
        out += (b["peak"] - base) * s
    return out


def blink_schedule(rng: np.random.Generator, rate_bpm: float, duration_s: float, clip_s: float,
                   tied_s: list[float], base: float) -> list[dict]:
    """Blinks of a renewal process (gamma intervals, shape 3) plus blinks tied to given times.

    A renewal blink within 0.8 s of a tied one is dropped; every blink lies inside the clip.
    """
    mean_gap = 60.0 / rate_bpm
    times, t = [], rng.uniform(0.2, mean_gap)
    while t < clip_s:
        times.append((t, None))
        t += max(0.6, rng.gamma(3.0, mean_gap / 3.0))
    times = [(s, None) for s, _ in times if all(abs(s - x) > 0.8 for x in tied_s)]
    times += [(s, i) for i, s in enumerate(tied_s)]
    out = []
    for start, tied in sorted(times):
        dur = float(np.clip(rng.normal(duration_s, 0.035), 0.2, 0.42))
        b = _blink(rng, start, dur, base)
        if b["t0"] > 0.1 and b["t0"] + b["close_s"] + b["hold_s"] + b["open_s"] < clip_s - 0.1 and (
                not out or start > out[-1]["start_s"] + out[-1]["duration_s"] + 0.3):
            b["tied_to_cue"] = tied
            out.append(b)
    return out


# The channel that shows each reaction type (as `listener_motion` draws it) and the sign of its rise:
# (motion block, column in that block, sign); a nod dips the head's pitch.
REACTION_CHANNELS = {"brow_raise": ("expression", B["browInnerUp"], 1.0),
                     "smile": ("expression", B["mouthSmileLeft"], 1.0), "nod": ("pose", 0, -1.0)}
# Every blendshape that `listener_motion` moves in a brow raise or a smile.
REACTING_BLENDSHAPES = ("browInnerUp", "browOuterUpLeft", "browOuterUpRight", "eyeWideLeft", "eyeWideRight",
                        "mouthSmileLeft", "mouthSmileRight", "cheekSquintLeft", "cheekSquintRight", "eyeSquintLeft",
                        "eyeSquintRight")


def listener_motion(rng: np.random.Generator, lst: Listener, cues: list[tuple[int, str]], frames: int,
                    fps: float, lag_frames: int) -> tuple[np.ndarray, np.ndarray, list[dict], list[dict]]:
    """(blendshapes T x 52, head T x 3 rad, reactions, blinks) of a listener reacting to the cues."""
    x = np.zeros((frames, 52))
    head = np.asarray(lst.pose_offset_rad) + lst.sway_rad * np.array([1.0, 1.3, 0.6]) * _smooth_noise(
        rng, frames, fps, 0.3, 3)
    _gaze(rng, frames, fps, lst.gaze, x)
    x[:, [B["mouthSmileLeft"], B["mouthSmileRight"]]] = lst.rest_smile + 0.02 * _smooth_noise(rng, frames, fps, 0.2, 1)
    x[:, B["mouthClose"]] = 0.05
    x[:, B["jawOpen"]] = 0.03 + 0.01 * _smooth_noise(rng, frames, fps, 0.3, 1)[:, 0]
    x[:, [B["browDownLeft"], B["browDownRight"]]] = 0.05 + 0.02 * _smooth_noise(rng, frames, fps, 0.3, 1)
    reactions, tied_s = [], []
    for i, (c, kind) in enumerate(cues):
        wanted = {"pause_onset": [("nod", 0.85)], "emphasis": [("nod", 1.0), ("brow_raise", 0.8)],
                  "laughter": [("smile", 1.1)]}[kind]
        for reaction, weight in wanted:
            if rng.random() >= min(1.0, lst.reactivity * weight):
                continue
            lag = lag_frames + int(rng.choice([-1, 0, 0, 1]))
            r = c + lag
            if r >= frames - 1:
                continue
            tau = _tau(frames, fps, r)
            gain = lst.amplitude * rng.uniform(0.7, 1.3)
            if reaction == "nod":
                head[:, 0] += lst.nod_rad / lst.amplitude * gain * _nod(tau, rng.uniform(0.25, 0.35),
                                                                        1 + int(rng.random() < 0.35))
            elif reaction == "brow_raise":
                p = lst.brow / lst.amplitude * gain * _pulse(tau, 0.12, rng.uniform(0.25, 0.5), 0.5)
                x[:, B["browInnerUp"]] += p
                x[:, [B["browOuterUpLeft"], B["browOuterUpRight"]]] += 0.8 * p[:, None]
                x[:, [B["eyeWideLeft"], B["eyeWideRight"]]] += 0.25 * p[:, None]
            else:
                p = lst.smile / lst.amplitude * gain * _pulse(tau, 0.25, rng.uniform(0.8, 1.6), 0.6)
                x[:, [B["mouthSmileLeft"], B["mouthSmileRight"]]] += p[:, None]
                x[:, [B["cheekSquintLeft"], B["cheekSquintRight"]]] += 0.5 * p[:, None]
                x[:, [B["eyeSquintLeft"], B["eyeSquintRight"]]] += 0.3 * p[:, None]
            reactions.append({"type": reaction, "cue": i, "frame": int(r), "time_s": r / fps, "lag_frames": lag})
        if kind == "pause_onset" and rng.random() < lst.pause_blink_prob:
            tied_s.append((c + lag_frames) / fps + rng.uniform(0.05, 0.2))
    base = rng.uniform(0.03, 0.1)
    blinks = blink_schedule(rng, lst.blink_rate_bpm, lst.blink_duration_s, frames / fps, tied_s, base)
    eye = _blink_signal(blinks, frames, fps, base) + 0.004 * _smooth_noise(rng, frames, fps, 1.0, 1)[:, 0]
    x[:, B["eyeBlinkLeft"]] = x[:, B["eyeBlinkRight"]] = eye
    blink_truth = [{"start_s": round(b["start_s"], 6), "duration_s": round(b["duration_s"], 6),
                    "tied_to_cue": None if b["tied_to_cue"] is None else int(b["tied_to_cue"])} for b in blinks]
    return np.clip(x, 0.0, 1.0), _clip_head(head), reactions, blink_truth


def _clip_head(head: np.ndarray) -> np.ndarray:
    lo, hi = np.array(HEAD_LIMITS_RAD).T
    return np.clip(head, lo, hi)


def speaker_motion(rng: np.random.Generator, spk: Speaker, timeline: dict, env_frames: np.ndarray,
                   frames: int, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Speaker blendshapes and head driven loosely by their own speech: jaw with energy, bobs at emphasis."""
    x = np.zeros((frames, 52))
    jaw = np.clip(spk.jaw_gain * env_frames / 1.2 + 0.02 * _smooth_noise(rng, frames, fps, 2.0, 1)[:, 0], 0, 1)
    x[:, B["jawOpen"]] = jaw
    x[:, [B["mouthLowerDownLeft"], B["mouthLowerDownRight"]]] = 0.4 * jaw[:, None]
    x[:, B["mouthFunnel"]] = np.clip(0.15 * _smooth_noise(rng, frames, fps, 3.0, 1)[:, 0], 0, 1) * (jaw > 0.1)
    head = 0.025 * np.array([1.0, 1.5, 0.6]) * _smooth_noise(rng, frames, fps, 0.4, 3)
    _gaze(rng, frames, fps, 0.15, x)
    for c, kind in timeline["cues"]:
        tau = _tau(frames, fps, c)
        if kind == "emphasis":
            head[:, 0] += spk.bob_rad * _nod(tau, 0.25, 1)
            p = 0.3 * _pulse(tau, 0.1, 0.2, 0.3)
            x[:, B["browInnerUp"]] += p
            x[:, [B["browOuterUpLeft"], B["browOuterUpRight"]]] += 0.7 * p[:, None]
    for start, end in timeline["laughs"]:
        p = 0.6 * _pulse(_tau(frames, fps, start), 0.15, (end - start) / fps, 0.5)
        x[:, [B["mouthSmileLeft"], B["mouthSmileRight"]]] += p[:, None]
        x[:, [B["cheekSquintLeft"], B["cheekSquintRight"]]] += 0.5 * p[:, None]
    base = 0.05
    blinks = blink_schedule(rng, 20.0, 0.27, frames / fps, [], base)
    x[:, B["eyeBlinkLeft"]] = x[:, B["eyeBlinkRight"]] = _blink_signal(blinks, frames, fps, base)
    return np.clip(x, 0.0, 1.0), _clip_head(head)


# --- clips and the data set ----------------------------------------------------------------------

def plan_splits(config: SynthConfig) -> list[tuple[str, str, int]]:
    """(clip_id, split, listener index) per clip: test and ood about 15% each, the rest train."""
    n = config.clips
    if not 3 <= n <= MAX_CLIPS:
        raise InputError(f"--clips must be 3 (one per split: train, test, ood) to {MAX_CLIPS}, got {n}")
    n_test = max(1, int(round(SPLIT_FRACTIONS["test"] * n)))
    n_ood = max(1, int(round(SPLIT_FRACTIONS["ood"] * n)))
    n_train = n - n_test - n_ood
    seen = min(N_SEEN_LISTENERS, n_train)  # every test listener also appears in train
    plan = []
    for i in range(n):
        if i < n_train:
            split, listener = "train", i % seen
        elif i < n_train + n_test:
            split, listener = "test", (i - n_train) % seen
        else:
            split, listener = "ood", N_SEEN_LISTENERS + (i - n_train - n_test) % N_OOD_LISTENERS
        plan.append((f"clip_{i:04d}", split, listener))
    return plan


def _clip_timeline(config: SynthConfig, index: int, speaker: Speaker) -> tuple:
    """(rng, frames, the speaker's timeline) of clip `index`, the rng left where the speech draws from it."""
    rng = np.random.default_rng([config.seed, index])
    frames = int(round(rng.uniform(*config.duration_s) * config.fps))
    return rng, frames, speaker_timeline(rng, speaker, frames, config.fps)


def generate_clip(config: SynthConfig, index: int, speaker: Speaker, listener: Listener) -> dict:
    """One clip's arrays and truth, drawn from the rng seeded by (seed, index)."""
    rng, frames, timeline = _clip_timeline(config, index, speaker)
    fps = config.fps
    samples, env = synthesize_speech(rng, speaker, timeline, frames, fps, config.sample_rate_hz)
    spk_x, spk_r = speaker_motion(rng, speaker, timeline, env, frames, fps)
    lst_x, lst_r, reactions, blinks = listener_motion(rng, listener, timeline["cues"], frames, fps,
                                                      config.lag_frames)
    duration_s = frames / fps
    truth = {
        "fps": fps, "frames": frames, "duration_s": duration_s, "lag_frames": config.lag_frames,
        "lag_jitter_frames": [-1, 1], "speaker_id": speaker.speaker_id, "listener_id": listener.listener_id,
        "cues": [{"type": kind, "frame": int(c), "time_s": c / fps} for c, kind in timeline["cues"]],
        "reactions": reactions,
        "laughter": [{"start_s": s / fps, "end_s": e / fps} for s, e in timeline["laughs"]],
        "blinks": blinks,
        "blink_rate_bpm": 60.0 * len(blinks) / duration_s,
        "blink_duration_ms": 1000.0 * float(np.mean([b["duration_s"] for b in blinks])) if blinks else None,
    }
    return {"samples": samples, "speaker": (spk_x, spk_r), "listener": (lst_x, lst_r), "truth": truth}


def redraw_listener(config: SynthConfig, index: int, speaker: Speaker, listener: Listener, draws: int,
                    seed: int = 0) -> np.ndarray:
    """Blendshapes (draws x T x 52) of clip `index`'s listener drawn anew `draws` times against the same
    speaker (timeline, cues, lag): samples of the listener's distribution given everything the speaker
    does, the clip's own listener motion being one more. Draw d uses the rng seeded (config.seed, index,
    seed, d)."""
    _, frames, timeline = _clip_timeline(config, index, speaker)
    return np.stack([listener_motion(np.random.default_rng([config.seed, index, seed, d]), listener, timeline["cues"],
                                     frames, config.fps, config.lag_frames)[0] for d in range(draws)])


def write_clip(folder: Path, clip: dict, config: SynthConfig) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    audio.save_wav(folder / "speaker.wav", clip["samples"], config.sample_rate_hz)
    save_motion_npz(folder / "speaker.npz", FaceMotion(*clip["speaker"], config.fps))
    save_motion_npz(folder / "listener.npz", FaceMotion(*clip["listener"], config.fps))
    save_json(folder / "truth.json", clip["truth"])


def summarize(truths: dict[str, list[dict]], config: SynthConfig) -> dict:
    """Clips, hours, blink rate and duration, cue and reaction counts, lag histogram (from the truth)."""
    all_t = [t for ts in truths.values() for t in ts]
    seconds = sum(t["duration_s"] for t in all_t)
    blinks = [b for t in all_t for b in t["blinks"]]
    lags: dict[str, int] = {}
    for t in all_t:
        for r in t["reactions"]:
            lags[str(r["lag_frames"])] = lags.get(str(r["lag_frames"]), 0) + 1
    count = lambda key: {k: sum(1 for t in all_t for e in t[key] if e["type"] == k)  # noqa: E731
                         for k in sorted({e["type"] for t in all_t for e in t[key]})}
    return {
        "clips": len(all_t), "hours": round(seconds / 3600.0, 4),
        "splits": {s: {"clips": len(ts), "hours": round(sum(t["duration_s"] for t in ts) / 3600.0, 4),
                       "listeners": sorted({t["listener_id"] for t in ts}),
                       "speakers": sorted({t["speaker_id"] for t in ts})} for s, ts in truths.items()},
        "blink_rate_bpm": round(60.0 * len(blinks) / seconds, 3),
        "blink_duration_ms": round(1000.0 * float(np.mean([b["duration_s"] for b in blinks])), 3) if blinks else None,
        "blinks_tied_to_pauses": sum(1 for b in blinks if b["tied_to_cue"] is not None),
        "cues": count("cues"), "reactions": count("reactions"),
        "lag_frames": config.lag_frames,
        "lag_histogram": {k: lags[k] for k in sorted(lags, key=int)},
    }


def generate_dataset(config: SynthConfig, out_dir: str | Path, overwrite: bool = False, progress=None) -> dict:
    """Write the whole benchmark to `out_dir` (atomically) and return dataset.json's content."""
    if not FPS_RANGE[0] <= config.fps <= FPS_RANGE[1]:
        raise InputError(f"--fps must be between {FPS_RANGE[0]:g} and {FPS_RANGE[1]:g}, got {config.fps}")
    lo, hi = config.duration_s
    if not (CLIP_S_RANGE[0] <= lo <= hi <= CLIP_S_RANGE[1]):
        raise InputError(f"--duration-s must be MIN MAX with {CLIP_S_RANGE[0]:g} <= MIN <= MAX <= "
                         f"{CLIP_S_RANGE[1]:g}, got {lo} {hi}")
    if not 0 <= config.lag_frames <= 2 * config.fps:
        raise InputError(f"--lag-frames must be between 0 and {int(2 * config.fps)}, got {config.lag_frames}")
    speakers, listeners = identities(config.seed)
    plan = plan_splits(config)
    truths: dict[str, list[dict]] = {"train": [], "test": [], "ood": []}
    splits: dict[str, list[str]] = {"train": [], "test": [], "ood": []}
    with output_folder(out_dir, overwrite=overwrite) as tmp:
        for index, (clip_id, split, li) in enumerate(plan):
            clip = generate_clip(config, index, clip_speaker(config.seed, index, speakers), listeners[li])
            clip["truth"]["clip_id"] = clip_id
            write_clip(Path(tmp) / split / clip_id, clip, config)
            truths[split].append(clip["truth"])
            splits[split].append(clip_id)
            if progress:
                progress(index + 1, len(plan))
        meta = {
            "name": f"realm-sim synthetic dyadic benchmark (seed {config.seed})", "format": "realm-sim-synth",
            "fps": config.fps, "preset": "robot", "sample_rate_hz": config.sample_rate_hz,
            "splits": splits,
            "generator": {"version": GENERATOR_VERSION, **asdict(config)},
            "speakers": [asdict(s) for s in speakers], "listeners": [asdict(x) for x in listeners],
            "summary": summarize(truths, config),
        }
        meta["generator"]["duration_s"] = list(config.duration_s)
        save_json(Path(tmp) / "dataset.json", meta)
    return meta
