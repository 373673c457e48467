"""Train REALM (stage I coarse, stage II refinement) on a listener data set; also runs under torchrun.

Usage:
    realm-sim train --data data/synth --out runs/realm1 [--config train.json] [--resume]
    torchrun --nproc-per-node 2 -m realm_sim train --data data/synth --out runs/realm1

The run folder gets config.json, log.csv (one row per epoch: losses and validation metrics),
checkpoint.pt (end of the last epoch; --resume continues from it exactly) and, at the end,
model.pt (the generator alone: pass it to `realm-sim generate --checkpoint`).
"""

from __future__ import annotations

import json
from pathlib import Path

from realm_sim.commands._types import at_least
from realm_sim.errors import InputError


def add_arguments(parser) -> None:
    parser.add_argument("--data", required=True, help="data set folder (synthetic, ViCo or L2L)")
    parser.add_argument("--out", required=True, help="run folder (new, or the one to --resume)")
    parser.add_argument("--config", help="JSON file of TrainConfig fields; 'model' holds REALM model fields")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    parser.add_argument("--stop-after-epochs", type=at_least(1), help="stop once this many epochs in all are done")
    parser.add_argument("--threads", type=at_least(1), default=1,
                        help="torch threads per process (default 1: fastest for this small model; scale with torchrun)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar or per-epoch lines")


def run(args) -> int:
    import torch.distributed as dist

    from policies.realm.train import TrainConfig, Trainer
    from realm_sim.data.datasets import open_dataset
    from realm_sim.util import check_writable

    settings = {}
    if args.config:
        try:
            settings = json.loads(Path(args.config).read_text())
        except (OSError, ValueError) as err:
            raise InputError(f"{args.config}: not a readable JSON file ({err})") from None
    check_writable(Path(args.out), True, "run folder")  # before any training (an existing one is the trainer's)
    if args.resume and not (Path(args.out) / "checkpoint.pt").is_file():
        raise InputError(f"{args.out}: no checkpoint.pt to resume")
    if args.resume and not args.config and (Path(args.out) / "config.json").is_file():
        settings = json.loads((Path(args.out) / "config.json").read_text())["train"]
    try:
        trainer = Trainer(open_dataset(args.data), TrainConfig.from_dict(settings), args.out, resume=args.resume,
                          progress=not args.no_progress, threads=args.threads)
        trainer.run(stop_after=args.stop_after_epochs)
    finally:
        if dist.is_initialized():
            dist.destroy_process_group()
    if trainer.rank == 0:
        done = trainer.epoch >= trainer.total
        print(f"{'trained' if done else 'stopped after'} {trainer.epoch} epoch(s); "
              f"{Path(args.out) / ('model.pt' if done else 'checkpoint.pt')}")
    return 0
