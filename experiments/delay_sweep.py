"""Delay sensitivity: REALM with τ ∈ {0, 4, 8, 12} frames on benchmarks whose true reaction lag is 4, 8 and 12.

Does the best τ follow the data's lag? Each (lag, τ, seed) is one model trained on that lag's training
benchmark, stage I only (refinement off: τ acts in the coarse pathway, and the pose never passes
through the refinement), scored on the test split of that lag's evaluation benchmark from the neutral
face. Decided before running: the best τ has the smallest onset error of the cue-locked response
(DECIDED_BY), with L1 on the reacting channels breaking ties; only models that react take part. Every
lag runs seed 0; a lag whose result is close (CLOSE_FRAMES) runs the other seeds too.
"""

from __future__ import annotations

import common
import numpy as np

from realm_sim import evaluation
from realm_sim.data import synth

TAUS = (0, 4, 8, 12)
LAGS = (4, 8, 12)
SPLIT = "test"
CLOSE_FRAMES = 1.0  # a best τ whose onset error leads the runner-up's by less than this is close: more seeds
DECIDED_BY = ("onset error: the mean over nod, brow raise and smile of |predicted − true onset lag| (frames) of the "
              "cue-locked response (`reaction_response`'s onset lags); ties broken by L1 on the reacting channels "
              "(the blendshapes a brow raise or a smile moves, and head pitch in rad)")
PAPER = {0: "11.88 / 6.96 | 0.61 / 1.43 | 0.019 / 0.029", 4: "11.71 / 6.85 | 0.58 / 1.31 | 0.018 / 0.029",
         8: "11.58 / 6.52 | 0.56 / 1.01 | 0.009 / 0.014", 12: "11.76 / 6.82 | 0.57 / 1.36 | 0.020 / 0.045"}


def sweep_checkpoint(work, scale, lag: int, tau: int, seed: int):
    """REALM with τ = `tau`, stage I only, trained on the benchmark whose true lag is `lag` frames."""
    return common.realm_checkpoint(work, common.benchmark(work, scale, lag_frames=lag), scale, seed,
                                   delay_frames=tau, refinement=False)


def jobs(work, scale, seeds) -> list[tuple]:
    """The sweep's models for `seeds` (common.train's jobs): every lag and τ."""
    return [(sweep_checkpoint, (work, scale, lag, tau, seed), {}) for seed in seeds for lag in LAGS for tau in TAUS]


def onset_error(report: dict) -> float | None:
    """Mean |predicted − true onset lag| (frames) over the reactions whose onsets both exist."""
    rr = report.get("reaction_response") or {}
    errors = [abs(r["pred_onset_lag_frames"] - r["gt_onset_lag_frames"]) for r in (rr.get(k) for k in common.REACTIONS)
              if r and r.get("pred_onset_lag_frames") is not None and r.get("gt_onset_lag_frames") is not None]
    return float(np.mean(errors)) if errors else None


def reacting_l1(paired: evaluation.PairedSet) -> float:
    """L1 between prediction and truth on the reacting channels (brow and smile blendshapes, head pitch)."""
    columns = [paired.gt[0].names.index(n) for n in synth.REACTING_BLENDSHAPES]
    diffs = [np.abs(p.expression[:, columns] - g.expression[:, columns]) for p, g in zip(paired.pred, paired.gt)]
    diffs += [np.abs(p.pose[:, :1] - g.pose[:, :1]) for p, g in zip(paired.pred, paired.gt)]
    return float(np.mean(np.concatenate([d.ravel() for d in diffs])))


def run_cell(work, scale, data, lag: int, tau: int, seed: int) -> dict:
    ckpt = sweep_checkpoint(work, scale, lag, tau, seed)
    paired = evaluation.pair_dataset(data, SPLIT, common.predictions(work, data, SPLIT, ckpt, seed))
    report = evaluation.evaluate(paired)
    return {"metrics": report["metrics"], **common.reaction_summary(report), "onset_error_frames": onset_error(report),
            "reacting_l1": reacting_l1(paired)}


