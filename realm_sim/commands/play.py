"""Play a command stream or face motion on the twin and write a run folder (tracking log, summary, video).

Usage:
    realm-sim play commands.npz --out runs/replay
    realm-sim play motion.npz --out runs/clip1 --video --rerun --audio speaker.wav
    realm-sim play take.csv --out runs/take --video --camera three_quarter --size 1280x720 --overwrite

FILE is either a channel-space `.npz` (`channels`, `commands` ticks x 21 in robot units, `rate_hz` equal
to the spec's servo rate), replayed exactly as given, or face motion (a `.npz` with `blendshapes` and
`head`, or a Live Link Face `.csv`), which goes through the grounding path (retarget, smooth,
calibrate, clamp, Ruckig) first. The video shows the face over the demo's strip (--no-strip: the face
alone) and carries --audio as its sound. Outputs: see docs/running.md.
"""

from __future__ import annotations

import argparse
import sys
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from realm_sim import constants
from realm_sim.atomic import load_npz, output_folder
from realm_sim.commands._types import add_face_argument
from realm_sim.errors import InputError
from realm_sim.motion import FaceMotion
from realm_sim.spec import load_spec
from realm_sim.twin import runlog
from realm_sim.twin.video import RECORDING_FILE, VIDEO_FILE
from realm_sim.util import parse_size


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path,
                        help="channel-space .npz, face-motion .npz, or Live Link Face .csv")
    parser.add_argument("--out", type=Path, required=True, help="run folder to write")
    parser.add_argument("--video", action="store_true", help=f"render {VIDEO_FILE} at the frame rate")
    parser.add_argument("--audio", type=Path, default=None,
                        help="sound of the video (with --video): a WAV or any format ffmpeg reads")
    parser.add_argument("--no-strip", dest="strip", action="store_false",
                        help="the video shows the face alone, without the signal strip under it")
    parser.add_argument("--rerun", action="store_true",
                        help=f"write {RECORDING_FILE}: target/command/achieved series and the frames")
    parser.add_argument("--spec", type=Path, default=constants.CHANNEL_SPEC, help="channel spec (YAML)")
    parser.add_argument("--rules", type=Path, default=None,
                        help="retargeting rules for face motion (default: models/ameca_retarget.yaml)")
    parser.add_argument("--llf-head-unit", choices=("rad", "deg"), default="rad",
                        help="unit of a Live Link Face CSV's head angles (default: rad)")
    parser.add_argument("--camera", default="front", help="scene camera to render (default: front)")
    add_face_argument(parser)
    parser.add_argument("--size", default="640x480", help="face frame size WxH (default: 640x480)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing non-empty --out")


def is_command_file(path: Path) -> bool:
    """Whether `path` is a channel-space command stream (an .npz holding a `commands` array)."""
    if path.suffix.lower() != ".npz":
        return False
    return "commands" in load_npz(path)


def run(args: argparse.Namespace) -> int:
    from realm_sim.apps.demo import Stages, simulate_run
    from realm_sim.twin import Twin, face_scene
    from realm_sim.twin.render import FaceRenderer, check_view
    from realm_sim.twin.sim import SimulationError
    from realm_sim.twin.video import RunRender

    stages = Stages(progress=True)  # as demo: the bars go to stderr
    try:
        # Entered first: an existing output is refused before any work, and any failure leaves nothing.
        inputs = (args.file, args.spec, args.rules, args.audio)
        with output_folder(args.out, overwrite=args.overwrite, inputs=inputs) as folder, ExitStack() as resources:
            with stages.time("load", bar=False):  # no bar: an input error stays one line
                spec, size, audio, stream, rules = _read_inputs(args)
                twin = Twin(spec, face_scene(args.face))
                check_view(twin, args.camera, *size)
            if isinstance(stream, FaceMotion):
                with stages.time("ground"):
                    stream = _ground(args.file, stream, spec, rules)
            render = None
            if args.video or args.rerun:
                renderer = resources.enter_context(FaceRenderer(twin, args.camera, *size))
                render = resources.enter_context(RunRender(
                    folder, renderer, fps=stream.fps, frames=stream.frames(spec), command=stream.command,
                    rate_hz=spec.timing.servo_hz, video=args.video, rerun=args.rerun, strip=args.strip, audio=audio,
                    gate=stream.motion.gate if stream.motion is not None else None))
            _, summary = simulate_run(stages, folder, twin, stream.command, stream.fps, target=stream.target,
                                      saturated=stream.saturated, excess=stream.excess, motion=stream.motion,
                                      source=str(args.file), render=render, progress=stages.progress)
            written = sorted(p.name for p in folder.iterdir())
    except SimulationError as err:
        print(f"realm-sim play: {args.file}: {err}", file=sys.stderr)
        return 1
    _print_summary(args.out, written, summary, stages)
    return 0


