"""Evaluation: pair predictions with ground truth; the paper's metrics, blinks and gate analyses, the REACT
metrics of S samples per clip against the appropriate set; tables."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from realm_sim import detectors
from realm_sim.atomic import json_safe
from realm_sim.data import appropriate, synth
from realm_sim.errors import InputError
from realm_sim.evaluation import metrics, react_metrics
from realm_sim.motion import FaceMotion, load_motion_npz

# The paper's table columns: (metric key, block, header).
TABLE_COLUMNS = [(m, b, f"{h} {'exp' if b == 'expression' else 'pose'}")
                 for m, h in (("l1", "L1"), ("fd", "FD"), ("fid_fm", "FIDfm"), ("fid_delta_fm", "FIDΔfm"),
                              ("rpcc", "rPCC"), ("var", "var"))
                 for b in metrics.BLOCKS]
SCALE_NOTE = "L1, FIDΔfm and pose FD are ×100 (JSON holds raw values); var → GT (GT's value in the row 'ground truth')."
MAX_LISTED = 8  # mismatches named in one error message


@dataclass
class PairedSet:
    """Prediction, ground truth and (optionally) speaker motion for the same clips, in the same order."""

    names: list[str]
    pred: list[FaceMotion]
    gt: list[FaceMotion]
    speaker: list[FaceMotion] | None = None
    truths: list[dict] | None = None  # the synthetic benchmark's truth.json per clip (cues)
    samples: list[list[FaceMotion]] | None = None  # S samples of the method per clip (REACT metrics)
    appropriate: list[list[FaceMotion]] | None = None  # the clip's appropriate set (REACT metrics)


def load_folder(folder: str | os.PathLike) -> dict[str, FaceMotion]:
    """Every `*.npz` face-motion file in a folder, by file stem."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder")
    files = sorted(folder.glob("*.npz"))
    if not files:
        raise InputError(f"{folder}: no .npz face-motion files")
    return {f.stem: load_motion_npz(f) for f in files}


def check_pairs(names: list[str], pred: dict[str, FaceMotion], gt: dict[str, FaceMotion], pred_dir: Path,
                what: str = "prediction") -> None:
    """Raise one InputError listing every missing file and every length or dimension mismatch."""
    problems = [f"{pred_dir / (n + '.npz')}: missing" for n in names if n not in pred]
    problems += [f"{pred_dir / (n + '.npz')}: no ground truth of that name" for n in sorted(set(pred) - set(names))]
    for n in names:
        if n not in pred:
            continue
        p, g = pred[n], gt[n]
        if p.frames != g.frames:
            problems.append(f"{pred_dir / (n + '.npz')}: {p.frames} frames, ground truth {g.frames}")
        if abs(p.fps - g.fps) > 1e-6:
            problems.append(f"{pred_dir / (n + '.npz')}: {p.fps:g} fps, ground truth {g.fps:g}")
        for block in metrics.BLOCKS:
            dp, dg = getattr(p, block).shape[1], getattr(g, block).shape[1]
            if dp != dg:
                problems.append(f"{pred_dir / (n + '.npz')}: {block} has {dp} dimensions, ground truth {dg}")
    if problems:
        more = f" (and {len(problems) - MAX_LISTED} more)" if len(problems) > MAX_LISTED else ""
        raise InputError(f"{what} does not match the ground truth: " + "; ".join(problems[:MAX_LISTED]) + more)


def pair_folders(pred_dir: str | os.PathLike, gt_dir: str | os.PathLike,
                 speaker_dir: str | os.PathLike | None = None) -> PairedSet:
    """Folders of face-motion `.npz` matched by file name."""
    gt = load_folder(gt_dir)
    names = sorted(gt)
    pred = load_folder(pred_dir)
    check_pairs(names, pred, gt, Path(pred_dir))
    speaker = None
    if speaker_dir is not None:
        spk = load_folder(speaker_dir)
        check_pairs(names, spk, gt, Path(speaker_dir), what="speaker motion")
        speaker = [spk[n] for n in names]
    return PairedSet(names, [pred[n] for n in names], [gt[n] for n in names], speaker)


