"""Updates against hand-written references, so that a wrong loss, a wrong gradient or a wrong order
of the steps fails (the shared harness only checks that every network moves).

* IQL, Q-DOT and BC: one ``update`` equals the same step written here from the equations
  (IQL eqs. 5-7; Q-DOT eqs. v, q, psi, pi; the Gaussian log-likelihood), with ``jax.grad`` and a
  plain Optax step (``tx.update`` + ``optax.apply_updates``) on each network. The losses are written
  in this file, not imported from ``qdot.agents.losses``. A mutated reference (a wrong sign, the
  old V in the advantage) must differ, which shows that the comparison can fail.
* Every algorithm: repeated updates on one fixed batch lower its losses (gradient descent, not ascent).
* ``act`` equals the deterministic policy computed directly from the parameters.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from qdot import agents

OBS, ACT, B = 7, 3, 128


def _batch(seed=0):
    rng = np.random.default_rng(seed)
    return {"observations": jnp.asarray(rng.normal(size=(B, OBS)), jnp.float32),
            "actions": jnp.asarray(rng.uniform(-0.95, 0.95, (B, ACT)), jnp.float32),
            "rewards": jnp.asarray(rng.normal(size=B), jnp.float32),
            "masks": jnp.asarray((rng.uniform(size=B) > 0.2), jnp.float32),
            "next_observations": jnp.asarray(rng.normal(size=(B, OBS)), jnp.float32)}


def _make(name, **extra):
    algo = agents.get(name)
    cfg = dataclasses.replace(algo.config_cls(), hidden_dims=(32, 32), **extra)
    return algo, algo.create(cfg, OBS, ACT, 0, 1000)


def _trained(name, steps=30, **extra):
    algo, agent = _make(name, **extra)
    up = jax.jit(algo.update)
    for i in range(steps):
        agent, _ = up(agent, _batch(100 + i))
    return algo, agent


def _step(state, loss):
    """One plain Optax step of a TrainState's parameters on ``loss(params)``."""
    grads = jax.grad(loss)(state.params)
    updates, opt_state = state.tx.update(grads, state.opt_state, state.params)
    return optax.apply_updates(state.params, updates), opt_state


def _log_normal(mean, log_std, x):
    return jnp.sum(-0.5 * ((x - mean) / jnp.exp(log_std)) ** 2 - log_std - 0.5 * jnp.log(2 * jnp.pi), -1)


def _expectile(u, tau):
    return jnp.mean(jnp.abs(tau - (u < 0).astype(u.dtype)) * u ** 2)


def _close(tree_a, tree_b, rtol=2e-5, atol=2e-6):
    la, lb = jax.tree_util.tree_leaves(tree_a), jax.tree_util.tree_leaves(tree_b)
    assert len(la) == len(lb)
    return all(np.allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol) for x, y in zip(la, lb))


def _value_and_critic(agent, b, mutate=None):
    """Eqs. (v) and (q): V on the target twin-Q minimum, then Q by TD on the new V."""
    cfg, s, a = agent.config, b["observations"], b["actions"]
    q_hat = jnp.min(agent.critic.apply_fn(agent.target_critic_params, s, a), axis=0)
    v_params, _ = _step(agent.value, lambda p: _expectile(q_hat - agent.value.apply_fn(p, s), cfg.expectile))
    y = b["rewards"] + cfg.discount * b["masks"] * agent.value.apply_fn(v_params, b["next_observations"])
    sign = -1.0 if mutate == "td_sign" else 1.0
    q_params, _ = _step(agent.critic, lambda p: jnp.sum(
        jnp.mean((agent.critic.apply_fn(p, s, a) - sign * y[None]) ** 2, axis=-1)))
    return q_hat, v_params, q_params


def _awr(agent, s, targets, adv, beta, max_weight=100.0):
    w = jnp.minimum(jnp.exp(beta * adv), max_weight)

    def loss(p):
        mean, log_std = agent.actor.apply_fn(p, s)
        return -jnp.mean(w * _log_normal(mean, log_std, targets))

    return _step(agent.actor, loss)[0]


def _polyak(online, target, rate):
    return jax.tree_util.tree_map(lambda p, t: rate * p + (1 - rate) * t, online, target)


