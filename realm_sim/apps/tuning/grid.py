"""The sweep grid: channel groups, the grid file and its validation, and the settings a grid gives."""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

from realm_sim.atomic import load_yaml
from realm_sim.errors import InputError
from realm_sim.spec import ChannelSpec

# Channel groups: channels that share a mechanism and are tuned together (one set of multipliers).
CHANNEL_GROUPS: dict[str, tuple[str, ...]] = {
    "eyelids": ("eyelid_upper_left", "eyelid_upper_right", "eyelid_lower_left", "eyelid_lower_right"),
    "gaze": ("gaze_pitch", "gaze_yaw"),
    "head": ("head_pitch", "head_yaw", "head_roll"),
    "jaw": ("jaw_pitch", "jaw_yaw"),
    "brows": ("brow_inner_left", "brow_inner_right", "brow_outer_left", "brow_outer_right"),
    "lips": ("lip_corner_raise_left", "lip_corner_raise_right",
             "lip_top_raise_left", "lip_top_raise_right", "lip_top_raise_mid"),
    "nose": ("nose_wrinkle",),
}

# Tunable fields of a channel; `limits` scales v_max, a_max and j_max together (same profile shape).
PARAMETERS = ("limits", "v_max", "a_max", "j_max", "kp", "kv")
RATE_FIELDS = ("v_max", "a_max", "j_max")
GAIN_FIELDS = ("kp", "kv")

# The built-in grid: every group, limits from half to double, stiffness from half to double.
DEFAULT_GRID = {
    "default": {
        "limits": {"scale": [0.5, 0.75, 1.0, 1.5, 2.0]},
        "kp": {"scale": [0.5, 1.0, 2.0]},
    },
}


@dataclass(frozen=True)
class GroupGrid:
    """The values one group sweeps: parameter -> ("scale" | "values", tuple of numbers)."""

    group: str
    channels: tuple[str, ...]
    axes: dict[str, tuple[str, tuple[float, ...]]]

    def points(self) -> list[dict[str, float]]:
        """Every combination, as {"<param>_scale" or "<param>": value}."""
        keys = [f"{p}_scale" if mode == "scale" else p for p, (mode, _) in self.axes.items()]
        return [dict(zip(keys, combo)) for combo in itertools.product(*(v for _, v in self.axes.values()))]


@dataclass(frozen=True)
class Grid:
    """A validated sweep grid: the groups to sweep, in order, and where it came from."""

    groups: tuple[GroupGrid, ...]
    source: str = "built-in default"
    raw: dict = field(default_factory=dict)

    @property
    def size(self) -> int:
        return sum(len(g.points()) for g in self.groups)


@dataclass(frozen=True)
class Setting:
    """One point of the sweep: `group` with `params` (see GroupGrid.points); group None is the current spec."""

    id: int
    group: str | None
    params: dict[str, float]

    @property
    def label(self) -> str:
        if self.group is None:
            return "current spec"
        return f"{self.group}: " + ", ".join(_describe(k, v) for k, v in self.params.items())


def _describe(key: str, value: float) -> str:
    return f"{key.removesuffix('_scale')} ×{value:g}" if key.endswith("_scale") else f"{key} = {value:g}"


# --- the grid file ---------------------------------------------------------------------------------

def load_grid(path: str | os.PathLike) -> dict:
    """Read a grid YAML file (validated later by `parse_grid`, which needs the spec)."""
    path = Path(path)
    raw = load_yaml(path, "grid file")
    if not isinstance(raw, dict):
        raise InputError(f"{path}: a grid file is a mapping with 'groups' and/or 'default'")
    return raw


def channel_groups(spec: ChannelSpec, raw_groups: dict | None = None,
                   source: str = "grid") -> dict[str, tuple[str, ...]]:
    """The groups (CHANNEL_GROUPS, with any the grid's `channel_groups` adds or redefines) over the spec's channels."""
    groups = {name: tuple(c for c in chans if c in spec.names) for name, chans in CHANNEL_GROUPS.items()}
    if raw_groups is not None:
        if not isinstance(raw_groups, dict):
            raise InputError(f"{source}: 'channel_groups' must map a group name to a list of channels")
        for name, chans in raw_groups.items():
            if not (isinstance(chans, list) and chans and all(isinstance(c, str) for c in chans)):
                raise InputError(f"{source}: channel_groups.{name}: expected a non-empty list of channel names")
            for c in chans:
                if c not in spec.names:
                    raise InputError(f"{source}: channel_groups.{name}: unknown channel '{c}'")
            groups[str(name)] = tuple(chans)
    owner = {}
    for name, chans in groups.items():
        for c in chans:
            if c in owner and raw_groups is not None:
                raise InputError(f"{source}: channel '{c}' is in both groups '{owner[c]}' and '{name}'")
            owner[c] = name
    return {name: chans for name, chans in groups.items() if chans}


