"""Diagnostic: which part of REALM's coarse pathway learns the synthetic benchmark's cue-locked reactions?

Usage:
    python experiments/reaction_learning.py [--data DIR] [--steps 400] [--variants realm encoder context mlp]
        [--alibi-slopes M1 M2 M3 M4] [--reconstruction l1|mse] [--reconstruction-weight 1] [--out FILE]

Every variant is trained with stage I's loss (L1 + velocity + boundary, data units; with --reconstruction mse
the squared error in place of L1; dropout off) on single windows of the benchmark's training clips,
teacher-forced: the history is the ground truth's previous window, or its last frame repeated (half each, as
at a clip's start). Half of each batch is drawn from the windows
whose audio can time a reaction (its cue in the window's first half, its onset in the second: the fusion's
prior centres output frame i on speaker frame i - 8). Evaluated on the test split's windows that hold a
reaction's cue and its onset p: the rise of the reacting channel from frame p - 1 to p + 5, predicted and
true (browInnerUp for brow raises, mouthSmileLeft for smiles, the head pitch dip for nods).

Variants (output frame i of a window):
  realm    the coarse pathway: speaker encoder, fusion with its gate, reaction decoder
  encoder  a linear head on the speaker encoding E_A of frame i - 8
  context  a linear head on the fused context C_i
  mlp      an MLP on the speaker features of frames i - 12 .. i - 5 (zero before the window)
and, with the fusion's context C replaced by `PriorFusion`'s (attention weights from the shifted-ALiBi
prior alone, no content term q.k, and no residual from the history queries: C_i is then a learned map of
speaker evidence only, as Eq. 3's c_t = sum_j pi_tj a_j):
  prior          a linear head on that C_i
  prior_memory   a linear head on the gated memory Z_i = [(1 - g) E_H ; g C_i]
  prior_ungated  a linear head on [E_H ; C_i] (no gate)
  realm_prior    the coarse pathway with that fusion (gate and reaction decoder as in realm)
Writes experiments/results/reaction_learning.json (or --out).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from policies.realm.model import (  # noqa: E402
    PAPER_CODE_CHOICES,
    CoarseModel,
    ReactiveFusion,
    RealmConfig,
)
from policies.realm.train import (  # noqa: E402
    clip_arrays,
    coarse_losses,
    fit_normalization,
    split_clips,
    squared_error,
)
from realm_sim import constants  # noqa: E402
from realm_sim.atomic import atomic_path  # noqa: E402
from realm_sim.data import synth
from realm_sim.data.datasets import open_dataset  # noqa: E402

W, LAG, STRIDE = 16, 8, 4
D_X = len(constants.ARKIT_BLENDSHAPES)
CHANNEL = {kind: (column + (D_X if block == "pose" else 0), sign)  # column of the motion matrix, sign
           for kind, (block, column, sign) in synth.REACTION_CHANNELS.items()}


def reactions(clip) -> list[tuple[int, int, str]]:
    """(onset frame, cue frame, type) of each reaction in the clip's ground truth."""
    return [(r["frame"], clip.truth["cues"][r["cue"]]["frame"], r["type"]) for r in clip.truth["reactions"]]


def training_windows(clips):
    """Audio N x W x F, motion N x 2W x d_m (history, target) and the indices of the timeable windows."""
    audio, motion, timeable = [], [], []
    for clip in clips:
        a, m, _ = clip_arrays(clip)
        onsets = reactions(clip)
        for s in range(0, len(m) - 2 * W + 1, STRIDE):
            t0 = s + W
            if any(t0 + LAG <= f < t0 + W and t0 <= c < t0 + LAG for f, c, _ in onsets):
                timeable.append(len(audio))
            audio.append(a[t0:t0 + W])
            motion.append(m[s:s + 2 * W])
    return torch.from_numpy(np.stack(audio)), torch.from_numpy(np.stack(motion)), torch.tensor(timeable)


