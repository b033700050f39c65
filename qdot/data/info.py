"""Summary statistics of a dataset (``qdot data info``)."""

from __future__ import annotations

import numpy as np

from qdot.data import d4rl, registry
from qdot.data.loader import load_dataset
from qdot.data.transitions import Preprocessing


def dataset_info(id_or_path: str, data_dir=None) -> dict:
    """Transitions, episodes, raw and normalised returns, terminal/time-out counts, ranges."""
    # No reward transform and no action clipping: report the data as stored.
    ds = load_dataset(id_or_path, Preprocessing(reward_transform="none", clip_actions=None), data_dir,
                      check_env=False)
    t = ds.transitions
    returns = t.trajectory_returns(ds.raw_rewards)
    info = {
        "id": ds.id, "path": str(ds.path), "env_id": ds.env_id, "domain": ds.domain,
        "transitions": len(t), "episodes": len(returns),
        "return_mean": float(returns.mean()), "return_min": float(returns.min()),
        "return_max": float(returns.max()),
        "terminals": int((t.masks < 0.5).sum()),
        "obs_min": float(t.observations.min()), "obs_max": float(t.observations.max()),
        "act_min": float(t.actions.min()), "act_max": float(t.actions.max()),
        "ref_min": ds.ref_min, "ref_max": ds.ref_max,
    }
    spec = registry.resolve(id_or_path, data_dir)
    if spec.format == "d4rl":
        raw = d4rl.read_raw(spec.path)
        info["timeouts"] = int(raw["timeouts"].sum()) if "timeouts" in raw else 0
        info["terminals"] = int(raw["terminals"].sum())
    norm = ds.normalize(np.array([info["return_mean"], info["return_min"], info["return_max"]]))
    if norm is not None:
        info["normalized_return_mean"], info["normalized_return_min"], info["normalized_return_max"] = map(float, norm)
    return info


def format_info(info: dict) -> str:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{info['id']} ({info['env_id']})", show_header=False)
    for k, v in info.items():
        table.add_row(k, f"{v:.4g}" if isinstance(v, float) else str(v))
    console = Console(record=True, width=100)
    with console.capture() as cap:
        console.print(table)
    return cap.get()
