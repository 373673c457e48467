"""Shared steps of the experiment scripts: benchmarks, training (cached), batch generation, evaluation, result files.

Every experiment script takes `--quick` (a tiny benchmark and model, for CI) or runs its full mode
(the largest scale that fits a shared 2-core machine; each result file states its scale). Trained
models, benchmarks and predictions are cached under `--work` by a key of their settings, so the
scripts share them (the main table's REALM is the ablation's full model, and so on).
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import math
import shlex
import sys
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from realm_sim import evaluation, machine
from realm_sim.atomic import atomic_path, write_json
from realm_sim.cli import main as cli_main
from realm_sim.errors import InputError
from realm_sim.evaluation import metrics

ROOT = Path(__file__).resolve().parents[1]
RESULTS_DIR = ROOT / "experiments" / "results"
DEFAULT_WORK = Path(tempfile.gettempdir()) / "realm-sim-experiments"
# Models this process trained (name, seconds) and reused from the cache, for the result file's header.
TRAINED: list[tuple[str, float]] = []
TRAINED_PATHS: set[Path] = set()  # the checkpoints behind TRAINED (not counted as reused when asked for again)
REUSED: list[str] = []
# One torch thread per process: batch-1 inference and small models are fastest so (docs/BENCHMARKS.md).
torch.set_num_threads(1)


CONFIGS_DIR = Path(__file__).resolve().parent / "configs"


@dataclass
class Scale:
    """Benchmark size and training budget of one mode."""

    name: str
    clips: int  # of each training benchmark (the speech speaker, seed 0); about 70% are its train split
    eval_clips: int  # of each evaluation benchmark (seed eval_seed): its test and ood splits are scored
    duration_s: tuple[float, float]
    realm_train: dict  # policies.realm.train.TrainConfig fields (model: RealmConfig overrides)
    regressor: dict  # policies.baselines.RegressorConfig fields
    seeds: tuple[int, ...]
    render_seconds: float  # per clip, of rendered frames in the blink analysis
    render_size: tuple[int, int]
    note: str = ""
    eval_seed: int = 1  # seed of the evaluation benchmarks (--eval-seed)

    def describe(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


QUICK = Scale(
    name="quick", clips=6, eval_clips=6, duration_s=(4.0, 6.0),
    realm_train={"model": {"width": 32, "speaker_ff": 32, "fusion_ff": 32, "decoder_ff": 32, "decoder_layers": 1,
                           "lstm_hidden": 32, "refine_channels": 16, "refine_ff": 32, "discriminator_channels": 8},
                 "stage1_epochs": 1, "stage2_epochs": 1, "batch_size": 32, "stride_frames": 16},
    regressor={"epochs": 1, "hidden": 16, "layers": 1, "window_frames": 64, "stride_frames": 32, "loss": "mse"},
    seeds=(0, 1), render_seconds=1.0, render_size=(64, 48),
    note="CI smoke scale: 6 clips of 4-6 s, 1+1 epochs of a width-32 REALM; numbers mean nothing.")

# The small speech recipe (experiments/configs/small_speech.json: the default checkpoint's training with
# 12 + 1 epochs) at the default checkpoint's full width; the seed is each cell's own.
SPEECH_TRAINING = {k: v for k, v in json.loads((CONFIGS_DIR / "small_speech.json").read_text()).items()
                   if k != "seed"}
FULL = Scale(
    name="speech", clips=64, eval_clips=80, duration_s=(20.0, 40.0),
    realm_train=SPEECH_TRAINING,
    regressor={"epochs": 160, "hidden": 128, "window_frames": 128, "stride_frames": 32, "loss": "mse"},
    seeds=(0, 1), render_seconds=15.0, render_size=(96, 72),
    note="the speech benchmark: each model trains on the train split of 64 clips of 20-40 s (seed 0) and is "
         "scored, every clip from the neutral face, on the test and ood splits of 80 clips never trained on "
         "(seed 1 unless --eval-seed; the ood split's speakers and listeners are held out); REALM at the default "
         "checkpoint's width with experiments/configs/small_speech.json (12 stage-I + 1 stage-II epochs, one CPU "
         "thread, about 10 minutes a model) instead of the paper's 120 + 80 epochs on a GPU.")


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--quick", action="store_true", help="tiny CI run (seconds); results go to WORK/quick_results")
    p.add_argument("--work", type=Path, default=DEFAULT_WORK, help=f"cache folder (default {DEFAULT_WORK})")
    p.add_argument("--results", type=Path, help="where the table and JSON go (default experiments/results)")
    p.add_argument("--eval-seed", type=int, default=1,
                   help="seed of the evaluation benchmarks that are scored (default 1; another draws other clips)")
    p.add_argument("--workers", type=int, default=1,
                   help="models trained at once, each in a process of its own with one torch thread (default 1)")
    p.add_argument("--seeds", type=int, nargs="+",
                   help="training seeds of the learnt models (default 0 1; the delay sweep runs the first for every "
                        "lag and the others for the close lags)")
    return p


@dataclass
class Start:
    """What every experiment begins with: its arguments, scale, results folder, timer and benchmarks."""

    args: argparse.Namespace
    scale: Scale
    results: Path
    timer: "Timer"
    train: Path  # the training benchmark (lag 8)
    data: Path  # the evaluation benchmark (lag 8): its test and ood splits are scored


def start(description: str) -> Start:
    """Parse the common arguments, pick the scale, start the clock and make (or find) the lag-8 benchmarks."""
    args = parser(description).parse_args()
    scale, results = setup(args)
    timer = Timer()
    return Start(args, scale, results, timer, benchmark(args.work, scale),
                 benchmark(args.work, scale, evaluation_set=True))


def pyplot():
    """matplotlib's pyplot on the file-only Agg backend."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def bad_input(message: str) -> None:
    """Stop the script on bad input: the one-line message on stderr, exit code 2."""
    print(message, file=sys.stderr)
    raise SystemExit(2)


