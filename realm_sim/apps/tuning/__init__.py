"""Actuator-limit tuning: sweep per-group rate limits and servo gains on real motion, find the trade-off, recommend a spec.

A sweep is a list of settings. The first is the current spec; every other changes one channel group
(eyelids, gaze, head, ...) and leaves the rest as they are, so a group's metrics measure that group's
trade-off. Each setting runs the full grounding path and the twin on every motion, plus two short
fidelity probes (a 290 ms blink and a 2 Hz ±0.15 rad nod), in worker processes.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import multiprocessing
import os
import tempfile
import textwrap
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np
import yaml
from tqdm import tqdm

from realm_sim import constants, detectors
from realm_sim.atomic import atomic_path, load_yaml, output_folder
from realm_sim.errors import InputError
from realm_sim.grounding import calibration, ground, retarget
from realm_sim.motion import FaceMotion, neutral_motion, read_face_motion
from realm_sim.spec import ChannelSpec, load_spec, save_spec
from realm_sim.twin import Twin, runlog
from realm_sim.twin.sim import simulate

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


def channel_groups(spec: ChannelSpec, raw_groups: dict | None = None, source: str = "grid") -> dict[str, tuple[str, ...]]:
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


# --- Pareto front and choice -----------------------------------------------------------------------

def pareto_mask(points: np.ndarray) -> np.ndarray:
    """True for rows not dominated by any other row (all columns minimised; identical rows are all kept)."""
    points = np.asarray(points, dtype=float)
    keep = np.ones(len(points), dtype=bool)
    for i, p in enumerate(points):
        dominated = np.all(points <= p, axis=1) & np.any(points < p, axis=1)
        keep[i] = not dominated.any()
    return keep


def knee_index(points: np.ndarray) -> int:
    """The row nearest the ideal point (each column's minimum) after scaling each column to [0, 1]."""
    points = np.asarray(points, dtype=float)
    lo, hi = points.min(axis=0), points.max(axis=0)
    scaled = (points - lo) / np.where(hi > lo, hi - lo, 1.0)
    return int(np.argmin(np.linalg.norm(scaled, axis=1)))


# --- fidelity probes: the fast motions every recommended spec must let through ----------------------

BLINK_DURATION_S = 0.29  # raised-cosine blink (the paper's mean blink: 292 ms)
BLINK_TRAVEL_MIN = 0.85  # share of the lid travel the achieved upper lid must keep
NOD_FREQUENCY_HZ = 2.0
NOD_AMPLITUDE_RAD = 0.15
NOD_CYCLES = 4
NOD_AMPLITUDE_MIN = 0.90  # share of the nod amplitude the achieved head pitch must keep
NOD_LAG_MAX_MS = 50.0
FORCE_RATIO_MAX = 1.0  # peak |force| may reach, not exceed, the actuator's forcerange
BLINK_RETENTION_MIN = 0.9  # share of the input's blinks still detected in the achieved lids
BLINK_CHANNELS = ("eyelid_upper_left", "eyelid_upper_right")  # the channels the blink probe measures
NOD_CHANNEL = "head_pitch"  # the channel the nod probe measures
PROBE_REST_S = 1.0  # neutral time before (calibration frames) and after each probe
BLINK_MATCH_S = 0.1  # an achieved blink may start this much after the input blink ends and still match it
ONSET_MATCH_FRAMES = 3  # an achieved onset within this many frames of an input onset retains it


def blink_probe(fps: float = constants.DEFAULT_FPS) -> FaceMotion:
    """Both eyes blink once: a raised cosine of BLINK_DURATION_S peaking at eyeBlink = 1.0 on a frame."""
    frames = int(round((2 * PROBE_REST_S + BLINK_DURATION_S) * fps))
    t = np.arange(frames) / fps
    peak_s = round((PROBE_REST_S + BLINK_DURATION_S / 2) * fps) / fps
    phase = (t - peak_s) / BLINK_DURATION_S
    blink = np.where(np.abs(phase) < 0.5, 0.5 * (1 + np.cos(2 * np.pi * phase)), 0.0)
    motion = neutral_motion(frames, fps)
    for name in ("eyeBlinkLeft", "eyeBlinkRight"):
        motion.expression[:, constants.ARKIT_BLENDSHAPES.index(name)] = blink
    return motion


def nod_pitch_rad(time_s: np.ndarray) -> np.ndarray:
    """The nod probe's head pitch at `time_s`: NOD_CYCLES periods of NOD_AMPLITUDE_RAD · sin(2π f t) between rests."""
    t = np.asarray(time_s, dtype=float) - PROBE_REST_S
    inside = (t >= 0) & (t <= NOD_CYCLES / NOD_FREQUENCY_HZ)
    return np.where(inside, NOD_AMPLITUDE_RAD * np.sin(2 * np.pi * NOD_FREQUENCY_HZ * t), 0.0)


def nod_probe(fps: float = constants.DEFAULT_FPS) -> FaceMotion:
    """A head nod (`nod_pitch_rad`) sampled at the frame times."""
    frames = int(round((2 * PROBE_REST_S + NOD_CYCLES / NOD_FREQUENCY_HZ) * fps))
    motion = neutral_motion(frames, fps)
    motion.pose[:, 0] = nod_pitch_rad(np.arange(frames) / fps)
    return motion


def current_gains(twin) -> dict[str, dict[str, float]]:
    """Each channel's kp and kv as the twin applies them (the spec's value, else its first MJCF actuator's)."""
    gains = {}
    for channel in twin.spec.channels:
        a = mujoco.mj_name2id(twin.model, mujoco.mjtObj.mjOBJ_ACTUATOR, channel.actuators[0])
        gains[channel.name] = {"kp": float(twin.model.actuator_gainprm[a, 0]),
                               "kv": float(-twin.model.actuator_biasprm[a, 2])}
    return gains


# --- one setting: the grounding path and the twin on every motion and both probes -------------------

@dataclass
class SweepContext:
    """What every worker needs: the base spec, the motions, the rules, the groups and the current gains."""

    spec: ChannelSpec
    motions: list[FaceMotion]
    motion_names: list[str]
    groups: dict[str, tuple[str, ...]]
    gains: dict[str, dict[str, float]]
    rules: retarget.RetargetRules | None = None


def setting_spec(setting: Setting, context: SweepContext) -> ChannelSpec:
    """The spec a setting runs: the base spec with the setting's group changed."""
    if setting.group is None:
        return context.spec
    return apply_setting(context.spec, context.groups[setting.group], setting.params, context.gains)


def evaluate_setting(setting: Setting, context: SweepContext) -> dict:
    """Run one setting: per group the tracking metrics over all motions, plus blink/nod retention and probes."""
    spec = setting_spec(setting, context)
    twin = Twin(spec)
    force_limit = twin.force_limit()
    per_motion = []
    for index, motion in enumerate(context.motions):
        grounded = _ground_cached(index, motion, spec, context.rules)
        result = simulate(twin, grounded.command)
        summary = runlog.summarize(result, spec, target=grounded.target, saturated=grounded.saturated,
                                   fps=grounded.fps, force_limit=force_limit)
        per_motion.append(_motion_metrics(motion, grounded, result, summary, spec, context.groups))
    probes = probe_fidelity(spec, context.rules, twin)
    return {"groups": {g: _pool_groups([m["groups"][g] for m in per_motion]) for g in context.groups},
            "retention": _pool_retention([m["retention"] for m in per_motion]),
            "probes": probes,
            "violations": sum(m["violations"] for m in per_motion)}


_GROUND_CACHE: dict = {}


def _ground_cached(index: int, motion: FaceMotion, spec: ChannelSpec, rules):
    """Ground a motion once per set of rate limits (a gain-only setting reuses the current spec's commands)."""
    key = (index, tuple(spec.vector(f).tobytes() for f in RATE_FIELDS))
    if key not in _GROUND_CACHE:
        if len(_GROUND_CACHE) > 64:
            _GROUND_CACHE.clear()
        _GROUND_CACHE[key] = ground(motion, spec, rules=rules)
    return _GROUND_CACHE[key]


def _motion_metrics(motion, grounded, result, summary, spec, groups) -> dict:
    span = spec.vector("q_max") - spec.vector("q_min")
    error = (result.achieved - grounded.target) / span  # tracking error: achieved against the clamped target
    out = {}
    for group, chans in groups.items():
        idx = [spec.index(c) for c in chans]
        rows = [summary["channels"][c] for c in chans]
        lags = [r["lag_ms"] for r in rows if r["lag_ms"] is not None]
        lag_each_s = [runlog.lag_s(grounded.target[:, j], result.achieved[:, j], result.servo_hz)
                      for j in idx if np.ptp(grounded.target[:, j]) >= runlog.MOVING_FRACTION * span[j]]
        tracking_lags = [1e3 * lag for lag in lag_each_s if lag is not None]  # None: no positive correlation
        forces = [r["peak_force_ratio"] for r in rows if r["peak_force_ratio"] is not None]
        out[group] = {
            "ticks": result.ticks,
            "tracking_sq": float(np.sum(error[:, idx] ** 2)) / len(idx),
            "servo_rmse": float(np.mean([r["rmse"] / span[j] for r, j in zip(rows, idx)])),
            "lag_ms": float(np.mean(lags)) if lags else None,
            "tracking_lag_ms": float(np.mean(tracking_lags)) if tracking_lags else None,
            "saturated_fraction": float(np.mean([r["saturated_fraction"] for r in rows])),
            "rate_limited_fraction": float(np.mean([r["rate_limited_fraction"] for r in rows])),
            "jerk": float(np.mean([r["jerk_rms"] / span[j] for r, j in zip(rows, idx)])),
            "peak_force_ratio": max(forces) if forces else None,
            "overshoots": int(sum(r["overshoots"] for r in rows)),
        }
    return {"groups": out, "retention": _retention(motion, grounded, result, spec),
            "violations": int(summary["limit_violations"] + summary["rate_violations"])}


def _pool_groups(items: list[dict]) -> dict:
    """Pool one group's metrics over motions (tick-weighted rmse, means, max force, summed overshoots)."""
    ticks = sum(m["ticks"] for m in items)

    def mean(key):
        values = [m[key] for m in items if m[key] is not None]
        return float(np.mean(values)) if values else None

    forces = [m["peak_force_ratio"] for m in items if m["peak_force_ratio"] is not None]
    return {"tracking_rmse": math.sqrt(sum(m["tracking_sq"] for m in items) / ticks),
            "servo_rmse": mean("servo_rmse"), "tracking_lag_ms": mean("tracking_lag_ms"), "lag_ms": mean("lag_ms"),
            "saturated_fraction": mean("saturated_fraction"), "rate_limited_fraction": mean("rate_limited_fraction"),
            "jerk": mean("jerk"), "peak_force_ratio": max(forces) if forces else None,
            "overshoots": int(sum(m["overshoots"] for m in items))}


def _frames_of(result, fps: float) -> slice:
    """Servo ticks at the frame times k / fps (the twin's state when frame k is shown)."""
    return slice(0, None, max(1, round(result.servo_hz / fps)))


def _retention(motion: FaceMotion, grounded, result, spec: ChannelSpec) -> dict:
    """Blinks of the input kept in the achieved upper lids, and head-pitch onsets and amplitude kept."""
    frames = _frames_of(result, grounded.fps)
    out = {"input_blinks": 0, "retained_blinks": 0, "achieved_blinks": 0}
    for eye in ("left", "right"):
        name = f"eyelid_upper_{eye}"
        if name not in spec.names:
            continue
        lid = spec[name]
        given = detectors.detect_blinks(detectors.eye_openness_from_blendshapes(motion.blendshapes, eye), motion.fps)
        openness = detectors.eye_openness_from_channel(result.achieved[frames, spec.index(name)], lid.q_min, lid.q0)
        got = detectors.detect_blinks(openness, grounded.fps)
        out["input_blinks"] += len(given)
        out["achieved_blinks"] += len(got)
        out["retained_blinks"] += sum(
            any(a < s + d + BLINK_MATCH_S and s < a + e for a, e in got) for s, d in given)
    out.update(input_onsets=0, retained_onsets=0, nod_amplitude_ratio=None)
    if "head_pitch" in spec.names:
        j = spec.index("head_pitch")
        given = detectors.reaction_onsets(motion.head[:, 0])
        got = detectors.reaction_onsets(result.achieved[frames, j])
        out["input_onsets"] = len(given)
        out["retained_onsets"] = int(sum(np.any(np.abs(got - k) <= ONSET_MATCH_FRAMES) for k in given))
        target_ptp = np.subtract(*np.percentile(grounded.target[:, j], [95, 5]))
        if target_ptp >= runlog.MOVING_FRACTION * spec["head_pitch"].span:
            out["nod_amplitude_ratio"] = float(np.subtract(*np.percentile(result.achieved[:, j], [95, 5])) / target_ptp)
    return out


def _pool_retention(items: list[dict]) -> dict:
    totals = {k: sum(m[k] for m in items) for k in ("input_blinks", "retained_blinks", "achieved_blinks",
                                                     "input_onsets", "retained_onsets")}
    ratios = [m["nod_amplitude_ratio"] for m in items if m["nod_amplitude_ratio"] is not None]
    return {**totals,
            "blink_retention": totals["retained_blinks"] / totals["input_blinks"] if totals["input_blinks"] else None,
            "nod_onset_retention": totals["retained_onsets"] / totals["input_onsets"] if totals["input_onsets"] else None,
            "nod_amplitude_ratio": float(np.mean(ratios)) if ratios else None}


def retargeted_reference(motion: FaceMotion, spec: ChannelSpec, rules=None) -> np.ndarray:
    """The retargeted, calibrated and clamped stream without smoothing (frames x C): what a blink should reach."""
    rules = rules if rules is not None else retarget.load_rules(channels=spec.names)
    q = retarget.retarget(motion, rules, spec)
    u = calibration.calibrate(q, calibration.reference(q, fps=motion.fps), spec.vector("q0"))
    return np.clip(u, spec.vector("q_min"), spec.vector("q_max"))


def probe_fidelity(spec: ChannelSpec, rules=None, twin=None) -> dict:
    """Blink travel and nod amplitude and lag kept in the twin's achieved state, and whether they pass.

    Blink: share of the upper lids' travel (from q0 to the retargeted, unsmoothed closed value) that the
    achieved lids keep (the lower of the two eyes). Nod: a sinusoid at the nod's frequency fitted to
    the achieved head pitch after the first cycle; its amplitude over NOD_AMPLITUDE_RAD, and its phase
    behind the input nod as a lag in ms.
    """
    twin = twin if twin is not None else Twin(spec)
    out = {}
    motion = blink_probe(spec.timing.fps)
    grounded = ground(motion, spec, rules=rules)
    result = simulate(twin, grounded.command)
    closed = retargeted_reference(motion, spec, rules)
    travel = []
    for name in BLINK_CHANNELS:
        if name in spec.names:
            j, q0 = spec.index(name), spec[name].q0
            travel.append(float((q0 - result.achieved[:, j].min()) / (q0 - closed[:, j].min())))
    out["blink_travel"] = min(travel) if travel else None
    motion = nod_probe(spec.timing.fps)
    grounded = ground(motion, spec, rules=rules)
    result = simulate(twin, grounded.command)
    if NOD_CHANNEL in spec.names:
        j = spec.index(NOD_CHANNEL)
        # Fit a + b sin + c cos at the nod frequency over the nod after its first cycle (start-up transient).
        t = result.time_s - PROBE_REST_S
        steady = (t >= 1.0 / NOD_FREQUENCY_HZ) & (t <= NOD_CYCLES / NOD_FREQUENCY_HZ)
        w = 2 * np.pi * NOD_FREQUENCY_HZ * t[steady]
        basis = np.column_stack([np.ones_like(w), np.sin(w), np.cos(w)])
        _, b, c = np.linalg.lstsq(basis, result.achieved[steady, j], rcond=None)[0]
        # A sin(w (t - lag)) = A cos(w lag) sin(w t) - A sin(w lag) cos(w t); the phase gives the lag
        # modulo one period, the cross-correlation over the whole probe (rests included) which period.
        period_s = 1.0 / NOD_FREQUENCY_HZ
        phase_lag_s = np.arctan2(-c, b) / (2 * np.pi) * period_s
        coarse_s = runlog.lag_s(spec[NOD_CHANNEL].q0 + nod_pitch_rad(result.time_s), result.achieved[:, j],
                                result.servo_hz, max_lag_s=period_s)
        coarse_s = phase_lag_s if coarse_s is None else coarse_s  # None: the head never moved
        lag_s = phase_lag_s + period_s * np.round((coarse_s - phase_lag_s) / period_s)
        out["nod_amplitude"] = float(np.hypot(b, c) / NOD_AMPLITUDE_RAD)
        out["nod_lag_ms"] = float(1e3 * lag_s)
    else:
        out["nod_amplitude"] = out["nod_lag_ms"] = None
    out["passed"] = bool((out["blink_travel"] is None or out["blink_travel"] >= BLINK_TRAVEL_MIN)
                         and (out["nod_amplitude"] is None or (out["nod_amplitude"] >= NOD_AMPLITUDE_MIN
                                                               and out["nod_lag_ms"] < NOD_LAG_MAX_MS)))
    return out


# --- the sweep: settings in worker processes, a crash costs only its own setting -----------------------

_WORKER: dict = {}


def _init_worker(context: SweepContext, evaluate, markers: str) -> None:
    _WORKER.update(context=context, evaluate=evaluate, markers=Path(markers))


def _run_one(setting: Setting) -> dict:
    """Evaluate one setting in a worker; a Python exception becomes an error record, not a dead sweep.

    While it runs, a marker file named after the setting marks it as in flight: if the process dies,
    the marker stays and names the setting that may have killed it.
    """
    marker = _WORKER["markers"] / str(setting.id)
    marker.touch()
    start = time.perf_counter()
    try:
        out = {"status": "ok", "error": None, **_WORKER["evaluate"](setting, _WORKER["context"])}
    except Exception as err:  # reported per setting; the sweep goes on
        message = " ".join(f"{type(err).__name__}: {err}".split())
        out = {"status": "error", "error": message if len(message) <= 300 else message[:297] + "..."}
    out["seconds"] = time.perf_counter() - start
    marker.unlink()
    return out


def run_sweep(settings: list[Setting], context: SweepContext, workers: int = 1, evaluate=evaluate_setting,
              progress: bool = True) -> dict[int, dict]:
    """Evaluate every setting in `workers` spawned processes; returns setting id -> record.

    A setting that raises is recorded with status "error". One that kills its worker process (a
    segfault, os._exit) breaks the pool: the settings that were in flight are each run again alone in
    a fresh one-worker pool, and one that kills that too is recorded as "crashed"; the rest of the
    sweep then goes on in a new pool.
    """
    records: dict[int, dict] = {}
    with tqdm(total=len(settings), unit="setting", desc="tune", disable=not progress) as bar, \
            tempfile.TemporaryDirectory(prefix="realm-sim-tune-") as markers:
        pending = list(settings)
        while pending:
            unfinished = _pool_pass(pending, context, workers, evaluate, records, bar, Path(markers))
            in_flight = {int(p.name) for p in Path(markers).iterdir()}
            for p in Path(markers).iterdir():
                p.unlink()
            suspects = [s for s in unfinished if s.id in in_flight] or unfinished[:1]
            pending = [s for s in unfinished if s not in suspects]
            for setting in suspects:
                if _pool_pass([setting], context, 1, evaluate, records, bar, Path(markers)):
                    records[setting.id] = {"status": "crashed", "seconds": None,
                                           "error": "the worker process died while running this setting"}
                    bar.update()
                for p in Path(markers).iterdir():
                    p.unlink()
    return records


def _pool_pass(settings, context, workers, evaluate, records, bar, markers: Path) -> list[Setting]:
    """Run `settings` in one pool; returns those left unfinished because the pool broke (submission order)."""
    broken = []
    pool = ProcessPoolExecutor(max_workers=min(workers, len(settings)), mp_context=multiprocessing.get_context("spawn"),
                               initializer=_init_worker, initargs=(context, evaluate, str(markers)))
    with pool:
        futures = {pool.submit(_run_one, s): s for s in settings}
        for future in as_completed(futures):
            setting = futures[future]
            try:
                records[setting.id] = future.result()
                bar.update()
            except BrokenProcessPool:
                broken.append(setting)
    return sorted(broken, key=lambda s: s.id)


# --- the results table and the choice per group ---------------------------------------------------

GROUP_METRICS = ("tracking_rmse", "tracking_lag_ms", "servo_rmse", "lag_ms", "saturated_fraction",
                 "rate_limited_fraction", "jerk", "peak_force_ratio", "overshoots")
RETENTION_METRICS = ("blink_retention", "nod_onset_retention", "nod_amplitude_ratio")
PROBE_METRICS = ("blink_travel", "nod_amplitude", "nod_lag_ms")
OBJECTIVES = ("tracking_rmse", "jerk")  # the Pareto front and the knee are taken over these


def result_rows(grid: Grid, settings: list[Setting], records: dict[int, dict]) -> list[dict]:
    """One row per (group, setting of that group), each group's rows led by the current spec's."""
    params = sorted({k for s in settings for k in s.params})
    rows = []
    for g in grid.groups:
        for s in [settings[0]] + [s for s in settings if s.group == g.group]:
            rec = records[s.id]
            row = {"group": g.group, "setting": s.id, "label": s.label, "current": s.group is None}
            row.update({k: s.params.get(k, 1.0 if s.group is None and k.endswith("_scale") else None) for k in params})
            row.update(status=rec["status"], error=rec["error"], seconds=rec["seconds"])
            ok = rec["status"] == "ok"
            row.update({m: rec["groups"][g.group][m] if ok else None for m in GROUP_METRICS})
            row.update({m: rec["retention"][m] if ok else None for m in RETENTION_METRICS})
            row.update({m: rec["probes"][m] if ok else None for m in PROBE_METRICS})
            row["violations"] = rec["violations"] if ok else None
            rows.append(row)
    return rows


def infeasible_because(row: dict, current: dict, channels: tuple[str, ...]) -> list[str]:
    """Why a row of the group of `channels` may not be recommended (empty: feasible).

    The blink probe binds groups with an upper lid, the nod probe groups with head pitch; the blink
    retention floor is relaxed to the current spec's value where the current spec misses it.
    """
    if row["status"] != "ok":
        return [row["status"]]
    reasons = []
    if row["violations"]:
        reasons.append(f"{row['violations']} limit/rate violations")
    if set(channels) & set(BLINK_CHANNELS) and row["blink_travel"] is not None \
            and row["blink_travel"] < BLINK_TRAVEL_MIN:
        reasons.append(f"blink travel {row['blink_travel']:.0%} < {BLINK_TRAVEL_MIN:.0%}")
    if NOD_CHANNEL in channels and row["nod_amplitude"] is not None:
        if row["nod_amplitude"] < NOD_AMPLITUDE_MIN:
            reasons.append(f"nod amplitude {row['nod_amplitude']:.0%} < {NOD_AMPLITUDE_MIN:.0%}")
        if row["nod_lag_ms"] >= NOD_LAG_MAX_MS:
            reasons.append(f"nod lag {row['nod_lag_ms']:.0f} ms >= {NOD_LAG_MAX_MS:.0f} ms")
    if row["peak_force_ratio"] is not None and row["peak_force_ratio"] > FORCE_RATIO_MAX:
        reasons.append(f"peak force {row['peak_force_ratio']:.2f} of forcerange")
    if current["status"] == "ok" and row["overshoots"] > current["overshoots"]:
        reasons.append(f"{row['overshoots']} overshoots (current {current['overshoots']})")
    floor = BLINK_RETENTION_MIN if current.get("blink_retention") is None else min(BLINK_RETENTION_MIN, current["blink_retention"])
    if row["blink_retention"] is not None and row["blink_retention"] < floor:
        reasons.append(f"blink retention {row['blink_retention']:.0%} < {floor:.0%}")
    return reasons


def choose(rows: list[dict], channels: tuple[str, ...]) -> dict:
    """Mark one group's rows (feasible, pareto, recommended) and return the choice with its reason.

    Among feasible settings (fidelity probes pass, no force beyond forcerange, no more overshoots than
    the current spec, blinks kept), the Pareto front of tracking rmse against achieved jerk; the
    recommendation is the front's knee: the point nearest the ideal (best rmse, least jerk) with both
    axes scaled to the front's range (ties go to the current spec). A group the motions do not move
    (no channel with a lag, see runlog) keeps its current values.
    """
    current = rows[0]
    for row in rows:
        reasons = infeasible_because(row, current, channels)
        row["feasible"], row["infeasible_because"] = not reasons, "; ".join(reasons) or None
        row["pareto"] = row["recommended"] = False
    feasible = [r for r in rows if r["feasible"]]
    if current["status"] == "ok" and current["lag_ms"] is None:
        current["recommended"] = True
        return {"row": current, "front": [], "feasible": len(feasible),
                "why": "kept the current values: the motions do not move this group's channels"}
    if not feasible:
        current["recommended"] = True
        return {"row": current, "front": [], "feasible": 0,
                "why": "no feasible setting in the grid: kept the current values"
                       + (f" ({current['infeasible_because']})" if current["infeasible_because"] else "")}
    points = np.array([[r[m] for m in OBJECTIVES] for r in feasible], dtype=float)
    front = [r for r, on in zip(feasible, pareto_mask(points)) if on]
    for r in front:
        r["pareto"] = True
    chosen = front[knee_index(np.array([[r[m] for m in OBJECTIVES] for r in front], dtype=float))]
    chosen["recommended"] = True
    return {"row": chosen, "front": front, "feasible": len(feasible), "why": _why(chosen, current, len(front), len(feasible), channels)}


def _why(chosen: dict, current: dict, n_front: int, n_feasible: int, channels: tuple[str, ...]) -> str:
    head = ("kept the current values" if chosen["current"] else chosen["label"].split(": ", 1)[1])
    text = f"{head}: knee of the rmse-jerk front ({n_front} of {n_feasible} feasible settings on it); "

    def change(key):
        if chosen["current"] or current["status"] != "ok" or not current[key]:
            return ""
        return f" ({chosen[key] / current[key] - 1:+.0%})"

    text += (f"tracking rmse {100 * chosen['tracking_rmse']:.2f}% of span{change('tracking_rmse')}, "
             f"jerk {chosen['jerk']:.0f} span/s^3{change('jerk')}")
    if chosen["peak_force_ratio"] is not None:
        text += f", peak force {chosen['peak_force_ratio']:.2f} of forcerange"
    if set(channels) & set(BLINK_CHANNELS) and chosen["blink_travel"] is not None:
        text += f"; blink probe keeps {chosen['blink_travel']:.0%} of the lid travel"
    if NOD_CHANNEL in channels and chosen["nod_amplitude"] is not None:
        text += f"; nod probe keeps {chosen['nod_amplitude']:.0%} of the amplitude at {chosen['nod_lag_ms']:.0f} ms lag"
    return text


# --- the Pareto plots ------------------------------------------------------------------------------

def plot_group(ax, rows: list[dict], x_key: str, x_label: str, annotate: bool = False) -> None:
    """One panel: tracking rmse against `x_key` for one group; front, current spec and recommendation marked.

    With `annotate`, each front point is labelled with its setting (e.g. "limits ×1.5, kp ×2")."""
    ok = [r for r in rows if r["status"] == "ok" and r[x_key] is not None]
    if not ok:
        ax.text(0.5, 0.5, "no completed setting", ha="center", va="center", transform=ax.transAxes)
        return
    y = lambda rs: [100 * r["tracking_rmse"] for r in rs]  # noqa: E731
    x = lambda rs: [r[x_key] for r in rs]  # noqa: E731
    feasible = [r for r in ok if r["feasible"]]
    infeasible = [r for r in ok if not r["feasible"]]
    ax.scatter(x(feasible), y(feasible), s=22, color="0.55", label="feasible setting", zorder=2)
    ax.scatter(x(infeasible), y(infeasible), s=26, marker="x", color="tab:red", label="fails a check", zorder=2)
    if feasible:
        front_mask = pareto_mask(np.array([[r["tracking_rmse"], r[x_key]] for r in feasible]))
        front = sorted((r for r, on in zip(feasible, front_mask) if on), key=lambda r: r[x_key])
        ax.plot(x(front), y(front), "-", color="tab:blue", lw=1.5, label="Pareto front", zorder=3)
        for i, r in enumerate(front if annotate else ()):  # labels alternate above and below the line
            ax.annotate(r["label"].split(": ", 1)[-1], (r[x_key], 100 * r["tracking_rmse"]), fontsize=7,
                        xytext=(6, 5 if i % 2 == 0 else -11), textcoords="offset points", color="tab:blue")
    current = rows[0]
    if current["status"] == "ok" and current[x_key] is not None:
        fails = not current["feasible"]
        ax.scatter(x([current]), y([current]), s=170, marker="*", color="black", zorder=5,
                   edgecolors="tab:red" if fails else "black", linewidths=1.2,
                   label="current spec (fails a check)" if fails else "current spec")
    chosen = next((r for r in ok if r["recommended"]), None)
    if chosen is not None:
        ax.scatter(x([chosen]), y([chosen]), s=150, facecolors="none", edgecolors="tab:green", linewidths=2.2,
                   label="recommended", zorder=6)
    values = np.array(x(ok), dtype=float)
    if values.min() > 0 and values.max() / values.min() > 20:
        ax.set_xscale("log")
    ax.set_xlabel(x_label)
    ax.set_ylabel("tracking rmse (% of span)")
    ax.grid(True, alpha=0.3)


def _pyplot():
    """matplotlib's pyplot on the Agg backend (imported only where plots are drawn, not in workers)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_pareto(path: Path, rows: list[dict], group: str, choice: dict) -> None:
    """pareto_<group>.png: rmse vs achieved jerk and rmse vs peak force, with the reason for the choice."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), constrained_layout=True)
    plot_group(axes[0], rows, "jerk", "achieved jerk, rms (span / s³)", annotate=True)
    plot_group(axes[1], rows, "peak_force_ratio", "peak |force| / forcerange", annotate=True)
    axes[1].axvline(FORCE_RATIO_MAX, color="tab:red", lw=1, ls="--")
    axes[0].legend(fontsize=8, loc="best")
    failed = sum(r["status"] != "ok" for r in rows)
    fig.suptitle(f"{group}: tracking error against jerk and force ({len(rows) - 1} settings + current"
                 + (f"; {failed} did not run to the end)" if failed else ")"), fontsize=12)
    fig.text(0.5, -0.02, textwrap.fill("recommended: " + choice["why"], 150), ha="center", va="top", fontsize=8)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def plot_overview(path: Path, rows_by_group: dict[str, list[dict]]) -> None:
    """pareto.png: every group's rmse-jerk panel on one page."""
    plt = _pyplot()
    n = len(rows_by_group)
    cols = min(n, 4)
    fig, axes = plt.subplots((n + cols - 1) // cols, cols, figsize=(4.2 * cols, 3.7 * ((n + cols - 1) // cols)),
                             constrained_layout=True, squeeze=False)
    for ax, (group, rows) in zip(axes.flat, rows_by_group.items()):
        plot_group(ax, rows, "jerk", "achieved jerk (span / s³)")
        ax.set_title(group)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    legend = {}
    for ax in axes.flat:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(label, handle)
    fig.legend(legend.values(), legend.keys(), loc="outside lower center", ncol=len(legend), fontsize=9)
    fig.suptitle("realm-sim tune: tracking rmse against achieved jerk per channel group", fontsize=13)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)


