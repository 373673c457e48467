"""Time the default synthetic benchmark: generation (`realm-sim dataset synth` defaults) and loading.

Usage:
    python experiments/bench_dataset.py [--clips 240] [--out /tmp/realm-synth-bench]
Prints one JSON object (and writes it to experiments/results/bench_dataset.json).
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

from realm_sim import detectors, machine
from realm_sim.data.datasets import open_dataset


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", type=int, default=240)
    parser.add_argument("--out", default="/tmp/realm-synth-bench")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    args = parser.parse_args()
    command = ["realm-sim", "dataset", "synth", "--out", args.out, "--clips", str(args.clips), "--seed", "0"]
    command += ["--overwrite"] if args.overwrite else []
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:  # e.g. --out exists: the command's own one-line error
        print(done.stderr.strip().splitlines()[-1], file=sys.stderr)
        return 2
    generate_s = time.perf_counter() - start
    child = resource.getrusage(resource.RUSAGE_CHILDREN)
    generate_cpu_s = child.ru_utime + child.ru_stime
    load_avg = os.getloadavg()[0]
    meta = json.loads((Path(args.out) / "dataset.json").read_text())
    size_mb = sum(p.stat().st_size for p in Path(args.out).rglob("*") if p.is_file()) / 1e6
    start = time.perf_counter()
    clips = open_dataset(args.out).clips("train")
    load_s = time.perf_counter() - start
    blinks = detectors.blink_statistics(
        [detectors.eye_openness_from_blendshapes(c.listener_motion.blendshapes) for c in clips], clips[0].fps)
    result = {
        "command": " ".join(command), "machine": f"{machine.cpu_model()}, "
                                                 f"{os.cpu_count()} CPU cores, no GPU",
        "clips": meta["summary"]["clips"], "hours": meta["summary"]["hours"], "size_mb": round(size_mb, 1),
        "generate_s": round(generate_s, 1), "generate_cpu_s": round(generate_cpu_s, 1),
        "load_average_1min_after": round(load_avg, 1), "load_train_split_with_logmel_s": round(load_s, 1),
        "train_clips": len(clips), "detected_train_blinks": blinks, "summary_printed": done.stdout.strip(),
    }
    out = Path(__file__).resolve().parent / "results" / "bench_dataset.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
