"""CQL(H) (qdot.agents.cql) against computations written here:

* the log-sum-exp penalty with its importance weights, by hand on fixed numbers;
* one update's loss terms (TD target and loss, penalty, Lagrange loss, actor loss, temperature loss)
  recomputed in float64 NumPy from the agent's parameters (the networks' forward passes written out)
  and the same random draws, and the temperature's and alpha''s steps as plain Optax steps on
  gradients written by hand;
* one update's new parameters against a step written from the equations with ``jax.grad`` and a
  plain Optax step per network, which a mutated step (next-state actions scored at s', no density
  correction) must miss;
* losses falling on a fixed batch, ``act`` as tanh of the mean computed by hand, the presets, and
  (slow) ``qdot train --algo cql`` on a Minari dataset, evaluated in MuJoCo.
"""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from qdot import agents
from qdot.agents import cql, losses

OBS, ACT, B = 7, 3, 64
LOG2PI = np.log(2 * np.pi)


def _batch(seed=0, b=B):
    """A random batch; observations of scale 0.3 keep the fresh policies' samples away from tanh's
    saturation, where log(1 - tanh(u)^2 + 1e-6) in float32 differs from float64 by more than 1e-4."""
    rng = np.random.default_rng(seed)
    return {"observations": jnp.asarray(0.3 * rng.normal(size=(b, OBS)), jnp.float32),
            "actions": jnp.asarray(rng.uniform(-0.95, 0.95, (b, ACT)), jnp.float32),
            "rewards": jnp.asarray(rng.normal(size=b), jnp.float32),
            "masks": jnp.asarray(rng.uniform(size=b) > 0.2, jnp.float32),
            "next_observations": jnp.asarray(0.3 * rng.normal(size=(b, OBS)), jnp.float32)}


def _make(**extra):
    algo = agents.get("cql")
    cfg = dataclasses.replace(algo.config_cls(), **{"hidden_dims": (32, 32), "n_actions": 4, **extra})
    return algo, algo.create(cfg, OBS, ACT, 0, 1000)


# ---------------------------------------------------------------- the penalty on fixed numbers


@pytest.mark.fast
def test_penalty_by_hand_on_fixed_numbers():
    """One head, one state, N = 1 (three sampled actions), |A| = 2: the uniform proposal's log density
    is 2 log 0.5, so x = [q_u + 2 log 2, q_pi - log pi, q_pi' - log pi'] and
    c = log(e^x1 + e^x2 + e^x3) - Q(s, a)."""
    q_data = jnp.array([[0.5]])
    q_rand, q_curr, q_next = jnp.array([[[1.0]]]), jnp.array([[[2.0]]]), jnp.array([[[-1.0]]])
    logp_curr, logp_next = jnp.array([[0.3]]), jnp.array([[-0.7]])
    x = [1.0 + 2 * np.log(2.0), 2.0 - 0.3, -1.0 + 0.7]
    want = np.log(np.exp(x[0]) + np.exp(x[1]) + np.exp(x[2])) - 0.5
    got = losses.cql_penalty(q_data, q_rand, q_curr, logp_curr, q_next, logp_next, act_dim=2)
    assert float(got[0]) == pytest.approx(want, rel=1e-6)
    # temperature T = 2: T log sum exp(x / T)
    want_t = 2.0 * np.log(sum(np.exp(v / 2.0) for v in x)) - 0.5
    got_t = losses.cql_penalty(q_data, q_rand, q_curr, logp_curr, q_next, logp_next, 2, temperature=2.0)
    assert float(got_t[0]) == pytest.approx(want_t, rel=1e-6)
    # without importance sampling (CQL(rho)): Q(s, a) joins the uncorrected values
    want_rho = np.log(np.exp(1.0) + np.exp(0.5) + np.exp(2.0) + np.exp(-1.0)) - 0.5
    got_rho = losses.cql_penalty(q_data, q_rand, q_curr, logp_curr, q_next, logp_next, 2, importance_sample=False)
    assert float(got_rho[0]) == pytest.approx(want_rho, rel=1e-6)


