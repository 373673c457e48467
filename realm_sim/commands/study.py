"""Blinded user-study kit: make side-by-side clip videos with an answer key, or analyze filled-in ratings.

Usage:
    realm-sim study make --data data/synth --split test --methods runs/gen/realm runs/gen/baseline \\
        --truth --clips 5 --out study/round1            # key: study/round1.key.json (kept apart)
    realm-sim study analyze returned/ --key study/round1.key.json [--json results.json]

`make` writes, per clip, one video with the methods side by side in a random order under the labels
A, B, C...; a rating page (index.html: opened from the folder in a browser, it shows the clips, takes
the scores and saves the rater's sheet); an empty ratings sheet (rater, clip, panel, naturalness,
synchrony, appropriateness, preference, scores 1-5) and rater instructions. The answer key goes
beside the folder, not inside it, so the folder can be handed to raters as it is. A method is
NAME=DIR or DIR (named after the folder), holding a policy's batch output `<DIR>/<split>/<clip>.npz`;
`--truth` adds the data set's own listener motion. `--attention-checks K` adds K clips whose video
asks, from its middle on, for one score on every panel. `analyze` unblinds the sheets (several files,
one per rater, or folders of them), leaves out raters who failed an attention check, and prints mean
opinion scores per method and criterion and a Wilcoxon signed-rank test of the best method against
each other.
"""

from __future__ import annotations

from pathlib import Path

from realm_sim.atomic import refuse_overwriting_inputs, write_json
from realm_sim.commands._types import seed
from realm_sim.errors import InputError


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="study_command", metavar="STEP", required=True)
    make = sub.add_parser("make", help="render blinded side-by-side clip videos, a rating page, a ratings sheet "
                                       "and an answer key")
    make.add_argument("--data", required=True, type=Path, help="data set root (dataset.json)")
    make.add_argument("--split", default="test", help="split to draw clips from (default: test)")
    make.add_argument("--methods", nargs="+", required=True, metavar="[NAME=]DIR",
                      help="batch outputs of the methods: DIR/<split>/<clip>.npz")
    make.add_argument("--truth", action="store_true", help="add the data set's listener motion as a method")
    make.add_argument("--clips", type=int, default=5, help="number of clips (default: 5)")
    make.add_argument("--out", required=True, type=Path,
                      help="rater folder: videos, index.html, ratings.csv, instructions.md")
    make.add_argument("--key", type=Path, help="answer key (default: <out>.key.json, beside the folder)")
    make.add_argument("--seed", type=seed, default=0, help="seed of the clip choice and panel order")
    make.add_argument("--attention-checks", type=int, default=0, metavar="K",
                      help="add K attention-check clips that ask for a given score (default: 0)")
    make.add_argument("--size", default="320x320", help="panel size WxH in pixels (default: 320x320)")
    make.add_argument("--camera", default=None, help="scene camera (default: the renderer's front camera)")
    make.add_argument("--spec", type=Path, default=None, help="channel spec file")
    make.add_argument("--rules", type=Path, default=None, help="retargeting rules file")
    make.add_argument("--overwrite", action="store_true", help="replace an existing folder and key")
    analyze = sub.add_parser("analyze", help="unblind ratings and report MOS with Wilcoxon tests")
    analyze.add_argument("ratings", nargs="+", type=Path, metavar="RATINGS",
                         help="filled-in ratings sheet(s), or folder(s) of them (their *.csv files)")
    analyze.add_argument("--key", required=True, type=Path, help="the answer key of `study make`")
    analyze.add_argument("--json", type=Path, default=None, help="also write the results as JSON")
    analyze.add_argument("--overwrite", action="store_true", help="replace an existing --json file")


def run(args) -> int:
    if args.study_command == "analyze":
        return _analyze(args)
    return _make(args)


def _analyze(args) -> int:
    from realm_sim.apps import study

    if args.json is not None and args.json.exists() and not args.overwrite:
        raise InputError(f"{args.json}: exists (pass --overwrite to replace it)")
    if args.json is not None:
        refuse_overwriting_inputs(args.json, [*study.sheet_files(args.ratings), args.key])
    key = study.load_key(args.key)
    result = study.analyze(study.read_ratings(args.ratings, key), study.attention_clips(key))
    print(study.format_report(result))
    if args.json is not None:
        write_json(result.as_dict(), args.json)
        print(f"\nresults: {args.json}")
    return 0


def _make(args) -> int:
    from realm_sim.apps import study
    from realm_sim.util import parse_size

    methods = {}
    for item in args.methods:
        name, _, folder = item.rpartition("=") if "=" in item else (Path(item).name, "", item)
        if not name or not folder:
            raise InputError(f"--methods: '{item}' is not NAME=DIR or DIR")
        if name in methods or (args.truth and name == study.TRUTH):
            raise InputError(f"--methods: two methods are named '{name}' (use NAME=DIR)")
        methods[name] = Path(folder)
    made = study.make_study(args.data, args.split, methods, clips=args.clips, out=args.out, key_path=args.key,
                            seed=args.seed, truth=args.truth, size=parse_size(args.size), camera=args.camera,
                            spec_path=args.spec, rules_path=args.rules, overwrite=args.overwrite, progress=True,
                            attention_checks=args.attention_checks)
    print(f"rater folder: {made.out}  ({len(made.clips)} videos in {made.out / study.VIDEOS_DIR}, "
          f"page {made.out / study.PAGE_FILE}, sheet {made.out / study.SHEET_FILE}, "
          f"{made.out / study.INSTRUCTIONS_FILE})")
    print(f"answer key:   {made.key_path}  (keep it away from the raters)")
    return 0
