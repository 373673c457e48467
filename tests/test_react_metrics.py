"""The REACT metrics (realm_sim.evaluation.react_metrics) on hand-made sequences with known answers."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from realm_sim.errors import InputError
from realm_sim.evaluation import react_metrics as rm
from realm_sim.motion import FaceMotion


def brute_force_dtw(x, y):
    """The textbook O(T·U) DTW table: sqrt of the cheapest path sum of squared Euclidean frame costs."""
    table = np.full((len(x) + 1, len(y) + 1), np.inf)
    table[0, 0] = 0.0
    for i in range(len(x)):
        for j in range(len(y)):
            cost = float(np.sum((x[i] - y[j]) ** 2))
            table[i + 1, j + 1] = cost + min(table[i, j], table[i, j + 1], table[i + 1, j])
    return math.sqrt(table[-1, -1])


def smooth(rng, frames, dims):
    return np.cumsum(rng.normal(size=(frames, dims)), axis=0)


# --- CCC ----------------------------------------------------------------------------------------

def test_ccc_known_values():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 1))
    x -= x.mean()
    var = float(np.mean(x ** 2))
    assert rm.ccc_per_dimension(x, x)[0] == pytest.approx(1.0)
    assert rm.ccc_per_dimension(x, -x)[0] == pytest.approx(-1.0)
    assert rm.ccc_per_dimension(x, 2 * x)[0] == pytest.approx(0.8)  # 2·2σ² / (σ² + 4σ²)
    assert rm.ccc_per_dimension(x, x + 0.5)[0] == pytest.approx(2 * var / (2 * var + 0.25))  # offsets are penalised


def test_ccc_of_constant_columns():
    x = np.zeros((50, 3))
    y = np.zeros((50, 3))
    y[:, 1] = np.sin(np.arange(50))
    c = rm.ccc_per_dimension(x, y)
    assert math.isnan(c[0]) and c[1] == 0.0 and math.isnan(c[2])  # constant in both: undefined; in one: 0
    assert rm.concordance(x, y) == 0.0  # the mean over the columns where something varies
    assert math.isnan(rm.concordance(x, x))
    x[:, 2] = y[:, 2] = np.cos(np.arange(50))
    assert rm.concordance(x, y) == pytest.approx(0.5)  # (0 + 1) / 2: column 0 is left out


# --- DTW ----------------------------------------------------------------------------------------

def test_dtw_known_values():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(40, 3))
    assert rm.dtw_distance(x, x) == 0.0
    pulse = lambda at: np.exp(-0.5 * ((np.arange(60) - at) / 3.0) ** 2)[:, None]  # noqa: E731
    assert rm.dtw_distance(pulse(20), pulse(35)) < 0.05 * np.sqrt(np.sum((pulse(20) - pulse(35)) ** 2))
    assert rm.dtw_distance(np.zeros((7, 2)), np.ones((4, 2))) == pytest.approx(np.sqrt(7 * 2))  # 7 steps of cost 2
    stretched = np.repeat(x, 2, axis=0)  # every frame twice: a warp of x
    assert rm.dtw_distance(x, stretched) == pytest.approx(0.0, abs=1e-12)


def test_dtw_batches_and_chunks_agree_with_the_table(monkeypatch):
    rng = np.random.default_rng(2)
    x = rng.normal(size=(23, 4))
    ys = [rng.normal(size=(n, 4)) for n in (23, 17, 23, 5, 23)]
    expected = [brute_force_dtw(x, y) for y in ys]
    assert np.allclose(rm.dtw_distances(x, ys), expected)
    monkeypatch.setattr(rm, "DTW_CHUNK_CELLS", 1)  # one cost matrix at a time
    assert np.allclose(rm.dtw_distances(x, ys), expected)


@settings(max_examples=40, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 12), st.integers(1, 3)),
              elements=st.floats(-5, 5, allow_subnormal=False)),
       st.integers(1, 12), st.integers(0, 2**16))
def test_dtw_is_the_table_and_at_most_the_diagonal(x, frames, seed):
    y = np.random.default_rng(seed).uniform(-5, 5, (frames, x.shape[1]))
    d = rm.dtw_distance(x, y)
    assert d == pytest.approx(brute_force_dtw(x, y), rel=1e-9, abs=1e-9)
    assert d == pytest.approx(rm.dtw_distance(y, x), rel=1e-9, abs=1e-9)
    if len(x) == len(y):
        assert d <= np.sqrt(np.sum((x - y) ** 2)) + 1e-9


# --- appropriateness ------------------------------------------------------------------------------

def test_fr_corr_and_fr_dist_of_a_member_of_the_set():
    rng = np.random.default_rng(3)
    app = [[smooth(rng, 80, 3) for _ in range(4)], [smooth(rng, 60, 3) for _ in range(4)]]
    member = [[app[0][2], app[0][0]], [app[1][3], app[1][3]]]
    assert rm.fr_corr(member, app) == pytest.approx(1.0)
    assert rm.fr_dist(member, app) == 0.0
    constant = [[np.full((80, 3), 0.3)] * 2, [np.full((60, 3), 0.3)] * 2]
    assert rm.fr_corr(constant, app) == 0.0
    noisy = [[a + rng.normal(scale=0.5, size=a.shape) for a in clip] for clip in member]
    assert 0.0 < rm.fr_corr(noisy, app) < 1.0 and rm.fr_dist(noisy, app) > 0.0


def test_fr_corr_takes_the_best_match_and_means_over_samples():
    x = np.sin(np.linspace(0, 6, 100))[:, None]
    app = [[-x, x]]
    assert rm.fr_corr([[x, -x]], app) == pytest.approx(1.0)  # each sample finds its match
    assert rm.fr_corr([[x, np.zeros_like(x)]], [[x]]) == pytest.approx(0.5)  # (1 + 0) / 2, not a sum


# --- diversity --------------------------------------------------------------------------------------

def test_fr_div_known_values():
    a = np.random.default_rng(4).normal(size=(30, 2))
    assert rm.fr_div([[a, a.copy(), a.copy()]]) == 0.0  # a deterministic method: exactly 0
    assert rm.fr_div([[a, a + 1.0]]) == pytest.approx(1.0)
    assert rm.fr_div([[a, a + 1.0, a + 2.0]]) == pytest.approx(2.0)  # pairs 1, 4, 1
    assert rm.fr_div([[a, a + 1.0], [a, a]]) == pytest.approx(0.5)  # mean over clips
    with pytest.raises(InputError, match="at least 2 samples"):
        rm.fr_div([[a]])


def test_fr_var_is_the_unbiased_variance_over_time():
    x = np.array([[0.0, 1.0], [2.0, 1.0]])  # var (ddof 1) 2 and 0
    assert rm.fr_var([[x]]) == pytest.approx(1.0)
    rng = np.random.default_rng(5)
    clips = [[rng.normal(size=(40, 3)) for _ in range(3)] for _ in range(2)]
    assert rm.fr_var(clips) == pytest.approx(np.mean([np.var(x, axis=0, ddof=1).mean() for c in clips for x in c]))


def test_fr_dvs_known_values():
    clips = [[np.full((10, 2), float(i))] * 2 for i in range(3)]
    assert rm.fr_dvs(clips) == pytest.approx(2.0)  # pairs (0,1) 1, (0,2) 4, (1,2) 1
    ragged = [[np.concatenate([np.zeros((6, 1)), np.full((4, 1), 9.0)])], [np.ones((6, 1))]]
    assert rm.fr_dvs(ragged) == pytest.approx(1.0)  # over the common first 6 frames
    assert math.isnan(rm.fr_dvs([[np.zeros((10, 1))] * 2]))
    with pytest.raises(InputError, match="same number of samples"):
        rm.fr_dvs([[np.zeros((5, 1))] * 2, [np.zeros((5, 1))]])


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 5), st.integers(2, 20), st.integers(0, 2**16))
def test_diversities_are_non_negative_and_zero_only_for_copies(samples, frames, seed):
    rng = np.random.default_rng(seed)
    clip = [rng.normal(size=(frames, 2)) for _ in range(samples)]
    assert rm.fr_div([clip]) > 0.0
    assert rm.fr_div([[clip[0]] * samples]) == 0.0
    assert rm.fr_dvs([clip, clip]) == 0.0 and rm.fr_dvs([clip, [c + 1 for c in clip]]) == pytest.approx(1.0)


# --- synchrony ----------------------------------------------------------------------------------------

def test_fr_syn_finds_a_known_lag():
    rng = np.random.default_rng(6)
    speaker = smooth(rng, 400, 4)
    follows = np.concatenate([np.repeat(speaker[:1], 7, axis=0), speaker[:-7]])  # x[t] = s[t - 7]
    leads = np.concatenate([speaker[5:], np.repeat(speaker[-1:], 5, axis=0)])  # x[t] = s[t + 5]
    assert rm.synchrony_lag(follows, speaker, 59) == 7
    assert rm.synchrony_lag(leads, speaker, 59) == -5
    out = rm.fr_syn([[follows, leads, np.zeros_like(speaker)]], [speaker], fps=30.0)
    assert out["frsyn"] == pytest.approx(6.0) and out["frsyn_signed_lag"] == pytest.approx(1.0)
    assert out["frsyn_skipped"] == 1  # the constant sample has no correlation at any lag


def test_lagged_correlation_of_a_copy_peaks_at_one():
    s = smooth(np.random.default_rng(7), 100, 2)
    r = rm.lagged_correlation(s, s, 10)
    assert len(r) == 21 and r[10] == pytest.approx(1.0) and np.all(r[np.arange(21) != 10] < 1.0)


def test_max_lag_is_under_two_seconds():
    assert rm.max_lag_frames(25.0) == 49 and rm.max_lag_frames(30.0) == 59
    assert rm.max_lag_frames(30.0, frames=20) == 18


# --- the whole report -------------------------------------------------------------------------------

def test_react_metrics_per_block_with_the_appropriate_sets_own_values():
    rng = np.random.default_rng(8)
    motion = lambda t: FaceMotion(rng.random((t, 52)), 0.1 * smooth(rng, t, 3), 30.0)  # noqa: E731
    app = [[motion(60) for _ in range(3)], [motion(50) for _ in range(3)]]
    speaker = [motion(60), motion(50)]
    samples = [[app[0][0], app[0][1]], [app[1][2], app[1][2]]]
    report = rm.react_metrics(samples, app, speaker)
    assert report["samples_per_clip"] == [2] and report["appropriate_per_clip"] == [3]
    assert report["max_lag_frames"] == 59
    for block in ("expression", "pose"):
        m = report[block]
        assert m["frcorr"] == pytest.approx(1.0) and m["frdist"] == 0.0
        for key in ("frdiv", "frvar", "frdvs", "frsyn", "frdiv_gt", "frvar_gt", "frdvs_gt", "frsyn_gt"):
            assert math.isfinite(m[key]), key
    assert report["expression"]["frdiv"] == pytest.approx(
        0.5 * rm._mean_squared_difference(app[0][0].expression, app[0][1].expression))
    with pytest.raises(InputError, match="2 clips of samples, 1 appropriate sets"):
        rm.react_metrics(samples, app[:1], speaker)
