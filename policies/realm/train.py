"""REALM training: stage I (coarse: L1 + velocity + boundary), stage II (refinement: L1 + LSGAN), DDP-ready.

Stage I may fit with the squared error instead of L1 and then be fine-tuned with the paper's L1 for
`l1_finetune_epochs` more epochs (a fresh AdamW and schedule at `finetune_lr`) before stage II.

Samples are segments of W history frames followed by K windows of W target frames, cut from the
training clips, with the speaker audio from P windows before the first target window (P =
`speaker_context_windows`); each is rolled out window by window on the model's own coarse output, as
at inference, from the true history, its last frame repeated, or the neutral face. With the event
sampler the targets are the motion without its blinks, gaze fixations and nods (`events.py`), and the
decoder's event hazards are fitted to the events' onsets (binary cross-entropy, `lambda_event`).
Losses are computed in data units with the paper's definitions (sums over dimensions, means over
frames). Under `torchrun --nproc-per-node N` each process trains on its shard (DistributedSampler)
with DDP (gloo on CPU, NCCL on GPU); rank 0 validates and writes files. The RNG is reseeded at every
epoch from (seed, epoch, rank), so a checkpoint written at the end of an epoch (model, optimisers,
schedulers, epoch) resumes bit-exactly.
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, TensorDataset
from torch.utils.data.distributed import DistributedSampler
from tqdm import tqdm

from policies.realm.checkpoint import (
    Normalization,
    generator_payload,
    read_checkpoint,
    save_checkpoint,
)
from policies.realm.model import (
    Discriminator,
    RealmConfig,
    RealmGenerator,
    check_fits_in_memory,
    checked_fields,
)
from realm_sim.atomic import atomic_path, make_parent
from realm_sim.audio import FEATURE_DIM, N_MELS
from realm_sim.errors import InputError
from realm_sim.evaluation import metrics

LOG_COLUMNS = ("epoch", "stage", "lr", "seconds", "train_loss", "train_l1", "train_velocity", "train_boundary",
               "train_event", "train_adversarial", "train_discriminator", "val_l1_exp", "val_l1_pose", "val_fd_dfm_exp",
               "val_var_exp", "gt_var_exp")


@dataclass
class TrainConfig:
    """Training settings; `model` overrides RealmConfig fields (dimensions always come from the data)."""

    model: dict = field(default_factory=dict)
    segment_windows: int = 4  # K windows rolled out per sample, each on the previous one's output
    stride_frames: int = 16  # between segment starts within a clip
    batch_size: int = 32  # global batch (split over processes)
    stage1_epochs: int = 20
    stage1_lr: float = 1e-3
    stage2_epochs: int = 10
    stage2_lr: float = 2e-4
    warmup_fraction: float = 0.1
    weight_decay: float = 1e-4
    reconstruction: str = "l1"  # stage I's fit term: "l1" (the paper's) or "mse" (squared error, the authors' code)
    lambda_reconstruction: float = 1.0
    lambda_pose: float = 1.0  # with reconstruction "mse": the pose block's squared error counts this many times
    l1_finetune_epochs: int = 0  # after stage I, more stage-I epochs with the paper's L1 (weight 1), fresh AdamW
    finetune_lr: float = 2e-4
    lambda_velocity: float = 1.0
    lambda_boundary: float = 5.0
    lambda_adversarial: float = 0.5
    spectral_norm: bool = False  # spectrally normalise the discriminator's convolutions
    seed_history_prob: float = 0.5  # history = its last frame repeated, as at a clip's start
    neutral_history_prob: float = 0.0  # history = the neutral face (blendshapes 0, head straight), as `generate`
    lambda_event: float = 1.0  # weight of the event hazards' binary cross-entropy (event sampler only)
    voice_warp: float = 0.0  # log-mel features: each sample's mel axis stretched by a factor in 1 +- this
    val_fraction: float = 0.1  # of train clips, when the data set has no "val" split
    seed: int = 0

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        return cls(**checked_fields(cls, d, "training config"))

    def __post_init__(self):
        if self.reconstruction not in ("l1", "mse"):
            raise InputError(f"training config: reconstruction must be 'l1' or 'mse', got {self.reconstruction!r}")
        if not isinstance(self.model, dict):
            raise InputError(f"training config: model must be an object of RealmConfig fields, got {self.model!r}")
        if not isinstance(self.spectral_norm, bool):
            raise InputError(f"training config: spectral_norm must be true or false, got {self.spectral_norm!r}")
        for f in fields(self):  # numbers: the right type, and in range
            value, least = getattr(self, f.name), _LEAST.get(f.name)
            if least is None:
                continue
            if isinstance(value, bool) or not isinstance(value, int if f.type == "int" else (int, float)):
                kind = "an integer" if f.type == "int" else "a number"
                raise InputError(f"training config: {f.name} must be {kind}, got {value!r}")
            if not (math.isfinite(value) and value >= least) or (f.name in _FRACTIONS and value > 1):
                bound = f"in [{least}, 1]" if f.name in _FRACTIONS else f">= {least}"
                raise InputError(f"training config: {f.name} must be {bound}, got {value!r}")


_FRACTIONS = ("warmup_fraction", "seed_history_prob", "neutral_history_prob", "val_fraction", "voice_warp")
_LEAST = {"segment_windows": 1, "stride_frames": 1, "batch_size": 1, "stage1_epochs": 0, "stage2_epochs": 0,
          "l1_finetune_epochs": 0, "stage1_lr": 0, "stage2_lr": 0, "finetune_lr": 0, "warmup_fraction": 0,
          "weight_decay": 0, "lambda_reconstruction": 0, "lambda_pose": 0, "lambda_velocity": 0, "lambda_boundary": 0,
          "lambda_adversarial": 0, "seed_history_prob": 0, "neutral_history_prob": 0, "lambda_event": 0,
          "val_fraction": 0, "voice_warp": 0, "seed": 0}


# -- data ------------------------------------------------------------------------------------
def clip_arrays(clip, events=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Speaker features T x F, listener motion T x d_m (without its events when `events` is given) and the
    events' onsets T x n_events (T x 0 without)."""
    m = clip.listener_motion
    motion = np.concatenate([np.asarray(m.expression, np.float64), np.asarray(m.pose, np.float64)], axis=1)
    onsets = np.zeros((len(motion), 0), np.float32)
    if events is not None:
        motion, onsets = events.decompose(motion, m.fps)
    return np.asarray(clip.speaker_features, np.float32), motion.astype(np.float32), onsets