def pair_dataset(root: str | os.PathLike, split: str, pred_dir: str | os.PathLike) -> PairedSet:
    """A data set's split and a policy's batch output (`<pred>/<split>/<clip>.npz`, or `<pred>/<clip>.npz`)."""
    from realm_sim.data.datasets import open_dataset

    clips = open_dataset(root).clips(split)
    pred_dir = _split_folder(pred_dir, split)
    gt = {c.clip_id: c.listener_motion for c in clips}
    names = [c.clip_id for c in clips]
    pred = load_folder(pred_dir)
    check_pairs(names, pred, gt, pred_dir)
    truths = [c.truth for c in clips] if all(c.truth is not None for c in clips) else None
    return PairedSet(names, [pred[n] for n in names], [gt[n] for n in names], [c.speaker_motion for c in clips],
                     truths)


def _split_folder(folder: str | os.PathLike, split: str) -> Path:
    folder = Path(folder)
    return folder / split if (folder / split).is_dir() else folder


def attach_react(paired: PairedSet, root: str | os.PathLike, split: str, sample_dirs: list[str | os.PathLike],
                 appropriate_dir: str | os.PathLike | None = None) -> PairedSet:
    """Add S samples per clip (one folder per sample: a batch output `<dir>/<split>/<clip>.npz` or
    `<dir>/<clip>.npz`, e.g. `realm-sim generate` with S seeds) and each clip's appropriate set
    (`appropriate.load_appropriate`; ROOT/appropriate/<split> unless `appropriate_dir`) for the REACT metrics."""
    if len(sample_dirs) < 2:
        raise InputError(f"the REACT metrics need at least 2 samples per clip (the challenges use 10), got "
                         f"{len(sample_dirs)} --samples folder(s)")
    gt = dict(zip(paired.names, paired.gt))
    per_sample = []
    for folder in sample_dirs:
        folder = _split_folder(folder, split)
        motions = load_folder(folder)
        check_pairs(paired.names, motions, gt, folder, what="sample")
        per_sample.append([motions[n] for n in paired.names])
    paired.samples = [list(clip) for clip in zip(*per_sample)]
    paired.appropriate = appropriate.load_appropriate(root, split, paired.names, paired.gt, appropriate_dir)
    return paired


def evaluate(paired: PairedSet) -> dict:
    """The report: per-block metrics, blink statistics (robot preset), gate analysis (when gates exist) and
    the REACT metrics (when `attach_react` gave samples and appropriate sets)."""
    report = {"clips": len(paired.names), "frames": int(sum(m.frames for m in paired.gt)),
              "fps": paired.gt[0].fps,
              "metrics": metrics.motion_metrics(paired.pred, paired.gt, paired.speaker),
              "table_scale": {f"{m}.{b}": s for (m, b), s in metrics.TABLE_SCALE.items()}}
    robot = all(m.is_robot_preset for m in paired.gt)
    report["blinks"] = blink_report(paired) if robot else None
    report["gate"] = gate_report(paired) if all(m.gate is not None for m in paired.pred) else None
    report["reaction_response"] = reaction_response(paired) if robot and paired.truths is not None else None
    report["drift"] = drift_report(paired.pred) if robot else None
    react = paired.samples is not None and paired.appropriate is not None
    report["react"] = react_metrics.react_metrics(paired.samples, paired.appropriate, paired.speaker) \
        if react else None
    return json_safe(report)


RESPONSE_FRAMES = 20  # a cue's response: the largest rise within this many frames after it
RANDOM_FRAMES_PER_CLIP = 200


def _rises(x: np.ndarray, frames: np.ndarray, sign: float) -> tuple[np.ndarray, np.ndarray]:
    """Per frame c: the largest rise sign * (x[c + k] - x[c - 1]), k < RESPONSE_FRAMES, and the whole course."""
    course = np.stack([sign * (x[frames + k] - x[frames - 1]) for k in range(RESPONSE_FRAMES)], axis=1)
    return course.max(axis=1), course


