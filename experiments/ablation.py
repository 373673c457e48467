"""Ablation table: the 8 combinations of gated fusion (GF), refinement (RM) and shifted attention (SA), test split,
and the event sampler's choices switched off one at a time.

RM on and off share one trained model (RM off = that model's stage-I coarse output), as the paper's
pose columns imply; so 4 trainings per seed, and one per switch. Mean ± std over training seeds.
"""

from __future__ import annotations

import itertools

import common

from realm_sim import evaluation

SPLIT = "test"
PAPER_ROWS = {  # the paper's table (ViCo D_test), GF RM SA -> its 12 cells, for reference only
    (0, 0, 0): [12.20, 6.69, 0.64, 1.19, 2.27, 0.060, 12.51, 0.10, 0.014, 0.026, 0.132, 0.042],
    (1, 0, 0): [12.04, 6.78, 0.63, 1.03, 2.28, 0.060, 12.50, 0.10, 0.019, 0.016, 0.132, 0.043],
    (0, 1, 0): [12.25, 6.69, 0.62, 1.19, 2.18, 0.060, 4.11, 0.10, 0.012, 0.026, 0.131, 0.042],
    (0, 0, 1): [11.98, 6.52, 0.68, 1.32, 2.19, 0.060, 12.53, 0.10, 0.012, 0.018, 0.131, 0.041],
    (0, 1, 1): [12.31, 6.52, 0.60, 1.32, 2.09, 0.060, 4.10, 0.10, 0.011, 0.018, 0.130, 0.041],
    (1, 1, 0): [12.09, 6.78, 0.67, 1.03, 2.16, 0.060, 4.13, 0.10, 0.023, 0.016, 0.132, 0.043],
    (1, 0, 1): [11.85, 6.52, 0.59, 1.01, 2.22, 0.050, 12.49, 0.09, 0.015, 0.014, 0.131, 0.045],
    (1, 1, 1): [11.58, 6.52, 0.56, 1.01, 1.93, 0.050, 3.91, 0.09, 0.009, 0.014, 0.133, 0.045],
}


# The choices beyond the paper that make the listener react (docs/realm.md), each switched off alone with
# GF, RM and SA on: nods drawn by the event sampler's hazards, and the event sampler itself (blinks,
# gaze shifts and nods then come from the decoder's regression alone).
EVENT_SWITCHES = {"no reaction events": {"reaction_events": False}, "no event sampler": {"event_sampler": False}}


def combination_checkpoint(work, data, scale, seed, gf: bool, rm: bool, sa: bool):
    full = common.realm_checkpoint(work, data, scale, seed, **switches(gf, sa))
    return full if rm else common.coarse_checkpoint(full)


def jobs(work, train, scale) -> list[tuple]:
    """The models this table trains (common.train's jobs): GF x SA and each switch, every seed."""
    overrides = [switches(gf, sa) for gf, sa in itertools.product((True, False), repeat=2)]
    return [(common.realm_checkpoint, (work, train, scale, seed), o)
            for seed in scale.seeds for o in overrides + list(EVENT_SWITCHES.values())]


def cell(work, data, ckpts, seeds) -> dict:
    """One ablation cell: each seed's report on the split, their mean and std, and whether each reacts."""
    reports = [common.evaluate(data, SPLIT, common.predictions(work, data, SPLIT, ckpt, seed))
               for ckpt, seed in zip(ckpts, seeds)]
    mean, std = common.mean_std(reports)
    return {"mean": mean, "std": std, "reports": reports, "reactions": [common.reaction_summary(r) for r in reports]}


def switches(gf: bool, sa: bool) -> dict:
    """RealmConfig overrides; the defaults (both on) pass none, so the full model is the main table's."""
    out = {}
    if not gf:
        out["gated_fusion"] = False
    if not sa:
        out["shifted_attention"] = False
    return out


def main() -> None:
    run = common.start(__doc__)
    args, scale, results, timer, train, data = run.args, run.scale, run.results, run.timer, run.train, run.data
    common.train(jobs(args.work, train, scale), args.workers)
    combos = {}
    for gf, rm, sa in itertools.product((False, True), repeat=3):
        ckpts = [combination_checkpoint(args.work, train, scale, seed, gf, rm, sa) for seed in scale.seeds]
        combos[f"GF={int(gf)} RM={int(rm)} SA={int(sa)}"] = {"gf": gf, "rm": rm, "sa": sa,
                                                            **cell(args.work, data, ckpts, scale.seeds)}
    switched = {name: cell(args.work, data, [common.realm_checkpoint(args.work, train, scale, seed, **overrides)
                                             for seed in scale.seeds], scale.seeds)
                for name, overrides in EVENT_SWITCHES.items()}
    order = sorted(combos.values(), key=lambda c: (c["gf"] + c["rm"] + c["sa"], c["gf"], c["rm"]))
    mark = lambda b: "✓" if b else "✗"  # noqa: E731
    rows = [([mark(c["gf"]), mark(c["rm"]), mark(c["sa"])], evaluation.table_rows(c["mean"], c["std"]))
            for c in order]
    rows += [([name, "✓", "✓"], evaluation.table_rows(c["mean"], c["std"])) for name, c in switched.items()]
    rows.append((["GT", "", ""], evaluation.table_rows(order[0]["mean"], gt_var=True)))
    reaction_lines = ["| GF | RM | SA | seed | " + " | ".join(common.REACTION_HEADERS) + " |",
                      "|---|---|---|---|" + "---|" * len(common.REACTION_HEADERS)]
    for label, c in [((mark(c["gf"]), mark(c["rm"]), mark(c["sa"])), c) for c in order] + \
            [((name, "✓", "✓"), c) for name, c in switched.items()]:
        for seed, summary in zip(scale.seeds, c["reactions"]):
            cells = common.reaction_cells(summary)
            reaction_lines.append(f"| {' | '.join(label)} | {seed} | " + " | ".join(cells) + " |")
    paper = [([mark(g), mark(r), mark(s)], [f"{v:g}" for v in PAPER_ROWS[(g, r, s)]])
             for (g, r, s) in sorted(PAPER_ROWS, key=lambda k: (sum(k), k[0], k[1]))]
    body = [f"## This project, synthetic benchmark, {SPLIT} split (mean ± std over {len(scale.seeds)} seeds)", "",
            evaluation.markdown_table(rows, ["GF", "RM", "SA"]), "", evaluation.SCALE_NOTE,
            "RM off is the stage-I coarse output of the same trained model as RM on (pose columns are "
            "therefore identical between the two). Rows named by a switch have GF, RM and SA on and that one "
            "choice off: " + "; ".join(f"{k}: `{v}`" for k, v in EVENT_SWITCHES.items()) + ".", "",
            "## Does each cell's model react?", "", *reaction_lines, "", common.REACTION_NOTE, "",
            "## The paper's ablation (ViCo D_test) — for reference, not comparable", "",
            evaluation.markdown_table(paper, ["GF", "RM", "SA"])]
    common.write_results(results, "ablation", "Ablation: gated fusion × refinement × shifted attention", scale,
                         timer.seconds, "\n".join(body),
                         {"train_data": str(train), "data": str(data), "split": SPLIT, "combinations": combos,
                          "switches": {k: {"overrides": EVENT_SWITCHES[k], **c} for k, c in switched.items()}})


if __name__ == "__main__":
    main()