# --- the whole command: validate, sweep, choose, write ---------------------------------------------

RESULTS_CSV = "results.csv"
RESULTS_JSON = "results.json"
RECOMMENDED_SPEC = "recommended_spec.yaml"
RECOMMENDATION_JSON = "recommendation.json"
GRID_FILE = "grid.yaml"


def prepare(motion_paths, spec_path=None, rules=None, grid_path=None, channels=None) -> tuple[SweepContext, Grid]:
    """Load and check everything a sweep needs; every problem is an InputError before any setting runs."""
    if not motion_paths:
        raise InputError("--motion: give at least one face-motion file")
    spec = load_spec(spec_path) if spec_path is not None else load_spec()
    rules = retarget.load_rules(rules, channels=spec.names) if rules is not None else None
    raw = load_grid(grid_path) if grid_path is not None else DEFAULT_GRID
    grid = parse_grid(raw, spec, channels, source=str(grid_path) if grid_path is not None else "built-in default")
    motions, names = [], []
    for path in motion_paths:
        motion = read_face_motion(path)
        if not motion.is_robot_preset:
            raise InputError(f"{path}: only the robot preset (52 ARKit blendshapes + head) drives the twin")
        try:  # rules and motion checked once, before the sweep
            ground(motion, spec, rules=rules)
        except InputError as err:
            raise InputError(f"{path}: {err}") from None
        motions.append(motion)
        names.append(str(path))
    twin = Twin(spec)
    groups = {g.group: g.channels for g in grid.groups}
    return SweepContext(spec=spec, motions=motions, motion_names=names, groups=groups,
                        gains=current_gains(twin), rules=rules), grid


