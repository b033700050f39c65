"""Training throughput of qdot's agents, with FLOP counts, the machine's fp32 matmul peak and a peer.

    python benchmarks/throughput.py [--algos cql,dt] [--seconds 4] [--steps-per-call 200] \
        [--peer-python .venv-d3rlpy/bin/python] [--peer-algos iql,cql,dt]

For IQL, Q-DOT (icnn and picnn), AdvW, TD3+BC, CQL and the Decision Transformer on the hopper (11, 3)
and halfcheetah (17, 6) shapes, at each algorithm's default batch (256 transitions; DT 64 windows of 20
steps, drawn from synthetic episodes of 1000 steps as ``training.loop`` draws DT's batches), it
measures updates per second

* ``all_cores``: one process, XLA's default threading;
* ``per_core``:  one single-threaded process pinned to each core (taskset), total of all;
* ``all_cores_eigen``: one process on all cores with XNNPACK's product thunks off (ALL_CORES_EIGEN);
* ``vmap_K``:    K = 2, 4, 8 seeds vectorised in one process (total updates of all seeds);
* ``unroll_K``:  K seeds side by side in one compiled program, not batched (``loop.SeedGroup``).

Each figure comes with FLOP per update (XLA's cost analysis of one update; it counts the body of a
loop once and both branches of a ``lax.cond``: AdvW's count adds the discriminator steps after the
first (``flops_per_update``), while TD3+BC's count includes the actor step that runs every ``policy_delay``-th
update, i.e. it overstates TD3+BC's FLOP by about a quarter) and the fraction of the
fp32 matmul peak measured by this script in the same run (256-wide matmuls chained in one compiled
call). CQL's and DT's counts need no correction: CQL's update has no loop or ``lax.cond`` (its
warm start is a ``jnp.where``, so both policy losses are counted, as both are computed), DT's is one
straight-line step. It then measures how step time grows with batch size, hidden width and dataset
size, and runs d3rlpy's IQL, CQL and DT (PyTorch) in their own virtual environment on synthetic data
of the same shapes and batch (``peers/d3rlpy_iql.py --algo``; CQL and DT with qdot's settings where
d3rlpy exposes them, see ``peers/d3rlpy_scores.py``): IQL always, CQL and DT when ``--algos`` has
them (``--peer-algos`` chooses).
Output: ``benchmarks/results/throughput.json`` and ``throughput.md``, with the commit and machine.
An interrupted run resumes: rerun the same command at the same commit and the figures already in
``throughput.partial.json`` are kept (``--resume-other-commit`` keeps them across commits; the JSON
then records each figure's commit in ``figure_commits``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from qdot import agents
from qdot.agents import dt as dt_agent
from qdot.training import loop
from qdot.training.config import EVAL_PROTOCOL

ALGOS = {"iql": ("iql", {}), "qdot-icnn": ("qdot", {"psi": "icnn"}), "qdot-picnn": ("qdot", {"psi": "picnn"}),
         "qdot-icnn-reuse": ("qdot", {"psi": "icnn", "reuse_transport": True}),
         # both speed options: with one T per step and the target critic in the advantage, Q_hat(s, T)
         # of the psi step is also the advantage's Q, and XLA computes it once (0.900 GFLOP/update)
         "qdot-icnn-reuse-target": ("qdot", {"psi": "icnn", "reuse_transport": True,
                                             "advantage_critic": "target"}),
         "advw": ("advw", {}), "td3bc": ("td3bc", {}), "bc": ("bc", {}),
         # CQL(H) at the locomotion defaults (3 x 256 networks, N = 10); XLA's count includes the
         # behaviour-cloning branch of the warm start (a jnp.where), a small share of the critic's
         "cql": ("cql", {}),
         # Decision Transformer at DT's Gym settings (K = 20, 3 layers, 1 head, width 128), trained
         # on window batches (batch_kind "windows", 64 windows: the registry's batch size)
         "dt": ("dt", {}),
         # the twin critic evaluated as two separate MLPs (DoubleCritic(split_heads=True)), as the
         # reference IQL code lays it out; same parameters, the heads' products independent
         "iql-split": ("iql", {}), "qdot-icnn-split": ("qdot", {"psi": "icnn"}),
         # bf16 matrix products with fp32 accumulation (qdot.networks.precision), alone and with both
         # Q-DOT speed options
         "iql-bf16": ("iql", {"matmul_dtype": "bfloat16"}),
         "qdot-icnn-bf16": ("qdot", {"psi": "icnn", "matmul_dtype": "bfloat16"}),
         "qdot-icnn-reuse-target-bf16": ("qdot", {"psi": "icnn", "reuse_transport": True,
                                                  "advantage_critic": "target", "matmul_dtype": "bfloat16"})}
SHAPES = {"hopper": (11, 3), "halfcheetah": (17, 6)}
#: Evaluation timing: the environment of each shape (driven by its shipped expert, see eval_cost).
EVAL_ENVS = {"hopper": "Hopper-v5", "halfcheetah": "HalfCheetah-v5"}
#: The default protocol of the locomotion runs (qdot.training.config), and the tasks' episode length.
EVAL_INTERVAL, EVAL_EPISODES = EVAL_PROTOCOL["locomotion"]
EPISODE_STEPS = 1000
#: Time steps simulated per timing (the episodes' first ones); the figure is scaled to EPISODE_STEPS.
EVAL_TIMED_STEPS = 200
SINGLE_THREAD = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
#: The algorithms with a d3rlpy peer (peers/d3rlpy_iql.py --algo): qdot's algorithm key of each.
PEER_ALGOS = ("iql", "cql", "dt")
#: Algorithm keys whose twin critic is evaluated head by head (see ALGOS).
SPLIT_HEADS = {"iql-split", "qdot-icnn-split"}
#: One process on all cores with XLA's XNNPACK/YNN matrix-product thunks off, so that every product
#: is XLA's own (Eigen) dot. In one multi-threaded process the YNN product thunks of this jax run on
#: one thread each (a 256^3 product takes as long as single-threaded), while Eigen's dots split
#: across the cores (half the time on two); single-threaded, YNN's products are ~15% faster.
#: The ``all_cores_eigen`` rows measure that layout (a subprocess, since XLA reads its flags at start).
ALL_CORES_EIGEN = "--xla_cpu_experimental_ynn_fusion_type=-individual_dot"
HERE = Path(__file__).resolve().parent


def synthetic(n: int, obs: int, act: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    arrays = {"observations": rng.normal(size=(n, obs)), "actions": rng.uniform(-1, 1, (n, act)),
              "rewards": rng.normal(size=n), "masks": np.ones(n), "next_observations": rng.normal(size=(n, obs))}
    return {k: jnp.asarray(v, jnp.float32) for k, v in arrays.items()}


def synthetic_data(algo, n: int, obs: int, act: int, seed: int = 0) -> dict:
    """What ``algo``'s update samples from (``loop.device_data`` by its ``batch_kind``): the synthetic
    transitions, or for window batches (DT) their trajectory windows, the rows split into episodes
    of EPISODE_STEPS steps (returns-to-go summed over the synthetic rewards)."""
    if algo.batch_kind != "windows":
        return synthetic(n, obs, act, seed)
    from qdot.data.transitions import Transitions

    rng = np.random.default_rng(seed)
    dones = np.zeros(n, np.float32)
    dones[EPISODE_STEPS - 1::EPISODE_STEPS] = 1.0
    dones[-1] = 1.0
    t = Transitions(observations=rng.normal(size=(n, obs)).astype(np.float32),
                    actions=rng.uniform(-1, 1, (n, act)).astype(np.float32),
                    rewards=rng.normal(size=n).astype(np.float32), masks=np.ones(n, np.float32),
                    next_observations=rng.normal(size=(n, obs)).astype(np.float32), dones_float=dones)
    return loop.device_data(algo, t, t.rewards)


def _config(algo_key: str, hidden: int | None):
    name, extra = ALGOS[algo_key]
    algo = agents.get(name)
    cfg = dataclasses.replace(algo.config_cls(), **extra)
    if hidden:
        widths = {f.name: (hidden, hidden) for f in dataclasses.fields(cfg) if f.name.endswith("hidden_dims")}
        cfg = dataclasses.replace(cfg, **widths)
    return algo, cfg


def _cost_flops(f, *args) -> float:
    cost = jax.jit(f).lower(*args).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    return float(cost.get("flops", float("nan")))


def flops_per_update(algo, agent, batch) -> float:
    """XLA's FLOP count of one update. XLA counts the body of a loop once, so AdvW's count adds its
    ``disc_steps - 1`` further discriminator steps (``advw.discriminator_step``); and it counts both
    branches of a ``lax.cond``, so TD3+BC's delayed actor update is counted at ``1 / policy_delay``."""
    from qdot.agents import advw

    flops = _cost_flops(algo.update, agent, batch)
    if algo.name == "td3bc" and agent.config.policy_delay > 1:
        # XLA counts both branches of the lax.cond that runs the actor every policy_delay-th step;
        # count the update once with the cond taking its skip branch, then add the actor's share
        cond = jax.lax.cond
        jax.lax.cond = lambda pred, true_fn, false_fn, *ops: false_fn(*ops)
        try:
            critic_only = _cost_flops(lambda ag, b: algo.update(ag, b), agent, batch)  # a fresh trace
        finally:
            jax.lax.cond = cond
        flops = critic_only + (flops - critic_only) / agent.config.policy_delay
    if algo.name == "advw" and agent.config.disc_steps > 1:
        s, a = batch["observations"], batch["actions"]
        mu, log_std = agent.actor.apply_fn(agent.actor.params, s)
        step = lambda d, m, ls, k: advw.discriminator_step(d, m, ls, s, a, k, agent.config.gp_weight)
        flops += (agent.config.disc_steps - 1) * _cost_flops(step, agent.disc, mu, log_std, jax.random.PRNGKey(0))
    return flops


