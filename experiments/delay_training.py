"""Does longer training make the delay sweep's silent cells react? A bound on the sweep's shortfall.

The (lag, τ) cells of `delay_sweep.py` none of whose models react are retrained (seed 0) with EPOCH_FACTOR
times the stage-I epochs and scored like the sweep, beside the sweep's own seed-0 model. If the nods stay
under half the truth's, the budget is not what keeps them silent. Reads the sweep's JSON from the same
results folder (run `delay_sweep.py` first); in --quick mode only the first such cell is retrained.
"""

from __future__ import annotations

import dataclasses
import json

import common
import delay_sweep

EPOCH_FACTOR = 2
SEED = 0


def silent_cells(sweep: dict) -> list[tuple[int, int]]:
    """(lag, τ) of the sweep's cells none of whose models react."""
    return [(int(lag), int(tau)) for lag, by_tau in sweep.items() for tau, cells in by_tau.items()
            if not any(c["reacts"] for c in cells["seeds"].values())]


def row(lag: int, tau: int, epochs: int, cell: dict) -> str:
    return (f"| {lag} | {tau} | {epochs} | {common.fmt(cell['onset_error_frames'], 2)} | "
            + " | ".join(common.reaction_cells(cell)) + " |")


def main() -> None:
    args = common.parser(__doc__).parse_args()
    scale, results = common.setup(args)
    timer = common.Timer()
    source = results / "delay_sweep.json"
    if not source.exists():
        common.bad_input(f"{source}: not found (run experiments/delay_sweep.py with the same --work and --results "
                         "first)")
    sweep = json.loads(source.read_text())["sweep"]
    cells = silent_cells(sweep)[:1] if args.quick else silent_cells(sweep)
    epochs = scale.realm_train["stage1_epochs"]
    longer = dataclasses.replace(scale, realm_train={**scale.realm_train, "stage1_epochs": EPOCH_FACTOR * epochs})
    common.train([(delay_sweep.sweep_checkpoint, (args.work, longer, lag, tau, SEED), {}) for lag, tau in cells],
                 args.workers)
    rows, out = [], {}
    for lag, tau in cells:
        data = common.benchmark(args.work, scale, lag_frames=lag, evaluation_set=True)
        cell = delay_sweep.run_cell(args.work, longer, data, lag, tau, SEED)
        out[f"{lag}/{tau}"] = {"sweep": sweep[str(lag)][str(tau)]["seeds"][str(SEED)], "longer": cell}
        rows += [row(lag, tau, epochs, out[f"{lag}/{tau}"]["sweep"]), row(lag, tau, EPOCH_FACTOR * epochs, cell)]
    body = [f"## The delay sweep's cells that react on no seed, seed {SEED}: the sweep's training and "
            f"{EPOCH_FACTOR}× its stage-I epochs", "",
            "| true lag | τ (frames) | stage-I epochs | onset error (frames) | "
            + " | ".join(common.REACTION_HEADERS) + " |", "|---|---|---|---|" + "---|" * 4, *rows, "",
            common.REACTION_NOTE if cells else "Every cell of the sweep has a model that reacts: nothing to retrain."]
    common.write_results(results, "delay_training", "Does longer training make the delay sweep's silent cells react?",
                         scale, timer.seconds, "\n".join(body),
                         {"epoch_factor": EPOCH_FACTOR, "seed": SEED, "cells": out})


if __name__ == "__main__":
    main()
