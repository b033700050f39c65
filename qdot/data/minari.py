"""Local Minari datasets through the ``minari`` package (``pip install 'qdot[robotics]'``).

A dataset is a directory ``<root>/<namespace>/<name>-vN/data/`` holding ``metadata.json`` and the
episodes in either of Minari's data formats (``hdf5``: ``main_data.hdf5``; ``arrow``: one folder per
episode). Both are read with :class:`minari.MinariDataset` (no download; a Minari id is looked up
under ``$MINARI_DATASETS_PATH`` by :mod:`qdot.data.registry`). Observations of any Box / Dict / Tuple
space are flattened with :func:`qdot.envs.flatten_batch` in the order of the dataset's own
observation space, which is the order :func:`qdot.envs.make_env` flattens the evaluation
environment's observations in (e.g. AntMaze: achieved_goal, desired_goal, observation). The
evaluation environment is the dataset's ``eval_env_spec`` (else ``env_spec``), with its arguments
(maze map, tasks, ...) when they differ from the registered ones (:func:`qdot.envs.env_id_from_spec`).
Reference scores are ``ref_min_score`` / ``ref_max_score`` in the metadata when present.

h5py is still used for one thing the package does not do: naming the missing or unreadable key
of a damaged HDF5 episode (the package stops with a bare ``KeyError`` or ``AssertionError``).
qdot's checks (missing directory or metadata, bad JSON, episodes whose arrays have mismatched
lengths, NaN/inf) stop with a :class:`DataError` naming the file, the key and what was expected.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from qdot import envs
from qdot.data.transitions import Transitions, check_finite
from qdot.errors import DataError

METADATA_KEYS = ("dataset_id", "minari_version", "observation_space", "action_space", "data_format")


def data_path(root: Path) -> Path:
    root = Path(root)
    return root / "data" if (root / "data").is_dir() else root


def _minari():
    try:
        import minari
    except ImportError as err:
        raise DataError(f"reading Minari datasets needs the 'minari' package, which cannot be imported "
                        f"({err}); install it with {envs.ROBOTICS_HINT}") from None
    return minari


def require_arrow(what: str = "--format minari-arrow") -> None:
    """Minari's Arrow data format needs pyarrow, which neither minari nor qdot[robotics] installs."""
    try:
        import pyarrow  # noqa: F401
    except ImportError as err:
        raise DataError(f"{what}: Minari's Arrow data format needs the 'pyarrow' package, which cannot be "
                        f"imported ({err}); install it with pip install pyarrow, or use --format minari") from None


def read_metadata(root: Path) -> dict:
    """``metadata.json`` as a dict, plus ``env_id`` (the evaluation environment, see the docstring)."""
    root = Path(root)
    if not root.exists():
        raise DataError(f"{root}: directory not found (expected a Minari dataset directory)")
    meta_file = data_path(root) / "metadata.json"
    if not meta_file.exists():
        raise DataError(f"{meta_file}: file not found (expected a Minari metadata.json)")
    try:
        meta = json.loads(meta_file.read_text())
    except json.JSONDecodeError as err:
        raise DataError(f"{meta_file}: not valid JSON: {err}") from None
    if not isinstance(meta, dict):
        raise DataError(f"{meta_file}: expected a JSON object (Minari metadata), found {type(meta).__name__}")
    meta["env_id"] = None
    for key in ("eval_env_spec", "env_spec"):
        spec = meta.get(key)
        if spec is None:
            continue
        meta["env_id"] = _spec_env_id(spec, meta_file, key)
        if meta["env_id"]:
            break
    return meta


def _spec_env_id(spec, meta_file: Path, key: str):
    import gymnasium as gym

    if isinstance(spec, dict):
        spec = json.dumps(spec)
    if not isinstance(spec, str):
        raise DataError(f"{meta_file}: key '{key}': expected a Gymnasium EnvSpec as JSON, found {spec!r}")
    try:
        parsed = json.loads(spec)
    except json.JSONDecodeError as err:
        raise DataError(f"{meta_file}: key '{key}': not valid JSON: {err}") from None
    if not isinstance(parsed, dict) or not isinstance(parsed.get("id"), str):
        raise DataError(f"{meta_file}: key '{key}': expected an EnvSpec with an 'id', found {spec[:80]!r}")
    fields = {"id": parsed["id"], "entry_point": parsed.get("entry_point"),
              "max_episode_steps": parsed.get("max_episode_steps"), "kwargs": parsed.get("kwargs") or {}}
    return envs.env_id_from_spec(gym.envs.registration.EnvSpec(**fields))


