"""Readers on files written in the exact D4RL and Minari formats, and every bad-input case."""

import subprocess
import sys

import h5py
import numpy as np
import pytest
from conftest import write_d4rl, write_minari

from qdot.cli import main
from qdot.data import DataError, Preprocessing, load_dataset, registry
from qdot.data.transitions import ACTION_CLIP_EPS

pytestmark = pytest.mark.fast


def test_d4rl_qlearning_semantics(tmp_path):
    path = tmp_path / "x.hdf5"
    raw = write_d4rl(path, n=400, episode_len=50)
    ds = load_dataset(str(path), Preprocessing(reward_transform="none", clip_actions=None),
                      env_id="Hopper-v4")
    t = ds.transitions
    # rows 0..398 (the last row has no next row); time-out rows 49, 99, ..., 349 are dropped
    timeout_rows = np.flatnonzero(raw["timeouts"][:399])
    assert list(timeout_rows) == list(range(49, 399, 50))
    kept = np.setdiff1d(np.arange(399), timeout_rows)
    assert len(t) == len(kept) == 392
    np.testing.assert_array_equal(t.observations, raw["observations"][kept])
    np.testing.assert_array_equal(t.next_observations, raw["observations"][kept + 1])
    np.testing.assert_array_equal(t.actions, raw["actions"][kept])
    # within an episode the next row is the stored next observation
    np.testing.assert_allclose(t.next_observations, raw["next_observations"][kept])
    np.testing.assert_array_equal(t.masks, np.ones(392))  # no terminals: time-outs are not terminals
    # IQL's trajectory ends: before every dropped time-out, and the last row
    assert list(np.flatnonzero(t.dones_float)) == [49 * k - 1 for k in range(1, 9)]


def test_d4rl_terminals_masks_and_locomotion_reward_scale(tmp_path):
    path = tmp_path / "x.hdf5"
    raw = write_d4rl(path, n=300, episode_len=50, terminal_every=2)
    ds = load_dataset(str(path), env_id="Hopper-v4")
    t = ds.transitions
    # episodes 2, 4, 6 end in terminals (rows 99, 199, 299->excluded); they are kept with mask 0
    term_rows = [99, 199]
    timeout_rows = [49, 149, 249]
    kept = np.setdiff1d(np.arange(299), timeout_rows)
    assert len(t) == len(kept)
    assert set(np.flatnonzero(t.masks == 0)) == {int(np.searchsorted(kept, r)) for r in term_rows}
    # rewards: scaled by 1000 / (max - min trajectory return), trajectories split as IQL does
    bounds = [(0, 49), (50, 100), (100, 149), (150, 200), (200, 249), (250, 299)]
    returns = [raw["rewards"][a:b].sum() for a, b in bounds]
    scale = 1000.0 / (max(returns) - min(returns))
    np.testing.assert_allclose(t.rewards, raw["rewards"][kept] * scale, rtol=1e-5)
    np.testing.assert_allclose(ds.raw_rewards, raw["rewards"][kept])


def test_action_clipping_and_options(tmp_path):
    path = tmp_path / "x.hdf5"
    write_d4rl(path, n=120, episode_len=40)
    with h5py.File(path, "r+") as f:
        a = f["actions"][()]
        a[0] = [1.0, -1.0, 0.5]
        f["actions"][...] = a
    t = load_dataset(str(path), env_id="Hopper-v4").transitions
    np.testing.assert_allclose(t.actions[0], [1 - ACTION_CLIP_EPS, -1 + ACTION_CLIP_EPS, 0.5])
    kept_all = load_dataset(str(path), Preprocessing(drop_timeouts=False, reward_transform="none"),
                            env_id="Hopper-v4").transitions
    assert len(kept_all) == 119
    shifted = load_dataset(str(path), Preprocessing(reward_transform="antmaze_shift"), env_id="Hopper-v4")
    np.testing.assert_allclose(shifted.transitions.rewards, shifted.raw_rewards - 1.0)
    stored = load_dataset(str(path), Preprocessing(next_obs_from_next_row=False), env_id="Hopper-v4")
    assert len(stored.transitions) == 120 - 3  # every row has a stored s'; the 3 time-outs dropped


