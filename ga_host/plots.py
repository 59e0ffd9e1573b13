"""The paper's figures with matplotlib (Agg backend, PNG): Fig. 4 curves, Fig. 5 bars, Fig. 6 swap, threshold sweep.

Each function takes the result an analysis returned (the types of :mod:`ga_host.results` and
:mod:`ga_host.robustness_results`) and writes one PNG. Nothing here computes results.
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ga_host.results import CurvesResult, SwapResult, SweepResult
    from ga_host.robustness_results import RobustnessResult


def _pyplot() -> ModuleType:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_curves(res: CurvesResult, out: str | Path, title: str | None = None) -> None:
    """Fig. 4: max and mean fitness and the best's threshold by generation; several runs -> mean + band."""
    plt = _pyplot()
    a = res.aggregate
    g = np.array(a.generation)
    fig, ax = plt.subplots(figsize=(7.5, 4.5), dpi=120)
    several = len(res.runs) > 1
    styles = (  # curve, label, colour, line style, thin and without a band (the population's mean threshold)
        (a.best, "max fitness", "0.15", "-", False),
        (a.mean, "mean fitness", "0.6", "-", False),
        (a.best_threshold, "threshold (best individual)", "tab:blue", "--", False),
        (a.mean_threshold, "threshold (population mean)", "tab:blue", ":", True),
    )
    for curve, label, color, ls, thin in styles:
        m = np.array(curve.mean)
        ax.plot(
            g,
            m,
            ls,
            color=color,
            lw=2 if not thin else 1.2,
            label=label + (" (mean of runs)" if several else ""),
        )
        if several and not thin:
            lo, hi = m - np.array(curve.std), m + np.array(curve.std)
            ax.fill_between(g, lo, hi, color=color, alpha=0.18, lw=0)
    if a.hall_of_fame is not None:
        m = np.array(a.hall_of_fame.mean)
        ax.plot(
            g,
            m,
            "-",
            color="tab:orange",
            lw=1.6,
            label="hall of fame, validation trials" + (" (mean of runs)" if several else ""),
        )
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness / threshold")
    ax.set_ylim(0, 1)
    ax.set_xlim(g[0], max(g[-1], g[0] + 1))
    ax.grid(alpha=0.3)
    n = len(res.runs)
    ax.set_title(
        title
        or (
            f"Fitness and threshold by generation ({n} runs, band = ±1 sd)"
            if several
            else f"Fitness and threshold by generation ({Path(res.runs[0]).name})"
        )
    )
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)


def plot_robustness(res: RobustnessResult, out: str | Path) -> None:
    """Fig. 5: fitness (left) and exploration % (right) per terrain: bars the mean over arena seeds, error bars
    their min–max, dots each arena's mean over controllers (hollow: the default arena), paper marks."""
    plt = _pyplot()
    terrains = list(res.terrains)
    x = np.arange(len(terrains))
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 4), dpi=120)
    default = res.default_arena_seed
    for ax, fitness, paper_figures, ylabel in (
        (ax1, True, res.paper_fitness, "mean fitness"),
        (ax2, False, res.paper_exploration_pct, "explored terrain % (footprint)"),
    ):
        rows = [res.terrains[t].fitness if fitness else res.terrains[t].exploration_pct for t in terrains]
        mean = np.array([r.mean for r in rows])
        lo = mean - np.array([r.arena_min for r in rows])
        hi = np.array([r.arena_max for r in rows]) - mean
        ax.bar(x, mean, yerr=np.stack([lo, hi]), color="0.55", capsize=4, label="ours (mean over arenas, min–max)")
        for i, t in enumerate(terrains):
            arenas = {seed: a.fitness if fitness else a.exploration_pct for seed, a in res.terrains[t].arenas.items()}
            pts = [a.mean for a in arenas.values()]
            xs = np.full(len(pts), x[i]) + np.linspace(-0.2, 0.2, len(pts))
            ax.plot(xs, pts, ".", color="k", ms=5)
            for xx, (seed, a) in zip(xs, arenas.items(), strict=True):
                if seed == default:
                    ax.plot(xx, a.mean, "o", mfc="none", mec="tab:blue", ms=7)
        paper = [paper_figures.get(t, np.nan) for t in terrains]
        ax.plot(x, paper, "D", color="tab:red", label="paper")
        ax.set_xticks(x, terrains)
        ax.set_ylabel(ylabel)
        ax.grid(axis="y", alpha=0.3)
    ax1.set_ylim(0, 1)
    ax2.set_ylim(0, 100)
    ax1.legend(fontsize=7)
    n_arenas = len(res.arena_seeds) or 1
    fig.suptitle(
        f"Robustness: {len(res.controllers)} controller(s), {res.trials} trials x {res.cycles} cycles, "
        f"{n_arenas} arena(s) per terrain (dots: arenas; hollow: the default arena)",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)