def parse_grid(raw: dict, spec: ChannelSpec, selection: list[str] | None = None,
               source: str = "built-in default") -> Grid:
    """Validate a grid against the spec; `selection` (group or channel names) restricts what is swept.

    Grid format: `default` (parameters for every selected group without its own entry), `groups`
    (group -> parameters) and optional `channel_groups` (group -> channel list). Parameters are
    `limits`, `v_max`, `a_max`, `j_max`, `kp`, `kv`, each `{scale: [...]}` (multipliers of the current
    value) or `{values: [...]}` (absolute, channel units; not for `limits`). Every list is non-empty and
    every number finite and positive.
    """
    unknown = set(raw) - {"default", "groups", "channel_groups"}
    if unknown:
        raise InputError(f"{source}: unknown key '{sorted(unknown)[0]}' (expected default, groups, channel_groups)")
    groups = channel_groups(spec, raw.get("channel_groups"), source)
    entries = raw.get("groups") or {}
    if not isinstance(entries, dict):
        raise InputError(f"{source}: 'groups' must map a group name to its parameters")
    for name in entries:
        if name not in groups:
            raise InputError(f"{source}: groups.{name}: unknown channel group (known: {', '.join(groups)})")
    default = raw.get("default")
    if default is None and not entries:
        raise InputError(f"{source}: the grid sweeps nothing (give 'default' or 'groups')")

    if selection:
        chosen: dict[str, tuple[str, ...]] = {}
        for item in selection:
            if item in groups:
                chosen[item] = groups[item]
            elif item in spec.names:
                group = next((g for g, chans in groups.items() if item in chans), item)
                chosen.setdefault(group, ())
                if item not in chosen[group]:
                    chosen[group] = chosen[group] + (item,)
            else:
                raise InputError(f"--channels: unknown channel or group '{item}' "
                                 f"(groups: {', '.join(groups)}; channels: see {spec.path or 'the spec'})")
        # keep a listed group whole, but a group named only by some of its channels only those
        for group in list(chosen):
            if group in selection:
                chosen[group] = groups[group]
    else:
        chosen = dict(groups) if default is not None else {g: groups[g] for g in entries}

    grids = []
    for group, chans in chosen.items():
        entry = entries.get(group, default)
        if entry is None:
            raise InputError(f"{source}: no parameters for group '{group}' (add groups.{group} or a 'default')")
        where = f"{source}: groups.{group}" if group in entries else f"{source}: default"
        grids.append(GroupGrid(group, chans, _parse_axes(entry, where)))
    grid = Grid(groups=tuple(grids), source=source, raw=raw)
    if len(settings_for(grid)) == 1:
        raise InputError(f"{source}: the grid sweeps nothing (every point is the current spec: scale 1 only)")
    return grid


def _parse_axes(entry, where: str) -> dict[str, tuple[str, tuple[float, ...]]]:
    if not isinstance(entry, dict) or not entry:
        raise InputError(f"{where}: expected a mapping of parameters ({', '.join(PARAMETERS)})")
    axes = {}
    for param, spec_ in entry.items():
        if param not in PARAMETERS:
            raise InputError(f"{where}: unknown parameter '{param}' (expected one of {', '.join(PARAMETERS)})")
        if not (isinstance(spec_, dict) and len(spec_) == 1 and next(iter(spec_)) in ("scale", "values")):
            raise InputError(f"{where}.{param}: expected {{scale: [...]}} or {{values: [...]}}")
        mode, values = next(iter(spec_.items()))
        if param == "limits" and mode != "scale":
            raise InputError(f"{where}.limits: only 'scale' (limits multiplies v_max, a_max and j_max)")
        if not isinstance(values, list) or not values:
            raise InputError(f"{where}.{param}.{mode}: empty range (give a non-empty list of numbers)")
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise InputError(f"{where}.{param}.{mode}: {v!r} is not a finite positive number")
        if len(set(values)) != len(values):
            raise InputError(f"{where}.{param}.{mode}: repeated value in {values}")
        axes[param] = (mode, tuple(float(v) for v in values))
    if "limits" in axes and any(p in axes and axes[p][0] == "values" for p in RATE_FIELDS):
        raise InputError(f"{where}: 'limits' scales rate limits that are also given as absolute values")
    return axes


# --- settings --------------------------------------------------------------------------------------

def settings_for(grid: Grid) -> list[Setting]:
    """The current spec (id 0) and then each group's grid points, skipping points equal to the current spec."""
    out = [Setting(0, None, {})]
    for g in grid.groups:
        for point in g.points():
            if all(k.endswith("_scale") and v == 1.0 for k, v in point.items()):
                continue
            out.append(Setting(len(out), g.group, point))
    return out


def apply_setting(spec: ChannelSpec, channels: tuple[str, ...], params: dict[str, float],
                  gains: dict[str, dict[str, float]]) -> ChannelSpec:
    """The spec with `params` applied to each of `channels`.

    `gains` holds each channel's current kp and kv (from the spec or, where the spec leaves them out,
    the MJCF actuator) so that a gain scale has something to multiply.
    """
    for name in channels:
        channel = spec[name]
        changes = {}
        for f in RATE_FIELDS + GAIN_FIELDS:
            current = getattr(channel, f) if f in RATE_FIELDS else gains[name][f]
            value = params.get(f, current) * params.get(f"{f}_scale", 1.0)
            if f in RATE_FIELDS:
                value *= params.get("limits_scale", 1.0)
            if f in params or f"{f}_scale" in params or (f in RATE_FIELDS and "limits_scale" in params):
                changes[f] = float(value)
        spec = spec.with_channel(name, **changes)
    return spec

