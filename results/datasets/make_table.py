"""The README's table of the generated datasets: `qdot data info` of every local generated file.

    python results/datasets/make_table.py > results/datasets/table.md

Writes results/datasets/info.json (every `qdot data info` field) next to it. The D4RL columns are
the v2 originals' sizes and normalised data returns as commonly reported in the literature; they
are not measured here (D4RL cannot be downloaded on this machine), and `qdot data info
hopper-medium-v2` prints the measured ones where the files exist.

A dataset not made on this machine keeps its entry of the committed info.json (the same id, seed and
shipped policy give a byte-identical file), so one domain can be refreshed after its policies are
re-shipped without remaking the other ten files.
"""

import json
import sys
from pathlib import Path

from qdot.data import registry
from qdot.data.info import dataset_info

ENVS = ("hopper", "halfcheetah", "walker2d")
KINDS = ("random", "medium", "medium-replay", "expert", "medium-expert")
#: D4RL v2 (transitions, normalised mean return of the data), as commonly reported; not measured here.
D4RL_V2 = {
    "hopper-random": ("1M", None), "hopper-medium": ("1M", 44.3), "hopper-medium-replay": ("402k", 15.0),
    "hopper-expert": ("1M", 108.5), "hopper-medium-expert": ("2M", 64.8),
    "halfcheetah-random": ("1M", None), "halfcheetah-medium": ("1M", 40.7),
    "halfcheetah-medium-replay": ("202k", 27.2), "halfcheetah-expert": ("1M", 88.1),
    "halfcheetah-medium-expert": ("2M", 64.3),
    "walker2d-random": ("1M", None), "walker2d-medium": ("1M", 62.1), "walker2d-medium-replay": ("302k", 14.8),
    "walker2d-expert": ("1M", 108.7), "walker2d-medium-expert": ("2M", 82.7),
}


def main() -> None:
    info_path = Path(__file__).parent / "info.json"
    committed = json.loads(info_path.read_text()) if info_path.exists() else {}
    infos = {}
    print("| dataset | transitions | episodes | return mean [min, max] | normalised mean | terminals / time-outs "
          "| random / expert ref | D4RL v2: size, normalised mean |")
    print("|---|---:|---:|---|---:|---|---|---|")
    for env in ENVS:
        for kind in KINDS:
            ds = f"{env}-{kind}-v5"
            spec = registry.resolve(ds)
            if Path(spec.path).exists():
                i = dataset_info(ds)
            elif ds in committed:
                i = committed[ds]
            else:
                print(f"| {ds} | not made here | | | | | | |")
                continue
            infos[ds] = i
            size, norm = D4RL_V2[f"{env}-{kind}"]
            print(f"| {ds} | {i['transitions']:,} | {i['episodes']:,} | {i['return_mean']:.1f} "
                  f"[{i['return_min']:.1f}, {i['return_max']:.1f}] | {i.get('normalized_return_mean', float('nan')):.1f} "
                  f"| {i['terminals']:,} / {i.get('timeouts', 0):,} | {i['ref_min']:.2f} / {i['ref_max']:.1f} "
                  f"| {size}, {'—' if norm is None else norm} |")
    info_path.write_text(json.dumps(infos, indent=2))


if __name__ == "__main__":
    sys.exit(main())
