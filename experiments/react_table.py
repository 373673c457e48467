"""REACT metrics: every method's 10 samples per clip against the benchmark's exact appropriate set, test and ood.

A clip's appropriate set is DRAWS fresh draws of the benchmark's listener for the same speaker audio and
cues, everything random redrawn (`realm-sim dataset appropriate`). A method's samples are `generate`
with seeds 0..SAMPLES-1 from the neutral face (trained methods: their seed-0 training). The reference
row is the benchmark's own listener, drawn SAMPLES more times with another seed: it should score best,
or near it, on FRCorr and FRDist; a deterministic method scores 0 on FRDiv.
"""

from __future__ import annotations

from pathlib import Path

import common
from main_table import LABELS, METHODS, SPLITS

from realm_sim import evaluation
from realm_sim.data import appropriate

SAMPLES = 10
DRAWS = 10
LISTENER = "benchmark listener (fresh draws)"


def appropriate_set(data, split: str) -> None:
    """The split's appropriate set under the data set (drawn once, seed 0)."""
    if not (appropriate.folder_of(data, split) / appropriate.INDEX).is_file():
        common._cli(["dataset", "appropriate", "--data", str(data), "--split", split, "--draws", str(DRAWS)])


def listener_samples(work, data, split: str) -> list:
    """SAMPLES draws of the benchmark's listener with seed 1 (the appropriate set is seed 0), as sample folders."""
    out = work / "pred" / f"listener_draws_{common.cache_key(str(data), split, SAMPLES)}"
    if not (out / appropriate.INDEX).is_file():
        common._cli(["dataset", "appropriate", "--data", str(data), "--split", split, "--draws", str(SAMPLES),
                     "--seed", "1", "--as-samples", str(out), "--overwrite"])
    return [out / Path(appropriate.draw_name(d, SAMPLES)).stem for d in range(SAMPLES)]


def method_samples(work, train, data, scale, method: str, split: str) -> list:
    from main_table import checkpoints

    _, ckpt = checkpoints(work, train, scale, method)[0]
    return [common.predictions(work, data, split, ckpt, seed) for seed in range(SAMPLES)]


def score(data, split: str, samples: list) -> dict:
    paired = evaluation.pair_dataset(data, split, samples[0])
    evaluation.attach_react(paired, data, split, samples)
    return evaluation.evaluate(paired)["react"]


def main() -> None:
    run = common.start(__doc__)
    args, scale, results, timer, train, data = run.args, run.scale, run.results, run.timer, run.train, run.data
    table = {}
    for split in SPLITS:
        appropriate_set(data, split)
        table[split] = {"listener": score(data, split, listener_samples(args.work, data, split))}
        for method in METHODS:
            table[split][method] = score(data, split, method_samples(args.work, train, data, scale, method, split))
    same = [m for m in METHODS if all(table[s][m][b]["frdiv"] == 0 for s in SPLITS for b in ("expression", "pose"))]
    rows = []
    for split in SPLITS:
        rows.append(([LISTENER, split], table[split]["listener"], False))
        rows += [([LABELS[m], split], table[split][m], False) for m in METHODS]
        rows.append((["appropriate set (its own)", split], table[split]["listener"], True))
    body = [f"## This project: {SAMPLES} samples per clip against {DRAWS} appropriate reactions per clip", "",
            evaluation.react_table(rows, ["method", "split"]), "", evaluation.REACT_NOTE,
            "Methods whose samples are all the same motion (FRDiv 0 on both blocks, both splits): "
            + (", ".join(LABELS[m] for m in same) or "none") + ". Trained methods: their seed-0 model."]
    common.write_results(results, "react_table", "REACT metrics against the exact appropriate set", scale,
                         timer.seconds, "\n".join(body), {"train_data": str(train), "data": str(data),
                                                          "samples": SAMPLES, "draws": DRAWS, "react": table})


if __name__ == "__main__":
    main()
