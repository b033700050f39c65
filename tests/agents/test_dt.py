"""Decision Transformer: the masked action loss against NumPy, causal attention, the window sampler
on a dataset whose windows are written out by hand, the warm-up, the loss falling on a fixed batch,
the evaluation context kept across the steps of a lockstep rollout, and (slow) ``qdot train --algo
dt`` end to end with re-evaluation, the export refusal and an interrupted run resumed bit for bit."""

import dataclasses
import json
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import write_d4rl
from qdot import agents, envs
from qdot.agents import dt
from qdot.data.transitions import Transitions
from qdot.data.windows import build_windows
from qdot.envs import rollout
from qdot.errors import ConfigError
from qdot.training import loop

pytestmark = pytest.mark.fast

OBS, ACT, K = 11, 3, 5
ALGO = agents.get("dt")


def small(**kw):
    base = dict(embed_dim=32, n_layers=2, n_heads=2, context_len=K, target_return=100.0)
    return dataclasses.replace(dt.DTConfig(), **{**base, **kw})


def make(seed=0, **kw):
    return dt.create(small(**kw), OBS, ACT, seed, 100)


#: The one configuration whose update the fast tests compile (compiling a transformer's gradient is
#: the slow part): one block, no dropout (so the loss is a function of the batch), no warm-up.
TRAINED = dict(n_layers=1, dropout_rate=0.0, warmup_steps=0, learning_rate=1e-3)
update = jax.jit(dt.update)


@pytest.fixture(scope="module")
def fresh():
    """One agent of that configuration (jit's cache holds its optimiser objects, so every test that
    updates starts from this one rather than a new ``create``)."""
    return make(**TRAINED)


def window_batch(seed=0, b=4, pad=(0, 2, 4, 1)):
    """B windows of K steps, window i left-padded with pad[i] steps."""
    rng = np.random.default_rng(seed)
    mask = np.ones((b, K), np.float32)
    for i, p in enumerate(pad[:b]):
        mask[i, :p] = 0.0
    return {"observations": jnp.asarray(rng.normal(size=(b, K, OBS)), jnp.float32),
            "actions": jnp.asarray(rng.uniform(-0.9, 0.9, (b, K, ACT)), jnp.float32),
            "returns_to_go": jnp.asarray(rng.uniform(0, 3000, (b, K)), jnp.float32),
            "timesteps": jnp.asarray(rng.integers(0, 900, (b, K)), jnp.int32),
            "mask": jnp.asarray(mask)}


def test_masked_action_loss_is_the_mean_over_real_steps():
    rng = np.random.default_rng(1)
    pred, act = rng.normal(size=(3, 4, 2)), rng.normal(size=(3, 4, 2))
    mask = np.array([[0, 0, 1, 1], [1, 1, 1, 1], [0, 0, 0, 1]], np.float32)
    act[mask == 0] = 1e6  # padded targets must not count
    real = mask.reshape(-1) > 0
    expect = np.mean((pred.reshape(-1, 2)[real] - act.reshape(-1, 2)[real]) ** 2)  # DT: mean over a_hat[mask > 0]
    got = float(dt.masked_action_loss(jnp.asarray(pred, jnp.float32), jnp.asarray(act, jnp.float32), jnp.asarray(mask)))
    np.testing.assert_allclose(got, expect, rtol=1e-6)


def test_update_reports_the_masked_loss_of_the_models_predictions(fresh):
    """Without dropout, update's loss is the NumPy masked MSE of the model's own predictions, and
    padded steps (huge target actions, arbitrary inputs) change neither it nor any real prediction."""
    agent = fresh
    batch = window_batch()
    predict = jax.jit(lambda b: dt.predict(agent, agent.model.params, b))
    pred = np.asarray(predict(batch))
    m = np.asarray(batch["mask"]) > 0
    expect = np.mean((pred[m] - np.asarray(batch["actions"])[m]) ** 2)
    poisoned = dict(batch)
    pad = ~m
    for key, big in (("actions", 1e4), ("observations", 1e3), ("returns_to_go", 1e7)):
        x = np.array(batch[key])
        x[pad] = big
        poisoned[key] = jnp.asarray(x)
    ts = np.array(batch["timesteps"]); ts[pad] = 999
    poisoned["timesteps"] = jnp.asarray(ts)
    _, metrics = update(agent, poisoned)
    np.testing.assert_allclose(float(metrics["actor_loss"]), expect, rtol=1e-5)
    pred2 = np.asarray(predict(poisoned))
    np.testing.assert_allclose(pred2[m], pred[m], rtol=1e-5, atol=1e-6)


