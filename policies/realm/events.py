"""Blinks, gaze shifts and nods as sampled events: a learnt hazard decides when, the data what.

A listener's blinks and gaze shifts happen at random times, and whether a given cue is answered with a
nod is random too: a regressor of the motion averages such short events to a fraction of their size
(the paper's refinement, measured, adds none). With the event sampler the robot-preset
motion (52 blendshapes, then head pitch, yaw, roll) is split into
- the events: each blink (from the shared detector, `detectors.detect_blinks`) as the data's mean
  eyeBlink course around its onset (the *blink template*); gaze as a sequence of fixations, each held
  until the next gaze shift (a jump of the gaze angles of more than SACCADE_THRESHOLD in one frame),
  reached in a 2-frame ramp; and, with `reactions`, each nod (`REACTIONS`: a peak of the high-passed
  reacting channel above a threshold) as its course over the reaction's channels from its onset,
  projected on the first BASIS_SIZE principal components of the data's courses (the reaction's
  basis: one mean shape does not fit single and double nods);
- the rest, which the coarse pathway fits as before.
The decoder predicts, per frame, the probability that an event of each type starts there, trained
on the onsets found in the data (binary cross-entropy). An event type has a refractory period R (the
blink template's length, MIN_FIXATION_FRAMES for gaze, the reaction's gap for a reaction): none starts
within R frames of the last. At generation an event starts where a uniform draw falls below its
hazard, the probability p_k turned into the chance of a start given none in the R - 1 frames before:
p_k / (1 - sum of those frames' p), so that starts happen at the predicted rate (drawing with p_k
itself lost a third of the blinks, whose probability the decoder spreads over several frames
around a pause). A blink adds the template,
a gaze shift moves to a fixation drawn from the data's fixation distribution (a Gaussian over gaze yaw
and pitch), a reaction adds the course of one of the data's reactions (its basis coefficients, drawn
from a bank of up to BANK_SIZE). Templates, bases and distributions are fitted on the training clips
and saved with the model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal
import torch
from torch import nn

from realm_sim import constants, detectors
from realm_sim.motion import gaze_angles, gaze_blendshapes

B = {name: i for i, name in enumerate(constants.ARKIT_BLENDSHAPES)}
BLINK_CHANNELS = (B["eyeBlinkLeft"], B["eyeBlinkRight"])
EVENT_TYPES = ("blink", "gaze_shift", "nod")  # the order of the decoder's hazard outputs
BLINK, GAZE, NOD = range(3)
TEMPLATE_FRAMES = 20  # the blink template covers the onset frame and 19 after it
ONSET_LEAD_FRAMES = 2  # a blink's onset: this many frames before eyeBlink crosses 0.5
SACCADE_THRESHOLD = 0.04  # gaze-angle jump per frame that is a gaze shift (blendshape units)
MIN_FIXATION_FRAMES = 12  # a gaze shift does not follow another within this many frames
RAMP_FRAMES = 2
EXPRESSION_DIM = len(constants.ARKIT_BLENDSHAPES)  # motion columns: blendshapes, then head pitch, yaw, roll


@dataclass(frozen=True)
class Reaction:
    """A reaction sampled as an event: it starts where the `detector` column of the motion, high-passed
    at `highpass_hz` and signed by `sign` (its direction of rise), begins a rise to a peak above
    `threshold` (peaks at least `gap_frames` apart; the sampler keeps the same gap); its course covers
    `columns` for `frames` frames from the onset."""

    detector: int
    sign: float
    highpass_hz: float
    threshold: float
    columns: tuple[int, ...]
    frames: int
    gap_frames: int


PITCH = EXPRESSION_DIM  # head pitch (rad, + = up): a nod dips it
# Brow raises (long, and answering emphasis only) stay with the coarse pathway: regressed, they follow
# the cue better than as sampled events (measured on the default recipe).
REACTIONS = {NOD: Reaction(PITCH, -1.0, 0.8, 0.02, (PITCH,), 24, 15)}  # a dip of more than 1.1 degrees
BASIS_SIZE = 3  # principal components of a reaction's courses (3 leave 6% of a nod's high-passed energy)
BANK_SIZE = 256  # reactions of the data whose coefficients the sampler draws from


def event_count(reactions: bool) -> int:
    """Hazard outputs of the decoder: blink and gaze shift, plus nod with `reactions`."""
    return len(EVENT_TYPES) if reactions else 2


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


def reaction_onsets(motion: np.ndarray, fps: float, reaction: Reaction) -> np.ndarray:
    """Onset frames of a reaction in motion T x d_m: the start of each rise of the high-passed, signed
    detector column to a peak above the threshold (peaks at least the reaction's gap apart)."""
    sos = scipy.signal.butter(2, reaction.highpass_hz, btype="high", fs=fps, output="sos")
    x = np.asarray(motion, np.float64)[:, reaction.detector]
    if len(x) <= 3 * (2 * len(sos) + 1):  # too short for the zero-phase filter's padding
        return np.zeros(0, np.int64)
    rise = reaction.sign * scipy.signal.sosfiltfilt(sos, x)
    peaks, _ = scipy.signal.find_peaks(rise, height=reaction.threshold, distance=reaction.gap_frames)
    out = []
    for k in peaks:
        while k > 0 and rise[k - 1] < rise[k]:
            k -= 1
        out.append(int(k))
    return np.array(out, np.int64)


def _rises(motion: np.ndarray, onsets: np.ndarray, reaction: Reaction) -> np.ndarray:
    """The reaction's channels from each onset on, minus their value just before it: N x frames x columns
    (onsets too close to either end are left out)."""
    cols = list(reaction.columns)
    return np.array([motion[o:o + reaction.frames, cols] - motion[o - 1, cols] for o in onsets
                     if 0 < o and o + reaction.frames <= len(motion)]).reshape(-1, reaction.frames, len(cols))


def _coefficients(rise: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """Least-squares coefficients of a rise (frames x columns, possibly cut short) on the basis."""
    b = basis[:, :len(rise)].reshape(len(basis), -1)
    return np.linalg.lstsq(b.T, rise.reshape(-1), rcond=None)[0]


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
    """What the events look like, fitted on training clips: the blink template, the fixation Gaussian and,
    with `reactions`, each reaction's basis and a bank of the data's coefficients on it."""

    def __init__(self, reactions: bool = False):
        super().__init__()
        self.reactions = reactions
        self.register_buffer("blink_template", torch.zeros(TEMPLATE_FRAMES, len(BLINK_CHANNELS)))
        self.register_buffer("fixation_mean", torch.zeros(2))
        self.register_buffer("fixation_std", torch.full((2,), 0.1))
        for kind, r in REACTIONS.items() if reactions else ():
            self.register_buffer(f"{EVENT_TYPES[kind]}_basis", torch.zeros(BASIS_SIZE, r.frames, len(r.columns)))
            self.register_buffer(f"{EVENT_TYPES[kind]}_bank", torch.zeros(BANK_SIZE, BASIS_SIZE))

    def basis(self, kind: int) -> np.ndarray:
        """A reaction's basis, BASIS_SIZE x frames x columns (orthonormal over frames and columns)."""
        return getattr(self, f"{EVENT_TYPES[kind]}_basis").double().numpy()

    def bank(self, kind: int) -> np.ndarray:
        """Coefficients of the data's reactions on the basis, BANK_SIZE x BASIS_SIZE."""
        return getattr(self, f"{EVENT_TYPES[kind]}_bank").double().numpy()

    def fit(self, motions: list[np.ndarray], fps: float) -> None:
        """Blink template: the mean eyeBlink rise over its pre-onset value across every blink; fixations:
        their pooled mean and standard deviation; a reaction's basis: the principal components of its
        channels' rises from their onsets (uncentred), and the coefficients of BANK_SIZE of the rises,
        evenly spaced in the data's order (motions T x d_m)."""
        rises, levels = [], []
        for m in motions:
            x = np.asarray(m, np.float64)[:, :EXPRESSION_DIM]
            for o in blink_onsets(x, fps):
                if 0 < o and o + TEMPLATE_FRAMES <= len(x):
                    rises.append(x[o:o + TEMPLATE_FRAMES, BLINK_CHANNELS] - x[o - 1, BLINK_CHANNELS])
            levels.append(fixations(x, gaze_shifts(x)))
        if rises:
            self.blink_template.copy_(torch.as_tensor(np.mean(rises, axis=0), dtype=torch.float32))
        levels = np.concatenate(levels)
        self.fixation_mean.copy_(torch.as_tensor(levels.mean(axis=0), dtype=torch.float32))
        self.fixation_std.copy_(torch.as_tensor(np.maximum(levels.std(axis=0), 1e-3), dtype=torch.float32))
        for kind, r in REACTIONS.items() if self.reactions else ():
            found = np.concatenate([_rises(np.asarray(m, np.float64), reaction_onsets(m, fps, r), r)
                                    for m in motions])
            if not len(found):
                continue
            x = found.reshape(len(found), -1)
            basis = np.zeros((BASIS_SIZE, x.shape[1]))
            components = np.linalg.svd(x, full_matrices=False)[2][:BASIS_SIZE]
            basis[:len(components)] = components
            bank = x[np.linspace(0, len(x) - 1, BANK_SIZE).round().astype(int)] @ basis.T
            getattr(self, f"{EVENT_TYPES[kind]}_basis").copy_(torch.as_tensor(basis.reshape(BASIS_SIZE, r.frames, -1)))
            getattr(self, f"{EVENT_TYPES[kind]}_bank").copy_(torch.as_tensor(bank))

    def decompose(self, motion: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
        """(motion T x d_m without its events, onsets T x event_count as 0/1): blink templates, fixations
        and, with `reactions`, each reaction's projection on its basis taken out."""
        original = np.asarray(motion, np.float64)
        m = original.copy()
        x = m[:, :EXPRESSION_DIM]  # a view: the blink and gaze parts are taken out of m in place
        onsets = np.zeros((len(m), event_count(self.reactions)), np.float32)
        template = self.blink_template.double().numpy()
        for o in blink_onsets(x, fps):
            onsets[o, BLINK] = 1.0
            end = min(len(x), o + TEMPLATE_FRAMES)
            x[o:end, BLINK_CHANNELS] -= template[:end - o]
        expression = original[:, :EXPRESSION_DIM]
        shifts = gaze_shifts(expression)
        onsets[shifts, GAZE] = 1.0
        x -= gaze_blendshapes(fixation_course(fixations(expression, shifts), shifts, len(x)))
        for kind, r in REACTIONS.items() if self.reactions else ():
            basis, cols = self.basis(kind), list(r.columns)
            for o in reaction_onsets(original, fps, r):
                onsets[o, kind] = 1.0
                if o == 0:
                    continue
                end = min(len(m), o + r.frames)
                rise = original[o:end, cols] - original[o - 1, cols]
                m[o:end, cols] -= np.tensordot(_coefficients(rise, basis), basis[:, :end - o], axes=1)
        return m, onsets


class EventSampler:
    """Draws events window after window from hazards and renders them: the same seed gives the same events,
    whether the windows come one at a time (streaming) or all at once."""

    def __init__(self, stats: EventStatistics, seed: int, motion_dim: int = EXPRESSION_DIM + 3):
        self.template = stats.blink_template.double().numpy()
        self.mean, self.std = stats.fixation_mean.double().numpy(), stats.fixation_std.double().numpy()
        self.reactions = {kind: (r, stats.basis(kind), stats.bank(kind))
                          for kind, r in REACTIONS.items()} if stats.reactions else {}
        self.motion_dim = motion_dim
        self.uniform = np.random.default_rng([int(seed), 1])
        self.normal = np.random.default_rng([int(seed), 2])
        self.draw = np.random.default_rng([int(seed), 3])
        self.frame = 0
        n = event_count(stats.reactions)
        self.last = [-10**9] * n  # onset frame of the last event of each type
        self.refractory = [TEMPLATE_FRAMES, MIN_FIXATION_FRAMES, *(r.gap_frames for r in REACTIONS.values())][:n]
        self.past = np.zeros((max(self.refractory) - 1, n))  # start probabilities of the frames before
        self.blink_tail = np.zeros((0, len(BLINK_CHANNELS)))  # template frames still to add
        self.reaction_tail = np.zeros((0, motion_dim))  # reaction frames still to add (motion columns)
        self.gaze = np.zeros(2)  # the current fixation
        self.ramp_from, self.ramp_left = np.zeros(2), 0

    def __call__(self, hazard_logits: np.ndarray) -> np.ndarray:
        """Event contributions (T x d_m, data units) for the next T frames, from their start-probability
        logits T x event_count."""
        p = np.concatenate([self.past, 1.0 / (1.0 + np.exp(-np.asarray(hazard_logits, np.float64)))])
        lead = len(self.past)
        t = len(p) - lead
        before = np.array([[p[lead + k - r + 1:lead + k, e].sum() for e, r in enumerate(self.refractory)]
                           for k in range(t)]).reshape(t, len(self.refractory))
        hazards = p[lead:] / np.maximum(1.0 - before, p[lead:])  # given no start in the R - 1 frames before
        self.past = p[len(p) - lead:]
        u = self.uniform.random(hazards.shape)
        blink = np.zeros((t, len(BLINK_CHANNELS)))
        angles = np.zeros((t, 2))
        out = np.zeros((t, self.motion_dim))
        for k in range(t):
            f = self.frame + k
            if u[k, BLINK] < hazards[k, BLINK] and f - self.last[BLINK] >= self.refractory[BLINK]:
                self.last[BLINK] = f
                self.blink_tail = self.template.copy()
            if len(self.blink_tail):
                blink[k], self.blink_tail = self.blink_tail[0], self.blink_tail[1:]
            if u[k, GAZE] < hazards[k, GAZE] and f - self.last[GAZE] >= self.refractory[GAZE]:
                self.last[GAZE] = f
                self.ramp_from, self.ramp_left = self.current(), RAMP_FRAMES
                self.gaze = np.clip(self.normal.normal(self.mean, self.std), -0.5, 0.5)
            angles[k] = self.current()
            self.ramp_left = max(0, self.ramp_left - 1)
            for kind, (r, basis, bank) in self.reactions.items():
                if u[k, kind] < hazards[k, kind] and f - self.last[kind] >= self.refractory[kind]:
                    self.last[kind] = f
                    self.add_reaction(r.columns, np.tensordot(bank[self.draw.integers(len(bank))], basis, axes=1))
            if len(self.reaction_tail):
                out[k], self.reaction_tail = self.reaction_tail[0], self.reaction_tail[1:]
        self.frame += t
        out[:, :EXPRESSION_DIM] += gaze_blendshapes(angles)
        out[:, BLINK_CHANNELS] += blink
        return out

    def add_reaction(self, columns: tuple[int, ...], course: np.ndarray) -> None:
        """Add a reaction's course (frames x columns) from the current frame on to what is still to come."""
        if len(course) > len(self.reaction_tail):
            self.reaction_tail = np.concatenate(
                [self.reaction_tail, np.zeros((len(course) - len(self.reaction_tail), self.motion_dim))])
        self.reaction_tail[:len(course), list(columns)] += course

    def current(self) -> np.ndarray:
        """The gaze angles now: on the ramp to the fixation, or at it."""
        if self.ramp_left <= 0:
            return self.gaze
        share = (RAMP_FRAMES - self.ramp_left + 1) / RAMP_FRAMES
        return self.ramp_from + (self.gaze - self.ramp_from) * share
