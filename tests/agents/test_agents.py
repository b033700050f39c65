"""One harness for every algorithm: update, act, save/load, and the same seed giving the same result."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flax.training.train_state import TrainState

import numpy_nets as npn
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
    # the Lagrange variant has every CQL network (alpha' too); warm start for the first step only
    "cql": ("cql", dict(lagrange=True, warmup_steps=1, n_actions=4)),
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


# --- the metrics an update reports, computed here with numpy (tests/numpy_nets.py) from the networks
# before and after the step: (agent, new agent, batch) -> {metric: value}


def _np_batch(b):
    return {k: np.asarray(v, np.float64) for k, v in b.items()}


def _value_learning_metrics(agent, new, b):
    """IQL's V and Q steps (eqs. 5, 6): V on the target twin-Q minimum, Q by TD on the new V."""
    cfg, s, a = agent.config, b["observations"], b["actions"]
    tq = npn.double_critic(agent.target_critic_params, s, a).min(0)
    v = npn.value(agent.value.params, s)
    y = b["rewards"] + cfg.discount * b["masks"] * npn.value(new.value.params, b["next_observations"])
    qs = npn.double_critic(agent.critic.params, s, a)
    return {"value_loss": npn.expectile(tq - v, cfg.expectile), "v": v.mean(),
            "critic_loss": np.sum(np.mean((qs - y) ** 2, -1)), "q": qs.mean()}


def _awr_metrics(agent, targets, adv, s):
    cfg = agent.config
    w = np.minimum(np.exp(cfg.beta * adv), cfg.max_weight)
    mean, log_std = npn.gaussian_policy(agent.actor.params, s)
    return {"actor_loss": -np.mean(w * npn.log_normal(mean, log_std, targets)), "adv_mean": adv.mean(),
            "adv_std": adv.std(), "adv_max": adv.max(), "awr_weight_mean": w.mean(),
            "awr_weight_clipped_frac": np.mean(w >= cfg.max_weight)}


def _iql_metrics(agent, new, b):
    s, a = b["observations"], b["actions"]
    adv = npn.double_critic(agent.target_critic_params, s, a).min(0) - npn.value(new.value.params, s)
    return {**_value_learning_metrics(agent, new, b), **_awr_metrics(agent, a, adv, s)}


def _grad_a_psi(psi, params, s, a):
    fn = lambda x: jnp.sum(psi.apply_fn(params, jnp.asarray(s, jnp.float32), x))  # noqa: E731
    return np.asarray(jax.grad(fn)(jnp.asarray(a, jnp.float32)), np.float64)


def _qdot_metrics(agent, new, b):
    cfg, s, a = agent.config, b["observations"], b["actions"]
    t = _grad_a_psi(agent.psi, agent.psi.params, s, a)  # T of the psi the step starts with
    cost = np.sum((a - t) ** 2, -1)
    q_t = npn.double_critic(agent.target_critic_params, s, t).min(0)
    t_new = _grad_a_psi(new.psi, new.psi.params, s, a)  # the policy regresses on T of the new psi
    adv = npn.double_critic(new.critic.params, s, t_new).min(0) - npn.value(new.value.params, s)
    return {**_value_learning_metrics(agent, new, b), **_awr_metrics(agent, t_new, adv, s),
            "psi_loss": -(q_t.mean() - cfg.alpha * cost.mean()), "w2_sq": cost.mean(),
            "transport_dist": np.sqrt(cost).mean(), "transport_outside_frac": np.mean(np.any(np.abs(t) > 1, -1))}


def _advw_metrics(agent, new, b):
    """The policy objective on a_pi = tanh(mu + sigma * eps), eps from the update's policy key, with the
    discriminator after its steps: -E[min Q(s, a_pi)] (after the warm-up) + alpha * W1."""
    cfg, s, a = agent.config, b["observations"], b["actions"]
    _, _, k_pi = jax.random.split(agent.rng, 3)
    mu, log_std = npn.squashed_actor(agent.actor.params, s)
    a_pi = np.tanh(mu + np.exp(log_std) * np.asarray(jax.random.normal(k_pi, mu.shape), np.float64))
    w1 = npn.critic(new.disc.params, s, a_pi).mean() - npn.critic(new.disc.params, s, a).mean()
    q_pi = npn.double_critic(new.critic.params, s, a_pi).min(0).mean()
    warm = int(agent.step) < cfg.warmup_steps
    return {**_value_learning_metrics(agent, new, b), "w1": w1, "q_pi": q_pi,
            "actor_loss": (0.0 if warm else -q_pi) + cfg.alpha * w1}


