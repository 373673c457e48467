"""Our four baseline listener policies (stand-ins of ours, not the paper's baselines): mean listener,
nearest-neighbour retrieval by audio, speaker mirror, and a deterministic GRU sequence regressor.

Each implements policies.base.Policy (registered by name, so `realm-sim generate` runs it like REALM):
fitted on the training clips, it generates a clip from its speaker features (the mirror: the speaker's
motion) and the listener history, and is saved to one torch file read with weights_only=True. Like
REALM, a fitted baseline has `fps` and `preset`: those of the data it was fitted on. None sees the
listener's ground truth beyond the history it is given.
"""

from __future__ import annotations

import contextlib
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from policies import register_policy
from policies.base import Policy
from policies.realm.model import PRESET_DIMS
from realm_sim.atomic import atomic_path
from realm_sim.errors import InputError
from realm_sim.motion import FaceMotion

BASELINE_LABELS = {  # how tables name them: ours, never the paper's baseline names
    "mean_listener": "mean listener (ours)",
    "nearest_neighbour": "nearest-neighbour retrieval (ours)",
    "speaker_mirror": "speaker mirror (ours)",
    "sequence_regressor": "GRU sequence regressor (ours)",
}


def _motion_array(m: FaceMotion) -> np.ndarray:
    return np.hstack([np.asarray(m.expression, np.float64), np.asarray(m.pose, np.float64)])


def _training_clips(dataset) -> list:
    """`dataset.clips("train")` of a ListenerDataset, or a list of clips as given."""
    clips = list(dataset.clips("train") if hasattr(dataset, "clips") else dataset)
    if not clips:
        raise InputError("no training clips to fit a baseline on")
    return clips


def _preset_of(audio_dim: int, expression_dim: int, pose_dim: int, what: str) -> str:
    """The preset whose (audio, expression, pose) dimensions these are; InputError naming `what` otherwise."""
    for preset, dims in PRESET_DIMS.items():
        if dims == (audio_dim, expression_dim, pose_dim):
            return preset
    raise InputError(f"{what}: audio {audio_dim}, expression {expression_dim} and pose {pose_dim} dimensions "
                     f"are no preset's ({', '.join(PRESET_DIMS)})")


