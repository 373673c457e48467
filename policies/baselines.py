"""Our four baseline listener policies (stand-ins of ours, not the paper's baselines): mean listener,
nearest-neighbour retrieval by audio, speaker mirror, and a deterministic GRU sequence regressor.

Each is fitted on training clips, generates one clip at a time from its speaker features (and, for
the mirror, the speaker's motion) seeded with the clip's first ground-truth listener frame, and is
saved to / loaded from one `.npz` file. None reads the listener's ground truth beyond that seed frame.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from realm_sim.atomic import atomic_path
from realm_sim.errors import InputError
from realm_sim.motion import FaceMotion

BASELINE_LABELS = {
    "mean_listener": "mean listener (ours)",
    "nearest_neighbour": "nearest-neighbour retrieval (ours)",
    "speaker_mirror": "speaker mirror (ours)",
    "sequence_regressor": "GRU sequence regressor (ours)",
}


def _motion_array(m: FaceMotion) -> np.ndarray:
    return np.hstack([np.asarray(m.expression, np.float64), np.asarray(m.pose, np.float64)])


def _to_motion(frames: np.ndarray, like: FaceMotion) -> FaceMotion:
    d_x = like.expression.shape[1]
    return FaceMotion(frames[:, :d_x].copy(), frames[:, d_x:].copy(), like.fps, tuple(like.names))


def _check_clips(clips) -> list:
    clips = list(clips)
    if not clips:
        raise InputError("no training clips to fit a baseline on")
    return clips


class Baseline:
    """Common fit / generate / save / load of the baselines; subclasses hold their fitted state in arrays."""

    kind = ""

    def __init__(self, **config):
        self.config = config
        self.state: dict[str, np.ndarray] = {}

    @property
    def label(self) -> str:
        return BASELINE_LABELS[self.kind]

    def fit(self, clips, seed: int = 0) -> "Baseline":
        clips = _check_clips(clips)
        frames = np.concatenate([_motion_array(c.listener_motion) for c in clips])
        self.state["envelope_min"], self.state["envelope_max"] = frames.min(axis=0), frames.max(axis=0)
        self.state["dims"] = np.array([clips[0].listener_motion.expression.shape[1],
                                       clips[0].listener_motion.pose.shape[1]])
        self._fit(clips, frames, seed)
        return self

    def _fit(self, clips, frames: np.ndarray, seed: int) -> None:
        raise NotImplementedError

    def generate(self, clip, seed: int = 0) -> FaceMotion:
        """Listener motion for one clip (T frames, T from its speaker features), first frame = the seed frame."""
        if not self.state:
            raise InputError(f"{self.kind}: not fitted")
        history = _motion_array(clip.listener_motion)[:1]
        frames = self._generate(clip, history, seed)
        frames[0] = history[0]
        return _to_motion(frames, clip.listener_motion)

    def _generate(self, clip, history: np.ndarray, seed: int) -> np.ndarray:
        raise NotImplementedError

    def save(self, path: str | os.PathLike) -> None:
        arrays = {f"state.{k}": v for k, v in self.state.items()}
        meta = json.dumps({"kind": self.kind, "config": self.config})
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, meta=np.array(meta), **arrays)

    @staticmethod
    def load(path: str | os.PathLike) -> "Baseline":
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                state = {k[len("state."):]: data[k] for k in data.files if k.startswith("state.")}
        except FileNotFoundError:
            raise InputError(f"{path}: file not found") from None
        except Exception as err:
            raise InputError(f"{path}: not a baseline checkpoint ({err})") from None
        if meta.get("kind") not in BASELINES:
            raise InputError(f"{path}: unknown baseline kind {meta.get('kind')!r}")
        policy = BASELINES[meta["kind"]](**meta["config"])
        policy.state = state
        return policy


class MeanListener(Baseline):
    """The mean training listener frame, every frame."""

    kind = "mean_listener"

    def _fit(self, clips, frames, seed):
        self.state["mean"] = frames.mean(axis=0)

    def _generate(self, clip, history, seed):
        return np.repeat(self.state["mean"][None], len(clip.speaker_features), axis=0)


def _segment_descriptor(features: np.ndarray, parts: int) -> np.ndarray:
    """Mean normalised audio feature over `parts` equal sub-blocks of a segment, flattened."""
    return np.concatenate([p.mean(axis=0) for p in np.array_split(features, parts)])


class NearestNeighbour(Baseline):
    """Per segment of the speaker's audio, the listener motion of the closest training segment (by audio)."""

    kind = "nearest_neighbour"

    def __init__(self, segment_frames: int = 32, stride_frames: int = 8, parts: int = 4):
        super().__init__(segment_frames=segment_frames, stride_frames=stride_frames, parts=parts)

    def _fit(self, clips, frames, seed):
        seg, stride, parts = self.config["segment_frames"], self.config["stride_frames"], self.config["parts"]
        audio = np.concatenate([c.speaker_features for c in clips])
        self.state["audio_mean"], self.state["audio_std"] = audio.mean(axis=0), audio.std(axis=0) + 1e-6
        keys, motions = [], []
        for c in clips:
            a = (c.speaker_features - self.state["audio_mean"]) / self.state["audio_std"]
            m = _motion_array(c.listener_motion)
            for start in range(0, len(a) - seg + 1, stride):
                keys.append(_segment_descriptor(a[start:start + seg], parts))
                motions.append(m[start:start + seg])
        if not keys:
            raise InputError(f"{self.kind}: every training clip is shorter than a segment ({seg} frames)")
        self.state["keys"], self.state["motions"] = np.array(keys), np.array(motions)

    def _generate(self, clip, history, seed):
        seg, parts = self.config["segment_frames"], self.config["parts"]
        a = (clip.speaker_features - self.state["audio_mean"]) / self.state["audio_std"]
        keys = self.state["keys"]
        out = []
        for start in range(0, len(a), seg):
            chunk = a[start:start + seg]
            query = _segment_descriptor(chunk, min(parts, len(chunk)))
            if len(query) != keys.shape[1]:  # a final chunk shorter than `parts` frames: repeat it
                query = np.tile(chunk.mean(axis=0), parts)
            best = int(np.argmin(((keys - query) ** 2).sum(axis=1)))
            out.append(self.state["motions"][best][:len(chunk)])
        return np.concatenate(out).copy()