def iql_reference(agent, b, mutate=None):
    cfg, s = agent.config, b["observations"]
    q_hat, v_params, q_params = _value_and_critic(agent, b, mutate)
    v_for_adv = agent.value.params if mutate == "old_v" else v_params
    adv = q_hat - agent.value.apply_fn(v_for_adv, s)
    pi_params = _awr(agent, s, b["actions"], adv, cfg.beta)
    return {"value": v_params, "critic": q_params, "actor": pi_params,
            "target": _polyak(q_params, agent.target_critic_params, cfg.target_update_rate)}


def qdot_reference(agent, b, mutate=None):
    cfg, s, a = agent.config, b["observations"], b["actions"]
    _, v_params, q_params = _value_and_critic(agent, b, mutate)
    psi = agent.psi

    def psi_loss(p):  # eq. (psi), maximised: Q_hat(s, T) - alpha ||a - T||^2 with T = grad_a psi
        t = jax.grad(lambda act: jnp.sum(psi.apply_fn(p, s, act)))(a)
        q_t = jnp.min(agent.critic.apply_fn(agent.target_critic_params, s, t), axis=0)
        reg = cfg.alpha * jnp.sum((a - t) ** 2, -1)
        return -jnp.mean(q_t - (-reg if mutate == "reg_sign" else reg))

    psi_params, _ = _step(psi, psi_loss)
    t_new = jax.lax.stop_gradient(jax.grad(lambda act: jnp.sum(psi.apply_fn(psi_params, s, act)))(a))
    adv = jnp.min(agent.critic.apply_fn(q_params, s, t_new), axis=0) - agent.value.apply_fn(v_params, s)
    pi_params = _awr(agent, s, t_new, adv, cfg.beta)
    return {"value": v_params, "critic": q_params, "psi": psi_params, "actor": pi_params,
            "target": _polyak(q_params, agent.target_critic_params, cfg.target_update_rate)}


def _updated(agent, new):
    out = {"value": new.value.params, "critic": new.critic.params, "actor": new.actor.params,
           "target": new.target_critic_params}
    if hasattr(new, "psi"):
        out["psi"] = new.psi.params
    return out


@pytest.mark.fast
@pytest.mark.parametrize("name,reference,mutation", [("iql", iql_reference, "old_v"),
                                                      ("iql", iql_reference, "td_sign"),
                                                      ("qdot", qdot_reference, "reg_sign")])
def test_one_update_equals_the_hand_written_step(name, reference, mutation):
    algo, agent = _trained(name, steps=5)  # away from the initialisation
    b = _batch(1)
    new, _ = jax.jit(algo.update)(agent, b)
    got = _updated(agent, new)
    want = reference(agent, b)
    for part in want:
        assert _close(got[part], want[part]), part
    wrong = reference(agent, b, mutate=mutation)
    assert not all(_close(got[p], wrong[p]) for p in want), f"the {mutation} mutation went unnoticed"


@pytest.mark.fast
def test_bc_update_equals_the_hand_written_step():
    algo, agent = _trained("bc", steps=5)
    b = _batch(2)
    new, _ = jax.jit(algo.update)(agent, b)

    def nll(p):
        mean, log_std = agent.actor.apply_fn(p, b["observations"])
        return -jnp.mean(_log_normal(mean, log_std, b["actions"]))

    assert _close(new.actor.params, _step(agent.actor, nll)[0])
    assert not _close(new.actor.params, _step(agent.actor, lambda p: -nll(p))[0])


