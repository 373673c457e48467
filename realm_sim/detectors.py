"""Shared detectors (docs/evaluation.md): eye openness, blinks, reaction onsets, gate analyses, speech cues.

One implementation serves the data generator's checks, the evaluation and the tuning. Frame
conventions: velocity at frame k is the norm of m[k] - m[k-1] (0 at k = 0); times are k / fps.
"""

from __future__ import annotations

import numpy as np
import scipy.signal
import scipy.stats

from realm_sim import audio, constants
from realm_sim.errors import InputError

BLINK_THRESHOLD = 0.5  # openness below half of neutral
BLINK_MIN_FRAMES = 2
ONSET_STD_FACTOR = 0.5  # onset: velocity crosses mean + 0.5 std upward

_BLINK_LEFT = constants.ARKIT_BLENDSHAPES.index("eyeBlinkLeft")
_BLINK_RIGHT = constants.ARKIT_BLENDSHAPES.index("eyeBlinkRight")


# --- eye openness -------------------------------------------------------------------------------

def eye_openness_from_blendshapes(blendshapes: np.ndarray, eye: str = "both") -> np.ndarray:
    """Openness 1 - eyeBlink (T) from T x 52 ARKit blendshapes; `eye` is left, right or both (mean)."""
    b = np.asarray(blendshapes, dtype=np.float64)
    if b.ndim != 2 or b.shape[1] != len(constants.ARKIT_BLENDSHAPES):
        raise InputError(f"blendshapes must be T x 52, got shape {b.shape}")
    columns = {"left": [_BLINK_LEFT], "right": [_BLINK_RIGHT], "both": [_BLINK_LEFT, _BLINK_RIGHT]}
    if eye not in columns:
        raise InputError(f"eye must be left, right or both, got {eye!r}")
    return 1.0 - b[:, columns[eye]].mean(axis=1)


def eye_openness_from_channel(q: np.ndarray, q_min: float, q0: float) -> np.ndarray:
    """Openness (T) of an upper-lid channel: 0 at closed (q_min), 1 at neutral (q0), clipped to [0, 1]."""
    if not q0 > q_min:
        raise InputError(f"upper-lid neutral q0={q0} must lie above q_min={q_min}")
    return np.clip((np.asarray(q, dtype=np.float64) - q_min) / (q0 - q_min), 0.0, 1.0)


def eye_openness_from_pixels(counts: np.ndarray) -> np.ndarray:
    """Openness (T) from visible eyeball pixel counts of one eye per frame, divided by the clip's median."""
    c = np.asarray(counts, dtype=np.float64)
    median = float(np.median(c)) if c.size else 0.0
    if median <= 0:
        raise InputError("eye pixel counts: the clip's median is 0 (eye never visible)")
    return c / median


# --- blinks ------------------------------------------------------------------------------------

def detect_blinks(openness: np.ndarray, fps: float, threshold: float = BLINK_THRESHOLD,
                  min_frames: int = BLINK_MIN_FRAMES) -> list[tuple[float, float]]:
    """Blinks as (start_s, duration_s): runs of >= `min_frames` frames with openness below `threshold`.

    Start and end are the threshold crossings, linearly interpolated between the frames either side
    (a run touching the clip's edge starts or ends at that edge).
    """
    o = np.asarray(openness, dtype=np.float64)
    below = np.concatenate([[False], o < threshold, [False]])
    edges = np.flatnonzero(np.diff(below.astype(np.int8)))
    blinks = []
    for i, j in zip(edges[::2], edges[1::2] - 1):  # run covers frames i..j
        if j - i + 1 < min_frames:
            continue
        start = i - 1 + (o[i - 1] - threshold) / (o[i - 1] - o[i]) if i > 0 else 0.0
        end = j + (threshold - o[j]) / (o[j + 1] - o[j]) if j + 1 < len(o) else float(len(o) - 1)
        blinks.append((start / fps, (end - start) / fps))
    return blinks


def blink_rate_bpm(blinks: list, duration_s: float) -> float:
    """Blinks per minute over a clip (or clips) of total `duration_s`."""
    if duration_s <= 0:
        raise InputError(f"duration must be positive, got {duration_s}")
    return 60.0 * len(blinks) / duration_s


def blink_statistics(openness_per_clip: list[np.ndarray], fps: float) -> dict:
    """Pooled blink count, rate (per minute) and mean duration (ms) over clips."""
    blinks = [b for o in openness_per_clip for b in detect_blinks(o, fps)]
    duration_s = sum(len(o) for o in openness_per_clip) / fps
    durations_ms = [1000.0 * d for _, d in blinks]
    return {"blinks": len(blinks), "rate_bpm": blink_rate_bpm(blinks, duration_s),
            "duration_ms": float(np.mean(durations_ms)) if durations_ms else float("nan")}


# --- reaction onsets ---------------------------------------------------------------------------

