"""Table 1 on the D4RL-matched data (issue 28) at 100k steps: the numbers, from the run directories only.

    python results/table1_d4rl/summarise.py     # writes table.md, table.tex, summary.json and
                                                # curves.png, alpha.png, transport.png here

The runs (``run.sh``): ``runs/`` (100k steps, the table), ``runs_1m/`` (tier 4: IQL and Q-DOT on
hopper-medium for 1M steps), ``alpha/`` (Q-DOT's alpha ablation), and ``reference/`` (a peer
implementation's scores, ``benchmarks/peers/d3rlpy_scores.py``). What it writes:

* the table, per dataset and column (BC, 10%BC, DT, TD3+BC, CQL, IQL, AdvW, Q-DOT, always all
  eight; "–" where a column has no finished run), for the final score and for the mean of the last
  three evaluations, each as mean ± standard error over seeds, with the paper's row under each of
  ours; totals per environment and over the nine datasets, only for a column with at least 3 seeds
  on every dataset of the sum;
* Q-DOT − IQL paired by dataset and seed, per dataset and in total (the sum of the per-dataset mean
  differences), with a stratified-bootstrap 95% CI (seeds resampled within each dataset) and a
  two-sided sign-flip permutation p-value; a CI that contains 0, or a p of 0.05 or more, is written
  "not separable";
* rliable's IQM (95% CI) of every column with runs on all the datasets Q-DOT has runs on, and
  P(Q-DOT > X) with its CI ("not separable" where the CI contains 0.5);
* the rank of Q-DOT's locomotion total among the columns that have one, and per column its
  distance from the paper's total on the same rows;
* whether each cell was still learning when the 100k budget ended (:func:`trends`: the last three
  evaluations minus the three at the middle, per seed, with a bootstrap CI over seeds);
* tier 4 (1M steps, against the paper's +10.4 of Q-DOT over IQL on hopper-medium), the alpha
  ablation (per alpha, each alpha minus the paper's 20 paired by seed, and the alpha-20 runs against
  the table's Q-DOT cell they repeat), the transport of low-return trajectories, core-hours per column, the runs' commits and
  the peer's scores beside ours (re-normalised on D4RL's scale from the peer's returns).

It refuses (one line, exit 2) runs scored on different scales (``qdot.experiments.table``'s check,
per dataset) or on any scale but D4RL's. Functions of ``results/table1/summarise.py`` (the old 100k
table, left as it is) are reused from a private copy of that module (:func:`base`), with this
table's datasets; only what differs here is written out below.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from qdot.data import registry
from qdot.errors import DataError, QdotError
from qdot.experiments.runs import find_runs, mean_stderr
from qdot.experiments.table import ALGO_NAMES, ALGO_ORDER, _check_scoring

HERE = Path(__file__).resolve().parent
OLD = HERE.parent / "table1" / "summarise.py"
ENVS = ("halfcheetah", "hopper", "walker2d")
KINDS = ("medium", "medium-replay", "medium-expert")
DATASETS = [f"{e}-{k}-d4rl-v5" for e in ENVS for k in KINDS]
STEPS, STEPS_1M = 100_000, 1_000_000
#: Seeds a cell needs for a total (IQL and Q-DOT have 5 after tier 2: their means use all of them).
SEEDS = 3
#: The dataset of tier 4 and of the alpha ablation.
HOPPER_MEDIUM = "hopper-medium-d4rl-v5"
METRICS = (("final", "final normalised score (step 100k)"),
           ("last3", "mean of the last three evaluations (steps 90k, 95k, 100k)"))
#: Paired statistics: bootstrap resamples and seed; the sign-flip test enumerates every flip up to
#: this many pairs, else draws FLIP_MC flips (seed FLIP_SEED).
BOOT_REPS, BOOT_SEED = 10_000, 0
FLIP_EXACT_MAX, FLIP_MC, FLIP_SEED = 20, 100_000, 0
#: rliable's bootstrap (qdot.experiments.stats).
RLIABLE_REPS, RLIABLE_SEED = 2000, 0

_BASES: dict = {}


def base(steps: int = STEPS):
    """``results/table1/summarise.py`` as a private module (a fresh instance, the file unchanged)
    whose DATASETS are this table's and whose STEPS is ``steps``: its collect, scores, spread,
    core_seconds, transport_stats and finished then read this table's runs."""
    if steps not in _BASES:
        spec = importlib.util.spec_from_file_location(f"_table1_summarise_{steps}", OLD)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        mod.DATASETS, mod.STEPS, mod.SEEDS, mod.HERE = list(DATASETS), steps, SEEDS, HERE
        _BASES[steps] = mod
    return _BASES[steps]


#: The paper's Table 1 (D4RL v2, 1M steps) in DATASETS' order: the old table's six columns, and DT
#: and CQL, which the paper copies from the IQL paper's Table 1 (their rows sum to its printed
#: totals, 672.6 and 698.5).
PAPER = base().PAPER | {"dt": [42.6, 36.6, 86.8, 67.6, 82.7, 107.6, 74.0, 66.6, 108.1],
                        "cql": [44.0, 45.5, 91.6, 58.5, 95.0, 105.4, 72.5, 77.2, 108.8]}


def paper_id(d: str) -> str:
    return d.replace("-d4rl-v5", "-v2")


# ---------------------------------------------------------------- scales


def check_scales(roots) -> list[str]:
    """Refuse runs scored differently on one dataset (``qdot.experiments.table``'s check) or on any
    scale but D4RL's (the paper's numbers are on it); returns the scorings, described."""
    scored = {}
    for root in roots:
        for r in find_runs([root]) if Path(root).exists() else []:
            score = _check_scoring(scored, r)
            if score.get("scale") != "d4rl":
                raise DataError(f"{r.path} is scored as {registry.describe_scoring(score)}, not on D4RL's "
                                f"reference scale, which this table and the paper's numbers use; "
                                f"train it with --ref-scale d4rl (results/table1_d4rl/run.sh)")
    return sorted({registry.describe_scoring(s) for _, s in scored.values()})


# ---------------------------------------------------------------- paired statistics


def bootstrap_ci(strata, reps: int = BOOT_REPS, seed: int = BOOT_SEED) -> list[float] | None:
    """Percentile 95% CI of the sum over strata of each stratum's mean, resampling within each
    stratum with replacement (a stratified bootstrap). None while a stratum has a single observation
    (it has no spread to resample: the CI would be too narrow)."""
    strata = [np.asarray(x, dtype=np.float64) for x in strata]
    if not strata or min(len(x) for x in strata) < 2:
        return None
    rng = np.random.default_rng(seed)
    tot = np.zeros(reps)
    for x in strata:
        tot += x[rng.integers(0, len(x), size=(reps, len(x)))].mean(axis=1)
    lo, hi = np.percentile(tot, [2.5, 97.5])
    return [float(lo), float(hi)]


def sign_flip_p(strata, exact_max: int = FLIP_EXACT_MAX, mc: int = FLIP_MC, seed: int = FLIP_SEED) -> dict:
    """Two-sided sign-flip permutation test of "the sum over strata of the mean difference is 0":
    each pair's sign flipped independently; p = the share of flips whose |statistic| reaches the
    observed one. Every one of the 2^n flips when n <= exact_max, else ``mc`` random flips
    (p = (hits + 1) / (mc + 1))."""
    v = np.concatenate([np.asarray(x, dtype=np.float64) / len(x) for x in strata if len(x)])
    n = len(v)
    obs = abs(v.sum())
    tol = 1e-9 * max(np.abs(v).sum(), 1e-12)
    if n <= exact_max:
        hits, total, chunk = 0, 2 ** n, 1 << 16
        for start in range(0, total, chunk):
            codes = np.arange(start, min(start + chunk, total), dtype=np.int64)
            signs = 1.0 - 2.0 * ((codes[:, None] >> np.arange(n)) & 1)
            hits += int((np.abs(signs @ v) >= obs - tol).sum())
        return {"p": hits / total, "method": "exact", "flips": total, "pairs": n}
    rng = np.random.default_rng(seed)
    hits, left = 0, mc
    while left:
        k = min(left, 10_000)
        signs = rng.choice([-1.0, 1.0], size=(k, n))
        hits += int((np.abs(signs @ v) >= obs - tol).sum())
        left -= k
    return {"p": (hits + 1) / (mc + 1), "method": "monte_carlo", "flips": mc, "seed": seed, "pairs": n}


#: An order is drawn only where the test rejects too (two-sided, at this level).
TEST_LEVEL = 0.05


def verdict(ci, a: str = "Q-DOT", b: str = "IQL", null: float = 0.0, p: float | None = None) -> str:
    """``a > b`` or ``b > a`` when the CI excludes ``null`` and, where a test's ``p`` is given, it is
    below TEST_LEVEL; else "not separable" (also without a CI). With 3 pairs the percentile bootstrap
    excludes 0 whenever the differences agree in sign, while the sign-flip p is 0.25 at the least:
    the CI alone would order what the test cannot."""
    if ci is None or ci[0] <= null <= ci[1] or (p is not None and p >= TEST_LEVEL):
        return "not separable"
    return f"{a} > {b}" if ci[0] > null else f"{b} > {a}"


