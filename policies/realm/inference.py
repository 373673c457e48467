"""REALM inference: window-by-window rollout on a whole clip, and a streaming generator.

Rollout: the clip's T frames are cut into windows of W; window k is generated from the speaker
features of frames (k-P)W .. kW+W-1 (P = `speaker_context_windows`; before the clip, its first frame
repeated) and the W coarse frames before it (its own previous output; for the first window, the
given history, its last frame repeated when shorter than W, or the neutral face). The coarse
trajectory is what feeds back (the coarse pathway is trained on exactly that in stage I); the
refinement adds each window's stochastic expression residual and never feeds back. The noise of
window k is the k-th draw of a generator seeded with `seed`, and with the event sampler blinks, gaze
shifts and nods are drawn frame after frame from the decoder's hazards by an `events.EventSampler`
seeded with `seed` too, so the same seed gives the same output in batch and in streaming mode. A tail
shorter than W is generated from features padded with the last frame and cut; a clip shorter than one
window is refused.
"""

from __future__ import annotations

import os
from fractions import Fraction

import numpy as np
import torch

from policies import register_policy
from policies.base import Policy
from policies.realm.checkpoint import (
    Normalization,
    generator_payload,
    load_generator,
    save_checkpoint,
)
from policies.realm.events import EventSampler
from policies.realm.model import RealmGenerator
from realm_sim import constants
from realm_sim.errors import InputError
from realm_sim.motion import FaceMotion

DEFAULT_CHECKPOINT = constants.ASSETS_DIR / "realm_robot.pt"


def window_noise(model: RealmGenerator, windows: int, seed: int) -> torch.Tensor | None:
    """eps for `windows` consecutive windows, K x W x C: draw k is window k's noise."""
    if model.refiner is None:
        return None
    gen = torch.Generator().manual_seed(int(seed))
    shape = (model.cfg.window, model.cfg.refine_channels)
    return torch.stack([torch.randn(shape, generator=gen) for _ in range(windows)])


@torch.inference_mode()
def rollout(model: RealmGenerator, audio: torch.Tensor, history: torch.Tensor, noise: torch.Tensor | None):
    """Normalised audio ((P+K)W x F: P windows of context, then K windows) and history (W x d_m) -> motion,
    gate, event-hazard logits and coarse history, batch 1.

    Returns motion K*W x d_m, gate K*W (or None), hazard logits K*W x n_events (or None) and the last W
    coarse frames (the next history).
    """
    motion, gate, hazards, history = model.fast()(audio, history, noise)
    flat = lambda x: None if x is None else x.reshape(-1, *x.shape[2:])  # noqa: E731
    return flat(motion), flat(gate), flat(hazards), history


