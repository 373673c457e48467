"""The strip under the face: whole labels, no trace over a label, the legend inside the frame."""

from __future__ import annotations

import numpy as np

from realm_sim.twin import strip
from realm_sim.twin.strip import ACHIEVED, COMMANDED, Strip, Trace

WIDTH, HEIGHT = 640, 240


def _strip():
    """A strip whose every trace runs along the top of its range (where labels sit), achieved too."""
    t = np.linspace(0.0, 4.0, 200)
    traces = [Trace(name, t, np.ones_like(t), 0.0, 1.0) for name in strip.KEY_CHANNELS]
    s = Strip(WIDTH, HEIGHT, 4.0, audio=np.sin(np.arange(64000) / 5.0), sample_rate_hz=16000,
              gate=np.ones(120), fps=30, traces=traces)
    for k in range(121):
        s.add_achieved(k / 30, np.ones(len(traces)))
    return s


def _has(image, color):
    """Pixels at least half-way from the background to `color` and near that line (anti-aliased ink)."""
    bg, col = np.array(strip.BACKGROUND, float), np.array(color, float)
    off = image.astype(float) - bg
    frac = off @ (col - bg) / np.sum((col - bg) ** 2)
    residual = np.linalg.norm(off - frac[..., None] * (col - bg), axis=-1)
    return (frac > 0.5) & (residual < 40)


def test_traces_stay_below_the_labels_and_the_legend_fits():
    s = _strip()
    image = s.frame(2.0)
    band = s._band
    for k, top in enumerate(s._tops[2:], start=2):
        text = image[top + 1:top + band - 1, :WIDTH // 2]  # the label's half of the text band
        assert not _has(text, COMMANDED).any() and not _has(text, ACHIEVED).any(), strip.KEY_CHANNELS[k - 2]
    legend = image[s._tops[2] + 1:s._tops[2] + band - 1]
    columns = np.flatnonzero(_has(legend, ACHIEVED).any(0) | _has(legend, COMMANDED).any(0))
    assert columns.size and columns.max() <= WIDTH - 3  # not cut at the right edge
    # Commanded (left) and achieved (right) do not overlap.
    cmd = np.flatnonzero(_has(legend, COMMANDED).any(0))
    ach = np.flatnonzero(_has(legend, ACHIEVED).any(0))
    assert cmd.max() < ach.min()


def test_labels_are_whole():
    """A label's first letter starts inside the frame, with its background box, not cut at the left."""
    s = _strip()
    image = s.frame(2.0)  # the cursor far from the labels
    for top in s._tops:
        text = image[top + 1:top + s._band - 1, :40].astype(int)
        ink = np.flatnonzero((np.abs(text - np.array(strip.BACKGROUND)).sum(-1) > 60).any(0))
        assert ink.size and ink.min() >= 3
