"""Score face motion against ground truth with the paper's metrics (L1, FD, FID_fm, FID_Δfm, rPCC, var, blinks, gate).

    realm-sim evaluate --data data/synth --split test --pred runs/realm_out --out eval/realm_test.json
    realm-sim evaluate --pred preds/ --gt gt/ --speaker speaker/ --out eval/folders.json

With --data, predictions are `<pred>/<split>/<clip>.npz` (a policy's batch output) or `<pred>/<clip>.npz`.
With --gt, any folders of face-motion `.npz` files are matched by file name. Prints a table; the JSON
holds raw values (tables show L1, FID_Δfm and pose FD ×100).
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

from realm_sim import evaluation
from realm_sim.atomic import refuse_overwriting_inputs
from realm_sim.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", help="data set root (with --split)")
    parser.add_argument("--split", help="split of --data to score (train, test, ood)")
    parser.add_argument("--pred", required=True, help="folder of predicted face-motion .npz files")
    parser.add_argument("--gt", help="folder of ground-truth face-motion .npz files (instead of --data)")
    parser.add_argument("--speaker", help="folder of speaker face-motion .npz files (with --gt; for rPCC)")
    parser.add_argument("--out", required=True, help="report JSON to write")
    parser.add_argument("--overwrite", action="store_true", help="replace --out if it exists")


def run(args: argparse.Namespace) -> int:
    if (args.data is None) == (args.gt is None):
        raise InputError("give either --data ROOT --split S or --gt DIR")
    if args.data is not None and not args.split:
        raise InputError("--data needs --split")
    if args.data is not None and args.speaker:
        raise InputError("--speaker goes with --gt; a data set brings its own speaker motion")
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise InputError(f"{out}: exists (pass --overwrite to replace it)")
    folders = [Path(d) for d in (args.pred, args.gt, args.speaker) if d]
    if args.split:
        folders.append(Path(args.pred) / args.split)
    data_files = Path(args.data).rglob("*") if args.data else ()
    refuse_overwriting_inputs(out, itertools.chain((f for d in folders for f in d.glob("*.npz")), data_files))
    if args.data is not None:
        paired = evaluation.pair_dataset(args.data, args.split, args.pred)
    else:
        paired = evaluation.pair_folders(args.pred, args.gt, args.speaker)
    report = evaluation.evaluate(paired)
    report["inputs"] = {"data": args.data, "split": args.split, "pred": args.pred, "gt": args.gt,
                        "speaker": args.speaker}
    evaluation.write_json(report, out)
    print(evaluation.format_report(report, label=Path(args.pred).name or "prediction"))
    print(f"wrote {out}")
    return 0
