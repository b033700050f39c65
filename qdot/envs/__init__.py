"""Evaluation environments in one place: registration, flat observations, D4RL layouts.

Every environment qdot evaluates in comes from :func:`make_env`, which returns an environment whose
observations are flat ``float`` vectors in the layout the dataset was recorded in:

* Gymnasium tasks with Box observations (``Hopper-v5``, ...): unchanged.
* Gymnasium-Robotics tasks with Dict observations (``AntMaze_UMaze-v4``, ``FrankaKitchen-v1``), as
  Minari records them: flattened in the order of the observation space's keys (Gymnasium's
  :func:`gymnasium.spaces.flatten` order; ``spaces.Dict`` sorts its keys). Minari datasets are flattened
  with :func:`flatten_batch`, in the order of the dataset's own observation space, which is the same.
  AntMaze: ``achieved_goal`` (ant x, y: 2) + ``desired_goal`` (goal x, y: 2) + ``observation`` (27:
  qpos without x, y, then qvel) = 31. FrankaKitchen: ``achieved_goal`` (one entry per task, tasks in
  sorted order) + ``desired_goal`` (the same) + ``observation`` (59) — 81 for the 4 D4RL tasks.
* D4RL files need their own layouts (qdot registers these ids, ``qdot/...``):

  - ``qdot/AntMaze_{UMaze,Medium,Large}_D4RL-v0``: 29 = the ant's qpos (15, x and y first) and
    qvel (14), the goal not included, x and y in D4RL's maze frame. D4RL builds its maze with cell
    (i, j) at (j·s − j_r·s, i·s − i_r·s) (s = 4, (i_r, j_r) the reset cell, so the ant starts at the
    origin and y grows with the row); Gymnasium-Robotics centres the map on the origin with y
    *falling* with the row: (x, y) = ((j + ½)·s − W·s/2, L·s/2 − (i + ½)·s). qdot therefore builds
    the Gymnasium-Robotics maze from D4RL's map with its rows reversed (so the walls stand where
    D4RL's stood) and translates the ant's x, y by :func:`d4rl_antmaze_offset`
    ((W/2 − ½ − j_r)·s, (L/2 − ½ − i_r)·s): (4, 4) umaze, (10, 10) medium, (18, 12) large. Goal and
    reset cells are D4RL's evaluation maps (``*_TEST`` in D4RL: one goal cell each). The episode ends
    at the goal (``continuing_task=False``), so the sparse return is the success indicator.
  - ``qdot/FrankaKitchen_{MicrowaveKettleLightSlider,MicrowaveKettleBottomBurnerLight}_D4RL-v0``:
    60 = robot qpos (9) + object qpos (21) + goal (30). The goal vector is indexed like the 30 joint
    positions (robot 9 then objects 21): zero except each task's target at its joints. From
    ``FrankaKitchen-v1``'s dict: ``observation[0:9]``, ``observation[18:39]`` and the goal built from
    ``desired_goal``. D4RL's tasks: kitchen-complete-v0 and kitchen-partial-v0 use microwave, kettle,
    light switch, slide cabinet; kitchen-mixed-v0 uses microwave, kettle, bottom burner, light switch.
    The reward counts the tasks completed in a step (each task once), so the return is the number
    of tasks completed and the score is tasks × 25.

Known differences to D4RL's own simulators, not corrected: Gymnasium's ant model and reset noise,
Gymnasium-Robotics' goal/reset noise (±1 unit) and goal radius (0.45 instead of 0.5), and the
re-made kitchen model.

``FrankaKitchen-v1`` does not construct with mujoco >= 3.3/4: Gymnasium-Robotics'
``mujoco_utils.get_joint_qpos`` (and ``get_joint_qvel``, ``set_joint_qpos``, ``set_joint_qvel``) assert
``model.jnt_type[j] in (mjJNT_HINGE, mjJNT_SLIDE)``, and with mujoco 4 a ``numpy.int32`` joint type
compares unequal to the ``mjtJoint`` enum inside a tuple test (``==`` alone works). :func:`_kitchen_shim`
replaces those four helpers with equivalents that compare integer joint types, only when the installed
mujoco shows the problem (a pin to an older mujoco would also avoid it, but would hold back the
locomotion tasks).

This module is a leaf: it imports only gymnasium, gymnasium_robotics (on demand), numpy and qdot's
error class, so both the data and the training layers use it.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import json
import sys
from typing import Optional, Sequence

import gymnasium as gym
import numpy as np

from qdot.errors import DataError, EnvCreationError

ROBOTICS_HINT = "pip install 'qdot[robotics]'"
#: D4RL's maze cells are 4 units wide (``maze_size_scaling``).
MAZE_SCALE = 4.0

# D4RL's evaluation mazes (its ``*_TEST`` maps), in D4RL's row order: '#' wall, '.' free,
# 'r' the reset cell (D4RL's origin), 'g' the goal cell.
D4RL_MAZES = {
    "umaze": ("#####",
              "#r..#",
              "###.#",
              "#g..#",
              "#####"),
    "medium": ("########",
               "#r.##..#",
               "#..#...#",
               "##...###",
               "#..#...#",
               "#.#..#.#",
               "#...#.g#",
               "########"),
    "large": ("############",
              "#r...#.....#",
              "#.##.#.#.#.#",
              "#......#...#",
              "#.####.###.#",
              "#..#.#.....#",
              "##.#.#.#.###",
              "#..#...#.g.#",
              "############"),
}
ANTMAZE_STEPS = {"umaze": 700, "medium": 1000, "large": 1000}
#: D4RL kitchen tasks by dataset kind (``d4rl/kitchen/__init__.py``).
KITCHEN_TASKS = {
    "MicrowaveKettleLightSlider": ("microwave", "kettle", "light switch", "slide cabinet"),
    "MicrowaveKettleBottomBurnerLight": ("microwave", "kettle", "bottom burner", "light switch"),
}
KITCHEN_KIND_TASKS = {"complete": "MicrowaveKettleLightSlider", "partial": "MicrowaveKettleLightSlider",
                      "mixed": "MicrowaveKettleBottomBurnerLight"}
#: The joints each kitchen task is judged on, as indices of qpos[0:30] (robot 9, objects 21), and
#: their targets; the same values in D4RL and Gymnasium-Robotics (``OBS_ELEMENT_*``).
KITCHEN_GOAL_DIM = 30
KITCHEN_ROBOT_QPOS, KITCHEN_ROBOT_QVEL, KITCHEN_OBJ_QPOS = 9, 9, 21


def antmaze_id(maze: str) -> str:
    return f"qdot/AntMaze_{ {'umaze': 'UMaze', 'medium': 'Medium', 'large': 'Large'}[maze]}_D4RL-v0"


def kitchen_id(kind: str) -> str:
    return f"qdot/FrankaKitchen_{KITCHEN_KIND_TASKS[kind]}_D4RL-v0"


# ---------------------------------------------------------------- Gymnasium-Robotics on demand

_robotics_ready = False


def _kitchen_shim() -> bool:
    """Make Gymnasium-Robotics' joint helpers work with mujoco 4 (see the module docstring).

    Returns True when the shim was needed and applied."""
    import mujoco
    from gymnasium_robotics.utils import mujoco_utils

    hinge = mujoco.mjtJoint.mjJNT_HINGE
    if np.int32(int(hinge)) in (hinge,):  # this mujoco compares fine: nothing to do
        return False
    qpos_size = {int(mujoco.mjtJoint.mjJNT_FREE): 7, int(mujoco.mjtJoint.mjJNT_BALL): 4,
                 int(mujoco.mjtJoint.mjJNT_SLIDE): 1, int(mujoco.mjtJoint.mjJNT_HINGE): 1}
    dof_size = {int(mujoco.mjtJoint.mjJNT_FREE): 6, int(mujoco.mjtJoint.mjJNT_BALL): 3,
                int(mujoco.mjtJoint.mjJNT_SLIDE): 1, int(mujoco.mjtJoint.mjJNT_HINGE): 1}

    def joint(model, name):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid == -1:
            raise ValueError(f"Joint with name '{name}' is not part of the model!")
        return int(model.jnt_type[jid]), jid

    def get_joint_qpos(model, data, name):
        kind, jid = joint(model, name)
        start = model.jnt_qposadr[jid]
        return data.qpos[start:start + qpos_size[kind]].copy()

    def get_joint_qvel(model, data, name):
        kind, jid = joint(model, name)
        start = model.jnt_dofadr[jid]
        return data.qvel[start:start + dof_size[kind]].copy()

    def set_joint_qpos(model, data, name, value):
        kind, jid = joint(model, name)
        start, n = model.jnt_qposadr[jid], qpos_size[kind]
        data.qpos[start:start + n] = np.asarray(value).reshape(n)

    def set_joint_qvel(model, data, name, value):
        kind, jid = joint(model, name)
        start, n = model.jnt_dofadr[jid], dof_size[kind]
        data.qvel[start:start + n] = np.asarray(value).reshape(n)

    for fn in (get_joint_qpos, get_joint_qvel, set_joint_qpos, set_joint_qvel):
        fn.__qualname__ = f"qdot.envs._kitchen_shim.{fn.__name__}"
        setattr(mujoco_utils, fn.__name__, fn)
    return True


#: The one line Gymnasium-Robotics prints to stderr on import (a Farama notification about the
#: Adroit tasks' rewards, which qdot does not use); a refusal would otherwise be three lines, not one.
_ROBOTICS_NOTICE = "without an environment version update"


def _import_quietly(module: str):
    """Import ``module`` with its import-time notice dropped; anything else it prints goes to stderr."""
    buf = io.StringIO()
    try:
        with contextlib.redirect_stderr(buf):
            return importlib.import_module(module)
    finally:
        rest = [ln for ln in buf.getvalue().splitlines() if ln.strip() and _ROBOTICS_NOTICE not in ln]
        if rest:
            sys.stderr.write("\n".join(rest) + "\n")


def ensure_robotics() -> None:
    """Register Gymnasium-Robotics' environments (once) and apply the kitchen shim."""
    global _robotics_ready
    if _robotics_ready:
        return
    try:
        gymnasium_robotics = _import_quietly("gymnasium_robotics")
    except ImportError as err:
        raise DataError(f"AntMaze and Kitchen need gymnasium-robotics, which is not installed ({err}); "
                        f"install it with {ROBOTICS_HINT}") from None
    gym.register_envs(gymnasium_robotics)
    _kitchen_shim()
    _robotics_ready = True


