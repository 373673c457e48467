"""Generate listener face motion from speaker audio with REALM or a baseline policy.

Usage:
    realm-sim generate --audio speech.wav --out motion.npz [--checkpoint CKPT] [--history MOTION.npz] [--seed 0]
    realm-sim generate --data data/synth --split test --out runs/gen [--policy mean_listener | --checkpoint CKPT]
        [--from-neutral]

One clip: T = floor(duration x fps) frames of face motion (robot preset: blendshapes + head) with the
gate per frame; no --history starts from the neutral face; no --checkpoint uses the default
robot-preset checkpoint in assets/. Batch: one file per clip, <out>/<split>/<clip>.npz, each clip
seeded with its first ground-truth listener frame (with --from-neutral: started from the neutral face,
as a user starts it) and with seed + its index in the split.
A --policy that needs training is fitted on the data set's train split first.
"""

from __future__ import annotations

from pathlib import Path

from realm_sim.commands._types import at_least, seed
from realm_sim.errors import InputError


def add_arguments(parser) -> None:
    parser.add_argument("--audio", help="speaker recording: WAV, or any format ffmpeg reads (single-clip mode)")
    parser.add_argument("--data", help="data set folder (batch mode)")
    parser.add_argument("--split", help="split to generate in batch mode (default test)")
    parser.add_argument("--out", required=True, help="output .npz (single clip) or folder (batch)")
    parser.add_argument("--checkpoint", help="policy checkpoint (default: assets/realm_robot.pt)")
    parser.add_argument("--policy", help="a registered policy name to fit on --data's train split instead")
    parser.add_argument("--history", help="listener motion before the clip (.npz); its last W frames are used")
    parser.add_argument("--from-neutral", action="store_true",
                        help="batch mode: start every clip from the neutral face, not its first true frame")
    parser.add_argument("--seed", type=seed, default=0)
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output")
    parser.add_argument("--threads", type=at_least(1), default=1, help="torch threads (default 1: fastest at batch 1)")


def _policy(args, dataset=None):
    from policies import load_policy, make_policy
    from policies.realm import RealmPolicy

    if args.policy and args.checkpoint:
        raise InputError("give --policy or --checkpoint, not both")
    if args.policy:
        if dataset is None:
            raise InputError("--policy NAME needs --data to fit on (or pass a saved --checkpoint)")
        policy = make_policy(args.policy)
        policy.fit(dataset)
        return policy
    if args.checkpoint:
        return load_policy(args.checkpoint)
    return RealmPolicy.load()


def _check(policy, preset: str, expression_dim: int, pose_dim: int, audio_dim: int) -> None:
    if hasattr(policy, "check_preset"):
        policy.check_preset(preset, expression_dim, pose_dim, audio_dim)


def run(args) -> int:
    import torch

    from realm_sim.motion import load_motion_npz, motion_npz_path, save_motion_npz

    torch.set_num_threads(args.threads)

    if bool(args.audio) == bool(args.data):
        raise InputError("give either --audio WAV (one clip) or --data ROOT (batch)")
    if args.audio and (args.split or args.from_neutral):
        raise InputError("--split and --from-neutral are for batch mode (--data ROOT); one clip starts from the "
                         "neutral face unless --history is given")
    if args.data and args.history:
        raise InputError("--history is for one clip (--audio): batch mode seeds each clip with its first "
                         "ground-truth frame")
    if args.audio:
        from realm_sim.audio import audio_features, load_audio

        out = motion_npz_path(args.out)
        if out.is_dir():
            raise InputError(f"{out}: is a folder; give a file name ending in .npz")
        if (out.exists() or out.is_symlink()) and not args.overwrite:
            raise InputError(f"{out}: exists (pass --overwrite to replace it)")
        policy = _policy(args)
        samples, rate = load_audio(args.audio)
        features = audio_features(samples, rate, policy.fps)
        history = load_motion_npz(args.history) if args.history else None
        if getattr(policy, "preset", "robot") != "robot":
            raise InputError(f"{args.checkpoint}: --audio needs a robot-preset checkpoint (log-mel features); "
                             f"this one is {policy.preset}")
        _check(policy, "robot", 52, 3, features.shape[1])
        try:
            motion = policy.generate(features, policy.fps, history=history, seed=args.seed)
        except InputError as err:  # name the file a history problem comes from
            raise InputError(f"{args.history}: {err}" if args.history and str(err).startswith("history") else
                             str(err)) from None
        save_motion_npz(out, motion)
        print(f"wrote {out}: {motion.frames} frames at {motion.fps:g} fps")
        return 0

    from realm_sim.atomic import output_folder
    from realm_sim.data.datasets import open_dataset

    dataset = open_dataset(args.data)
    split = args.split or "test"
    clips = dataset.clips(split)
    policy = _policy(args, dataset)
    first = clips[0]
    _check(policy, dataset.preset, first.listener_motion.expression.shape[1], first.listener_motion.pose.shape[1],
           first.speaker_features.shape[1])
    target = Path(args.out) / split
    with output_folder(target, overwrite=args.overwrite, inputs=(args.data, args.checkpoint)) as tmp:
        for i, clip in enumerate(clips):
            truth = clip.listener_motion
            history = None if args.from_neutral else type(truth)(truth.expression[:1], truth.pose[:1], truth.fps,
                                                                 truth.names)
            extra = {"speaker_motion": clip.speaker_motion} if getattr(policy, "needs_speaker_motion", False) else {}
            motion = policy.generate(clip.speaker_features, clip.fps, history=history, seed=args.seed + i, **extra)
            if motion.frames != clip.frames:
                raise InputError(f"policy {policy.name}: {motion.frames} frames for clip {clip.clip_id} "
                                 f"of {clip.frames} frames")
            save_motion_npz(tmp / f"{clip.clip_id}.npz", motion)
    print(f"wrote {len(clips)} clips to {target}")
    return 0
