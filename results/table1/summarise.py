"""Table 1 at 100k steps: the numbers RESULTS.md quotes, from the run directories only.

    python results/table1/summarise.py            # writes table.md, table.tex, summary.json and
                                                  # curves.png, transport.png, alpha.png here

Per dataset and algorithm, over the finished seeds: the final normalised score and the mean of the
last three evaluations (steps 90k, 95k, 100k), each as mean ± standard error over seeds; per
environment and in total, the sums of the per-dataset means (only where every dataset of the sum
has the algorithm with all three seeds); Q-DOT's gain over IQL, paired seed by seed; AdvW against the best other algorithm on the
medium-expert datasets; the alpha ablation; and, for every Q-DOT run on medium-replay (seed 0) whose
checkpoint is kept, the correlation between trajectory return and mean transport distance; Q-DOT
with and without ``--clip-transport`` on hopper-medium-v5 (the open question of clipping T); and the
core-hours the finished runs took; and qdot's runs against an independent implementation run on the
same data and budget (``reference/``, from ``benchmarks/peers/d3rlpy_scores.py``). Figures (skipped while they have no finished run to draw):
``curves.png`` (score against steps, every dataset and algorithm), ``transport.png`` (trajectory return
against mean transport distance, the paper's Figure 2) and ``alpha.png`` (the ablation, Figure 3).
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
#: Seeds per cell: a cell, a total or a gain is complete with this many.
SEEDS = 3
#: The paper's Table 1 (D4RL v2 datasets, 1M steps) for the algorithms run here, in DATASETS' order.
#: The datasets differ (qdot generates v5 datasets with D4RL's recipe), so these are the reference
#: the comparison is read against, not a target for the same numbers. Totals are summed from these
#: rows; the paper prints 692.4 for IQL (rows: 692.6) and 480.1 for AdvW (rows: 484.4).
PAPER = {"bc": [42.6, 36.6, 55.2, 52.9, 18.1, 52.5, 75.3, 26.0, 107.5],
         "pbc": [42.5, 40.6, 92.9, 56.9, 75.9, 110.9, 75.0, 62.5, 109.0],
         "td3bc": [48.3, 44.6, 90.7, 59.3, 60.9, 98.0, 83.7, 81.8, 110.1],
         "iql": [47.4, 44.2, 86.7, 66.3, 94.7, 91.5, 78.3, 73.9, 109.6],
         "advw": [48.6, 44.2, 22.6, 61.2, 48.1, 17.6, 80.7, 68.9, 92.5],
         "qdot": [47.9, 43.7, 89.6, 76.7, 97.4, 93.1, 83.0, 70.7, 110.3]}


def spread(values) -> dict:
    """Mean ± standard error over seeds, with the number of seeds."""
    return dict(zip(("mean", "stderr"), mean_stderr(values))) | {"seeds": len(values)}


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
                s = f"{m:.1f}{pm}{se:.1f}" + ("" if n == SEEDS else f" ({n})")
                row.append(bold(s) if m == best else s)
            rows.append(row)
        for label, group in [(f"{e} total", [d for d in DATASETS if d.startswith(e + "-")]) for e in ENVS] + \
                            [("locomotion total", DATASETS)]:
            vals = {}
            for a in algos:
                if all(len(t["cells"].get((d, a), {}).get(metric, [])) == SEEDS for d in group):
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


def core_seconds(run) -> float:
    """Wall seconds of one single-threaded run: training from its logged rates (one line per compiled
    call of ``steps_per_call`` updates; complete across resumes), evaluation from ``final.json``,
    scaled up by the share of training done in the last session when the run was resumed. A call
    logged at under a tenth of the run's median rate was paused (``kill -STOP`` while the test suite
    ran), not computing: it counts at the median rate."""
    rows = [json.loads(x) for x in (Path(run.path) / "metrics.jsonl").read_text().splitlines() if x.strip()]
    rates = sorted(m["updates_per_s"] for m in rows if m.get("updates_per_s"))
    median = rates[len(rates) // 2] if rates else 0.0
    train, prev = 0.0, 0
    for m in rows:
        if m.get("updates_per_s"):
            rate = m["updates_per_s"]
            train += (m["step"] - prev) / (rate if rate >= median / 10 else median)
        prev = m["step"]
    f = run.final
    last = f.get("train_s_this_session") or train
    return train + f.get("eval_s_this_session", 0.0) * (train / last if last else 1.0)


def transport_stats(run_dir: Path) -> dict:
    """Pearson r between trajectory return and mean ||a - T(s, a)||, and the mean distance of the
    lowest and highest quarter of trajectories by return (the paper: low-return data moves further)."""
    from qdot.experiments.plots import transport_points

    returns, dist, name = transport_points(run_dir)
    order = np.argsort(returns)
    q = max(len(order) // 4, 1)
    return {"dataset": name, "trajectories": int(len(returns)),
            "pearson_r": float(np.corrcoef(dist, returns)[0, 1]),
            "distance_low_quarter": float(dist[order[:q]].mean()),
            "distance_high_quarter": float(dist[order[-q:]].mean())}


def transport_runs(root: Path) -> list[Path]:
    return sorted(p.parent for p in root.glob("qdot/*-medium-replay-v5/default/s0/checkpoint.msgpack")
                  if (p.parent / "final.json").exists())


def finished(root: Path) -> list:
    return [r for r in find_runs([root]) if r.final.get("steps") == STEPS] if root.exists() else []


def render_paper(fmt: str = "md") -> str:
    """The paper's numbers in the layout of our table (markdown only)."""
    algos = [a for a in ALGO_ORDER if a in PAPER]
    lines = ["### the paper's Table 1 (D4RL v2 datasets, 1M steps), for reference", "",
             "| dataset | " + " | ".join(ALGO_NAMES[a] for a in algos) + " |", "|" + "---|" * (len(algos) + 1)]
    for i, d in enumerate(DATASETS):
        lines.append(f"| {d.replace('-v5', '-v2')} | " + " | ".join(f"{PAPER[a][i]:.1f}" for a in algos) + " |")
    for e in ENVS:
        idx = [i for i, d in enumerate(DATASETS) if d.startswith(e + "-")]
        lines.append(f"| {e} total | " + " | ".join(f"{sum(PAPER[a][i] for i in idx):.1f}" for a in algos) + " |")
    lines.append("| locomotion total | " + " | ".join(f"{sum(PAPER[a]):.1f}" for a in algos) + " |")
    lines += ["", "Totals summed from the rows; the paper prints 692.4 for IQL and 480.1 for AdvW."]
    return "\n".join(lines) + "\n"


