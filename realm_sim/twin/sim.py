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

import mujoco
import numpy as np
from tqdm import tqdm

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
    twin.reset()
    ctrl_rows = twin.ctrl_for(command)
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
    achieved, force = twin.channels_from_qpos(qpos_log), twin.channels_from_force(force_log)
    if not (np.all(np.isfinite(achieved)) and np.all(np.isfinite(force))):
        tick = int(np.argmin(np.isfinite(achieved).all(axis=1) & np.isfinite(force).all(axis=1)))
        raise SimulationError(f"simulation diverged: non-finite state at tick {tick} "
                              f"(t = {tick / timing.servo_hz:.4f} s)")
    return SimResult(time_s=np.arange(ticks) / timing.servo_hz, command=command, achieved=achieved,
                     force=force, servo_hz=float(timing.servo_hz))


def _check_warnings(warnings, start: int, stop: int, servo_hz: float) -> None:
    """Raise SimulationError if MuJoCo warned while simulating ticks [start, stop)."""
    counts = warnings.number
    if counts.any():
        kind = int(np.flatnonzero(counts)[0])
        raise SimulationError(
            f"simulation diverged: MuJoCo warning {_WARNING_NAMES.get(kind, kind)} "
            f"(info {int(warnings.lastinfo[kind])}) in ticks {start}-{stop} "
            f"(t = {start / servo_hz:.4f}-{stop / servo_hz:.4f} s)")
