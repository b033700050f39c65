"""Convex potentials psi(s, a) and the transport map T(s, a) = grad_a psi(s, a).

Q-DOT (Omura et al., RLC 2025, Sec. 4.1) models the policy pi^psi = (grad_a psi) # pi^D. By
Brenier's theorem, when psi is convex in a, grad_a psi is the optimal transport map from pi^D(.|s)
to its push-forward, so E||a - T(s, a)||^2 = W_2^2(pi^psi(.|s), pi^D(.|s)). Convexity is guaranteed
by construction in both options below (non-negative hidden-to-hidden weights, convex
non-decreasing activations), never by a penalty.

* ``icnn`` (paper-faithful): OTT-JAX's ICNN on concat(s, a) with ``pos_weights=True``; jointly convex,
  hence convex in a.
* ``picnn`` (extension): a partially input-convex network (Amos, Xu & Kolter 2017, Sec. 3.2),
  convex in a and unconstrained in s, plus a smooth convex quadratic in a.
"""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp
from flax import linen as nn
from ott.neural.networks.icnn import ICNN

from qdot.networks.precision import MatmulDtype, matmul

#: Std of the normal initialiser of the ICNN's kernels. OTT's default (lecun_normal) gives
#: T ~ 7.8 a at init on hopper shapes; this scale plus HIDDEN_DIAG_INIT gives T ~ 1.01 a.
ICNN_INIT_SCALE = 1e-2
#: Raw value of the per-layer diagonal quadratic terms of OTT's ICNN hidden layers after init.
#: softplus(-6) = 2.5e-3, so those terms barely move T, and psi starts as 1/2 ||(s, a)||^2,
#: i.e. T(s, a) ~ a: Q-DOT starts as behaviour cloning.
HIDDEN_DIAG_INIT = -6.0
#: Std of the initialiser of the PICNN's kernels that touch the action.
PICNN_INIT_SCALE = 1e-2
#: Initial bias of the state-dependent diagonal quadratic of the PICNN: softplus(log(e - 1)) = 1,
#: so psi starts as 1/2 ||a||^2 (T = a) and the curvature can still shrink or grow per state.
PICNN_DIAG_BIAS_INIT = float(jnp.log(jnp.e - 1.0))


def _posdef(p, x, rectifier):
    """OTT's ``PosDefPotentials`` with matmuls: 1/2 x^2 @ rect(D) + 1/2 sum_r (x A_r)^2 + x B + c."""
    y = 0.5 * (x**2) @ rectifier(p["diag_kernel"])
    if "quad_kernel" in p:
        # OTT's einsum "bd,pdr->bpr" as one product x @ A with A[d, (p, r)] = quad_kernel[p, d, r]:
        # the same sums, without the (batch, units, rank) transposes the einsum's gradients need
        units, dim, rank = p["quad_kernel"].shape
        a_flat = jnp.transpose(p["quad_kernel"], (1, 0, 2)).reshape(dim, units * rank)
        y = y + 0.5 * jnp.sum(((x @ a_flat).reshape(x.shape[0], units, rank)) ** 2, axis=-1)
    return y + x @ p["lin_kernel"] + p["bias"]


def icnn_matmul_apply(p, x, matmul_dtype: MatmulDtype = "float32"):
    """OTT-JAX's ``ICNN.__call__`` (``pos_weights=True``, ReLU) on OTT's own parameter tree, written
    with matrix products. OTT's layers broadcast (batch, dim, units) tensors for the diagonal
    quadratic terms; with T = grad_a psi and its second-order gradient that made the psi step
    2.8x slower on this CPU (11.9 ms vs 4.3 ms at batch 256, hopper shapes). The result equals
    OTT's to float32 round-off (tests/test_potentials.py checks it).

    ``matmul_dtype="bfloat16"`` rounds only the hidden-to-hidden products z @ relu(W_z) (the 256 x 256
    ones); the input terms on x = (s, a), among them the final 1/2 ||x||^2 that makes T ~ a, stay fp32,
    so the identity part of T keeps full precision. Convexity is unaffected (relu(W_z) >= 0 either way)."""
    n_hidden = len([k for k in p if k.startswith("w_zs_")])
    z = nn.relu(_posdef(p["w_xs_0"], x, nn.softplus))
    for i in range(n_hidden):
        z = nn.relu(matmul(z, nn.relu(p[f"w_zs_{i}"]["kernel"]), matmul_dtype)
                    + _posdef(p[f"w_xs_{i + 1}"], x, nn.softplus))
    z = z + _posdef(p["pos_def_potentials"], x, nn.relu)
    return z[..., 0]


class ICNNPotential(nn.Module):
    """psi_omega(s, a) = ICNN([s, a]) with OTT-JAX's ICNN (jointly convex, ``pos_weights=True``).

    Parameters are always created by OTT's module. ``impl="ott"`` also evaluates with it;
    ``impl="matmul"`` evaluates the same function with :func:`icnn_matmul_apply`.
    Call :func:`identity_init` on freshly initialised parameters so that T(s, a) ~ a at step 0.
    """

    hidden_dims: Sequence[int]
    impl: str = "matmul"
    matmul_dtype: MatmulDtype = "float32"

    @nn.compact
    def __call__(self, observations: jnp.ndarray, actions: jnp.ndarray) -> jnp.ndarray:
        x = jnp.concatenate([observations, actions], axis=-1)
        icnn = ICNN(dim_data=x.shape[-1], dim_hidden=tuple(self.hidden_dims), pos_weights=True,
                    init_fn=nn.initializers.normal(ICNN_INIT_SCALE), name="ICNN_0")
        if self.impl == "ott" and self.matmul_dtype != "float32":
            raise ValueError("matmul_dtype other than float32 needs icnn_impl='matmul'")
        if self.impl == "ott" or self.is_initializing():
            return jnp.reshape(icnn(x), x.shape[:-1])
        if self.impl != "matmul":
            raise ValueError(f"unknown ICNN implementation {self.impl!r} (expected 'matmul' or 'ott')")
        flat = x.reshape((-1, x.shape[-1]))
        return jnp.reshape(icnn_matmul_apply(self.variables["params"]["ICNN_0"], flat, self.matmul_dtype),
                           x.shape[:-1])


