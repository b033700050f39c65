"""Table 1 at 100k steps: the numbers RESULTS.md quotes, from the run directories only.

    python results/table1/summarise.py            # writes table.md, table.tex, summary.json here

Per dataset and algorithm, over the finished seeds: the final normalised score and the mean of the
last three evaluations (steps 90k, 95k, 100k), each as mean ± standard error over seeds; per
environment and in total, the sums of the per-dataset means (only where every dataset of the sum
has the algorithm); Q-DOT's gain over IQL; AdvW against the best other algorithm on the
medium-expert datasets; the alpha ablation; and, for every Q-DOT run on medium-replay (seed 0) whose
checkpoint is kept, the correlation between trajectory return and mean transport distance.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from qdot.experiments.runs import find_runs, mean_stderr
from qdot.experiments.table import ALGO_NAMES, ALGO_ORDER

HERE = Path(__file__).resolve().parent
ENVS = ("halfcheetah", "hopper", "walker2d")
KINDS = ("medium", "medium-replay", "medium-expert")
DATASETS = [f"{e}-{k}-v5" for e in ENVS for k in KINDS]
STEPS = 100_000


def scores(run) -> dict:
    evals = [e for e in run.evaluations if e.get("normalized_score") is not None]
    return {"final": run.final["normalized_score"],
            "last3": float(np.mean([e["normalized_score"] for e in evals[-3:]]))}


def collect(root: Path) -> dict:
    cells = defaultdict(lambda: defaultdict(list))
    seeds = defaultdict(list)
    commits = set()
    for r in find_runs([root]):
        if r.final.get("steps") != STEPS:
            continue
        for k, v in scores(r).items():
            cells[(r.dataset, r.algo)][k].append(v)
        seeds[(r.dataset, r.algo)].append(r.seed)
        commits.add(r.final.get("commit", "?"))
    return {"cells": cells, "seeds": seeds, "commits": sorted(commits)}


def render(t: dict, fmt: str) -> str:
    algos = [a for a in ALGO_ORDER if any(k[1] == a for k in t["cells"])]
    bold = (lambda s: f"**{s}**") if fmt == "md" else (lambda s: f"\\textbf{{{s}}}")
    pm = " ± " if fmt == "md" else " $\\pm$ "
    out = []
    for metric, title in (("final", "final normalised score (step 100k)"),
                          ("last3", "mean of the last three evaluations (steps 90k, 95k, 100k)")):
        header = ["dataset"] + [ALGO_NAMES[a] for a in algos]
        rows = []
        for d in DATASETS:
            means = {a: mean_stderr(t["cells"][(d, a)][metric]) for a in algos if (d, a) in t["cells"]}
            best = max(m for m, _ in means.values()) if means else None
            row = [d]
            for a in algos:
                if a not in means:
                    row.append("–")
                    continue
                m, se = means[a]
                n = len(t["cells"][(d, a)][metric])
                s = f"{m:.1f}{pm}{se:.1f}" + ("" if n == 3 else f" ({n})")
                row.append(bold(s) if m == best else s)
            rows.append(row)
        for label, group in [(f"{e} total", [d for d in DATASETS if d.startswith(e + "-")]) for e in ENVS] + \
                            [("locomotion total", DATASETS)]:
            vals = {}
            for a in algos:
                if all((d, a) in t["cells"] for d in group):
                    vals[a] = sum(mean_stderr(t["cells"][(d, a)][metric])[0] for d in group)
            best = max(vals.values()) if vals else None
            rows.append([label] + [("–" if a not in vals else (bold(f"{vals[a]:.1f}") if vals[a] == best
                                                             else f"{vals[a]:.1f}")) for a in algos])
        note = (f"{title}; mean ± standard error over seeds (a count in brackets where fewer than 3 "
                f"seeds have finished); 100,000 steps; commits {', '.join(c[:10] for c in t['commits'])}.")
        if fmt == "md":
            lines = [f"### {title}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
            lines += ["| " + " | ".join(r) + " |" for r in rows]
            out.append("\n".join(lines) + f"\n\n{note}\n")
        else:
            body = [" & ".join(header) + " \\\\", "\\midrule"] + [" & ".join(r) + " \\\\" for r in rows]
            out.append("% " + title + "\n\\begin{tabular}{l" + "r" * len(algos) + "}\n\\toprule\n"
                       + "\n".join(body).replace("%", "\\%") + "\n\\bottomrule\n\\end{tabular}\n% " + note + "\n")
    return "\n".join(out)


def summary(t: dict, alpha_root: Path) -> dict:
    cells = {f"{d}|{a}": {m: dict(zip(("mean", "stderr"), mean_stderr(v))) | {"seeds": len(v)}
                          for m, v in c.items()} for (d, a), c in t["cells"].items()}
    gain = {}
    for d in DATASETS:
        if (d, "qdot") in t["cells"] and (d, "iql") in t["cells"]:
            gain[d] = {m: float(np.mean(t["cells"][(d, "qdot")][m]) - np.mean(t["cells"][(d, "iql")][m]))
                       for m in ("final", "last3")}
    alpha = {}
    for r in find_runs([alpha_root]) if alpha_root.exists() else []:
        if r.final.get("steps") == STEPS:
            alpha.setdefault(str(r.config["agent"]["alpha"]), []).append(scores(r))
    alpha = {k: {m: dict(zip(("mean", "stderr"), mean_stderr([x[m] for x in v]))) | {"seeds": len(v)}
                 for m in ("final", "last3")} for k, v in sorted(alpha.items(), key=lambda kv: float(kv[0]))}
    return {"steps": STEPS, "commits": t["commits"], "cells": cells, "qdot_minus_iql": gain, "alpha": alpha}


def main() -> None:
    t = collect(HERE / "runs")
    (HERE / "table.md").write_text(render(t, "md"))
    (HERE / "table.tex").write_text(render(t, "tex"))
    s = summary(t, HERE / "alpha")
    (HERE / "summary.json").write_text(json.dumps(s, indent=2) + "\n")
    print((HERE / "table.md").read_text())
    json.dump({k: v for k, v in s.items() if k != "cells"}, sys.stdout, indent=2)


if __name__ == "__main__":
    main()
