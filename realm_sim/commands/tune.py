"""Sweep per-group rate limits and servo gains on real motion, plot the trade-off, write a recommended spec.

    realm-sim tune --motion data/synth/test/*/listener.npz --out runs/tune --workers 2
    realm-sim tune --motion take.csv --channels eyelids,head --grid my_grid.yaml --out runs/tune_lids
    realm-sim play take.csv --spec runs/tune/recommended_spec.yaml --out runs/take_tuned

Writes results.csv and results.json (every setting's metrics), pareto.png and pareto_<group>.png,
recommended_spec.yaml (the channel-spec format, the reasons in its header) and recommendation.json.
The grid format and the choice rule are in docs/tuning.md.
"""

from __future__ import annotations

import argparse
import os

from realm_sim.apps import tuning


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--motion", nargs="+", required=True, metavar="MOTION",
                        help="face-motion files (.npz or Live Link Face .csv) every setting runs")
    parser.add_argument("--channels", help="comma-separated groups or channels to sweep "
                        f"(groups: {', '.join(tuning.CHANNEL_GROUPS)}; default: every group of the grid)")
    parser.add_argument("--grid", help="grid YAML file (default: the built-in grid, see docs/tuning.md)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="worker processes (default: CPUs)")
    parser.add_argument("--spec", help="channel spec to start from (default: models/ameca_channels.yaml)")
    parser.add_argument("--rules", help="retargeting rules (default: models/ameca_retarget.yaml)")
    parser.add_argument("--out", required=True, help="results folder to write")
    parser.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    channels = [c.strip() for c in args.channels.split(",") if c.strip()] if args.channels else None
    recommendation = tuning.tune(args.motion, args.out, spec_path=args.spec, rules=args.rules,
                                 grid_path=args.grid, channels=channels, workers=args.workers,
                                 overwrite=args.overwrite, progress=not args.no_progress)
    for group, choice in recommendation["groups"].items():
        print(f"{group:8s} {choice['why']}")
    validation = recommendation["validation"]
    probes = validation["probes"]
    print(f"recommended spec: blink travel {probes['blink_travel']:.0%}, nod amplitude {probes['nod_amplitude']:.0%}, "
          f"nod lag {probes['nod_lag_ms']:.0f} ms, {validation['violations']} violations: "
          f"{'passed' if validation['passed'] else 'FAILED'}")
    print(f"wrote {args.out}/{tuning.RECOMMENDED_SPEC}, results.csv, results.json, pareto.png")
    return 0
