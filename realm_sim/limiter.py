"""Safety stage: clamp targets to [q_min, q_max], then Ruckig at the servo rate (v, a, j per channel, no synchronisation).

`Limiter` is the streaming form: `push(position, velocity, acceleration)` takes one frame's target
state and returns that frame's servo ticks, one Ruckig update per tick; `limit` runs it over a whole
clip, so offline and streaming paths share this code. Frame k's target is the smoothed state at the
frame's start; during the frame's ticks Ruckig is steered to that state carried one frame ahead
(p + v T + a T^2 / 2, v + a T, a), so that the command is where the motion is at the end of the frame.
Carrying the acceleration as well as the velocity matters: without it a jerk-limited, time-optimal
planner overshoots a moving target and falls into a limit cycle (docs/grounding.md).

Ruckig's free edition ignores position limits, so the limiter keeps the command inside itself:
  1. targets are clamped; velocity and acceleration are zeroed where the clamp acted or where they
     point out of the range at a bound;
  2. near a bound, a target whose one-frame coast plus a jerk-limited stop would leave the range
     loses its acceleration and has its velocity capped (`safe_state`);
  3. each frame's commands, and the stop that the frame's final state still needs, are checked; a
     channel that would leave the range (momentum carrying it past a target near a bound) has the
     frame re-run from its start, told to stop short of its target (Ruckig's own `position_extrema`
     can miss such an overshoot, so the ticks are checked);
  4. a final clip guards the output and counts how often it acted (`guard_count`); the property
     tests show it never acts (tests/test_limiter.py).
Ruckig results other than Working/Finished raise `InputError`.
"""

from __future__ import annotations

import numpy as np
from ruckig import InputParameter, OutputParameter, Result, Ruckig, RuckigError, Synchronization

from realm_sim.errors import InputError
from realm_sim.spec import ChannelSpec

_OK = (Result.Working, Result.Finished)
_REPLANS = 4  # attempts per frame to keep a channel that would overshoot a bound inside


