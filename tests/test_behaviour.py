"""Behaviour-policy training (SAC): a killed run resumes bit-identically, also from the shipped
files alone (buffer rebuilt by re-simulating the recorded actions)."""

import shutil

import numpy as np

from qdot.data.behaviour import BehaviourConfig, replay_actions, train_behaviour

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
