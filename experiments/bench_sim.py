"""Benchmark: simulation real-time factor of the twin with no rendering, on one core.

Usage:
    python experiments/bench_sim.py [--seconds 60] [--repeats 5] [--json experiments/results/bench_sim.json]

Drives the twin with a smooth stream that moves every channel (a few slow sinusoids per channel,
inside its range), `--seconds` of servo ticks, and times (0) physics alone (`mj_step` per tick, no
commands or logging: the floor), (a) `simulate` (servo loop at the spec's
servo rate, physics, and the in-memory log of command, achieved and force) and (b) the same plus
writing the run folder (commands.npz, tracking.csv, summary.json with its metrics). Real-time factor
= simulated seconds / wall seconds; the median over repeats is reported, with the best, the
machine's load average (a shared machine slows it) and the factor by this process's CPU time
(simulated seconds / CPU seconds, less sensitive to other processes). One thread (MuJoCo steps single-threaded,
OMP_NUM_THREADS=1); torch is never imported.
"""

import os

os.environ["OMP_NUM_THREADS"] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from realm_sim.atomic import atomic_path, output_folder  # noqa: E402
from realm_sim.machine import cpu_count, cpu_model, load_average  # noqa: E402
from realm_sim.twin import Twin, runlog  # noqa: E402
from realm_sim.twin.sim import simulate  # noqa: E402


def moving_stream(spec, seconds: float, seed: int = 0) -> np.ndarray:
    """ticks x C: per channel q0 plus three slow sinusoids (0.2-1.5 Hz), clipped to the range."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(seconds * spec.timing.servo_hz)))[:, None] / spec.timing.servo_hz
    q0, lo, hi = spec.vector("q0"), spec.vector("q_min"), spec.vector("q_max")
    u = np.tile(q0, (len(t), 1))
    for _ in range(3):
        freq = rng.uniform(0.2, 1.5, len(q0))
        u += 0.1 * (hi - lo) * np.sin(2 * np.pi * freq * t) ** 2 * rng.choice([-1, 1], len(q0))
    return np.clip(u, lo, hi)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per repeat")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args()
    twin = Twin()
    spec = twin.spec
    command = moving_stream(spec, args.seconds)
    simulate(twin, command[: int(spec.timing.servo_hz)])  # warm-up
    loop_s, loop_cpu_s, folder_s, physics_s = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            twin.reset()
            start = time.perf_counter()
            for _ in range(len(command)):  # the floor: physics alone, no commands, no logging
                mujoco.mj_step(twin.model, twin.data, spec.timing.steps_per_tick)
            physics_s.append(time.perf_counter() - start)
            start, start_cpu = time.perf_counter(), time.process_time()
            result = simulate(twin, command)
            loop_s.append(time.perf_counter() - start)
            loop_cpu_s.append(time.process_time() - start_cpu)
            start = time.perf_counter()
            with output_folder(Path(tmp) / f"run{i}") as folder:
                runlog.write_run(folder, result, spec, fps=spec.timing.fps, force_limit=twin.force_limit())
            folder_s.append(loop_s[-1] + time.perf_counter() - start)
    assert "torch" not in sys.modules
    figures = {
        "simulated_s": args.seconds,
        "ticks": len(command),
        "servo_hz": spec.timing.servo_hz,
        "physics_hz": spec.timing.physics_hz,
        "rtf_physics_only_median": args.seconds / float(np.median(physics_s)),
        "rtf_simulate_median": args.seconds / float(np.median(loop_s)),
        "rtf_simulate_best": args.seconds / min(loop_s),
        "rtf_simulate_cpu_time_median": args.seconds / float(np.median(loop_cpu_s)),
        "rtf_with_run_folder_median": args.seconds / float(np.median(folder_s)),
        "rtf_with_run_folder_best": args.seconds / min(folder_s),
        "us_per_tick_median": 1e6 * float(np.median(loop_s)) / len(command),
        "machine": f"{cpu_model()}, {cpu_count()} CPUs (one thread used)",
        "load_average_1min": load_average(),
        "mujoco": mujoco.__version__,
        "mujoco_timestep_s": float(twin.model.opt.timestep),
    }
    for key, value in figures.items():
        print(f"{key}: {value:.4g}" if isinstance(value, float) else f"{key}: {value}")
    if args.json:
        with atomic_path(args.json) as tmp:
            tmp.write_text(json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
