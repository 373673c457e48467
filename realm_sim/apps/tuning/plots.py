"""The Pareto plots: tracking rmse against achieved jerk and peak force, per group and on one page."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from realm_sim.apps.tuning.choice import FORCE_RATIO_MAX, pareto_mask
from realm_sim.atomic import atomic_path


def plot_group(ax, rows: list[dict], x_key: str, x_label: str, annotate: bool = False) -> None:
    """One panel: tracking rmse against `x_key` for one group; front, current spec and recommendation marked.

    With `annotate`, each front point is labelled with its setting (e.g. "limits ×1.5, kp ×2")."""
    ok = [r for r in rows if r["status"] == "ok" and r[x_key] is not None]
    if not ok:
        ax.text(0.5, 0.5, "no completed setting", ha="center", va="center", transform=ax.transAxes)
        return
    y = lambda rs: [100 * r["tracking_rmse"] for r in rs]  # noqa: E731
    x = lambda rs: [r[x_key] for r in rs]  # noqa: E731
    feasible = [r for r in ok if r["feasible"]]
    infeasible = [r for r in ok if not r["feasible"]]
    ax.scatter(x(feasible), y(feasible), s=22, color="0.55", label="feasible setting", zorder=2)
    ax.scatter(x(infeasible), y(infeasible), s=26, marker="x", color="tab:red", label="fails a check", zorder=2)
    if feasible:
        front_mask = pareto_mask(np.array([[r["tracking_rmse"], r[x_key]] for r in feasible]))
        front = sorted((r for r, on in zip(feasible, front_mask) if on), key=lambda r: r[x_key])
        ax.plot(x(front), y(front), "-", color="tab:blue", lw=1.5, label="Pareto front", zorder=3)
        for i, r in enumerate(front if annotate else ()):  # labels alternate above and below the line
            ax.annotate(r["label"].split(": ", 1)[-1], (r[x_key], 100 * r["tracking_rmse"]), fontsize=7,
                        xytext=(6, 5 if i % 2 == 0 else -11), textcoords="offset points", color="tab:blue")
    current = rows[0]
    if current["status"] == "ok" and current[x_key] is not None:
        fails = not current["feasible"]
        ax.scatter(x([current]), y([current]), s=170, marker="*", color="black", zorder=5,
                   edgecolors="tab:red" if fails else "black", linewidths=1.2,
                   label="current spec (fails a check)" if fails else "current spec")
    chosen = next((r for r in ok if r["recommended"]), None)
    if chosen is not None:
        ax.scatter(x([chosen]), y([chosen]), s=150, facecolors="none", edgecolors="tab:green", linewidths=2.2,
                   label="recommended", zorder=6)
    values = np.array(x(ok), dtype=float)
    if values.min() > 0 and values.max() / values.min() > 20:
        ax.set_xscale("log")
    ax.set_xlabel(x_label)
    ax.set_ylabel("tracking rmse (% of span)")
    ax.grid(True, alpha=0.3)


def _pyplot():
    """matplotlib's pyplot on the Agg backend (imported only where plots are drawn, not in workers)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_pareto(path: Path, rows: list[dict], group: str, choice: dict) -> None:
    """pareto_<group>.png: rmse vs achieved jerk and rmse vs peak force, with the reason for the choice."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), constrained_layout=True)
    plot_group(axes[0], rows, "jerk", "achieved jerk, rms (span / s³)", annotate=True)
    plot_group(axes[1], rows, "peak_force_ratio", "peak |force| / forcerange", annotate=True)
    axes[1].axvline(FORCE_RATIO_MAX, color="tab:red", lw=1, ls="--")
    axes[0].legend(fontsize=8, loc="best")
    failed = sum(r["status"] != "ok" for r in rows)
    fig.suptitle(f"{group}: tracking error against jerk and force ({len(rows) - 1} settings + current"
                 + (f"; {failed} did not run to the end)" if failed else ")"), fontsize=12)
    fig.text(0.5, -0.02, textwrap.fill("recommended: " + choice["why"], 150), ha="center", va="top", fontsize=8)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def plot_overview(path: Path, rows_by_group: dict[str, list[dict]]) -> None:
    """pareto.png: every group's rmse-jerk panel on one page."""
    plt = _pyplot()
    n = len(rows_by_group)
    cols = min(n, 4)
    fig, axes = plt.subplots((n + cols - 1) // cols, cols, figsize=(4.2 * cols, 3.7 * ((n + cols - 1) // cols)),
                             constrained_layout=True, squeeze=False)
    for ax, (group, rows) in zip(axes.flat, rows_by_group.items()):
        plot_group(ax, rows, "jerk", "achieved jerk (span / s³)")
        ax.set_title(group)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    legend = {}
    for ax in axes.flat:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(label, handle)
    fig.legend(legend.values(), legend.keys(), loc="outside lower center", ncol=len(legend), fontsize=9)
    fig.suptitle("realm-sim tune: tracking rmse against achieved jerk per channel group", fontsize=13)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)

