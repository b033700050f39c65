"""Datasets qdot makes itself with D4RL's recipe on Gymnasium MuJoCo ``-v5`` tasks.

Two recipes (:mod:`qdot.behaviour.recipes`): ``third`` (ids ``<env>-<kind>-v5``, below) and ``d4rl``
(ids ``<env>-<kind>-d4rl-v5``: medium and expert matched to D4RL v2's data returns, chosen and shipped
by :mod:`qdot.behaviour.choose` into ``policies/<env_id>/d4rl/``; random, medium and expert made by
:func:`qdot.envs.rollout.lockstep_transitions`, many environments in lockstep with one batched policy
call per time step; medium-replay and medium-expert as below). The ``third`` recipe:

* random:        1M steps of uniform random actions;
* medium:        1M steps of the stochastic medium SAC policy (about 1/3 of the expert's return);
* expert:        1M steps of the stochastic expert SAC policy;
* medium-replay: the SAC replay buffer up to the medium snapshot, rebuilt by re-simulating the
                 shipped training actions from the training's reset seeds;
* medium-expert: medium followed by expert.

Behaviour policies come from :mod:`qdot.behaviour.shipped` (shipped inside the package); every
rollout is :func:`qdot.envs.rollout.rollout_steps`. Files are
written in D4RL's layout (observations, actions, next_observations, rewards, terminals, timeouts,
infos/qpos, infos/qvel) with the metadata as root attributes. The same id, size and seed give a
byte-identical file: HDF5 object timestamps are off and no wall-clock time is stored.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Optional

import h5py
import numpy as np

from qdot.behaviour import recipes, shipped
from qdot.behaviour.shipped import REFERENCE_EPISODES, random_returns, sac_policy, uniform_policy
from qdot.data import registry
from qdot.envs import rollout
from qdot.envs.rollout import rollout_steps
from qdot.errors import DataError, writing

#: D4RL's datasets hold 1M transitions.
DEFAULT_SIZE = 1_000_000
#: Seed offset (added to the dataset's seed) of the random reference return of a dataset made
#: without shipped policies (with shipped policies, the reference returns are those measured when
#: shipping, see ship.SHIP_REFERENCE_SEED_OFFSET). Its value fixes those files' bytes.
DATASET_REFERENCE_SEED_OFFSET = 10_000
#: Seed offsets of the policy rollouts of medium and expert (distinct from training seeds).
ROLLOUT_SEED_OFFSET = {"medium": 30_000, "expert": 40_000}

def close_last_episode(arrays: dict) -> dict:
    """D4RL marks the last row of a file as a time-out when the episode did not end there."""
    if len(arrays["terminals"]) and not (arrays["terminals"][-1] or arrays["timeouts"][-1]):
        arrays["timeouts"][-1] = True
    return arrays


def write_d4rl_file(path: Path, arrays: dict[str, np.ndarray], attrs: dict) -> None:
    """Write a D4RL-layout HDF5 file atomically and reproducibly (no timestamps)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with h5py.File(tmp, "w") as f:
        for key in sorted(arrays):
            f.create_dataset(key, data=arrays[key], track_times=False)
        for key in sorted(attrs):
            f.attrs[key] = attrs[key]
    os.replace(tmp, path)


def _kind(dataset_id: str) -> str:
    kind = dataset_id.split("-", 1)[1].rsplit("-v", 1)[0]
    return kind[: -len("-d4rl")] if kind.endswith("-d4rl") else kind


def reference_returns(env_id: str, seed: int, policy_root: Path) -> dict:
    """Random and expert returns of an environment: the shipped measurements when qdot's policies
    exist, else a fresh random measurement and D4RL's expert return (marked provisional)."""
    meta = shipped.shipped(env_id, policy_root)
    if meta:
        return {"ref_min_score": meta["random_return"], "ref_max_score": meta["expert_return_deterministic"],
                "ref_min_source": f"uniform random policy on {env_id}, mean of {meta['reference_episodes']} episodes",
                "ref_max_source": f"qdot's SAC expert (step {meta['expert_step']}), deterministic, "
                                  f"mean of {meta['reference_episodes']} episodes"}
    env_name = env_id.split("-")[0].lower()
    rnd = random_returns(env_id, REFERENCE_EPISODES, seed + DATASET_REFERENCE_SEED_OFFSET)
    return {"ref_min_score": float(rnd.mean()),
            "ref_min_source": f"uniform random policy on {env_id}, mean of {REFERENCE_EPISODES} episodes",
            "ref_max_score": float(registry.D4RL_REF[env_name][1]),
            "ref_max_source": "D4RL v2 expert reference (provisional: qdot's expert is not shipped yet)"}