@register_policy("realm")
class RealmPolicy(Policy):
    """A trained REALM generator with its normalisation, preset and frame rate."""

    def __init__(self, model: RealmGenerator | None = None, norm: Normalization | None = None,
                 preset: str = "robot", fps: float = constants.DEFAULT_FPS, names: list[str] | None = None,
                 source: str = "REALM"):
        self.model, self.norm, self.preset, self.fps = model, norm, preset, float(fps)
        self.names = tuple(names) if names else None
        self.source = source

    @property
    def cfg(self):
        return self.model.cfg

    # -- training / files -------------------------------------------------------------------
    def fit(self, dataset, config: dict | None = None) -> None:
        """Train both stages in this process (see `policies.realm.train`)."""
        from policies.realm.train import TrainConfig, fit_model
        model, norm = fit_model(dataset, TrainConfig.from_dict(config or {}))
        self.model, self.norm = model.eval(), norm
        self.preset, self.fps = dataset.preset, float(dataset.fps)
        self.names = tuple(dataset.clips("train")[0].listener_motion.names)

    def save(self, path: str | os.PathLike) -> None:
        save_checkpoint(path, generator_payload(self.model, self.norm, self.preset, self.fps, list(self.names)))

    @classmethod
    def load(cls, path: str | os.PathLike | None = None) -> "RealmPolicy":
        """Load a checkpoint; with no path, the default robot-preset checkpoint in assets/."""
        path = DEFAULT_CHECKPOINT if path is None else path
        model, norm, data = load_generator(path)
        return cls(model, norm, data["preset"], data["fps"], data["expression_names"], source=str(path))

    def check_preset(self, preset: str, expression_dim: int, pose_dim: int, audio_dim: int | None = None):
        """Refuse data of another preset or other dimensions than this checkpoint's."""
        cfg = self.cfg
        want = (self.preset, cfg.expression_dim, cfg.pose_dim, cfg.audio_dim)
        got = (preset, expression_dim, pose_dim, cfg.audio_dim if audio_dim is None else audio_dim)
        if want != got:
            raise InputError(f"{self.source}: checkpoint is preset {want[0]} (expression {want[1]}, pose {want[2]}, "
                             f"audio {want[3]}) but the data is {got[0]} ({got[1]}, {got[2]}, {got[3]})")

    # -- generation -------------------------------------------------------------------------
    def history_tensor(self, history: FaceMotion | None) -> torch.Tensor:
        """The first window's history, W x d_m normalised: the last W frames, front-padded with the first."""
        cfg = self.cfg
        if history is None:  # neutral face: blendshapes 0, head straight (0 for every coefficient)
            frames = np.zeros((1, cfg.motion_dim))
        else:
            x, r = np.asarray(history.expression, float), np.asarray(history.pose, float)
            if x.ndim != 2 or r.ndim != 2 or x.shape[1] != cfg.expression_dim or r.shape[1] != cfg.pose_dim \
                    or len(x) != len(r) or len(x) == 0:
                raise InputError(f"history: expected T x {cfg.expression_dim} expression and T x {cfg.pose_dim} "
                                 f"pose, got {x.shape} and {r.shape}")
            frames = np.concatenate([x, r], axis=1)[-cfg.window:]
            bad = np.argwhere(~np.isfinite(frames))
            if len(bad):
                raise InputError(f"history: frame {len(x) - len(frames) + bad[0][0]}, column {bad[0][1]} is not finite")
            if self.preset == "robot":  # the contract's ranges: ARKit weights in [0, 1], head angles in rad
                lo = np.r_[np.zeros(cfg.expression_dim), np.full(cfg.pose_dim, -np.pi)]
                hi = np.r_[np.ones(cfg.expression_dim), np.full(cfg.pose_dim, np.pi)]
                bad = np.argwhere((frames < lo - 1e-6) | (frames > hi + 1e-6))  # float32 rounding at the bounds
                if len(bad):
                    t, j = bad[0]
                    raise InputError(f"history: frame {len(x) - len(frames) + t}, column {j} = {frames[t, j]:.6g} "
                                     f"is outside [{lo[j]:.6g}, {hi[j]:.6g}] (blendshapes 0..1, head -pi..pi rad)")
        if history is not None and abs(history.fps - self.fps) > 1e-6:
            raise InputError(f"history: {history.fps} fps but the checkpoint runs at {self.fps} fps")
        frames = np.concatenate([np.repeat(frames[:1], cfg.window - len(frames), axis=0), frames])
        return self.norm.motion(torch.as_tensor(frames, dtype=torch.float32))

    def audio_tensor(self, speaker_features: np.ndarray) -> tuple[torch.Tensor, int]:
        """Normalised features padded to whole windows (K*W x F, the last frame repeated) and the frame count T."""
        cfg = self.cfg
        a = np.asarray(speaker_features, dtype=np.float32)
        if a.ndim != 2 or a.shape[1] != cfg.audio_dim:
            raise InputError(f"speaker features: expected T x {cfg.audio_dim}, got {a.shape}")
        t = a.shape[0]
        if t < cfg.window:
            raise InputError(f"speaker audio: {t} frames ({t / self.fps:.3f} s) is shorter than one window "
                             f"of {cfg.window} frames ({cfg.window / self.fps:.3f} s)")
        if not np.isfinite(a).all():
            bad = np.argwhere(~np.isfinite(a))
            raise InputError(f"speaker features: frame {bad[0][0]}, column {bad[0][1]} is not finite")
        k = -(-t // cfg.window)
        a = np.concatenate([a, np.repeat(a[-1:], k * cfg.window - t, axis=0)])
        return self.norm.audio(torch.from_numpy(a)), t

    def lead(self, audio: torch.Tensor) -> torch.Tensor:
        """Audio (K*W x F) with the P context windows before the first: its first frame repeated."""
        return torch.cat([audio[:1].expand(self.cfg.speaker_context_windows * self.cfg.window, -1), audio])

    def to_motion(self, motion: torch.Tensor, gate: torch.Tensor | None,
                  events: np.ndarray | None = None) -> FaceMotion:
        """Data units, plus the sampled events' contributions (T x d_m, data units) when given; robot
        blendshapes clipped to their defined range [0, 1]."""
        m = self.norm.motion_units(motion).double().numpy()
        if events is not None:
            m = m + events
        d_x = self.cfg.expression_dim
        x, r = m[:, :d_x], m[:, d_x:]
        if self.preset == "robot":
            x = np.clip(x, 0.0, 1.0)
        if not (np.isfinite(x).all() and np.isfinite(r).all()):
            raise InputError(f"{self.source}: the model produced non-finite motion (a damaged checkpoint?)")
        return FaceMotion(x, r, self.fps, names=self.names or tuple(f"exp{i}" for i in range(d_x)),
                          gate=None if gate is None else gate.double().numpy())

    def check_fps(self, fps: float | None) -> None:
        """Refuse features at another frame rate than the checkpoint's (None: not given)."""
        if fps is not None and abs(float(fps) - self.fps) > 1e-6:
            raise InputError(f"{self.source}: checkpoint runs at {self.fps} fps, the features are at {fps} fps")

    def generate(self, speaker_features: np.ndarray, fps: float | None = None, history: FaceMotion | None = None,
                 seed: int = 0) -> FaceMotion:
        self.check_fps(fps)
        audio, t = self.audio_tensor(speaker_features)
        hist = self.history_tensor(history)
        noise = window_noise(self.model, audio.shape[0] // self.cfg.window, seed)
        motion, gate, hazards, _ = rollout(self.model, self.lead(audio), hist, noise)
        events = None if hazards is None else \
            EventSampler(self.model.events, seed, self.cfg.motion_dim)(hazards.numpy())
        return self.to_motion(motion[:t], None if gate is None else gate[:t], None if events is None else events[:t])


    @torch.inference_mode()
    def generate_coarse(self, speaker_features: np.ndarray, fps: float | None = None,
                        history: FaceMotion | None = None) -> FaceMotion:
        """The coarse pathway's output alone (no refinement, no events): what stage I learnt, deterministic."""
        self.check_fps(fps)
        audio, t = self.audio_tensor(speaker_features)
        coarse, gate, _, _ = self.model.coarse(self.lead(audio)[None], self.history_tensor(history)[None])
        return self.to_motion(coarse[0].reshape(-1, self.cfg.motion_dim)[:t],
                              None if gate is None else gate[0].reshape(-1)[:t])


class RealmStream:
    """Streaming generation: `push(samples)` audio chunks, get every frame that the audio now in allows.

    With a causal checkpoint (`RealmConfig.causal`) frame k is produced by the push that completes its
    feature's support (`audio.support_end`: the Hann window of 2 frame periods centred on the frame
    ends half a frame after it), so `latency_s`, the most any frame waits for its audio after its own
    start, is 1.5 frame periods (50 ms at 30 fps). The current window is run over its partial audio,
    padded to W rows with its last feature, and its rows so far are kept: the causal model's rows do
    not depend on the padding, so the frames equal the whole-clip rollout's to float rounding (the
    window's noise is drawn at its first frame, the events frame by frame). A non-causal checkpoint's
    frames need their whole window's audio: its frames come a window at a time, `latency_s` (W + 0.5)
    frame periods.
    """

    def __init__(self, policy: RealmPolicy, sample_rate_hz: int, history: FaceMotion | None = None,
                 seed: int = 0):
        from realm_sim.audio import FEATURE_DIM, support_end
        if policy.cfg.audio_dim != FEATURE_DIM:
            raise InputError(f"{policy.source}: streaming computes log-mel features ({FEATURE_DIM}-d); "
                             f"this checkpoint takes {policy.cfg.audio_dim}-d features")
        self.policy, self.sr = policy, int(sample_rate_hz)
        self.w, self.causal = policy.cfg.window, policy.cfg.causal
        self.history = policy.history_tensor(history)
        self.gen = torch.Generator().manual_seed(int(seed))
        self.events = None if policy.model.events is None else \
            EventSampler(policy.model.events, seed, policy.cfg.motion_dim)
        self.context: torch.Tensor | None = None  # the normalised features of the P windows before the current
        self.rows: list[torch.Tensor] = []  # the current window's normalised features so far
        self.noise: torch.Tensor | None = None  # the current window's eps
        ratio = Fraction(self.sr) / Fraction(policy.fps).limit_denominator(10**6)  # samples per frame
        self.period = ratio.denominator  # frames between sample-aligned frame boundaries
        self.samples_per_period = int(ratio * self.period)
        self.buffer = np.zeros(0, dtype=np.float32)
        self.buffer_frame = 0  # absolute frame index where self.buffer starts (a multiple of period)
        self.received = 0  # samples pushed so far
        self.frames_out = 0
        self._support_end = lambda k: support_end(k, self.sr, policy.fps)  # noqa: E731
        for _ in range(3):  # traced and specialised now (TorchScript profiles its first calls), not at the first frames
            rollout(policy.model, torch.zeros(policy.cfg.context_frames, policy.cfg.audio_dim), self.history,
                    None if policy.model.refiner is None else torch.zeros(1, self.w, policy.cfg.refine_channels))
        last = self.w - 1 if not self.causal else 0  # a non-causal frame waits for its window's last frame
        self.latency_s = max(self._support_end(k + last) / self.sr - k / policy.fps for k in range(self.period))

    def samples_needed(self, frames: int) -> int:
        """Samples to push before the first `frames` frames are all out."""
        if frames <= 0:
            return 0
        last = frames - 1 if self.causal else -(-frames // self.w) * self.w - 1
        return self._support_end(last)

    def _ready(self) -> int:
        """Frames whose features the audio in allows, and that the model may produce (whole windows when
        it is not causal)."""
        k = self.frames_out
        while self._support_end(k) <= self.received:
            k += 1
        return k if self.causal else k // self.w * self.w

    def _features(self, k0: int, k1: int) -> np.ndarray:
        """Features of absolute frames k0..k1-1, identical to those of the whole-clip front end."""
        from realm_sim.audio import audio_features
        return audio_features(self.buffer, self.sr, self.policy.fps, k1 - self.buffer_frame, k0 - self.buffer_frame)

    def _rows(self, k0: int, k1: int) -> FaceMotion:
        """Frames k0..k1-1 of one window: its partial audio padded to W rows, run, its rows k0..k1-1 kept."""
        policy, w = self.policy, self.w
        t0 = k0 // w * w
        feats = self._features(k0, k1)
        self.rows.extend(policy.norm.audio(torch.from_numpy(feats)))
        audio = torch.stack(self.rows + [self.rows[-1]] * (w - len(self.rows)))
        if self.context is None:
            self.context = policy.lead(audio)[:-w]
        if k0 == t0 and policy.model.refiner is not None:
            self.noise = torch.randn((w, policy.cfg.refine_channels), generator=self.gen)[None]
        motion, gate, hazards, coarse = rollout(policy.model, torch.cat([self.context, audio]), self.history,
                                                self.noise)
        i0, i1 = k0 - t0, k1 - t0
        events = None if hazards is None else self.events(hazards[i0:i1].numpy())
        out = policy.to_motion(motion[i0:i1], None if gate is None else gate[i0:i1], events)
        if i1 == w:  # the window is complete: its coarse frames are the next window's history
            self.history = coarse
            self.context = torch.cat([self.context, audio])[w:]
            self.rows = []
        # keep audio from the last sample-aligned boundary at least one frame before the next frame
        keep = max(0, ((k1 - 1) // self.period) * self.period)
        drop = (keep - self.buffer_frame) // self.period * self.samples_per_period
        self.buffer, self.buffer_frame = self.buffer[drop:], keep
        return out

    def push(self, samples: np.ndarray) -> FaceMotion | None:
        """Add audio (mono float samples); return the frames it made ready (None when there are none)."""
        samples = np.asarray(samples, dtype=np.float32).reshape(-1)
        if not np.all(np.isfinite(samples)):
            raise InputError(f"audio chunk: sample {int(np.argmin(np.isfinite(samples)))} is not finite")
        self.buffer = np.concatenate([self.buffer, samples])
        self.received += len(samples)
        ready, parts = self._ready(), []
        while self.frames_out < ready:
            k0 = self.frames_out
            k1 = min(ready, (k0 // self.w + 1) * self.w)
            parts.append(self._rows(k0, k1))
            self.frames_out = k1
        if not parts:
            return None
        g = None if parts[0].gate is None else np.concatenate([m.gate for m in parts])
        return FaceMotion(np.concatenate([m.expression for m in parts]), np.concatenate([m.pose for m in parts]),
                          self.policy.fps, parts[0].names, g)
