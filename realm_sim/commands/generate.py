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
A --policy that needs training is fitted on the data set's train split first. The generation is
`realm_sim.generate` (one clip) and `realm_sim.generate_split` (batch), docs/api.md.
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
    """The policy of --policy (fitted on the data set's train split), of --checkpoint, or the default."""
    from realm_sim import api

    if args.policy and args.checkpoint:
        raise InputError("give --policy or --checkpoint, not both")
    if args.policy:
        from policies import make_policy

        if dataset is None:
            raise InputError("--policy NAME needs --data to fit on (or pass a saved --checkpoint)")
        policy = make_policy(args.policy)
        policy.fit(dataset)
        return policy
    return api.load_policy(args.checkpoint)


def run(args) -> int:
    import torch

    from realm_sim import api
    from realm_sim.motion import load_motion_npz, motion_npz_path, save_motion_npz

    torch.set_num_threads(args.threads)  # fitting a --policy; generation sets its own

    if bool(args.audio) == bool(args.data):
        raise InputError("give either --audio WAV (one clip) or --data ROOT (batch)")
    if args.audio and (args.split or args.from_neutral):
        raise InputError("--split and --from-neutral are for batch mode (--data ROOT); one clip starts from the "
                         "neutral face unless --history is given")
    if args.data and args.history:
        raise InputError("--history is for one clip (--audio): batch mode seeds each clip with its first "
                         "ground-truth frame")
    if args.audio:
        out = motion_npz_path(args.out)
        if out.is_dir():
            raise InputError(f"{out}: is a folder; give a file name ending in .npz")
        if (out.exists() or out.is_symlink()) and not args.overwrite:
            raise InputError(f"{out}: exists (pass --overwrite to replace it)")
        policy = _policy(args)
        history = load_motion_npz(args.history) if args.history else None
        try:
            motion = api.generate(args.audio, policy, seed=args.seed, history=history, threads=args.threads)
        except InputError as err:  # name the file a history problem comes from
            raise InputError(f"{args.history}: {err}" if args.history and str(err).startswith("history") else
                             str(err)) from None
        save_motion_npz(out, motion)
        print(f"wrote {out}: {motion.frames} frames at {motion.fps:g} fps")
        return 0

    from realm_sim.atomic import output_folder, refuse_overwriting_inputs
    from realm_sim.data.datasets import open_dataset
    from realm_sim.util import check_writable

    dataset = open_dataset(args.data)
    split = args.split or "test"
    dataset.clips(split)  # a bad split or clip fails before a policy is fitted
    target, inputs = Path(args.out) / split, (args.data, args.checkpoint)
    check_writable(target, args.overwrite, "output folder")  # before the long work; output_folder checks again
    refuse_overwriting_inputs(target, inputs)
    policy = _policy(args, dataset)
    motions = api.generate_split(dataset, policy, split=split, seed=args.seed, from_neutral=args.from_neutral,
                                 threads=args.threads)
    with output_folder(target, overwrite=args.overwrite, inputs=inputs) as tmp:
        for clip_id, motion in motions.items():
            save_motion_npz(tmp / f"{clip_id}.npz", motion)
    print(f"wrote {len(motions)} clips to {target}")
    return 0