def _collect(kind: str, env_id: str, size: int, seed: int, policy_root: Path, progress=None) -> tuple[dict, dict]:
    import gymnasium as gym

    env = gym.make(env_id)
    if kind == "random":
        return close_last_episode(rollout_steps(env, uniform_policy(env, seed), size, seed, progress)), {
            "behaviour_policy": "uniform random actions", "behaviour_policy_step": 0}
    meta = shipped.shipped(env_id, policy_root)
    if meta is None:
        shipped.require(env_id, "medium", policy_root)  # raises the clear "not shipped" error
    if kind in ("medium", "expert"):
        actor, params = shipped.load_policy(env_id, kind, policy_root)
        s = seed + ROLLOUT_SEED_OFFSET[kind]
        arrays = close_last_episode(rollout_steps(env, sac_policy(actor, params, s), size, s, progress))
        return arrays, {"behaviour_policy": f"SAC {kind} (stochastic)",
                        "behaviour_policy_step": meta[f"{kind}_step"]}
    if kind == "medium-replay":
        with np.load(shipped.policy_dir(env_id, policy_root) / "replay_actions.npz") as z:
            actions = z["actions"]
        arrays = rollout_steps(env, lambda obs, i: actions[i], len(actions), meta["replay_seed"], progress)
        return close_last_episode(arrays), {"behaviour_policy": "SAC replay buffer up to the medium snapshot",
                                            "behaviour_policy_step": meta["medium_step"]}
    if kind == "medium-expert":
        med, _ = _collect("medium", env_id, size, seed, policy_root, progress)
        exp, _ = _collect("expert", env_id, size, seed, policy_root, progress)
        return {k: np.concatenate([med[k], exp[k]]) for k in med}, {
            "behaviour_policy": "SAC medium then SAC expert (stochastic)",
            "behaviour_policy_step": meta["expert_step"]}
    raise DataError(f"unknown dataset kind {kind!r}")