def paired_diffs(t: dict, d: str, a: str = "qdot", b: str = "iql") -> dict:
    """{seed: {metric: a - b}} over the seeds both columns have finished on dataset ``d``."""
    if (d, a) not in t["cells"] or (d, b) not in t["cells"]:
        return {}
    by = {x: {s: {m: t["cells"][(d, x)][m][i] for m, _ in METRICS} for i, s in enumerate(t["seeds"][(d, x)])}
          for x in (a, b)}
    return {s: {m: by[a][s][m] - by[b][s][m] for m, _ in METRICS} for s in sorted(set(by[a]) & set(by[b]))}


def _paired(strata: list, a: str = "Q-DOT", b: str = "IQL") -> dict:
    ci, sf = bootstrap_ci(strata), sign_flip_p(strata)
    return {"diff": float(sum(np.mean(x) for x in strata)), "ci": ci, "sign_flip": sf,
            "verdict": verdict(ci, a, b, p=sf["p"])}


def paired_by_dataset(t: dict, a: str, b: str, names: tuple, datasets=DATASETS) -> tuple[dict, dict]:
    """Column ``a`` − column ``b`` of ``t`` per dataset (the mean of the per-seed differences, with its
    CI, p-value and verdict under ``names``), and per metric the strata of the total."""
    per, strata = {}, {m: [] for m, _ in METRICS}
    for d in DATASETS:
        if d not in datasets or not (pairs := paired_diffs(t, d, a, b)):
            continue
        per[d] = {"seeds": list(pairs), "complete": len(pairs) >= SEEDS}
        for m, _ in METRICS:
            x = [p[m] for p in pairs.values()]
            strata[m].append(x)
            per[d][m] = _paired([x], *names) | {"diffs": x}
    return per, strata


def qdot_minus_iql(t: dict, datasets=DATASETS, paper: bool = True) -> dict:
    """Q-DOT − IQL per dataset (the mean of the per-seed differences) and in total (the sum of those
    means, over the datasets with a pair), each with its CI, p-value and verdict."""
    per, strata = paired_by_dataset(t, "qdot", "iql", ("Q-DOT", "IQL"), datasets)
    if paper:
        for d in per:
            i = DATASETS.index(d)
            per[d]["paper"] = round(PAPER["qdot"][i] - PAPER["iql"][i], 1)
    out = {"per_dataset": per, "bootstrap": {"reps": BOOT_REPS, "seed": BOOT_SEED, "method": "percentile",
                                             "stratified_by": "dataset"}}
    if per:
        out["total"] = {"datasets": list(per), "complete": len(per) == len(DATASETS) and all(
            v["complete"] for v in per.values())} | {m: _paired(strata[m]) for m, _ in METRICS}
        if paper:
            out["total"]["paper"] = round(sum(PAPER["qdot"][DATASETS.index(d)] - PAPER["iql"][DATASETS.index(d)]
                                              for d in per), 1)
    return out


# ---------------------------------------------------------------- totals, rank, rliable


def cell_seeds(t: dict, d: str, a: str, m: str = "final") -> int:
    return len(t["cells"].get((d, a), {}).get(m, []))


def totals(t: dict, metric: str, group=DATASETS) -> dict:
    """Sums of per-dataset means of the columns with at least SEEDS seeds on every dataset of ``group``
    (the old table's totals need exactly SEEDS; IQL and Q-DOT have 5 here)."""
    return {a: float(sum(np.mean(t["cells"][(d, a)][metric]) for d in group)) for a in ALGO_ORDER
            if all(cell_seeds(t, d, a, metric) >= SEEDS for d in group)}


def paper_total(a: str, rows) -> float:
    """The paper's total of column ``a`` over the datasets ``rows``."""
    return float(sum(PAPER[a][DATASETS.index(d)] for d in rows))


def ranking(t: dict) -> dict:
    """Per metric: the locomotion totals, Q-DOT's rank among the columns that have one (and the
    paper's rank of Q-DOT among the same columns), and per column the distance from the paper's
    total on the rows where the column has SEEDS seeds."""
    out = {}
    for m, _ in METRICS:
        tot = totals(t, m)
        order = sorted(tot, key=tot.get, reverse=True)
        paper_order = sorted(tot, key=lambda a: sum(PAPER[a]), reverse=True)
        dist = {}
        for a in ALGO_ORDER:
            rows = [d for d in DATASETS if cell_seeds(t, d, a, m) >= SEEDS]
            if rows:
                ours = float(sum(np.mean(t["cells"][(d, a)][m]) for d in rows))
                theirs = paper_total(a, rows)
                dist[a] = {"rows": len(rows), "ours": ours, "paper": round(theirs, 1), "ours_minus_paper": ours - theirs}
        vs = {}  # Q-DOT − X over all nine rows, for every other column with a total, paired by dataset and seed
        for b in order if "qdot" in tot else []:
            if b != "qdot":
                strata = [[p[m] for p in paired_diffs(t, d, "qdot", b).values()] for d in DATASETS]
                vs[b] = _paired(strata, "Q-DOT", ALGO_NAMES[b]) | {"pairs": sum(map(len, strata))}
        out[m] = {"locomotion_total": tot, "order": order, "qdot_minus": vs,
                  "qdot_rank": order.index("qdot") + 1 if "qdot" in tot else None, "columns_ranked": len(order),
                  "paper_qdot_rank": paper_order.index("qdot") + 1 if "qdot" in tot else None,
                  "distance_from_paper": dist}
    return out


def common_rows(t: dict) -> dict:
    """Per metric, the like-for-like comparison while the table is incomplete: the rows on which every
    column run so far (at least SEEDS seeds on some row) has at least SEEDS seeds; each column's total
    on them and the paper's on the same rows, the order of both, and Q-DOT − X for every other column X
    paired by dataset and seed (the seeds both have; stratified bootstrap CI, sign-flip p, verdict).
    A column's total there averages all its seeds (IQL and Q-DOT have 5 on tier 2's rows), its pairs
    only the seeds both columns have, so a pair's sum can differ from the difference of two totals."""
    out = {}
    for m, _ in METRICS:
        cols = [a for a in ALGO_ORDER if any(cell_seeds(t, d, a, m) >= SEEDS for d in DATASETS)]
        rows = [d for d in DATASETS if cols and all(cell_seeds(t, d, a, m) >= SEEDS for a in cols)]
        if not rows or "qdot" not in cols:
            out[m] = {"datasets": rows, "columns": cols, "totals": {}, "order": [], "qdot_rank": None}
            continue
        tot = totals(t, m, rows)  # every column of cols has SEEDS seeds on these rows, the others on none
        paper = {a: round(paper_total(a, rows), 1) for a in cols}
        order, paper_order = (sorted(cols, key=x.get, reverse=True) for x in (tot, paper))
        vs = {}
        for b in cols:
            if b != "qdot":
                strata = [[p[m] for p in paired_diffs(t, d, "qdot", b).values()] for d in rows]
                vs[b] = _paired(strata, "Q-DOT", ALGO_NAMES[b]) | {"pairs": sum(map(len, strata))}
        out[m] = {"datasets": rows, "columns": cols, "totals": tot, "order": order,
                  "qdot_rank": order.index("qdot") + 1, "paper_totals": paper, "paper_order": paper_order,
                  "paper_qdot_rank": paper_order.index("qdot") + 1, "qdot_minus": vs}
    return out


def rliable_summary(runs_root: Path, reps: int = RLIABLE_REPS, seed: int = RLIABLE_SEED) -> dict | None:
    """qdot.experiments.stats on the columns with finished runs on every dataset Q-DOT has runs on
    (those datasets only), with verdicts for P(Q-DOT > X); None without a Q-DOT run."""
    from qdot.experiments import stats

    done = [r for r in base().finished(runs_root) if r.dataset in DATASETS]
    have = {(r.dataset, r.algo) for r in done}
    ds = [d for d in DATASETS if (d, "qdot") in have]
    if not ds:
        return None
    cols = [a for a in ALGO_ORDER if all((d, a) in have for d in ds)]
    try:
        res = stats.compute([r.path for r in done if r.algo in cols and r.dataset in ds], reps, seed)
    except QdotError as err:  # rliable not installed
        return {"skipped": str(err)}
    for k, v in res["probability_of_improvement"].items():
        v["verdict"] = verdict([v["ci_low"], v["ci_high"]], "Q-DOT", ALGO_NAMES[k.split(">")[1]], null=0.5)
    res["left_out"] = sorted({a for _, a in have} - set(cols), key=ALGO_ORDER.index)
    return res


# ---------------------------------------------------------------- tier 4, alpha, transport, peers


