"""Training the behaviour policies of the generated datasets (SAC on Gymnasium MuJoCo ``-v5``).

    python -m qdot.behaviour.train --env-id Hopper-v5     # writes behaviour/hopper/; resumes there

``train_behaviour(env_id, out_dir, ...)`` writes into ``out_dir``:

* ``policies/step_<N>.msgpack``  actor parameters every ``snapshot_every`` steps (small; shipped);
* ``evals.jsonl``                 the deterministic return of every snapshot (``eval_episodes`` episodes);
* ``actions.npy``                 every action taken, in order. With the reset seeds (seed + episode
                                  index) this reproduces the replay buffer exactly by re-simulation
                                  in MuJoCo, which is how medium-replay is rebuilt without storing it;
* ``state/``                      the full resumable state (agent, buffer, simulator state, RNGs),
                                  written atomically every ``state_every`` steps (large; not shipped).

Environment steps and updates alternate in blocks of ``update_every`` (SpinningUp's SAC schedule:
after each block of env steps, as many updates in one compiled call).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from qdot.behaviour import sac
from qdot.envs import rollout

BUFFER_KEYS = ("observations", "actions", "rewards", "masks", "next_observations")


@dataclasses.dataclass
class BehaviourConfig:
    """How a behaviour policy is trained."""

    env_id: str = "Hopper-v5"
    """Gymnasium task."""
    total_steps: int = 1_000_000
    """Environment steps (D4RL's SAC: 1M for hopper and walker2d)."""
    seed: int = 0
    """Seed of the networks, exploration and the simulator resets."""
    learning_starts: int = 10_000
    """Uniform random actions before the first update."""
    update_every: int = 50
    """Environment steps per block; each block is followed by as many SAC updates."""
    batch_size: int = 256
    """SAC minibatch size."""
    snapshot_every: int = 20_000
    """Steps between policy snapshots (and their deterministic evaluation)."""
    eval_episodes: int = 10
    """Episodes per snapshot evaluation."""
    state_every: int = 50_000
    """Steps between full resumable states."""


def _insert(buffer, block, start):
    return {k: jax.lax.dynamic_update_slice_in_dim(buffer[k], block[k], start, axis=0) for k in buffer}


def _make_train_block(n_updates: int, batch_size: int):
    def block(agent, buffer, size, key):
        def body(agent, k):
            idx = jax.random.randint(k, (batch_size,), 0, size)
            return sac.update(agent, {name: v[idx] for name, v in buffer.items()})

        key, sub = jax.random.split(key)
        agent, metrics = jax.lax.scan(body, agent, jax.random.split(sub, n_updates))
        return agent, key, jax.tree_util.tree_map(jnp.mean, metrics)

    return jax.jit(block)


def replay_actions(env_id: str, actions: np.ndarray, seed: int) -> dict[str, np.ndarray]:
    """Re-simulate a recorded action sequence from the same reset seeds (seed + episode index).

    MuJoCo is deterministic, so this rebuilds a training run's replay buffer exactly (same
    Gymnasium and MuJoCo versions) from its actions alone: medium-replay needs no stored buffer,
    and a behaviour run can resume on a machine that kept only the small shipped files.
    """
    import gymnasium as gym

    actions = np.asarray(actions, np.float32)
    out = rollout.rollout_steps(gym.make(env_id), lambda obs, i: actions[i], len(actions), seed)
    out["masks"] = 1.0 - out["terminals"].astype(np.float32)
    return out


def _integration_state(u) -> list[float]:
    """MuJoCo's full integration state (mjSTATE_INTEGRATION: time, qpos, qvel, act, the solver's
    warm start qacc_warmstart, ...). qpos and qvel alone are not enough for an exact resume: the
    constraint solver starts from qacc_warmstart, and without it the resumed trajectory differs
    (by ~5e-12 after one step on Walker2d-v5, then chaotically more)."""
    import mujoco

    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(u.model, spec))
    mujoco.mj_getState(u.model, u.data, state, spec)
    return state.tolist()


def _set_integration_state(u, state: list[float]) -> None:
    import mujoco

    mujoco.mj_setState(u.model, u.data, np.asarray(state, np.float64), mujoco.mjtState.mjSTATE_INTEGRATION)
    mujoco.mj_forward(u.model, u.data)


def _save_state(out: Path, state: dict, buffer_np: dict, env_state: dict) -> None:
    tmp = out / "state.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    (tmp / "agent.msgpack").write_bytes(serialization.to_bytes(state))
    np.savez(tmp / "buffer.npz", **buffer_np)
    (tmp / "env.json").write_text(json.dumps(env_state))
    final = out / "state"
    old = out / "state.old"
    shutil.rmtree(old, ignore_errors=True)
    if final.exists():
        os.replace(final, old)
    os.replace(tmp, final)
    shutil.rmtree(old, ignore_errors=True)


