"""The reward transform per domain, on one small D4RL-layout file: Kitchen rewards are unchanged
(IQL's reference code transforms only locomotion and AntMaze rewards), AntMaze rewards are shifted
by -1, locomotion rewards are scaled so that the trajectory returns span 1000."""

import numpy as np
import pytest
from conftest import write_d4rl

from qdot import envs
from qdot.data import Preprocessing, load_dataset
from qdot.data.transitions import resolve_reward_transform

pytestmark = pytest.mark.fast


def test_kitchen_rewards_are_unchanged(tmp_path, data_dir):
    path = tmp_path / "k.hdf5"
    raw = write_d4rl(path, n=300, obs_dim=60, act_dim=9, episode_len=50, terminal_every=3)
    # rows 0..298 (s' from the next row), the time-out rows dropped; terminals kept with mask 0
    kept = np.setdiff1d(np.arange(299), np.flatnonzero(raw["timeouts"][:299]))
    rewards = raw["rewards"][kept]
    assert np.ptp(rewards) > 0.5  # a transform would show

    assert resolve_reward_transform("auto", "kitchen") == "none"
    kitchen = load_dataset(str(path), env_id=envs.kitchen_id("partial"), check_env=False)
    assert kitchen.domain == "kitchen"
    np.testing.assert_array_equal(kitchen.transitions.rewards, rewards)
    np.testing.assert_array_equal(kitchen.raw_rewards, rewards)

    # the same file by the D4RL kitchen id: the same rewards
    (data_dir / "d4rl").mkdir(parents=True)
    (data_dir / "d4rl" / "kitchen-partial-v0.hdf5").write_bytes(path.read_bytes())
    by_id = load_dataset("kitchen-partial-v0", check_env=False)
    assert by_id.domain == "kitchen"
    np.testing.assert_array_equal(by_id.transitions.rewards, rewards)

    # while the other domains' transforms change them (so the comparison above can fail)
    antmaze = load_dataset(str(path), env_id=envs.antmaze_id("umaze"), check_env=False)
    assert antmaze.domain == "antmaze"
    np.testing.assert_allclose(antmaze.transitions.rewards, rewards - 1.0, rtol=1e-6)
    loco = load_dataset(str(path), env_id="Hopper-v5", check_env=False)
    returns = loco.transitions.trajectory_returns(rewards)
    np.testing.assert_allclose(loco.transitions.rewards, rewards * 1000.0 / np.ptp(returns), rtol=1e-5)
    # and an explicit choice overrides the domain's
    forced = load_dataset(str(path), Preprocessing(reward_transform="antmaze_shift"),
                          env_id=envs.kitchen_id("partial"), check_env=False)
    np.testing.assert_allclose(forced.transitions.rewards, rewards - 1.0, rtol=1e-6)


#: The recipes' transform per domain, written out from the reference codes (IQL's dataset_utils.py;
#: TD3_BC's main.py, which changes no reward; CQL's cql_mujoco_new.py and cql_antmaze_new.py).
RECIPES = {
    ("auto", "locomotion"): "locomotion_scale", ("auto", "antmaze"): "antmaze_shift", ("auto", "kitchen"): "none",
    ("td3bc", "locomotion"): "none", ("td3bc", "antmaze"): "antmaze_shift", ("td3bc", "kitchen"): "none",
    ("cql", "locomotion"): "none", ("cql", "antmaze"): "antmaze_cql", ("cql", "kitchen"): "none",
    ("default", "locomotion"): "locomotion_scale", ("default", "antmaze"): "antmaze_shift",
    ("none", "locomotion"): "none", ("antmaze_cql", "kitchen"): "antmaze_cql",
}


@pytest.mark.parametrize("recipe,domain", sorted(RECIPES))
def test_each_recipe_picks_the_reference_codes_transform(recipe, domain):
    assert resolve_reward_transform(recipe, domain) == RECIPES[recipe, domain]


def test_cqls_antmaze_rewards_are_centred_and_scaled(tmp_path):
    """CQL's AntMaze script: (r - 0.5) * 4, so the 0/1 rewards become -2/+2; on locomotion CQL's and
    TD3+BC's recipes leave the rewards raw, where IQL's scales them."""
    path = tmp_path / "m.hdf5"
    raw = write_d4rl(path, n=120, obs_dim=29, act_dim=8, episode_len=40)
    kept = np.setdiff1d(np.arange(119), np.flatnonzero(raw["timeouts"][:119]))
    sparse = (raw["rewards"] > np.median(raw["rewards"])).astype(np.float32)
    import h5py

    with h5py.File(path, "r+") as f:
        f["rewards"][...] = sparse
    ant = load_dataset(str(path), Preprocessing(reward_transform="cql"), env_id=envs.antmaze_id("umaze"),
                       check_env=False)
    assert set(np.unique(ant.transitions.rewards)) == {-2.0, 2.0}
    np.testing.assert_array_equal(ant.transitions.rewards, (sparse[kept] - 0.5) * 4.0)
    np.testing.assert_array_equal(ant.raw_rewards, sparse[kept])
    for recipe in ("cql", "td3bc"):
        loco = load_dataset(str(path), Preprocessing(reward_transform=recipe), env_id="Hopper-v5", check_env=False)
        np.testing.assert_array_equal(loco.transitions.rewards, sparse[kept])
    iql = load_dataset(str(path), Preprocessing(reward_transform="auto"), env_id="Hopper-v5", check_env=False)
    assert not np.array_equal(iql.transitions.rewards, sparse[kept])
