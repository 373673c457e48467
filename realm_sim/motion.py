"""Face motion: the `.npz` contract every policy writes and the grounding path reads.

Robot preset: `blendshapes` (T x 52, ARKit order and names), `head` (T x 3, rad: pitch, yaw, roll in
the camera frame), `fps`, `names`. Other presets (ViCo, L2L): `expression` (T x d_x) and `pose`
(T x d_r). Optional `gate` (T) from the policy.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from realm_sim import constants
from realm_sim.atomic import atomic_path
from realm_sim.errors import InputError


@dataclass
class FaceMotion:
    """T frames of face motion at `fps`: expression (blendshapes for the robot preset) and pose."""

    expression: np.ndarray  # T x d_x (robot preset: the 52 ARKit blendshapes)
    pose: np.ndarray  # T x d_r (robot preset: head pitch, yaw, roll in rad)
    fps: float
    names: tuple[str, ...] = constants.ARKIT_BLENDSHAPES
    gate: np.ndarray | None = None  # T, in [0, 1]

    @property
    def frames(self) -> int:
        return int(self.expression.shape[0])

    @property
    def is_robot_preset(self) -> bool:
        return tuple(self.names) == constants.ARKIT_BLENDSHAPES and self.pose.shape[1] == 3

    @property
    def blendshapes(self) -> np.ndarray:
        return self.expression

    @property
    def head(self) -> np.ndarray:
        return self.pose


def validate_motion(motion: FaceMotion, source: str = "motion") -> FaceMotion:
    """Check shapes, frame rate and finiteness; errors name the source, frame and column."""
    x, r = np.asarray(motion.expression), np.asarray(motion.pose)
    if x.ndim != 2 or r.ndim != 2:
        raise InputError(f"{source}: expression and pose must be 2-D (T x d), got {x.shape} and {r.shape}")
    if x.shape[0] == 0:
        raise InputError(f"{source}: no frames")
    if x.shape[0] != r.shape[0]:
        raise InputError(f"{source}: expression has {x.shape[0]} frames but pose has {r.shape[0]}")
    if len(motion.names) != x.shape[1]:
        raise InputError(f"{source}: {len(motion.names)} names for {x.shape[1]} expression columns")
    if not (np.isfinite(motion.fps) and motion.fps > 0):
        raise InputError(f"{source}: fps must be positive, got {motion.fps}")
    for block, values, names in (("expression", x, motion.names), ("pose", r, constants.HEAD_AXES)):
        bad = np.argwhere(~np.isfinite(values))
        if len(bad):
            t, j = bad[0]
            col = names[j] if j < len(names) else str(j)
            raise InputError(f"{source}: frame {t}, {block} column '{col}' is not finite ({values[t, j]})")
    if motion.gate is not None:
        g = np.asarray(motion.gate)
        if g.shape != (x.shape[0],):
            raise InputError(f"{source}: gate has shape {g.shape}, expected ({x.shape[0]},)")
        if not np.all(np.isfinite(g)):
            raise InputError(f"{source}: frame {int(np.argmin(np.isfinite(g)))}, gate is not finite")
    return motion


def load_motion_npz(path: str | os.PathLike) -> FaceMotion:
    """Read a face-motion `.npz` (robot preset or expression/pose preset)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except Exception as err:  # zipfile / pickle / value errors from a corrupt file
        raise InputError(f"{path}: not a readable .npz file ({err})") from None
    if "blendshapes" in arrays:
        x_key, r_key = "blendshapes", "head"
    elif "expression" in arrays:
        x_key, r_key = "expression", "pose"
    else:
        raise InputError(f"{path}: expected 'blendshapes' and 'head' (or 'expression' and 'pose') arrays")
    for key in (r_key, "fps"):
        if key not in arrays:
            raise InputError(f"{path}: missing array '{key}'")
    x = np.asarray(arrays[x_key], dtype=np.float64)
    names = tuple(str(n) for n in arrays["names"]) if "names" in arrays else (
        constants.ARKIT_BLENDSHAPES if x_key == "blendshapes" else tuple(f"exp{i}" for i in range(x.shape[-1])))
    if x_key == "blendshapes" and names != constants.ARKIT_BLENDSHAPES:
        raise InputError(f"{path}: 'names' must be the 52 ARKit blendshapes in ARKit order")
    motion = FaceMotion(expression=x, pose=np.asarray(arrays[r_key], dtype=np.float64),
                        fps=float(arrays["fps"]), names=names,
                        gate=np.asarray(arrays["gate"], dtype=np.float64) if "gate" in arrays else None)
    return validate_motion(motion, str(path))


def save_motion_npz(path: str | os.PathLike, motion: FaceMotion) -> None:
    """Write face motion atomically, with the robot preset's keys when it is the robot preset."""
    validate_motion(motion, str(path))
    keys = ("blendshapes", "head") if motion.is_robot_preset else ("expression", "pose")
    arrays = {keys[0]: np.asarray(motion.expression, dtype=np.float32),
              keys[1]: np.asarray(motion.pose, dtype=np.float32),
              "fps": np.float64(motion.fps), "names": np.array(motion.names)}
    if motion.gate is not None:
        arrays["gate"] = np.asarray(motion.gate, dtype=np.float32)
    with atomic_path(Path(path).with_suffix(".npz")) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)


def neutral_motion(frames: int, fps: float = constants.DEFAULT_FPS) -> FaceMotion:
    """The robot preset at rest: all blendshapes 0, head straight."""
    return FaceMotion(np.zeros((frames, 52)), np.zeros((frames, 3)), fps)
