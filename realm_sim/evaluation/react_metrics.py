"""The REACT challenges' appropriateness, diversity and synchrony metrics (FRCorr, FRDist, FRDiv, FRVar, FRDvs, FRSyn).

Definitions follow the REACT 2023 and REACT 2024 challenge papers ("Multiple Appropriate Facial Reaction
Generation") and their baseline code's metric modules. A method gives S samples per clip (the
challenges use 10; different seeds of the method) and each clip has an appropriate set of K reactions
(here drawn exactly by the benchmark, `realm_sim.data.appropriate`). Every metric is computed per block
(expression, pose) on sequences T x d, like the paper's metrics in `realm_sim.evaluation.metrics`:

- FRCorr (appropriateness, higher better): per sample the largest concordance correlation coefficient
  (CCC) with any reaction of the appropriate set; mean over samples and clips.
- FRDist (appropriateness, lower better): per sample the smallest dynamic-time-warping distance to any
  reaction of the appropriate set; mean over samples and clips.
- FRDiv (diversity across samples): per clip the mean squared difference between every ordered pair of
  its samples, averaged over frames and dimensions; mean over clips. A deterministic method scores 0.
- FRVar (diversity over time): the variance over time of each dimension of each sample; mean.
- FRDvs (diversity across inputs): for each sample index, the mean squared difference between the
  samples of every ordered pair of different clips; mean over pairs and sample indices.
- FRSyn (synchrony, frames): per sample the lag of the peak time-lagged cross-correlation with the
  speaker's motion, |lag| averaged over samples and clips; reported beside the appropriate set's own.

Choices where the definitions leave room are stated on each function and in docs/evaluation.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import scipy.spatial.distance

from realm_sim.errors import InputError
from realm_sim.evaluation.metrics import BLOCKS
from realm_sim.motion import FaceMotion

MAX_LAG_S = 2.0  # FRSyn's lags: |lag| < MAX_LAG_S seconds (the challenges: 2 s at 25 fps, lags -49..49)
DTW_CHUNK_CELLS = 8_000_000  # cost-matrix cells held at once by `dtw_distances` (64 MB of float64)


# --- per-pair building blocks ----------------------------------------------------------------------

def _varies(x: np.ndarray) -> np.ndarray:
    """Per column of T x d: whether it takes more than one value (exactly; a constant column never varies)."""
    return np.ptp(x, axis=0) > 0


def ccc_per_dimension(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Lin's concordance correlation coefficient of each column of two T x d arrays (length d).

    CCC = 2 cov(x, y) / (var x + var y + (mean x − mean y)²) with population moments (the challenges'
    code computes it as 2 ρ σx σy / (…), the same value). A column that is constant in both is undefined
    (NaN); a column constant in only one has CCC 0.
    """
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    mx, my = x.mean(axis=0), y.mean(axis=0)
    dx, dy = x - mx, y - my
    cov = (dx * dy).mean(axis=0)
    denominator = (dx * dx).mean(axis=0) + (dy * dy).mean(axis=0) + (mx - my) ** 2
    vx, vy = _varies(x), _varies(y)
    cov = np.where(vx & vy, cov, 0.0)  # exactly 0 against a constant column (its mean has rounding)
    out = np.full(x.shape[1], np.nan)
    valid = vx | vy
    out[valid] = 2.0 * cov[valid] / denominator[valid]
    return out


def concordance(x: np.ndarray, y: np.ndarray) -> float:
    """The mean CCC over the columns where either sequence varies (NaN when neither varies anywhere)."""
    c = ccc_per_dimension(x, y)
    return float(np.nanmean(c)) if np.any(np.isfinite(c)) else math.nan


