"""benchmarks/roofline.py reads each matrix product's FLOPs and shape from the compiled HLO: the counts
must equal hand-computed ones and XLA's own total, fused products included."""

import importlib.util
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _roofline():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    spec = importlib.util.spec_from_file_location("roofline", ROOT / "benchmarks" / "roofline.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.fast
def test_product_flops_and_shapes_from_hlo():
    R = _roofline()

    def f(x, y, bx, by, t):
        # 3x4 @ 4x5 (120 FLOPs... x2), batched 2 x (3x4 @ 4x6), and a contraction over x's first axis
        return (x @ y, jnp.einsum("bij,bjk->bik", bx, by), jnp.einsum("ki,kj->ij", t, x))

    args = (jnp.ones((3, 4)), jnp.ones((4, 5)), jnp.ones((2, 3, 4)), jnp.ones((2, 4, 6)), jnp.ones((3, 7)))
    compiled = jax.jit(f).lower(*args).compile()
    hlo = R.parse_hlo(compiled.as_text())
    prods = [d for ins in hlo.values() if not ins["calls"] for d in ins["dots"]] + \
        [d for ins in hlo.values() if ins.get("fused_dots") for d in ins["fused_dots"]]
    # a product can appear both inside its fusion and as the fusion's own entry; count each dot once
    unique = {(d["lhs"], d["rhs"], d["out"], d["lhs_contract"]): d for d in prods}
    flops = sorted(d["flops"] for d in unique.values())
    assert flops == sorted([2 * 3 * 4 * 5, 2 * 2 * 3 * 4 * 6, 2 * 7 * 4 * 3])
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    assert sum(flops) == cost["flops"]
    sigs = sorted(R.signature(d) for d in unique.values())
    assert "3×4 @ 4×5" in sigs and "2×3×4 @ 4×6" in sigs
    assert any(s.startswith("7×3 @ 3×4") and "T" in s for s in sigs)  # contracted over the lhs's rows


@pytest.mark.fast
def test_where_strips_the_chunk_prefix_and_names():
    R = _roofline()
    label = "jit(chunk)/while/body/closed_call/transpose(jvp(DoubleCritic))/vmap(VmapCritic_0)/MLP_0/Dense_1/dot_general"
    assert R.where(label) == "transpose(jvp(DoubleCritic))/vmap(VmapCritic_0)/MLP_0"
    assert R.where("") == "(no op_name)"