def make_dataset(dataset_id: str, data_dir=None, seed: int = 0, size: Optional[int] = None,
                 force: bool = False, policy_root: Path = shipped.POLICY_ROOT, progress=None,
                 portable: bool = True) -> Path:
    """Make a generated ``-v5`` dataset and return its path (cached: an existing file is kept).
    ``progress(done, total)``, if given, follows each environment rollout (it changes nothing written).
    ``portable``: the d4rl recipe's medium and expert are the same bytes on every x86-64 CPU class
    (:data:`PORTABLE_COMPILER_OPTIONS`); False gives what an AVX-512 machine made before (qdot 0aaf44d
    and earlier: the ``x86_64-avx512`` files of ``tests/golden.json`` and of Table 1's
    halfcheetah-medium row). Other recipes and kinds are the same either way."""
    import gymnasium as gym
    import mujoco

    from qdot._version import __version__

    spec = registry.resolve(dataset_id, data_dir)
    if not spec.generated:
        raise DataError(f"{dataset_id}: not a generated dataset id (expected one of "
                        f"{', '.join(registry.generated_ids())})")
    size = size or DEFAULT_SIZE
    suffix = "" if size == DEFAULT_SIZE else f"-n{size}"
    suffix += "" if seed == 0 else f"-seed{seed}"
    path = spec.path.with_name(f"{dataset_id}{suffix}.hdf5")
    sensitive = registry.recipe_of(dataset_id) == "d4rl" and _kind(dataset_id) in PORTABLE_KINDS
    if path.exists() and not force:
        if sensitive:
            check_made_as(path, portable)
        return path
    with writing(f"--data-dir {path.parent}"):  # before minutes of simulation, not after them
        path.parent.mkdir(parents=True, exist_ok=True)
    kind = _kind(dataset_id)
    recipe = registry.recipe_of(dataset_id)
    if kind == "medium-expert":  # medium followed by expert: reuse (or make) the two cached files
        env_name = dataset_id.split("-")[0]
        if recipe == "d4rl":  # refuse before simulating the medium half when the expert is not shipped
            for which in ("medium", "expert"):
                shipped.require(spec.env_id, which, Path(policy_root), recipe)
        parts = [make_dataset(recipes.dataset_id(env_name, k, recipe), data_dir, seed, size, force, policy_root,
                              progress, portable) for k in ("medium", "expert")]
        arrays = {}
        for part in parts:
            with h5py.File(part, "r") as f:
                for key in ("observations", "actions", "next_observations", "rewards", "terminals", "timeouts",
                            "infos/qpos", "infos/qvel"):
                    arrays.setdefault(key, []).append(f[key][()])
        arrays = {k: np.concatenate(v) for k, v in arrays.items()}
        meta = shipped.shipped(spec.env_id, Path(policy_root), recipe)
        behaviour = {"behaviour_policy": "SAC medium then SAC expert (stochastic)",
                     "behaviour_policy_step": meta["expert_step"]}
    elif recipe == "d4rl":
        arrays, behaviour = _collect_d4rl(kind, spec.env_id, size, seed, Path(policy_root), progress, portable)
    else:
        arrays, behaviour = _collect(kind, spec.env_id, size, seed, Path(policy_root), progress)
    if recipe == "d4rl":
        attrs = {
            "env_id": spec.env_id, "dataset_id": dataset_id, "kind": kind, "recipe": recipe,
            "gymnasium_version": gym.__version__, "mujoco_version": mujoco.__version__,
            "qdot_version": __version__, "seed": seed, "size": int(len(arrays["rewards"])),
            **behaviour, **d4rl_reference_returns(spec.env_id, Path(policy_root)),
            # D4RL's reference returns (d4rl/infos.py), the scale the recipe's targets are set on
            "d4rl_ref_min_score": float(registry.D4RL_REF[recipes.env_name(spec.env_id)][0]),
            "d4rl_ref_max_score": float(registry.D4RL_REF[recipes.env_name(spec.env_id)][1]),
        }
        write_d4rl_file(path, arrays, attrs)
        if sensitive:
            record_made_as(path, portable)
        return path
    attrs = {
        "env_id": spec.env_id, "dataset_id": dataset_id, "kind": kind,
        "gymnasium_version": gym.__version__, "mujoco_version": mujoco.__version__,
        "qdot_version": __version__, "seed": seed, "size": int(len(arrays["rewards"])),
        **behaviour, **reference_returns(spec.env_id, seed, Path(policy_root)),
    }
    write_d4rl_file(path, arrays, attrs)
    return path


#: The d4rl recipe's kinds whose bytes depend on ``portable`` (their batched SAC policy call).
PORTABLE_KINDS = ("medium", "expert", "medium-expert")


def made_as_path(path: Path) -> Path:
    """The note beside a d4rl-recipe medium, expert or medium-expert file that says whether it was made
    ``portable`` (``<file>.make.json``). It sits beside the file rather than in its attributes, so that
    the file's bytes, and the content hashes pinned to them, stay what they were before the note."""
    return Path(path).with_suffix(".make.json")


def record_made_as(path: Path, portable: bool) -> None:
    """Write :func:`made_as_path`'s note for a file just made."""
    made_as_path(path).write_text(json.dumps({"file": Path(path).name, "portable": bool(portable)}) + "\n")