def warp_mel(features: torch.Tensor, factor: torch.Tensor) -> torch.Tensor:
    """Log-mel features B x T x 81 with each sample's 80 bands resampled at band k / factor (linear
    interpolation, the edge bands held): a voice with its formants and harmonics moved up (factor > 1) or
    down on the mel scale, as vocal-tract-length perturbation does. The log energy is kept."""
    bands = torch.arange(N_MELS, device=features.device, dtype=features.dtype)
    source = (bands[None, :] / factor[:, None]).clamp(0, N_MELS - 1)  # B x 80
    low = source.floor().long().clamp(max=N_MELS - 2)
    share = (source - low)[:, None, :]
    index = lambda i: i[:, None, :].expand(-1, features.shape[1], -1)  # noqa: E731
    mel = features[..., :N_MELS]
    warped = mel.gather(2, index(low)) * (1 - share) + mel.gather(2, index(low + 1)) * share
    return torch.cat([warped, features[..., N_MELS:]], dim=-1)


def split_clips(dataset, val_fraction: float):
    """(train clips, validation clips): the data set's "val" split, else a held-out tail of train."""
    train = sorted(dataset.clips("train"), key=lambda c: c.clip_id)
    if "val" in dataset.splits:
        return train, dataset.clips("val")
    n_val = max(1, round(len(train) * val_fraction)) if len(train) > 1 else 0
    return train[:len(train) - n_val], train[len(train) - n_val:]


