"""Blinks and gaze shifts as sampled events: a learnt hazard decides when, the data decides what.

A listener's blinks and gaze shifts happen at random times: a regressor of the motion averages them
away (the paper's refinement, measured, adds none). With the event sampler the robot-preset motion is
split into
- the events: each blink (from the shared detector, `detectors.detect_blinks`) as the data's mean
  eyeBlink course around its onset (the *blink template*), and gaze as a sequence of fixations, each
  held until the next gaze shift (a jump of the gaze angles of more than SACCADE_THRESHOLD in one
  frame), reached in a 2-frame ramp;
- the rest, which the coarse pathway fits as before.
The decoder predicts, per frame, the hazard (the probability that an event starts there) of each
event type, trained on the onsets found in the data. At generation an event starts where a uniform
draw falls below its hazard (not while the previous one of its type runs: the blink template's
length, MIN_FIXATION_FRAMES for gaze); a blink adds the template, a gaze shift moves to a fixation
drawn from the data's fixation distribution (a Gaussian over gaze yaw and pitch). Template and
distribution are fitted on the training clips and saved with the model.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from realm_sim import constants, detectors
from realm_sim.motion import gaze_angles, gaze_blendshapes

B = {name: i for i, name in enumerate(constants.ARKIT_BLENDSHAPES)}
BLINK_CHANNELS = (B["eyeBlinkLeft"], B["eyeBlinkRight"])
BLINK, GAZE = 0, 1  # event types, in the order of the decoder's hazard outputs
TEMPLATE_FRAMES = 20  # the blink template covers the onset frame and 19 after it
ONSET_LEAD_FRAMES = 2  # a blink's onset: this many frames before eyeBlink crosses 0.5
SACCADE_THRESHOLD = 0.04  # gaze-angle jump per frame that is a gaze shift (blendshape units)
MIN_FIXATION_FRAMES = 12  # a gaze shift does not follow another within this many frames
RAMP_FRAMES = 2


def blink_onsets(expression: np.ndarray, fps: float) -> np.ndarray:
    """Onset frames of the blinks the shared detector finds in eyeBlink (ONSET_LEAD_FRAMES before 0.5 down)."""
    found = detectors.detect_blinks(detectors.eye_openness_from_blendshapes(expression), fps)
    return np.array([max(0, int(np.floor(start * fps)) - ONSET_LEAD_FRAMES + 1) for start, _ in found], np.int64)


def gaze_shifts(expression: np.ndarray) -> np.ndarray:
    """First frames of the gaze angles' jumps above SACCADE_THRESHOLD, at least MIN_FIXATION_FRAMES apart."""
    speed = np.linalg.norm(np.diff(gaze_angles(expression), axis=0), axis=1)
    out: list[int] = []
    for k in np.flatnonzero(speed > SACCADE_THRESHOLD) + 1:
        if not out or k - out[-1] >= MIN_FIXATION_FRAMES:
            out.append(int(k))
    return np.array(out, np.int64)