def best_tau(by_tau: dict, seed: int) -> int | None:
    """The τ whose seed-`seed` model has the smallest (onset error, reacting L1) among the models that react."""
    ranked = [(c["onset_error_frames"], c["reacting_l1"], int(t)) for t, c in
              ((t, cells["seeds"][str(seed)]) for t, cells in by_tau.items())
              if c["reacts"] and c["onset_error_frames"] is not None]
    return min(ranked)[2] if ranked else None


def is_close(by_tau: dict, seed: int) -> bool:
    """Whether the seed's best τ leads the runner-up by less than CLOSE_FRAMES of onset error (or fewer than two
    of its models react): the lag then needs more seeds."""
    errors = sorted(c["onset_error_frames"] for c in (cells["seeds"][str(seed)] for cells in by_tau.values())
                    if c["reacts"] and c["onset_error_frames"] is not None)
    return len(errors) < 2 or errors[1] - errors[0] < CLOSE_FRAMES


def verdict(sweep: dict, best: dict, close: list[int]) -> str:
    """One sentence: the best τ per true lag and seed, the best over the seeds with its onset error's seed spread
    (a close lag scored with one seed says so), and whether the best τ follows the true lag."""
    parts, hits, claims = [], 0, 0
    for lag in LAGS:
        taus = best[str(lag)]
        text = f"lag {lag} → τ " + " / ".join("none reacts" if t is None else str(t) for t in taus.values())
        text += f" (seed{'s' if len(taus) > 1 else ''} {' / '.join(taus)}"
        if len(taus) > 1:
            tau = best_overall(sweep[str(lag)], taus)
            errors = [e for e in (sweep[str(lag)][str(tau)]["seeds"][s]["onset_error_frames"] for s in taus)
                      if e is not None]
            if errors:
                text += f"; over the seeds τ {tau}, onset error {np.mean(errors):.2f} ± {np.std(errors):.2f} frames"
        elif lag in close:
            text += "; close, and scored with one seed only"
        parts.append(text + ")")
        claims += sum(t is not None for t in taus.values())
        hits += sum(t == lag for t in taus.values())
    follows = "follows" if claims and hits == claims else "does not follow"
    return (f"Best τ by onset error: {'; '.join(parts)}. The best τ {follows} the true lag: it equals it in {hits} "
            f"of the {claims} (lag, seed) pairs whose models react.")


def best_overall(by_tau: dict, seeds) -> int:
    """The τ with the smallest onset error averaged over `seeds` (reacting models only; ties by reacting L1)."""
    def score(t):
        cells = [by_tau[t]["seeds"][s] for s in seeds]
        ok = [c for c in cells if c["reacts"] and c["onset_error_frames"] is not None]
        return (len(ok) < len(cells), np.mean([c["onset_error_frames"] for c in ok]) if ok else np.inf,
                np.mean([c["reacting_l1"] for c in cells]))
    return int(min(by_tau, key=score))


def plot(sweep: dict, path) -> None:
    plt = common.pyplot()

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.4))
    for ax, (key, label) in zip(axes, [("onset_error_frames", "onset error (frames)"),
                                       ("reacting_l1", "L1, reacting channels")]):
        for lag in LAGS:
            values = [[c[key] for c in sweep[str(lag)][str(t)]["seeds"].values()] for t in TAUS]
            mean = [np.mean([v for v in vs if v is not None]) if any(v is not None for v in vs) else np.nan
                    for vs in values]
            spread = [np.std([v for v in vs if v is not None]) if any(v is not None for v in vs) else np.nan
                      for vs in values]
            ax.errorbar(TAUS, mean, yerr=spread, marker="o", capsize=3, label=f"true lag {lag}")
            ax.axvline(lag, color=ax.lines[-1].get_color(), alpha=0.25, linestyle="--")
        ax.set_xlabel("τ (frames)")
        ax.set_title(f"{label}, mean ± std over seeds")
        ax.set_xticks(TAUS)
    axes[0].legend(fontsize=8)
    common.save_figure(fig, path)


