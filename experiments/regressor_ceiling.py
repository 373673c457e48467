"""Can a deterministic regressor react on the speech benchmark? Ceilings on the GRU regressor's cue-locked response.

The main table's GRU regressor does not react. This bounds why, on the test and ood splits of the evaluation
benchmark, every clip from the neutral face:
- the conditional mean and the per-frame median of fresh draws for the same cues
  (`appropriate.draw_listeners`), of each clip's own listener (100 draws) and of every listener of the
  benchmark (8 draws each): what an MSE and an L1 regressor could reach if they knew the cues, with and
  without knowing the listener;
- the GRU regressor trained with L1 and with MSE, on the audio alone and on the audio plus the true cue
  onsets as input channels (a perfect cue detector: per cue type, a trace that jumps to 1 at the cue and
  decays with CUE_DECAY_FRAMES), with EPOCH_FACTOR times the main table's epochs so that too short a
  training is not the limit.
"""

from __future__ import annotations

import dataclasses

import common
import numpy as np

from realm_sim import evaluation
from realm_sim.data import appropriate, synth
from realm_sim.data.datasets import open_dataset
from realm_sim.motion import FaceMotion

SPLITS = ("test", "ood")
CUE_TYPES = tuple(sorted({t for types in synth.CUES_OF_REACTION.values() for t in types}))
CUE_DECAY_FRAMES = 6.0
EPOCH_FACTOR = 4
DRAW_SEED = 5  # not the appropriate set's seed (0) nor the listener samples' (1)


def with_cues(clip):
    """The clip with one channel per cue type appended to its speaker features: 1 at the cue, decaying after."""
    frames = len(clip.speaker_features)
    channels = np.zeros((frames, len(CUE_TYPES)), np.float32)
    for cue in clip.truth["cues"]:
        if cue["type"] in CUE_TYPES and int(cue["frame"]) < frames:
            start = int(cue["frame"])
            channels[start:, CUE_TYPES.index(cue["type"])] += np.exp(-np.arange(frames - start) / CUE_DECAY_FRAMES)
    return dataclasses.replace(clip, speaker_features=np.concatenate([clip.speaker_features, channels], axis=1))


class CueDataset:
    """A benchmark whose clips carry the true cue channels (the baselines read `clips(split)` and `preset`)."""

    def __init__(self, root, cues: bool):
        self.dataset, self.cues = open_dataset(root), cues
        self.preset = self.dataset.preset

    def clips(self, split: str) -> list:
        clips = self.dataset.clips(split)
        return [with_cues(c) for c in clips] if self.cues else clips


def response(clips, pred: list[FaceMotion]) -> dict:
    """Each reaction's share of the truth's cue-locked response, and whether that counts as reacting."""
    paired = evaluation.PairedSet([c.clip_id for c in clips], pred, [c.listener_motion for c in clips],
                                  truths=[c.truth for c in clips])
    summary = common.reaction_summary({"reaction_response": evaluation.reaction_response(paired)})
    return {"cells": common.reaction_cells(summary), **summary}


def draw_oracles(data, draws: int, population_draws: int) -> dict:
    """Per split, the conditional mean and per-frame median of fresh draws of each clip's listener (`draws`)
    and of every listener of the benchmark (`population_draws` each), for the clip's cues."""
    out = {}
    dataset = open_dataset(data)
    for whose, n, every in (("the listener's", draws, False), ("every listener's", population_draws, True)):
        for split in SPLITS:
            clips = dataset.clips(split)
            sets = appropriate.draw_listeners(data, split, n, seed=DRAW_SEED, every_listener=every)
            for statistic, reduce in (("mean", np.mean), ("median", np.median)):
                pred = [FaceMotion(reduce([m.expression for m in sets[c.clip_id]], axis=0),
                                   reduce([m.pose for m in sets[c.clip_id]], axis=0), c.listener_motion.fps)
                        for c in clips]
                out.setdefault(f"{statistic} of {whose} draws", {})[split] = response(clips, pred)
    return out


def regressors(train, data, scale) -> dict:
    """Per (loss, input) GRU regressor, trained here: its reaction response per split, from the neutral face."""
    from policies.baselines import make_baseline

    config = {**scale.regressor, "epochs": EPOCH_FACTOR * scale.regressor["epochs"]}
    out = {}
    for loss in ("l1", "mse"):
        for cues in (False, True):
            name = f"GRU regressor, {loss.upper()}, audio" + (" + true cues" if cues else "")
            timer = common.Timer()
            policy = make_baseline("sequence_regressor", **config, loss=loss).fit(CueDataset(train, cues), seed=0)
            common.TRAINED.append((name, timer.seconds))
            evaluation_set = CueDataset(data, cues)
            out[name] = {}
            for split in SPLITS:
                clips = evaluation_set.clips(split)
                pred = [policy.generate(c.speaker_features, c.listener_motion.fps) for c in clips]
                out[name][split] = response(clips, pred)
            print(f"  {name}: " + ", ".join(f"{s} {out[name][s]['cells']}" for s in SPLITS), flush=True)
    return out


def main() -> None:
    run = common.start(__doc__)
    scale, train, data = run.scale, run.train, run.data
    draws, population_draws = (4, 1) if run.args.quick else (100, 8)
    rows = {**draw_oracles(data, draws, population_draws), **regressors(train, data, scale)}
    lines = ["| predictor | split | " + " | ".join(common.REACTION_HEADERS) + " |",
             "|---|---|" + "---|" * len(common.REACTION_HEADERS)]
    lines += [f"| {name} | {split} | " + " | ".join(row[split]["cells"]) + " |"
              for name, row in rows.items() for split in SPLITS]
    body = [f"## Cue-locked response of deterministic predictors ({draws} draws of the clip's listener, "
            f"{population_draws} of each listener of the benchmark; GRU: "
            f"{EPOCH_FACTOR}× the main table's epochs, seed 0)", "", *lines, "", common.REACTION_NOTE]
    common.write_results(run.results, "regressor_ceiling", "Can a deterministic regressor react?", scale,
                         run.timer.seconds, "\n".join(body),
                         {"train_data": str(train), "data": str(data), "draws": draws,
                          "population_draws": population_draws, "cue_types": CUE_TYPES,
                          "cue_decay_frames": CUE_DECAY_FRAMES, "epoch_factor": EPOCH_FACTOR,
                          "rows": {n: {s: {k: v for k, v in r.items() if k != "cells"} for s, r in row.items()}
                                   for n, row in rows.items()}})


if __name__ == "__main__":
    main()
