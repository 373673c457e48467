"""Diagnostic: can REALM's coarse pathway learn a reaction that audio fully determines?

Usage:
    python experiments/reaction_toy.py [--steps 600] [--windows 1 4]

Toy task: 8-d "audio" of small noise with about one loud click per 20 target frames in channel 0 (never in
the history, so the seed frame says nothing); the target is a pose bump (minus a 10-frame half sine)
starting 8 frames after each click (the model's default tau), expression flat. Where a click lies in the
second half of a window, its bump starts in the next window, whose audio no longer holds the click. A
small coarse model (robot widths, audio 8-d, 2 + 1 motion dims, no dropout) is trained with stage I's L1 on
segments of K windows rolled out on its own output from a seed frame, as `realm-sim train` does, for
each K given; then evaluated on fresh segments of the same K (Pearson correlation of predicted and true
pose, per window). Writes experiments/results/reaction_toy.json.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from policies.realm.model import CoarseModel, RealmConfig  # noqa: E402
from realm_sim.atomic import atomic_path  # noqa: E402

W, AUDIO_DIM, BUMP_FRAMES = 16, 8, 10
LAG_FRAMES = 8  # the bump starts this long after its click: the benchmark's lag and the model's default tau


def toy_batch(rng: np.random.Generator, n: int, windows: int):
    """(audio n x (1 + K) W x 8: the history window's, then the K windows', seed history n x W x 3, target
    n x K W x 3) of the toy task."""
    frames = W * (windows + 1)
    audio = rng.normal(0, 0.1, (n, frames, AUDIO_DIM))
    motion = np.zeros((n, frames, 3))
    bump = np.sin(np.linspace(0, np.pi, BUMP_FRAMES))
    for b in range(n):  # clicks only where the audio is given, so the seed frame carries no bump
        for click in W + rng.choice(frames - W - LAG_FRAMES, max(1, round((frames - W) / 20)), replace=False):
            audio[b, click, 0] += 3.0
            start = click + LAG_FRAMES
            end = min(frames, start + BUMP_FRAMES)
            motion[b, start:end, 2] -= bump[:end - start]
    t = lambda x: torch.as_tensor(x, dtype=torch.float32)  # noqa: E731
    history = t(motion[:, W - 1:W]).expand(n, W, 3)  # the seed frame repeated, as at a clip's start
    return t(audio), history, t(motion[:, W:])


def train_and_evaluate(windows: int, steps: int, seed: int = 0) -> dict:
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    model = CoarseModel(RealmConfig(audio_dim=AUDIO_DIM, expression_dim=2, pose_dim=1, dropout=0.0))
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=1e-4)
    for _ in range(steps):
        audio, history, target = toy_batch(rng, 32, windows)
        pred = model(audio, history)[0]
        loss = (pred.reshape(32, -1, 3) - target).abs().sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    with torch.no_grad():
        audio, history, target = toy_batch(rng, 256, windows)
        pred = model(audio, history)[0].reshape(256, -1, 3)[..., 2].numpy()
    truth = target[..., 2].numpy()
    per_window = [float(np.corrcoef(pred[:, k * W:(k + 1) * W].ravel(), truth[:, k * W:(k + 1) * W].ravel())[0, 1])
                  for k in range(windows)]
    return {"windows": windows, "steps": steps,
            "pose_correlation": float(np.corrcoef(pred.ravel(), truth.ravel())[0, 1]),
            "pose_correlation_per_window": per_window,
            "l1_pose": float(np.abs(pred - truth).mean()), "l1_pose_of_zero": float(np.abs(truth).mean())}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--windows", type=int, nargs="+", default=[1, 4])
    parser.add_argument("--out", default=str(ROOT / "experiments" / "results" / "reaction_toy.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    results = [train_and_evaluate(k, args.steps) for k in args.windows]
    with atomic_path(args.out) as tmp:
        Path(tmp).write_text(json.dumps(results, indent=2))
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
