"""Generate the synthetic listener benchmark, check its truth against its signals, or describe a data set folder.

Usage:
    realm-sim dataset synth --out data/synth --clips 240 --seed 0 [--speaker speech|buzz] [--lag-frames 8]
                            [--fps 30] [--duration-s 30 60] [--workers 2]
    realm-sim dataset check data/synth
    realm-sim dataset appropriate --data data/synth --split test --draws 10 [--seed 0] [--as-samples DIR]
    realm-sim dataset speak --text "the quick brown fox" --voice en-gb-scotland+f2 --out speech.wav
    realm-sim dataset info data/synth
"""

from __future__ import annotations

import json
import sys
import time

from realm_sim.atomic import write_json
from realm_sim.commands._types import between, seed
from realm_sim.errors import InputError


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    s = sub.add_parser("synth", help="write the synthetic dyadic benchmark (deterministic per seed)")
    s.add_argument("--out", required=True, help="output folder (must not exist or be empty)")
    s.add_argument("--clips", type=int, default=240, help="number of clips (default 240, about 3 hours)")
    s.add_argument("--seed", type=seed, default=0)
    s.add_argument("--lag-frames", type=int, default=8, help="reaction lag after each cue, frames (default 8)")
    s.add_argument("--fps", type=float, default=30.0)
    s.add_argument("--duration-s", type=float, nargs=2, default=(30.0, 60.0), metavar=("MIN", "MAX"),
                   help="clip durations are drawn uniformly from [MIN, MAX] seconds (default 30 60)")
    s.add_argument("--speaker", choices=("speech", "buzz"), default="speech",
                   help="speech: espeak-ng driven by SSML (default); buzz: the harmonic speaker of generator version 1")
    s.add_argument("--workers", type=between(1, 64), default=2,
                   help="processes synthesising speech clips in parallel (default 2; the bytes do not depend on it)")
    s.add_argument("--overwrite", action="store_true", help="replace an existing output folder")
    c = sub.add_parser("check", help="how well a synthetic benchmark's truth agrees with its WAVs and listener motion")
    c.add_argument("root")
    c.add_argument("--tolerance-frames", type=between(0, 30), default=1)
    a = sub.add_parser("appropriate", help="draw each clip's listener anew K times for the same speaker: the "
                                           "exact appropriate set the REACT metrics score against")
    a.add_argument("--data", required=True, help="synthetic benchmark folder (written by dataset synth)")
    a.add_argument("--split", required=True, help="split whose clips get appropriate sets (train, test, ood)")
    a.add_argument("--draws", type=between(1, 1000), required=True, help="draws per clip (K; 10 is usual)")
    a.add_argument("--seed", type=seed, default=0, help="seed of the draws (default 0)")
    a.add_argument("--as-samples", metavar="DIR",
                   help="write the draws as a method's samples, DIR/draw_<d>/<split>/<clip>.npz, instead of the "
                        "appropriate set (to score the benchmark's own listener; use another --seed)")
    a.add_argument("--overwrite", action="store_true", help="replace an existing appropriate set (or DIR)")
    k = sub.add_parser("speak", help="synthesise text or an SSML file with an espeak-ng voice to a WAV")
    what = k.add_mutually_exclusive_group(required=True)
    what.add_argument("--text", help="plain text to say")
    what.add_argument("--ssml", help="an SSML file (<speak> root; <mark>, <break>, <emphasis>, <prosody>)")
    k.add_argument("--voice", default="en-us", help="espeak-ng language[+variant], e.g. en-us+f3, en-gb-scotland+m2")
    k.add_argument("--rate-wpm", type=between(80, 450), default=175)
    k.add_argument("--pitch", type=between(0, 99), default=50)
    k.add_argument("--out", required=True, help="output WAV (16 kHz mono 16-bit)")
    k.add_argument("--marks", help="also write the marks' and words' times (s) to this JSON file")
    k.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    i = sub.add_parser("info", help="print what a data set folder holds (synthetic, ViCo or L2L)")
    i.add_argument("root")