def _needs_robotics(env_id: str) -> bool:
    name = env_id.lower()
    return any(k in name for k in ("antmaze", "kitchen", "pointmaze", "adroit", "fetch", "hand"))


# ---------------------------------------------------------------- observation layouts

def flatten_batch(space: gym.Space, value) -> np.ndarray:
    """(T, dim) rows of ``value`` (a batch of T observations of ``space``), in the order
    :func:`gymnasium.spaces.flatten` uses for one observation (Dict: the space's key order)."""
    if isinstance(space, gym.spaces.Dict):
        parts = [flatten_batch(sub, value[key]) for key, sub in space.spaces.items()]
        return np.concatenate(parts, axis=1)
    if isinstance(space, gym.spaces.Tuple):
        return np.concatenate([flatten_batch(sub, v) for sub, v in zip(space.spaces, value)], axis=1)
    if isinstance(space, gym.spaces.Box):
        arr = np.asarray(value)
        return arr.reshape(arr.shape[0], -1)
    raise DataError(f"observation space {space} is not supported (expected Box, Dict or Tuple of Box)")


def d4rl_antmaze_offset(maze: str) -> np.ndarray:
    """D4RL-frame (x, y) minus Gymnasium-Robotics-frame (x, y) for the reversed-row map."""
    rows = D4RL_MAZES[maze]
    length, width = len(rows), len(rows[0])
    i_r, j_r = next((i, row.index("r")) for i, row in enumerate(rows) if "r" in row)
    return np.array([(width / 2 - 0.5 - j_r) * MAZE_SCALE, (length / 2 - 0.5 - i_r) * MAZE_SCALE])


