"""Generate the synthetic listener benchmark, or describe a data set folder.

Usage:
    realm-sim dataset synth --out data/synth --clips 240 --seed 0 [--lag-frames 8] [--fps 30] [--duration-s 30 60]
    realm-sim dataset info data/synth
"""

from __future__ import annotations

import json
import sys
import time

from realm_sim.commands._types import seed
from realm_sim.errors import InputError


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    s = sub.add_parser("synth", help="write the synthetic dyadic benchmark (deterministic per seed)")
    s.add_argument("--out", required=True, help="output folder (must not exist or be empty)")
    s.add_argument("--clips", type=int, default=240, help="number of clips (default 240, about 3 hours)")
    s.add_argument("--seed", type=seed, default=0)
    s.add_argument("--lag-frames", type=int, default=8, help="reaction lag after each cue, frames (default 8)")
    s.add_argument("--fps", type=float, default=30.0)
    s.add_argument("--duration-s", type=float, nargs=2, default=(30.0, 60.0), metavar=("MIN", "MAX"),
                   help="clip durations are drawn uniformly from [MIN, MAX] seconds (default 30 60)")
    s.add_argument("--overwrite", action="store_true", help="replace an existing output folder")
    i = sub.add_parser("info", help="print what a data set folder holds (synthetic, ViCo or L2L)")
    i.add_argument("root")


def run(args) -> int:
    if args.action == "synth":
        from realm_sim import synth

        config = synth.SynthConfig(clips=args.clips, seed=args.seed, lag_frames=args.lag_frames, fps=args.fps,
                                   duration_s=tuple(args.duration_s))
        start = time.perf_counter()

        def progress(done: int, total: int) -> None:
            print(f"\r{done}/{total} clips", end="", file=sys.stderr, flush=True)

        meta = synth.generate_dataset(config, args.out, overwrite=args.overwrite, progress=progress)
        print(file=sys.stderr)
        print(format_summary(meta["summary"]))
        print(f"wrote {args.out} in {time.perf_counter() - start:.1f} s")
        return 0
    from realm_sim.datasets import open_dataset

    ds = open_dataset(args.root)
    info = ds.describe()
    meta_path = ds.root / "dataset.json"
    if ds.layout == "synthetic" and meta_path.is_file():
        info["summary"] = json.loads(meta_path.read_text()).get("summary")
    print(json.dumps(info, indent=2))
    return 0


def format_summary(s: dict) -> str:
    """The generator's summary as a few readable lines."""
    if not s:
        raise InputError("no summary")
    lines = [f"clips {s['clips']}, {s['hours']:.2f} h"]
    for name, sp in s["splits"].items():
        lines.append(f"  {name:5s} {sp['clips']:4d} clips {sp['hours']:6.2f} h  listeners {len(sp['listeners'])}"
                     f"  speakers {len(sp['speakers'])}")
    lines.append(f"blinks {s['blink_rate_bpm']:.1f} /min, {s['blink_duration_ms']:.0f} ms mean "
                 f"({s['blinks_tied_to_pauses']} tied to pause onsets)")
    lines.append("cues " + ", ".join(f"{k} {v}" for k, v in s["cues"].items()))
    lines.append("reactions " + ", ".join(f"{k} {v}" for k, v in s["reactions"].items()))
    lines.append(f"lag {s['lag_frames']} frames; histogram " + ", ".join(f"{k}: {v}" for k, v in s["lag_histogram"].items()))
    return "\n".join(lines)
