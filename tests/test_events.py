"""The event sampler's data side and sampling, and the listening metrics (reaction_response, drift, nods)."""

import numpy as np
import pytest

from realm_sim import constants, detectors, evaluation, synth
from realm_sim.datasets import open_dataset
from realm_sim.motion import GAZE_CHANNELS, FaceMotion
from policies.realm import events

BLINK = constants.ARKIT_BLENDSHAPES.index("eyeBlinkLeft")


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    root = tmp_path_factory.mktemp("events") / "data"
    synth.generate_dataset(synth.SynthConfig(clips=6, seed=4, duration_s=(30.0, 35.0)), root)
    return open_dataset(root)


def test_events_fitted_on_data_take_blinks_and_fixations_out_of_the_motion(bench):
    clips = bench.clips("train")
    stats = events.EventStatistics()
    stats.fit([c.listener_motion.expression for c in clips], 30.0)
    template = stats.blink_template.numpy()
    assert template.shape == (events.TEMPLATE_FRAMES, 2) and 0.7 < template.max() < 1.0
    assert abs(template[0]).max() < 0.2 and abs(template[-1]).max() < 0.1  # starts and ends near the rest
    assert (stats.fixation_std.numpy() > 0.05).all()
    for clip in clips:
        x = clip.listener_motion.expression
        rest, onsets = stats.decompose(x, 30.0)
        truth_blinks = len(clip.truth["blinks"])
        assert abs(onsets[:, events.BLINK].sum() - truth_blinks) <= 1
        left = detectors.detect_blinks(detectors.eye_openness_from_blendshapes(rest), 30.0)
        assert len(left) <= 0.1 * truth_blinks and all(d < 0.1 for _, d in left)  # the template's misfit only
        gaze = [constants.ARKIT_BLENDSHAPES.index(n) for n in GAZE_CHANNELS]
        assert np.var(rest[:, gaze]) < 0.3 * np.var(x[:, gaze])  # the fixations held most of the gaze's variance


def test_sampler_is_seeded_and_the_same_window_by_window_as_at_once(bench):
    stats = events.EventStatistics()
    stats.fit([c.listener_motion.expression for c in bench.clips("train")], 30.0)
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
