"""Face motion: the `.npz` contract every policy writes and the grounding path reads, and Live Link Face CSV.

Robot preset: `blendshapes` (T x 52, ARKit order and names), `head` (T x 3, rad: pitch, yaw, roll in
the camera frame), `fps`, `names`. Other presets (ViCo, L2L): `expression` (T x d_x) and `pose`
(T x d_r). Optional `gate` (T) from the policy. `read_face_motion` reads either a `.npz` or a Live Link
Face `.csv` (see `read_live_link_csv`).
"""

from __future__ import annotations

import csv
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from realm_sim import constants
from realm_sim.atomic import load_npz, save_npz
from realm_sim.errors import InputError

# (yaw sign, pitch sign) of each eyeLook blendshape; yaw + = to the face's left, pitch + = up; the eyes move together
GAZE_CHANNELS = {
    "eyeLookOutLeft": (1, 0), "eyeLookInRight": (1, 0), "eyeLookInLeft": (-1, 0), "eyeLookOutRight": (-1, 0),
    "eyeLookUpLeft": (0, 1), "eyeLookUpRight": (0, 1), "eyeLookDownLeft": (0, -1), "eyeLookDownRight": (0, -1)}


def gaze_angles(expression: np.ndarray) -> np.ndarray:
    """(yaw, pitch), T x 2, from the eyeLook blendshapes: the mean of each eye's signed pair."""
    x = np.asarray(expression, np.float64)
    out = np.zeros((len(x), 2))
    for name, signs in GAZE_CHANNELS.items():
        out += 0.5 * np.outer(x[:, constants.ARKIT_BLENDSHAPES.index(name)], signs)
    return out


def gaze_blendshapes(angles: np.ndarray) -> np.ndarray:
    """The eyeLook blendshapes (T x 8 columns of the 52, others 0) that show gaze (yaw, pitch), T x 52."""
    out = np.zeros((len(angles), len(constants.ARKIT_BLENDSHAPES)))
    for name, (s_yaw, s_pitch) in GAZE_CHANNELS.items():
        column = constants.ARKIT_BLENDSHAPES.index(name)
        out[:, column] = np.clip(s_yaw * angles[:, 0] + s_pitch * angles[:, 1], 0.0, 1.0)
    return out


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
    arrays = load_npz(path)
    if "blendshapes" in arrays:
        x_key, r_key = "blendshapes", "head"
    elif "expression" in arrays:
        x_key, r_key = "expression", "pose"
    else:
        raise InputError(f"{path}: expected 'blendshapes' and 'head' (or 'expression' and 'pose') arrays")
    for key in (r_key, "fps"):
        if key not in arrays:
            raise InputError(f"{path}: missing array '{key}'")
    for key in (x_key, r_key, "fps", "gate"):
        dtype = np.asarray(arrays[key]).dtype if key in arrays else None
        if dtype is not None and not (np.issubdtype(dtype, np.number) or dtype == bool):
            raise InputError(f"{path}: array '{key}' must hold numbers, not {dtype}")
    if np.asarray(arrays["fps"]).size != 1:
        raise InputError(f"{path}: array 'fps' must be one number")
    x = np.asarray(arrays[x_key], dtype=np.float64)
    names = tuple(str(n) for n in arrays["names"]) if "names" in arrays else (
        constants.ARKIT_BLENDSHAPES if x_key == "blendshapes" else tuple(f"exp{i}" for i in range(x.shape[-1])))
    if x_key == "blendshapes" and names != constants.ARKIT_BLENDSHAPES:
        raise InputError(f"{path}: 'names' must be the 52 ARKit blendshapes in ARKit order")
    motion = FaceMotion(expression=x, pose=np.asarray(arrays[r_key], dtype=np.float64),
                        fps=float(arrays["fps"]), names=names,
                        gate=np.asarray(arrays["gate"], dtype=np.float64) if "gate" in arrays else None)
    return validate_motion(motion, str(path))


