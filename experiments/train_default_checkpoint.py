"""Make the default robot-preset checkpoint: synthetic benchmark -> two-stage training -> assets/realm_robot.pt.

Usage:
    python experiments/train_default_checkpoint.py [--work runs/default] [--clips 48] [--seed 0]

Writes the data set and run folder under --work, copies the trained generator to
assets/realm_robot.pt, and evaluates it against a mean-listener baseline on the synthetic test
split (L1, FID_dfm and temporal variance of the expression block, realm_sim.metrics), printing
the figures and saving them with the training time in experiments/results/default_checkpoint.json.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from realm_sim import metrics, synth  # noqa: E402
from realm_sim.atomic import atomic_path  # noqa: E402
from realm_sim.datasets import open_dataset  # noqa: E402
from policies.realm import RealmPolicy  # noqa: E402
from policies.realm.train import TrainConfig, Trainer  # noqa: E402

# The default checkpoint's training settings (everything else as TrainConfig's defaults).
DEFAULT_TRAINING = {"stage1_epochs": 12, "stage2_epochs": 9, "batch_size": 32, "stride_frames": 16,
                    "segment_windows": 4, "seed_history_prob": 0.5}


def evaluate(policy: RealmPolicy, dataset, split: str = "test", seed: int = 0) -> dict:
    """REALM vs the mean listener (mean training frame) on one split, expression block."""
    clips = dataset.clips(split)
    train = dataset.clips("train")
    mean_frame = np.concatenate([c.listener_motion.expression for c in train]).mean(axis=0)
    pred, base, gt = [], [], []
    for i, clip in enumerate(clips):
        m = clip.listener_motion
        history = type(m)(m.expression[:1], m.pose[:1], m.fps, m.names)
        pred.append(policy.generate(clip.speaker_features, clip.fps, history=history, seed=seed + i).expression)
        base.append(np.repeat(mean_frame[None], m.frames, axis=0))
        gt.append(np.asarray(m.expression))
    out = {}
    for name, p in (("realm", pred), ("mean_listener", base)):
        out[name] = {"l1_exp": metrics.l1(p, gt), "fid_dfm_exp": metrics.fid_delta_fm(p, gt)[0],
                     "var_exp": metrics.temporal_variance(p)}
    out["ground_truth"] = {"var_exp": metrics.temporal_variance(gt)}
    out["test_clips"] = len(clips)
    return out


@torch.inference_mode()
def diagnose(policy: RealmPolicy, dataset, split: str = "test") -> dict:
    """Expression variance of the coarse pathway alone: rolled out on its own output (as `generate`), and fed
    the ground truth's previous window as history ("teacher-forced", which inference never has)."""
    model, w = policy.model, policy.cfg.window
    rollout, forced, gt = [], [], []
    for clip in dataset.clips(split):
        m = clip.listener_motion
        audio, t = policy.audio_tensor(clip.speaker_features)
        truth = np.concatenate([m.expression, m.pose], axis=1)
        truth = policy.norm.motion(torch.as_tensor(np.concatenate(
            [truth, np.repeat(truth[-1:], len(audio) - t, axis=0)]), dtype=torch.float32))
        speaker = model.coarse.speaker(audio.reshape(-1, w, audio.shape[1]))
        seed = truth[:1].expand(w, -1)[None]
        own, fed = [], []
        for k in range(len(speaker)):
            seed, _ = model.coarse.step(speaker[k:k + 1], seed)
            own.append(seed[0])
            fed.append(model.coarse.step(speaker[k:k + 1], truth[(k - 1) * w:k * w][None] if k else
                                         truth[:1].expand(w, -1)[None])[0][0])
        rollout.append(policy.to_motion(torch.cat(own)[:t], None).expression)
        forced.append(policy.to_motion(torch.cat(fed)[:t], None).expression)
        gt.append(np.asarray(m.expression))
    return {"coarse_rollout_var_exp": metrics.temporal_variance(rollout),
            "coarse_teacher_forced_var_exp": metrics.temporal_variance(forced),
            "coarse_rollout_l1_exp": metrics.l1(rollout, gt)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", default=str(ROOT / "runs" / "default_checkpoint"))
    parser.add_argument("--clips", type=int, default=48)
    parser.add_argument("--duration-s", type=float, nargs=2, default=(20.0, 30.0))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--asset", default=str(ROOT / "assets" / "realm_robot.pt"))
    parser.add_argument("--resume", action="store_true", help="continue an interrupted run in --work")
    parser.add_argument("--evaluate-only", action="store_true",
                        help="re-evaluate --asset on the benchmark in --work and update the results file")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    work = Path(args.work)
    data_dir, run_dir = work / "data", work / "run"
    start = time.perf_counter()
    if not (data_dir / "dataset.json").is_file():
        synth.generate_dataset(synth.SynthConfig(clips=args.clips, seed=args.seed,
                                                 duration_s=tuple(args.duration_s)), data_dir)
    dataset = open_dataset(data_dir)
    data_s = time.perf_counter() - start
    out = ROOT / "experiments" / "results" / "default_checkpoint.json"
    if args.evaluate_only:
        policy = RealmPolicy.load(args.asset)
        result = {**json.loads(out.read_text()), **evaluate(policy, dataset, "test", seed=args.seed),
                  "diagnosis": diagnose(policy, dataset, "test")}
        with atomic_path(out) as tmp:
            tmp.write_text(json.dumps(result, indent=2))
        print(json.dumps(result, indent=2))
        return 0
    config = TrainConfig.from_dict({**DEFAULT_TRAINING, "seed": args.seed})
    trainer = Trainer(dataset, config, run_dir, resume=args.resume, threads=args.threads)
    trainer.run()
    train_s = time.perf_counter() - start - data_s
    with atomic_path(args.asset) as tmp:
        shutil.copyfile(run_dir / "model.pt", tmp)
    policy = RealmPolicy.load(args.asset)
    result = evaluate(policy, dataset, "test", seed=args.seed)
    result["diagnosis"] = diagnose(policy, dataset, "test")
    result.update({"data_seconds": round(data_s, 1), "train_seconds": round(train_s, 1),
                   "threads": args.threads, "train_segments": len(trainer.train_data), "benchmark_clips": args.clips,
                   "duration_s": list(args.duration_s), "training": DEFAULT_TRAINING,
                   "checkpoint_bytes": Path(args.asset).stat().st_size})
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