def setup(args) -> tuple[Scale, Path]:
    args.work = args.work.resolve()  # the cache keys name the benchmarks by their absolute paths
    scale = replace(QUICK if args.quick else FULL, eval_seed=args.eval_seed)
    if args.seeds:
        if len(set(args.seeds)) != len(args.seeds):
            bad_input(f"--seeds: each seed once, got {' '.join(map(str, args.seeds))}")
        scale = replace(scale, seeds=tuple(args.seeds))
    default = RESULTS_DIR if args.eval_seed == 1 else RESULTS_DIR / f"eval_seed{args.eval_seed}"
    results = args.results or (args.work / "quick_results" if args.quick else default)
    results.mkdir(parents=True, exist_ok=True)
    return scale, results


def cache_key(*parts) -> str:
    """A short hash naming a cached model or prediction by what made it."""
    return hashlib.sha1(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:12]


def model_path(work: Path, name: str, *parts) -> Path:
    """Where the cache keeps the model `name` made from `parts` (data path, config, seed, ...)."""
    return work / "models" / f"{name}_{cache_key(*parts)}.pt"


@contextlib.contextmanager
def quiet():
    """Silence the CLI's per-command prints (progress goes to stderr, which stays)."""
    with contextlib.redirect_stdout(io.StringIO()):
        yield


def _cli(argv: list[str]) -> None:
    with quiet():
        rc = cli_main(argv)
    if rc != 0:
        raise InputError(f"realm-sim {' '.join(argv)} failed with exit code {rc}")


# --- data --------------------------------------------------------------------------------------

def benchmark(work: Path, scale: Scale, lag_frames: int = 8, evaluation_set: bool = False) -> Path:
    """The training benchmark (seed 0) or the evaluation benchmark (seed `scale.eval_seed`) of this scale and
    reaction lag, generated once, then reused."""
    clips, seed = (scale.eval_clips, scale.eval_seed) if evaluation_set else (scale.clips, 0)
    root = work / "data" / f"synth_c{clips}_d{scale.duration_s[0]:g}-{scale.duration_s[1]:g}_lag{lag_frames}_s{seed}"
    if not (root / "dataset.json").exists():
        _cli(["dataset", "synth", "--out", str(root), "--clips", str(clips), "--seed", str(seed),
              "--lag-frames", str(lag_frames), "--duration-s", str(scale.duration_s[0]), str(scale.duration_s[1]),
              "--overwrite"])
    return root


# --- policies ----------------------------------------------------------------------------------

def realm_checkpoint(work: Path, data: Path, scale: Scale, seed: int, **model) -> Path:
    """Train (once) and save a REALM policy with the given RealmConfig switches; returns its checkpoint."""
    from policies.realm import RealmPolicy
    from realm_sim.data.datasets import open_dataset

    train = json.loads(json.dumps(scale.realm_train))
    train["model"] = {**train.get("model", {}), **model}
    train["seed"] = seed
    path = model_path(work, "realm", str(data), train)
    if not path.exists():
        start = time.perf_counter()
        policy = RealmPolicy()
        policy.fit(open_dataset(data), train)
        path.parent.mkdir(parents=True, exist_ok=True)
        policy.save(path)
        write_json({"data": str(data), "train": train, "train_s": time.perf_counter() - start},
                   path.with_suffix(".json"))
        print(f"  trained REALM {model or 'default'} seed {seed} in {time.perf_counter() - start:.0f} s",
              file=sys.stderr)
        TRAINED.append((f"REALM {model or 'default'} seed {seed}", time.perf_counter() - start))
        TRAINED_PATHS.add(path)
    elif path not in TRAINED_PATHS:
        REUSED.append(f"REALM {model or 'default'} seed {seed}")
    return path


