"""results/datasets/warmup.py: the medium-replay files without SAC's random warm-up, and the BC rows it reads."""

import json
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import write_d4rl

sys.path.insert(0, str(Path(__file__).parents[2] / "results" / "datasets"))
import warmup as w  # noqa: E402

sys.path.pop(0)


@pytest.mark.fast
def test_the_cut_is_the_first_episode_start_at_or_after_the_warmup():
    term = np.zeros(12, bool)
    tout = np.zeros(12, bool)
    term[[2, 6]] = True  # episodes start at rows 0, 3, 7
    tout[11] = True
    assert [w.first_episode_at_or_after(term, tout, r) for r in (0, 1, 3, 4, 7, 8, 12)] == [0, 3, 3, 7, 7, 12, 12]


@pytest.mark.fast
def test_without_warmup_keeps_every_array_from_the_cut_and_records_it(tmp_path):
    src, dst = tmp_path / "hopper-medium-replay-d4rl-v5.hdf5", tmp_path / "out" / "x.hdf5"
    data = write_d4rl(src, n=230, episode_len=50, attrs={"dataset_id": "hopper-medium-replay-d4rl-v5", "seed": 3})
    made = w.without_warmup(src, dst, warmup=60)  # episodes start at 0, 50, 100, ...: the cut is 100
    assert made == {"rows_dropped": 100, "rows": 130}
    with h5py.File(dst) as f:
        for k in ("observations", "next_observations", "actions", "rewards", "terminals", "timeouts",
                  "infos/qpos", "infos/qvel"):
            np.testing.assert_array_equal(f[k][()], data[k][100:])
        assert f["metadata/algorithm"][()] == b"SAC"
        assert f.attrs["dataset_id"] == "hopper-medium-replay-d4rl-v5-nowarmup" and f.attrs["seed"] == 3
        assert f.attrs["rows_dropped"] == 100 and f.attrs["size"] == 130
        assert f.attrs["derived_from"] == src.name


@pytest.mark.fast
def test_the_learning_starts_read_from_the_shipped_policies():
    assert w.learning_starts("HalfCheetah-v5") == 10_000


def _run(folder, seed, scores, algo="bc", dataset="halfcheetah-medium-replay-d4rl-v5"):
    d = folder / "default" / f"s{seed}"
    d.mkdir(parents=True)
    (d / "config.json").write_text(json.dumps({"algo": algo, "run": {"seed": seed},
                                               "data": {"id": dataset, "domain": "locomotion"}}))
    (d / "evaluations.jsonl").write_text("".join(json.dumps({"normalized_score": s}) + "\n" for s in scores))
    (d / "final.json").write_text("{}")


@pytest.mark.fast
def test_summary_reads_the_runs_by_their_recorded_dataset_id(tmp_path, monkeypatch):
    table, runs = tmp_path / "table", tmp_path / "warm"
    row = "halfcheetah-medium-replay-d4rl-v5"
    _run(table / "bc" / row, 0, [1.0, 2.0, 3.0, 4.0])
    _run(runs / "runs" / "bc" / f"_root_.qdot_data_derived_{row}-nowarmup.hdf5", 0, [30.0, 33.0, 36.0, 39.0],
         dataset=f"{row}-nowarmup")
    _run(runs / "runs" / "bc" / f"_root_.qdot_data_derived_{row}-nowarmup.hdf5", 1, [10.0, 20.0, 30.0, 40.0],
         dataset=f"{row}-nowarmup")
    monkeypatch.setattr(w, "TABLE_RUNS", table)
    monkeypatch.setattr(w, "RUNS", runs)
    _run(table / "iql" / row, 0, [5.0, 6.0, 7.0], algo="iql")
    text = w.summary({row: {"rows_dropped": 10000, "rows": 110000}})
    assert f"| BC | {row} | 10,000 (120,000) | 3.0 (3.0) | 33.0 (36.0, 30.0) | 36.6 |" in text
    assert "| BC | hopper-medium-replay-d4rl-v5 | — | — | — | 18.1 |" in text
    assert "| IQL |" not in text  # IQL is listed where it was run without the warm-up
    _run(runs / "runs" / "iql" / f"x_{row}-nowarmup.hdf5", 0, [40.0, 41.0, 42.0], algo="iql", dataset=f"{row}-nowarmup")
    assert f"| IQL | {row} | 10,000 (120,000) | 6.0 (6.0) | 41.0 (41.0) | 44.2 |" in w.summary({row: {"rows_dropped": 10000, "rows": 110000}})
