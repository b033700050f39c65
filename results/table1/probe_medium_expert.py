"""Where Q-DOT's largest gain over IQL (halfcheetah-medium-expert-v5, +9.8) comes from: how each
policy's actions, and the AWR weights each one is trained with, split between a medium-expert
dataset's medium half (the rows of <env>-medium-v5, which `qdot data make` writes first) and its
expert half (the rest).

Reads two run directories with their checkpoints: the same seed of IQL and of Q-DOT. Their critics
and value functions are bit-identical (Q-DOT's V and Q updates never read psi or the policy), so
one critic serves both (checked on 4,096 transitions). For every 97th state of each half it prints:

* ||pi(s) - a|| to the data's action, Q(s, pi(s)) - Q(s, a), and the share of policy coordinates
  beyond 0.99, for both policies;
* the share of the AWR weight w = min(exp(beta A), 100) that falls on each half, with IQL's
  advantage A(s, a) and Q-DOT's A(s, T(s, a)) (the policy regresses on a, or on T);
* for Q-DOT, ||T(s, a) - a|| and A(s, T) - A(s, a) on each half.

    python results/table1/probe_medium_expert.py [DATASET [IQL_RUN_DIR QDOT_RUN_DIR]]

DATASET defaults to halfcheetah-medium-expert-v5; the run directories to
results/table1/probe_me/{iql,qdot}/DATASET/default/s0 (made by the command in RESULTS.md).
"""
import sys
from pathlib import Path

import h5py
import jax.numpy as jnp
import numpy as np

import qdot
from qdot.agents import losses, qdot as qdot_agent

ROOT = Path("results/table1/probe_me")
DATASET = sys.argv[1] if len(sys.argv) > 1 else "halfcheetah-medium-expert-v5"
IQL_RUN, QDOT_RUN = (sys.argv[2:4] if len(sys.argv) > 3 else
                     [ROOT / f"{a}/{DATASET}/default/s0" for a in ("iql", "qdot")])
DATA = Path.home() / ".qdot/data/generated"
with h5py.File(DATA / f"{DATASET.replace('-medium-expert', '-medium')}.hdf5") as f:
    N_MED = len(f["rewards"])  # the medium dataset's rows come first in medium-expert
iql_run, qdot_run = qdot.load_run(str(IQL_RUN)), qdot.load_run(str(QDOT_RUN))
BETA, MAX_W = qdot_run.config["agent"]["beta"], qdot_run.config["agent"]["max_weight"]  # 3, 100
ag = qdot_run.agent
q_fn = lambda s, a: np.asarray(jnp.min(ag.critic.apply_fn(ag.critic.params, jnp.asarray(s), jnp.asarray(a)), axis=0))
v_fn = lambda s: np.asarray(ag.value.apply_fn(ag.value.params, jnp.asarray(s)))
with h5py.File(DATA / f"{DATASET}.hdf5") as f:
    obs, act = f["observations"][:], f["actions"][:]
i_ag = iql_run.agent
s0 = jnp.asarray(obs[:4096])
same = bool(np.array_equal(q_fn(obs[:4096], act[:4096]),
                           np.asarray(jnp.min(i_ag.critic.apply_fn(i_ag.critic.params, s0, jnp.asarray(act[:4096])), axis=0))))
print(f"{DATASET}: medium rows 0..{N_MED - 1}, expert rows {N_MED}..{len(obs) - 1}")
print(f"runs: {IQL_RUN} (step {iql_run.step}), {QDOT_RUN} (step {qdot_run.step}); critics identical: {same}")

parts = {"medium": np.arange(0, N_MED, 97), "expert": np.arange(N_MED, len(obs), 97)}
w_tot = {"iql": 0.0, "qdot": 0.0}
rows = {}
for name, idx in parts.items():
    s, a = obs[idx], act[idx]
    v = v_fn(s)
    t = np.asarray(qdot_agent.transport_actions(ag, jnp.asarray(s), jnp.asarray(a)))
    adv_a, adv_t = q_fn(s, a) - v, q_fn(s, t) - v
    w_i, w_q = (np.asarray(losses.awr_weights(jnp.asarray(x), BETA, MAX_W)) for x in (adv_a, adv_t))
    rows[name] = dict(n=len(idx), w_i=w_i.sum(), w_q=w_q.sum(), dist_t=np.linalg.norm(t - a, axis=1).mean(),
                      gain_t=(adv_t - adv_a).mean(), adv_a=adv_a.mean(), adv_t=adv_t.mean(),
                      clip_i=(w_i >= MAX_W).mean(), clip_q=(w_q >= MAX_W).mean())
    for algo, run in (("iql", iql_run), ("qdot", qdot_run)):
        pa = run.act(s)
        rows[name][algo] = dict(dist=np.linalg.norm(pa - a, axis=1).mean(), dq=(q_fn(s, pa) - q_fn(s, a)).mean(),
                                sat=(np.abs(pa) > 0.99).mean())
    w_tot["iql"] += rows[name]["w_i"]; w_tot["qdot"] += rows[name]["w_q"]

for name, r in rows.items():
    print(f"\n{name} half ({r['n']} states, every 97th)")
    print(f"  data actions |a|>0.99 per coordinate: {(np.abs(act[parts[name]]) > 0.99).mean():.3f}")
    for algo in ("iql", "qdot"):
        p = r[algo]
        print(f"  {algo:4s} policy: ||pi - a|| {p['dist']:.3f}  Q(s,pi) - Q(s,a) {p['dq']:+.2f}  |pi|>0.99 {p['sat']:.3f}")
    print(f"  AWR weight share: IQL (A(s,a)) {r['w_i'] / w_tot['iql']:.3f}   Q-DOT (A(s,T)) {r['w_q'] / w_tot['qdot']:.3f}")
    print(f"  mean weight: IQL {r['w_i'] / r['n']:.2f}  Q-DOT {r['w_q'] / r['n']:.2f};  clipped at 100: IQL {r['clip_i']:.3f}  Q-DOT {r['clip_q']:.3f}")
    print(f"  advantage: A(s,a) {r['adv_a']:+.3f}  A(s,T) {r['adv_t']:+.3f}  (gain {r['gain_t']:+.3f});  ||T - a|| {r['dist_t']:.3f}")
