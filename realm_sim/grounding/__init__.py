"""Physical grounding: face motion -> retarget -> smooth -> calibrate -> clamp -> Ruckig -> servo commands.

`ground` runs a whole clip offline (centred smoothing, reference from the clip); `StreamingGrounder`
runs the stages before the limiter frame by frame, causally, for a stream (`realm_sim.apps.live`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from realm_sim.grounding import calibration, limiter, retarget, smoothing
from realm_sim.motion import FaceMotion, validate_motion
from realm_sim.spec import ChannelSpec


@dataclass
class Grounded:
    """The grounding path's output for one clip (channel units, spec order)."""

    target: np.ndarray  # ticks x C: after smoothing, calibration and clamp, before Ruckig (the frames' segments)
    command: np.ndarray  # ticks x C: Ruckig's output, one row per servo tick
    saturated: np.ndarray  # frames x C bool: frames whose target the clamp changed
    excess: np.ndarray  # frames x C: how far (channel units) each frame's target lay beyond the range, 0 inside
    rate_hz: float  # servo rate
    fps: float  # frame rate of the motion
    guard_count: int = 0  # (tick, channel) entries the limiter's final clip changed (expected 0)

    @property
    def ticks_per_frame(self) -> int:
        return int(round(self.rate_hz / self.fps))


def ground(motion: FaceMotion, spec: ChannelSpec, rules: retarget.RetargetRules | None = None,
           neutral: FaceMotion | None = None, neutral_frames: int | None = None) -> Grounded:
    """Ground a clip offline (centred smoothing).

    q_ref is the mean of the smoothed retargeted `neutral` clip when one is given, else of the first
    `neutral_frames` frames (default: one second, `calibration.default_neutral_frames`).
    """
    validate_motion(motion)
    if rules is None:
        rules = retarget.load_rules(channels=spec.names)
    q_smooth, v_smooth, a_smooth = smoothing.smooth(retarget.retarget(motion, rules, spec), motion.fps)
    if neutral is not None:
        validate_motion(neutral, "neutral clip")
        neutral_q, _, _ = smoothing.smooth(retarget.retarget(neutral, rules, spec), neutral.fps)
        q_ref = neutral_q.mean(axis=0)
    else:
        q_ref = calibration.reference(q_smooth, neutral_frames, motion.fps)
    u = calibration.calibrate(q_smooth, q_ref, spec.vector("q0"))
    command, target, saturated, guard_count = limiter.limit(u, v_smooth, a_smooth, spec, motion.fps)
    excess = limiter.clamp_excess(u, spec.vector("q_min"), spec.vector("q_max"))
    return Grounded(target=target, command=command, saturated=saturated, excess=excess,
                    rate_hz=spec.timing.servo_hz, fps=float(motion.fps), guard_count=guard_count)


class StreamingGrounder:
    """Frames as they come -> the limiter's frame target states: retarget, causal Savitzky–Golay
    (`smoothing.CausalSavgol`), online calibration (`calibration.OnlineReference`). Causal: a frame's
    state depends on it and the frames before it only."""

    def __init__(self, spec: ChannelSpec, fps: float, rules: retarget.RetargetRules | None = None,
                 neutral_frames: int | None = None):
        self.spec, self.rules = spec, rules if rules is not None else retarget.load_rules(channels=spec.names)
        self.neutral_frames = neutral_frames if neutral_frames is not None else calibration.default_neutral_frames(fps)
        self.reference = calibration.OnlineReference(self.neutral_frames)
        self.smoother = smoothing.CausalSavgol(fps)
        self.q0 = spec.vector("q0")

    def push(self, motion: FaceMotion) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """(calibrated position, velocity, acceleration) per frame of `motion`, in order."""
        states = []
        for row in retarget.retarget(motion, self.rules, self.spec):
            position, velocity, acceleration = self.smoother.update(row)
            target = calibration.calibrate(position, self.reference.update(position), self.q0)
            states.append((target, velocity, acceleration))
        return states