def tier4(t: dict, t1m: dict) -> dict:
    """IQL and Q-DOT on hopper-medium at 1M steps (runs_1m/) and Q-DOT − IQL there at 100k and at 1M
    against the paper's +10.4 (1M steps, hopper-medium-v2)."""
    i = DATASETS.index(HOPPER_MEDIUM)
    out = {"dataset": HOPPER_MEDIUM, "paper_qdot_minus_iql": round(PAPER["qdot"][i] - PAPER["iql"][i], 1),
           "cells_1m": {a: {m: base().spread(v) for m, v in t1m["cells"][(HOPPER_MEDIUM, a)].items()}
                        for a in ("iql", "qdot") if (HOPPER_MEDIUM, a) in t1m["cells"]}}
    for name, tt in (("100k", t), ("1m", t1m)):
        g = qdot_minus_iql(tt, [HOPPER_MEDIUM], paper=False)["per_dataset"].get(HOPPER_MEDIUM)
        out[f"qdot_minus_iql_{name}"] = g
    return out


def alpha_summary(alpha_root: Path) -> dict:
    """Per alpha (Q-DOT on hopper-medium, 100k): final and last-three scores over seeds."""
    groups = defaultdict(list)
    for r in base().finished(alpha_root):
        groups[float(r.config["agent"]["alpha"])].append(base().scores(r))
    return {f"{a:g}": {m: base().spread([x[m] for x in v]) for m, _ in METRICS} for a, v in sorted(groups.items())}


#: Q-DOT's locomotion alpha in the paper (its appendix: (alpha, beta) = (20, 3)); qdot's preset, and the
#: ablation's reference point.
PAPER_ALPHA = 20.0


def _alpha_runs(alpha_root: Path) -> dict:
    """{alpha: {seed: run}} of the ablation's finished runs."""
    by = defaultdict(dict)
    for r in base().finished(alpha_root):
        by[float(r.config["agent"]["alpha"])][r.seed] = r
    return by


def alpha_paired(alpha_root: Path, ref: float = PAPER_ALPHA) -> dict:
    """Per alpha other than the paper's: alpha − ``ref`` paired by seed (the seeds both have finished),
    per metric the mean difference with its CI, p-value and verdict, and the differences."""
    by = {a: {s: base().scores(r) for s, r in v.items()} for a, v in _alpha_runs(alpha_root).items()}
    out = {}
    for a in sorted(by):
        if a == ref or not (seeds := sorted(set(by[a]) & set(by.get(ref, {})))):
            continue
        out[f"{a:g}"] = {"seeds": seeds}
        for m, _ in METRICS:
            x = [by[a][s][m] - by[ref][s][m] for s in seeds]
            out[f"{a:g}"][m] = _paired([x], f"alpha {a:g}", f"alpha {ref:g}") | {"diffs": x}
    return out


def alpha_rerun(runs_root: Path, alpha_root: Path, ref: float = PAPER_ALPHA) -> dict:
    """The ablation's alpha = ``ref`` runs minus the table's Q-DOT on hopper-medium (runs/), paired by
    seed. With the preset's alpha the two are one configuration run twice (``same_agent_config``: the
    agent settings equal), so the difference is what a rerun on another code commit and CPU moves the
    score: the yardstick for the ablation's differences. Empty until a seed has both."""
    table = {r.seed: r for r in base().finished(runs_root) if r.algo == "qdot" and r.dataset == HOPPER_MEDIUM}
    again = _alpha_runs(alpha_root).get(ref, {})
    if not (seeds := sorted(set(table) & set(again))):
        return {}
    side = lambda rs: {"commits": sorted({rs[s].final.get("commit", "?")[:7] for s in seeds}),  # noqa: E731
                       "cpu_classes": sorted({rs[s].final.get("machine", {}).get("cpu_class", "not recorded")
                                              for s in seeds})}
    out = {"seeds": seeds, "same_agent_config": all(table[s].config["agent"] == again[s].config["agent"]
                                                    for s in seeds),
           "table": side(table), "rerun": side(again)}
    sc = {s: (base().scores(again[s]), base().scores(table[s])) for s in seeds}
    for m, _ in METRICS:
        x = [sc[s][0][m] - sc[s][1][m] for s in seeds]
        out[m] = _paired([x], "rerun", "table") | {"diffs": x}
    return out


def rewards_comparison(t: dict, t_raw: dict) -> dict:
    """TD3+BC on the raw rewards of its code (rewards/) minus TD3+BC on IQL's scaled rewards (the
    table's column, runs/), paired by dataset and seed: per dataset and over the datasets with a
    pair, each with its CI, p-value and verdict (the choice's two sides, measured)."""
    merged = {"cells": dict(t["cells"]), "seeds": dict(t["seeds"])}
    for (d, a), c in t_raw["cells"].items():
        if a == "td3bc":
            merged["cells"][(d, "td3bc_raw")], merged["seeds"][(d, "td3bc_raw")] = c, t_raw["seeds"][(d, a)]
    per, strata = paired_by_dataset(merged, "td3bc_raw", "td3bc", ("raw", "scaled"))
    out = {"per_dataset": per}
    if per:
        out["total"] = {"datasets": list(per)} | {m: _paired(strata[m], "raw", "scaled") for m, _ in METRICS}
    return out


def transport_runs(root: Path) -> list[Path]:
    """The finished Q-DOT runs on medium-replay, seed 0, whose checkpoint is kept (commit_finished.sh)."""
    return sorted(p.parent for p in root.glob("qdot/*-medium-replay-d4rl-v5/default/s0/checkpoint.msgpack")
                  if (p.parent / "final.json").exists())


def d4rl_score(env_id: str, ret: float) -> float:
    lo, hi = registry.D4RL_REF[registry.locomotion_task(env_id)]
    return 100.0 * (ret - lo) / (hi - lo)


def peer_files(ref_root: Path):
    """Each peer file ``<algo>-<peer>/<dataset>-s<seed>.jsonl`` under ``ref_root`` with a header line:
    (header, evaluation lines, algo, peer, dataset, seed, its environment id)."""
    for f in sorted(ref_root.glob("*-*/*-s*.jsonl")) if ref_root.exists() else []:
        rows = [json.loads(x) for x in f.read_text().splitlines() if x.strip()]
        if not rows:
            continue
        algo, peer = f.parent.name.split("-", 1)
        ds, seed = f.stem.rsplit("-s", 1)
        yield rows[0], rows[1:], algo, peer, ds, int(seed), rows[0].get("env_id") or ds.split("-", 1)[0]


def reference_comparison(ref_root: Path, t: dict) -> dict:
    """The peer's finished 100k runs (``<algo>-<peer>/<dataset>-s<seed>.jsonl``: a header line, then one
    line per evaluation with ``step``, ``return``, ``normalized``) beside qdot's run of the same
    algorithm, dataset and seed and qdot's spread over seeds. The peer's scores are recomputed here
    from ``return`` on D4RL's scale (``peer_score``): an older file's ``normalized`` uses the file's
    own reference returns (qdot's, for a generated file), a newer one's the header's ``ref_scale``.
    Its own numbers are kept as ``peer_normalized``, with that scale."""
    out = {}
    for head, evals, algo, peer, ds, seed, env in peer_files(ref_root):
        if not evals or evals[-1].get("step") != head.get("steps") or head.get("steps") != STEPS:
            continue  # just started or unfinished
        sc = [d4rl_score(env, e["return"]) for e in evals]
        cell = t["cells"].get((ds, algo))
        same = None
        if cell is not None and seed in t["seeds"][(ds, algo)]:
            i = t["seeds"][(ds, algo)].index(seed)
            same = {m: cell[m][i] for m, _ in METRICS}
        out[f"{algo}|{peer}|{ds}|s{seed}"] = {
            "algo": algo, "peer": peer, "dataset": ds, "seed": seed,
            "peer_versions": {k: head[k] for k in ("d3rlpy", "torch", "gymnasium") if k in head},
            "peer_score": {"final": sc[-1], "last3": float(np.mean(sc[-3:]))},
            "peer_normalized": {"final": evals[-1].get("normalized"),
                                "last3": float(np.mean([e.get("normalized", np.nan) for e in evals[-3:]])),
                                "ref_scale": head.get("ref_scale", "dataset (no ref_scale in the header)")},
            "qdot_same_seed": same,
            "qdot_over_seeds": None if cell is None else {m: base().spread(cell[m]) for m, _ in METRICS},
            "within_seed_noise": seed_noise(cell["last3"] if cell else [], float(np.mean(sc[-3:])))}
    return out