def _variant(algo_key: str, cfg, agent):
    """The agent of ``algo_key``: split-heads keys evaluate the twin critic head by head."""
    if algo_key not in SPLIT_HEADS:
        return agent
    from qdot.networks.critics import DoubleCritic

    critic = DoubleCritic(tuple(cfg.hidden_dims), matmul_dtype=getattr(cfg, "matmul_dtype", "float32"),
                          split_heads=True)
    return agent.replace(critic=agent.critic.replace(apply_fn=critic.apply))


def measure(algo: str, shape: str, batch: int | None = None, n_data: int = 100_000, hidden: int | None = None,
            k: int = 1, layout: str = "vmap", steps_per_call: int = 200, min_seconds: float = 4.0,
            eval_share: bool = False) -> dict:
    """Updates per second (all seeds together) after compilation, and FLOP per update. ``batch``:
    None is the algorithm's default (``Algorithm.batch_size``: 256; DT 64 windows)."""
    obs, act = SHAPES[shape]
    algo_key = algo
    algo, cfg = _config(algo_key, hidden)
    batch = batch or algo.batch_size
    if getattr(cfg, "target_return", 0.0) is None:  # DT acts towards its target for the shape's env
        cfg = dataclasses.replace(cfg, target_return=dt_agent.TARGET_RETURNS[EVAL_ENVS[shape].split("-")[0]])
    data = synthetic_data(algo, n_data, obs, act)
    sample = loop.batch_sampler(algo, cfg)
    made = [_variant(algo_key, cfg, algo.create(cfg, obs, act, s, 1_000_000)) for s in range(k)]
    one_batch = (sample or loop.sample_batch)(data, jax.random.PRNGKey(0), batch)
    flops = flops_per_update(algo, made[0], one_batch)
    if k == 1:
        agent, key = made[0], jax.random.PRNGKey(0)
        chunk = loop.make_train_chunk(algo.update, steps_per_call, batch, sample)
    else:
        group = loop.SeedGroup(algo, layout, k, sample)
        agent, key = group.pack(made, list(jax.random.split(jax.random.PRNGKey(0), k)))
        chunk = group.chunk(steps_per_call, batch)
    t0 = time.perf_counter()
    agent, key, m = chunk(agent, data, key)
    jax.block_until_ready(m)
    compile_s = time.perf_counter() - t0
    calls, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < min_seconds or calls < 2:
        agent, key, m = chunk(agent, data, key)
        jax.block_until_ready(m)
        calls += 1
    dt = time.perf_counter() - t0
    out = {"algo": algo_key, "shape": shape, "batch": batch, "n_data": n_data, "hidden": hidden or 256,
           "k": k, "updates_per_s": calls * steps_per_call * k / dt,
           "flops_per_update": flops, "compile_s": compile_s}
    if eval_share and k == 1:
        out |= eval_cost(algo, agent, shape, out["updates_per_s"])
    return out


