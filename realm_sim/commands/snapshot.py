"""Render one pose of the twin to a PNG (channels not set stay at their neutral q0).

Usage:
    realm-sim snapshot --set eyelid_upper_left=-1 --set head_yaw=0.3 --out face.png
    realm-sim snapshot --camera three_quarter --size 1280x960 --out face_34.png
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from realm_sim import constants
from realm_sim.commands._types import add_face_argument
from realm_sim.errors import InputError
from realm_sim.util import parse_size

SETTLE_S = 1.0  # simulated time for the position servos to bring the face to the pose


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--set", dest="values", action="append", default=[], metavar="CHANNEL=VALUE",
                        help="channel value in channel units (repeatable)")
    parser.add_argument("--camera", default="front", help="scene camera: front, three_quarter, side")
    parser.add_argument("--size", default="640x480", help="image size WxH, at least 16x16 (default 640x480)")
    parser.add_argument("--spec", default=str(constants.CHANNEL_SPEC), help="channel spec file")
    add_face_argument(parser)
    parser.add_argument("--out", required=True, help="output PNG file")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output file")


def parse_values(items: list[str], spec) -> dict[str, float]:
    """['name=value', ...] -> {name: value}, checked against the spec's channels and ranges."""
    values = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep:
            raise InputError(f"--set {item!r}: expected CHANNEL=VALUE")
        if name not in spec.names:
            raise InputError(f"--set {item!r}: unknown channel '{name}' (channels: {', '.join(spec.names)})")
        try:
            value = float(text)
        except ValueError:
            raise InputError(f"--set {item!r}: channel {name}: value {text!r} is not a number") from None
        if name in values:
            raise InputError(f"--set {item!r}: channel {name} is already set to {values[name]:g}")
        channel = spec[name]
        if not math.isfinite(value) or not channel.q_min <= value <= channel.q_max:
            raise InputError(f"--set {item!r}: channel {name}: {value} is outside "
                             f"[{channel.q_min}, {channel.q_max}] {channel.unit}")
        values[name] = value
    return values


def run(args: argparse.Namespace) -> int:
    from realm_sim.spec import load_spec
    from realm_sim.twin import Twin, face_scene
    from realm_sim.twin.render import (
        FaceRenderer,
        write_png,
    )

    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise InputError(f"--out {out}: must end in .png")
    if out.exists() and not args.overwrite:
        raise InputError(f"--out {out}: file exists (pass --overwrite to replace it)")
    width, height = parse_size(args.size, even=False)  # a PNG may have odd sides
    spec = load_spec(args.spec)
    values = parse_values(args.values, spec)
    twin = Twin(spec, face_scene(args.face))
    u = spec.vector("q0")
    for name, value in values.items():
        u[spec.index(name)] = value
    with FaceRenderer(twin, camera=args.camera, width=width, height=height) as renderer:
        twin.settle(u, SETTLE_S)
        twin.check_warnings()
        write_png(out, renderer.render())
    print(f"wrote {out} ({width}x{height}, camera {args.camera})")
    return 0
