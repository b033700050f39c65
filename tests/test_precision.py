"""The bf16 matmul option: products equal fp32 products of the bf16-rounded operands, gradients
follow the documented rule, and the option changes results by rounding only."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qdot.networks.potentials import ICNNPotential, identity_init, transport
from qdot.networks.precision import MIN_BF16_WIDTH, TRANSPOSE_BLOCK, bf16_matmul, matmul, transposed_copy


def _round(x):
    return np.asarray(jnp.asarray(x).astype(jnp.bfloat16).astype(jnp.float32), np.float64)


def test_product_is_the_exact_product_of_rounded_operands():
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.normal(size=(8, 32)), jnp.float32)
    w = jnp.asarray(rng.normal(size=(32, 24)), jnp.float32)
    # bf16 x bf16 products are exact in fp32; only the fp32 accumulation order can differ
    np.testing.assert_allclose(np.asarray(bf16_matmul(x, w)), _round(x) @ _round(w), rtol=1e-5, atol=1e-5)
    # and they differ from the fp32 product by the rounding of the operands (about 2^-8 relative)
    err = np.abs(np.asarray(bf16_matmul(x, w)) - np.asarray(x @ w)).max()
    assert 1e-4 < err < 0.2


def test_narrow_products_stay_fp32():
    rng = np.random.default_rng(1)
    x = jnp.asarray(rng.normal(size=(8, 32)), jnp.float32)
    w = jnp.asarray(rng.normal(size=(32, MIN_BF16_WIDTH - 1)), jnp.float32)
    np.testing.assert_array_equal(np.asarray(bf16_matmul(x, w)), np.asarray(x @ w))


def test_gradients_follow_the_rule():
    rng = np.random.default_rng(2)
    x = jnp.asarray(rng.normal(size=(8, 32)), jnp.float32)
    w = jnp.asarray(rng.normal(size=(32, 24)), jnp.float32)
    g = jnp.asarray(rng.normal(size=(8, 24)), jnp.float32)
    dx, dw = jax.vjp(bf16_matmul, x, w)[1](g)
    np.testing.assert_allclose(np.asarray(dx), _round(g) @ _round(w).T, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(dw), _round(x).T @ _round(g), rtol=1e-5, atol=1e-5)
    # the rule differs from fp32 gradients by rounding only
    assert 1e-4 < np.abs(np.asarray(dw) - np.asarray(x).T @ np.asarray(g)).max() < 0.2


def test_narrow_gradients_are_fp32_products():
    rng = np.random.default_rng(4)
    x = jnp.asarray(rng.normal(size=(8, 32)), jnp.float32)
    w = jnp.asarray(rng.normal(size=(32, 3)), jnp.float32)
    g = jnp.asarray(rng.normal(size=(8, 3)), jnp.float32)
    dx, dw = jax.vjp(bf16_matmul, x, w)[1](g)
    np.testing.assert_allclose(np.asarray(dx), np.asarray(g) @ np.asarray(w).T, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(np.asarray(dw), np.asarray(x).T @ np.asarray(g), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("shape", [(5, 3), (7, TRANSPOSE_BLOCK), (9, 2 * TRANSPOSE_BLOCK + 5), (2, 6, 70)])
def test_transposed_copy_is_the_transpose(shape):
    m = jnp.asarray(np.random.default_rng(5).normal(size=shape), jnp.float32)
    np.testing.assert_array_equal(np.asarray(jax.jit(transposed_copy)(m)), np.swapaxes(np.asarray(m), -1, -2))


def test_second_order_gradient_matches_fp32_to_rounding():
    """Q-DOT's psi step differentiates through a gradient: d/dw of <v, d/dx f(x @ w)> keeps the rule
    at the second order and stays within bf16 rounding of the fp32 value."""
    rng = np.random.default_rng(6)
    x = jnp.asarray(rng.normal(size=(16, 32)), jnp.float32)
    w = jnp.asarray(rng.normal(size=(32, 32)) / 6, jnp.float32)
    v = jnp.asarray(rng.normal(size=(16, 32)), jnp.float32)

    def second(mm):
        inner = lambda w_, x_: jnp.sum(jnp.tanh(mm(x_, w_)) ** 2)  # noqa: E731
        return jax.grad(lambda w_: jnp.sum(v * jax.grad(inner, argnums=1)(w_, x)))(w)

    got, ref = np.asarray(second(bf16_matmul)), np.asarray(second(jnp.matmul))
    rel = np.abs(got - ref).max() / np.abs(ref).max()
    assert 1e-4 < rel < 0.05


def test_bad_dtype_is_rejected():
    with pytest.raises(ValueError, match="bfloat16"):
        matmul(jnp.ones((2, 2)), jnp.ones((2, 2)), "float16")


def test_bf16_potential_stays_convex_and_close_to_fp32():
    """Convexity holds by construction at either precision: T is monotone, <T(a)-T(b), a-b> >= 0; and
    the identity part of T is exact because the input terms stay fp32."""
    rng = np.random.default_rng(3)
    s = jnp.asarray(rng.normal(size=(64, 11)), jnp.float32)
    a, b = (jnp.asarray(rng.uniform(-1, 1, (64, 3)), jnp.float32) for _ in range(2))
    f32, bf = ICNNPotential((64, 64)), ICNNPotential((64, 64), matmul_dtype="bfloat16")
    params = identity_init(f32.init(jax.random.PRNGKey(0), s, a))
    # push the hidden layers away from their tiny init so that the bf16 products matter
    params = jax.tree_util.tree_map(lambda p: p * 30.0 if p.ndim == 2 and p.shape[0] == 64 else p, params)
    t_bf = lambda x: transport(bf.apply, params, s, x)  # noqa: E731
    assert float(jnp.min(jnp.sum((t_bf(a) - t_bf(b)) * (a - b), axis=-1))) >= -1e-5
    diff = np.abs(np.asarray(t_bf(a)) - np.asarray(transport(f32.apply, params, s, a)))
    assert 0 < diff.max() < 0.05


#: (observation, action) sizes of the supported tasks: halfcheetah/walker2d, antmaze, kitchen. Their
#: first layers (17 to 68 inputs) are wide enough for bf16, unlike hopper's (11, 14).
TASK_SHAPES = [(17, 6), (29, 8), (59, 9)]


@pytest.mark.parametrize("algo_name,shape", [("iql", s) for s in TASK_SHAPES] + [("qdot", (17, 6))])
def test_bf16_update_runs_at_every_task_shape(algo_name, shape):
    """A compiled bf16 update executes at the tasks' shapes. Regression: a transpose of a matrix with
    fewer than two column blocks was folded into its product, and XLA's CPU runtime refused the
    resulting bf16 product (UNIMPLEMENTED: DotThunk BF16 x BF16 = F32) on halfcheetah shapes."""
    import dataclasses

    from qdot import agents
    from qdot.training import loop

    algo = agents.get(algo_name)
    obs_dim, act_dim = shape
    cfg = dataclasses.replace(algo.Config(), matmul_dtype="bfloat16")
    agent = algo.create(cfg, obs_dim, act_dim, 0, 100)
    rng = np.random.default_rng(7)
    n = 512
    data = {"observations": rng.normal(size=(n, obs_dim)), "actions": rng.uniform(-1, 1, (n, act_dim)),
            "rewards": rng.normal(size=n), "masks": np.ones(n), "next_observations": rng.normal(size=(n, obs_dim))}
    data = {k: jnp.asarray(v, jnp.float32) for k, v in data.items()}
    batch = loop.sample_batch(data, jax.random.PRNGKey(0), 256)
    agent, metrics = jax.jit(algo.update)(agent, batch)
    assert all(np.isfinite(float(v)) for v in jax.tree_util.tree_leaves(metrics))
