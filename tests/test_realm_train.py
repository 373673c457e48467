"""REALM training: a tiny model overfits, a run resumes bit-exactly, and two CPU processes train under DDP."""

import csv
import json
import os
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from realm_tiny import TINY, one_thread  # noqa: F401 (one_thread: autouse fixture)

from policies.realm.checkpoint import read_checkpoint, save_checkpoint
from policies.realm.train import TrainConfig, Trainer
from realm_sim.errors import InputError
from realm_sim.motion import FaceMotion

ROOT = Path(__file__).resolve().parents[1]


def toy_dataset(n_clips=3, frames=64, seed=0):
    """Clips whose listener sways at a per-clip frequency (predictable from its own history)."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / 30.0
    clips = []
    for i in range(n_clips):
        x = 0.3 + 0.2 * np.sin(2 * np.pi * (0.5 + 0.1 * i) * t)[:, None] * np.linspace(0.2, 1, 52)[None]
        r = 0.1 * np.cos(2 * np.pi * 0.7 * t)[:, None] * np.ones((1, 3))
        features = rng.standard_normal((frames, 81)).astype(np.float32)
        clips.append(SimpleNamespace(clip_id=f"c{i}", speaker_features=features,
                                     listener_motion=FaceMotion(x, r, 30.0)))
    return SimpleNamespace(preset="robot", fps=30.0, splits=("train",), clips=lambda split: clips)


def test_tiny_model_overfits_a_tiny_set():
    config = TrainConfig(model={**TINY, "dropout": 0.0}, stage1_epochs=120, stage2_epochs=0, batch_size=16,
                         stride_frames=4, stage1_lr=3e-3, seed_history_prob=0.0)
    trainer = Trainer(toy_dataset(frames=48), config, progress=False)
    trainer.validate = lambda: {}  # speed: no validation pass per epoch
    trainer.run()
    first, last = trainer.history[0]["train_l1"], trainer.history[-1]["train_l1"]
    assert last < first / 10, (first, last)


@pytest.mark.parametrize("spectral_norm", [False, True])
def test_resume_is_bit_exact_across_the_stage_boundary(tmp_path, spectral_norm):
    config = TrainConfig(model=TINY, stage1_epochs=2, stage2_epochs=1, batch_size=8, stride_frames=8,
                         spectral_norm=spectral_norm)
    full = Trainer(toy_dataset(), config, tmp_path / "full", progress=False)
    full.run()
    part = Trainer(toy_dataset(), config, tmp_path / "part", progress=False)
    part.run(stop_after=2)
    assert not (tmp_path / "part" / "model.pt").exists()
    with pytest.raises(InputError, match="not empty"):
        Trainer(toy_dataset(), config, tmp_path / "part", progress=False)
    resumed = Trainer(toy_dataset(), config, tmp_path / "part", resume=True, progress=False)
    assert resumed.epoch == 2 and resumed.stage == 2
    resumed.run()
    a, b = read_checkpoint(tmp_path / "full" / "checkpoint.pt"), read_checkpoint(tmp_path / "part" / "checkpoint.pt")
    for key in ("generator", "discriminator"):
        assert a[key].keys() == b[key].keys()
        for name in a[key]:
            assert torch.equal(a[key][name], b[key][name]), (key, name)
    with open(tmp_path / "part" / "log.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3] and rows[2]["stage"] == "2"
    assert rows[0]["val_l1_exp"] != ""


def test_stage_two_input_is_the_frozen_coarse_rollout_of_each_segment():
    config = TrainConfig(model=TINY, stage1_epochs=1, stage2_epochs=1, batch_size=8, stride_frames=8)
    trainer = Trainer(toy_dataset(), config, progress=False)
    trainer.run(stop_after=1)
    frozen = trainer._freeze_coarse()
    audio, motion, _, _ = trainer.train_data.tensors
    trainer.model.coarse.eval()
    with torch.no_grad():
        for i in (0, len(audio) - 1):
            a, repeated, _, _, seeded = trainer._batch_inputs(audio[i:i + 1], motion[i:i + 1], train=False)
            assert seeded.all()
            full = trainer.norm.motion(motion[i:i + 1, :TINY["window"]])
            for variant, history in enumerate((full, repeated)):
                expected = trainer.model.coarse(a, history)[0][0, ..., :52]
                torch.testing.assert_close(frozen[variant, i], expected, rtol=1e-5, atol=1e-6)
    assert not torch.allclose(frozen[0], frozen[1])


def test_l1_finetuning_phase_fits_with_l1_and_resumes_bit_exactly(tmp_path):
    config = TrainConfig(model=TINY, stage1_epochs=1, l1_finetune_epochs=1, stage2_epochs=1, batch_size=8,
                         stride_frames=8, reconstruction="mse", lambda_reconstruction=10.0)
    full = Trainer(toy_dataset(), config, tmp_path / "full", progress=False)
    full.run()
    for stop in (1, 2):  # stop at the end of stage I, then at the end of the fine-tuning
        part = Trainer(toy_dataset(), config, tmp_path / "part", resume=stop > 1, progress=False)
        part.run(stop_after=stop)
        assert part.phase == stop  # the next phase's optimiser is what the checkpoint holds
    resumed = Trainer(toy_dataset(), config, tmp_path / "part", resume=True, progress=False)
    assert resumed.epoch == 2 and resumed.phase == 2 and resumed.stage == 2
    resumed.run()
    a, b = read_checkpoint(tmp_path / "full" / "checkpoint.pt"), read_checkpoint(tmp_path / "part" / "checkpoint.pt")
    for name in a["generator"]:
        assert torch.equal(a["generator"][name], b["generator"][name]), name
    with open(tmp_path / "full" / "log.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["stage"] for r in rows] == ["1", "1", "2"]
    def l1_loss(row):  # the stage-I loss if its fit term is the L1 at weight 1
        return (float(row["train_l1"]) + float(row["train_velocity"]) + 5.0 * float(row["train_boundary"])
                + float(row["train_event"] or 0))  # the event hazards' cross-entropy, weight 1
    assert float(rows[1]["train_loss"]) == pytest.approx(l1_loss(rows[1]), rel=1e-4)  # the fine-tuning epoch
    assert float(rows[0]["train_loss"]) != pytest.approx(l1_loss(rows[0]), rel=1e-2)  # squared error x10


@pytest.mark.parametrize("model, message", [({"heads": 2}, "alibi_slopes has 4 slopes for 2 heads"),
                                            ({"width": 30}, "width 30 is not a multiple of heads 4"),
                                            ({"lstm_width": 8}, "REALM config: unknown fields lstm_width"),
                                            ({"width": 0}, "width must be an integer >= 1, got 0"),
                                            ({"decoder_layers": 0}, "decoder_layers must be an integer >= 1"),
                                            ({"lstm_hidden": 2.5}, "lstm_hidden must be an integer"),
                                            ({"dropout": 2.0}, r"dropout must be a number in \[0, 1\)"),
                                            ({"delay_frames": 16}, "delay_frames 16 must be below the window"),
                                            ({"window": 1}, "window must be an integer >= 2, got 1"),
                                            ({"gated_fusion": "yes"}, "gated_fusion must be true or false"),
                                            ({"alibi_slopes": [float("nan")] * 4}, "alibi_slopes must be finite"),
                                            ({"width": 31, "heads": 1, "alibi_slopes": [1]}, "width 31 must be even"),
                                            ({"width": 40000}, r"parameters needs .* GiB, more than this machine"),
                                            ({"speaker_layers": 100000}, "speaker_layers must be at most 64")])
def test_bad_model_config_is_a_one_line_input_error(model, message):
    with pytest.raises(InputError, match=message):
        Trainer(toy_dataset(), TrainConfig(model=model, stage1_epochs=1, stage2_epochs=0), progress=False)


def test_a_run_folder_that_cannot_be_made_is_refused_before_training(tmp_path, capsys):
    from realm_sim import cli
    (tmp_path / "notes.txt").write_text("x")
    assert cli.main(["train", "--data", str(tmp_path), "--out", str(tmp_path / "notes.txt" / "run")]) == 2
    assert "cannot write the run folder here" in capsys.readouterr().err


def test_diverging_or_mismatched_runs_are_input_errors_and_leave_no_run_folder(tmp_path):
    """A loss that is no longer finite stops the run with a one-line error; the run folder (with its
    config.json) appears only with the first epoch's checkpoint. A run of other dimensions does not resume."""
    config = TrainConfig(model=TINY, stage1_epochs=2, stage2_epochs=0, stage1_lr=1e10, warmup_fraction=0.0,
                         batch_size=8, stride_frames=8)
    with pytest.raises(InputError, match=r"epoch 1: .* not finite \(training diverged"):
        Trainer(toy_dataset(), config, tmp_path / "diverged", progress=False).run()
    assert not (tmp_path / "diverged").exists()
    small = TrainConfig(model=TINY, stage1_epochs=1, stage2_epochs=0, batch_size=8, stride_frames=8)
    Trainer(toy_dataset(), small, tmp_path / "run", progress=False).run()
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["checkpoint.pt", "config.json", "log.csv",
                                                                     "model.pt"]
    Trainer(toy_dataset(), TrainConfig(model=TINY, stage1_epochs=0, stage2_epochs=0), tmp_path / "untrained",
            progress=False).run()
    assert sorted(p.name for p in (tmp_path / "untrained").iterdir()) == ["config.json", "model.pt"]
    wider = TrainConfig(model={**TINY, "decoder_ff": 48}, stage1_epochs=1, stage2_epochs=0, batch_size=8,
                        stride_frames=8)
    data = read_checkpoint(tmp_path / "run" / "checkpoint.pt")
    data["train_config"] = asdict(wider)  # the same training settings, another model
    save_checkpoint(tmp_path / "run" / "checkpoint.pt", data)
    with pytest.raises(InputError, match="does not fit this data set's dimensions or the config's model"):
        Trainer(toy_dataset(), wider, tmp_path / "run", resume=True, progress=False)


