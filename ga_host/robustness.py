"""Fig. 5 as a computation: the best controllers from random poses on each terrain, over several arenas.

``rover analyze robustness`` runs every controller ``trials`` times on every (terrain, arena seed)
pair; per terrain it reports each figure's mean over arena seeds (the figure set beside the paper's),
its spread over them (sd, min, max of the arenas' means over controllers), the default arena's
figures (``plant.terrain.ARENA_SEED``, each named terrain's fixed arena) and every arena's, so no
conclusion rests on one layout. Figures: fitness (eq. 2), exploration % (eq. 3, the squares the
rover's footprint touched) and the centre-square exploration % beside it.
"""

from __future__ import annotations

import numpy as np

from firmware_model.genome import quantize
from ga_host.analyses import PAPER, per_genome, termination_names
from ga_host.evaluators import Evaluator, PartsProgress
from plant import TERRAIN_NAMES
from plant.terrain import ARENA_SEED

#: ``rover analyze robustness``'s arenas: the named terrains' fixed arena first, then the next four seeds
ROBUSTNESS_ARENA_SEEDS = tuple(ARENA_SEED + i for i in range(5))

#: the per-controller figures a robustness summary averages (mean and sd over controllers)
ROBUST_KEYS = ("fitness", "exploration_pct", "exploration_centre_pct")


def _over_controllers(rows: list[dict]) -> dict[str, float]:
    """``<key>_mean`` / ``<key>_std`` over controllers of every :data:`ROBUST_KEYS` figure."""
    out = {}
    for key in ROBUST_KEYS:
        v = np.array([r[key] for r in rows], dtype=np.float64)
        out[f"{key}_mean"], out[f"{key}_std"] = float(v.mean()), float(v.std())
    return out


def _arena_summary(rows: list[dict], labels: list[str]) -> dict:
    """One arena of one terrain: the figures over controllers and the per-controller rows."""
    return {**_over_controllers(rows), "controllers": dict(zip(labels, rows, strict=True))}


def _over_arenas(arenas: dict[str, dict], labels: list[str]) -> dict:
    """One terrain over its arenas: each figure's mean over arena seeds (the headline) and its spread over
    them (``_arena_std``, ``_arena_min``, ``_arena_max`` of the per-arena means over controllers); the sd over
    controllers of the per-controller means over arenas; per controller its figures' means over arenas."""
    out: dict = {}
    per_arena = list(arenas.values())
    controllers = {}
    for lab in labels:
        rows = [a["controllers"][lab] for a in per_arena]
        c: dict = {k: float(np.mean([r[k] for r in rows])) for k in ROBUST_KEYS}
        c["fitness_arena_std"] = float(np.std([r["fitness"] for r in rows]))
        c["terminations"] = {n: sum(r["terminations"][n] for r in rows) for n in rows[0]["terminations"]}
        controllers[lab] = c
    for key in ROBUST_KEYS:
        means = np.array([a[f"{key}_mean"] for a in per_arena], dtype=np.float64)
        out[f"{key}_mean"] = float(means.mean())
        out[f"{key}_std"] = float(np.std([c[key] for c in controllers.values()]))
        out[f"{key}_arena_std"] = float(means.std())
        out[f"{key}_arena_min"], out[f"{key}_arena_max"] = float(means.min()), float(means.max())
    out["controllers"] = controllers
    return out


def robustness(
    controllers: list[tuple[str, np.ndarray]],
    evaluator: Evaluator,
    *,
    trials: int = 100,
    cycles: int = 10_000,
    seed: int = 1000,
    terrains: tuple[str, ...] = TERRAIN_NAMES,
    arena_seeds: tuple[int, ...] = ROBUSTNESS_ARENA_SEEDS,
    progress: PartsProgress | None = None,
) -> dict:
    """Fig. 5: every controller ``trials`` times from random poses on each terrain, in each of its arenas
    ``arena_seeds``; per terrain the figures' mean over arena seeds, their spread over them, the default
    arena's figures (``default_arena``, None when ``ARENA_SEED`` is not among them) and every arena's."""
    if not arena_seeds or len(set(arena_seeds)) != len(arena_seeds):
        raise ValueError(f"arena seeds must be distinct and at least one, got {list(arena_seeds)}")
    labels = [c[0] for c in controllers]
    genomes_q14 = quantize(np.stack([c[1] for c in controllers]))
    names = termination_names()
    plan = [(t, a) for t in terrains for a in arena_seeds]
    from plant.evaluate import TrialSpec  # the plant's heavy modules: where trials run

    jobs = [(genomes_q14, TrialSpec(t, trials, cycles, seed, a)) for t, a in plan]
    results = dict(zip(plan, evaluator.evaluate_many(jobs, progress), strict=True))
    per_terrain = {}
    for terrain in terrains:
        arenas = {str(a): _arena_summary(per_genome(results[terrain, a], names), labels) for a in arena_seeds}
        per_terrain[terrain] = {
            **_over_arenas(arenas, labels),
            "default_arena": arenas.get(str(ARENA_SEED)),
            "arenas": arenas,
        }
    return {
        "analysis": "robustness",
        "trials": trials,
        "cycles": cycles,
        "seed": seed,
        "arena_seeds": list(arena_seeds),
        "default_arena_seed": ARENA_SEED,
        "controllers": labels,
        "terrains": per_terrain,
        "paper": {"fitness": PAPER["robustness_fitness"], "exploration_pct": PAPER["exploration_pct"]},
    }