def motion_velocity(motion_block: np.ndarray) -> np.ndarray:
    """Per-frame speed (T): norm over the block of m[k] - m[k-1], 0 at the first frame."""
    m = np.asarray(motion_block, dtype=np.float64)
    if m.ndim == 1:
        m = m[:, None]
    if m.ndim != 2 or m.shape[0] == 0:
        raise InputError(f"motion block must be T x d, got shape {m.shape}")
    return np.concatenate([[0.0], np.linalg.norm(np.diff(m, axis=0), axis=1)])


def reaction_onsets(motion_block: np.ndarray, std_factor: float = ONSET_STD_FACTOR) -> np.ndarray:
    """Frames where the clip's velocity crosses mean + std_factor * std upward (v[k-1] < thr <= v[k])."""
    v = motion_velocity(motion_block)
    threshold = v.mean() + std_factor * v.std()
    if not np.isfinite(threshold) or v.std() == 0:
        return np.zeros(0, dtype=np.int64)
    return np.flatnonzero((v[1:] >= threshold) & (v[:-1] < threshold)) + 1


# --- gate analyses -----------------------------------------------------------------------------

def gate_peaks(gate: np.ndarray) -> np.ndarray:
    """Frames of the gate's local maxima (scipy.signal.find_peaks; plateaus give their middle)."""
    return scipy.signal.find_peaks(np.asarray(gate, dtype=np.float64))[0]


def nearest_peak_offsets(onsets: np.ndarray, peaks: np.ndarray) -> np.ndarray:
    """Signed offset (peak - onset, frames) from each onset to its nearest peak (ties: earlier peak)."""
    onsets, peaks = np.asarray(onsets), np.sort(np.asarray(peaks))
    if len(peaks) == 0 or len(onsets) == 0:
        return np.zeros(0, dtype=np.int64)
    right = np.clip(np.searchsorted(peaks, onsets), 0, len(peaks) - 1)
    left = np.clip(right - 1, 0, len(peaks) - 1)
    d_left, d_right = peaks[left] - onsets, peaks[right] - onsets
    return np.where(np.abs(d_left) <= np.abs(d_right), d_left, d_right).astype(np.int64)


def onset_alignment(motion_blocks: list[np.ndarray], gates: list[np.ndarray], n_shifts: int = 200,
                    seed: int = 0, onsets: list[np.ndarray] | None = None) -> dict:
    """Offsets from onsets to the nearest gate peak, with a circular-shift chance baseline.

    Per clip, onsets are `onsets` when given (e.g. a benchmark's known cue frames), else the motion
    block's velocity onsets (`reaction_onsets`), and peaks come from the gate. The chance baseline
    repeats the analysis `n_shifts` times with each clip's gate circularly shifted by a random amount;
    `p_chance` is the share of shifts whose mean |offset| is at most the real one.
    """
    if len(motion_blocks) != len(gates) or (onsets is not None and len(onsets) != len(gates)):
        raise InputError(f"{len(motion_blocks)} motion blocks, {len(gates)} gate sequences"
                         + ("" if onsets is None else f" and {len(onsets)} onset lists"))
    rng = np.random.default_rng(seed)
    onsets = [reaction_onsets(m) for m in motion_blocks] if onsets is None else \
        [np.asarray(o, dtype=np.int64) for o in onsets]
    gates = [np.asarray(g, dtype=np.float64) for g in gates]
    for i, (m, g) in enumerate(zip(motion_blocks, gates)):
        if len(g) != len(m):
            raise InputError(f"clip {i}: gate has {len(g)} frames but motion has {len(m)}")
    offsets = np.concatenate([nearest_peak_offsets(o, gate_peaks(g)) for o, g in zip(onsets, gates)]
                             + [np.zeros(0, dtype=np.int64)])
    chance_mean_abs = np.empty(n_shifts)
    chance_offsets = []
    for s in range(n_shifts):
        shifted = [nearest_peak_offsets(o, gate_peaks(np.roll(g, int(rng.integers(1, max(2, len(g)))))))
                   for o, g in zip(onsets, gates)]
        flat = np.concatenate(shifted + [np.zeros(0, dtype=np.int64)])
        chance_offsets.append(flat)
        chance_mean_abs[s] = np.abs(flat).mean() if len(flat) else np.nan
    chance = np.concatenate(chance_offsets) if chance_offsets else np.zeros(0)
    real_mean_abs = float(np.abs(offsets).mean()) if len(offsets) else float("nan")
    stat = lambda f, x: float(f(x)) if len(x) else float("nan")  # noqa: E731
    return {
        "onsets": int(len(offsets)),
        "peaks_per_100_frames": float(100.0 * sum(len(gate_peaks(g)) for g in gates)
                                      / max(1, sum(len(g) for g in gates))),
        "median_offset_frames": stat(np.median, offsets), "mean_offset_frames": stat(np.mean, offsets),
        "mean_abs_offset_frames": real_mean_abs,
        "chance_median_offset_frames": stat(np.median, chance), "chance_mean_offset_frames": stat(np.mean, chance),
        "chance_mean_abs_offset_frames": stat(np.nanmean, chance_mean_abs),
        "p_chance": float(np.mean(chance_mean_abs <= real_mean_abs)) if len(offsets) else float("nan"),
        "n_shifts": int(n_shifts),
    }