def open_dataset(root: Path):
    """The :class:`minari.MinariDataset` in ``root`` (a dataset directory or its ``data`` folder)."""
    path = data_path(root)
    meta = read_metadata(root)
    meta_file = path / "metadata.json"
    for key in METADATA_KEYS:
        if key not in meta:
            raise DataError(f"{meta_file}: key '{key}' is missing (expected Minari metadata written by "
                            f"minari >= 0.5: {', '.join(METADATA_KEYS)})")
    fmt = meta["data_format"]
    if fmt == "hdf5" and not (path / "main_data.hdf5").exists():
        raise DataError(f"{path / 'main_data.hdf5'}: file not found (expected a Minari main_data.hdf5)")
    try:
        return _minari().MinariDataset(path)
    except DataError:
        raise
    except ImportError as err:
        raise DataError(f"{path}: the data format '{fmt}' needs a package that cannot be imported ({err})") from None
    except Exception as err:  # the package raises ValueError, KeyError, AssertionError, OSError...
        raise DataError(f"{meta_file}: not a readable Minari dataset (data format '{fmt}'): "
                        f"{type(err).__name__}: {_one_line(err)}") from None


def _one_line(err) -> str:
    return " ".join(str(err).split()) or type(err).__name__


def source_path(path: Path, fmt: str) -> str:
    """The file an error names: ``main_data.hdf5`` for the HDF5 format, the data folder for Arrow's
    one folder per episode."""
    return str(path / "main_data.hdf5") if fmt == "hdf5" else str(path)


def _diagnose_hdf5(main: Path, episode: int) -> str:
    """Name the missing / unreadable key of an HDF5 episode (what the package does not say)."""
    import h5py

    key = f"episode_{episode}"
    try:
        with h5py.File(main, "r") as f:
            if key not in f:
                return f"key '{key}' is missing"
            for name in ("observations", "actions", "rewards", "terminations", "truncations"):
                if name not in f[key]:
                    return (f"key '{key}/{name}' is missing (a Minari episode has observations, actions, "
                            f"rewards, terminations, truncations)")
    except OSError as err:
        return f"not a readable HDF5 file (truncated, or another format): {_one_line(err)}"
    return ""


def _episodes(ds, path: Path, fmt: str):
    source = source_path(path, fmt)
    it = iter(ds.iterate_episodes())
    index = 0
    while True:
        try:
            ep = next(it)
        except StopIteration:
            return
        except Exception as err:
            episode = int(ds.episode_indices[index]) if index < len(ds.episode_indices) else index
            what = _diagnose_hdf5(path / "main_data.hdf5", episode) if fmt == "hdf5" else ""
            raise DataError(f"{source}: {what or f'episode_{episode} cannot be read'} "
                            f"({type(err).__name__}: {_one_line(err)})") from None
        index += 1
        yield ep


def _flat_dim(space):
    """Width of the flattened rows of ``space`` (None where gymnasium cannot say)."""
    import gymnasium as gym

    try:
        return int(gym.spaces.flatdim(space))
    except Exception:  # an unusual space: leave the width to the later checks
        return None


def _per_step(value, source: str, key: str) -> np.ndarray:
    """A per-step array of an episode (rewards, terminations, truncations): shape (T,), or (T, 1)."""
    arr = np.asarray(value)
    if arr.ndim == 2 and arr.shape[1] == 1:
        arr = arr[:, 0]
    if arr.ndim != 1:
        raise DataError(f"{source}: key '{key}': expected one value per step (shape (T,)), found shape {arr.shape}")
    if arr.dtype.kind not in "biuf":
        raise DataError(f"{source}: key '{key}': expected numbers, found dtype {arr.dtype}")
    return arr


