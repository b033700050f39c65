"""Each Q-DOT option the README shows takes effect (qdot.agents.qdot.QDOTConfig, common.ValueLearningConfig).

* ``reuse_transport``, ``advantage_critic="target"``, ``clip_transport``: from one pre-update agent, the
  update with the option makes the policy step written here from eq. (pi) with the option's variant
  (the T the policy regresses on, the Q of the advantage, T clipped to the action box), and not the
  default update's step; V, Q, psi and the target critic stay bit-identical to the default's. The
  reference is written as in ``test_agent_reference.py`` (jax.grad and a plain Optax step, the losses
  written here, not imported from ``qdot.agents.losses``); that file checks V, Q and psi's steps.
* ``matmul_dtype="bfloat16"``: every network of the agent (critic, value, actor, psi) calls the bf16
  product of :mod:`qdot.networks.precision` (none does in fp32), and a few updates move every
  network's parameters away from the fp32 run's, by bf16 rounding only.

All cases are compiled in one function (and their references in another): the options are static,
so each would otherwise compile an update of its own.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from qdot import agents
from qdot.networks import precision

pytestmark = pytest.mark.fast

OBS, ACT, B = 7, 3, 32
#: Small networks; psi's learning rate is raised so that one psi step moves T measurably (the
#: reuse_transport variant regresses on the T before that step).
SMALL = dict(hidden_dims=(32, 32), psi_hidden_dims=(32, 32), psi_lr=3e-3)


def _batch(seed=0, low=-0.95, high=0.95):
    rng = np.random.default_rng(seed)
    return {"observations": jnp.asarray(rng.normal(size=(B, OBS)), jnp.float32),
            "actions": jnp.asarray(rng.uniform(low, high, (B, ACT)), jnp.float32),
            "rewards": jnp.asarray(rng.normal(size=B), jnp.float32),
            "masks": jnp.asarray((rng.uniform(size=B) > 0.2), jnp.float32),
            "next_observations": jnp.asarray(rng.normal(size=(B, OBS)), jnp.float32)}


def _create(matmul_dtype="float32"):
    algo = agents.get("qdot")
    cfg = dataclasses.replace(algo.config_cls(), **SMALL, matmul_dtype=matmul_dtype)
    return algo.create(cfg, OBS, ACT, 0, 1000)


def _with(agent, **options):
    """The same agent (same parameters, optimiser states, rng) with the options set."""
    return agent.replace(config=dataclasses.replace(agent.config, **options))


def _off_the_box(agent, seed=0, scale=0.1):
    """The agent with psi's parameters perturbed (as in tests/networks/test_potentials.py) so that
    T(s, a) leaves the action box on some rows (a quarter of them here) and moves by about 0.15."""
    leaves, tree = jax.tree_util.tree_flatten(agent.psi.params)
    keys = jax.random.split(jax.random.PRNGKey(seed + 100), len(leaves))
    leaves = [x + scale * jax.random.normal(k, x.shape) for x, k in zip(leaves, keys)]
    return agent.replace(psi=agent.psi.replace(params=jax.tree_util.tree_unflatten(tree, leaves)))


#: The options of each case.
CASES = {"default": {}, "reuse": {"reuse_transport": True}, "target": {"advantage_critic": "target"},
         "clip": {"clip_transport": True}}


@jax.jit
def _updates(agent, b):
    """The agent's update in every case, compiled once (the cases share V, Q and psi's steps)."""
    update = agents.get("qdot").update
    return {case: update(_with(agent, **options), b) for case, options in CASES.items()}


# --- the reference step, from the equations -------------------------------------------------------

def _step(state, loss):
    """One plain Optax step of a TrainState's parameters on ``loss(params)``."""
    grads = jax.grad(loss)(state.params)
    updates, _ = state.tx.update(grads, state.opt_state, state.params)
    return optax.apply_updates(state.params, updates)


def _log_normal(mean, log_std, x):
    return jnp.sum(-0.5 * ((x - mean) / jnp.exp(log_std)) ** 2 - log_std - 0.5 * jnp.log(2 * jnp.pi), -1)


def _transported(agent, psi_params, b):
    """T(s, a) = grad_a psi(s, a)."""
    return jax.grad(lambda act: jnp.sum(agent.psi.apply_fn(psi_params, b["observations"], act)))(b["actions"])


