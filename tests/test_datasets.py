"""Loaders: the synthetic layout, ViCo and L2L in their published layouts, normalisation and windows."""

import csv
import json
import shutil

import numpy as np
import pytest
import scipy.io

from realm_sim import audio
from realm_sim.data import synth
from realm_sim.data.datasets import NormStats, open_dataset, windows
from realm_sim.errors import InputError


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("data") / "synth"
    synth.generate_dataset(synth.SynthConfig(clips=4, seed=2, duration_s=(6.0, 8.0)), root)
    return root


def test_synthetic_clips_norm_stats_and_windows(synth_root, tmp_path):
    ds = open_dataset(synth_root)
    assert (ds.layout, ds.preset, ds.fps, ds.splits) == ("synthetic", "robot", 30.0, ("train", "test", "ood"))
    clips = ds.clips("train")
    assert len(clips) == 2 and ds.clips("train") is clips  # cached
    c = clips[0]
    assert c.speaker_features.shape == (c.frames, audio.FEATURE_DIM) and c.speaker_features.dtype == np.float32
    assert c.listener_motion.is_robot_preset and c.speaker_motion.frames == c.frames
    assert c.listener_id.startswith("lst") and c.speaker_id.startswith("spk") and c.audio_path.name == "speaker.wav"
    assert ds.clips("ood")[0].listener_id.startswith("ood")
    assert c.truth["listener_id"] == c.listener_id and {"cues", "reactions", "blinks"} <= set(c.truth)
    norm = NormStats.fit(clips)
    norm.save(tmp_path / "norm.npz")
    again = NormStats.load(tmp_path / "norm.npz")
    assert np.array_equal(again.motion_std, norm.motion_std) and np.all(norm.motion_std > 0)
    w = windows(clips, length=64, stride=16, norm=norm)
    n = sum((cl.frames - 64) // 16 + 1 for cl in clips)
    assert w["speaker_features"].shape == (n, 64, 81)
    assert w["listener_motion"].shape == (n, 64, 55) and w["speaker_motion"].shape == (n, 64, 55)
    i, s = w["clip_index"][3], w["start_frame"][3]
    raw = np.concatenate([clips[i].listener_motion.expression, clips[i].listener_motion.pose], 1)[s:s + 64]
    assert np.allclose(norm.denormalize_motion(w["listener_motion"][3]), raw, atol=1e-5)
    with pytest.raises(InputError, match="no clip"):
        windows(clips, length=10_000, stride=1)
    with pytest.raises(InputError, match="no split 'val'"):
        ds.clips("val")


def test_one_clip_is_read_alone_and_equals_the_split_read_whole(synth_root):
    ds = open_dataset(synth_root)
    clip_id = ds.clip_ids("test")[0]
    alone = ds.clip("test", clip_id)
    assert "test" not in ds._cache  # read without loading the split
    whole = ds.clips("test")[0]
    assert alone.clip_id == whole.clip_id == clip_id and ds.clip("test", clip_id) is whole
    assert np.array_equal(alone.speaker_features, whole.speaker_features)
    assert np.array_equal(alone.listener_motion.expression, whole.listener_motion.expression)
    with pytest.raises(InputError, match="split 'test' has no clip 'nope'"):
        ds.clip("test", "nope")


def test_synthetic_missing_file_and_empty_split_are_named(synth_root, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(synth_root, broken)
    meta = json.loads((broken / "dataset.json").read_text())
    victim = broken / "test" / meta["splits"]["test"][0] / "listener.npz"
    victim.unlink()
    with pytest.raises(InputError, match="listener.npz"):
        open_dataset(broken)
    meta["splits"]["test"] = []
    (broken / "dataset.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="split 'test' has no clips"):
        open_dataset(broken)
    good = json.loads((synth_root / "dataset.json").read_text())
    for field, value, message in (("fps", "x", "'fps' must be a positive number"), ("fps", float("nan"), "'fps'"),
                                  ("preset", "zzz", "'preset' must be 'robot'"),
                                  ("splits", {"test": [5]}, "split 'test' must be a list of clip ids"),
                                  ("splits", {"test": "clip_0001"}, "split 'test' must be a list")):
        (broken / "dataset.json").write_text(json.dumps({**good, field: value}))
        with pytest.raises(InputError, match=f"dataset.json: {message}"):
            open_dataset(broken)
    meta["splits"]["test"] = good["splits"]["test"]
    (broken / "dataset.json").write_text(json.dumps(meta))
    shutil.copy(synth_root / victim.relative_to(broken), victim)
    wav = victim.with_name("speaker.wav")
    samples, rate = audio.load_wav(wav)
    audio.save_wav(wav, samples[: rate // 2], rate)  # 0.5 s of audio under seconds of motion
    with pytest.raises(InputError, match="speaker.wav: 15 frames of audio but the motion has"):
        open_dataset(broken).clips("test")
    shutil.copy(synth_root / wav.relative_to(broken), wav)
    for text, message in (("{", "not a readable JSON file"), ("[1]", "expected a JSON object")):
        victim.with_name("truth.json").write_text(text)
        with pytest.raises(InputError, match=f"truth.json: {message}"):
            open_dataset(broken).clips("test")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("hello")
    with pytest.raises(InputError, match="RLD_data.csv"):
        open_dataset(tmp_path / "other")


def _vico(root, rows, frames=45):
    rng = np.random.default_rng(0)
    (root / "recons").mkdir(parents=True)
    (root / "audios").mkdir()
    with open(root / "RLD_data.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["audio", "speaker", "listener", "data_split"])
        for stem, spk, lst, split in rows:
            w.writerow([f"{stem}.wav", spk, lst, split])
            for role in ("speaker", "listener"):
                coeff = rng.standard_normal((frames, 257)).astype(np.float32)
                if stem.endswith("mat"):
                    scipy.io.savemat(root / "recons" / f"{stem}.{role}.mat", {"coeff": coeff})
                else:
                    np.save(root / "recons" / f"{stem}.{role}.npy", coeff)
            audio.save_wav(root / "audios" / f"{stem}.wav", 0.1 * rng.standard_normal(int(frames / 30 * 16000)), 16000)


def test_vico_layout(tmp_path):
    root = tmp_path / "vico"
    _vico(root, [("0001", "s1", "l1", "train"), ("0002mat", "s2", "l1", "train"),
                 ("0003", "s1", "l1", "test"), ("0004", "s3", "l9", "ood")])
    (root / "wav2vec").mkdir()
    np.save(root / "wav2vec" / "0003.npy", np.ones((45, 768), np.float32))
    ds = open_dataset(root)
    assert (ds.layout, ds.preset, ds.fps, ds.splits) == ("vico", "vico", 30.0, ("train", "test", "ood"))
    train = ds.clips("train")
    assert [c.clip_id for c in train] == ["0001", "0002mat"]
    c = train[1]
    assert c.listener_motion.expression.shape == (45, 64) and c.listener_motion.pose.shape == (45, 6)
    assert c.speaker_features.shape == (45, 81) and (c.listener_id, c.speaker_id) == ("l1", "s2")
    assert c.truth is None  # recorded data have no generator's truth
    coeff = scipy.io.loadmat(root / "recons" / "0002mat.listener.mat")["coeff"]
    assert np.allclose(c.listener_motion.expression, coeff[:, 80:144])
    assert np.allclose(c.listener_motion.pose, np.concatenate([coeff[:, 224:227], coeff[:, 254:257]], 1))
    assert ds.clips("test")[0].speaker_features.shape == (45, 768)  # stored wav2vec2 features
    assert ds.clips("ood")[0].listener_id == "l9"
    (root / "recons" / "0004.speaker.npy").unlink()
    with pytest.raises(InputError, match="0004.speaker"):
        open_dataset(root)


def _l2l(root, identity, prefix, windows_per_split=3, value=0.0):
    for split in ("train", "test"):
        folder = root / "data" / identity / split
        folder.mkdir(parents=True)
        n = windows_per_split
        faces = np.full((n, 64, 184), value, np.float32)
        faces[:, :, :56] += np.arange(56, dtype=np.float32)
        np.save(folder / f"{prefix}_list_faces_clean_deca.npy", faces)
        np.save(folder / f"{prefix}_speak_faces_clean_deca.npy", faces + 100)
        np.save(folder / f"{prefix}_speak_audio_clean_deca.npy", np.ones((n, 256, 128), np.float32))
        files = np.zeros((n, 64, 3), np.float32)
        files[:, :, 0] = 7
        files[:, :, 2] = np.arange(64)
        np.save(folder / f"{prefix}_speak_files_clean_deca.npy", files)


def test_l2l_layout(tmp_path):
    root = tmp_path / "l2l"
    _l2l(root, "conan", "p0")
    _l2l(root, "fallon", "p1", windows_per_split=2, value=5.0)
    np.save(root / "data" / "fallon" / "train" / "p0_list_faces_clean_deca.npy", np.full((2, 64, 184), -99.0))
    ds = open_dataset(root)  # the parent of data/ works as well as data/ itself
    assert (ds.layout, ds.fps, ds.splits) == ("l2l", 30.0, ("train", "test"))
    assert len(ds.clips("train")) == 5 and len(open_dataset(root / "data").clips("test")) == 5
    c = [c for c in ds.clips("train") if c.listener_id == "fallon"][0]
    assert c.listener_motion.expression.shape == (64, 50) and c.listener_motion.pose.shape == (64, 6)
    assert c.listener_motion.expression[0, 0] == 5.0 and c.listener_motion.pose[0, 0] == 55.0  # p1 files
    assert c.speaker_motion.expression[0, 0] == 105.0
    assert c.speaker_features.shape == (64, 512) and c.speaker_id == "fallon-video7"
    (root / "data" / "conan" / "test" / "p0_speak_files_clean_deca.npy").unlink()
    with pytest.raises(InputError, match="p0_speak_files_clean_deca.npy"):
        open_dataset(root)


def test_l2l_wrong_shape_and_empty_split(tmp_path):
    root = tmp_path / "l2l"
    _l2l(root, "kimmel", "p0")
    np.save(root / "data" / "kimmel" / "train" / "p0_speak_audio_clean_deca.npy", np.ones((3, 64, 128)))
    with pytest.raises(InputError, match="p0_speak_audio_clean_deca.npy.*expected"):
        open_dataset(root)
    shutil.rmtree(root / "data" / "kimmel" / "train")
    with pytest.raises(InputError, match="split 'train' has no clips"):
        open_dataset(root)
