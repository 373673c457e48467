"""Train every model the experiment suite uses into the cache, seed 0 of every cell before any seed 1.

The experiment scripts train what they miss themselves; this fills the cache first, in an order that
makes each script's first seed available early, so that a long run can be stopped and resumed (a model
already in the cache is skipped).
"""

from __future__ import annotations

import itertools

import common
from ablation import EVENT_SWITCHES, switches
from delay_sweep import LAGS, TAUS, sweep_checkpoint


def jobs(work, scale) -> list:
    """(description, function that trains or finds the model), in training order: the main table's models
    (every seed), the blink analysis's, the ablation's, the delay sweep's, then the event switches'."""
    data = common.benchmark(work, scale)

    def realm(seed, **overrides):
        return (f"REALM {overrides or 'default'} seed {seed}",
                lambda: common.realm_checkpoint(work, data, scale, seed, **overrides))

    out = [realm(seed) for seed in scale.seeds]
    out += [(f"GRU regressor seed {seed}",
             lambda s=seed: common.baseline_checkpoint(work, data, scale, "sequence_regressor", s)) for seed in scale.seeds]
    out.append(realm(scale.seeds[0], modulated_noise=False))
    out += [realm(seed, **switches(gf, sa)) for seed in scale.seeds
            for gf, sa in itertools.product((True, False), repeat=2) if not (gf and sa)]
    out += [(f"delay sweep lag {lag} tau {tau} seed {seed}",
             lambda s=seed, lag=lag, tau=tau: sweep_checkpoint(work, scale, lag, tau, s))
            for seed in scale.seeds for lag, tau in itertools.product(LAGS, TAUS)]
    out += [realm(seed, **overrides) for seed in scale.seeds for overrides in EVENT_SWITCHES.values()]
    return out


def benchmarks(work, scale) -> None:
    """Every training and evaluation benchmark of the suite."""
    for lag, evaluation_set in itertools.product(LAGS, (False, True)):
        common.benchmark(work, scale, lag_frames=lag, evaluation_set=evaluation_set)


def main() -> None:
    p = common.parser(__doc__)
    p.add_argument("--worker", default="0/1", metavar="I/N",
                   help="train jobs I, I+N, I+2N, ... (N processes share the list; make the data first)")
    p.add_argument("--data-only", action="store_true", help="generate every benchmark, train nothing")
    args = p.parse_args()
    scale, _ = common.setup(args)
    index, count = (int(x) for x in args.worker.split("/"))
    benchmarks(args.work, scale)
    if args.data_only:
        return
    for i, (what, train) in enumerate(jobs(args.work, scale)):
        if i % count != index:
            continue
        timer = common.Timer()
        path = train()
        print(f"[{i + 1}] {what}: {path} ({timer.seconds:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
