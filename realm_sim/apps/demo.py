"""The end-to-end pipeline: speech -> listener motion -> grounding -> twin -> run folder and video.

`run_demo` is what `realm-sim demo` runs: every input is checked before the long stages start, each
stage shows a progress bar and is timed, and the run folder (docs/design.md, "Run folder") is written
through `output_folder`, so an interrupted run leaves nothing under the final name. `simulate_run`
(simulate through `realm_sim.twin.video.RunRender`, encode, write the run folder) is shared with
`realm-sim play`. `render_panels` drives several face
motions through one twin and writes them side by side as one labelled video (`realm-sim render`, the
study kit).
"""

from __future__ import annotations

import os
import time
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from realm_sim import constants
from realm_sim.atomic import output_folder, write_json
from realm_sim.errors import InputError
from realm_sim.motion import FaceMotion
from realm_sim.twin import face_scene
from realm_sim.twin.video import (
    RECORDING_FILE,
    STILL_FILE,
    VIDEO_FILE,
    RunRender,
    write_audio_track,
)
from realm_sim.util import check_writable, torch_threads

TIMINGS_FILE = "timings.json"
EXAMPLE_SPEECH = constants.ASSETS_DIR / "example_speech.wav"
PANEL_SIZE = (320, 320)  # one panel of a side-by-side render


@dataclass
class Stages:
    """Wall-clock and CPU seconds per stage, in the order run."""

    seconds: dict[str, float] = field(default_factory=dict)
    cpu_seconds: dict[str, float] = field(default_factory=dict)  # this process's CPU time (all threads)
    progress: bool = False  # show a one-step progress bar for stages without their own

    @contextmanager
    def time(self, name: str, bar: bool = True):
        start, cpu = time.perf_counter(), time.process_time()
        with tqdm(total=1, desc=name, unit="stage", disable=not (self.progress and bar),
                  bar_format="{desc}: {percentage:3.0f}%|{bar}| [{elapsed}]") as shown:
            yield
            shown.update(1)
        self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - start
        self.cpu_seconds[name] = self.cpu_seconds.get(name, 0.0) + time.process_time() - cpu

    @property
    def total_s(self) -> float:
        return float(sum(self.seconds.values()))

    def format(self) -> str:
        """'load 0.3 s, ground 1.2 s, ...; total 1.5 s'."""
        return ", ".join(f"{k} {v:.1f} s" for k, v in self.seconds.items()) + f"; total {self.total_s:.1f} s"


def load_policy_for_robot(checkpoint: str | os.PathLike | None):
    """The policy of `checkpoint` (default: REALM's robot checkpoint in assets/), checked to output the
    robot preset from log-mel features."""
    from realm_sim.api import load_policy
    from realm_sim.audio import FEATURE_DIM

    policy = load_policy(checkpoint)
    if hasattr(policy, "check_preset"):
        policy.check_preset("robot", len(constants.ARKIT_BLENDSHAPES), len(constants.HEAD_AXES), FEATURE_DIM)
    elif policy.preset != "robot":
        raise InputError(f"{checkpoint}: policy is for preset {policy.preset}; the twin needs the robot preset")
    return policy


def simulate_run(stages: Stages, folder: Path, twin, command: np.ndarray, fps: float, *, target=None,
                 saturated=None, excess=None, motion: FaceMotion | None = None, source: str | None = None,
                 render: RunRender | None = None, progress: bool = False):
    """Drive `twin` with `command` (ticks x C), rendering through `render`, then encode the video and write
    the run folder (`runlog.write_run`; target, saturated, excess as it takes them). (result, summary)."""
    from realm_sim.twin.runlog import write_run
    from realm_sim.twin.sim import simulate

    spec = twin.spec
    with stages.time("simulate + render" if render is not None else "simulate", bar=False):
        result = simulate(twin, command, on_frame=render.frame if render is not None else None,
                          ticks_per_frame=round(spec.timing.servo_hz / fps), progress=progress)
    if render is not None and render.writer is not None:
        with stages.time("encode"):
            render.finish()
    with stages.time("write run folder"):
        summary = write_run(folder, result, spec, fps=fps, force_limit=twin.force_limit(), target=target,
                            saturated=saturated, motion=motion, source=source, excess=excess)
        if render is not None and render.recording is not None:
            render.recording.log_channels(result.time_s, spec.names, command if target is None else target,
                                          result.command, result.achieved)
    return result, summary


@dataclass
class DemoResult:
    out: Path
    frames: int
    duration_s: float
    summary: dict
    stages: Stages
    files: dict[str, Path]
    listening: dict  # what the listener did: nods after pauses, blinks per minute (`evaluation`)


