"""Safety stage: clamp targets to [q_min, q_max], then Ruckig at the servo rate (v, a, j per channel; the
moving channels time-synchronised to arrive at each frame's end, the held ones not).

The target between two frames is the quintic Hermite segment that joins their smoothed states
(position, velocity and acceleration): a continuous target at the servo rate (`push` returns it per
tick, the tracking log's `target`). During a frame Ruckig is steered to the segment's end, so the
command passes through each frame's state when the motion does. Ruckig extrapolates a reached target
with its velocity and acceleration, so a channel with loose limits that arrived early would run ahead
of the motion and have to turn back: the moving channels share one plan, time-synchronised with a
minimum duration of one frame, so each arrives exactly at the frame's end on the profile it would have
alone (where one cannot, the others are planned so, together or one by one); the held and the slow
channels share one unsynchronised plan, so a slow channel never slows a blink. Most frames need only one
Ruckig plan for all channels, the moving ones time-synchronised and the held ones not
(`per_dof_synchronization`): where it lasts exactly one frame its profiles are those of the two plans
(Ruckig stretches the synchronised channels only to a slower unsynchronised one). Carrying velocity and
acceleration matters: without them a jerk-limited, time-optimal planner overshoots a moving target
(docs/grounding.md). The plans are sampled at the ticks (`Trajectory.at_time`), which is what one
Ruckig update per tick returns, without solving them again.

`Limiter` is the streaming form: `push(position, velocity, acceleration)` takes the state the target
reaches at the end of the next frame and returns that frame's servo ticks; `limit` runs the same
per-frame steering over a whole clip (the segment of frame k joins frames k and k+1), doing the steps
that do not depend on the command (target states, segments, the final clip) for all frames at once with
the same elementwise code, so offline and streaming give the same commands.

Ruckig's free edition ignores position limits, so the limiter keeps the command inside itself:
  1. targets are clamped; velocity and acceleration are zeroed where the clamp acted or where they
     point out of the range at a bound;
  2. near a bound, a target whose one-frame coast plus a jerk-limited stop would leave the range
     loses its acceleration and has its velocity capped (`Limiter.safe_state`);
  3. each frame's commands, and the stop that the frame's final state still needs, are checked; a
     channel that would leave the range (momentum carrying it past a target near a bound) has the
     frame re-run from its start, told to stop short of its target (Ruckig's own `position_extrema`
     can miss such an overshoot, so the ticks are checked). Offline, a frame checks in line only its
     channels near a bound, and the check of all channels runs over 30 frames at once; from a frame
     that fails it the frames are played again, checked in full, so offline equals streaming;
  4. a final clip guards the output and counts how often it acted (`guard_count`); the property
     tests show it never acts (tests/test_limiter.py).
Where Ruckig cannot plan at all even after holding a channel, `InputError` is raised.
"""

from __future__ import annotations

from itertools import chain
from math import sqrt
from operator import itemgetter
from typing import NamedTuple

import numpy as np
from ruckig import (
    InputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
    Trajectory,
)

from realm_sim.errors import InputError
from realm_sim.spec import ChannelSpec

_OK = (Result.Working, Result.Finished)
_REPLANS = 4  # attempts per frame to keep a channel that would overshoot a bound inside
_MOVING = 1e-3  # a target moving less than this fraction of the span per frame counts as held
_NEAR = 0.01  # offline, a channel whose target is this fraction of its span from a bound is checked every frame
_CHECK_FRAMES = 30  # offline, the range check of all channels runs over this many frames at once


def clamp_excess(position: np.ndarray, q_min: np.ndarray, q_max: np.ndarray) -> np.ndarray:
    """How far (channel units) each position lies beyond [q_min, q_max]; 0 inside."""
    position = np.asarray(position, float)
    return np.maximum(q_min - position, 0.0) + np.maximum(position - q_max, 0.0)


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
    return np.where(v * j_max <= a_max * a_max, v * np.sqrt(v / j_max), 0.5 * v * (v / a_max + a_max / j_max))