def run(args) -> int:
    if args.action == "synth":
        from realm_sim.data import synth

        config = synth.SynthConfig(clips=args.clips, seed=args.seed, lag_frames=args.lag_frames, fps=args.fps,
                                   duration_s=tuple(args.duration_s), speaker=args.speaker)
        start = time.perf_counter()

        def progress(done: int, total: int) -> None:
            print(f"\r{done}/{total} clips", end="", file=sys.stderr, flush=True)

        meta = synth.generate_dataset(config, args.out, overwrite=args.overwrite, progress=progress,
                                      workers=args.workers)
        print(file=sys.stderr)
        print(format_summary(meta["summary"]))
        print(f"wrote {args.out} in {time.perf_counter() - start:.1f} s")
        return 0
    if args.action == "check":
        from realm_sim.data import synth

        print(format_agreement(synth.truth_agreement(args.root, args.tolerance_frames)))
        return 0
    if args.action == "speak":
        return speak(args)
    if args.action == "appropriate":
        from realm_sim.data import appropriate

        start = time.perf_counter()
        target = appropriate.write_appropriate(args.data, args.split, args.draws, seed=args.seed,
                                               overwrite=args.overwrite, as_samples=args.as_samples)
        clips = len(json.loads((target / appropriate.INDEX).read_text())["clips"])
        print(f"wrote {args.draws} draws of each of {clips} clips of split {args.split} to {target} "
              f"in {time.perf_counter() - start:.1f} s")
        return 0
    from realm_sim.data.datasets import open_dataset

    ds = open_dataset(args.root)
    info = ds.describe()
    meta_path = ds.root / "dataset.json"
    if ds.layout == "synthetic" and meta_path.is_file():
        info["summary"] = json.loads(meta_path.read_text()).get("summary")
    print(json.dumps(info, indent=2))
    return 0


def format_summary(s: dict) -> str:
    """The generator's summary as a few readable lines."""
    if not s:
        raise InputError("no summary")
    lines = [f"clips {s['clips']}, {s['hours']:.2f} h"]
    for name, sp in s["splits"].items():
        lines.append(f"  {name:5s} {sp['clips']:4d} clips {sp['hours']:6.2f} h  listeners {len(sp['listeners'])}"
                     f"  speakers {len(sp['speakers'])}")
    lines.append(f"blinks {s['blink_rate_bpm']:.1f} /min, {s['blink_duration_ms']:.0f} ms mean "
                 f"({s['blinks_tied_to_pauses']} tied to pause onsets)")
    lines.append("cues " + ", ".join(f"{k} {v}" for k, v in s["cues"].items()))
    lines.append("reactions " + ", ".join(f"{k} {v}" for k, v in s["reactions"].items()))
    histogram = ", ".join(f"{k}: {v}" for k, v in s["lag_histogram"].items())
    lines.append(f"lag {s['lag_frames']} frames; histogram {histogram}")
    return "\n".join(lines)


def format_agreement(a: dict) -> str:
    """`synth.truth_agreement`'s report as a few readable lines."""
    pct = lambda share: "n/a" if share is None else f"{100.0 * share:.1f}%"  # noqa: E731
    tol = f"+-{a['tolerance_frames']} frame"
    lines = [f"{a['clips']} clips",
             f"pause onsets found in the WAV within {tol}: {pct(a['pause_onsets']['recovered'])} "
             f"of {a['pause_onsets']['cues']}",
             f"emphasis cues inside their word's audio: {pct(a['emphasis']['inside_word'])} "
             f"of {a['emphasis']['words']}"]
    for kind, r in a["reactions"].items():
        lines.append(f"{kind}: reaction onset at the stated lag {tol}: {pct(r['onset_at_lag'])} "
                     f"of {r['answered_cues']} answered cues")
    return "\n".join(lines)


def speak(args) -> int:
    """`dataset speak`: one utterance to a 16 kHz WAV, with its marks and words."""
    from pathlib import Path

    from realm_sim import audio
    from realm_sim.atomic import refuse_overwriting_inputs
    from realm_sim.data import synth
    from realm_sim.data.speech import Voice
    from realm_sim.data.speech import speak as say

    if args.ssml is not None:
        try:
            ssml, label = Path(args.ssml).read_text(encoding="utf-8"), args.ssml
        except (OSError, UnicodeDecodeError) as err:
            raise InputError(f"{args.ssml}: cannot read the SSML file ({err})") from None
    else:
        from xml.sax.saxutils import escape
        ssml, label = f"<speak>{escape(args.text)}</speak>", "--text"
    if not args.out.lower().endswith(".wav"):
        raise InputError(f"--out {args.out}: must end in .wav")
    for path in [args.out] + ([args.marks] if args.marks else []):
        refuse_overwriting_inputs(path, [args.ssml])
        if Path(path).exists() and not args.overwrite:
            raise InputError(f"{path}: file exists (pass --overwrite to replace it)")
    u = say(ssml, Voice.parse(args.voice, rate_wpm=args.rate_wpm, pitch=args.pitch), label=label)
    samples = audio.resample(u.samples, u.sample_rate_hz, synth.SAMPLE_RATE_HZ)
    audio.save_wav(args.out, samples, synth.SAMPLE_RATE_HZ)
    if args.marks:
        write_json({"marks_s": {k: v / u.sample_rate_hz for k, v in u.marks.items()},
                    "word_starts_s": [w / u.sample_rate_hz for w in u.word_starts]}, args.marks)
    print(f"wrote {args.out}: {len(samples) / synth.SAMPLE_RATE_HZ:.2f} s, {len(u.marks)} marks, "
          f"{len(u.word_starts)} words")
    return 0
