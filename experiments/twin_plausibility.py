"""Twin plausibility (the stand-in for the paper's robot user study): every method's test-split motion through
the full grounding path and the MuJoCo twin.

Per method, pooled over clips: tracking RMSE and lag (commanded vs achieved), saturated and
rate-limited fractions, achieved jerk, peak actuator force against forcerange, overshoots, limit and
rate violations counted from the command stream, and blink retention (blinks in the achieved upper-lid
state over blinks in the motion's blendshapes, shared detector).
"""

from __future__ import annotations

import common
import numpy as np
from main_table import LABELS, METHODS

from realm_sim import detectors
from realm_sim.motion import load_motion_npz

SPLIT = "test"


def method_motions(args, scale, train, data, clips) -> dict:
    seed = scale.seeds[0]
    out = {"ground truth": [c.listener_motion for c in clips]}
    for m in METHODS:
        ckpt = (common.realm_checkpoint(args.work, train, scale, seed) if m == "realm"
                else common.baseline_checkpoint(args.work, train, scale, m, seed))
        pred = common.predictions(args.work, data, SPLIT, ckpt, seed)
        out[LABELS[m]] = [load_motion_npz(pred / SPLIT / f"{c.clip_id}.npz") for c in clips]
    return out


def aggregate(summaries: list[dict], blinks_motion: int, blinks_twin: int, durations: tuple) -> dict:
    chans = [ch for s in summaries for ch in s["channels"].values()]
    lags = [ch["lag_ms"] for ch in chans if ch["lag_ms"] is not None]
    forces = [ch["peak_force_ratio"] for ch in chans if ch["peak_force_ratio"] is not None]
    return {
        "rmse_mean": float(np.mean([ch["rmse"] for ch in chans])),
        "max_abs_error": float(np.max([ch["max_abs_error"] for ch in chans])),
        "lag_ms_median": float(np.median(lags)) if lags else None,
        "saturated_fraction": float(np.mean([ch["saturated_fraction"] for ch in chans])),
        "rate_limited_fraction": float(np.mean([ch["rate_limited_fraction"] for ch in chans])),
        "jerk_rms_mean": float(np.mean([ch["jerk_rms"] for ch in chans])),
        "peak_force_ratio_max": float(np.max(forces)) if forces else None,
        "overshoots": int(sum(s["overshoots"] for s in summaries)),
        "limit_violations": int(sum(s["limit_violations"] for s in summaries)),
        "rate_violations": int(sum(s["rate_violations"] for s in summaries)),
        "blinks_motion": blinks_motion, "blinks_twin": blinks_twin,
        "blink_retention": blinks_twin / blinks_motion if blinks_motion else None,
        "blink_duration_motion_ms": durations[0], "blink_duration_twin_ms": durations[1],
    }


def main() -> None:
    run = common.start(__doc__)
    args, scale, results, timer, train, data = run.args, run.scale, run.results, run.timer, run.train, run.data
    from realm_sim.data.datasets import open_dataset
    from realm_sim.spec import load_spec
    from realm_sim.twin import Twin

    clips = open_dataset(data).clips(SPLIT)
    fps = clips[0].fps
    spec = load_spec()
    twin = Twin(spec)
    table = {}
    for name, motions in method_motions(args, scale, train, data, clips).items():
        runs = [common.twin_pass(m, spec, twin) for m in motions]
        shapes = [detectors.eye_openness_from_blendshapes(m.expression) for m in motions]
        bm = detectors.blink_statistics(shapes, fps)
        bt = detectors.blink_statistics([r.openness_twin for r in runs], fps)
        table[name] = aggregate([r.summary for r in runs], bm["blinks"], bt["blinks"],
                                (bm["duration_ms"], bt["duration_ms"]))
    lines = ["| method | RMSE (channel units) | max error | median lag (ms) | saturated | rate-limited | "
             "achieved jerk RMS | peak force / range | overshoots | limit / rate violations | "
             "blinks motion → twin | retention | blink ms motion → twin |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in table.items():
        lines.append(f"| {name} | {common.fmt(r['rmse_mean'], 4)} | {common.fmt(r['max_abs_error'], 3)} | "
                     f"{common.fmt(r['lag_ms_median'], 1)} | {common.fmt(r['saturated_fraction'], 4)} | "
                     f"{common.fmt(r['rate_limited_fraction'], 4)} | {common.fmt(r['jerk_rms_mean'], 0)} | "
                     f"{common.fmt(r['peak_force_ratio_max'], 3)} | {r['overshoots']} | "
                     f"{r['limit_violations']} / {r['rate_violations']} | {r['blinks_motion']} → {r['blinks_twin']} | "
                     f"{common.fmt(r['blink_retention'], 2)} | {common.fmt(r['blink_duration_motion_ms'], 0)} → "
                     f"{common.fmt(r['blink_duration_twin_ms'], 0)} |")
    body = [f"## This project: {len(clips)} {SPLIT} clips through grounding and the twin (seed {scale.seeds[0]})", "",
            "RMSE, max error, lag: achieved vs commanded, averaged over the 21 channels (lag: median over "
            "channels that move). Saturated: frames whose target the clamp changed; rate-limited: ticks where "
            "the command is more than 1% of the span from the target. Jerk in channel units/s³ (mean over "
            "channels of the RMS).", "", *lines, "",
            "The paper's user study (MOS by 25 people on the physical Ameca) has no counterpart here; this "
            "table measures physical plausibility on the twin instead."]
    common.write_results(results, "twin_plausibility", "Twin plausibility: every method through grounding and the twin",
                         scale, timer.seconds, "\n".join(body),
                         {"train_data": str(train), "data": str(data), "split": SPLIT, "methods": table})


if __name__ == "__main__":
    main()