def stopping_distance(velocity: np.ndarray, acceleration: np.ndarray, a_max: np.ndarray,
                      j_max: np.ndarray) -> np.ndarray:
    """Signed distance (an upper bound) a jerk-limited stop from (velocity, acceleration) travels; at zero
    velocity, the way the acceleration is pushing."""
    v, a = np.asarray(velocity, float), np.asarray(acceleration, float)
    direction = np.sign(np.where(v != 0, v, a))
    pushing = np.maximum(a * direction, 0.0)  # acceleration still speeding the motion up
    ramp_s = pushing / j_max  # ramping it down to zero, the speed rises to `peak`
    peak = np.abs(v) + 0.5 * pushing * ramp_s
    return direction * (ramp_s * peak + braking_distance(peak, a_max, j_max))


def _stopping_distance_1(v: float, a: float, a_max: float, j_max: float) -> float:
    """`stopping_distance` of one channel in Python floats (the same operations), for the per-frame check of a
    few channels, where numpy's per-call cost would dominate; tests/test_limiter.py keeps the two equal."""
    toward = v if v != 0 else a
    direction = 1.0 if toward > 0 else -1.0 if toward < 0 else 0.0
    pushing = max(a * direction, 0.0)
    ramp_s = pushing / j_max
    peak = abs(v) + 0.5 * pushing * ramp_s
    braking = (peak * sqrt(peak / j_max) if peak * j_max <= a_max * a_max  # `braking_distance`
               else 0.5 * peak * (peak / a_max + a_max / j_max))
    return direction * (ramp_s * peak + braking)


def braking_velocity(distance: np.ndarray, a_max: np.ndarray, j_max: np.ndarray) -> np.ndarray:
    """The largest speed (at zero acceleration) from which a jerk-limited stop fits in `distance`."""
    d = np.maximum(np.asarray(distance, float), 0.0)
    short = np.cbrt(d * d * j_max)  # the stop never reaches a_max: d = v sqrt(v / j)
    long = -a_max ** 2 / (2 * j_max) + np.sqrt(a_max ** 4 / (4 * j_max ** 2) + 2 * a_max * d)
    return np.where(d <= a_max ** 3 / j_max ** 2, short, long)


class _Goal(NamedTuple):
    """A frame's end state (lists over channels) and which channels move toward it or are held."""

    position: list[float]
    velocity: list[float]
    acceleration: list[float]
    moving: tuple[int, ...]
    held: tuple[int, ...]
    sync: list[Synchronization]  # per channel: Time where moving, No where held (the frame's one plan)


