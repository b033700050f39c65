"""The paper's Table 1 layout from run directories: datasets as rows, algorithms as columns,
mean ± standard error of the final normalised score over seeds, the best per row in bold, and
totals per domain (sum of the per-dataset means)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from qdot.data import registry
from qdot.errors import DataError, writing
from qdot.experiments.runs import by_cell, find_runs, mean_stderr

#: Column order of the paper's Table 1: BC, 10%BC, DT, TD3+BC, CQL, IQL, AdvW, Q-DOT (only algorithms
#: present in the runs are shown).
ALGO_ORDER = ["bc", "pbc", "dt", "td3bc", "cql", "iql", "advw", "qdot"]
ALGO_NAMES = {"bc": "BC", "pbc": "10%BC", "dt": "DT", "td3bc": "TD3+BC", "cql": "CQL", "iql": "IQL",
              "advw": "AdvW", "qdot": "Q-DOT"}


#: Row order inside a domain, as in the paper's Table 1: by dataset kind, then by task.
KIND_ORDER = ["random", "medium", "medium-replay", "medium-expert", "expert", "full-replay"]


def _row_key(dataset: str, domain: str) -> tuple:
    name = dataset.rsplit("/", 1)[-1]
    stem = name.rsplit("-v", 1)[0] if "-v" in name else name
    task, _, kind = stem.partition("-")
    rank = KIND_ORDER.index(kind) if kind in KIND_ORDER else len(KIND_ORDER)
    return (domain, rank, kind, task, dataset)


def _scoring_key(score: dict) -> tuple:
    return (score.get("protocol"), score.get("scale"), score.get("ref_min"), score.get("ref_max"))


def _check_scoring(scored: dict, r) -> dict:
    """Refuse a run scored otherwise than the runs of its dataset already read (protocol, reference
    scale and reference returns): their scores would not be comparable in one row or cell."""
    score = registry.run_scoring(r.config)
    first = scored.setdefault(r.dataset, (r.path, score))
    if _scoring_key(first[1]) != _scoring_key(score):
        raise DataError(f"{first[0]} and {r.path} are scored differently on {r.dataset} "
                        f"({registry.describe_scoring(first[1])} against {registry.describe_scoring(score)}); "
                        f"tabulate them separately, or train both with the same --ref-scale")
    return score


def collect(paths) -> dict:
    runs = find_runs(paths)
    scored_runs = [r for r in runs if r.final.get("normalized_score") is not None]
    domains, steps, scored = {}, set(), {}
    for r in scored_runs:  # scoring first: runs on two scales get that reason, not "different settings"
        _check_scoring(scored, r)
        domains[r.dataset] = r.domain
        steps.add(r.final["steps"])
    cells = {k: [r.final["normalized_score"] for r in v]  # one setting over seeds per cell
             for k, v in by_cell(scored_runs).items()}
    algos = [a for a in ALGO_ORDER if any(k[1] == a for k in cells)] + sorted(
        {k[1] for k in cells} - set(ALGO_ORDER))
    datasets = sorted(domains, key=lambda d: _row_key(d, domains[d]))
    return {"cells": {k: mean_stderr(v) for k, v in cells.items()}, "n": {k: len(v) for k, v in cells.items()},
            "algos": algos, "datasets": datasets, "domains": domains, "steps": sorted(steps),
            "commits": sorted({r.final.get("commit", "?") for r in runs}),
            "scoring": sorted({registry.describe_scoring(score) for _, score in scored.values()})}


def _totals(t: dict) -> dict:
    totals = {}
    for dom in sorted(set(t["domains"].values())):
        for a in t["algos"]:
            vals = [t["cells"][(d, a)][0] for d in t["datasets"] if t["domains"][d] == dom and (d, a) in t["cells"]]
            complete = len(vals) == sum(1 for d in t["datasets"] if t["domains"][d] == dom)
            totals[(dom, a)] = float(np.sum(vals)) if vals and complete else None
    return totals


def render(t: dict, fmt: str = "markdown") -> str:
    algos, rows = t["algos"], []
    bold = (lambda s: f"**{s}**") if fmt == "markdown" else (lambda s: f"\\textbf{{{s}}}")
    pm = " ± " if fmt == "markdown" else " $\\pm$ "
    for d in t["datasets"]:
        means = {a: t["cells"][(d, a)][0] for a in algos if (d, a) in t["cells"]}
        best = max(means.values()) if means else None
        row = [d]
        for a in algos:
            if (d, a) not in t["cells"]:
                row.append("–")
                continue
            m, se = t["cells"][(d, a)]
            s = f"{m:.1f}{pm}{se:.1f}"
            row.append(bold(s) if m == best else s)
        rows.append(row)
    totals = _totals(t)
    for dom in sorted(set(t["domains"].values())):
        vals = {a: totals[(dom, a)] for a in algos if totals[(dom, a)] is not None}
        best = max(vals.values()) if vals else None
        rows.append([f"{dom} total"] + [("–" if a not in vals else
                                          (bold(f"{vals[a]:.1f}") if vals[a] == best else f"{vals[a]:.1f}"))
                                         for a in algos])
    header = ["dataset"] + [ALGO_NAMES.get(a, a) for a in algos]
    n = sorted(set(t["n"].values()))
    seeds = str(n[0]) if len(n) == 1 else f"{n[0]}-{n[-1]}"
    note = (f"Final normalised score, mean ± standard error over {seeds} seeds per cell; steps: {t['steps']}; "
            f"commits: {', '.join(c[:10] for c in t['commits'])}"
            + (f"; scored as: {'; '.join(t['scoring'])}" if t.get("scoring") else "") + ".")
    if fmt == "markdown":
        lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines) + f"\n\n{note}\n"
    body = [" & ".join(header) + " \\\\", "\\midrule"] + [" & ".join(r) + " \\\\" for r in rows]
    return ("\\begin{tabular}{l" + "r" * len(algos) + "}\n\\toprule\n" + "\n".join(body).replace("%", "\\%")
            + "\n\\bottomrule\n\\end{tabular}\n% " + note + "\n")


def write_table(paths, out: str) -> tuple[Path, Path]:
    t = collect(paths)
    if not t["cells"]:
        raise DataError(f"{', '.join(map(str, paths))}: no finished runs (directories with final.json) found")
    md, tex = Path(out).with_suffix(".md"), Path(out).with_suffix(".tex")
    with writing(f"--out {out}"):
        md.parent.mkdir(parents=True, exist_ok=True)
        md.write_text(render(t, "markdown"))
        tex.write_text(render(t, "latex"))
    return md, tex