def tune(motion_paths, out, *, spec_path=None, rules=None, grid_path=None, channels=None, workers: int = 1,
         overwrite: bool = False, progress: bool = True, evaluate=evaluate_setting) -> dict:
    """Sweep, choose per group, validate the recommended spec, and write the results folder `out`."""
    if workers < 1:
        raise InputError(f"--workers: must be at least 1, got {workers}")
    context, grid = prepare(motion_paths, spec_path, rules, grid_path, channels)
    settings = settings_for(grid)
    with output_folder(out, overwrite=overwrite, inputs=(*motion_paths, spec_path, rules, grid_path)) as folder:
        start = time.perf_counter()
        records = run_sweep(settings, context, workers=workers, evaluate=evaluate, progress=progress)
        sweep_s = time.perf_counter() - start
        rows = result_rows(grid, settings, records)
        by_group = {g.group: [r for r in rows if r["group"] == g.group] for g in grid.groups}
        choices = {group: choose(group_rows, context.groups[group]) for group, group_rows in by_group.items()}
        recommended = context.spec
        for group, choice in choices.items():
            row = choice["row"]
            if not row["current"]:
                s = settings[row["setting"]]
                recommended = apply_setting(recommended, context.groups[group], s.params, context.gains)
        validation = evaluate_setting(Setting(0, None, {}), replace(context, spec=recommended))
        header = _spec_header(context, choices, validation)
        save_spec(recommended, folder / RECOMMENDED_SPEC, header=header)
        load_spec(folder / RECOMMENDED_SPEC)  # what we wrote must load
        recommendation = {
            "spec": RECOMMENDED_SPEC, "base_spec": _shown(context.spec.path), "motions": context.motion_names,
            "groups": {group: {"setting": c["row"]["setting"], "label": c["row"]["label"],
                               "params": settings[c["row"]["setting"]].params, "why": c["why"],
                               "feasible_settings": c["feasible"], "front_settings": [r["setting"] for r in c["front"]],
                               "chosen": _metrics_of(c["row"]), "current": _metrics_of(by_group[group][0]),
                               "channels": {name: _channel_values(recommended[name]) for name in context.groups[group]}}
                       for group, c in choices.items()},
            "validation": {**validation, "passed": bool(validation["probes"]["passed"] and validation["violations"] == 0)},
        }
        _write_json(folder / RECOMMENDATION_JSON, recommendation)
        _write_csv(folder / RESULTS_CSV, rows)
        _write_json(folder / RESULTS_JSON, {
            "grid": grid.raw, "grid_source": grid.source, "motions": context.motion_names,
            "base_spec": _shown(context.spec.path), "workers": workers, "sweep_seconds": sweep_s,
            "settings": [{"id": s.id, "group": s.group, "params": s.params, "label": s.label, **records[s.id]}
                         for s in settings],
            "rows": rows, "thresholds": thresholds()})
        with atomic_path(folder / GRID_FILE) as tmp:
            tmp.write_text(f"# grid of this sweep ({grid.source})\n" + yaml.safe_dump(grid.raw, sort_keys=False))
        for group, group_rows in by_group.items():
            plot_pareto(folder / f"pareto_{group}.png", group_rows, group, choices[group])
        plot_overview(folder / "pareto.png", by_group)
    return recommendation