@dataclass
class _Stream:
    """What drives the twin: the command stream (ticks x C at the servo rate) and, from grounding, the
    target, the clamp's mask and excess for the summary (None for a channel-space file: target = command)."""

    command: np.ndarray
    fps: float
    target: np.ndarray | None = None
    saturated: np.ndarray | None = None
    excess: np.ndarray | None = None
    motion: FaceMotion | None = None

    def frames(self, spec) -> int:
        """Video frames of the run: one per started frame period."""
        return -(-len(self.command) // round(spec.timing.servo_hz / self.fps))


def _read_inputs(args: argparse.Namespace):
    """(spec, size, audio or None, stream, rules): a channel-space file's _Stream, or the face motion (and
    its retargeting rules) still to ground. Every check a bad input fails, before the long stages."""
    from realm_sim.audio import load_audio
    from realm_sim.grounding import retarget
    from realm_sim.motion import read_face_motion

    if args.audio is not None and not args.video:
        raise InputError(f"--audio {args.audio}: only the video carries sound (add --video)")
    size = parse_size(args.size, even=args.video)
    spec = load_spec(args.spec)
    audio = load_audio(args.audio) if args.audio is not None else None
    if is_command_file(args.file):
        return spec, size, audio, _Stream(runlog.load_commands(args.file, spec), spec.timing.fps), None
    motion = read_face_motion(args.file, llf_head_unit=args.llf_head_unit)
    rules = retarget.load_rules(args.rules, channels=spec.names) if args.rules else None
    return spec, size, audio, motion, rules


def _ground(path: Path, motion: FaceMotion, spec, rules) -> _Stream:
    """Face motion through the grounding path, its errors naming `path`."""
    from realm_sim.grounding import ground

    try:
        grounded = ground(motion, spec, rules)
    except InputError as err:  # a motion the spec cannot drive (frame rate, preset): name it
        raise InputError(f"{path}: {err}") from None
    return _Stream(grounded.command, grounded.fps, grounded.target, grounded.saturated, grounded.excess, motion)


def _print_summary(out: Path, written: list[str], summary: dict, stages) -> None:
    channels = summary["channels"]
    worst = max(channels, key=lambda n: channels[n]["rmse"])
    lags = [c["lag_ms"] for c in channels.values() if c["lag_ms"] is not None]
    print(f"play: wrote {out}/ ({', '.join(written)})")
    print(f"  {summary['frames']} frames at {summary['fps']:g} fps, {summary['ticks']} servo ticks at "
          f"{summary['servo_hz']:g} Hz ({summary['duration_s']:.2f} s)")
    print(f"  worst tracking rmse: {worst} {channels[worst]['rmse']:.4g}"
          + (f"; lag {min(lags):.1f} to {max(lags):.1f} ms over {len(lags)} moving channels" if lags else ""))
    print(f"  violations: {summary['limit_violations']} range, {summary['rate_violations']} rate; "
          f"overshoots: {summary['overshoots']}")
    for line in runlog.format_limits(summary):
        print(f"  {line}")
    print(f"  wall time: {stages.format()}")