def check_made_as(path: Path, portable: bool) -> None:
    """Refuse to hand back a cached file made the other way than ``portable`` asks. A file without a
    note (made before notes were written, or copied in) counts as the default's, ``portable``; asking for
    ``portable=False`` then needs ``force``, as qdot cannot tell how it was made."""
    note = made_as_path(path)
    try:
        made = bool(json.loads(note.read_text())["portable"]) if note.exists() else None
    except (OSError, ValueError, KeyError, TypeError):
        made = None
    if made is None and not portable:
        raise DataError(f"{path}: exists and {note.name} does not say how it was made (expected "
                        f"{{\"portable\": false}} for --no-portable); pass --force to remake it with --no-portable")
    refuse_other_mode(path, made, portable, note.name)


def refuse_other_mode(path: Path, made, portable: bool, where: str) -> None:
    """The one error for a cached file (or Minari copy) made with ``made`` when ``portable`` was asked
    (nothing when they agree or ``made`` is None); ``where`` names the record that says so."""
    if made is not None and bool(made) != portable:
        was, asked = ("--no-portable", "--portable") if not made else ("--portable", "--no-portable")
        raise DataError(f"{path}: was made with {was} ({where}), not {asked}; pass --force to remake "
                        f"it with {asked}, or ask for {was}")


def can_make(spec, policy_root: Path = shipped.POLICY_ROOT) -> bool:
    """Whether qdot can make the generated dataset ``spec`` (a ``registry.resolve`` result) here:
    random data, or the behaviour policies it needs shipped for its environment and recipe."""
    if not spec.generated:
        return False
    if "-random-" in spec.id:
        return True
    recipe = registry.recipe_of(spec.id)
    if recipe != "d4rl":
        return shipped.shipped(spec.env_id, policy_root) is not None
    folder = shipped.policy_dir(spec.env_id, policy_root, recipe)
    need = {"medium": ["medium.msgpack"], "expert": ["expert.msgpack"],
            "medium-replay": ["medium.msgpack", "replay_actions.npz"],
            "medium-expert": ["medium.msgpack", "expert.msgpack"]}[_kind(spec.id)]
    return (folder / "policies.json").exists() and all((folder / f).exists() for f in need)


def d4rl_reference_returns(env_id: str, policy_root: Path) -> dict:
    """The d4rl recipe's own references (qdot's measured random and expert returns) stored in its
    files: the uniform random policy's return (the one measured when shipping the third recipe) and
    the d4rl expert's deterministic return, as measured when it was shipped; D4RL's expert reference,
    marked provisional, while no d4rl expert is shipped."""
    meta = shipped.shipped(env_id, policy_root, "d4rl") or {}
    rnd = meta.get("random_return")
    if rnd is None:
        third = shipped.shipped(env_id, policy_root) or {}
        rnd = third.get("random_return")
    env_name = env_id.split("-")[0].lower()
    out = {"ref_min_score": float(rnd) if rnd is not None else float(registry.D4RL_REF[env_name][0]),
           "ref_min_source": (f"uniform random policy on {env_id}, mean of {meta.get('reference_episodes', 100)} "
                              f"episodes" if rnd is not None else "D4RL v2 random reference (provisional)")}
    expert = meta.get("expert") or {}
    if expert.get("return_deterministic") is not None:
        out.update(ref_max_score=float(expert["return_deterministic"]),
                   ref_max_source=f"qdot's d4rl SAC expert (step {expert['step']}), deterministic, mean of "
                                  f"{expert['reference_episodes']} episodes")
    else:
        out.update(ref_max_score=float(registry.D4RL_REF[env_name][1]),
                   ref_max_source="D4RL v2 expert reference (provisional: no d4rl expert is shipped yet)")
    return out


#: XLA compiler options of the d4rl recipe's batched policy call when ``portable``: no YNNPACK
#: fusions. On x86_64-avx512 they round the batch's products differently than on x86_64-avx2, and
#: the environments' chaos turns that into other trajectories; without them an AVX-512 machine makes
#: the x86_64-avx2 machines' files byte for byte (hopper-medium-d4rl-v5, docs/datasets.md).
PORTABLE_COMPILER_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": ""}


