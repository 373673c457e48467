"""The simulation runner: a command stream at the servo rate drives the twin; achieved state and force are logged.

Per servo tick k (time t_k = k / servo_hz) the runner reads the twin's achieved channel values (the
joint state at t_k, as a servo loop reads its encoders before sending), sends command u_k, steps physics
`steps_per_tick` times (zero-order hold), then reads the actuator force of the tick's last physics step
(the force spent executing u_k). MuJoCo warnings (bad qacc, qpos, qvel, ctrl; full contact buffers) or a
non-finite state stop the run with a `SimulationError` naming the ticks and time.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from realm_sim import render as _gl_backend  # noqa: F401  (chooses MUJOCO_GL before mujoco loads)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

if TYPE_CHECKING:
    from realm_sim.twin import Twin

_WARNING_NAMES = {int(w): name.removeprefix("mjWARN_") for name, w in mujoco.mjtWarning.__members__.items()
                  if name != "mjNWARNING"}


class SimulationError(RuntimeError):
    """The physics diverged or MuJoCo warned (the message names the tick, time and warning)."""


@dataclass
class SimResult:
    """What one run of the twin logged, one row per servo tick, channels in spec order (channel units)."""

    time_s: np.ndarray  # ticks: t_k = k / servo_hz
    command: np.ndarray  # ticks x C: u_k sent at t_k
    achieved: np.ndarray  # ticks x C: joint state at t_k mapped to channel units
    force: np.ndarray  # ticks x C: actuator force of tick k's last physics step (N or N m)
    servo_hz: float

    @property
    def ticks(self) -> int:
        return int(self.command.shape[0])


def simulate(twin: "Twin", command: np.ndarray, *, on_frame: Callable[[int], None] | None = None,
             ticks_per_frame: int | None = None, progress: bool = False) -> SimResult:
    """Reset `twin` to home and drive it with `command` (ticks x C, channel units, servo rate).

    `on_frame(k)` is called at the start of every `ticks_per_frame`-th tick (default: the spec's
    servo_hz / fps), when the twin's state is at time k * ticks_per_frame / servo_hz (k / fps by
    default): use it to render frame k from `twin.data`.
    """
    spec, model, data = twin.spec, twin.model, twin.data
    timing = spec.timing
    command = np.ascontiguousarray(command, dtype=np.float64)
    if command.ndim != 2 or command.shape[1] != len(spec) or command.shape[0] == 0:
        raise ValueError(f"command must be ticks x {len(spec)} with at least one tick, got {command.shape}")
    if not np.all(np.isfinite(command)):
        tick, channel = np.argwhere(~np.isfinite(command))[0]
        raise ValueError(f"command tick {tick}, channel {spec.names[channel]} is not finite")
    ticks_per_frame = int(ticks_per_frame or timing.ticks_per_frame)
    steps_per_tick = timing.steps_per_tick
    ticks = command.shape[0]
    channel_map = ChannelMap(twin)

    twin.reset()
    ctrl_rows = channel_map.ctrl(command, data.ctrl)
    qpos_log = np.empty((ticks, model.nq))
    force_log = np.empty((ticks, model.nu))
    ctrl, qpos, actuator_force = data.ctrl, data.qpos, data.actuator_force
    warnings = data.warning
    counts = warnings.number  # a live view of the warning counters
    _check_warnings(warnings, 0, 0, timing.servo_hz)
    with tqdm(total=ticks, unit="tick", disable=not progress, desc="simulate") as bar:
        for start in range(0, ticks, ticks_per_frame):
            if on_frame is not None:
                on_frame(start // ticks_per_frame)
            stop = min(start + ticks_per_frame, ticks)
            for k in range(start, stop):  # the servo loop: read, command, step physics, read force
                qpos_log[k] = qpos
                ctrl[:] = ctrl_rows[k]
                mujoco.mj_step(model, data, steps_per_tick)
                force_log[k] = actuator_force
            if counts.any():
                _check_warnings(warnings, start, stop, timing.servo_hz)
            bar.update(stop - start)
    channel_map.check_against(twin)
    achieved, force = channel_map.achieved(qpos_log), channel_map.force(force_log)
    if not (np.all(np.isfinite(achieved)) and np.all(np.isfinite(force))):
        tick = int(np.argmin(np.isfinite(achieved).all(axis=1) & np.isfinite(force).all(axis=1)))
        raise SimulationError(f"simulation diverged: non-finite state at tick {tick} "
                              f"(t = {tick / timing.servo_hz:.4f} s)")
    return SimResult(time_s=np.arange(ticks) / timing.servo_hz, command=command, achieved=achieved,
                     force=force, servo_hz=float(timing.servo_hz))


class ChannelMap:
    """The twin's channel <-> actuator maps over whole logs at once (the tick loop stays in C arrays).

    Built from the spec and the compiled model as the twin defines them: ctrl = scale * u + offset
    on each of a channel's actuators; achieved = mean over its actuators of (joint - offset) / scale;
    force = the force of its actuator with the largest |force|. `check_against` verifies that the
    twin's own per-tick methods give the same numbers, so the two cannot drift apart.
    """

    def __init__(self, twin: "Twin"):
        model = twin.model
        act, chan, scale, offset = [], [], [], []
        for k, channel in enumerate(twin.spec.channels):
            for name in channel.actuators:
                act.append(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name))
                chan.append(k)
                scale.append(channel.joint_scale)
                offset.append(channel.joint_offset)
        self.act, self.chan = np.array(act), np.array(chan)
        self.scale, self.offset = np.array(scale), np.array(offset)
        self.qpos_adr = model.jnt_qposadr[model.actuator_trnid[self.act, 0]]
        n = len(twin.spec)
        self.mean = np.zeros((len(act), n))
        self.mean[np.arange(len(act)), self.chan] = 1.0
        self.mean /= self.mean.sum(axis=0, keepdims=True)
        width = np.bincount(self.chan, minlength=n).max()
        # Per channel, its actuators' positions in `act`, padded by repeating the first one.
        self.groups = np.array([(lambda g: g + g[:1] * (width - len(g)))(list(np.flatnonzero(self.chan == k)))
                                for k in range(n)])

    def ctrl(self, command: np.ndarray, base: np.ndarray) -> np.ndarray:
        """ticks x nu actuator controls for a ticks x C command (other actuators keep `base`)."""
        rows = np.tile(np.asarray(base, dtype=np.float64), (command.shape[0], 1))
        rows[:, self.act] = self.scale * command[:, self.chan] + self.offset
        return rows

    def achieved(self, qpos: np.ndarray) -> np.ndarray:
        """ticks x C channel values from ticks x nq joint positions."""
        return ((qpos[:, self.qpos_adr] - self.offset) / self.scale) @ self.mean

    def force(self, actuator_force: np.ndarray) -> np.ndarray:
        """ticks x C channel forces from ticks x nu actuator forces."""
        grouped = actuator_force[:, self.act][:, self.groups]  # ticks x C x width
        pick = np.abs(grouped).argmax(axis=2)[..., None]
        return np.take_along_axis(grouped, pick, axis=2)[..., 0]

    def check_against(self, twin: "Twin") -> None:
        """Raise RuntimeError unless the Twin's own methods give these maps' numbers at its current state."""
        data = twin.data
        probe = np.array([data.qpos]), np.array([data.actuator_force])
        ours = self.achieved(probe[0])[0], self.force(probe[1])[0]
        theirs = twin.achieved(), twin.actuator_force()
        ctrl = self.ctrl(twin.spec.vector("q0")[None], data.ctrl)[0]
        if not (np.allclose(ours[0], theirs[0], rtol=1e-9, atol=1e-12)
                and np.allclose(ours[1], theirs[1], rtol=1e-9, atol=1e-12)
                and np.allclose(ctrl, twin.joint_command(twin.spec.vector("q0")), rtol=1e-9, atol=1e-12)):
            raise RuntimeError("realm_sim.sim.ChannelMap disagrees with the Twin's per-tick channel maps")


def _check_warnings(warnings, start: int, stop: int, servo_hz: float) -> None:
    """Raise SimulationError if MuJoCo warned while simulating ticks [start, stop)."""
    counts = warnings.number
    if counts.any():
        kind = int(np.flatnonzero(counts)[0])
        raise SimulationError(
            f"simulation diverged: MuJoCo warning {_WARNING_NAMES.get(kind, kind)} "
            f"(info {int(warnings.lastinfo[kind])}) in ticks {start}-{stop} "
            f"(t = {start / servo_hz:.4f}-{stop / servo_hz:.4f} s)")