def train_behaviour(cfg: BehaviourConfig, out_dir, log=print) -> Path:
    import gymnasium as gym

    out = Path(out_dir)
    (out / "policies").mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(dataclasses.asdict(cfg), indent=2))
    env = gym.make(cfg.env_id)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    agent = sac.create(sac.SACConfig(), obs_dim, act_dim, cfg.seed)
    key = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), 1)
    np_rng = np.random.default_rng(cfg.seed)
    buffer = {k: np.zeros((cfg.total_steps, d), np.float32) for k, d in
              (("observations", obs_dim), ("actions", act_dim), ("next_observations", obs_dim))}
    buffer |= {"rewards": np.zeros(cfg.total_steps, np.float32), "masks": np.zeros(cfg.total_steps, np.float32)}
    step, episode = 0, 0
    obs, _ = env.reset(seed=cfg.seed)
    if (out / "state").exists():
        template = {"agent": agent, "key": key}
        state = serialization.from_bytes(template, (out / "state" / "agent.msgpack").read_bytes())
        agent, key = state["agent"], state["key"]
        es = json.loads((out / "state" / "env.json").read_text())
        if (out / "state" / "buffer.npz").exists():
            with np.load(out / "state" / "buffer.npz") as saved:
                for k in BUFFER_KEYS:
                    buffer[k][: len(saved[k])] = saved[k]
        else:  # only the shipped files survived: rebuild the buffer by re-simulation
            replayed = replay_actions(cfg.env_id, np.load(out / "actions.npy")[: es["step"]], cfg.seed)
            for k in BUFFER_KEYS:
                buffer[k][: es["step"]] = replayed[k]
        step, episode = es["step"], es["episode"]
        np_rng.bit_generator.state = es["np_rng"]
        env.reset(seed=cfg.seed + episode)
        env.unwrapped.set_state(np.asarray(es["qpos"]), np.asarray(es["qvel"]))
        if "mj_state" in es:  # states saved before this key resumed from qpos/qvel only (inexact)
            _set_integration_state(env.unwrapped, es["mj_state"])
        env._elapsed_steps = es["elapsed"]  # the TimeLimit wrapper's counter
        obs = np.asarray(es["obs"], np.float32)
        # snapshots taken after the saved state are redone (identically) by the resumed run
        if (out / "evals.jsonl").exists():
            keep = [ln for ln in (out / "evals.jsonl").read_text().splitlines()
                    if ln.strip() and json.loads(ln)["step"] <= step]
            (out / "evals.jsonl").write_text("".join(ln + "\n" for ln in keep))
        log(f"resumed {cfg.env_id} at step {step}")
    dev_buffer = {k: jnp.asarray(v) for k, v in buffer.items()}
    insert = jax.jit(_insert, donate_argnums=0)
    train_block = _make_train_block(cfg.update_every, cfg.batch_size)
    policy_act = jax.jit(lambda p, o, k: sac.act(agent.actor.apply_fn, p, o, k))
    det_act = jax.jit(lambda p, o: sac.act(agent.actor.apply_fn, p, o))
    t0, metrics = time.time(), {}
    while step < cfg.total_steps:
        start = step
        for _ in range(cfg.update_every):
            if step < cfg.learning_starts:
                action = np_rng.uniform(-1.0, 1.0, act_dim).astype(np.float32)
            else:
                key, k = jax.random.split(key)
                action = np.asarray(policy_act(agent.actor.params, obs[None], k))[0]
            next_obs, reward, term, trunc, _ = env.step(action)
            buffer["observations"][step] = obs; buffer["actions"][step] = action
            buffer["rewards"][step] = reward; buffer["masks"][step] = 0.0 if term else 1.0
            buffer["next_observations"][step] = next_obs
            step += 1
            obs = next_obs
            if term or trunc:
                episode += 1
                obs, _ = env.reset(seed=cfg.seed + episode)
        block = {k: jnp.asarray(buffer[k][start:step]) for k in BUFFER_KEYS}
        dev_buffer = insert(dev_buffer, block, start)
        if step >= cfg.learning_starts:
            agent, key, metrics = train_block(agent, dev_buffer, step, key)
        if step % cfg.snapshot_every == 0 or step == cfg.total_steps:
            (out / "policies" / f"step_{step:07d}.msgpack").write_bytes(serialization.to_bytes(agent.actor.params))
            returns = rollout.lockstep_episodes(lambda o: np.asarray(det_act(agent.actor.params, o)), cfg.env_id,
                                                rollout.episode_seeds(cfg.seed, cfg.eval_episodes))
            rec = {"step": step, "return_mean": float(returns.mean()), "return_std": float(returns.std()),
                   "episodes": cfg.eval_episodes, "wall_s": time.time() - t0,
                   **{k: float(v) for k, v in jax.device_get(metrics).items()}}
            with open(out / "evals.jsonl", "a") as f:
                f.write(json.dumps(rec) + "\n")
            log(json.dumps(rec))
        if step % cfg.state_every == 0 or step == cfg.total_steps:
            u = env.unwrapped
            env_state = {"step": step, "episode": episode, "np_rng": np_rng.bit_generator.state,
                         "qpos": u.data.qpos.tolist(), "qvel": u.data.qvel.tolist(),
                         "mj_state": _integration_state(u),
                         "elapsed": int(env._elapsed_steps), "obs": np.asarray(obs).tolist()}
            _save_state(out, {"agent": agent, "key": key}, {k: v[:step] for k, v in buffer.items()}, env_state)
            np.save(out / "actions.tmp.npy", buffer["actions"][:step])
            os.replace(out / "actions.tmp.npy", out / "actions.npy")
    return out


if __name__ == "__main__":
    import tyro

    cfg = tyro.cli(BehaviourConfig)
    name = cfg.env_id.split("-")[0].lower()
    train_behaviour(cfg, Path("behaviour") / name, log=lambda m: print(m, flush=True, file=sys.stderr))