def paired_gain(t: dict, d: str) -> dict | None:
    """Q-DOT minus IQL on dataset ``d``, seed by seed over the seeds both have finished (the mean of
    the per-seed differences; None without a common seed). ``complete``: all SEEDS seeds are in it,
    so that only such gains decide the largest-gain claim (one seed against three is not a finding)."""
    if (d, "qdot") not in t["cells"] or (d, "iql") not in t["cells"]:
        return None
    by_seed = {a: {s: {m: t["cells"][(d, a)][m][i] for m in ("final", "last3")}
                   for i, s in enumerate(t["seeds"][(d, a)])} for a in ("qdot", "iql")}
    common = sorted(set(by_seed["qdot"]) & set(by_seed["iql"]))
    if not common:
        return None
    out = {m: float(np.mean([by_seed["qdot"][s][m] - by_seed["iql"][s][m] for s in common]))
           for m in ("final", "last3")}
    return out | {"seeds": common, "complete": len(common) == SEEDS}


def totals(t: dict, metric: str = "final") -> dict:
    """Locomotion totals (sums of per-dataset means) of the algorithms with every dataset finished
    over all SEEDS seeds (a column with a missing seed has no total yet)."""
    out = {}
    for a in {a for _, a in t["cells"]}:
        if all(len(t["cells"].get((d, a), {}).get(metric, [])) == SEEDS for d in DATASETS):
            out[a] = float(sum(np.mean(t["cells"][(d, a)][metric]) for d in DATASETS))
    return dict(sorted(out.items()))


def last_metric(run, key: str):
    """The last logged value of a training metric (None when the run never logged it)."""
    rows = [json.loads(x) for x in (Path(run.path) / "metrics.jsonl").read_text().splitlines() if x.strip()]
    vals = [m[key] for m in rows if m.get(key) is not None]
    return float(vals[-1]) if vals else None


