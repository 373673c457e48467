"""Train every model the experiment suite uses into the cache, the main table's first.

The experiment scripts train what they miss themselves (`--workers N` for N at a time); this fills the
cache for all of them at once, in an order that makes the main table, gate and blink analyses
available first, then the ablation's and the delay sweep's models (every seed), so that a long run can
be stopped and resumed (a model already in the cache is skipped).
"""

from __future__ import annotations

import ablation
import blink_analysis
import common
import delay_sweep
import main_table


def jobs(work, scale) -> list[tuple]:
    """Every model of the suite, each once, in training order."""
    train = common.benchmark(work, scale)
    out = []
    for job in (main_table.jobs(work, train, scale) + blink_analysis.jobs(work, train, scale)
                + ablation.jobs(work, train, scale) + delay_sweep.jobs(work, scale, scale.seeds)):
        if job not in out:
            out.append(job)
    return out


def main() -> None:
    args = common.parser(__doc__).parse_args()
    scale, _ = common.setup(args)
    for lag in delay_sweep.LAGS:
        for evaluation_set in (False, True):
            common.benchmark(args.work, scale, lag_frames=lag, evaluation_set=evaluation_set)
    timer = common.Timer()
    common.train(jobs(args.work, scale), args.workers)
    print(f"{len(common.TRAINED)} models trained in {timer.seconds:.0f} s", flush=True)


if __name__ == "__main__":
    main()
