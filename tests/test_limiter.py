"""Safety stage: clamp + Ruckig keeps every command inside its range and rate limits, for any finite input."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.ndimage import gaussian_filter1d

from realm_sim import grounding
from realm_sim.errors import InputError
from realm_sim.grounding import limiter
from realm_sim.motion import FaceMotion
from realm_sim.spec import load_spec

SPEC = load_spec()
Q_MIN, Q_MAX, Q0 = SPEC.vector("q_min"), SPEC.vector("q_max"), SPEC.vector("q0")
V_MAX, A_MAX, J_MAX = SPEC.vector("v_max"), SPEC.vector("a_max"), SPEC.vector("j_max")
DT = 1.0 / SPEC.timing.servo_hz
# Stated numerical tolerance for the finite-difference checks: relative 1e-6 of the limit plus the
# rounding noise of a k-th difference of values of order 1 (1e-12 / dt^k).
REL = 1e-6


def assert_safe(command: np.ndarray, start: np.ndarray = Q0) -> None:
    """Range, and |Δu|/dt <= v_max, |Δ²u|/dt² <= a_max, |Δ³u|/dt³ <= j_max per tick (rest before tick 0)."""
    assert np.all(command >= Q_MIN) and np.all(command <= Q_MAX)
    u = np.vstack([np.tile(start, (3, 1)), command])  # at rest at `start` before the first tick
    for k, limit in ((1, V_MAX), (2, A_MAX), (3, J_MAX)):
        rate = np.abs(np.diff(u, n=k, axis=0)) / DT ** k
        worst = (rate / (limit * (1 + REL) + 1e-12 / DT ** k)).max()
        assert worst <= 1.0, f"finite-difference derivative {k} exceeds its limit by {worst:.6f}x"


# Subnormals are left out: a library loaded earlier in the test session (compiled with fast-math) can switch
# the CPU to flush them to zero, which hypothesis refuses to generate under.
finite = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, allow_infinity=False, allow_subnormal=False,
                   width=64)
unit_heavy = st.one_of(st.floats(0.0, 1.0, allow_subnormal=False), st.sampled_from([0.0, 1.0, -5.0, 30.0, 1e4, -1e4]),
                       finite)


@st.composite
def motions(draw, max_frames=36):
    frames = draw(st.integers(1, max_frames))
    x = draw(arrays(np.float64, (frames, 52), elements=unit_heavy))
    head = draw(arrays(np.float64, (frames, 3),
                       elements=st.one_of(st.floats(-0.6, 0.6, allow_subnormal=False), finite)))
    fps = draw(st.sampled_from([30.0, 60.0]))
    return FaceMotion(x, head, fps)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(motions())
def test_any_finite_motion_gives_safe_commands(motion):
    g = grounding.ground(motion, SPEC)
    assert g.command.shape == (motion.frames * g.ticks_per_frame, len(SPEC))
    assert np.all(np.isfinite(g.command))
    assert np.all(g.target >= Q_MIN) and np.all(g.target <= Q_MAX)
    assert_safe(g.command)
    assert g.guard_count == 0  # the final clip is a safety net that never had to act


@settings(max_examples=25, deadline=None)
@given(arrays(np.float64, (24, len(SPEC)), elements=finite), arrays(np.float64, (24, len(SPEC)), elements=finite),
       arrays(np.float64, (24, len(SPEC)), elements=finite))
def test_limiter_alone_with_wild_target_states(position, velocity, acceleration):
    command, _, saturated, guard = limiter.limit(position, velocity, acceleration, SPEC, 30.0)
    assert_safe(command)
    assert guard == 0
    assert np.array_equal(saturated, (position < Q_MIN - 1e-9) | (position > Q_MAX + 1e-9))


def test_binding_limiter_lags_target_and_stays_inside():
    """A square wave between the bounds at 5 Hz is far faster than any limit: the command lags."""
    frames, fps = 60, 30.0
    t = np.arange(frames)
    position = np.where(((t // 3) % 2 == 0)[:, None], Q_MAX, Q_MIN)
    zeros = np.zeros_like(position)
    command, _, _, guard = limiter.limit(position, zeros, zeros, SPEC, fps)
    target = np.repeat(position, 10, axis=0)
    assert_safe(command)
    assert guard == 0
    gap = np.abs(command - target).max(axis=0)
    assert np.all(gap > 0.2 * (Q_MAX - Q_MIN))  # never catches a target before it moves again
    # and the command does move toward each target: it spans a good part of the range somewhere
    assert np.all(command.max(axis=0) - command.min(axis=0) > 0.05 * (Q_MAX - Q_MIN))


def test_channels_are_not_time_synchronised():
    """With Synchronization.No a small fast move finishes as if it were alone, not with the slowest channel."""
    i_lid, i_head = SPEC.index("eyelid_upper_left"), SPEC.index("head_yaw")
    position = np.tile(Q0, (30, 1))
    position[:, i_lid] = Q0[i_lid] - 0.2  # small fast move
    zeros = np.zeros_like(position)
    alone, *_ = limiter.limit(position, zeros, zeros, SPEC, 30.0)
    position[:, i_head] = Q_MAX[i_head]  # add a large slow move on another channel
    both, *_ = limiter.limit(position, zeros, zeros, SPEC, 30.0)
    assert np.array_equal(both[:, i_lid], alone[:, i_lid])
    lid_done = np.argmax(np.abs(both[:, i_lid] - position[0, i_lid]) < 1e-6)
    head_done = np.argmax(np.abs(both[:, i_head] - position[0, i_head]) < 1e-6)
    assert 0 < lid_done and head_done > 5 * lid_done


def stream(position, velocity, acceleration, fps=30.0):
    """`Limiter.push` frame by frame, as `limit` joins the frames -> (commands, targets, saturated)."""
    lim = limiter.Limiter(SPEC, fps)
    flags = [lim.start(position[0], velocity[0], acceleration[0])]
    t = 1 / fps
    last = (position[-1] + velocity[-1] * t + 0.5 * acceleration[-1] * t * t, velocity[-1] + acceleration[-1] * t,
            acceleration[-1])
    ends = list(zip(position[1:], velocity[1:], acceleration[1:])) + [last]
    blocks, targets, masks = zip(*(lim.push(*end) for end in ends))
    return np.concatenate(blocks), np.concatenate(targets), np.array(flags + list(masks[:-1]))


def test_streaming_push_equals_offline_limit():
    rng = np.random.default_rng(3)
    position = Q0 + rng.normal(0, 0.3, (20, len(SPEC))) * (Q_MAX - Q_MIN)
    velocity, acceleration = rng.normal(0, 2, position.shape), rng.normal(0, 50, position.shape)
    offline, target, saturated, _ = limiter.limit(position, velocity, acceleration, SPEC, 30.0)
    commands, targets, flags = stream(position, velocity, acceleration)
    assert np.allclose(commands, offline, atol=1e-12)
    assert np.allclose(targets, target, atol=1e-12)
    assert np.array_equal(flags, saturated)


def test_offline_range_check_replays_failing_windows_as_streaming(monkeypatch):
    """Offline, frames check in line only their channels near a bound and all channels over windows of frames;
    from a frame that fails, the window is played again checked in full. The commands are streaming's, bit for
    bit, on a clip that takes that path (wild target states; without the replay its commands differ)."""
    full_frames = []
    run_frame = limiter.Limiter._run_frame
    monkeypatch.setattr(limiter.Limiter, "_run_frame", lambda self, goal, near=None: (
        full_frames.append(near is None), run_frame(self, goal, near))[1])
    rng = np.random.default_rng(0)
    position = Q0 + rng.normal(0, 0.3, (60, len(SPEC))) * (Q_MAX - Q_MIN)
    velocity, acceleration = rng.normal(0, 2, position.shape), rng.normal(0, 50, position.shape)
    offline, *_ = limiter.limit(position, velocity, acceleration, SPEC, 30.0)
    assert any(full_frames)  # some window was played again
    full_frames.clear()
    assert np.array_equal(stream(position, velocity, acceleration)[0], offline)
    assert all(full_frames)  # streaming checks every frame in full


def test_frames_planned_without_the_one_plan_equal_planning_it(monkeypatch):
    """After a frame whose one plan of all channels did not last one frame, the next is planned without it
    (`_split_frame`): the commands are those of planning it every frame, bit for bit, on a clip that takes each of
    its ways (nothing moving while a held channel is slow, a held channel slow while others move, a moving channel
    too fast to arrive) and has channels constant at q0 and at a bound."""
    frames, fps = 120, 30.0
    t = np.arange(frames) / fps
    position = np.tile(Q0, (frames, 1))
    velocity, acceleration = np.zeros_like(position), np.zeros_like(position)
    yaw, lid, jaw, brow = (SPEC.index(n) for n in ("head_yaw", "eyelid_upper_left", "jaw_pitch", "brow_inner_left"))
    position[:, yaw] = np.where(t % 1.0 < 0.5, Q_MIN[yaw], Q_MAX[yaw])  # held steps, too far for one frame
    on, w, amp = t >= 1.0, 2 * np.pi, 0.2 * (Q_MAX[lid] - Q_MIN[lid])  # moving within its limits from 1 s
    position[on, lid] = Q0[lid] + amp * np.sin(w * t[on])
    velocity[on, lid], acceleration[on, lid] = amp * w * np.cos(w * t[on]), -amp * w * w * np.sin(w * t[on])
    on, w, amp = t >= 2.0, 8 * np.pi, 0.5 * (Q_MAX[jaw] - Q_MIN[jaw])  # far faster than its limits from 2 s
    position[on, jaw] = Q0[jaw] + amp * np.sin(w * t[on])
    velocity[on, jaw], acceleration[on, jaw] = amp * w * np.cos(w * t[on]), -amp * w * w * np.sin(w * t[on])
    position[:, brow] = Q_MAX[brow]
    split = limiter.Limiter._split_frame
    frames_split = []
    monkeypatch.setattr(limiter.Limiter, "_split_frame", lambda self, goal: (
        frames_split.append(frame := split(self, goal)), frame)[1])
    command, target, saturated, guard = limiter.limit(position, velocity, acceleration, SPEC, fps)
    assert sum(frame is not None for frame in frames_split) > frames / 2
    monkeypatch.setattr(limiter.Limiter, "_split_frame", lambda self, goal: None)  # the one plan every frame
    reference = limiter.limit(position, velocity, acceleration, SPEC, fps)
    assert np.array_equal(command, reference[0]) and np.array_equal(target, reference[1])
    assert np.array_equal(saturated, reference[2]) and guard == reference[3] == 0
    assert_safe(command)


def test_channels_still_blocked_are_planned_as_by_the_moving_channels_plan(monkeypatch):
    """Where a channel that last could not arrive exactly at a frame's end still cannot, the frame is planned
    without the moving channels' plan (`_still_blocked`): the commands are those of planning it, bit for bit,
    on a clip of all channels wandering fast (channels blocked and too slow to arrive, in runs)."""
    rng = np.random.default_rng(3)
    position = Q0 + gaussian_filter1d(rng.normal(0, 0.4, (90, len(SPEC))), 2, axis=0) * (Q_MAX - Q_MIN)
    velocity = np.gradient(position, 1 / 30.0, axis=0)
    acceleration = np.gradient(velocity, 1 / 30.0, axis=0)
    still = limiter.Limiter._still_blocked
    frames = []
    monkeypatch.setattr(limiter.Limiter, "_still_blocked", lambda self, goal: (
        frames.append(frame := still(self, goal)), frame)[1])
    result = limiter.limit(position, velocity, acceleration, SPEC, 30.0)
    assert sum(frame is not None for frame in frames) > 10
    monkeypatch.setattr(limiter.Limiter, "_still_blocked", lambda self, goal: None)
    reference = limiter.limit(position, velocity, acceleration, SPEC, 30.0)
    assert all(np.array_equal(x, y) for x, y in zip(result, reference))
    assert_safe(result[0])


def test_target_joins_the_frame_states_and_the_command_follows_it():
    """The servo-rate target passes through every frame's state at the frame's first tick; on a motion well
    inside the limits the command stays on it (no lag, no running ahead)."""
    t = np.arange(90) / 30.0
    i = SPEC.index("head_yaw")
    position = np.tile(Q0, (90, 1))
    position[:, i] = 0.1 * np.sin(2 * np.pi * 0.5 * t)
    velocity, acceleration = np.zeros_like(position), np.zeros_like(position)
    velocity[:, i] = 0.1 * np.pi * np.cos(2 * np.pi * 0.5 * t)
    acceleration[:, i] = -0.1 * np.pi ** 2 * np.sin(2 * np.pi * 0.5 * t)
    command, target, _, _ = limiter.limit(position, velocity, acceleration, SPEC, 30.0)
    assert np.allclose(target[::10, i], position[:, i], atol=1e-12)
    tick_t = np.arange(900) / 300.0
    # the quintic segments join the frames (the last frame ends on its own quadratic: left out)
    assert np.allclose(target[:-10, i], 0.1 * np.sin(2 * np.pi * 0.5 * tick_t[:-10]), atol=1e-6)
    # once past the start from rest, the command stays on the target between the frames too
    assert np.abs(command[150:, i] - target[150:, i]).max() < 0.002 * SPEC["head_yaw"].span


@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf")])
def test_limits_that_cannot_be_met_are_refused(value):
    bad = SPEC.with_channel("jaw_yaw", a_max=value)
    with pytest.raises(InputError, match="jaw_yaw: a_max"):
        limiter.Limiter(bad, 30.0)


def test_servo_rate_must_be_a_multiple_of_fps():
    with pytest.raises(InputError, match="not a whole multiple"):
        limiter.Limiter(SPEC, 24.0)


def test_invalid_ruckig_result_raises():
    lim = limiter.Limiter(SPEC, 30.0)
    lim._plan = lambda *args: None  # Ruckig refuses every plan, even holding a channel where it is
    with pytest.raises(InputError, match="Ruckig cannot plan to the target at tick 0"):
        lim.push(Q0 + 0.1, np.zeros(len(SPEC)), np.zeros(len(SPEC)))


def test_clamp_zeroes_velocity_where_clamped_or_pointing_out():
    p, v, a, sat = limiter.clamp(np.array([2.0, 1.0, 0.5]), np.array([3.0, 1.0, 1.0]), np.array([1.0, 1.0, 1.0]),
                                 np.zeros(3), np.ones(3))
    assert p.tolist() == [1.0, 1.0, 0.5] and v.tolist() == [0.0, 0.0, 1.0] and a.tolist() == [0.0, 0.0, 1.0]
    assert sat.tolist() == [True, False, False]


def test_one_channel_stopping_distance_equals_the_vectorised_one():
    """The per-frame range check's float twin of `stopping_distance` gives the same numbers, bit for bit."""
    rng = np.random.default_rng(0)
    v = np.concatenate([rng.normal(0, 5, 200), np.zeros(20), rng.normal(0, 1e-6, 20)])
    a = np.concatenate([rng.normal(0, 300, 200), rng.normal(0, 300, 20), np.zeros(20)])
    a_max, j_max = rng.uniform(10, 2000, len(v)), rng.uniform(1e3, 1e5, len(v))
    vectorised = limiter.stopping_distance(v, a, a_max, j_max)
    assert vectorised.tolist() == [limiter._stopping_distance_1(*x) for x in zip(v.tolist(), a.tolist(),
                                                                               a_max.tolist(), j_max.tolist())]


def test_braking_velocity_inverts_braking_distance():
    v = np.array([0.01, 0.5, 5.0, 40.0])
    a, j = np.full(4, 300.0), np.full(4, 9000.0)
    assert np.allclose(limiter.braking_velocity(limiter.braking_distance(v, a, j), a, j), v)