def lockstep_act(actor, params, portable: bool = True):
    """The jitted batched call of :func:`lockstep_policy`: ``(obs, z) -> tanh(mu + sigma * z)``,
    compiled with :data:`PORTABLE_COMPILER_OPTIONS` when ``portable``."""
    import jax
    import jax.numpy as jnp

    def act(obs, z):
        mu, log_std = actor.apply(params, obs)
        return jnp.tanh(mu + jnp.exp(log_std) * z)

    return jax.jit(act, compiler_options=PORTABLE_COMPILER_OPTIONS if portable else None)


def lockstep_policy(actor, params, portable: bool = True):
    """The stochastic SAC policy of a batch, ``tanh(mu + sigma * z)`` with the caller's noise ``z``
    (one jitted call per time step: the d4rl recipe's medium and expert), as NumPy arrays."""
    act = lockstep_act(actor, params, portable)
    return lambda obs, z: np.asarray(act(obs, z))


def _collect_d4rl(kind: str, env_id: str, size: int, seed: int, policy_root: Path, progress=None,
                  portable: bool = True) -> tuple[dict, dict]:
    """The d4rl recipe's rows of one kind (random, medium, expert in lockstep; medium-replay replayed)."""
    import gymnasium as gym

    env = gym.make(env_id)
    facts = {"lockstep_envs": recipes.LOCKSTEP_ENVS}
    if kind == "random":
        noise = recipes.noise_table(kind, seed, env.action_space.low, env.action_space.high)
        arrays = rollout.lockstep_transitions(env_id, None, size, recipes.reset_seed(kind, seed, 0),
                                              recipes.LOCKSTEP_ENVS, noise, progress=progress)
        return close_last_episode(arrays), {"behaviour_policy": "uniform random actions", "behaviour_policy_step": 0,
                                            "reset_seed_base": recipes.reset_seed(kind, seed, 0), **facts}
    meta = shipped.shipped(env_id, policy_root, "d4rl")
    if kind in ("medium", "expert"):
        actor, params = shipped.load_policy(env_id, kind, policy_root, "d4rl")
        noise = recipes.noise_table(kind, seed, env.action_space.low, env.action_space.high)
        arrays = rollout.lockstep_transitions(env_id, lockstep_policy(actor, params, portable), size,
                                              recipes.reset_seed(kind, seed, 0), recipes.LOCKSTEP_ENVS, noise,
                                              progress=progress)
        return close_last_episode(arrays), {"behaviour_policy": f"SAC {kind} (stochastic)",
                                            "behaviour_policy_step": meta[f"{kind}_step"],
                                            "reset_seed_base": recipes.reset_seed(kind, seed, 0), **facts}
    if kind == "medium-replay":
        if not (shipped.policy_dir(env_id, policy_root, "d4rl") / "replay_actions.npz").exists():
            shipped.require(env_id, "medium", policy_root, "d4rl")  # the clear "not shipped" error
        with np.load(shipped.policy_dir(env_id, policy_root, "d4rl") / "replay_actions.npz") as z:
            actions = z["actions"]
        arrays = rollout_steps(gym.make(env_id), lambda obs, i: actions[i], len(actions), meta["replay_seed"],
                               progress)
        return close_last_episode(arrays), {"behaviour_policy": "SAC replay buffer up to the medium snapshot",
                                            "behaviour_policy_step": meta["medium_step"]}
    raise DataError(f"unknown dataset kind {kind!r}")


def ensure_dataset(dataset: str, data_dir=None, progress: bool = False, log=None) -> None:
    """Make a missing generated dataset that :func:`can_make` (what ``qdot train`` does on first
    use), with a rich progress bar of environment steps when ``progress``; anything else is left to
    the loader. An unwritable data folder is a :class:`qdot.errors.ConfigError`."""
    import sys

    from qdot.errors import ConfigError

    spec = registry.resolve(dataset, data_dir)
    if spec.path.exists() or not can_make(spec):
        return
    (log or (lambda m: print(m, file=sys.stderr)))(f"making {spec.id} (first use) in {spec.path.parent} ...")
    try:
        if not progress:
            make_dataset(spec.id, data_dir)
            return
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        with Progress(TextColumn("[bold]making {task.description}"), BarColumn(), MofNCompleteColumn(),
                      TextColumn("env steps"), TimeRemainingColumn()) as bar:
            task = bar.add_task(spec.id, total=None)
            make_dataset(spec.id, data_dir,
                         progress=lambda done, total: bar.update(task, completed=done, total=total))
    except OSError as err:
        raise ConfigError(f"--data-dir {registry.data_dir(data_dir)}: cannot write {spec.path}: "
                          f"{err.strerror or err}") from None