@pytest.mark.fast
def test_penalty_averages_states_and_keeps_heads_apart():
    rng = np.random.default_rng(0)
    H, b, n, a_dim = 2, 5, 3, 4
    q_data, q_rand, q_curr, q_next = (rng.normal(size=(H, b)), rng.normal(size=(H, b, n)),
                                      rng.normal(size=(H, b, n)), rng.normal(size=(H, b, n)))
    lp_c, lp_n = rng.normal(size=(b, n)), rng.normal(size=(b, n))
    got = np.asarray(losses.cql_penalty(*(jnp.asarray(v, jnp.float32) for v in
                                          (q_data, q_rand, q_curr, lp_c, q_next, lp_n)), a_dim))
    for k in range(H):
        total = 0.0
        for i in range(b):
            w = ([np.exp(q_rand[k, i, j] - a_dim * np.log(0.5)) for j in range(n)]
                 + [np.exp(q_next[k, i, j] - lp_n[i, j]) for j in range(n)]
                 + [np.exp(q_curr[k, i, j] - lp_c[i, j]) for j in range(n)])
            total += np.log(sum(w)) - q_data[k, i]
        assert got[k] == pytest.approx(total / b, rel=1e-5)


@pytest.mark.fast
def test_small_losses_by_hand():
    lp, q = jnp.array([-1.0, 0.5]), jnp.array([2.0, 3.0])
    assert float(losses.sac_actor_loss(0.2, lp, q)) == pytest.approx(((0.2 * -1 - 2) + (0.2 * 0.5 - 3)) / 2)
    assert float(losses.bc_warmup_actor_loss(0.2, lp, jnp.array([-2.0, -4.0]))) == pytest.approx(
        ((-0.2 + 2) + (0.1 + 4)) / 2)
    # -log alpha * mean(log pi + H): log alpha = 0.3, H = -3
    assert float(losses.temperature_loss(0.3, lp, -3.0)) == pytest.approx(-0.3 * ((-1 - 3) + (0.5 - 3)) / 2)
    # -mean_k alpha' (alpha c_k - tau), alpha' = 2, tau = 5
    assert float(losses.cql_lagrange_loss(2.0, jnp.array([6.0, 3.0]), 5.0)) == pytest.approx(-(2 * 1 + 2 * -2) / 2)


# ---------------------------------------------------------------- one update in float64 NumPy


def _np(tree):
    return jax.tree_util.tree_map(lambda x: np.asarray(x, np.float64), tree)


def _np_actor(params, s):
    """mu, log_std of the squashed Gaussian: relu MLP (all layers activated), two linear heads."""
    p = params["params"]
    h = s
    for i in range(len(p["MLP_0"])):
        h = np.maximum(h @ p["MLP_0"][f"Dense_{i}"]["kernel"] + p["MLP_0"][f"Dense_{i}"]["bias"], 0.0)
    mu = h @ p["Dense_0"]["kernel"] + p["Dense_0"]["bias"]
    log_std = np.clip(h @ p["Dense_1"]["kernel"] + p["Dense_1"]["bias"], -20.0, 2.0)
    return mu, log_std


def _np_critic(params, s, a):
    """(2, ...) Q values of the twin critic: per head, a relu MLP on concat(s, a) with a linear output."""
    mlp = params["params"]["VmapCritic_0"]["MLP_0"]
    n = len(mlp)
    out = []
    for k in range(2):
        h = np.concatenate([s, a], -1)
        for i in range(n):
            h = h @ mlp[f"Dense_{i}"]["kernel"][k] + mlp[f"Dense_{i}"]["bias"][k]
            if i < n - 1:
                h = np.maximum(h, 0.0)
        out.append(h[..., 0])
    return np.stack(out)