def test_two_process_ddp_run(tmp_path):
    data = tmp_path / "data"
    subprocess.run([sys.executable, "-m", "realm_sim", "dataset", "synth", "--out", str(data), "--clips", "6",
                    "--duration-s", "4", "5", "--seed", "3"], check=True, capture_output=True, cwd=ROOT)
    config = tmp_path / "train.json"
    config.write_text(json.dumps({"model": TINY, "stage1_epochs": 1, "stage2_epochs": 1, "batch_size": 16,
                                  "stride_frames": 8}))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    run = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
                          "-m", "realm_sim", "train", "--data", str(data), "--out", str(tmp_path / "run"),
                          "--config", str(config), "--no-progress"],
                         capture_output=True, text=True, cwd=ROOT, env=env, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    ckpt = read_checkpoint(tmp_path / "run" / "model.pt")
    assert ckpt["preset"] == "robot" and ckpt["config"]["width"] == 32
    with open(tmp_path / "run" / "log.csv") as f:
        assert [r["stage"] for r in csv.DictReader(f)] == ["1", "2"]


@pytest.mark.parametrize("settings, message", [
    ([1, 2], "expected an object of fields, got list"),
    ({"stage1_epochs": "x"}, "stage1_epochs must be an integer, got 'x'"),
    ({"stage1_epochs": 1.5}, "stage1_epochs must be an integer"),
    ({"stage2_epochs": -1}, "stage2_epochs must be >= 0, got -1"),
    ({"batch_size": 0}, "batch_size must be >= 1"),
    ({"seed_history_prob": 1.5}, r"seed_history_prob must be in \[0, 1\]"),
    ({"stage2_lr": float("nan")}, "stage2_lr must be >= 0, got nan"),
    ({"model": [1]}, "model must be an object"),
    ({"spectral_norm": 1}, "spectral_norm must be true or false, got 1"),
    ({"epochs": 3}, "unknown fields epochs")])