def peer_progress(ref_root: Path, runs_root: Path) -> list[dict]:
    """The peer's pairs still in progress (a peer file or qdot's run of the same algorithm, dataset and
    seed not yet at 100k; a pair with both finished is :func:`reference_comparison`'s): how far each side
    is, both scores at the latest step both have evaluated, and qdot's minus the peer's averaged over
    every step both have evaluated. Both scores from ``return`` on D4RL's scale, as the finished table's.
    One seed per pair, so a lead while the runs go on, not a test."""
    out = []
    for head, evals, algo, peer, ds, seed, env in peer_files(ref_root):
        run = runs_root / algo / ds / "default" / f"s{seed}"
        ev = run / "evaluations.jsonl"
        ours = [json.loads(x) for x in ev.read_text().splitlines() if x.strip()] if ev.exists() else []
        peer_done = bool(evals) and evals[-1].get("step") == head.get("steps") == STEPS
        if peer_done and (run / "final.json").exists():
            continue  # finished on both sides: the table of finished pairs
        mine = {e["step"]: d4rl_score(env, e["return"]) for e in ours}
        theirs = {e["step"]: d4rl_score(env, e["return"]) for e in evals}
        common = sorted(set(mine) & set(theirs))
        row = {"algo": algo, "peer": peer, "dataset": ds, "seed": seed,
               "qdot_step": max(mine, default=0), "peer_step": max(theirs, default=0), "common": len(common)}
        if common:
            k = common[-1]
            row |= {"at": k, "qdot": mine[k], "peer_score": theirs[k],
                    "mean_diff": float(np.mean([mine[j] - theirs[j] for j in common]))}
        out.append(row)
    return out


def permutation_p(x, y) -> dict:
    """Two-sided two-sample permutation test of "equal means": every split of the pooled values into
    groups of len(x) and len(y); p = the share of splits whose |mean difference| reaches the observed
    one (with 3 and 3 seeds there are 20 splits, so p is 0.1 at the least)."""
    import itertools

    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    pool, n = np.concatenate([x, y]), len(x)
    obs = abs(x.mean() - y.mean())
    tol = 1e-9 * max(np.abs(pool).sum(), 1e-12)
    hits = total = 0
    for idx in itertools.combinations(range(len(pool)), n):
        mask = np.zeros(len(pool), bool)
        mask[list(idx)] = True
        hits += abs(pool[mask].mean() - pool[~mask].mean()) >= obs - tol
        total += 1
    return {"p": hits / total, "method": "exact", "splits": total}


def unpaired_ci(x, y, reps: int = BOOT_REPS, seed: int = BOOT_SEED) -> list[float] | None:
    """Percentile 95% CI of mean(x) - mean(y), resampling each group's seeds with replacement on its
    own (the two implementations' seeds are not pairs). None while a group has a single seed."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if min(len(x), len(y)) < 2:
        return None
    rng = np.random.default_rng(seed)
    d = (x[rng.integers(0, len(x), size=(reps, len(x)))].mean(axis=1)
         - y[rng.integers(0, len(y), size=(reps, len(y)))].mean(axis=1))
    lo, hi = np.percentile(d, [2.5, 97.5])
    return [float(lo), float(hi)]


def peer_over_seeds(reference: dict, t: dict) -> dict:
    """Per algorithm, peer and dataset with at least 2 peer seeds: qdot's mean over its seeds minus
    the peer's over its, per metric, with :func:`unpaired_ci` and :func:`permutation_p`; "not
    separable" unless the CI excludes 0 and p < TEST_LEVEL (the CQL/DT issue's "agree within the
    seeds' spread")."""
    groups = defaultdict(dict)
    for v in reference.values():
        groups[(v["algo"], v["peer"], v["dataset"])][v["seed"]] = v["peer_score"]
    out = {}
    for (algo, peer, ds), by_seed in sorted(groups.items()):
        cell = t["cells"].get((ds, algo))
        if len(by_seed) < 2 or cell is None or len(cell["last3"]) < 2:
            continue
        row = {"algo": algo, "peer": peer, "dataset": ds, "peer_seeds": sorted(by_seed),
               "qdot_seeds": list(t["seeds"][(ds, algo)])}
        for m, _ in METRICS:
            ours, theirs = list(cell[m]), [by_seed[k][m] for k in sorted(by_seed)]
            ci, test = unpaired_ci(ours, theirs), permutation_p(ours, theirs)
            row[m] = {"qdot": float(np.mean(ours)), "peer": float(np.mean(theirs)),
                      "diff": float(np.mean(ours) - np.mean(theirs)), "ci": ci, "p": test["p"],
                      "splits": test["splits"], "verdict": verdict(ci, "qdot", peer, p=test["p"])}
        out[f"{algo}|{peer}|{ds}"] = row
    return out


def seed_noise(ours, peer: float) -> dict | None:
    """Whether a peer's score (one seed) is consistent with qdot's seeds: inside the 95% prediction
    interval for one more seed of qdot, mean ± t(0.975, n - 1) · sd · sqrt(1 + 1/n), with the sample
    standard deviation over qdot's n seeds (normal seeds assumed). None with fewer than 2 seeds: no
    spread to judge by. With 3 seeds the half-width is 4.97 sd (t(0.975, 2) = 4.30): mean ± 2 sd, the
    band used before 2026-12-18, ignored how little 3 seeds say about the spread and called too much
    a disagreement."""
    from scipy import stats

    if len(ours) < 2:
        return None
    x = np.asarray(ours, dtype=np.float64)
    n, m, sd = len(x), float(x.mean()), float(x.std(ddof=1))
    half = float(stats.t.ppf(0.975, n - 1)) * sd * float(np.sqrt(1.0 + 1.0 / n))
    band = [m - half, m + half]
    return {"band": band, "within": bool(band[0] <= peer <= band[1]),
            "method": f"95% prediction interval for one more seed (t, {n - 1} df)"}


#: "Still learning at 100k?": the mean of the last three evaluations against the mean of the three
#: around the run's middle (45k, 50k, 55k), per seed.
TREND_LATE, TREND_MIDDLE = (90_000, 95_000, 100_000), (45_000, 50_000, 55_000)


def trends(runs_root: Path) -> dict:
    """Per dataset and column, whether its runs were still improving when the budget ended: each
    seed's mean normalised score at TREND_LATE minus its mean at TREND_MIDDLE, their mean over seeds
    with a bootstrap 95% CI over seeds and the sign-flip test; "rising" or "falling" when the CI
    excludes 0 and p < TEST_LEVEL, else "flat or not separable" (with 3 seeds always: p >= 0.25).
    ``up``: how many seeds rose. Per column, how many datasets fall in each class, and on how many
    every seed rose."""
    per = defaultdict(dict)
    for r in base().finished(runs_root):
        by = {e["step"]: e["normalized_score"] for e in r.evaluations if e.get("normalized_score") is not None}
        if all(k in by for k in TREND_LATE + TREND_MIDDLE):
            per[(r.dataset, r.algo)][r.seed] = (float(np.mean([by[k] for k in TREND_LATE]))
                                                - float(np.mean([by[k] for k in TREND_MIDDLE])))
    cells = {}
    counts = defaultdict(lambda: {"rising": 0, "falling": 0, "flat or not separable": 0, "every seed up": 0})
    order = lambda kv: (DATASETS.index(kv[0][0]) if kv[0][0] in DATASETS else len(DATASETS), kv[0][0],  # noqa: E731
                        ALGO_ORDER.index(kv[0][1]) if kv[0][1] in ALGO_ORDER else len(ALGO_ORDER), kv[0][1])
    for (d, a), by_seed in sorted(per.items(), key=order):
        x = [by_seed[k] for k in sorted(by_seed)]
        ci, sf = bootstrap_ci([x]), sign_flip_p([x])
        word = {"not separable": "flat or not separable", "up > down": "rising", "down > up": "falling"}[
            verdict(ci, "up", "down", p=sf["p"])]
        up = int(sum(v > 0 for v in x))
        cells[f"{d}|{a}"] = {"seeds": sorted(by_seed), "diff": float(np.mean(x)), "ci": ci, "sign_flip": sf,
                             "up": up, "verdict": word}
        counts[a][word] += 1
        counts[a]["every seed up"] += int(up == len(x))
    return {"late": list(TREND_LATE), "middle": list(TREND_MIDDLE), "cells": cells, "per_column": dict(counts)}


#: The critic's logged metrics: IQL's Q and V losses and estimates, which Q-DOT learns alike (the
#: actor never enters them).
CRITIC_KEYS = ("q", "v", "critic_loss", "value_loss")


def _critic_rows(run_dir: Path) -> list[dict]:
    return [json.loads(x) for x in (Path(run_dir) / "metrics.jsonl").read_text().splitlines() if x.strip()]


def _same_critic(a: list[dict], b: list[dict]) -> bool:
    return len(a) == len(b) > 0 and all(x.get("step") == y.get("step") and all(x.get(k) == y.get(k) for k in CRITIC_KEYS)
                                        for x, y in zip(a, b))


