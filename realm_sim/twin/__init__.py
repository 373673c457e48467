"""The MuJoCo twin: the scene model driven and read in channel units through the channel spec."""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np

from realm_sim import constants
from realm_sim.errors import InputError
from realm_sim.spec import ChannelSpec, load_spec

# Relative tolerance (of the joint-unit span) for the spec / MJCF ctrlrange agreement check.
_RANGE_RTOL = 1e-6


class Twin:
    """Ameca's face and neck in MuJoCo, commanded and observed per channel (spec order, channel units).

    `model`, `data` and `spec` are public. Arrays passed in or returned have one value per channel
    (length `len(spec)`); a channel that drives several actuators (gaze: both eyes) sends each the
    same command mapped through the joint map, and reports the mean of their joint positions.
    """

    def __init__(self, spec: ChannelSpec | None = None,
                 scene: str | os.PathLike = constants.SCENE_XML):
        self.spec = spec if spec is not None else load_spec()
        where = self.spec.path or "channel spec"
        try:
            mjspec = mujoco.MjSpec.from_file(str(scene))
        except (ValueError, OSError) as err:
            raise InputError(f"{scene}: cannot load MJCF ({str(err).splitlines()[0]})") from None
        for channel in self.spec.channels:
            for name in channel.actuators:
                actuator = mjspec.actuator(name)
                if actuator is None:
                    raise InputError(f"{where}: channel {channel.name}: actuator '{name}' is not in {scene}")
                _apply_gains(actuator, channel)
        mjspec.option.timestep = self.spec.timing.physics_dt_s
        self.model = mjspec.compile()
        self.data = mujoco.MjData(self.model)
        self._home = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, "home")
        if self._home < 0:
            raise InputError(f"{scene}: no keyframe named 'home'")

        act, chan, scale, offset = [], [], [], []
        for k, channel in enumerate(self.spec.channels):
            for name in channel.actuators:
                act.append(mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, name))
                chan.append(k)
                scale.append(channel.joint_scale)
                offset.append(channel.joint_offset)
        self._act = np.array(act)
        self._chan = np.array(chan)
        self._scale = np.array(scale)
        self._offset = np.array(offset)
        joints = self.model.actuator_trnid[self._act, 0]
        if np.any(self.model.actuator_trntype[self._act] != mujoco.mjtTrn.mjTRN_JOINT):
            raise InputError(f"{scene}: every channel actuator must drive a joint")
        self._qpos = self.model.jnt_qposadr[joints]
        n, m = len(self.spec), len(act)
        self._mean = np.zeros((n, m))
        self._mean[self._chan, np.arange(m)] = 1.0
        self._mean /= self._mean.sum(1, keepdims=True)
        # Per channel, the positions of its actuators in `act`, padded by repeating the first one.
        groups = [[i for i, c in enumerate(chan) if c == k] for k in range(n)]
        width = max(len(g) for g in groups)
        self._pad = np.array([g + g[:1] * (width - len(g)) for g in groups])
        self._check_agreement(scene)
        self.reset()

    # ----------------------------------------------------------------------------- set-up checks
    def _check_agreement(self, scene) -> None:
        where = self.spec.path or "channel spec"
        for k, channel in enumerate(self.spec.channels):
            lo, hi = sorted(channel.to_joint([channel.q_min, channel.q_max]))
            tol = _RANGE_RTOL * (hi - lo)
            for name in channel.actuators:
                a = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
                got = self.model.actuator_ctrlrange[a]
                if not self.model.actuator_ctrllimited[a] or abs(got[0] - lo) > tol or abs(got[1] - hi) > tol:
                    raise InputError(
                        f"{where}: channel {channel.name}: actuator '{name}' ctrlrange {list(got)} in {scene} "
                        f"differs from the spec range [{channel.q_min}, {channel.q_max}] mapped to joint "
                        f"units [{lo:.6g}, {hi:.6g}]")
                if self.model.actuator_biastype[a] != mujoco.mjtBias.mjBIAS_AFFINE or \
                        self.model.actuator_gainprm[a, 0] <= 0:
                    raise InputError(f"{where}: channel {channel.name}: actuator '{name}' is not a position actuator")

    # ----------------------------------------------------------------------------- per-tick API
    def reset(self) -> None:
        """Back to the `home` keyframe (every channel at its q0), time 0, warnings cleared."""
        mujoco.mj_resetDataKeyframe(self.model, self.data, self._home)
        mujoco.mj_forward(self.model, self.data)

    def set_command(self, u) -> None:
        """Set every actuator's ctrl from channel commands `u` (length n, channel units)."""
        self.data.ctrl[self._act] = self._scale * np.asarray(u, dtype=float)[self._chan] + self._offset

    def step(self, n: int = 1) -> None:
        """Advance physics by `n` steps of the spec's physics timestep."""
        mujoco.mj_step(self.model, self.data, n)

    def achieved(self) -> np.ndarray:
        """Joint positions in channel units (mean over a channel's actuators)."""
        return self.channels_from_qpos(self.data.qpos)

    def actuator_force(self) -> np.ndarray:
        """Per channel, the force of its actuator with the largest |force| (actuator force units)."""
        return self.channels_from_force(self.data.actuator_force)

    # ----------------------------------------------------------------------------- whole-log maps
    def ctrl_for(self, command) -> np.ndarray:
        """Actuator controls (... x nu) for channel commands (... x n); other actuators keep their ctrl."""
        command = np.asarray(command, dtype=float)
        ctrl = np.broadcast_to(self.data.ctrl, command.shape[:-1] + (self.model.nu,)).copy()
        ctrl[..., self._act] = self._scale * command[..., self._chan] + self._offset
        return ctrl

    def channels_from_qpos(self, qpos) -> np.ndarray:
        """Channel values (... x n) from joint positions (... x nq): `achieved` over a whole log."""
        return ((np.asarray(qpos)[..., self._qpos] - self._offset) / self._scale) @ self._mean.T

    def channels_from_force(self, actuator_force) -> np.ndarray:
        """Channel forces (... x n) from actuator forces (... x nu): `actuator_force` over a whole log."""
        force = np.asarray(actuator_force)[..., self._act][..., self._pad]  # ... x n x width
        pick = np.abs(force).argmax(axis=-1)[..., None]
        return np.take_along_axis(force, pick, axis=-1)[..., 0]

    def force_limit(self) -> np.ndarray:
        """Per channel, the largest |forcerange| bound over its actuators (inf where unlimited)."""
        rng = np.abs(self.model.actuator_forcerange[self._act]).max(1)
        rng[~self.model.actuator_forcelimited[self._act].astype(bool)] = np.inf
        return np.array([rng[self._chan == k].max() for k in range(len(self.spec))])

    # ----------------------------------------------------------------------------- helpers
    @property
    def time_s(self) -> float:
        """Simulated time since the last reset."""
        return float(self.data.time)

    def warnings(self) -> dict[str, int]:
        """MuJoCo warnings raised since the last reset: name -> count (only non-zero ones)."""
        counts = self.data.warning.number
        return {mujoco.mjtWarning(i).name: int(c) for i, c in enumerate(counts) if c}

    def check_warnings(self) -> None:
        """Raise InputError naming the first MuJoCo warning (instability, limits) since the reset."""
        if self.data.warning.number.any():
            name, count = next(iter(self.warnings().items()))
            raise InputError(f"{self.spec.path or 'channel spec'}: MuJoCo warning {name} (x{count}) at "
                             f"t = {self.time_s:.4f} s: the model went unstable (check kp, kv, forcerange)")

    def settle(self, u, duration_s: float = 1.0) -> None:
        """Reset, command `u`, and simulate `duration_s` so the face rests at that pose."""
        self.reset()
        self.set_command(u)
        self.step(max(1, round(duration_s * self.spec.timing.physics_hz)))


def _apply_gains(actuator, channel) -> None:
    """Override a position actuator's kp / kv / forcerange with the spec's optional values."""
    if channel.kp is not None:
        actuator.gainprm[0] = channel.kp
        actuator.biasprm[1] = -channel.kp
    if channel.kv is not None:
        actuator.biasprm[2] = -channel.kv
    if channel.forcerange is not None:
        actuator.forcerange = list(channel.forcerange)
        actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE


def face_scene(face: str) -> Path:
    """The scene file of a face variant ("skin", "primitive"); InputError naming the choices otherwise."""
    if face not in constants.FACE_SCENES:
        raise InputError(f"face '{face}': no such face (faces: {', '.join(constants.FACE_SCENES)})")
    return constants.FACE_SCENES[face]