def test_bad_training_config_is_a_one_line_input_error(settings, message):
    with pytest.raises(InputError, match=message):
        TrainConfig.from_dict(settings)


def test_stage_one_fit_term_is_l1_or_squared_error():
    with pytest.raises(InputError, match="reconstruction"):
        TrainConfig(reconstruction="huber")
    weights = {}
    for fit in ("l1", "mse"):
        config = TrainConfig(model=TINY, stage1_epochs=1, stage2_epochs=0, batch_size=16, stride_frames=8,
                             reconstruction=fit, lambda_reconstruction=10.0)
        trainer = Trainer(toy_dataset(), config, progress=False)
        trainer.validate = lambda: {}
        weights[fit] = trainer.run().coarse.decoder.expression_head.weight.detach().clone()
        assert np.isfinite(trainer.history[-1]["train_l1"]) and trainer.history[-1]["train_l1"] > 0  # L1 either way
    assert not torch.equal(weights["l1"], weights["mse"])


def test_segments_carry_the_speaker_context_before_the_first_target_window():
    from policies.realm.train import segments
    t, f, w, k = 64, 3, 8, 2
    audio = np.arange(t, dtype=np.float32)[:, None].repeat(f, axis=1)
    motion = np.zeros((t, 55), np.float32)
    onsets = np.zeros((t, 2), np.float32)
    onsets[20, 1] = 1.0
    a, m, o = segments([(audio, motion, onsets)], w, k, stride=8, context_windows=1)
    assert a.shape[1:] == ((1 + k) * w, f) and m.shape[1:] == ((1 + k) * w, 55) and o.shape[1:] == (k * w, 2)
    # segment s: history frames s..s+W-1, targets from s+W; the context starts one window before the targets
    assert a[0, :, 0].tolist() == list(range(0, 3 * w))
    assert a[1, :, 0].tolist() == list(range(8, 8 + 3 * w))
    assert o[0, 20 - w, 1] == 1.0  # onsets are on the target frames' timeline
    a2, _, _ = segments([(audio, motion, onsets)], w, k, stride=8, context_windows=2)
    assert a2[0, :, 0].tolist() == [0.0] * w + list(range(0, 3 * w))  # before the clip: its first frame


