"""Value networks: V(s), Q(s, a) and IQL's twin critic (two independent heads)."""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp
from flax import linen as nn

from qdot.networks.mlp import MLP
from qdot.networks.precision import MatmulDtype


class ValueCritic(nn.Module):
    """V_phi(s): an MLP with a scalar output."""

    hidden_dims: Sequence[int]
    matmul_dtype: MatmulDtype = "float32"

    @nn.compact
    def __call__(self, observations: jnp.ndarray) -> jnp.ndarray:
        return MLP((*self.hidden_dims, 1), matmul_dtype=self.matmul_dtype)(observations).squeeze(-1)


class Critic(nn.Module):
    """Q_theta(s, a): an MLP on concat(s, a) with a scalar output."""

    hidden_dims: Sequence[int]
    matmul_dtype: MatmulDtype = "float32"

    @nn.compact
    def __call__(self, observations: jnp.ndarray, actions: jnp.ndarray) -> jnp.ndarray:
        x = jnp.concatenate([observations, actions], axis=-1)
        return MLP((*self.hidden_dims, 1), matmul_dtype=self.matmul_dtype)(x).squeeze(-1)


class DoubleCritic(nn.Module):
    """Two independent Q heads. Returns ``(q1, q2)`` stacked on axis 0.

    The parameters are one tree with the heads stacked on a leading axis (created by ``nn.vmap``), and
    by default the heads are evaluated as one vmapped MLP (batched products). ``split_heads=True``
    evaluates each head as its own MLP on its slice of that tree instead: two independent chains of
    ordinary products, which XLA's CPU runtime may run side by side on two threads (the layout of the
    reference IQL code). Same parameters, the same forward values bit for bit; the first layer's
    gradients differ by round-off (tests/test_advw_speed.py)."""

    hidden_dims: Sequence[int]
    num_qs: int = 2
    matmul_dtype: MatmulDtype = "float32"
    split_heads: bool = False

    @nn.compact
    def __call__(self, observations: jnp.ndarray, actions: jnp.ndarray) -> jnp.ndarray:
        vmapped = nn.vmap(Critic, variable_axes={"params": 0}, split_rngs={"params": True},
                          in_axes=None, out_axes=0, axis_size=self.num_qs)
        if not self.split_heads or self.is_initializing():
            return vmapped(self.hidden_dims, self.matmul_dtype)(observations, actions)
        stacked = self.variables["params"]["VmapCritic_0"]
        head = Critic(self.hidden_dims, self.matmul_dtype)
        return jnp.stack([head.apply({"params": jax.tree_util.tree_map(lambda x: x[k], stacked)},
                                     observations, actions) for k in range(self.num_qs)])
