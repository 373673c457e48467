"""Shared detectors (realm_sim.detectors) on signals with known answers."""

import numpy as np
import pytest

from realm_sim import constants, detectors
from realm_sim.errors import InputError


def test_blink_runs_with_interpolated_crossings():
    o = np.array([1, 1, 0.25, 0, 0, 0.25, 1, 1, 0.4, 1, 1, 1], dtype=float)  # one blink, one 1-frame dip
    blinks = detectors.detect_blinks(o, fps=30.0)
    assert len(blinks) == 1
    start, duration = blinks[0]
    assert start == pytest.approx((1 + 0.5 / 0.75) / 30.0)
    assert duration == pytest.approx(((5 + 0.25 / 0.75) - (1 + 0.5 / 0.75)) / 30.0)
    assert detectors.blink_rate_bpm(blinks, 30.0) == pytest.approx(2.0)
    assert detectors.detect_blinks(np.array([0.2, 0.2, 1.0]), 30.0)[0][0] == 0.0  # run at the clip's start


def test_eye_openness_sources():
    b = np.zeros((4, 52))
    b[:, constants.ARKIT_BLENDSHAPES.index("eyeBlinkLeft")] = [0, 0.5, 1, 0]
    assert np.allclose(detectors.eye_openness_from_blendshapes(b, "left"), [1, 0.5, 0, 1])
    assert np.allclose(detectors.eye_openness_from_blendshapes(b), [1, 0.75, 0.5, 1])
    assert np.allclose(detectors.eye_openness_from_channel(np.array([-1.0, 0.0, 1.0, 2.0]), -1.0, 1.0),
                       [0, 0.5, 1, 1])
    assert np.allclose(detectors.eye_openness_from_pixels(np.array([100, 100, 20, 100])), [1, 1, 0.2, 1])
    with pytest.raises(InputError):
        detectors.eye_openness_from_blendshapes(np.zeros((4, 10)))
    with pytest.raises(InputError):
        detectors.eye_openness_from_pixels(np.zeros(5))


def test_reaction_onsets_cross_mean_plus_half_std_upward():
    x = np.zeros((100, 2))
    for start in (20, 60):
        x[start:start + 6, 0] = np.linspace(0.1, 0.6, 6)
        x[start + 6:, 0] = 0.6 if start == 20 else 1.2
    onsets = detectors.reaction_onsets(x)
    assert list(onsets) == [20, 60]
    assert detectors.motion_velocity(x)[0] == 0.0
    assert len(detectors.reaction_onsets(np.zeros((10, 3)))) == 0


def test_nearest_peak_offsets():
    assert list(detectors.nearest_peak_offsets(np.array([10, 50, 31]), np.array([8, 30, 52]))) == [-2, 2, -1]
    assert len(detectors.nearest_peak_offsets(np.array([3]), np.array([], dtype=int))) == 0


def test_onset_alignment_against_chance_and_decile_velocity():
    rng = np.random.default_rng(0)
    blocks, aligned, random = [], [], []
    for _ in range(8):
        t = np.arange(300)
        onsets = np.sort(rng.choice(np.arange(20, 280, 25), 6, replace=False))
        x = np.zeros((300, 1))
        for o in onsets:
            x[o:, 0] += 1.0  # a step: velocity spike at each onset
        x += 0.01 * rng.standard_normal(x.shape)
        blocks.append(x)
        gate = np.zeros(300)
        for o in onsets:
            gate += np.exp(-0.5 * ((t - o) / 2.0) ** 2)
        aligned.append(gate)
        random.append(rng.random(300))
    good = detectors.onset_alignment(blocks, aligned, n_shifts=50)
    assert good["onsets"] == 48 and good["median_offset_frames"] == 0.0
    assert good["mean_abs_offset_frames"] < good["chance_mean_abs_offset_frames"] and good["p_chance"] <= 0.02
    bad = detectors.onset_alignment(blocks, random, n_shifts=50)
    assert bad["p_chance"] > 0.02
    dec = detectors.decile_velocity(blocks, aligned)
    assert dec["clips"] == 8 and dec["mean_difference"] > 0 and dec["p_ttest"] < 1e-3
    with pytest.raises(InputError, match="frames"):
        detectors.decile_velocity(blocks, [g[:-1] for g in aligned])