def clip_comparison(clip_root: Path, alpha_root: Path) -> dict:
    """The open question of SPEC 3, on hopper-medium-v5: Q-DOT with T clipped to the action box before
    the policy step (``--clip-transport``, the runs under ``clip_root``) against the paper's unclipped
    default at the same alpha = 20 (the ablation's alpha = 20 runs). Per variant: final and last-three
    scores (mean ± s.e. over seeds) and the share of transported actions outside the box at the last
    logged step (of T before any clipping: psi is trained the same way in both)."""
    groups = {"clip": [r for r in finished(clip_root) if r.config["agent"].get("clip_transport")],
              "no_clip": [r for r in finished(alpha_root)
                          if float(r.config["agent"].get("alpha", -1)) == 20.0
                          and not r.config["agent"].get("clip_transport")]}
    out = {}
    for name, rs in groups.items():
        if not rs:
            continue
        sc = [scores(r) for r in rs]
        frac = [v for v in (last_metric(r, "transport_outside_frac") for r in rs) if v is not None]
        out[name] = {m: dict(zip(("mean", "stderr"), mean_stderr([x[m] for x in sc]))) for m in ("final", "last3")}
        out[name] |= {"seeds": sorted(r.seed for r in rs),
                      "transport_outside_frac_last": float(np.mean(frac)) if frac else None}
    return out


def reference_comparison(ref_root: Path, t: dict) -> dict:
    """qdot's runs against an independent implementation on the same data and budget. ``ref_root``
    holds ``<algo>-<peer>/<dataset>-s<seed>.jsonl`` from ``benchmarks/peers/d3rlpy_scores.py`` (a header
    line, then one line per evaluation with ``normalized``). Per file: the peer's final and last-three
    scores, qdot's run of the same algorithm, dataset and seed, and qdot's mean ± s.e. over its seeds."""
    out = {}
    for f in sorted(ref_root.glob("*-*/*-s*.jsonl")) if ref_root.exists() else []:
        rows = [json.loads(x) for x in f.read_text().splitlines() if x.strip()]
        if len(rows) < 2:
            continue  # just started
        head, evals = rows[0], [r["normalized"] for r in rows[1:]]
        if rows[-1].get("step") != head.get("steps") or head.get("steps") != STEPS:
            continue  # unfinished
        algo, peer = f.parent.name.split("-", 1)
        ds, seed = f.stem.rsplit("-s", 1)
        cell = t["cells"].get((ds, algo))
        same = None
        if cell is not None and int(seed) in t["seeds"][(ds, algo)]:
            i = t["seeds"][(ds, algo)].index(int(seed))
            same = {m: cell[m][i] for m in ("final", "last3")}
        out[f"{algo}|{peer}|{ds}|s{seed}"] = {
            "algo": algo, "peer": peer, "dataset": ds, "seed": int(seed),
            "peer_versions": {k: head[k] for k in ("d3rlpy", "torch", "gymnasium") if k in head},
            "peer_score": {"final": evals[-1], "last3": float(np.mean(evals[-3:]))},
            "qdot_same_seed": same,
            "qdot_over_seeds": None if cell is None else
            {m: spread(cell[m]) for m in ("final", "last3")}}
    return out


def summary(t: dict, alpha_root: Path, runs_root: Path | None = None, transport: bool = True,
            clip_root: Path | None = None, ref_root: Path | None = None) -> dict:
    cells = {f"{d}|{a}": {m: spread(v) for m, v in c.items()} for (d, a), c in t["cells"].items()}
    gain = {d: g for d in DATASETS if (g := paired_gain(t, d)) is not None}
    alpha = {}
    for r in find_runs([alpha_root]) if alpha_root.exists() else []:
        if r.final.get("steps") == STEPS:
            alpha.setdefault(str(r.config["agent"]["alpha"]), []).append(scores(r))
    alpha = {k: {m: spread([x[m] for x in v]) for m in ("final", "last3")}
             for k, v in sorted(alpha.items(), key=lambda kv: float(kv[0]))}
    mean = lambda d, a: float(np.mean(t["cells"][(d, a)]["final"])) if (d, a) in t["cells"] else None
    advw_me = {}
    for d in [d for d in DATASETS if d.endswith("medium-expert-v5")]:
        if (d, "advw") in t["cells"]:
            others = {a: mean(d, a) for (dd, a) in t["cells"] if dd == d and a != "advw"}
            advw_me[d] = {"advw": mean(d, "advw"), "iql": mean(d, "iql"), "qdot": mean(d, "qdot"),
                          "best_other": max(others.items(), key=lambda kv: kv[1]) if others else None}
    hours = defaultdict(float)
    for r in finished(runs_root or HERE / "runs"):
        hours[r.algo] += core_seconds(r) / 3600
    for r in finished(alpha_root):
        hours["qdot (alpha ablation)"] += core_seconds(r) / 3600
    for r in finished(clip_root) if clip_root else []:
        hours["qdot (clip-transport)"] += core_seconds(r) / 3600
    hours = {k: round(v, 2) for k, v in sorted(hours.items())} | {"total": round(sum(hours.values()), 2)}
    moved = [transport_stats(d) for d in transport_runs(runs_root or HERE / "runs")] if transport else []
    return {"steps": STEPS, "commits": t["commits"], "cells": cells,
            "locomotion_total": {m: totals(t, m) for m in ("final", "last3")},
            "paper_locomotion_total": {a: round(sum(v), 1) for a, v in PAPER.items()},
            "qdot_minus_iql": gain, "alpha": alpha,
            "advw_on_medium_expert": advw_me, "transport": moved,
            "clip_transport": clip_comparison(clip_root, alpha_root) if clip_root else {},
            "reference": reference_comparison(ref_root, t) if ref_root else {},
            "core_hours": hours}