def fit_normalization(arrays) -> Normalization:
    """Per-feature statistics of (audio, motion, onsets) clip arrays."""
    audio = np.concatenate([a for a, _, _ in arrays]).astype(np.float64)
    motion = np.concatenate([m for _, m, _ in arrays]).astype(np.float64)
    t = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
    return Normalization(t(audio.mean(0)), t(np.maximum(audio.std(0), 1e-3)), t(motion.mean(0)),
                         t(np.maximum(motion.std(0), 1e-3)), t(motion.min(0)), t(motion.max(0)))


def segments(arrays, window: int, k: int, stride: int, context_windows: int = 0):
    """Audio N x (P+K)W x F (P = `context_windows` windows before the first target window, the clip's
    first frame repeated before its start), motion N x (W + K W) x d_m (history then targets) and
    onsets N x K W x n_events of the target frames, from (audio, motion, onsets) clip arrays."""
    length = window * (k + 1)
    lead = context_windows * window
    audio, motion, onsets = [], [], []
    for a, m, o in arrays:
        a = np.concatenate([np.repeat(a[:1], lead, axis=0), a])
        for s in range(0, len(m) - length + 1, stride):
            audio.append(a[s + window:s + length + lead])
            motion.append(m[s:s + length])
            onsets.append(o[s + window:s + length])
    if not audio:
        raise InputError(f"no clip is long enough for a training segment of {length} frames (a window of history "
                         f"and segment_windows = {k} windows of {window}); use longer clips, or lower segment_windows "
                         f"or the model's window in the training config")
    return torch.from_numpy(np.stack(audio)), torch.from_numpy(np.stack(motion)), torch.from_numpy(np.stack(onsets))


def check_clips(clips, cfg: RealmConfig) -> None:
    for clip in clips:
        a, m, _ = clip_arrays(clip)
        if a.shape[1] != cfg.audio_dim or m.shape[1] != cfg.motion_dim or len(a) != len(m):
            raise InputError(f"clip {clip.clip_id}: speaker features {a.shape} / motion {m.shape} do not match "
                             f"the model ({cfg.audio_dim}-d audio, {cfg.motion_dim}-d motion, same T)")
        if not (np.isfinite(a).all() and np.isfinite(m).all()):
            raise InputError(f"clip {clip.clip_id}: non-finite speaker features or motion")


# -- losses ----------------------------------------------------------------------------------
def coarse_losses(pred: torch.Tensor, target: torch.Tensor, last: torch.Tensor, norm: Normalization):
    """Stage I terms in data units: pred, target B x T x d_m; last: the frame before, B x 1 x d_m."""
    rec = (pred - target).abs().sum(-1).mean()
    vel_p = torch.diff(torch.cat([last, pred], 1), dim=1)
    vel_g = torch.diff(torch.cat([last, target], 1), dim=1)
    velocity = (vel_p - vel_g).pow(2).sum(-1).mean()
    below = torch.relu(norm.motion_min - pred).pow(2).sum(-1)
    above = torch.relu(pred - norm.motion_max).pow(2).sum(-1)
    boundary = (below + above).mean()
    return rec, velocity, boundary


