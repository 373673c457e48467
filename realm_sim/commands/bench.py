"""Benchmark the whole pipeline in one run and print it with the machine; --out, --json and --docs write it.

Usage:
    realm-sim bench                                   # 30 s of the bundled speech; prints the table
    realm-sim bench --out bench.md --json bench.json  # also writes it as markdown and the figures as JSON
    realm-sim bench --docs docs/BENCHMARKS.md         # rewrites this machine kind's block of a benchmarks page

Measures: REALM throughput (frames/s, batch 1 with one and with all torch threads, and batched),
streaming per-frame compute and latency, grounding throughput, the twin's real-time factor without and
with rendering, render fps, and `realm-sim demo` end to end as a separate process (video included).
Wall time and this process's CPU time are both reported: on a shared machine CPU time is the steadier
figure. With CUDA present the model rows are measured on the GPU too, in a column beside the CPU's.
"""

from __future__ import annotations

import json
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from realm_sim.atomic import atomic_path, write_json
from realm_sim.commands._types import between
from realm_sim.errors import InputError
from realm_sim.machine import cpu_count, cpu_model, load_average
from realm_sim.util import check_writable

MIN_SECONDS, MAX_SECONDS = 1.0, 3600.0  # speech benchmarked (the default is 30 s)
SECTION = "## Demo and end-to-end"
REAL_TIME_GOAL = 50.0  # everything but rendering and streaming, x real time
STREAM_COMPUTE_GOAL_MS = 5.0  # streaming: mean compute per frame (`realm-sim live` computes every frame as it comes)
DEMO_GOAL_S = 60.0  # the demo on 30 s of speech, video included


def add_arguments(parser) -> None:
    parser.add_argument("--seconds", type=float, default=30.0,
                        help="speech length (default: 30 s of the bundled example)")
    parser.add_argument("--checkpoint", type=Path, default=None, help="policy checkpoint (default: REALM's in assets/)")
    parser.add_argument("--size", default="640x480", help="render size WxH (default: 640x480, the demo's)")
    parser.add_argument("--batch", type=between(1, 4096), default=32,
                        help="clips per batch for batched throughput (default: 32)")
    parser.add_argument("--repeats", type=int, default=3, help="timed repeats per figure, best kept (default: 3)")
    parser.add_argument("--out", type=Path, default=None, help="also write the table and its machine as markdown")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures as JSON")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out or --json file")
    parser.add_argument("--docs", type=Path, default=None, metavar="PAGE",
                        help="an existing benchmarks page whose block for this machine kind (CPU only / GPU) is "
                             "rewritten, the rest kept (e.g. docs/BENCHMARKS.md of a checkout)")


def _best(fn, repeats: int, warmup: bool = True) -> tuple[float, float]:
    """(best wall s, CPU s of that run) over `repeats` calls of fn(), after one untimed call."""
    if warmup:
        fn()
    runs = []
    for _ in range(max(1, repeats)):
        wall, cpu = time.perf_counter(), time.process_time()
        fn()
        runs.append((time.perf_counter() - wall, time.process_time() - cpu))
    return min(runs)


def machine() -> dict:
    """What the figures were measured on."""
    import torch

    from realm_sim.twin import gl

    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    gl.choose_backend()  # the backend the render rows will use, chosen now rather than at the first renderer
    return {"cpu": cpu_model(), "cores": cpu_count(), "gpu": gpu, "gl": gl.backend(), "torch": torch.__version__,
            "python": platform.python_version(), "load_average_start": _load()}


def _load() -> float | None:
    load = load_average()
    return None if load is None else round(load, 1)


def speech(seconds: float) -> tuple[np.ndarray, int]:
    """`seconds` of the bundled example speech (repeated when longer than it)."""
    from realm_sim.apps.demo import EXAMPLE_SPEECH
    from realm_sim.audio import load_wav

    samples, rate = load_wav(EXAMPLE_SPEECH)
    n = int(round(seconds * rate))
    return np.resize(samples, n).astype(np.float32), rate


