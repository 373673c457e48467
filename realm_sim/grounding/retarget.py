"""Retargeting: face motion (52 ARKit blendshapes + head rotation) -> robot channels, q = W c + b0 + max-pools.

The rules are data (`models/ameca_retarget.yaml`); `load_rules` validates them and `retarget`
evaluates them for a whole clip with one matrix product plus one `max` per pool.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from realm_sim import constants
from realm_sim.atomic import load_yaml
from realm_sim.errors import InputError
from realm_sim.motion import FaceMotion
from realm_sim.spec import ChannelSpec

HEAD_INPUTS = ("headPitch", "headYaw", "headRoll")  # the face motion's head columns, rad
INPUTS = constants.ARKIT_BLENDSHAPES + HEAD_INPUTS  # c, the 55 coefficients of the appendix
_SECTIONS = ("bias", "add", "subtract", "max")


@dataclass(frozen=True)
class MaxPool:
    """q += weight * max(c_i for i in inputs)."""

    weight: float
    inputs: tuple[str, ...]


@dataclass(frozen=True)
class ChannelRule:
    """One channel's projection: bias + sum(add) - sum(subtract) + max-pools."""

    channel: str
    bias: float
    add: dict[str, float]
    subtract: dict[str, float]
    pools: tuple[MaxPool, ...] = ()


@dataclass(frozen=True)
class RetargetRules:
    """All channels' rules and the file they came from."""

    rules: tuple[ChannelRule, ...]
    path: Path | None = None

    @property
    def channels(self) -> tuple[str, ...]:
        return tuple(r.channel for r in self.rules)

    def __getitem__(self, channel: str) -> ChannelRule:
        for r in self.rules:
            if r.channel == channel:
                return r
        raise KeyError(channel)

    def linear(self, channels: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        """W (C x 55) and b0 (C) for `channels` in that order (max-pool terms excluded)."""
        W, b = np.zeros((len(channels), len(INPUTS))), np.zeros(len(channels))
        for i, name in enumerate(channels):
            rule = self[name]
            b[i] = rule.bias
            for inp, w in rule.add.items():
                W[i, INPUTS.index(inp)] += w
            for inp, w in rule.subtract.items():
                W[i, INPUTS.index(inp)] -= w
        return W, b


def load_rules(path: str | os.PathLike = constants.RETARGET_RULES,
               channels: tuple[str, ...] = constants.CHANNELS) -> RetargetRules:
    """Read and validate a rules file; errors name the file, channel and entry."""
    path = Path(path)
    raw = load_yaml(path, "rules file")
    if not isinstance(raw, dict) or not isinstance(raw.get("channels"), dict) or not raw["channels"]:
        raise InputError(f"{path}: expected a mapping with a non-empty 'channels' mapping")
    unknown = set(raw) - {"channels"}
    if unknown:
        raise InputError(f"{path}: unknown top-level entry '{sorted(unknown)[0]}'")
    rules = []
    for name, entry in raw["channels"].items():
        where = f"{path}: channel {name}"
        if name not in channels:
            raise InputError(f"{where}: unknown channel (not in the channel spec)")
        rules.append(_parse_rule(str(name), entry, where))
    return RetargetRules(rules=tuple(rules), path=path)


def _weight(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{where}: weight must be a finite number, got {value!r}")
    return float(value)


def _terms(entry, where: str) -> dict[str, float]:
    if not isinstance(entry, dict):
        raise InputError(f"{where}: expected a mapping of input name -> weight")
    terms = {}
    for inp, w in entry.items():
        if inp not in INPUTS:
            raise InputError(f"{where}: unknown blendshape or head input '{inp}'")
        terms[inp] = _weight(w, f"{where}: {inp}")
        if terms[inp] < 0:
            raise InputError(f"{where}: {inp}: weight must be >= 0 (the section gives the sign), got {w}")
    return terms


def _parse_rule(name: str, entry, where: str) -> ChannelRule:
    if not isinstance(entry, dict):
        raise InputError(f"{where}: expected a mapping with {', '.join(_SECTIONS)}")
    unknown = set(entry) - set(_SECTIONS)
    if unknown:
        raise InputError(f"{where}: unknown entry '{sorted(unknown)[0]}' (expected {', '.join(_SECTIONS)})")
    if "bias" not in entry:
        raise InputError(f"{where}: missing entry 'bias'")
    bias = _weight(entry["bias"], f"{where}: bias")
    add = _terms(entry.get("add") or {}, f"{where}: add")
    subtract = _terms(entry.get("subtract") or {}, f"{where}: subtract")
    pools = []
    raw_pools = entry.get("max") or []
    if not isinstance(raw_pools, list):
        raise InputError(f"{where}: max: expected a list of {{weight, of}} terms")
    for k, pool in enumerate(raw_pools):
        pwhere = f"{where}: max[{k}]"
        if not isinstance(pool, dict) or set(pool) != {"weight", "of"}:
            raise InputError(f"{pwhere}: expected a mapping with 'weight' and 'of'")
        inputs = pool["of"]
        if not (isinstance(inputs, list) and inputs):
            raise InputError(f"{pwhere}: 'of' must be a non-empty list of input names")
        for inp in inputs:
            if inp not in INPUTS:
                raise InputError(f"{pwhere}: unknown blendshape or head input '{inp}'")
        pools.append(MaxPool(_weight(pool["weight"], f"{pwhere}: weight"), tuple(inputs)))
    return ChannelRule(channel=name, bias=bias, add=add, subtract=subtract, pools=tuple(pools))


def coefficients(motion: FaceMotion) -> np.ndarray:
    """c (T x 55): the 52 blendshapes then head pitch, yaw, roll (rad)."""
    if not motion.is_robot_preset:
        raise InputError("retargeting needs the robot preset (52 ARKit blendshapes + head pitch/yaw/roll); "
                         f"got {len(motion.names)} expression and {np.shape(motion.pose)[1]} pose columns")
    return np.concatenate([np.asarray(motion.blendshapes, float), np.asarray(motion.head, float)], axis=1)


def retarget(motion: FaceMotion, rules: RetargetRules, spec: ChannelSpec) -> np.ndarray:
    """q (T x C, channel units, spec order) = c W^T + b0 + sum of max-pool terms."""
    missing = [name for name in spec.names if name not in rules.channels]
    if missing:
        raise InputError(f"{rules.path}: no rule for channel '{missing[0]}' of {spec.path}")
    extra = [name for name in rules.channels if name not in spec.names]
    if extra:
        raise InputError(f"{rules.path}: channel {extra[0]}: unknown channel (not in {spec.path})")
    c = coefficients(motion)
    W, b = rules.linear(spec.names)
    q = c @ W.T + b
    for i, name in enumerate(spec.names):
        for pool in rules[name].pools:
            q[:, i] += pool.weight * c[:, [INPUTS.index(inp) for inp in pool.inputs]].max(axis=1)
    return q
