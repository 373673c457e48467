"""Gate analysis (paper appendix A): gate peaks vs ground-truth reaction onsets with a chance baseline, and
ground-truth velocity in the top vs bottom decile of gate values within clips, for REALM on the test split.

The chance baseline repeats the nearest-peak analysis with each clip's gate circularly shifted by a
random amount (200 shifts): offsets only mean something where they beat it.
"""

from __future__ import annotations

import common
import numpy as np

from realm_sim import detectors
from realm_sim.evaluation import metrics
from realm_sim.motion import load_motion_npz

SPLIT = "test"


def plot(gate: np.ndarray, onsets: np.ndarray, velocity: np.ndarray, fps: float, title: str, path) -> None:
    plt = common.pyplot()

    t = np.arange(len(gate)) / fps
    fig, ax = plt.subplots(figsize=(11, 3.2))
    ax.plot(t, gate, color="C0", label="gate g")
    peaks = detectors.gate_peaks(gate)
    ax.plot(t[peaks], gate[peaks], "v", color="C0", markersize=4, label="gate peaks")
    ax2 = ax.twinx()
    ax2.plot(t, velocity, color="0.6", linewidth=0.8, label="GT listener velocity")
    for k in onsets:
        ax.axvline(k / fps, color="C3", alpha=0.5, linewidth=0.8)
    ax.plot([], [], color="C3", label="cue onsets")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("gate")
    ax2.set_ylabel("velocity")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=7)
    common.save_figure(fig, path)


def main() -> None:
    run = common.start(__doc__)
    args, scale, results, timer, train, data = run.args, run.scale, run.results, run.timer, run.train, run.data
    common.train([(common.realm_checkpoint, (args.work, train, scale, s), {}) for s in scale.seeds], args.workers)
    per_seed = {}
    for seed in scale.seeds:
        ckpt = common.realm_checkpoint(args.work, train, scale, seed)
        pred = common.predictions(args.work, data, SPLIT, ckpt, seed)
        per_seed[str(seed)] = {"pred": str(pred), "gate": common.evaluate(data, SPLIT, pred)["gate"]}
    lines = ["| seed | block | onsets | gate peaks /100 frames | median offset | mean offset | mean abs offset | "
             "chance mean abs offset | p (chance ≤ real) | top−bottom decile ΔV | paired t p | Wilcoxon p |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for seed, r in per_seed.items():
        for block in metrics.BLOCKS:
            a, d = r["gate"][block]["onset_alignment"], r["gate"][block]["decile_velocity"]
            lines.append(f"| {seed} | {block} | {a['onsets']} | {common.fmt(a['peaks_per_100_frames'], 2)} | "
                         f"{common.fmt(a['median_offset_frames'], 2)} | {common.fmt(a['mean_offset_frames'], 2)} | "
                         f"{common.fmt(a['mean_abs_offset_frames'], 2)} | "
                         f"{common.fmt(a['chance_mean_abs_offset_frames'], 2)} | {common.fmt(a['p_chance'], 3)} | "
                         f"{common.fmt(d['mean_difference'], 5)} | {common.fmt(d['p_ttest'], 4)} | "
                         f"{common.fmt(d['p_wilcoxon'], 4)} |")
        a = r["gate"]["cues"]
        lines.append(f"| {seed} | the truth's cue onsets | {a['onsets']} | "
                     f"{common.fmt(a['peaks_per_100_frames'], 2)} | "
                     f"{common.fmt(a['median_offset_frames'], 2)} | {common.fmt(a['mean_offset_frames'], 2)} | "
                     f"{common.fmt(a['mean_abs_offset_frames'], 2)} | "
                     f"{common.fmt(a['chance_mean_abs_offset_frames'], 2)} | {common.fmt(a['p_chance'], 3)} "
                     "| – | – | – |")
    verdict = "; ".join(f"seed {seed}: mean |offset| {common.fmt(r['gate']['cues']['mean_abs_offset_frames'], 2)} "
                        f"frames against chance {common.fmt(r['gate']['cues']['chance_mean_abs_offset_frames'], 2)}, "
                        f"p = {common.fmt(r['gate']['cues']['p_chance'], 3)}" for seed, r in per_seed.items())
    # Figure: the first test clip of seed 0.
    from realm_sim.data.datasets import open_dataset

    clip = open_dataset(data).clips(SPLIT)[0]
    first = next(iter(per_seed.values()))
    motion = load_motion_npz(f"{first['pred']}/{SPLIT}/{clip.clip_id}.npz")
    figure = results / "gate_trace.png"
    block = clip.listener_motion.expression
    cues = np.array([c["frame"] for c in clip.truth["cues"]], np.int64)
    plot(motion.gate, cues, detectors.motion_velocity(block), clip.fps,
         f"REALM gate on {clip.clip_id} ({SPLIT}) and the truth's cue onsets", figure)
    body = [f"## This project: REALM on the {SPLIT} split of the synthetic benchmark", "",
            "Offsets in frames (peak − onset; 1 frame = 33.3 ms). Onsets: the benchmark's known cue onsets (pauses, "
            "emphases, laughter: `truth.json`), and GT listener velocity (norm of the frame difference over the "
            "block) crossing mean + 0.5 std upward. p: the share of 200 circular shifts of each clip's gate whose "
            "mean |offset| is at most the real one.", "",
            f"**Gate peaks against the truth's cue onsets: {verdict}.**", "", *lines, "",
            f"Figure: `{figure.name}`.", "",
            "## The paper (ViCo D_test) — for reference, not comparable", "",
            "515 reactions, mean offset −0.50 frames, median 0.00 frames; top − bottom decile ΔV 0.0051, "
            "p = 3.2e-5 (no chance baseline reported)."]
    common.write_results(results, "gate_analysis", "Gate analysis with a chance baseline", scale, timer.seconds,
                         "\n".join(body),
                         {"train_data": str(train), "data": str(data), "split": SPLIT, "seeds": per_seed})


if __name__ == "__main__":
    main()
