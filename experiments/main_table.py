"""Main table (the paper's tables 1-2): every method on the test and ood splits, mean ± std over training seeds."""

from __future__ import annotations

import common

from realm_sim import evaluation

METHODS = ("mean_listener", "nearest_neighbour", "speaker_mirror", "sequence_regressor", "realm")
LABELS = {"mean_listener": "mean listener (ours)", "nearest_neighbour": "NN audio retrieval (ours)",
          "speaker_mirror": "speaker mirror (ours)", "sequence_regressor": "GRU regressor (ours)",
          "realm": "REALM (this project's implementation)"}
DETERMINISTIC = {"mean_listener", "nearest_neighbour", "speaker_mirror"}  # fit has no randomness: one seed
SPLITS = ("test", "ood")
# The paper's ViCo table (its own methods, its data), shown beside ours for reference only.
PAPER_VICO = {
    "REALM (paper, ViCo)": {"test": [11.58, 6.52, 0.56, 1.01, 1.93, 0.050, 3.91, 0.09, 0.009, 0.014, 0.133, 0.045],
                            "ood": [13.76, 5.02, 1.47, 0.52, 2.79, 0.030, 4.67, 0.15, 0.050, 0.005, 0.145, 0.051]},
    "ListenFormer (paper, ViCo)": {"test": [11.92, 7.04, 0.57, 1.09, 2.04, 0.064, 8.71, 0.75, 0.032, 0.017, 0.142,
                                            0.043],
                                   "ood": [17.72, 5.93, 2.69, 0.66, 4.40, 0.048, 6.16, 0.63, 0.059, 0.009, 0.133,
                                           0.047]},
    "GT var (paper, ViCo)": {"test": [None] * 10 + [0.144, 0.047], "ood": [None] * 10 + [0.148, 0.053]},
}


def checkpoints(work, train, scale, method):
    """[(seed, checkpoint)] of one method: REALM and the regressor over every seed, the rest once."""
    seeds = scale.seeds[:1] if method in DETERMINISTIC else scale.seeds
    if method == "realm":
        return [(s, common.realm_checkpoint(work, train, scale, s)) for s in seeds]
    return [(s, common.baseline_checkpoint(work, train, scale, method, s)) for s in seeds]


def jobs(work, train, scale) -> list[tuple]:
    """The models this table trains (common.train's jobs): REALM and the GRU regressor, every seed."""
    return [(common.realm_checkpoint, (work, train, scale, s), {}) for s in scale.seeds] + \
        [(common.baseline_checkpoint, (work, train, scale, "sequence_regressor", s), {}) for s in scale.seeds]


def run_method(work, train, data, scale, method) -> dict:
    """Per split: the per-seed reports and their mean / std."""
    out = {}
    ckpts = checkpoints(work, train, scale, method)
    for split in SPLITS:
        reports = [common.evaluate(data, split, common.predictions(work, data, split, ckpt, seed))
                   for seed, ckpt in ckpts]
        mean, std = common.mean_std(reports)
        out[split] = {"seeds": [s for s, _ in ckpts], "mean": mean, "std": std, "reports": reports,
                      "reactions": [common.reaction_summary(r) for r in reports]}
    return out


def main() -> None:
    run = common.start(__doc__)
    args, scale, results, timer, train, data = run.args, run.scale, run.results, run.timer, run.train, run.data
    common.train(jobs(args.work, train, scale), args.workers)
    methods = {m: run_method(args.work, train, data, scale, m) for m in METHODS}
    rows = []
    for split in SPLITS:
        for m in METHODS:
            r = methods[m][split]
            seeds = len(r["seeds"])
            cells = evaluation.table_rows(r["mean"], r["std"] if seeds > 1 else None)
            rows.append(([LABELS[m], split, str(seeds)], cells))
        rows.append((["ground truth", split, "–"], evaluation.table_rows(methods["realm"][split]["mean"], gt_var=True)))
    reaction_lines = ["| method | split | seed | " + " | ".join(common.REACTION_HEADERS) + " |",
                      "|---|---|---|" + "---|" * len(common.REACTION_HEADERS)]
    for split in SPLITS:
        for m in METHODS:
            r = methods[m][split]
            for seed, summary in zip(r["seeds"], r["reactions"]):
                reaction_lines.append(f"| {LABELS[m]} | {split} | {seed} | "
                                      + " | ".join(common.reaction_cells(summary)) + " |")
    body = ["## This project, speech benchmark (mean ± std over training seeds)", "",
            evaluation.markdown_table(rows, ["method", "split", "seeds"]), "", evaluation.SCALE_NOTE,
            "Deterministic fits (mean listener, NN retrieval, speaker mirror) are run once; std is shown "
            "where more than one seed ran.", "",
            "## Does each cell's model react?", "", *reaction_lines, "", common.REACTION_NOTE,
            "The mean listener and the speaker mirror cannot react by construction; NN retrieval is not learnt.", "",
            "## The paper's numbers (ViCo, their data and models) — for reference, not comparable", ""]
    paper_rows = [([name, split, "–"], ["–" if v is None else f"{v:g}" for v in values[split]])
                  for name, values in PAPER_VICO.items() for split in SPLITS]
    body.append(evaluation.markdown_table(paper_rows, ["method", "split", "seeds"]))
    common.write_results(results, "main_table", "Main table: every method on test and ood", scale, timer.seconds,
                         "\n".join(body), {"train_data": str(train), "data": str(data), "methods": methods,
                                           "labels": LABELS, "paper_vico": PAPER_VICO})


if __name__ == "__main__":
    main()
