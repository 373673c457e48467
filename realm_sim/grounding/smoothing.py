"""Temporal smoothing of retargeted channels: Savitzky–Golay at the frame rate, centred (offline) or causal (streaming).

Both give the smoothed value and its first two time derivatives (channel units per s and per s^2)
from the same polynomial fit, which the limiter uses as the target velocity and acceleration.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import savgol_coeffs, savgol_filter

WINDOW_FRAMES = 5  # the paper's k = 5
POLY_ORDER = 2


def _window(frames: int, window: int, order: int) -> tuple[int, int]:
    """The largest odd window <= frames (short clips) and an order below it."""
    window = min(window, frames if frames % 2 else frames - 1)
    return window, min(order, window - 1)


def smooth(q: np.ndarray, fps: float, window: int = WINDOW_FRAMES,
           order: int = POLY_ORDER) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centred Savitzky–Golay over frames (axis 0): (q_smooth, dq/dt in units/s, d2q/dt2 in units/s^2).

    Edges use scipy's `mode="interp"` (a polynomial fit to the first/last window). Clips shorter
    than the window use the largest odd window that fits; one or two frames pass through unchanged.
    """
    q = np.asarray(q, float)
    window, order = _window(q.shape[0], window, order)
    if window < 3:
        return q.copy(), np.zeros_like(q), np.zeros_like(q)
    q_s, v_s, a_s = (savgol_filter(q, window, order, deriv=d, delta=1.0 / fps, axis=0, mode="interp")
                     for d in range(3))
    return q_s, v_s, a_s


class CausalSavgol:
    """Causal Savitzky–Golay: a polynomial fit to the newest `window` frames, evaluated at the newest.

    `update(q_frame)` takes one frame (C) and returns (q_smooth, dq/dt, d2q/dt2) for it. The fit is exact for
    polynomials up to `order`, so a ramp or a parabola comes out with no lag; the price is less noise
    reduction than the centred filter and some overshoot on sharp turns (docs/grounding.md gives the
    numbers). The first frames use the frames there are.
    """

    def __init__(self, fps: float, window: int = WINDOW_FRAMES, order: int = POLY_ORDER):
        self.fps, self.window, self.order = float(fps), int(window), int(order)
        self._history: list[np.ndarray] = []
        self._coeffs = {}  # frames available -> (C_pos, C_vel, C_acc), each applied with a dot product
        for n in range(1, self.window + 1):
            o = min(self.order, n - 1)
            self._coeffs[n] = tuple(
                savgol_coeffs(n, o, deriv=d, delta=1.0 / self.fps, pos=n - 1, use="dot") if d <= o else
                np.zeros(n) for d in range(3)) if n > 1 else (np.ones(1), np.zeros(1), np.zeros(1))

    def reset(self) -> None:
        self._history.clear()

    def update(self, q_frame: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        self._history.append(np.asarray(q_frame, float))
        if len(self._history) > self.window:
            self._history.pop(0)
        frames = np.stack(self._history)
        return tuple(c @ frames for c in self._coeffs[len(self._history)])


def causal_smooth(q: np.ndarray, fps: float, window: int = WINDOW_FRAMES,
                  order: int = POLY_ORDER) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`CausalSavgol` run over a whole clip (T x C): what a stream would have produced frame by frame."""
    smoother = CausalSavgol(fps, window, order)
    out = [smoother.update(frame) for frame in np.asarray(q, float)]
    return tuple(np.array([frame[d] for frame in out]) for d in range(3))