def _np_sample(mu, log_std, eps):
    u = mu + np.exp(log_std) * eps
    a = np.tanh(u)
    logp = np.sum(-0.5 * eps ** 2 - log_std - 0.5 * LOG2PI, -1) - np.sum(np.log(1 - a ** 2 + 1e-6), -1)
    return a, logp


def _np_data_log_prob(mu, log_std, a):
    u = np.arctanh(a)
    return (np.sum(-0.5 * ((u - mu) / np.exp(log_std)) ** 2 - log_std - 0.5 * LOG2PI, -1)
            - np.sum(np.log(1 - a ** 2 + 1e-6), -1))


def _adam_step(state, grads):
    updates, _ = state.tx.update(grads, state.opt_state, state.params)
    return optax.apply_updates(state.params, updates)


def _log_value(params):
    return params["params"]["log_value"]


def numpy_terms(agent, b):
    """Every loss term of one update, from the parameters and the update's random draws (split from
    ``agent.rng`` in the update's order). Returns the terms, and (with automatic entropy tuning) the
    temperature's new log value by a plain Adam step on the hand-written gradient."""
    cfg, n = agent.config, agent.config.n_actions
    _, k_pi, k_next, k_rand, k_curr, k_curr_next = jax.random.split(agent.rng, 6)
    s, a, s2, r, m = (np.asarray(b[k], np.float64) for k in
                      ("observations", "actions", "next_observations", "rewards", "masks"))
    bsz = s.shape[0]
    actor, critic, target = _np(agent.actor.params), _np(agent.critic.params), _np(agent.target_critic_params)
    normal = lambda k, shape: np.asarray(jax.random.normal(k, shape), np.float64)
    mu, ls = _np_actor(actor, s)
    mu2, ls2 = _np_actor(actor, s2)
    pi, logp_pi = _np_sample(mu, ls, normal(k_pi, mu.shape))
    a2, logp2 = _np_sample(mu2, ls2, normal(k_next, mu2.shape))
    u = np.asarray(jax.random.uniform(k_rand, (bsz, n, ACT), minval=-1.0, maxval=1.0), np.float64)
    rep = lambda x: np.repeat(x[:, None, :], n, axis=1)
    a_c, lp_c = _np_sample(rep(mu), rep(ls), normal(k_curr, (bsz, n, ACT)))
    a_n, lp_n = _np_sample(rep(mu2), rep(ls2), normal(k_curr_next, (bsz, n, ACT)))

    out = {}
    # 1. the temperature: d/d log alpha of -log alpha * mean(log pi + H) is -mean(log pi + H)
    if agent.temp is None:
        alpha = cfg.init_temperature
    else:
        log_t = float(np.asarray(_log_value(agent.temp.params)))
        out["temp_loss"] = -log_t * np.mean(logp_pi + agent.target_entropy)
        grad = {"params": {"log_value": jnp.float32(-np.mean(logp_pi + agent.target_entropy))}}
        out["new_log_temp"] = float(_log_value(_adam_step(agent.temp, grad)))
        alpha = float(np.exp(np.float64(out["new_log_temp"])))
    out["temp"] = alpha
    # 2. the policy, with the new temperature: SAC's loss, or behaviour cloning while warm
    q_pi = np.min(_np_critic(critic, s, pi), axis=0)
    out["sac"] = np.mean(alpha * logp_pi - q_pi)
    out["bc"] = np.mean(alpha * logp_pi - _np_data_log_prob(mu, ls, a))
    out["entropy"] = -np.mean(logp_pi)
    # 3. the TD target: min of the target twin Q at a' ~ pi(.|s') (minus alpha log pi(a'|s') if asked)
    next_v = np.min(_np_critic(target, s2, a2), axis=0) - (alpha * logp2 if cfg.backup_entropy else 0.0)
    y = r + cfg.discount * m * next_v
    q_data = _np_critic(critic, s, a)
    out["td_loss"] = np.sum(np.mean((q_data - y[None]) ** 2, axis=-1))
    out["q"] = np.mean(q_data)
    # the penalty: all 3N sampled actions scored at s, each with its importance correction
    x = np.concatenate([_np_critic(critic, rep(s), u) - ACT * np.log(0.5),
                        _np_critic(critic, rep(s), a_n) - lp_n,
                        _np_critic(critic, rep(s), a_c) - lp_c], axis=-1)
    pen = np.mean(np.log(np.sum(np.exp(x), axis=-1)), axis=-1) - np.mean(q_data, axis=-1)
    out["cql_penalty"] = np.mean(pen)
    if agent.lagrange is not None:
        ap = float(np.exp(np.asarray(_log_value(agent.lagrange.params), np.float64)))
        gap = cfg.alpha * pen - cfg.target_action_gap
        out["alpha_prime"] = ap
        out["alpha_prime_loss"] = -np.mean(ap * gap)
        grad = {"params": {"log_value": jnp.float32(-np.mean(ap * gap))}}  # d/d log alpha'
        out["new_log_alpha_prime"] = float(_log_value(_adam_step(agent.lagrange, grad)))
        out["critic_loss"] = out["td_loss"] + np.sum(ap * gap)
    else:
        out["critic_loss"] = out["td_loss"] + np.sum(cfg.alpha * pen)
    return out


