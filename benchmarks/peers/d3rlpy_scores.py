"""Reference scores: d3rlpy's TD3+BC or IQL (PyTorch) on one of qdot's D4RL-layout HDF5 files,
evaluated in the same Gymnasium MuJoCo environment, so that qdot's columns can be checked against an
independent implementation on the same data at the same budget.

    .venv-d3rlpy/bin/python benchmarks/peers/d3rlpy_scores.py --algo iql \\
        --dataset ~/.qdot/data/generated/walker2d-medium-expert-v5.hdf5 --steps 100000 --seed 0 \\
        --out results/table1/reference/iql-d3rlpy/walker2d-medium-expert-v5-s0.jsonl

Hyperparameters are d3rlpy's reproductions of the papers':
- ``td3bc``: batch 256, learning rates 3e-4, alpha 2.5, target smoothing 0.2 clipped at 0.5, actor
  every 2 steps, tau 0.005, 2 x 256 networks, observations standardised with the dataset's
  statistics.
- ``iql`` (the IQL paper's locomotion settings): batch 256, learning rates 3e-4, the actor's
  cosine-decayed to 0 over ``--steps``, expectile 0.7, inverse temperature 3.0, weights clipped at
  100, tau 0.005, 2 x 256 networks, rewards scaled by 1000 / (max return - min return) over the
  dataset's episodes, observations as they are.

Episodes end at ``terminals`` or ``timeouts``, as d3rlpy reads D4RL. Every ``--eval-interval``
steps the greedy policy plays ``--episodes`` episodes (seeds 0, 1, ...); one JSON line per
evaluation gives the step, the mean return and the score normalised with the file's
``ref_min_score`` / ``ref_max_score`` (100 * (R - min) / (max - min)), as qdot reports it.
"""

import argparse
import json
import time
from pathlib import Path

import d3rlpy
import gymnasium as gym
import h5py
import numpy as np
import torch


def make_algo(name: str, steps: int):
    if name == "td3bc":
        return d3rlpy.algos.TD3PlusBCConfig(
            batch_size=256, actor_learning_rate=3e-4, critic_learning_rate=3e-4, alpha=2.5,
            target_smoothing_sigma=0.2, target_smoothing_clip=0.5, update_actor_interval=2, tau=0.005,
            observation_scaler=d3rlpy.preprocessing.StandardObservationScaler()).create(device="cpu:0")
    cosine = d3rlpy.optimizers.AdamFactory(
        lr_scheduler_factory=d3rlpy.optimizers.CosineAnnealingLRFactory(T_max=steps))
    return d3rlpy.algos.IQLConfig(
        batch_size=256, actor_learning_rate=3e-4, critic_learning_rate=3e-4, actor_optim_factory=cosine,
        expectile=0.7, weight_temp=3.0, max_weight=100.0, tau=0.005,
        reward_scaler=d3rlpy.preprocessing.ReturnBasedRewardScaler(multiplier=1000.0)).create(device="cpu:0")


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--algo", choices=("td3bc", "iql"), required=True)
    p.add_argument("--dataset", type=Path, required=True)
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--eval-interval", type=int, default=5_000)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    d3rlpy.seed(a.seed)
    with h5py.File(a.dataset.expanduser(), "r") as f:
        env_id = str(f.attrs["env_id"])
        lo, hi = float(f.attrs["ref_min_score"]), float(f.attrs["ref_max_score"])
        dataset = d3rlpy.dataset.MDPDataset(
            observations=f["observations"][:].astype(np.float32),
            actions=f["actions"][:].astype(np.float32),
            rewards=f["rewards"][:].astype(np.float32),
            terminals=f["terminals"][:].astype(np.float32),
            timeouts=f["timeouts"][:].astype(np.float32))
    algo = make_algo(a.algo, a.steps)
    env = gym.make(env_id)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    kw = dict(show_progress=False, logger_adapter=d3rlpy.logging.NoopAdapterFactory())
    with a.out.open("w") as out:
        out.write(json.dumps({"algo": a.algo, "dataset": str(a.dataset.name), "env_id": env_id, "seed": a.seed,
                              "steps": a.steps, "d3rlpy": d3rlpy.__version__, "torch": torch.__version__,
                              "gymnasium": gym.__version__}) + "\n")
        done = 0
        for _ in algo.fitter(dataset, n_steps=a.steps, n_steps_per_epoch=a.eval_interval, **kw):
            t0 = time.perf_counter()
            done += a.eval_interval
            returns = []
            for ep in range(a.episodes):
                obs, _ = env.reset(seed=ep)
                total, end = 0.0, False
                while not end:
                    act = algo.predict(np.asarray(obs, np.float32)[None])[0]
                    obs, r, term, trunc, _ = env.step(act)
                    total += float(r)
                    end = term or trunc
                returns.append(total)
            ret = float(np.mean(returns))
            out.write(json.dumps({"step": done, "return": ret, "normalized": 100 * (ret - lo) / (hi - lo),
                                  "eval_s": time.perf_counter() - t0}) + "\n")
            out.flush()


if __name__ == "__main__":
    main()