def decile_velocity(motion_blocks: list[np.ndarray], gates: list[np.ndarray], fraction: float = 0.1) -> dict:
    """Within each clip, mean velocity at the top vs bottom `fraction` of gate values; paired tests across clips.

    Returns the per-clip means, their mean difference (top - bottom), a paired t-test and a Wilcoxon
    signed-rank test (two-sided). Clips with fewer than 1 / fraction frames are skipped and counted.
    """
    top, bottom, skipped = [], [], 0
    for i, (m, g) in enumerate(zip(motion_blocks, gates)):
        v, g = motion_velocity(m), np.asarray(g, dtype=np.float64)
        if len(g) != len(v):
            raise InputError(f"clip {i}: gate has {len(g)} frames but motion has {len(v)}")
        k = int(np.floor(fraction * len(g)))
        if k < 1:
            skipped += 1
            continue
        order = np.argsort(g, kind="stable")
        bottom.append(float(v[order[:k]].mean()))
        top.append(float(v[order[-k:]].mean()))
    top_a, bottom_a = np.array(top), np.array(bottom)
    out = {"clips": len(top), "skipped_clips": skipped, "top_velocity": top, "bottom_velocity": bottom,
           "mean_difference": float((top_a - bottom_a).mean()) if len(top) else float("nan"),
           "t_statistic": float("nan"), "p_ttest": float("nan"), "p_wilcoxon": float("nan")}
    if len(top) >= 2 and np.any(top_a != bottom_a):
        t = scipy.stats.ttest_rel(top_a, bottom_a)
        out.update(t_statistic=float(t.statistic), p_ttest=float(t.pvalue),
                   p_wilcoxon=float(scipy.stats.wilcoxon(top_a, bottom_a).pvalue))
    return out


# --- speech cues (the synthetic benchmark's checks) ---------------------------------------------

PAUSE_MIN_S = 0.45  # silence at least this long after sound: a pause onset
EMPHASIS_PITCH_RATIO = 1.22  # voiced frames this far above the clip's median pitch ...
EMPHASIS_ENERGY_NATS = 0.5  # ... and this far above the median speech log energy


def speech_cues(samples: np.ndarray, sample_rate_hz: float, fps: float, frames: int | None = None) -> dict:
    """Cue onsets (frame indices) found in a speaker's waveform from energy and pitch alone.

    - `pause_onset`: first frame of a silence of >= PAUSE_MIN_S after sound, where a frame is silent
      when its log energy is below 30% of the way from the clip's 5th to its 95th percentile;
    - `emphasis`: first frame of a run (>= 2 frames) that is voiced, above EMPHASIS_PITCH_RATIO x the
      clip's median pitch and EMPHASIS_ENERGY_NATS above the median log energy of sounding frames;
      runs less than 0.3 s apart are one cue.
    """
    feats = audio.audio_features(samples, sample_rate_hz, fps, frames)
    f0 = audio.pitch_hz(samples, sample_rate_hz, fps, len(feats))
    energy = feats[:, audio.N_MELS]
    sounding = _sounding(energy)
    min_run = int(np.ceil(PAUSE_MIN_S * fps))
    pauses = [s for s, e in _runs(~sounding) if e - s >= min_run and s > 0 and sounding[s - 1]]
    voiced = (f0 > 0) & sounding
    emphasis = []
    if voiced.any():
        high = voiced & (f0 > EMPHASIS_PITCH_RATIO * np.median(f0[voiced])) & (
            energy > np.median(energy[sounding]) + EMPHASIS_ENERGY_NATS)
        for s, e in _runs(high):
            if e - s >= 2 and (not emphasis or s - emphasis[-1][1] >= 0.3 * fps):
                emphasis.append((s, e))
            elif emphasis and s - emphasis[-1][1] < 0.3 * fps:
                emphasis[-1] = (emphasis[-1][0], e)
    return {"pause_onset": np.array(pauses, dtype=np.int64),
            "emphasis": np.array([s for s, _ in emphasis], dtype=np.int64)}


def _sounding(energy: np.ndarray) -> np.ndarray:
    lo, hi = np.percentile(energy, [5, 95])
    return energy > lo + 0.3 * (hi - lo)


def sounding_frames(samples: np.ndarray, sample_rate_hz: float, fps: float, frames: int | None = None) -> np.ndarray:
    """Frames (bool, T) whose log energy is above `speech_cues`' silence threshold."""
    return _sounding(audio.audio_features(samples, sample_rate_hz, fps, frames)[:, audio.N_MELS])


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, end) index pairs (end exclusive) of the True runs of a boolean array."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))