def reaction_response(paired: PairedSet, seed: int = 0) -> dict:
    """Cue-locked response of each reaction's channel, prediction vs ground truth (docs/evaluation.md).

    For every cue that can trigger the reaction (answered or not): the largest change of the channel within
    RESPONSE_FRAMES after the cue, from the frame just before it; averaged over cues, minus the same statistic
    at random frames (RANDOM_FRAMES_PER_CLIP per clip, the same frames for both). `fraction` is the
    prediction's value over the truth's. `onset_lag_frames`: where the cue-locked mean course first reaches
    half its peak.
    """
    rng = np.random.default_rng(seed)
    out = {}
    for kind, (block, column, sign) in synth.REACTION_CHANNELS.items():
        cue_types = synth.CUES_OF_REACTION[kind]
        sums = {"pred": [], "gt": []}
        courses = {"pred": [], "gt": []}
        random = {"pred": [], "gt": []}
        for pred, gt, truth in zip(paired.pred, paired.gt, paired.truths):
            t = gt.frames
            cues = np.array([c["frame"] for c in truth["cues"] if c["type"] in cue_types
                             and 1 <= c["frame"] < t - RESPONSE_FRAMES], np.int64)
            probe = rng.integers(1, t - RESPONSE_FRAMES, RANDOM_FRAMES_PER_CLIP) if t > RESPONSE_FRAMES + 1 else \
                np.zeros(0, np.int64)
            for label, m in (("pred", pred), ("gt", gt)):
                x = np.asarray(getattr(m, block), np.float64)[:, column]
                if len(cues):
                    peak, course = _rises(x, cues, sign)
                    sums[label].append(peak)
                    courses[label].append(course)
                if len(probe):
                    random[label].append(_rises(x, probe, sign)[0])
        row = {"cues": int(sum(len(v) for v in sums["gt"]))}
        for label in ("pred", "gt"):
            if not sums[label]:
                row[label] = row[f"{label}_onset_lag_frames"] = None
                continue
            cue_mean = float(np.concatenate(sums[label]).mean())
            chance = float(np.concatenate(random[label]).mean()) if random[label] else 0.0
            row[label] = cue_mean - chance
            course = np.concatenate(courses[label]).mean(axis=0)
            half = course >= 0.5 * course.max()
            row[f"{label}_onset_lag_frames"] = int(np.argmax(half)) if course.max() > 0 else None
        row["fraction"] = (row["pred"] / row["gt"]) if row.get("gt") else None
        out[kind] = row
    return out


def drift_report(motions: list[FaceMotion]) -> dict:
    """Head drift of generated motion: per angle, the largest excursion from the first frame and the linear
    trend over each clip (slope x duration), in degrees; the largest of each over the clips."""
    angles = ("pitch", "yaw", "roll")
    excursion, trend = np.zeros(3), np.zeros(3)
    for m in motions:
        head = np.degrees(np.asarray(m.head, np.float64))
        excursion = np.maximum(excursion, np.abs(head - head[0]).max(axis=0))
        if m.frames > 1:
            slope = np.polyfit(np.arange(m.frames) / m.fps, head, 1)[0]
            trend = np.where(np.abs(slope * m.frames / m.fps) > np.abs(trend), slope * m.frames / m.fps, trend)
    return {"max_excursion_deg": dict(zip(angles, excursion.tolist())), "trend_deg": dict(zip(angles, trend.tolist())),
            "max_abs_angle_deg": dict(zip(angles, np.max([np.abs(np.degrees(m.head)).max(axis=0)
                                                           for m in motions], axis=0).tolist()))}


def blink_report(paired: PairedSet) -> dict:
    """Blink count, rate and mean duration of prediction and ground truth from 1 − eyeBlink, with their errors."""
    out = {label: detectors.blink_statistics(
        [detectors.eye_openness_from_blendshapes(m.expression) for m in motions], fps=motions[0].fps)
        for label, motions in (("pred", paired.pred), ("gt", paired.gt))}
    out.update(blink_errors(out["pred"], out["gt"]))
    return out


def blink_errors(pred: dict, gt: dict) -> dict:
    """|BPM_P − BPM_G| and |mean duration_P − mean duration_G| (ms; None when either has no blinks)."""
    return {"rate_error_bpm": abs(pred["rate_bpm"] - gt["rate_bpm"]),
            "duration_error_ms": _abs_diff(pred["duration_ms"], gt["duration_ms"])}


def gate_report(paired: PairedSet, n_shifts: int = 200, seed: int = 0) -> dict:
    """Per block of the ground-truth listener: gate-peak alignment to its velocity onsets (with chance
    baseline) and decile velocity; with a benchmark's truth, `cues`: the alignment to the known cue onsets."""
    gates = [m.gate for m in paired.pred]
    out = {}
    for block in metrics.BLOCKS:
        motion = [getattr(m, block) for m in paired.gt]
        out[block] = {"onset_alignment": detectors.onset_alignment(motion, gates, n_shifts=n_shifts, seed=seed),
                      "decile_velocity": detectors.decile_velocity(motion, gates)}
    if paired.truths is not None:
        cues = [[c["frame"] for c in truth["cues"]] for truth in paired.truths]
        out["cues"] = detectors.onset_alignment([m.expression for m in paired.gt], gates, n_shifts=n_shifts,
                                                seed=seed, onsets=cues)
    return out


