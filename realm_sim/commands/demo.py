"""Speech to a listening robot face in one command: generate, ground, simulate, render, summarise.

Usage:
    realm-sim demo                                   # bundled example speech -> runs/demo/
    realm-sim demo --audio talk.wav --out runs/talk --seed 3 [--no-video] [--rerun] [--overwrite]
    realm-sim demo --no-strip --out runs/study       # study mode: the face alone, no strip

Writes the run folder: motion.npz (REALM's listener motion), commands.npz, tracking.csv, summary.json,
timings.json, video.mp4 (the front camera with the speaker's audio and a strip: waveform,
gate, key channels commanded vs achieved, time cursor; --no-strip leaves it out), still.png (its middle
frame) and, with --rerun, recording.rrd.
"""

from __future__ import annotations

from pathlib import Path

from realm_sim.commands._types import add_face_argument, seed


def add_arguments(parser) -> None:
    parser.add_argument("--audio", type=Path, default=None,
                        help="speaker recording, WAV or any format ffmpeg reads (default: the bundled example "
                             "speech, assets/example_speech.wav)")
    parser.add_argument("--out", type=Path, default=Path("runs/demo"), help="run folder (default: runs/demo)")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="policy checkpoint (default: REALM's robot checkpoint in assets/)")
    parser.add_argument("--seed", type=seed, default=0, help="seed of REALM's stochastic refinement")
    parser.add_argument("--spec", type=Path, default=None,
                        help="channel spec file (default: models/ameca_channels.yaml)")
    parser.add_argument("--rules", type=Path, default=None,
                        help="retargeting rules (default: models/ameca_retarget.yaml)")
    parser.add_argument("--size", default="640x480", help="face panel size WxH (default: 640x480)")
    parser.add_argument("--camera", default="front", help="scene camera (default: front)")
    add_face_argument(parser)
    parser.add_argument("--no-strip", dest="strip", action="store_false",
                        help="study mode: the video shows the face alone, without the signal strip")
    parser.add_argument("--no-video", dest="video", action="store_false", help="skip rendering")
    parser.add_argument("--rerun", action="store_true", help="also write a Rerun recording (recording.rrd)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing run folder")


def run(args) -> int:
    from realm_sim.apps.demo import format_summary, run_demo
    from realm_sim.util import parse_size

    result = run_demo(args.audio, args.out, checkpoint=args.checkpoint, seed=args.seed, spec_path=args.spec,
                      rules_path=args.rules, video=args.video, rerun=args.rerun, overwrite=args.overwrite,
                      size=parse_size(args.size), camera=args.camera, face=args.face, strip=args.strip,
                      progress=True)
    print(format_summary(result))
    return 0
