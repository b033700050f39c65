"""Through the installed ``qdot`` command (all cases in one process, ``cli_driver.py``): a user's own
AntMaze and Kitchen data recorded with ``minari.DataCollector`` (no reference scores in the metadata)
and a D4RL-layout AntMaze file by path are scored by the paper's protocol, with the episode limit of
their environment in training and in ``qdot eval``; ``--ref-scale`` picks the locomotion references;
and ``qdot table`` refuses runs scored on different scales."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import h5py
import numpy as np
import pytest
from conftest import write_d4rl

from qdot import envs

pytestmark = pytest.mark.slow

DRIVER = Path(__file__).with_name("cli_driver.py")
TRAIN = ["--algo", "bc", "--steps", "20", "--steps-per-call", "20", "--eval-interval", "20", "--eval-episodes", "2",
         "--no-progress", "--hidden-dims", "16", "16"]
HOPPER_D4RL = (-20.272305, 3234.3)  # D4RL's infos.py
RECORDED_STEPS = 20  # the episode limit the Minari datasets are recorded with


def _record(root, dataset_id, env, steps=2 * RECORDED_STEPS, seed=0):
    """Minari's documented way: DataCollector around the real environment, then create_dataset,
    with no reference scores."""
    import minari

    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        collector = minari.DataCollector(env)
        collector.reset(seed=seed)
        collector.action_space.seed(seed)
        for _ in range(steps):
            _, _, term, trunc, _ = collector.step(collector.action_space.sample())
            if term or trunc:
                collector.reset()
        collector.create_dataset(dataset_id, algorithm_name="random", author="qdot tests", author_email="-",
                                 code_permalink="-", description="recorded by the tests")
        collector.close()
    finally:
        os.environ.pop("MINARI_DATASETS_PATH", None)
    meta = json.loads((root / dataset_id / "data" / "metadata.json").read_text())
    assert "ref_min_score" not in meta and "ref_max_score" not in meta
    return root / dataset_id


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("domains")
    minari_root = tmp / "minari"
    envs.ensure_robotics()
    _record(minari_root, "qdottest/antmaze/umaze-v0", gym.make("AntMaze_UMaze-v4", max_episode_steps=RECORDED_STEPS))
    tasks = ["microwave", "kettle", "light switch", "slide cabinet"]
    _record(minari_root, "qdottest/kitchen/partial-v0",
            gym.make("FrankaKitchen-v1", tasks_to_complete=tasks, max_episode_steps=RECORDED_STEPS))
    maze = tmp / "d4rl-files" / "antmaze-umaze-v2.hdf5"  # by path, named like the id, no env_id attribute
    maze.parent.mkdir()
    write_d4rl(maze, n=80, obs_dim=29, act_dim=8)
    hopper = tmp / "hopper-mine-v5.hdf5"  # a user's Hopper-v5 data with its own references
    write_d4rl(hopper, n=80, attrs={"env_id": "Hopper-v5", "ref_min_score": 0.0, "ref_max_score": 1000.0})
    damaged = tmp / "antmaze-damaged"  # a copy of the AntMaze data without episode 0's desired_goal
    shutil.copytree(minari_root / "qdottest" / "antmaze" / "umaze-v0", damaged)
    with h5py.File(damaged / "data" / "main_data.hdf5", "r+") as f:
        del f["episode_0/observations/desired_goal"]
    w = {k: str(tmp / "runs" / k) for k in ("ant", "kitchen", "maze", "hopper_d4rl", "hopper_own", "damaged")}
    cases = {  # the damaged case first: it is the one that imports gymnasium_robotics in this process
        "ant_damaged": ["train", "--dataset", str(damaged), "--workdir", w["damaged"], *TRAIN],
        "ant": ["train", "--dataset", "qdottest/antmaze/umaze-v0", "--workdir", w["ant"], *TRAIN],
        "kitchen": ["train", "--dataset", "qdottest/kitchen/partial-v0", "--workdir", w["kitchen"], *TRAIN],
        "maze": ["train", "--dataset", str(maze), "--env-id", "qdot/AntMaze_UMaze_D4RL-v0", "--workdir", w["maze"],
                 *TRAIN],
        "maze_eval": ["eval", w["maze"]],
        "hopper_d4rl": ["train", "--dataset", str(hopper), "--workdir", w["hopper_d4rl"], *TRAIN],
        "hopper_own": ["train", "--dataset", str(hopper), "--ref-scale", "dataset", "--workdir", w["hopper_own"],
                       *TRAIN],
        "table_mixed": ["table", w["hopper_d4rl"], w["hopper_own"], "--out", str(tmp / "mixed"), "--no-rliable"],
        "table_alike": ["table", w["hopper_d4rl"], "--out", str(tmp / "alike"), "--no-rliable"],
    }
    cases_file, results_file = tmp / "cases.json", tmp / "results.json"
    cases_file.write_text(json.dumps({k: {"argv": v} for k, v in cases.items()}))
    env = {**os.environ, "MINARI_DATASETS_PATH": str(minari_root), "QDOT_DATA_DIR": str(tmp / "qdot-data"),
           "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"}
    subprocess.run([sys.executable, str(DRIVER), str(cases_file), str(results_file)], env=env, check=True,
                   timeout=900)
    return tmp, {k: Path(v) for k, v in w.items()}, json.loads(results_file.read_text())


def _run_files(workdir):
    config = json.loads((workdir / "config.json").read_text())
    final = json.loads((workdir / "final.json").read_text())
    last = [json.loads(x) for x in (workdir / "evaluations.jsonl").read_text().splitlines()][-1]
    return config, final, last


def _ok(res, name):
    assert res[name]["code"] == 0, res[name]["stderr"][-3000:]
    return res[name]


def test_minari_antmaze_without_reference_scores_ends_with_a_success_rate(ran):
    _, w, res = ran
    out = _ok(res, "ant")
    config, final, last = _run_files(w["ant"])
    assert config["data"]["domain"] == "antmaze" and config["data"]["max_episode_steps"] == RECORDED_STEPS
    assert final["score"]["protocol"] == "success_rate" and (final["score"]["ref_min"], final["score"]["ref_max"]) == (0, 1)
    assert config["data"]["score"] == final["score"]
    assert len(last["returns"]) == 2 and set(last["returns"]) <= {0.0, 1.0}
    assert final["normalized_score"] == pytest.approx(100.0 * np.mean(last["returns"]))
    line = out["stdout"].strip().splitlines()[-1]
    assert line.endswith("[success rate × 100]") and "n/a" not in line


def test_minari_kitchen_without_reference_scores_counts_tasks(ran):
    _, w, res = ran
    out = _ok(res, "kitchen")
    config, final, last = _run_files(w["kitchen"])
    assert config["data"]["domain"] == "kitchen" and config["data"]["max_episode_steps"] == RECORDED_STEPS
    assert final["score"]["protocol"] == "tasks" and (final["score"]["ref_min"], final["score"]["ref_max"]) == (0, 4)
    assert all(r in (0, 1, 2, 3, 4) for r in last["returns"])
    assert final["normalized_score"] == pytest.approx(25.0 * np.mean(last["returns"]))
    assert out["stdout"].strip().splitlines()[-1].endswith("[tasks completed × 25]")


def test_a_d4rl_layout_antmaze_file_by_path_uses_d4rls_limit_in_training_and_eval(ran):
    _, w, res = ran
    _ok(res, "maze")
    config, final, last = _run_files(w["maze"])
    assert config["data"]["domain"] == "antmaze" and config["data"]["max_episode_steps"] == 700  # D4RL umaze
    assert config["data"]["env_id"] == "qdot/AntMaze_UMaze_D4RL-v0"
    assert final["score"]["protocol"] == "success_rate"
    assert final["normalized_score"] == pytest.approx(100.0 * np.mean(last["returns"]))
    ev = json.loads(_ok(res, "maze_eval")["stdout"].splitlines()[0])
    # qdot eval: the same limit, seeds and checkpoint as training's last evaluation, so the same episodes
    assert ev["max_episode_steps"] == 700 and ev["score"] == final["score"]
    assert ev["returns"] == last["returns"] and ev["normalized_score"] == pytest.approx(final["normalized_score"])


def test_the_reference_scale_option(ran):
    _, w, res = ran
    _ok(res, "hopper_d4rl"), _ok(res, "hopper_own")
    cfg_d, fin_d, last_d = _run_files(w["hopper_d4rl"])
    cfg_o, fin_o, last_o = _run_files(w["hopper_own"])
    lo, hi = HOPPER_D4RL
    assert fin_d["score"]["scale"] == "d4rl" and cfg_d["run"]["ref_scale"] is None  # the default for Hopper
    assert fin_d["normalized_score"] == pytest.approx(np.mean([100 * (r - lo) / (hi - lo) for r in last_d["returns"]]))
    assert fin_o["score"]["scale"] == "dataset" and cfg_o["run"]["ref_scale"] == "dataset"
    assert fin_o["normalized_score"] == pytest.approx(np.mean(last_o["returns"]) / 10.0)  # refs 0 / 1000
    assert last_d["scale"] == "d4rl" and last_o["scale"] == "dataset"  # every evaluation record says so
    assert cfg_d["data"]["max_episode_steps"] == 1000 and (cfg_d["data"]["ref_min"], cfg_d["data"]["ref_max"]) == (0, 1000)


def test_a_table_mixing_scales_is_refused_with_one_line(ran):
    tmp, w, res = ran
    mixed = res["table_mixed"]
    assert mixed["code"] == 2 and "Traceback" not in mixed["stderr"]
    lines = mixed["stderr"].strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("qdot: error: ")
    assert str(w["hopper_d4rl"]) in lines[0] and str(w["hopper_own"]) in lines[0] and "scored differently" in lines[0]
    assert not (tmp / "mixed.md").exists()
    alike = _ok(res, "table_alike")
    assert "scored as: return on D4RL's reference scale (random -20.2723, expert 3234.3)" in alike["stdout"]


def test_a_damaged_antmaze_dataset_is_one_line_without_gymnasium_robotics_import_notice(ran):
    """Gymnasium-Robotics prints a notice about its Adroit tasks to stderr when it is imported; a
    refusal of AntMaze data (the first import in the process) is still one line."""
    tmp, w, res = ran
    out = res["ant_damaged"]
    lines = [ln for ln in out["stderr"].splitlines() if ln.strip()]
    assert out["code"] == 2 and "Traceback" not in out["stderr"], out["stderr"][-2000:]
    assert len(lines) == 1 and lines[0].startswith(f"qdot: error: {tmp / 'antmaze-damaged'}"), lines
    assert "'episode_0/observations'" in lines[0] and "desired_goal" in lines[0]
    assert not w["damaged"].exists()
