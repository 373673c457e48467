"""Benchmark `realm-sim live` in real time: end-to-end latency and deadline misses over a long stretch of speech.

Usage:
    python experiments/bench_live.py --seconds 60 [--checkpoint CKPT] [--out experiments/results/bench_live.json]

Streams the bundled example speech (repeated to --seconds) through the live path on the wall clock,
as `realm-sim live --audio` does, and writes the latency figures with the machine's load average.
Without --checkpoint it uses the default checkpoint when present, else a randomly initialised
robot-preset REALM (same architecture, so the same compute; the motion is not meaningful).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np


def random_checkpoint(path: Path) -> Path:
    import torch

    from policies.realm.checkpoint import Normalization, generator_payload, save_checkpoint
    from policies.realm.model import RealmConfig, RealmGenerator
    from realm_sim import constants

    torch.manual_seed(0)
    cfg = RealmConfig.for_preset("robot")
    d = cfg.motion_dim
    norm = Normalization(torch.zeros(cfg.audio_dim), torch.ones(cfg.audio_dim), torch.zeros(d), torch.ones(d),
                         torch.zeros(d), torch.ones(d))
    save_checkpoint(path, generator_payload(RealmGenerator(cfg).eval(), norm, "robot", 30.0,
                                            list(constants.ARKIT_BLENDSHAPES)))
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--checkpoint", type=Path, default=None)
    parser.add_argument("--chunk-ms", type=float, default=20.0)
    parser.add_argument("--margin-ms", type=float, default=60.0)
    parser.add_argument("--out", type=Path, default=Path("experiments/results/bench_live.json"))
    args = parser.parse_args()

    from policies.realm.inference import DEFAULT_CHECKPOINT
    from realm_sim import constants, live
    from realm_sim.atomic import atomic_path
    from realm_sim.audio import load_wav
    from realm_sim.commands.live import load_streaming_policy
    from realm_sim.runlog import count_violations
    from realm_sim.spec import load_spec

    with tempfile.TemporaryDirectory() as tmp:
        checkpoint = args.checkpoint or (DEFAULT_CHECKPOINT if DEFAULT_CHECKPOINT.is_file() else
                                         random_checkpoint(Path(tmp) / "random.pt"))
        policy = load_streaming_policy(checkpoint)
    samples, rate = load_wav(constants.ASSETS_DIR / "example_speech.wav")
    samples = np.tile(samples, int(np.ceil(args.seconds * rate / len(samples))))[: int(args.seconds * rate)]
    spec = load_spec()
    config = live.LiveConfig(chunk_s=args.chunk_ms / 1e3, margin_s=args.margin_ms / 1e3)
    load_before = os.getloadavg()
    started, cpu = time.perf_counter(), time.process_time()
    result = live.run_live(policy, live.WavSource(samples, rate, config.chunk_s, name="example_speech (tiled)"),
                           spec, live.RealClock(), config)
    wall, cpu = time.perf_counter() - started, time.process_time() - cpu
    lat = result.latency
    violations = count_violations(result.sim.command, spec, spec.timing.servo_hz, start=spec.vector("q0"))
    ms = lambda s: None if s is None else round(1e3 * s, 2)  # noqa: E731
    report = {
        "command": "python experiments/bench_live.py --seconds %g" % args.seconds
                   + (f" --checkpoint {args.checkpoint}" if args.checkpoint else ""),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, no GPU",
        "load_average_1_5_15_before": [round(x, 2) for x in load_before],
        "load_average_1_5_15_after": [round(x, 2) for x in os.getloadavg()],
        "checkpoint": "random robot-preset REALM" if checkpoint not in (args.checkpoint, DEFAULT_CHECKPOINT)
                      else str(checkpoint),
        "audio_s": args.seconds, "chunk_ms": args.chunk_ms, "margin_ms": args.margin_ms,
        "frames": result.frames, "ended": result.ended, "wall_s": round(wall, 2), "process_cpu_s": round(cpu, 2),
        "model_latency_ms": ms(lat["model_latency_s"]),
        "latency_ms": {k: ms(v) for k, v in lat["latency_s"].items() if k != "count"},
        "compute_ms": {k: ms(v) for k, v in lat["compute_s"].items() if k != "count"},
        "audio_to_motion_ms": {k: ms(v) for k, v in lat["audio_to_motion_s"].items() if k != "count"},
        "deadline_misses": lat["deadline_misses"], "late_frames_dropped": lat["late_frames_dropped"],
        "late_ticks": lat["late_ticks"], "max_tick_lateness_ms": ms(lat["max_tick_lateness_s"]),
        "limit_violations": violations.limit, "rate_violations": violations.rate,
    }
    with atomic_path(args.out) as tmp:
        tmp.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