def plot_threshold_swap(res: SwapResult, curves: CurvesResult, out: str | Path) -> None:
    """Fig. 6: (a) the run's best fitness and threshold by generation, (b) the swap test's bars."""
    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4), dpi=120, gridspec_kw={"width_ratios": [3, 2]})
    run = next(iter(curves.per_run.values()))
    g = np.arange(len(run.best))
    ax1.plot(g, run.best, "-", color="0.15", lw=2, label="max fitness")
    ax1.plot(g, run.mean, "-", color="0.6", lw=1.5, label="mean fitness")
    ax1.plot(g, run.best_threshold, "--", color="tab:blue", lw=1.5, label="threshold")
    for gen in (res.gen, res.threshold_of):
        ax1.axvline(gen, color="tab:red", alpha=0.4, lw=1)
    ax1.set_ylim(0, 1)
    ax1.set_xlabel("generation")
    ax1.set_title(f"(a) {Path(res.run).name}")
    ax1.legend(fontsize=8, loc="upper left")
    ax1.grid(alpha=0.3)
    labels = [
        f"best of gen {c.individual_of}\n" + ("own" if i % 2 == 0 else "swapped") + f" thr {c.threshold:.2f}"
        for i, c in enumerate(res.cases)
    ]
    vals = [c.figures.fitness for c in res.cases]
    colors = ["0.3", "0.65", "0.3", "0.65"]
    ax2.bar(np.arange(len(vals)), vals, color=colors[: len(vals)])
    ax2.set_xticks(np.arange(len(vals)), labels, fontsize=7)
    ax2.set_ylim(0, 1)
    ax2.set_ylabel("mean fitness")
    ax2.set_title(f"(b) threshold swap, {res.trials} trials x {res.cycles} cycles")
    ax2.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)


def plot_threshold_sweep(res: SweepResult, out: str | Path) -> None:
    """Fitness against threshold: one thin line per controller, the mean thick, own thresholds as ticks."""
    plt = _pyplot()
    t = np.array(res.thresholds)
    fig, ax = plt.subplots(figsize=(7.0, 4.2), dpi=120)
    for c in res.controllers:
        ax.plot(t, c.fitness, color="0.75", lw=0.8)
        ax.axvline(c.own_threshold, ymin=0.0, ymax=0.04, color="tab:blue", lw=1.0)
    mean = [row.fitness_mean for row in res.summary]
    crash = [row.fractions.get("crash", 0.0) for row in res.summary]
    ax.plot(t, mean, color="0.1", lw=2.2, label="mean fitness over controllers")
    ax.plot(t, crash, color="tab:red", ls="--", lw=1.4, label="fraction of trials ending in a crash")
    ax.axvspan(0.25, 0.35, color="tab:green", alpha=0.08, label="paper: threshold ~0.3")
    ax.set_xlabel("ground-sensor threshold (weights fixed)")
    ax.set_ylabel("fitness (eq. 2) / fraction")
    ax.set_ylim(0, 1)
    ax.set_title(f"threshold landscape on {res.terrain} (blue ticks: the controllers' own thresholds)", fontsize=9)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