def test_windows(clips):
    """The windows that hold a reaction's cue and its onset p (1 <= p <= 12): (type, p), audio, history, truth."""
    cases, audio, history, truth = [], [], [], []
    for clip in clips:
        a, m, _ = clip_arrays(clip)
        for f, c, kind in reactions(clip):
            k, p = c // W, f - (c // W) * W
            if k >= 1 and 1 <= p <= 12 and (k + 1) * W <= len(m):
                cases.append((kind, p))
                audio.append(a[k * W:(k + 1) * W])
                history.append(m[(k - 1) * W:k * W])
                truth.append(m[k * W:(k + 1) * W])
    return cases, *(torch.from_numpy(np.stack(x)) for x in (audio, history, truth))


class PriorFusion(ReactiveFusion):
    """The fusion with C_i = LN3(c + FF(c)), c = LN2(out(sum_j pi_ij v_j)), pi_ij = softmax_j of the shifted-ALiBi
    bias alone: the layer's value, output, norm and feed-forward weights, no query-key term, no history residual."""

    def context(self, history: torch.Tensor, speaker: torch.Tensor) -> torch.Tensor:
        layer, (b, w, d) = self.layer, history.shape
        attention = layer.cross_attention
        values = attention.kv(speaker).chunk(2, dim=-1)[1].view(b, speaker.shape[1], self.heads, -1).transpose(1, 2)
        weights = self.bias[:, :w, :speaker.shape[1]].softmax(-1)  # heads x W x W
        c = layer.norm2(attention.out((weights @ values).transpose(1, 2).reshape(b, w, d)))
        return layer.norm3(c + layer.ff(c))


MEMORY_HEADS = ("prior_memory", "prior_ungated")  # heads on the 2D-wide memory rather than on D features


class Variant(nn.Module):
    """One variant's network: normalised audio B x W x F and history B x W x d_m -> motion B x W x d_m."""

    def __init__(self, name: str, cfg: RealmConfig):
        super().__init__()
        if name == "prior_ungated":
            cfg = replace(cfg, gated_fusion=False)
        self.name, self.coarse = name, CoarseModel(cfg)
        if name.startswith("prior") or name == "realm_prior":
            self.coarse.fusion = PriorFusion(cfg)
        if name == "mlp":
            self.mlp = nn.Sequential(nn.Linear(8 * cfg.audio_dim, 256), nn.GELU(), nn.Linear(256, 256), nn.GELU())
        if not name.startswith("realm"):
            width = 256 if name == "mlp" else (2 if name in MEMORY_HEADS else 1) * cfg.width
            self.head = nn.Linear(width, cfg.motion_dim)
            nn.init.zeros_(self.head.weight)
            nn.init.zeros_(self.head.bias)

    def forward(self, audio: torch.Tensor, history: torch.Tensor) -> torch.Tensor:
        last = history[:, -1:]
        if self.name.startswith("realm"):
            return self.coarse.step(self.coarse.speaker(audio), history)[0]
        if self.name in MEMORY_HEADS:
            fused = self.coarse.fusion(self.coarse.encode_history(history), self.coarse.speaker(audio))[0]
            return last + self.head(fused)
        if self.name == "mlp":
            padded = torch.cat([audio.new_zeros(audio.shape[0], 12, audio.shape[2]), audio], 1)
            frames = torch.stack([padded[:, i:i + 8].flatten(1) for i in range(W)], 1)
            return last + self.head(self.mlp(frames))
        speaker = self.coarse.speaker(audio)
        if self.name == "encoder":
            shifted = torch.cat([speaker.new_zeros(speaker.shape[0], LAG, speaker.shape[2]), speaker[:, :W - LAG]], 1)
            return last + self.head(shifted)
        return last + self.head(self.coarse.fusion.context(self.coarse.encode_history(history), speaker))