def motion_npz_path(path: str | os.PathLike) -> Path:
    """`path` as a face-motion output, which must be a file name ending in .npz (written as given)."""
    if Path(path).suffix != ".npz":
        raise InputError(f"{path}: face motion is written as a .npz file; give a file name ending in .npz")
    return Path(path)


def save_motion_npz(path: str | os.PathLike, motion: FaceMotion) -> None:
    """Write face motion atomically to `path` (`motion_npz_path`), with the robot preset's keys when it is the
    robot preset."""
    path = motion_npz_path(path)
    validate_motion(motion, str(path))
    keys = ("blendshapes", "head") if motion.is_robot_preset else ("expression", "pose")
    arrays = {keys[0]: np.asarray(motion.expression, dtype=np.float32),
              keys[1]: np.asarray(motion.pose, dtype=np.float32),
              "fps": np.float64(motion.fps), "names": np.array(motion.names)}
    if motion.gate is not None:
        arrays["gate"] = np.asarray(motion.gate, dtype=np.float32)
    save_npz(path, arrays)


def neutral_motion(frames: int, fps: float = constants.DEFAULT_FPS) -> FaceMotion:
    """The robot preset at rest: all blendshapes 0, head straight."""
    return FaceMotion(np.zeros((frames, 52)), np.zeros((frames, 3)), fps)


# Live Link Face CSV ------------------------------------------------------------------------------

LLF_HEAD_COLUMNS = ("HeadPitch", "HeadYaw", "HeadRoll")  # -> pose columns pitch, yaw, roll
LLF_HEAD_UNITS = ("rad", "deg")
LLF_DEFAULT_TIMECODE_FPS = 60.0  # the app's default recording rate; used only for clips under 1 s
_TIMECODE = re.compile(r"^(\d+):(\d{1,2}):(\d{1,2})[:;](\d+)(?:\.(\d+))?$")


