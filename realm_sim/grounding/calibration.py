"""Relative motion calibration: u = q0 + (q_smooth - q_ref), q_ref from the first neutral frames or a neutral clip."""

from __future__ import annotations

import numpy as np

from realm_sim.errors import InputError

NEUTRAL_SECONDS = 1.0  # default reference window: the first second of the clip


def default_neutral_frames(fps: float) -> int:
    """Frames in the default reference window (30 at 30 fps, 60 at 60 fps)."""
    return max(1, int(round(NEUTRAL_SECONDS * fps)))


def reference(q_smooth: np.ndarray, neutral_frames: int | None = None, fps: float | None = None) -> np.ndarray:
    """q_ref (C): the mean of the first `neutral_frames` smoothed frames (all of them if the clip is shorter)."""
    q_smooth = np.asarray(q_smooth, float)
    if neutral_frames is None:
        if fps is None:
            raise ValueError("reference() needs neutral_frames or fps")
        neutral_frames = default_neutral_frames(fps)
    if isinstance(neutral_frames, bool) or int(neutral_frames) != neutral_frames or neutral_frames < 1:
        raise InputError(f"neutral frames must be a positive whole number, got {neutral_frames!r}")
    return q_smooth[: int(neutral_frames)].mean(axis=0)


def calibrate(q_smooth: np.ndarray, q_ref: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """u = q0 + (q_smooth - q_ref): the clip's motion relative to its neutral, on the robot's neutral."""
    return np.asarray(q0, float) + (np.asarray(q_smooth, float) - np.asarray(q_ref, float))


class OnlineReference:
    """q_ref for a stream, frame by frame: the mean of the smoothed frames seen so far, frozen once
    `neutral_frames` have arrived (from then on it equals `reference` over those frames).

    So the first frame's calibrated target is exactly q0 (the robot starts where it rests), and the
    reference settles on the offline one as the first `neutral_frames` frames come in."""

    def __init__(self, neutral_frames: int):
        if isinstance(neutral_frames, bool) or int(neutral_frames) != neutral_frames or neutral_frames < 1:
            raise InputError(f"neutral frames must be a positive whole number, got {neutral_frames!r}")
        self.neutral_frames, self.frames = int(neutral_frames), 0
        self._sum: np.ndarray | None = None

    def update(self, q_smooth_frame: np.ndarray) -> np.ndarray:
        """Take one smoothed frame (C); return the current q_ref (C)."""
        q = np.asarray(q_smooth_frame, float)
        if self.frames < self.neutral_frames:
            self._sum = q.copy() if self._sum is None else self._sum + q
            self.frames += 1
        return self._sum / self.frames
