"""Our four baselines: fitting, generation contract (T frames, seed frame first), save/load, determinism."""

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from policies import baselines, load_policy, policy_names
from realm_sim.errors import InputError
from realm_sim.motion import FaceMotion

FPS = 30.0
LAG = 5


@dataclass
class FakeClip:
    """The attributes of realm_sim.data.datasets.Clip that the baselines read."""

    clip_id: str
    speaker_features: np.ndarray
    speaker_motion: FaceMotion
    listener_motion: FaceMotion
    fps: float = FPS


def make_clip(i, frames=160, seed=0):
    rng = np.random.default_rng(seed + i)
    audio = np.cumsum(rng.normal(size=(frames, 81)), axis=0) * 0.1
    speaker = np.clip(0.5 + 0.1 * np.cumsum(rng.normal(size=(frames, 55)), axis=0) * 0.2, 0, 1)
    listener = np.concatenate([np.repeat(speaker[:1], LAG, axis=0), speaker[:-LAG]])  # speaker delayed by LAG
    return FakeClip(f"c{i}", audio, FaceMotion(speaker[:, :52], speaker[:, 52:], FPS),
                    FaceMotion(listener[:, :52], listener[:, 52:], FPS))


def run(policy, clip, **kw):
    """What the batch generate path does: history = the clip's first ground-truth frame."""
    first = FaceMotion(clip.listener_motion.expression[:1], clip.listener_motion.pose[:1], FPS)
    return policy.generate(clip.speaker_features, FPS, history=first, speaker_motion=clip.speaker_motion, **kw)


@pytest.fixture(scope="module")
def clips():
    return [make_clip(i) for i in range(6)]


@pytest.mark.parametrize("kind", list(baselines.BASELINES))
def test_contract_and_save_load(kind, clips, tmp_path):
    config = {"epochs": 2, "window_frames": 64} if kind == "sequence_regressor" else {}
    policy = baselines.make_baseline(kind, **config).fit(clips[:4], seed=0)
    assert "(ours)" in policy.label and kind in policy_names()
    test = clips[4]
    out = run(policy, test)
    assert out.expression.shape == (160, 52) and out.pose.shape == (160, 3) and out.fps == FPS
    assert np.all(np.isfinite(out.expression)) and np.all(np.isfinite(out.pose))
    policy.save(tmp_path / "p.pt")
    again = load_policy(tmp_path / "p.pt")  # through the registry, as `realm-sim generate` loads it
    assert type(again) is type(policy)
    np.testing.assert_allclose(run(again, test).expression, out.expression, atol=1e-6)
    np.testing.assert_array_equal(run(policy, test).pose, out.pose)  # deterministic


def test_mean_listener_is_training_mean(clips):
    policy = baselines.MeanListener().fit(clips[:4])
    expected = np.concatenate([c.listener_motion.expression for c in clips[:4]]).mean(axis=0)
    np.testing.assert_allclose(run(policy, clips[5]).expression, np.tile(expected, (160, 1)))


def test_speaker_mirror_fits_the_true_lag(clips):
    policy = baselines.SpeakerMirror().fit(clips[:4])
    assert int(policy.state["delay_frames"]) == LAG
    np.testing.assert_allclose(run(policy, clips[5]).expression, clips[5].listener_motion.expression)
    with pytest.raises(InputError, match="speaker's motion"):
        policy.generate(clips[5].speaker_features, FPS)


def test_nearest_neighbour_retrieves_the_matching_training_segment(clips):
    policy = baselines.NearestNeighbour(segment_frames=32, stride_frames=32).fit(clips[:4])
    out = run(policy, clips[2])  # a training clip: every segment's audio is in the index
    np.testing.assert_allclose(out.expression, clips[2].listener_motion.expression)


def audio_driven_clip(i, frames=160):
    """Listener = a smooth function of the current audio, so audio predicts it."""
    rng = np.random.default_rng(100 + i)
    audio = np.sin(np.cumsum(rng.normal(scale=0.3, size=(frames, 81)), axis=0))
    listener = 0.5 + 0.3 * audio[:, np.arange(55) % 81]
    return FakeClip(f"a{i}", audio, FaceMotion(listener[:, :52], listener[:, 52:], FPS),
                    FaceMotion(listener[:, :52], listener[:, 52:], FPS))