def render_ablations(s: dict) -> str:
    """Markdown tables of the alpha ablation and of --clip-transport (hopper-medium-v5), from summary()."""
    fmt = lambda c: f"{c['mean']:.1f} ± {c['stderr']:.1f}"  # noqa: E731
    out = []
    if s["alpha"]:
        out += ["### Q-DOT's alpha ablation (hopper-medium-v5, 100k steps)", "",
                "| alpha | seeds | final | last three |", "|---|---|---|---|"]
        out += [f"| {float(a):g} | {v['final']['seeds']} | {fmt(v['final'])} | {fmt(v['last3'])} |"
                for a, v in s["alpha"].items()]
        out.append("")
    if s.get("clip_transport"):
        names = {"no_clip": "T as it is (the paper; default)", "clip": "T clipped to the box (--clip-transport)"}
        out += ["### clipping T to the action box (Q-DOT, alpha = 20, hopper-medium-v5, 100k steps)", "",
                "| policy target | seeds | final | last three | T outside the box (last step) |", "|---|---|---|---|---|"]
        for k in ("no_clip", "clip"):
            if k in s["clip_transport"]:
                v = s["clip_transport"][k]
                frac = v["transport_outside_frac_last"]
                out.append(f"| {names[k]} | {','.join(map(str, v['seeds']))} | {fmt(v['final'])} | {fmt(v['last3'])} | "
                           f"{'–' if frac is None else f'{frac:.3f}'} |")
        out.append("")
    if s.get("reference"):
        out += ["### qdot against an independent implementation (same data, 100k steps)", "",
                "| algorithm | dataset | seed | peer: final | peer: last three | qdot, same seed: final | "
                "qdot, same seed: last three | qdot over seeds: last three |", "|---|---|---|---|---|---|---|---|"]
        for v in s["reference"].values():
            same, over = v["qdot_same_seed"], v["qdot_over_seeds"]
            one = lambda m: "–" if same is None else f"{same[m]:.1f}"  # noqa: E731
            seeds_cell = "–" if over is None else f"{fmt(over['last3'])} ({over['last3']['seeds']} seeds)"
            out.append(f"| {ALGO_NAMES.get(v['algo'], v['algo'])} | {v['dataset']} | {v['seed']} | "
                       f"{v['peer']} {v['peer_score']['final']:.1f} | {v['peer_score']['last3']:.1f} | "
                       f"{one('final')} | {one('last3')} | {seeds_cell} |")
        out.append("")
    return "\n".join(out) + ("\n" if out else "")


