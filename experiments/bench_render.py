"""Benchmark headless rendering: raw mujoco.Renderer fps and the full render + H.264 encode loop.

Usage:
    python experiments/bench_render.py [--frames 300] [--size 640x480] [--camera front] [--face skin]

Also times one servo tick of the bare twin (set_command, step, achieved, actuator_force).
The encode loop is what a run's video costs: per frame, the twin is stepped one 30 fps frame
(a nod and blinks keep the image changing), rendered through FaceRenderer and sent to VideoWriter.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from realm_sim import constants
from realm_sim.atomic import atomic_path
from realm_sim.machine import cpu_count, cpu_model
from realm_sim.twin import Twin, gl
from realm_sim.twin.render import FaceRenderer, VideoWriter


def _motion(twin: Twin, frame: int, fps: float) -> np.ndarray:
    spec, t = twin.spec, frame / fps
    u = spec.vector("q0")
    u[spec.index("head_pitch")] = 0.15 * np.sin(2 * np.pi * 2.0 * t)
    u[spec.index("head_yaw")] = 0.3 * np.sin(2 * np.pi * 0.25 * t)
    closing = (t % 2.0) < 0.29
    for side in ("left", "right"):
        u[spec.index(f"eyelid_upper_{side}")] = -1.0 if closing else 1.0
    return u


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--size", default="640x480")
    parser.add_argument("--camera", default="front")
    parser.add_argument("--face", choices=sorted(constants.FACE_SCENES), default="skin",
                        help="skinned face (default) or the primitive one")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    twin = Twin(scene=constants.FACE_SCENES[args.face])
    fps = twin.spec.timing.fps
    steps = round(twin.spec.timing.physics_hz / fps)

    # Raw mujoco.Renderer: update_scene + render of a fixed pose.
    gl.choose_backend()
    raw = mujoco.Renderer(twin.model, height, width)
    raw.update_scene(twin.data, camera=args.camera)
    raw.render()
    start = time.perf_counter()
    for _ in range(args.frames):
        raw.update_scene(twin.data, camera=args.camera)
        raw.render()
    raw_fps = args.frames / (time.perf_counter() - start)
    raw.close()

    # Full loop: physics for one frame, FaceRenderer, H.264 encode.
    with tempfile.TemporaryDirectory() as tmp, FaceRenderer(twin, args.camera, width, height) as renderer:
        twin.reset()
        start = time.perf_counter()
        with VideoWriter(Path(tmp) / "bench.mp4", fps, width, height) as video:
            for frame in range(args.frames):
                twin.set_command(_motion(twin, frame, fps))
                twin.step(steps)
                video.write(renderer.render())
        encode_fps = args.frames / (time.perf_counter() - start)
        size_kb = (Path(tmp) / "bench.mp4").stat().st_size / 1024

        start = time.perf_counter()
        for _ in range(args.frames // 3):
            renderer.visible_eye_pixels()
        seg_fps = (args.frames // 3) / (time.perf_counter() - start)

    # Twin per servo tick (no rendering): set_command, the physics steps of one tick, read-back.
    ticks = 6000
    per_tick = twin.spec.timing.steps_per_tick
    u = twin.spec.vector("q0")
    twin.reset()
    start = time.perf_counter()
    for _ in range(ticks):
        twin.set_command(u)
        twin.step(per_tick)
        twin.achieved()
        twin.actuator_force()
    tick_us = (time.perf_counter() - start) / ticks * 1e6

    result = {
        "size": f"{width}x{height}", "camera": args.camera, "face": args.face, "frames": args.frames,
        "raw_renderer_fps": round(raw_fps, 1), "render_encode_fps": round(encode_fps, 1),
        "segmentation_fps": round(seg_fps, 1), "video_kb": round(size_kb, 1),
        "twin_tick_us": round(tick_us, 1),
        "twin_only_realtime_factor": round(1e6 / tick_us / twin.spec.timing.servo_hz, 1),
        "gl_backend": gl.backend(), "cpu": cpu_model(), "cores": cpu_count(),
        "mujoco": mujoco.__version__,
    }
    print(json.dumps(result, indent=2))
    if args.json:
        with atomic_path(args.json) as tmp:
            tmp.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