def _reference_policy(agent, b, new, reuse_transport=False, advantage_critic="online", clip_transport=False):
    """Eq. (pi) with the options' variants, written out (``new``: the agent after V, Q and psi's steps):

    T   = grad_a psi_before(s, a) if reuse_transport else grad_a psi_after(s, a)
    T   = clip(T, -1, 1) if clip_transport
    A   = min_k Q_k(s, T) - V_new(s), Q = Q_theta after its step (online) or Q_hat before the step (target)
    pi <- Adam step on -E[min(exp(beta A), 100) log pi(T | s)]

    Returns the new policy parameters, the policy loss at the pre-update parameters, A and T."""
    cfg, s = agent.config, b["observations"]
    t = _transported(agent, agent.psi.params if reuse_transport else new.psi.params, b)
    if clip_transport:
        t = jnp.clip(t, -1.0, 1.0)
    q_params = {"online": new.critic.params, "target": agent.target_critic_params}[advantage_critic]
    adv = jnp.min(agent.critic.apply_fn(q_params, s, t), axis=0) - agent.value.apply_fn(new.value.params, s)
    w = jnp.minimum(jnp.exp(cfg.beta * adv), cfg.max_weight)

    def actor_loss(p):
        mean, log_std = agent.actor.apply_fn(p, s)
        return -jnp.mean(w * _log_normal(mean, log_std, t))

    return {"actor": _step(agent.actor, actor_loss), "actor_loss": actor_loss(agent.actor.params),
            "adv": adv, "t": t}


@jax.jit
def _references(agent, b, new):
    """The reference policy step of every case, on the V, Q and psi of the default update ``new`` (the
    options must leave those bit-identical, which the tests check; test_agent_reference.py checks
    them against eqs. v, q and psi). The agent's config is the default: the options are the
    reference's own arguments, so that a reference never reads the option it checks from the config."""
    return {case: _reference_policy(agent, b, new, **options) for case, options in CASES.items()}


@pytest.fixture(scope="module")
def run():
    """A default fp32 agent at initialisation and after 5 updates; from the trained agent with psi
    perturbed so that T leaves the action box (``pre``), on actions in [-0.99, 0.99], each case's
    update and reference."""
    init = agent = _create()
    for i in range(5):
        agent = _updates(agent, _batch(100 + i))["default"][0]
    pre, b = _off_the_box(agent), _batch(1, low=-0.99, high=0.99)
    updates = _updates(pre, b)
    return {"init": init, "trained": agent, "pre": pre, "updates": updates,
            "refs": _references(pre, b, updates["default"][0])}


def _parts(new):
    return {"value": new.value.params, "critic": new.critic.params, "psi": new.psi.params,
            "actor": new.actor.params, "target": new.target_critic_params}


def _flat(tree):
    return np.concatenate([np.ravel(np.asarray(x, np.float64)) for x in jax.tree_util.tree_leaves(tree)])


def _step_gap(old, a, b):
    """||(a - old) - (b - old)|| / ||b - old||: how far step a is from step b, relative to step b."""
    da, db = _flat(a) - _flat(old), _flat(b) - _flat(old)
    return float(np.linalg.norm(da - db) / np.linalg.norm(db))


def _close(tree_a, tree_b, rtol=2e-5, atol=2e-6):
    la, lb = jax.tree_util.tree_leaves(tree_a), jax.tree_util.tree_leaves(tree_b)
    assert len(la) == len(lb)
    return all(np.allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol) for x, y in zip(la, lb))


def _identical(tree_a, tree_b):
    la, lb = jax.tree_util.tree_leaves(tree_a), jax.tree_util.tree_leaves(tree_b)
    return len(la) == len(lb) and all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb))


