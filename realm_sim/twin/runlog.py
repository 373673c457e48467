"""The run folder: command stream, tracking log and summary, with violations counted apart from the limiter.

Files (docs/design.md, "Run folder"): `motion.npz` (when the run came from face motion), `commands.npz`
(`channels`, `commands` ticks x C, `rate_hz`: the channel-space format `play` replays), `tracking.csv`
(servo rate: `time`, then per channel `<name>.target`, `<name>.command`, `<name>.achieved`,
`<name>.force`) and `summary.json`. Write them into the temporary folder of
`realm_sim.atomic.output_folder` so that a crash leaves nothing behind.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from realm_sim.atomic import atomic_path, load_npz, save_npz, write_json
from realm_sim.errors import InputError
from realm_sim.motion import FaceMotion, save_motion_npz
from realm_sim.spec import ChannelSpec
from realm_sim.twin.sim import SimResult

# A command may leave [q_min, q_max] by this fraction of the span (float rounding), no more.
RANGE_TOLERANCE = 1e-9
# Finite differences may exceed v_max dt, a_max dt^2, j_max dt^3 by this relative amount (the limiter's
# own numerical slack), plus float64 rounding of the k-th difference: 2^k * 4 eps * (max|u| + 1).
RATE_RTOL = 1e-6
# Tracking thresholds, as fractions of the channel's span.
OVERSHOOT_FRACTION = 0.01  # achieved beyond [q_min, q_max] by more than this counts as an overshoot
RATE_LIMITED_FRACTION = 0.01  # |command - target| beyond this counts as a rate-limited tick
MOVING_FRACTION = 0.01  # a command whose peak-to-peak is below this does not move: lag_ms is null
MAX_LAG_S = 0.25  # lag search window, both signs
# The closing summary's saturation warning: a frame counts as clamped for it when its target lay beyond
# [q_min, q_max] by more than CLAMP_MARGIN of the span (a target touching a bound by a hair does not), and a
# channel clamped so in more than SATURATION_WARN of the frames is warned of.
CLAMP_MARGIN = 0.01
SATURATION_WARN = 0.05

COMMANDS_FILE = "commands.npz"
TRACKING_FILE = "tracking.csv"
SUMMARY_FILE = "summary.json"
MOTION_FILE = "motion.npz"
_LIMITS = (("velocity", "v_max", 1), ("acceleration", "a_max", 2), ("jerk", "j_max", 3))


# --- the command stream ------------------------------------------------------------------------

def save_commands(path: str | os.PathLike, commands: np.ndarray, spec: ChannelSpec, rate_hz: float) -> None:
    """Write a command stream (ticks x C, spec order, channel units) as a channel-space `.npz`."""
    save_npz(path, {"channels": np.array(spec.names), "commands": np.asarray(commands, dtype=np.float64),
                    "rate_hz": np.float64(rate_hz)})


def load_commands(path: str | os.PathLike, spec: ChannelSpec) -> np.ndarray:
    """Read a channel-space `.npz` and return its commands (ticks x C) in spec order.

    The file is already in robot units, so it must be exact: all of the spec's channels (any order, no
    unknown or repeated name), `commands` of shape ticks x channels with at least one tick, finite
    values inside [q_min, q_max] up to RANGE_TOLERANCE of the span, and `rate_hz` equal to the spec's
    servo rate (a stream at another rate is refused, not resampled: resampling would change its rate
    limits). Every error names the file and the first offending tick and channel.
    """
    path = Path(path)
    arrays = load_npz(path)
    for key in ("channels", "commands", "rate_hz"):
        if key not in arrays:
            raise InputError(f"{path}: missing array '{key}' (a channel-space file has channels, commands, rate_hz)")
    names = arrays["channels"]
    if names.ndim != 1 or names.dtype.kind not in "US":
        raise InputError(f"{path}: 'channels' must be a 1-D array of channel names")
    names = [str(n) for n in names]
    for name in names:
        if name not in spec.names:
            raise InputError(f"{path}: unknown channel '{name}' (not in {spec.path or 'the spec'})")
    if len(set(names)) != len(names):
        raise InputError(f"{path}: channel '{next(n for n in names if names.count(n) > 1)}' appears twice")
    missing = [n for n in spec.names if n not in names]
    if missing:
        raise InputError(f"{path}: channel '{missing[0]}' is missing ({len(missing)} of {len(spec)} missing)")
    commands = arrays["commands"]
    if commands.ndim != 2 or commands.shape[1] != len(names) or commands.shape[0] == 0:
        raise InputError(f"{path}: 'commands' must be ticks x {len(names)} with at least one tick, "
                         f"got shape {commands.shape}")
    if commands.dtype.kind not in "fiu":
        raise InputError(f"{path}: 'commands' must be numeric, got {commands.dtype}")
    rate = arrays["rate_hz"]
    if rate.shape not in ((), (1,)) or rate.dtype.kind not in "fiu" or not np.isfinite(rate).all():
        raise InputError(f"{path}: 'rate_hz' must be one finite number, got {rate!r}")
    servo_hz = spec.timing.servo_hz
    if abs(float(rate.reshape(())) - servo_hz) > 1e-9 * servo_hz:
        raise InputError(f"{path}: rate_hz = {float(rate.reshape(()))} Hz, but the spec's servo rate is "
                         f"{servo_hz} Hz (resample the stream or pass a spec with that servo rate)")
    commands = commands.astype(np.float64)[:, [names.index(n) for n in spec.names]]
    bad = np.argwhere(~np.isfinite(commands))
    if len(bad):
        tick, j = bad[0]
        raise InputError(f"{path}: tick {tick}, channel {spec.names[j]}: command is not finite ({commands[tick, j]})")
    lo, hi, span = spec.vector("q_min"), spec.vector("q_max"), spec.vector("q_max") - spec.vector("q_min")
    bad = np.argwhere((commands < lo - RANGE_TOLERANCE * span) | (commands > hi + RANGE_TOLERANCE * span))
    if len(bad):
        tick, j = bad[0]
        raise InputError(f"{path}: tick {tick}, channel {spec.names[j]}: command {commands[tick, j]:.9g} is "
                         f"outside [q_min, q_max] = [{lo[j]:g}, {hi[j]:g}]")
    return commands


# --- violations: counted from the stream alone, independent of the limiter -------------------------

@dataclass(frozen=True)
class Violations:
    """(tick, channel) samples of a command stream beyond the spec's range or rate limits."""

    limit: int  # outside [q_min, q_max] by more than RANGE_TOLERANCE of the span
    velocity: int  # |Δu| > v_max dt
    acceleration: int  # |Δ²u| > a_max dt²
    jerk: int  # |Δ³u| > j_max dt³
    first: dict  # kind -> {"tick", "channel", "value", "limit"} of the first violation, or None

    @property
    def rate(self) -> int:
        return self.velocity + self.acceleration + self.jerk

    def as_dict(self) -> dict:
        return {"limit": self.limit, "velocity": self.velocity, "acceleration": self.acceleration,
                "jerk": self.jerk, "first": self.first,
                "tolerance": {"range_fraction_of_span": RANGE_TOLERANCE, "rate_relative": RATE_RTOL}}