def _per_call_s(f, obs, calls: int = 200) -> float:
    np.asarray(f(obs))
    t0 = time.perf_counter()
    for _ in range(calls):
        np.asarray(f(obs))
    return (time.perf_counter() - t0) / calls


def eval_cost(algo, agent, shape: str, updates_per_s: float) -> dict:
    """Seconds of one evaluation at the default protocol and its share of the training time of one
    default interval (5,000 updates at the measured rate of the same process).

    An evaluation is 10 episodes in lockstep with one batched policy call per time step, then the
    checkpoint. An untrained agent falls at once, so the physics is driven by the shipped expert
    (full-length, realistic episodes: the worst case) and the expert's own policy calls are replaced
    by the agent's: episodes_s = t(expert episodes) - n_steps * (t(expert call) - t(agent call)).
    ``eval_share`` is evaluation / training time (the issue's "under 10% of training time"),
    ``eval_share_of_total`` evaluation / (training + evaluation), as the grid's summariser reports it."""
    import tempfile

    from qdot.behaviour import sac
    from qdot.behaviour import shipped as policies
    from qdot.training import checkpoint, evaluation

    env_id = EVAL_ENVS[shape]
    actor, params = policies.load_policy(env_id, "expert")
    expert = jax.jit(lambda o: sac.act(actor.apply, params, o))
    act = jax.jit(algo.act)
    seeds = evaluation.episode_seeds(0, EVAL_EPISODES)
    obs = np.zeros((EVAL_EPISODES, SHAPES[shape][0]), np.float32)
    expert_call, agent_call = _per_call_s(expert, obs), _per_call_s(lambda o: act(agent, o), obs)
    steps = {"n": 0}

    def policy(o):
        steps["n"] += 1
        return np.asarray(expert(o))

    t0 = time.perf_counter()
    returns = evaluation.run_episodes(policy, env_id, seeds, EVAL_TIMED_STEPS)
    scale = EPISODE_STEPS / steps["n"]
    episodes_s = (time.perf_counter() - t0 - steps["n"] * (expert_call - agent_call)) * scale
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        checkpoint.save(Path(tmp), {"agent": agent, "key": jax.random.PRNGKey(0), "step": np.int64(0)})
        checkpoint_s = time.perf_counter() - t0
    eval_s = episodes_s + checkpoint_s
    train_s = EVAL_INTERVAL / updates_per_s
    return {"eval_s": eval_s, "eval_episodes_s": episodes_s, "checkpoint_s": checkpoint_s,
            "eval_policy_call_s": agent_call, "eval_timed_steps": steps["n"],
            "eval_expert_return_timed": float(np.mean(returns)),
            "eval_share": eval_s / train_s, "eval_share_of_total": eval_s / (train_s + eval_s)}


