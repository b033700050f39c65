"""The d4rl recipe's datasets as made on this machine's CPU class beside the committed cards
(``d4rl_cards.json``, made on x86_64-avx2): rows, episodes, terminals, the mean / min / max episode
return and the D4RL-scale score. The medium and expert files differ between CPU classes (XLA rounds
the batched policy call differently; docs/datasets.md), the medium-replay and random ones do not.

    python results/datasets/class_cards.py > results/datasets/d4rl_cards_<class>.md
"""

import json
import sys
from pathlib import Path

from qdot.data import registry
from qdot.data.digest import content_sha256
from qdot.data.info import dataset_info
from qdot.training.provenance import cpu_class

HERE = Path(__file__).parent
KEYS = ("rows", "episodes", "terminals", "timeouts", "return_mean", "return_min", "return_max", "d4rl_score_mean")


def main() -> None:
    committed = json.loads((HERE / "d4rl_cards.json").read_text())
    cls = cpu_class()
    print(f"# d4rl datasets made on {cls} against the committed cards (x86_64-avx2)\n")
    print(f"Made with `qdot data make ID` on {cls}; `python results/datasets/class_cards.py`. "
          "Each cell: this machine's value / the committed card's ('=' where they agree to the printed digits).\n")
    print("| dataset | sha256 here | " + " | ".join(KEYS) + " |")
    print("|---|---|" + "---:|" * len(KEYS))
    for ds in sorted(committed):
        path = registry.resolve(ds).path
        if not path.exists():
            continue
        card = dataset_info(ds)["card"]
        old = committed[ds]["card"]
        cells = []
        for k in KEYS:
            a, b = card.get(k), old.get(k)
            fa = f"{a:,.2f}" if isinstance(a, float) else f"{a:,}" if a is not None else "—"
            fb = f"{b:,.2f}" if isinstance(b, float) else f"{b:,}" if b is not None else "—"
            cells.append("=" + fa if fa == fb else f"{fa} / {fb}")
        print(f"| {ds} | {content_sha256(path)[:12]}… | " + " | ".join(cells) + " |")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
