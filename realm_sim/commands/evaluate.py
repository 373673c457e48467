"""Score face motion against ground truth with the paper's metrics (L1, FD, FID_fm, FID_Δfm, rPCC, var, blinks, gate).

    realm-sim evaluate --data data/synth --split test --pred runs/realm_out --out eval/realm_test.json
    realm-sim evaluate --pred preds/ --gt gt/ --speaker speaker/ --out eval/folders.json
    realm-sim evaluate --data data/synth --split test --pred runs/s0 --samples runs/s* --out eval/react.json

--samples adds the REACT challenges' metrics (FRCorr, FRDist, FRDiv, FRVar, FRDvs, FRSyn): one folder per
sample of the method (the same layout as --pred), scored against the appropriate set that
`realm-sim dataset appropriate` wrote under the data set (or --appropriate DIR).

With --data, predictions are `<pred>/<split>/<clip>.npz` (a policy's batch output) or `<pred>/<clip>.npz`.
With --gt, any folders of face-motion `.npz` files are matched by file name. Prints a table; the JSON
holds raw values (tables show L1, FID_Δfm and pose FD ×100). The scoring is `realm_sim.evaluate` (docs/api.md).
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

from realm_sim import api, evaluation
from realm_sim.atomic import refuse_overwriting_inputs, write_json
from realm_sim.data import appropriate
from realm_sim.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", help="data set root (with --split)")
    parser.add_argument("--split", help="split of --data to score (train, test, ood)")
    parser.add_argument("--pred", required=True, help="folder of predicted face-motion .npz files")
    parser.add_argument("--gt", help="folder of ground-truth face-motion .npz files (instead of --data)")
    parser.add_argument("--speaker", help="folder of speaker face-motion .npz files (with --gt; for rPCC)")
    parser.add_argument("--samples", nargs="+", metavar="DIR",
                        help="with --data: S folders of the method's samples (different seeds; 10 in the REACT "
                             "challenges) for the REACT metrics")
    parser.add_argument("--appropriate", metavar="DIR",
                        help="the appropriate set's folder (default: <data>/appropriate/<split>)")
    parser.add_argument("--out", required=True, help="report JSON to write")
    parser.add_argument("--overwrite", action="store_true", help="replace --out if it exists")


def run(args: argparse.Namespace) -> int:
    if (args.data is None) == (args.gt is None):
        raise InputError("give either --data ROOT --split S or --gt DIR")
    if args.data is not None and not args.split:
        raise InputError("--data needs --split")
    if args.data is not None and args.speaker:
        raise InputError("--speaker goes with --gt; a data set brings its own speaker motion")
    if (args.split or args.samples or args.appropriate) and args.data is None:
        raise InputError("--split, --samples and --appropriate go with --data ROOT (the appropriate set is the "
                         "data set's)")
    if args.appropriate and not args.samples:
        raise InputError("--appropriate needs --samples (the method's samples to score against it)")
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise InputError(f"{out}: exists (pass --overwrite to replace it)")
    folders = [Path(d) for d in (args.pred, args.gt, args.speaker, *(args.samples or ())) if d]
    if args.split:
        folders += [Path(d) / args.split for d in (args.pred, *(args.samples or ()))]
    data_files = itertools.chain(Path(args.data).rglob("*") if args.data else (),
                                 Path(args.appropriate).rglob("*") if args.appropriate else ())
    refuse_overwriting_inputs(out, itertools.chain((f for d in folders for f in d.glob("*.npz")), data_files))
    report = api.evaluate(args.pred, args.gt, data=args.data, split=args.split, speaker=args.speaker,
                          samples=args.samples, appropriate=args.appropriate)
    report["inputs"] = {"data": args.data, "split": args.split, "pred": args.pred, "gt": args.gt,
                        "speaker": args.speaker, "samples": args.samples,
                        "appropriate": args.appropriate or (str(appropriate.folder_of(args.data, args.split))
                                                            if args.samples else None)}
    write_json(report, out)
    print(evaluation.format_report(report, label=Path(args.pred).name or "prediction"))
    print(f"wrote {out}")
    return 0