def matmul_peak(width: int = 256, chain: int = 2000) -> float:
    """fp32 GFLOP/s of ``chain`` dependent (width x width) matmuls inside one compiled call."""
    w = jax.random.normal(jax.random.PRNGKey(0), (width, width)) / np.sqrt(width)
    x0 = jax.random.normal(jax.random.PRNGKey(1), (width, width))
    f = jax.jit(lambda x: jax.lax.fori_loop(0, chain, lambda i, x: jnp.tanh(x @ w), x))
    jax.block_until_ready(f(x0))
    best = 0.0
    for _ in range(3):
        t0 = time.perf_counter()
        jax.block_until_ready(f(x0))
        best = max(best, 2 * width**3 * chain / (time.perf_counter() - t0) / 1e9)
    return best


def _worker_cmd(core: int, spec: dict) -> list[str]:
    return ["taskset", "-c", str(core), sys.executable, str(Path(__file__).resolve()), "--worker", json.dumps(spec)]


def all_cores_eigen(spec: dict) -> dict:
    """One process on all cores with the ALL_CORES_EIGEN flag added to XLA's flags."""
    flags = " ".join(x for x in (os.environ.get("XLA_FLAGS", ""), ALL_CORES_EIGEN) if x)
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", json.dumps(spec)],
                         stdout=subprocess.PIPE, text=True, env={**os.environ, "XLA_FLAGS": flags}, check=True)
    return {**json.loads(out.stdout.strip().splitlines()[-1]), "xla_flags": flags}