def test_neutral_history_and_pose_weight_settings():
    config = TrainConfig(model=TINY, stage1_epochs=1, stage2_epochs=0, batch_size=8, stride_frames=8,
                         neutral_history_prob=1.0, seed_history_prob=0.0, reconstruction="mse", lambda_pose=5.0)
    trainer = Trainer(toy_dataset(), config, progress=False)
    audio, motion, _, _ = trainer.train_data.tensors
    _, history, _, _, _ = trainer._batch_inputs(audio[:4], motion[:4], train=True)
    assert torch.allclose(history, trainer.norm.motion(torch.zeros(1, 1, 55)).expand_as(history))
    trainer.run()
    for bad, message in (({"neutral_history_prob": 1.5}, "neutral_history_prob must be in"),
                         ({"lambda_pose": -1}, "lambda_pose must be >= 0")):
        with pytest.raises(InputError, match=message):
            TrainConfig(**bad)


def test_voice_warp_moves_the_mel_bands_of_training_samples_only():
    from policies.realm.train import warp_mel

    bands = torch.arange(81.0).expand(2, 5, 81)
    warped = warp_mel(bands, torch.tensor([1.0, 1.25]))
    assert torch.equal(warped[0], bands[0])  # factor 1: unchanged
    assert torch.allclose(warped[1, :, 10], torch.full((5,), 8.0)) and torch.equal(warped[1, :, 80], bands[1, :, 80])
    config = TrainConfig(model=TINY, stage1_epochs=1, stage2_epochs=0, batch_size=8, stride_frames=8, voice_warp=0.1)
    trainer = Trainer(toy_dataset(), config, progress=False)
    audio, motion, _, _ = trainer.train_data.tensors
    train_audio = trainer._batch_inputs(audio[:4], motion[:4], train=True)[0]
    val_audio = trainer._batch_inputs(audio[:4], motion[:4], train=False)[0]
    assert torch.equal(val_audio, trainer.norm.audio(audio[:4])) and not torch.equal(train_audio, val_audio)
    assert torch.equal(train_audio[..., 80], val_audio[..., 80])  # the log energy stays
    with pytest.raises(InputError, match=r"voice_warp must be in \[0, 1\]"):
        TrainConfig(voice_warp=1.5)


def test_the_shipped_small_config_trains_and_generates(tmp_path):
    """experiments/configs/small_speech.json is the default checkpoint's recipe with fewer epochs (docs/realm.md,
    "A small training run"): it trains end to end through the CLI and the model generates from speech."""
    from realm_sim.cli import main
    from realm_sim.motion import load_motion_npz

    sys.path.insert(0, str(ROOT / "experiments"))
    from train_default_checkpoint import DEFAULT_TRAINING

    config = ROOT / "experiments" / "configs" / "small_speech.json"
    settings = json.loads(config.read_text())
    shortened = ("stage1_epochs", "stage2_epochs", "seed")
    assert {k: v for k, v in settings.items() if k not in shortened} == \
        {k: v for k, v in DEFAULT_TRAINING.items() if k not in shortened}
    assert settings["stage1_epochs"] < DEFAULT_TRAINING["stage1_epochs"]
    data, run = tmp_path / "data", tmp_path / "run"
    subprocess.run([sys.executable, "-m", "realm_sim", "dataset", "synth", "--out", str(data), "--clips", "4",
                    "--duration-s", "6", "8", "--seed", "3"], check=True, capture_output=True, cwd=ROOT)
    assert main(["train", "--data", str(data), "--out", str(run), "--config", str(config), "--no-progress"]) == 0
    rows = list(csv.DictReader((run / "log.csv").open()))
    assert len(rows) == settings["stage1_epochs"] + settings["stage2_epochs"]
    out = tmp_path / "motion.npz"
    assert main(["generate", "--audio", str(ROOT / "assets" / "example_speech.wav"), "--checkpoint",
                 str(run / "model.pt"), "--out", str(out)]) == 0
    motion = load_motion_npz(out)
    assert motion.frames > 0 and np.isfinite(motion.blendshapes).all() and np.isfinite(motion.head).all()
