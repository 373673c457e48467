"""Blink analysis (paper appendix D): ground truth, REALM without refinement, with unmodulated noise, and REALM.

Blinks are measured three ways with the shared detector (openness below 0.5 for at least 2 frames):
from the motion's blendshapes (1 − eyeBlink), from the twin's achieved upper-lid state after the
full grounding path, and from rendered frames (visible eyeball pixels in the segmentation image over
the clip's median: the analogue of the paper's landmark-based measure). Rendering is slow on this
CPU, so the rendered measure covers the first `render_seconds` of each test clip; the other two cover
every frame. Rates and durations are pooled over the clips of the test split.
"""

from __future__ import annotations

import common
import numpy as np

from realm_sim import detectors
from realm_sim.motion import load_motion_npz

SPLIT = "test"
CONDITIONS = ("ground truth", "without refinement", "unmodulated noise", "REALM")
MEASURES = ("blendshapes", "twin eyelid", "rendered pixels")
PAPER = {"without refinement": (10.50, 74.65, 366.67), "unmodulated noise": (10.39, 341.32, 633.33),
         "REALM": (7.40, 18.45, 273.56)}  # ΔBPM, Δms, mean ms on ViCo (GT 292.01 ms)


def jobs(work, train, scale) -> list[tuple]:
    """The models this analysis trains (common.train's jobs): REALM and REALM with unmodulated noise, seed 0."""
    seed = scale.seeds[0]
    return [(common.realm_checkpoint, (work, train, scale, seed), o) for o in ({}, {"modulated_noise": False})]


def condition_motions(args, scale, train, data, clips) -> dict:
    seed = scale.seeds[0]
    full = common.realm_checkpoint(args.work, train, scale, seed)
    ckpts = {"without refinement": common.coarse_checkpoint(full),
             "unmodulated noise": common.realm_checkpoint(args.work, train, scale, seed, modulated_noise=False),
             "REALM": full}
    out = {"ground truth": [c.listener_motion for c in clips]}
    for name, ckpt in ckpts.items():
        pred = common.predictions(args.work, data, SPLIT, ckpt, seed)
        out[name] = [load_motion_npz(pred / SPLIT / f"{c.clip_id}.npz") for c in clips]
    return out


def plot(raster: dict, fps: float, clip_id: str, path) -> None:
    plt = common.pyplot()

    fig, ax = plt.subplots(figsize=(11, 4))
    labels = []
    for row, (label, blinks) in enumerate(raster.items()):
        ax.broken_barh([(s, d) for s, d in blinks], (row - 0.35, 0.7), color=f"C{row // len(MEASURES)}")
        labels.append(label)
    ax.set_yticks(range(len(labels)))
    ax.set_yticklabels(labels, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("time (s)")
    ax.set_title(f"Blinks on {clip_id} ({SPLIT}): each bar one detected blink")
    common.save_figure(fig, path)


def main() -> None:
    run = common.start(__doc__)
    args, scale, results, timer, train, data = run.args, run.scale, run.results, run.timer, run.train, run.data
    from realm_sim.data.datasets import open_dataset
    from realm_sim.spec import load_spec
    from realm_sim.twin import Twin
    from realm_sim.twin.render import (
        FaceRenderer,
    )

    common.train(jobs(args.work, train, scale), args.workers)
    clips = open_dataset(data).clips(SPLIT)
    fps = clips[0].fps
    motions = condition_motions(args, scale, train, data, clips)
    spec = load_spec()
    twin = Twin(spec)
    renderer = FaceRenderer(twin, "front", *scale.render_size)
    render_frames = int(scale.render_seconds * fps)
    stats, raster = {}, {}
    try:
        for name, per_clip in motions.items():
            series = {m: [] for m in MEASURES}
            for motion in per_clip:
                run = common.twin_pass(motion, spec, twin, renderer, render_frames)
                series["blendshapes"].append(detectors.eye_openness_from_blendshapes(motion.expression))
                series["twin eyelid"].append(run.openness_twin)
                series["rendered pixels"].append(run.openness_render)
            stats[name] = {m: detectors.blink_statistics(series[m], fps) for m in MEASURES}
            for m in MEASURES:
                raster[f"{name} · {m}"] = detectors.detect_blinks(series[m][0], fps)
    finally:
        renderer.close()
    # The rendered measure sees fewer frames: its errors are against GT's rendered measure on the same frames.
    for name in CONDITIONS:
        for m in MEASURES:
            s, g = stats[name][m], stats["ground truth"][m]
            s["rate_error_bpm"] = abs(s["rate_bpm"] - g["rate_bpm"])
            s["duration_error_ms"] = (abs(s["duration_ms"] - g["duration_ms"])
                                      if np.isfinite(s["duration_ms"]) and np.isfinite(g["duration_ms"]) else None)
    lines = ["| method | measured from | blinks | rate (BPM) | Δ rate (BPM) | mean duration (ms) | Δ duration (ms) |",
             "|---|---|---|---|---|---|---|"]
    for name in CONDITIONS:
        for m in MEASURES:
            s = stats[name][m]
            lines.append(f"| {name} | {m} | {s['blinks']} | {common.fmt(s['rate_bpm'], 2)} | "
                         f"{common.fmt(s['rate_error_bpm'], 2)} | {common.fmt(s['duration_ms'], 1)} | "
                         f"{common.fmt(s['duration_error_ms'], 1)} |")
    figure = results / "blink_raster.png"
    plot(raster, fps, clips[0].clip_id, figure)
    paper = ["| method | Δ rate (BPM) | Δ duration (ms) | mean duration (ms) |", "|---|---|---|---|"]
    paper += [f"| {k} | {v[0]:.2f} | {v[1]:.2f} | {v[2]:.2f} |" for k, v in PAPER.items()]
    frames_total = sum(c.frames for c in clips)
    body = [f"## This project: {len(clips)} {SPLIT} clips ({frames_total / fps:.0f} s); seed {scale.seeds[0]}", "",
            f"Rendered measure: first {scale.render_seconds:g} s of each clip at {scale.render_size[0]}×"
            f"{scale.render_size[1]} px ('front' camera); blendshape and twin measures: every frame.", "",
            *lines, "", f"Figure: `{figure.name}` (first test clip; rendered rows cover only the rendered span).", "",
            "## The paper (ViCo, rendered with PIRenderer + MediaPipe; GT 292.01 ms) — for reference, not comparable",
            "", *paper]
    common.write_results(results, "blink_analysis", "Blink analysis: blendshapes, twin eyelid and rendered pixels",
                         scale, timer.seconds, "\n".join(body),
                         {"train_data": str(train), "data": str(data), "split": SPLIT,
                          "render_frames_per_clip": render_frames, "render_size": scale.render_size, "stats": stats})


if __name__ == "__main__":
    main()