def per_core(spec: dict, cores: int) -> dict:
    """Run one single-threaded pinned process per core at once; total their throughput."""
    env = {**os.environ, "XLA_FLAGS": SINGLE_THREAD}
    procs = [subprocess.Popen(_worker_cmd(c, spec), stdout=subprocess.PIPE, text=True, env=env)
             for c in range(cores)]
    outs = [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]
    total = {**outs[0], "updates_per_s": sum(o["updates_per_s"] for o in outs), "processes": cores,
             "per_process": [o["updates_per_s"] for o in outs]}
    if "eval_share" in outs[0]:  # each process evaluates its own run: the mean over processes
        total |= {k: float(np.mean([o[k] for o in outs])) for k in ("eval_s", "eval_episodes_s", "checkpoint_s", "eval_share",
                                                         "eval_share_of_total")}
    return total


def peer_d3rlpy(python: str, obs: int, act: int, batch: int, steps: int, algo: str = "iql",
                warmup: int = 200) -> dict | None:
    """d3rlpy's ``algo`` (iql, cql or dt; peers/d3rlpy_iql.py) on synthetic data of these shapes, timed
    over ``steps`` updates after ``warmup`` untimed ones."""
    script = HERE / "peers" / "d3rlpy_iql.py"
    try:
        out = subprocess.run([python, str(script), "--algo", algo, "--obs", str(obs), "--act", str(act),
                              "--batch", str(batch), "--steps", str(steps), "--warmup", str(warmup)],
                             capture_output=True, text=True, timeout=1800)
    except (OSError, subprocess.TimeoutExpired) as err:
        return {"error": str(err)}
    if out.returncode != 0:
        return {"error": out.stderr.strip().splitlines()[-1] if out.stderr.strip() else "failed"}
    return json.loads(out.stdout.strip().splitlines()[-1])


def provenance() -> dict:
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=HERE).stdout.strip()
    return {"commit": commit, "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
            "machine": {"host": platform.node(), "processor": platform.processor(), "cpus": os.cpu_count(),
                        "jax": jax.__version__, "backend": jax.default_backend(),
                        "devices": [str(d) for d in jax.devices()]}}


def _commit_note(res: dict) -> list[str]:
    """A line saying which figures a resumed run measured at which commit (none if all at one)."""
    by_commit: dict[str, int] = {}
    for c in res.get("figure_commits", {}).values():
        by_commit[c] = by_commit.get(c, 0) + 1
    if len(by_commit) <= 1:
        return []
    parts = ", ".join(f"{n} at `{c[:10]}`" for c, n in by_commit.items())
    return [f"Resumed run: figures measured at more than one commit ({parts}; `figure_commits` in the "
            "JSON names each).", ""]


def _rate(x: float) -> str:
    """Updates per second for the tables: whole numbers from 100 up, three significant digits below
    (CQL and DT run at a few updates per second on a CPU, where '7' would hide a 15% difference)."""
    return f"{x:.0f}" if x >= 100 else f"{x:.3g}"


