"""AdvW's faster step computes what the straightforward one computes (to float32 round-off), and the
twin critic's split-heads evaluation equals the batched one.

The reference below is AdvW's update as it was written before the speed-up: the discriminator steps in
a ``lax.scan``, each recomputing the actor's Gaussian at s. The current update computes the Gaussian
once and unrolls the steps; with the same keys, every parameter must agree after several updates."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qdot.agents import advw, common
from qdot.networks.critics import DoubleCritic
from qdot.networks.policy import sample_squashed

SMALL = dict(hidden_dims=(32, 32), disc_hidden_dims=(48, 48))


def reference_update(agent, batch):
    """AdvW's update with one actor pass per discriminator step inside a lax.scan (the old code)."""
    cfg = agent.config
    s, a = batch["observations"], batch["actions"]
    rng, k_disc, k_pi = jax.random.split(agent.rng, 3)
    target_q_min = jnp.min(agent.critic.apply_fn(agent.target_critic_params, s, a), axis=0)
    value, v_info = common.value_update(agent.value, target_q_min, batch, cfg.expectile)
    critic, c_info = common.critic_update(agent.critic, value, batch, cfg.discount)

    def disc_step(disc, key):
        k1, k2 = jax.random.split(key)
        mu, log_std = agent.actor.apply_fn(agent.actor.params, s)
        a_pi = jax.lax.stop_gradient(sample_squashed(mu, log_std, k1)[0])
        u = jax.random.uniform(k2, (a.shape[0], 1))
        a_hat = u * a_pi + (1.0 - u) * a

        def loss_fn(p):
            w1 = advw.w1_estimate(disc, p, s, a_pi, a)
            return -w1 + advw.gradient_penalty(disc, p, s, a_hat, cfg.gp_weight), w1

        (loss, w1), g = jax.value_and_grad(loss_fn, has_aux=True)(disc.params)
        return disc.apply_gradients(grads=g), (loss, w1)

    disc, (d_loss, _) = jax.lax.scan(disc_step, agent.disc, jax.random.split(k_disc, cfg.disc_steps))
    warm = agent.step < cfg.warmup_steps

    def actor_loss(p):
        mu, log_std = agent.actor.apply_fn(p, s)
        a_pi = sample_squashed(mu, log_std, k_pi)[0]
        w1 = advw.w1_estimate(disc, disc.params, s, a_pi, a)
        q = jnp.mean(jnp.min(critic.apply_fn(critic.params, s, a_pi), axis=0))
        return jnp.where(warm, 0.0, -q) + cfg.alpha * w1, (w1, q)

    (a_loss, (w1, q_pi)), g = jax.value_and_grad(actor_loss, has_aux=True)(agent.actor.params)
    actor = agent.actor.apply_gradients(grads=g)
    target = common.polyak(critic.params, agent.target_critic_params, cfg.target_update_rate)
    agent = agent.replace(actor=actor, critic=critic, target_critic_params=target, value=value, disc=disc,
                          step=agent.step + 1, rng=rng)
    return agent, {**v_info, **c_info, "disc_loss": d_loss[-1], "w1": w1, "actor_loss": a_loss, "q_pi": q_pi}


def _batches(n, size=64, obs=11, act=3):
    rng = np.random.default_rng(0)
    for _ in range(n):
        yield {"observations": jnp.asarray(rng.normal(size=(size, obs)), jnp.float32),
               "actions": jnp.asarray(rng.uniform(-0.95, 0.95, (size, act)), jnp.float32),
               "rewards": jnp.asarray(rng.normal(size=size), jnp.float32),
               "masks": jnp.ones(size, jnp.float32),
               "next_observations": jnp.asarray(rng.normal(size=(size, obs)), jnp.float32)}


@pytest.mark.fast
@pytest.mark.parametrize("warmup_steps", [0, 100])
def test_advw_update_matches_the_reference(warmup_steps):
    cfg = advw.AdvWConfig(**SMALL, warmup_steps=warmup_steps)
    new = ref = advw.create(cfg, 11, 3, 0, 1000)
    fast, slow = jax.jit(advw.update), jax.jit(reference_update)
    for batch in _batches(6):
        new, m_new = fast(new, batch)
        ref, m_ref = slow(ref, batch)
    for key in m_ref:
        np.testing.assert_allclose(m_new[key], m_ref[key], rtol=1e-5, atol=1e-6, err_msg=key)
    leaves_new, leaves_ref = jax.tree_util.tree_leaves(new), jax.tree_util.tree_leaves(ref)
    assert len(leaves_new) == len(leaves_ref)
    for x, y in zip(leaves_new, leaves_ref):
        np.testing.assert_allclose(np.asarray(x, np.float64), np.asarray(y, np.float64), rtol=1e-5, atol=1e-6)
    # the discriminator learned something in these steps: the comparison is not between two no-ops
    moved = jax.tree_util.tree_leaves(jax.tree_util.tree_map(
        lambda p, q: jnp.max(jnp.abs(p - q)), new.disc.params, advw.create(cfg, 11, 3, 0, 1000).disc.params))
    assert max(float(m) for m in moved) > 1e-4


@pytest.mark.fast
def test_the_comparison_fails_on_different_noise():
    """The tolerance is sharp enough to catch a mistake in the noise (e.g. a draw shared by the
    discriminator steps): the same update with other random draws is far outside it."""
    cfg = advw.AdvWConfig(**SMALL, warmup_steps=0)
    agent = advw.create(cfg, 11, 3, 0, 1000)
    batch = next(_batches(1))
    new = jax.jit(advw.update)(agent, batch)[0]
    other = jax.jit(reference_update)(agent.replace(rng=jax.random.PRNGKey(123)), batch)[0]
    kernel = lambda ag: np.asarray(ag.disc.params["params"]["MLP_0"]["Dense_0"]["kernel"])
    assert not np.allclose(kernel(new), kernel(other), rtol=1e-5, atol=1e-6)


@pytest.mark.fast
def test_split_heads_equal_the_batched_heads():
    s = jax.random.normal(jax.random.PRNGKey(1), (64, 11))
    a = jax.random.uniform(jax.random.PRNGKey(2), (64, 3), minval=-1, maxval=1)
    batched, split = DoubleCritic((32, 32)), DoubleCritic((32, 32), split_heads=True)
    params = batched.init(jax.random.PRNGKey(0), s[:1], a[:1])
    p_split = split.init(jax.random.PRNGKey(0), s[:1], a[:1])
    for x, y in zip(jax.tree_util.tree_leaves(params), jax.tree_util.tree_leaves(p_split)):
        np.testing.assert_array_equal(x, y)  # same parameter tree, same initial values

    def outputs(module):
        q = module.apply(params, s, a)
        g_params = jax.grad(lambda p: jnp.sum(module.apply(p, s, a) ** 2))(params)
        g_actions = jax.grad(lambda x: jnp.sum(jnp.min(module.apply(params, s, x), axis=0)))(a)
        return q, g_params, g_actions

    (q_b, gp_b, ga_b), (q_s, gp_s, ga_s) = jax.jit(lambda: outputs(batched))(), jax.jit(lambda: outputs(split))()
    assert q_b.shape == q_s.shape == (2, 64)
    np.testing.assert_array_equal(q_b, q_s)
    assert not np.allclose(q_s[0], q_s[1])  # two different heads
    for x, y in zip(jax.tree_util.tree_leaves(gp_b), jax.tree_util.tree_leaves(gp_s)):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ga_b, ga_s, rtol=1e-5, atol=1e-6)