def bench_model(policy, features: np.ndarray, fps: float, batch: int, repeats: int, device: str) -> dict:
    """REALM frames/s: one clip (1 thread and all threads on CPU), and `batch` clips in one rollout."""
    import torch

    from policies.realm.inference import window_noise
    from realm_sim.util import torch_threads

    model = policy.model.to(device)
    frames = features.shape[0]
    out = {}

    def one_clip():
        audio, t = policy.audio_tensor(features)
        hist = policy.history_tensor(None).to(device)
        noise = window_noise(policy.model, audio.shape[0] // policy.cfg.window, 0)
        with torch.inference_mode():
            from policies.realm.inference import rollout
            motion = rollout(model, policy.lead(audio).to(device), hist, None if noise is None else noise.to(device))[0]
        if device == "cuda":
            torch.cuda.synchronize()
        return motion

    out["threads"] = torch.get_num_threads()
    if device == "cpu":
        with torch_threads(1):
            out["batch1_1thread"] = _rate(frames, *_best(one_clip, repeats))
    out["batch1"] = _rate(frames, *_best(one_clip, repeats))

    audio, _ = policy.audio_tensor(features)
    w = policy.cfg.window
    k = audio.shape[0] // w
    audio_b = policy.lead(audio)[None].expand(batch, -1, -1).contiguous().to(device)
    hist_b = policy.history_tensor(None).to(device)[None].expand(batch, -1, -1).contiguous()

    def batched():
        with torch.inference_mode():
            coarse, _, speaker, _ = model.coarse(audio_b, hist_b)
            noise = None
            if model.refiner is not None:
                noise = torch.randn(batch, k, w, policy.cfg.refine_channels, device=device)
            model.refine(coarse, speaker, noise)
        if device == "cuda":
            torch.cuda.synchronize()

    if device == "cpu":
        with torch_threads(1):
            out["batched_1thread"] = _rate(batch * k * w, *_best(batched, repeats))
    out["batched"] = _rate(batch * k * w, *_best(batched, repeats))
    policy.model.to("cpu")
    return out


def _rate(frames: int, wall: float, cpu: float) -> dict:
    return {"fps": frames / wall, "cpu_fps": frames / cpu}


def bench_stream(policy, samples: np.ndarray, rate: int, fps: float) -> dict:
    """Streaming: audio pushed one frame period at a time; compute time per push and per-frame latency."""
    from threadpoolctl import threadpool_limits

    from policies.realm.inference import RealmStream
    from realm_sim.util import torch_threads

    chunk = int(round(rate / fps))
    times = []
    with torch_threads(1), threadpool_limits(1):  # as `realm-sim live` runs the stream
        warm = RealmStream(policy, rate)
        for start in range(0, min(len(samples), 2 * rate), chunk):  # warm-up: two seconds, untimed
            warm.push(samples[start:start + chunk])
        stream = RealmStream(policy, rate)
        cpu = time.process_time()
        for start in range(0, len(samples), chunk):
            t = time.perf_counter()
            stream.push(samples[start:start + chunk])
            times.append(time.perf_counter() - t)
        cpu = time.process_time() - cpu
    times = np.array(times)
    return {"push_median_ms": 1e3 * float(np.median(times)), "push_p99_ms": 1e3 * float(np.percentile(times, 99)),
            "push_max_ms": 1e3 * float(times.max()), "algorithmic_latency_ms": 1e3 * stream.latency_s,
            "worst_frame_latency_ms": 1e3 * (stream.latency_s + float(times.max())),
            "real_time_factor": (len(samples) / rate) / float(times.sum()),
            "cpu_real_time_factor": (len(samples) / rate) / cpu}


def run(args) -> int:
    from realm_sim.apps.demo import load_policy_for_robot
    from realm_sim.audio import audio_features, save_wav
    from realm_sim.spec import load_spec
    from realm_sim.util import parse_size

    if not MIN_SECONDS <= args.seconds <= MAX_SECONDS:
        raise InputError(f"--seconds: {MIN_SECONDS:g} to {MAX_SECONDS:g} s of speech, got {args.seconds}")
    if args.repeats < 1:
        raise InputError("--repeats must be at least 1")
    size = parse_size(args.size)
    check_outputs(args)
    import torch

    policy = load_policy_for_robot(args.checkpoint)
    if not hasattr(policy, "model"):
        raise InputError(f"{args.checkpoint}: bench measures REALM; this checkpoint holds another policy")
    spec = load_spec()
    fps = spec.timing.fps
    samples, rate = speech(args.seconds)
    features = audio_features(samples, rate, fps)
    frames = features.shape[0]
    clip_s = frames / fps
    info = machine()
    results: dict = {"machine": info, "seconds": clip_s, "frames": frames, "render_size": list(size)}
    print(f"benchmark: {clip_s:.1f} s of speech ({frames} frames) on {info['cpu']} ({info['cores']} cores), "
          f"GPU {info['gpu'] or 'none'}, GL {info['gl']}, load average {_shown_load(info['load_average_start'])}",
          flush=True)

    print("model ...", flush=True)
    results["model_cpu"] = bench_model(policy, features, fps, args.batch, args.repeats, "cpu")
    if torch.cuda.is_available():
        results["model_cuda"] = bench_model(policy, features, fps, args.batch, args.repeats, "cuda")
    print("streaming ...", flush=True)
    results["stream"] = bench_stream(policy, samples, rate, fps)

    from threadpoolctl import threadpool_limits

    from realm_sim.util import torch_threads

    # The rest runs as `realm-sim demo` does: one torch and one BLAS thread (render threads are Mesa's).
    with torch_threads(1), threadpool_limits(1):
        results.update(bench_pipeline(policy, features, spec, size, args.repeats))
    print("demo (a separate process, video included) ...", flush=True)
    # The same checkpoint file as the model rows (policy.source is the path it was loaded from).
    results["demo"] = bench_demo(samples, rate, size, getattr(policy, "source", args.checkpoint), save_wav)
    results["machine"]["load_average_end"] = _load()
    table = format_table(results, args.batch)
    print(table)
    write_outputs(args, results, table)
    return 0


def check_outputs(args) -> None:
    """Fail before the minutes of benchmarking: --out and --json new files (or --overwrite) in writable
    folders, and different from each other and from --docs; --docs an existing page that reads as text."""
    files = [(path, what) for path, what in ((args.out, "markdown file"), (args.json, "JSON file")) if path is not None]
    for path, what in files:
        if path.is_dir():
            raise InputError(f"{path}: is a folder; give a file name for the {what}")
        check_writable(path, args.overwrite, what)
    named = [path.resolve() for path, _ in files] + ([args.docs.resolve()] if args.docs is not None else [])
    if len(set(named)) < len(named):
        raise InputError("--out, --json and --docs must be different files")
    if args.docs is None:
        return
    if not args.docs.is_file():
        raise InputError(f"{args.docs}: benchmarks page not found (--docs updates an existing page; --out writes "
                         "a new file)")
    try:
        args.docs.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"{args.docs}: cannot read the benchmarks page ({err.__class__.__name__})") from None


