"""Benchmark REALM training throughput on this machine, and the least training time the suite can take on it.

Usage:
    python experiments/bench_training.py [--work WORK] [--json experiments/results/bench_training.json]

One stage-I epoch (its validation included) of the small speech recipe (experiments/configs/small_speech.json,
the default checkpoint's width, batch 32, 8 windows rolled out per sample) on the speech benchmark's train
split, timed three ways: one process on one torch thread, one process on two threads, and two one-thread
processes at once (as `--workers 2` trains). A step's compute is counted from the modules
(`policies.realm.size.forward_macs` on one batch; backward counted as twice the forward, FLOPs = 2 x MACs)
and set against the machine's one-thread float32 matrix-product rate at the shape of the speaker encoder's
QKV projection, the model's largest. From these and the REALM trainings of the suite
(`train_models.py`'s jobs, 2 seeds), the suite's stage-I training time at the measured rate and at the
matrix-product peak on every core; stage II and the baselines' trainings come on top of both.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import common
import torch
import train_models

from policies.realm.size import forward_macs
from policies.realm.train import Trainer, TrainConfig
from realm_sim import machine
from realm_sim.atomic import atomic_path
from realm_sim.data.datasets import open_dataset


def trainer(data: Path, threads: int) -> Trainer:
    return Trainer(open_dataset(data), TrainConfig.from_dict({**common.FULL.realm_train, "seed": 0}),
                   progress=False, threads=threads)


def epoch_s(data: Path, threads: int) -> float:
    """Wall seconds of the recipe's first stage-I epoch (with its validation), on `threads` torch threads."""
    t = trainer(data, threads)
    start = time.perf_counter()
    t.run(stop_after=1)
    return time.perf_counter() - start


def step_flops(t: Trainer) -> float:
    """FLOPs of one stage-I optimisation step on a full batch: 3 x the forward's (backward = 2 forwards); the
    count depends on the shapes only, so the batch goes in unnormalised."""
    audio, motion, _, _ = t.train_data[: t.config.batch_size]
    history = motion[:, : t.cfg.window]
    macs = sum(forward_macs(t.model.coarse, lambda: t.model.coarse(audio, history)).values())
    return 3 * 2 * macs


def matmul_gflops(t: Trainer, repeats: int = 50) -> float:
    """One-thread float32 GFLOP/s of the speaker encoder's QKV projection over a batch's context windows."""
    torch.set_num_threads(1)
    cfg = t.cfg
    rows = t.config.batch_size * t.config.segment_windows * cfg.context_frames
    x, w = torch.randn(rows, cfg.width), torch.randn(3 * cfg.width, cfg.width)
    for _ in range(5):
        x @ w.T
    start = time.perf_counter()
    for _ in range(repeats):
        x @ w.T
    return 2 * rows * cfg.width * 3 * cfg.width * repeats / (time.perf_counter() - start) / 1e9


def run_processes(data: Path, threads: list[int]) -> list[float]:
    """`epoch_s` in one fresh process per entry of `threads`, all at once."""
    with ProcessPoolExecutor(len(threads), mp_context=multiprocessing.get_context("spawn")) as pool:
        return list(pool.map(epoch_s, [data] * len(threads), threads))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=common.DEFAULT_WORK, help="the experiments' cache folder")
    parser.add_argument("--json", type=Path, default=common.RESULTS_DIR / "bench_training.json")
    args = parser.parse_args()
    scale = common.FULL
    data = common.benchmark(args.work, scale)
    t = trainer(data, 1)
    steps = t.steps_per_epoch()
    flops, peak = step_flops(t), matmul_gflops(t)
    one = run_processes(data, [1])[0]
    two_threads = run_processes(data, [2])[0]
    pair = run_processes(data, [1, 1])
    cores = machine.cpu_count()
    realm_jobs = [j for j in train_models.jobs(args.work, scale) if j[0] is not common.baseline_checkpoint]
    stage1_steps = len(realm_jobs) * scale.realm_train["stage1_epochs"] * steps
    steps_per_s = {"1 process, 1 thread": steps / one, "1 process, 2 threads": steps / two_threads,
                   "2 processes, 1 thread each": sum(steps / s for s in pair)}
    best = max(steps_per_s.values())
    result = {
        "machine": f"{machine.cpu_model()}, {cores} CPUs, torch {torch.__version__}",
        "load_average_end": machine.load_average(),
        "recipe": "experiments/configs/small_speech.json", "segments": len(t.train_data), "steps_per_epoch": steps,
        "step_gflop": flops / 1e9, "matmul_gflops_one_thread": peak,
        "epoch_s": {"1 process, 1 thread": one, "1 process, 2 threads": two_threads,
                    "2 processes, 1 thread each": pair},
        "steps_per_s": steps_per_s,
        "achieved_gflops_one_thread": flops * steps / one / 1e9,
        "suite_realm_trainings": len(realm_jobs),
        "suite_stage1_steps": stage1_steps,
        "suite_stage1_hours_at_best_measured_rate": stage1_steps / best / 3600,
        "suite_stage1_hours_at_matmul_peak": stage1_steps * flops / (cores * peak * 1e9) / 3600,
    }
    with atomic_path(args.json) as tmp:
        tmp.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