#: The two configurations the tests below compile (each distinct configuration is one compilation):
#: FULL: the Lagrange variant, automatic entropy tuning with the entropy term in the backup, a warm
#: start of 6 steps, three hidden layers as the authors' networks;
#: PLAIN: no Lagrange multiplier, a fixed temperature 0.5, the default warm start (40k steps).
FULL = dict(lagrange=True, backup_entropy=True, warmup_steps=6, hidden_dims=(32, 32, 32))
PLAIN = dict(automatic_entropy_tuning=False, init_temperature=0.5)
UPDATE = jax.jit(cql.update)


def _run(agent, steps):
    for i in range(steps):
        agent, _ = UPDATE(agent, _batch(100 + i))
    return agent


@pytest.fixture(scope="module")
def full_agent():
    return _run(_make(**FULL)[1], 5)  # step 5: the last warm-start step


def _check_terms(agent, b, warm):
    want = numpy_terms(agent, b)
    new, m = UPDATE(agent, b)
    m = {k: float(v) for k, v in m.items()}
    keys = ["td_loss", "cql_penalty", "critic_loss", "q", "entropy", "temp"] + (["temp_loss"] if agent.temp else [])
    for key in keys:
        assert m[key] == pytest.approx(want[key], rel=2e-4, abs=2e-5), key
    assert m["actor_loss"] == pytest.approx(want["bc" if warm else "sac"], rel=2e-4, abs=2e-5)
    assert m["actor_loss"] != pytest.approx(want["sac" if warm else "bc"], rel=1e-2)
    if agent.temp is not None:
        assert float(_log_value(new.temp.params)) == pytest.approx(want["new_log_temp"], rel=1e-5, abs=1e-7)
    else:
        assert new.temp is None and "temp_loss" not in m
    if agent.lagrange is not None:
        for key in ("alpha_prime", "alpha_prime_loss"):
            assert m[key] == pytest.approx(want[key], rel=2e-4, abs=2e-5), key
        assert float(_log_value(new.lagrange.params)) == pytest.approx(want["new_log_alpha_prime"],
                                                                        rel=1e-5, abs=1e-7)
    else:
        assert new.lagrange is None and "alpha_prime" not in m
    return new


@pytest.mark.fast
def test_update_terms_equal_numpy_from_the_same_network_outputs(full_agent):
    """Lagrange variant with automatic entropy tuning: at step 5 the policy still clones the data,
    at step 6 it follows Q. The temperature takes an Adam step on -mean(log pi + H_target) and the
    policy loss and the backup's -alpha log pi(a'|s') use the new temperature; alpha' takes an Adam
    step on -mean_k alpha' (alpha c_k - tau)."""
    new = _check_terms(full_agent, _batch(1), warm=True)
    _check_terms(new, _batch(2), warm=False)