def test_registry_ids(data_dir):
    spec = registry.resolve("hopper-medium-v2")
    assert spec.env_id == "Hopper-v4" and spec.domain == "locomotion"
    assert spec.path == data_dir / "d4rl" / "hopper-medium-v2.hdf5"
    assert (spec.ref_min, spec.ref_max) == (-20.272305, 3234.3)
    gen = registry.resolve("walker2d-medium-expert-v5")
    assert gen.env_id == "Walker2d-v5" and gen.generated
    assert registry.resolve("antmaze-umaze-v2").domain == "antmaze"
    assert registry.resolve("antmaze-umaze-v2").max_episode_steps == 700
    assert registry.resolve("kitchen-partial-v0").domain == "kitchen"
    with pytest.raises(DataError, match="not a known dataset id"):
        registry.resolve("hopper-nonsense-v2")


def test_load_d4rl_by_id(data_dir):
    (data_dir / "d4rl").mkdir(parents=True)
    write_d4rl(data_dir / "d4rl" / "hopper-medium-v2.hdf5", n=200)
    ds = load_dataset("hopper-medium-v2")
    assert ds.env_id == "Hopper-v4" and ds.ref_max == 3234.3
    assert float(ds.normalize(np.array([3234.3]))[0]) == pytest.approx(100.0)
    assert float(ds.normalize(np.array([-20.272305]))[0]) == pytest.approx(0.0)


def test_minari_reader(tmp_path):
    root = tmp_path / "mujoco" / "hopper" / "test-v0"
    eps = write_minari(root, episodes=(30, 25, 40))
    ds = load_dataset(str(root), Preprocessing(reward_transform="none", clip_actions=None))
    t = ds.transitions
    assert ds.env_id == "Hopper-v5" and (ds.ref_min, ds.ref_max) == (-20.0, 3000.0)
    assert len(t) == 95
    np.testing.assert_array_equal(t.observations[:30], eps[0]["observations"][:-1])
    np.testing.assert_array_equal(t.next_observations[:30], eps[0]["observations"][1:])
    np.testing.assert_array_equal(t.observations[30:55], eps[1]["observations"][:-1])
    # episode 0 ends in a termination (mask 0), episode 1 in a truncation (mask stays 1)
    assert t.masks[29] == 0 and t.masks[54] == 1 and t.masks[:29].min() == 1
    assert list(np.flatnonzero(t.dones_float)) == [29, 54, 94]
    np.testing.assert_allclose(t.trajectory_returns(), [e["rewards"].sum() for e in eps], rtol=1e-5)