def thresholds() -> dict:
    """The checks a recommended setting passes, as stored beside the results."""
    return {"blink_travel_min": BLINK_TRAVEL_MIN, "nod_amplitude_min": NOD_AMPLITUDE_MIN,
            "nod_lag_max_ms": NOD_LAG_MAX_MS, "force_ratio_max": FORCE_RATIO_MAX,
            "blink_retention_min": BLINK_RETENTION_MIN, "objectives": list(OBJECTIVES)}


def _metrics_of(row: dict) -> dict:
    return {k: row[k] for k in GROUP_METRICS + RETENTION_METRICS + PROBE_METRICS}


def _channel_values(channel) -> dict:
    return {f: getattr(channel, f) for f in RATE_FIELDS + GAIN_FIELDS}


def _spec_header(context: SweepContext, choices: dict, validation: dict) -> str:
    probes = validation["probes"]
    lines = [f"Recommended channel spec written by `realm-sim tune` from {_shown(context.spec.path)}.",
             f"Motions: {', '.join(context.motion_names)}.",
             "Per group, the knee of the Pareto front of tracking rmse against achieved jerk among settings that",
             "pass the fidelity checks (docs/tuning.md); recommendation.json holds the numbers."]
    for group, c in choices.items():
        lines += textwrap.wrap(f"{group}: {c['why']}", 100, subsequent_indent="    ")
    lines.append(f"Validation of this whole spec: blink travel {probes['blink_travel']:.0%}, nod amplitude "
                 f"{probes['nod_amplitude']:.0%}, nod lag {probes['nod_lag_ms']:.0f} ms, "
                 f"{'passed' if probes['passed'] else 'FAILED'}; {validation['violations']} violations.")
    return "\n".join(lines)


def _shown(path) -> str:
    """A path as written into results: relative to the working directory when it lies inside it."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _write_json(path: Path, obj) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(_jsonable(obj), indent=2) + "\n")


def _write_csv(path: Path, rows: list[dict]) -> None:
    columns = list(rows[0])
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=columns)
            writer.writeheader()
            for row in rows:
                writer.writerow({k: ("" if v is None else f"{v:.6g}" if isinstance(v, float) else v)
                                 for k, v in row.items()})
