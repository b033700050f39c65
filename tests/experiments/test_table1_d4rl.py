"""results/table1_d4rl/summarise.py (Table 1 on the D4RL-matched data): its paired statistics, table,
totals, rank, tier 4, ablation, core-hours, peer scores and scale refusal against values computed by
hand, on fake run directories."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from qdot.data import registry
from qdot.errors import DataError

ROOT = Path(__file__).resolve().parents[2]
HM, WM = "hopper-medium-d4rl-v5", "walker2d-medium-d4rl-v5"


@pytest.fixture(scope="module")
def S():
    spec = importlib.util.spec_from_file_location("summarise_d4rl", ROOT / "results" / "table1_d4rl" / "summarise.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _score(ds, scale="d4rl"):
    env = {"hopper": "Hopper-v5", "halfcheetah": "HalfCheetah-v5", "walker2d": "Walker2d-v5"}[ds.split("-")[0]]
    s = registry.scoring("locomotion", env).as_dict()
    return s if scale == "d4rl" else s | {"scale": "dataset", "ref_min": 10.0, "ref_max": 3000.0}


def _run(root, algo, ds, seed, evals, steps=100_000, alpha=None, scale="d4rl", rate=1000.0, eval_s=8.0):
    """A finished run: config.json (with its scoring), evaluations.jsonl, metrics.jsonl (one line at
    the last step: train time steps / rate) and final.json (the last evaluation's score)."""
    d = root / algo / ds / ("default" if alpha is None else f"alpha{alpha:g}") / f"s{seed}"
    d.mkdir(parents=True)
    (d / "config.json").write_text(json.dumps({
        "algo": algo, "run": {"seed": seed}, "agent": {} if alpha is None else {"alpha": float(alpha)},
        "data": {"id": ds, "domain": "locomotion", "score": _score(ds, scale)}}))
    every = steps // len(evals)
    (d / "evaluations.jsonl").write_text("".join(json.dumps({"step": every * (i + 1), "normalized_score": s}) + "\n"
                                                 for i, s in enumerate(evals)))
    (d / "metrics.jsonl").write_text(json.dumps({"step": steps, "updates_per_s": rate}) + "\n")
    (d / "final.json").write_text(json.dumps({"normalized_score": evals[-1], "steps": steps, "commit": "d4d4d4",
                                              "eval_s_this_session": eval_s, "train_s_this_session": steps / rate}))
    return d


# ---------------------------------------------------------------- the statistics, by hand


@pytest.mark.fast
def test_sign_flip_p_exact_and_monte_carlo(S):
    # 3 pairs all positive: only all-plus and all-minus reach |sum| = 6: 2 of 8 flips
    r = S.sign_flip_p([[1.0, 2.0, 3.0]])
    assert r["p"] == 0.25 and r["method"] == "exact" and r["flips"] == 8
    assert S.sign_flip_p([[1.0, 2.0, 3.0, 4.0]])["p"] == 2 / 16
    # (3, -1, 2): |sum| >= 4 for (3,-1,2), (3,1,2) and their negatives: 4 of 8
    assert S.sign_flip_p([[3.0, -1.0, 2.0]])["p"] == 0.5
    # strata: the statistic is the sum of the per-stratum means, so (2, 2) weighs 1/2 each and 5
    # weighs 1: sums 7, 5 (x2: one of the 2s flipped), 3, and negatives: |.| >= 7 only twice in 8
    assert S.sign_flip_p([[2.0, 2.0], [5.0]])["p"] == 0.25
    assert S.sign_flip_p([[0.0, 0.0]])["p"] == 1.0
    # beyond 20 pairs: Monte-Carlo flips, p = (hits + 1) / (flips + 1), reproducible
    mc = S.sign_flip_p([[1.0] * 21])
    assert mc["method"] == "monte_carlo" and mc["flips"] == 100_000
    assert 1 / 100_001 <= mc["p"] < 2e-4 and S.sign_flip_p([[1.0] * 21]) == mc
    # and close to the exact value where both can be had
    approx = S.sign_flip_p([[1.0, 2.0, 3.0]], exact_max=2, mc=20_000)
    assert approx["method"] == "monte_carlo" and abs(approx["p"] - 0.25) < 0.015


@pytest.mark.fast
def test_bootstrap_ci_bounds(S):
    # two pairs (1, 5): resampled means 1, 3, 5 with probabilities 1/4, 1/2, 1/4, so the 2.5% and
    # 97.5% percentiles are exactly the extremes
    assert S.bootstrap_ci([[1.0, 5.0]]) == [1.0, 5.0]
    # stratified: a one-pair stratum has no spread to resample, so there is no CI yet
    assert S.bootstrap_ci([[1.0, 5.0], [10.0]]) is None
    # two strata (1, 5) and (2, 4): the sum is 3 with probability 1/16 > 2.5%, 9 likewise
    assert S.bootstrap_ci([[1.0, 5.0], [2.0, 4.0]]) == [3.0, 9.0]
    # (-1, 2, 3): all three -1 with probability 1/27 = 3.7% > 2.5%: the CI reaches -1, spans 0
    ci = S.bootstrap_ci([[-1.0, 2.0, 3.0]])
    assert ci[0] == -1.0 and 2.0 < ci[1] <= 3.0 and S.verdict(ci) == "not separable"
    # (2, 4, 9): inside [2, 9] and above 0: an order
    ci = S.bootstrap_ci([[2.0, 4.0, 9.0]])
    assert 2.0 <= ci[0] < 5.0 < ci[1] <= 9.0 and S.verdict(ci) == "Q-DOT > IQL"
    assert S.verdict([-3.0, -0.5]) == "IQL > Q-DOT" and S.verdict([0.0, 2.0]) == "not separable"
    # with the test's p: an order only where it is below 0.05 too
    assert S.verdict([1.0, 2.0], p=0.25) == "not separable" and S.verdict([1.0, 2.0], p=0.01) == "Q-DOT > IQL"
    assert S.verdict([-3.0, -0.5], p=0.049) == "IQL > Q-DOT" and S.verdict([-3.0, -0.5], p=0.05) == "not separable"
    assert S.bootstrap_ci([[4.0]]) is None and S.verdict(None) == "not separable"
    assert S.bootstrap_ci([[2.0, 4.0, 9.0]]) == ci  # fixed seed


@pytest.mark.fast
def test_totals_take_five_seeds_but_not_two(S):
    """IQL and Q-DOT have 5 seeds after tier 2: their totals stand; a column with 2 seeds on one
    dataset has none, and the rank counts only the columns with a total."""
    cells = {(d, "qdot"): {"final": [1.0, 2.0, 3.0, 4.0, 5.0]} for d in S.DATASETS}
    cells |= {(d, "bc"): {"final": [4.0, 4.0, 4.0]} for d in S.DATASETS}
    cells |= {(d, "iql"): {"final": [9.0] * (2 if d == HM else 3)} for d in S.DATASETS}
    t = {"cells": cells}
    assert S.totals(t, "final") == {"bc": pytest.approx(36.0), "qdot": pytest.approx(27.0)}
    rk = S.ranking({"cells": {k: v | {"last3": v["final"]} for k, v in cells.items()},
                    "seeds": {k: list(range(len(v["final"]))) for k, v in cells.items()}})["final"]
    assert rk["order"] == ["bc", "qdot"] and rk["qdot_rank"] == 2 and rk["paper_qdot_rank"] == 1
    assert rk["distance_from_paper"]["iql"]["rows"] == 8
    # Q-DOT − BC over the nine rows, paired by seed: seeds 0-2 both have, (1-4, 2-4, 3-4) per row, -2 a row
    v = rk["qdot_minus"]["bc"]
    assert list(rk["qdot_minus"]) == ["bc"] and v["pairs"] == 27
    assert v["diff"] == pytest.approx(-2.0 * 9)  # each row's pairs -3, -2, -1
    assert -27.0 < v["ci"][0] < -18.0 < v["ci"][1] < -9.0  # each row's resampled mean lies in [-3, -1]
    assert v["sign_flip"]["p"] < 0.001 and v["verdict"] == "BC > Q-DOT"  # all 27 differences negative


@pytest.mark.fast
def test_common_rows_rank_and_pair_on_the_rows_every_column_has(S):
    """The interim like-for-like comparison: rows where every column run has 3 seeds; totals over all of
    a column's seeds, Q-DOT − X over the seeds both have (BC's pairs use seeds 0–2 only)."""
    wme = "walker2d-medium-expert-d4rl-v5"
    vals = {(HM, "qdot"): [10.0, 20.0, 30.0, 40.0, 50.0], (WM, "qdot"): [5.0, 5.0, 5.0],
            (HM, "iql"): [12.0, 18.0, 30.0, 38.0, 52.0], (WM, "iql"): [5.0, 4.0, 3.0],
            (HM, "bc"): [4.0, 4.0, 4.0], (WM, "bc"): [6.0, 6.0, 6.0], (wme, "bc"): [1.0, 1.0, 1.0]}

    def table(v):
        return {"cells": {k: {"final": x, "last3": x} for k, x in v.items()},
                "seeds": {k: list(range(len(x))) for k, x in v.items()}}

    c = S.common_rows(table(vals))["final"]
    assert c["datasets"] == [HM, WM]  # walker2d-medium-expert: Q-DOT has no runs there
    assert c["totals"] == {"bc": pytest.approx(10.0), "iql": pytest.approx(34.0), "qdot": pytest.approx(35.0)}
    assert c["order"] == ["qdot", "iql", "bc"] and c["qdot_rank"] == 1
    i, w = S.DATASETS.index(HM), S.DATASETS.index(WM)
    assert c["paper_totals"]["qdot"] == pytest.approx(round(S.PAPER["qdot"][i] + S.PAPER["qdot"][w], 1))
    # Q-DOT − IQL: hopper-medium (-2, 2, 0, 2, -2) mean 0, walker2d-medium (0, 1, 2) mean 1
    assert c["qdot_minus"]["iql"]["diff"] == pytest.approx(1.0) and c["qdot_minus"]["iql"]["pairs"] == 8
    # Q-DOT − BC on seeds 0–2: hopper-medium (6, 16, 26) mean 16, walker2d-medium (-1, -1, -1): 15
    assert c["qdot_minus"]["bc"]["diff"] == pytest.approx(15.0) and c["qdot_minus"]["bc"]["pairs"] == 6
    assert "qdot" not in c["qdot_minus"]
    # a column short of seeds on hopper-medium takes that row out for every column
    c2 = S.common_rows(table(vals | {(HM, "pbc"): [1.0, 1.0], (WM, "pbc"): [2.0, 2.0, 2.0]}))["final"]
    assert c2["datasets"] == [WM] and c2["order"] == ["bc", "qdot", "iql", "pbc"] and c2["qdot_rank"] == 2
    assert c2["qdot_minus"]["pbc"]["diff"] == pytest.approx(3.0)
    # no Q-DOT runs at all: no rank
    assert S.common_rows(table({k: v for k, v in vals.items() if k[1] != "qdot"}))["final"]["qdot_rank"] is None


# ---------------------------------------------------------------- the table from fake runs

#: Q-DOT and IQL finals per dataset (3 seeds): hopper-medium differences (10, 2, -1), walker2d-medium
#: (2, 4, 9), elsewhere (1, 1, 1)
QDOT = {HM: [50.0, 60.0, 70.0], WM: [32.0, 44.0, 59.0]}
IQL = {HM: [40.0, 58.0, 71.0], WM: [30.0, 40.0, 50.0]}


def _grid(S, root):
    runs = root / "runs"
    for i, ds in enumerate(S.DATASETS):
        for seed in range(3):
            q = QDOT.get(ds, [20.0 + i] * 3)[seed]
            b = IQL.get(ds, [19.0 + i] * 3)[seed]
            # last three evaluations: (q - 2, q - 1, q), so last3 = q - 1 (and likewise for IQL)
            _run(runs, "qdot", ds, seed, [0.0] * 17 + [q - 2, q - 1, q])
            _run(runs, "iql", ds, seed, [0.0] * 17 + [b - 2, b - 1, b])
            _run(runs, "td3bc", ds, seed, [0.0] * 19 + [30.0 + seed])
            if not (ds == "walker2d-medium-expert-d4rl-v5" and seed == 2):  # BC: one seed short
                _run(runs, "bc", ds, seed, [0.0] * 19 + [5.0])
    return runs


@pytest.mark.fast
def test_table_pairs_totals_rank_and_text(S, tmp_path):
    _grid(S, tmp_path)
    s = S.write(tmp_path, tmp_path, transport=False, rliable=False, plots=False)
    g = s["qdot_minus_iql"]["per_dataset"]
    assert g[HM]["final"]["diffs"] == [10.0, 2.0, -1.0] and g[HM]["final"]["diff"] == pytest.approx(11 / 3)
    assert g[HM]["final"]["ci"][0] == -1.0 and g[HM]["final"]["verdict"] == "not separable"
    # |10 + 2 - 1| = 11: reached by (10, 2, -1), (10, 2, 1) and their negatives, 4 of 8 flips
    assert g[HM]["final"]["sign_flip"]["p"] == 0.5
    # three positive pairs: the CI [2, 9] excludes 0, but their sign-flip p is 0.25, so no order
    assert g[WM]["final"]["diff"] == pytest.approx(5.0) and g[WM]["final"]["ci"] == [2.0, 9.0]
    assert g[WM]["final"]["sign_flip"]["p"] == 0.25 and g[WM]["final"]["verdict"] == "not separable"
    assert g[WM]["last3"]["diff"] == pytest.approx(5.0)
    assert g[HM]["paper"] == 10.4 and g[HM]["seeds"] == [0, 1, 2] and g[HM]["complete"]
    tot = s["qdot_minus_iql"]["total"]
    assert tot["complete"] and tot["final"]["diff"] == pytest.approx(11 / 3 + 5.0 + 7 * 1.0)
    assert tot["final"]["sign_flip"]["method"] == "monte_carlo" and tot["final"]["sign_flip"]["pairs"] == 27
    assert tot["paper"] == pytest.approx(round(sum(S.PAPER["qdot"]) - sum(S.PAPER["iql"]), 1))

    # totals: BC lacks a seed on walker2d-medium-expert (no total); Q-DOT, IQL, TD3+BC have theirs
    rk = s["ranking"]["final"]
    q_tot = sum(QDOT.get(d, [20.0 + i] * 3)[k] for i, d in enumerate(S.DATASETS) for k in range(3)) / 3
    i_tot = sum(IQL.get(d, [19.0 + i] * 3)[k] for i, d in enumerate(S.DATASETS) for k in range(3)) / 3
    assert set(rk["locomotion_total"]) == {"td3bc", "iql", "qdot"}
    assert rk["locomotion_total"]["qdot"] == pytest.approx(q_tot) and rk["locomotion_total"]["td3bc"] == pytest.approx(279.0)
    assert rk["order"] == ["td3bc", "qdot", "iql"] and rk["qdot_rank"] == 2 and rk["columns_ranked"] == 3
    assert rk["paper_qdot_rank"] == 1 and q_tot - i_tot == pytest.approx(tot["final"]["diff"])
    bc = rk["distance_from_paper"]["bc"]  # 8 rows with 3 seeds: 8 x 5.0 against the paper's BC on them
    assert bc["rows"] == 8 and bc["ours"] == pytest.approx(40.0)
    assert bc["ours_minus_paper"] == pytest.approx(40.0 - (sum(S.PAPER["bc"]) - S.PAPER["bc"][-1]))
    assert "dt" not in rk["distance_from_paper"]
    assert s["core_hours"]["td3bc"] == pytest.approx(27 * 108 / 3600, abs=0.01)
    assert s["core_hours"]["bc"] == pytest.approx(26 * 108 / 3600, abs=0.01)

    md = (tmp_path / "table.md").read_text().splitlines()
    head = next(x for x in md if x.startswith("| dataset |"))
    cols = [c.strip() for c in head.strip("|").split("|")]
    assert cols == ["dataset", "BC", "10%BC", "DT", "TD3+BC", "CQL", "IQL", "AdvW", "Q-DOT"]
    row = lambda label: [c.strip() for c in next(x for x in md if x.startswith(f"| {label} |")).strip("|").split("|")]  # noqa: E731
    r = row(HM)
    assert r[cols.index("DT")] == "–" and r[cols.index("CQL")] == "–" and r[cols.index("AdvW")] == "–"
    se = np.std([50.0, 60.0, 70.0], ddof=1) / np.sqrt(3)
    assert r[cols.index("Q-DOT")] == f"**60.0 ± {se:.1f}**"
    paper = row("*paper: hopper-medium-v2*")
    assert paper[cols.index("DT")] == "67.6" and paper[cols.index("Q-DOT")] == "76.7"
    assert md.index(next(x for x in md if x.startswith(f"| {HM} |"))) + 1 == md.index(
        next(x for x in md if x.startswith("| *paper: hopper-medium-v2*")))
    assert row("walker2d-medium-expert-d4rl-v5")[cols.index("BC")] == "5.0 ± 0.0 (2)"
    loco = row("locomotion total")
    assert loco[cols.index("BC")] == "–" and loco[cols.index("DT")] == "–"
    assert loco[cols.index("TD3+BC")] == "**279.0**" and loco[cols.index("Q-DOT")] == f"{q_tot:.1f}"
    assert row("*paper: locomotion total*")[cols.index("CQL")] == "698.5"
    pair = lambda d: next(x for x in md if x.startswith(f"| {d} | 0,1,2 |"))  # noqa: E731
    assert "not separable" in pair(HM) and "Q-DOT > IQL" not in pair(HM).split("|")[5]
    assert pair(WM).split("|")[5].strip() == "not separable" and "+5.0 [" in pair(WM)
    assert any(x.startswith("Q-DOT ranks 2 of 3 columns") for x in md)
    # the same rows for every column: BC's missing seed takes walker2d-medium-expert out
    c = s["common_rows"]["final"]
    assert c["datasets"] == [d for d in S.DATASETS if d != "walker2d-medium-expert-d4rl-v5"]
    assert c["totals"]["bc"] == pytest.approx(40.0) and c["totals"]["td3bc"] == pytest.approx(248.0)
    assert c["qdot_minus"]["bc"]["pairs"] == 24 and c["qdot_minus"]["bc"]["verdict"] == "Q-DOT > BC"
    assert any(x.startswith("### every column on the same rows (final") for x in md)
    assert next(x for x in md if x.startswith("| BC | 40.0 |")).endswith("| 24 | Q-DOT > BC |")
    tex = (tmp_path / "table.tex").read_text()
    assert "\\textbf{279.0}" in tex and "paper: hopper-medium-v2" in tex


@pytest.mark.fast
def test_tier4_alpha_peers_and_empty_columns(S, tmp_path):
    runs, r1m = tmp_path / "runs", tmp_path / "runs_1m"
    for seed, (q, b) in enumerate([(80.0, 70.0), (75.0, 60.0), (90.0, 85.0)]):
        _run(r1m, "qdot", HM, seed, [0.0] * 97 + [q, q, q], steps=1_000_000)
        _run(r1m, "iql", HM, seed, [0.0] * 97 + [b, b, b], steps=1_000_000)
    for seed in range(2):
        _run(runs, "qdot", HM, seed, [40.0 + seed])
        _run(runs, "iql", HM, seed, [30.0 + 3 * seed])
    for a, sc in ((1, 10.0), (20, 50.0)):
        _run(tmp_path / "alpha", "qdot", HM, 0, [sc], alpha=a)
    ref = tmp_path / "reference" / "iql-d3rlpy"
    ref.mkdir(parents=True)
    rets = [1000.0, 1500.0, 2000.0, 2500.0]
    head = {"algo": "iql", "dataset": HM + ".hdf5", "env_id": "Hopper-v5", "seed": 1, "steps": 100_000, "d3rlpy": "2.8.1"}
    (ref / f"{HM}-s1.jsonl").write_text("\n".join(json.dumps(x) for x in [head] + [
        {"step": 25_000 * (i + 1), "return": r, "normalized": 0.0} for i, r in enumerate(rets)]) + "\n")
    s, _ = S.summary(tmp_path, transport=False, rliable=False)
    t4 = s["tier4"]
    assert t4["paper_qdot_minus_iql"] == 10.4
    assert t4["qdot_minus_iql_1m"]["final"]["diffs"] == [10.0, 15.0, 5.0]
    assert t4["qdot_minus_iql_1m"]["final"]["diff"] == pytest.approx(10.0)
    # every resample lies in [5, 15], but 3 pairs give p = 0.25 at the least: not separable
    assert t4["qdot_minus_iql_1m"]["final"]["ci"][0] >= 5.0 and t4["qdot_minus_iql_1m"]["final"]["sign_flip"]["p"] == 0.25
    assert t4["qdot_minus_iql_1m"]["final"]["verdict"] == "not separable"
    assert t4["qdot_minus_iql_100k"]["final"]["diffs"] == [10.0, 8.0]
    assert t4["qdot_minus_iql_100k"]["final"]["ci"] == [8.0, 10.0]
    assert t4["cells_1m"]["qdot"]["last3"]["mean"] == pytest.approx(245 / 3)
    assert s["alpha"]["1"]["final"]["mean"] == 10.0 and s["alpha"]["20"]["final"]["mean"] == 50.0
    assert s["core_hours"]["qdot (1M, tier 4)"] == pytest.approx(3 * 1008 / 3600, abs=0.01)
    assert s["core_hours"]["qdot (alpha ablation)"] == pytest.approx(2 * 108 / 3600, abs=0.01)
    v = s["reference"][f"iql|d3rlpy|{HM}|s1"]
    lo, hi = registry.D4RL_REF["hopper"]
    d4 = lambda r: 100 * (r - lo) / (hi - lo)  # noqa: E731
    assert v["peer_score"]["final"] == pytest.approx(d4(2500.0))
    assert v["peer_score"]["last3"] == pytest.approx(d4(2000.0)) and v["peer_normalized"]["final"] == 0.0
    assert v["qdot_same_seed"] == {"final": 33.0, "last3": 33.0}
    # seed noise: the 95% prediction interval for one more seed from qdot's last three over seeds (30, 33):
    # mean 31.5 ± t(0.975, 1) sd sqrt(1 + 1/2), t = 12.7062, sd = 3 / sqrt 2: ± 33.01; the peer's 62.1 is inside
    half = 12.706204736 * (3 / np.sqrt(2)) * np.sqrt(1.5)
    assert v["within_seed_noise"]["band"] == pytest.approx([31.5 - half, 31.5 + half])
    assert v["within_seed_noise"]["within"] is True
    # three seeds (30, 33, 36): sd 3, t(0.975, 2) = 4.302653, sqrt(4/3): ± 14.905, so [18.09, 47.91]
    three = S.seed_noise([30.0, 33.0, 36.0], 60.0)
    assert three["band"] == pytest.approx([33.0 - 14.9048, 33.0 + 14.9048], abs=1e-3) and three["within"] is False
    assert S.seed_noise([30.0, 33.0, 36.0], 47.0)["within"] is True and S.seed_noise([30.0], 31.0) is None
    # only two seeds: no column has a total, every column but IQL and Q-DOT is empty
    assert s["ranking"]["final"]["locomotion_total"] == {} and s["ranking"]["final"]["qdot_rank"] is None
    md = S.render_sections(s)
    assert "| yes [-1.5, 64.5] |" in md
    assert "| 1M | 0,1,2 | +10.0 [+5.0, +15.0]" in md and "| paper (1M, hopper-medium-v2) | | +10.4 |" in md
    assert "Q-DOT's locomotion total: not complete yet" in md
    # figures: curves and alpha; no transport.png without a kept Q-DOT medium-replay checkpoint
    assert [p.name for p in S.figures(tmp_path, tmp_path)] == ["curves.png", "alpha.png"]
    assert S.figures(tmp_path / "empty", tmp_path / "empty") == []


@pytest.mark.fast
def test_alpha_minus_the_papers_alpha_paired_by_seed(S, tmp_path):
    """Each alpha minus the paper's 20, over the seeds both finished: a seed only one side has is left
    out, an alpha with no common seed gets no row, and 3 pairs are not separable (exact p 0.25)."""
    root = tmp_path / "alpha"
    for seed, (ref, five) in enumerate([(50.0, 60.0), (40.0, 55.0), (60.0, 62.0)]):
        _run(root, "qdot", HM, seed, [ref], alpha=20)
        _run(root, "qdot", HM, seed, [0.0, five, five], alpha=5)
    _run(root, "qdot", HM, 0, [10.0], alpha=1)
    _run(root, "qdot", HM, 3, [99.0], alpha=1)  # no alpha-20 seed 3: unpaired
    _run(root, "qdot", HM, 5, [99.0], alpha=100)  # no common seed at all
    v = S.alpha_paired(root)
    assert list(v) == ["1", "5"]
    assert v["1"]["seeds"] == [0] and v["1"]["final"]["diffs"] == [-40.0]
    assert v["5"]["seeds"] == [0, 1, 2] and v["5"]["final"]["diffs"] == [10.0, 15.0, 2.0]
    assert v["5"]["final"]["diff"] == pytest.approx(9.0)
    # last three: (0 + 60 + 60) / 3 - 50 = -10, 110/3 - 40, 124/3 - 60
    assert v["5"]["last3"]["diffs"] == pytest.approx([-10.0, 110 / 3 - 40, 124 / 3 - 60])
    lo, hi = v["5"]["final"]["ci"]
    assert 2.0 <= lo < 9.0 < hi <= 15.0
    assert v["5"]["final"]["sign_flip"]["p"] == 0.25 and v["5"]["final"]["verdict"] == "not separable"
    assert S.alpha_paired(tmp_path / "empty") == {}
    # alpha 20 (the preset) reruns the table's Q-DOT on hopper-medium: paired by seed, seed 2 unpaired
    assert S.alpha_rerun(tmp_path / "runs", root) == {}
    for seed, sc in ((0, 70.0), (1, 30.0)):
        d = _run(tmp_path / "runs", "qdot", HM, seed, [sc])
        c = json.loads((d / "config.json").read_text())
        (d / "config.json").write_text(json.dumps(c | {"agent": {"alpha": 20.0}}))
    rr = S.alpha_rerun(tmp_path / "runs", root)
    assert rr["seeds"] == [0, 1] and rr["same_agent_config"] is True
    assert rr["final"]["diffs"] == [50.0 - 70.0, 40.0 - 30.0] and rr["final"]["diff"] == pytest.approx(-5.0)
    assert rr["rerun"] == {"commits": ["d4d4d4"], "cpu_classes": ["not recorded"]}
    md = S.render_sections(S.summary(tmp_path, transport=False, rliable=False)[0])
    assert "| 5 | 0,1,2 | +9.0 [+2.0, +15.0] | 0.25 (exact, 3 pairs) | not separable |" in md
    assert "| 1 | 0 | -40.0 – | 1 (exact, 1 pairs) | not separable |" in md  # one pair: no CI
    assert "(the same agent settings;" in md and "| alpha 20 | 0,1 | -5.0 [-20.0, +10.0] | 1 (exact, 2 pairs) | not separable |" in md
    c = json.loads((d / "config.json").read_text())
    (d / "config.json").write_text(json.dumps(c | {"agent": {"alpha": 5.0}}))
    assert S.alpha_rerun(tmp_path / "runs", root)["same_agent_config"] is False


@pytest.mark.fast
def test_td3bc_rewards_raw_minus_scaled_by_hand(S, tmp_path):
    """rewards/ (TD3+BC on raw rewards) minus runs/ (the table's TD3+BC), paired by dataset and seed:
    a seed only one side has is left out; per dataset the mean difference, in total their sum."""
    for seed, (raw, scaled) in enumerate([(50.0, 40.0), (60.0, 45.0), (55.0, 50.0)]):
        _run(tmp_path / "rewards", "td3bc", HM, seed, [0.0, raw, raw, raw])
        _run(tmp_path / "runs", "td3bc", HM, seed, [0.0, scaled, scaled, scaled + 3.0])
    _run(tmp_path / "runs", "td3bc", WM, 0, [70.0])
    _run(tmp_path / "rewards", "td3bc", WM, 0, [64.0])
    _run(tmp_path / "rewards", "td3bc", WM, 1, [99.0])  # no scaled seed 1: unpaired
    s, _ = S.summary(tmp_path, transport=False, rliable=False, old_root=tmp_path / "nowhere")
    rw = s["td3bc_rewards"]
    assert rw["per_dataset"][HM]["final"]["diffs"] == [7.0, 12.0, 2.0]
    assert rw["per_dataset"][HM]["last3"]["diffs"] == [pytest.approx(9.0), pytest.approx(14.0), pytest.approx(4.0)]
    assert rw["per_dataset"][HM]["final"]["sign_flip"]["p"] == 0.25  # 3 pairs of one sign: 2 / 8
    assert rw["per_dataset"][HM]["final"]["verdict"] == "not separable"
    assert rw["per_dataset"][WM]["seeds"] == [0] and rw["per_dataset"][WM]["final"]["diffs"] == [-6.0]
    assert rw["total"]["final"]["diff"] == pytest.approx(7.0 - 6.0)
    md = S.render_sections(s)
    assert "### TD3+BC's rewards: raw" in md and f"| {HM} | 0,1,2 | +7.0 [" in md
    # the table's TD3+BC column is the scaled runs alone
    assert s["cells"][f"{HM}|td3bc"]["final"]["mean"] == pytest.approx(48.0)  # 43, 48, 53


@pytest.mark.fast
def test_mixed_or_non_d4rl_scales_are_refused(S, tmp_path, capsys):
    _run(tmp_path / "runs", "iql", HM, 0, [30.0])
    _run(tmp_path / "runs", "qdot", HM, 0, [40.0], scale="dataset")
    with pytest.raises(DataError, match="scored differently"):
        S.write(tmp_path, tmp_path, transport=False, rliable=False)
    with pytest.raises(SystemExit) as e:
        S.main(tmp_path)
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1 and err[0].startswith("summarise.py: error:")
    assert not (tmp_path / "table.md").exists()
    # one scale, but not D4RL's: refused too (the paper's numbers are on D4RL's)
    other = tmp_path / "other"
    _run(other / "runs", "qdot", HM, 0, [40.0], scale="dataset")
    with pytest.raises(DataError, match="not on D4RL's"):
        S.summary(other, transport=False, rliable=False)


@pytest.mark.fast
def test_rliable_columns_on_qdots_datasets(S, tmp_path):
    pytest.importorskip("rliable")
    runs = tmp_path / "runs"
    for ds, base in ((HM, 50.0), (WM, 60.0)):
        for seed in range(3):
            _run(runs, "qdot", ds, seed, [base + 10 + seed])
            _run(runs, "iql", ds, seed, [base + seed])
    _run(runs, "cql", HM, 0, [99.0])  # only one of Q-DOT's datasets: left out
    r = S.rliable_summary(runs, reps=100)
    assert r["datasets"] == [HM, WM] and list(r["aggregates"]) == ["iql", "qdot"] and r["left_out"] == ["cql"]
    poi = r["probability_of_improvement"]["qdot>iql"]
    # Q-DOT's every run beats every IQL run of its dataset: P = 1 on every resample
    assert poi["point"] == 1.0 and poi["ci_low"] == 1.0 and poi["verdict"] == "Q-DOT > IQL"
    # IQM of (0.60, 0.61, 0.62, 0.70, 0.71, 0.72): the middle four
    assert r["aggregates"]["qdot"]["iqm"]["point"] == pytest.approx(0.66)


@pytest.mark.fast
def test_against_the_old_table_by_hand(S, tmp_path):
    """Walker2d-medium, the paper's row: BC 75.3, 10%BC 75.0, TD3+BC 83.7, IQL 78.3. Last three of
    each run are its last three evaluations; a departure is more than 10 points from the paper."""
    root, old = tmp_path / "d4rl", tmp_path / "table1" / "runs"
    OW = "walker2d-medium-v5"
    #        column  (this table, old table) last-three means; every seed the same
    for a, (new, was) in {"bc": (62.0, 40.0), "pbc": (70.0, 50.0), "td3bc": (60.0, 80.0), "iql": (80.0, 75.0)}.items():
        for seed in range(3):
            _run(root / "runs", a, WM, seed, [0.0, new - 1, new, new + 1])
            _run(old, a, OW, seed, [0.0, was + 2, was, was - 2])
    for seed in range(2):  # two seeds in the old table: no row
        _run(root / "runs", "qdot", WM, seed, [0.0, 1.0, 2.0, 3.0])
        _run(old, "qdot", OW, seed, [0.0, 1.0, 2.0, 3.0])
    _run(root / "runs", "qdot", WM, 2, [0.0, 1.0, 2.0, 3.0])
    s, _ = S.summary(root, transport=False, rliable=False)
    ot = s["old_table"]
    assert ot["departure"] == 10.0 and ot["metric"] == "last3"
    got = {k.split("|")[1]: v for k, v in ot["cells"].items()}
    assert set(got) == {"bc", "pbc", "td3bc", "iql"}
    assert got["bc"]["new"] == pytest.approx(62.0) and got["bc"]["old"] == pytest.approx(40.0)
    assert got["bc"]["new_minus_paper"] == pytest.approx(62.0 - 75.3)
    assert got["bc"]["old_minus_paper"] == pytest.approx(40.0 - 75.3)
    assert {a: v["departure"] for a, v in got.items()} == {
        "bc": "stayed",       # -13.3 and -35.3
        "pbc": "went away",   # -5.0 (was -25.0)
        "td3bc": "new",       # -23.7 (was -3.7)
        "iql": "none"}        # +1.7 and -3.3
    assert ot["counts"] == {"stayed": 1, "went away": 1, "new": 1, "none": 1}
    md = S.render_sections(s)
    assert "| walker2d-medium-d4rl-v5 | 10%BC | 50.0 | 70.0 | 75.0 | -25.0 | -5.0 | went away |" in md
    assert "Went away 1, stayed 1, new 1, none 1." in md
    # no old table beside the runs: no section
    s2, _ = S.summary(root, transport=False, rliable=False, old_root=tmp_path / "nowhere")
    assert s2["old_table"]["cells"] == {} and "against the old 100k table" not in S.render_sections(s2)


@pytest.mark.fast
def test_run_sh_parts_parse_refuse_and_peers_skip_complete_files(tmp_path):
    """run.sh: an unknown part is one line and exit 2 before anything runs; DRY=1 parses a tier's
    sweep and prints the peers' commands, skipping a peer file that ends at step 100000 and running
    an incomplete one again, which it keeps for the peer to continue from its checkpoint; PEER_ALGOS
    picks the peers' algorithms."""
    import subprocess
    import sys

    sh = ROOT / "results" / "table1_d4rl" / "run.sh"
    echo = tmp_path / "pins.sh"  # data_pins.py allowing every dataset (its own test is below)
    echo.write_text('#!/bin/sh\necho "$3"\n')
    echo.chmod(0o755)
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "TABLE_ROOT": str(tmp_path / "t"),
           "QDOT_DATA_DIR": str(tmp_path / "data"), "PEER_PY": "/peer/python", "PY": sys.executable, "CORES": "1",
           "PINS_PY": str(echo)}
    bad = subprocess.run(["bash", str(sh)], env=env | {"PARTS": "tier1a bogus"}, capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stdout == ""
    assert bad.stderr.strip().splitlines() == [
        "run.sh: PARTS: unknown part 'bogus' (expected tier1a, tier1b, tier2, advw, tier3, tier4, alpha, rewards, "
        "peers or cqldt)"]
    ref = tmp_path / "t" / "reference"
    (ref / "iql-d3rlpy").mkdir(parents=True)
    (ref / "iql-d3rlpy" / f"{WM}-s0.jsonl").write_text('{"algo": "iql"}\n{"step": 100000, "return": 1.0}\n')
    (ref / "iql-d3rlpy" / f"{HM}-s0.jsonl").write_text('{"algo": "iql"}\n{"step": 50000, "return": 1.0}\n')
    out = subprocess.run(["bash", str(sh)], env=env | {"PARTS": "peers", "DRY": "1"}, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert len(lines) == 9  # IQL, TD3+BC, CQL x the three tier-1a datasets
    assert lines[1] == f"peer: done {ref}/iql-d3rlpy/{WM}-s0.jsonl"
    assert lines[2] == (f"peer: taskset -c 1 /peer/python benchmarks/peers/d3rlpy_scores.py --algo iql --dataset "
                        f"{tmp_path}/data/generated/{HM}.hdf5 --steps 100000 --seed 0 "
                        f"--out {ref}/iql-d3rlpy/{HM}-s0.jsonl")
    assert [ln.split("--algo ")[1].split()[0] for ln in lines if "--algo" in ln] == ["iql", "iql"] + ["td3bc"] * 3 + ["cql"] * 3
    # PEER_ALGOS picks the peers' algorithms, in its order
    some = subprocess.run(["bash", str(sh)], env=env | {"PARTS": "peers", "DRY": "1", "PEER_ALGOS": "td3bc iql"},
                          capture_output=True, text=True)
    assert some.returncode == 0, some.stderr
    assert [ln.split("--algo ")[1].split()[0] if "--algo" in ln else "done" for ln in some.stdout.splitlines()] == (
        ["td3bc"] * 3 + ["iql", "done", "iql"])
    # PEER_DATASETS and PEER_SEEDS pick the rest
    more = subprocess.run(["bash", str(sh)], env=env | {"PARTS": "peers", "DRY": "1", "PEER_ALGOS": "iql",
                                                          "PEER_DATASETS": HM, "PEER_SEEDS": "1,2"},
                          capture_output=True, text=True)
    assert more.returncode == 0, more.stderr
    assert [ln.split("--out ")[1] for ln in more.stdout.splitlines()] == [
        f"{ref}/iql-d3rlpy/{HM}-s1.jsonl", f"{ref}/iql-d3rlpy/{HM}-s2.jsonl"]
    assert all(f"--seed {k} " in ln for k, ln in zip((1, 2), more.stdout.splitlines()))
    # a real (not DRY) call keeps the incomplete file for the peer to continue from its checkpoint: a fake
    # peer Python records its arguments and the file's first line as it finds it
    fake = tmp_path / "peer.sh"
    fake.write_text('#!/bin/sh\nfor a; do last=$a; done\necho "$@" >> "$LOG"; (head -n 1 "$last" 2>/dev/null || echo none) >> "$LOG"\n')
    fake.chmod(0o755)
    log = tmp_path / "peer.log"
    ran = subprocess.run(["bash", str(sh)], env=env | {"PARTS": "peers", "PEER_ALGOS": "iql", "PEER_PY": str(fake),
                                                         "CORES": "0", "LOG": str(log)},
                         capture_output=True, text=True)
    assert ran.returncode == 0, ran.stderr
    calls = log.read_text().splitlines()
    assert len(calls) == 4  # walker2d-medium-expert (no file) and hopper-medium (incomplete), each + its head
    assert calls[1] == "none" and calls[2].endswith(f"--out {ref}/iql-d3rlpy/{HM}-s0.jsonl") and calls[3] == '{"algo": "iql"}'
    # cqldt: seed by seed, per dataset qdot's CQL, its peer, qdot's DT, its peer (a fake PY prints each
    # sweep's arguments: the parse itself is tier4's below)
    fake_py = tmp_path / "py.sh"
    fake_py.write_text('#!/bin/sh\nshift 2\necho "sweep $*"\n')  # drops "-c CODE"
    fake_py.chmod(0o755)
    cd = subprocess.run(["bash", str(sh)], env=env | {"PARTS": "cqldt", "DRY": "1", "SEEDS": "0,2", "PY": str(fake_py)},
                        capture_output=True, text=True)
    assert cd.returncode == 0, cd.stderr
    got = []
    for ln in cd.stdout.splitlines():
        w = ln.split()
        if w[0] == "sweep":
            assert w[w.index("--root") + 1] == f"{tmp_path}/t/runs" and w[w.index("--steps") + 1] == "100000"
            got.append(f"qdot {w[w.index('--algos') + 1]}/{w[w.index('--datasets') + 1]} s{w[w.index('--seeds') + 1]}")
            assert ("--warmup-steps" in w) == (got[-1].split("/")[0] == "qdot cql")
        else:
            assert w[w.index("--steps") + 1] == "100000"
            got.append(f"peer {w[w.index('--algo') + 1]}/{Path(w[w.index('--dataset') + 1]).stem} "
                       f"s{w[w.index('--seed') + 1]}")
    assert got == [f"{who} {algo}/{ds} s{seed}" for seed in (0, 2) for ds in (HM, "walker2d-medium-replay-d4rl-v5")
                   for algo in ("cql", "dt") for who in ("qdot", "peer")]
    # tier1b, tier2 and advw: one sweep per dataset, in the order of their lists
    order = subprocess.run(["bash", str(sh)], env=env | {"PARTS": "tier1b tier2 advw", "DRY": "1", "PY": str(fake_py)},
                           capture_output=True, text=True)
    assert order.returncode == 0, order.stderr
    calls = [ln.split() for ln in order.stdout.splitlines()]
    arg = lambda w, k: w[w.index(k) + 1]  # noqa: E731
    rest = ["halfcheetah-medium", "halfcheetah-medium-replay", "halfcheetah-medium-expert", "hopper-medium-replay",
            "hopper-medium-expert", "walker2d-medium-replay"]
    nine = [f"{e}-{k}" for e in ("halfcheetah", "hopper", "walker2d") for k in ("medium", "medium-replay", "medium-expert")]
    assert [(arg(w, "--algos"), arg(w, "--datasets"), arg(w, "--seeds")) for w in calls] == (
        [("bc,pbc,td3bc,iql,qdot", f"{d}-d4rl-v5", "0,1,2") for d in rest]
        + [("iql,qdot", f"{d}-d4rl-v5", "3,4") for d in nine] + [("advw", f"{d}-d4rl-v5", "0,1,2") for d in nine])
    # ONLY_DATASETS keeps every sweep to those of its datasets (in the part's order), and names the others
    only = subprocess.run(["bash", str(sh)], env=env | {"PARTS": "tier2 tier1a", "DRY": "1", "PY": str(fake_py),
                                                          "ONLY_DATASETS": f"{WM},{HM}"},
                          capture_output=True, text=True)
    assert only.returncode == 0, only.stderr
    swept = [ln.split() for ln in only.stdout.splitlines() if ln.startswith("sweep")]
    assert [(arg(w, "--algos"), arg(w, "--datasets")) for w in swept] == [
        ("iql,qdot", HM), ("iql,qdot", WM), ("bc,pbc,td3bc,iql,qdot", f"{WM},{HM}")]
    assert sum("skipped: not in ONLY_DATASETS" in ln for ln in only.stdout.splitlines()) == 7
    tier = subprocess.run(["bash", str(sh)], env=env | {"PARTS": "tier4", "DRY": "1"}, capture_output=True, text=True)
    assert tier.returncode == 0, tier.stderr
    assert tier.stdout.startswith(f"parsed: 6 runs, 0 done, under {tmp_path}/t/runs_1m")
    # rewards: TD3+BC on the raw rewards, the tier-1a rows x 3 seeds, in a root of its own
    rew = subprocess.run(["bash", str(sh)], env=env | {"PARTS": "rewards", "DRY": "1"}, capture_output=True, text=True)
    assert rew.returncode == 0, rew.stderr
    assert rew.stdout.startswith(f"parsed: 9 runs, 0 done, under {tmp_path}/t/rewards")
    assert "--algo td3bc" in rew.stdout and rew.stdout.rstrip().endswith("--reward-transform none")


def _curve(middle: float, late: float) -> list[float]:
    """20 evaluations (every 5k): 0 everywhere but `middle` at 45k-55k and `late` at 90k-100k."""
    v = [0.0] * 20
    v[8:11] = [middle - 1.0, middle, middle + 1.0]  # 45k, 50k, 55k: mean `middle`
    v[17:20] = [late + 2.0, late, late - 2.0]  # 90k, 95k, 100k: mean `late`
    return v


@pytest.mark.fast
def test_run_sh_makes_missing_data_without_ynnpack_fusions(tmp_path):
    """run.sh calls data_pins.py (which makes a missing file) with XLA's YNNPACK fusions off, added to
    the caller's XLA_FLAGS, so that an x86_64-avx512 machine makes the x86_64-avx2 files' bytes; the
    sweeps themselves never see the option."""
    import subprocess
    import sys

    seen = tmp_path / "flags"
    pins = tmp_path / "pins.sh"
    pins.write_text(f'#!/bin/sh\nprintf "%s\\n" "$XLA_FLAGS" >> {seen}\necho "$3"\n')
    pins.chmod(0o755)
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "TABLE_ROOT": str(tmp_path / "t"),
           "QDOT_DATA_DIR": str(tmp_path / "data"), "PEER_PY": "/peer/python", "PY": sys.executable, "CORES": "1",
           "PINS_PY": str(pins)}
    sh = ROOT / "results" / "table1_d4rl" / "run.sh"
    for extra, want in (({}, "--xla_cpu_experimental_ynn_fusion_type="),
                        ({"XLA_FLAGS": "--xla_dump_to=/x"}, "--xla_dump_to=/x --xla_cpu_experimental_ynn_fusion_type=")):
        seen.unlink(missing_ok=True)
        out = subprocess.run(["bash", str(sh)], env=env | extra | {"PARTS": "peers", "DRY": "1", "PEER_ALGOS": "iql",
                                                                   "PEER_DATASETS": HM},
                             capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
        assert seen.read_text().splitlines() == [want]
        assert "XLA_FLAGS" not in out.stdout


@pytest.mark.fast
def test_trends_late_minus_middle_by_hand(S, tmp_path):
    runs = tmp_path / "runs"
    for seed in range(6):  # six seeds, each +10 .. +15: CI above 0 and sign-flip p = 2/64
        _run(runs, "iql", HM, seed, _curve(10.0, 20.0 + seed))
    _run(runs, "qdot", HM, 0, _curve(40.0, 35.0))  # -5
    _run(runs, "qdot", HM, 1, _curve(40.0, 25.0))  # -15
    _run(runs, "bc", HM, 0, _curve(5.0, 0.0))  # -5
    _run(runs, "bc", HM, 1, _curve(5.0, 10.0))  # +5
    _run(runs, "td3bc", WM, 0, _curve(1.0, 9.0))  # one seed: no CI
    _run(runs, "pbc", WM, 0, [50.0] * 10)  # every 10k: no 45k or 55k evaluation, left out
    tr = S.trends(runs)
    c = tr["cells"]
    assert c[f"{HM}|iql"]["diff"] == pytest.approx(12.5) and c[f"{HM}|iql"]["up"] == 6
    assert c[f"{HM}|iql"]["ci"][0] > 10.0 and c[f"{HM}|iql"]["sign_flip"]["p"] == 2 / 64
    assert c[f"{HM}|iql"]["verdict"] == "rising"
    # two seeds: resampled means (a, a), (a, b), (b, b) w.p. 1/4, 1/2, 1/4, so the CI is [min, max];
    # it excludes 0, but the sign-flip p of two pairs is 0.5: not separable
    q = c[f"{HM}|qdot"]
    assert (q["diff"], q["ci"], q["up"], q["sign_flip"]["p"]) == (-10.0, [-15.0, -5.0], 0, 0.5)
    assert q["verdict"] == "flat or not separable"
    assert c[f"{HM}|bc"]["ci"] == [-5.0, 5.0] and c[f"{HM}|bc"]["up"] == 1
    td = c[f"{WM}|td3bc"]
    assert (td["seeds"], td["diff"], td["ci"], td["up"], td["verdict"]) == ([0], 8.0, None, 1, "flat or not separable")
    assert f"{WM}|pbc" not in c
    # in the table's order: datasets as DATASETS lists them, columns as the paper's
    assert list(c) == [f"{HM}|bc", f"{HM}|iql", f"{HM}|qdot", f"{WM}|td3bc"]
    assert tr["per_column"]["iql"] == {"rising": 1, "falling": 0, "flat or not separable": 0, "every seed up": 1}
    assert tr["per_column"]["qdot"]["flat or not separable"] == 1 and tr["per_column"]["qdot"]["every seed up"] == 0
    assert tr["per_column"]["td3bc"]["every seed up"] == 1
    s, _ = S.summary(tmp_path, transport=False, rliable=False, old_root=tmp_path / "nowhere")
    assert s["trends"] == tr
    md = S.render_sections(s)
    assert f"| {HM} | Q-DOT | 0,1 | -10.0 [-15.0, -5.0] | 0.5 (exact, 2 pairs) | 0 of 2 | flat or not separable |" in md
    assert "| IQL | 1 | 0 | 0 | 1 |" in md


@pytest.mark.fast
def test_peer_over_seeds_unpaired_ci_and_permutation_test(S):
    """The peers' rows over seeds: qdot's mean minus the peer's, a bootstrap CI resampling each group on
    its own, and the exact two-sample permutation test, against hand-computed values."""
    # {1,2,3} against {4,5,6}: of the 20 splits only the observed one and its mirror reach |diff| 3
    assert S.permutation_p([1, 2, 3], [4, 5, 6]) == {"p": 0.1, "method": "exact", "splits": 20}
    # {0,0,10} against {0,0,0}: every split puts the 10 on one side, |diff| = 10/3 each time
    assert S.permutation_p([0, 0, 10], [0, 0, 0])["p"] == 1.0
    assert S.permutation_p([1, 2], [1, 2])["p"] == 1.0 and S.permutation_p([0, 1], [5, 6])["splits"] == 6
    assert S.unpaired_ci([5, 5], [1, 1]) == [4.0, 4.0] and S.unpaired_ci([5], [1, 2]) is None
    lo, hi = S.unpaired_ci([1, 2, 3], [4, 5, 6])
    assert -5.0 <= lo < -3.0 < hi <= -1.0
    # qdot's IQL over seeds 0-2 against a peer's three seeds, and a peer with one seed (no row)
    t = {"cells": {(HM, "iql"): {"final": [30.0, 33.0, 36.0], "last3": [31.0, 32.0, 33.0]},
                   ("walker2d-medium-d4rl-v5", "iql"): {"final": [1.0, 2.0], "last3": [1.0, 2.0]}},
         "seeds": {(HM, "iql"): [0, 1, 2], ("walker2d-medium-d4rl-v5", "iql"): [0, 1]}}
    ref = {f"iql|d3rlpy|{HM}|s{k}": {"algo": "iql", "peer": "d3rlpy", "dataset": HM, "seed": k,
                                     "peer_score": {"final": f, "last3": la}}
           for k, f, la in ((0, 10.0, 11.0), (1, 20.0, 12.0), (2, 30.0, 13.0))}
    ref["iql|d3rlpy|walker2d-medium-d4rl-v5|s0"] = {"algo": "iql", "peer": "d3rlpy", "dataset": "walker2d-medium-d4rl-v5",
                                                    "seed": 0, "peer_score": {"final": 5.0, "last3": 5.0}}
    out = S.peer_over_seeds(ref, t)
    assert list(out) == [f"iql|d3rlpy|{HM}"]
    row = out[f"iql|d3rlpy|{HM}"]
    assert row["peer_seeds"] == [0, 1, 2] and row["qdot_seeds"] == [0, 1, 2]
    assert row["final"]["diff"] == pytest.approx(33.0 - 20.0) and row["last3"]["diff"] == pytest.approx(20.0)
    # last three: every qdot seed above every peer seed, yet 3 + 3 seeds give p = 0.1: not separable
    assert row["last3"]["ci"][0] > 0 and row["last3"]["p"] == 0.1 and row["last3"]["verdict"] == "not separable"
    md = S.render_sections({**_empty_sections(S), "reference": {}, "reference_over_seeds": out})
    assert f"| IQL (d3rlpy) | {HM} | 3, 3 | 32.0 − 12.0 = +20.0 [" in md and "p 0.10: not separable" in md


def _empty_sections(S):
    """The smallest summary render_sections accepts: every section empty."""
    s, _ = S.summary(Path("/nonexistent-table"), transport=False, rliable=False, old_root=Path("/nonexistent-old"))
    return s


@pytest.mark.fast
def test_commit_finished_commits_finished_runs_and_complete_peers(tmp_path):
    """commit_finished.sh commits each finished run (final.json) and each complete peer file (its last
    evaluation at the header's steps) in one commit; it deletes checkpoints it no longer needs (a finished
    run's, but Q-DOT's medium-replay seed 0's for the transport figure; a complete peer's) and leaves
    unfinished runs and peers, with their checkpoints, out of git."""
    import shutil
    import subprocess

    repo = tmp_path / "repo"
    R = repo / "results" / "table1_d4rl"
    R.mkdir(parents=True)
    for f in ("commit_finished.sh", "peer_complete.py"):
        shutil.copy(ROOT / "results" / "table1_d4rl" / f, R)
    import sys

    env = {"PATH": f"{Path(sys.executable).parent}:/usr/bin:/bin", "HOME": str(tmp_path), "GIT_AUTHOR_NAME": "t",
           "GIT_AUTHOR_EMAIL": "t@t",
           "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"}
    git = lambda *a: subprocess.run(["git", "-C", str(repo), *a], env=env, capture_output=True, text=True)  # noqa: E731
    git("init", "-q")

    def run_dir(rel, final, root="runs"):
        d = R / root / rel
        d.mkdir(parents=True)
        (d / "config.json").write_text("{}")
        (d / "checkpoint.msgpack").write_bytes(b"x")
        if final:
            (d / "final.json").write_text("{}")
        return d

    done, kept, unfinished = (run_dir(f"iql/{HM}/default/s0", True),
                              run_dir("qdot/hopper-medium-replay-d4rl-v5/default/s0", True),
                              run_dir(f"iql/{HM}/default/s1", False))
    raw = run_dir(f"td3bc/{HM}/default/s0", True, "rewards")  # the rewards part's root too
    ref = R / "reference"
    (ref / "iql-d3rlpy").mkdir(parents=True)
    (ref / "td3bc-d3rlpy").mkdir(parents=True)
    complete, partial = ref / "iql-d3rlpy" / f"{HM}-s0.jsonl", ref / "td3bc-d3rlpy" / f"{HM}-s0.jsonl"
    complete.write_text('{"steps": 10}\n{"step": 5}\n{"step": 10}\n')
    partial.write_text('{"steps": 10}\n{"step": 5}\n')
    for f in (complete, partial):
        Path(str(f) + ".ckpt").write_bytes(b"c")
    out = subprocess.run(["bash", str(R / "commit_finished.sh")], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    tracked = set(git("ls-files").stdout.split())
    rel = lambda p: str(p.relative_to(repo))  # noqa: E731
    assert tracked == {rel(done / "config.json"), rel(done / "final.json"), rel(kept / "config.json"),
                       rel(kept / "final.json"), rel(kept / "checkpoint.msgpack"), rel(complete),
                       rel(raw / "config.json"), rel(raw / "final.json")}
    assert not (done / "checkpoint.msgpack").exists() and (unfinished / "checkpoint.msgpack").exists()
    assert not (raw / "checkpoint.msgpack").exists()
    assert not Path(str(complete) + ".ckpt").exists() and Path(str(partial) + ".ckpt").exists()
    msg = git("log", "-1", "--format=%s").stdout
    assert f"runs/iql/{HM}:s0" in msg and f"reference/iql-d3rlpy/{HM}-s0.jsonl" in msg and "td3bc-d3rlpy" not in msg
    assert f"rewards/td3bc/{HM}:s0" in msg
    again = subprocess.run(["bash", str(R / "commit_finished.sh")], env=env, capture_output=True, text=True)
    assert again.stdout.strip() == "nothing new"


@pytest.mark.fast
def test_commit_progress_commits_unfinished_runs_for_a_fresh_checkout(tmp_path):
    """commit_progress.sh commits each unfinished run with its checkpoint and each incomplete peer with
    its .ckpt (so that a new checkout resumes them), names the step each stands at, and commits nothing
    twice; once they finish, commit_finished.sh commits them and removes those checkpoints from git."""
    import shutil
    import subprocess
    import sys

    repo = tmp_path / "repo"
    R = repo / "results" / "table1_d4rl"
    R.mkdir(parents=True)
    for f in ("commit_finished.sh", "commit_progress.sh", "peer_complete.py"):
        shutil.copy(ROOT / "results" / "table1_d4rl" / f, R)
    env = {"PATH": f"{Path(sys.executable).parent}:/usr/bin:/bin", "HOME": str(tmp_path), "GIT_AUTHOR_NAME": "t",
           "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"}
    git = lambda *a: subprocess.run(["git", "-C", str(repo), *a], env=env, capture_output=True, text=True)  # noqa: E731
    sh = lambda f: subprocess.run(["bash", str(R / f)], env=env, capture_output=True, text=True)  # noqa: E731
    git("init", "-q")
    rel = lambda p: str(p.relative_to(repo))  # noqa: E731
    run = R / "runs_1m" / "qdot" / HM / "default" / "s0"
    run.mkdir(parents=True)
    (run / "config.json").write_text("{}")
    (run / "checkpoint.msgpack").write_bytes(b"x")
    (run / "evaluations.jsonl").write_text('{"step": 10000}\n{"step": 20000}\n')
    raw = R / "rewards" / "td3bc" / HM / "default" / "s1"  # the rewards part's root too
    raw.mkdir(parents=True)
    (raw / "checkpoint.msgpack").write_bytes(b"r")
    (raw / "evaluations.jsonl").write_text('{"step": 5000}\n')
    done = R / "runs" / "iql" / HM / "default" / "s0"  # finished: not commit_progress's
    done.mkdir(parents=True)
    (done / "checkpoint.msgpack").write_bytes(b"y")
    (done / "final.json").write_text("{}")
    peer = R / "reference" / "iql-d3rlpy" / f"{HM}-s1.jsonl"
    peer.parent.mkdir(parents=True)
    peer.write_text('{"steps": 10}\n{"step": 5}\n')
    Path(str(peer) + ".ckpt").write_bytes(b"c")
    out = sh("commit_progress.sh")
    assert out.returncode == 0, out.stderr
    tracked = set(git("ls-files").stdout.split())
    assert tracked == {rel(run / "config.json"), rel(run / "checkpoint.msgpack"), rel(run / "evaluations.jsonl"),
                       rel(peer), rel(peer) + ".ckpt", rel(raw / "checkpoint.msgpack"), rel(raw / "evaluations.jsonl")}
    msg = git("log", "-1", "--format=%s").stdout
    assert f"rewards/td3bc/{HM}:s1@5000" in msg
    (raw / "final.json").write_text("{}")  # finished before the others: left to commit_finished.sh
    assert f"runs_1m/qdot/{HM}:s0@20000" in msg and f"iql-d3rlpy/{HM}-s1.jsonl@5" in msg and "runs/iql" not in msg
    assert sh("commit_progress.sh").stdout.strip() == "nothing new in progress"
    (run / "checkpoint.msgpack").write_bytes(b"x2")  # trained on: committed again
    assert sh("commit_progress.sh").returncode == 0 and "@20000" in git("log", "-1", "--format=%s").stdout
    assert git("show", f"HEAD:{rel(run / 'checkpoint.msgpack')}").stdout == "x2"
    # both finish: commit_finished.sh commits them and takes their checkpoints out of git
    (run / "final.json").write_text("{}")
    peer.write_text('{"steps": 10}\n{"step": 5}\n{"step": 10}\n')
    out = sh("commit_finished.sh")
    assert out.returncode == 0, out.stderr
    tracked = set(git("ls-files").stdout.split())
    assert rel(run / "checkpoint.msgpack") not in tracked and rel(peer) + ".ckpt" not in tracked
    assert {rel(run / "final.json"), rel(peer), rel(done / "final.json")} <= tracked
    assert git("status", "--porcelain", "--", rel(R / "runs"), rel(R / "runs_1m"), rel(R / "reference")).stdout.strip() == ""
    assert git("show", f"HEAD:{rel(peer)}").stdout == peer.read_text()
    assert sh("commit_finished.sh").stdout.strip() == "nothing new"
    assert sh("commit_progress.sh").stdout.strip() == "nothing in progress"


@pytest.mark.fast
def test_shared_critic_compares_every_logged_step(S, tmp_path):
    """IQL's and Q-DOT's critic metrics, pair by pair: identical at every step counts; one value apart
    at one step, or a missing step, makes the pair differ; an IQL run without its Q-DOT pair is no pair."""
    runs = tmp_path / "runs"

    def metrics(d, rows):
        (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))

    crit = [{"step": k, "q": 1.0 + k, "v": 0.5 * k, "critic_loss": 0.1, "value_loss": 0.2, "actor_loss": 9.0}
            for k in (1000, 2000)]
    for seed in range(3):
        metrics(_run(runs, "iql", HM, seed, [1.0]), crit)
    metrics(_run(runs, "qdot", HM, 0, [2.0]), [dict(r, actor_loss=-5.0) for r in crit])  # actors may differ
    metrics(_run(runs, "qdot", HM, 1, [2.0]), [crit[0], dict(crit[1], v=crit[1]["v"] + 1e-7)])
    metrics(_run(runs, "qdot", HM, 2, [2.0]), crit[:1])
    # a seed's 1M run beside its 100k run: identical over the 100k run's steps (later steps are not compared)
    r1m = tmp_path / "runs_1m"
    metrics(_run(r1m, "iql", HM, 0, [1.0], steps=1_000_000), crit + [dict(crit[0], step=200_000, q=99.0)])
    metrics(_run(r1m, "iql", HM, 1, [1.0], steps=1_000_000), [crit[0], dict(crit[1], q=0.0)])
    assert S.schedule_pairs(runs, r1m) == [
        {"algo": "iql", "dataset": HM, "seed": 0, "steps_compared": 2, "identical": True},
        {"algo": "iql", "dataset": HM, "seed": 1, "steps_compared": 2, "identical": False}]
    out = S.shared_critic(runs, tmp_path / "runs_1m")
    assert out["runs"] == {"pairs": 3, "identical": 1, "differ": [f"{HM} s1", f"{HM} s2"]}
    assert out["runs_1m"] == {"pairs": 0, "identical": 0, "differ": []}
    md = S.render_sections({**_empty_sections(S), "shared_critic": out, "schedule_pairs": S.schedule_pairs(runs, r1m)})
    assert (f"A seed's 100k and 1M runs: IQL {HM} seed 0: identical critic metrics at the 100k run's 2 logged steps; "
            f"IQL {HM} seed 1: **not identical** critic metrics") in md
    assert f"* runs/: 1 of 3 dataset-seed pairs log identical Q, V and critic and value losses at every logged step; " \
           f"they differ on {HM} s1, {HM} s2." in md and "runs_1m/: 0 of" not in md


def _pins_module():
    spec = importlib.util.spec_from_file_location("data_pins", ROOT / "results" / "table1_d4rl" / "data_pins.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.fast
def test_data_pins_keep_each_row_on_one_file(tmp_path, monkeypatch, capsys):
    """data_pins.py: a dataset pinned by hash runs only on that file; one pinned by CPU class (rows begun
    before runs recorded their data's hash) only on that class, and its first use there pins the file's
    hash; an unpinned one runs and is pinned to this machine's file; --check-only pins nothing."""
    P = _pins_module()
    from qdot.data.digest import content_sha256
    from qdot.training.provenance import cpu_class

    cls = cpu_class()
    assert P.decide(None, cls, "a") is None and P.decide({}, cls, None) is None
    assert P.decide({"sha256": "a" * 64}, "any", "a" * 64) is None  # a hash pin ignores the class
    assert "sha256 bbbbbbbbbbbbbbbb... (made on x)" in P.decide({"sha256": "b" * 64, "cpu_class": "x"}, cls, "a" * 64)
    assert "begun on an x86_64-avx2 machine's file" in P.decide({"cpu_class": "x86_64-avx2"}, "x86_64-avx512", "a")
    assert P.decide({"cpu_class": cls}, cls, "a") is None
    gen = tmp_path / "data" / "generated"
    gen.mkdir(parents=True)
    ids = {k: f"{k}-medium-d4rl-v5" for k in ("halfcheetah", "hopper", "walker2d")}
    for i, ds in enumerate(ids.values()):
        (gen / f"{ds}.hdf5").write_bytes(bytes([i]) * 100)
    sha = {k: content_sha256(gen / f"{ds}.hdf5") for k, ds in ids.items()}
    pins = tmp_path / "pins.json"
    start = {ids["halfcheetah"]: {"sha256": "0" * 64, "cpu_class": "elsewhere"},  # another file: refused
             ids["hopper"]: {"cpu_class": cls, "note": "kept"},                    # this class: pinned now
             "hopper-medium-replay-d4rl-v5": {"cpu_class": "not-" + cls}}          # another class: refused
    pins.write_text(json.dumps(start))
    every = ",".join([*ids.values(), "hopper-medium-replay-d4rl-v5"])
    args = ["filter", every, "--pins", str(pins), "--data-dir", str(tmp_path / "data")]
    assert P.main([*args, "--check-only"]) == 0
    out, err = capsys.readouterr()
    assert out.strip() == f"{ids['hopper']},{ids['walker2d']}" and json.loads(pins.read_text()) == start
    assert err.splitlines() == [
        f"data_pins: {ids['halfcheetah']}: skipped: pinned to the file with sha256 0000000000000000... (made on "
        f"elsewhere); this machine's ({cls}) has {sha['halfcheetah'][:16]}... (pins.json)",
        f"data_pins: hopper-medium-replay-d4rl-v5: skipped: its row was begun on an not-{cls} machine's file, before "
        f"runs recorded their data's hash; this machine is {cls} and makes other bytes (pins.json)"]
    assert P.main(args) == 0
    assert capsys.readouterr().out.strip() == f"{ids['hopper']},{ids['walker2d']}"
    got = json.loads(pins.read_text())
    assert got[ids["hopper"]] == {"cpu_class": cls, "note": "kept", "sha256": sha["hopper"]}
    assert got[ids["walker2d"]] == {"sha256": sha["walker2d"], "cpu_class": cls}
    assert got[ids["halfcheetah"]] == start[ids["halfcheetah"]]
    # the walker2d file made again with other bytes (another machine's): refused from now on
    (gen / f"{ids['walker2d']}.hdf5").write_bytes(b"other")
    assert P.main(args) == 0
    assert capsys.readouterr().out.strip() == ids["hopper"]
    # run.sh trains only on what the pins allow and says what it skipped
    import subprocess
    import sys

    fake_py = tmp_path / "py.sh"
    fake_py.write_text('#!/bin/sh\nshift 2\necho "sweep $*"\n')
    fake_py.chmod(0o755)
    root = tmp_path / "t"
    root.mkdir()
    (root / "data_pins.json").write_text(json.dumps({HM: {"cpu_class": "not-" + cls}}))
    (gen / "walker2d-medium-expert-d4rl-v5.hdf5").write_bytes(b"wme")
    (gen / f"{WM}.hdf5").write_bytes(b"wm")
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "TABLE_ROOT": str(root), "QDOT_DATA_DIR": str(tmp_path / "data"),
           "PY": str(fake_py), "PINS_PY": sys.executable, "CORES": "0"}
    ran = subprocess.run(["bash", str(ROOT / "results" / "table1_d4rl" / "run.sh")], env=env | {"PARTS": "tier1a tier4"},
                         capture_output=True, text=True)
    assert ran.returncode == 0, ran.stderr
    lines = ran.stdout.splitlines()
    assert len(lines) == 2 and f"--datasets walker2d-medium-expert-d4rl-v5,{WM} " in lines[0]
    assert lines[1] == f"run.sh: sweep of {HM} skipped: no dataset may train here (data_pins.json)"
    assert f"data_pins: {HM}: skipped: its row was begun on an not-{cls} machine's file" in ran.stderr
    assert set(json.loads((root / "data_pins.json").read_text())) == {HM, WM, "walker2d-medium-expert-d4rl-v5"}


@pytest.mark.fast
def test_data_files_name_each_rows_files_and_flag_a_mixed_row(S, tmp_path):
    """data_files: per dataset, the finished runs by (data.sha256, CPU class), runs from before either was
    recorded under None; a dataset whose runs recorded two hashes is 'mixed', and the table says so."""
    runs = tmp_path / "runs"

    def stamp(d, sha, cls):
        c = json.loads((d / "config.json").read_text())
        c["data"]["sha256"] = sha
        (d / "config.json").write_text(json.dumps(c))
        f = json.loads((d / "final.json").read_text())
        f["machine"] = {"cpu_class": cls}
        (d / "final.json").write_text(json.dumps(f))

    _run(runs, "iql", HM, 0, [1.0])  # before hashes were recorded
    stamp(_run(runs, "qdot", HM, 0, [1.0]), "a" * 64, "x86_64-avx2")
    stamp(_run(runs, "qdot", HM, 1, [1.0]), "a" * 64, "x86_64-avx2")
    stamp(_run(runs, "bc", WM, 0, [1.0]), "a" * 64, "x86_64-avx2")
    stamp(_run(runs, "bc", WM, 1, [1.0]), "b" * 64, "x86_64-avx512")
    got = S.data_files([runs, tmp_path / "nowhere"])
    assert got["datasets"][HM] == [{"sha256": None, "cpu_class": None, "runs": 1},
                                   {"sha256": "a" * 64, "cpu_class": "x86_64-avx2", "runs": 2}]
    assert [e["runs"] for e in got["datasets"][WM]] == [1, 1] and got["mixed"] == [WM]
    md = S.render_sections({**_empty_sections(S), "data_files": got})
    assert f"| {HM} | *not recorded* | *not recorded* | 1 |" in md
    assert f"| {HM} | {'a' * 16}… | x86_64-avx2 | 2 |" in md
    assert f"**Rows on more than one file:** {WM}." in md
    one = S.data_files([runs])
    one["mixed"] = []
    assert "No row holds runs on two recorded files." in S.render_sections({**_empty_sections(S), "data_files": one})


@pytest.mark.fast
def test_core_seconds_count_a_paused_call_at_the_runs_median_rate(S, tmp_path):
    """core_seconds: training time is the sum of each logged call's steps over its rate; a call logged
    at under a tenth of the run's median rate was paused (kill -STOP), and counts at the median."""
    d = _run(tmp_path / "runs", "bc", HM, 0, [1.0], eval_s=0.0)
    rows = [(25_000, 100.0), (50_000, 200.0), (75_000, 1.0), (100_000, 250.0)]  # the third call was paused
    (d / "metrics.jsonl").write_text("".join(json.dumps({"step": k, "updates_per_s": r}) + "\n" for k, r in rows))
    f = json.loads((d / "final.json").read_text())
    f["train_s_this_session"] = None
    (d / "final.json").write_text(json.dumps(f))
    run = S.base().finished(tmp_path / "runs")[0]
    # median of (1, 100, 200, 250) by the upper middle: 200; 1 < 200 / 10: 25k / 200 = 125 s, not 25,000
    assert S.base().core_seconds(run) == pytest.approx(25_000 / 100 + 25_000 / 200 + 25_000 / 200 + 25_000 / 250)
    rows[2] = (75_000, 25.0)  # a tenth or more of the median: a slow call, counted as logged
    (d / "metrics.jsonl").write_text("".join(json.dumps({"step": k, "updates_per_s": r}) + "\n" for k, r in rows))
    assert S.base().core_seconds(run) == pytest.approx(25_000 / 100 + 25_000 / 200 + 25_000 / 25 + 25_000 / 250)


@pytest.mark.fast
def test_run_sh_is_read_whole_before_it_runs(tmp_path):
    """run.sh is one brace group: a sweep that rewrites the script's file in place while it runs (an
    edit during a days-long sweep) changes nothing in the running script, which ends as written."""
    import shutil
    import subprocess

    here = tmp_path / "repo" / "results" / "table1_d4rl"
    here.mkdir(parents=True)
    sh = here / "run.sh"
    shutil.copy(ROOT / "results" / "table1_d4rl" / "run.sh", sh)
    fake_py = tmp_path / "py.sh"  # the sweep: rewrites run.sh in place (same inode), then reports
    fake_py.write_text(f'#!/bin/sh\npython3 -c "open(\'{sh}\', \'w\').write(\'echo CORRUPTED\\\\n\' * 5000)"\n'
                       'echo "sweep ran"\n')
    fake_py.chmod(0o755)
    echo = tmp_path / "pins.sh"
    echo.write_text('#!/bin/sh\necho "$3"\n')
    echo.chmod(0o755)
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "PY": str(fake_py), "PINS_PY": str(echo), "CORES": "0",
           "PARTS": "tier4"}
    out = subprocess.run(["bash", str(sh)], env=env, capture_output=True, text=True)
    assert sh.read_text().startswith("echo CORRUPTED")  # the file did change under it
    assert out.returncode == 0 and out.stdout == "sweep ran\n" and "CORRUPTED" not in out.stdout + out.stderr


@pytest.mark.fast
def test_peer_progress_pairs_unfinished_runs_at_their_common_steps(S, tmp_path):
    """A pair still in progress (qdot's CQL at 15k with no final.json, d3rlpy's at 10k): both scores at
    the latest step both evaluated, from the returns on D4RL's scale, and the mean of qdot's minus the
    peer's over the common steps, by hand; a pair finished on both sides is left to the finished table,
    and a peer file with only its header pairs with nothing."""
    lo, hi = registry.D4RL_REF["hopper"]
    d4 = lambda r: 100 * (r - lo) / (hi - lo)  # noqa: E731
    run = tmp_path / "runs" / "cql" / HM / "default" / "s0"
    run.mkdir(parents=True)
    (run / "evaluations.jsonl").write_text("".join(json.dumps({"step": 5000 * (i + 1), "return": r}) + "\n"
                                                   for i, r in enumerate([500.0, 900.0, 1300.0])))
    ref = tmp_path / "reference" / "cql-d3rlpy"
    ref.mkdir(parents=True)
    head = {"algo": "cql", "dataset": HM + ".hdf5", "env_id": "Hopper-v5", "seed": 0, "steps": 100_000}
    (ref / f"{HM}-s0.jsonl").write_text("\n".join(json.dumps(x) for x in [
        head, {"step": 5000, "return": 700.0}, {"step": 10000, "return": 600.0}]) + "\n")
    (ref / f"{HM}-s1.jsonl").write_text(json.dumps(head | {"seed": 1}) + "\n")  # just started
    # a finished pair (both at 100k): not in progress
    _run(tmp_path / "runs", "iql", HM, 0, [50.0])
    (tmp_path / "reference" / "iql-d3rlpy").mkdir()
    (tmp_path / "reference" / "iql-d3rlpy" / f"{HM}-s0.jsonl").write_text("\n".join(json.dumps(x) for x in [
        head | {"algo": "iql"}, {"step": 100_000, "return": 1000.0}]) + "\n")
    out = S.peer_progress(tmp_path / "reference", tmp_path / "runs")
    assert [(v["algo"], v["seed"]) for v in out] == [("cql", 0), ("cql", 1)]
    v, w = out
    assert (v["qdot_step"], v["peer_step"], v["common"], v["at"]) == (15000, 10000, 2, 10000)
    assert v["qdot"] == pytest.approx(d4(900.0)) and v["peer_score"] == pytest.approx(d4(600.0))
    # (500 - 700) and (900 - 600) in returns: mean +50, i.e. 50 / (hi - lo) * 100 points
    assert v["mean_diff"] == pytest.approx(100 * 50.0 / (hi - lo))
    assert (w["qdot_step"], w["peer_step"], w["common"]) == (0, 0, 0) and "at" not in w
    md = S.render_sections({**_empty_sections(S), "peer_progress": out})
    assert (f"| CQL (d3rlpy) | {HM} | 0 | 15,000 | 10,000 | 10,000 | {d4(900.0):.1f} | {d4(600.0):.1f} | "
            f"{100 * 50.0 / (hi - lo):+.1f} (2 steps) |") in md
    assert f"| CQL (d3rlpy) | {HM} | 1 | 0 | 0 | – | – | – | – |" in md
    s, _ = S.summary(tmp_path, transport=False, rliable=False, old_root=tmp_path / "old")
    assert s["peer_progress"] == out