def d4rl_arrays_to_episodes(arrays: dict) -> list:
    """D4RL-layout rows -> Minari ``EpisodeBuffer``s: an episode ends at a terminal or a time-out; its
    observations are the rows' observations plus the last row's next observation (T+1)."""
    from minari.data_collector import EpisodeBuffer

    ends = np.flatnonzero(np.logical_or(arrays["terminals"], arrays["timeouts"]))
    if len(ends) == 0 or ends[-1] != len(arrays["rewards"]) - 1:
        ends = np.append(ends, len(arrays["rewards"]) - 1)
    out, start = [], 0
    for k, end in enumerate(ends):
        rows = slice(start, end + 1)
        obs = np.concatenate([arrays["observations"][rows], arrays["next_observations"][end:end + 1]])
        out.append(EpisodeBuffer(id=k, observations=obs, actions=arrays["actions"][rows],
                                 rewards=arrays["rewards"][rows], terminations=arrays["terminals"][rows],
                                 truncations=arrays["timeouts"][rows]))
        start = end + 1
    return out


def make_minari_dataset(dataset_id: str, data_dir=None, seed: int = 0, size: Optional[int] = None,
                        force: bool = False, policy_root: Path = shipped.POLICY_ROOT,
                        data_format: str = "hdf5", portable: bool = True) -> Path:
    """``qdot data make ID --format minari``: the generated dataset ``ID`` (made, or taken from its
    cached D4RL-layout file) written by the ``minari`` package as ``qdot/<env>/<kind>-v0`` (size and
    seed suffixes as for the HDF5 file, e.g. ``qdot/hopper/random-n5000-v0``) under
    :func:`registry.minari_write_root`, with the reference returns as ``ref_min_score`` /
    ``ref_max_score`` and the generation facts in its metadata. Train on it by that id."""
    import shutil

    from qdot.data import minari as minari_io

    if data_format == "arrow":
        minari_io.require_arrow()  # before the D4RL-layout file is made (minutes)
    h5 = make_dataset(dataset_id, data_dir, seed, size, force, policy_root, portable=portable)
    with h5py.File(h5, "r") as f:
        arrays = {k: f[k][()] for k in ("observations", "actions", "next_observations", "rewards",
                                        "terminals", "timeouts")}
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
    base = registry.minari_generated_id(dataset_id)
    suffix = h5.stem[len(dataset_id):]  # "", "-n5000", "-seed1", ...
    minari_id = base if not suffix else base.replace("-v0", f"{suffix}-v0")
    root = registry.minari_write_root(data_dir)
    path = root / minari_id
    sensitive = registry.recipe_of(dataset_id) == "d4rl" and _kind(dataset_id) in PORTABLE_KINDS
    if path.exists():
        if not force:
            made = minari_io.read_metadata(path).get("qdot_portable") if sensitive else None
            refuse_other_mode(path, made, portable, "its metadata's qdot_portable")
            return path
        shutil.rmtree(path)
    extra = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in attrs.items()
             if k not in ("ref_min_score", "ref_max_score", "env_id")}
    extra = {f"qdot_{k}": v for k, v in extra.items() if isinstance(v, (str, int, float, bool))}
    extra["algorithm_name"] = str(attrs.get("behaviour_policy", "qdot"))
    if sensitive:  # the HDF5 file's mode (make_dataset refused any other): kept with the copy
        extra["qdot_portable"] = bool(portable)
    minari_io.write_dataset(minari_id, d4rl_arrays_to_episodes(arrays), attrs["env_id"],
                            attrs["ref_min_score"], attrs["ref_max_score"], root, data_format,
                            description=f"qdot's {dataset_id} (D4RL's recipe on {attrs['env_id']}), "
                                        f"converted from {h5.name}", extra_metadata=extra)
    return path
