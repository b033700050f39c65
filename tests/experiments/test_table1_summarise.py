"""results/table1/summarise.py, the one command behind Table 1 at 100k: its cells, totals, AdvW's
medium-expert comparison and core-hours equal numbers computed by hand from fake run directories."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _module():
    spec = importlib.util.spec_from_file_location("summarise", ROOT / "results" / "table1" / "summarise.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _run(root, algo, ds, seed, evals, rates, eval_s, train_s=None, steps=100_000, alpha=None, agent=None,
         outside=None):
    d = root / algo / ds / ("default" if alpha is None else f"alpha{alpha:g}") / f"s{seed}"
    d.mkdir(parents=True)
    agent = ({"alpha": alpha} if alpha is not None else {}) | (agent or {})
    (d / "config.json").write_text(json.dumps({"algo": algo, "run": {"seed": seed}, "agent": agent,
                                               "data": {"id": ds, "domain": "locomotion"}}))
    (d / "evaluations.jsonl").write_text("".join(json.dumps({"step": 5000 * (i + 1), "normalized_score": s}) + "\n"
                                                 for i, s in enumerate(evals)))
    extra = (lambda i: {}) if outside is None else (lambda i: {"transport_outside_frac": outside[i]})
    (d / "metrics.jsonl").write_text("".join(json.dumps({"step": 50_000 * (i + 1), "updates_per_s": r} | extra(i))
                                             + "\n" for i, r in enumerate(rates)))
    train = sum(50_000 / r for r in rates)
    (d / "final.json").write_text(json.dumps({"normalized_score": evals[-1], "steps": steps, "commit": "c0ffee",
                                              "eval_s_this_session": eval_s,
                                              "train_s_this_session": train if train_s is None else train_s}))
    return d


@pytest.mark.fast
def test_cells_totals_advw_and_core_hours(tmp_path):
    S = _module()
    runs, alpha = tmp_path / "runs", tmp_path / "alpha"
    rng = np.random.default_rng(0)
    finals = {}
    for algo in ("iql", "advw"):
        for ds in S.DATASETS:
            for seed in range(3):
                ev = list(np.round(rng.uniform(0, 100, 4), 3))
                finals[(algo, ds, seed)] = ev
                _run(runs, algo, ds, seed, ev, rates=[100.0, 200.0], eval_s=36.0)
    # a resumed run: only half its training in the last session, so its evaluation time doubles
    _run(runs, "bc", S.DATASETS[0], 0, [10.0, 20.0, 30.0], rates=[50.0, 50.0], eval_s=100.0, train_s=1000.0)
    # unfinished (fewer steps) runs are left out
    _run(runs, "bc", S.DATASETS[1], 0, [99.0], rates=[50.0], eval_s=1.0, steps=5000)
    for a, sc in ((1.0, 40.0), (20.0, 60.0)):
        _run(alpha, "qdot", "hopper-medium-v5", 0, [sc], rates=[100.0], eval_s=0.0, alpha=a)

    t = S.collect(runs)
    s = S.summary(t, alpha, runs, transport=False)
    d = "hopper-medium-expert-v5"
    f = [finals[("advw", d, k)][-1] for k in range(3)]
    cell = s["cells"][f"{d}|advw"]["final"]
    assert cell["mean"] == pytest.approx(np.mean(f)) and cell["stderr"] == pytest.approx(np.std(f, ddof=1) / np.sqrt(3))
    l3 = [np.mean(finals[("advw", d, k)][-3:]) for k in range(3)]
    assert s["cells"][f"{d}|advw"]["last3"]["mean"] == pytest.approx(np.mean(l3))
    me = s["advw_on_medium_expert"][d]
    assert me["advw"] == pytest.approx(np.mean(f))
    assert me["iql"] == pytest.approx(np.mean([finals[("iql", d, k)][-1] for k in range(3)]))
    assert f"{S.DATASETS[1]}|bc" not in s["cells"]
    # core-hours: 54 runs of 250 + 500 s training and 36 s evaluation; the resumed bc run 2000 + 200 s
    assert s["core_hours"]["iql"] == pytest.approx(27 * (750 + 36) / 3600, abs=0.01)
    assert s["core_hours"]["bc"] == pytest.approx(2200 / 3600, abs=0.01)
    assert s["core_hours"]["qdot (alpha ablation)"] == pytest.approx(2 * 500 / 3600, abs=0.01)
    assert s["alpha"]["1.0"]["final"]["mean"] == 40.0 and s["alpha"]["20.0"]["final"]["mean"] == 60.0

    md = S.render(t, "md")
    total = sum(np.mean([finals[("iql", ds, k)][-1] for k in range(3)]) for ds in S.DATASETS)
    row = next(line for line in md.splitlines() if line.startswith("| locomotion total"))
    assert f"{total:.1f}" in row

    made = S.figures(runs, alpha, tmp_path)
    assert sorted(p.name for p in made) == ["alpha.png", "curves.png"]  # no Q-DOT checkpoint: no transport


@pytest.mark.fast
def test_clip_transport_comparison(tmp_path):
    """--clip-transport runs against the ablation's unclipped alpha = 20 runs: scores, seeds, the last
    logged share of T outside the box; other alphas and clipped ablation runs stay out."""
    S = _module()
    clip, alpha = tmp_path / "clip", tmp_path / "alpha"
    for seed, (ev, frac) in enumerate([([10.0, 20.0, 30.0, 50.0], [0.1, 0.3]), ([40.0, 40.0, 40.0, 70.0], [0.2, 0.1])]):
        _run(clip, "qdot", "hopper-medium-v5", seed, ev, rates=[100.0, 100.0], eval_s=0.0,
             agent={"alpha": 20.0, "clip_transport": True}, outside=frac)
    _run(alpha, "qdot", "hopper-medium-v5", 0, [30.0], rates=[100.0], eval_s=0.0, alpha=20.0,
         agent={"clip_transport": False}, outside=[0.16])
    _run(alpha, "qdot", "hopper-medium-v5", 1, [99.0], rates=[100.0], eval_s=0.0, alpha=5.0)
    c = S.clip_comparison(clip, alpha)
    assert c["clip"]["final"]["mean"] == pytest.approx(60.0)
    assert c["clip"]["final"]["stderr"] == pytest.approx(np.std([50.0, 70.0], ddof=1) / np.sqrt(2))
    assert c["clip"]["last3"]["mean"] == pytest.approx(np.mean([np.mean([20, 30, 50]), np.mean([40, 40, 70])]))
    assert c["clip"]["seeds"] == [0, 1] and c["clip"]["transport_outside_frac_last"] == pytest.approx(0.2)
    assert c["no_clip"]["final"]["mean"] == 30.0 and c["no_clip"]["seeds"] == [0]
    assert c["no_clip"]["transport_outside_frac_last"] == pytest.approx(0.16)
    s = S.summary(S.collect(tmp_path / "runs"), alpha, tmp_path / "runs", transport=False, clip_root=clip)
    assert s["clip_transport"] == c and s["core_hours"]["qdot (clip-transport)"] == pytest.approx(2000 / 3600, abs=0.01)
    md = S.render_ablations(s).splitlines()
    se = np.std([50.0, 70.0], ddof=1) / np.sqrt(2)
    assert f"| T clipped to the box (--clip-transport) | 0,1 | 60.0 ± {se:.1f} | 41.7 ± 8.3 | 0.200 |" in md
    assert "| T as it is (the paper; default) | 0 | 30.0 ± 0.0 | 30.0 ± 0.0 | 0.160 |" in md
    assert "| 5 | 1 | 99.0 ± 0.0 | 99.0 ± 0.0 |" in md and "| 20 | 1 | 30.0 ± 0.0 | 30.0 ± 0.0 |" in md


@pytest.mark.fast
def test_claims_read_off_a_summary():
    """Each of the paper's claims from a hand-made summary: the totals' order, the largest Q-DOT
    gain, AdvW on medium-expert against its own medium score, transport, the best alpha."""
    S = _module()
    m = lambda v, n=3: {"last3": {"mean": v, "seeds": n}, "final": {"mean": v + 1, "seeds": n}}
    cells = {"halfcheetah-medium-expert-v5|advw": m(20.0), "halfcheetah-medium-v5|advw": m(40.0),
             "halfcheetah-medium-expert-v5|bc": m(30.0), "halfcheetah-medium-expert-v5|qdot": m(80.0),
             "walker2d-medium-expert-v5|advw": m(90.0, 1), "walker2d-medium-v5|advw": m(70.0)}
    s = {"locomotion_total": {"last3": {"qdot": 500.0, "iql": 520.0, "advw": 300.0, "bc": 400.0}, "final": {}},
         "qdot_minus_iql": {"hopper-medium-v5": {"last3": 3.0, "final": 9.0, "complete": True},
                            "walker2d-medium-v5": {"last3": 7.5, "final": 1.0, "complete": True},
                            # one seed against one: larger, but it does not decide the claim
                            "hopper-medium-replay-v5": {"last3": 50.0, "final": 50.0, "complete": False}},
         "cells": cells,
         "transport": [{"dataset": "hopper-medium-replay-v5", "pearson_r": -0.5, "distance_low_quarter": 0.3,
                        "distance_high_quarter": 0.1},
                       {"dataset": "halfcheetah-medium-replay-v5", "pearson_r": -0.2, "distance_low_quarter": 0.1,
                        "distance_high_quarter": 0.2}],
         "alpha": {"5.0": {"last3": {"mean": 30.0, "seeds": 3}, "final": {"mean": 40.0, "seeds": 3}},
                   "20.0": {"last3": {"mean": 35.0, "seeds": 2}, "final": {"mean": 20.0, "seeds": 2}}}}
    c = S.claims(s)
    # ranked over every column with a total (BC included), not over the paper's three
    assert c["totals"]["order"] == ["iql", "qdot", "bc", "advw"] and c["totals"]["agrees"] is False
    assert (c["totals"]["qdot_rank"], c["totals"]["columns_ranked"], c["totals"]["best"]) == (2, 4, "iql")
    assert c["totals"]["three"] == {"order": ["iql", "qdot", "advw"], "paper_order": ["qdot", "iql", "advw"],
                                    "agrees": False}
    assert c["largest_gain"] == {"dataset": "walker2d-medium-v5", "gain": 7.5, "datasets_compared": 2,
                                 "paper_dataset": "hopper-medium-v5", "paper_gain": 10.4}
    hc, w = c["advw_medium_expert"]["halfcheetah"], c["advw_medium_expert"]["walker2d"]
    assert hc["below_own_medium"] is True and hc["best_other"] == "qdot" and hc["best_other_score"] == 80.0
    assert w["below_own_medium"] is False and w["best_other"] is None
    assert (hc["advw_seeds"], hc["complete"], w["advw_seeds"], w["complete"]) == (3, True, 1, False)
    assert "hopper" not in c["advw_medium_expert"]
    assert c["transport"]["hopper-medium-replay-v5"]["low_return_moved_further"] is True
    assert c["transport"]["halfcheetah-medium-replay-v5"]["low_return_moved_further"] is False
    assert c["alpha"]["best"] == "20.0" and c["alpha"]["seeds"] == {"5.0": 3, "20.0": 2}
    f = S.claims(s, "final")
    assert f["advw_medium_expert"]["halfcheetah"]["advw_medium_expert"] == 21.0
    assert f["largest_gain"]["dataset"] == "hopper-medium-v5" and f["alpha"]["best"] == "5.0" and "totals" not in f
    s["locomotion_total"]["last3"].pop("advw")
    t = S.claims(s)["totals"]  # AdvW unfinished: the rank is over the columns that have a total
    assert (t["order"], t["columns_ranked"], "three" in t) == (["iql", "qdot", "bc"], 3, False)
    s["locomotion_total"]["last3"].pop("qdot")
    assert "totals" not in S.claims(s)  # no Q-DOT total: nothing to rank


@pytest.mark.fast
def test_reference_comparison(tmp_path):
    """A peer's evaluations (benchmarks/peers/d3rlpy_scores.py's JSON lines) beside qdot's run of the
    same algorithm, dataset and seed and qdot's spread over seeds; unfinished peer files stay out."""
    S = _module()
    runs, ref = tmp_path / "runs", tmp_path / "reference" / "td3bc-d3rlpy"
    ds = "hopper-medium-replay-v5"
    for seed, ev in enumerate([[5.0, 10.0, 20.0, 30.0], [1.0, 2.0, 3.0, 6.0]]):
        _run(runs, "td3bc", ds, seed, ev, rates=[100.0], eval_s=0.0)
    ref.mkdir(parents=True)
    head = {"dataset": ds + ".hdf5", "steps": 100_000, "seed": 1, "d3rlpy": "2.8.1"}
    peer = [10.0, 12.0, 14.0, 19.0]
    (ref / f"{ds}-s1.jsonl").write_text("\n".join(json.dumps(x) for x in [head] + [
        {"step": 25_000 * (i + 1), "normalized": v} for i, v in enumerate(peer)]) + "\n")
    (ref / "hopper-medium-v5-s0.jsonl").write_text("")  # just started
    (ref / "walker2d-medium-v5-s0.jsonl").write_text(json.dumps(head) + "\n" + json.dumps(
        {"step": 5000, "normalized": 50.0}) + "\n")  # unfinished
    t = S.collect(runs)
    c = S.reference_comparison(tmp_path / "reference", t)
    assert list(c) == [f"td3bc|d3rlpy|{ds}|s1"]
    v = c[f"td3bc|d3rlpy|{ds}|s1"]
    assert v["peer_score"] == {"final": 19.0, "last3": pytest.approx(15.0)}
    assert v["qdot_same_seed"] == {"final": 6.0, "last3": pytest.approx(11 / 3)}
    assert v["qdot_over_seeds"]["last3"]["mean"] == pytest.approx((20.0 + 11 / 3) / 2)
    assert v["qdot_over_seeds"]["last3"]["stderr"] == pytest.approx(np.std([20.0, 11 / 3], ddof=1) / np.sqrt(2))
    s = S.summary(t, tmp_path / "alpha", runs, transport=False, ref_root=tmp_path / "reference")
    assert s["reference"] == c
    md = S.render_ablations(s).splitlines()
    assert f"| TD3+BC | {ds} | 1 | d3rlpy 19.0 | 15.0 | 6.0 | 3.7 | 11.8 ± 8.2 (2 seeds) |" in md


