"""The exact appropriate set of a synthetic benchmark: fresh draws of each clip's listener for the same speaker.

Real data sets approximate the set of reactions appropriate to a speaker clip by clustering similar
speaker clips. The synthetic benchmark knows it: the listener's motion is `synth.listener_motion` of the
clip's listener (its identity: amplitude, reactivity, blink rate, ...) given the speaker's cues, the
clip's length, frame rate and lag. A draw keeps all of those and redraws everything random in the
listener (sway, gaze, rest smile, which cues it answers and how, jitter of the lag, blinks) from
`synth.redraw_rng(benchmark seed, clip index, draw seed, draw)`. Speaker audio, speaker motion and cues
are untouched: they are read from the clip's truth.json.

Layout (docs/data.md): `ROOT/appropriate/<split>/appropriate.json` (index) and
`ROOT/appropriate/<split>/<clip_id>/draw_<d>.npz` (face motion, the robot preset).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from realm_sim.atomic import output_folder, write_json
from realm_sim.data import synth
from realm_sim.errors import InputError
from realm_sim.motion import FaceMotion, load_motion_npz, save_motion_npz

FOLDER = "appropriate"
INDEX = "appropriate.json"
FORMAT = "realm-sim-appropriate"
MAX_DRAWS = 1000


def folder_of(root: str | os.PathLike, split: str) -> Path:
    """Where the appropriate set of `split` lives: ROOT/appropriate/<split>."""
    return Path(root) / FOLDER / split


def draw_name(draw: int, draws: int) -> str:
    return f"draw_{draw:0{max(2, len(str(draws - 1)))}d}.npz"


def _benchmark(root: Path) -> tuple[dict, synth.SynthConfig]:
    meta_path = root / "dataset.json"
    if not meta_path.is_file():
        raise InputError(f"{root}: not a synthetic benchmark (no dataset.json); the appropriate set is drawn "
                         "from the benchmark's own listener")
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as err:
        raise InputError(f"{meta_path}: not readable JSON ({err})") from None
    if meta.get("format") != "realm-sim-synth" or "listeners" not in meta or "generator" not in meta:
        raise InputError(f"{meta_path}: not written by `realm-sim dataset synth` (format realm-sim-synth with "
                         "generator and listeners)")
    version = meta["generator"].get("version")
    if version != synth.GENERATOR_VERSION:
        raise InputError(f"{meta_path}: generator version {version}, this realm-sim draws listeners of version "
                         f"{synth.GENERATOR_VERSION}; regenerate the benchmark")
    return meta, synth.config_of(root)


def draw_listeners(root: str | os.PathLike, split: str, draws: int, seed: int = 0,
                   every_listener: bool = False) -> dict[str, list[FaceMotion]]:
    """Per clip id of `split` (in the data set's order), `draws` fresh draws of its listener (FaceMotion).

    With `every_listener`, `draws` draws of each of the benchmark's listeners instead, for the same cues (the
    population's reactions: what a method that does not know the listener could expect); listener k of the
    benchmark's list draws with seed `seed + MAX_DRAWS * (k + 1)`."""
    root = Path(root)
    if not 1 <= draws <= MAX_DRAWS:
        raise InputError(f"--draws must be 1 to {MAX_DRAWS}, got {draws}")
    meta, config = _benchmark(root)
    if split not in meta["splits"]:
        raise InputError(f"{root}: no split '{split}' (splits: {', '.join(meta['splits'])})")
    listeners = {entry["listener_id"]: synth.Listener(**{**entry, "pose_offset_rad": tuple(entry["pose_offset_rad"])})
                 for entry in meta["listeners"]}
    index_of = {clip_id: i for i, (clip_id, _, _) in enumerate(synth.plan_splits(config))}
    out = {}
    for clip_id in meta["splits"][split]:
        truth_path = root / split / clip_id / "truth.json"
        try:
            truth = json.loads(truth_path.read_text())
        except (OSError, ValueError) as err:
            raise InputError(f"{truth_path}: cannot read the clip's truth ({err})") from None
        if clip_id not in index_of or truth.get("listener_id") not in listeners:
            raise InputError(f"{truth_path}: clip or listener not in the benchmark's plan ({clip_id}, "
                             f"{truth.get('listener_id')})")
        cues = [(int(c["frame"]), str(c["type"])) for c in truth["cues"]]
        frames, lag = int(truth["frames"]), int(truth["lag_frames"])
        who = list(enumerate(listeners.values())) if every_listener else [(-1, listeners[truth["listener_id"]])]
        out[clip_id] = [FaceMotion(x, head, config.fps) for k, listener in who for x, head in synth.redraw_motions(
            config, index_of[clip_id], listener, cues, frames, lag, draws, seed + MAX_DRAWS * (k + 1))]
    return out


def write_appropriate(root: str | os.PathLike, split: str, draws: int, seed: int = 0, overwrite: bool = False,
                      as_samples: str | os.PathLike | None = None) -> Path:
    """Write the appropriate set of `split` to ROOT/appropriate/<split> (atomically; an existing set only with
    `overwrite`) and return that folder.

    With `as_samples`, write the draws instead as a method's samples, DIR/draw_<d>/<split>/<clip_id>.npz (the
    layout `realm-sim generate` writes and `realm-sim evaluate --samples` reads), so the benchmark's own
    listener can be scored like any method; use another `seed` than the appropriate set's.
    """
    root = Path(root)
    target = Path(as_samples) if as_samples is not None else folder_of(root, split)
    with output_folder(target, overwrite=overwrite, inputs=(root / split, root / "dataset.json")) as tmp:
        sets = draw_listeners(root, split, draws, seed)  # after the refusal of an existing folder, not before
        index = {"format": FORMAT, "split": split, "draws": draws, "seed": seed,
                 "generator_version": synth.GENERATOR_VERSION,
                 "rng": "numpy default_rng([benchmark seed, clip index, synth.REDRAW_STREAM, seed, draw])",
                 "clips": {clip_id: [draw_name(d, draws) for d in range(draws)] for clip_id in sets}}
        for clip_id, motions in sets.items():
            for d, motion in enumerate(motions):
                if as_samples is None:
                    save_motion_npz(tmp / clip_id / draw_name(d, draws), motion)
                else:
                    save_motion_npz(tmp / Path(draw_name(d, draws)).stem / split / f"{clip_id}.npz", motion)
        write_json({**index, "layout": "samples" if as_samples is not None else "appropriate"}, tmp / INDEX)
    return target


def load_appropriate(root: str | os.PathLike, split: str, clip_ids: list[str], gt: list[FaceMotion],
                     folder: str | os.PathLike | None = None) -> list[list[FaceMotion]]:
    """The appropriate set of each clip (in `clip_ids`' order), checked against the clip's ground truth
    `gt` (frames, fps, dimensions). A missing set is an InputError saying how to write it."""
    folder = Path(folder) if folder is not None else folder_of(root, split)
    index_path = folder / INDEX
    if not index_path.is_file():
        raise InputError(f"{folder}: no appropriate set ({INDEX} missing); write it with `realm-sim dataset "
                         f"appropriate --data {root} --split {split} --draws 10`")
    try:
        index = json.loads(index_path.read_text())
    except (OSError, ValueError) as err:
        raise InputError(f"{index_path}: not readable JSON ({err})") from None
    if index.get("format") != FORMAT or index.get("layout", "appropriate") != "appropriate":
        raise InputError(f"{index_path}: not an appropriate set (format {FORMAT}, layout appropriate)")
    if index.get("split") != split:
        raise InputError(f"{index_path}: the appropriate set of split '{index.get('split')}', not '{split}'")
    missing = [c for c in clip_ids if c not in index.get("clips", {})]
    if missing:
        raise InputError(f"{index_path}: no draws for {len(missing)} clip(s) of split '{split}' ("
                         + ", ".join(missing[:8]) + (", ..." if len(missing) > 8 else "") + "); write it again")
    out = []
    for clip_id, truth in zip(clip_ids, gt, strict=True):
        motions = []
        for name in index["clips"][clip_id]:
            path = folder / clip_id / name
            m = load_motion_npz(path)
            if m.frames != truth.frames or abs(m.fps - truth.fps) > 1e-6 or \
                    m.expression.shape[1] != truth.expression.shape[1] or m.pose.shape[1] != truth.pose.shape[1]:
                raise InputError(f"{path}: {m.frames} frames at {m.fps:g} fps, {m.expression.shape[1]}+"
                                 f"{m.pose.shape[1]} dimensions; the clip has {truth.frames} at {truth.fps:g} fps, "
                                 f"{truth.expression.shape[1]}+{truth.pose.shape[1]}")
            motions.append(m)
        if not motions:
            raise InputError(f"{index_path}: clip {clip_id} has no draws")
        out.append(motions)
    return out
