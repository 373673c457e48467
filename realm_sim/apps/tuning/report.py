"""The whole command: validate the inputs, sweep, choose per group, and write the results folder."""

from __future__ import annotations

import csv
import textwrap
import time
from dataclasses import replace
from pathlib import Path

import yaml

from realm_sim.apps.tuning.choice import (
    GROUP_METRICS,
    PROBE_METRICS,
    RETENTION_METRICS,
    choose,
    result_rows,
    thresholds,
)
from realm_sim.apps.tuning.grid import (
    DEFAULT_GRID,
    GAIN_FIELDS,
    RATE_FIELDS,
    Grid,
    Setting,
    apply_setting,
    load_grid,
    parse_grid,
    settings_for,
)
from realm_sim.apps.tuning.plots import plot_overview, plot_pareto
from realm_sim.apps.tuning.sweep import (
    SweepContext,
    current_gains,
    evaluate_setting,
    run_sweep,
)
from realm_sim.atomic import atomic_path, output_folder, write_json
from realm_sim.errors import InputError
from realm_sim.grounding import ground, retarget
from realm_sim.motion import read_face_motion
from realm_sim.spec import ChannelSpec, load_spec, save_spec
from realm_sim.twin import Twin

RESULTS_CSV = "results.csv"
RESULTS_JSON = "results.json"
RECOMMENDED_SPEC = "recommended_spec.yaml"
RECOMMENDATION_JSON = "recommendation.json"
GRID_FILE = "grid.yaml"


def prepare(motion_paths, spec_path=None, rules=None, grid_path=None, channels=None) -> tuple[SweepContext, Grid]:
    """Load and check everything a sweep needs; every problem is an InputError before any setting runs."""
    if not motion_paths:
        raise InputError("--motion: give at least one face-motion file")
    spec = load_spec(spec_path) if spec_path is not None else load_spec()
    rules = retarget.load_rules(rules, channels=spec.names) if rules is not None else None
    raw = load_grid(grid_path) if grid_path is not None else DEFAULT_GRID
    grid = parse_grid(raw, spec, channels, source=str(grid_path) if grid_path is not None else "built-in default")
    motions, names = [], []
    for path in motion_paths:
        motion = read_face_motion(path)
        if not motion.is_robot_preset:
            raise InputError(f"{path}: only the robot preset (52 ARKit blendshapes + head) drives the twin")
        try:  # rules and motion checked once, before the sweep
            ground(motion, spec, rules=rules)
        except InputError as err:
            raise InputError(f"{path}: {err}") from None
        motions.append(motion)
        names.append(str(path))
    twin = Twin(spec)
    groups = {g.group: g.channels for g in grid.groups}
    return SweepContext(spec=spec, motions=motions, motion_names=names, groups=groups,
                        gains=current_gains(twin), rules=rules), grid