def train(jobs: list[tuple], workers: int) -> None:
    """Fill the cache with the models of `jobs` ((realm_checkpoint or baseline_checkpoint, args, kwargs) each),
    in this process with one worker, else `workers` processes at a time."""
    if workers <= 1:
        for job in jobs:
            _train_one(job, keep=True)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        for trained, paths in pool.map(_train_one, jobs):
            TRAINED.extend(trained)
            TRAINED_PATHS.update(paths)


def _train_one(job: tuple, keep: bool = False) -> tuple[list[tuple[str, float]], set[Path]]:
    """One job of `train` (in a worker process unless `keep`): what it trained ((name, seconds), paths)."""
    function, args, kwargs = job
    if not keep:
        TRAINED.clear()
        TRAINED_PATHS.clear()
    function(*args, **kwargs)
    return list(TRAINED), set(TRAINED_PATHS)


def coarse_checkpoint(realm_ckpt: Path) -> Path:
    """The same trained REALM with the refinement removed (its stage-I coarse output): the RM-off ablation."""
    from policies.realm import RealmPolicy
    from policies.realm.model import RealmGenerator

    path = realm_ckpt.with_name(realm_ckpt.stem + "_coarse.pt")
    if not path.exists():
        full = RealmPolicy.load(realm_ckpt)
        model = RealmGenerator(replace(full.cfg, refinement=False))
        model.coarse.load_state_dict(full.model.coarse.state_dict())
        if model.events is not None:  # the fitted event shapes (blink template, fixations, reaction bases)
            model.events.load_state_dict(full.model.events.state_dict())
        RealmPolicy(model.eval(), full.norm, full.preset, full.fps, list(full.names)).save(path)
    return path


def baseline_checkpoint(work: Path, data: Path, scale: Scale, name: str, seed: int) -> Path:
    """Fit (once) and save one of our baselines."""
    from policies.baselines import make_baseline
    from realm_sim.data.datasets import open_dataset

    config = scale.regressor if name == "sequence_regressor" else {}
    path = model_path(work, name, str(data), config, seed)
    return cached_fit(path, f"{name} seed {seed}", lambda: make_baseline(name, **config).fit(open_dataset(data), seed))


def cached_fit(path: Path, label: str, fit) -> Path:
    """`path`, after saving `fit()`'s baseline there unless it is already cached; counted as trained or reused."""
    if not path.exists():
        start = time.perf_counter()
        policy = fit()
        path.parent.mkdir(parents=True, exist_ok=True)
        policy.save(path)
        print(f"  fitted {label} in {time.perf_counter() - start:.0f} s", file=sys.stderr)
        TRAINED.append((label, time.perf_counter() - start))
        TRAINED_PATHS.add(path)
    elif path not in TRAINED_PATHS:
        REUSED.append(label)
    return path


def predictions(work: Path, data: Path, split: str, checkpoint: Path, seed: int = 0) -> Path:
    """`realm-sim generate --data --split --checkpoint --from-neutral` (the batch path every policy uses), cached."""
    out = work / "pred" / f"{checkpoint.stem}_{cache_key(str(data), seed, 'neutral')}"
    if not (out / split).is_dir():
        _cli(["generate", "--data", str(data), "--split", split, "--checkpoint", str(checkpoint),
              "--out", str(out), "--seed", str(seed), "--from-neutral", "--overwrite"])
    return out


def evaluate(data: Path, split: str, pred: Path) -> dict:
    """The evaluate command's report for one prediction folder."""
    return evaluation.evaluate(evaluation.pair_dataset(data, split, pred))


# --- reactions -----------------------------------------------------------------------------------

REACTIONS = ("nod", "brow_raise", "smile")
REACTS_AT = 0.5  # a model reacts when its nod and brow-raise responses are at least half the truth's
REACTION_HEADERS = ["nod", "brow raise", "smile", "reacts"]
REACTION_NOTE = (f"Reaction columns: the cue-locked `reaction_response` as a share of the truth's "
                 f"(docs/evaluation.md); a model reacts when nod and brow raise are both at least {REACTS_AT:.0%}. "
                 f"No claim is drawn from a cell whose model does not react.")


def reaction_summary(report: dict) -> dict:
    """The JSON form: each reaction's share of the truth's response and onset lags, and `reacts` (nod and
    brow-raise responses both at least REACTS_AT of the truth's)."""
    rr = report.get("reaction_response") or {}
    reacts = all((rr.get(k) or {}).get("fraction") is not None and rr[k]["fraction"] >= REACTS_AT
                 for k in ("nod", "brow_raise"))
    return {"reacts": reacts, **{k: rr.get(k) for k in REACTIONS}}


