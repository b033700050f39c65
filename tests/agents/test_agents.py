"""One harness for every algorithm: update, act, save/load, and the same seed giving the same result."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flax.training.train_state import TrainState

from qdot import agents
from qdot.training import checkpoint, loop

pytestmark = pytest.mark.fast

OBS, ACT, B = 11, 3, 64
SMALL = dict(hidden_dims=(64, 64))
VARIANTS = {
    "iql": ("iql", {}),
    "advw": ("advw", dict(disc_hidden_dims=(64, 64), warmup_steps=1)),
    "bc": ("bc", {}),
    "pbc": ("pbc", {}),
    "td3bc": ("td3bc", {}),
    "qdot-icnn": ("qdot", dict(psi="icnn", psi_hidden_dims=(64, 64))),
    "qdot-picnn": ("qdot", dict(psi="picnn", psi_hidden_dims=(64, 64))),
    # the bf16 speed option (qdot.networks.precision) must pass the same harness
    "iql-bf16": ("iql", dict(matmul_dtype="bfloat16")),
    "qdot-icnn-bf16": ("qdot", dict(psi="icnn", psi_hidden_dims=(64, 64), matmul_dtype="bfloat16")),
}


def make(variant, seed=0, total_steps=100, obs_dim=OBS, act_dim=ACT):
    name, extra = VARIANTS[variant]
    algo = agents.get(name)
    cfg = dataclasses.replace(algo.config_cls(), **SMALL, **extra)
    return algo, algo.create(cfg, obs_dim, act_dim, seed, total_steps)


def batch(seed=0, obs_dim=OBS, act_dim=ACT):
    rng = np.random.default_rng(seed)
    return {"observations": jnp.asarray(rng.normal(size=(B, obs_dim)), jnp.float32),
            "actions": jnp.asarray(rng.uniform(-0.99, 0.99, (B, act_dim)), jnp.float32),
            "rewards": jnp.asarray(rng.normal(size=B), jnp.float32),
            "masks": jnp.asarray(rng.integers(0, 2, B), jnp.float32),
            "next_observations": jnp.asarray(rng.normal(size=(B, obs_dim)), jnp.float32)}


def leaves(tree):
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]


def same(a, b):
    la, lb = leaves(a), leaves(b)
    return len(la) == len(lb) and all(np.array_equal(x, y) for x, y in zip(la, lb))


def train_states(agent):
    return {f: getattr(agent, f) for f in agent.__dataclass_fields__ if isinstance(getattr(agent, f), TrainState)}


@pytest.mark.parametrize("variant", VARIANTS)
def test_update_changes_every_network_and_reports_finite_metrics(variant):
    algo, agent = make(variant)
    new, metrics = loop.make_train_chunk(algo.update, 2, 32)(agent, batch(), jax.random.PRNGKey(0))[::2]
    for name, state in train_states(agent).items():
        assert not same(state.params, getattr(new, name).params), name
        assert int(getattr(new, name).step) >= 1, name
    assert all(np.isfinite(v) for v in jax.device_get(metrics).values()), metrics
    assert "actor_loss" in metrics
    if hasattr(agent, "psi"):
        assert {"psi_loss", "w2_sq", "transport_dist", "transport_outside_frac", "adv_mean"} <= set(metrics)


@pytest.mark.parametrize("variant", [v for v in VARIANTS if VARIANTS[v][0] in ("iql", "qdot", "advw")])
def test_target_critic_moves_by_the_polyak_rate(variant):
    algo, agent = make(variant)
    new, _ = jax.jit(algo.update)(agent, batch())
    rate = agent.config.target_update_rate
    expect = jax.tree_util.tree_map(lambda p, t: rate * p + (1 - rate) * t, new.critic.params,
                                    agent.target_critic_params)
    for x, y in zip(leaves(expect), leaves(new.target_critic_params)):
        np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("variant", VARIANTS)
def test_act_is_deterministic_and_in_the_box(variant):
    algo, agent = make(variant)
    obs = batch()["observations"]
    a1, a2 = algo.act(agent, obs), algo.act(agent, obs)
    assert a1.shape == (B, ACT)
    np.testing.assert_array_equal(a1, a2)
    assert float(jnp.max(jnp.abs(a1))) <= 1.0


@pytest.mark.parametrize("variant", VARIANTS)
def test_save_load_round_trip(variant, tmp_path):
    algo, agent = make(variant)
    agent, _ = jax.jit(algo.update)(agent, batch(1))
    state = {"agent": agent, "key": jax.random.PRNGKey(7), "step": np.int64(1)}
    checkpoint.save(tmp_path, state)
    _, fresh = make(variant, seed=123)
    loaded = checkpoint.load(tmp_path, {"agent": fresh, "key": jax.random.PRNGKey(0), "step": np.int64(0)})
    assert same(loaded["agent"], agent) and int(loaded["step"]) == 1
    np.testing.assert_array_equal(loaded["key"], jax.random.PRNGKey(7))
    # the loaded agent acts and learns exactly as the saved one
    obs = batch(2)["observations"]
    np.testing.assert_array_equal(algo.act(loaded["agent"], obs), algo.act(agent, obs))
    up = jax.jit(algo.update)
    assert same(up(loaded["agent"], batch(3))[0], up(agent, batch(3))[0])


@pytest.mark.parametrize("variant", VARIANTS)
def test_same_seed_same_result(variant):
    algo, _ = make(variant)
    data = batch(4)
    runs = []
    for seed in (0, 0, 1):
        _, agent = make(variant, seed=seed)
        chunk = loop.make_train_chunk(algo.update, 5, 16)
        agent, _, _ = chunk(agent, data, jax.random.PRNGKey(seed))
        runs.append(agent)
    assert same(runs[0], runs[1])
    assert not same(runs[0], runs[2])


def test_qdot_alpha_controls_the_transport():
    """Large alpha keeps T at the identity (behaviour cloning); small alpha lets it move."""
    algo = agents.get("qdot")
    dist = {}
    for alpha in (1e4, 0.1):
        cfg = dataclasses.replace(algo.config_cls(), **SMALL, psi_hidden_dims=(64, 64), alpha=alpha)
        agent = algo.create(cfg, OBS, ACT, 0, 100)
        chunk = loop.make_train_chunk(algo.update, 50, B)
        agent, _, m = chunk(agent, batch(5), jax.random.PRNGKey(0))
        dist[alpha] = float(m["transport_dist"])
    assert dist[1e4] < 0.02
    assert dist[0.1] > 3 * dist[1e4]


#: (observation, action) sizes of the supported tasks: halfcheetah/walker2d, antmaze, kitchen. Their
#: first layers (17 to 68 inputs) are wide enough for bf16, unlike hopper's (11, 14).
TASK_SHAPES = [(17, 6), (29, 8), (59, 9)]


@pytest.mark.parametrize("variant,shape", [("iql-bf16", s) for s in TASK_SHAPES] + [("qdot-icnn-bf16", (17, 6))])
def test_bf16_update_matches_fp32_within_bf16_rounding_at_every_task_shape(variant, shape):
    """A compiled bf16 update executes at the tasks' shapes and computes what the fp32 update
    computes, within bf16 rounding (8 mantissa bits: relative 2^-8 per operand; the losses, values
    and advantages of the step agree to 3%, and the parameter changes point the same way).
    Regression: a transpose of a matrix with fewer than two column blocks was folded into its
    product, and XLA's CPU runtime refused the resulting bf16 product (UNIMPLEMENTED: DotThunk
    BF16 x BF16 = F32) on halfcheetah shapes."""
    algo, agent = make(variant, obs_dim=shape[0], act_dim=shape[1])
    _, agent32 = make(variant.replace("-bf16", ""), obs_dim=shape[0], act_dim=shape[1])
    data = batch(obs_dim=shape[0], act_dim=shape[1])
    assert same(agent.critic.params, agent32.critic.params)  # the same initialisation
    new, metrics = jax.jit(algo.update)(agent, data)
    new32, metrics32 = jax.jit(agents.get(VARIANTS[variant][0]).update)(agent32, data)
    assert all(np.isfinite(float(v)) for v in jax.tree_util.tree_leaves(metrics))
    for key in ("value_loss", "critic_loss", "actor_loss", "q", "v", "adv_mean"):
        np.testing.assert_allclose(float(metrics[key]), float(metrics32[key]), rtol=3e-2, atol=1e-3, err_msg=key)
    # the parameter steps agree in direction (Adam's first step is about lr * sign(grad))
    for name in ("critic", "value", "actor"):
        d16 = np.concatenate([np.ravel(n - o) for n, o in zip(leaves(getattr(new, name).params),
                                                              leaves(getattr(agent, name).params))])
        d32 = np.concatenate([np.ravel(n - o) for n, o in zip(leaves(getattr(new32, name).params),
                                                              leaves(getattr(agent32, name).params))])
        cos = float(d16 @ d32 / (np.linalg.norm(d16) * np.linalg.norm(d32)))
        assert cos > 0.9, (name, cos)


@pytest.mark.parametrize("variant", ["qdot-icnn", "qdot-picnn"])
def test_qdot_value_learning_is_exactly_iqls(variant):
    """Q-DOT's V, Q and target-Q updates never read psi or the policy (Algorithm 1, steps 1, 2 and 5),
    so from the same seed and batches its critics are bit-identical to IQL's, while its policy is
    not (it regresses on T(s, a) instead of a). The Table-1 runs show the same: Q-DOT and IQL on
    hopper-medium-v5, seed 0, log the same q and v to the last digit after 100k steps."""
    _, iql = make("iql")
    algo, qd = make(variant)
    iql_update, qd_update = jax.jit(agents.get("iql").update), jax.jit(algo.update)
    assert same(iql.critic.params, qd.critic.params) and same(iql.value.params, qd.value.params)
    for k in range(5):
        iql, _ = iql_update(iql, batch(k))
        qd, _ = qd_update(qd, batch(k))
    for name in ("critic", "value"):
        assert same(getattr(iql, name).params, getattr(qd, name).params), name
    assert same(iql.target_critic_params, qd.target_critic_params)
    assert not same(iql.actor.params, qd.actor.params)
