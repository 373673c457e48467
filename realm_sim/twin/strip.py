"""Video layout: the signal strip under the face (waveform, gate, channels, time cursor) and labelled panels.

Each row of the strip has a text band at its top (its label; the first channel row also carries the
"commanded achieved" legend at its right end) and a plot area below it, so no trace crosses a label.
The static part (audio waveform, gate, commanded channel traces, labels) is drawn once; each video
frame adds the achieved channel values reached so far (drawn as the twin runs) and copies the canvas
with a time cursor, so a frame costs one image copy and a few line segments.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

# Channels shown by default: blinks, nods, head turns, smiles.
KEY_CHANNELS = ("eyelid_upper_left", "head_pitch", "head_yaw", "lip_corner_raise_left")

BACKGROUND = (22, 24, 30)
GRID = (60, 64, 74)
TEXT = (210, 214, 222)
WAVEFORM = (110, 165, 230)
GATE = (240, 185, 60)
COMMANDED = (255, 130, 80)
ACHIEVED = (80, 225, 140)
CURSOR = (255, 255, 255)
_FONT = cv2.FONT_HERSHEY_SIMPLEX


@dataclass
class Trace:
    """One channel's commanded stream (channel units at `time_s`), drawn between `lo` and `hi`."""

    label: str
    time_s: np.ndarray
    commanded: np.ndarray
    lo: float
    hi: float


def _font_scale(width: int) -> float:
    return float(np.clip(width / 1700.0, 0.28, 0.6))


def text_size(text: str, scale: float) -> tuple[int, int]:
    """Width and height (px, baseline included) of `text` at font `scale`."""
    (w, h), baseline = cv2.getTextSize(text, _FONT, scale, 1)
    return w, h + baseline


def put_label(image: np.ndarray, text: str, origin: tuple[int, int], color=TEXT, scale: float | None = None,
              box: bool = True) -> None:
    """Draw `text` with its top-left corner at `origin` (x, y), in place, on a background box."""
    scale = _font_scale(image.shape[1]) if scale is None else scale
    (w, h), baseline = cv2.getTextSize(text, _FONT, scale, 1)
    if box:
        cv2.rectangle(image, (origin[0] - 1, origin[1]), (origin[0] + w + 1, origin[1] + h + baseline), BACKGROUND, -1)
    cv2.putText(image, text, (origin[0], origin[1] + h), _FONT, scale, color, 1, cv2.LINE_AA)