def _abs_diff(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)) else abs(a - b)


def cell(value: float | None, metric: str, block: str, std: float | None = None) -> str:
    """One table cell in the paper's scaling (see SCALE_NOTE)."""
    if value is None or not math.isfinite(value):
        return "n/a"
    scale = metrics.TABLE_SCALE.get((metric, block), 1.0)
    spec = ".4g" if metric == "var" else (".4f" if metric in ("rpcc", "fid_fm") and scale == 1.0 else ".3f")
    text = f"{value * scale:{spec}}"
    if std is not None and math.isfinite(std):
        text += f" ± {std * scale:{spec}}"
    return text


def table_rows(block_metrics: dict, std: dict | None = None, gt_var: bool = False) -> list[str]:
    """The 12 cells of the paper's row for one method (or the ground truth's var when gt_var)."""
    cells = []
    for m, b, _ in TABLE_COLUMNS:
        if gt_var:
            cells.append(cell(block_metrics[b]["var_gt"], "var", b) if m == "var" else "–")
        else:
            cells.append(cell(block_metrics[b].get(m), m, b, None if std is None else std[b].get(m)))
    return cells


def markdown_table(rows: list[tuple[list[str], list[str]]], lead_headers: list[str]) -> str:
    """A markdown table: each row is (leading cells, metric cells)."""
    headers = lead_headers + [h for _, _, h in TABLE_COLUMNS]
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(lead + cells) + " |" for lead, cells in rows]
    return "\n".join(lines)


REACT_COLUMNS = [(m, b, f"{h} {'exp' if b == 'expression' else 'pose'}")
                 for m, h in (("frcorr", "FRCorr"), ("frdist", "FRDist"), ("frdiv", "FRDiv"), ("frvar", "FRVar"),
                              ("frdvs", "FRDvs"), ("frsyn", "FRSyn"))
                 for b in metrics.BLOCKS]
REACT_NOTE = ("REACT metrics: FRCorr ↑, FRDist ↓ against the appropriate set; FRDiv, FRVar, FRDvs and FRSyn (frames) "
              "→ the appropriate set's own (its row).")


def react_table(rows: list[tuple[list[str], dict, bool]], lead_headers: list[str]) -> str:
    """A markdown table of REACT metrics: each row is (leading cells, report['react'], own), where `own` rows
    show the appropriate set's own diversity and synchrony (the `*_gt` values)."""
    headers = lead_headers + [h for _, _, h in REACT_COLUMNS]
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    for lead, react, gt in rows:
        cells = []
        for m, b, _ in REACT_COLUMNS:
            if gt and m in ("frcorr", "frdist"):
                cells.append("–")
                continue
            value = react[b].get(f"{m}_gt" if gt else m)
            spec = {"frcorr": ".4f", "frdist": ".3f", "frsyn": ".1f"}.get(m, ".4g")
            cells.append("n/a" if value is None or not math.isfinite(value) else f"{value:{spec}}")
        lines.append("| " + " | ".join(lead + cells) + " |")
    return "\n".join(lines)


