"""Play a command stream or face motion on the twin and write a run folder (tracking log, summary, video).

Usage:
    realm-sim play commands.npz --out runs/replay
    realm-sim play motion.npz --out runs/clip1 --video --rerun
    realm-sim play take.csv --out runs/take --video --camera three_quarter --size 1280x720 --overwrite

FILE is either a channel-space `.npz` (`channels`, `commands` ticks x 21 in robot units, `rate_hz` equal
to the spec's servo rate), replayed exactly as given, or face motion (a `.npz` with `blendshapes` and
`head`, or a Live Link Face `.csv`), which goes through the grounding path (retarget, smooth,
calibrate, clamp, Ruckig) first. Outputs: see docs/running.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from realm_sim import constants
from realm_sim.atomic import load_npz, output_folder
from realm_sim.errors import InputError
from realm_sim.spec import load_spec
from realm_sim.twin import runlog

VIDEO_FILE = "video.mp4"
RECORDING_FILE = "recording.rrd"


def _size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 640x480, got '{text}'") from None
    if width <= 0 or height <= 0:
        raise argparse.ArgumentTypeError(f"width and height must be positive, got '{text}'")
    return width, height


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path,
                        help="channel-space .npz, face-motion .npz, or Live Link Face .csv")
    parser.add_argument("--out", type=Path, required=True, help="run folder to write")
    parser.add_argument("--video", action="store_true", help=f"render {VIDEO_FILE} at the frame rate")
    parser.add_argument("--rerun", action="store_true",
                        help=f"write {RECORDING_FILE}: target/command/achieved series and the frames")
    parser.add_argument("--spec", type=Path, default=constants.CHANNEL_SPEC, help="channel spec (YAML)")
    parser.add_argument("--rules", type=Path, default=None,
                        help="retargeting rules for face motion (default: models/ameca_retarget.yaml)")
    parser.add_argument("--llf-head-unit", choices=("rad", "deg"), default="rad",
                        help="unit of a Live Link Face CSV's head angles (default: rad)")
    parser.add_argument("--camera", default="front", help="scene camera to render (default: front)")
    parser.add_argument("--size", type=_size, default=(640, 480), help="frame size WxH (default: 640x480)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing non-empty --out")


def is_command_file(path: Path) -> bool:
    """Whether `path` is a channel-space command stream (an .npz holding a `commands` array)."""
    if path.suffix.lower() != ".npz":
        return False
    return "commands" in load_npz(path)


def run(args: argparse.Namespace) -> int:
    started = time.perf_counter()
    from realm_sim.twin import Twin
    from realm_sim.twin.render import check_view
    from realm_sim.twin.sim import (
        SimulationError,
        simulate,
    )

    spec = load_spec(args.spec)
    twin = Twin(spec)
    render = args.video or args.rerun
    check_view(twin, args.camera, *args.size)
    try:
        # Entered first: an existing output is refused before any work, and any failure leaves nothing.
        with output_folder(args.out, overwrite=args.overwrite, inputs=(args.file, args.spec, args.rules)) as folder:
            motion = None
            if is_command_file(args.file):
                command = runlog.load_commands(args.file, spec)
                target, saturated, fps = command, None, spec.timing.fps
            else:
                from realm_sim import grounding
                from realm_sim.grounding import retarget
                from realm_sim.motion import read_face_motion

                motion = read_face_motion(args.file, llf_head_unit=args.llf_head_unit)
                rules = retarget.load_rules(args.rules, channels=spec.names) if args.rules else None
                try:
                    grounded = grounding.ground(motion, spec, rules)
                except InputError as err:  # a motion the spec cannot drive (frame rate, preset): name it
                    raise InputError(f"{args.file}: {err}") from None
                target, command, saturated, fps = (grounded.target, grounded.command, grounded.saturated,
                                                   grounded.fps)
            with _Outputs(folder, twin, args, fps) if render else _NoOutputs() as outputs:
                result = simulate(twin, command, on_frame=outputs.frame if render else None,
                                  ticks_per_frame=round(spec.timing.servo_hz / fps),
                                  progress=sys.stderr.isatty())
                summary = runlog.write_run(folder, result, spec, fps=fps, force_limit=twin.force_limit(),
                                           target=target, saturated=saturated, motion=motion,
                                           source=str(args.file))
                outputs.series(result, target, spec.names)
            written = sorted(p.name for p in folder.iterdir())
    except SimulationError as err:
        print(f"realm-sim play: {args.file}: {err}", file=sys.stderr)
        return 1
    _print_summary(args.out, written, summary, time.perf_counter() - started)
    return 0


class _NoOutputs:
    def series(self, *args) -> None:
        pass

    def __enter__(self) -> "_NoOutputs":
        return self

    def __exit__(self, *exc) -> None:
        pass


class _Outputs:
    """The rendered outputs of a run: video frames and/or the Rerun recording."""

    def __init__(self, folder: Path, twin, args: argparse.Namespace, fps: float):
        from realm_sim.twin.recording import RunRecording
        from realm_sim.twin.render import FaceRenderer, VideoWriter

        width, height = args.size
        self.fps = fps
        self.renderer = FaceRenderer(twin, args.camera, width, height)
        self.camera = args.camera
        self.video = VideoWriter(folder / VIDEO_FILE, fps, width, height) if args.video else None
        self.recording = RunRecording(folder / RECORDING_FILE) if args.rerun else None

    def frame(self, k: int) -> None:
        image = self.renderer.render()
        if self.video is not None:
            self.video.write(image)
        if self.recording is not None:
            self.recording.log_frame(k / self.fps, image, self.camera)

    def series(self, result, target, names) -> None:
        if self.recording is not None:
            self.recording.log_channels(result.time_s, names, target, result.command, result.achieved)

    def __enter__(self) -> "_Outputs":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self.video is not None:
            self.video.close(ok=exc_type is None)
        if self.recording is not None:
            self.recording.close()
        self.renderer.close()


def _print_summary(out: Path, written: list[str], summary: dict, wall_s: float) -> None:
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
    print(f"  wall time {wall_s:.2f} s")
