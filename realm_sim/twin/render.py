"""Headless rendering of the twin: RGB and segmentation frames from a named camera, and MP4 video.

The OpenGL backend is chosen by `realm_sim.twin.gl` when the first renderer opens its context.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from realm_sim.atomic import atomic_path
from realm_sim.errors import InputError
from realm_sim.twin import gl

if TYPE_CHECKING:
    from realm_sim.twin import Twin

EYES = ("left", "right")
_OBJ_GEOM = int(mujoco.mjtObj.mjOBJ_GEOM)  # a plain int: comparing arrays to the enum is per element
# Geoms that make up each eyeball (sclera, iris, pupil), by name suffix.
_EYE_GEOMS = {side: (f"sclera_{side}", f"iris_{side}", f"pupil_{side}") for side in EYES}


def check_view(twin: "Twin", camera: str, width: int, height: int, options: bool = True) -> None:
    """InputError unless `camera` is one of the scene's and width x height fits its off-screen buffer: what
    FaceRenderer checks, for the commands to check with or without a video, so a typo is never silently
    ignored. The message names the command-line option (`--camera`, `--size`), or with `options=False` the
    argument."""
    model = twin.model
    cameras = [model.camera(i).name for i in range(model.ncam)]
    if camera not in cameras:
        what = f"--camera {camera}" if options else f"camera '{camera}'"
        raise InputError(f"{what}: no such camera in the scene (cameras: {', '.join(cameras)})")
    most = model.vis.global_
    if not (16 <= width <= most.offwidth and 16 <= height <= most.offheight):
        what = "--size" if options else "frame size"
        raise InputError(f"{what} {width}x{height}: must be within 16x16 .. {most.offwidth}x{most.offheight}")


class FaceRenderer:
    """Off-screen frames of a twin from one of the scene's cameras."""

    def __init__(self, twin: "Twin", camera: str = "front", width: int = 640, height: int = 480):
        self.twin = twin
        model = twin.model
        check_view(twin, camera, width, height, options=False)
        self.camera, self.width, self.height = camera, width, height
        gl.choose_backend()
        try:
            self._renderer = mujoco.Renderer(model, height, width)
        except Exception as err:  # the GL backend's own error types differ (EGL, OSMesa, GLFW)
            raise InputError(f"cannot start OpenGL rendering with MUJOCO_GL={gl.backend()} "
                             f"({str(err).splitlines()[0] if str(err) else type(err).__name__})") from None
        self._seg = False
        # Lookup table geom id -> eye label (0 none, 1 left, 2 right) for segmentation counts.
        self._eye_label = np.zeros(model.ngeom + 1, dtype=np.int8)
        for label, side in enumerate(EYES, start=1):
            for name in _EYE_GEOMS[side]:
                geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
                if geom < 0:
                    raise InputError(f"scene has no geom '{name}' (needed to count visible eyeball pixels)")
                self._eye_label[geom] = label

    def _set_segmentation(self, on: bool) -> None:
        if on != self._seg:
            (self._renderer.enable_segmentation_rendering if on
             else self._renderer.disable_segmentation_rendering)()
            self._seg = on

    def render(self) -> np.ndarray:
        """The current pose as an H x W x 3 uint8 RGB image."""
        self._set_segmentation(False)
        self._renderer.update_scene(self.twin.data, camera=self.camera)
        return self._renderer.render()

    def segmentation(self) -> np.ndarray:
        """H x W x 2 int32: per pixel the object id and object type (-1 for background)."""
        self._set_segmentation(True)
        self._renderer.update_scene(self.twin.data, camera=self.camera)
        return self._renderer.render()

    def visible_eye_pixels(self) -> dict[str, int]:
        """Per eye ("left", "right": the robot's), the count of visible sclera/iris/pupil pixels."""
        seg = self.segmentation()
        geom = np.where(seg[..., 1] == _OBJ_GEOM, seg[..., 0], -1)
        counts = np.bincount(self._eye_label[geom].ravel(), minlength=3)
        return {side: int(counts[label]) for label, side in enumerate(EYES, start=1)}

    def skin_points(self) -> np.ndarray:
        """World positions (N x 3, m) of every skin vertex at the current pose, as rendered (all skins
        concatenated in model order; empty for a model without a skin)."""
        self._renderer.update_scene(self.twin.data, camera=self.camera)
        return np.array(self._renderer.scene.skinvert, dtype=float).reshape(-1, 3)

    def project(self, points) -> np.ndarray:
        """Pixel coordinates (N x 2: column, row from the top) of world points (N x 3, m) in this
        camera's image (perspective, the camera's fovy; no clipping)."""
        model, data = self.twin.model, self.twin.data
        cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, self.camera)
        rot = data.cam_xmat[cam].reshape(3, 3)  # columns: image right, image up, backward
        local = (np.asarray(points, dtype=float) - data.cam_xpos[cam]) @ rot
        focal_px = 0.5 * self.height / np.tan(np.radians(model.cam_fovy[cam]) / 2)
        depth = -local[:, 2]
        return np.stack([0.5 * self.width + focal_px * local[:, 0] / depth,
                         0.5 * self.height - focal_px * local[:, 1] / depth], axis=1)

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> "FaceRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class VideoWriter:
    """H.264 (yuv420p) MP4 through imageio-ffmpeg's bundled ffmpeg, with an optional WAV track.

    `quality` is imageio-ffmpeg's 1..10 scale (6 = x264 CRF 20); the veryfast preset keeps the
    encoder from competing with software rendering for the CPU. With audio, the file ends with the
    shorter of the two streams.

    Written to a temporary file beside `path` and renamed on `close()`; an exception inside a
    `with` block leaves no file behind.
    """

    def __init__(self, path: str | os.PathLike, fps: float, width: int, height: int,
                 audio: str | os.PathLike | None = None, quality: float = 6.0):
        import imageio_ffmpeg

        self.path = Path(path)
        if self.path.suffix.lower() != ".mp4":
            raise InputError(f"{self.path}: video output must end in .mp4")
        if audio is not None and not Path(audio).is_file():
            raise InputError(f"{audio}: audio file not found")
        if width % 2 or height % 2:
            raise InputError(f"frame size {width}x{height}: H.264 yuv420p needs even width and height")
        self.size = (width, height)
        self._atomic = atomic_path(self.path)
        tmp = self._atomic.__enter__()
        self._writer = imageio_ffmpeg.write_frames(
            str(tmp), self.size, fps=fps, codec="libx264", pix_fmt_in="rgb24", pix_fmt_out="yuv420p",
            quality=quality, macro_block_size=2, ffmpeg_log_level="error",
            audio_path=None if audio is None else str(audio), audio_codec="aac",
            output_params=["-preset", "veryfast", "-movflags", "+faststart"]
            + (["-shortest"] if audio is not None else []))
        self._writer.send(None)
        self.frames = 0

    def write(self, frame: np.ndarray) -> None:
        """Append one H x W x 3 uint8 RGB frame."""
        if frame.shape != (self.size[1], self.size[0], 3) or frame.dtype != np.uint8:
            raise InputError(f"{self.path}: frame {self.frames} has shape {frame.shape} {frame.dtype}, "
                             f"expected ({self.size[1]}, {self.size[0]}, 3) uint8")
        self._writer.send(np.ascontiguousarray(frame))
        self.frames += 1

    def close(self, ok: bool = True) -> None:
        """Finish the file and move it into place (or discard it when `ok` is False)."""
        if self._writer is None:
            return
        self._writer.close()
        self._writer = None
        if ok:
            self._atomic.__exit__(None, None, None)
        else:
            self._atomic.__exit__(RuntimeError, RuntimeError("discarded"), None)

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(ok=exc_type is None)


def write_png(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write an RGB uint8 image as PNG, atomically."""
    import cv2

    path = Path(path)
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
            raise InputError(f"{path}: cannot write PNG")