def read_transitions(root: Path) -> Transitions:
    """Every episode's (s, a, r, s') with flattened observations; the last step of an episode ends
    its trajectory, terminations give mask 0 and truncations keep mask 1."""
    path = data_path(root)
    ds = open_dataset(root)
    fmt = read_metadata(root)["data_format"]
    source = source_path(path, fmt)
    obs_space, act_space = ds.observation_space, ds.action_space
    parts = {k: [] for k in ("obs", "act", "rew", "term", "next", "done")}
    obs_dim, act_dim = _flat_dim(obs_space), _flat_dim(act_space)
    for ep in _episodes(ds, path, fmt):
        key = f"episode_{ep.id}"
        rew, term, trunc = (_per_step(getattr(ep, name), source, f"{key}/{name}")
                            for name in ("rewards", "terminations", "truncations"))
        steps = len(rew)
        if steps == 0:  # an episode without a step holds no transition
            continue
        try:
            obs = envs.flatten_batch(obs_space, ep.observations)
        except DataError as err:
            raise DataError(f"{source}: key '{key}/observations': {err}") from None
        except (KeyError, ValueError, IndexError) as err:
            raise DataError(f"{source}: key '{key}/observations': does not match the dataset's observation "
                            f"space {obs_space} ({_one_line(err)})") from None
        try:
            act = envs.flatten_batch(act_space, ep.actions)
        except (DataError, KeyError, ValueError, IndexError) as err:
            raise DataError(f"{source}: key '{key}/actions': does not match the dataset's action space "
                            f"{act_space} ({_one_line(err)})") from None
        for name, arr, dim, space in (("observations", obs, obs_dim, obs_space), ("actions", act, act_dim, act_space)):
            if dim is not None and arr.shape[1] != dim:
                raise DataError(f"{source}: key '{key}/{name}': width {arr.shape[1]}, expected {dim} "
                                f"(the dataset's {name[:-1]} space {space})")
        for name, arr in (("actions", act), ("terminations", term), ("truncations", trunc)):
            if len(arr) != steps:
                raise DataError(f"{source}: key '{key}/{name}': expected {steps} rows like "
                                f"'{key}/rewards', found {len(arr)}")
        if len(obs) != steps + 1:
            raise DataError(f"{source}: key '{key}/observations': expected {steps + 1} rows "
                            f"(T+1 for T={steps} steps), found {len(obs)}")
        for name, arr in (("terminations", term), ("truncations", trunc)):
            bad = np.flatnonzero((arr != 0) & (arr != 1))
            if len(bad):
                raise DataError(f"{source}: key '{key}/{name}': expected 0/1 flags, found {arr[bad[0]].item()!r} at "
                                f"row {bad[0]} ({len(bad)} rows)")
        check_finite({f"{key}/observations": obs, f"{key}/actions": act, f"{key}/rewards": rew}, source)
        done = term.astype(np.float32).copy()
        done[-1] = 1.0
        parts["obs"].append(obs[:-1]); parts["next"].append(obs[1:])
        parts["act"].append(act); parts["rew"].append(rew)
        parts["term"].append(term.astype(np.float32)); parts["done"].append(done)
    if not parts["rew"]:
        raise DataError(f"{source}: key 'episode_0/rewards': the dataset is empty (expected episodes "
                        f"with at least one step)")
    term = np.concatenate(parts["term"])
    return Transitions(
        observations=np.concatenate(parts["obs"]).astype(np.float32),
        actions=np.concatenate(parts["act"]).astype(np.float32),
        rewards=np.concatenate(parts["rew"]).astype(np.float32),
        masks=1.0 - term,
        next_observations=np.concatenate(parts["next"]).astype(np.float32),
        dones_float=np.concatenate(parts["done"]),
    )


def write_dataset(dataset_id: str, episodes, env_id: str, ref_min: float, ref_max: float,
                  root: Path, data_format: str = "hdf5", description: str = "", extra_metadata=None) -> Path:
    """Write ``episodes`` (minari ``EpisodeBuffer``s) as a native Minari dataset ``root/<dataset_id>``.

    ``env_id`` may carry arguments (``"id {json}"``); they go into the stored EnvSpec, which is also
    stored as the evaluation environment (``eval_env_spec``), as Minari's own D4RL ports do."""
    import os

    import gymnasium as gym

    minari = _minari()
    if data_format == "arrow":
        require_arrow(f"{Path(root) / dataset_id}: data format 'arrow'")
    name, kwargs = envs.split_env_id(env_id)
    env = envs.make_env(name)  # registers Gymnasium-Robotics when needed
    spec = gym.spec(name)
    env.close()
    if kwargs:
        steps = kwargs.pop("max_episode_steps", spec.max_episode_steps)
        spec = gym.envs.registration.EnvSpec(id=spec.id, entry_point=spec.entry_point,
                                             max_episode_steps=steps, kwargs={**spec.kwargs, **kwargs})
    raw_env = gym.make(spec)
    if data_format == "arrow":
        # Minari's Arrow storage builds each column with the space's dtype and refuses other dtypes
        # (pyarrow "Mismatching list value type": float32 rows under Hopper's float64 Box); its HDF5
        # storage keeps the rows' own dtype. Widening float32 -> float64 is exact.
        episodes = [_as_space_dtypes(ep, raw_env.observation_space, raw_env.action_space) for ep in episodes]
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        ds = minari.create_dataset_from_buffers(
            dataset_id, list(episodes), env=spec, eval_env=spec, observation_space=raw_env.observation_space,
            action_space=raw_env.action_space, algorithm_name=(extra_metadata or {}).get("algorithm_name"),
            author="qdot", author_email="-", code_permalink="qdot.behaviour.make.make_minari_dataset",
            ref_min_score=float(ref_min), ref_max_score=float(ref_max), description=description or None,
            data_format=data_format)
    finally:
        raw_env.close()
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old
    path = Path(root) / dataset_id
    if extra_metadata:
        ds.storage.update_metadata({k: v for k, v in extra_metadata.items() if k != "algorithm_name"})
    return path


def _as_space_dtypes(episode, observation_space, action_space):
    """An ``EpisodeBuffer`` whose Box-space observations and actions carry their space's dtype."""
    import dataclasses

    import gymnasium as gym

    def cast(values, space):
        if isinstance(space, gym.spaces.Box):
            return np.asarray(values, dtype=space.dtype)
        if isinstance(space, gym.spaces.Dict) and isinstance(values, dict):
            return {k: cast(v, space[k]) for k, v in values.items()}
        return values

    return dataclasses.replace(episode, observations=cast(episode.observations, observation_space),
                               actions=cast(episode.actions, action_space))
