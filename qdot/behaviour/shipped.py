"""The behaviour policies shipped inside the package (``qdot/behaviour/policies/<env_id>/``), the
uniform random and SAC policies as single-observation policies, and random reference returns.

A shipped folder holds ``expert.msgpack`` and ``medium.msgpack`` (SAC actors,
:class:`qdot.networks.policy.SquashedGaussianActor`), ``replay_actions.npz`` (the training run's
actions up to the medium snapshot) and ``policies.json`` (steps and measured returns); see
:mod:`qdot.behaviour.ship`, which writes them for the ``third`` recipe (``policies/<env_id>/``), and
:mod:`qdot.behaviour.choose`, which writes them for the ``d4rl`` recipe (``policies/<env_id>/d4rl/``).
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from qdot.behaviour import sac
from qdot.envs import rollout
from qdot.errors import DataError

POLICY_ROOT = Path(__file__).resolve().parent / "policies"
#: Reference returns are means over this many episodes.
REFERENCE_EPISODES = 100


def policy_dir(env_id: str, root: Path = POLICY_ROOT, recipe: str = "third") -> Path:
    """``<root>/<env_id>`` (recipe ``third``) or ``<root>/<env_id>/<recipe>`` (e.g. ``d4rl``)."""
    return Path(root) / env_id if recipe == "third" else Path(root) / env_id / recipe


def shipped(env_id: str, root: Path = POLICY_ROOT, recipe: str = "third") -> dict | None:
    """The shipped ``policies.json`` of ``env_id`` and ``recipe`` (None when qdot ships none)."""
    p = policy_dir(env_id, root, recipe) / "policies.json"
    return json.loads(p.read_text()) if p.exists() else None


def _template(env_id: str):
    import gymnasium as gym

    env = gym.make(env_id)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    actor = sac.SquashedGaussianActor(tuple(sac.SACConfig().hidden_dims), act_dim)
    return actor, actor.init(jax.random.PRNGKey(0), jnp.zeros((1, obs_dim)))


def require(env_id: str, which: str, root: Path = POLICY_ROOT, recipe: str = "third") -> Path:
    """The path of the shipped policy ('medium' or 'expert') of ``recipe``; a one-line DataError that
    names it, and how to make it, when it is not there."""
    path = policy_dir(env_id, root, recipe) / f"{which}.msgpack"
    if not path.exists():
        how = (f"train one with `python -m qdot.behaviour.train --env-id {env_id}` and ship it" if recipe == "third"
               else f"choose one with `python -m qdot.behaviour.choose behaviour/<env> {env_id} --target {which} "
                    f"--ship`")
        raise DataError(f"{path}: file not found (no shipped {which} behaviour policy of the {recipe} recipe for "
                        f"{env_id}; {how})")
    return path


def load_policy(env_id: str, which: str, root: Path = POLICY_ROOT, recipe: str = "third"):
    """(actor module, params) of a shipped policy ('medium' or 'expert') of ``recipe``."""
    return actor_of(env_id, require(env_id, which, root, recipe).read_bytes())


def actor_of(env_id: str, data: bytes):
    """(actor module, params) of serialised SAC actor parameters (a snapshot or a shipped policy)."""
    actor, template = _template(env_id)
    return actor, serialization.from_bytes(template, data)


def uniform_policy(env, seed: int) -> rollout.Policy:
    """Uniform random actions in the action box, from ``numpy.random.default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    return lambda obs, i: rng.uniform(low, high).astype(np.float32)


def sac_policy(actor, params, seed: int) -> rollout.Policy:
    """The stochastic SAC policy, one fresh key per step (fold_in of the step index)."""
    base = jax.random.PRNGKey(seed)
    sample = jax.jit(lambda o, i: sac.act(actor.apply, params, o[None], jax.random.fold_in(base, i))[0])
    return lambda obs, i: np.asarray(sample(np.asarray(obs, np.float32), i))


def random_returns(env_id: str, episodes: int, seed: int) -> np.ndarray:
    """Returns of the uniform random policy (seeded with ``seed``) over ``episodes`` consecutive
    episodes, episode k reset with ``seed + k``."""
    import gymnasium as gym

    env = gym.make(env_id)
    return rollout.episode_returns(env, uniform_policy(env, seed), episodes, seed)