def run_demo(audio: str | os.PathLike | None = None, out: str | os.PathLike = "runs/demo", *,
             checkpoint: str | os.PathLike | None = None, seed: int = 0, spec_path=None, rules_path=None,
             video: bool = True, rerun: bool = False, overwrite: bool = False,
             size: tuple[int, int] = constants.FACE_SIZE, camera: str = "front", face: str = "skin",
             strip: bool = True, progress: bool = True) -> DemoResult:
    """Speech (WAV; default: the bundled example) to a run folder with motion, commands, tracking and
    summary and (by default) a video: the face (`face`: a key of constants.FACE_SCENES), and under it a
    strip half the face's height (`strip=False`, the study mode: the face alone)."""
    from threadpoolctl import threadpool_limits

    from realm_sim.audio import audio_features, load_audio
    from realm_sim.grounding import ground
    from realm_sim.grounding.retarget import load_rules
    from realm_sim.spec import load_spec
    from realm_sim.twin import Twin
    from realm_sim.twin.render import FaceRenderer, check_view

    stages = Stages(progress=progress)
    out = Path(out)
    scene = face_scene(face)
    audio_path = Path(audio) if audio is not None else EXAMPLE_SPEECH
    # Every input first: a bad file fails here, in a second, not after minutes of work.
    with stages.time("load", bar=False):  # no bar: an input error stays one line
        check_writable(out, overwrite, "output folder")
        samples, sample_rate = load_audio(audio_path)
        spec = load_spec(spec_path) if spec_path is not None else load_spec()
        rules = load_rules(rules_path, channels=spec.names) if rules_path is not None else None
        policy = load_policy_for_robot(checkpoint)
        twin = Twin(spec, scene)
        check_view(twin, camera, *size)
        fps = spec.timing.fps
        if abs(policy.fps - fps) > 1e-6:
            raise InputError(f"checkpoint runs at {policy.fps} fps but {spec.path or 'the spec'} has fps {fps}")

    # Resources close (and a partial video is discarded) before the folder is renamed or removed.
    inputs = (audio_path, spec_path, rules_path, checkpoint)
    with output_folder(out, overwrite=overwrite, inputs=inputs) as tmp, ExitStack() as resources:
        # One BLAS thread: the small FFTs and matrix products here lose time to thread hand-offs.
        resources.enter_context(threadpool_limits(1))
        renderer = resources.enter_context(FaceRenderer(twin, camera, *size)) if video or rerun else None
        with stages.time("features"):
            features = audio_features(samples, sample_rate, fps)
        with stages.time("generate", bar=False):
            motion = _generate(policy, features, fps, seed, progress)
        with stages.time("ground"):
            grounded = ground(motion, spec, rules)
        render = None
        if renderer is not None:
            render = resources.enter_context(RunRender(
                tmp, renderer, fps=fps, frames=motion.frames, command=grounded.command, rate_hz=grounded.rate_hz,
                video=video, rerun=rerun, strip=strip, audio=(samples, sample_rate), gate=motion.gate, still=True))
        _, summary = simulate_run(stages, tmp, twin, grounded.command, fps, target=grounded.target,
                                  saturated=grounded.saturated, excess=grounded.excess, motion=motion,
                                  source=str(audio_path), render=render, progress=progress)
        timings = {"audio": str(audio_path), "seed": seed, "checkpoint": str(getattr(policy, "source", checkpoint)),
                   "stages_s": stages.seconds, "stages_cpu_s": stages.cpu_seconds}
        write_json(timings, tmp / TIMINGS_FILE)
    from realm_sim.evaluation import blinks_per_minute, nods_after_pauses
    listening = {"nods": nods_after_pauses(motion, samples, sample_rate),
                 "blinks_per_minute": blinks_per_minute(motion)}
    return DemoResult(out=out, frames=motion.frames, duration_s=motion.frames / fps, summary=summary,
                      stages=stages, files=_demo_files(out, video, rerun), listening=listening)


def _demo_files(out: Path, video: bool, rerun: bool) -> dict[str, Path]:
    """Name -> path of each file of a demo's run folder."""
    from realm_sim.twin.runlog import (
        COMMANDS_FILE,
        MOTION_FILE,
        SUMMARY_FILE,
        TRACKING_FILE,
    )

    files = {"video": out / VIDEO_FILE, "still": out / STILL_FILE} if video else {}
    if rerun:
        files["recording"] = out / RECORDING_FILE
    for name, file in (("motion", MOTION_FILE), ("commands", COMMANDS_FILE), ("tracking", TRACKING_FILE),
                       ("summary", SUMMARY_FILE), ("timings", TIMINGS_FILE)):
        files[name] = out / file
    return files


def _generate(policy, features: np.ndarray, fps: float, seed: int, progress: bool) -> FaceMotion:
    """One clip from the policy, with a one-step progress bar (generation runs as one call)."""
    with tqdm(total=features.shape[0], unit="frame", desc="generate", disable=not progress) as bar, torch_threads(1):
        motion = policy.generate(features, fps, history=None, seed=seed)
        bar.update(features.shape[0])
    if not motion.is_robot_preset:
        raise InputError(f"{getattr(policy, 'source', 'policy')}: produced {motion.expression.shape[1]} expression "
                         "columns, not the 52 ARKit blendshapes the twin needs")
    return motion