def _shown_load(value: float | None) -> str:
    return "n/a" if value is None else f"{value:g}"


def write_outputs(args, results: dict, table: str) -> None:
    """The markdown report (--out), the figures (--json) and the benchmarks page's block (--docs), each written
    atomically."""
    if args.out is not None:
        with atomic_path(args.out) as tmp:
            tmp.write_text(f"# realm-sim bench\n\n{docs_block(results, table, args)[2]}\n", encoding="utf-8")
        print(f"wrote {args.out}")
    if args.json is not None:
        write_json(results, args.json)
        print(f"wrote {args.json}")
    if args.docs is not None:
        update_docs(args.docs, results, table, args)
        print(f"updated {args.docs}")


def bench_pipeline(policy, features: np.ndarray, spec, size: tuple[int, int], repeats: int) -> dict:
    """Grounding, the twin with and without rendering, and the render rate, on REALM's motion."""
    from realm_sim.grounding import ground
    from realm_sim.twin import Twin
    from realm_sim.twin.render import (
        FaceRenderer,
    )
    from realm_sim.twin.sim import simulate

    fps = spec.timing.fps
    frames = features.shape[0]
    clip_s = frames / fps
    motion = policy.generate(features, fps, seed=0)
    out, grounded = {}, {}
    print("grounding ...", flush=True)
    wall, cpu = _best(lambda: grounded.update(g=ground(motion, spec)), repeats)
    out["ground"] = {"wall_s": wall, "cpu_s": cpu, "real_time_factor": clip_s / wall,
                     "cpu_real_time_factor": clip_s / cpu}
    command = grounded["g"].command
    print("twin ...", flush=True)
    twin = Twin(spec)
    wall, cpu = _best(lambda: simulate(twin, command), repeats)
    out["twin"] = {"wall_s": wall, "cpu_s": cpu, "real_time_factor": clip_s / wall,
                   "cpu_real_time_factor": clip_s / cpu}
    with FaceRenderer(twin, "front", *size) as renderer:
        wall, cpu = _best(lambda: simulate(twin, command, on_frame=lambda k: renderer.render()), 1, warmup=False)
        out["twin_render"] = {"wall_s": wall, "cpu_s": cpu, "real_time_factor": clip_s / wall,
                              "cpu_real_time_factor": clip_s / cpu}
        n = min(frames, 150)
        wall, cpu = _best(lambda: [renderer.render() for _ in range(n)], 1)
        out["render"] = {"fps": n / wall, "cpu_fps": n / cpu}
    return out