def tune(motion_paths, out, *, spec_path=None, rules=None, grid_path=None, channels=None, workers: int = 1,
         overwrite: bool = False, progress: bool = True, evaluate=evaluate_setting) -> dict:
    """Sweep, choose per group, validate the recommended spec, and write the results folder `out`."""
    if workers < 1:
        raise InputError(f"--workers: must be at least 1, got {workers}")
    context, grid = prepare(motion_paths, spec_path, rules, grid_path, channels)
    settings = settings_for(grid)
    with output_folder(out, overwrite=overwrite, inputs=(*motion_paths, spec_path, rules, grid_path)) as folder:
        start = time.perf_counter()
        records = run_sweep(settings, context, workers=workers, evaluate=evaluate, progress=progress)
        sweep_s = time.perf_counter() - start
        rows = result_rows(grid, settings, records)
        by_group = {g.group: [r for r in rows if r["group"] == g.group] for g in grid.groups}
        choices = {group: choose(group_rows, context.groups[group]) for group, group_rows in by_group.items()}
        recommended = context.spec
        for group, choice in choices.items():
            row = choice["row"]
            if not row["current"]:
                s = settings[row["setting"]]
                recommended = apply_setting(recommended, context.groups[group], s.params, context.gains)
        validation = evaluate_setting(Setting(0, None, {}), replace(context, spec=recommended))
        header = _spec_header(context, choices, validation)
        save_spec(recommended, folder / RECOMMENDED_SPEC, header=header)
        load_spec(folder / RECOMMENDED_SPEC)  # what we wrote must load
        recommendation = _recommendation(context, settings, choices, by_group, recommended, validation)
        write_json(recommendation, folder / RECOMMENDATION_JSON)
        _write_csv(folder / RESULTS_CSV, rows)
        write_json({
            "grid": grid.raw, "grid_source": grid.source, "motions": context.motion_names,
            "base_spec": _shown(context.spec.path), "workers": workers, "sweep_seconds": sweep_s,
            "settings": [{"id": s.id, "group": s.group, "params": s.params, "label": s.label, **records[s.id]}
                         for s in settings],
            "rows": rows, "thresholds": thresholds()}, folder / RESULTS_JSON)
        with atomic_path(folder / GRID_FILE) as tmp:
            tmp.write_text(f"# grid of this sweep ({grid.source})\n" + yaml.safe_dump(grid.raw, sort_keys=False))
        for group, group_rows in by_group.items():
            plot_pareto(folder / f"pareto_{group}.png", group_rows, group, choices[group])
        plot_overview(folder / "pareto.png", by_group)
    return recommendation


def _recommendation(context: SweepContext, settings: list[Setting], choices: dict, by_group: dict,
                    spec: ChannelSpec, validation: dict) -> dict:
    """recommendation.json: per group the chosen setting, its reason, metrics and values; the validation of `spec`."""
    groups = {}
    for group, c in choices.items():
        row = c["row"]
        groups[group] = {"setting": row["setting"], "label": row["label"], "params": settings[row["setting"]].params,
                         "why": c["why"], "feasible_settings": c["feasible"],
                         "front_settings": [r["setting"] for r in c["front"]],
                         "chosen": _metrics_of(row), "current": _metrics_of(by_group[group][0]),
                         "channels": {name: _channel_values(spec[name]) for name in context.groups[group]}}
    passed = bool(validation["probes"]["passed"] and validation["violations"] == 0)
    return {"spec": RECOMMENDED_SPEC, "base_spec": _shown(context.spec.path), "motions": context.motion_names,
            "groups": groups, "validation": {**validation, "passed": passed}}


def _metrics_of(row: dict) -> dict:
    return {k: row[k] for k in GROUP_METRICS + RETENTION_METRICS + PROBE_METRICS}


def _channel_values(channel) -> dict:
    return {f: getattr(channel, f) for f in RATE_FIELDS + GAIN_FIELDS}


def _spec_header(context: SweepContext, choices: dict, validation: dict) -> str:
    probes = validation["probes"]
    lines = [f"Recommended channel spec written by `realm-sim tune` from {_shown(context.spec.path)}.",
             f"Motions: {', '.join(context.motion_names)}.",
             "Per group, the knee of the Pareto front of tracking rmse against achieved jerk among settings that",
             "pass the fidelity checks (docs/tuning.md); recommendation.json holds the numbers."]
    for group, c in choices.items():
        lines += textwrap.wrap(f"{group}: {c['why']}", 100, subsequent_indent="    ")
    lines.append(f"Validation of this whole spec: blink travel {probes['blink_travel']:.0%}, nod amplitude "
                 f"{probes['nod_amplitude']:.0%}, nod lag {probes['nod_lag_ms']:.0f} ms, "
                 f"{'passed' if probes['passed'] else 'FAILED'}; {validation['violations']} violations.")
    return "\n".join(lines)


def _shown(path) -> str:
    """A path as written into results: relative to the working directory when it lies inside it."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def _write_csv(path: Path, rows: list[dict]) -> None:
    columns = list(rows[0])
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=columns)
            writer.writeheader()
            for row in rows:
                writer.writerow({k: ("" if v is None else f"{v:.6g}" if isinstance(v, float) else v)
                                 for k, v in row.items()})
