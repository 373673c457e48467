"""The channel spec: per-channel limits, neutral, rate limits and actuator mapping, plus time settings."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import yaml

from realm_sim import constants
from realm_sim.atomic import atomic_path, load_yaml
from realm_sim.errors import InputError

UNITS = ("normalized", "rad")
_REQUIRED = ("name", "unit", "q_min", "q_max", "q0", "v_max", "a_max", "j_max", "actuators", "joint")
_OPTIONAL = ("kp", "kv", "forcerange")


@dataclass(frozen=True)
class TimeConfig:
    """Frame, servo and physics rates; servo_hz is a multiple of fps, physics_hz of servo_hz."""

    fps: float = constants.DEFAULT_FPS
    servo_hz: float = constants.DEFAULT_SERVO_HZ
    physics_hz: float = constants.DEFAULT_PHYSICS_HZ

    def __post_init__(self):
        for name in ("fps", "servo_hz", "physics_hz"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InputError(f"timing.{name}: must be a positive number, got {value!r}")
        _multiple("timing.servo_hz", self.servo_hz, "fps", self.fps)
        _multiple("timing.physics_hz", self.physics_hz, "servo_hz", self.servo_hz)

    @property
    def ticks_per_frame(self) -> int:
        return round(self.servo_hz / self.fps)

    @property
    def steps_per_tick(self) -> int:
        return round(self.physics_hz / self.servo_hz)

    @property
    def servo_dt_s(self) -> float:
        return 1.0 / self.servo_hz

    @property
    def physics_dt_s(self) -> float:
        return 1.0 / self.physics_hz


def _multiple(name: str, value: float, base_name: str, base: float) -> None:
    ratio = value / base
    if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
        raise InputError(f"{name}: {value} Hz is not a whole multiple of {base_name} = {base} Hz")


@dataclass(frozen=True)
class Channel:
    """One control channel, in channel units (normalized or rad)."""

    name: str
    unit: str
    q_min: float
    q_max: float
    q0: float
    v_max: float
    a_max: float
    j_max: float
    actuators: tuple[str, ...]
    joint_scale: float
    joint_offset: float
    kp: float | None = None
    kv: float | None = None
    forcerange: tuple[float, float] | None = None

    @property
    def span(self) -> float:
        return self.q_max - self.q_min

    def to_joint(self, q):
        """Channel units -> joint units (rad or m)."""
        return self.joint_scale * np.asarray(q) + self.joint_offset

    def from_joint(self, joint):
        """Joint units -> channel units."""
        return (np.asarray(joint) - self.joint_offset) / self.joint_scale


@dataclass(frozen=True)
class ChannelSpec:
    """All channels in table order, the time settings, and the file they came from."""

    channels: tuple[Channel, ...]
    timing: TimeConfig = field(default_factory=TimeConfig)
    path: Path | None = None

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.channels)

    def __len__(self) -> int:
        return len(self.channels)

    def __getitem__(self, name: str) -> Channel:
        for c in self.channels:
            if c.name == name:
                return c
        raise KeyError(name)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def vector(self, field_name: str) -> np.ndarray:
        """One field of every channel as a float array, e.g. `spec.vector("q_max")`."""
        return np.array([getattr(c, field_name) for c in self.channels], dtype=float)

    def with_channel(self, name: str, **changes) -> "ChannelSpec":
        """A copy with one channel's fields changed (e.g. tuned limits or gains)."""
        return replace(self, channels=tuple(replace(c, **changes) if c.name == name else c
                                            for c in self.channels))


def load_spec(path: str | os.PathLike = constants.CHANNEL_SPEC) -> ChannelSpec:
    """Read and validate a channel spec file; every error names the file, channel and field."""
    path = Path(path)
    raw = load_yaml(path, "spec file")
    if not isinstance(raw, dict) or not isinstance(raw.get("channels"), list) or not raw["channels"]:
        raise InputError(f"{path}: expected a mapping with a non-empty 'channels' list")
    try:
        timing = TimeConfig(**(raw.get("timing") or {}))
    except TypeError as err:
        raise InputError(f"{path}: timing: {err}") from None
    except InputError as err:
        raise InputError(f"{path}: {err}") from None
    channels, seen = [], set()
    for i, entry in enumerate(raw["channels"]):
        where = f"{path}: channel {entry.get('name', f'#{i}') if isinstance(entry, dict) else f'#{i}'}"
        channel = _parse_channel(entry, where)
        if channel.name in seen:
            raise InputError(f"{where}: duplicate channel name")
        seen.add(channel.name)
        channels.append(channel)
    return ChannelSpec(channels=tuple(channels), timing=timing, path=path)


