"""Stream speech to the listening twin in real time (REALM streaming, watchdog, latency.json).

Usage:
    realm-sim live --audio speech.wav --out runs/live
    arecord -f S16_LE -c 1 -r 16000 -t raw | realm-sim live --stdin-pcm 16000 --out runs/mic --rerun-serve
    realm-sim live --audio speech.wav --out runs/fast --as-fast-as-possible --overwrite

Audio arrives in chunks (--chunk-ms) from a WAV paced at its real rate, or as raw s16le mono PCM on
standard input at RATE Hz; REALM's streaming mode emits frames, which are retargeted, smoothed
(causal Savitzky-Golay), calibrated online and rate-limited at the servo rate while the twin steps.
Frame k is computed as soon as its audio is in and plays at k/fps + the model's look-ahead (50 ms)
+ --margin-ms after the audio clock's start on the run's clock; a frame late for its slot is dropped
and the target eases to rest (a counted miss). Audio that arrives in a burst (while the model loads,
after a stall) is caught up, never played late. Writes the run folder of `play` plus latency.json;
see docs/live.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from realm_sim import constants
from realm_sim.commands._types import between, seed
from realm_sim.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--audio", type=Path, help="speaker recording (WAV, mp3, m4a, ...), streamed at its real rate")
    src.add_argument("--stdin-pcm", type=int, metavar="RATE", help="raw s16le mono PCM on standard input at RATE Hz")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="REALM robot-preset checkpoint (default: assets/realm_robot.pt)")
    parser.add_argument("--spec", type=Path, default=constants.CHANNEL_SPEC, help="channel spec (YAML)")
    parser.add_argument("--rules", type=Path, default=None,
                        help="retargeting rules (default: models/ameca_retarget.yaml)")
    parser.add_argument("--out", type=Path, required=True, help="run folder to write")
    parser.add_argument("--chunk-ms", type=float, default=20.0, help="audio chunk length (default 20 ms)")
    parser.add_argument("--margin-ms", type=float, default=40.0,
                        help="playout margin beyond the model's look-ahead (default 40 ms: a chunk, jitter, compute)")
    parser.add_argument("--stall-timeout", type=float, default=2.0, metavar="S",
                        help="end the run when no audio arrives for S seconds (default 2)")
    parser.add_argument("--neutral-frames", type=int, default=None,
                        help="calibration reference: the first N frames (default: one second)")
    parser.add_argument("--seed", type=seed, default=0, help="the refinement's noise seed")
    pace = parser.add_mutually_exclusive_group()
    pace.add_argument("--realtime", dest="realtime", action="store_true", default=True,
                      help="run on the wall clock (default)")
    pace.add_argument("--as-fast-as-possible", dest="realtime", action="store_false",
                      help="run on a virtual clock: deterministic, as fast as the CPU allows")
    parser.add_argument("--rerun-serve", action="store_true",
                        help="serve a live Rerun view on 127.0.0.1 (face video and key channels)")
    parser.add_argument("--rerun-port", type=between(1, 65535), default=9876,
                        help="gRPC port of the live view (default 9876)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing non-empty --out")


def load_streaming_policy(path: Path | None):
    """A REALM robot-preset policy that has a streaming mode (log-mel features), or an InputError saying why not."""
    from policies.realm.inference import DEFAULT_CHECKPOINT, RealmPolicy
    from realm_sim.api import load_policy
    from realm_sim.audio import FEATURE_DIM

    policy = load_policy(path)
    path = DEFAULT_CHECKPOINT if path is None else Path(path)
    if not isinstance(policy, RealmPolicy):
        raise InputError(f"{path}: policy '{policy.name}' has no streaming mode (live needs a REALM checkpoint)")
    if policy.preset != "robot":
        raise InputError(f"{path}: checkpoint is preset {policy.preset}; the twin needs the robot preset")
    if policy.cfg.audio_dim != FEATURE_DIM:
        raise InputError(f"{path}: checkpoint takes {policy.cfg.audio_dim}-d speaker features (wav2vec2), which have "
                         f"no streaming mode; live computes {FEATURE_DIM}-d log-mel features chunk by chunk "
                         "(use `realm-sim generate` offline for this checkpoint)")
    policy.check_preset("robot", len(constants.ARKIT_BLENDSHAPES), len(constants.HEAD_AXES), FEATURE_DIM)
    return policy


def run(args: argparse.Namespace) -> int:
    from realm_sim.apps import live
    from realm_sim.atomic import output_folder, refuse_overwriting_inputs
    from realm_sim.grounding import retarget
    from realm_sim.spec import load_spec
    from realm_sim.twin import Twin
    from realm_sim.twin.sim import SimulationError
    from realm_sim.util import check_writable

    started = time.perf_counter()
    check_writable(args.out, args.overwrite, "output folder")
    refuse_overwriting_inputs(args.out, (args.audio, args.spec, args.rules, args.checkpoint))  # before the session
    spec = load_spec(args.spec)
    rules = retarget.load_rules(args.rules, channels=spec.names) if args.rules else None
    policy = load_streaming_policy(args.checkpoint)
    config = live.LiveConfig(chunk_s=args.chunk_ms / 1e3, margin_s=args.margin_ms / 1e3,
                             stall_timeout_s=args.stall_timeout, neutral_frames=args.neutral_frames, seed=args.seed)
    clock = live.RealClock() if args.realtime else live.VirtualClock()
    if args.audio is not None:
        source = live.WavSource.from_file(args.audio, config.chunk_s)
    else:
        source = live.PcmSource(sys.stdin.buffer, args.stdin_pcm, clock, config.chunk_s,
                                paced_by_arrival=args.realtime, stall_timeout_s=args.stall_timeout)
    if args.rerun_serve:
        print(f"live: Rerun view on rerun+http://127.0.0.1:{args.rerun_port}/proxy "
              f"(rerun --connect rerun+http://127.0.0.1:{args.rerun_port}/proxy)", file=sys.stderr)
    try:
        result = live.run_live(policy, source, spec, clock, config, rules=rules,
                               view_port=args.rerun_port if args.rerun_serve else None)
        with output_folder(args.out, overwrite=args.overwrite) as folder:
            summary = live.write_live_run(folder, result, spec, Twin(spec).force_limit(), source=source.name)
    except SimulationError as err:
        print(f"realm-sim live: {source.name}: {err}", file=sys.stderr)
        return 1
    lat = result.latency
    ms = lambda v: "n/a" if v is None else f"{1e3 * v:.1f}"  # noqa: E731
    print(f"live: wrote {args.out}/ ({', '.join(sorted(p.name for p in args.out.iterdir()))})")
    print(f"  {result.frames} frames at {lat['fps']:g} fps, {summary['ticks']} servo ticks ({lat['mode']}); "
          f"ended: {result.ended}")
    a2c = lat["audio_to_command_s"]
    print(f"  audio -> command (a frame's audio in -> its first servo tick): median {ms(a2c['median'])} ms, "
          f"p95 {ms(a2c['p95'])} ms, p99 {ms(a2c['p99'])} ms, max {ms(a2c['max'])} ms "
          f"(look-ahead {ms(lat['model_latency_s'])} ms + margin {ms(lat['margin_s'])} ms); "
          f"compute {ms(lat['compute_s']['mean'])} ms per frame")
    print(f"  deadline misses: {lat['deadline_misses']}; frames dropped as late: {lat['late_frames_dropped']}, "
          f"skipped to catch up: {lat['frames_skipped']}; "
          f"late servo ticks: {lat['late_ticks']} of {lat['ticks']} (worst {ms(lat['max_tick_lateness_s'])} ms late)")
    faults = {}
    for fault in lat["faults"]:
        faults[fault["kind"]] = faults.get(fault["kind"], 0) + 1
    if faults:
        print("  faults: " + ", ".join(f"{n} {kind.replace('_', ' ')}" for kind, n in faults.items())
              + " (times in latency.json)")
    print(f"  violations: {summary['limit_violations']} range, {summary['rate_violations']} rate; "
          f"wall time {time.perf_counter() - started:.2f} s")
    return 0
