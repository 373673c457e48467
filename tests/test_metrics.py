"""Golden tests of realm_sim.evaluation.metrics against cases computed by hand."""

import numpy as np
import pytest
import scipy.linalg

from realm_sim.evaluation import metrics
from realm_sim.motion import FaceMotion


def samples_with_moments(mu, sigma, n=400, seed=0):
    """n samples whose sample mean and (unbiased) covariance are exactly mu and sigma."""
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, len(mu)))
    x -= x.mean(axis=0)
    x = x @ np.linalg.inv(np.linalg.cholesky(np.atleast_2d(np.cov(x, rowvar=False))).T)  # whiten: cov = I
    return x @ np.linalg.cholesky(sigma).T + np.asarray(mu)


def test_fd_of_identical_sets_is_zero():
    x = np.random.default_rng(1).normal(size=(300, 5))
    assert abs(metrics.fd([x[:100], x[100:]], [x[:150], x[150:]])) < 1e-8


def test_fd_of_gaussians_matches_hand_computed_closed_form():
    # mu_P = (1, 2), mu_G = 0, Sigma_P = diag(4, 9), Sigma_G = I:
    # |mu|^2 = 5; tr = 4 + 9 + 1 + 1 - 2 (2 + 3) = 5; FD = 10.
    p = samples_with_moments([1.0, 2.0], np.diag([4.0, 9.0]))
    g = samples_with_moments([0.0, 0.0], np.eye(2), seed=2)
    assert metrics.fd([p], [g]) == pytest.approx(10.0, abs=1e-9)
    # 1-d: (mu1 - mu2)^2 + (s1 - s2)^2 = 9 + (2 - 0.5)^2 = 11.25
    a = samples_with_moments([3.0], np.array([[4.0]]))
    b = samples_with_moments([0.0], np.array([[0.25]]), seed=3)
    assert metrics.fd([a], [b]) == pytest.approx(11.25, abs=1e-9)


def test_fd_of_non_commuting_covariances_matches_symmetric_form():
    sp = np.array([[2.0, 0.8], [0.8, 1.0]])
    sg = np.array([[1.0, -0.3], [-0.3, 0.5]])
    mu_p, mu_g = np.array([0.5, -1.0]), np.array([0.0, 0.2])
    r = scipy.linalg.sqrtm(sp)
    expected = (mu_p - mu_g) @ (mu_p - mu_g) + np.trace(sp + sg - 2 * scipy.linalg.sqrtm(r @ sg @ r).real)
    assert metrics.frechet_distance(mu_p, sp, mu_g, sg) == pytest.approx(expected, rel=1e-10)


def test_fd_retries_with_regularisation_when_root_not_finite(monkeypatch):
    calls = []
    real_sqrtm = scipy.linalg.sqrtm

    def flaky(a):
        calls.append(a.copy())
        return np.full_like(a, np.nan) if len(calls) == 1 else real_sqrtm(a)
    monkeypatch.setattr(scipy.linalg, "sqrtm", flaky)
    sigma = np.eye(3)
    value = metrics.frechet_distance(np.zeros(3), sigma, np.zeros(3), sigma)
    assert len(calls) == 2
    assert np.allclose(calls[1], (1 + 1e-6) ** 2 * np.eye(3))
    assert value == pytest.approx(0.0, abs=1e-12)


def test_fd_regularises_then_refuses_a_complex_square_root(monkeypatch):
    calls = []

    def complex_root(a):
        calls.append(a.copy())
        return np.eye(len(a)) * (1 + 0.5j)
    monkeypatch.setattr(scipy.linalg, "sqrtm", complex_root)
    with pytest.raises(metrics.FrechetError, match="imaginary part 0.5.*after adding"):
        metrics.frechet_distance(np.zeros(2), np.eye(2), np.zeros(2), np.eye(2))
    assert len(calls) == 2 and np.allclose(calls[1], (1 + 1e-6) ** 2 * np.eye(2))
    # a tiny imaginary part (below 1e-3 of the real part) is dropped
    monkeypatch.setattr(scipy.linalg, "sqrtm", lambda a: np.eye(len(a)) * (1 + 1e-6j))
    assert metrics.frechet_distance(np.zeros(2), np.eye(2), np.zeros(2), np.eye(2)) == pytest.approx(0.0)


