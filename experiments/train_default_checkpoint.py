"""Make the default robot-preset checkpoint: synthetic benchmark -> two-stage training -> assets/realm_robot.pt.

Usage:
    python experiments/train_default_checkpoint.py [--work runs/default] [--clips 48] [--seed 0]
        [--reconstruction l1|mse --reconstruction-weight W --stage1-epochs N --l1-finetune-epochs N
         --segment-windows K]
        [--asset OUT.pt --results OUT.json]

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

from realm_sim import constants, metrics, synth  # noqa: E402
from realm_sim.atomic import atomic_path  # noqa: E402
from realm_sim.datasets import open_dataset  # noqa: E402
from policies.realm import RealmPolicy  # noqa: E402
from policies.realm.train import TrainConfig, Trainer  # noqa: E402

# The default checkpoint's training settings (everything else as TrainConfig's defaults). Stage I fits
# with the squared error x10 first, not the paper's L1: with L1 from the start the coarse pathway never
# learns this benchmark's cue-locked reactions (docs/BENCHMARKS.md, REALM); it is then fine-tuned with
# the paper's L1. 8-window segments keep its long rollouts from drifting. Stage II runs 20 epochs at 1e-3 (the
# paper: 2e-4) with a spectrally normalised discriminator, which raises the variance (docs/realm.md).
DEFAULT_TRAINING = {"stage1_epochs": 24, "l1_finetune_epochs": 6, "stage2_epochs": 20, "stage2_lr": 1e-3,
                    "spectral_norm": True, "batch_size": 32, "stride_frames": 16, "segment_windows": 8,
                    "seed_history_prob": 0.5, "reconstruction": "mse", "lambda_reconstruction": 10.0}


def rollouts(policy: RealmPolicy, dataset, split: str = "test", seed: int = 0) -> list:
    """`generate` on every clip of the split from its first ground-truth frame, clip i seeded seed + i."""
    out = []
    for i, clip in enumerate(dataset.clips(split)):
        m = clip.listener_motion
        history = type(m)(m.expression[:1], m.pose[:1], m.fps, m.names)
        out.append(policy.generate(clip.speaker_features, clip.fps, history=history, seed=seed + i))
    return out


def evaluate(predictions: list, dataset, split: str = "test") -> dict:
    """REALM (`rollouts` of the split) vs the mean listener (mean training frame), expression block."""
    clips = dataset.clips(split)
    train = dataset.clips("train")
    mean_frame = np.concatenate([c.listener_motion.expression for c in train]).mean(axis=0)
    pred = [p.expression for p in predictions]
    gt = [np.asarray(c.listener_motion.expression) for c in clips]
    base = [np.repeat(mean_frame[None], len(g), axis=0) for g in gt]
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
    the ground truth's previous window as history ("teacher-forced", which inference never has), beside that
    of the ground truth's last frame before each window held through the window (what a pathway that only
    holds its history gives when teacher-forced). And how much the output depends on the refinement's noise:
    per frame and channel the standard deviation of `generate` over 8 seeds, averaged ("noise_std_exp"),
    beside the temporal standard deviation of the 8 seeds' mean, averaged over channels and clips."""
    model, w, d_x = policy.model, policy.cfg.window, policy.cfg.expression_dim
    rollout, forced, held, gt, noise_std, motion_std = [], [], [], [], [], []
    for clip in dataset.clips(split):
        m = clip.listener_motion
        first = type(m)(m.expression[:1], m.pose[:1], m.fps, m.names)
        seeds = np.stack([policy.generate(clip.speaker_features, clip.fps, history=first, seed=s).expression
                          for s in range(8)])
        noise_std.append(seeds.std(axis=0).mean())
        motion_std.append(seeds.mean(axis=0).std(axis=0).mean())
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
        held.append(gt[-1][np.maximum(np.arange(t) // w * w - 1, 0)])
    return {"coarse_rollout_var_exp": metrics.temporal_variance(rollout),
            "coarse_teacher_forced_var_exp": metrics.temporal_variance(forced),
            "ground_truth_held_per_window_var_exp": metrics.temporal_variance(held),
            "coarse_rollout_l1_exp": metrics.l1(rollout, gt),
            "coarse_rollout_fid_dfm_exp": metrics.fid_delta_fm(rollout, gt)[0],
            "expression_channels_at_std_floor": int((policy.norm.motion_std[:d_x] <= 1.001e-3).sum()),
            "noise_std_exp": float(np.mean(noise_std)), "seed_mean_temporal_std_exp": float(np.mean(motion_std))}


def references(dataset, split: str = "test") -> dict:
    """Model-free reference sequences that show what L1 and variance can reach together on this split:
    holding the first frame; the ground truth itself shifted by half its clip (the truth's variance and
    dynamics exactly, but not in time with the clip); holding the first frame with the truth's blinks and
    gaze shifted by half a clip (what a model gets that predicts everything else perfectly flat and
    blinks and looks around realistically but, as audio cannot tell it when, out of time); and that
    again with the channels of the brow raises and smiles taken from the truth in time, in full or at
    half their excursion from the first frame (a model that also predicts the cue-locked reactions)."""
    gt = [np.asarray(c.listener_motion.expression) for c in dataset.clips(split)]
    shifted = [np.roll(g, len(g) // 2, axis=0) for g in gt]
    hold = [np.repeat(g[:1], len(g), axis=0) for g in gt]
    names = constants.ARKIT_BLENDSHAPES
    stochastic = [i for i, n in enumerate(names) if n.startswith(("eyeBlink", "eyeLook"))]
    reacting = [names.index(n) for n in synth.REACTING_BLENDSHAPES]

    def mix(reaction_share: float) -> list[np.ndarray]:
        out = []
        for h, s, g in zip(hold, shifted, gt):
            x = h.copy()
            x[:, stochastic] = s[:, stochastic]
            x[:, reacting] += reaction_share * (g[:, reacting] - h[:, reacting])
            out.append(x)
        return out

    seqs = {"hold_first_frame": hold, "ground_truth_shifted_half_clip": shifted,
            "hold_first_frame_with_shifted_blinks_and_gaze": mix(0.0),
            "the_same_with_true_brow_raises_and_smiles": mix(1.0),
            "the_same_with_half_brow_raises_and_smiles": mix(0.5)}
    return {name: {"l1_exp": metrics.l1(x, gt), "var_exp": metrics.temporal_variance(x)} for name, x in seqs.items()}


REALM_GAZE_SHARES = (0.5, 0.6, 0.7, 1.0)  # where both of the bars can hold for this checkpoint


def oracle_references(predictions: list, dataset, split: str = "test", draws: int = 16) -> dict:
    """What the benchmark's own generator reaches on L1 and variance: each clip's listener redrawn `draws`
    times against the same speaker (synth.redraw_listener), i.e. exact samples of the listener's motion
    given the speaker and the listener's identity, which no model is told. "sample": one draw;
    "conditional_mean" and "conditional_median": the per-frame mean and median of the draws (the squared
    error's and L1's optimal predictions); then the median with one draw's blink channels, with its gaze
    channels too at half or full excursion from the median; and REALM's output (`rollouts` of the split)
    with one draw's blink channels, what a refinement that blinks exactly as the generator
    does would give it, and with the draw's gaze excursions from the median, scaled by each of
    REALM_GAZE_SHARES, added to its own gaze as well (clipped to the blendshapes' [0, 1]). Figures over
    draws are averaged."""
    config = synth.config_of(dataset.root)
    speakers, listeners = synth.identities(config.seed, config.speaker)
    plan = {clip_id: (index, split, li) for index, (clip_id, split, li) in enumerate(synth.plan_splits(config))}
    names = constants.ARKIT_BLENDSHAPES
    blink = np.array([n.startswith("eyeBlink") for n in names])
    gaze = np.array([n.startswith("eyeLook") for n in names])
    realm = [p.expression for p in predictions]
    gt, redrawn = [], []
    for clip in dataset.clips(split):
        index, clip_split, li = plan[clip.clip_id]
        gt.append(np.asarray(clip.listener_motion.expression, np.float64))
        redrawn.append(synth.redraw_listener(config, index, synth.clip_speaker(config.seed, index, speakers, clip_split),
                                             listeners[li], draws))
    medians = [np.median(r, axis=0) for r in redrawn]

    def scores(mix) -> dict:  # mix(draw, clip number) -> sequence, for every draw of every clip
        l1s, variances = zip(*[(metrics.l1(x, gt), metrics.temporal_variance(x)) for x in
                               [[mix(r[d], i) for i, r in enumerate(redrawn)] for d in range(draws)]])
        return {"l1_exp": float(np.mean(l1s)), "var_exp": float(np.mean(variances))}

    def median_with(gaze_share: float):
        return lambda x, i: np.where(blink, x, np.where(gaze, medians[i] + gaze_share * (x - medians[i]), medians[i]))

    def realm_with(gaze_share: float):
        return lambda x, i: np.where(blink, x, np.where(
            gaze, np.clip(realm[i] + gaze_share * (x - medians[i]), 0.0, 1.0), realm[i]))

    return {"draws": draws,
            "sample": scores(lambda x, i: x),
            "conditional_mean": scores(lambda x, i: redrawn[i].mean(axis=0)),
            "conditional_median": scores(lambda x, i: medians[i]),
            "median_with_sampled_blinks": scores(median_with(0.0)),
            "median_with_sampled_blinks_and_half_gaze": scores(median_with(0.5)),
            "median_with_sampled_blinks_and_gaze": scores(median_with(1.0)),
            "realm_with_sampled_blinks": scores(lambda x, i: np.where(blink, x, realm[i])),
            "realm_with_sampled_blinks_and_gaze_excursions": {
                str(share): scores(realm_with(share)) for share in REALM_GAZE_SHARES}}


def reaction_response(predictions: list, dataset, split: str = "test") -> dict:
    """Mean rise of the reacting channel 0.5 s after each true reaction's onset (synth truth), REALM (`rollouts`
    of the split) vs truth: browInnerUp for brow raises, mouthSmileLeft for smiles, head pitch dip (rad,
    positive) for nods."""
    rises: dict[str, list[tuple[float, float]]] = {}
    for pred, clip in zip(predictions, dataset.clips(split)):
        m = clip.listener_motion
        for r in clip.truth["reactions"]:
            block, ch, sign = synth.REACTION_CHANNELS[r["type"]]
            f0, f1 = r["frame"] - 1, r["frame"] + int(round(0.5 * clip.fps)) - 1
            if f0 < 0 or f1 >= m.frames:
                continue
            p, g = (sign * getattr(x, block)[f0:f1 + 1, ch] for x in (pred, m))
            rises.setdefault(r["type"], []).append((float((p - p[0]).max()), float((g - g[0]).max())))
    return {kind: {"reactions": len(v), "model": float(np.mean([a for a, _ in v])),
                   "ground_truth": float(np.mean([b for _, b in v]))} for kind, v in sorted(rises.items())}


CHANNEL_GROUPS = {"blinks": ("eyeBlink",), "gaze": ("eyeLook",), "brows": ("brow",), "smiles": ("mouthSmile",),
                  "squints": ("cheekSquint", "eyeSquint")}


def channel_groups(predictions: list, dataset, split: str = "test") -> dict:
    """Per channel group (blendshape name prefixes, CHANNEL_GROUPS; "other" the rest): the share of the truth's
    expression variance it holds, the model's variance as a share of the truth's there (None where the truth
    has none) and its part of the L1 (both metrics are means over the 52 channels, so the groups' parts add
    up to the whole); and blinks, counted as upward crossings of 0.5 by eyeBlinkLeft, for model and truth."""
    names = constants.ARKIT_BLENDSHAPES
    pred = [np.asarray(p.expression, np.float64) for p in predictions]
    gt = [np.asarray(c.listener_motion.expression, np.float64) for c in dataset.clips(split)]
    var_p, var_g = metrics.temporal_variance_per_dimension(pred), metrics.temporal_variance_per_dimension(gt)
    l1 = np.abs(np.concatenate(pred) - np.concatenate(gt)).mean(axis=0)  # pooled over frames, as metrics.l1
    member = {g: np.array([n.startswith(prefixes) for n in names]) for g, prefixes in CHANNEL_GROUPS.items()}
    member["other"] = ~np.any(list(member.values()), axis=0)
    out = {g: {"truth_variance_share": float(var_g[m].sum() / var_g.sum()),
               "model_variance_share_of_truth": float(var_p[m].sum() / var_g[m].sum()) if var_g[m].sum() > 0 else None,
               "l1_exp_part": float(l1[m].sum() / len(names))} for g, m in member.items()}
    blink = names.index("eyeBlinkLeft")
    count = lambda seqs: sum(int(((s[1:, blink] >= 0.5) & (s[:-1, blink] < 0.5)).sum()) for s in seqs)  # noqa: E731
    out["blinks"].update({"model_blinks": count(pred), "truth_blinks": count(gt)})
    return out


def figures(policy: RealmPolicy, dataset, seed: int) -> dict:
    """Everything the script records about a checkpoint on the benchmark's test split."""
    predictions = rollouts(policy, dataset, "test", seed)
    return {**evaluate(predictions, dataset, "test"), "diagnosis": diagnose(policy, dataset, "test"),
            "references": references(dataset, "test"),
            "oracle_references": oracle_references(predictions, dataset, "test"),
            "channel_groups": channel_groups(predictions, dataset, "test"),
            "reaction_response": reaction_response(predictions, dataset, "test")}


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
                        help="re-evaluate --asset on the benchmark in --work and update --results")
    parser.add_argument("--results", default=str(ROOT / "experiments" / "results" / "default_checkpoint.json"))
    parser.add_argument("--reconstruction", choices=["l1", "mse"], default=DEFAULT_TRAINING["reconstruction"],
                        help="stage I's fit term: mse (squared error, the default checkpoint's) or l1 (the paper's)")
    parser.add_argument("--reconstruction-weight", type=float, default=DEFAULT_TRAINING["lambda_reconstruction"],
                        help="its weight (lambda_reconstruction)")
    parser.add_argument("--stage1-epochs", type=int, default=DEFAULT_TRAINING["stage1_epochs"], help="stage-I epochs")
    parser.add_argument("--l1-finetune-epochs", type=int, default=DEFAULT_TRAINING["l1_finetune_epochs"],
                        help="stage-I epochs with the paper's L1 after them")
    parser.add_argument("--segment-windows", type=int, default=DEFAULT_TRAINING["segment_windows"],
                        help="K, windows rolled out per training segment")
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
    out = Path(args.results)
    if args.evaluate_only:
        policy = RealmPolicy.load(args.asset)
        result = {**(json.loads(out.read_text()) if out.is_file() else {}), **figures(policy, dataset, args.seed)}
        with atomic_path(out) as tmp:
            tmp.write_text(json.dumps(result, indent=2))
        print(json.dumps(result, indent=2))
        return 0
    training = {**DEFAULT_TRAINING, "stage1_epochs": args.stage1_epochs, "l1_finetune_epochs": args.l1_finetune_epochs,
                "segment_windows": args.segment_windows,
                "reconstruction": args.reconstruction, "lambda_reconstruction": args.reconstruction_weight}
    config = TrainConfig.from_dict({**training, "seed": args.seed})
    trainer = Trainer(dataset, config, run_dir, resume=args.resume, threads=args.threads)
    trainer.run()
    train_s = time.perf_counter() - start - data_s
    with atomic_path(args.asset) as tmp:
        shutil.copyfile(run_dir / "model.pt", tmp)
    policy = RealmPolicy.load(args.asset)
    result = figures(policy, dataset, args.seed)
    result.update({"data_seconds": round(data_s, 1), "train_seconds": round(train_s, 1),
                   "threads": args.threads, "train_segments": len(trainer.train_data), "benchmark_clips": args.clips,
                   "duration_s": list(args.duration_s), "training": training,
                   "checkpoint_bytes": Path(args.asset).stat().st_size})
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
