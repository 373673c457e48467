"""Actuator-limit tuning: sweep per-group rate limits and servo gains on real motion, find the trade-off,
recommend a spec.

A sweep is a list of settings. The first is the current spec; every other changes one channel group
(eyelids, gaze, head, ...) and leaves the rest as they are, so a group's metrics measure that group's
trade-off. Each setting runs the full grounding path and the twin on every motion, plus two short
fidelity probes (a 290 ms blink and a 2 Hz ±0.15 rad nod), in worker processes.

Modules: `grid` (channel groups, the grid file, settings), `probes` (the blink and nod probes),
`sweep` (one setting's metrics, the worker pool), `choice` (results table, Pareto front, knee),
`plots` (the Pareto plots) and `report` (`tune`: the whole command and its files). This package
re-exports their entry points; the modules import one another, never this package.
"""

from realm_sim.apps.tuning.choice import choose, knee_index, pareto_mask
from realm_sim.apps.tuning.grid import (
    CHANNEL_GROUPS,
    DEFAULT_GRID,
    RATE_FIELDS,
    Setting,
    apply_setting,
    parse_grid,
    settings_for,
)
from realm_sim.apps.tuning.plots import plot_pareto
from realm_sim.apps.tuning.probes import BLINK_DURATION_S, probe_fidelity
from realm_sim.apps.tuning.report import (
    RECOMMENDATION_JSON,
    RECOMMENDED_SPEC,
    RESULTS_CSV,
    tune,
)
from realm_sim.apps.tuning.sweep import SweepContext, evaluate_setting, run_sweep

__all__ = [
    "BLINK_DURATION_S", "CHANNEL_GROUPS", "DEFAULT_GRID", "RATE_FIELDS", "RECOMMENDATION_JSON", "RECOMMENDED_SPEC",
    "RESULTS_CSV", "Setting", "SweepContext", "apply_setting", "choose", "evaluate_setting", "knee_index",
    "parse_grid", "pareto_mask", "plot_pareto", "probe_fidelity", "run_sweep", "settings_for", "tune",
]