def _bc_metrics(agent, new, b):
    mean, log_std = npn.gaussian_policy(agent.actor.params, b["observations"])
    return {"actor_loss": -np.mean(npn.log_normal(mean, log_std, b["actions"])),
            "mse": np.mean((mean - b["actions"]) ** 2)}


def _td3bc_metrics(agent, new, b):
    """Clipped double-Q TD with target-policy smoothing (noise from the update's key); the actor's
    -lambda Q_1 + BC loss (lambda = alpha / mean|Q_1|, new critic) every policy_delay steps, else NaN."""
    cfg = agent.config
    mean, std = np.asarray(agent.obs_mean, np.float64), np.asarray(agent.obs_std, np.float64)
    s, s2, a = (b["observations"] - mean) / std, (b["next_observations"] - mean) / std, b["actions"]
    _, k_noise = jax.random.split(agent.rng)
    noise = np.clip(cfg.policy_noise * np.asarray(jax.random.normal(k_noise, a.shape), np.float64),
                    -cfg.noise_clip, cfg.noise_clip)
    a2 = np.clip(npn.td3bc_actor(agent.target_actor_params, s2) + noise, -1, 1)
    y = b["rewards"] + cfg.discount * b["masks"] * npn.double_critic(agent.target_critic_params, s2, a2).min(0)
    qs = npn.double_critic(agent.critic.params, s, a)
    out = {"critic_loss": np.sum(np.mean((qs - y) ** 2, -1)), "q": qs.mean(), "actor_loss": np.nan, "bc_mse": np.nan}
    if (int(agent.step) + 1) % cfg.policy_delay == 0:
        pi = npn.td3bc_actor(agent.actor.params, s)
        q1 = npn.double_critic(new.critic.params, s, pi)[0]
        bc = np.mean((pi - a) ** 2)
        out.update(actor_loss=-cfg.alpha / np.mean(np.abs(q1)) * q1.mean() + bc, bc_mse=bc)
    return out


REFERENCE_METRICS = {"iql": _iql_metrics, "qdot": _qdot_metrics, "advw": _advw_metrics, "bc": _bc_metrics,
                     "pbc": _bc_metrics, "td3bc": _td3bc_metrics}


@pytest.mark.parametrize("variant", VARIANTS)
def test_update_reports_the_losses_of_its_step_and_moves_each_network(variant):
    """Two updates: each reports the losses and statistics of its step, equal to the values computed
    here from the parameters before and after it (fp32 to 1e-4; the bf16 option within its rounding);
    each network takes exactly one optimiser step per update (TD3+BC's actor every policy_delay)."""
    algo, agent = make(variant)
    name = VARIANTS[variant][0]
    if algo.fit_data is not None and name == "td3bc":  # observation statistics that are not 0 / 1
        from qdot.data.transitions import Transitions

        o = np.asarray(batch(9)["observations"]) * 2.0 + 0.5
        agent = algo.fit_data(agent, Transitions(o, np.zeros((B, ACT)), np.zeros(B), np.ones(B), o, np.zeros(B)))
    up = jax.jit(algo.update)
    bf16 = getattr(agent.config, "matmul_dtype", "float32") == "bfloat16"
    tol = dict(rtol=5e-2, atol=5e-2) if bf16 else dict(rtol=1e-4, atol=1e-5)
    for k in range(2):
        b = batch(k)
        new, metrics = up(agent, b)
        metrics = {key: float(v) for key, v in jax.device_get(metrics).items()}
        assert "actor_loss" in metrics
        for net, state in train_states(agent).items():
            steps = 1
            if name == "td3bc" and net == "actor":
                steps = int((k + 1) % agent.config.policy_delay == 0)
            if name == "advw" and net == "disc":
                steps = agent.config.disc_steps
            if name in REFERENCE_METRICS:
                assert int(getattr(new, net).step) == int(state.step) + steps, net
            else:
                assert int(getattr(new, net).step) > int(state.step), net
            assert same(state.params, getattr(new, net).params) == (steps == 0), net
        if name in REFERENCE_METRICS:
            want = REFERENCE_METRICS[name](agent, new, _np_batch(b))
            for key, value in want.items():
                if np.isnan(value):
                    assert np.isnan(metrics[key]), key
                else:
                    np.testing.assert_allclose(metrics[key], value, err_msg=f"{variant} update {k + 1}: {key}", **tol)
        else:  # an algorithm without a reference here (its own test file has one): finite metrics
            assert all(np.isfinite(v) for v in metrics.values()), metrics
        agent = new