class Strip:
    """The strip under the video: audio waveform, gate, and commanded vs achieved key channels."""

    def __init__(self, width: int, height: int, duration_s: float, *, audio: np.ndarray | None = None,
                 sample_rate_hz: float | None = None, gate: np.ndarray | None = None, fps: float | None = None,
                 traces: list[Trace] | tuple[Trace, ...] = ()):
        if width < 16 or height < 16:
            raise ValueError(f"strip must be at least 16 x 16 pixels, got {width} x {height}")
        if not duration_s > 0:
            raise ValueError(f"duration_s must be positive, got {duration_s}")
        self.width, self.height, self.duration_s = int(width), int(height), float(duration_s)
        self.traces = list(traces)
        rows = 2 + len(self.traces)
        edges = np.linspace(0, self.height, rows + 1).round().astype(int)
        self._scale = _font_scale(self.width)
        self._band = text_size("Ag", self._scale)[1] + 3  # text band at the top of each row, px
        # Plot areas: each row below its text band (the whole row when it is too short for both).
        self._rows = [(top + self._band if bottom - top >= 2 * self._band else top, bottom)
                      for top, bottom in zip(edges[:-1], edges[1:])]
        self._tops = edges[:-1].tolist()
        self._canvas = np.empty((self.height, self.width, 3), np.uint8)
        self._canvas[:] = BACKGROUND
        self._last_achieved: np.ndarray | None = None
        self._last_x = 0
        self._draw_waveform(self._rows[0], audio, sample_rate_hz)
        self._draw_gate(self._rows[1], gate, fps)
        for k, trace in enumerate(self.traces, start=2):
            self._draw_trace(k, trace)
        for top in self._tops[1:]:
            self._canvas[top] = GRID
        if self.traces:
            self._legend()

    def x_of(self, t_s) -> np.ndarray:
        """Time (s) -> pixel column."""
        return np.clip(np.asarray(t_s, dtype=float) / self.duration_s, 0.0, 1.0) * (self.width - 1)

    def _y_of(self, row: tuple[int, int], value, lo: float, hi: float) -> np.ndarray:
        top, bottom = row[0] + 2, row[1] - 3
        frac = (np.asarray(value, dtype=float) - lo) / (hi - lo) if hi > lo else np.full(np.shape(value), 0.5)
        return bottom - np.clip(frac, 0.0, 1.0) * (bottom - top)

    def _polyline(self, xs, ys, color) -> None:
        pts = np.stack([xs, ys], axis=1).round().astype(np.int32)
        cv2.polylines(self._canvas, [pts], False, color, 1, cv2.LINE_AA)

    def _draw_waveform(self, row, audio, sample_rate_hz) -> None:
        top, bottom = row
        if audio is not None and len(audio):
            audio = np.asarray(audio, dtype=float).reshape(len(audio), -1).mean(axis=1)
            n = min(len(audio), int(round(self.duration_s * sample_rate_hz)))
            columns = np.minimum((np.arange(n) / max(n, 1) * self.width).astype(int), self.width - 1)
            lo = np.full(self.width, np.inf)
            hi = np.full(self.width, -np.inf)
            np.minimum.at(lo, columns, audio[:n])
            np.maximum.at(hi, columns, audio[:n])
            empty = ~np.isfinite(lo)
            lo[empty], hi[empty] = 0.0, 0.0
            peak = max(float(np.max(np.abs(audio[:n]))), 1e-9)
            mid, half = (top + bottom) / 2.0, (bottom - top) / 2.0 - 2
            y_top = np.floor(mid - hi / peak * half)
            y_bottom = np.ceil(mid - lo / peak * half)
            yy = np.arange(top, bottom)[:, None]
            mask = (yy >= y_top[None]) & (yy <= y_bottom[None])
            self._canvas[top:bottom][mask] = WAVEFORM
            put_label(self._canvas, "audio", (4, self._tops[0] + 1), scale=self._scale)
        else:
            put_label(self._canvas, "audio: none", (4, self._tops[0] + 1), scale=self._scale)

    def _draw_gate(self, row, gate, fps) -> None:
        if gate is not None and len(gate):
            t = (np.arange(len(gate)) + 0.5) / fps
            self._polyline(self.x_of(t), self._y_of(row, gate, 0.0, 1.0), GATE)
            put_label(self._canvas, "gate", (4, self._tops[1] + 1), GATE, scale=self._scale)
        else:
            put_label(self._canvas, "gate: none (the motion has no gate)", (4, self._tops[1] + 1), scale=self._scale)

    def _draw_trace(self, k: int, trace: Trace) -> None:
        ys = self._y_of(self._rows[k], trace.commanded, trace.lo, trace.hi)
        self._polyline(self.x_of(trace.time_s), ys, COMMANDED)
        put_label(self._canvas, trace.label, (4, self._tops[k] + 1), scale=self._scale)

    def _legend(self) -> None:
        """"commanded achieved" at the right end of the first channel row's text band."""
        gap = text_size(" ", self._scale)[0]
        w_cmd, w_ach = text_size("commanded", self._scale)[0], text_size("achieved", self._scale)[0]
        top = self._tops[2] + 1
        x_ach = self.width - 4 - w_ach
        put_label(self._canvas, "commanded", (x_ach - gap - w_cmd, top), COMMANDED, scale=self._scale)
        put_label(self._canvas, "achieved", (x_ach, top), ACHIEVED, scale=self._scale)

    def add_achieved(self, t_s: float, values) -> None:
        """Extend each trace's achieved line to (t_s, value); call in time order, once per frame."""
        values = np.asarray(values, dtype=float)
        x = float(self.x_of(t_s))
        if self._last_achieved is not None:
            for row, trace, v0, v1 in zip(self._rows[2:], self.traces, self._last_achieved, values):
                ys = self._y_of(row, [v0, v1], trace.lo, trace.hi)
                self._polyline(np.array([self._last_x, x]), ys, ACHIEVED)
        self._last_achieved, self._last_x = values, x

    def frame(self, t_s: float) -> np.ndarray:
        """The strip at time `t_s` (s): H x W x 3 uint8 with the cursor drawn."""
        image = self._canvas.copy()
        x = int(round(float(self.x_of(t_s))))
        image[:, x] = CURSOR
        return image


def label_panel(image: np.ndarray, text: str, bar_height: int | None = None) -> np.ndarray:
    """`image` with a caption bar above it (a copy)."""
    h, w = image.shape[:2]
    bar_height = bar_height or max(14, int(round(28 * _font_scale(w) / 0.5)))
    bar = np.empty((bar_height, w, 3), np.uint8)
    bar[:] = BACKGROUND
    scale = 0.5 * bar_height / 22.0  # Hershey simplex capitals are about 22 px tall at scale 1
    (tw, th), base = cv2.getTextSize(text, _FONT, scale, 1)
    while tw > w - 4 and scale > 0.25:
        scale *= 0.85
        (tw, th), base = cv2.getTextSize(text, _FONT, scale, 1)
    put_label(bar, text, (max(2, (w - tw) // 2), max(0, (bar_height - th - base) // 2)), scale=scale)
    return np.concatenate([bar, image], axis=0)


def side_by_side(panels: list[np.ndarray]) -> np.ndarray:
    """Panels of equal height placed left to right."""
    heights = {p.shape[0] for p in panels}
    if len(heights) != 1:
        raise ValueError(f"panels must share one height, got {sorted(heights)}")
    return np.concatenate(panels, axis=1)