def format_summary(result: DemoResult) -> str:
    """The closing summary: outputs, frames, tracking error, violations, saturation and rate limiting
    (`runlog.format_limits`), what the listener did, wall time per stage."""
    from realm_sim.twin.runlog import format_limits

    s = result.summary
    rmse = {name: c["rmse"] for name, c in s["channels"].items()}
    worst = max(rmse, key=rmse.get)
    lines = [f"demo: {result.frames} frames ({result.duration_s:.1f} s at {s['fps']:g} fps, "
             f"{s['ticks']} servo ticks at {s['servo_hz']:g} Hz) in {result.out}"]
    for name, path in result.files.items():
        lines.append(f"  {name:<10} {path}")
    lines.append(f"tracking: mean RMSE {np.mean(list(rmse.values())):.4f} (channel units), worst {worst} "
                 f"{rmse[worst]:.4f}; overshoots {s['overshoots']}")
    lines.append(f"violations: {s['limit_violations']} range, {s['rate_violations']} rate "
                 "(counted from commands.npz read back)")
    lines.extend(format_limits(s))
    nods = result.listening["nods"]
    lines.append(f"listening: {nods['nods']} nods after {nods['pauses']} pauses, "
                 f"{result.listening['blinks_per_minute']:.1f} blinks per minute")
    lines.append(f"wall time: {result.stages.format()}")
    return "\n".join(lines)


def render_panels(motions: list[FaceMotion], labels: list[str], out_video: str | os.PathLike, *,
                  audio: str | os.PathLike | None = None, spec=None, rules=None, camera: str = "front",
                  size: tuple[int, int] = PANEL_SIZE, face: str = "skin", progress: bool = False,
                  desc: str = "render", notice: str | None = None) -> int:
    """Ground each motion, run it through one twin, and write the faces side by side, labelled.

    Each motion's achieved pose is kept per frame (one pass of the twin per motion), then the frames
    are rendered panel by panel from those poses and written with the audio track. The video has the
    frames of the shortest motion. With `notice`, a caption bar under the panels shows that text from
    the middle of the clip on (the study kit's attention checks). Returns the frame count.
    """
    import tempfile

    import mujoco

    from realm_sim.audio import load_audio
    from realm_sim.grounding import ground
    from realm_sim.spec import load_spec
    from realm_sim.twin import Twin
    from realm_sim.twin.render import (
        FaceRenderer,
        VideoWriter,
    )
    from realm_sim.twin.sim import simulate
    from realm_sim.twin.strip import label_panel, side_by_side

    if len(motions) != len(labels) or not motions:
        raise ValueError(f"{len(motions)} motions for {len(labels)} labels")
    for motion, label in zip(motions, labels):
        if not motion.is_robot_preset:
            raise InputError(f"{label}: not the robot preset (52 ARKit blendshapes + head): the twin cannot play it")
    fps = {m.fps for m in motions}
    if len(fps) != 1:
        raise InputError(f"motions have different frame rates ({', '.join(f'{f:g}' for f in sorted(fps))} fps)")
    spec = spec if spec is not None else load_spec()
    twin = Twin(spec, face_scene(face))
    renderer = FaceRenderer(twin, camera, *size)
    poses = []
    try:
        for motion, label in zip(motions, labels):
            try:
                grounded = ground(motion, spec, rules)
            except InputError as err:  # a motion the spec cannot drive (its frame rate): name it
                raise InputError(f"{label}: {err}") from None
            qpos = []
            simulate(twin, grounded.command, ticks_per_frame=grounded.ticks_per_frame,
                     on_frame=lambda k: qpos.append(twin.data.qpos.copy()))
            poses.append(qpos)
        frames = min(len(q) for q in poses)
        bar_height = 2 * ((max(14, size[0] // 14) + 1) // 2)  # even, so the frame height stays even
        width, height = size[0] * len(motions), size[1] + bar_height * (2 if notice else 1)
        blank = label_panel(np.zeros((0, width, 3), np.uint8), "", bar_height)
        caption = label_panel(np.zeros((0, width, 3), np.uint8), notice, bar_height) if notice else None
        fps = fps.pop()
        with tempfile.TemporaryDirectory(prefix="realm_sim_track_") as scratch:
            track = None
            if audio is not None:
                track = write_audio_track(Path(scratch) / "track.wav", *load_audio(audio), frames, fps)
            with VideoWriter(out_video, fps, width, height, audio=track) as writer:
                for k in tqdm(range(frames), unit="frame", desc=desc, disable=not progress):
                    panels = []
                    for qpos, label in zip(poses, labels):
                        twin.data.qpos[:] = qpos[k]
                        mujoco.mj_forward(twin.model, twin.data)
                        panels.append(label_panel(renderer.render(), label, bar_height))
                    frame = side_by_side(panels)
                    if notice:
                        frame = np.concatenate([frame, caption if k >= frames // 2 else blank], axis=0)
                    writer.write(frame)
    finally:
        renderer.close()
    return frames