def count_violations(commands: np.ndarray, spec: ChannelSpec, rate_hz: float,
                     start: np.ndarray | None = None) -> Violations:
    """Count range and rate violations of `commands` (ticks x C, spec order) at `rate_hz`.

    Rates are backward finite differences: velocity Δu/dt, acceleration Δ²u/dt², jerk Δ³u/dt³, each
    compared with v_max, a_max, j_max (a jerk-, acceleration- and velocity-limited trajectory sampled
    at dt has finite differences that are averages of its derivative, so they obey the same bounds).
    With `start` (positions, e.g. the twin's home q0) the stream is taken to begin at rest there, so a
    jump from home at tick 0 counts too. A violation found by the k-th difference is attributed to its
    latest tick.
    """
    u = np.asarray(commands, dtype=np.float64)
    names = spec.names
    lo, hi = spec.vector("q_min"), spec.vector("q_max")
    tol = RANGE_TOLERANCE * (hi - lo)
    counts, first = {}, {}
    below, above = u < lo - tol, u > hi + tol
    bad = below | above
    counts["limit"] = int(bad.sum())
    first["limit"] = None
    if counts["limit"]:
        t, j = np.argwhere(bad)[0]
        first["limit"] = {"tick": int(t), "channel": names[j], "value": float(u[t, j]),
                          "limit": float(lo[j] if below[t, j] else hi[j])}
    pad = 0
    if start is not None:
        pad = 3
        u = np.vstack([np.repeat(np.asarray(start, dtype=np.float64)[None, :], pad, axis=0), u])
    dt = 1.0 / rate_hz
    rounding = 4 * np.finfo(np.float64).eps * (np.abs(u).max(axis=0) + 1.0)
    for kind, field, order in _LIMITS:
        limit = spec.vector(field)
        diff = np.abs(np.diff(u, order, axis=0))
        bad = diff > limit * dt**order * (1 + RATE_RTOL) + 2**order * rounding
        counts[kind] = int(bad.sum())
        first[kind] = None
        if counts[kind]:
            i, j = np.argwhere(bad)[0]
            first[kind] = {"tick": int(i + order - pad), "channel": names[j],
                           "value": float(diff[i, j] / dt**order), "limit": float(limit[j])}
    return Violations(first=first, **counts)