def gymnasium_robotics_map(maze: str) -> list:
    """D4RL's map in Gymnasium-Robotics' encoding, rows reversed (its y axis runs against the rows)."""
    code = {"#": 1, ".": 0, "r": "r", "g": "g"}
    return [[code[c] for c in row] for row in reversed(D4RL_MAZES[maze])]


class D4RLAntMazeObservation(gym.ObservationWrapper):
    """AntMaze dict observation -> D4RL's 29-d layout (qpos 15 with x, y in D4RL's frame, qvel 14)."""

    def __init__(self, env: gym.Env, offset: np.ndarray):
        super().__init__(env)
        self.offset = np.asarray(offset, np.float64)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (29,), np.float64)

    def observation(self, obs):
        return np.concatenate([obs["achieved_goal"] + self.offset, obs["observation"]])

    def goal(self) -> np.ndarray:
        """The goal in D4RL's frame."""
        return np.asarray(self.env.unwrapped.goal) + self.offset


def kitchen_goal_vector(tasks: Sequence[str]) -> np.ndarray:
    from gymnasium_robotics.envs.franka_kitchen.kitchen_env import OBS_ELEMENT_GOALS, OBS_ELEMENT_INDICES

    goal = np.zeros(KITCHEN_GOAL_DIM)
    for task in tasks:
        goal[OBS_ELEMENT_INDICES[task]] = OBS_ELEMENT_GOALS[task]
    return goal


class D4RLKitchenObservation(gym.ObservationWrapper):
    """FrankaKitchen dict observation -> D4RL's 60-d layout (robot qpos 9, object qpos 21, goal 30)."""

    def __init__(self, env: gym.Env, tasks: Sequence[str]):
        super().__init__(env)
        self.goal = kitchen_goal_vector(tasks)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (60,), np.float64)

    def observation(self, obs):
        o = obs["observation"]
        robot = o[:KITCHEN_ROBOT_QPOS]
        start = KITCHEN_ROBOT_QPOS + KITCHEN_ROBOT_QVEL
        return np.concatenate([robot, o[start:start + KITCHEN_OBJ_QPOS], self.goal])