def _preds(agent, batch):
    return np.asarray(dt.predict(agent, agent.model.params, batch))


def _changed(batch, key, step, value):
    x = np.array(batch[key])
    x[:, step] = value
    return {**batch, key: jnp.asarray(x)}


def test_attention_is_causal_over_return_state_action_tokens():
    """The action at step t is predicted from the s_t token: a later state or action (and a_t itself,
    whose token follows s_t) leaves it exactly as it was; an earlier state, or R_t, changes it."""
    agent = make()
    batch = window_batch(pad=(0, 0, 0, 0))
    base = _preds(agent, batch)
    t = 2
    later_state = _preds(agent, _changed(batch, "observations", t + 1, 5.0))
    np.testing.assert_array_equal(later_state[:, :t + 1], base[:, :t + 1])
    assert np.abs(later_state[:, t + 1:] - base[:, t + 1:]).max() > 1e-4
    own_action = _preds(agent, _changed(batch, "actions", t, -0.7))
    np.testing.assert_array_equal(own_action[:, :t + 1], base[:, :t + 1])
    assert np.abs(own_action[:, t + 1:] - base[:, t + 1:]).max() > 1e-4
    earlier_state = _preds(agent, _changed(batch, "observations", 1, 5.0))
    np.testing.assert_array_equal(earlier_state[:, :1], base[:, :1])
    assert np.abs(earlier_state[:, 1:] - base[:, 1:]).max(axis=(0, 2)).min() > 1e-5
    same_step_return = _preds(agent, _changed(batch, "returns_to_go", t, 0.0))
    np.testing.assert_array_equal(same_step_return[:, :t], base[:, :t])
    assert np.abs(same_step_return[:, t] - base[:, t]).max() > 1e-4


# Two episodes: rows 0-3 (rewards 1, 2, 3, 4) and rows 4-6 (rewards 10, 20, 30).
REWARDS = np.array([1, 2, 3, 4, 10, 20, 30], np.float32)
RTG = [10, 9, 7, 4, 60, 50, 30]
TIMESTEPS = [0, 1, 2, 3, 0, 1, 2]
#: The window of 3 steps starting at each row, written out: rows (-1: padding), left-padded.
WINDOWS = {0: [0, 1, 2], 1: [1, 2, 3], 2: [-1, 2, 3], 3: [-1, -1, 3],
           4: [4, 5, 6], 5: [-1, 5, 6], 6: [-1, -1, 6]}


def two_episodes():
    n = len(REWARDS)
    obs = np.zeros((n, OBS), np.float32)
    obs[:, 0] = np.arange(n) + 1  # row r is recognisable as r + 1 (0: padding)
    return Transitions(observations=obs, actions=np.tile((np.arange(n) / 10)[:, None], (1, ACT)).astype(np.float32),
                       rewards=REWARDS * 0.5, masks=np.ones(n, np.float32), next_observations=obs.copy(),
                       dones_float=np.array([0, 0, 0, 1, 0, 0, 1], np.float32))


def test_windows_hold_returns_to_go_timesteps_and_trajectory_ends():
    w = build_windows(two_episodes(), REWARDS)
    np.testing.assert_array_equal(w.returns_to_go, RTG)
    np.testing.assert_array_equal(w.timesteps, TIMESTEPS)
    np.testing.assert_array_equal(w.trajectory_end, [4, 4, 4, 4, 7, 7, 7])
    with pytest.raises(Exception, match="rewards"):
        build_windows(two_episodes(), REWARDS[:-1])


def test_window_sampler_draws_every_start_uniformly_and_never_crosses_an_episode():
    t = two_episodes()
    data = loop.device_data(ALGO, t, REWARDS)
    got = jax.jit(lambda k: loop.sample_windows(data, k, 700, 3))(jax.random.PRNGKey(0))
    got = {k: np.asarray(v) for k, v in got.items()}
    starts = []
    for i in range(700):
        rows = got["observations"][i, :, 0].astype(int) - 1
        first = int(rows[rows >= 0][0])
        starts.append(first)
        expect = np.array(WINDOWS[first])
        real = expect >= 0
        np.testing.assert_array_equal(rows, np.where(real, expect, -1))
        np.testing.assert_array_equal(got["mask"][i], real.astype(np.float32))
        np.testing.assert_array_equal(got["returns_to_go"][i], np.where(real, np.take(RTG, expect), 0))
        np.testing.assert_array_equal(got["timesteps"][i], np.where(real, np.take(TIMESTEPS, expect), 0))
        np.testing.assert_allclose(got["actions"][i, :, 0], np.where(real, expect / 10, 0), rtol=1e-6)
        assert np.all(got["actions"][i][~real] == 0) and np.all(got["observations"][i][~real] == 0)
    counts = np.bincount(starts, minlength=7)
    assert counts.min() >= 70 and counts.max() <= 130, counts  # 100 expected per row