def bench_demo(samples, rate, size, checkpoint, save_wav) -> dict:
    """`realm-sim demo` as its own process: the whole command's wall time and its stages."""
    with tempfile.TemporaryDirectory(prefix="realm_sim_bench_") as tmp:
        wav = Path(tmp) / "speech.wav"
        save_wav(wav, samples, rate)
        cmd = [sys.executable, "-m", "realm_sim", "demo", "--audio", str(wav), "--out", str(Path(tmp) / "run"),
               "--size", f"{size[0]}x{size[1]}"] + (["--checkpoint", str(checkpoint)] if checkpoint else [])
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if proc.returncode != 0:
            errors = [line for line in proc.stderr.splitlines() if "error" in line.lower()] or proc.stderr.splitlines()
            raise InputError(f"demo failed (exit {proc.returncode}): {errors[0] if errors else 'no message'}")
        timings = json.loads((Path(tmp) / "run" / "timings.json").read_text())
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "stages_s": timings["stages_s"], "stages_cpu_s": timings["stages_cpu_s"]}


def format_table(r: dict, batch: int) -> str:
    """Markdown table: each figure by wall clock and by this process's CPU time, and the goal check."""
    fps = r["frames"] / r["seconds"]
    cuda = r.get("model_cuda")
    rows = []

    def model_row(name, key, goal):
        m = r["model_cpu"][key]
        gpu = f"{cuda[key]['fps']:.0f} frames/s" if cuda and key in cuda else None
        rows.append((name, f"{m['fps']:.0f} frames/s ({m['fps'] / fps:.0f}×)",
                     f"{m['cpu_fps']:.0f} frames/s ({m['cpu_fps'] / fps:.0f}×)", gpu,
                     (m["fps"] / fps, m["cpu_fps"] / fps) if goal else None))

    threads = r["model_cpu"]["threads"]
    model_row("REALM, one clip, 1 torch thread", "batch1_1thread", True)
    model_row(f"REALM, one clip, {threads} torch threads", "batch1", False)
    model_row(f"REALM, {batch} clips batched, 1 torch thread", "batched_1thread", True)
    model_row(f"REALM, {batch} clips batched, {threads} torch threads", "batched", False)
    s = r["stream"]
    frame_ms = 1e3 / fps
    rows.append(("REALM streaming: compute per pushed frame, median / p99 / max (1 thread, as `live`)",
                 f"{s['push_median_ms']:.2f} / {s['push_p99_ms']:.1f} / {s['push_max_ms']:.1f} ms "
                 f"({s['real_time_factor']:.0f}×)", f"{s['cpu_real_time_factor']:.0f}×", None,
                 ("stream", frame_ms / s["real_time_factor"], frame_ms / s["cpu_real_time_factor"])))
    rows.append(("REALM streaming: per-frame latency, the model's look-ahead + worst compute",
                 f"{s['algorithmic_latency_ms']:.0f} + {s['push_max_ms']:.0f} = {s['worst_frame_latency_ms']:.0f} ms",
                 "–", None, None))
    for key, name in (("ground", "grounding: retarget → smooth → calibrate → clamp → Ruckig at 300 Hz"),
                      ("twin", "twin, no rendering (300 Hz servo, 600 Hz physics)")):
        g = r[key]
        rows.append((name, f"{g['real_time_factor']:.1f}×", f"{g['cpu_real_time_factor']:.1f}×", None,
                     (g["real_time_factor"], g["cpu_real_time_factor"])))
    w, h = r["render_size"]
    t = r["twin_render"]
    rows.append((f"twin + rendering {w}×{h} every frame", f"{t['real_time_factor']:.2f}×",
                 f"{t['cpu_real_time_factor']:.2f}×", None, None))
    rows.append((f"render {w}×{h} (`FaceRenderer.render`)", f"{r['render']['fps']:.1f} fps",
                 f"{r['render']['cpu_fps']:.1f} fps", None, None))
    d = r["demo"]
    stages = ", ".join(f"{k} {v:.1f}" for k, v in d["stages_s"].items())
    on_30s = abs(r["seconds"] - 30.0) < 1.0
    rows.append((f"`realm-sim demo` on {r['seconds']:.0f} s of speech, {w}×{h} video included, whole process "
                 f"(stages, s: {stages})", f"{d['wall_s']:.1f} s", f"{d['cpu_s']:.1f} s (with ffmpeg)", None,
                 ("demo", d["wall_s"], d["cpu_s"]) if on_30s else None))

    def verdict(check):
        if check is None:
            return "–"
        if check[0] == "demo":
            ok = [v < DEMO_GOAL_S for v in check[1:]]
        elif check[0] == "stream":
            ok = [v <= STREAM_COMPUTE_GOAL_MS for v in check[1:]]
        else:
            ok = [v >= REAL_TIME_GOAL for v in check]
        return f"wall {'yes' if ok[0] else '**no**'}, CPU {'yes' if ok[1] else '**no**'}"

    head = ["figure", "wall clock", "CPU time"] + (["GPU"] if cuda else []) + ["goal met"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, wall, cpu, gpu, check in rows:
        cells = [name, wall, cpu] + ([gpu or "–"] if cuda else []) + [verdict(check)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def docs_block(r: dict, table: str, args) -> tuple[str, str, str]:
    """(begin marker, end marker, block): the machine, the command, the goals and the table, between the markers
    of this machine kind (CPU only / GPU)."""
    info = r["machine"]
    kind = "gpu" if info["gpu"] else "cpu"
    begin, end = f"<!-- bench:{kind}:begin -->", f"<!-- bench:{kind}:end -->"
    command = ("realm-sim bench" + (f" --seconds {args.seconds:g}" if args.seconds != 30.0 else "")
               + (f" --size {args.size}" if args.size != "640x480" else "")
               + (f" --batch {args.batch}" if args.batch != 32 else ""))
    block = "\n".join([
        begin,
        f"### {'GPU' if info['gpu'] else 'CPU only'}: {info['cpu']}, {info['cores']} cores"
        + (f", {info['gpu']}" if info["gpu"] else ", no GPU"),
        "",
        f"Command: `{command}` (torch {info['torch']}, GL `{info['gl']}`; "
        f"load average {_shown_load(info['load_average_start'])} at the start and "
        f"{_shown_load(info['load_average_end'])} at the end, "
        "from other jobs on the same machine: wall-clock figures are lower bounds of an idle machine's).",
        f"Goals: the demo on 30 s of speech under {DEMO_GOAL_S:.0f} s, video included; streaming at most "
        f"{STREAM_COMPUTE_GOAL_MS:.0f} ms of compute per frame on average; everything else but rendering over "
        f"{REAL_TIME_GOAL:.0f}× real time. CPU time is the process's over all its threads (torch, "
        "BLAS, Mesa's render threads; the demo row adds its ffmpeg), so it can exceed the wall clock; rows after "
        "the model's run with one torch and one BLAS thread, as `realm-sim demo` does.",
        "",
        table,
        end,
    ])
    return begin, end, block


def update_docs(path: Path, r: dict, table: str, args) -> None:
    """Replace this machine kind's block in the "Demo and end-to-end" section (added at the end if absent)."""
    begin, end, block = docs_block(r, table, args)
    text = path.read_text(encoding="utf-8")
    if SECTION not in text:
        text = text.rstrip("\n") + f"\n\n{SECTION}\n\n" \
            "Measured by `realm-sim bench --docs PAGE` (realm_sim/commands/bench.py), which rewrites the block of " \
            "the machine kind it ran on.\n"
    if begin in text and end in text:
        text = text[:text.index(begin)] + block + text[text.index(end) + len(end):]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