class Baseline(Policy):
    """Common fit / generate / save / load of our baselines; subclasses keep their fitted state in arrays.

    `generate` follows policies.base.Policy; the speaker mirror also needs `speaker_motion` (the
    batch path passes the clip's). The history's last frame is the listener's state before the clip
    (the neutral face when there is none).
    """

    defaults: dict = {}
    needs_speaker_motion = False  # the batch generate path passes `speaker_motion` when True

    def __init__(self, **config):
        unknown = sorted(set(config) - set(self.defaults))
        if unknown:
            raise InputError(f"{self.name}: unknown settings {', '.join(unknown)}")
        self.config = {**self.defaults, **config}
        self.state: dict[str, np.ndarray] = {}
        self.meta: dict = {}

    @property
    def label(self) -> str:
        return BASELINE_LABELS[self.name]

    @property
    def fps(self) -> float:
        """The frame rate of the training data, the only one it generates at."""
        return float(self._fitted()["fps"])

    @property
    def preset(self) -> str:
        """The preset of the training data ("robot", "vico", "l2l")."""
        return self._fitted()["preset"]

    def _fitted(self) -> dict:
        if not self.meta:
            raise InputError(f"{self.name}: not fitted")
        return self.meta

    def fit(self, dataset, seed: int = 0) -> "Baseline":
        clips = _training_clips(dataset)
        first = clips[0].listener_motion
        frames = np.concatenate([_motion_array(c.listener_motion) for c in clips])
        self.state["envelope_min"], self.state["envelope_max"] = frames.min(axis=0), frames.max(axis=0)
        dims = (int(clips[0].speaker_features.shape[1]), int(first.expression.shape[1]), int(first.pose.shape[1]))
        preset = getattr(dataset, "preset", None) or _preset_of(*dims, "training clips")
        self.meta = {"names": list(first.names), "expression_dim": dims[1], "pose_dim": dims[2],
                     "fps": float(first.fps), "audio_dim": dims[0], "preset": preset, "seed": int(seed)}
        self._fit(clips, frames, seed)
        return self

    def _fit(self, clips, frames: np.ndarray, seed: int) -> None:
        raise NotImplementedError

    def generate(self, speaker_features: np.ndarray, fps: float | None = None, history: FaceMotion | None = None,
                 seed: int = 0, speaker_motion: FaceMotion | None = None) -> FaceMotion:
        """T listener frames (T = rows of speaker_features) at the training frame rate."""
        m = self._fitted()
        a = np.asarray(speaker_features, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != m["audio_dim"] or len(a) == 0:
            raise InputError(f"{self.name}: speaker features must be T x {m['audio_dim']}, got {a.shape}")
        if fps is not None and abs(float(fps) - m["fps"]) > 1e-6:
            raise InputError(f"{self.name}: trained at {m['fps']} fps, the features are at {fps} fps")
        d = m["expression_dim"] + m["pose_dim"]
        if history is None:
            last = np.zeros((1, d))
        else:
            last = _motion_array(history)[-1:]
            if last.shape[1] != d:
                raise InputError(f"history: {last.shape[1]} motion dimensions, the baseline has {d}")
        frames = self._generate(a, last, seed, speaker_motion)
        return FaceMotion(frames[:, :m["expression_dim"]].copy(), frames[:, m["expression_dim"]:].copy(),
                          m["fps"], tuple(m["names"]))

    def _generate(self, audio: np.ndarray, last: np.ndarray, seed: int,
                  speaker_motion: FaceMotion | None) -> np.ndarray:
        raise NotImplementedError

    def save(self, path: str | os.PathLike) -> None:
        payload = {"policy": self.name, "config": self.config, "meta": self.meta,
                   "state": {k: torch.from_numpy(np.asarray(v).copy()) for k, v in self.state.items()}}
        with atomic_path(path) as tmp:
            torch.save(payload, tmp)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Baseline":
        path = Path(path)
        try:
            data = torch.load(path, map_location="cpu", weights_only=True)
        except FileNotFoundError:
            raise InputError(f"{path}: file not found") from None
        except Exception as err:
            raise InputError(f"{path}: not a baseline checkpoint ({type(err).__name__})") from None
        kind = data.get("policy") if isinstance(data, dict) else None
        if kind not in BASELINES:
            raise InputError(f"{path}: not one of our baselines (policy {kind!r})")
        policy = BASELINES[kind](**data["config"])
        meta = data["meta"]
        if "preset" not in meta:  # saved before baselines kept their preset: the one of its dimensions
            meta["preset"] = _preset_of(meta["audio_dim"], meta["expression_dim"], meta["pose_dim"], str(path))
        policy.meta = meta
        policy.state = {k: v.numpy() for k, v in data["state"].items()}
        return policy


@register_policy("mean_listener")
class MeanListener(Baseline):
    """The mean training listener frame, every frame."""

    def _fit(self, clips, frames, seed):
        self.state["mean"] = frames.mean(axis=0)

    def _generate(self, audio, last, seed, speaker_motion):
        return np.repeat(self.state["mean"][None], len(audio), axis=0)


def _segment_descriptor(features: np.ndarray, parts: int) -> np.ndarray:
    """Mean normalised audio feature over `parts` equal sub-blocks of a segment, flattened."""
    return np.concatenate([p.mean(axis=0) for p in np.array_split(features, parts)])


@register_policy("nearest_neighbour")
class NearestNeighbour(Baseline):
    """Per segment of the speaker's audio, the listener motion of the closest training segment (by audio)."""

    defaults = {"segment_frames": 32, "stride_frames": 8, "parts": 4}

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
            raise InputError(f"{self.name}: every training clip is shorter than a segment ({seg} frames)")
        self.state["keys"], self.state["motions"] = np.array(keys), np.array(motions)

    def _generate(self, audio, last, seed, speaker_motion):
        seg, parts = self.config["segment_frames"], self.config["parts"]
        a = (audio - self.state["audio_mean"]) / self.state["audio_std"]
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


@register_policy("speaker_mirror")
class SpeakerMirror(Baseline):
    """The speaker's own motion, delayed by d frames (d fitted on training clips by L1; history before d)."""

    defaults = {"max_delay_frames": 30}
    needs_speaker_motion = True

    @staticmethod
    def _mirror(speaker: np.ndarray, last: np.ndarray, delay: int) -> np.ndarray:
        return np.concatenate([np.repeat(last[-1:], min(delay, len(speaker)), axis=0), speaker[:len(speaker) - delay]])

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

    def _generate(self, audio, last, seed, speaker_motion):
        if speaker_motion is None:
            raise InputError(f"{self.name}: needs the speaker's motion (speaker_motion)")
        speaker = _motion_array(speaker_motion)
        if speaker.shape != (len(audio), last.shape[1]):
            raise InputError(f"{self.name}: speaker motion is {speaker.shape}, "
                             f"expected ({len(audio)}, {last.shape[1]})")
        return self._mirror(speaker, last, int(self.state["delay_frames"]))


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


LOSSES = {"l1": lambda e: e.abs().mean(), "mse": lambda e: e.pow(2).mean()}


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
    loss: str = "l1"  # per-frame loss: "l1" (fits the conditional median) or "mse" (the conditional mean)
    max_windows: int | None = None  # cap on training windows per epoch (random subset), None = all


@register_policy("sequence_regressor")
class SequenceRegressor(Baseline):
    """Deterministic GRU regressor on audio and the history frame: L1 (or MSE) + velocity loss, no refinement, no
    delay prior."""

    defaults = asdict(RegressorConfig())

    def __init__(self, **config):
        super().__init__(**config)
        if self.config["loss"] not in LOSSES:
            raise InputError(f"{self.name}: loss must be one of {', '.join(LOSSES)}, got {self.config['loss']!r}")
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
                loss = LOSSES[cfg.loss](pred - m) + cfg.velocity_weight * \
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

    def _generate(self, audio, last, seed, speaker_motion):
        a = torch.tensor(self._norm_audio(audio), dtype=torch.float32)[None]
        h = torch.tensor(self._norm_motion(last[-1:]), dtype=torch.float32)
        with torch.no_grad(), _one_thread():
            y = self._network()(a, h)[0].numpy().astype(np.float64)
        frames = y * self.state["motion_std"] + self.state["motion_mean"]
        return np.clip(frames, self.state["envelope_min"], self.state["envelope_max"])


BASELINES: dict[str, type[Baseline]] = {cls.name: cls for cls in
                                        (MeanListener, NearestNeighbour, SpeakerMirror, SequenceRegressor)}


def make_baseline(name: str, **config) -> Baseline:
    """A new, unfitted baseline `name` (one of BASELINES) with settings overriding its defaults."""
    if name not in BASELINES:
        raise InputError(f"unknown baseline {name!r}; choose one of {', '.join(BASELINES)}")
    return BASELINES[name](**config)
