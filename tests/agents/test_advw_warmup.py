"""AdvW's warm-up scales with the run (BRAC: 20k of 1M steps = 2%) and takes effect: during it the
policy loss is alpha * W_1 only; after it, -Q is added."""

import json

import jax
import numpy as np
import pytest

from qdot.agents import advw
from qdot.cli import main
from qdot.behaviour.make import make_dataset

SMALL = dict(hidden_dims=(32, 32), disc_hidden_dims=(32, 32))


def _batch(seed=0, n=32):
    rng = np.random.default_rng(seed)
    return {"observations": rng.normal(size=(n, 11)).astype(np.float32),
            "actions": rng.uniform(-0.9, 0.9, (n, 3)).astype(np.float32),
            "rewards": rng.normal(size=n).astype(np.float32),
            "masks": np.ones(n, np.float32),
            "next_observations": rng.normal(size=(n, 11)).astype(np.float32)}


@pytest.mark.fast
@pytest.mark.parametrize("steps,expected", [(1_000_000, 20_000), (100_000, 2_000), (5_000, 100)])
def test_default_warmup_is_two_percent_of_the_run(steps, expected):
    assert advw.resolve_config(advw.AdvWConfig(), steps).warmup_steps == expected
    assert advw.resolve_config(advw.AdvWConfig(warmup_steps=7), steps).warmup_steps == 7
    assert advw.resolve_config(advw.AdvWConfig(warmup_fraction=0.1), steps).warmup_steps == steps // 10


@pytest.mark.fast
def test_policy_loss_adds_q_only_after_the_warmup():
    cfg = advw.AdvWConfig(**SMALL)
    agent = advw.create(cfg, 11, 3, 0, total_steps=100)  # warm-up: 2 steps
    assert agent.config.warmup_steps == 2
    update = jax.jit(advw.update)
    for step in range(4):
        agent, m = update(agent, _batch(step))
        w1_term = cfg.alpha * float(m["w1"])
        expected = w1_term if step < 2 else w1_term - float(m["q_pi"])
        np.testing.assert_allclose(float(m["actor_loss"]), expected, rtol=1e-5, atol=1e-6)


@pytest.mark.slow
def test_resolved_warmup_is_recorded_in_config_json(tmp_path):
    data = make_dataset("hopper-random-v5", tmp_path / "data", size=1200)
    run = tmp_path / "run"
    main(["train", "--algo", "advw", "--dataset", str(data), "--steps", "200", "--eval-interval", "200",
          "--eval-episodes", "1", "--steps-per-call", "100", "--workdir", str(run), "--no-progress",
          "--hidden-dims", "32", "32", "--disc-hidden-dims", "32", "32"])
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["agent"]["warmup_steps"] == 4  # 2% of 200