def td3bc_reference(agent, b, mutate=None):
    """TD3+BC (Fujimoto & Gu 2021): clipped double-Q TD with target-policy smoothing, then (every
    policy_delay steps) the actor on -lambda Q(s, pi(s)) + ||pi(s) - a||^2 with lambda =
    alpha / mean|Q|, then Polyak updates of both targets."""
    cfg = agent.config
    norm = lambda o: (o - agent.obs_mean) / agent.obs_std
    s, s2, a = norm(b["observations"]), norm(b["next_observations"]), b["actions"]
    _, k_noise = jax.random.split(agent.rng)
    noise = jnp.clip(cfg.policy_noise * jax.random.normal(k_noise, a.shape), -cfg.noise_clip, cfg.noise_clip)
    a2 = jnp.clip(agent.actor.apply_fn(agent.target_actor_params, s2) + noise, -1, 1)
    y = b["rewards"] + cfg.discount * b["masks"] * jnp.min(agent.critic.apply_fn(agent.target_critic_params, s2, a2), 0)
    q_params, _ = _step(agent.critic, lambda p: jnp.sum(jnp.mean((agent.critic.apply_fn(p, s, a) - y[None]) ** 2, -1)))
    assert int(agent.step + 1) % cfg.policy_delay == 0  # this step updates the actor

    def actor_loss(p):
        pi = agent.actor.apply_fn(p, s)
        q = agent.critic.apply_fn(q_params, s, pi)[0]
        lam = jax.lax.stop_gradient(cfg.alpha / jnp.mean(jnp.abs(q)))
        return (1.0 if mutate != "q_sign" else -1.0) * -lam * jnp.mean(q) + jnp.mean((pi - a) ** 2)

    pi_params, _ = _step(agent.actor, actor_loss)
    rate = cfg.target_update_rate
    return {"critic": q_params, "actor": pi_params, "target": _polyak(q_params, agent.target_critic_params, rate),
            "target_actor": _polyak(pi_params, agent.target_actor_params, rate)}


@pytest.mark.fast
def test_td3bc_update_equals_the_hand_written_step():
    algo, agent = _trained("td3bc", steps=5)
    b = _batch(4)
    new, _ = jax.jit(algo.update)(agent, b)
    got = {"critic": new.critic.params, "actor": new.actor.params, "target": new.target_critic_params,
           "target_actor": new.target_actor_params}
    want = td3bc_reference(agent, b)
    for part in want:
        assert _close(got[part], want[part]), part
    assert not _close(got["actor"], td3bc_reference(agent, b, mutate="q_sign")["actor"])


#: The losses each algorithm must lower when it trains on one fixed batch. (The AWR losses of IQL
#: and Q-DOT are left out: their weights grow as the advantages sharpen, so the loss may rise;
#: their steps are compared with the hand-written references above instead.)
DECREASING = {"iql": ("value_loss", "critic_loss"),
              "qdot": ("value_loss", "critic_loss"),
              "advw": ("value_loss", "critic_loss", "disc_loss"),
              "bc": ("actor_loss",), "pbc": ("actor_loss",)}


@pytest.mark.fast
@pytest.mark.parametrize("name", DECREASING)
def test_losses_decrease_on_a_fixed_batch(name):
    extra = dict(disc_hidden_dims=(32, 32), warmup_steps=0) if name == "advw" else {}
    algo, agent = _make(name, **extra)
    if algo.fit_data is not None:
        from qdot.data.transitions import Transitions

        b = _batch(3)
        agent = algo.fit_data(agent, Transitions(*(np.asarray(b[k]) for k in (
            "observations", "actions", "rewards", "masks", "next_observations")), dones_float=np.zeros(B)))
    b = _batch(3)
    up = jax.jit(algo.update)
    history = []
    for _ in range(60):
        agent, m = up(agent, b)
        history.append({k: float(v) for k, v in m.items()})
    for key in DECREASING[name]:
        first = np.mean([h[key] for h in history[:5]])
        last = np.mean([h[key] for h in history[-5:]])
        assert last < first, (key, first, last)


@pytest.mark.fast
@pytest.mark.parametrize("name", ["iql", "qdot", "bc", "advw"])
def test_act_is_the_policy_mean_computed_directly(name):
    """act(s) = tanh(W_out relu(W_2 relu(W_1 s + b_1) + b_2) + b_out) on a trained agent."""
    extra = dict(disc_hidden_dims=(32, 32)) if name == "advw" else {}
    algo, agent = _trained(name, steps=30, **extra)
    p = agent.actor.params["params"]
    s = np.asarray(_batch(9)["observations"], np.float64)
    h = s
    for layer in ("Dense_0", "Dense_1"):
        h = np.maximum(h @ np.asarray(p["MLP_0"][layer]["kernel"], np.float64) + np.asarray(p["MLP_0"][layer]["bias"]), 0)
    mean = np.tanh(h @ np.asarray(p["Dense_0"]["kernel"], np.float64) + np.asarray(p["Dense_0"]["bias"]))
    got = np.asarray(algo.act(agent, jnp.asarray(s, jnp.float32)))
    np.testing.assert_allclose(got, mean, rtol=1e-4, atol=1e-5)
    assert np.abs(got).max() > 0.05  # a trained, non-degenerate policy