@pytest.mark.fast
def test_gain_is_paired_by_seed_and_totals_need_every_seed(tmp_path):
    """Q-DOT minus IQL is the mean of per-seed differences over the seeds both finished; a gain from
    fewer than three common seeds is marked incomplete and left out of the largest-gain claim; a
    column with a dataset short of a seed gets no environment or locomotion total."""
    S = _module()
    runs = tmp_path / "runs"
    hm, hmr = "hopper-medium-v5", "hopper-medium-replay-v5"
    for seed, (q, i) in enumerate([(50.0, 40.0), (60.0, 58.0), (70.0, 71.0)]):
        _run(runs, "qdot", hm, seed, [q - 10, q - 5, q], rates=[100.0], eval_s=0.0)
        _run(runs, "iql", hm, seed, [i, i, i], rates=[100.0], eval_s=0.0)
    _run(runs, "iql", hmr, 0, [10.0, 10.0, 10.0], rates=[100.0], eval_s=0.0)  # IQL seed 0 only
    for seed in (1, 2):  # Q-DOT also has seeds 1 and 2, which IQL lacks there
        _run(runs, "qdot", hmr, seed, [90.0, 90.0, 90.0], rates=[100.0], eval_s=0.0)
    _run(runs, "qdot", hmr, 0, [30.0, 30.0, 30.0], rates=[100.0], eval_s=0.0)
    for ds in S.DATASETS:  # BC on every dataset, but walker2d-medium-expert with two seeds
        for seed in range(2 if ds == "walker2d-medium-expert-v5" else 3):
            _run(runs, "bc", ds, seed, [1.0, 2.0, 3.0], rates=[100.0], eval_s=0.0)
    t = S.collect(runs)
    s = S.summary(t, tmp_path / "alpha", runs, transport=False)
    g = s["qdot_minus_iql"]
    # hopper-medium: (50-40 + 60-58 + 70-71) / 3 final; last three: (45-40 + 55-58 + 65-71) / 3
    assert g[hm]["final"] == pytest.approx(11.0 / 3) and g[hm]["last3"] == pytest.approx(-4.0 / 3)
    assert g[hm]["seeds"] == [0, 1, 2] and g[hm]["complete"] is True
    # hopper-medium-replay: seed 0 only (30 - 10), not Q-DOT's three-seed mean (70) minus IQL's 10
    assert g[hmr] == {"final": 20.0, "last3": 20.0, "seeds": [0], "complete": False}
    c = S.claims(s, "final")
    assert c["largest_gain"]["dataset"] == hm and c["largest_gain"]["datasets_compared"] == 1
    assert "bc" not in s["locomotion_total"]["final"] and "totals" not in c
    md = S.render(t, "md").splitlines()
    row = lambda label: next(x for x in md if x.startswith(f"| {label} "))  # noqa: E731
    bc = ["BC" == h.strip() for h in row("dataset").split("|")].index(True)
    assert row("hopper total").split("|")[bc].strip() == "**9.0**"  # 3 datasets x final 3.0, the only total
    assert row("walker2d total").split("|")[bc].strip() == "–"
    assert row("locomotion total").split("|")[bc].strip() == "–"