class SpeakerMirror(Baseline):
    """The speaker's own motion, delayed by d frames (d fitted on training clips by L1; seed frame before d)."""

    kind = "speaker_mirror"

    def __init__(self, max_delay_frames: int = 30):
        super().__init__(max_delay_frames=max_delay_frames)

    @staticmethod
    def _mirror(speaker: np.ndarray, history: np.ndarray, delay: int) -> np.ndarray:
        return np.concatenate([np.repeat(history[:1], min(delay, len(speaker)), axis=0), speaker[:len(speaker) - delay]])

    def _fit(self, clips, frames, seed):
        errors = []
        for d in range(self.config["max_delay_frames"] + 1):
            total, count = 0.0, 0
            for c in clips:
                gt = _motion_array(c.listener_motion)
                pred = self._mirror(_motion_array(c.speaker_motion), gt[:1], d)
                total += float(np.abs(pred - gt).sum())
                count += gt.size
            errors.append(total / count)
        self.state["delay_frames"] = np.array(int(np.argmin(errors)))
        self.state["train_l1_by_delay"] = np.array(errors)

    def _generate(self, clip, history, seed):
        speaker = _motion_array(clip.speaker_motion)
        if len(speaker) != len(clip.speaker_features):
            raise InputError(f"{clip.clip_id}: speaker motion has {len(speaker)} frames, "
                             f"speaker features {len(clip.speaker_features)}")
        return self._mirror(speaker, history, int(self.state["delay_frames"]))