def read_face_motion(path: str | os.PathLike, llf_head_unit: str = "rad",
                     llf_timecode_fps: float | None = None) -> FaceMotion:
    """Face motion from a `.npz` (the contract above) or a Live Link Face `.csv`, chosen by suffix."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        return load_motion_npz(path)
    if suffix == ".csv":
        return read_live_link_csv(path, head_unit=llf_head_unit, timecode_fps=llf_timecode_fps)
    raise InputError(f"{path}: unknown face-motion format '{path.suffix}' (expected .npz or Live Link Face .csv)")


def read_live_link_csv(path: str | os.PathLike, head_unit: str = "rad",
                       timecode_fps: float | None = None) -> FaceMotion:
    """Read a Live Link Face CSV take into the robot preset.

    Columns are matched by name, case-insensitively (`EyeBlinkLeft` -> `eyeBlinkLeft`); the 52 ARKit
    blendshapes and HeadPitch/HeadYaw/HeadRoll are required, other columns (BlendShapeCount, eye
    angles) are ignored. `Timecode` is `HH:MM:SS:FF[.sss]` with FF the frame within the second at the
    timecode rate and .sss a fraction of a frame; the timecode rate is inferred from the frame number
    at which FF wraps (or `timecode_fps`, default 60, for takes that never cross a second), the
    sampling rate from the median time step, and every step is checked against it. `head_unit`
    ("rad" or "deg") says how HeadPitch/HeadYaw/HeadRoll are stored (docs/grounding.md).
    """
    path = Path(path)
    if head_unit not in LLF_HEAD_UNITS:
        raise InputError(f"{path}: head unit must be one of {LLF_HEAD_UNITS}, got {head_unit!r}")
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            rows = [row for row in csv.reader(f) if any(cell.strip() for cell in row)]
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise InputError(f"{path}: cannot read CSV ({err})") from None
    if not rows:
        raise InputError(f"{path}: empty file (expected a Live Link Face header and frames)")
    header = [h.strip() for h in rows[0]]
    columns: dict[str, int] = {}
    for i, name in enumerate(header):
        key = name.lower()
        if key in columns:
            raise InputError(f"{path}: column '{name}' appears twice")
        columns[key] = i
    wanted = ("Timecode",) + constants.ARKIT_BLENDSHAPES + LLF_HEAD_COLUMNS
    for name in wanted:
        if name.lower() not in columns:
            raise InputError(f"{path}: missing column '{name[0].upper() + name[1:]}'")
    body = rows[1:]
    if not body:
        raise InputError(f"{path}: no frames (header only)")
    for t, row in enumerate(body):
        if len(row) != len(header):
            raise InputError(f"{path}: frame {t}: {len(row)} fields, header has {len(header)}")
    values = np.empty((len(body), 55))
    for j, name in enumerate(constants.ARKIT_BLENDSHAPES + LLF_HEAD_COLUMNS):
        col = columns[name.lower()]
        for t, row in enumerate(body):
            try:
                values[t, j] = float(row[col])
            except ValueError:
                raise InputError(f"{path}: frame {t}, column '{header[col]}': not a number ({row[col]!r})") from None
            if not math.isfinite(values[t, j]):
                raise InputError(f"{path}: frame {t}, column '{header[col]}' is not finite ({row[col]})")
    fps = _live_link_fps(path, [row[columns["timecode"]].strip() for row in body], timecode_fps)
    head = values[:, 52:]
    if head_unit == "deg":
        head = np.deg2rad(head)
    return validate_motion(FaceMotion(values[:, :52].copy(), head.copy(), fps), str(path))


def _live_link_fps(path: Path, timecodes: list[str], timecode_fps: float | None) -> float:
    """Infer the sampling rate of a take from its timecodes; an irregular step names its frame."""
    seconds, frames = np.empty(len(timecodes)), np.empty(len(timecodes))
    for t, code in enumerate(timecodes):
        m = _TIMECODE.match(code)
        if not m:
            raise InputError(f"{path}: frame {t}, column 'Timecode': bad timecode {code!r} "
                             "(expected HH:MM:SS:FF or HH:MM:SS:FF.sss)")
        h, mi, s, ff, sub = m.groups()
        if int(mi) > 59 or int(s) > 59:
            raise InputError(f"{path}: frame {t}, column 'Timecode': bad timecode {code!r}")
        seconds[t] = int(h) * 3600 + int(mi) * 60 + int(s)
        frames[t] = int(ff) + (float("0." + sub) if sub else 0.0)
    if len(timecodes) == 1:
        return float(timecode_fps or LLF_DEFAULT_TIMECODE_FPS)
    if timecode_fps is not None:
        rate = float(timecode_fps)
    elif np.any(np.diff(seconds) > 0):
        rate = float(np.floor(frames.max()) + 1)  # FF wraps at the timecode rate
    else:
        rate = LLF_DEFAULT_TIMECODE_FPS
    if np.any(frames >= rate):
        t = int(np.argmax(frames >= rate))
        raise InputError(f"{path}: frame {t}, column 'Timecode': frame field {frames[t]:g} "
                         f"is not below the timecode rate {rate:g}")
    times = seconds + frames / rate
    steps = np.diff(times)
    fps = 1.0 / float(np.median(steps)) if np.median(steps) > 0 else 0.0
    if fps <= 0:
        raise InputError(f"{path}: timecodes do not advance")
    if abs(fps - round(fps)) < 0.01 * fps:
        fps = float(round(fps))
    bad = np.flatnonzero(np.abs(steps * fps - 1.0) > 0.5)
    if len(bad):
        t = int(bad[0]) + 1
        raise InputError(f"{path}: frame {t}, column 'Timecode': step {steps[t - 1] * 1e3:.1f} ms from the "
                         f"previous frame, expected {1e3 / fps:.1f} ms at {fps:g} fps (inconsistent frame rate)")
    return fps
