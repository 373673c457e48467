"""Delay sensitivity: REALM with τ ∈ {0, 4, 8, 12} frames on benchmarks whose true reaction lag is 4, 8 and 12.

Does the best τ follow the data's lag? Each (lag, τ) is one model (seed 0) trained on a smaller
benchmark than the main table's, stage I only (refinement off: τ acts in the coarse pathway, and
the pose never passes through the refinement), scored on the test split.
"""

from __future__ import annotations

import common

from realm_sim import evaluation

TAUS = (0, 4, 8, 12)
LAGS = (4, 8, 12)
SPLIT = "test"
COLUMNS = [("l1", "expression"), ("l1", "pose"), ("fd", "expression"), ("fd", "pose"),
           ("rpcc", "expression"), ("rpcc", "pose")]
PAPER = {0: "11.88 / 6.96 | 0.61 / 1.43 | 0.019 / 0.029", 4: "11.71 / 6.85 | 0.58 / 1.31 | 0.018 / 0.029",
         8: "11.58 / 6.52 | 0.56 / 1.01 | 0.009 / 0.014", 12: "11.76 / 6.82 | 0.57 / 1.36 | 0.020 / 0.045"}


def sweep_checkpoint(work, scale, lag: int, tau: int, seed: int):
    """REALM with τ = `tau`, stage I only, trained on the benchmark whose true lag is `lag` frames."""
    return common.realm_checkpoint(work, common.benchmark(work, scale, lag_frames=lag), scale, seed,
                                   delay_frames=tau, refinement=False)


def pair(m: dict, metric: str) -> str:
    return f"{evaluation.cell(m['expression'][metric], metric, 'expression')} / " \
           f"{evaluation.cell(m['pose'][metric], metric, 'pose')}"


def plot(sweep: dict, path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    for ax, (metric, block, label) in zip(axes, [("l1", "pose", "L1 pose ×100"), ("l1", "expression", "L1 exp ×100"),
                                                 ("rpcc", "pose", "rPCC pose")]):
        for lag in LAGS:
            ys = [sweep[str(lag)][str(t)]["metrics"][block][metric] for t in TAUS]
            scale = 100.0 if metric == "l1" else 1.0
            ax.plot(TAUS, [y * scale for y in ys], marker="o", label=f"true lag {lag}")
            ax.axvline(lag, color=ax.lines[-1].get_color(), alpha=0.25, linestyle="--")
        ax.set_xlabel("τ (frames)")
        ax.set_title(label)
        ax.set_xticks(TAUS)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    args = common.parser(__doc__).parse_args()
    scale, results = common.setup(args)
    timer = common.Timer()
    sweep = {}
    for lag in LAGS:
        data = common.benchmark(args.work, scale, lag_frames=lag, evaluation_set=True)
        sweep[str(lag)] = {}
        for tau in TAUS:
            ckpt = sweep_checkpoint(args.work, scale, lag, tau, 0)
            report = common.evaluate(data, SPLIT, common.predictions(args.work, data, SPLIT, ckpt, 0))
            sweep[str(lag)][str(tau)] = {"data": str(data), "metrics": report["metrics"]}
    best = {lag: {f"{m}.{b}": int(min(TAUS, key=lambda t: sweep[lag][str(t)]["metrics"][b][m])) for m, b in COLUMNS}
            for lag in sweep}
    lines = ["| true lag | τ (frames) | prior centre | L1 ×100 (exp / pose) | FD (exp / pose ×100) "
             "| rPCC (exp / pose) |",
             "|---|---|---|---|---|---|"]
    for lag in LAGS:
        for tau in TAUS:
            m = sweep[str(lag)][str(tau)]["metrics"]
            lines.append(f"| {lag} | {tau} | {1000 * tau / 30:.0f} ms | {pair(m, 'l1')} | {pair(m, 'fd')} | "
                         f"{pair(m, 'rpcc')} |")
    best_lines = ["| true lag | " + " | ".join(f"best τ by {m} {b[:4]}" for m, b in COLUMNS) + " |",
                  "|---|" + "---|" * len(COLUMNS)]
    best_lines += [f"| {lag} | " + " | ".join(str(best[lag][f'{m}.{b}']) for m, b in COLUMNS) + " |" for lag in best]
    figure = results / "delay_sweep.png"
    plot(sweep, figure)
    paper = ["| τ | L1 (exp / pose) | FD (exp / pose) | rPCC (exp / pose) |", "|---|---|---|---|"]
    paper += [f"| {t} | " + " | ".join(PAPER[t].split(" | ")) + " |" for t in TAUS]
    body = [f"## This project: {SPLIT} split of benchmarks with true lag 4, 8, 12 frames (seed 0, stage I)", "",
            *lines, "", "Best τ per true lag (lowest value):", "", *best_lines, "",
            f"Figure: `{figure.name}` (dashed lines: the true lag).", "",
            "## The paper (ViCo, lag unknown) — for reference, not comparable", "", *paper]
    common.write_results(results, "delay_sweep", "Delay sensitivity: τ against the data's true lag", scale,
                         timer.seconds, "\n".join(body), {"taus": TAUS, "lags": LAGS, "split": SPLIT,
                                                          "sweep": sweep, "best_tau": best})


if __name__ == "__main__":
    main()
