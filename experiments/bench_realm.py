"""Benchmark REALM inference on one CPU thread: batch throughput and streaming compute per chunk.

Usage:
    python experiments/bench_realm.py [--repeats 30] [--chunk-ms 33.3]

Throughput: batch 1, a 128-frame clip at the vico preset's dimensions (768-d audio, 64 + 6
motion), window-by-window rollout with refinement (weights are random: speed does not depend on
them). Streaming: the default robot checkpoint fed with audio chunks of --chunk-ms from the
bundled example speech (or noise when it is missing), compute time of each push after two
seconds of untimed warm-up. Wall and CPU (thread) times, with the load average at the start and
the end, since other jobs may share the machine. Results are printed and written to
experiments/results/bench_realm.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from policies.realm.checkpoint import Normalization  # noqa: E402
from policies.realm.inference import DEFAULT_CHECKPOINT, RealmPolicy, RealmStream  # noqa: E402
from policies.realm.model import RealmConfig, RealmGenerator  # noqa: E402
from realm_sim import (  # noqa: E402
    audio,
    constants,
    machine,  # noqa: E402
)
from realm_sim.atomic import atomic_path  # noqa: E402


def vico_policy() -> RealmPolicy:
    torch.manual_seed(0)
    cfg = RealmConfig.for_preset("vico")
    d = cfg.motion_dim
    norm = Normalization(torch.zeros(cfg.audio_dim), torch.ones(cfg.audio_dim), torch.zeros(d), torch.ones(d),
                         -torch.ones(d), torch.ones(d))
    return RealmPolicy(RealmGenerator(cfg).eval(), norm, "vico", 30.0, [f"exp{i}" for i in range(64)])


def timed(fn) -> tuple[float, float]:
    """Wall and CPU (this thread) seconds of one call."""
    wall, cpu = time.perf_counter(), time.thread_time()
    fn()
    return time.perf_counter() - wall, time.thread_time() - cpu


def throughput(repeats: int) -> dict:
    policy = vico_policy()
    features = np.random.default_rng(0).standard_normal((128, 768)).astype(np.float32)
    for _ in range(3):
        policy.generate(features, 30.0, seed=0)
    wall, cpu = np.array([timed(lambda: policy.generate(features, 30.0, seed=i)) for i in range(repeats)]).T
    return {"frames": 128, "repeats": repeats, "median_ms": float(np.median(wall) * 1e3),
            "best_ms": float(wall.min() * 1e3), "best_cpu_ms": float(cpu.min() * 1e3),
            "median_frames_per_s": float(128 / np.median(wall)), "best_frames_per_s": float(128 / wall.min()),
            "best_cpu_frames_per_s": float(128 / cpu.min())}


def streaming(chunk_ms: float) -> dict:
    policy = RealmPolicy.load() if DEFAULT_CHECKPOINT.is_file() else None
    if policy is None:
        raise SystemExit(f"{DEFAULT_CHECKPOINT} missing: run experiments/train_default_checkpoint.py first")
    wav = constants.ASSETS_DIR / "example_speech.wav"
    if wav.is_file():
        samples, sr = audio.load_wav(wav)
    else:
        sr = 16000
        samples = (0.1 * np.random.default_rng(0).standard_normal(30 * sr)).astype(np.float32)
    chunk = max(1, int(round(chunk_ms / 1000 * sr)))
    times, frames = [], 0
    with threadpool_limits(1):  # numpy's BLAS on one thread too, as `realm-sim live` runs the stream
        warm = RealmStream(policy, sr, seed=0)
        for pos in range(0, min(len(samples), 2 * sr) - chunk + 1, chunk):  # two seconds, untimed
            warm.push(samples[pos:pos + chunk])
        stream = RealmStream(policy, sr, seed=0)
        for pos in range(0, len(samples) - chunk + 1, chunk):
            out = []
            times.append(timed(lambda: out.append(stream.push(samples[pos:pos + chunk]))))
            frames += 0 if out[0] is None else out[0].frames
    wall, cpu = np.array(times).T * 1e3
    return {"audio_s": len(samples) / sr, "chunk_ms": chunk / sr * 1e3, "chunks": len(wall), "frames": frames,
            "latency_s": stream.latency_s, "mean_ms_per_chunk": float(wall.mean()),
            "worst_ms_per_chunk": float(wall.max()), "mean_cpu_ms_per_chunk": float(cpu.mean()),
            "worst_cpu_ms_per_chunk": float(cpu.max()), "mean_ms_per_frame": float(wall.sum() / max(1, frames)),
            "mean_cpu_ms_per_frame": float(cpu.sum() / max(1, frames))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--chunk-ms", type=float, default=1000 / 30)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    load_start = os.getloadavg()[0]
    result = {"machine": f"{machine.cpu_model()}, torch {torch.__version__}, 1 thread",
              "throughput_vico_128": throughput(args.repeats), "streaming_robot": streaming(args.chunk_ms)}
    result["load_average"] = {"start": round(load_start, 2), "end": round(os.getloadavg()[0], 2)}
    with atomic_path(ROOT / "experiments" / "results" / "bench_realm.json") as tmp:
        tmp.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
