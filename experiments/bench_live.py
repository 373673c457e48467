"""Benchmark `realm-sim live`: audio-to-command latency, compute, deadline misses and late servo ticks.

Usage:
    python experiments/bench_live.py [--seconds 60] [--checkpoint CKPT] [--out experiments/results/bench_live.json]

Runs the command itself, on the bundled example speech tiled to --seconds, four ways:
- fast: `realm-sim live --audio WAV --as-fast-as-possible` (the virtual clock: the schedule's latency);
- realtime: `realm-sim live --audio WAV` on the wall clock;
- realtime_view: the same with the live Rerun view (`--rerun-serve`);
- microphone: `realm-sim live --stdin-pcm 16000` fed through a pipe by a writer that starts with the
  process and paces 20 s of speech in real time, with a 1 s stall of the input after 10 s: the latency
  over every frame played, and over the frames whose audio came in the 2 s after the stall.
Each mode's figures come from the run's latency.json; the file states the machine and its load.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from realm_sim import (
    constants,  # noqa: E402
    machine,  # noqa: E402
)
from realm_sim.atomic import atomic_path  # noqa: E402
from realm_sim.audio import load_wav, save_wav  # noqa: E402

STALL_AT_S, STALL_S, MIC_SECONDS = 10.0, 1.0, 20.0


def speech(seconds: float) -> tuple[np.ndarray, int]:
    samples, rate = load_wav(constants.ASSETS_DIR / "example_speech.wav")
    return np.tile(samples, int(np.ceil(seconds * rate / len(samples))))[: int(seconds * rate)], rate


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def live_command(out: Path, checkpoint: Path | None, *args: str) -> list[str]:
    return [sys.executable, "-m", "realm_sim", "live", "--out", str(out), "--overwrite", *args,
            *(["--checkpoint", str(checkpoint)] if checkpoint else [])]


def figures(latency: dict) -> dict:
    ms = lambda s: None if s is None else round(1e3 * s, 2)  # noqa: E731
    return {
        "frames": latency["frames"], "clip_frames": latency["clip_frames"], "ended": latency["ended"],
        "audio_to_command_ms": {k: ms(v) for k, v in latency["audio_to_command_s"].items() if k != "count"},
        "compute_ms": {k: ms(v) for k, v in latency["compute_s"].items() if k != "count"},
        "look_ahead_ms": ms(latency["model_latency_s"]), "margin_ms": ms(latency["margin_s"]),
        "deadline_misses": latency["deadline_misses"], "frames_dropped": latency["late_frames_dropped"],
        "frames_skipped": latency["frames_skipped"],
        "ticks": latency["ticks"], "late_ticks": latency["late_ticks"],
        "late_ticks_after_model": latency["late_ticks_after_model"],
        "max_tick_lateness_ms": ms(latency["max_tick_lateness_s"]),
        "faults": sorted({f["kind"] for f in latency["faults"]}),
        "video_frames_rendered": latency["video_frames_rendered"],
        "video_frames_skipped": latency["video_frames_skipped"],
        "loadavg_start": latency["machine"]["loadavg_start"],
        "process_cpu_s": round(latency["machine"]["process_cpu_s"], 2),
    }


def run_file(wav: Path, out: Path, checkpoint: Path | None, *args: str) -> dict:
    started = time.perf_counter()
    subprocess.run(live_command(out, checkpoint, "--audio", str(wav), *args), check=True, cwd=ROOT,
                   stdout=subprocess.DEVNULL)
    latency = json.loads((out / "latency.json").read_text())
    return {**figures(latency), "wall_s": round(time.perf_counter() - started, 1)}


def run_microphone(out: Path, checkpoint: Path | None) -> dict:
    samples, rate = speech(MIC_SECONDS)
    pcm = np.round(samples * 32768).clip(-32768, 32767).astype("<i2")
    process = subprocess.Popen(live_command(out, checkpoint, "--stdin-pcm", str(rate)), cwd=ROOT,
                               stdin=subprocess.PIPE, stdout=subprocess.DEVNULL)
    start, n = time.perf_counter(), rate // 50

    def writer():  # a microphone: 20 ms of audio as each is recorded, from the process's start
        for i in range(0, len(pcm), n):
            pause = STALL_S if i >= STALL_AT_S * rate else 0.0
            delay = start + (i + n) / rate + pause - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            process.stdin.write(pcm[i:i + n].tobytes())
            process.stdin.flush()
        process.stdin.close()

    thread = threading.Thread(target=writer, daemon=True)
    thread.start()
    if process.wait(timeout=MIC_SECONDS + 120) != 0:
        raise SystemExit(f"realm-sim live --stdin-pcm failed ({process.returncode})")
    latency = json.loads((out / "latency.json").read_text())
    per = latency["per_frame"]
    stall = max((f for f in latency["faults"] if f["kind"] == "input_stall"), key=lambda f: f["duration_s"])
    resumed = stall["time_s"] + stall["duration_s"]
    after = [per["audio_to_command_s"][k] for k in per["frame"]
             if per["audio_to_command_s"][k] is not None and resumed <= per["arrival_s"][k] <= resumed + 2.0]
    ms = lambda s: round(1e3 * float(s), 2)  # noqa: E731
    return {**figures(latency),
            "stall": {"time_s": round(stall["time_s"], 3), "duration_s": round(stall["duration_s"], 3)},
            "after_stall_2s_audio_to_command_ms": {"count": len(after), "median": ms(np.median(after)),
                                                   "p99": ms(np.percentile(after, 99)), "max": ms(max(after))}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--checkpoint", type=Path, default=None, help="default: assets/realm_robot.pt")
    parser.add_argument("--out", type=Path, default=ROOT / "experiments" / "results" / "bench_live.json")
    args = parser.parse_args()
    report = {"command": "python experiments/bench_live.py --seconds %g" % args.seconds
                         + (f" --checkpoint {args.checkpoint}" if args.checkpoint else ""),
              "machine": f"{machine.cpu_model()}, {machine.cpu_count()} CPUs, no GPU",
              "loadavg_before": [round(x, 2) for x in os.getloadavg()], "audio_s": args.seconds}
    with tempfile.TemporaryDirectory() as tmp:
        wav = Path(tmp) / "speech.wav"
        save_wav(wav, *speech(args.seconds))
        report["fast"] = run_file(wav, Path(tmp) / "fast", args.checkpoint, "--as-fast-as-possible")
        report["realtime"] = run_file(wav, Path(tmp) / "realtime", args.checkpoint)
        report["realtime_view"] = run_file(wav, Path(tmp) / "view", args.checkpoint, "--rerun-serve",
                                           "--rerun-port", str(free_port()))
        report["microphone"] = run_microphone(Path(tmp) / "mic", args.checkpoint)
    with atomic_path(args.out) as tmp:
        tmp.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