def make_d4rl_antmaze(maze: str = "umaze", **kwargs) -> gym.Env:
    ensure_robotics()
    from gymnasium_robotics.envs.maze.ant_maze_v4 import AntMazeEnv

    kwargs = {"reward_type": "sparse", "continuing_task": False, "reset_target": False, **kwargs}
    env = AntMazeEnv(maze_map=gymnasium_robotics_map(maze), **kwargs)
    return D4RLAntMazeObservation(env, d4rl_antmaze_offset(maze))


def make_d4rl_kitchen(tasks: Sequence[str] = KITCHEN_TASKS["MicrowaveKettleLightSlider"], **kwargs) -> gym.Env:
    ensure_robotics()
    from gymnasium_robotics.envs.franka_kitchen import KitchenEnv

    return D4RLKitchenObservation(KitchenEnv(tasks_to_complete=list(tasks), **kwargs), tasks)


def _register_qdot_envs() -> None:
    for maze, steps in ANTMAZE_STEPS.items():
        if antmaze_id(maze) not in gym.registry:
            gym.register(antmaze_id(maze), entry_point=make_d4rl_antmaze, kwargs={"maze": maze},
                         max_episode_steps=steps)
    for name, tasks in KITCHEN_TASKS.items():
        env_id = f"qdot/FrankaKitchen_{name}_D4RL-v0"
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=make_d4rl_kitchen, kwargs={"tasks": tasks},
                         max_episode_steps=280)


_register_qdot_envs()


# ---------------------------------------------------------------- env ids with arguments

def split_env_id(env_id: str) -> tuple[str, dict]:
    """``"AntMaze_UMaze-v4 {json kwargs}"`` -> (id, kwargs); a plain id has no kwargs."""
    name, sep, rest = env_id.partition(" ")
    if not sep:
        return env_id, {}
    try:
        kwargs = json.loads(rest)
    except json.JSONDecodeError as err:
        raise DataError(f"environment '{env_id}': arguments after the id are not JSON: {err}") from None
    return name, kwargs


def env_id_from_spec(spec) -> str:
    """A self-contained env id for a Gymnasium ``EnvSpec`` (e.g. from a Minari dataset): the id,
    then, when the spec's arguments differ from the registered ones, those arguments as JSON."""
    if spec is None:
        return None
    if _needs_robotics(spec.id):
        try:
            ensure_robotics()
        except DataError:
            pass
    kwargs = dict(spec.kwargs or {})
    registered = gym.registry.get(spec.id)
    base = dict(registered.kwargs or {}) if registered is not None else {}
    diff = {k: v for k, v in kwargs.items() if base.get(k, object()) != v}
    if registered is not None and spec.max_episode_steps and spec.max_episode_steps != registered.max_episode_steps:
        diff["max_episode_steps"] = spec.max_episode_steps
    if not diff:
        return spec.id
    return f"{spec.id} {json.dumps(diff, sort_keys=True, default=_jsonable)}"


def _jsonable(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.integer, np.floating)):
        return value.item()
    raise TypeError(f"{type(value)} is not JSON serialisable")


def make_env(env_id: str, **kwargs) -> gym.Env:
    """The environment ``env_id`` (optionally ``"id {json kwargs}"``) with flat observations.

    Gymnasium-Robotics is registered on demand; Dict observations are flattened (key order)."""
    name, extra = split_env_id(env_id)
    kwargs = {**extra, **kwargs}
    if name not in gym.registry and (_needs_robotics(name) or name.startswith("qdot/")):
        ensure_robotics()
    try:
        env = gym.make(name, **kwargs)
    except DataError:
        raise
    except Exception as err:  # gymnasium raises several types for unknown or uninstalled envs
        hint = f"; AntMaze and Kitchen need {ROBOTICS_HINT}" if _needs_robotics(name) else ""
        raise EnvCreationError(f"environment '{env_id}' cannot be created: {err}{hint}") from None
    if isinstance(env.observation_space, (gym.spaces.Dict, gym.spaces.Tuple)):
        env = gym.wrappers.FlattenObservation(env)
    return env


def find_wrapper(env: gym.Env, cls):
    """The ``cls`` wrapper inside ``env``'s wrapper chain (None when absent)."""
    while isinstance(env, gym.Wrapper):
        if isinstance(env, cls):
            return env
        env = env.env
    return None


def space_sizes(env_id: str, **kwargs) -> tuple[int, int]:
    """(flat observation size, action size) of ``make_env(env_id)``."""
    env = make_env(env_id, **kwargs)
    try:
        return int(np.prod(env.observation_space.shape)), int(np.prod(env.action_space.shape))
    finally:
        env.close()


def is_success(info: dict, reward: float, domain: Optional[str]) -> bool:
    """AntMaze: the goal was reached this step (``info['success']``, else a sparse reward of 1)."""
    if "success" in info:
        return bool(info["success"])
    return float(reward) >= 1.0
