"""Matrix-multiply precision of the networks: fp32 (default) or bf16 products with fp32 accumulation.

``matmul_dtype="bfloat16"`` is a speed option (issue 5), not the paper's setting: parameters,
activations, optimiser state and every non-matmul operation stay fp32; only the operands of the
hidden-layer matrix products are rounded to bfloat16, and the products are accumulated in fp32
(``preferred_element_type=float32``). On CPUs with AVX512-BF16 / AMX-BF16 XLA runs such products
about 1.8x faster than fp32 ones (``benchmarks/results/throughput.md``).

The input gradient of the backward pass uses the same rule (cotangents rounded to bf16, fp32
accumulation); the weight gradient is an fp32 product (see ``_bwd``). Without the custom VJP, JAX
would transpose the product into mixed bf16 x fp32 products, which run at the fp32 speed or slower.
The backward rule is written with the same function, so second-order gradients (Q-DOT's psi step
differentiates through T = grad_a psi) keep the rule at every order.
"""

from __future__ import annotations

from typing import Literal, Optional

import jax
import jax.numpy as jnp

MatmulDtype = Literal["float32", "bfloat16"]


#: Products with an output narrower than this stay fp32: XLA's CPU runtime has no bf16 x bf16 -> fp32
#: kernel for the narrow products it does not fuse (output layers of width 1 or the action size);
#: they are a negligible share of the FLOPs.
MIN_BF16_WIDTH = 16


def _wide(x, w) -> bool:
    """Whether the product x @ w is wide enough for bf16 (see MIN_BF16_WIDTH)."""
    return min(x.shape[-1], w.shape[-1]) >= MIN_BF16_WIDTH


def _bf16_dot(x, w):
    if not _wide(x, w):
        return x @ w
    return jnp.matmul(x.astype(jnp.bfloat16), w.astype(jnp.bfloat16), preferred_element_type=jnp.float32)


@jax.custom_vjp
def bf16_matmul(x: jnp.ndarray, w: jnp.ndarray) -> jnp.ndarray:
    """x @ w with both operands rounded to bfloat16 and the sum accumulated in float32."""
    return _bf16_dot(x, w)


def _fwd(x, w):
    return bf16_matmul(x, w), (x, w)


def _bwd(res, g):
    """dx = g @ w^T with the same rule; dw = x^T @ g in fp32 (a product contracting over the batch,
    which XLA's CPU runtime does not run as bf16 x bf16 -> fp32), on the bf16-rounded x."""
    x, w = res
    dx = bf16_matmul(g, jnp.swapaxes(w, -1, -2))
    xr = x.astype(jnp.bfloat16).astype(x.dtype) if _wide(x, w) else x
    x2, g2 = xr.reshape((-1, x.shape[-1])), g.reshape((-1, g.shape[-1]))
    dw = x2.T @ g2
    return dx.astype(x.dtype), dw.astype(w.dtype)


bf16_matmul.defvjp(_fwd, _bwd)


def matmul(x: jnp.ndarray, w: jnp.ndarray, dtype: MatmulDtype = "float32") -> jnp.ndarray:
    """x @ w at the requested precision (``float32``: the plain product)."""
    if dtype == "float32":
        return x @ w
    if dtype == "bfloat16":
        return bf16_matmul(x, w)
    raise ValueError(f"unknown matmul dtype {dtype!r} (expected 'float32' or 'bfloat16')")


def dense_dot_general(dtype: MatmulDtype) -> Optional[callable]:
    """A ``dot_general`` for ``flax.linen.Dense`` at the requested precision (None: Flax's own)."""
    if dtype == "float32":
        return None

    def dot_general(lhs, rhs, dimension_numbers, precision=None, preferred_element_type=None):
        (contract_l, contract_r), (batch_l, batch_r) = dimension_numbers
        if tuple(contract_l) != (lhs.ndim - 1,) or tuple(contract_r) != (0,) or batch_l or batch_r:
            raise ValueError(f"bf16 matmuls support Dense's contraction only, got {dimension_numbers}")
        return matmul(lhs, rhs, dtype)

    return dot_general
