"""Dataset ids: where a dataset lives, which Gymnasium task evaluates it, its reference returns
and its domain preset.

* D4RL ids (``hopper-medium-v2``, ``antmaze-umaze-v2``, ``kitchen-partial-v0``) map to
  ``<data_dir>/d4rl/<id>.hdf5``. Locomotion v2 files were collected on gym's v3 MuJoCo tasks, whose
  models Gymnasium's ``-v4`` tasks use, so they are evaluated on ``-v4``.
* Generated ids (``hopper-medium-v5``, made by ``qdot data make``) map to
  ``<data_dir>/generated/<id>.hdf5`` and are evaluated on Gymnasium's ``-v5`` tasks. Their reference
  returns are measured by qdot and stored in the file.
* AntMaze and Kitchen D4RL files are evaluated on Gymnasium-Robotics through qdot's own ids
  (:mod:`qdot.envs`): ``qdot/AntMaze_{UMaze,Medium,Large}_D4RL-v0`` (D4RL's 29-d observation and maze
  frame, D4RL's evaluation goal) and ``qdot/FrankaKitchen_<tasks>_D4RL-v0`` (D4RL's 60-d observation,
  the dataset's 4 tasks). AntMaze scores the success rate × 100, Kitchen tasks completed × 25.
* Minari ids (``mujoco/hopper/medium-v0``, ``D4RL/antmaze/umaze-v1``, ``qdot/hopper/random-v0``) map to
  ``<minari_root>/<id>``, else ``<data_dir>/minari/<id>`` (where ``qdot data make --format minari``
  writes when ``$MINARI_DATASETS_PATH`` is unset); the environment, its episode limit and the reference
  scores come from the dataset's ``metadata.json``.

``data_dir`` is ``--data-dir``, else ``$QDOT_DATA_DIR``, else ``~/.qdot/data``.
"""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path
from typing import Optional

DATA_DIR_ENV = "QDOT_DATA_DIR"
MINARI_DIR_ENV = "MINARI_DATASETS_PATH"
DEFAULT_DATA_DIR = Path("~/.qdot/data")
DEFAULT_MINARI_DIR = Path("~/.minari/datasets")

LOCOMOTION_ENVS = {"hopper": "Hopper", "halfcheetah": "HalfCheetah", "walker2d": "Walker2d"}
LOCOMOTION_KINDS = ("random", "medium", "medium-replay", "medium-expert", "expert")
#: D4RL reference returns (random, expert), from D4RL's ``infos.py``.
D4RL_REF = {
    "hopper": (-20.272305, 3234.3),
    "halfcheetah": (-280.178953, 12135.0),
    "walker2d": (1.629008, 4592.3),
    "antmaze": (0.0, 1.0),
    "kitchen": (0.0, 4.0),
}
#: D4RL antmaze-<kind>-v2 -> (qdot's evaluation env in D4RL's layout and frame, episode limit).
#: play and diverse share a maze and an evaluation goal (D4RL evaluates both on the *_TEST maps).
ANTMAZE_ENVS = {
    "umaze": ("qdot/AntMaze_UMaze_D4RL-v0", 700),
    "umaze-diverse": ("qdot/AntMaze_UMaze_D4RL-v0", 700),
    "medium-play": ("qdot/AntMaze_Medium_D4RL-v0", 1000),
    "medium-diverse": ("qdot/AntMaze_Medium_D4RL-v0", 1000),
    "large-play": ("qdot/AntMaze_Large_D4RL-v0", 1000),
    "large-diverse": ("qdot/AntMaze_Large_D4RL-v0", 1000),
}
KITCHEN_KINDS = ("complete", "partial", "mixed")
#: D4RL kitchen-<kind>-v0 -> qdot's evaluation env (D4RL's 60-d layout and the kind's 4 tasks:
#: complete/partial microwave, kettle, light switch, slide cabinet; mixed microwave, kettle,
#: bottom burner, light switch).
KITCHEN_ENVS = {
    "complete": "qdot/FrankaKitchen_MicrowaveKettleLightSlider_D4RL-v0",
    "partial": "qdot/FrankaKitchen_MicrowaveKettleLightSlider_D4RL-v0",
    "mixed": "qdot/FrankaKitchen_MicrowaveKettleBottomBurnerLight_D4RL-v0",
}
LOCOMOTION_EPISODE_STEPS = 1000
KITCHEN_EPISODE_STEPS = 280


@dataclasses.dataclass(frozen=True)
class DatasetSpec:
    """Everything qdot needs to know about a dataset id."""

    id: str
    format: str  # "d4rl" (one flat HDF5 file) or "minari" (directory)
    path: Path
    env_id: Optional[str]
    domain: str  # locomotion | antmaze | kitchen
    ref_min: Optional[float]
    ref_max: Optional[float]
    max_episode_steps: Optional[int] = LOCOMOTION_EPISODE_STEPS
    """Evaluation episode limit; None (Minari) keeps the environment's own (from the dataset's spec)."""
    generated: bool = False


def data_dir(override: Optional[str | Path] = None) -> Path:
    """The data folder: ``override`` (``--data-dir``), else ``$QDOT_DATA_DIR``, else ``~/.qdot/data``.
    Refused when it, or a folder above it, is a file (nothing could be read from or made in it)."""
    from qdot.errors import DataError, refuse_file_in_the_way

    if override is not None:
        root, what = Path(override).expanduser(), f"--data-dir {override}"
    else:
        root = Path(os.environ.get(DATA_DIR_ENV, DEFAULT_DATA_DIR)).expanduser()
        what = f"${DATA_DIR_ENV} {root}" if os.environ.get(DATA_DIR_ENV) else f"the data folder {root}"
    refuse_file_in_the_way(root, what, "a folder for the datasets", DataError)
    return root