def format_report(report: dict, label: str = "prediction") -> str:
    """The report as a printed table plus blink and gate lines."""
    m = report["metrics"]
    text = [markdown_table([([label], table_rows(m)), (["ground truth"], table_rows(m, gt_var=True))], ["method"]),
            SCALE_NOTE, f"clips: {report['clips']}, frames: {report['frames']}"]
    if "rpcc" not in m["expression"]:
        text.append("rPCC and paired FD need the speaker's motion (--speaker).")
    for block in metrics.BLOCKS:
        for key in ("fid_fm_skipped", "fid_delta_fm_skipped"):
            if m[block][key]:
                text.append(f"{block} {key.replace('_skipped', '')}: {m[block][key]} sequences too short, skipped")
    b = report.get("blinks")
    if b:
        text.append(f"blinks: rate {_fmt(b['pred']['rate_bpm'])} BPM (GT {_fmt(b['gt']['rate_bpm'])}), "
                    f"mean duration {_fmt(b['pred']['duration_ms'])} ms (GT {_fmt(b['gt']['duration_ms'])}); "
                    f"Δrate {_fmt(b['rate_error_bpm'])} BPM, Δduration {_fmt(b['duration_error_ms'])} ms")
    for kind, r in (report.get("reaction_response") or {}).items():
        text.append(f"{kind}: cue-locked response {_fmt(r['pred'], 4)} (GT {_fmt(r['gt'], 4)}), "
                    f"{_fmt(None if r['fraction'] is None else 100 * r['fraction'], 0)}% of the truth's over "
                    f"{r['cues']} cues; onset {r['pred_onset_lag_frames']} frames (GT {r['gt_onset_lag_frames']})")
    d = report.get("drift")
    if d:
        text.append("head drift: largest excursion "
                    + ", ".join(f"{k} {v:.1f}°" for k, v in d["max_excursion_deg"].items())
                    + "; trend " + ", ".join(f"{k} {v:+.1f}°" for k, v in d["trend_deg"].items()))
    r = report.get("react")
    if r:
        text += [react_table([([label], r, False), (["appropriate set"], r, True)], ["method"]), REACT_NOTE,
                 f"REACT: {', '.join(map(str, r['samples_per_clip']))} samples per clip against "
                 f"{', '.join(map(str, r['appropriate_per_clip']))} appropriate reactions; FRSyn lags within "
                 f"±{r['max_lag_frames']} frames"]
        for block in metrics.BLOCKS:
            if r[block].get("frsyn_skipped"):
                text.append(f"{block} FRSyn: {r[block]['frsyn_skipped']} samples constant, left out")
    gate = report.get("gate") or {}
    for block in (b for b in metrics.BLOCKS if b in gate):
        a, d = gate[block]["onset_alignment"], gate[block]["decile_velocity"]
        text.append(f"gate vs GT {block} onsets: {_alignment(a)}; top−bottom decile velocity "
                    f"{_fmt(d['mean_difference'], 5)} (paired t p {_fmt(d['p_ttest'], 4)})")
    if "cues" in gate:
        text.append(f"gate vs the truth's cue onsets: {_alignment(gate['cues'])}")
    return "\n".join(text)


def _alignment(a: dict) -> str:
    return (f"{a['onsets']} onsets, median offset {_fmt(a['median_offset_frames'])} frames, mean "
            f"{_fmt(a['mean_offset_frames'])}, mean |offset| {_fmt(a['mean_abs_offset_frames'])} (chance "
            f"{_fmt(a['chance_mean_abs_offset_frames'])}, p {_fmt(a['p_chance'])})")


def _fmt(x: float | None, digits: int = 2) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


NOD_WINDOW_FRAMES = 20  # a nod after a pause: the head's largest dip within this many frames
NOD_MIN_DEG = 1.0  # a dip of at least this much counts as a nod


def nods_after_pauses(motion: FaceMotion, samples: np.ndarray, sample_rate_hz: float, seed: int = 0) -> dict:
    """Where the truth is unknown: the head-pitch dip (deg, down positive) within NOD_WINDOW_FRAMES after each
    pause onset the energy detector finds in the audio (`detectors.speech_cues`), its mean beside the same at
    random frames, and `nods`, the pauses followed by a dip of at least NOD_MIN_DEG."""
    pauses = detectors.speech_cues(samples, sample_rate_hz, motion.fps, motion.frames)["pause_onset"]
    pitch = np.degrees(np.asarray(motion.head, np.float64)[:, 0])
    last = motion.frames - NOD_WINDOW_FRAMES

    def dips(frames: np.ndarray) -> list[float]:
        return [float((pitch[f - 1] - pitch[f:f + NOD_WINDOW_FRAMES]).max()) for f in frames if 1 <= f < last]

    after = dips(pauses)
    anywhere = dips(np.random.default_rng(seed).integers(1, max(2, last), 300)) if last > 1 else []
    return {"pauses": len(after), "nods": int(sum(d >= NOD_MIN_DEG for d in after)),
            "dip_after_pauses_deg": float(np.mean(after)) if after else None,
            "dip_at_random_frames_deg": float(np.mean(anywhere)) if anywhere else None}


def blinks_per_minute(motion: FaceMotion) -> float:
    """Blinks per minute of robot-preset motion, by the shared detector on 1 - eyeBlink."""
    found = detectors.detect_blinks(detectors.eye_openness_from_blendshapes(motion.blendshapes), motion.fps)
    return detectors.blink_rate_bpm(found, motion.frames / motion.fps)