# --- tracking metrics ------------------------------------------------------------------------------

def lag_s(command: np.ndarray, achieved: np.ndarray, rate_hz: float,
          max_lag_s: float = MAX_LAG_S) -> float | None:
    """Delay of `achieved` behind `command` (one channel), positive when achieved lags; None when the
    velocities never correlate positively (nothing moves) or the stream is under 6 ticks.

    The lag is the peak of the cross-correlation of the two velocities (first differences), searched
    within ±max_lag_s (the command's velocity, less max_lag_s at each end, slid along the achieved
    velocity, so every lag sums over the same ticks) and refined below one tick by a parabola through
    the peak and its neighbours.
    """
    cmd_v, ach_v = np.diff(command), np.diff(achieved)
    if len(cmd_v) < 5:
        return None
    max_lag = max(1, min(round(max_lag_s * rate_hz), (len(cmd_v) - 1) // 4))
    # The command's middle against every shift of the achieved: each lag sums over the same samples.
    corr = np.correlate(ach_v, cmd_v[max_lag:len(cmd_v) - max_lag], mode="valid")
    lags = np.arange(-max_lag, max_lag + 1)
    i = int(np.argmax(corr))
    if not corr[i] > 0:
        return None
    shift = 0.0
    if 0 < i < len(corr) - 1:
        left, mid, right = corr[i - 1], corr[i], corr[i + 1]
        curvature = left - 2 * mid + right
        if curvature < 0:
            shift = 0.5 * (left - right) / curvature
    return float((lags[i] + shift) / rate_hz)


def _ms(seconds: float | None) -> float | None:
    return None if seconds is None else 1e3 * seconds


def _force_ratio(force: np.ndarray, force_limit: np.ndarray) -> list[float | None]:
    """Peak |force| over the force limit in the force's direction, per channel (None: no limit)."""
    limit = np.asarray(force_limit, dtype=np.float64)
    if limit.ndim == 1:
        limit = np.stack([-np.abs(limit), np.abs(limit)], axis=1)
    ratios = []
    for j in range(force.shape[1]):
        lo, hi = limit[j]
        f = force[:, j]
        if not (np.isfinite(lo) and np.isfinite(hi)) or lo >= 0 or hi <= 0:
            ratios.append(None)
            continue
        ratios.append(float(max(f.max(initial=0.0) / hi, f.min(initial=0.0) / lo)))
    return ratios


def saturation(saturated: np.ndarray, spec: ChannelSpec, excess: np.ndarray | None = None) -> dict:
    """The summary's `saturation`: per channel the share of frames clamped by more than CLAMP_MARGIN of the
    span (`excess`, frames x C: how far each target lay beyond the range, channel units), and the channels
    clamped so in more than SATURATION_WARN of the frames. Without `excess`, every frame the clamp changed
    counts (margin null)."""
    saturated = np.asarray(saturated, dtype=bool)
    clamped = saturated
    if excess is not None:
        excess = np.asarray(excess, dtype=np.float64)
        if excess.shape != saturated.shape:
            raise ValueError(f"excess has shape {excess.shape}, saturated {saturated.shape}")
        clamped = saturated & (excess > CLAMP_MARGIN * (spec.vector("q_max") - spec.vector("q_min")))
    fraction = clamped.mean(axis=0) if len(clamped) else np.zeros(len(spec))
    clamped_fraction = {name: float(f) for name, f in zip(spec.names, fraction)}
    return {"margin_fraction_of_span": None if excess is None else CLAMP_MARGIN, "warn_fraction": SATURATION_WARN,
            "clamped_fraction": clamped_fraction,
            "warnings": [name for name, f in clamped_fraction.items() if f > SATURATION_WARN]}


def summarize(result: SimResult, spec: ChannelSpec, *, target: np.ndarray, saturated: np.ndarray,
              fps: float, force_limit: np.ndarray, commands: np.ndarray | None = None,
              excess: np.ndarray | None = None) -> dict:
    """The summary.json content: violations of `commands` (default: result.command), per-channel
    tracking metrics of `result` against its command, and the `saturation` of `saturated` and `excess`."""
    commands = result.command if commands is None else commands
    rate = result.servo_hz
    lo, hi = spec.vector("q_min"), spec.vector("q_max")
    span = hi - lo
    violations = count_violations(commands, spec, rate, start=spec.vector("q0"))
    error = result.achieved - result.command
    beyond = ((result.achieved < lo - OVERSHOOT_FRACTION * span)
              | (result.achieved > hi + OVERSHOOT_FRACTION * span))
    rate_limited = np.abs(result.command - target) > RATE_LIMITED_FRACTION * span
    saturated = np.asarray(saturated, dtype=bool)
    force_ratio = _force_ratio(result.force, force_limit)
    jerk = np.diff(result.achieved, 3, axis=0) * rate**3
    command_jerk = np.diff(result.command, 3, axis=0) * rate**3
    channels = {}
    for j, name in enumerate(spec.names):
        moves = np.ptp(result.command[:, j]) >= MOVING_FRACTION * span[j]
        channels[name] = {
            "rmse": float(np.sqrt(np.mean(error[:, j] ** 2))),
            "max_abs_error": float(np.abs(error[:, j]).max()),
            "lag_ms": _ms(lag_s(result.command[:, j], result.achieved[:, j], rate)) if moves else None,
            "saturated_fraction": float(saturated[:, j].mean()) if len(saturated) else 0.0,
            "rate_limited_fraction": float(rate_limited[:, j].mean()),
            "peak_force_ratio": force_ratio[j],
            "jerk_rms": float(np.sqrt(np.mean(jerk[:, j] ** 2))) if len(jerk) else 0.0,
            "command_jerk_rms": float(np.sqrt(np.mean(command_jerk[:, j] ** 2))) if len(jerk) else 0.0,
            "overshoots": int(beyond[:, j].sum()),
        }
    return {
        "fps": float(fps),
        "servo_hz": float(rate),
        "frames": int(len(saturated)) if len(saturated) else int(np.ceil(result.ticks * fps / rate)),
        "ticks": result.ticks,
        "duration_s": result.ticks / rate,
        "limit_violations": violations.limit,
        "rate_violations": violations.rate,
        "violations": violations.as_dict(),
        "overshoots": int(beyond.sum()),
        "saturation": saturation(saturated, spec, excess),
        "channels": channels,
    }


def _percent(fraction: float) -> str:
    return "0%" if fraction == 0 else "<0.1%" if fraction < 5e-4 else f"{100 * fraction:.1f}%"


def format_limits(summary: dict) -> list[str]:
    """Closing-summary lines: the channels the clamp saturated and the limiter held back, each with its
    share of the run, and a warning line per channel of `saturation.warnings`."""
    channels, sat = summary["channels"], summary["saturation"]
    margin, clamped = sat["margin_fraction_of_span"], sat["clamped_fraction"]
    by_margin = f"by more than {margin:.0%} of the span" if margin is not None else None

    def shares(key: str, bracket: bool = False) -> str:
        ranked = sorted(((c[key], n) for n, c in channels.items() if c[key] > 0), reverse=True)
        return ", ".join(f"{n} {_percent(f)}" + (f" [{_percent(clamped[n])}]" if bracket else "")
                         for f, n in ranked) or "none"

    head = "saturated (target clamped at its range" + (f"; [{by_margin}]" if by_margin else "") + ")"
    lines = [f"{head}, share of frames: {shares('saturated_fraction', bracket=by_margin is not None)}",
             f"rate-limited (command more than {RATE_LIMITED_FRACTION:.0%} of the span from its target), "
             f"share of ticks: {shares('rate_limited_fraction')}"]
    for name in sat["warnings"]:
        lines.append(f"warning: {name} saturated for {_percent(clamped[name])} of the run (target beyond its range"
                     + (f" {by_margin}" if by_margin else "") + f"; over {sat['warn_fraction']:.0%} warns)")
    return lines


# --- the folder ----------------------------------------------------------------------------------

def write_tracking(path: str | os.PathLike, result: SimResult, target: np.ndarray, names) -> None:
    """tracking.csv: `time`, then per channel target, command, achieved, force, one row per tick."""
    columns = np.stack([target, result.command, result.achieved, result.force], axis=2)  # ticks x C x 4
    table = np.column_stack([result.time_s, columns.reshape(result.ticks, -1)])
    header = ",".join(["time"] + [f"{n}.{kind}" for n in names
                                  for kind in ("target", "command", "achieved", "force")])
    with atomic_path(path) as tmp:
        np.savetxt(tmp, table, fmt="%.10g", delimiter=",", header=header, comments="")


def write_run(folder: str | os.PathLike, result: SimResult, spec: ChannelSpec, *, fps: float,
              force_limit: np.ndarray, target: np.ndarray | None = None,
              saturated: np.ndarray | None = None, motion: FaceMotion | None = None,
              source: str | None = None, excess: np.ndarray | None = None) -> dict:
    """Write motion.npz (if `motion`), commands.npz, tracking.csv and summary.json into `folder`.

    `target` is the clamped stream before the limiter (default: the command itself, as for a
    channel-space input); `saturated` is frames x C, True where the clamp changed a frame's target
    (default: none); `excess` (frames x C, channel units) how far each target lay beyond the range before
    the clamp, for the saturation warning (`saturation`). Violations are counted from commands.npz as read
    back from disk. Returns the summary.
    """
    folder = Path(folder)
    target = result.command if target is None else np.asarray(target, dtype=np.float64)
    if target.shape != result.command.shape:
        raise ValueError(f"target has shape {target.shape}, command {result.command.shape}")
    if saturated is None:
        saturated = np.zeros((int(np.ceil(result.ticks * fps / result.servo_hz)), len(spec)), dtype=bool)
    if motion is not None:
        save_motion_npz(folder / MOTION_FILE, motion)
    save_commands(folder / COMMANDS_FILE, result.command, spec, result.servo_hz)
    commands_read_back = load_npz(folder / COMMANDS_FILE)["commands"]
    write_tracking(folder / TRACKING_FILE, result, target, spec.names)
    summary = summarize(result, spec, target=target, saturated=saturated, fps=fps,
                        force_limit=force_limit, commands=commands_read_back, excess=excess)
    if source is not None:
        summary = {"source": str(source), **summary}
    write_json(summary, folder / SUMMARY_FILE)
    return summary
