"""Behaviour policies shipped inside the package, and how they are chosen from a SAC run.

``ship(run_dir, env_id)`` turns a behaviour run (``qdot.data.behaviour``) into
``qdot/data/policies/<env_id>/``:

* ``expert.msgpack``   the final SAC actor;
* ``medium.msgpack``   the snapshot whose deterministic return (``evals.jsonl``) is closest to one
                       third of the expert's;
* ``replay_actions.npz`` the actions of the training run up to the medium snapshot, from which
                       medium-replay is rebuilt by re-simulation (``behaviour.replay_actions``);
* ``policies.json``    steps, measured returns (expert and random over 100 episodes), the training
                       config and the versions.

The actors are qdot's own ``SquashedGaussianActor``: loading them needs nothing but qdot.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from qdot.agents import sac

POLICY_ROOT = Path(__file__).resolve().parent / "policies"
#: Reference returns are means over this many episodes (SPEC §6).
REFERENCE_EPISODES = 100
#: Seed offset of the reference-return episodes.
REFERENCE_SEED_OFFSET = 20_000


def policy_dir(env_id: str, root: Path = POLICY_ROOT) -> Path:
    return Path(root) / env_id


def _template(env_id: str):
    import gymnasium as gym

    env = gym.make(env_id)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    actor = sac.SquashedGaussianActor(tuple(sac.SACConfig().hidden_dims), act_dim)
    return actor, actor.init(jax.random.PRNGKey(0), jnp.zeros((1, obs_dim)))


def load_policy(env_id: str, which: str, root: Path = POLICY_ROOT):
    """(actor module, params) of a shipped policy ('medium' or 'expert')."""
    from qdot.data.transitions import DataError

    path = policy_dir(env_id, root) / f"{which}.msgpack"
    if not path.exists():
        raise DataError(f"{path}: file not found (no shipped {which} behaviour policy for {env_id}; "
                        f"train one with `python -m qdot.data.behaviour --env-id {env_id}` and ship it)")
    actor, template = _template(env_id)
    return actor, serialization.from_bytes(template, path.read_bytes())


def policy_returns(actor, params, env_id: str, episodes: int, seed: int, stochastic: bool) -> np.ndarray:
    from qdot.training import evaluation

    if not stochastic:
        det = jax.jit(lambda o: sac.act(actor.apply, params, o))
        return evaluation.evaluate(lambda o: np.asarray(det(o)), env_id, episodes, seed)
    sample = jax.jit(lambda o, k: sac.act(actor.apply, params, o, k))
    state = {"key": jax.random.PRNGKey(seed)}

    def policy(o):
        state["key"], k = jax.random.split(state["key"])
        return np.asarray(sample(o, k))

    return evaluation.evaluate(policy, env_id, episodes, seed)


def ship(run_dir, env_id: str, root: Path = POLICY_ROOT, episodes: int = REFERENCE_EPISODES) -> dict:
    """Choose expert and medium from a behaviour run and copy them (with replay actions) into ``root``."""
    from qdot.data.generate import random_returns

    run_dir = Path(run_dir)
    evals = [json.loads(x) for x in (run_dir / "evals.jsonl").read_text().splitlines() if x.strip()]
    cfg = json.loads((run_dir / "config.json").read_text())
    final_step = evals[-1]["step"]
    out = policy_dir(env_id, root)
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(run_dir / "policies" / f"step_{final_step:07d}.msgpack", out / "expert.msgpack")
    actor, expert = load_policy(env_id, "expert", root)
    seed = cfg["seed"] + REFERENCE_SEED_OFFSET
    expert_det = policy_returns(actor, expert, env_id, episodes, seed, stochastic=False)
    expert_sto = policy_returns(actor, expert, env_id, episodes, seed, stochastic=True)
    target = expert_det.mean() / 3.0
    medium = min(evals[:-1] or evals, key=lambda e: abs(e["return_mean"] - target))
    shutil.copyfile(run_dir / "policies" / f"step_{medium['step']:07d}.msgpack", out / "medium.msgpack")
    actions = np.load(run_dir / "actions.npy")[: medium["step"]]
    np.savez_compressed(out / "replay_actions.npz", actions=actions)
    rnd = random_returns(env_id, episodes, seed)
    meta = {
        "env_id": env_id, "algorithm": "SAC (qdot.agents.sac)", "training": cfg,
        "expert_step": final_step, "medium_step": medium["step"],
        "medium_snapshot_return": medium["return_mean"],
        "expert_return_deterministic": float(expert_det.mean()),
        "expert_return_stochastic": float(expert_sto.mean()),
        "random_return": float(rnd.mean()), "reference_episodes": episodes,
        "replay_seed": cfg["seed"],
    }
    (out / "policies.json").write_text(json.dumps(meta, indent=2))
    return meta


def shipped(env_id: str, root: Path = POLICY_ROOT) -> dict | None:
    p = policy_dir(env_id, root) / "policies.json"
    return json.loads(p.read_text()) if p.exists() else None