def clamp(position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray, q_min: np.ndarray,
          q_max: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(position, velocity, acceleration, clamp-changed mask): clamped, with the derivatives zeroed where
    the clamp acted or where they point out of the range at a bound."""
    position = np.asarray(position, float)
    velocity, acceleration = np.asarray(velocity, float), np.asarray(acceleration, float)
    clamped = np.clip(position, q_min, q_max)
    saturated = np.abs(clamped - position) > 1e-9 * (q_max - q_min)  # rounding noise at a bound is not clamping
    at_max, at_min = clamped >= q_max, clamped <= q_min
    stop_v = saturated | (at_max & (velocity > 0)) | (at_min & (velocity < 0))
    stop_a = stop_v | (at_max & (acceleration > 0)) | (at_min & (acceleration < 0))
    return clamped, np.where(stop_v, 0.0, velocity), np.where(stop_a, 0.0, acceleration), saturated


def braking_distance(speed: np.ndarray, a_max: np.ndarray, j_max: np.ndarray) -> np.ndarray:
    """Distance of a jerk-limited stop from `speed` at zero acceleration."""
    v = np.abs(speed)
    return np.where(v <= a_max ** 2 / j_max, v * np.sqrt(v / j_max), 0.5 * v * (v / a_max + a_max / j_max))


def stopping_distance(velocity: np.ndarray, acceleration: np.ndarray, a_max: np.ndarray,
                      j_max: np.ndarray) -> np.ndarray:
    """Signed distance (an upper bound) a jerk-limited stop from (velocity, acceleration) travels."""
    v, a = np.asarray(velocity, float), np.asarray(acceleration, float)
    pushing = np.where(a * v > 0, np.abs(a), 0.0)  # acceleration still speeding the motion up
    t1 = pushing / j_max
    ramp = np.abs(v) * t1 + pushing * t1 ** 2 / 2
    return np.sign(v) * (ramp + braking_distance(np.abs(v) + pushing ** 2 / (2 * j_max), a_max, j_max))


def braking_velocity(distance: np.ndarray, a_max: np.ndarray, j_max: np.ndarray) -> np.ndarray:
    """The largest speed (at zero acceleration) from which a jerk-limited stop fits in `distance`."""
    d = np.maximum(np.asarray(distance, float), 0.0)
    short = np.cbrt(d * d * j_max)  # the stop never reaches a_max: d = v sqrt(v / j)
    long = -a_max ** 2 / (2 * j_max) + np.sqrt(a_max ** 4 / (4 * j_max ** 2) + 2 * a_max * d)
    return np.where(d <= a_max ** 3 / j_max ** 2, short, long)


class Limiter:
    """Per-channel jerk-limited tracking of frame targets at the servo rate (one Ruckig, Synchronization.No)."""

    def __init__(self, spec: ChannelSpec, fps: float, initial: np.ndarray | None = None):
        self.spec = spec
        self.q_min, self.q_max = spec.vector("q_min"), spec.vector("q_max")
        self.v_max, self.a_max, self.j_max = (spec.vector(k) for k in ("v_max", "a_max", "j_max"))
        for key, values in (("v_max", self.v_max), ("a_max", self.a_max), ("j_max", self.j_max)):
            bad = np.flatnonzero(~(np.isfinite(values) & (values > 0)))
            if len(bad):
                raise InputError(f"{spec.path}: channel {spec.names[bad[0]]}: {key} = {values[bad[0]]} "
                                 "cannot be met (must be a positive finite number)")
        ratio = spec.timing.servo_hz / fps
        if not (np.isfinite(ratio) and ratio >= 1 and abs(ratio - round(ratio)) < 1e-9 * ratio):
            raise InputError(f"{spec.path}: servo rate {spec.timing.servo_hz:g} Hz is not a whole multiple "
                             f"of the motion's {fps:g} fps")
        self.fps, self.ticks_per_frame = float(fps), int(round(ratio))
        self.frame_s, self.dt_s = 1.0 / self.fps, 1.0 / spec.timing.servo_hz
        n = len(spec)
        self._ruckig = Ruckig(n, self.dt_s)
        self._input, self._output = InputParameter(n), OutputParameter(n)
        self._input.synchronization = Synchronization.No
        self._input.max_velocity = self.v_max.tolist()
        self._input.max_acceleration = self.a_max.tolist()
        self._input.max_jerk = self.j_max.tolist()
        start = spec.vector("q0") if initial is None else np.clip(np.asarray(initial, float), self.q_min, self.q_max)
        self._input.current_position = start.tolist()
        self._input.current_velocity = [0.0] * n
        self._input.current_acceleration = [0.0] * n
        self._set_ruckig_target(start.tolist(), [0.0] * n, [0.0] * n)
        tolerance = 1e-9 * (self.q_max - self.q_min)  # floating-point noise at a bound is not a violation
        self._lo, self._hi = (self.q_min - tolerance).tolist(), (self.q_max + tolerance).tolist()
        self._tick = 0
        self.guard_count = 0  # (tick, channel) entries the final clip changed

    def safe_state(self, position: np.ndarray, velocity: np.ndarray,
                   acceleration: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Velocity and acceleration for a target at `position` such that coasting one frame with them and
        then stopping (a_max, j_max) stays inside the range; also within Ruckig's kinematic limits.
        Elementwise over the last axis (C), so it serves one frame or a whole clip (T x C)."""
        v_max = self.v_max * (1 - 1e-6)  # a hair inside, so rounding never puts a target over a limit
        a = np.clip(acceleration, -self.a_max, self.a_max)
        v = np.clip(velocity, -v_max, v_max)
        # Ruckig needs a target it can reach and leave within v_max: |v| + a^2 / (2 j) <= v_max.
        a_room = np.sqrt(2 * self.j_max * np.maximum(v_max - np.abs(v), 0.0)) * (1 - 1e-6)
        a = np.clip(a, -a_room, a_room)
        t = self.frame_s
        v_end = v + a * t
        travel = v * t + 0.5 * a * t * t
        stop = braking_distance(v_end, self.a_max, self.j_max)
        up = np.maximum(travel, 0.0) + np.where(v_end > 0, stop, 0.0)
        down = np.maximum(-travel, 0.0) + np.where(v_end < 0, stop, 0.0)
        unsafe = (up > self.q_max - position) | (down > position - self.q_min)
        gap = np.where(v > 0, self.q_max - position, position - self.q_min)
        cap = np.minimum(np.minimum(gap / (2 * t), braking_velocity(gap / 2, self.a_max, self.j_max)), self.v_max)
        return np.where(unsafe, np.clip(v, -cap, cap), v), np.where(unsafe, 0.0, a)

    def targets(self, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray):
        """Frame target states (at each frame's start; C or T x C) -> (clamped position, clamp-changed mask,
        Ruckig target = the state one frame ahead, clamped and made safe: position, velocity, acceleration)."""
        position, velocity, acceleration, saturated = clamp(position, velocity, acceleration,
                                                            self.q_min, self.q_max)
        t = self.frame_s
        ahead, v_ahead, a_ahead, _ = clamp(position + velocity * t + 0.5 * acceleration * t * t,
                                           velocity + acceleration * t, acceleration, self.q_min, self.q_max)
        v_ahead, a_ahead = self.safe_state(ahead, v_ahead, a_ahead)
        return position, saturated, ahead, v_ahead, a_ahead

    def set_target(self, position: np.ndarray, velocity: np.ndarray,
                   acceleration: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Streaming, tick by tick: set one frame's target, then call `update()` once per tick.
        Returns (clamped position, clamp-changed mask). `push` also re-runs a frame that would leave
        the range; `set_target` + `update` leave that to the final clip of `guard`."""
        position, saturated, *ruckig_target = self.targets(position, velocity, acceleration)
        self._set_ruckig_target(*(x.tolist() for x in ruckig_target))
        return position, saturated

    def _set_ruckig_target(self, position, velocity, acceleration) -> None:
        self._input.target_position = list(position)
        self._input.target_velocity = list(velocity)
        self._input.target_acceleration = list(acceleration)

    def run_frame(self, position, velocity, acceleration) -> np.ndarray:
        """Steer Ruckig to one (already safe) target state for one frame's ticks -> unguarded commands.

        A channel whose ticks would leave the range, or whose state at the frame's end could no longer
        stop inside it, has the frame re-run from its start, told to stop short of its target."""
        self._set_ruckig_target(position, velocity, acceleration)
        start = (list(self._input.current_position), list(self._input.current_velocity),
                 list(self._input.current_acceleration), self._tick)
        for attempt in range(_REPLANS):
            block = np.array(self._ticks(self.ticks_per_frame))
            stop = stopping_distance(np.array(self._input.current_velocity),
                                     np.array(self._input.current_acceleration), self.a_max, self.j_max)
            end = np.array(self._input.current_position)
            above = np.maximum(block.max(axis=0), end + np.maximum(stop, 0)) - self._hi
            below = self._lo - np.minimum(block.min(axis=0), end + np.minimum(stop, 0))
            outside = (above > 0) | (below > 0)
            if not outside.any() or attempt == _REPLANS - 1:
                break
            target = np.array(self._input.target_position)
            target = np.clip(target - 2 * np.maximum(above, 0) + 2 * np.maximum(below, 0), self.q_min, self.q_max)
            velocity = np.where(outside, 0.0, self._input.target_velocity)
            acceleration = np.where(outside, 0.0, self._input.target_acceleration)
            self._set_ruckig_target(target.tolist(), velocity.tolist(), acceleration.tolist())
            (self._input.current_position, self._input.current_velocity,
             self._input.current_acceleration, self._tick) = start
        return block

    def guard(self, command: np.ndarray) -> np.ndarray:
        """The final clip; counts entries it moved by more than 1e-9 of the channel's span."""
        guarded = np.clip(command, self.q_min, self.q_max)
        self.guard_count += int(np.count_nonzero(np.abs(guarded - command) > 1e-9 * (self.q_max - self.q_min)))
        return guarded

    def push(self, position: np.ndarray, velocity: np.ndarray,
             acceleration: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Streaming: one frame's target state -> (commands ticks x C, clamp-changed mask C)."""
        _, saturated, *ruckig_target = self.targets(position, velocity, acceleration)
        return self.guard(self.run_frame(*(x.tolist() for x in ruckig_target))), saturated

    def update(self) -> list[float]:
        """One servo tick: one Ruckig update; returns the unguarded command (C)."""
        return self._ticks(1)[0]

    def _ticks(self, count: int) -> list[list[float]]:
        """`count` Ruckig updates (one per tick), each passing its output on as the next input state."""
        update, inp, out = self._ruckig.update, self._input, self._output
        rows = []
        try:
            for _ in range(count):
                result = update(inp, out)
                if result not in _OK:
                    raise InputError(f"{self.spec.path}: Ruckig failed at tick {self._tick} ({result.name}); "
                                     "check the channel limits v_max, a_max, j_max")
                out.pass_to_input(inp)
                rows.append(out.new_position)
                self._tick += 1
        except RuckigError as err:
            raise InputError(f"{self.spec.path}: Ruckig refused the input at tick {self._tick} ({err})") from None
        return rows


def limit(position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray, spec: ChannelSpec,
          fps: float, initial: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """Offline: frame target states (T x C each) -> (commands T*ticks_per_frame x C, saturated T x C, guard count).

    The same `Limiter` as streaming; the per-frame target preparation is done for all frames at once."""
    limiter = Limiter(spec, fps, initial)
    _, saturated, *ruckig_target = limiter.targets(position, velocity, acceleration)
    blocks = [limiter.run_frame(p, v, a) for p, v, a in zip(*(x.tolist() for x in ruckig_target))]
    return limiter.guard(np.concatenate(blocks)), saturated, limiter.guard_count
