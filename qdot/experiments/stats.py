"""Aggregate statistics over runs x datasets with rliable (Agarwal et al., NeurIPS 2021).

For each algorithm the final normalised scores form a (runs x datasets) matrix, on rliable's scale:
**normalised score / 100** (1.0 = the expert reference, 0.0 = random). On it:

* IQM (25% trimmed mean over all runs and datasets), mean, median (rliable's: the median over
  datasets of the per-dataset mean score) and optimality gap (gamma = 1: the mean shortfall below
  the expert score), each with a stratified-bootstrap 95% CI (runs are
  resampled with replacement within each dataset, ``percentile`` method);
* the probability of improvement P(Q-DOT > baseline) for every baseline, with its CI;
* score-distribution performance profiles (the fraction of runs with score > tau), for the figure.

Datasets: those every algorithm has runs on (so that the algorithms are compared on the same
tasks); runs: per dataset the first n seeds, n being the smallest number of runs of any
(algorithm, dataset) cell, so that every matrix is rectangular as rliable requires.

Reproducibility: rliable's ``StratifiedBootstrap`` draws its indices from NumPy's global
generator (``np.random.choice``), not from the ``random_state`` it takes; :func:`interval` seeds the
global generator with ``seed`` before each algorithm's bootstrap and restores its state after, so
a table is reproducible and one algorithm's CI does not depend on which others are present.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from qdot.errors import DataError
from qdot.experiments.runs import by_cell, find_runs
from qdot.errors import require, writing

#: The aggregates, in the order of the table.
AGGREGATES = ("iqm", "mean", "median", "optimality_gap")
#: The algorithm whose improvement over the others is reported.
TARGET = "qdot"


def require_rliable():
    """rliable's library and metrics modules, or one clear error naming the extra to install."""
    library = require("rliable.library", "experiments", "rliable statistics (qdot table, qdot plot profile)")
    return library, require("rliable.metrics", "experiments", "rliable statistics")


def score_matrices(paths) -> dict:
    """{"algos", "datasets", "seeds": {(ds, algo): [...]}, "scores": {algo: (runs x datasets) array}}
    of final normalised scores / 100 of the finished runs under ``paths``."""
    from qdot.experiments.table import ALGO_ORDER

    runs = [r for r in find_runs(paths) if r.final.get("normalized_score") is not None]
    cells = {k: [(r.seed, str(r.path), r.final["normalized_score"] / 100.0) for r in v]  # one setting over seeds
             for k, v in by_cell(runs).items()}
    algos = [a for a in ALGO_ORDER if any(k[1] == a for k in cells)] + sorted({k[1] for k in cells} - set(ALGO_ORDER))
    datasets = sorted(d for d in {k[0] for k in cells} if all((d, a) in cells for a in algos))
    if not datasets:
        raise DataError(f"{', '.join(map(str, paths))}: no dataset has finished runs of every algorithm "
                        f"({', '.join(algos) or 'none found'})")
    n = min(len(cells[(d, a)]) for d in datasets for a in algos)
    scores, used = {}, {}
    for a in algos:
        cols = []
        for d in datasets:
            chosen = sorted(cells[(d, a)])[:n]
            used[(d, a)] = [s for s, _, _ in chosen]
            cols.append([v for _, _, v in chosen])
        scores[a] = np.asarray(cols, dtype=np.float64).T  # (runs, datasets)
    return {"algos": algos, "datasets": datasets, "runs": n, "seeds": used, "scores": scores}


def aggregate_func():
    _, metrics = require_rliable()
    return lambda x: np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x),
                               metrics.aggregate_median(x), metrics.aggregate_optimality_gap(x)])


def interval(score, func, reps: int, seed: int):
    """rliable's point estimate and stratified-bootstrap 95% CI of ``func`` on one algorithm's
    (runs x datasets) matrix (or a list of two, for paired statistics), reproducibly seeded."""
    library, _ = require_rliable()
    state = np.random.get_state()
    try:
        np.random.seed(seed)
        point, ci = library.get_interval_estimates({"x": score}, func, reps=reps)
    finally:
        np.random.set_state(state)
    return np.asarray(point["x"]), np.asarray(ci["x"])


