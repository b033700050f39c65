"""benchmarks/throughput.py times DT on window batches built as training.loop builds them (the
registry's batch_kind), from synthetic episodes of 1000 steps, and reports each d3rlpy peer against
qdot's row of the same algorithm (IQL's results keep their old key, the shape alone)."""

import jax
import numpy as np
import pytest

from qdot import agents
from qdot.training import loop


def _throughput():
    from conftest import load_benchmark

    return load_benchmark("throughput")


@pytest.mark.fast
def test_dt_window_batches_from_synthetic_episodes():
    T = _throughput()
    assert "dt" in T.ALGOS and "cql" in T.ALGOS
    dt = agents.get("dt")
    data = T.synthetic_data(dt, 2500, 11, 3)
    # episodes of 1000 steps (the last one cut at the data's end): timesteps restart, windows stay inside
    ts, end = np.asarray(data["timesteps"]), np.asarray(data["trajectory_end"])
    assert ts[0] == 0 and ts[999] == 999 and ts[1000] == 0 and ts[2499] == 499
    assert end[0] == 1000 and end[1500] == 2000 and end[2499] == 2500
    cfg = dt.config_cls()
    batch = loop.batch_sampler(dt, cfg)(data, jax.random.PRNGKey(0), dt.batch_size)
    k = cfg.context_len
    assert batch["observations"].shape == (64, k, 11) and batch["actions"].shape == (64, k, 3)
    assert batch["returns_to_go"].shape == batch["timesteps"].shape == batch["mask"].shape == (64, k)
    # transition algorithms keep their synthetic rows
    assert set(T.synthetic_data(agents.get("cql"), 100, 11, 3)) == set(loop.BATCH_KEYS)


@pytest.mark.fast
def test_peer_lines_per_algorithm():
    T = _throughput()
    res = {"commit": "0" * 40, "command": "throughput.py", "matmul_peak_gflops": 100.0,
           "matmul_peak_single_thread_gflops": 50.0,
           "machine": {"cpus": 2, "backend": "cpu", "jax": jax.__version__},
           "rows": [{"algo": a, "shape": "hopper", "layout": "all_cores", "updates_per_s": u, "flops_per_update": 1e9}
                    for a, u in (("iql", 400.0), ("cql", 100.0))],
           "peer": {"hopper": {"updates_per_s": 200.0, "batch": 256},
                    "cql:hopper": {"updates_per_s": 50.0, "batch": 256},
                    "dt:hopper": {"updates_per_s": 20.0, "batch": 64},
                    "cql:halfcheetah": {"error": "failed"}}}
    md = T.to_markdown(res)
    assert "- IQL hopper: d3rlpy 200.0 updates/s at batch 256" in md and "ratio 2.00x" in md
    assert "- CQL hopper: d3rlpy 50.0 updates/s" in md and "qdot CQL 100: ratio 2.00x" in md
    assert "- DT hopper: d3rlpy 20.0 updates/s at batch 64" in md  # no qdot DT row: no ratio
    assert "- CQL halfcheetah: d3rlpy not measured (failed)" in md


@pytest.mark.fast
def test_slow_rates_keep_three_digits():
    """CQL and DT run at a few updates/s on a CPU: the table must not round 7.36 and 8.13 to 7 and 8."""
    T = _throughput()
    assert [T._rate(x) for x in (7.3576, 8.1265, 42.04, 222.4, 1553.2)] == ["7.36", "8.13", "42", "222", "1553"]
    res = {"commit": "0" * 40, "command": "throughput.py", "matmul_peak_gflops": 100.0,
           "matmul_peak_single_thread_gflops": 50.0,
           "machine": {"cpus": 2, "backend": "cpu", "jax": jax.__version__},
           "rows": [{"algo": "cql", "shape": "hopper", "layout": "all_cores", "updates_per_s": 7.3576,
                     "flops_per_update": 13.5e9}],
           "peer": {"cql:hopper": {"updates_per_s": 6.3739, "batch": 256}}}
    md = T.to_markdown(res)
    assert "| cql | hopper | all_cores | 7.36 | 13.500 | 99% |" in md
    assert "qdot CQL 7.36: ratio 1.15x" in md
