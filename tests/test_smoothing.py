"""Savitzky–Golay smoothing (centred and causal) and relative calibration."""

import numpy as np
import pytest
from scipy.signal import savgol_filter

from realm_sim.errors import InputError
from realm_sim.grounding import calibration, smoothing

FPS = 30.0


def test_centred_is_scipy_savgol_5_2_with_derivatives():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(40, 3))
    q_s, v_s, a_s = smoothing.smooth(q, FPS)
    assert np.allclose(q_s, savgol_filter(q, 5, 2, axis=0))
    t = np.arange(40) / FPS
    parabola = (1.0 + 2.0 * t - 3.0 * t ** 2)[:, None]
    p, v, a = smoothing.smooth(parabola, FPS)
    assert np.allclose(p, parabola) and np.allclose(v[:, 0], 2.0 - 6.0 * t) and np.allclose(a, -6.0)


def test_short_clips():
    q = np.arange(4.0)[:, None]
    p, v, a = smoothing.smooth(q, FPS)  # window 3
    assert np.allclose(p, q) and np.allclose(v, FPS)
    p, v, a = smoothing.smooth(np.ones((2, 2)), FPS)
    assert np.allclose(p, 1.0) and np.allclose(v, 0.0)


def test_causal_is_exact_for_quadratics_so_a_ramp_has_no_lag():
    t = np.arange(30) / FPS
    ramp = (0.5 + 4.0 * t)[:, None]
    p, v, a = smoothing.causal_smooth(ramp, FPS)
    assert np.allclose(p, ramp) and np.allclose(v[1:], 4.0) and np.allclose(a[3:], 0.0)


def test_causal_uses_only_the_past():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(30, 2))
    p, _, _ = smoothing.causal_smooth(q, FPS)
    q2 = q.copy()
    q2[20:] += 100.0
    p2, _, _ = smoothing.causal_smooth(q2, FPS)
    assert np.allclose(p[:20], p2[:20]) and not np.allclose(p[20:], p2[20:])


def test_causal_class_matches_clip_function():
    q = np.random.default_rng(2).normal(size=(12, 4))
    sg = smoothing.CausalSavgol(FPS)
    frames = [sg.update(f) for f in q]
    p, v, a = smoothing.causal_smooth(q, FPS)
    assert np.allclose(np.array([f[0] for f in frames]), p)
    assert np.allclose(np.array([f[1] for f in frames]), v)


def test_calibration_moves_the_clip_neutral_onto_q0():
    q = np.vstack([np.full((30, 2), [0.2, -0.1]), np.full((10, 2), [0.7, 0.4])])
    ref = calibration.reference(q, None, FPS)  # default: the first second
    assert calibration.default_neutral_frames(FPS) == 30
    assert np.allclose(ref, [0.2, -0.1])
    u = calibration.calibrate(q, ref, np.array([1.0, 0.0]))
    assert np.allclose(u[0], [1.0, 0.0]) and np.allclose(u[-1], [1.5, 0.5])
    assert np.allclose(calibration.reference(q, 40), q.mean(axis=0))


@pytest.mark.parametrize("n", [0, -3, 2.5, True])
def test_bad_neutral_frames(n):
    with pytest.raises(InputError, match="neutral frames"):
        calibration.reference(np.zeros((5, 2)), n)
