"""Shared fixtures: datasets written by the tests in the exact D4RL layout and by the minari package."""

import os
import shutil
import tempfile
from pathlib import Path

import h5py
import numpy as np
import pytest


def _compilation_cache_dir() -> Path:
    """One JAX persistent compilation cache for the whole test session: the two xdist workers and
    every ``qdot`` subprocess the tests start (they inherit the environment) share it, so a program
    that several tests compile (the same update at the same shapes, in-process or in a CLI run) is
    compiled once. The key is the lowered program, so a cached executable is the one XLA would
    build: results are bit-identical (the golden test runs under it). The directory is new per
    session: the controller names it by its pid before it starts the workers, which inherit it,
    and removes it at the end. ``QDOT_TEST_NO_JAX_CACHE=1`` turns the cache off."""
    return Path(tempfile.gettempdir()) / f"qdot-test-jax-cache-pid{os.getpid()}"


if "QDOT_TEST_NO_JAX_CACHE" not in os.environ:
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(_compilation_cache_dir()))
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")


def pytest_sessionfinish(session, exitstatus):
    if not hasattr(session.config, "workerinput"):  # the controller (or a run without xdist)
        d = os.environ.get("JAX_COMPILATION_CACHE_DIR", "")
        if "qdot-test-jax-cache-" in d:
            shutil.rmtree(d, ignore_errors=True)


HOPPER_OBS, HOPPER_ACT = 11, 3



def load_benchmark(name: str):
    """``benchmarks/<name>.py`` as a module (the benchmark scripts are not a package; their folder
    goes on ``sys.path`` for their own imports)."""
    import importlib.util
    import sys

    folder = Path(__file__).resolve().parents[1] / "benchmarks"
    sys.path.insert(0, str(folder))
    spec = importlib.util.spec_from_file_location(name, folder / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod

def write_d4rl(path: Path, n: int = 400, obs_dim: int = HOPPER_OBS, act_dim: int = HOPPER_ACT,
               episode_len: int = 50, terminal_every: int = 0, seed: int = 0, attrs=None, drop=()):
    """A D4RL-layout file: episodes of ``episode_len`` rows ending in a time-out (or a terminal
    every ``terminal_every`` episodes), next_observations stored, infos/qpos and infos/qvel."""
    rng = np.random.default_rng(seed)
    obs = np.zeros((n, obs_dim), np.float32)
    nxt = np.zeros((n, obs_dim), np.float32)
    terminals = np.zeros(n, bool)
    timeouts = np.zeros(n, bool)
    o = rng.normal(size=obs_dim).astype(np.float32)
    ep, t = 0, 0
    for i in range(n):
        obs[i] = o
        nxt[i] = o + rng.normal(scale=0.1, size=obs_dim).astype(np.float32)
        t += 1
        if t == episode_len or i == n - 1:
            if terminal_every and (ep + 1) % terminal_every == 0:
                terminals[i] = True
            else:
                timeouts[i] = True
            o, t, ep = rng.normal(size=obs_dim).astype(np.float32), 0, ep + 1
        else:
            o = nxt[i]
    data = {
        "observations": obs, "next_observations": nxt,
        "actions": rng.uniform(-1, 1, (n, act_dim)).astype(np.float32),
        "rewards": rng.uniform(0, 1, n).astype(np.float32),
        "terminals": terminals, "timeouts": timeouts,
        "infos/qpos": rng.normal(size=(n, 6)).astype(np.float32),
        "infos/qvel": rng.normal(size=(n, 6)).astype(np.float32),
        "metadata/algorithm": np.bytes_("SAC"),
    }
    with h5py.File(path, "w") as f:
        for k, v in data.items():
            if k not in drop:
                f.create_dataset(k, data=v)
        for k, v in (attrs or {}).items():
            f.attrs[k] = v
    return data


def write_minari(root: Path, episodes=(30, 25, 40), obs_dim=HOPPER_OBS, act_dim=HOPPER_ACT,
                 env_id="Hopper-v5", ref=(-20.0, 3000.0), seed=0, data_format="hdf5"):
    """A Minari dataset directory written by the ``minari`` package itself (its storage API, so that
    the values are known): one episode per entry of ``episodes``, observations of length T+1."""
    import gymnasium as gym
    from minari.data_collector import EpisodeBuffer
    from minari.dataset.minari_storage import MinariStorage

    rng = np.random.default_rng(seed)
    data_dir = root / "data"
    data_dir.mkdir(parents=True, exist_ok=True)
    eps, buffers = [], []
    for i, T in enumerate(episodes):
        term = np.zeros(T, bool)
        trunc = np.zeros(T, bool)
        (term if i % 2 == 0 else trunc)[-1] = True
        ep = {"observations": rng.normal(size=(T + 1, obs_dim)).astype(np.float32),
              "actions": rng.uniform(-1, 1, (T, act_dim)).astype(np.float32),
              "rewards": rng.uniform(0, 1, T).astype(np.float32),
              "terminations": term, "truncations": trunc}
        eps.append(ep)
        buffers.append(EpisodeBuffer(id=i, observations=ep["observations"], actions=ep["actions"],
                                     rewards=ep["rewards"], terminations=term, truncations=trunc))
    box = lambda n: gym.spaces.Box(-np.inf, np.inf, (n,), np.float32)  # noqa: E731
    storage = MinariStorage.new(data_dir, observation_space=box(obs_dim),
                                action_space=gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32),
                                env_spec=gym.spec(env_id), data_format=data_format)
    storage.update_metadata({"dataset_id": "mujoco/hopper/test-v0", "minari_version": "0.5.4",
                             "ref_min_score": ref[0], "ref_max_score": ref[1]})
    storage.update_episodes(buffers)
    return eps


@pytest.fixture
def data_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("QDOT_DATA_DIR", str(tmp_path / "qdot-data"))
    return tmp_path / "qdot-data"


def pytest_collection_modifyitems(config, items):
    """Every test carries a speed marker (a module's ``pytestmark`` default, or its own). The quick
    set is ``python -m pytest -m "not slow"``: a test marked slow is left out even in a fast module."""
    unmarked = [item.nodeid for item in items
                if item.get_closest_marker("fast") is None and item.get_closest_marker("slow") is None]
    if unmarked and not config.getoption("collectonly"):
        raise pytest.UsageError(f"tests without a fast/slow marker: {unmarked[:10]}")
