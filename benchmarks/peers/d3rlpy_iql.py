"""Peer measurement: d3rlpy's IQL (PyTorch) on synthetic data, run in its own virtual environment.

    .venv-d3rlpy/bin/python benchmarks/peers/d3rlpy_iql.py --obs 11 --act 3 --batch 256 --steps 3000

Prints one JSON line with the updates per second of ``IQL.fit`` (its own sampling included), after a
warm-up fit, with the same network sizes as qdot's IQL (2 x 256) and the same batch size.
"""

import argparse
import json
import time

import d3rlpy
import numpy as np
import torch


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--obs", type=int, default=11)
    p.add_argument("--act", type=int, default=3)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--n-data", type=int, default=100_000)
    a = p.parse_args()
    rng = np.random.default_rng(0)
    n = a.n_data
    terminals = np.zeros(n)
    timeouts = np.zeros(n)
    timeouts[999::1000] = 1.0
    dataset = d3rlpy.dataset.MDPDataset(
        observations=rng.normal(size=(n, a.obs)).astype(np.float32),
        actions=rng.uniform(-1, 1, (n, a.act)).astype(np.float32),
        rewards=rng.normal(size=n).astype(np.float32), terminals=terminals, timeouts=timeouts)
    enc = d3rlpy.models.encoders.VectorEncoderFactory(hidden_units=[256, 256])
    iql = d3rlpy.algos.IQLConfig(batch_size=a.batch, actor_encoder_factory=enc, critic_encoder_factory=enc,
                                 value_encoder_factory=enc).create(device="cpu:0")
    kw = dict(show_progress=False, logger_adapter=d3rlpy.logging.NoopAdapterFactory())
    iql.fit(dataset, n_steps=200, n_steps_per_epoch=200, **kw)
    t0 = time.perf_counter()
    iql.fit(dataset, n_steps=a.steps, n_steps_per_epoch=a.steps, **kw)
    dt = time.perf_counter() - t0
    print(json.dumps({"updates_per_s": a.steps / dt, "torch": torch.__version__, "d3rlpy": d3rlpy.__version__,
                      "threads": torch.get_num_threads(), "batch": a.batch}))


if __name__ == "__main__":
    main()
