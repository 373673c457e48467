"""Can a deterministic regressor react on the speech benchmark? Ceilings on the GRU regressor's cue-locked response.

The main table's GRU regressor does not react. This bounds why, on the test and ood splits of the evaluation
benchmark, every clip from the neutral face:
- the conditional mean and the per-frame median of fresh draws for the same cues
  (`appropriate.draw_listeners`), of each clip's own listener (100 draws) and of every listener of the
  benchmark (8 draws each): what an MSE and an L1 regressor could reach if they knew the cues, with and
  without knowing the listener;
- the GRU regressor at the main table's settings (as long a training as a REALM model's), with L1 and with
  MSE, on the audio alone and on the audio plus the true cue onsets as input channels (a perfect cue
  detector: per cue type, a trace that jumps to 1 at the cue and decays with CUE_DECAY_FRAMES), scored on
  test and ood and on its own training clips.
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
FITTED = "train"  # the regressors are also scored on the clips they were trained on
CUE_TYPES = tuple(sorted({t for types in synth.CUES_OF_REACTION.values() for t in types}))
CUE_DECAY_FRAMES = 6.0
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


def regressors(work, train, data, scale) -> dict:
    """Per (loss, input) GRU regressor at the main table's settings, seed 0 (cached; MSE on the audio is the
    main table's own model): its reaction response per split from the neutral face, and on its training clips."""
    from policies.baselines import SequenceRegressor, make_baseline

    out = {}
    for loss in ("l1", "mse"):
        for cues in (False, True):
            name = f"GRU regressor, {loss.upper()}, audio" + (" + true cues" if cues else "")
            config = {**scale.regressor, "loss": loss}
            path = common.model_path(work, "sequence_regressor", str(train), config, 0, *(("true cues",) * cues))
            train_set, evaluation_set = CueDataset(train, cues), CueDataset(data, cues)
            path = common.cached_fit(path, name, lambda: make_baseline("sequence_regressor", **config).fit(
                train_set, seed=0))
            policy = SequenceRegressor.load(path)
            out[name] = {}
            for split, dataset in [(s, evaluation_set) for s in SPLITS] + [(FITTED, train_set)]:
                clips = dataset.clips(split)
                pred = [policy.generate(c.speaker_features, c.listener_motion.fps) for c in clips]
                out[name][split] = response(clips, pred)
            print(f"  {name}: " + ", ".join(f"{s} {r['cells']}" for s, r in out[name].items()), flush=True)
    return out


def main() -> None:
    run = common.start(__doc__)
    scale, train, data = run.scale, run.train, run.data
    draws, population_draws = (4, 1) if run.args.quick else (100, 8)
    rows = {**draw_oracles(data, draws, population_draws), **regressors(run.args.work, train, data, scale)}
    lines = ["| predictor | split | " + " | ".join(common.REACTION_HEADERS) + " |",
             "|---|---|" + "---|" * len(common.REACTION_HEADERS)]
    lines += [f"| {name} | {split} | " + " | ".join(row[split]["cells"]) + " |"
              for name, row in rows.items() for split in row]
    body = [f"## Cue-locked response of deterministic predictors ({draws} draws of the clip's listener, "
            f"{population_draws} of each listener of the benchmark; GRU: the main table's settings, seed 0, "
            f"also scored on its {FITTED} split)", "", *lines, "", common.REACTION_NOTE]
    common.write_results(run.results, "regressor_ceiling", "Can a deterministic regressor react?", scale,
                         run.timer.seconds, "\n".join(body),
                         {"train_data": str(train), "data": str(data), "draws": draws,
                          "population_draws": population_draws, "cue_types": CUE_TYPES,
                          "cue_decay_frames": CUE_DECAY_FRAMES, "regressor": scale.regressor,
                          "rows": {n: {s: {k: v for k, v in r.items() if k != "cells"} for s, r in row.items()}
                                   for n, row in rows.items()}})


if __name__ == "__main__":
    main()
