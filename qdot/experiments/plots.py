"""The paper's figures from run directories (PNG, matplotlib).

* ``transport``: per-trajectory return against the mean transport distance ||a - T(s, a)|| of the
  trained Q-DOT map on the dataset's trajectories (the paper's Figure 2);
* ``alpha``:     mean final normalised score against alpha, with standard-error bars (Figure 3);
* ``curves``:    normalised score over training steps, mean ± standard error across seeds.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from qdot.errors import DataError, writing
from qdot.experiments.runs import by_cell, find_runs, mean_stderr

#: Rows of T(s, a) computed per call when mapping a whole dataset.
TRANSPORT_BATCH = 8192
#: Panel order of the dataset kinds within an environment (the paper's table order); others follow.
KIND_ORDER = ("random", "medium", "medium-replay", "medium-expert", "expert")


def _require(groups, paths, what: str) -> None:
    """Refuse to draw an empty figure: the paths hold no run the figure can use."""
    if not groups:
        shown = ", ".join(map(str, [paths] if isinstance(paths, (str, Path)) else paths))
        raise DataError(f"{shown}: {what} found (nothing to plot)")


def dataset_order(dataset_id: str) -> tuple:
    """Sort key: environment, then kind in the paper's order (``hopper-medium-v5`` before
    ``hopper-medium-replay-v5``), then the id itself."""
    import re

    env, _, rest = dataset_id.partition("-")
    kind = re.sub(r"-v\d+$", "", rest)
    return (env, KIND_ORDER.index(kind) if kind in KIND_ORDER else len(KIND_ORDER), dataset_id)


def _plt():
    from qdot.errors import require

    matplotlib = require("matplotlib", "experiments", "qdot plot")

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def transport_points(run_dir, max_trajectories: int | None = None):
    """(trajectory returns, mean ||a - T(s, a)|| per trajectory) of a Q-DOT run on its dataset."""
    import qdot
    from qdot.data import load_dataset
    from qdot.training.rundir import run_config_from_dict

    run = qdot.load_run(run_dir)
    rc = run_config_from_dict(run.config["run"])
    ds = load_dataset(run.config["data"]["path"], rc.preprocessing, env_id=run.config["data"]["env_id"],
                      check_env=False)
    t = ds.transitions
    dist = np.empty(len(t))
    for i in range(0, len(t), TRANSPORT_BATCH):
        sl = slice(i, i + TRANSPORT_BATCH)
        moved = run.transport(t.observations[sl], t.actions[sl])
        dist[sl] = np.linalg.norm(t.actions[sl] - moved, axis=-1)
    bounds = t.trajectory_bounds()
    if max_trajectories:
        bounds = bounds[:max_trajectories]
    returns = np.array([ds.raw_rewards[s:e].sum() for s, e in bounds])
    mean_dist = np.array([dist[s:e].mean() for s, e in bounds])
    return returns, mean_dist, run.config["data"]["id"]


def _save(plt, fig, out) -> Path:
    fig.tight_layout()
    with writing(f"--out {out}"):
        Path(out).parent.mkdir(parents=True, exist_ok=True)  # only once there is a figure to write
        fig.savefig(out, dpi=120)
    plt.close(fig)
    return Path(out)


def _grid(plt, n: int, width: float, height: float):
    cols = min(n, 3)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:n])


def plot_transport(run_dirs, out) -> Path:
    """One panel per Q-DOT run (the paper's Figure 2 has one per task)."""
    run_dirs = [run_dirs] if isinstance(run_dirs, (str, Path)) else list(run_dirs)
    plt = _plt()
    fig, axes = _grid(plt, len(run_dirs), 5, 4)
    for ax, run_dir in zip(axes, run_dirs):
        returns, dist, name = transport_points(run_dir)
        ax.scatter(dist, returns, s=6, alpha=0.5)
        rho = np.corrcoef(dist, returns)[0, 1] if len(dist) > 2 else float("nan")
        ax.set(xlabel="mean transport distance ||a - T(s, a)||", ylabel="trajectory return",
               title=f"{name} (Pearson r = {rho:.2f}, {len(dist)} trajectories)")
        ax.title.set_fontsize(9)
    return _save(plt, fig, out)


def plot_alpha(paths, out) -> Path:
    groups = defaultdict(lambda: defaultdict(list))
    for r in find_runs(paths):
        if r.algo == "qdot" and r.final.get("normalized_score") is not None:
            groups[r.dataset][float(r.config["agent"]["alpha"])].append(r.final["normalized_score"])
    _require(groups, paths, "no finished Q-DOT runs with a normalised score")
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 4))
    for dataset, by_alpha in sorted(groups.items()):
        alphas = sorted(by_alpha)
        stats = [mean_stderr(by_alpha[a]) for a in alphas]
        ax.errorbar(alphas, [m for m, _ in stats], yerr=[s for _, s in stats], marker="o", capsize=3, label=dataset)
    ax.set(xscale="log", xlabel="alpha", ylabel="normalised score", title="Q-DOT: score against alpha")
    ax.legend(fontsize=7)
    return _save(plt, fig, out)


def plot_curves(paths, out) -> Path:
    """One panel per dataset, one line per algorithm (mean ± standard error over seeds)."""
    groups = defaultdict(lambda: defaultdict(list))
    runs = [r for r in find_runs(paths) if r.evaluations and r.evaluations[0].get("normalized_score") is not None]
    for (dataset, algo), cell in by_cell(runs).items():  # one setting over seeds per line
        groups[dataset][algo] = [{e["step"]: e["normalized_score"] for e in r.evaluations} for r in cell]
    _require(groups, paths, "no finished runs with normalised-score evaluations")
    plt = _plt()
    fig, axes = _grid(plt, max(len(groups), 1), 4.5, 3.4)
    from qdot.experiments.table import ALGO_NAMES, ALGO_ORDER

    rank = {a: i for i, a in enumerate(ALGO_ORDER)}
    for ax, (dataset, by_algo) in zip(axes, sorted(groups.items(), key=lambda kv: dataset_order(kv[0]))):
        for algo, curves in sorted(by_algo.items(), key=lambda kv: (rank.get(kv[0], len(rank)), kv[0])):
            steps = sorted(set.intersection(*[set(c) for c in curves]))
            stats = np.array([mean_stderr([c[s] for c in curves]) for s in steps])
            ax.plot(steps, stats[:, 0], label=f"{ALGO_NAMES.get(algo, algo)} ({len(curves)} seeds)")
            ax.fill_between(steps, stats[:, 0] - stats[:, 1], stats[:, 0] + stats[:, 1], alpha=0.2)
        ax.set(xlabel="gradient steps", ylabel="normalised score", title=dataset)
        ax.title.set_fontsize(9)
        ax.legend(fontsize=6)
    return _save(plt, fig, out)


def plot_profile(paths, out, reps: int = 2000, seed: int = 0) -> Path:
    """rliable's score-distribution performance profiles (fraction of runs with normalised score / 100
    above tau) with stratified-bootstrap 95% bands, one line per algorithm."""
    from rliable import plot_utils

    from qdot.experiments import stats
    from qdot.experiments.table import ALGO_NAMES

    taus, prof, cis = stats.performance_profiles(paths, reps, seed)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    names = {ALGO_NAMES.get(a, a): a for a in prof}
    plot_utils.plot_performance_profiles({n: prof[a] for n, a in names.items()}, taus,
                                         performance_profile_cis={n: cis[a] for n, a in names.items()}, ax=ax,
                                         xlabel="normalised score / 100 (tau)", ylabel="fraction of runs with score > tau")
    ax.legend(fontsize=8)
    return _save(plt, fig, out)
