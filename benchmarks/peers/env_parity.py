"""Do two Python environments simulate the same locomotion tasks? Prints one JSON line: Gymnasium's
version and, per environment, the steps, the return and a SHA-256 of every observation and reward over
three episodes of seeded random actions (reset seeds 0, 1, 2; actions from NumPy's default_rng(0)).

Run it with qdot's Python and with the peer's (``.venv-d3rlpy``, whose d3rlpy pins another Gymnasium),
and compare the two lines: equal digests mean the peer's evaluations are on the same dynamics, rewards
and time limits as qdot's.

    .venv/bin/python benchmarks/peers/env_parity.py
    .venv-d3rlpy/bin/python benchmarks/peers/env_parity.py
"""

import hashlib
import json
import sys

import gymnasium as gym
import numpy as np

ENVS = ("Hopper-v5", "Walker2d-v5", "HalfCheetah-v5")


def digest(env_id: str, episodes: int = 3) -> dict:
    env = gym.make(env_id)
    rng = np.random.default_rng(0)
    h, total, steps = hashlib.sha256(), 0.0, 0
    for ep in range(episodes):
        obs, _ = env.reset(seed=ep)
        h.update(np.asarray(obs, np.float64).tobytes())
        end = False
        while not end:
            obs, r, term, trunc, _ = env.step(rng.uniform(-1.0, 1.0, env.action_space.shape))
            h.update(np.asarray(obs, np.float64).tobytes())
            h.update(np.float64(r).tobytes())
            total, steps, end = total + float(r), steps + 1, term or trunc
    env.close()
    return {"steps": steps, "return": round(total, 9), "sha256": h.hexdigest(),
            "max_episode_steps": env.spec.max_episode_steps}


def main(argv=None) -> None:
    envs = (argv if argv is not None else sys.argv[1:]) or ENVS
    print(json.dumps({"gymnasium": gym.__version__, "envs": {e: digest(e) for e in envs}}))


if __name__ == "__main__":
    main()