def test_warmup_is_dts_lambda_schedule():
    sched = dt.warmup_schedule(1e-4, 10)
    for k in range(14):
        np.testing.assert_allclose(float(sched(jnp.int32(k))), 1e-4 * min((k + 1) / 10, 1), rtol=1e-6)
    assert dt.warmup_schedule(3e-4, 0) == 3e-4


def test_loss_falls_on_a_fixed_batch(fresh):
    agent = fresh
    batch = window_batch(3)
    losses = []
    for _ in range(150):
        agent, metrics = update(agent, batch)
        losses.append(float(metrics["actor_loss"]))
    assert losses[-1] < 0.2 * losses[0], (losses[0], losses[-1])


class _CountingEnv:
    """A fake environment: observation (t, seed, 0, ...), reward t + 1 + seed, ends after 3 + seed % 3 steps."""

    def __init__(self):
        self.t, self.seed, self.actions = 0, 0, []

    def _obs(self):
        o = np.zeros(OBS)
        o[0], o[1] = self.t, self.seed % 7
        return o

    def reset(self, seed=None):
        self.t, self.seed, self.actions = 0, seed, []
        return self._obs(), {}

    def step(self, action):
        self.actions.append(np.array(action))
        reward = float(self.t + 1 + self.seed % 7)
        self.t += 1
        return self._obs(), reward, self.t >= 3 + self.seed % 3, False, {}

    def close(self):
        pass


@pytest.fixture
def fake_envs(monkeypatch):
    made = []

    def make_env(env_id, **kw):
        made.append(_CountingEnv())
        return made[-1]

    monkeypatch.setattr(envs, "make_env", make_env)
    return made


def test_lockstep_gives_a_stateful_policy_its_state_and_the_previous_rewards(fake_envs):
    seen = []

    class Recorder(rollout.StatefulPolicy):
        def init(self, n):
            return {"calls": 0}

        def step(self, state, obs, rewards):
            seen.append((state["calls"], obs[:, 0].copy(), rewards.copy()))
            return {"calls": state["calls"] + 1}, np.zeros((len(obs), ACT))

    returns = rollout.lockstep_episodes(Recorder(), "Fake-v0", [0, 2])  # 3 and 5 steps
    np.testing.assert_array_equal(returns, [1 + 2 + 3, 3 + 4 + 5 + 6 + 7])
    assert [c for c, _, _ in seen] == [0, 1, 2, 3, 4]
    np.testing.assert_array_equal(seen[0][1], [0, 0])
    np.testing.assert_array_equal(seen[2][1], [2, 2])
    np.testing.assert_array_equal(seen[0][2], [0, 0])  # no reward before the first step
    np.testing.assert_array_equal(seen[1][2], [1, 3])
    np.testing.assert_array_equal(seen[3][2], [3, 5])  # episode 0's last reward
    np.testing.assert_array_equal(seen[4][2], [0, 6])  # episode 0 has ended
    # the memoryless path is what it was
    assert list(rollout.lockstep_episodes(lambda o: np.zeros((len(o), ACT)), "Fake-v0", [0, 2])) == [6, 25]