def schedule_pairs(runs_root: Path, root_1m: Path) -> list[dict]:
    """Each algorithm, dataset and seed with a finished 100k run and a finished 1M run: whether the two
    log identical critic metrics (CRITIC_KEYS) at every step the 100k run logged. The critic has no
    schedule, so where they are identical the two runs differ up to 100k only in the actor's learning
    rate (decayed to 0 by 100k in one, still at 98% of its peak at 100k in the other)."""
    short = {(r.algo, r.dataset, r.seed): Path(r.path) for r in base().finished(runs_root)}
    out = []
    for r in base(STEPS_1M).finished(root_1m):
        key = (r.algo, r.dataset, r.seed)
        if key in short:
            a = _critic_rows(short[key])
            b = [x for x in _critic_rows(Path(r.path)) if x.get("step", 0) <= STEPS]
            out.append({"algo": r.algo, "dataset": r.dataset, "seed": r.seed, "steps_compared": len(a),
                        "identical": _same_critic(a, b)})
    return sorted(out, key=lambda v: (v["algo"], v["dataset"], v["seed"]))


def shared_critic(*roots: Path) -> dict:
    """Per root (runs/, runs_1m/): of the dataset-seed pairs where IQL and Q-DOT have both finished, how
    many log bit-identical critic metrics (CRITIC_KEYS) at every logged step. Q-DOT learns IQL's Q and
    V from the data alone, and the two share a seed's initialisation and batches, so identical critics
    mean that Q-DOT − IQL on a pair measures the policy extraction alone (a seed's pair shares every
    random number the critic uses); ``differ`` lists the pairs where they part."""
    out = {}
    for root in roots:
        runs = {(r.algo, r.dataset, r.seed): Path(r.path) for r in base().finished(root)}
        pairs, differ = 0, []
        for (a, d, seed), q_dir in sorted(runs.items()):
            if a != "qdot" or ("iql", d, seed) not in runs:
                continue
            pairs += 1
            if not _same_critic(_critic_rows(q_dir), _critic_rows(runs[("iql", d, seed)])):
                differ.append(f"{d} s{seed}")
        out[Path(root).name] = {"pairs": pairs, "identical": pairs - len(differ), "differ": differ}
    return out


def core_hours(runs_root: Path, root_1m: Path, alpha_root: Path) -> dict:
    """Core-hours of the finished runs per column (the old table's core_seconds: training from the
    logged rates, evaluation from final.json), tier 4 and the ablation apart."""
    hours = defaultdict(float)
    for r in base().finished(runs_root):
        hours[r.algo] += base().core_seconds(r) / 3600
    for r in base(STEPS_1M).finished(root_1m):
        hours[f"{r.algo} (1M, tier 4)"] += base().core_seconds(r) / 3600
    for r in base().finished(alpha_root):
        hours["qdot (alpha ablation)"] += base().core_seconds(r) / 3600
    rank = {a: i for i, a in enumerate(ALGO_ORDER)}
    keys = sorted(hours, key=lambda k: (rank.get(k.split(" ")[0], len(rank)), k))
    return {k: round(hours[k], 2) for k in keys} | {"total": round(sum(hours.values()), 2)}


# ---------------------------------------------------------------- against the old table

#: The old 100k table's run directories (third recipe, qdot's own reference scale).
OLD_RUNS = HERE.parent / "table1" / "runs"
#: A cell departs from the paper when its mean is more than this many points from the paper's.
DEPARTURE = 10.0


def old_id(d: str) -> str:
    return d.replace("-d4rl-v5", "-v5")


def old_comparison(t: dict, old_root: Path, metric: str = "last3") -> dict:
    """Per dataset and column with SEEDS seeds in both tables: the old table's mean (on its
    third-recipe dataset, qdot's reference scale), this table's (D4RL-matched data, D4RL's scale),
    the paper's, each table's distance from the paper and what happened to a departure (|distance| >
    DEPARTURE): "went away", "stayed", "new" or "none". Read from the old table's run directories
    ``old_root`` (OLD_RUNS for this table) with the old table's ``collect``."""
    if not Path(old_root).exists():
        return {"metric": metric, "departure": DEPARTURE, "cells": {}, "counts": {}}
    prev = base().collect(Path(old_root))  # collect reads any run directories at STEPS, whatever DATASETS
    cells, counts = {}, defaultdict(int)
    for i, d in enumerate(DATASETS):
        for a in ALGO_ORDER:
            new, was = t["cells"].get((d, a)), prev["cells"].get((old_id(d), a))
            if not new or not was or len(new[metric]) < SEEDS or len(was[metric]) < SEEDS:
                continue
            n, o, paper = float(np.mean(new[metric])), float(np.mean(was[metric])), PAPER[a][i]
            far_new, far_old = abs(n - paper) > DEPARTURE, abs(o - paper) > DEPARTURE
            fate = ("stayed" if far_new else "went away") if far_old else ("new" if far_new else "none")
            counts[fate] += 1
            cells[f"{d}|{a}"] = {"dataset": d, "old_dataset": old_id(d), "algo": a, "old": o, "new": n,
                                 "paper": paper, "old_minus_paper": o - paper, "new_minus_paper": n - paper,
                                 "departure": fate}
    return {"metric": metric, "departure": DEPARTURE, "cells": cells, "counts": dict(counts)}


def data_files(roots) -> dict:
    """Per dataset, the files its finished runs trained on: each distinct (data.sha256, CPU class) with
    its run count, from config.json (``data.sha256``) and final.json (``machine.cpu_class``); runs from
    before either was recorded count under None. The d4rl recipe's medium and expert files differ
    between CPU classes (docs/datasets.md), so a row should hold one file (data_pins.py); ``mixed``
    lists the datasets whose runs recorded more than one hash."""
    from qdot.experiments.runs import find_runs

    files: dict = {}
    for r in find_runs([p for p in roots if Path(p).exists()]):
        key = ((r.config.get("data") or {}).get("sha256"), (r.final.get("machine") or {}).get("cpu_class"))
        by = files.setdefault(r.dataset, {})
        by[key] = by.get(key, 0) + 1
    out = {d: [{"sha256": k[0], "cpu_class": k[1], "runs": n} for k, n in sorted(v.items(), key=lambda kv: (kv[0][0] is not None, kv[0][0] or "", kv[0][1] or ""))]
           for d, v in sorted(files.items())}
    mixed = sorted(d for d, v in out.items() if len({e["sha256"] for e in v if e["sha256"]}) > 1)
    return {"datasets": out, "mixed": mixed}


# ---------------------------------------------------------------- the summary and its rendering


def summary(root: Path = HERE, transport: bool = True, rliable: bool = True,
            old_root: Path | None = None) -> tuple[dict, dict]:
    """(everything the table and the figures report, the 100k runs' cells as the old table's
    ``collect`` gives them), from the run directories under ``root`` and, for the comparison with the
    old table, under ``old_root`` (default: ``table1/runs`` beside ``root``, i.e. OLD_RUNS)."""
    old_root = Path(root).parent / "table1" / "runs" if old_root is None else Path(old_root)
    runs, r1m, alpha, rewards = root / "runs", root / "runs_1m", root / "alpha", root / "rewards"
    scoring = check_scales([runs, r1m, alpha, rewards])
    t, t1m = base().collect(runs), base(STEPS_1M).collect(r1m)
    commits = {"runs": t["commits"], "runs_1m": t1m["commits"],
               "alpha": sorted({r.final.get("commit", "?") for r in base().finished(alpha)})}
    ref = reference_comparison(root / "reference", t)
    return {"steps": STEPS, "datasets": DATASETS, "scoring": scoring, "commits": commits,
            "cells": {f"{d}|{a}": {m: base().spread(v) for m, v in c.items()} for (d, a), c in t["cells"].items()},
            "ranking": ranking(t), "common_rows": common_rows(t), "paper_locomotion_total": {a: round(sum(v), 1) for a, v in PAPER.items()},
            "qdot_minus_iql": qdot_minus_iql(t),
            "rliable": rliable_summary(runs) if rliable else None,
            "tier4": tier4(t, t1m), "alpha": alpha_summary(alpha),
            "alpha_vs_paper": alpha_paired(alpha), "alpha_rerun": alpha_rerun(runs, alpha),
            "td3bc_rewards": rewards_comparison(t, base().collect(rewards)),
            "transport": [base().transport_stats(d) for d in transport_runs(runs)] if transport else [],
            "trends": trends(runs), "shared_critic": shared_critic(runs, r1m), "schedule_pairs": schedule_pairs(runs, r1m),
            "core_hours": core_hours(runs, r1m, alpha), "data_files": data_files([runs, r1m, alpha]),
            "reference": ref, "reference_over_seeds": peer_over_seeds(ref, t),
            "peer_progress": peer_progress(root / "reference", runs),
            "old_table": old_comparison(t, old_root)}, t


def _f(x: float, sign: bool = False) -> str:
    return f"{x:+.1f}" if sign else f"{x:.1f}"