# ---------------------------------------------------------------- one update against a written-out step


def _step(state, loss):
    return _adam_step(state, jax.grad(loss)(state.params))


def _sample(mu, log_std, key):
    eps = jax.random.normal(key, mu.shape)
    a = jnp.tanh(mu + jnp.exp(log_std) * eps)
    logp = jnp.sum(-0.5 * eps ** 2 - log_std - 0.5 * LOG2PI, -1) - jnp.sum(jnp.log(1 - a ** 2 + 1e-6), -1)
    return a, logp


@jax.jit
def reference_update(agent, b):
    """One update of FULL past its warm start, written from the equations: the temperature on
    -log alpha (log pi + H), SAC's policy step with the new alpha on the critic the step starts
    with, the twin-Q step on the TD loss (backup with -alpha log pi(a'|s')) + alpha' (alpha c_k - tau),
    alpha' by dual descent, the Polyak target; and the twin-Q step once more with a mutation (the
    next-state policy's actions scored at s' instead of s). Compiled once."""
    cfg, n = agent.config, agent.config.n_actions
    _, k_pi, k_next, k_rand, k_curr, k_curr_next = jax.random.split(agent.rng, 6)
    s, a, s2 = b["observations"], b["actions"], b["next_observations"]
    Q, pol = agent.critic.apply_fn, agent.actor.apply_fn
    mu, ls = pol(agent.actor.params, s)
    mu2, ls2 = pol(agent.actor.params, s2)
    _, logp_pi = _sample(mu, ls, k_pi)
    temp = _step(agent.temp, lambda p: -jnp.mean(_log_value(p) * jax.lax.stop_gradient(logp_pi + agent.target_entropy)))
    alpha = jnp.exp(_log_value(temp))

    def actor_loss(p):
        mu_, ls_ = pol(p, s)
        pi, logp = _sample(mu_, ls_, k_pi)
        return jnp.mean(alpha * logp - jnp.min(Q(agent.critic.params, s, pi), 0))

    out = {"actor": _step(agent.actor, actor_loss), "temp": temp}
    a2, logp2 = _sample(mu2, ls2, k_next)
    y = b["rewards"] + cfg.discount * b["masks"] * (jnp.min(Q(agent.target_critic_params, s2, a2), 0)
                                                   - alpha * logp2)
    rep = lambda x: jnp.repeat(x[:, None, :], n, axis=1)
    u = jax.random.uniform(k_rand, (s.shape[0], n, ACT), minval=-1.0, maxval=1.0)
    a_c, lp_c = _sample(rep(mu), rep(ls), k_curr)
    a_n, lp_n = _sample(rep(mu2), rep(ls2), k_curr_next)
    ap = jnp.exp(_log_value(agent.lagrange.params))
    for mutate in (False, True):
        s_next_scored = rep(s2) if mutate else rep(s)

        def penalty(p):
            q = Q(p, s, a)
            x = jnp.concatenate([Q(p, rep(s), u) - ACT * jnp.log(0.5), Q(p, s_next_scored, a_n) - lp_n,
                                 Q(p, rep(s), a_c) - lp_c], -1)
            return jnp.mean(jnp.log(jnp.sum(jnp.exp(x), -1)), -1) - jnp.mean(q, -1), q

        def critic_loss(p):
            pen, q = penalty(p)
            return (jnp.sum(jnp.mean((q - y[None]) ** 2, -1))
                    + jnp.sum(ap * (cfg.alpha * pen - cfg.target_action_gap)))

        critic = _step(agent.critic, critic_loss)
        if mutate:
            out["critic_mutated"] = critic
            continue
        out["critic"] = critic
        pen0 = jax.lax.stop_gradient(penalty(agent.critic.params)[0])
        out["lagrange"] = _step(agent.lagrange, lambda p: -jnp.mean(jnp.exp(_log_value(p))
                                                                   * (cfg.alpha * pen0 - cfg.target_action_gap)))
        rate = cfg.target_update_rate
        out["target"] = jax.tree_util.tree_map(lambda p, t: rate * p + (1 - rate) * t, critic,
                                               agent.target_critic_params)
    return out


