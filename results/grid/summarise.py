"""The numbers RESULTS.md quotes, computed from the run directories only.

    python results/grid/summarise.py > results/grid/summary.json

Per dataset: every algorithm's mean ± standard error; per environment and in total: sums; Q-DOT's
gain over IQL per dataset; AdvW against the best other algorithm on the medium-expert datasets;
and, for each Q-DOT run on medium-replay (seed 0), the Pearson and Spearman correlation between
trajectory return and mean transport distance ||a - T(s, a)|| over the dataset's trajectories.
"""

import json
import sys
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from qdot.experiments import plots, table
from qdot.experiments.runs import find_runs

ROOT = Path(__file__).resolve().parent / "runs"


def main() -> None:
    t = table.collect([ROOT])
    cells = {f"{d}|{a}": {"mean": m, "stderr": s, "seeds": t["n"][(d, a)]} for (d, a), (m, s) in t["cells"].items()}
    totals = {}
    for a in t["algos"]:
        vals = [t["cells"][(d, a)][0] for d in t["datasets"] if (d, a) in t["cells"]]
        totals[a] = {"total": float(np.sum(vals)), "datasets": len(vals)}
        for env in ("halfcheetah", "hopper", "walker2d"):
            ev = [t["cells"][(d, a)][0] for d in t["datasets"] if d.startswith(env + "-") and (d, a) in t["cells"]]
            totals[a][env] = float(np.sum(ev))
    gain = {d: t["cells"][(d, "qdot")][0] - t["cells"][(d, "iql")][0]
            for d in t["datasets"] if (d, "qdot") in t["cells"] and (d, "iql") in t["cells"]}
    advw_me = {}
    for d in t["datasets"]:
        if "medium-expert" in d and (d, "advw") in t["cells"]:
            others = {a: t["cells"][(d, a)][0] for a in t["algos"] if a != "advw" and (d, a) in t["cells"]}
            advw_me[d] = {"advw": t["cells"][(d, "advw")][0], "best_other": max(others.values()),
                          "best_other_algo": max(others, key=others.get)}
    transport = {}
    for run in sorted(ROOT.glob("qdot/*-medium-replay-v5/default/s0")):
        if (run / "checkpoint.msgpack").exists():
            ret, dist, name = plots.transport_points(run)
            lo, hi = np.quantile(ret, [0.25, 0.75])
            transport[name] = {"pearson": float(np.corrcoef(dist, ret)[0, 1]), "spearman": float(spearmanr(dist, ret).statistic),
                               "trajectories": len(ret),
                               "mean_dist_low_return_quartile": float(dist[ret <= lo].mean()),
                               "mean_dist_high_return_quartile": float(dist[ret >= hi].mean())}
    # evaluation cost (issue 5): seconds per evaluation (10 episodes, batched) against the training
    # time of the default interval (5000 steps) at each run's steady training speed (median
    # updates/s of its logged chunks after the first, which holds the compilation)
    eval_cost = {}
    for r in find_runs([ROOT]):
        f, n_evals = r.final, len(r.evaluations)
        if not f.get("train_s_this_session") or not n_evals:
            continue
        per_eval = f["eval_s_this_session"] / n_evals
        speeds = [json.loads(x)["updates_per_s"] for x in (r.path / "metrics.jsonl").read_text().splitlines()[1:]]
        train_5000 = 5000 / float(np.median(speeds))
        eval_cost.setdefault(r.algo, []).append(per_eval / (per_eval + train_5000))
    eval_share = {a: {"mean": float(np.mean(v)), "max": float(np.max(v)), "runs": len(v)} for a, v in eval_cost.items()}
    json.dump({"steps": t["steps"], "eval_share_at_default_interval": eval_share, "commits": t["commits"], "cells": cells, "totals": totals,
               "qdot_minus_iql": gain, "advw_on_medium_expert": advw_me, "transport": transport},
              sys.stdout, indent=2)


if __name__ == "__main__":
    main()
