"""REALM inference: CLI single clip and batch, streaming latency and equality, bad input, the default checkpoint."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from realm_tiny import TINY, one_thread  # noqa: F401 (one_thread: autouse fixture)

from policies import load_policy
from policies.realm.checkpoint import (
    VERSION,
    Normalization,
    read_checkpoint,
    save_checkpoint,
)
from policies.realm.inference import DEFAULT_CHECKPOINT, RealmPolicy, RealmStream
from policies.realm.model import RealmConfig, RealmGenerator
from realm_sim import audio, cli, detectors, evaluation
from realm_sim.data.datasets import open_dataset
from realm_sim.errors import InputError
from realm_sim.evaluation import metrics
from realm_sim.motion import FaceMotion, load_motion_npz, save_motion_npz

ROOT = Path(__file__).resolve().parents[1]


def tiny_policy(preset="robot") -> RealmPolicy:
    torch.manual_seed(0)
    cfg = RealmConfig.for_preset(preset, **TINY)
    model = RealmGenerator(cfg).eval()
    torch.nn.init.normal_(model.refiner.output.weight, std=0.3)
    torch.nn.init.normal_(model.coarse.decoder.pose_head.weight, std=0.3)  # zero at init: the history would not show
    d = cfg.motion_dim
    norm = Normalization(torch.full((cfg.audio_dim,), -8.0), torch.full((cfg.audio_dim,), 4.0), torch.full((d,), 0.2),
                         torch.full((d,), 0.1), torch.zeros(d), torch.ones(d))
    names = None if preset == "robot" else [f"exp{i}" for i in range(cfg.expression_dim)]
    from realm_sim import constants
    return RealmPolicy(model, norm, preset, 30.0, names or list(constants.ARKIT_BLENDSHAPES))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("realm")
    tiny_policy().save(root / "tiny.pt")
    tiny_policy("vico").save(root / "vico.pt")
    rng = np.random.default_rng(0)
    t = np.arange(int(1.7 * 16000)) / 16000
    speech = (0.3 * np.sin(2 * np.pi * 180 * t) * (np.sin(2 * np.pi * 3 * t) > 0) + 0.01 * rng.standard_normal(len(t)))
    audio.save_wav(root / "speech.wav", speech, 16000)
    audio.save_wav(root / "silence.wav", np.zeros(16000), 16000)
    audio.save_wav(root / "short.wav", speech[:4000], 16000)  # 0.25 s: 7 frames < one window of 8
    return root


def test_generate_one_clip_from_wav(files, tmp_path):
    out = tmp_path / "m.npz"
    assert cli.main(["generate", "--audio", str(files / "speech.wav"), "--checkpoint", str(files / "tiny.pt"),
                     "--out", str(out), "--seed", "3"]) == 0
    m = load_motion_npz(out)
    assert m.frames == audio.frames_for_samples(int(1.7 * 16000), 16000, 30.0) == 51
    assert m.is_robot_preset and m.gate.shape == (51,) and np.all((m.gate >= 0) & (m.gate <= 1))
    assert np.all((m.expression >= 0) & (m.expression <= 1))
    assert cli.main(["generate", "--audio", str(files / "speech.wav"), "--checkpoint", str(files / "tiny.pt"),
                     "--out", str(out)]) == 2  # never overwrites without --overwrite
    # a history: its last frame seeds the rollout (different from the neutral start)
    hist = FaceMotion(np.full((3, 52), 0.5), np.full((3, 3), 0.1), 30.0)
    save_motion_npz(tmp_path / "h.npz", hist)
    assert cli.main(["generate", "--audio", str(files / "speech.wav"), "--checkpoint", str(files / "tiny.pt"),
                     "--history", str(tmp_path / "h.npz"), "--out", str(tmp_path / "m2.npz"), "--seed", "3"]) == 0
    assert not np.allclose(load_motion_npz(tmp_path / "m2.npz").pose, m.pose)


def test_bad_input(files, tmp_path):
    p = RealmPolicy.load(files / "tiny.pt")
    silent = p.generate(audio.audio_features(*audio.load_wav(files / "silence.wav"), 30.0), 30.0)
    assert np.isfinite(silent.expression).all() and np.isfinite(silent.pose).all()  # silence: finite motion
    with pytest.raises(InputError, match="shorter than one window"):
        p.generate(audio.audio_features(*audio.load_wav(files / "short.wav"), 30.0), 30.0)
    nan_history = FaceMotion(np.zeros((4, 52)), np.zeros((4, 3)), 30.0)
    nan_history.pose[2, 1] = np.nan
    with pytest.raises(InputError, match="frame 2"):
        p.generate(np.zeros((20, 81), np.float32), 30.0, history=nan_history)
    for column, value in ((7, 1.5), (7, -0.01), (53, 1e6)):  # a blendshape past [0, 1], a head turned 1e6 rad
        wild = FaceMotion(np.zeros((4, 52)), np.zeros((4, 3)), 30.0)
        (wild.expression if column < 52 else wild.pose)[3, column % 52] = value
        with pytest.raises(InputError, match=f"history: frame 3, column {column} = .* is outside"):
            p.generate(np.zeros((20, 81), np.float32), 30.0, history=wild)
    edge = FaceMotion(np.ones((4, 52)), np.full((4, 3), np.pi), 30.0)  # the bounds themselves are accepted
    assert np.isfinite(p.generate(np.zeros((20, 81), np.float32), 30.0, history=edge).expression).all()
    feats = np.zeros((20, 81), np.float32)
    feats[5, 3] = np.inf
    with pytest.raises(InputError, match="frame 5"):
        p.generate(feats, 30.0)
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes((files / "tiny.pt").read_bytes()[:2000])
    other_version = read_checkpoint(files / "tiny.pt")
    other_version["version"] = VERSION + 1
    save_checkpoint(tmp_path / "v2.pt", other_version)
    for path, message in ((corrupt, "corrupt|not a readable"), (tmp_path / "v2.pt", "version"),
                          (tmp_path / "missing.pt", "not found")):
        with pytest.raises(InputError, match=message):
            load_policy(path)
    wav = str(files / "speech.wav")
    assert cli.main(["generate", "--audio", wav, "--checkpoint", str(corrupt), "--out", str(tmp_path / "a.npz")]) == 2
    assert cli.main(["generate", "--audio", wav, "--checkpoint", str(files / "vico.pt"),
                     "--out", str(tmp_path / "b.npz")]) == 2  # another preset
    assert not (tmp_path / "a.npz").exists() and not (tmp_path / "b.npz").exists()


def test_generate_refuses_bad_arguments_without_touching_files(files, tmp_path, capsys):
    """An --out that is not .npz is refused (it used to be written as <stem>.npz over an existing file),
    and bad --threads / --seed values are usage errors, not tracebacks."""
    wav, ckpt = str(files / "speech.wav"), str(files / "tiny.pt")
    mine = tmp_path / "mine.npz"
    mine.write_bytes(b"the user's file")
    for out in ("mine.txt", "mine", "mine.NPZ"):
        assert cli.main(["generate", "--audio", wav, "--checkpoint", ckpt, "--out", str(tmp_path / out),
                         "--overwrite"]) == 2
    assert mine.read_bytes() == b"the user's file" and sorted(p.name for p in tmp_path.iterdir()) == ["mine.npz"]
    (tmp_path / "link.npz").symlink_to(tmp_path / "nowhere.npz")  # a dangling link exists too
    assert cli.main(["generate", "--audio", wav, "--checkpoint", ckpt, "--out", str(tmp_path / "link.npz")]) == 2
    assert (tmp_path / "link.npz").is_symlink()
    (tmp_path / "link.npz").unlink()
    (tmp_path / "folder.npz").mkdir()
    assert cli.main(["generate", "--audio", wav, "--checkpoint", ckpt, "--out", str(tmp_path / "folder.npz"),
                     "--overwrite"]) == 2
    (tmp_path / "folder.npz").rmdir()
    for flag, value in (("--threads", "0"), ("--seed", "-1"), ("--seed", str(2**64))):
        with pytest.raises(SystemExit) as exit_info:
            cli.main(["generate", "--audio", wav, "--checkpoint", ckpt, "--out", str(tmp_path / "a.npz"), flag, value])
        assert exit_info.value.code == 2
    history = tmp_path / "strings.npz"
    np.savez(history, blendshapes=np.full((2, 52), "x"), head=np.zeros((2, 3)), fps=30.0)
    assert cli.main(["generate", "--audio", wav, "--checkpoint", ckpt, "--history", str(history),
                     "--out", str(tmp_path / "a.npz")]) == 2
    assert not (tmp_path / "a.npz").exists()
    save_motion_npz(history, FaceMotion(np.zeros((2, 52)), np.zeros((2, 3)), 24.0))
    capsys.readouterr()
    assert cli.main(["generate", "--audio", wav, "--checkpoint", ckpt, "--history", str(history),
                     "--out", str(tmp_path / "a.npz")]) == 2
    assert f"{history}: history: 24.0 fps but the checkpoint runs at 30.0 fps" in capsys.readouterr().err


def test_streaming_is_frame_synchronous_and_matches_offline(files):
    p = RealmPolicy.load(files / "tiny.pt")
    assert p.cfg.causal
    samples, sr = audio.load_wav(files / "speech.wav")
    offline = p.generate(audio.audio_features(samples, sr, 30.0), 30.0, seed=5)
    stream = RealmStream(p, sr, seed=5)
    assert stream.latency_s == pytest.approx(1.5 / 30.0, abs=1.0 / sr)
    rng = np.random.default_rng(1)
    pos, got = 0, []
    while pos < len(samples):
        n = int(rng.integers(100, 2500))
        out = stream.push(samples[pos:pos + n])
        pos = min(pos + n, len(samples))
        if out is not None:
            got.append(out)
        ready = sum(audio.support_end(k, sr, 30.0) <= pos for k in range(offline.frames + 2))
        assert sum(m.frames for m in got) == ready  # each frame as soon as its feature's audio is in, none early
    x = np.concatenate([m.expression for m in got])
    r = np.concatenate([m.pose for m in got])
    n = len(x)
    assert n >= offline.frames - 2
    np.testing.assert_allclose(x, offline.expression[:n], atol=1e-5)
    np.testing.assert_allclose(r, offline.pose[:n], atol=1e-5)


def test_batch_generate_one_file_per_clip(files, tmp_path):
    data = tmp_path / "data"
    subprocess.run([sys.executable, "-m", "realm_sim", "dataset", "synth", "--out", str(data), "--clips", "7",
                    "--duration-s", "4", "5", "--seed", "2"], check=True, capture_output=True, cwd=ROOT)
    ds = open_dataset(data)
    out = tmp_path / "gen"
    assert cli.main(["generate", "--data", str(data), "--split", "test", "--checkpoint", str(files / "tiny.pt"),
                     "--out", str(out)]) == 0
    for clip in ds.clips("test"):
        m = load_motion_npz(out / "test" / f"{clip.clip_id}.npz")
        assert m.frames == clip.frames and m.gate is not None
    assert cli.main(["generate", "--data", str(data), "--split", "test", "--checkpoint", str(files / "vico.pt"),
                     "--out", str(tmp_path / "gen2")]) == 2  # a vico checkpoint on robot data
    history = tmp_path / "h.npz"
    save_motion_npz(history, FaceMotion(np.zeros((2, 52)), np.zeros((2, 3)), 30.0))
    assert cli.main(["generate", "--data", str(data), "--checkpoint", str(files / "tiny.pt"), "--history",
                     str(history), "--out", str(tmp_path / "gen3")]) == 2  # batch mode seeds from the truth
    assert not (tmp_path / "gen2").exists() and not (tmp_path / "gen3").exists()
    neutral = tmp_path / "neutral"  # --from-neutral: each clip as `generate --audio` starts it, seed + its index
    assert cli.main(["generate", "--data", str(data), "--split", "test", "--checkpoint", str(files / "tiny.pt"),
                     "--from-neutral", "--seed", "3", "--out", str(neutral)]) == 0
    policy = RealmPolicy.load(files / "tiny.pt")
    for i, clip in enumerate(ds.clips("test")):
        alone = policy.generate(clip.speaker_features, clip.fps, history=None, seed=3 + i)
        np.testing.assert_allclose(load_motion_npz(neutral / "test" / f"{clip.clip_id}.npz").expression,
                                   alone.expression, atol=1e-5)
    assert cli.main(["generate", "--audio", str(files / "speech.wav"), "--from-neutral", "--checkpoint",
                     str(files / "tiny.pt"), "--out", str(tmp_path / "one.npz")]) == 2  # batch mode only


@pytest.fixture(scope="module")
def default_checkpoint_run(tmp_path_factory):
    """The default checkpoint, generating from the neutral face, and the mean listener on a small speech
    benchmark drawn with a seed it was not trained on (every split: none of its clips was trained on)."""
    data = tmp_path_factory.mktemp("default") / "data"
    subprocess.run([sys.executable, "-m", "realm_sim", "dataset", "synth", "--out", str(data), "--clips", "14",
                    "--duration-s", "20", "25", "--seed", "11"], check=True, capture_output=True, cwd=ROOT)
    ds = open_dataset(data)
    policy = RealmPolicy.load()
    mean_frame = np.concatenate([c.listener_motion.expression for c in ds.clips("train")]).mean(axis=0)
    clips = ds.clips("train") + ds.clips("test") + ds.clips("ood")
    pred = [policy.generate(c.speaker_features, c.fps, history=None, seed=i) for i, c in enumerate(clips)]
    coarse = [policy.generate_coarse(c.speaker_features, c.fps).expression for c in clips]
    base = [np.repeat(mean_frame[None], c.listener_motion.frames, axis=0) for c in clips]
    return policy, clips, pred, coarse, base


def test_default_checkpoint_beats_the_mean_listener(default_checkpoint_run):
    policy, clips, pred, coarse, base = default_checkpoint_run
    gt = [c.listener_motion.expression for c in clips]
    assert policy.preset == "robot" and DEFAULT_CHECKPOINT.stat().st_size < 10_000_000
    assert metrics.l1(coarse, gt) < metrics.l1(base, gt)
    assert metrics.fid_delta_fm([p.expression for p in pred], gt)[0] < metrics.fid_delta_fm(base, gt)[0]


def test_default_checkpoint_blinks_like_the_data_with_the_truths_variance(default_checkpoint_run):
    _, clips, pred, _, _ = default_checkpoint_run
    report = evaluation.blink_report(evaluation.PairedSet([c.clip_id for c in clips], pred,
                                                          [c.listener_motion for c in clips]))
    assert report["rate_error_bpm"] <= 3.0 and report["duration_error_ms"] <= 40.0, report
    var_p = metrics.temporal_variance([p.expression for p in pred])
    var_g = metrics.temporal_variance([c.listener_motion.expression for c in clips])
    assert abs(var_p - var_g) <= 0.25 * var_g, (var_p, var_g)


def test_default_checkpoint_stays_still_on_silence_and_seeds_move_its_blinks(default_checkpoint_run):
    policy = default_checkpoint_run[0]
    silence = audio.audio_features(np.zeros(20 * 16000, np.float32), 16000, 30.0)
    still = policy.generate(silence, 30.0, seed=0)
    assert max(evaluation.drift_report([still])["max_excursion_deg"].values()) <= 3.0
    speech = audio.audio_features(*audio.load_wav(ROOT / "assets" / "example_speech.wav"), 30.0)
    a, b, again = (policy.generate(speech, 30.0, seed=s) for s in (0, 1, 0))
    starts = [[s for s, _ in detectors.detect_blinks(detectors.eye_openness_from_blendshapes(m.blendshapes), 30.0)]
              for m in (a, b)]
    assert starts[0] and starts[1] and starts[0] != starts[1]
    assert np.array_equal(a.expression, again.expression) and np.array_equal(a.pose, again.pose)


def test_default_checkpoint_reacts_to_every_cue_type(default_checkpoint_run):
    _, clips, pred, _, _ = default_checkpoint_run
    response = evaluation.reaction_response(evaluation.PairedSet(
        [c.clip_id for c in clips], pred, [c.listener_motion for c in clips], None, [c.truth for c in clips]))
    for kind, r in response.items():
        assert r["cues"] >= 4, (kind, r)  # a share of the truth's response needs a few cues to mean anything
        assert 0.6 <= r["fraction"] <= 1.5, (kind, r)
        assert abs(r["pred_onset_lag_frames"] - r["gt_onset_lag_frames"]) <= 2, (kind, r)