def render_table(t: dict, fmt: str = "md") -> str:
    """Both metrics: a row per dataset (mean ± s.e. over seeds; the seed count in brackets where it
    is not 3; the best of ours in bold), the paper's row under it, then the totals, ours and the paper's."""
    md = fmt == "md"
    bold = (lambda s: f"**{s}**") if md else (lambda s: f"\\textbf{{{s}}}")
    pm = " ± " if md else " $\\pm$ "
    paper_label = (lambda s: f"*paper: {s}*") if md else (lambda s: f"\\quad paper: {s}")
    header = ["dataset"] + [ALGO_NAMES[a] for a in ALGO_ORDER]
    out = []
    for metric, title in METRICS:
        rows = []
        for i, d in enumerate(DATASETS):
            means = {a: mean_stderr(t["cells"][(d, a)][metric]) for a in ALGO_ORDER if (d, a) in t["cells"]}
            best = max(m for m, _ in means.values()) if means else None
            row = [d]
            for a in ALGO_ORDER:
                if a not in means:
                    row.append("–")
                    continue
                n = cell_seeds(t, d, a, metric)
                s = f"{means[a][0]:.1f}{pm}{means[a][1]:.1f}" + ("" if n == SEEDS else f" ({n})")
                row.append(bold(s) if means[a][0] == best else s)
            rows += [row, [paper_label(paper_id(d))] + [_f(PAPER[a][i]) for a in ALGO_ORDER]]
        groups = [(f"{e} total", [d for d in DATASETS if d.startswith(e + "-")]) for e in ENVS]
        for label, group in groups + [("locomotion total", DATASETS)]:
            vals = totals(t, metric, group)
            best = max(vals.values()) if vals else None
            rows.append([label] + ["–" if a not in vals else (bold(_f(vals[a])) if vals[a] == best else _f(vals[a]))
                                   for a in ALGO_ORDER])
            rows.append([paper_label(label)] + [_f(sum(PAPER[a][DATASETS.index(d)] for d in group))
                                                for a in ALGO_ORDER])
        note = (f"{title}; mean ± standard error over seeds (in brackets the number of seeds where it is not 3; "
                f"IQL and Q-DOT have 5 after tier 2); 100,000 steps, D4RL's reference scale; a total only for a "
                f"column with at least 3 seeds on every dataset of the sum. Paper rows: the paper's Table 1 "
                f"(D4RL v2 datasets, 1M steps; DT and CQL as the paper copies them from the IQL paper), the "
                f"reference ours are read against, not a target for the same numbers; paper totals summed from "
                f"its rows. Commits: {', '.join(c[:10] for c in t['commits']) or 'none yet'}.")
        if md:
            lines = [f"### {title}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
            out.append("\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows]) + f"\n\n{note}\n")
        else:
            body = [" & ".join(header) + " \\\\", "\\midrule"] + [" & ".join(r) + " \\\\" for r in rows]
            out.append("% " + title + "\n\\begin{tabular}{l" + "r" * len(ALGO_ORDER) + "}\n\\toprule\n"
                       + "\n".join(body).replace("%", "\\%").replace("–", "--")
                       + "\n\\bottomrule\n\\end{tabular}\n% " + note + "\n")
    return "\n".join(out)


def _ci(ci) -> str:
    return "–" if ci is None else f"[{ci[0]:+.1f}, {ci[1]:+.1f}]"


def _p(sf: dict) -> str:
    return f"{sf['p']:.3g} ({'exact' if sf['method'] == 'exact' else 'MC'}, {sf['pairs']} pairs)"


def _paired_cells(v: dict) -> str:
    """A paired row's cells for both metrics: difference [CI] | p | verdict."""
    return " | ".join(f"{_f(v[m]['diff'], True)} {_ci(v[m]['ci'])} | {_p(v[m]['sign_flip'])} | {v[m]['verdict']}"
                      for m, _ in METRICS)


def render_sections(s: dict) -> str:
    """Markdown of the statistics, tier 4, the ablation, transport, core-hours, commits and peers."""
    out = []
    g = s["qdot_minus_iql"]
    out += ["### Q-DOT − IQL, paired by dataset and seed", "",
            "| dataset | seeds | final: Q-DOT − IQL [95% CI] | p | final | last three [95% CI] | p | last three | paper |",
            "|---|---|---|---|---|---|---|---|---|"]
    for d, v in g["per_dataset"].items():
        out.append(f"| {d} | {','.join(map(str, v['seeds']))} | " + _paired_cells(v) + f" | {_f(v['paper'], True)} |")
    if "total" in g:
        v = g["total"]
        out.append(f"| **total** ({len(v['datasets'])} datasets{'' if v['complete'] else ', incomplete'}) | | "
                   + _paired_cells(v) + f" | {_f(v['paper'], True)} |")
    b = g["bootstrap"]
    out += ["", f"Per dataset the mean of the per-seed differences; the total is their sum over the datasets "
                f"listed. 95% CI: percentile bootstrap, seeds resampled within each dataset ({b['reps']} resamples, "
                f"seed {b['seed']}). p: two-sided sign-flip permutation test (every flip up to {FLIP_EXACT_MAX} "
                f"pairs, else {FLIP_MC} random flips, seed {FLIP_SEED}). \"not separable\": the CI contains 0, or "
                f"there is none (a dataset with a single pair), or p >= {TEST_LEVEL:g}; otherwise the order the CI "
                f"shows. With 3 pairs the percentile bootstrap excludes 0 whenever the three differences agree in "
                f"sign, while the sign-flip p is then 0.25 at the least, so one dataset's 3 seeds never order two "
                f"columns. Paper: Q-DOT − IQL in its Table 1.", ""]
    for m, title in METRICS:
        rk = s["ranking"][m]
        out += [f"### locomotion totals and distance from the paper ({title})", ""]
        if rk["qdot_rank"] is None:
            out.append("Q-DOT's locomotion total: not complete yet (it needs 3 seeds on all nine datasets).")
        else:
            order = ", ".join(f"{ALGO_NAMES[a]} {rk['locomotion_total'][a]:.1f}" for a in rk["order"])
            out.append(f"Q-DOT ranks {rk['qdot_rank']} of {rk['columns_ranked']} columns with a total ({order}); "
                       f"in the paper it ranks {rk['paper_qdot_rank']} of the same columns. Point totals are no "
                       f"claim; the paired differences over the nine rows are:")
            out += ["", "| Q-DOT − column | [95% CI] | p | pairs | |", "|---|---|---|---|---|"]
            out += [f"| Q-DOT − {ALGO_NAMES[b]} | {_f(v['diff'], True)} {_ci(v['ci'])} | {_p(v['sign_flip'])} | "
                    f"{v['pairs']} | {v['verdict']} |" for b, v in rk["qdot_minus"].items()]
            out += ["", "Per row the mean of the per-seed differences over the seeds both have, summed over the "
                    "nine rows; CI and p as in the Q-DOT − IQL table (a column's total averages all its seeds, so "
                    "where Q-DOT and IQL have 5 the pair's sum can differ from the difference of the totals)."]
        out += ["", "| column | rows with 3 seeds | ours on them | paper on them | ours − paper |", "|---|---|---|---|---|"]
        out += [f"| {ALGO_NAMES[a]} | {v['rows']} | {v['ours']:.1f} | {v['paper']:.1f} | {_f(v['ours_minus_paper'], True)} |"
                for a, v in rk["distance_from_paper"].items()]
        out.append("")
    for m, title in METRICS:
        c = s["common_rows"][m]
        if c["qdot_rank"] is None:
            continue
        out += [f"### every column on the same rows ({title})", "",
                f"The {len(c['datasets'])} rows on which every column run so far has {SEEDS} seeds or more: "
                + ", ".join(c["datasets"]) + f". Q-DOT ranks {c['qdot_rank']} of {len(c['columns'])} by its total on "
                f"them (in the paper {c['paper_qdot_rank']} of the same columns on the same rows). A partial table: "
                "the order of point totals is no claim; the paired differences below are.", "",
                "| column | total here | paper on the same rows | ours − paper | Q-DOT − column [95% CI] | p | pairs | |",
                "|---|---|---|---|---|---|---|---|"]
        for a in c["order"]:
            row = f"| {ALGO_NAMES[a]} | {c['totals'][a]:.1f} | {c['paper_totals'][a]:.1f} | " \
                  f"{_f(c['totals'][a] - c['paper_totals'][a], True)} | "
            v = c["qdot_minus"].get(a)
            row += (f"{_f(v['diff'], True)} {_ci(v['ci'])} | {_p(v['sign_flip'])} | {v['pairs']} | {v['verdict']} |"
                    if v else "– | – | – | |")
            out.append(row)
        out += ["", "Q-DOT − column: per row the mean of the per-seed differences over the seeds both have, "
                "summed over the rows; CI and p as in the Q-DOT − IQL table. A total averages all of a column's "
                "seeds, so where Q-DOT and IQL have 5 the pair's sum differs from the difference of the totals.", ""]
    rl = s.get("rliable")
    if rl and "skipped" not in rl:
        fmt = lambda c: f"{c['point']:.3f} [{c['ci_low']:.3f}, {c['ci_high']:.3f}]"  # noqa: E731
        out += ["### rliable: IQM and probability of improvement (final score / 100)", "",
                "| column | IQM [95% CI] | mean [95% CI] |", "|---|---|---|"]
        out += [f"| {ALGO_NAMES[a]} | {fmt(v['iqm'])} | {fmt(v['mean'])} |" for a, v in rl["aggregates"].items()]
        out += ["", "| P(Q-DOT > X) | [95% CI] | |", "|---|---|---|"]
        out += [f"| X = {ALGO_NAMES[k.split('>')[1]]} | {fmt(v)} | {v['verdict']} |"
                for k, v in rl["probability_of_improvement"].items()]
        out += ["", f"On the {len(rl['datasets'])} datasets Q-DOT has runs on ({', '.join(rl['datasets'])}), "
                    f"{rl['runs_per_dataset']} runs each (the first seeds); stratified bootstrap, "
                    f"{rl['bootstrap']['reps']} resamples, seed {rl['bootstrap']['seed']}. Columns without runs on "
                    f"all of them are left out: {', '.join(ALGO_NAMES[a] for a in rl['left_out']) or 'none'}. "
                    f"\"not separable\": the CI of P contains 0.5.", ""]
    elif rl:
        out += ["### rliable", "", f"skipped: {rl['skipped']}", ""]
    t4 = s["tier4"]
    out += [f"### tier 4: IQL and Q-DOT on {t4['dataset']}, 100k and 1M steps", "",
            "| steps | seeds | Q-DOT − IQL, final [95% CI] | p | | last three [95% CI] | p | |", "|---|---|---|---|---|---|---|---|"]
    for name in ("100k", "1m"):
        v = t4[f"qdot_minus_iql_{name}"]
        out.append(f"| {name.upper()} | – | no pair yet | | | | | |" if v is None else
                   f"| {name.upper()} | {','.join(map(str, v['seeds']))} | " + _paired_cells(v) + " |")
    out += [f"| paper (1M, hopper-medium-v2) | | {_f(t4['paper_qdot_minus_iql'], True)} | | | | | |", ""]
    if t4["cells_1m"]:
        out += ["| column (1M steps) | seeds | final | last three (980k, 990k, 1M) |", "|---|---|---|---|"]
        out += [f"| {ALGO_NAMES[a]} | {c['final']['seeds']} | {c['final']['mean']:.1f} ± {c['final']['stderr']:.1f} | "
                f"{c['last3']['mean']:.1f} ± {c['last3']['stderr']:.1f} |" for a, c in t4["cells_1m"].items()]
        out.append("")
    if s["alpha"]:
        out += [f"### Q-DOT's alpha ablation ({HOPPER_MEDIUM}, 100k steps)", "",
                "| alpha | seeds | final | last three |", "|---|---|---|---|"]
        out += [f"| {a} | {v['final']['seeds']} | {v['final']['mean']:.1f} ± {v['final']['stderr']:.1f} | "
                f"{v['last3']['mean']:.1f} ± {v['last3']['stderr']:.1f} |" for a, v in s["alpha"].items()]
        out.append("")
    if s.get("alpha_vs_paper"):
        out += [f"Each alpha minus the paper's alpha = {PAPER_ALPHA:g} (qdot's preset), paired by seed:", "",
                "| alpha | seeds | final: alpha − 20 [95% CI] | p | final | last three [95% CI] | p | last three |",
                "|---|---|---|---|---|---|---|---|"]
        out += [f"| {a} | {','.join(map(str, v['seeds']))} | " + _paired_cells(v) + " |"
                for a, v in s["alpha_vs_paper"].items()]
        out.append("")
    if rr := s.get("alpha_rerun"):
        same = "the same agent settings" if rr["same_agent_config"] else "**different agent settings**"
        out += [f"The ablation's alpha = {PAPER_ALPHA:g} runs against the table's Q-DOT on {HOPPER_MEDIUM} ({same}; "
                f"the table's at {', '.join(rr['table']['commits'])} on {', '.join(rr['table']['cpu_classes'])}, "
                f"the ablation's at {', '.join(rr['rerun']['commits'])} on {', '.join(rr['rerun']['cpu_classes'])}), "
                "paired by seed: what rerunning one configuration moves the score, the yardstick of the "
                "differences above.", "",
                "| | seeds | final: rerun − table [95% CI] | p | final | last three [95% CI] | p | last three |",
                "|---|---|---|---|---|---|---|---|",
                f"| alpha {PAPER_ALPHA:g} | {','.join(map(str, rr['seeds']))} | " + _paired_cells(rr) + " |", ""]
    rw = s.get("td3bc_rewards") or {}
    if rw.get("per_dataset"):
        out += ["### TD3+BC's rewards: raw (its code's, rewards/) minus IQL's scaled (the table's column)", "",
                "| dataset | seeds | final: raw − scaled [95% CI] | p | final | last three [95% CI] | p | last three |",
                "|---|---|---|---|---|---|---|---|"]
        rows = list(rw["per_dataset"].items()) + ([(f"**total** ({len(rw['total']['datasets'])} datasets)",
                                                     rw["total"] | {"seeds": []})] if "total" in rw else [])
        for d, v in rows:
            out.append(f"| {d} | {','.join(map(str, v['seeds']))} | " + _paired_cells(v) + " |")
        out += ["", "The same code, data, steps and seeds; only `--reward-transform` differs (`none` against "
                    "`auto`, IQL's x 1000 / (max − min trajectory return)). The statistics as for Q-DOT − IQL.", ""]
    if s["transport"]:
        out += ["### transport of low-return trajectories (Q-DOT, medium-replay, seed 0)", "",
                "| dataset | trajectories | Pearson r (return, mean ‖a − T(s, a)‖) | distance: lowest quarter | "
                "highest quarter |", "|---|---|---|---|---|"]
        out += [f"| {x['dataset']} | {x['trajectories']} | {x['pearson_r']:.3f} | {x['distance_low_quarter']:.4f} | "
                f"{x['distance_high_quarter']:.4f} |" for x in s["transport"]]
        out.append("")
    tr = s.get("trends") or {}
    if tr.get("cells"):
        late, mid = (", ".join(f"{k // 1000}k" for k in tr[x]) for x in ("late", "middle"))
        out += [f"### still learning at 100k? the last three evaluations ({late}) minus the three at the middle ({mid})",
                "", "| dataset | column | seeds | late − middle [95% CI] | p | seeds up | |",
                "|---|---|---|---|---|---|---|"]
        for key, v in tr["cells"].items():
            d, a = key.split("|")
            out.append(f"| {d} | {ALGO_NAMES[a]} | {','.join(map(str, v['seeds']))} | {_f(v['diff'], True)} "
                       f"{_ci(v['ci'])} | {_p(v['sign_flip'])} | {v['up']} of {len(v['seeds'])} | {v['verdict']} |")
        out += ["", "| column | rising | falling | flat or not separable | every seed up |", "|---|---|---|---|---|"]
        out += [f"| {ALGO_NAMES[a]} | {c['rising']} | {c['falling']} | {c['flat or not separable']} | "
                f"{c['every seed up']} |" for a, c in sorted(tr["per_column"].items(), key=lambda kv: ALGO_ORDER.index(kv[0]))]
        out += ["", "Per seed, the mean normalised score of the late evaluations minus that of the middle ones; "
                    "the mean over seeds, with a percentile bootstrap 95% CI over seeds (10000 resamples, seed 0) "
                    "and the two-sided sign-flip test. \"rising\" / \"falling\": the CI excludes 0 and "
                    f"p < {TEST_LEVEL:g}; with 3 seeds p is 0.25 at the least, so no cell is ordered and \"seeds "
                    "up\" says how many rose. A rising cell was still learning when the 100k budget (and its "
                    "compressed schedules) ended.", ""]
    sc = {k: v for k, v in (s.get("shared_critic") or {}).items() if v["pairs"]}
    if sc:
        out += ["### IQL and Q-DOT share their critic", ""]
        out += [f"* {k}/: {v['identical']} of {v['pairs']} dataset-seed pairs log identical Q, V and critic and "
                f"value losses at every logged step" + (f"; they differ on {', '.join(v['differ'])}" if v["differ"]
                                                         else "") + "." for k, v in sc.items()]
        out += ["", "Q-DOT learns IQL's Q and V (expectile regression and the TD loss on the data; the actor never "
                    "enters them), from the same seed's initialisation and batches, so on a pair with identical "
                    "critics Q-DOT − IQL measures the policy extraction alone: the pairing by dataset and seed "
                    "removes the critic's variance from the comparison.", ""]
    sp = s.get("schedule_pairs") or []
    if sp:
        out += ["A seed's 100k and 1M runs: " + "; ".join(
            f"{ALGO_NAMES.get(v['algo'], v['algo'])} {v['dataset']} seed {v['seed']}: "
            f"{'identical' if v['identical'] else '**not identical**'} critic metrics at the 100k run's "
            f"{v['steps_compared']} logged steps" for v in sp) + ". Where identical, the two runs differ up to 100k "
                "only in the actor's learning rate (the cosine decay fitted to each run's length).", ""]
    out += ["### core-hours of the finished runs", "", "| column | core-hours |", "|---|---|"]
    out += [f"| {ALGO_NAMES.get(k.split(' ')[0], k.split(' ')[0])}{k[len(k.split(' ')[0]):]} | {v:.2f} |"
            for k, v in s["core_hours"].items()]
    out += ["", "One pinned single-threaded process per core (run.sh): training time from the logged update "
                "rates, evaluation time from final.json.", "", "### commits of the runs", ""]
    out += [f"* {k}/: {', '.join(c[:10] for c in v) or 'none yet'}" for k, v in s["commits"].items()]
    df = s.get("data_files") or {"datasets": {}, "mixed": []}
    if df["datasets"]:
        out += ["", "### the data files of the runs", "",
                "Each dataset's finished runs by the file they trained on (config.json `data.sha256`) and the CPU class "
                "that computed them (final.json `machine.cpu_class`); the d4rl recipe's medium and expert files differ "
                "between CPU classes, so each row is kept on one file (`data_pins.json`). Runs from before either was "
                "recorded are *not recorded* (tier 1a's and tier 4's IQL seed 0: the x86_64-avx2 machine of 2026-12-17/18, "
                "`data_pins.json`).", "", "| dataset | file (sha256) | CPU class | runs |", "|---|---|---|---:|"]
        out += [f"| {d} | {e['sha256'][:16] + '…' if e['sha256'] else '*not recorded*'} | "
                f"{e['cpu_class'] or '*not recorded*'} | {e['runs']} |" for d, v in df["datasets"].items() for e in v]
        out += ["", ("**Rows on more than one file:** " + ", ".join(df["mixed"]) + ".") if df["mixed"]
                else "No row holds runs on two recorded files."]
    out += ["", "Scoring: " + ("; ".join(s["scoring"]) or "no runs yet") + ".", ""]
    ot = s.get("old_table") or {}
    if ot.get("cells"):
        out += ["### against the old 100k table (third-recipe data)", "",
                "| dataset | column | old table | this table | paper | old − paper | this − paper | departure |",
                "|---|---|---|---|---|---|---|---|"]
        out += [f"| {v['dataset']} | {ALGO_NAMES[v['algo']]} | {v['old']:.1f} | {v['new']:.1f} | {v['paper']:.1f} | "
                f"{_f(v['old_minus_paper'], True)} | {_f(v['new_minus_paper'], True)} | {v['departure']} |"
                for v in ot["cells"].values()]
        c = ot["counts"]
        out += ["", f"Mean of the last three evaluations over 3 seeds, on every dataset and column with 3 seeds in "
                    f"both tables. A departure: the mean is more than {ot['departure']:g} points from the paper's. "
                    f"Went away {c.get('went away', 0)}, stayed {c.get('stayed', 0)}, new {c.get('new', 0)}, "
                    f"none {c.get('none', 0)}. The old table is on its own datasets "
                    f"(`{{env}}-{{kind}}-v5`, third recipe) and qdot's own reference returns (its halfcheetah "
                    f"scale is about 1.3x more generous than D4RL's); this table is on D4RL's.", ""]
    if s["reference"]:
        out += ["### qdot against an independent implementation (same data, 100k steps, D4RL's scale)", "",
                "| algorithm | dataset | seed | peer: final | peer: last three | qdot, same seed: final | "
                "qdot, same seed: last three | qdot over seeds: last three | peer within qdot's seed noise? |",
                "|---|---|---|---|---|---|---|---|---|"]
        for v in s["reference"].values():
            same, over = v["qdot_same_seed"], v["qdot_over_seeds"]
            one = lambda m: "–" if same is None else f"{same[m]:.1f}"  # noqa: E731, B023
            seeds_cell = "–" if over is None else (f"{over['last3']['mean']:.1f} ± {over['last3']['stderr']:.1f} "
                                                   f"({over['last3']['seeds']} seeds)")
            out.append(f"| {ALGO_NAMES.get(v['algo'], v['algo'])} | {v['dataset']} | {v['seed']} | "
                       f"{v['peer']} {v['peer_score']['final']:.1f} | {v['peer_score']['last3']:.1f} | "
                       f"{one('final')} | {one('last3')} | {seeds_cell} | {_noise(v['within_seed_noise'])} |")
        out += ["", "The peer's scores recomputed from its returns on D4RL's reference scale (its own `normalized`, "
                    "on the scale its header names, is kept in summary.json as peer_normalized); its last three "
                    "are its last three evaluations. Seed noise: the 95% prediction interval for one more seed of "
                    "qdot's last three, mean ± t(0.975, n − 1) · sd · √(1 + 1/n) over qdot's n seeds (3 seeds: "
                    "± 4.97 sd); a peer outside it disagrees beyond seed noise (a single peer "
                    "seed, so a lead, not a test).", ""]
    if s.get("peer_progress"):
        out += ["#### pairs in progress (one seed each: a lead, not a test)", "",
                "| algorithm | dataset | seed | qdot: step | peer: step | latest common step | qdot there | "
                "peer there | qdot − peer, mean over the common steps |", "|---|---|---|---|---|---|---|---|---|"]
        for v in s["peer_progress"]:
            there = (f"{v['at']:,} | {v['qdot']:.1f} | {v['peer_score']:.1f} | {v['mean_diff']:+.1f} ({v['common']} steps)"
                     if v["common"] else "– | – | – | –")
            out.append(f"| {ALGO_NAMES.get(v['algo'], v['algo'])} ({v['peer']}) | {v['dataset']} | {v['seed']} | "
                       f"{v['qdot_step']:,} | {v['peer_step']:,} | {there} |")
        out += ["", "Both sides' scores from their returns on D4RL's reference scale; a pair leaves this table "
                    "for the finished pairs' when both runs reach 100k.", ""]
    if s.get("reference_over_seeds"):
        out += ["#### over seeds: qdot's mean minus the peer's", "",
                "| algorithm | dataset | seeds (qdot, peer) | qdot − peer, last three [95% CI], p | "
                "qdot − peer, final [95% CI], p |", "|---|---|---|---|---|"]
        for v in s["reference_over_seeds"].values():
            cells = [f"{v[m]['qdot']:.1f} − {v[m]['peer']:.1f} = {v[m]['diff']:+.1f} "
                     f"[{v[m]['ci'][0]:+.1f}, {v[m]['ci'][1]:+.1f}], p {v[m]['p']:.2f}: {v[m]['verdict']}"
                     for m in ("last3", "final")]
            out.append(f"| {ALGO_NAMES.get(v['algo'], v['algo'])} ({v['peer']}) | {v['dataset']} | "
                       f"{len(v['qdot_seeds'])}, {len(v['peer_seeds'])} | {cells[0]} | {cells[1]} |")
        out += ["", "Unpaired (the two implementations' seeds are not pairs): a bootstrap CI resampling each "
                    "group's seeds on its own, and a two-sided permutation test over every split of the pooled "
                    "seeds (3 and 3 seeds give 20 splits: p is 0.1 at the least, so such a row can only be "
                    f"\"not separable\"). An order needs a CI without 0 and p < {TEST_LEVEL:g}.", ""]
    return "\n".join(out) + "\n"


def _noise(v) -> str:
    if v is None:
        return "– (fewer than 2 seeds)"
    return f"{'yes' if v['within'] else '**no**'} [{v['band'][0]:.1f}, {v['band'][1]:.1f}]"


def figures(root: Path, out: Path) -> list[Path]:
    """curves.png (100k runs), transport.png and alpha.png, each skipped while it has no run."""
    from qdot.experiments import plots

    made = []
    done = [Path(r.path) for r in base().finished(root / "runs")]
    if done:
        made.append(plots.plot_curves(done, out / "curves.png"))
    if moved := transport_runs(root / "runs"):
        made.append(plots.plot_transport(moved, out / "transport.png"))
    if alpha := [Path(r.path) for r in base().finished(root / "alpha")]:
        made.append(plots.plot_alpha(alpha, out / "alpha.png"))
    return made


def write(root: Path = HERE, out: Path = HERE, transport: bool = True, rliable: bool = True,
          plots: bool = True) -> dict:
    s, t = summary(root, transport, rliable)
    (out / "table.md").write_text("# Table 1 on the D4RL-matched data (100k steps)\n\n" + render_table(t, "md")
                                  + "\n" + render_sections(s))
    (out / "table.tex").write_text(render_table(t, "tex"))
    (out / "summary.json").write_text(json.dumps(s, indent=2) + "\n")
    return s | {"figures": [str(p) for p in figures(root, out)] if plots else []}


def main(root: Path | None = None) -> None:
    """Write everything for the runs under ``root`` (default: this folder) into it; a refusal (runs
    on mixed or non-D4RL scales) is one ``summarise.py: error:`` line and exit status 2."""
    root = HERE if root is None else Path(root)
    try:
        s = write(root, root)
    except QdotError as err:
        print(f"summarise.py: error: {err}", file=sys.stderr)
        sys.exit(2)
    for f in s["figures"]:
        print(f"wrote {f}")
    print((root / "table.md").read_text())


if __name__ == "__main__":
    main()
