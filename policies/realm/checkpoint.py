"""REALM checkpoint files: generator weights, configuration, preset and normalisation in one torch file.

Every file is a plain dict of tensors, numbers, strings and lists, written atomically and read
with `torch.load(weights_only=True)` (no pickled code). A training checkpoint adds the optimiser,
scheduler, discriminator and RNG state so that `--resume` continues exactly.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import torch

from policies.realm.model import PAPER_CODE_CHOICES, RealmConfig, RealmGenerator, checked_fields
from realm_sim.atomic import atomic_path
from realm_sim.errors import InputError

FORMAT = "realm-sim/realm"
VERSION = 1
PRESETS = ("robot", "vico", "l2l")


@dataclass
class Normalization:
    """Per-dimension z-scoring of speaker features and listener motion, and the training envelope."""

    audio_mean: torch.Tensor
    audio_std: torch.Tensor
    motion_mean: torch.Tensor
    motion_std: torch.Tensor
    motion_min: torch.Tensor  # training-set envelope (data units), for the boundary loss
    motion_max: torch.Tensor

    def to_dict(self) -> dict[str, torch.Tensor]:
        return {k: v.detach().cpu().clone().float() for k, v in self.__dict__.items()}

    def to(self, device: torch.device) -> "Normalization":
        return Normalization(**{k: v.to(device) for k, v in self.__dict__.items()})

    @classmethod
    def from_dict(cls, d: dict) -> "Normalization":
        return cls(**{k: torch.as_tensor(v).float() for k, v in checked_fields(cls, d, "normalization").items()})

    def audio(self, features: torch.Tensor) -> torch.Tensor:
        """Normalised speaker features, clamped to +-10 std so that out-of-range audio stays bounded."""
        return ((features - self.audio_mean) / self.audio_std).clamp(-10.0, 10.0)

    def motion(self, motion: torch.Tensor) -> torch.Tensor:
        return (motion - self.motion_mean) / self.motion_std

    def motion_units(self, normalised: torch.Tensor) -> torch.Tensor:
        return normalised * self.motion_std + self.motion_mean


def generator_payload(model: RealmGenerator, norm: Normalization, preset: str, fps: float,
                      names: list[str]) -> dict:
    """The inference-time contents of a checkpoint."""
    return {"format": FORMAT, "version": VERSION, "policy": "realm", "preset": preset, "fps": float(fps),
            "config": model.cfg.to_dict(), "norm": norm.to_dict(), "expression_names": list(names),
            "generator": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}}


def save_checkpoint(path: str | os.PathLike, payload: dict) -> None:
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def read_checkpoint(path: str | os.PathLike) -> dict:
    """Read and check a REALM checkpoint; an unreadable, foreign or other-version file is an InputError."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: checkpoint not found")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:
        raise InputError(f"{path}: corrupt or unreadable checkpoint ({type(err).__name__})") from None
    found = data.get("format") if isinstance(data, dict) else None
    if found != FORMAT:
        raise InputError(f"{path}: not a REALM checkpoint (format {found!r})")
    if data.get("version") != VERSION:
        raise InputError(f"{path}: REALM checkpoint version {data.get('version')!r}, "
                         f"this build reads version {VERSION}")
    if data.get("preset") not in PRESETS:
        raise InputError(f"{path}: unknown preset {data.get('preset')!r}")
    return data


def load_generator(path: str | os.PathLike) -> tuple[RealmGenerator, Normalization, dict]:
    """(model in eval mode, normalisation, the checkpoint dict) from a checkpoint file."""
    data = read_checkpoint(path)
    try:
        cfg = RealmConfig.from_dict({**PAPER_CODE_CHOICES, **data["config"]})  # older files: the paper code's
        model = RealmGenerator(cfg)
        model.load_state_dict(data["generator"])
        norm = Normalization.from_dict(data["norm"])
    except (KeyError, ValueError, TypeError, RuntimeError) as err:
        reason = str(err).splitlines()[0][:160]
        raise InputError(f"{path}: REALM checkpoint does not match this model ({reason})") from None
    for name, value in data["generator"].items():
        if value.is_floating_point() and not torch.isfinite(value).all():
            raise InputError(f"{path}: weight '{name}' is not finite")
    return model.eval(), norm, data