def dtw_distances(x: np.ndarray, ys: Sequence[np.ndarray]) -> np.ndarray:
    """Dynamic-time-warping distance from one sequence x (T x d) to each of ys (T_k x d).

    DTW(x, y) = sqrt(min over warping paths of Σ ||x_i − y_j||²): squared Euclidean frame costs, steps
    (1, 0), (0, 1), (1, 1), path from (0, 0) to (T−1, T_k−1), no window (as the `tslearn.metrics.dtw` the
    challenges' code calls). The dynamic programme runs row by row: with a_j = min(D[i−1, j−1], D[i−1, j])
    and S the running sum of row i's costs, D[i, j] = S_j + min over k ≤ j of (a_k − S_{k−1}), one
    `np.minimum.accumulate` per row; ys of one length are processed together.
    """
    x = np.asarray(x, np.float64)
    out = np.empty(len(ys))
    by_length: dict[int, list[int]] = {}
    for k, y in enumerate(ys):
        by_length.setdefault(len(y), []).append(k)
    for length, members in by_length.items():
        chunk = max(1, DTW_CHUNK_CELLS // max(1, len(x) * length))
        for start in range(0, len(members), chunk):
            idx = members[start:start + chunk]
            cost = np.stack([scipy.spatial.distance.cdist(x, np.asarray(ys[k], np.float64), "sqeuclidean")
                             for k in idx])
            out[idx] = np.sqrt(_dtw_table_last(cost))
    return out


def _dtw_table_last(cost: np.ndarray) -> np.ndarray:
    """D[T−1, U−1] of the DTW recurrence for a stack of cost matrices (P x T x U)."""
    row = np.cumsum(cost[:, 0, :], axis=1)  # first row: only steps along j
    for i in range(1, cost.shape[1]):
        a = np.empty_like(row)
        a[:, 0] = row[:, 0]
        np.minimum(row[:, :-1], row[:, 1:], out=a[:, 1:])
        s = np.cumsum(cost[:, i, :], axis=1)
        before = np.concatenate([np.zeros((len(s), 1)), s[:, :-1]], axis=1)
        row = s + np.minimum.accumulate(a - before, axis=1)
    return row[:, -1]


def dtw_distance(x: np.ndarray, y: np.ndarray) -> float:
    """DTW distance of two sequences (`dtw_distances`)."""
    return float(dtw_distances(x, [y])[0])


def _mean_squared_difference(x: np.ndarray, y: np.ndarray) -> float:
    """Mean over frames and dimensions of (x − y)², over the first min(T_x, T_y) frames."""
    t = min(len(x), len(y))
    d = np.asarray(x[:t], np.float64) - np.asarray(y[:t], np.float64)
    return float(np.mean(d * d))


def lagged_correlation(x: np.ndarray, s: np.ndarray, max_lag: int) -> np.ndarray:
    """Mean Pearson correlation over dimensions of x[t + lag] with s[t], for lag = −max_lag … max_lag.

    Positive lags compare x later than s (x follows s). At each lag the overlapping frames are used; a
    dimension constant in either over the overlap is left out of the mean; a lag where no dimension
    varies in both is NaN.
    """
    x, s = np.asarray(x, np.float64), np.asarray(s, np.float64)
    t = min(len(x), len(s))
    out = np.full(2 * max_lag + 1, np.nan)
    for n, lag in enumerate(range(-max_lag, max_lag + 1)):
        a, b = (x[lag:t], s[:t - lag]) if lag >= 0 else (x[:t + lag], s[-lag:t])
        if len(a) < 2:
            continue
        da, db = a - a.mean(axis=0), b - b.mean(axis=0)
        valid = _varies(a) & _varies(b)
        if not valid.any():
            continue
        r = (da[:, valid] * db[:, valid]).sum(axis=0) / np.sqrt(
            (da[:, valid] ** 2).sum(axis=0) * (db[:, valid] ** 2).sum(axis=0))
        out[n] = float(np.mean(r))
    return out


def synchrony_lag(x: np.ndarray, s: np.ndarray, max_lag: int) -> int | None:
    """The lag (frames, positive when x follows s) where `lagged_correlation` peaks (the first of ties);
    None when it is NaN at every lag."""
    r = lagged_correlation(x, s, max_lag)
    if not np.any(np.isfinite(r)):
        return None
    return int(np.nanargmax(r)) - max_lag


# --- the metrics over clips ------------------------------------------------------------------------

def _check(samples: Sequence[Sequence[np.ndarray]], what: str) -> None:
    if not samples:
        raise InputError(f"no clips of {what} to score")
    for c, clip in enumerate(samples):
        if not len(clip):
            raise InputError(f"clip {c} has no {what}")


def fr_corr(samples: Sequence[Sequence[np.ndarray]], appropriate: Sequence[Sequence[np.ndarray]]) -> float:
    """FRCorr: per sample max over the clip's appropriate set of `concordance`; mean over samples and clips.

    The challenges' code adds the maxima of its 10 samples (its figures are 10 x a mean over samples);
    here the mean over samples is reported, so the figure does not depend on how many samples there are.
    Samples whose CCC is undefined against every appropriate reaction (nothing varies) are left out;
    NaN if all are.
    """
    _check(samples, "samples")
    best = []
    for clip, app in zip(samples, appropriate, strict=True):
        for x in clip:
            c = np.array([concordance(x, y) for y in app])
            if np.any(np.isfinite(c)):
                best.append(np.nanmax(c))
    return float(np.mean(best)) if best else math.nan


def fr_dist(samples: Sequence[Sequence[np.ndarray]], appropriate: Sequence[Sequence[np.ndarray]]) -> float:
    """FRDist: per sample min over the clip's appropriate set of `dtw_distances`; mean over samples and clips.

    Identical samples of a clip (a deterministic method) are measured once. The challenges weight three
    feature groups (AUs, valence-arousal, expressions) by one over their sizes; here each block is its own
    figure and its dimensions are unweighted.
    """
    _check(samples, "samples")
    values = []
    for clip, app in zip(samples, appropriate, strict=True):
        cache: list[tuple[np.ndarray, float]] = []
        for x in clip:
            hit = next((v for seen, v in cache if seen.shape == x.shape and np.array_equal(seen, x)), None)
            if hit is None:
                hit = float(np.min(dtw_distances(x, app)))
                cache.append((x, hit))
            values.append(hit)
    return float(np.mean(values))


def fr_div(samples: Sequence[Sequence[np.ndarray]]) -> float:
    """FRDiv: per clip the mean over ordered pairs i ≠ j of its samples of mean((x_i − x_j)²) over frames and
    dimensions (the challenges' S-MSE: Σ_{i≠j} ||x_i − x_j||² / (S (S−1) T d)); mean over clips. Needs 2
    samples per clip; identical samples give exactly 0."""
    _check(samples, "samples")
    per_clip = []
    for clip in samples:
        if len(clip) < 2:
            raise InputError(f"FRDiv needs at least 2 samples per clip, got {len(clip)}")
        pairs = [_mean_squared_difference(a, b) for i, a in enumerate(clip) for b in clip[i + 1:]]
        per_clip.append(float(np.mean(pairs)))  # each unordered pair stands for both orders
    return float(np.mean(per_clip))


def fr_var(samples: Sequence[Sequence[np.ndarray]]) -> float:
    """FRVar: the variance over time (unbiased, ddof 1, as torch.var in the challenges' code) of every
    dimension of every sample, averaged over dimensions, samples and clips."""
    _check(samples, "samples")
    values = [float(np.mean(np.var(np.asarray(x, np.float64), axis=0, ddof=1))) for clip in samples for x in clip
              if len(x) >= 2]
    return float(np.mean(values)) if values else math.nan


def fr_dvs(samples: Sequence[Sequence[np.ndarray]]) -> float:
    """FRDvs: for each sample index s, the mean over ordered pairs of different clips (i, j) of
    mean((x_i,s − x_j,s)²) over frames and dimensions; mean over s. Clips of different lengths are compared
    over their common first min(T_i, T_j) frames (the challenges' clips all have 750). Every clip needs the
    same number of samples; NaN with fewer than 2 clips."""
    _check(samples, "samples")
    counts = {len(clip) for clip in samples}
    if len(counts) != 1:
        raise InputError(f"FRDvs needs the same number of samples for every clip, got {sorted(counts)}")
    if len(samples) < 2:
        return math.nan
    values = []
    for s in range(counts.pop()):
        values.append(np.mean([_mean_squared_difference(samples[i][s], samples[j][s])
                               for i in range(len(samples)) for j in range(i + 1, len(samples))]))
    return float(np.mean(values))


def max_lag_frames(fps: float, frames: int | None = None) -> int:
    """FRSyn's largest |lag|: the last whole frame under MAX_LAG_S seconds (49 at 25 fps, 59 at 30 fps),
    at most frames − 2 so every lag overlaps by 2 frames."""
    lag = int(math.ceil(MAX_LAG_S * fps)) - 1
    return lag if frames is None else max(0, min(lag, frames - 2))


def fr_syn(samples: Sequence[Sequence[np.ndarray]], speaker: Sequence[np.ndarray], fps: float) -> dict:
    """FRSyn: per sample |`synchrony_lag`| with the clip's speaker motion (same block, dimension with the
    same dimension, lags within ±`max_lag_frames`), mean over samples and clips, in frames (the challenges'
    TLCC). Also the mean signed lag (positive: the sample follows the speaker) and the samples left out
    because no dimension varies in both (a constant sample)."""
    _check(samples, "samples")
    lags, skipped = [], 0
    for clip, spk in zip(samples, speaker, strict=True):
        for x in clip:
            lag = synchrony_lag(x, spk, max_lag_frames(fps, min(len(x), len(spk))))
            if lag is None:
                skipped += 1
            else:
                lags.append(lag)
    return {"frsyn": float(np.mean(np.abs(lags))) if lags else math.nan,
            "frsyn_signed_lag": float(np.mean(lags)) if lags else math.nan, "frsyn_skipped": skipped}


def react_block_metrics(samples: Sequence[Sequence[np.ndarray]], appropriate: Sequence[Sequence[np.ndarray]],
                        speaker: Sequence[np.ndarray] | None, fps: float) -> dict:
    """Every REACT metric of one block, with the appropriate set's own diversity and synchrony beside them
    (`*_gt`: its K draws scored as K samples), since closer to those is better."""
    out = {"frcorr": fr_corr(samples, appropriate), "frdist": fr_dist(samples, appropriate),
           "frdiv": fr_div(samples), "frvar": fr_var(samples), "frdvs": fr_dvs(samples),
           "frdiv_gt": fr_div(appropriate), "frvar_gt": fr_var(appropriate)}
    k = {len(a) for a in appropriate}
    out["frdvs_gt"] = fr_dvs(appropriate) if len(k) == 1 else math.nan
    if speaker is not None:
        out.update(fr_syn(samples, speaker, fps))
        gt = fr_syn(appropriate, speaker, fps)
        out.update({"frsyn_gt": gt["frsyn"], "frsyn_signed_lag_gt": gt["frsyn_signed_lag"]})
    return out


def react_metrics(samples: Sequence[Sequence[FaceMotion]], appropriate: Sequence[Sequence[FaceMotion]],
                  speaker: Sequence[FaceMotion] | None = None) -> dict:
    """The REACT metrics per block of S samples per clip against each clip's appropriate set (lists per clip
    of FaceMotion; a clip's samples, reactions and speaker all have its frame count), and the settings."""
    _check(samples, "samples")
    _check(appropriate, "appropriate reactions")
    if len(samples) != len(appropriate) or (speaker is not None and len(speaker) != len(samples)):
        raise InputError(f"{len(samples)} clips of samples, {len(appropriate)} appropriate sets"
                         + ("" if speaker is None else f", {len(speaker)} speaker motions"))
    fps = samples[0][0].fps
    out = {"samples_per_clip": sorted({len(c) for c in samples}),
           "appropriate_per_clip": sorted({len(a) for a in appropriate}),
           "max_lag_frames": max_lag_frames(fps)}
    for block in BLOCKS:
        get = lambda motions: [np.asarray(getattr(m, block), np.float64) for m in motions]  # noqa: E731
        out[block] = react_block_metrics([get(c) for c in samples], [get(a) for a in appropriate],
                                         None if speaker is None else get(speaker), fps)
    return out