def test_sequence_regressor_learns_and_is_deterministic():
    train = [audio_driven_clip(i) for i in range(4)]
    config = dict(epochs=20, window_frames=48, stride_frames=8, batch_size=8, hidden=32, layers=1, lr=3e-3)
    policy = baselines.SequenceRegressor(**config).fit(train, seed=1)
    losses = policy.state["train_loss"]
    assert losses[-1] < 0.8 * losses[0]
    other = baselines.SequenceRegressor(**config).fit(train, seed=1)
    test = audio_driven_clip(9)
    np.testing.assert_array_equal(run(other, test).expression, run(policy, test).expression)


def test_sequence_regressor_with_mse_loss_learns_another_fit():
    train = [audio_driven_clip(i) for i in range(4)]
    config = dict(epochs=20, window_frames=48, stride_frames=8, batch_size=8, hidden=32, layers=1, lr=3e-3)
    mse = baselines.SequenceRegressor(loss="mse", **config).fit(train, seed=1)
    assert mse.state["train_loss"][-1] < 0.8 * mse.state["train_loss"][0]
    l1 = baselines.SequenceRegressor(**config).fit(train, seed=1)
    test = audio_driven_clip(9)
    assert not np.allclose(run(mse, test).expression, run(l1, test).expression)


def test_bad_input(tmp_path, clips):
    with pytest.raises(InputError, match="no training clips"):
        baselines.MeanListener().fit([])
    with pytest.raises(InputError, match="unknown baseline"):
        baselines.make_baseline("listenformer")
    (tmp_path / "bad.pt").write_bytes(b"nope")
    with pytest.raises(InputError, match="bad.pt"):
        baselines.Baseline.load(tmp_path / "bad.pt")
    with pytest.raises(InputError, match="not fitted"):
        baselines.MeanListener().generate(clips[0].speaker_features, FPS)
    with pytest.raises(InputError, match="unknown settings"):
        baselines.MeanListener(window=3)
    with pytest.raises(InputError, match="loss must be one of l1, mse"):
        baselines.SequenceRegressor(loss="huber")
    fitted = baselines.MeanListener().fit(clips[:2])
    with pytest.raises(InputError, match="T x 81"):
        fitted.generate(np.zeros((10, 5)), FPS)
    with pytest.raises(InputError, match="fps"):
        fitted.generate(clips[0].speaker_features, 25.0)


def test_fps_and_preset_come_from_the_training_data_and_are_saved(clips, tmp_path):
    """fps and preset: the data set's (a list of clips: the preset of its dimensions), saved and loaded; a
    file saved before baselines kept their preset loads with the one of its dimensions."""
    with pytest.raises(InputError, match="not fitted"):
        baselines.MeanListener().fps  # noqa: B018
    policy = baselines.MeanListener().fit(clips[:2])
    assert (policy.fps, policy.preset) == (FPS, "robot")
    policy.save(tmp_path / "p.pt")
    again = load_policy(tmp_path / "p.pt")
    assert (again.fps, again.preset) == (FPS, "robot")
    data = torch.load(tmp_path / "p.pt", weights_only=True)
    del data["meta"]["preset"]
    torch.save(data, tmp_path / "old.pt")
    assert load_policy(tmp_path / "old.pt").preset == "robot"
    dataset = SimpleNamespace(preset="vico", clips=lambda split: clips[:2])  # the data set's word wins
    assert baselines.MeanListener().fit(dataset).preset == "vico"
    odd = FakeClip("odd", clips[0].speaker_features[:, :10], clips[0].speaker_motion, clips[0].listener_motion)
    with pytest.raises(InputError, match="no preset's"):
        baselines.MeanListener().fit([odd])


def test_a_baseline_drives_generate_and_the_demo_check_by_its_fps_and_preset(clips, tmp_path):
    """`realm_sim.generate` takes a fitted baseline at its fps; the demo's check refuses one of another preset."""
    from realm_sim import api
    from realm_sim.apps.demo import load_policy_for_robot

    samples = np.random.default_rng(0).normal(scale=0.1, size=32000).astype(np.float32)
    motion = api.generate(samples, baselines.MeanListener().fit(clips[:2]), sample_rate_hz=16000)
    assert motion.frames == 60 and motion.fps == FPS
    vico = baselines.MeanListener().fit(SimpleNamespace(preset="vico", clips=lambda split: clips[:2]))
    with pytest.raises(InputError, match="robot-preset policy"):
        api.generate(samples, vico, sample_rate_hz=16000)
    vico.save(tmp_path / "vico.pt")
    with pytest.raises(InputError, match="preset vico"):
        load_policy_for_robot(tmp_path / "vico.pt")