def main() -> None:
    args = common.parser(__doc__).parse_args()
    scale, results = common.setup(args)
    timer = common.Timer()
    first, *more = scale.seeds
    data = {lag: common.benchmark(args.work, scale, lag_frames=lag, evaluation_set=True) for lag in LAGS}
    common.train(jobs(args.work, scale, [first]), args.workers)
    sweep = {str(lag): {str(tau): {"seeds": {str(first): run_cell(args.work, scale, data[lag], lag, tau, first)}}
                        for tau in TAUS} for lag in LAGS}
    close = [lag for lag in LAGS if is_close(sweep[str(lag)], first)]
    common.train([job for job in jobs(args.work, scale, more) if job[1][2] in close], args.workers)
    best = {}
    for lag in LAGS:
        for tau in TAUS:
            cells = sweep[str(lag)][str(tau)]["seeds"]
            cells.update({str(s): run_cell(args.work, scale, data[lag], lag, tau, s) for s in more if lag in close})
            sweep[str(lag)][str(tau)].update(zip(("metrics", "std"), common.mean_std(list(cells.values()))))
        best[str(lag)] = {s: best_tau(sweep[str(lag)], int(s)) for s in sweep[str(lag)][str(TAUS[0])]["seeds"]}
    lines = ["| true lag | τ (frames) | seed | onset error (frames) | L1 reacting ×100 | L1 ×100 (exp / pose) | "
             + " | ".join(common.REACTION_HEADERS) + " |", "|---|---|---|---|---|---|" + "---|" * 4]
    for lag in LAGS:
        for tau in TAUS:
            for s, c in sweep[str(lag)][str(tau)]["seeds"].items():
                m = c["metrics"]
                lines.append(f"| {lag} | {tau} | {s} | {common.fmt(c['onset_error_frames'], 2)} | "
                             f"{common.fmt(100 * c['reacting_l1'], 3)} | "
                             f"{evaluation.cell(m['expression']['l1'], 'l1', 'expression')} / "
                             f"{evaluation.cell(m['pose']['l1'], 'l1', 'pose')} | "
                             + " | ".join(common.reaction_cells(c)) + " |")
    sentence = verdict(sweep, best, close)
    figure = results / "delay_sweep.png"
    plot(sweep, figure)
    paper = ["| τ | L1 (exp / pose) | FD (exp / pose) | rPCC (exp / pose) |", "|---|---|---|---|"]
    paper += [f"| {t} | " + " | ".join(PAPER[t].split(" | ")) + " |" for t in TAUS]
    body = [f"## This project: {SPLIT} split of the speech benchmarks with true lag 4, 8, 12 frames (stage I)", "",
            f"Decides the best τ (stated before running): {DECIDED_BY}. Seed {first} for every lag; "
            + (f"seed{'s' if len(more) > 1 else ''} {', '.join(map(str, more))} too" if more else
               "no other seed was run (`--seeds`)")
            + f" for a lag whose best τ leads the runner-up by under {CLOSE_FRAMES:g} frame of onset error "
            f"(such close lags here: {', '.join(map(str, close)) or 'none'}).", "", f"**{sentence}**", "",
            *lines, "", common.REACTION_NOTE, "", f"Figure: `{figure.name}` (dashed lines: the true lag).", "",
            "## The paper (ViCo, lag unknown) — for reference, not comparable", "", *paper]
    common.write_results(results, "delay_sweep", "Delay sensitivity: τ against the data's true lag", scale,
                         timer.seconds, "\n".join(body), {"taus": TAUS, "lags": LAGS, "split": SPLIT,
                                                          "seeds": [first, *more], "decided_by": DECIDED_BY,
                                                          "close_frames": CLOSE_FRAMES, "close_lags": close,
                                                          "sweep": sweep,
                                                          "best_tau": best, "verdict": sentence})


if __name__ == "__main__":
    main()
