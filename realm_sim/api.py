"""The main job as Python calls: checkpoint -> face motion from audio -> grounded commands -> twin run -> video,
and the metrics. `realm_sim` exports these names (docs/api.md); the CLI's commands are built on them.

Heavy modules (torch, mujoco, the policies) are imported inside the functions, so importing this module
or `realm_sim` stays light.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from realm_sim import constants
from realm_sim.errors import InputError
from realm_sim.motion import FaceMotion, validate_motion
from realm_sim.motion import read_face_motion as load_motion
from realm_sim.motion import save_motion_npz as save_motion

if TYPE_CHECKING:
    from policies.base import Policy
    from realm_sim.data.datasets import ListenerDataset
    from realm_sim.grounding import Grounded
    from realm_sim.spec import ChannelSpec
    from realm_sim.twin import Twin
    from realm_sim.twin.sim import SimResult

__all__ = ["FaceMotion", "TwinRun", "evaluate", "generate", "generate_split", "ground", "load_motion",
           "load_policy", "render_video", "run_twin", "save_motion"]

PathLike = str | os.PathLike


@dataclass
class TwinRun:
    """One run of the twin on a command stream."""

    result: SimResult  # per servo tick: time_s, command, achieved, force (channel units, spec order)
    summary: dict  # summary.json's content: frames, ticks, limit_violations, rate_violations, per-channel tracking
    folder: Path | None  # the run folder written (docs/design.md, "Run folder"), or None


def load_policy(checkpoint: PathLike | None = None) -> Policy:
    """The policy saved in `checkpoint` (REALM or a baseline, by the file's "policy" entry); default: the
    bundled REALM robot-preset checkpoint, assets/realm_robot.pt. InputError naming the file when it is
    missing or unreadable."""
    from policies import load_policy as load
    from policies.realm.inference import DEFAULT_CHECKPOINT

    path = DEFAULT_CHECKPOINT if checkpoint is None else Path(checkpoint)
    if not path.is_file():
        raise InputError(f"{path}: checkpoint not found" + ("" if checkpoint is not None else
                                                             " (the default REALM checkpoint; pass --checkpoint)"))
    return load(path)


def generate(audio: PathLike | np.ndarray, policy: Policy | PathLike | None = None, *,
             sample_rate_hz: int | None = None, seed: int = 0, history: FaceMotion | None = None,
             threads: int = 1) -> FaceMotion:
    """Listener face motion (robot preset) for a speaker recording: T = floor(duration x fps) frames at the
    policy's frame rate, with the gate per frame when the policy has one.

    `audio` is a file `load_audio` reads (WAV, or any format ffmpeg decodes) or mono samples with
    `sample_rate_hz`; `policy` a loaded policy or a checkpoint path (default: `load_policy()`); `history`
    the listener's motion before the clip (None: the neutral face); `seed` makes sampling repeatable;
    `threads` is torch's intra-op thread count while generating (1 is fastest at batch 1).
    """
    from realm_sim.audio import audio_features
    from realm_sim.util import torch_threads

    policy = _policy(policy)
    samples, rate_hz = _audio(audio, sample_rate_hz)
    if policy.preset != "robot":
        raise InputError(f"{_name(policy)}: generating from audio needs a robot-preset policy (log-mel features); "
                         f"this one is {policy.preset}")
    features = audio_features(samples, rate_hz, policy.fps)
    _check_preset(policy, "robot", len(constants.ARKIT_BLENDSHAPES), len(constants.HEAD_AXES), features.shape[1])
    with torch_threads(threads):
        return policy.generate(features, policy.fps, history=history, seed=seed)


def generate_split(data: PathLike | ListenerDataset, policy: Policy | PathLike | None = None, *,
                   split: str = "test", seed: int = 0, from_neutral: bool = False,
                   threads: int = 1) -> dict[str, FaceMotion]:
    """Face motion for every clip of a data set's split, by clip id, in the split's order.

    Clip i is generated with seed `seed + i`, from its first ground-truth listener frame (with
    `from_neutral`: from the neutral face, as a user starts it); `data` is a data set folder or an
    opened `ListenerDataset`, `policy` as for `generate`.
    """
    from realm_sim.data.datasets import ListenerDataset, open_dataset
    from realm_sim.util import torch_threads

    dataset = data if isinstance(data, ListenerDataset) else open_dataset(data)
    clips = dataset.clips(split)
    if not clips:
        raise InputError(f"{dataset.root}: split '{split}' has no clips")
    policy = _policy(policy)
    first = clips[0]
    _check_preset(policy, dataset.preset, first.listener_motion.expression.shape[1],
                  first.listener_motion.pose.shape[1], first.speaker_features.shape[1])
    motions = {}
    with torch_threads(threads):
        for i, clip in enumerate(clips):
            truth = clip.listener_motion
            history = None if from_neutral else FaceMotion(truth.expression[:1], truth.pose[:1], truth.fps,
                                                           truth.names)
            extra = {"speaker_motion": clip.speaker_motion} if getattr(policy, "needs_speaker_motion", False) else {}
            motion = policy.generate(clip.speaker_features, clip.fps, history=history, seed=seed + i, **extra)
            if motion.frames != clip.frames:
                raise InputError(f"policy {_name(policy)}: {motion.frames} frames for clip {clip.clip_id} "
                                 f"of {clip.frames} frames")
            motions[clip.clip_id] = motion
    return motions


def ground(motion: FaceMotion, *, spec: ChannelSpec | PathLike | None = None,
           rules: PathLike | None = None) -> Grounded:
    """The grounding path offline: retarget, centred smoothing, calibration (reference: the first second),
    clamp and Ruckig. Returns `Grounded`: `command` and `target` (ticks x 21, channel units, at the spec's
    servo rate `rate_hz`), `saturated` (frames x 21, the clamp's mask), `excess` (frames x 21, how far each
    target lay beyond its range, channel units), `guard_count`, `fps`, `ticks_per_frame`.

    `spec` is the channel spec (object or YAML path; default models/ameca_channels.yaml), `rules` a
    retargeting rules file (default models/ameca_retarget.yaml).
    """
    from realm_sim import grounding
    from realm_sim.grounding.retarget import load_rules

    spec = _spec(spec)
    return grounding.ground(motion, spec, load_rules(rules, channels=spec.names) if rules is not None else None)


def _check_motion_frames(motion: FaceMotion | None, commands: Grounded) -> None:
    """InputError unless `motion` (when given) has the commands' frames."""
    frames = commands.saturated.shape[0]
    if motion is not None and motion.frames != frames:
        raise InputError(f"motion: {motion.frames} frames, but the commands have {frames}")


def run_twin(commands: Grounded, out: PathLike | None = None, *, motion: FaceMotion | None = None,
             spec: ChannelSpec | PathLike | None = None, face: str = "skin", overwrite: bool = False,
             progress: bool = False) -> TwinRun:
    """Drive the twin with `commands` (from `ground`, with the same `spec`) and summarise the run:
    tracking error and lag per channel, saturation, range and rate violations of the command stream.

    With `out`, also writes the run folder there (commands.npz, tracking.csv, summary.json, and
    motion.npz when `motion` is given), refusing a non-empty folder unless `overwrite`. `face` is the
    face variant ("skin" or "primitive"). A diverging simulation raises `SimulationError`.
    """
    from realm_sim.atomic import output_folder
    from realm_sim.twin import runlog
    from realm_sim.twin.sim import simulate

    if motion is not None and out is None:
        raise InputError("motion: it is written to the run folder; give out as well")
    _check_motion_frames(motion, commands)
    spec = _spec(spec)
    twin = _twin(commands, spec, face)
    with (output_folder(out, overwrite=overwrite) if out is not None else nullcontext()) as folder:
        result = simulate(twin, commands.command, ticks_per_frame=commands.ticks_per_frame, progress=progress)
        logged = {"target": commands.target, "saturated": commands.saturated, "excess": commands.excess,
                  "fps": commands.fps, "force_limit": twin.force_limit()}
        summary = (runlog.summarize(result, spec, **logged) if folder is None
                   else runlog.write_run(folder, result, spec, motion=motion, **logged))
    return TwinRun(result=result, summary=summary, folder=None if out is None else Path(out))


def render_video(commands: Grounded, out: PathLike, *, audio: PathLike | np.ndarray | None = None,
                 sample_rate_hz: int | None = None, motion: FaceMotion | None = None,
                 spec: ChannelSpec | PathLike | None = None, face: str = "skin", camera: str = "front",
                 size: tuple[int, int] = constants.FACE_SIZE, strip: bool = False, overwrite: bool = False,
                 progress: bool = False) -> Path:
    """Render the twin driven by `commands` to an H.264 MP4 at `out`: one frame per motion frame at the
    commands' fps, the face `size` (width, height) pixels from the scene camera `camera`, with `audio` (a
    file or samples with `sample_rate_hz`, cut or padded with silence to the video's length) as its track.

    With `strip`, the video is the one `realm-sim demo` and `play --video` make: the face over the signal
    strip (half its height: the audio waveform, the gate of `motion` when given, key channels commanded vs
    achieved). The twin is run again on the commands (the simulation is deterministic: the frames show the
    run `run_twin` logged). Returns `out`.
    """
    import tempfile

    from realm_sim.twin.render import FaceRenderer
    from realm_sim.twin.sim import simulate
    from realm_sim.twin.video import RunRender
    from realm_sim.util import check_writable

    out = Path(out)
    check_writable(out, overwrite, "video")
    spec = _spec(spec)
    track_audio = _audio(audio, sample_rate_hz) if audio is not None else None
    _check_motion_frames(motion, commands)
    frames = commands.saturated.shape[0]
    twin = _twin(commands, spec, face)
    with (tempfile.TemporaryDirectory(prefix="realm_sim_track_") as scratch,
          FaceRenderer(twin, camera, *size) as renderer,
          RunRender(Path(scratch), renderer, fps=commands.fps, frames=frames,
                    command=commands.command, rate_hz=commands.rate_hz, strip=strip, audio=track_audio,
                    gate=None if motion is None else motion.gate, video_path=out) as render):
        simulate(twin, commands.command, ticks_per_frame=commands.ticks_per_frame, progress=progress,
                 on_frame=render.frame)
        render.finish()
    return out


def evaluate(pred: PathLike | Sequence[FaceMotion], truth: PathLike | Sequence[FaceMotion] | None = None, *,
             data: PathLike | None = None, split: str | None = None,
             speaker: PathLike | Sequence[FaceMotion] | None = None, samples: Sequence[PathLike] | None = None,
             appropriate: PathLike | None = None) -> dict:
    """The metrics report (docs/evaluation.md): per block (expression, pose) L1, FD, FID_fm, FID_Δfm, rPCC
    (with speaker motion) and variance; blinks, gate and drift analyses where they apply; the REACT metrics
    with `samples`. Values are raw (the CLI's tables scale some by 100).

    Either `data` and `split` with `pred` a prediction folder (`<pred>/<split>/<clip>.npz` or
    `<pred>/<clip>.npz`), optionally `samples` (S such folders, S >= 2, for the REACT metrics) and
    `appropriate` (default: the data set's appropriate set); or `truth`: with `pred`, `truth` and
    `speaker` folders of `.npz` files matched by name, or lists of FaceMotion matched by position.
    """
    from realm_sim import evaluation

    if (data is None) == (truth is None):
        raise InputError("evaluate: give either data= and split= or truth=")
    if data is None and (split or samples or appropriate):
        raise InputError("evaluate: split, samples and appropriate go with data=")
    if appropriate is not None and not samples:
        raise InputError("appropriate: needs samples (the method's samples to score against it)")
    if data is not None:
        if not split:
            raise InputError("data: needs split")
        if speaker is not None:
            raise InputError("speaker: goes with truth=; a data set brings its own speaker motion")
        paired = evaluation.pair_dataset(data, split, pred)
        if samples:
            evaluation.attach_react(paired, data, split, list(samples), appropriate)
    elif isinstance(pred, (str, os.PathLike)) != isinstance(truth, (str, os.PathLike)):
        raise InputError("evaluate: pred and truth must both be folders or both lists of FaceMotion")
    elif isinstance(pred, (str, os.PathLike)):
        paired = evaluation.pair_folders(pred, truth, speaker)
    else:
        paired = _pair_lists(list(pred), list(truth), None if speaker is None else list(speaker))
    return evaluation.evaluate(paired)


def _pair_lists(pred: list[FaceMotion], truth: list[FaceMotion], speaker: list[FaceMotion] | None):
    """A PairedSet of motions matched by position; InputError naming the first mismatch."""
    from realm_sim.evaluation import PairedSet

    if not truth or len(pred) != len(truth) or (speaker is not None and len(speaker) != len(truth)):
        raise InputError(f"evaluate: {len(pred)} predictions, {len(truth)} truths"
                         + (f", {len(speaker)} speaker motions" if speaker is not None else "")
                         + " (need the same number, at least one)")
    named = [("pred", pred)] + ([("speaker", speaker)] if speaker is not None else [])
    for i, g in enumerate(truth):
        validate_motion(g, f"truth[{i}]")
        for name, motions in named:
            m = validate_motion(motions[i], f"{name}[{i}]")
            if m.frames != g.frames or abs(m.fps - g.fps) > 1e-6:
                raise InputError(f"{name}[{i}]: {m.frames} frames at {m.fps:g} fps, "
                                 f"truth[{i}] {g.frames} at {g.fps:g}")
            if (m.expression.shape[1], m.pose.shape[1]) != (g.expression.shape[1], g.pose.shape[1]):
                raise InputError(f"{name}[{i}]: {m.expression.shape[1]} expression and {m.pose.shape[1]} pose "
                                 f"dimensions, truth[{i}] {g.expression.shape[1]} and {g.pose.shape[1]}")
    return PairedSet([str(i) for i in range(len(truth))], pred, truth, speaker)


def _policy(policy: Policy | PathLike | None) -> Policy:
    return load_policy(policy) if policy is None or isinstance(policy, (str, os.PathLike)) else policy


def _name(policy: Policy) -> str:
    return str(getattr(policy, "source", None) or policy.name)


def _check_preset(policy: Policy, preset: str, expression_dim: int, pose_dim: int, audio_dim: int) -> None:
    if hasattr(policy, "check_preset"):
        policy.check_preset(preset, expression_dim, pose_dim, audio_dim)


def _spec(spec: ChannelSpec | PathLike | None) -> ChannelSpec:
    from realm_sim.spec import load_spec

    if spec is None:
        return load_spec()
    return load_spec(spec) if isinstance(spec, (str, os.PathLike)) else spec


def _audio(audio: PathLike | np.ndarray, sample_rate_hz: int | None) -> tuple[np.ndarray, int]:
    """(mono float32 samples, rate in Hz) of a file or of samples given with their rate."""
    from realm_sim.audio import MAX_SAMPLE_RATE_HZ, MIN_SAMPLE_RATE_HZ, load_audio

    if isinstance(audio, (str, os.PathLike)):
        if sample_rate_hz is not None:
            raise InputError(f"{audio}: sample_rate_hz goes with samples; a file brings its own rate")
        return load_audio(audio)
    if sample_rate_hz is None:
        raise InputError("audio: samples need sample_rate_hz")
    if not MIN_SAMPLE_RATE_HZ <= sample_rate_hz <= MAX_SAMPLE_RATE_HZ:
        raise InputError(f"sample_rate_hz: {sample_rate_hz} Hz is outside {MIN_SAMPLE_RATE_HZ} to "
                         f"{MAX_SAMPLE_RATE_HZ} Hz")
    samples = np.asarray(audio, dtype=np.float32)
    if samples.ndim != 1 or samples.size == 0:
        raise InputError(f"audio: samples must be a non-empty 1-D (mono) array, got shape {samples.shape}")
    if not np.all(np.isfinite(samples)):
        raise InputError(f"audio: sample {int(np.argmin(np.isfinite(samples)))} is not finite")
    return samples, int(sample_rate_hz)


def _twin(commands: Grounded, spec: ChannelSpec, face: str) -> Twin:
    """The twin of `spec` with the `face` variant, checked to take `commands`."""
    from realm_sim.twin import Twin, face_scene

    channels = commands.command.shape[1] if commands.command.ndim == 2 else None
    if channels != len(spec) or abs(commands.rate_hz - spec.timing.servo_hz) > 1e-9:
        raise InputError(f"commands: {channels} channels at {commands.rate_hz:g} Hz, but {spec.path or 'the spec'} "
                         f"has {len(spec)} at {spec.timing.servo_hz:g} Hz (ground with the same spec)")
    return Twin(spec, face_scene(face))
