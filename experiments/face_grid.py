"""Render the face's expression grid: eight poses from the front and three-quarter cameras.

Usage:
    python experiments/face_grid.py [--out docs/img/face_grid.png] [--face skin] [--panel 240x240]

Poses (channels not named stay at their neutral q0): neutral; blink (both upper lids at q_min);
smile (both lip corners at q_max, cheeks with them); brow raise (all four brows at q_max); jaw open
(jaw_pitch at q_min); nod (head_pitch -0.3 rad, chin down); gaze left and right (gaze_yaw +/-1.8,
the robot's left and right). Each pose is settled for 0.5 s of simulated time, then rendered.
"""

from __future__ import annotations

import argparse

import numpy as np  # noqa: E402

from realm_sim import constants  # noqa: E402
from realm_sim.twin import (
    Twin,  # noqa: E402
    face_scene,  # noqa: E402
)
from realm_sim.twin.render import FaceRenderer, write_png
from realm_sim.twin.strip import label_panel  # noqa: E402
from realm_sim.util import parse_size

BROWS = ("brow_inner_left", "brow_inner_right", "brow_outer_left", "brow_outer_right")
CAMERAS = ("front", "three_quarter")


def poses(spec) -> dict[str, dict[str, float]]:
    """Pose name -> channel values (channel units)."""
    return {
        "neutral": {},
        "blink": {"eyelid_upper_left": spec["eyelid_upper_left"].q_min,
                  "eyelid_upper_right": spec["eyelid_upper_right"].q_min},
        "smile": {"lip_corner_raise_left": spec["lip_corner_raise_left"].q_max,
                  "lip_corner_raise_right": spec["lip_corner_raise_right"].q_max},
        "brow raise": {name: spec[name].q_max for name in BROWS},
        "jaw open": {"jaw_pitch": spec["jaw_pitch"].q_min},
        "nod": {"head_pitch": -0.3},
        "gaze left": {"gaze_yaw": 1.8},
        "gaze right": {"gaze_yaw": -1.8},
    }


def render_grid(face: str = "skin", panel: tuple[int, int] = (240, 240)) -> np.ndarray:
    """Rows: cameras; columns: poses; each panel captioned "<pose>, <camera>"."""
    twin = Twin(scene=face_scene(face))
    spec = twin.spec
    rows = []
    for camera in CAMERAS:
        with FaceRenderer(twin, camera, *panel) as renderer:
            row = []
            for name, values in poses(spec).items():
                u = spec.vector("q0")
                for channel, value in values.items():
                    u[spec.index(channel)] = value
                twin.settle(u, 0.5)
                twin.check_warnings()
                row.append(label_panel(renderer.render(), f"{name}, {camera.replace('_', '-')}"))
        rows.append(np.concatenate(row, axis=1))
    return np.concatenate(rows, axis=0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(constants.ROOT_DIR / "docs" / "img" / "face_grid.png"))
    parser.add_argument("--face", default="skin", help="face variant: skin (default) or primitive")
    parser.add_argument("--panel", default="240x240", help="panel size WxH (default 240x240)")
    args = parser.parse_args()
    image = render_grid(args.face, parse_size(args.panel))
    write_png(args.out, image)
    print(f"wrote {args.out} ({image.shape[1]}x{image.shape[0]})")


if __name__ == "__main__":
    main()
