"""The optional Rerun recording of a run: per-channel target, command and achieved series and the frames.

Everything lies on one timeline, `time` (a duration in seconds from the start of the run). Entities:
`channels/<name>/target`, `channels/<name>/command`, `channels/<name>/achieved` (scalars at the servo
rate, sent in bulk with `send_columns`) and `camera/<camera>` (rendered frames, JPEG-compressed, at
the frame rate). Open the file with `rerun recording.rrd`.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import rerun as rr

TIMELINE = "time"
SERIES = ("target", "command", "achieved")
JPEG_QUALITY = 90


class RunRecording:
    """A Rerun recording streamed to an `.rrd` file; use as a context manager (closes the file)."""

    def __init__(self, path: str | os.PathLike, application_id: str = "realm_sim"):
        self.path = Path(path)
        self.stream = rr.RecordingStream(application_id)
        self.stream.set_log_time_enabled(False)  # one timeline only: simulated time
        self.stream.save(self.path)

    def log_frame(self, time_s: float, image: np.ndarray, camera: str = "front") -> None:
        """One rendered frame (H x W x 3 uint8) at `time_s`."""
        self.stream.set_time(TIMELINE, duration=float(time_s))
        self.stream.log(f"camera/{camera}", rr.Image(image).compress(jpeg_quality=JPEG_QUALITY))

    def log_channels(self, time_s: np.ndarray, names, target: np.ndarray, command: np.ndarray,
                     achieved: np.ndarray) -> None:
        """Target, command and achieved (ticks x C, channel units) for every channel, in bulk."""
        times = [rr.TimeColumn(TIMELINE, duration=np.asarray(time_s, dtype=np.float64))]
        for j, name in enumerate(names):
            for series, values in zip(SERIES, (target, command, achieved)):
                self.stream.send_columns(f"channels/{name}/{series}", indexes=times,
                                         columns=rr.Scalars.columns(scalars=np.asarray(values[:, j], dtype=np.float64)))

    def close(self) -> None:
        self.stream.flush()
        self.stream.disconnect()

    def __enter__(self) -> "RunRecording":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