class PositiveDense(nn.Module):
    """x @ relu(W): a linear map with non-negative weights (keeps convexity of its inputs)."""

    features: int
    init_scale: float = PICNN_INIT_SCALE

    @nn.compact
    def __call__(self, x):
        w = self.param("kernel", nn.initializers.normal(self.init_scale), (x.shape[-1], self.features))
        return x @ nn.relu(w)


class PICNNPotential(nn.Module):
    """Partially input-convex potential, convex in a, free in s (Amos et al. 2017, eq. 3):

        u_{i+1} = relu(W~_i u_i + b~_i),                       u_0 = s
        z_{i+1} = g_i( W_i^z (z_i * relu(W_i^zu u_i + b_i^z))
                       + W_i^y (a * (W_i^yu u_i + b_i^y)) + W_i^u u_i + b_i ),   W^z >= 0, z_0 = 0
        psi(s, a) = z_K + 1/2 sum_j softplus(D u_K + d)_j a_j^2 + 1/2 ||L^T a||^2

    g is ReLU on hidden layers and the identity on the scalar output. With ReLU and affine action
    inputs z_K is piecewise linear in a, so T would be piecewise constant; the quadratic term (positive
    state-dependent diagonal, initialised to 1, plus a PSD factor L) makes T smooth and strictly
    monotone (hence injective), lets it contract as well as expand, and gives T(s, a) ~ a at init.
    """

    hidden_dims: Sequence[int]

    @nn.compact
    def __call__(self, observations: jnp.ndarray, actions: jnp.ndarray) -> jnp.ndarray:
        small = nn.initializers.normal(PICNN_INIT_SCALE)
        u, z = observations, None
        sizes = (*self.hidden_dims, 1)
        for i, size in enumerate(sizes):
            last = i == len(sizes) - 1
            pre = nn.Dense(size, kernel_init=small, name=f"u_to_z_{i}")(u)
            # Gates start at 1 (bias ones), so at init the action enters as in a plain ICNN.
            y_gate = nn.Dense(actions.shape[-1], bias_init=nn.initializers.ones, name=f"u_to_y_{i}")(u)
            pre = pre + nn.Dense(size, use_bias=False, kernel_init=small, name=f"y_{i}")(actions * y_gate)
            if z is not None:
                z_gate = nn.relu(nn.Dense(z.shape[-1], bias_init=nn.initializers.ones,
                                          name=f"u_to_zgate_{i}")(u))
                pre = pre + PositiveDense(size, name=f"z_{i}")(z * z_gate)
            z = pre if last else nn.relu(pre)
            if not last:
                u = nn.relu(nn.Dense(self.hidden_dims[i], name=f"u_{i}")(u))
        diag = nn.softplus(nn.Dense(actions.shape[-1], kernel_init=small,
                                    bias_init=nn.initializers.constant(PICNN_DIAG_BIAS_INIT),
                                    name="quad_diag")(u))
        # A state-independent PSD term 1/2 ||L^T a||^2 lets T express correlated linear maps.
        chol = self.param("quad_factor", nn.initializers.normal(PICNN_INIT_SCALE),
                          (actions.shape[-1], actions.shape[-1]))
        quad = 0.5 * jnp.sum(diag * actions**2, axis=-1) + 0.5 * jnp.sum((actions @ chol) ** 2, axis=-1)
        return z[..., 0] + quad


def identity_init(params):
    """Set the hidden-layer diagonal quadratics of OTT's ICNN to softplus(HIDDEN_DIAG_INIT).

    OTT's ICNN ends with the potential 1/2 ||x||^2 (diagonal ones), so after this change
    T(s, a) = grad_a psi ~ a. Parameters of other modules pass through unchanged.
    """

    def fix(path, leaf):
        names = [getattr(p, "key", "") for p in path]
        if names and names[-1] == "diag_kernel" and any(str(n).startswith("w_xs_") for n in names):
            return jnp.full_like(leaf, HIDDEN_DIAG_INIT)
        return leaf

    return jax.tree_util.tree_map_with_path(fix, params)


def make_potential(kind: str, hidden_dims: Sequence[int], icnn_impl: str = "matmul",
                   matmul_dtype: MatmulDtype = "float32") -> nn.Module:
    if kind == "icnn":
        return ICNNPotential(tuple(hidden_dims), icnn_impl, matmul_dtype)
    if kind == "picnn":
        if matmul_dtype != "float32":
            raise ValueError("matmul_dtype other than float32 is implemented for the icnn potential only")
        return PICNNPotential(tuple(hidden_dims))
    raise ValueError(f"unknown potential {kind!r} (expected 'icnn' or 'picnn')")


def transport(apply_fn, params, observations: jnp.ndarray, actions: jnp.ndarray):
    """T(s, a) = grad_a psi(s, a) for a batch (rows are independent, so the grad of the sum)."""
    return jax.grad(lambda a: jnp.sum(apply_fn(params, observations, a)))(actions)