@pytest.mark.parametrize("variant", [v for v in VARIANTS if VARIANTS[v][0] in ("iql", "qdot", "advw", "cql")])
def test_target_critic_moves_by_the_polyak_rate(variant):
    algo, agent = make(variant)
    new, _ = jax.jit(algo.update)(agent, batch())
    rate = agent.config.target_update_rate
    expect = jax.tree_util.tree_map(lambda p, t: rate * p + (1 - rate) * t, new.critic.params,
                                    agent.target_critic_params)
    for x, y in zip(leaves(expect), leaves(new.target_critic_params)):
        np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-7)


def _reference_actions(name, agent, obs):
    """The deterministic policy of each family, with numpy: IQL's Gaussian (IQL, Q-DOT, BC, 10%BC)
    acts clip(tanh(mean)); AdvW's squashed Gaussian tanh(mu); TD3+BC tanh(f((s - mean) / std))."""
    if name in ("iql", "qdot", "bc", "pbc"):
        return np.clip(npn.gaussian_policy(agent.actor.params, obs)[0], -1, 1)
    if name == "advw":
        return np.tanh(npn.squashed_actor(agent.actor.params, obs)[0])
    if name == "td3bc":
        return npn.td3bc_actor(agent.actor.params, (obs - np.asarray(agent.obs_mean)) / np.asarray(agent.obs_std))
    return None


@pytest.mark.parametrize("variant", VARIANTS)
def test_act_is_the_deterministic_policy_of_each_row(variant):
    """act(s) is the policy's deterministic action computed here with numpy, on perturbed parameters
    and observations large enough that many actions are near the bounds (a missing tanh or clip would
    leave the box); the same for every call, and row by row (no dependence on the rest of the batch)."""
    algo, agent = make(variant)
    name = VARIANTS[variant][0]
    keys = iter(jax.random.split(jax.random.PRNGKey(3), 64))
    agent = agent.replace(actor=agent.actor.replace(params=jax.tree_util.tree_map(
        lambda x: x + 0.3 * jax.random.normal(next(keys), x.shape, x.dtype), agent.actor.params)))
    if name == "td3bc":
        agent = agent.replace(obs_mean=jnp.full(OBS, 0.5), obs_std=jnp.full(OBS, 2.0))
    obs = jnp.asarray(np.asarray(batch()["observations"]) * 4.0, jnp.float32)
    a1, a2 = np.asarray(algo.act(agent, obs)), np.asarray(algo.act(agent, obs))
    assert a1.shape == (B, ACT)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_allclose(np.asarray(algo.act(agent, obs[:3])), a1[:3], rtol=1e-5, atol=1e-6)
    assert np.abs(a1).max() <= 1.0 and np.mean(np.abs(a1) > 0.9) > 0.05
    want = _reference_actions(name, agent, np.asarray(obs))
    if want is not None:
        bf16 = getattr(agent.config, "matmul_dtype", "float32") == "bfloat16"
        np.testing.assert_allclose(a1, want, **(dict(rtol=3e-2, atol=3e-2) if bf16 else dict(rtol=1e-4, atol=1e-5)))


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
    algo, template = make(variant)
    data = batch(4)
    # one compiled chunk for the three runs: each ``create`` builds new optimiser objects (static
    # metadata, a new compilation), so every run's agent is put under the first one's tree structure
    treedef = jax.tree_util.tree_structure(template)
    chunk = loop.make_train_chunk(algo.update, 5, 16)
    runs = []
    for seed in (0, 0, 1):
        _, agent = make(variant, seed=seed)
        agent = jax.tree_util.tree_unflatten(treedef, jax.tree_util.tree_leaves(agent))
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
