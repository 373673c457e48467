"""Fidelity probes: the fast motions every recommended spec must let through (a blink and a nod)."""

from __future__ import annotations

import numpy as np

from realm_sim import constants
from realm_sim.grounding import calibration, ground, retarget
from realm_sim.motion import FaceMotion, neutral_motion
from realm_sim.spec import ChannelSpec
from realm_sim.twin import Twin, runlog
from realm_sim.twin.sim import simulate

BLINK_DURATION_S = 0.29  # raised-cosine blink (the paper's mean blink: 292 ms)
BLINK_TRAVEL_MIN = 0.85  # share of the lid travel the achieved upper lid must keep
NOD_FREQUENCY_HZ = 2.0
NOD_AMPLITUDE_RAD = 0.15
NOD_CYCLES = 4
NOD_AMPLITUDE_MIN = 0.90  # share of the nod amplitude the achieved head pitch must keep
NOD_LAG_MAX_MS = 50.0
BLINK_CHANNELS = ("eyelid_upper_left", "eyelid_upper_right")  # the channels the blink probe measures
NOD_CHANNEL = "head_pitch"  # the channel the nod probe measures
PROBE_REST_S = 1.0  # neutral time before (calibration frames) and after each probe


def blink_probe(fps: float = constants.DEFAULT_FPS) -> FaceMotion:
    """Both eyes blink once: a raised cosine of BLINK_DURATION_S peaking at eyeBlink = 1.0 on a frame."""
    frames = int(round((2 * PROBE_REST_S + BLINK_DURATION_S) * fps))
    t = np.arange(frames) / fps
    peak_s = round((PROBE_REST_S + BLINK_DURATION_S / 2) * fps) / fps
    phase = (t - peak_s) / BLINK_DURATION_S
    blink = np.where(np.abs(phase) < 0.5, 0.5 * (1 + np.cos(2 * np.pi * phase)), 0.0)
    motion = neutral_motion(frames, fps)
    for name in ("eyeBlinkLeft", "eyeBlinkRight"):
        motion.expression[:, constants.ARKIT_BLENDSHAPES.index(name)] = blink
    return motion


def nod_pitch_rad(time_s: np.ndarray) -> np.ndarray:
    """The nod probe's head pitch at `time_s`: NOD_CYCLES periods of NOD_AMPLITUDE_RAD · sin(2π f t) between rests."""
    t = np.asarray(time_s, dtype=float) - PROBE_REST_S
    inside = (t >= 0) & (t <= NOD_CYCLES / NOD_FREQUENCY_HZ)
    return np.where(inside, NOD_AMPLITUDE_RAD * np.sin(2 * np.pi * NOD_FREQUENCY_HZ * t), 0.0)


def nod_probe(fps: float = constants.DEFAULT_FPS) -> FaceMotion:
    """A head nod (`nod_pitch_rad`) sampled at the frame times."""
    frames = int(round((2 * PROBE_REST_S + NOD_CYCLES / NOD_FREQUENCY_HZ) * fps))
    motion = neutral_motion(frames, fps)
    motion.pose[:, 0] = nod_pitch_rad(np.arange(frames) / fps)
    return motion


def retargeted_reference(motion: FaceMotion, spec: ChannelSpec, rules=None) -> np.ndarray:
    """The retargeted, calibrated and clamped stream without smoothing (frames x C): what a blink should reach."""
    rules = rules if rules is not None else retarget.load_rules(channels=spec.names)
    q = retarget.retarget(motion, rules, spec)
    u = calibration.calibrate(q, calibration.reference(q, fps=motion.fps), spec.vector("q0"))
    return np.clip(u, spec.vector("q_min"), spec.vector("q_max"))


def probe_fidelity(spec: ChannelSpec, rules=None, twin=None) -> dict:
    """Blink travel and nod amplitude and lag kept in the twin's achieved state, and whether they pass.

    Blink: share of the upper lids' travel (from q0 to the retargeted, unsmoothed closed value) that the
    achieved lids keep (the lower of the two eyes). Nod: a sinusoid at the nod's frequency fitted to
    the achieved head pitch after the first cycle; its amplitude over NOD_AMPLITUDE_RAD, and its phase
    behind the input nod as a lag in ms.
    """
    twin = twin if twin is not None else Twin(spec)
    out = {}
    motion = blink_probe(spec.timing.fps)
    grounded = ground(motion, spec, rules=rules)
    result = simulate(twin, grounded.command)
    closed = retargeted_reference(motion, spec, rules)
    travel = []
    for name in BLINK_CHANNELS:
        if name in spec.names:
            j, q0 = spec.index(name), spec[name].q0
            travel.append(float((q0 - result.achieved[:, j].min()) / (q0 - closed[:, j].min())))
    out["blink_travel"] = min(travel) if travel else None
    motion = nod_probe(spec.timing.fps)
    grounded = ground(motion, spec, rules=rules)
    result = simulate(twin, grounded.command)
    if NOD_CHANNEL in spec.names:
        j = spec.index(NOD_CHANNEL)
        # Fit a + b sin + c cos at the nod frequency over the nod after its first cycle (start-up transient).
        t = result.time_s - PROBE_REST_S
        steady = (t >= 1.0 / NOD_FREQUENCY_HZ) & (t <= NOD_CYCLES / NOD_FREQUENCY_HZ)
        w = 2 * np.pi * NOD_FREQUENCY_HZ * t[steady]
        basis = np.column_stack([np.ones_like(w), np.sin(w), np.cos(w)])
        _, b, c = np.linalg.lstsq(basis, result.achieved[steady, j], rcond=None)[0]
        # A sin(w (t - lag)) = A cos(w lag) sin(w t) - A sin(w lag) cos(w t); the phase gives the lag
        # modulo one period, the cross-correlation over the whole probe (rests included) which period.
        period_s = 1.0 / NOD_FREQUENCY_HZ
        phase_lag_s = np.arctan2(-c, b) / (2 * np.pi) * period_s
        coarse_s = runlog.lag_s(spec[NOD_CHANNEL].q0 + nod_pitch_rad(result.time_s), result.achieved[:, j],
                                result.servo_hz, max_lag_s=period_s)
        coarse_s = phase_lag_s if coarse_s is None else coarse_s  # None: the head never moved
        lag_s = phase_lag_s + period_s * np.round((coarse_s - phase_lag_s) / period_s)
        out["nod_amplitude"] = float(np.hypot(b, c) / NOD_AMPLITUDE_RAD)
        out["nod_lag_ms"] = float(1e3 * lag_s)
    else:
        out["nod_amplitude"] = out["nod_lag_ms"] = None
    out["passed"] = bool((out["blink_travel"] is None or out["blink_travel"] >= BLINK_TRAVEL_MIN)
                         and (out["nod_amplitude"] is None or (out["nod_amplitude"] >= NOD_AMPLITUDE_MIN
                                                               and out["nod_lag_ms"] < NOD_LAG_MAX_MS)))
    return out