def _spread(r: dict, key: str, fmt: str) -> str:
    """``mean (sd s over arenas; min–max)`` of a terrain's figure, or just the mean for one arena."""
    m = format(r[f"{key}_mean"], fmt)
    if len(r["arenas"]) == 1:
        return m
    lo, hi = format(r[f"{key}_arena_min"], fmt), format(r[f"{key}_arena_max"], fmt)
    return f"{m} (sd {format(r[f'{key}_arena_std'], fmt)}; {lo}–{hi})"


ROBUST_CSV_COLUMNS = (
    "terrain,arena_seed,"
    + ",".join(f"{k}_mean,{k}_std,{k}_arena_std,{k}_arena_min,{k}_arena_max" for k in ROBUST_KEYS)
    + ",paper_fitness,paper_exploration_pct"
)


def robustness_table(res: dict) -> tuple[str, str]:
    """(markdown, csv) of a robustness result: per terrain the mean over arena seeds with its spread, the
    default arena beside it and the paper's figure; then every arena. CSV: one ``arena_seed=all`` row per
    terrain (over arenas) and one row per arena."""
    seeds = res["arena_seeds"]
    default = res.get("default_arena_seed", ARENA_SEED)
    md = [
        "| terrain | fitness: mean over arenas (sd over arenas; min–max) | default arena | paper "
        "| exploration % (footprint) over arenas | default arena | centre-square % over arenas | paper |",
        "|---|---|---|---|---|---|---|---|",
    ]
    csv = [ROBUST_CSV_COLUMNS]
    arena_rows = [
        "| terrain | arena seed | fitness | exploration % (footprint) | centre-square % |",
        "|---|---|---|---|---|",
    ]
    for t, r in res["terrains"].items():
        pf, pe = res["paper"]["fitness"].get(t, float("nan")), res["paper"]["exploration_pct"].get(t, float("nan"))
        d = r.get("default_arena")
        df = "—" if d is None else f"{d['fitness_mean']:.3f}"
        de = "—" if d is None else f"{d['exploration_pct_mean']:.1f}"
        md.append(
            f"| {t} | {_spread(r, 'fitness', '.3f')} | {df} | {pf:.2f} | {_spread(r, 'exploration_pct', '.1f')} "
            f"| {de} | {_spread(r, 'exploration_centre_pct', '.1f')} | {pe:.1f} |"
        )
        figures = ",".join(
            f"{r[f'{k}_mean']!r},{r[f'{k}_std']!r},{r[f'{k}_arena_std']!r},{r[f'{k}_arena_min']!r},"
            f"{r[f'{k}_arena_max']!r}"
            for k in ROBUST_KEYS
        )
        csv.append(f"{t},all,{figures},{pf},{pe}")
        for a, ar in r["arenas"].items():
            figures = ",".join(f"{ar[f'{k}_mean']!r},{ar[f'{k}_std']!r},,," for k in ROBUST_KEYS)
            csv.append(f"{t},{a},{figures},{pf},{pe}")
            arena_rows.append(
                f"| {t} | {a}{' (default)' if int(a) == default else ''} | {ar['fitness_mean']:.3f} ± "
                f"{ar['fitness_std']:.3f} | {ar['exploration_pct_mean']:.1f} ± {ar['exploration_pct_std']:.1f} | "
                f"{ar['exploration_centre_pct_mean']:.1f} ± {ar['exploration_centre_pct_std']:.1f} |"
            )
    note = (
        f"\nFigures over {len(seeds)} arena seed(s) ({', '.join(map(str, seeds))}): the mean over arenas is the "
        "figure set beside the paper's; the spread is over the arenas' means over controllers. "
        f"'default arena' is arena {default}, each named terrain's fixed arena. Exploration (eq. 3) counts the "
        "squares the rover's footprint touched, obstacle squares excluded; 'centre-square' counts only the "
        "square under the rover's centre. Per arena (mean ± sd over controllers):\n"
    )
    return "\n".join(md) + "\n" + note + "\n" + "\n".join(arena_rows) + "\n", "\n".join(csv) + "\n"
