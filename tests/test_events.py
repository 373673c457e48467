"""The event sampler's data side and sampling, and the listening metrics (reaction_response, drift, nods)."""

import numpy as np
import pytest

from policies.realm import events
from realm_sim import constants, detectors, evaluation
from realm_sim.data import synth
from realm_sim.data.datasets import open_dataset
from realm_sim.motion import GAZE_CHANNELS, FaceMotion

BLINK = constants.ARKIT_BLENDSHAPES.index("eyeBlinkLeft")


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    root = tmp_path_factory.mktemp("events") / "data"
    synth.generate_dataset(synth.SynthConfig(clips=6, seed=4, duration_s=(30.0, 35.0)), root)
    return open_dataset(root)


def motion_of(clip) -> np.ndarray:
    return np.concatenate([clip.listener_motion.expression, clip.listener_motion.pose], axis=1)


def test_events_fitted_on_data_take_blinks_and_fixations_out_of_the_motion(bench):
    clips = bench.clips("train")
    stats = events.EventStatistics()
    stats.fit([motion_of(c) for c in clips], 30.0)
    template = stats.blink_template.numpy()
    assert template.shape == (events.TEMPLATE_FRAMES, 2) and 0.7 < template.max() < 1.0
    assert abs(template[0]).max() < 0.2 and abs(template[-1]).max() < 0.1  # starts and ends near the rest
    assert (stats.fixation_std.numpy() > 0.05).all()
    for clip in clips:
        x = clip.listener_motion.expression
        rest, onsets = stats.decompose(motion_of(clip), 30.0)
        assert onsets.shape == (len(x), 2) and np.array_equal(rest[:, 52:], clip.listener_motion.pose)
        rest = rest[:, :52]
        truth_blinks = len(clip.truth["blinks"])
        assert abs(onsets[:, events.BLINK].sum() - truth_blinks) <= 1
        left = detectors.detect_blinks(detectors.eye_openness_from_blendshapes(rest), 30.0)
        assert len(left) <= 0.1 * truth_blinks and all(d < 0.1 for _, d in left)  # the template's misfit only
        gaze = [constants.ARKIT_BLENDSHAPES.index(n) for n in GAZE_CHANNELS]
        assert np.var(rest[:, gaze]) < 0.3 * np.var(x[:, gaze])  # the fixations held most of the gaze's variance


def test_sampler_is_seeded_and_the_same_window_by_window_as_at_once(bench):
    stats = events.EventStatistics()
    stats.fit([motion_of(c) for c in bench.clips("train")], 30.0)
    logits = np.random.default_rng(0).normal(-3.5, 1.0, (160, 2))
    whole = events.EventSampler(stats, seed=3)(logits)
    sampler = events.EventSampler(stats, seed=3)
    windowed = np.concatenate([sampler(logits[k:k + 16]) for k in range(0, 160, 16)])
    assert np.array_equal(whole, windowed)
    assert not np.array_equal(whole, events.EventSampler(stats, seed=4)(logits))
    assert not np.any(events.EventSampler(stats, seed=3)(np.full((160, 2), -50.0)))  # hazard 0: no event
    always = events.EventSampler(stats, seed=3)(np.full((200, 2), 50.0))  # hazard 1: one per refractory period
    found = detectors.detect_blinks(1.0 - always[:, BLINK], 30.0)
    assert len(found) == pytest.approx(200 / events.TEMPLATE_FRAMES, abs=1)


def test_sampler_starts_events_at_the_predicted_rate(bench):
    """The decoder predicts start probabilities; the sampler keeps their rate despite the refractory period."""
    stats = events.EventStatistics()
    stats.fit([motion_of(c) for c in bench.clips("train")], 30.0)
    logit = lambda p: np.log(p / (1 - p))  # noqa: E731
    steady = np.full((18000, 2), -50.0)
    steady[:, events.BLINK] = logit(0.02)  # 360 blinks expected; drawn with p itself, 0.02 / (1 + 19 x 0.02): 260
    found = detectors.detect_blinks(1.0 - events.EventSampler(stats, seed=0)(steady)[:, BLINK], 30.0)
    assert len(found) == pytest.approx(360, rel=0.1)
    spread = np.full((40 * 200, 2), -50.0)  # 200 pauses, each followed by one blink spread over 4 frames
    for k in range(0, len(spread), 40):
        spread[k:k + 4, events.BLINK] = logit(0.25)
    found = detectors.detect_blinks(1.0 - events.EventSampler(stats, seed=0)(spread)[:, BLINK], 30.0)
    assert len(found) >= 195  # drawn with p itself: 1 - 0.75^4, about 137