def _matches_reference(run, case):
    (new, metrics), want = run["updates"][case], run["refs"][case]
    assert _close(new.actor.params, want["actor"]), case
    np.testing.assert_allclose(float(metrics["actor_loss"]), float(want["actor_loss"]), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(float(metrics["adv_mean"]), float(jnp.mean(want["adv"])), rtol=1e-5, atol=1e-6)


def _check_variant(run, case):
    """The option's update makes the reference's policy step for it, and differs from the default
    update in the policy step only: its step is 50x closer to the reference's than the default's is,
    and the default's is measurably different (1e-3 of the step). Returns both updates' metrics."""
    _matches_reference(run, case)
    (new, metrics), (base, metrics_base) = run["updates"][case], run["updates"]["default"]
    old, want = run["pre"].actor.params, run["refs"][case]["actor"]
    gap_to_default = _step_gap(old, base.actor.params, want)
    assert gap_to_default > 1e-3, gap_to_default
    assert _step_gap(old, new.actor.params, want) < 0.02 * gap_to_default
    assert abs(float(metrics["actor_loss"]) - float(metrics_base["actor_loss"])) > 1e-4 * abs(
        float(metrics_base["actor_loss"]))
    for part in ("value", "critic", "psi", "target"):
        assert _identical(_parts(new)[part], _parts(base)[part]), part
    return metrics, metrics_base


def test_reference_is_the_default_update(run):
    """The reference without options is the default update's policy step (so that the variants below
    are compared against a reference that can match)."""
    _matches_reference(run, "default")


def test_reuse_transport_regresses_on_the_transport_before_the_psi_step(run):
    _check_variant(run, "reuse")
    # the two T differ: the psi step moved the map
    assert float(jnp.max(jnp.abs(run["refs"]["reuse"]["t"] - run["refs"]["default"]["t"]))) > 1e-4


def test_target_advantage_critic_uses_the_target_critic(run):
    metrics, metrics_default = _check_variant(run, "target")
    assert abs(float(metrics["adv_mean"]) - float(metrics_default["adv_mean"])) > 1e-3


def test_clip_transport_regresses_on_the_transport_clipped_to_the_box(run):
    metrics, metrics_default = _check_variant(run, "clip")
    frac = float(metrics["transport_outside_frac"])
    assert 0.1 < frac < 0.9 and frac == float(metrics_default["transport_outside_frac"]), frac
    # the clipped run regressed on targets in the box, the default one on targets outside it
    clipped, unclipped = run["refs"]["clip"]["t"], run["refs"]["default"]["t"]
    assert float(jnp.max(jnp.abs(clipped))) <= 1.0 < float(jnp.max(jnp.abs(unclipped)))
    np.testing.assert_array_equal(np.asarray(clipped), np.clip(np.asarray(unclipped), -1.0, 1.0))


# --- matmul_dtype ------------------------------------------------------------------------------------

NETWORKS = ("critic", "value", "actor", "psi")


def _network_inputs(name, b):
    s, a = b["observations"], b["actions"]
    return (s, a) if name in ("critic", "psi") else (s,)


@pytest.mark.parametrize("matmul_dtype", ["float32", "bfloat16"])
def test_matmul_dtype_reaches_every_network(monkeypatch, matmul_dtype):
    """With bfloat16, each network's forward pass calls precision.bf16_matmul on its hidden products
    (32 x 32 here); with float32 none does."""
    calls = []
    original = precision.bf16_matmul

    def spy(x, w):
        calls.append((x.shape[-1], w.shape[-1]))
        return original(x, w)

    monkeypatch.setattr(precision, "bf16_matmul", spy)
    agent, b = _create(matmul_dtype), _batch(0)
    for name in NETWORKS:
        state = getattr(agent, name)
        calls.clear()
        # a fresh function each time, so that no cached trace hides the calls
        jaxpr = jax.make_jaxpr(lambda p, *x: state.apply_fn(p, *x))(state.params, *_network_inputs(name, b))
        if matmul_dtype == "bfloat16":
            assert (32, 32) in calls, (name, calls)
            assert "bf16[" in str(jaxpr), name
        else:
            assert calls == [], (name, calls)
            assert "bf16[" not in str(jaxpr), name


def test_bf16_updates_differ_from_fp32_by_rounding_only(run):
    """Five updates from the same initialisation on the same batches: every network's parameters
    differ from the fp32 run's (the option is not ignored), by much less than the steps themselves
    (rounding, not a different algorithm). The networks are coupled (psi and the policy learn from
    Q), so that one network's parameters differ does not show that its own products are bf16: the
    test above checks each network's products."""
    bf16 = _create("bfloat16")
    assert _identical(_parts(bf16), _parts(run["init"]))  # the same initialisation
    update = jax.jit(agents.get("qdot").update)
    for i in range(5):
        bf16, _ = update(bf16, _batch(100 + i))
    for name in NETWORKS:
        old, p16, p32 = (getattr(a, name).params for a in (run["init"], bf16, run["trained"]))
        assert not _identical(p16, p32), name
        gap = _step_gap(old, p16, p32)
        assert 0 < gap < 0.2, (name, gap)