def minari_dir() -> Path:
    return Path(os.environ.get(MINARI_DIR_ENV, DEFAULT_MINARI_DIR)).expanduser()


def minari_write_root(data_dir_override: Optional[str | Path] = None) -> Path:
    """Where ``qdot data make --format minari`` writes: ``$MINARI_DATASETS_PATH`` when set (so that
    ``minari.load_dataset`` finds the dataset too), else ``<data_dir>/minari``."""
    if os.environ.get(MINARI_DIR_ENV):
        return minari_dir()
    return data_dir(data_dir_override) / "minari"


def minari_generated_id(dataset_id: str) -> str:
    """The Minari id of a generated dataset: ``hopper-random-v5`` -> ``qdot/hopper/random-v0``
    (Minari ids are namespace/env/name-vN; the -v5 task is recorded in the dataset's env_spec)."""
    env, rest = dataset_id.split("-", 1)
    return f"qdot/{env}/{rest.rsplit('-v', 1)[0]}-v0"


_LOCO_RE = re.compile(r"^(hopper|halfcheetah|walker2d)-(" + "|".join(LOCOMOTION_KINDS) + r")-v(\d+)$")
_ANTMAZE_RE = re.compile(r"^antmaze-(" + "|".join(ANTMAZE_ENVS) + r")-v(\d+)$")
_KITCHEN_RE = re.compile(r"^kitchen-(" + "|".join(KITCHEN_KINDS) + r")-v0$")


def known_ids() -> list[str]:
    """Every registered id (D4RL and generated); Minari ids are open-ended."""
    ids = [f"{e}-{k}-v2" for e in LOCOMOTION_ENVS for k in LOCOMOTION_KINDS]
    ids += [f"{e}-{k}-v5" for e in LOCOMOTION_ENVS for k in LOCOMOTION_KINDS]
    ids += [f"antmaze-{k}-v2" for k in ANTMAZE_ENVS]
    ids += [f"kitchen-{k}-v0" for k in KITCHEN_KINDS]
    return ids


def generated_ids() -> list[str]:
    return [f"{e}-{k}-v5" for e in LOCOMOTION_ENVS for k in LOCOMOTION_KINDS]


def domain_of_env(env_id: Optional[str]) -> str:
    name = (env_id or "").lower()
    if "antmaze" in name:
        return "antmaze"
    if "kitchen" in name:
        return "kitchen"
    return "locomotion"


def resolve(id_or_path: str, data_dir_override: Optional[str | Path] = None) -> DatasetSpec:
    """Map a dataset id or a path to its :class:`DatasetSpec` (the file need not exist yet)."""
    from qdot.errors import DataError

    root = data_dir(data_dir_override)
    m = _LOCO_RE.match(id_or_path)
    if m:
        env, version = m.group(1), int(m.group(3))
        if version == 2:
            lo, hi = D4RL_REF[env]
            return DatasetSpec(id_or_path, "d4rl", root / "d4rl" / f"{id_or_path}.hdf5",
                               f"{LOCOMOTION_ENVS[env]}-v4", "locomotion", lo, hi)
        if version == 5:
            # Reference returns of generated datasets are measured by qdot and read from the file.
            return DatasetSpec(id_or_path, "d4rl", root / "generated" / f"{id_or_path}.hdf5",
                               f"{LOCOMOTION_ENVS[env]}-v5", "locomotion", None, None, generated=True)
    m = _ANTMAZE_RE.match(id_or_path)
    if m:
        env_id, steps = ANTMAZE_ENVS[m.group(1)]
        lo, hi = D4RL_REF["antmaze"]
        return DatasetSpec(id_or_path, "d4rl", root / "d4rl" / f"{id_or_path}.hdf5", env_id,
                           "antmaze", lo, hi, max_episode_steps=steps)
    m = _KITCHEN_RE.match(id_or_path)
    if m:
        lo, hi = D4RL_REF["kitchen"]
        return DatasetSpec(id_or_path, "d4rl", root / "d4rl" / f"{id_or_path}.hdf5", KITCHEN_ENVS[m.group(1)],
                           "kitchen", lo, hi, max_episode_steps=KITCHEN_EPISODE_STEPS)
    path = Path(id_or_path).expanduser()
    if path.suffix in (".hdf5", ".h5"):
        return DatasetSpec(path.stem, "d4rl", path, None, "locomotion", None, None)
    if path.is_dir():
        return DatasetSpec(path.name, "minari", path, None, "locomotion", None, None, max_episode_steps=None)
    if "/" in id_or_path and not path.exists():
        for mroot in (minari_dir(), root / "minari"):
            mpath = mroot / id_or_path
            if mpath.is_dir():
                return DatasetSpec(id_or_path, "minari", mpath, None, "locomotion", None, None,
                                   max_episode_steps=None)
    raise DataError(
        f"{id_or_path}: not a known dataset id, an .hdf5 file or a Minari dataset directory "
        f"(expected e.g. hopper-medium-v2, hopper-random-v5, path/to/file.hdf5, or a Minari id "
        f"under {minari_dir()}); `qdot data list` shows the ids"
    )
