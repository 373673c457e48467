"""The results table and the choice per group: feasibility checks, the Pareto front and its knee."""

from __future__ import annotations

import numpy as np

from realm_sim.apps.tuning.grid import Grid, Setting
from realm_sim.apps.tuning.probes import (
    BLINK_CHANNELS,
    BLINK_TRAVEL_MIN,
    NOD_AMPLITUDE_MIN,
    NOD_CHANNEL,
    NOD_LAG_MAX_MS,
)

FORCE_RATIO_MAX = 1.0  # peak |force| may reach, not exceed, the actuator's forcerange
BLINK_RETENTION_MIN = 0.9  # share of the input's blinks still detected in the achieved lids
GROUP_METRICS = ("tracking_rmse", "tracking_lag_ms", "servo_rmse", "lag_ms", "saturated_fraction",
                 "rate_limited_fraction", "jerk", "peak_force_ratio", "overshoots")
RETENTION_METRICS = ("blink_retention", "nod_onset_retention", "nod_amplitude_ratio")
PROBE_METRICS = ("blink_travel", "nod_amplitude", "nod_lag_ms")
OBJECTIVES = ("tracking_rmse", "jerk")  # the Pareto front and the knee are taken over these


def pareto_mask(points: np.ndarray) -> np.ndarray:
    """True for rows not dominated by any other row (all columns minimised; identical rows are all kept)."""
    points = np.asarray(points, dtype=float)
    keep = np.ones(len(points), dtype=bool)
    for i, p in enumerate(points):
        dominated = np.all(points <= p, axis=1) & np.any(points < p, axis=1)
        keep[i] = not dominated.any()
    return keep


def knee_index(points: np.ndarray) -> int:
    """The row nearest the ideal point (each column's minimum) after scaling each column to [0, 1]."""
    points = np.asarray(points, dtype=float)
    lo, hi = points.min(axis=0), points.max(axis=0)
    scaled = (points - lo) / np.where(hi > lo, hi - lo, 1.0)
    return int(np.argmin(np.linalg.norm(scaled, axis=1)))


def result_rows(grid: Grid, settings: list[Setting], records: dict[int, dict]) -> list[dict]:
    """One row per (group, setting of that group), each group's rows led by the current spec's."""
    params = sorted({k for s in settings for k in s.params})
    rows = []
    for g in grid.groups:
        for s in [settings[0]] + [s for s in settings if s.group == g.group]:
            rec = records[s.id]
            row = {"group": g.group, "setting": s.id, "label": s.label, "current": s.group is None}
            row.update({k: s.params.get(k, 1.0 if s.group is None and k.endswith("_scale") else None) for k in params})
            row.update(status=rec["status"], error=rec["error"], seconds=rec["seconds"])
            ok = rec["status"] == "ok"
            row.update({m: rec["groups"][g.group][m] if ok else None for m in GROUP_METRICS})
            row.update({m: rec["retention"][m] if ok else None for m in RETENTION_METRICS})
            row.update({m: rec["probes"][m] if ok else None for m in PROBE_METRICS})
            row["violations"] = rec["violations"] if ok else None
            rows.append(row)
    return rows


def infeasible_because(row: dict, current: dict, channels: tuple[str, ...]) -> list[str]:
    """Why a row of the group of `channels` may not be recommended (empty: feasible).

    The blink probe binds groups with an upper lid, the nod probe groups with head pitch; the blink
    retention floor is relaxed to the current spec's value where the current spec misses it.
    """
    if row["status"] != "ok":
        return [row["status"]]
    reasons = []
    if row["violations"]:
        reasons.append(f"{row['violations']} limit/rate violations")
    if set(channels) & set(BLINK_CHANNELS) and row["blink_travel"] is not None \
            and row["blink_travel"] < BLINK_TRAVEL_MIN:
        reasons.append(f"blink travel {row['blink_travel']:.0%} < {BLINK_TRAVEL_MIN:.0%}")
    if NOD_CHANNEL in channels and row["nod_amplitude"] is not None:
        if row["nod_amplitude"] < NOD_AMPLITUDE_MIN:
            reasons.append(f"nod amplitude {row['nod_amplitude']:.0%} < {NOD_AMPLITUDE_MIN:.0%}")
        if row["nod_lag_ms"] >= NOD_LAG_MAX_MS:
            reasons.append(f"nod lag {row['nod_lag_ms']:.0f} ms >= {NOD_LAG_MAX_MS:.0f} ms")
    if row["peak_force_ratio"] is not None and row["peak_force_ratio"] > FORCE_RATIO_MAX:
        reasons.append(f"peak force {row['peak_force_ratio']:.2f} of forcerange")
    if current["status"] == "ok" and row["overshoots"] > current["overshoots"]:
        reasons.append(f"{row['overshoots']} overshoots (current {current['overshoots']})")
    floor = BLINK_RETENTION_MIN if current.get("blink_retention") is None \
        else min(BLINK_RETENTION_MIN, current["blink_retention"])
    if row["blink_retention"] is not None and row["blink_retention"] < floor:
        reasons.append(f"blink retention {row['blink_retention']:.0%} < {floor:.0%}")
    return reasons