class Limiter:
    """Per-channel jerk-limited tracking of frame targets at the servo rate (Ruckig; the moving channels
    time-synchronised to each frame's end, the held and slow ones not)."""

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
        self._tick_s = [i * self.dt_s for i in range(1, self.ticks_per_frame + 1)]  # command times in a frame
        n = len(spec)
        self._all = tuple(range(n))
        self._ruckigs: dict[int, Ruckig] = {}  # by number of channels planned together
        self._plans: dict[tuple, tuple] = {}  # by (channels, synchronised): Ruckig, its input, plan, picker
        self._frame: list[tuple[tuple[int, ...], Trajectory]] = []  # this frame's plans, by channel set (`_steer`)
        self._unscramble: dict[tuple, tuple] = {}  # channel order of a frame's plans -> back to spec order
        self._sync: dict[tuple, tuple] = {}  # moving channels -> (held ones, per-channel synchronisation)
        self._blocked: set[int] = set()  # moving channels that last could not arrive at a frame's end (`_arrivals`)
        self._one_plan_missed = False  # whether last frame's one plan of all channels did not last one frame (`_steer`)
        start = spec.vector("q0") if initial is None else np.clip(np.asarray(initial, float), self.q_min, self.q_max)
        self._current = (tuple(start.tolist()), (0.0,) * n, (0.0,) * n)  # the command's state (p, v, a)
        self._state = [start, np.zeros(n), np.zeros(n)]  # the target's state at the next frame's start
        self._held_travel = _MOVING * (self.q_max - self.q_min)  # per frame, at most
        tolerance = 1e-9 * (self.q_max - self.q_min)  # floating-point noise at a bound is not a violation
        self._lo, self._hi = self.q_min - tolerance, self.q_max + tolerance
        self._q_min, self._q_max = self.q_min.tolist(), self.q_max.tolist()
        self._margin = (1e-8 * (self.q_max - self.q_min)).tolist()  # beyond Ruckig's rounding at a bound (re-runs)
        self._check_limits = list(zip(*(x.tolist() for x in (  # per channel, for `_near_inside`
            self._lo, self._hi, self.a_max, self.j_max))))
        self._tick = 0
        self._reruns = 0  # frames re-run to stay inside the range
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

    def frame_states(self, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray):
        """Frame target states (C or T x C) -> (position, velocity, acceleration, clamp-changed mask): clamped
        and made safe, as every state the target passes through."""
        position, velocity, acceleration, saturated = clamp(position, velocity, acceleration,
                                                            self.q_min, self.q_max)
        velocity, acceleration = self.safe_state(position, velocity, acceleration)
        return position, velocity, acceleration, saturated

    def start(self, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray) -> np.ndarray:
        """Set the target's state at the start of the first frame (default: `initial` at rest); returns
        its clamp-changed mask. The command itself still starts from `initial` at rest."""
        *self._state, saturated = self.frame_states(position, velocity, acceleration)
        return saturated

    @property
    def at_rest(self) -> bool:
        """Whether the command and the target are still and at the same place: holding the command then
        for any number of ticks is a valid continuation (the live loop re-times its frames so)."""
        p, v, a = (np.asarray(x) for x in self._current)
        span = self.q_max - self.q_min
        still = np.abs(v).max() <= 1e-9 * span.max() and np.abs(a).max() <= 1e-9 * span.max()
        return bool(still and not self._state[1].any() and not self._state[2].any()
                    and (np.abs(self._state[0] - p) <= 1e-9 * span).all())

    @property
    def command_position(self) -> np.ndarray:
        """Where the command is now (C)."""
        return np.array(self._current[0], dtype=float)

    def rest_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The state to push when no new target comes (the live watchdog): where the last frame's target
        comes to rest if it stops now with a jerk-limited stop, at rest (so the command never turns back)."""
        p, v, a = self._state
        stop = np.clip(p + stopping_distance(v, a, self.a_max, self.j_max), self.q_min, self.q_max)
        return stop, np.zeros_like(stop), np.zeros_like(stop)

    def push(self, position: np.ndarray, velocity: np.ndarray,
             acceleration: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Play one frame whose target ends at this state -> (commands, targets: ticks x C each; mask C).

        The target runs along the segment from the previous frame's end (or `start`'s state) to this state."""
        *end, saturated = self.frame_states(position, velocity, acceleration)
        targets = self.targets(self._state, end)
        self._state = end
        return self.guard(self._run_frame(self._goals(*(x[None] for x in end))[0])), targets, saturated

    def targets(self, start, end) -> np.ndarray:
        """The servo-rate target of frames from `start` to `end` states ((p, v, a), C or T x C each): the
        segments at the frames' ticks, clamped -> ticks x C (or T x ticks x C)."""
        tick_s = np.arange(self.ticks_per_frame) * self.dt_s
        positions = _segment_positions(start, end, tick_s, self.frame_s)
        return np.clip(positions, self.q_min, self.q_max, out=positions)

    def _goals(self, position, velocity, acceleration) -> list[_Goal]:
        """Frame end states (T x C each, clamped and safe) -> per frame, what `_run_frame` steers to."""
        t = self.frame_s
        moving = np.abs(velocity) * t + 0.5 * np.abs(acceleration) * t * t > self._held_travel
        return [self._goal(p, v, a, m) for p, v, a, m in
                zip(position.tolist(), velocity.tolist(), acceleration.tolist(), _channel_sets(moving))]

    def _goal(self, position: list[float], velocity: list[float], acceleration: list[float],
              moving: tuple[int, ...]) -> _Goal:
        """A frame's end state and the channels that move toward it (the others are held)."""
        if moving not in self._sync:
            held = tuple(k for k in self._all if k not in moving)
            self._sync[moving] = held, [Synchronization.No if k in held else Synchronization.Time for k in self._all]
        return _Goal(position, velocity, acceleration, moving, *self._sync[moving])

    def _run_frame(self, goal: _Goal, near: tuple[int, ...] | None = None) -> np.ndarray:
        """Steer Ruckig through one frame to its end state -> unguarded commands (ticks x C).

        Ruckig is steered to the segment's end, to arrive at the frame's end (`_steer`); steering to points
        inside the frame was tried and is worse: a channel whose limits bind then chases a nearby state
        with the motion's velocity, which needs a run-up (moving away first). A channel whose ticks would
        leave the range, or whose state at the frame's end could no longer stop inside it (`_excess`), has the
        frame re-run from its start, told to stop short of the segment's end. Given `near` (offline), only those
        channels are checked here (`_near_inside`), and all of them where one fails, as streaming does; the caller
        checks all of them later (`_run_clip`)."""
        start, start_tick = self._current, self._tick
        for attempt in range(_REPLANS):
            self._steer(goal)
            block = self._ticks()
            if near is not None and self._near_inside(block, near):
                break
            _, v, a = self._current
            above, below = (x[0].tolist() for x in self._excess(block[None], np.array(v), np.array(a)))
            outside = [k for k in self._all if above[k] > 0 or below[k] > 0]
            if not outside or attempt == _REPLANS - 1:
                break
            position, velocity, acceleration = (list(x) for x in goal[:3])
            for k in outside:  # a target short of the bound by twice the excess, at rest (so held)
                short = (position[k] - (2 * above[k] + self._margin[k] if above[k] > 0 else 0.0)
                         + (2 * below[k] + self._margin[k] if below[k] > 0 else 0.0))
                position[k] = min(max(short, self._q_min[k]), self._q_max[k])
                velocity[k] = acceleration[k] = 0.0
            goal = self._goal(position, velocity, acceleration, tuple(k for k in goal.moving if k not in outside))
            self._current, self._tick = start, start_tick
            self._reruns += 1
        return block

    def _excess(self, blocks: np.ndarray, velocity: np.ndarray,
                acceleration: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """How far frames' commands (F x ticks x C), or the stops that their final states (velocity, acceleration:
        F x C) still need, go above and below the range -> (above, below), F x C each, <= 0 where inside."""
        reach = blocks[:, -1] + stopping_distance(velocity, acceleration, self.a_max, self.j_max)
        above = np.maximum(blocks.max(axis=1), reach) - self._hi
        below = self._lo - np.minimum(blocks.min(axis=1), reach)
        return above, below

    def _near_inside(self, block: np.ndarray, near: tuple[int, ...]) -> bool:
        """Whether `_excess` is <= 0 for the `near` channels, one channel at a time in Python floats, which is
        cheaper than numpy for a few channels."""
        _, velocity, acceleration = self._current
        for k in near:
            lo, hi, a_max, j_max = self._check_limits[k]
            ticks = block[:, k].tolist()
            reach = ticks[-1] + _stopping_distance_1(velocity[k], acceleration[k], a_max, j_max)
            if max(max(ticks), reach) - hi > 0 or lo - min(min(ticks), reach) > 0:
                return False
        return True

    def _run_clip(self, goals: list[_Goal], near: list[tuple[int, ...]]) -> np.ndarray:
        """Offline: play the frames -> unguarded commands (frames x ticks x C), the same as `push` would.

        Frames are played in windows of `_CHECK_FRAMES`, each frame checking in line only its channels `near` a
        bound; then `_excess` of all channels is computed for the window at once. From the first frame that fails
        it (which `_run_frame` would have re-run), the rest of the window is played again checked in full, and so
        are the next windows while they re-run frames (such frames come in runs)."""
        blocks, in_full = [], False
        for first in range(0, len(goals), _CHECK_FRAMES):
            window = range(first, min(first + _CHECK_FRAMES, len(goals)))
            if in_full:
                reruns = self._reruns
                blocks += [self._run_frame(goals[k]) for k in window]
                in_full = self._reruns > reruns
                continue
            starts, velocity, acceleration = [], [], []  # per frame: the command's state at its start, at its end
            for k in window:
                starts.append((self._current, self._tick))
                blocks.append(self._run_frame(goals[k], near[k]))
                velocity.append(self._current[1])
                acceleration.append(self._current[2])
            above, below = self._excess(np.array(blocks[first:]), np.array(velocity, dtype=float),
                                        np.array(acceleration, dtype=float))
            failed = np.flatnonzero(np.maximum(above, below).max(axis=1) > 0)
            if len(failed):
                self._current, self._tick = starts[failed[0]]
                del blocks[first + failed[0]:]
                blocks += [self._run_frame(goals[k]) for k in window[failed[0]:]]
                in_full = True
        return np.array(blocks)

    def guard(self, command: np.ndarray) -> np.ndarray:
        """The final clip; counts entries it moved by more than 1e-9 of the channel's span."""
        guarded = np.clip(command, self.q_min, self.q_max)
        self.guard_count += int(np.count_nonzero(np.abs(guarded - command) > 1e-9 * (self.q_max - self.q_min)))
        return guarded

    def _steer(self, goal: _Goal) -> None:
        """Plan the frame (into `_frame`, plans for channel sets that partition the channels): channels that can
        reach the goal within the frame arrive exactly at its end; the others go as fast as their limits
        allow, unsynchronised.

        Ruckig extrapolates a reached target with its velocity and acceleration, so a channel with loose
        limits that arrived early would run ahead of the motion (and have to come back). Ruckig's time
        synchronisation cannot help when it covers all channels: it stretches the synchronised channels to the
        slowest one. So the moving channels are time-synchronised with a minimum duration of one frame; each
        channel's profile is then the one it would have alone, since they all arrive exactly then. First one
        plan of all channels is tried, the held ones unsynchronised in it; it is kept where it lasts exactly
        one frame (else an unsynchronised channel stretched the others), and the moving channels get a plan
        of their own otherwise. Where one cannot arrive then, the channels that could arrive within the frame
        (`_arrivals`) are each planned alone to arrive exactly then; one for which no profile of exactly that
        duration exists is left to the unsynchronised plan, without its target acceleration, so that the
        extrapolation keeps its velocity within v_max. A target that barely moves is held, so arriving early is
        harmless; it stays in the unsynchronised plan. Most frames need just the one plan; those that do not come
        in runs, so after a frame whose one plan did not last one frame, the next is first planned without it
        (`_split_frame`)."""
        t, target = self.frame_s, goal[:3]
        frame = self._split_frame(goal) if self._one_plan_missed else None
        if frame is not None:
            self._frame = frame
            return
        plan = self._plan(self._all, target, t, goal.sync)  # one plan, the moving channels synchronised
        self._one_plan_missed = plan is None or plan.duration > t
        if not self._one_plan_missed:
            self._frame = [(self._all, plan)]
            return
        durations = plan.independent_min_durations if plan is not None else None
        late = durations is not None and any(durations[k] > t for k in goal.moving)
        if not goal.moving:
            frame = self._with_rest([], target, goal.held)
        elif not late and (arrive := self._plan(goal.moving, target, t)) is None:
            frame = None
        elif not late and arrive.duration <= t:  # a held channel is slow
            frame = self._with_rest([(goal.moving, arrive)], target, goal.held)
        else:  # some channel cannot arrive then: those that could arrive within the frame, together or alone
            if not late:
                durations = dict(zip(goal.moving, arrive.independent_min_durations))
            frame = self._with_rest(*self._arrivals(goal.moving, durations, target))
        self._frame = frame if frame is not None else self._corner_frame(goal)

    def _split_frame(self, goal: _Goal) -> list | None:
        """The plans `_steer` makes where the frame's one plan does not last one frame, found without planning it;
        None where it would (or where Ruckig cannot plan), so that `_steer` plans it.

        Ruckig synchronises the moving channels to the same duration in the one plan as in their own plan (the
        held ones, unsynchronised, do not take part), and plans each unsynchronised channel as it would alone:
        so the one plan lasts longer than a frame exactly where the moving channels' plan does, or where the held
        channels' plan does. The held channels' plan, much the cheaper, is made first: where it lasts at most a
        frame, the one plan is planned, since it then fits where the moving channels' plan does."""
        t, target = self.frame_s, goal[:3]
        if not goal.moving:  # the one plan is then the unsynchronised plan of all channels, at least a frame long
            shared = self._plan(self._all, target)
            return [(self._all, shared)] if shared is not None and shared.duration > t else None
        if not self._blocked.isdisjoint(goal.moving) and (frame := self._still_blocked(goal)) is not None:
            return frame
        rest = self._plan(goal.held, target) if goal.held else None
        if goal.held and (rest is None or rest.duration <= t):
            return None
        arrive = self._plan(goal.moving, target, t)
        if arrive is None:
            return None
        if arrive.duration > t:  # some channel cannot arrive then (its minimum duration, as in the one plan)
            durations = dict(zip(goal.moving, arrive.independent_min_durations))
            return self._with_rest(*self._arrivals(goal.moving, durations, target))
        return [(goal.held, rest), (goal.moving, arrive)] if goal.held else None

    def _still_blocked(self, goal: _Goal) -> list | None:
        """`_split_frame`'s plans where a channel that last could not arrive exactly at the frame's end (`_blocked`)
        still cannot, found without the moving channels' plan: those channels planned alone, then the other moving
        channels together (the moving channels' plan would fail, and `_arrivals` make these plans); None where
        each of them can arrive now or Ruckig cannot plan one, so that `_split_frame` plans the moving channels."""
        t, target = self.frame_s, goal[:3]
        min_s, stuck = {}, []  # per channel tried alone: its minimum duration; those that cannot arrive then
        for k in goal.moving:
            if k in self._blocked:
                plan = self._plan((k,), target, t)
                if plan is None:
                    return None
                min_s[k] = plan.independent_min_durations[0]
                if plan.duration > t * (1 + 1e-9):  # as `_arrivals` decides it
                    stuck.append(k)
        if not stuck:
            return None
        others = tuple(k for k in goal.moving if k not in stuck)
        together = self._plan(others, target, t) if others else None
        if others and together is None:
            return None
        if together is not None and together.duration > t:  # another channel cannot arrive either
            min_s.update(zip(others, together.independent_min_durations))
            return self._with_rest(*self._arrivals(goal.moving, min_s, target))
        self._blocked = set(stuck)
        acceleration = list(target[2])
        for k in stuck:
            if min_s[k] <= t:  # it could arrive within the frame, not exactly at its end
                acceleration[k] = 0.0
        return self._with_rest([(others, together)] if others else [], (target[0], target[1], acceleration))

    def _arrivals(self, moving: tuple[int, ...], min_s, target) -> tuple[list, tuple]:
        """Plans for the `moving` channels that can arrive exactly at the frame's end, each as it would alone
        (together where they can) -> (plans, target without the acceleration of the channels that could arrive
        within the frame (`min_s`: minimum durations by channel) but not exactly at its end).

        A plan of several channels that arrives then shows that each of them can. So the channels that could not
        last time (`_blocked`; such channels come in runs) are tried alone first, then the others with those that
        can arrive now together; one by one where that fails."""
        t = self.frame_s
        early = tuple(k for k in moving if min_s[k] <= t)
        arrive = {k for k in early if k in self._blocked and self._arrives_alone(k, target)}
        likely = tuple(k for k in early if k not in self._blocked or k in arrive)
        together = (self._plan(likely, target, t)  # unless it is the moving channels' plan, known to fail
                    if likely and len(likely) < len(moving) else None)
        if together is not None and together.duration <= t:
            arrive = set(likely)
        else:
            together, likely = None, ()
            arrive |= {k for k in early if k not in self._blocked and self._arrives_alone(k, target)}
        alone = tuple(k for k in early if k in arrive)
        self._blocked = set(moving) - arrive
        if len(arrive) < len(early):
            acceleration = list(target[2])
            for k in early:
                if k not in arrive:
                    acceleration[k] = 0.0
            target = target[0], target[1], acceleration
        if not alone:
            return [], target
        if alone != likely:
            together = self._plan(alone, target, t)
        if together is not None and together.duration <= t:
            return [(alone, together)], target
        return [((k,), self._plan((k,), target, t)) for k in alone], target

    def _arrives_alone(self, channel: int, target) -> bool:
        """Whether `channel` alone can arrive exactly at the frame's end (up to rounding)."""
        plan = self._plan((channel,), target, self.frame_s)
        return plan is not None and plan.duration <= self.frame_s * (1 + 1e-9)

    def _with_rest(self, arrivals: list, target, rest: tuple[int, ...] | None = None) -> list | None:
        """`arrivals` and the unsynchronised plan of the other channels (`rest`, when known) to `target`; None
        where Ruckig cannot plan them."""
        if rest is None:
            arrived = {k for channels, _ in arrivals for k in channels}
            rest = tuple(k for k in self._all if k not in arrived)
        if not rest:
            return arrivals
        shared = self._plan(rest, target)
        return None if shared is None else [(rest, shared)] + arrivals

    def _corner_frame(self, goal: _Goal) -> list:
        """The frame's plans where Ruckig has numerical corners (tiny moves between tiny states) it cannot plan:
        the channels concerned have their target's acceleration dropped, or else are held where they are
        (`_plannable`); raises if Ruckig still cannot plan."""
        p, v, a = (np.array(x) for x in goal[:3])
        plan = self._plannable(p, v, a)
        durations = plan.independent_min_durations
        moving = self._goals(p[None], v[None], a[None])[0].moving
        arrivals, target = self._arrivals(moving, durations, (p.tolist(), v.tolist(), a.tolist()))
        frame = self._with_rest(arrivals, target)
        if frame is None:
            p, v, a = (np.array(x) for x in target)
            self._plannable(p, v, a)
            frame = self._with_rest(arrivals, (p.tolist(), v.tolist(), a.tolist()))
        if frame is None:
            raise InputError(f"{self.spec.path}: Ruckig cannot plan to the target at tick {self._tick}; "
                             "check the channel limits v_max, a_max, j_max")
        return frame

    def _plannable(self, p, v, a) -> Trajectory:
        """All channels' unsynchronised plan to the target (p, v, a); channels Ruckig cannot plan have their
        target's acceleration dropped, or else are held where they are (in place in p, v, a)."""
        plan = self._plan(self._all, (p.tolist(), v.tolist(), a.tolist()))
        if plan is not None:
            return plan
        for k in range(len(p)):
            for target in ((p[k], v[k], a[k]), (p[k], v[k], 0.0), (self._current[0][k], 0.0, 0.0)):
                p[k], v[k], a[k] = target
                if self._plan((k,), (p, v, a)) is not None:
                    break
        plan = self._plan(self._all, (p.tolist(), v.tolist(), a.tolist()))
        if plan is None:
            raise InputError(f"{self.spec.path}: Ruckig cannot plan to the target at tick {self._tick}; "
                             "check the channel limits v_max, a_max, j_max")
        return plan

    def _plan(self, channels: tuple[int, ...], target, minimum_s: float | None = None,
              sync: list[Synchronization] | None = None) -> Trajectory | None:
        """Ruckig's plan for `channels` from their current state to `target` ((p, v, a) over all channels):
        unsynchronised, or time-synchronised and at least `minimum_s` long when given; None where Ruckig
        cannot plan it. Inputs and plan are kept per channel set (a plan stays valid until that set is planned
        again)."""
        key = (channels, minimum_s is not None, sync is not None)
        kept = self._plans.get(key)
        if kept is None:
            count = len(channels)
            if count not in self._ruckigs:
                self._ruckigs[count] = Ruckig(count, self.dt_s)
            inp = InputParameter(count)
            inp.synchronization = Synchronization.No if minimum_s is None else Synchronization.Time
            inp.minimum_duration = minimum_s
            pick = None if channels == self._all else itemgetter(*channels) if count > 1 else (
                lambda x, k=channels[0]: (x[k],))
            inp.max_velocity, inp.max_acceleration, inp.max_jerk = (
                x.tolist() if pick is None else pick(x.tolist()) for x in (self.v_max, self.a_max, self.j_max))
            kept = self._plans[key] = self._ruckigs[count], inp, Trajectory(count), pick
        ruckig, inp, plan, pick = kept
        if sync is not None:
            inp.per_dof_synchronization = sync
        position, velocity, acceleration = self._current
        target_position, target_velocity, target_acceleration = target
        if pick is not None:
            position, velocity, acceleration = pick(position), pick(velocity), pick(acceleration)
            target_position, target_velocity, target_acceleration = (
                pick(target_position), pick(target_velocity), pick(target_acceleration))
        inp.current_position, inp.current_velocity, inp.current_acceleration = position, velocity, acceleration
        inp.target_position, inp.target_velocity, inp.target_acceleration = (
            target_position, target_velocity, target_acceleration)
        try:
            return plan if ruckig.calculate(inp, plan) in _OK else None
        except RuckigError:
            return None

    def _ticks(self) -> np.ndarray:
        """The frame's plans sampled at its servo ticks -> ticks x C (what one Ruckig update per tick returns,
        without solving the plans again); their last state becomes the current state."""
        self._tick += self.ticks_per_frame
        if len(self._frame) == 1:  # one plan: all channels, in spec order
            at_time = self._frame[0][1].at_time
            rows = [at_time(t)[0] for t in self._tick_s[:-1]]
            self._current = at_time(self._tick_s[-1])
            rows.append(self._current[0])
            return np.array(rows, dtype=float)
        order = tuple(chain.from_iterable(channels for channels, _ in self._frame))
        if order not in self._unscramble:
            inverse = np.argsort(order)
            self._unscramble[order] = inverse, itemgetter(*inverse.tolist())
        inverse, pick = self._unscramble[order]
        rows, last = None, None  # per tick, the plans' positions joined in plan order; the final (p, v, a)
        for _, plan in self._frame:
            at_time = plan.at_time
            plan_rows = [at_time(t)[0] for t in self._tick_s[:-1]]
            plan_last = at_time(self._tick_s[-1])
            plan_rows.append(plan_last[0])
            if rows is None:
                rows, last = plan_rows, plan_last
            else:
                rows = [row + more for row, more in zip(rows, plan_rows)]
                last = [state + more for state, more in zip(last, plan_last)]
        self._current = tuple(pick(state) for state in last)
        return np.array(rows, dtype=float)[:, inverse]


def limit(position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray, spec: ChannelSpec,
          fps: float, initial: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Offline: frame target states (T x C each) -> (commands, targets: T*ticks_per_frame x C each;
    saturated T x C; guard count).

    The same `Limiter` as streaming, its per-frame steps done for all frames at once where they do not depend
    on the command (target states, segments, the final clip, and the range check, `_run_clip`): frame k's
    segment joins frames k and k+1; the last frame's ends at its state carried one frame on along its own
    quadratic (p + v T + a T^2 / 2, v + a T, a)."""
    limiter = Limiter(spec, fps, initial)
    position, velocity, acceleration = (np.asarray(x, float) for x in (position, velocity, acceleration))
    t = limiter.frame_s
    last = (position[-1] + velocity[-1] * t + 0.5 * acceleration[-1] * t * t,
            velocity[-1] + acceleration[-1] * t, acceleration[-1])
    p, v, a, saturated = limiter.frame_states(np.vstack([position, last[0]]), np.vstack([velocity, last[1]]),
                                              np.vstack([acceleration, last[2]]))
    targets = limiter.targets((p[:-1], v[:-1], a[:-1]), (p[1:], v[1:], a[1:]))
    near = np.minimum(p - limiter.q_min, limiter.q_max - p) < _NEAR * (limiter.q_max - limiter.q_min)
    near = _channel_sets(near[:-1] | near[1:])  # at the frame's start or end
    commands = limiter._run_clip(limiter._goals(p[1:], v[1:], a[1:]), near).reshape(-1, len(spec))
    return limiter.guard(commands), targets.reshape(-1, len(spec)), saturated[:-1], limiter.guard_count


def _channel_sets(mask: np.ndarray) -> list[tuple[int, ...]]:
    """Per row of a T x C mask, the channels where it is set."""
    keys = [row.tobytes() for row in np.packbits(mask, axis=1)]
    sets = {}
    for i, key in enumerate(keys):
        if key not in sets:
            sets[key] = tuple(np.flatnonzero(mask[i]).tolist())
    return [sets[key] for key in keys]


def _segment_positions(start, end, t_s: np.ndarray, duration_s: float) -> np.ndarray:
    """Positions at times t_s (K) of the quintic Hermite curves joining states start and end ((p, v, a), each
    C or T x C) over one frame of duration T, with p, v, a matching at both ends -> K x C (or T x K x C)."""
    (p0, v0, a0), (p1, v1, a1), T = start, end, duration_s
    d = p1 - p0 - v0 * T - 0.5 * a0 * T * T
    e = v1 - v0 - a0 * T
    f = a1 - a0
    c3 = (10 * d - 4 * e * T + 0.5 * f * T * T) / T ** 3
    c4 = (-15 * d + 7 * e * T - f * T * T) / T ** 4
    c5 = (6 * d - 3 * e * T + 0.5 * f * T * T) / T ** 5
    t = np.asarray(t_s, float)[:, None]
    p0, v0, half_a0, c3, c4, c5 = (np.asarray(c)[..., None, :] for c in (p0, v0, 0.5 * a0, c3, c4, c5))
    positions = t * c5  # Horner's scheme in place: p0 + t (v0 + t (a0 / 2 + t (c3 + t (c4 + t c5))))
    for c in (c4, c3, half_a0, v0, p0):
        positions += c
        if c is not p0:
            positions *= t
    return positions