def test_minari_by_id(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    write_minari(tmp_path / "mujoco" / "hopper" / "test-v0")
    assert load_dataset("mujoco/hopper/test-v0").env_id == "Hopper-v5"


# ---- bad input: one clear line naming the file, the key and what was expected; exit 2 ----

def _bad_cases(tmp_path):
    cases = {}
    cases["missing"] = (tmp_path / "nope.hdf5", ["file not found"])
    p = tmp_path / "garbage.hdf5"
    p.write_bytes(b"this is not an HDF5 file" * 10)
    cases["not_hdf5"] = (p, ["not a readable HDF5 file"])
    p = tmp_path / "trunc.hdf5"
    write_d4rl(p, n=2000)
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    cases["truncated"] = (p, ["truncated"])
    p = tmp_path / "nokey.hdf5"
    write_d4rl(p, drop=("actions",))
    cases["missing_key"] = (p, ["'actions'", "missing"])
    p = tmp_path / "lengths.hdf5"
    write_d4rl(p, n=100)
    with h5py.File(p, "r+") as f:
        r = f["rewards"][()]
        del f["rewards"]
        f["rewards"] = r[:90]
    cases["lengths"] = (p, ["'rewards'", "expected 100 rows", "found 90"])
    p = tmp_path / "nan.hdf5"
    write_d4rl(p, n=100)
    with h5py.File(p, "r+") as f:
        o = f["observations"][()]
        o[7, 2] = np.nan
        f["observations"][...] = o
    cases["nan"] = (p, ["'observations'", "finite", "row 7"])
    p = tmp_path / "inf.hdf5"
    write_d4rl(p, n=100)
    with h5py.File(p, "r+") as f:
        r = f["rewards"][()]
        r[3] = np.inf
        f["rewards"][...] = r
    cases["inf"] = (p, ["'rewards'", "finite"])
    p = tmp_path / "obsdim.hdf5"
    write_d4rl(p, obs_dim=10, attrs={"env_id": "Hopper-v5"})
    cases["obs_dim"] = (p, ["'observations'", "width 10", "Hopper-v5", "expects 11"])
    p = tmp_path / "actdim.hdf5"
    write_d4rl(p, act_dim=2, attrs={"env_id": "Hopper-v5"})
    cases["act_dim"] = (p, ["'actions'", "width 2", "expects 3"])
    p = tmp_path / "empty.hdf5"
    write_d4rl(p, n=1)
    with h5py.File(p, "w") as f:
        for k, shape in {"observations": (0, 11), "actions": (0, 3), "rewards": (0,),
                         "terminals": (0,), "timeouts": (0,)}.items():
            f.create_dataset(k, data=np.zeros(shape, np.float32))
    cases["empty"] = (p, ["empty"])
    return cases


BAD = ["missing", "not_hdf5", "truncated", "missing_key", "lengths", "nan", "inf", "obs_dim",
       "act_dim", "empty"]


@pytest.mark.parametrize("case", BAD)
def test_bad_input_is_a_clear_error(tmp_path, case, capsys):
    path, needles = _bad_cases(tmp_path)[case]
    with pytest.raises(SystemExit) as exc:
        main(["train", "--dataset", str(path), "--steps", "10", "--no-progress",
              "--workdir", str(tmp_path / "run")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    line = err.strip()
    assert line.startswith("qdot: error:") and "\n" not in line
    assert str(path) in line
    for needle in needles:
        assert needle in line, (needle, line)


def test_minari_missing_key_is_a_clear_error(tmp_path):
    root = tmp_path / "m"
    write_minari(root)
    with h5py.File(root / "data" / "main_data.hdf5", "r+") as f:
        del f["episode_1/actions"]
    with pytest.raises(DataError, match=r"episode_1/actions' is missing"):
        load_dataset(str(root))


def test_bad_input_from_the_installed_command(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "qdot.cli", "train", "--dataset",
                           str(tmp_path / "absent.hdf5")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert f"{tmp_path / 'absent.hdf5'}: file not found" in proc.stderr


def _minari_with(tmp_path, **replace):
    root = tmp_path / "m"
    write_minari(root)
    with h5py.File(root / "data" / "main_data.hdf5", "r+") as f:
        for key, value in replace.items():
            key = key.replace("__", "/")
            del f[key]
            f[key] = value
    return root


@pytest.mark.parametrize("replace, needles", [
    ({"episode_0__terminations": np.full(30, 0.5)}, ["'episode_0/terminations'", "0/1 flags", "0.5 at row 0"]),
    ({"episode_1__truncations": np.full(25, 2)}, ["'episode_1/truncations'", "0/1 flags", "2 at row 0"]),
    ({"episode_0__rewards": np.zeros((30, 2), np.float32)}, ["'episode_0/rewards'", "shape (T,)", "(30, 2)"]),
    ({"episode_0__observations": np.zeros((31, 7), np.float32)}, ["'episode_0/observations'", "width 7", "expected 11"]),
    ({"episode_2__actions": np.zeros((40, 2), np.float32)}, ["'episode_2/actions'", "width 2", "expected 3"]),
])
def test_malformed_minari_episodes_are_named(tmp_path, replace, needles):
    """Flags that are not 0/1, per-step arrays of the wrong shape and rows of the wrong width are
    refused naming the episode's key (before: loaded, a misleading row count, or 'damaged file')."""
    root = _minari_with(tmp_path, **replace)
    with pytest.raises(DataError) as err:
        load_dataset(str(root))
    msg = str(err.value)
    assert msg.startswith(str(root / "data" / "main_data.hdf5")), msg
    for n in needles:
        assert n in msg, (n, msg)


def test_a_damaged_arrow_minari_dataset_names_its_data_folder(tmp_path):
    """A damaged Arrow-format dataset is refused naming its data folder, where the episodes are (it
    named main_data.hdf5 before, a file that format does not have)."""
    pytest.importorskip("pyarrow")
    root = tmp_path / "m"
    write_minari(root, data_format="arrow")
    part = sorted((root / "data").rglob("*.arrow"))[0]
    part.write_bytes(b"x" * 100)
    with pytest.raises(DataError) as err:
        load_dataset(str(root))
    msg = str(err.value)
    assert msg.startswith(f"{root / 'data'}: "), msg
    assert "main_data.hdf5" not in msg and "damaged" in msg, msg


def test_an_empty_minari_episode_is_skipped(tmp_path):
    root = _minari_with(tmp_path, episode_0__observations=np.zeros((1, 11), np.float32),
                        episode_0__actions=np.zeros((0, 3), np.float32), episode_0__rewards=np.zeros(0, np.float32),
                        episode_0__terminations=np.zeros(0, bool), episode_0__truncations=np.zeros(0, bool))
    assert len(load_dataset(str(root), Preprocessing(reward_transform="none")).transitions) == 25 + 40
