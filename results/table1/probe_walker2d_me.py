"""Why IQL collapses on walker2d-medium-expert-v5: Q and V at the initial states, policy vs data actions,
and the first steps of one evaluation episode. Reads a run directory with its checkpoint (default: IQL, seed 2, the one kept).

    python results/table1/probe_walker2d_me.py [RUN_DIR]"""
import sys

import gymnasium as gym
import h5py
import jax.numpy as jnp
import numpy as np

from pathlib import Path

import qdot

DATA = str(Path.home() / '.qdot/data/generated') + '/'
RUN = sys.argv[1] if len(sys.argv) > 1 else "results/table1/runs/iql/walker2d-medium-expert-v5/default/s2"
r = qdot.load_run(RUN); ag = r.agent
Q = lambda s, a: np.asarray(jnp.min(ag.critic.apply_fn(ag.critic.params, jnp.asarray(s), jnp.asarray(a)), axis=0))
V = lambda s: np.asarray(ag.value.apply_fn(ag.value.params, jnp.asarray(s)))
with h5py.File(DATA + 'walker2d-medium-expert-v5.hdf5') as f:
    obs = f['observations'][:]; act = f['actions'][:]; term = f['terminals'][:]; tout = f['timeouts'][:]
n_med = len(h5py.File(DATA + 'walker2d-medium-v5.hdf5')['rewards'])
ends = np.flatnonzero(term | tout); starts = np.r_[0, ends[:-1] + 1]
med, exp = starts[starts < n_med], starts[starts >= n_med]
print('episodes: medium', len(med), 'expert', len(exp))
for name, idx in (('medium', med), ('expert', exp)):
    s, a = obs[idx], act[idx]
    pa = r.act(s)
    print(f'{name} initial states: Q(s,a_data) {Q(s,a).mean():.2f}  Q(s,pi) {Q(s,pa).mean():.2f}  V {V(s).mean():.2f}  '
          f'|pi - a_data| {np.linalg.norm(pa - a, axis=1).mean():.3f}')
# all states: where does pi sit relative to medium and expert actions?
for name, sl in (('medium', slice(0, n_med)), ('expert', slice(n_med, None))):
    i = np.arange(len(obs))[sl][::997]
    pa = r.act(obs[i])
    print(f'{name} states (every 997th): Q(s,a) {Q(obs[i],act[i]).mean():.2f} Q(s,pi) {Q(obs[i],pa).mean():.2f} '
          f'V {V(obs[i]).mean():.2f} |pi-a| {np.linalg.norm(pa-act[i],axis=1).mean():.3f} frac|pi|>0.99 {(np.abs(pa)>0.99).mean():.3f}')
env = gym.make('Walker2d-v5'); o, _ = env.reset(seed=0)
for t in range(1000):  # one evaluation-style episode: deterministic policy, every third step printed
    a = r.act(o[None])[0]
    if t % 3 == 0:
        print(t, 'a', np.round(a, 2), 'Q(s,pi)', round(float(Q(o[None], a[None])[0]), 2), 'V', round(float(V(o[None])[0]), 2),
              'height', round(float(o[0]), 3), 'angle', round(float(o[1]), 3))
    o, rew, te, tr, _ = env.step(a)
    if te or tr:
        print('episode ends at step', t + 1, 'terminated' if te else 'truncated', 'height', round(float(o[0]), 3), 'angle', round(float(o[1]), 3))
        break
for name, idx in (('medium', med), ('expert', exp)):
    h = np.stack([obs[i:i + 30, 0] for i in idx[:200] if i + 30 < len(obs)])
    print(name, 'data: torso height, steps 0, 3, ..., 27 (mean of 200 episodes):', np.round(h.mean(0)[::3], 3))
    g = np.stack([obs[i:i + 30, 1] for i in idx[:200] if i + 30 < len(obs)])
    print(name, 'data: torso angle, steps 0, 3, ..., 27 (mean of 200 episodes):', np.round(g.mean(0)[::3], 3),
          'largest |angle| in the first 30 steps:', round(float(np.abs(g).max()), 3))
