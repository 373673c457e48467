"""Make the default robot-preset checkpoint: speech benchmark -> two-stage training -> assets/realm_robot.pt.

Usage:
    python experiments/train_default_checkpoint.py [--work runs/default_checkpoint] [--clips 96] [--seed 0]
        [--eval-seed 1 --eval-clips 80] [--evaluate-only] [--asset OUT.pt --results OUT.json]
        [--model FIELD=VALUE ...] [--train FIELD=VALUE ...]

Writes the training benchmark (the speech speaker, seed --seed) and the run folder under --work,
copies the trained generator to assets/realm_robot.pt, then measures it as its user meets it, every
clip generated from the neutral face:
- on the test and ood splits of a speech benchmark drawn with --eval-seed (never trained on): the
  paper's metrics against the truth and the baselines, `reaction_response`, blinks and drift
  (`realm_sim.evaluation`), and the coarse output's L1 beside the mean listener's;
- stillness: the head on 20 s of silence, and on 3 minutes of unseen speech (the ood clips' voices,
  held out of training, one after another);
- the bundled speech (`assets/example_speech.wav`, truth unknown): nods after pauses, blinks per
  minute, drift; and whether two seeds blink at different times and one seed repeats its bytes.
The figures and the training time go to experiments/results/default_checkpoint.json. `--model` sets
RealmConfig fields and `--train` TrainConfig fields (VALUE as JSON, e.g. `--model reaction_events=false`)
to measure a change against the default: give it its own --work, --asset and --results.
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

from policies.baselines import make_baseline  # noqa: E402
from policies.realm import RealmPolicy  # noqa: E402
from policies.realm.train import TrainConfig, Trainer  # noqa: E402
from realm_sim import audio, constants, detectors, evaluation  # noqa: E402
from realm_sim.atomic import atomic_path, json_safe, write_json  # noqa: E402
from realm_sim.data import synth
from realm_sim.data.datasets import open_dataset  # noqa: E402
from realm_sim.evaluation import metrics
from realm_sim.motion import FaceMotion  # noqa: E402

# The default checkpoint's training settings (everything else as TrainConfig's and RealmConfig's defaults:
# the speaker memory over the previous window, per-frame decoder queries, absolute coarse output and the
# event sampler). Stage I fits with the squared error x10 (with the paper's L1 from the start the coarse
# pathway does not learn the cue-locked reactions, docs/realm.md), the pose block's 5 times, at a stage-I
# learning rate of 3e-4 (at 1e-3 the loss rose again after the warm-up and nothing reacted); rollouts of 8
# windows start from the true history, its last frame repeated or the neutral face. The event hazards'
# cross-entropy weighs 30 (at 1 they stayed at the events' base rate for epochs; at 30 they learnt the
# nods' timing in fewer epochs than at 10). Each sample's mel axis is warped by up to 10% (`voice_warp`),
# so that the reactions carry over to voices the training never heard (docs/realm.md).
DEFAULT_TRAINING = {"stage1_epochs": 22, "l1_finetune_epochs": 0, "stage2_epochs": 3, "stage2_lr": 1e-3,
                    "spectral_norm": True, "batch_size": 32, "stride_frames": 16, "segment_windows": 8,
                    "seed_history_prob": 0.3, "neutral_history_prob": 0.3, "reconstruction": "mse",
                    "lambda_reconstruction": 10.0, "lambda_pose": 5.0, "stage1_lr": 3e-4, "lambda_event": 30.0,
                    "voice_warp": 0.1}
BASELINES = {"mean_listener": {}, "nearest_neighbour": {}, "speaker_mirror": {},
             "sequence_regressor": {"epochs": 8, "hidden": 64, "window_frames": 128, "stride_frames": 32}}
SILENCE_S, LONG_SPEECH_S = 20.0, 180.0


def generate_split(policy, clips, seed: int = 0, speaker_motion: bool = False) -> list[FaceMotion]:
    """`generate` on every clip from the neutral face (no history), clip i seeded seed + i."""
    out = []
    for i, clip in enumerate(clips):
        kwargs = {"speaker_motion": clip.speaker_motion} if speaker_motion else {}
        out.append(policy.generate(clip.speaker_features, clip.fps, history=None, seed=seed + i, **kwargs))
    return out


def split_figures(policy: RealmPolicy, baselines: dict, dataset, split: str) -> dict:
    clips = dataset.clips(split)
    gt = [c.listener_motion for c in clips]
    truths = [c.truth for c in clips]
    pred = generate_split(policy, clips)
    report = evaluation.evaluate(evaluation.PairedSet([c.clip_id for c in clips], pred, gt,
                                                      [c.speaker_motion for c in clips], truths))
    m = report["metrics"]["expression"]
    out = {"clips": len(clips), "realm": {"l1_exp": m["l1"], "fid_delta_fm_exp": m["fid_delta_fm"],
                                          "var_exp": m["var"], "gt_var_exp": m["var_gt"],
                                          "var_share_of_truth": m["var"] / m["var_gt"],
                                          "coarse_l1_exp": metrics.l1(
                                              [policy.generate_coarse(c.speaker_features, c.fps).expression
                                               for c in clips], [g.expression for g in gt])},
           "reaction_response": report["reaction_response"], "blinks": report["blinks"], "drift": report["drift"],
           "baselines": {}}
    for name, base in baselines.items():
        p = generate_split(base, clips, speaker_motion=name == "speaker_mirror")
        bm = metrics.motion_metrics(p, gt)["expression"]
        out["baselines"][name] = {"l1_exp": bm["l1"], "fid_delta_fm_exp": bm["fid_delta_fm"], "var_exp": bm["var"]}
    return out


def speech_figures(policy: RealmPolicy, dataset_ood) -> dict:
    """Stillness on silence and on 3 minutes of unseen speech; the bundled speech; seeds."""
    fps = policy.fps
    silence = audio.audio_features(np.zeros(int(SILENCE_S * 16000), np.float32), 16000, fps)
    on_silence = policy.generate(silence, fps, seed=0)
    long_samples = []
    for clip in dataset_ood.clips("ood"):
        long_samples.append(audio.load_wav(clip.audio_path)[0])
        if sum(len(x) for x in long_samples) >= LONG_SPEECH_S * 16000:
            break
    long_samples = np.concatenate(long_samples)[:int(LONG_SPEECH_S * 16000)]
    on_speech = policy.generate(audio.audio_features(long_samples, 16000, fps), fps, seed=0)
    bundled, sr = audio.load_wav(constants.ASSETS_DIR / "example_speech.wav")
    features = audio.audio_features(bundled, sr, fps)
    runs = [policy.generate(features, fps, seed=s) for s in (0, 1, 0)]
    starts = [[round(s, 3) for s, _ in detectors.detect_blinks(
        detectors.eye_openness_from_blendshapes(r.blendshapes), fps)] for r in runs[:2]]
    expression = np.asarray(runs[0].blendshapes)
    jaw = expression[:, constants.ARKIT_BLENDSHAPES.index("jawOpen")]
    return {
        "silence_20s": evaluation.drift_report([on_silence]),
        "speech_3min": {**evaluation.drift_report([on_speech]), "seconds": len(long_samples) / 16000,
                        "blinks_per_minute": evaluation.blinks_per_minute(on_speech),
                        "nods": evaluation.nods_after_pauses(on_speech, long_samples, 16000)},
        "bundled_speech": {"nods": evaluation.nods_after_pauses(runs[0], bundled, sr),
                           "blinks_per_minute": evaluation.blinks_per_minute(runs[0]),
                           "drift": evaluation.drift_report([runs[0]]),
                           "jaw_open_range": [float(jaw.min()), float(jaw.max())]},
        "seeds": {"blink_starts_seed0_s": starts[0], "blink_starts_seed1_s": starts[1],
                  "different_blink_times": starts[0] != starts[1],
                  "same_seed_same_output": bool(np.array_equal(runs[0].expression, runs[2].expression)
                                                and np.array_equal(runs[0].pose, runs[2].pose))},
    }


def figures(policy: RealmPolicy, train_data, eval_data) -> dict:
    baselines = {name: make_baseline(name, **config).fit(train_data, seed=0) for name, config in BASELINES.items()}
    return {"test": split_figures(policy, baselines, eval_data, "test"),
            "ood": split_figures(policy, baselines, eval_data, "ood"),
            "speech": speech_figures(policy, eval_data)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", default=str(ROOT / "runs" / "default_checkpoint"))
    parser.add_argument("--clips", type=int, default=96)
    parser.add_argument("--duration-s", type=float, nargs=2, default=(20.0, 40.0))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-seed", type=int, default=1)
    parser.add_argument("--eval-clips", type=int, default=80)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--asset", default=str(ROOT / "assets" / "realm_robot.pt"))
    parser.add_argument("--resume", action="store_true", help="continue an interrupted run in --work")
    parser.add_argument("--evaluate-only", action="store_true", help="measure --asset again and update --results")
    parser.add_argument("--results", default=str(ROOT / "experiments" / "results" / "default_checkpoint.json"))
    parser.add_argument("--model", nargs="+", default=[], metavar="FIELD=VALUE",
                        help="RealmConfig fields to change (VALUE as JSON)")
    parser.add_argument("--train", nargs="+", default=[], metavar="FIELD=VALUE",
                        help="TrainConfig fields to change (VALUE as JSON)")
    args = parser.parse_args()
    try:
        model, train = ({k: json.loads(v) for k, v in (item.split("=", 1) for item in items)}
                        for items in (args.model, args.train))
    except ValueError:
        parser.error(f"--model and --train take FIELD=VALUE, VALUE as JSON: {' '.join(args.model + args.train)}")
    torch.set_num_threads(args.threads)
    work = Path(args.work)
    data_dir, run_dir = work / "data", work / "run"
    eval_dir = work / f"eval_seed{args.eval_seed}_{args.eval_clips}clips"
    start = time.perf_counter()
    if not (data_dir / "dataset.json").is_file():
        synth.generate_dataset(synth.SynthConfig(clips=args.clips, seed=args.seed,
                                                 duration_s=tuple(args.duration_s)), data_dir)
    data_s = time.perf_counter() - start
    if not (eval_dir / "dataset.json").is_file():
        synth.generate_dataset(synth.SynthConfig(clips=args.eval_clips, seed=args.eval_seed,
                                                 duration_s=tuple(args.duration_s)), eval_dir)
    train_data, eval_data = open_dataset(data_dir), open_dataset(eval_dir)
    out = Path(args.results)
    result = json.loads(out.read_text()) if args.evaluate_only and out.is_file() else {}
    if not args.evaluate_only:
        config = TrainConfig.from_dict({**DEFAULT_TRAINING, "seed": args.seed, "model": model, **train})
        train_start = time.perf_counter()
        trainer = Trainer(train_data, config, run_dir, resume=args.resume, threads=args.threads)
        trainer.run()
        with atomic_path(args.asset) as tmp:
            shutil.copyfile(run_dir / "model.pt", tmp)
        result = {"data_seconds": round(data_s, 1), "train_seconds": round(time.perf_counter() - train_start, 1),
                  "threads": args.threads, "train_segments": len(trainer.train_data), "benchmark_clips": args.clips,
                  "duration_s": list(args.duration_s), "training": {**DEFAULT_TRAINING, **train},
                  "model": trainer.cfg.to_dict(), "checkpoint_bytes": Path(args.asset).stat().st_size}
    policy = RealmPolicy.load(args.asset)
    result.update({"eval_seed": args.eval_seed, "eval_clips": args.eval_clips,
                   **figures(policy, train_data, eval_data)})
    write_json(result, out)
    print(json.dumps(json_safe(result), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