def squared_error(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Stage I's alternative fit term in data units: squared error summed over dimensions, mean over frames."""
    return (pred - target).pow(2).sum(-1).mean()


def lr_lambda(total_steps: int, warmup_fraction: float):
    warmup = max(1, int(round(total_steps * warmup_fraction)))

    def f(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        return 0.5 * (1 + math.cos(math.pi * min(1.0, (step - warmup) / max(1, total_steps - warmup))))
    return f


# -- the trainer -----------------------------------------------------------------------------
class Trainer:
    """Holds the model, data, optimisers and the run folder; `run()` trains to the end or `stop_after`."""

    def __init__(self, dataset, config: TrainConfig, out: str | os.PathLike | None = None, resume: bool = False,
                 progress: bool = True, threads: int = 1):
        self.config, self.out, self.progress = config, Path(out) if out else None, progress
        torch.set_num_threads(threads)  # small matrices: one thread per process is fastest (use torchrun for more)
        torch.set_flush_denormal(True)  # Adam's second moments of tiny gradients are otherwise denormal (slow)
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        if self.world > 1 and not dist.is_initialized():
            dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
        self.device = torch.device(f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}" if torch.cuda.is_available()
                                   else "cpu")
        if self.device.type == "cuda":
            torch.cuda.set_device(self.device)
        self.preset, self.fps = dataset.preset, float(dataset.fps)
        train, val = split_clips(dataset, config.val_fraction)
        if not train:
            raise InputError("the data set has no training clips")
        first = clip_arrays(train[0])[:2]
        self.names = list(train[0].listener_motion.names)
        d_x = train[0].listener_motion.expression.shape[1]
        try:
            cfg = RealmConfig.from_dict({**config.model, "audio_dim": first[0].shape[1], "expression_dim": d_x,
                                         "pose_dim": first[1].shape[1] - d_x})
            check_fits_in_memory(cfg, bytes_per_parameter=16)
        except (ValueError, TypeError) as err:
            raise InputError(f"training config, model: {err}") from None
        check_clips(train + list(val), cfg)
        if config.voice_warp > 0 and cfg.audio_dim != FEATURE_DIM:
            raise InputError(f"training config: voice_warp needs log-mel features ({FEATURE_DIM}-d), "
                             f"the data has {cfg.audio_dim}-d speaker features")
        self.cfg = cfg
        self.total = config.stage1_epochs + config.l1_finetune_epochs + (config.stage2_epochs if cfg.refinement else 0)
        torch.manual_seed(config.seed)
        self.model = RealmGenerator(cfg)
        if self.model.events is not None:
            self.model.events.fit([clip_arrays(c)[1] for c in train], self.fps)
        self.model = self.model.to(self.device)
        arrays = [clip_arrays(c, self.model.events) for c in train]
        self.norm = fit_normalization(arrays).to(self.device)
        w, k, p = cfg.window, config.segment_windows, cfg.speaker_context_windows
        audio, motion, onsets = segments(arrays, w, k, config.stride_frames, p)
        self.train_data = TensorDataset(audio, motion, onsets, torch.arange(len(audio)))
        self.val_data = segments([clip_arrays(c, self.model.events) for c in val], w, k, config.stride_frames,
                                 p) if val else None
        self.disc = Discriminator(cfg, config.spectral_norm).to(self.device) if cfg.refinement else None
        self.frozen_coarse: torch.Tensor | None = None  # stage II's coarse expression per segment (`_freeze_coarse`)
        self.epoch, self.phase = 0, 0  # phase: 0 stage I, 1 its L1 fine-tuning, 2 stage II
        self.history: list[dict] = []  # this process's per-epoch rows (what log.csv holds)
        self.opt = self.sched = self.opt_d = self.sched_d = None
        self._new_optimizers()
        if resume:
            self._resume()
        elif self.out is not None and self.rank == 0 and self.out.exists() and any(self.out.iterdir()):
            raise InputError(f"{self.out}: run folder exists and is not empty (pass --resume to continue it)")

    # optimisers ---------------------------------------------------------------------------
    def steps_per_epoch(self) -> int:
        per_rank = math.ceil(len(self.train_data) / self.world)
        return math.ceil(per_rank / max(1, self.config.batch_size // self.world))

    @property
    def stage(self) -> int:
        return 1 if self.phase < 2 else 2

    def _phase_starts(self) -> tuple[int, int]:
        """First epochs of the L1 fine-tuning (phase 1) and of stage II (phase 2); phase 0 is stage I."""
        c = self.config
        return c.stage1_epochs, c.stage1_epochs + c.l1_finetune_epochs

    def _new_optimizers(self) -> None:
        c = self.config
        finetune, stage2 = self._phase_starts()
        self.phase = 0 if self.epoch < finetune else 1 if self.epoch < stage2 else 2
        epochs, lr = [(c.stage1_epochs, c.stage1_lr), (c.l1_finetune_epochs, c.finetune_lr),
                      (c.stage2_epochs, c.stage2_lr)][self.phase]
        total = epochs * self.steps_per_epoch()
        def adamw(params, lr):
            return torch.optim.AdamW(params, lr=lr, betas=(0.9, 0.999), weight_decay=c.weight_decay)
        if self.stage == 1:
            self.opt = adamw(self.model.coarse.parameters(), lr)
            self.opt_d = self.sched_d = None
        else:
            self.opt = adamw(self.model.refiner.parameters(), c.stage2_lr)
            self.opt_d = adamw(self.disc.parameters(), c.stage2_lr)
            self.sched_d = torch.optim.lr_scheduler.LambdaLR(self.opt_d, lr_lambda(total, c.warmup_fraction))
        self.sched = torch.optim.lr_scheduler.LambdaLR(self.opt, lr_lambda(total, c.warmup_fraction))

    # files -------------------------------------------------------------------------------------
    def _state(self) -> dict:
        payload = generator_payload(self.model, self.norm, self.preset, self.fps, self.names)
        payload.update({"epoch": self.epoch, "stage": self.stage, "phase": self.phase,
                        "train_config": asdict(self.config), "optimizer": self.opt.state_dict(),
                        "scheduler": self.sched.state_dict()})
        if self.disc is not None:
            payload["discriminator"] = self.disc.state_dict()
        if self.opt_d is not None:
            payload["optimizer_d"] = self.opt_d.state_dict()
            payload["scheduler_d"] = self.sched_d.state_dict()
        return payload

    def _resume(self) -> None:
        path = self.out / "checkpoint.pt"
        data = read_checkpoint(path)
        if data.get("train_config") != asdict(self.config):
            raise InputError(f"{path}: the run was started with another training config")
        if data.get("config") != self.cfg.to_dict():
            raise InputError(f"{path}: the run's model ({data.get('preset')} preset) does not fit this data set's "
                             f"dimensions or the config's model fields")
        self.model.load_state_dict(data["generator"])
        if self.disc is not None:
            self.disc.load_state_dict(data["discriminator"])
        self.norm = Normalization.from_dict(data["norm"]).to(self.device)
        self.epoch = int(data["epoch"])
        if self.epoch >= self.total:
            return
        self._new_optimizers()
        if self.phase == int(data["phase"]):
            self.opt.load_state_dict(data["optimizer"])
            self.sched.load_state_dict(data["scheduler"])
            if self.opt_d is not None:
                self.opt_d.load_state_dict(data["optimizer_d"])
                self.sched_d.load_state_dict(data["scheduler_d"])

    def _write_config(self) -> None:
        """Create the run folder with its config.json, once."""
        if not (self.out / "config.json").exists():
            make_parent(self.out / "config.json")  # the run folder itself; a failure names it
            with atomic_path(self.out / "config.json") as tmp:
                tmp.write_text(json.dumps({"train": asdict(self.config), "model": self.cfg.to_dict()}, indent=2))

    def _write(self, row: dict) -> None:
        """The epoch's checkpoint and log row; the first one creates the run folder with its config.json, so a
        run that fails before its first epoch ends leaves nothing behind."""
        if self.out is None or self.rank != 0:
            return
        self._write_config()
        save_checkpoint(self.out / "checkpoint.pt", self._state())
        log = self.out / "log.csv"
        rows = []
        if log.exists():  # keep the rows of epochs the checkpoint covers (a resumed run rewrites the rest)
            with open(log, newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(r["epoch"]) < row["epoch"]]
        rows.append({k: row.get(k, "") for k in LOG_COLUMNS})
        tmp = log.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, LOG_COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
        os.replace(tmp, log)

    # one epoch ---------------------------------------------------------------------------------
    def _batch_inputs(self, audio: torch.Tensor, motion: torch.Tensor, train: bool):
        """Normalised audio B x (P+K)W x F and history B x W x d_m, targets and the frame before them in data
        units, and which samples' history is their last frame repeated (B, bool). A share of the histories
        (`neutral_history_prob`) is the neutral face, as `generate` starts without a history."""
        w = self.cfg.window
        audio = audio.to(self.device)
        if train and self.config.voice_warp > 0:
            audio = warp_mel(audio, 1.0 + self.config.voice_warp * (2 * torch.rand(len(audio), device=self.device) - 1))
        audio = self.norm.audio(audio)
        motion = motion.to(self.device)
        history = self.norm.motion(motion[:, :w])
        seeded = torch.full((len(history),), not train, device=self.device)
        if train and self.config.seed_history_prob > 0:
            seeded = torch.rand(len(history), device=self.device) < self.config.seed_history_prob
        # validation rolls out from one frame, as `generate` does from a clip's first frame
        history = torch.where(seeded[:, None, None], history[:, -1:].expand_as(history), history)
        if train and self.config.neutral_history_prob > 0:
            neutral = torch.rand(len(history), device=self.device) < self.config.neutral_history_prob
            history = torch.where(neutral[:, None, None], self.norm.motion(torch.zeros_like(motion[:, :1])), history)
        return audio, history, motion[:, w:], motion[:, w - 1:w], seeded

    @torch.no_grad()
    def _freeze_coarse(self) -> torch.Tensor:
        """Stage II's input, computed once as the coarse pathway is frozen: its expression rolled out on every
        training segment from the full history ([0]) and from the last history frame repeated ([1]),
        2 x N x K x W x d_x on the CPU (smaller than the segments' audio and motion already held)."""
        self.model.coarse.eval()
        audio_all, motion_all, _, _ = self.train_data.tensors
        w, d_x = self.cfg.window, self.cfg.expression_dim
        full, repeated = [], []
        for i in range(0, len(audio_all), 256):
            audio, history, _, _, _ = self._batch_inputs(audio_all[i:i + 256], motion_all[i:i + 256], train=False)
            whole = self.norm.motion(motion_all[i:i + 256, :w].to(self.device))
            full.append(self.model.coarse(audio, whole)[0][..., :d_x].cpu())
            repeated.append(self.model.coarse(audio, history)[0][..., :d_x].cpu())
        return torch.stack([torch.cat(full), torch.cat(repeated)])

    def _epoch(self) -> dict:
        c = self.config
        sampler = DistributedSampler(self.train_data, num_replicas=self.world, rank=self.rank, shuffle=True,
                                     seed=c.seed)
        sampler.set_epoch(self.epoch)
        loader = DataLoader(self.train_data, batch_size=max(1, c.batch_size // self.world), sampler=sampler)
        torch.manual_seed(c.seed * 1_000_003 + self.epoch * 1009 + self.rank)
        ddp = (lambda m: DistributedDataParallel(m)) if self.world > 1 else (lambda m: m)  # noqa: E731
        sums: dict[str, float] = {}
        n = 0
        if self.stage == 1:
            self.model.coarse.train()
            net = ddp(self.model.coarse)
        else:
            if self.frozen_coarse is None:
                self.frozen_coarse = self._freeze_coarse()
            self.model.coarse.eval()
            self.model.refiner.train()
            self.disc.train()
            net, disc = ddp(self.model.refiner), ddp(self.disc)
        bar = tqdm(loader, desc=f"epoch {self.epoch + 1}/{self.total} (stage {self.stage})", leave=False,
                   disable=not self.progress or self.rank != 0)
        for audio, motion, onsets, index in bar:
            audio, history, target, last, seeded = self._batch_inputs(audio, motion, train=True)
            b = audio.shape[0]
            if self.stage == 1:
                loss, terms = self._coarse_loss(net, audio, history, target, last, onsets)
            else:
                loss, terms = self._refinement_loss(net, disc, audio, target, seeded, index)
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
            self.sched.step()
            terms["train_loss"] = loss.item()
            if not math.isfinite(terms["train_loss"]):
                raise InputError(f"epoch {self.epoch + 1}: the training loss is not finite (training diverged; "
                                 f"lower the learning rates)")
            for key, value in terms.items():
                sums[key] = sums.get(key, 0.0) + value * b
            n += b
            bar.set_postfix(loss=f"{loss.item():.4f}")
        return {k: v / max(1, n) for k, v in sums.items()}

    def _coarse_loss(self, net, audio, history, target, last, onsets) -> tuple[torch.Tensor, dict]:
        """Stage I: the reconstruction (squared error x lambda, or the paper's L1), velocity and boundary
        losses, and the event hazards' cross-entropy."""
        c, cfg = self.config, self.cfg
        b = audio.shape[0]
        coarse, _, _, hazards = net(audio, history)
        pred = self.norm.motion_units(coarse.reshape(b, -1, cfg.motion_dim))
        rec, vel, bnd = coarse_losses(pred, target, last, self.norm)
        finetune = self.phase == 1  # the paper's L1 at weight 1
        fit = rec if finetune or c.reconstruction == "l1" else squared_error(pred, target)
        if c.lambda_pose != 1.0 and not finetune and c.reconstruction == "mse":
            fit = fit + (c.lambda_pose - 1.0) * squared_error(pred[..., cfg.expression_dim:],
                                                              target[..., cfg.expression_dim:])
        weight = 1.0 if finetune else c.lambda_reconstruction
        loss = weight * fit + c.lambda_velocity * vel + c.lambda_boundary * bnd
        terms = {"train_l1": rec.item(), "train_velocity": vel.item(), "train_boundary": bnd.item()}
        if hazards is not None:
            event = F.binary_cross_entropy_with_logits(hazards.reshape(b, -1, hazards.shape[-1]),
                                                       onsets.to(self.device))
            loss = loss + c.lambda_event * event
            terms["train_event"] = event.item()
        return loss, terms

    def _refinement_loss(self, net, disc, audio, target, seeded, index) -> tuple[torch.Tensor, dict]:
        """Stage II: one least-squares discriminator step, then the refiner's L1 + adversarial loss."""
        c, cfg = self.config, self.cfg
        b, d_x = audio.shape[0], cfg.expression_dim
        with torch.no_grad():
            coarse = self.frozen_coarse[seeded.long().cpu(), index].to(self.device)
            speaker = self.model.coarse.encode_speaker(audio)[:, :, -cfg.window:].flatten(0, 1)
        w = cfg.window
        noise = torch.randn(b * c.segment_windows, w, cfg.refine_channels, device=self.device)
        delta = net(coarse.reshape(-1, w, d_x), speaker, noise)
        fake = (coarse.reshape(-1, w, d_x) + delta).reshape(b, -1, d_x)  # normalised units
        x_units = fake * self.norm.motion_std[:d_x] + self.norm.motion_mean[:d_x]
        # The discriminator sees data units over one scale for the whole block: per-channel z-scores
        # would magnify the residual of near-constant channels (std at its 1e-3 floor) a thousandfold
        # and hand the discriminator a trivial tell there instead of blinks, gaze and smiles.
        mean, scale = self.norm.motion_mean[:d_x], self.norm.motion_std[:d_x].pow(2).mean().sqrt()
        real = (target[..., :d_x] - mean) / scale
        scores = disc(torch.cat([real, (x_units.detach() - mean) / scale]))
        loss_d = 0.5 * (scores[:b] - 1).pow(2).mean() + 0.5 * scores[b:].pow(2).mean()
        self.opt_d.zero_grad(set_to_none=True)
        loss_d.backward()
        self.opt_d.step()
        self.sched_d.step()
        for p in self.disc.parameters():
            p.requires_grad_(False)
        adv = (self.disc((x_units - mean) / scale) - 1).pow(2).mean()
        for p in self.disc.parameters():
            p.requires_grad_(True)
        rec = (x_units - target[..., :d_x]).abs().sum(-1).mean()
        loss = rec + c.lambda_adversarial * adv
        terms = {"train_l1": rec.item(), "train_adversarial": adv.item(), "train_discriminator": loss_d.item()}
        return loss, terms

    @torch.no_grad()
    def validate(self) -> dict:
        if self.val_data is None:
            return {}
        self.model.eval()
        audio, motion, _ = self.val_data
        preds = []
        gen = torch.Generator().manual_seed(self.config.seed)
        for i in range(0, len(audio), 256):
            a, h, _, _, _ = self._batch_inputs(audio[i:i + 256], motion[i:i + 256], train=False)
            shape = self.model.noise_shape((a.shape[0], self.config.segment_windows))
            noise = torch.randn(shape, generator=gen).to(self.device) \
                if self.model.refiner is not None else None
            out = self.model(a, h, noise)[0]
            preds.append(self.norm.motion_units(out.reshape(a.shape[0], -1, self.cfg.motion_dim)).cpu())
        pred = torch.cat(preds).double().numpy()
        if not np.isfinite(pred).all():
            raise InputError(f"epoch {self.epoch}: the model's output is not finite (training diverged; lower the "
                             f"learning rates)")
        gt = motion[:, self.cfg.window:].double().numpy()
        d_x = self.cfg.expression_dim
        if self.preset == "robot":
            pred[..., :d_x] = np.clip(pred[..., :d_x], 0.0, 1.0)
        px, gx = list(pred[..., :d_x]), list(gt[..., :d_x])
        try:  # segments are short: the Frechet distance of frame differences pools all segments' frames
            fd_delta = metrics.fd([np.diff(p, axis=0) for p in px], [np.diff(g, axis=0) for g in gx])
        except metrics.FrechetError:
            fd_delta = float("nan")
        return {"val_l1_exp": metrics.l1(px, gx), "val_l1_pose": metrics.l1(list(pred[..., d_x:]), list(gt[..., d_x:])),
                "val_fd_dfm_exp": fd_delta, "val_var_exp": metrics.temporal_variance(px),
                "gt_var_exp": metrics.temporal_variance(gx)}

    def run(self, stop_after: int | None = None) -> RealmGenerator:
        """Train up to the end (or until `stop_after` epochs in all have run); returns the generator."""
        last = self.total if stop_after is None else min(self.total, stop_after)
        while self.epoch < last:
            start = time.perf_counter()
            row = self._epoch()
            row.update({"epoch": self.epoch + 1, "stage": self.stage, "lr": self.sched.get_last_lr()[0]})
            self.epoch += 1
            if self.epoch in self._phase_starts() and self.epoch < self.total:
                self._new_optimizers()  # the checkpoint then resumes straight into the next phase
            if self.rank == 0:
                row.update(self.validate())
                row["seconds"] = round(time.perf_counter() - start, 2)
                self._write(row)
                if self.progress:
                    tqdm.write(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                        for k, v in row.items()))
            self.history.append(row)
            if self.world > 1:
                dist.barrier()
        if self.epoch >= self.total and self.out is not None and self.rank == 0:
            self._write_config()  # a run of 0 epochs writes no checkpoint
            save_checkpoint(self.out / "model.pt",
                            generator_payload(self.model, self.norm, self.preset, self.fps, self.names))
        return self.model.eval()


def fit_model(dataset, config: TrainConfig, progress: bool = False) -> tuple[RealmGenerator, Normalization]:
    """Train in memory (no run folder); returns (generator, normalisation)."""
    trainer = Trainer(dataset, config, progress=progress)
    return trainer.run().cpu(), trainer.norm.to(torch.device("cpu"))