def choose(rows: list[dict], channels: tuple[str, ...]) -> dict:
    """Mark one group's rows (feasible, pareto, recommended) and return the choice with its reason.

    Among feasible settings (fidelity probes pass, no force beyond forcerange, no more overshoots than
    the current spec, blinks kept), the Pareto front of tracking rmse against achieved jerk; the
    recommendation is the front's knee: the point nearest the ideal (best rmse, least jerk) with both
    axes scaled to the front's range (ties go to the current spec). A group the motions do not move
    (no channel with a lag, see runlog) keeps its current values.
    """
    current = rows[0]
    for row in rows:
        reasons = infeasible_because(row, current, channels)
        row["feasible"], row["infeasible_because"] = not reasons, "; ".join(reasons) or None
        row["pareto"] = row["recommended"] = False
    feasible = [r for r in rows if r["feasible"]]
    if current["status"] == "ok" and current["lag_ms"] is None:
        current["recommended"] = True
        return {"row": current, "front": [], "feasible": len(feasible),
                "why": "kept the current values: the motions do not move this group's channels"}
    if not feasible:
        current["recommended"] = True
        return {"row": current, "front": [], "feasible": 0,
                "why": "no feasible setting in the grid: kept the current values"
                       + (f" ({current['infeasible_because']})" if current["infeasible_because"] else "")}
    points = np.array([[r[m] for m in OBJECTIVES] for r in feasible], dtype=float)
    front = [r for r, on in zip(feasible, pareto_mask(points)) if on]
    for r in front:
        r["pareto"] = True
    chosen = front[knee_index(np.array([[r[m] for m in OBJECTIVES] for r in front], dtype=float))]
    chosen["recommended"] = True
    return {"row": chosen, "front": front, "feasible": len(feasible),
            "why": _why(chosen, current, len(front), len(feasible), channels)}


def _why(chosen: dict, current: dict, n_front: int, n_feasible: int, channels: tuple[str, ...]) -> str:
    head = ("kept the current values" if chosen["current"] else chosen["label"].split(": ", 1)[1])
    text = f"{head}: knee of the rmse-jerk front ({n_front} of {n_feasible} feasible settings on it); "

    def change(key):
        if chosen["current"] or current["status"] != "ok" or not current[key]:
            return ""
        return f" ({chosen[key] / current[key] - 1:+.0%})"

    text += (f"tracking rmse {100 * chosen['tracking_rmse']:.2f}% of span{change('tracking_rmse')}, "
             f"jerk {chosen['jerk']:.0f} span/s^3{change('jerk')}")
    if chosen["peak_force_ratio"] is not None:
        text += f", peak force {chosen['peak_force_ratio']:.2f} of forcerange"
    if set(channels) & set(BLINK_CHANNELS) and chosen["blink_travel"] is not None:
        text += f"; blink probe keeps {chosen['blink_travel']:.0%} of the lid travel"
    if NOD_CHANNEL in channels and chosen["nod_amplitude"] is not None:
        text += f"; nod probe keeps {chosen['nod_amplitude']:.0%} of the amplitude at {chosen['nod_lag_ms']:.0f} ms lag"
    return text


def thresholds() -> dict:
    """The checks a recommended setting passes, as stored beside the results."""
    return {"blink_travel_min": BLINK_TRAVEL_MIN, "nod_amplitude_min": NOD_AMPLITUDE_MIN,
            "nod_lag_max_ms": NOD_LAG_MAX_MS, "force_ratio_max": FORCE_RATIO_MAX,
            "blink_retention_min": BLINK_RETENTION_MIN, "objectives": list(OBJECTIVES)}

