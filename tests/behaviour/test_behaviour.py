"""Behaviour-policy training (SAC): a killed run resumes bit-identically, also from the shipped
files alone (buffer rebuilt by re-simulating the recorded actions)."""

import shutil

import numpy as np
import pytest

from qdot.behaviour.train import BehaviourConfig, replay_actions, train_behaviour

pytestmark = pytest.mark.slow

SMALL = dict(env_id="Hopper-v5", learning_starts=200, update_every=50, batch_size=32,
             snapshot_every=200, state_every=200, eval_episodes=1)


def test_behaviour_training_resumes_exactly(tmp_path):
    full = train_behaviour(BehaviourConfig(total_steps=600, **SMALL), tmp_path / "full", log=lambda m: None)
    part = tmp_path / "part"
    train_behaviour(BehaviourConfig(total_steps=400, **SMALL), part, log=lambda m: None)
    no_buffer = tmp_path / "no-buffer"
    shutil.copytree(part, no_buffer)
    (no_buffer / "state" / "buffer.npz").unlink()
    for out in (part, no_buffer):
        train_behaviour(BehaviourConfig(total_steps=600, **SMALL), out, log=lambda m: None)
        assert ((full / "policies" / "step_0000600.msgpack").read_bytes()
                == (out / "policies" / "step_0000600.msgpack").read_bytes())
    np.testing.assert_array_equal(np.load(full / "actions.npy"), np.load(part / "actions.npy"))

    # re-simulating the recorded actions reproduces the replay buffer exactly
    with np.load(full / "state" / "buffer.npz") as buf:
        replayed = replay_actions("Hopper-v5", np.load(full / "actions.npy"), seed=0)
        for k in ("observations", "next_observations", "rewards", "masks"):
            np.testing.assert_array_equal(buf[k], replayed[k])


def test_ship_policies_and_make_every_kind(tmp_path):
    import h5py

    from qdot.behaviour import ship
    from qdot.behaviour.make import make_dataset
    from qdot.data import load_dataset
    from qdot.training.config import RunConfig
    from qdot.training.run import train_and_evaluate
    from qdot.training.rundir import config_from_dict

    run = train_behaviour(BehaviourConfig(total_steps=600, **SMALL), tmp_path / "sac", log=lambda m: None)
    root = tmp_path / "policies"
    meta = ship.ship(run, "Hopper-v5", root=root, episodes=3)
    assert meta["expert_step"] == 600 and meta["medium_step"] in (200, 400)
    # medium is chosen on the re-measured returns of the candidates, not on the snapshot evaluations
    cands = {c["step"]: c for c in meta["medium_candidates"]}
    assert set(cands) == {200, 400}
    target = meta["expert_return_deterministic"] / 3
    assert meta["medium_step"] == min(cands, key=lambda s: abs(cands[s]["deterministic"] - target))
    assert meta["medium_return_deterministic"] == cands[meta["medium_step"]]["deterministic"]
    with pytest.raises(ValueError, match="medium_criterion"):
        ship.ship(run, "Hopper-v5", root=tmp_path / "other", episodes=1, medium_criterion="best")
    _criterion_picks_on_its_own_returns(ship, run, tmp_path)
    assert (root / "Hopper-v5" / "expert.msgpack").exists()
    data = tmp_path / "data"
    sizes = {}
    for kind in ("medium", "expert", "medium-replay", "medium-expert"):
        path = make_dataset(f"hopper-{kind}-v5", data, size=300, policy_root=root)
        with h5py.File(path) as f:
            sizes[kind] = len(f["rewards"])
            assert f.attrs["ref_max_score"] == meta["expert_return_deterministic"]
            assert f.attrs["ref_min_score"] == meta["random_return"]
            assert {"infos/qpos", "infos/qvel", "timeouts", "terminals", "next_observations"} <= set(
                f.keys()) | {f"infos/{k}" for k in f["infos"].keys()}
    assert sizes == {"medium": 300, "expert": 300, "medium-replay": meta["medium_step"], "medium-expert": 600}
    # medium-replay is exactly the training buffer up to the medium snapshot
    replay = make_dataset("hopper-medium-replay-v5", data, size=300, policy_root=root)
    with h5py.File(replay) as f, np.load(run / "state" / "buffer.npz") as buf:
        np.testing.assert_array_equal(f["observations"][()], buf["observations"][: meta["medium_step"]])
        np.testing.assert_array_equal(f["rewards"][()], buf["rewards"][: meta["medium_step"]])
    # read, train a few steps, evaluate in MuJoCo
    ds = load_dataset(str(make_dataset("hopper-medium-expert-v5", data, size=300, policy_root=root)))
    assert ds.env_id == "Hopper-v5" and len(ds.transitions) > 500
    final = train_and_evaluate(
        RunConfig(algo="qdot", dataset=str(ds.path), steps=100, eval_interval=100, eval_episodes=1,
                  steps_per_call=100, workdir=str(tmp_path / "run"), progress=False),
        config_from_dict("qdot", {"hidden_dims": [32, 32], "psi_hidden_dims": [32, 32]}))
    assert final["steps"] == 100 and final["normalized_score"] is not None


def test_resume_restores_the_full_physics_state():
    """A mid-episode resume continues exactly as an uninterrupted episode; qpos/qvel alone would not
    (MuJoCo's solver warm start is part of the state), which shows this check can fail."""
    import gymnasium as gym

    from qdot.behaviour.train import _integration_state, _set_integration_state

    actions = np.random.default_rng(0).uniform(-1, 1, (300, 6))

    def rollout(resume_at=None, full=True):
        env = gym.make("Walker2d-v5", terminate_when_unhealthy=False)
        env.reset(seed=0)
        out = []
        for t, a in enumerate(actions):
            if t == resume_at:
                u = env.unwrapped
                qpos, qvel, state = u.data.qpos.copy(), u.data.qvel.copy(), _integration_state(u)
                env = gym.make("Walker2d-v5", terminate_when_unhealthy=False)
                env.reset(seed=0)
                env.unwrapped.set_state(qpos, qvel)
                if full:
                    _set_integration_state(env.unwrapped, state)
            out.append(env.step(a)[0])
        return np.array(out)

    uninterrupted = rollout()
    np.testing.assert_array_equal(rollout(resume_at=200), uninterrupted)
    assert np.abs(rollout(resume_at=200, full=False) - uninterrupted).max() > 0



def _criterion_picks_on_its_own_returns(ship, run, tmp_path):
    """``--criterion``: with measured returns where the deterministic returns favour step 200 and the
    stochastic ones step 400 (expert 300, so the target is 100), each criterion picks its own step."""
    returns = [300.0, 290.0,  # the expert, deterministic then stochastic
               100.0, 10.0,   # step 200: on target deterministically
               10.0, 100.0]   # step 400: on target stochastically
    orig, picked = ship.policy_returns, {}
    for criterion in ("deterministic", "stochastic"):
        seq = iter(returns)
        ship.policy_returns = lambda *a, **k: np.array([next(seq)])
        try:
            meta = ship.ship(run, "Hopper-v5", root=tmp_path / criterion, episodes=1, medium_criterion=criterion)
        finally:
            ship.policy_returns = orig
        assert [c["step"] for c in meta["medium_candidates"]] == [200, 400]
        picked[criterion] = (meta["medium_step"], meta["medium_criterion"])
    assert picked == {"deterministic": (200, "deterministic"), "stochastic": (400, "stochastic")}
