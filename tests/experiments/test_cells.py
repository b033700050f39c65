"""A table cell (one algorithm on one dataset) is one setting over seeds: `qdot table`, its rliable
statistics and `qdot plot curves` refuse two runs of one seed (a sweep's grid points) and runs of
different settings (another alpha, another step budget) with one line naming both runs, and accept
runs that differ only in how they were executed (workdir, steps per call, seed layout, ...)."""

import json

import pytest

from qdot.cli import main
from qdot.errors import DataError
from qdot.experiments import stats, table
from qdot.experiments.runs import by_cell, find_runs, setting

pytestmark = pytest.mark.fast


def _run(root, name, seed, score, steps=100, alpha=5.0, steps_per_call=10, agent_extra=None):
    d = root / name / f"s{seed}"
    d.mkdir(parents=True)
    run = {"seed": seed, "seeds": None, "workdir": str(d), "steps": steps, "eval_interval": 50,
           "steps_per_call": steps_per_call, "seed_layout": "unroll", "progress": False, "log": "jsonl"}
    agent = {"alpha": alpha, "hidden_dims": [8, 8], **(agent_extra or {})}
    (d / "config.json").write_text(json.dumps({"algo": "qdot", "run": run, "agent": agent,
                                               "data": {"id": "hopper-medium-v5", "domain": "locomotion"}}))
    (d / "final.json").write_text(json.dumps({"normalized_score": score, "steps": steps, "commit": "c"}))
    (d / "evaluations.jsonl").write_text(json.dumps({"step": steps, "normalized_score": score}) + "\n")
    return d


def _refused(capsys, argv):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert exc.value.code == 2 and len(lines) == 1 and lines[0].startswith("qdot: error: "), lines
    return lines[0]


def test_two_grid_points_of_one_seed_are_refused(tmp_path, capsys):
    a = _run(tmp_path, "alpha1", 0, 40.0, alpha=1.0)
    b = _run(tmp_path, "alpha20", 0, 80.0, alpha=20.0)
    out = tmp_path / "t" / "table"
    line = _refused(capsys, ["table", str(tmp_path), "--out", str(out), "--no-rliable"])
    assert f"{a} and {b}: both are seed 0 of qdot on hopper-medium-v5" in line
    assert not out.parent.exists()  # refused before anything is written (the mean 60.0 was a table before)
    with pytest.raises(DataError, match="both are seed 0"):
        stats.score_matrices([tmp_path])
    _refused(capsys, ["plot", "curves", str(tmp_path), "--out", str(tmp_path / "f" / "c.png")])
    # each grid point alone is a table
    assert table.collect([tmp_path / "alpha20"])["cells"][("hopper-medium-v5", "qdot")] == (80.0, 0.0)


def test_seeds_of_different_settings_are_refused_naming_the_key(tmp_path, capsys):
    a = _run(tmp_path, "short", 0, 40.0, steps=100)
    b = _run(tmp_path, "long", 1, 80.0, steps=1000)
    line = _refused(capsys, ["table", str(tmp_path), "--out", str(tmp_path / "t" / "t"), "--no-rliable"])
    assert "with different settings (run.steps " in line and str(a) in line and str(b) in line
    c = _run(tmp_path / "other", "x", 2, 50.0, alpha=20.0)
    with pytest.raises(DataError, match=r"agent.alpha 5.0 against 20.0"):
        by_cell(find_runs([tmp_path / "short", c.parent]))


def test_runs_differing_only_in_how_they_ran_share_a_cell(tmp_path):
    _run(tmp_path, "a", 0, 40.0, steps_per_call=10)
    _run(tmp_path, "b", 1, 50.0, steps_per_call=50)  # another workdir and chunking: the same setting
    _run(tmp_path, "c", 2, 60.0, agent_extra={"matmul_dtype": "float32"})  # a key the older configs lack
    t = table.collect([tmp_path])
    assert t["cells"][("hopper-medium-v5", "qdot")][0] == pytest.approx(50.0) and t["n"][("hopper-medium-v5", "qdot")] == 3
    keys = setting(find_runs([tmp_path / "a"])[0])
    assert keys["agent.alpha"] == 5.0 and keys["run.steps"] == 100 and keys["agent.hidden_dims"] == [8, 8]
    assert not any(k.split(".", 1)[1] in ("seed", "workdir", "steps_per_call", "seed_layout") for k in keys)


def _with_rewards(d, transform, domain="locomotion"):
    cfg = json.loads((d / "config.json").read_text())
    cfg["run"]["preprocessing"] = {"reward_transform": transform}
    cfg["data"]["domain"] = domain
    (d / "config.json").write_text(json.dumps(cfg))
    return d


def test_a_reward_recipe_is_the_transform_it_applies_in_the_runs_domain(tmp_path):
    """CQL's recipe and ``none`` train on the same rewards on locomotion data, so their seeds are one
    cell; IQL's ``auto`` and TD3+BC's recipe do not, so they are refused as two settings."""
    _with_rewards(_run(tmp_path / "a", "x", 0, 40.0), "cql")
    _with_rewards(_run(tmp_path / "a", "y", 1, 50.0), "none")
    assert len(by_cell(find_runs([tmp_path / "a"]))[("hopper-medium-v5", "qdot")]) == 2
    _with_rewards(_run(tmp_path / "b", "x", 0, 40.0), "auto")
    _with_rewards(_run(tmp_path / "b", "y", 1, 50.0), "td3bc")
    with pytest.raises(DataError, match=r"run.preprocessing.reward_transform 'locomotion_scale' against 'none'"):
        by_cell(find_runs([tmp_path / "b"]))
    # on AntMaze data the same two recipes apply the same shift: one cell
    _with_rewards(_run(tmp_path / "c", "x", 0, 40.0), "auto", "antmaze")
    _with_rewards(_run(tmp_path / "c", "y", 1, 50.0), "td3bc", "antmaze")
    assert len(by_cell(find_runs([tmp_path / "c"]))[("hopper-medium-v5", "qdot")]) == 2
    assert setting(find_runs([tmp_path / "c" / "x"])[0])["run.preprocessing.reward_transform"] == "antmaze_shift"