def test_evaluation_keeps_each_episodes_context(fake_envs):
    """The actions DT takes in a lockstep rollout equal the model's predictions on contexts rebuilt
    here by hand: the last K steps (left-padded), returns-to-go = (target - rewards so far) / scale,
    timesteps from 0, and the actions it took; K = 2 < the episodes' lengths, so the window slides."""
    k = 2
    agent = make(context_len=k, target_return=50.0, return_scale=10.0, n_layers=1)
    agent = agent.replace(obs_mean=jnp.full(OBS, 0.5), obs_std=jnp.full(OBS, 2.0))  # normalised in both
    group = loop.SeedGroup(ALGO, "unroll", 1)
    seeds = [0, 2]  # 3 and 5 steps
    rollout.lockstep_episodes(group.context_policy([agent], len(seeds)), "Fake-v0", seeds)
    predict = jax.jit(lambda batch: dt.predict(agent, agent.model.params, batch))
    for env in fake_envs:
        obs_seq, rew_seq, taken = [], [], np.array(env.actions)
        for t in range(len(taken)):
            obs_seq.append(np.r_[t, env.seed % 7, np.zeros(OBS - 2)])
            rew_seq.append(t + 1 + env.seed % 7)
        for t in range(len(taken)):
            lo = max(0, t - k + 1)
            n_real, pad = t + 1 - lo, k - (t + 1 - lo)
            rtg = [(50.0 - sum(rew_seq[:i])) / 10.0 for i in range(lo, t + 1)]
            acts = [taken[i] for i in range(lo, t)] + [np.zeros(ACT)]
            batch = {"observations": np.r_[np.zeros((pad, OBS)), np.array(obs_seq[lo:t + 1])][None],
                     "actions": np.r_[np.zeros((pad, ACT)), np.array(acts)][None],
                     "returns_to_go": np.r_[np.zeros(pad), np.array(rtg) * 10.0][None],  # predict divides by the scale
                     "timesteps": np.r_[np.zeros(pad), np.arange(lo, t + 1)][None].astype(np.int32),
                     "mask": np.r_[np.zeros(pad), np.ones(n_real)][None]}
            batch = {key: jnp.asarray(v, jnp.int32 if key == "timesteps" else jnp.float32) for key, v in batch.items()}
            expect = np.asarray(predict(batch))[0, -1]
            np.testing.assert_allclose(taken[t], expect, rtol=1e-4, atol=1e-5, err_msg=f"seed {env.seed}, step {t}")
    assert not np.allclose(fake_envs[0].actions[0], fake_envs[0].actions[1])


def test_target_return_is_dts_per_environment_else_the_datasets_best():
    t = two_episodes()

    def ds(env_id):
        return types.SimpleNamespace(env_id=env_id, raw_rewards=REWARDS, transitions=t)

    for env_id, target in (("Hopper-v5", 3600), ("HalfCheetah-v4", 6000), ("Walker2d-v5", 5000), ("Ant-v5", 60)):
        assert dt.resolve_data(dt.DTConfig(), ds(env_id)).target_return == target
    assert dt.resolve_data(dt.DTConfig(target_return=7.0), ds("Hopper-v5")).target_return == 7.0


def test_options_presets_and_batch_size_default(data_dir):
    from qdot.cli import parse_train

    run, agent, _ = parse_train(["--algo", "dt"])
    assert agent == dt.DTConfig()
    assert (agent.context_len, agent.n_layers, agent.n_heads, agent.embed_dim, agent.dropout_rate,
            agent.learning_rate, agent.weight_decay, agent.warmup_steps, agent.grad_clip,
            agent.return_scale, agent.max_timestep, agent.action_tanh) == (
        20, 3, 1, 128, 0.1, 1e-4, 1e-4, 10_000, 0.25, 1000.0, 1000, True)
    assert run.resolved("locomotion").batch_size == 64
    run, _, _ = parse_train(["--algo", "iql"])
    assert run.resolved("locomotion").batch_size == 256
    run, _, _ = parse_train(["--algo", "dt", "--batch-size", "32"])
    assert run.resolved("locomotion").batch_size == 32
    with pytest.raises(ConfigError, match="--embed-dim 30: expected a multiple of --n-heads 4"):
        parse_train(["--algo", "dt", "--embed-dim", "30", "--n-heads", "4"])
    with pytest.raises(ConfigError, match="--context-len 0"):
        parse_train(["--algo", "dt", "--context-len", "0"])


def test_save_load_round_trip(tmp_path, fresh):
    from qdot.training import checkpoint

    agent, _ = update(fresh, window_batch())
    checkpoint.save(tmp_path, {"agent": agent, "key": jax.random.PRNGKey(3), "step": np.int64(1)})
    loaded = checkpoint.load(tmp_path, {"agent": make(seed=9, **TRAINED), "key": jax.random.PRNGKey(0), "step": np.int64(0)})
    for x, y in zip(jax.tree_util.tree_leaves(agent), jax.tree_util.tree_leaves(loaded["agent"])):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