def test_nods_are_found_fitted_taken_out_and_sampled(bench):
    clips = bench.clips("train")
    stats = events.EventStatistics(reactions=True)
    stats.fit([motion_of(c) for c in clips], 30.0)
    courses = np.tensordot(stats.bank(events.NOD), stats.basis(events.NOD), axes=1)[:, :, 0]
    nod = courses.mean(axis=0)
    assert np.radians(-8) < nod.min() < np.radians(-2) and abs(nod[0]) < 0.3 * abs(nod.min())  # a dip
    dips = courses.min(axis=1)
    assert np.percentile(dips, 10) < 1.5 * np.percentile(dips, 90) < 0  # nods of many sizes
    left = total = 0
    for clip in clips:
        m = motion_of(clip)
        rest, onsets = stats.decompose(m, 30.0)
        assert onsets.shape == (len(m), 3) and np.array_equal(rest[:, 53:], m[:, 53:])  # yaw and roll stay
        truth = np.array([r["frame"] for r in clip.truth["reactions"] if r["type"] == "nod"], np.int64)
        found = np.flatnonzero(onsets[:, events.NOD])
        assert len(found) == pytest.approx(len(truth), abs=1)  # the generator's nods, each
        assert all(np.abs(found - f).min() <= 2 for f in truth)
        left += len(events.reaction_onsets(rest, 30.0, events.REACTIONS[events.NOD]))
        total += len(truth)
    assert left <= 0.2 * total  # what the basis leaves
    logits = np.full((300, 3), -50.0)
    logits[[40, 200], events.NOD] = 50.0
    out = events.EventSampler(stats, seed=0)(logits)
    assert out.shape == (300, 55) and not np.any(out[:, :52])
    pitch = out[:, 52]
    assert pitch[40:64].min() < np.radians(-1) and pitch[200:224].min() < np.radians(-1)
    assert not np.any(pitch[:40]) and not np.any(pitch[64:200]) and not np.any(out[:, 53:])


def test_reaction_response_of_the_truth_is_one_and_of_a_still_face_zero(bench):
    clips = bench.clips("test") + bench.clips("ood")
    gt = [c.listener_motion for c in clips]
    truths = [c.truth for c in clips]
    same = evaluation.reaction_response(evaluation.PairedSet([c.clip_id for c in clips], gt, gt, None, truths))
    still = [FaceMotion(np.repeat(m.expression[:1], m.frames, 0), np.repeat(m.pose[:1], m.frames, 0), m.fps)
             for m in gt]
    flat = evaluation.reaction_response(evaluation.PairedSet([c.clip_id for c in clips], still, gt, None, truths))
    for kind in ("nod", "brow_raise"):
        assert same[kind]["fraction"] == pytest.approx(1.0) and same[kind]["gt"] > 0
        assert same[kind]["pred_onset_lag_frames"] == same[kind]["gt_onset_lag_frames"]
        assert 7 <= same[kind]["gt_onset_lag_frames"] <= 12  # the benchmark's lag of 8 frames, half-rise
        assert flat[kind]["fraction"] == pytest.approx(0.0, abs=1e-9)


def test_drift_and_nods_after_pauses(bench):
    t = np.arange(300) / 30.0
    head = np.zeros((300, 3))
    head[:, 1] = np.radians(2.0) * t  # yaw drifts 2 degrees a second
    motion = FaceMotion(np.zeros((300, 52)), head, 30.0)
    d = evaluation.drift_report([motion])
    assert d["max_excursion_deg"]["yaw"] == pytest.approx(2.0 * t[-1], rel=1e-6)
    assert d["trend_deg"]["yaw"] == pytest.approx(20.0, rel=0.01) and d["trend_deg"]["pitch"] == 0
    clip = bench.clips("test")[0]
    from realm_sim import audio
    samples, sr = audio.load_wav(clip.audio_path)
    truth_nods = evaluation.nods_after_pauses(clip.listener_motion, samples, sr)
    assert truth_nods["pauses"] >= 3 and truth_nods["nods"] >= 1
    assert truth_nods["dip_after_pauses_deg"] > truth_nods["dip_at_random_frames_deg"]
    assert evaluation.blinks_per_minute(clip.listener_motion) == pytest.approx(clip.truth["blink_rate_bpm"], rel=0.1)