def test_l1_hand_case():
    p = [np.array([[0.0, 1.0], [2.0, 3.0]]), np.array([[1.0, 1.0]])]
    g = [np.array([[1.0, 1.0], [2.0, 1.0]]), np.array([[0.0, 0.0]])]
    # |diffs| = 1, 0, 0, 2, 1, 1 over 6 entries
    assert metrics.l1(p, g) == pytest.approx(5.0 / 6.0)


def test_rpcc_of_prediction_equal_to_ground_truth_is_zero_and_hand_case():
    rng = np.random.default_rng(4)
    g = [rng.normal(size=(50, 3)), rng.normal(size=(30, 3))]
    s = [x + rng.normal(size=x.shape) for x in g]
    assert metrics.rpcc(g, g, s) == 0.0
    # G = S (corr 1) and P = -S (corr -1): rPCC = 2
    assert metrics.rpcc([-x for x in s], s, s) == pytest.approx(2.0)


def test_fid_delta_fm_ignores_a_constant_offset():
    rng = np.random.default_rng(5)
    g = [np.cumsum(rng.normal(size=(60, 4)), axis=0) for _ in range(3)]
    p = [x + np.array([0.3, -2.0, 5.0, 1.0]) for x in g]
    value, skipped = metrics.fid_delta_fm(p, g)
    assert abs(value) < 1e-8 and skipped == 0
    q = [np.cumsum(rng.normal(size=(60, 4)), axis=0) for _ in range(3)]
    assert metrics.fid_delta_fm([x + 7.0 for x in q], g)[0] == pytest.approx(metrics.fid_delta_fm(q, g)[0])
    assert metrics.fid_fm(p, g)[0] > 1.0  # the offset does show in FID_fm


def test_fid_fm_skips_and_counts_short_sequences():
    rng = np.random.default_rng(6)
    g = [rng.normal(size=(40, 2)), rng.normal(size=(1, 2)), rng.normal(size=(2, 2))]
    value, skipped = metrics.fid_fm(g, g)
    assert skipped == 1 and abs(value) < 1e-6  # singular 2-frame covariances: sqrtm rounding
    assert metrics.fid_delta_fm(g, g)[1] == 2  # the 2-frame sequence has one difference


def test_var_of_constant_sequence_is_zero_and_hand_case():
    assert metrics.temporal_variance([np.full((20, 3), 0.7)]) == 0.0
    # [0, 2] has variance 1 in both dims; [0, 0, 3] has variance 2 and 0 -> mean 1; average = 1
    seqs = [np.array([[0.0, 0.0], [2.0, 2.0]]), np.array([[0.0, 1.0], [0.0, 1.0], [3.0, 1.0]])]
    assert metrics.temporal_variance(seqs) == pytest.approx(1.0)


def test_motion_metrics_per_block_and_shape_mismatch():
    rng = np.random.default_rng(7)
    gt = [FaceMotion(rng.random((40, 52)), rng.normal(size=(40, 3)) * 0.1, 30.0) for _ in range(2)]
    out = metrics.motion_metrics(gt, gt, gt)
    for block in metrics.BLOCKS:
        assert out[block]["l1"] == 0.0 and abs(out[block]["fd"]) < 1e-8
        assert out[block]["rpcc"] == 0.0 and out[block]["var_abs_error"] == 0.0
    bad = [FaceMotion(rng.random((39, 52)), np.zeros((39, 3)), 30.0), gt[1]]
    with pytest.raises(metrics.InputError, match="sequence 0"):
        metrics.motion_metrics(bad, gt)