TRAIN = ["--algo", "dt", "--steps", "100", "--eval-interval", "50", "--steps-per-call", "50", "--eval-episodes", "2",
         "--embed-dim", "32", "--n-layers", "1", "--context-len", "5", "--no-progress"]


@pytest.mark.slow
def test_train_eval_export_and_resume_end_to_end(tmp_path, data_dir, capsys, monkeypatch):
    import qdot
    from qdot.cli import main
    from qdot.training import checkpoint

    data = tmp_path / "hopper.hdf5"
    write_d4rl(data, n=400, attrs={"env_id": "Hopper-v5"})
    full = tmp_path / "full"
    main(["train", "--dataset", str(data), "--workdir", str(full), *TRAIN])
    assert "dt on" in capsys.readouterr().out
    cfg = json.loads((full / "config.json").read_text())
    assert cfg["agent"]["target_return"] == 3600.0 and cfg["run"]["batch_size"] == 64
    evals = [json.loads(x) for x in (full / "evaluations.jsonl").read_text().splitlines()]
    assert [e["step"] for e in evals] == [50, 100] and all(len(e["returns"]) == 2 for e in evals)
    metrics = [json.loads(x) for x in (full / "metrics.jsonl").read_text().splitlines()]
    assert all(np.isfinite(m["actor_loss"]) for m in metrics)

    # re-evaluation keeps the contexts as training's evaluation did: the same returns
    main(["eval", str(full), "--episodes", "2"])
    assert json.loads(capsys.readouterr().out.splitlines()[0])["returns"] == pytest.approx(evals[-1]["returns"])
    assert qdot.load_run(full).act(np.zeros((2, 11), np.float32)).shape == (2, 3)

    with pytest.raises(SystemExit) as exc:
        main(["export", str(full), "--format", "npz"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1 and "does not support dt runs" in err[0]

    # interrupted after its first checkpoint, then resumed: the uninterrupted run, bit for bit
    killed = tmp_path / "killed"
    save = checkpoint.save

    def save_then_stop(*a, **kw):
        save(*a, **kw)
        raise KeyboardInterrupt

    monkeypatch.setattr(checkpoint, "save", save_then_stop)
    with pytest.raises(SystemExit) as exc:
        main(["train", "--dataset", str(data), "--workdir", str(killed), *TRAIN])
    assert exc.value.code == 130 and not (killed / "final.json").exists()
    monkeypatch.setattr(checkpoint, "save", save)
    main(["train", "--resume", str(killed)])
    a, b = qdot.load_run(full), qdot.load_run(killed)
    assert a.step == b.step == 100
    for x, y in zip(jax.tree_util.tree_leaves(a.agent), jax.tree_util.tree_leaves(b.agent)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert a.evaluations == b.evaluations


@pytest.mark.slow
@pytest.mark.parametrize("source", ["minari", "generated"])
def test_cli_trains_dt_on_a_minari_and_a_generated_dataset_and_evaluates_in_mujoco(tmp_path, data_dir, capsys,
                                                                                   source):
    """The other two data sources (the D4RL-layout file is the end-to-end test above): a Minari
    dataset written by ``minari`` itself and a dataset qdot generates, 400 transitions each like the
    file above, so that their runs reuse its compiled update. The windows follow each source's
    episodes: every evaluation is two MuJoCo episodes and the config records the source."""
    from conftest import write_minari
    from qdot.behaviour.make import make_dataset
    from qdot.cli import main

    if source == "minari":
        dataset = tmp_path / "hopper-dt"
        write_minari(dataset, episodes=(50,) * 8)
    else:
        dataset = make_dataset("hopper-random-v5", tmp_path / "data", seed=0, size=400)
    run = tmp_path / "run"
    main(["train", "--dataset", str(dataset), "--workdir", str(run), *TRAIN])
    assert "dt on" in capsys.readouterr().out
    final = json.loads((run / "final.json").read_text())
    assert final["algo"] == "dt" and final["steps"] == 100 and final["env_id"] == "Hopper-v5"
    assert final["dataset"] == str(dataset) and np.isfinite(final["return"])
    assert final["normalized_score"] is not None
    evals = [json.loads(x) for x in (run / "evaluations.jsonl").read_text().splitlines()]
    assert [e["step"] for e in evals] == [50, 100] and all(len(e["returns"]) == 2 for e in evals)
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["agent"]["target_return"] == 3600.0 and cfg["agent"]["context_len"] == 5
