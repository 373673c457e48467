"""The paper's motion metrics (L1, FD, FID_fm, FID_Δfm, rPCC, var), per block (docs/evaluation.md).

Every function takes lists of sequences (each T_i x d, one block: expression or pose). Values are raw;
tables scale L1, FID_Δfm and pose FD by 100 (`TABLE_SCALE`), and say so.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import numpy as np
import scipy.linalg

from realm_sim.errors import InputError
from realm_sim.motion import FaceMotion

BLOCKS = ("expression", "pose")
# (metric, block) -> factor applied in printed tables only; JSON keeps raw values.
TABLE_SCALE = {("l1", "expression"): 100.0, ("l1", "pose"): 100.0,
               ("fid_delta_fm", "expression"): 100.0, ("fid_delta_fm", "pose"): 100.0,
               ("fd", "pose"): 100.0}
REGULARISATION = 1e-6  # added to both covariances when the first square root is not finite
IMAGINARY_TOLERANCE = 1e-3  # largest |imag| allowed, relative to the largest |real| of the square root


class FrechetError(InputError):
    """The covariance product has no usable real square root, even after regularisation."""


def _frames(seqs: Sequence[np.ndarray]) -> np.ndarray:
    arrays = [np.asarray(s, dtype=np.float64) for s in seqs]
    if not arrays:
        raise InputError("no sequences to evaluate")
    dims = {a.shape[1] if a.ndim == 2 else None for a in arrays}
    if len(dims) != 1 or None in dims:
        raise InputError(f"sequences must all be T x d with one d, got shapes {sorted({a.shape for a in arrays})}")
    return np.concatenate(arrays, axis=0)


def gaussian(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance (unbiased, over rows) of N x d frames; needs N >= 2."""
    frames = np.asarray(frames, dtype=np.float64)
    if frames.shape[0] < 2:
        raise InputError(f"a Gaussian needs at least 2 frames, got {frames.shape[0]}")
    return frames.mean(axis=0), np.atleast_2d(np.cov(frames, rowvar=False))


def _sqrtm_real(product: np.ndarray) -> tuple[np.ndarray | None, str]:
    """(real part of sqrtm(product), "") when finite and nearly real, else (None, why not)."""
    with warnings.catch_warnings():  # singular covariances are common; the rule below judges the result
        warnings.simplefilter("ignore", scipy.linalg.LinAlgWarning)
        root = scipy.linalg.sqrtm(product)
    if not np.all(np.isfinite(root)):
        return None, "is not finite"
    if np.iscomplexobj(root):
        largest_imag = float(np.max(np.abs(root.imag)))
        largest_real = float(np.max(np.abs(root.real)))
        if largest_imag > 0 and not largest_imag < IMAGINARY_TOLERANCE * largest_real:
            return None, f"has an imaginary part {largest_imag:.3g} against a real part {largest_real:.3g}"
        root = root.real
    return root, ""


def frechet_distance(mu_p: np.ndarray, sigma_p: np.ndarray, mu_g: np.ndarray, sigma_g: np.ndarray) -> float:
    """|μ_P − μ_G|² + tr(Σ_P + Σ_G − 2 (Σ_P Σ_G)^½), with metrics.md's square-root rule, floored at 0.

    The square root is kept when finite and its largest imaginary component is below 1e-3 of its
    largest real one (the real part is used). Otherwise 1e-6·I is added to both covariances and the
    root is taken again (the authors' code retries so on a non-finite root; we also retry on a
    too-complex one, which near-singular covariances give by rounding); if that fails too, FrechetError.
    """
    mu_p, mu_g = np.atleast_1d(mu_p), np.atleast_1d(mu_g)
    sigma_p, sigma_g = np.atleast_2d(sigma_p), np.atleast_2d(sigma_g)
    root, why = _sqrtm_real(sigma_p @ sigma_g)
    if root is None:
        offset = REGULARISATION * np.eye(sigma_p.shape[0])
        sigma_p, sigma_g = sigma_p + offset, sigma_g + offset
        root, why = _sqrtm_real(sigma_p @ sigma_g)
        if root is None:
            raise FrechetError(f"Fréchet distance: the square root of the covariance product {why}, "
                               f"even after adding {REGULARISATION:g}·I to both covariances")
    diff = mu_p - mu_g
    # a distance is >= 0; identical sets give about -1e-10 from the root's rounding
    return max(0.0, float(diff @ diff + np.trace(sigma_p) + np.trace(sigma_g) - 2.0 * np.trace(root)))


def l1(pred: Sequence[np.ndarray], gt: Sequence[np.ndarray]) -> float:
    """Mean absolute difference over all frames and dimensions of all sequences."""
    _check_paired(pred, gt)
    return float(np.mean(np.abs(_frames(pred) - _frames(gt))))


def fd(pred: Sequence[np.ndarray], gt: Sequence[np.ndarray]) -> float:
    """Fréchet distance between Gaussians fitted to all frames pooled over sequences."""
    return frechet_distance(*gaussian(_frames(pred)), *gaussian(_frames(gt)))


