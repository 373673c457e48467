"""Render several face motions through the twin side by side, labelled, with the speaker's audio.

Usage:
    realm-sim render truth.npz realm.npz baseline.npz --labels "ground truth" REALM baseline \\
        --audio speaker.wav --size 320x320 --out compare.mp4

Each MOTION (face-motion .npz or Live Link Face .csv, robot preset) is grounded and played by the twin;
the video has one panel per motion, left to right, and the frames of the shortest motion.
"""

from __future__ import annotations

from pathlib import Path

from realm_sim.commands._types import add_face_argument
from realm_sim.errors import InputError


def add_arguments(parser) -> None:
    parser.add_argument("motions", nargs="+", type=Path, metavar="MOTION", help="face-motion files")
    parser.add_argument("--labels", nargs="+", default=None, help="one label per motion (default: file names)")
    parser.add_argument("--audio", type=Path, default=None,
                        help="audio (WAV, mp3, m4a, ...) to put on the video's audio track")
    parser.add_argument("--spec", type=Path, default=None, help="channel spec file")
    parser.add_argument("--rules", type=Path, default=None, help="retargeting rules file")
    parser.add_argument("--camera", default="front", help="scene camera (default: front)")
    parser.add_argument("--size", default="320x320", help="panel size WxH (default: 320x320)")
    add_face_argument(parser)
    parser.add_argument("--out", required=True, type=Path, help="output video (.mp4)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing video")


def run(args) -> int:
    from realm_sim.apps.demo import render_panels
    from realm_sim.audio import load_audio
    from realm_sim.grounding.retarget import load_rules
    from realm_sim.motion import read_face_motion
    from realm_sim.spec import load_spec
    from realm_sim.util import check_writable, parse_size

    labels = args.labels if args.labels is not None else [p.stem for p in args.motions]
    if len(labels) != len(args.motions):
        raise InputError(f"--labels: {len(labels)} labels for {len(args.motions)} motions")
    if args.out.suffix.lower() != ".mp4":
        raise InputError(f"{args.out}: the output video must end in .mp4")
    size = parse_size(args.size)
    check_writable(args.out, args.overwrite, "output video")
    if args.audio is not None:
        load_audio(args.audio)  # a bad audio file fails now, not after the simulation
    spec = load_spec(args.spec) if args.spec is not None else load_spec()
    rules = load_rules(args.rules, channels=spec.names) if args.rules is not None else None
    motions = [read_face_motion(p) for p in args.motions]
    for path, motion in zip(args.motions, motions):
        if not motion.is_robot_preset:
            raise InputError(f"{path}: not the robot preset (52 ARKit blendshapes + head): the twin cannot play it")
    frames = render_panels(motions, labels, args.out, audio=args.audio, spec=spec, rules=rules,
                           camera=args.camera, size=size, face=args.face, progress=True)
    print(f"{args.out}: {len(motions)} panels of {size[0]}x{size[1]}, {frames} frames")
    return 0