def reaction_cells(summary: dict) -> list[str]:
    """A `reaction_summary`'s table cells: nod, brow-raise and smile response (% of the truth's), and whether
    the model reacts."""
    shares = [(summary.get(k) or {}).get("fraction") for k in REACTIONS]
    return [fmt(x, 0) if x is None or not math.isfinite(x) else f"{round(100 * x)}%" for x in shares] + \
        ["yes" if summary["reacts"] else "**no**"]


# --- aggregation and files -----------------------------------------------------------------------

def mean_std(reports: list[dict]) -> tuple[dict, dict]:
    """Per block and metric: mean and (population) std over reports' `metrics` (None ignored)."""
    mean, std = {}, {}
    for block in metrics.BLOCKS:
        mean[block], std[block] = {}, {}
        for key in reports[0]["metrics"][block]:
            values = [r["metrics"][block][key] for r in reports if r["metrics"][block].get(key) is not None]
            mean[block][key] = float(np.mean(values)) if values else None
            std[block][key] = float(np.std(values)) if len(values) > 1 else None
    return mean, std


def header(title: str, scale: Scale, wall_s: float) -> str:
    script = Path(sys.argv[0]).resolve()
    shown = script.relative_to(ROOT).as_posix() if script.is_relative_to(ROOT) else script.name
    command = "python " + " ".join(shlex.quote(a) for a in [shown] + sys.argv[1:])
    return "\n".join([
        f"# {title}", "",
        f"Command: `{command}`  ", f"Wall time: {wall_s:.0f} s on {machine.cpu_model()} "
        f"({machine.cpu_count()} CPUs, {torch.get_num_threads()} torch thread, no GPU)  ",
        f"Scale ({scale.name}): {scale.note}  ",
        f"Models trained by this run: {len(TRAINED)} ({sum(t for _, t in TRAINED):.0f} s of training); "
        f"reused from the cache (trained by an earlier script, time not included): {len(set(REUSED))}  ",
        "Data: the project's synthetic dyadic benchmark (not ViCo or L2L); methods marked (ours) are our "
        "stand-in baselines, not the paper's.", ""])


def write_results(results: Path, name: str, title: str, scale: Scale, wall_s: float, body: str, data: dict) -> None:
    """results/<name>.md (command, wall time and scale at the top) and results/<name>.json."""
    data = {"experiment": name, "command": sys.argv, "wall_s": wall_s, "scale": scale.describe(),
            "trained_here": [{"model": m, "train_s": t} for m, t in TRAINED], "reused": sorted(set(REUSED)), **data}
    write_json(data, results / f"{name}.json")
    text = header(title, scale, wall_s) + body.rstrip() + "\n"
    with atomic_path(results / f"{name}.md") as tmp:
        tmp.write_text(text)
    print(text)


def fmt(x: float | None, digits: int = 3) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


@dataclass
class Timer:
    start: float = field(default_factory=time.perf_counter)

    @property
    def seconds(self) -> float:
        return time.perf_counter() - self.start


# --- the twin ----------------------------------------------------------------------------------

@dataclass
class TwinPass:
    """One clip through grounding and the twin: the run summary and per-frame eye openness."""

    summary: dict
    openness_twin: np.ndarray  # T: mean of both upper lids' achieved openness (0 closed, 1 neutral)
    openness_render: np.ndarray | None  # frames rendered: mean of both eyes' pixel counts / clip median


def twin_pass(motion, spec, twin, renderer=None, render_frames: int = 0) -> TwinPass:
    """Ground `motion`, run the twin, summarise; render the first `render_frames` frames' segmentation."""
    from realm_sim import detectors
    from realm_sim.grounding import ground
    from realm_sim.twin import runlog
    from realm_sim.twin.sim import simulate

    grounded = ground(motion, spec)
    counts = []

    def on_frame(k: int) -> None:
        if k < render_frames:
            c = renderer.visible_eye_pixels()
            counts.append((c["left"], c["right"]))

    result = simulate(twin, grounded.command, ticks_per_frame=grounded.ticks_per_frame,
                      on_frame=on_frame if renderer is not None and render_frames > 0 else None)
    summary = runlog.summarize(result, spec, target=grounded.target, saturated=grounded.saturated, fps=motion.fps,
                               force_limit=twin.force_limit())
    frame_ticks = np.arange(motion.frames) * grounded.ticks_per_frame
    lids = []
    for name in ("eyelid_upper_left", "eyelid_upper_right"):
        ch = spec.channels[spec.index(name)]
        lids.append(detectors.eye_openness_from_channel(result.achieved[frame_ticks, spec.index(name)],
                                                        ch.q_min, ch.q0))
    render = None
    if counts:
        c = np.asarray(counts, dtype=np.float64)
        render = np.mean([detectors.eye_openness_from_pixels(c[:, 0]), detectors.eye_openness_from_pixels(c[:, 1])],
                         axis=0)
    return TwinPass(summary, np.mean(lids, axis=0), render)