def _close(a, b, rtol=2e-5, atol=2e-6):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(la) == len(lb) and all(np.allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol)
                                      for x, y in zip(la, lb))


@pytest.mark.fast
def test_one_update_equals_the_written_out_step(full_agent):
    agent, _ = UPDATE(full_agent, _batch(1))  # past the warm start
    assert int(agent.step) >= agent.config.warmup_steps
    b = _batch(2)
    new, _ = UPDATE(agent, b)
    want = reference_update(agent, b)
    got = {"actor": new.actor.params, "temp": new.temp.params, "critic": new.critic.params,
           "lagrange": new.lagrange.params, "target": new.target_critic_params}
    for part in got:
        assert _close(got[part], want[part]), part
    assert not _close(got["critic"], want["critic_mutated"]), "the mutation went unnoticed"
    assert int(new.step) == int(agent.step) + 1


@pytest.mark.fast
def test_act_is_tanh_of_the_mean_computed_by_hand(full_agent):
    """act(s) = tanh(W_mu relu(W_3 relu(W_2 relu(W_1 s + b_1) + b_2) + b_3) + b_mu), three hidden
    layers as the authors' networks, on a trained agent; twice the same."""
    s = np.asarray(_batch(9)["observations"], np.float64)
    p = _np(full_agent.actor.params)["params"]
    assert len(p["MLP_0"]) == 3
    h = s
    for i in range(3):
        h = np.maximum(h @ p["MLP_0"][f"Dense_{i}"]["kernel"] + p["MLP_0"][f"Dense_{i}"]["bias"], 0)
    want = np.tanh(h @ p["Dense_0"]["kernel"] + p["Dense_0"]["bias"])
    got = np.asarray(cql.act(full_agent, jnp.asarray(s, jnp.float32)))
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-5)
    np.testing.assert_array_equal(got, np.asarray(cql.act(full_agent, jnp.asarray(s, jnp.float32))))
    assert np.abs(got).max() > 0.05 and np.abs(got).max() <= 1.0


# ---------------------------------------------------------------- training behaviour


@pytest.mark.fast
def test_plain_cql_by_hand_and_its_losses_fall_on_a_fixed_batch():
    """PLAIN (no alpha', fixed temperature, behaviour-cloning warm start) on one batch: after 5
    updates one update's terms equal the NumPy computation (the critic loss is the TD loss plus
    alpha * sum_k c_k); over 40 updates the TD loss, the critic loss, the penalty and the BC policy
    loss all fall."""
    agent = _make(**PLAIN)[1]
    b = _batch(3)
    history = []
    for i in range(40):
        if i == 5:
            _check_terms(agent, b, warm=True)
        agent, m = UPDATE(agent, b)
        history.append({k: float(v) for k, v in m.items()})
    for key in ("td_loss", "critic_loss", "cql_penalty", "actor_loss"):
        first = np.mean([h[key] for h in history[:5]])
        last = np.mean([h[key] for h in history[-5:]])
        assert last < first, (key, first, last)
    assert all(h["temp"] == 0.5 for h in history)


