"""Fidelity: the fast motions that matter (a blink, a 2 Hz nod) survive grounding and the twin."""

import numpy as np
import pytest

from realm_sim import grounding
from realm_sim.grounding import retarget
from realm_sim.motion import FaceMotion
from realm_sim.spec import load_spec

SPEC = load_spec()
FPS = 30.0
BLINK_S, BLINK_START_S = 0.29, 1.3


def blink_motion(frames: int = 75) -> FaceMotion:
    """Both eyes blink: a raised cosine of 290 ms peaking at eyeBlink = 1.0, after 1.3 s of neutral."""
    t = np.arange(frames) / FPS
    s = (t - BLINK_START_S) / BLINK_S
    c = np.where((s >= 0) & (s <= 1), 0.5 * (1 - np.cos(2 * np.pi * s)), 0.0)
    x = np.zeros((frames, 52))
    x[:, 0] = x[:, 7] = c  # eyeBlinkLeft, eyeBlinkRight
    return FaceMotion(x, np.zeros((frames, 3)), FPS)


def nod_motion(seconds: float = 3.0, ramp_s: float = 0.5) -> FaceMotion:
    """A 2 Hz nod of +-0.15 rad in head pitch; it starts from rest, its amplitude easing in over `ramp_s`."""
    t = np.arange(int(seconds * FPS)) / FPS
    ease = 0.5 - 0.5 * np.cos(np.pi * np.clip(t / ramp_s, 0.0, 1.0))
    head = np.zeros((len(t), 3))
    head[:, 0] = ease * 0.15 * np.sin(2 * np.pi * 2.0 * t)
    return FaceMotion(np.zeros((len(t), 52)), head, FPS)


def travel(x: np.ndarray) -> float:
    return float(x.max() - x.min())


def lag_s(signal: np.ndarray, reference: np.ndarray, rate_hz: float, start: int = 0, max_lag: int = 60) -> float:
    """The delay of `signal` behind `reference` from tick `start` on (least squares over whole-tick shifts)."""
    lags = np.arange(-max_lag, max_lag + 1)
    inner = slice(max(start, max_lag), len(reference) - max_lag)
    errors = [np.mean((signal[inner.start + L: inner.stop + L] - reference[inner]) ** 2) for L in lags]
    return lags[int(np.argmin(errors))] / rate_hz


@pytest.fixture(scope="module")
def twin():
    from realm_sim.twin import Twin
    return Twin(SPEC)


def test_blink_keeps_its_lid_travel_in_commands_and_twin(twin):
    from realm_sim.twin.sim import simulate
    motion = blink_motion()
    q = retarget.retarget(motion, retarget.load_rules(), SPEC)
    g = grounding.ground(motion, SPEC)
    result = simulate(twin, g.command)
    for side in ("left", "right"):
        i = SPEC.index(f"eyelid_upper_{side}")
        reference = travel(q[:, i])  # unsmoothed retargeted lid travel: 2.0 for eyeBlink 1.0
        assert reference == pytest.approx(2.0, abs=0.05)
        assert travel(g.command[:, i]) >= 0.90 * reference
        assert travel(result.achieved[:, i]) >= 0.85 * reference


def test_nod_keeps_amplitude_with_little_lag_in_twin(twin):
    from realm_sim.twin.sim import simulate
    motion = nod_motion()
    g = grounding.ground(motion, SPEC)
    result = simulate(twin, g.command)
    i = SPEC.index("head_pitch")
    t = np.arange(g.command.shape[0]) / g.rate_hz
    reference = 0.15 * np.sin(2 * np.pi * 2.0 * t)
    steady = t >= 1.0  # full amplitude, start-up settled
    achieved = result.achieved[:, i]
    assert travel(achieved[steady]) >= 0.90 * travel(reference[steady])
    lag = lag_s(achieved, reference, g.rate_hz, start=int(np.argmax(steady)))
    assert lag < 0.050
    assert travel(g.command[steady, i]) >= 0.90 * travel(reference[steady])
