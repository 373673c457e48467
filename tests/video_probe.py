"""Reading back the videos the commands write: frames and ffmpeg's stream list (imageio-ffmpeg)."""

import os
import subprocess

import imageio_ffmpeg
import numpy as np


def read_video(path: str | os.PathLike) -> tuple[dict, np.ndarray]:
    """(ffmpeg's metadata, frames T x H x W x 3 uint8) of a video, decoded by imageio-ffmpeg."""
    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    return meta, np.stack([np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in gen])


def video_streams(path: str | os.PathLike) -> list[str]:
    """The stream lines ffmpeg reports for a media file (e.g. 'Stream #0:1...: Audio: aac ...')."""
    probe = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(path)],
                           capture_output=True, text=True)
    return [line.strip() for line in probe.stderr.splitlines() if line.strip().startswith("Stream #")]