@contextlib.contextmanager
def _one_thread():
    """Run torch on one thread (on this shared 2-core machine, 2 threads made a small GRU ~80x slower)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


class _GRURegressor(nn.Module):
    """GRU over normalised audio, initial state from the seed frame, output = seed frame + per-frame offset."""

    def __init__(self, audio_dim: int, motion_dim: int, hidden: int, layers: int):
        super().__init__()
        self.layers, self.hidden = layers, hidden
        self.init = nn.Linear(motion_dim, layers * hidden)
        self.gru = nn.GRU(audio_dim, hidden, num_layers=layers, batch_first=True)
        self.head = nn.Linear(hidden, motion_dim)

    def forward(self, audio: torch.Tensor, seed_frame: torch.Tensor) -> torch.Tensor:
        h0 = torch.tanh(self.init(seed_frame)).view(-1, self.layers, self.hidden).transpose(0, 1).contiguous()
        y, _ = self.gru(audio, h0)
        return seed_frame[:, None, :] + self.head(y)


@dataclass
class RegressorConfig:
    hidden: int = 128
    layers: int = 2
    window_frames: int = 128
    stride_frames: int = 32
    epochs: int = 20
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 1e-4
    velocity_weight: float = 1.0
    max_windows: int | None = None  # cap on training windows per epoch (random subset), None = all
    extra: dict = field(default_factory=dict)


class SequenceRegressor(Baseline):
    """Deterministic GRU regressor on audio and the history frame: L1 + velocity loss, no refinement, no delay prior."""

    kind = "sequence_regressor"

    def __init__(self, **config):
        super().__init__(**asdict(RegressorConfig(**config)))
        self._net: _GRURegressor | None = None

    def _build(self, audio_dim: int, motion_dim: int) -> _GRURegressor:
        return _GRURegressor(audio_dim, motion_dim, self.config["hidden"], self.config["layers"])

    def _fit(self, clips, frames, seed):
        with _one_thread():
            self._train(clips, frames, seed)

    def _train(self, clips, frames, seed):
        cfg = RegressorConfig(**self.config)
        torch.manual_seed(seed)
        rng = np.random.default_rng(seed)
        audio = np.concatenate([c.speaker_features for c in clips])
        self.state.update(audio_mean=audio.mean(0), audio_std=audio.std(0) + 1e-6,
                          motion_mean=frames.mean(0), motion_std=frames.std(0) + 1e-6)
        windows_a, windows_m = [], []
        for c in clips:
            a, m = self._norm_audio(c.speaker_features), self._norm_motion(_motion_array(c.listener_motion))
            length = min(cfg.window_frames, len(a))
            for start in range(0, max(len(a) - length, 0) + 1, cfg.stride_frames):
                windows_a.append(a[start:start + length])
                windows_m.append(m[start:start + length])
        length = min(len(w) for w in windows_a)
        xa = torch.tensor(np.array([w[:length] for w in windows_a]), dtype=torch.float32)
        xm = torch.tensor(np.array([w[:length] for w in windows_m]), dtype=torch.float32)
        net = self._build(xa.shape[-1], xm.shape[-1])
        opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, betas=(0.9, 0.999), weight_decay=cfg.weight_decay)
        per_epoch = len(xa) if cfg.max_windows is None else min(len(xa), cfg.max_windows)
        steps = cfg.epochs * math.ceil(per_epoch / cfg.batch_size)
        warmup = max(1, steps // 10)
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: min(1.0, (s + 1) / warmup) * 0.5 *
                                                  (1 + math.cos(math.pi * min(1.0, s / steps))))
        losses = []
        net.train()
        for _ in range(cfg.epochs):
            order = rng.permutation(len(xa))[:per_epoch]
            total = 0.0
            for i in range(0, per_epoch, cfg.batch_size):
                idx = torch.as_tensor(order[i:i + cfg.batch_size])
                a, m = xa[idx], xm[idx]
                pred = net(a, m[:, 0])
                loss = (pred - m).abs().mean() + cfg.velocity_weight * \
                    ((pred.diff(dim=1) - m.diff(dim=1)) ** 2).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
                sched.step()
                total += float(loss.detach()) * len(idx)
            losses.append(total / per_epoch)
        self.state["train_loss"] = np.array(losses)
        self._net = net.eval()
        for k, v in net.state_dict().items():
            self.state[f"net.{k}"] = v.detach().cpu().numpy()

    def _norm_audio(self, a):
        return (np.asarray(a, np.float64) - self.state["audio_mean"]) / self.state["audio_std"]

    def _norm_motion(self, m):
        return (m - self.state["motion_mean"]) / self.state["motion_std"]

    def _network(self) -> _GRURegressor:
        if self._net is None:
            weights = {k[len("net."):]: torch.tensor(v) for k, v in self.state.items() if k.startswith("net.")}
            net = self._build(len(self.state["audio_mean"]), len(self.state["motion_mean"]))
            net.load_state_dict(weights)
            self._net = net.eval()
        return self._net

    def _generate(self, clip, history, seed):
        a = torch.tensor(self._norm_audio(clip.speaker_features), dtype=torch.float32)[None]
        h = torch.tensor(self._norm_motion(history[:1]), dtype=torch.float32)
        with torch.no_grad(), _one_thread():
            y = self._network()(a, h)[0].numpy().astype(np.float64)
        frames = y * self.state["motion_std"] + self.state["motion_mean"]
        return np.clip(frames, self.state["envelope_min"], self.state["envelope_max"])


BASELINES: dict[str, type[Baseline]] = {cls.kind: cls for cls in
                                        (MeanListener, NearestNeighbour, SpeakerMirror, SequenceRegressor)}


def make_baseline(kind: str, **config) -> Baseline:
    """A new, unfitted baseline of `kind` (one of BASELINES)."""
    if kind not in BASELINES:
        raise InputError(f"unknown baseline {kind!r}; choose one of {', '.join(BASELINES)}")
    return BASELINES[kind](**config)