def fid_fm(pred: Sequence[np.ndarray], gt: Sequence[np.ndarray]) -> tuple[float, int]:
    """Per-sequence Fréchet distance averaged over sequences; returns (mean, sequences skipped for < 2 frames)."""
    _check_paired(pred, gt)
    values, skipped = [], 0
    for p, g in zip(pred, gt):
        if len(p) < 2:
            skipped += 1
            continue
        values.append(frechet_distance(*gaussian(p), *gaussian(g)))
    return (float(np.mean(values)) if values else math.nan), skipped


def fid_delta_fm(pred: Sequence[np.ndarray], gt: Sequence[np.ndarray]) -> tuple[float, int]:
    """FID_fm on first differences along time (a constant offset leaves it unchanged)."""
    return fid_fm([np.diff(np.asarray(p, dtype=np.float64), axis=0) for p in pred],
                  [np.diff(np.asarray(g, dtype=np.float64), axis=0) for g in gt])


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson coefficient of two flat arrays; NaN when either is constant (undefined)."""
    a, b = np.ravel(a) - np.mean(a), np.ravel(b) - np.mean(b)
    denom = math.sqrt(float(a @ a) * float(b @ b))
    return float(a @ b) / denom if denom > 0 else math.nan


def rpcc(pred: Sequence[np.ndarray], gt: Sequence[np.ndarray], speaker: Sequence[np.ndarray]) -> float:
    """|corr(G, S) − corr(P, S)| over all frames of all sequences, flattened across dimensions."""
    _check_paired(pred, gt)
    _check_paired(speaker, gt, "speaker")
    s = _frames(speaker)
    return abs(pearson(_frames(gt), s) - pearson(_frames(pred), s))


def temporal_variance(seqs: Sequence[np.ndarray]) -> float:
    """Per sequence the variance over time of each dimension, averaged over dimensions, then over sequences."""
    return float(np.mean(temporal_variance_per_dimension(seqs)))


def temporal_variance_per_dimension(seqs: Sequence[np.ndarray]) -> np.ndarray:
    """Per dimension the variance over time, averaged over sequences (D,)."""
    # Variance is shift-invariant; centring on the first frame first makes a constant sequence exactly 0.
    return np.mean([np.var(_centred(s), axis=0) for s in seqs], axis=0)


def _centred(seq: np.ndarray) -> np.ndarray:
    seq = np.asarray(seq, dtype=np.float64)
    return seq - seq[:1]


def paired_fd(pred: Sequence[np.ndarray], gt: Sequence[np.ndarray], speaker: Sequence[np.ndarray]) -> float:
    """FD of [S, P] against [S, G], concatenated along features."""
    _check_paired(speaker, gt, "speaker")
    return fd([np.hstack([s, p]) for s, p in zip(speaker, pred)], [np.hstack([s, g]) for s, g in zip(speaker, gt)])


def _check_paired(a: Sequence[np.ndarray], b: Sequence[np.ndarray], what: str = "prediction") -> None:
    if len(a) != len(b):
        raise InputError(f"{len(a)} {what} sequences for {len(b)} ground-truth sequences")
    for i, (x, y) in enumerate(zip(a, b)):
        if np.shape(x) != np.shape(y):
            raise InputError(f"sequence {i}: {what} has shape {np.shape(x)}, ground truth {np.shape(y)}")


def block_metrics(pred: Sequence[np.ndarray], gt: Sequence[np.ndarray],
                  speaker: Sequence[np.ndarray] | None = None) -> dict:
    """All metrics of one block (raw values); rPCC and paired FD only when the speaker's block is given."""
    fm, fm_skipped = fid_fm(pred, gt)
    dfm, dfm_skipped = fid_delta_fm(pred, gt)
    var_p, var_g = temporal_variance(pred), temporal_variance(gt)
    out = {"l1": l1(pred, gt), "fd": fd(pred, gt),
           "fid_fm": fm, "fid_fm_skipped": fm_skipped,
           "fid_delta_fm": dfm, "fid_delta_fm_skipped": dfm_skipped,
           "var": var_p, "var_gt": var_g, "var_abs_error": abs(var_p - var_g)}
    if speaker is not None:
        out["rpcc"] = rpcc(pred, gt, speaker)
        out["paired_fd"] = paired_fd(pred, gt, speaker)
    return out


def motion_metrics(pred: Sequence[FaceMotion], gt: Sequence[FaceMotion],
                   speaker: Sequence[FaceMotion] | None = None) -> dict:
    """{"expression": {...}, "pose": {...}} for paired lists of face motion (and the speakers' motion)."""
    out = {}
    for block in BLOCKS:
        def get(ms):
            return [np.asarray(getattr(m, block), dtype=np.float64) for m in ms]
        out[block] = block_metrics(get(pred), get(gt), get(speaker) if speaker is not None else None)
    return out