def _number(entry: dict, key: str, where: str) -> float:
    value = entry[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{where}: field '{key}' must be a finite number, got {value!r}")
    return float(value)


def _parse_channel(entry, where: str) -> Channel:
    if not isinstance(entry, dict):
        raise InputError(f"{where}: expected a mapping of fields")
    for key in _REQUIRED:
        if key not in entry:
            raise InputError(f"{where}: missing field '{key}'")
    unknown = set(entry) - set(_REQUIRED) - set(_OPTIONAL)
    if unknown:
        raise InputError(f"{where}: unknown field '{sorted(unknown)[0]}'")
    if entry["unit"] not in UNITS:
        raise InputError(f"{where}: field 'unit' must be one of {UNITS}, got {entry['unit']!r}")
    q_min, q_max, q0 = (_number(entry, k, where) for k in ("q_min", "q_max", "q0"))
    if q_min >= q_max:
        raise InputError(f"{where}: q_min ({q_min}) must be below q_max ({q_max})")
    if not q_min <= q0 <= q_max:
        raise InputError(f"{where}: q0 ({q0}) is outside [q_min, q_max] = [{q_min}, {q_max}]")
    limits = {}
    for key in ("v_max", "a_max", "j_max"):
        limits[key] = _number(entry, key, where)
        if limits[key] <= 0:
            raise InputError(f"{where}: field '{key}' must be positive, got {limits[key]}")
    actuators = entry["actuators"]
    if not (isinstance(actuators, list) and actuators and all(isinstance(a, str) and a for a in actuators)):
        raise InputError(f"{where}: field 'actuators' must be a non-empty list of actuator names")
    joint = entry["joint"]
    if not isinstance(joint, dict) or set(joint) != {"scale", "offset"}:
        raise InputError(f"{where}: field 'joint' must be a mapping with 'scale' and 'offset'")
    scale, offset = _number(joint, "scale", f"{where}: joint"), _number(joint, "offset", f"{where}: joint")
    if scale == 0:
        raise InputError(f"{where}: joint: field 'scale' must be non-zero")
    gains = {}
    for key in ("kp", "kv"):
        if entry.get(key) is not None:
            gains[key] = _number(entry, key, where)
            if gains[key] < 0 or (key == "kp" and gains[key] == 0):
                raise InputError(f"{where}: field '{key}' must be positive, got {gains[key]}")
    forcerange = entry.get("forcerange")
    if forcerange is not None:
        if not (isinstance(forcerange, list) and len(forcerange) == 2):
            raise InputError(f"{where}: field 'forcerange' must be [min, max]")
        lo, hi = (_number({"forcerange": v}, "forcerange", where) for v in forcerange)
        if lo >= hi:
            raise InputError(f"{where}: field 'forcerange' min ({lo}) must be below max ({hi})")
        forcerange = (lo, hi)
    return Channel(name=str(entry["name"]), unit=entry["unit"], q_min=q_min, q_max=q_max, q0=q0,
                   actuators=tuple(actuators), joint_scale=scale, joint_offset=offset,
                   forcerange=forcerange, **limits, **gains)


def save_spec(spec: ChannelSpec, path: str | os.PathLike, header: str = "") -> None:
    """Write a spec in the same format `load_spec` reads (atomically)."""
    channels = []
    for c in spec.channels:
        entry = {"name": c.name, "unit": c.unit, "q_min": c.q_min, "q_max": c.q_max, "q0": c.q0,
                 "v_max": c.v_max, "a_max": c.a_max, "j_max": c.j_max, "actuators": list(c.actuators),
                 "joint": {"scale": c.joint_scale, "offset": c.joint_offset}}
        for key in ("kp", "kv"):
            if getattr(c, key) is not None:
                entry[key] = getattr(c, key)
        if c.forcerange is not None:
            entry["forcerange"] = list(c.forcerange)
        channels.append(entry)
    timing = {"fps": spec.timing.fps, "servo_hz": spec.timing.servo_hz, "physics_hz": spec.timing.physics_hz}
    text = "".join(f"# {line}\n" for line in header.splitlines())
    text += yaml.safe_dump({"timing": timing, "channels": channels}, sort_keys=False)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