@pytest.mark.fast
def test_defaults_and_presets_are_the_authors():
    cfg = cql.CQLConfig()
    assert (cfg.hidden_dims, cfg.actor_lr, cfg.critic_lr, cfg.discount, cfg.target_update_rate) == (
        (256, 256, 256), 1e-4, 3e-4, 0.99, 0.005)
    assert (cfg.alpha, cfg.n_actions, cfg.lse_temperature, cfg.importance_sample, cfg.warmup_steps) == (
        5.0, 10, 1.0, True, 40_000)
    assert (cfg.automatic_entropy_tuning, cfg.target_entropy, cfg.backup_entropy, cfg.lagrange) == (
        True, None, False, False)
    algo = agents.get("cql")
    assert algo.preset("antmaze").lagrange and algo.preset("antmaze").target_action_gap == 5.0
    assert not algo.preset("locomotion").lagrange and not algo.preset("kitchen").lagrange
    _, agent = _make()
    assert agent.target_entropy == -ACT and float(cql.temperature_of(agent)[0]) == 1.0


@pytest.mark.fast
@pytest.mark.parametrize("dataset,lagrange", [("hopper-medium-v5", False), ("antmaze-umaze-v2", True),
                                              ("kitchen-complete-v0", False)])
def test_the_cli_gives_the_domain_preset(dataset, lagrange, data_dir):
    from qdot.cli import parse_train

    _, agent, _ = parse_train(["--algo", "cql", "--dataset", dataset])
    assert isinstance(agent, cql.CQLConfig) and agent.lagrange is lagrange and agent.alpha == 5.0
    _, agent, _ = parse_train(["--algo", "cql", "--dataset", dataset, "--alpha", "10", "--no-lagrange",
                               "--n-actions", "4"])
    assert (agent.alpha, agent.lagrange, agent.n_actions) == (10.0, False, 4)


@pytest.mark.fast
@pytest.mark.parametrize("option,value", [("n_actions", 0), ("lse_temperature", 0.0), ("init_temperature", -1.0)])
def test_bad_settings_are_one_config_error(option, value):
    from qdot.errors import ConfigError

    with pytest.raises(ConfigError, match=f"--{option.replace('_', '-')} {value}: expected"):
        _make(**{option: value})


# ---------------------------------------------------------------- end to end (a generated dataset: tests/training)


@pytest.mark.slow
@pytest.mark.parametrize("source", ["minari", "d4rl"])
def test_cli_trains_cql_on_a_minari_dataset_and_a_d4rl_file_and_evaluates_in_mujoco(tmp_path, capsys, source):
    """A Minari dataset written by ``minari`` itself, and a D4RL-layout HDF5 file written with
    h5py: both 95 transitions, so that the second run reuses the first one's compiled update."""
    from conftest import write_d4rl, write_minari
    from qdot.cli import main

    if source == "minari":
        dataset = tmp_path / "hopper-test"
        write_minari(dataset)
    else:
        dataset = tmp_path / "hopper-test.hdf5"
        write_d4rl(dataset, n=95, episode_len=30, attrs={"env_id": "Hopper-v5", "ref_min_score": -20.0,
                                                          "ref_max_score": 3000.0})
    run = tmp_path / "run"
    main(["train", "--algo", "cql", "--dataset", str(dataset), "--steps", "200",
          "--eval-interval", "200", "--eval-episodes", "2", "--steps-per-call", "100", "--workdir", str(run),
          "--no-progress", "--hidden-dims", "32", "32", "--n-actions", "4", "--warmup-steps", "100"])
    assert "cql on" in capsys.readouterr().out
    final = json.loads((run / "final.json").read_text())
    assert final["algo"] == "cql" and final["steps"] == 200 and final["env_id"] == "Hopper-v5"
    assert final["dataset"] == str(dataset)
    assert final["normalized_score"] is not None and np.isfinite(final["return"])
    metrics = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [x["step"] for x in metrics] == [100, 200]
    assert {"td_loss", "cql_penalty", "actor_loss", "temp", "q_rand"} <= set(metrics[-1])
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["agent"]["n_actions"] == 4 and cfg["agent"]["lagrange"] is False
    import qdot

    r = qdot.load_run(run)
    assert int(r.agent.step) == 200 and r.act(np.zeros((2, 11), np.float32)).shape == (2, 3)
