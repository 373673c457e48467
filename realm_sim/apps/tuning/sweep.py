"""The sweep: each setting runs the grounding path and the twin on every motion and both probes, in worker
processes; a crash costs only its own setting."""

from __future__ import annotations

import math
import multiprocessing
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

from realm_sim import detectors
from realm_sim.apps.tuning.grid import RATE_FIELDS, Setting, apply_setting
from realm_sim.apps.tuning.probes import probe_fidelity
from realm_sim.grounding import ground, retarget
from realm_sim.motion import FaceMotion
from realm_sim.spec import ChannelSpec
from realm_sim.twin import Twin, runlog
from realm_sim.twin.sim import simulate

BLINK_MATCH_S = 0.1  # an achieved blink may start this much after the input blink ends and still match it
ONSET_MATCH_FRAMES = 3  # an achieved onset within this many frames of an input onset retains it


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


def current_gains(twin) -> dict[str, dict[str, float]]:
    """Each channel's kp and kv as the twin applies them (the spec's value, else its first MJCF actuator's)."""
    gains = {}
    for channel in twin.spec.channels:
        a = mujoco.mj_name2id(twin.model, mujoco.mjtObj.mjOBJ_ACTUATOR, channel.actuators[0])
        gains[channel.name] = {"kp": float(twin.model.actuator_gainprm[a, 0]),
                               "kv": float(-twin.model.actuator_biasprm[a, 2])}
    return gains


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
    blinks, onsets = totals["input_blinks"], totals["input_onsets"]
    return {**totals,
            "blink_retention": totals["retained_blinks"] / blinks if blinks else None,
            "nod_onset_retention": totals["retained_onsets"] / onsets if onsets else None,
            "nod_amplitude_ratio": float(np.mean(ratios)) if ratios else None}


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

