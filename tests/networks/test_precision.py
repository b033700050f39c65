"""The bf16 matmul option: products equal fp32 products of the bf16-rounded operands, gradients
follow the documented rule, and the option changes results by rounding only."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qdot.networks.potentials import ICNNPotential, identity_init, transport
from qdot.networks.precision import MIN_BF16_WIDTH, TRANSPOSE_BLOCK, bf16_matmul, matmul, transposed_copy

pytestmark = pytest.mark.fast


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


def _vjp_case(seed, batch, inner, outer):
    """Random x (batch, inner), w (inner, outer), cotangent g, and bf16_matmul's (dx, dw) for them."""
    rng = np.random.default_rng(seed)
    x, w, g = (jnp.asarray(rng.normal(size=s), jnp.float32) for s in ((batch, inner), (inner, outer), (batch, outer)))
    return x, w, g, *jax.vjp(bf16_matmul, x, w)[1](g)


def test_gradients_follow_the_rule():
    x, w, g, dx, dw = _vjp_case(2, 8, 32, 24)
    np.testing.assert_allclose(np.asarray(dx), _round(g) @ _round(w).T, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(dw), _round(x).T @ _round(g), rtol=1e-5, atol=1e-5)
    # the rule differs from fp32 gradients by rounding only
    assert 1e-4 < np.abs(np.asarray(dw) - np.asarray(x).T @ np.asarray(g)).max() < 0.2


def test_narrow_gradients_are_fp32_products():
    x, w, g, dx, dw = _vjp_case(4, 8, 32, 3)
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