def claims(s: dict, metric: str = "last3") -> dict:
    """The paper's claims, each read off the summary (``metric``: last3, the less noisy of the two
    scores, or final). Only what the finished runs can decide is filled in.

    * totals: the locomotion totals of every column with all nine datasets finished, their order,
      Q-DOT's rank among them and whether Q-DOT's total is the best (the paper's claim: Q-DOT has the
      best total, 712.4), with the paper's order of Q-DOT, IQL and AdvW (712.4 > 692.4 > 480.1) as a
      detail under ``three``, never as the headline (no claim is framed on a subset of the columns);
    * largest_gain: the dataset where Q-DOT leads IQL most (the paper: hopper-medium, +10.4), among
      the datasets where both have all SEEDS seeds (the gain paired seed by seed, paired_gain);
    * advw_medium_expert: per environment, AdvW on medium-expert against AdvW on medium and the best
      other algorithm on medium-expert (the paper: AdvW falls below its own medium score on
      halfcheetah and hopper, 22.6 < 48.6 and 17.6 < 61.2, not on walker2d), with the number of
      AdvW seeds it rests on and whether that is all SEEDS;
    * transport: per medium-replay dataset, whether low-return trajectories move further (negative
      Pearson r, and the low quarter's mean distance above the high quarter's);
    * alpha: the best alpha of the ablation (the paper uses 20)."""
    out = {"metric": metric}
    tot = s["locomotion_total"][metric]
    if "qdot" in tot and len(tot) > 1:
        order = sorted(tot, key=tot.get, reverse=True)
        paper_best = max(tot, key=lambda a: sum(PAPER[a]))  # the paper's best of the same columns
        out["totals"] = {"totals": dict(tot), "order": order, "columns_ranked": len(order),
                         "qdot_rank": order.index("qdot") + 1, "best": order[0], "paper_best": paper_best,
                         "agrees": order[0] == paper_best}
        if all(a in tot for a in ("qdot", "iql", "advw")):
            three = sorted(("qdot", "iql", "advw"), key=tot.get, reverse=True)
            out["totals"]["three"] = {"order": three, "paper_order": ["qdot", "iql", "advw"],
                                      "agrees": three == ["qdot", "iql", "advw"]}
    paper_gain = {d: PAPER["qdot"][i] - PAPER["iql"][i] for i, d in enumerate(DATASETS)}
    complete = {d: v for d, v in s["qdot_minus_iql"].items() if v.get("complete")}
    if complete:
        d, g = max(((d, v[metric]) for d, v in complete.items()), key=lambda kv: kv[1])
        pd = max(paper_gain, key=paper_gain.get)
        out["largest_gain"] = {"dataset": d, "gain": g, "datasets_compared": len(complete),
                               "paper_dataset": pd, "paper_gain": round(paper_gain[pd], 1)}
    cell = lambda d, a: s["cells"].get(f"{d}|{a}", {}).get(metric, {}).get("mean")
    me = {}
    for e in ENVS:
        d_me, d_m = f"{e}-medium-expert-v5", f"{e}-medium-v5"
        if cell(d_me, "advw") is None:
            continue
        others = {a: cell(d_me, a) for a in PAPER if a != "advw" and cell(d_me, a) is not None}
        best = max(others, key=others.get) if others else None
        n = s["cells"][f"{d_me}|advw"][metric]["seeds"]
        me[e] = {"advw_medium_expert": cell(d_me, "advw"), "advw_seeds": n, "complete": n == SEEDS,
                 "advw_medium": cell(d_m, "advw"),
                 "below_own_medium": None if cell(d_m, "advw") is None else cell(d_me, "advw") < cell(d_m, "advw"),
                 "best_other": best, "best_other_score": others.get(best)}
    if me:
        out["advw_medium_expert"] = me
    if s["transport"]:
        out["transport"] = {t["dataset"]: {"pearson_r": t["pearson_r"],
                                           "low_return_moved_further": t["pearson_r"] < 0
                                           and t["distance_low_quarter"] > t["distance_high_quarter"]}
                            for t in s["transport"]}
    if s["alpha"]:
        best = max(s["alpha"], key=lambda a: s["alpha"][a][metric]["mean"])
        out["alpha"] = {"best": best, "seeds": {a: v[metric]["seeds"] for a, v in s["alpha"].items()},
                        "scores": {a: v[metric]["mean"] for a, v in s["alpha"].items()}}
    return out


def figures(runs_root: Path, alpha_root: Path, out: Path) -> list[Path]:
    """curves.png, transport.png and alpha.png from the finished runs (each skipped while empty)."""
    from qdot.experiments import plots

    made = []
    done = [Path(r.path) for r in finished(runs_root)]
    if done:
        made.append(plots.plot_curves(done, out / "curves.png"))
    moved = transport_runs(runs_root)
    if moved:
        made.append(plots.plot_transport(moved, out / "transport.png"))
    if finished(alpha_root):
        made.append(plots.plot_alpha([Path(r.path) for r in finished(alpha_root)], out / "alpha.png"))
    return made


def main() -> None:
    t = collect(HERE / "runs")
    s = summary(t, HERE / "alpha", clip_root=HERE / "clip", ref_root=HERE / "reference")
    s["claims"] = claims(s)
    (HERE / "table.md").write_text(render(t, "md") + "\n" + render_ablations(s) + "\n" + render_paper())
    (HERE / "table.tex").write_text(render(t, "tex"))
    (HERE / "summary.json").write_text(json.dumps(s, indent=2) + "\n")
    for f in figures(HERE / "runs", HERE / "alpha", HERE):
        print(f"wrote {f}")
    print((HERE / "table.md").read_text())
    json.dump({k: v for k, v in s.items() if k != "cells"}, sys.stdout, indent=2)


if __name__ == "__main__":
    main()