def fixations(expression: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    """Gaze angles of each fixation (between shifts, after the ramp): their median, F x 2 (F = shifts + 1)."""
    angles = gaze_angles(expression)
    bounds = [0, *shifts.tolist(), len(angles)]
    return np.array([np.median(angles[min(a + RAMP_FRAMES, b - 1):b], axis=0) for a, b in zip(bounds, bounds[1:])])


def fixation_course(levels: np.ndarray, shifts: np.ndarray, frames: int) -> np.ndarray:
    """Gaze angles T x 2 that hold each fixation from its shift on, reached in a RAMP_FRAMES ramp (the first
    from the clip's start)."""
    out = np.zeros((frames, 2))
    current = np.zeros(2)
    bounds = [0, *shifts.tolist(), frames]
    for n, (a, b) in enumerate(zip(bounds, bounds[1:])):
        target = levels[n]
        ramp = np.clip((np.arange(b - a) + 1) / RAMP_FRAMES, 0.0, 1.0)[:, None] if n else np.ones((b - a, 1))
        out[a:b] = current + (target - current) * ramp
        current = target
    return out


class EventStatistics(nn.Module):
    """What the events look like, fitted on training clips: the blink template and the fixation Gaussian."""

    def __init__(self):
        super().__init__()
        self.register_buffer("blink_template", torch.zeros(TEMPLATE_FRAMES, len(BLINK_CHANNELS)))
        self.register_buffer("fixation_mean", torch.zeros(2))
        self.register_buffer("fixation_std", torch.full((2,), 0.1))

    def fit(self, expressions: list[np.ndarray], fps: float) -> None:
        """Template: the mean eyeBlink rise over its pre-onset value across every blink; fixations: their
        pooled mean and standard deviation."""
        rises, levels = [], []
        for x in expressions:
            x = np.asarray(x, np.float64)
            for o in blink_onsets(x, fps):
                if 0 < o and o + TEMPLATE_FRAMES <= len(x):
                    rises.append(x[o:o + TEMPLATE_FRAMES, BLINK_CHANNELS] - x[o - 1, BLINK_CHANNELS])
            levels.append(fixations(x, gaze_shifts(x)))
        if rises:
            self.blink_template.copy_(torch.as_tensor(np.mean(rises, axis=0), dtype=torch.float32))
        levels = np.concatenate(levels)
        self.fixation_mean.copy_(torch.as_tensor(levels.mean(axis=0), dtype=torch.float32))
        self.fixation_std.copy_(torch.as_tensor(np.maximum(levels.std(axis=0), 1e-3), dtype=torch.float32))

    def decompose(self, expression: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
        """(expression without its events, onsets T x 2 as 0/1): blink templates and fixations taken out."""
        x = np.array(expression, np.float64)
        onsets = np.zeros((len(x), 2), np.float32)
        template = self.blink_template.double().numpy()
        for o in blink_onsets(x, fps):
            onsets[o, BLINK] = 1.0
            end = min(len(x), o + TEMPLATE_FRAMES)
            x[o:end, BLINK_CHANNELS] -= template[:end - o]
        shifts = gaze_shifts(expression)
        onsets[shifts, GAZE] = 1.0
        course = fixation_course(fixations(expression, shifts), shifts, len(x))
        x -= gaze_blendshapes(course)
        return x, onsets


class EventSampler:
    """Draws events window after window from hazards and renders them: the same seed gives the same events,
    whether the windows come one at a time (streaming) or all at once."""

    def __init__(self, stats: EventStatistics, seed: int):
        self.template = stats.blink_template.double().numpy()
        self.mean, self.std = stats.fixation_mean.double().numpy(), stats.fixation_std.double().numpy()
        self.uniform = np.random.default_rng([int(seed), 1])
        self.normal = np.random.default_rng([int(seed), 2])
        self.frame = 0
        self.last = [-10**9, -10**9]  # onset frame of the last event of each type
        self.blink_tail = np.zeros((0, len(BLINK_CHANNELS)))  # template frames still to add
        self.gaze = np.zeros(2)  # the current fixation
        self.ramp_from, self.ramp_left = np.zeros(2), 0

    def __call__(self, hazard_logits: np.ndarray) -> np.ndarray:
        """Event contributions (T x 52, data units) for the next T frames, from their hazard logits T x 2."""
        hazards = 1.0 / (1.0 + np.exp(-np.asarray(hazard_logits, np.float64)))
        u = self.uniform.random(hazards.shape)
        t = len(hazards)
        blink = np.zeros((t, len(BLINK_CHANNELS)))
        angles = np.zeros((t, 2))
        for k in range(t):
            f = self.frame + k
            if u[k, BLINK] < hazards[k, BLINK] and f - self.last[BLINK] >= TEMPLATE_FRAMES:
                self.last[BLINK] = f
                self.blink_tail = self.template.copy()
            if len(self.blink_tail):
                blink[k], self.blink_tail = self.blink_tail[0], self.blink_tail[1:]
            if u[k, GAZE] < hazards[k, GAZE] and f - self.last[GAZE] >= MIN_FIXATION_FRAMES:
                self.last[GAZE] = f
                self.ramp_from, self.ramp_left = self.current(), RAMP_FRAMES
                self.gaze = np.clip(self.normal.normal(self.mean, self.std), -0.5, 0.5)
            angles[k] = self.current()
            self.ramp_left = max(0, self.ramp_left - 1)
        self.frame += t
        out = gaze_blendshapes(angles)
        out[:, BLINK_CHANNELS] += blink
        return out

    def current(self) -> np.ndarray:
        """The gaze angles now: on the ramp to the fixation, or at it."""
        if self.ramp_left <= 0:
            return self.gaze
        share = (RAMP_FRAMES - self.ramp_left + 1) / RAMP_FRAMES
        return self.ramp_from + (self.gaze - self.ramp_from) * share