def run(name: str, data, steps: int, batch: int = 64, seed: int = 0, alibi_slopes: tuple | None = None,
        reconstruction: str = "l1", reconstruction_weight: float = 1.0) -> dict:
    """Train one variant and measure its rises; `reconstruction` "mse" replaces stage I's L1 term by the
    squared error (summed over channels, data units), weighted by `reconstruction_weight`."""
    train, norm, (audio, motion, timeable), (cases, t_audio, t_history, t_truth) = data
    torch.manual_seed(seed)
    cfg = RealmConfig(audio_dim=audio.shape[2], expression_dim=52, pose_dim=3, dropout=0.0,
                      **PAPER_CODE_CHOICES)  # single windows of in-window audio: the paper code's pathway
    net = Variant(name, cfg if alibi_slopes is None else replace(cfg, alibi_slopes=tuple(alibi_slopes)))
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3, betas=(0.9, 0.999), weight_decay=1e-4)
    rng = torch.Generator().manual_seed(seed)
    start = time.perf_counter()
    for _ in range(steps):
        idx = torch.randint(0, len(audio), (batch,), generator=rng)
        idx[:batch // 2] = timeable[torch.randint(0, len(timeable), (batch // 2,), generator=rng)]
        m = motion[idx]
        history = norm.motion(m[:, :W])
        seeded = torch.rand(batch, 1, 1, generator=rng) < 0.5
        history = torch.where(seeded, history[:, -1:].expand_as(history), history)
        pred = norm.motion_units(net(norm.audio(audio[idx]), history))
        rec, vel, bnd = coarse_losses(pred, m[:, W:], m[:, W - 1:W], norm)
        if reconstruction == "mse":
            rec = squared_error(pred, m[:, W:])
        loss = reconstruction_weight * rec + vel + 5.0 * bnd
        opt.zero_grad()
        loss.backward()
        opt.step()
    net.eval()
    with torch.no_grad():
        pred = norm.motion_units(net(norm.audio(t_audio), norm.motion(t_history))).numpy()
    rises: dict[str, list[tuple[float, float]]] = {}
    for (kind, p), out, truth in zip(cases, pred, t_truth.numpy()):
        ch, sign = CHANNEL[kind]
        e = min(W - 1, p + 5)
        rise = [sign * (x[e, ch] - x[p - 1, ch]) for x in (out, truth)]
        rises.setdefault(kind, []).append(rise)
    return {"variant": name, "alibi_slopes": list(net.coarse.cfg.alibi_slopes), "reconstruction": reconstruction,
            "reconstruction_weight": reconstruction_weight, "steps": steps,
            "seconds": round(time.perf_counter() - start, 1),
            "final_loss": loss.item(), "rise": {k: {"windows": len(v), "predicted": float(np.mean([a for a, _ in v])),
                                                    "true": float(np.mean([b for _, b in v]))}
                                                for k, v in sorted(rises.items())}}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=str(ROOT / "runs" / "default_checkpoint" / "data"),
                        help="a synthetic benchmark (made like the default checkpoint's when missing)")
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--variants", nargs="+", default=["realm", "encoder", "context", "mlp"],
                        choices=["realm", "encoder", "context", "mlp", "prior", "prior_memory", "prior_ungated",
                                 "realm_prior"])
    parser.add_argument("--alibi-slopes", nargs=4, type=float, help="m_h of the four heads (default: the model's)")
    parser.add_argument("--reconstruction", choices=["l1", "mse"], default="l1",
                        help="stage I's reconstruction term: L1 (the paper's) or the squared error")
    parser.add_argument("--reconstruction-weight", type=float, default=1.0)
    parser.add_argument("--out", default=str(ROOT / "experiments" / "results" / "reaction_learning.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    if not (Path(args.data) / "dataset.json").is_file():
        synth.generate_dataset(synth.SynthConfig(clips=48, seed=0, duration_s=(20.0, 30.0)), args.data)
    dataset = open_dataset(args.data)
    train, _ = split_clips(dataset, 0.1)
    data = (train, fit_normalization([clip_arrays(c) for c in train]), training_windows(train),
            test_windows(dataset.clips("test")))
    results = []
    for name in args.variants:
        results.append(run(name, data, args.steps, alibi_slopes=args.alibi_slopes, reconstruction=args.reconstruction,
                           reconstruction_weight=args.reconstruction_weight))
        print(json.dumps(results[-1]), flush=True)
    with atomic_path(args.out) as tmp:
        Path(tmp).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