def to_markdown(res: dict) -> str:
    peak = res["matmul_peak_gflops"]
    lines = [f"# Throughput (commit `{res['commit'][:10]}`, {res['machine']['cpus']} CPUs, "
             f"{res['machine']['backend']}, jax {res['machine']['jax']})", "",
             f"Command: `{res['command']}`. fp32 matmul peak measured in this run: {peak:.1f} GFLOP/s "
             f"(one process, all cores), {res['matmul_peak_single_thread_gflops']:.1f} GFLOP/s (one thread)"
             + (f", {res['matmul_peak_eigen_gflops']:.1f} GFLOP/s (one process, all cores, XNNPACK products "
                "off: the `all_cores_eigen` layout; its rows still divide by the first figure)"
                if "matmul_peak_eigen_gflops" in res else "") + ". "
             "'% of peak' divides by the peak of the layout: one process on all cores uses the first; "
             "per-core processes use cores x the single-thread figure.", "",
             *_commit_note(res),
             f"'eval share': the time of one evaluation at the default protocol ({EVAL_EPISODES} episodes "
             f"of {EPISODE_STEPS} steps in lockstep, plus the checkpoint) over the training time of one "
             f"interval of {EVAL_INTERVAL:,} updates, in the same process (physics driven by the shipped "
             f"expert, so every episode is full length: the worst case; the agent's own policy call).", "",
             "| algo | shape | layout | updates/s | GFLOP/update | % of peak | eval s | eval share |",
             "|---|---|---|---:|---:|---:|---:|---:|"]
    for r in res["rows"]:
        gf = r["flops_per_update"] / 1e9
        layout_peak = (res["matmul_peak_single_thread_gflops"] * r["processes"]) if "processes" in r else peak
        lines.append(f"| {r['algo']} | {r['shape']} | {r['layout']} | {_rate(r['updates_per_s'])} | {gf:.3f} | "
                     f"{100 * r['updates_per_s'] * gf / layout_peak:.0f}% | "
                     + (f"{r['eval_s']:.2f} | {100 * r['eval_share']:.1f}% |" if "eval_share" in r else "| |"))
    if res.get("scaling"):
        lines += ["", "## Scaling (all cores, hopper shapes)", "",
                  "| algo | batch | hidden | dataset | updates/s | ms/update |", "|---|---:|---:|---:|---:|---:|"]
        for r in res["scaling"]:
            lines.append(f"| {r['algo']} | {r['batch']} | {r['hidden']} | {r['n_data']:,} | "
                         f"{_rate(r['updates_per_s'])} | {1000 / r['updates_per_s']:.2f} |")
    if res.get("peer"):
        lines += ["", "## Peer: d3rlpy (PyTorch, synthetic data of the same shapes and batch)", ""]
        for name, p in res["peer"].items():
            algo, shape = name.split(":", 1) if ":" in name else ("iql", name)  # iql's keys: the shape alone
            if "updates_per_s" in p:
                ours = next((r["updates_per_s"] for r in res["rows"]
                             if r["algo"] == algo and r["shape"] == shape and r["layout"] == "all_cores"), None)
                ratio = f"; qdot {algo.upper()} {_rate(ours)}: ratio {ours / p['updates_per_s']:.2f}x" if ours else ""
                lines.append(f"- {algo.upper()} {shape}: d3rlpy {p['updates_per_s']:.1f} updates/s at batch "
                             f"{p.get('batch')} (torch {p.get('torch')}, d3rlpy {p.get('d3rlpy')}){ratio}")
            else:
                lines.append(f"- {algo.upper()} {shape}: d3rlpy not measured ({p.get('error')})")
    return "\n".join(lines) + "\n"


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--algos", default=",".join(ALGOS))
    p.add_argument("--shapes", default=",".join(SHAPES))
    p.add_argument("--ks", default="1,2,4,8")
    p.add_argument("--ks-for", default="iql:hopper,qdot-icnn:hopper",
                   help="algo:shape pairs that get the K-seed rows (all pairs get the other layouts)")
    p.add_argument("--eigen-for", default="iql,qdot-icnn,iql-split,qdot-icnn-split,advw,td3bc",
                   help="algos that also get the all_cores_eigen row (one process, XNNPACK products off)")
    p.add_argument("--seconds", type=float, default=4.0, help="timed seconds per figure")
    p.add_argument("--steps-per-call", type=int, default=200,
                   help="updates per compiled call (the timing runs whole calls, at least two)")
    p.add_argument("--no-scaling", action="store_true")
    p.add_argument("--peer-python", default=str(HERE.parent / ".venv-d3rlpy" / "bin" / "python"))
    p.add_argument("--peer-steps", type=int, default=3000)
    p.add_argument("--peer-warmup", type=int, default=200, help="untimed d3rlpy updates before the timed ones")
    p.add_argument("--peer-algos", default=None,
                   help="comma-separated d3rlpy peers among iql, cql, dt, or 'none' (default: iql, and cql / "
                        "dt when --algos has them)")
    p.add_argument("--out", default=str(HERE / "results" / "throughput"))
    p.add_argument("--resume-other-commit", action="store_true",
                   help="keep the figures of an interrupted run of the same command made at another commit "
                        "(each figure's commit is recorded in figure_commits)")
    a = p.parse_args()
    if a.worker:
        print(json.dumps(measure(**json.loads(a.worker))))
        return
    cores = os.cpu_count() or 1
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    # Resumable: every figure is saved to <out>.partial.json as soon as it is measured; a rerun of the
    # same command at the same commit keeps those and measures only the rest.
    partial = out.with_suffix(".partial.json")
    res = {**provenance(), "rows": [], "scaling": [], "peer": {}, "done": {}, "figure_commits": {}}
    if partial.exists():
        old = json.loads(partial.read_text())
        same_commit = old.get("commit") == res["commit"]
        command = res["command"].replace(" --resume-other-commit", "")
        if old.get("command") == command and (same_commit or a.resume_other_commit):
            old.setdefault("figure_commits", {k: old["commit"] for k in old["done"]})
            res = {**old, "commit": res["commit"], "command": command}
            print(f"resuming {partial}: {len(res['done'])} figures kept (measured at "
                  f"{sorted(set(res['figure_commits'].values()))})", flush=True)

    def once(key: str, fn, section: str | None = None):
        if key not in res["done"]:
            value = fn()
            res["done"][key] = value
            res["figure_commits"][key] = res["commit"]
            if section == "peer":
                res["peer"][key.split(":", 1)[1]] = value
            elif section:
                res[section].append(value)
            partial.write_text(json.dumps(res, indent=2))
            print(json.dumps(value), flush=True)
        return res["done"][key]

    env1 = {**os.environ, "XLA_FLAGS": SINGLE_THREAD}
    res["matmul_peak_gflops"] = once("peak", matmul_peak)
    res["matmul_peak_single_thread_gflops"] = once("peak_single_thread", lambda: float(subprocess.run(
        ["taskset", "-c", "0", sys.executable, "-c",
         "import sys; sys.path.insert(0, %r); from throughput import matmul_peak; print(matmul_peak())" % str(HERE)],
        capture_output=True, text=True, env=env1).stdout.strip().splitlines()[-1]))
    res["matmul_peak_eigen_gflops"] = once("peak_eigen", lambda: float(subprocess.run(
        [sys.executable, "-c",
         "import sys; sys.path.insert(0, %r); from throughput import matmul_peak; print(matmul_peak())" % str(HERE)],
        capture_output=True, text=True, env={**os.environ, "XLA_FLAGS": ALL_CORES_EIGEN}).stdout.strip().splitlines()[-1]))
    ks = [int(x) for x in a.ks.split(",")]
    for shape in a.shapes.split(","):
        for algo in a.algos.split(","):
            base = {"algo": algo, "shape": shape, "min_seconds": a.seconds, "steps_per_call": a.steps_per_call}
            once(f"row:{algo}:{shape}:all_cores",
                 lambda: {**measure(**base, eval_share=True), "layout": "all_cores"}, "rows")
            once(f"row:{algo}:{shape}:per_core",
                 lambda: {**per_core({**base, "eval_share": True}, cores), "layout": f"per_core x{cores}"}, "rows")
            if algo in a.eigen_for.split(","):
                once(f"row:{algo}:{shape}:all_cores_eigen",
                     lambda: {**all_cores_eigen(base), "layout": "all_cores_eigen"}, "rows")
            for k in ks if f"{algo}:{shape}" in a.ks_for.split(",") else ():
                for layout in ("vmap", "unroll") if k > 1 else ():
                    once(f"row:{algo}:{shape}:{layout}_{k}",
                         lambda: {**measure(**base, k=k, layout=layout), "layout": f"{layout}_{k}"}, "rows")
    if not a.no_scaling:
        for algo in ("iql", "qdot-icnn"):
            for kw in ({"batch": 256}, {"batch": 1024}, {"batch": 4096}, {"hidden": 512}, {"hidden": 1024},
                       {"n_data": 1_000_000}, {"n_data": 2_000_000}):
                once(f"scaling:{algo}:{json.dumps(kw)}",
                     lambda: measure(algo=algo, shape="hopper", min_seconds=a.seconds,
                                     steps_per_call=a.steps_per_call, **kw), "scaling")
    if a.peer_algos is None:
        peer_algos = [x for x in PEER_ALGOS if x == "iql" or x in a.algos.split(",")]
    else:
        peer_algos = [x for x in a.peer_algos.split(",") if x and x != "none"]
        unknown = sorted(set(peer_algos) - set(PEER_ALGOS))
        if unknown:
            p.error(f"--peer-algos: unknown {', '.join(unknown)} (expected some of {', '.join(PEER_ALGOS)} or none)")
    if Path(a.peer_python).exists():
        for shape in a.shapes.split(","):
            obs, act = SHAPES[shape]
            for peer in peer_algos:  # IQL's key stays peer:<shape>, as in earlier runs' JSON
                key = f"peer:{shape}" if peer == "iql" else f"peer:{peer}:{shape}"
                batch = agents.get(peer).batch_size
                once(key, lambda: peer_d3rlpy(a.peer_python, obs, act, batch, a.peer_steps, peer, a.peer_warmup),
                     "peer")
    res.pop("done")
    out.with_suffix(".json").write_text(json.dumps(res, indent=2))
    out.with_suffix(".md").write_text(to_markdown(res))
    partial.unlink(missing_ok=True)
    print(to_markdown(res))


if __name__ == "__main__":
    main()