def compute(paths, reps: int = 2000, seed: int = 0) -> dict:
    """The summary: aggregates with CIs per algorithm, P(Q-DOT > baseline), on score / 100."""
    _, metrics = require_rliable()
    m = score_matrices(paths)
    func = aggregate_func()
    out = {"scale": "normalised score / 100", "bootstrap": {"reps": reps, "seed": seed, "method": "percentile",
                                                             "confidence": 0.95, "stratified_by": "dataset"},
           "datasets": m["datasets"], "runs_per_dataset": m["runs"], "algos": m["algos"],
           "seeds": {f"{d}|{a}": s for (d, a), s in m["seeds"].items()}, "aggregates": {},
           "probability_of_improvement": {}}
    for a in m["algos"]:
        point, ci = interval(m["scores"][a], func, reps, seed)
        out["aggregates"][a] = {k: {"point": float(point[i]), "ci_low": float(ci[0, i]), "ci_high": float(ci[1, i])}
                                for i, k in enumerate(AGGREGATES)}
    if TARGET in m["algos"]:
        poi = lambda x, y: np.array([metrics.probability_of_improvement(x, y)])
        for a in m["algos"]:
            if a != TARGET:
                point, ci = interval([m["scores"][TARGET], m["scores"][a]], poi, reps, seed)
                out["probability_of_improvement"][f"{TARGET}>{a}"] = {
                    "point": float(point[0]), "ci_low": float(ci[0, 0]), "ci_high": float(ci[1, 0])}
    return out


def render(summary: dict) -> str:
    from qdot.experiments.table import ALGO_NAMES

    fmt = lambda c: f"{c['point']:.3f} [{c['ci_low']:.3f}, {c['ci_high']:.3f}]"
    lines = ["| algorithm | IQM | mean | median | optimality gap |", "|---|---|---|---|---|"]
    for a, agg in summary["aggregates"].items():
        lines.append(f"| {ALGO_NAMES.get(a, a)} | " + " | ".join(fmt(agg[k]) for k in AGGREGATES) + " |")
    b = summary["bootstrap"]
    text = "\n".join(lines) + (
        f"\n\nNormalised score / 100 (rliable's scale), point estimate [95% CI], stratified bootstrap over "
        f"{summary['runs_per_dataset']} runs on each of {len(summary['datasets'])} datasets "
        f"({', '.join(summary['datasets'])}); {b['reps']} resamples, seed {b['seed']}.\n")
    if summary["probability_of_improvement"]:
        text += "\n| probability of improvement | P(X > Y) [95% CI] |\n|---|---|\n"
        for k, c in summary["probability_of_improvement"].items():
            x, y = k.split(">")
            text += f"| {ALGO_NAMES.get(x, x)} > {ALGO_NAMES.get(y, y)} | {fmt(c)} |\n"
    return text


def write_rliable(paths, out: str, reps: int = 2000, seed: int = 0) -> tuple[Path, Path]:
    """<out>_rliable.md and <out>_rliable.json."""
    summary = compute(paths, reps, seed)
    base = Path(out)
    md, js = base.with_name(base.name + "_rliable.md"), base.with_name(base.name + "_rliable.json")
    with writing(f"--out {out}"):
        md.parent.mkdir(parents=True, exist_ok=True)
        md.write_text(render(summary))
        js.write_text(json.dumps(summary, indent=2))
    return md, js


def performance_profiles(paths, reps: int = 2000, seed: int = 0, taus=None):
    """(taus, {algo: profile}, {algo: (2, len(taus)) CI}) of the score distributions."""
    library, _ = require_rliable()
    m = score_matrices(paths)
    hi = max(1.0, max(float(s.max()) for s in m["scores"].values()))
    taus = np.linspace(min(0.0, min(float(s.min()) for s in m["scores"].values())), hi, 101) if taus is None else taus
    state = np.random.get_state()
    try:
        np.random.seed(seed)
        prof, cis = library.create_performance_profile(m["scores"], taus, reps=reps)
    finally:
        np.random.set_state(state)
    return np.asarray(taus), prof, cis
