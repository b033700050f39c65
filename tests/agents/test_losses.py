"""Every loss against values computed by hand."""

import jax.numpy as jnp
import numpy as np
import pytest

from qdot.agents import losses
from qdot.networks.policy import gaussian_log_prob

pytestmark = pytest.mark.fast


def test_expectile_loss_hand_values():
    # u = [-1, 2, 0.5], tau = 0.7: weights [0.3, 0.7, 0.7] -> [0.3*1, 0.7*4, 0.7*0.25] = [0.3, 2.8, 0.175]
    u = jnp.array([-1.0, 2.0, 0.5])
    assert float(losses.expectile_loss(u, 0.7)) == pytest.approx((0.3 + 2.8 + 0.175) / 3, rel=1e-6)
    # tau = 0.5 is half the squared error
    assert float(losses.expectile_loss(u, 0.5)) == pytest.approx(0.5 * (1 + 4 + 0.25) / 3, rel=1e-6)


def test_expectile_loss_is_asymmetric():
    assert float(losses.expectile_loss(jnp.array([1.0]), 0.9)) == pytest.approx(0.9)
    assert float(losses.expectile_loss(jnp.array([-1.0]), 0.9)) == pytest.approx(0.1)


def test_td_target_and_loss_hand_values():
    r, m, v = jnp.array([1.0, 2.0]), jnp.array([1.0, 0.0]), jnp.array([10.0, 10.0])
    y = losses.td_target(r, m, v, 0.9)
    np.testing.assert_allclose(y, [1.0 + 9.0, 2.0])  # terminal row: no bootstrap
    qs = jnp.array([[9.0, 3.0], [10.0, 0.0]])  # two heads
    # head 1: ((9-10)^2 + (3-2)^2)/2 = 1 ; head 2: ((10-10)^2 + (0-2)^2)/2 = 2 ; sum = 3
    assert float(losses.td_loss(qs, y)) == pytest.approx(3.0)


def test_awr_weights_and_clipping():
    adv = jnp.array([0.0, 0.5, -1.0, 10.0])
    w = losses.awr_weights(adv, beta=2.0)
    np.testing.assert_allclose(w, [1.0, np.e, np.exp(-2.0), 100.0], rtol=1e-6)  # exp(20) clipped at 100
    w = losses.awr_weights(adv, beta=2.0, max_weight=2.0)
    np.testing.assert_allclose(w, [1.0, 2.0, np.exp(-2.0), 2.0], rtol=1e-6)


def test_awr_loss_hand_values():
    w, lp = jnp.array([1.0, 2.0]), jnp.array([-1.0, -3.0])
    assert float(losses.awr_loss(w, lp)) == pytest.approx(-(1 * -1 + 2 * -3) / 2)


def test_gaussian_log_prob_hand_value():
    # N(x=1; mu=0, sigma=e^0.5) in 1-D: -0.5 * (1/e) - 0.5 - 0.5 log(2 pi)
    lp = gaussian_log_prob(jnp.array([[0.0]]), jnp.array([[0.5]]), jnp.array([[1.0]]))
    assert float(lp[0]) == pytest.approx(-0.5 * np.exp(-1.0) - 0.5 - 0.5 * np.log(2 * np.pi), rel=1e-6)


def test_psi_objective_hand_values():
    a = jnp.array([[0.0, 0.0], [1.0, 1.0]])
    t = jnp.array([[0.3, 0.4], [1.0, 0.0]])  # ||a - T||^2 = [0.25, 1.0]
    q_t = jnp.array([2.0, 4.0])
    np.testing.assert_allclose(losses.squared_transport_cost(a, t), [0.25, 1.0], rtol=1e-6)
    # mean(Q - alpha * c) with alpha = 2: ((2 - 0.5) + (4 - 2)) / 2 = 1.75
    assert float(losses.psi_objective(q_t, a, t, 2.0)) == pytest.approx(1.75)
